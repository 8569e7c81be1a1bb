"""Input checks shared by the public functions: precise errors before anything reaches a kernel."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


_F64, _I64 = np.dtype(np.float64), np.dtype(np.int64)


def ready(n: int, points_: tuple, per_agent_: tuple, kinds_: np.ndarray, n_kinds: int, worlds_, groups_) -> bool:
    """Whether a state's arrays already are what `points`, `per_agent`, `kinds`, `worlds` and `groups` would
    return: float64 ``[N, 2]`` (``points_``) and ``[N]`` (``per_agent_``, non-negative), int64 kinds in range,
    worlds >= 0 and groups >= -1 (or None), all C-contiguous and finite. Then a step can skip those checks,
    whose own path names what is wrong (about 13 µs for a step of a few agents against this one's 3)."""
    for a in points_:
        if type(a) is not np.ndarray or a.dtype != _F64 or a.shape != (n, 2) or not a.flags.c_contiguous:
            return False
    for a in per_agent_:
        if type(a) is not np.ndarray or a.dtype != _F64 or a.shape != (n,) or not a.flags.c_contiguous:
            return False
    ints = (kinds_,) + tuple(a for a in (worlds_, groups_) if a is not None)
    for a in ints:
        if type(a) is not np.ndarray or a.dtype != _I64 or a.shape != (n,) or not a.flags.c_contiguous:
            return False
    empty = np.empty(0, np.int64)
    return _ready_values(*points_, *per_agent_, kinds_, n_kinds, empty if worlds_ is None else worlds_,
                         empty if groups_ is None else groups_)


@njit(cache=True)
def _ready_values(positions, velocities, goals, desired, radius, kinds, n_kinds, worlds, groups):
    """`ready`'s values in one pass: finite points and speeds, non-negative speeds and radii, kinds in
    range, worlds >= 0, groups >= -1 (empty ``worlds`` / ``groups``: none)."""
    for p in range(positions.shape[0]):
        for a in range(2):
            if not (math.isfinite(positions[p, a]) and math.isfinite(velocities[p, a])
                    and math.isfinite(goals[p, a])):
                return False
        if not (math.isfinite(desired[p]) and math.isfinite(radius[p]) and desired[p] >= 0.0 and radius[p] >= 0.0):
            return False
        if kinds[p] < 0 or kinds[p] >= n_kinds:
            return False
    for w in worlds:
        if w < 0:
            return False
    for g in groups:
        if g < -1:
            return False
    return True


def first_bad_row(array: np.ndarray) -> int | None:
    """Index of the first row holding NaN or inf, or None."""
    if array.dtype == np.float64 and array.flags.c_contiguous and all_finite(array.reshape(-1)):
        return None  # the common case in one compiled pass: NumPy's isfinite + all cost 1.4 µs per array
    finite = np.isfinite(array)
    if finite.all():
        return None
    if array.ndim > 1:
        finite = finite.reshape(len(array), -1).all(axis=1)
    return int(np.flatnonzero(~finite)[0])


def points(name: str, value, n: int | None = None) -> np.ndarray:
    """A finite float64 ``[N, 2]`` array (C-contiguous); ``n`` fixes N when given."""
    try:
        array = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array of shape (N, 2): {exc}") from exc
    if array.ndim == 1 and array.size == 0:
        array = array.reshape(0, 2)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {array.shape}")
    if n is not None and len(array) != n:
        raise ValueError(f"{name} has {len(array)} rows but positions has {n}")
    row = first_bad_row(array)
    if row is not None:
        raise ValueError(f"{name} has NaN or inf at row {row}")
    return array


def per_agent(name: str, value, n: int, default: float, *, nonnegative: bool = True) -> np.ndarray:
    """A finite float64 ``[N]`` array from a scalar, an ``[N]`` array or None (-> ``default``)."""
    if value is None:
        return np.full(n, float(default))
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number or an array of shape (N,): {exc}") from exc
    if array.ndim == 0:
        array = np.full(n, float(array))
    if array.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {array.shape}")
    row = first_bad_row(array)
    if row is not None:
        raise ValueError(f"{name} has NaN or inf at row {row}")
    array = np.ascontiguousarray(array)
    if nonnegative and len(array) and extremes(array)[0] < 0:
        raise ValueError(f"{name} is negative at row {int(np.flatnonzero(array < 0)[0])}")
    return array


def kinds(value, n: int, n_kinds: int) -> np.ndarray:
    """An int64 ``[N]`` array of kinds in ``0 .. n_kinds - 1`` (None -> all 0)."""
    if value is None:
        return np.zeros(n, dtype=np.int64)
    array = np.asarray(value)
    if array.ndim == 0:
        array = np.full(n, array)
    if array.shape != (n,):
        raise ValueError(f"kinds must have shape ({n},), got {array.shape}")
    if array.dtype.kind not in "iub":
        if array.dtype.kind == "f" and np.all(np.isfinite(array)) and np.all(array == np.round(array)):
            array = array.astype(np.int64)
        else:
            raise ValueError(f"kinds must be integers (0 = person, 1 = robot), got dtype {array.dtype}")
    if array.dtype == np.int64:  # the common case, checked in one compiled pass
        array = np.ascontiguousarray(array)
        lo, hi = extremes(array) if len(array) else (0, 0)
        out_of_range = lo < 0 or hi >= n_kinds
    else:
        out_of_range = np.any((array < 0) | (array >= n_kinds))
    if out_of_range:
        bad = (array < 0) | (array >= n_kinds)
        row = int(np.flatnonzero(bad)[0])
        raise ValueError(f"kinds has {array[row]} at row {row}; valid kinds are 0 .. {n_kinds - 1}")
    return np.ascontiguousarray(array, dtype=np.int64)


def worlds(value, n: int) -> np.ndarray | None:
    """The world of each agent, int64 ``[N]`` >= 0 (any numbers: a caller's episode or sample numbers), or
    None for None (one world)."""
    return _numbers("worlds", value, n, 0, "one world number per agent", "is negative")


def groups(value, n: int) -> np.ndarray | None:
    """The group of each agent, int64 ``[N]``: any non-negative number names a group, -1 is nobody's; None for
    None (no groups)."""
    return _numbers("groups", value, n, -1, "a group number per agent, -1 for none", "is below -1 (-1: in no group)")


def _numbers(name: str, value, n: int, least: int, what: str, too_low: str) -> np.ndarray | None:
    """An int64 ``[N]`` array of numbers >= ``least`` (None for None), with errors naming ``name``."""
    if value is None:
        return None
    array = np.asarray(value)
    if array.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {array.shape}")
    if n and array.dtype.kind not in "iu":
        raise ValueError(f"{name} must be integers ({what}), got dtype {array.dtype}")
    array = np.ascontiguousarray(array, dtype=np.int64)
    if n and extremes(array)[0] < least:
        raise ValueError(f"{name} {too_low} at row {int(np.flatnonzero(array < least)[0])}")
    return array


# One compiled pass each, for the checks every step makes on every array (NumPy's reductions cost ~1 µs per
# call, and a step of a few agents checks a dozen arrays).
@njit(cache=True)
def all_finite(flat):
    """Whether every value of the 1-D float64 ``flat`` is finite."""
    for v in flat:
        if not math.isfinite(v):
            return False
    return True


@njit(cache=True)
def extremes(values):
    """``(smallest, largest)`` value of the non-empty 1-D ``values``."""
    lo = hi = values[0]
    for v in values:
        lo = min(lo, v)
        hi = max(hi, v)
    return lo, hi
