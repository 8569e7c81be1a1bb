"""Where the people and the robots of an episode start and go: the environments' scenarios.

A `Scenario` is fixed walls plus a way to draw an episode's `Layout` (starts, goals, speeds and radii of
the humans and the robots) from a random generator. The walls are the scenario's, the same in every episode,
so that B episodes step as independent worlds of one engine call (`sfm.State`'s ``worlds`` share the
obstacles).

* CrowdNav's two (Chen et al. 2019, ``crowd_sim.py``), with its defaults: ``circle_crossing`` (humans start
  on a 4 m circle, with up to ±0.5 m of noise, and walk to the opposite point; the robot goes from (0, -4)
  to (0, 4)) and ``square_crossing`` (humans start on one side of a 10 m square and walk to a random point
  of the other side); 5 humans of radius 0.3 m at 1 m/s; no walls.
* The engine's verification scenes with a robot in them (docs/verification.md): a ``corridor`` (20 m × 4 m,
  people walking both ways), ``counterflow`` (the same corridor, everybody against the robot), a
  ``bottleneck`` (a 1.2 m door in a wall; everybody, robot included, goes through) and a ``pillar_room``
  (a 10 m room with four pillars, people crossing it at random); bodies of 0.2 m at 1.3 m/s, the crowd
  preset's (SPEC 2.7).
* The five ETH/UCY scenes (``eth``, ``hotel``, ``univ``, ``zara1``, ``zara2``): the scene maps
  (``obstacles_scene.wkt``) and recorded tracks. Each human walks at a recorded person's median speed to where
  that person left, from a point of the first half of their way; the robot takes another recorded person's
  entry and exit (`recorded`).
  Only tracks whose straight line from start to end keeps 0.2 m from the map are drawn (the people have no
  route planner here, and the walls hold).

Everything is placed at least ``2 × radius + 0.2 m`` (CrowdNav's discomfort distance) from everybody else's
start, and goals likewise apart, by rejection (`place_apart`).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Callable, Final

import numpy as np
import shapely
from shapely.geometry import LineString, box

DISCOMFORT: Final = 0.2  # m: CrowdNav's discomfort distance, also the spacing margin of every placement
MAX_TRIES: Final = 10_000  # draws per agent before a placement gives up


@dataclass(frozen=True)
class Layout:
    """One episode's agents. Arrays of H humans and R robots; metres, m/s.

    Attributes:
        human_start, human_goal: ``[H, 2]``.
        human_speed: ``[H]`` preferred speeds.
        human_radius: ``[H]``.
        robot_start, robot_goal: ``[R, 2]``.
    """

    human_start: np.ndarray
    human_goal: np.ndarray
    human_speed: np.ndarray
    human_radius: np.ndarray
    robot_start: np.ndarray
    robot_goal: np.ndarray


def spacing(radius: float, robot_radius: float) -> float:
    """m: how far apart placements keep everybody: two of the larger bodies plus the discomfort distance."""
    return 2 * max(radius, robot_radius) + DISCOMFORT


Placer = Callable[[np.random.Generator, int, int, float], Layout]  # (rng, humans, robots, robot radius)


@dataclass(frozen=True)
class Scenario:
    """A scene and its episodes.

    Attributes:
        name: the scenario's name (`SCENARIOS`).
        walls: shapely geometries (line strings are walls, polygons solid), every episode's.
        bounds: ``(x0, y0, x1, y1)`` m, what a picture shows.
        humans: the default number of humans.
        time_limit: s, CrowdNav's 25 s unless the scene is larger.
        place: draws a `Layout`: ``place(rng, humans, robots, robot_radius)``.
    """

    name: str
    walls: tuple
    bounds: tuple[float, float, float, float]
    humans: int
    time_limit: float
    place: Placer


def place_apart(draw: Callable[[], tuple[np.ndarray, np.ndarray]], n: int, gap: float,
                taken_starts: np.ndarray, taken_goals: np.ndarray, what: str, goal_gap: float | None = None
                ) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """``n`` (start, goal) pairs from ``draw()``, each start ``gap`` from every other start and each goal
    ``goal_gap`` (default ``gap``) from every other goal (the taken ones included), and which draws
    (0, 1, ...) they were.
    ValueError when ``MAX_TRIES`` draws per agent do not find room (too many agents for the scene)."""
    goal_gap = gap if goal_gap is None else goal_gap
    taken = len(taken_starts)
    starts = np.empty((taken + n, 2))
    goals = np.empty((taken + n, 2))
    starts[:taken], goals[:taken] = taken_starts.reshape(-1, 2), taken_goals.reshape(-1, 2)
    accepted, count, m = [], 0, taken
    for _ in range(n):
        for _ in range(MAX_TRIES):
            s, g = draw()
            count += 1
            if m == 0 or (np.hypot(*(starts[:m] - s).T).min() >= gap
                          and np.hypot(*(goals[:m] - g).T).min() >= goal_gap):
                starts[m], goals[m] = s, g
                m += 1
                accepted.append(count - 1)
                break
        else:
            raise ValueError(f"{n} {what} do not fit this scenario {gap:g} m apart; ask for fewer")
    return starts[taken:], goals[taken:], accepted


# ------------------------------------------------------------------------------------------ CrowdNav
CROWDNAV_RADIUS: Final = 0.3  # m, humans and robot
CROWDNAV_SPEED: Final = 1.0  # m/s


def _circle_robots(robots: int, radius: float, gap: float) -> tuple[np.ndarray, np.ndarray]:
    """Robot i on the circle at angle -90° + 180° i / R, heading for the opposite point (robot 0: CrowdNav's
    (0, -r) to (0, r)); ValueError when R robots on half the circle would be closer than ``gap``."""
    angle = -math.pi / 2 + math.pi * np.arange(robots) / max(robots, 1)
    start = radius * np.stack([np.cos(angle), np.sin(angle)], 1)
    if robots > 1 and 2 * radius * math.sin(math.pi / (2 * robots)) < gap:
        fit = int(math.pi / (2 * math.asin(min(1.0, gap / (2 * radius)))))
        raise ValueError(f"{robots} robots do not fit the circle {gap:g} m apart; at most {fit}")
    return start, -start


def circle_crossing(rng: np.random.Generator, humans: int, robots: int, robot_radius: float,
                    radius: float = 4.0) -> Layout:
    """CrowdNav's circle crossing: each human at a random angle on the circle, moved by up to ±0.5 m (half
    the preferred speed) in x and y, heading for the point opposite its start."""
    gap = spacing(CROWDNAV_RADIUS, robot_radius)
    robot_start, robot_goal = _circle_robots(robots, radius, gap)

    def draw():
        angle = rng.uniform(0.0, 2 * math.pi)
        noise = rng.uniform(-0.5, 0.5, 2) * CROWDNAV_SPEED
        start = radius * np.array([math.cos(angle), math.sin(angle)]) + noise
        return start, -start

    start, goal, _ = place_apart(draw, humans, gap, robot_start, robot_goal, "humans")
    return _crowdnav_layout(start, goal, robot_start, robot_goal)


def square_crossing(rng: np.random.Generator, humans: int, robots: int, robot_radius: float,
                    width: float = 10.0) -> Layout:
    """CrowdNav's square crossing: each human starts at a random point of one half (left or right) of a
    ``width`` square and walks to a random point of the other half."""
    gap = spacing(CROWDNAV_RADIUS, robot_radius)
    robot_start, robot_goal = _circle_robots(robots, 4.0, gap)

    def draw():
        sign = 1.0 if rng.random() > 0.5 else -1.0
        start = np.array([rng.random() * width * 0.5 * -sign, (rng.random() - 0.5) * width])
        goal = np.array([rng.random() * width * 0.5 * sign, (rng.random() - 0.5) * width])
        return start, goal

    start, goal, _ = place_apart(draw, humans, gap, robot_start, robot_goal, "humans")
    return _crowdnav_layout(start, goal, robot_start, robot_goal)


def _crowdnav_layout(start, goal, robot_start, robot_goal) -> Layout:
    h = len(start)
    return Layout(start, goal, np.full(h, CROWDNAV_SPEED), np.full(h, CROWDNAV_RADIUS), robot_start, robot_goal)


# ---------------------------------------------------------------------------- verification scenes
CROWD_RADIUS: Final = 0.2  # m, the crowd preset's bodies (SPEC 2.7)
CROWD_SPEED: Final = 1.3  # m/s, SPEC 2.4


def _uniform_box(rng, x0, x1, y0, y1):
    return lambda: np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])


def _crowd_layout(rng, humans, robots, robot_radius, human_draw, robot_draw) -> Layout:
    """Robots first (drawn ``robot_draw``), then humans (``human_draw``), all kept apart; crowd bodies (whose
    goals need only be a body apart: in a crowd people may end side by side)."""
    gap_r = spacing(CROWD_RADIUS, robot_radius)
    robot_start, robot_goal, _ = place_apart(robot_draw, robots, gap_r, np.empty((0, 2)), np.empty((0, 2)),
                                             "robots")
    start, goal, _ = place_apart(human_draw, humans, gap_r if robots else spacing(CROWD_RADIUS, 0.0),
                                 robot_start, robot_goal, "humans", goal_gap=2 * CROWD_RADIUS + 0.05)
    return Layout(start, goal, np.full(humans, CROWD_SPEED), np.full(humans, CROWD_RADIUS), robot_start,
                  robot_goal)


CORRIDOR: Final = (-10.0, 10.0, -2.0, 2.0)  # x0, x1, y0, y1 of the corridor's floor


def corridor(rng, humans, robots, robot_radius, against: bool = False) -> Layout:
    """A 20 m × 4 m corridor: the robots go from its left end to its right end; each human walks the length
    of it, left to right or right to left at random (``against``: all right to left)."""
    x0, x1, y0, y1 = CORRIDOR
    m = 0.4  # m: placements keep this far from the walls

    def robot():
        return (np.array([rng.uniform(x0 + 1, x0 + 3), rng.uniform(y0 + m, y1 - m)]),
                np.array([rng.uniform(x1 - 3, x1 - 1), rng.uniform(y0 + m, y1 - m)]))

    def human():
        start = np.array([rng.uniform(x0 + 4, x1 - 1), rng.uniform(y0 + m, y1 - m)])
        goal = np.array([rng.uniform(x0 + 0.5, x0 + 3.5), rng.uniform(y0 + m, y1 - m)])
        if not against and rng.random() < 0.5:
            start[0] = -start[0]
            goal[0] = -goal[0]
        return start, goal

    return _crowd_layout(rng, humans, robots, robot_radius, human, robot)


DOOR: Final = 1.2  # m, the bottleneck's door (a 0.3 m robot needs 0.6 m, two people 0.8 m)


def bottleneck(rng, humans, robots, robot_radius) -> Layout:
    """A 1.2 m door in a wall at y = 0 between two 8 m × 6 m rooms: everybody starts in the lower room and
    goes to a point of the upper one."""
    def anyone():
        return np.array([rng.uniform(-3.5, 3.5), rng.uniform(-5.5, -1.0)]), \
            np.array([rng.uniform(-3.5, 3.5), rng.uniform(2.5, 5.5)])

    return _crowd_layout(rng, humans, robots, robot_radius, anyone, anyone)


PILLARS: Final = ((-2.5, -2.5), (2.5, -2.5), (-2.5, 2.5), (2.5, 2.5))  # centres of the 0.6 m pillars


def pillar_room(rng, humans, robots, robot_radius) -> Layout:
    """A 10 m × 10 m room with four 0.6 m pillars: the robots cross it corner to corner; humans walk between
    random points of the room (kept 0.8 m from the walls and the pillars)."""
    def free_point():
        for _ in range(MAX_TRIES):
            p = rng.uniform(-4.2, 4.2, 2)
            if all(max(abs(p[0] - cx), abs(p[1] - cy)) > 1.1 for cx, cy in PILLARS):
                return p
        raise AssertionError("unreachable: most of the room is free")

    def robot():
        corner = np.array([rng.choice([-1.0, 1.0]), rng.choice([-1.0, 1.0])])
        return corner * 4.0 + rng.uniform(-0.3, 0.3, 2), -corner * 4.0 + rng.uniform(-0.3, 0.3, 2)

    return _crowd_layout(rng, humans, robots, robot_radius, lambda: (free_point(), free_point()), robot)


def _corridor_walls():
    x0, x1, y0, y1 = CORRIDOR
    return (LineString([(x0 - 1, y0), (x1 + 1, y0)]), LineString([(x0 - 1, y1), (x1 + 1, y1)]))


def _bottleneck_walls():
    h = DOOR / 2
    room = LineString([(-h, 0), (-4, 0), (-4, -6), (4, -6), (4, 0), (h, 0)])
    upper = LineString([(-h, 0), (-4, 0), (-4, 6), (4, 6), (4, 0), (h, 0)])
    return (room, upper)


def _room_walls():
    outline = LineString([(-5, -5), (5, -5), (5, 5), (-5, 5), (-5, -5)])
    return (outline, *(box(cx - 0.3, cy - 0.3, cx + 0.3, cy + 0.3) for cx, cy in PILLARS))


# ----------------------------------------------------------------------------------------- ETH/UCY
ROBOT_MARGIN: Final = 0.05  # m: a robot's recorded walk keeps its radius plus this from the map
RECORDED_SPEEDS: Final = (0.5, 1.8)  # m/s: a recorded person's mean speed, clipped to this range
MIN_TRACK: Final = 2.0  # m: shorter recorded walks (people standing) are not drawn


@functools.lru_cache(maxsize=8)
def recorded_walks(scene: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The recorded people of ``scene`` an episode can use: ``(start [W, 2], end [W, 2], speed [W], clearance
    [W])`` (the median speed, clipped to `RECORDED_SPEEDS`; the line's distance to the map, m) of every track
    of the scene that walks at least `MIN_TRACK` m and whose straight line from start to end keeps
    `CROWD_RADIUS` from the scene map."""
    from learned.protocol.data import DT
    from learned.protocol.scenes import read_wkt, obstacle_file, scene_tracks

    walls = shapely.union_all(read_wkt(obstacle_file(scene, "scene")))
    tracks = [t for t in scene_tracks(scene) if len(t) > 1]
    start = np.array([t[0] for t in tracks])
    end = np.array([t[-1] for t in tracks])
    # The median step: robust to the frames a track misses (a gap is one long step).
    speed = np.array([np.median(np.hypot(*np.diff(t, axis=0).T)) for t in tracks]) / DT
    lines = shapely.linestrings(np.stack([start, end], 1))
    clearance = shapely.distance(lines, walls)
    keep = (np.hypot(*(end - start).T) >= MIN_TRACK) & (clearance >= CROWD_RADIUS)
    return start[keep], end[keep], np.clip(speed[keep], *RECORDED_SPEEDS), clearance[keep]


def recorded(scene: str) -> Placer:
    """The placer of an ETH/UCY scene: humans and robots take recorded walks (`recorded_walks`) drawn without
    replacement. A robot starts where its recorded person entered; a human starts at a random point of the
    first half of its person's line from entry to exit (recorded people enter through a few doorways, so
    starting everybody at once on the entries would stack them there). Humans' goals need only be a body
    apart. A robot takes only walks whose line keeps its radius plus `ROBOT_MARGIN` from the map."""
    def place(rng, humans, robots, robot_radius) -> Layout:
        start, end, speed, clearance = recorded_walks(scene)
        order = iter(rng.permutation(len(start)))
        drawn: list[int] = []

        def draw(along: float, far: float = 0.0):
            """The next walk keeping ``far`` m from the map: its start moved up to ``along`` of its way."""
            for i in order:
                if clearance[i] >= far:
                    drawn.append(i)
                    return start[i] + rng.uniform(0.0, along) * (end[i] - start[i]), end[i]
            raise ValueError(f"{scene} has {len(start)} usable recorded walks; {humans + robots} agents "
                             "do not fit them")

        gap = spacing(CROWD_RADIUS, robot_radius)
        # A robot's walk keeps its own body off the map.
        robot_start, robot_goal, _ = place_apart(lambda: draw(0.0, robot_radius + ROBOT_MARGIN), robots, gap,
                                                 np.empty((0, 2)), np.empty((0, 2)), "robots")
        drawn.clear()
        h_start, h_goal, accepted = place_apart(lambda: draw(0.5), humans, gap, robot_start, robot_goal, "humans",
                                                goal_gap=2 * CROWD_RADIUS + 0.05)
        return Layout(h_start, h_goal, speed[np.array(drawn, dtype=np.int64)[accepted]],
                      np.full(humans, CROWD_RADIUS), robot_start, robot_goal)

    return place


def _scene_walls(scene: str) -> tuple:
    from learned.protocol.scenes import obstacle_file, read_wkt

    return tuple(read_wkt(obstacle_file(scene, "scene")))


def _scene_bounds(scene: str) -> tuple[float, float, float, float]:
    start, end, _, _ = recorded_walks(scene)
    both = np.concatenate([start, end])
    lo, hi = both.min(0) - 1.0, both.max(0) + 1.0
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


# ------------------------------------------------------------------------------------------ registry
ETH_UCY: Final = ("eth", "hotel", "univ", "zara1", "zara2")

_BUILT_IN: Final = {
    "circle_crossing": lambda: Scenario("circle_crossing", (), (-6, -6, 6, 6), 5, 25.0, circle_crossing),
    "square_crossing": lambda: Scenario("square_crossing", (), (-6, -6, 6, 6), 5, 25.0, square_crossing),
    "corridor": lambda: Scenario("corridor", _corridor_walls(), (-11, -3, 11, 3), 20, 40.0, corridor),
    "counterflow": lambda: Scenario("counterflow", _corridor_walls(), (-11, -3, 11, 3), 20, 40.0,
                                    functools.partial(corridor, against=True)),
    "bottleneck": lambda: Scenario("bottleneck", _bottleneck_walls(), (-5, -7, 5, 7), 20, 40.0, bottleneck),
    "pillar_room": lambda: Scenario("pillar_room", _room_walls(), (-6, -6, 6, 6), 20, 30.0, pillar_room),
}
SCENARIOS: Final = (*_BUILT_IN, *ETH_UCY)


@functools.lru_cache(maxsize=32)
def scenario(name: str) -> Scenario:
    """The scenario called ``name`` (one of `SCENARIOS`); ValueError naming the choices otherwise."""
    if name in _BUILT_IN:
        return _BUILT_IN[name]()
    if name in ETH_UCY:
        return Scenario(name, _scene_walls(name), _scene_bounds(name), 10, 40.0, recorded(name))
    raise ValueError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
