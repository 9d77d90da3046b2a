"""``tsmc replay BAG``: republish a bag's serialized messages with their original timing.

    tsmc replay BAG [--rate R] [--start-offset S] [--topics T ...] [--clock]
                    [--timing header|log] [--loop] [--wait-subscribers N] [--ros-args ...]

Timing ``header`` (default) schedules each message at its header stamp (``std_msgs/Header`` or
``/clock``'s time; messages without a usable stamp, e.g. a trajectory stamped 0 = "start now",
keep their log-time offset from the previous stamped message); ``log`` uses MCAP log times.
Message i goes out at wall time ``t_wall0 + (tau_i - tau_0 - S) / R`` (absolute deadlines, no
drift); ``--rate 0`` publishes as fast as possible. ``--clock`` publishes rosgraph_msgs/Clock =
tau_i before each new time. Publishers use the recorded reliability/durability with depth
``DEPTH_1KHZ``. Prints ``tsmc_replay: done, <n> messages`` at the end, once the subscribers
acknowledged them (bounded wait, also on SIGINT/SIGTERM, which exit 0).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from tsmc_ros import topics
from tsmc_ros.io.bag import RawMessage, header_stamp_ns, iter_raw, read_info
from tsmc_ros.errors import TsmcError
from tsmc_ros.nodes.recorder import msg_class
from tsmc_ros.nodes.node_cli import StopFlag, flush_publishers, parse_node_args, teardown

# types whose CDR starts with a stamp (Header or builtin_interfaces/Time)
_STAMPED = {'sensor_msgs/msg/JointState', 'trajectory_msgs/msg/JointTrajectory',
            'diagnostic_msgs/msg/DiagnosticArray', 'rosgraph_msgs/msg/Clock'}


def schedule(msgs: list[RawMessage], timing: str) -> list[int]:
    """Time key (ns) of each message, non-decreasing, in the order given (log order)."""
    keys: list[int] = []
    last_key: int | None = None
    last_log = 0
    for m in msgs:
        k = None
        if timing == 'header' and m.msgtype in _STAMPED and len(m.data) >= 12:
            s = header_stamp_ns(m.data)
            if s > 0 or m.msgtype != 'trajectory_msgs/msg/JointTrajectory':
                k = s
        if k is None:
            k = m.log_time if timing == 'log' or last_key is None else \
                last_key + max(0, m.log_time - last_log)
        keys.append(k)
        last_key, last_log = k, m.log_time
    return keys


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(prog='tsmc replay', description=__doc__.split('\n')[0])
    ap.add_argument('bag', type=Path)
    ap.add_argument('--rate', type=float, default=1.0, help='time factor; 0 = no waiting')
    ap.add_argument('--start-offset', type=float, default=0.0, help='s to skip at the start')
    ap.add_argument('--topics', nargs='+', help='only these topics')
    ap.add_argument('--clock', action='store_true', help='publish /clock')
    ap.add_argument('--timing', choices=('header', 'log'), default='header')
    ap.add_argument('--loop', action='store_true')
    ap.add_argument('--wait-subscribers', type=int, default=0,
                    help='before starting, wait until every publisher has N subscribers')
    ap.add_argument('--wait-timeout', type=float, default=30.0)
    args = parse_node_args(ap, 'tsmc replay', argv)
    if args is None:
        return 2
    if args.rate < 0:
        print('tsmc replay: error: --rate must be >= 0', file=sys.stderr)
        return 2
    try:
        info = read_info(args.bag)
        sel = [t for t in info.topics if args.topics is None or t in args.topics]
        if args.topics:
            missing = sorted(set(args.topics) - set(info.topics))
            if missing:
                raise TsmcError(f'topics not in {args.bag}: {missing}; it has '
                                f'{sorted(info.topics)}')
        if args.clock:
            sel = [t for t in sel if t != topics.CLOCK]   # we publish our own clock
        msgs = list(iter_raw(args.bag, sel))
    except TsmcError as exc:
        print(f'tsmc replay: error: {exc}', file=sys.stderr)
        return 2            # bad input (a missing, broken or foreign bag): exit 2 as every tool
    keys = schedule(msgs, args.timing)
    order = sorted(range(len(msgs)), key=lambda i: keys[i])
    if keys:
        k0 = keys[order[0]] + int(args.start_offset * 1e9)
        order = [i for i in order if keys[i] >= k0]

    rclpy.init(args=['tsmc replay', *argv], signal_handler_options=SignalHandlerOptions.NO)
    stop = StopFlag()
    node = rclpy.create_node('tsmc_replay')
    ex = EventsExecutor()
    ex.add_node(node)
    pubs = {}
    for t in sel:
        q = info.qos.get(t) or [{}]
        rel = ReliabilityPolicy.BEST_EFFORT if any(
            x.get('reliability') == 'best_effort' for x in q) else ReliabilityPolicy.RELIABLE
        dur = DurabilityPolicy.TRANSIENT_LOCAL if all(
            x.get('durability') == 'transient_local' for x in q) else DurabilityPolicy.VOLATILE
        pubs[t] = node.create_publisher(msg_class(info.topics[t]), t,
                                        QoSProfile(depth=topics.DEPTH_1KHZ, reliability=rel,
                                                   durability=dur))
    clock_pub = None
    if args.clock:
        from rosgraph_msgs.msg import Clock
        clock_pub = node.create_publisher(Clock, topics.CLOCK, QoSProfile(
            depth=topics.DEPTH_1KHZ))
    sent = 0
    try:
        if args.wait_subscribers:
            end = time.monotonic() + args.wait_timeout
            while not stop and time.monotonic() < end and not all(
                    p.get_subscription_count() >= args.wait_subscribers for p in pubs.values()):
                ex.spin_once(timeout_sec=0.02)
        print(f'tsmc_replay: ready, {len(order)} messages on {len(sel)} topics', flush=True)
        while not stop:
            wall0 = time.monotonic()
            last = None
            for i in order:
                if stop:
                    break
                if args.rate > 0:
                    dl = wall0 + (keys[i] - k0) * 1e-9 / args.rate
                    while not stop and (now := time.monotonic()) < dl:
                        ex.spin_once(timeout_sec=min(0.1, dl - now))
                if clock_pub is not None and keys[i] != last:
                    c = clock_pub.msg_type()
                    c.clock.sec, c.clock.nanosec = divmod(keys[i], 10**9)
                    clock_pub.publish(c)
                last = keys[i]
                pubs[msgs[i].topic].publish(msgs[i].data)
                sent += 1
            if not args.loop:
                break
        # the reliable readers must have the last samples before the publishers go away
        flush_publishers(node, [*pubs.values(), *([clock_pub] if clock_pub else [])])
        print(f'tsmc_replay: done, {sent} messages', flush=True)
    finally:
        teardown(ex, node)
    return 0


if __name__ == '__main__':
    sys.exit(main())
