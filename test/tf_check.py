"""Test helper: read /robot_description and /tf of a bag with two independent readers and
compare the link poses with PyBullet's for the bag's own /joint_states."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pybullet as pb
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from tsmc_ros.io import bag

from tsmc_ros import topics

LINKS = ('link1', 'link2', 'link3')


def _compose(transforms: list[Any]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World poses from parent->child transforms (rosbags or mcap_ros2 message objects)."""
    from scipy.spatial.transform import Rotation

    pose = {'base_link': (np.zeros(3), Rotation.identity())}
    for t in transforms:
        p, r = pose[t.header.frame_id]
        tr, ro = t.transform.translation, t.transform.rotation
        pose[t.child_frame_id] = (p + r.apply([tr.x, tr.y, tr.z]),
                                  r * Rotation.from_quat([ro.x, ro.y, ro.z, ro.w]))
    return {k: (v[0], v[1].as_quat()) for k, v in pose.items()}


def pybullet_poses(urdf: Path, q: list[float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    c = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(urdf), useFixedBase=True, physicsClientId=c)
        links, joints = {}, {}
        for j in range(pb.getNumJoints(body, physicsClientId=c)):
            info = pb.getJointInfo(body, j, physicsClientId=c)
            joints[info[1].decode()] = j
            links[info[12].decode()] = j
        for name, qi in zip(topics.JOINT_NAMES, q):
            pb.resetJointState(body, joints[name], qi, physicsClientId=c)
        out = {}
        for name, j in links.items():
            st = pb.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=c)
            out[name] = (np.array(st[4]), np.array(st[5]))
        return out
    finally:
        pb.disconnect(physicsClientId=c)


def check_bag(path: Path, urdf: Path, samples: int = 4) -> int:
    """Assert /robot_description == the URDF and /tf (rosbags and mcap_ros2 agree) matches
    PyBullet at the recorded positions of ``samples`` /joint_states; returns the /tf count."""
    with AnyReader([path]) as r:
        conns = {c.topic: c for c in r.connections}
        assert conns['/tf'].msgtype == 'tf2_msgs/msg/TFMessage'
        desc = [r.deserialize(raw, c.msgtype).data for c, _, raw in
                r.messages([conns['/robot_description']])]
        tf_rb = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages([conns['/tf']])]
        static = [r.deserialize(raw, c.msgtype) for c, _, raw in
                  r.messages([conns['/tf_static']])]
    assert desc == [urdf.read_text()]
    assert [(t.header.frame_id, t.child_frame_id) for t in static[0].transforms] == \
        [('link3', 'tool')]
    with open(bag.bag_files(path)[0], 'rb') as f:
        tf_mc = [m for _, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()])
                 .iter_decoded_messages(topics=['/tf'])]
    assert len(tf_mc) == len(tf_rb)
    js = bag.read_joint_states(path, [topics.JOINT_STATES])[topics.JOINT_STATES]
    by_stamp = {t.transforms[0].header.stamp.sec * 10**9 + t.transforms[0].header.stamp.nanosec:
                (t, m) for t, m in zip(tf_rb, tf_mc)}
    assert set(by_stamp) == set(js.stamp_ns.tolist())
    picks = np.linspace(0, len(js) - 1, samples).astype(int)
    for k in picks.tolist():
        q = js.position[k].tolist()
        ref = pybullet_poses(urdf, q)
        t_rb, t_mc = by_stamp[int(js.stamp_ns[k])]
        assert [(t.header.frame_id, t.child_frame_id) for t in t_rb.transforms] == \
            [('base_link', 'link1'), ('link1', 'link2'), ('link2', 'link3')]
        for msg in (t_rb, t_mc):
            poses = _compose(list(msg.transforms))
            for link in LINKS:
                assert np.allclose(poses[link][0], ref[link][0], atol=1e-6), (link, q)
                d = min(np.abs(poses[link][1] - ref[link][1]).max(),
                        np.abs(poses[link][1] + ref[link][1]).max())
                assert d < 1e-6, (link, q)
    return len(tf_rb)
