"""Training of SoFGAN on one leave-one-out split (paper "Implementation Details"; SPEC 6).

`train` runs epochs over the split's training pedestrian-windows in batches of about 256 (whole windows),
validates after every epoch (scene-mode mADE/mFDE of 20 direct samples with a fixed seed), keeps the best
generator on validation as ``generator.safetensors``, writes ``log.csv`` and ``curves.png``, and saves a
training state every ``checkpoint_every_s`` seconds and at every epoch end so that ``resume=True`` continues an
interrupted run exactly (same weights, optimizer moments, RNG stream, batch order and logs as an
uninterrupted run with the same thread count).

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

import csv
import json
import math
import platform
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from learned.model import losses
from learned.model.augment import augment
from learned.model.batching import Batch, WindowSet
from learned.model.checkpoint import (GENERATOR_FILE, STATE_FILE, WEIGHTS_ROOT, load_training_state, save_generator,
                                      save_training_state)
from learned.model.goals import GoalTrainConfig, fit_goal_module, history_columns, set_test_scale
from learned.model.networks import Discriminator, DiscriminatorConfig, Generator, GeneratorConfig, config_dict
from learned.model.options import SamplingOptions
from learned.model.sampling import sample
from learned.model.threads import torch_threads
from learned.protocol.metrics import ade_fde

VARIANTS = ("sofgan", "paper", "wo1", "wo2", "noforce")
LOG_FILE = "log.csv"
GOAL_STAGE_FILE = "goal_stage.safetensors"  # stage 1's goal module (goal_stage="separate")
GOAL_LOG_FILE = "goal_log.csv"
GOAL_REPORT_FILE = "goal_stage.json"  # its best epoch, latent scale and validation diagnostics
CURVES_FILE = "curves.png"


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on besides the data, the seed and the thread count."""

    epochs: int = 12  # with patience: ~25-35 min per split on a busy 2-core VM (docs/training.md)
    batch_size: int = 256  # pedestrians per batch, whole windows (paper)
    lr_g: float = 5e-4  # paper
    lr_d: float = 5e-4  # paper
    samples: int = 20  # k of the variety loss (paper)
    lambda_adv: float = 1.0  # weight of the generator's adversarial loss (paper: 1)
    lambda_variety: float = 0.5  # λ1, paper
    lambda_kl: float = 1.0  # λ2, paper
    lambda_goal: float = 0.5  # λ3, paper
    ftraj_weight: float = 1.0  # weight of the fSoFGAN trajectory's error in the variety loss (ours)
    variety_mode: Literal["scene", "agent"] = "scene"  # best sample per window, as the evaluation
    variety_reduction: Literal["window_sum", "mean"] = "window_sum"  # Social GAN's: sum of window means
    detach_goals: bool = False  # True: the variety loss does not train the CVAE through its goals
    generator_goals: Literal["cvae", "truth"] = "cvae"  # goals the generator reads in training (see train_step)
    goal_stage: Literal["joint", "separate"] = "joint"  # "separate": the two-stage recipe (module docstring)
    select_on: Literal["scene", "agent", "mean"] = "scene"  # validation mADE that picks the kept epoch
    rotate: bool = True  # augmentation (off in M(w/o2))
    mirror: bool = True
    clip_grad: float = 0.0  # max gradient norm per network; 0 = no clipping
    val_samples: int = 20
    val_seed: int = 0
    patience: int = 5  # stop after this many epochs without a better validation mADE; 0 = run all epochs
    checkpoint_every_s: float = 180.0  # plus at every epoch end
    min_peds: int = 1  # windows of the training data (SPEC 4)
    obstacles: Literal["mask", "map", "none"] = "mask"  # scene obstacles of the features
    generator: GeneratorConfig = field(default_factory=GeneratorConfig)
    discriminator: DiscriminatorConfig = field(default_factory=DiscriminatorConfig)
    goal_train: GoalTrainConfig = field(default_factory=GoalTrainConfig)  # stage 1 of goal_stage="separate"

    def __post_init__(self) -> None:
        if isinstance(self.goal_train, dict):
            object.__setattr__(self, "goal_train", GoalTrainConfig(**self.goal_train))
        if self.goal_stage not in ("joint", "separate"):
            raise ValueError(f"goal_stage must be 'joint' or 'separate', got {self.goal_stage!r}")
        if self.select_on not in ("scene", "agent", "mean"):
            raise ValueError(f"select_on must be 'scene', 'agent' or 'mean', got {self.select_on!r}")
        if isinstance(self.generator, dict):
            object.__setattr__(self, "generator", GeneratorConfig(**self.generator))
        if isinstance(self.discriminator, dict):
            object.__setattr__(self, "discriminator", DiscriminatorConfig(**self.discriminator))
        for name in ("epochs", "batch_size", "samples", "val_samples"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.variety_reduction not in ("window_sum", "mean"):
            raise ValueError(f"variety_reduction must be 'window_sum' or 'mean', got {self.variety_reduction!r}")
        if self.generator_goals not in ("cvae", "truth"):
            raise ValueError(f"generator_goals must be 'cvae' or 'truth', got {self.generator_goals!r}")
        if self.patience < 0:
            raise ValueError(f"patience must be >= 0, got {self.patience}")
        if self.variety_mode not in ("scene", "agent"):
            raise ValueError(f"variety_mode must be 'scene' or 'agent', got {self.variety_mode!r}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base: TrainConfig | None = None) -> TrainConfig:
        """``base`` (default: the defaults) with the fields of ``data`` replaced; nested ``generator``,
        ``generator.cvae`` and ``discriminator`` dicts replace only the keys they give."""
        base = base if base is not None else cls()
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown TrainConfig field(s) {unknown}")
        merged = _merge(asdict(base), dict(data))
        return cls(**merged)


def _merge(base: dict, update: Mapping) -> dict:
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            unknown = sorted(set(value) - set(base[key]))
            if unknown:
                raise ValueError(f"unknown field(s) {unknown} in {key!r}")
            out[key] = _merge(base[key], value)
        else:
            out[key] = value
    return out


def variant_config(name: str) -> TrainConfig:
    """The model variants of the paper's ablation, and one without any force input.

    * ``sofgan``: CVAE goals, augmentation (the paper's SoFGAN);
    * ``wo1``: M(w/o1), no CVAE: the goal force ``f_goal`` is the goal input;
    * ``wo2``: M(w/o2), M(w/o1) without augmentation;
    * ``noforce``: ``sofgan`` without the force inputs ``R_p`` and ``F_total_obs``: the same goal module
      (which reads no forces) and a generator that reads only ``X_rel`` and its goal, to measure what the
      social-force inputs bring to the model we ship.
    """
    base = TrainConfig()
    g = base.generator
    if name == "paper":
        return base
    if name == "sofgan":
        return two_stage_config()
    if name == "wo1":
        return replace(base, generator=replace(g, goal_input="force"))
    if name == "wo2":
        return replace(base, generator=replace(g, goal_input="force"), rotate=False, mirror=False)
    if name == "noforce":
        two = two_stage_config()
        return replace(two, generator=replace(two.generator, use_bins=False, use_total_force=False))
    raise ValueError(f"unknown variant {name!r}; known: {VARIANTS}")


def two_stage_config() -> TrainConfig:
    """The default SoFGAN recipe (docs/training.md): stage 1 trains the goal CVAE alone (heading frame, a
    reconstruction term, free bits; `learned.model.goals`), stage 2 trains the generator on true goals, its output
    a correction to the constant-acceleration path that ends on the goal (``goal_path="pinned"``), with the
    best of k chosen per pedestrian, and keeps the epoch with the best mean of the scene- and agent-mode
    validation mADE (goals from the trained prior, as at test time)."""
    base = TrainConfig()
    # θ_d (256, 256) instead of the paper's (1024, 512, 1024): 8x cheaper per goal (k-means decodes 1000 goals
    # per pedestrian), and as good on validation (zara1 best-of-20 goal FDE 0.425 m vs 0.430 m).
    cvae = replace(base.generator.cvae, frame="heading", decoder_dims=(256, 256))
    g = replace(base.generator, goal_path="pinned", cvae=cvae)
    # samples=1: with the true goal and the best of 20 noise draws the generator learns corrections that
    # spread around the truth; at test time, paired with 20 imperfect goals, they only add error (zara1 and
    # eth validation mADE rose from 0.460/0.411 at epoch 0, the bare path, to 0.512/0.452 after one epoch).
    # One draw makes the variety loss the plain error of the path to the true goal: the expected correction.
    # lambda_adv=0.05: with the paper's 1 the discriminator wins (its loss fell to 0.67 within 3 epochs) and
    # the generator trades path error for realism: its training error with the true goal rose from 0.136 to
    # 0.180 m on zara1 while validation stayed at the bare path's. The path error now dominates ~100:1.
    return replace(base, generator=g, goal_stage="separate", generator_goals="truth", variety_mode="agent",
                   select_on="mean", samples=1, lambda_adv=0.05, epochs=14, patience=4)


def default_out_dir(scene: str, variant: str = "sofgan") -> Path:
    """``learned/weights/<scene>`` for SoFGAN, ``learned/weights/<variant>/<scene>`` for the others."""
    return WEIGHTS_ROOT / scene if variant == "sofgan" else WEIGHTS_ROOT / variant / scene


# --------------------------------------------------------------------------------------------- one step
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


# ------------------------------------------------------------------------------------------------ train
@dataclass
class TrainResult:
    """What `train` leaves behind: the folder, the finished epochs, the best epoch and its validation
    numbers, the history rows (one per epoch) and whether the run stopped early (``max_steps``)."""

    out_dir: Path
    epochs_done: int
    best_epoch: int
    best_val_ade: float
    history: list[dict]
    interrupted: bool
    seconds: float


@dataclass
class _State:
    epoch: int = 0  # epochs finished
    step_in_epoch: int = 0  # batches of the current epoch done
    global_step: int = 0
    order: np.ndarray | None = None  # the current epoch's window order
    sums: dict = field(default_factory=dict)  # loss sums of the current epoch
    epoch_seconds: float = 0.0  # time spent in the current epoch so far (also across a resume)
    history: list = field(default_factory=list)
    best_epoch: int = -1
    best_val_ade: float = math.inf


def _save_state(path: Path, nets: Nets, gen: torch.Generator, st: _State, config: TrainConfig, scene: str,
                seed: int) -> None:
    tensors = {"rng": gen.get_state()}
    if st.order is not None:
        tensors["order"] = torch.from_numpy(st.order)
    meta = {"epoch": st.epoch, "step_in_epoch": st.step_in_epoch, "global_step": st.global_step,
            "sums": st.sums, "epoch_seconds": st.epoch_seconds, "history": st.history,
            "best_epoch": st.best_epoch, "best_val_ade": st.best_val_ade if math.isfinite(st.best_val_ade) else None,
            "config": config_dict(config), "scene": scene, "seed": seed}
    save_training_state(path, {"G": nets.G, "D": nets.D}, {"G": nets.opt_G, "D": nets.opt_D}, tensors, meta)


def _load_state(path: Path, nets: Nets, gen: torch.Generator) -> tuple[_State, dict]:
    extra, meta = load_training_state(path, {"G": nets.G, "D": nets.D}, {"G": nets.opt_G, "D": nets.opt_D})
    gen.set_state(extra["rng"])
    st = _State(epoch=meta["epoch"], step_in_epoch=meta["step_in_epoch"], global_step=meta["global_step"],
                order=extra["order"].numpy() if "order" in extra else None, sums=meta["sums"],
                epoch_seconds=meta["epoch_seconds"], history=meta["history"], best_epoch=meta["best_epoch"],
                best_val_ade=math.inf if meta["best_val_ade"] is None else meta["best_val_ade"])
    return st, meta


def saved_config(out_dir: str | Path) -> TrainConfig:
    """The config of the training state in ``out_dir`` (for resuming without restating it)."""
    from learned.model.checkpoint import read_training_meta

    return TrainConfig(**read_training_meta(Path(out_dir) / STATE_FILE)["config"])


def load_data(scene: str, config: TrainConfig, data_root: str | Path | None = None) -> tuple[WindowSet, WindowSet]:
    """Training and validation windows of ``scene`` (cached features; ``data_root``: the trajectories' folder,
    default `learned.protocol.data.data_root`)."""
    kw = dict(min_peds=config.min_peds, obstacles=config.obstacles, n_bins=config.generator.n_bins,
              data_root=data_root)
    return WindowSet.from_split(scene, "train", **kw), WindowSet.from_split(scene, "val", **kw)


def train(
    scene: str,
    config: TrainConfig | None = None,
    out_dir: str | Path | None = None,
    resume: bool = False,
    seed: int = 0,
    threads: int = 2,
    progress: bool = True,
    *,
    device: torch.device | str = "cpu",
    max_steps: int | None = None,
    data: tuple[WindowSet, WindowSet] | None = None,
    overwrite: bool = False,
    stage: Literal["both", "goal", "generator"] = "both",
    data_root: str | Path | None = None,
) -> TrainResult:
    """Train SoFGAN on ``scene``'s leave-one-out split.

    Args:
        scene: the test scene (training uses ``<scene>/train``, validation ``<scene>/val``).
        config: the run's config (default `TrainConfig()`); with ``resume`` and None, the saved one.
        out_dir: output folder (default `default_out_dir`): ``generator.safetensors`` (best on validation),
            ``state.safetensors`` (to resume), ``log.csv``, ``curves.png``.
        resume: continue from ``out_dir/state.safetensors`` (ValueError if the config differs).
        seed: seeds the one torch generator behind the batch order, augmentation, latents and noise.
        threads: torch threads during training (restored afterwards).
        progress: a tqdm bar on stderr.
        device: where the networks run.
        max_steps: stop (after saving the state) once this many optimizer steps are done in total, as an
            interruption would; None runs all epochs.
        data: (train, val) windows instead of loading ``scene`` (tests; `load_data` with another data folder).
        overwrite: start afresh even though ``out_dir`` holds a training state (otherwise a ValueError:
            an hours-long run is not thrown away by a forgotten ``--resume``).
        stage: ``"goal"`` stops after stage 1 of ``goal_stage="separate"`` (the goal module, kept in
            ``goal_stage.safetensors``, which a later run of both stages reuses instead of retraining it);
            ``"generator"`` requires that file and trains stage 2 only; ``"both"`` does what is missing.
        data_root: the ETH/UCY folder the split is read from (default `learned.protocol.data.data_root`).
    """
    with torch_threads(threads):
        return _train(scene, config, out_dir, resume, seed, progress, device, max_steps, data, overwrite, stage,
                      data_root)


def _train(scene: str, config: TrainConfig | None, out_dir: str | Path | None, resume: bool, seed: int,
           progress: bool, device: torch.device | str, max_steps: int | None,
           data: tuple[WindowSet, WindowSet] | None, overwrite: bool, stage: str,
           data_root: str | Path | None = None) -> TrainResult:
    from tqdm import tqdm

    t_start = time.perf_counter()
    out = Path(out_dir) if out_dir is not None else default_out_dir(scene)
    state_path = out / STATE_FILE
    if resume and not state_path.is_file():
        raise ValueError(f"nothing to resume: no {state_path}")
    if not resume and state_path.is_file() and not overwrite:
        raise ValueError(f"{state_path} exists: resume it (--resume), or start afresh with --overwrite "
                         "or another --out")
    if config is None:
        config = saved_config(out) if resume else TrainConfig()
    train_set, val_set = data if data is not None else load_data(scene, config, data_root)
    nets = build_nets(config, device, seed)
    gen = torch.Generator().manual_seed(seed)
    st = _State()
    if resume:
        st, meta = _load_state(state_path, nets, gen)
        if replace(TrainConfig(**meta["config"]), epochs=config.epochs) != config:
            raise ValueError(f"{state_path} was trained with another config; resume with that one "
                             "(only epochs may change)")
        if meta["seed"] != seed:
            raise ValueError(f"{state_path} was trained with seed {meta['seed']}, not {seed}")
    else:
        out.mkdir(parents=True, exist_ok=True)
    if config.goal_stage == "separate" and nets.G.cvae is not None:
        if stage == "generator" and not (out / GOAL_STAGE_FILE).is_file():
            raise ValueError(f"stage='generator' needs stage 1's {out / GOAL_STAGE_FILE}; train it with "
                             "stage='goal' (or both stages)")
        _goal_stage(nets.G, train_set, val_set, config, out, seed, progress)
        if stage == "goal":
            return TrainResult(out_dir=out, epochs_done=st.epoch, best_epoch=st.best_epoch,
                               best_val_ade=st.best_val_ade, history=list(st.history), interrupted=False,
                               seconds=time.perf_counter() - t_start)
        if not st.history:  # the untrained generator (the constant-acceleration path) is a candidate too
            _validate_into(nets, val_set, config, st, out, scene, seed, device, epoch=0)
            _save_state(state_path, nets, gen, st, config, scene, seed)
    elif stage != "both":
        raise ValueError(f"stage={stage!r} needs goal_stage='separate' and a CVAE")
    steps_per_epoch = len(train_set.pack(np.arange(train_set.num_windows), config.batch_size))
    bar = tqdm(total=config.epochs * steps_per_epoch, initial=min(st.global_step, config.epochs * steps_per_epoch),
               desc=f"train {scene}", unit="step", disable=not progress, dynamic_ncols=True)
    last_ckpt = time.perf_counter()
    interrupted = False
    try:
        while st.epoch < config.epochs and not _out_of_patience(st, config):
            if st.order is None:
                st.order = train_set.epoch_order(gen)
                st.step_in_epoch, st.sums, st.epoch_seconds = 0, {}, 0.0
            groups = train_set.pack(st.order, config.batch_size)
            t_epoch = time.perf_counter()
            for i in range(st.step_in_epoch, len(groups)):
                if max_steps is not None and st.global_step >= max_steps:
                    interrupted = True
                    break
                terms = train_step(nets, train_set.select_windows(groups[i]).to(device), config, gen)
                for key, v in terms.items():
                    st.sums[key] = st.sums.get(key, 0.0) + v
                st.step_in_epoch, st.global_step = i + 1, st.global_step + 1
                bar.update(1)
                bar.set_postfix_str(_postfix(st, terms), refresh=False)
                if time.perf_counter() - last_ckpt >= config.checkpoint_every_s:
                    st.epoch_seconds += time.perf_counter() - t_epoch
                    t_epoch = time.perf_counter()
                    _save_state(state_path, nets, gen, st, config, scene, seed)
                    last_ckpt = time.perf_counter()
            st.epoch_seconds += time.perf_counter() - t_epoch
            if interrupted:
                break
            _finish_epoch(nets, val_set, config, st, out, scene, seed, device)
            _save_state(state_path, nets, gen, st, config, scene, seed)
            last_ckpt = time.perf_counter()
            bar.set_postfix_str(_postfix(st, {}), refresh=True)
    finally:
        bar.close()
    if interrupted:
        _save_state(state_path, nets, gen, st, config, scene, seed)
    return TrainResult(out_dir=out, epochs_done=st.epoch, best_epoch=st.best_epoch, best_val_ade=st.best_val_ade,
                       history=list(st.history), interrupted=interrupted, seconds=time.perf_counter() - t_start)


def _out_of_patience(st: _State, config: TrainConfig) -> bool:
    """Early stopping: ``config.patience`` finished epochs since the best validation mADE."""
    return config.patience > 0 and st.best_epoch >= 0 and st.epoch - st.best_epoch >= config.patience


def _postfix(st: _State, terms: Mapping[str, float]) -> str:
    parts = [f"ep {st.epoch + 1 if terms else st.epoch}"]
    parts += [f"{k} {v:.3f}" for k, v in terms.items() if k not in ("g_total", "best_fade")]
    if st.history:
        h = st.history[-1]
        parts.append(f"val {h['val_ade']:.3f}/{h['val_fde']:.3f}")
    return " ".join(parts)


def selection_score(val: Mapping[str, float], select_on: str) -> float:
    """The validation number that picks the kept epoch: scene-mode mADE, agent-mode mADE or their mean."""
    if select_on == "scene":
        return val["val_ade"]
    if select_on == "agent":
        return val["val_agent_ade"]
    return 0.5 * (val["val_ade"] + val["val_agent_ade"])


def _finish_epoch(nets: Nets, val_set: WindowSet, config: TrainConfig, st: _State, out: Path, scene: str,
                  seed: int, device) -> None:
    _validate_into(nets, val_set, config, st, out, scene, seed, device, epoch=st.epoch + 1)
    st.epoch += 1
    st.order = None
    _write_log(out, st.history)
    _plot(out, st.history)


def _validate_into(nets: Nets, val_set: WindowSet, config: TrainConfig, st: _State, out: Path, scene: str,
                   seed: int, device, epoch: int) -> None:
    """Validate, append the log row of ``epoch`` and keep the generator when it is the best so far."""
    t0 = time.perf_counter()
    val = validate(nets.G, val_set, config, device)
    n = max(st.step_in_epoch, 1)
    row = {"epoch": epoch, "step": st.global_step, "train_seconds": round(st.epoch_seconds, 3),
           "val_seconds": round(time.perf_counter() - t0, 3)}
    row.update({k: v / n for k, v in sorted(st.sums.items())})
    row.update(val)
    st.history.append(row)
    score = selection_score(val, config.select_on)
    if score < st.best_val_ade:
        st.best_val_ade, st.best_epoch = score, epoch
        meta = {"scene": scene, "epoch": epoch, "step": st.global_step, "seed": seed,
                "obstacles": config.obstacles, "min_peds": config.min_peds, "validation": val,
                "train_config": config_dict(config), "torch": torch.__version__, "python": platform.python_version()}
        goal_report = out / GOAL_REPORT_FILE
        if config.goal_stage == "separate" and goal_report.is_file():
            meta["goal_stage"] = json.loads(goal_report.read_text(encoding="utf-8"))
        save_generator(out / GENERATOR_FILE, nets.G, meta)


def _goal_stage(G: Generator, train_set: WindowSet, val_set: WindowSet, config: TrainConfig, out: Path,
                seed: int, progress: bool) -> None:
    """Stage 1: fit ``G.cvae`` alone (or load the fit of an earlier run), then freeze it and record its
    test-time latent scale in ``G.config``."""
    from safetensors.torch import load_file, save_file
    from tqdm import tqdm

    path = out / GOAL_STAGE_FILE
    if path.is_file():
        G.cvae.load_state_dict(load_file(str(path)), strict=True)
        report = json.loads((out / GOAL_REPORT_FILE).read_text(encoding="utf-8"))
        set_test_scale(G.cvae, report["scale"])
    else:
        fit = fit_goal_module(G.cvae, train_set, val_set, config.goal_train, seed=seed, progress=progress)
        report = {"best_epoch": fit.best_epoch, "epochs": len(fit.history), "scale": fit.scale,
                  "test_variance": fit.scale ** 2, "scale_scores": fit.scale_scores,
                  "validation": fit.diagnostics, "seconds": round(fit.seconds, 1)}
        _write_rows(out / GOAL_LOG_FILE, fit.history)
        tmp = out / f".{GOAL_REPORT_FILE}.tmp"
        tmp.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        tmp.replace(out / GOAL_REPORT_FILE)
        save_file({k: v.contiguous() for k, v in G.cvae.state_dict().items()}, str(path))
        if progress:
            d = fit.diagnostics
            tqdm.write(f"goal module: best epoch {fit.best_epoch}/{len(fit.history)}, latent scale {fit.scale}; "
                       f"validation goal FDE k-means {d['fde_kmeans_agent']:.3f} (agent) / "
                       f"{d['fde_kmeans_scene']:.3f} (scene), best of 20 {d['fde_direct_agent']:.3f}, one sample "
                       f"{d['single']:.3f}, constant velocity {d['cv_end']:.3f}, CVM-S-20 {d['cvm_s_agent']:.3f} m; "
                       f"KL {d['kl']:.2f} nats; {fit.seconds:.0f} s")
    G.cvae.eval()
    for p in G.cvae.parameters():
        p.requires_grad_(False)
    G.config = replace(G.config, cvae=G.cvae.config)


LOG_COLUMNS = ("epoch", "step", "train_seconds", "val_seconds", "d_loss", "g_adv", "g_variety", "best_ade",
               "best_fade", "kl", "goal", "g_total", "val_ade", "val_fde", "val_fade", "val_ffde", "val_agent_ade", "val_agent_fde")


def _write_log(out: Path, history: list[dict]) -> None:
    present = {k for row in history for k in row}
    _write_rows(out / LOG_FILE, history, [k for k in LOG_COLUMNS if k in present] + sorted(present - set(LOG_COLUMNS)))


def _write_rows(path: Path, rows: list[dict], keys: list[str] | None = None) -> None:
    """``rows`` as a CSV file, written to a temporary file first (an interruption leaves the old one)."""
    keys = keys if keys is not None else history_columns(rows)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def _plot(out: Path, history: list[dict]) -> None:
    from matplotlib.figure import Figure  # not pyplot: no backend chosen for the whole process

    ep = [r["epoch"] for r in history]
    fig = Figure(figsize=(11, 4))
    a, b = fig.subplots(1, 2)
    for key in ("d_loss", "g_adv", "g_variety", "kl", "goal"):
        if any(key in r for r in history):  # an epoch-0 row (before training) has no losses
            a.plot(ep, [r.get(key, math.nan) for r in history], marker=".", label=key)
    a.set_xlabel("epoch")
    a.set_title("training losses (epoch means)")
    a.legend()
    for key, style in (("val_ade", "-"), ("val_fde", "-"), ("val_fade", "--"), ("val_ffde", "--")):
        b.plot(ep, [r[key] for r in history], style, marker=".", label=key)
    b.set_xlabel("epoch")
    b.set_ylabel("m")
    b.set_title("validation, scene mode, 20 direct samples")
    b.legend()
    fig.tight_layout()
    tmp = out / f".{CURVES_FILE}.tmp.png"
    fig.savefig(tmp, dpi=100)
    tmp.replace(out / CURVES_FILE)


def profile_steps(scene: str, config: TrainConfig | None = None, steps: int = 30, threads: int = 2, seed: int = 0,
                  *, warmup: int = 3, data: tuple[WindowSet, WindowSet] | None = None,
                  data_root: str | Path | None = None) -> dict:
    """Time `train_step` on ``scene``'s training batches (nothing is written).

    Returns:
        ``{"steps", "threads", "mean_peds", "step_s_median", "step_s_mean", "step_s_min", "steps_per_epoch",
        "epoch_s_estimate", "validation_s"}``: seconds per step after ``warmup`` steps, the number of
        batches of one epoch, their product with the median, and one validation pass.
    """
    config = config if config is not None else TrainConfig()
    with torch_threads(threads):
        return _profile_steps(scene, config, steps, threads, seed, warmup, data, data_root)


def _profile_steps(scene: str, config: TrainConfig, steps: int, threads: int, seed: int, warmup: int,
                   data: tuple[WindowSet, WindowSet] | None, data_root: str | Path | None = None) -> dict:
    train_set, val_set = data if data is not None else load_data(scene, config, data_root)
    nets = build_nets(config, "cpu", seed)
    gen = torch.Generator().manual_seed(seed)
    groups = train_set.pack(train_set.epoch_order(gen), config.batch_size)
    times, peds = [], []
    for i in range(warmup + steps):
        batch = train_set.select_windows(groups[i % len(groups)])
        t0 = time.perf_counter()
        train_step(nets, batch, config, gen)
        if i >= warmup:
            times.append(time.perf_counter() - t0)
            peds.append(batch.num_peds)
    t0 = time.perf_counter()
    validate(nets.G, val_set, config)
    t = np.asarray(times)
    return {"steps": steps, "threads": threads, "mean_peds": float(np.mean(peds)),
            "step_s_median": float(np.median(t)), "step_s_mean": float(t.mean()), "step_s_min": float(t.min()),
            "steps_per_epoch": len(groups), "epoch_s_estimate": float(np.median(t)) * len(groups),
            "validation_s": time.perf_counter() - t0}


def config_from_json(text: str | None, variant: str = "sofgan") -> TrainConfig:
    """``variant_config(variant)`` updated by a JSON object given inline or as a file path (the CLI)."""
    base = variant_config(variant)
    if not text:
        return base
    p = Path(text)
    raw = p.read_text(encoding="utf-8") if not text.lstrip().startswith("{") and p.is_file() else text
    try:
        data = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--config is neither a JSON object nor a JSON file: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError("--config must be a JSON object")
    return TrainConfig.from_dict(data, base)
