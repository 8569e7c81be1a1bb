"""The SoFGAN inputs (SPEC 6), and the one function that assembles them from positions, velocities and the
engine's bins: for dataset windows (`learned.features.dataset`) and live tracks (`learned.features.tracks`)
alike.

For pedestrian-window ``p`` and observed step ``t = 0 .. T-1`` (``T = obs_len = 8``), with ``x_t`` its
position (m, rounded to 4 decimals by the loader):

=============== ===================== ===========================================================================
name            shape                 definition (units)
=============== ===================== ===========================================================================
``X_rel``       ``[P, T, 2]``         first differences ``x_t - x_{t-1}``; zero at ``t = 0`` (m per step)
``F_total_obs`` ``[P, T, 2]``         second differences with the pedestrian at rest before ``x_0``, i.e.
                                      ``X_rel[t] - X_rel[t-1]`` with ``X_rel[-1] = 0``: zero at ``t = 0``,
                                      ``x_1 - x_0`` at ``t = 1`` (Δt = 1, unit mass: m per step²). Integrating
                                      twice from ``x_0`` at rest (``v += F; x += v``) gives back ``x_t`` exactly:
                                      "the forces necessary to generate the trajectory starting at the first
                                      position" (paper section 4).
``X_r``         ``[P, T, 2]``         ``x_t - x_0`` (m)
``g_r_GT``      ``[P, 2]``            final ground-truth position minus ``x_0`` (m). A training target: the only
                                      field that reads the future.
``velocity``    ``[P, T, 2]``         backward difference ``(x_t - x_{t-1}) / DT`` over one 0.4 s step (m/s); at
                                      ``t = 0`` from the frame before the window when the pedestrian is there,
                                      else zero
``desired_speed`` ``[P]``             mean observed speed ``mean_{t=1..T-1} |x_t - x_{t-1}| / DT`` (m/s)
``f_goal``      ``[P, T, 2]``         the goal term of `sfm.compute_forces` (`sfm.goal_force`):
                                      ``k (s e_t - v_t)``, goal = ``x_{T-1}``, ``s = desired_speed``,
                                      ``k = params.k_person`` (m/s²). At ``t = T-1`` the pedestrian stands on
                                      its goal, so ``f_goal = -k v``.
``R_p``         ``[P, T, 2, M, 2]``   Social Force Representation (SPEC 2.6), heading frame (x ahead, y left):
                                      ``R_p[:, :, 0]`` agent-force bins, ``R_p[:, :, 1]`` obstacle-force bins
                                      (m/s²)
=============== ===================== ===========================================================================

`assemble` takes what the two sources compute differently (the velocities and ``R_p``, from raw frames or
from a tracker's grid) and derives everything else the same way.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np

import sfm
from learned.protocol.data import DT

N_BINS: Final = 4  # M, angle bins (SPEC 6)
_FIELDS: Final = ("X_rel", "f_goal", "R_p", "F_total_obs", "X_r", "g_r_GT", "velocity", "desired_speed",
                  "seq_start_end", "ped_ids", "frames")


@dataclass(frozen=True, eq=False)
class Features:
    """SoFGAN inputs of every pedestrian-window of a split, packed like `learned.protocol.data.Windows`.

    Attributes (P pedestrian-windows, W windows, T observed steps, M bins; see the module docstring):
        X_rel: ``[P, T, 2]`` m per step.
        f_goal: ``[P, T, 2]`` m/s².
        R_p: ``[P, T, 2, M, 2]`` m/s², ``[:, :, 0]`` agent bins, ``[:, :, 1]`` obstacle bins, heading frame.
        F_total_obs: ``[P, T, 2]`` m per step².
        X_r: ``[P, T, 2]`` m.
        g_r_GT: ``[P, 2]`` m.
        velocity: ``[P, T, 2]`` m/s.
        desired_speed: ``[P]`` m/s.
        seq_start_end: ``[W, 2]`` int64, as in `Windows`.
        ped_ids: ``[P]`` int64.
        frames: ``[W, obs_len + pred_len]`` int64 raw frame ids.
        key: the cache key these were built under ("" when not built through the cache).
    """

    X_rel: np.ndarray
    f_goal: np.ndarray
    R_p: np.ndarray
    F_total_obs: np.ndarray
    X_r: np.ndarray
    g_r_GT: np.ndarray
    velocity: np.ndarray
    desired_speed: np.ndarray
    seq_start_end: np.ndarray
    ped_ids: np.ndarray
    frames: np.ndarray
    key: str = ""

    @property
    def num_peds(self) -> int:
        return len(self.X_rel)

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays by name (everything but ``key``)."""
        return {name: getattr(self, name) for name in _FIELDS}


def assemble(obs: np.ndarray, velocity: np.ndarray, R_p: np.ndarray, params: sfm.Params, *,
             final: np.ndarray | None, seq_start_end: np.ndarray, ped_ids: np.ndarray, frames: np.ndarray
             ) -> Features:
    """`Features` of P pedestrian-windows from their observed positions and the engine's results.

    Args:
        obs: ``[P, T, 2]`` m, the observed positions.
        velocity: ``[P, T, 2]`` m/s, backward differences (see the definitions above).
        R_p: ``[P, T, 2, M, 2]`` m/s², the agent and obstacle bins.
        params: engine parameters (``k_person`` of the goal term).
        final: ``[P, 2]`` m, the final ground-truth position (``g_r_GT = final - x_0``), or None when it is
            unknown (live tracks: ``g_r_GT`` is zero).
        seq_start_end, ped_ids, frames: the packing, as in `learned.protocol.data.Windows`.
    """
    obs = np.asarray(obs, dtype=np.float64)
    P, T, _ = obs.shape
    X_rel = np.zeros_like(obs)
    X_rel[:, 1:] = obs[:, 1:] - obs[:, :-1]
    F_total_obs = X_rel - np.concatenate([np.zeros((P, 1, 2)), X_rel[:, :-1]], axis=1)
    X_r = obs - obs[:, :1]
    g_r_GT = np.zeros((P, 2)) if final is None else np.asarray(final, dtype=np.float64) - obs[:, 0]
    desired_speed = np.linalg.norm(X_rel[:, 1:], axis=2).mean(axis=1) / DT if T > 1 else np.zeros(P)
    goals = np.repeat(obs[:, -1:], T, axis=1)
    f_goal = sfm.goal_force(
        obs.reshape(-1, 2), velocity.reshape(-1, 2), goals.reshape(-1, 2),
        np.repeat(desired_speed, T), np.full(P * T, params.k_person),
    ).reshape(P, T, 2)
    return Features(
        X_rel=X_rel, f_goal=f_goal, R_p=R_p, F_total_obs=F_total_obs, X_r=X_r, g_r_GT=g_r_GT,
        velocity=velocity, desired_speed=desired_speed,
        seq_start_end=np.asarray(seq_start_end), ped_ids=np.asarray(ped_ids), frames=np.asarray(frames),
    )
