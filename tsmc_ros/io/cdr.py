"""Plain CDR of ``sensor_msgs/msg/JointState`` (and ``rosgraph_msgs/msg/Clock``): the codecs of
the 1 kHz loop.

Pure (``struct`` only; no rclpy). The nodes publish serialized bytes (rclpy
``Publisher.publish(bytes)``) and take them from ``raw=True`` subscriptions instead of rclpy
message objects: building a JointState object in Python and converting it to C and back costs
more than the transport itself (measured here, two processes, shared memory: a JointState
ping-pong round trip p50 242 us with rclpy messages, 105 us with bytes). The bytes on the wire
are the same either way, so every other ROS node sees ordinary JointState messages.

Wire layout (XCDR1 plain; Fast DDS writes little-endian; every offset after the 4-byte
encapsulation header is aligned relative to its end)::

     0  encapsulation 00 01 00 00 (00 00 ..: big-endian)
     4  int32 sec, uint32 nanosec                    header.stamp
    12  uint32 length incl. NUL, bytes               header.frame_id
        uint32 count, then count strings (each aligned 4)          name
        3 x [uint32 count (aligned 4), count doubles (aligned 8)]  position, velocity, effort

A fixed set of names and array lengths gives a fixed layout, so :class:`JointStateEncoder`
packs a message with one precompiled :class:`struct.Struct` and :class:`JointStateDecoder`
unpacks one with a cached ``Struct`` after checking every non-value byte against the cached
layout; anything else (another layout, big-endian, trailing padding) takes the general parser.
"""
from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import NamedTuple

from tsmc_ros.errors import MessageError

#: Encapsulation header of little-endian plain CDR (what Fast DDS publishes).
CDR_LE = b'\x00\x01\x00\x00'
_CLOCK = struct.Struct('<4siI')
_STAMP_LE = struct.Struct('<iI')          # a header's (or Clock's) int32 sec, uint32 nanosec
_STAMP_BE = struct.Struct('>iI')
_MAX_LAYOUTS = 16          # cached decoder layouts (distinct senders / shapes) before a reset


class JointStateData(NamedTuple):
    """A decoded JointState: stamp (ns), frame_id, names and the three arrays as tuples."""

    stamp_ns: int
    frame_id: str
    names: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


class Layout(NamedTuple):
    """Where the parts of one serialized JointState are.

    endian: '<' or '>'; fields: (offset, count) of position, velocity, effort (offset of the
    first double); end: offset just past the last byte the message defines.
    """

    endian: str
    frame_id: str
    names: tuple[str, ...]
    fields: tuple[tuple[int, int], ...]
    end: int


def _align(off: int, n: int) -> int:
    # CDR aligns relative to the end of the 4-byte encapsulation header.
    return off + (-(off - 4)) % n


def layout(buf: bytes | bytearray | memoryview) -> Layout:
    """Parse the layout of one serialized JointState; :class:`MessageError` if malformed."""
    try:
        if len(buf) < 16 or buf[0] != 0 or buf[1] not in (0, 1):
            raise MessageError('not a plain CDR buffer (encapsulation header '
                               f'{bytes(buf[:4]).hex() or "missing"})')
        e = '<' if buf[1] == 1 else '>'
        off = 12
        (ln,) = struct.unpack_from(e + 'I', buf, off)
        off += 4
        if ln == 0 or off + ln > len(buf):
            raise MessageError(f'frame_id length {ln} runs past the end or lacks its NUL')
        frame = bytes(buf[off:off + ln - 1]).decode()
        off = _align(off + ln, 4)
        (cnt,) = struct.unpack_from(e + 'I', buf, off)
        off += 4
        if cnt > len(buf):
            raise MessageError(f'name count {cnt} exceeds the message size')
        names = []
        for _ in range(cnt):
            off = _align(off, 4)
            (ln,) = struct.unpack_from(e + 'I', buf, off)
            off += 4
            if ln == 0 or off + ln > len(buf):
                raise MessageError(f'a name of length {ln} runs past the end or lacks its NUL')
            names.append(bytes(buf[off:off + ln - 1]).decode())
            off += ln
        fields = []
        for _ in range(3):
            off = _align(off, 4)
            (cnt,) = struct.unpack_from(e + 'I', buf, off)
            off += 4
            if cnt:
                off = _align(off, 8)
            if off + 8 * cnt > len(buf):
                raise MessageError(f'an array of {cnt} doubles runs past the end of the '
                                   f'{len(buf)}-byte message')
            fields.append((off, cnt))
            off += 8 * cnt
    except (struct.error, UnicodeDecodeError) as exc:
        raise MessageError(f'truncated or garbled JointState: {exc}') from exc
    return Layout(e, frame, tuple(names), tuple(fields), off)


def encode_joint_state(stamp_ns: int, names: Sequence[str], position: Sequence[float] = (),
                       velocity: Sequence[float] = (), effort: Sequence[float] = (),
                       frame_id: str = '') -> bytes:
    """Little-endian plain CDR of one JointState, byte-identical to Fast DDS's (general, slow:
    builds the layout each call; the loop uses :class:`JointStateEncoder`)."""
    out = bytearray(CDR_LE)
    sec, nsec = divmod(int(stamp_ns), 10**9)

    def pad(n: int) -> None:
        out.extend(b'\x00' * ((-(len(out) - 4)) % n))

    def string(s: str) -> None:
        pad(4)
        b = s.encode() + b'\x00'
        out.extend(struct.pack('<I', len(b)))
        out.extend(b)

    out.extend(struct.pack('<iI', sec, nsec))
    string(frame_id)
    pad(4)
    out.extend(struct.pack('<I', len(names)))
    for n in names:
        string(n)
    for arr in (position, velocity, effort):
        vals = [float(v) for v in arr]
        pad(4)
        out.extend(struct.pack('<I', len(vals)))
        if vals:
            pad(8)
            out.extend(struct.pack(f'<{len(vals)}d', *vals))
    return bytes(out)


def _fixed_struct(template: bytes, lay: Layout) -> tuple[struct.Struct, tuple[bytes, ...]]:
    """A Struct for messages shaped like ``template``: the stamp and the doubles are values,
    every other byte is one of the returned constant chunks (``s`` fields)."""
    e = lay.endian
    fmt, chunks, off = [e, '4s', 'iI'], [template[:4]], 12
    for start, cnt in lay.fields:
        if cnt:
            fmt.append(f'{start - off}s')
            chunks.append(template[off:start])
            fmt.append(f'{cnt}d')
            off = start + 8 * cnt
    fmt.append(f'{lay.end - off}s')
    chunks.append(template[off:lay.end])
    return struct.Struct(''.join(fmt)), tuple(chunks)


class JointStateEncoder:
    """Serialize JointStates with fixed names and array lengths, fast (one ``Struct.pack``).

    Args:
        names: joint names, in message order.
        counts: lengths of position, velocity, effort (0: empty array).
        frame_id: header.frame_id.
    """

    def __init__(self, names: Sequence[str], counts: tuple[int, int, int],
                 frame_id: str = '') -> None:
        if len(counts) != 3 or any(int(c) < 0 for c in counts):
            raise ValueError(f'counts {counts!r}: three lengths >= 0 (position, velocity, effort)')
        self.names = tuple(names)
        self.counts = tuple(int(c) for c in counts)
        template = encode_joint_state(0, self.names, *([0.0] * c for c in self.counts),
                                      frame_id=frame_id)
        self._struct, chunks = _fixed_struct(template, layout(template))
        self._head, *self._chunks = chunks
        self.size = self._struct.size

    def encode(self, stamp_ns: int, position: Sequence[float] = (),
               velocity: Sequence[float] = (), effort: Sequence[float] = ()) -> bytes:
        """The CDR bytes; ``ValueError`` if an array has another length than declared."""
        cp, cv, ce = self.counts
        if len(position) != cp or len(velocity) != cv or len(effort) != ce:
            raise ValueError(f'JointState arrays of lengths {len(position)}, {len(velocity)}, '
                             f'{len(effort)}; this encoder was built for {cp}, {cv}, {ce}')
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        args: list[object] = [self._head, sec, nsec]
        chunks = iter(self._chunks)            # one chunk before each non-empty array
        for vals, n in zip((position, velocity, effort), self.counts):
            if n:
                args.append(next(chunks))
                args.extend(vals)
        args.append(self._chunks[-1])
        return self._struct.pack(*args)


class _FastLayout:
    """A cached layout: its Struct, its constant chunks and where each array's values are."""

    __slots__ = ('struct', 'chunks', 'slices', 'frame_id', 'names')

    def __init__(self, buf: bytes, lay: Layout) -> None:
        self.struct, self.chunks = _fixed_struct(buf, lay)
        self.frame_id, self.names = lay.frame_id, lay.names
        # Index ranges of position, velocity, effort in the unpacked tuple: head, sec, nsec, then
        # per non-empty array a chunk and its values, then the last chunk.
        slices, i = [], 3
        for _, cnt in lay.fields:
            if cnt:
                slices.append((i + 1, i + 1 + cnt))
                i += 1 + cnt
            else:
                slices.append((0, 0))
        self.slices = tuple(slices)

    def match(self, buf: bytes) -> JointStateData | None:
        v = self.struct.unpack_from(buf)
        chunks = self.chunks
        # v[0] and the chunks are every byte that is not a value: all equal = same layout.
        if v[0] != chunks[0]:
            return None
        ci = 1
        for a, b in self.slices:
            if b:
                if v[a - 1] != chunks[ci]:
                    return None
                ci += 1
        if v[-1] != chunks[-1]:
            return None
        (pa, pb), (va, vb), (ea, eb) = self.slices
        return JointStateData(v[1] * 1_000_000_000 + v[2], self.frame_id, self.names,
                              v[pa:pb], v[va:vb], v[ea:eb])


class JointStateDecoder:
    """Deserialize JointStates; layouts seen before take a fast path (one ``unpack_from``).

    Raises :class:`MessageError` for a malformed buffer. Trailing bytes after the last array
    (CDR end padding) are ignored, as by any CDR reader.
    """

    def __init__(self) -> None:
        self._by_size: dict[int, list[_FastLayout]] = {}
        self._count = 0

    def decode(self, buf: bytes) -> JointStateData:
        for fast in self._by_size.get(len(buf), ()):
            got = fast.match(buf)
            if got is not None:
                return got
        return self._slow(bytes(buf))

    def _slow(self, buf: bytes) -> JointStateData:
        lay = layout(buf)
        if self._count >= _MAX_LAYOUTS:          # a sender cycling through shapes: start over
            self._by_size.clear()
            self._count = 0
        fast = _FastLayout(buf, lay)
        self._by_size.setdefault(len(buf), []).append(fast)
        self._count += 1
        got = fast.match(buf)
        assert got is not None
        return got


def decode_joint_state(buf: bytes | bytearray | memoryview) -> JointStateData:
    """Decode one serialized JointState (general path, no cache)."""
    b = bytes(buf)
    lay = layout(b)
    e = lay.endian
    sec, nsec = struct.unpack_from(e + 'iI', b, 4)
    arrays = tuple(struct.unpack_from(f'{e}{cnt}d', b, off) if cnt else ()
                   for off, cnt in lay.fields)
    return JointStateData(sec * 1_000_000_000 + nsec, lay.frame_id, lay.names, *arrays)


def encode_clock(stamp_ns: int) -> bytes:
    """Little-endian plain CDR of ``rosgraph_msgs/msg/Clock`` (one builtin_interfaces/Time)."""
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return _CLOCK.pack(CDR_LE, sec, nsec)


def header_stamp_ns(data: bytes | memoryview) -> int:
    """Stamp (ns) of a CDR message starting with ``std_msgs/Header`` or a ``builtin_interfaces/
    Time`` (rosgraph_msgs/Clock): the first int32 sec, uint32 nanosec after the CDR header."""
    sec, nsec = (_STAMP_LE if data[1] == 1 else _STAMP_BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


def encode_diagnostic_array(stamp_ns: int,
                            statuses: Sequence[tuple[int, str, str, str,
                                                     Sequence[tuple[str, str]]]]) -> bytes:
    """Little-endian plain CDR of ``diagnostic_msgs/msg/DiagnosticArray`` (header with an empty
    frame_id; per status: level (byte), name, message, hardware_id, [(key, value)])."""
    out = bytearray(CDR_LE)

    def align(n: int) -> None:
        out.extend(bytes(-(len(out) - 4) % n))    # offsets count from after the CDR header

    def u32(v: int) -> None:
        align(4)
        out.extend(struct.pack('<I', v))

    def string(s: str) -> None:
        b = s.encode() + b'\x00'
        u32(len(b))
        out.extend(b)

    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    out.extend(struct.pack('<iI', sec, nsec))
    string('')
    u32(len(statuses))
    for level, name, message, hardware_id, values in statuses:
        out.append(level & 0xFF)
        string(name)
        string(message)
        string(hardware_id)
        u32(len(values))
        for k, v in values:
            string(k)
            string(v)
    return bytes(out)
