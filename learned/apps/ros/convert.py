"""ROS messages to the predictor's inputs, and its predictions to plain arrays for ROS messages.

Only attribute access on the messages: no rospy import, so these functions are tested without ROS.
"""
from __future__ import annotations

import bisect
import math
from typing import Any

import numpy as np

import sfm
from learned.protocol.data import DT, GRID_EPS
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
    return stamp_seconds(msg.header.stamp), detections, problems


def stamp_seconds(stamp: Any) -> float:
    """A ROS time (``secs``, ``nsecs``) in seconds, as the predictor takes it (``rospy.Time.to_sec``'s
    arithmetic, without rospy)."""
    return float(stamp.secs) + float(stamp.nsecs) / 1e9


def plan_positions(msg: Any, now: float, steps: int) -> np.ndarray | None:
    """A robot plan (``nav_msgs/Path``) as its positions at the next ``steps`` grid steps after ``now`` (s),
    ``[steps, 2]`` m, or None for an empty path.

    Stamped poses (every stamp set, increasing) are interpolated in time at ``now + 0.4 n`` (before the first
    stamp: the first pose; after the last: the last pose). Unstamped poses (all zero) are the positions 0.4 s
    apart from the first step on, and a path shorter than ``steps`` holds its last pose.
    """
    xy = np.array([[p.pose.position.x, p.pose.position.y] for p in msg.poses], dtype=np.float64).reshape(-1, 2)
    if not len(xy):
        return None
    if not np.all(np.isfinite(xy)):
        raise ValueError("the robot plan holds NaN or inf")
    stamps = np.array([stamp_seconds(p.header.stamp) for p in msg.poses])
    if np.all(stamps == 0.0) or len(xy) == 1:
        idx = np.minimum(np.arange(steps), len(xy) - 1)
        return xy[idx]
    if not np.all(np.diff(stamps) > 0):
        raise ValueError("the robot plan's stamps must all be set and increasing (or all zero)")
    t = now + DT * np.arange(1, steps + 1)
    return np.column_stack([np.interp(t, stamps, xy[:, 0]), np.interp(t, stamps, xy[:, 1])])


GRID_NS = round(DT * 1e9)  # the 0.4 s grid step in integer nanoseconds


class GridStamps:
    """Exact stamps for the predictor's grid times.

    `learned.OnlinePredictor` counts time in float seconds, and a float cannot hold a ROS stamp of 1.7e9 s
    to the nanosecond (1700000000.4 is 1700000000.400000095). The node therefore never turns a float back
    into a stamp: a prediction from grid time τ is stamped with the frame that landed on τ (within the
    predictor's ``learned.protocol.data.GRID_EPS``), exactly as that frame's header had it, and a grid time that no frame landed
    on (a tracker off the 0.4 s grid) with the first frame's stamp plus n · 0.4 s in integer nanoseconds.
    """

    def __init__(self, keep: int = 256) -> None:
        self.keep = keep
        self.t0: float | None = None  # the first frame's time, the predictor's grid origin
        self.t0_ns = 0
        self.times: list[float] = []  # recent frames, ascending: their float times and exact stamps
        self.stamps: list[int] = []

    def add(self, t: float, stamp: Any) -> None:
        """Record a frame the predictor took (``t`` = `stamp_seconds` of ``stamp``)."""
        ns = int(stamp.secs) * 1_000_000_000 + int(stamp.nsecs)
        if self.t0 is None:
            self.t0, self.t0_ns = t, ns
        self.times.append(t)
        self.stamps.append(ns)
        del self.times[:-self.keep], self.stamps[:-self.keep]

    def of(self, tau: float) -> tuple[int, int]:
        """``(secs, nsecs)`` of grid time ``tau`` (a result's ``time``)."""
        if self.t0 is None:
            raise ValueError("no frame recorded yet: a grid time needs the first frame's stamp")
        i = bisect.bisect_left(self.times, tau - GRID_EPS)
        if i < len(self.times) and abs(self.times[i] - tau) <= GRID_EPS:
            ns = self.stamps[i]  # the frame that landed on tau
        else:
            ns = self.t0_ns + round((tau - self.t0) / DT) * GRID_NS
        return divmod(ns, 1_000_000_000)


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
