"""``tsmc bench``: a smoke test of ``--quick`` (the whole benchmark runs end to end over real
rclpy, PyBullet and MCAP, and the report has every row with numbers that parse), and unit tests
of its pure parts (statistics, rows, report sections, the child-process wrapper). No speed
assertions: speed belongs to the benchmark itself, not to a unit test on a shared machine."""
from __future__ import annotations

import math
import os
import re
import signal
import subprocess
from datetime import datetime, timezone
from pathlib import Path

import pytest

from conftest import tsmc_cmd
from tsmc_ros.tools import procs
from tsmc_ros.tools.bench import closecost, cli, memory, recorder, report, stats
from tsmc_ros.tools.bench.common import PERIOD_NS, BenchConfig

# (item, measurement) of every row the report must have; peak-memory rows checked separately.
EXPECTED_ROWS = [
    ('1', 'lockstep, separate processes'),
    ('1', 'lockstep, separate processes: real-time factor'),
    ('1', 'ceiling: rclpy ping-pong JointState as CDR bytes (as the nodes), 2 processes'),
    ('1', 'lockstep / ping-pong ceiling'),
    ('1', 'lever: the driver polls 0.5 ms for each command before it blocks '
          '(lockstep_busy_wait): lockstep'),
    ('1', 'the same lever: ping-pong with the ping polling the same way'),
    ('1', 'the same lever: lockstep / its ping-pong'),
    ('1', 'the same lever: lockstep / lockstep without it'),
    ('1', 'for reference: rclpy ping-pong with message objects'),
    ('1', 'lockstep / message-object ping-pong'),
    ('2', 'lockstep, composed (one process)'),
    ('2', 'lockstep, composed: real-time factor'),
    ('3', 'in-process backend'),
    ('3', 'in-process backend: real-time factor'),
    ('3', 'in-process, 3-joint arm: sum of its parts (reference + tsmc loop.step + plant step, '
          'medians)'),
    ('3', 'in-process, PUMA 560 (6 joints): cost per step'),
    ('3', 'in-process, PUMA 560 / 3-joint arm: cost per step'),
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
    ('4', 'SCHED_FIFO: recorder drops (recorder in SCHED_IDLE)'),
    ('4', 'realtime, composed (tsmc composed: driver and controller in one process) + '
          'recorder: deadline-miss rate'),
    ('4', 'realtime composed miss rate - bare miss rate'),
    ('4', 'realtime composed: recorder drops'),
    ('4', 'realtime composed: recorder CPU (share of one core)'),
    ('4', 'lever: the recorder taking each message in an executor callback '
          '(intake:=callbacks, as before the tap): realtime deadline-miss rate'),
    ('4', 'lever: the same, realtime miss rate - bare miss rate (callbacks)'),
    ('4', 'lever: the same, recorder CPU (share of one core, callbacks)'),
    ('4', 'lever: the recorder at normal scheduling (scheduling:=normal, as before realtime '
          'runs chose idle): realtime deadline-miss rate'),
    ('4', 'lever: the same, realtime miss rate - bare miss rate'),
    ('4', 'lever: the same, recorder CPU (share of one core)'),
    ('4', 'realtime: driver overruns (samples it sent late itself: its own stalls)'),
    ('4', 'lever: the recorder waking every 10 ms (tap_period:=0.01, the previous default): '
          'realtime deadline-miss rate'),
    ('4', 'lever: the same, realtime miss rate - bare miss rate (tap period)'),
    ('4', 'lever: the same, recorder CPU (share of one core, tap period)'),
    ('4', 'lever: driver and controller pinned apart, each to a core of its own '
          '(cpu_affinity:=0 and 1; the recorder is not pinned): realtime deadline-miss rate'),
    ('4', 'lever: the same, realtime miss rate - bare miss rate (pinned)'),
    ('4', 'lever: the same, recorder CPU (share of one core, pinned)'),
    ('4', 'lever: driver and controller with timer_slack_ns:=1 (Linux: 50 us): realtime '
          'deadline-miss rate'),
    ('4', 'lever: the same, realtime miss rate - bare miss rate (timer slack)'),
    ('4', 'lever: driver and controller with gc_freeze:=false: realtime deadline-miss rate'),
    ('4', 'lever: the same, realtime miss rate - bare miss rate (gc_freeze off)'),
    ('4', 'lever: the same, driver overruns'),
    ('5', 'recorder: drops (all package topics, 1 kHz)'),
    ('5', 'recorder: CPU share of one core'),
    ('6', 'tsmc loop.step (filter + law + update) median'),
    ('6', 'tsmc loop.step p99'),
    ('6', 'lsmc loop.step (filter + law + update) median'),
    ('6', 'pd loop.step (filter + law + update) median'),
    ('6', 'plant step (PyBullet + actuator solve) median'),
    ('7', 'metrics: JointState messages decoded per second'),
    ('7', 'metrics: wall time for the bag'),
    # item 9 as --quick measures it: the loss report at 25 and 250 s, the rest at 25 s
    ('9', 'loss report (LossLedger.report, 8 sample topics): 25 s of 1 kHz data'),
    ('9', 'loss report (LossLedger.report, 8 sample topics): 250 s of 1 kHz data'),
    ('9', 'loss report: time for 250 s / for 25 s (10x the samples; linear ~10)'),
    ('9', 'recorder close (Recorder.close: loss report, metadata, bag close): 25 s of 1 kHz data'),
    ('9', '`tsmc metrics` time (compute_and_write, tables): 25 s of 1 kHz data'),
]
MEMORY = ['ping-pong (cdr): ping', 'ping-pong (cdr): pong', 'ping-pong (msg): ping',
          'ping-pong (msg): pong', 'lockstep: sim_driver', 'lockstep: controller',
          'lockstep (lockstep_busy_wait): sim_driver', 'ping-pong (cdr, busy wait): ping',
          'composed: driver + controller', 'in-process backend', 'in-process backend (puma560)',
          'realtime: sim_driver',
          'realtime: controller', 'realtime: recorder', 'metrics', 'bare deadline loop',
          'realtime SCHED_FIFO 20: sim_driver', 'realtime SCHED_FIFO 20: controller',
          'bare deadline loop, SCHED_FIFO 20', 'close cost (recorder close, metrics)',
          'realtime, composed: driver + controller', 'realtime, composed: recorder']
TARGETED = {'lockstep / ping-pong ceiling', 'lockstep, composed: real-time factor',
            'in-process backend: real-time factor', 'realtime miss rate - bare miss rate',
            'in-process, PUMA 560 / 3-joint arm: cost per step',
            'recorder: drops (all package topics, 1 kHz)',
            'recorder: CPU share of one core', 'realtime composed miss rate - bare miss rate',
            'realtime composed: recorder drops',
            'SCHED_FIFO: realtime miss rate - bare miss rate',
            'SCHED_FIFO: recorder drops (recorder in SCHED_IDLE)',
            'tsmc loop.step (filter + law + update) median',
            'metrics: JointState messages decoded per second',
            'loss report: time for 250 s / for 25 s (10x the samples; linear ~10)'}


def _rows(text: str) -> dict[tuple[str, str], list[str]]:
    rows = {}
    for line in text.splitlines():
        if re.match(r'\| [1-9] \|', line):
            cells = [c.strip() for c in line.strip().strip('|').split('|')]
            rows[(cells[0], cells[1])] = cells[2:]
    return rows


def test_bench_quick_writes_full_table(tmp_path: Path, ros_env: dict[str, str]) -> None:
    out = tmp_path / 'BENCH.md'
    work = tmp_path / 'work'
    proc = subprocess.run(tsmc_cmd('bench', '--quick', '--out', str(out), '--workdir', str(work),
                                   '--domain-id', ros_env['ROS_DOMAIN_ID']),
                          env=ros_env, capture_output=True, text=True, timeout=300)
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
            assert target and re.fullmatch(r'(met|\*\*not met\*\*)( \(by the median; the range '
                                           r'crosses the target\))?', verdict), \
                (key, target, verdict)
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


# ---------------------------------------------------------------- statistics

US = 1000      # ns


def test_loop_rate_is_samples_over_the_published_span() -> None:
    k = [5, 6, 7, 9, 10]                      # sample 8 skipped: k counts it, t spans it
    t = [0, 1_000_000, 2_000_000, 4_000_000, 5_000_000]
    assert stats.loop_rate(k, t) == pytest.approx(1000.0)
    assert stats.loop_rate([0, 1], [0, 2_000_000]) == pytest.approx(500.0)
    assert math.isnan(stats.loop_rate([0], [0]))
    assert math.isnan(stats.loop_rate([0, 1], [5, 5]))


def test_jitter_counts_consecutive_samples_only() -> None:
    k = [0, 1, 2, 3, 5, 6]
    # deviations of consecutive pairs: 10, 30, 0 us; the pair 3 -> 5 (a skipped sample) is
    # not a period; 5 -> 6: 20 us early
    t = [0, PERIOD_NS + 10 * US, 2 * PERIOD_NS + 40 * US, 3 * PERIOD_NS + 40 * US,
         5 * PERIOD_NS, 6 * PERIOD_NS - 20 * US]
    j = stats.jitter_us(k, t)
    assert j['p50'] == pytest.approx(15.0)            # median of 10, 30, 0, 20
    assert j['max'] == pytest.approx(30.0)
    assert 20.0 < j['p99'] <= 30.0
    assert j['rate'] == pytest.approx(5 / (t[-1] * 1e-9))
    assert all(math.isnan(v) for v in stats.jitter_us([0, 1], [0, PERIOD_NS]).values())


def test_lockstep_split_pairs_each_sample_with_its_command() -> None:
    t = [0, 400 * US, 800 * US, 1300 * US]            # sample k goes out
    tc = [300 * US, 700 * US, 1000 * US]              # its command is in
    split = stats.lockstep_split_us(t, tc)
    assert split['out_to_cmd'] == pytest.approx(300.0)          # 300, 300, 200
    assert split['cmd_to_next'] == pytest.approx(100.0)         # 100, 100, 300
    assert all(math.isnan(v) for v in stats.lockstep_split_us([0, 1], [0]).values())


def test_row_median_cells_and_verdict() -> None:
    row = stats.Row('1', 'x', 'us', [3.0, math.nan, 1.0, 2.0], '<= 2', lambda v: v <= 2.0, '.1f')
    assert row.median == 2.0 and row.cell(row.median) == '2.0' and row.cell(math.nan) == '-'
    # met by the median (2.0), not by every repetition (3.0): the verdict says so
    assert row.verdict() == 'met' + stats.CROSSES
    assert stats.Row('1', 'x', 'us', [1.0, 2.0, 1.5], '<= 2', lambda v: v <= 2.0).verdict() == 'met'
    assert stats.Row('1', 'x', 'us', [2.5, 1.0, 3.0], '<= 2', lambda v: v <= 2.0).verdict() == \
        '**not met**' + stats.CROSSES
    assert stats.Row('1', 'x', 'us', [2.5], '<= 2', lambda v: v <= 2.0).verdict() == '**not met**'
    assert stats.Row('1', 'x', 'us', [math.nan], '<= 2', lambda v: v <= 2.0).verdict() == \
        'not measured'
    assert stats.Row('1', 'x', 'us', [1.0]).verdict() == ''


def test_column_gives_nan_where_a_repetition_lacks_the_value() -> None:
    reps = [{'a': {'rate': 4.0}}, {'a': {}}, {'a': {'rate': 0.0}}]
    vals = stats.column(reps, lambda r: 8.0 / r['a']['rate'])
    assert vals[0] == 2.0 and math.isnan(vals[1]) and math.isnan(vals[2])   # missing, 1 / 0


def test_steal_share_from_two_proc_stat_readings() -> None:
    a = [100, 0, 50, 800, 10, 0, 0, 5]
    b = [160, 0, 70, 900, 10, 0, 0, 15]          # +60 user, +20 system, +100 idle, +10 steal
    steal, busy = stats.steal_share(a, b)
    assert steal == pytest.approx(10 / 190) and busy == pytest.approx(90 / 190)
    assert all(math.isnan(v) for v in stats.steal_share(a, a))
    assert len(stats.cpu_times()) == 8 and sum(stats.cpu_times()) > 0


def test_recorder_cpu_share_skips_the_first_fifth() -> None:
    # (wall, recorder, controller, driver CPU s); the first samples (start-up) are skipped
    samples = [(float(i), 0.5 * i + (5.0 if i == 0 else 0.0), 0.25 * i, 0.1 * i)
               for i in range(10)]
    share = recorder.cpu_shares(samples)
    assert share == pytest.approx({'recorder': 0.5, 'controller': 0.25, 'sim_driver': 0.1})
    assert all(math.isnan(v) for v in recorder.cpu_shares(samples[:3]).values())


def test_memory_rows_keep_the_order_labels_were_recorded() -> None:
    rows = memory.rows({'b': [2.0, 4.0], 'a': [1.0]})
    assert [(r.item, r.name, r.unit, r.median) for r in rows] == [
        ('8', 'peak RSS: b', 'MB', 3.0), ('8', 'peak RSS: a', 'MB', 1.0)]


def test_closecost_rows_have_a_ratio_row_for_every_tenfold_pair() -> None:
    cfg = BenchConfig()
    reps = [{'closecost': {'report': {'25': 0.001, '250': 0.004, '2500': 0.2},
                           'close': {'25': 0.05, '250': 0.08},
                           'metrics': {'25': 0.5, '250': 5.5},
                           'record': {'25': 3.0, '250': 30.0}}}]
    rows = {r.name: r for r in closecost.rows(reps, cfg)}
    assert all(r.item == '9' for r in rows.values())
    ratio = {n: r for n, r in rows.items() if r.unit == 'ratio'}
    assert sorted(ratio) == sorted([
        'loss report: time for 250 s / for 25 s (10x the samples; linear ~10)',
        'loss report: time for 2500 s / for 250 s (10x the samples; linear ~10)',
        'recorder close: time for 250 s / for 25 s (10x the samples; linear ~10)',
        'tsmc metrics: time for 250 s / for 25 s (10x the samples; linear ~10)'])
    v = {n.split(':')[0] + n.split('for')[1]: (r.median, r.verdict()) for n, r in ratio.items()}
    assert v['loss report 2500 s / '] == (pytest.approx(50.0), '**not met**')
    assert v['tsmc metrics 250 s / '] == (pytest.approx(11.0), 'met')
    # --quick: the loss report at 25 and 250 s, the rest at 25 s, so one ratio row
    quick = closecost.rows(reps, BenchConfig.quick_config())
    assert [r.name for r in quick if r.unit == 'ratio'] == [
        'loss report: time for 250 s / for 25 s (10x the samples; linear ~10)']


def test_closecost_role_closes_a_recording_with_the_recorders_close(tmp_path: Path) -> None:
    """The real Recorder.close on the recorder state of a short run (no ROS graph): a whole
    bag, no loss, and the metrics of it."""
    res = tmp_path / 'r.json'
    assert closecost.role_closecost(res, ['0.5,5', '0.5', str(tmp_path)]) == 0
    import json
    out = json.loads(res.read_text())
    assert set(out['report']) == {'0.5', '5'} and set(out['close']) == {'0.5'}
    assert out['metrics']['0.5'] > 0 and out['bag_mb']['0.5'] > 0
    assert not (tmp_path / 'closecost_0.5s').exists()             # the bag is removed after
    table = json.loads((tmp_path / 'closecost_metrics_0.5s' / 'table.json').read_text())
    assert list(table) == ['tsmc'] and len(table['tsmc']) == 3


# ---------------------------------------------------------------- report


def test_write_section_replaces_in_place_or_appends(tmp_path: Path) -> None:
    f = tmp_path / 'B.md'
    report.write_section(f, '## B', '## B\n\nfirst\n')          # new file
    assert f.read_text() == '## B\n\nfirst\n'
    f.write_text('# top\n\n## A\n\na\n\n## B\n\nold\n\n## C\n\nc\n')
    report.write_section(f, '## B', '## B\n\nnew\n')
    assert f.read_text() == '# top\n\n## A\n\na\n\n## B\n\nnew\n\n## C\n\nc\n'
    report.write_section(f, '## D', '## D\n\nd')
    assert f.read_text().endswith('## C\n\nc\n\n## D\n\nd\n')
    report.write_section(f, '## A', '## A\n\nA2\n')               # a heading prefix of none
    assert f.read_text().count('## A\n') == 1 and 'A2' in f.read_text()
    assert not (tmp_path / 'B.md.tmp').exists()


def test_keep_sections_carries_the_items_sections_over(tmp_path: Path) -> None:
    f = tmp_path / 'B.md'
    assert report.keep_sections('# new\n', f) == '# new\n'             # no old file
    f.write_text('# old\n\n## Index-only runs\n\nfast\n\n## Campaigns\n\ncamp\n')
    assert report.keep_sections('# new\n\nrows\n', f) == \
        '# new\n\nrows\n\n## Index-only runs\n\nfast\n\n## Campaigns\n\ncamp\n'
    # a section the new text has already is not doubled
    text = report.keep_sections('# new\n\n## Campaigns\n\nmine\n', f)
    assert text.count('## Campaigns') == 1 and 'mine' in text and 'camp' not in text


def _composed_rows(composed_rtf: float) -> list[stats.Row]:
    return [stats.Row('2', 'lockstep, composed: real-time factor', 'x', [composed_rtf, 7.0],
                      '>= 5', lambda v: v >= 5.0, '.2f'),
            stats.Row('8', 'peak RSS: x', 'MB', [100.0], fmt='.0f')]


def test_render_writes_the_table_and_a_limit_for_each_missed_target() -> None:
    cfg = BenchConfig.quick_config()
    m = {'host': 'h', 'cores': 2, 'cpu': 'c', 'os': 'o', 'python': '3', 'load': (1.0, 2.0, 3.0)}
    when = datetime(2026, 1, 2, 3, 4, tzinfo=timezone.utc)
    text = report.render(_composed_rows(3.0), cfg, m, m, 0.01, 0.5, when, 12.0)
    assert text.startswith('# tsmc_ros benchmarks\n\nGenerated by `tsmc bench --quick --repeat 1`')
    assert '2026-01-02 03:04 UTC, 12 s wall' in text and 'CPU busy 50 %' in text
    # median 5.0 meets >= 5, the repetition at 3.0 does not: the verdict says the range crosses
    assert '| 2 | lockstep, composed: real-time factor | x | 5.00 | 3.00 | 7.00 | >= 5 | ' \
           f'met{stats.CROSSES} |' in text
    assert '| 8 | peak RSS: x | MB | 100 | 100 | 100 |  |  |' in text
    assert '- none: every target was met in this run.' in text
    missed = report.render(_composed_rows(1.0), cfg, m, m, 0.01, 0.5, when, 12.0)
    assert '**not met**' in missed and '- (2) composed 4.00x' in missed
    assert 'every target was met' not in missed
    for heading in ('## Definitions', '## What limits the missed targets',
                    '## What profiling found and fixed'):
        assert missed.count(heading) == 1


def test_bench_out_in_a_missing_directory_exits_2_before_measuring(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
        ) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        cli.main(['--quick'])                         # default docs/BENCHMARKS.md, no docs/
    assert exc.value.code == 2
    assert 'directory docs does not exist' in capsys.readouterr().err
    (tmp_path / 'docs').mkdir()
    assert cli.parse_args([]).out == Path('docs/BENCHMARKS.md')
    for argv in (['--out', 'none/B.md'], ['fastrun', '--out', 'none/B.md'],
                 ['campaign', '--out', 'none/B.md']):
        with pytest.raises(SystemExit) as exc:
            cli.main(argv)
        assert exc.value.code == 2, argv
    assert sorted(p.name for p in tmp_path.iterdir()) == ['docs']      # nothing written


# ---------------------------------------------------------------- child processes


def test_child_is_reaped_with_its_rusage_and_log(tmp_path: Path) -> None:
    env = procs.ros_env(61)
    log = tmp_path / 'logs' / 'bad_role.log'
    c = procs.start('bad_role', ['bench', '--role', 'nope', '--result', str(tmp_path / 'r'),
                                 '--'], env, log)
    assert procs.wait_for_text(c, 'unknown role', 120.0)
    assert c.wait(60.0) == 2 and not c.alive() and c.popen.returncode == 2
    assert c.log.closed and c.maxrss_mb > 5 and c.cpu_s > 0 and c.wall_s > 0
    assert c.text().startswith('$ ') and "tsmc bench: unknown role 'nope'" in c.tail(1)
    assert math.isnan(c.cpu_now())                          # reaped: no /proc entry
    assert not procs.wait_for_text(c, 'never printed', 5.0) and c.returncode == 2


def test_child_stop_interrupts_a_running_child(tmp_path: Path) -> None:
    c = procs.start('compute', ['bench', '--role', 'compute', '--result',
                                str(tmp_path / 'r.json'), '--', '100000000'],
                    procs.ros_env(61), tmp_path / 'compute.log')
    assert c.alive()
    assert c.stop(signal.SIGINT, 60.0) == -signal.SIGINT and c.returncode == -signal.SIGINT
    assert not (tmp_path / 'r.json').exists()


def test_ros_env_is_loopback_with_the_given_domain(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv('ROS_STATIC_PEERS', '192.0.2.1')
    monkeypatch.setenv('ROS_DOMAIN_ID', '3')
    env = procs.ros_env(61)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST' and env['ROS_DOMAIN_ID'] == '61'
    assert 'ROS_STATIC_PEERS' not in env and env['PYTHONUNBUFFERED'] == '1'
    assert procs.ros_env()['ROS_DOMAIN_ID'] == '3'          # the caller's when none is given
    assert os.environ['ROS_STATIC_PEERS'] == '192.0.2.1'    # the caller's own is untouched


def test_bench_batch_prints_its_rows_beside_the_single_run_path(tmp_path: Path,
                                                                ros_env: dict[str, str]) -> None:
    """`tsmc bench batch` (tiny): one row per batch size with its ratio to the single-run row
    measured in the same run, a target verdict for B >= 100 only, and its section written into
    the report file without touching the rest."""
    out = tmp_path / 'BENCH.md'
    out.write_text('# Benchmarks\n\n## Other\n\nkept\n')
    p = subprocess.run(tsmc_cmd('bench', 'batch', '--duration', '0.05', '--sizes', '1', '100',
                                '--single-runs', '2', '--repeat', '1', '--out', str(out)),
                       env=ros_env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    text = out.read_text()
    assert '## Other\n\nkept' in text and text.count('## Batched runs') == 1
    rows = [ln for ln in text.splitlines() if ln.startswith('| batched, B = ')]
    assert [r.split('|')[1].strip() for r in rows] == ['batched, B = 1', 'batched, B = 100']
    assert 'met' not in rows[0] and re.search(r'>= 20: (met|not met)', rows[1])
    assert re.search(r'load average [\d.]+ before, [\d.]+ after', text)
    for r in rows:
        ratio = float(r.split('|')[3].split()[0])
        assert math.isfinite(ratio) and ratio > 0
