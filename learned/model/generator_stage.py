"""The generator stage of a training (stage 2 of the two-stage recipe, or the paper's one joint stage): the
networks and their optimizers, one optimisation step, and validation.

One optimisation step (`train_step`), for a batch of P pedestrians and k = 20 samples:

1. augmentation (random rotation and mirror per window, `learned.model.augment`);
2. the CVAE posterior and its k goals per pedestrian, with autograd (its batch norm couples the samples);
3. all k trajectories of the generator in ONE batched pass without autograd, their errors, and the best
   sample per window (`learned.model.losses.best_of_k`);
4. the discriminator step on the real trajectories and sample 0;
5. the generator again, with autograd, on two samples per pedestrian only: the winner of step 3 and sample 0
   (same goals and noise, so the same trajectories). The minimum's gradient flows through the winners alone,
   so this gives exactly the gradient of the best-of-k loss over all k samples at a tenth of the backward
   cost (`tests/test_train_smoke.py` compares the two);
6. ``L_G = L_adv(sample 0) + λ1 L_var + λ2 KL + λ3 L_goal`` and the generator step.

Which goals the generator reads in training (``generator_goals``):

* ``"cvae"``: the k posterior goals of step 2, gradients flowing back into the CVAE (the paper's wording);
* ``"truth"``: the ground-truth goal ``g_r_GT`` for every sample (teacher forcing of the goal), the CVAE then
  learning from its own KL and best-of-k goal terms only. With ``"cvae"`` the paper's loss weights drive the
  KL to ~0 (posterior collapse: a goal that is 0.3 m more precise is worth 0.15 of λ3's term but several
  nats of KL), so the training goals carry nothing about the future and the generator learns to ignore its
  goal input: on zara1 the first trained model moved its end points by -0.14 m when its goals moved by
  +3 m, and ground-truth goals did not improve it. Reading the true goal makes it follow goals; the
  test-time diversity then comes from the CVAE prior samples (k-means of 1000, SPEC 6).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch

from learned.model import losses
from learned.model.augment import augment
from learned.model.batching import Batch, WindowSet
from learned.model.networks import Discriminator, Generator, config_dict
from learned.model.options import SamplingOptions
from learned.model.sampling import sample
from learned.model.train_config import TrainConfig
from learned.protocol.metrics import ade_fde


@dataclass
class Nets:
    G: Generator
    D: Discriminator
    opt_G: torch.optim.Optimizer
    opt_D: torch.optim.Optimizer


def build_nets(config: TrainConfig, device: torch.device | str = "cpu", seed: int = 0) -> Nets:
    """Fresh networks and optimizers; the initial weights depend on ``seed`` only (PyTorch initialises
    layers from its global RNG, so that is forked, seeded and restored around the construction)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        G = Generator(**config_dict(config.generator)).to(device)
        D = Discriminator(**config_dict(config.discriminator)).to(device)
    return Nets(G=G, D=D, opt_G=torch.optim.Adam(G.parameters(), lr=config.lr_g),
                opt_D=torch.optim.Adam(D.parameters(), lr=config.lr_d))


def _pick(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``x[idx[p], p]`` for ``x [k, P, ...]`` and ``idx [P]``."""
    return x[idx, torch.arange(x.shape[1], device=x.device)]


def _errors(out, future: torch.Tensor, ftraj_weight: float) -> torch.Tensor:
    err = losses.displacement_error(out.traj, future)
    if ftraj_weight:
        err = err + ftraj_weight * losses.displacement_error(out.ftraj, future)
    return err  # [k, P]


def train_step(nets: Nets, batch: Batch, config: TrainConfig, generator: torch.Generator) -> dict[str, float]:
    """One discriminator and one generator update on ``batch``; returns the loss terms (floats)."""
    G, D = nets.G, nets.D
    G.train()
    D.train()
    if config.rotate or config.mirror:
        batch = augment(batch, generator, rotate=config.rotate, mirror=config.mirror)
    k, P = config.samples, batch.num_peds
    goals = mu = logvar = None
    if config.goal_stage == "joint":
        goals, mu, logvar = G.sample_goals(batch, k, generator, posterior=True)
    noise = G.noise(k, P, generator, batch.X_rel, batch.window_of)
    g_goals = goals  # what the generator reads
    if G.cvae is not None and (config.generator_goals == "truth" or config.goal_stage == "separate"):
        g_goals = batch.g_r_GT.unsqueeze(0).expand(k, -1, -1)
    with torch.no_grad():
        full = G.run(batch, None if g_goals is None else g_goals.detach(), noise)
        idx = losses.best_of_k(_errors(full, batch.future, config.ftraj_weight), batch.window_of,
                               batch.num_windows, config.variety_mode)
    real_rel = batch.future_rel

    # Discriminator: real trajectories against sample 0.
    nets.opt_D.zero_grad(set_to_none=True)
    d_loss = losses.discriminator_loss(D(batch.X_rel, real_rel), D(batch.X_rel, full.rel[0]))
    d_loss.backward()
    if config.clip_grad > 0:
        torch.nn.utils.clip_grad_norm_(D.parameters(), config.clip_grad)
    nets.opt_D.step()

    # Generator: winners and sample 0 again, with autograd.
    zero = torch.zeros_like(idx)
    pair_goals = None
    if g_goals is not None:
        g = g_goals.detach() if config.detach_goals else g_goals
        pair_goals = torch.stack([_pick(g, idx), g[0]])
    pair = G.run(batch, pair_goals, torch.stack([_pick(noise, idx), _pick(noise, zero)]))
    ade_traj = losses.displacement_error(pair.traj[:1], batch.future)[0]  # [P], the winners
    ade_ftraj = losses.displacement_error(pair.ftraj[:1], batch.future)[0]
    err = ade_traj + config.ftraj_weight * ade_ftraj if config.ftraj_weight else ade_traj
    variety = losses.reduce_over_windows(err, batch.window_of, batch.num_windows, config.variety_reduction)
    for p in D.parameters():
        p.requires_grad_(False)
    try:
        adv = losses.adversarial_loss(D(batch.X_rel, pair.rel[1]))
    finally:
        for p in D.parameters():
            p.requires_grad_(True)
    total = config.lambda_adv * adv + config.lambda_variety * variety
    terms = {"d_loss": d_loss.item(), "g_adv": adv.item(), "g_variety": variety.item(),
             "best_ade": ade_traj.mean().item(), "best_fade": ade_ftraj.mean().item()}
    if goals is not None:
        kl = losses.kl_loss(mu, logvar)
        share = G.shared_windows(batch)
        goal = losses.goal_loss(goals, batch.g_r_GT, share, batch.num_windows)
        total = total + config.lambda_kl * kl + config.lambda_goal * goal
        terms.update(kl=kl.item(), goal=goal.item())
    nets.opt_G.zero_grad(set_to_none=True)
    total.backward()
    if config.clip_grad > 0:
        torch.nn.utils.clip_grad_norm_(G.parameters(), config.clip_grad)
    nets.opt_G.step()
    terms["g_total"] = total.item()
    return terms


def validate(G: Generator, data: WindowSet, config: TrainConfig, device: torch.device | str = "cpu") -> dict:
    """Scene-mode (and agent-mode) mADE/mFDE of ``config.val_samples`` direct samples, seed ``val_seed``,
    for both trajectories. Does not touch the training RNG."""
    gen = torch.Generator().manual_seed(config.val_seed)
    s = sample(G, data, SamplingOptions(config.val_samples, "direct"), generator=gen,
               rng=np.random.default_rng(config.val_seed), device=device)
    gt = data.tensors["future"].double().numpy()
    sse = data.seq_start_end
    ade, fde = ade_fde(s.traj, gt, sse, mode="scene")
    fade, ffde = ade_fde(s.ftraj, gt, sse, mode="scene")
    a_ade, a_fde = ade_fde(s.traj, gt, sse, mode="agent")
    return {"val_ade": ade, "val_fde": fde, "val_fade": fade, "val_ffde": ffde,
            "val_agent_ade": a_ade, "val_agent_fde": a_fde}


def selection_score(val: Mapping[str, float], select_on: str) -> float:
    """The validation number that picks the kept epoch: scene-mode mADE, agent-mode mADE or their mean."""
    if select_on == "scene":
        return val["val_ade"]
    if select_on == "agent":
        return val["val_agent_ade"]
    return 0.5 * (val["val_ade"] + val["val_agent_ade"])
