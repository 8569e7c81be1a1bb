"""Verification scenarios for the crowd preset, after the tests of the RiMEA guideline and JuPedSim's
verification suite: each builds a scene, runs it with `sfm.step` and returns what it measured together
with the pass criterion. `sofgan simulate --scenario NAME` runs one and prints it; `python -m
bench.verification` runs them all and writes `docs/verification.md`'s table and pictures.

Every scenario takes the parameters (default `sfm.Params.crowd`), the time step and a seed, and returns a
`Check`; they are built and measured with the scenario kit (`sfm.scenes`). The criteria: bodies 0.2 m: no two centres closer than 0.3 m (an overlap of at most 0.1 m, our
bound for a preset whose contact forces keep bodies apart). Walls: no centre crosses one. Door flow:
within the 1.3-1.9 P/(m s) of the literature (Seyfried et al. 2009, Kretz et al. 2006). Fundamental
diagram: mean speed falls with density and stays within 0.15 m/s RMS of Weidmann (1993) over 0.5-3 P/m²,
in a periodic corridor (`sfm.Periodic`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from sfm.geometry import Obstacles
from sfm.params import Params
from sfm.periodic import Periodic
from sfm.routes import Routes
from sfm.scenes import DT, closest_approach, crossings, outside_count, place, simulate, wall_obstacles
from sfm.simulate import State, rollout, step

MIN_GAP = 0.3  # m: two 0.2 m bodies may squeeze to 0.3 m between centres, not closer
FLOW_RANGE = (1.3, 1.9)  # P/(m s), specific flow through a bottleneck, the literature's spread


@dataclass
class Check:
    """The outcome of one scenario: its numbers, the criterion in words, and whether it passed."""

    name: str
    passed: bool
    criterion: str
    numbers: dict = field(default_factory=dict)
    trajectory: np.ndarray | None = field(default=None, repr=False)  # [T, N, 2] when recorded

    def line(self) -> str:
        nums = ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in self.numbers.items())
        return f"{'PASS' if self.passed else 'FAIL'}  {self.name}: {nums}  ({self.criterion})"


def weidmann(density) -> np.ndarray:
    """Weidmann's (1993) mean walking speed, m/s, at ``density`` P/m²: 1.34 (1 − exp(−1.913 (1/ρ − 1/5.4)))."""
    rho = np.asarray(density, dtype=float)
    return 1.34 * (1.0 - np.exp(-1.913 * (1.0 / rho - 1.0 / 5.4)))


# ------------------------------------------------------------------------------------------------ scenarios
def free_flow(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """RiMEA test 1: one person walks 40 m along a 2 m corridor at 1.33 m/s; 26-34 s (RiMEA: 'within the
    time the speed allows')."""
    walls = wall_obstacles([(-1, -1), (45, -1)], [(-1, 1), (45, 1)])
    state = State.create([[0.0, 0.0]], [[100.0, 0.0]], [[1.33, 0.0]], desired_speed=1.33, params=params)
    t, n = 0.0, 0
    while state.positions[0, 0] < 40.0 and n < 10_000:
        state = step(state, dt, obstacles=walls, params=params)
        t += dt
        n += 1
    return Check("free flow (RiMEA 1)", 26.0 <= t <= 34.0, "40 m at 1.33 m/s in 26-34 s", {"seconds": t})


def rotated_free_flow(params: Params, dt: float = DT, seed: int = 0, angle: float = 30.0) -> Check:
    """JuPedSim's rotated free flow: RiMEA 1 with the corridor and the walk turned by ``angle`` degrees. The
    time must match the unrotated run's within one step (the engine has no preferred axis)."""
    c, s_ = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    rot = np.array([[c, -s_], [s_, c]])
    turn = lambda pts: [tuple(rot @ np.asarray(q, float)) for q in pts]  # noqa: E731
    from shapely.geometry import LineString

    walls = Obstacles.from_geometries([LineString(turn([(-1, -1), (45, -1)])), LineString(turn([(-1, 1), (45, 1)]))],
                                      merge=True)
    e = rot @ np.array([1.0, 0.0])
    state = State.create([[0.0, 0.0]], [rot @ [100.0, 0.0]], [1.33 * e], desired_speed=1.33, params=params)
    t, n = 0.0, 0
    while float(state.positions[0] @ e) < 40.0 and n < 10_000:
        state = step(state, dt, obstacles=walls, params=params)
        t += dt
        n += 1
    straight = free_flow(params, dt, seed).numbers["seconds"]
    return Check(f"free flow rotated {angle:g}°", abs(t - straight) <= dt + 1e-9 and 26.0 <= t <= 34.0,
                 "the unrotated time within one step", {"seconds": t, "unrotated_s": straight})


def standing_person(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """A walker exactly behind a standing person in open space: it goes around without touching closer than
    0.3 m and stops on its goal 5 m beyond."""
    state = State.create([[0.0, 0.0], [3.0, 0.0]], [[8.0, 0.0], [3.0, 0.0]], params=params)
    end, traj = simulate(state, 15.0, dt, None, params)
    closest = closest_approach(traj)
    reached = float(np.hypot(*(end.positions[0] - [8.0, 0.0])))
    return Check("standing person", closest >= MIN_GAP and reached < 0.1,
                 "closest >= 0.3 m, goal reached", {"closest_m": closest, "goal_error_m": reached}, traj)


def narrow_corridor(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """A standing person in a 0.7 m corridor (two bodies need 0.8 m): the walker behind never passes, i.e. its
    centre never comes level with the person's along the corridor. (Not "stays 0.3 m behind along x": two
    bodies 0.4 m apart, each up to 0.15 m off the axis, can stand 0.27 m apart along x without passing.)"""
    walls = wall_obstacles([(-5, -0.35), (20, -0.35)], [(-5, 0.35), (20, 0.35)])
    state = State.create([[0.0, 0.0], [3.0, 0.0]], [[10.0, 0.0], [3.0, 0.0]], params=params)
    _, traj = simulate(state, 15.0, dt, walls, params)
    closest = closest_approach(traj)
    behind = bool((traj[:, 0, 0] < traj[:, 1, 0]).all())
    inside = bool(np.abs(traj[:, :, 1]).max() < 0.35)
    return Check("standing person, 0.7 m corridor", closest >= MIN_GAP and behind and inside,
                 "never passes, closest >= 0.3 m, stays inside", {"closest_m": closest, "passed": not behind}, traj)


def overtaking(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """A 1.6 m/s walker exactly behind a 0.8 m/s one: it overtakes without coming closer than 0.3 m."""
    state = State.create([[0.0, 0.0], [1.5, 0.0]], [[40.0, 0.0], [40.0, 0.0]], [[1.6, 0.0], [0.8, 0.0]],
                         desired_speed=np.array([1.6, 0.8]), params=params)
    _, traj = simulate(state, 20.0, dt, None, params)
    closest = closest_approach(traj)
    ahead = bool((traj[:, 0, 0] > traj[:, 1, 0] + 1.0).any())
    return Check("aligned overtaking", closest >= MIN_GAP and ahead, "overtakes, closest >= 0.3 m",
                 {"closest_m": closest, "overtook": ahead}, traj)


def offset_overtaking(params: Params, dt: float = DT, seed: int = 0, offset: float = 0.25) -> Check:
    """JuPedSim's offset overtaking: as `overtaking` with the slow walker ``offset`` m to the side (less than
    two radii: their bodies would still collide on a straight line)."""
    state = State.create([[0.0, 0.0], [1.5, offset]], [[40.0, 0.0], [40.0, offset]], [[1.6, 0.0], [0.8, 0.0]],
                         desired_speed=np.array([1.6, 0.8]), params=params)
    _, traj = simulate(state, 20.0, dt, None, params)
    closest = closest_approach(traj)
    ahead = bool((traj[:, 0, 0] > traj[:, 1, 0] + 1.0).any())
    return Check(f"offset overtaking ({offset:g} m)", closest >= MIN_GAP and ahead, "overtakes, closest >= 0.3 m",
                 {"closest_m": closest, "overtook": ahead}, traj)


def around_pillar(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """JuPedSim's goal around a pillar: a walker whose straight path to its goal, 4 m beyond a 1 m x 1 m
    pillar, runs through the pillar's centre. Routed (`sfm.Routes`), it goes around and stops on the goal,
    and its centre never enters the pillar. (On the forces alone it stops in front of the pillar, where the
    goal force and the pillar's push balance exactly: the local minimum routes exist for.)"""
    from shapely.geometry import Point, box

    block = box(-0.5, -0.5, 0.5, 0.5)
    pillar = Obstacles.from_geometries([block], merge=True)
    state = State.create([[-5.0, 0.0]], [[4.5, 0.0]], params=params)
    state = state.with_routes(Routes.plan(state, pillar, clearance=0.4))
    end, traj = rollout(state, int(round(20.0 / dt)), dt, obstacles=pillar, params=params)
    entered = int(sum(block.contains(Point(*q)) for q in traj[:, 0]))
    reached = float(np.hypot(*(end.positions[0] - [4.5, 0.0])))
    return Check("around a pillar", reached < 0.1 and entered == 0, "goal reached within 0.1 m, pillar never entered",
                 {"goal_error_m": reached, "inside_pillar": entered}, traj)


def counterflow(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """15 against 15 in a 4 m corridor."""
    rng = np.random.default_rng(seed)
    left, right = place(rng, 15, -6, -1, -1.5, 1.5), place(rng, 15, 1, 6, -1.5, 1.5)
    walls = wall_obstacles([(-12, -2), (12, -2)], [(-12, 2), (12, 2)])
    state = State.create(np.vstack([left, right]), np.vstack([left + [14, 0], right - [14, 0]]), params=params)
    _, traj = simulate(state, 12.0, dt, walls, params)
    closest = closest_approach(traj)
    crossed = crossings(traj, -2.0) + crossings(traj, 2.0)
    return Check("counter-flow", closest >= MIN_GAP and crossed == 0, "closest >= 0.3 m, no wall crossed",
                 {"closest_m": closest, "wall_crossings": crossed}, traj)


def bottleneck(params: Params, dt: float = DT, seed: int = 0, width: float = 1.0, agents: int = 100,
               seconds: float = 90.0) -> Check:
    """``agents`` people through a door of ``width`` m in a thin wall: the specific flow between the passages at
    10 % and 70 % of the crowd (`specific_flow`: for 100 people the 10th and the 70th), closest approach and wall
    crossings."""
    rng = np.random.default_rng(seed)
    pos = place(rng, agents, -5, 5, -12, -0.5)
    h = width / 2
    walls = wall_obstacles([(-30, 0), (-h, 0)], [(h, 0), (30, 0)])
    state = State.create(pos, np.tile([0.0, 8.0], (agents, 1)), params=params)
    end, traj = simulate(state, seconds, dt, walls, params)
    closest = closest_approach(traj)
    through = traj[:, :, 1] > 0
    first = np.where(through.any(0), through.argmax(0), -1) * dt
    times = np.sort(first[first >= 0])
    flow = specific_flow(times, agents, width)
    crossed = crossings(traj, 0.0, gap=(-h, h))
    ok = FLOW_RANGE[0] <= flow <= FLOW_RANGE[1] and crossed == 0 and (dt != DT or closest >= MIN_GAP)
    return Check(f"bottleneck {width:g} m", ok, "1.3-1.9 P/(m s), no wall crossed, closest >= 0.3 m at dt 0.05",
                 {"flow": flow, "through": int(len(times)), "closest_m": closest, "wall_crossings": crossed}, traj)


ROOMS = {  # name: (x0, x1, depth, door centre as a share of the width) of `door_room`'s room, m
    "square": (-5.0, 5.0, 10.0, 0.5),
    "wide": (-10.0, 10.0, 5.0, 0.5),
    "deep": (-2.5, 2.5, 20.0, 0.5),
    "corner": (-5.0, 5.0, 10.0, None),  # the door's right jamb is the room's right wall
}


def door_room(params: Params, dt: float = DT, seed: int = 0, room: str = "square", width: float = 1.0,
              agents: int = 100, seconds: float = 300.0) -> dict:
    """``agents`` people leave a closed room through one door of ``width`` m in its top wall (y = 0; `ROOMS`
    names the rooms), each heading for a point 10 m beyond the door, routed around the walls where the door is
    out of sight (`sfm.step`'s ``routing``), and leaving the run 2 m past the wall. Returns the specific flow
    ``flow`` (P/(m s), between the passages at 10 % and 70 % of the crowd, as `bottleneck`), ``through``,
    ``seconds`` (the last passage), ``closest_m`` (closest two centres inside the room) and ``wall_crossings``
    (moves across the top wall beside the door, between the room's side walls)."""
    x0, x1, depth, _ = ROOMS[room]
    lo_x, hi_x = door_span(room, width)
    walls = wall_obstacles([(lo_x, 0.0), (x0, 0.0), (x0, -depth), (x1, -depth), (x1, 0.0), (hi_x, 0.0)])
    rng = np.random.default_rng(seed)
    state = State.create(place(rng, agents, x0 + 0.3, x1 - 0.3, -depth + 0.3, -0.5),
                         np.tile([(lo_x + hi_x) / 2, 10.0], (agents, 1)), params=params)
    passed: dict[int, float] = {}
    closest, crossed = math.inf, 0
    for k in range(int(round(seconds / dt))):
        before = state
        state = step(state, dt, obstacles=walls, params=params, routing=True)
        p0, p1 = before.positions, state.positions  # no agent leaves inside a step: the rows match
        out = (p0[:, 1] <= 0.0) & (p1[:, 1] > 0.0)
        x_at = p0[:, 0] + (p1[:, 0] - p0[:, 0]) * np.where(out, -p0[:, 1] / np.where(out, p1[:, 1] - p0[:, 1], 1), 0)
        # Through the top wall: beside the door and within the room's width (beyond it there is no wall: a
        # person who left can walk around the room's outer corner).
        crossed += int(np.count_nonzero(out & (((x_at >= x0) & (x_at <= lo_x)) | ((x_at >= hi_x) & (x_at <= x1)))))
        for i in state.ids[out].tolist():
            passed.setdefault(i, (k + 1) * dt)
        inside = p1[:, 1] < 0.0
        if np.count_nonzero(inside) > 1:
            closest = min(closest, closest_approach(p1[inside][None]))
        state = state.remove(p1[:, 1] > 2.0)
        if len(state) == 0:
            break
    times = np.sort(np.array(list(passed.values())))
    return {"flow": specific_flow(times, agents, width), "through": int(len(times)),
            "seconds": float(times[-1]) if len(times) else math.inf, "closest_m": float(closest),
            "wall_crossings": crossed}


def door_span(room: str, width: float) -> tuple[float, float]:
    """``(lo, hi)`` x of the door of ``width`` m in the top wall of `ROOMS`' ``room``."""
    x0, x1, _, share = ROOMS[room]
    lo = x1 - width if share is None else x0 + share * (x1 - x0) - width / 2
    return lo, lo + width


def specific_flow(times: np.ndarray, agents: int, width: float) -> float:
    """P/(m s) through a door of ``width`` m between the passages at 10 % and 70 % of ``agents`` (sorted passage
    times ``times``, s); 0 when fewer passed."""
    lo, hi = int(round(0.1 * agents)), min(int(round(0.7 * agents)), len(times) - 1)
    return float((hi - lo) / (times[hi] - times[lo]) / width) if hi > lo and times[hi] > times[lo] else 0.0


def door_flow(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """A crowd of 100 leaves the closed 10 m x 10 m room through a 1 m door in the middle of a wall (the issue
    of a door flow measured only in the open, `bottleneck`): within the literature's band."""
    numbers = door_room(params, dt, seed)
    ok = FLOW_RANGE[0] <= numbers["flow"] <= FLOW_RANGE[1] and numbers["through"] == 100 \
        and numbers["wall_crossings"] == 0
    return Check("1 m door of a closed room", ok, "1.3-1.9 P/(m s), everybody out, no wall crossed", numbers)


def pillar_exit(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """50 people whose exit is hidden behind a flat pillar, routed around it (`sfm.Routes`): all get out."""
    from shapely.geometry import box

    rng = np.random.default_rng(seed)
    pillar = Obstacles.from_geometries([box(-2.0, -0.25, 2.0, 0.25)], merge=True)
    state = State.create(place(rng, 50, -3, 3, -8, -2), np.tile([0.0, 2.0], (50, 1)), params=params)
    state = state.with_routes(Routes.plan(state, pillar, clearance=0.4, on_arrival="remove"))
    end, _ = rollout(state, int(round(60.0 / dt)), dt, obstacles=pillar, params=params)
    return Check("exit behind a pillar", len(end.routes.arrived) == 50, "all 50 out within 60 s",
                 {"out": len(end.routes.arrived)})


def _routed_exit(state: State, routes: Routes, walls: Obstacles, region, seconds: float, dt: float,
                 params: Params) -> tuple[int, int]:
    """Run agents that leave on arrival until all have left or ``seconds`` have passed; returns how many
    arrived and how many (step, agent) positions fell outside the walkable ``region``."""
    state = state.with_routes(routes)
    outside = 0
    for _ in range(int(round(seconds / dt))):
        state = step(state, dt, obstacles=walls, params=params)
        outside += outside_count(state.positions[None], region)
        if len(state) == 0:
            break
    return len(state.routes.arrived), outside


def corner(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """RiMEA test 6: 20 people walk along a 2 m corridor that turns left by 90 degrees, routed around the
    corner: all arrive, and nobody leaves the corridor (passes through a wall)."""
    from shapely.geometry import Polygon

    region = Polygon([(0, 0), (12, 0), (12, 12), (10, 12), (10, 2), (0, 2)])  # 12 m east, then 10 m north
    walls = Obstacles.from_geometries([region.exterior], merge=True)
    rng = np.random.default_rng(seed)
    state = State.create(place(rng, 20, 0.5, 6.0, 0.4, 1.6, gap=0.5), np.tile([11.0, 11.0], (20, 1)), params=params)
    routes = Routes.plan(state, walls, clearance=0.35, on_arrival="remove", final_radius=1.0)  # out at the end
    arrived, outside = _routed_exit(state, routes, walls, region, 60.0, dt, params)
    return Check("corner (RiMEA 6)", arrived == 20 and outside == 0, "all 20 arrive, nobody outside",
                 {"arrived": arrived, "outside": outside})


def two_rooms(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """After RiMEA test 12: 150 people in a 10 m x 10 m room leave through a 1 m x 5 m corridor into a second
    room of the same size and on to its far side. Thin walls; routes around them. All 150 must arrive and
    nobody may be outside the walkable area at any step."""
    from shapely.geometry import Polygon, box
    from shapely.ops import unary_union

    region = unary_union([box(0, 0, 10, 10), box(10, 4.5, 15, 5.5), box(15, 0, 25, 10)])
    walls = Obstacles.from_geometries([Polygon(region.exterior).exterior], merge=True)
    rng = np.random.default_rng(seed)
    state = State.create(place(rng, 150, 0.5, 9.0, 0.5, 9.5, gap=0.55), np.tile([24.0, 5.0], (150, 1)), params=params)
    routes = Routes.plan(state, walls, clearance=0.3, on_arrival="remove", final_radius=1.5)
    arrived, outside = _routed_exit(state, routes, walls, region, 240.0, dt, params)
    return Check("two rooms and a corridor (RiMEA 12)", arrived == 150 and outside == 0,
                 "150 of 150 arrive, nobody outside", {"arrived": arrived, "outside": outside})


def demographics(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """RiMEA test 7: 50 adults get walking speeds from the guideline's distribution for 20-50-year-olds
    (uniform between 1.2 and 1.6 m/s here, a stand-in for its table). Walking apart in the open, each must
    keep its own speed: the measured speeds follow the assigned ones (within 2 %)."""
    rng = np.random.default_rng(seed)
    speeds = rng.uniform(1.2, 1.6, 50)
    start = np.column_stack([np.zeros(50), np.arange(50) * 3.0])  # 3 m apart: nobody meets anybody
    state = State.create(start, start + [200.0, 0.0], start * 0 + [[1.0, 0.0]] * speeds[:, None],
                         desired_speed=speeds, params=params)
    _, traj = simulate(state, 20.0, dt, None, params)
    half = len(traj) // 2  # the second half of the run: everybody is up to speed
    measured = (traj[-1, :, 0] - traj[half, :, 0]) / ((len(traj) - 1 - half) * dt)
    worst = float(np.max(np.abs(measured / speeds - 1.0)))
    return Check("demographics (RiMEA 7)", worst <= 0.02, "each keeps its assigned speed (within 2 %)",
                 {"worst_relative_error": worst, "mean_speed": float(measured.mean())})


def premovement(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """RiMEA test 5: 10 people in an 8 m x 5 m room with a 1 m door get premovement times uniformly
    distributed between 10 and 100 s, and each must stand until its own time and then set off: the first
    step at which it walks faster than 0.1 m/s lies within 1 s after its time. A premovement time is a
    desired speed of zero until then (`State.desired_speed`; the crowd preset's arrival slow-down then keeps
    the agent still); everybody must be out, nobody outside the room."""
    from shapely import contains_xy
    from shapely.geometry import box

    rng = np.random.default_rng(seed)
    region = box(0.0, 0.0, 8.0, 5.0)
    walls = wall_obstacles([(8.0, 3.0), (8.0, 5.0), (0.0, 5.0), (0.0, 0.0), (8.0, 0.0), (8.0, 2.0)])
    start = rng.uniform(10.0, 100.0, 10)
    speed = np.full(10, 1.34)
    state = State.create(place(rng, 10, 0.5, 7.0, 0.5, 4.5, gap=0.8), np.tile([11.0, 2.5], (10, 1)),
                         desired_speed=0.0, params=params)
    moved = np.full(10, math.inf)
    outside, out = 0, np.zeros(10, bool)
    for k in range(int(round(130.0 / dt))):
        state = replace(state, desired_speed=np.where(state.time + 1e-9 >= start, speed, 0.0))
        state = step(state, dt, obstacles=walls, params=params, routing=True)
        fast = np.hypot(*state.velocities.T) > 0.1
        moved = np.where(fast & ~np.isfinite(moved), state.time, moved)
        out |= state.positions[:, 0] > 8.0  # through the door
        outside += int(np.count_nonzero(~out & ~contains_xy(region, *state.positions.T)))
        if out.all():
            break
    late = moved - start
    ok = bool(np.all((late >= 0.0) & (late <= 1.0))) and bool(out.all()) and outside == 0
    return Check("premovement (RiMEA 5)", ok, "each sets off within 1 s after its own time, all out",
                 {"earliest_s": float(late.min()), "latest_s": float(late.max()), "out": int(out.sum()),
                  "outside": outside})


def route_allocation(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """RiMEA test 10, as a 2-D floor: six 5 m x 4 m rooms along one side of a 30 m x 2 m corridor, 1 m doors,
    exits at both ends of the corridor. The people of the three left rooms are allocated to the right exit
    and those of the three right rooms to the left one (so the two streams cross in the corridor); each
    must leave through its own exit, routed there by the engine (`sfm.step`'s ``routing``)."""
    rng = np.random.default_rng(seed)
    pieces = [[(0.0, 0.0), (30.0, 0.0)], [(0.0, 2.0), (0.0, 6.0), (30.0, 6.0), (30.0, 2.0)]]
    doors = [2.5 + 5.0 * i for i in range(6)]
    cuts = [0.0] + [c for x in doors for c in (x - 0.5, x + 0.5)] + [30.0]
    pieces += [[(a, 2.0), (b, 2.0)] for a, b in zip(cuts[::2], cuts[1::2])]
    pieces += [[(5.0 * i, 2.0), (5.0 * i, 6.0)] for i in range(1, 6)]
    walls = wall_obstacles(*pieces)
    pos = np.concatenate([place(rng, 5, 5.0 * i + 0.5, 5.0 * i + 4.5, 2.5, 5.5, gap=0.6) for i in range(6)])
    to_right = np.repeat(np.arange(6) < 3, 5)
    state = State.create(pos, np.where(to_right[:, None], [34.0, 1.0], [-4.0, 1.0]), params=params)
    right, left = set(), set()
    for _ in range(int(round(120.0 / dt))):
        state = step(state, dt, obstacles=walls, params=params, routing=True)
        x = state.positions[:, 0]
        right |= set(state.ids[x > 31.0].tolist())
        left |= set(state.ids[x < -1.0].tolist())
        state = state.remove((x > 31.0) | (x < -1.0))
        if len(state) == 0:
            break
    wrong = len(right - set(np.flatnonzero(to_right).tolist())) + len(left - set(np.flatnonzero(~to_right).tolist()))
    ok = len(right) + len(left) == 30 and wrong == 0
    return Check("route allocation (RiMEA 10)", ok, "all 30 out, each through its allocated exit",
                 {"out": len(right) + len(left), "wrong_exit": wrong, "still_in": len(state)})


def exit_choice(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """RiMEA test 11: 200 people crowd the left third of a 20 m x 10 m room with a 1 m exit in the middle of
    each end wall. They choose their exits by the expected time to get out (`sfm.scenes.exit_choice`: the
    walk plus the wait behind those ahead at a door's flow). The guideline expects most to take the
    nearer exit and some the farther one; everybody must get out."""
    from sfm.scenes import exit_choice as choose

    rng = np.random.default_rng(seed)
    walls = wall_obstacles([(0.0, 5.5), (0.0, 10.0), (20.0, 10.0), (20.0, 5.5)],
                           [(0.0, 4.5), (0.0, 0.0), (20.0, 0.0), (20.0, 4.5)])
    pos = place(rng, 200, 0.5, 6.5, 0.5, 9.5, gap=0.45)
    exits = np.array([[0.0, 5.0], [20.0, 5.0]])
    choice = choose(pos, exits, np.array([1.0, 1.0]))
    state = State.create(pos, np.where(choice[:, None] == 0, [-4.0, 5.0], [24.0, 5.0]), params=params)
    out = 0
    for _ in range(int(round(240.0 / dt))):
        state = step(state, dt, obstacles=walls, params=params, routing=True)
        gone = (state.positions[:, 0] < -1.0) | (state.positions[:, 0] > 21.0)
        out += int(np.count_nonzero(gone))
        state = state.remove(gone)
        if len(state) == 0:
            break
    near = float(np.mean(choice == 0))
    ok = 0.5 < near < 1.0 and out == 200
    return Check("exit choice (RiMEA 11)", ok, "most take the nearer exit, some the farther, all 200 out",
                 {"nearer_share": near, "out": out})


def large_room(params: Params, dt: float = DT, seed: int = 0, agents: int = 1000) -> Check:
    """RiMEA test 9: ``agents`` people leave a 30 m x 20 m room through four 1 m exits, two in each long
    wall near the corners, each person to its nearest exit; then again with the exits of one wall closed.
    The guideline expects the second evacuation to take about twice as long: the ratio must be 1.6-2.4."""
    from shapely.geometry import LineString

    rng = np.random.default_rng(seed)
    pos = place(rng, agents, 1.0, 29.0, 1.0, 19.0, gap=0.5)
    times = []
    crossed = 0
    for doors in (((4.0, 0.0), (26.0, 0.0), (4.0, 20.0), (26.0, 20.0)), ((4.0, 0.0), (26.0, 0.0))):
        walls = []
        for y in (0.0, 20.0):
            xs = sorted(d[0] for d in doors if d[1] == y)
            cuts = [0.0] + [c for x in xs for c in (x - 0.5, x + 0.5)] + [30.0]
            walls += [LineString([(a, y), (b, y)]) for a, b in zip(cuts[::2], cuts[1::2])]
        walls += [LineString([(0, 0), (0, 20)]), LineString([(30, 0), (30, 20)])]
        obstacles = Obstacles.from_geometries(walls, merge=True)
        exits = np.array([(x, -1.5 if y == 0.0 else 21.5) for x, y in doors])
        nearest = exits[np.argmin(np.hypot(*(pos[:, None] - exits[None]).transpose(2, 0, 1)), axis=1)]
        state = State.create(pos, nearest, params=params)
        state = state.with_routes(Routes.plan(state, obstacles, clearance=0.3, on_arrival="remove", final_radius=1.0))
        t_out = math.inf
        for n in range(int(round(900.0 / dt))):
            before_ids, before = state.ids, state.positions
            state = step(state, dt, obstacles=obstacles, params=params)
            # ids stay sorted as agents leave: the rows of the agents still here, one step earlier
            crossed += _room_crossings(before[np.searchsorted(before_ids, state.ids)], state.positions, doors)
            if len(state) == 0:
                t_out = (n + 1) * dt
                break
        times.append(t_out)
    ratio = times[1] / times[0]
    return Check("large room, 4 and 2 exits (RiMEA 9)",
                 1.6 <= ratio <= 2.4 and math.isfinite(times[1]) and crossed == 0,
                 "everybody out, no wall crossed; 2 exits take 1.6-2.4x as long as 4",
                 {"four_exits_s": times[0], "two_exits_s": times[1], "ratio": ratio, "wall_crossings": crossed})


def _room_crossings(p0: np.ndarray, p1: np.ndarray, doors) -> int:
    """Moves ``p0 -> p1`` ``[n, 2]`` across a wall of `large_room`'s 30 m x 20 m room anywhere but a door."""
    count = 0
    for y in (0.0, 20.0):
        cross = np.sign(p0[:, 1] - y) != np.sign(p1[:, 1] - y)
        t = np.where(cross, (y - p0[:, 1]) / np.where(cross, p1[:, 1] - p0[:, 1], 1.0), 0.0)
        x = p0[:, 0] + t * (p1[:, 0] - p0[:, 0])
        in_door = np.zeros(len(x), bool)
        for dx, dy in doors:
            in_door |= (dy == y) & (np.abs(x - dx) < 0.5)
        count += int((cross & (x > 0.0) & (x < 30.0) & ~in_door).sum())
    for x_wall in (0.0, 30.0):
        cross = np.sign(p0[:, 0] - x_wall) != np.sign(p1[:, 0] - x_wall)
        t = np.where(cross, (x_wall - p0[:, 0]) / np.where(cross, p1[:, 0] - p0[:, 0], 1.0), 0.0)
        yy = p0[:, 1] + t * (p1[:, 1] - p0[:, 1])
        count += int((cross & (yy > 0.0) & (yy < 20.0)).sum())
    return count


def fundamental_diagram(params: Params, dt: float = DT, seed: int = 0,
                        densities: tuple = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)) -> Check:
    """Mean speed against density in a periodic 20 m x 4 m corridor (`sfm.Periodic`: agents leaving at
    x = 20 m come back at x = 0 and feel each other across the seam), averaged over the second 10 s of a
    20 s run, against Weidmann."""
    speeds = np.array([corridor_speed(rho, params, dt, seed) for rho in densities])
    target = weidmann(densities)
    rms = float(np.sqrt(np.mean((speeds - target) ** 2)))
    falls = bool(np.all(np.diff(speeds) < 0))
    numbers = {"rms_m_s": rms, "falls": falls}
    numbers.update({f"v@{rho:g}": float(v) for rho, v in zip(densities, speeds)})
    return Check("fundamental diagram", rms <= FD_RMS and falls,
                 f"speed falls with density, <= {FD_RMS:g} m/s RMS of Weidmann", numbers)


FD_RMS = 0.15  # m/s: the fundamental diagram's largest RMS distance from Weidmann's


def corridor_speed(density: float, params: Params, dt: float = DT, seed: int = 0, length: float = 20.0,
                   width: float = 4.0, seconds: float = 20.0, bidirectional: bool = False) -> float:
    """Mean speed, m/s, along the walking direction at ``density`` P/m² in the periodic corridor of
    `fundamental_diagram` (a jittered lattice at t = 0), averaged over the second half of ``seconds``.
    ``bidirectional``: every other agent of the lattice walks the other way (counter-flow)."""
    pos, heading = corridor_lattice(density, length, width, seed, bidirectional)
    n = len(pos)
    # The walls run past both ends by more than the obstacle cut-off: the same walls on either side of the seam.
    walls = wall_obstacles([(-10, 0), (length + 10, 0)], [(-10, width), (length + 10, width)])
    state = State.create(pos, pos + np.column_stack([heading * 1000.0, np.zeros(n)]), params=params)
    steps = int(round(seconds / dt))
    periodic = Periodic(x=(0.0, length))
    speeds = []
    for k in range(steps):
        state = step(state, dt, obstacles=walls, params=params, periodic=periodic)
        if k * dt >= seconds / 2:
            speeds.append(float(np.mean(state.velocities[:, 0] * heading)))
    return float(np.mean(speeds))


def corridor_lattice(density: float, length: float, width: float, seed: int = 0, bidirectional: bool = False
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The start of `corridor_speed`: ``density`` P/m² on a lattice over the corridor ``[0, length] x [0.25,
    width - 0.25]``, jittered by up to 3 cm (``positions [N, 2]``), and each one's direction along x
    (``heading [N]``: +1, or with ``bidirectional`` -1 for every other one)."""
    rng = np.random.default_rng(seed)
    n = int(round(density * length * width))
    rows = max(1, int(round(math.sqrt(n * (width - 0.5) / length))))
    cols = int(math.ceil(n / rows))
    gx, gy = np.meshgrid((np.arange(cols) + 0.5) * length / cols, 0.25 + (np.arange(rows) + 0.5) * (width - 0.5) / rows)
    pos = np.column_stack([gx.ravel(), gy.ravel()])[:n] + rng.uniform(-0.03, 0.03, (n, 2))
    heading = np.where(np.arange(n) % 2 == 1, -1.0, 1.0) if bidirectional else np.ones(n)
    return pos, heading


# Moussaïd et al. 2010 (Fig. 2): mean group speed against group size, m/s per member, at low density (their
# population A) and at moderate density (population B).
GROUP_SPEED_SLOPES = {"low": -0.04, "moderate": -0.08}
# The starts of `groups`' walks (m; all walk +x): a pair in file, 0.2 m to the side; a triad in the open; a
# triad in the 1.8 m corridor of `group_corridor`.
PAIR_START = ((0.0, 0.0), (-1.0, 0.2))
TRIAD_START = ((0.0, 0.0), (-1.0, 0.5), (-2.0, -0.3))
CORRIDOR_TRIAD_START = ((0.0, 0.0), (-1.0, 0.3), (-2.0, -0.3))


def groups(params: Params, dt: float = DT, seed: int = 0) -> Check:
    """Social groups (`sfm.groups`, Moussaïd et al. 2010): a pair that starts one behind the other walks abreast
    in open space, a triad walks as a line abreast there and as a V with its middle member behind in a
    1.8 m corridor, and groups in a bi-directional crowd of 0.3 P/m² walk slower the larger they are (the
    paper's slopes are reported beside ours, `group_speeds`)."""
    last = int(round(4.0 / dt))  # the last 4 s of each walk
    pair = group_walk(params, dt, PAIR_START)[-last:]
    along = float(np.mean(np.abs(pair[:, 0, 0] - pair[:, 1, 0])))
    lateral = float(np.mean(np.abs(pair[:, 0, 1] - pair[:, 1, 1])))
    line = group_walk(params, dt, TRIAD_START)[-last:]
    spread = float(np.mean(line[:, :, 0].max(1) - line[:, :, 0].min(1)))
    v = group_walk(params, dt, CORRIDOR_TRIAD_START, group_corridor(), common_goal=True)
    behind = float(-np.mean(middle_ahead(v[-last:])))
    low, moderate = group_speeds(params, dt, seed, 0.0)[1], group_speeds(params, dt, seed, 0.3)[1]
    passed = along < 0.3 and 0.5 <= lateral <= 1.2 and spread < 0.3 and behind >= 0.2 and moderate < 0.0
    return Check("groups (Moussaïd 2010)", passed,
                 "pair abreast (less than 0.3 m apart along, 0.5-1.2 m across), triad a line abreast (spread < 0.3 m), "
                 "in a 1.8 m corridor a V (middle >= 0.2 m behind), slower the larger in a crowd",
                 {"pair_along_m": along, "pair_apart_m": lateral, "triad_spread_m": spread,
                  "v_middle_behind_m": behind, "slope_low": low, "slope_moderate": moderate,
                  "paper_low": GROUP_SPEED_SLOPES["low"], "paper_moderate": GROUP_SPEED_SLOPES["moderate"]})


def group_corridor() -> Obstacles:
    """The 1.8 m wide corridor of `groups`' V: walls at y = ±0.9 m from x = -10 to 200 m."""
    return wall_obstacles([(-10, -0.9), (200, -0.9)], [(-10, 0.9), (200, 0.9)])


def group_walk(params: Params, dt: float, positions, walls: Obstacles | None = None, seconds: float = 20.0,
               common_goal: bool = False) -> np.ndarray:
    """``[T, n, 2]``: one group of ``len(positions)`` walking +x at 1.3 m/s (goals far ahead, on the line
    y = 0 with ``common_goal``, else on each member's own line)."""
    pos = np.array(positions, dtype=float)
    goals = np.c_[np.full(len(pos), 1000.0), np.zeros(len(pos)) if common_goal else pos[:, 1]]
    state = State.create(pos, goals, np.tile([1.3, 0.0], (len(pos), 1)), desired_speed=1.3, params=params,
                         groups=np.zeros(len(pos), np.int64))
    return simulate(state, seconds, dt, walls, params)[1]


def middle_ahead(traj: np.ndarray) -> np.ndarray:
    """``[T]`` m: how far the laterally middle member of a triad walks ahead of the mean of the two others."""
    order = np.argsort(traj[:, :, 1], axis=1)
    x = np.take_along_axis(traj[:, :, 0], order, axis=1)
    return x[:, 1] - 0.5 * (x[:, 0] + x[:, 2])


def group_speeds(params: Params, dt: float = DT, seed: int = 0, density: float = 0.0, sizes=(1, 2, 3, 4),
                 reps: int = 20, seconds: float = 25.0, width: float = 8.0, length: float = 60.0
                 ) -> tuple[dict[int, float], float]:
    """Mean speed of groups by size, and its slope (m/s per member), as Moussaïd et al. 2010 measured it.

    Each group walks +x in its own world (`State.worlds`): an 8 m wide, 60 m long corridor, alone
    (``density`` 0) or among individuals walking both ways at ``density`` P/m². A group's members share
    one desired speed (drawn from N(1.3, 0.2) m/s, clipped to 0.8-1.8), so the slope is the interactions'
    alone; the speed is the distance walked after 10 s over the rest of the time, relative to the desired
    speed and scaled to 1.3 m/s."""
    rng = np.random.default_rng(seed)
    pos, goals, speed, group, world, size_of = [], [], [], [], [], []
    for w, n in enumerate(np.repeat(sizes, reps)):
        y0 = rng.uniform(-width / 4, width / 4)
        v0 = float(np.clip(rng.normal(1.3, 0.2), 0.8, 1.8))
        for y in y0 + 0.7 * (np.arange(n) - (n - 1) / 2):
            pos.append([5.0, y])
            goals.append([1000.0, y])
            speed.append(v0)
            group.append(w)
        count = int(round(density * width * length))
        crowd = rng.uniform([0.0, -width / 2 + 0.3], [length, width / 2 - 0.3], (count, 2))
        crowd = crowd[np.hypot(crowd[:, 0] - 5.0, crowd[:, 1] - y0) > 2.0]
        heading = np.where(rng.random(len(crowd)) < 0.5, 1.0, -1.0)
        pos.extend(crowd)
        goals.extend(np.c_[crowd[:, 0] + 1000.0 * heading, crowd[:, 1]])
        speed.extend(np.clip(rng.normal(1.3, 0.2, len(crowd)), 0.8, 1.8))
        group.extend([-1] * len(crowd))
        world.extend([w] * (n + len(crowd)))
        size_of.append(n)
    pos, goals, speed = np.array(pos), np.array(goals), np.array(speed)
    walls = wall_obstacles([(-1000, -width / 2), (2000, -width / 2)], [(-1000, width / 2), (2000, width / 2)])
    state = State.create(pos, goals, np.c_[speed * np.sign(goals[:, 0] - pos[:, 0]), np.zeros(len(pos))],
                         desired_speed=speed, params=params, groups=np.array(group), worlds=np.array(world))
    state, _ = simulate(state, 10.0, dt, walls, params)
    x0 = state.positions[:, 0].copy()
    rest = seconds - 10.0
    state, _ = simulate(state, rest, dt, walls, params)
    relative = (state.positions[:, 0] - x0) / rest / speed
    group = np.array(group)
    worlds_of = {n: np.flatnonzero(np.array(size_of) == n) for n in sizes}
    by_size = {int(n): 1.3 * float(np.mean([relative[group == g].mean() for g in worlds_of[n]])) for n in sizes}
    return by_size, float(np.polyfit(list(by_size), list(by_size.values()), 1)[0])


SCENARIOS: dict[str, Callable[..., Check]] = {
    "free-flow": free_flow,
    "rotated-free-flow": rotated_free_flow,
    "standing-person": standing_person,
    "narrow-corridor": narrow_corridor,
    "overtaking": overtaking,
    "offset-overtaking": offset_overtaking,
    "counterflow": counterflow,
    "bottleneck-1m": lambda params, dt=DT, seed=0: bottleneck(params, dt, seed, 1.0),
    "bottleneck-2m": lambda params, dt=DT, seed=0: bottleneck(params, dt, seed, 2.0, agents=150),
    "door-room": door_flow,
    "around-pillar": around_pillar,
    "pillar-exit": pillar_exit,
    "corner": corner,
    "two-rooms": two_rooms,
    "demographics": demographics,
    "large-room": large_room,
    "premovement": premovement,
    "route-allocation": route_allocation,
    "exit-choice": exit_choice,
    "fundamental-diagram": fundamental_diagram,
    "groups": groups,
}
"""Every scenario by the name `sofgan simulate --scenario` takes."""
