"""Worlds that wrap around (SPEC 2.8): a corridor whose ends meet, for a fundamental diagram or a ring road.

A `Periodic` names the wrapped axes and their ranges; `sfm.step`, `sfm.rollout` and `sfm.compute_forces` take
it as ``periodic=``. Neighbours are found across the seam through images: every agent within an interaction
range of an edge is copied once more, shifted by the period, for the neighbour searches of that step only
(O(N), about ``2 range / period`` of the agents per wrapped axis). Each image is its source agent: forces from
images are forces from the real agents at their nearest copies, and contact reads the source agent's
position plus the shift in every sub-step, so the images never move on their own. After the step every
position is wrapped back into its range, and its goal moves with it by the same multiple of the period
(the agent walks on toward the same image of its goal).

Obstacles are not copied: walls along a wrapped axis should run past both ends of the range by the
obstacle cut-off (3 m with the defaults), so that an agent near the seam feels the same walls on both sides.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Periodic:
    """Axes that wrap around: ``x=(x0, x1)`` and/or ``y=(y0, y1)``, each a half-open range ``[lo, hi)`` of
    period ``hi - lo``, m. Every world of a state wraps the same way (`sfm.State.worlds`).

    Each period must be at least twice the longest interaction range of the step (`reach`): the agent
    cut-off, 6 m with the defaults, so periods of at least 12 m.
    """

    x: tuple[float, float] | None = None
    y: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.x is None and self.y is None:
            raise ValueError("Periodic needs x=(lo, hi), y=(lo, hi) or both")
        for axis in ("x", "y"):
            span = getattr(self, axis)
            if span is None:
                continue
            try:
                lo, hi = (float(v) for v in span)
            except (TypeError, ValueError):
                raise ValueError(f"Periodic {axis} must be a pair (lo, hi) of numbers, got {span!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
                raise ValueError(f"Periodic {axis} must be finite with lo < hi, got {span!r}")
            object.__setattr__(self, axis, (lo, hi))

    @property
    def axes(self) -> tuple[tuple[int, float, float], ...]:
        """``(axis index, lo, period)`` of each wrapped axis."""
        return tuple((a, span[0], span[1] - span[0]) for a, span in enumerate((self.x, self.y)) if span is not None)

    def check_reach(self, reach: float) -> None:
        """Refuse periods shorter than ``2 reach``: an agent could then meet another one both directly and
        through an image, and feel it twice."""
        for a, _, period in self.axes:
            if period < 2.0 * reach:
                raise ValueError(f"the period along {'xy'[a]} ({period:g} m) is shorter than twice the step's "
                                 f"interaction range ({reach:g} m; Params.agent_cutoff): make it at least "
                                 f"{2.0 * reach:g} m or lower the cut-off")

    def wrap(self, positions: np.ndarray) -> np.ndarray:
        """``[N, 2]`` shifts, whole periods, that bring each position into the ranges (zero where it is in)."""
        shift = np.zeros_like(positions)
        for a, lo, period in self.axes:
            shift[:, a] = -np.floor((positions[:, a] - lo) / period) * period
        return shift

    def images(self, positions: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
        """The images of the agents within ``reach`` of an edge (positions inside the ranges): ``(source [G]
        int64 rows, shift [G, 2] m)``, an image's position being ``positions[source] + shift``; with both axes
        wrapped, the agents near a corner get a third image across it. The order is fixed (by axis offset,
        then row)."""
        offsets = []  # per wrapped axis: the shift, in periods, of each agent's image (-1, 0 or +1)
        for a, lo, period in self.axes:
            u = positions[:, a] - lo
            offsets.append((a, period, np.where(u < reach, 1, 0) - np.where(period - u < reach, 1, 0)))
        sources, shifts = [], []
        combos = [(1, 0), (0, 1), (1, 1)] if len(offsets) == 2 else [(1,)]
        for combo in combos:
            take = np.ones(len(positions), bool)
            for use, (_, _, o) in zip(combo, offsets):
                if use:
                    take &= o != 0
            rows = np.flatnonzero(take)
            shift = np.zeros((len(rows), 2))
            for use, (a, period, o) in zip(combo, offsets):
                if use:
                    shift[:, a] = o[rows] * period
            sources.append(rows)
            shifts.append(shift)
        return np.concatenate(sources).astype(np.int64), np.concatenate(shifts)


def check(periodic) -> Periodic | None:
    """``periodic`` as the engine takes it: a `Periodic` or None (a clear error otherwise)."""
    if periodic is not None and not isinstance(periodic, Periodic):
        raise ValueError(f"periodic must be an sfm.Periodic or None, got {type(periodic).__name__}")
    return periodic


def with_images(source: np.ndarray, values: np.ndarray, shift: np.ndarray | None = None) -> np.ndarray:
    """``values`` ``[N, ...]`` followed by the images' rows ``values[source]`` (plus ``shift`` for points)."""
    extra = values[source] if shift is None else values[source] + shift
    return np.ascontiguousarray(np.concatenate([values, extra]))
