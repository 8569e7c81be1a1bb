"""The table of the shipped distilled goal decoders (docs/training.md), from their ``goal_decoder.json`` records.

    python -m bench.goal_decoder_table
"""
from __future__ import annotations

import json

from learned.model.checkpoint import WEIGHTS_ROOT
from learned.protocol.data import SCENES


def table() -> str:
    lines = ["| split | fit s | held-out RMSE m (mean / p99 error) | validation k-means goal FDE, agent: θ_d → θ_d′ "
             "| scene: θ_d → θ_d′ | best of 20 direct, agent: θ_d → θ_d′ |",
             "|---|---:|---|---|---|---|"]
    for scene in SCENES:
        path = WEIGHTS_ROOT / scene / "goal_decoder.json"
        if not path.is_file():
            lines.append(f"| {scene.upper()} | — | not shipped | | | |")
            continue
        r = json.loads(path.read_text(encoding="utf-8"))["record"]
        full, mine = r["validation"]["theta_d"], r["validation"]["distilled"]
        lines.append(f"| {scene.upper()} | {r['seconds']:.0f} | {r['rmse_m']:.3f} ({r['mean_error_m']:.3f} / "
                     f"{r['p99_error_m']:.3f}) | {full['fde_kmeans_agent']:.4f} → {mine['fde_kmeans_agent']:.4f} | "
                     f"{full['fde_kmeans_scene']:.4f} → {mine['fde_kmeans_scene']:.4f} | "
                     f"{full['fde_direct_agent']:.4f} → {mine['fde_direct_agent']:.4f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table())
