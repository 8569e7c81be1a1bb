"""The rollout's bodies chosen on validation for the shipped fits (`learned.model.rollout_fit.choose_contact`).

Usage::

    python -m bench.rollout_contact            # every split; rewrites the shipped rollout.json files
    python -m bench.rollout_contact --dry-run  # only the table

For each split's shipped `rollout.json` (and the seed fits archived in docs/experiments/rollout_fits/seedN),
scores the bodies of `CONTACT_CHOICES` on the validation windows `fit_split` draws for that seed, keeps the
chosen ones in the file (with every choice's score in its ``fit.contact`` record) and writes
``bench/results/rollout_contact.md``: the validation scores and the time of one scoring rollout (the 1500
windows, one thread) for each choice. What `sofgan train --stage rollout` now does after its fit, applied to
the fits made before it did.
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # entry point: one thread, as the fits ran

from bench._common import RESULTS, machine  # noqa: E402
from learned.model.rollout import ROLLOUT_FILE, RolloutParams  # noqa: E402
from learned.model.rollout_fit import choose_contact, fit_data  # noqa: E402

SCENES = ("eth", "hotel", "univ", "zara1", "zara2")
ROOT = Path(__file__).resolve().parents[1]


def folders() -> list[tuple[str, int, Path]]:
    """(scene, seed, folder) of every fitted rollout: the shipped ones (seed 0) and the archived seeds."""
    out = [(s, 0, ROOT / "learned" / "weights" / s) for s in SCENES]
    for seed_dir in sorted((ROOT / "docs" / "experiments" / "rollout_fits").glob("seed*")):
        out += [(s, int(seed_dir.name[4:]), seed_dir / s) for s in SCENES if (seed_dir / s / ROLLOUT_FILE).exists()]
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--dry-run", action="store_true", help="write only the table, not the rollout.json files")
    args = ap.parse_args(argv)
    lines = []
    for scene, seed, folder in folders():
        params = RolloutParams.load(folder)
        _, val = fit_data(scene, seed=seed)
        val.score(params)  # compiles the kernels of this obstacle set before any timing
        timed = {}
        for k, h in ((c["body_stiffness"], c["contact_dt"]) for c in choose_contact(val, params)[1]):
            t = time.perf_counter()
            val.score(replace(params, body_stiffness=k, contact_dt=h))
            timed[(k, h)] = time.perf_counter() - t
        chosen, scores = choose_contact(val, params)
        for s in scores:
            mark = " **chosen**" if (s["body_stiffness"], s["contact_dt"]) == (chosen.body_stiffness,
                                                                                  chosen.contact_dt) else ""
            lines.append(f"| {scene} | {seed} | {s['body_stiffness']:g} | {s['contact_dt']:g} | {s['substeps']} | "
                         f"{s['ade']:.4f} | {s['fde']:.4f} | {s['collision_pct']:.3f} | {s['close_pct']:.3f} | "
                         f"{s['objective']:.4f}{mark} | {timed[(s['body_stiffness'], s['contact_dt'])]:.2f} |")
        print(lines[-3:], flush=True)
        if not args.dry_run:
            replace(chosen, fit=dict(params.fit, contact=scores)).save(folder)
    text = (f"Machine: {machine()}; one thread. Command: `python -m bench.rollout_contact`.\n\n"
            "The rollout's bodies on each fit's validation windows (1500, the draw of `fit_split` with that seed; "
            "toward the true end points): ADE/FDE m, %c and close approaches (within 0.3 m) in %, the fit's "
            "objective, and the seconds of one scoring rollout of those windows. Chosen: the best objective, the "
            "fewest sub-steps within 0.001 m of it.\n\n"
            "| split | seed | stiffness s⁻² | contact sub-step s | sub-steps per 0.2 s | ADE | FDE | %c | close % | "
            "objective | s |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n" + "\n".join(lines) + "\n")
    (RESULTS / "rollout_contact.md").write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
