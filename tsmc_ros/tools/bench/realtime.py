"""Item 4: realtime mode at 1 kHz with the recorder on: achieved rate, period jitter
p50/p99/max and deadline-miss rate, beside the bare deadline loop (:mod:`.bare_loop`) run just
before it; both again with ``sched_priority`` (SCHED_FIFO) for the driver, the controller and
the bare loop. The same run gives the recorder's figures (item 5, :mod:`.recorder`)."""
from __future__ import annotations

import time
from typing import Any

from tsmc_ros.tools.bench import recorder
from tsmc_ros.tools.bench.common import BenchConfig, BenchError, Runner, check, wait_line
from tsmc_ros.tools.bench.driver import ctrl_args, driver_params, driver_result
from tsmc_ros.tools.bench.stats import Rep, Row, column, jitter_us

# the lever's row: the recorder's tap_period before the default became 20 ms
TAP_LEVER_S = 0.010


def measure(runner: Runner, r: int, priority: int = 0, scheduling: str = '',
            gc_freeze: bool = True, intake: str = '', composed: bool = False,
            timer_slack_ns: int = 0, pinned: tuple[int, int] | None = None,
            tap_period: float = 0.0) -> dict[str, Any]:
    """Driver (realtime), controller and recorder; ``priority`` > 0: driver and controller
    with ``sched_priority:=priority``; ``scheduling``: the recorder's (empty: what a realtime
    run gives it, idle, as tsmc experiment does; ``normal``: the lever's row, as before);
    ``gc_freeze`` False: driver and controller without it (the other lever's row);
    ``intake``: the recorder's (empty: its default, the tap; ``callbacks``: a lever's row);
    ``composed``: driver and controller in one process (``tsmc composed``);
    ``timer_slack_ns``: driver's and controller's (0: their default, the platform's);
    ``pinned``: the CPUs of driver and controller (``cpu_affinity``; None: not pinned, the
    default; the recorder is never pinned); ``tap_period``: the recorder's (0: its default)."""
    from tsmc_ros.nodes.node_cli import recorder_scheduling
    from tsmc_ros.nodes.recorder import READY_TEXT

    cfg = runner.cfg
    # each setting off its default names the run's files and memory rows: (suffix, label)
    variant = [(suffix, text) for on, suffix, text in (
        (scheduling, f'_{scheduling}', f', recorder {scheduling}'),
        (not gc_freeze, '_gc', ', no gc_freeze'),
        (intake, f'_{intake}', f', recorder intake {intake}'),
        (timer_slack_ns, f'_slack{timer_slack_ns}', f', timer slack {timer_slack_ns} ns'),
        (composed, '_composed', ', composed'),
        (pinned, '_pinned', f', pinned to CPUs {pinned}'),
        (tap_period, f'_tap{tap_period * 1e3:g}ms', f', recorder tap_period {tap_period:g} s'))
        if on]
    tail = ''.join(suffix for suffix, _ in variant)
    bag = runner.workdir / f'realtime_bag_p{priority}_{r}{tail}'
    res = runner.workdir / f'realtime_p{priority}_{r}{tail}.json'
    label = ('realtime' if priority == 0 else f'realtime SCHED_FIFO {priority}') + ''.join(
        text for _, text in variant)
    scheduling = scheduling or recorder_scheduling('realtime')
    prio = ['-p', f'sched_priority:={priority}', '-p', f'gc_freeze:={str(gc_freeze).lower()}',
            *(['-p', f'timer_slack_ns:={timer_slack_ns}'] if timer_slack_ns else [])]
    pin_drv, pin_ctrl = ([['-p', f'cpu_affinity:={c}'] for c in pinned] if pinned
                         else [[], []])
    rec = runner.start('recorder', ['recorder', '--ros-args', '-p', f'output:={bag}',
                                    '-p', 'overwrite:=true', '-p', 'run_name:=bench',
                                    '-p', 'controller_type:=tsmc',
                                    '-p', f'scheduling:={scheduling}',
                                    *(['-p', f'intake:={intake}'] if intake else []),
                                    *(['-p', f'tap_period:={tap_period!r}'] if tap_period
                                      else [])])
    ctrl = drv = None
    samples: list[tuple[float, float, float, float]] = []   # wall, cpu rec, ctrl, drv
    try:
        wait_line(rec, READY_TEXT.split('{')[0].strip(), 60.0)
        if composed:
            # the controller's publishers appear with the process: the driver waits for the
            # recorder's and the controller's subscriptions, the recorder may match later
            drv = runner.role('composed', 'composed', res, '--', '--controller-args',
                              *ctrl_args(), *prio, *pin_ctrl, '--driver-args', *driver_params(
                                  'realtime', cfg.realtime_duration, 2), *prio, *pin_drv)
        else:
            ctrl = runner.start('controller', ['controller', *ctrl_args(), *prio, *pin_ctrl])
            # The driver only waits for its own peers; give the recorder time to match the
            # controller's publishers too, so the first commands are recorded.
            wait_line(ctrl, 'active: answering', 60.0)
            time.sleep(1.0)
            drv = runner.role('sim_driver', 'driver', res, '--', *driver_params(
                'realtime', cfg.realtime_duration, 2), *prio, *pin_drv)
        end = time.monotonic() + cfg.realtime_duration + 120.0
        while drv.alive():
            if time.monotonic() > end:
                raise BenchError(f'realtime run overran; driver log:\n{drv.tail()}')
            if 'realtime at' in drv.text() or samples:
                samples.append((time.monotonic(), rec.cpu_now(),
                                ctrl.cpu_now() if ctrl is not None else 0.0, drv.cpu_now()))
            time.sleep(0.25)
        check(drv, 'realtime sim_driver')
        time.sleep(0.3)
    finally:
        if ctrl is not None:
            ctrl.stop()
        rec.stop()
    check(rec, 'recorder')
    runner.record_mem(drv, f'{label}: {"driver + controller" if composed else "sim_driver"}')
    if ctrl is not None:
        runner.record_mem(ctrl, f'{label}: controller')
    runner.record_mem(rec, f'{label}: recorder')
    d = driver_result(res)
    d['fifo_applied'] = float('SCHED_FIFO priority' in drv.text() and (
        ctrl is None or 'SCHED_FIFO priority' in ctrl.text()))
    d['jitter'] = jitter_us(d['k'], d['t'])
    steps = max(d['counts'].get('steps', 0), 1)
    d['miss_rate'] = d['counts'].get('deadline_misses', 0) / steps
    d['bag'] = str(bag)
    d.update(recorder.figures(rec.text(), bag, len(d['k'])))
    d['cpu_share'] = recorder.cpu_shares(samples)
    return d


def _jitter_rows(reps: list[Rep], key: str, rate_label: str, label: str) -> list[Row]:
    """Achieved rate and period jitter p50 / p99 / max of the run stored under ``key``."""
    def j(q: str) -> list[float]:
        return column(reps, lambda r: r[key]['jitter'][q])
    return [Row('4', f'{rate_label}: achieved rate', 'Hz', j('rate'), fmt='.1f'),
            Row('4', f'{label}: period jitter p50', 'us', j('p50'), fmt='.1f'),
            Row('4', f'{label}: period jitter p99', 'us', j('p99'), fmt='.0f'),
            Row('4', f'{label}: period jitter max', 'us', j('max'), fmt='.0f')]


def _lever_rows(reps: list[Rep], key: str, what: str, tag: str, cpu: bool = True) -> list[Row]:
    """A lever's realtime run (stored under ``key``): its miss rate, that less the bare loop's
    and (``cpu``) the recorder's CPU; ``tag`` tells the rows after the first apart."""
    def col(f: Any) -> list[float]:
        return column(reps, f)
    paren, comma = (f' ({tag})', f', {tag}') if tag else ('', '')
    out = [Row('4', f'lever: {what}: realtime deadline-miss rate', '%',
               col(lambda r: 100 * r[key]['miss_rate']), fmt='.3f'),
           Row('4', f'lever: the same, realtime miss rate - bare miss rate{paren}', 'pp',
               col(lambda r: 100 * (r[key]['miss_rate'] - r['bare']['miss_rate'])), fmt='.3f')]
    if cpu:
        out.append(Row('4', f'lever: the same, recorder CPU (share of one core{comma})', '%',
                       col(lambda r: 100 * r[key]['cpu_share']['recorder']), fmt='.1f'))
    return out


def rows(reps: list[Rep], cfg: BenchConfig) -> list[Row]:
    def col(f: Any) -> list[float]:
        return column(reps, f)

    return [
        *_jitter_rows(reps, 'realtime', 'realtime 1 kHz + recorder', 'realtime'),
        Row('4', 'realtime: deadline-miss rate', '%',
            col(lambda r: 100 * r['realtime']['miss_rate']), '<= bare + 1 pp',
            None, '.3f'),
        *_jitter_rows(reps, 'bare', 'ceiling: bare deadline loop', 'bare loop'),
        Row('4', 'bare loop: miss rate', '%', col(lambda r: 100 * r['bare']['miss_rate']),
            fmt='.3f'),
        Row('4', 'realtime miss rate - bare miss rate', 'pp',
            col(lambda r: 100 * (r['realtime']['miss_rate'] - r['bare']['miss_rate'])),
            '<= 1', lambda v: v <= 1.0, '.3f'),
        Row('4', f'with sched_priority {cfg.fifo_priority} (SCHED_FIFO) for driver and '
            'controller: realtime deadline-miss rate', '%',
            col(lambda r: 100 * r['realtime_fifo']['miss_rate']), fmt='.3f'),
        Row('4', 'SCHED_FIFO applied to driver, controller and bare loop (1 = yes)', '',
            col(lambda r: min(r['realtime_fifo']['fifo_applied'],
                              r['bare_fifo']['fifo_applied'])), fmt='.0f'),
        Row('4', 'SCHED_FIFO: realtime period jitter p99', 'us',
            col(lambda r: r['realtime_fifo']['jitter']['p99']), fmt='.0f'),
        Row('4', 'SCHED_FIFO: bare loop miss rate (same priority)', '%',
            col(lambda r: 100 * r['bare_fifo']['miss_rate']), fmt='.3f'),
        Row('4', 'SCHED_FIFO: realtime miss rate - bare miss rate', 'pp',
            col(lambda r: 100 * (r['realtime_fifo']['miss_rate']
                                 - r['bare_fifo']['miss_rate'])),
            '<= 1', lambda v: v <= 1.0, '.3f'),
        Row('4', 'SCHED_FIFO: recorder drops (recorder in SCHED_IDLE)', 'messages',
            col(lambda r: r['realtime_fifo']['rec_drops']), '0', lambda v: v == 0, '.0f'),
        *_lever_rows(reps, 'realtime_rec_normal', 'the recorder at normal scheduling '
                     '(scheduling:=normal, as before realtime runs chose idle)', ''),
        Row('4', 'realtime, composed (tsmc composed: driver and controller in one process) + '
            'recorder: deadline-miss rate', '%',
            col(lambda r: 100 * r['realtime_composed']['miss_rate']), fmt='.3f'),
        Row('4', 'realtime composed miss rate - bare miss rate', 'pp',
            col(lambda r: 100 * (r['realtime_composed']['miss_rate'] - r['bare']['miss_rate'])),
            '<= 0.5', lambda v: v <= 0.5, '.3f'),
        Row('4', 'realtime composed: recorder drops', 'messages',
            col(lambda r: r['realtime_composed']['rec_drops']), '0', lambda v: v == 0, '.0f'),
        Row('4', 'realtime composed: recorder CPU (share of one core)', '%',
            col(lambda r: 100 * r['realtime_composed']['cpu_share']['recorder']), fmt='.1f'),
        *_lever_rows(reps, 'realtime_tap', f'the recorder waking every {TAP_LEVER_S * 1e3:g} ms '
                     f'(tap_period:={TAP_LEVER_S:g}, the previous default)', 'tap period'),
        *_lever_rows(reps, 'realtime_rec_callbacks', 'the recorder taking each message in an '
                     'executor callback (intake:=callbacks, as before the tap)', 'callbacks'),
        Row('4', 'realtime: driver overruns (samples it sent late itself: its own stalls)', '',
            col(lambda r: r['realtime']['counts'].get('overruns', 0)), fmt='.0f'),
        *_lever_rows(reps, 'realtime_pinned', 'driver and controller pinned apart, each to a '
                     'core of its own (cpu_affinity:=0 and 1; the recorder is not pinned)',
                     'pinned'),
        *_lever_rows(reps, 'realtime_slack', 'driver and controller with timer_slack_ns:=1 '
                     '(Linux: 50 us)', 'timer slack', cpu=False),
        *_lever_rows(reps, 'realtime_gc_off', 'driver and controller with gc_freeze:=false',
                     'gc_freeze off', cpu=False),
        Row('4', 'lever: the same, driver overruns', '',
            col(lambda r: r['realtime_gc_off']['counts'].get('overruns', 0)), fmt='.0f'),
    ]
