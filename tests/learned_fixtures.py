"""Small synthetic splits for the SoFGAN tests: no data files, no engine call, built in milliseconds."""
from __future__ import annotations

import numpy as np

from learned.features.inputs import Features

OBS, PRED = 8, 12


def synthetic_traj(sizes, seed: int = 0, *, speed: float = 0.4, turn: float = 0.05) -> np.ndarray:
    """``[P, 20, 2]`` smooth tracks (m): constant speed per pedestrian, slowly turning, windows of
    ``sizes`` pedestrians each."""
    rng = np.random.default_rng(seed)
    P = int(sum(sizes))
    heading = rng.uniform(-np.pi, np.pi, P)
    omega = rng.normal(0.0, turn, P)
    v = speed * rng.uniform(0.5, 1.5, P)
    t = np.arange(OBS + PRED)
    ang = heading[:, None] + omega[:, None] * t
    steps = v[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    start = rng.uniform(-5, 5, (P, 1, 2))
    return np.round(start + np.cumsum(steps, axis=1), 4)


def synthetic_features(traj: np.ndarray, sizes, seed: int = 0, huge: bool = True) -> Features:
    """Features with the documented definitions for the kinematic fields and random bins (a few of them
    huge, as inside mask polygons)."""
    rng = np.random.default_rng(seed + 1)
    obs = traj[:, :OBS]
    P = len(traj)
    X_rel = np.zeros_like(obs)
    X_rel[:, 1:] = obs[:, 1:] - obs[:, :-1]
    F = X_rel - np.concatenate([np.zeros((P, 1, 2)), X_rel[:, :-1]], axis=1)
    velocity = X_rel / 0.4
    speed = np.linalg.norm(X_rel[:, 1:], axis=2).mean(1) / 0.4
    d = obs[:, -1:] - obs
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    e = np.where(n > 1e-9, d / np.maximum(n, 1e-9), 0.0)
    f_goal = 1.52 * (speed[:, None, None] * e - velocity)
    R_p = rng.normal(0, 1, (P, OBS, 2, 4, 2)) * (rng.random((P, OBS, 2, 4, 1)) < 0.4)
    if huge:
        R_p[rng.random(P) < 0.1, :, 1] *= 1e9
    ends = np.cumsum(sizes)
    sse = np.column_stack([ends - np.asarray(sizes), ends]).astype(np.int64)
    return Features(X_rel=X_rel, f_goal=f_goal, R_p=R_p, F_total_obs=F, X_r=obs - obs[:, :1],
                    g_r_GT=traj[:, -1] - obs[:, 0], velocity=velocity, desired_speed=speed,
                    seq_start_end=sse, ped_ids=np.arange(P), frames=np.zeros((len(sizes), OBS + PRED), np.int64))


def synthetic_set(sizes, seed: int = 0, **kw):
    """A `learned.model.batching.WindowSet` of windows with ``sizes`` pedestrians each."""
    from learned.model.batching import WindowSet

    traj = synthetic_traj(sizes, seed, **kw)
    return WindowSet.from_arrays(synthetic_features(traj, sizes, seed), traj)
