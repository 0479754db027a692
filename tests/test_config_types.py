"""The pipeline configs refuse values of the wrong type (as a library user may pass them) with InputError naming the
option, and keep accepting what they accepted: numpy numbers, ints for floats, str paths, "N1,N2,N3" planes."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

from ramvsnet.config_checks import check_field_types, check_value, field_types
from ramvsnet.errors import InputError
from ramvsnet.pipeline import EvalConfig, FuseConfig, InferConfig, MeshConfig

if TYPE_CHECKING:
    from ramvsnet.pointcloud.fusion import FusionConfig

WRONG_TYPES: list[tuple[Callable[[], object], str]] = [
    (lambda: InferConfig(num_views="5"), "--views"),
    (lambda: InferConfig(num_views=None), "--views"),
    (lambda: InferConfig(num_views=2.5), "--views"),
    (lambda: InferConfig(num_views=True), "--views"),
    (lambda: InferConfig(theta="0.5"), "--theta"),
    (lambda: InferConfig(max_size="640"), "--max-size"),
    (lambda: InferConfig(max_size=100.5), "--max-size"),
    (lambda: InferConfig(min_kept_mass="0.1"), "--min-kept-mass"),
    (lambda: InferConfig(weights=123), "--weights"),
    (lambda: InferConfig(model=3), "--model"),
    (lambda: InferConfig(views=0), "--only"),
    (lambda: InferConfig(views=["0", "1"]), "--only"),
    (lambda: InferConfig(views="01"), "--only"),
    (lambda: InferConfig(views=[1.5]), "--only"),
    (lambda: InferConfig(planes=64), "--planes"),
    (lambda: InferConfig(planes=[8.5, 4, 4]), "--planes"),
    (lambda: InferConfig(planes="64,32"), "--planes"),
    (lambda: InferConfig(save_volumes="no"), "--save-volumes"),
    (lambda: InferConfig(overwrite="no"), "--overwrite"),
    (lambda: InferConfig(progress="no"), "progress"),
    (lambda: FuseConfig(theta="0.5"), "--theta"),
    (lambda: FuseConfig(min_confidence="0.5"), "--conf"),
    (lambda: FuseConfig(min_views="3"), "--min-views"),
    (lambda: FuseConfig(min_views=2.5), "--min-views"),
    (lambda: FuseConfig(max_reproj_px="1"), "--reproj"),
    (lambda: FuseConfig(num_sources=None), "--sources"),
    (lambda: FuseConfig(num_sources=1.5, min_views=1), "--sources"),
    (lambda: FuseConfig(max_rel_depth=None), "--rel-depth"),
    (lambda: FuseConfig(dynamic="no"), "--dynamic"),
    (lambda: FuseConfig(progress="no"), "progress"),
    (lambda: MeshConfig(voxel="0.1"), "--voxel"),
    (lambda: MeshConfig(max_voxels="1000"), "--max-voxels"),
    (lambda: MeshConfig(max_voxels=None), "--max-voxels"),
    (lambda: MeshConfig(max_voxels=10.5), "--max-voxels"),
    (lambda: MeshConfig(smooth="1"), "--smooth"),
    (lambda: MeshConfig(smooth=None), "--smooth"),
    (lambda: MeshConfig(tsdf="no"), "tsdf"),
    (lambda: MeshConfig(all_pixels="no"), "--all-pixels"),
    (lambda: EvalConfig(tau="1"), "--tau"),
    (lambda: EvalConfig(tau=None), "--tau"),
    (lambda: EvalConfig(downsample="0.2"), "--downsample"),
    (lambda: EvalConfig(max_dist=[20]), "--max-dist"),
    (lambda: EvalConfig(gt=123), "--gt"),
    (lambda: EvalConfig(alignment=5), "--alignment"),
    (lambda: EvalConfig(thetas=0.5), "--theta"),
    (lambda: EvalConfig(thetas="0.5"), "--theta"),
    (lambda: EvalConfig(thetas=["a"]), "--theta"),
    (lambda: EvalConfig(ground_plane="0 0 1 0"), "--ground-plane"),
    (lambda: EvalConfig(progress="no"), "progress"),
]


@pytest.mark.parametrize(("build", "option"), WRONG_TYPES, ids=[f"{i}-{o}" for i, (_, o) in enumerate(WRONG_TYPES)])
def test_config_refuses_a_value_of_the_wrong_type(build: Callable[[], object], option: str) -> None:
    with pytest.raises(InputError) as error:
        build()
    assert error.value.source == option
    assert error.value.message.startswith(("must be", "needs"))


def test_messages_show_the_value_given() -> None:
    with pytest.raises(InputError, match=r"^--views: must be an integer, got '5'$"):
        InferConfig(num_views="5")
    with pytest.raises(InputError, match=r"^--only: must be a list or tuple of integers, got '0' in \['0', '1'\]$"):
        InferConfig(views=["0", "1"])


def test_the_runners_own_messages_are_kept() -> None:
    """Fields with their own checker keep its message (upscale, stage memory)."""
    with pytest.raises(InputError, match="must be an integer from 1 to 4"):
        InferConfig(upscale=2.5)
    with pytest.raises(InputError, match="must be a positive number of MiB"):
        InferConfig(stage_memory_mb=True)


def test_planes_accept_the_string_form_and_sequences() -> None:
    assert InferConfig(planes="64,32,8").planes == (64, 32, 8)
    assert InferConfig(planes=" 16, 8 ,4").planes == (16, 8, 4)
    assert InferConfig(planes=[8, 4, 4]).planes == (8, 4, 4)
    assert InferConfig(planes=np.array([8, 4, 4])).planes == (8, 4, 4)
    with pytest.raises(InputError, match="each stage needs 2 to 256 planes"):
        InferConfig(planes="1,4,4")


def test_numpy_numbers_ints_for_floats_and_str_paths_are_accepted() -> None:
    config = InferConfig(num_views=np.int64(3), theta=np.float32(0.5), max_size=np.int32(64), min_kept_mass=0,
                         views=np.array([2, 0]), weights="w.safetensors")
    assert config.views == (2, 0) and all(type(view) is int for view in config.views)
    assert config.weights == Path("w.safetensors")
    assert FuseConfig(theta=1, min_views=np.int64(2), max_reproj_px=2).min_views == 2
    assert MeshConfig(voxel=1, smooth=0, max_voxels=np.int64(1000)).voxel == 1
    evaluated = EvalConfig(gt="scene", tau=1, thetas=np.array([0.1, 1.0]), ground_plane=np.array([0, 0, 1, 0]))
    assert evaluated.gt == Path("scene") and evaluated.thetas == (0.1, 1.0)
    assert evaluated.ground_plane == (0.0, 0.0, 1.0, 0.0)


def test_infer_config_takes_a_torch_device() -> None:
    torch = pytest.importorskip("torch")
    assert InferConfig(device=torch.device("cpu")).device == torch.device("cpu")


def test_nan_is_left_to_the_range_checks() -> None:
    with pytest.raises(InputError, match=r"^--theta: must lie in \(0, 1\], got nan$"):
        FuseConfig(theta=float("nan"))


@dataclass(frozen=True)
class _Example:
    count: int = 1
    scale: float | None = None
    name: str = "x"
    fusion: FusionConfig | None = None  # imported for type checkers only: not checked
    mixed: str | tuple[int, ...] = "a"  # a union of several types: the config's own business
    pairs: tuple[float, float] = (0.0, 1.0)


def test_field_types_leaves_out_what_cannot_be_evaluated() -> None:
    hints = field_types(_Example())
    assert hints["count"] is int and "fusion" not in hints and set(hints) >= {"scale", "mixed", "pairs"}


def test_check_field_types_names_the_option_or_the_field() -> None:
    check_field_types(_Example(fusion=object(), mixed=(1, 2)), {})  # nothing checked on those two
    with pytest.raises(InputError) as error:
        check_field_types(_Example(count=1.0), {"count": "--count"})
    assert error.value.source == "--count"
    with pytest.raises(InputError) as error:
        check_field_types(_Example(pairs=(1.0, "2")), {})
    assert error.value.source == "pairs"
    check_field_types(_Example(count=1.0), {}, skip={"count"})


def test_check_value_on_optional_and_paths() -> None:
    check_value(None, int | None, "--n")
    check_value(Path("a"), Path, "--p")
    with pytest.raises(InputError, match="must be an integer, got None"):
        check_value(None, int, "--n")
    with pytest.raises(InputError, match="must be True or False"):
        check_value(1, bool, "--flag")


def test_a_stage_memory_budget_given_as_a_string_is_stored_as_a_number() -> None:
    """``--stage-memory-mb``'s checker takes "512" as the CLI does; the config keeps the number, not the string."""
    from ramvsnet.inference.config import InferenceConfig

    assert InferenceConfig(stage_memory_mb="512").stage_memory_mb == 512.0
    assert InferenceConfig().stage_memory_mb is None
