"""Where two threads start to pay: the crowd preset's `sfm.step` and `sfm.compute_forces` with ``threads=1``
and ``threads=2``, quiet, on the benchmark room (`sfm.benchmark_room`, its pillars and walls), for N from 20
to 10 000; the medians and their ratio. It is the measurement behind `sfm._threads.PARALLEL_MIN` (below it
the engine runs on the calling thread by default). Writes ``bench/results/engine_threads.json`` and ``.md``.

    python -m bench.engine_threads [--reps 40]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from bench._common import RESULTS, crowd_room, machine

SIZES = (20, 200, 500, 1000, 2000, 5000, 10_000)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=40)
    args = ap.parse_args()

    import sfm
    from sfm._threads import PARALLEL_MIN

    rows = {}
    for n in SIZES:
        state, obstacles, params = crowd_room(n)
        calls = {
            "step": lambda t: sfm.step(state, obstacles=obstacles, params=params, threads=t),
            "compute_forces": lambda t: sfm.compute_forces(state.positions, state.velocities, state.goals,
                                                           obstacles=obstacles, params=params, threads=t),
        }
        for name, call in calls.items():
            times = {1: [], 2: []}
            for t in (1, 2):
                call(t)
            for _ in range(args.reps):  # interleaved, so that a slow moment hits both counts alike
                for t in (1, 2):
                    start = time.perf_counter()
                    call(t)
                    times[t].append(time.perf_counter() - start)
            one, two = (1e3 * float(np.median(times[t])) for t in (1, 2))
            rows[f"{name} N={n}"] = {"one_thread_ms": one, "two_threads_ms": two, "two_over_one": two / one}
            print(f"{name:>15} N={n:>6}: 1 thread {one:8.3f} ms, 2 threads {two:8.3f} ms ({two / one:.2f})",
                  flush=True)
    result = {"machine": machine(), "reps": args.reps, "parallel_min": PARALLEL_MIN, "rows": rows}
    (RESULTS / "engine_threads.json").write_text(json.dumps(result, indent=1))
    lines = [f"# One thread against two, quiet\n\n{result['machine']}; medians of {args.reps} calls; "
             f"`python -m bench.engine_threads`. Default: one thread below N = {PARALLEL_MIN}.\n",
             "| call | 1 thread ms | 2 threads ms | 2 / 1 |", "|---|---:|---:|---:|"]
    lines += [f"| {k} | {v['one_thread_ms']:.3f} | {v['two_threads_ms']:.3f} | {v['two_over_one']:.2f} |"
              for k, v in rows.items()]
    (RESULTS / "engine_threads.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
