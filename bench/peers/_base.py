"""What every peer runner shares: the result type, the timing loop and the checks (`bench.peers`)."""

from __future__ import annotations

import importlib
import importlib.metadata
import math
import statistics
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Final

import numpy as np

if TYPE_CHECKING:
    from sfm.benchmark_room import Scene

DEFAULT_DT: Final = 0.05  # s, issue 2 benchmark time step
DEFAULT_WARMUP: Final = 5  # steps run before timing (first-call allocations, caches)
DEFAULT_STEP_BUDGET_S: Final = 2.0  # s; a peer whose warm-up step takes longer is skipped
DEFAULT_TOTAL_BUDGET_S: Final = 30.0  # s; the timed loop stops early past this (fewer steps)


class PeerUnavailable(RuntimeError):
    """The peer package is not installed or cannot be imported."""


@dataclass(frozen=True)
class PeerResult:
    """Timing of one peer on one scene.

    Attributes:
        name: peer name ("PySocialForce", "JuPedSim", "pyrvo").
        version: installed package version, or None when not installed.
        n: number of agents in the scene.
        obstacles: whether the scene had the 84 obstacle segments.
        ms_per_step: median wall-clock ms per step over the timed steps; None when skipped.
        setup_s: seconds to build the scene inside the peer; None when not built.
        steps: number of timed steps (after warm-up); 0 when skipped.
        notes: what the peer computes and how it was configured.
        skipped: why no time was measured (None when measured).
        extra: further measurements: ``cpu_per_wall`` (CPU seconds per wall second during the
            timed steps: about 1.0 for a single-threaded peer, clearly less when other processes
            took the cores and the time is inflated), ``dt_s`` (time step the peer ran with),
            ``first_step_s`` (first warm-up step, with any JIT compilation), ``goal_speed_mps``
            (mean rate of approach to the goals over all steps run, m/s: a sanity check that the
            agents walked) and pyrvo's ``do_step_ms`` (its ``do_step()`` alone).
    """

    name: str
    version: str | None
    n: int
    obstacles: bool
    ms_per_step: float | None
    setup_s: float | None
    steps: int
    notes: str
    skipped: str | None = None
    extra: Mapping[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Whether a time was measured."""
        return self.ms_per_step is not None

    def summary(self) -> str:
        """``"12.3"`` (ms per step) or ``"skipped (reason)"``."""
        if self.ms_per_step is None:
            return f"skipped ({self.skipped})"
        return f"{self.ms_per_step:.3g}"


def version_of(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def skipped_result(
    name: str,
    version: str | None,
    scene: Scene,
    notes: str,
    reason: str,
    setup_s: float | None = None,
) -> PeerResult:
    return PeerResult(
        name=name,
        version=version,
        n=scene.n,
        obstacles=scene.obstacles,
        ms_per_step=None,
        setup_s=setup_s,
        steps=0,
        notes=notes,
        skipped=reason,
    )


@dataclass
class Timing:
    times: list[float]  # s, one per timed step
    parts: dict[str, list[float]]  # s, sub-timings the step function reported
    cpu_per_wall: float
    first_step_s: float  # s, the first warm-up step (includes any JIT compilation)
    skipped: str | None
    steps_run: int = 0  # warm-up + timed steps actually run


def time_steps(
    step: Callable[[], Mapping[str, float] | None],
    *,
    steps: int,
    warmup: int,
    step_budget_s: float,
    total_budget_s: float,
) -> Timing:
    """Run ``max(warmup, 2)`` untimed steps, then time up to ``steps`` steps.

    ``step`` may return sub-timings in seconds (e.g. ``{"do_step": 0.004}``). The first step is
    exempt from the budget (PySocialForce compiles its Numba helpers there, uncached) and its time
    is kept as ``first_step_s``; the run is abandoned (``skipped`` set) when a later warm-up step
    takes longer than ``step_budget_s``. The timed loop stops early once its steps add up to
    ``total_budget_s`` (the result then has fewer steps).
    """
    first_step_s = math.nan
    for k in range(max(warmup, 2)):  # at least one untimed step after the first, for the budget
        t0 = time.perf_counter()
        step()
        elapsed = time.perf_counter() - t0
        if k == 0:
            first_step_s = elapsed
        elif elapsed > step_budget_s:
            reason = f"warm-up step {k + 1} took {elapsed:.2f} s > budget {step_budget_s:g} s"
            return Timing([], {}, math.nan, first_step_s, reason)
    times: list[float] = []
    parts: dict[str, list[float]] = {}
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for _ in range(steps):
        t0 = time.perf_counter()
        sub = step()
        times.append(time.perf_counter() - t0)
        for key, value in (sub or {}).items():
            parts.setdefault(key, []).append(value)
        if sum(times) > total_budget_s:
            break
    wall = time.perf_counter() - wall0
    cpu_per_wall = (time.process_time() - cpu0) / wall if wall > 0 else math.nan
    return Timing(times, parts, cpu_per_wall, first_step_s, None, max(warmup, 2) + len(times))


def measured_result(
    name: str,
    version: str,
    scene: Scene,
    notes: str,
    setup_s: float,
    timing: Timing,
    dt: float,
    end_positions: np.ndarray,
) -> PeerResult:
    """Assemble a measured result; ``end_positions`` [n, 2] (m, scene order) are the peer's
    positions after all steps, used to check that its agents really walked to their goals."""
    if timing.skipped is not None:
        return skipped_result(name, version, scene, notes, timing.skipped, setup_s)
    approach = np.linalg.norm(scene.goals - scene.positions, axis=1) - np.linalg.norm(
        scene.goals - end_positions, axis=1
    )
    extra = {
        "cpu_per_wall": timing.cpu_per_wall,
        "dt_s": dt,
        "first_step_s": timing.first_step_s,
        # Mean rate at which agents closed in on their goals over the simulated time, m/s: > 0
        # (and below 1.3) shows the peer simulated the intended walk, not a standing crowd.
        "goal_speed_mps": float(approach.mean()) / (timing.steps_run * dt),
    }
    extra.update({f"{k}_ms": 1e3 * statistics.median(v) for k, v in timing.parts.items()})
    return PeerResult(
        name=name,
        version=version,
        n=scene.n,
        obstacles=scene.obstacles,
        ms_per_step=1e3 * statistics.median(timing.times),
        setup_s=setup_s,
        steps=len(timing.times),
        notes=notes,
        extra=extra,
    )


def unit_towards(frm: np.ndarray, to: np.ndarray) -> np.ndarray:
    """[n, 2] unit vectors from ``frm`` [n, 2] to ``to`` [n, 2] (zero where they coincide)."""
    d = to - frm
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    return np.divide(d, norm, out=np.zeros_like(d), where=norm > 0)


def check_args(steps: int, dt: float) -> None:
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")


def import_peer(module: str):
    """``module`` imported, or `PeerUnavailable` saying why not."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise PeerUnavailable(f"{module} not importable: {exc}") from exc


def refuse(name: str, version: str | None, scene: Scene, notes: str, max_n: int | None,
           why: str = "") -> PeerResult | None:
    """The skipped result of a scene the peer is not run on (no agents, or more than ``max_n``, ``why``);
    None when it is run."""
    if scene.n == 0:
        return skipped_result(name, version, scene, notes, "no agents")
    if max_n is not None and scene.n > max_n:
        return skipped_result(name, version, scene, notes, f"N > {max_n}{why}")
    return None
