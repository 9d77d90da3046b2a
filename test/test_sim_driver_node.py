"""sim_driver over real rclpy: the driver runs as its own process (``tsmc sim-driver``); this test
process is the controller. DDS on loopback, one domain per test (conftest)."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from conftest import start, tsmc_cmd
from sim_driver.plant import ArmPlant, PlantParams

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from tsmc_ros import topics
from tsmc_ros.io.config import config_path

NAMES = ['joint1', 'joint2', 'joint3']
QOS = QoSProfile(depth=topics.DEPTH_1KHZ, reliability=ReliabilityPolicy.RELIABLE)
Policy = Callable[[int], list[tuple[list[str], list[float], int]]]   # k -> [(names, effort, stamp)]


def stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def command(k: int) -> np.ndarray:
    """Deterministic test command for sample k (A), joint1..3 order."""
    return np.array([0.8 * np.sin(k / 40.0), 1.45 + 0.5 * np.cos(k / 25.0), 0.3 - 0.002 * k])


class Controller:
    """The test side: subscribes the driver's topics, answers samples with ``policy``."""

    def __init__(self, ctx: Any, policy: Policy) -> None:
        self.node = rclpy.create_node('test_controller', context=ctx)
        self.policy = policy
        self.js: dict[int, JointState] = {}
        self.gt: dict[int, JointState] = {}
        self.gt_order: list[int] = []
        self.dup_mismatch = 0
        self.diag: list[dict[str, str]] = []
        self.pub = self.node.create_publisher(JointState, topics.CURRENT_CMD, QOS)
        self.node.create_subscription(JointState, topics.JOINT_STATES, self._on_js, QOS)
        self.node.create_subscription(JointState, topics.GROUND_TRUTH, self._on_gt, QOS)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, 10)
        self.ex = EventsExecutor(context=ctx)
        self.ex.add_node(self.node)

    def _on_js(self, msg: JointState) -> None:
        s = stamp_ns(msg)
        if s in self.js:
            if list(self.js[s].position) != list(msg.position):
                self.dup_mismatch += 1
        self.js[s] = msg
        # Answer every copy of a sample (the driver re-publishes if an answer got lost), as the
        # real controller does with its cached command.
        for names, effort, st in self.policy(s // 1_000_000):
            cmd = JointState()
            cmd.name = names
            cmd.effort = [float(x) for x in effort]
            st = s if st < 0 else st
            cmd.header.stamp.sec, cmd.header.stamp.nanosec = divmod(st, 1_000_000_000)
            self.pub.publish(cmd)

    def _on_gt(self, msg: JointState) -> None:
        s = stamp_ns(msg)
        if s in self.gt and list(self.gt[s].position) != list(msg.position):
            self.dup_mismatch += 1
        if s not in self.gt:
            self.gt_order.append(s)
        self.gt[s] = msg

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.startswith('sim_driver'):
                d = {kv.key: kv.value for kv in st.values}
                d['_level'] = int.from_bytes(st.level, 'little') if isinstance(st.level, bytes) \
                    else int(st.level)
                d['_message'] = st.message
                self.diag.append(d)

    def spin_for(self, seconds: float, until: Callable[[], bool] | None = None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            self.ex.spin_once(timeout_sec=0.01)

    def run(self, proc: subprocess.Popen[str], timeout: float = 60.0) -> str:
        """Spin until the driver exits (then drain); its output."""
        end = time.monotonic() + timeout
        while proc.poll() is None and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)
        if proc.poll() is None:
            proc.kill()
            out = proc.communicate()[0]
            pytest.fail(f'driver did not finish within {timeout} s:\n{out}')
        self.spin_for(0.3)
        return proc.communicate()[0]

    def stop(self, proc: subprocess.Popen[str], sig: int) -> str:
        """Signal the driver and spin until it exits; its output."""
        proc.send_signal(sig)
        return self.run(proc, timeout=20.0)

    def close(self, proc: subprocess.Popen[str] | None = None) -> None:
        """Destroy this node, and kill the driver ``proc`` if it is still running."""
        if proc is not None and proc.poll() is None:
            proc.kill()
        self.ex.shutdown()
        self.node.destroy_node()


def driver(env: dict[str, str], *params: str, params_file: str = '') -> subprocess.Popen[str]:
    args = ['sim-driver', '--ros-args']
    if params_file:
        args += ['--params-file', params_file]
    # No discovery grace (4 s by default, for a recorder started before the driver: tested in
    # test_no_loss.py): these tests count the subscribers the driver must wait for. Last, so
    # that it is not overridden by the params file.
    for p in (*params, 'discovery_wait:=0.0'):
        args += ['-p', p]
    return start(tsmc_cmd(*args), env)


def answer_all(k: int) -> list[tuple[list[str], list[float], int]]:
    u = command(k)
    # Shuffled joint order: the driver must map names, not positions.
    return [(['joint3', 'joint1', 'joint2'], [u[2], u[0], u[1]], -1)]


def replay_in_process(cmds: list[np.ndarray]) -> list[np.ndarray]:
    """The in-process backend's view: ArmPlant with the same command sequence."""
    out = []
    with ArmPlant(PlantParams.default(), seed=0) as plant:
        out.append(np.concatenate([plant.q, plant.q_dot, plant.current, plant.measure(),
                                   plant.tau_joint]))
        for u in cmds:
            plant.step(u)
            out.append(np.concatenate([plant.q, plant.q_dot, plant.current, plant.measure(),
                                       plant.tau_joint]))
    return out


def traj(c: Controller, n: int) -> list[np.ndarray]:
    rows = []
    for k in range(n):
        s = k * 1_000_000
        g, j = c.gt[s], c.js[s]
        rows.append(np.concatenate([np.array(g.position), np.array(g.velocity), np.array(g.effort),
                                    np.array(j.position), np.array(j.effort)]))
    return rows


def test_lockstep_is_deterministic_and_equals_in_process(ros_context: Any, ros_env: dict[str, str]
                                                         ) -> None:
    K = 200
    runs = []
    for run in range(3):
        c = Controller(ros_context, answer_all)
        # The second run takes the shipped YAML as a params file: the same defaults. The third
        # polls for each command (lockstep_busy_wait) before it blocks: the same run.
        pf = str(config_path('sim_driver')) if run == 1 else ''
        busy = ('lockstep_busy_wait:=0.002',) if run == 2 else ()
        try:
            out = c.run(driver(ros_env, f'duration:={K * 1e-3}', *busy, params_file=pf))
        finally:
            c.close()
        assert 'stopped at sample 200' in out, out
        assert sorted(c.gt) == [k * 1_000_000 for k in range(K + 1)], out
        assert c.gt_order == sorted(c.gt_order)
        assert c.dup_mismatch == 0
        assert list(c.js[0].name) == NAMES and len(c.js[0].velocity) == 0
        runs.append(traj(c, K + 1))
        assert c.diag and c.diag[-1]['steps'] == str(K) and c.diag[-1]['rejected'] == '0'
    expected = replay_in_process([command(k) for k in range(K)])
    for k in range(K + 1):
        assert np.array_equal(runs[0][k], runs[1][k]), k           # bit-identical reruns
        assert np.array_equal(runs[0][k], runs[2][k]), k           # polled: the same run
        assert np.array_equal(runs[0][k], expected[k]), k          # = in-process backend
    assert np.max(np.abs(expected[-1][:3])) > 1e-3                 # the arm did move


def test_watchdog_zeroes_current_in_lockstep(ros_context: Any, ros_env: dict[str, str]) -> None:
    u = [1.0, 1.0, 1.0]
    c = Controller(ros_context, lambda k: [(NAMES, u, -1)] if k <= 40 else [])
    try:
        out = c.run(driver(ros_env, 'duration:=0.06', 'lockstep_timeout:=0.02',
                           'lockstep_retries:=1', 'watchdog_timeout:=0.005'))
    finally:
        c.close()
    assert 'stopped at sample 60' in out, out
    eff = {s // 1_000_000: list(m.effort) for s, m in c.gt.items()}
    # Sample k shows the current applied over [t_k-1, t_k]. Commands answered k <= 40; the
    # command of 40 is held while younger than 5 ms (steps 41..44), then zero from step 45 on.
    for k in range(1, 42):
        assert eff[k] == u, k
    for k in range(42, 46):
        assert eff[k] == u, k
    for k in range(46, 61):
        assert eff[k] == [0.0, 0.0, 0.0], k
    d = c.diag[-1]
    assert d['watchdog'] == 'tripped' and d['watchdog_trips'] == '1'
    # samples 41..60 time out; a 20 ms wait can also expire once under a platform stall
    assert int(d['lockstep_timeouts']) >= 20
    # a re-publication within each timed-out wait (under load a 20 ms wait may end before it)
    assert int(d['republished']) >= 10


def test_bad_commands_are_rejected_and_counted(ros_context: Any, ros_env: dict[str, str]) -> None:
    K = 100
    nan = float('nan')
    sent_bad: set[int] = set()

    def policy(k: int) -> list[tuple[list[str], list[float], int]]:
        u = command(k).tolist()
        bad = {3: (NAMES, [u[0], nan, u[2]], -1),                       # non-finite
               5: (['joint1', 'joint2', 'wrist'], u, -1),               # unknown name
               7: (['joint1', 'joint2'], u[:2], -1),                    # missing name
               9: (NAMES, u[:2], -1),                                   # wrong length
               1: (NAMES, [9.0, 9.0, 9.0], (k + 5) * 1_000_000)}        # other stamp: stale
        first = [bad[k % 10]] if k % 10 in bad and k not in sent_bad else []
        sent_bad.add(k)
        return first + [(NAMES, u, -1)]

    c = Controller(ros_context, policy)
    try:
        out = c.run(driver(ros_env, f'duration:={K * 1e-3}'))
    finally:
        c.close()
    assert 'stopped at sample 100' in out, out
    d = c.diag[-1]
    assert d['rejected_non_finite'] == '10' and d['rejected_names'] == '20'
    assert d['rejected_length'] == '10' and d['rejected'] == '40'
    assert d['stale_commands'] == '10' and d['steps'] == str(K)
    # Only the good commands were applied.
    expected = replay_in_process([command(k) for k in range(K)])
    got = traj(c, K + 1)
    for k in range(K + 1):
        assert np.array_equal(got[k], expected[k]), k


@pytest.mark.realtime
def test_realtime_counts_misses_and_holds(ros_context: Any, ros_env: dict[str, str]) -> None:
    K = 500
    skipped = {k for k in range(K) if k % 25 == 10}
    c = Controller(ros_context, lambda k: [] if k in skipped else answer_all(k))
    try:
        out = c.run(driver(ros_env, 'mode:=realtime', f'duration:={K * 1e-3}',
                           'watchdog_timeout:=0.01'))
    finally:
        c.close()
    assert 'stopped at sample 500' in out, out
    d = c.diag[-1]
    assert d['mode'] == 'realtime' and d['steps'] == str(K)
    assert int(d['deadline_misses']) >= len(skipped)
    assert float(d['achieved_rate_hz']) > 0 and float(d['period_jitter_max_us']) > 0
    # A skipped sample k holds the previous command over [t_k, t_k+1] (seen at sample k + 1),
    # unless the machine also made k - 1 miss: most of them must show the hold.
    # Samples the driver itself skipped after a platform stall are not published at all.
    held = seen = 0
    for k in skipped:
        prev, nxt = c.gt.get(k * 1_000_000), c.gt.get((k + 1) * 1_000_000)
        if prev is None or nxt is None:
            continue
        seen += 1       # effort of sample k: applied over [t_k-1, t_k]; of k + 1: over [t_k, t_k+1]
        held += bool(np.array_equal(np.array(nxt.effort), np.array(prev.effort)))
    # (on a loaded 2-core VM the driver skips many stalled samples itself, so only 5-9 of the
    # 20 had both neighbours published in some runs, all of them held: the hold is the claim)
    assert seen >= 3 and held >= seen // 2, (seen, held, d)
    skipped_by_driver = int(d['skipped_samples'])
    assert len(c.gt) == K + 1 - skipped_by_driver    # every other sample went out once
    # Same plant as lockstep: replaying the currents the driver applied (effort of sample k + 1)
    # in process reproduces the realtime states exactly, up to the first unpublished sample.
    n = 0
    while (n + 1) * 1_000_000 in c.gt and n < K:
        n += 1
    applied = [np.array(c.gt[(k + 1) * 1_000_000].effort) for k in range(n)]
    expected = replay_in_process(applied)
    for k in range(n + 1):
        g = c.gt[k * 1_000_000]
        assert np.array_equal(np.concatenate([g.position, g.velocity]), expected[k][:6]), k


def test_pause_reset_and_sigint(ros_context: Any, ros_env: dict[str, str]) -> None:
    c = Controller(ros_context, lambda k: [(NAMES, [0.0, 2.5, 0.5], -1)])
    pause = c.node.create_client(SetBool, '/sim_driver/pause')
    reset = c.node.create_client(Trigger, '/sim_driver/reset')
    proc = driver(ros_env, 'duration:=0.0')
    try:
        c.spin_for(30.0, lambda: len(c.gt) >= 100)
        assert len(c.gt) >= 100, 'driver produced no samples'

        def call(client: Any, req: Any) -> Any:
            assert client.wait_for_service(timeout_sec=10.0)
            fut = client.call_async(req)
            c.spin_for(10.0, fut.done)
            assert fut.done()
            return fut.result()

        assert call(pause, SetBool.Request(data=True)).success
        c.spin_for(0.2)
        n_paused = len(c.gt)
        c.spin_for(0.3)
        assert len(c.gt) == n_paused                     # no samples while paused
        assert call(pause, SetBool.Request(data=False)).success
        c.spin_for(10.0, lambda: len(c.gt) >= n_paused + 50)
        assert len(c.gt) >= n_paused + 50
        before = max(c.gt)
        assert np.array(c.gt[before].position)[1] > 1e-3    # the arm moved up
        assert call(reset, Trigger.Request()).success
        c.spin_for(10.0, lambda: len(c.gt) >= n_paused + 100)
        after = sorted(s for s in c.gt if s > before)
        assert after, 'no samples after reset'
        first = c.gt[after[0]]
        # The first sample after the reset: initial state, later stamp (clock stays monotonic).
        assert np.array_equal(np.array(first.position), np.zeros(3)) or \
            np.array_equal(np.array(c.gt[after[1]].position), np.zeros(3))
        assert c.gt_order == sorted(c.gt_order)
        out = c.stop(proc, signal.SIGINT)
    finally:
        c.close(proc)
    assert proc.returncode == 0, out
    assert "'resets': 1" in out


@pytest.mark.realtime
def test_realtime_without_controller_and_sigterm(ros_context: Any, ros_env: dict[str, str]) -> None:
    c = Controller(ros_context, lambda k: [])
    proc = driver(ros_env, 'mode:=realtime', 'wait_for_subscribers:=0', 'publish_velocity:=true',
                  'sched_priority:=5', 'timer_slack_ns:=1')
    try:
        c.spin_for(30.0, lambda: len(c.js) >= 200)
        assert len(c.js) >= 200
        # sched_priority: every thread in SCHED_FIFO 5 where permitted (root, CAP_SYS_NICE),
        # else normal scheduling; the policy read back from the kernel must match the log.
        tids = [int(t) for t in os.listdir(f'/proc/{proc.pid}/task')]
        policies = {os.sched_getscheduler(t) for t in tids}
        prios = {os.sched_getparam(t).sched_priority for t in tids}
        slack = set()
        for t in tids:
            try:
                slack.add(int(open(f'/proc/{t}/timerslack_ns').read()))
            except FileNotFoundError:       # a thread that ended meanwhile
                pass
        out = c.stop(proc, signal.SIGTERM)
    finally:
        c.close(proc)
    assert proc.returncode == 0, out
    assert 'startup objects frozen out of the collector' in out     # gc_freeze: true (default)
    # timer_slack_ns 1 was set on every thread; a SCHED_FIFO thread has none
    # (the kernel reports 0), a thread of the normal class keeps the 1 ns
    assert re.search(r'timer slack 1 ns for \d+ threads', out), out
    assert slack == ({0} if 'SCHED_FIFO priority 5 for' in out else {1}), (slack, out)
    if 'SCHED_FIFO priority 5 for' in out:
        assert policies == {os.SCHED_FIFO} and prios == {5} and len(tids) >= 4, (policies, prios)
    else:
        assert 'sched_priority 5 not applied' in out and os.SCHED_FIFO not in policies, out
    last = c.js[max(c.js)]
    assert len(last.velocity) == 3
    assert all(list(m.effort) == [0.0, 0.0, 0.0] for m in c.gt.values())  # never a command: 0 A
    # The arm falls under gravity with zero current: joint 2 goes negative (to its stop).
    assert last.position[1] < -1e-3


@pytest.mark.parametrize('param, message', [
    ('physics_dt:=0.0003', 'integer multiple'),
    ('mode:=fast', 'mode must be one of'),
    ('curent_limit:=4.0', 'unknown sim_driver parameter'),
    ('current_limit:=[1.0, 2.0]', '3 values'),
])
def test_bad_parameters_exit_with_a_clear_error(ros_env: dict[str, str], param: str,
                                               message: str) -> None:
    proc = driver(ros_env, param)
    out = proc.communicate(timeout=60)[0]
    assert proc.returncode == 2, out
    assert message in out, out


def test_rclpy_node_parameters_are_not_unknown(ros_context: Any, ros_env: dict[str, str]
                                              ) -> None:
    """A parameter every Jazzy node has (start_type_description_service) is accepted and takes
    effect: the driver runs without its type description service, its own services stay."""
    proc = driver(ros_env, 'start_type_description_service:=false', 'mode:=realtime',
                  'wait_for_subscribers:=0', 'duration:=6.0')
    node = rclpy.create_node('service_lister', context=ros_context)
    names: set[str] = set()
    try:
        end = time.monotonic() + 30.0
        while f'/{topics.DRIVER_NODE}/reset' not in names and time.monotonic() < end \
                and proc.poll() is None:
            time.sleep(0.2)
            try:
                names = {n for n, _ in node.get_service_names_and_types_by_node(
                    topics.DRIVER_NODE, '/')}
            except rclpy.node.NodeNameNonExistentError:    # not discovered yet
                pass
        out = proc.communicate(timeout=60)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
    assert proc.returncode == 0, out
    assert f'/{topics.DRIVER_NODE}/reset' in names, (names, out)
    assert f'/{topics.DRIVER_NODE}/get_type_description' not in names, names


def test_divergence_stops_the_driver_with_an_error(ros_context: Any, ros_env: dict[str, str]
                                                   ) -> None:
    c = Controller(ros_context, lambda k: [(NAMES, [1e308, 0.0, 0.0], -1)])
    proc = driver(ros_env, 'current_limit:=1e308', 'duration:=1.0')
    try:
        out = c.run(proc)
    finally:
        c.close()
    assert proc.returncode == 1 and 'plant diverged' in out, out
    assert c.diag and c.diag[-1]['_level'] == 2 and 'diverged' in c.diag[-1]['_message']
    # Nothing non-finite was published: only sample 0 (and its re-publications) went out.
    assert sorted(c.gt) == [0]
    assert all(np.isfinite(m.position).all() for m in c.js.values())


def test_poll_subscription_takes_in_order_and_leaves_the_rest_to_the_executor(
        ros_context: Any) -> None:
    """The driver's busy wait (lockstep_busy_wait): messages polled straight from the history
    come in order, stop when ``done``, and the executor then delivers the rest, none twice."""
    from tsmc_ros.io.cdr import JointStateDecoder, JointStateEncoder
    from tsmc_ros.nodes.node_cli import poll_subscription
    dec, enc = JointStateDecoder(), JointStateEncoder(NAMES, (0, 0, 3))
    pub_node = rclpy.create_node('poll_pub', context=ros_context)
    sub_node = rclpy.create_node('poll_sub', context=ros_context)
    by_callback: list[int] = []
    sub = sub_node.create_subscription(JointState, '/poll_test',
                                       lambda raw: by_callback.append(dec.decode(raw).stamp_ns),
                                       QOS, raw=True)
    pub = pub_node.create_publisher(JointState, '/poll_test', QOS)
    ex = EventsExecutor(context=ros_context)
    ex.add_node(sub_node)
    ex.add_node(pub_node)
    try:
        end = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert pub.get_subscription_count() == 1
        for k in range(5):
            pub.publish(enc.encode(k, (), (), [float(k)] * 3))
        polled: list[int] = []
        n = poll_subscription(sub, lambda raw: polled.append(dec.decode(raw).stamp_ns),
                              time.perf_counter_ns() + 5_000_000_000, lambda: len(polled) >= 2)
        assert n == 2 and polled == [0, 1]
        end = time.monotonic() + 10.0
        while len(by_callback) < 3 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        for _ in range(5):                  # the events of the polled two find nothing
            ex.spin_once(timeout_sec=0.02)
        assert by_callback == [2, 3, 4]
        # nothing there: it returns at the deadline, not before
        t0 = time.perf_counter_ns()
        assert poll_subscription(sub, polled.append, t0 + 20_000_000, lambda: False) == 0
        assert time.perf_counter_ns() - t0 >= 20_000_000 and polled == [0, 1]
    finally:
        ex.shutdown()
        pub_node.destroy_node()
        sub_node.destroy_node()
