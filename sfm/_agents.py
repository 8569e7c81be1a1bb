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


# The per-neighbour loops live in their own functions: LLVM vectorises them there, and did not inside the
# kernel's prange body (the same loops ran as scalar code, 30 ns a pair). Kinds are 0 or 1 (a select, not
# a table gather: gathers stopped the vectorisation too).


@njit(cache=True, error_model="numpy")
def _first_approach(m, ex_s, ey_s, ux_s, uy_s, cos2, wide_cone, t_buf):
    """``min_q t_qp`` over the first m neighbours approaching inside the cone (SPEC 2.3), inf if none;
    ``t_buf`` is scratch."""
    _approach_times(m, ex_s, ey_s, ux_s, uy_s, cos2, wide_cone, t_buf)
    t_first = math.inf
    for k in range(m):
        t_first = t_buf[k] if t_buf[k] < t_first else t_first
    return t_first


@njit(cache=True, error_model="numpy")
def _first_approaches(m, ex_s, ey_s, ux_s, uy_s, cos2, wide_cone, hx, hy, t_buf, ahead_buf):
    """``(t_all, t_ahead)``: `_first_approach` over every neighbour and over those ahead of the heading
    (hx, hy) alone, from one pass of the approach times (``t_buf``, ``ahead_buf``: scratch)."""
    _approach_times(m, ex_s, ey_s, ux_s, uy_s, cos2, wide_cone, t_buf)
    for k in range(m):
        ahead = ex_s[k] * hx + ey_s[k] * hy < 0.0  # e = p - q: q ahead when e points backwards
        ahead_buf[k] = t_buf[k] if ahead else math.inf
    t_all = math.inf
    t_ahead = math.inf
    for k in range(m):
        t_all = t_buf[k] if t_buf[k] < t_all else t_all
        t_ahead = ahead_buf[k] if ahead_buf[k] < t_ahead else t_ahead
    return t_all, t_ahead


@njit(cache=True, error_model="numpy", inline="always")  # inlined: one loop nest for LLVM, as before the split
def _approach_times(m, ex_s, ey_s, ux_s, uy_s, cos2, wide_cone, t_buf):
    """``t_qp`` of each of the first m neighbours (SPEC 2.3) in ``t_buf``: inf unless it approaches inside the
    cone."""
    for k in range(m):
        ux = ux_s[k]
        uy = uy_s[k]
        rw = ex_s[k] * ux + ey_s[k] * uy
        w2 = ux * ux + uy * uy
        dd = ex_s[k] * ex_s[k] + ey_s[k] * ey_s[k]  # recomputed: cheaper than one more array to compact
        if wide_cone:
            cone = (rw >= 0.0) | (rw * rw <= cos2 * dd * w2)
        else:
            cone = (rw >= 0.0) & (rw * rw >= cos2 * dd * w2)
        ok = cone & (w2 > 0.0)
        t = rw / (w2 if ok else 1.0)
        t_buf[k] = t if ok else math.inf


@njit(cache=True, inline="always", error_model="numpy")
def _predicted_term(rx, ry, ux, uy, tp, robot, ib0, ib1, d0, d1, predicted_delta, max_exponent):
    """One neighbour's eq. 3 at the time ``tp``: the exponential's argument and the predicted separation
    d' = e - u tp, ``(arg, d'x, d'y, |d'|)`` (e itself where d' vanishes)."""
    d = math.sqrt(rx * rx + ry * ry)
    qx = rx - ux * tp
    qy = ry - uy * tp
    qn = math.sqrt(qx * qx + qy * qy)
    tiny = qn < COINCIDENT
    qx = rx if tiny else qx
    qy = ry if tiny else qy
    qn = d if tiny else qn
    delta = (qn if predicted_delta else d) - (d1 if robot else d0)
    return min(-delta * (ib1 if robot else ib0), max_exponent), qx, qy, qn


@njit(cache=True, error_model="numpy")
def _zanlungo_terms(m, ex_s, ey_s, ux_s, uy_s, kq, tp, scale, a0, a1, ib0, ib1, d0, d1, predicted_delta,
                    max_exponent, arg, fxb, fyb):
    """Eq. 3 before the exponential: its argument in ``arg`` and ``A |v_p| / t_p * d'/|d'|`` in (fxb, fyb)."""
    for k in range(m):
        robot = kq[k] != 0
        e_arg, qx, qy, qn = _predicted_term(ex_s[k], ey_s[k], ux_s[k], uy_s[k], tp, robot, ib0, ib1, d0, d1,
                                            predicted_delta, max_exponent)
        arg[k] = e_arg
        coef = (a1 if robot else a0) * scale / qn
        fxb[k] = coef * qx
        fyb[k] = coef * qy


@njit(cache=True, error_model="numpy")
def _zanlungo_view_terms(m, ex_s, ey_s, ux_s, uy_s, kq, tp_all, tp_ahead, speed, hx, hy, a0, a1, ib0, ib1, d0, d1,
                         predicted_delta, max_exponent, arg, fxb, fyb):
    """`_zanlungo_terms` with the field of view along the heading (hx, hy), for an agent whose first approach
    is from behind: a neighbour ahead acts with ``tp_ahead``, the first approach among those ahead (inf: it
    exerts nothing), one behind with ``tp_all``. Branch-free, as `_zanlungo_terms`, so that it vectorises."""
    none_ahead = tp_ahead == math.inf
    t_front = 1.0 if none_ahead else tp_ahead
    scale_behind = speed / tp_all
    scale_front = 0.0 if none_ahead else speed / t_front
    for k in range(m):
        robot = kq[k] != 0
        behind = ex_s[k] * hx + ey_s[k] * hy >= 0.0  # e = p - q points along the heading: q is behind
        e_arg, qx, qy, qn = _predicted_term(ex_s[k], ey_s[k], ux_s[k], uy_s[k], tp_all if behind else t_front,
                                            robot, ib0, ib1, d0, d1, predicted_delta, max_exponent)
        arg[k] = e_arg
        coef = (a1 if robot else a0) * (scale_behind if behind else scale_front) / qn
        fxb[k] = coef * qx
        fyb[k] = coef * qy


@njit(cache=True, error_model="numpy")
def _cut_rear_push(m, ex_s, ey_s, hx, hy, drop, fxb, fyb):
    """The field of view's second half: of each neighbour behind the heading (hx, hy), the part of its term
    that pushes along the heading reduced by the fraction ``drop``."""
    for k in range(m):
        behind = ex_s[k] * hx + ey_s[k] * hy >= 0.0
        push = fxb[k] * hx + fyb[k] * hy
        cut = drop * push if (behind & (push > 0.0)) else 0.0
        fxb[k] -= cut * hx
        fyb[k] -= cut * hy


@njit(cache=True, error_model="numpy")
def _helbing_terms(m, ex_s, ey_s, kq, a0, a1, ib0, ib1, d0, d1, max_exponent, arg, fxb, fyb):
    """Eq. 2 before the exponential, as `_zanlungo_terms`."""
    for k in range(m):
        robot = kq[k] != 0
        rx = ex_s[k]
        ry = ey_s[k]
        d = math.sqrt(rx * rx + ry * ry)
        arg[k] = min(((d1 if robot else d0) - d) * (ib1 if robot else ib0), max_exponent)
        coef = (a1 if robot else a0) / d
        fxb[k] = coef * rx
        fyb[k] = coef * ry


@njit(cache=True, error_model="numpy")
def _classify(m, fxb, fyb, ch, sh, thresholds, heading_frame, bins_k):
    """The bin of each of the first m forces (SPEC 2.6, heading (ch, sh)) in ``bins_k``; with
    ``heading_frame`` the forces are turned into that frame in place."""
    for k in range(m):
        lx = ch * fxb[k] + sh * fyb[k]
        ly = -sh * fxb[k] + ch * fyb[k]
        bins_k[k] = bin_of(lx, ly, thresholds)
        if heading_frame:
            fxb[k] = lx
            fyb[k] = ly


@njit(cache=True, parallel=True, error_model="numpy")
def agent_forces(
    x_s,  # [N] x of the positions sorted by cell, m (one array per coordinate: contiguous loads)
    y_s,  # [N] y, same order
    vx_s,  # [N] velocities, same order, m/s
    vy_s,  # [N]
    kind_s,  # [N] int64 kinds, same order
    mixed,  # bool: some kind is not 0 (else the kinds need not be copied: all neighbours are people)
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
    cutoff2,  # m^2, with a person as the neighbour
    cutoff2_robot,  # m^2, with a robot as the neighbour (read only when mixed)
    max_exponent,
    rear_push,  # λ < 1: a field of view (`_zanlungo_view_terms`, `_cut_rear_push`) along the heading cos_h, sin_h; 1: the paper's sum
    cos_h,  # [N] reference heading (original order); with rear_push < 1 also the field of view's
    sin_h,  # [N]
    thresholds,  # [M] bin thresholds (sfm.bins.bin_thresholds)
    heading_frame,  # bool: bins in the heading frame instead of world
    n_chunks,
    capacity,  # most candidates any agent scans (CellGrid.max_candidates)
    out_total,  # [N, 2] original order
    out_bins,  # [N, M, 2] original order
    out_ttc,  # [N] t_p of SPEC 2.3 (inf when no agent approaches), original order
):
    n = x_s.shape[0]
    m_bins = thresholds.shape[0]
    cos2 = cos_cone * cos_cone
    wide_cone = cos_cone < 0.0  # a cone wider than pi/2: r.w may be negative inside it
    table_A = np.ascontiguousarray(pair_table[:, :, 0])
    table_inv_B = 1.0 / pair_table[:, :, 1]
    table_d = np.ascontiguousarray(pair_table[:, :, 2])
    per_chunk = (n + n_chunks - 1) // n_chunks
    for chunk in prange(n_chunks):
        # Scratch for the neighbours within the cut-off of one agent: their relative position (p minus q),
        # relative velocity (q minus p) and kind, copied once so that the loops below read contiguous memory
        # (they vectorise; gathers through a neighbour index did not), then their force vectors.
        ex_s = np.empty(capacity)
        ey_s = np.empty(capacity)
        ux_s = np.empty(capacity)
        uy_s = np.empty(capacity)
        kq = np.zeros(capacity, np.int64)
        fxb = np.empty(capacity)
        fyb = np.empty(capacity)
        arg = np.empty(capacity)
        bits = np.empty(capacity, np.int64)
        bins_k = np.empty(capacity, np.int64)
        acc = np.zeros((m_bins, 2))
        for i in range(chunk * per_chunk, min(n, (chunk + 1) * per_chunk)):
            p = order[i]
            px = x_s[i]
            py = y_s[i]
            vx = vx_s[i]
            vy = vy_s[i]
            kp = kind_s[i]
            c = cell_of[i]
            m = np.int64(0)  # not a literal 0: Numba would compile every helper m reaches twice
            for dy in range(-reach, reach + 1):
                start, end = row_range(cell_start, c, nx, ny, row_reach[dy + reach], dy)
                for j_ in range(start, end):
                    # Branch-free compaction: write every candidate, advance only for neighbours. About
                    # half the candidates of a window are within the cut-off, so a branch here would be
                    # mispredicted half of the time. Unsigned indices: Numba then omits its negative-index
                    # wraparound on every access (the loop was 53 instructions a candidate, then 29).
                    j = np.uint64(j_)
                    slot = np.uint64(m)
                    ex = px - x_s[j]
                    ey = py - y_s[j]
                    d2 = ex * ex + ey * ey
                    ex_s[slot] = ex
                    ey_s[slot] = ey
                    ux_s[slot] = vx_s[j] - vx
                    uy_s[slot] = vy_s[j] - vy
                    limit = cutoff2
                    if mixed:
                        kq[slot] = kind_s[j]
                        if kind_s[j] != 0:
                            limit = cutoff2_robot
                    m += (d2 < limit) & (d2 >= COINCIDENT * COINCIDENT)  # also drops j == i
            hx = cos_h[p]
            hy = sin_h[p]
            view = zanlungo and rear_push < 1.0
            t_ahead = math.inf  # with a field of view, the neighbours ahead share the first approach among them
            if view:
                t_first, t_ahead = _first_approaches(m, ex_s, ey_s, ux_s, uy_s, cos2, wide_cone, hx, hy, arg, fxb)
            else:
                t_first = _first_approach(m, ex_s, ey_s, ux_s, uy_s, cos2, wide_cone, arg) if zanlungo else math.inf
            out_ttc[p] = t_first
            tx = 0.0
            ty = 0.0
            speed = math.sqrt(vx * vx + vy * vy)
            active = m > 0
            if zanlungo:
                active = active and t_first < math.inf and speed > 0.0
            if active:
                # The interaction parameters of this agent with a person (kind 0) and with a robot (kind 1).
                a0, a1 = table_A[kp, 0], table_A[kp, 1]
                ib0, ib1 = table_inv_B[kp, 0], table_inv_B[kp, 1]
                d0, d1 = table_d[kp, 0], table_d[kp, 1]
                if zanlungo:
                    tp = max(t_min, t_first)
                    if view and t_ahead != t_first:  # the first approach is from behind
                        _zanlungo_view_terms(m, ex_s, ey_s, ux_s, uy_s, kq, tp, max(t_min, t_ahead), speed, hx, hy,
                                             a0, a1, ib0, ib1, d0, d1, predicted_delta, max_exponent, arg, fxb, fyb)
                    else:  # with a field of view too: who approaches first is ahead, so all share its t_p
                        _zanlungo_terms(m, ex_s, ey_s, ux_s, uy_s, kq, tp, speed / tp, a0, a1, ib0, ib1, d0, d1,
                                        predicted_delta, max_exponent, arg, fxb, fyb)
                    if view:
                        _cut_rear_push(m, ex_s, ey_s, hx, hy, 1.0 - rear_push, fxb, fyb)
                else:
                    _helbing_terms(m, ex_s, ey_s, kq, a0, a1, ib0, ib1, d0, d1, max_exponent, arg, fxb, fyb)
                exp_inplace(arg, m, bits)
                for k in range(m):
                    fxb[k] *= arg[k]
                    fyb[k] *= arg[k]
                    tx += fxb[k]
                    ty += fyb[k]
            else:
                m = np.int64(0)
            out_total[p, 0] = tx
            out_total[p, 1] = ty
            if m_bins == 1 and not heading_frame:
                # One world-frame bin holds every force, summed in the same order as the total.
                out_bins[p, 0, 0] = tx
                out_bins[p, 0, 1] = ty
                continue
            # Bins: directions classified in a SIMD loop, then a short scalar scatter.
            _classify(m, fxb, fyb, cos_h[p], sin_h[p], thresholds, heading_frame, bins_k)
            acc[:, :] = 0.0
            for k in range(m):
                acc[bins_k[k], 0] += fxb[k]
                acc[bins_k[k], 1] += fyb[k]
            for b in range(m_bins):
                out_bins[p, b, 0] = acc[b, 0]
                out_bins[p, b, 1] = acc[b, 1]
