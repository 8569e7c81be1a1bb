"""The fundamental diagram in a periodic corridor: our crowd preset against Weidmann and JuPedSim, same run.

Usage::

    python -m bench.fundamental_diagram      # about 2 min on two cores

A 20 m x 4 m corridor whose ends meet (`sfm.Periodic`), walls along both sides, people started on a jittered
lattice at each density (0.5-3 P/m²), the mean speed along the walking direction over the second 10 s of a
20 s run (`sfm.verification.corridor_speed`). Uni-directional (everybody +x) and bi-directional (every other
person of the lattice walks -x) flow. Ours: `sfm.step` with `sfm.Params.crowd()` at dt 0.01, 0.05 and 0.1 s.
JuPedSim (PyPI ``jupedsim``): its social force model and its collision-free speed model (its default) at
its default dt 0.01 s, 0.2 m bodies and Weidmann's free speed 1.34 m/s, in the same corridor wrapped by
hand (`bench.peers.jupedsim_corridor`: no neighbours across the seam there). Weidmann (1993) is a
uni-directional curve; bi-directional flow is drawn against it too, as users compare them.

Writes ``bench/results/fundamental_diagram/``: ``table.md``, ``results.json`` and ``fundamental_diagram.png``.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from bench._common import RESULTS, machine

DENSITIES = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
DTS = (0.01, 0.05, 0.1)
FLOWS = ("uni", "bi")
OUT = RESULTS / "fundamental_diagram"


def measure() -> dict:
    """``{flow: {label: [speed per density]}}``, and JuPedSim's waits per run under ``"waits"``."""
    import sfm
    from bench.peers.jupedsim_corridor import MODELS, corridor_speed as jupedsim_speed
    from sfm.verification import corridor_speed

    out: dict = {"densities": list(DENSITIES), "seconds": {}}
    for flow in FLOWS:
        bi = flow == "bi"
        rows, waits = {}, {}
        for dt in DTS:
            t0 = time.perf_counter()
            rows[f"ours, crowd preset, dt {dt:g} s"] = [corridor_speed(r, sfm.Params.crowd(), dt, bidirectional=bi)
                                                        for r in DENSITIES]
            out["seconds"][f"{flow} ours dt {dt:g}"] = time.perf_counter() - t0
        for model in MODELS:
            t0 = time.perf_counter()
            runs = [jupedsim_speed(model, r, bidirectional=bi) for r in DENSITIES]
            rows[f"JuPedSim {model}, dt 0.01 s"] = [v for v, _ in runs]
            waits[model] = [w for _, w in runs]
            out["seconds"][f"{flow} JuPedSim {model}"] = time.perf_counter() - t0
        out[flow] = rows
        out[f"{flow}_waits"] = waits
        for label, v in rows.items():
            print(f"{flow:3s} {label:42s} " + " ".join(f"{x:.3f}" for x in v), flush=True)
    return out


def table(results: dict) -> str:
    from sfm.verification import weidmann

    target = weidmann(np.array(DENSITIES))
    head = "| flow | model | " + " | ".join(f"{r:g} P/m²" for r in DENSITIES) + " | RMS to Weidmann | falls |"
    lines = [head, "|---|---|" + "---:|" * (len(DENSITIES) + 2),
             "| | Weidmann 1993 | " + " | ".join(f"{v:.2f}" for v in target) + " | | |"]
    for flow in FLOWS:
        for label, v in results[flow].items():
            v = np.array(v)
            rms = float(np.sqrt(np.mean((v - target) ** 2)))
            falls = "yes" if np.all(np.diff(v) < 0) else "no"
            lines.append(f"| {flow} | {label} | " + " | ".join(f"{x:.2f}" for x in v) + f" | {rms:.3f} | {falls} |")
    waits = "; ".join(f"{flow} {model}: " + ", ".join(str(w) for w in ws)
                      for flow in FLOWS for model, ws in results[f"{flow}_waits"].items())
    return ("Mean speed along the walking direction, m/s (second 10 s of 20 s). " + f"Machine: {machine()}. "
            "Command: `python -m bench.fundamental_diagram`.\n\n" + "\n".join(lines) + "\n\n"
            "JuPedSim wraps by hand: a wrap waits while a body stands on the entry (waits per density, 0.5 to "
            f"3 P/m²: {waits}).\n")


def picture(results: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sfm.verification import weidmann

    fine = np.linspace(0.4, 3.2, 100)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4), sharey=True)
    for ax, flow in zip(axes, FLOWS):
        ax.plot(fine, weidmann(fine), "k-", lw=2, label="Weidmann 1993 (uni-directional)")
        for (label, v), style in zip(results[flow].items(), ("o--", "s-", "^--", "x:", "d:")):
            ax.plot(DENSITIES, v, style, label=label)
        ax.set_title(f"{'uni' if flow == 'uni' else 'bi'}-directional flow, periodic 20 m × 4 m corridor",
                     fontsize=10)
        ax.set_xlabel("density (people / m²)")
        ax.grid(alpha=0.3)
        ax.set_ylim(0, 1.6)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("mean speed along the walking direction (m/s)")
    fig.tight_layout()
    fig.savefig(out / "fundamental_diagram.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=OUT, help="output folder (default bench/results/fundamental_diagram)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    results = measure()
    (args.out / "results.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    text = table(results)
    (args.out / "table.md").write_text(text, encoding="utf-8")
    picture(results, args.out)
    print(text)
    print(f"wrote {args.out}/table.md, results.json, fundamental_diagram.png")


if __name__ == "__main__":
    main()
