"""``RunFolder.read_depth`` / ``read_confidence`` check every map against run.json (one channel, its ``size``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ramvsnet.errors import InputError
from ramvsnet.inference.run_folder import RunFolder, RunInfo
from ramvsnet.io.pfm import write_pfm

SIZE = (64, 80)


def _run(root: Path, views: int = 3) -> RunFolder:
    """A run folder with run.json, depth/ and confidence/ only (all the map readers need)."""
    root.mkdir()
    info = RunInfo(model="ramvsnet", weights="", weights_sha256="", model_config={}, theta=0.3, num_views=views,
                   scene="", input_size=SIZE, size=SIZE, view_ids=list(range(views)))
    (root / "run.json").write_text(info.to_json())
    run = RunFolder.open(root)
    for view in range(views):
        write_pfm(run.depth_path(view), np.full(SIZE, 600.0, np.float32))
        write_pfm(run.confidence_path(view), np.full(SIZE, 0.5, np.float32))
    return run


def test_maps_of_the_run_size_read(tmp_path: Path) -> None:
    run = _run(tmp_path / "run")
    assert run.read_depth(0).shape == SIZE and run.read_confidence(1).shape == SIZE
    assert run.read_depth(2, size=SIZE).shape == SIZE


@pytest.mark.parametrize("reader", ["read_depth", "read_confidence"])
def test_a_map_of_another_size_names_the_file_and_both_sizes(tmp_path: Path, reader: str) -> None:
    run = _run(tmp_path / "run")
    path = run.depth_path(1) if reader == "read_depth" else run.confidence_path(1)
    write_pfm(path, np.full((32, 40), 0.5, np.float32))
    for size in (None, SIZE):  # run.json read by the reader, or passed by the caller
        with pytest.raises(InputError) as error:
            getattr(run, reader)(1) if size is None else getattr(run, reader)(1, size=size)
        assert error.value.source == str(path) and error.value.field == "size"
        assert error.value.message == "is 32×40, run.json says 64×80"


@pytest.mark.parametrize("reader", ["read_depth", "read_confidence"])
def test_a_colour_pfm_is_refused_for_its_channels(tmp_path: Path, reader: str) -> None:
    """A 3-channel PFM of the right (H, W) says channels, not the confusing "is 64×80, run.json says 64×80"."""
    run = _run(tmp_path / "run")
    path = run.depth_path(0) if reader == "read_depth" else run.confidence_path(0)
    write_pfm(path, np.full((*SIZE, 3), 0.5, np.float32))
    with pytest.raises(InputError) as error:
        getattr(run, reader)(0)
    assert error.value.source == str(path) and error.value.field == "channels"
    assert "3 channels" in error.value.message and "64×80" not in error.value.message
