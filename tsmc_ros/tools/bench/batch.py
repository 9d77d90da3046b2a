"""``tsmc bench batch``: throughput of the batched backend on one core, beside the single-run
path measured in the same run.

Rows (printed, and written as the section "Batched runs" of ``docs/BENCHMARKS.md``; the rest of
the file is kept):

1. the single-run PyBullet path (``run_indices``, ``--single-runs`` runs one after the other):
   runs/s; the baseline of the ratios;
2. ``run_indices_batch`` for B = 1, 10, 100, 1000 (``--sizes``): runs/s (set-up included: the
   URDF read, the laws built; not the one-time load of the compiled kernels, printed apart),
   the ratio to row 1 (target >= 20 at B >= 100) and the peak memory
   per run of the batch (tracemalloc, numpy's allocations included, in a separate short run:
   tracing slows every allocation);

all on TSMC runs of ``--duration`` s sim time on Monte Carlo plants of the verdict's model
(payload, Kt per joint, encoder noise, current lag), one process, one BLAS thread. Each row runs
``--repeat`` times; medians and ranges. The load average before and after is printed beside.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import tracemalloc
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from tsmc_ros.tools.bench.report import DEFAULT_OUT, ITEM_SECTIONS, check_out, write_section

SECTION = ITEM_SECTIONS[2]        # '## Batched runs'
TARGET = 20.0                     # x the single-run throughput per core, at B >= 100


def _runs(count: int) -> list[Any]:
    import numpy as np
    from sim_driver.plant import PlantParams
    from tsmc_ros.tools.batch import BatchRun
    rng = np.random.default_rng(2026)
    return [BatchRun(PlantParams(payload_mass=float(rng.uniform(0.0, 1.0)),
                                 torque_constant=tuple(rng.uniform(0.048, 0.072, 3)),
                                 encoder_noise=float(rng.uniform(0.0, 2.6e-4)),
                                 current_lag=float(rng.uniform(0.0, 1e-3))), {}, s)
            for s in range(count)]


def _single(runs: list[Any], duration: float) -> float:
    from tsmc_ros.tools.inprocess import run_indices
    t0 = time.perf_counter()
    for r in runs:
        run_indices('tsmc', duration, plant_params=r.plant, seed=r.seed)
    return len(runs) / (time.perf_counter() - t0)


def _batched(runs: list[Any], duration: float) -> float:
    """runs/s of one batch (timed without tracemalloc, which slows every allocation)."""
    from tsmc_ros.tools.batch import run_indices_batch
    t0 = time.perf_counter()
    out = run_indices_batch('tsmc', duration, runs)
    wall = time.perf_counter() - t0
    bad = [o for o in out if isinstance(o, Exception)]
    if bad:
        raise RuntimeError(f'{len(bad)} batched runs failed: {bad[0]}')
    return len(runs) / wall


def _memory(runs: list[Any], duration: float) -> float:
    """Peak bytes allocated per run while a batch runs (tracemalloc: numpy's included)."""
    from tsmc_ros.tools.batch import run_indices_batch
    tracemalloc.start()
    run_indices_batch('tsmc', duration, runs)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / len(runs)


def _med(xs: list[float]) -> tuple[float, float, float]:
    return statistics.median(xs), min(xs), max(xs)


def measure(args: argparse.Namespace) -> dict[str, Any]:
    load0 = os.getloadavg()
    # The compiled kernels load (or, on a fresh checkout, compile) at their first call in a
    # process: a one-time cost, timed here and kept out of the rows.
    t0 = time.perf_counter()
    _batched(_runs(1), 0.002)
    warmup = time.perf_counter() - t0
    single = [_single(_runs(args.single_runs), args.duration) for _ in range(args.repeat)]
    rows = []
    for B in args.sizes:
        rate = [_batched(_runs(B), args.duration) for _ in range(args.repeat)]
        rows.append((B, rate, _memory(_runs(B), min(args.duration, 0.05))))
    return {'single': single, 'rows': rows, 'load': (load0, os.getloadavg()), 'warmup': warmup}


def render(res: dict[str, Any], args: argparse.Namespace, started: datetime,
           wall: float) -> str:
    s_med, s_lo, s_hi = _med(res['single'])
    (l0, _, _), (l1, _, _) = res['load']
    lines = [SECTION, '',
             f'`tsmc bench batch --duration {args.duration:g} --repeat {args.repeat}`, '
             f'{started:%Y-%m-%d %H:%M} UTC, {wall:.0f} s, one process; TSMC on Monte Carlo '
             f'plants; load average {l0:.2f} before, {l1:.2f} after. Medians of {args.repeat} '
             '(range).', '',
             '| row | runs/s | ratio to single | target | memory per run |',
             '|---|---|---|---|---|',
             f'| single-run PyBullet path ({args.single_runs} runs) | {s_med:.2f} '
             f'({s_lo:.2f}-{s_hi:.2f}) | 1 | | |']
    for B, rate, mem in res['rows']:
        m, lo, hi = _med(rate)
        target = f'>= {TARGET:g}: {"met" if lo / s_med >= TARGET else "not met"}' \
            if B >= 100 else ''
        lines.append(f'| batched, B = {B} | {m:.2f} ({lo:.2f}-{hi:.2f}) | {m / s_med:.1f} '
                     f'({lo / s_med:.1f}-{hi / s_med:.1f}) | {target} | '
                     f'{mem / 1024:.0f} KiB |')
    lines += ['', 'A target is "met" only if the lowest repetition meets it. Before the rows, the '
              f'first batched call of the process took {res["warmup"]:.2f} s (the compiled '
              'kernels loaded from `__pycache__`, or compiled on a fresh checkout): once per '
              'process, not in the rows.', '']
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='tsmc bench batch', description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=1.0, help='sim s per run')
    ap.add_argument('--sizes', type=int, nargs='+', default=[1, 10, 100, 1000],
                    help='batch sizes B')
    ap.add_argument('--single-runs', type=int, default=5, help='runs of the single-run row')
    ap.add_argument('--repeat', type=int, default=3)
    ap.add_argument('--out', type=Path, default=DEFAULT_OUT)
    ap.add_argument('--no-write', action='store_true', help='print only')
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    if not (args.duration > 0) or args.repeat < 1 or args.single_runs < 1 or \
            any(b < 1 for b in args.sizes):
        ap.error('--duration > 0, --repeat, --single-runs and every --sizes >= 1')
    if not args.no_write:
        check_out(ap, args.out)
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    started = datetime.now(timezone.utc)
    t0 = time.perf_counter()
    res = measure(args)
    text = render(res, args, started, time.perf_counter() - t0)
    print(text)
    if not args.no_write:
        write_section(args.out, SECTION, text)
        print(f'wrote the "{SECTION[3:]}" section of {args.out}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
