"""Item 3: the in-process backend (:mod:`tsmc_ros.tools.inprocess`, no ROS): steps/s and
real-time factor."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tsmc_ros.tools.bench.common import PERIOD_NS, BenchConfig, Runner
from tsmc_ros.tools.bench.stats import Rep, Row, column


def role_inprocess(result: Path, argv: list[str]) -> int:
    """``tsmc_ros.tools.inprocess.run`` for ``duration`` sim s (wall time inside the loop)."""
    from tsmc_ros.tools import inprocess

    controller, duration = argv[0], float(argv[1])
    data = inprocess.run(controller, duration)
    steps = len(data.stamp_ns)
    result.write_text(json.dumps({'steps': steps, 'wall': data.wall_time,
                                  'rate': steps / data.wall_time}))
    return 0


def measure(runner: Runner, r: int) -> dict[str, Any]:
    return runner.one_child('inprocess', 'inprocess', r, 'in-process backend', 600.0,
                            'tsmc', repr(runner.cfg.lockstep_duration))


def rows(reps: list[Rep], cfg: BenchConfig) -> list[Row]:
    return [
        Row('3', 'in-process backend', 'steps/s', column(reps, lambda r: r['inprocess']['rate']),
            fmt='.0f'),
        Row('3', 'in-process backend: real-time factor', 'x',
            column(reps, lambda r: r['inprocess']['rate'] * PERIOD_NS * 1e-9), '>= 15',
            lambda v: v >= 15.0, '.2f'),
    ]
