"""`ros2 launch maisac_ros emulator.launch.py` — the emulator graph on a full ROS 2 install.

The same graph as `maisac launch` (maisac_ros/ros/launcher.py): optimizer, bs_tx, channel, one
eve_<detector> node per detector, bs_sensing, ue_rx and (optionally) the monitor, configured from
config/emulator.yaml (or ``params_file:=...``). The run ends when bs_tx (and the monitor) finish
after ``n_cpis`` CPIs, on Ctrl-C, or — with a message naming it — when any node exits non-zero.

Arguments: params_file, n_cpis, timing (lockstep|free), detectors (comma-separated), monitor
(true|false). ``maisac_launch.cpu_affinity`` pins the nodes as `maisac launch` does (``taskset``
prefixes; `maisac_ros.ros.launcher.plan_cpu_affinity`). Discovery stays on loopback
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) unless the environment already says otherwise.
"""

from __future__ import annotations

import os

import yaml
from ament_index_python.packages import get_package_share_directory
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

from launch import LaunchDescription
from maisac_ros.ros.launcher import ProcessSpec, plan_cpu_affinity

PACKAGE = 'maisac_ros'
ROS_PARAMS = 'ros__parameters'


def _section(data: dict, name: str) -> dict:
    return dict((data.get(name) or {}).get(ROS_PARAMS) or {})


def _nodes(context, *args, **kwargs):
    params_file = LaunchConfiguration('params_file').perform(context)
    with open(params_file) as fh:
        data = yaml.safe_load(fh) or {}
    launch_cfg = _section(data, 'maisac_launch')
    text = LaunchConfiguration('detectors').perform(context).strip()
    detectors = (
        [d.strip() for d in text.split(',') if d.strip()] if text else list(launch_cfg.get('detectors', ['paper']))
    )
    monitor_arg = LaunchConfiguration('monitor').perform(context).strip().lower()
    with_monitor = bool(launch_cfg.get('monitor', True)) if not monitor_arg else monitor_arg in ('1', 'true', 'yes')
    n_text = LaunchConfiguration('n_cpis').perform(context).strip()
    timing = LaunchConfiguration('timing').perform(context).strip()
    common = {'timing': timing} if timing else {}

    eves = [f'eve_{d}' for d in detectors]
    consumers = ['channel', *eves, 'bs_sensing', 'ue_rx']
    ready = consumers + (['monitor'] if with_monitor else [])
    bs_tx = {'consumers': consumers, 'ready_nodes': ready}
    mon = {'detectors': detectors}
    if n_text:
        bs_tx['n_cpis'] = mon['n_cpis'] = int(n_text)

    modules = {
        'optimizer': 'optimizer',
        'bs_tx': 'bs_tx',
        'channel': 'channel',
        **{e: 'eve_detector' for e in eves},
        'bs_sensing': 'bs_sensing',
        'ue_rx': 'ue_rx',
        **({'monitor': 'monitor'} if with_monitor else {}),
    }
    mode = timing or _section(data, '/**').get('timing', 'lockstep')
    cpus = plan_cpu_affinity(
        [ProcessSpec(n, m) for n, m in modules.items()], launch_cfg.get('cpu_affinity', 'auto'), mode
    )

    def node(executable: str, name: str, extra: dict | None = None) -> Node:
        pin = cpus.get(name)
        return Node(
            package=PACKAGE,
            executable=executable,
            name=name,
            output='screen',
            emulate_tty=True,
            parameters=[params_file, {**common, **(extra or {})}],
            prefix=f'taskset -c {",".join(map(str, pin))}' if pin else None,
            sigterm_timeout='3',
            sigkill_timeout='1',
        )

    nodes = [node('optimizer', 'optimizer'), node('bs_tx', 'bs_tx', bs_tx), node('channel', 'channel')]
    eve_params = _section(data, 'eve_detector')
    nodes += [node('eve_detector', n, {**eve_params, 'detector': d}) for n, d in zip(eves, detectors, strict=True)]
    nodes += [node('bs_sensing', 'bs_sensing'), node('ue_rx', 'ue_rx')]
    if with_monitor:
        nodes.append(node('monitor', 'monitor', mon))

    finishers = {'bs_tx'} | ({'monitor'} if with_monitor else set())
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
        RegisterEventHandler(OnProcessExit(target_action=n, on_exit=on_exit(nm)))
        # the monitor's name is last: without it zip stops one short
        for n, nm in zip(
            nodes, ['optimizer', 'bs_tx', 'channel', *eves, 'bs_sensing', 'ue_rx', 'monitor'], strict=False
        )
    ]
    return [*nodes, *handlers]


def _ros_environment() -> list:
    """The project's ROS defaults (rosenv) for variables the user has not set."""
    try:
        from maisac_ros.ros.environment import ros_defaults

        defaults = ros_defaults()
    except ImportError:
        defaults = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    return [SetEnvironmentVariable(k, v) for k, v in defaults.items() if k not in os.environ]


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
                'detectors', default_value='', description="comma-separated Eve detectors ('' = the params file)"
            ),
            DeclareLaunchArgument('monitor', default_value='', description="true | false ('' = the params file)"),
            OpaqueFunction(function=_nodes),
        ]
    )
