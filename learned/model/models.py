"""The evaluation models by name, and one evaluation run: the table behind ``sofgan evaluate --model`` and
the sweep's evaluations.

`MODELS` lists every model the benchmark knows: the baselines of `learned.protocol.evaluate` (``cvm-s``,
``cvm``, ``gt``) and the trained generator read four ways (``sofgan``, ``fsofgan``, ``goal-ca``, ``rollout``). A new
model is a new `ModelRow` here, and the command line, the sweep and the benchmarks have it at once.

`Evaluation` is one run of the leave-one-out benchmark: the model, its sampling (one
`learned.model.options.SamplingOptions`), its weights and threads, the scenes and the data folder. It is
made and checked once, from keywords or from the command line's option names (`Evaluation.from_options`,
which the sweep's ``[evaluations.NAME]`` tables use too), and `Evaluation.run` returns the result that
``sofgan evaluate --json`` writes. This module loads no torch; a trained model's forecast does, when it is
made.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal, Mapping

from learned.model.options import EVALUATION_OPTIONS, GOAL_DECODERS, N_CANDIDATES, PathKind, SamplingOptions
from learned.protocol.data import SCENES
from learned.protocol.evaluate import ForecastFn, cvm_forecast, cvm_s_forecast, evaluate, ground_truth_forecast


@dataclass(frozen=True)
class ModelRow:
    """One model of the table.

    Attributes:
        name: as ``sofgan evaluate --model`` takes it.
        summary: what it is, in a line (``--help``).
        baseline: the forecast function of an untrained model; None for the trained ones.
        output: a trained model's trajectory: ``"traj"`` (SoFGAN) or ``"ftraj"`` (fSoFGAN).
        path: a trained model's path to its goals: ``"generator"``, ``"baseline"`` (constant acceleration) or
            ``"rollout"`` (a social force simulation of the scene, `learned.model.rollout`).
    """

    name: str
    summary: str
    baseline: ForecastFn | None = None
    output: Literal["traj", "ftraj"] = "traj"
    path: PathKind = "generator"

    @property
    def trained(self) -> bool:
        """Whether the model reads weights (and needs torch)."""
        return self.baseline is None


MODELS: dict[str, ModelRow] = {row.name: row for row in (
    ModelRow("cvm-s", "k noisy constant-velocity forecasts (CVM-S)", baseline=cvm_s_forecast),
    ModelRow("cvm", "one constant-velocity forecast (CVM)", baseline=cvm_forecast),
    ModelRow("gt", "the ground truth itself (the data's own %c)", baseline=ground_truth_forecast),
    ModelRow("sofgan", "the trained generator's trajectories (SoFGAN)"),
    ModelRow("fsofgan", "the trained generator's integrated forces (fSoFGAN)", output="ftraj"),
    ModelRow("goal-ca", "the constant-acceleration path to the trained model's goals, no generator",
             path="baseline"),
    ModelRow("rollout", "the trained model's goals reached by a social force rollout of each sample's scene "
             "(people, robots, scene map), no generator", path="rollout"),
)}
"""Every evaluation model, by name."""


@dataclass(frozen=True)
class Evaluation:
    """One leave-one-out evaluation: what ``sofgan evaluate`` runs.

    Attributes:
        model: a name of `MODELS`.
        sampling: k (``options.k`` samples asked of every model) and, for the trained models, how they
            sample (default `learned.model.options.EVALUATION_OPTIONS`).
        weights: trained models: a folder of ``<scene>/generator.safetensors`` or one generator file
            (default: the shipped ``learned/weights``).
        threads: trained models: torch threads while sampling.
        bf16_candidates: trained models with ``"kmeans"``: the CVAE goal candidates in bfloat16.
        goal_decoder: trained models: ``"distilled"`` decodes CVAE goals with the narrower θ_d′ shipped beside
            the weights where there is one (`learned.model.goal_distill`), ``"full"`` with θ_d.
        scenes: the test scenes, in the result's order.
        min_peds: minimum complete pedestrians per window (1; 2 = Social GAN's loader).
        seed: seeds one generator per scene.
        data_root: the ETH/UCY folder (default `learned.protocol.data.data_root`).
        save_trajectories: a folder for every window's forecasts (Joint-Metrics-Matter layout), or None.
        rollout: the ``rollout`` model: changes to each split's fitted dynamics
            (`learned.model.rollout.RolloutParams` fields, e.g. ``{"people": False}``), or None.
    """

    model: str = "cvm-s"
    sampling: SamplingOptions = EVALUATION_OPTIONS
    weights: str | Path | None = None
    threads: int | None = 2
    bf16_candidates: bool = False
    goal_decoder: str = "distilled"
    scenes: tuple[str, ...] = SCENES
    min_peds: int = 1
    seed: int = 0
    data_root: str | Path | None = None
    save_trajectories: str | Path | None = None
    rollout: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"unknown model {self.model!r}; choose from {', '.join(MODELS)}")
        if self.rollout is not None:
            from learned.model.rollout import RolloutParams  # no torch

            if self.row.path != "rollout":
                raise ValueError(f"rollout changes apply to the rollout model, not to {self.model!r}")
            RolloutParams.from_dict(dict(self.rollout))  # names and values checked now
        if self.goal_decoder not in GOAL_DECODERS:
            raise ValueError(f"goal_decoder must be one of {GOAL_DECODERS}, got {self.goal_decoder!r}")
        if not isinstance(self.sampling, SamplingOptions):
            raise ValueError(f"sampling must be a SamplingOptions, got {type(self.sampling).__name__}")
        if self.row.trained and self.threads is not None and (
                isinstance(self.threads, bool) or not isinstance(self.threads, int) or self.threads < 1):
            raise ValueError(f"threads must be a positive integer, got {self.threads!r}")
        object.__setattr__(self, "scenes", tuple(self.scenes))

    @classmethod
    def from_options(cls, options: Mapping[str, Any]) -> Evaluation:
        """An evaluation from ``sofgan evaluate``'s option names (underscores: ``samples``, ``sampling``,
        ``candidates``, ``kmeans_mode``, ``goals``, ``model``, ``weights``, ``threads``, ``bf16_candidates``,
        ``goal_decoder``, ``scenes``, ``min_peds``, ``seed``, ``data``, ``save_trajectories``, ``rollout``);
        those left out take the command's
        defaults; a baseline takes only ``samples`` of the sampling options. An unknown name or a bad value
        is a ValueError naming it."""
        unknown = sorted(set(options) - set(OPTION_NAMES))
        if unknown:
            raise ValueError(f"unknown evaluation option(s) {', '.join(unknown)}; known: {', '.join(OPTION_NAMES)}")
        o = {**OPTION_DEFAULTS, **options}
        row = MODELS.get(o["model"])  # an unknown name is named by the constructor
        if row is not None and not row.trained:  # a baseline reads only k: the rest does not apply to it
            sampling = SamplingOptions(o["samples"])
        else:
            sampling = SamplingOptions(o["samples"], o["sampling"], o["candidates"], o["kmeans_mode"], o["goals"])
        return cls(model=o["model"], sampling=sampling, weights=o["weights"], threads=o["threads"],
                   bf16_candidates=bool(o["bf16_candidates"]), goal_decoder=o["goal_decoder"],
                   scenes=tuple(o["scenes"]), min_peds=o["min_peds"],
                   seed=o["seed"], data_root=o["data"], save_trajectories=o["save_trajectories"],
                   rollout=o["rollout"])

    @property
    def row(self) -> ModelRow:
        return MODELS[self.model]

    def forecast(self) -> ForecastFn:
        """The model as a `learned.protocol.evaluate.ForecastFn` (a trained one loads torch here)."""
        row = self.row
        if not row.trained:
            return row.baseline
        from learned.model.forecast import make_forecast  # torch: only for a trained model

        return make_forecast(row.output, weights=self.weights, options=replace(self.sampling, path=row.path),
                             threads=self.threads, bf16_candidates=self.bf16_candidates,
                             rollout_changes=self.rollout, goal_decoder=self.goal_decoder)

    def run(self, progress: bool = True) -> dict:
        """`learned.protocol.evaluate.evaluate` of the model; a trained model's result also records its
        sampling, and an oracle's name says so (``"sofgan oracle-truth"``)."""
        s = self.sampling
        forecast = self.forecast()
        result = evaluate(forecast, samples=s.k, scenes=self.scenes, min_peds=self.min_peds, seed=self.seed,
                          progress=progress, root=self.data_root, save_trajectories=self.save_trajectories,
                          name=self.model)
        if self.row.trained:
            result["sampling"] = {"method": s.method, "candidates": s.n_candidates, "kmeans_mode": s.kmeans_mode,
                                  "goals": s.goal_source, "goal_decoder": self.goal_decoder}
            used = getattr(forecast, "goal_decoders", None)
            if used:  # per split, what decoded the goals: "distilled" falls back to θ_d where none is shipped
                result["sampling"]["goal_decoders"] = dict(used)
            if s.goal_source != "prior":
                result["model"] = f"{result['model']} oracle-{s.goal_source}"
            if self.rollout:
                result["rollout"] = dict(self.rollout)
                result["model"] += " " + " ".join(f"{k}={v}" for k, v in self.rollout.items())
        return result


OPTION_DEFAULTS: dict[str, Any] = {
    "model": "cvm-s", "samples": 20, "sampling": EVALUATION_OPTIONS.method, "candidates": N_CANDIDATES,
    "kmeans_mode": EVALUATION_OPTIONS.kmeans_mode, "goals": "prior", "weights": None, "threads": 2,
    "bf16_candidates": False, "goal_decoder": "distilled", "scenes": SCENES, "min_peds": 1, "seed": 0, "data": None,
    "save_trajectories": None,
    "rollout": None,
}
"""``sofgan evaluate``'s options and their defaults (`Evaluation.from_options`)."""
OPTION_NAMES = tuple(OPTION_DEFAULTS)
