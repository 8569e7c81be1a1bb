"""``sofgan demo``: ZARA1's test sequence replayed through the online predictor (`learned.apps.replay`)."""
from __future__ import annotations

import argparse

from learned.cli._common import add_data_option


def add_parser(sub) -> argparse.ArgumentParser:
    demo = sub.add_parser("demo", help="run the main job: ZARA1's test sequence replayed through the online "
                                       "predictor (latency, mADE/mFDE/%%c, pictures)")
    demo.add_argument("--out", default="demo_output", help="output folder (default: demo_output)")
    demo.add_argument("--scene", default="zara1", help="test scene to replay, with its shipped weights (default: zara1)")
    demo.add_argument("--weights", metavar="PATH", help="a generator file or folder instead of the shipped weights")
    demo.add_argument("--frames", type=int, help="replay only the first FRAMES frames (default: all)")
    demo.add_argument("--samples", type=int, default=20, help="samples per person (default: 20)")
    demo.add_argument("--sampling", choices=("direct", "kmeans"), default="direct",
                      help="direct (20 generator samples) or kmeans (1000 CVAE goals clustered; default: direct)")
    demo.add_argument("--threads", type=int, default=2, help="CPU threads (default: 2)")
    demo.add_argument("--precision", choices=("auto", "bf16", "fp32", "exact"), default="auto",
                      help="network arithmetic: auto (bf16 on CPUs with AMX/AVX512-BF16, else fp32; default)")
    demo.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    demo.add_argument("--gif-frames", type=int, default=60, help="frames in the animated GIF (default: 60; 0: none)")
    demo.add_argument("--progress", action="store_true", help="show a progress bar")
    add_data_option(demo)
    return demo


def run(args: argparse.Namespace) -> int:
    from learned.apps.replay import run_replay

    run_replay(args.out, scene=args.scene, weights=args.weights, frames=args.frames, samples=args.samples,
               sampling=args.sampling, threads=args.threads, precision=args.precision, seed=args.seed,
               gif_frames=args.gif_frames, progress=args.progress, data_root=args.data)
    return 0
