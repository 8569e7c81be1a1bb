"""B crowds with robots in them, stepped in one engine call: what every environment of `learned.envs` runs.

Each of the B worlds holds one episode of a `Scenario`: H humans (their own numbers per world) and R robots.
The humans are the engine's crowd (`sfm.Params.crowd`, SPEC 2.7: bodies, contact, walls that hold, side
preference, arrival), stepped at the environment's time step (CrowdNav's 0.25 s; the verification scenes
the environment tests rerun at that step pass there, tests/envs/test_crowd.py) as independent worlds of one
`sfm.step`. A robot is in the engine as an agent of kind `sfm.ROBOT` moving at its commanded velocity: the
humans feel it (the person <- robot row of SPEC 2.4) and its body pushes them, but nothing pushes it: after
the step it is where its command took it, as in CrowdNav, and a collision is counted, not prevented. With
``visible=False`` (CrowdNav's invisible robot) the humans do not see the robots at all.

Humans are stored world by world (world 0's first); `padded` indexes give each world's humans as rows of a
``[B, H_max]`` table, rebuilt only when a world resets.
"""
from __future__ import annotations

from typing import Final, NamedTuple

import numpy as np
import shapely

import sfm
from learned.envs._kernels import arrived, closest_gaps, engine_inputs
from learned.envs.scenarios import Layout, Scenario

ROBOT_RADIUS: Final = 0.3  # m, CrowdNav's robot
ROBOT_SPEED: Final = 1.0  # m/s, CrowdNav's robot's preferred speed


class Step(NamedTuple):
    """What happened to each robot in one step; arrays ``[B, R]`` (a named tuple: built every step, and a
    frozen dataclass costs several times more to make).

    Attributes:
        closest: m, the smallest gap (centre distance minus both radii) to a human during the step (the
            closest point of their straight motions, CrowdNav's ``dmin``); inf with no human.
        hit_human: a gap below zero.
        hit_wall: the robot's body touched or crossed an obstacle.
        hit_robot: it came closer than two radii to another robot of its world.
        reached: its centre within its radius of its goal.
    """

    closest: np.ndarray
    hit_human: np.ndarray
    hit_wall: np.ndarray
    hit_robot: np.ndarray
    reached: np.ndarray


class Crowds:
    """B worlds of one scenario, each with humans and ``robots`` robots.

    Args:
        scenario: the scene and its episodes.
        worlds: B.
        robots: R robots per world.
        humans: humans per world (default: the scenario's).
        dt: s, the step.
        visible: whether the humans see (and touch) the robots.
        robot_radius: m.
        threads: the engine's threads per step (`sfm.step`'s).
    """

    def __init__(self, scenario: Scenario, worlds: int, robots: int = 1, *, humans: int | None = None,
                 dt: float = 0.25, visible: bool = True, robot_radius: float = ROBOT_RADIUS,
                 threads: int | None = None) -> None:
        self.scenario = scenario
        self.n_worlds = int(worlds)
        self.n_robots = int(robots)
        self.n_humans = scenario.humans if humans is None else int(humans)
        self.dt = float(dt)
        self.visible = bool(visible)
        self.robot_radius = float(robot_radius)
        self.threads = threads
        self.params = sfm.Params.crowd()
        self.obstacles = sfm.Obstacles.from_geometries(scenario.walls, merge=True) if scenario.walls else None
        self._walls = shapely.union_all(scenario.walls) if scenario.walls else None
        if self._walls is not None:
            shapely.prepare(self._walls)
        self._solid = shapely.union_all([g for g in scenario.walls if g.geom_type.endswith("Polygon")]) \
            if scenario.walls else None
        B, R = self.n_worlds, self.n_robots
        self.robot_pos = np.zeros((B, R, 2))
        self.robot_vel = np.zeros((B, R, 2))
        self.robot_goal = np.zeros((B, R, 2))
        self.time = np.zeros(B)
        self._layouts: list[Layout | None] = [None] * B
        self._set_humans(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0),
                         np.zeros(0, np.int64))

    # ------------------------------------------------------------------------------------------ reset
    def reset(self, which: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """New episodes in the worlds ``which`` (indices), drawn with ``rngs`` (one generator each)."""
        which = np.asarray(which, dtype=np.int64).reshape(-1)
        for w, rng in zip(which, rngs):
            layout = self.scenario.place(rng, self.n_humans, self.n_robots, self.robot_radius)
            self._layouts[w] = layout
            self.robot_pos[w] = layout.robot_start
            self.robot_goal[w] = layout.robot_goal
            self.robot_vel[w] = 0.0
            self.time[w] = 0.0
        keep = ~np.isin(self.human_world, which)
        fresh = [self._layouts[w] for w in which]
        pos = np.concatenate([self.human_pos[keep], *(f.human_start for f in fresh)])
        self._set_humans(
            pos,
            np.concatenate([self.human_vel[keep], *(np.zeros_like(f.human_start) for f in fresh)]),
            np.concatenate([self.human_goal[keep], *(f.human_goal for f in fresh)]),
            np.concatenate([self.human_speed[keep], *(f.human_speed for f in fresh)]),
            np.concatenate([self.human_radius[keep], *(f.human_radius for f in fresh)]),
            np.concatenate([self.human_world[keep], *(np.full(len(f.human_start), w) for f, w in zip(fresh, which))]),
        )

    def _set_humans(self, pos, vel, goal, speed, radius, world) -> None:
        order = np.argsort(world, kind="stable")
        self.human_pos, self.human_vel, self.human_goal = pos[order], vel[order], goal[order]
        self.human_speed, self.human_radius = speed[order], radius[order]
        self.human_world = world[order].astype(np.int64)
        counts = np.bincount(self.human_world, minlength=self.n_worlds)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        h_max = int(counts.max()) if len(counts) else 0
        slot = np.arange(h_max)
        #: ``[B, H_max]`` row of each world's k-th human in the human arrays, and whether it exists.
        self.present = slot[None] < counts[:, None]
        self.padded = np.where(self.present, first[:, None] + slot[None], 0)
        R = self.n_robots
        self._kinds = np.concatenate([np.zeros(len(pos), np.int64), np.ones(self.n_worlds * R, np.int64)])
        self._worlds = np.concatenate([self.human_world, np.repeat(np.arange(self.n_worlds), R)])
        self._radius = np.concatenate([self.human_radius, np.full(self.n_worlds * R, self.robot_radius)])
        self._ids = np.arange(len(self._kinds), dtype=np.int64)
        # The engine state of a step with the robots in it, less what each step fills in (`State.evolved`).
        no_motion = np.zeros((len(self._kinds), 2))
        self._with_robots = sfm.State(positions=no_motion, velocities=no_motion, goals=no_motion, kinds=self._kinds,
                                      desired_speed=np.zeros(len(self._kinds)), ids=self._ids, radius=self._radius,
                                      worlds=self._worlds)

    # ------------------------------------------------------------------------------------------- step
    def step(self, robot_velocity: np.ndarray) -> Step:
        """Move every robot at its velocity ``[B, R, 2]`` (m/s) for one step and the humans with the engine;
        returns what happened to the robots."""
        start_h, start_r = self.human_pos, self.robot_pos
        robot_velocity = np.ascontiguousarray(robot_velocity, dtype=np.float64)
        H = len(start_h)
        if H and self.visible:  # the robots are agents of the step, walking to where their command takes them
            positions, velocities, goals, speed, moved_r = engine_inputs(
                start_h, self.human_vel, self.human_goal, self.human_speed, start_r, robot_velocity, self.dt)
            state = self._with_robots.evolved(positions=positions, velocities=velocities, goals=goals,
                                              desired_speed=speed)
        else:
            moved_r = start_r + robot_velocity * self.dt
            state = sfm.State(positions=start_h, velocities=self.human_vel, goals=self.human_goal,
                              kinds=self._kinds[:H], desired_speed=self.human_speed, ids=self._ids[:H],
                              radius=self.human_radius, worlds=self.human_world)
        if H:
            state = sfm.step(state, self.dt, obstacles=self.obstacles, params=self.params, threads=self.threads)
            self.human_pos = state.positions[:H]
            self.human_vel = state.velocities[:H]
        self.robot_pos = moved_r
        self.robot_vel = np.array(robot_velocity, dtype=np.float64)
        self.time += self.dt
        closest = self._closest(start_h, start_r)
        return Step(closest=closest, hit_human=closest < 0.0, hit_wall=self._hit_wall(start_r),
                    hit_robot=self._hit_robot(start_r),
                    reached=arrived(self.robot_pos, self.robot_goal, self.robot_radius))

    def _closest(self, start_h: np.ndarray, start_r: np.ndarray) -> np.ndarray:
        """``[B, R]`` smallest gap to a human over the step's straight motions (inf without humans)."""
        return closest_gaps(start_h, self.human_pos, start_r, self.robot_pos, self.padded, self.present,
                            self.human_radius, self.robot_radius)

    def _hit_wall(self, start_r: np.ndarray) -> np.ndarray:
        """``[B, R]`` whether a robot's step came within its radius of a wall, or ended inside a solid one."""
        if self._walls is None:
            return np.zeros((self.n_worlds, self.n_robots), bool)
        steps = shapely.linestrings(np.stack([start_r, self.robot_pos], 2).reshape(-1, 2, 2))
        hit = shapely.distance(self._walls, steps) < self.robot_radius
        if self._solid is not None and not self._solid.is_empty:
            hit |= shapely.contains_xy(self._solid, *self.robot_pos.reshape(-1, 2).T)
        return hit.reshape(self.n_worlds, self.n_robots)

    def _hit_robot(self, start_r: np.ndarray) -> np.ndarray:
        """``[B, R]`` whether a robot came closer than two radii to another of its world during the step (the
        closest point of their straight motions, as for the humans)."""
        R = self.n_robots
        if R < 2:
            return np.zeros((self.n_worlds, R), bool)
        p0 = start_r[:, None] - start_r[:, :, None]  # [B, R, R, 2]: robot j relative to robot i
        d = (self.robot_pos[:, None] - self.robot_pos[:, :, None]) - p0
        t = np.clip(-(p0 * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-12), 0.0, 1.0)
        dist = np.hypot(*(p0 + t[..., None] * d).transpose(3, 0, 1, 2))
        dist[:, np.arange(R), np.arange(R)] = np.inf
        return dist.min(-1) < 2 * self.robot_radius

    # -------------------------------------------------------------------------------------- reading
    def wall_distance(self) -> np.ndarray:
        """``[B, R]`` m from each robot's centre to the nearest obstacle (inf without obstacles)."""
        if self._walls is None:
            return np.full((self.n_worlds, self.n_robots), np.inf)
        return shapely.distance(self._walls, shapely.points(self.robot_pos.reshape(-1, 2))).reshape(
            self.n_worlds, self.n_robots)
