"""YAML as a user means it: ``1e-3`` is a number.

PyYAML implements YAML 1.1, whose float pattern needs a dot and a signed exponent, so ``1e-3``,
``1E6`` and ``1.0e3`` load as *strings* there (YAML 1.2, JSON and Python read them as numbers).
Every YAML the project reads from a user - config files, ``--set`` / ``-p`` / ``--param`` values,
ROS params files, the nodes' ``config_overrides`` - goes through `load_yaml`, which adds the
YAML 1.2 forms of a float to PyYAML's safe loader. Nothing else changes: ``1`` stays an int,
``yes`` a bool (YAML 1.1), a quoted ``'1e-3'`` a string.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

__all__ = ['YamlLoader', 'dump_ros_params', 'load_yaml']


class YamlLoader(yaml.SafeLoader):
    """`yaml.SafeLoader` that also resolves ``1e-3``, ``1E6``, ``1.5e3``, ``-.5e-2`` as floats."""


#: A float with an exponent whose sign is optional and whose mantissa needs no dot (the forms
#: YAML 1.1 leaves out); the forms with a dot and a signed exponent already resolve as floats.
_FLOAT_WITH_EXPONENT = re.compile(r'^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$')

YamlLoader.add_implicit_resolver('tag:yaml.org,2002:float', _FLOAT_WITH_EXPONENT, list('-+0123456789.'))


def load_yaml(text: str) -> Any:
    """Parse YAML text with `YamlLoader` (raises `yaml.YAMLError` as `yaml.safe_load` does)."""
    return yaml.load(text, Loader=YamlLoader)  # YamlLoader is a SafeLoader: no arbitrary objects


class _NoAliasDumper(yaml.SafeDumper):
    """`yaml.SafeDumper` that writes a value met twice in full, not as ``&id001`` / ``*id001``."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def dump_ros_params(params: dict) -> str:
    """A ROS 2 params file's text: keys in their order and no YAML aliases, which rcl's parser
    refuses ("Will not support aliasing"): one list given to two nodes is written twice."""
    return yaml.dump(params, Dumper=_NoAliasDumper, sort_keys=False)
