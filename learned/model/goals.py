"""Stage 1 of the two-stage recipe: the CVAE goal module trained as a model of its own.

Why a stage of its own: trained jointly with the generator through the paper's loss (a best-of-k goal error
and a KL term, no reconstruction), the CVAE posterior collapses (KL 0.01-0.3 nats) and its prior goals are
worse than the constant-velocity end point (docs/training.md). Here the goal module gets the loss of a
conditional VAE proper:

* **reconstruction**: squared error (m²) of one posterior sample ``z = μ + σ ε`` decoded into a goal;
* **KL with free bits**: ``max(KL, free_bits)`` (nats, mean over pedestrians), so that the optimiser does not
  spend capacity on squeezing the last nats out of a posterior that must carry information about the goal;
* **best of k prior samples** (optional, ``lambda_best``): ``min_k ‖g_k - g‖`` (m) over ``best_of`` goals
  decoded from the prior, the quantity the benchmark scores;

and, by default, the heading frame (``CVAEConfig.frame = "heading"``): the observed track relative to the
last position with x along the last displacement, the goal as an offset from the constant-velocity end
point. Mirror augmentation (a mirror about the world x axis, which is a mirror of the heading frame) doubles
the data; rotations change nothing in that frame.

`fit_goal_module` trains ``G.cvae`` in place, keeps the weights of the best epoch on validation (best-of-20
FDE of direct prior samples at unit latent scale), then chooses the test-time latent scale α (``test_variance``,
a variance) on validation k-means goal FDE, and returns the per-epoch log and the diagnostics of
`goal_diagnostics` for train-time reporting. Nothing here reads a test set.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np
import torch
from tqdm import tqdm

from learned.model import losses
from learned.model.augment import augment
from learned.model.batching import Batch, WindowSet
from learned.model.networks import GoalCVAE
from learned.protocol.metrics import ade_fde


@dataclass(frozen=True)
class GoalTrainConfig:
    """Stage 1 (the goal module alone). Defaults measured on the zara1 validation set (docs/training.md)."""

    epochs: int = 40  # zara1: validation 0.435 m at epoch 8, 0.432 m at epoch 47
    patience: int = 8  # epochs without a better validation best-of-20 goal FDE
    lambda_best: float = 0.0  # weight of the best-of-k prior goal error (m); 0: off (9x cheaper steps)
    batch_size: int = 256  # pedestrians per batch, whole windows
    lr: float = 1e-3
    free_bits: float = 2.0  # nats: the KL term is max(KL, free_bits)
    lambda_kl: float = 1.0
    best_of: int = 8
    mirror: bool = True
    rotate: bool = False  # the heading frame is rotation invariant; useful only with frame="first"
    val_samples: int = 20
    # Test-time latent scales tried on validation (standard deviations of z; α = σ²).
    scales: tuple[float, ...] = (0.6, 0.8, 1.0, 1.2, 1.4)
    scale_peds: int = 600  # validation pedestrians of the latent-scale choice (1000 goals each: ~20 s per scale)
    n_candidates: int = 1000  # k-means candidates of the latent-scale choice (as the evaluation)

    def __post_init__(self) -> None:
        object.__setattr__(self, "scales", tuple(float(s) for s in self.scales))
        for name in ("epochs", "batch_size", "best_of", "val_samples", "scale_peds", "n_candidates"):
            if getattr(self, name) < 1:
                raise ValueError(f"goal_train.{name} must be >= 1, got {getattr(self, name)}")
        if not self.scales or min(self.scales) <= 0:
            raise ValueError(f"goal_train.scales must be positive, got {self.scales}")
        if self.patience < 0 or self.free_bits < 0 or self.lambda_best < 0 or self.lambda_kl < 0:
            raise ValueError("goal_train: patience, free_bits, lambda_best and lambda_kl must be >= 0")


# ------------------------------------------------------------------------------------------------ loss
def goal_step_loss(cvae: GoalCVAE, batch: Batch, config: GoalTrainConfig, generator: torch.Generator
                   ) -> tuple[torch.Tensor, dict[str, float]]:
    """The stage-1 loss of one batch (the module in training mode) and its terms."""
    X_r, g = batch.X_r, batch.g_r_GT
    P = X_r.shape[0]
    mu, logvar = cvae.encode(X_r, g)
    d = mu.shape[1]
    eps = torch.randn(1, P, d, generator=generator)
    z_post = mu.unsqueeze(0) + torch.exp(0.5 * logvar).unsqueeze(0) * eps
    n_prior = config.best_of if config.lambda_best > 0 else 0
    z = z_post if not n_prior else torch.cat([z_post, torch.randn(n_prior, P, d, generator=generator)])
    # One decoder pass over posterior and prior rows: its batch norm sees one batch.
    goals = cvae.decode(X_r, z)  # [1 + n_prior, P, 2]
    recon = ((goals[0] - g) ** 2).sum(-1).mean()
    kl = losses.kl_loss(mu, logvar)
    loss = recon + config.lambda_kl * torch.clamp(kl, min=config.free_bits)
    terms = {"recon": recon.item(), "kl": kl.item()}
    if n_prior:
        best = losses.goal_loss(goals[1:], g)
        loss = loss + config.lambda_best * best
        terms["best_of_k"] = best.item()
    terms["loss"] = loss.item()
    return loss, terms


# ----------------------------------------------------------------------------------------- diagnostics
def _fde(goals: np.ndarray, truth: np.ndarray, seq_start_end: np.ndarray) -> tuple[float, float]:
    """Best-of-k goal error (m), agent mode and scene mode: the benchmark's mFDE of one-step "trajectories"."""
    return tuple(ade_fde(goals[:, :, None], truth[:, None], seq_start_end, mode=m)[1] for m in ("agent", "scene"))


def prior_goals(cvae: GoalCVAE, X_r: torch.Tensor, k: int, scale: float, generator: torch.Generator,
                window_of: torch.Tensor | None = None) -> np.ndarray:
    """``[k, P, 2]`` prior goals with latent standard deviation ``scale``, through `GoalCVAE.sample_prior`
    (eval mode: the decoder runs in row chunks; k·P rows at once would need gigabytes of activations)."""
    with torch.no_grad():
        return cvae.sample_prior(X_r, k, generator, window_of=window_of, scale=scale).double().numpy()


def goal_diagnostics(cvae: GoalCVAE, data: WindowSet, *, scale: float = 1.0, samples: int = 20, seed: int = 0,
                     kmeans_candidates: int = 0, max_peds: int | None = None) -> dict[str, float]:
    """What the goal module is worth on ``data`` (metres unless stated), beside the constant-velocity goal.

    ``fde_direct_agent/scene``: best of ``samples`` prior goals; ``fde_kmeans_agent/scene`` (when
    ``kmeans_candidates``): best of the ``samples`` k-means centres of that many candidates; ``single``: the
    error of one prior goal; ``mean_goal``: of the mean of the samples; ``spread``: mean distance of the
    samples from their mean; ``kl`` (nats) and ``recon_mu`` (the error at z = μ) of the posterior;
    ``cv_end``: the constant-velocity end point's error; ``cvm_s_agent/scene``: CVM-S-20's FDE.
    """
    from learned.protocol.baselines import cvm_s
    from learned.model.sampling import cluster

    was = cvae.training
    cvae.eval()
    try:
        P = data.num_peds if max_peds is None else min(max_peds, data.num_peds)
        # Whole windows only, so that scene mode is well defined on a prefix.
        sse = data.seq_start_end
        stop = int(sse[np.searchsorted(sse[:, 1], P, side="right") - 1, 1]) if P < data.num_peds else P
        stop = max(stop, int(sse[0, 1]))
        batch = data.peds(0, stop)
        X_r, g = batch.X_r, batch.g_r_GT
        truth = g.double().numpy()
        sse_b = batch.seq_start_end.numpy()
        gen = torch.Generator().manual_seed(seed)
        goals = prior_goals(cvae, X_r, samples, scale, gen)
        out = {"peds": float(stop)}
        out["fde_direct_agent"], out["fde_direct_scene"] = _fde(goals, truth, sse_b)
        err = np.linalg.norm(goals - truth[None], axis=-1)
        out["single"] = float(err[0].mean())
        mean = goals.mean(0)
        out["mean_goal"] = float(np.linalg.norm(mean - truth, axis=-1).mean())
        out["spread"] = float(np.linalg.norm(goals - mean[None], axis=-1).mean())
        if kmeans_candidates:
            cand = prior_goals(cvae, X_r, kmeans_candidates, scale, gen)
            centres = cluster(cand, samples, np.random.default_rng(seed))
            out["fde_kmeans_agent"], out["fde_kmeans_scene"] = _fde(centres, truth, sse_b)
        with torch.no_grad():
            mu, logvar = cvae.encode(X_r, g)
            out["kl"] = float(losses.kl_loss(mu, logvar))
            rec = cvae.decode(X_r, mu.unsqueeze(0))[0].double().numpy()
        out["recon_mu"] = float(np.linalg.norm(rec - truth, axis=-1).mean())
        last = X_r[:, -1].double().numpy()
        v = (X_r[:, -1] - X_r[:, -2]).double().numpy()
        L = cvae.config.pred_len
        out["cv_end"] = float(np.linalg.norm(last + L * v - truth, axis=-1).mean())
        # CVM-S-20 on relative coordinates (the goal is the last predicted position).
        obs = X_r.double().numpy()
        cs = cvm_s(obs, samples, np.random.default_rng(seed), pred_len=L)[:, :, -1]  # [k, P, 2]
        out["cvm_s_agent"], out["cvm_s_scene"] = _fde(cs, truth, sse_b)
        return out
    finally:
        cvae.train(was)


# ------------------------------------------------------------------------------------------------ fit
@dataclass
class GoalFit:
    """The result of `fit_goal_module`: per-epoch log rows, the best epoch, the chosen latent scale (σ; the
    config's ``test_variance`` is σ²), the validation scores of every scale tried, the final validation
    diagnostics and the seconds spent."""

    history: list[dict]
    best_epoch: int
    scale: float
    scale_scores: dict[str, dict[str, float]]
    diagnostics: dict[str, float]
    seconds: float


def fit_goal_module(cvae: GoalCVAE, train_set: WindowSet, val_set: WindowSet, config: GoalTrainConfig,
                    seed: int = 0, progress: bool = True) -> GoalFit:
    """Train ``cvae`` in place (stage 1), keep its best epoch and set its ``test_variance``; see the module
    docstring. Deterministic for a given seed and thread count."""
    t0 = time.perf_counter()
    gen = torch.Generator().manual_seed(seed + 1_000_003)  # a stream of its own, not the generator stage's
    opt = torch.optim.Adam(cvae.parameters(), lr=config.lr)
    best_state, best, best_epoch, history = None, math.inf, 0, []
    steps = len(train_set.pack(np.arange(train_set.num_windows), config.batch_size))
    bar = tqdm(total=config.epochs * steps, desc="goal module", unit="step", disable=not progress,
               dynamic_ncols=True)
    try:
        for epoch in range(1, config.epochs + 1):
            cvae.train()
            sums: dict[str, float] = {}
            order = train_set.epoch_order(gen)
            groups = train_set.pack(order, config.batch_size)
            for grp in groups:
                batch = train_set.select_windows(grp)
                if config.mirror or config.rotate:
                    batch = augment(batch, gen, rotate=config.rotate, mirror=config.mirror)
                loss, terms = goal_step_loss(cvae, batch, config, gen)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                for key, v in terms.items():
                    sums[key] = sums.get(key, 0.0) + v
                bar.update(1)
            val = goal_diagnostics(cvae, val_set, samples=config.val_samples)
            row = {"epoch": epoch, **{k: v / len(groups) for k, v in sorted(sums.items())},
                   "val_fde_direct_agent": val["fde_direct_agent"], "val_fde_direct_scene": val["fde_direct_scene"],
                   "val_kl": val["kl"], "val_recon_mu": val["recon_mu"], "seconds": time.perf_counter() - t0}
            history.append(row)
            bar.set_postfix_str(f"ep {epoch} kl {row['kl']:.2f} val {val['fde_direct_agent']:.3f}", refresh=False)
            if val["fde_direct_agent"] < best:
                best, best_epoch = val["fde_direct_agent"], epoch
                best_state = {k: v.detach().clone() for k, v in cvae.state_dict().items()}
            if config.patience and epoch - best_epoch >= config.patience:
                break
    finally:
        bar.close()
    cvae.load_state_dict(best_state)
    cvae.eval()
    scores, diags = choose_scale(cvae, val_set, config)
    scale = min(scores, key=lambda s: scores[s]["fde_kmeans_agent"])
    set_test_scale(cvae, float(scale))
    diag = diags[scale]
    return GoalFit(history=history, best_epoch=best_epoch, scale=float(scale),
                   scale_scores={str(s): v for s, v in scores.items()}, diagnostics=diag,
                   seconds=time.perf_counter() - t0)


def choose_scale(cvae: GoalCVAE, val_set: WindowSet, config: GoalTrainConfig
                 ) -> tuple[dict[float, dict[str, float]], dict[float, dict[str, float]]]:
    """Validation k-means goal FDE (agent and scene mode) for every latent scale of ``config.scales``, and
    the full `goal_diagnostics` of each."""
    scores, diags = {}, {}
    for s in config.scales:
        d = diags[s] = goal_diagnostics(cvae, val_set, scale=s, samples=config.val_samples,
                                        kmeans_candidates=config.n_candidates, max_peds=config.scale_peds)
        scores[s] = {k: d[k] for k in ("fde_kmeans_agent", "fde_kmeans_scene", "fde_direct_agent")}
    return scores, diags


def set_test_scale(cvae: GoalCVAE, scale: float) -> None:
    """Set the test-time latent standard deviation (``test_variance = scale²``)."""
    cvae.config = replace(cvae.config, test_variance=scale * scale)


def history_columns(history: Sequence[dict]) -> list[str]:
    keys: list[str] = []
    for row in history:
        keys += [k for k in row if k not in keys]
    return keys
