"""Prediction from a live tracker: frames at any rate, resampled to the 0.4 s grid, then `Predictor`.

`OnlinePredictor.update` takes one tracker frame, ``update(t, {track_id: (x, y)}, robot_pose=None)``, at any
rate, regular or not. It keeps every agent's history on a grid of 0.4 s steps (the dataset's, which the
network was trained on) anchored at the first frame's time ``t0``: grid time ``t0 + 0.4 n``.

* **Resampling.** Grid time τ is filled in by the first frame at ``t >= τ``: a track in that frame is at
  its detected position if ``t == τ`` (within 1 µs), else at the linear interpolation between its previous
  detection and this one. A track missing from that frame is absent at τ (nothing is extrapolated, and τ is
  never revised: the prediction at τ uses only frames up to the one that completed it). A tracker at
  2.5 Hz on the grid is passed through unchanged; at 10 Hz every fourth frame lands on the grid.
* **Predictions.** A frame that completes at least one grid time makes a prediction at the latest of them,
  with `Predictor.predict` on the last 9 grid steps: every track observed at τ with at least 2 observations
  is predicted, from τ (the result's ``time``; its ``times`` are τ + 0.4, ..., τ + 4.8). A frame that
  completes none returns the previous prediction unchanged.
* **Forgetting.** A track not detected for more than ``forget_after`` seconds (default 1.0: one missed frame
  at 2.5 Hz) is forgotten: it is no longer live, and if its id comes back it starts a new track. Its past
  grid positions still act as agents at their steps, exactly as in a batch `Predictor.predict` on the same
  0.4 s data, until they leave the 9-step window. A gap shorter than ``forget_after`` that skips a grid
  time leaves a hole, which `learned.features.tracks` fills by interpolation.
* **Incremental features.** The engine's forces of each grid step are computed once: the next prediction
  takes the 7 steps it shares with the previous one from `step_cache` (a
  `learned.features.tracks.StepForces`, bit-identical inputs only), so a steady stream costs one engine
  call per grid step instead of eight. The result is the same as `Predictor.predict` on the same history.
* **Robots** (``robot_pose``: ``(x, y)`` or ``(x, y, heading)``, or a mapping of robot id to such poses)
  are resampled the same way and exert forces (kind 1), but are never predicted.
* **Bad input** raises before anything changes: time not after the previous frame, NaN or inf, a track id
  that is not an int or a str (or not of the type the earlier ids had), a position that is not two
  numbers. An empty frame is valid: nobody is detected at that time.

With the same seed, a replay gives the same predictions (each grid step's samples are seeded from the seed
and the step index).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from learned.features.tracks import StepForces
from learned.model.options import N_CANDIDATES
from learned.protocol.data import DT, GRID_EPS
from learned.runtime.predictor import (ObstaclesLike, PredictionResult, Predictor, as_obstacles, check_track_id,
                                      sampling_options)



class _Table:
    """Agents of one kind on the grid: rows in order of creation, the last ``steps`` grid columns."""

    def __init__(self, steps: int) -> None:
        self.steps = steps
        self.ids: list = []  # row -> id
        self.row_of: dict = {}  # live id -> row
        self.pos = np.zeros((0, steps, 2))
        self.valid = np.zeros((0, steps), bool)
        self.last_t = np.zeros(0)  # time of each row's latest detection
        self.last_x = np.zeros((0, 2))
        self.live = np.zeros(0, bool)

    def forget(self, t: float, forget_after: float) -> None:
        stale = self.live & (t - self.last_t > forget_after)
        for r in np.flatnonzero(stale):
            del self.row_of[self.ids[r]]
        self.live &= ~stale

    def rows(self, ids: list) -> tuple[np.ndarray, np.ndarray]:
        """Rows of ``ids`` (new ones appended) and which of them are new."""
        rows = np.fromiter((self.row_of.get(i, -1) for i in ids), dtype=np.int64, count=len(ids))
        new = rows < 0
        if new.any():
            n0, m = len(self.ids), int(new.sum())
            rows[new] = np.arange(n0, n0 + m)
            for i, r in zip((ids[j] for j in np.flatnonzero(new)), rows[new]):
                self.row_of[i] = int(r)
                self.ids.append(i)
            self.pos = np.concatenate([self.pos, np.zeros((m, self.steps, 2))])
            self.valid = np.concatenate([self.valid, np.zeros((m, self.steps), bool)])
            self.last_t = np.concatenate([self.last_t, np.full(m, -np.inf)])
            self.last_x = np.concatenate([self.last_x, np.zeros((m, 2))])
            self.live = np.concatenate([self.live, np.ones(m, bool)])
        return rows, new

    def advance(self, taus: np.ndarray, t: float, rows: np.ndarray, new: np.ndarray, xy: np.ndarray) -> None:
        """Complete the grid times ``taus`` (ascending, all in ``(last frame, t]``) with this frame's
        detections ``xy [n, 2]`` of ``rows``; then record the detections."""
        shift = min(len(taus), self.steps)
        if shift:
            self.pos = np.roll(self.pos, -shift, axis=1)
            self.valid = np.roll(self.valid, -shift, axis=1)
            self.pos[:, -shift:] = 0.0
            self.valid[:, -shift:] = False
        prev_t, prev_x = self.last_t[rows], self.last_x[rows]
        for j, tau in enumerate(taus[len(taus) - shift:]):
            col = self.steps - shift + j
            if abs(t - tau) <= GRID_EPS:
                self.pos[rows, col] = xy
                self.valid[rows, col] = True
                continue
            ok = ~new & (prev_t < tau)  # detected before tau (not forgotten since) and now, after it
            w = ((tau - prev_t[ok]) / (t - prev_t[ok]))[:, None]
            self.pos[rows[ok], col] = (1.0 - w) * prev_x[ok] + w * xy[ok]
            self.valid[rows[ok], col] = True
        self.last_t[rows] = t
        self.last_x[rows] = xy

    def compact(self) -> None:
        """Drop rows that are neither live nor observed in the window."""
        keep = self.live | self.valid.any(axis=1)
        if keep.all():
            return
        idx = np.flatnonzero(keep)
        self.ids = [self.ids[r] for r in idx]
        self.pos, self.valid = self.pos[idx], self.valid[idx]
        self.last_t, self.last_x, self.live = self.last_t[idx], self.last_x[idx], self.live[idx]
        self.row_of = {self.ids[r]: r for r in np.flatnonzero(self.live)}


def _xy(value, what) -> tuple[float, float]:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what}: a position must be two numbers (x, y), got {value!r}") from exc
    if a.shape not in ((2,), (3,)) or (a.shape == (3,) and what.startswith("track")):
        expected = "(x, y)" if what.startswith("track") else "(x, y) or (x, y, heading)"
        raise ValueError(f"{what}: a position must be {expected}, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{what} has NaN or inf: {a.tolist()}")
    return float(a[0]), float(a[1])


class OnlinePredictor:
    """SoFGAN fed by a tracker one frame at a time (see the module docstring).

    Args:
        predictor: the `Predictor` (its threads and precision apply).
        obstacles: the static obstacles (default: the predictor's; see `learned.runtime.predictor.as_obstacles`).
        samples: k.
        sampling: ``"direct"`` or ``"kmeans"``.
        seed: seeds every prediction (None: fresh entropy; the seed of each result is in ``result.seed``).
        forget_after: s; a track not detected for longer is forgotten.
        n_candidates: for ``"kmeans"``.
    """

    def __init__(self, predictor: Predictor, *, obstacles: ObstaclesLike = None, samples: int = 20,
                 sampling: str = "direct", seed: int | None = None, forget_after: float = 1.0,
                 n_candidates: int = N_CANDIDATES) -> None:
        if not isinstance(predictor, Predictor):
            raise ValueError(f"predictor must be a learned.Predictor, got {type(predictor).__name__}")
        if not (isinstance(forget_after, (int, float)) and math.isfinite(forget_after) and forget_after > 0):
            raise ValueError(f"forget_after must be a positive number of seconds, got {forget_after!r}")
        self.options = predictor.sampling_options(None, samples, sampling, n_candidates)  # checked before any frame
        self.predictor = predictor
        self.obstacles = predictor.obstacles if obstacles is None else as_obstacles(obstacles)
        self.forget_after = float(forget_after)
        self.steps = predictor.obs_len + 1
        self._entropy = np.random.SeedSequence(seed).entropy
        self.reset()

    def reset(self) -> None:
        """Forget everything (the next frame starts a new grid)."""
        self._t0: float | None = None
        self._t_last: float | None = None
        self._n_next = 0
        self._id_type: type | None = None
        self._people = _Table(self.steps)
        self._robots = _Table(self.steps)
        self._latest: PredictionResult | None = None
        self._pending: tuple[float, int] | None = None  # a grid time completed by a frame fed with predict=False
        self.step_cache = StepForces()  # the engine's forces of the steps already seen (exact reuse)

    # -- state
    @property
    def latest(self) -> PredictionResult | None:
        """The latest prediction (None before the first grid time)."""
        return self._latest

    @property
    def last_time(self) -> float | None:
        """The time of the last frame taken (None before the first): a frame that raised was not taken."""
        return self._t_last

    @property
    def live_tracks(self) -> tuple:
        """Ids of the tracks not forgotten, in order of first detection."""
        t = self._people
        return tuple(t.ids[r] for r in np.flatnonzero(t.live))

    def grid(self) -> tuple[np.ndarray, tuple, np.ndarray, np.ndarray]:
        """The resampled history: grid times ``[S]`` (s; NaN before the first grid time), the ids of its rows
        (forgotten tracks included while they are in the window), positions ``[N, S, 2]`` and mask
        ``[N, S]``."""
        n_last = self._n_next - 1
        times = (self._t0 if self._t0 is not None else np.nan) + DT * np.arange(n_last - self.steps + 1, n_last + 1)
        times = np.where(np.arange(n_last - self.steps + 1, n_last + 1) >= 0, times, np.nan)
        t = self._people
        return times, tuple(t.ids), t.pos.copy(), t.valid.copy()

    # -- frames
    def _check_frame(self, t, detections, robot_pose):
        if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)) or not math.isfinite(t):
            raise ValueError(f"t must be a finite number of seconds, got {t!r}")
        t = float(t)
        if self._t_last is not None and t <= self._t_last:
            raise ValueError(f"t = {t!r} s is not after the previous frame's {self._t_last!r} s "
                             "(frames must come in strictly increasing time)")
        if not isinstance(detections, Mapping):
            raise TypeError(f"detections must be a mapping of track id to (x, y), got {type(detections).__name__}")
        ids = [check_track_id(i) for i in detections]
        kinds = {type(i) for i in ids} | ({self._id_type} if self._id_type is not None else set())
        if len(kinds) > 1:
            bad = next(i for i in ids if type(i) is not (self._id_type or type(ids[0])))
            raise TypeError(f"track id {bad!r} is a {type(bad).__name__} but the other ids are "
                            f"{(self._id_type or type(ids[0])).__name__}s (one tracker, one id type)")
        try:  # the fast path; a bad entry is then found and named one by one
            xy = np.array(list(detections.values()), dtype=np.float64).reshape(len(ids), 2)
            ok = bool(np.isfinite(xy).all())
        except (TypeError, ValueError):
            ok = False
        if not ok:
            xy = np.array([_xy(v, f"track {i!r}") for i, v in zip(ids, detections.values())], dtype=np.float64)
        robots: dict = {}
        if robot_pose is not None:
            if isinstance(robot_pose, Mapping):
                robots = {check_track_id(i, "robot id"): _xy(v, f"robot {i!r}") for i, v in robot_pose.items()}
            else:
                robots = {"robot": _xy(robot_pose, "robot_pose")}
        return t, ids, xy.reshape(-1, 2), robots

    def update(self, t: float, detections: Mapping, robot_pose=None, *, predict: bool = True,
               robot_plan=None) -> PredictionResult | None:
        """Feed one tracker frame; returns the latest prediction (see the module docstring).

        Args:
            t: s, the frame's time; strictly increasing.
            detections: ``{track_id: (x, y)}`` in metres, every person detected in this frame.
            robot_pose: the robot's ``(x, y)`` or ``(x, y, heading)`` (the heading is not needed: velocities
                come from successive poses), a mapping of robot id to pose for several robots, or None.
            predict: False records the frame but defers the prediction its grid times call for; the next
                call with True makes it, at the latest grid time completed so far. A caller that fell behind
                (a ROS node with frames queued) feeds the backlog with False and predicts only from the
                newest frame. The result equals a frame-by-frame run's at that grid time, except that a
                track forgotten by a frame after it is no longer predicted.
            robot_plan: where the robot will be at the next 12 steps of 0.4 s, ``[L, 2]`` m (with one robot),
                or a mapping of robot id to ``[L, 2]``; the scene rollout moves the people among the robots
                along their plans (`Predictor.predict`'s ``robot_plans``). None: each robot keeps its
                velocity. A plan applies to the predictions of this frame only.

        Raises:
            ValueError, TypeError: bad input; nothing has changed then.
        """
        t, ids, xy, robots = self._check_frame(t, detections, robot_pose)
        plans = _plans(robot_plan, robots)
        # Everything below is valid input: the state changes only from here.
        if ids and self._id_type is None:
            self._id_type = type(ids[0])
        if self._t0 is None:
            self._t0 = t
        n_last = math.floor((t - self._t0 + GRID_EPS) / DT)
        n_first = self._n_next
        # Grid times completed by this frame; older ones than the window would only be shifted out.
        taus = self._t0 + DT * np.arange(max(n_first, n_last - self.steps + 1), n_last + 1)
        count = max(0, n_last - n_first + 1)
        robot_xy = np.array(list(robots.values()), dtype=np.float64).reshape(-1, 2)
        for table, frame_ids, frame_xy in ((self._people, ids, xy), (self._robots, list(robots), robot_xy)):
            table.forget(t, self.forget_after)
            rows, new = table.rows(frame_ids)
            table.advance(taus, t, rows, new, frame_xy)  # taus: the last min(count, steps) grid times
            table.compact()
        self._n_next = n_last + 1 if count else self._n_next
        self._t_last = t
        if count:
            self._pending = (float(taus[-1]), n_last)
        if predict and self._pending is not None:
            self._latest = self._predict(*self._pending, plans)
            self._pending = None
        return self._latest

    def _predict(self, tau: float, n: int, plans: dict | None = None) -> PredictionResult:
        people, robots = self._people, self._robots
        seed = int(np.random.SeedSequence([self._entropy, n]).generate_state(1, np.uint64)[0] >> np.uint64(1))
        robot_plans = None
        if plans:  # rows of the robot table; a robot not seen now needs none (it is not in the rollout)
            L = self.predictor.pred_len
            robot_plans = np.zeros((len(robots.ids), L, 2))
            for row, robot in enumerate(robots.ids):
                if robot in plans:
                    plan = plans[robot][:L]
                    robot_plans[row] = np.concatenate([plan, np.repeat(plan[-1:], L - len(plan), axis=0)])
                elif robots.valid[row, -1]:
                    raise ValueError(f"robot {robot!r} is seen now but has no plan; give every robot one")
        result = self.predictor.predict(
            people.pos, mask=people.valid, robots=robots.pos, robot_mask=robots.valid, obstacles=self.obstacles,
            options=self.options, seed=seed, time=tau, step_cache=self.step_cache, robot_plans=robot_plans)
        return replace(result, ids=tuple(people.ids[r] for r in result.ids),
                       skipped=tuple(people.ids[r] for r in result.skipped))


def _plans(robot_plan, robots: dict) -> dict | None:
    """``{robot id: [L, 2]}`` from `OnlinePredictor.update`'s ``robot_plan`` (checked), or None."""
    if robot_plan is None:
        return None
    items = robot_plan.items() if isinstance(robot_plan, Mapping) else [(next(iter(robots), "robot"), robot_plan)]
    out = {}
    for robot, plan in items:
        a = np.asarray(plan, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 2 or len(a) < 1 or not np.all(np.isfinite(a)):
            raise ValueError(f"the plan of robot {robot!r} must be finite (L, 2) positions, got shape {a.shape}")
        out[robot] = a
    return out
