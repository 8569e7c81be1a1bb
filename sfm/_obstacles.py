"""Compiled obstacle forces: Helbing repulsion from polygons and walls (SPEC 2.2).

Outside a shape, every local minimum of the distance along each boundary chain contributes one force: the
interior foot of a perpendicular on a segment, or a vertex that is the nearest point of both segments meeting
there (an open chain's end point when it is the nearest point of its one segment). Inside a solid shape only
the global nearest boundary point acts, with a negative distance, pushing out.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from sfm.bins import bin_of

# Foot-of-perpendicular parameters within this of a segment end count as that end, so that a point beside
# the shared vertex of two collinear segments gets one force, not two.
_END = 1e-12
# Closer than this to the boundary, the direction comes from the segment's normal instead.
_ON_BOUNDARY = 1e-9


@njit(cache=True, inline="always", error_model="numpy")
def _segment(vertices, chain_start, chain_closed, ch, s):
    """End points of segment ``s`` of chain ``ch``."""
    a0 = chain_start[ch]
    nv = chain_start[ch + 1] - a0
    ia = a0 + s
    ib = a0 + (s + 1) % nv
    return vertices[ia, 0], vertices[ia, 1], vertices[ib, 0], vertices[ib, 1]


@njit(cache=True, inline="always", error_model="numpy")
def _n_segments(chain_start, chain_closed, ch):
    nv = chain_start[ch + 1] - chain_start[ch]
    return nv if chain_closed[ch] else nv - 1


@njit(cache=True, inline="always", error_model="numpy")
def _param(px, py, ax, ay, bx, by):
    ex = bx - ax
    ey = by - ay
    return ((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey)


@njit(cache=True, error_model="numpy")
def _inside(px, py, vertices, chain_start, chain_closed, c0, c1):
    """Even-odd rule over chains ``c0 .. c1 - 1`` (a polygon's exterior and holes)."""
    inside = False
    for ch in range(c0, c1):
        for s in range(_n_segments(chain_start, chain_closed, ch)):
            ax, ay, bx, by = _segment(vertices, chain_start, chain_closed, ch, s)
            if (ay > py) != (by > py):
                x_cross = ax + (py - ay) * (bx - ax) / (by - ay)
                if px < x_cross:
                    inside = not inside
    return inside


@njit(cache=True, inline="always", error_model="numpy")
def _push(fx, fy, ch_, sh_, thresholds, heading_frame, acc):
    if thresholds.shape[0] == 1 and not heading_frame:
        return  # one world-frame bin: the kernel writes the total there (the same sum, in the same order)
    lx = ch_ * fx + sh_ * fy
    ly = -sh_ * fx + ch_ * fy
    b = bin_of(lx, ly, thresholds)
    if heading_frame:
        acc[b, 0] += lx
        acc[b, 1] += ly
    else:
        acc[b, 0] += fx
        acc[b, 1] += fy


@njit(cache=True, parallel=True, error_model="numpy")
def obstacle_forces(
    positions,  # [N, 2] m
    vertices,  # [V, 2] obstacle vertices, m
    chain_start,  # [C + 1]
    chain_closed,  # [C] bool
    shape_start,  # [S + 1] offsets into chains
    shape_solid,  # [S] bool
    shape_bbox,  # [S, 4]
    grid_origin,  # [2]
    grid_cell,  # m
    grid_nx,
    grid_ny,
    grid_start,  # [nx * ny + 1]
    grid_items,  # shape indices
    A,  # m/s^2
    B,  # m
    d0,  # m
    cutoff,  # m
    max_exponent,
    cos_h,  # [N] reference heading
    sin_h,  # [N]
    thresholds,  # [M]
    heading_frame,  # bool
    n_chunks,
    out_total,  # [N, 2]
    out_bins,  # [N, M, 2]
):
    n = positions.shape[0]
    m_bins = thresholds.shape[0]
    cutoff2 = cutoff * cutoff
    per_chunk = (n + n_chunks - 1) // n_chunks
    for chunk in prange(n_chunks):
        acc = np.zeros((m_bins, 2))
        for p in range(chunk * per_chunk, min(n, (chunk + 1) * per_chunk)):
            px = positions[p, 0]
            py = positions[p, 1]
            ch_ = cos_h[p]
            sh_ = sin_h[p]
            acc[:, :] = 0.0
            tx = 0.0
            ty = 0.0
            gx = math.floor((px - grid_origin[0]) / grid_cell)
            gy = math.floor((py - grid_origin[1]) / grid_cell)
            if 0 <= gx < grid_nx and 0 <= gy < grid_ny:
                cell = int(gy) * grid_nx + int(gx)
                for item in range(grid_start[cell], grid_start[cell + 1]):
                    s = grid_items[item]
                    bx0 = shape_bbox[s, 0]
                    by0 = shape_bbox[s, 1]
                    bx1 = shape_bbox[s, 2]
                    by1 = shape_bbox[s, 3]
                    ox = max(bx0 - px, 0.0, px - bx1)
                    oy = max(by0 - py, 0.0, py - by1)
                    if ox * ox + oy * oy > cutoff2:
                        continue
                    c0 = shape_start[s]
                    c1 = shape_start[s + 1]
                    solid = shape_solid[s]
                    inside = solid and ox == 0.0 and oy == 0.0 and _inside(
                        px, py, vertices, chain_start, chain_closed, c0, c1
                    )
                    if inside:
                        # Only the global nearest boundary point, with a negative distance.
                        best = math.inf
                        nx_ = 0.0
                        ny_ = 0.0
                        for ch in range(c0, c1):
                            for sg in range(_n_segments(chain_start, chain_closed, ch)):
                                ax, ay, bx, by = _segment(vertices, chain_start, chain_closed, ch, sg)
                                u = min(max(_param(px, py, ax, ay, bx, by), 0.0), 1.0)
                                qx = ax + u * (bx - ax)
                                qy = ay + u * (by - ay)
                                dist = math.sqrt((qx - px) ** 2 + (qy - py) ** 2)
                                if dist < best:
                                    best = dist
                                    if dist < _ON_BOUNDARY:
                                        # Outward normal: the solid is on the left of every segment.
                                        ln = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
                                        nx_ = (by - ay) / ln
                                        ny_ = -(bx - ax) / ln
                                    else:
                                        nx_ = (qx - px) / dist
                                        ny_ = (qy - py) / dist
                        mag = A * math.exp(min((d0 + best) / B, max_exponent))
                        fx = mag * nx_
                        fy = mag * ny_
                        tx += fx
                        ty += fy
                        _push(fx, fy, ch_, sh_, thresholds, heading_frame, acc)
                        continue
                    for ch in range(c0, c1):
                        closed = chain_closed[ch]
                        n_seg = _n_segments(chain_start, chain_closed, ch)
                        if closed:
                            ax, ay, bx, by = _segment(vertices, chain_start, chain_closed, ch, n_seg - 1)
                            u_prev = _param(px, py, ax, ay, bx, by)
                        else:
                            u_prev = 2.0  # an open chain's first vertex needs only its own segment
                        for sg in range(n_seg + (0 if closed else 1)):
                            last_vertex = sg == n_seg  # the end point of an open chain
                            if last_vertex:
                                ax, ay, bx, by = _segment(vertices, chain_start, chain_closed, ch, sg - 1)
                                u = 2.0
                                ax, ay = bx, by
                            else:
                                ax, ay, bx, by = _segment(vertices, chain_start, chain_closed, ch, sg)
                                u = _param(px, py, ax, ay, bx, by)
                            # The vertex at the start of this segment (a = vertex sg).
                            if u_prev >= 1.0 - _END and (last_vertex or u <= _END):
                                qx = ax
                                qy = ay
                            elif not last_vertex and _END < u < 1.0 - _END:
                                qx = ax + u * (bx - ax)
                                qy = ay + u * (by - ay)
                            else:
                                u_prev = u
                                continue
                            u_prev = u
                            rx = px - qx
                            ry = py - qy
                            dist2 = rx * rx + ry * ry
                            if dist2 > cutoff2:
                                continue
                            dist = math.sqrt(dist2)
                            if dist < _ON_BOUNDARY:
                                # On the boundary: a polygon pushes out (right normal), a wall to its left.
                                if last_vertex:
                                    ax, ay, bx, by = _segment(vertices, chain_start, chain_closed, ch, sg - 1)
                                ln = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
                                sign = 1.0 if solid else -1.0
                                rx = sign * (by - ay) / ln
                                ry = -sign * (bx - ax) / ln
                                dist = 0.0
                            else:
                                rx /= dist
                                ry /= dist
                            mag = A * math.exp(min((d0 - dist) / B, max_exponent))
                            fx = mag * rx
                            fy = mag * ry
                            tx += fx
                            ty += fy
                            _push(fx, fy, ch_, sh_, thresholds, heading_frame, acc)
            out_total[p, 0] = tx
            out_total[p, 1] = ty
            if m_bins == 1 and not heading_frame:
                out_bins[p, 0, 0] = tx
                out_bins[p, 0, 1] = ty
                continue
            for b in range(m_bins):
                out_bins[p, b, 0] = acc[b, 0]
                out_bins[p, b, 1] = acc[b, 1]


@njit(cache=True)
def inside_solid(points, vertices, chain_start, chain_closed, shape_start, shape_solid, shape_bbox):
    """``[N]`` bool: the points ``[N, 2]`` strictly inside a solid shape (even-odd rule over its rings)."""
    out = np.zeros(points.shape[0], np.bool_)
    for i in range(points.shape[0]):
        px = points[i, 0]
        py = points[i, 1]
        for s in range(shape_solid.shape[0]):
            if not shape_solid[s]:
                continue
            if px < shape_bbox[s, 0] or px > shape_bbox[s, 2] or py < shape_bbox[s, 1] or py > shape_bbox[s, 3]:
                continue
            if _inside(px, py, vertices, chain_start, chain_closed, shape_start[s], shape_start[s + 1]):
                out[i] = True
                break
    return out
