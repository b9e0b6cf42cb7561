"""ROS 2 nodes of the emulator, one small class per module, each with ``main(argv=None)``.

The graph (which node publishes and subscribes what, each topic's type and QoS) is described
once, in `maisac_ros.graph.description`; a node asks its base class (`maisac_ros.ros.node`) for
``self.publisher(topic)`` / ``self.subscription(topic, callback)`` and gets both from there.

Importing this package applies the project's ROS environment (``ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST``, project log dir, Fast DDS profile; user values win) before any node module
imports rclpy.
"""

from maisac_ros.graph.environment import apply_ros_environment

apply_ros_environment()
