"""The URDF's visual/collision geometry changes no dynamics, and the forward kinematics of
sim_driver/kinematics.py (the /tf content) matches PyBullet's own link states."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest

from sim_driver.kinematics import Chain, link_transforms, quat_mul, quat_rotate, world_poses
from sim_driver.plant import DEFAULT_URDF, PlantParams
from tsmc_ros.io.arm import ARMS_DIR, available_arms
from tsmc_ros.io.tf import ArmTf, TfEncoder
from tsmc_ros.tools import inprocess
from tsmc_ros.errors import ParameterError
from tsmc_ros.topics import JOINT_NAMES

FIXTURE = Path(__file__).resolve().parent / 'fixtures' / 'tsmc_arm_inertial_only.urdf'


def test_geometry_changes_no_dynamics() -> None:
    """The same in-process run with the pre-geometry URDF (inertial data only, kept as a
    fixture) and with the shipped URDF gives bit-identical arrays."""
    assert 'visual' not in FIXTURE.read_text() and '<visual>' in DEFAULT_URDF.read_text()
    runs = [inprocess.run('tsmc', 0.4, plant_params=PlantParams.from_dict({'urdf': str(u)}))
            for u in (FIXTURE, DEFAULT_URDF)]
    for f in ('y', 'q', 'q_dot', 'u', 'current', 'tau', 'S'):
        a, b = getattr(runs[0], f), getattr(runs[1], f)
        assert np.array_equal(a, b), f
    assert np.abs(runs[0].q).max() > 1e-3        # the arm moved


def test_every_link_has_visual_and_collision() -> None:
    import xml.etree.ElementTree as ET
    robot = ET.fromstring(DEFAULT_URDF.read_text())
    for link in robot.findall('link'):
        assert link.find('visual') is not None and link.find('collision') is not None, \
            link.get('name')


def _pybullet_link_poses(q: list[float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    c = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(DEFAULT_URDF), useFixedBase=True, physicsClientId=c)
        out = {}
        idx = {}
        for j in range(pb.getNumJoints(body, physicsClientId=c)):
            info = pb.getJointInfo(body, j, physicsClientId=c)
            idx[info[1].decode()] = j
            out[info[12].decode()] = j
        for name, qi in zip(JOINT_NAMES, q):
            pb.resetJointState(body, idx[name], qi, physicsClientId=c)
        poses = {}
        for link, j in out.items():
            st = pb.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=c)
            poses[link] = (np.array(st[4]), np.array(st[5]))   # URDF link frame in world
        return poses
    finally:
        pb.disconnect(physicsClientId=c)


def _same_rotation(a: np.ndarray, b: np.ndarray) -> float:
    return float(min(np.abs(a - b).max(), np.abs(a + b).max()))   # q and -q: same rotation


def test_forward_kinematics_matches_pybullet() -> None:
    chain = Chain.from_file(DEFAULT_URDF, JOINT_NAMES)
    assert [t.child for t in link_transforms(chain, [0.0] * 3)] == ['link1', 'link2', 'link3']
    rng = np.random.default_rng(3)
    for _ in range(8):
        q = rng.uniform(-math.pi, math.pi, 3).tolist()
        ref = _pybullet_link_poses(q)
        # PyBullet stores link frames in float32 (errors ~1e-8 m), hence the tolerances.
        # compose the per-joint transforms (what /tf carries) up from base_link
        pose = {'base_link': ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))}
        for t in link_transforms(chain, q):
            p, r = pose[t.parent]
            d = quat_rotate(r, t.translation)
            pose[t.child] = (tuple(np.add(p, d)), quat_mul(r, t.rotation))
        full = world_poses(chain, q)
        for link in ('link1', 'link2', 'link3', 'tool'):
            p_ref, r_ref = ref[link]
            p, r = full[link]
            assert np.allclose(p, p_ref, atol=1e-6), (link, q)
            assert _same_rotation(np.array(r), r_ref) < 1e-6, (link, q)
            if link in pose:
                assert np.allclose(pose[link][0], p_ref, atol=1e-6)
                assert _same_rotation(np.array(pose[link][1]), r_ref) < 1e-6
        # the tool flange from the DH table written out: at q2 = q3 = 0 the arm is straight
    tip = world_poses(chain, [0.0, 0.0, 0.0])['tool'][0]
    assert np.allclose(tip, (0.56, 0.0, 0.30), atol=1e-12)
    tip = world_poses(chain, [math.pi / 2, math.pi / 2, 0.0])['tool'][0]
    assert np.allclose(tip, (0.0, 0.0, 0.86), atol=1e-12)


def test_bad_urdf_is_named() -> None:
    with pytest.raises(ParameterError, match='joint_names'):
        Chain.from_file(DEFAULT_URDF, ('joint1', 'joint2', 'elbow'))
    with pytest.raises(ParameterError, match='XML'):
        Chain.from_urdf('<robot', JOINT_NAMES)


TWO_LINK = Path(__file__).resolve().parent / 'fixtures' / 'arms' / 'two_link' / 'two_link.urdf'
# the fixture arm turned oblique: every origin rotation and axis has three nonzero components,
# so every term of the quaternion product counts (the shipped arms' zeros hide an order change)
OBLIQUE = TWO_LINK.read_text().replace('rpy="0 0 0"/><axis xyz="0 1 0"/>',
                                       'rpy="0.3 -0.7 1.1"/><axis xyz="0.36 0.48 0.8"/>')


@pytest.mark.parametrize('arm', [*available_arms(), 'oblique'])
def test_recorder_tf_is_link_transforms_byte_for_byte(arm: str) -> None:
    """ArmTf.tf (the recorder's 1 kHz path, the quaternion product written out) gives the very
    bytes of link_transforms encoded, for joint positions across several turns and the stamps
    a bag holds."""
    tf = ArmTf(OBLIQUE if arm == 'oblique' else (ARMS_DIR / arm / f'{arm}.urdf').read_text())
    assert arm != 'oblique' or all(0 not in j.quat + j.axis for j in tf.chain.moving)
    rng = np.random.default_rng(7)
    n = len(tf.chain.joint_names)
    enc = TfEncoder([(j.parent, j.child) for j in tf.chain.moving])
    qs = [np.zeros(n), np.full(n, math.pi), *rng.uniform(-20.0, 20.0, (3000, n))]
    for k, q in enumerate(qs):
        pos = tuple(float(v) for v in q)
        stamp = 1_766_000_000_000_000_000 + 999_999 * k
        assert tf.tf(stamp, pos) == enc.encode(stamp, link_transforms(tf.chain, pos)), \
            (arm, pos)
