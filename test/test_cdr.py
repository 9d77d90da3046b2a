"""The loop's JointState codecs against two independent serializers (rosbags, rclpy)."""
from __future__ import annotations

import itertools
import math
import random

import pytest
from rosbags.typesys import Stores, get_typestore

from tsmc_ros.io import cdr
from tsmc_ros.errors import MessageError

J = ('joint1', 'joint2', 'joint3')
TYPE = 'sensor_msgs/msg/JointState'
TS = get_typestore(Stores.ROS2_JAZZY)


def _rosbags_msg(stamp_ns: int, names: tuple[str, ...], pos: list[float], vel: list[float],
                 eff: list[float], frame: str = ''):  # type: ignore[no-untyped-def]
    import numpy as np
    JointState = TS.types[TYPE]
    Header = TS.types['std_msgs/msg/Header']
    Time = TS.types['builtin_interfaces/msg/Time']
    sec, nsec = divmod(stamp_ns, 10**9)
    return JointState(header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame),
                      name=list(names), position=np.array(pos, dtype=float),
                      velocity=np.array(vel, dtype=float), effort=np.array(eff, dtype=float))


SHAPES = [(3, 3, 3), (3, 0, 3), (0, 0, 3), (3, 3, 0), (0, 0, 0), (1, 0, 0), (0, 2, 0)]


@pytest.mark.parametrize('counts', SHAPES)
@pytest.mark.parametrize('names,frame', [(J, ''), (('a',), 'base_link'), (('shoulder', 'el'), 'x'),
                                         ((), '')])
def test_encoder_is_byte_identical_to_rosbags(counts: tuple[int, int, int],
                                              names: tuple[str, ...], frame: str) -> None:
    rng = random.Random(hash((counts, names)) & 0xFFFF)
    enc = cdr.JointStateEncoder(names, counts, frame)
    for stamp in (0, 1, 999_999_999, 1_000_000_000, 1_797_191_133_699_055_712):
        p, v, e = ([rng.uniform(-5, 5) for _ in range(c)] for c in counts)
        raw = enc.encode(stamp, p, v, e)
        ref = TS.serialize_cdr(_rosbags_msg(stamp, names, p, v, e, frame), TYPE)
        assert raw == ref
        assert raw == cdr.encode_joint_state(stamp, names, p, v, e, frame)
        m = TS.deserialize_cdr(raw, TYPE)
        assert list(m.position) == p and list(m.effort) == e and list(m.name) == list(names)


def test_encoder_rejects_wrong_lengths() -> None:
    enc = cdr.JointStateEncoder(J, (0, 0, 3))
    with pytest.raises(ValueError, match='built for 0, 0, 3'):
        enc.encode(0, (), (), (1.0, 2.0))
    with pytest.raises(ValueError, match='built for 0, 0, 3'):
        enc.encode(0, (1.0, 2.0, 3.0), (), ())
    with pytest.raises(ValueError):
        cdr.JointStateEncoder(J, (3, -1, 0))


def test_non_finite_values_round_trip() -> None:
    enc = cdr.JointStateEncoder(J, (3, 0, 0))
    got = cdr.JointStateDecoder().decode(enc.encode(5, (math.nan, math.inf, -math.inf)))
    assert math.isnan(got.position[0]) and got.position[1:] == (math.inf, -math.inf)


@pytest.mark.parametrize('little_endian', [True, False])
def test_decoder_reads_rosbags_output(little_endian: bool) -> None:
    dec = cdr.JointStateDecoder()
    rng = random.Random(3)
    # Alternating shapes and names: the cache must never answer with another layout.
    cases = [(stamp, names, counts) for stamp in range(0, 60, 7)
             for names, counts in ((J, (3, 3, 3)), (J, (3, 0, 3)), (('b', 'a', 'c'), (3, 0, 3)),
                                   (J, (3, 3, 0)), (('j',), (1, 1, 1)))]
    for stamp, names, counts in cases:
        p, v, e = ([rng.uniform(-1, 1) for _ in range(c)] for c in counts)
        raw = TS.serialize_cdr(_rosbags_msg(stamp * 10**7 + 3, names, p, v, e, 'f'), TYPE,
                               little_endian=little_endian)
        for got in (dec.decode(raw), cdr.decode_joint_state(raw)):
            assert got == (stamp * 10**7 + 3, 'f', names, tuple(p), tuple(v), tuple(e))


def test_decoder_ignores_trailing_padding_and_reads_rclpy() -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    msg.name = list(J)
    msg.position, msg.effort = [0.5, -0.25, 1e-300], [1.0, 2.0, 3.0]
    raw = serialize_message(msg)          # rclpy appends padding after the last array
    dec = cdr.JointStateDecoder()
    for _ in range(2):                    # slow path, then the cached one
        got = dec.decode(raw)
        assert got == (12_000_000_345, '', J, (0.5, -0.25, 1e-300), (), (1.0, 2.0, 3.0))
    back = deserialize_message(cdr.JointStateEncoder(J, (3, 0, 3)).encode(
        12_000_000_345, got.position, (), got.effort), JointState)
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (12, 345)
    assert list(back.name) == list(J) and list(back.position) == list(got.position)
    assert len(back.velocity) == 0 and list(back.effort) == [1.0, 2.0, 3.0]


def test_fast_path_rejects_a_same_size_message_with_another_layout() -> None:
    # Every shape with arrays of 0..3 values; the largest group of equal byte length.
    by_size: dict[int, list[tuple[int, int, int]]] = {}
    for c in itertools.product(range(4), repeat=3):
        by_size.setdefault(cdr.JointStateEncoder(J, c).size, []).append(c)
    shapes = max(by_size.values(), key=len)
    assert len(shapes) >= 3
    dec = cdr.JointStateDecoder()
    msgs = [cdr.JointStateEncoder(J, c).encode(7, *([1.0] * n for n in c)) for c in shapes]
    for _ in range(3):
        for m, want in zip(msgs, shapes):
            got = dec.decode(m)
            assert tuple(len(a) for a in (got.position, got.velocity, got.effort)) == want
    # Same size, other names of the same lengths.
    other = cdr.JointStateEncoder(('jointA', 'jointB', 'jointC'), shapes[0]).encode(
        7, *([1.0] * n for n in shapes[0]))
    assert len(other) == len(msgs[0]) and dec.decode(other).names == ('jointA', 'jointB', 'jointC')


@pytest.mark.parametrize('raw', [
    b'', b'\x00\x01\x00\x00', b'\x01\x00\x00\x00' + bytes(40), b'\x00\x05\x00\x00' + bytes(40),
    cdr.encode_joint_state(1, J, [1.0, 2.0, 3.0])[:-5],        # truncated in the array
    cdr.encode_joint_state(1, J, [1.0, 2.0, 3.0])[:30],        # truncated in the names
    b'\x00\x01\x00\x00' + bytes(8) + b'\xff\xff\xff\x7f' + bytes(20),   # huge frame_id length
    b'\x00\x01\x00\x00' + bytes(8) + b'\x01\x00\x00\x00\x00\x00\x00\x00' + b'\xff' * 4
    + bytes(16),                                                # huge name count
    b'\x00\x01\x00\x00' + bytes(8) + b'\x02\x00\x00\x00\xff\xfe\x00\x00' + bytes(16),  # bad utf-8
])
def test_malformed_buffers_raise_message_error(raw: bytes) -> None:
    with pytest.raises(MessageError):
        cdr.JointStateDecoder().decode(raw)
    with pytest.raises(MessageError):
        cdr.decode_joint_state(raw)


def test_clock_and_stamp() -> None:
    raw = cdr.encode_clock(1_797_191_133_699_055_712)
    Clock = TS.types['rosgraph_msgs/msg/Clock']
    Time = TS.types['builtin_interfaces/msg/Time']
    assert raw == TS.serialize_cdr(Clock(clock=Time(sec=1_797_191_133, nanosec=699_055_712)),
                                   'rosgraph_msgs/msg/Clock')
    assert cdr.header_stamp_ns(raw) == 1_797_191_133_699_055_712
