"""pyrvo (PyPI ``pyrvo``): Python binding of RVO2, ORCA (van den Berg et al. 2011)."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Final

import numpy as np

from bench.peers._base import DEFAULT_DT, DEFAULT_STEP_BUDGET_S, DEFAULT_TOTAL_BUDGET_S, DEFAULT_WARMUP
from bench.peers._base import PeerResult, check_args, import_peer, measured_result, refuse, time_steps
from bench.peers._base import version_of

if TYPE_CHECKING:
    from sfm.benchmark_room import Scene

# ORCA has no built-in agent defaults: these are RVO2's "Blocks" example values (neighbour
# distance 15 m, 10 neighbours, time horizons 5 s for agents and obstacles, max speed 2 m/s) with a
# pedestrian radius instead of the example's 2 m (at 1.2 m spacing 2 m overlaps every neighbour).
ORCA_NEIGHBOR_DIST: Final = 15.0  # m, RVO2 examples/Blocks.cc
ORCA_MAX_NEIGHBORS: Final = 10  # RVO2 examples/Blocks.cc
ORCA_TIME_HORIZON: Final = 5.0  # s, RVO2 examples/Blocks.cc
ORCA_TIME_HORIZON_OBST: Final = 5.0  # s, RVO2 examples/Blocks.cc
ORCA_RADIUS: Final = 0.3  # m, pedestrian body radius (JuPedSim's default radius too)
ORCA_MAX_SPEED: Final = 2.0  # m/s, RVO2 examples/Blocks.cc


def run_pyrvo(scene: Scene, steps: int, dt: float = DEFAULT_DT, *, warmup: int = DEFAULT_WARMUP,
              max_n: int | None = None, step_budget_s: float = DEFAULT_STEP_BUDGET_S,
              total_budget_s: float = DEFAULT_TOTAL_BUDGET_S) -> PeerResult:
    """Time one ORCA step of ``pyrvo.RVOSimulator`` on ``scene``.

    A step is what a user of pyrvo must do each step: read the positions, set each agent's
    preferred velocity (1.3 m/s towards its goal, shortened so as not to overshoot it) and call
    ``do_step()``; ``extra["do_step_ms"]`` is the ``do_step()`` part alone. Agent parameters are
    the `ORCA_*` constants (RVO2's example values; ORCA has no defaults of its own). Pillars are
    counter-clockwise obstacle polygons and the room a clockwise (enclosing) one.

    Args: those of every runner (`bench.peers`).

    Raises:
        PeerUnavailable: pyrvo cannot be imported.
    """
    check_args(steps, dt)
    name = "pyrvo"
    pyrvo = import_peer("pyrvo")
    version = version_of("pyrvo")
    notes = (
        "ORCA velocity LP (RVO2 via pybind11, float32), k-d tree, "
        f"{ORCA_MAX_NEIGHBORS} neighbours within {ORCA_NEIGHBOR_DIST:g} m, horizons "
        f"{ORCA_TIME_HORIZON:g}/{ORCA_TIME_HORIZON_OBST:g} s, radius {ORCA_RADIUS:g} m, max speed "
        f"{ORCA_MAX_SPEED:g} m/s (RVO2 example values, pedestrian radius); step = Python "
        "loop reading positions and setting preferred velocities + do_step(); built without "
        "OpenMP, serial"
    )
    refused = refuse(name, version, scene, notes, max_n)
    if refused is not None:
        return refused

    t0 = time.perf_counter()
    # neighbour distance, max neighbours, time horizons (agents, obstacles), radius, max speed
    agent = (ORCA_NEIGHBOR_DIST, ORCA_MAX_NEIGHBORS, ORCA_TIME_HORIZON, ORCA_TIME_HORIZON_OBST, ORCA_RADIUS,
             ORCA_MAX_SPEED)
    sim = pyrvo.RVOSimulator(dt, *agent)
    for p, v in zip(scene.positions.tolist(), scene.velocities.tolist()):
        sim.add_agent(tuple(p), *agent, tuple(v))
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

    timing = time_steps(step, steps=steps, warmup=warmup, step_budget_s=step_budget_s,
                        total_budget_s=total_budget_s)
    end = np.array([sim.get_agent_position(i).to_tuple() for i in range(n)], dtype=np.float64)
    return measured_result(name, version, scene, notes, setup_s, timing, dt, end)
