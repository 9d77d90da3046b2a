"""The main table of ``tsmc bench``: items 1-9, each repeated ``--repeat`` times in one fixed
order, every measured item next to its ceiling in the same repetition.

Each item's module measures it (parent side and the role its child runs) and turns the
repetitions into rows; this module runs them in order and collects the rows.
"""
from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Callable

from tsmc_ros.tools.bench import (bare_loop, closecost, composed, compute, inprocess, lockstep,
                                  memory, metrics, pingpong, realtime, recorder)
from tsmc_ros.tools.bench.common import BenchConfig, Runner
from tsmc_ros.tools.bench.stats import Rep, Row

# modules whose rows make the table, in table order (item 8, memory, comes from the runner;
# item 9 follows it)
ROW_ITEMS = (lockstep, composed, inprocess, realtime, recorder, compute, metrics)
AFTER_MEMORY = (closecost,)


class Bench:
    """One run of the suite: the runner of its children and the results of every repetition."""

    def __init__(self, cfg: BenchConfig, workdir: Path, env: dict[str, str],
                 log: Callable[[str], None]) -> None:
        self.cfg, self.workdir, self.log = cfg, workdir, log
        self.runner = Runner(cfg, workdir, env)
        self.reps: list[Rep] = []

    @property
    def mem(self) -> dict[str, list[float]]:
        return self.runner.mem

    def run(self) -> None:
        rn, cfg = self.runner, self.cfg
        for r in range(cfg.repeat):
            rep: dict[str, Any] = {}
            t0 = time.monotonic()
            self.log(f'repetition {r + 1}/{cfg.repeat}: ping-pong ceilings')
            for transport in pingpong.TRANSPORTS:
                rep[pingpong.key(transport)] = pingpong.measure(rn, r, transport)
            self.log('  lockstep, separate processes')
            rep['lockstep'] = lockstep.measure(rn, r)
            self.log(f'  the same with lockstep_busy_wait {cfg.busy_wait:g} s, and its ping-pong '
                     '(a lever, off)')
            rep['lockstep_busy'] = lockstep.measure(rn, r, cfg.busy_wait)
            rep['pingpong_busy'] = pingpong.measure(rn, r, 'cdr', cfg.busy_wait)
            self.log('  lockstep, composed')
            rep['composed'] = composed.measure(rn, r)
            self.log('  in-process backend')
            rep['inprocess'] = inprocess.measure(rn, r)
            self.log('  ping-pong ceilings (again, after the loops)')
            for transport in pingpong.TRANSPORTS:
                rep[pingpong.key(transport, True)] = pingpong.measure(rn, r + 1000, transport)
            self.log('  compute per sample')
            rep['compute'] = compute.measure(rn, r)
            self.log(f'  bare absolute-deadline loop, {cfg.bare_duration:g} s')
            rep['bare'] = bare_loop.measure(rn, r)
            self.log(f'  realtime 1 kHz with the recorder, {cfg.realtime_duration:g} s')
            rep['realtime'] = realtime.measure(rn, r)
            self.log('  the same with driver and controller composed in one process')
            rep['realtime_composed'] = realtime.measure(rn, r, composed=True)
            self.log('  the same with the recorder taking messages in callbacks (the lever, off)')
            rep['realtime_rec_callbacks'] = realtime.measure(rn, r, intake='callbacks')
            tap_ms = realtime.TAP_LEVER_S * 1e3
            self.log(f'  the same with the recorder waking every {tap_ms:g} ms (tap_period, '
                     'a lever, off)')
            rep['realtime_tap'] = realtime.measure(rn, r, tap_period=realtime.TAP_LEVER_S)
            self.log('  the same with the recorder at normal scheduling (the lever, off)')
            rep['realtime_rec_normal'] = realtime.measure(rn, r, scheduling='normal')
            cpus = sorted(os.sched_getaffinity(0))
            if len(cpus) >= 2:      # the lever needs two cores (its rows are empty otherwise)
                self.log(f'  the same with driver and controller pinned to CPUs {cpus[:2]} '
                         '(a lever, on)')
                rep['realtime_pinned'] = realtime.measure(rn, r, pinned=(cpus[0], cpus[1]))
            self.log('  the same with timer_slack_ns:=1 for driver and controller (a lever, on)')
            rep['realtime_slack'] = realtime.measure(rn, r, timer_slack_ns=1)
            self.log('  the same with gc_freeze:=false for driver and controller (the lever, off)')
            rep['realtime_gc_off'] = realtime.measure(rn, r, gc_freeze=False)
            p = cfg.fifo_priority
            self.log(f'  the same two with SCHED_FIFO priority {p}')
            rep['bare_fifo'] = bare_loop.measure(rn, r, p)
            rep['realtime_fifo'] = realtime.measure(rn, r, p)
            self.log('  metrics on the realtime bag')
            rep['metrics'] = metrics.measure(rn, r, rep['realtime']['bag'])
            self.log('  close and offline cost against the run length (recorder close, '
                     'tsmc metrics)')
            rep['closecost'] = closecost.measure(rn, r)
            self.log(f'  repetition {r + 1} took {time.monotonic() - t0:.0f} s')
            self.reps.append(rep)

    def rows(self) -> list[Row]:
        out = [row for item in ROW_ITEMS for row in item.rows(self.reps, self.cfg)]
        return out + memory.rows(self.mem) + [row for item in AFTER_MEMORY
                                              for row in item.rows(self.reps, self.cfg)]
