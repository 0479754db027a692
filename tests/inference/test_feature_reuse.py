"""The order of references and the kept features of ``infer`` (``ramvsnet/inference/feature_reuse.py``)."""

from __future__ import annotations

import itertools

from hypothesis import given, settings
from hypothesis import strategies as st

from ramvsnet.inference.feature_reuse import FeatureReuse, cache_capacity, feature_maps_computed, reference_order


def _computed(order: list[int], view_sets: dict[int, list[int]], capacity: int) -> int:
    return feature_maps_computed([view_sets[r] for r in order], capacity)


def _ring(n: int, views: int) -> dict[int, list[int]]:
    """References on a ring whose sources are their nearest neighbours, listed in a scrambled order."""
    return {r: [r] + [(r + d) % n for d in (1, -1, 2, -2)][: views - 1] for r in range(n)}


def test_order_follows_shared_views_and_keeps_every_reference_once() -> None:
    scrambled = [(7 * i) % 20 for i in range(20)]  # 0, 7, 14, 1, 8, ...: no two consecutive references are close
    view_sets = _ring(20, 5)
    order = reference_order(view_sets, scrambled)
    assert sorted(order) == list(range(20)) and order[0] == scrambled[0]
    capacity = cache_capacity(5)
    assert _computed(order, view_sets, capacity) <= 1.3 * 20  # about one new view per reference
    assert _computed(scrambled, view_sets, capacity) > 2.5 * 20  # the given order recomputes most views


def test_references_that_share_nothing_keep_the_given_order() -> None:
    view_sets = {r: [r, 100 + r] for r in (5, 3, 9)}
    assert reference_order(view_sets, [5, 3, 9]) == [5, 3, 9]


def test_belady_drops_the_view_used_again_last_and_views_never_used_again() -> None:
    reuse = FeatureReuse([[0, 1], [0, 2], [3, 1], [4, 2]], capacity=3)
    assert reuse.next_use(1, 0) == 2 and reuse.next_use(0, 1) == float("inf")
    # after step 1 with 0, 1, 2 kept: 0 is never used again; 1 (step 2) and 2 (step 3) fit
    assert reuse.evictions([0, 1, 2], 1) == [0]
    tight = FeatureReuse([[0, 1], [0, 2], [3, 1], [4, 2]], capacity=1)
    assert tight.evictions([0, 1, 2], 1) == [0, 2]  # 2 is used again after 1


@settings(max_examples=60, deadline=None)
@given(st.integers(4, 25), st.integers(2, 5), st.integers(0, 2**16))
def test_belady_never_computes_more_than_keeping_the_most_recent(n: int, views: int, seed: int) -> None:
    import random

    rng = random.Random(seed)
    view_sets = {r: [r] + rng.sample([v for v in range(n) if v != r], min(views, n) - 1) for r in range(n)}
    order = list(range(n))
    capacity = cache_capacity(views)
    lru_kept: list[int] = []
    lru = 0
    for r in order:
        for v in view_sets[r]:
            if v in lru_kept:
                lru_kept.remove(v)
            else:
                lru += 1
            lru_kept.append(v)
        lru_kept = lru_kept[-capacity:]
    assert _computed(order, view_sets, capacity) <= lru
    assert _computed(order, view_sets, capacity) >= len(set(itertools.chain(*view_sets.values())))


def test_the_count_keeps_at_most_the_capacity_and_a_budget_keeps_nothing() -> None:
    view_sets = [[0, 1, 2], [1, 2, 3], [0, 3, 4]]
    assert feature_maps_computed(view_sets, capacity=0) == 9  # nothing kept: every forward computes its own
    assert feature_maps_computed(view_sets, capacity=5) == 5  # each view once
    assert feature_maps_computed(view_sets, capacity=2) == 6  # 1, 2 kept for step 1, then 3 for step 2
    assert cache_capacity(5, stage_memory_mb=256.0) == 0 and cache_capacity(5) == 7
