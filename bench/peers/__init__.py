"""Run the benchmark scene (`sfm/benchmark_room.py`) through the peer simulators and time one step.

Peers (all optional, from the ``bench`` extra):

* PySocialForce (PyPI ``pysocialforce``): NumPy, all-pairs social force (Moussaïd et al. 2009
  interaction direction) plus a Python loop over agents for the obstacle force.
* JuPedSim (PyPI ``jupedsim``): C++ library, its ``SocialForceModel`` (Helbing, Farkas & Vicsek
  2000) with a neighbour grid (2.5 m agent cut-off) and a 4 m wall grid (walls up to ~8 m away).
* pyrvo (PyPI ``pyrvo``): Python binding of RVO2, ORCA (van den Berg et al. 2011), a k-d tree
  over agents and obstacles; not a force model but the usual collision-avoidance alternative.

Each runner, one module a peer, is ``run_<peer>(scene, steps, dt=0.05, *, warmup=5, max_n, step_budget_s=2,
total_budget_s=30)``: it builds the same scene inside the peer, runs ``warmup`` untimed steps, then times
``steps`` steps of ``dt`` s and returns a `PeerResult` with the median ms per step. It raises
`PeerUnavailable` when the package cannot be imported. Scenes with more than ``max_n`` agents are skipped
(None: no limit); so is a peer whose warm-up step takes longer than ``step_budget_s``, and the timed loop
stops early past ``total_budget_s`` (fewer steps). A peer that would take too long is not run
and comes back with ``skipped`` set (above a per-peer agent limit, or when a warm-up step after
the first exceeds ``step_budget_s``); no number is ever made up for it. `run_all` runs every peer
and turns `PeerUnavailable` and peer errors into skipped results, so a caller gets one row per
peer.

Parameters are each peer's own defaults except the desired speed (1.3 m/s) and the time step
(0.05 s); where a peer cannot take those exactly, ``notes`` says what was done instead.

Run ``python -m bench.peers --help`` from the repository root for a quick table.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Final

from bench.peers._base import DEFAULT_DT, DEFAULT_WARMUP, PeerResult, PeerUnavailable, skipped_result, version_of
from bench.peers.jupedsim import run_jupedsim
from bench.peers.pyrvo import run_pyrvo
from bench.peers.pysocialforce import run_pysocialforce

if TYPE_CHECKING:
    from sfm.benchmark_room import Scene

__all__ = ["PEERS", "PeerResult", "PeerUnavailable", "run_all", "run_jupedsim", "run_pyrvo", "run_pysocialforce"]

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
            results.append(skipped_result(name, None, scene, "", f"not installed: {exc}"))
        except Exception as exc:  # a peer's failure must not end the benchmark of the others
            version = version_of(_DISTRIBUTIONS[name])
            reason = f"error: {type(exc).__name__}: {exc}"
            results.append(skipped_result(name, version, scene, "", reason))
    return results
