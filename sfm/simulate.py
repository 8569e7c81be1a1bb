"""Stepping agents through time with the engine's forces (SPEC 2.5), for use inside other programs.

A :class:`State` is an immutable snapshot; :func:`step` returns a new one, so a caller can keep, compare or
branch states freely. Agents carry stable integer ``ids`` so that adding and removing agents between steps
never confuses who is who. Agents may live in independent worlds (``worlds``: one number per agent; no force
and no contact across worlds, the same obstacles in all), so that K scenes step in one call. A state may
carry routes (`sfm.Routes`, ``state.with_routes``): `step` then moves the routed agents' goals along them,
and `rollout` is the same loop for routed and unrouted states.
"""
from __future__ import annotations

import math
import warnings
import weakref
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Final, Literal

import numpy as np
from numba import njit

from sfm import _validate
from sfm._contact import contact_step, near_field, near_window
from sfm._threads import kernel_threads
from sfm.forces import Forces, checked_inputs, step_forces
from sfm.geometry import Obstacles
from sfm.params import DEFAULT_PARAMS, N_KINDS, Params
from sfm.periodic import Periodic, check as check_periodic

if TYPE_CHECKING:
    from sfm.routes import Routes


@dataclass(frozen=True, eq=False)
class State:
    """Agents at one instant. Build with :meth:`State.create`.

    Attributes:
        positions: ``[N, 2]`` m.
        velocities: ``[N, 2]`` m/s.
        goals: ``[N, 2]`` m.
        kinds: ``[N]`` int64, 0 = person, 1 = robot.
        desired_speed: ``[N]`` m/s.
        ids: ``[N]`` int64, unique and stable across steps.
        time: s.
        next_id: the id the next added agent gets.
        radius: ``[N]`` m, body radii (read only by the crowd preset's contact, `Params.crowd`).
        routes: the agents' routes and their progress along them (`sfm.Routes`), or None.
        worlds: ``[N]`` int64 world of each agent (agents of different worlds do not interact; the obstacles
            are every world's), or None: one world.
        groups: ``[N]`` int64 social group of each agent (-1: none; `sfm.groups`, felt with the group terms
            of `Params.crowd`), or None: nobody walks in a group.
    """

    positions: np.ndarray
    velocities: np.ndarray
    goals: np.ndarray
    kinds: np.ndarray
    desired_speed: np.ndarray
    ids: np.ndarray
    time: float = 0.0
    next_id: int = 0
    radius: np.ndarray | None = None
    routes: Routes | None = None
    worlds: np.ndarray | None = None
    groups: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.radius is None:  # built directly rather than by create: the preset's default radius
            object.__setattr__(self, "radius", np.full(len(self.positions), DEFAULT_PARAMS.body_radius))

    @classmethod
    def create(
        cls,
        positions: np.ndarray,
        goals: np.ndarray,
        velocities: np.ndarray | None = None,
        *,
        kinds: np.ndarray | None = None,
        desired_speed: float | np.ndarray | None = None,
        params: Params | None = None,
        time: float = 0.0,
        radius: float | np.ndarray | None = None,
        worlds: np.ndarray | None = None,
        obstacles: Obstacles | None = None,
        inside: Inside = "error",
        groups: np.ndarray | None = None,
    ) -> "State":
        """A validated state; velocities default to zero, desired speed to ``params.desired_speed``, radii
        to ``params.body_radius``; ``worlds`` ``[N]`` non-negative ints (None: one world); ``groups`` ``[N]``
        ints, the same number for the members of one social group, -1 for an agent alone (None: no groups).

        With ``obstacles``, agents whose centre lies inside a solid obstacle (`sfm.Obstacles.contains`) are
        handled as ``inside`` says: ``"error"`` (ValueError naming them), ``"move"`` (each moved to its radius
        plus 1 cm beyond the nearest point of the obstacle's boundary, `sfm.Obstacles.nearest_free`) or
        ``"keep"`` (left where they are: `step`'s obstacle force pushes them out, and walls that hold let
        them leave)."""
        params = DEFAULT_PARAMS if params is None else params
        pos = _validate.points("positions", positions)
        n = len(pos)
        if obstacles is not None:
            pos = _placed(pos, obstacles, inside, _validate.per_agent("radius", radius, n, params.body_radius))
        vel = np.zeros((n, 2)) if velocities is None else _validate.points("velocities", velocities, n)
        return cls(
            positions=pos,
            velocities=vel,
            goals=_validate.points("goals", goals, n),
            kinds=_validate.kinds(kinds, n, N_KINDS),
            desired_speed=_validate.per_agent("desired_speed", desired_speed, n, params.desired_speed),
            ids=np.arange(n, dtype=np.int64),
            time=float(time),
            next_id=n,
            radius=_validate.per_agent("radius", radius, n, params.body_radius),
            worlds=_validate.worlds(worlds, n),
            groups=_validate.groups(groups, n),
        )

    def __len__(self) -> int:
        return len(self.positions)

    def evolved(self, **changes) -> "State":
        """The state with ``changes`` (fields whose values are already checked), as `dataclasses.replace`
        gives it but without re-running ``__init__``: a step of a few agents makes three of these, and
        ``replace`` costs ~2 µs each (a tenth of the step's kernels)."""
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new.__dict__.update(changes)
        return new

    def add(
        self,
        positions: np.ndarray,
        goals: np.ndarray,
        velocities: np.ndarray | None = None,
        *,
        kinds: np.ndarray | None = None,
        desired_speed: float | np.ndarray | None = None,
        params: Params | None = None,
        radius: float | np.ndarray | None = None,
        worlds: np.ndarray | None = None,
        groups: np.ndarray | None = None,
    ) -> "State":
        """A new state with more agents appended; they get fresh ids (and ``worlds``, world 0 by default,
        when this state or the new agents have worlds; ``groups``, -1 by default, likewise)."""
        new = State.create(positions, goals, velocities, kinds=kinds, desired_speed=desired_speed, params=params,
                           radius=radius, worlds=worlds, groups=groups)
        m = len(new)
        return State(
            positions=np.concatenate([self.positions, new.positions]),
            velocities=np.concatenate([self.velocities, new.velocities]),
            goals=np.concatenate([self.goals, new.goals]),
            kinds=np.concatenate([self.kinds, new.kinds]),
            desired_speed=np.concatenate([self.desired_speed, new.desired_speed]),
            ids=np.concatenate([self.ids, np.arange(self.next_id, self.next_id + m, dtype=np.int64)]),
            time=self.time,
            next_id=self.next_id + m,
            radius=np.concatenate([self.radius, new.radius]),
            routes=self.routes,
            worlds=_joined(self.worlds, new.worlds, len(self), m, 0),
            groups=_joined(self.groups, new.groups, len(self), m, -1),
        )

    def remove(self, which: np.ndarray) -> "State":
        """A new state without the agents selected by a boolean mask ``[N]`` or an array of row indices."""
        which = np.asarray(which)
        keep = np.ones(len(self), dtype=bool)
        if which.dtype == bool:
            if which.shape != (len(self),):
                raise ValueError(f"remove mask must have shape ({len(self)},), got {which.shape}")
            keep &= ~which
        else:
            if which.size and (which.min() < -len(self) or which.max() >= len(self)):
                raise ValueError(f"remove index out of range for {len(self)} agents")
            keep[which] = False
        return self.select(keep)

    def select(self, keep: np.ndarray) -> "State":
        """A new state with only the rows where ``keep`` ``[N]`` is True."""
        return replace(
            self,
            positions=self.positions[keep],
            velocities=self.velocities[keep],
            goals=self.goals[keep],
            kinds=self.kinds[keep],
            desired_speed=self.desired_speed[keep],
            ids=self.ids[keep],
            radius=self.radius[keep],
            worlds=None if self.worlds is None else self.worlds[keep],
            groups=None if self.groups is None else self.groups[keep],
        )

    def with_goals(self, goals: np.ndarray) -> "State":
        """A new state with other goals ``[N, 2]``."""
        return replace(self, goals=_validate.points("goals", goals, len(self)))

    def with_routes(self, routes: Routes | None) -> "State":
        """A new state whose agents follow ``routes`` (`sfm.Routes`; None: none): each routed agent's goal is
        its current waypoint from now on, and every `step` advances them."""
        if routes is None:
            return replace(self, routes=None)
        return routes.advance(self)


def _joined(old: np.ndarray | None, new: np.ndarray | None, n_old: int, n_new: int, fill: int) -> np.ndarray | None:
    """Per-agent numbers of two states put end to end (``fill`` for the side that has none), or None if
    neither has any."""
    if old is None and new is None:
        return None
    return np.concatenate([np.full(n_old, fill, np.int64) if old is None else old,
                           np.full(n_new, fill, np.int64) if new is None else new])


Inside = Literal["error", "move", "keep"]
_INSIDE: Final = ("error", "move", "keep")


def _placed(positions: np.ndarray, obstacles: Obstacles, inside: str, radius: np.ndarray) -> np.ndarray:
    """`State.create`'s positions after its ``inside`` rule."""
    if inside not in _INSIDE:
        raise ValueError(f"inside must be one of {_INSIDE}, got {inside!r}")
    if not isinstance(obstacles, Obstacles):
        raise ValueError(f"obstacles must be an sfm.Obstacles, got {type(obstacles).__name__}")
    hit = obstacles.contains(positions)
    if not hit.any() or inside == "keep":
        return positions
    rows = np.flatnonzero(hit)
    if inside == "error":
        shown = ", ".join(str(r) for r in rows[:10]) + (" ..." if len(rows) > 10 else "")
        raise ValueError(f"{len(rows)} agent(s) inside an obstacle (rows {shown}); pass inside='move' to move "
                         "them out or inside='keep' to let the steps push them out")
    return obstacles.nearest_free(positions, radius + 0.01)


def integrate(state: State, forces: Forces, dt: float, params: Params | None = None) -> State:
    """Semi-implicit Euler: ``v <- clip(v + F dt, max_speed)``, ``x <- x + v dt`` (SPEC 2.5)."""
    params = DEFAULT_PARAMS if params is None else params
    if not (dt > 0 and np.isfinite(dt)):
        raise ValueError(f"dt must be a positive finite number, got {dt!r}")
    return _integrate(state, forces.total, dt, params)


def _integrate(state: State, total: np.ndarray, dt: float, params: Params) -> State:
    v = state.velocities + total * dt
    max_speed = params.max_speed_factor * state.desired_speed
    speed = np.hypot(v[:, 0], v[:, 1])
    too_fast = speed > max_speed
    if np.any(too_fast):
        v[too_fast] *= (max_speed[too_fast] / speed[too_fast])[:, None]
    return state.evolved(positions=state.positions + v * dt, velocities=v, time=state.time + dt)


def step(
    state: State,
    dt: float | None = None,
    *,
    obstacles: Obstacles | None = None,
    params: Params | None = None,
    threads: int | None = None,
    periodic: Periodic | None = None,
    routing: bool = False,
) -> State:
    """Advance every agent by ``dt`` (default ``params.dt``) under the total social force.

    With the paper's parameters (``Params()``) this is `integrate` of `compute_forces` (SPEC 2.5). With the
    crowd preset (`Params.crowd`) the social forces get the side preference and the arrival slow-down, and
    bodies, contact and walls that hold are integrated in sub-steps (`sfm._contact`). A routed state's goals
    then move along its routes (`sfm.Routes.advance`; arrived agents may leave the state). Agents of different
    worlds (``state.worlds``) neither push nor touch each other.

    ``periodic`` (`sfm.Periodic`, SPEC 2.8): axes that wrap around. Agents feel and touch each other across the
    seam, and after the step every position is wrapped into the ranges, its goal shifted with it by the same
    whole periods (`sfm.periodic`). Routes are refused there (a route's waypoints do not wrap).

    ``routing``: agents whose goal is hidden behind the obstacles get a route around them (`sfm.Routes.auto`,
    clearance 0.3 m), planned at the first such step for the agents there and later for each agent added; the
    state then carries the routes. Agents that see their goal walk exactly as without it. A state that already
    has routes of its own keeps them.

    ``threads``: how many threads the step's kernels use (at most Numba's pool); None: one below
    `sfm._threads.PARALLEL_MIN` agents (as fast alone, and not slowed by a busy core), the caller's Numba
    thread count from there.
    """
    if routing:
        state = _auto_routed(state, obstacles)
    with kernel_threads(len(state), threads):
        return _step(state, dt, obstacles, params, check_periodic(periodic))


def _auto_routed(state: State, obstacles: Obstacles | None) -> State:
    """`step`'s ``routing``: the state with routes for the agents whose goal is hidden (new ones included)."""
    from sfm.routes import Routes

    if obstacles is None:
        return state
    if state.routes is None:
        return state.with_routes(Routes.auto(state, obstacles))
    extended = state.routes.extended(state)
    return state if extended is state.routes else state.with_routes(extended)


def _step(state: State, dt: float | None, obstacles: Obstacles | None, params: Params | None,
          periodic: Periodic | None = None) -> State:
    params = DEFAULT_PARAMS if params is None else params
    dt = params.dt if dt is None else dt
    if not (dt > 0 and np.isfinite(dt)):
        raise ValueError(f"dt must be a positive finite number, got {dt!r}")
    n = len(state.positions)
    if (isinstance(params, Params) and (obstacles is None or isinstance(obstacles, Obstacles))
            and _validate.ready(n, (state.positions, state.velocities, state.goals),
                                (state.desired_speed, state.radius), state.kinds, N_KINDS, state.worlds, state.groups)):
        # The common case, a state whose arrays are already checked ones (every state `step` returns, and
        # one made by State.create): one compiled pass instead of the checks below.
        positions, velocities, goals, kinds, desired = (state.positions, state.velocities, state.goals,
                                                        state.kinds, state.desired_speed)
        k = params.k_by_kind()[kinds]
    else:
        _, positions, velocities, goals, kinds, desired, k = checked_inputs(
            state.positions, state.velocities, state.goals, obstacles, params, state.kinds, state.desired_speed,
            None)
        # From here on the state holds the checked arrays (float64, C-contiguous, one value per agent), also
        # when it was built by hand rather than by State.create.
        state = state.evolved(positions=positions, velocities=velocities, goals=goals, kinds=kinds,
                              desired_speed=desired,
                              radius=_validate.per_agent("radius", state.radius, len(positions), params.body_radius),
                              worlds=_validate.worlds(state.worlds, len(positions)),
                              groups=_validate.groups(state.groups, len(positions)))
    if params.contact and obstacles is not None and obstacles.abutting_pieces:
        _warn_abutting(obstacles)
    grouped = params.groups and state.groups is not None
    images = None
    if periodic is not None:
        if state.routes is not None:
            raise ValueError("a routed state cannot step in a periodic world: its waypoints do not wrap")
        if grouped:
            raise ValueError("groups cannot step in a periodic world: a group's centre does not wrap")
        state = _wrapped(state, periodic)
        positions, goals = state.positions, state.goals
        images = _images(state, params, dt, periodic)
    if params.arrival_radius > 0.0:
        desired = _arrival_speeds(positions, goals, desired, params.arrival_radius)
    near = None
    if params.headway_time > 0.0 or params.contact:
        near = near_field(state, params, dt, images)  # headway lanes and contact pairs, in one scan
        if near.speed_cap is not None:
            desired = np.minimum(desired, near.speed_cap)
    goal, agent, obstacle = step_forces(positions, velocities, goals, kinds, desired, k, obstacles, params,
                                        state.worlds, images)
    total = _total(goal, agent, obstacle, params.side_preference)
    if grouped:
        from sfm.groups import group_forces

        total += group_forces(positions, velocities, goals, state.groups, params, state.worlds)
    if not params.contact:
        state = _integrate(state, total, dt, params)
    else:
        state = contact_step(state, total, dt, obstacles, params, near)
    if periodic is not None:
        return _wrapped(state, periodic)
    return state if state.routes is None else state.routes.advance(state)


_WARNED_ABUTTING: Final = weakref.WeakSet()  # the obstacles `_warn_abutting` has spoken of


def _warn_abutting(obstacles: Obstacles) -> None:
    """Say once per `Obstacles` that its pieces abut: under the crowd preset each pushes at a joint."""
    if obstacles in _WARNED_ABUTTING:
        return
    _WARNED_ABUTTING.add(obstacles)
    warnings.warn(f"{obstacles.abutting_pieces} pair(s) of obstacle pieces touch or overlap: at each joint both "
                  "pieces push, twice the force of one wall. Build the obstacles with "
                  "Obstacles.from_geometries(..., merge=True) for a crowd simulation (docs/engine.md)",
                  UserWarning, stacklevel=4)


def _wrapped(state: State, periodic: Periodic) -> State:
    """The state with every position inside the periodic ranges, its goal moved by the same whole periods."""
    shift = periodic.wrap(state.positions)
    if not shift.any():
        return state
    return replace(state, positions=state.positions + shift, goals=state.goals + shift)


def _images(state: State, params: Params, dt: float, periodic: Periodic) -> tuple[np.ndarray, np.ndarray]:
    """The images across the seams (`Periodic.images`) of the agents within the step's longest interaction
    range: the agent cut-off, or the near field's window (contact and headway, `sfm._contact.near_window`)."""
    reach = params.interaction_reach
    if params.headway_time > 0.0 or params.contact:
        reach = max(reach, near_window(state, params, dt))
    periodic.check_reach(reach)
    return periodic.images(state.positions, reach)


@njit(cache=True)
def _arrival_speeds(positions, goals, desired, radius):
    """Desired speeds falling linearly to zero within ``radius`` of the goal (`Params.arrival_radius`)."""
    out = np.empty_like(desired)
    for p in range(positions.shape[0]):
        to_goal = math.hypot(goals[p, 0] - positions[p, 0], goals[p, 1] - positions[p, 1])
        out[p] = desired[p] * min(to_goal / radius, 1.0)
    return out


@njit(cache=True)
def _total(goal, agent, obstacle, side_preference):
    """``goal + agent + obstacle`` (eq. 4); with a side preference the agent force turned by that angle
    first (`Params.crowd`), summed as ``goal + obstacle + turned agent``."""
    out = np.empty_like(goal)
    c = math.cos(side_preference)
    s = math.sin(side_preference)
    for p in range(goal.shape[0]):
        if side_preference == 0.0:
            out[p, 0] = goal[p, 0] + agent[p, 0] + obstacle[p, 0]
            out[p, 1] = goal[p, 1] + agent[p, 1] + obstacle[p, 1]
        else:
            out[p, 0] = goal[p, 0] + obstacle[p, 0] + (c * agent[p, 0] - s * agent[p, 1])
            out[p, 1] = goal[p, 1] + obstacle[p, 1] + (s * agent[p, 0] + c * agent[p, 1])
    return out


def rollout(
    state: State,
    steps: int,
    dt: float | None = None,
    *,
    obstacles: Obstacles | None = None,
    params: Params | None = None,
    progress: bool = False,
    threads: int | None = None,
    periodic: Periodic | None = None,
    routing: bool = False,
) -> tuple[State, np.ndarray]:
    """Run ``steps`` steps and record every position; routed or not, the one stepping loop.

    Returns:
        The final state and the trajectories ``[steps + 1, N, 2]`` of the state's N agents, in its order
        (row 0 is the initial state; ``threads``, ``periodic`` and ``routing`` as `step`'s: in a periodic world
        the rows are the wrapped positions). An agent that left (a route's ``on_arrival="remove"``) is NaN from
        the step it left on, so ``np.isfinite(traj[:, :, 0]).sum(1)`` counts who is still there.
    """
    if not isinstance(steps, int | np.integer) or steps < 0:
        raise ValueError(f"steps must be a non-negative integer, got {steps!r}")
    trajectory = np.full((steps + 1, len(state), 2), np.nan)
    trajectory[0] = state.positions
    order = np.argsort(state.ids, kind="stable")
    ids = state.ids[order]
    iterator = range(steps)
    if progress:
        from tqdm import tqdm

        iterator = tqdm(iterator, desc="rollout", unit="step")
    for t in iterator:
        state = step(state, dt, obstacles=obstacles, params=params, threads=threads, periodic=periodic,
                     routing=routing)
        if len(state) == len(ids):
            trajectory[t + 1] = state.positions
        else:  # agents left: each remaining one goes to its own column
            trajectory[t + 1, order[np.searchsorted(ids, state.ids)]] = state.positions
    return state, trajectory
