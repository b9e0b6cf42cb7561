"""What every `maisac` command shares: the parser, the argument types, --config and --set.

* `CommandLineParser`: argparse with a one-line error (``maisac CMD: error: argument X: ...``,
  exit status 2), the same shape as a `MaisacInputError`.
* Argument types (``type=`` of ``add_argument``), checked while the command line is parsed, so
  before any work starts: numbers with their allowed range (`integer`, `number` and the
  common ones `positive_int`, `non_negative_int`, `seed_int`, `positive_float`,
  `non_negative_float`, `rho_value`), input files (`existing_file`) and outputs (`output_file`,
  `output_dir`: the folder is writable, the suffix is one the writer knows).
* Paths mean what the user typed from where they typed it (`maisac_ros.paths`): each path type
  returns the absolute path against the caller's working directory (no symlink resolution),
  once, so the nodes of a launch get absolute paths whatever their own working directory.
  `shown` prints a path as the user would type it (relative when under the working directory).
* `--set KEY=VALUE` (`config_override`) with YAML values as a user means them
  (`maisac_ros.yamlio`: ``1e-3`` is a number).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import yaml

from maisac_ros.config import Config, load_config
from maisac_ros.errors import MaisacInputError
from maisac_ros.paths import absolute_path, shown
from maisac_ros.yamlio import load_yaml

__all__ = [
    'CommandLineParser',
    'absolute_path',
    'check_output_dir',
    'check_output_file',
    'choice',
    'config_from_args',
    'config_override',
    'existing_bag',
    'existing_file',
    'integer',
    'non_negative_float',
    'non_negative_int',
    'number',
    'output_dir',
    'output_file',
    'parse_overrides',
    'positive_float',
    'positive_int',
    'rho_value',
    'seed_int',
    'shown',
    'tcp_port',
    'yaml_value',
]

SEED_MAX = 2**63 - 1


class CommandLineParser(argparse.ArgumentParser):
    """argparse whose usage errors are one line, ``<prog>: error: <message>``, exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f'{self.prog}: error: {" ".join(message.split())}\n')


def _invalid(allowed: str, got: object) -> argparse.ArgumentTypeError:
    return argparse.ArgumentTypeError(f'must be {allowed} (got {got!r})')


# ------------------------------------------------------------------------------------ numbers
def integer(lo: int | None = None, hi: int | None = None) -> Callable[[str], int]:
    """An argument type: an integer in [lo, hi] (None = unbounded on that side)."""
    if lo is not None and hi is not None:
        allowed = f'an integer in [{lo}, {hi}]'
    elif lo is not None:
        allowed = f'an integer >= {lo}'
    elif hi is not None:
        allowed = f'an integer <= {hi}'
    else:
        allowed = 'an integer'

    def parse(text: str) -> int:
        try:
            value = int(text.strip())
        except ValueError:
            raise _invalid(allowed, text) from None
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise _invalid(allowed, text)
        return value

    parse.__name__ = 'integer'
    return parse


def number(
    lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False, hi_open: bool = False
) -> Callable[[str], float]:
    """An argument type: a finite number in the interval lo..hi (open or closed ends)."""
    if math.isinf(lo) and math.isinf(hi):
        allowed = 'a finite number'
    elif math.isinf(hi):
        allowed = f'a number {">" if lo_open else ">="} {lo:g}'
    elif math.isinf(lo):
        allowed = f'a number {"<" if hi_open else "<="} {hi:g}'
    else:
        allowed = f'a number in {"(" if lo_open else "["}{lo:g}, {hi:g}{")" if hi_open else "]"}'

    def parse(text: str) -> float:
        try:
            value = float(text.strip())
        except ValueError:
            raise _invalid(allowed, text) from None
        if (
            not math.isfinite(value)
            or value < lo
            or (lo_open and value == lo)
            or value > hi
            or (hi_open and value == hi)
        ):
            raise _invalid(allowed, text)
        return value

    parse.__name__ = 'number'
    return parse


def choice(*options: str) -> Callable[[str], str]:
    """An argument type: one of ``options`` (``must be one of a|b|c``, as the config's choices say)."""

    def parse(text: str) -> str:
        if text not in options:
            raise _invalid('one of ' + '|'.join(options), text)
        return text

    parse.__name__ = 'choice'
    return parse


positive_int = integer(1)
non_negative_int = integer(0)
seed_int = integer(0, SEED_MAX)
tcp_port = integer(1, 65535)
positive_float = number(0.0, lo_open=True)
non_negative_float = number(0.0)
#: The area ratio A_r / A_t (`maisac_ros.model.geometry.regions_for`).
rho_value = number(0.0, 100.0, lo_open=True)


# ------------------------------------------------------------------------------------ paths
def existing_file(text: str) -> Path:
    """An argument type: an existing file (not a folder); its absolute path."""
    path = absolute_path(text)
    if path.is_dir():
        raise _invalid('a file, not a folder', text)
    if not path.is_file():
        raise _invalid('an existing file', text)
    if not os.access(path, os.R_OK):
        raise _invalid('a readable file', text)
    return path


def existing_dir(text: str) -> Path:
    """An argument type: an existing, readable folder; its absolute path."""
    path = absolute_path(text)
    if not path.is_dir():
        raise _invalid('an existing folder', text)
    if not os.access(path, os.R_OK | os.X_OK):
        raise _invalid('a readable folder', text)
    return path


def existing_bag(text: str) -> Path:
    """An argument type: an existing bag, an MCAP file or a rosbag2 bag folder (metadata.yaml +
    .mcap files, as ``ros2 bag`` takes it; checked by `maisac_ros.storage.reader.check_bag`);
    its absolute path."""
    path = absolute_path(text)
    if not path.exists():
        raise _invalid('an existing MCAP file or rosbag2 bag folder', text)
    if not os.access(path, os.R_OK):
        raise _invalid('a readable file or folder', text)
    return path


def _writable_folder_problem(folder: Path) -> str | None:
    """None if files can be created in ``folder`` (made if missing), else why not.

    Tried for real in the nearest folder that exists (a probe file created and removed): the
    only check that also holds for root, read-only mounts and ACLs.
    """
    existing = folder
    while not existing.exists():
        if existing.is_symlink():
            return f'{shown(existing)} is a broken symbolic link'
        existing = existing.parent
    if not existing.is_dir():
        return f'{shown(existing)} is a file, not a folder'
    probe = existing / f'.maisac-write-probe-{os.getpid()}'
    try:
        probe.touch(exist_ok=False)
    except OSError as exc:
        return f'{shown(existing)} is not writable ({exc.strerror})'
    probe.unlink()
    return None


def _output_file_problem(path: Path, suffixes: Sequence[str], typed: str) -> tuple[str, str] | None:
    """None if ``path`` can be written as a file with one of ``suffixes``, else (allowed, got);
    ``typed``: the path as the user gave it."""
    if suffixes and path.suffix.lower() not in suffixes:
        kinds = ' or '.join(suffixes) if len(suffixes) <= 3 else 'one of ' + ', '.join(suffixes)
        return f'a file name ending in {kinds}', typed
    if path.is_dir():
        return 'a file path, not a folder', typed
    problem = _writable_folder_problem(path.parent)
    return None if problem is None else ('a path in a writable folder', f'{typed}: {problem}')


def _output_dir_problem(path: Path, typed: str) -> tuple[str, str] | None:
    """None if ``path`` is (or can be made) a writable folder, else (allowed, got)."""
    if path.exists() and not path.is_dir():
        return 'a folder, not a file', typed
    problem = _writable_folder_problem(path)
    return None if problem is None else ('a writable folder', f'{typed}: {problem}')


def check_output_file(path: str | os.PathLike, field: str, suffixes: Sequence[str] = ()) -> Path:
    """``path`` made absolute; MaisacInputError unless it can be written (see `output_file`)."""
    typed, path = str(path), absolute_path(path)
    problem = _output_file_problem(path, tuple(s.lower() for s in suffixes), typed)
    if problem:
        raise MaisacInputError(field, *problem)
    return path


def check_output_dir(path: str | os.PathLike, field: str) -> Path:
    """``path`` made absolute; MaisacInputError unless it is (or can be made) a writable folder."""
    typed, path = str(path), absolute_path(path)
    problem = _output_dir_problem(path, typed)
    if problem:
        raise MaisacInputError(field, *problem)
    return path


def output_file(*suffixes: str) -> Callable[[str], Path]:
    """An argument type: a file to write, in a writable folder (made when missing), with one of
    ``suffixes`` (e.g. ``'.npz'``; none = any); its absolute path."""
    wanted = tuple(s.lower() for s in suffixes)

    def parse(text: str) -> Path:
        path = absolute_path(text)
        problem = _output_file_problem(path, wanted, text)
        if problem:
            raise _invalid(*problem)
        return path

    parse.__name__ = 'output_file'
    return parse


def output_dir(text: str) -> Path:
    """An argument type: a folder to write into (made when missing); its absolute path."""
    path = absolute_path(text)
    problem = _output_dir_problem(path, text)
    if problem:
        raise _invalid(*problem)
    return path


def image_suffixes() -> tuple[str, ...]:
    """The file suffixes matplotlib can write (``.png``, ``.pdf``, ``.svg``, ...)."""
    from matplotlib.backend_bases import FigureCanvasBase

    common = ('.png', '.pdf', '.svg')  # first in messages
    others = sorted(f'.{ext}' for ext in FigureCanvasBase.get_supported_filetypes() if f'.{ext}' not in common)
    return common + tuple(others)


def image_file(text: str) -> Path:
    """An argument type: an image to write, with a suffix matplotlib knows; its absolute path."""
    return output_file(*image_suffixes())(text)


# ------------------------------------------------------------------------------ YAML values
def run_id(text: str) -> str:
    """``--run-id``: the id of a run, as `maisac_ros.storage.runs.RUN_ID_FORM` says."""
    from maisac_ros.storage.runs import RUN_ID_FORM, is_run_id

    if not is_run_id(text):
        raise _invalid(RUN_ID_FORM, text)
    return text


def yaml_value(text: str, field: str) -> Any:
    """A value typed on the command line, parsed as YAML (``1e-3`` a number: `load_yaml`)."""
    try:
        return load_yaml(text)
    except yaml.YAMLError as exc:
        raise MaisacInputError(field, 'a valid YAML value', f'{text!r}: {str(exc).splitlines()[0]}') from None


def key_value(text: str, field: str, key_form: str, dotted: bool, text_fallback: bool = False) -> tuple[str, Any]:
    """``KEY=VALUE`` -> (key, YAML value); ``dotted``: the key must be ``A.B`` (two non-empty parts).

    ``text_fallback``: a value that is not valid YAML is the text itself (for node parameters,
    whose declared type then decides: a string parameter takes it as typed).
    """
    key, sep, value = text.partition('=')
    key = key.strip()
    head, dot, tail = key.partition('.')
    if not sep or not key or (dotted and not (dot and head and tail)):
        raise MaisacInputError(field, key_form, text)
    try:
        return key, yaml_value(value, f'{field} {key}')
    except MaisacInputError:
        if text_fallback:
            return key, value
        raise


def config_override(text: str) -> tuple[str, Any]:
    """An argument type for ``--set KEY=VALUE``: (dotted config key, YAML value)."""
    try:
        return key_value(text, '--set', 'KEY=VALUE with a config key, e.g. scenario.p_sen=0.3', dotted=False)
    except MaisacInputError as err:  # argparse says 'argument --set: ' itself
        raise argparse.ArgumentTypeError(str(err).removeprefix('--set').removeprefix(':').strip()) from None


def parse_overrides(pairs: Iterable[str | tuple[str, Any]]) -> dict:
    """``--set`` values (parsed pairs or ``'scenario.p_sen=0.3'`` strings) -> {'scenario.p_sen': 0.3}."""
    out = {}
    for pair in pairs:
        key, value = (
            key_value(pair, '--set', 'KEY=VALUE with a config key', dotted=False) if isinstance(pair, str) else pair
        )
        out[key] = value
    return out


def add_executor_options(p: argparse.ArgumentParser) -> None:
    """Where a study's tasks run (`studies.executor.execution_spec`): ``--scheduler`` (an external
    Dask scheduler) or ``--workers`` (a local cluster; 1 = serial) - `sweep` and `robustness`."""
    p.add_argument(
        '--scheduler',
        metavar='tcp://HOST:PORT',
        default=None,
        help='run on the workers of this Dask scheduler (started with `dask scheduler`)',
    )
    p.add_argument(
        '--workers',
        type=positive_int,
        default=None,
        help='local cluster size (default: the cores of this machine); 1 = serial, no cluster',
    )


def config_from_args(args: argparse.Namespace) -> Config:
    return load_config(args.config, parse_overrides(args.set or []))


def warn(command: str, text: str) -> None:
    """One ``maisac CMD: warning: ...`` line on stderr (the run goes on)."""
    print(f'maisac {command}: warning: {text}', file=sys.stderr)


def add_foxglove_option(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--foxglove [PORT]``: serve the topics to Foxglove (the foxglove_bridge node) on 127.0.0.1."""
    from maisac_ros.viz.foxglove import DEFAULT_PORT

    p.add_argument(
        '--foxglove',
        nargs='?',
        const=DEFAULT_PORT,
        type=tcp_port,
        metavar='PORT',
        help=f'serve every topic over the Foxglove WebSocket protocol on 127.0.0.1:PORT (default {DEFAULT_PORT}; '
        'open it in Foxglove with config/foxglove/maisac_layout.json)',
    )
