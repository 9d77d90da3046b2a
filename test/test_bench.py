"""Smoke test of ``tsmc bench --quick``: the whole benchmark runs end to end over real rclpy,
PyBullet and MCAP, and the report has every row with numbers that parse. No speed assertions:
speed belongs to the benchmark itself, not to a unit test on a shared machine."""
from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

from conftest import tsmc_cmd

# (item, measurement) of every row the issue asks for; peak-memory rows checked separately.
EXPECTED_ROWS = [
    ('1', 'lockstep, separate processes'),
    ('1', 'lockstep, separate processes: real-time factor'),
    ('1', 'ceiling: rclpy ping-pong JointState as CDR bytes (as the nodes), 2 processes'),
    ('1', 'lockstep / ping-pong ceiling'),
    ('1', 'for reference: rclpy ping-pong with message objects'),
    ('1', 'lockstep / message-object ping-pong'),
    ('2', 'lockstep, composed (one process)'),
    ('2', 'lockstep, composed: real-time factor'),
    ('3', 'in-process backend'),
    ('3', 'in-process backend: real-time factor'),
    ('4', 'realtime 1 kHz + recorder: achieved rate'),
    ('4', 'realtime: period jitter p50'),
    ('4', 'realtime: period jitter p99'),
    ('4', 'realtime: period jitter max'),
    ('4', 'realtime: deadline-miss rate'),
    ('4', 'ceiling: bare deadline loop: achieved rate'),
    ('4', 'bare loop: period jitter p99'),
    ('4', 'bare loop: miss rate'),
    ('4', 'realtime miss rate - bare miss rate'),
    ('4', 'SCHED_FIFO: realtime miss rate - bare miss rate'),
    ('4', 'SCHED_FIFO: recorder drops (recorder at normal priority)'),
    ('5', 'recorder: drops (all package topics, 1 kHz)'),
    ('5', 'recorder: CPU share of one core'),
    ('6', 'tsmc loop.step (filter + law + update) median'),
    ('6', 'tsmc loop.step p99'),
    ('6', 'lsmc loop.step (filter + law + update) median'),
    ('6', 'pd loop.step (filter + law + update) median'),
    ('6', 'plant step (PyBullet + actuator solve) median'),
    ('7', 'metrics: JointState messages decoded per second'),
    ('7', 'metrics: wall time for the bag'),
]
MEMORY = ['ping-pong (cdr): ping', 'ping-pong (cdr): pong', 'ping-pong (msg): ping',
          'ping-pong (msg): pong', 'lockstep: sim_driver', 'lockstep: controller',
          'composed: driver + controller', 'in-process backend', 'realtime: sim_driver',
          'realtime: controller', 'realtime: recorder', 'metrics', 'bare deadline loop',
          'realtime SCHED_FIFO 20: sim_driver', 'realtime SCHED_FIFO 20: controller',
          'bare deadline loop, SCHED_FIFO 20']
TARGETED = {'lockstep / ping-pong ceiling', 'lockstep, composed: real-time factor',
            'in-process backend: real-time factor', 'realtime miss rate - bare miss rate',
            'recorder: drops (all package topics, 1 kHz)',
            'SCHED_FIFO: realtime miss rate - bare miss rate',
            'SCHED_FIFO: recorder drops (recorder at normal priority)',
            'tsmc loop.step (filter + law + update) median',
            'metrics: JointState messages decoded per second'}


def _rows(text: str) -> dict[tuple[str, str], list[str]]:
    rows = {}
    for line in text.splitlines():
        if re.match(r'\| [1-8] \|', line):
            cells = [c.strip() for c in line.strip().strip('|').split('|')]
            rows[(cells[0], cells[1])] = cells[2:]
    return rows


def test_bench_quick_writes_full_table(tmp_path: Path, ros_env: dict[str, str]) -> None:
    out = tmp_path / 'BENCH.md'
    work = tmp_path / 'work'
    proc = subprocess.run(tsmc_cmd('bench', '--quick', '--out', str(out), '--workdir', str(work),
                                   '--domain-id', ros_env['ROS_DOMAIN_ID']),
                          env=ros_env, capture_output=True, text=True, timeout=150)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    text = out.read_text()
    assert text.strip() in proc.stdout              # the table printed is the one written
    assert re.search(r'\d+ cores', text) and 'load average' in text and 'steal' in text
    rows = _rows(text)
    for key in EXPECTED_ROWS:
        assert key in rows, f'missing row {key}'
        unit, med, lo, hi, target, verdict = rows[key]
        vals = [float(x) for x in (med, lo, hi)]        # figures parse ...
        assert all(math.isfinite(v) for v in vals), (key, vals)
        assert lo_le(vals[1], vals[0], vals[2]), (key, vals)   # ... and min <= median <= max
        if key[1] in TARGETED:
            assert target and verdict in ('met', '**not met**'), (key, target, verdict)
    for label in MEMORY:
        unit, med, *_ = rows[('8', f'peak RSS: {label}')]
        assert unit == 'MB' and 20 < float(med) < 4000, (label, med)
    # Counts that are exact, not speeds: the quick realtime run writes messages; the
    # ping-pong ceiling and the loops ran (positive rates).
    assert float(rows[('5', 'recorder: messages written')][1]) > 0
    assert float(rows[('1', 'ceiling: rclpy ping-pong JointState as CDR bytes (as the nodes), '
                       '2 processes')][1]) > 0
    assert float(rows[('1', 'for reference: rclpy ping-pong with message objects')][1]) > 0
    # every child process finished and was reaped: no result file missing, logs kept
    assert len(list((work / 'logs').glob('*.log'))) >= 12


def lo_le(lo: float, med: float, hi: float) -> bool:
    return lo <= med <= hi
