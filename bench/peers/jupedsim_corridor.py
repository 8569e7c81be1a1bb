"""JuPedSim in the periodic corridor of the fundamental diagram (`bench.fundamental_diagram`).

JuPedSim has no periodic world, so the corridor wraps by hand: an agent that passes an end is removed and
added again one period back (same lateral position; the social force model also keeps its velocity). Its
agents do not see across the seam, which is the difference from our engine's `sfm.Periodic` worth knowing
when reading the numbers: near the seam an agent has nobody ahead for a moment. The walkable area runs 3 m
past both ends, so the end walls are outside every model's reach of the agents' range.
"""
from __future__ import annotations

import math

import numpy as np
import shapely

from bench.peers._base import import_peer

MODELS = ("SocialForceModel", "CollisionFreeSpeedModel")
_MARGIN = 3.0  # m of walkable area past each end of the corridor
_SAMPLE = 0.1  # s between the position samples the speeds are measured from


def corridor_speed(model: str, density: float, *, bidirectional: bool = False, length: float = 20.0,
                   width: float = 4.0, seconds: float = 20.0, dt: float = 0.01, desired_speed: float = 1.34,
                   radius: float = 0.2, seed: int = 0) -> tuple[float, int]:
    """Mean speed along the walking direction, m/s, over the second half of ``seconds``, of JuPedSim's
    ``model`` at ``density`` P/m², started from the jittered lattice of `sfm.verification.corridor_speed`,
    and how many wraps waited (a body on the entry: the wrapped agent walks on past the end and tries
    again 0.1 s later).
    Agents have our bodies' radius (0.2 m) and Weidmann's free speed; everything else is the model's
    default."""
    from sfm.verification import corridor_lattice

    jps = import_peer("jupedsim")
    pos, heading = corridor_lattice(density, length, width, seed, bidirectional)
    n = len(pos)

    sim = jps.Simulation(model=getattr(jps, model)(),
                         geometry=shapely.box(-_MARGIN, 0.0, length + _MARGIN, width), dt=dt)
    stage = sim.add_direct_steering_stage()
    journey = sim.add_journey(jps.JourneyDescription([stage]))
    parameters = getattr(jps, model + "AgentParameters")

    def add(k: int, xy, velocity) -> int:
        extra = {"velocity": tuple(velocity)} if model == "SocialForceModel" else {}
        if model == "SocialForceModel":
            extra["orientation"] = (float(heading[k]), 0.0)
        agent_id = sim.add_agent(parameters(position=tuple(xy), journey_id=journey, stage_id=stage,
                                            desired_speed=desired_speed, radius=radius, **extra))
        sim.agent(agent_id).target = _target(xy, heading[k], length)
        return agent_id

    ids = [add(k, p, (0.0, 0.0)) for k, p in enumerate(pos.tolist())]
    row_of = {agent_id: k for k, agent_id in enumerate(ids)}
    per_sample = int(round(_SAMPLE / dt))
    samples = int(round(seconds / _SAMPLE))
    last = pos.copy()
    speeds = []
    refused = [0]  # wraps the entry occupied, retried at the next sample
    for s in range(samples):
        for _ in range(per_sample):
            sim.iterate()
        now = np.empty((n, 2))
        for agent in sim.agents():
            k = row_of[agent.id]
            if ids[k] == agent.id:  # not an agent already wrapped and waiting for its removal
                now[k] = agent.position
        step = now - last
        step[:, 0] -= np.round(step[:, 0] / length) * length  # a wrap is a period, never a walk
        if s * _SAMPLE >= seconds / 2:
            speeds.append(float(np.mean(step[:, 0] * heading)) / _SAMPLE)
        last = now
        # Wrap the agents past an end (the old one goes at the next iteration, beyond the end, where nobody
        # follows it closely); steer everybody on along its own direction.
        velocity = step / _SAMPLE
        for k in range(n):
            if now[k, 0] >= length or now[k, 0] < 0.0:
                xy = (now[k, 0] - math.floor(now[k, 0] / length) * length, now[k, 1])
                # Somebody on the entry: next time. JuPedSim refuses a centre closer than one radius, and a
                # body overlap its social force model accepts blows it up (300 m/s² at 0.2 m).
                gap = np.hypot(now[:, 0] - xy[0], now[:, 1] - xy[1])
                gap[k] = math.inf
                if gap.min() < 2.0 * radius:
                    refused[0] += 1
                    continue
                try:
                    new_id = add(k, xy, velocity[k])
                except RuntimeError:  # a constraint of the model's own (it names the agent too close)
                    refused[0] += 1
                    continue
                now[k] = xy  # where the next wrapped agent of this sample must not land either
                sim.mark_agent_for_removal(ids[k])
                ids[k] = new_id
                row_of[new_id] = k
                last[k] = xy
            else:
                sim.agent(ids[k]).target = _target(now[k], heading[k], length)
    return float(np.mean(speeds)), refused[0]


def _target(xy, heading: float, length: float) -> tuple[float, float]:
    """A direct-steering target 2 m ahead along the agent's direction, inside the walkable area."""
    x = min(max(float(xy[0]) + 2.0 * heading, -_MARGIN + 0.5), length + _MARGIN - 0.5)
    return (x, float(xy[1]))
