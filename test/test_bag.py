"""Bag writer/reader without ROS: the reader pitfalls of docs/MODEL.md section 5, checked with
independent readers (rosbags on the directory and on the file, mcap_ros2's decoder)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from tsmc_ros.io import bag

from tsmc_ros import topics
from tsmc_ros.errors import BagError

J = list(topics.JOINT_NAMES)


def _write(path: Path, n: int = 50, **opts: object) -> Path:
    w = bag.BagWriter(path, bag.WriterOptions(**opts))  # type: ignore[arg-type]
    w.add_topic(topics.JOINT_STATES, 'sensor_msgs/msg/JointState', [bag.QosProfile(depth=1000)])
    w.add_topic(topics.CLOCK, 'rosgraph_msgs/msg/Clock',
                [bag.QosProfile(depth=1, reliability='best_effort')])
    w.add_topic(topics.TRAJECTORY, 'trajectory_msgs/msg/JointTrajectory')   # never written
    for k in range(n):
        w.write(topics.JOINT_STATES,
                bag.encode_joint_state(k * 10**6, J, [k, 2.0 * k, -k], [], [0.5, 0.25, k]),
                10**12 + k * 10**6)
        w.write(topics.CLOCK, bag.encode_joint_state(k * 10**6, [])[:12], 10**12 + k * 10**6)
    w.set_custom({'controller_type': 'pd', 'seed': 42, 'parameters': {'a': {'b': 1}}})
    w.close()
    return path


def test_definition_text_as_rosbag2_writes_it() -> None:
    d = bag.message_definition('sensor_msgs/msg/JointState')
    share = Path(bag.share_dirs()[-1])
    js = (share / 'sensor_msgs/msg/JointState.msg').read_text()
    hdr = (share / 'std_msgs/msg/Header.msg').read_text()
    tm = (share / 'builtin_interfaces/msg/Time.msg').read_text()
    sep = '=' * 80 + '\n'
    assert d == js + '\n' + sep + 'MSG: std_msgs/Header\n' + hdr + '\n' + sep + \
        'MSG: builtin_interfaces/Time\n' + tm
    tr = bag.message_definition('trajectory_msgs/msg/JointTrajectory')
    assert [x for x in tr.splitlines() if x.startswith('MSG: ')] == [
        'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time',
        'MSG: trajectory_msgs/JointTrajectoryPoint', 'MSG: builtin_interfaces/Duration']
    with pytest.raises(BagError, match='no .msg file'):
        bag.message_definition('nosuch_msgs/msg/Nothing')


def test_encoder_matches_an_independent_serializer() -> None:
    ts = get_typestore(Stores.ROS2_JAZZY)
    raw = bag.encode_joint_state(1_500_000_123, J, [1, 2, 3], [], [0.1, 0.2, 0.3], 'base')
    m = ts.deserialize_cdr(raw, 'sensor_msgs/msg/JointState')
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (1, 500000123,
                                                                               'base')
    assert list(m.name) == J and list(m.position) == [1, 2, 3] and len(m.velocity) == 0
    assert ts.serialize_cdr(m, 'sensor_msgs/msg/JointState') == raw
    s, f, names, p, v, e = bag.decode_joint_state(raw)
    assert s == 1_500_000_123 and names == J and list(e) == [0.1, 0.2, 0.3] and v.shape == (0,)
    with pytest.raises(BagError, match='malformed'):
        bag.decode_joint_state(raw[:40])


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_independent_readers_read_the_bag(tmp_path: Path, compression: str) -> None:
    b = _write(tmp_path / 'run', compression=compression)
    mcap = b / 'run_0.mcap'
    for target in (b, mcap):                      # directory read AND file read
        with AnyReader([target]) as r:
            conns = {c.topic: c for c in r.connections}
            assert set(conns) == {topics.JOINT_STATES, topics.CLOCK, topics.TRAJECTORY}
            msgs = [(c.topic, r.deserialize(raw, c.msgtype)) for c, _, raw in r.messages()]
        js = [m for t, m in msgs if t == topics.JOINT_STATES]
        assert len(js) == 50 and len(msgs) == 100
        assert list(js[7].position) == [7, 14, -7]
        assert js[49].header.stamp.nanosec == 49 * 10**6
        assert conns[topics.JOINT_STATES].ext.offered_qos_profiles[0].depth == 1000
    with open(mcap, 'rb') as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        assert r.get_header().profile == 'ros2'
        summ = r.get_summary()
        assert {s.name for s in summ.schemas.values()} == {
            'sensor_msgs/msg/JointState', 'rosgraph_msgs/msg/Clock',
            'trajectory_msgs/msg/JointTrajectory'}
        assert all(s.encoding == 'ros2msg' and s.data for s in summ.schemas.values())
        assert all(c.message_encoding == 'cdr' for c in summ.channels.values())
        if compression != 'none':
            assert summ.chunk_indexes and all(c.compression == compression
                                              for c in summ.chunk_indexes)
        dec = [m for _, _, _, m in r.iter_decoded_messages(topics=[topics.JOINT_STATES])]
        assert len(dec) == 50 and list(dec[3].effort) == [0.5, 0.25, 3.0]
        meta = {m.name: m.metadata for m in r.iter_metadata()}
    assert meta['tsmc_ros']['controller_type'] == 'pd'
    info = yaml.safe_load(meta['rosbag2']['serialized_metadata'])
    assert info['message_count'] == 100


def test_metadata_yaml_agrees_with_channels(tmp_path: Path) -> None:
    b = _write(tmp_path / 'run')
    info = yaml.safe_load((b / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['run_0.mcap']
    with open(b / 'run_0.mcap', 'rb') as f:
        summ = make_reader(f).get_summary()
    chans = {c.topic: c for c in summ.channels.values()}
    for entry in info['topics_with_message_count']:
        tm = entry['topic_metadata']
        c = chans[tm['name']]
        assert summ.schemas[c.schema_id].name == tm['type']
        assert c.message_encoding == tm['serialization_format'] == 'cdr'
        assert yaml.safe_load(c.metadata['offered_qos_profiles'] or '[]') == \
            tm['offered_qos_profiles']
        assert c.metadata['topic_type_hash'] == tm['type_description_hash']
        assert tm['type_description_hash'].startswith('RIHS01_')
        assert entry['message_count'] == summ.statistics.channel_message_counts.get(c.id, 0)
    assert info['custom_data']['seed'] == '42'
    assert yaml.safe_load(info['custom_data']['parameters']) == {'a': {'b': 1}}
    clock_qos = next(e for e in info['topics_with_message_count']
                     if e['topic_metadata']['name'] == topics.CLOCK)
    assert clock_qos['topic_metadata']['offered_qos_profiles'][0]['reliability'] == 'best_effort'
    bi = bag.read_info(b)
    assert bi.run_name == 'pd' and bi.counts[topics.JOINT_STATES] == 50


def test_split_by_size_gives_readable_files(tmp_path: Path) -> None:
    b = _write(tmp_path / 'split', n=3000, split_size=20_000, chunk_size=4096)
    files = bag.bag_files(b)
    assert len(files) > 2 and files[0].name == 'split_0.mcap'
    with AnyReader([b]) as r:
        n = sum(1 for c, _, _ in r.messages() if c.topic == topics.JOINT_STATES)
    assert n == 3000
    s = bag.read_joint_states(b, [topics.JOINT_STATES])[topics.JOINT_STATES]
    assert len(s) == 3000 and np.all(np.diff(s.stamp_ns) == 10**6)


def test_write_many_writes_the_bytes_write_does(tmp_path: Path) -> None:
    """The recorder's batch write: the same file as one write() per message (and split bags
    still split), an unknown topic refused with the messages before it kept."""
    def msgs() -> list[tuple[int, str, bytes]]:
        return [(10**12 + k * 10**6, t, bag.encode_joint_state(k * 10**6, J, [k, 0.0, -k]))
                for k in range(400) for t in (topics.JOINT_STATES, topics.CLOCK)]

    def writer(path: Path, **opts: object) -> bag.BagWriter:
        w = bag.BagWriter(path, bag.WriterOptions(chunk_size=4096, **opts))  # type: ignore[arg-type]
        w.add_topic(topics.JOINT_STATES, 'sensor_msgs/msg/JointState')
        w.add_topic(topics.CLOCK, 'rosgraph_msgs/msg/Clock')
        return w
    for opts in ({}, {'split_size': 20_000}):
        # the same bag name (the metadata names the files), in two directories
        a, b = (writer(tmp_path / f'{side}{len(opts)}' / 'bag', **opts) for side in ('one', 'many'))
        for t, topic, data in msgs():
            a.write(topic, data, t)
        entries = msgs()
        for i in range(0, len(entries), 37):
            b.write_many(entries[i:i + 37])
        a.close()
        b.close()
        fa, fb = bag.bag_files(a.path), bag.bag_files(b.path)
        assert len(fa) == len(fb) == (1 if not opts else len(fa)) and (opts == {} or len(fa) > 1)
        assert [f.read_bytes() for f in fa] == [f.read_bytes() for f in fb]
        ya, yb = (yaml.safe_load((p / 'metadata.yaml').read_text()) for p in (a.path, b.path))
        assert ya['rosbag2_bagfile_information']['message_count'] == 800
        assert ya == yb
    w = writer(tmp_path / 'unknown')
    with pytest.raises(BagError, match='/nope'):
        w.write_many([(1, topics.CLOCK, b'\0\1\0\0' + bytes(8)), (2, '/nope', b'')])
    w.close()
    with AnyReader([w.path]) as r:
        assert sum(1 for _ in r.messages()) == 1


def test_overwrite_and_bad_options(tmp_path: Path) -> None:
    b = _write(tmp_path / 'run')
    with pytest.raises(BagError, match='exists'):
        bag.BagWriter(b)
    assert (b / 'run_0.mcap').stat().st_size > 0        # refusing lost nothing
    _write(b, n=5, overwrite=True)
    assert bag.read_info(b).counts[topics.JOINT_STATES] == 5
    with pytest.raises(BagError, match='compression'):
        bag.BagWriter(tmp_path / 'x', bag.WriterOptions(compression='gzip'))
    w = bag.BagWriter(tmp_path / 'y')
    with pytest.raises(BagError, match='not added'):
        w.write('/nope', b'', 0)
    w.close()


def test_truncated_empty_and_foreign_files(tmp_path: Path) -> None:
    b = _write(tmp_path / 'run')
    data = (b / 'run_0.mcap').read_bytes()
    t = tmp_path / 't.mcap'
    t.write_bytes(data[:-100])                   # cut in the summary: the data is all there
    info = bag.read_info(t)
    assert info.recovered and info.recovery[0].data_complete
    assert info.counts[topics.JOINT_STATES] == 50
    with open(b / 'run_0.mcap', 'rb') as f:
        (ci,) = make_reader(f).get_summary().chunk_indexes
    t.write_bytes(data[:ci.chunk_start_offset + ci.chunk_length // 2])   # in the only chunk
    with pytest.raises(BagError, match='truncated'):
        bag.read_info(t)
    e = tmp_path / 'e.mcap'
    e.write_bytes(b'')
    with pytest.raises(BagError, match='empty'):
        bag.read_info(e)
    x = tmp_path / 'x.mcap'
    x.write_bytes(b'hello world, not mcap at all')
    with pytest.raises(BagError, match='not an MCAP'):
        bag.read_info(x)
    d = tmp_path / 'dir'
    d.mkdir()
    with pytest.raises(BagError, match='not a bag'):
        bag.read_info(d)
    (b / 'run_0.mcap').unlink()
    with pytest.raises(BagError, match='missing'):
        bag.read_info(b)


def test_fast_reader_equals_record_by_record_reader(tmp_path: Path) -> None:
    """The column-wise reader and the generic one agree on split bags, mixed layouts (a topic
    whose CDR offsets change from message to message), duplicated stamps and empty fields."""
    rng = np.random.default_rng(5)
    path = tmp_path / 'mixed'
    names = list(topics.JOINT_NAMES)
    opts = bag.WriterOptions(split_size=40_000, chunk_size=4096)
    with bag.BagWriter(path, opts) as w:
        for t in (topics.JOINT_STATES, topics.CURRENT_CMD, topics.REFERENCE):
            w.add_topic(t, 'sensor_msgs/msg/JointState')
        stamps = list(range(600)) + [17, 42]                      # two lockstep re-publishes
        for i, k in enumerate(stamps):
            s_ns = k * 1_000_000
            w.write(topics.JOINT_STATES, bag.encode_joint_state(
                s_ns, names, rng.normal(size=3).tolist(), (), rng.normal(size=3).tolist()),
                s_ns + i)
            w.write(topics.CURRENT_CMD, bag.encode_joint_state(s_ns, names, (), (),
                                                               rng.normal(size=3).tolist()), s_ns)
            # mixed layout: a frame_id on every other message shifts every later offset
            w.write(topics.REFERENCE, bag.encode_joint_state(
                s_ns, names, rng.normal(size=3).tolist(), rng.normal(size=3).tolist(), (),
                frame_id='base_link' if k % 2 else ''), s_ns)
    assert len(bag.bag_files(path)) > 1                             # really split
    wanted = [topics.JOINT_STATES, topics.CURRENT_CMD, topics.REFERENCE]
    fast = bag.read_joint_states(path, wanted, fast=True)
    slow = bag.read_joint_states(path, wanted, fast=False)
    assert set(fast) == set(slow) == set(wanted)
    for t in wanted:
        assert np.array_equal(fast[t].stamp_ns, slow[t].stamp_ns), t
        assert len(fast[t].stamp_ns) == 600                         # duplicates dropped
        for field in ('position', 'velocity', 'effort'):
            a, b = getattr(fast[t], field), getattr(slow[t], field)
            assert np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True), (t, field)
