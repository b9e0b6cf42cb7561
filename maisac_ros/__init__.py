"""maisac_ros: privacy-aware full-duplex monostatic ISAC with movable antennas.

The core (everything importable without ROS) is plain numpy/scipy: `config`, `geometry`,
`channels`, `signals`, `ddmap`, `metrics`, `detectors`, `evaluation`, `design`, `optimizer`.
ROS 2 nodes live in `maisac_ros.nodes` and are thin adapters over the core.
"""

__version__ = '0.1.0'
