"""ROS 2 nodes of the emulator, one small class per module, each with ``main(argv=None)``.

The graph (which node publishes and subscribes what) is described once, in
`maisac_ros.ros.graph`; topic names are in `maisac_ros.ros.topics`, QoS in `maisac_ros.ros.qos`.

Importing this package applies the project's ROS environment (``ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST``, project log dir, Fast DDS profile; user values win) before any node module
imports rclpy.
"""

from maisac_ros.ros.environment import apply_ros_environment

apply_ros_environment()
