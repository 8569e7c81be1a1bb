"""Constant-velocity baselines (Schöller et al., "What the constant velocity model can teach us about
pedestrian motion prediction", RA-L 2020; SPEC 5).

Both use only the last observed displacement, the variant Schöller et al. found best.
"""
from __future__ import annotations

import numpy as np

from learned.protocol.data import PRED_LEN

CVM_S_SIGMA_DEG = 25.0  # degrees, std of the angular noise of CVM-S (Schöller et al. 2020)


def _check_obs(obs: np.ndarray) -> np.ndarray:
    obs = np.asarray(obs, dtype=np.float64)
    if obs.ndim != 3 or obs.shape[1] < 2 or obs.shape[2] != 2:
        raise ValueError(f"obs must have shape (P, T_obs >= 2, 2), got {obs.shape}")
    bad = ~np.isfinite(obs).all(axis=(1, 2))
    if bad.any():
        raise ValueError(f"obs has NaN or inf for pedestrian {int(np.flatnonzero(bad)[0])}")
    return obs


def _check_pred_len(pred_len: int) -> None:
    if pred_len < 1:
        raise ValueError(f"pred_len must be >= 1, got {pred_len}")


def cvm(obs: np.ndarray, pred_len: int = PRED_LEN) -> np.ndarray:
    """Constant velocity: repeat the last observed displacement.

    Args:
        obs: ``(P, T_obs, 2)`` observed positions, metres.
        pred_len: number of predicted steps.

    Returns:
        ``(P, pred_len, 2)`` predicted positions: ``obs[:, -1] + (t + 1) · (obs[:, -1] - obs[:, -2])``.
    """
    obs = _check_obs(obs)
    _check_pred_len(pred_len)
    last = obs[:, -1]  # (P, 2)
    step = last - obs[:, -2]  # (P, 2), metres per step
    return last[:, None] + np.arange(1, pred_len + 1)[None, :, None] * step[:, None]


def cvm_s(
    obs: np.ndarray,
    k: int,
    rng: np.random.Generator,
    sigma_deg: float = CVM_S_SIGMA_DEG,
    pred_len: int = PRED_LEN,
) -> np.ndarray:
    """Sampling constant velocity (CVM-S): the last displacement rotated by an angle from N(0, sigma).

    One angle per pedestrian per sample, as in Schöller et al.'s code; the rotated displacement is then
    repeated for all predicted steps.

    Args:
        obs: ``(P, T_obs, 2)`` observed positions, metres.
        k: number of samples.
        rng: the source of the angles (draws ``(k, P)`` normals).
        sigma_deg: standard deviation of the angle, degrees; 0 gives `cvm` k times.
        pred_len: number of predicted steps.

    Returns:
        ``(k, P, pred_len, 2)`` predicted positions, metres.
    """
    obs = _check_obs(obs)
    _check_pred_len(pred_len)
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if not (np.isfinite(sigma_deg) and sigma_deg >= 0):
        raise ValueError(f"sigma_deg must be finite and >= 0, got {sigma_deg}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    last = obs[:, -1]  # (P, 2)
    step = last - obs[:, -2]  # (P, 2)
    theta = np.deg2rad(sigma_deg) * rng.standard_normal((k, obs.shape[0]))  # (k, P), radians
    c, s = np.cos(theta), np.sin(theta)
    rot = np.stack([c * step[:, 0] - s * step[:, 1], s * step[:, 0] + c * step[:, 1]], axis=-1)  # (k, P, 2)
    return last[None, :, None] + np.arange(1, pred_len + 1)[None, None, :, None] * rot[:, :, None]
