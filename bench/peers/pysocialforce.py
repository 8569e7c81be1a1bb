"""PySocialForce (PyPI ``pysocialforce``): NumPy, all-pairs social force plus a Python loop over agents for the
obstacle force."""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from bench.peers._base import DEFAULT_DT, DEFAULT_STEP_BUDGET_S, DEFAULT_TOTAL_BUDGET_S, DEFAULT_WARMUP
from bench.peers._base import PeerResult, PeerUnavailable, check_args, measured_result, refuse, time_steps
from bench.peers._base import unit_towards, version_of

if TYPE_CHECKING:
    from sfm.benchmark_room import Scene

# PySocialForce's SocialForce builds several N·(N-1)×2 float64 temporaries per step
# (64 MB each at N = 2000, 1.6 GB at N = 10 000), so larger N is not even attempted.
PYSOCIALFORCE_MAX_N: Final = 2000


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


def run_pysocialforce(scene: Scene, steps: int, dt: float = DEFAULT_DT, *, warmup: int = DEFAULT_WARMUP,
                      max_n: int = PYSOCIALFORCE_MAX_N, step_budget_s: float = DEFAULT_STEP_BUDGET_S,
                      total_budget_s: float = DEFAULT_TOTAL_BUDGET_S) -> PeerResult:
    """Time ``pysocialforce.Simulator.step()`` on ``scene``.

    Configuration: PySocialForce's default config with the time step set (it reads a top-level
    ``step_width``, default 0.4 s, not the ``[scene] step_width`` of its default file). It has no
    desired-speed parameter: the desired and maximum speed are ``max_speed_multiplier`` (1.3) times
    each agent's initial speed, so agents start at 1.3 / 1.3 = 1 m/s towards their goal instead of
    at rest (a resting agent would get a desired speed of 0 and never move). Obstacles are the 84
    segments as ``[x1, x2, y1, y2]`` lines, which it samples at 10 points/m.

    Args: those of every runner (`bench.peers`); ``max_n`` defaults to `PYSOCIALFORCE_MAX_N` (all-pairs memory).

    Raises:
        PeerUnavailable: pysocialforce cannot be imported.
    """
    check_args(steps, dt)
    name = "PySocialForce"
    psf = _import_pysocialforce()
    version = getattr(psf, "__version__", None) or version_of("pysocialforce")
    notes = (
        "NumPy all-pairs social force (Moussaid 2009 form) + goal force + obstacle force "
        "(Python loop over agents vs wall points at 10/m) + empty group forces; its default "
        "params; dt via top-level step_width; desired speed = 1.3 x initial speed, so agents "
        "start at 1 m/s towards their goal; single-threaded NumPy + uncached Numba helpers "
        "(compiled in the first setup/step of a process)"
    )
    refused = refuse(name, version, scene, notes, max_n, ": all-pairs O(N^2) memory/time")
    if refused is not None:
        return refused

    from pysocialforce.utils import DefaultConfig

    t0 = time.perf_counter()
    # Same lookup PedState does: the top-level key, else its 1.3 fallback.
    multiplier = DefaultConfig()("max_speed_multiplier", 1.3)
    v0 = unit_towards(scene.positions, scene.goals) * (scene.desired_speed / multiplier)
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
        timing = time_steps(step, steps=steps, warmup=warmup, step_budget_s=step_budget_s,
                            total_budget_s=total_budget_s)
    return measured_result(name, version, scene, notes, setup_s, timing, dt, sim.peds.pos().copy())
