"""The environments' compiled per-step helpers (`learned.envs._kernels`) equal, bit for bit, the NumPy
expressions they replaced (written out here as the references), on random tables with empty slots, several
worlds and several robots; and `Episodes.info` equals `Episodes.infos` read at one robot."""
import math
import warnings

import numpy as np
import pytest

from learned.envs import _kernels as K
from learned.envs.episodes import EnvConfig, Episodes, Reward


def _tables(seed, B=4, R=3, H_max=6):
    rng = np.random.default_rng(seed)
    counts = rng.integers(0, H_max + 1, B)
    counts[0] = H_max
    counts[1] = 0  # a world without humans
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(H_max)
    present = slot[None] < counts[:, None]
    padded = np.where(present, first[:, None] + slot[None], 0)
    H = int(counts.sum())
    return dict(
        rng=rng, B=B, R=R, present=present, padded=padded,
        start_h=rng.uniform(-3, 3, (H, 2)), end_h=rng.uniform(-3, 3, (H, 2)),
        start_r=rng.uniform(-3, 3, (B, R, 2)), end_r=rng.uniform(-3, 3, (B, R, 2)),
        human_vel=rng.uniform(-1, 1, (H, 2)), robot_vel=rng.uniform(-1, 1, (B, R, 2)),
        human_radius=rng.uniform(0.2, 0.35, H))


def _closest_numpy(t, robot_radius):
    """`Crowds._closest` as it was written in NumPy."""
    rows = t["padded"]
    p0 = t["start_h"][rows][:, None] - t["start_r"][:, :, None]
    p1 = t["end_h"][rows][:, None] - t["end_r"][:, :, None]
    d = p1 - p0
    s = np.clip(-(p0 * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-12), 0.0, 1.0)
    gap = np.hypot(*(p0 + s[..., None] * d).transpose(3, 0, 1, 2)) - t["human_radius"][rows][:, None] - robot_radius
    return np.where(t["present"][:, None], gap, np.inf).min(-1)


@pytest.mark.parametrize("seed", range(5))
def test_closest_gaps_equal_the_numpy_expression(seed):
    t = _tables(seed)
    got = K.closest_gaps(t["start_h"], t["end_h"], t["start_r"], t["end_r"], t["padded"], t["present"],
                         t["human_radius"], 0.3)
    ref = _closest_numpy(t, 0.3)
    assert np.array_equal(got, ref)
    assert np.all(np.isinf(got[1])) and np.all(np.isfinite(got[0]))


def _nearest_numpy(t, robot_radius, K_rows):
    """`Episodes.observe`'s table as it was written in NumPy."""
    B, R = t["B"], t["R"]
    rows, pos, vel = t["padded"], t["end_r"], t["robot_vel"]
    o_pos = np.concatenate([t["end_h"][rows], pos], 1)
    o_vel = np.concatenate([t["human_vel"][rows], vel], 1)
    o_rad = np.concatenate([t["human_radius"][rows], np.full((B, R), robot_radius)], 1)
    o_robot = np.concatenate([np.zeros(rows.shape), np.ones((B, R))], 1)
    present = np.concatenate([t["present"], np.ones((B, R), bool)], 1)
    rel = o_pos[:, None] - pos[:, :, None]
    dist = np.hypot(rel[..., 0], rel[..., 1])
    mine = np.broadcast_to(present[:, None], dist.shape).copy()
    H = rows.shape[1]
    mine[:, np.arange(R), H + np.arange(R)] = False
    dist = np.where(mine, dist, np.inf)
    k = min(K_rows, dist.shape[-1])
    near = np.argsort(dist, axis=-1, kind="stable")[..., :k]
    b, r = np.arange(B)[:, None, None], np.arange(R)[None, :, None]
    valid = mine[b, r, near]
    n_rad = o_rad[b, near]
    table = np.concatenate([rel[b, r, near], o_vel[b, near] - vel[:, :, None], n_rad[..., None],
                            (dist[b, r, near] - n_rad - robot_radius)[..., None], o_robot[b, near][..., None]], -1)
    humans = np.zeros((B, R, K_rows, 7))
    humans[:, :, :k] = np.where(valid[..., None], table, 0.0)
    mask = np.zeros((B, R, K_rows))
    mask[:, :, :k] = valid
    slots = np.full((B, R, K_rows), -1)
    slots[:, :, :k] = np.where(valid, near, -1)
    return humans, mask, slots


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("K_rows", [1, 4, 20])
def test_nearest_table_equals_the_numpy_expression(seed, K_rows):
    t = _tables(seed)
    got = K.nearest_table(t["end_h"], t["human_vel"], t["human_radius"], t["padded"], t["present"], t["end_r"],
                          t["robot_vel"], 0.3, K_rows)
    humans, mask, slots = _nearest_numpy(t, 0.3, K_rows)
    for g, r in zip(got, (humans.astype(np.float32), mask.astype(np.float32), slots)):  # the observation's dtypes
        assert g.dtype == r.dtype and np.array_equal(g, r)


def test_robot_rows_and_arrivals_equal_the_numpy_expressions():
    t = _tables(9)
    heading = t["rng"].uniform(-np.pi, np.pi, (t["B"], t["R"]))
    goal = t["start_r"] + t["rng"].normal(0, 0.3, t["start_r"].shape)
    got = K.robot_rows(goal, t["end_r"], t["robot_vel"], np.cos(heading), np.sin(heading), 0.3, 1.0)
    ref = np.concatenate([goal - t["end_r"], t["robot_vel"], np.cos(heading)[..., None], np.sin(heading)[..., None],
                          np.full(heading.shape + (1,), 0.3), np.full(heading.shape + (1,), 1.0)], -1)
    assert got.dtype == np.float32 and np.array_equal(got, ref.astype(np.float32))
    near = K.arrived(t["start_r"], goal, 0.3)
    assert np.array_equal(near, np.hypot(*(t["start_r"] - goal).transpose(2, 0, 1)) < 0.3) and 0 < near.sum() < near.size


def test_engine_inputs_equal_the_concatenation():
    t = _tables(7)
    goals, speed = t["rng"].uniform(-5, 5, t["end_h"].shape), t["rng"].uniform(0.5, 1.5, len(t["end_h"]))
    v = t["robot_vel"]
    v[0, 0] = 0.0  # a standing robot: desired speed 1e-9
    got = K.engine_inputs(t["start_h"], t["human_vel"], goals, speed, t["start_r"], v, 0.25)
    moved = t["start_r"] + v * 0.25
    flat = v.reshape(-1, 2)
    ref = (np.concatenate([t["start_h"], t["start_r"].reshape(-1, 2)]), np.concatenate([t["human_vel"], flat]),
           np.concatenate([goals, moved.reshape(-1, 2)]),
           np.concatenate([speed, np.maximum(np.hypot(*flat.T), 1e-9)]), moved)
    for g, r in zip(got, ref):
        assert np.array_equal(g, r)
    assert got[3][len(speed)] == 1e-9


def _settle_numpy(s, happened, cfg, before, goal, pos):
    """`Episodes.step`'s bookkeeping as it was written in NumPy (``s``: the state arrays, updated in place)."""
    rw = cfg.reward
    active, v = s["active"], s["v"]
    s["steps"] += 1
    s["path_length"] += np.hypot(v[..., 0], v[..., 1]) * cfg.dt * active
    closest = np.where(active, happened["closest"], np.inf)
    s["min_distance"][:] = np.minimum(s["min_distance"], closest)
    s["intrusions"] += (closest < rw.discomfort) & active
    collided = active & (happened["hit_human"] | happened["hit_wall"] | happened["hit_robot"])
    reached = active & happened["reached"] & ~collided
    time = s["steps"] * cfg.dt
    timed_out = time >= cfg.limit - 1e-9
    reward = np.where(closest < rw.discomfort, (closest - rw.discomfort) * rw.discomfort_factor * cfg.dt, 0.0)
    reward = np.where(reached, rw.success, np.where(collided, rw.collision, reward))
    still = active & ~collided & ~reached
    reward = np.where(still & timed_out[:, None], rw.timeout, reward)
    if rw.progress:
        reward = reward + rw.progress * (before - np.hypot(*(goal - pos).transpose(2, 0, 1)))
    reward = np.where(active, reward, 0.0)
    s["hit"] |= np.stack([happened["hit_human"], happened["hit_wall"], happened["hit_robot"]], -1) & collided[..., None]
    s["outcome"][reached] = 1
    s["outcome"][collided] = 2
    s["outcome"][still & timed_out[:, None]] = 3
    s["time_to_goal"][reached] = np.broadcast_to(time[:, None], reached.shape)[reached]
    terminated = collided | reached
    active &= ~terminated & ~timed_out[:, None]
    return reward, terminated, timed_out


@pytest.mark.parametrize("progress", [0.0, 0.1])
def test_settle_equals_the_numpy_bookkeeping_over_many_steps(progress):
    cfg = EnvConfig(reward=Reward(progress=progress), time_limit=2.0)
    rng = np.random.default_rng(3)
    B, R = 10, 2
    state = dict(active=np.ones((B, R), bool), steps=np.zeros(B, np.int64), path_length=np.zeros((B, R)),
                 min_distance=np.full((B, R), np.inf), intrusions=np.zeros((B, R), np.int64),
                 hit=np.zeros((B, R, 3), bool), outcome=np.zeros((B, R), np.int8),
                 time_to_goal=np.full((B, R), np.nan))
    mine = {k: v.copy() for k, v in state.items()}
    ended = 0
    for _ in range(12):
        v = np.where(state["active"][..., None], rng.uniform(-1, 1, (B, R, 2)), 0.0)
        happened = dict(closest=rng.uniform(-0.01, 0.5, (B, R)), hit_human=rng.random((B, R)) < 0.02,
                        hit_wall=rng.random((B, R)) < 0.02, hit_robot=rng.random((B, R)) < 0.02,
                        reached=rng.random((B, R)) < 0.04)
        happened["hit_human"] |= happened["closest"] < 0
        before, goal, pos = rng.uniform(0, 5, (B, R)), rng.uniform(-3, 3, (B, R, 2)), rng.uniform(-3, 3, (B, R, 2))
        terms = (cfg.reward.discomfort, cfg.reward.discomfort_factor, cfg.reward.success, cfg.reward.collision,
                 cfg.reward.timeout, cfg.reward.progress)
        got = K.settle(mine["active"], v, happened["closest"], happened["hit_human"], happened["hit_wall"],
                       happened["hit_robot"], happened["reached"], mine["steps"], mine["path_length"],
                       mine["min_distance"], mine["intrusions"], mine["hit"], mine["outcome"], mine["time_to_goal"],
                       cfg.dt, cfg.limit, *terms, before, goal, pos)
        ref = _settle_numpy(dict(state, v=v), happened, cfg, before, goal, pos)
        for g, r in zip(got, ref):
            assert np.array_equal(g, r)
        for k in state:
            assert np.array_equal(mine[k], state[k], equal_nan=True), k
        ended += int(got[1].sum())
    assert ended > 3 and set(np.unique(state["outcome"])) == {1, 2, 3}  # every outcome was exercised


@pytest.mark.parametrize("dt", [0.25, 1])
def test_info_of_one_robot_equals_infos_read_there(dt):
    ep = Episodes(EnvConfig(scenario="circle_crossing", dt=dt), 3, 2)
    ep.reset(np.arange(3), [np.random.default_rng(s) for s in range(3)])
    rng = np.random.default_rng(0)
    for _ in range(40):
        ep.step(ep.check_actions(rng.uniform(-1, 1, (3, 2, 2)), (3, 2)))
    ep.time_to_goal[1, 0] = 4.25  # one robot that arrived, the others not (NaN -> None)
    infos = ep.infos()
    for w in range(3):
        for r in range(2):
            one = ep.info(w, r)
            assert one.keys() == infos.keys()
            for k, v in infos.items():
                value = v[w, r].item()
                expected = None if isinstance(value, float) and math.isnan(value) else value
                assert one[k] == expected and type(one[k]) is type(expected), k


def test_huge_finite_actions_are_clipped_and_nan_or_inf_refused():
    ep = Episodes(EnvConfig(), 1, 1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning from a finite check on the way
        assert np.array_equal(ep.check_actions(np.array([1e308, 1e308]), ()), [1.0, 1.0])
        with pytest.raises(ValueError, match="NaN or inf"):
            ep.check_actions(np.array([np.inf, -np.inf]), ())
    assert np.array_equal(ep.check_actions(np.array([-3.0, 0.25], np.float32), ()), [-1.0, 0.25])
    for bad in ([np.nan, 0.0], [np.inf, -np.inf], [0.0, -np.inf]):
        with pytest.raises(ValueError, match="NaN or inf"):
            ep.check_actions(np.array(bad), ())
