"""``tsmc bench campaign``: throughput and cost of campaigns, beside their ceilings, in one run.

Rows (written as the section "Campaigns" at the end of ``docs/BENCHMARKS.md``; the rest of the
file is kept):

1. throughput of the same runs (``--runs``, default 24 runs of 8 s sim time: 3 controllers x 8
   seeds with a random Kt) three ways, each pool started and warmed up (one run per worker)
   before the clock starts:
   serial (this process, one after the other); a plain ``concurrent.futures``
   ``ProcessPoolExecutor`` (the ceiling: no scheduler, no store; its processes get one BLAS
   thread each, as Dask's workers do); the campaign engine on an
   embedded ``LocalCluster`` with the campaign loop (results written to a sqlite store as they
   arrive). Ratio local cluster / pool; target >= 0.95. The three run ``--repeat`` times in an
   order rotated each repetition; medians.
2. start-up (``open_engine('local')`` until the client is connected) and shutdown of the
   embedded cluster, ``--repeat`` times.
3. resident memory of the client process (which hosts the scheduler) and of each worker.
4. a campaign of the paper scenario (8 pi s per run; ``--paper-runs``, default 102 = 3 x 34
   seeds) through ``tsmc campaign`` itself (a child process, store, CSV and report included);
   the wall time of 1000 runs is extrapolated from it linearly (said so in the table).

Both pools get ``--workers`` processes (default: the number of cores). DDS stays on loopback in
every process (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``); the cluster binds 127.0.0.1.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from tsmc_ros.tools.bench import report
from tsmc_ros.tools.bench.report import DEFAULT_OUT, check_out

SECTION = '## Campaigns'
# distributed.nanny.pre-spawn-environ: what every Dask worker process starts with
_ONE_THREAD = {'OMP_NUM_THREADS': '1', 'MKL_NUM_THREADS': '1', 'OPENBLAS_NUM_THREADS': '1',
               'MALLOC_TRIM_THRESHOLD_': '65536'}


def _runs(n: int, duration: float, name: str = 'bench') -> list[Any]:
    from tsmc_ros.tools.campaign.cli import build_runs
    from tsmc_ros.tools.campaign.spec import spec_from_dict

    seeds = max(1, math.ceil(n / 3))
    spec = spec_from_dict({'name': name, 'duration': duration,
                           'controllers': ['tsmc', 'lsmc', 'pd'], 'seeds': seeds,
                           'random': {'plant.torque_constant': {
                               'dist': 'uniform', 'low': 0.054, 'high': 0.066}}}, '<bench>')
    return build_runs(spec)[:n]


def _serial(runs: list[Any]) -> float:
    from tsmc_ros.tools.campaign.runner import execute
    execute(runs[0])                                    # warm-up (imports, PyBullet)
    t0 = time.perf_counter()
    for r in runs:
        execute(r)
    return time.perf_counter() - t0


def _pool(runs: list[Any], workers: int) -> float:
    from tsmc_ros.tools.campaign.runner import execute
    import multiprocessing
    # As Dask's nannies do for their workers: one BLAS / OpenMP thread per process (else each
    # process may start a BLAS thread per core and two processes oversubscribe two cores).
    saved = {k: os.environ.get(k) for k in _ONE_THREAD}
    os.environ.update(_ONE_THREAD)
    try:
        # spawn, as Dask's workers: no fork of a process with threads, the same imports
        ex = ProcessPoolExecutor(max_workers=workers,
                                 mp_context=multiprocessing.get_context('spawn'))
        for f in [ex.submit(execute, runs[0]) for _ in range(2 * workers)]:
            f.result()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    with ex:
        t0 = time.perf_counter()
        for f in as_completed([ex.submit(execute, r) for r in runs]):
            f.result()
        return time.perf_counter() - t0


def _cluster(runs: list[Any], workers: int, store_dir: Path) -> dict[str, Any]:
    from tsmc_ros.tools.campaign.engine import open_engine
    from tsmc_ros.tools.campaign.runner import execute, index_columns
    from tsmc_ros.tools.campaign.store import Store
    from tsmc_ros.tools.campaign.cli import row_of

    import psutil
    out: dict[str, Any] = {}
    with open_engine('local', workers=workers) as eng:
        out['start_s'] = eng.stats.start_s
        eng.map(execute, [runs[0]] * eng.workers)       # warm-up: one run per worker
        store_dir.mkdir(parents=True, exist_ok=True)
        with Store.open(store_dir, '{"bench": %d}' % time.monotonic_ns(), [],
                        index_columns(('joint1', 'joint2', 'joint3'))) as store:
            t0 = time.perf_counter()
            for run, res in eng.map_unordered(execute, runs):
                store.insert(row_of(run, res))
            out['wall_s'] = time.perf_counter() - t0
        out['client_mb'] = psutil.Process().memory_info().rss / 1e6
        out['worker_mb'] = sorted(eng.memory().values())
    out['shutdown_s'] = eng.stats.shutdown_s
    return out


def _paper_campaign(n: int, workers: int, work: Path) -> dict[str, Any]:
    seeds = max(1, math.ceil(n / 3))
    spec = work / 'paper.yaml'
    spec.write_text(f'name: paper-scenario\nduration: {8 * math.pi!r}\n'
                    f'controllers: [tsmc, lsmc, pd]\nseeds: {seeds}\n'
                    'random:\n  plant.torque_constant: {dist: uniform, low: 0.054, high: 0.066}\n'
                    '  plant.motor_coulomb: {dist: loguniform, low: 0.005, high: 0.02}\n')
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', MPLBACKEND='Agg')
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, '-m', 'tsmc_ros.cli', 'campaign', str(spec), '--out',
                          str(work / 'paper'), '--quiet', '--workers', str(workers)],
                         env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f'paper campaign failed ({res.returncode}): {res.stderr[-1500:]}')
    return {'runs': 3 * seeds, 'wall_s': wall}


def _cpu_busy() -> tuple[float, float]:
    with open('/proc/stat') as fh:
        v = [float(x) for x in fh.readline().split()[1:]]
    idle = v[3] + v[4]
    return sum(v), idle


def measure(args: argparse.Namespace) -> dict[str, Any]:
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_STATIC_PEERS', None)
    workers = args.workers or os.cpu_count() or 1
    runs = _runs(args.runs, args.duration)
    res: dict[str, Any] = {'workers': workers, 'runs': len(runs), 'duration': args.duration,
                           'serial': [], 'pool': [], 'cluster': []}
    c0 = _cpu_busy()
    with tempfile.TemporaryDirectory(prefix='tsmc_bench_campaign_') as tmp:
        work = Path(tmp)
        jobs = {'serial': lambda i: _serial(runs), 'pool': lambda i: _pool(runs, workers),
                'cluster': lambda i: _cluster(runs, workers, work / f'store{i}')}
        order = list(jobs)
        for i in range(args.repeat):
            # rotate the order every repetition: load drifting on a shared machine hits all three
            now = order[i % 3:] + order[:i % 3]
            print(f'[bench campaign] repetition {i + 1}/{args.repeat}: {", ".join(now)}; '
                  f'{len(runs)} runs of {args.duration:g} s', flush=True)
            for name in now:
                res[name].append(jobs[name](i))
        if args.paper_runs > 0:
            print(f'[bench campaign] tsmc campaign: {args.paper_runs} runs of 8 pi s', flush=True)
            res['paper'] = _paper_campaign(args.paper_runs, workers, work)
    c1 = _cpu_busy()
    total = c1[0] - c0[0]
    res['busy'] = 1.0 - (c1[1] - c0[1]) / total if total > 0 else math.nan
    return res


def render(res: dict[str, Any], started: datetime, wall: float) -> str:
    n, w = res['runs'], res['workers']
    pool = statistics.median(res['pool'])
    cl = statistics.median(c['wall_s'] for c in res['cluster'])
    serial = statistics.median(res['serial'])
    thr = {k: n / v for k, v in (('serial', serial), ('pool', pool), ('cluster', cl))}
    # ratio per repetition (pool and cluster measured next to each other), then the median
    ratios = [p / c['wall_s'] for p, c in zip(res['pool'], res['cluster'])]
    ratio = statistics.median(ratios)
    starts = [c['start_s'] for c in res['cluster']]
    stops = [c['shutdown_s'] for c in res['cluster']]
    workers_mb = [m for c in res['cluster'] for m in c['worker_mb']]
    lines = [SECTION, '',
             f'`tsmc bench campaign` ({started:%Y-%m-%d %H:%M} UTC, {wall:.0f} s, '
             f'{os.cpu_count()} cores, {platform.node()}; the machine was '
             f'{100 * res["busy"]:.0f} % busy over the run, other work included). '
             f'{n} in-process runs of {res["duration"]:g} s sim time (tsmc, lsmc, pd x seeds, '
             f'random Kt), {w} worker processes; medians of {len(res["pool"])} repetitions '
             '(serial, pool, cluster, in an order rotated each repetition), each pool warmed up '
             '(one run per worker) first.', '',
             '| measurement | unit | value | ceiling | target | verdict |', '|---|---|---|---|---|---|',
             f'| serial (one process, no Dask) | runs/s | {thr["serial"]:.3g} | | | |',
             f'| ProcessPoolExecutor, {w} processes | runs/s | {thr["pool"]:.3g} | | | |',
             f'| campaign engine, LocalCluster of {w} workers, results into sqlite | runs/s | '
             f'{thr["cluster"]:.3g} | {thr["pool"]:.3g} (pool) | | |',
             f'| local cluster / pool (median of the repetitions\' ratios; range '
             f'{min(ratios):.3f}-{max(ratios):.3f}) | ratio | {ratio:.3f} | 1 | >= 0.95 | '
             f'{"met" if ratio >= 0.95 else "missed"} |',
             f'| pool / serial ({w} at once) | ratio | {thr["pool"] / thr["serial"]:.2f} | {w} | | |',
             f'| local cluster: start-up (until the client is connected) | s | '
             f'{statistics.median(starts):.2f} (min {min(starts):.2f}, max {max(starts):.2f}) | | | |',
             f'| local cluster: shutdown | s | {statistics.median(stops):.2f} '
             f'(min {min(stops):.2f}, max {max(stops):.2f}) | | | |',
             f'| RSS: client process (scheduler inside) | MB | '
             f'{statistics.median(c["client_mb"] for c in res["cluster"]):.0f} | | | |',
             f'| RSS: each worker after the runs | MB | {statistics.median(workers_mb):.0f} '
             f'(min {min(workers_mb):.0f}, max {max(workers_mb):.0f}) | | | |']
    if 'paper' in res:
        p = res['paper']
        per = p['wall_s'] / p['runs']
        lines += [f'| `tsmc campaign`, {p["runs"]} runs of the paper scenario (8 pi s), {w} '
                  f'workers, measured (start-up, store, CSV, report included) | s | '
                  f'{p["wall_s"]:.0f} | | | |',
                  f'| the same: 1000 runs, extrapolated linearly from the measured '
                  f'{p["runs"]} | min | {1000 * per / 60:.1f} | | | |']
    lines += ['', 'The pool is the ceiling: the same task function (`runner.execute`: one fresh '
              'plant and controller per run, indices only) with no scheduler and no store. The '
              'cluster row is the campaign loop itself: `open_engine` + `map_unordered` + one '
              'sqlite transaction per result.', '']
    return '\n'.join(lines)


def with_section(text: str, path: Path) -> str:
    """``text`` (a new BENCHMARKS.md) with the "Campaigns" section of ``path`` kept."""
    return report.keep_sections(text, path, (SECTION,))


def write_section(section: str, path: Path) -> None:
    """Replace (or append) the "Campaigns" section of ``path``."""
    report.write_section(path, SECTION, section)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='tsmc bench campaign', description=__doc__.split('\n\n')[0])
    ap.add_argument('--runs', type=int, default=24, help='runs of the throughput rows')
    ap.add_argument('--duration', type=float, default=8.0, help='sim s per throughput run')
    ap.add_argument('--repeat', type=int, default=3, help='repetitions of serial, pool, cluster')
    ap.add_argument('--workers', type=int, default=None, help='processes (default: cores)')
    ap.add_argument('--paper-runs', type=int, default=102,
                    help='runs of the 8 pi s campaign (0 = skip)')
    ap.add_argument('--out', type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    if args.runs < 1 or args.repeat < 1 or not (args.duration > 0) or args.paper_runs < 0 or \
            (args.workers is not None and args.workers < 1):
        ap.error('--runs, --repeat, --workers >= 1, --duration > 0, --paper-runs >= 0')
    check_out(ap, args.out)
    started = datetime.now(timezone.utc)
    t0 = time.perf_counter()
    res = measure(args)
    text = render(res, started, time.perf_counter() - t0)
    print(text)
    write_section(text, args.out)
    print(f'wrote the "{SECTION[3:]}" section of {args.out}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
