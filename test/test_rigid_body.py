"""The batched rigid-body terms (sim_driver/rigid_body.py) against PyBullet's, through the plant.

Reference: ``ArmPlant.rigid_body_terms``, PyBullet's calculateMassMatrix and
calculateInverseDynamics (q_ddot = 0) of the URDF as the plant loads it, payload included.

Tolerance: 1e-10 ABSOLUTE, kg m^2 for M and N m for h. The entries reach ~6 kg m^2 and ~70 N m
(PUMA 560 with 2 kg, q_dot up to 3 rad/s), so that is a relative ~1e-12 of the largest; rounding
leaves ~1e-14. An absolute bound is the one that matters to a simulation (a torque error in N m),
and a relative one per entry would be undefined where entries vanish (the PUMA's M has entries of
1e-20 at some states). It stays meaningful for the small entries: M66 of the PUMA is 4e-5 kg m^2,
and a 1e-6 change of the lightest link's mass moves M by 7e-8, 700x the tolerance
(test_the_tolerance_catches_tiny_model_errors).
"""
from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest
from numpy.typing import NDArray

from sim_driver import rigid_body
from sim_driver.plant import ArmPlant, PlantParams
from sim_driver.rigid_body import RigidBodyChain, bias_forces, inverse_dynamics, mass_matrix
from tsmc_ros.errors import ParameterError
from tsmc_ros.io.arm import load_arm

ROOT = Path(__file__).resolve().parent.parent
ARMS = {'tsmc_arm': 'tsmc_arm', 'puma560': 'puma560',
        'two_link': str(ROOT / 'test' / 'fixtures' / 'arms' / 'two_link')}
PAYLOAD = {'tsmc_arm': 0.5, 'puma560': 2.0, 'two_link': 0.7}     # kg, on the tool link
TOL = 1e-10                      # kg m^2 and N m, absolute
N_STATES = 24
Arr = NDArray[np.float64]


def states(arm: str, seed: int, count: int = N_STATES) -> tuple[Arr, Arr]:
    """Seeded (q within the URDF limits, q_dot uniform in +-3 rad/s), (count, n) each; the first
    q is 0."""
    lim = load_arm(arm).limits
    lo = np.array([max(x.lower, -math.pi) for x in lim])
    hi = np.array([min(x.upper, math.pi) for x in lim])
    rng = np.random.default_rng(seed)
    q = rng.uniform(lo, hi, (count, len(lim)))
    q[0] = 0.0
    return q, rng.uniform(-3.0, 3.0, (count, len(lim)))


def pybullet_terms(params: PlantParams, q: Arr, qd: Arr) -> tuple[Arr, Arr]:
    """The plant's M (K, n, n) and h (K, n) at each row of q, q_dot."""
    with ArmPlant(params) as plant:
        terms = [plant.rigid_body_terms(a, b) for a, b in zip(q, qd)]
    return np.array([t[0] for t in terms]), np.array([t[1] for t in terms])


def worst(x: Arr, ref: Arr) -> tuple[float, float]:
    """(max |x - ref|, that / max |ref|)."""
    err = float(np.abs(x - ref).max())
    return err, err / float(np.abs(ref).max())


def agree(tag: str, chain: RigidBodyChain, params: PlantParams, q: Arr, qd: Arr) -> None:
    """M and h of the chain equal the plant's to TOL at every state (printed: pytest -s)."""
    M_ref, h_ref = pybullet_terms(params, q, qd)
    M, h = mass_matrix(chain, q), bias_forces(chain, q, qd, params.gravity)
    (eM, rM), (eh, rh) = worst(M, M_ref), worst(h, h_ref)
    print(f'{tag}: M max abs {eM:.2e} (rel {rM:.1e}, |M| <= {np.abs(M_ref).max():.3g}); '
          f'h max abs {eh:.2e} (rel {rh:.1e}, |h| <= {np.abs(h_ref).max():.3g})')
    assert eM <= TOL and eh <= TOL, (tag, eM, eh)


@pytest.mark.parametrize('arm', list(ARMS))
def test_equals_pybullet_at_random_states(arm: str) -> None:
    chain = RigidBodyChain.from_arm(ARMS[arm])
    q, qd = states(ARMS[arm], seed=1)
    agree(arm, chain, PlantParams(arm=ARMS[arm]), q, qd)
    M = mass_matrix(chain, q)
    assert np.array_equal(M, M.transpose(0, 2, 1))          # symmetric by construction
    np.linalg.cholesky(M)                                    # positive definite


@pytest.mark.parametrize('arm', list(ARMS))
def test_payload_equals_the_plant_with_payload(arm: str) -> None:
    """The payload on the tool link, as the plant adds it (changeDynamics: mass and a 3 cm
    sphere's inertia); it changes M and h by far more than the tolerance."""
    m = PAYLOAD[arm]
    chain = RigidBodyChain.from_arm(ARMS[arm], payload_mass=m)
    q, qd = states(ARMS[arm], seed=2)
    agree(f'{arm} + {m} kg', chain, PlantParams(arm=ARMS[arm], payload_mass=m), q, qd)
    empty = RigidBodyChain.from_arm(ARMS[arm])
    assert np.abs(mass_matrix(chain, q) - mass_matrix(empty, q)).max() > 1e-3
    assert np.abs(bias_forces(chain, q, qd) - bias_forces(empty, q, qd)).max() > 1e-1


def test_payload_replaces_the_mass_of_its_link() -> None:
    """changeDynamics(mass=...) SETS the link's mass: on a link with mass of its own (here link2,
    1.8 kg) the payload replaces it, in the plant and here alike."""
    chain = RigidBodyChain.from_arm('tsmc_arm', payload_mass=0.5, payload_link='link2')
    assert chain.mass == (1.5, 0.5, 1.5)
    q, qd = states('tsmc_arm', seed=3)
    agree('tsmc_arm, 0.5 kg on link2', chain,
          PlantParams(arm='tsmc_arm', payload_mass=0.5, payload_link='link2'), q, qd)
    # on the massless tool it adds: link3 (1.5 kg) + tool (0 -> 0.5 kg), lumped
    assert RigidBodyChain.from_arm('tsmc_arm', payload_mass=0.5).mass == (1.5, 1.8, 2.0)


def test_an_inertial_less_link_weighs_1_kg_as_in_pybullet(tmp_path: Path) -> None:
    """A link without <inertial> gets 1 kg and diag(1, 1, 1) kg m^2 in PyBullet (the URDF spec
    says massless); the chain reads it the same way, lumped into the forearm. load_arm refuses
    such a URDF (test_arms), so this reaches only a chain built from raw URDF text."""
    import pybullet as pb
    arm = load_arm(ARMS['two_link'])
    text = arm.urdf.read_text()
    start = text.index('<link name="tool">')
    bare = text[:start] + '<link name="tool"/>' + text[text.index('</link>', start) + 7:]
    assert RigidBodyChain.from_urdf(text, arm.joint_names).mass == (1.0, 0.8)
    assert RigidBodyChain.from_urdf(bare, arm.joint_names).mass == (1.0, 0.8 + 1.0)
    f = tmp_path / 'bare.urdf'
    f.write_text(bare)
    c = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(f), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                           physicsClientId=c)
        tool = next(i for i in range(pb.getNumJoints(body, physicsClientId=c))
                    if pb.getJointInfo(body, i, physicsClientId=c)[12].decode() == 'tool')
        assert pb.getDynamicsInfo(body, tool, physicsClientId=c)[0] == 1.0
    finally:
        pb.disconnect(physicsClientId=c)


@pytest.mark.parametrize('arm', ['tsmc_arm', 'puma560'])
def test_joint_order_other_than_the_urdfs(arm: str) -> None:
    """joint_names in another order than the URDF's: equal to the plant given that order, and
    bit for bit the URDF-order result permuted."""
    a = load_arm(arm)
    order = [2, 0, 1] if a.n == 3 else [3, 5, 0, 4, 1, 2]
    names = tuple(a.joint_names[i] for i in order)
    chain = RigidBodyChain.from_urdf(a.urdf, names, a.tool_link, 0.5)
    q0, qd0 = states(arm, seed=5)                # URDF order
    q, qd = q0[:, order], qd0[:, order]
    agree(f'{arm} in order {names}', chain,
          PlantParams(arm=arm, joint_names=names, payload_mass=0.5), q, qd)
    natural = RigidBodyChain.from_arm(arm, payload_mass=0.5)
    M0, h0 = mass_matrix(natural, q0), bias_forces(natural, q0, qd0)
    assert np.array_equal(mass_matrix(chain, q), M0[:, order][:, :, order])
    assert np.array_equal(bias_forces(chain, q, qd), h0[:, order])
    assert not np.allclose(mass_matrix(chain, q), M0)        # the order does change the arrays


@pytest.mark.parametrize('arm', list(ARMS))
def test_batch_equals_each_state_alone(arm: str) -> None:
    """B states at once give bit for bit what each state gives alone, as (n,) input (no BLAS
    call sees B); unbatched input gives unbatched output."""
    chain = RigidBodyChain.from_arm(ARMS[arm], payload_mass=0.3)
    n = chain.n
    q, qd = states(ARMS[arm], seed=6, count=1000)
    qdd = np.random.default_rng(7).uniform(-10.0, 10.0, q.shape)
    M, h = mass_matrix(chain, q), bias_forces(chain, q, qd)
    tau = inverse_dynamics(chain, q, qd, qdd, 9.81)
    assert M.shape == (1000, n, n) and h.shape == (1000, n) and tau.shape == (1000, n)
    rows = [(mass_matrix(chain, a), bias_forces(chain, a, b), inverse_dynamics(chain, a, b, c))
            for a, b, c in zip(q, qd, qdd)]
    assert rows[0][0].shape == (n, n) and rows[0][1].shape == (n,) == rows[0][2].shape
    assert np.array_equal(M, np.array([r[0] for r in rows]))
    assert np.array_equal(h, np.array([r[1] for r in rows]))
    assert np.array_equal(tau, np.array([r[2] for r in rows]))
    assert mass_matrix(chain, np.zeros((0, n))).shape == (0, n, n)
    # lists work as (n,) input
    assert np.array_equal(bias_forces(chain, q[1].tolist(), qd[1].tolist()), h[1])


@pytest.mark.parametrize('arm', ['tsmc_arm', 'puma560'])
def test_gravity_zero_leaves_the_velocity_terms(arm: str) -> None:
    """g = 0: h = C(q, q_dot) q_dot, equal to the plant run with gravity 0; zero at rest (exactly),
    quadratic in q_dot, h(g) - h(g, q_dot = 0); and q_dot . C q_dot = q_dot^T M_dot q_dot / 2 (the
    skew symmetry of M_dot - 2C), M_dot by central differences along q_dot: a check that needs no
    PyBullet."""
    chain = RigidBodyChain.from_arm(arm, payload_mass=0.5)
    q, qd = states(arm, seed=8)
    agree(f'{arm}, g = 0', chain, PlantParams(arm=arm, payload_mass=0.5, gravity=0.0), q, qd)
    c = bias_forces(chain, q, qd, g=0.0)
    assert np.array_equal(bias_forces(chain, q, np.zeros_like(qd), g=0.0), np.zeros_like(c))
    assert np.abs(c).max() > 1.0
    np.testing.assert_allclose(bias_forces(chain, q, 2.0 * qd, g=0.0), 4.0 * c, rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(bias_forces(chain, q, qd) - bias_forces(chain, q, 0.0 * qd), c,
                               rtol=0, atol=1e-12)
    eps = 1e-5
    M_dot = (mass_matrix(chain, q + eps * qd) - mass_matrix(chain, q - eps * qd)) / (2 * eps)
    power = np.einsum('bi,bi->b', qd, c)
    half = 0.5 * np.einsum('bi,bij,bj->b', qd, M_dot, qd)
    np.testing.assert_allclose(power, half, rtol=0, atol=1e-7 * np.abs(half).max())
    assert np.abs(power).max() > 1e-2


@pytest.mark.parametrize('arm', ['tsmc_arm', 'puma560'])
def test_inverse_dynamics_is_M_q_ddot_plus_h(arm: str) -> None:
    chain = RigidBodyChain.from_arm(arm, payload_mass=0.5)
    q, qd = states(arm, seed=9)
    qdd = np.random.default_rng(10).uniform(-10.0, 10.0, q.shape)
    M_ref, h_ref = pybullet_terms(PlantParams(arm=arm, payload_mass=0.5), q, qd)
    tau = inverse_dynamics(chain, q, qd, qdd, 9.81)
    assert np.abs(tau - (np.einsum('bij,bj->bi', M_ref, qdd) + h_ref)).max() <= TOL
    np.testing.assert_array_equal(inverse_dynamics(chain, q, qd, 0.0 * qdd, 9.81),
                                  bias_forces(chain, q, qd, 9.81))


# --- a URDF with what the shipped arms lack ------------------------------------------------------

# Fixed links before the first joint (part of the base), between two moving joints (lumped into
# the upper arm) and as a leaf (a sensor); inertial rpy; products of inertia, those of "arm"
# below 1e-6 of its trace (PyBullet's Jacobi diagonalisation drops two of them, 1e-8 kg m^2
# changing M by ~1e-8); joint rpy; a tilted unit axis; a continuous
# joint; the URDF lists the elbow before the joints it hangs from. The base <inertial> is at the
# identity (see test_pybullet_inverse_dynamics_misplaces_gravity_for_a_rotated_base_inertial).
SYNTHETIC = '''<?xml version="1.0"?>
<robot name="synthetic">
  <link name="base"><inertial><mass value="5"/>
    <inertia ixx="0.2" ixy="0.01" ixz="0" iyy="0.3" iyz="0" izz="0.4"/></inertial></link>
  <joint name="mount" type="fixed"><parent link="base"/><child link="plate"/>
    <origin xyz="0.05 -0.02 0.12" rpy="0.1 -0.2 0.3"/></joint>
  <link name="plate"><inertial><origin xyz="0.01 0 0" rpy="0 0.2 0"/><mass value="2"/>
    <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <joint name="elbow" type="revolute"><parent link="arm"/><child link="fore"/>
    <origin xyz="0.3 0.01 -0.02" rpy="0.2 0.1 -0.4"/><axis xyz="0.36 0.48 0.8"/>
    <limit lower="-2" upper="2" effort="10" velocity="3"/></joint>
  <joint name="yaw" type="revolute"><parent link="plate"/><child link="turret"/>
    <origin xyz="0.01 0.02 0.1" rpy="0 0 0.5"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="3"/></joint>
  <link name="turret"><inertial><origin xyz="0.01 -0.02 0.05" rpy="0.4 -0.3 1.2"/>
    <mass value="1.2"/><inertia ixx="0.011" ixy="0.0012" ixz="-0.0007" iyy="0.013"
    iyz="0.0009" izz="0.008"/></inertial></link>
  <joint name="sensor_mount" type="fixed"><parent link="turret"/><child link="sensor"/>
    <origin xyz="0.05 0.05 0.02" rpy="0.5 0 0"/></joint>
  <link name="sensor"><inertial><origin xyz="0.01 0 0.01" rpy="0 0.3 0"/><mass value="0.3"/>
    <inertia ixx="0.0004" ixy="3e-9" ixz="0" iyy="0.0005" iyz="0" izz="0.0006"/></inertial>
  </link>
  <joint name="shoulder" type="continuous"><parent link="turret"/><child link="upper"/>
    <origin xyz="0.02 0 0.15" rpy="1.2 0.1 0"/><axis xyz="0 1 0"/></joint>
  <link name="upper"><inertial><origin xyz="0.12 0.01 0"/><mass value="1.7"/>
    <inertia ixx="0.002" ixy="0.0003" ixz="0.0001" iyy="0.015" iyz="-0.0002" izz="0.016"/>
    </inertial></link>
  <joint name="bracket" type="fixed"><parent link="upper"/><child link="arm"/>
    <origin xyz="0.1 0 0.01" rpy="0 0.2 0.1"/></joint>
  <link name="arm"><inertial><origin xyz="0.08 0 0" rpy="0.1 0 0"/><mass value="0.9"/>
    <inertia ixx="0.001" ixy="8e-9" ixz="-7e-9" iyy="0.004" iyz="6e-9" izz="0.004"/></inertial>
  </link>
  <link name="fore"><inertial><origin xyz="0.1 0.02 -0.01" rpy="-0.3 0.2 0.7"/>
    <mass value="0.8"/><inertia ixx="0.0009" ixy="-0.0001" ixz="0.00015" iyy="0.005"
    iyz="0.0002" izz="0.0048"/></inertial></link>
  <joint name="flange" type="fixed"><parent link="fore"/><child link="tool"/>
    <origin xyz="0.2 0 0" rpy="0 0 0.3"/></joint>
  <link name="tool"><inertial><origin xyz="0.01 0 0.02"/><mass value="0.1"/>
    <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial></link>
</robot>
'''
SYNTHETIC_NAMES = ('elbow', 'yaw', 'shoulder')       # neither the URDF's order nor the tree's


def synthetic_states(seed: int) -> tuple[Arr, Arr]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-2.0, 2.0, (N_STATES, 3)), rng.uniform(-3.0, 3.0, (N_STATES, 3))


@pytest.mark.parametrize('payload', [('', 0.0), ('tool', 0.7), ('upper', 0.7)])
def test_a_urdf_with_fixed_links_rotations_and_products_of_inertia(
        tmp_path: Path, payload: tuple[str, float]) -> None:
    path = tmp_path / 'synthetic.urdf'
    path.write_text(SYNTHETIC)
    link, m = payload
    chain = RigidBodyChain.from_urdf(path, SYNTHETIC_NAMES, link, m)
    assert chain.parent == (2, -1, 1) and chain.sweep == (1, 2, 0)
    q, qd = synthetic_states(seed=11)
    params = PlantParams(urdf=str(path), joint_names=SYNTHETIC_NAMES, payload_mass=m,
                         payload_link=link or 'tool')
    agree(f'synthetic, payload {m} kg on {link or "-"}', chain, params, q, qd)


def test_a_non_unit_axis_is_normalised_as_pybullet_does(tmp_path: Path) -> None:
    path = tmp_path / 'long_axis.urdf'
    path.write_text(SYNTHETIC.replace('<axis xyz="0.36 0.48 0.8"/>', '<axis xyz="0.9 1.2 2"/>'))
    assert path.read_text() != SYNTHETIC
    chain = RigidBodyChain.from_urdf(path, SYNTHETIC_NAMES)
    np.testing.assert_allclose(chain.axis[0], (0.36, 0.48, 0.8), rtol=0, atol=1e-16)
    q, qd = synthetic_states(seed=14)
    agree('synthetic, axis (0.9, 1.2, 2)', chain,
          PlantParams(urdf=str(path), joint_names=SYNTHETIC_NAMES), q, qd)


def test_the_jacobi_diagonalisation_matters(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """With the exact eigen-decomposition instead of Bullet's iteration the ~1e-8 kg m^2 products
    of inertia that PyBullet drops are kept, and the result misses the plant's by more than 10x
    the tolerance."""
    path = tmp_path / 'synthetic.urdf'
    path.write_text(SYNTHETIC)

    def exact(inertia: Arr) -> tuple[tuple[float, float, float], Arr]:
        w, v = np.linalg.eigh(inertia)
        return (float(w[0]), float(w[1]), float(w[2])), v

    monkeypatch.setattr(rigid_body, '_bullet_diagonalize', exact)
    chain = RigidBodyChain.from_urdf(path, SYNTHETIC_NAMES)
    q, qd = synthetic_states(seed=11)
    M_ref, h_ref = pybullet_terms(PlantParams(urdf=str(path), joint_names=SYNTHETIC_NAMES), q, qd)
    assert np.abs(mass_matrix(chain, q) - M_ref).max() > 10 * TOL
    assert np.abs(bias_forces(chain, q, qd) - h_ref).max() > 10 * TOL


def test_bullet_diagonalize_is_pybullets_bit_for_bit(tmp_path: Path) -> None:
    """Principal moments equal PyBullet's getDynamicsInfo exactly, and the tensor it keeps to
    rounding, for tensors with products of inertia from 1e-12 to 1e-1 of the moments."""
    rng = np.random.default_rng(12)
    tensors = []
    while len(tensors) < 120:
        d = rng.uniform(0.5, 1.0, 3) * 10.0 ** rng.uniform(-4, 0)
        off = rng.normal(size=3) * 10.0 ** rng.uniform(-12, -1) * d.mean()
        off[rng.uniform(size=3) < 0.3] = 0.0
        t = np.array([[d[0], off[0], off[1]], [off[0], d[1], off[2]], [off[1], off[2], d[2]]])
        if off.any() and np.linalg.eigvalsh(t).min() > 0:
            tensors.append(t)
    def attrs(t: Arr) -> str:
        keys = (('ixx', 0, 0), ('ixy', 0, 1), ('ixz', 0, 2), ('iyy', 1, 1), ('iyz', 1, 2),
                ('izz', 2, 2))
        return ' '.join(f'{k}="{float(t[i, j])!r}"' for k, i, j in keys)

    links = ''.join(
        f'<joint name="f{k}" type="fixed"><parent link="base"/><child link="l{k}"/></joint>'
        f'<link name="l{k}"><inertial><mass value="1"/><inertia {attrs(t)}/></inertial></link>\n'
        for k, t in enumerate(tensors))
    path = tmp_path / 'tensors.urdf'
    path.write_text(f'<robot name="t"><link name="base"/>{links}</robot>')
    client = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(path), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                           physicsClientId=client)
        by_link = {pb.getJointInfo(body, j, physicsClientId=client)[12].decode(): j
                   for j in range(pb.getNumJoints(body, physicsClientId=client))}
        info = [pb.getDynamicsInfo(body, by_link[f'l{k}'], physicsClientId=client)
                for k in range(len(tensors))]
    finally:
        pb.disconnect(client)
    dropped = 0.0
    for t, inf in zip(tensors, info):
        principal, axes = rigid_body._bullet_diagonalize(t)
        assert principal == inf[2]
        R = np.array(pb.getMatrixFromQuaternion(inf[4])).reshape(3, 3)
        kept = R @ np.diag(inf[2]) @ R.T
        np.testing.assert_allclose(axes @ np.diag(principal) @ axes.T, kept, rtol=0,
                                   atol=2e-15 * np.abs(t).max())
        dropped = max(dropped, float(np.abs(kept - t).max() / np.abs(t).max()))
    assert dropped > 1e-8              # PyBullet's tensor is not the URDF's: copying it matters


def test_pybullet_inverse_dynamics_misplaces_gravity_for_a_rotated_base_inertial(
        tmp_path: Path) -> None:
    """Known divergence, not copied: with an rpy on the base link's <inertial>, PyBullet's
    calculateInverseDynamics turns gravity with it (M and the velocity terms are unaffected).
    Its own integrator does not: applying our h holds the arm still, applying its h does not."""
    path = tmp_path / 'rotated_base.urdf'
    path.write_text(SYNTHETIC.replace('<link name="base"><inertial>',
                                      '<link name="base"><inertial><origin rpy="0.3 0.2 0.1"/>'))
    chain = RigidBodyChain.from_urdf(path, SYNTHETIC_NAMES)
    client = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(0.0, 0.0, -9.81, physicsClientId=client)
        pb.setPhysicsEngineParameter(fixedTimeStep=1e-3, numSubSteps=0, physicsClientId=client)
        body = pb.loadURDF(str(path), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                           physicsClientId=client)
        by_name = {pb.getJointInfo(body, j, physicsClientId=client)[1].decode(): j
                   for j in range(pb.getNumJoints(body, physicsClientId=client))}
        idx = [by_name[nm] for nm in SYNTHETIC_NAMES]
        order = np.argsort(idx)                      # PyBullet's dof order
        for link in range(-1, pb.getNumJoints(body, physicsClientId=client)):
            pb.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0,
                              jointDamping=0.0, physicsClientId=client)
        pb.setJointMotorControlArray(body, idx, pb.VELOCITY_CONTROL, forces=[0.0] * 3,
                                     physicsClientId=client)
        q = np.array([0.7, 0.3, -0.5])

        def acceleration(tau: Arr) -> Arr:
            for j, qi in zip(idx, q):
                pb.resetJointState(body, j, float(qi), 0.0, physicsClientId=client)
            pb.setJointMotorControlArray(body, idx, pb.TORQUE_CONTROL, forces=tau.tolist(),
                                         physicsClientId=client)
            pb.stepSimulation(physicsClientId=client)
            st = pb.getJointStates(body, idx, physicsClientId=client)
            return np.array([s[1] for s in st]) / 1e-3

        h_pb = np.empty(3)
        h_pb[order] = pb.calculateInverseDynamics(body, q[order].tolist(), [0.0] * 3, [0.0] * 3,
                                                  physicsClientId=client)
        h = bias_forces(chain, q, np.zeros(3))
        assert np.abs(acceleration(h)).max() < 1e-9
        assert np.abs(acceleration(h_pb)).max() > 1.0
        assert np.abs(h - h_pb).max() > 0.1
    finally:
        pb.disconnect(client)


# --- errors ---------------------------------------------------------------------------------------

def one_line(exc: pytest.ExceptionInfo[BaseException]) -> str:
    text = str(exc.value)
    assert '\n' not in text and text, text
    return text


def test_an_inertia_breaking_the_triangle_inequality_is_refused() -> None:
    """PyBullet zeroes such a tensor with a warning (test_arm_pinocchio); here it is an error
    naming the link. Diagonal (the PUMA's published link 3) and with products of inertia."""
    a = load_arm('puma560')
    text = a.urdf.read_text()
    assert text.count('izz="0.0200"') == 1
    with pytest.raises(ParameterError) as exc:
        RigidBodyChain.from_urdf(text.replace('izz="0.0200"', 'izz="0.0125"'), a.joint_names)
    assert "link 'link3'" in one_line(exc) and 'triangle inequality' in one_line(exc)
    # principal moments (0.1, 0.1, 0.21), the last about (1, 1, 1): the diagonal entries, all
    # 0.1367, pass the test; the principal moments do not
    w, u = np.ones(3) / math.sqrt(3.0), np.array([1.0, -1.0, 0.0]) / math.sqrt(2.0)
    R = np.column_stack((u, np.cross(w, u), w))
    t = R @ np.diag([0.1, 0.1, 0.21]) @ R.T
    np.testing.assert_allclose(np.diag(t), 0.1 + 0.11 / 3, rtol=1e-12)
    bad = text.replace('<inertia ixx="0.13" ixy="0" ixz="0" iyy="0.524" iyz="0" izz="0.539"/>',
                       f'<inertia ixx="{t[0, 0]}" ixy="{t[0, 1]}" ixz="{t[0, 2]}" '
                       f'iyy="{t[1, 1]}" iyz="{t[1, 2]}" izz="{t[2, 2]}"/>')
    assert bad != text
    with pytest.raises(ParameterError) as exc:
        RigidBodyChain.from_urdf(bad, a.joint_names)
    assert "link 'link2'" in one_line(exc)
    # a negative moment
    with pytest.raises(ParameterError) as exc:
        RigidBodyChain.from_urdf(text.replace('ixx="0.13"', 'ixx="-0.13"'), a.joint_names)
    assert "link 'link2'" in one_line(exc)


@pytest.mark.parametrize('q, q_dot', [
    (np.zeros(4), None), (np.zeros((5, 4)), None), (np.zeros((2, 3, 1)), None),
    (np.zeros(3), np.zeros((1, 3))), (np.zeros((5, 3)), np.zeros((4, 3))), (0.0, None)])
def test_a_wrong_shape_is_refused(q: Arr, q_dot: Arr | None) -> None:
    chain = RigidBodyChain.from_arm('tsmc_arm')
    with pytest.raises(ParameterError) as exc:
        if q_dot is None:
            mass_matrix(chain, q)
        else:
            bias_forces(chain, q, q_dot)
    assert 'n = 3 joints' in one_line(exc)
    with pytest.raises(ParameterError) as exc:
        inverse_dynamics(chain, np.zeros(3), np.zeros(3), np.zeros(4))
    assert 'n = 3 joints' in one_line(exc)


def test_a_bad_urdf_or_joint_list_is_refused(tmp_path: Path) -> None:
    a = load_arm('tsmc_arm')
    text = a.urdf.read_text()
    names = a.joint_names
    calls = {                    # message fragment: (urdf, joint_names, payload_link, payload_mass)
        'not in joint_names': (text, names[:2], '', 0.0),
        'not joints of the URDF': (text, (*names, 'joint9'), '', 0.0),
        'distinct': (text, ('joint1', 'joint1', 'joint2', 'joint3'), '', 0.0),
        'must be the URDF': (text, (*names, 'tool_joint'), '', 0.0),   # a fixed joint
        'payload_link': (text, names, 'gripper', 0.5),
        'payload_mass': (text, names, 'tool', -1.0),
        'cannot read': (tmp_path / 'missing.urdf', names, '', 0.0),
    }
    edits = {                    # message fragment: (text, replacement)
        'needs <mass value=...>': ('<mass value="1.8"/>', ''),
        'and <inertia>': ('<mass value="1.8"/>', '<mass/>'),
        'negative mass': ('value="1.8"', 'value="-1.8"'),
        'needs all of': ('iyz="0" izz="0.012"', 'izz="0.012"'),
        'not valid XML': ('</robot>', ''),
        'not connected to the chain': ('</robot>', '<link name="stray"/></robot>'),
    }
    for needle, (old, new) in edits.items():
        assert old in text, needle
        calls[needle] = (text.replace(old, new), names, '', 0.0)
    for needle, (urdf, joint_names, link, m) in calls.items():
        with pytest.raises(ParameterError) as exc:
            RigidBodyChain.from_urdf(urdf, joint_names, link, m)
        assert needle in one_line(exc), (needle, str(exc.value))
    RigidBodyChain.from_urdf(text, names)        # the unedited text loads


def test_the_tolerance_catches_tiny_model_errors() -> None:
    """A 1e-6 relative change of the lightest PUMA link's mass (link 6, 0.09 kg), or 1e-4 of its
    smallest moment of inertia (4e-5 kg m^2), moves M by more than 10x the tolerance."""
    chain = RigidBodyChain.from_arm('puma560')
    q, _ = states('puma560', seed=13)
    M = mass_matrix(chain, q)
    heavier = dataclasses.replace(chain, mass=chain.mass[:5] + (chain.mass[5] * (1 + 1e-6),))
    assert np.abs(mass_matrix(heavier, q) - M).max() > 10 * TOL
    I6 = np.array(chain.inertia[5])
    I6[2, 2] *= 1 + 1e-4
    wider = dataclasses.replace(chain, inertia=chain.inertia[:5] + (tuple(map(tuple, I6)),))
    assert np.abs(mass_matrix(wider, q) - M).max() > 10 * TOL


def test_module_is_pure() -> None:
    code = ('import sys, sim_driver.rigid_body; '
            'bad = [m for m in sys.modules if m.split(".")[0] in ("pybullet", "rclpy")]; '
            'sys.exit(1 if bad else 0)')
    assert subprocess.run([sys.executable, '-c', code], cwd=ROOT).returncode == 0


@pytest.mark.parametrize('arm', ['tsmc_arm', 'puma560'])
def test_per_run_payloads_equal_each_runs_own_chain(arm: str) -> None:
    """A batch whose runs carry different payloads (stack_inertia) gives, run by run, bit for bit
    what each run's own chain gives; chains of another structure are refused."""
    from sim_driver.rigid_body import stack_inertia
    q, qd = states(arm, seed=21, count=6)
    masses = [0.0, 0.3, 1.0, 0.0, 2.5, 0.7]
    chains = [RigidBodyChain.from_arm(arm, payload_mass=m) for m in masses]
    inertia = stack_inertia(chains)
    M = mass_matrix(chains[0], q, inertia)
    h = bias_forces(chains[0], q, qd, 9.81, inertia)
    for b, ch in enumerate(chains):
        assert np.array_equal(M[b], mass_matrix(ch, q[b])), b
        assert np.array_equal(h[b], bias_forces(ch, q[b], qd[b])), b
    assert not np.array_equal(M[1], mass_matrix(chains[0], q[1]))     # the payload counts
    other = RigidBodyChain.from_arm('puma560' if arm == 'tsmc_arm' else 'tsmc_arm')
    with pytest.raises(ParameterError):
        stack_inertia([chains[0], other])
    with pytest.raises(ParameterError):
        mass_matrix(chains[0], q[:3], inertia)


def test_mass_matrix_and_bias_is_the_two_calls() -> None:
    """The simulator's combined call (rotations once) equals the two functions bit for bit."""
    from sim_driver.rigid_body import mass_matrix_and_bias, stack_inertia
    q, qd = states('puma560', seed=23, count=5)
    chains = [RigidBodyChain.from_arm('puma560', payload_mass=m) for m in (0, 1, 2, 0.5, 3)]
    inertia = stack_inertia(chains)
    M, h = mass_matrix_and_bias(chains[0], q, qd, 9.81, inertia)
    assert np.array_equal(M, mass_matrix(chains[0], q, inertia))
    assert np.array_equal(h, bias_forces(chains[0], q, qd, 9.81, inertia))


@pytest.mark.parametrize('arm', list(ARMS))
@pytest.mark.parametrize('per_run', [False, True])
def test_compiled_terms_are_the_reference(arm: str, per_run: bool) -> None:
    """The compiled recursions BatchPlant steps with (sim_driver.batch_kernels) give bit for bit
    the numpy reference's M and h, with one chain for every run and with per-run payloads."""
    from sim_driver.batch_kernels import KernelChain
    from sim_driver.rigid_body import mass_matrix_and_bias, stack_inertia
    q, qd = states(ARMS[arm], seed=31, count=50)
    chain = RigidBodyChain.from_arm(ARMS[arm], payload_mass=PAYLOAD[arm])
    inertia = None
    if per_run:
        masses = np.random.default_rng(32).uniform(0.0, 2.0, len(q))
        inertia = stack_inertia([RigidBodyChain.from_arm(ARMS[arm], payload_mass=float(m))
                                 for m in masses])
    M0, h0 = mass_matrix_and_bias(chain, q, qd, 9.81, inertia)
    M, h = np.full_like(M0, np.nan), np.full_like(h0, np.nan)
    KernelChain(chain, inertia).terms(q, qd, 9.81, M, h)
    assert np.array_equal(M, M0) and np.array_equal(h, h0)
    if per_run:                       # the payloads reach the kernel: not all one chain's
        M1, _ = mass_matrix_and_bias(chain, q, qd, 9.81)
        assert not np.array_equal(M, M1)
