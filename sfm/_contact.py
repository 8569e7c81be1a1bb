"""Compiled bodies and walls for the crowd preset (SPEC 2.7): contact forces in sub-steps, and walls no step
crosses. Private: `sfm.step` calls `contact_substeps` when the parameters ask for contact or for walls
that hold.

* **Bodies** (Helbing, Farkas & Vicsek 2000, per unit mass): two agents whose centres are closer than the
  sum of their radii, ``g = r_p + r_q − d > 0``, push each other apart with ``k g n`` and rub with
  ``κ g (Δv · t) t`` (n from q to p, t its left normal, Δv = v_q − v_p). A wall acts the same on an agent
  closer than its radius: ``k g n − κ g (v · t) t``, with n from the wall's nearest point to the centre.
  Each boundary chain touches once per local minimum of its distance, as in `sfm._obstacles`, so an agent
  at a joint between two segments of a chain feels one contact, not two.
* **Sub-steps.** k = 1500 s⁻² gives two touching bodies an angular frequency √(2k) ≈ 55 s⁻¹. That is beyond
  explicit stability at dt = 0.05 s (ω dt ≈ 2.7), so contact runs in sub-steps of at most
  ``Params.contact_dt`` (0.01 s: ω h ≈ 0.55). The social forces of the step stay fixed over its sub-steps.
  Friction is limited so that one sub-step removes at most half of a pair's tangential relative velocity.
  Unlimited, κ g h reaches 3 at 0.1 m of overlap, and the rubbing would overshoot and oscillate.
* **Neighbours**: one list per step of the pairs closer than ``r_p + r_q + (v_p + v_q) dt``, v each agent's
  top speed. No pair outside it can touch before the step ends, so the sub-steps only read the list.
  `near_field` builds it in the same scan of one `sfm.neighbors.CellGrid` that finds the headway lanes (the
  speed-headway rule of the preset). Walls likewise: one list per step of each agent's boundary segments
  within ``r_p + v_p dt`` by box (`wall_lists`); far from walls it is empty, and a sub-step there does no
  wall work at all.
* **Hard bodies** (`Params.hard_bodies`, on in the crowd preset; `hard_substeps`): the spring alone lets a body
  press in until its force balances the social forces behind it, 2-4 cm between two 0.2 m bodies where nobody
  is crushed. A speculative contact (as in game physics engines) removes, after each sub-step's velocity
  update and before its move, the part of a pair's approach that would close more than its free gap within
  the sub-step: with n from q to p and ``gap = max(d − r_p − r_q, 0)``, the closing speed ``−(v_p − v_q) · n``
  may be at most ``gap / h`` (an overlapping pair may not close at all; the spring still pushes it apart).
  Each body removes half the excess along n (the momentum-conserving share of two equal bodies, so a walker
  does not shove a waiting person away at its closing speed), then is scaled back to its top speed; a
  waiting person (top speed 0) takes none of it, and the walker removes the rest in the next pass.
  `_HARD_PASSES` Jacobi passes per sub-step, each reading everyone's previous pass (one pass left counter-flow
  pairs 1-2 cm inside 0.4 m: a correction against one neighbour opens another); a pass that changes nobody
  ends them early. A kernel of its own, not a branch in `contact_substeps`: the branch and its buffers made
  the spring's kernel, which the predictor's rollout runs, about twice as slow.
* **Walls that hold**: each sub-step's displacement is tested against every boundary segment near the
  agent. If it would cross one, the agent stops just before the first crossing (1 µm along the path, on
  the side it came from), and its velocity loses its component into the segment. No centre ever ends a
  sub-step across a boundary, whatever pushed it.

Every agent writes only its own rows and reads its neighbours' previous sub-step: results do not depend on
the number of threads.
"""
from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from sfm._obstacles import _inside, _n_segments, _param, _segment
from sfm._threads import chunks, serial
from sfm.neighbors import CellGrid, compact_worlds, largest_world, row_range

_COINCIDENT = 1e-9  # m: centres this close push apart along x (lower row to the left), never NaN
_BACK_OFF = 1e-6  # m: a stopped agent stays this far (along its path) before the segment it would cross
_MAX_FRICTION = 0.5  # at most this share of a tangential relative velocity removed in one sub-step
_WALL_REACH_STEP = 0.05  # m: the wall lists' reach is rounded up to a multiple of this
_NEAR_ALL_PAIRS = 16  # agents in a world up to which `near_field` scans all pairs instead of building a grid
_SLOTS = 8  # contacts per agent `near_scan` keeps from its scan (more: that agent is scanned again)
_HARD_PASSES = 3  # hard bodies' passes per sub-step (one left counter-flow pairs 1-2 cm inside 0.4 m; three: 0.399)


@njit(cache=True, parallel=True)
def near_scan(pos_s, dir_s, radius_s, touch_s, order, cell_of, cell_start, nx, ny, reach, row_reach, lane_cutoff,
              lanes, yield_cos2, yield_gap, yield_ratio, n_chunks, ahead):
    """One scan of each agent's neighbourhood for both short-range rules of a crowd step (positions, unit
    directions to the goals, radii and contact reaches sorted by the grid's cells).

    Returns the CSR contact lists ``(start [N + 1], items)``: for each agent i the agents j closer than
    ``touch_s[i] + touch_s[j]`` (original rows, sorted so that sums over neighbours run in a fixed order). With
    ``lanes``, writes to
    ``ahead`` (original order) the distance along the walking direction to the nearest agent in the lane
    the body sweeps ahead: ahead, closer along it than ``lane_cutoff`` and laterally closer than the sum of
    the two radii (``inf`` when none), leaving out an agent that has this one ahead in its own lane (two
    people facing each other). With ``yield_ratio > 0`` (the yielding rule), a body within the cone
    ``cos² >= yield_cos2`` ahead whose free gap is g counts as ``yield_gap + yield_ratio g`` ahead (the
    headway cap then reads g / yield_time), unless it walks at this one within the same cone. The grid must
    hold every agent within ``2 max(touch_s)``, within ``hypot(lane_cutoff, 2 r_max)`` (the lane's corners)
    and within the yielding reach (`near_window`)."""
    n = pos_s.shape[0]
    counts = np.zeros(n + 1, np.int64)
    per_chunk = (n + n_chunks - 1) // n_chunks
    # The first `_SLOTS` contacts of each agent are kept from the scan; only an agent with more is scanned again.
    slots = np.empty(n * _SLOTS, np.int64)
    for chunk in prange(n_chunks):
        for i in range(chunk * per_chunk, min(n, (chunk + 1) * per_chunk)):
            p = order[i]
            c, best = _near(i, pos_s, dir_s, radius_s, touch_s, order, cell_of, cell_start, nx, ny, reach, row_reach,
                            lane_cutoff, lanes, yield_cos2, yield_gap, yield_ratio, slots, p * _SLOTS, _SLOTS)
            counts[p + 1] = c
            ahead[p] = best
    start = np.cumsum(counts)
    items = np.empty(start[n], np.int64)
    for chunk in prange(n_chunks):
        for i in range(chunk * per_chunk, min(n, (chunk + 1) * per_chunk)):
            p = order[i]
            a = start[p]
            c = start[p + 1] - a
            if c <= _SLOTS:
                for k in range(c):
                    items[a + k] = slots[p * _SLOTS + k]
            else:
                _near(i, pos_s, dir_s, radius_s, touch_s, order, cell_of, cell_start, nx, ny, reach, row_reach,
                      lane_cutoff, False, yield_cos2, yield_gap, 0.0, items, a, c)
            _sort_small(items, a, a + c)
    return start, items


@njit(cache=True, inline="always")
def _sort_small(items, a, b):
    """``items[a:b].sort()`` by insertion: a contact list holds a handful of rows, and Numba's quicksort for
    ``ndarray.sort`` takes about 2 s to compile on a first run, the same order for distinct rows."""
    for i in range(a + 1, b):
        v = items[i]
        j = i - 1
        while j >= a and items[j] > v:
            items[j + 1] = items[j]
            j -= 1
        items[j + 1] = v


@njit(cache=True, inline="always")
def _near(i, pos_s, dir_s, radius_s, touch_s, order, cell_of, cell_start, nx, ny, reach, row_reach, lane_cutoff,
          lanes, yield_cos2, yield_gap, yield_ratio, items, w, limit):
    """Sorted agent i's contacts (their count; the original rows of the first ``limit`` written to ``items``
    from ``w`` on) and, with ``lanes``, its distance to the nearest agent in its lane ahead (see `near_scan`)."""
    c = 0
    best = math.inf
    ex = dir_s[i, 0]
    ey = dir_s[i, 1]
    for dy in range(-reach, reach + 1):
        a, b = row_range(cell_start, cell_of[i], nx, ny, row_reach[dy + reach], dy)
        for j in range(a, b):
            if j == i:
                continue
            rx = pos_s[j, 0] - pos_s[i, 0]
            ry = pos_s[j, 1] - pos_s[i, 1]
            touch = touch_s[i] + touch_s[j]
            if rx * rx + ry * ry < touch * touch:
                if c < limit:
                    items[w + c] = order[j]
                c += 1
            if not lanes:
                continue
            along = rx * ex + ry * ey
            if yield_ratio > 0.0 and along > 0.0:
                d2 = rx * rx + ry * ry
                if along * along >= yield_cos2 * d2:
                    back = -(rx * dir_s[j, 0] + ry * dir_s[j, 1])
                    if not (back > 0.0 and back * back >= yield_cos2 * d2):  # not walking at this one
                        # Counted only within the lane's reach, as the lane's own neighbours (beyond it the
                        # cap is above every top speed): the grid's cells then never decide.
                        ahead_eq = yield_gap + yield_ratio * max(math.sqrt(d2) - radius_s[i] - radius_s[j], 0.0)
                        if ahead_eq < lane_cutoff:
                            best = min(best, ahead_eq)
            if along <= 0.0 or along >= lane_cutoff or along >= best:
                continue
            reach_ij = radius_s[i] + radius_s[j]
            if abs(rx * ey - ry * ex) >= reach_ij:
                continue
            # Two agents in each other's lane face each other: neither follows the other (else both would
            # wait for ever); their social forces make them give way.
            fx = dir_s[j, 0]
            fy = dir_s[j, 1]
            if -(rx * fx + ry * fy) > 0.0 and abs(rx * fy - ry * fx) < reach_ij:
                continue
            best = along
    return c, best


@njit(cache=True, parallel=True)
def contact_substeps(
    pos,  # [N, 2] m, read
    vel,  # [N, 2] m/s, read
    social,  # [N, 2] m/s², the step's social forces (fixed over the sub-steps)
    radius,  # [N] m
    max_speed,  # [N] m/s
    nbr_start,  # [N + 1] CSR offsets (`near_scan`)
    nbr_items,  # neighbours
    nbr_shift,  # [items, 2] m, each neighbour's shift across a periodic seam (read only when shifted)
    shifted,  # bool: some neighbour is an image across a seam (`sfm.periodic`)
    vertices, chain_start, chain_closed, shape_start, shape_solid, shape_bbox,  # sfm.Obstacles.kernel_args
    shape_of_chain,  # [chains] the shape of each chain
    wall_start,  # [N + 1] CSR offsets of each agent's wall segments (`wall_lists`)
    wall_chain,  # the chain of each listed segment
    wall_segment,  # its index in the chain (no obstacles: every list empty)
    k_body,  # s⁻²
    kappa,  # 1/(m s)
    h,  # s, sub-step
    n_sub,
    hold,  # bool: walls that hold
    n_chunks,
    out_pos,  # [N, 2] written
    out_vel,  # [N, 2] written
):
    n = pos.shape[0]
    # Sub-steps alternate between two buffers (no copies); the last one writes into out_pos and out_vel.
    spare_x = np.empty_like(pos)
    spare_v = np.empty_like(vel)
    per_chunk = (n + n_chunks - 1) // n_chunks
    for sub in range(n_sub):
        x, v, x_new, v_new = _sub_buffers(sub, n_sub, pos, vel, spare_x, spare_v, out_pos, out_vel)
        for chunk in prange(n_chunks):
            for p in range(chunk * per_chunk, min(n, (chunk + 1) * per_chunk)):
                vx, vy = _sub_velocity(p, x, v, social, radius, max_speed, nbr_start, nbr_items, nbr_shift,
                                       shifted, vertices, chain_start, chain_closed, shape_start, shape_solid,
                                       shape_bbox, shape_of_chain, wall_start, wall_chain, wall_segment, k_body,
                                       kappa, h)
                _sub_move(p, x, vx, vy, hold, vertices, chain_start, chain_closed, shape_of_chain, shape_bbox,
                          shape_solid, wall_start, wall_chain, wall_segment, h, x_new, v_new)


@njit(cache=True, parallel=True)
def hard_substeps(pos, vel, social, radius, max_speed, nbr_start, nbr_items, nbr_shift, shifted, vertices,
                  chain_start, chain_closed, shape_start, shape_solid, shape_bbox, shape_of_chain, wall_start,
                  wall_chain, wall_segment, k_body, kappa, h, n_sub, hold, n_chunks, out_pos, out_vel):
    """`contact_substeps` (the same arguments, in the same order) with the hard bodies' passes (`_no_closing`,
    the module's "Hard bodies") between each sub-step's velocity update and its move."""
    n = pos.shape[0]
    # Sub-steps alternate between two buffers as in `contact_substeps`; the passes between two more.
    spare_x = np.empty_like(pos)
    spare_v = np.empty_like(vel)
    first = np.empty_like(vel)
    second = np.empty_like(vel)
    changed = np.zeros(n_chunks, np.bool_)
    per_chunk = (n + n_chunks - 1) // n_chunks
    for sub in range(n_sub):
        x, v, x_new, v_new = _sub_buffers(sub, n_sub, pos, vel, spare_x, spare_v, out_pos, out_vel)
        for chunk in prange(n_chunks):
            for p in range(chunk * per_chunk, min(n, (chunk + 1) * per_chunk)):
                vx, vy = _sub_velocity(p, x, v, social, radius, max_speed, nbr_start, nbr_items, nbr_shift,
                                       shifted, vertices, chain_start, chain_closed, shape_start, shape_solid,
                                       shape_bbox, shape_of_chain, wall_start, wall_chain, wall_segment, k_body,
                                       kappa, h)
                first[p, 0] = vx
                first[p, 1] = vy
        read = first
        write = second
        for _ in range(_HARD_PASSES):
            changed[:] = False
            for chunk in prange(n_chunks):
                for p in range(chunk * per_chunk, min(n, (chunk + 1) * per_chunk)):
                    if _no_closing(p, x, read, radius, max_speed, nbr_start, nbr_items, nbr_shift, shifted, h,
                                   write):
                        changed[chunk] = True
            read, write = write, read
            if not changed.any():
                break  # a pass that changed nobody: every further pass would repeat it exactly
        for chunk in prange(n_chunks):
            for p in range(chunk * per_chunk, min(n, (chunk + 1) * per_chunk)):
                _sub_move(p, x, read[p, 0], read[p, 1], hold, vertices, chain_start, chain_closed, shape_of_chain,
                          shape_bbox, shape_solid, wall_start, wall_chain, wall_segment, h, x_new, v_new)


@njit(cache=True, inline="always")
def _no_closing(p, x, cur, radius, max_speed, nbr_start, nbr_items, nbr_shift, shifted, h, out):
    """One pass for agent p: of every listed pair whose velocities ``cur`` would close its free gap by more than
    the gap within the sub-step (an overlap: at all), p removes half the excess, then keeps to its top speed;
    into row p of ``out``. Returns whether p's row differs from ``cur``'s."""
    vx = cur[p, 0]
    vy = cur[p, 1]
    moved = False
    for it in range(nbr_start[p], nbr_start[p + 1]):
        q = nbr_items[it]
        ex = x[p, 0] - x[q, 0]
        ey = x[p, 1] - x[q, 1]
        if shifted:  # q's image across the seam (`sfm._contact._agent_contact`)
            ex -= nbr_shift[it, 0]
            ey -= nbr_shift[it, 1]
        d = math.sqrt(ex * ex + ey * ey)
        if d < _COINCIDENT:
            continue  # no direction: the spring separates them
        nx_ = ex / d
        ny_ = ey / d
        gap = max(d - radius[p] - radius[q], 0.0)
        excess = -((cur[p, 0] - cur[q, 0]) * nx_ + (cur[p, 1] - cur[q, 1]) * ny_) - gap / h
        if excess > 0.0:
            vx += 0.5 * excess * nx_
            vy += 0.5 * excess * ny_
            moved = True
    speed = math.sqrt(vx * vx + vy * vy)
    if speed > max_speed[p]:
        s = max_speed[p] / speed
        vx *= s
        vy *= s
        moved = True
    out[p, 0] = vx
    out[p, 1] = vy
    return moved


@njit(cache=True, inline="always")
def _sub_buffers(sub, n_sub, pos, vel, spare_x, spare_v, out_pos, out_vel):
    """Sub-step ``sub``'s ``(x, v, x_new, v_new)``: the sub-steps alternate between the spare buffers and the
    outputs so that the last one writes into ``out_pos`` and ``out_vel`` (no copies); the first reads the step's
    own ``pos`` and ``vel``."""
    x = pos if sub == 0 else (out_pos if (n_sub - sub) % 2 == 0 else spare_x)
    v = vel if sub == 0 else (out_vel if (n_sub - sub) % 2 == 0 else spare_v)
    x_new = out_pos if (n_sub - sub) % 2 == 1 else spare_x
    v_new = out_vel if (n_sub - sub) % 2 == 1 else spare_v
    return x, v, x_new, v_new


@njit(cache=True, inline="always")
def _sub_velocity(p, x, v, social, radius, max_speed, nbr_start, nbr_items, nbr_shift, shifted, vertices,
                  chain_start, chain_closed, shape_start, shape_solid, shape_bbox, shape_of_chain, wall_start,
                  wall_chain, wall_segment, k_body, kappa, h):
    """Agent p's velocity after one sub-step of the step's social forces, its contacts and its walls, at most its
    top speed."""
    fx, fy = _agent_contact(p, x, v, radius, nbr_start, nbr_items, nbr_shift, shifted, k_body, kappa, h)
    # Most agents have no wall within reach: skip the wall work.
    if wall_start[p] < wall_start[p + 1]:
        wx, wy = _wall_contact(x[p, 0], x[p, 1], v[p, 0], v[p, 1], radius[p], vertices, chain_start, chain_closed,
                               shape_start, shape_solid, shape_bbox, shape_of_chain, wall_start[p], wall_start[p + 1],
                               wall_chain, wall_segment, k_body, kappa, h)
        fx += wx
        fy += wy
    vx = v[p, 0] + (social[p, 0] + fx) * h
    vy = v[p, 1] + (social[p, 1] + fy) * h
    speed = math.sqrt(vx * vx + vy * vy)
    if speed > max_speed[p]:
        s = max_speed[p] / speed
        vx *= s
        vy *= s
    return vx, vy


@njit(cache=True, inline="always")
def _sub_move(p, x, vx, vy, hold, vertices, chain_start, chain_closed, shape_of_chain, shape_bbox, shape_solid,
              wall_start, wall_chain, wall_segment, h, x_new, v_new):
    """Agent p moved by one sub-step at velocity (vx, vy), stopped before any wall it would cross (``hold``),
    into row p of ``x_new`` and ``v_new``."""
    px = x[p, 0] + vx * h
    py = x[p, 1] + vy * h
    if hold and wall_start[p] < wall_start[p + 1]:
        px, py, vx, vy = _hold(x[p, 0], x[p, 1], px, py, vx, vy, vertices, chain_start, chain_closed, shape_of_chain,
                               shape_bbox, shape_solid, wall_start[p], wall_start[p + 1], wall_chain, wall_segment)
    x_new[p, 0] = px
    x_new[p, 1] = py
    v_new[p, 0] = vx
    v_new[p, 1] = vy


@njit(cache=True, inline="always")
def _agent_contact(p, x, v, radius, nbr_start, nbr_items, nbr_shift, shifted, k_body, kappa, h):
    fx = 0.0
    fy = 0.0
    for it in range(nbr_start[p], nbr_start[p + 1]):
        q = nbr_items[it]
        ex = x[p, 0] - x[q, 0]
        ey = x[p, 1] - x[q, 1]
        if shifted:  # q's image across the seam: the real agent, where it is now, plus whole periods
            ex -= nbr_shift[it, 0]
            ey -= nbr_shift[it, 1]
        d = math.sqrt(ex * ex + ey * ey)
        g = radius[p] + radius[q] - d
        if g <= 0.0:
            continue
        if d < _COINCIDENT:
            ex = 1.0 if p > q else -1.0
            ey = 0.0
            d = 1.0
        cx, cy = _touch(ex / d, ey / d, g, v[q, 0] - v[p, 0], v[q, 1] - v[p, 1], k_body, kappa, h)
        fx += cx
        fy += cy
    return fx, fy


@njit(cache=True, inline="always")
def _touch(nx_, ny_, g, dvx, dvy, k_body, kappa, h):
    """Body force and sliding friction of one contact: overlap ``g``, unit normal n towards this agent, and
    the other side's velocity minus this agent's (dvx, dvy). ``k g n + κ g (Δv · t) t``, t = n turned left,
    with the friction rate capped at ``_MAX_FRICTION / h``."""
    tx = -ny_
    ty = nx_
    dvt = dvx * tx + dvy * ty
    rate = min(kappa * g, _MAX_FRICTION / h)  # 1/s
    return k_body * g * nx_ + rate * dvt * tx, k_body * g * ny_ + rate * dvt * ty


@njit(cache=True, parallel=True)
def wall_lists(pos, reach, seg_chain, seg_index, seg_box, grid_origin, grid_cell, grid_nx, grid_ny, grid_start,
               grid_items, n_chunks):
    """CSR lists ``(start [N + 1], chain, segment)`` of the boundary segments whose box, widened by the agent's
    ``reach [N]``, holds each agent, in shape, chain and segment order (the order the sub-steps sum contacts
    in), from the segment grid (`sfm.Obstacles.segment_grid`, a cut-off of at least ``max(reach)``). With each
    reach at least the agent's radius plus the farthest it can walk in the step, no other segment can touch it
    or be crossed by it before the step ends, so the sub-steps scan only these (most agents: none)."""
    n = pos.shape[0]
    counts = np.zeros(n + 1, np.int64)
    per_chunk = (n + n_chunks - 1) // n_chunks
    nothing = np.empty(0, np.int64)
    for chunk in prange(n_chunks):
        for p in range(chunk * per_chunk, min(n, (chunk + 1) * per_chunk)):
            counts[p + 1] = _near_segments(pos[p, 0], pos[p, 1], reach[p], seg_chain, seg_index, seg_box, grid_origin,
                                           grid_cell, grid_nx, grid_ny, grid_start, grid_items, nothing, nothing, 0,
                                           False)
    start = np.cumsum(counts)
    chains = np.empty(start[n], np.int64)
    segments = np.empty(start[n], np.int64)
    for chunk in prange(n_chunks):
        for p in range(chunk * per_chunk, min(n, (chunk + 1) * per_chunk)):
            if start[p + 1] > start[p]:
                _near_segments(pos[p, 0], pos[p, 1], reach[p], seg_chain, seg_index, seg_box, grid_origin, grid_cell,
                               grid_nx, grid_ny, grid_start, grid_items, chains, segments, start[p], True)
    return start, chains, segments


@njit(cache=True, inline="always")
def _near_segments(px, py, reach, seg_chain, seg_index, seg_box, grid_origin, grid_cell, grid_nx, grid_ny,
                   grid_start, grid_items, chains, segments, w, write):
    """The segments within ``reach`` (by box) of (px, py): their count, and (``write``) their chain and index
    written from ``w`` on."""
    c = 0
    gx = math.floor((px - grid_origin[0]) / grid_cell)
    gy = math.floor((py - grid_origin[1]) / grid_cell)
    if not (0 <= gx < grid_nx and 0 <= gy < grid_ny):
        return c
    cell = int(gy) * grid_nx + int(gx)
    for item in range(grid_start[cell], grid_start[cell + 1]):
        g = grid_items[item]
        if (seg_box[g, 0] - reach > px or px > seg_box[g, 2] + reach or seg_box[g, 1] - reach > py
                or py > seg_box[g, 3] + reach):
            continue
        if write:
            chains[w + c] = seg_chain[g]
            segments[w + c] = seg_index[g]
        c += 1
    return c


# Inlined, as `_hold`: called from the sub-steps' loop with their dozen array arguments, the two cost more than
# their arithmetic (the sub-steps of a rollout step of 2 000 agents among 84 segments ran 1.9x slower).
@njit(cache=True, inline="always")
def _wall_contact(px, py, vx, vy, r, vertices, chain_start, chain_closed, shape_start, shape_solid, shape_bbox,
                  shape_of_chain, w0, w1, wall_chain, wall_segment, k_body, kappa, h):
    fx = 0.0
    fy = 0.0
    r2 = r * r
    shape = -1
    skip = False
    for it in range(w0, w1):
        ch = wall_chain[it]
        sg = wall_segment[it]
        if shape_of_chain[ch] != shape:
            s = shape_of_chain[ch]
            shape = s
            ox = max(shape_bbox[s, 0] - px, 0.0, px - shape_bbox[s, 2])
            oy = max(shape_bbox[s, 1] - py, 0.0, py - shape_bbox[s, 3])
            # Inside a solid (placed there): its obstacle force pushes out; a body would push in.
            skip = ox * ox + oy * oy >= r2 or (shape_solid[s] and ox == 0.0 and oy == 0.0 and _inside(
                px, py, vertices, chain_start, chain_closed, shape_start[s], shape_start[s + 1]))
        if skip:
            continue
        nseg = _n_segments(chain_start, chain_closed, ch)
        closed = chain_closed[ch]
        ax, ay, bx, by = _segment(vertices, chain_start, chain_closed, ch, sg)
        if min(ax, bx) - r > px or px > max(ax, bx) + r or min(ay, by) - r > py or py > max(ay, by) + r:
            continue  # farther than r from the segment's box: no contact from it
        u = _param(px, py, ax, ay, bx, by)
        if u <= 0.0:
            # The vertex a: one contact, from the first segment whose nearest point it is.
            if closed or sg > 0:
                prev = (sg - 1) % nseg
                cx, cy, dx, dy = _segment(vertices, chain_start, chain_closed, ch, prev)
                if _param(px, py, cx, cy, dx, dy) < 1.0:
                    continue  # the previous segment's own minimum, or no minimum here
            qx, qy = ax, ay
        elif u >= 1.0:
            if closed or sg < nseg - 1:
                continue  # vertex b is the next segment's vertex a
            qx, qy = bx, by
        else:
            qx = ax + u * (bx - ax)
            qy = ay + u * (by - ay)
        ex = px - qx
        ey = py - qy
        d2 = ex * ex + ey * ey
        if d2 >= r2:
            continue
        d = math.sqrt(d2)
        if d < _COINCIDENT:  # on the boundary: the segment's normal, to the left of a -> b
            ln = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
            ex = -(by - ay) / ln
            ey = (bx - ax) / ln
            d = 1.0
            g = r
        else:
            g = r - d
        cx, cy = _touch(ex / d, ey / d, g, -vx, -vy, k_body, kappa, h)  # the wall stands still
        fx += cx
        fy += cy
    return fx, fy


@njit(cache=True, inline="always")
def _hold(x0, y0, x1, y1, vx, vy, vertices, chain_start, chain_closed, shape_of_chain, shape_bbox, shape_solid,
          w0, w1, wall_chain, wall_segment):
    """The end of a sub-step's move ``(x0, y0) -> (x1, y1)`` that crosses none of the agent's listed boundary
    segments (`wall_lists`) into an obstacle, and the velocity without its component into the first segment
    crossed. A move out of a solid shape is let through: an agent inside one (a tracker's error, a spawn in
    the wrong place) leaves it under the obstacle force instead of staying in for good. Polygons are
    oriented (exterior counter-clockwise, holes clockwise: `sfm.Obstacles.from_geometries`), so the solid
    lies to the left of every segment of a solid shape's rings."""
    mx0 = min(x0, x1)
    mx1 = max(x0, x1)
    my0 = min(y0, y1)
    my1 = max(y0, y1)
    ddx = x1 - x0
    ddy = y1 - y0
    best = 2.0
    bnx = 0.0
    bny = 0.0
    for it in range(w0, w1):
        ch = wall_chain[it]
        s = shape_of_chain[ch]
        if shape_bbox[s, 0] > mx1 or shape_bbox[s, 2] < mx0 or shape_bbox[s, 1] > my1 or shape_bbox[s, 3] < my0:
            continue
        ax, ay, bx, by = _segment(vertices, chain_start, chain_closed, ch, wall_segment[it])
        if max(ax, bx) < mx0 or min(ax, bx) > mx1 or max(ay, by) < my0 or min(ay, by) > my1:
            continue  # the move's box and the segment's do not meet: no crossing
        ex = bx - ax
        ey = by - ay
        side0 = ex * (y0 - ay) - ey * (x0 - ax)
        side1 = ex * (y1 - ay) - ey * (x1 - ax)
        if side0 == 0.0 or (side0 > 0.0) == (side1 > 0.0) and side1 != 0.0:
            continue  # starts on the line, or ends strictly on the side it started
        if shape_solid[s] and side0 > 0.0:
            continue  # from the solid side out: leaving an obstacle is never blocked
        # Where the move meets the segment's line, and whether that point is on the segment.
        t = side0 / (side0 - side1)
        cx = x0 + t * ddx
        cy = y0 + t * ddy
        w = ((cx - ax) * ex + (cy - ay) * ey) / (ex * ex + ey * ey)
        if w < 0.0 or w > 1.0 or t >= best:
            continue
        best = t
        ln = math.sqrt(ex * ex + ey * ey)
        sgn = 1.0 if side0 > 0.0 else -1.0
        bnx = -ey / ln * sgn  # unit normal pointing to the side the agent came from
        bny = ex / ln * sgn
    if best > 1.0:
        return x1, y1, vx, vy
    length = math.sqrt(ddx * ddx + ddy * ddy)
    t = max(best - _BACK_OFF / length, 0.0)
    into = vx * bnx + vy * bny
    if into < 0.0:
        vx -= into * bnx
        vy -= into * bny
    return x0 + t * ddx, y0 + t * ddy, vx, vy


@functools.cache
def _no_obstacles():
    """One empty `sfm.Obstacles` for every step without obstacles (building one costs more than the step of a
    few agents)."""
    from sfm.geometry import Obstacles

    return Obstacles.empty()


def contact_step(state, social: np.ndarray, dt: float, obstacles, params, near: NearField):
    """`sfm.step`'s crowd path: the state after ``dt`` under the social forces ``social [N, 2]`` (fixed over
    the step) plus contact, in sub-steps of at most ``params.contact_dt``, with walls that hold if asked;
    ``near`` is the step's `near_field`."""
    n = len(state)
    n_sub = max(1, int(math.ceil(dt / params.contact_dt - 1e-9)))
    h = dt / n_sub
    max_speed = params.max_speed_factor * state.desired_speed
    radius = np.ascontiguousarray(state.radius, dtype=np.float64)
    obst = obstacles if obstacles is not None else _no_obstacles()
    positions = np.ascontiguousarray(state.positions)
    if obst.n_shapes > 0 and n > 0:
        # Segments within reach of the whole step: a contact (r_max) after the farthest walk (v_max dt),
        # rounded up to whole 5 cm: a longer reach only lists segments that then do nothing, and the grids
        # cached per reach stay few when the fastest agent leaves or arrives.
        r_max = float(radius.max())
        v_max = float(max_speed.max())
        reach = _WALL_REACH_STEP * math.ceil((r_max + v_max * dt + 1e-6) / _WALL_REACH_STEP)
        each = np.minimum(radius + max_speed * dt + 1e-6, reach)  # every agent's own: the slow need fewer
        walls = serial(wall_lists)(positions, each, *obst.segments, *obst.segment_grid(reach).kernel_args(),
                                   chunks(n))
    else:
        walls = (np.zeros(n + 1, np.int64), np.empty(0, np.int64), np.empty(0, np.int64))
    out_pos = np.empty((n, 2))
    out_vel = np.empty((n, 2))
    if n:
        shifted = near.contact_shift is not None
        shift = near.contact_shift if shifted else np.zeros((0, 2))
        kernel = hard_substeps if params.hard_bodies and params.bodies else contact_substeps
        serial(kernel)(positions, np.ascontiguousarray(state.velocities), np.ascontiguousarray(social), radius,
                       np.ascontiguousarray(max_speed), near.contact_start, near.contact_items, shift, shifted,
                       *obst.kernel_args(), obst.shape_of_chain, *walls, params.body_stiffness,
                       params.body_friction, h, n_sub, params.walls_hold, chunks(n), out_pos, out_vel)
    return state.evolved(positions=out_pos, velocities=out_vel, time=state.time + dt)


class NearField(NamedTuple):
    """What `near_field` finds around every agent at the start of a step (a named tuple: made every step, and a
    frozen dataclass costs several times more to make).

    Attributes:
        speed_cap: ``[N]`` m/s, the speed-headway cap (``inf``: no limit), or None when the headway rule is off.
        contact_start: ``[N + 1]`` CSR offsets of the contact lists (pairs that can touch within the step).
        contact_items: their neighbours, original rows.
        contact_shift: ``[items, 2]`` m, the shift of each neighbour's image across a periodic seam (zero for
            a neighbour on this side), or None in a world without seams.
    """

    speed_cap: np.ndarray | None
    contact_start: np.ndarray
    contact_items: np.ndarray
    contact_shift: np.ndarray | None = None


def near_field(state, params, dt: float, images: tuple[np.ndarray, np.ndarray] | None = None) -> NearField:
    """The crowd step's short-range neighbours, from one grid and one scan (`near_scan`).

    * Headway (``params.headway_time > 0``): each agent's cap ``max(0, (s − headway_gap) / headway_time)``
      (the speed-headway relation of Seyfried et al. 2005, d = a + T v), s the free distance ahead in its lane
      along the direction to its goal. Nobody farther ahead than ``headway_gap + headway_time v_max`` can slow
      anybody down (the cap there is above every top speed).
    * Contact (bodies: ``params.body_stiffness`` or ``body_friction`` set): the pairs closer than
      ``r_p + r_q + (v_p + v_q) dt``, v each agent's top speed (``max_speed_factor`` times its desired speed).
      No other pair can touch before the step ends, so the sub-steps only read these lists. Walls that hold
      without bodies need none (a pair's contact force is then zero).
    * ``images`` ``(source, shift)`` (`sfm.periodic.Periodic.images`, for at least `near_window`): the scan
      also sees those copies of the agents across a periodic seam; a contact with one lists its source agent
      and the shift (`NearField.contact_shift`).
    """
    n = len(state)
    lanes = params.headway_time > 0.0
    bodies = params.bodies  # walls alone need no pair lists
    if n < 2 or not (lanes or bodies):
        return NearField(None, np.zeros(n + 1, np.int64), np.empty(0, np.int64))
    touch_each, window, lane_cutoff = _reaches(state, params, dt)
    positions, goals, radius, worlds = state.positions, state.goals, state.radius, state.worlds
    if images is not None and len(images[0]):
        from sfm.periodic import with_images

        source, shift = images
        positions, goals = with_images(source, positions, shift), with_images(source, goals, shift)
        radius, touch_each = with_images(source, radius), with_images(source, touch_each)
        worlds = None if worlds is None else with_images(source, worlds)
    m = len(positions)
    # Short range: cells of the window's size; a few agents a world are cheaper to scan whole. The result is
    # the same either way: the contact lists come out sorted and the lane's nearest is a minimum.
    worlds = compact_worlds(worlds)
    if largest_world(worlds, m) <= _NEAR_ALL_PAIRS:
        grid = CellGrid.all_pairs(m, worlds)
    else:
        grid = CellGrid.build(positions, window, cell=window, worlds=worlds)
    pos_s, dir_s, radius_s, touch_s = serial(_lane_inputs)(positions, goals, radius, touch_each, grid.order,
                                                           chunks(m))
    ahead = np.empty(m)
    yielding = lanes and params.yield_time > 0.0
    start, items = serial(near_scan)(pos_s, dir_s, radius_s, touch_s, *grid.kernel_args(), lane_cutoff,
                                     lanes, math.cos(params.yield_cone) ** 2, params.headway_gap,
                                     params.headway_time / params.yield_time if yielding else 0.0, chunks(m),
                                     ahead)
    cap = _speed_caps(ahead, n, params.headway_gap, params.headway_time) if lanes else None
    if m == n:
        return NearField(cap, start, items)
    # The real agents' rows come first: their lists, with each image replaced by its source and its shift.
    items = items[:start[n]]
    is_image = items >= n
    shift_of = np.zeros((len(items), 2))
    shift_of[is_image] = shift[items[is_image] - n]
    items = np.where(is_image, source[np.where(is_image, items - n, 0)], items)
    return NearField(cap, np.ascontiguousarray(start[:n + 1]), items, shift_of)


@njit(cache=True)
def _speed_caps(ahead, n, gap, headway_time):
    """``[n]`` the headway caps ``max(0, s - gap) / T`` of the first ``n`` free distances ``ahead``."""
    cap = np.empty(n)
    for p in range(n):
        cap[p] = max(ahead[p] - gap, 0.0) / headway_time
    return cap


def _reaches(state, params, dt: float) -> tuple[np.ndarray, float, float]:
    """``(touch_each [N], window, lane_cutoff)`` of a state of at least two agents, from one pass over it.

    * ``touch_each``: each agent's contact reach, its radius plus the farthest it can walk in the step (the
      sub-steps cap its speed at max_speed_factor times its desired speed), so that a pair is listed only if
      it can touch before the step ends: the lists of a crowd with a few fast walkers are those of its own
      speeds, not of the fastest one's. Zero without bodies.
    * ``lane_cutoff``: m, how far ahead the headway lane reaches: beyond ``headway_gap + headway_time v_max``
      the cap is above every top speed (0 without lanes).
    * ``window``: m, how far apart two agents `near_field` relates can be: twice the largest contact reach,
      or a lane's corner ``hypot(lane cut-off, 2 r_max)`` (a lane reaches ``r_p + r_q <= 2 r_max`` to each
      side: the grid must hold every agent within it, else the cell layout would decide whether a neighbour
      at a lane's corner counts), or the yielding reach.
    """
    bodies = params.bodies
    touch_each, touch_max, r_max, speed_max = _reach_pass(state.radius, state.desired_speed,
                                                          params.max_speed_factor, dt, bodies)
    touch = 2.0 * touch_max
    if params.headway_time <= 0.0:
        return touch_each, touch, 0.0
    v_max = params.max_speed_factor * speed_max
    lane_cutoff = params.headway_gap + params.headway_time * v_max + 1e-6
    r2 = 2.0 * r_max
    window = max(touch, math.hypot(lane_cutoff, r2))
    if params.yield_time > 0.0:
        # Beyond a gap of yield_time v_max the yielding cap is above every top speed; the lane cut-off's 1e-6
        # reaches yield_time / headway_time as far in gaps (`near_scan` compares gap_h + (T / T_y) g with it).
        slack = 1e-6 * max(1.0, params.yield_time / params.headway_time)
        window = max(window, r2 + params.yield_time * params.max_speed_factor * speed_max + slack)
    return touch_each, window, lane_cutoff


@njit(cache=True)
def _reach_pass(radius, desired, max_speed_factor, dt, bodies):
    """`_reaches`' arrays in one pass: ``(touch_each, its largest, the largest radius, the largest desired
    speed)`` for N >= 1 agents (one pass instead of five NumPy calls, a third of a small step's glue)."""
    n = radius.shape[0]
    touch = np.zeros(n)
    r_max = radius[0]
    speed_max = desired[0]
    for p in range(n):
        if bodies:
            touch[p] = radius[p] + max_speed_factor * desired[p] * dt + 0.5e-6
        r_max = max(r_max, radius[p])
        speed_max = max(speed_max, desired[p])
    touch_max = touch[0]
    for p in range(n):
        touch_max = max(touch_max, touch[p])
    return touch, touch_max, r_max, speed_max


def near_window(state, params, dt: float) -> float:
    """How far apart, m, two agents `near_field` relates can be (`_reaches`); 0 for fewer than two agents."""
    if len(state) < 2:
        return 0.0
    return _reaches(state, params, dt)[1]


@njit(cache=True, parallel=True)
def _lane_inputs(pos, goals, radius, touch, order, n_chunks):
    """Positions, unit directions to the goals (zero on the goal), radii and contact reaches, in the grid's
    sorted order."""
    n = pos.shape[0]
    pos_s = np.empty((n, 2))
    dir_s = np.empty((n, 2))
    radius_s = np.empty(n)
    touch_s = np.empty(n)
    per_chunk = (n + n_chunks - 1) // n_chunks
    for chunk in prange(n_chunks):
        for i in range(chunk * per_chunk, min(n, (chunk + 1) * per_chunk)):
            p = order[i]
            tx = goals[p, 0] - pos[p, 0]
            ty = goals[p, 1] - pos[p, 1]
            dist = math.hypot(tx, ty)
            scale = max(dist, 1e-9)
            far = dist > 1e-9
            pos_s[i, 0] = pos[p, 0]
            pos_s[i, 1] = pos[p, 1]
            dir_s[i, 0] = tx / scale if far else 0.0
            dir_s[i, 1] = ty / scale if far else 0.0
            radius_s[i] = radius[p]
            touch_s[i] = touch[p]
    return pos_s, dir_s, radius_s, touch_s
