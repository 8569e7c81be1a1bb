"""The scenario kit: what every engine scenario of this project is built and measured with.

The verification suite (`sfm.verification`), the sweep's simulation grids (`learned.apps.sweep.simulations`)
and the engine demo (`learned.apps.engine_demo`) place their people, run them and measure them with these
functions, so that "closest approach" or "crossed a wall" means one thing everywhere. The engine
benchmark's room (`sfm.benchmark_room`, which the benchmark and its peers run) is the kit's fixed scene.

* Placement: `place` (uniform, at least a gap apart) and `lattice` (a jittered square lattice, n of its
  points at random); `wall_obstacles` (line segments as merged engine obstacles).
* Running: `simulate`, ``seconds`` of `sfm.rollout` at ``dt`` (`DT` unless told otherwise).
* Measures: `closest_approach` (of all agents, or of the walking ones), `crossings` (of a wall line outside
  its door) and `outside_count` (positions outside the walkable area).

A new scenario goes where it is used (a check in `sfm.verification`, a study in the sweep's table) and
builds on these.
"""
from __future__ import annotations

import math

import numpy as np

from sfm.geometry import Obstacles
from sfm.params import Params
from sfm.simulate import State, rollout

DT = 0.05  # s: the time step every scenario runs at unless told otherwise (the verification's reference column)


# -------------------------------------------------------------------------------------------- placement
def place(rng: np.random.Generator, n: int, x0: float, x1: float, y0: float, y1: float, gap: float = 0.5
          ) -> np.ndarray:
    """``[n, 2]`` positions drawn uniformly in the box, each at least ``gap`` from the others (raises when
    the box cannot hold them after 200 000 draws)."""
    out: list[np.ndarray] = []
    for _ in range(200_000):
        if len(out) == n:
            break
        p = rng.uniform([x0, y0], [x1, y1])
        if all(math.hypot(*(p - q)) >= gap for q in out):
            out.append(p)
    if len(out) < n:
        raise ValueError(f"{n} agents {gap} m apart do not fit in [{x0}, {x1}] x [{y0}, {y1}]")
    return np.array(out).reshape(n, 2)


def lattice(rng: np.random.Generator, n: int, box: tuple[float, float, float, float], spacing: float) -> np.ndarray:
    """``n`` points in ``box`` (x0, y0, x1, y1): cells of a square lattice of pitch ``spacing`` chosen at
    random, each jittered by up to ±10 % of the pitch (ValueError if the box cannot hold them)."""
    x0, y0, x1, y1 = box
    xs, ys = np.arange(x0, x1, spacing), np.arange(y0, y1, spacing)
    cells = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    if len(cells) < n:
        raise ValueError(f"{n} agents do not fit {len(cells)} places {spacing} m apart")
    chosen = cells[rng.choice(len(cells), n, replace=False)]
    return chosen + rng.uniform(-0.1, 0.1, chosen.shape) * spacing


def exit_choice(positions: np.ndarray, exits: np.ndarray, widths: np.ndarray, speed: float = 1.34,
                flow: float = 1.5) -> np.ndarray:
    """``[N]`` the exit (row of ``exits [E, 2]``, door widths ``[E]`` m) each agent at ``positions [N, 2]``
    takes: the one it expects to be out of soonest, the nearest first. Agents choose one after the other,
    nearest to any exit first; for each exit the expected time is the walk (straight-line distance over
    ``speed``) plus the wait behind those who chose it before, at ``flow`` P/(m s) through its width. An
    uncrowded exit is the nearest; a crowded one sends some to a farther one."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    exits = np.asarray(exits, dtype=float).reshape(-1, 2)
    capacity = flow * np.asarray(widths, dtype=float).reshape(len(exits))
    distance = np.hypot(*(positions[:, None] - exits[None]).transpose(2, 0, 1))
    queued = np.zeros(len(exits))
    choice = np.empty(len(positions), np.int64)
    for row in np.argsort(distance.min(axis=1), kind="stable").tolist():
        expected = distance[row] / speed + queued / capacity
        choice[row] = int(np.argmin(expected))
        queued[choice[row]] += 1
    return choice


def wall_obstacles(*segments) -> Obstacles:
    """Engine obstacles of line strings given as point lists, merged (a wall of pieces pushes as one)."""
    from shapely.geometry import LineString

    return Obstacles.from_geometries([LineString(s) for s in segments], merge=True)


# ---------------------------------------------------------------------------------------------- running
def simulate(state: State, seconds: float, dt: float = DT, obstacles: Obstacles | None = None,
             params: Params | None = None, threads: int | None = None) -> tuple[State, np.ndarray]:
    """``seconds`` of `sfm.rollout` at ``dt`` (``threads`` as `sfm.step`'s): the final state and the positions
    ``[steps + 1, N, 2]``."""
    return rollout(state, int(round(seconds / dt)), dt, obstacles=obstacles, params=params, threads=threads)


# --------------------------------------------------------------------------------------------- measures
def closest_approach(traj: np.ndarray, dt: float | None = None, min_speed: float = 0.0) -> float:
    """The smallest distance between two centres over a run ``[T, N, 2]`` (inf for fewer than 2 agents).

    With ``min_speed`` > 0 (and ``dt``), only pairs that both walk faster than that count, at the steps
    after the first (a step's speed is its move from the step before): people standing at a shared goal may
    touch, the collision-predictive force scaling with the walker's own speed. Agents that left (NaN) do not
    count.
    """
    if traj.shape[1] < 2:
        return math.inf
    if min_speed > 0.0:
        if dt is None:
            raise ValueError("closest_approach with min_speed needs dt")
        speed = np.linalg.norm(np.diff(traj, axis=0), axis=-1) / dt
        frames = [(traj[t], speed[t - 1] > min_speed) for t in range(1, len(traj))]
    else:
        frames = [(frame, np.ones(traj.shape[1], bool)) for frame in traj]
    best = math.inf
    for frame, counted in frames:
        p = frame[counted & np.isfinite(frame[:, 0])]
        if len(p) < 2:
            continue
        d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
        np.fill_diagonal(d, np.inf)
        best = min(best, float(d.min()))
    return best


def crossings(traj: np.ndarray, y_wall: float, gap: tuple[float, float] | None = None) -> int:
    """Moves of a run ``[T, N, 2]`` across the line y = y_wall outside the opening ``gap = (x0, x1)`` (a move
    from or to NaN, an agent that left, is none)."""
    y0, y1 = traj[:-1, :, 1] - y_wall, traj[1:, :, 1] - y_wall
    cross = (np.sign(y0) != np.sign(y1)) & np.isfinite(y0) & np.isfinite(y1)
    if gap is None:
        return int(cross.sum())
    t = np.where(cross, y0 / np.where(cross, y0 - y1, 1.0), 0.0)
    x = traj[:-1, :, 0] + t * (traj[1:, :, 0] - traj[:-1, :, 0])
    return int((cross & ((x <= gap[0]) | (x >= gap[1]))).sum())


def outside_count(traj: np.ndarray, region) -> int:
    """How many (frame, agent) positions of a run lie outside the walkable ``region`` (a shapely polygon; NaN
    positions, agents that left, are nowhere)."""
    from shapely import contains_xy

    here = np.isfinite(traj[..., 0]) & np.isfinite(traj[..., 1])
    return int((~contains_xy(region, traj[..., 0], traj[..., 1]) & here).sum())
