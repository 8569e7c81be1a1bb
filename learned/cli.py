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
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
