"""The fitted scene rollouts of the shipped weights as Markdown tables (docs/training.md).

    python -m bench.rollout_table [--weights learned/weights]

Reads ``<split>/rollout.json`` (`sofgan train --stage rollout`): the fitted values, the fit's training and
validation scores (true goals, one sample), and how much each parameter matters (the training objective's ADE
and close approaches with the parameter at half and at twice its value).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from learned.model.checkpoint import WEIGHTS_ROOT
from learned.model.rollout import ROLLOUT_FILE
from learned.protocol.data import SCENES


def tables(root: Path) -> str:
    fits = {s: json.loads((root / s / ROLLOUT_FILE).read_text())
            for s in SCENES if (root / s / ROLLOUT_FILE).is_file()}
    lines = ["| split | k_v 1/s | k_p 1/s² | person A / B | obstacle A / B | robot A | radius m | fit s "
             "| train ADE m: start → fitted | val ADE m: default → fitted | within 0.3 m %: rollout / true |",
             "|---|---:|---:|---|---|---:|---:|---:|---|---|---|"]
    for s, d in fits.items():
        f = d["fit"]
        lines.append(
            f"| {s.upper()} | {d['k_v']:.3g} | {d['k_p']:.3g} | {d['person']['A']:.3g} / {d['person']['B']:.3g} | "
            f"{d['obstacle']['A']:.3g} / {d['obstacle']['B']:.3g} | {d['robot']['A']:.3g} | {d['radius']:.2g} | "
            f"{f['seconds']:.0f} | {f['start']['ade']:.3f} → {f['fitted']['ade']:.3f} | "
            f"{f['validation']['default']['ade']:.3f} → {f['validation']['fitted']['ade']:.3f} | "
            f"{f['fitted']['close_pct']:.2f} / {f['fitted']['true_close_pct']:.2f} |")
    names = list(next(iter(fits.values()))["fit"]["sensitivity"]) if fits else []
    lines += ["", "How much each parameter matters: training ADE (m) with it at half / twice its fitted value (the "
              "fitted ADE in the first table); in brackets the share of pedestrian-frames within 0.3 m of another (%).",
              "", "| split | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for s, d in fits.items():
        sens = d["fit"]["sensitivity"]
        cells = [f"{sens[n]['x0.5']['ade']:.3f} ({sens[n]['x0.5']['close_pct']:.2f}) / "
                 f"{sens[n]['x2']['ade']:.3f} ({sens[n]['x2']['close_pct']:.2f})" for n in names]
        lines.append(f"| {s.upper()} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, default=WEIGHTS_ROOT)
    print(tables(parser.parse_args(argv).weights), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
