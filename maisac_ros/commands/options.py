"""Global options of the `maisac` command line: --config and --set."""

from __future__ import annotations

import argparse

import yaml

from maisac_ros.config import Config, load_config
from maisac_ros.errors import MaisacInputError


def parse_overrides(pairs: list[str]) -> dict:
    """`--set scenario.p_sen=0.3` pairs -> {'scenario.p_sen': 0.3} (values parsed as YAML)."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition('=')
        if not sep or not key:
            raise MaisacInputError('--set', 'KEY=VALUE with a dotted config key', pair)
        out[key.strip()] = yaml.safe_load(value)
    return out


def config_from_args(args: argparse.Namespace) -> Config:
    return load_config(args.config, parse_overrides(args.set or []))
