"""The two choices of delta in the Zanlungo force (SPEC 2.3) on the head-on scenario.

``current`` (the paper's eq. 3) puts the current distance in the exponent, ``predicted`` (Zanlungo et al.
2011) the predicted distance at the time of closest approach. Two people 10 m apart walk towards each
other at 1.3 m/s with a small lateral offset; we record the closest distance of their centres, the largest
lateral deviation from the straight line, and the time until they are side by side.

Usage: ``python -m bench.delta_comparison`` -> ``bench/results/delta.md`` and ``bench/results/delta.png``.
"""
from __future__ import annotations

import numpy as np

import sfm
from bench._common import RESULTS

OFFSETS = (0.0, 0.05, 0.3, 0.6)  # m, lateral offset of the second walker
DT = 0.05
STEPS = 400  # 20 s


def head_on(delta: str, offset: float) -> tuple[dict, np.ndarray]:
    state = sfm.State.create([[-5.0, 0.0], [5.0, offset]], [[5.0, 0.0], [-5.0, offset]], [[1.3, 0.0], [-1.3, 0.0]])
    _, traj = sfm.rollout(state, STEPS, DT, params=sfm.Params(delta=delta))
    gap = np.linalg.norm(traj[:, 0] - traj[:, 1], axis=1)
    side_by_side = np.flatnonzero(traj[:, 0, 0] >= traj[:, 1, 0])
    lateral = max(np.abs(traj[:, 0, 1]).max(), np.abs(traj[:, 1, 1] - offset).max())
    return {
        "closest_m": float(gap.min()),
        "lateral_m": float(lateral),
        "pass_s": float(side_by_side[0] * DT) if side_by_side.size else float("nan"),
        "home": bool(traj[-1, 0, 0] > 4.5 and traj[-1, 1, 0] < -4.5),
    }, traj


def main() -> None:
    out = RESULTS
    out.mkdir(parents=True, exist_ok=True)
    lines = [
        "Head-on encounter: two walkers 10 m apart on parallel lanes, 1.3 m/s, default parameters, dt 0.05 s, 20 s.",
        "Command: `python -m bench.delta_comparison`. Free walking would pass after 10 / 2.6 = 3.85 s.",
        "",
        "| lateral offset (m) | delta | closest distance (m) | max lateral deviation (m) | time to pass (s) | both home |",
        "|---:|---|---:|---:|---:|:---:|",
    ]
    trajs = {}
    for offset in OFFSETS:
        for delta in ("current", "predicted"):
            r, traj = head_on(delta, offset)
            trajs[(offset, delta)] = traj
            lines.append(f"| {offset:.2f} | {delta} | {r['closest_m']:.3f} | {r['lateral_m']:.3f} | "
                         f"{r['pass_s']:.2f} | {'yes' if r['home'] else 'no'} |")
    text = "\n".join(lines) + "\n"
    (out / "delta.md").write_text(text)
    print(text)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(OFFSETS), 1, figsize=(7, 1.7 * len(OFFSETS)), sharex=True)
    for ax, offset in zip(axes, OFFSETS):
        for delta, color in (("current", "tab:blue"), ("predicted", "tab:orange")):
            traj = trajs[(offset, delta)]
            for a in range(2):
                ax.plot(traj[:, a, 0], traj[:, a, 1], color=color, lw=1.2, ls="-" if a == 0 else "--",
                        label=f"delta = {delta}" if a == 0 else None)
        ax.set_ylabel(f"y (m)\noffset {offset:g}")
        ax.set_ylim(-0.8, 1.2)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("x (m)")
    fig.suptitle("Head-on encounter, two delta choices (solid: walker from the left, dashed: from the right)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "delta.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
