"""What several test modules share: the tiers (`tiers`), builders of inputs (`synthetic_run`,
`designs`, `rosbag2_folders`), straightforward reference implementations (`paper_loops`), and
readers of outputs (`rrd`, `stats`). A test module imports these, never another test module."""
