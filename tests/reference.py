"""A slow, obvious NumPy twin of SPEC 2.1-2.6, written independently of the kernels.

It shares no code with ``sfm`` beyond the ``Params`` dataclass: obstacles are read straight from shapely
geometries (inside tests and global nearest points by shapely itself), the approach cone is an angle from
``arccos``, and bins come from ``atan2``. Each function also returns, per agent, the summed magnitude of the
individual contributions, so that comparisons can be relative to what was summed. `neighbor_pairs` is the
exception: it lists the pairs an `sfm.neighbors.CellGrid` lets the kernels see, to hold the grid to brute
force.
"""
from __future__ import annotations

import math

import numpy as np
from shapely.geometry import MultiPolygon, Point, Polygon
from shapely.ops import nearest_points

from sfm.params import Params


def goal(positions, velocities, goals, speed, k):
    out = np.zeros_like(positions)
    for p in range(len(positions)):
        e = goals[p] - positions[p]
        dist = np.linalg.norm(e)
        unit = e / dist if dist >= 1e-9 else np.zeros(2)
        out[p] = k[p] * (speed[p] * unit - velocities[p])
    return out


def _pair(params: Params, kp: int, kq: int):
    inter = {
        (0, 0): params.person_from_person,
        (0, 1): params.person_from_robot,
        (1, 0): params.robot_from_person,
        (1, 1): params.robot_from_robot,
    }[(kp, kq)]
    return inter.A, inter.B, inter.d


def agent_contributions(positions, velocities, kinds, params: Params):
    """List per agent p of the force vectors f_qp of every q (SPEC 2.3 / 2.2)."""
    n = len(positions)
    out = []
    for p in range(n):
        r = positions[p] - positions  # r_qp = x_p - x_q, one row per q
        d = np.linalg.norm(r, axis=1)
        person_cutoff = params.agent_cutoff if params.person_cutoff is None else params.person_cutoff
        cutoff = np.where(np.asarray(kinds) == 0, person_cutoff, params.agent_cutoff)  # by the kind of q
        near = (d < cutoff) & (d >= 1e-9)
        near[p] = False
        qs = np.flatnonzero(near)
        forces = []
        if params.agent_model == "helbing":
            for q in qs:
                A, B, dq = _pair(params, kinds[p], kinds[q])
                forces.append(A * math.exp((dq - d[q]) / B) * r[q] / d[q])
            out.append(forces)
            continue
        w = velocities - velocities[p]  # w_qp = v_q - v_p
        times = []
        for q in qs:
            wn = np.linalg.norm(w[q])
            if wn == 0:
                continue
            cos_angle = float(np.dot(r[q], w[q]) / (d[q] * wn))
            angle = math.acos(min(1.0, max(-1.0, cos_angle)))
            if angle <= params.cone_angle:
                times.append(float(np.dot(r[q], w[q]) / wn**2))
        speed = float(np.linalg.norm(velocities[p]))
        if not times or speed == 0:
            out.append([np.zeros(2) for _ in qs])
            continue
        tp = max(params.t_min, min(times))
        for q in qs:
            A, B, dq = _pair(params, kinds[p], kinds[q])
            dprime = r[q] - w[q] * tp
            dn = np.linalg.norm(dprime)
            direction = dprime / dn if dn >= 1e-9 else r[q] / d[q]
            delta = (dn if params.delta == "predicted" else d[q]) - dq
            forces.append(A * speed / tp * math.exp(-delta / B) * direction)
        out.append(forces)
    return out


def _chains(geometry):
    """(vertex array without repeated closing vertex, closed?) for each boundary chain."""
    if isinstance(geometry, Polygon):
        rings = [geometry.exterior, *geometry.interiors]
        return [(np.asarray(r.coords)[:-1], True) for r in rings]
    coords = np.asarray(geometry.coords)
    if len(coords) > 3 and np.allclose(coords[0], coords[-1]):
        return [(coords[:-1], True)]
    return [(coords, False)]


def _local_minima(x, vertices, closed):
    """Boundary points of one chain where the distance to x has a local minimum."""
    n = len(vertices)
    segs = [(vertices[i], vertices[(i + 1) % n]) for i in range(n if closed else n - 1)]
    found = []
    for a, b in segs:
        e = b - a
        u = np.dot(x - a, e) / np.dot(e, e)
        if 0 < u < 1:
            found.append(a + u * e)
    # A vertex is a local minimum when moving away from it along either neighbouring edge
    # does not bring the boundary closer to x.
    for i in range(n):
        v = vertices[i]
        nbrs = []
        if closed or i > 0:
            nbrs.append(vertices[i - 1])
        if closed or i < n - 1:
            nbrs.append(vertices[(i + 1) % n])
        if all(np.dot(x - v, nb - v) <= 0 for nb in nbrs):
            found.append(v)
    return found


def _polygons(geometry):
    if isinstance(geometry, MultiPolygon):
        return list(geometry.geoms)
    return [geometry]


def obstacle_contributions(positions, geometries, params: Params):
    """List per agent of the obstacle force vectors (SPEC 2.2)."""
    o = params.obstacle
    shapes = [p for g in geometries for p in _polygons(g)]
    out = []
    for x in positions:
        forces = []
        pt = Point(x)
        for shape in shapes:
            if isinstance(shape, Polygon) and shape.contains(pt):
                near = np.asarray(nearest_points(shape.boundary, pt)[0].coords[0])
                dist = float(shape.boundary.distance(pt))
                forces.append(o.A * math.exp((o.d + dist) / o.B) * (near - x) / dist)
                continue
            for vertices, closed in _chains(shape):
                for q in _local_minima(x, vertices, closed):
                    dist = float(np.linalg.norm(x - q))
                    if dist <= params.obstacle_cutoff:
                        forces.append(o.A * math.exp((o.d - dist) / o.B) * (x - q) / dist)
        out.append(forces)
    return out


def headings_of(velocities, headings, params: Params):
    out = np.zeros(len(velocities))
    for p, v in enumerate(velocities):
        if np.linalg.norm(v) >= params.heading_min_speed:
            out[p] = math.atan2(v[1], v[0])
        elif headings is not None:
            out[p] = headings[p]
    return out


def bins(contributions, heading_angles, n_bins, frame):
    out = np.zeros((len(contributions), n_bins, 2))
    width = 2 * math.pi / n_bins
    for p, forces in enumerate(contributions):
        h = heading_angles[p]
        rot = np.array([[math.cos(h), math.sin(h)], [-math.sin(h), math.cos(h)]])  # world -> heading frame
        for f in forces:
            phi = (math.atan2(f[1], f[0]) - h) % (2 * math.pi)
            i = int(math.floor((phi + width / 2) / width)) % n_bins
            out[p, i] += rot @ f if frame == "heading" else f
    return out


def forces(
    positions,
    velocities,
    goals,
    *,
    geometries=(),
    params: Params | None = None,
    kinds=None,
    desired_speed=None,
    k=None,
    n_bins=4,
    bin_frame="world",
    headings=None,
):
    """Everything ``sfm.compute_forces`` returns, plus the per-agent scale of what was summed."""
    params = Params() if params is None else params
    n = len(positions)
    kinds = np.zeros(n, dtype=int) if kinds is None else np.asarray(kinds)
    speed = np.full(n, params.desired_speed) if desired_speed is None else np.broadcast_to(desired_speed, (n,))
    if k is None:
        k = np.where(kinds == 0, params.k_person, params.k_robot)
    g = goal(positions, velocities, goals, speed, np.broadcast_to(k, (n,)))
    agent_c = agent_contributions(positions, velocities, kinds, params)
    obst_c = obstacle_contributions(positions, geometries, params)
    h = headings_of(velocities, headings, params)

    def total(c):
        return np.array([np.sum(f, axis=0) if len(f) else np.zeros(2) for f in c]).reshape(n, 2)

    def scale(c):
        return np.array([sum(np.linalg.norm(v) for v in f) for f in c])

    agent = total(agent_c)
    obstacle = total(obst_c)
    return {
        "goal": g,
        "agent": agent,
        "obstacle": obstacle,
        "total": g + agent + obstacle,
        "agent_bins": bins(agent_c, h, n_bins, bin_frame),
        "obstacle_bins": bins(obst_c, h, n_bins, bin_frame),
        "headings": h,
        "agent_scale": scale(agent_c),
        "obstacle_scale": scale(obst_c),
        "goal_scale": np.linalg.norm(g, axis=1),
    }


def neighbor_pairs(positions, cutoff, grid):
    """Every unordered pair ``(i, j)``, ``i < j``, at distance ``< cutoff`` among the candidates that the cell
    grid ``grid`` (`sfm.neighbors.CellGrid`) hands the force kernels (``row_range`` over its rows), sorted:
    equal to the brute-force pairs exactly when the grid misses no neighbour."""
    from sfm.neighbors import row_range

    pos_s = np.asarray(positions, dtype=np.float64)[grid.order]
    pairs = []
    for i in range(len(pos_s)):
        c = int(grid.cell_of[i])
        for dy in range(-grid.reach, grid.reach + 1):
            start, end = row_range(grid.cell_start, c, grid.nx, grid.ny, int(grid.row_reach[dy + grid.reach]), dy)
            j = np.arange(max(start, i + 1), end)
            d = pos_s[j] - pos_s[i]
            near = j[d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] < cutoff * cutoff]
            a, b = grid.order[i], grid.order[near]
            pairs.extend(zip(np.minimum(a, b).tolist(), np.maximum(a, b).tolist()))
    out = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    return out[np.lexsort((out[:, 1], out[:, 0]))]
