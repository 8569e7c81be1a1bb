"""What a training run depends on besides the data, the seed and the threads: `TrainConfig`, the model
variants of the paper's ablation (`variant_config`) and the default two-stage recipe (`two_stage_config`).

No step of the training is here: `learned.model.train` runs the stages (`learned.model.goal_stage`, then
`learned.model.generator_stage`) with one of these configs.
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

from learned.model.checkpoint import WEIGHTS_ROOT
from learned.model.goals import GoalTrainConfig
from learned.model.networks import DiscriminatorConfig, GeneratorConfig

VARIANTS = ("sofgan", "paper", "wo1", "wo2", "noforce")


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


def default_out_dir(scene: str, variant: str = "sofgan") -> Path:
    """``learned/weights/<scene>`` for SoFGAN, ``learned/weights/<variant>/<scene>`` for the others."""
    return WEIGHTS_ROOT / scene if variant == "sofgan" else WEIGHTS_ROOT / variant / scene
