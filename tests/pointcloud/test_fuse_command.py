"""``ramvsnet fuse`` on tiny run folders, and its bad inputs (exit 2, one line)."""

from __future__ import annotations

import numpy as np

from ramvsnet.cli import main
from ramvsnet.io.pfm import write_pfm
from ramvsnet.pointcloud.ply import read_points
from tests.pointcloud.sphere_rig import make_rig, write_run


def test_fuse_writes_points(tmp_path, capsys) -> None:
    run = write_run(tmp_path / "run", make_rig(4, 32, 40), volumes=True)
    assert main(["fuse", str(run), "--min-views", "2", "--quiet"]) == 0
    assert len(read_points(run / "points.ply")) > 100
    assert main(["fuse", str(run), "--min-views", "2", "--theta", "0.2", "--dynamic", "--quiet"]) == 0


def test_fuse_bad_inputs_exit_2(tmp_path, capsys) -> None:
    rig = make_rig(3, 24, 32)
    run = write_run(tmp_path / "run", rig)
    assert main(["fuse", str(run), "--theta", "0.2", "--quiet"]) == 2  # no volumes
    assert "--save-volumes" in capsys.readouterr().err
    write_pfm(run / "depth" / "00000001.pfm", np.zeros((10, 10), np.float32))
    assert main(["fuse", str(run), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "00000001.pfm" in err and "size" in err and len(err.splitlines()) == 1
    bad = rig.depths[1].copy()
    bad[3, 3] = np.nan
    write_pfm(run / "depth" / "00000001.pfm", bad)
    assert main(["fuse", str(run), "--quiet"]) == 2
    (run / "depth" / "00000001.pfm").unlink()
    assert main(["fuse", str(run), "--quiet"]) == 2
    assert "missing depth" in capsys.readouterr().err
