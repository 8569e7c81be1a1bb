"""The public force computation: goal, agent and obstacle forces with their angle bins (SPEC 2.1-2.6)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np

from sfm import _validate
from sfm._agents import agent_forces
from sfm._obstacles import obstacle_forces
from sfm._threads import chunks, kernel_threads, serial
from sfm.bins import bin_thresholds, reference_headings
from sfm.geometry import Obstacles
from sfm.neighbors import CellGrid, compact_worlds, largest_world
from sfm.params import DEFAULT_PARAMS, N_KINDS, Params
from sfm.periodic import Periodic, check as check_periodic, with_images

BinFrame = Literal["world", "heading"]
_SMALL_SCENE = 48
NeighborSearch = Literal["grid", "all_pairs"]


@dataclass(frozen=True)
class Forces:
    """Forces on N agents, m/s² (unit mass). Arrays are float64 and C-contiguous.

    Attributes:
        goal: ``[N, 2]`` goal force ``k (v0 - v)`` (eq. 1).
        agent: ``[N, 2]`` sum of the forces from other agents (eq. 3, or eq. 2 with ``agent_model="helbing"``).
        obstacle: ``[N, 2]`` sum of the obstacle forces (eq. 2).
        total: ``[N, 2]`` ``goal + agent + obstacle`` (eq. 4).
        agent_bins: ``[N, M, 2]`` agent forces summed per angle bin (eq. 9), in ``bin_frame``.
        obstacle_bins: ``[N, M, 2]`` obstacle forces summed per angle bin (eq. 10), in ``bin_frame``.
        headings: ``[N]`` reference heading of each agent used by the bins, radians.
        time_to_collision: ``[N]`` ``min_q t_qp`` of SPEC 2.3 before the ``t_min`` clip, s; inf when no agent
            approaches inside the cone (always inf with ``agent_model="helbing"``).
        bin_frame: ``"world"`` or ``"heading"`` (x ahead, y to the left).
    """

    goal: np.ndarray
    agent: np.ndarray
    obstacle: np.ndarray
    total: np.ndarray
    agent_bins: np.ndarray
    obstacle_bins: np.ndarray
    headings: np.ndarray
    time_to_collision: np.ndarray
    bin_frame: str

    def __len__(self) -> int:
        return len(self.total)

    @property
    def n_bins(self) -> int:
        return self.agent_bins.shape[1]


def compute_forces(
    positions: np.ndarray,
    velocities: np.ndarray,
    goals: np.ndarray,
    *,
    obstacles: Obstacles | None = None,
    params: Params | None = None,
    kinds: np.ndarray | None = None,
    desired_speed: float | np.ndarray | None = None,
    k: float | np.ndarray | None = None,
    n_bins: int = 4,
    bin_frame: BinFrame = "world",
    headings: np.ndarray | None = None,
    neighbor_search: NeighborSearch = "grid",
    worlds: np.ndarray | None = None,
    periodic: Periodic | None = None,
    threads: int | None = None,
) -> Forces:
    """Social forces on every agent of a scene.

    Args:
        positions: ``[N, 2]`` m. N = 0 and N = 1 are valid.
        velocities: ``[N, 2]`` m/s.
        goals: ``[N, 2]`` m; an agent standing on its goal (closer than 1e-9 m) has zero desired velocity.
        obstacles: static obstacles (``sfm.Obstacles``) or None.
        params: model parameters; ``sfm.Params()`` by default.
        kinds: ``[N]`` int, 0 = person (default), 1 = robot; interactions are looked up by pair of kinds.
        desired_speed: scalar or ``[N]`` m/s, >= 0; default ``params.desired_speed``.
        k: scalar or ``[N]`` inverse relaxation time, 1/s, >= 0; default by kind (``params.k_person``,
            ``params.k_robot``).
        n_bins: number M of angle bins (SPEC 2.6).
        bin_frame: ``"world"`` or ``"heading"``: the frame of the bin vectors.
        headings: ``[N]`` radians, the reference heading of agents slower than ``params.heading_min_speed``
            (default +x).
        neighbor_search: ``"grid"`` (O(N) at constant density) or ``"all_pairs"`` (O(N²) reference).
        worlds: ``[N]`` non-negative ints: agents of different worlds do not push each other (independent
            scenes in one call: a predictor's samples, a vectorised environment's episodes), while every world
            feels the same obstacles; the result equals one call per world. None: one world.
        periodic: axes that wrap around (`sfm.Periodic`, SPEC 2.8): agents feel their neighbours across the
            seam at the nearest copy. Obstacles are not copied. None: no wrapping.
        threads: how many threads the kernels use (at most Numba's pool); None: one below
            `sfm._threads.PARALLEL_MIN` agents, the caller's Numba thread count from there (as `sfm.step`).

    Returns:
        The :class:`Forces`.

    Raises:
        ValueError: naming the array and row of any NaN/inf, wrong shape, mismatched length or negative speed.
    """
    params, positions, velocities, goals, kinds_, speed0, k_ = checked_inputs(
        positions, velocities, goals, obstacles, params, kinds, desired_speed, k)
    with kernel_threads(len(positions), threads):
        return _forces(positions, velocities, goals, obstacles, params, kinds_, speed0, k_, n_bins, bin_frame,
                       headings, neighbor_search, worlds, check_periodic(periodic))


def _forces(positions, velocities, goals, obstacles, params, kinds_, speed0, k_, n_bins, bin_frame, headings,
            neighbor_search, worlds, periodic) -> Forces:
    """`compute_forces` of checked inputs."""
    n = len(positions)
    headings_ = None if headings is None else _validate.per_agent("headings", headings, n, 0.0, nonnegative=False)
    worlds_ = _validate.worlds(worlds, n)
    thresholds = bin_thresholds(n_bins)
    if bin_frame not in ("world", "heading"):
        raise ValueError(f"bin_frame must be 'world' or 'heading', got {bin_frame!r}")
    if neighbor_search not in ("grid", "all_pairs"):
        raise ValueError(f"neighbor_search must be 'grid' or 'all_pairs', got {neighbor_search!r}")

    goal = np.empty((n, 2))
    _goal_force(positions, velocities, goals, speed0, k_, goal)
    cos_h, sin_h = reference_headings(velocities, headings_, params.heading_min_speed)
    bins = (cos_h, sin_h, thresholds, bin_frame == "heading")  # what both kernels need to bin their forces
    if periodic is None:
        agent, agent_bins, ttc = _agent_terms(positions, velocities, kinds_, params, bins, neighbor_search, worlds_)
    else:  # agent forces do not change under a shift by whole periods: they are those of the wrapped copies
        periodic.check_reach(params.interaction_reach)
        inside = positions + periodic.wrap(positions)
        images = periodic.images(inside, params.interaction_reach)
        agent, agent_bins, ttc = _agent_terms(inside, velocities, kinds_, params, bins, neighbor_search, worlds_,
                                              images)
    obstacle, obstacle_bins = _obstacle_terms(positions, obstacles, params, bins)
    total = goal + agent + obstacle
    return Forces(
        goal=goal,
        agent=agent,
        obstacle=obstacle,
        total=total,
        agent_bins=agent_bins,
        obstacle_bins=obstacle_bins,
        headings=np.arctan2(sin_h, cos_h),
        time_to_collision=ttc,
        bin_frame=bin_frame,
    )


def step_forces(positions: np.ndarray, velocities: np.ndarray, goals: np.ndarray, kinds: np.ndarray,
                desired_speed: np.ndarray, k: np.ndarray, obstacles: Obstacles | None, params: Params,
                worlds: np.ndarray | None = None, images: tuple[np.ndarray, np.ndarray] | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``goal``, ``agent`` and ``obstacle`` fields of `compute_forces` ``[N, 2]``, equal bit for bit, without
    the bins, headings and times to collision that a simulation step does not read (`sfm.step`). The inputs
    are those `checked_inputs` returns (and ``worlds`` as `sfm._validate.worlds` returns them; ``images`` as
    `_agent_terms` takes them)."""
    n = len(positions)
    goal = np.empty((n, 2))
    _goal_force(positions, velocities, goals, desired_speed, k, goal)
    # One world-frame bin is the total, and the kernels then read no heading for the bins: any unit vector
    # will do, and with the crowd preset's field of view (``rear_push``) it is the direction to the goal.
    heading = (np.ones(n), np.zeros(n)) if params.rear_push >= 1.0 else _goal_directions(positions, goals)
    bins = heading + (bin_thresholds(1), False)
    agent, _, _ = _agent_terms(positions, velocities, kinds, params, bins, "grid", worlds, images, params.rear_push)
    obstacle, _ = _obstacle_terms(positions, obstacles, params, bins)
    return goal, agent, obstacle


def _goal_directions(positions: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(cos, sin)`` ``[N]`` of each agent's direction to its goal; +x for an agent on its goal."""
    n = len(positions)
    cos_h, sin_h = np.empty(n), np.empty(n)
    _goal_directions_into(positions, goals, cos_h, sin_h)
    return cos_h, sin_h


@numba.njit(cache=True, error_model="numpy")
def _goal_directions_into(positions, goals, cos_h, sin_h):
    for p in range(positions.shape[0]):
        dx = goals[p, 0] - positions[p, 0]
        dy = goals[p, 1] - positions[p, 1]
        norm = math.hypot(dx, dy)
        if norm < 1e-9:
            cos_h[p], sin_h[p] = 1.0, 0.0
        else:
            cos_h[p], sin_h[p] = dx / norm, dy / norm


@numba.njit(cache=True)
def _sorted_inputs(positions, velocities, kinds, order):
    """The agent kernel's inputs in the grid's ``order``: x, y, vx, vy, kinds (contiguous arrays) and whether
    any agent is a robot; one pass instead of five NumPy gathers."""
    n = order.shape[0]
    xs, ys, vxs, vys = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    kinds_s = np.empty(n, np.int64)
    robots = False
    for i in range(n):
        p = order[i]
        xs[i], ys[i] = positions[p, 0], positions[p, 1]
        vxs[i], vys[i] = velocities[p, 0], velocities[p, 1]
        kinds_s[i] = kinds[p]
        robots = robots or kinds[p] != 0
    return xs, ys, vxs, vys, kinds_s, robots


def checked_inputs(positions, velocities, goals, obstacles, params, kinds, desired_speed, k) -> tuple:
    """``(params, positions, velocities, goals, kinds, desired_speed, k)`` checked and as the kernels take
    them (float64 or int64, C-contiguous, per agent); a ValueError names the first bad input."""
    params = DEFAULT_PARAMS if params is None else params
    if not isinstance(params, Params):
        raise ValueError(f"params must be an sfm.Params, got {type(params).__name__}")
    positions = _validate.points("positions", positions)
    n = len(positions)
    velocities = _validate.points("velocities", velocities, n)
    goals = _validate.points("goals", goals, n)
    kinds_ = _validate.kinds(kinds, n, N_KINDS)
    speed0 = _validate.per_agent("desired_speed", desired_speed, n, params.desired_speed)
    k_ = params.k_by_kind()[kinds_] if k is None else _validate.per_agent("k", k, n, 0.0)
    if obstacles is not None and not isinstance(obstacles, Obstacles):
        raise ValueError(
            f"obstacles must be an sfm.Obstacles (see Obstacles.from_geometries), got {type(obstacles).__name__}"
        )
    return params, positions, velocities, goals, kinds_, speed0, np.ascontiguousarray(k_, dtype=np.float64)


def _agent_terms(positions: np.ndarray, velocities: np.ndarray, kinds: np.ndarray, params: Params, bins: tuple,
                  neighbor_search: NeighborSearch, worlds: np.ndarray | None = None,
                  images: tuple[np.ndarray, np.ndarray] | None = None, rear_push: float = 1.0
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Agent forces ``[N, 2]``, their bins ``[N, M, 2]`` and times to collision ``[N]`` (the `Forces` fields),
    through the cell grid or all pairs (within each world of ``worlds``). ``bins`` is ``(cos_h, sin_h,
    thresholds, heading_frame)``. ``images`` ``(source, shift)`` (`sfm.periodic.Periodic.images`): the agents
    also feel those copies of their neighbours across a periodic world's seam."""
    if images is not None and len(images[0]):
        n = len(positions)
        source, shift = images
        agent, agent_bins, ttc = _agent_terms(
            with_images(source, positions, shift), with_images(source, velocities), with_images(source, kinds),
            params, (with_images(source, bins[0]), with_images(source, bins[1])) + bins[2:], neighbor_search,
            None if worlds is None else with_images(source, worlds), rear_push=rear_push)
        return agent[:n], agent_bins[:n], ttc[:n]
    n, n_bins = len(positions), len(bins[2])  # M: one threshold per bin
    agent = np.zeros((n, 2))
    agent_bins = np.zeros((n, n_bins, 2))
    ttc = np.full(n, math.inf)
    if n < 2:
        return agent, agent_bins, ttc
    # Below a few dozen agents a world is cheaper to scan whole than through a grid, and equal to it.
    worlds = compact_worlds(worlds)
    largest = largest_world(worlds, n)
    person_cutoff, robot_cutoff = params.cutoffs
    if neighbor_search == "grid" and largest > _SMALL_SCENE:
        reach = max(person_cutoff, robot_cutoff)
        if person_cutoff < robot_cutoff and _validate.extremes(kinds)[1] == 0:
            reach = person_cutoff  # without robots every neighbour is a person
        grid = CellGrid.build(positions, reach, worlds=worlds)
    else:
        grid = CellGrid.all_pairs(n, worlds)
    xs, ys, vxs, vys, kinds_s, robots = _sorted_inputs(positions, velocities, kinds, grid.order)
    serial(agent_forces)(
        xs,
        ys,
        vxs,
        vys,
        kinds_s,
        robots,
        *grid.kernel_args(),
        params.pair_table(),
        params.agent_model == "zanlungo",
        params.delta == "predicted",
        params.t_min,
        math.cos(params.cone_angle),
        person_cutoff**2,
        robot_cutoff**2,
        params.max_exponent,
        rear_push,
        *bins,
        chunks(n),
        max(grid.max_candidates(), 1),
        agent,
        agent_bins,
        ttc,
    )
    return agent, agent_bins, ttc


def _obstacle_terms(positions: np.ndarray, obstacles: Obstacles | None, params: Params, bins: tuple
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle forces ``[N, 2]`` and their bins ``[N, M, 2]`` (zero without obstacles)."""
    n, n_bins = len(positions), len(bins[2])  # M: one threshold per bin
    obstacle = np.zeros((n, 2))
    obstacle_bins = np.zeros((n, n_bins, 2))
    if obstacles is None or not obstacles.n_shapes or not n:
        return obstacle, obstacle_bins
    o = params.obstacle
    serial(obstacle_forces)(
        positions,
        *obstacles.kernel_args(),
        *obstacles.grid(params.obstacle_cutoff).kernel_args(),
        o.A,
        o.B,
        o.d,
        params.obstacle_cutoff,
        params.max_exponent,
        *bins,
        chunks(n),
        obstacle,
        obstacle_bins,
    )
    return obstacle, obstacle_bins


def goal_force(
    positions: np.ndarray, velocities: np.ndarray, goals: np.ndarray, desired_speed: np.ndarray, k: np.ndarray
) -> np.ndarray:
    """``k (s e - v)`` with ``e`` the unit vector to the goal (zero on the goal), ``[N, 2]`` float64 (SPEC 2.1).

    Args:
        positions, velocities, goals: ``[N, 2]`` each.
        desired_speed: s, scalar or ``[N]`` m/s, >= 0.
        k: scalar or ``[N]`` 1/s, >= 0.

    Raises:
        ValueError: naming the array and row of a NaN/inf, a wrong shape or length, or a negative value.
    """
    positions = _validate.points("positions", positions)
    n = len(positions)
    velocities = _validate.points("velocities", velocities, n)
    goals = _validate.points("goals", goals, n)
    desired_speed = _validate.per_agent("desired_speed", desired_speed, n, 0.0)
    k = _validate.per_agent("k", k, n, 0.0)
    out = np.empty((n, 2))
    _goal_force(positions, velocities, goals, desired_speed, k, out)
    return out


@numba.njit(cache=True, error_model="numpy")
def _goal_force(positions, velocities, goals, desired_speed, k, out):
    # One pass instead of NumPy's eight temporaries (0.19 ms at N = 10 000); the same operations.
    for p in range(positions.shape[0]):
        tx = goals[p, 0] - positions[p, 0]
        ty = goals[p, 1] - positions[p, 1]
        dist = math.hypot(tx, ty)
        scale = desired_speed[p] / dist if dist >= 1e-9 else 0.0
        out[p, 0] = k[p] * (tx * scale - velocities[p, 0])
        out[p, 1] = k[p] * (ty * scale - velocities[p, 1])
