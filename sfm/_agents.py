"""Compiled agent-agent forces: Zanlungo collision prediction (SPEC 2.3) or Helbing repulsion (SPEC 2.2).

Agents arrive sorted by cell (see :mod:`sfm.neighbors`). ``prange`` runs over slices of sorted agents; each
slice owns its scratch buffers and every agent writes only its own output rows, so threads never share a
write.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from sfm._fastmath import exp_inplace
from sfm.bins import bin_of
from sfm.neighbors import row_range

# Pairs closer than this are "coincident": no force between them, and no NaN (SPEC 2.3).
COINCIDENT = 1e-9


@njit(cache=True, parallel=True, error_model="numpy")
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
    row_reach,  # [2 reach + 1] columns to visit per row offset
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
    cos2 = cos_cone * cos_cone
    wide_cone = cos_cone < 0.0  # a cone wider than pi/2: r.w may be negative inside it
    table_A = np.ascontiguousarray(pair_table[:, :, 0])
    table_inv_B = 1.0 / pair_table[:, :, 1]
    table_d = np.ascontiguousarray(pair_table[:, :, 2])
    per_chunk = (n + n_chunks - 1) // n_chunks
    for chunk in prange(n_chunks):
        # Scratch for the neighbours within the cut-off of one agent: their sorted index and distance²,
        # then their force vectors.
        nbr = np.empty(capacity, np.int64)
        dd = np.empty(capacity)
        fxb = np.empty(capacity)
        fyb = np.empty(capacity)
        arg = np.empty(capacity)
        bits = np.empty(capacity, np.int64)
        bins_k = np.empty(capacity, np.int64)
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
            for dy in range(-reach, reach + 1):
                start, end = row_range(cell_start, c, nx, ny, row_reach[dy + reach], dy)
                for j in range(start, end):
                    # Branch-free compaction: write every candidate, advance only for neighbours. About
                    # half the candidates of a window are within the cut-off, so a branch here would be
                    # mispredicted half of the time.
                    ex = px - pos_s[j, 0]
                    ey = py - pos_s[j, 1]
                    d2 = ex * ex + ey * ey
                    nbr[m] = j
                    dd[m] = d2
                    m += (d2 < cutoff2) & (d2 >= COINCIDENT * COINCIDENT)  # also drops j == i
            t_first = math.inf
            if zanlungo:
                # min_q t_qp over the neighbours approaching inside the cone (SPEC 2.3).
                for k in range(m):
                    j = nbr[k]
                    ex = px - pos_s[j, 0]
                    ey = py - pos_s[j, 1]
                    ux = vel_s[j, 0] - vx
                    uy = vel_s[j, 1] - vy
                    rw = ex * ux + ey * uy
                    w2 = ux * ux + uy * uy
                    if wide_cone:
                        cone = (rw >= 0.0) | (rw * rw <= cos2 * dd[k] * w2)
                    else:
                        cone = (rw >= 0.0) & (rw * rw >= cos2 * dd[k] * w2)
                    t = rw / w2
                    t_first = t if (cone & (w2 > 0.0) & (t < t_first)) else t_first
            out_ttc[p] = t_first
            tx = 0.0
            ty = 0.0
            speed = math.sqrt(vx * vx + vy * vy)
            active = m > 0
            if zanlungo:
                active = active and t_first < math.inf and speed > 0.0
            if active:
                tp = max(t_min, t_first)
                scale = speed / tp
                # Three simple loops instead of one: geometry (sqrt, division), exp, then the sums, so
                # that the first two run as SIMD code.
                for k in range(m):
                    j = nbr[k]
                    kk = kind_s[j]
                    rx = px - pos_s[j, 0]
                    ry = py - pos_s[j, 1]
                    d = math.sqrt(dd[k])
                    if zanlungo:
                        qx = rx - (vel_s[j, 0] - vx) * tp
                        qy = ry - (vel_s[j, 1] - vy) * tp
                        qn = math.sqrt(qx * qx + qy * qy)
                        tiny = qn < COINCIDENT
                        qx = rx if tiny else qx
                        qy = ry if tiny else qy
                        qn = d if tiny else qn
                        delta = (qn if predicted_delta else d) - table_d[kp, kk]
                        arg[k] = min(-delta * table_inv_B[kp, kk], max_exponent)
                        coef = table_A[kp, kk] * scale / qn
                        fxb[k] = coef * qx
                        fyb[k] = coef * qy
                    else:
                        arg[k] = min((table_d[kp, kk] - d) * table_inv_B[kp, kk], max_exponent)
                        coef = table_A[kp, kk] / d
                        fxb[k] = coef * rx
                        fyb[k] = coef * ry
                exp_inplace(arg, m, bits)
                for k in range(m):
                    fxb[k] *= arg[k]
                    fyb[k] *= arg[k]
                    tx += fxb[k]
                    ty += fyb[k]
            else:
                m = 0
            out_total[p, 0] = tx
            out_total[p, 1] = ty
            # Bins: directions classified in a SIMD loop, then a short scalar scatter.
            ch = cos_h[p]
            sh = sin_h[p]
            for k in range(m):
                lx = ch * fxb[k] + sh * fyb[k]
                ly = -sh * fxb[k] + ch * fyb[k]
                bins_k[k] = bin_of(lx, ly, thresholds)
                if heading_frame:
                    fxb[k] = lx
                    fyb[k] = ly
            acc[:, :] = 0.0
            for k in range(m):
                acc[bins_k[k], 0] += fxb[k]
                acc[bins_k[k], 1] += fyb[k]
            for b in range(m_bins):
                out_bins[p, b, 0] = acc[b, 0]
                out_bins[p, b, 1] = acc[b, 1]
