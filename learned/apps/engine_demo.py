"""The engine demo, ``sofgan simulate``: a small crowd simulated through the engine (``make demo`` is the
predictor's replay of ZARA1, `learned.apps.replay`).

Two groups cross a hall with four pillars in counter-flow; one robot (kind 1) crosses the hall
diagonally among them. The demo prints what happened and writes a PNG of the trajectories.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from shapely.geometry import LineString, box

from sfm import ROBOT, Obstacles, State
from sfm.scenes import DT, closest_approach, lattice, simulate

HALL = (0.0, 0.0, 24.0, 12.0)  # xmin, ymin, xmax, ymax, m


def hall_obstacles() -> list:
    """Walls of the hall (one closed line string) and four pillars."""
    x0, y0, x1, y1 = HALL
    walls = LineString([(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)])
    pillars = [box(cx - 0.5, cy - 0.5, cx + 0.5, cy + 0.5) for cx in (9.0, 15.0) for cy in (4.0, 8.0)]
    return [walls, *pillars]


def run_demo(out_dir: str | Path = "demo_output", n_agents: int = 60, seconds: float = 20.0, seed: int = 0) -> dict:
    """Simulate, print a summary, write ``<out_dir>/trajectories.png``; returns the summary."""
    if n_agents < 2:
        raise ValueError(f"n_agents must be at least 2, got {n_agents}")
    rng = np.random.default_rng(seed)
    obstacles = Obstacles.from_geometries(hall_obstacles())
    half = n_agents // 2
    left = _start_area(half, 0.8, 4.4, rng)
    right = _start_area(n_agents - half, HALL[2] - 4.4, HALL[2] - 0.8, rng)
    positions = np.concatenate([left, right])
    goals = np.column_stack([np.where(np.arange(n_agents) < half, HALL[2] - 0.8, 0.8), rng.uniform(1.0, 11.0, n_agents)])
    state = State.create(positions, goals, desired_speed=rng.normal(1.3, 0.15, n_agents).clip(0.8, 1.8))
    state = state.add([[1.0, 6.0]], [[23.0, 6.0]], kinds=[ROBOT], desired_speed=1.0)

    dt = DT
    steps = int(round(seconds / dt))
    t0 = time.perf_counter()
    final, traj = simulate(state, seconds, dt, obstacles)
    elapsed = time.perf_counter() - t0

    people = final.kinds == 0
    closest = closest_approach(traj[:, people], dt, min_speed=0.3)  # two walking people
    arrived = int(np.sum(np.linalg.norm(final.positions - final.goals, axis=1)[people] < 1.0))
    summary = {
        "agents": int(people.sum()),
        "robots": int((~people).sum()),
        "steps": steps,
        "simulated_s": steps * dt,
        "wall_s": elapsed,
        "ms_per_step": 1000 * elapsed / steps,
        "arrived": arrived,
        "closest_pair_m": closest,
        "mean_speed": float(np.linalg.norm(final.velocities[people], axis=1).mean()),
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    png = out / "trajectories.png"
    _plot(traj, final.kinds, state.goals, png)
    print(
        f"sfm demo: {summary['agents']} people and {summary['robots']} robot crossed a 24 x 12 m hall with "
        f"4 pillars for {summary['simulated_s']:.0f} s ({steps} steps of {dt} s) in {elapsed:.2f} s wall "
        f"({summary['ms_per_step']:.2f} ms/step; a first run also compiles the kernels).\n"
        f"  {arrived}/{summary['agents']} people are within 1 m of their goal; two walking people came "
        f"as close as {closest:.2f} m (centres); final mean speed {summary['mean_speed']:.2f} m/s.\n"
        f"  trajectories: {png}"
    )
    return summary


def _start_area(n: int, x0: float, x1: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` start positions on a jittered lattice (`sfm.scenes.lattice`) filling ``[x0, x1] x`` the hall's
    height, 1 m from its walls, with a pitch that leaves at least ``n`` places."""
    area = (x0, 1.0, x1, HALL[3] - 1.0)
    return lattice(rng, n, area, spacing=float(np.sqrt((x1 - x0) * (HALL[3] - 2.0) / n)))


def _plot(traj: np.ndarray, kinds: np.ndarray, goals: np.ndarray, path: Path) -> None:
    from matplotlib.figure import Figure  # not pyplot: no backend chosen for the whole process

    fig = Figure(figsize=(10, 5.4))
    ax = fig.subplots()
    for geom in hall_obstacles():
        if geom.geom_type == "Polygon":
            ax.fill(*geom.exterior.xy, color="0.4")
        else:
            ax.plot(*geom.xy, color="0.2", lw=2)
    rightwards = goals[:, 0] > traj[0, :, 0]
    for a in range(traj.shape[1]):
        if kinds[a] == ROBOT:
            ax.plot(traj[:, a, 0], traj[:, a, 1], color="k", lw=2.2, label="robot")
            ax.plot(*traj[-1, a], "ks", ms=7)
            continue
        color = "tab:blue" if rightwards[a] else "tab:red"
        ax.plot(traj[:, a, 0], traj[:, a, 1], color=color, lw=0.8, alpha=0.8)
        ax.plot(*traj[0, a], "o", color=color, ms=3, alpha=0.6)
        ax.plot(*traj[-1, a], ">" if rightwards[a] else "<", color=color, ms=5)
    ax.set_aspect("equal")
    ax.set_xlim(HALL[0] - 0.5, HALL[2] + 0.5)
    ax.set_ylim(HALL[1] - 0.5, HALL[3] + 0.5)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("sfm: counter-flow through a hall (blue walks right, red left, black the robot)")
    ax.legend(loc="upper center", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
