"""The scene rollout decoder: every sample a social force simulation of the people, the robots and the walls.

Sample j of a window is one engine simulation of the next ``pred_len`` steps of all its predicted people,
each heading for its own sample-j goal (the CVAE goal module's, after its k-means), with the robots moving
along their plans and the static obstacles in place. The k samples of every window are k independent worlds of
one engine call (`sfm.State.worlds`), so a split's windows and samples step together.

Each person tracks the goal-reaching path the goal module implies: the constant-acceleration path from its
last observed position and velocity to the goal, as the engine's integrator takes it (`reference_paths`;
goal-CA, `learned.model.networks.goal_path_baseline`, is the same path at 0.4 s steps)::

    dv/dt = a_ref + k_v (v_ref - v) + k_p (x_ref - x) + f_people + f_robots + f_obstacles

so that with nothing in the way the rollout *is* that path (to rounding), and a robot, a wall or another
person bends it and slows it down; the tracking pulls the person back toward its path once past, at no more
than `CATCH_UP_FACTOR` times the path's speed plus `CATCH_UP`. The tracking enters the engine as its own goal
force ``k (v_des - v)`` (SPEC 2.1) with ``k = 1 / dt`` and ``v_des = v + dt (a_ref + k_v (v_ref - v) + k_p (x_ref -
x))`` (the velocity the tracking alone reaches after the step), so a step is `sfm.step`'s: collision-predictive
agent forces (SPEC 2.3), obstacle forces (SPEC 2.2), kinds (a robot pushes with the person <- robot row),
bodies with the crowd preset's contact, a side preference and walls that hold (SPEC 2.7). `RolloutParams`
holds what the fit chooses (`learned.model.rollout_fit`).

No torch here: the predictor's fast path (`learned.runtime.inference`) and the evaluation call the same function.
"""
from __future__ import annotations

import json
import math
import weakref
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Final

import numba
import numpy as np

import sfm
from learned.features.dataset import load_obstacles, obstacle_paths
from learned.protocol.data import Windows

ROLLOUT_FILE: Final = "rollout.json"
STEP: Final = 0.4  # s, the benchmark's step (learned.protocol.data.DT)
# Nobody walks faster than this times the speed its tracking asks for (`sfm.Params.max_speed_factor`): room
# for a push sideways, and a bound on how far a step can go (the engine's contact and wall lists reach that
# far, so it sets their cost).
MAX_SPEED_FACTOR: Final = 1.3
# And the tracking asks for at most this times the reference's own speed plus CATCH_UP: a person held up
# behind others walks a little faster to regain its path, not at any speed its lag would ask for.
CATCH_UP_FACTOR: Final = 1.3
CATCH_UP: Final = 0.5  # m/s
# Contact sub-steps (the default of `RolloutParams.contact_dt`): two touching bodies of stiffness k oscillate at
# sqrt(2 k) = 55 1/s for the crowd preset's k = 1500 s⁻²; semi-implicit Euler is stable below omega h = 2, and
# 0.02 s gives 1.1 (the preset's 0.01 s is for dense crowds pushing for minutes; a 4.8 s prediction needs half
# the sub-steps).
CONTACT_DT: Final = 0.02
# SPEC 2.2 skips obstacles beyond 3 m, where the default interaction (d 0.2 m, B 0.1 m) has fallen to
# exp((0.2 - 3) / 0.1) ~ 7e-13 of its strength. The rollout's fitted B is shorter (ZARA1: 0.0125 m), and its
# obstacles are skipped at the same fraction: beyond d + OBSTACLE_RANGE B (0.55 m there, 3 m for the default).
OBSTACLE_RANGE: Final = 28.0


@dataclass(frozen=True)
class RolloutParams:
    """What the scene rollout's dynamics depend on (SPEC 2 names; fitted per split, `ROLLOUT_FILE`).

    Attributes:
        k_v: 1/s, how fast a person's velocity returns to its goal-reaching path's.
        k_p: 1/s², how hard its position is pulled back to that path.
        person: the person <- person interaction (A m/s², B m, d m) of SPEC 2.3.
        robot: the person <- robot interaction.
        obstacle: the person <- obstacle interaction (SPEC 2.2).
        radius: m, a person's body radius: bodies closer than the sum of their radii push apart with the
            crowd preset's contact (SPEC 2.7, stiffness ``body_stiffness``); 0: no bodies.
        side_preference: rad, the agent forces turned counter-clockwise by this (`sfm.Params.side_preference`:
            an aligned encounter resolves to the right, as the crowd preset's 10 degrees).
        robot_radius: m, a robot's body (it pushes people it touches; its own path is its plan).
        body_stiffness: s⁻², the contact's k g n per unit mass (the crowd preset's 1500), integrated in sub-steps
            of ``contact_dt``.
        contact_dt: s, the longest contact sub-step; ``sqrt(2 body_stiffness) contact_dt`` must stay below 2
            (semi-implicit Euler's stability bound for two touching bodies).
        dt: s, the engine step (a divisor of the 0.4 s benchmark step); ``k_v dt`` must stay below 2 (the
            velocity tracking is explicit), and the fit keeps it at most 1.
        person_cutoff: m, how far a person feels other people (`sfm.Params.person_cutoff`; robots always from
            SPEC 2.3's 6 m); None: 6 m. Chosen on validation (`learned.model.rollout_fit.choose_cutoff`).
        walls_hold: no step moves a person across an obstacle boundary (`sfm.Params.walls_hold`).
        people, robots, obstacles: which forces act (the ablations switch one off).
    """

    k_v: float = 1.5
    k_p: float = 0.3
    person: sfm.Interaction = sfm.Interaction(A=1.13, B=0.71, d=0.0)
    robot: sfm.Interaction = sfm.Interaction(A=2.66, B=0.79, d=0.4)
    obstacle: sfm.Interaction = sfm.Interaction(A=10.0, B=0.1, d=0.2)
    radius: float = 0.2
    side_preference: float = 0.17453292519943295  # rad: the crowd preset's 10 degrees
    robot_radius: float = 0.3
    body_stiffness: float = 1500.0
    contact_dt: float = CONTACT_DT
    dt: float = 0.2
    person_cutoff: float | None = None
    walls_hold: bool = True
    people: bool = True
    robots: bool = True
    obstacles: bool = True
    fit: dict = field(default_factory=dict, compare=False, repr=False)  # how the values were chosen (the fit's record)

    def __post_init__(self) -> None:
        for name in ("k_v", "k_p", "radius", "robot_radius", "body_stiffness", "contact_dt"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"rollout {name} must be a finite number >= 0, got {value!r}")
        steps = STEP / self.dt
        if not (self.dt > 0 and abs(steps - round(steps)) < 1e-9):
            raise ValueError(f"rollout dt must divide the {STEP} s step, got {self.dt!r}")
        if self.person_cutoff is not None and not (np.isfinite(self.person_cutoff) and self.person_cutoff > 0):
            raise ValueError(f"rollout person_cutoff must be None or a finite number > 0, got {self.person_cutoff!r}")
        if self.k_v * self.dt >= 2.0:
            raise ValueError(f"rollout k_v dt must be below 2 (explicit velocity tracking), got {self.k_v * self.dt}")
        omega_h = math.sqrt(2.0 * self.body_stiffness) * min(self.dt, self.contact_dt)
        if self.radius > 0.0 and not (self.contact_dt > 0 and omega_h < 2.0):
            raise ValueError(f"rollout contact sub-steps unstable: sqrt(2 body_stiffness) contact_dt = {omega_h:.2f} "
                             "must be below 2 (and contact_dt > 0)")

    @property
    def substeps(self) -> int:
        """Engine steps per 0.4 s step."""
        return int(round(STEP / self.dt))

    @property
    def integrator_step(self) -> float:
        """s, the step the engine integrates positions with: a contact sub-step with bodies (`sfm.step` splits
        ``dt`` into ``ceil(dt / contact_dt)`` of them), else ``dt``."""
        if self.radius <= 0.0:
            return self.dt
        return self.dt / max(1, math.ceil(self.dt / min(self.dt, self.contact_dt) - 1e-9))

    def engine(self) -> sfm.Params:
        """The `sfm.Params` of the rollout's steps: the paper's model with these interactions, the goal force's
        k = 1 / dt (`roll_out`), nobody faster than `MAX_SPEED_FACTOR` times the speed its tracking asks for,
        bodies (the crowd preset's contact, in ``contact_dt`` sub-steps) when ``radius > 0``, and, when asked,
        walls that hold; obstacles skipped where their force has fallen below SPEC 2.2's (`OBSTACLE_RANGE`)."""
        off = sfm.Interaction(A=0.0, B=1.0, d=0.0)
        bodies = self.radius > 0.0
        return sfm.Params(
            k_person=1.0 / self.dt, k_robot=1.0 / self.dt, max_speed_factor=MAX_SPEED_FACTOR,
            walls_hold=self.walls_hold, body_radius=max(self.radius, 1e-3), side_preference=self.side_preference,
            person_cutoff=self.person_cutoff,
            body_stiffness=self.body_stiffness if bodies else 0.0,
            contact_dt=min(self.dt, self.contact_dt) if bodies else self.dt,
            person_from_person=self.person if self.people else off,
            person_from_robot=self.robot if self.robots else off,
            robot_from_person=off, robot_from_robot=off,
            obstacle=self.obstacle, obstacle_cutoff=self.obstacle.d + OBSTACLE_RANGE * self.obstacle.B,
        )

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> "RolloutParams":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown rollout parameters {unknown}; known: {sorted(known)}")
        values = dict(values)
        for name in ("person", "robot", "obstacle"):
            if name in values and isinstance(values[name], dict):
                values[name] = sfm.Interaction(**values[name])
        return cls(**values)

    def save(self, folder: str | Path) -> Path:
        path = Path(folder) / ROLLOUT_FILE
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")
        return path

    @classmethod
    def load(cls, folder: str | Path) -> "RolloutParams":
        path = Path(folder) / ROLLOUT_FILE
        try:
            return cls.from_dict(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError, TypeError) as exc:
            raise ValueError(f"cannot read rollout parameters {path}: {exc}") from exc

    def ablated(self, *, people: bool | None = None, robots: bool | None = None,
                obstacles: bool | None = None) -> "RolloutParams":
        """The same rollout with some forces switched off (None: unchanged)."""
        change = {k: v for k, v in dict(people=people, robots=robots, obstacles=obstacles).items() if v is not None}
        return replace(self, **change)


@dataclass(frozen=True)
class Robots:
    """Robots moving through the predicted scene along known paths (their plans).

    Attributes:
        path: ``[R, L + 1, 2]`` m, each robot's position now (row 0) and at the next L steps of 0.4 s.
        window: ``[R]`` int, the window (scene) each robot is in (0 for a single scene).
    """

    path: np.ndarray
    window: np.ndarray

    def __post_init__(self) -> None:
        path = np.asarray(self.path, dtype=np.float64)
        if path.ndim != 3 or path.shape[2] != 2 or path.shape[1] < 2:
            raise ValueError(f"robot paths must have shape (R, L + 1, 2), got {path.shape}")
        if not np.all(np.isfinite(path)):
            raise ValueError("robot paths hold NaN or inf")
        window = np.asarray(self.window)
        if window.shape != (len(path),) or (len(window) and (window.dtype.kind not in "iu" or window.min() < 0)):
            raise ValueError(f"robot windows must be {len(path)} non-negative ints, got {window!r}")
        object.__setattr__(self, "path", path)
        object.__setattr__(self, "window", window.astype(np.int64))

    @classmethod
    def constant_velocity(cls, now: np.ndarray, velocity: np.ndarray, pred_len: int,
                          window: np.ndarray | None = None) -> "Robots":
        """Robots without a plan: each keeps its velocity (``[R, 2]`` m/s) from its position now ``[R, 2]``."""
        now = np.asarray(now, dtype=np.float64).reshape(-1, 2)
        velocity = np.asarray(velocity, dtype=np.float64).reshape(-1, 2)
        t = np.arange(pred_len + 1) * STEP
        path = now[:, None] + velocity[:, None] * t[None, :, None]
        return cls(path, np.zeros(len(now), np.int64) if window is None else window)


@dataclass(frozen=True)
class Surroundings:
    """What a batch's people move among besides each other.

    Attributes:
        obstacles: one `sfm.Obstacles` for every window, a tuple with one (or None) per window (windows of
            several scenes), or None.
        robots: robots along their paths (`Robots`), or None.
    """

    obstacles: sfm.Obstacles | tuple[sfm.Obstacles | None, ...] | None = None
    robots: Robots | None = None

    def __post_init__(self) -> None:
        items = self.obstacles if isinstance(self.obstacles, tuple) else (self.obstacles,)
        for o in items:
            if o is not None and not isinstance(o, sfm.Obstacles):
                raise ValueError(f"obstacles must be sfm.Obstacles (or None), got {type(o).__name__}")
        if self.robots is not None and not isinstance(self.robots, Robots):
            raise ValueError(f"robots must be learned.model.rollout.Robots, got {type(self.robots).__name__}")


def window_surroundings(windows: Windows, source: str = "scene") -> Surroundings:
    """What each window's people move among in a rollout of benchmark windows: the ``source`` obstacles (the
    scene map by default, `learned.protocol.scenes`) of the scene its file was filmed in (none for a file
    without a scene)."""
    per_file = load_obstacles(obstacle_paths(windows.files, source))
    return Surroundings(obstacles=tuple(per_file[int(f)] for f in windows.source))


def reference_paths(last_pos: np.ndarray, last_step: np.ndarray, goals: np.ndarray, pred_len: int,
                    substeps: int, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The goal-reaching reference at the engine's steps (index 0 = now, ``pred_len * substeps`` steps of
    ``STEP / substeps``): positions ``[k, P, n + 1, 2]`` (m, absolute), velocities ``[k, P, n + 1, 2]`` (m/s) and
    the constant acceleration ``[k, P, 2]`` (m/s²).

    The constant-acceleration path from the last observed position and velocity (``last_step / STEP``) that
    reaches the goal at ``T = pred_len * STEP``, as the engine integrates it (semi-implicit Euler in sub-steps of
    ``h`` s): ``x(t) = x_0 + v_0 t + a t (t + h) / 2``, ``a = 2 (g - x_0 - v_0 T) / (T (T + h))``. With ``h`` = 0.4 s
    it is `learned.model.networks.goal_path_baseline` at the 0.4 s steps; with the engine's shorter steps it
    departs from that by at most ``(0.4 - h) / (4 (T + h))`` of ``|g - x_0 - v_0 T|`` (1.4 % for h = 0.02 s),
    and both end on the goal.
    """
    T = pred_len * STEP
    v0 = last_step / STEP
    a = 2.0 * (goals - last_pos[None] - v0[None] * T) / (T * (T + h))  # [k, P, 2]
    t = np.arange(pred_len * substeps + 1, dtype=np.float64) * (STEP / substeps)
    x = last_pos[None, :, None] + v0[None, :, None] * t[:, None] + a[:, :, None] * (t * (t + h) / 2.0)[:, None]
    v = v0[None, :, None] + a[:, :, None] * t[:, None]
    return x, v, a


def roll_out(
    last_pos: np.ndarray,
    last_step: np.ndarray,
    goals: np.ndarray,
    window_of: np.ndarray,
    params: RolloutParams,
    surroundings: Surroundings = Surroundings(),
    *,
    pred_len: int = 12,
) -> np.ndarray:
    """The k rolled-out futures of every person, ``[k, P, pred_len, 2]`` m (absolute positions).

    Args:
        last_pos: ``[P, 2]`` m, each person's last observed position.
        last_step: ``[P, 2]`` m per 0.4 s step, its last observed displacement.
        goals: ``[k, P, 2]`` m, its goal in each sample (absolute).
        window_of: ``[P]`` int, its window: people of a window share a world in each sample.
        params: the dynamics (`RolloutParams`).
        surroundings: the static obstacles and the robots (each robot in its window, in every sample).
        pred_len: steps of 0.4 s.
    """
    last_pos = np.asarray(last_pos, dtype=np.float64)
    last_step = np.asarray(last_step, dtype=np.float64)
    goals = np.asarray(goals, dtype=np.float64)
    window_of = np.asarray(window_of, dtype=np.int64)
    if goals.ndim != 3 or goals.shape[1:] != last_pos.shape or last_step.shape != last_pos.shape \
            or window_of.shape != last_pos.shape[:1]:
        raise ValueError(f"rollout inputs disagree: last_pos {last_pos.shape}, last_step {last_step.shape}, "
                         f"goals {goals.shape} (k, P, 2), window_of {window_of.shape}")
    if not isinstance(surroundings.obstacles, tuple):
        return _roll_out(last_pos, last_step, goals, window_of, params, surroundings.obstacles,
                         surroundings.robots, pred_len)
    # Windows of several scenes: one call per distinct obstacle set, each on its windows (renumbered).
    out = np.empty((goals.shape[0], len(last_pos), pred_len, 2))
    per_window = surroundings.obstacles
    groups: dict[int, list[int]] = {}
    for w, o in enumerate(per_window):
        groups.setdefault(id(o), []).append(w)
    robots = surroundings.robots
    for windows in groups.values():
        renumber = np.full(len(per_window), -1, np.int64)
        renumber[windows] = np.arange(len(windows))
        people = np.flatnonzero(renumber[window_of] >= 0)
        sub_robots = None
        if robots is not None:
            mine = renumber[robots.window] >= 0
            sub_robots = Robots(robots.path[mine], renumber[robots.window[mine]])
        out[:, people] = _roll_out(last_pos[people], last_step[people], goals[:, people],
                                   renumber[window_of[people]], params, per_window[windows[0]], sub_robots,
                                   pred_len)
    return out


def _roll_out(last_pos, last_step, goals, window_of, params: RolloutParams, obstacles: sfm.Obstacles | None,
              robots: Robots | None, pred_len: int) -> np.ndarray:
    """`roll_out` of windows that share their obstacles."""
    k, P = goals.shape[:2]
    S = params.substeps
    dt = params.dt
    engine = params.engine()
    reference = reference_paths(last_pos, last_step, goals, pred_len, S, params.integrator_step)
    x_ref, v_ref, a_ref = (r.reshape(k * P, -1, 2) for r in reference)
    # Step by step, each step's rows contiguous: [steps + 1, k P, 2].
    x_steps, v_steps = (np.ascontiguousarray(r.transpose(1, 0, 2)) for r in (x_ref, v_ref))
    n_windows = int(window_of.max()) + 1 if P else 1
    worlds = (np.arange(k)[:, None] * n_windows + window_of[None]).reshape(-1)
    kinds = np.zeros(k * P, np.int64)
    radius = np.full(k * P, max(params.radius, 1e-3))
    if robots is not None and params.robots and len(robots.path):
        R = len(robots.path)
        robot_path = _robot_substeps(robots.path, pred_len, S)  # [R, LS + 1, 2]
        worlds = np.concatenate([worlds, (np.arange(k)[:, None] * n_windows + robots.window[None]).reshape(-1)])
        kinds = np.concatenate([kinds, np.ones(k * R, np.int64)])
        radius = np.concatenate([radius, np.full(k * R, params.robot_radius if params.radius > 0 else 1e-3)])
    else:
        R, robot_path = 0, None
    walls = _walls(obstacles) if params.obstacles else None
    x = x_ref[:, 0].copy()
    v = v_ref[:, 0].copy()
    a_ref = a_ref.reshape(k * P, 2)
    out = np.empty((k * P, pred_len, 2))
    ids = np.arange(k * (P + R), dtype=np.int64)
    people = k * P
    goals_now = np.empty((k * (P + R), 2))
    speed = np.empty(k * (P + R))
    for n in range(pred_len * S):
        pos, vel = x, v
        if R:
            rv = (robot_path[:, n + 1] - robot_path[:, n]) / dt
            pos = np.concatenate([x, np.tile(robot_path[:, n], (k, 1))])
            vel = np.concatenate([v, np.tile(rv, (k, 1))])
            goals_now[people:] = pos[people:] + vel[people:]
            speed[people:] = np.hypot(vel[people:, 0], vel[people:, 1])
        _tracking(x, v, x_steps[n], v_steps[n], v_steps[n + 1], a_ref, params.k_v, params.k_p, dt, goals_now, speed)
        # goals_now and speed are refilled every step; only the step's positions and velocities are read back.
        state = sfm.State(positions=pos, velocities=vel, goals=goals_now, kinds=kinds, desired_speed=speed,
                          ids=ids, radius=radius, worlds=worlds)
        # The caller's Numba threads (the Predictor's for a large rollout), not the engine's small-scene default.
        state = sfm.step(state, dt, obstacles=walls, params=engine, threads=numba.get_num_threads())
        x = state.positions[:k * P]
        v = state.velocities[:k * P]
        if (n + 1) % S == 0:
            out[:, (n + 1) // S - 1] = x
    return out.reshape(k, P, pred_len, 2)


@numba.njit(cache=True)
def _tracking(x, v, x_ref, v_ref, v_next, a_ref, k_v, k_p, dt, goals, speed):  # pragma: no cover - compiled
    """One step's tracking for the people's rows: ``goals = x + v_des`` and ``speed = |v_des|`` with
    ``v_des = v + dt (a_ref + k_v (v_ref - v) + k_p (x_ref - x))`` (the reference's position and velocity now),
    no faster than `CATCH_UP_FACTOR` times the reference's next speed ``|v_next|`` plus `CATCH_UP` (the engine's
    goal force (v_des - v) / dt is then the drive)."""
    for p in range(x.shape[0]):
        d0 = a_ref[p, 0] + k_v * (v_ref[p, 0] - v[p, 0]) + k_p * (x_ref[p, 0] - x[p, 0])
        d1 = a_ref[p, 1] + k_v * (v_ref[p, 1] - v[p, 1]) + k_p * (x_ref[p, 1] - x[p, 1])
        w0 = v[p, 0] + dt * d0
        w1 = v[p, 1] + dt * d1
        cap = CATCH_UP_FACTOR * math.hypot(v_next[p, 0], v_next[p, 1]) + CATCH_UP
        s = math.hypot(w0, w1)
        if s > cap:  # never in free space: there v_des is the reference's next velocity
            f = cap / s
            w0 *= f
            w1 *= f
        goals[p, 0] = x[p, 0] + w0
        goals[p, 1] = x[p, 1] + w1
        speed[p] = math.hypot(w0, w1)


_MERGED: Final = weakref.WeakKeyDictionary()  # each caller's Obstacles -> its merged copy (`_walls`)


def _walls(obstacles: sfm.Obstacles | None) -> sfm.Obstacles | None:
    """The obstacles as the rollout's bodies and walls that hold take them: pieces that touch or overlap joined
    into one wall each (`sfm.Obstacles.from_geometries` with ``merge=True``), as the shipped scene maps already
    are, so that a caller's wall built of pieces pushes once at a joint, not twice. Made once per `Obstacles`."""
    if obstacles is None or not obstacles.abutting_pieces:
        return obstacles
    merged = _MERGED.get(obstacles)
    if merged is None:
        merged = _MERGED[obstacles] = sfm.Obstacles.from_geometries(obstacles.geometries, merge=True)
    return merged


def _robot_substeps(path: np.ndarray, pred_len: int, substeps: int) -> np.ndarray:
    """Robot paths ``[R, L + 1, 2]`` at the engine's steps ``[R, pred_len * substeps + 1, 2]`` (linear within a
    step; a plan shorter than the horizon holds its last position)."""
    R, T = path.shape[:2]
    if T < pred_len + 1:
        path = np.concatenate([path, np.repeat(path[:, -1:], pred_len + 1 - T, axis=1)], axis=1)
    path = path[:, :pred_len + 1]
    frac = np.arange(substeps, dtype=np.float64) / substeps
    fine = path[:, :-1, None] + (path[:, 1:, None] - path[:, :-1, None]) * frac[:, None]
    return np.concatenate([fine.reshape(R, pred_len * substeps, 2), path[:, -1:]], axis=1)
