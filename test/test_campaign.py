"""``tsmc campaign`` on real Dask: serial == embedded LocalCluster == a separate cluster started
here with the ``dask scheduler`` / ``dask worker`` CLIs == ``inprocess.run`` called directly;
``--runner batch`` at any ``--batch-size`` == ``--runner single``; resume after SIGKILL of the
client (both runners); a worker killed mid-campaign; a diverging run (alone in its task, and
inside a batch); a chunk that fails as a whole; loopback-only sockets. Real processes, real
sqlite; runs of a fraction of a second to a few seconds."""
from __future__ import annotations

import csv
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import psutil
import pytest

from conftest import assert_rows_agree, tsmc_cmd
from tsmc_ros.errors import WorkerLostError
from tsmc_ros.tools import batch as batch_mod, inprocess
from tsmc_ros.tools.campaign import cli
from tsmc_ros.tools.campaign.resolve import resolve_run
from tsmc_ros.tools.campaign.runner import batch_chunks
from tsmc_ros.tools.campaign.spec import load_spec

SPEC_A = """\
name: equal
duration: 0.3
controllers: [tsmc, lsmc, pd]
seeds: 2
grid:
  plant.payload_mass: [0.0, 0.5]
random:
  plant.torque_constant: {dist: uniform, low: 0.054, high: 0.066}
"""
# Long enough (12 runs of ~0.2 s) to kill something in the middle of it.
SPEC_B = """\
name: long
duration: 2.0
controllers: [tsmc, lsmc, pd]
seeds: 4
random:
  plant.motor_coulomb: {dist: loguniform, low: 0.005, high: 0.02}
"""
SPEC_DIVERGE = """\
name: diverge
duration: 0.3
controllers: [tsmc, pd]
seeds: 2
grid:
  plant.torque_constant: [0.0603, 1.0e307]   # G Kt overflows: non-finite acceleration
"""
# Two controllers x 9 seeds: groups of 9 runs per batch key, so --batch-size 1, 7 (5 + 4) and
# 64 (9) cut them differently.
SPEC_BATCH = """\
name: batches
duration: 0.3
controllers: [tsmc, pd]
seeds: 9
random:
  plant.torque_constant: {dist: uniform, low: 0.054, high: 0.066}
"""
LOOPBACK = ('127.0.0.1', '::1')


def _env() -> dict[str, str]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
               MPLBACKEND='Agg')
    env.pop('ROS_STATIC_PEERS', None)
    return env


def _campaign(spec: Path, out: Path, *extra: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(tsmc_cmd('campaign', str(spec), '--out', str(out), '--quiet', *extra),
                          env=_env(), capture_output=True, text=True, timeout=timeout)


def _rows(out: Path) -> dict[str, dict[str, str]]:
    """runs.csv by run_id, without the wall time (the only column that may differ)."""
    with (out / 'runs.csv').open() as fh:
        return {r['run_id']: {k: v for k, v in r.items() if k != 'wall_s'}
                for r in csv.DictReader(fh)}


def _count(out: Path) -> int:
    db = out / 'campaign.sqlite'
    if not db.exists():
        return 0
    try:
        con = sqlite3.connect(f'file:{db}?mode=ro', uri=True, timeout=5)
        try:
            return int(con.execute('SELECT COUNT(*) FROM runs').fetchone()[0])
        finally:
            con.close()
    except sqlite3.OperationalError:      # created but the table not yet committed
        return 0


def _wait(cond, timeout: float, what: str, proc: subprocess.Popen | None = None) -> None:  # type: ignore[no-untyped-def,type-arg]
    end = time.monotonic() + timeout
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f'{what}: the process exited with {proc.returncode}: '
                                 f'{proc.stdout.read() if proc.stdout else ""}')
        if time.monotonic() > end:
            raise AssertionError(f'timed out waiting for {what}')
        time.sleep(0.02)


def _sockets(pids: list[int]) -> list[tuple[int, str, object, object]]:
    out = []
    for pid in pids:
        try:
            conns = psutil.Process(pid).net_connections(kind='inet')
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        out += [(pid, c.status, c.laddr, c.raddr) for c in conns]
    return out


def _tree(pid: int) -> list[int]:
    try:
        p = psutil.Process(pid)
        return [pid] + [c.pid for c in p.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _workers_of(nanny_pid: int) -> list[psutil.Process]:
    """The worker process a nanny spawned (not multiprocessing's resource tracker)."""
    return [c for c in psutil.Process(nanny_pid).children()
            if 'spawn_main' in ' '.join(c.cmdline())]


def _assert_loopback(socks: list[tuple[int, str, object, object]]) -> None:
    for pid, status, laddr, raddr in socks:
        assert laddr.ip in LOOPBACK, (pid, status, laddr)           # type: ignore[attr-defined]
        if raddr:
            assert raddr.ip in LOOPBACK, (pid, status, raddr)       # type: ignore[attr-defined]


def _stop(procs: list[subprocess.Popen]) -> None:  # type: ignore[type-arg]
    for p in reversed(procs):
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in reversed(procs):
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)


@pytest.fixture(scope='module')
def specs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp('specs')
    out = {}
    for name, text in (('a', SPEC_A), ('b', SPEC_B), ('diverge', SPEC_DIVERGE),
                       ('batch', SPEC_BATCH)):
        out[name] = d / f'{name}.yaml'
        out[name].write_text(text)
    return out


@pytest.fixture(scope='module')
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, object]]:
    """A separate Dask cluster on 127.0.0.1, by the dask CLIs: a scheduler and two workers
    (one thread each, nanny, no dashboards)."""
    d = tmp_path_factory.mktemp('cluster')
    sched_file = d / 'scheduler.json'
    env = _env()
    procs: list[subprocess.Popen] = []  # type: ignore[type-arg]
    logs = [(d / f'{n}.log').open('w') for n in ('scheduler', 'worker0', 'worker1')]
    try:
        procs.append(subprocess.Popen(
            # --no-dashboard still serves /health and /metrics over HTTP, on every interface
            # unless --dashboard-address says otherwise
            [sys.executable, '-m', 'dask', 'scheduler', '--host', '127.0.0.1', '--port', '0',
             '--no-dashboard', '--dashboard-address', '127.0.0.1:0',
             '--scheduler-file', str(sched_file)],
            env=env, stdout=logs[0], stderr=subprocess.STDOUT))
        def scheduler_address() -> str | None:
            # dask writes the file in place: it exists (empty or partial) before it is whole
            try:
                return str(json.loads(sched_file.read_text())['address'])
            except (OSError, ValueError, KeyError):
                return None
        _wait(lambda: scheduler_address() is not None, 60, 'the scheduler file')
        address = scheduler_address()
        for i in (1, 2):
            procs.append(subprocess.Popen(
                [sys.executable, '-m', 'dask', 'worker', address, '--nthreads', '1',
                 '--nworkers', '1', '--host', '127.0.0.1', '--no-dashboard',
                 '--dashboard-address', '127.0.0.1:0'],
                env=env, stdout=logs[i], stderr=subprocess.STDOUT))
        from distributed import Client
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
        yield {'address': address, 'procs': procs}
    finally:
        _stop(procs)
        for fh in logs:
            fh.close()


@pytest.fixture(scope='module')
def reference(specs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
              ) -> dict[str, Path]:
    """Serial (no Dask) campaigns of A and B: the uninterrupted results."""
    d = tmp_path_factory.mktemp('serial')
    out = {}
    for name in ('a', 'b'):
        out[name] = d / name
        res = _campaign(specs[name], out[name], '--engine', 'serial', '--no-report')
        assert res.returncode == 0, res.stderr[-2000:]
    return out


def _independent_indices(run) -> dict[str, float]:  # type: ignore[no-untyped-def]
    """The paper's indices of ``run`` from inprocess.run's arrays, written out here: trapezoidal
    RMS over [0, Tf], max |e| over the last 2 s, max |u|."""
    data = inprocess.run(run.controller, run.duration, plant_params=run.plant,
                         controller_params=run.controller_params, seed=run.seed)
    t = data.stamp_ns * 1e-9
    tf = t[-1] - t[0]
    dt = np.diff(t)[:, None]

    def rms(x: np.ndarray) -> np.ndarray:
        return np.sqrt(np.sum(0.5 * (x[1:] ** 2 + x[:-1] ** 2) * dt, axis=0) / tf)
    e = data.q_d - data.y
    final = t >= t[-1] - 2.0 - 1e-12
    vals = {'L2e': rms(e), 'eF': np.abs(e[final]).max(axis=0), 'L2u': rms(data.u),
            'um': np.abs(data.u).max(axis=0)}
    return {f'{k}_joint{i + 1}': float(v[i]) for k, v in vals.items() for i in range(3)}


def test_serial_local_cluster_external_cluster_and_direct_runs_agree(
        specs: dict[str, Path], reference: dict[str, Path], cluster: dict[str, object],
        tmp_path: Path) -> None:
    serial = _rows(reference['a'])
    assert len(serial) == 12 and {r['status'] for r in serial.values()} == {'ok'}
    local = tmp_path / 'local'
    res = _campaign(specs['a'], local, '--workers', '2', '--no-report')
    assert res.returncode == 0, res.stderr[-2000:]
    remote = tmp_path / 'remote'
    res = _campaign(specs['a'], remote, '--scheduler', str(cluster['address']), '--no-report')
    assert res.returncode == 0, res.stderr[-2000:]
    assert _rows(local) == serial                   # bit for bit: floats as repr text
    assert _rows(remote) == serial
    spec = load_spec(specs['a'])
    for point in spec.points():
        for c in spec.controllers:
            for seed in spec.seeds:
                run = resolve_run(spec, c, seed, point)
                row = serial[run.run_id]
                for col, v in _independent_indices(run).items():
                    assert float(row[col]) == pytest.approx(v, rel=1e-12, abs=1e-15), col


@pytest.mark.parametrize('runner', ['batch', 'single'])
def test_client_sigkill_then_resume_equals_the_uninterrupted_campaign(
        specs: dict[str, Path], reference: dict[str, Path], tmp_path: Path, runner: str) -> None:
    out = tmp_path / 'killed'
    proc = subprocess.Popen(tsmc_cmd('campaign', str(specs['b']), '--out', str(out), '--quiet',
                                     '--workers', '2', '--dashboard', '--no-report',
                                     '--runner', runner),
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        _wait(lambda: _count(out) >= 2, 120, 'two stored runs', proc)
        tree = _tree(proc.pid)
        socks = _sockets(tree)
        # the client's scheduler and the dashboard, and the workers, listen on loopback only
        assert sum(s[1] == psutil.CONN_LISTEN for s in socks) >= 3, socks
        _assert_loopback(socks)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        stored = _count(out)
        assert 2 <= stored < 12
        # the worker processes of the killed client end by themselves
        gone, alive = psutil.wait_procs([psutil.Process(p) for p in tree[1:]
                                         if psutil.pid_exists(p)], timeout=60)
        for p in alive:
            p.kill()
        assert not alive, [p.pid for p in alive]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    # the resumed campaign runs only the runs without a row (--quiet off: its first line says)
    res = subprocess.run(tsmc_cmd('campaign', str(specs['b']), '--out', str(out), '--workers',
                                  '2', '--no-report', '--runner', runner),
                         env=_env(), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert f'12 runs ({stored} stored, {12 - stored} to run)' in res.stderr, res.stderr[-2000:]
    con = sqlite3.connect(out / 'campaign.sqlite')
    n, distinct = con.execute('SELECT COUNT(*), COUNT(DISTINCT run_id) FROM runs').fetchone()
    con.close()
    assert n == distinct == 12
    if runner == 'batch':                         # the reference ran on the batched default
        assert _rows(out) == _rows(reference['b'])
    else:
        assert_rows_agree(_rows(out), _rows(reference['b']))


def test_a_worker_killed_mid_campaign_is_replaced_and_nothing_is_lost(
        specs: dict[str, Path], reference: dict[str, Path], cluster: dict[str, object],
        tmp_path: Path) -> None:
    out = tmp_path / 'worker_killed'
    proc = subprocess.Popen(tsmc_cmd('campaign', str(specs['b']), '--out', str(out), '--quiet',
                                     '--scheduler', str(cluster['address']), '--no-report'),
                            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        _wait(lambda: _count(out) >= 2, 120, 'two stored runs', proc)
        nanny = cluster['procs'][1]                 # type: ignore[index]
        workers = _workers_of(nanny.pid)            # the worker process of that nanny
        assert len(workers) == 1
        workers[0].send_signal(signal.SIGKILL)
        killed_at = _count(out)
        assert proc.wait(240) == 0, proc.stdout.read() if proc.stdout else ''
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert killed_at < 12
    assert _rows(out) == _rows(reference['b'])
    # the nanny started a new worker process
    _wait(lambda: [w.pid for w in _workers_of(nanny.pid)] not in ([], [workers[0].pid]), 60,
          'a new worker')
    # the separate cluster, too, listens and talks on loopback only
    procs = [p.pid for p in cluster['procs']]       # type: ignore[attr-defined]
    socks = _sockets([q for p in procs for q in _tree(p)])
    assert sum(s[1] == psutil.CONN_LISTEN for s in socks) >= 5, socks   # scheduler, 2 x 2
    _assert_loopback(socks)


def test_a_diverging_run_is_stored_failed_and_the_others_are_fine(
        specs: dict[str, Path], cluster: dict[str, object], tmp_path: Path) -> None:
    out = tmp_path / 'diverge'
    res = _campaign(specs['diverge'], out, '--scheduler', str(cluster['address']))
    assert res.returncode == 1, res.stderr[-2000:]     # some runs failed
    rows = list(_rows(out).values())
    assert len(rows) == 8
    failed = [r for r in rows if r['status'] == 'failed']
    ok = [r for r in rows if r['status'] == 'ok']
    assert len(failed) == 4 and all(float(r['plant.torque_constant']) == 1e307 for r in failed)
    assert all('PlantDivergedError' in r['error'] and r['L2e_joint1'] == '' for r in failed)
    assert len(ok) == 4 and all(float(r['plant.torque_constant']) == 0.0603 for r in ok)
    spec = load_spec(specs['diverge'])
    for r in ok:
        run = resolve_run(spec, r['controller'], int(r['seed']),
                          {'plant.torque_constant': 0.0603})
        assert run.run_id == r['run_id']
        for col, v in _independent_indices(run).items():
            assert float(r[col]) == pytest.approx(v, rel=1e-12, abs=1e-15), col
    assert 'Failed runs' in (out / 'report.md').read_text()


def _serial(spec: Path, out: Path, *extra: str) -> int:
    """``tsmc campaign <spec file> --engine serial`` in this process (no Dask, no interpreter
    start)."""
    return cli.main([str(spec), '--out', str(out), '--quiet', '--no-report', '--engine', 'serial',
                     *extra])


@pytest.fixture(scope='module')
def single_batch(specs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """SPEC_BATCH run the single-run way: one execute task per run."""
    out = tmp_path_factory.mktemp('single') / 'batch'
    assert _serial(specs['batch'], out, '--runner', 'single') == 0
    return out


@pytest.fixture(scope='module')
def batch_default(specs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """SPEC_BATCH on the batched runner with its default chunks."""
    out = tmp_path_factory.mktemp('batched') / 'batch'
    assert _serial(specs['batch'], out) == 0
    return out


@pytest.mark.parametrize('size', ['1', '7', '64', None])
def test_every_batch_size_gives_the_rows_of_single_runs(
        specs: dict[str, Path], single_batch: Path, batch_default: Path, tmp_path: Path,
        size: str | None) -> None:
    """Every chunk size gives bit for bit the same rows (a run does not depend on its batch),
    and they agree with the single-run path's to BATCH_REL."""
    spec = load_spec(specs['batch'])
    runs = cli.build_runs(spec)
    if size is not None:                # the chunks really differ: 18 x 1, 5 + 4 per law, 9
        want = {'1': [1] * 18, '7': [5, 4, 5, 4], '64': [9, 9]}[size]
        assert [len(c) for c in batch_chunks(runs, int(size))] == want
    extra = ('--batch-size', size) if size is not None else ()
    assert _serial(specs['batch'], tmp_path / 'out', '--runner', 'batch', *extra) == 0
    rows = _rows(tmp_path / 'out')
    assert len(rows) == 18 and {r['status'] for r in rows.values()} == {'ok'}
    assert rows == _rows(batch_default)             # bit for bit (floats as repr text)
    assert_rows_agree(rows, _rows(single_batch))


def test_batches_on_an_external_cluster_give_the_serial_rows(
        specs: dict[str, Path], batch_default: Path, cluster: dict[str, object],
        tmp_path: Path) -> None:
    out = tmp_path / 'remote'
    res = _campaign(specs['batch'], out, '--scheduler', str(cluster['address']), '--runner',
                    'batch', '--batch-size', '7', '--no-report')
    assert res.returncode == 0, res.stderr[-2000:]
    assert _rows(out) == _rows(batch_default)


def test_a_diverging_run_inside_a_batch_leaves_its_neighbours_alone(
        specs: dict[str, Path], tmp_path: Path) -> None:
    spec = load_spec(specs['diverge'])
    runs = cli.build_runs(spec)
    chunks = batch_chunks(runs, 64)
    # one chunk per law, each holding both good runs and both diverging ones
    assert [sorted(runs[i].point['plant.torque_constant'] for i in c) for c in chunks] == \
        [[0.0603, 0.0603, 1e307, 1e307]] * 2
    assert _serial(specs['diverge'], tmp_path / 'batch', '--batch-size', '64') == 1
    assert _serial(specs['diverge'], tmp_path / 'single', '--runner', 'single') == 1
    batched, alone = _rows(tmp_path / 'batch'), _rows(tmp_path / 'single')
    assert len(batched) == 8
    assert_rows_agree(batched, alone)                # the same indices as when run alone
    failed = [r for r in batched.values() if r['status'] == 'failed']
    assert len(failed) == 4 and all(float(r['plant.torque_constant']) == 1e307 for r in failed)
    assert all('PlantDivergedError' in r['error'] and r['L2e_joint1'] == '' for r in failed)
    ok = [r for r in batched.values() if r['status'] == 'ok']
    assert len(ok) == 4 and all(float(r['L2e_joint1']) > 0 for r in ok)


def test_a_chunk_that_fails_as_a_whole_fails_or_loses_each_of_its_runs(
        specs: dict[str, Path], batch_default: Path, tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The batched backend raising for a whole chunk (a bug, memory) fails each of its runs with
    that error; a chunk lost with its worker stores none of its runs, and the rerun does them.
    The failures are injected into run_indices_batch; the rest is real."""
    spec = load_spec(specs['batch'])
    runs = cli.build_runs(spec)
    chunks = batch_chunks(runs, 5)                  # tsmc: 5 + 4, pd: 5 + 4
    first = {runs[i].seed for i in chunks[0]}       # tsmc seeds 0-4: raise
    lost = {runs[i].seed for i in chunks[3]}        # pd seeds 5-8: lost
    real = batch_mod.run_indices_batch

    def flaky(controller_type, duration, batch, reference='paper'):  # type: ignore[no-untyped-def]
        seeds = {r.seed for r in batch}
        if controller_type == 'tsmc' and seeds == first:
            raise MemoryError('no room for the batch')
        if controller_type == 'pd' and seeds == lost:
            raise WorkerLostError('task lost with its worker too often')
        return real(controller_type, duration, batch, reference)
    monkeypatch.setattr(batch_mod, 'run_indices_batch', flaky)
    out = tmp_path / 'out'
    assert _serial(specs['batch'], out, '--batch-size', '5') == 1
    rows = _rows(out)
    assert len(rows) == 18 - 4                       # the lost chunk's runs are not stored
    bad = [r for r in rows.values() if r['status'] == 'failed']
    assert sorted(int(r['seed']) for r in bad) == sorted(first)
    assert all(r['controller'] == 'tsmc' and r['error'] == 'MemoryError: no room for the batch'
               for r in bad)
    assert {k: v for k, v in rows.items() if v['status'] == 'ok'} == \
        {k: v for k, v in _rows(batch_default).items() if k in rows and k not in
         {r['run_id'] for r in bad}}
    monkeypatch.setattr(batch_mod, 'run_indices_batch', real)
    assert _serial(specs['batch'], out, '--batch-size', '5') == 1     # failed rows stay failed
    rows = _rows(out)
    assert len(rows) == 18
    assert {k: v for k, v in rows.items() if v['status'] == 'ok'} == \
        {k: v for k, v in _rows(batch_default).items() if int(v['seed']) not in first
         or v['controller'] != 'tsmc'}
