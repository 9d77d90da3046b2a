"""Command-line plumbing shared by the nodes: ROS-argument errors and a stop flag for signals.

Not part of the pure core (imports rclpy).
"""
from __future__ import annotations

import argparse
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
