"""Compiling the engine's kernels before their first call, in several processes at once (`sfm.precompile`).

From an empty Numba cache (a first run after installation) the kernels a crowd step or a prediction calls take
about 15 s to compile on this project's 2-vCPU machine, one after the other: Numba compiles under one lock per
process, so threads do not help. Processes do: each compiles its share of the kernels into the on-disk cache,
and the caller then loads them all from there. `SIGNATURES` (`sfm._signatures`, written by
``python -m bench.kernel_signatures``) names every kernel with the argument types the engine calls it with and
the seconds it took to compile, which split the work evenly.

Nothing here changes what the kernels compute: they are the same dispatchers, compiled for the same types, and
any failure (a cache Numba cannot write, a signature this Numba cannot read) leaves the kernels to compile on
first use, as without this module.
"""
from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Iterable

import numba.core.types as _types

from sfm._signatures import SIGNATURES
from sfm._threads import twin

_SERIAL = "[serial]"  # a target's suffix: the kernel's serial twin (`sfm._threads.serial`)
_HELPER = "import json, sys; from sfm._precompile import compile_targets; compile_targets(json.loads(sys.argv[1]))"
_TYPES = {name: getattr(_types, name) for name in dir(_types) if not name.startswith("_")} | {"bool": _types.boolean}


def dispatcher(target: str):
    """The dispatcher a target names: ``"module:function"``, or with ``[serial]`` the function's serial twin."""
    module, _, name = target.partition(":")
    kernel = getattr(importlib.import_module(module), name.removesuffix(_SERIAL))
    return twin(kernel) if name.endswith(_SERIAL) else kernel


def signature(text: str) -> tuple:
    """Numba argument types from their printed form (``str`` of a dispatcher's signature)."""
    return eval(text, {"__builtins__": {}}, _TYPES)  # noqa: S307 - our own file, Numba type names only


def targets(parallel_kernels: bool = False) -> list[tuple[str, str, float]]:
    """``(target, signature, seconds)`` to compile: the serial twins and plain kernels, and with
    ``parallel_kernels`` also the parallel kernels themselves (same types, about 2.5x the seconds)."""
    out = list(SIGNATURES)
    if parallel_kernels:
        out += [(t.removesuffix(_SERIAL), s, 2.5 * sec) for t, s, sec in SIGNATURES if t.endswith(_SERIAL)]
    return out


def _in_cache(target: str, sig: str) -> bool:
    """Whether the on-disk cache holds this kernel for these types (no compiling, no loading)."""
    d = dispatcher(target)
    cache = d._cache
    key = cache._index_key(signature(sig), d.targetctx.codegen())
    return key in cache._cache_file._load_index()


def compile_targets(items: Iterable[tuple[str, str]]) -> None:
    """Compile (or load from the cache) each ``(target, signature)``; one that no longer fits its kernel (a
    stale `sfm._signatures` after a kernel's arguments changed) is skipped: it compiles on first use."""
    for target, sig in items:
        try:
            dispatcher(target).compile(signature(sig))
        except Exception:  # noqa: BLE001 - any failure here only loses the head start
            continue


def _shares(items: list[tuple[str, str, float]], n: int) -> list[list[tuple[str, str]]]:
    """``n`` shares of about equal seconds (the longest first, each to the lightest share)."""
    shares: list[list[tuple[str, str]]] = [[] for _ in range(n)]
    load = [0.0] * n
    for target, sig, sec in sorted(items, key=lambda it: -it[2]):
        i = load.index(min(load))
        shares[i].append((target, sig))
        load[i] += sec
    return [s for s in shares if s]


def precompile(processes: int = 2, *, parallel_kernels: bool = False) -> int:
    """Compile the engine's kernels that the Numba cache does not hold yet, in up to ``processes`` processes
    (this one included), and load them all here. Returns how many were compiled (0: all came from the cache).

    Args:
        processes: how many processes compile at once (1: here only, one after the other).
        parallel_kernels: also the ``parallel`` kernels that scenes of `sfm._threads.PARALLEL_MIN` agents or
            more run with several threads (the serial twins and the plain kernels always).
    """
    if isinstance(processes, bool) or not isinstance(processes, int) or processes < 1:
        raise ValueError(f"processes must be a positive int, got {processes!r}")
    wanted = targets(parallel_kernels)
    try:
        missing = [it for it in wanted if not _in_cache(it[0], it[1])]
    except Exception:  # a Numba without these internals, or no cache: compile on first use, as before
        return 0
    shares = _shares(missing, processes)
    helpers = []
    # The helpers import this sfm, wherever it came from, and write the same Numba cache.
    here = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [here, os.environ.get("PYTHONPATH")])))
    for share in shares[1:]:
        try:  # a plain interpreter, not multiprocessing: it must not import the caller's __main__ again
            helpers.append(subprocess.Popen([sys.executable, "-c", _HELPER, json.dumps(share)],
                                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        except OSError:  # no process to be had: its share compiles below, here
            pass
    if shares:
        compile_targets(shares[0])
    for helper in helpers:
        helper.wait()  # a helper that failed leaves its share to compile below
    compile_targets((t, s) for t, s, _ in wanted)  # what the others compiled loads from the cache
    return len(missing)
