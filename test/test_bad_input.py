"""Bad input: every malformed input is rejected, counted, and loses nothing.

Real processes on loopback DDS: a ``tsmc controller`` fed malformed trajectories, a
``tsmc sim-driver`` fed malformed commands (and a flood faster than 1 kHz), every node started
with invalid parameters, and ``tsmc metrics`` / ``tsmc replay`` given broken files. Each input is
checked: the node keeps running and its ``/diagnostics`` counter shows the rejection, or (start-up,
files) the process exits non-zero with a message naming the parameter / the problem, never a
traceback.
"""
from __future__ import annotations

import math
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import tsmc_cmd
from tsmc_ros.io import bag, cdr
from tsmc_ros import topics
from tsmc_ros.core.trajectory import paper_reference

MS = 1_000_000
J = list(topics.JOINT_NAMES)
NAN, INF = math.nan, math.inf

def stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Node:
    """Test-side rclpy node with publishers/subscribers made on demand."""

    def __init__(self, ctx: Any) -> None:
        import rclpy
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.node = rclpy.create_node('bad_input_tester', context=ctx)
        self.qos = QoSProfile(depth=topics.DEPTH_1KHZ, reliability=ReliabilityPolicy.RELIABLE)
        self.ex = EventsExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.diag: dict[str, dict[str, str]] = {}
        from diagnostic_msgs.msg import DiagnosticArray

        def on_diag(m: Any) -> None:
            for st in m.status:
                self.diag[st.hardware_id] = {kv.key: kv.value for kv in st.values}
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, 100)

    def wait(self, cond: Callable[[], bool], timeout: float, what: str,
             proc: subprocess.Popen[str] | None = None, log: Path | None = None) -> None:
        end = time.monotonic() + timeout
        while not cond():
            if proc is not None and proc.poll() is not None:
                raise AssertionError(f'process exited ({proc.returncode}) waiting for {what}:\n'
                                     + (log.read_text() if log else ''))
            if time.monotonic() > end:
                raise AssertionError(f'no {what} within {timeout} s\n'
                                     + (log.read_text() if log else ''))
            self.ex.spin_once(timeout_sec=0.005)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


def _popen(log: Path, env: dict[str, str], *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(tsmc_cmd(*args), env=env, stdout=open(log, 'w'),
                            stderr=subprocess.STDOUT, text=True)


def _stop(p: subprocess.Popen[str]) -> int:
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            return p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
    return int(p.wait(5))


# ------------------------------------------------------------------ trajectories

def _pt(t: float, pos: list[float] | None = None, vel: list[float] | None = None,
        acc: list[float] | None = None, eff: list[float] | None = None,
        t_ns: int | None = None) -> dict[str, Any]:
    return {'t_ns': int(round(t * 1e9)) if t_ns is None else t_ns,
            'positions': [0.1, 0.2, 0.3] if pos is None else pos,
            'velocities': vel or [], 'accelerations': acc or [], 'effort': eff or []}


# name -> (joint_names, points, header stamp ns)
BAD_TRAJECTORIES: dict[str, tuple[list[str], list[dict[str, Any]], int]] = {
    'empty points': (J, [], 0),
    'empty joint names': ([], [_pt(1.0)], 0),
    'unknown joint': (['joint1', 'joint2', 'elbow'], [_pt(1.0)], 0),
    'missing joint (partial goal)': (['joint1', 'joint2'], [_pt(1.0, [0.1, 0.2])], 0),
    'repeated names': (['joint1', 'joint1', 'joint2'], [_pt(1.0)], 0),
    'positions length mismatch': (J, [_pt(1.0, [0.1, 0.2])], 0),
    'velocities length mismatch': (J, [_pt(1.0, vel=[0.0, 0.0])], 0),
    'NaN position': (J, [_pt(1.0, [0.1, NAN, 0.3])], 0),
    'inf position': (J, [_pt(1.0, [INF, 0.2, 0.3])], 0),
    'NaN velocity': (J, [_pt(1.0, vel=[0.0, 0.0, NAN])], 0),
    '-inf acceleration': (J, [_pt(1.0, vel=[0.0] * 3, acc=[0.0, -INF, 0.0])], 0),
    'NaN effort': (J, [_pt(1.0, eff=[NAN, 0.0, 0.0])], 0),
    'negative time_from_start': (J, [_pt(0.0, t_ns=-500 * MS), _pt(1.0)], 0),
    'time_from_start not increasing': (J, [_pt(1.0), _pt(1.0)], 0),
    'time_from_start decreasing': (J, [_pt(1.0), _pt(2.0), _pt(1.5)], 0),
    'no positions': (J, [_pt(1.0, pos=[], vel=[0.0] * 3)], 0),
    'velocities on some points only': (J, [_pt(1.0, vel=[0.0] * 3), _pt(2.0)], 0),
    'accelerations without velocities': (J, [_pt(1.0, acc=[0.0] * 3)], 0),
    'ends in the past': (J, [_pt(0.001)], 5 * MS),
    'huge point count with one NaN at the end': (
        J, [_pt(1e-3 * (i + 1), [0.1, 0.2, 0.3 if i < 19999 else NAN]) for i in range(20000)],
        0),
}


def test_malformed_trajectories_are_rejected_counted_and_harmless(
        tmp_path: Path, ros_env: dict[str, str], ros_context: Any) -> None:
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    log = tmp_path / 'controller.log'
    proc = _popen(log, ros_env, 'controller', '--ros-args', '-p', 'controller_type:=pd',
                  '-p', 'diagnostics_period:=0.05', '-p', 'state_timeout:=30.0')
    t = Node(ros_context)
    cmds: list[tuple[int, list[float]]] = []
    refs: dict[int, list[float]] = {}
    t.node.create_subscription(JointState, topics.REFERENCE,
                               lambda m: refs.__setitem__(stamp_ns(m), list(m.position)), t.qos)
    state_pub = t.node.create_publisher(JointState, topics.JOINT_STATES, t.qos)
    traj_pub = t.node.create_publisher(JointTrajectory, topics.TRAJECTORY, 10)
    t.node.create_subscription(JointState, topics.CURRENT_CMD,
                               lambda m: cmds.append((stamp_ns(m), list(m.effort))), t.qos)
    hw = topics.CONTROLLER_NODE
    k = 0

    def step() -> list[float]:
        """One lockstep sample; the controller must answer it."""
        nonlocal k
        m = JointState()
        m.name = J
        m.position = [0.0, 0.0, 0.0]
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * MS, 1_000_000_000)
        n0 = len(cmds)
        state_pub.publish(m)
        t.wait(lambda: len(cmds) > n0 and k * MS in refs, 10, f'answer to sample {k}', proc,
               log)
        assert cmds[n0][0] == k * MS
        k += 1
        return cmds[n0][1]

    def send(names: list[str], points: list[dict[str, Any]], start_ns: int) -> None:
        m = JointTrajectory()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(start_ns, 1_000_000_000)
        m.joint_names = names
        for p in points:
            pt = JointTrajectoryPoint()
            sec, nsec = divmod(p['t_ns'], 1_000_000_000)
            pt.time_from_start.sec, pt.time_from_start.nanosec = sec, nsec
            for f in ('positions', 'velocities', 'accelerations', 'effort'):
                setattr(pt, f, [float(x) for x in p[f]])
            m.points.append(pt)
        traj_pub.publish(m)

    def counter(key: str) -> int:
        return int(t.diag.get(hw, {}).get(key, -1))

    try:
        t.wait(lambda: state_pub.get_subscription_count() > 0 and
               traj_pub.get_subscription_count() > 0 and
               t.node.count_publishers(topics.CURRENT_CMD) > 0 and hw in t.diag, 30,
               'controller', proc, log)
        time.sleep(0.2)
        for _ in range(10):
            step()
        u_paper = step()                 # paper reference: non-zero command at rest
        for i, (name, (names, points, start)) in enumerate(BAD_TRAJECTORIES.items()):
            send(names, points, start)
            t.wait(lambda: counter('rejected_trajectories') == i + 1, 30,
                   f'rejection of "{name}"', proc, log)
            assert counter('accepted_trajectories') == 0, name
            step()                           # alive and still answering
        # the active reference was kept through all of it: still the paper's sinusoids,
        # sample by sample (t from the first sample, stamp 0)
        for s in range(k):
            np.testing.assert_allclose(refs[s * MS], paper_reference(s * 1e-3).q_d,
                                       rtol=0, atol=1e-15, err_msg=f'sample {s}')
        assert counter('rejected_trajectories') == len(BAD_TRAJECTORIES)
        # permuted joint order is not an error (names map columns): accepted, reordered
        send(['joint3', 'joint1', 'joint2'], [_pt(0.5, [0.3, 0.1, 0.2])], 0)
        t.wait(lambda: counter('accepted_trajectories') == 1, 30, 'permuted accepted',
               proc, log)
        # a huge valid trajectory: accepted, the node keeps answering afterwards
        send(J, [_pt(1e-3 * (i + 1), [0.1, 0.2, 0.3]) for i in range(20000)], 0)
        t.wait(lambda: counter('accepted_trajectories') == 2, 60, 'huge accepted', proc, log)
        for _ in range(5):
            step()
        assert proc.poll() is None
        assert u_paper != [0.0, 0.0, 0.0]
    finally:
        rc = _stop(proc)
        t.close()
    assert rc == 0, log.read_text()
    assert 'Traceback' not in log.read_text()


# ------------------------------------------------------------------ commands to the driver

def test_malformed_commands_and_a_flood_are_rejected_counted_and_change_nothing(
        tmp_path: Path, ros_env: dict[str, str], ros_context: Any) -> None:
    from sensor_msgs.msg import JointState
    from sim_driver.plant import ArmPlant, PlantParams

    K = 250
    log = tmp_path / 'driver.log'
    proc = _popen(log, ros_env, 'sim-driver', '--ros-args', '-p', 'discovery_wait:=0.0',
                  '-p', f'duration:={K * 1e-3}',
                  '-p', 'diagnostics_period:=0.05')
    t = Node(ros_context)
    pub = t.node.create_publisher(JointState, topics.CURRENT_CMD, t.qos)
    gt: dict[int, list[float]] = {}
    flood_sent = 0

    def valid(k: int) -> list[float]:
        if 20 <= k < 30:
            return [50.0, -50.0, 7.5]           # beyond the +-5 A limit: clamped and counted
        return [0.5 * math.sin(k / 30), 1.4, 0.2]

    def cmd(names: list[str], effort: list[float], stamp: int,
            position: list[float] | None = None) -> JointState:
        m = JointState()
        m.name = names
        m.effort = [float(x) for x in effort]
        m.position = position or []
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        return m

    # sample index -> malformed commands sent before the valid answer; expected counter
    bad: dict[int, tuple[str, Callable[[int], JointState | bytes]]] = {
        10: ('rejected_non_finite', lambda s: cmd(J, [NAN, 0.0, 0.0], s)),
        11: ('rejected_non_finite', lambda s: cmd(J, [0.0, INF, 0.0], s)),
        12: ('rejected_non_finite', lambda s: cmd(J, [0.0, 0.0, -INF], s)),
        13: ('rejected_names', lambda s: cmd(['a', 'b', 'c'], [1.0, 1.0, 1.0], s)),
        14: ('rejected_names', lambda s: cmd(['joint1', 'joint2'], [1.0, 1.0], s)),
        15: ('rejected_names', lambda s: cmd(['joint1', 'joint1', 'joint2'], [1.0] * 3, s)),
        16: ('rejected_names', lambda s: cmd(J + ['joint4'], [1.0] * 4, s)),
        17: ('rejected_length', lambda s: cmd(J, [1.0, 1.0], s)),
        18: ('rejected_length', lambda s: cmd(J, [1.0] * 4, s)),
        19: ('rejected_length', lambda s: cmd(J, [1.0] * 3, s, position=[0.0, 0.0])),
        # serialized garbage published as raw bytes (the driver decodes CDR itself)
        20: ('rejected_malformed', lambda s: b'\x00\x01\x00\x00' + bytes(5)),
        21: ('rejected_malformed',
             lambda s: cdr.encode_joint_state(s, J, [], [], [1.0] * 3)[:-4]),
        22: ('rejected_malformed', lambda s: b'\x42' * 64),
        30: ('stale_commands', lambda s: cmd(J, [4.0, 4.0, 4.0], s - 5 * MS)),
        31: ('stale_commands', lambda s: cmd(J, [4.0, 4.0, 4.0], s + 7 * MS)),
    }
    FLOOD = range(100, 200)      # 20 extra commands per sample, stale stamps, wrong values
    FLOOD_N = 20
    flooded: set[int] = set()
    bad_sent: set[int] = set()

    def on_js(m: JointState) -> None:
        nonlocal flood_sent
        s = stamp_ns(m)
        k = s // MS
        if k in bad and k not in bad_sent:       # once, even if the sample is re-published
            bad_sent.add(k)
            pub.publish(bad[k][1](s))
        if k in FLOOD and k not in flooded:      # once per sample, not per re-publication
            flooded.add(k)
            for j in range(FLOOD_N):
                pub.publish(cmd(J, [-3.0, 3.0, -3.0], s - (j + 1) * MS))
            flood_sent += FLOOD_N
        pub.publish(cmd(['joint2', 'joint3', 'joint1'], np.roll(valid(k), -1).tolist(), s))

    t.node.create_subscription(JointState, topics.JOINT_STATES, on_js, t.qos)
    t.node.create_subscription(
        JointState, topics.GROUND_TRUTH,
        lambda m: gt.__setitem__(stamp_ns(m) // MS, list(m.position) + list(m.effort)), t.qos)
    try:
        t.wait(lambda: proc.poll() is not None, 90, 'driver to finish')
        t.ex.spin_once(timeout_sec=0.2)
    finally:
        rc = _stop(proc)
        t.close()
    out = log.read_text()
    assert rc == 0 and f'stopped at sample {K}' in out, out
    d = t.diag['tsmc_arm_sim']
    expect: dict[str, int] = {}
    for key, _ in bad.values():
        expect[key] = expect.get(key, 0) + 1
    for key in ('rejected_non_finite', 'rejected_names', 'rejected_length', 'rejected_malformed'):
        assert int(d[key]) == expect[key], (key, d)
    assert int(d['rejected']) == 13
    # every stale command counted: the two malformed ones and the whole flood (plus answers to
    # re-published samples, if the driver had to re-publish one)
    assert int(d['stale_commands']) == 2 + flood_sent + int(d['republished']), d
    assert flood_sent == 2000 and int(d['clamps']) > 0 and d['watchdog'] == 'ok'
    # nothing of it reached the plant: the run equals the plant driven by the valid commands
    with ArmPlant(PlantParams.default(), seed=0) as plant:
        for k in range(K):
            plant.step(np.array(valid(k)))
            assert gt[k + 1] == list(plant.q) + list(plant.current), k + 1
    assert gt[25][3:] == [5.0, -5.0, 5.0]           # clamped to the limit


# ------------------------------------------------------------------ parameters

BAD_PARAMETERS: list[tuple[str, list[str], str]] = [
    # (node, -p arguments, text the error must name)
    ('sim-driver', ['mode:=fast'], 'mode'),
    ('sim-driver', ['watchdog_timeout:=-1.0'], 'watchdog_timeout'),
    ('sim-driver', ['deadline:=1.5'], 'deadline'),
    ('sim-driver', ['lockstep_retries:=-1'], 'lockstep_retries'),
    ('sim-driver', ['lockstep_busy_wait:=-0.001'], 'lockstep_busy_wait'),
    ('sim-driver', ['duration:=abc'], 'duration'),
    ('sim-driver', ['no_such_parameter:=1'], 'no_such_parameter'),
    ('sim-driver', ['current_limit:=[5.0, -5.0, 5.0]'], 'current_limit'),
    ('sim-driver', ['torque_constant:=[0.06, 0.06]'], 'torque_constant'),
    ('sim-driver', ['physics_dt:=0.0003'], 'physics_dt'),
    ('sim-driver', ['sched_priority:=150'], 'sched_priority'),
    ('sim-driver', ['gc_freeze:=3'], 'gc_freeze'),
    ('sim-driver', ['timer_slack_ns:=-1'], 'timer_slack_ns'),
    ('sim-driver', ['cpu_affinity:=4096'], 'cpu_affinity'),       # no such CPU
    ('controller', ['controller_type:=mpc'], 'controller_type'),
    ('controller', ['state_timeout:=0.0'], 'state_timeout'),
    ('controller', ['period:=-0.001'], 'period'),
    ('controller', ['state_timeout:=abc'], 'state_timeout'),
    ('controller', ['gains.K:=[0.4, 0.4]'], 'gains.K'),
    ('controller', ['sched_priority:=-3'], 'sched_priority'),
    ('controller', ['gc_freeze:=maybe'], 'gc_freeze'),
    ('controller', ['timer_slack_ns:=0.5'], 'timer_slack_ns'),
    ('controller', ['cpu_affinity:=-2'], 'cpu_affinity'),
    ('recorder', ['scheduling:=fifo'], 'scheduling'),
    ('recorder', ['intake:=poll'], 'intake'),
    ('recorder', ['tap_period:=0.0'], 'tap_period'),
    ('recorder', ['tap_period:=2.0'], 'tap_period'),                # its history could fill
    ('recorder', ["metadata_json:='not json'"], 'metadata_json'),
    ('recorder', ['metadata_json:={broken'], 'metadata_json'),      # not even YAML: rcl refuses
    ('controller', ['gains.K:=[0.4'], 'gains.K'),                   # idem, in another node
    ('recorder', ['compression:=bogus'], 'compression'),
    ('recorder', ['urdf:=/nonexistent/arm.urdf'], 'urdf'),
    ('viz', ['rate:=0.0'], 'rate'),
    ('viz', ['port:=abc'], 'port'),
    ('viz', ['urdf:=/nonexistent/arm.urdf'], 'urdf'),
    ('recorder', ['seed:=abc'], 'seed'),                            # wrong type for rclpy
    # composed builds both nodes itself: the same checks must hold there
    ('composed --controller-args', ['state_timeout:=abc'], 'state_timeout'),
    ('composed --controller-args', ['x:={broken'], 'x:={broken'),
    ('composed --controller-args', ['controller_type:=mpc'], 'controller_type'),
    ('composed --driver-args', ['mode:=fast'], 'mode'),
    ('composed --driver-args', ['duration:=abc'], 'duration'),
    ('composed --driver-args', ['lockstep_busy_wait:=0.001'], 'lockstep_busy_wait'),
    ('replay', ['x:={broken'], 'x:={broken'),
]
# printed by pybullet's C code on import, before any of ours: not part of the error
PYBULLET_BANNER = 'pybullet build time'


def check_bad_input_exit(what: str, rc: int, err: str, named: str) -> str | None:
    """The contract for bad input: exit code 2, exactly one line on stderr naming the
    problem, no traceback. Returns why ``what`` breaks it, or None."""
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(PYBULLET_BANNER)]
    if rc != 2 or len(lines) != 1 or named not in lines[0] or 'Traceback' in err:
        return (f'{what}: rc={rc} (must be 2), stderr must be one line naming "{named}" '
                f'without a traceback, got {len(lines)} lines:\n{err}')
    return None


def test_invalid_parameters_fail_start_up_naming_the_parameter(tmp_path: Path,
                                                               ros_env: dict[str, str]) -> None:
    procs = []
    for i, (node, params, _) in enumerate(BAD_PARAMETERS):
        args = [*node.split(), '--ros-args']
        for p in params:
            args += ['-p', p]
        if node == 'recorder':
            args = [node, '--output', str(tmp_path / f'bag{i}'), *args[1:]]
        if node == 'replay':
            args = [node, str(_good_bag(tmp_path / f'bag{i}')), *args[1:]]
        procs.append(subprocess.Popen(tsmc_cmd(*args), env=ros_env, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True))
    failures = []
    for (node, params, named), p in zip(BAD_PARAMETERS, procs):
        try:
            out, err = p.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            p.kill()
            out, err = p.communicate()
            failures.append(f'{node} {params}: still running (no start-up failure)\n{out}{err}')
            continue
        why = check_bad_input_exit(f'{node} {params}', p.returncode, err, named)
        if why:
            failures.append(why)
    assert not failures, '\n\n'.join(failures)
    # a bag directory is not left behind by a recorder that refused to start
    assert not any((tmp_path / f'bag{i}').exists()
                   for i, (node, _, _) in enumerate(BAD_PARAMETERS) if node == 'recorder')


# ------------------------------------------------------------------ files

def _good_bag(path: Path, n: int = 50) -> Path:
    w = bag.BagWriter(path)
    for t in (topics.JOINT_STATES, topics.CURRENT_CMD, topics.TRACKING):
        w.add_topic(t, 'sensor_msgs/msg/JointState', [bag.QosProfile()])
    for k in range(n):
        s = k * MS
        w.write(topics.JOINT_STATES, bag.encode_joint_state(s, J, [0.0] * 3), s)
        w.write(topics.CURRENT_CMD, bag.encode_joint_state(s, J, [], [], [1.0] * 3), s)
        w.write(topics.TRACKING, bag.encode_joint_state(s, J, [0.01] * 3, [0.0] * 3,
                                                        [0.0] * 3), s)
    w.set_custom({'controller_type': 'pd'})
    w.close()
    return path


def _only_chunk(f: Path) -> Any:
    """The chunk index of a small bag's only chunk."""
    from mcap.reader import make_reader
    with open(f, 'rb') as fh:
        (ci,) = make_reader(fh).get_summary().chunk_indexes
    return ci


def _bad_files(tmp: Path) -> dict[str, tuple[Path, str]]:
    """name -> (path, text the error must contain)."""
    good = _good_bag(tmp / 'good')
    # a killed recorder's bag cut inside its first chunk: not one message to recover
    trunc = _good_bag(tmp / 'trunc')
    f = trunc / 'trunc_0.mcap'
    ci = _only_chunk(f)
    f.write_bytes(f.read_bytes()[:ci.chunk_start_offset + ci.chunk_length // 2])
    (trunc / 'metadata.yaml').unlink()
    foreign = tmp / 'foreign'
    w = bag.BagWriter(foreign)
    w.add_topic('/chatter', 'std_msgs/msg/String', [bag.QosProfile()])
    for k in range(5):
        w.write('/chatter', b'\x00\x01\x00\x00\x06\x00\x00\x00hello\x00', k * MS)
    w.close()
    nometa = tmp / 'nometa'
    nometa.mkdir()
    (nometa / 'notes.txt').write_text('no metadata.yaml, no mcap')
    badmeta = tmp / 'badmeta'
    badmeta.mkdir()
    (badmeta / 'metadata.yaml').write_text('rosbag2_bagfile_information: [1, 2\n')
    # a killed recorder whose first bytes never left its write buffer: one 0-byte file
    empty = tmp / 'empty'
    empty.mkdir()
    (empty / 'empty_0.mcap').write_bytes(b'')
    notmcap = tmp / 'notmcap.mcap'
    notmcap.write_bytes(b'PK\x03\x04 a zip file, not an MCAP file at all' * 4)
    # a closed bag whose only chunk was damaged after it was written
    corrupt = _good_bag(tmp / 'corrupt')
    f = corrupt / 'corrupt_0.mcap'
    ci = _only_chunk(f)
    data = bytearray(f.read_bytes())
    mid = ci.chunk_start_offset + ci.chunk_length // 2
    data[mid:mid + 64] = bytes(64)
    f.write_bytes(bytes(data))
    assert good.exists()
    return {
        'truncated bag': (trunc, 'truncated'),
        'bag of another package': (foreign, 'another package'),
        'directory without metadata.yaml': (nometa, 'not a bag'),
        'broken metadata.yaml': (badmeta, 'metadata'),
        'missing path': (tmp / 'nowhere', 'no bag at'),
        'empty (0-byte) bag file': (empty, 'empty (0 bytes)'),
        'not an MCAP file (bad magic)': (notmcap, 'not an MCAP file'),
        'corrupt chunk': (corrupt, 'is corrupt'),
    }


def _names_file(name: str, err: str, path: Path) -> None:
    """The one error line names the file at fault (the .mcap file, or the path given)."""
    files = [str(path), *(str(p) for p in (path.glob('*') if path.is_dir() else []))]
    assert any(f in err for f in files), (name, err)


def test_broken_files_give_clear_errors_in_metrics(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    from tsmc_ros.tools.metrics_cli import main
    files = _bad_files(tmp_path)
    for name, (path, text) in files.items():
        rc = main([str(path), '--out', str(tmp_path / 'out'), '--no-figures', '--quiet'])
        err = capsys.readouterr().err
        assert check_bad_input_exit(name, rc, err, text) is None
        assert err.startswith('tsmc metrics: error:'), (name, err)
        _names_file(name, err, path)
        out = tmp_path / 'out'
        assert not (out.exists() and any(out.iterdir())), name    # nothing half-written
    # the tool still works on a good bag after all that
    assert main([str(tmp_path / 'good'), '--out', str(tmp_path / 'out'), '--no-figures',
                 '--quiet']) == 0


def test_broken_files_give_clear_errors_in_replay(tmp_path: Path,
                                                  ros_env: dict[str, str]) -> None:
    files = _bad_files(tmp_path)
    del files['bag of another package']      # replaying another package's bag is legitimate
    procs = {name: subprocess.Popen(tsmc_cmd('replay', str(path)), env=ros_env,
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for name, (path, _) in files.items()}
    for name, p in procs.items():
        out, err = p.communicate(timeout=60)
        assert check_bad_input_exit(name, p.returncode, err, files[name][1]) is None
        assert err.startswith('tsmc replay: error:'), (name, err)
        _names_file(name, err, files[name][0])
        assert 'ready' not in out, (name, out)          # refused before publishing anything


def test_broken_files_give_clear_errors_in_recover(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """``tsmc recover`` refuses what it cannot read in one line and writes nothing; it also
    refuses to overwrite, and leaves a complete bag alone."""
    from tsmc_ros.tools.recover import main
    files = _bad_files(tmp_path)
    del files['bag of another package']      # any ROS 2 bag can be recovered: it is complete
    before = sorted(p.name for p in tmp_path.iterdir())
    for name, (path, text) in files.items():
        rc = main([str(path)])
        err = capsys.readouterr().err
        assert check_bad_input_exit(name, rc, err, text) is None
        assert err.startswith('tsmc recover: error:'), (name, err)
        _names_file(name, err, path)
    assert sorted(p.name for p in tmp_path.iterdir()) == before      # nothing written
    # a killed recorder's bag, recovered once; a second time it refuses to overwrite
    killed = _good_bag(tmp_path / 'killed', n=3000)
    (killed / 'metadata.yaml').unlink()
    f = killed / 'killed_0.mcap'
    f.write_bytes(f.read_bytes()[:f.stat().st_size * 2 // 3])
    assert main([str(killed)]) == 0
    assert 'was not closed' in capsys.readouterr().out
    rc = main([str(killed)])
    err = capsys.readouterr().err
    assert check_bad_input_exit('existing output', rc, err, 'exists') is None
    assert main([str(tmp_path / 'good')]) == 0
    assert 'is complete' in capsys.readouterr().out
    assert not (tmp_path / 'good_recovered').exists()
