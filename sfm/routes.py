"""Routes: waypoints per agent, a planner around the obstacles, and what happens on arrival (SPEC 2.7).

The social force pulls every agent straight at its goal, so an agent whose goal is hidden behind an
obstacle walks into the obstacle and stays where the goal force and the wall's push balance. A route
gives it intermediate goals that it can see.

* `plan_route` finds the shortest path from a start to a goal that keeps ``clearance`` from every obstacle.
  It builds a visibility graph over the corners of the obstacles inflated by the clearance (shapely
  buffers with mitred corners, so a corner of the inflated shape is one vertex), then runs Dijkstra on it.
  An edge is kept where the straight segment stays out of the obstacles inflated by 99 % of the clearance
  (so that edges along an inflated side count as free). The route is the waypoints after the start, the
  goal last.
* `Router` holds the route of every agent (by id) and moves each agent's goal along it. When an agent
  comes within ``arrival_radius`` of a waypoint that is not its last, its next waypoint becomes its goal.
  An agent that has been slower than 0.1 m/s for ``replan_after`` seconds away from its final goal plans
  its route again from where it stands (with the `RoadMap` of `plan`). A crowd can push an agent past a
  waypoint without it coming near it, into a corridor say, and it would then turn back against everybody
  else for a waypoint behind it. Otherwise an agent carried into a corridor would turn back for a
  waypoint behind it, against everybody else.
  At its last waypoint it does what ``on_arrival`` says: ``"stop"`` (it keeps that goal and, with the
  crowd preset's ``arrival_radius``, slows to a stop on it) or ``"remove"`` (it leaves the state: an exit).

Use: ``router = Router.plan(state, obstacles, final_goals)``, then ``state = router.update(sfm.step(...))``
at every step (`Router.rollout` does both).
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from sfm.geometry import Obstacles

OnArrival = Literal["stop", "remove"]
ON_ARRIVAL = ("stop", "remove")


def _free_space(obstacles: Obstacles | None, clearance: float):
    """The obstacles as one shapely geometry inflated by ``clearance`` (walls become thin solids)."""
    from shapely.ops import unary_union

    if obstacles is None or not obstacles.n_shapes:
        return None
    return unary_union([g.buffer(clearance, join_style="mitre", mitre_limit=2.0) for g in obstacles.geometries])


@dataclass(frozen=True, eq=False)
class RoadMap:
    """The visibility graph of one set of obstacles and one clearance: reused for every route planned on it.

    Attributes:
        nodes: ``[V, 2]`` corners of the inflated obstacles that lie in free space.
        edges: per node, ``(neighbour, length)`` pairs of the nodes it sees.
        clearance: m.
    """

    nodes: np.ndarray
    edges: tuple
    clearance: float
    _blocked: object = field(repr=False, default=None)  # inflated by 99 % of the clearance: edges stay out
    _prepared: object = field(repr=False, default=None)

    @classmethod
    def build(cls, obstacles: Obstacles | None, clearance: float = 0.3) -> "RoadMap":
        """The road map around ``obstacles`` for agents that keep ``clearance`` (m, > 0) from them."""
        from shapely.geometry import Point
        from shapely.prepared import prep

        if not (clearance > 0 and math.isfinite(clearance)):
            raise ValueError(f"clearance must be a positive number of metres, got {clearance!r}")
        inflated = _free_space(obstacles, clearance)
        if inflated is None:
            return cls(np.zeros((0, 2)), (), clearance)
        blocked = _free_space(obstacles, 0.99 * clearance)
        prepared = prep(blocked)
        corners = []
        for poly in getattr(inflated, "geoms", [inflated]):
            for ring in [poly.exterior, *poly.interiors]:
                corners += list(ring.coords)[:-1]
        nodes = np.array([c for c in corners if not prepared.contains(Point(c))] or np.zeros((0, 2)), dtype=float)
        nodes = nodes.reshape(-1, 2)
        edges: list[list] = [[] for _ in range(len(nodes))]
        for i in range(len(nodes)):
            for j in range(i + 1, len(nodes)):
                if _visible(prepared, nodes[i], nodes[j]):
                    d = float(np.hypot(*(nodes[i] - nodes[j])))
                    edges[i].append((j, d))
                    edges[j].append((i, d))
        return cls(nodes, tuple(tuple(e) for e in edges), clearance, blocked, prepared)

    def route(self, start, goal) -> np.ndarray:
        """The waypoints ``[K, 2]`` of the shortest path from ``start`` to ``goal`` (the goal last; just the goal
        when it is in sight or when no path exists)."""
        start = np.asarray(start, dtype=float).reshape(2)
        goal = np.asarray(goal, dtype=float).reshape(2)
        if self._prepared is None or _visible(self._prepared, start, goal, ends_free=True):
            return goal[None].copy()
        n = len(self.nodes)
        # Dijkstra from the start (node n) to the goal (node n + 1) over the road map plus both ends.
        from_start = [(i, float(np.hypot(*(self.nodes[i] - start)))) for i in range(n)
                      if _visible(self._prepared, start, self.nodes[i], ends_free=True)]
        to_goal = {i: float(np.hypot(*(self.nodes[i] - goal))) for i in range(n)
                   if _visible(self._prepared, self.nodes[i], goal, ends_free=True)}
        dist = np.full(n + 2, math.inf)
        prev = np.full(n + 2, -1)
        dist[n] = 0.0
        heap = [(0.0, n)]
        while heap:
            d, u = heapq.heappop(heap)
            if d > dist[u]:
                continue
            if u == n + 1:
                break
            out = from_start if u == n else list(self.edges[u]) + ([(n + 1, to_goal[u])] if u in to_goal else [])
            for w, length in out:
                if d + length < dist[w]:
                    dist[w] = d + length
                    prev[w] = u
                    heapq.heappush(heap, (d + length, w))
        if not math.isfinite(dist[n + 1]):
            return goal[None].copy()  # unreachable: head straight for it (the forces do what they can)
        path = []
        u = prev[n + 1]
        while u != n:
            path.append(self.nodes[u])
            u = prev[u]
        return np.array(path[::-1] + [goal])


def _visible(prepared, a: np.ndarray, b: np.ndarray, ends_free: bool = False) -> bool:
    """Whether the segment a-b stays out of the blocked region (``ends_free``: an end inside it, an agent
    that stands closer to a wall than the clearance, does not block the segment by itself)."""
    from shapely.geometry import LineString, Point

    if np.allclose(a, b):
        return True
    line = LineString([a, b])
    if not prepared.intersects(line):
        return True
    if not ends_free:
        return False
    # Trim the ends that lie inside the blocked region and test the middle.
    length = line.length
    lo, hi = 0.0, length
    for _ in range(40):
        if not prepared.contains(Point(line.interpolate(lo))):
            break
        lo += min(0.05, length / 40)
    for _ in range(40):
        if not prepared.contains(Point(line.interpolate(hi))):
            break
        hi -= min(0.05, length / 40)
    if hi <= lo:
        return True
    middle = LineString([line.interpolate(lo), line.interpolate(hi)])
    return not prepared.intersects(middle) or middle.length < 1e-9


@dataclass
class Router:
    """The routes of a state's agents, by id (see the module docstring).

    Attributes:
        routes: agent id -> waypoints ``[K, 2]`` (the final goal last).
        arrival_radius: m, reaching a waypoint that is not the last.
        final_radius: m, reaching the last one (``on_arrival`` applies).
        on_arrival: ``"stop"`` or ``"remove"``.
        arrived: ids of the agents that reached their last waypoint, in the order they did.
        road: the `RoadMap` to plan again on (`plan` sets it; None: no re-planning).
        replan_after: s slower than 0.1 m/s, away from the final goal, before an agent plans again.
        replans: how many times agents planned again.
    """

    routes: dict
    arrival_radius: float = 0.5
    final_radius: float = 0.3
    on_arrival: OnArrival = "stop"
    arrived: list = field(default_factory=list)
    road: RoadMap | None = None
    replan_after: float = 2.0
    replans: int = 0
    # The routes as arrays, one row per routed id (sorted), so that `update` needs no loop over agents:
    # waypoints padded with the last one [M, K, 2], route lengths, current waypoint, time slow since (NaN:
    # not slow), arrived.
    _ids: np.ndarray = field(default=None, repr=False)
    _way: np.ndarray = field(default=None, repr=False)
    _len: np.ndarray = field(default=None, repr=False)
    _k: np.ndarray = field(default=None, repr=False)
    _slow: np.ndarray = field(default=None, repr=False)
    _done: np.ndarray = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.on_arrival not in ON_ARRIVAL:
            raise ValueError(f"on_arrival must be one of {ON_ARRIVAL}, got {self.on_arrival!r}")
        for name in ("arrival_radius", "final_radius"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0 m, got {getattr(self, name)!r}")
        for i, r in self.routes.items():
            r = np.asarray(r, dtype=float)
            if r.ndim != 2 or r.shape[1] != 2 or len(r) == 0 or not np.isfinite(r).all():
                raise ValueError(f"the route of agent {i} must be finite waypoints of shape (K >= 1, 2), got {r.shape}")
            self.routes[i] = r
        self._ids = np.array(sorted(int(i) for i in self.routes), dtype=np.int64)
        m = len(self._ids)
        self._way = np.zeros((m, max([len(r) for r in self.routes.values()] or [1]), 2))
        self._len = np.zeros(m, np.int64)
        for row, i in enumerate(self._ids.tolist()):
            self._set_route(row, self.routes[i])
        self._k = np.zeros(m, np.int64)
        self._slow = np.full(m, np.nan)
        self._done = np.zeros(m, bool)

    def _set_route(self, row: int, route: np.ndarray) -> None:
        if len(route) > self._way.shape[1]:  # a longer route than any so far: pad every row further
            extra = len(route) - self._way.shape[1]
            self._way = np.concatenate([self._way, np.repeat(self._way[:, -1:], extra, axis=1)], axis=1)
        self._way[row, :len(route)] = route
        self._way[row, len(route):] = route[-1]
        self._len[row] = len(route)
        self.routes[int(self._ids[row])] = route

    @classmethod
    def plan(cls, state, obstacles: Obstacles | None, goals=None, *, clearance: float = 0.3, **options) -> "Router":
        """Routes from every agent's position to ``goals [N, 2]`` (default: the state's goals) around the
        obstacles (`RoadMap`, built once); ``options`` go to `Router`."""
        goals = state.goals if goals is None else np.asarray(goals, dtype=float)
        road = RoadMap.build(obstacles, clearance)
        routes = {int(i): road.route(p, g) for i, p, g in zip(state.ids, state.positions, goals)}
        return cls(routes, road=road, **options)

    def update(self, state):
        """The state with every routed agent's goal on its current waypoint (advanced past the waypoints it
        has reached), and the agents that arrived removed if ``on_arrival == "remove"``. Agents without a
        route keep their goals."""
        goals = state.goals.copy()
        leave = np.zeros(len(state), bool)
        if len(self._ids) and len(state):
            at = np.minimum(np.searchsorted(self._ids, state.ids), len(self._ids) - 1)
            rows = np.flatnonzero(self._ids[at] == state.ids)
            m, p = at[rows], state.positions[rows]
            k, last = self._k[m], self._len[m] - 1
            for _ in range(self._way.shape[1]):  # past every waypoint already within reach
                ahead = (k < last) & (np.hypot(*(self._way[m, k] - p).T) < self.arrival_radius)
                if not ahead.any():
                    break
                k = k + ahead
            if self.road is not None:
                for j in np.flatnonzero(self._stuck(m, state.time, state.velocities[rows], p)):
                    self._set_route(m[j], self.road.route(p[j], self._way[m[j], self._len[m[j]] - 1]))
                    k[j] = 0
                    self.replans += 1
            self._k[m] = k
            goals[rows] = self._way[m, k]
            arrive = ((k == self._len[m] - 1) & (np.hypot(*(self._way[m, k] - p).T) < self.final_radius)
                      & ~self._done[m])
            self._done[m[arrive]] = True
            self.arrived.extend(state.ids[rows[arrive]].tolist())
            leave[rows[arrive]] = self.on_arrival == "remove"
        state = state.with_goals(goals)
        return state.remove(leave) if leave.any() else state

    def _stuck(self, m: np.ndarray, t: float, v: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Which of the routed rows ``m`` (at ``p`` with velocities ``v``) have been slower than 0.1 m/s,
        farther than ``final_radius`` from their final goal, for ``replan_after`` seconds up to time t (their
        clock then starts again)."""
        final = self._way[m, self._len[m] - 1]
        slow = (np.hypot(*v.T) < 0.1) & (np.hypot(*(final - p).T) >= self.final_radius)
        since = np.where(slow, np.where(np.isnan(self._slow[m]), t, self._slow[m]), np.nan)
        stuck = slow & (t - since >= self.replan_after)
        since[stuck] = t
        self._slow[m] = since
        return stuck

    def rollout(self, state, steps: int, dt: float | None = None, *, obstacles: Obstacles | None = None,
                params=None) -> tuple:
        """``steps`` steps of `sfm.step` with the goals kept on the routes; the final state and the number of
        agents in it after each step ``[steps + 1]``."""
        from sfm.simulate import step

        state = self.update(state)
        counts = [len(state)]
        for _ in range(steps):
            state = self.update(step(state, dt, obstacles=obstacles, params=params))
            counts.append(len(state))
        return state, np.array(counts)
