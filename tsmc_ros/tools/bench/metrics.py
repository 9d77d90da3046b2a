"""Item 7: ``tsmc metrics`` (:func:`tsmc_ros.tools.metrics_cli.compute_and_write`, tables
only) on the bag of the realtime run of item 4: messages decoded per second, wall time."""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from tsmc_ros.tools.bench.common import PERIOD_NS, BenchConfig, Runner
from tsmc_ros.tools.bench.stats import Rep, Row, column

# the JointState topics compute_and_write decodes
DECODED_TOPICS = ('/tsmc_controller/tracking', '/tsmc_controller/reference',
                  '/joint_states', '/armature_current_cmd', '/sim_driver/ground_truth')


def role_metrics(result: Path, argv: list[str]) -> int:
    """Table I indices of one bag (``compute_and_write``, tables only), timed."""
    from tsmc_ros.io.bag import read_info
    from tsmc_ros.tools.metrics_cli import compute_and_write

    bag, out = Path(argv[0]), Path(argv[1])
    info = read_info(bag)
    decoded = sum(info.counts.get(t, 0) for t in DECODED_TOPICS)
    t0 = time.perf_counter()
    compute_and_write([bag], out, figures=False)
    wall = time.perf_counter() - t0
    result.write_text(json.dumps({'wall': wall, 'decoded': decoded,
                                  'total': sum(info.counts.values()),
                                  'rate': decoded / wall,
                                  'sim_s': realtime_bag_seconds(info.counts)}))
    return 0


def realtime_bag_seconds(counts: dict[str, int]) -> float:
    """Length of a realtime bag: its published samples x 1 ms."""
    return counts.get('/joint_states', 0) * PERIOD_NS * 1e-9


def measure(runner: Runner, r: int, bag: str) -> dict[str, Any]:
    return runner.one_child('metrics', 'metrics', r, 'metrics', 600.0, bag,
                            str(runner.workdir / f'metrics_out{r}'))


def rows(reps: list[Rep], cfg: BenchConfig) -> list[Row]:
    return [
        Row('7', 'metrics: JointState messages decoded per second', 'messages/s',
            column(reps, lambda r: r['metrics']['rate']), '>= 100k', lambda v: v >= 1e5, '.3g'),
        Row('7', 'metrics: wall time for the bag', 's',
            column(reps, lambda r: r['metrics']['wall']), fmt='.2f'),
        Row('7', 'metrics: bag length (published samples x 1 ms)', 's',
            column(reps, lambda r: r['metrics']['sim_s']), fmt='.1f'),
    ]
