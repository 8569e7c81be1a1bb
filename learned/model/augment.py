"""Data augmentation of whole windows: a random mirror and a random rotation (paper section 6, "data
augmentation"; the ablation M(w/o2) switches it off).

Every pedestrian of a window gets the same map ``v -> R(θ) S v`` (S = diag(1, -1) when mirrored, else the
identity; the mirror is about the world x axis, then the rotation by θ ~ U[0, 2π)). It acts on every
world-frame vector of a `learned.model.batching.Batch`: ``X_rel``, ``F_total_obs``, ``X_r``, ``f_goal``,
``velocity``, ``g_r_GT``, ``future`` and ``last_pos`` (positions rotate about the world origin; only their
differences are learned from). Speeds stay as they are.

The bins ``R_p`` are in each pedestrian's heading frame (x ahead, y to the left; SPEC 2.6):

* **Rotation** turns the heading with the scene, so a force keeps its angle to the heading, its bin, and its
  heading-frame components: ``R_p`` is unchanged. One exception: a pedestrian slower than 0.05 m/s has the
  fixed reference heading +x, which does not turn. Its rotated bins are then those `sfm` gives for the
  caller heading θ (``compute_forces(..., headings=θ)``), not those for +x, which no map of the binned sums
  could give (a force would have to change bin by an amount that depends on its unknown angle). That is a
  consistent representation of the rotated scene with a rotated reference direction for standing people.
* **Mirror** reflects the heading too (+x stays +x, so standing pedestrians are exact), and a force at angle
  φ to the heading goes to -φ. Its heading-frame components become ``(x, -y)`` and bin ``i`` (centred on
  ``2π i / M``) becomes bin ``(M - i) mod M``. For M = 4 (bin 0 ahead, 1 left, 2 behind, 3 right): ahead and
  behind stay, left and right swap, and every bin vector has its lateral component negated. A force lying
  exactly on a bin boundary (an angle ``(2j + 1) π / M``) would land in the neighbouring bin, because the
  bins are half-open; that has probability zero for real data.

`tests/model/test_augment.py` checks both against `sfm.compute_forces` on a mirrored and a rotated scene.
"""
from __future__ import annotations

import math

import torch
from torch import Tensor

from learned.model.batching import Batch

_VECTOR_FIELDS = ("X_rel", "F_total_obs", "X_r", "f_goal", "velocity", "g_r_GT", "future", "last_pos")


def mirror_bin_permutation(n_bins: int) -> list[int]:
    """``perm[j]`` = the bin whose mirrored forces land in bin ``j``: ``(M - j) mod M`` (an involution)."""
    return [(-j) % n_bins for j in range(n_bins)]


def mirror_bins(bins: Tensor) -> Tensor:
    """Heading-frame bins ``[..., M, 2]`` of the mirrored scene: bins permuted, lateral component negated."""
    perm = torch.tensor(mirror_bin_permutation(bins.shape[-2]), device=bins.device)
    out = bins.index_select(-2, perm)
    return out * torch.tensor([1.0, -1.0], dtype=bins.dtype, device=bins.device)


def _maps(theta: Tensor, flip: Tensor) -> Tensor:
    """``[W, 2, 2]`` matrices ``R(θ) S``."""
    c, s = torch.cos(theta), torch.sin(theta)
    sign = 1.0 - 2.0 * flip.to(theta.dtype)  # -1 where mirrored
    # R(θ) = [[c, -s], [s, c]]; S = diag(1, sign): the second column is multiplied by sign.
    return torch.stack([torch.stack([c, -s * sign], -1), torch.stack([s, c * sign], -1)], -2)


def transform(batch: Batch, theta: Tensor, flip: Tensor) -> Batch:
    """Apply ``v -> R(θ_w) S_w v`` to every window w of ``batch``.

    Args:
        batch: the batch.
        theta: ``[W]`` rotation angles, radians.
        flip: ``[W]`` bool, mirror about the x axis first.
    """
    W = batch.num_windows
    if theta.shape != (W,) or flip.shape != (W,):
        raise ValueError(f"theta and flip must have shape ({W},), got {tuple(theta.shape)}, {tuple(flip.shape)}")
    maps = _maps(theta.to(torch.float64), flip)[batch.window_of]  # [P, 2, 2]
    changes = {}
    for name in _VECTOR_FIELDS:
        v = getattr(batch, name)
        m = maps.to(v.dtype).view(maps.shape[0], *([1] * (v.dim() - 2)), 2, 2)
        changes[name] = (m @ v.unsqueeze(-1)).squeeze(-1)
    flipped = flip[batch.window_of].view(-1, *([1] * (batch.R_p.dim() - 1)))
    changes["R_p"] = torch.where(flipped, mirror_bins(batch.R_p), batch.R_p)
    return batch.replace(**changes)


def augment(batch: Batch, generator: torch.Generator | None, *, rotate: bool = True, mirror: bool = True) -> Batch:
    """A random rotation (θ ~ U[0, 2π)) and mirror (probability 1/2) per window, drawn from ``generator``
    (two draws per window whichever options are on, so the random stream does not depend on them)."""
    W = batch.num_windows
    u = torch.rand(2, W, generator=generator, dtype=torch.float64)
    theta = 2 * math.pi * u[0] if rotate else torch.zeros(W, dtype=torch.float64)
    flip = (u[1] < 0.5) if mirror else torch.zeros(W, dtype=torch.bool)
    return transform(batch, theta, flip)
