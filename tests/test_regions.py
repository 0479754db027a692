"""The region vocabulary: ids, names, colours and the overlap rule (boundary wins)."""

from __future__ import annotations

import numpy as np
import pytest

from ramvsnet.regions import (
    BOUNDARY,
    MASKED_REGIONS,
    OTHER,
    PRECEDENCE,
    REGION_COLOURS,
    REGION_NAMES,
    REGIONS,
    TEXTURELESS,
    exclusive_masks,
    region_labels,
)


def test_ids_index_the_vocabulary() -> None:
    assert [r.id for r in REGIONS] == [0, 1, 2] and OTHER.id == 0
    assert REGION_NAMES == ("other", "boundary", "textureless")
    assert set(PRECEDENCE) == set(REGIONS) and PRECEDENCE[-1] is OTHER and OTHER not in MASKED_REGIONS
    assert REGION_COLOURS.shape == (3, 3) and REGION_COLOURS.dtype == np.uint8
    assert [tuple(c) for c in REGION_COLOURS] == [r.colour for r in REGIONS]
    assert len({r.colour for r in REGIONS}) == 3


def test_labels_and_exclusive_masks_apply_the_overlap_rule() -> None:
    rng = np.random.default_rng(0)
    boundary, textureless = rng.random((2, 20, 30)) < 0.4
    labels = region_labels(textureless, boundary, (20, 30))
    assert labels.dtype == np.uint8
    assert (labels[boundary] == BOUNDARY.id).all()
    assert (labels[textureless & ~boundary] == TEXTURELESS.id).all()
    assert (labels[~textureless & ~boundary] == OTHER.id).all()
    masks = exclusive_masks(textureless, boundary)
    assert list(masks) == [r.name for r in PRECEDENCE]
    assert (sum(m.astype(int) for m in masks.values()) == 1).all()  # a partition
    for region in REGIONS:
        np.testing.assert_array_equal(masks[region.name], labels == region.id)


def test_missing_masks_leave_other() -> None:
    assert (region_labels(None, None, (2, 3)) == OTHER.id).all()
    only_flat = region_labels(np.eye(3, dtype=bool), None, (3, 3))
    np.testing.assert_array_equal(only_flat, np.eye(3, dtype=np.uint8) * TEXTURELESS.id)
    with pytest.raises(ValueError, match="shape"):
        exclusive_masks(np.zeros((2, 2), bool), np.zeros((2, 3), bool))
