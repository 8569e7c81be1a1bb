"""Checkpoints that load without unpickling anything: safetensors weights, JSON config and metadata.

Two kinds of file:

* a **generator file** (``generator.safetensors``): the weights of a `learned.model.networks.Generator` (with its
  CVAE) and, in the safetensors header, a JSON document with the generator config and free-form metadata
  (how it was trained, validation numbers). `load_generator` rebuilds the model from it in one call with
  ``Generator(**config)``. A ``.json`` twin with the same document is written for people to read.
* a **training state** (``state.safetensors``): generator and discriminator weights, both Adam states,
  RNG states and whatever tensors the trainer adds, with the counters and the history as JSON in the header:
  enough for `learned.model.train` to resume an interrupted run exactly.

safetensors stores only tensors and a string-to-string header, so loading a file never runs code.
"""
from __future__ import annotations

import json
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save_file
from torch import nn

from learned.model.networks import Generator, config_dict
from learned.model.options import GOAL_DECODERS

GENERATOR_FORMAT = "sofgan-generator/1"
STATE_FORMAT = "sofgan-train-state/1"
WEIGHTS_ROOT = Path(__file__).resolve().parents[1] / "weights"  # learned/weights: the shipped generators
GENERATOR_FILE = "generator.safetensors"
STATE_FILE = "state.safetensors"


def _atomic_save(tensors: Mapping[str, torch.Tensor], path: Path, header: Mapping[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    data = {k: v.detach().to("cpu").contiguous().clone() for k, v in tensors.items()}
    save_file(data, str(tmp), metadata={"sofgan": json.dumps(header, sort_keys=True)})
    os.chmod(tmp, 0o644)  # safetensors writes 0600; weights are meant to be shared
    os.replace(tmp, path)  # a reader (or a crash) never sees half a file


def _read(path: Path) -> tuple[dict[str, torch.Tensor], dict]:
    if not path.is_file():
        raise ValueError(f"no checkpoint file {path}")
    tensors = {}
    with safe_open(str(path), framework="pt", device="cpu") as f:
        meta = f.metadata() or {}
        for key in f.keys():
            tensors[key] = f.get_tensor(key)
    if "sofgan" not in meta:
        raise ValueError(f"{path} is a safetensors file without a sofgan header")
    return tensors, json.loads(meta["sofgan"])


def generator_path(path: str | Path) -> Path:
    """``path`` itself if it is a file, else ``path / generator.safetensors``."""
    path = Path(path)
    return path / GENERATOR_FILE if path.is_dir() else path


# ------------------------------------------------------------------------------------------ generator
def save_generator(path: str | Path, generator: Generator, metadata: Mapping[str, Any] | None = None) -> Path:
    """Write ``generator`` (weights + config + ``metadata``) to ``path`` (a file, or a folder that gets
    ``generator.safetensors``) and its readable ``.json`` twin. Returns the file written."""
    path = Path(path)
    if path.suffix != ".safetensors":
        path = path / GENERATOR_FILE
    header = {"format": GENERATOR_FORMAT, "config": config_dict(generator.config),
              "metadata": dict(metadata or {})}
    _atomic_save(generator.state_dict(), path, header)
    path.with_suffix(".json").write_text(json.dumps(header, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return path


def read_generator_header(path: str | Path) -> dict:
    """``{"format", "config", "metadata"}`` of a generator file, without building the model."""
    path = generator_path(path)
    with safe_open(str(path), framework="pt", device="cpu") as f:
        meta = f.metadata() or {}
    if "sofgan" not in meta:
        raise ValueError(f"{path} is a safetensors file without a sofgan header")
    return json.loads(meta["sofgan"])


def load_generator(path: str | Path, device: torch.device | str = "cpu", *,
                   goal_decoder: str = "distilled") -> Generator:
    """The generator stored at ``path`` (a ``.safetensors`` file or a folder holding
    ``generator.safetensors``), in eval mode on ``device``; ``.metadata`` holds the stored metadata.

    ``goal_decoder="distilled"``: a CVAE's prior decodes with the narrower θ_d′ stored beside the file
    (``goal_decoder.safetensors``, `learned.model.goal_distill`) where there is one; ``"full"``: with θ_d."""
    from learned.model.goal_distill import GOAL_DECODER_FILE, fingerprint, load_goal_decoder

    if goal_decoder not in GOAL_DECODERS:
        raise ValueError(f"goal_decoder must be one of {GOAL_DECODERS}, got {goal_decoder!r}")
    path = generator_path(path)
    tensors, header = _read(path)
    if header.get("format") != GENERATOR_FORMAT:
        raise ValueError(f"{path}: format {header.get('format')!r}, expected {GENERATOR_FORMAT!r}")
    model = Generator(**header["config"])
    model.load_state_dict(tensors, strict=True)
    model.metadata = header.get("metadata", {})
    if goal_decoder == "distilled" and model.cvae is not None:
        found = load_goal_decoder(path.parent)
        if found is not None:
            fitted_to = found[1].get("theta_d_sha256")
            if fitted_to is not None and fitted_to != fingerprint(model.cvae):
                warnings.warn(f"{path.parent / GOAL_DECODER_FILE} was fitted to another goal decoder than this "
                              "generator's (trained again?): decoding with the full one; fit it again with "
                              "`sofgan train --stage goal-decoder`", stacklevel=2)
            else:
                model.cvae.distilled = found[0]
    return model.to(device).eval()


# ------------------------------------------------------------------------------------- training state
def _optimizer_tensors(name: str, opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    sd = opt.state_dict()
    tensors, plain = {}, {}
    for idx, st in sd["state"].items():
        for key, value in st.items():
            if isinstance(value, torch.Tensor):
                tensors[f"{name}.{idx}.{key}"] = value
            else:
                plain[f"{idx}.{key}"] = value
    return tensors, {"param_groups": sd["param_groups"], "plain": plain}


def _restore_optimizer(name: str, opt: torch.optim.Optimizer, tensors: Mapping[str, torch.Tensor],
                       meta: Mapping) -> None:
    state: dict[int, dict] = {}
    prefix = name + "."
    for key, value in tensors.items():
        if key.startswith(prefix):
            idx, field = key[len(prefix):].split(".", 1)
            state.setdefault(int(idx), {})[field] = value
    for key, value in meta["plain"].items():
        idx, field = key.split(".", 1)
        state.setdefault(int(idx), {})[field] = value
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


def save_training_state(path: str | Path, modules: Mapping[str, nn.Module],
                        optimizers: Mapping[str, torch.optim.Optimizer],
                        tensors: Mapping[str, torch.Tensor], meta: Mapping[str, Any]) -> Path:
    """Write modules (``"<name>.<param>"``), optimizer states (``"opt_<name>..."``), extra ``tensors``
    (``"x.<key>"``) and JSON ``meta`` to one safetensors file."""
    path = Path(path)
    flat: dict[str, torch.Tensor] = {}
    opt_meta = {}
    for name, module in modules.items():
        flat.update({f"{name}.{k}": v for k, v in module.state_dict().items()})
    for name, opt in optimizers.items():
        t, m = _optimizer_tensors(f"opt_{name}", opt)
        flat.update(t)
        opt_meta[name] = m
    flat.update({f"x.{k}": v for k, v in tensors.items()})
    header = {"format": STATE_FORMAT, "optimizers": opt_meta, "meta": dict(meta)}
    _atomic_save(flat, path, header)
    return path


def read_training_meta(path: str | Path) -> dict:
    """The JSON meta of a training state, without loading anything into modules."""
    _, header = _read(Path(path))
    if header.get("format") != STATE_FORMAT:
        raise ValueError(f"{path}: format {header.get('format')!r}, expected {STATE_FORMAT!r}")
    return header["meta"]


def load_training_state(path: str | Path, modules: Mapping[str, nn.Module],
                        optimizers: Mapping[str, torch.optim.Optimizer]) -> tuple[dict[str, torch.Tensor], dict]:
    """Restore ``modules`` and ``optimizers`` in place from `save_training_state`'s file; returns the extra
    tensors (keys without the ``x.`` prefix) and the JSON meta."""
    tensors, header = _read(Path(path))
    if header.get("format") != STATE_FORMAT:
        raise ValueError(f"{path}: format {header.get('format')!r}, expected {STATE_FORMAT!r}")
    for name, module in modules.items():
        prefix = name + "."
        module.load_state_dict({k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)},
                               strict=True)
    for name, opt in optimizers.items():
        _restore_optimizer(f"opt_{name}", opt, tensors, header["optimizers"][name])
    extra = {k[2:]: v for k, v in tensors.items() if k.startswith("x.")}
    return extra, header["meta"]
