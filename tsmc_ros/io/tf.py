"""What a viewer needs to show the arm: ``/robot_description`` and ``/tf`` as CDR bytes (pure).

No rclpy, no message packages (``tf2_msgs`` has no PyPI wheel): the bytes are plain little-endian
CDR, laid out as Fast DDS writes them, so the recorder and the in-process bag writer store them,
the driver publishes them where ``tf2_msgs`` exists, and any reader decodes them.

* ``/robot_description``: ``std_msgs/msg/String``, the simulated URDF, once (transient local);
* ``/tf``: ``tf2_msgs/msg/TFMessage``, one ``geometry_msgs/TransformStamped`` per moving joint
  per sample (parent link -> child link), stamped with the sample's stamp, from
  :func:`sim_driver.kinematics.link_transforms` (the one source of the arm's poses; the
  recorder's 1 kHz path, :meth:`ArmTf.tf`, writes its product out and gives the same bytes);
* ``/tf_static``: the fixed joints (the tool flange), once (transient local).

TFMessage wire layout (XCDR1, offsets aligned relative to the end of the 4-byte header)::

    uint32 count; count x [int32 sec, uint32 nanosec, string frame_id, string child_frame_id,
                           (align 8) 3 float64 translation, 4 float64 rotation (x, y, z, w)]

With fixed frame names the layout is fixed, so one precompiled :class:`struct.Struct` packs a
whole message (what the 1 kHz recorder path needs).
"""
from __future__ import annotations

import struct
from collections.abc import Sequence
from math import cos, sin
from pathlib import Path
from typing import Any

from sim_driver.kinematics import (Chain, LinkTransform, read_urdf,
                                   static_transforms)
from tsmc_ros.io.cdr import CDR_LE, JointStateDecoder
from tsmc_ros.errors import MessageError, ParameterError

TF = '/tf'
TF_STATIC = '/tf_static'
ROBOT_DESCRIPTION = '/robot_description'
TF_MESSAGE = 'tf2_msgs/msg/TFMessage'
STRING = 'std_msgs/msg/String'

#: ``tf2_msgs/msg/TFMessage.msg`` of ROS 2 Jazzy (ros2/geometry2, branch jazzy), byte for byte.
TF_MESSAGE_MSG = 'geometry_msgs/TransformStamped[] transforms\n'
#: Its RIHS01 type hash (Jazzy): SHA-256 of the type description rosidl builds from that file and
#: geometry_msgs' descriptions; the test recomputes it with rosidl_generator_type_description.
TF_MESSAGE_HASH = 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'


class _Packer:
    """Builds a struct format for one CDR message with fixed strings, tracking alignment."""

    def __init__(self) -> None:
        self.fmt = ['<4s']
        self.off = 0                  # relative to the end of the encapsulation header
        self.fixed: list[bytes] = []

    def align(self, n: int) -> None:
        pad = -self.off % n
        if pad:
            self.fmt.append(f'{pad}x')
            self.off += pad

    def uint32_const(self, v: int) -> None:
        self.align(4)
        self.fmt.append('4s')
        self.fixed.append(struct.pack('<I', v))
        self.off += 4

    def string(self, s: str) -> None:
        b = s.encode() + b'\x00'
        self.align(4)
        blob = struct.pack('<I', len(b)) + b
        self.fmt.append(f'{len(blob)}s')
        self.fixed.append(blob)
        self.off += len(blob)

    def stamp(self) -> None:
        """builtin_interfaces/Time: int32 sec, uint32 nanosec."""
        self.align(4)
        self.fmt.append('iI')
        self.off += 8

    def values(self, code: str, n: int, size: int) -> None:
        self.align(size)
        self.fmt.append(f'{n}{code}')
        self.off += n * size


def encode_string(text: str) -> bytes:
    """CDR of ``std_msgs/msg/String``."""
    b = text.encode() + b'\x00'
    return CDR_LE + struct.pack('<I', len(b)) + b


class TfEncoder:
    """CDR of ``tf2_msgs/msg/TFMessage`` for a fixed list of (parent, child) frame pairs."""

    def __init__(self, frames: Sequence[tuple[str, str]]) -> None:
        p = _Packer()
        p.uint32_const(len(frames))
        for parent, child in frames:
            p.stamp()
            p.string(parent)
            p.string(child)
            p.values('d', 7, 8)
        self.frames = tuple(frames)
        self._struct = struct.Struct(''.join(p.fmt))
        self._fixed = p.fixed
        self._n = len(frames)

    def encode(self, stamp_ns: int, transforms: Sequence[LinkTransform]) -> bytes:
        """One message, every transform stamped ``stamp_ns``; ``transforms`` in frame order."""
        return self.encode_poses(stamp_ns, [(*t.translation, *t.rotation) for t in transforms])

    def encode_poses(self, stamp_ns: int, poses: Sequence[Sequence[float]]) -> bytes:
        """:meth:`encode` of poses given as (x, y, z, qx, qy, qz, qw), in frame order."""
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        f = self._fixed
        args: list[object] = [CDR_LE, f[0]]
        for i, p in enumerate(poses):
            args += (sec, nsec, f[1 + 2 * i], f[2 + 2 * i], *p)
        return self._struct.pack(*args)


class ArmTf:
    """The arm's viewer messages from its URDF: ``tf(stamp_ns, q)`` -> /tf bytes."""

    def __init__(self, urdf_text: str, joint_names: Sequence[str] | None = None) -> None:
        self.urdf = urdf_text
        self.chain = Chain.from_urdf(urdf_text, joint_names)
        moving = [(j.parent, j.child) for j in self.chain.moving]
        self._tf = TfEncoder(moving)
        # tf()'s per-joint constants: index in q, origin xyz and quaternion, axis
        self._moving = tuple((j.index, j.xyz, j.quat, j.axis) for j in self.chain.moving)
        fixed = static_transforms(self.chain)
        self._static_frames = fixed
        self._static = TfEncoder([(t.parent, t.child) for t in fixed])

    @staticmethod
    def from_file(path: Path | str, joint_names: Sequence[str] | None = None) -> 'ArmTf':
        """ParameterError naming the file if it cannot be read or parsed."""
        return ArmTf(read_urdf(path), joint_names)

    def tf(self, stamp_ns: int, q: Sequence[float]) -> bytes:
        """/tf for joint positions q (rad, joint_names order) at ``stamp_ns``: the bytes of
        ``TfEncoder.encode(stamp_ns, link_transforms(chain, q))``, with joint_transform's
        product R_o R_axis(q) written out term for term (the same floats; the tests compare
        bytes), because the recorder derives one per /joint_states at 1 kHz and building
        the LinkTransform objects cost it ~4 of ~6.5 us."""
        poses: list[tuple[float, ...]] = []
        for i, (x, y, z), (ox, oy, oz, ow), (ax, ay, az) in self._moving:
            h = 0.5 * q[i]
            s = sin(h)
            c = cos(h)
            bx, by, bz = ax * s, ay * s, az * s
            poses.append((x, y, z,
                          ow * bx + ox * c + oy * bz - oz * by,
                          ow * by - ox * bz + oy * c + oz * bx,
                          ow * bz + ox * by - oy * bx + oz * c,
                          ow * c - ox * bx - oy * by - oz * bz))
        return self._tf.encode_poses(stamp_ns, poses)

    def tf_static(self, stamp_ns: int = 0) -> bytes:
        return self._static.encode(stamp_ns, self._static_frames)

    def robot_description(self) -> bytes:
        return encode_string(self.urdf)


def add_to_bag(writer: Any, arm: ArmTf, start_ns: int) -> None:
    """Declare /robot_description, /tf_static (transient local, once, at ``start_ns``) and /tf
    on a :class:`tsmc_ros.io.bag.BagWriter`; the caller then writes ``arm.tf(...)`` per sample."""
    from tsmc_ros.io.bag import QosProfile
    from tsmc_ros.topics import DEPTH_1KHZ

    latched = [QosProfile(depth=1, durability='transient_local')]
    writer.add_topic(ROBOT_DESCRIPTION, STRING, latched)
    writer.add_topic(TF_STATIC, TF_MESSAGE, latched)
    writer.add_topic(TF, TF_MESSAGE, [QosProfile(depth=DEPTH_1KHZ)])
    writer.write(ROBOT_DESCRIPTION, arm.robot_description(), start_ns)
    writer.write(TF_STATIC, arm.tf_static(start_ns), start_ns)


class JointStatesToTf:
    """The recorder's /tf: one TFMessage per received ``/joint_states`` (CDR bytes in, CDR
    bytes out, same log time), from the message's positions and joint names.

    A message that cannot be turned into /tf (malformed, names that do not fit the URDF) is
    counted in ``errors`` and skipped; the joint states themselves are recorded regardless.
    """

    def __init__(self, writer: Any, urdf_text: str, start_ns: int) -> None:
        self.writer = writer
        self.arm = ArmTf(urdf_text)
        self._by_names: dict[tuple[str, ...], ArmTf | None] = {self.arm.chain.joint_names: self.arm}
        self._decode = JointStateDecoder().decode
        self.errors = 0
        self.written = 0
        add_to_bag(writer, self.arm, start_ns)

    def _arm_for(self, names: tuple[str, ...]) -> ArmTf | None:
        if names not in self._by_names:
            try:
                self._by_names[names] = ArmTf(self.arm.urdf, names)
            except ParameterError:
                self._by_names[names] = None
        return self._by_names[names]

    def tf_of(self, data: bytes) -> bytes | None:
        """The /tf message of one ``/joint_states`` message (counted in ``written``); None if
        it has none (counted in ``errors``). The caller writes it."""
        try:
            m = self._decode(data)
        except MessageError:
            self.errors += 1
            return None
        arm = self._by_names.get(m.names) or self._arm_for(m.names)
        if arm is None or len(m.position) != len(m.names):
            self.errors += 1
            return None
        self.written += 1
        return arm.tf(m.stamp_ns, m.position)

    def on_joint_states(self, data: bytes, log_time: int) -> None:
        """Write the /tf of one ``/joint_states`` message at ``log_time`` (:meth:`tf_of`)."""
        tf = self.tf_of(data)
        if tf is not None:
            self.writer.write(TF, tf, log_time)


def decode_string(data: bytes) -> str:
    """``std_msgs/msg/String`` from CDR (either byte order)."""
    if len(data) < 8 or data[0] != 0 or data[1] not in (0, 1):
        raise MessageError('not a plain CDR std_msgs/String')
    (n,) = struct.unpack_from('<I' if data[1] == 1 else '>I', data, 4)
    if n == 0 or 8 + n > len(data):
        raise MessageError(f'string length {n} runs past the end')
    return data[8:8 + n - 1].decode()
