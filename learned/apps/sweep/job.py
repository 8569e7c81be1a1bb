"""One sweep job, run in a process of its own: ``python -m learned.apps.sweep.job DIR``.

``DIR/job.json`` (written by the runner) holds the job's specification and what it needs at run time (the
weights file of an evaluation). The job writes ``DIR/started`` when it begins and, only when it has
finished, ``DIR/result.json`` (atomically): a folder with a result is never run again, a folder without one
is run again and a training in it resumes from its last checkpoint (``learned.model.train``: every epoch
and every 3 minutes; a stage-1 goal module interrupted half-way is retrained, 2-5 minutes).

Results:
* train: the trained weights in ``DIR/weights/``; best epoch, validation score and training time (the
  sum of the epoch and validation times in ``log.csv`` and stage 1's seconds, so restarts do not count);
* evaluate: ``DIR/evaluate.json`` (what `sofgan evaluate --json` writes, from the same
  `learned.model.models.Evaluation`) and the scene's numbers;
* simulate: the scenario's numbers (`learned.apps.sweep.simulations`).
"""
from __future__ import annotations

import csv
import fcntl
import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

from learned.apps.sweep.grid import RESULT_FILE, SPEC_FILE, evaluation_of

WEIGHTS_DIR = "weights"
STARTED_FILE = "started"
LOCK_FILE = "lock"


def run_job(job_dir: str | Path) -> dict[str, Any]:
    """Run the job of ``job_dir`` and write its ``result.json``; returns the result.

    Raises:
        RuntimeError: another process runs this job now (the folder's lock is held).
    """
    job_dir = Path(job_dir)
    lock = open(job_dir / LOCK_FILE, "w")  # held until this process ends
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise RuntimeError(f"{job_dir} is being run by another process") from None
    job = json.loads((job_dir / SPEC_FILE).read_text(encoding="utf-8"))
    spec = job["spec"]
    (job_dir / STARTED_FILE).write_text(json.dumps({"time": time.time(), "host": socket.gethostname(),
                                                    "pid": os.getpid()}) + "\n", encoding="utf-8")
    runners = {"train": _train, "evaluate": _evaluate, "simulate": _simulate}
    result = {"kind": spec["kind"], "label": job["label"], "seed": spec.get("seed", job["seed"]),
              **runners[spec["kind"]](job_dir, job)}
    tmp = job_dir / (RESULT_FILE + ".tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    tmp.replace(job_dir / RESULT_FILE)
    return result


def _train(job_dir: Path, job: dict) -> dict[str, Any]:
    from learned.model.checkpoint import STATE_FILE
    from learned.model.goal_stage import GOAL_REPORT_FILE
    from learned.model.train import train
    from learned.model.train_config import config_from_json
    from learned.model.train_log import LOG_FILE

    spec = job["spec"]
    config = config_from_json(json.dumps(spec["config"]), spec["variant"])
    out = job_dir / WEIGHTS_DIR
    resume = (out / STATE_FILE).is_file()
    print(f"{'resuming' if resume else 'starting'} {job['name']}", flush=True)
    r = train(spec["scene"], config, out, resume=resume, seed=spec["seed"], threads=spec["threads"],
              progress=False)
    if r.interrupted:
        raise RuntimeError("training stopped before its last epoch")
    seconds = 0.0
    with open(out / LOG_FILE, newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            seconds += float(row["train_seconds"] or 0) + float(row["val_seconds"] or 0)
    if (out / GOAL_REPORT_FILE).is_file():
        seconds += float(json.loads((out / GOAL_REPORT_FILE).read_text(encoding="utf-8")).get("seconds", 0.0))
    return {"scene": spec["scene"], "variant": spec["variant"], "epochs_done": r.epochs_done,
            "best_epoch": r.best_epoch, "best_val_ade": r.best_val_ade, "train_seconds": seconds,
            "weights": f"{WEIGHTS_DIR}/generator.safetensors"}


def _evaluate(job_dir: Path, job: dict) -> dict[str, Any]:
    spec = job["spec"]
    evaluation = evaluation_of(spec["scene"], spec["options"], job["weights_file"], spec["threads"])
    print(f"evaluate {evaluation}", flush=True)
    data = evaluation.run(progress=False)
    with open(job_dir / "evaluate.json", "w", encoding="utf-8") as fh:  # what `sofgan evaluate --json` writes
        json.dump(data, fh, indent=2)
        fh.write("\n")
    return {"scene": spec["scene"], "evaluation": spec["evaluation"], "model": data["model"],
            "metrics": data["results"][spec["scene"]]}


def die_with_parent() -> None:
    """In a child process before it runs (Linux): get SIGTERM when the parent dies, so that a killed sweep
    leaves no training running on (the next run resumes it instead). Elsewhere, nothing."""
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG


def _simulate(job_dir: Path, job: dict) -> dict[str, Any]:
    from learned.apps.sweep.simulations import SCENARIOS

    spec = job["spec"]
    t0 = time.perf_counter()
    metrics = SCENARIOS[spec["scenario"]].run({**spec["fixed"], **spec["point"]}, spec["seed"])
    return {"scenario": spec["scenario"], "point": spec["point"], "metrics": metrics,
            "seconds": time.perf_counter() - t0}


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python -m learned.apps.sweep.job JOB_DIR")
    # Set here, in the job's own process, rather than in a preexec_fn of the (threaded) Ray worker.
    parent = os.getppid()
    die_with_parent()
    if os.getppid() != parent:  # the parent died before the signal was armed
        sys.exit("the sweep that started this job is gone")
    run_job(sys.argv[1])
