"""ROS 2 nodes of the emulator (thin adapters over the core)."""
