"""The engine benchmark's room, part of the scenario kit (`sfm.scenes`): the counter-flow scene that our
engine and its peers run in `bench/`.

One function, `counterflow_scene`, builds the scene every simulator of the benchmark runs, so that the
numbers compare: a square room at 0.7 agents/m² (side ``max(10, sqrt(N / 0.7))`` m), agents on
a jittered lattice in counter-flow (the left half of the agents walks to the right wall, the right
half to the left wall, each goal just inside the opposite wall at the agent's own ``y``), desired
speed 1.3 m/s. The obstacle variant adds 20 rectangular pillars of 1.0 × 0.6 m on a 5 × 4 lattice
evenly spread over the room plus the 4 room walls: 20·4 + 4 = 84 line segments.

Pure NumPy + shapely; the randomness (lattice jitter, which surplus lattice points are dropped)
comes from one seeded ``np.random.Generator``, so a seed gives the same scene on every machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
import shapely
from shapely.geometry.polygon import orient

DENSITY: Final = 0.7  # agents/m²: a dense crowd that still walks freely
MIN_SIDE: Final = 10.0  # m: small crowds still get a room to cross
DESIRED_SPEED: Final = 1.3  # m/s: a common pedestrian walking speed
PILLAR_SIZE: Final = (1.0, 0.6)  # m (along x, along y)
PILLAR_GRID: Final = (5, 4)  # pillars along x, along y: 20 in all
PILLAR_CLEARANCE: Final = 0.3  # m; no agent starts closer than this to a pillar (a body radius)
GOAL_INSET: Final = 0.5  # m; goals lie this far inside the opposite wall
JITTER: Final = 0.1  # lattice jitter, ± this fraction of the lattice spacing along each axis


@dataclass(frozen=True)
class Scene:
    """One benchmark scene. Arrays are read-only so that one simulator cannot alter the scene that
    the next one runs; copy them before stepping in place.

    Attributes:
        positions: [n, 2] start positions, m. Room is ``[0, side]²``.
        velocities: [n, 2] start velocities, m/s (all zero).
        goals: [n, 2] goals, m: ``(side - GOAL_INSET, y)`` for the left half, ``(GOAL_INSET, y)``
            for the right half, ``y`` the agent's start ``y``.
        desired_speed: desired walking speed of every agent, m/s.
        side: side length of the square room, m.
        pillars: the 20 pillar rectangles (empty without obstacles), counter-clockwise exteriors.
        walls: the 4 room walls, each one 2-point segment (empty without obstacles).
        obstacles: whether this is the obstacle variant.
        spacing: lattice spacing ``side / k``, m (about ``1 / sqrt(0.7)`` = 1.195 m; a little less
            with pillars, whose clearance zones take lattice points).
        seed: seed of the generator that jittered the lattice.
    """

    positions: np.ndarray
    velocities: np.ndarray
    goals: np.ndarray
    desired_speed: float
    side: float
    pillars: list[shapely.Polygon]
    walls: list[shapely.LineString]
    obstacles: bool
    spacing: float
    seed: int

    @property
    def n(self) -> int:
        """Number of agents."""
        return int(self.positions.shape[0])

    @property
    def density(self) -> float:
        """Mean density over the room, agents/m² (0.7 for n ≥ 70; lower where the 10 m minimum
        side applies)."""
        return self.n / self.side**2

    def pillar_corners(self) -> np.ndarray:
        """Pillar corners, counter-clockwise from the lower-left one.

        Returns:
            [n_pillars, 4, 2] float64, m.
        """
        if not self.pillars:
            return np.zeros((0, 4, 2))
        return np.array([np.asarray(p.exterior.coords)[:4] for p in self.pillars], dtype=np.float64)

    def pillar_segments(self) -> np.ndarray:
        """Pillar edges as segments, each pillar's 4 edges in counter-clockwise order.

        Returns:
            [4 * n_pillars, 2, 2] float64, m: ``[k, 0]`` start and ``[k, 1]`` end of segment ``k``.
        """
        corners = self.pillar_corners()
        ends = np.roll(corners, -1, axis=1)
        return np.stack([corners, ends], axis=2).reshape(-1, 2, 2)

    def wall_segments(self) -> np.ndarray:
        """Room walls as segments.

        Returns:
            [n_walls, 2, 2] float64, m (4 walls, or 0 without obstacles).
        """
        if not self.walls:
            return np.zeros((0, 2, 2))
        return np.array([np.asarray(w.coords) for w in self.walls], dtype=np.float64)

    def segments(self) -> np.ndarray:
        """All obstacle segments: pillar edges first, then walls.

        Returns:
            [84, 2, 2] float64 in the obstacle variant, [0, 2, 2] without obstacles; m.
        """
        return np.concatenate([self.pillar_segments(), self.wall_segments()], axis=0)

    def room(self) -> shapely.Polygon:
        """The room square ``[0, side]²`` as a polygon (counter-clockwise)."""
        return shapely.box(0.0, 0.0, self.side, self.side)

    def walkable_area(self) -> shapely.Polygon:
        """The room with the pillars cut out as holes (the room itself without obstacles);
        exterior counter-clockwise, holes clockwise."""
        if not self.pillars:
            return self.room()
        area = shapely.Polygon(
            self.room().exterior.coords, holes=[p.exterior.coords for p in self.pillars]
        )
        return orient(area, sign=1.0)


def _pillars(side: float) -> list[shapely.Polygon]:
    """The 5 × 4 pillar lattice, centres at ``side * (i + 1) / 6`` along x and
    ``side * (j + 1) / 5`` along y, so that the gaps between pillars and from pillars to walls are
    equal. This keeps every pillar at least ``side / 6 - 0.5 ≥ 1.17`` m from the side walls, clear
    of the goals 0.5 m inside them."""
    w, h = PILLAR_SIZE
    nx, ny = PILLAR_GRID
    pillars = []
    for j in range(ny):
        cy = side * (j + 1) / (ny + 1)
        for i in range(nx):
            cx = side * (i + 1) / (nx + 1)
            x0, y0, x1, y1 = cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2
            # Written out rather than shapely.box so the corner order (from lower-left) is fixed.
            pillars.append(shapely.Polygon([(x0, y0), (x1, y0), (x1, y1), (x0, y1)]))
    return pillars


def _walls(side: float) -> list[shapely.LineString]:
    """The 4 walls of ``[0, side]²``, counter-clockwise: bottom, right, top, left."""
    c = [(0.0, 0.0), (side, 0.0), (side, side), (0.0, side)]
    return [shapely.LineString([c[k], c[(k + 1) % 4]]) for k in range(4)]


def _distance_to_boxes(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Euclidean distance from each point to the nearest axis-aligned box (0 inside one).

    Args:
        points: [m, 2] m.
        boxes: [b, 4] as (xmin, ymin, xmax, ymax), m.

    Returns:
        [m] m; ``inf`` when there are no boxes.
    """
    if boxes.shape[0] == 0:
        return np.full(points.shape[0], np.inf)
    x = points[:, 0:1]
    y = points[:, 1:2]
    dx = np.maximum(np.maximum(boxes[None, :, 0] - x, x - boxes[None, :, 2]), 0.0)
    dy = np.maximum(np.maximum(boxes[None, :, 1] - y, y - boxes[None, :, 3]), 0.0)
    return np.hypot(dx, dy).min(axis=1)


def counterflow_scene(n: int, *, obstacles: bool, seed: int = 0) -> Scene:
    """Build the benchmark scene for ``n`` agents.

    The room side is ``max(10, sqrt(n / 0.7))`` m. Agents start on a ``k × k`` cell-centred lattice
    over the whole room (spacing ``side / k``, so ``side / (2k)`` from the walls), each point
    jittered uniformly by ± 10 % of the spacing. ``k`` starts at ``ceil(sqrt(n))`` (without
    obstacles) or at an estimate that allows for the area the pillars block, and grows until at
    least ``n`` points lie 0.3 m or more from every pillar; the surplus points are dropped at
    random, so exactly ``n`` agents remain and the density stays uniform. The ``n // 2`` agents with
    the smallest ``x`` walk to the right wall, the others to the left wall.

    Args:
        n: number of agents, ≥ 0.
        obstacles: add the 20 pillars and the 4 walls (84 segments).
        seed: seed of the ``np.random.Generator`` for the jitter and the dropped points.

    Returns:
        The scene; see `Scene`.

    Raises:
        ValueError: if ``n`` is negative or not an integer.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ValueError(f"n must be an int, got {type(n).__name__}")
    n = int(n)
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    rng = np.random.default_rng(seed)
    side = max(MIN_SIDE, math.sqrt(n / DENSITY))
    pillars = _pillars(side) if obstacles else []
    walls = _walls(side) if obstacles else []
    boxes = np.array([p.bounds for p in pillars], dtype=np.float64).reshape(-1, 4)

    # Start from the lattice that leaves about n points outside the pillars' clearance zones
    # (box area + clearance band + rounded corners), so the loop below rarely runs twice.
    w, h = PILLAR_SIZE
    c = PILLAR_CLEARANCE
    blocked = len(pillars) * (w * h + 2 * c * (w + h) + math.pi * c**2)
    k = max(1, math.ceil(math.sqrt(n * side**2 / (side**2 - blocked))))
    while True:
        spacing = side / k
        centres = (np.arange(k) + 0.5) * spacing
        gx, gy = np.meshgrid(centres, centres, indexing="xy")
        lattice = np.stack([gx.ravel(), gy.ravel()], axis=1)
        lattice += rng.uniform(-JITTER, JITTER, size=lattice.shape) * spacing
        free = lattice[_distance_to_boxes(lattice, boxes) >= PILLAR_CLEARANCE]
        if free.shape[0] >= n:
            break
        k += 1  # the pillars took too many points: a denser lattice, then drop the surplus
    keep = np.sort(rng.choice(free.shape[0], size=n, replace=False))
    positions = free[keep]

    # Stable sort: ties in x (never in practice with jitter) split by lattice order, reproducibly.
    order = np.argsort(positions[:, 0], kind="stable")
    goals = np.empty_like(positions)
    goals[:, 1] = positions[:, 1]
    goals[order[: n // 2], 0] = side - GOAL_INSET
    goals[order[n // 2 :], 0] = GOAL_INSET

    velocities = np.zeros_like(positions)
    for a in (positions, velocities, goals):
        a.setflags(write=False)
    return Scene(
        positions=positions,
        velocities=velocities,
        goals=goals,
        desired_speed=DESIRED_SPEED,
        side=side,
        pillars=pillars,
        walls=walls,
        obstacles=obstacles,
        spacing=spacing,
        seed=seed,
    )
