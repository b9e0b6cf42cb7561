"""`maisac` command line: one sub-command per task, each a thin layer over the core.

Sub-commands live in `maisac_ros.commands.*`; each module has `register(subparsers)` that adds
its parsers and sets `func(args) -> int`. Bad input prints one line and exits with status 2:
an argument that fails its type (`maisac_ros.commands.options`) while the command line is
parsed, before anything runs, or a MaisacInputError raised by the command. A command that
starts rclpy processes (``set_defaults(starts_ros=True)``) checks ROS_DOMAIN_ID first
(`maisac_ros.graph.environment.check_domain_id`).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from maisac_ros.commands.options import CommandLineParser, config_override, existing_file
from maisac_ros.errors import MaisacInputError

COMMAND_MODULES = (
    'maisac_ros.commands.design',
    'maisac_ros.commands.optimize',
    'maisac_ros.commands.bags',
    'maisac_ros.commands.emulator',
    'maisac_ros.commands.sweep',
    'maisac_ros.commands.inspection',
)


def build_parser() -> argparse.ArgumentParser:
    parser = CommandLineParser(prog='maisac', description=__doc__.splitlines()[0])
    parser.add_argument(
        '--config', metavar='FILE', type=existing_file, help='scenario YAML (default: config/paper.yaml)'
    )
    parser.add_argument(
        '--set',
        action='append',
        type=config_override,
        metavar='KEY=VALUE',
        help='override a config value, e.g. --set scenario.p_sen=0.3 (repeatable; YAML values, 1e-3 is a number)',
    )
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns its exit status (2 for bad input, with one line on stderr)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:  # a usage error (one line, status 2) or --help (status 0)
        return done.code if isinstance(done.code, int) else int(done.code is not None) * 2
    command = ' '.join(filter(None, (args.command, getattr(args, 'verb', None))))
    try:
        if getattr(args, 'starts_ros', False):  # launch, demo, replay, topic: before any rclpy process
            from maisac_ros.graph.environment import check_domain_id

            check_domain_id()
        return int(args.func(args) or 0)
    except MaisacInputError as err:
        print(f'maisac {command}: error: {err}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'maisac {command}: interrupted', file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of stdout went away (`maisac bag info B | head`): no traceback; stdout goes to
        # devnull so that the interpreter's final flush does not raise again (Python's signal docs)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == '__main__':
    sys.exit(main())
