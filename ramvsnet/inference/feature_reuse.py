"""Which references ``infer`` runs in which order, and which views' features it keeps between them.

Every reference's forward needs the features of its N views (itself and its first N − 1 pair.txt sources), and
each view is a source of several references, so computing them per forward computes each view's features about N
times. ``infer`` keeps them instead, at most :func:`cache_capacity` views at a time, and:

- runs the references in an order where consecutive ones share views (:func:`reference_order`: greedily the next
  reference sharing the most views with the last two; the depth of a reference does not depend on the order);
- evicts the kept view used again last, or never (Belády's rule, optimal for a known sequence of uses:
  :class:`FeatureReuse`).

On a 49-view DTU-like scene (``synth --rig dtu``, N = 5) this computes 1.5 feature maps per reference instead of
5 with room for N + 2 views; on an orbit about 1.1. The kept features cost memory (at 512×640 about 18 MB a view
in float32), so a run under a stage memory budget keeps none. ``python -m bench.feature_reuse`` times ``infer``
with and without them.
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping, Sequence

__all__ = ["FeatureReuse", "cache_capacity", "feature_maps_computed", "reference_order"]

#: Views kept beyond the N of one forward.
EXTRA_VIEWS = 2


def cache_capacity(num_views: int, stage_memory_mb: float | None = None) -> int:
    """The most views whose features ``infer`` keeps between forwards: one forward's N and :data:`EXTRA_VIEWS`;
    none under a stage memory budget (``--stage-memory-mb``), which asks for the least memory."""
    return 0 if stage_memory_mb is not None else num_views + EXTRA_VIEWS


def reference_order(view_sets: Mapping[int, Sequence[int]], references: Sequence[int]) -> list[int]:
    """``references`` reordered so that consecutive ones share views: starting from the first, the next is the
    remaining reference that shares the most views with the last two run (ties: the earliest in
    ``references``); where none shares any, the earliest remaining.

    Args:
        view_sets: each reference's view ids for its forward, the reference first.
        references: the references to run, in the user's order.
    """
    rank = {r: i for i, r in enumerate(references)}
    users: dict[int, list[int]] = {}
    for r in references:
        for v in view_sets[r]:
            users.setdefault(v, []).append(r)
    left = set(references)
    order: list[int] = []
    next_in_given = 0
    while left:
        recent = {v for r in order[-2:] for v in view_sets[r]}
        candidates = {r for v in recent for r in users.get(v, ()) if r in left}
        if candidates:
            chosen = max(candidates, key=lambda r: (len(recent.intersection(view_sets[r])), -rank[r]))
        else:
            while references[next_in_given] not in left:
                next_in_given += 1
            chosen = references[next_in_given]
        left.remove(chosen)
        order.append(chosen)
    return order


class FeatureReuse:
    """Which kept views to drop after each forward of a known sequence (Belády: the one used again last).

    Args:
        view_sets: the view ids of each forward, in the order they run.
        capacity: the most views kept between forwards.
    """

    def __init__(self, view_sets: Sequence[Sequence[int]], capacity: int) -> None:
        self.capacity = capacity
        self._uses: dict[int, list[int]] = {}
        for step, views in enumerate(view_sets):
            for v in views:
                self._uses.setdefault(v, []).append(step)

    def next_use(self, view_id: int, step: int) -> float:
        """The first forward after ``step`` that uses ``view_id``, or infinity."""
        uses = self._uses.get(view_id, [])
        i = bisect.bisect_right(uses, step)
        return uses[i] if i < len(uses) else float("inf")

    def evictions(self, kept: Sequence[int], step: int) -> list[int]:
        """The views of ``kept`` to drop once forward ``step`` has its features: those never used again, then
        the ones used again last, until at most ``capacity`` remain."""
        by_next_use = sorted(kept, key=lambda v: self.next_use(v, step), reverse=True)
        never = [v for v in by_next_use if self.next_use(v, step) == float("inf")]
        later = by_next_use[len(never):]
        return never + later[: max(0, len(later) - self.capacity)]


def feature_maps_computed(view_sets: Sequence[Sequence[int]], capacity: int) -> int:
    """How many views' features a run of the forwards ``view_sets`` (in order) computes when it keeps them as
    :class:`FeatureReuse` says, as ``infer`` does (without reuse: the sum of the set sizes)."""
    reuse = FeatureReuse(view_sets, capacity)
    kept: set[int] = set()
    computed = 0
    for step, views in enumerate(view_sets):
        computed += len(set(views) - kept)
        kept |= set(views)
        kept -= set(reuse.evictions(sorted(kept), step))
    return computed
