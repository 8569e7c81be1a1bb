"""Two scripted robots to hold a learned policy against; each maps a holonomic box observation to an action.

* `social_force`: the engine's robot (SPEC 2.3-2.4): goal force toward its goal at the preferred speed plus
  the robot <- person forces of the humans it observes, integrated over one step (``v + F dt``, capped at the
  preferred speed). It sees what the observation holds: positions and velocities, no goals (a human's goal
  is taken one step ahead along its velocity, which only the Zanlungo force's heading reads).
* `cautious`: straight to the goal at the preferred speed, and standing still while anyone's centre is
  within ``stop_distance`` (1 m) of the robot's.

Both read ``obs["robot"]`` and ``obs["humans"]``/``obs["humans_mask"]`` as `learned.envs.episodes` lays
them out, for one robot (``[8]``, ``[K, 7]``) or a batch (``[B, 8]``, ``[B, K, 7]``), and return box actions
in ``[-1, 1]²`` (``[2]`` or ``[B, 2]``).
"""
from __future__ import annotations

import numpy as np

import sfm


def _batched(obs: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    robot = np.asarray(obs["robot"], dtype=np.float64)
    single = robot.ndim == 1
    humans = np.asarray(obs["humans"], dtype=np.float64)
    mask = np.asarray(obs["humans_mask"]) > 0.5
    if single:
        robot, humans, mask = robot[None], humans[None], mask[None]
    return robot, humans, mask, single


def cautious(obs: dict, stop_distance: float = 1.0) -> np.ndarray:
    """Straight to the goal at full speed; stop while anyone is within ``stop_distance`` m (centres)."""
    robot, humans, mask, single = _batched(obs)
    goal = robot[:, :2]
    direction = goal / np.maximum(np.hypot(goal[:, 0], goal[:, 1]), 1e-9)[:, None]
    near = (mask & (np.hypot(humans[..., 0], humans[..., 1]) < stop_distance)).any(1)
    action = np.where(near[:, None], 0.0, direction)
    return action[0] if single else action


def social_force(obs: dict, dt: float = 0.25, params: sfm.Params | None = None) -> np.ndarray:
    """The engine's robot: ``v + dt (goal force + robot <- person forces)``, as a box action."""
    params = sfm.Params() if params is None else params
    robot, humans, mask, single = _batched(obs)
    B, K = mask.shape
    v_pref = robot[:, 7]
    positions = np.concatenate([np.zeros((B, 1, 2)), humans[..., :2]], 1)
    velocities = np.concatenate([robot[:, None, 2:4], humans[..., 2:4] + robot[:, None, 2:4]], 1)
    goals = np.concatenate([robot[:, None, :2], humans[..., :2] + velocities[:, 1:] * dt], 1)
    keep = np.concatenate([np.ones((B, 1), bool), mask], 1)
    worlds = np.repeat(np.arange(B), K + 1).reshape(B, K + 1)
    kinds = np.zeros((B, K + 1), np.int64)
    kinds[:, 0] = sfm.ROBOT
    speed = np.concatenate([v_pref[:, None], np.full((B, K), params.desired_speed)], 1)
    forces = sfm.compute_forces(positions[keep], velocities[keep], goals[keep], kinds=kinds[keep],
                                desired_speed=speed[keep], params=params, worlds=worlds[keep])
    first = np.concatenate([[0], np.cumsum(keep.sum(1))[:-1]])  # each robot's row
    v = robot[:, 2:4] + dt * forces.total[first]
    speed_now = np.hypot(v[:, 0], v[:, 1])
    v *= np.minimum(1.0, v_pref / np.maximum(speed_now, 1e-9))[:, None]
    action = v / v_pref[:, None]
    return action[0] if single else action
