"""Routes: waypoints per agent, a planner around the obstacles, and what happens on arrival (SPEC 2.7).

The social force pulls every agent straight at its goal, so an agent whose goal is hidden behind an
obstacle walks into the obstacle and stays where the goal force and the wall's push balance. A route
gives it intermediate goals that it can see.

* `RoadMap.build` and `RoadMap.route` find the shortest path from a start to a goal that keeps ``clearance`` from every obstacle.
  It builds a visibility graph over the corners of the obstacles inflated by the clearance (shapely
  buffers with mitred corners, so a corner of the inflated shape is one vertex), then runs Dijkstra on it.
  An edge is kept where the straight segment stays out of the obstacles inflated by 99 % of the clearance
  (so that edges along an inflated side count as free). The route is the waypoints after the start, the
  goal last.
* `Routes` holds the route of every agent (by id) and how far along it each agent is. A `State` carries
  it (``state.with_routes(routes)``), and `sfm.step` moves each routed agent's goal along its route after
  every step. When an agent comes within ``arrival_radius`` of a waypoint that is not its last, its next
  waypoint becomes its goal. A crowd can push an agent past a waypoint without it coming near it, into a
  corridor say, and it would then turn back against everybody else for a waypoint behind it; so an agent
  that has been slower than 0.1 m/s for ``replan_after`` seconds away from its final goal plans its route
  again from where it stands (with the `RoadMap` of `Routes.plan`). At its last waypoint it does what
  ``on_arrival`` says: ``"stop"`` (it keeps that goal and, with the crowd preset's ``arrival_radius``,
  slows to a stop on it) or ``"remove"`` (it leaves the state: an exit).
* `Routes` is immutable: each step makes new progress arrays (and a new plan where an agent re-planned),
  so a routed state can be kept and run twice with the same result, and a caller's waypoints are copied.

Use: ``state = state.with_routes(sfm.Routes.plan(state, obstacles))``, then `sfm.step` or `sfm.rollout` as for
any state; ``state.routes.arrived`` lists who arrived.
"""
from __future__ import annotations

import heapq
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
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


@dataclass(frozen=True, eq=False)
class Routes:
    """The routes of a state's agents and how far each agent is along its own: an immutable plan with
    per-agent progress (see the module docstring). A `State` carries it (``state.routes``), `sfm.step`
    advances it, and every advance returns a new one: two runs from one state are independent, and nothing
    the caller passed is ever changed.

    Build with `Routes.plan` (around obstacles) or `Routes.of` (waypoints given); attach with
    ``state.with_routes(routes)``.

    Attributes:
        ids: ``[M]`` int64, the routed agents' ids, sorted.
        waypoints: ``[M, K, 2]`` m, each route padded with its last waypoint (the final goal).
        lengths: ``[M]`` int64, waypoints per route.
        current: ``[M]`` int64, the waypoint each agent heads for now.
        slow_since: ``[M]`` s, since when each agent has been slow away from its final goal (NaN: it is not).
        done: ``[M]`` bool, reached the last waypoint.
        arrived: ids of the agents that reached their last waypoint, in the order they did.
        replans: how many times agents planned again.
        arrival_radius: m, reaching a waypoint that is not the last.
        final_radius: m, reaching the last one (``on_arrival`` applies).
        on_arrival: ``"stop"`` or ``"remove"``.
        road: the `RoadMap` to plan again on (`plan` sets it; None: no re-planning).
        replan_after: s slower than 0.1 m/s, away from the final goal, before an agent plans again.
    """

    ids: np.ndarray
    waypoints: np.ndarray
    lengths: np.ndarray
    current: np.ndarray
    slow_since: np.ndarray
    done: np.ndarray
    arrived: tuple = ()
    replans: int = 0
    arrival_radius: float = 0.5
    final_radius: float = 0.3
    on_arrival: OnArrival = "stop"
    road: RoadMap | None = None
    replan_after: float = 2.0
    seen_below: int | None = None  # `auto`: agents with smaller ids have been looked at (None: not automatic)

    def __post_init__(self) -> None:
        if self.on_arrival not in ON_ARRIVAL:
            raise ValueError(f"on_arrival must be one of {ON_ARRIVAL}, got {self.on_arrival!r}")
        for name in ("arrival_radius", "final_radius"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0 m, got {getattr(self, name)!r}")
        for a in (self.ids, self.waypoints, self.lengths, self.current, self.slow_since, self.done):
            a.flags.writeable = False  # shared by every state of a run: a write would change them all

    @classmethod
    def of(cls, routes: Mapping, **options) -> "Routes":
        """Routes from ``{agent id: waypoints [K, 2]}`` (the final goal last; copied, never changed);
        ``options`` are the attributes after ``replans``."""
        checked = {}
        for i, r in routes.items():
            r = np.array(r, dtype=float)
            if r.ndim != 2 or r.shape[1] != 2 or len(r) == 0 or not np.isfinite(r).all():
                raise ValueError(f"the route of agent {i} must be finite waypoints of shape (K >= 1, 2), got {r.shape}")
            checked[int(i)] = r
        ids = np.array(sorted(checked), dtype=np.int64)
        m = len(ids)
        waypoints, lengths = np.zeros((m, 1, 2)), np.zeros(m, np.int64)
        for row, i in enumerate(ids.tolist()):
            waypoints, lengths = _set_route(waypoints, lengths, row, checked[i])
        return cls(ids, waypoints, lengths, np.zeros(m, np.int64), np.full(m, np.nan), np.zeros(m, bool), **options)

    @classmethod
    def plan(cls, state, obstacles: Obstacles | None, goals=None, *, clearance: float = 0.3, **options) -> "Routes":
        """Routes from every agent's position to ``goals [N, 2]`` (default: the state's goals) around the
        obstacles (`RoadMap`, built once and kept for re-planning); ``options`` as in `of`."""
        goals = state.goals if goals is None else np.asarray(goals, dtype=float)
        road = RoadMap.build(obstacles, clearance)
        routes = {int(i): road.route(p, g) for i, p, g in zip(state.ids, state.positions, goals)}
        return cls.of(routes, road=road, **options)

    @classmethod
    def auto(cls, state, obstacles: Obstacles | None, *, clearance: float = 0.3, road: RoadMap | None = None,
             **options) -> "Routes":
        """Routes for the agents whose goal is hidden (`RoadMap.route` finds more than the goal itself: the
        straight line to it meets the obstacles inflated by ``clearance``); the others stay unrouted and walk
        exactly as without routes. The road map is kept for re-planning, and `extended` routes the agents
        added later in the same way (`sfm.step`'s ``routing=True``). ``options`` as in `of`."""
        road = RoadMap.build(obstacles, clearance) if road is None else road
        planned = _hidden_goal_routes(road, state.ids, state.positions, state.goals)
        return replace(cls.of(planned, road=road, **options), seen_below=int(state.next_id))

    def extended(self, state) -> "Routes":
        """These routes plus, for the agents added since (`auto`), routes where their goal is hidden."""
        if self.seen_below is None or self.road is None or state.next_id <= self.seen_below:
            return self
        new = state.ids >= self.seen_below
        planned = _hidden_goal_routes(self.road, state.ids[new], state.positions[new], state.goals[new])
        out = replace(self, seen_below=int(state.next_id))
        if not planned:
            return out
        more = Routes.of(planned)
        k = max(self.waypoints.shape[1], more.waypoints.shape[1])
        way = [np.concatenate([w, np.repeat(w[:, -1:], k - w.shape[1], axis=1)], axis=1)
               for w in (self.waypoints, more.waypoints)]
        # New agents have larger ids than every earlier one: the ids stay sorted.
        return replace(out, ids=np.concatenate([self.ids, more.ids]), waypoints=np.concatenate(way),
                       lengths=np.concatenate([self.lengths, more.lengths]),
                       current=np.concatenate([self.current, more.current]),
                       slow_since=np.concatenate([self.slow_since, more.slow_since]),
                       done=np.concatenate([self.done, more.done]))

    def advance(self, state):
        """The state with every routed agent's goal on its current waypoint (advanced past the waypoints it
        has reached, re-planned where it has been stuck), the agents that arrived removed if ``on_arrival ==
        "remove"``, and ``state.routes`` the new progress. Agents without a route keep their goals."""
        goals = state.goals.copy()
        leave = np.zeros(len(state), bool)
        routes = self
        if len(self.ids) and len(state):
            at = np.minimum(np.searchsorted(self.ids, state.ids), len(self.ids) - 1)
            rows = np.flatnonzero(self.ids[at] == state.ids)
            m, p = at[rows], state.positions[rows]
            way, lengths = self.waypoints, self.lengths
            k, last = self.current[m], lengths[m] - 1
            for _ in range(way.shape[1]):  # past every waypoint already within reach
                ahead = (k < last) & (np.hypot(*(way[m, k] - p).T) < self.arrival_radius)
                if not ahead.any():
                    break
                k = k + ahead
            slow_since = self.slow_since.copy()
            replans = self.replans
            if self.road is not None:
                stuck = self._stuck(m, state.time, state.velocities[rows], p, slow_since)
                if stuck.any():
                    way, lengths = way.copy(), lengths.copy()
                    for j in np.flatnonzero(stuck):
                        way, lengths = _set_route(way, lengths, m[j], self.road.route(p[j], way[m[j], lengths[m[j]] - 1]))
                        k[j] = 0
                        replans += 1
            current = self.current.copy()
            current[m] = k
            goals[rows] = way[m, k]
            arrive = (k == lengths[m] - 1) & (np.hypot(*(way[m, k] - p).T) < self.final_radius) & ~self.done[m]
            done = self.done.copy()
            done[m[arrive]] = True
            leave[rows[arrive]] = self.on_arrival == "remove"
            routes = replace(self, waypoints=way, lengths=lengths, current=current,
                             slow_since=slow_since, done=done,
                             arrived=self.arrived + tuple(state.ids[rows[arrive]].tolist()), replans=replans)
        state = replace(state.with_goals(goals), routes=routes)
        return state.remove(leave) if leave.any() else state

    def _stuck(self, m: np.ndarray, t: float, v: np.ndarray, p: np.ndarray, slow_since: np.ndarray) -> np.ndarray:
        """Which of the routed rows ``m`` (at ``p`` with velocities ``v``) have been slower than 0.1 m/s,
        farther than ``final_radius`` from their final goal, for ``replan_after`` seconds up to time t (their
        clock then starts again, in ``slow_since``)."""
        final = self.waypoints[m, self.lengths[m] - 1]
        slow = (np.hypot(*v.T) < 0.1) & (np.hypot(*(final - p).T) >= self.final_radius)
        since = np.where(slow, np.where(np.isnan(slow_since[m]), t, slow_since[m]), np.nan)
        stuck = slow & (t - since >= self.replan_after)
        since[stuck] = t
        slow_since[m] = since
        return stuck


def _hidden_goal_routes(road: RoadMap, ids: np.ndarray, positions: np.ndarray, goals: np.ndarray) -> dict:
    """``{id: waypoints}`` of the agents whose goal `road` does not see from where they stand."""
    if road._blocked is None or not len(ids):
        return {}
    import shapely

    lines = shapely.linestrings(np.stack([positions, goals], axis=1))
    maybe = np.flatnonzero(shapely.intersects(lines, road._blocked))  # one vectorised test before the planner
    out = {}
    for row in maybe.tolist():
        route = road.route(positions[row], goals[row])
        if len(route) > 1:
            out[int(ids[row])] = route
    return out


def _set_route(way: np.ndarray, lengths: np.ndarray, row: int, route: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``way`` and ``lengths`` (writable copies) with the route of ``row`` replaced, padded further if longer."""
    if len(route) > way.shape[1]:  # a longer route than any so far: pad every row further
        extra = len(route) - way.shape[1]
        way = np.concatenate([way, np.repeat(way[:, -1:], extra, axis=1)], axis=1)
    way[row, :len(route)] = route
    way[row, len(route):] = route[-1]
    lengths[row] = len(route)
    return way, lengths
