"""Destinations that cannot take an output (read-only, no permission, full disk) for ``infer``, ``fuse``, ``mesh``,
``eval`` and ``import cascade-stereo``: one line naming the file and the OS reason, exit 2, no traceback, and
nothing half-written left behind. Read-only folders and full disks are simulated with monkeypatch (a real mount
needs root, and root writes into a chmod-ed folder anyway)."""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from ramvsnet.cli import main
from tests.pointcloud.sphere_rig import make_rig, write_run, write_sphere_scene

CASCADE_CKPT = Path(__file__).parents[1] / "fixtures" / "cascade_stereo" / "casmvsnet_random.ckpt"
NO_SPACE = os.strerror(errno.ENOSPC)
READ_ONLY = os.strerror(errno.EROFS)


def _one_line(capsys: pytest.CaptureFixture[str], command: str) -> str:
    """The single error line of ``command`` on stderr (no traceback)."""
    err = capsys.readouterr().err
    lines = [line for line in err.strip().splitlines() if line.startswith(f"ramvsnet {command}: ")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _leftovers(folder: Path) -> list[str]:
    """Temporaries, probes and locks anywhere under ``folder``."""
    return sorted(str(p) for p in folder.rglob("*") if ".tmp-" in p.name or ".ramvsnet-probe-" in p.name
                  or p.name.endswith(".lock"))


class _FillingFile:
    """A file opened for writing on a disk with ``budget`` bytes left: the write that crosses it writes what fits
    and raises ENOSPC (as the OS does), naming ``name`` when given."""

    def __init__(self, handle: Any, budget: int, name: str | None) -> None:
        self._handle, self._budget, self._name = handle, budget, name

    def write(self, data: bytes) -> int:
        if len(data) > self._budget:
            self._handle.write(data[: self._budget])
            self._budget = 0
            raise OSError(errno.ENOSPC, NO_SPACE, self._name)
        self._budget -= len(data)
        return self._handle.write(data)

    def __enter__(self) -> _FillingFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self._handle.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._handle, name)


def _full_disk(monkeypatch: pytest.MonkeyPatch, module: object, budget: int, with_name: bool) -> None:
    """``open(..., "wb")`` in ``module`` writes to a disk that fills after ``budget`` bytes."""
    real = open

    def fake_open(file: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        handle = real(file, mode, *args, **kwargs)
        if "w" not in mode:
            return handle
        return _FillingFile(handle, budget, os.fspath(file) if with_name else None)

    monkeypatch.setattr(module, "open", fake_open, raising=False)


def _read_only(monkeypatch: pytest.MonkeyPatch, folder: Path) -> None:
    """New files and folders in ``folder`` fail with EROFS (as on a read-only mount, root included)."""
    for name in ("mkstemp", "mkdtemp"):
        real: Callable[..., Any] = getattr(tempfile, name)

        def refuse(*args: Any, _real: Callable[..., Any] = real, **kwargs: Any) -> Any:
            where = Path(kwargs.get("dir") or tempfile.gettempdir())
            if where.resolve() == folder.resolve():
                raise OSError(errno.EROFS, READ_ONLY, str(where / "x.tmp"))
            return _real(*args, **kwargs)

        monkeypatch.setattr(tempfile, name, refuse)


@pytest.fixture
def sphere_run(tmp_path: Path) -> Path:
    """A 4-view 32×40 run with volumes, fused once (RUN/points.ply), and its GT scene."""
    rig = make_rig(4, 32, 40)
    scene = write_sphere_scene(tmp_path / "scene", rig)
    run = write_run(tmp_path / "run", rig, volumes=True, scene=str(scene))
    assert main(["fuse", str(run), "--min-views", "2", "--quiet"]) == 0
    return run


def test_infer_on_a_full_disk(plane_scene: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                              capsys: pytest.CaptureFixture[str]) -> None:
    """The volumes are written by the background writer thread: its error reaches the command line naming the
    volumes file at its final path; no run folder, temporary or lock is left."""
    import ramvsnet.inference.run_folder as run_folder

    _full_disk(monkeypatch, run_folder, budget=2048, with_name=False)
    out = tmp_path / "out" / "run"
    capsys.readouterr()
    assert main(["infer", str(plane_scene), "--out", str(out), "--save-volumes", "--quiet"]) == 2
    line = _one_line(capsys, "infer")
    assert f"{out / 'volumes'}{os.sep}" in line and line.endswith(f"cannot be written ({NO_SPACE})"), line
    assert list((tmp_path / "out").iterdir()) == []


@pytest.mark.parametrize("with_name", [False, True])
def test_fuse_on_a_full_disk(sphere_run: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
                             with_name: bool) -> None:
    """The previous points.ply stays as it was; the half-written temporary is removed."""
    import ramvsnet.pointcloud.ply as ply

    before = (sphere_run / "points.ply").read_bytes()
    _full_disk(monkeypatch, ply, budget=100, with_name=with_name)
    capsys.readouterr()
    assert main(["fuse", str(sphere_run), "--min-views", "1", "--quiet"]) == 2
    assert _one_line(capsys, "fuse") == (f"ramvsnet fuse: error: {sphere_run / 'points.ply'}: cannot be written "
                                         f"({NO_SPACE})")
    assert (sphere_run / "points.ply").read_bytes() == before
    assert _leftovers(sphere_run.parent) == []


@pytest.mark.parametrize("argv", [["fuse", "{run}", "--min-views", "1", "--quiet"], ["mesh", "{run}", "--quiet"],
                                  ["eval", "{run}"]], ids=["fuse", "mesh", "eval"])
def test_read_only_run(sphere_run: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
                       argv: list[str]) -> None:
    before = sorted(p.name for p in sphere_run.iterdir())
    _read_only(monkeypatch, sphere_run)
    capsys.readouterr()
    assert main([a.format(run=sphere_run) for a in argv]) == 2
    line = _one_line(capsys, argv[0])
    assert f"error: {sphere_run}{os.sep}" in line and f"cannot be written ({READ_ONLY}" in line, line
    assert sorted(p.name for p in sphere_run.iterdir()) == before


def test_read_only_run_through_the_library(sphere_run: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``ramvsnet.pipeline.fuse`` has no early check: the atomic write itself reports the destination."""
    from ramvsnet.errors import InputError
    from ramvsnet.pipeline import FuseConfig, fuse

    _read_only(monkeypatch, sphere_run)
    with pytest.raises(InputError) as caught:
        fuse(sphere_run, FuseConfig(min_views=1, progress=False))
    assert caught.value.source == str(sphere_run / "points.ply") and READ_ONLY in caught.value.message


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_chmod_read_only_run(sphere_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sphere_run.chmod(0o500)
    try:
        capsys.readouterr()
        assert main(["fuse", str(sphere_run), "--min-views", "1", "--quiet"]) == 2
    finally:
        sphere_run.chmod(0o700)
    assert str(sphere_run / "points.ply") in _one_line(capsys, "fuse")


def test_import_cascade_stereo_into_a_read_only_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ro" / "w.safetensors"
    out.parent.mkdir()
    _read_only(monkeypatch, out.parent)
    capsys.readouterr()
    assert main(["import", "cascade-stereo", str(CASCADE_CKPT), "--out", str(out)]) == 2
    assert _one_line(capsys, "import").startswith(f"ramvsnet import: error: {out}: cannot be written ({READ_ONLY}")
    assert list(out.parent.iterdir()) == []


def test_import_cascade_stereo_on_a_full_disk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    """safetensors reports a full disk only in its message; the half-written file is removed."""
    from safetensors import SafetensorError

    import ramvsnet.models.weights as weights

    def full(tensors: object, filename: str, metadata: object = None) -> None:
        Path(filename).write_bytes(b"half")
        raise SafetensorError(f"Error while serializing: I/O error: {NO_SPACE} (os error {errno.ENOSPC})")

    monkeypatch.setattr(weights, "save_file", full)
    out = tmp_path / "w.safetensors"
    capsys.readouterr()
    assert main(["import", "cascade-stereo", str(CASCADE_CKPT), "--out", str(out)]) == 2
    assert _one_line(capsys, "import") == f"ramvsnet import: error: {out}: cannot be written ({NO_SPACE})"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("code", [errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOSPC, errno.EDQUOT])
def test_main_reports_a_destination_os_error_it_is_handed(monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture[str], code: int) -> None:
    """The last line of defence: an OSError no writer turned into an InputError is one line ``<file>: <reason>``."""
    import ramvsnet.cli.fuse_command as fuse_command

    def raises(args: object) -> int:
        raise OSError(code, os.strerror(code), "/data/run/points.ply")

    monkeypatch.setattr(fuse_command, "run", raises)
    capsys.readouterr()
    assert main(["fuse", "/data/run"]) == 2
    assert _one_line(capsys, "fuse") == f"ramvsnet fuse: error: /data/run/points.ply: {os.strerror(code)}"


def test_main_keeps_other_os_errors(monkeypatch: pytest.MonkeyPatch) -> None:
    import ramvsnet.cli.fuse_command as fuse_command

    def raises(args: object) -> int:
        raise OSError(errno.EIO, os.strerror(errno.EIO), "/data/run/points.ply")

    monkeypatch.setattr(fuse_command, "run", raises)
    with pytest.raises(OSError, match="Input/output error"):
        main(["fuse", "/data/run"])


def test_background_writer_os_error_reaches_main_with_its_file(plane_scene: Path, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    """A raw OSError from a writer-thread job (not an atomic write) still ends as one line naming its file."""
    import ramvsnet.inference.runner as runner

    def full(path: Path, stages: object) -> None:
        raise OSError(errno.ENOSPC, NO_SPACE, str(path))

    monkeypatch.setattr(runner, "write_volumes", full)
    out = tmp_path / "out" / "run"
    capsys.readouterr()
    assert main(["infer", str(plane_scene), "--out", str(out), "--save-volumes", "--quiet"]) == 2
    line = _one_line(capsys, "infer")
    assert f"{out / 'volumes'}{os.sep}" in line and NO_SPACE in line, line
    assert list((tmp_path / "out").iterdir()) == []
