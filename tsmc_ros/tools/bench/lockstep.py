"""Item 1: the lockstep closed loop over ROS, sim_driver and controller in separate processes:
steps/s and real-time factor, beside the ping-pong ceiling (:mod:`.pingpong`) and its ratio."""
from __future__ import annotations

from typing import Any

from tsmc_ros.tools.bench import pingpong
from tsmc_ros.tools.bench.common import PERIOD_NS, BenchConfig, Runner, check
from tsmc_ros.tools.bench.driver import ctrl_args, driver_params, driver_result
from tsmc_ros.tools.bench.stats import Rep, Row, column


def measure(runner: Runner, r: int, busy_wait: float = 0.0) -> dict[str, Any]:
    """One lockstep run; ``busy_wait`` (s): the driver's ``lockstep_busy_wait`` (0: default)."""
    res = runner.workdir / f'lockstep{"_busy" if busy_wait else ""}{r}.json'
    ctrl = runner.start('controller', ['controller', *ctrl_args()])
    try:
        drv = runner.role('sim_driver', 'driver', res, '--', *driver_params(
            'lockstep', runner.cfg.lockstep_duration, 1),
            *(['-p', f'lockstep_busy_wait:={busy_wait!r}'] if busy_wait else []))
        drv.wait(600.0)
        check(drv, 'lockstep sim_driver')
    finally:
        ctrl.stop()
    check(ctrl, 'lockstep controller')
    lever = ' (lockstep_busy_wait)' if busy_wait else ''
    runner.record_mem(drv, f'lockstep{lever}: sim_driver')
    runner.record_mem(ctrl, f'lockstep{lever}: controller')
    return driver_result(res)


def rows(reps: list[Rep], cfg: BenchConfig) -> list[Row]:
    def col(f: Any) -> list[float]:
        return column(reps, f)

    ceiling = pingpong.ceiling
    return [
        Row('1', 'lockstep, separate processes', 'steps/s', col(lambda r: r['lockstep']['rate']),
            fmt='.0f'),
        Row('1', 'lockstep, separate processes: real-time factor', 'x',
            col(lambda r: r['lockstep']['rate'] * PERIOD_NS * 1e-9), fmt='.2f'),
        Row('1', 'ceiling: rclpy ping-pong JointState as CDR bytes (as the nodes), '
            '2 processes', 'round trips/s', col(ceiling), fmt='.0f'),
        Row('1', 'ping-pong (CDR bytes) round trip p50', 'us',
            col(lambda r: r['pingpong']['rtt_p50_us']), fmt='.0f'),
        Row('1', 'lockstep / ping-pong ceiling', 'ratio',
            col(lambda r: r['lockstep']['rate'] / ceiling(r)), '>= 0.7',
            lambda v: v >= 0.7, '.2f'),
        Row('1', 'lockstep step, first part: sample out -> its command in (median)', 'us',
            col(lambda r: r['lockstep']['split']['out_to_cmd']), fmt='.0f'),
        Row('1', 'lockstep step, second part: command in -> next sample out (median)', 'us',
            col(lambda r: r['lockstep']['split']['cmd_to_next']), fmt='.0f'),
        Row('1', f'lever: the driver polls {1e3 * cfg.busy_wait:g} ms for each command before '
            'it blocks (lockstep_busy_wait): lockstep', 'steps/s',
            col(lambda r: r['lockstep_busy']['rate']), fmt='.0f'),
        Row('1', 'the same lever: ping-pong with the ping polling the same way', 'round trips/s',
            col(lambda r: r['pingpong_busy']['rate']), fmt='.0f'),
        Row('1', 'the same lever: lockstep / its ping-pong', 'ratio',
            col(lambda r: r['lockstep_busy']['rate'] / r['pingpong_busy']['rate']), fmt='.2f'),
        Row('1', 'the same lever: lockstep / lockstep without it', 'ratio',
            col(lambda r: r['lockstep_busy']['rate'] / r['lockstep']['rate']), fmt='.2f'),
        Row('1', 'for reference: rclpy ping-pong with message objects', 'round trips/s',
            col(lambda r: ceiling(r, 'msg')), fmt='.0f'),
        Row('1', 'ping-pong (message objects) round trip p50', 'us',
            col(lambda r: r['pingpong_msg']['rtt_p50_us']), fmt='.0f'),
        Row('1', 'lockstep / message-object ping-pong', 'ratio',
            col(lambda r: r['lockstep']['rate'] / ceiling(r, 'msg')), fmt='.2f'),
    ]
