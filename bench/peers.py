"""Run the benchmark scene (`bench/scene.py`) through the peer simulators and time one step.

Peers (all optional, from the ``bench`` extra):

* PySocialForce (PyPI ``pysocialforce``): NumPy, all-pairs social force (Moussaïd et al. 2009
  interaction direction) plus a Python loop over agents for the obstacle force.
* JuPedSim (PyPI ``jupedsim``): C++ library, its ``SocialForceModel`` (Helbing, Farkas & Vicsek
  2000) with a neighbour grid (2.5 m agent cut-off) and a 4 m wall grid (walls up to ~8 m away).
* pyrvo (PyPI ``pyrvo``): Python binding of RVO2, ORCA (van den Berg et al. 2011), a k-d tree
  over agents and obstacles; not a force model but the usual collision-avoidance alternative.

Each ``run_<peer>(scene, steps, dt=0.05)`` builds the same scene inside the peer, runs warm-up
steps, then times ``steps`` steps and returns a `PeerResult` with the median ms per step. It raises
`PeerUnavailable` when the package cannot be imported. A peer that would take too long is not run
and comes back with ``skipped`` set (above a per-peer agent limit, or when a warm-up step after
the first exceeds ``step_budget_s``); no number is ever made up for it. `run_all` runs every peer
and turns `PeerUnavailable` and peer errors into skipped results, so a caller gets one row per
peer.

Parameters are each peer's own defaults except the desired speed (1.3 m/s) and the time step
(0.05 s); where a peer cannot take those exactly, ``notes`` says what was done instead.

Run ``python -m bench.peers --help`` from the repository root for a quick table.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import logging
import math
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Final

import numpy as np

if TYPE_CHECKING:
    from bench.scene import Scene

DEFAULT_DT: Final = 0.05  # s, issue 2 benchmark time step
DEFAULT_WARMUP: Final = 5  # steps run before timing (first-call allocations, caches)
DEFAULT_STEP_BUDGET_S: Final = 2.0  # s; a peer whose warm-up step takes longer is skipped
DEFAULT_TOTAL_BUDGET_S: Final = 30.0  # s; the timed loop stops early past this (fewer steps)

# PySocialForce's SocialForce builds several N·(N-1)×2 float64 temporaries per step
# (64 MB each at N = 2000, 1.6 GB at N = 10 000), so larger N is not even attempted.
PYSOCIALFORCE_MAX_N: Final = 2000

# JuPedSim's default and recommended time step. Its SocialForceModel (default stiffness: body force
# 1.2e5 kg/s², friction 2.4e5 kg/(m s), mass 80 kg; first-order Euler) blows up at 0.05 s in this
# scene: at N = 100 with pillars, speeds pass 100 m/s after ~14 steps and an agent leaves the
# geometry (an error). At 0.01 s (and 0.02 s) it ran 10 s of the scene with speeds < 2.4 m/s.
JUPEDSIM_MAX_DT: Final = 0.01  # s, jupedsim.Simulation default dt

# JuPedSim always needs a walkable area, whose boundary it treats as walls. In the obstacle-free
# variant that area is the room grown by this margin, beyond its wall look-up (segments within 4 m
# of the agent's 4 m grid cell, so at most ~8 m away): no wall acts, as in the other peers' run.
JUPEDSIM_OPEN_MARGIN: Final = 10.0  # m

# ORCA has no built-in agent defaults: these are RVO2's "Blocks" example values (neighbour
# distance 15 m, 10 neighbours, time horizons 5 s for agents and obstacles, max speed 2 m/s) with a
# pedestrian radius instead of the example's 2 m (at 1.2 m spacing 2 m overlaps every neighbour).
ORCA_NEIGHBOR_DIST: Final = 15.0  # m, RVO2 examples/Blocks.cc
ORCA_MAX_NEIGHBORS: Final = 10  # RVO2 examples/Blocks.cc
ORCA_TIME_HORIZON: Final = 5.0  # s, RVO2 examples/Blocks.cc
ORCA_TIME_HORIZON_OBST: Final = 5.0  # s, RVO2 examples/Blocks.cc
ORCA_RADIUS: Final = 0.3  # m, pedestrian body radius (JuPedSim's default radius too)
ORCA_MAX_SPEED: Final = 2.0  # m/s, RVO2 examples/Blocks.cc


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


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


@contextlib.contextmanager
def _chdir(path: str) -> Iterator[None]:
    old = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


def _import_pysocialforce() -> Any:
    """Import pysocialforce without its import side effects.

    Its ``utils/logging.py`` sets the root logger to DEBUG, adds a stream handler to it (every
    library's debug output then reaches stderr) and opens ``file.log`` in the working directory.
    We import it inside a temporary directory and remove the handlers it added.
    """
    if "pysocialforce" in sys.modules:
        return sys.modules["pysocialforce"]
    loggers = {id(lg): lg for lg in (logging.getLogger(), logging.getLogger("root"))}.values()
    saved = [(lg, list(lg.handlers), lg.level) for lg in loggers]
    disabled = logging.root.manager.disable
    logging.disable(logging.INFO)  # matplotlib, imported by it, logs through the new handler
    try:
        with tempfile.TemporaryDirectory() as tmp, _chdir(tmp):
            import pysocialforce
    except ImportError as exc:
        raise PeerUnavailable(f"pysocialforce not importable: {exc}") from exc
    finally:
        logging.disable(disabled)
        for lg, handlers, level in saved:
            for h in [h for h in lg.handlers if h not in handlers]:
                lg.removeHandler(h)
                h.close()
            lg.setLevel(level)
    return pysocialforce


def _skipped(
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
class _Timing:
    times: list[float]  # s, one per timed step
    parts: dict[str, list[float]]  # s, sub-timings the step function reported
    cpu_per_wall: float
    first_step_s: float  # s, the first warm-up step (includes any JIT compilation)
    skipped: str | None
    steps_run: int = 0  # warm-up + timed steps actually run


def _time_steps(
    step: Callable[[], Mapping[str, float] | None],
    *,
    steps: int,
    warmup: int,
    step_budget_s: float,
    total_budget_s: float,
) -> _Timing:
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
            return _Timing([], {}, math.nan, first_step_s, reason)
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
    return _Timing(times, parts, cpu_per_wall, first_step_s, None, max(warmup, 2) + len(times))


def _result(
    name: str,
    version: str,
    scene: Scene,
    notes: str,
    setup_s: float,
    timing: _Timing,
    dt: float,
    end_positions: np.ndarray,
) -> PeerResult:
    """Assemble a measured result; ``end_positions`` [n, 2] (m, scene order) are the peer's
    positions after all steps, used to check that its agents really walked to their goals."""
    if timing.skipped is not None:
        return _skipped(name, version, scene, notes, timing.skipped, setup_s)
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


def _unit_towards(frm: np.ndarray, to: np.ndarray) -> np.ndarray:
    """[n, 2] unit vectors from ``frm`` [n, 2] to ``to`` [n, 2] (zero where they coincide)."""
    d = to - frm
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    return np.divide(d, norm, out=np.zeros_like(d), where=norm > 0)


def _check_args(steps: int, dt: float) -> None:
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")


def run_pysocialforce(
    scene: Scene,
    steps: int,
    dt: float = DEFAULT_DT,
    *,
    warmup: int = DEFAULT_WARMUP,
    max_n: int = PYSOCIALFORCE_MAX_N,
    step_budget_s: float = DEFAULT_STEP_BUDGET_S,
    total_budget_s: float = DEFAULT_TOTAL_BUDGET_S,
) -> PeerResult:
    """Time ``pysocialforce.Simulator.step()`` on ``scene``.

    Configuration: PySocialForce's default config with the time step set (it reads a top-level
    ``step_width``, default 0.4 s, not the ``[scene] step_width`` of its default file). It has no
    desired-speed parameter: the desired and maximum speed are ``max_speed_multiplier`` (1.3) times
    each agent's initial speed, so agents start at 1.3 / 1.3 = 1 m/s towards their goal instead of
    at rest (a resting agent would get a desired speed of 0 and never move). Obstacles are the 84
    segments as ``[x1, x2, y1, y2]`` lines, which it samples at 10 points/m.

    Args:
        scene: the benchmark scene.
        steps: number of timed steps.
        dt: time step, s.
        warmup: untimed steps first.
        max_n: scenes with more agents are skipped (all-pairs memory).
        step_budget_s: skip when one warm-up step takes longer.
        total_budget_s: stop the timed loop early past this.

    Raises:
        PeerUnavailable: pysocialforce cannot be imported.
    """
    _check_args(steps, dt)
    name = "PySocialForce"
    psf = _import_pysocialforce()
    version = getattr(psf, "__version__", None) or _version("pysocialforce")
    notes = (
        "NumPy all-pairs social force (Moussaid 2009 form) + goal force + obstacle force "
        "(Python loop over agents vs wall points at 10/m) + empty group forces; its default "
        "params; dt via top-level step_width; desired speed = 1.3 x initial speed, so agents "
        "start at 1 m/s towards their goal; single-threaded NumPy + uncached Numba helpers "
        "(compiled in the first setup/step of a process)"
    )
    if scene.n == 0:
        return _skipped(name, version, scene, notes, "no agents")
    if scene.n > max_n:
        return _skipped(name, version, scene, notes, f"N > {max_n}: all-pairs O(N^2) memory/time")

    from pysocialforce.utils import DefaultConfig

    t0 = time.perf_counter()
    # Same lookup PedState does: the top-level key, else its 1.3 fallback.
    multiplier = DefaultConfig()("max_speed_multiplier", 1.3)
    v0 = _unit_towards(scene.positions, scene.goals) * (scene.desired_speed / multiplier)
    state = np.concatenate([scene.positions, v0, scene.goals], axis=1).astype(np.float64)
    lines = [[a[0], b[0], a[1], b[1]] for a, b in scene.segments().tolist()]
    # PySocialForce reads its config from a TOML file; a temporary one carries only the time step.
    with tempfile.TemporaryDirectory() as tmp:
        cfg = os.path.join(tmp, "bench.toml")
        with open(cfg, "w") as f:
            f.write(f"step_width = {dt!r}\n")
        sim = psf.Simulator(state, obstacles=lines or None, config_file=cfg)
    setup_s = time.perf_counter() - t0
    if not np.allclose(sim.peds.max_speeds, scene.desired_speed):
        raise RuntimeError("PySocialForce did not take the desired speed from the initial speed")
    if sim.peds.step_width != dt:
        raise RuntimeError(f"PySocialForce step_width is {sim.peds.step_width}, wanted {dt}")

    def step() -> None:
        sim.step()

    with np.errstate(all="ignore"):  # its normalisations divide 0/0 for agents on their goal
        timing = _time_steps(
            step,
            steps=steps,
            warmup=warmup,
            step_budget_s=step_budget_s,
            total_budget_s=total_budget_s,
        )
    return _result(name, version, scene, notes, setup_s, timing, dt, sim.peds.pos().copy())


def run_jupedsim(
    scene: Scene,
    steps: int,
    dt: float = DEFAULT_DT,
    *,
    warmup: int = DEFAULT_WARMUP,
    max_n: int | None = None,
    step_budget_s: float = DEFAULT_STEP_BUDGET_S,
    total_budget_s: float = DEFAULT_TOTAL_BUDGET_S,
    max_dt: float | None = JUPEDSIM_MAX_DT,
) -> PeerResult:
    """Time ``jupedsim.Simulation.iterate()`` with its ``SocialForceModel`` on ``scene``.

    Configuration: ``SocialForceModel()`` and ``SocialForceModelAgentParameters`` defaults (mass
    80 kg, reaction time 0.5 s, A = 2000 N, B = 0.08 m, radius 0.3 m, body force 1.2e5 kg/s²,
    friction 2.4e5 kg/(m s)) with desired speed 1.3 m/s. The time step is ``min(dt, max_dt)``:
    0.01 s by default, because at 0.05 s its first-order SFM blows up (see `JUPEDSIM_MAX_DT`); one
    timed step is then one ``iterate()`` of 0.01 s, and covering 0.05 s costs five. The walkable
    area is the room minus the pillars (its boundary gives the walls); without obstacles it is the
    room grown by `JUPEDSIM_OPEN_MARGIN` so that no wall acts. Each agent follows a journey with
    one direct steering stage whose target is its own goal, the same goal as in our engine.

    Args:
        scene: the benchmark scene.
        steps: number of timed steps.
        dt: benchmark time step, s.
        max_dt: largest time step JuPedSim is run with (None: exactly ``dt``).
        warmup: untimed steps first.
        max_n: scenes with more agents are skipped (None: no limit).
        step_budget_s: skip when one warm-up step takes longer.
        total_budget_s: stop the timed loop early past this.

    Raises:
        PeerUnavailable: jupedsim cannot be imported.
    """
    _check_args(steps, dt)
    name = "JuPedSim"
    try:
        import jupedsim as jps
        import shapely
    except ImportError as exc:
        raise PeerUnavailable(f"jupedsim not importable: {exc}") from exc
    version = getattr(jps, "__version__", None) or _version("jupedsim")
    notes = (
        "C++ SocialForceModel (Helbing 2000: exp. repulsion + body force + friction), "
        "neighbour grid with 2.5 m cut-off, walls from a 4 m grid (segments up to ~8 m); its "
        "default params, desired speed 1.3 m/s, direct-steering targets = our goals; serial C++"
    )
    sim_dt = dt if max_dt is None else min(dt, max_dt)
    notes += f"; dt {sim_dt:g} s" + (f" (not {dt:g}: unstable)" if sim_dt != dt else "")
    if scene.n == 0:
        return _skipped(name, version, scene, notes, "no agents")
    if max_n is not None and scene.n > max_n:
        return _skipped(name, version, scene, notes, f"N > {max_n}")

    t0 = time.perf_counter()
    if scene.obstacles:
        area = scene.walkable_area()
    else:
        m = JUPEDSIM_OPEN_MARGIN
        area = shapely.box(-m, -m, scene.side + m, scene.side + m)
    sim = jps.Simulation(model=jps.SocialForceModel(), geometry=area, dt=sim_dt)
    stage = sim.add_direct_steering_stage()
    journey = sim.add_journey(jps.JourneyDescription([stage]))
    heading = _unit_towards(scene.positions, scene.goals)
    ids = []
    for p, h, v in zip(scene.positions.tolist(), heading.tolist(), scene.velocities.tolist()):
        params = jps.SocialForceModelAgentParameters(
            position=tuple(p),
            orientation=tuple(h),
            journey_id=journey,
            stage_id=stage,
            velocity=tuple(v),
            desired_speed=scene.desired_speed,
        )
        ids.append(sim.add_agent(params))
    # One pass over sim.agents(): looking each agent up with sim.agent(id) is far slower at 1e5.
    goal_of = dict(zip(ids, map(tuple, scene.goals.tolist())))
    for agent in sim.agents():
        agent.target = goal_of[agent.id]
    setup_s = time.perf_counter() - t0

    def step() -> None:
        sim.iterate()

    timing = _time_steps(
        step,
        steps=steps,
        warmup=warmup,
        step_budget_s=step_budget_s,
        total_budget_s=total_budget_s,
    )
    if timing.skipped is None and sim.agent_count() != scene.n:
        raise RuntimeError(f"JuPedSim lost agents: {sim.agent_count()} of {scene.n} left")
    index = {agent_id: k for k, agent_id in enumerate(ids)}
    end = np.empty((scene.n, 2))
    for agent in sim.agents():
        end[index[agent.id]] = agent.position
    return _result(name, version, scene, notes, setup_s, timing, sim_dt, end)


def run_pyrvo(
    scene: Scene,
    steps: int,
    dt: float = DEFAULT_DT,
    *,
    warmup: int = DEFAULT_WARMUP,
    max_n: int | None = None,
    step_budget_s: float = DEFAULT_STEP_BUDGET_S,
    total_budget_s: float = DEFAULT_TOTAL_BUDGET_S,
) -> PeerResult:
    """Time one ORCA step of ``pyrvo.RVOSimulator`` on ``scene``.

    A step is what a user of pyrvo must do each step: read the positions, set each agent's
    preferred velocity (1.3 m/s towards its goal, shortened so as not to overshoot it) and call
    ``do_step()``; ``extra["do_step_ms"]`` is the ``do_step()`` part alone. Agent parameters are
    the `ORCA_*` constants (RVO2's example values; ORCA has no defaults of its own). Pillars are
    counter-clockwise obstacle polygons and the room a clockwise (enclosing) one.

    Args:
        scene: the benchmark scene.
        steps: number of timed steps.
        dt: time step, s.
        warmup: untimed steps first.
        max_n: scenes with more agents are skipped (None: no limit).
        step_budget_s: skip when one warm-up step takes longer.
        total_budget_s: stop the timed loop early past this.

    Raises:
        PeerUnavailable: pyrvo cannot be imported.
    """
    _check_args(steps, dt)
    name = "pyrvo"
    try:
        import pyrvo
    except ImportError as exc:
        raise PeerUnavailable(f"pyrvo not importable: {exc}") from exc
    version = _version("pyrvo")
    notes = (
        "ORCA velocity LP (RVO2 via pybind11, float32), k-d tree, "
        f"{ORCA_MAX_NEIGHBORS} neighbours within {ORCA_NEIGHBOR_DIST:g} m, horizons "
        f"{ORCA_TIME_HORIZON:g}/{ORCA_TIME_HORIZON_OBST:g} s, radius {ORCA_RADIUS:g} m, max speed "
        f"{ORCA_MAX_SPEED:g} m/s (RVO2 example values, pedestrian radius); step = Python "
        "loop reading positions and setting preferred velocities + do_step(); built without "
        "OpenMP, serial"
    )
    if scene.n == 0:
        return _skipped(name, version, scene, notes, "no agents")
    if max_n is not None and scene.n > max_n:
        return _skipped(name, version, scene, notes, f"N > {max_n}")

    t0 = time.perf_counter()
    sim = pyrvo.RVOSimulator(
        dt,
        ORCA_NEIGHBOR_DIST,
        ORCA_MAX_NEIGHBORS,
        ORCA_TIME_HORIZON,
        ORCA_TIME_HORIZON_OBST,
        ORCA_RADIUS,
        ORCA_MAX_SPEED,
    )
    for p, v in zip(scene.positions.tolist(), scene.velocities.tolist()):
        sim.add_agent(
            tuple(p),
            ORCA_NEIGHBOR_DIST,
            ORCA_MAX_NEIGHBORS,
            ORCA_TIME_HORIZON,
            ORCA_TIME_HORIZON_OBST,
            ORCA_RADIUS,
            ORCA_MAX_SPEED,
            tuple(v),
        )
    if scene.obstacles:
        for corners in scene.pillar_corners().tolist():  # counter-clockwise: solid obstacle
            sim.add_obstacle([tuple(c) for c in corners])
        s = scene.side
        sim.add_obstacle([(0.0, 0.0), (0.0, s), (s, s), (s, 0.0)])  # clockwise: agents inside
        sim.process_obstacles()
    setup_s = time.perf_counter() - t0
    if sim.get_num_agents() != scene.n:
        raise RuntimeError(f"pyrvo holds {sim.get_num_agents()} agents, wanted {scene.n}")
    n = scene.n
    goals = np.asarray(scene.goals, dtype=np.float64)
    speed = scene.desired_speed

    def step() -> dict[str, float]:
        pos = np.array([sim.get_agent_position(i).to_tuple() for i in range(n)], dtype=np.float64)
        d = goals - pos
        dist = np.linalg.norm(d, axis=1, keepdims=True)
        # 1.3 m/s towards the goal, or just enough to land on it within this step.
        scale = np.minimum(speed, dist / dt) / np.maximum(dist, 1e-12)
        for i, v in enumerate((d * scale).tolist()):
            sim.set_agent_pref_velocity(i, v)
        t1 = time.perf_counter()
        sim.do_step()
        return {"do_step": time.perf_counter() - t1}

    timing = _time_steps(
        step,
        steps=steps,
        warmup=warmup,
        step_budget_s=step_budget_s,
        total_budget_s=total_budget_s,
    )
    end = np.array([sim.get_agent_position(i).to_tuple() for i in range(n)], dtype=np.float64)
    return _result(name, version, scene, notes, setup_s, timing, dt, end)


PEERS: Final[dict[str, Callable[..., PeerResult]]] = {
    "PySocialForce": run_pysocialforce,
    "JuPedSim": run_jupedsim,
    "pyrvo": run_pyrvo,
}
_DISTRIBUTIONS: Final = {"PySocialForce": "pysocialforce", "JuPedSim": "jupedsim", "pyrvo": "pyrvo"}


def run_all(
    scene: Scene,
    steps: int,
    dt: float = DEFAULT_DT,
    *,
    warmup: int = DEFAULT_WARMUP,
    peers: list[str] | None = None,
) -> list[PeerResult]:
    """Run every peer (or those named) on ``scene``; one result per peer, in `PEERS` order.

    A peer that is not installed, or that raises, gives a skipped result saying so.
    """
    names = list(PEERS) if peers is None else peers
    unknown = [name for name in names if name not in PEERS]
    if unknown:
        raise ValueError(f"unknown peers {unknown}; known: {list(PEERS)}")
    results = []
    for name in names:
        try:
            results.append(PEERS[name](scene, steps, dt, warmup=warmup))
        except PeerUnavailable as exc:
            results.append(_skipped(name, None, scene, "", f"not installed: {exc}"))
        except Exception as exc:  # a peer's failure must not end the benchmark of the others
            version = _version(_DISTRIBUTIONS[name])
            reason = f"error: {type(exc).__name__}: {exc}"
            results.append(_skipped(name, version, scene, "", reason))
    return results


def main(argv: list[str] | None = None) -> None:
    """Print a markdown table of ms per step for each peer, N and obstacle variant."""
    try:
        from bench.scene import counterflow_scene
    except ModuleNotFoundError:  # run as `python bench/peers.py`: bench/ itself is on sys.path
        from scene import counterflow_scene  # type: ignore[no-redef]

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[10, 100, 1000, 10000])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=DEFAULT_WARMUP)
    ap.add_argument("--dt", type=float, default=DEFAULT_DT)
    ap.add_argument("--peers", nargs="+", choices=list(PEERS), default=list(PEERS))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    print("| peer | version | N | obstacles | ms/step | steps | setup s | cpu/wall | extra |")
    print("|---|---|---:|---|---:|---:|---:|---:|---|")
    for n in args.n:
        for obstacles in (False, True):
            scene = counterflow_scene(n, obstacles=obstacles, seed=args.seed)
            for r in run_all(scene, args.steps, args.dt, warmup=args.warmup, peers=args.peers):
                setup = "" if r.setup_s is None else f"{r.setup_s:.3f}"
                cpu = r.extra.get("cpu_per_wall")
                cpu_s = "" if cpu is None else f"{cpu:.2f}"
                extra = ", ".join(f"{k}={v:.3g}" for k, v in r.extra.items() if k != "cpu_per_wall")
                print(
                    f"| {r.name} | {r.version or '-'} | {n} | {'yes' if obstacles else 'no'} | "
                    f"{r.summary()} | {r.steps} | {setup} | {cpu_s} | {extra} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
