"""No silent loss: a recorder running before a lockstep run gets all of it, from sample
0 to the last, and says so; when messages are lost it names the topics and counts them.

Real processes over loopback DDS; the bags are read back with the ``mcap`` reader and the stamps
decoded here with ``struct`` (not with the package's reader). The pure loss ledger and the
/diagnostics encoder are checked without ROS first.
"""
from __future__ import annotations

import ast
import json
import os
import signal
import struct
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from conftest import Lines, _next_domain, tsmc_cmd
from tsmc_ros.tools.procs import wait_progressing
from tsmc_ros import topics
from tsmc_ros.io.loss import LossLedger, summary_text

MS = 1_000_000
RUNS = 5                                 # runs back to back into one bag (restarts included)
DURATION = 2.0
SAMPLES = int(DURATION * 1000) + 1          # samples 0 .. 2000 inclusive
ONE_KHZ = (topics.JOINT_STATES, topics.CLOCK, topics.GROUND_TRUTH, topics.CURRENT_CMD,
           topics.REFERENCE, topics.TRACKING, topics.CONTROL_TERMS, topics.NETWORK)
DRIVER_TOPICS = (topics.JOINT_STATES, topics.CLOCK, topics.GROUND_TRUTH)
CONTROLLER_TOPICS = (topics.CURRENT_CMD, topics.REFERENCE, topics.TRACKING,
                     topics.CONTROL_TERMS, topics.NETWORK)


# ------------------------------------------------------------------ pure: the ledger

def test_ledger_sequence_holes_head_tail_and_restarts() -> None:
    led = LossLedger()
    # writer A (appeared after the recorder was ready): 3..10 received except 6 and 7
    for seq in (3, 4, 5, 8, 9, 10):
        s = led.message('/x', seq)
        if s is not None:
            s.publisher, s.late_join = 'a', False
    led.announce('a', {'/x': 12})             # it says it wrote 12: 11 and 12 never arrived
    # a restarted writer (numbers from 1 again) from a node already there when recording began
    s = led.message('/x', 5)
    assert s is not None
    s.publisher, s.late_join = 'b', True
    for seq in (6, 7):
        assert led.message('/x', seq) is None
    r = led.report(['/x', '/y'])['/x']
    # head 3 - 1 = 2 (1, 2), holes 2 (6, 7), tail 12 - 10 = 2; writer b: 4 before the recording
    assert (r['head'], r['holes'], r['tail'], r['before_start']) == (2, 2, 2, 4)
    assert r['lost'] == 6 and r['streams'] == 2 and r['publishers'] == ['a', 'b']
    assert led.report(['/y'])['/y']['lost'] == 0
    assert summary_text(led.report()) == '/x 6 (holes 2, head 2, tail 2)'


def test_ledger_batches_account_as_one_message_at_a_time() -> None:
    """messages()/stamps() (the recorder's batch path) against message()/stamp(): the same
    report for random batches with holes, duplicates, restarts and off-grid stamps."""
    rng = np.random.default_rng(7)
    for trial in range(200):
        seqs = list(np.cumsum(rng.choice([1, 1, 1, 2, 5], size=60)))
        for _ in range(int(rng.integers(0, 3))):          # restarts, repeats
            i = int(rng.integers(0, len(seqs)))
            seqs[i] = int(rng.integers(1, 40))
        stamps = [int(k) * 10**6 + (0 if rng.random() > 0.05 else 3)
                  for k in np.cumsum(rng.choice([1, 1, 2], size=60))]
        for _ in range(int(rng.integers(0, 3))):          # stamps restart (a new run), repeat
            i = int(rng.integers(0, len(stamps)))
            stamps[i] = int(rng.integers(0, 40)) * 10**6
        one, many = LossLedger(), LossLedger()
        for q, st in zip(seqs, stamps):
            one.message(topics.JOINT_STATES, int(q))
            one.stamp(topics.JOINT_STATES, st)
        cuts = sorted(set(int(c) for c in rng.integers(0, 60, size=6))) + [60]
        lo = 0
        for hi in cuts:
            many.messages(topics.JOINT_STATES, [int(q) for q in seqs[lo:hi]])
            many.stamps(topics.JOINT_STATES, stamps[lo:hi])
            lo = hi
        assert many.report() == one.report(), (trial, seqs, stamps)
        assert vars(many._stamps[topics.JOINT_STATES]) == vars(one._stamps[topics.JOINT_STATES])
        assert many.missing_by_stamps() == one.missing_by_stamps(), trial
        assert [vars(s) for s in many.streams[(topics.JOINT_STATES, '')]] == \
            [vars(s) for s in one.streams[(topics.JOINT_STATES, '')]], trial


def test_ledger_announced_topic_never_received_and_ambiguous_topic() -> None:
    led = LossLedger()
    led.announce('sim_driver', {'/clock': 40})
    for seq in (1, 5, 2, 9):                  # two writers interleaved: not checkable
        led.message('/z', seq)
    led.ambiguous('/z')
    rep = led.report(['/clock', '/z'])
    assert rep['/clock']['lost'] == 40 and rep['/clock']['never_received_of_announced'] == 40
    assert rep['/z']['lost'] == 0 and rep['/z']['sequence_checked'] is False
    led.middleware_lost('/z', 3)               # the middleware's own count still shows
    assert led.report()['/z']['lost'] == 3


def test_ledger_stamp_evidence_follows_the_sample_protocol() -> None:
    led = LossLedger(period_ns=MS)

    def got(topic: str, ks: range | list[int]) -> None:
        for k in ks:
            led.stamp(topic, k * MS)
    # run 1: the driver's samples 0..99 reach the recorder only up to 59; the controller answered
    # all 100 (so /joint_states 60..99 were published), its state topics up to 99
    got(topics.JOINT_STATES, range(60))
    got(topics.CLOCK, range(60))
    got(topics.GROUND_TRUTH, range(60))
    got(topics.CURRENT_CMD, range(100))
    for t in CONTROLLER_TOPICS[1:]:
        got(t, range(100))
    # run 2 (stamps restart): complete but /tsmc_controller/network lost 10..19; the state
    # topics of the last answered sample (49) are not proved, so missing 49 is no loss
    got(topics.JOINT_STATES, range(50))
    got(topics.CLOCK, range(50))
    got(topics.GROUND_TRUTH, range(49))        # the last sample's ground truth: not proved
    got(topics.CURRENT_CMD, range(50))
    for t in CONTROLLER_TOPICS[1:-1]:
        got(t, range(50))
    got(topics.NETWORK, [k for k in range(49) if not 10 <= k < 20])
    miss = led.missing_by_stamps()
    # run 1: /joint_states 60..99 = 40; /clock, ground truth: proved up to 98 -> 60..98 = 39
    assert miss[topics.JOINT_STATES] == 40
    assert miss[topics.CLOCK] == 39 and miss[topics.GROUND_TRUTH] == 39
    assert miss[topics.NETWORK] == 10          # run 2's hole; 49 not proved
    assert miss[topics.CURRENT_CMD] == 0 and miss[topics.REFERENCE] == 0
    # a realtime driver's skipped samples (nothing of sample k anywhere) are no loss
    led2 = LossLedger(period_ns=MS)
    for t in ONE_KHZ:
        for k in range(30):
            if k != 17:
                led2.stamp(t, k * MS)
    assert not any(led2.missing_by_stamps().values())


def test_diagnostic_array_encoder_matches_rclpy() -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.serialization import deserialize_message, serialize_message

    from tsmc_ros.io.cdr import encode_diagnostic_array
    st = [(1, 'sim_driver: loop', 'finished: running', 'tsmc_arm_sim',
           [('published /joint_states', '2001'), ('final', 'True'), ('é', '')]),
          (0, 'x', '', '', [])]
    msg = DiagnosticArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 2, 5
    msg.status = [DiagnosticStatus(level=bytes([lv]), name=n, message=m, hardware_id=h,
                                   values=[KeyValue(key=k, value=v) for k, v in kv])
                  for lv, n, m, h, kv in st]
    raw = encode_diagnostic_array(2 * 10**9 + 5, st)
    # rclpy leaves its alignment padding uninitialised: compare what the bytes decode to, with
    # rclpy and with rosbags, and the length
    assert deserialize_message(raw, DiagnosticArray) == msg
    assert len(raw) == len(serialize_message(msg))
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    m = ts.deserialize_cdr(raw, 'diagnostic_msgs/msg/DiagnosticArray')
    assert [(s.level, s.name, [(v.key, v.value) for v in s.values]) for s in m.status] == \
        [(lv, n, list(kv)) for lv, n, _, _, kv in st]


# ------------------------------------------------------------------ real processes

class Proc:
    """A ``tsmc`` subprocess; its output lines collected by a thread."""

    def __init__(self, env: dict[str, str], *args: str) -> None:
        self.p = subprocess.Popen(tsmc_cmd(*args), env=env, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True)
        self.out = Lines(self.p)
        self.wait_for = self.out.wait_for
        self.text = self.out.text

    def stop(self, sig: int = signal.SIGINT, timeout: float = 20.0) -> int:
        """Signal and reap it; killed (and the test failed) only after ``timeout`` s without
        progress (output or CPU work), never while it is still closing a bag."""
        if self.p.poll() is None:
            self.p.send_signal(sig)
        rc = wait_progressing(self.p.poll, self.p.pid, timeout, lambda: len(self.out.all))
        if rc is None:
            self.p.kill()
            self.p.wait(5)
            raise AssertionError(f'no progress for {timeout} s after signal {sig}:\n'
                                 f'{self.text()}')
        return rc

    def finish(self) -> None:
        """Make sure it is gone (test teardown)."""
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(5)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(_next_domain()),
               PYTHONUNBUFFERED='1')
    env.pop('ROS_STATIC_PEERS', None)
    return env


def _published(driver_output: str) -> dict[str, int]:
    """What the driver says it published: its last log line's final diagnostics."""
    line = [ln for ln in driver_output.splitlines() if 'final diagnostics {' in ln][-1]
    d = ast.literal_eval(line.split('final diagnostics ', 1)[1])
    return {t: int(d[f'published {t}']) for t in DRIVER_TOPICS}


def _bag(path: Path) -> dict[str, list[int]]:
    """topic -> header stamps (ns) in log order, read with the mcap reader and struct."""
    out: dict[str, list[int]] = {}
    files = sorted(path.glob('*.mcap'))
    assert files, list(path.iterdir())
    for f in files:
        with open(f, 'rb') as fh:
            for _, channel, message in make_reader(fh).iter_messages(topics=list(ONE_KHZ),
                                                                     log_time_order=False):
                sec, nsec = struct.unpack_from('<iI', message.data, 4)
                out.setdefault(channel.topic, []).append(sec * 10**9 + nsec)
    return out


def _runs(stamps: list[int]) -> list[list[int]]:
    """Split a topic's stamps into runs (a run starts where the stamps go back)."""
    runs: list[list[int]] = []
    for s in stamps:
        if not runs or s < runs[-1][-1]:
            runs.append([])
        runs[-1].append(s)
    return runs


def _meta(path: Path) -> dict[str, Any]:
    return yaml.safe_load((path / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['custom_data']


def _check_complete(bag: Path, published: list[dict[str, int]], closed: str) -> list[int]:
    """Every run in the bag holds every sample 0..2000 of every 1 kHz topic, and the driver's
    topics exactly as many messages as it says it published; the recorder reports no loss."""
    stamps = _bag(bag)
    per_run = []
    for t in ONE_KHZ:
        runs = _runs(stamps.get(t, []))
        assert len(runs) == RUNS, (t, [len(r) for r in runs])
        for i, r in enumerate(runs):
            assert sorted(set(r)) == [k * MS for k in range(SAMPLES)], (t, i, len(set(r)))
            if t in DRIVER_TOPICS:
                assert len(r) == published[i][t], (t, i, len(r), published[i][t])
        per_run.append(len(runs[0]))
    assert ' 0 drops' in closed and 'LOST' not in closed, closed
    drops = json.loads(_meta(bag)['drops'])
    assert drops['total'] == 0 and drops['lost_topics'] == {}, drops
    loss = json.loads(_meta(bag)['loss'])
    for t in DRIVER_TOPICS:
        assert loss[t]['lost'] == 0 and loss[t]['sequence_checked'], (t, loss[t])
    return [len(_runs(stamps[t])[i]) for i in range(RUNS) for t in (topics.JOINT_STATES,)]


@pytest.fixture(scope='module')
def composed_bag(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, list[dict[str, int]], str]]:
    """A recorder started first, then five ``tsmc composed`` 2 s lockstep runs back to back; the
    recorder is stopped (SIGINT) as soon as the last one has exited."""
    env = _env()
    bag = tmp_path_factory.mktemp('composed') / 'bag'
    rec = Proc(env, 'recorder', '--output', str(bag))
    published = []
    try:
        rec.wait_for('tsmc_recorder: ready', 60)
        for _ in range(RUNS):
            r = subprocess.run(tsmc_cmd('composed', '--driver-args', '--ros-args', '-p',
                                        f'duration:={DURATION}'),
                               env=env, capture_output=True, text=True, timeout=120)
            assert r.returncode == 0, r.stdout + r.stderr
            published.append(_published(r.stdout + r.stderr))
        assert rec.stop() == 0, rec.text()
        closed = rec.wait_for('tsmc_recorder: closed', 10)
    finally:
        rec.finish()
    yield bag, published, closed


def test_five_composed_runs_each_recorded_whole(composed_bag: tuple[Path, list[dict[str, int]],
                                                                   str]) -> None:
    bag, published, closed = composed_bag
    counts = _check_complete(bag, published, closed)
    print(f'FIGURE composed_runs_joint_states_per_bag_run = {counts}; recorder: {closed.strip()}')


def test_five_driver_runs_beside_one_controller_each_recorded_whole(tmp_path: Path) -> None:
    """Separate processes: recorder, then one controller, then five sim-driver runs (each a new
    run for the controller: stamps go back after a stale period)."""
    env = _env()
    bag = tmp_path / 'bag'
    rec = Proc(env, 'recorder', '--output', str(bag))
    ctrl = None
    published = []
    try:
        rec.wait_for('tsmc_recorder: ready', 60)
        ctrl = Proc(env, 'controller')
        ctrl.wait_for('active: answering', 60)
        for _ in range(RUNS):
            r = subprocess.run(tsmc_cmd('sim-driver', '--ros-args', '-p',
                                        f'duration:={DURATION}'),
                               env=env, capture_output=True, text=True, timeout=120)
            assert r.returncode == 0, r.stdout + r.stderr
            published.append(_published(r.stdout + r.stderr))
        assert ctrl.stop() == 0, ctrl.text()
        assert rec.stop() == 0, rec.text()
        closed = rec.wait_for('tsmc_recorder: closed', 10)
    finally:
        rec.finish()
        if ctrl is not None:
            ctrl.finish()
    assert ctrl.text().count('driver restarted, new run') == RUNS - 1, ctrl.text()
    counts = _check_complete(bag, published, closed)
    print(f'FIGURE separate_runs_joint_states_per_bag_run = {counts}; recorder: {closed.strip()}')


def test_sigkilled_driver_loss_is_reported_on_its_topics(tmp_path: Path) -> None:
    """The recorder is frozen (SIGSTOP) while the driver runs on, then the driver is killed
    (SIGKILL): what it published meanwhile never reaches the recorder. A witness in this process
    takes /joint_states too. The recorder must report the loss on the driver's topics, as many
    as the witness saw and the bag lacks, and none on the controller's (which lives on)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    env = _env()
    bag = tmp_path / 'bag'
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('witness', context=ctx)
    seen: set[int] = set()
    node.create_subscription(JointState, topics.JOINT_STATES,
                             lambda raw: seen.add(struct.unpack_from('<iI', raw, 4)[0] * 10**9
                                                  + struct.unpack_from('<iI', raw, 4)[1]),
                             QoSProfile(depth=topics.DEPTH_1KHZ,
                                        reliability=ReliabilityPolicy.RELIABLE), raw=True)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin_until(cond: Any, timeout: float) -> None:
        end = time.monotonic() + timeout
        while not cond() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        assert cond(), f'timed out after {timeout} s ({len(seen)} samples seen)'

    rec = Proc(env, 'recorder', '--output', str(bag))
    ctrl = drv = None
    try:
        rec.wait_for('tsmc_recorder: ready', 60)
        ctrl = Proc(env, 'controller')
        ctrl.wait_for('active: answering', 60)
        drv = Proc(env, 'sim-driver', '--ros-args', '-p', 'duration:=60.0')
        spin_until(lambda: len(seen) >= 300, 60)
        rec.p.send_signal(signal.SIGSTOP)
        n0 = len(seen)
        spin_until(lambda: len(seen) >= n0 + 300, 30)
        drv.p.kill()
        drv.p.wait(10)
        time.sleep(0.3)                         # the controller answers what it still has
        rec.p.send_signal(signal.SIGCONT)
        time.sleep(1.5)                         # the recorder takes its backlog
        assert ctrl.stop() == 0
        assert rec.stop() == 0, rec.text()
        closed = rec.wait_for('tsmc_recorder: closed', 10)
    finally:
        if rec.p.poll() is None:
            rec.p.send_signal(signal.SIGCONT)
        for p in (rec, ctrl, drv):
            if p is not None:
                p.finish()
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    stamps = _bag(bag)
    # Bounds from observations independent of the recorder. The driver publishes a sample's
    # /joint_states, then /clock, then /ground_truth, and the next sample only after the answer
    # to this one. So /joint_states up to ``top`` (the last sample the witness saw or the
    # controller answered) was certainly published, the other two topics up to ``top`` - 1
    # (the kill may fall between a sample's topics); at most every topic up to ``top`` + 1 was.
    # The recorder proves publication from the controller's answers alone (loss.py): it may
    # not know of the one sample past the last answer that the witness saw (``blind``).
    answered = max(stamps[topics.CURRENT_CMD]) // MS
    top = max(max(seen) // MS, answered)
    blind = top - answered                       # 0 or 1: lockstep, one sample in flight
    certain = {t: top if t == topics.JOINT_STATES else top - 1 for t in DRIVER_TOPICS}
    lower = {t: certain[t] + 1 - len({s for s in stamps.get(t, []) if s // MS <= certain[t]})
             for t in DRIVER_TOPICS}
    upper = {t: top + 2 - len(set(stamps.get(t, []))) for t in DRIVER_TOPICS}
    loss = json.loads(_meta(bag)['loss'])
    lost_topics = json.loads(_meta(bag)['drops'])['lost_topics']
    print(f'FIGURE sigkill_lost_bounds = {lower} .. {upper}; reported = '
          f'{ {t: loss[t]["lost"] for t in ONE_KHZ} }; {closed.strip()}')
    assert lower[topics.JOINT_STATES] > 0
    assert 'LOST' in closed and ' 0 drops' not in closed
    for t in DRIVER_TOPICS:
        assert lower[t] - blind <= loss[t]['lost'] <= upper[t], (t, lower[t], upper[t], loss[t])
        assert t in closed and lost_topics[t] == loss[t]['lost']
    for t in CONTROLLER_TOPICS:
        assert loss[t]['lost'] == 0 and t not in lost_topics, (t, loss[t])


def test_inprocess_bag_has_the_ros_bags_topics_types_and_fields(
        composed_bag: tuple[Path, list[dict[str, int]], str], tmp_path: Path) -> None:
    """The in-process backend's bag against the first composed run, field by field."""
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    from tsmc_ros.tools import inprocess
    ros_bag, _, _ = composed_bag
    ip_bag = inprocess.write_bag(tmp_path / 'ip', inprocess.run('tsmc', DURATION), {})
    with AnyReader([ros_bag]) as a, AnyReader([ip_bag]) as b:
        ros_types = {c.topic: c.msgtype for c in a.connections}
        ip_types = {c.topic: c.msgtype for c in b.connections}
    assert ros_types == ip_types                  # same topics, same types
    assert set(topics.PACKAGE_TOPICS) <= set(ip_types)

    def first_run(path: Path) -> dict[str, dict[int, Any]]:
        """topic -> stamp -> decoded message of the first run (mcap_ros2 decoder)."""
        out: dict[str, dict[int, Any]] = {}
        done: set[str] = set()
        f = sorted(path.glob('*.mcap'))[0]
        with open(f, 'rb') as fh:
            for _, ch, _, m in make_reader(fh, decoder_factories=[DecoderFactory()]) \
                    .iter_decoded_messages(topics=list(ONE_KHZ), log_time_order=False):
                if ch.topic in done:
                    continue
                st = m.clock if ch.topic == topics.CLOCK else m.header.stamp
                s = st.sec * 10**9 + st.nanosec
                d = out.setdefault(ch.topic, {})
                if d and s < max(d):
                    done.add(ch.topic)
                    continue
                d.setdefault(s, m)
        return out
    ros, ip = first_run(ros_bag), first_run(ip_bag)
    assert set(ros) == set(ip)
    for t in ip:
        assert sorted(ros[t]) == sorted(ip[t]) == [k * MS for k in range(SAMPLES)], t
        for s, m in ip[t].items():
            r = ros[t][s]
            if t == topics.CLOCK:
                continue                          # the stamp is the whole message
            assert list(r.name) == list(m.name) and r.header.frame_id == m.header.frame_id, t
            for fld in ('position', 'velocity', 'effort'):
                assert np.array_equal(np.asarray(getattr(r, fld)), np.asarray(getattr(m, fld))), \
                    (t, s, fld)
    # the network's velocity is sum_j phi_j, as the node publishes it (not empty)
    assert all(len(m.velocity) == 3 and m.velocity[0] > 0 for m in ip[topics.NETWORK].values())
    # /diagnostics: each in-process status carries a subset of the keys of the node's last
    # status in the ROS run (the wall-clock loop statistics are what it lacks), and the same
    # end-of-run announcement
    from rclpy.serialization import deserialize_message
    from diagnostic_msgs.msg import DiagnosticArray

    def last_status(path: Path) -> dict[str, dict[str, str]]:
        out: dict[str, dict[str, str]] = {}
        with open(sorted(path.glob('*.mcap'))[0], 'rb') as fh:
            for _, ch, m in make_reader(fh).iter_messages(topics=[topics.DIAGNOSTICS]):
                for st in deserialize_message(m.data, DiagnosticArray).status:
                    kv = {x.key: x.value for x in st.values}
                    if kv.get('final') == 'True' and st.name not in out:
                        out[st.name] = kv
        return out
    rs, ps = last_status(ros_bag), last_status(ip_bag)
    assert set(ps) == {'sim_driver: loop', 'tsmc_controller: control loop'} <= set(rs)
    for name, kv in ps.items():
        assert set(kv) - {'mode'} <= set(rs[name]), (name, set(kv) - set(rs[name]))
        for k in kv:
            if k.startswith('published '):
                assert int(kv[k]) == SAMPLES <= int(rs[name][k]), (name, k)
