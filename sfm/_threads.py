"""How many threads the engine's compiled kernels use in one call (`sfm.step`'s and `compute_forces`'
``threads=``).

Each step runs several parallel regions, and every one of them waits for its slowest worker: on a core
shared with another busy process that worker is descheduled for a scheduler slice, so a step of a few
agents that takes 0.3 ms alone takes 1.5-4 ms beside one busy process (bench/shared_cpu.py). Below
`PARALLEL_MIN` agents one thread is nearly as fast as two on a quiet machine (a step at most 8 % slower at
N = 200, `compute_forces` 27 %; bench/results/engine_threads.md), so by default the engine runs those calls on the calling thread only, and
only larger scenes in parallel. The count is Numba's per-thread setting
(`numba.set_num_threads`), set for the length of the call and restored after it: nothing process-wide
changes, and a caller's own `numba.set_num_threads` stays the ceiling of the default.
"""
from __future__ import annotations

import contextlib
from typing import Final, Iterator

import numba

# Agents from which a call uses the caller's threads by default. Quiet, on this project's 2-vCPU machine, two
# threads take 0.99 / 0.93 / 0.79 / 0.79 of one thread's step at N = 20 / 200 / 500 / 1000; beside one busy
# process they took 6-10x their quiet p95 (bench/results/engine_threads.md, shared_cpu.json; docs/engine.md "Threads").
PARALLEL_MIN: Final = 500


def resolve(n_agents: int, threads: int | None) -> int:
    """The thread count of a call on ``n_agents`` agents: ``threads`` (at most Numba's pool), or by default
    1 below `PARALLEL_MIN` agents and the caller's current Numba count from there."""
    if threads is None:
        return 1 if n_agents < PARALLEL_MIN else numba.get_num_threads()
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads must be a positive int or None, got {threads!r}")
    return min(threads, numba.config.NUMBA_NUM_THREADS)


@contextlib.contextmanager
def kernel_threads(n_agents: int, threads: int | None) -> Iterator[int]:
    """Run the block's kernels on `resolve`'s count of threads (this thread's Numba setting, restored)."""
    want = resolve(n_agents, threads)
    before = numba.get_num_threads()
    if want == before:
        yield want
        return
    numba.set_num_threads(want)
    try:
        yield want
    finally:
        numba.set_num_threads(before)
