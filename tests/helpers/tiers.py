"""The test tiers: which tier a test is in (its folder), and what each tier's tests may use.

A test's tier is the first folder under ``tests/`` it is in: ``unit``, ``wire``, ``proc`` or
``ros``; a test file anywhere else under ``tests/`` is a unit test. ``tests/conftest.py`` gives
each test its tier's mark (before ``-m`` selects) and holds it, while the test runs (fixture
setup, call and teardown), to what its tier may use:

* ``unit`` - numpy, scipy and the pure-Python libraries only: no ROS package (every package of
  the ``ros-*`` wheels and ``maisac_msgs``) can be imported, nor a module of the project or of
  tests/helpers that imports one when it loads; no child process (fork, exec, spawn, subprocess,
  multiprocessing) can start.
* ``wire`` - the ROS message packages and ``rclpy.serialization`` (typed messages, CDR), but no
  ``rclpy.init`` (no DDS participant) and no child process.
* ``proc`` - child processes (the CLI as a user runs it, Dask workers, a writer that is killed),
  none of which can start a ROS node: they run with ``RMW_IMPLEMENTATION`` naming no middleware,
  and ``rclpy.init`` is refused in this process.
* ``ros`` - live graphs: nodes, DDS, real processes; nothing is refused.

A test that uses what its tier does not allow fails with one message naming what it used and
where the test belongs; so no test can sit in a lighter tier than what it does.
"""

from __future__ import annotations

import ast
import contextlib
import importlib.abc
import importlib.machinery
import importlib.metadata
import os
import sys
from collections.abc import Iterator
from functools import cache
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parents[1]
REPO = TESTS.parent

#: tier -> what it holds (pyproject.toml registers the same marks with these texts)
TIERS = {
    'unit': 'numpy and pure-Python only: no ROS package importable, no child process (tests/unit)',
    'wire': 'ROS message packages and rclpy.serialization, no rclpy.init, no child process (tests/wire)',
    'proc': 'child processes (CLI, Dask workers), none of which can start a ROS node (tests/proc)',
    'ros': 'live ROS graphs: nodes, DDS, real processes (tests/ros)',
}
DEFAULT_TIER = 'unit'

#: The middleware a proc test's children get: none, so a ROS node there fails at rclpy.init.
PROC_RMW = 'rmw_none_proc_tier_tests_start_no_ros_node'

#: Audit events of a new process (sys.audit; multiprocessing's spawn is caught at fork_exec).
PROCESS_EVENTS = frozenset(
    {'subprocess.Popen', 'os.fork', 'os.forkpty', 'os.posix_spawn', 'os.spawn', 'os.exec', 'os.system'}
)


#: pytest's config.stash: nodeid -> (item, the tier marks it had before its folder's was added)
#: of every test collected in the session, before -m deselects (tests/unit/test_tiers.py reads it)
COLLECTED = pytest.StashKey[dict[str, tuple[pytest.Item, tuple[str, ...]]]]()


class TierViolation(RuntimeError):
    """A test used what its tier does not allow."""


def tier_of(path: Path) -> str:
    """The tier of a test file: the first folder under tests/ if it is a tier, else unit."""
    try:
        first = Path(path).resolve().relative_to(TESTS).parts[0]
    except (ValueError, IndexError):
        return DEFAULT_TIER
    return first if first in TIERS else DEFAULT_TIER


def where_it_belongs(used: str) -> str:
    """The folder a test that used ``used`` belongs in."""
    if used == 'a child process':
        return 'tests/proc (child processes) or tests/ros (a live graph)'
    if used == 'rclpy.init':
        return 'tests/ros (a live graph)'
    return 'tests/wire (messages, no live graph) or tests/ros (a live graph)'


# ------------------------------------------------------------------------------ what is ROS
@cache
def ros_packages() -> frozenset[str]:
    """Top-level import names of the ROS wheels (every ``ros-*`` distribution) and maisac_msgs."""
    names = {'maisac_msgs'}
    for top, dists in importlib.metadata.packages_distributions().items():
        if any(d.lower().startswith(('ros-', 'ros_')) for d in dists):
            names.add(top)
    return frozenset(names)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == 'TYPE_CHECKING') or (
        isinstance(test, ast.Attribute) and test.attr == 'TYPE_CHECKING'
    )


def _imports(tree: ast.AST, every_level: bool) -> list[tuple[int, str]]:
    """(line, module) of the imports of a module: those that run when it loads (not in function
    bodies, not under TYPE_CHECKING), or with ``every_level`` those inside functions too.
    ``from a.b import c`` gives a.b and a.b.c (c may be a submodule)."""
    out: list[tuple[int, str]] = []

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for sub in child.orelse:
                    visit_one(sub)
                continue
            visit_one(child)

    def visit_one(child: ast.AST) -> None:
        if isinstance(child, ast.Import):
            out.extend((child.lineno, a.name) for a in child.names)
        elif isinstance(child, ast.ImportFrom) and child.module and not child.level:
            out.append((child.lineno, child.module))
            out.extend((child.lineno, f'{child.module}.{a.name}') for a in child.names if a.name != '*')
        if not every_level and isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
            return
        visit(child)

    visit(tree)
    return out


def _project_file(module: str) -> Path | None:
    """The source file of a module of the project (maisac_ros.*) or of the tests (tests.*)."""
    parts = module.split('.')
    if parts[0] not in ('maisac_ros', 'tests'):
        return None
    base = REPO.joinpath(*parts)
    for candidate in (base.with_suffix('.py'), base / '__init__.py'):
        if candidate.is_file():
            return candidate
    return None


def _own_imports(path: Path, every_level: bool) -> tuple[tuple[int, str], ...]:
    stat = path.stat()
    return _parsed_imports(path, stat.st_mtime_ns, stat.st_size, every_level)


@cache
def _parsed_imports(path: Path, mtime_ns: int, size: int, every_level: bool) -> tuple[tuple[int, str], ...]:
    return tuple(_imports(ast.parse(path.read_text(), str(path)), every_level))


_CHAINS: dict[str, tuple[str, ...] | None] = {}


def ros_import_chain(module: str) -> tuple[str, ...] | None:
    """The chain by which loading ``module`` imports a ROS package, or None.

    Project modules count the imports that run when they load (parent packages included); a
    module of tests/ (a helper) counts its imports inside functions too, as a test does."""
    if module in _CHAINS:
        return _CHAINS[module]
    top = module.split('.')[0]
    if top in ros_packages():
        return (module,)
    path = _project_file(module)
    if path is None or module == __name__:  # the guard itself imports rclpy.context to hold a wire test
        return None
    _CHAINS[module] = None  # an import cycle adds nothing
    chain = None
    parents = ['.'.join(module.split('.')[:k]) for k in range(1, module.count('.') + 1)]
    for parent in parents:
        chain = ros_import_chain(parent)
        if chain:
            break
    else:
        for line, name in _own_imports(path, top == 'tests'):
            found = ros_import_chain(name)
            if found:
                chain = (f'{module} (line {line})', *found)
                break
    _CHAINS[module] = chain
    return chain


def file_ros_chain(path: Path) -> tuple[str, ...] | None:
    """The chain by which a test file (any of its imports, in functions too) reaches ROS, or None."""
    for line, name in _own_imports(Path(path).resolve(), True):
        chain = ros_import_chain(name)
        if chain:
            return (f'{Path(path).name} (line {line})', *chain)
    return None


@cache
def ros_loading_project_modules() -> frozenset[str]:
    """Project modules (maisac_ros.*, tests.*) that import a ROS package when they load."""
    out = set()
    for root in (REPO / 'maisac_ros', TESTS / 'helpers'):
        for path in root.rglob('*.py'):
            parts = list(path.relative_to(REPO).with_suffix('').parts)
            if parts[-1] == '__init__':
                parts.pop()
            name = '.'.join(parts)
            if ros_import_chain(name):
                out.add(name)
    return frozenset(out)


# ------------------------------------------------------------------------------ the guards
def _refusal(name: str) -> ModuleNotFoundError:
    chain = ' -> '.join(ros_import_chain(name) or (name,))
    return ModuleNotFoundError(
        f'{name}: not importable in a unit test ({chain}: a ROS package); a test that needs it '
        f'belongs in {where_it_belongs("a ROS package")}',
        name=name,
    )


class _RefusingLoader(importlib.abc.Loader):
    """The loader of a project module that loads a ROS package: the module is there (its file is),
    but loading it fails as it would without ROS installed."""

    def create_module(self, spec):
        raise _refusal(spec.name)

    def exec_module(self, module) -> None:  # never reached: create_module refuses
        raise _refusal(module.__name__)


class _Refuse(importlib.abc.MetaPathFinder):
    """Refuses the import of ROS packages, as if they were not installed, and of project modules
    that load one, as if ROS were not (ModuleNotFoundError either way: code that does without them
    goes on as it would; `importlib.util.find_spec` still finds a project module's file)."""

    def __init__(self, names: frozenset[str], tops: frozenset[str]) -> None:
        self.names, self.tops = names, tops

    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in self.tops:
            raise _refusal(name)
        if name in self.names:
            return importlib.machinery.ModuleSpec(name, _RefusingLoader())
        return None


class Guard:
    """What the running test may not use; one per session, switched per test phase."""

    def __init__(self) -> None:
        self.tier: str | None = None
        self.nodeid = ''
        self.violations: list[str] = []
        self._refused_names: dict[str, bool] = {}  # module name -> refused in a unit test
        sys.addaudithook(self._audit)

    # a process ------------------------------------------------------------------------
    def _audit(self, event: str, args) -> None:
        if event in PROCESS_EVENTS and self.tier in ('unit', 'wire'):
            self._refuse_process(f'{event}{tuple(args)[:2]!r}')

    def _refuse_process(self, what: str) -> None:
        self.record(TierViolation(f'started a child process ({what})'), used='a child process')
        raise TierViolation(f'{self.nodeid}: a {self.tier} test starts no child process (it started {what})')

    def _fork_exec(self, *args, **kwargs):
        self._refuse_process('_posixsubprocess.fork_exec')

    def record(self, exc: TierViolation, used: str) -> None:
        self.violations.append(
            f'{self.nodeid} is a {self.tier} test ({TIERS[self.tier or DEFAULT_TIER]}) but {exc}; '
            f'it belongs in {where_it_belongs(used)}'
        )

    # the phases -----------------------------------------------------------------------
    @contextlib.contextmanager
    def holding(self, tier: str, nodeid: str) -> Iterator[None]:
        """Hold one phase of a test (setup, call or teardown) to its tier."""
        self.tier, self.nodeid = tier, nodeid
        with contextlib.ExitStack() as stack:
            if tier in ('unit', 'wire'):
                stack.enter_context(self._no_fork_exec())
            if tier == 'unit':
                stack.enter_context(self._no_ros())
            if tier in ('wire', 'proc'):
                # rclpy is imported before a proc test's RMW_IMPLEMENTATION names no middleware: rcl
                # checks that name when it loads and ends the process (status 102) if no such
                # middleware is installed - a proc test's fixture that builds a bag in this process
                # (tests/proc/test_commands_without_rclpy.py) would end the whole run when its file
                # runs alone (in the full suite another file's import had loaded it).
                stack.enter_context(self._no_rclpy_init())
            if tier == 'proc':
                stack.enter_context(_environ('RMW_IMPLEMENTATION', PROC_RMW))
            try:
                yield
            finally:
                self.tier = None

    @contextlib.contextmanager
    def _no_fork_exec(self) -> Iterator[None]:
        import _posixsubprocess

        real = _posixsubprocess.fork_exec
        _posixsubprocess.fork_exec = self._fork_exec
        try:
            yield
        finally:
            _posixsubprocess.fork_exec = real

    @contextlib.contextmanager
    def _no_ros(self) -> Iterator[None]:
        """ROS packages (and project modules that load one) out of sys.modules, and refused."""
        tops = ros_packages()
        names = ros_loading_project_modules()
        memo = self._refused_names

        def refused(name: str) -> bool:
            known = memo.get(name)
            if known is None:
                known = memo[name] = name in names or name.partition('.')[0] in tops
            return known

        hidden = {n: m for n, m in list(sys.modules.items()) if refused(n)}
        for n in hidden:
            del sys.modules[n]
        # `from package import module` reads the package's attribute: hide those too
        attributes = []
        for n in hidden:
            parent, _, child = n.rpartition('.')
            owner = sys.modules.get(parent)
            if owner is not None and getattr(owner, child, None) is hidden[n]:
                attributes.append((owner, child, hidden[n]))
                delattr(owner, child)
        finder = _Refuse(names, tops)
        sys.meta_path.insert(0, finder)
        try:
            yield
        finally:
            sys.meta_path.remove(finder)
            for n in [n for n in sys.modules if refused(n)]:
                del sys.modules[n]  # a module half-imported while refused
            sys.modules.update(hidden)
            for owner, child, module in attributes:
                setattr(owner, child, module)

    @contextlib.contextmanager
    def _no_rclpy_init(self) -> Iterator[None]:
        import rclpy.context as context  # the wire and proc tiers may import it (not init it)

        real = context.Context.init

        def refuse(*args, **kwargs):
            self.record(TierViolation('called rclpy.init (a DDS participant)'), used='rclpy.init')
            raise TierViolation(f'{self.nodeid}: a {self.tier} test starts no ROS node (it called rclpy.init)')

        context.Context.init = refuse
        try:
            yield
        finally:
            context.Context.init = real


#: The one guard of the session (tests/conftest.py switches it per test phase).
GUARD = Guard()


@contextlib.contextmanager
def _environ(key: str, value: str) -> Iterator[None]:
    saved = os.environ.get(key)
    os.environ[key] = value
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = saved
