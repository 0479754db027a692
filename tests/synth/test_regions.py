"""Boundary and textureless masks on hand-made inputs."""

from __future__ import annotations

import numpy as np

from ramvsnet.synth.regions import boundary_mask, depth_discontinuities, shading_creases, textureless_mask


def test_depth_step_marks_both_sides_and_dilates() -> None:
    depth = np.full((10, 12), 500.0, dtype=np.float32)
    depth[:, 6:] = 600.0  # 20 % jump between columns 5 and 6
    edges = depth_discontinuities(depth)
    assert edges[:, 5].all() and edges[:, 6].all() and edges.sum() == 20
    mask = boundary_mask(depth, radius=2)
    assert mask[:, 3:9].all() and not mask[:, :3].any() and not mask[:, 9:].any()


def test_smooth_slope_and_small_jumps_are_not_boundaries() -> None:
    depth = np.linspace(500.0, 700.0, 40, dtype=np.float32)[None].repeat(8, 0)  # 1 % per pixel at most
    assert not boundary_mask(depth).any()


def test_missing_depth_is_a_boundary() -> None:
    depth = np.full((6, 6), 500.0, dtype=np.float32)
    depth[:, :2] = 0.0
    edges = depth_discontinuities(depth)
    assert edges[:, 1].all() and edges[:, 2].all() and edges.sum() == 12


def test_textureless_needs_a_uniform_constant_albedo_neighbourhood() -> None:
    material = np.zeros((20, 20), dtype=np.int32)
    material[:, 10:] = 1
    textureless = np.array([True, True])
    none = np.zeros((20, 20), dtype=bool)
    mask = textureless_mask(material, textureless, none, none, radius=2)
    # Material 0 and 1 are both constant, but the seam between them is not textureless.
    assert mask[:, :8].all() and mask[:, 12:].all() and not mask[:, 8:12].any()
    mask = textureless_mask(material, np.array([False, True]), none, none, radius=2)
    assert not mask[:, :10].any() and mask[:, 12:].all()


def test_creases_are_excluded() -> None:
    normals = np.zeros((10, 10, 3), dtype=np.float32)
    normals[:, :5] = [0, 0, 1]
    normals[:, 5:] = [1, 0, 0]
    valid = np.ones((10, 10), dtype=bool)
    creases = shading_creases(normals, valid)
    assert creases[:, 4].all() and creases[:, 5].all() and creases.sum() == 20
    mask = textureless_mask(np.zeros((10, 10), np.int32), np.array([True]), np.zeros((10, 10), bool), creases, 1)
    assert not mask[:, 3:7].any() and mask[:, 1:3].all()
