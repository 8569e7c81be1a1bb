"""The `sofgan` console command. This is the only module that parses arguments."""
from __future__ import annotations

import argparse
import sys

from learned.data import SCENES  # pure NumPy and cheap; the evaluation stack loads only when run


def _cmd_demo(args: argparse.Namespace) -> int:
    from sfm.demo import run_demo

    run_demo(out_dir=args.out, n_agents=args.agents, seconds=args.seconds, seed=args.seed)
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    import json
    import time

    from learned.evaluate import evaluate, format_tables

    t0 = time.perf_counter()
    try:
        result = evaluate(
            model=args.model,
            samples=args.samples,
            scenes=tuple(args.scenes),
            min_peds=args.min_peds,
            seed=args.seed,
            progress=not args.no_progress,
        )
    except ValueError as exc:
        print(f"sofgan evaluate: error: {exc}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - t0
    print(format_tables(result), end="")
    print(f"\n{result['model']}, k = {result['samples']}, min_peds = {result['min_peds']}, "
          f"seed = {args.seed}: {elapsed:.1f} s", file=sys.stderr)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)
            fh.write("\n")
    return 0


def _cmd_scenes(args: argparse.Namespace) -> int:
    try:
        if args.action == "build":
            from learned.scenes import build

            for f in build(tuple(args.scenes)):
                print(f"{f.path}: {f.shapes} shapes" + (f", {f.dropped} specks dropped" if f.dropped else ""))
        else:
            from learned.scene_pictures import DOCS_SCENES, draw_all

            out = args.out or DOCS_SCENES
            for scene, pct in draw_all(tuple(args.scenes), out, seed=args.seed).items():
                shares = ", ".join(f"{pct[s]:.2f}% outside {s} obstacles" for s in pct)
                print(f"{out}/{scene}.png: {shares}")
    except ValueError as exc:
        print(f"sofgan scenes: error: {exc}", file=sys.stderr)
        return 2
    return 0


def _cmd_features(args: argparse.Namespace) -> int:
    import time

    from learned.features import build_all

    t0 = time.perf_counter()
    try:
        reports = build_all(tuple(args.scenes), tuple(args.splits), obstacles=args.obstacles,
                            min_peds=args.min_peds, cache_dir=args.cache_dir, n_bins=args.bins)
    except ValueError as exc:
        print(f"sofgan features: error: {exc}", file=sys.stderr)
        return 2
    for r in reports:
        print(f"{r.scene:>6} {r.split:<5} {r.num_peds:>6} pedestrian-windows {r.seconds:6.2f} s "
              f"{r.bytes / 1e6:6.1f} MB  {r.path}")
    total = sum(r.bytes for r in reports) / 1e6
    print(f"all: {time.perf_counter() - t0:.1f} s, {total:.1f} MB of cache")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sofgan", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="run the main job: a small simulation through the engine")
    demo.add_argument("--out", default="demo_output", help="output folder (default: demo_output)")
    demo.add_argument("--agents", type=int, default=60, help="number of agents (default: 60)")
    demo.add_argument("--seconds", type=float, default=20.0, help="simulated time in s (default: 20)")
    demo.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    demo.set_defaults(func=_cmd_demo)

    ev = sub.add_parser("evaluate", help="leave-one-out ETH/UCY evaluation: mADE/mFDE (both modes) and %%c")
    ev.add_argument("--model", default="cvm-s",
                    help="registered predictor: cvm-s, cvm or gt (default: cvm-s)")
    ev.add_argument("--samples", type=int, default=20, help="k, samples per pedestrian (default: 20)")
    ev.add_argument("--scenes", nargs="+", default=list(SCENES), metavar="SCENE",
                    help=f"test scenes (default: {' '.join(SCENES)})")
    ev.add_argument("--min-peds", type=int, default=1,
                    help="minimum complete pedestrians per window (default: 1; 2 = Social GAN's loader)")
    ev.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    ev.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")
    ev.set_defaults(func=_cmd_evaluate)

    sc = sub.add_parser("scenes", help="build the scene obstacle files (data/scenes) or draw their pictures")
    sc.add_argument("action", choices=("build", "draw"),
                    help="build: obstacles_*.wkt from oracle.png/H_sgan.txt/map.xml; draw: docs/scenes/*.png")
    sc.add_argument("--scenes", nargs="+", default=list(SCENES), metavar="SCENE",
                    help=f"scenes (default: {' '.join(SCENES)})")
    sc.add_argument("--out", help="draw: output folder (default: docs/scenes)")
    sc.add_argument("--seed", type=int, default=0, help="draw: seed of the sampled tracks (default: 0)")
    sc.set_defaults(func=_cmd_scenes)

    ft = sub.add_parser("features", help="build (or check) the cached SoFGAN input features of every split")
    ft.add_argument("--scenes", nargs="+", default=list(SCENES), metavar="SCENE",
                    help=f"scenes (default: {' '.join(SCENES)})")
    ft.add_argument("--splits", nargs="+", default=["train", "val", "test"], metavar="SPLIT",
                    help="splits (default: train val test)")
    ft.add_argument("--obstacles", choices=("mask", "map", "none"), default="mask",
                    help="scene obstacles: mask (oracle.png), map (map.xml for ETH/HOTEL), none (default: mask)")
    ft.add_argument("--min-peds", type=int, default=1, help="minimum complete pedestrians per window (default: 1)")
    ft.add_argument("--bins", type=int, default=4, help="M, angle bins (default: 4)")
    ft.add_argument("--cache-dir", help="cache folder (default: .cache/features in the repository)")
    ft.set_defaults(func=_cmd_features)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
