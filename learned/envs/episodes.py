"""Episodes of robots in crowds: actions in, observations, rewards and episode metrics out, for B worlds.

The one core of the Gymnasium environment (B = 1, one robot), the native vector environment (B worlds, one
robot each) and the PettingZoo environment (one world, R robots): `Episodes` checks and decodes the actions
(`learned.envs.robot`), steps `learned.envs.crowd.Crowds`, and builds what the policy sees, what it earns and
what an episode's end reports.

**Observation** (`EnvConfig`; every entry float32, positions and velocities in metres and m/s relative to the
robot, axes of the world):

* ``robot`` ``[8]``: goal dx, dy; vx, vy; cos, sin of the heading; radius; preferred speed.
* ``humans`` ``[K, 7]``: the K nearest others (humans, and other robots in the PettingZoo environment) by
  centre distance, nearest first: dx, dy, vx, vy, radius, gap (centre distance minus both radii), 1 for a
  robot. ``humans_mask`` ``[K]``: 1 where a row holds someone (rows beyond the crowd are zeros).
* ``scan`` ``[beams]`` (``scan_beams > 0``): m to the nearest wall along beams evenly spaced from the world's +x
  axis, at most ``scan_range``.
* ``predictions`` ``[K, S, 12, 2]`` (``predictions = S > 0``): S SoFGAN samples of each of the K rows' next
  12 positions (0.4 s apart), relative to the robot's position now; zeros for robots, empty rows and people
  not yet predicted (fewer than two observations). Made by `learned.OnlinePredictor` fed every step and
  seeded by the episode's generator: the latest prediction, made at the last 0.4 s grid time (up to 0.35 s
  before now with dt 0.25 s), so its first point is 0.05-0.4 s ahead.

**Reward** (`Reward`, CrowdNav's by default): ``success`` on reaching the goal, ``collision`` on touching a
human, a wall or another robot, ``timeout`` at the time limit, else ``(gap - discomfort) · factor · dt`` while
the closest gap during the step is below ``discomfort`` (plus, if asked, ``progress`` × the step's approach
to the goal). A collision or the goal ends the episode (``terminated``); the time limit truncates it
(``truncated``) after the step that reaches it, and a goal or a collision on that step counts as such
(CrowdNav checks the time-out first, against ``time_limit - 1`` s).

**Metrics** (`info`, every step; final at the episode's end): ``success``, ``collision`` (and which:
``collision_human``, ``collision_wall``, ``collision_robot``), ``timeout``, ``is_success`` (for
stable-baselines3's logger), ``time`` (s), ``time_to_goal`` (s; None unless reached, NaN in the vector
environment's arrays), ``path_length`` (m),
``min_distance`` (m, the smallest gap to a human over the episode), ``intrusions`` (steps with a gap below the
discomfort distance) and ``intrusion_fraction``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Final

import numpy as np

from learned.envs import robot as kin
from learned.envs._kernels import nearest_table, robot_rows, settle
from learned.envs.crowd import ROBOT_RADIUS, ROBOT_SPEED, Crowds
from learned.envs.scenarios import DISCOMFORT, ETH_UCY, scenario
from sfm._validate import all_finite

PRED_STEPS: Final = 12  # the predictor's horizon, 0.4 s apart
MAX_OBSERVED: Final = 10  # default K: the scenario's humans, at most this many
LIMIT: Final = 1e3  # m, m/s: the observation boxes' bounds (far beyond any scene)


@dataclass(frozen=True)
class Reward:
    """CrowdNav's reward (``crowd_sim.py``): its defaults, plus an optional progress term, ``progress`` × the
    metres the robot came closer to its goal in the step, on every step: the difference of a potential (the
    distance to the goal; Ng, Harada & Russell 1999) with γ = 1, so it leaves the optimal policy of an
    undiscounted return unchanged and nearly so at PPO's γ = 0.99. PPO from scratch does not find the goal
    without it."""

    success: float = 1.0
    collision: float = -0.25
    timeout: float = 0.0
    discomfort: float = DISCOMFORT  # m
    discomfort_factor: float = 0.5
    progress: float = 0.0  # per m of approach to the goal in the step (0: CrowdNav's sparse reward)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, int | float) and math.isfinite(v)):
                raise ValueError(f"Reward.{f.name} must be a finite number, got {v!r}")
        if self.discomfort < 0:
            raise ValueError(f"Reward.discomfort must be >= 0 m, got {self.discomfort!r}")


@dataclass(frozen=True)
class EnvConfig:
    """Everything an environment is made of; each environment takes these as keyword arguments.

    Attributes:
        scenario: one of `learned.envs.scenarios.SCENARIOS`.
        humans: humans per episode (None: the scenario's).
        kinematics: ``"holonomic"`` or ``"unicycle"`` (`learned.envs.robot`).
        actions: ``"box"`` or ``"discrete"``.
        visible: whether the humans see the robot (CrowdNav's invisible robot: False).
        dt: s, the step (CrowdNav's 0.25).
        time_limit: s (None: the scenario's; CrowdNav's 25 s for its two).
        observed: K, the others observed (None: the scenario's humans, at most 10, plus the other robots; a
            number: K rows in all, humans and other robots by distance).
        scan_beams: beams of the wall scan (None: 36 in scenes with walls, 0 without); 0: no scan.
        scan_range: m.
        predictions: S SoFGAN samples per observed person in the observation; 0: none (no torch needed).
        predictor: the shipped weights the predictions use (None: the ETH/UCY scene's own, else ``"zara1"``).
        robot_radius, robot_speed: m and m/s (CrowdNav's 0.3 and 1).
        reward: the reward's terms.
        threads: the engine's threads per step (`sfm.step`'s ``threads``; None: one thread below 500 agents,
            Numba's count from there). One environment process per core wants 1.
    """

    scenario: str = "circle_crossing"
    humans: int | None = None
    kinematics: kin.Kinematics = "holonomic"
    actions: kin.ActionKind = "box"
    visible: bool = True
    dt: float = 0.25
    time_limit: float | None = None
    observed: int | None = None
    scan_beams: int | None = None
    scan_range: float = 5.0
    predictions: int = 0
    predictor: str | None = None
    robot_radius: float = ROBOT_RADIUS
    robot_speed: float = ROBOT_SPEED
    reward: Reward = field(default_factory=Reward)
    threads: int | None = None

    def __post_init__(self) -> None:
        scenario(self.scenario)  # raises on an unknown name
        if self.kinematics not in kin.KINEMATICS:
            raise ValueError(f"kinematics must be one of {kin.KINEMATICS}, got {self.kinematics!r}")
        if self.actions not in kin.ACTION_KINDS:
            raise ValueError(f"actions must be one of {kin.ACTION_KINDS}, got {self.actions!r}")
        for name in ("humans", "observed", "scan_beams"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, int | np.integer) or isinstance(v, bool) or v < 0):
                raise ValueError(f"{name} must be a non-negative int or None, got {v!r}")
        if isinstance(self.predictions, bool) or not isinstance(self.predictions, int | np.integer) \
                or self.predictions < 0:
            raise ValueError(f"predictions must be a non-negative int, got {self.predictions!r}")
        for name in ("dt", "scan_range", "robot_radius", "robot_speed", "time_limit"):
            v = getattr(self, name)
            if name == "time_limit" and v is None:
                continue
            if isinstance(v, bool) or not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if self.threads is not None and (isinstance(self.threads, bool) or not isinstance(self.threads, int)
                                         or self.threads < 1):
            raise ValueError(f"threads must be a positive int or None, got {self.threads!r}")
        if not isinstance(self.reward, Reward):
            raise ValueError(f"reward must be a learned.envs.Reward, got {type(self.reward).__name__}")

    @property
    def n_humans(self) -> int:
        return scenario(self.scenario).humans if self.humans is None else self.humans

    @property
    def limit(self) -> float:
        return scenario(self.scenario).time_limit if self.time_limit is None else float(self.time_limit)

    @property
    def beams(self) -> int:
        if self.scan_beams is not None:
            return self.scan_beams
        return 36 if scenario(self.scenario).walls else 0

    def k_observed(self, robots: int) -> int:
        base = min(self.n_humans, MAX_OBSERVED) if self.observed is None else self.observed
        return base + (robots - 1 if self.observed is None else 0)


def positive_count(name: str, value) -> int:
    """``value`` as an int when it is a positive integer (not a bool); ValueError naming ``name`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return int(value)


def check_render_mode(mode: str | None, modes: list[str]) -> str | None:
    """``mode`` when it is None or one of an environment's ``modes``; ValueError otherwise."""
    if mode is not None and mode not in modes:
        raise ValueError(f"render_mode must be None or one of {modes}, got {mode!r}")
    return mode


def spaces(config: EnvConfig, robots: int = 1) -> tuple:
    """The ``(observation_space, action_space)`` of one robot (Gymnasium spaces)."""
    from gymnasium import spaces as S

    K = config.k_observed(robots)
    entries = {
        "robot": S.Box(-LIMIT, LIMIT, (8,), np.float32),
        "humans": S.Box(-LIMIT, LIMIT, (K, 7), np.float32),
        "humans_mask": S.Box(0.0, 1.0, (K,), np.float32),
    }
    if config.beams:
        entries["scan"] = S.Box(0.0, config.scan_range, (config.beams,), np.float32)
    if config.predictions:
        entries["predictions"] = S.Box(-LIMIT, LIMIT, (K, config.predictions, PRED_STEPS, 2), np.float32)
    action = S.Box(-1.0, 1.0, (2,), np.float32) if config.actions == "box" else S.Discrete(
        1 + kin.SPEEDS * kin.DIRECTIONS)
    return S.Dict(entries), action


class Episodes:
    """B worlds of R robots each, with their episodes' bookkeeping.

    Args:
        config: the environment.
        worlds: B.
        robots: R.
    """

    def __init__(self, config: EnvConfig, worlds: int = 1, robots: int = 1) -> None:
        self.config = config
        self.crowds = Crowds(scenario(config.scenario), worlds, robots, humans=config.n_humans, dt=config.dt,
                             visible=config.visible, robot_radius=config.robot_radius, threads=config.threads)
        self.n_worlds, self.n_robots = int(worlds), int(robots)
        self.K = config.k_observed(robots)
        self.observation_space, self.action_space = spaces(config, robots)
        B, R = self.n_worlds, self.n_robots
        self.heading = np.zeros((B, R))
        self.active = np.zeros((B, R), bool)  # robots still in their episode (not arrived, not collided)
        self.path_length = np.zeros((B, R))
        self.min_distance = np.full((B, R), np.inf)
        self.intrusions = np.zeros((B, R), np.int64)
        self.steps = np.zeros(B, np.int64)
        self.time_to_goal = np.full((B, R), np.nan)
        self.outcome = np.zeros((B, R), np.int8)  # 0 running, 1 success, 2 collision, 3 timeout
        self.hit = np.zeros((B, R, 3), bool)  # which collision: human, wall, robot
        self._no_progress = np.zeros((B, R))  # `settle`'s distances before a step, unread without progress
        rw = config.reward
        self._reward_terms = tuple(float(x) for x in (rw.discomfort, rw.discomfort_factor, rw.success, rw.collision,
                                                       rw.timeout, rw.progress))
        self._beam = None
        if config.beams:
            a = np.arange(config.beams) * (2 * math.pi / config.beams)
            self._beam = np.stack([np.cos(a), np.sin(a)], 1)
            self._segments = _wall_segments(self.crowds.scenario.walls)
        self._online: list | None = None
        self._predictor = None
        if config.predictions:
            self._online = [None] * B

    # ------------------------------------------------------------------------------------------ reset
    def reset(self, which: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """New episodes in worlds ``which``."""
        which = np.asarray(which, dtype=np.int64).reshape(-1)
        self.crowds.reset(which, rngs)
        goal = self.crowds.robot_goal[which] - self.crowds.robot_pos[which]
        self.heading[which] = np.arctan2(goal[..., 1], goal[..., 0])
        self.active[which] = True
        self.path_length[which] = 0.0
        self.min_distance[which] = np.inf
        self.intrusions[which] = 0
        self.steps[which] = 0
        self.time_to_goal[which] = np.nan
        self.outcome[which] = 0
        self.hit[which] = False
        if self._online is not None:
            for w, rng in zip(which, rngs):  # a fresh stream per episode, seeded by its generator
                self._online[w] = self._make_online(int(rng.integers(2**63)))
                self._feed(w)

    # ------------------------------------------------------------------------------------------- step
    def check_actions(self, actions, shape: tuple) -> np.ndarray:
        """The actions as an array of ``shape + action shape``; ValueError naming what is wrong."""
        if self.config.actions == "discrete":
            a = np.asarray(actions)
            if a.shape != shape or not np.issubdtype(a.dtype, np.integer):
                if a.shape == shape and np.issubdtype(a.dtype, np.floating) and np.all(a == np.round(a)):
                    a = a.astype(np.int64)
                else:
                    raise ValueError(f"discrete actions must be integers of shape {shape}, got "
                                     f"{a.dtype} {a.shape}")
            n = self.action_space.n
            if a.size and (a.min() < 0 or a.max() >= n):
                raise ValueError(f"discrete actions must be in [0, {n}), got {a.min()}..{a.max()}")
            return a.astype(np.int64)
        a = np.asarray(actions)
        if a.shape != (*shape, 2):
            raise ValueError(f"box actions must have shape {(*shape, 2)}, got {a.shape}")
        if a.dtype.kind not in "fiu":  # floats and integers (not bools, complex numbers or objects)
            raise ValueError(f"box actions must be real numbers, got dtype {a.dtype}")
        a = np.ascontiguousarray(a, dtype=np.float64)
        if not all_finite(a.reshape(-1)):
            raise ValueError("actions hold NaN or inf")
        return np.minimum(np.maximum(a, -1.0), 1.0)  # np.clip's result, without its Python wrapper (~3 µs)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One step of every world with checked actions ``[B, R, ...]``: ``(reward [B, R], terminated [B, R],
        truncated [B])``. Robots whose episode ended stand still (they stay in the crowd)."""
        cfg, B, R = self.config, self.n_worlds, self.n_robots
        v, heading = kin.velocities(cfg.kinematics, cfg.actions, actions, self.heading, cfg.robot_speed)
        v = np.where(self.active[..., None], v, 0.0)
        c, rw = self.crowds, cfg.reward
        before = np.hypot(*(c.robot_goal - c.robot_pos).transpose(2, 0, 1)) if rw.progress else self._no_progress
        self.heading = np.where(self.active, heading, self.heading)
        happened = c.step(v)
        reward, terminated, timed_out = settle(
            self.active, v, happened.closest, happened.hit_human, happened.hit_wall, happened.hit_robot,
            happened.reached, self.steps, self.path_length, self.min_distance, self.intrusions, self.hit,
            self.outcome, self.time_to_goal, float(cfg.dt), float(cfg.limit), *self._reward_terms, before,
            c.robot_goal, c.robot_pos)
        if self._online is not None:
            for w in range(B):
                self._feed(w)
        return reward, terminated, timed_out

    # ---------------------------------------------------------------------------------------- reading
    def observe(self) -> dict[str, np.ndarray]:
        """Every robot's observation: each entry ``[B, R, ...]`` float32."""
        c, cfg = self.crowds, self.config
        B, R, K = self.n_worlds, self.n_robots, self.K
        pos, vel = c.robot_pos, c.robot_vel
        robot = robot_rows(c.robot_goal, pos, vel, np.cos(self.heading), np.sin(self.heading),
                           float(cfg.robot_radius), float(cfg.robot_speed))
        # Everybody each robot may observe: its world's humans, then its world's robots (itself excluded).
        humans, mask, slots = nearest_table(c.human_pos, c.human_vel, c.human_radius, c.padded, c.present, pos,
                                            vel, cfg.robot_radius, K)
        out = {"robot": robot, "humans": humans, "humans_mask": mask}
        if self._beam is not None:
            out["scan"] = _scan(pos.reshape(-1, 2), self._beam, self._segments, cfg.scan_range).reshape(B, R, -1)
        if self._online is not None:
            out["predictions"] = self._predictions(slots, c.padded.shape[1])
        return {name: value.astype(np.float32, copy=False) for name, value in out.items()}

    def info(self, w: int, r: int) -> dict:
        """Robot ``r`` of world ``w``'s metrics as Python values: `infos`' entries at ``[w, r]``, a time to goal
        not reached as None (so that equal episodes have equal infos), read without building `infos`' arrays."""
        outcome, steps = int(self.outcome[w, r]), int(self.steps[w])
        hit = self.hit[w, r]
        to_goal = float(self.time_to_goal[w, r])
        intrusions = int(self.intrusions[w, r])
        return {
            "success": outcome == 1,
            "collision": outcome == 2,
            "collision_human": bool(hit[0]),
            "collision_wall": bool(hit[1]),
            "collision_robot": bool(hit[2]),
            "timeout": outcome == 3,
            "is_success": outcome == 1,
            "time": (self.steps[w] * self.config.dt).item(),  # an int for an int dt, as `infos` gives it
            "time_to_goal": None if math.isnan(to_goal) else to_goal,
            "path_length": float(self.path_length[w, r]),
            "min_distance": float(self.min_distance[w, r]),
            "intrusions": intrusions,
            "intrusion_fraction": intrusions / max(steps, 1),
        }

    def infos(self) -> dict[str, np.ndarray]:
        """The episode metrics of every robot, ``[B, R]`` each (the module docstring lists them)."""
        time = np.broadcast_to((self.steps * self.config.dt)[:, None], (self.n_worlds, self.n_robots))
        steps = np.maximum(np.broadcast_to(self.steps[:, None], time.shape), 1)
        return {
            "success": self.outcome == 1,
            "collision": self.outcome == 2,
            "collision_human": self.hit[..., 0],
            "collision_wall": self.hit[..., 1],
            "collision_robot": self.hit[..., 2],
            "timeout": self.outcome == 3,
            "is_success": self.outcome == 1,
            "time": time.copy(),
            "time_to_goal": self.time_to_goal.copy(),
            "path_length": self.path_length.copy(),
            "min_distance": self.min_distance.copy(),
            "intrusions": self.intrusions.copy(),
            "intrusion_fraction": self.intrusions / steps,
        }

    # ------------------------------------------------------------------------------------ predictions
    def _make_online(self, seed: int):
        import sfm
        from learned.runtime.online import OnlinePredictor
        from learned.runtime.predictor import Predictor

        cfg = self.config
        if self._predictor is None:
            name = cfg.predictor or (cfg.scenario if cfg.scenario in ETH_UCY else "zara1")
            self._predictor = Predictor.from_pretrained(name, threads=1)
        walls = self.crowds.obstacles
        return OnlinePredictor(self._predictor, obstacles=walls if walls is not None else sfm.Obstacles.empty(),
                               samples=cfg.predictions, seed=seed)

    def _feed(self, w: int) -> None:
        """World ``w``'s humans and robots of now to its predictor."""
        c = self.crowds
        rows = c.padded[w][c.present[w]]
        detections = {int(r - c.padded[w][0]): tuple(c.human_pos[r]) for r in rows}
        robots = {i: tuple(c.robot_pos[w, i]) for i in range(self.n_robots)}
        self._online[w].update(float(c.time[w]), detections, robots)

    def _predictions(self, slots: np.ndarray, H: int) -> np.ndarray:
        """``[B, R, K, S, 12, 2]`` the latest prediction of each observed person (`nearest_table`'s
        ``slots``), relative to the robot; zeros for robots, empty rows and people not yet predicted."""
        B, R, K = slots.shape
        out = np.zeros((B, R, K, self.config.predictions, PRED_STEPS, 2))
        for w in range(B):
            result = self._online[w].latest
            if result is None:
                continue
            for r in range(R):
                for j in range(K):
                    person = int(slots[w, r, j])
                    if 0 <= person < H and person in result:
                        track = result[person]  # [S, 12, 2]
                        out[w, r, j] = track - self.crowds.robot_pos[w, r]
        return out


def _wall_segments(walls) -> np.ndarray:
    """``[S, 4]`` every boundary segment ``(x0, y0, x1, y1)`` of the walls (polygons by their rings)."""
    import shapely

    segments = []
    for geom in walls:
        for line in shapely.get_parts(shapely.boundary(geom) if geom.geom_type.endswith("Polygon") else geom):
            xy = np.asarray(line.coords)
            segments.append(np.concatenate([xy[:-1], xy[1:]], 1))
    return np.concatenate(segments) if segments else np.zeros((0, 4))


def _scan(origins: np.ndarray, beams: np.ndarray, segments: np.ndarray, max_range: float) -> np.ndarray:
    """``[P, beams]`` m along each beam from each origin to the first segment it meets, at most ``max_range``."""
    out = np.full((len(origins), len(beams)), max_range)
    if not len(segments):
        return out
    a, b = segments[:, :2], segments[:, 2:]
    e = b - a  # [S, 2]
    d = beams  # [Bm, 2]
    w = a[None] - origins[:, None]  # [P, S, 2]
    denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]  # [Bm, S]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[:, None, :, 0] * e[None, None, :, 1] - w[:, None, :, 1] * e[None, None, :, 0]) / denom[None]
        u = (w[:, None, :, 0] * d[None, :, None, 1] - w[:, None, :, 1] * d[None, :, None, 0]) / denom[None]
    hit = (t >= 0) & (u >= 0) & (u <= 1) & np.isfinite(t)
    t = np.where(hit, t, np.inf).min(-1)
    return np.minimum(out, t)
