"""How many threads the engine's compiled kernels use in one call (`sfm.step`'s and `compute_forces`'
``threads=``).

Each step runs several parallel regions, and every one of them waits for its slowest worker: on a core
shared with another busy process that worker is descheduled for a scheduler slice, so a step of a few
agents that takes 0.3 ms alone takes 1.5-4 ms beside one busy process (bench/shared_cpu.py). Below
`PARALLEL_MIN` agents one thread is nearly as fast as two on a quiet machine (a step at most 8 % slower at
N = 200, `compute_forces` 27 %; bench/results/engine_threads.md), so by default the engine runs those calls
on the calling thread only, and only larger scenes in parallel. The count is Numba's per-thread setting
(`numba.set_num_threads`), set for the length of the call and restored after it: nothing process-wide
changes, and a caller's own `numba.set_num_threads` stays the ceiling of the default.
"""
from __future__ import annotations

import contextlib
import threading
import types
from typing import Final, Iterator

import numba

# Agents from which a call uses the caller's threads by default. Quiet, on this project's 2-vCPU machine, two
# threads take 0.99 / 0.93 / 0.79 / 0.79 of one thread's step at N = 20 / 200 / 500 / 1000; beside one busy
# process they took 6-10x their quiet p95 (bench/results/engine_threads.md, shared_cpu.json; docs/engine.md
# "Threads").
PARALLEL_MIN: Final = 500


def resolve(n_agents: int, threads: int | None) -> int:
    """The thread count of a call on ``n_agents`` agents: ``threads`` (at most Numba's pool), or by default
    1 below `PARALLEL_MIN` agents and the caller's current Numba count from there."""
    if threads is None:
        return 1 if n_agents < PARALLEL_MIN else numba.get_num_threads()
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads must be a positive int or None, got {threads!r}")
    return min(threads, numba.config.NUMBA_NUM_THREADS)


# The count `kernel_threads` set for this thread, while it is set: `current` reads it in ~0.1 µs, where
# numba.get_num_threads() takes ~10 µs, and a small step asks a dozen times (a rollout of 24 steps: 3 ms).
_CALL = threading.local()


def current() -> int:
    """This thread's Numba thread count: the one `kernel_threads` set for the call under way, else Numba's."""
    n = getattr(_CALL, "threads", 0)
    return n if n else numba.get_num_threads()


def chunks(n: int) -> int:
    """How many slices the kernels' ``prange`` splits N agents into: a few per thread, for load balance."""
    return max(1, min(n, 8 * current()))


class kernel_threads:
    """Run the block's kernels on `resolve`'s count of threads (this thread's Numba setting, restored); the
    ``with`` statement yields the count.

    With one thread Numba's setting is left alone: every kernel then runs as its serial twin (`serial`),
    which reads no thread count, and setting and restoring it cost ~20 µs, a fifth of a small step. A plain
    class rather than a generator context manager for the same reason (~3 µs a call)."""

    __slots__ = ("_want", "_before", "_outer")

    def __init__(self, n_agents: int, threads: int | None) -> None:
        self._want = resolve(n_agents, threads)

    def __enter__(self) -> int:
        want = self._want
        self._outer = getattr(_CALL, "threads", 0)
        _CALL.threads = want
        self._before = numba.get_num_threads() if want > 1 else want
        if want != self._before:
            numba.set_num_threads(want)
        return want

    def __exit__(self, *exc) -> None:
        if self._want != self._before:
            numba.set_num_threads(self._before)
        _CALL.threads = self._outer


_TWINS: dict = {}


def serial(kernel):
    """The kernel to call now: ``kernel`` itself when this thread's Numba count is above one, else its serial
    twin, the same source compiled without ``parallel`` (its ``prange`` loops run as plain loops, the results
    are the same bit for bit).

    Why a twin: a ``parallel=True`` kernel compiles 2-3x slower than the same code without it (agent_forces
    5.4 against 1.9 s here), and on one thread it still runs as a parallel region. Small scenes, the default
    below `PARALLEL_MIN`, compile and run only the twins, so a first run after installation compiles less.
    The twin has its own name (``<name>_serial``), hence its own on-disk cache files: Numba's cache index
    keys do not hold the ``parallel`` flag, and two dispatchers of one function would share entries.
    Inside `recording_calls` the kernel comes wrapped so that its calls are recorded.
    """
    chosen = kernel if current() > 1 else twin(kernel)
    if not _RECORDERS:  # nobody records anywhere: skip the thread-local lookup (a small step asks a dozen times)
        return chosen
    log = getattr(_RECORDING, "calls", None)
    if log is None:
        return chosen

    def recorded(*args):
        log.append((kernel.py_func.__name__, chosen, args))
        return chosen(*args)
    return recorded


_RECORDING = threading.local()
_RECORDERS: list = []  # one entry per `recording_calls` block open in any thread


@contextlib.contextmanager
def recording_calls() -> Iterator[list]:
    """Within the block, on this thread, every kernel that `serial` hands out also records its call: yields
    the list of ``(name, kernel, args)`` it fills, so that a benchmark can time each kernel alone on real
    arguments (`bench.kernel_targets`)."""
    outer = getattr(_RECORDING, "calls", None)
    _RECORDING.calls = calls = []
    _RECORDERS.append(None)
    try:
        yield calls
    finally:
        _RECORDERS.pop()
        _RECORDING.calls = outer


def twin(kernel):
    """``kernel``'s serial twin (`serial`), made on first use."""
    made = _TWINS.get(kernel)
    if made is None:
        f = kernel.py_func
        g = types.FunctionType(f.__code__, f.__globals__, f.__name__ + "_serial", f.__defaults__, f.__closure__)
        g.__qualname__ = f.__qualname__ + "_serial"
        g.__module__ = f.__module__
        g.__doc__ = f.__doc__
        options = {k: v for k, v in kernel.targetoptions.items() if k not in ("parallel", "nopython")}
        made = _TWINS[kernel] = numba.njit(cache=True, **options)(g)
    return made
