"""The controller node over real rclpy on loopback DDS: `tsmc controller` runs in a subprocess
and this test process plays a scripted driver (lockstep: publish sample k, wait for command k)."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import tsmc_cmd
from tsmc_ros import topics
from tsmc_ros.core.controllers import Reference, default_params, make_control_loop
from tsmc_ros.core.trajectory import ReferenceManager, paper_reference

MS = 1_000_000
RES = 1.3e-4            # encoder resolution (rad / count), docs/MODEL.md, section 2
J = list(topics.JOINT_NAMES)


def stamp_ns(t: Any) -> int:
    return t.sec * 1_000_000_000 + t.nanosec


class Rig:
    """A `tsmc controller` process and a scripted driver node on this test's domain."""

    def __init__(self, ctx: Any, env: dict[str, str], log: Path, *params: str) -> None:
        import rclpy
        import rclpy.experimental
        from diagnostic_msgs.msg import DiagnosticArray
        from lifecycle_msgs.srv import ChangeState
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        self.log = log
        self._logf = open(log, 'w')
        args = ['controller', '--ros-args', '-p', 'diagnostics_period:=0.1']
        for p in params:
            args += ['-p', p]
        self.proc = subprocess.Popen(tsmc_cmd(*args), env=env, stdout=self._logf,
                                     stderr=subprocess.STDOUT, text=True)
        self.node = rclpy.create_node('scripted_driver', context=ctx)
        self.ex = rclpy.experimental.EventsExecutor(context=ctx)
        self.ex.add_node(self.node)
        qos = QoSProfile(depth=topics.DEPTH_1KHZ, reliability=ReliabilityPolicy.RELIABLE)
        self.JointState, self.JointTrajectory = JointState, JointTrajectory
        self.state_pub = self.node.create_publisher(JointState, topics.JOINT_STATES, qos)
        self.traj_pub = self.node.create_publisher(JointTrajectory, topics.TRAJECTORY, 10)
        self.cmds: list[tuple[int, np.ndarray, int]] = []        # stamp, u, perf_counter_ns
        self.topics: dict[str, dict[int, tuple[np.ndarray, ...]]] = {}
        self.diag: dict[str, str] = {}

        def on_cmd(m: Any) -> None:
            self.cmds.append((stamp_ns(m.header.stamp), np.array(m.effort),
                              time.perf_counter_ns()))
        self.node.create_subscription(JointState, topics.CURRENT_CMD, on_cmd, qos)
        for name in (topics.REFERENCE, topics.TRACKING, topics.CONTROL_TERMS, topics.NETWORK):
            store = self.topics.setdefault(name, {})

            def on_state(m: Any, store: dict = store) -> None:
                store[stamp_ns(m.header.stamp)] = (np.array(m.position), np.array(m.velocity),
                                                   np.array(m.effort))
            self.node.create_subscription(JointState, name, on_state, qos)

        self.diag_stamp_ns = -1         # header stamp of its last /diagnostics: its clock

        def on_diag(m: Any) -> None:
            for st in m.status:
                if st.hardware_id == topics.CONTROLLER_NODE:
                    self.diag = {kv.key: kv.value for kv in st.values}
                    self.diag_stamp_ns = stamp_ns(m.header.stamp)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, 10)
        self.change_state = self.node.create_client(
            ChangeState, f'/{topics.CONTROLLER_NODE}/change_state')
        self.wait(lambda: self.state_pub.get_subscription_count() > 0
                  and self.traj_pub.get_subscription_count() > 0
                  and self.node.count_publishers(topics.CURRENT_CMD) > 0
                  and self.node.count_publishers(topics.NETWORK) > 0 and bool(self.diag),
                  30.0, 'controller did not come up')
        self.rtt_ns: list[int] = []

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=max(0.0, min(0.01, end - time.monotonic())))

    def wait(self, cond: Callable[[], bool], timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not cond():
            if self.proc.poll() is not None:
                raise AssertionError(f'controller exited ({self.proc.returncode}): '
                                     f'{self.log.read_text()}')
            if time.monotonic() > end:
                raise AssertionError(f'{what} within {timeout} s; log:\n{self.log.read_text()}')
            self.ex.spin_once(timeout_sec=0.005)

    def publish(self, k_ns: int, q: np.ndarray, names: list[str] | None = None,
                velocity: np.ndarray | None = None) -> None:
        m = self.JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(k_ns, 1_000_000_000)
        names = names or J
        perm = [J.index(n) for n in names]
        m.name = names
        m.position = [float(q[i]) for i in perm]
        if velocity is not None:
            m.velocity = [float(velocity[i]) for i in perm]
        self.state_pub.publish(m)

    def step(self, k_ns: int, q: np.ndarray, **kw: Any) -> np.ndarray:
        """Publish a sample and wait for the command with its stamp (lockstep)."""
        n0 = len(self.cmds)
        t0 = time.perf_counter_ns()
        self.publish(k_ns, q, **kw)
        self.wait(lambda: len(self.cmds) > n0, 10.0, f'no command for stamp {k_ns}')
        stamp, u, t1 = self.cmds[n0]
        assert stamp == k_ns, f'command stamped {stamp}, sample {k_ns}'
        self.rtt_ns.append(t1 - t0)
        return u

    def no_answer(self, k_ns: int, q: np.ndarray, wait: float = 0.3, **kw: Any) -> None:
        n0 = len(self.cmds)
        self.publish(k_ns, q, **kw)
        self.spin(wait)
        assert len(self.cmds) == n0, f'unexpected command {self.cmds[n0:]}'

    def counter(self, key: str) -> int:
        return int(self.diag.get(key, -1))

    def wait_counter(self, key: str, value: int, timeout: float = 5.0) -> None:
        self.wait(lambda: self.counter(key) == value, timeout, f'{key} == {value}')

    def trajectory(self, points: list[dict[str, Any]], names: list[str] | None = None,
                   start_ns: int = 0) -> None:
        from trajectory_msgs.msg import JointTrajectoryPoint
        m = self.JointTrajectory()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(start_ns, 1_000_000_000)
        m.joint_names = J if names is None else names
        for p in points:
            pt = JointTrajectoryPoint()
            pt.time_from_start.sec, pt.time_from_start.nanosec = divmod(p.pop('t_ns'),
                                                                        1_000_000_000)
            for k, v in p.items():
                setattr(pt, k, [float(x) for x in v])
            m.points.append(pt)
        self.traj_pub.publish(m)

    def lifecycle(self, transition_id: int) -> bool:
        from lifecycle_msgs.srv import ChangeState
        self.wait(lambda: self.change_state.service_is_ready(), 10.0, 'change_state service')
        req = ChangeState.Request()
        req.transition.id = transition_id
        fut = self.change_state.call_async(req)
        self.wait(fut.done, 10.0, 'change_state answer')
        return bool(fut.result().success)

    def close(self) -> int:
        """SIGINT the controller; its exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            rc = self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        self.ex.shutdown()
        self.node.destroy_node()
        self._logf.close()
        return rc


@pytest.fixture
def rig_factory(ros_context: Any, ros_env: dict[str, str], tmp_path: Path
                ) -> Iterator[Callable[..., Rig]]:
    rigs: list[Rig] = []

    def make(*params: str) -> Rig:
        rigs.append(Rig(ros_context, ros_env, tmp_path / f'controller{len(rigs)}.log', *params))
        return rigs[-1]
    yield make
    for r in rigs:
        assert r.close() == 0, r.log.read_text()


def measured(k: int) -> np.ndarray:
    """Quantized positions of a plausible run: the reference with a decaying offset."""
    t = k * 1e-3
    q = paper_reference(t).q_d - np.array([0.1, 0.05, -0.1]) * np.exp(-3 * t) \
        + 0.002 * np.sin(40 * t)
    return np.round(q / RES) * RES


def _check_terms_written_out(ctype: str, q: np.ndarray, ref: tuple[np.ndarray, ...],
                             trk: tuple[np.ndarray, ...], terms: tuple[np.ndarray, ...],
                             u: np.ndarray) -> None:
    """One sample's /tracking and /control_terms against the equations with the gains of
    config/<ctype>.yaml written out here (not read from the code): e = q_d - q; TSMC
    S = e_dot + 10 sig(e)^(5/7) (|e| > es), feedback K sig(S)^(9/11), u0 = (sigma + sigma1)
    S/||S||; LSMC S = e_dot + 30 e, K S, sigma S/||S||; PD Kp e + Kd e_dot, no robust and no
    network term. W^T phi is checked as what is left of the command."""
    q_d = ref[0]
    e, e_dot, S = trk
    nn, fb, rob = terms
    np.testing.assert_array_equal(e, q_d - q)
    if ctype == 'pd':
        np.testing.assert_allclose(fb, np.array([12.0, 18.0, 18.0]) * e
                                   + np.array([0.4, 0.6, 0.6]) * e_dot, rtol=1e-12, atol=1e-15)
        assert not nn.any() and not rob.any()
    else:
        if ctype == 'tsmc':
            es = 1e-4
            assert np.all(np.abs(e) > es)       # the outer branch: this run stays outside
            lam = 10.0 * np.sign(e) * np.abs(e) ** (5 / 7)
            want_fb = np.array([0.4, 0.4, 0.6]) * np.sign(S) * np.abs(S) ** (9 / 11)
            rho = 0.003 + 0.005
        else:
            lam = 30.0 * e
            want_fb = np.array([0.3, 0.3, 0.5]) * S
            rho = 0.006
        np.testing.assert_allclose(S, e_dot + lam, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(fb, want_fb, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(rob, rho * S / np.sqrt(np.sum(S ** 2)), rtol=1e-12,
                                   atol=1e-15)
    np.testing.assert_allclose(nn, u - fb - rob, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize('ctype,vsource', [('tsmc', 'filter'), ('lsmc', 'message'),
                                           ('pd', 'filter')])
def test_answers_every_sample_and_equals_core(rig_factory: Callable[..., Rig], ctype: str,
                                              vsource: str) -> None:
    rig = rig_factory(f'controller_type:={ctype}', f'velocity_source:={vsource}')
    loop = make_control_loop(ctype, default_params(ctype), joint_count=3, period=1e-3)
    mgr = ReferenceManager(3, 'paper')
    names = ['joint3', 'joint1', 'joint2']          # any order on the wire
    N, K0 = 300, 5                                  # samples; first stamp (not 0 on purpose)
    for k in range(K0, K0 + N):
        k_ns = k * MS
        q = measured(k)
        v = np.cos(np.arange(3) + k * 1e-3) if vsource == 'message' else None
        u = rig.step(k_ns, q, names=names, velocity=v)
        sp = mgr.sample(k_ns, q)
        out = loop.step(k_ns, q, Reference(sp.q_d, sp.q_d_dot, sp.q_d_ddot), v)
        np.testing.assert_array_equal(u, out.u)     # same floats: CDR carries doubles exactly
        if k == K0 + 150:
            # The driver re-sends a sample: the same answer, and no second law step (the
            # next samples still equal the core stepped once per stamp).
            rig.publish(k_ns, q, names=names, velocity=v)
            rig.wait(lambda: rig.cmds[-1][0] == k_ns and len(rig.cmds) == k - K0 + 2, 10.0,
                     're-answer')
            np.testing.assert_array_equal(rig.cmds[-1][1], out.u)
            rig.cmds.pop()
            # An older sample is ignored.
            rig.no_answer(k_ns - 10 * MS, q, wait=0.1, names=names)
    stamps = [s for s, _, _ in rig.cmds]
    assert stamps == [k * MS for k in range(K0, K0 + N)]
    # State topics: same stamps; reference time from the first sample (t = 0 at K0).
    rig.wait(lambda: len(rig.topics[topics.NETWORK]) == N, 5.0, 'all state samples')
    last = (K0 + N - 1) * MS
    ref = rig.topics[topics.REFERENCE]
    np.testing.assert_array_equal(ref[K0 * MS][0], paper_reference(0.0).q_d)
    np.testing.assert_allclose(ref[last][0], paper_reference((N - 1) * 1e-3).q_d, atol=1e-15)
    np.testing.assert_allclose(ref[last][2], paper_reference((N - 1) * 1e-3).q_d_ddot,
                               atol=1e-15)
    e, e_dot, S = rig.topics[topics.TRACKING][last]
    np.testing.assert_array_equal(e, out.e)
    np.testing.assert_array_equal(e_dot, out.e_dot)
    np.testing.assert_array_equal(S, out.S)
    nn, fb, rob = rig.topics[topics.CONTROL_TERMS][last]
    np.testing.assert_array_equal(nn + fb + rob, out.u)
    np.testing.assert_array_equal(nn, out.nn)       # each field in its place, not only the sum
    np.testing.assert_array_equal(fb, out.feedback)
    np.testing.assert_array_equal(rob, out.robust)
    # every sample's topics against the laws written out with config/<type>.yaml's gains
    for name in (topics.REFERENCE, topics.TRACKING, topics.CONTROL_TERMS):
        rig.wait(lambda: len(rig.topics[name]) == N, 5.0, f'all {name} samples')
    cmd = {st: u for st, u, _ in rig.cmds}
    for k in range(K0, K0 + N):
        _check_terms_written_out(ctype, measured(k), rig.topics[topics.REFERENCE][k * MS],
                                 rig.topics[topics.TRACKING][k * MS],
                                 rig.topics[topics.CONTROL_TERMS][k * MS], cmd[k * MS])
    np.testing.assert_array_equal(rig.topics[topics.NETWORK][last][0], out.w_norm)
    np.testing.assert_allclose(rig.topics[topics.NETWORK][last][1], out.phi.sum(), rtol=1e-15)
    if ctype != 'pd':
        assert np.all(out.w_norm > 0)               # the network did learn something
        assert out.phi.sum() > 1e-3                 # phi_sum is not trivially 0
    rig.wait_counter('samples_answered', N)
    assert rig.counter('duplicates_reanswered') == 1 and rig.counter('older_ignored') == 1
    rtt = np.array(rig.rtt_ns) * 1e-3
    med, mx = float(rig.diag['compute_median_us']), float(rig.diag['compute_max_us_total'])
    print(f'\n{ctype}: round trip state->command median {np.median(rtt):.0f} us, '
          f'p99 {np.percentile(rtt, 99):.0f} us; node compute median {med} us, max {mx} us')
    # the node's compute time (sample in -> command out, us) lies inside our round trip
    # (publish -> command received) of the same samples: a unit or clock slip shows here
    assert 0 < mx <= rtt.max(), (mx, rtt.max())


def _bad_trajectories() -> dict[str, tuple[list[dict[str, Any]], list[str] | None, int]]:
    ok = [0.0, 0.0, 0.0]
    return {
        'empty points': ([], None, 0),
        'empty joint_names': ([{'t_ns': 10 * MS, 'positions': ok}], [], 0),
        'unknown joints': ([{'t_ns': 10 * MS, 'positions': ok}], ['joint1', 'joint2', 'x'], 0),
        'missing joints': ([{'t_ns': 10 * MS, 'positions': [0, 0]}], ['joint1', 'joint2'], 0),
        'duplicate joint names': ([{'t_ns': 10 * MS, 'positions': ok}],
                                  ['joint1', 'joint1', 'joint2'], 0),
        'non-finite': ([{'t_ns': 10 * MS, 'positions': [0, float('nan'), 0]}], None, 0),
        'field lengths': ([{'t_ns': 10 * MS, 'positions': ok, 'velocities': [0, 0]}], None, 0),
        'not strictly increasing': ([{'t_ns': 20 * MS, 'positions': ok},
                                     {'t_ns': 20 * MS, 'positions': [1, 1, 1]}], None, 0),
        'ends in the past': ([{'t_ns': 10 * MS, 'positions': ok}], None, 1 * MS),
    }


def test_rejected_trajectories_keep_the_active_one(rig_factory: Callable[..., Rig]) -> None:
    rig = rig_factory('controller_type:=pd')
    k = 0
    for k in range(0, 50):
        rig.step(k * MS, measured(k))
    goal = np.array([0.3, -0.2, 0.25])
    rig.trajectory([{'t_ns': 40 * MS, 'positions': goal}])   # stamp 0: start now (49 ms)
    rig.wait_counter('accepted_trajectories', 1)
    for k in range(50, 120):
        rig.step(k * MS, measured(k))
    ref = rig.topics[topics.REFERENCE]
    rig.wait(lambda: 119 * MS in ref, 5.0, 'reference sample')
    qd = np.array([ref[i * MS][0] for i in range(0, 120)])
    assert np.abs(np.diff(qd, axis=0)).max() < 0.02          # continuous through the switch
    np.testing.assert_allclose(qd[49], paper_reference(0.049).q_d)
    np.testing.assert_allclose(qd[89:], np.tile(goal, (31, 1)), atol=1e-12)  # reached, held
    for i, (reason, (points, names, start)) in enumerate(_bad_trajectories().items()):
        rig.trajectory([dict(p) for p in points], names, start)
        rig.wait_counter('rejected_trajectories', i + 1)
        # alive, and the previous trajectory is still the one tracked
        k += 1
        rig.step(k * MS, measured(k))
        rig.wait(lambda: k * MS in ref, 5.0, 'reference sample')
        np.testing.assert_array_equal(ref[k * MS][0], goal, err_msg=reason)
        assert rig.counter('accepted_trajectories') == 1
    assert rig.proc.poll() is None
    text = rig.log.read_text()
    for reason in ('empty points', 'unknown joints', 'missing joints', 'duplicate joint names',
                   'non-finite', 'not after point 0', 'ends in the past', 'velocities has 2'):
        assert reason in text, reason


def test_paper_sinusoids_as_trajectory_reproduce_reference(rig_factory: Callable[..., Rig]
                                                           ) -> None:
    rig = rig_factory('controller_type:=tsmc')
    for k in range(0, 100):
        rig.step(k * MS, measured(k))
    # The paper's reference sampled every 10 ms from 0.2 s to 1.2 s, stamped 0.2 s (future).
    ts = 0.01 * np.arange(101)
    s = paper_reference(0.2 + ts)
    rig.trajectory([{'t_ns': int(round(t * 1e9)), 'positions': s.q_d[j],
                     'velocities': s.q_d_dot[j], 'accelerations': s.q_d_ddot[j]}
                    for j, t in enumerate(ts)], start_ns=200 * MS)
    rig.wait_counter('accepted_trajectories', 1)
    assert rig.diag['active_trajectory'] == 'quintic'
    for k in range(100, 1300):
        rig.step(k * MS, measured(k))
    ref = rig.topics[topics.REFERENCE]
    rig.wait(lambda: 1299 * MS in ref, 5.0, 'reference samples')
    err = max(np.abs(ref[k * MS][0] - paper_reference(k * 1e-3).q_d).max()
              for k in range(200, 1200))
    err_v = max(np.abs(ref[k * MS][1] - paper_reference(k * 1e-3).q_d_dot).max()
                for k in range(200, 1200))
    assert err < 1e-6 and err_v < 1e-6, (err, err_v)
    # before the start it is the running reference, continuous into the injected one
    qd = np.array([ref[k * MS][0] for k in range(0, 1300)])
    assert np.abs(np.diff(qd[:1200], axis=0)).max() < 1e-3
    np.testing.assert_allclose(qd[1200:], np.tile(s.q_d[-1], (100, 1)), atol=1e-12)


def test_stale_and_nonfinite_states_produce_no_command(rig_factory: Callable[..., Rig]) -> None:
    rig = rig_factory('controller_type:=tsmc', 'state_timeout:=0.4')
    for k in range(0, 20):
        rig.step(k * MS, measured(k))
    bad = measured(20).copy()
    bad[1] = float('nan')
    rig.no_answer(20 * MS, bad, wait=0.1)
    rig.wait_counter('nonfinite_states', 1)     # counted (next diagnostics, 0.1 s period)
    rig.step(20 * MS, measured(20))                         # a finite sample is answered
    # No sample for > state_timeout: stale (logged once), and a re-sent old sample is not
    # answered from it.
    assert rig.counter('stale_events') == 0
    rig.spin(0.6)
    rig.wait_counter('stale_events', 1)
    rig.no_answer(20 * MS, measured(20), wait=0.1)
    rig.step(21 * MS, measured(21))                          # fresh again
    # Driver restart: stamps back to 0 after a stale period -> a new run from t = 0.
    rig.spin(0.6)
    rig.wait_counter('stale_events', 2)
    rig.step(0, measured(0))
    rig.step(MS, measured(1))
    rig.wait_counter('new_runs', 1)
    ref = rig.topics[topics.REFERENCE]
    rig.wait(lambda: MS in ref, 5.0, 'reference')
    np.testing.assert_array_equal(ref[0][0], paper_reference(0.0).q_d)
    # Without a stale period an older stamp is just ignored.
    rig.no_answer(0, measured(0), wait=0.1)
    log = rig.log.read_text()
    assert log.count('non-finite state') == 1 and 'state stale' in log and 'new run' in log


def test_lifecycle_deactivate_sends_zero_once_then_silent(rig_factory: Callable[..., Rig]
                                                          ) -> None:
    from lifecycle_msgs.msg import Transition
    rig = rig_factory('controller_type:=pd')
    loop = make_control_loop('pd', default_params('pd'), joint_count=3, period=1e-3)
    mgr = ReferenceManager(3, 'paper')
    for k in range(0, 30):
        sp = mgr.sample(k * MS, measured(k))
        want = loop.step(k * MS, measured(k), Reference(sp.q_d, sp.q_d_dot, sp.q_d_ddot)).u
        u = rig.step(k * MS, measured(k))
        np.testing.assert_array_equal(u, want)     # the PD law's current while active
    assert np.abs(u).min() > 0.01                  # ... which is not zero here
    n0 = len(rig.cmds)
    assert rig.lifecycle(Transition.TRANSITION_DEACTIVATE)
    rig.wait(lambda: len(rig.cmds) == n0 + 1, 5.0, 'zero command')
    stamp, u, _ = rig.cmds[-1]
    assert stamp == 29 * MS and not u.any() and u.size == 3
    rig.no_answer(30 * MS, measured(30))
    assert len(rig.cmds) == n0 + 1                            # once
    # reactivate: answers again, reference time restarts at the first sample after activation
    assert rig.lifecycle(Transition.TRANSITION_ACTIVATE)
    rig.step(500 * MS, measured(500))
    ref = rig.topics[topics.REFERENCE]
    rig.wait(lambda: 500 * MS in ref, 5.0, 'reference')
    np.testing.assert_array_equal(ref[500 * MS][0], paper_reference(0.0).q_d)
    assert rig.lifecycle(Transition.TRANSITION_DEACTIVATE)
    assert rig.lifecycle(Transition.TRANSITION_CLEANUP)
    rig.spin(0.3)
    assert rig.node.count_publishers(topics.CURRENT_CMD) == 0


@pytest.mark.parametrize('param,named', [('reference:=sinus', 'reference'),
                                         ('gains.Kp:=[1.0, -2.0, 3.0]', 'gains.Kp'),
                                         ('gains.kp:=[1.0, 2.0, 3.0]', 'gains.kp'),
                                         ('velocity_source:=encoder', 'velocity_source')])
def test_bad_parameter_exits_nonzero_naming_it(ros_env: dict[str, str], param: str,
                                               named: str) -> None:
    r = subprocess.run(tsmc_cmd('controller', '--ros-args', '-p', 'controller_type:=pd',
                                '-p', param), env=ros_env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2, r.stdout + r.stderr
    assert named in r.stderr + r.stdout


def test_sigterm_exits_zero(ros_env: dict[str, str], tmp_path: Path) -> None:
    cpu = max(os.sched_getaffinity(0))      # one this test may run on
    with open(tmp_path / 'log', 'w') as f:
        p = subprocess.Popen(tsmc_cmd('controller', '--ros-args', '--params-file',
                                      str(Path(__file__).parent.parent / 'config' /
                                          'controller.yaml'), '-p', 'timer_slack_ns:=1',
                                      '-p', f'cpu_affinity:={cpu}'),
                             env=ros_env, stdout=f, stderr=subprocess.STDOUT)
        end = time.monotonic() + 30
        while 'cpu affinity' not in (tmp_path / 'log').read_text():   # after 'active'
            assert time.monotonic() < end and p.poll() is None, (tmp_path / 'log').read_text()
            time.sleep(0.05)
        # timer_slack_ns:=1 on every thread, the middleware's too (Linux: 50000)
        slack, pinned = set(), set()
        for t in os.listdir(f'/proc/{p.pid}/task'):
            try:
                slack.add(int(open(f'/proc/{t}/timerslack_ns').read()))
                pinned.add(frozenset(os.sched_getaffinity(int(t))))
            except (FileNotFoundError, ProcessLookupError):   # a thread that ended meanwhile
                pass
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=15) == 0
    text = (tmp_path / 'log').read_text()
    assert 'Traceback' not in text and 'not every subscriber' not in text, text
    assert slack == {1} and re.search(r'timer slack 1 ns for \d+ threads', text), (slack, text)
    # cpu_affinity: every thread, the middleware's too, on that one CPU
    assert pinned == {frozenset({cpu})}, pinned
    assert re.search(rf'cpu affinity \[{cpu}\] for \d+ threads', text), text


def test_topic_reference_with_sim_time(rig_factory: Callable[..., Rig]) -> None:
    from rosgraph_msgs.msg import Clock
    rig = rig_factory('controller_type:=pd', 'reference:=topic', 'use_sim_time:=true',
                      'state_timeout:=0.5')
    clock = rig.node.create_publisher(Clock, topics.CLOCK, 10)
    rig.wait(lambda: clock.get_subscription_count() > 0, 10.0, '/clock subscriber')

    def tick(k_ns: int) -> None:
        c = Clock()
        c.clock.sec, c.clock.nanosec = divmod(k_ns, 1_000_000_000)
        clock.publish(c)

    for k in range(0, 5):                     # reference=topic: nothing until a trajectory
        tick(k * MS)
        rig.no_answer(k * MS, measured(k), wait=0.05)
    rig.trajectory([{'t_ns': 100 * MS, 'positions': [0.2, 0.2, 0.2]}])
    rig.wait_counter('accepted_trajectories', 1)
    for k in range(5, 120):
        tick(k * MS)
        rig.step(k * MS, measured(k))
    ref = rig.topics[topics.REFERENCE]
    rig.wait(lambda: 119 * MS in ref, 5.0, 'reference')
    # starts from the measured position at rest, then reaches and holds the point
    np.testing.assert_allclose(ref[5 * MS][0], measured(4), atol=1e-3)
    np.testing.assert_allclose(ref[110 * MS][0], 0.2, atol=1e-12)
    # a sample far behind /clock (a backlog) is stale: no command. The clock and the sample
    # travel on two topics: wait until the controller's clock (the sim-time stamp of its
    # /diagnostics) has reached 2 s before sending the sample, rather than assume an order.
    tick(2000 * MS)
    rig.wait(lambda: rig.diag_stamp_ns >= 2000 * MS, 5.0, 'controller clock at 2 s')
    rig.no_answer(120 * MS, measured(120), wait=0.1)
    rig.wait_counter('stale_samples', 1)


def test_undecodable_states_are_counted_and_answered_by_nothing(
        rig_factory: Callable[..., Rig]) -> None:
    # The controller takes /joint_states as CDR bytes and decodes them itself: garbage on the
    # topic is counted and logged once, and the loop goes on as if it had not been sent.
    from tsmc_ros.io import cdr

    rig = rig_factory('controller_type:=tsmc')
    loop = make_control_loop('tsmc', default_params('tsmc'), joint_count=3, period=1e-3)
    mgr = ReferenceManager(3, 'paper')

    def expected(k: int) -> np.ndarray:
        sp = mgr.sample(k * MS, measured(k))
        return loop.step(k * MS, measured(k), Reference(sp.q_d, sp.q_d_dot, sp.q_d_ddot)).u

    good = cdr.encode_joint_state(5 * MS, J, measured(5).tolist())
    for k in range(10):
        np.testing.assert_array_equal(rig.step(k * MS, measured(k)), expected(k))
        if k == 4:
            for raw in (b'\x00\x01\x00\x00' + bytes(5), good[:-4], b'\x42' * 64, good[:20]):
                n0 = len(rig.cmds)
                rig.state_pub.publish(raw)
                rig.spin(0.05)
                assert len(rig.cmds) == n0
            rig.wait_counter('malformed_states', 4)
    assert rig.log.read_text().count('undecodable /joint_states') == 1
