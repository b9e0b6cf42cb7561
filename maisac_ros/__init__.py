"""maisac_ros: privacy-aware full-duplex monostatic ISAC with movable antennas, and its ROS 2 emulator.

Layers, lowest first (a module imports only from its own layer or lower ones):

* `config`, `errors`, `resources` — the validated scenario, the one error type, shipped files;
* `model` — the physics of the paper's §II-§III: geometry, channels, per-pulse signals, DD maps,
  surrogates, designs;
* `detectors` — DD-map detectors (the paper's rules, CFARs, argmax, plug-ins);
* `simulation` — realisations: one CPI as the graph computes it, Monte-Carlo evaluation;
* `optim` — the stage-wise AO of the paper's §IV and the benchmark schemes;
* `wire` — messages on the wire: the .msg definitions, the layouts compiled from them, the
  nodes' fast path, the checks on a received message, any message of any schema (bags);
* `storage` — files: design `.npz`, MCAP bags (writer, reader, recovery, the recorder's ledger);
* `viz` — static figures and rerun views;
* `studies` — multi-design studies: the paper's figures, the detector league;
* `graph` — the ROS 2 graph without rclpy: its description (topics, QoS, nodes, parameters),
  a run's processes and parameters, the process supervisor and the stall watch;
* `ros` — the rclpy side: base nodes, rclpy's QoS profiles, the typed messages nodes publish;
* `nodes` — one ROS 2 node per module, each a thin adapter over the layers below;
* `commands` — the `maisac` command line.

Everything below `ros` is importable without rclpy (`tests/test_layers.py`).
"""

__version__ = '0.1.0'
