"""Bodies that do not squeeze (`Params.hard_bodies`, on in the crowd preset): the contact sub-steps of
`sfm._contact` with a speculative contact after each sub-step's velocity update. Private: `sfm._contact.
contact_step` calls `hard_substeps` instead of `contact_substeps` when the parameters ask for it.

Why: the spring of Helbing, Farkas & Vicsek (2000) lets a body press into another until the spring's force
balances the social forces behind it. Where nobody is crushed that is still 2-4 cm of overlap between two 0.2 m
bodies (a walker stopping behind a standing person in a corridor too narrow to pass: 0.380 m between centres;
passers-by in a counter-flow: 0.361 m). Speculative contact (as in game physics engines) removes, before the
move, the part of a pair's approach that would close more than its free gap within the sub-step:

* For every listed pair (p, q), with n the unit vector from q to p and the free gap ``gap = max(d − r_p − r_q,
  0)``, the closing speed ``c = −(v_p − v_q) · n`` may be at most ``gap / h``: the pair may just touch by the
  sub-step's end, an overlapping pair may not close at all (the spring still pushes it apart).
* Each of the two bodies removes half of the excess ``c − gap / h`` along n: the momentum-conserving share of
  two equal bodies, so that a walker bumping a waiting person does not shove it away at the closing speed.
* A velocity that would go beyond the agent's top speed is scaled back to it after each pass. A waiting person
  (top speed 0) then takes none of the excess, and the walker removes the rest in the next pass.
* ``HARD_PASSES`` Jacobi passes per sub-step, each reading the previous pass's velocities of everyone: one pass
  left counter-flow pairs 1-2 cm inside 0.4 m (a body's correction against one neighbour opens another), three
  keep 0.399 m (docs/verification.md, "Bodies").

Every agent writes only its own rows: results do not depend on the number of threads. A separate kernel from
`contact_substeps`, not a branch in it: the branch (and its extra buffers) made the spring's kernel, which the
predictor's rollout runs, about twice as slow (2026-12-25).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from sfm._contact import _COINCIDENT, sub_move, sub_velocity

HARD_PASSES = 3  # passes per sub-step (one pass: counter-flow pairs 1-2 cm inside 0.4 m; three: 0.399 m)


@njit(cache=True, parallel=True)
def hard_substeps(pos, vel, social, radius, max_speed, nbr_start, nbr_items, nbr_shift, shifted, vertices,
                  chain_start, chain_closed, shape_start, shape_solid, shape_bbox, shape_of_chain, wall_start,
                  wall_chain, wall_segment, k_body, kappa, h, n_sub, hold, n_chunks, out_pos, out_vel):
    """`sfm._contact.contact_substeps` (the same arguments, in the same order) with the speculative contact of
    this module between each sub-step's velocity update and its move."""
    n = pos.shape[0]
    # Sub-steps alternate between two buffers as in `contact_substeps`; the passes between two more.
    spare_x = np.empty_like(pos)
    spare_v = np.empty_like(vel)
    first = np.empty_like(vel)
    second = np.empty_like(vel)
    changed = np.zeros(n_chunks, np.bool_)
    per_chunk = (n + n_chunks - 1) // n_chunks
    for sub in range(n_sub):
        x = pos if sub == 0 else (out_pos if (n_sub - sub) % 2 == 0 else spare_x)
        v = vel if sub == 0 else (out_vel if (n_sub - sub) % 2 == 0 else spare_v)
        x_new = out_pos if (n_sub - sub) % 2 == 1 else spare_x
        v_new = out_vel if (n_sub - sub) % 2 == 1 else spare_v
        for chunk in prange(n_chunks):
            for p in range(chunk * per_chunk, min(n, (chunk + 1) * per_chunk)):
                vx, vy = sub_velocity(p, x, v, social, radius, max_speed, nbr_start, nbr_items, nbr_shift, shifted,
                                      vertices, chain_start, chain_closed, shape_start, shape_solid, shape_bbox,
                                      shape_of_chain, wall_start, wall_chain, wall_segment, k_body, kappa, h)
                first[p, 0] = vx
                first[p, 1] = vy
        read = first
        write = second
        for _ in range(HARD_PASSES):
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
                sub_move(p, x, read[p, 0], read[p, 1], hold, vertices, chain_start, chain_closed, shape_of_chain,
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
