"""How far a person of the scene rollout feels other people, chosen on validation for fits made before the choice.

    python -m bench.rollout_cutoff                                  # the shipped fits: the table only
    python -m bench.rollout_cutoff --apply                          # and write each choice into its rollout.json
    python -m bench.rollout_cutoff --weights docs/experiments/rollout_fits/seed1 --apply

`learned.model.rollout_fit.fit_split` now ends with `choose_cutoff`: the person cut-off of ``CUTOFF_CHOICES``
(6, 4, 3, 2 m) whose validation objective is best, the shortest within ``CONTACT_TIE`` (1 mm) of the best. The
fits shipped in ``learned/weights`` (and the seed fits) were made before it; this runs the same choice on the
same validation windows (`fit_data` with the fit's seed), with the fitted dynamics unchanged, and with
``--apply`` writes ``person_cutoff`` and the scores (``fit.cutoff``) into each ``rollout.json``. No test set is
read. Writes ``bench/results/rollout_cutoff<suffix>.{md,json}`` (the suffix names a non-default folder).
"""
from __future__ import annotations

import argparse
import json
import os
from dataclasses import replace
from pathlib import Path

from bench._common import RESULTS, ROOT
from learned.model.checkpoint import WEIGHTS_ROOT
from learned.model.rollout import ROLLOUT_FILE, RolloutParams
from learned.protocol.data import SCENES


def choose(folder: Path, scene: str) -> tuple[RolloutParams, list[dict]]:
    """The split's fit with its person cut-off chosen on the fit's validation windows, and every choice's score."""
    from learned.model.rollout_fit import choose_cutoff, fit_data

    params = RolloutParams.load(folder / scene)
    seed = int(params.fit.get("seed", 0))
    _, val = fit_data(scene, max_windows=int(params.fit.get("windows", 1500)), seed=seed)
    chosen, scores = choose_cutoff(val, replace(params, person_cutoff=None))
    return replace(chosen, fit={**params.fit, "cutoff": scores}), scores


def markdown(rows: dict[str, tuple[float, list[dict]]], folder: Path) -> str:
    from learned.model.rollout_fit import CONTACT_TIE, CUTOFF_CHOICES

    shown = folder.resolve().relative_to(ROOT) if folder.resolve().is_relative_to(ROOT) else folder
    lines = [f"Person cut-off of the scene rollouts in `{shown}`, chosen on validation (true goals, one sample; "
             f"the shortest within {CONTACT_TIE * 1e3:g} mm of the best objective). `python -m bench.rollout_cutoff`",
             "", "| split | " + " | ".join(f"{c:g} m: ADE / objective" for c in CUTOFF_CHOICES) + " | chosen |",
             "|---" + "|---:" * len(CUTOFF_CHOICES) + "|---:|"]
    for scene, (chosen, scores) in rows.items():
        cells = [f"{s['ade']:.4f} / {s['objective']:.4f}" for s in scores]
        lines.append(f"| {scene.upper()} | " + " | ".join(cells) + f" | {chosen:g} m |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", type=Path, default=WEIGHTS_ROOT, help="folder of <split>/rollout.json")
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    ap.add_argument("--apply", action="store_true", help="write each choice into its rollout.json")
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    rows, record = {}, {}
    for scene in args.scenes:
        chosen, scores = choose(args.weights, scene)
        rows[scene] = (chosen.person_cutoff, scores)
        record[scene] = {"chosen": chosen.person_cutoff, "scores": scores}
        print(f"{scene}: {chosen.person_cutoff:g} m (" + ", ".join(
            f"{s['person_cutoff']:g} m {s['objective']:.4f}" for s in scores) + ")", flush=True)
        if args.apply:
            chosen.save(args.weights / scene)
    suffix = "" if args.weights.resolve() == Path(WEIGHTS_ROOT).resolve() else "_" + args.weights.name
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"rollout_cutoff{suffix}.md").write_text(markdown(rows, args.weights), encoding="utf-8")
    (RESULTS / f"rollout_cutoff{suffix}.json").write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
