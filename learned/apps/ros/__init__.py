"""``sofgan ros``: SoFGAN as a ROS 1 node (docs/ros.md).

* `messages`: the ``people_msgs`` classes, generated with genpy from the shipped definitions (``msg/``);
* `convert`: ROS messages to the predictor's inputs and its predictions to ROS messages (no rospy needed);
* `node`: the rospy node around `learned.OnlinePredictor`.
"""

DEBIAN_PACKAGES = ("ros-core", "python3-rospy", "python3-roslaunch", "python3-rosbag", "python3-rostopic",
                   "python3-geometry-msgs", "python3-nav-msgs", "python3-visualization-msgs", "python3-std-msgs",
                   "python3-genpy")
"""What the node and its tests need from Debian 12 (docs/ros.md, ``.ci/run``, ``sofgan ros --help``)."""
