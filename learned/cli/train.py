"""``sofgan train``: one leave-one-out split (`learned.model.train`)."""
from __future__ import annotations

import argparse
import dataclasses

from learned.cli._common import add_data_option, openmp_threads
from learned.protocol.data import SCENES


def add_parser(sub) -> argparse.ArgumentParser:
    tr = sub.add_parser("train", help="train SoFGAN on one leave-one-out split (needs the 'learned' extra)")
    tr.add_argument("--scene", required=True, help=f"test scene of the split: {', '.join(SCENES)}")
    tr.add_argument("--variant", choices=("sofgan", "paper", "wo1", "wo2", "noforce"),
                    help="model variant: sofgan (default: the two-stage recipe of docs/training.md), paper (the "
                         "paper's configuration, one joint stage), wo1 (no CVAE), wo2 (no CVAE, no "
                         "augmentation), noforce (sofgan without the force inputs R_p and F_total_obs)")
    tr.add_argument("--stage", choices=("both", "goal", "generator", "rollout", "goal-decoder"), default="both",
                    help="two-stage variants: 'goal' trains only stage 1 (the goal module), 'generator' only "
                         "stage 2 (needs stage 1's result in --out); 'both' (default) trains stage 1, or reuses "
                         "its saved result, then the generator; 'rollout' fits the scene rollout's dynamics to "
                         "the training split and writes rollout.json to --out (no torch, minutes); 'goal-decoder' "
                         "fits the narrower CVAE goal decoder to the trained one in --out and writes "
                         "goal_decoder.safetensors there if validation accepts it (minutes)")
    tr.add_argument("--config", metavar="JSON",
                    help="TrainConfig fields as a JSON object or a JSON file, over the variant's defaults, "
                         "e.g. '{\"epochs\": 10, \"generator\": {\"goal_encoding\": \"force\"}}'")
    tr.add_argument("--epochs", type=int, help="number of epochs (overrides the config)")
    tr.add_argument("--out", help="output folder (default: learned/weights/<scene>, "
                                  "learned/weights/<variant>/<scene> for other variants)")
    tr.add_argument("--resume", action="store_true", help="continue the run saved in the output folder")
    tr.add_argument("--overwrite", action="store_true",
                    help="start afresh even if the output folder holds a training state")
    tr.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    tr.add_argument("--threads", type=int, default=2, help="torch threads (default: 2)")
    tr.add_argument("--max-steps", type=int, help="stop after this many steps in total (saving the state)")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    tr.add_argument("--profile", type=int, metavar="STEPS",
                    help="only time STEPS training steps (after 3 warm-up steps) and one validation; write nothing")
    add_data_option(tr)
    return tr


def run(args: argparse.Namespace) -> int:
    openmp_threads(args.threads)
    if args.stage == "rollout":
        return _fit_rollout(args)
    if args.stage == "goal-decoder":
        return _distill_goal_decoder(args)
    from learned.model.train import profile_steps, saved_config, train
    from learned.model.train_config import config_from_json, default_out_dir

    variant = args.variant or "sofgan"
    out = args.out or default_out_dir(args.scene, variant)
    if args.resume and args.config is None and args.variant is None:
        config = saved_config(out)
    else:
        config = config_from_json(args.config, variant)
    if args.epochs is not None:
        config = dataclasses.replace(config, epochs=args.epochs)
    if args.profile:
        r = profile_steps(args.scene, config, steps=args.profile, threads=args.threads, seed=args.seed,
                          data_root=args.data)
        print(f"{args.scene} ({variant}): {r['steps']} steps of ~{r['mean_peds']:.0f} pedestrians, "
              f"k = {config.samples}, {r['threads']} threads: step median {r['step_s_median']:.3f} s, "
              f"mean {r['step_s_mean']:.3f} s, min {r['step_s_min']:.3f} s; {r['steps_per_epoch']} steps "
              f"per epoch -> ~{r['epoch_s_estimate']:.0f} s + validation {r['validation_s']:.1f} s")
        return 0
    result = train(args.scene, config, out, resume=args.resume, seed=args.seed, threads=args.threads,
                   progress=not args.no_progress, max_steps=args.max_steps, overwrite=args.overwrite,
                   stage=args.stage, data_root=args.data)
    state = "stopped early (resume with --resume)" if result.interrupted else "done"
    score = {"scene": "scene-mode mADE", "agent": "agent-mode mADE", "mean": "mean of scene- and agent-mode mADE"}
    best = (f"best epoch {result.best_epoch}: validation {score[config.select_on]} {result.best_val_ade:.3f} m"
            if result.best_epoch >= 0 else "no epoch finished yet")
    if args.stage == "goal":
        best = "goal module trained (goal_stage.json)"
    print(f"{args.scene}: {state}; {result.epochs_done} epochs, {best}; {result.seconds:.0f} s; {result.out_dir}")
    return 0


def _fit_rollout(args: argparse.Namespace) -> int:
    from pathlib import Path

    from learned.model.rollout_fit import fit_split
    from learned.model.train_config import default_out_dir

    out = Path(args.out or default_out_dir(args.scene, args.variant or "sofgan"))
    out.mkdir(parents=True, exist_ok=True)
    params = fit_split(args.scene, data_root=args.data, seed=args.seed, progress=not args.no_progress,
                       log=None if args.no_progress else print)
    path = params.save(out)
    fit, val = params.fit, params.fit["validation"]
    print(f"{args.scene}: rollout fitted in {fit['seconds']:.0f} s ({fit['trials']} trials); training ADE "
          f"{fit['start']['ade']:.4f} -> {fit['fitted']['ade']:.4f} m, %c {fit['start']['collision_pct']:.3f} -> "
          f"{fit['fitted']['collision_pct']:.3f}; validation ADE {val['default']['ade']:.4f} -> "
          f"{val['fitted']['ade']:.4f} m; {path}")
    return 0


def _distill_goal_decoder(args: argparse.Namespace) -> int:
    from pathlib import Path

    import torch

    from learned.model.checkpoint import load_generator
    from learned.model.goal_distill import DistillConfig, distill_split, save_goal_decoder
    from learned.model.train_config import default_out_dir

    # Entry point: subnormal floats flushed to zero for the whole process. Some teachers' products underflow
    # into subnormals, which the CPU computes in microcode: the ZARA2 fit ran 4 steps/s without this, 19 with it.
    torch.set_flush_denormal(True)
    out = Path(args.out or default_out_dir(args.scene, args.variant or "sofgan"))
    config = DistillConfig(seed=args.seed) if args.config is None else DistillConfig(
        **{"seed": args.seed, **_json_object(args.config)})
    cvae = load_generator(out, goal_decoder="full").cvae
    layers, record = distill_split(args.scene, cvae, config, data_root=args.data, progress=not args.no_progress)
    v = record["validation"]
    verdict = "accepted" if record["accepted"] else "NOT accepted (nothing written)"
    path = save_goal_decoder(out, layers, record) if record["accepted"] else None
    print(f"{args.scene}: goal decoder distilled in {record['seconds']:.0f} s, held-out RMSE "
          f"{record['rmse_m']:.4f} m; validation k-means goal FDE (agent) {v['theta_d']['fde_kmeans_agent']:.4f} "
          f"-> {v['distilled']['fde_kmeans_agent']:.4f} m: {verdict}" + (f"; {path}" if path else ""))
    return 0 if record["accepted"] else 1


def _json_object(text: str) -> dict:
    import json
    from pathlib import Path

    value = json.loads(Path(text).read_text(encoding="utf-8") if Path(text).is_file() else text)
    if not isinstance(value, dict):
        raise ValueError(f"--config must be a JSON object, got {text!r}")
    return value
