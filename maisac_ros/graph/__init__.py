"""The ROS 2 graph without rclpy: what it is, how it is built and how it is run.

* what it is - `topics` (names), `description` (the one table of topics, with their type and the
  QoS of each side, and of nodes, with what each publishes, subscribes and plays), `qos` (the
  QoS profiles as data), `params` (every node's declared parameters as data, `Param`);
* how it is built - `build` (the processes of a run and their parameters, wired from the table:
  who waits for whom, `endpoints`: the ready handshake's expected endpoints);
* how it is run - `environment` (the ROS environment of every process), `supervisor` (start,
  watch, stop the processes), `watch` (the progress line and the stall watch), `cpi_assembly`
  (how a consumer assembles a CPI from per-pulse messages and accounts for losses).

`maisac launch`, `maisac topic`, `maisac bag`, the launch file and the tests read these; the
rclpy side (`maisac_ros.ros`, `maisac_ros.nodes`) builds rclpy's objects from them.
"""
