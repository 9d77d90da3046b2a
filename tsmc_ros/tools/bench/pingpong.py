"""Ceiling of item 1: bare rclpy ping-pong of sensor_msgs/JointState between two processes.

Same QoS, same EventsExecutor + ``spin_once`` wait as the driver, and the same CDR-bytes
transport as the nodes (``cdr``); also with rclpy message objects (``msg``), for reference.
Measured before and after the loops of every repetition; the faster of the two is the ceiling.
"""
from __future__ import annotations

import json
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np

from tsmc_ros.tools.bench.common import PERIOD_NS, Runner, check, load, wait_line
from tsmc_ros.tools.bench.stats import Rep

PING = '/tsmc_bench/ping'
PONG = '/tsmc_bench/pong'
TRANSPORTS = ('cdr', 'msg')


def _ros_qos() -> Any:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from tsmc_ros import topics
    return QoSProfile(depth=topics.DEPTH_1KHZ, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)


def _joint_state() -> Any:
    from sensor_msgs.msg import JointState

    from tsmc_ros import topics
    m = JointState()
    m.name = list(topics.JOINT_NAMES)
    m.position = [0.1, -0.2, 0.3]
    m.effort = [1.0, 2.0, 3.0]
    return m


def role_pong(result: Path, argv: list[str]) -> int:
    """Answer every ping (JointState) with a pong (JointState) carrying its stamp.

    argv[0] = transport: ``msg`` (rclpy message objects) or ``cdr`` (bytes: a ``raw=True``
    subscription decoded and a reply encoded with :mod:`tsmc_ros.io.cdr`, as the nodes do).
    """
    import rclpy
    from rclpy.experimental import EventsExecutor
    from tsmc_ros.nodes.node_cli import init_rclpy
    from sensor_msgs.msg import JointState

    from tsmc_ros.io import cdr

    from tsmc_ros import topics

    init_rclpy('tsmc bench pong')
    stop = [False]
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.__setitem__(0, True))
    node = rclpy.create_node('tsmc_bench_pong')
    qos = _ros_qos()
    pub = node.create_publisher(JointState, PONG, qos)
    reply = _joint_state()
    answered = [0]

    def on_ping(msg: JointState) -> None:
        reply.header.stamp = msg.header.stamp
        reply.effort = list(msg.position)
        pub.publish(reply)
        answered[0] += 1

    dec, enc = cdr.JointStateDecoder(), cdr.JointStateEncoder(topics.JOINT_NAMES, (0, 0, 3))

    def on_ping_cdr(raw: bytes) -> None:
        m = dec.decode(raw)
        pub.publish(enc.encode(m.stamp_ns, (), (), m.position))
        answered[0] += 1

    if argv and argv[0] == 'cdr':
        node.create_subscription(JointState, PING, on_ping_cdr, qos, raw=True)
    else:
        node.create_subscription(JointState, PING, on_ping, qos)
    ex = EventsExecutor(context=node.context)
    ex.add_node(node)
    print('tsmc_bench pong: ready', flush=True)
    while not stop[0]:
        ex.spin_once(timeout_sec=0.05)
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    result.write_text(json.dumps({'answered': answered[0]}))
    return 0


def role_ping(result: Path, argv: list[str]) -> int:
    """``count`` round trips JointState -> JointState, each waited for as the driver waits.

    argv: count, transport (``msg`` or ``cdr``, as :func:`role_pong`) and, optionally, the
    driver's ``lockstep_busy_wait`` (s): each reply is then polled for that long before the
    executor waits, as the driver polls for its command (``cdr`` only).
    """
    import rclpy
    from rclpy.experimental import EventsExecutor
    from tsmc_ros.nodes.node_cli import init_rclpy, poll_subscription
    from sensor_msgs.msg import JointState

    from tsmc_ros.io import cdr

    from tsmc_ros import topics

    count = int(argv[0])
    use_cdr = len(argv) > 1 and argv[1] == 'cdr'
    busy_ns = int(round(float(argv[2]) * 1e9)) if len(argv) > 2 else 0
    if busy_ns and not use_cdr:
        raise ValueError('a busy wait is measured over the cdr transport only')
    init_rclpy('tsmc bench ping')
    node = rclpy.create_node('tsmc_bench_ping')
    qos = _ros_qos()
    pub = node.create_publisher(JointState, PING, qos)
    got = [-1]

    def on_pong(msg: JointState) -> None:
        got[0] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    dec, enc = cdr.JointStateDecoder(), cdr.JointStateEncoder(topics.JOINT_NAMES, (3, 0, 3))

    def on_pong_cdr(raw: bytes) -> None:
        got[0] = dec.decode(raw).stamp_ns

    if use_cdr:
        sub = node.create_subscription(JointState, PONG, on_pong_cdr, qos, raw=True)
    else:
        sub = node.create_subscription(JointState, PONG, on_pong, qos)
    ex = EventsExecutor(context=node.context)
    ex.add_node(node)
    end = time.monotonic() + 30.0
    while (node.count_subscribers(PING) < 1 or node.count_publishers(PONG) < 1) and \
            time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    msg = _joint_state()
    warmup = max(count // 20, 50)
    rtt = np.zeros(count, dtype=np.int64)
    timeouts = 0
    t_first = 0
    for i in range(-warmup, count):
        stamp = (i + warmup) * PERIOD_NS
        t0 = time.perf_counter_ns()
        if i == 0:
            t_first = t0
        if use_cdr:
            pub.publish(enc.encode(stamp, msg.position, (), msg.effort))
        else:
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            pub.publish(msg)
        deadline = t0 + 1_000_000_000
        if busy_ns:
            poll_subscription(sub, on_pong_cdr, time.perf_counter_ns() + busy_ns,
                              lambda: got[0] == stamp)
        while got[0] != stamp:
            rem = (deadline - time.perf_counter_ns()) * 1e-9
            if rem <= 0:
                timeouts += 1
                break
            ex.spin_once(timeout_sec=rem)
        if i >= 0:
            rtt[i] = time.perf_counter_ns() - t0
    wall = (time.perf_counter_ns() - t_first) * 1e-9
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    result.write_text(json.dumps({
        'count': count, 'wall': wall, 'rate': count / wall, 'timeouts': timeouts,
        'rtt_p50_us': float(np.median(rtt)) * 1e-3,
        'rtt_p99_us': float(np.percentile(rtt, 99)) * 1e-3}))
    return 0


def measure(runner: Runner, r: int, transport: str, busy_wait: float = 0.0) -> dict[str, Any]:
    """One ping-pong run over ``transport``: the ping's result (rate, round-trip times).
    ``busy_wait`` (s): the ping first polls for each reply that long, as the driver does for
    its command with ``lockstep_busy_wait``."""
    tag = f'{transport}{"_busy" if busy_wait else ""}{r}'
    res_pong = runner.workdir / f'pong_{tag}.json'
    res_ping = runner.workdir / f'ping_{tag}.json'
    pong = runner.role('pong', 'pong', res_pong, transport)
    try:
        wait_line(pong, 'pong: ready', 60.0)
        ping = runner.role('ping', 'ping', res_ping, str(runner.cfg.pingpong_count), transport,
                           *([repr(busy_wait)] if busy_wait else []))
        ping.wait(120.0)
        check(ping, 'ping-pong')
    finally:
        pong.stop()
    lever = ', busy wait' if busy_wait else ''
    runner.record_mem(ping, f'ping-pong ({transport}{lever}): ping')
    runner.record_mem(pong, f'ping-pong ({transport}{lever}): pong')
    return load(res_ping)


def key(transport: str, after: bool = False) -> str:
    """Where a repetition keeps the ping-pong over ``transport`` (``after`` the loops)."""
    return ('pingpong' if transport == 'cdr' else 'pingpong_msg') + ('2' if after else '')


def ceiling(rep: Rep, transport: str = 'cdr') -> float:
    """Round trips/s: the better of the runs before and after the loops."""
    return max(rep[key(transport)]['rate'], rep[key(transport, True)]['rate'])
