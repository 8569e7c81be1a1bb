"""What a training writes as it goes: the epoch log (``log.csv``), the goal stage's log, and the curves
(``curves.png``). Each file is written to a temporary one first, so an interruption leaves the old one.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

from learned.model.goals import history_columns

LOG_FILE = "log.csv"

CURVES_FILE = "curves.png"

LOG_COLUMNS = ("epoch", "step", "train_seconds", "val_seconds", "d_loss", "g_adv", "g_variety", "best_ade",
               "best_fade", "kl", "goal", "g_total", "val_ade", "val_fde", "val_fade", "val_ffde", "val_agent_ade", "val_agent_fde")



def write_log(out: Path, history: list[dict]) -> None:
    present = {k for row in history for k in row}
    write_rows(out / LOG_FILE, history, [k for k in LOG_COLUMNS if k in present] + sorted(present - set(LOG_COLUMNS)))


def write_rows(path: Path, rows: list[dict], keys: list[str] | None = None) -> None:
    """``rows`` as a CSV file, written to a temporary file first (an interruption leaves the old one)."""
    keys = keys if keys is not None else history_columns(rows)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def plot_curves(out: Path, history: list[dict]) -> None:
    from matplotlib.figure import Figure  # not pyplot: no backend chosen for the whole process

    ep = [r["epoch"] for r in history]
    fig = Figure(figsize=(11, 4))
    a, b = fig.subplots(1, 2)
    for key in ("d_loss", "g_adv", "g_variety", "kl", "goal"):
        if any(key in r for r in history):  # an epoch-0 row (before training) has no losses
            a.plot(ep, [r.get(key, math.nan) for r in history], marker=".", label=key)
    a.set_xlabel("epoch")
    a.set_title("training losses (epoch means)")
    a.legend()
    for key, style in (("val_ade", "-"), ("val_fde", "-"), ("val_fade", "--"), ("val_ffde", "--")):
        b.plot(ep, [r[key] for r in history], style, marker=".", label=key)
    b.set_xlabel("epoch")
    b.set_ylabel("m")
    b.set_title("validation, scene mode, 20 direct samples")
    b.legend()
    fig.tight_layout()
    tmp = out / f".{CURVES_FILE}.tmp.png"
    fig.savefig(tmp, dpi=100)
    tmp.replace(out / CURVES_FILE)
