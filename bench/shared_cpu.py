"""Latency on a shared CPU: the engine and the predictor quiet, beside one busy process and beside two.

A robot's cores are never the predictor's alone, and an RL user runs one environment per core. This runs,
in one process and one run, for each load (0, 1 and 2 processes spinning ``while True: pass`` beside it):

* the engine: the crowd preset's `sfm.step` and `sfm.compute_forces` on the benchmark room with its
  obstacles (`sfm.benchmark_room`), N = 3, 20, 200, 2 000, 10 000, ``--reps`` calls each after warm-up;
* the predictor (shipped ZARA1 weights, 20 samples, direct and k-means 1000 -> 20): N = 5, 20, 100 people
  walking in the same room, ``--reps`` calls each.

It reports the median and p95 of each row per load, and their ratio to the quiet row, as
``bench/results/shared_cpu.json`` and a picture, ``bench/results/shared_cpu.png``.

    python -m bench.shared_cpu [--threads 2] [--reps 30] [--quick]
    python -m bench.shared_cpu --table bench/results/shared_cpu.json [--before bench/results/shared_cpu_before.json]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bench._common import RESULTS, crowd_room, machine

ENGINE_SIZES = (3, 20, 200, 2_000, 10_000)
PREDICTOR_SIZES = (5, 20, 100)
LOADS = (0, 1, 2)


def _busy(n: int) -> list[subprocess.Popen]:
    """``n`` processes that keep one core each busy until killed."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def _stats(seconds: list[float]) -> dict:
    ms = 1e3 * np.asarray(seconds)
    return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)), "reps": len(ms)}


def _engine_rows(sizes, reps: int) -> dict:
    import sfm

    rows = {}
    for n in sizes:
        state, obstacles, params = crowd_room(n)
        for _ in range(3):  # warm-up: kernels loaded, caches filled
            sfm.step(state, obstacles=obstacles, params=params)
            sfm.compute_forces(state.positions, state.velocities, state.goals, obstacles=obstacles, params=params)
        step_t, forces_t = [], []
        for _ in range(reps):
            t = time.perf_counter()
            sfm.step(state, obstacles=obstacles, params=params)
            step_t.append(time.perf_counter() - t)
            t = time.perf_counter()
            sfm.compute_forces(state.positions, state.velocities, state.goals, obstacles=obstacles, params=params)
            forces_t.append(time.perf_counter() - t)
        rows[f"step N={n}"] = _stats(step_t)
        rows[f"compute_forces N={n}"] = _stats(forces_t)
    return rows


def _predictor_rows(predictor, sizes, reps: int) -> dict:
    from bench.pipeline import scene_history

    rows = {}
    for n in sizes:
        history, obstacles = scene_history(n)
        for sampling in ("direct", "kmeans"):
            predictor.predict(history, obstacles=obstacles, sampling=sampling, seed=0)  # untimed
            times = []
            for r in range(reps):
                t = time.perf_counter()
                predictor.predict(history, obstacles=obstacles, sampling=sampling, seed=1 + r)
                times.append(time.perf_counter() - t)
            rows[f"predictor {sampling} N={n}"] = _stats(times)
    return rows


def run(threads: int, reps: int, engine_sizes, predictor_sizes) -> dict:
    from learned import Predictor

    predictor = Predictor.from_pretrained("zara1", threads=threads)
    predictor.warmup(large_scenes=True)  # the large rows run the parallel kernels: compile them untimed
    _engine_rows(engine_sizes[:1], 2)  # compile or load every engine kernel before the first timed row
    by_load = {}
    for load in LOADS:
        busy = _busy(load)
        try:
            time.sleep(1.0)  # the busy processes are running
            rows = _engine_rows(engine_sizes, reps)
            rows.update(_predictor_rows(predictor, predictor_sizes, max(5, reps // 2)))
        finally:
            for p in busy:
                p.kill()
                p.wait()
        by_load[str(load)] = rows
        print(f"load {load}: " + ", ".join(f"{k} {v['median_ms']:.2f}/{v['p95_ms']:.2f} ms"
                                           for k, v in rows.items()), flush=True)
    for load in ("1", "2"):
        for name, row in by_load[load].items():
            quiet = by_load["0"][name]
            row["median_ratio"] = row["median_ms"] / quiet["median_ms"]
            row["p95_ratio"] = row["p95_ms"] / quiet["p95_ms"]
    return {"machine": machine(), "threads": threads, "numba_threads": int(os.environ.get("NUMBA_NUM_THREADS", 0))
            or None, "precision": predictor.precision, "reps": reps, "loads": by_load}


def _picture(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["loads"]["0"])
    fig, ax = plt.subplots(figsize=(12, 4.5))
    x = np.arange(len(names))
    for i, load in enumerate(LOADS):
        p95 = [result["loads"][str(load)][name]["p95_ms"] for name in names]
        ax.bar(x + (i - 1) * 0.27, p95, 0.27, label=f"{load} busy process{'es' if load != 1 else ''} beside it")
    ax.set_xticks(x, names, rotation=60, ha="right", fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("p95, ms")
    ax.set_title(f"Latency on a shared CPU ({result['threads']} threads; {result['machine']})", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(True, axis="y", which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(result: dict, before: dict | None = None) -> str:
    """The result as a table: each row's quiet median / p95, its p95 beside one busy process and its median
    beside two (with their ratios to quiet: the issue's criteria), and the same ratios of ``before``."""
    head = "| call | quiet median / p95 ms | 1 busy: p95 ms (ratio) | 2 busy: median ms (ratio) |"
    rule = "|---|---:|---:|---:|"
    if before is not None:
        head += " before: 1 busy p95 ratio / 2 busy median ratio |"
        rule += "---:|"
    lines = [head, rule]
    for name, quiet in result["loads"]["0"].items():
        one, two = result["loads"]["1"][name], result["loads"]["2"][name]
        line = (f"| {name} | {quiet['median_ms']:.3g} / {quiet['p95_ms']:.3g} | {one['p95_ms']:.3g} "
                f"({one['p95_ratio']:.2f}) | {two['median_ms']:.3g} ({two['median_ratio']:.2f}) |")
        if before is not None and name in before["loads"]["1"]:
            b1, b2 = before["loads"]["1"][name], before["loads"]["2"][name]
            line += f" {b1['p95_ratio']:.2f} / {b2['median_ratio']:.2f} |"
        lines.append(line)
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2, help="the predictor's threads (the engine: Numba's default)")
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--quick", action="store_true", help="N <= 200 and 10 reps (a smoke run)")
    ap.add_argument("--out", default=str(RESULTS))
    ap.add_argument("--table", metavar="JSON", help="only print the table of a saved result")
    ap.add_argument("--before", metavar="JSON", help="with --table: a saved result to compare the ratios with")
    args = ap.parse_args(argv)
    if args.table:
        before = json.loads(Path(args.before).read_text()) if args.before else None
        print(markdown(json.loads(Path(args.table).read_text()), before), end="")
        return 0
    engine_sizes = ENGINE_SIZES[:3] if args.quick else ENGINE_SIZES
    predictor_sizes = PREDICTOR_SIZES[:2] if args.quick else PREDICTOR_SIZES
    result = run(args.threads, 10 if args.quick else args.reps, engine_sizes, predictor_sizes)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "shared_cpu.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    _picture(result, out / "shared_cpu.png")
    (out / "shared_cpu.md").write_text(f"{result['machine']}; {result['threads']} threads; {result['reps']} "
                                       f"calls a row\n\n" + markdown(result), encoding="utf-8")
    print(f"{out / 'shared_cpu.json'}, {out / 'shared_cpu.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
