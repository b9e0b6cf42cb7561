"""What `maisac launch` / `demo` check before any node starts (each node would find the same
error only once the whole graph is up, and stop it with exit status 1).

For every process of the run, the parameters it will get (the params file's ``/**`` block and
its own section, after the command line's options) are checked as the node checks them:

* each name is declared by the node (`maisac_ros.graph.params.Param`), each value has the type
  rclpy would accept and is in the declared range or choices (`Param.validate`);
* a node module's own checks beyond single parameters (``check_params(values, config, name)``:
  channel's Eve grid index, an Eve detector's name and parameters) run on the same values;
* path parameters (``Param.path``: design_file, summary_file, output_file, timing_log,
  config_file, ...) are made absolute against the caller's working directory - the nodes run in
  the project root - and checked: an input exists, an output can be written.

`check_graph` raises `MaisacInputError` (one line, exit status 2) on the first problem and
returns the checked values per node.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping, Sequence
from types import SimpleNamespace
from typing import Any

from maisac_ros.commands.options import check_output_file
from maisac_ros.config import Config
from maisac_ros.errors import MaisacInputError, ParameterError
from maisac_ros.graph.build import ROS_PARAMS, ProcessSpec
from maisac_ros.graph.description import node_spec
from maisac_ros.graph.params import EMULATOR_PARAMS, Param
from maisac_ros.paths import absolute_path
from maisac_ros.ros.node import IGNORED_OVERRIDES

__all__ = ['check_graph']


def _declared(spec: ProcessSpec) -> tuple[Any, dict[str, Param], bool]:
    """(module, {name: Param}, is an emulator node) of a process."""
    module_name = spec.module if '.' in spec.module else f'maisac_ros.nodes.{spec.module}'
    module = importlib.import_module(module_name)
    declared = {p.name: p for p in getattr(module, 'PARAMS', ())}
    try:
        emulator = node_spec(module_name.rsplit('.', 1)[-1]).role == 'graph'
    except KeyError:
        emulator = False
    if emulator:
        declared = {**{p.name: p for p in EMULATOR_PARAMS}, **declared}
    return module, declared, emulator


def _path_value(param: Param, value: str, field: str) -> str:
    """A path parameter made absolute (against this process's working directory) and checked."""
    if not value:
        return value
    path = absolute_path(value)
    if param.path == 'in' and not path.is_file():
        raise ParameterError(field, 'an existing file' if not path.is_dir() else 'a file, not a folder', value)
    if param.path == 'out':
        check_output_file(path, field)
    return str(path)


def check_graph(
    specs: Sequence[ProcessSpec],
    params: dict,
    config: Config,
    typed: Mapping[tuple[str, str], str] | None = None,
) -> dict[str, SimpleNamespace]:
    """Check every process's effective parameters; make path parameters absolute in ``params``.

    params : the effective params dict of `maisac_ros.graph.build.build_graph` (changed in place:
             relative paths become absolute, in the section they came from)
    typed : {(node, param): text} of ``-p node.param=text``: a string parameter takes the text as
            typed (``-p eve_paper.detector_params={"pfa": 1e-3}`` is JSON, not a YAML mapping)
    Returns {node name: the values it will run with (declared defaults + given values)}.
    """
    typed = dict(typed or {})
    common = params.get('/**', {}).get(ROS_PARAMS, {})
    checked: dict[str, SimpleNamespace] = {}
    for spec in specs:
        module, declared, emulator = _declared(spec)
        own = params.get(spec.name, {}).get(ROS_PARAMS, {})
        given = set(own) | (set(common) if emulator else set())  # rcl hands '/**' to every node
        # parameters that depend on others' values (an Eve node's detector's: eve_detector.extra_params)
        more: dict[str, Any] = getattr(module, 'extra_params', lambda _: {})({**(common if emulator else {}), **own})
        unknown = sorted(
            k
            for k in given
            if k not in declared and k not in more and k not in IGNORED_OVERRIDES and not k.startswith('qos_overrides.')
        )
        if unknown:
            raise MaisacInputError(
                f'{spec.name}: unknown parameter {", ".join(unknown)}', 'one of: ' + ', '.join([*declared, *more])
            )
        values = {}
        for name, param in declared.items():
            if name in own:
                section, value = own, own[name]
            elif name in common and emulator:
                section, value = common, common[name]
            else:
                values[name] = param.default
                continue
            field = f'{spec.name}.{name}'
            if isinstance(param.default, str) and not isinstance(value, str) and (spec.name, name) in typed:
                value = section[name] = typed[(spec.name, name)]
            value = param.validate(value, field)
            if param.is_float:
                # rcl parses the params file by the YAML types: [0, 2, 0] would be an integer
                # array (or a mixed one, refused) for a float-array parameter, 1 an integer
                section[name] = value
            if param.path and isinstance(value, str):
                value = _path_value(param, value, field)
                section[name] = value
            values[name] = value
        for name, extra in more.items():
            value = own.get(name)
            if value is not None:
                if (spec.name, name) in typed and isinstance(value, str) and extra.kind != 'text':
                    value = typed[(spec.name, name)]
                value = extra.validate(value, f'{spec.name}.{name}')
                own[name] = list(value) if isinstance(value, tuple) else value  # as rcl reads YAML
            values[name] = value
        namespace = SimpleNamespace(**values)
        check = getattr(module, 'check_params', None)
        if check is not None:
            check(namespace, config, spec.name)
        checked[spec.name] = namespace
    return checked
