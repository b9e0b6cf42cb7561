"""ROS 2 side of maisac_ros: QoS profiles (`qos`) and message <-> numpy conversion (`convert`).

Importing these modules needs rclpy and the built ``maisac_msgs`` package; the numerical core
never imports them.
"""
