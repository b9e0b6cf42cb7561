"""`ros2 launch maisac_ros emulator.launch.py` — the emulator graph on a full ROS 2 install.

The same graph as `maisac launch`: the processes and parameters of
`maisac_ros.graph.build.build_graph` (optimizer, bs_tx, channel, one eve_<detector> node per
detector, bs_sensing, ue_rx and, optionally, the monitor; described in
maisac_ros/graph/description.py), configured from config/emulator.yaml (or
``params_file:=...``). The run ends when bs_tx (and the monitor) finish after ``n_cpis`` CPIs, on
Ctrl-C, or — with a message naming it — when any node exits non-zero.

Arguments: params_file, n_cpis, timing (lockstep|free), transport (pulse|cpi), detectors (comma-separated), monitor
(true|false), viz (true|false), foxglove (a port: serve the topics to Foxglove, as
``maisac launch --foxglove PORT``; '' = no bridge). ``maisac_launch.cpu_affinity`` pins the nodes
as `maisac launch` does (``taskset`` prefixes; `maisac_ros.graph.build.plan_cpu_affinity`). Discovery stays on loopback
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless the environment already says otherwise.
"""

from __future__ import annotations

import os
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
    SetEnvironmentVariable,
    Shutdown,
)
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from maisac_ros.graph.build import ROS_PARAMS, GraphOptions, build_graph
from maisac_ros.graph.environment import ros_defaults

PACKAGE = 'maisac_ros'


def _nodes(context, *args, **kwargs):
    """The processes `maisac launch` would start (`build_graph`), as launch_ros Nodes."""
    text = LaunchConfiguration('detectors').perform(context).strip()
    monitor_arg = LaunchConfiguration('monitor').perform(context).strip().lower()
    viz_arg = LaunchConfiguration('viz').perform(context).strip().lower()
    n_text = LaunchConfiguration('n_cpis').perform(context).strip()
    timing = LaunchConfiguration('timing').perform(context).strip()
    transport = LaunchConfiguration('transport').perform(context).strip()
    foxglove = LaunchConfiguration('foxglove').perform(context).strip()
    if foxglove:  # checked before anything starts, in one line, as by maisac launch --foxglove
        from maisac_ros.errors import MaisacInputError
        from maisac_ros.viz.foxglove import check_port_free

        if not (foxglove.isdigit() and 1 <= int(foxglove) <= 65535):
            raise MaisacInputError('foxglove', 'a TCP port 1..65535', foxglove)
        check_port_free(int(foxglove), field='foxglove')
    options = GraphOptions(
        params_file=Path(LaunchConfiguration('params_file').perform(context)),
        n_cpis=int(n_text) if n_text else None,
        timing=timing or None,
        transport=transport or None,
        detectors=[d.strip() for d in text.split(',') if d.strip()] if text else None,
        monitor=monitor_arg in ('1', 'true', 'yes') if monitor_arg else None,
        viz=viz_arg in ('1', 'true', 'yes') if viz_arg else None,
        foxglove=int(foxglove) if foxglove else None,
    )
    specs, params = build_graph(options)
    common = params['/**'][ROS_PARAMS]
    nodes = [
        Node(
            package=PACKAGE,
            executable=spec.module,
            name=spec.name,
            output='screen',
            emulate_tty=True,
            parameters=[{**common, **params[spec.name][ROS_PARAMS]}],
            prefix=f'taskset -c {",".join(map(str, spec.cpus))}' if spec.cpus else None,
            sigterm_timeout='3',
            sigkill_timeout='1',
        )
        for spec in specs
    ]
    finishers = {spec.name for spec in specs if spec.completes}
    finished: set[str] = set()

    def on_exit(name: str):
        def handler(event, ctx):
            code = event.returncode
            if code != 0:
                return [
                    LogInfo(msg=f'maisac: node {name!r} exited with status {code}; stopping the run'),
                    Shutdown(reason=f'{name} exited with status {code}'),
                ]
            if name in finishers:
                finished.add(name)
                if finished >= finishers:
                    return [LogInfo(msg='maisac: run complete'), Shutdown(reason='run complete')]
                return None
            return [
                LogInfo(msg=f'maisac: node {name!r} exited before the run was complete; stopping'),
                Shutdown(reason=f'{name} exited early'),
            ]

        return handler

    handlers = [
        RegisterEventHandler(OnProcessExit(target_action=node, on_exit=on_exit(spec.name)))
        for node, spec in zip(nodes, specs, strict=True)
    ]
    return [*nodes, *handlers]


def _ros_environment() -> list:
    """The project's ROS defaults (LOCALHOST discovery, ...) for variables the user has not set."""
    return [SetEnvironmentVariable(k, v) for k, v in ros_defaults().items() if k not in os.environ]


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory(PACKAGE)
    return LaunchDescription(
        [
            *_ros_environment(),
            DeclareLaunchArgument(
                'params_file',
                default_value=os.path.join(share, 'config', 'emulator.yaml'),
                description='ROS 2 params YAML of the graph',
            ),
            DeclareLaunchArgument('n_cpis', default_value='', description="CPIs to run ('' = the params file)"),
            DeclareLaunchArgument('timing', default_value='', description="lockstep | free ('' = the params file)"),
            DeclareLaunchArgument(
                'transport', default_value='', description="pulse | cpi: a message per pulse or per CPI ('' = the file)"
            ),
            DeclareLaunchArgument(
                'detectors', default_value='', description="comma-separated Eve detectors ('' = the params file)"
            ),
            DeclareLaunchArgument('monitor', default_value='', description="true | false ('' = the params file)"),
            DeclareLaunchArgument(
                'viz',
                default_value='',
                description="true | false: the viz node's standard topics ('' = the params file)",
            ),
            DeclareLaunchArgument(
                'foxglove', default_value='', description="a TCP port: serve the topics to Foxglove ('' = none)"
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
