"""The crowd preset's verification table and pictures (docs/verification.md), from `sfm.verification`.

Usage::

    python -m bench.verification            # every scenario at dt 0.01, 0.05 and 0.1 s, and the paper's
                                            # parameters at 0.05 s beside them; about 4 min

Writes ``bench/results/verification/table.md`` (one row per scenario: PASS/FAIL and the numbers at each
time step), ``fundamental_diagram.png`` (mean speed against density at the three time steps, Weidmann's
curve, and the paper's parameters) and ``bottleneck.png`` (the 1 m door at dt = 0.05 s: trajectories
coloured by time, the walls).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bench._common import RESULTS, machine

DTS = (0.01, 0.05, 0.1)
OUT = RESULTS / "verification"


def _cell(check) -> str:
    nums = ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in check.numbers.items())
    return f"{'PASS' if check.passed else '**FAIL**'}: {nums}"


def table(out: Path) -> tuple[str, dict]:
    import sfm
    from sfm.verification import SCENARIOS

    crowd, paper = sfm.Params.crowd(), sfm.Params()
    lines = ["| scenario | criterion | " + " | ".join(f"crowd preset, dt {dt:g} s" for dt in DTS)
             + " | paper's parameters, dt 0.05 s |",
             "|---|---|" + "---|" * (len(DTS) + 1)]
    keep = {}
    t0 = time.perf_counter()
    for name, fn in SCENARIOS.items():
        checks = {dt: fn(crowd, dt) for dt in DTS}
        base = _cell(fn(paper, 0.05))
        keep[name] = checks
        cells = [_cell(checks[dt]) for dt in DTS]
        lines.append(f"| `{name}` | {checks[0.05].criterion} | " + " | ".join(cells) + f" | {base} |")
        print(f"{name}: " + "; ".join(c.line() for c in checks.values()), flush=True)
    head = (f"Machine: {machine()}. Command: `python -m bench.verification` ({time.perf_counter() - t0:.0f} s). "
            "`sofgan simulate --scenario NAME [--dt DT] [--paper]` runs one row.\n\n")
    text = head + "\n".join(lines) + "\n"
    (out / "table.md").write_text(text, encoding="utf-8")
    return text, keep


def fundamental_diagram_png(out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import sfm
    from sfm.verification import corridor_speed, weidmann

    rho = np.array([0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    fine = np.linspace(0.4, 3.2, 100)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.plot(fine, weidmann(fine), "k-", lw=2, label="Weidmann 1993")
    for dt, marker in zip(DTS, "os^"):
        v = [corridor_speed(r, sfm.Params.crowd(), dt) for r in rho]
        ax.plot(rho, v, marker + "--", label=f"crowd preset, dt {dt:g} s")
    v = [corridor_speed(r, sfm.Params(), 0.05) for r in rho]
    ax.plot(rho, v, "x:", color="0.5", label="paper's parameters, dt 0.05 s")
    ax.set_xlabel("density (people / m²)")
    ax.set_ylabel("mean speed (m/s)")
    ax.set_title("Fundamental diagram: uni-directional flow, periodic 20 m × 4 m corridor", fontsize=10)
    ax.set_ylim(0, 1.6)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fundamental_diagram.png", dpi=110)
    plt.close(fig)


def bottleneck_png(check, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    traj = check.trajectory  # [T, N, 2]
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    t = np.arange(traj.shape[0]) * 0.05
    for i in range(traj.shape[1]):
        ax.scatter(traj[::10, i, 0], traj[::10, i, 1], c=t[::10], s=2, cmap="viridis", vmin=0, vmax=t[-1])
    ax.plot([-6, -0.5], [0, 0], "k-", lw=3)
    ax.plot([0.5, 6], [0, 0], "k-", lw=3)
    ax.set_xlim(-6, 6)
    ax.set_ylim(-12.5, 9)
    ax.set_aspect("equal")
    ax.set_title(f"1 m door, 100 people, crowd preset, dt 0.05 s: {check.numbers['flow']:.2f} P/(m s), "
                 f"closest {check.numbers['closest_m']:.2f} m", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    sm = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(0, t[-1]))
    fig.colorbar(sm, ax=ax, label="time (s)", shrink=0.8)
    fig.tight_layout()
    fig.savefig(out / "bottleneck.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=OUT, help="output folder (default bench/results/verification)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    text, checks = table(args.out)
    fundamental_diagram_png(args.out)
    bottleneck_png(checks["bottleneck-1m"][0.05], args.out)
    print(text)
    print(f"wrote {args.out}/table.md, fundamental_diagram.png, bottleneck.png")


if __name__ == "__main__":
    main()
