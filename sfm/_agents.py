"""Compiled agent-agent forces: Zanlungo collision prediction (SPEC 2.3) or Helbing repulsion (SPEC 2.2).

Agents arrive sorted by cell (see :mod:`sfm.neighbors`). ``prange`` runs over slices of sorted agents; each
slice owns its scratch buffers and every agent writes only its own output rows, so threads never share a
write.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from sfm.bins import bin_of
from sfm.neighbors import row_range

# Pairs closer than this are "coincident": no force between them, and no NaN (SPEC 2.3).
COINCIDENT = 1e-9


@njit(cache=True, parallel=True)
def agent_forces(
    pos_s,  # [N, 2] positions sorted by cell, m
    vel_s,  # [N, 2] velocities, same order, m/s
    kind_s,  # [N] int64 kinds, same order
    order,  # [N] original index of each sorted agent
    cell_of,  # [N] cell of each sorted agent
    cell_start,  # [nx * ny + 1]
    nx,
    ny,
    reach,
    pair_table,  # [2, 2, 3] (A, B, d) by (kind of p, kind of q)
    zanlungo,  # bool: collision prediction (True) or isotropic Helbing (False)
    predicted_delta,  # bool: delta from |d'| (Zanlungo 2011) instead of the current distance (paper)
    t_min,  # s
    cos_cone,  # cos of the approach cone half-angle
    cutoff2,  # m^2
    max_exponent,
    cos_h,  # [N] reference heading (original order)
    sin_h,  # [N]
    thresholds,  # [M] bin thresholds (sfm.bins.bin_thresholds)
    heading_frame,  # bool: bins in the heading frame instead of world
    n_chunks,
    capacity,  # most candidates any agent scans (CellGrid.max_candidates)
    out_total,  # [N, 2] original order
    out_bins,  # [N, M, 2] original order
    out_ttc,  # [N] t_p of SPEC 2.3 (inf when no agent approaches), original order
):
    n = pos_s.shape[0]
    m_bins = thresholds.shape[0]
    per_chunk = (n + n_chunks - 1) // n_chunks
    for chunk in prange(n_chunks):
        # Scratch for the neighbours within the cut-off of one agent.
        rx = np.empty(capacity)
        ry = np.empty(capacity)
        wx = np.empty(capacity)
        wy = np.empty(capacity)
        dd = np.empty(capacity)
        kq = np.empty(capacity, np.int64)
        acc = np.zeros((m_bins, 2))
        for i in range(chunk * per_chunk, min(n, (chunk + 1) * per_chunk)):
            p = order[i]
            px = pos_s[i, 0]
            py = pos_s[i, 1]
            vx = vel_s[i, 0]
            vy = vel_s[i, 1]
            kp = kind_s[i]
            c = cell_of[i]
            m = 0
            t_first = math.inf
            for dy in range(-reach, reach + 1):
                start, end = row_range(cell_start, c, nx, ny, reach, dy)
                for j in range(start, end):
                    ex = px - pos_s[j, 0]
                    ey = py - pos_s[j, 1]
                    d2 = ex * ex + ey * ey
                    if d2 > cutoff2 or d2 < COINCIDENT * COINCIDENT:
                        continue  # also skips j == i
                    ux = vel_s[j, 0] - vx
                    uy = vel_s[j, 1] - vy
                    rx[m] = ex
                    ry[m] = ey
                    wx[m] = ux
                    wy[m] = uy
                    dd[m] = d2
                    kq[m] = kind_s[j]
                    m += 1
                    if zanlungo:
                        rw = ex * ux + ey * uy
                        w2 = ux * ux + uy * uy
                        if w2 > 0.0 and rw >= cos_cone * math.sqrt(d2 * w2):
                            t = rw / w2
                            if t < t_first:
                                t_first = t
            out_ttc[p] = t_first
            ch = cos_h[p]
            sh = sin_h[p]
            acc[:, :] = 0.0
            tx = 0.0
            ty = 0.0
            speed = math.sqrt(vx * vx + vy * vy)
            active = m > 0
            if zanlungo:
                active = active and t_first < math.inf and speed > 0.0
            if active:
                tp = max(t_min, t_first)
                for k in range(m):
                    A = pair_table[kp, kq[k], 0]
                    B = pair_table[kp, kq[k], 1]
                    dq = pair_table[kp, kq[k], 2]
                    d = math.sqrt(dd[k])
                    if zanlungo:
                        qx = rx[k] - wx[k] * tp
                        qy = ry[k] - wy[k] * tp
                        qn = math.sqrt(qx * qx + qy * qy)
                        if qn < COINCIDENT:
                            qx = rx[k]
                            qy = ry[k]
                            qn = d
                        delta = (qn if predicted_delta else d) - dq
                        mag = A * (speed / tp) * math.exp(min(-delta / B, max_exponent)) / qn
                        fx = mag * qx
                        fy = mag * qy
                    else:
                        mag = A * math.exp(min((dq - d) / B, max_exponent)) / d
                        fx = mag * rx[k]
                        fy = mag * ry[k]
                    tx += fx
                    ty += fy
                    lx = ch * fx + sh * fy
                    ly = -sh * fx + ch * fy
                    b = bin_of(lx, ly, thresholds)
                    if heading_frame:
                        acc[b, 0] += lx
                        acc[b, 1] += ly
                    else:
                        acc[b, 0] += fx
                        acc[b, 1] += fy
            out_total[p, 0] = tx
            out_total[p, 1] = ty
            for b in range(m_bins):
                out_bins[p, b, 0] = acc[b, 0]
                out_bins[p, b, 1] = acc[b, 1]
