"""``tsmc composed``: sim_driver and the controller as two nodes in one process, one executor.

Same nodes, same parameters, same topics as the separate processes; only the transport is
shorter (intra-process delivery through Fast DDS in one participant set, no process switch), so
the lockstep loop runs faster. Each node takes its own ROS arguments::

    tsmc composed --controller-args --ros-args --params-file config/pd.yaml \\
                  --driver-args --ros-args -p duration:=5.0

The process exits with the driver's exit status when the driver finishes (``duration``), after
both nodes' subscribers acknowledged what they published (also on SIGINT / SIGTERM).
"""
from __future__ import annotations

import signal
import sys

from rclpy._rclpy_pybind11 import RCLInvalidROSArgsError
from rclpy.exceptions import ParameterException
from rclpy.experimental import EventsExecutor
from rclpy.lifecycle import TransitionCallbackReturn

from sim_driver.node import SimDriver
from tsmc_ros.nodes.controller import ControllerNode
from tsmc_ros.errors import TsmcError
from tsmc_ros.nodes.node_cli import (freeze_gc, init_rclpy, set_realtime_priority,
                                     set_cpu_affinity, set_timer_slack, teardown)

USAGE = ('usage: tsmc composed [--controller-args ARGS ...] [--driver-args ARGS ...]\n'
         '  ARGS are ROS arguments for that node (--ros-args -p name:=value --params-file F)')


def split_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """Split at the ``--controller-args`` and ``--driver-args`` markers."""
    groups: dict[str, list[str]] = {'--controller-args': [], '--driver-args': []}
    current: list[str] | None = None
    for a in argv:
        if a in groups:
            current = groups[a]
        elif a in ('-h', '--help'):
            raise SystemExit(USAGE)
        elif current is None:
            raise SystemExit(f'tsmc composed: unexpected argument {a!r}\n{USAGE}')
        else:
            current.append(a)
    return groups['--controller-args'], groups['--driver-args']


def main(argv: list[str] | None = None) -> int:
    ctrl_args, drv_args = split_args(sys.argv[1:] if argv is None else list(argv))
    init_rclpy('tsmc composed')
    ctrl: ControllerNode | None = None
    driver: SimDriver | None = None
    ex: EventsExecutor | None = None
    try:
        try:
            ctrl = ControllerNode(cli_args=ctrl_args or None)
            driver = SimDriver(shares_thread=True, cli_args=drv_args or None)
        except (TsmcError, ParameterException) as exc:
            # ParameterException: rclpy's, for a value of the wrong type (state_timeout:=abc)
            print(f'tsmc composed: bad parameter: {exc}', file=sys.stderr)
            return 2
        except RCLInvalidROSArgsError as exc:     # e.g. -p x:={broken (not YAML)
            print(f'tsmc composed: error: invalid --ros-args: {exc}', file=sys.stderr)
            return 2
        if ctrl.p.autostart:
            for step in (ctrl.trigger_configure, ctrl.trigger_activate):
                if step() != TransitionCallbackReturn.SUCCESS:
                    print('tsmc composed: controller failed to start', file=sys.stderr)
                    return 1
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, driver.request_stop)
        ex = EventsExecutor(context=driver.context)
        ex.add_node(ctrl)
        ex.add_node(driver)
        # One process: the higher of the two nodes' sched_priority applies to both.
        driver.get_logger().info(set_realtime_priority(max(driver.dp.sched_priority,
                                                           ctrl.p.sched_priority)))
        driver.get_logger().info(freeze_gc(driver.dp.gc_freeze and ctrl.p.gc_freeze))
        # the tighter of the two (0, the platform's 50 us, only if both ask for it)
        slack = [s for s in (driver.dp.timer_slack_ns, ctrl.p.timer_slack_ns) if s]
        driver.get_logger().info(set_timer_slack(min(slack) if slack else 0))
        # one process: the CPUs either node asks for (none: the kernel's choice)
        driver.get_logger().info(set_cpu_affinity(driver.dp.cpu_affinity, ctrl.p.cpu_affinity))
        rc = driver.run(ex)      # ends with the driver's flush and final announcement
        # Then the controller's: its writers must deliver the run's tail before they go away.
        ctrl.flush_on_exit()
        return rc
    finally:
        teardown(ex, driver, ctrl)


if __name__ == '__main__':
    sys.exit(main())
