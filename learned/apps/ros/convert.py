"""ROS messages to the predictor's inputs, and its predictions to plain arrays for ROS messages.

Only attribute access on the messages: no rospy import, so these functions are tested without ROS.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

import sfm
from sfm.maps import mask_to_polygons, ros_transform

OCCUPIED = 65  # map_server's occupied_thresh 0.65, in the OccupancyGrid's 0-100 scale


def people_frame(msg: Any) -> tuple[float, dict[str, tuple[float, float]], list[str]]:
    """``(time, {track id: (x, y)}, problems)`` of a ``people_msgs/People``; a person without a name (its
    track id), with a non-finite position or listed twice is left out and named in ``problems``."""
    detections: dict[str, tuple[float, float]] = {}
    problems: list[str] = []
    for person in msg.people:
        x, y = float(person.position.x), float(person.position.y)
        if not person.name:
            problems.append("a person without a name (the track id)")
        elif not (math.isfinite(x) and math.isfinite(y)):
            problems.append(f"person {person.name!r}: position ({x}, {y}) is not finite")
        elif person.name in detections:
            problems.append(f"person {person.name!r} appears twice")
        else:
            detections[person.name] = (x, y)
    return msg.header.stamp.to_sec(), detections, problems


def yaw_of(q: Any) -> float:
    """The heading of a quaternion (rotation about z)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def grid_obstacles(msg: Any, occupied: int = OCCUPIED) -> sfm.Obstacles | None:
    """The occupied cells (value >= ``occupied``) of a ``nav_msgs/OccupancyGrid`` as engine obstacles
    (None: nothing occupied). Unknown cells (-1) are free, as map_server's default ``unknown`` handling."""
    info = msg.info
    grid = np.asarray(msg.data, dtype=np.int16).reshape(info.height, info.width)
    # The grid's row 0 is at the origin (the bottom); an image's row 0, which ros_transform expects, is the top.
    mask = np.flipud(grid >= occupied)
    origin = (info.origin.position.x, info.origin.position.y, yaw_of(info.origin.orientation))
    polygons = mask_to_polygons(mask, ros_transform(info.resolution, origin, info.height))
    return sfm.Obstacles.from_geometries(polygons) if polygons else None


def future_poses(samples: np.ndarray, last_positions: np.ndarray) -> np.ndarray:
    """``[N, k, L, 3]`` (x, y, heading) of ``samples [k, N, L, 2]``: the heading of each step is the direction
    from the previous position (the first step's from the last observed one)."""
    s = np.transpose(samples, (1, 0, 2, 3))  # [N, k, L, 2]
    start = np.broadcast_to(last_positions[:, None, None, :], (s.shape[0], s.shape[1], 1, 2))
    d = np.diff(np.concatenate([start, s], axis=2), axis=2)
    return np.concatenate([s, np.arctan2(d[..., 1], d[..., 0])[..., None]], axis=-1)
