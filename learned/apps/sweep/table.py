"""A sweep's results as one table: JSON (every number, per seed) and Markdown (mean ± std over seeds).

Prediction rows are (label, evaluation) pairs and their columns the five scenes and AVG, with agent- and
scene-mode mADE/mFDE and %c; AVG is taken per seed over the five scenes (as `sofgan evaluate` does) and
only for seeds that have all five. Training rows give the training minutes per split. Simulation rows
are (label, parameter point) with the scenario's numbers. The standard deviation is the sample one
(``ddof=1``); a cell of one seed shows no ± (its std is null in the JSON). Values that are not finite (a
scenario's closest approach when fewer than two people walked) are left out of a cell and counted.
"""
from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any, Iterable, Mapping

from learned.apps.sweep.grid import RESULT_FILE, Grid
from learned.protocol.data import SCENES

TABLE_JSON = "table.json"
TABLE_MD = "table.md"
PREDICTION_METRICS = (("agent_mode", "ade"), ("agent_mode", "fde"), ("scene_mode", "ade"), ("scene_mode", "fde"))


def load_archive(*paths: str | Path) -> dict[str, dict[str, Any]]:
    """The results recorded in earlier ``table.json`` files, by job key (the first file wins).

    An archive stands in for job folders that are gone (another machine, a wiped disk, a committed
    table): `collect` takes a job's result from it when the folder has none, and `run_sweep` does not
    run that job again. Only results that carry their job's ``key`` count.
    """
    out: dict[str, dict[str, Any]] = {}
    for path in paths:
        try:
            table = json.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ValueError(f"archive {path}: not a readable table.json ({exc})") from None
        for r in table.get("results", []):
            if "key" in r:
                out.setdefault(r["key"], r)
    return out


def collect(grid: Grid, sweep_dir: str | Path,
            archive: Mapping[str, Mapping[str, Any]] | None = None) -> list[dict[str, Any]]:
    """The ``result.json`` of every finished job of ``grid`` (else its ``archive`` entry), in grid order,
    under the row label and seed the grid gives the job now (a label renamed in the grid renames the row;
    nothing runs again). Each result carries its job's ``key`` and ``name``."""
    out = []
    for job in grid.jobs:
        path = job.folder(Path(sweep_dir)) / RESULT_FILE
        if path.is_file():
            result = json.loads(path.read_text(encoding="utf-8"))
        elif archive is not None and job.key in archive:
            result = dict(archive[job.key])
        else:
            continue
        out.append({**result, "label": job.label, "seed": job.seed, "key": job.key, "name": job.name})
    return out


def mean_std(values: Iterable[float]) -> tuple[float | None, float | None, int]:
    """Mean, sample std (None for one value) and count of the finite values (None, None, 0 for none)."""
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    if not v:
        return None, None, 0
    m = sum(v) / len(v)
    s = math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else None
    return m, s, len(v)


def build_table(results: list[Mapping[str, Any]]) -> dict[str, Any]:
    """Aggregate job results into the table's JSON form."""
    evals: dict[tuple[str, str], dict[str, dict[int, dict]]] = defaultdict(lambda: defaultdict(dict))
    trains: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    sims: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in results:
        if r["kind"] == "evaluate":
            evals[(r["label"], r["evaluation"])][r["scene"]][r["seed"]] = r["metrics"]
        elif r["kind"] == "train":
            trains[r["label"]][r["scene"]].append(r["train_seconds"] / 60.0)
        else:
            sims[(r["label"], json.dumps(r["point"], sort_keys=True))].append(r["metrics"])
    prediction = []
    for (label, evaluation), by_scene in evals.items():
        cells: dict[str, dict] = {}
        for scene in SCENES:
            if scene in by_scene:
                cells[scene] = _cell(by_scene[scene])
        complete = set.intersection(*(set(by_scene.get(s, {})) for s in SCENES))
        if complete:
            per_seed_avg = {seed: {"agent_mode": {m: sum(by_scene[s][seed]["agent_mode"][m] for s in SCENES) / len(SCENES)
                                                  for m in ("ade", "fde")},
                                   "scene_mode": {m: sum(by_scene[s][seed]["scene_mode"][m] for s in SCENES) / len(SCENES)
                                                  for m in ("ade", "fde")},
                                   "collision_pct": sum(by_scene[s][seed]["collision_pct"] for s in SCENES) / len(SCENES)}
                            for seed in sorted(complete)}
            cells["avg"] = _cell(per_seed_avg)
        prediction.append({"label": label, "evaluation": evaluation, "cells": cells})
    training = [{"label": label, "cells": {s: _stats(v) for s, v in by_scene.items()}}
                for label, by_scene in trains.items()]
    simulation = []
    for (label, point), runs in sims.items():
        names = list(runs[0])
        simulation.append({"label": label, "point": json.loads(point),
                           "metrics": {n: _stats([run[n] for run in runs]) for n in names}})
    return {"prediction": prediction, "training": training, "simulation": simulation}


def _stats(values: list[float]) -> dict[str, Any]:
    """``mean``, ``std`` (None for one value), ``n`` finite values and ``nonfinite`` (NaN or inf: left out)."""
    m, s, n = mean_std(values)
    return {"mean": m, "std": s, "n": n, "nonfinite": len(values) - n}


def _cell(by_seed: Mapping[int, Mapping]) -> dict[str, Any]:
    seeds = sorted(by_seed)
    cell: dict[str, Any] = {"seeds": seeds}
    for mode, metric in PREDICTION_METRICS:
        cell[f"{mode}_{metric}"] = _stats([by_seed[s][mode][metric] for s in seeds])
    cell["collision_pct"] = _stats([by_seed[s]["collision_pct"] for s in seeds])
    return cell


def _pm(stat: Mapping[str, float], digits: int = 2) -> str:
    if stat["n"] == 0:
        return "—"
    text = f"{stat['mean']:.{digits}f}"
    text += f"±{stat['std']:.{digits}f}" if stat["n"] > 1 else ""
    return text + (f" ({stat['nonfinite']} not finite)" if stat.get("nonfinite") else "")


def _seeds(cells: Mapping[str, Mapping]) -> str:
    """The seeds of a row; when AVG has fewer (a seed lacks a scene), those too."""
    every = sorted({s for c, cell in cells.items() if c != "avg" for s in cell["seeds"]})
    text = ",".join(map(str, every))
    if "avg" in cells and cells["avg"]["seeds"] != every:
        text += f" (AVG: {','.join(map(str, cells['avg']['seeds']))})"
    return text


def to_markdown(table: Mapping[str, Any]) -> str:
    """The Markdown tables of a `build_table` result."""
    parts = []
    cols = [*SCENES, "avg"]
    header = "| model | evaluation | seeds | " + " | ".join(c.upper() for c in cols) + " |\n"
    rule = "|---|---|---|" + "---|" * len(cols) + "\n"
    if table["prediction"]:
        for title, mode in (("Agent mode (best sample per pedestrian), mADE/mFDE in m", "agent_mode"),
                            ("Scene mode (best sample per window), mADE/mFDE in m", "scene_mode")):
            lines = [f"**{title}**, mean ± std over seeds\n\n", header, rule]
            for row in table["prediction"]:
                cells = row["cells"]
                seeds = _seeds(cells)
                vals = [f"{_pm(cells[c][f'{mode}_ade'])}/{_pm(cells[c][f'{mode}_fde'])}" if c in cells else "—"
                        for c in cols]
                lines.append(f"| {row['label']} | {row['evaluation']} | {seeds} | " + " | ".join(vals) + " |\n")
            parts.append("".join(lines))
        lines = ["**%c** (collisions, paper eq. 39), mean ± std over seeds\n\n", header, rule]
        for row in table["prediction"]:
            cells = row["cells"]
            seeds = _seeds(cells)
            vals = [_pm(cells[c]["collision_pct"], 3) if c in cells else "—" for c in cols]
            lines.append(f"| {row['label']} | {row['evaluation']} | {seeds} | " + " | ".join(vals) + " |\n")
        parts.append("".join(lines))
    if table["training"]:
        lines = ["**Training time** per split, minutes (both stages; epochs and validation), mean ± std over seeds\n\n",
                 "| model | " + " | ".join(s.upper() for s in SCENES) + " |\n", "|---|" + "---|" * len(SCENES) + "\n"]
        for row in table["training"]:
            vals = [_pm(row["cells"][s], 1) if s in row["cells"] else "—" for s in SCENES]
            lines.append(f"| {row['label']} | " + " | ".join(vals) + " |\n")
        parts.append("".join(lines))
    if table["simulation"]:
        by_label: dict[str, list] = defaultdict(list)
        for row in table["simulation"]:
            by_label[row["label"]].append(row)
        for label, rows in by_label.items():
            params = sorted({k for r in rows for k in r["point"]})
            metrics = list(rows[0]["metrics"])
            lines = [f"**{label}**, mean ± std over seeds\n\n",
                     "| " + " | ".join(params + metrics + ["seeds"]) + " |\n",
                     "|" + "---|" * (len(params) + len(metrics) + 1) + "\n"]
            for r in rows:
                vals = [str(r["point"].get(p, "")) for p in params]
                vals += [_pm(r["metrics"][m], 3) for m in metrics]
                vals.append(str(next(iter(r["metrics"].values()))["n"]))
                lines.append("| " + " | ".join(vals) + " |\n")
            parts.append("".join(lines))
    return "\n".join(parts)


def write_table(grid: Grid, sweep_dir: str | Path, also_to: str | Path | None = None,
                archive: Mapping[str, Mapping[str, Any]] | None = None) -> tuple[Path, Path]:
    """Collect (with `collect`'s ``archive``), aggregate and write ``table.json`` and ``table.md`` into the
    sweep folder (and ``also_to``); returns the paths of the last pair written."""
    results = collect(grid, sweep_dir, archive)
    table = {"grid": grid.name, "results": results, **build_table(results)}
    for out in [Path(sweep_dir)] + ([Path(also_to)] if also_to is not None else []):
        out.mkdir(parents=True, exist_ok=True)
        js, md = out / TABLE_JSON, out / TABLE_MD
        js.write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
        md.write_text(to_markdown(table), encoding="utf-8")
    return js, md
