"""JuPedSim in the closed rooms of the door-flow sweep (`bench.door_flow`, `sfm.verification.door_room`).

The same room, door and start positions as ours. JuPedSim needs a walkable polygon, so the wall with the
door is 5 cm thick (ours: a line); beyond it is a 10 m x 4 m area with an exit stage 2-3 m past the wall,
where agents leave. Its routing (a navigation mesh) takes every agent through the door; its collision-free
speed model (its default) runs at its default dt 0.01 s with 0.2 m bodies and desired speed 1.34 m/s.
"""
from __future__ import annotations

import numpy as np
import shapely

from bench.peers._base import import_peer

_WALL = 0.05  # m, thickness of the wall with the door
_SAMPLE = 10  # iterations between the position reads that time the passages


def door_flow(room: str, width: float, agents: int, *, seed: int = 0, dt: float = 0.01, seconds: float = 300.0,
              desired_speed: float = 1.34, radius: float = 0.2) -> dict:
    """``flow`` (P/(m s), between the passages at 10 % and 70 % of the crowd, as ours), ``through`` and
    ``seconds`` of JuPedSim's collision-free speed model leaving `sfm.verification.ROOMS`' ``room``."""
    from sfm.scenes import place
    from sfm.verification import ROOMS, door_span, specific_flow

    jps = import_peer("jupedsim")
    x0, x1, depth, _ = ROOMS[room]
    lo_x, hi_x = door_span(room, width)
    inside = shapely.box(x0, -depth, x1, -_WALL / 2)
    door = shapely.box(lo_x, -_WALL, hi_x, _WALL)
    outside = shapely.box(min(x0, lo_x - 5.0), _WALL / 2, max(x1, hi_x + 5.0), 4.0)
    area = shapely.union_all([inside, door, outside])
    sim = jps.Simulation(model=jps.CollisionFreeSpeedModel(), geometry=area, dt=dt)
    exit_stage = sim.add_exit_stage(shapely.box(lo_x - 2.0, 2.0, hi_x + 2.0, 3.0))
    journey = sim.add_journey(jps.JourneyDescription([exit_stage]))
    rng = np.random.default_rng(seed)
    start = place(rng, agents, x0 + 0.3, x1 - 0.3, -depth + 0.3, -0.5)
    ids = [sim.add_agent(jps.CollisionFreeSpeedModelAgentParameters(
        position=tuple(p), journey_id=journey, stage_id=exit_stage, desired_speed=desired_speed, radius=radius))
        for p in start.tolist()]
    passed: dict[int, float] = {}
    below = {i: True for i in ids}
    while sim.agent_count() and sim.elapsed_time() < seconds:
        for _ in range(_SAMPLE):
            sim.iterate()
        for agent in sim.agents():
            if below[agent.id] and agent.position[1] > 0.0:
                below[agent.id] = False
                passed[agent.id] = sim.elapsed_time()
        for agent_id in sim.removed_agents():
            if agent_id not in passed:  # left between two reads: it passed in that interval
                passed[agent_id] = sim.elapsed_time()
    times = np.sort(np.array(list(passed.values())))
    return {"flow": specific_flow(times, agents, width), "through": int(len(times)),
            "seconds": float(times[-1]) if len(times) else None}
