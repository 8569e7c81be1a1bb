"""A trained generator as an evaluation model: the ``sofgan``, ``fsofgan`` and ``goal-ca`` forecasts.

`make_forecast` turns weights into a `learned.protocol.evaluate.ForecastFn`: for the windows it is given it
finds their leave-one-out scene (from the folder the split was read from, `scene_of`), that scene's weights,
and their input features (the cached split when the windows are exactly that split, else computed with the
obstacles of each file, `features_for`), and samples with `learned.model.sampling.sample`.
"""
from __future__ import annotations

import functools
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from learned.features.dataset import Features, compute_features, load_obstacles, obstacle_paths, split_features
from learned.model.batching import WindowSet
from learned.model.checkpoint import GENERATOR_FILE, WEIGHTS_ROOT, load_generator
from learned.model.networks import Generator
from learned.model.sampling import EVALUATION_KMEANS_MODE, N_CANDIDATES, GoalSource, KmeansMode, Method, PathKind, sample
from learned.model.threads import torch_threads
from learned.protocol.data import Windows
from learned.protocol.evaluate import ForecastFn


def scene_of(windows: Windows) -> str:
    """The leave-one-out scene of windows read by `learned.protocol.data.load_split`
    (``<root>/<scene>/<split>/``)."""
    scenes = {Path(f).parent.parent.name for f in windows.files}
    if len(scenes) != 1:
        raise ValueError(f"windows come from several scene folders {sorted(scenes)}; pass weights explicitly")
    return scenes.pop()


def features_for(windows: Windows, obstacles: str = "mask") -> Features:
    """`learned.features.dataset.Features` of ``windows``: the cached split when it is exactly these windows,
    else computed (seconds)."""
    split = {Path(f).parent.name for f in windows.files}
    try:
        if len(split) == 1:
            f = split_features(scene_of(windows), split.pop(), obstacles=obstacles)
            if np.array_equal(f.ped_ids, windows.ped_ids) and np.array_equal(f.frames, windows.frames):
                return f
    except ValueError:
        pass  # not a split under the data root: compute from the windows themselves
    return compute_features(windows, load_obstacles(obstacle_paths(windows.files, obstacles)))


@functools.lru_cache(maxsize=8)
def _cached_generator(path: str) -> Generator:
    return load_generator(path)


def make_forecast(output: Literal["traj", "ftraj"] = "traj", *, weights: str | Path | None = None,
                  method: Method = "kmeans", n_candidates: int = N_CANDIDATES, threads: int | None = None,
                  bf16_candidates: bool = False, kmeans_mode: KmeansMode | None = EVALUATION_KMEANS_MODE,
                  goal_source: GoalSource = "prior", path: PathKind = "generator") -> ForecastFn:
    """A `learned.protocol.evaluate.ForecastFn` for a trained generator.

    Args:
        output: ``"traj"`` (SoFGAN) or ``"ftraj"`` (fSoFGAN, integrated forces).
        weights: a generator file, or a folder holding ``<scene>/generator.safetensors`` (the test scene is
            read from the windows' file paths); default `learned.model.checkpoint.WEIGHTS_ROOT`
            (``learned/weights``).
        method: ``"kmeans"`` or ``"direct"``.
        n_candidates: for ``kmeans``.
        threads: torch threads while sampling, restored afterwards (None: leave torch's setting).
        bf16_candidates: CVAE goal candidates in bfloat16 (`sample`'s ``candidate_dtype``).
        kmeans_mode, goal_source, path: as `sample`; the benchmark's default is
            `learned.model.sampling.EVALUATION_KMEANS_MODE` (None: the model's own sampling).
    """
    if output not in ("traj", "ftraj"):
        raise ValueError(f"output must be 'traj' or 'ftraj', got {output!r}")
    root = Path(weights) if weights is not None else WEIGHTS_ROOT

    def forecast(windows: Windows, samples: int, rng: np.random.Generator) -> np.ndarray:
        file = root if root.is_file() else root / scene_of(windows) / GENERATOR_FILE
        if not file.is_file():
            raise ValueError(f"no SoFGAN weights at {file}; train them with `sofgan train --scene "
                             f"{scene_of(windows)}` or pass --weights")
        with torch_threads(threads):
            model = _cached_generator(str(file))
            obstacles = model.metadata.get("obstacles", "mask")
            data = WindowSet.from_arrays(features_for(windows, obstacles), windows.traj)
            gen = torch.Generator().manual_seed(int(rng.integers(0, 2**62)))
            s = sample(model, data, samples, method, generator=gen, rng=rng, n_candidates=n_candidates,
                       candidate_dtype=torch.bfloat16 if bf16_candidates else None, kmeans_mode=kmeans_mode,
                       goal_source=goal_source, path=path)
        rel = s.traj if output == "traj" else s.ftraj
        return data.tensors["last_pos"].numpy()[None, :, None, :] + rel

    return forecast
