"""Files: design `.npz` (docs/model.md §8) and MCAP bags (writer, reader, recovery, the recorder's
ledger), without rclpy."""
