"""JuPedSim (PyPI ``jupedsim``): C++ library, its ``SocialForceModel`` (Helbing, Farkas & Vicsek 2000)."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Final

import numpy as np
import shapely

from bench.peers._base import DEFAULT_DT, DEFAULT_STEP_BUDGET_S, DEFAULT_TOTAL_BUDGET_S, DEFAULT_WARMUP
from bench.peers._base import PeerResult, check_args, import_peer, measured_result, refuse, time_steps
from bench.peers._base import unit_towards, version_of

if TYPE_CHECKING:
    from sfm.benchmark_room import Scene

# JuPedSim's default and recommended time step. Its SocialForceModel (default stiffness: body force
# 1.2e5 kg/s², friction 2.4e5 kg/(m s), mass 80 kg; first-order Euler) blows up at 0.05 s in this
# scene: at N = 100 with pillars, speeds pass 100 m/s after ~14 steps and an agent leaves the
# geometry (an error). At 0.01 s (and 0.02 s) it ran 10 s of the scene with speeds < 2.4 m/s.
JUPEDSIM_MAX_DT: Final = 0.01  # s, jupedsim.Simulation default dt

# JuPedSim always needs a walkable area, whose boundary it treats as walls. In the obstacle-free
# variant that area is the room grown by this margin, beyond its wall look-up (segments within 4 m
# of the agent's 4 m grid cell, so at most ~8 m away): no wall acts, as in the other peers' run.
JUPEDSIM_OPEN_MARGIN: Final = 10.0  # m


def run_jupedsim(scene: Scene, steps: int, dt: float = DEFAULT_DT, *, warmup: int = DEFAULT_WARMUP,
                 max_n: int | None = None, step_budget_s: float = DEFAULT_STEP_BUDGET_S,
                 total_budget_s: float = DEFAULT_TOTAL_BUDGET_S, max_dt: float | None = JUPEDSIM_MAX_DT) -> PeerResult:
    """Time ``jupedsim.Simulation.iterate()`` with its ``SocialForceModel`` on ``scene``.

    Configuration: ``SocialForceModel()`` and ``SocialForceModelAgentParameters`` defaults (mass
    80 kg, reaction time 0.5 s, A = 2000 N, B = 0.08 m, radius 0.3 m, body force 1.2e5 kg/s²,
    friction 2.4e5 kg/(m s)) with desired speed 1.3 m/s. The time step is ``min(dt, max_dt)``:
    0.01 s by default, because at 0.05 s its first-order SFM blows up (see `JUPEDSIM_MAX_DT`); one
    timed step is then one ``iterate()`` of 0.01 s, and covering 0.05 s costs five. The walkable
    area is the room minus the pillars (its boundary gives the walls); without obstacles it is the
    room grown by `JUPEDSIM_OPEN_MARGIN` so that no wall acts. Each agent follows a journey with
    one direct steering stage whose target is its own goal, the same goal as in our engine.

    Args: those of every runner (`bench.peers`), and
        max_dt: largest time step JuPedSim is run with (None: exactly ``dt``).

    Raises:
        PeerUnavailable: jupedsim cannot be imported.
    """
    check_args(steps, dt)
    name = "JuPedSim"
    jps = import_peer("jupedsim")
    version = getattr(jps, "__version__", None) or version_of("jupedsim")
    notes = (
        "C++ SocialForceModel (Helbing 2000: exp. repulsion + body force + friction), "
        "neighbour grid with 2.5 m cut-off, walls from a 4 m grid (segments up to ~8 m); its "
        "default params, desired speed 1.3 m/s, direct-steering targets = our goals; serial C++"
    )
    sim_dt = dt if max_dt is None else min(dt, max_dt)
    notes += f"; dt {sim_dt:g} s" + (f" (not {dt:g}: unstable)" if sim_dt != dt else "")
    refused = refuse(name, version, scene, notes, max_n)
    if refused is not None:
        return refused

    t0 = time.perf_counter()
    if scene.obstacles:
        area = scene.walkable_area()
    else:
        m = JUPEDSIM_OPEN_MARGIN
        area = shapely.box(-m, -m, scene.side + m, scene.side + m)
    sim = jps.Simulation(model=jps.SocialForceModel(), geometry=area, dt=sim_dt)
    stage = sim.add_direct_steering_stage()
    journey = sim.add_journey(jps.JourneyDescription([stage]))
    heading = unit_towards(scene.positions, scene.goals)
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

    timing = time_steps(step, steps=steps, warmup=warmup, step_budget_s=step_budget_s,
                        total_budget_s=total_budget_s)
    if timing.skipped is None and sim.agent_count() != scene.n:
        raise RuntimeError(f"JuPedSim lost agents: {sim.agent_count()} of {scene.n} left")
    index = {agent_id: k for k, agent_id in enumerate(ids)}
    end = np.empty((scene.n, 2))
    for agent in sim.agents():
        end[index[agent.id]] = agent.position
    return measured_result(name, version, scene, notes, setup_s, timing, sim_dt, end)
