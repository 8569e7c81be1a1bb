"""``sofgan ros``: SoFGAN as a ROS 1 node (`learned.apps.ros`, docs/ros.md)."""
from __future__ import annotations

import argparse

from learned.apps.ros import DEBIAN_PACKAGES
from learned.cli._common import CommandError

INSTALL = (f"apt-get install -y --no-install-recommends {' '.join(DEBIAN_PACKAGES)}; then run sofgan from a venv "
           "of /usr/bin/python3 made with --system-site-packages (docs/ros.md)")


def add_parser(sub) -> argparse.ArgumentParser:
    ros = sub.add_parser("ros", help="SoFGAN as a ROS 1 node: people_msgs/People in, futures out (docs/ros.md)",
                         description="Subscribes people (people_msgs/People), map (nav_msgs/OccupancyGrid) and odom "
                                     "(nav_msgs/Odometry); publishes ~futures (geometry_msgs/PoseArray), ~people "
                                     "(people_msgs/People), ~markers (visualization_msgs/MarkerArray) and the "
                                     "latched ~ready (std_msgs/Bool). Private parameters: _samples:=20 "
                                     "_sampling:=direct _weights:=zara1 _rate:=0 _frame_id:=map _threads:=2 "
                                     "_seed:=0 _forget_after:=1.0; remap topics as usual (people:=/tracker/people). "
                                     f"Needs ROS 1: {INSTALL}.")
    ros.add_argument("ros_args", nargs=argparse.REMAINDER, help="ROS remappings and _param:=value settings")
    return ros


def run(args: argparse.Namespace) -> int:
    try:
        import genpy  # noqa: F401
        import rospy  # noqa: F401
    except ImportError as exc:
        raise CommandError(f"needs ROS 1's Python packages ({exc}); on Debian 12: {INSTALL}") from None
    from learned.apps.ros.node import run as run_node

    return run_node(["sofgan", *args.ros_args])
