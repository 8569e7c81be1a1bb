"""``sofgan ros``: SoFGAN as a ROS 1 node (docs/ros.md).

* `messages`: the ``people_msgs`` classes, generated with genpy from the shipped definitions (``msg/``);
* `convert`: ROS messages to the predictor's inputs and its predictions to ROS messages (no rospy needed);
* `node`: the rospy node around `learned.OnlinePredictor`.
"""
