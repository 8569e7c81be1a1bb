"""Runs a grid's jobs as Ray tasks, on this machine or on a Ray cluster.

* **Local by default, on loopback only.** A local Ray instance listens on the machine's network address
  unless Ray believes it cannot form a cluster; ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` (read when ``ray``
  is imported) makes every Ray process bind to 127.0.0.1 (tested: `tests/apps/test_sweep.py` lists the
  sockets). ``address=`` joins an existing cluster instead (``ray start --head`` elsewhere); then the
  sweep folder and the checkout must be at the same path on every node (a shared file system).
* **A thread budget per task**: ``num_cpus`` = the job's threads, and the job's process gets
  ``OMP_NUM_THREADS``/``MKL_NUM_THREADS``/``NUMBA_NUM_THREADS`` and ``--threads`` to match (one thread per
  training, two side by side, measured fastest on the 2-core VM).
* **Dependencies and order**: jobs start in grid order as CPUs free up; an evaluation waits for its
  training (and starts right after it); if the training fails, it is skipped.
* **Failures** do not stop the sweep: a failed job is reported with the end of its log and the rest go on.
* **Numba** compiles once: the driver warms the engine's and the metrics' kernels (``cache=True``) before
  the first task, so workers load them from the cache instead of each compiling for ~20 s.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Collection

from learned.apps.sweep.grid import LOG_FILE, RESULT_FILE, SPEC_FILE, Grid, Job
from learned.apps.sweep.job import WEIGHTS_DIR

LOOPBACK_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
"""Environment that makes a local Ray instance bind to 127.0.0.1 (set before ``import ray``)."""


@dataclass
class SweepReport:
    """What a sweep did: per job key its outcome (``done``, ``cached``, ``archived``, ``failed``,
    ``skipped``) and, for failed ones, the end of the log."""

    status: dict[str, str] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0

    def count(self, status: str) -> int:
        return sum(1 for s in self.status.values() if s == status)


def is_done(job: Job, sweep_dir: Path) -> bool:
    return (job.folder(sweep_dir) / RESULT_FILE).is_file()


def prepare(grid: Grid, sweep_dir: Path) -> None:
    """Write every job's folder and ``job.json`` (idempotent: the same grid writes the same files)."""
    for job in grid.jobs:
        folder = job.folder(sweep_dir)
        folder.mkdir(parents=True, exist_ok=True)
        record = {"name": job.name, "key": job.key, "label": job.label, "seed": job.seed, "spec": job.spec}
        weights = job.spec.get("weights")
        if weights is not None:
            record["weights_file"] = (str(grid.job(weights["train"]).folder(sweep_dir) / WEIGHTS_DIR
                                          / "generator.safetensors") if "train" in weights else job.weights_path)
        text = json.dumps(record, indent=2) + "\n"
        path = folder / SPEC_FILE
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")


def warm_numba() -> None:
    """Compile (or load from Numba's cache) the kernels every job uses: the engine with obstacles and
    bins, and the collision metric."""
    import numpy as np
    from shapely.geometry import LineString

    import sfm
    from learned.protocol.metrics import collision_pct

    pos = np.array([[0.0, 0.0], [1.0, 0.2], [2.0, -0.3]])
    walls = sfm.Obstacles.from_geometries([LineString([(-1.0, 1.0), (3.0, 1.0)])])
    for frame in ("world", "heading"):
        sfm.compute_forces(pos, np.ones_like(pos), pos + 5.0, obstacles=walls, bin_frame=frame)
    collision_pct(np.zeros((2, 3, 12, 2)), np.array([[0, 3]]))


def job_env(threads: int) -> dict[str, str]:
    """The environment of a job's process: the thread budget for every library that spawns threads."""
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
        env[var] = str(threads)
    return env


def _run_in_process(job_dir: str, threads: int, cwd: str) -> tuple[str, str]:
    """The body of a Ray task: run the job in a child process with its log; ``(status, log tail)``."""
    log = Path(job_dir) / LOG_FILE
    with open(log, "a", encoding="utf-8") as fh:
        fh.write(f"\n--- {time.strftime('%Y-%m-%d %H:%M:%S')} ---\n")
        fh.flush()
        code = subprocess.run([sys.executable, "-m", "learned.apps.sweep.job", job_dir], cwd=cwd,
                              env=job_env(threads), stdout=fh, stderr=subprocess.STDOUT, check=False).returncode
    if code == 0 and (Path(job_dir) / RESULT_FILE).is_file():
        return "done", ""
    lines = log.read_text(encoding="utf-8", errors="replace").splitlines()
    return "failed", "\n".join(lines[-15:]) + f"\n(exit status {code})"


def init_ray(address: str | None, num_cpus: int | None) -> bool:
    """Connect to ``address`` or start a local instance on loopback; True if this call started Ray."""
    loopback = address is None or address.split(":")[0] in ("127.0.0.1", "localhost")
    if loopback:  # a head on loopback (tests, one machine) needs a driver on loopback too
        if "ray" in sys.modules and os.environ.get("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER") != "0":
            raise RuntimeError("ray was imported before the sweep could keep it on 127.0.0.1: set "
                               "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 before importing ray")
        # A socket setting for this process (the sweep's driver owns it), read once when ray is imported:
        # the only way to keep a local Ray's servers on 127.0.0.1.
        os.environ.update(LOOPBACK_ENV)
    import ray  # after the environment: Ray reads it at import

    if ray.is_initialized():
        return False
    kwargs = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
    if address is None:
        # A small object store: tasks pass file names, not arrays (Ray's default takes 30 % of the RAM).
        ray.init(num_cpus=num_cpus or os.cpu_count(), object_store_memory=200 * 2**20, **kwargs)
    else:
        ray.init(address=address, **kwargs)
    return True


def run_sweep(grid: Grid, sweep_dir: str | Path, *, address: str | None = None, num_cpus: int | None = None,
              progress: bool = True, echo: Callable[[str], None] = print,
              archived: Collection[str] = ()) -> SweepReport:
    """Run every job of ``grid`` that has no result yet in ``sweep_dir`` and whose key is not in
    ``archived`` (results kept in an earlier table, `learned.apps.sweep.table.load_archive`); one line per
    job as it starts and ends, and a bar over the grid."""
    t0 = time.perf_counter()
    sweep_dir = Path(sweep_dir).resolve()
    prepare(grid, sweep_dir)
    report = SweepReport()
    pending = []
    for job in grid.jobs:
        if is_done(job, sweep_dir):
            report.status[job.key] = "cached"
        elif job.key in archived:
            report.status[job.key] = "archived"
        else:
            pending.append(job)
    echo(f"sweep {grid.name}: {len(grid.jobs)} jobs, {report.count('cached')} already done, "
         + (f"{report.count('archived')} in the archive, " if archived else "")
         + f"{len(pending)} to run ({sweep_dir})")
    if not pending:
        return report
    warm_numba()
    started_ray = init_ray(address, num_cpus)
    import ray

    try:
        _schedule(grid, pending, sweep_dir, report, ray, progress)
    finally:
        if started_ray:
            ray.shutdown()
    report.seconds = time.perf_counter() - t0
    echo(f"sweep {grid.name}: {report.count('done')} done, {report.count('cached')} cached, "
         + (f"{report.count('archived')} archived, " if archived else "") +
         f"{report.count('failed')} failed, {report.count('skipped')} skipped in {report.seconds:.0f} s")
    return report


def _schedule(grid: Grid, pending: list[Job], sweep_dir: Path, report: SweepReport, ray, progress: bool) -> None:
    """Submit jobs in grid order as CPUs free up, each once the jobs it depends on are done.

    The driver holds the queue (rather than handing Ray every task at once) so that an evaluation runs as
    soon as its training ends, before trainings listed later: partial results come early, in grid order.
    """
    from tqdm import tqdm

    capacity = max(1, int(ray.cluster_resources().get("CPU", 1)))
    task = ray.remote(_run_in_process)
    cwd = os.getcwd()
    queue = list(pending)
    inflight: dict[object, Job] = {}
    used = 0
    bar = tqdm(total=len(grid.jobs), initial=report.count("cached") + report.count("archived"),
               desc=f"sweep {grid.name}", unit="job",
               disable=not progress, dynamic_ncols=True)
    while queue or inflight:
        for job in list(queue):
            deps = [report.status.get(d) for d in job.depends]
            if any(d in ("failed", "skipped") for d in deps):
                queue.remove(job)
                report.status[job.key] = "skipped"
                bar.write(f"skipped  {job.kind:<8} {job.name} (a job it needs failed)")
                bar.update(1)
            elif all(d in ("done", "cached", "archived") for d in deps) and (used == 0 or used + job.threads <= capacity):
                queue.remove(job)
                used += job.threads
                ref = task.options(num_cpus=min(job.threads, capacity), name=job.name).remote(
                    str(job.folder(sweep_dir)), job.threads, cwd)
                inflight[ref] = job
                bar.write(f"start    {job.kind:<8} {job.name}")
        if not inflight:
            for job in queue:  # unreachable for a parsed grid (a job depends only on jobs listed before it)
                report.status[job.key] = "skipped"
            queue.clear()
            continue
        ready, _ = ray.wait(list(inflight), num_returns=1)
        for ref in ready:
            job = inflight.pop(ref)
            used -= job.threads
            try:
                status, tail = ray.get(ref)
            except Exception as exc:  # the task itself failed (worker killed, node lost): this job only
                status, tail = "failed", f"Ray task error: {type(exc).__name__}: {exc}"[-3000:]
            report.status[job.key] = status
            if status == "failed":
                report.errors[job.key] = tail
                bar.write(f"FAILED   {job.kind:<8} {job.name} (log: {job.folder(sweep_dir) / LOG_FILE})\n{tail}")
            else:
                bar.write(f"{status:<8} {job.kind:<8} {job.name}")
            bar.update(1)
    bar.close()
