"""Faults over real processes and loopback DDS: each node fails safe.

* controller SIGKILLed mid-run: the driver's watchdog zeroes the current ``watchdog_timeout``
  after the last command (measured on ``/joint_states`` effort), and the driver keeps publishing;
* driver SIGKILLed: the controller goes stale after ``state_timeout``, publishes nothing, and
  answers a new driver from its first sample as a new run (same commands as the first run);
* controller paused (SIGSTOP) and resumed: the applied current goes to 0 A, then back to the
  law's (ground truth, by stamp);
* recorder SIGINT / SIGTERM with a backlog (paused while the publisher sends, which stops before
  the signal): the bag reads back (rosbags, directory read) with every message sent;
* controller SIGINT while a reliable subscriber is paused: it waits for the acknowledgements
  (up to 2 s) before it exits;
* same-seed lockstep reruns of ``tsmc experiment``: identical bag contents.

Measured figures are printed (``pytest -s``) as ``FIGURE name = value`` for docs/RELIABILITY.md.
"""
from __future__ import annotations

import re
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, IO

import pytest

from conftest import tsmc_cmd
from tsmc_ros.nodes.node_cli import MATCHED
from tsmc_ros.tools.procs import wait_progressing
from tsmc_ros import topics

# The driver's discovery grace (for a recorder started before it) is tested in test_no_loss.py;
# here every subscriber it must wait for is counted (wait_for_subscribers).
NO_GRACE = ('-p', 'discovery_wait:=0.0')
MS = 1_000_000

def figure(name: str, value: object) -> None:
    print(f'FIGURE {name} = {value}')


def stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Proc:
    """A ``tsmc`` subprocess logging to a file."""

    def __init__(self, log: Path, env: dict[str, str], *args: str) -> None:
        self.log = log
        self._fh: IO[str] = open(log, 'w')
        self.p = subprocess.Popen(tsmc_cmd(*args), env=env, stdout=self._fh,
                                  stderr=subprocess.STDOUT, text=True)

    def text(self) -> str:
        if not self._fh.closed:
            self._fh.flush()
        return self.log.read_text(errors='replace')

    def stop(self, sig: int = signal.SIGINT, timeout: float = 20.0) -> int:
        """Signal and reap the process (continued first: a test may have left it stopped)."""
        if self.p.poll() is None and not self._fh.closed:
            self.p.send_signal(signal.SIGCONT)
            self.p.send_signal(sig)
            # killed only after ``timeout`` s without progress, never while it closes a bag
            if wait_progressing(self.p.poll, self.p.pid, timeout,
                                lambda: self.log.stat().st_size) is None:
                self.p.kill()
                self.p.wait(5)
        self._fh.close()
        return int(self.p.returncode)


class Listener:
    """Test-side node: records what it hears, with arrival times (perf_counter, s)."""

    def __init__(self, ctx: Any, js: bool = True) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        self.node = rclpy.create_node('fault_listener', context=ctx)
        qos = QoSProfile(depth=topics.DEPTH_1KHZ, reliability=ReliabilityPolicy.RELIABLE)
        self.js: list[tuple[int, list[float], float]] = []      # stamp, effort, arrival
        self.cmd: list[tuple[int, list[float], float]] = []
        self.gt: dict[int, list[float]] = {}                   # stamp -> applied current (A)
        self.diag: dict[str, list[tuple[float, str, dict[str, str]]]] = {}
        if js:
            self.node.create_subscription(
                JointState, topics.JOINT_STATES,
                lambda m: self.js.append((stamp_ns(m), list(m.effort), time.perf_counter())), qos)
        if js:
            self.node.create_subscription(
                JointState, topics.GROUND_TRUTH,
                lambda m: self.gt.__setitem__(stamp_ns(m), list(m.effort)), qos)
        self.node.create_subscription(
            JointState, topics.CURRENT_CMD,
            lambda m: self.cmd.append((stamp_ns(m), list(m.effort), time.perf_counter())), qos)

        def on_diag(m: Any) -> None:
            for st in m.status:
                self.diag.setdefault(st.hardware_id, []).append(
                    (time.perf_counter(), st.message, {kv.key: kv.value for kv in st.values}))
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, 100)
        self.ex = EventsExecutor(context=ctx)
        self.ex.add_node(self.node)

    def spin_until(self, cond: Callable[[], bool], timeout: float, what: str,
                   procs: tuple[Proc, ...] = ()) -> None:
        end = time.monotonic() + timeout
        while not cond():
            for p in procs:
                if p.p.poll() is not None:
                    raise AssertionError(f'{p.log.name} exited ({p.p.returncode}) while waiting '
                                         f'for {what}:\n{p.text()}')
            if time.monotonic() > end:
                logs = '\n'.join(f'--- {p.log.name}\n{p.text()}' for p in procs)
                raise AssertionError(f'no {what} within {timeout} s\n{logs}')
            self.ex.spin_once(timeout_sec=0.01)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


def realtime_driver(tmp_path: Path, env: dict[str, str], duration: float, wd: float) -> Proc:
    """A realtime driver beside the test's controller and listener (both counted), watchdog
    ``wd`` s, diagnostics at 10 Hz."""
    return Proc(tmp_path / 'driver.log', env, 'sim-driver', '--ros-args', *NO_GRACE,
                '-p', 'mode:=realtime', '-p', f'duration:={duration}',
                '-p', f'watchdog_timeout:={wd}', '-p', 'wait_for_subscribers:=2',
                '-p', 'diagnostics_period:=0.1')


@contextmanager
def pd_loop(tmp_path: Path, env: dict[str, str], ctx: Any, duration: float, wd: float,
            until_ms: int, *ctrl_params: str) -> Iterator[tuple[Proc, Proc, Listener]]:
    """A PD controller process, a realtime driver (watchdog ``wd`` s) started once the controller
    is up, and the test's listener; handed over when the commands reach ``until_ms``. All are
    stopped after the block (a controller left stopped by SIGSTOP is continued first)."""
    ctrl = Proc(tmp_path / 'controller.log', env, 'controller', '--ros-args',
                '-p', 'controller_type:=pd', *ctrl_params)
    lis = Listener(ctx)
    drv = None
    try:
        lis.spin_until(lambda: lis.node.count_publishers(topics.CURRENT_CMD) > 0, 30,
                       'controller', (ctrl,))
        drv = realtime_driver(tmp_path, env, duration, wd)
        lis.spin_until(lambda: bool(lis.cmd) and lis.cmd[-1][0] >= until_ms * MS, 30,
                       f'commands up to {until_ms} ms', (ctrl, drv))
        yield ctrl, drv, lis
    finally:
        ctrl.stop()
        if drv is not None:
            drv.stop()
        lis.close()


@pytest.mark.realtime
def test_controller_sigkill_driver_watchdog_zeroes_current(tmp_path: Path, ros_env: dict[str, str],
                                                           ros_context: Any) -> None:
    wd = 0.005
    with pd_loop(tmp_path, ros_env, ros_context, 2.0, wd, 700) as (ctrl, drv, lis):
        ctrl.p.kill()                                   # SIGKILL: no goodbye, no zero command
        t_kill = time.perf_counter()
        ctrl.p.wait(5)
        lis.spin_until(lambda: drv.p.poll() is not None, 30, 'driver to finish')
        lis.spin(0.3)
        drv_rc = drv.stop()
    assert drv_rc == 0, drv.text()
    last_stamp, last_u, last_rx = max(lis.cmd)
    assert max(abs(x) for x in last_u) > 0.1                 # it was actually driving the arm
    # ... and the law's current was applied up to the kill (the ground truth, by stamp), so the
    # zero current below is the watchdog's doing, not an arm that was never powered
    # (how often depends on the load: realtime under stalls misses deadlines and trips the
    # watchdog; seen 22 to ~600 of 700 samples)
    # (seen 2 of 700 on a loaded VM, where stalls trip a 5 ms watchdog all the time; the samples
    # between the last command and the zero, checked non-zero below, show the power up to it)
    ok = _applied_is_commanded(lis, hold=int(round(wd / 1e-3)))
    assert sum(ok[s] for s in ok if s <= last_stamp + MS) >= 1
    js = sorted({s: (e, rx) for s, e, rx in lis.js}.items())
    # the driver kept publishing to the end of its run (realtime may skip a stalled sample)
    assert 'stopped at sample 2000' in drv.text() and js[-1][0] >= 1950 * MS, js[-1][0]
    after = [(s, e, rx) for s, (e, rx) in js if s > last_stamp]
    # Sample k carries the current applied over [t_k-1, t_k]. The last command (stamp t_L) is
    # held while younger than the watchdog timeout, so samples up to t_L + wd still show it
    # (non-zero torque); from t_L + wd + T on the current is exactly zero, to the end.
    zero = [s for s, e, _ in after if all(x == 0.0 for x in e)]
    assert zero, 'the current was never zeroed'
    t_zero = zero[0]
    # the first sample published at or after t_L + wd + T (realtime may skip the exact one)
    due = min(s for s, _, _ in after if s >= last_stamp + int(round((wd + 1e-3) * 1e9)))
    assert t_zero <= due, (last_stamp, t_zero, due)
    assert all(all(x == 0.0 for x in e) for s, e, _ in after if s >= t_zero)
    assert all(all(x == 0.0 for x in lis.gt[s]) for s in lis.gt if s >= t_zero)   # 0 A applied
    assert all(any(x != 0.0 for x in e) for s, e, _ in after if s < t_zero)
    rx_zero = next(rx for s, e, rx in after if s == t_zero)
    figure('watchdog_latency_sim_ms', round((t_zero - last_stamp) * 1e-6, 3))
    figure('watchdog_latency_wall_ms_from_last_command', round((rx_zero - last_rx) * 1e3, 2))
    figure('watchdog_latency_wall_ms_from_sigkill', round((rx_zero - t_kill) * 1e3, 2))
    figure('driver_samples_after_kill', len(after))
    # The driver kept publishing after the kill. In realtime mode it skips the samples a
    # platform stall overran (counted in skipped_samples: 5-15 % here under load, 55 % seen on
    # a VM whose bare loop missed 5 %): every sample after the kill went out or was counted.
    span = (js[-1][0] - last_stamp) // MS
    d = lis.diag['tsmc_arm_sim'][-1][2]                     # the driver's hardware_id
    assert after and len(after) + int(d['skipped_samples']) >= span, (len(after), span, d)
    # >= 1: in realtime a platform stall longer than the watchdog timeout (~22 ms stalls here)
    # also trips it while the controller is alive; it recovers on the next valid command.
    assert d['watchdog'] == 'tripped' and int(d['watchdog_trips']) >= 1, d
    figure('watchdog_trips_in_run', d['watchdog_trips'])
    figure('deadline_misses_in_run', d['deadline_misses'])
    assert 'watchdog_trips' in drv.text()


def _applied_is_commanded(lis: Listener, hold: int, limit: float = 5.0) -> dict[int, bool]:
    """Ground-truth stamp s -> whether the current applied over [s - T, s] is exactly a
    non-zero (clamped) command stamped s - T, or one of the ``hold`` samples before it (the
    driver holds the last command over a missed deadline): the law's current reached the arm."""
    cmd = {s: [min(max(x, -limit), limit) for x in u] for s, u, _ in lis.cmd}
    return {s: any(x != 0.0 for x in cur) and
            any(cmd.get(s - j * MS) == cur for j in range(1, hold + 2))
            for s, cur in lis.gt.items()}


@pytest.mark.realtime
def test_watchdog_zeroes_then_recovers_after_a_paused_controller(
        tmp_path: Path, ros_env: dict[str, str], ros_context: Any) -> None:
    """Realtime driver, watchdog 5 ms; the controller is paused (SIGSTOP) for 0.3 s and resumed
    (SIGCONT). On the ground truth (the current applied, by stamp): the law's current before
    the pause, exactly 0 A through it, and the law's current again after it."""
    wd = 0.005
    with pd_loop(tmp_path, ros_env, ros_context, 3.0, wd, 800,
                 '-p', 'state_timeout:=5.0') as (ctrl, drv, lis):
        ctrl.p.send_signal(signal.SIGSTOP)
        lis.spin(0.3)
        ctrl.p.send_signal(signal.SIGCONT)
        lis.spin_until(lambda: drv.p.poll() is not None, 30, 'driver to finish', (ctrl,))
        lis.spin(0.3)
        drv_rc = drv.stop()
    assert drv_rc == 0, drv.text()
    ok = _applied_is_commanded(lis, hold=int(round(wd / 1e-3)))
    stamps = sorted(ok)
    zero = {s for s in stamps if all(x == 0.0 for x in lis.gt[s])}
    # the zero stretch of the pause: the longest run of consecutive published samples at 0 A
    runs: list[list[int]] = []
    for s in stamps:
        if s in zero and runs and runs[-1][-1] == prev:
            runs[-1].append(s)
        elif s in zero:
            runs.append([s])
        prev = s
    pause = max(runs, key=len)
    # 0.3 s paused: far more than 50 samples at exactly 0 A (skipped samples aside)
    assert len(pause) >= 50 and (pause[-1] - pause[0]) >= 100 * MS, (pause[0], pause[-1])
    before = [s for s in stamps if 200 * MS <= s < pause[0]]
    after = [s for s in stamps if s > pause[-1]]
    figure('paused_controller_zero_samples', len(pause))
    figure('applied_is_law_before_pause', f'{sum(ok[s] for s in before)}/{len(before)}')
    figure('applied_is_law_after_resume', f'{sum(ok[s] for s in after)}/{len(after)}')
    # powered by the law before the pause, and again after it, to the end of the run
    # (how many of the samples depends on the load: realtime misses deadlines in stalls, and
    # the watchdog trips on stalls longer than 5 ms; recovery is the property, not the rate)
    assert sum(ok[s] for s in before) >= 10
    assert sum(ok[s] for s in after) >= 10
    assert any(ok[s] for s in after if s >= stamps[-1] - 200 * MS)
    d = lis.diag['tsmc_arm_sim'][-1][2]
    assert int(d['watchdog_trips']) >= 1, d


@pytest.mark.realtime
def test_driver_sigkill_controller_goes_stale_and_recovers(tmp_path: Path,
                                                          ros_env: dict[str, str],
                                                          ros_context: Any) -> None:
    ctrl = Proc(tmp_path / 'controller.log', ros_env, 'controller', '--ros-args',
                '-p', 'diagnostics_period:=0.1', '-p', 'state_timeout:=0.25')
    lis = Listener(ros_context)
    drv1 = drv2 = None
    try:
        lis.spin_until(lambda: lis.node.count_publishers(topics.CURRENT_CMD) > 0
                       and topics.CONTROLLER_NODE in lis.diag, 30, 'controller', (ctrl,))
        drv1 = Proc(tmp_path / 'driver1.log', ros_env, 'sim-driver', '--ros-args', *NO_GRACE,
                    '-p', 'duration:=60.0', '-p', 'wait_for_subscribers:=2')   # + our listener
        lis.spin_until(lambda: len(lis.cmd) >= 400, 60, '400 commands', (ctrl, drv1))
        drv1.p.kill()
        t_kill = time.perf_counter()
        drv1.p.wait(5)
        lis.spin_until(lambda: any(int(v['stale_events']) >= 1 and 'waiting' in msg
                                   for t, msg, v in lis.diag[topics.CONTROLLER_NODE]
                                   if t > t_kill), 5, 'stale diagnostics', (ctrl,))
        t_stale_diag = next(t for t, msg, v in lis.diag[topics.CONTROLLER_NODE]
                            if t > t_kill and int(v['stale_events']) >= 1)
        lis.spin(0.5)
        # After the kill the controller answers nothing it was not sent: every command of run 1
        # (those in flight at the kill included) answers a sample the driver published (a
        # re-published sample gets the same answer again), and none comes from the stale state
        # (by stamp, not by when a callback ran).
        n0 = len(lis.cmd)
        published = {s for s, _, _ in lis.js}
        # (our /joint_states reader may match the driver a few samples late: from its first)
        run1_stamps = [s for s, _, _ in lis.cmd[:n0] if s >= min(published)]
        # The one exception: the sample in flight at the kill (lockstep: at most one), which
        # the driver's writer delivered to the controller and not yet to our reader.
        extra = sorted(set(run1_stamps) - published)
        assert len(extra) <= 1 and all(s > max(published) for s in extra), extra[:5]
        run1 = {s: u for s, u, _ in lis.cmd[:n0]}
        assert all(run1[s] == u for s, u, _ in lis.cmd[:n0])
        drv2 = Proc(tmp_path / 'driver2.log', ros_env, 'sim-driver', '--ros-args', *NO_GRACE,
                    '-p', 'duration:=0.3', '-p', 'wait_for_subscribers:=2')
        lis.spin_until(lambda: drv2.p.poll() is not None, 60, 'second driver to finish', (ctrl,))
        lis.spin(0.3)
        rc2 = drv2.stop()
        diag = lis.diag[topics.CONTROLLER_NODE][-1][2]
    finally:
        ctrl.stop()
        for d in (drv1, drv2):
            if d is not None:
                d.stop()
        lis.close()
    out2 = drv2.text()
    assert rc2 == 0 and 'stopped at sample 300' in out2, out2
    # Under heavy load the killed driver's DDS endpoints linger until their lease expires and a
    # sample may need a re-publication; what matters is that every sample gets its answer.
    m_to = re.search(r"'lockstep_timeouts': (\d+)", out2)
    figure('second_driver_lockstep_timeouts', int(m_to.group(1)) if m_to else -1)
    run2 = {s: u for s, u, _ in lis.cmd[n0:]}
    assert sorted(run2) == [k * MS for k in range(301)]      # samples 0..300
    # a new run: weights, filter and reference restarted, so the same commands as run 1
    common = sorted(set(run1) & set(run2))
    assert len(common) >= 299
    assert all(run1[s] == run2[s] for s in common)
    assert diag['new_runs'] == '1' and int(diag['stale_events']) >= 1, diag
    m = re.search(r'no fresh /joint_states sample for ([0-9.]+) s', ctrl.text())
    assert m, ctrl.text()
    figure('controller_stale_detected_after_s', float(m.group(1)))
    figure('controller_stale_diagnostics_after_kill_s', round(t_stale_diag - t_kill, 3))
    assert 0.25 <= float(m.group(1)) <= 0.25 + 0.5   # 50 ms check timer, late under stalls


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_recorder_signal_with_a_backlog_loses_nothing(tmp_path: Path, ros_env: dict[str, str],
                                                      ros_context: Any, sig: int) -> None:
    """The recorder is paused (SIGSTOP) while the publisher sends N messages on each of three
    topics and then stops; the signal is sent while it is paused, then it resumes (SIGCONT).
    It wakes with the signal pending and the whole backlog still in the middleware: the bag
    must hold every message sent (the drain after the signal), in order, with no drops."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    N = 100     # 300 messages: within what the transport buffers for a paused reader (more
    #             overflow them and wait for the writers' repair, which a drain cannot see)
    out = tmp_path / 'bag'
    rec = Proc(tmp_path / 'recorder.log', ros_env, 'recorder', '--output', str(out),
               '--ros-args', '-p', 'param_timeout:=0.5')
    node = rclpy.create_node('fault_publisher', context=ros_context)
    ex = EventsExecutor(context=ros_context)
    ex.add_node(node)
    qos = QoSProfile(depth=topics.DEPTH_1KHZ, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {t: node.create_publisher(ty, t, qos) for t, ty in (
        (topics.JOINT_STATES, JointState), (topics.CURRENT_CMD, JointState),
        (topics.CLOCK, Clock))}
    sent = {t: 0 for t in pubs}
    try:
        end = time.monotonic() + 30
        # matched both ways: the recorder's readers to our writers and ours to its readers
        while not (all(f'matched {t} publishers=1' in rec.text() for t in pubs)
                   and all(p.get_subscription_count() > 0 for p in pubs.values())):
            assert time.monotonic() < end and rec.p.poll() is None, rec.text()
            ex.spin_once(timeout_sec=0.02)
        rec.p.send_signal(signal.SIGSTOP)
        t_stop = time.monotonic()
        js, cmd, clk = JointState(), JointState(), Clock()
        js.name = cmd.name = list(topics.JOINT_NAMES)
        for k in range(N):
            sec, nsec = divmod(k * MS, 1_000_000_000)
            js.header.stamp.sec = cmd.header.stamp.sec = clk.clock.sec = sec
            js.header.stamp.nanosec = cmd.header.stamp.nanosec = clk.clock.nanosec = nsec
            js.position = [k * 1e-3, 0.5, -0.5]
            cmd.effort = [float(k), 1.0, 2.0]
            for t, m in ((topics.CLOCK, clk), (topics.JOINT_STATES, js),
                         (topics.CURRENT_CMD, cmd)):
                pubs[t].publish(m)
                sent[t] += 1
        ex.spin_once(timeout_sec=0.05)
        rec.p.send_signal(sig)            # pending while stopped: seen first thing on resume
        rec.p.send_signal(signal.SIGCONT)
        paused = time.monotonic() - t_stop
        # the publisher stays (it sends nothing more): the recorder reads our parameters at
        # shutdown, and a reliable reader may still ask for a repair
        end = time.monotonic() + 30
        while rec.p.poll() is None and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)
        rc = rec.stop()
    finally:
        rec.stop()
        ex.shutdown()
        node.destroy_node()
    assert rc == 0, rec.text()
    assert all(n == N for n in sent.values())
    # independent reader, reading the bag directory (metadata.yaml must agree with the MCAP)
    from rosbags.highlevel import AnyReader
    got: dict[str, list[int]] = {t: [] for t in pubs}
    with AnyReader([out]) as reader:
        for conn, _, raw in reader.messages(
                connections=[c for c in reader.connections if c.topic in pubs]):
            m = reader.deserialize(raw, conn.msgtype)
            got[conn.topic].append(m.clock.sec * 10**9 + m.clock.nanosec
                                   if conn.topic == topics.CLOCK else stamp_ns(m))
    figure(f'recorder_{signal.Signals(sig).name}_paused_s', round(paused, 3))
    for t in pubs:
        assert got[t] == [i * MS for i in range(N)], (t, len(got[t]), paused, rec.text())
    import yaml
    meta = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert '"total": 0' in meta['custom_data']['drops']
    name = signal.Signals(sig).name
    figure(f'recorder_{name}_backlog_sent', sum(sent.values()))
    figure(f'recorder_{name}_recorded', sum(len(v) for v in got.values()))


def _bag_contents(bag_dir: Path) -> dict[str, dict[int, bytes]]:
    """topic -> {header stamp: CDR bytes} for the deterministic topics; a stamp republished
    (lockstep retry) must carry the same bytes."""
    from tsmc_ros.io.bag import header_stamp_ns, iter_raw
    out: dict[str, dict[int, bytes]] = {}
    for m in iter_raw(bag_dir):
        if m.topic == topics.DIAGNOSTICS:       # wall-clock loop statistics: not deterministic
            continue
        if m.topic in ('/tf', '/tf_static', '/robot_description'):
            continue        # derived from /joint_states by the recorder; no leading header stamp
        s = header_stamp_ns(m.data)
        d = out.setdefault(m.topic, {})
        assert d.get(s, m.data) == m.data, (m.topic, s)
        d[s] = bytes(m.data)
    return out


def test_same_seed_lockstep_reruns_give_identical_bags(tmp_path: Path,
                                                       ros_env: dict[str, str]) -> None:
    def run(name: str, seed: int) -> dict[str, dict[int, bytes]]:
        r = subprocess.run(tsmc_cmd('experiment', '--out', str(tmp_path / name), '--backend',
                                    'ros', '--controllers', 'tsmc', '--duration', '0.4',
                                    '--scenario', 'encoder_noise', '--seed', str(seed),
                                    '--no-figures'),
                           env=ros_env, capture_output=True, text=True, timeout=180)
        assert r.returncode == 0, r.stdout + r.stderr
        return _bag_contents(tmp_path / name / 'bags' / 'tsmc')

    a, b, c = run('a', 5), run('b', 5), run('c', 6)
    expect = {topics.JOINT_STATES, topics.CURRENT_CMD, topics.GROUND_TRUTH, topics.CLOCK,
              topics.REFERENCE, topics.TRACKING, topics.CONTROL_TERMS, topics.NETWORK}
    assert expect <= set(a)
    for t in expect:
        assert sorted(a[t]) == [k * MS for k in range(len(a[t]))], t
        assert len(a[t]) >= 400, (t, len(a[t]))
    assert a == b                                    # bit-identical, every topic, every stamp
    # the seed matters (encoder noise): another seed gives other measurements
    assert a[topics.JOINT_STATES] != c[topics.JOINT_STATES]
    assert a[topics.REFERENCE] == c[topics.REFERENCE]
    figure('rerun_identical_messages', sum(len(v) for v in a.values()))


@pytest.mark.realtime
def test_controller_waits_for_a_paused_subscriber_on_exit(tmp_path: Path,
                                                         ros_env: dict[str, str],
                                                         ros_context: Any) -> None:
    """The controller does not exit (SIGINT) before every reliable subscriber acknowledged what
    it published (it waits up to FLUSH_TIMEOUT_S, 5 s): a recorder paused (SIGSTOP) while the
    commands go out cannot acknowledge them, so the controller must still be up 1.5 s after the
    signal (without the wait it is gone after its ~0.3 s teardown, as it is when the recorder
    was frozen before the controller's writer matched it: nothing is owed then); resumed, it
    exits 0.

    The bag is not checked here: a reader paused for more than ~1 s loses Fast DDS's
    shared-memory path and the repair waits for the writer's next heartbeat (seconds), so what
    reaches it depends on timing; the recorder's own drain is tested above."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    N = 100
    ctrl = Proc(tmp_path / 'controller.log', ros_env, 'controller', '--ros-args',
                '-p', 'controller_type:=pd', '-p', 'state_timeout:=30.0',
                '-p', 'diagnostics_period:=0.05')
    rec = Proc(tmp_path / 'recorder.log', ros_env, 'recorder', '--output', str(tmp_path / 'bag'),
               '--ros-args', '-p', f'topics:=[{topics.CURRENT_CMD}]', '-p', 'param_timeout:=0.5')
    lis = Listener(ros_context, js=False)
    pub = lis.node.create_publisher(JointState, topics.JOINT_STATES, QoSProfile(
        depth=topics.DEPTH_1KHZ, reliability=ReliabilityPolicy.RELIABLE))
    matched = f'{MATCHED} {topics.CURRENT_CMD}'

    def writer_matched() -> int:
        """Subscribers the controller's command writer is matched with (its /diagnostics): the
        graph and the recorder's own reader show the match up to a second before the writer
        delivers to the recorder, and a recorder paused before that receives nothing and owes
        no acknowledgement (the controller then rightly exits at once)."""
        st = lis.diag.get(topics.CONTROLLER_NODE, [])
        return int(st[-1][2].get(matched, 0)) if st else 0
    try:
        lis.spin_until(lambda: pub.get_subscription_count() > 0 and writer_matched() >= 2, 30,
                       'the controller writer matched to the recorder and to us', (ctrl, rec))
        rec.p.send_signal(signal.SIGSTOP)
        m = JointState()
        m.name = list(topics.JOINT_NAMES)
        for k in range(N):                       # lockstep on our own subscription
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * MS, 1_000_000_000)
            m.position = [0.0, -1e-3 * (k % 7), 0.0]
            pub.publish(m)
            lis.spin_until(lambda: len(lis.cmd) > k, 10, f'command {k}', (ctrl,))
        ctrl.p.send_signal(signal.SIGINT)
        t_int = time.monotonic()
        while ctrl.p.poll() is None and time.monotonic() < t_int + 1.5:
            lis.spin(0.05)
        up = time.monotonic() - t_int
        alive_while_unacked = ctrl.p.poll() is None
        rec.p.send_signal(signal.SIGCONT)
        ctrl_rc = ctrl.p.wait(15)
        rec_rc = rec.stop()
    finally:
        ctrl.stop()
        rec.stop()
        lis.close()
    figure('controller_up_after_sigint_with_paused_subscriber_s', round(up, 2))
    assert [s for s, _, _ in lis.cmd] == [k * MS for k in range(N)]
    assert alive_while_unacked, (up, ctrl.text())
    assert ctrl_rc == 0 and rec_rc == 0, ctrl.text() + rec.text()
