"""Every SoFGAN loss term against a value computed by hand on a small batch (learned/model/losses.py)."""
from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")

from learned.model import losses


def test_discriminator_and_adversarial_losses_by_hand() -> None:
    real = torch.tensor([0.0, 2.0])
    fake = torch.tensor([0.0, -1.0])
    # BCE(x, 1) = log(1 + e^-x), BCE(x, 0) = log(1 + e^x)
    expected_real = (math.log(2.0) + math.log(1 + math.exp(-2.0))) / 2
    expected_fake = (math.log(2.0) + math.log(1 + math.exp(-1.0))) / 2
    assert float(losses.discriminator_loss(real, fake)) == pytest.approx(expected_real + expected_fake, rel=1e-6)
    expected_adv = (math.log(2.0) + math.log(1 + math.exp(1.0))) / 2  # fakes labelled real
    assert float(losses.adversarial_loss(fake)) == pytest.approx(expected_adv, rel=1e-6)


def test_displacement_error_by_hand() -> None:
    gt = torch.tensor([[[0.0, 0.0], [1.0, 0.0]]])  # P = 1, L = 2
    pred = torch.tensor([[[[3.0, 4.0], [1.0, 0.0]]],  # errors 5 and 0 -> 2.5
                         [[[0.0, 1.0], [1.0, 2.0]]]])  # errors 1 and 2 -> 1.5
    err = losses.displacement_error(pred, gt)
    assert err.shape == (2, 1)
    # (the 1e-10 m² inside the square root shifts a zero error by 1e-5 m)
    torch.testing.assert_close(err, torch.tensor([[2.5], [1.5]]), rtol=1e-6, atol=1e-5)


ERROR = torch.tensor([[1.0, 4.0, 2.0],  # sample 0
                      [3.0, 1.0, 5.0]])  # sample 1
WINDOW_OF = torch.tensor([0, 0, 1])  # pedestrians 0, 1 in window 0; pedestrian 2 alone in window 1


def test_variety_loss_scene_mode_by_hand() -> None:
    # window 0: sample sums 5 and 4 -> sample 1 (errors 3, 1); window 1: 2 and 5 -> sample 0 (error 2)
    assert losses.best_of_k(ERROR, WINDOW_OF, 2, "scene").tolist() == [1, 1, 0]
    # mean over pedestrians: (3 + 1 + 2) / 3; Social GAN's sum of window means: (3 + 1) / 2 + 2 / 1
    assert float(losses.variety_loss(ERROR, WINDOW_OF, 2, "scene", "mean")) == pytest.approx(2.0)
    assert float(losses.variety_loss(ERROR, WINDOW_OF, 2, "scene", "window_sum")) == pytest.approx(4.0)
    assert float(losses.variety_loss(ERROR, WINDOW_OF, 2)) == pytest.approx(4.0)  # the default


def test_variety_loss_agent_mode_by_hand() -> None:
    # per pedestrian: min(1, 3), min(4, 1), min(2, 5) -> 1, 1, 2
    assert losses.best_of_k(ERROR, WINDOW_OF, 2, "agent").tolist() == [0, 1, 0]
    assert float(losses.variety_loss(ERROR, WINDOW_OF, 2, "agent", "mean")) == pytest.approx(4.0 / 3.0)
    assert float(losses.variety_loss(ERROR, WINDOW_OF, 2, "agent", "window_sum")) == pytest.approx(3.0)


def test_variety_loss_equals_the_picked_samples_and_has_their_gradient() -> None:
    g = torch.Generator().manual_seed(0)
    error = torch.rand(20, 9, generator=g).requires_grad_(True)
    window_of = torch.tensor([0, 0, 0, 1, 2, 2, 3, 3, 3])
    for mode in ("scene", "agent"):
        for reduction in ("mean", "window_sum"):
            loss = losses.variety_loss(error, window_of, 4, mode, reduction)
            idx = losses.best_of_k(error.detach(), window_of, 4, mode)
            picked = losses.reduce_over_windows(error[idx, torch.arange(9)], window_of, 4, reduction)
            assert loss.item() == pytest.approx(picked.item(), rel=1e-6)
            (g1,) = torch.autograd.grad(loss, error)
            (g2,) = torch.autograd.grad(picked, error)
            torch.testing.assert_close(g1, g2)
            assert int((g1 != 0).sum()) == 9  # one sample per pedestrian carries the gradient


def test_variety_loss_rejects_an_unknown_mode() -> None:
    with pytest.raises(ValueError, match="mode"):
        losses.variety_loss(ERROR, WINDOW_OF, 2, "window")
    with pytest.raises(ValueError, match="reduction"):
        losses.variety_loss(ERROR, WINDOW_OF, 2, "scene", "sum")


def test_kl_by_hand() -> None:
    mu = torch.tensor([[1.0, 0.0], [0.0, 0.0]])
    logvar = torch.tensor([[0.0, math.log(2.0)], [0.0, 0.0]])
    # pedestrian 0: -1/2 [(1 + 0 - 1 - 1) + (1 + log 2 - 0 - 2)] = 1 - log(2) / 2; pedestrian 1: 0
    assert float(losses.kl_loss(mu, logvar)) == pytest.approx((1 - math.log(2.0) / 2) / 2, rel=1e-6)


def test_goal_loss_by_hand() -> None:
    gt = torch.tensor([[0.0, 0.0], [1.0, 1.0]])
    goals = torch.tensor([[[3.0, 4.0], [1.0, 2.0]],  # distances 5, 1
                          [[0.0, 2.0], [4.0, 5.0]]])  # distances 2, 5
    # min per pedestrian: 2 and 1 -> 1.5
    assert float(losses.goal_loss(goals, gt)) == pytest.approx(1.5, rel=1e-6)


def test_goal_loss_per_window_by_hand() -> None:
    # two windows: pedestrians 0, 1 in window 0, pedestrian 2 in window 1
    gt = torch.tensor([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    goals = torch.tensor([[[3.0, 4.0], [1.0, 2.0], [0.0, 1.0]],  # distances 5, 1, 1
                          [[0.0, 2.0], [4.0, 5.0], [0.0, 3.0]]])  # distances 2, 5, 3
    # window 0 sums: sample 0 -> 6, sample 1 -> 7: sample 0 (5, 1); window 1: sample 0 (1)
    window_of = torch.tensor([0, 0, 1])
    assert float(losses.goal_loss(goals, gt, window_of, 2)) == pytest.approx((5 + 1 + 1) / 3, rel=1e-6)
    # per pedestrian the minimum would be 2, 1, 1
    assert float(losses.goal_loss(goals, gt)) == pytest.approx(4 / 3, rel=1e-6)
