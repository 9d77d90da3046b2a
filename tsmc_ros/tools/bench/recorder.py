"""Item 5: the recorder in the realtime run of item 4 (every topic of the package at 1 kHz):
drops, what it reports, and the CPU share of a core of it and of the two nodes."""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from tsmc_ros.tools.bench.common import BenchConfig, BenchError
from tsmc_ros.tools.bench.stats import Rep, Row, column

# (wall s, recorder CPU s, controller CPU s, sim_driver CPU s), sampled during the run
CpuSample = tuple[float, float, float, float]


def figures(log: str, bag: Path, published: int) -> dict[str, Any]:
    """Messages written, stamp gaps reported, drops and missing commands, from the recorder's
    log text and the bag; ``published``: the samples the driver published."""
    closed = [ln for ln in log.splitlines() if 'tsmc_recorder: closed' in ln]
    if not closed:
        tail = '\n'.join(log.splitlines()[-20:])
        raise BenchError(f'recorder did not report closing the bag; log:\n{tail}')
    words = closed[-1].split()
    d: dict[str, Any] = {'rec_messages': int(words[words.index('messages,') - 1]),
                         'rec_reported': int(words[words.index('stamp') - 1])}  # '<g> stamp gaps'
    # The recorder reports gaps in /joint_states stamps apart from drops: in realtime mode
    # they are the samples the driver skipped after an overrun (never published). Drops
    # proper: middleware message-lost events + driver samples published but not in the bag.
    from tsmc_ros import topics
    from tsmc_ros.io.bag import read_info
    info = read_info(bag)
    rec_drops = json.loads(info.custom.get('drops', '{}') or '{}')
    d['rec_lost_events'] = int(rec_drops.get('message_lost_events', 0))
    d['rec_drops'] = d['rec_lost_events'] + sum(
        max(0, published - info.counts.get(t, 0))
        for t in (topics.JOINT_STATES, topics.CLOCK, topics.GROUND_TRUTH))
    d['rec_missing_cmd'] = published - info.counts.get(topics.CURRENT_CMD, 0)
    return d


def cpu_shares(samples: list[CpuSample]) -> dict[str, float]:
    """CPU share of one core per process over the middle of the run (startup and teardown
    excluded): the first 20 % of the samples (imports, discovery, the startup wait) skipped."""
    if len(samples) >= 4:
        a = samples[max(1, len(samples) // 5)]
        b = samples[-1]
        dt = b[0] - a[0]
        return {name: (b[i] - a[i]) / dt for i, name in
                ((1, 'recorder'), (2, 'controller'), (3, 'sim_driver'))}
    return {'recorder': math.nan, 'controller': math.nan, 'sim_driver': math.nan}


def rows(reps: list[Rep], cfg: BenchConfig) -> list[Row]:
    def col(f: Any) -> list[float]:
        return column(reps, f)

    return [
        Row('5', 'recorder: drops (all package topics, 1 kHz)', 'messages',
            col(lambda r: r['realtime']['rec_drops']), '0', lambda v: v == 0, '.0f'),
        Row('5', 'recorder: stamp gaps it reports (= samples the driver skipped)', 'samples',
            col(lambda r: r['realtime']['rec_reported']), fmt='.0f'),
        Row('5', 'driver: samples skipped after an overrun (same run)', 'samples',
            col(lambda r: r['realtime']['counts']['skipped_samples']), fmt='.0f'),
        Row('5', 'samples published without a recorded command (late or missed)', 'samples',
            col(lambda r: r['realtime']['rec_missing_cmd']), fmt='.0f'),
        Row('5', 'recorder: messages written', 'messages',
            col(lambda r: r['realtime']['rec_messages']), fmt='.0f'),
        Row('5', 'recorder: CPU share of one core', '%',
            col(lambda r: 100 * r['realtime']['cpu_share']['recorder']), '<= 15',
            lambda v: v <= 15.0, '.1f'),
        Row('5', 'controller node: CPU share of one core (same run)', '%',
            col(lambda r: 100 * r['realtime']['cpu_share']['controller']), fmt='.1f'),
        Row('5', 'sim_driver node: CPU share of one core (same run)', '%',
            col(lambda r: 100 * r['realtime']['cpu_share']['sim_driver']), fmt='.1f'),
    ]
