"""``sofgan evaluate``: the leave-one-out benchmark of one model of `learned.model.models.MODELS`."""
from __future__ import annotations

import argparse
import json
import sys
import time

from learned.cli._common import add_data_option, openmp_threads
from learned.model.models import MODELS, OPTION_DEFAULTS, OPTION_NAMES, Evaluation
from learned.model.options import GOAL_DECODERS, GOAL_SOURCES, KMEANS_MODES, SAMPLING_METHODS
from learned.protocol.data import SCENES


def add_parser(sub) -> argparse.ArgumentParser:
    d = OPTION_DEFAULTS
    ev = sub.add_parser("evaluate", help="leave-one-out ETH/UCY evaluation: mADE/mFDE (both modes) and %%c")
    ev.add_argument("--model", default=d["model"],
                    help="; ".join(f"{name}: {row.summary}" for name, row in MODELS.items()).replace("%", "%%")
                    + f" (default: {d['model']})")
    ev.add_argument("--samples", type=int, default=d["samples"], help="k, samples per pedestrian (default: 20)")
    ev.add_argument("--scenes", nargs="+", default=list(d["scenes"]), metavar="SCENE",
                    help=f"test scenes (default: {' '.join(SCENES)})")
    ev.add_argument("--min-peds", type=int, default=d["min_peds"],
                    help="minimum complete pedestrians per window (default: 1; 2 = Social GAN's loader)")
    ev.add_argument("--seed", type=int, default=d["seed"], help="random seed (default: 0)")
    ev.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")
    ev.add_argument("--sampling", choices=SAMPLING_METHODS, default=d["sampling"],
                    help="trained models: kmeans (1000 candidates clustered into k) or direct (default: kmeans)")
    ev.add_argument("--candidates", type=int, default=d["candidates"],
                    help="trained models: candidates clustered by --sampling kmeans (default: 1000)")
    ev.add_argument("--weights", metavar="DIR",
                    help="trained models: folder of <scene>/generator.safetensors, or one generator file "
                         "(default: learned/weights)")
    ev.add_argument("--threads", type=int, default=d["threads"], help="trained models: torch threads (default: 2)")
    ev.add_argument("--bf16-candidates", action="store_true",
                    help="trained models with kmeans: CVAE goal candidates in bfloat16 (~2.5x faster on AMX CPUs)")
    ev.add_argument("--goal-decoder", choices=GOAL_DECODERS, default=d["goal_decoder"],
                    help="trained models: decode CVAE goals with the narrower decoder shipped beside the weights "
                         "(distilled, default; learned.model.goal_distill) or with the full one")
    ev.add_argument("--kmeans-mode", choices=KMEANS_MODES, default=d["kmeans_mode"],
                    help="trained models: 'joint' (default): latents and noise shared per window, k-means "
                         "of a window's goals as one point per draw; 'pedestrian': independent draws, each "
                         "pedestrian's goals clustered alone; 'matched': shared draws, each pedestrian's own "
                         "centres numbered after the joint ones")
    ev.add_argument("--goals", choices=GOAL_SOURCES, default=d["goals"],
                    help="trained models: goals from the prior (the model, default) or the ORACLES "
                         "posterior q(z|X, g_GT) and the true goal (labelled in the output)")
    ev.add_argument("--rollout", metavar="JSON",
                    help="the rollout model: changes to the fitted dynamics (learned.model.rollout.RolloutParams "
                         "fields) as a JSON object, e.g. '{\"people\": false}' for the ablation without "
                         "person forces (labelled in the output)")
    ev.add_argument("--save-trajectories", metavar="DIR",
                    help="write every test window (obs, gt, samples) in the Joint-Metrics-Matter layout "
                         "DIR/<scene>/<file>/<last observed frame>/")
    add_data_option(ev)
    return ev


def run(args: argparse.Namespace) -> int:
    from learned.protocol.evaluate import format_tables

    t0 = time.perf_counter()
    options = {name: getattr(args, name) for name in OPTION_NAMES}
    if args.rollout is not None:
        try:
            options["rollout"] = json.loads(args.rollout)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--rollout is not JSON: {exc}") from None
    evaluation = Evaluation.from_options(options)
    if evaluation.row.trained:
        openmp_threads(evaluation.threads)
    result = evaluation.run(progress=not args.no_progress)
    print(format_tables(result), end="")
    print(f"\n{result['model']}, k = {result['samples']}, min_peds = {result['min_peds']}, "
          f"seed = {args.seed}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)
            fh.write("\n")
    return 0
