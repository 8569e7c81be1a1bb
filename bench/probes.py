"""The probe pictures: what the samples do around a robot on the path, a wall ahead and two robot plans,
with the generator (before) and the scene rollout (after).

    python -m bench.probes [--scene zara1] [--out docs/probes.png] [--plans-out docs/robot_plans.png]

Shipped weights, 20 samples of 1000 -> 20 k-means goals, seed 0 (the probes of tests/runtime/test_scene_probes.py).
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
from shapely.geometry import box

import sfm
from learned import Predictor

STEP = 0.4


def walker(start, velocity, steps: int = 8) -> np.ndarray:
    t = (np.arange(steps) - (steps - 1)) * STEP
    return np.asarray(start, float) + t[:, None] * np.asarray(velocity, float)


def _panel(ax, walk, result, title, robots=(), walls=(), plans=()):
    from matplotlib.patches import Circle, Polygon as Patch

    for wall in walls:
        ax.add_patch(Patch(np.asarray(wall.exterior.coords), color="0.4"))
    for s in result.samples[:, 0]:
        ax.plot(np.r_[walk[-1, 0], s[:, 0]], np.r_[walk[-1, 1], s[:, 1]], color="tab:red", lw=0.8, alpha=0.7)
    ax.plot(walk[:, 0], walk[:, 1], "o-", color="k", ms=2.5, lw=1.2)
    for r in robots:
        ax.add_patch(Circle(r, 0.3, color="tab:blue", alpha=0.8))
    for plan, colour in plans:
        ax.plot(plan[:, 0], plan[:, 1], "s--", color=colour, ms=2.5, lw=1.0)
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlim(-3.5, 6.5)
    ax.set_ylim(-2.5, 2.5)
    ax.tick_params(labelsize=7)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="zara1")
    parser.add_argument("--out", default="docs/probes.png")
    parser.add_argument("--plans-out", default="docs/robot_plans.png")
    args = parser.parse_args(argv)
    from matplotlib.figure import Figure

    predictor = Predictor.from_pretrained(args.scene, threads=2)
    rollout = predictor.sampling_options(None, 20, "kmeans")
    generator = dataclasses.replace(rollout, path="generator", rollout=None)
    walk = walker([0.0, 0.0], [1.2, 0.0])
    wall = box(2.0, -2.5, 2.2, 2.5)
    fig = Figure(figsize=(10, 5.2), dpi=120)
    axes = fig.subplots(2, 2)
    for row, (opts, name) in enumerate(((generator, "generator (before)"), (rollout, "scene rollout (after)"))):
        robot = predictor.predict(walk[None], robots=[[1.5, 0.0]], options=opts, seed=0)
        walled = predictor.predict(walk[None], obstacles=sfm.Obstacles.from_geometries([wall]), options=opts, seed=0)
        _panel(axes[row, 0], walk, robot, f"{name}: a robot standing 1.5 m ahead", robots=[[1.5, 0.0]])
        _panel(axes[row, 1], walk, walled, f"{name}: a wall 2 m ahead", walls=[wall])
    fig.suptitle(f"{args.scene} weights, 20 samples (k-means 1000 -> 20), seed 0", fontsize=10)
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out)
    print(f"wrote {args.out}")

    # The same person, two robot plans: the robot comes toward the person along its line, or steps aside.
    toward = np.column_stack([4.0 - 0.25 * np.arange(1, 13), np.zeros(12)])
    aside = np.column_stack([np.full(12, 4.0), 0.25 * np.arange(1, 13)])
    fig = Figure(figsize=(10, 2.8), dpi=120)
    axes = fig.subplots(1, 2)
    for ax, plan, title in ((axes[0], toward, "robot plan: toward the person"),
                            (axes[1], aside, "robot plan: step aside")):
        r = predictor.predict(walk[None], robots=[[4.0, 0.0]], robot_plans=plan[None], options=rollout, seed=0)
        _panel(ax, walk, r, title, robots=[[4.0, 0.0]], plans=[(np.vstack([[4.0, 0.0], plan]), "tab:blue")])
    fig.tight_layout()
    fig.savefig(args.plans_out)
    print(f"wrote {args.plans_out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
