"""CVM and CVM-S (SPEC 5)."""
from __future__ import annotations

import numpy as np
import pytest

from learned.protocol.baselines import cvm, cvm_s
from learned.protocol.evaluate import cvm_s_forecast, evaluate


def _line(p: int = 3) -> np.ndarray:
    """(P, 8, 2) straight lines at constant speed, pedestrian i moving by (0.3 + i, -0.4 · i) per step."""
    t = np.arange(8.0)
    return np.stack([np.stack([1.0 + (0.3 + i) * t, 2.0 - 0.4 * i * t], axis=-1) for i in range(p)])


def test_cvm_continues_a_straight_line_exactly() -> None:
    obs = _line()
    pred = cvm(obs)
    t = np.arange(8.0, 20.0)
    expected = np.stack([np.stack([1.0 + (0.3 + i) * t, 2.0 - 0.4 * i * t], axis=-1) for i in range(3)])
    assert pred.shape == (3, 12, 2)
    np.testing.assert_allclose(pred, expected, rtol=0, atol=1e-12)


def test_cvm_uses_only_the_last_displacement() -> None:
    obs = np.zeros((1, 8, 2))
    obs[0, :6] = np.random.default_rng(0).normal(size=(6, 2))  # anything before the last two points
    obs[0, 6] = [1.0, 1.0]
    obs[0, 7] = [1.5, 0.0]
    pred = cvm(obs, pred_len=3)
    assert pred[0].tolist() == [[2.0, -1.0], [2.5, -2.0], [3.0, -3.0]]


def test_cvm_s_is_seeded_through_the_generator() -> None:
    obs = _line(5)
    a = cvm_s(obs, 20, np.random.default_rng(42))
    b = cvm_s(obs, 20, np.random.default_rng(42))
    c = cvm_s(obs, 20, np.random.default_rng(43))
    assert a.shape == (20, 5, 12, 2)
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_cvm_s_with_zero_sigma_is_cvm() -> None:
    obs = _line(4)
    pred = cvm_s(obs, 6, np.random.default_rng(0), sigma_deg=0.0)
    for j in range(6):
        np.testing.assert_allclose(pred[j], cvm(obs), rtol=0, atol=1e-12)


def _angles(pred: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """Signed angle (rad) between each predicted step and the last observed displacement: (k, P, T)."""
    steps = np.diff(np.concatenate([np.broadcast_to(obs[None, :, -1:], pred[:, :, :1].shape), pred], 2), axis=2)
    last = obs[:, -1] - obs[:, -2]
    ang = np.arctan2(steps[..., 1], steps[..., 0]) - np.arctan2(last[:, 1], last[:, 0])[None, :, None]
    return (ang + np.pi) % (2 * np.pi) - np.pi


def test_cvm_s_rotation_is_constant_per_sample_and_pedestrian_and_keeps_speed() -> None:
    obs = np.repeat(_line(1), 50, axis=0)  # 50 pedestrians with the same history
    pred = cvm_s(obs, 4, np.random.default_rng(1))
    ang = _angles(pred, obs)
    np.testing.assert_allclose(ang, np.broadcast_to(ang[..., :1], ang.shape), atol=1e-12)  # one angle, 12 steps
    assert len(np.unique(np.round(ang[..., 0], 12))) == 4 * 50  # a fresh draw per (sample, pedestrian)
    speed = np.linalg.norm(np.diff(pred, axis=2), axis=-1)
    np.testing.assert_allclose(speed, np.hypot(0.3, 0.0), rtol=1e-12)


def test_cvm_s_angle_std_is_25_degrees() -> None:
    obs = _line(2)
    pred = cvm_s(obs, 50_000, np.random.default_rng(2))  # 100 000 angles
    ang = np.rad2deg(_angles(pred, obs)[..., 0]).ravel()
    # Std error of the sample std is 25 / sqrt(2 · 1e5) = 0.056 deg; of the mean 0.079 deg.
    assert abs(ang.std() - 25.0) < 0.3
    assert abs(ang.mean()) < 0.4
    # Normal, not uniform: about 68.3 % within one sigma.
    assert abs(np.mean(np.abs(ang) < 25.0) - 0.6827) < 0.005


def test_cvm_input_errors() -> None:
    with pytest.raises(ValueError, match="shape"):
        cvm(np.zeros((3, 1, 2)))
    with pytest.raises(ValueError, match="NaN or inf for pedestrian 1"):
        cvm(np.stack([_line(1)[0], np.full((8, 2), np.nan)]))
    with pytest.raises(ValueError, match="k must be"):
        cvm_s(_line(), 0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="Generator"):
        cvm_s(_line(), 2, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="sigma_deg"):
        cvm_s(_line(), 2, np.random.default_rng(0), sigma_deg=-1.0)


def test_cvm_s_20_lands_near_the_papers_cvm_20_row() -> None:
    # SPEC 7: CVM-20 scene-mode AVG 0.54/1.12. Seeds move our AVG by about 0.002/0.003 m.
    avg = evaluate(cvm_s_forecast, samples=20, seed=0, progress=False)["results"]["avg"]["scene_mode"]
    assert abs(avg["ade"] - 0.54) < 0.03 and abs(avg["fde"] - 1.12) < 0.05
