"""A trained generator as an evaluation model: the ``sofgan``, ``fsofgan``, ``goal-ca`` and ``rollout`` forecasts.

`make_forecast` turns weights into a `learned.protocol.evaluate.ForecastFn`: for the windows it is given it
takes their leave-one-out scene (which they carry from `learned.protocol.data.load_split`, `scene_of`), that
scene's weights, and their input features (the cached split when the windows are exactly that split, else
computed with the obstacles of each file, `features_for`), and samples with `learned.model.sampling.sample`.
The ``rollout`` path moves the people of each window among the scene map of its file (``obstacles_scene.wkt``,
`learned.model.rollout.window_surroundings`) with the dynamics fitted with the weights (``<scene>/rollout.json``) unless the
options name others.
"""
from __future__ import annotations

import functools
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal, Mapping

import numpy as np
import torch

from learned.features.dataset import compute_features, load_obstacles, obstacle_paths, split_features
from learned.features.inputs import Features
from learned.model.batching import WindowSet
from learned.model.checkpoint import GENERATOR_FILE, WEIGHTS_ROOT, load_generator
from learned.model.networks import Generator
from learned.model.options import EVALUATION_OPTIONS, SamplingOptions
from learned.model.rollout import ROLLOUT_FILE, RolloutParams, window_surroundings
from learned.model.sampling import sample
from learned.model.threads import torch_threads
from learned.protocol.data import Windows
from learned.protocol.evaluate import ForecastFn


def scene_of(windows: Windows) -> str:
    """The leave-one-out scene that `learned.protocol.data.load_split` read ``windows`` from."""
    if windows.scene is None:
        raise ValueError("these windows were not read with load_split, so their scene (and its weights) is "
                         "unknown; pass a generator file as weights")
    return windows.scene


def features_for(windows: Windows, obstacles: str = "mask") -> Features:
    """`learned.features.inputs.Features` of ``windows``: the cached split when they are a whole split read
    by `learned.protocol.data.load_split` (its scene, split and data folder), else computed (seconds)."""
    if windows.split is not None:
        f = split_features(windows.scene, windows.split, obstacles=obstacles, data_root=windows.root)
        if np.array_equal(f.ped_ids, windows.ped_ids) and np.array_equal(f.frames, windows.frames):
            return f
    return compute_features(windows, load_obstacles(obstacle_paths(windows.files, obstacles)))


def rollout_params(folder: Path, options: SamplingOptions) -> RolloutParams:
    """The options' rollout dynamics, else those fitted with the weights in ``folder``, else the defaults."""
    if options.rollout is not None:
        return options.rollout
    return RolloutParams.load(folder) if (folder / ROLLOUT_FILE).is_file() else RolloutParams()


@functools.lru_cache(maxsize=8)
def _cached_generator(path: str, goal_decoder: str = "distilled") -> Generator:
    return load_generator(path, goal_decoder=goal_decoder)


def make_forecast(output: Literal["traj", "ftraj"] = "traj", *, weights: str | Path | None = None,
                  options: SamplingOptions = EVALUATION_OPTIONS, threads: int | None = None,
                  bf16_candidates: bool = False, rollout_changes: Mapping[str, Any] | None = None,
                  goal_decoder: str = "distilled") -> ForecastFn:
    """A `learned.protocol.evaluate.ForecastFn` for a trained generator.

    Args:
        output: ``"traj"`` (SoFGAN) or ``"ftraj"`` (fSoFGAN, integrated forces).
        weights: a generator file, or a folder holding ``<scene>/generator.safetensors`` (the windows carry
            their scene); default `learned.model.checkpoint.WEIGHTS_ROOT` (``learned/weights``).
        options: the sampling (`learned.model.options.SamplingOptions`; the benchmark's by default,
            `EVALUATION_OPTIONS`); its k is replaced by the ``samples`` each call asks for.
        threads: torch threads while sampling, restored afterwards (None: leave torch's setting).
        bf16_candidates: CVAE goal candidates in bfloat16 (`sample`'s ``candidate_dtype``).
        rollout_changes: the ``"rollout"`` path: fields of `learned.model.rollout.RolloutParams` changed over
            each split's fitted dynamics (an ablation: ``{"people": False}``).
        goal_decoder: ``"distilled"`` (θ_d′ where the weights have one) or ``"full"`` (θ_d): see
            `learned.model.checkpoint.load_generator`.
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
            model = _cached_generator(str(file), goal_decoder)
            if model.cvae is not None:  # what decoded the goals of this split: θ_d′ only where one is shipped
                forecast.goal_decoders[windows.scene or str(file)] = \
                    "distilled" if model.cvae.distilled is not None else "full"
            obstacles = model.metadata.get("obstacles", "mask")
            data = WindowSet.from_arrays(features_for(windows, obstacles), windows.traj)
            gen = torch.Generator().manual_seed(int(rng.integers(0, 2**62)))
            opts, surroundings = replace(options, k=samples), None
            if opts.path == "rollout":
                fitted = rollout_params(file.parent, opts)
                if rollout_changes:
                    fitted = RolloutParams.from_dict({**fitted.to_dict(), **dict(rollout_changes)})
                opts = replace(opts, rollout=fitted)
                surroundings = window_surroundings(windows)
            s = sample(model, data, opts, generator=gen, rng=rng, surroundings=surroundings,
                       candidate_dtype=torch.bfloat16 if bf16_candidates else None)
        rel = s.traj if output == "traj" else s.ftraj
        return data.tensors["last_pos"].numpy()[None, :, None, :] + rel

    forecast.goal_decoders = {}  # scene -> "distilled" or "full", as the calls find them
    return forecast
