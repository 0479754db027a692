"""Small camera builders shared by the geometry tests (numpy, float64)."""

from __future__ import annotations

import numpy as np


def intrinsics(fx: float, fy: float, cx: float, cy: float, skew: float = 0.0) -> np.ndarray:
    """(3, 3) pinhole intrinsics."""
    return np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    """(3, 3) rotation Rz · Ry · Rx from angles in radians."""
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    r_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    r_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    r_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return r_z @ r_y @ r_x


def extrinsics(rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """(4, 4) world→camera ``[[R, t], [0, 1]]``."""
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = trans
    return out


def random_extrinsics(rng: np.random.Generator, max_angle: float = 0.3, max_shift: float = 1.0) -> np.ndarray:
    """(4, 4) random world→camera transform with small rotation angles (radians) and translation."""
    return extrinsics(rotation(*rng.uniform(-max_angle, max_angle, 3)), rng.uniform(-max_shift, max_shift, 3))


def random_intrinsics(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """(3, 3) random plausible intrinsics for an image of the given size."""
    f = rng.uniform(0.8, 1.5) * width
    return intrinsics(f, f * rng.uniform(0.9, 1.1), width / 2 + rng.uniform(-2, 2), height / 2 + rng.uniform(-2, 2))
