"""The results tables of docs/results.md from `sofgan evaluate --json` files.

Each row is a label and the JSON files of one model configuration, one file per scene or one for all scenes
(``sofgan evaluate --scenes S --json DIR/S_x.json``); the scenes of a row are merged in SPEC order and its
AVG recomputed as `learned.protocol.evaluate` does (the plain mean of the five scenes). A row that lacks a
scene shows "—" there and no AVG.

    python -m bench.results_table ROWS.json   # {"label": ["file", ...], ...}, paths relative to ROWS.json
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Mapping, Sequence

from learned.protocol.data import SCENES
from learned.protocol.evaluate import _average


def merge(files: Sequence[Path]) -> dict[str, dict]:
    """Per-scene results of several `sofgan evaluate` JSON files (a missing file is a scene not measured;
    a scene in two files is an error)."""
    out: dict[str, dict] = {}
    for f in files:
        if not Path(f).is_file():  # not measured: "—"
            continue
        for scene, r in json.loads(Path(f).read_text(encoding="utf-8"))["results"].items():
            if scene == "avg":
                continue
            if scene in out:
                raise ValueError(f"{scene} appears twice in the files of one row ({f})")
            out[scene] = r
    if len(out) == len(SCENES):
        out["avg"] = _average([out[s] for s in SCENES])
    return out


def table(rows: Mapping[str, dict[str, dict]], cell, title: str) -> str:
    cols = [*SCENES, "avg"]
    lines = [title, "", "| model | " + " | ".join(c.upper() for c in cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for label, res in rows.items():
        lines.append(f"| {label} | " + " | ".join(cell(res[c]) if c in res else "—" for c in cols) + " |")
    return "\n".join(lines)


def tables(rows: Mapping[str, dict[str, dict]], decimals: int = 2) -> str:
    """Scene mode, agent mode and %c tables (mADE/mFDE in m with ``decimals``, %c with 3) and, when every
    result has it, the crossing table (paths crossing a static obstacle of the scene maps, predicted/true %)."""
    err = lambda mode: (lambda r: f"{r[mode]['ade']:.{decimals}f}/{r[mode]['fde']:.{decimals}f}")  # noqa: E731
    parts = [
        table(rows, err("scene_mode"), "mADE/mFDE (m), **scene mode** (best sample per window):"),
        table(rows, err("agent_mode"), "mADE/mFDE (m), **agent mode** (best sample per pedestrian):"),
        table(rows, lambda r: f"{r['collision_pct']:.3f}", "`%c`:"),
    ]
    if all("crossing_pct" in r for res in rows.values() for r in res.values()):
        parts.append(table(rows, lambda r: f"{r['crossing_pct']['predicted']:.2f}/{r['crossing_pct']['true']:.2f}",
                           "Paths crossing a static obstacle of the scene maps (%, every sample / the true paths):"))
    return "\n\n".join(parts) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rows", help="a JSON object: row label -> list of evaluate JSON files")
    ap.add_argument("--decimals", type=int, default=2, help="decimals of mADE/mFDE (default 2)")
    args = ap.parse_args()
    spec = Path(args.rows)
    rows = {label: merge([spec.parent / f for f in files])
            for label, files in json.loads(spec.read_text(encoding="utf-8")).items()}
    print(tables(rows, args.decimals), end="")


if __name__ == "__main__":
    main()
