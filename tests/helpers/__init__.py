"""What several test modules share: the tiers (`tiers`) and the package's layers (`layers`),
builders of inputs (`synthetic_run`, `designs`, `messages`, `progress`, `plugins`,
`rosbag2_folders`), straightforward reference implementations (`paper_loops`, `feasible`), the
stored values before the channel-model refactor (`regression_values`), and readers of outputs
(`rrd`, `stats`). A test module imports these, never another test module."""
