"""The MVS dataset: one item per (scene, reference view), as typed samples and batches.

Each item holds the reference view and ``num_views − 1`` source views from pair.txt, resized and cropped
together to a size the network takes (H, W multiples of 32), with exact intrinsics. Randomness (which sources
in training, where to crop) comes from a generator seeded by (seed, epoch, item index), so an item is the same
in every worker and every run, and changes with :meth:`MVSDataset.set_epoch`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from ramvsnet.data.batch import MVSBatch
from ramvsnet.data.scene_folder import SceneFolder, SceneView
from ramvsnet.data.transforms import (
    SIZE_MULTIPLE,
    ViewArrays,
    center_crop_origin,
    crop_view,
    fit_to_multiple,
    random_crop_origin,
    resize_cover,
    resize_view,
)
from ramvsnet.errors import InputError

__all__ = ["DatasetConfig", "MVSDataset", "MVSSample", "collate_samples", "require_valid_depth", "select_sources"]

#: Extra seed word of the generator that draws an item's view count (``DatasetConfig.min_views``).
_VIEW_COUNT_STREAM = 0x5649_4557


@dataclass(frozen=True)
class DatasetConfig:
    """How items are built.

    Attributes:
        num_views: views per item N ≥ 2 (reference + N − 1 sources).
        height, width: target size (both or neither; multiples of 32). Each view is scaled uniformly to the
            smallest size covering the target, then cropped: at random in "train" mode (one window for all
            views of an item), centred in "test" mode. Without a target the whole view is kept: scaled so its
            longer side is at most ``max_size``, then each side rounded to a multiple of 32.
        max_size: longest side in pixels when no target is given (never enlarges); None = native size.
        mode: "train" (random sources and crops; GT depth required) or "test" (deterministic).
        source_candidates: in "train" mode draw the N − 1 sources at random from the best k of pair.txt (kept
            in pair.txt order); None = always the best N − 1 (as CasMVSNet trains). Ignored in "test" mode.
        max_zoom: scale augmentation in "train" mode (≥ 1): the covering size is enlarged by a zoom drawn
            log-uniformly from [1, max_zoom] (capped where the view would be enlarged past its native size)
            before the random crop, so the network also sees objects larger in pixels and wider disparities,
            as at higher inference resolutions. 1 = off (the crop always covers as much of the view as fits).
        seed: base seed of the per-item generators.
        min_views: in "train" mode each item's N is drawn uniformly from [min_views, num_views] (its own
            generator, so the sources and crops drawn are those of the N = num_views item, cut short), e.g. a
            two-view stereo pair and a five-view DTU set in one training run; None = always ``num_views``.
            :func:`collate_samples` trims a batch to its smallest N. Ignored in "test" mode.
    """

    num_views: int = 5
    height: int | None = None
    width: int | None = None
    max_size: int | None = None
    mode: Literal["train", "test"] = "test"
    source_candidates: int | None = None
    max_zoom: float = 1.0
    seed: int = 0
    min_views: int | None = None

    def __post_init__(self) -> None:
        if self.num_views < 2:
            raise InputError("--views", "", f"needs at least 2 views (reference + source), got {self.num_views}")
        if self.min_views is not None and not 2 <= self.min_views <= self.num_views:
            raise InputError("min_views", "", f"must lie in [2, num_views = {self.num_views}], got {self.min_views}")
        if (self.height is None) != (self.width is None):
            raise InputError("--height" if self.height is None else "--width", "",
                             "give both --height and --width, or neither")
        for name, value in (("--height", self.height), ("--width", self.width)):
            if value is not None and (value <= 0 or value % SIZE_MULTIPLE):
                raise InputError(name, "", f"must be a positive multiple of {SIZE_MULTIPLE}, got {value}")
        if self.max_size is not None and self.max_size < SIZE_MULTIPLE:
            raise InputError("--max-size", "", f"must be at least {SIZE_MULTIPLE}, got {self.max_size}")
        if self.mode not in ("train", "test"):
            raise InputError("mode", "", f"must be 'train' or 'test', got {self.mode!r}")
        if not self.max_zoom >= 1.0:
            raise InputError("max_zoom", "", f"must be at least 1, got {self.max_zoom}")
        if self.source_candidates is not None and self.source_candidates < self.num_views - 1:
            raise InputError("source_candidates", "", f"must be ≥ num_views − 1 = {self.num_views - 1}, "
                                                      f"got {self.source_candidates}")


@dataclass
class MVSSample:
    """One item, no batch dimension. View 0 is the reference.

    Attributes:
        images: (V, 3, H, W) float32 RGB in [0, 1].
        intrinsics: (V, 3, 3) float32 pixel intrinsics of these images.
        extrinsics: (V, 4, 4) float32 world→camera, scene units.
        depth_min, depth_max: () float32 depth range of the reference cam, scene units.
        depth_gt: (H, W) float32 reference GT depth, 0 where unknown; None without GT.
        mask: (H, W) bool, True where ``depth_gt`` is valid (> 0 and finite); None without GT.
        textureless, boundary: (H, W) bool region masks of the reference, or None.
        scene: the scene name.
        view_ids: (V,) int64 view ids.
    """

    images: Tensor
    intrinsics: Tensor
    extrinsics: Tensor
    depth_min: Tensor
    depth_max: Tensor
    depth_gt: Tensor | None
    mask: Tensor | None
    textureless: Tensor | None
    boundary: Tensor | None
    scene: str
    view_ids: Tensor


def select_sources(sources: Sequence[int], count: int, candidates: int | None,
                   rng: np.random.Generator | None) -> list[int]:
    """Pick ``count`` source ids from a pair.txt list (best first).

    Without ``rng`` (or ``candidates``) the best ``count`` are taken; with both, ``count`` are drawn without
    replacement from the best ``candidates`` and kept in pair.txt order. When fewer than ``count`` sources
    exist, the available ones are cycled in order (best first) to fill the item, so every item has N views;
    a repeated source adds no new evidence and counts twice in the cost. No source at all: ValueError
    (:class:`MVSDataset` reports it earlier as an InputError).
    """
    if not sources:
        raise ValueError("no source views")
    pool = list(sources)
    if rng is not None and candidates is not None and len(pool) > count:
        top = pool[:candidates]
        picked = np.sort(rng.choice(len(top), size=count, replace=False))
        return [top[i] for i in picked]
    return [pool[i % len(pool)] for i in range(count)]


class MVSDataset(Dataset):
    """Items (scene, reference view) over scene folders (and DTU's (scan, light) folders).

    Args:
        scenes: validated scenes (:func:`load_scene_folder`, :func:`load_dtu_training`).
        config: :class:`DatasetConfig`.
        reference_views: optional subset of reference view ids per scene name (default: every view).

    Raises:
        InputError: "train" mode on a scene without GT depth for every view; a reference view without sources;
            in "train" mode, when an item is read, a reference GT depth map without any valid pixel
            (:func:`require_valid_depth`).

    In "train" mode call :meth:`set_epoch` before each epoch (with ``persistent_workers=False``, the default,
    workers get the updated copy; with persistent workers they keep the epoch they started with).
    """

    def __init__(self, scenes: Sequence[SceneFolder], config: DatasetConfig,
                 reference_views: dict[str, Sequence[int]] | None = None) -> None:
        self.scenes = list(scenes)
        self.config = config
        self.epoch = 0
        self.items: list[tuple[int, int]] = []
        for index, scene in enumerate(self.scenes):
            if config.mode == "train" and not scene.has_depths:
                missing = next(v for v in scene.views.values() if v.depth_path is None)
                raise InputError(scene.root, "depths", f"training needs GT depth for every view; view "
                                                       f"{missing.view_id} of {scene.name} has none")
            refs = scene.view_ids if reference_views is None else reference_views.get(scene.name, [])
            for ref in refs:
                if ref not in scene.pairs:
                    raise InputError(scene.root, f"view {ref}", f"not a view of {scene.name}")
                if not scene.pairs[ref]:
                    raise InputError(scene.root / "pair.txt", f"view {ref}", "has no source views")
                self.items.append((index, ref))

    def __len__(self) -> int:
        return len(self.items)

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch whose random sources and crops :meth:`__getitem__` returns."""
        self.epoch = int(epoch)

    def _rng(self, index: int) -> np.random.Generator | None:
        if self.config.mode != "train":
            return None
        return np.random.default_rng([self.config.seed, self.epoch, index])

    def view_ids(self, index: int) -> list[int]:
        """Reference and source view ids of item ``index`` (for the current epoch)."""
        return self._view_ids(index, self._rng(index))

    def _view_ids(self, index: int, rng: np.random.Generator | None) -> list[int]:
        scene_index, ref = self.items[index]
        sources = [s for s, _ in self.scenes[scene_index].pairs[ref]]
        chosen = select_sources(sources, self.config.num_views - 1, self.config.source_candidates, rng)
        return [ref, *chosen[:self._item_views(index) - 1]]

    def _item_views(self, index: int) -> int:
        """N of item ``index`` this epoch: ``num_views``, or drawn from [min_views, num_views] in "train" mode."""
        config = self.config
        if config.mode != "train" or config.min_views is None or config.min_views == config.num_views:
            return config.num_views
        stream = np.random.default_rng([config.seed, self.epoch, index, _VIEW_COUNT_STREAM])
        return int(stream.integers(config.min_views, config.num_views + 1))

    def __getitem__(self, index: int) -> MVSSample:
        rng = self._rng(index)
        scene_index, _ = self.items[index]
        scene = self.scenes[scene_index]
        ids = self._view_ids(index, rng)
        arrays = []
        for position, view_id in enumerate(ids):
            view = scene.views[view_id]
            is_ref = position == 0
            arrays.append(ViewArrays(image=view.load_image(), intrinsic=np.array(view.cam.intrinsic),
                                     depth=view.load_depth() if is_ref else None,
                                     textureless=view.load_textureless() if is_ref else None,
                                     boundary=view.load_boundary() if is_ref else None))
        if self.config.mode == "train":
            require_valid_depth(scene.views[ids[0]], arrays[0].depth)
        arrays = self._fit(arrays, scene.image_size, rng)
        ref_view, ref = scene.views[ids[0]], arrays[0]
        depth_min, depth_max = ref_view.cam.depth_range
        depth_gt = mask = None
        if ref.depth is not None:
            mask_np = np.isfinite(ref.depth) & (ref.depth > 0)
            depth_gt = torch.from_numpy(np.where(mask_np, ref.depth, 0.0).astype(np.float32))
            mask = torch.from_numpy(mask_np)
        images = np.stack([a.image for a in arrays]).astype(np.float32) / 255.0
        return MVSSample(
            images=torch.from_numpy(images).permute(0, 3, 1, 2).contiguous(),
            intrinsics=torch.from_numpy(np.stack([a.intrinsic for a in arrays]).astype(np.float32)),
            extrinsics=torch.from_numpy(np.stack([scene.views[i].cam.extrinsic for i in ids]).astype(np.float32)),
            depth_min=torch.tensor(depth_min, dtype=torch.float32),
            depth_max=torch.tensor(depth_max, dtype=torch.float32),
            depth_gt=depth_gt,
            mask=mask,
            textureless=None if ref.textureless is None else torch.from_numpy(ref.textureless),
            boundary=None if ref.boundary is None else torch.from_numpy(ref.boundary),
            scene=scene.name,
            view_ids=torch.tensor(ids, dtype=torch.int64),
        )

    def _fit(self, arrays: list[ViewArrays], size: tuple[int, int],
             rng: np.random.Generator | None) -> list[ViewArrays]:
        config = self.config
        if config.height is None or config.width is None:
            out_h, out_w = fit_to_multiple(size, config.max_size)
            return [resize_view(a, out_h, out_w) for a in arrays]
        target = (config.height, config.width)
        cover = resize_cover(size, target)
        if rng is not None:
            if config.max_zoom > 1.0:
                cover = _zoomed(cover, size, float(np.exp(rng.uniform(0.0, np.log(config.max_zoom)))))
            top, left = random_crop_origin(rng, cover, target)
        else:
            top, left = center_crop_origin(cover, target)
        return [crop_view(resize_view(a, *cover), top, left, *target) for a in arrays]


def require_valid_depth(view: SceneView, depth: np.ndarray | None) -> None:
    """InputError naming the view's GT depth file when ``depth`` (its map on the image grid, 0 where unknown) has
    no valid pixel: training on it would give a loss of 0 and teach nothing.

    The training dataset calls it on the full map of each reference view it reads, before the crop (a crop may
    legitimately miss the GT), so the check costs no extra read: a large dataset is not scanned up front, and a
    bad map stops the run the first time it is used.
    """
    if depth is not None and not np.any(depth > 0):
        source = view.depth_path if view.depth_path is not None else f"view {view.view_id}"
        raise InputError(source, "depth", "has no valid GT pixel (every value is 0, negative, NaN or masked out); "
                                          "training needs GT depth in every view")


def _zoomed(cover: tuple[int, int], native: tuple[int, int], zoom: float) -> tuple[int, int]:
    """``cover`` (H, W) enlarged uniformly by ``zoom``, but never past the larger of ``native`` and ``cover``."""
    limit = max(1.0, min(native[0] / cover[0], native[1] / cover[1]))
    zoom = min(zoom, limit)
    return max(cover[0], round(cover[0] * zoom)), max(cover[1], round(cover[1] * zoom))


def _stack_optional(values: list[Tensor | None], fill: float | bool) -> Tensor | None:
    if all(v is None for v in values):
        return None
    shape = next(v for v in values if v is not None).shape
    dtype = next(v for v in values if v is not None).dtype
    return torch.stack([torch.full(shape, fill, dtype=dtype) if v is None else v for v in values])


def collate_samples(samples: list[MVSSample]) -> MVSBatch:
    """Stack samples (same H, W) into an :class:`MVSBatch`.

    Samples with more views than the batch's smallest V (``DatasetConfig.min_views``) keep their reference and
    first sources. When only some samples have GT depth, the others get depth 0 and mask False.
    """
    views = min(s.images.shape[0] for s in samples)
    samples = [s if s.images.shape[0] == views else _first_views(s, views) for s in samples]
    return MVSBatch(
        images=torch.stack([s.images for s in samples]),
        intrinsics=torch.stack([s.intrinsics for s in samples]),
        extrinsics=torch.stack([s.extrinsics for s in samples]),
        depth_min=torch.stack([s.depth_min for s in samples]),
        depth_max=torch.stack([s.depth_max for s in samples]),
        depth_gt=_stack_optional([s.depth_gt for s in samples], 0.0),
        mask=_stack_optional([s.mask for s in samples], False),
        scene=[s.scene for s in samples],
        view_ids=torch.stack([s.view_ids for s in samples]),
    )


def _first_views(sample: MVSSample, views: int) -> MVSSample:
    """``sample`` with only its reference and first ``views − 1`` sources."""
    return replace(sample, images=sample.images[:views], intrinsics=sample.intrinsics[:views],
                   extrinsics=sample.extrinsics[:views], view_ids=sample.view_ids[:views])
