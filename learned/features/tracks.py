"""SoFGAN inputs for tracked people: the features of `learned.features.dataset`, for any scene.

`scene_features` takes the recent positions of everybody in a scene on the dataset's 0.4 s grid (a position
array with a validity mask; the last step is "now") plus, optionally, robots and static obstacles, and
returns the SPEC 6 inputs of the tracks to predict, computed exactly as `learned.features.dataset` computes them for
a dataset window (the tests hold the two equal on ZARA1's test windows):

* velocities are backward differences over one 0.4 s step, zero where the agent was not observed at the
  step before (SPEC 4); the column before the 8 observed steps, when given, supplies the velocity of the
  first one;
* ``R_p`` at each observed step is one `sfm.compute_forces` call (heading-frame bins, M = 4) over EVERY
  agent observed at that step: all tracks (also those too short to predict, and those no longer seen) and
  the robots (kind 1: they exert the person <- robot forces of SPEC 2.4; nobody predicts them);
* ``X_rel``, ``F_total_obs``, ``X_r``, ``desired_speed`` and ``f_goal`` come from the same code as the
  dataset's (`learned.features.inputs.assemble`).

Tracks with fewer than 8 observations are padded to 8 steps before the first one (``padding``):

* ``"cv"`` (default): constant velocity backwards, with the displacement of the first two observations;
  ``R_p`` of the padded steps repeats the first observed step's. The padded track looks like a pedestrian
  walking in at constant speed, which is what the network saw in training (docs/predictor.md measures the
  choice on ZARA1);
* ``"still"``: standing at the first observed position, zero velocity and zero ``R_p`` before it.

A gap inside a track (a missed detection between two observations) is filled by linear interpolation first
and then counts as observed, for the track's own inputs and as an agent of that step. A track needs at least
2 observations and must be observed at the last step to be predicted; longer histories are cut to the last
8 steps (plus the one before, for the first velocity).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np

import sfm
from learned.features.inputs import N_BINS, Features, assemble
from learned.protocol.data import DT, OBS_LEN

Padding = Literal["cv", "still"]
PADDINGS: Final = ("cv", "still")
MIN_OBSERVATIONS: Final = 2  # fewer observed steps give no velocity: not predicted


class StepForces:
    """The engine's bins of earlier steps, reused where a step's agents are the same (an online tracker).

    `scene_features` makes one `sfm.compute_forces` call per observed step. In a stream of frames, 7 of
    the 8 steps of a call were already computed at the previous frame. Given this cache, a step whose
    engine inputs are bit-identical to one seen before takes its bins from the cache instead: the same
    positions, velocities and kinds of every agent present, in the same order, with the same obstacles,
    parameters and M. The result is exactly the engine's. A step whose inputs changed (a gap filled
    later, a track that left) is computed again.

    Args:
        capacity: steps kept (the newest; default 2 x 9, two frames' windows).

    Attributes:
        hits, misses: steps taken from the cache and steps computed, since it was made.
    """

    def __init__(self, capacity: int = 2 * (OBS_LEN + 1)) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.hits = 0
        self.misses = 0
        self._context: tuple | None = None
        self._steps: dict[bytes, tuple[tuple[np.ndarray, ...], np.ndarray, np.ndarray]] = {}

    def bins(self, agents: np.ndarray, velocities: np.ndarray, kinds: np.ndarray, obstacles, params,
             n_bins: int) -> tuple[np.ndarray, np.ndarray]:
        """``(agent_bins, obstacle_bins)`` of `sfm.compute_forces` on this step, from the cache or computed."""
        context = (obstacles, params, n_bins)
        if self._context is None or any(a is not b for a, b in zip(context, self._context)):
            self._steps.clear()  # other obstacles or parameters: nothing cached applies
            self._context = context
        inputs = (np.ascontiguousarray(agents), np.ascontiguousarray(velocities), np.ascontiguousarray(kinds))
        key = hashlib.blake2b(b"".join(a.tobytes() for a in inputs), digest_size=16).digest()
        hit = self._steps.get(key)
        if hit is not None and all(a.shape == b.shape and np.array_equal(a, b) for a, b in zip(hit[0], inputs)):
            self.hits += 1
            self._steps[key] = self._steps.pop(key)  # newest last
            return hit[1], hit[2]
        self.misses += 1
        forces = sfm.compute_forces(agents, velocities, agents, obstacles=obstacles, params=params, kinds=kinds,
                                    n_bins=n_bins, bin_frame="heading")
        self._steps[key] = (tuple(a.copy() for a in inputs), forces.agent_bins, forces.obstacle_bins)
        while len(self._steps) > self.capacity:
            del self._steps[next(iter(self._steps))]
        return forces.agent_bins, forces.obstacle_bins


@dataclass(frozen=True, eq=False)
class SceneFeatures:
    """Inputs of the P tracks to predict, and where they came from.

    Attributes:
        features: `learned.features.inputs.Features` of the P tracks (one window; ``g_r_GT`` is zero: unknown).
        rows: ``[P]`` int64, the rows of the input arrays that these are.
        last_pos: ``[P, 2]`` m, position at the last step (now).
        observed: ``[P]`` int64, observed steps among the last ``obs_len`` (after filling gaps); the rest
            were padded.
    """

    features: Features
    rows: np.ndarray
    last_pos: np.ndarray
    observed: np.ndarray


def _check(name: str, positions, valid, steps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``[N, S, 2]`` float64 positions and ``[N, S]`` bool mask; entries outside the mask may hold anything."""
    try:
        pos = np.array(positions, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array of shape (N, S, 2): {exc}") from exc
    if pos.ndim != 3 or pos.shape[2] != 2:
        raise ValueError(f"{name} must have shape (N, S, 2), got {pos.shape}")
    if steps is not None and pos.shape[1] != steps:
        raise ValueError(f"{name} has {pos.shape[1]} steps, expected {steps} (the steps of the history)")
    if valid is None:
        mask = np.ones(pos.shape[:2], dtype=bool)
    else:
        mask = np.asarray(valid)
        if mask.shape != pos.shape[:2]:
            raise ValueError(f"the mask of {name} has shape {mask.shape}, expected {pos.shape[:2]}")
        if mask.dtype != bool:
            raise ValueError(f"the mask of {name} must be boolean, got dtype {mask.dtype}")
    bad = mask & ~np.isfinite(pos).all(axis=2)
    if bad.any():
        row, step = np.argwhere(bad)[0]
        raise ValueError(f"{name} has NaN or inf at row {row}, step {step} (mark missing observations in the mask)")
    pos = np.where(mask[..., None], pos, 0.0)
    return pos, mask.copy()


def fill_gaps(positions: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fill gaps between two observations of a track by linear interpolation in time.

    Args:
        positions: ``[N, S, 2]`` m (values outside ``valid`` are ignored).
        valid: ``[N, S]`` bool.

    Returns:
        positions and mask with every step between a track's first and last observation observed.
    """
    N, S = valid.shape
    idx = np.arange(S)
    first = np.where(valid.any(1), valid.argmax(1), S)
    last = np.where(valid.any(1), S - 1 - valid[:, ::-1].argmax(1), -1)
    inside = (idx >= first[:, None]) & (idx <= last[:, None])
    gaps = inside & ~valid
    if not gaps.any():
        return positions, valid
    # For each step: the nearest observed step at or before it and at or after it (vectorised over tracks).
    before = np.maximum.accumulate(np.where(valid, idx, -1), axis=1)
    after = np.minimum.accumulate(np.where(valid, idx, S)[:, ::-1], axis=1)[:, ::-1]
    r, s = np.nonzero(gaps)
    a, b = before[r, s], after[r, s]
    w = ((s - a) / (b - a))[:, None]
    out = positions.copy()
    out[r, s] = (1.0 - w) * positions[r, a] + w * positions[r, b]
    return out, valid | gaps


def scene_features(
    positions: np.ndarray,
    valid: np.ndarray | None = None,
    *,
    targets: np.ndarray | None = None,
    robots: np.ndarray | None = None,
    robot_valid: np.ndarray | None = None,
    obstacles: sfm.Obstacles | None = None,
    params: sfm.Params | None = None,
    padding: Padding = "cv",
    obs_len: int = OBS_LEN,
    n_bins: int = N_BINS,
    cache: StepForces | None = None,
) -> SceneFeatures:
    """SoFGAN inputs of the tracks of one scene (module docstring).

    Args:
        positions: ``[N, S, 2]`` m, the tracks on the 0.4 s grid, step ``S - 1`` = now.
        valid: ``[N, S]`` bool, which entries are observations (None: all).
        targets: ``[N]`` bool, the tracks to predict among those that can be (None: all that can be).
        robots: ``[R, S, 2]`` m, robots on the same grid (agents of kind 1), or None.
        robot_valid: ``[R, S]`` bool (None: all).
        obstacles: static obstacles, or None.
        params: engine parameters (``sfm.Params()``).
        padding: ``"cv"`` or ``"still"``, for tracks with fewer than ``obs_len`` observations.
        obs_len: observed steps the network reads (8).
        n_bins: M.
        cache: reuse the bins of steps computed by earlier calls with the same cache (`StepForces`); the
            result is the same.

    Returns:
        The `SceneFeatures` of every track that is observed now, has at least 2 observations and is a
        target; P may be 0.

    Raises:
        ValueError: bad shapes, NaN/inf in an observation, an unknown padding.
    """
    if padding not in PADDINGS:
        raise ValueError(f"padding must be one of {PADDINGS}, got {padding!r}")
    params = sfm.DEFAULT_PARAMS if params is None else params
    pos, mask, rpos, rmask, targets = _check_scene(positions, valid, targets, robots, robot_valid)
    # Keep the last obs_len steps and the one before (its only use: the velocity of the first of them).
    pos, mask = fill_gaps(*_last_steps(pos, mask, obs_len + 1))
    rpos, rmask = fill_gaps(*_last_steps(rpos, rmask, obs_len + 1))
    vel, rvel = _velocities(pos, mask), _velocities(rpos, rmask)
    observed = mask[:, 1:].sum(axis=1)  # among the obs_len steps the network reads
    chosen = mask[:, -1] & (observed >= MIN_OBSERVATIONS)
    if targets is not None:
        chosen &= targets
    rows = np.flatnonzero(chosen)
    R_p = _social_bins(rows, (pos, mask, vel), (rpos, rmask, rvel), obstacles, params, n_bins, cache)
    obs, velocity, R_p = _pad_short_tracks(pos[rows, 1:].copy(), vel[rows, 1:].copy(), R_p, observed[rows], padding)
    # The dataset's definitions, from the same code; the future is unknown (g_r_GT zero).
    features = assemble(obs, velocity, R_p, params, final=None, seq_start_end=np.array([[0, len(rows)]], np.int64),
                        ped_ids=rows.astype(np.int64), frames=np.zeros((1, obs_len + 1), np.int64))
    return SceneFeatures(features=features, rows=rows, last_pos=pos[rows, -1].copy(),
                         observed=observed[rows].astype(np.int64))


def _check_scene(positions, valid, targets, robots, robot_valid
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """The checked history ``[N, S, 2]`` and mask, robots ``[R, S, 2]`` and mask (R = 0 without robots), and
    targets ``[N]`` bool or None (see `scene_features`)."""
    pos, mask = _check("history", positions, valid)
    N, S = mask.shape
    if S < 1:
        raise ValueError("history has no steps")
    if robots is None:
        rpos, rmask = np.zeros((0, S, 2)), np.zeros((0, S), bool)
    else:
        rpos, rmask = _check("robots", robots, robot_valid, S)
    if targets is not None:
        targets = np.asarray(targets)
        if targets.shape != (N,) or targets.dtype != bool:
            raise ValueError(f"targets must be a boolean array of shape ({N},), got {targets.dtype} {targets.shape}")
    return pos, mask, rpos, rmask, targets


def _last_steps(pos: np.ndarray, mask: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The last ``steps`` steps of ``pos [N, S, 2]`` and ``mask [N, S]``, unobserved steps prepended if S is
    shorter."""
    N, S = mask.shape
    if S >= steps:
        return pos[:, -steps:], mask[:, -steps:]
    pad = steps - S
    return (np.concatenate([np.zeros((N, pad, 2)), pos], axis=1),
            np.concatenate([np.zeros((N, pad), bool), mask], axis=1))


def _velocities(pos: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``[N, S, 2]`` m/s backward differences, zero at step 0 and where the step before is not observed
    (SPEC 4: zero after an absence)."""
    vel = np.zeros_like(pos)
    both = mask[:, 1:] & mask[:, :-1]
    vel[:, 1:] = np.where(both[..., None], (pos[:, 1:] - pos[:, :-1]) / DT, 0.0)
    return vel


def _social_bins(rows: np.ndarray, people: tuple, robots: tuple, obstacles: sfm.Obstacles | None,
                 params: sfm.Params, n_bins: int, cache: StepForces | None = None) -> np.ndarray:
    """``R_p [P, T, 2, M, 2]`` of the tracks ``rows``: one engine call per observed step over everybody present
    then (``people`` and ``robots`` are ``(positions, mask, velocities)`` over the T + 1 kept steps)."""
    pos, mask, vel = people
    rpos, rmask, rvel = robots
    N, P, obs_len = len(pos), len(rows), pos.shape[1] - 1
    R_p = np.zeros((P, obs_len, 2, n_bins, 2))  # rows in the order of `rows`
    kinds_all = np.concatenate([np.zeros(N, np.int64), np.ones(len(rpos), np.int64)])
    slot_of_row = np.full(N, -1)
    slot_of_row[rows] = np.arange(P)
    for t in range(obs_len):
        s = t + 1
        present = np.flatnonzero(mask[:, s])
        rpresent = np.flatnonzero(rmask[:, s])
        wanted = present[slot_of_row[present] >= 0]
        if len(wanted) == 0:
            continue
        agents = np.concatenate([pos[present, s], rpos[rpresent, s]])
        agent_vel = np.concatenate([vel[present, s], rvel[rpresent, s]])
        kinds = np.concatenate([kinds_all[present], kinds_all[N + rpresent]])
        # Goals are irrelevant for the bins (as in learned.features.dataset.frame_forces): on-goal agents.
        if cache is None:
            forces = sfm.compute_forces(agents, agent_vel, agents, obstacles=obstacles, params=params, kinds=kinds,
                                        n_bins=n_bins, bin_frame="heading")
            agent_bins, obstacle_bins = forces.agent_bins, forces.obstacle_bins
        else:
            agent_bins, obstacle_bins = cache.bins(agents, agent_vel, kinds, obstacles, params, n_bins)
        where = np.searchsorted(present, wanted)
        R_p[slot_of_row[wanted], t, 0] = agent_bins[where]
        R_p[slot_of_row[wanted], t, 1] = obstacle_bins[where]
    return R_p


def _pad_short_tracks(obs: np.ndarray, velocity: np.ndarray, R_p: np.ndarray, n_obs: np.ndarray, padding: Padding
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tracks' positions ``[P, T, 2]``, velocities and ``R_p``, padded (in place) before the first
    observation of tracks with fewer than T (see the module docstring)."""
    obs_len = obs.shape[1]
    first = obs_len - n_obs  # index of the first observed step (gaps are filled: observed = contiguous)
    short = np.flatnonzero(first > 0)
    if len(short) == 0:
        return obs, velocity, R_p
    f = first[short]
    x0 = obs[short, f]
    idx = np.arange(obs_len)
    before = idx[None, :] < f[:, None]  # [p, T]
    if padding == "cv":
        d = obs[short, f + 1] - x0  # displacement of the first two observations, m per step
        back = (f[:, None] - idx[None, :])[..., None]  # steps before the first observation
        filled = x0[:, None, :] - back * d[:, None, :]
        velocity[short] = np.where(before[..., None], d[:, None, :] / DT, velocity[short])
        velocity[short, f] = d / DT  # the first observation was reached walking, not from rest
        R_p[short] = np.where(before[..., None, None, None], R_p[short, f][:, None], R_p[short])
    else:
        filled = np.broadcast_to(x0[:, None, :], (len(short), obs_len, 2))
        velocity[short] = np.where(before[..., None], 0.0, velocity[short])
    obs[short] = np.where(before[..., None], filled, obs[short])
    return obs, velocity, R_p
