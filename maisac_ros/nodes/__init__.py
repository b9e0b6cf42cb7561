"""ROS 2 nodes of the emulator, one small class per module, each with ``main(argv=None)``.

Graph (topics in `maisac_ros.ros.topics`, QoS in `maisac_ros.ros.qos`)::

    optimizer --design--> bs_tx --pulse/ma_state/probing_reference--> channel
    channel --obs/bs--> bs_sensing,  --obs/eve--> eve_detector(s),  --obs/ue--> ue_rx (+ pulse)
    every consumer --cpi_status--> bs_tx (lockstep), monitor

Importing this package applies the project's ROS environment (``ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST``, project log dir, Fast DDS profile; user values win) before any node module
imports rclpy.
"""
from ..rosenv import apply_ros_environment

apply_ros_environment()

#: The emulator graph's nodes: console script name -> module under maisac_ros.nodes
#: (setup.py's NODES installs these, plus recorder, player, rerun_viz).
GRAPH_NODES = {
    'bs_tx': 'bs_tx',
    'channel': 'channel',
    'eve_detector': 'eve_detector',
    'bs_sensing': 'bs_sensing',
    'ue_rx': 'ue_rx',
    'optimizer': 'optimizer_node',
    'monitor': 'monitor',
}
