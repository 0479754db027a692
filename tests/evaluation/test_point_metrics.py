"""Observability masks: DTU's .mat files and our .npz read alike."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ramvsnet.errors import InputError


def test_dtu_obsmask_mat_and_npz_read_the_same(tmp_path: Path) -> None:
    from scipy.io import savemat

    from ramvsnet.evaluation.point_metrics import read_observability_mask

    mask = np.zeros((4, 5, 6), dtype=bool)
    mask[1, 2, 3] = True
    savemat(tmp_path / "ObsMask1_10.mat", {"ObsMask": mask, "BB": np.array([[10.0, 20.0, 30.0], [14.0, 25.0, 36.0]]),
                                           "Res": np.array([[1.0]])})
    np.savez(tmp_path / "obs.npz", mask=mask, origin=np.array([10.0, 20.0, 30.0]), resolution=1.0)
    inside = np.array([[11.5, 22.5, 33.5]])
    outside = np.array([[10.5, 22.5, 33.5]])
    for name in ("ObsMask1_10.mat", "obs.npz"):
        obs = read_observability_mask(tmp_path / name)
        assert obs.contains(inside)[0] and not obs.contains(outside)[0]
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="bad.npz"):
        read_observability_mask(tmp_path / "bad.npz")
