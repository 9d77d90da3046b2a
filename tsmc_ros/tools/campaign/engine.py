"""Where campaign tasks run: one process (serial), an embedded Dask ``LocalCluster``, or an
existing Dask cluster. The only module of the package that imports dask.

Library use (the campaign CLI and the tuner use exactly this)::

    from tsmc_ros.tools.campaign.engine import open_engine

    with open_engine('local', workers=2) as eng:            # or 'serial', or
        for item, result in eng.map_unordered(fn, items):   # open_engine('remote',
            ...                                              #   scheduler='tcp://host:8786')
        results = eng.map(fn, items)                         # ordered batch, same semantics

``fn`` must be importable by the workers (a module-level function) and ``items`` picklable.
``result`` is ``fn(item)``; if ``fn`` raised, it is the exception instance; if the task was lost
with its worker more often than Dask retries (``distributed.scheduler.allowed-failures``, 3), it
is a :class:`~tsmc_ros.errors.WorkerLostError`. Nothing is raised out of the loop for a task.

Embedded cluster: worker processes (a nanny each, which restarts a worker that dies; its tasks
are then redone elsewhere), one thread per worker, scheduler, workers and nannies on 127.0.0.1,
no dashboard unless ``dashboard=True`` (then ``127.0.0.1:8787``, or a free port), no worker
dashboards. Worker processes get ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. Tasks are
submitted in a window of ``4 x threads`` so that an interrupted client loses only those in
flight and the scheduler holds few tasks at once.

A script that opens a local engine needs an ``if __name__ == '__main__':`` guard (the workers
are spawned processes that import the main module).
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Protocol

from tsmc_ros.errors import ParameterError, WorkerLostError

ENGINES = ('local', 'serial', 'remote')
LOOPBACK = '127.0.0.1'


class Engine(Protocol):
    """What :func:`open_engine` yields."""

    kind: str
    workers: int           # task slots (threads over all workers)
    address: str           # scheduler address ('' for serial)

    def map_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any]
                      ) -> Iterator[tuple[Any, Any]]: ...

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> list[Any]: ...


@dataclass
class EngineStats:
    """Timings and counters of an engine, filled as it runs."""

    start_s: float = 0.0                 # s to start (cluster + client connected)
    shutdown_s: float = 0.0              # s to close
    lost: int = 0                        # tasks lost with their worker (after retries)
    extra: dict[str, Any] = field(default_factory=dict)


class SerialEngine:
    """Every task in this process, one after the other (debugging; no Dask)."""

    kind = 'serial'
    address = ''

    def __init__(self) -> None:
        self.workers = 1
        self.stats = EngineStats()

    def map_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any]
                      ) -> Iterator[tuple[Any, Any]]:
        for item in items:
            try:
                res = fn(item)
            except Exception as exc:        # noqa: BLE001 (reported as the task's result)
                res = exc
            yield item, res

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> list[Any]:
        return [res for _, res in self.map_unordered(fn, items)]


class DaskEngine:
    """Tasks on a Dask cluster through ``client`` (see the module docstring)."""

    def __init__(self, kind: str, client: Any) -> None:
        self.kind, self.client = kind, client
        self.address = str(client.scheduler.address)
        self.stats = EngineStats()

    @property
    def workers(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def map_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any],
                      window: int | None = None) -> Iterator[tuple[Any, Any]]:
        for _, item, res in self._map_indexed(fn, items, window):
            yield item, res

    def map(self, fn: Callable[[Any], Any], items: Iterable[Any]) -> list[Any]:
        items = list(items)
        out: list[Any] = [None] * len(items)
        for i, _, res in self._map_indexed(fn, items, None):
            out[i] = res
        return out

    def _map_indexed(self, fn: Callable[[Any], Any], items: Iterable[Any],
                     window: int | None) -> Iterator[tuple[int, Any, Any]]:
        from distributed import as_completed
        from distributed.client import FutureCancelledError
        from distributed.scheduler import KilledWorker

        it = iter(enumerate(items))
        width = window or 4 * self.workers
        pending: dict[Any, tuple[int, Any]] = {}

        def submit(ac: Any | None) -> Any | None:
            try:
                i, item = next(it)
            except StopIteration:
                return ac
            # pure=False: every task runs even if two items are equal; the key names the index.
            fut = self.client.submit(fn, item, pure=False, key=f'{_name(fn)}-{i}-{os.getpid()}'
                                     f'-{time.monotonic_ns()}')
            pending[fut] = (i, item)
            if ac is None:
                return as_completed([fut])
            ac.add(fut)
            return ac

        ac = None
        for _ in range(width):
            ac = submit(ac)
        if ac is None:
            return
        try:
            for fut in ac:
                i, item = pending.pop(fut)
                try:
                    res = fut.result()
                except KilledWorker as exc:
                    self.stats.lost += 1
                    res = WorkerLostError(f'task lost with its worker too often: {exc}')
                except (FutureCancelledError, OSError) as exc:
                    self.stats.lost += 1
                    res = WorkerLostError(f'task lost: {type(exc).__name__}: {exc}')
                except Exception as exc:     # noqa: BLE001 (fn raised: reported as its result)
                    res = exc
                fut.release()
                submit(ac)
                yield i, item, res
        finally:
            if pending:                      # interrupted: drop what is in flight
                self.client.cancel(list(pending), force=True)
                pending.clear()

    def memory(self) -> dict[str, float]:
        """Resident memory (MB) of each worker process, by worker address."""
        return {addr: mb for addr, mb in self.client.run(_rss_mb).items()}


def _name(fn: Callable[..., Any]) -> str:
    return getattr(fn, '__name__', 'task')


def _rss_mb() -> float:
    import psutil
    return psutil.Process().memory_info().rss / 1e6


def _loopback_env() -> dict[str, str]:
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_STATIC_PEERS', None)
    return {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}


def add_engine_options(ap: argparse.ArgumentParser) -> None:
    """``--engine``, ``--workers``, ``--scheduler``: the same options for every tool that spreads
    runs (campaign, tune, verdict); :func:`engine_kind` reads them back."""
    ap.add_argument('--engine', choices=('local', 'serial'), default='local',
                    help='local: embedded Dask LocalCluster (default); serial: this process')
    ap.add_argument('--scheduler', default=None, metavar='tcp://HOST:PORT',
                    help='run on the existing Dask cluster of this scheduler')
    ap.add_argument('--workers', type=int, default=None,
                    help='worker processes of the local cluster (default: the number of cores)')


RUNNERS = ('batch', 'single')        # --runner: see tsmc_ros.tools.campaign.runner
MAX_BATCH = 256          # runs per task at most (default sizing)
# default sizing: about this many tasks per task slot. A batched step has a fixed cost
# whatever the chunk's size (~1 ms in numpy, measured: the 1002-run Monte Carlo took 2 min 35 s
# with four per slot and 2 min 18 s with two; 50-100 us compiled), so fewer, larger chunks are
# cheaper.
TASKS_PER_WORKER = 2


def add_runner_options(ap: argparse.ArgumentParser) -> None:
    """``--runner {batch,single}`` and ``--batch-size N``: the same options for campaign, tune
    and verdict (read back as ``args.runner`` and ``args.batch_size``)."""
    ap.add_argument('--runner', choices=RUNNERS, default='batch',
                    help='batch: each engine task simulates a chunk of runs together '
                         '(execute_batch; default); single: one task per run (execute)')
    ap.add_argument('--batch-size', type=_positive_int, default=None, metavar='N',
                    help='runs per task with --runner batch (default: ceil(pending / '
                         f'({TASKS_PER_WORKER} x workers)), at most {MAX_BATCH})')


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r}: expected an integer >= 1') from None
    if n < 1:
        raise argparse.ArgumentTypeError(f'{n}: must be >= 1')
    return n


def batch_size_for(pending: int, workers: int, batch_size: int | None = None) -> int:
    """``batch_size`` if given, else ceil(pending / (2 x workers)) capped at 256 (at least 1):
    every task slot gets about two chunks, so a slow chunk does not idle the others for long and
    an interrupted client loses little."""
    if batch_size is not None:
        return max(1, int(batch_size))
    return max(1, min(MAX_BATCH, math.ceil(pending / (TASKS_PER_WORKER * max(1, workers)))))


def engine_kind(args: argparse.Namespace) -> str:
    """'remote' with ``--scheduler``, else ``--engine``; ParameterError if both are given."""
    if args.scheduler and args.engine == 'serial':
        raise ParameterError('--engine serial and --scheduler exclude each other: pick one')
    return 'remote' if args.scheduler else args.engine


@contextmanager
def open_engine(kind: str = 'local', *, workers: int | None = None, scheduler: str | None = None,
                dashboard: bool = False, quiet: bool = True) -> Iterator[Engine]:
    """An engine for the duration of the ``with`` block (cluster and client closed after).

    ``kind``: 'serial' (this process), 'local' (an embedded LocalCluster of ``workers`` worker
    processes, default the number of cores) or 'remote' (the cluster at ``scheduler``, e.g.
    ``tcp://10.0.0.5:8786``; ``workers`` is ignored: the cluster has what it has).
    """
    if kind not in ENGINES:
        raise ParameterError(f'engine {kind!r}: one of {", ".join(ENGINES)}')
    if workers is not None and workers < 1:
        raise ParameterError(f'workers = {workers}: must be >= 1')
    if kind == 'serial':
        yield SerialEngine()
        return
    t0 = time.perf_counter()
    env = _loopback_env()
    from distributed import Client, LocalCluster

    # quiet: Dask logs only what kills it (a worker's heartbeat racing the shutdown logs a
    # CommClosedError traceback at ERROR level; run errors are in the store anyway)
    level = logging.CRITICAL if quiet else logging.WARNING
    cluster = None
    if kind == 'local':
        n = workers or os.cpu_count() or 1
        # The scheduler serves HTTP (/health, /metrics) even without a dashboard, by default
        # on port 8787: pin it to loopback and, without --dashboard, to a free port.
        http = f'{LOOPBACK}:8787' if dashboard else f'{LOOPBACK}:0'
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host=LOOPBACK,
                               dashboard_address=http if dashboard else None,
                               scheduler_kwargs={'dashboard': dashboard, 'dashboard_address': http},
                               worker_dashboard_address=None, silence_logs=level, env=env)
        client = Client(cluster)
    else:
        if not scheduler:
            raise ParameterError('engine remote needs a scheduler address (tcp://HOST:PORT)')
        for name in ('distributed.client', 'distributed.comm', 'distributed.batched'):
            logging.getLogger(name).setLevel(level)
        try:
            client = Client(scheduler, timeout=30)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ParameterError(f'--scheduler {scheduler}: cannot connect: '
                                 f'{type(exc).__name__}: {exc}') from None
    eng = DaskEngine(kind, client)
    eng.stats.start_s = time.perf_counter() - t0
    try:
        yield eng
    finally:
        t1 = time.perf_counter()
        try:
            client.close()
            if cluster is not None:
                cluster.close()
        finally:
            eng.stats.shutdown_s = time.perf_counter() - t1
