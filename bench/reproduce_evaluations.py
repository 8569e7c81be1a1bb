"""Do the committed ``sofgan evaluate --json`` files still come out of the code, to the last bit?

Each file records what it evaluated (the model's name, with an oracle's label, k, ``min_peds`` and the
sampling); this rebuilds that `learned.model.models.Evaluation` on the same scenes, with the shipped
weights, seed 0 and one thread (how docs/results.md's cells were made), runs it and compares the whole
result with the file. A refactoring that claims to change no number must leave every file equal.

    python -m bench.reproduce_evaluations docs/experiments/evaluate/v2/*.json [--jobs 2]

Prints one line per file (``equal`` or what differs) and exits with status 1 if any differs. A file records
neither its weights nor ``--bf16-candidates``: only files of the shipped weights in float32 candidates (all of
docs/experiments/evaluate/v2) can be rebuilt. The numbers depend on the CPU's kernels: compare files made on
the same machine (the old code's ``sofgan evaluate --json`` beside the new code's), not a file from another.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


def options_of(recorded: dict) -> dict:
    """``sofgan evaluate`` options (`learned.model.models.Evaluation.from_options` names) of a result."""
    model, _, oracle = recorded["model"].partition(" oracle-")
    options = {"model": model, "samples": recorded["samples"], "min_peds": recorded["min_peds"],
               "scenes": [s for s in recorded["results"] if s != "avg"], "threads": 1, "seed": 0}
    if "sampling" in recorded:
        s = recorded["sampling"]
        options.update(sampling=s["method"], candidates=s["candidates"], kmeans_mode=s["kmeans_mode"],
                       goals=s["goals"], goal_decoder=s.get("goal_decoder", "full"))  # before θ_d′: θ_d
        assert (oracle or "prior") == s["goals"], recorded["model"]
    return options


def check(path: str) -> tuple[str, str]:
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # this worker's own process, before torch loads
    from learned.model.models import Evaluation

    recorded = json.loads(Path(path).read_text(encoding="utf-8"))
    again = Evaluation.from_options(options_of(recorded)).run(progress=False)
    if "sampling" in recorded and "sampling" in again:  # what later versions record besides (not a number)
        again["sampling"] = {k: v for k, v in again["sampling"].items() if k in recorded["sampling"]}
    if again == recorded:
        return path, "equal"
    diffs = [f"{scene}: {again['results'].get(scene)} != {r}" for scene, r in recorded["results"].items()
             if again["results"].get(scene) != r]
    return path, "DIFFERS " + ("; ".join(diffs) or f"{ {k: again.get(k) for k in again} }")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--jobs", type=int, default=1, help="files evaluated side by side (one thread each)")
    args = ap.parse_args(argv)
    differ = 0
    with ProcessPoolExecutor(args.jobs) as pool:
        for path, verdict in pool.map(check, args.files):
            print(f"{verdict.split()[0]:<8} {path}" + (f"  {verdict[8:]}" if verdict != "equal" else ""), flush=True)
            differ += verdict != "equal"
    print(f"{len(args.files) - differ} of {len(args.files)} equal")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
