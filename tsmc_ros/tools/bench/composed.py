"""Item 2: the lockstep loop with driver and controller composed in one process
(``tsmc composed``): steps/s and real-time factor."""
from __future__ import annotations

from typing import Any

from tsmc_ros.tools.bench.common import PERIOD_NS, BenchConfig, Runner, check
from tsmc_ros.tools.bench.driver import ctrl_args, driver_params, driver_result
from tsmc_ros.tools.bench.stats import Rep, Row, column


def measure(runner: Runner, r: int) -> dict[str, Any]:
    res = runner.workdir / f'composed{r}.json'
    drv = runner.role('composed', 'composed', res, '--', '--controller-args', *ctrl_args(),
                      '--driver-args',
                      *driver_params('lockstep', runner.cfg.lockstep_duration, 1))
    drv.wait(600.0)
    check(drv, 'composed')
    runner.record_mem(drv, 'composed: driver + controller')
    return driver_result(res)


def rows(reps: list[Rep], cfg: BenchConfig) -> list[Row]:
    return [
        Row('2', 'lockstep, composed (one process)', 'steps/s',
            column(reps, lambda r: r['composed']['rate']), fmt='.0f'),
        Row('2', 'lockstep, composed: real-time factor', 'x',
            column(reps, lambda r: r['composed']['rate'] * PERIOD_NS * 1e-9), '>= 5',
            lambda v: v >= 5.0, '.2f'),
    ]
