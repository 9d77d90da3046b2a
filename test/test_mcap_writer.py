"""tsmc_ros.io.mcap_writer against the mcap package's own Writer: the same calls give the same
bytes (every compression, chunks that split, metadata between messages, unordered log times), and
independent readers read it back."""
from __future__ import annotations

import io
import random
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from tsmc_ros.io.mcap_writer import McapWriter

MCAP_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                    '': CompressionType.NONE}


def _calls(seed: int) -> list[tuple[str, tuple[Any, ...]]]:
    """A recording's calls: two schemas, three channels (one declared mid-run), messages of
    varied sizes with log times that step back now and then, metadata mid-run and at the end."""
    rng = random.Random(seed)
    calls: list[tuple[str, tuple[Any, ...]]] = [
        ('register_schema', ('sensor_msgs/msg/JointState', 'ros2msg', b'float64[] position')),
        ('register_schema', ('rosgraph_msgs/msg/Clock', 'ros2msg', b'builtin_interfaces/Time')),
        ('register_channel', ('/joint_states', 'cdr', 1, {'offered_qos_profiles': 'x'})),
        ('register_channel', ('/clock', 'cdr', 2, {})),
    ]
    t = 1_700_000_000_000_000_000
    for k in range(3000):
        t += rng.choice((1_000_000, 999_000, 1_001_000))
        log = t - rng.choice((0, 0, 0, 2000))          # reception order is not stamp order
        ch = 1 + (k % 2)
        calls.append(('add_message', (ch, log, rng.randbytes(rng.randint(0, 300)), t, k)))
        if k == 1200:
            calls.append(('register_channel', ('/late', 'cdr', 1, {})))
        if k > 1200 and k % 7 == 0:
            calls.append(('add_message', (3, log, b'late', log, k)))
        if k == 2000:
            calls.append(('add_metadata', ('mid', {'a': '1'})))
    calls.append(('add_metadata', ('rosbag2', {'serialized_metadata': 'x: 1'})))
    return calls


def _write(writer: Any, calls: list[tuple[str, tuple[Any, ...]]], stream: io.BytesIO) -> bytes:
    writer.start(profile='ros2', library='tsmc_ros')
    for name, args in calls:
        getattr(writer, name)(*args)
    writer.finish()
    return stream.getvalue()


@pytest.mark.parametrize('compression', ['zstd', 'lz4', ''])
def test_same_bytes_as_the_mcap_package(compression: str) -> None:
    calls = _calls(3)
    a, b = io.BytesIO(), io.BytesIO()
    ours = _write(McapWriter(a, chunk_size=64 * 1024, compression=compression), calls, a)
    theirs = _write(Writer(b, chunk_size=64 * 1024, compression=MCAP_COMPRESSION[compression]),
                    calls, b)
    assert len(ours) > 200_000
    assert ours == theirs
    # and read back, through the summary (chunk indexes) and as a stream, CRCs checked
    r = make_reader(io.BytesIO(ours), validate_crcs=True)
    summary = r.get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.chunk_count > 3
    n = sum(1 for name, _ in calls if name == 'add_message')
    assert summary.statistics.message_count == n
    msgs = [(c.topic, m.log_time, m.data) for _, c, m in r.iter_messages(log_time_order=False)]
    sent = [({1: '/joint_states', 2: '/clock', 3: '/late'}[a[0]], a[1], a[2])
            for name, a in calls if name == 'add_message']
    assert msgs == sent
    ordered = [m.log_time for _, _, m in make_reader(io.BytesIO(ours)).iter_messages()]
    assert ordered == sorted(ordered) and len(ordered) == n
    meta = {m.name: m.metadata for m in make_reader(io.BytesIO(ours)).iter_metadata()}
    assert meta['mid'] == {'a': '1'}


def test_the_recorders_zstd_level_reads_back_the_same_messages() -> None:
    """ZSTD_LEVEL_RECORDER (what bags are written with): other chunk bytes than the mcap
    package's level, the same records once an independent reader decompresses them."""
    from tsmc_ros.io.mcap_writer import ZSTD_LEVEL_MCAP, ZSTD_LEVEL_RECORDER
    assert ZSTD_LEVEL_RECORDER != ZSTD_LEVEL_MCAP
    calls = _calls(3)
    out = {}
    for level in (ZSTD_LEVEL_MCAP, ZSTD_LEVEL_RECORDER):
        s = io.BytesIO()
        out[level] = _write(McapWriter(s, chunk_size=64 * 1024, zstd_level=level), calls, s)
    assert out[ZSTD_LEVEL_MCAP] != out[ZSTD_LEVEL_RECORDER]
    read = [[(c.topic, m.log_time, m.sequence, m.data) for _, c, m in make_reader(
        io.BytesIO(b), validate_crcs=True).iter_messages(log_time_order=False)]
        for b in out.values()]
    assert read[0] == read[1] and len(read[0]) == sum(1 for n, _ in calls if n == 'add_message')


def test_a_cut_file_keeps_its_complete_chunks() -> None:
    """A writer killed mid-run: the chunks written before are whole (the records after the
    header are chunks and their message indexes only, each complete)."""
    s = io.BytesIO()
    w = McapWriter(s, chunk_size=16 * 1024, compression='zstd')
    w.start('ros2')
    w.register_schema('s', 'ros2msg', b'')
    w.register_channel('/t', 'cdr', 1)
    rng = random.Random(1)
    for k in range(2000):
        w.add_message(1, k, rng.randbytes(100), k, k)
    cut = s.getvalue()              # no finish(): no summary, no footer
    assert len(cut) > 150_000
    from mcap.exceptions import EndOfFile
    from mcap.records import Message
    from mcap.stream_reader import StreamReader
    got = []
    with pytest.raises(EndOfFile):                  # the file ends where the writer stopped ...
        for r in StreamReader(io.BytesIO(cut), skip_magic=False).records:
            if isinstance(r, Message):
                got.append(r)
    # ... after its last whole chunk: every message of those is there, in order
    assert [m.log_time for m in got] == list(range(len(got))) and len(got) > 1500


def test_bad_compression_is_refused() -> None:
    with pytest.raises(ValueError, match='compression'):
        McapWriter(io.BytesIO(), compression='gzip')
