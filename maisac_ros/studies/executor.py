"""Where independent tasks run: in this process, on a local Dask cluster, or on an external one.

`maisac sweep` and `maisac reproduce` hand their tasks (pure functions of their inputs: every
random stream is seeded from the task itself) to a `TaskRunner`:

* serial (``workers=1``): one after another in this process, no Dask;
* local (default): a `distributed.LocalCluster` of one single-threaded worker process per core
  of this machine (or ``workers``);
* external (``scheduler='tcp://HOST:PORT'``): the workers of a scheduler the user started
  (``dask scheduler`` on one host, ``dask worker tcp://HOST:PORT`` on any hosts, each with this
  project installed in its Python).

Results come back as tasks finish, in no particular order; the caller orders what it writes.
A worker that dies mid-task costs nothing but time: the scheduler runs the task again on
another worker (up to ``distributed.scheduler.allowed-failures`` = 3 deaths per task, then
`distributed.KilledWorker` is raised), and the client receives each task's result once.
"""

from __future__ import annotations

import logging
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from maisac_ros.errors import MaisacInputError

if TYPE_CHECKING:  # distributed is imported only where a cluster is used
    from distributed import Client, LocalCluster

__all__ = [
    'WORKER_CONFIG',
    'ExecutionSpec',
    'SubprocessCluster',
    'TaskRunner',
    'dask_environment',
    'execution_spec',
    'parse_scheduler_address',
]

_log = logging.getLogger(__name__)

#: Dask settings of the workers this project starts (the local cluster, `SubprocessCluster`).
#: A worker's event loop wakes up often for bookkeeping: every 10 ms for its statistical profiler
#: (the dashboard's Profile page: it walks the running task's stack) and every 20 ms for its
#: health check ("tick"). Each time, the loop's thread takes the GIL from the task's, and on a
#: host whose cores all run tasks it first waits for a core while the task waits for the GIL.
#: Measured here (2 cores, 2 workers, ~5 s sweep tasks, interleaved runs, docs/sweep.md): the
#: tasks ran 1.2-1.3x longer with the profiler on, and another 4-20 % with the 20 ms tick.
WORKER_CONFIG: dict[str, Any] = {
    'distributed.worker.profile.enabled': False,
    'distributed.admin.tick.interval': '1s',  # still warns of a loop blocked for > tick.limit (3 s)
}

_ADDRESS = re.compile(r'^(?:(tcp|tls)://)?([A-Za-z0-9_.\-]+|\[[0-9A-Fa-f:]+\]):(\d{1,5})$')
CONNECT_TIMEOUT_S = 10.0


def parse_scheduler_address(address: str, option: str = '--scheduler') -> str:
    """'tcp://HOST:PORT' (or 'tls://...', or 'HOST:PORT' meaning tcp) -> the normalised address."""
    m = _ADDRESS.match(address.strip())
    if not m or not 1 <= int(m.group(3)) <= 65535:
        raise MaisacInputError(option, 'a Dask scheduler address tcp://HOST:PORT (port in [1, 65535])', address)
    return f'{m.group(1) or "tcp"}://{m.group(2)}:{int(m.group(3))}'


@dataclass(frozen=True)
class ExecutionSpec:
    """How to run tasks.

    scheduler : str or None   address of an external Dask scheduler; None: no external cluster
    workers : int or None     size of the local cluster (None: the cores of this machine);
                              1 without a scheduler: serially in this process
    """

    scheduler: str | None = None
    workers: int | None = None

    @property
    def serial(self) -> bool:
        return self.scheduler is None and self.workers == 1

    def local_workers(self) -> int:
        return self.workers if self.workers is not None else (os.cpu_count() or 1)

    def for_tasks(self, n_tasks: int) -> ExecutionSpec:
        """No more local workers than tasks (one task: serially); an external cluster as it is."""
        if self.scheduler is not None:
            return self
        return ExecutionSpec(None, max(1, min(self.local_workers(), n_tasks)))


def execution_spec(scheduler: str | None, workers: int | None, workers_option: str = '--workers') -> ExecutionSpec:
    """Validate the user's choice of executor (command-line options) into an `ExecutionSpec`."""
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise MaisacInputError(workers_option, 'an integer >= 1', workers)
    if scheduler is not None:
        if workers is not None:
            raise MaisacInputError(
                workers_option, 'left out with --scheduler (the external cluster has its own workers)', workers
            )
        scheduler = parse_scheduler_address(scheduler)
    return ExecutionSpec(scheduler, workers)


def dask_environment(config: dict[str, Any]) -> dict[str, str]:
    """Dask settings as the environment variables a `dask worker` command reads
    (``distributed.worker.profile.enabled: False`` -> ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``)."""
    return {'DASK_' + key.upper().replace('.', '__').replace('-', '_'): repr(value) for key, value in config.items()}


def _worker_settings() -> dict[str, Any]:
    """Run on each worker of an external cluster: its values of `WORKER_CONFIG`'s settings."""
    import dask

    return {key: dask.config.get(key) for key in WORKER_CONFIG}


def _worker_versions() -> dict[str, str]:
    """Run on each worker of an external cluster: what it computes with."""
    import numpy
    import scipy

    import maisac_ros

    return {'maisac_ros': maisac_ros.__version__, 'numpy': numpy.__version__, 'scipy': scipy.__version__}


class TaskRunner:
    """Context manager that runs `fn(arg)` for many (key, arg) tasks and yields (key, result).

    Parameters
    ----------
    spec : ExecutionSpec    serial, local cluster or external scheduler
    name : str              prefix of the Dask task keys (``name-<key>``), shown on a dashboard
    worker_config : dict    Dask settings of the local cluster's workers (default `WORKER_CONFIG`;
                            {} = Dask's defaults). An external cluster's workers keep theirs: a
                            warning says how to start them when they differ from `WORKER_CONFIG`

    Entering starts the local cluster or connects to the external scheduler (an unreachable one
    raises `MaisacInputError` naming ``--scheduler``); leaving closes what was started.
    """

    def __init__(self, spec: ExecutionSpec, name: str = 'maisac', worker_config: dict[str, Any] | None = None):
        self.spec = spec
        self.name = name
        self.worker_config = WORKER_CONFIG if worker_config is None else worker_config  # local cluster only
        self._client: Client | None = None
        self._cluster: LocalCluster | None = None

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> TaskRunner:
        if self.spec.serial:
            return self
        import dask
        from distributed import Client, LocalCluster

        if self.spec.scheduler is None:
            # one single-threaded worker process per core: the tasks are CPU-bound numpy and the
            # optimiser keeps BLAS single-threaded; the scheduler's HTTP endpoint on a free loopback
            # port (its default, 8787, may belong to another user's cluster). The nannies hand
            # the configuration of their creation to the worker processes they spawn.
            with dask.config.set(self.worker_config):
                self._cluster = LocalCluster(
                    n_workers=self.spec.local_workers(),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address='127.0.0.1:0',
                    silence_logs=logging.ERROR,
                )
            self._client = Client(self._cluster, set_as_default=False)
            return self
        try:
            self._client = Client(self.spec.scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise MaisacInputError(
                '--scheduler',
                f'a running Dask scheduler reachable within {CONNECT_TIMEOUT_S:g} s (start one with `dask scheduler`)',
                f'{self.spec.scheduler}: {type(exc).__name__}',
            ) from None
        self._check_workers()
        return self

    def __exit__(self, *exc) -> None:
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._client = self._cluster = None

    def _check_workers(self) -> None:
        """Every worker present must import this project; differing numpy/scipy builds are reported
        (results are identical to the last digit only between workers that compute alike)."""
        assert self._client is not None  # connected in __enter__
        if not self._client.scheduler_info().get('workers'):
            _log.warning(
                'scheduler %s has no workers yet: tasks wait until one joins (`dask worker %s`)',
                self.spec.scheduler,
                self.spec.scheduler,
            )
            return
        try:
            versions = self._client.run(_worker_versions)
        except Exception as exc:
            raise MaisacInputError(
                '--scheduler',
                'a cluster whose workers can import maisac_ros (install the project in their Python)',
                f'{type(exc).__name__}: {exc}',
            ) from None
        settings = self._client.run(_worker_settings)
        slow = sorted(w for w, values in settings.items() if any(values[k] != v for k, v in WORKER_CONFIG.items()))
        if slow:
            env = ' '.join(f'{k}={v}' for k, v in dask_environment(WORKER_CONFIG).items())
            _log.warning(
                "%d of %d workers run Dask's default bookkeeping (a stack sample every 10 ms, a loop check every "
                '20 ms), which slows CPU-bound tasks by up to ~25 %% on a host whose cores are all busy: start '
                'them as `%s dask worker ...`',
                len(slow),
                len(settings),
                env,
            )
        mine = _worker_versions()
        for worker, theirs in versions.items():
            if theirs != mine:
                _log.warning(
                    'worker %s computes with %s, this client with %s: its results may differ in the last digits',
                    worker,
                    theirs,
                    mine,
                )

    @property
    def description(self) -> str:
        if self.spec.serial:
            return 'serial'
        n = len(self._client.scheduler_info().get('workers', {})) if self._client is not None else 0
        where = 'local cluster' if self.spec.scheduler is None else self.spec.scheduler
        return f'{where}, {n} worker{"s" if n != 1 else ""}'

    # ------------------------------------------------------------------ running
    def run(
        self, fn: Callable[[Any], Any], tasks: Sequence[tuple[str, Any]], priority: Callable[[Any], int] | None = None
    ) -> Iterator[tuple[str, Any]]:
        """Yield (key, fn(arg)) for each (key, arg) as it finishes (serially: in the given order).

        `priority(arg)`: larger runs earlier on a cluster (e.g. slow tasks first, so the last
        worker does not start a long task when the others are done). A task that raises makes
        the iteration raise (with the task's traceback); unfinished tasks are cancelled on exit.
        """
        keys = [key for key, _ in tasks]
        if len(set(keys)) != len(keys):
            raise ValueError('task keys must be unique')
        if self.spec.serial:
            for key, arg in tasks:
                yield key, fn(arg)
            return
        if self._client is None:
            raise RuntimeError('TaskRunner.run outside its `with` block')
        from distributed import as_completed

        by_dask_key = {}
        futures = []
        for key, arg in tasks:
            # a fixed key per task: a retry after a worker died is the same task, and the same
            # task submitted twice (two clients, one scheduler) is computed once
            future = self._client.submit(
                fn, arg, key=f'{self.name}-{key}', pure=False, priority=priority(arg) if priority else 0
            )
            by_dask_key[future.key] = key
            futures.append(future)
        try:
            for future, result in as_completed(futures, loop=self._client.loop, with_results=True):
                key = by_dask_key[future.key]
                future.release()
                yield key, result
        finally:
            pending = [f for f in futures if not f.done()]
            if pending:
                self._client.cancel(pending)


class SubprocessCluster:
    """An external cluster on this host: the venv's `dask scheduler` and `dask worker` commands as
    subprocesses on 127.0.0.1 (what a user starts by hand on real hosts); for tests and benchmarks.

    Parameters
    ----------
    n_workers : int     worker processes (`dask worker --nworkers`, one nanny each, 1 thread each)
    log_dir : path      where scheduler.log and worker.log go (also the processes' working directory)
    worker_config : dict   Dask settings of the workers (default `WORKER_CONFIG`; {} = Dask's defaults)

    ``with SubprocessCluster(2, tmp) as c:`` gives `c.address` and `c.client` (a connected
    `distributed.Client`); leaving stops exactly the processes it started.
    """

    def __init__(self, n_workers: int, log_dir: str | Path, worker_config: dict[str, Any] | None = None):
        self.n_workers = n_workers
        self.log_dir = Path(log_dir)
        self.worker_config = WORKER_CONFIG if worker_config is None else worker_config
        self.address = ''
        self.client: Client | None = None
        self._procs: list[subprocess.Popen] = []

    def __enter__(self) -> SubprocessCluster:
        from distributed import Client

        with socket.socket() as s:
            s.bind(('127.0.0.1', 0))
            port = s.getsockname()[1]
        self.address = f'tcp://127.0.0.1:{port}'
        dask = str(Path(sys.executable).parent / 'dask')
        self.log_dir.mkdir(parents=True, exist_ok=True)
        commands = {
            'scheduler': [dask, 'scheduler', '--host', '127.0.0.1', '--port', str(port), '--no-dashboard'],
            'worker': [
                dask,
                'worker',
                self.address,
                '--nworkers',
                str(self.n_workers),
                '--nthreads',
                '1',
                '--no-dashboard',
                '--host',
                '127.0.0.1',
            ],
        }
        try:
            for name, cmd in commands.items():
                with open(self.log_dir / f'{name}.log', 'w') as log:
                    # own session: stopping it stops its children (the worker processes of the nannies)
                    self._procs.append(
                        subprocess.Popen(
                            cmd,
                            stdout=log,
                            stderr=subprocess.STDOUT,
                            cwd=self.log_dir,
                            start_new_session=True,
                            env={**os.environ, **dask_environment(self.worker_config)},
                        )
                    )
            deadline = time.monotonic() + 60
            while self.client is None:
                try:
                    self.client = Client(self.address, timeout=5, set_as_default=False)
                except OSError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.5)
            self.client.wait_for_workers(self.n_workers, timeout=120)
        except BaseException:
            self.__exit__()
            raise
        return self

    def worker_pids(self) -> dict[str, int]:
        """Worker address -> process id."""
        assert self.client is not None  # connected in __enter__
        return self.client.run(os.getpid)

    def __exit__(self, *exc) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        for proc in reversed(self._procs):  # workers first, then the scheduler
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        self._procs = []
