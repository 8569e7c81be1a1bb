"""Training of SoFGAN on one leave-one-out split (paper "Implementation Details"; SPEC 6).

`train` runs epochs over the split's training pedestrian-windows in batches of about 256 (whole windows),
validates after every epoch (scene-mode mADE/mFDE of 20 direct samples with a fixed seed), keeps the best
generator on validation as ``generator.safetensors``, writes ``log.csv`` and ``curves.png``, and saves a
training state every ``checkpoint_every_s`` seconds and at every epoch end so that ``resume=True`` continues an
interrupted run exactly (same weights, optimizer moments, RNG stream, batch order and logs as an
uninterrupted run with the same thread count).

The stages, each a module that reads top to bottom:

* `learned.model.train_config`: the config and the variants;
* `learned.model.goal_stage`: stage 1 of the two-stage recipe, the goal module alone;
* `learned.model.generator_stage`: the generator and discriminator, one step and validation;
* `learned.model.train_log`: the log and the curves.

`train` itself loads the data, builds the networks, runs stage 1 where the config has one, then the
generator's epochs with their checkpoints, and keeps the best epoch. A new stage (a decoder fitted on the
frozen generator, say) is a module beside these and one call here.
"""
from __future__ import annotations

import json
import math
import platform
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from learned.model.batching import WindowSet
from learned.model.checkpoint import GENERATOR_FILE, STATE_FILE, load_training_state, save_generator, save_training_state
from learned.model.generator_stage import Nets, build_nets, selection_score, train_step, validate
from learned.model.goal_stage import GOAL_REPORT_FILE, GOAL_STAGE_FILE, run_goal_stage
from learned.model.networks import config_dict
from learned.model.threads import torch_threads
from learned.model.train_config import TrainConfig, default_out_dir
from learned.model.train_log import plot_curves, write_log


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
        run_goal_stage(nets.G, train_set, val_set, config, out, seed, progress)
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


def _finish_epoch(nets: Nets, val_set: WindowSet, config: TrainConfig, st: _State, out: Path, scene: str,
                  seed: int, device) -> None:
    _validate_into(nets, val_set, config, st, out, scene, seed, device, epoch=st.epoch + 1)
    st.epoch += 1
    st.order = None
    write_log(out, st.history)
    plot_curves(out, st.history)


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
