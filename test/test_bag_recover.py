"""A killed recorder's bag: the readers recover every complete chunk, ``tsmc recover`` rewrites
it closed, and the counts agree with MCAP's own StreamReader.

Pure part: a bag written with BagWriter (small chunks), its file cut at byte offsets inside a
chunk, exactly at a chunk's end, inside the header and in the summary. What is recovered is
checked against two independent counts (the chunks of the uncut file that end before the cut,
via its chunk indexes and mcap's ``breakup_chunk``, and ``mcap.stream_reader.StreamReader`` on
the cut file), and read_joint_states of the cut file must be the prefix of the full data bit
for bit. Real part: a ``tsmc recorder`` subprocess SIGKILLed mid-run, then ``tsmc metrics`` and
``tsmc recover`` on what it left.
"""
from __future__ import annotations

import contextlib
import io
import shutil
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.highlevel import AnyReader

from conftest import Lines, start, tsmc_cmd
from tsmc_ros import topics
from tsmc_ros.errors import BagError
from tsmc_ros.io import bag
from tsmc_ros.tools import recover

J = list(topics.JOINT_NAMES)
MS = 1_000_000
TOPICS = (topics.JOINT_STATES, topics.CURRENT_CMD, topics.TRACKING)
N = 1500


def _write(path: Path, n: int = N, chunk_size: int = 4096) -> Path:
    """A closed bag of ``n`` samples on the three topics metrics needs, many small chunks."""
    rng = np.random.default_rng(3)
    w = bag.BagWriter(path, bag.WriterOptions(chunk_size=chunk_size))
    w.add_topic(topics.JOINT_STATES, bag.JOINT_STATE, [bag.QosProfile(depth=1000)])
    w.add_topic(topics.CURRENT_CMD, bag.JOINT_STATE,
                [bag.QosProfile(depth=10, reliability='best_effort')])
    w.add_topic(topics.TRACKING, bag.JOINT_STATE, [bag.QosProfile(durability='transient_local')])
    w.add_topic(topics.TRAJECTORY, 'trajectory_msgs/msg/JointTrajectory')     # never written
    for k in range(n):
        s = k * MS
        w.write(topics.JOINT_STATES, bag.encode_joint_state(
            s, J, rng.normal(size=3).tolist(), rng.normal(size=3).tolist(), ()), 10**12 + s)
        w.write(topics.CURRENT_CMD, bag.encode_joint_state(s, J, (), (),
                                                           rng.normal(size=3).tolist()),
                10**12 + s + 1)
        w.write(topics.TRACKING, bag.encode_joint_state(
            s, J, (0.01 * rng.normal(size=3)).tolist(), rng.normal(size=3).tolist(),
            rng.normal(size=3).tolist()), 10**12 + s + 2)
    w.set_custom({'controller_type': 'pd', 'seed': 4})
    w.close()
    return path


def _chunks(f: Path) -> list[tuple[int, int, dict[str, int]]]:
    """(start, end, messages per topic) of every chunk of a closed file: from its chunk
    indexes, each chunk broken up by mcap itself."""
    with open(f, 'rb') as fh:
        s = make_reader(fh).get_summary()
    raw = f.read_bytes()
    topic = {cid: ch.topic for cid, ch in s.channels.items()}
    out = []
    for ci in sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset):
        o = ci.chunk_start_offset
        ch = Chunk.read(ReadDataStream(io.BytesIO(raw[o + 9:o + ci.chunk_length])))
        n: dict[str, int] = {}
        for r in breakup_chunk(ch, validate_crc=True):
            if isinstance(r, Message):
                n[topic[r.channel_id]] = n.get(topic[r.channel_id], 0) + 1
        out.append((o, o + ci.chunk_length, n))
    return out


def stream_reader_counts(f: Path) -> dict[str, int]:
    """Messages per topic that mcap's StreamReader yields from a (cut) file before the first
    record it cannot read; CRCs validated, so that a cut chunk is not taken in part."""
    counts: dict[str, int] = {}
    chans: dict[int, str] = {}
    with open(f, 'rb') as fh:
        try:
            for r in StreamReader(fh, validate_crcs=True).records:
                if type(r).__name__ == 'Channel':
                    chans[r.id] = r.topic
                elif isinstance(r, Message):
                    counts[chans[r.channel_id]] = counts.get(chans[r.channel_id], 0) + 1
        except Exception:  # noqa: BLE001  (the cut: whatever mcap raises there)
            pass
    return counts


def _cut(src: Path, dst_dir: Path, at: int) -> Path:
    """A bag directory as a killed recorder leaves it: the file cut at ``at``, no
    metadata.yaml."""
    dst_dir.mkdir()
    f = dst_dir / f'{dst_dir.name}_0.mcap'
    f.write_bytes(src.read_bytes()[:at])
    return dst_dir


@pytest.fixture(scope='module')
def full(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, bag.JointStateSeries]]:
    b = _write(tmp_path_factory.mktemp('full') / 'run')
    return b, bag.read_joint_states(b, list(TOPICS))


def test_cut_files_recover_every_complete_chunk(tmp_path: Path, full: Any) -> None:
    b, series = full
    f = b / 'run_0.mcap'
    chunks = _chunks(f)
    assert len(chunks) > 20
    size = f.stat().st_size
    k = len(chunks) // 2
    cuts = {
        'inside a chunk': (chunks[k][0] + chunks[k][1]) // 2,
        'exactly at the end of a chunk': chunks[k][1],
        'one byte short of a chunk end': chunks[k][1] - 1,
        'inside the record header of a chunk': chunks[k][0] + 5,
        'in the first chunk': (chunks[0][0] + chunks[0][1]) // 2 + 1,
        'just after the first chunk': chunks[0][1],
        'in the summary': size - 40,
    }
    for name, at in cuts.items():
        cut = _cut(f, tmp_path / f'c{at}', at)
        expect = {t: sum(c[2].get(t, 0) for c in chunks if c[1] <= at) for t in TOPICS}
        if not any(expect.values()):
            with pytest.raises(BagError, match='truncated'):
                bag.read_info(cut)
            continue
        info = bag.read_info(cut)
        got = {t: info.counts[t] for t in TOPICS}
        assert got == expect, name
        independent = stream_reader_counts(cut / f'{cut.name}_0.mcap')
        assert {t: independent.get(t, 0) for t in TOPICS} == expect, name   # mcap's own reader
        assert info.counts[topics.TRAJECTORY] == 0
        assert info.recovered and len(info.recovery) == 1, name
        r = info.recovery[0]
        assert r.messages == sum(expect.values()) and r.size == at, name
        last = max(c[1] for c in chunks if c[1] <= at)
        assert last <= r.end <= at, (name, r)
        line = r.describe()
        assert '\n' not in line and str(r.path) in line and f'{r.messages} messages' in line
        if name == 'in the summary':
            assert r.data_complete and info.custom['controller_type'] == 'pd'
        else:
            assert f'up to byte {r.end} of {at}' in line and 'tail' in line, line
        assert info.qos[topics.CURRENT_CMD][0]['reliability'] == 'best_effort'
        # both read_joint_states paths: the prefix of the full data, bit for bit
        for fast in (True, False):
            js = bag.read_joint_states(cut, list(TOPICS), fast=fast)
            for t in TOPICS:
                a, full_t = js[t], series[t]
                n = expect[t]
                assert len(a) == n, (name, t, fast)
                assert np.array_equal(a.stamp_ns, full_t.stamp_ns[:n]), (name, t)
                assert np.array_equal(a.log_time_ns, full_t.log_time_ns[:n]), (name, t)
                for fld in ('position', 'velocity', 'effort'):
                    x, y = getattr(a, fld), getattr(full_t, fld)[:n]
                    if n:           # (a topic without messages has arrays of shape (0, 0))
                        assert x.shape == y.shape and x.tobytes() == y.tobytes(), (name, t, fld)
        # iter_raw: per topic, the prefix of the full bag's messages
        raw: dict[str, list[tuple[int, bytes]]] = {t: [] for t in TOPICS}
        for m in bag.iter_raw(cut, TOPICS):
            raw[m.topic].append((m.log_time, m.data))
        whole: dict[str, list[tuple[int, bytes]]] = {t: [] for t in TOPICS}
        for m in bag.iter_raw(b, TOPICS):
            whole[m.topic].append((m.log_time, m.data))
        for t in TOPICS:
            assert raw[t] == whole[t][:expect[t]], (name, t)


def test_what_cannot_be_recovered_is_one_clear_error(tmp_path: Path, full: Any) -> None:
    f = full[0] / 'run_0.mcap'
    data = f.read_bytes()
    for at, text in ((0, 'empty'), (5, 'truncated'), (8, 'truncated'), (20, 'truncated')):
        p = tmp_path / f'{at}.mcap'
        p.write_bytes(data[:at])
        with pytest.raises(BagError, match=text) as e:
            bag.read_info(p)
        assert '\n' not in str(e.value) and str(p) in str(e.value)
        assert 'record the run again' in str(e.value)


def test_a_damaged_chunk_stops_the_recovery_there(tmp_path: Path, full: Any) -> None:
    f = full[0] / 'run_0.mcap'
    chunks = _chunks(f)
    data = bytearray(f.read_bytes()[:chunks[6][1] + 10])    # a cut file ...
    o = chunks[3][0] + 100
    data[o:o + 20] = bytes(20)                              # ... whose 4th chunk is damaged
    cut = tmp_path / 'dmg'
    cut.mkdir()
    (cut / 'dmg_0.mcap').write_bytes(bytes(data))
    info = bag.read_info(cut)
    assert sum(info.counts.values()) == sum(sum(c[2].values()) for c in chunks[:3])
    r = info.recovery[0]
    assert r.end == chunks[3][0] and 'corrupt chunk record at byte' in r.describe()
    js = bag.read_joint_states(cut, [topics.JOINT_STATES])[topics.JOINT_STATES]
    assert len(js) == info.counts[topics.JOINT_STATES]


def test_split_bag_with_a_killed_last_file(tmp_path: Path) -> None:
    b = tmp_path / 'split'
    w = bag.BagWriter(b, bag.WriterOptions(chunk_size=2048, split_size=8_000))
    w.add_topic(topics.JOINT_STATES, bag.JOINT_STATE, [bag.QosProfile()])
    for k in range(1500):
        w.write(topics.JOINT_STATES, bag.encode_joint_state(k * MS, J, [k, 0.0, 1.0]), k * MS)
    w.close()
    files = bag.bag_files(b)
    assert len(files) >= 3
    (b / 'metadata.yaml').unlink()                  # killed: no metadata.yaml ...
    last = files[-1]
    closed = sum(bag.read_info(p).counts[topics.JOINT_STATES] for p in files[:-1])
    chunks = _chunks(last)
    last.write_bytes(last.read_bytes()[:chunks[1][1] + 3])     # ... and the last file cut
    info = bag.read_info(b)
    assert [r.path for r in info.recovery] == [last]
    in_last = sum(sum(c[2].values()) for c in chunks[:2])
    assert info.counts[topics.JOINT_STATES] == closed + in_last
    s = bag.read_joint_states(b, [topics.JOINT_STATES])[topics.JOINT_STATES]
    assert np.array_equal(s.stamp_ns, np.arange(closed + in_last) * MS)
    last.write_bytes(b'')       # the last file's first bytes never left the write buffer
    info = bag.read_info(b)
    assert info.counts[topics.JOINT_STATES] == closed and info.recovery[0].messages == 0


def test_recover_rewrites_a_closed_bag(tmp_path: Path, full: Any,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    b, _ = full
    f = b / 'run_0.mcap'
    chunks = _chunks(f)
    cut = _cut(f, tmp_path / 'pd', (chunks[10][0] + chunks[10][1]) // 2)
    before = bag.read_info(cut)
    assert recover.main([str(cut)]) == 0
    out = capsys.readouterr().out
    dst = tmp_path / 'pd_recovered'
    assert f'wrote {dst}' in out and 'the tail after the last complete chunk is lost' in out
    listed = {ln.split()[0]: int(ln.split()[1]) for ln in out.splitlines()
              if ln.startswith('  /')}
    assert listed == before.counts, out
    info = bag.read_info(dst)
    assert not info.recovered and info.counts == before.counts
    assert info.qos == before.qos and info.topics == before.topics
    assert info.definitions == before.definitions and info.type_hashes == before.type_hashes
    assert info.run_name == 'pd'            # the killed bag's name: no tsmc_ros record survived
    with AnyReader([dst]) as r:             # needs metadata.yaml agreeing with the channels
        n = {c.topic: 0 for c in r.connections}
        for c, _, _ in r.messages():
            n[c.topic] += 1
    assert n == before.counts
    a = bag.read_joint_states(cut, list(TOPICS))
    c = bag.read_joint_states(dst, list(TOPICS))
    for t in TOPICS:
        assert a[t].position.tobytes() == c[t].position.tobytes()
        assert np.array_equal(a[t].stamp_ns, c[t].stamp_ns)
    assert sorted(p.name for p in tmp_path.iterdir()) == ['pd', 'pd_recovered']   # no temp left
    # a second run refuses to overwrite; the recovered bag is complete
    assert recover.main([str(cut)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'exists' in err and str(dst) in err
    assert recover.main([str(dst)]) == 0
    assert 'is complete' in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ['pd', 'pd_recovered']
    # a cut in the summary keeps the tsmc_ros record
    cut2 = _cut(f, tmp_path / 'sum', f.stat().st_size - 30)
    assert recover.main([str(cut2), '--out', str(tmp_path / 'o2')]) == 0
    capsys.readouterr()
    info2 = bag.read_info(tmp_path / 'o2')
    assert info2.custom['controller_type'] == 'pd' and info2.custom['seed'] == '4'
    assert info2.counts == bag.read_info(b).counts


def test_interrupted_recover_leaves_nothing(tmp_path: Path, full: Any,
                                            monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    f = full[0] / 'run_0.mcap'
    cut = _cut(f, tmp_path / 'k', f.stat().st_size // 2)
    real = bag.BagWriter.write
    calls = {'n': 0}

    def write(self: Any, *a: Any, **kw: Any) -> None:
        calls['n'] += 1
        if calls['n'] == 500:
            raise KeyboardInterrupt          # Ctrl-C (or SIGTERM) half-way
        real(self, *a, **kw)
    monkeypatch.setattr(bag.BagWriter, 'write', write)
    assert recover.main([str(cut)]) == 130
    assert 'nothing written' in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ['k']


# ------------------------------------------------------------------ a real recorder, SIGKILLed

class _Publisher:
    """This test's node: the three topics at 1 kHz (absolute deadlines)."""

    def __init__(self, ctx: Any) -> None:
        import rclpy
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import JointState

        self.node = rclpy.create_node('killed_recorder_pub', context=ctx)
        q = QoSProfile(depth=topics.DEPTH_1KHZ)
        self.pubs = {t: self.node.create_publisher(JointState, t, q) for t in TOPICS}
        self.ex = EventsExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.msg = JointState(name=J)

    def spin(self, seconds: float, until: Any = None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            self.ex.spin_once(timeout_sec=0.02)

    def publish(self, n: int, at: int, then: Any) -> int:
        """Publish samples 0..n-1; call ``then()`` (the kill) after sample ``at``."""
        t0 = time.monotonic()
        for k in range(n):
            dl = t0 + k * 1e-3
            while (now := time.monotonic()) < dl:
                self.ex.spin_once(timeout_sec=dl - now)
            self.msg.header.stamp.sec, self.msg.header.stamp.nanosec = divmod(k * MS, 10**9)
            self.msg.position = [k * 1e-3, 0.5, -0.5]
            self.msg.velocity = [0.0, 0.1, 0.2]
            self.msg.effort = [0.1 * k, 1.0, 2.0]
            for p in self.pubs.values():
                p.publish(self.msg)
            if k == at:
                then()
                return k + 1
        return n

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


def test_sigkilled_recorder_then_metrics_and_recover(tmp_path: Path, ros_env: dict[str, str],
                                                     ros_context: Any) -> None:
    from tsmc_ros.tools.metrics_cli import main as metrics_main

    out = tmp_path / 'pd'
    rec = start(tsmc_cmd('recorder', '--output', str(out), '--ros-args',
                         '-p', 'controller_type:=pd', '-p', 'chunk_size:=16384'), ros_env)
    lines = Lines(rec)
    pub = _Publisher(ros_context)
    try:
        lines.wait_for('tsmc_recorder: ready, recording', 30)
        pub.spin(10.0, lambda: all(p.get_subscription_count() for p in pub.pubs.values()))
        assert all(p.get_subscription_count() for p in pub.pubs.values())
        sent = pub.publish(2000, 1200, rec.kill)            # SIGKILL mid-stream
        assert rec.wait(10) == -signal.SIGKILL
    finally:
        if rec.poll() is None:
            rec.kill()
        pub.close()
    f = out / 'pd_0.mcap'
    assert not (out / 'metadata.yaml').exists()
    assert f.read_bytes()[-8:] != bag.MCAP_MAGIC                 # no footer: killed
    independent = stream_reader_counts(f)
    info = bag.read_info(out)
    assert info.recovered
    for t in TOPICS:
        assert info.counts[t] >= independent.get(t, 0), (t, info.counts, independent)
    assert info.counts[topics.JOINT_STATES] > 100, info.counts
    print(f'\nFIGURE sigkill_recorder: sent {sent} samples per topic; recovered '
          f'{ {t: info.counts[t] for t in TOPICS} }, StreamReader '
          f'{ {t: independent.get(t, 0) for t in TOPICS} }; readable up to byte '
          f'{info.recovery[0].end} of {info.recovery[0].size}')
    # tsmc metrics: one warning line, then the indices of what was recovered (capsys is not
    # used: rclpy's EventsExecutor needs a real stderr)
    buf = io.StringIO()
    with contextlib.redirect_stderr(buf):
        rc = metrics_main([str(out), '--out', str(tmp_path / 'm'), '--no-figures', '--quiet'])
    err = buf.getvalue()
    assert rc == 0, err
    warn = [ln for ln in err.splitlines() if ln.strip()]
    assert len(warn) == 1 and warn[0].startswith('tsmc metrics: warning: ') and \
        'was not closed (recorder killed?): recovered' in warn[0], err
    assert (tmp_path / 'm' / 'table.json').is_file()
    # tsmc recover (the real command): a closed bag that an independent reader opens
    r = subprocess.run(tsmc_cmd('recover', str(out)), env=ros_env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    dst = tmp_path / 'pd_recovered'
    assert f'wrote {dst}' in r.stdout and 'the tail after the last complete chunk is lost' in \
        r.stdout
    with AnyReader([dst]) as rd:
        n = {c.topic: 0 for c in rd.connections}
        for c, _, _ in rd.messages():
            n[c.topic] += 1
    assert n == {t: c for t, c in info.counts.items()}
    for t in TOPICS:
        assert n[t] >= independent.get(t, 0)
    assert bag.read_info(dst).qos == info.qos
    shutil.rmtree(dst)
