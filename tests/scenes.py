"""Random scenes for the tests: agents, robots, standing agents and every kind of obstacle."""
from __future__ import annotations

import numpy as np
from shapely.geometry import LineString, MultiPolygon, Polygon, box


def random_obstacles(rng: np.random.Generator, size: float) -> list:
    """Convex and concave polygons, a polygon with a hole, a multipolygon, open and closed walls."""
    c = lambda: rng.uniform(0, size, 2)  # noqa: E731
    hull = Polygon(rng.uniform(0, 3, (8, 2)) + c()).convex_hull
    x0, y0 = c()
    l_shape = Polygon([(x0, y0), (x0 + 3, y0), (x0 + 3, y0 + 1), (x0 + 1, y0 + 1), (x0 + 1, y0 + 3), (x0, y0 + 3)])
    x1, y1 = c()
    ring = Polygon(box(x1, y1, x1 + 4, y1 + 4).exterior.coords, [box(x1 + 1, y1 + 1, x1 + 3, y1 + 3).exterior.coords])
    x2, y2 = c()
    multi = MultiPolygon([box(x2, y2, x2 + 0.5, y2 + 0.8), box(x2 + 2, y2, x2 + 2.6, y2 + 0.4)])
    wall = LineString(np.cumsum(rng.uniform(-2, 2, (5, 2)), axis=0) + c())
    closed = LineString([(0, 0), (size, 0), (size, size), (0, size), (0, 0)])
    return [hull, l_shape, ring, multi, wall, closed]


def random_scene(rng: np.random.Generator, n: int, size: float = 12.0) -> dict:
    """Positions, velocities (some standing), goals, kinds (some robots), desired speeds, headings."""
    positions = rng.uniform(0, size, (n, 2))
    velocities = rng.normal(0, 0.9, (n, 2))
    standing = rng.random(n) < 0.15
    velocities[standing] = 0.0
    slow = rng.random(n) < 0.1
    velocities[slow] *= 0.01  # below the 0.05 m/s heading threshold
    goals = rng.uniform(0, size, (n, 2))
    at_goal = rng.random(n) < 0.05
    goals[at_goal] = positions[at_goal]
    kinds = (rng.random(n) < 0.15).astype(np.int64)
    desired_speed = rng.uniform(0.0, 1.8, n)
    headings = rng.uniform(-np.pi, np.pi, n)
    return dict(positions=positions, velocities=velocities, goals=goals, kinds=kinds,
                desired_speed=desired_speed, headings=headings)
