"""ROS 2 plumbing of the emulator: the graph's description (`graph`, `topics`), QoS (`qos`), the CDR
codec (`codec`), message <-> array conversion (`convert`), the base nodes and their entry point
(`node`, `params`, `map_node`, `cpi_assembly`), the process environment and the launcher.

`qos`, `convert`, `node`, `params` and `map_node` import rclpy and the built ``maisac_msgs``;
`graph`, `topics`, `codec`, `cpi_assembly`, `environment` and `launcher` do not.
"""
