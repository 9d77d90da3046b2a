"""rosbag2-compatible MCAP bags: writer pieces and a reader returning numpy run data.

Pure I/O (``mcap``, numpy, PyYAML; no rclpy, no message packages), so the offline tools run without
a sourced ROS environment. What is written follows rosbag2 Jazzy (storage plugin ``mcap``,
metadata version 9):

* a bag is a directory ``<dir>/`` holding ``metadata.yaml`` and ``<dir-name>_<i>.mcap``;
* MCAP profile ``ros2``; one schema per type named ``pkg/msg/Type``, encoding ``ros2msg``, data =
  the complete message definition as rosbag2's ``LocalMessageDefinitionSource`` builds it (root
  ``.msg`` text, then every dependency once, depth first in sorted order, each preceded by a line
  of 80 ``=`` and ``MSG: <type as written in the field>``);
* one channel per topic, message encoding ``cdr``, channel metadata ``offered_qos_profiles`` (the
  YAML of the publishers' QoS, Jazzy enum names) and ``topic_type_hash`` (RIHS01 hash);
* a ``rosbag2`` MCAP metadata record with key ``serialized_metadata`` (the bag information YAML),
  and a ``tsmc_ros`` record with this package's run description (see docs/ARCHITECTURE.md);
* ``metadata.yaml`` whose topic entries are identical to the channels (``rosbags`` reading the
  directory silently drops channels whose type, format or QoS disagree).

Reading decodes ``sensor_msgs/msg/JointState`` CDR directly with numpy (little- and big-endian
plain CDR), which is about 20x faster than a generic dynamic decoder; the tests cross-check it
against ``rosbags`` and ``mcap_ros2``.

A file that was not closed (no summary and footer: its recorder was killed) is read as
``mcap recover`` reads it, every complete record up to the first one that cannot be read whole;
:class:`BagInfo` ``recovery`` says how much was recovered (``tsmc recover`` rewrites it closed).
"""
from __future__ import annotations

import io
import json
import os
import re
import struct
import sys
import threading
import zlib
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from operator import itemgetter
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from tsmc_ros.io import cdr, tf
from tsmc_ros.errors import BagError, MessageError

MCAP_MAGIC = b'\x89MCAP0\r\n'
PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
METADATA_VERSION = 9
ROSBAG2_RECORD = 'rosbag2'
TSMC_RECORD = 'tsmc_ros'
JOINT_STATE = 'sensor_msgs/msg/JointState'

# --------------------------------------------------------------------------------------------
# message definitions (rosbag2 LocalMessageDefinitionSource semantics)

_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                         'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'})
# Same pattern rosbag2 uses: the first word of a line is a field type ("pkg/Type[] name").
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_DELIMITER = '=' * 80 + '\n'


def share_dirs() -> list[Path]:
    """Candidate ``share`` directories holding ``<pkg>/msg/*.msg``: AMENT_PREFIX_PATH first, then
    this interpreter's prefix (the PyPI ROS wheels install the interface files there)."""
    dirs = [Path(p) / 'share' for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
            if p]
    dirs.append(Path(sys.prefix) / 'share')
    return [d for d in dirs if d.is_dir()]


def _split_type(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split('/')
    if len(parts) == 2:
        return parts[0], 'msg', parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise BagError(f'message type {msgtype!r} is not of the form pkg/msg/Type')


# Interface files no installed wheel provides here, as the ROS 2 Jazzy package ships them:
# type -> (.msg text, RIHS01 hash). An installed package's own files take precedence.
EMBEDDED_DEFINITIONS: dict[str, tuple[str, str]] = {
    tf.TF_MESSAGE: (tf.TF_MESSAGE_MSG, tf.TF_MESSAGE_HASH)}


def _msg_text(msgtype: str) -> str:
    try:
        return _msg_file(msgtype).read_text()
    except BagError:
        if msgtype in EMBEDDED_DEFINITIONS:
            return EMBEDDED_DEFINITIONS[msgtype][0]
        raise


def _msg_file(msgtype: str) -> Path:
    pkg, ns, name = _split_type(msgtype)
    for d in share_dirs():
        p = d / pkg / ns / f'{name}.msg'
        if p.is_file():
            return p
    raise BagError(f'no .msg file for {msgtype} in {[str(d) for d in share_dirs()]}; install the '
                   f'interface package {pkg} or source its ROS environment')


def _msg_dependencies(text: str, package: str) -> list[str]:
    deps: set[str] = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if '/' in t else f'{package}/{t}')
    return sorted(deps)  # std::set<std::string> order in rosbag2


def message_definition(msgtype: str) -> str:
    """Complete ``ros2msg`` definition of ``msgtype`` (``pkg/msg/Type``), dependencies included,
    byte-for-byte as rosbag2 Jazzy writes it into the MCAP schema record."""
    seen: set[str] = set()
    cache: dict[str, str] = {}

    def text_of(t: str) -> str:
        if t not in cache:
            cache[t] = _msg_text(t)
        return cache[t]

    def walk(t: str, depth: int) -> str:
        if depth <= 0:
            raise BagError(f'definition of {msgtype} nests too deep')
        text = text_of(t)
        out = text
        for dep in _msg_dependencies(text, _split_type(t)[0]):
            if dep not in seen:
                seen.add(dep)
                out += '\n' + _DELIMITER + f'MSG: {dep}\n' + walk(dep, depth - 1)
        return out

    return walk(msgtype, 50)


def type_hash(msgtype: str) -> str:
    """RIHS01 type description hash from the interface package's ``.json`` ('' if absent)."""
    try:
        p = _msg_file(msgtype).with_suffix('.json')
        for h in json.loads(p.read_text()).get('type_hashes', []):
            if h.get('type_name') == msgtype:
                return str(h['hash_string'])
    except (BagError, OSError, ValueError, KeyError):
        pass
    return EMBEDDED_DEFINITIONS.get(msgtype, ('', ''))[1]


# --------------------------------------------------------------------------------------------
# QoS as rosbag2 Jazzy serialises it (metadata version 9)

INFINITE_SEC = 9223372036       # RMW_DURATION_INFINITE split as rosbag2 writes it
INFINITE_NSEC = 854775807


@dataclass(frozen=True)
class QosProfile:
    """One publisher's offered QoS in rosbag2's vocabulary (lower-case enum names, durations as
    (sec, nsec); infinite = (9223372036, 854775807))."""

    history: str = 'keep_last'          # keep_last | keep_all | system_default | unknown
    depth: int = 0
    reliability: str = 'reliable'       # reliable | best_effort | ...
    durability: str = 'volatile'        # volatile | transient_local | ...
    deadline: tuple[int, int] = (INFINITE_SEC, INFINITE_NSEC)
    lifespan: tuple[int, int] = (INFINITE_SEC, INFINITE_NSEC)
    liveliness: str = 'automatic'
    liveliness_lease_duration: tuple[int, int] = (INFINITE_SEC, INFINITE_NSEC)
    avoid_ros_namespace_conventions: bool = False

    def as_dict(self) -> dict[str, Any]:
        def dur(d: tuple[int, int]) -> dict[str, int]:
            return {'sec': int(d[0]), 'nsec': int(d[1])}
        return {'history': self.history, 'depth': int(self.depth),
                'reliability': self.reliability, 'durability': self.durability,
                'deadline': dur(self.deadline), 'lifespan': dur(self.lifespan),
                'liveliness': self.liveliness,
                'liveliness_lease_duration': dur(self.liveliness_lease_duration),
                'avoid_ros_namespace_conventions': bool(self.avoid_ros_namespace_conventions)}

    @staticmethod
    def from_dict(d: dict[str, Any]) -> 'QosProfile':
        def dur(x: Any) -> tuple[int, int]:
            return (int(x['sec']), int(x['nsec']))
        return QosProfile(str(d['history']), int(d['depth']), str(d['reliability']),
                          str(d['durability']), dur(d['deadline']), dur(d['lifespan']),
                          str(d['liveliness']), dur(d['liveliness_lease_duration']),
                          bool(d['avoid_ros_namespace_conventions']))


def qos_yaml(profiles: Sequence[QosProfile]) -> str:
    """The ``offered_qos_profiles`` string of an MCAP channel ('' for no publisher)."""
    if not profiles:
        return ''
    return yaml.safe_dump([p.as_dict() for p in profiles], default_flow_style=False,
                          sort_keys=False).strip()


# --------------------------------------------------------------------------------------------
# writer

_COMPRESSION = {'zstd', 'lz4', 'none'}


@dataclass(frozen=True)
class WriterOptions:
    """Bag writer settings.

    ``split_size`` in bytes and ``split_duration`` in ns of log time (0 = no split);
    ``chunk_size`` in bytes (MCAP chunk, compressed as a whole).
    """

    compression: str = 'zstd'
    chunk_size: int = 1 << 20
    split_size: int = 0
    split_duration: int = 0
    overwrite: bool = False


@dataclass
class _Topic:
    name: str
    msgtype: str
    qos: list[QosProfile]
    count: int = 0
    channel_id: int = -1        # in the current file
    definition: str | None = None   # schema text as given (a recovered bag's own); else built
    hash: str | None = None         # RIHS01 hash as given; else from the interface package

    def type_hash(self) -> str:
        return type_hash(self.msgtype) if self.hash is None else self.hash


@dataclass
class _File:
    path: Path
    start: int = 2**63 - 1
    end: int = 0
    count: int = 0


class BagWriter:
    """Write a rosbag2 MCAP bag directory; messages are serialized CDR bytes, written as given.

    Usage::

        w = BagWriter(Path('run1'), WriterOptions())
        w.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [QosProfile(depth=1000)])
        w.write('/joint_states', cdr_bytes, log_time_ns)
        w.set_custom({'controller_type': 'tsmc'})
        w.close()

    A topic may be added at any time before its first message (as rosbag2 does on discovery).
    ``close`` writes the ``rosbag2`` and ``tsmc_ros`` metadata records, the MCAP summary and footer,
    then ``metadata.yaml`` (atomically, via a temporary file).
    """

    def __init__(self, path: Path, options: WriterOptions = WriterOptions()) -> None:
        if options.compression not in _COMPRESSION:
            raise BagError(f'compression must be one of {sorted(_COMPRESSION)}, '
                           f'not {options.compression!r}')
        if options.chunk_size <= 0 or options.split_size < 0 or options.split_duration < 0:
            raise BagError(f'chunk_size must be > 0 and split sizes >= 0: {options}')
        self.path = Path(path)
        self.options = options
        if self.path.exists():
            if not options.overwrite and (self.path.is_file() or any(self.path.iterdir())):
                raise BagError(f'{self.path} exists; choose another output or set overwrite:=true')
            if self.path.is_dir():
                for p in self.path.iterdir():
                    if p.name == 'metadata.yaml' or p.suffix in ('.mcap', '.tmp'):
                        p.unlink()
            elif options.overwrite:
                self.path.unlink()
        self.path.mkdir(parents=True, exist_ok=True)
        self.topics: dict[str, _Topic] = {}
        self.files: list[_File] = []
        self.custom: dict[str, str] = {}
        self._schemas: dict[str, tuple[str, int]] = {}   # msgtype -> (definition, schema id)
        self._defs: dict[str, str] = {}
        self._writer: Any = None
        self._stream: Any = None
        self._bytes_at_open = 0
        self.closed = False
        self._open_file()

    # -- files ---------------------------------------------------------------------------------
    def _open_file(self) -> None:
        from tsmc_ros.io.mcap_writer import ZSTD_LEVEL_RECORDER, McapWriter

        comp = {'zstd': 'zstd', 'lz4': 'lz4', 'none': ''}[self.options.compression]
        f = _File(self.path / f'{self.path.name}_{len(self.files)}.mcap')
        self._stream = open(f.path, 'wb')
        self._writer = McapWriter(self._stream, chunk_size=self.options.chunk_size,
                                  compression=comp, zstd_level=ZSTD_LEVEL_RECORDER)
        self._writer.start(profile=PROFILE, library='tsmc_ros')
        self.files.append(f)
        self._schemas = {}
        for t in self.topics.values():   # every file of a split bag declares every topic
            self._register(t)

    def _register(self, t: _Topic) -> None:
        if t.msgtype not in self._defs:
            self._defs[t.msgtype] = t.definition if t.definition is not None else \
                message_definition(t.msgtype)
        if t.msgtype not in self._schemas:
            sid = self._writer.register_schema(t.msgtype, SCHEMA_ENCODING,
                                               self._defs[t.msgtype].encode())
            self._schemas[t.msgtype] = (self._defs[t.msgtype], sid)
        t.channel_id = self._writer.register_channel(
            t.name, MESSAGE_ENCODING, self._schemas[t.msgtype][1],
            {'offered_qos_profiles': qos_yaml(t.qos), 'topic_type_hash': t.type_hash()})

    def _finish_file(self) -> None:
        self._writer.add_metadata(ROSBAG2_RECORD, {'serialized_metadata': self._info_yaml()})
        self._writer.add_metadata(TSMC_RECORD, dict(self.custom))
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()

    # -- public ------------------------------------------------------------------------------
    def add_topic(self, name: str, msgtype: str, qos: Sequence[QosProfile] = (),
                  definition: str | None = None, type_hash: str | None = None) -> None:
        """Declare a topic; its MCAP channel is created now (``qos`` = the offered profiles of
        the publishers, the same list goes to metadata.yaml). ``definition`` and ``type_hash``
        default to the installed interface package's; a copied bag passes its own, so that
        it needs no interface package and keeps what was recorded."""
        if self.closed:
            raise BagError('bag is closed')
        if name in self.topics:
            raise BagError(f'topic {name} added twice')
        _split_type(msgtype)
        t = _Topic(name, msgtype, list(qos), definition=definition, hash=type_hash)
        self._register(t)
        self.topics[name] = t

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int | None = None,
              sequence: int = 0) -> None:
        """Append one serialized message (``log_time``, ``publish_time`` in ns)."""
        t = self.topics.get(topic)
        if t is None:
            raise BagError(f'topic {topic} was not added to the bag')
        f = self.files[-1]
        o = self.options
        if f.count and ((o.split_size and self._stream.tell() >= o.split_size) or
                        (o.split_duration and log_time - f.start >= o.split_duration)):
            self._finish_file()
            self._open_file()
            f = self.files[-1]
        if t.channel_id < 0:
            self._register(t)
        self._writer.add_message(t.channel_id, log_time, data,
                                 log_time if publish_time is None else publish_time,
                                 sequence & 0xFFFFFFFF)
        t.count += 1
        f.count += 1
        f.start = min(f.start, log_time)
        f.end = max(f.end, log_time)

    def write_many(self, entries: list[tuple[int, str, bytes]]) -> None:
        """:meth:`write` of each ``(log_time, topic, data)`` in turn (the same bytes). Without
        splitting, the topics are counted and the file's bounds taken once per batch and
        :meth:`McapWriter.add_messages` writes it in one loop (the recorder's path)."""
        o = self.options
        if o.split_size or o.split_duration:
            for log_time, topic, data in entries:
                self.write(topic, data, log_time)
            return
        if not entries:
            return
        tops, f = self.topics, self.files[-1]
        counts = Counter(map(itemgetter(1), entries))
        if not counts.keys() <= tops.keys():
            # write what comes before the first unknown topic, then refuse it
            first = next(i for i, e in enumerate(entries) if e[1] not in tops)
            self.write_many(entries[:first])
            raise BagError(f'topic {entries[first][1]} was not added to the bag')
        ids: dict[str, int] = {}
        for name, k in counts.items():
            t = tops[name]
            if t.channel_id < 0:
                self._register(t)
            ids[name] = t.channel_id
            t.count += k
        times = list(map(itemgetter(0), entries))
        self._writer.add_messages(entries, ids)
        f.count += len(entries)
        f.start = min(f.start, min(times))
        f.end = max(f.end, max(times))

    def set_custom(self, data: dict[str, Any]) -> None:
        """Run description: stored as ``custom_data`` in metadata.yaml and as the ``tsmc_ros``
        MCAP metadata record (values converted to strings; dicts/lists as JSON)."""
        for k, v in data.items():
            self.custom[str(k)] = v if isinstance(v, str) else json.dumps(v, sort_keys=True)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def bytes_written(self) -> int:
        """Bytes in finished files plus the current file position."""
        done = sum(f.path.stat().st_size for f in self.files[:-1])
        return done + (0 if self.closed else int(self._stream.tell()))

    def _info(self) -> dict[str, Any]:
        start = min((f.start for f in self.files if f.count), default=0)
        end = max((f.end for f in self.files if f.count), default=0)
        return {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': max(0, end - start)},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': self.message_count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': t.name, 'type': t.msgtype,
                                    'serialization_format': MESSAGE_ENCODING,
                                    'offered_qos_profiles': [q.as_dict() for q in t.qos],
                                    'type_description_hash': t.type_hash()},
                 'message_count': t.count}
                for t in self.topics.values()],
            'compression_format': '',    # chunk compression is storage-level, as rosbag2 does
            'compression_mode': '',
            'relative_file_paths': [f.path.name for f in self.files],
            'files': [{'path': f.path.name,
                       'starting_time': {'nanoseconds_since_epoch': f.start if f.count else 0},
                       'duration': {'nanoseconds': max(0, f.end - f.start) if f.count else 0},
                       'message_count': f.count} for f in self.files],
            'custom_data': dict(self.custom),
            'ros_distro': 'jazzy',
        }

    def _info_yaml(self) -> str:
        return yaml.safe_dump(self._info(), default_flow_style=False, sort_keys=False)

    def close(self) -> None:
        """Finish the MCAP file (metadata records, summary, footer) and write metadata.yaml."""
        if self.closed:
            return
        self._finish_file()
        self.closed = True
        text = yaml.safe_dump({'rosbag2_bagfile_information': self._info()},
                              default_flow_style=False, sort_keys=False)
        tmp = self.path / 'metadata.yaml.tmp'
        tmp.write_text(text)
        tmp.replace(self.path / 'metadata.yaml')

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------------
# CDR decoding of sensor_msgs/msg/JointState

@dataclass
class JointStateSeries:
    """One JointState topic as arrays, sorted by header stamp, equal stamps de-duplicated.

    ``stamp_ns`` (N,) int64; ``t`` (N,) s = ``stamp_ns * 1e-9``; ``position``, ``velocity``,
    ``effort`` (N, n) float64, or shape (N, 0) where the messages carry none; ``names`` joint order.
    ``duplicates``: samples dropped because their stamp equalled the previous one (lockstep
    re-publish); ``log_time_ns`` (N,) int64 MCAP log times of the kept samples.
    """

    topic: str
    names: tuple[str, ...]
    stamp_ns: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    log_time_ns: np.ndarray
    duplicates: int = 0

    @property
    def t(self) -> np.ndarray:
        return self.stamp_ns * 1e-9

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


def _layout(buf: bytes) -> tuple[str, str, list[str], list[tuple[int, int]]]:
    """Byte order, frame_id, names and (offset, count) of position, velocity, effort of one CDR
    JointState; BagError if malformed."""
    try:
        lay = cdr.layout(buf)
    except MessageError as exc:
        raise BagError(f'malformed JointState CDR: {exc}') from exc
    return lay.endian, lay.frame_id, list(lay.names), list(lay.fields)


def decode_joint_state(data: bytes | memoryview) -> tuple[int, str, list[str], np.ndarray,
                                                          np.ndarray, np.ndarray]:
    """Decode a CDR ``sensor_msgs/msg/JointState``.

    Returns ``(stamp_ns, frame_id, names, position, velocity, effort)``; arrays float64 (k,).
    Raises :class:`BagError` on a malformed buffer.
    """
    try:
        m = cdr.decode_joint_state(data)
    except MessageError as exc:
        raise BagError(f'malformed JointState CDR: {exc}') from exc
    return (m.stamp_ns, m.frame_id, list(m.names), np.array(m.position, dtype=np.float64),
            np.array(m.velocity, dtype=np.float64), np.array(m.effort, dtype=np.float64))


#: Little-endian plain CDR of a JointState, byte-identical to Fast DDS's (for synthetic bags;
#: rclpy's in-process ``serialize_message`` appends padding bytes that ``rosbags`` rejects).
encode_joint_state = cdr.encode_joint_state
header_stamp_ns = cdr.header_stamp_ns


# --------------------------------------------------------------------------------------------
# reader

@dataclass
class RawMessage:
    topic: str
    msgtype: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


@dataclass
class RecoveredFile:
    """A bag file that was not closed (no summary, no footer: its recorder was killed), read as
    far as its records are whole. ``end`` is the byte offset where the readable part ends (the
    end of the last complete record), ``size`` the file's size; ``messages`` were recovered;
    ``stopped`` says why reading stopped there; ``data_complete`` means that the data section
    ended (only the summary and footer are missing, nothing was lost)."""

    path: Path
    messages: int
    end: int
    size: int
    stopped: str
    data_complete: bool = False

    def describe(self) -> str:
        """One line for the user: what was recovered and what is lost."""
        if self.data_complete:
            return (f'{self.path} was not closed (killed while closing?): its data is complete, '
                    f'{self.messages} messages; only the index at its end is missing')
        lost = 'the tail after the last complete chunk is lost'
        if self.stopped.startswith('corrupt'):
            lost = f'reading stopped at a {self.stopped}; the rest is lost'
        return (f'{self.path} was not closed (recorder killed?): recovered {self.messages} '
                f'messages up to byte {self.end} of {self.size}; {lost}')


@dataclass
class BagInfo:
    """What a bag holds: ``topics`` {name: type}, ``counts`` {name: messages}, ``custom`` (the
    ``tsmc_ros`` record, strings), ``qos`` {name: offered QoS dicts}, ``files``.

    ``recovery`` lists the files that were not closed (see :class:`RecoveredFile`): their counts
    are the messages actually recovered, and every reader of this module returns those.
    ``definitions`` and ``type_hashes`` {name: text} are the channels' schema data and
    ``topic_type_hash`` (what a copy of the bag needs to declare the same topics)."""

    path: Path
    files: list[Path]
    topics: dict[str, str]
    counts: dict[str, int]
    qos: dict[str, list[dict[str, Any]]]
    custom: dict[str, str] = field(default_factory=dict)
    recovery: list[RecoveredFile] = field(default_factory=list)
    definitions: dict[str, str] = field(default_factory=dict)
    type_hashes: dict[str, str] = field(default_factory=dict)

    @property
    def run_name(self) -> str:
        """``controller_type`` of the run, else ``run_name``, else the bag directory name."""
        return (self.custom.get('controller_type') or self.custom.get('run_name')
                or (self.path.name if self.path.is_dir() else self.path.stem))

    @property
    def recovered(self) -> bool:
        """True if some file was not closed and was read only up to its last complete record."""
        return bool(self.recovery)

    def warnings(self) -> list[str]:
        """One line per file that was not closed (empty for a complete bag)."""
        return [r.describe() for r in self.recovery]


def bag_files(path: Path) -> list[Path]:
    """The MCAP files of a bag directory (order of metadata.yaml) or ``[path]`` for a file."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'no bag at {path}: nothing there; give a bag directory or .mcap file')
    if path.is_file():
        return [path]
    meta = path / 'metadata.yaml'
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
            files = [path / Path(p).name for p in info['relative_file_paths']]
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            why = ' '.join(str(exc).split())      # YAML errors span lines: keep the error one line
            raise BagError(f'{meta}: not a rosbag2 metadata file ({why}); move it away to read '
                           'the .mcap files without it') from exc
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise BagError(f'{path}: files listed in metadata.yaml are missing: {missing}')
        return files
    files = sorted(path.glob('*.mcap'), key=lambda p: _split_index(p))
    if not files:
        raise BagError(f'{path} holds no metadata.yaml and no .mcap file: not a bag; give the '
                       'bag directory the recorder wrote (or one of its .mcap files)')
    return files


def _split_index(p: Path) -> tuple[int, str]:
    m = re.search(r'_(\d+)$', p.stem)
    return (int(m.group(1)) if m else 0, p.name)


def _corrupt(f: Path, exc: BaseException) -> BagError:
    """A closed file whose records do not decode: nothing here can repair it."""
    why = ' '.join(f'{type(exc).__name__}: {exc}'.split())
    return BagError(f'{f} is corrupt ({why}): the file was damaged after it was written; copy '
                    'it again from where it was recorded, or record the run again')


def _check_file(f: Path) -> bool:
    """True for a closed MCAP file (footer and trailing magic), False for one that was not
    closed (read by :func:`_scan`); BagError for a file that is no MCAP at all."""
    size = f.stat().st_size
    if size == 0:
        return False             # a killed recorder's buffered first bytes: see _bag_scans
    with open(f, 'rb') as fh:
        head = fh.read(8)
        fh.seek(max(0, size - 8))
        tail = fh.read(8)
    if head != MCAP_MAGIC[:len(head)]:
        raise BagError(f'{f} is not an MCAP file (bad magic): give a rosbag2 MCAP bag (the '
                       'directory the recorder wrote, or its .mcap file)')
    return size >= 16 and tail == MCAP_MAGIC


def _reader(fh: Any) -> Any:
    from mcap.reader import make_reader
    return make_reader(fh, validate_crcs=True)    # a damaged chunk fails, is not read as data


# --------------------------------------------------------------------------------------------
# files that were not closed: read record by record as far as the records are whole

_REC_HEAD = struct.Struct('<BQ')       # opcode, record length
_CHANNEL_ID = struct.Struct('<H')      # first field of a message record
_MESSAGE_TIMES = struct.Struct('<IQQ')  # then sequence, log time, publish time; then the data


@dataclass
class _Scan:
    """What the complete records of a file that was not closed hold."""

    size: int
    end: int = 0                                        # end of the last complete record
    profile: str | None = None                          # None: no complete header record
    schemas: dict[int, Any] = field(default_factory=dict)      # mcap Schema records
    channels: dict[int, Any] = field(default_factory=dict)     # mcap Channel records
    chunks: list[int] = field(default_factory=list)     # start offsets of the complete chunks
    counts: dict[int, int] = field(default_factory=dict)       # channel id -> messages
    messages: int = 0
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    stopped: str = ''
    data_complete: bool = False


def _chunk_records(chunk: Any) -> tuple[bytes, list[tuple[int, int, int]]]:
    """A complete chunk's decompressed records and (opcode, body offset, body length) of each;
    raises on a chunk that does not decompress to its size and CRC (a torn or damaged write)."""
    data = _decompress(chunk.compression, chunk.data, chunk.uncompressed_size)
    if len(data) != chunk.uncompressed_size:
        raise BagError(f'decompresses to {len(data)} bytes, not {chunk.uncompressed_size}')
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise BagError('CRC mismatch')
    out = []
    off, end = 0, len(data)
    unpack = _REC_HEAD.unpack_from
    while off < end:
        if off + 9 > end:
            raise BagError(f'record header cut at {off} of {end}')
        op, ln = unpack(data, off)
        if off + 9 + ln > end:
            raise BagError(f'record at {off} runs past the chunk end')
        out.append((op, off + 9, ln))
        off += 9 + ln
    return data, out


def _walk(f: Path, collect: bool | set[str] = False
          ) -> tuple[_Scan, list[tuple[int, int, RawMessage]]]:
    """Read a file that was not closed as ``mcap recover`` does: every complete record up to
    the first one that cannot be read whole. A chunk counts only if it is complete and decodes
    (it is dropped whole otherwise: a cut chunk cannot be trusted in part). With ``collect``
    (True = every topic, or a set of topics), the messages too, as (log time, file order,
    RawMessage). Records are framed here (the length is checked against the file size before a
    record is parsed) and parsed with mcap's record classes: mcap's StreamReader would hand a cut
    chunk over as a short one."""
    import mmap
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap.records import Channel, Chunk, Header, Metadata, Schema

    def rd(body: bytes) -> Any:
        return ReadDataStream(io.BytesIO(body))

    size = f.stat().st_size
    sc = _Scan(size)
    msgs: list[tuple[int, int, RawMessage]] = []
    if size < 8:
        sc.stopped = 'the file ends inside the MCAP magic' if size else 'the file is empty'
        return sc, msgs
    sc.end = 8
    with open(f, 'rb') as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        off = 8
        order = 0

        def message(buf: Any, at: int, ln: int, schemas: dict[int, Any],
                    channels: dict[int, Any], counts: dict[int, int],
                    out: list[tuple[int, int, RawMessage]]) -> None:
            nonlocal order
            if ln < 22:
                raise BagError(f'message record of {ln} bytes')
            (cid,) = _CHANNEL_ID.unpack_from(buf, at)
            if cid not in channels:
                raise BagError(f'message on channel {cid}, which was never declared')
            counts[cid] = counts.get(cid, 0) + 1
            if collect is False:                    # counting only: the id is enough
                return
            ch = channels[cid]
            if collect is True or ch.topic in collect:   # type: ignore[operator]
                seq, log, pub = _MESSAGE_TIMES.unpack_from(buf, at + 2)
                sch = schemas.get(ch.schema_id)
                out.append((log, order, RawMessage(ch.topic, sch.name if sch else '', log, pub,
                                                   seq, bytes(buf[at + 22:at + ln]))))
                order += 1

        while True:
            if off + 9 > size:
                sc.stopped = 'end of file' if off == size else f'record cut at byte {off}'
                break
            op, ln = _REC_HEAD.unpack_from(mm, off)
            if off + 9 + ln > size:
                sc.stopped = f'record cut at byte {off}'
                break
            body = mm[off + 9:off + 9 + ln]
            what = Opcode(op).name.lower() if op in Opcode._value2member_map_ else f'op {op}'
            try:
                if sc.profile is None and op != Opcode.HEADER:
                    raise BagError('the first record is no header')
                if op == Opcode.HEADER:
                    sc.profile = Header.read(rd(body)).profile
                elif op == Opcode.SCHEMA:
                    s = Schema.read(rd(body))
                    sc.schemas[s.id] = s
                elif op == Opcode.CHANNEL:
                    c = Channel.read(rd(body))
                    sc.channels[c.id] = c
                elif op == Opcode.MESSAGE:
                    message(body, 0, ln, sc.schemas, sc.channels, sc.counts, msgs)
                    sc.messages += 1
                elif op == Opcode.CHUNK:
                    # apply a chunk's records only once all of them have been read
                    schemas, channels = dict(sc.schemas), dict(sc.channels)
                    counts: dict[int, int] = {}
                    got: list[tuple[int, int, RawMessage]] = []
                    n0 = order
                    try:
                        data, recs = _chunk_records(Chunk.read(rd(body)))
                        for cop, at, cln in recs:
                            if cop == Opcode.MESSAGE:
                                message(data, at, cln, schemas, channels, counts, got)
                            elif cop == Opcode.SCHEMA:
                                s = Schema.read(rd(data[at:at + cln]))
                                schemas[s.id] = s
                            elif cop == Opcode.CHANNEL:
                                c = Channel.read(rd(data[at:at + cln]))
                                channels[c.id] = c
                    except Exception:
                        order = n0
                        raise
                    sc.schemas, sc.channels = schemas, channels
                    for cid, n in counts.items():
                        sc.counts[cid] = sc.counts.get(cid, 0) + n
                    sc.messages += sum(counts.values())
                    sc.chunks.append(off)
                    msgs.extend(got)
                elif op == Opcode.METADATA:
                    md = Metadata.read(rd(body))
                    sc.metadata.append((md.name, dict(md.metadata)))
                elif op in (Opcode.DATA_END, Opcode.FOOTER):
                    sc.data_complete = True
                    sc.end = off + 9 + ln
                    break
                # message indexes, attachments, unknown records: nothing to read from them
            except Exception as exc:
                why = ' '.join(str(exc).split())
                sc.stopped = f'corrupt {what} record at byte {off} ({why})'
                break
            off += 9 + ln
            sc.end = off
    return sc, msgs


_SCANS: dict[tuple[str, int, int], _Scan] = {}
_SCANS_LOCK = threading.Lock()      # campaign and bench threads may read bags at once


def _scan(f: Path) -> _Scan:
    """:func:`_walk` without the messages, cached per file state (every reader of a bag calls
    it, and the tools call several readers)."""
    st = f.stat()
    key = (str(f.resolve()), st.st_size, st.st_mtime_ns)
    with _SCANS_LOCK:
        got = _SCANS.get(key)
    if got is None:
        got = _walk(f)[0]
        with _SCANS_LOCK:
            while len(_SCANS) >= 8:
                _SCANS.pop(next(iter(_SCANS)))
            _SCANS[key] = got
    return got


def _nothing_to_recover(f: Path, sc: _Scan) -> BagError:
    if sc.size == 0:
        return BagError(f'{f} is empty (0 bytes): the recording never started or its recorder '
                        'was killed before writing; nothing to recover, record the run again')
    if sc.stopped.startswith('corrupt'):
        return BagError(f'{f} was not closed and holds no readable message: {sc.stopped}; '
                        'nothing to recover, record the run again')
    return BagError(f'{f} is truncated (no MCAP footer, {sc.size} bytes) and holds no complete '
                    'chunk of messages: its recorder was killed before writing one; nothing to '
                    'recover, record the run again')


def _bag_scans(path: Path) -> tuple[list[Path], dict[Path, _Scan]]:
    """The files of a bag, and a :class:`_Scan` for each one that was not closed. A file that
    is not closed and recovers nothing (0 bytes: a killed recorder's first bytes sat in its
    write buffer) is an error only when the whole bag then holds nothing: a split bag's last
    file may be just that."""
    files = bag_files(Path(path))
    scans = {f: _scan(f) for f in files if not _check_file(f)}
    for f, sc in scans.items():
        if sc.profile is not None and sc.profile != PROFILE:
            raise BagError(f'{f}: MCAP profile {sc.profile!r}, not ros2: not a ROS 2 bag')
    if scans and all(sc.messages == 0 for sc in scans.values()) and len(scans) == len(files):
        f = files[0]
        raise _nothing_to_recover(f, scans[f])
    return files, scans


def _recovered(f: Path, sc: _Scan) -> RecoveredFile:
    return RecoveredFile(f, sc.messages, sc.end, sc.size, sc.stopped, sc.data_complete)


def read_info(path: Path) -> BagInfo:
    """Topics, counts, QoS and the ``tsmc_ros`` metadata of a bag (directory or .mcap file).

    A file that was not closed (no footer: its recorder was killed) is read up to its last
    complete record; its counts are the messages recovered, and ``recovery`` says so."""
    path = Path(path)
    files, scans = _bag_scans(path)
    topics: dict[str, str] = {}
    counts: dict[str, int] = {}
    qos: dict[str, list[dict[str, Any]]] = {}
    custom: dict[str, str] = {}
    recovery: list[RecoveredFile] = []
    definitions: dict[str, str] = {}
    hashes: dict[str, str] = {}

    def channel(ch: Any, sch: Any, n: int) -> None:
        topics[ch.topic] = sch.name if sch else ''
        counts[ch.topic] = counts.get(ch.topic, 0) + n
        q = ch.metadata.get('offered_qos_profiles', '')
        qos[ch.topic] = yaml.safe_load(q) or [] if q else []
        definitions[ch.topic] = bytes(sch.data).decode('utf-8', 'replace') if sch else ''
        hashes[ch.topic] = ch.metadata.get('topic_type_hash', '')

    for f in files:
        sc = scans.get(f)
        if sc is not None:
            for cid, ch in sc.channels.items():
                channel(ch, sc.schemas.get(ch.schema_id), sc.counts.get(cid, 0))
            for name, md in sc.metadata:
                if name == TSMC_RECORD:
                    custom.update(md)
            recovery.append(_recovered(f, sc))
            continue
        try:
            with open(f, 'rb') as fh:
                r = _reader(fh)
                if r.get_header().profile != PROFILE:
                    raise BagError(f'{f}: MCAP profile {r.get_header().profile!r}, not ros2: '
                                   'not a ROS 2 bag')
                s = r.get_summary()
                if s is None:
                    raise BagError(f'{f} has no summary section: written without one; '
                                   '`tsmc recover` rewrites it with one')
                for cid, ch in s.channels.items():
                    channel(ch, s.schemas.get(ch.schema_id),
                            s.statistics.channel_message_counts.get(cid, 0) if s.statistics
                            else 0)
                for m in r.iter_metadata():
                    if m.name == TSMC_RECORD:
                        custom.update(m.metadata)
        except BagError:
            raise
        except Exception as exc:  # mcap raises plain exceptions for corrupt records
            raise _corrupt(f, exc) from exc
    return BagInfo(path, files, topics, counts, qos, custom, recovery, definitions, hashes)


def verify(path: Path) -> None:
    """Decompress and CRC-check every chunk of a bag's closed files (read_info reads only their
    summaries); BagError naming the first damaged file. Files that were not closed were
    checked record by record when they were scanned."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk

    files, scans = _bag_scans(Path(path))
    for f in files:
        if f in scans:
            continue
        try:
            with open(f, 'rb') as fh:
                s = _reader(fh).get_summary()
                for ci in sorted(s.chunk_indexes if s else [],
                                 key=lambda c: c.chunk_start_offset):
                    fh.seek(ci.chunk_start_offset)
                    head = fh.read(9)
                    op, ln = _REC_HEAD.unpack(head)
                    if op != _OP_CHUNK or ln + 9 != ci.chunk_length:
                        raise BagError(f'no chunk of {ci.chunk_length} bytes at byte '
                                       f'{ci.chunk_start_offset}')
                    try:
                        _chunk_records(Chunk.read(ReadDataStream(io.BytesIO(fh.read(ln)))))
                    except Exception as exc:
                        raise BagError(f'chunk at byte {ci.chunk_start_offset}: {exc}') from exc
        except Exception as exc:
            raise _corrupt(f, exc) from exc


def iter_raw(path: Path, topics: Iterable[str] | None = None,
             progress: Callable[[int], None] | None = None) -> Iterator[RawMessage]:
    """Serialized messages of a bag in log-time order (file after file); of a file that was
    not closed, those up to its last complete record."""
    want = None if topics is None else set(topics)
    n = 0
    files, scans = _bag_scans(Path(path))
    for f in files:
        if f in scans:
            got = _walk(f, True if want is None else want)[1]
            got.sort(key=lambda x: (x[0], x[1]))        # log time, then file order: as mcap
            for _, _, m in got:
                n += 1
                if progress is not None and n % 10000 == 0:
                    progress(n)
                yield m
            continue
        try:
            with open(f, 'rb') as fh:
                for sch, ch, msg in _reader(fh).iter_messages(topics=want):
                    n += 1
                    if progress is not None and n % 10000 == 0:
                        progress(n)
                    yield RawMessage(ch.topic, sch.name if sch else '', msg.log_time,
                                     msg.publish_time, msg.sequence, msg.data)
        except BagError:
            raise
        except Exception as exc:
            raise _corrupt(f, exc) from exc


def read_joint_states(path: Path, topics: Sequence[str],
                      progress: Callable[[int], None] | None = None, fast: bool = True
                      ) -> dict[str, JointStateSeries]:
    """Decode the JointState ``topics`` of a bag into :class:`JointStateSeries` (topics absent
    from the bag are absent from the result). Samples are ordered by header stamp; a sample whose
    stamp equals an earlier one of the same topic is dropped (lockstep re-publish).

    ``fast`` (default): chunks are decompressed and scanned directly and every topic whose
    messages all share one CDR layout (same names, same array lengths: what the nodes publish)
    is decoded column-wise with numpy, about 10x faster than record-by-record; other topics,
    and bags without chunk indexes, take the record-by-record path. Both give identical arrays.
    """
    info = read_info(path)
    wanted = [t for t in topics if t in info.topics]
    for t in wanted:
        if info.topics[t] != JOINT_STATE:
            raise BagError(f'{path}: topic {t} has type {info.topics[t]}, expected {JOINT_STATE}')
    cols: dict[str, _Columns] = {}
    if fast and wanted:
        cols = _fast_columns(path, wanted, progress)
    slow = [t for t in wanted if t not in cols]
    if slow:
        cols.update(_generic_columns(path, slow, progress))
    out: dict[str, JointStateSeries] = {}
    for t in wanted:
        c = cols[t]
        s = c.stamp_ns
        order = np.argsort(s, kind='stable')
        s = s[order]
        keep = np.ones(len(s), dtype=bool)
        keep[1:] = s[1:] != s[:-1]
        idx = order[keep]
        out[t] = JointStateSeries(t, c.names, s[keep], *(a[idx] if a.shape[0] else a
                                                         for a in c.arrays),
                                  c.log_time_ns[idx], int((~keep).sum()))
    return out


@dataclass
class _Columns:
    """One topic's messages in bag order: stamps, log times, names, (position, velocity,
    effort) each (N, k) float64 (or (0, 0) for a topic without messages)."""

    names: tuple[str, ...]
    stamp_ns: np.ndarray
    log_time_ns: np.ndarray
    arrays: tuple[np.ndarray, np.ndarray, np.ndarray]


def _generic_columns(path: Path, wanted: Sequence[str],
                     progress: Callable[[int], None] | None) -> dict[str, _Columns]:
    """Record-by-record: every message through the mcap reader and decode_joint_state."""
    acc: dict[str, dict[str, list[Any]]] = {
        t: {'s': [], 'l': [], 'p': [], 'v': [], 'e': [], 'names': []} for t in wanted}
    for m in iter_raw(path, wanted, progress):
        stamp, _, names, p, v, e = decode_joint_state(m.data)
        a = acc[m.topic]
        if not a['names']:
            a['names'] = names
        elif names and names != a['names']:
            raise BagError(f'{path}: {m.topic} changes joint names from {a["names"]} to {names}')
        a['s'].append(stamp)
        a['l'].append(m.log_time)
        a['p'].append(p)
        a['v'].append(v)
        a['e'].append(e)
    out: dict[str, _Columns] = {}
    for t, a in acc.items():
        def stack(rows: list[np.ndarray], t: str = t) -> np.ndarray:
            if not rows:
                return np.zeros((0, 0))
            widths = {r.shape[0] for r in rows}
            if len(widths) != 1:
                # field empty in some messages only: keep it only if all agree
                raise BagError(f'{path}: {t} has arrays of varying length {sorted(widths)}')
            return np.vstack(rows) if widths != {0} else np.zeros((len(rows), 0))

        out[t] = _Columns(tuple(a['names']), np.asarray(a['s'], dtype=np.int64),
                          np.asarray(a['l'], dtype=np.int64),
                          (stack(a['p']), stack(a['v']), stack(a['e'])))
    return out


_MSG_HEAD = struct.Struct('<BQH')      # opcode, record length, channel id
_OP_MESSAGE, _OP_CHUNK = 0x05, 0x06


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise BagError(f'unknown chunk compression {compression!r}')


def _fast_columns(path: Path, wanted: Sequence[str],
                  progress: Callable[[int], None] | None) -> dict[str, _Columns]:
    """Column-wise decoding of the ``wanted`` topics that allow it (see read_joint_states);
    topics left out of the result go the generic way."""
    per_file: list[dict[str, _Columns] | None] = []
    n_done = 0
    files, scans = _bag_scans(Path(path))
    for f in files:
        try:
            got = _fast_file(f, wanted, scans.get(f))
        except BagError as exc:
            if f in scans:
                raise
            raise _corrupt(f, exc) from exc
        except Exception as exc:
            raise _corrupt(f, exc) from exc
        per_file.append(got)
        if got is None:
            return {}
        if progress is not None:
            n_new = n_done + sum(len(c.stamp_ns) for c in got.values())
            for m in range(n_done // 10000 + 1, n_new // 10000 + 1):
                progress(m * 10000)
            n_done = n_new
    out: dict[str, _Columns] = {}
    for t in wanted:
        parts = [p[t] for p in per_file if p is not None and t in p]
        if len(parts) != len(per_file):
            continue
        nonempty = [c for c in parts if len(c.stamp_ns)]
        if not nonempty:
            out[t] = parts[0]
            continue
        if len({c.names for c in nonempty}) != 1 or \
                len({tuple(a.shape[1] for a in c.arrays) for c in nonempty}) != 1:
            continue     # layout changes between files: the generic path decides
        out[t] = _Columns(nonempty[0].names,
                          np.concatenate([c.stamp_ns for c in nonempty]),
                          np.concatenate([c.log_time_ns for c in nonempty]),
                          tuple(np.concatenate([c.arrays[i] for c in nonempty])  # type: ignore
                                for i in range(3)))
    return out


def _fast_file(f: Path, wanted: Sequence[str], scan: _Scan | None = None
               ) -> dict[str, _Columns] | None:
    """Columns of one MCAP file, or None when it cannot be read chunk-wise (no summary, no
    chunk indexes, or messages outside chunks). A file that was not closed comes with its
    ``scan``, whose complete chunks stand in for the chunk indexes of the summary."""
    if scan is not None:
        raw = f.read_bytes()
        channels, expected = scan.channels, scan.messages
        chunk_offsets = list(scan.chunks)
    else:
        with open(f, 'rb') as fh:
            r = _reader(fh)
            s = r.get_summary()
            raw = f.read_bytes()
        if s is None or not s.chunk_indexes or s.statistics is None:
            return None
        channels, expected = s.channels, s.statistics.message_count
        chunk_offsets = sorted(ci.chunk_start_offset for ci in s.chunk_indexes)
    chan = {cid: ch.topic for cid, ch in channels.items() if ch.topic in wanted}
    # Decompress every chunk into one buffer; message offsets are then global.
    parts: list[bytes] = []
    base = 0
    offsets: dict[int, list[int]] = {cid: [] for cid in chan}
    total = 0
    unpack = _MSG_HEAD.unpack_from
    for chunk_start in chunk_offsets:
        o = chunk_start
        if raw[o] != _OP_CHUNK:
            return None
        o += 9 + 8 + 8                          # opcode, length, start and end time
        usize, crc = struct.unpack_from('<QI', raw, o)
        o += 8 + 4                              # uncompressed size, crc
        (clen,) = struct.unpack_from('<I', raw, o)
        comp = raw[o + 4:o + 4 + clen].decode()
        o += 4 + clen
        (rlen,) = struct.unpack_from('<Q', raw, o)
        o += 8
        data = _decompress(comp, raw[o:o + rlen], usize)
        if len(data) != usize:
            raise BagError(f'chunk at byte {chunk_start} decompresses to {len(data)} bytes, '
                           f'expected {usize}')
        if crc and zlib.crc32(data) != crc:     # ~5 % of the read time: no silent garbage
            raise BagError(f'chunk at byte {chunk_start}: CRC mismatch')
        off, end = 0, len(data)
        while off < end:
            op, ln, cid = unpack(data, off)
            if op == _OP_MESSAGE:
                total += 1
                lst = offsets.get(cid)
                if lst is not None:
                    lst.append(base + off)
            off += 9 + ln
        parts.append(data)
        base += end
    if total != expected:
        return None                             # messages outside chunks: generic path
    buf = np.frombuffer(b''.join(parts), dtype=np.uint8)
    out: dict[str, _Columns] = {}
    for cid, topic in chan.items():
        starts = np.asarray(offsets[cid], dtype=np.int64)
        if topic in out:
            return None                         # two channels for one topic: generic path
        if not len(starts):
            out[topic] = _Columns((), np.zeros(0, np.int64), np.zeros(0, np.int64),
                                  (np.zeros((0, 0)),) * 3)   # type: ignore[arg-type]
            continue
        cols = _decode_columns(buf, starts)
        if cols is None:
            return _drop(out, chan, topic, buf, offsets)
        out[topic] = cols
    return out


def _drop(out: dict[str, _Columns], chan: dict[int, str], failed: str, buf: np.ndarray,
          offsets: dict[int, list[int]]) -> dict[str, _Columns]:
    """Finish the per-file result leaving out ``failed`` (and any other irregular topic)."""
    for cid, topic in chan.items():
        if topic in out or topic == failed:
            continue
        starts = np.asarray(offsets[cid], dtype=np.int64)
        if not len(starts):
            out[topic] = _Columns((), np.zeros(0, np.int64), np.zeros(0, np.int64),
                                  (np.zeros((0, 0)),) * 3)   # type: ignore[arg-type]
            continue
        cols = _decode_columns(buf, starts)
        if cols is not None:
            out[topic] = cols
    return out


def _gather(buf: np.ndarray, starts: np.ndarray, width: int) -> np.ndarray:
    """(N, width) uint8: ``width`` bytes from each start offset: rows of a sliding-window view
    of ``buf``, picked in C. (A join of N memoryview slices made one Python object per
    message and grew faster than N: 0.2 s for 25 s of 1 kHz, 195 s for 2500 s; an (N, width)
    index array is 8x the output.)"""
    from numpy.lib.stride_tricks import sliding_window_view
    return sliding_window_view(buf, width)[starts]


def _decode_columns(buf: np.ndarray, rec: np.ndarray) -> _Columns | None:
    """Decode the JointState message records starting at ``rec`` column-wise, or None if they
    do not all share the first message's layout. Records are ordered by log time (stable in
    file order), as the mcap reader yields them."""
    head = _gather(buf, rec, 31)
    lens = head[:, 1:9].copy().view('<u8')[:, 0]
    if (lens != lens[0]).any():
        return None
    log = head[:, 15:23].copy().view('<u8')[:, 0].astype(np.int64)
    order = np.argsort(log, kind='stable')
    rec, log = rec[order], log[order]
    width = int(lens[0]) - 22                   # channel id, sequence, two times
    start = rec + 31
    first = bytes(buf[start[0]:start[0] + width])
    try:
        e, _, names, fields = _layout(first)
    except BagError:
        return None
    m = _gather(buf, start, width)
    fixed = np.ones(width, dtype=bool)
    fixed[4:12] = False                         # header stamp
    for off, cnt in fields:
        fixed[off:off + 8 * cnt] = False        # array values
    # names or lengths differ somewhere: any fixed byte unlike the first message's (XOR over
    # whole rows in blocks; column fancy indexing m[:, fixed] was 10x slower and grew faster)
    keep = np.where(fixed, 0xFF, 0).astype(np.uint8)
    if any(((m[i:i + 65536] ^ m[0]) & keep).any() for i in range(0, len(m), 65536)):
        return None
    sec = m[:, 4:8].copy().view(e + 'i4')[:, 0].astype(np.int64)
    nsec = m[:, 8:12].copy().view(e + 'u4')[:, 0].astype(np.int64)
    arrays = tuple(m[:, off:off + 8 * cnt].copy().view(e + 'f8').astype(np.float64)
                   for off, cnt in fields)
    return _Columns(tuple(names), sec * 10**9 + nsec, log, arrays)  # type: ignore[arg-type]
