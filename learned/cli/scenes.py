"""``sofgan scenes``: the scene obstacle files and their pictures (`learned.apps.scene_build`,
`learned.apps.scene_pictures`)."""
from __future__ import annotations

import argparse

from learned.protocol.data import SCENES


def add_parser(sub) -> argparse.ArgumentParser:
    sc = sub.add_parser("scenes", help="build the scene obstacle files (learned/protocol/assets/scenes) or draw their pictures")
    sc.add_argument("action", choices=("build", "draw"),
                    help="build: obstacles_*.wkt from oracle.png/H_sgan.txt/map.xml and the tracks; draw: docs/scenes/*.png")
    sc.add_argument("--scenes", nargs="+", default=list(SCENES), metavar="SCENE",
                    help=f"scenes (default: {' '.join(SCENES)})")
    sc.add_argument("--out", help="draw: output folder (default: docs/scenes)")
    sc.add_argument("--seed", type=int, default=0, help="draw: seed of the sampled tracks (default: 0)")
    return sc


def run(args: argparse.Namespace) -> int:
    if args.action == "build":
        from learned.apps.scene_build import build

        for f in build(tuple(args.scenes)):
            print(f"{f.path}: {f.shapes} shapes" + (f", {f.dropped} specks dropped" if f.dropped else "")
                  + (f", {f.note}" if f.note else ""))
        return 0
    from learned.apps.scene_pictures import DOCS_SCENES, draw_all

    out = args.out or DOCS_SCENES
    for scene, pct in draw_all(tuple(args.scenes), out, seed=args.seed).items():
        shares = ", ".join(f"{pct[s]:.2f}% outside {s} obstacles" for s in pct)
        print(f"{out}/{scene}.png: {shares}")
    return 0
