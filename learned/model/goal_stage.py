"""The goal stage of a training (stage 1 of the two-stage recipe, ``goal_stage="separate"``): the CVAE goal
module fitted alone (`learned.model.goals.fit_goal_module`), its report and log written beside the run, then
frozen inside the generator for the generator stage. A run that finds the stage's files reuses them.
"""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from learned.model.batching import WindowSet
from learned.model.goals import fit_goal_module, set_test_scale
from learned.model.networks import Generator
from learned.model.train_config import TrainConfig
from learned.model.train_log import write_rows

GOAL_STAGE_FILE = "goal_stage.safetensors"  # stage 1's goal module (goal_stage="separate")

GOAL_LOG_FILE = "goal_log.csv"

GOAL_REPORT_FILE = "goal_stage.json"  # its best epoch, latent scale and validation diagnostics



def run_goal_stage(G: Generator, train_set: WindowSet, val_set: WindowSet, config: TrainConfig, out: Path,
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
        write_rows(out / GOAL_LOG_FILE, fit.history)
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
