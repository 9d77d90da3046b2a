"""Command-line plumbing shared by the nodes: ROS-argument errors and a stop flag for signals.

Not part of the pure core (imports rclpy).
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
from types import FrameType

from rclpy._rclpy_pybind11 import RCLInvalidROSArgsError
from rclpy.utilities import remove_ros_args


def parse_node_args(parser: argparse.ArgumentParser, prog: str,
                    argv: list[str]) -> argparse.Namespace | None:
    """Parse the non-ROS arguments; None (after printing why) if ``--ros-args`` do not parse,
    e.g. ``-p name:=<not YAML>``: the caller exits 2 without a traceback."""
    try:
        return parser.parse_args(remove_ros_args([prog, *argv])[1:])
    except RCLInvalidROSArgsError as exc:
        print(f'{prog}: error: invalid --ros-args: {exc}', file=sys.stderr)
        return None


def set_realtime_priority(priority: int) -> str:
    """Put every thread of this process (the executor's and the middleware's; threads started
    later inherit it) in ``SCHED_FIFO`` at ``priority`` (1-99); 0 leaves normal scheduling.

    Returns what was done, for the log. Without the permission (root, CAP_SYS_NICE or an
    ``rtprio`` limit) it changes nothing and says so: the node still runs, without priority.
    A sample loop that shares its cores with a recorder and other processes misses fewer
    deadlines in the FIFO class (measured in BENCHMARKS.md, item 4).
    """
    if priority == 0:
        return 'normal scheduling (sched_priority 0)'
    if not hasattr(os, 'sched_setscheduler'):
        return f'sched_priority {priority} ignored: no SCHED_FIFO on this platform'
    param = os.sched_param(priority)
    try:
        tids = [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        tids = [0]
    try:
        for tid in tids:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            except ProcessLookupError:
                pass            # a thread that ended meanwhile
    except PermissionError:
        return (f'sched_priority {priority} not applied: SCHED_FIFO is not permitted for this '
                'user (needs root, CAP_SYS_NICE or an rtprio limit in '
                '/etc/security/limits.conf); running with normal scheduling')
    return f'SCHED_FIFO priority {priority} for {len(tids)} threads'


class StopFlag:
    """Set by SIGINT/SIGTERM instead of rclpy's handler, which shuts the context down at once:
    a node that must finish a file or deliver its queue polls this flag and stops cleanly."""

    def __init__(self) -> None:
        self.signum = 0
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)

    def __call__(self, signum: int, _frame: FrameType | None) -> None:
        self.signum = signum

    def __bool__(self) -> bool:
        return self.signum != 0
