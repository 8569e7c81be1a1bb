"""``sofgan features``: build (or check) the cached input features of every split
(`learned.features.dataset.build_all`)."""
from __future__ import annotations

import argparse
import time

from learned.cli._common import add_data_option
from learned.protocol.data import SCENES, SPLITS


def add_parser(sub) -> argparse.ArgumentParser:
    ft = sub.add_parser("features", help="build (or check) the cached SoFGAN input features of every split")
    ft.add_argument("--scenes", nargs="+", default=list(SCENES), metavar="SCENE",
                    help=f"scenes (default: {' '.join(SCENES)})")
    ft.add_argument("--splits", nargs="+", default=list(SPLITS), metavar="SPLIT",
                    help=f"splits (default: {' '.join(SPLITS)})")
    ft.add_argument("--obstacles", choices=("mask", "map", "none"), default="mask",
                    help="scene obstacles: mask (oracle.png), map (map.xml for ETH/HOTEL), none (default: mask)")
    ft.add_argument("--min-peds", type=int, default=1, help="minimum complete pedestrians per window (default: 1)")
    ft.add_argument("--bins", type=int, default=4, help="M, angle bins (default: 4)")
    ft.add_argument("--cache-dir", help="cache folder (default: .cache/features in the repository)")
    add_data_option(ft)
    return ft


def run(args: argparse.Namespace) -> int:
    from learned.features.dataset import build_all

    t0 = time.perf_counter()
    reports = build_all(tuple(args.scenes), tuple(args.splits), obstacles=args.obstacles, min_peds=args.min_peds,
                        cache_dir=args.cache_dir, n_bins=args.bins, data_root=args.data)
    for r in reports:
        print(f"{r.scene:>6} {r.split:<5} {r.num_peds:>6} pedestrian-windows {r.seconds:6.2f} s "
              f"{r.bytes / 1e6:6.1f} MB  {r.path}")
    total = sum(r.bytes for r in reports) / 1e6
    print(f"all: {time.perf_counter() - t0:.1f} s, {total:.1f} MB of cache")
    return 0
