"""`maisac` command line: one sub-command per task, each a thin layer over the core.

Sub-commands live in `maisac_ros.commands.*`; each module has `register(subparsers)` that adds
its parsers and sets `func(args) -> int`. Bad input (MaisacInputError) prints one line and
exits with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from maisac_ros.errors import MaisacInputError

COMMAND_MODULES = (
    'maisac_ros.commands.design',
    'maisac_ros.commands.optimize',
    'maisac_ros.commands.bags',
    'maisac_ros.commands.emulator',
    'maisac_ros.commands.sweep',
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='maisac', description=__doc__.splitlines()[0])
    parser.add_argument('--config', metavar='FILE', help='scenario YAML (default: config/paper.yaml)')
    parser.add_argument(
        '--set',
        action='append',
        metavar='KEY=VALUE',
        help='override a config value, e.g. --set scenario.p_sen=0.3 (repeatable)',
    )
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except MaisacInputError as err:
        print(f'maisac {args.command}: error: {err}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'maisac {args.command}: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
