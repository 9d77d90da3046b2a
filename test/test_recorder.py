"""Recorder over real rclpy: a subprocess recorder, messages published from this process, the bag
read back with rosbags (directory and file) and mcap_ros2; SIGINT and SIGTERM close it cleanly."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from conftest import Lines, start, tsmc_cmd
from sim_driver.kinematics import SHIPPED_URDF
from tf_check import check_bag
from tsmc_ros.io import bag
from tsmc_ros import topics

J = list(topics.JOINT_NAMES)
READY = 'tsmc_recorder: ready, recording'


class Publisher:
    """A node of this test publishing JointState samples at 1 kHz (absolute deadlines) and
    watching the recorder's /diagnostics."""

    def __init__(self, ctx: Any) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import JointState

        self.node = rclpy.create_node('synthetic_pub', context=ctx)
        self.node.declare_parameter('gain', 0.25)
        self.node.declare_parameter('label', 'abc')
        q = QoSProfile(depth=topics.DEPTH_1KHZ)
        self.pubs = [self.node.create_publisher(JointState, t, q)
                     for t in (topics.JOINT_STATES, topics.CURRENT_CMD)]
        self.counts: dict[str, int] = {}
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._diag, 10)
        self.ex = EventsExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.msg = JointState(name=J)

    def _diag(self, m: Any) -> None:
        for s in m.status:
            if s.name.startswith('tsmc_recorder'):
                self.counts = {kv.key: int(kv.value) for kv in s.values
                               if kv.key.startswith('count ')}

    def spin(self, seconds: float, until: Any = None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            self.ex.spin_once(timeout_sec=0.02)

    def wait_matched(self) -> None:
        self.spin(10.0, lambda: all(p.get_subscription_count() for p in self.pubs))
        assert all(p.get_subscription_count() for p in self.pubs)

    def publish(self, k0: int, n: int, stop: Any = None) -> int:
        t0 = time.monotonic()
        for i in range(n):
            if stop is not None and stop(i):
                return i
            dl = t0 + i * 1e-3
            while (now := time.monotonic()) < dl:
                self.ex.spin_once(timeout_sec=dl - now)
            k = k0 + i
            self.msg.header.stamp.sec, self.msg.header.stamp.nanosec = divmod(k * 10**6, 10**9)
            self.msg.position = [k * 1e-3, 0.5, -0.5]
            self.msg.effort = [float(k), 1.0, 2.0]
            for p in self.pubs:
                p.publish(self.msg)
        return n

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


@contextmanager
def recording(out: Path, ros_env: dict[str, str], ros_context: Any,
              *extra: str) -> Iterator[tuple[subprocess.Popen[str], Lines, Publisher]]:
    """A recorder process writing ``out`` and this test's publisher, matched to each other;
    whatever happens, the recorder does not outlive the test."""
    rec = start(tsmc_cmd('recorder', '--output', str(out), '--ros-args', '-p',
                         'controller_type:=tsmc', '-p', 'seed:=7', '-p', 'param_delay:=0.2',
                         '-p', 'metadata_json:=\'{"experiment": "unit"}\'', *extra), ros_env)
    lines = Lines(rec)
    pub = Publisher(ros_context)
    try:
        lines.wait_for(READY, 30)
        pub.wait_matched()
        yield rec, lines, pub
        # keep spinning: the recorder reads our parameters at shutdown
        pub.spin(20.0, lambda: rec.poll() is not None)
        assert rec.wait(10) == 0
    finally:
        if rec.poll() is None:
            rec.kill()
        pub.close()


def _read_back(b: Path) -> list[Any]:
    for target in (b, bag.bag_files(b)[0]):
        with AnyReader([target]) as r:
            conns = [c for c in r.connections if c.topic == topics.JOINT_STATES]
            msgs = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(conns)]
        if target == b:
            first = msgs
        else:
            assert [m.header.stamp.nanosec for m in msgs] == \
                [m.header.stamp.nanosec for m in first]
    with open(bag.bag_files(b)[0], 'rb') as f:
        dec = [m for _, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()])
               .iter_decoded_messages(topics=[topics.JOINT_STATES])]
    assert [list(m.position) for m in dec] == [list(m.position) for m in first]
    return first


def test_round_trip_and_sigint(tmp_path: Path, ros_env: dict[str, str], ros_context: Any) -> None:
    out = tmp_path / 'run'
    # a long tap_period: each take holds hundreds of messages of every topic
    with recording(out, ros_env, ros_context, '-p', 'scheduling:=idle',
                   '-p', 'tap_period:=0.25') as (rec, lines, pub):
        n = pub.publish(0, 1500)
        pub.spin(15.0, lambda: pub.counts.get(f'count {topics.CURRENT_CMD}') == n and
                 pub.counts.get(f'count {topics.JOINT_STATES}') == n)
        assert pub.counts.get(f'count {topics.JOINT_STATES}') == n
        # scheduling:=idle (what a realtime run gives it) put every thread in SCHED_IDLE
        tids = [int(t) for t in os.listdir(f'/proc/{rec.pid}/task')]
        assert len(tids) > 1 and {os.sched_getscheduler(t) for t in tids} == {os.SCHED_IDLE}
        rec.send_signal(signal.SIGINT)
    lines.wait_for('tsmc_recorder: closed', 5)
    msgs = _read_back(out)
    assert len(msgs) == n
    for k, m in enumerate(msgs):
        assert (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) == k * 10**6
        assert list(m.position) == [k * 1e-3, 0.5, -0.5] and list(m.effort) == [k, 1.0, 2.0]
    info = bag.read_info(out)
    assert info.counts[topics.CURRENT_CMD] == n
    # unpublished topics too, and the viewer's topics derived from /joint_states
    assert set(info.topics) == set(topics.PACKAGE_TOPICS) | {'/tf', '/tf_static',
                                                             '/robot_description'}
    assert check_bag(out, SHIPPED_URDF) == n
    assert json.loads(meta_tf(out)) == {'written': n, 'errors': 0}
    meta = yaml_meta(out)
    assert meta['controller_type'] == 'tsmc' and meta['seed'] == '7'
    assert meta['experiment'] == 'unit' and meta['package_version']
    # a thread started after the demotion inherited it (checked above): the count is of before
    # the tap (the default): each message's log time is its reception stamp, in order
    assert meta['recorder_intake'] == 'tap'
    assert float(meta['recorder_tap_period']) == 0.25
    with open(bag.bag_files(out)[0], 'rb') as f:
        logs = [m.log_time for _, _, m in make_reader(f).iter_messages(
            topics=[topics.JOINT_STATES], log_time_order=False)]
    assert len(logs) == n and logs == sorted(logs) and len(set(logs)) == n
    sched = meta['recorder_scheduling'].split()
    assert sched[:2] == ['SCHED_IDLE', 'for'] and 1 < int(sched[2]) <= len(tids)
    drops = json.loads(meta['drops'])
    assert drops['total'] == 0
    params = json.loads(meta['parameters'])
    assert params['/synthetic_pub']['gain'] == 0.25 and params['/synthetic_pub']['label'] == 'abc'
    assert json.loads(info.custom['parameters']) == params     # MCAP record = metadata.yaml
    qos = info.qos[topics.JOINT_STATES]
    # as rosbag2 records discovered publishers: DDS discovery carries no history/depth
    assert qos and qos[0]['reliability'] == 'reliable' and qos[0]['durability'] == 'volatile'
    assert qos[0]['history'] == 'unknown' and qos[0]['depth'] == 0


def meta_tf(b: Path) -> str:
    return yaml_meta(b)['tf']


def yaml_meta(b: Path) -> dict[str, str]:
    import yaml
    return yaml.safe_load((b / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']['custom_data']


def test_sigterm_during_recording_loses_nothing_received(tmp_path: Path, ros_env: dict[str, str],
                                                         ros_context: Any) -> None:
    out = tmp_path / 'term'
    seen_before = {'n': 0}
    # the per-message executor callbacks here (the default tap: test_round_trip_and_sigint)
    with recording(out, ros_env, ros_context, '-p', 'compression:=lz4',
                   '-p', 'intake:=callbacks') as (rec, _, pub):
        def stop(i: int) -> bool:
            # signal mid-stream, once the recorder has reported receiving messages
            c = pub.counts.get(f'count {topics.JOINT_STATES}', 0)
            if c > 0 and rec.poll() is None and not seen_before['n']:
                seen_before['n'] = c
                rec.send_signal(signal.SIGTERM)
            return rec.poll() is not None
        sent = pub.publish(0, 8000, stop)
    assert seen_before['n'] > 0
    msgs = _read_back(out)
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs]
    # everything the recorder had reported before the signal is in the bag, in order, no holes
    assert len(msgs) >= seen_before['n']
    assert stamps == [k * 10**6 for k in range(len(msgs))]
    assert len(msgs) <= sent
    assert json.loads(yaml_meta(out)['received'])[topics.JOINT_STATES] == len(msgs)
    assert yaml_meta(out)['recorder_scheduling'] == 'normal scheduling'     # the default
    assert yaml_meta(out)['recorder_intake'] == 'callbacks'


def test_refuses_to_overwrite(tmp_path: Path, ros_env: dict[str, str]) -> None:
    out = tmp_path / 'keep'
    out.mkdir()
    (out / 'keep_0.mcap').write_bytes(b'precious')
    p = subprocess.run(tsmc_cmd('recorder', '--output', str(out)), env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert 'exists' in p.stderr and 'overwrite' in p.stderr
    assert (out / 'keep_0.mcap').read_bytes() == b'precious'


def test_a_bad_scheduling_is_refused_before_any_bag(tmp_path: Path,
                                                    ros_env: dict[str, str]) -> None:
    out = tmp_path / 'never'
    p = subprocess.run(tsmc_cmd('recorder', '--output', str(out), '--ros-args', '-p',
                                'scheduling:=fast'), env=ros_env, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        "tsmc recorder: bad parameter: scheduling must be one of idle, nice, normal, got 'fast'"]
    assert not out.exists()


def test_a_matched_publisher_that_delivered_nothing_is_unverified_not_zero(
        tmp_path: Path, ros_env: dict[str, str], ros_context: Any) -> None:
    """Publishers matched on /joint_states and the command that send nothing and announce no
    count: the recorder cannot prove that nothing was lost there, so its closing line and the
    metadata say "unverified" for those two topics (and for no topic without a publisher)."""
    out = tmp_path / 'idle'
    with recording(out, ros_env, ros_context) as (rec, lines, pub):
        pub.spin(0.3)
        rec.send_signal(signal.SIGINT)
    closed = lines.wait_for('tsmc_recorder: closed', 5)
    assert f'unverified {topics.JOINT_STATES}, {topics.CURRENT_CMD} ' in closed, closed
    drops = json.loads(yaml_meta(out)['drops'])
    assert drops['unverified_topics'] == [topics.JOINT_STATES, topics.CURRENT_CMD]
    assert drops['total'] == 0
    loss = json.loads(yaml_meta(out)['loss'])
    assert loss[topics.JOINT_STATES]['verified'] is False
    assert loss[topics.CLOCK]['verified'] is True          # no publisher: nothing to prove
    # the recorder said it waited for a repair that could have been on its way
    assert 'closing: waiting up to' in lines.text()
