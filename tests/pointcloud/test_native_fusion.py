"""The C consistency kernel against the torch path of fusion: same masks, depths and points; no torch import."""

from __future__ import annotations

import shutil
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from ramvsnet.inference.run_folder import RunFolder
from ramvsnet.pointcloud import native_fusion
from ramvsnet.pointcloud.fusion import FusionConfig, fuse_views
from ramvsnet.pointcloud.run_views import load_run_views
from tests.pointcloud.sphere_rig import make_rig, write_run

needs_kernel = pytest.mark.skipif(not native_fusion.available(), reason="the C consistency kernel is not built")


def test_the_install_built_the_kernel_where_a_c_compiler_exists() -> None:
    """The extension is optional in setup.py, so a failed build would only show as skipped tests: not here."""
    if shutil.which("cc") or shutil.which("gcc"):
        assert native_fusion.available(), "a C compiler exists but ramvsnet.pointcloud._consistency was not built"


@pytest.fixture(scope="module")
def noisy_views(tmp_path_factory):
    """A sphere seen by 6 views with 0.4 % depth noise, holes, low-confidence patches and a corrupted view, so
    every branch of the check (outside the source, no depth under a neighbour, each level) is reached."""
    rig = make_rig(6, 40, 48)
    rng = np.random.default_rng(7)
    depths = rig.depths * rng.normal(1.0, 0.004, rig.depths.shape).astype(np.float32)
    depths[rng.uniform(size=depths.shape) < 0.05] = 0
    depths[3] = np.where(depths[3] > 0, depths[3] * rng.uniform(0.9, 1.1, depths[3].shape), 0).astype(np.float32)
    conf = rng.uniform(0.2, 1.0, depths.shape).astype(np.float32)
    root = write_run(tmp_path_factory.mktemp("native") / "run", rig, depths=depths.astype(np.float32),
                     confidences=conf)
    return load_run_views(RunFolder.open(root))


@needs_kernel
@pytest.mark.parametrize("config", [FusionConfig(min_views=2, num_sources=5, min_confidence=0.4),
                                    FusionConfig(min_views=3, num_sources=4, max_reproj_px=0.5, max_rel_depth=0.004),
                                    FusionConfig(dynamic=True, num_sources=5, min_confidence=0.0)],
                         ids=["static", "static-tight", "dynamic"])
def test_native_equals_the_torch_path(noisy_views, config) -> None:
    native = fuse_views(noisy_views, config, native=True)
    reference = fuse_views(noisy_views, config, native=False)
    checked = int((noisy_views.depths > 0).sum())
    differ = native.masks != reference.masks
    # the two differ only where a round trip lands within float32 rounding of a threshold
    assert differ.sum() <= max(2, 1e-3 * checked), differ.sum()
    assert 100 < reference.masks.sum() < 0.98 * checked  # a test that keeps some pixels and drops others
    both = native.masks & reference.masks
    np.testing.assert_allclose(native.depths[both], reference.depths[both], rtol=2e-5)
    assert (native.depths[~native.masks] == 0).all()
    if not differ.any():
        np.testing.assert_allclose(native.points, reference.points, atol=2e-3)
        np.testing.assert_array_equal(native.view_index, reference.view_index)
        np.testing.assert_array_equal(native.colors, reference.colors)


@needs_kernel
def test_views_with_too_few_sources_keep_nothing_on_both_paths(noisy_views) -> None:
    sources = [list(s[:1]) if i == 0 else list(s) for i, s in enumerate(noisy_views.sources)]
    sparse = replace(noisy_views, sources=sources)
    config = FusionConfig(min_views=2, num_sources=5)
    native = fuse_views(sparse, config, native=True)
    reference = fuse_views(sparse, config, native=False)
    assert not native.masks[0].any() and not reference.masks[0].any() and native.masks[1:].any()


@needs_kernel
def test_a_view_seen_by_exact_copies_keeps_its_depth() -> None:
    """Two identical cameras: pixels round-trip onto themselves and are kept with their own depth (but at the
    silhouette, where a rounding-size bilinear weight reaches a neighbour without depth)."""
    rig = make_rig(2, 24, 32)
    depth = rig.depths[0]
    k, e = rig.intrinsics[0], rig.extrinsics[0]
    levels = FusionConfig(min_views=1, num_sources=1).resolved_levels()
    result = native_fusion.check_view_native(depth, np.ones_like(depth), k, e, [depth], k[None], e[None],
                                             levels, 0.5, image=np.zeros((*depth.shape, 3), np.uint8))
    mask, fused = result.mask, result.depth
    assert len(result.points) == mask.sum()
    assert not mask[depth <= 0].any() and mask[depth > 0].mean() > 0.9
    np.testing.assert_allclose(fused[mask], depth[mask], rtol=1e-6)


@needs_kernel
def test_fusion_without_theta_never_imports_torch(tmp_path) -> None:
    rig = make_rig(4, 24, 32)
    root = write_run(tmp_path / "run", rig)
    code = ("import sys; from ramvsnet.pipeline import FuseConfig, fuse; "
            f"r = fuse({str(root)!r}, FuseConfig(min_views=2, progress=False)); "
            "assert len(r.cloud.points) > 0; print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr
