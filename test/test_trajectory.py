"""Unit tests of tsmc_ros.core.trajectory (pure: no ROS)."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from tsmc_ros.core.trajectory import (HoldReference, InterpolatedTrajectory, ReferenceManager,
                                      Setpoint, TrajectoryPoint, paper_reference,
                                      validate_trajectory)
from tsmc_ros.errors import TrajectoryError, TsmcError

J = ('joint1', 'joint2', 'joint3')
MS = 1_000_000


def pt(t_ms: float, pos: list[float], vel: list[float] = (), acc: list[float] = (),
       eff: list[float] = ()) -> TrajectoryPoint:
    return TrajectoryPoint(int(round(t_ms * MS)), pos, vel, acc, eff)


def sinusoid_points(t0: float, dt: float, count: int) -> list[TrajectoryPoint]:
    """The paper's reference sampled at t0 + j dt (s), j = 0..count-1, time_from_start j dt."""
    ts = dt * np.arange(count)
    s = paper_reference(t0 + ts)
    return [TrajectoryPoint(int(round(t * 1e9)), s.q_d[j], s.q_d_dot[j], s.q_d_ddot[j])
            for j, t in enumerate(ts)]


def test_paper_reference_values_and_derivatives() -> None:
    s0 = paper_reference(0.0)
    np.testing.assert_allclose(s0.q_d, [0.1, 0.05, -0.1])
    np.testing.assert_allclose(s0.q_d_dot, [0.3, 0.1, 0.3])
    np.testing.assert_allclose(s0.q_d_ddot, [0.0, 0.0, 0.0], atol=1e-15)
    s = paper_reference(np.pi / 2)
    np.testing.assert_allclose(s.q_d, [0.4, 0.05 + 0.2 * np.sin(np.pi / 4), 0.2])
    h, t = 1e-5, 0.7
    d = (paper_reference(t + h).q_d - paper_reference(t - h).q_d) / (2 * h)
    dd = (paper_reference(t + h).q_d_dot - paper_reference(t - h).q_d_dot) / (2 * h)
    np.testing.assert_allclose(d, paper_reference(t).q_d_dot, atol=1e-9)
    np.testing.assert_allclose(dd, paper_reference(t).q_d_ddot, atol=1e-9)
    assert paper_reference(np.zeros(5)).q_d.shape == (5, 3)


def test_paper_reference_scalar_path_matches_array_path() -> None:
    """A scalar t takes a float path (every sample); it must give the array path's values."""
    ts = np.linspace(0.0, 40.0, 1001)
    batch = paper_reference(ts)
    for k in (0, 1, 17, 500, 1000):
        for t in (float(ts[k]), np.float64(ts[k])):
            s = paper_reference(t)
            assert isinstance(s.q_d, np.ndarray) and s.q_d.shape == (3,)
            for f in ('q_d', 'q_d_dot', 'q_d_ddot'):
                np.testing.assert_allclose(getattr(s, f), getattr(batch, f)[k], rtol=1e-15,
                                           atol=1e-16)
    np.testing.assert_array_equal(paper_reference(2).q_d, paper_reference(2.0).q_d)
    m = ReferenceManager(3, 'paper')
    for k in range(0, 200, 37):           # t = (stamp - t0) * 1e-9, t0 = 3 ms the first sample
        s = m.sample(3 * MS + k * MS, np.zeros(3))
        np.testing.assert_array_equal(s.q_d, paper_reference((k * MS) * 1e-9).q_d)  # type: ignore


def test_setpoint_is_a_frozen_dataclass() -> None:
    import dataclasses
    s = Setpoint(np.zeros(3), np.ones(3), np.full(3, 2.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.q_d = np.ones(3)  # type: ignore[misc]
    assert [f.name for f in dataclasses.fields(s)] == ['q_d', 'q_d_dot', 'q_d_ddot']
    r = dataclasses.replace(s, q_d_dot=np.zeros(3))
    assert not r.q_d_dot.any() and r.q_d_ddot[0] == 2.0
    assert Setpoint(q_d=s.q_d, q_d_dot=s.q_d_dot, q_d_ddot=s.q_d_ddot).q_d_ddot is s.q_d_ddot


def test_hold_reference() -> None:
    s = HoldReference(np.array([0.1, -0.2, 0.3]))(12.0)
    np.testing.assert_array_equal(s.q_d, [0.1, -0.2, 0.3])
    assert not s.q_d_dot.any() and not s.q_d_ddot.any()


def test_valid_trajectory_is_reordered_to_controller_joints() -> None:
    spec = validate_trajectory(['joint3', 'joint1', 'joint2'],
                               [pt(10, [3, 1, 2], [30, 10, 20]), pt(20, [6, 4, 5], [0, 0, 0])], J)
    np.testing.assert_array_equal(spec.positions, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(spec.velocities, [[10, 20, 30], [0, 0, 0]])
    assert spec.accelerations is None and spec.kind == 'cubic'
    assert spec.times_ns.tolist() == [10 * MS, 20 * MS]
    assert validate_trajectory(J, [pt(5, [0, 0, 0])], J).kind == 'spline'
    assert validate_trajectory(J, [pt(5, [0, 0, 0], [0, 0, 0], [0, 0, 0])], J).kind == 'quintic'
    # effort of the right length is accepted (and unused)
    validate_trajectory(J, [pt(5, [0, 0, 0], eff=[1, 2, 3])], J)


BAD = {
    'empty joint_names': ([], [pt(10, [0, 0, 0])], 0, None),
    'empty points': (list(J), [], 0, None),
    'duplicate': (['joint1', 'joint1', 'joint3'], [pt(10, [0, 0, 0])], 0, None),
    'unknown joints': (['joint1', 'joint2', 'elbow'], [pt(10, [0, 0, 0])], 0, None),
    'missing joints': (['joint1', 'joint2'], [pt(10, [0, 0])], 0, None),
    'non-finite positions': (list(J), [pt(10, [0, np.nan, 0])], 0, None),
    'non-finite velocities': (list(J), [pt(10, [0, 0, 0], [0, np.inf, 0])], 0, None),
    'positions has 2 values': (list(J), [pt(10, [0, 0])], 0, None),
    'velocities has 2 values': (list(J), [pt(10, [0, 0, 0], [0, 0])], 0, None),
    'accelerations has 4 values': (list(J), [pt(10, [0, 0, 0], [0, 0, 0], [0, 0, 0, 0])], 0,
                                   None),
    'effort has 1 values': (list(J), [pt(10, [0, 0, 0], eff=[1])], 0, None),
    'no positions': (list(J), [pt(10, [], [0, 0, 0])], 0, None),
    'not after point 0': (list(J), [pt(10, [0, 0, 0]), pt(10, [1, 1, 1])], 0, None),
    'not after point 1': (list(J), [pt(10, [0, 0, 0]), pt(20, [1, 1, 1]), pt(15, [2, 2, 2])],
                          0, None),
    'negative time_from_start': (list(J), [pt(-1, [0, 0, 0])], 0, None),
    'some points only': (list(J), [pt(10, [0, 0, 0], [0, 0, 0]), pt(20, [1, 1, 1])], 0, None),
    'accelerations without velocities': (list(J), [pt(10, [0, 0, 0], (), [0, 0, 0])], 0, None),
    'ends in the past': (list(J), [pt(10, [0, 0, 0]), pt(20, [1, 1, 1])], 100 * MS, 500 * MS),
}


@pytest.mark.parametrize('reason', sorted(BAD))
def test_each_rejection_rule(reason: str) -> None:
    names, points, start, now = BAD[reason]
    with pytest.raises(TrajectoryError, match=reason.split(' has ')[0]) as info:
        validate_trajectory(names, points, J, start_ns=start, now_ns=now)
    assert isinstance(info.value, TsmcError) and isinstance(info.value, ValueError)
    if ' has ' in reason:
        assert reason in str(info.value)


def test_future_stamp_that_ends_later_is_accepted() -> None:
    spec = validate_trajectory(J, [pt(10, [0, 0, 0])], J, start_ns=495 * MS, now_ns=500 * MS)
    assert spec.end_ns(500 * MS) == 505 * MS
    # stamp 0 never ends in the past: it starts now
    assert validate_trajectory(J, [pt(10, [0, 0, 0])], J, 0, 10**12).end_ns(10**12) == 10**12 + 10 * MS


def test_quintic_sinusoid_reproduces_paper_reference() -> None:
    spec = validate_trajectory(J, sinusoid_points(0.0, 0.01, 201), J)
    tr = InterpolatedTrajectory(spec, 0, paper_reference(0.0))
    assert tr.kind == 'quintic'
    for k in range(0, 2000):
        s, r = tr(k * MS), paper_reference(k * 1e-3)
        assert np.abs(s.q_d - r.q_d).max() < 1e-6
        assert np.abs(s.q_d_dot - r.q_d_dot).max() < 1e-6
        assert np.abs(s.q_d_ddot - r.q_d_ddot).max() < 1e-4
    end = tr(2000 * MS)   # hold the final position after the last point
    np.testing.assert_allclose(end.q_d, paper_reference(2.0).q_d, atol=1e-12)
    assert not end.q_d_dot.any() and not end.q_d_ddot.any()
    np.testing.assert_array_equal(tr(5000 * MS).q_d, end.q_d)


def test_cubic_hermite_matches_knots_and_velocities() -> None:
    pos = [[0.1, 0.2, 0.3], [0.5, -0.1, 0.0], [0.2, 0.0, 0.4]]
    vel = [[1.0, 0.0, -1.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.0]]
    spec = validate_trajectory(J, [pt(100 * (i + 1), p, v) for i, (p, v) in
                                   enumerate(zip(pos, vel))], J)
    start = Setpoint(np.zeros(3), np.array([0.2, 0.0, 0.1]), np.zeros(3))
    tr = InterpolatedTrajectory(spec, 0, start)
    assert tr.kind == 'cubic'
    np.testing.assert_allclose(tr(0).q_d, 0, atol=1e-15)
    np.testing.assert_allclose(tr(0).q_d_dot, start.q_d_dot, atol=1e-12)
    for i in range(2):  # interior knots (the last one is the hold)
        s = tr((i + 1) * 100 * MS)
        np.testing.assert_allclose(s.q_d, pos[i], atol=1e-12)
        np.testing.assert_allclose(s.q_d_dot, vel[i], atol=1e-12)


def test_positions_only_is_a_c2_spline_from_current_velocity() -> None:
    pos = [[0.1, 0.2, 0.3], [0.5, -0.1, 0.0], [0.2, 0.0, 0.4], [0.0, 0.0, 0.0]]
    spec = validate_trajectory(J, [pt(100 * (i + 1), p) for i, p in enumerate(pos)], J)
    start = Setpoint(np.array([0.0, 0.1, 0.0]), np.array([0.3, -0.2, 0.1]), np.zeros(3))
    tr = InterpolatedTrajectory(spec, 50 * MS, start)
    assert tr.kind == 'spline'
    np.testing.assert_allclose(tr(50 * MS).q_d, start.q_d, atol=1e-15)
    np.testing.assert_allclose(tr(50 * MS).q_d_dot, start.q_d_dot, atol=1e-12)
    for i in range(3):
        k_ns = (i + 1) * 100 * MS + 50 * MS
        np.testing.assert_allclose(tr(k_ns).q_d, pos[i], atol=1e-12)
        # C2: acceleration continuous across the interior knot
        a_lo, a_hi = tr(k_ns - 1000).q_d_ddot, tr(k_ns + 1000).q_d_ddot
        np.testing.assert_allclose(a_lo, a_hi, atol=1e-2)  # |a| ~ 100
    # zero final velocity: the hold after the end is C1
    np.testing.assert_allclose(tr(450 * MS - 1000).q_d_dot, 0, atol=1e-3)  # 1 us * |a|
    np.testing.assert_array_equal(tr(450 * MS).q_d, pos[-1])


def _served(m: ReferenceManager, k0: int, k1: int) -> np.ndarray:
    return np.array([m.sample(k * MS, np.zeros(3)).q_d for k in range(k0, k1)])  # type: ignore


def test_manager_replacement_keeps_qd_continuous() -> None:
    m = ReferenceManager(3, 'paper')
    a = _served(m, 0, 100)
    np.testing.assert_allclose(a[50], paper_reference(0.05).q_d)
    # stamp 0: start now (after the last sample, 99 ms); first point 50 ms later
    m.submit(validate_trajectory(J, [pt(50, [0.3, 0.3, 0.3]), pt(100, [0.2, 0.2, 0.2])], J))
    b = _served(m, 100, 300)
    q = np.vstack((a, b))
    assert np.abs(q[100] - q[99]).max() < 1e-3               # no jump at the switch
    assert np.abs(np.diff(q, axis=0)).max() < 0.02
    np.testing.assert_allclose(q[149], [0.3, 0.3, 0.3], atol=1e-12)   # 99 + 50 ms
    np.testing.assert_allclose(q[199:], 0.2, atol=1e-12)               # held after the end
    # replace a running trajectory mid-segment: still continuous
    m.submit(validate_trajectory(J, [pt(20, [0.0, 0.0, 0.0], [0, 0, 0], [0, 0, 0])], J))
    c = _served(m, 300, 400)
    assert abs(c[0] - q[-1]).max() < 1e-3 and np.abs(np.diff(c, axis=0)).max() < 0.03
    np.testing.assert_allclose(c[-1], 0, atol=1e-12)


def test_manager_future_stamp_is_honoured() -> None:
    m = ReferenceManager(3, 'hold')
    _served(m, 0, 10)
    # stamp 0.5 s: the first point (time_from_start 0) is reached at exactly 500 ms
    m.submit(validate_trajectory(J, [pt(0, [0.1, 0.1, 0.1]), pt(100, [0.2, 0.2, 0.2])], J,
                                 start_ns=500 * MS))
    q = _served(m, 10, 700)
    np.testing.assert_allclose(q[500 - 10], 0.1, atol=1e-12)
    assert np.all(q[:100] < 0.1 - 1e-6)        # still on the way there
    np.testing.assert_allclose(q[600 - 10:], 0.2, atol=1e-12)
    with pytest.raises(TrajectoryError, match='ends in the past'):
        m.submit(validate_trajectory(J, [pt(10, [0, 0, 0])], J, start_ns=100 * MS))


def test_manager_hold_and_topic_modes() -> None:
    m = ReferenceManager(3, 'hold')
    q0 = np.array([0.01, -0.02, 0.03])
    s = m.sample(7 * MS, q0)
    assert m.t0_ns == 7 * MS
    np.testing.assert_array_equal(m.sample(9 * MS, q0 + 1).q_d, q0)  # type: ignore[union-attr]
    assert not s.q_d_dot.any()  # type: ignore[union-attr]
    t = ReferenceManager(3, 'topic')
    assert t.sample(0, q0) is None and t.sample(MS, q0 + 0.1) is None
    t.submit(validate_trajectory(J, [pt(100, [0.5, 0.5, 0.5])], J))
    # starts from the latest measured position at rest
    np.testing.assert_allclose(t.sample(2 * MS, q0).q_d, q0 + 0.1, atol=1e-3)  # type: ignore
    np.testing.assert_allclose(t.sample(101 * MS, q0).q_d, 0.5)  # type: ignore[union-attr]
    with pytest.raises(TrajectoryError, match='reference'):
        ReferenceManager(3, 'sinus')


def test_submit_before_first_sample_starts_there() -> None:
    m = ReferenceManager(3, 'paper')
    m.submit(validate_trajectory(J, [pt(100, [0.0, 0.0, 0.0])], J))
    s = m.sample(40 * MS, np.zeros(3))
    np.testing.assert_allclose(s.q_d, paper_reference(0.0).q_d)   # type: ignore[union-attr]
    np.testing.assert_allclose(m.sample(140 * MS, np.zeros(3)).q_d, 0)  # type: ignore


def test_reset_forgets_run() -> None:
    m = ReferenceManager(3, 'paper')
    _served(m, 100, 200)
    m.submit(validate_trajectory(J, [pt(10, [1, 1, 1])], J))
    m.reset()
    assert m.active is None and m.last_stamp_ns is None
    np.testing.assert_allclose(m.sample(0, np.zeros(3)).q_d, [0.1, 0.05, -0.1])  # type: ignore


def test_core_imports_no_ros() -> None:
    code = ('import sys, tsmc_ros.core.trajectory; '
            'bad = [m for m in sys.modules if m.startswith(("rclpy", "sensor_msgs", '
            '"trajectory_msgs"))]; assert not bad, bad')
    subprocess.run([sys.executable, '-c', code], check=True)
