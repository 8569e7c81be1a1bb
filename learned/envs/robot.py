"""The robot's kinematics and actions, CrowdNav's (Chen et al. 2019, ``crowd_nav/policy`` and ``utils/robot``).

* ``"holonomic"``: the action is a velocity. Box actions ``[-1, 1]²`` scale to ``v_pref`` (and are clipped to
  that speed); the 81 discrete ones are CrowdNav's: stop, then 16 directions × 5 speeds spaced exponentially
  up to ``v_pref`` (index ``1 + 5 · direction + speed``).
* ``"unicycle"``: the action is a speed and a turn; the robot turns first, then moves along its new heading
  (CrowdNav's ``ActionRot``). Box actions: ``a[0] ∈ [-1, 1]`` → speed ``(a[0] + 1) / 2 · v_pref``, ``a[1]`` →
  turn ``a[1] · π/4`` in the step; discrete: stop, then 16 turns evenly in ``[-π/4, π/4]`` × the 5 speeds
  (CrowdNav's ``CADRL.build_action_space`` for a non-holonomic robot).
"""
from __future__ import annotations

import math
from typing import Final, Literal

import numpy as np

Kinematics = Literal["holonomic", "unicycle"]
ActionKind = Literal["box", "discrete"]
KINEMATICS: Final = ("holonomic", "unicycle")
ACTION_KINDS: Final = ("box", "discrete")
SPEEDS: Final = 5
DIRECTIONS: Final = 16
MAX_TURN: Final = math.pi / 4  # rad per step, CrowdNav's non-holonomic rotations (cadrl.py)


def speed_samples(v_pref: float) -> np.ndarray:
    """CrowdNav's 5 speeds: ``(e^((i + 1) / 5) - 1) / (e - 1) · v_pref``."""
    return (np.exp(np.arange(1, SPEEDS + 1) / SPEEDS) - 1.0) / (math.e - 1.0) * v_pref


def discrete_table(kinematics: Kinematics, v_pref: float) -> np.ndarray:
    """``[81, 2]``: (vx, vy) of each holonomic action, or (speed, turn) of each unicycle one."""
    speeds = speed_samples(v_pref)
    if kinematics == "holonomic":
        angles = np.linspace(0.0, 2 * math.pi, DIRECTIONS, endpoint=False)
        moves = np.stack([np.cos(angles)[:, None] * speeds, np.sin(angles)[:, None] * speeds], -1)
    else:
        turns = np.linspace(-MAX_TURN, MAX_TURN, DIRECTIONS)
        moves = np.stack([np.broadcast_to(speeds, (DIRECTIONS, SPEEDS)),
                          np.broadcast_to(turns[:, None], (DIRECTIONS, SPEEDS))], -1)
    return np.concatenate([np.zeros((1, 2)), moves.reshape(-1, 2)])


def velocities(kinematics: Kinematics, kind: ActionKind, actions: np.ndarray, heading: np.ndarray,
               v_pref: float) -> tuple[np.ndarray, np.ndarray]:
    """The velocities ``[..., 2]`` (m/s) and new headings ``[...]`` (rad) of checked actions (``[..., 2]``
    floats for box actions, ``[...]`` ints for discrete ones) of robots heading ``heading``."""
    if kind == "discrete":
        actions = discrete_table(kinematics, v_pref)[actions]
    if kinematics == "holonomic":
        v = actions * v_pref if kind == "box" else actions
        speed = np.hypot(v[..., 0], v[..., 1])
        over = speed > v_pref
        if np.logical_or.reduce(over, axis=None):  # .any() without its Python wrapper: arrays of one robot
            v = np.where(over[..., None], v * (v_pref / np.maximum(speed, 1e-12))[..., None], v)
            speed = np.hypot(v[..., 0], v[..., 1])
        new_heading = np.where(speed > 1e-9, np.arctan2(v[..., 1], v[..., 0]), heading)
        return v, new_heading
    if kind == "box":
        speed = (np.clip(actions[..., 0], -1.0, 1.0) + 1.0) / 2.0 * v_pref
        turn = np.clip(actions[..., 1], -1.0, 1.0) * MAX_TURN
    else:
        speed, turn = actions[..., 0], actions[..., 1]
    new_heading = heading + turn
    return np.stack([speed * np.cos(new_heading), speed * np.sin(new_heading)], -1), new_heading
