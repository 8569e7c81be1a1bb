"""SoFGAN losses (paper eqs. 21, 22, 29, 30).

``L = L_adv + λ1 L_var + λ2 KL + λ3 L_goal`` with λ1 = 0.5, λ2 = 1, λ3 = 0.5 (paper, "Implementation
Details"); `learned.model.train_config.TrainConfig` holds the weights.

* `discriminator_loss`, `adversarial_loss`: the GAN losses of eq. 21 as binary cross-entropy on logits.
* `variety_loss`: best of k (eq. 22) over all k samples of one batched generator pass ``[k, P, L, 2]``.
  A sample's error is its average displacement error (m, Euclidean, over the L predicted steps: the mADE
  the model is judged by). ``mode="scene"`` takes, as Social GAN's training code does, the best sample per
  window by the error summed over the window's pedestrians (the evaluation's scene mode); ``"agent"`` the
  best per pedestrian. The reduction is Social GAN's too by default: each window's mean error, summed over
  the batch's windows (so λ1 weighs it as in the code the paper builds on); ``"mean"`` averages over
  pedestrians instead.
* `kl_loss`: KL(N(μ, σ²) ‖ N(0, I)) summed over the latent dimensions, averaged over pedestrians.
* `goal_loss`: best of k goal error ``min_k ‖g_k - g_r_GT‖`` (m), averaged over pedestrians (per window,
  as the variety loss, when the latents are shared per window).
"""
from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor

_EPS = 1e-10  # m², inside the square roots: a finite gradient at zero error


def discriminator_loss(real_logits: Tensor, fake_logits: Tensor) -> Tensor:
    """``BCE(D(real), 1) + BCE(D(fake), 0)``, each a mean over its ``[P]`` logits."""
    return (F.binary_cross_entropy_with_logits(real_logits, torch.ones_like(real_logits))
            + F.binary_cross_entropy_with_logits(fake_logits, torch.zeros_like(fake_logits)))


def adversarial_loss(fake_logits: Tensor) -> Tensor:
    """Generator side of eq. 21 (non-saturating): ``BCE(D(fake), 1)``, mean over ``[P]``."""
    return F.binary_cross_entropy_with_logits(fake_logits, torch.ones_like(fake_logits))


def displacement_error(pred: Tensor, gt: Tensor) -> Tensor:
    """Average displacement error ``[k, P]`` (m) of ``pred [k, P, L, 2]`` against ``gt [P, L, 2]``."""
    d2 = ((pred - gt.unsqueeze(0)) ** 2).sum(-1)
    return torch.sqrt(d2 + _EPS).mean(-1)


def variety_loss(error: Tensor, window_of: Tensor, num_windows: int,
                 mode: Literal["scene", "agent"] = "scene",
                 reduction: Literal["window_sum", "mean"] = "window_sum") -> Tensor:
    """Best of k of a per-sample error.

    Args:
        error: ``[k, P]`` error of each sample and pedestrian (e.g. `displacement_error`).
        window_of: ``[P]`` int64 window index of each pedestrian (0..num_windows-1).
        num_windows: W.
        mode: ``"scene"`` (per window, the sample with the smallest summed error) or ``"agent"``.
        reduction: ``"window_sum"`` (Social GAN's training code: the windows' mean errors are summed over the
            batch's windows) or ``"mean"`` (the mean over the batch's pedestrians).

    Returns:
        Scalar. Scene mode with ``"mean"``: ``Σ_w min_k Σ_{p∈w} error[k, p] / P``; with ``"window_sum"``:
        ``Σ_w min_k Σ_{p∈w} error[k, p] / |w|``. Agent mode picks ``min_k`` per pedestrian instead.
    """
    idx = best_of_k(error, window_of, num_windows, mode)
    return reduce_over_windows(error[idx, torch.arange(error.shape[1], device=error.device)], window_of,
                               num_windows, reduction)


def reduce_over_windows(error: Tensor, window_of: Tensor, num_windows: int,
                        reduction: Literal["window_sum", "mean"] = "window_sum") -> Tensor:
    """``[P]`` per-pedestrian errors to a scalar: the mean (``"mean"``) or the sum over windows of each
    window's mean (``"window_sum"``)."""
    if reduction == "mean":
        return error.mean()
    if reduction != "window_sum":
        raise ValueError(f"reduction must be 'window_sum' or 'mean', got {reduction!r}")
    counts = torch.bincount(window_of, minlength=num_windows).to(error.dtype)
    return (error / counts[window_of]).sum()


def best_of_k(error: Tensor, window_of: Tensor, num_windows: int,
              mode: Literal["scene", "agent"] = "scene") -> Tensor:
    """Index ``[P]`` (int64, 0..k-1) of the sample `variety_loss` picks for each pedestrian: per window
    (scene) or per pedestrian (agent). With it, ``variety_loss(error)`` is `reduce_over_windows` of
    ``error[idx, arange(P)]``,
    and the gradient of the minimum flows through the picked samples only, which is what lets
    `learned.model.generator_stage` find the winners in a pass without autograd and back-propagate through them alone."""
    if mode == "agent":
        return error.argmin(dim=0)
    if mode != "scene":
        raise ValueError(f"mode must be 'scene' or 'agent', got {mode!r}")
    per_window = error.new_zeros(error.shape[0], num_windows).index_add_(1, window_of, error)  # [k, W]
    return per_window.argmin(dim=0)[window_of]


def kl_loss(mu: Tensor, logvar: Tensor) -> Tensor:
    """``mean_p Σ_j -½ (1 + log σ²_pj - μ²_pj - σ²_pj)`` for ``mu, logvar [P, latent]``."""
    return (-0.5 * (1.0 + logvar - mu.pow(2) - logvar.exp()).sum(-1)).mean()


def goal_loss(goals: Tensor, g_r_GT: Tensor, window_of: Tensor | None = None, num_windows: int = 0) -> Tensor:
    """``mean_p min_k ‖goals[k, p] - g_r_GT[p]‖`` (m) for ``goals [k, P, 2]``, ``g_r_GT [P, 2]``.

    With ``window_of [P]`` (latents shared per window) the minimum is taken per window, of the error summed
    over its pedestrians (scene mode), and the picked errors are averaged over the pedestrians."""
    d = torch.sqrt(((goals - g_r_GT.unsqueeze(0)) ** 2).sum(-1) + _EPS)  # [k, P]
    if window_of is None:
        return d.min(dim=0).values.mean()
    idx = best_of_k(d.detach(), window_of, num_windows, "scene")
    return d[idx, torch.arange(d.shape[1], device=d.device)].mean()
