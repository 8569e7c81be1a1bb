"""Angle bins of the Social Force Representation (SPEC 2.6, paper eqs. 8-10).

A force belongs to bin ``i`` when its direction, measured from the agent's reference heading, lies in
``[2 pi i / M - pi / M, 2 pi i / M + pi / M)``; bin 0 is centred straight ahead, bins count
counter-clockwise. The kernels classify directions with a "diamond angle" (a monotonic, trig-free stand-in
for ``atan2``) against thresholds precomputed here, because an ``atan2`` per pair would dominate a step.
"""
from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always", error_model="numpy")
def diamond_angle(x, y):
    """A monotonic function of the angle of ``(x, y)`` in ``[0, 2 pi)``, with values in ``[0, 4)``.

    Written with selects rather than nested branches: force directions are unpredictable, and a
    mispredicted branch per pair costs more than the arithmetic.
    """
    t = y / (abs(x) + abs(y))
    sx = math.copysign(1.0, x)
    v = (1.0 - sx) + sx * t  # t for x >= 0, 2 - t for x < 0
    return v + 4.0 * (v < 0.0)  # the fourth quadrant wraps to [3, 4)


@njit(cache=True, inline="always", error_model="numpy")
def bin_of(lx, ly, thresholds):
    """Bin of a direction given in the heading frame; ``thresholds`` from :func:`bin_thresholds`."""
    a = diamond_angle(lx, ly)  # NaN for a zero vector, which then lands in bin 0
    m = thresholds.shape[0]
    c = 0
    for j in range(m):
        c += a >= thresholds[j]
    return c if c < m else 0  # c == m: the last boundary wraps to bin 0 (no integer division)


def bin_thresholds(n_bins: int) -> np.ndarray:
    """Diamond angles of the bin boundaries ``(2 j + 1) pi / M``, ``[M]`` ascending (read-only)."""
    if not isinstance(n_bins, int | np.integer) or isinstance(n_bins, bool) or n_bins < 1:
        raise ValueError(f"n_bins must be a positive integer, got {n_bins!r}")
    return _thresholds(int(n_bins))


@functools.lru_cache(maxsize=64)
def _thresholds(n_bins: int) -> np.ndarray:
    angles = (2 * np.arange(n_bins) + 1) * math.pi / n_bins
    out = np.array([diamond_angle(math.cos(a), math.sin(a)) for a in angles])
    out.flags.writeable = False
    return out


def reference_headings(
    velocities: np.ndarray, headings: np.ndarray | None, min_speed: float
) -> tuple[np.ndarray, np.ndarray]:
    """Unit heading vectors ``(cos [N], sin [N])`` of SPEC 2.6.

    The direction of the velocity when ``|v| >= min_speed``; otherwise the given heading (radians), or +x.
    """
    speed = np.hypot(velocities[:, 0], velocities[:, 1])
    moving = speed >= min_speed
    if headings is None:
        cos_h = np.ones(len(velocities))
        sin_h = np.zeros(len(velocities))
    else:
        cos_h = np.cos(headings)
        sin_h = np.sin(headings)
    safe = np.where(moving, speed, 1.0)
    cos_h = np.where(moving, velocities[:, 0] / safe, cos_h)
    sin_h = np.where(moving, velocities[:, 1] / safe, sin_h)
    return np.ascontiguousarray(cos_h), np.ascontiguousarray(sin_h)
