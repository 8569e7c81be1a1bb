"""The environments' per-step arithmetic over ``[B, R, ...]`` tables, compiled: each is one pass where NumPy
took a dozen calls on arrays of a few elements (a 1 × 5 environment's step was mostly those calls' overhead,
not arithmetic; docs/envs.md "Speed"). The results equal the NumPy expressions they replace bit for bit (the
same operations in the same order; tests/envs/test_kernels.py)."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def closest_gaps(start_h, end_h, start_r, end_r, padded, present, human_radius, robot_radius):
    """``[B, R]`` each robot's smallest gap to a human of its world over the step's straight motions: the
    closest point of the two segments' relative motion, minus both radii; inf in a world without humans.

    Args:
        start_h, end_h: ``[H, 2]`` the humans at the step's start and end.
        start_r, end_r: ``[B, R, 2]`` the robots.
        padded, present: ``[B, H_max]`` each world's humans as rows of the human arrays
            (`learned.envs.crowd.Crowds.padded`), and which slots hold one.
        human_radius: ``[H]`` m; robot_radius: m.
    """
    B, R = start_r.shape[0], start_r.shape[1]
    out = np.full((B, R), np.inf)
    for b in range(B):
        for r in range(R):
            best = np.inf
            for j in range(padded.shape[1]):
                if not present[b, j]:
                    continue
                h = padded[b, j]
                p0x = start_h[h, 0] - start_r[b, r, 0]
                p0y = start_h[h, 1] - start_r[b, r, 1]
                dx = (end_h[h, 0] - end_r[b, r, 0]) - p0x
                dy = (end_h[h, 1] - end_r[b, r, 1]) - p0y
                t = -(p0x * dx + p0y * dy) / max(dx * dx + dy * dy, 1e-12)
                t = min(max(t, 0.0), 1.0)
                gap = math.hypot(p0x + t * dx, p0y + t * dy) - human_radius[h] - robot_radius
                best = min(best, gap)
            out[b, r] = best
    return out


@njit(cache=True)
def nearest_table(human_pos, human_vel, human_radius, padded, present, robot_pos, robot_vel, robot_radius, K):
    """``(humans [B, R, K, 7], mask [B, R, K], slots [B, R, K])`` (float32, float32, int64): for each robot the
    K nearest others of its
    world by centre distance (its world's humans, then its world's other robots; ties by that order), nearest
    first, as rows ``dx, dy, dvx, dvy, radius, gap, is_robot`` relative to the robot (`learned.envs.episodes`
    documents them); zero rows and mask 0 beyond the others there are. ``slots``: who each row is, the
    human's slot in ``padded`` (``H_max`` + the robot's index for a robot), -1 for an empty row."""
    B, R = robot_pos.shape[0], robot_pos.shape[1]
    H = padded.shape[1]
    M = H + R
    k = min(K, M)
    humans = np.zeros((B, R, K, 7), np.float32)  # computed in float64, stored rounded as NumPy's astype rounds
    mask = np.zeros((B, R, K), np.float32)
    slots = np.full((B, R, K), -1, np.int64)
    dist = np.empty(M)
    for b in range(B):
        for r in range(R):
            px, py = robot_pos[b, r, 0], robot_pos[b, r, 1]
            for j in range(M):
                if j < H:
                    ok = present[b, j]
                    h = padded[b, j]
                    ox, oy = human_pos[h, 0], human_pos[h, 1]
                else:
                    ok = j - H != r  # not itself
                    ox, oy = robot_pos[b, j - H, 0], robot_pos[b, j - H, 1]
                dist[j] = math.hypot(ox - px, oy - py) if ok else np.inf
            near = np.argsort(dist, kind="mergesort")  # stable: ties keep humans first, in slot order
            for i in range(k):
                j = near[i]
                if dist[j] == np.inf:
                    break  # the rest are nobody
                if j < H:
                    h = padded[b, j]
                    ox, oy = human_pos[h, 0], human_pos[h, 1]
                    vx, vy = human_vel[h, 0], human_vel[h, 1]
                    rad, robot = human_radius[h], 0.0
                else:
                    o = j - H
                    ox, oy = robot_pos[b, o, 0], robot_pos[b, o, 1]
                    vx, vy = robot_vel[b, o, 0], robot_vel[b, o, 1]
                    rad, robot = robot_radius, 1.0
                row = humans[b, r, i]
                row[0] = ox - px
                row[1] = oy - py
                row[2] = vx - robot_vel[b, r, 0]
                row[3] = vy - robot_vel[b, r, 1]
                row[4] = rad
                row[5] = dist[j] - rad - robot_radius
                row[6] = robot
                mask[b, r, i] = 1.0
                slots[b, r, i] = j
    return humans, mask, slots


@njit(cache=True)
def robot_rows(robot_goal, robot_pos, robot_vel, cos_h, sin_h, radius, speed):
    """``[B, R, 8]`` float32: each robot's observation row, goal dx, dy; vx, vy; cos, sin of the heading
    (``cos_h``, ``sin_h`` ``[B, R]``); radius; preferred speed."""
    B, R = robot_pos.shape[0], robot_pos.shape[1]
    out = np.empty((B, R, 8), np.float32)
    for b in range(B):
        for r in range(R):
            row = out[b, r]
            row[0] = robot_goal[b, r, 0] - robot_pos[b, r, 0]
            row[1] = robot_goal[b, r, 1] - robot_pos[b, r, 1]
            row[2] = robot_vel[b, r, 0]
            row[3] = robot_vel[b, r, 1]
            row[4] = cos_h[b, r]
            row[5] = sin_h[b, r]
            row[6] = radius
            row[7] = speed
    return out


@njit(cache=True)
def arrived(robot_pos, robot_goal, radius):
    """``[B, R]`` whether each robot's centre is within ``radius`` of its goal."""
    B, R = robot_pos.shape[0], robot_pos.shape[1]
    out = np.empty((B, R), np.bool_)
    for b in range(B):
        for r in range(R):
            out[b, r] = math.hypot(robot_pos[b, r, 0] - robot_goal[b, r, 0],
                                   robot_pos[b, r, 1] - robot_goal[b, r, 1]) < radius
    return out


@njit(cache=True)
def settle(active, v, step_closest, hit_human, hit_wall, hit_robot, step_reached, steps, path_length,
           min_distance, intrusions, hit, outcome, time_to_goal, dt, limit, discomfort, discomfort_factor, success,
           collision, timeout, progress, before, robot_goal, robot_pos):
    """One step's rewards and episode bookkeeping (`learned.envs.episodes.Episodes.step` documents the rules):
    returns ``(reward [B, R], terminated [B, R], timed_out [B])`` and updates in place ``active``, ``steps``,
    ``path_length``, ``min_distance``, ``intrusions``, ``hit`` ``[B, R, 3]``, ``outcome`` and
    ``time_to_goal``. ``v``: the robots' velocities of the step (zero for the inactive); ``step_*``: what
    `learned.envs.crowd.Crowds.step` found; ``before``: each robot's distance to its goal before the step
    (read only with a ``progress`` reward)."""
    B, R = active.shape
    reward = np.zeros((B, R))
    terminated = np.zeros((B, R), np.bool_)
    timed_out = np.zeros(B, np.bool_)
    for b in range(B):
        steps[b] += 1
        time = steps[b] * dt
        timed_out[b] = time >= limit - 1e-9
        for r in range(R):
            on = active[b, r]
            if on:
                path_length[b, r] += math.hypot(v[b, r, 0], v[b, r, 1]) * dt
            closest = step_closest[b, r] if on else np.inf
            min_distance[b, r] = min(min_distance[b, r], closest)
            if on and closest < discomfort:
                intrusions[b, r] += 1
            collided = on and (hit_human[b, r] or hit_wall[b, r] or hit_robot[b, r])
            reached = on and step_reached[b, r] and not collided
            still = on and not collided and not reached
            rew = (closest - discomfort) * discomfort_factor * dt if closest < discomfort else 0.0
            if reached:
                rew = success
            elif collided:
                rew = collision
            if still and timed_out[b]:
                rew = timeout
            if progress != 0.0:  # on every step, the last one included
                after = math.hypot(robot_goal[b, r, 0] - robot_pos[b, r, 0], robot_goal[b, r, 1] - robot_pos[b, r, 1])
                rew = rew + progress * (before[b, r] - after)
            reward[b, r] = rew if on else 0.0
            if collided:
                hit[b, r, 0] |= hit_human[b, r]
                hit[b, r, 1] |= hit_wall[b, r]
                hit[b, r, 2] |= hit_robot[b, r]
                outcome[b, r] = 2
            if reached:
                outcome[b, r] = 1
                time_to_goal[b, r] = time
            if still and timed_out[b]:
                outcome[b, r] = 3
            terminated[b, r] = collided or reached
            active[b, r] = on and not terminated[b, r] and not timed_out[b]
    return reward, terminated, timed_out


@njit(cache=True)
def engine_inputs(human_pos, human_vel, human_goal, human_speed, robot_pos, robot_velocity, dt):
    """``(positions, velocities, goals, desired_speed, moved [B, R, 2])`` of one engine step with the robots
    in it: the humans' rows, then every robot's (world after world), a robot's goal being where its velocity
    ``[B, R, 2]`` takes it in ``dt`` and its desired speed that velocity's (at least 1e-9 m/s)."""
    H = human_pos.shape[0]
    B, R = robot_pos.shape[0], robot_pos.shape[1]
    n = H + B * R
    positions, velocities, goals = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    speed = np.empty(n)
    moved = np.empty((B, R, 2))
    positions[:H] = human_pos
    velocities[:H] = human_vel
    goals[:H] = human_goal
    speed[:H] = human_speed
    i = H
    for b in range(B):
        for r in range(R):
            vx, vy = robot_velocity[b, r, 0], robot_velocity[b, r, 1]
            moved[b, r, 0] = robot_pos[b, r, 0] + vx * dt
            moved[b, r, 1] = robot_pos[b, r, 1] + vy * dt
            positions[i, 0], positions[i, 1] = robot_pos[b, r, 0], robot_pos[b, r, 1]
            velocities[i, 0], velocities[i, 1] = vx, vy
            goals[i, 0], goals[i, 1] = moved[b, r, 0], moved[b, r, 1]
            speed[i] = max(math.hypot(vx, vy), 1e-9)
            i += 1
    return positions, velocities, goals, speed, moved
