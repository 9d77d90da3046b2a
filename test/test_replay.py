"""Replay over real rclpy: bytes, order and timing of a bag republished by ``tsmc replay``."""
from __future__ import annotations

import subprocess
import time
from pathlib import Path
from typing import Any

from conftest import start, tsmc_cmd
from tsmc_ros.io import bag
from tsmc_ros import topics

J = list(topics.JOINT_NAMES)


def _bag(path: Path, n: int) -> list[bytes]:
    w = bag.BagWriter(path)
    w.add_topic(topics.JOINT_STATES, 'sensor_msgs/msg/JointState', [bag.QosProfile()])
    w.add_topic(topics.CURRENT_CMD, 'sensor_msgs/msg/JointState', [bag.QosProfile()])
    data = []
    for k in range(n):
        d = bag.encode_joint_state(k * 10**6, J, [k, 0.0, 1.0])
        data.append(d)
        # log times deliberately unlike the stamps: header timing must not use them
        w.write(topics.JOINT_STATES, d, 5 * 10**9 + 3 * k * 10**6)
        w.write(topics.CURRENT_CMD, bag.encode_joint_state(k * 10**6, J, [], [], [1, 2, 3]),
                5 * 10**9 + 3 * k * 10**6)
    w.close()
    return data


def _listen(ctx: Any, proc: subprocess.Popen[str], want: int) -> tuple[list[tuple[float, bytes]],
                                                                       list[int], list[int]]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    node = rclpy.create_node('replay_listener', context=ctx)
    got: list[tuple[float, bytes]] = []
    clock: list[int] = []
    cmd: list[int] = []
    q = QoSProfile(depth=topics.DEPTH_1KHZ)
    # the time each message was written, by the replay's middleware (source_timestamp): when
    # this process ran the callback would add its own stalls to the replay's timing
    node.create_subscription(JointState, topics.JOINT_STATES,
                             lambda d, info: got.append((info['source_timestamp'] * 1e-9, d)),
                             q, raw=True)
    node.create_subscription(JointState, topics.CURRENT_CMD,
                             lambda d: cmd.append(bag.header_stamp_ns(d)), q, raw=True)
    node.create_subscription(Clock, topics.CLOCK,
                             lambda m: clock.append(m.clock.sec * 10**9 + m.clock.nanosec), q)
    ex = SingleThreadedExecutor(context=ctx)     # (EventsExecutor passes no MessageInfo)
    ex.add_node(node)
    end = time.monotonic() + 60
    while time.monotonic() < end and (proc.poll() is None or len(got) < want):
        ex.spin_once(timeout_sec=0.05)
        if proc.poll() is not None and len(got) < want:
            # the replay is done: take what is still queued here (spin_once runs one callback)
            # until nothing has come for 1 s
            quiet = time.monotonic() + 1.0
            while len(got) < want and time.monotonic() < quiet:
                n = len(got) + len(cmd) + len(clock)
                ex.spin_once(timeout_sec=0.05)
                if len(got) + len(cmd) + len(clock) > n:
                    quiet = time.monotonic() + 1.0
            break
    ex.shutdown()
    node.destroy_node()
    return got, clock, cmd


def pacing_drift(got: list[tuple[float, bytes]], rate: float) -> float:
    """How far the replay's send times drift from the header schedule over the run (s):
    lateness_i = sent_i - stamp_i / rate is constant (the start time) when the replay keeps the
    schedule. A stall of the replay only delays sends: compare the smallest lateness of the
    first and of the second half, which a stall moves only if it spans a whole half, where the
    span between two single messages moves with any stall at either end."""
    import numpy as np
    t = np.array([a for a, _ in got])
    s = np.array([bag.header_stamp_ns(d) for _, d in got]) * 1e-9
    late = t - s / rate
    h = len(late) // 2
    return float(late[h:].min() - late[:h].min())


def test_replay_bytes_order_timing_and_clock(tmp_path: Path, ros_env: dict[str, str],
                                             ros_context: Any) -> None:
    data = _bag(tmp_path / 'b', 400)
    p = start(tsmc_cmd('replay', str(tmp_path / 'b'), '--clock', '--topics', topics.JOINT_STATES,
                       '--wait-subscribers', '1'), ros_env)
    got, clock, cmd = _listen(ros_context, p, 400)
    out = p.communicate(timeout=30)[0]
    assert p.returncode == 0, out
    assert 'tsmc_replay: done, 400 messages' in out
    assert [d for _, d in got] == data                 # same bytes, same order
    assert cmd == []                                   # topic filter
    assert clock[:5] == [0, 10**6, 2 * 10**6, 3 * 10**6, 4 * 10**6] and clock[-1] == 399 * 10**6
    # original (header) timing: message i leaves at wall0 + stamp_i; log times (3 ms apart)
    # would drift 0.8 s behind that over the run, as-fast-as-possible 0.4 s ahead of it
    drift = pacing_drift(got, rate=1.0)          # off schedule: -0.2 s or +0.4 s
    print(f'FIGURE replay_pacing_drift_s = {drift:.4f}')
    assert abs(drift) < 0.1, drift


def test_replay_rate_and_start_offset(tmp_path: Path, ros_env: dict[str, str],
                                      ros_context: Any) -> None:
    data = _bag(tmp_path / 'b', 600)
    p = start(tsmc_cmd('replay', str(tmp_path / 'b'), '--rate', '2', '--start-offset', '0.2',
                       '--wait-subscribers', '1'), ros_env)
    got, clock, cmd = _listen(ros_context, p, 400)
    out = p.communicate(timeout=30)[0]
    assert p.returncode == 0, out
    assert [d for _, d in got] == data[200:]
    assert cmd == list(range(200 * 10**6, 600 * 10**6, 10**6)) and clock == []
    # rate 2: the 399 ms of stamps go out over 0.1995 s; as fast as possible the drift would
    # be -0.1 s, at rate 1 +0.1 s
    drift = pacing_drift(got, rate=2.0)
    print(f'FIGURE replay_pacing_drift_rate2_s = {drift:.4f}')
    assert abs(drift) < 0.06, drift


def test_replay_errors(tmp_path: Path, ros_env: dict[str, str]) -> None:
    _bag(tmp_path / 'b', 3)
    r = subprocess.run(tsmc_cmd('replay', str(tmp_path / 'b'), '--topics', '/nope'),
                       env=ros_env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "topics not in" in r.stderr and '/nope' in r.stderr
    r = subprocess.run(tsmc_cmd('replay', str(tmp_path / 'missing')), env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and 'no bag at' in r.stderr
