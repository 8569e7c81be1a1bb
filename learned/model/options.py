"""What test-time sampling draws (`SamplingOptions`), the one object every layer passes on whole.

No torch here: the command line, the model table (`learned.model.models`) and the sweep build and check
options without loading the networks.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from learned.model.kmeans import KmeansFn, kmeans
from learned.model.rollout import RolloutParams

SAMPLING_METHODS = ("kmeans", "direct")
KMEANS_MODES = ("pedestrian", "joint", "matched")
GOAL_SOURCES = ("prior", "posterior", "truth")
PATH_KINDS = ("generator", "baseline", "rollout")
KmeansMode = Literal["pedestrian", "joint", "matched"]
GoalSource = Literal["prior", "posterior", "truth"]
PathKind = Literal["generator", "baseline", "rollout"]
# The evaluation's default: one latent and noise draw per window and sample, k-means of a window's goal
# candidates as one point per draw. Chosen on zara1 validation (two-stage model, 1000 -> 20): scene mode
# 0.417/0.899 m against 0.549/1.275 per pedestrian and 0.444/0.972 matched; agent mode 0.195/0.348 against
# 0.194/0.346 and 0.195/0.346 (docs/results.md).
EVALUATION_KMEANS_MODE: KmeansMode = "joint"
GOAL_DECODERS = ("distilled", "full")  # the CVAE goal decoder a loaded model uses (learned.model.checkpoint)
N_CANDIDATES = 1000  # goals (or trajectories) clustered into k, as Y-Net's test-time sampling
Method = Literal["kmeans", "direct"]


@dataclass(frozen=True)
class SamplingOptions:
    """What test-time sampling draws, checked once when made.

    Built once where a caller's choice enters (`learned.runtime.predictor.Predictor.predict`,
    `learned.runtime.online.OnlinePredictor`, `learned.model.models.Evaluation`: the command line, the sweep,
    the ROS node) and passed whole down to `learned.model.sampling.sample` and
    `learned.runtime.inference.sample_fast`, so every entry rejects the same values with the same messages
    (which use the predictors' names, ``samples`` for k and ``sampling`` for the method).

    Attributes:
        k: samples (or clusters) per pedestrian.
        method: ``"direct"`` or ``"kmeans"`` (`learned.model.sampling`).
        n_candidates: candidates clustered by ``"kmeans"`` (at least k).
        kmeans_mode: how ``"kmeans"`` clusters CVAE goal candidates (None: the model's default; see
            `learned.model.sampling.sample`).
        goal_source: ``"prior"``, or the labelled oracles ``"posterior"`` and ``"truth"``.
        path: ``"generator"``; ``"baseline"``: the constant-acceleration path to each goal; ``"rollout"``: a
            social force simulation of each sample's scene toward its goals (`learned.model.rollout`).
        rollout: the rollout's dynamics (None: those fitted with the weights, `learned.model.rollout.ROLLOUT_FILE`,
            or the defaults where none were fitted).
        kmeans: the clustering function (`learned.model.kmeans.kmeans`); a comparison passes another with
            its signature (`bench.kmeans_equality`). Not part of equality.
    """

    k: int = 20
    method: Method = "direct"
    n_candidates: int = N_CANDIDATES
    kmeans_mode: KmeansMode | None = None
    goal_source: GoalSource = "prior"
    path: PathKind = "generator"
    rollout: RolloutParams | None = None
    kmeans: KmeansFn = field(default=kmeans, compare=False, repr=False)

    def __post_init__(self) -> None:
        if isinstance(self.k, (bool, np.bool_)) or not isinstance(self.k, (int, np.integer)) or self.k < 1:
            raise ValueError(f"samples must be a positive integer, got {self.k!r}")
        if self.method not in SAMPLING_METHODS:
            raise ValueError(f"sampling must be one of {SAMPLING_METHODS}, got {self.method!r}")
        if self.method == "kmeans" and self.n_candidates < self.k:
            raise ValueError(f"n_candidates ({self.n_candidates}) must be >= samples ({self.k})")
        if self.kmeans_mode is not None and self.kmeans_mode not in KMEANS_MODES:
            raise ValueError(f"kmeans_mode must be one of {KMEANS_MODES}, got {self.kmeans_mode!r}")
        if self.goal_source not in GOAL_SOURCES:
            raise ValueError(f"goal_source must be one of {GOAL_SOURCES}, got {self.goal_source!r}")
        if self.path not in PATH_KINDS:
            raise ValueError(f"path must be one of {PATH_KINDS}, got {self.path!r}")
        if self.rollout is not None and not isinstance(self.rollout, RolloutParams):
            raise ValueError(f"rollout must be a learned.model.rollout.RolloutParams, got {self.rollout!r}")
        if not callable(self.kmeans):
            raise ValueError(f"kmeans must be a function like learned.model.kmeans.kmeans, got {self.kmeans!r}")

    @property
    def plain(self) -> bool:
        """No explicit k-means mode, no oracle goals, no baseline path: the model's own test-time sampling."""
        return self.kmeans_mode is None and self.goal_source == "prior" and self.path == "generator"


EVALUATION_OPTIONS = SamplingOptions(20, "kmeans", kmeans_mode=EVALUATION_KMEANS_MODE)
"""The benchmark's sampling (`sofgan evaluate`'s defaults): 1000 CVAE goals clustered into 20, jointly per
window."""
