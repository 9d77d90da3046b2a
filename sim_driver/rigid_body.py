"""Batched rigid-body dynamics of a URDF arm: M(q) and h(q, q_dot) for B states at once (pure:
numpy and the standard XML parser).

The first building block of the batched in-process backend (tools/batch.py): the rigid-body
terms of the plant's model (docs/MODEL.md section 2, sim_driver/plant.py),

    M(q) q_ddot + h(q, q_dot) = tau,      h = C(q, q_dot) q_dot + g(q),

for B states in arrays with a leading batch axis, so a Monte Carlo campaign advances all its runs
with a few numpy calls per joint instead of one PyBullet call per run. The loops run over the n
joints, never over B. Tests compare with PyBullet's calculateMassMatrix and
calculateInverseDynamics through ``ArmPlant.rigid_body_terms``.

Model. URDF convention as in :mod:`sim_driver.kinematics`: link k's frame in its parent's is
``T_origin(xyz, rpy) R_axis(q_k)``. Fixed joints are folded in: each moving joint k has one
constant transform (E_k, p_k) from the frame of its nearest moving ancestor's link (or the base)
to its joint frame, so link k's frame in that parent link's frame is rotation R_k = E_k Rot(a_k,
q_k) and origin p_k. Gravity acts along -z of the base (root link) frame.

Algorithms (R. Featherstone, Rigid Body Dynamics Algorithms, Springer 2008, ch. 5 and 6), written
with 3-vectors in link coordinates rather than 6-D spatial ones (fewer flops for revolute joints):

* :func:`mass_matrix`: the composite-rigid-body algorithm. Each link's composite body (mass,
  first moment, inertia about the link origin) is carried to its parent; column k of M is the
  momentum of composite k turning at unit rate about a_k, carried down to each ancestor j and
  projected on a_j.
* :func:`bias_forces`, :func:`inverse_dynamics`: the recursive Newton-Euler algorithm, gravity as
  an upward acceleration g of the base.

What PyBullet does with a URDF, copied here because the plant's M and h are the reference:

* a fixed joint's child is rigid with its parent: its inertia is lumped into the nearest moving
  ancestor; a link with no moving ancestor belongs to the base and moves nothing;
* a link without ``<inertial>`` gets 1 kg and inertia diag(1, 1, 1) kg m^2 at its frame origin
  (PyBullet's default; the URDF spec says massless), except one named ``world`` (massless);
* an inertia tensor with products of inertia is diagonalised by Bullet's Jacobi iteration, which
  drops what it leaves off the diagonal (up to ~1e-6 of the trace): copied
  (:func:`_bullet_diagonalize`);
* an inertia whose principal moments break the triangle inequality is zeroed by PyBullet with a
  warning only; here it is a ParameterError;
* the payload: ``ArmPlant`` calls ``changeDynamics(mass=payload_mass, localInertiaDiagonal=...)``,
  which SETS the payload link's mass to payload_mass and its inertia to a 3 cm solid sphere's
  (0.4 m r^2 about each axis) at the link's URDF centre of mass (its ``<inertial>`` origin; the
  frame origin for the shipped tool links). The link's own URDF mass and inertia are replaced,
  not added to (the same for the massless tool links, not for a link with mass).

Not copied: with an rpy on the base (root) link's ``<inertial>``, PyBullet's
calculateInverseDynamics turns gravity with that frame, while PyBullet's own integrator does not;
h here is the physical one, which the integrator follows (test_rigid_body shows both). The shipped
arms' base inertials are at the identity. A joint axis is normalised, as calculateMassMatrix and
calculateInverseDynamics do (PyBullet's integrator then disagrees with them: give unit axes).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sim_driver.kinematics import Chain, Quat, Vec3, read_urdf
from tsmc_ros.errors import ParameterError
from tsmc_ros.io.arm import load_arm

Arr = NDArray[np.float64]
Mat3 = tuple[Vec3, Vec3, Vec3]

PAYLOAD_RADIUS = 0.03      # m: ArmPlant's payload, a solid sphere of this radius (plant.py)


def _quat_matrix(q: Quat) -> Arr:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> Arr:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (URDF rpy)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _skew(v: Arr) -> Arr:
    """[v]x, the matrix of v x . (3, 3)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _floats(text: str | None, n: int, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in (text or ' '.join(['0'] * n)).split())
    except ValueError:
        vals = ()
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ParameterError(f'urdf: {what} needs {n} finite numbers, got {text!r}')
    return vals


def _inertial(link: ET.Element) -> tuple[float, Arr, Arr]:
    """(mass kg, COM m, inertia about the COM kg m^2) of one URDF link, in its link frame, as
    PyBullet reads it; ParameterError for what PyBullet refuses or silently zeroes."""
    name = link.get('name', '')
    el = link.find('inertial')
    if el is None:                      # PyBullet's default (BulletUrdfImporter), not the spec's 0
        if name == 'world':
            return 0.0, np.zeros(3), np.zeros((3, 3))
        return 1.0, np.zeros(3), np.eye(3)
    o = el.find('origin')
    xyz = _floats(None if o is None else o.get('xyz'), 3, f'link {name} inertial origin xyz')
    rpy = _floats(None if o is None else o.get('rpy'), 3, f'link {name} inertial origin rpy')
    m_el, i_el = el.find('mass'), el.find('inertia')
    if m_el is None or i_el is None or m_el.get('value') is None:
        raise ParameterError(f'urdf: link {name!r}: <inertial> needs <mass value=...> and '
                             '<inertia>')
    (mass,) = _floats(m_el.get('value'), 1, f'link {name} mass value')
    if mass < 0.0:
        raise ParameterError(f'urdf: link {name!r} has a negative mass {mass} kg')
    keys = ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz')
    if any(i_el.get(k) is None for k in keys):
        raise ParameterError(f'urdf: link {name!r}: <inertia> needs all of {", ".join(keys)}')
    ixx, ixy, ixz, iyy, iyz, izz = (_floats(i_el.get(k), 1, f'link {name} inertia {k}')[0]
                                    for k in keys)
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    # PyBullet (BulletUrdfImporter::getMassAndInertia) keeps a diagonal tensor as given, else
    # keeps the diagonal of Bullet's Jacobi iteration and drops what is left off it; then it
    # tests the triangle inequality on those principal moments.
    if ixy == ixz == iyz == 0.0:
        (a, b, c), basis = (ixx, iyy, izz), np.eye(3)
    else:
        (a, b, c), basis = _bullet_diagonalize(inertia)
    if a < 0 or b < 0 or c < 0 or a > b + c or b > a + c or c > a + b:
        raise ParameterError(
            f'urdf: link {name!r}: inertia with principal moments ({a:g}, {b:g}, {c:g}) kg m^2 '
            'breaks the triangle inequality (each >= 0 and <= the sum of the other two); '
            'PyBullet would silently zero it: fix the URDF')
    R = _rpy_matrix(*rpy) @ basis
    return mass, np.array(xyz), R @ np.diag([a, b, c]) @ R.T


def _bullet_diagonalize(I: Arr, threshold: float = 1e-6, max_steps: int = 30
                        ) -> tuple[tuple[float, float, float], Arr]:
    """Principal moments and axes (columns) of a symmetric 3x3 tensor exactly as PyBullet's
    URDF importer gets them: btMatrix3x3::diagonalize(rot, 1e-6, 30), Jacobi rotations of the
    largest off-diagonal element until all are below threshold x trace, then one more.

    What is left off the diagonal (up to ~1e-6 of the trace) PyBullet drops; a URDF with small
    products of inertia (1e-9 kg m^2 on a 1e-2 link) then loses them, which changes M by ~1e-9,
    above the 1e-10 agreement this module keeps with the plant. Checked bit for bit against
    PyBullet's getDynamicsInfo (test_rigid_body)."""
    m = [[float(x) for x in row] for row in I]
    rot = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    eps = float(np.finfo(float).eps)
    step = max_steps
    while step > 0:
        p, q, r = 0, 1, 2                    # the largest off-diagonal element is [p][q]
        big = abs(m[0][1])
        if abs(m[0][2]) > big:
            p, q, r, big = 0, 2, 1, abs(m[0][2])
        if abs(m[1][2]) > big:
            p, q, r, big = 1, 2, 0, abs(m[1][2])
        tol = threshold * (abs(m[0][0]) + abs(m[1][1]) + abs(m[2][2]))
        if big <= tol:
            if big <= eps * tol:
                break
            step = 1                         # one last rotation
        mpq = m[p][q]
        theta = (m[q][q] - m[p][p]) / (2 * mpq)
        theta2 = theta * theta
        if theta2 * theta2 < 10 / eps:
            t = (1 / (theta + math.sqrt(1 + theta2)) if theta >= 0
                 else 1 / (theta - math.sqrt(1 + theta2)))
            cos = 1 / math.sqrt(1 + t * t)
        else:                                # nearly diagonal: large theta
            t = 1 / (theta * (2 + 0.5 / theta2))
            cos = 1 - 0.5 * t * t
        sin = cos * t
        m[p][q] = m[q][p] = 0.0
        m[p][p] -= t * mpq
        m[q][q] += t * mpq
        mrp, mrq = m[r][p], m[r][q]
        m[r][p] = m[p][r] = cos * mrp - sin * mrq
        m[r][q] = m[q][r] = cos * mrq + sin * mrp
        for row in rot:
            rp, rq = row[p], row[q]
            row[p], row[q] = cos * rp - sin * rq, cos * rq + sin * rp
        step -= 1
    return (m[0][0], m[1][1], m[2][2]), np.array(rot)


@dataclass(frozen=True)
class RigidBodyChain:
    """The constant data of an arm's rigid-body model, per moving joint, in ``joint_names`` order.

    Joint k: ``parent[k]`` is the index of its nearest moving ancestor (-1: the base);
    ``origin_xyz[k]`` (m) and ``origin_rot[k]`` (rotation matrix, rows) place its joint frame in
    that parent's link frame, fixed joints in between folded in; ``axis[k]`` is its unit axis in
    its link frame. Its link, with every fixed-joint descendant lumped in: ``mass[k]`` (kg),
    ``com[k]`` (m, link frame), ``inertia[k]`` (kg m^2 about the COM, link-frame axes).
    ``sweep`` lists the joints parents first (the order of the recursions).
    """

    joint_names: tuple[str, ...]
    parent: tuple[int, ...]
    origin_xyz: tuple[Vec3, ...]
    origin_rot: tuple[Mat3, ...]
    axis: tuple[Vec3, ...]
    mass: tuple[float, ...]
    com: tuple[Vec3, ...]
    inertia: tuple[Mat3, ...]
    sweep: tuple[int, ...]
    # Derived arrays for the algorithms (read-only; built once in __post_init__).
    _c: dict[str, Arr] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        if not all(len(t) == n for t in (self.parent, self.origin_xyz, self.origin_rot,
                                          self.axis, self.mass, self.com, self.inertia)):
            raise ParameterError(f'RigidBodyChain: every per-joint field needs {n} entries')
        if not all(-1 <= i < n for i in self.parent) or sorted(self.sweep) != list(range(n)) \
                or any(self.parent[k] >= 0 and self.sweep.index(self.parent[k]) >= i
                       for i, k in enumerate(self.sweep)):
            raise ParameterError('RigidBodyChain: parent must index the joints (-1: base) and '
                                 'sweep list every joint, parents first')
        E = np.array(self.origin_rot, dtype=float).reshape(n, 3, 3)
        a = np.array(self.axis, dtype=float).reshape(n, 3)
        if not np.allclose(np.linalg.norm(a, axis=1), 1.0, rtol=0.0, atol=1e-12):
            raise ParameterError(f'RigidBodyChain: joint axes must be unit vectors, got {a}')
        p = np.array(self.origin_xyz, dtype=float).reshape(n, 3)
        m = np.array(self.mass, dtype=float)
        c = np.array(self.com, dtype=float).reshape(n, 3)
        Ic = np.array(self.inertia, dtype=float).reshape(n, 3, 3)
        K = np.array([_skew(v) for v in a]).reshape(n, 3, 3)
        # Rodrigues: R_k = E_k (1 + sin q [a]x + (1 - cos q) [a]x^2) = E + sin q E1 + (1-cos q) E2
        E1, E2 = E @ K, E @ K @ K
        h = m[:, None] * c                                          # first moment m c (kg m)
        # inertia about the link origin: I_O = I_c + m (|c|^2 1 - c c^T)   (parallel axes)
        IO = Ic + m[:, None, None] * (np.einsum('ki,ki->k', c, c)[:, None, None] * np.eye(3)
                                      - c[:, :, None] * c[:, None, :])
        # subtree (composite) masses: constant, since no joint changes a mass
        mc = m.copy()
        for k in reversed(self.sweep):
            if self.parent[k] >= 0:
                mc[self.parent[k]] += mc[k]
        # m_c (|p|^2 1 - p p^T): the q-independent part of moving composite k to its parent
        Pshift = mc[:, None, None] * (np.einsum('ki,ki->k', p, p)[:, None, None] * np.eye(3)
                                      - p[:, :, None] * p[:, None, :])
        arrays = dict(E=E, E1=E1, E2=E2, a=a, p=p, m=m, h=h, IO=IO, mc=mc, Pshift=Pshift,
                      Sp=np.array([_skew(v) for v in p]).reshape(n, 3, 3), Sa=K)  # [p]x, [a]x
        for arr in arrays.values():
            arr.flags.writeable = False
        object.__setattr__(self, '_c', arrays)

    @property
    def n(self) -> int:
        """Number of joints (moving)."""
        return len(self.joint_names)

    @staticmethod
    def from_urdf(urdf: Path | str, joint_names: Sequence[str], payload_link: str = '',
                  payload_mass: float = 0.0) -> 'RigidBodyChain':
        """The chain of a URDF (a path, or the XML text itself if it starts with ``<``), joints
        in the order of ``joint_names`` (every revolute/continuous joint of the URDF, any order),
        with ``payload_mass`` (kg; 0: none) on ``payload_link`` as ``ArmPlant`` puts it there
        (module docstring). ParameterError naming the problem otherwise."""
        text = urdf if isinstance(urdf, str) and urdf.lstrip().startswith('<') \
            else read_urdf(urdf)
        names = tuple(joint_names)
        if len(names) == 0 or len(set(names)) != len(names):
            raise ParameterError(f'joint_names must be distinct and non-empty, got {names}')
        chain = Chain.from_urdf(text, names)
        if len(chain.moving) != len(names):
            moving = sorted(j.name for j in chain.moving)
            raise ParameterError(f'joint_names {list(names)} must be the URDF\'s revolute '
                                 f'joints {moving}, in any order')
        if not (math.isfinite(payload_mass) and payload_mass >= 0.0):
            raise ParameterError(f'payload_mass must be finite and >= 0, got {payload_mass}')
        robot = ET.fromstring(text)
        links = {ln.get('name', ''): ln for ln in robot.findall('link')}
        # Per link: (moving joint whose link it is rigid with, -1: the base; its frame there).
        body: dict[str, tuple[int, Arr, Arr]] = {chain.root: (-1, np.eye(3), np.zeros(3))}
        n = len(names)
        parent, E, p = [0] * n, [np.eye(3)] * n, [np.zeros(3)] * n
        sweep: list[int] = []
        for j in chain.joints:                     # tree order: parents first
            b, Rb, pb_ = body[j.parent]
            R_o, p_o = Rb @ _quat_matrix(j.quat), Rb @ np.array(j.xyz) + pb_
            if j.index >= 0:
                parent[j.index], E[j.index], p[j.index] = b, R_o, p_o
                sweep.append(j.index)
                body[j.child] = (j.index, np.eye(3), np.zeros(3))
            else:
                body[j.child] = (b, R_o, p_o)
        if payload_mass > 0.0 and payload_link not in {j.child for j in chain.joints}:
            raise ParameterError(f'payload_link {payload_link!r} is not a child link of the URDF'
                                 f'; links: {sorted(j.child for j in chain.joints)}')
        # Lump every link into its moving body: sum of masses, first moments, origin inertias.
        m_sum, h_sum, I_sum = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3, 3))
        for name, el in links.items():
            if name not in body:
                raise ParameterError(f'urdf: link {name!r} is not connected to the chain')
            mass, com, inertia = _inertial(el)     # checked even on the base: it is URDF data
            if name == payload_link and payload_mass > 0.0:
                r2 = PAYLOAD_RADIUS * PAYLOAD_RADIUS
                mass, inertia = payload_mass, 0.4 * payload_mass * r2 * np.eye(3)
            k, Rb, pb_ = body[name]
            if k < 0:
                continue
            cb = Rb @ com + pb_
            m_sum[k] += mass
            h_sum[k] += mass * cb
            I_sum[k] += Rb @ inertia @ Rb.T + mass * (cb @ cb * np.eye(3) - np.outer(cb, cb))
        com_k = [h_sum[k] / m_sum[k] if m_sum[k] > 0.0 else np.zeros(3) for k in range(n)]
        I_com = [I_sum[k] - m_sum[k] * (c @ c * np.eye(3) - np.outer(c, c))
                 for k, c in enumerate(com_k)]

        def vec(v: Arr) -> Vec3:
            return (float(v[0]), float(v[1]), float(v[2]))

        def mat(M: Arr) -> Mat3:
            return (vec(M[0]), vec(M[1]), vec(M[2]))

        axes = {j.index: j.axis for j in chain.moving}
        return RigidBodyChain(
            joint_names=names, parent=tuple(parent), origin_xyz=tuple(vec(v) for v in p),
            origin_rot=tuple(mat(R) for R in E), axis=tuple(axes[k] for k in range(n)),
            mass=tuple(float(x) for x in m_sum), com=tuple(vec(c) for c in com_k),
            inertia=tuple(mat(I) for I in I_com), sweep=tuple(sweep))

    @staticmethod
    def from_arm(arm: str, payload_mass: float = 0.0, payload_link: str = ''
                 ) -> 'RigidBodyChain':
        """The chain of an arm (:func:`tsmc_ros.io.arm.load_arm`: shipped name or folder), in its
        joint order, the payload on its tool link unless ``payload_link`` is given (as
        ``PlantParams`` defaults it)."""
        a = load_arm(arm)
        return RigidBodyChain.from_urdf(a.urdf, a.joint_names, payload_link or a.tool_link,
                                        payload_mass)


@dataclass(frozen=True)
class BatchInertia:
    """Per-run inertial parameters of one chain structure (batch last): what differs between
    the runs of a batch when their payloads do. m (n, B) kg, h = m c (n, 3, B) kg m, I_O about
    each link origin (n, 3, 3, B) kg m^2, subtree masses mc (n, B), Pshift (n, 3, 3, B)."""

    m: Arr
    h: Arr
    IO: Arr
    mc: Arr
    Pshift: Arr


_STRUCTURE = ('joint_names', 'parent', 'origin_xyz', 'origin_rot', 'axis', 'sweep')


def stack_inertia(chains: Sequence[RigidBodyChain]) -> BatchInertia:
    """The inertial parameters of ``chains`` (one per run, the same joints, frames and axes:
    e.g. one arm with different payloads) side by side; ParameterError otherwise. Computing with
    them equals computing each run with its own chain, bit for bit (the same elementwise
    operations)."""
    first = chains[0]
    for ch in chains[1:]:
        if any(getattr(ch, f) != getattr(first, f) for f in _STRUCTURE):
            raise ParameterError('stack_inertia: the chains differ in structure (joints, frames '
                                 'or axes); only their inertial parameters may differ')
    arrays = [np.stack([ch._c[k] for ch in chains], axis=-1)
              for k in ('m', 'h', 'IO', 'mc', 'Pshift')]
    return BatchInertia(*arrays)


# -- the algorithms --------------------------------------------------------------------------------
#
# Internally the batch axis is LAST: a 3-vector per state is (3, B), a 3x3 matrix (3, 3, B), per
# joint (n, 3, B). Every step is then an elementwise ufunc over contiguous runs of B (a 3x3
# product this way is 3x faster at B = 1000 than numpy's stacked (B, 3, 3) matmul), and no BLAS
# call sees B, so each state's result does not depend on the batch it is in: bit for bit the
# result of the same state alone (test_rigid_body).

def _batch(chain: RigidBodyChain, what: str, *xs: object) -> tuple[list[Arr], bool]:
    """The arrays as (n, B) float64 (batch last) and whether the input was unbatched (n,);
    ParameterError unless every one is (n,) or (B, n) with one common shape."""
    n = chain.n
    arrs = [np.asarray(x, dtype=np.float64) for x in xs]
    shape = arrs[0].shape
    if not ((len(shape) == 1 and shape[0] == n) or (len(shape) == 2 and shape[1] == n)) or any(
            a.shape != shape for a in arrs[1:]):
        raise ParameterError(f'{what}: {", ".join(f"shape {a.shape}" for a in arrs)}; each must '
                             f'be (n,) or (B, n) with n = {n} joints, all the same shape')
    single = len(shape) == 1
    return [np.ascontiguousarray(a[:, None] if single else a.T) for a in arrs], single


def _mv(R: Arr, x: Arr) -> Arr:
    """R x for (3, 3, B) and (3, B) (or broadcastable): (3, B)."""
    return (R * x[None, :, :]).sum(axis=1)


def _mtv(R: Arr, x: Arr) -> Arr:
    """R^T x for (3, 3, B) and (3, B): (3, B)."""
    return (R * x[:, None, :]).sum(axis=0)


_ROT1 = np.array([[1, 2, 0], [2, 0, 1]])      # a x b = a[1 2 0] b[2 0 1] - a[2 0 1] b[1 2 0]
_ROT2 = _ROT1[::-1].copy()


def _cross(a: Arr, b: Arr) -> Arr:
    """a x b, vectors along axis -2 (batch last), broadcastable shapes; 4 numpy calls (the
    per-component form takes 16, and at small B each call costs more than its arithmetic)."""
    t = a[..., _ROT1, :] * b[..., _ROT2, :]
    return t[..., 0, :, :] - t[..., 1, :, :]


def _rotations(chain: RigidBodyChain, q: Arr) -> Arr:
    """R[k]: link k's frame in its parent link's frame, (n, 3, 3, B), for q (n, B) rad."""
    c = chain._c
    s = np.sin(q)[:, None, None, :]
    v = (2.0 * np.sin(0.5 * q) ** 2)[:, None, None, :]       # 1 - cos q, accurate near 0
    R = s * c['E1'][..., None]            # in place below: fewer large temporaries (at B = 1000
    R += c['E'][..., None]                # each is 9 n B doubles, fresh pages from the OS)
    R += v * c['E2'][..., None]
    return R


def mass_matrix(chain: RigidBodyChain, q: NDArray[np.float64] | Sequence[float],
                inertia: BatchInertia | None = None) -> NDArray[np.float64]:
    """Joint-space inertia matrix M(q) (composite-rigid-body algorithm), link side only.

    q: (B, n) or (n,) joint positions (rad), ``chain.joint_names`` order; ``inertia``: per-run
    inertial parameters (:func:`stack_inertia`, B runs) instead of the chain's.
    Returns M: (B, n, n) or (n, n), kg m^2, symmetric positive definite.
    """
    (qT,), single = _batch(chain, 'mass_matrix(q)', q)
    _check_inertia(inertia, *qT.shape)
    M = _crba(chain, qT, _rotations(chain, qT), inertia)
    return M[:, :, 0] if single else np.ascontiguousarray(M.transpose(2, 0, 1))


def mass_matrix_and_bias(chain: RigidBodyChain, q: NDArray[np.float64],
                         q_dot: NDArray[np.float64], g: float = 9.81,
                         inertia: BatchInertia | None = None
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(mass_matrix(chain, q, inertia), bias_forces(chain, q, q_dot, g, inertia))`` for (B, n)
    states, the link rotations computed once (a simulator needs both every step)."""
    (qT, qd), _ = _batch(chain, 'mass_matrix_and_bias(q, q_dot)', q, q_dot)
    _check_inertia(inertia, *qT.shape)
    R = _rotations(chain, qT)
    M = _crba(chain, qT, R, inertia)
    h = _rnea(chain, qT, qd, None, float(g), inertia, R)
    return np.ascontiguousarray(M.transpose(2, 0, 1)), np.ascontiguousarray(h.T)


def _crba(chain: RigidBodyChain, qT: Arr, R: Arr, inertia: BatchInertia | None) -> Arr:
    """The composite-rigid-body recursion on (n, B) positions with their rotations R; M as
    (n, n, B)."""
    c, par = chain._c, chain.parent
    n, B = qT.shape
    a, p = c['a'][:, :, None], c['p'][:, :, None]
    mc = c['mc'][:, None] if inertia is None else inertia.mc                # (n, 1 | B)
    Pshift = c['Pshift'][..., None] if inertia is None else inertia.Pshift
    Sp, Sa = c['Sp'][..., None], c['Sa'][..., None]                  # [p]x, [a]x (n, 3, 3, 1)
    # composite body of each subtree in its link frame: first moment h_c = sum m c (kg m) and
    # inertia I_c about the link origin (kg m^2); children are added in as the sweep returns
    if inertia is None:
        hc = np.repeat(c['h'][:, :, None], B, axis=2)
        Ic = np.repeat(c['IO'][:, :, :, None], B, axis=3)
    else:
        hc, Ic = inertia.h.copy(), inertia.IO.copy()
    M = np.empty((n, n, B))
    eye = np.eye(3)[:, :, None]
    for k in reversed(chain.sweep):              # children first: composite k is complete here
        # momentum of composite k at unit q_dot_k about link k's origin: L = I_c a, P = a x h_c
        L = _mv(Ic[k], a[k])
        P = _mv(Sa[k], hc[k])
        M[k, k] = (L * a[k]).sum(axis=0)
        j = k
        while par[j] >= 0:                       # carried to each ancestor and projected
            P = _mv(R[j], P)
            L = _mv(R[j], L) + _mv(Sp[j], P)     # R L + p x (R P)
            j = par[j]
            M[j, k] = M[k, j] = (L * a[j]).sum(axis=0)
        i = par[k]
        if i >= 0:                               # composite k into its parent i:
            Rk = R[k]                            # h' = R h + m p, I' = R I R^T + shift terms
            hr = _mv(Rk, hc[k])
            hc[i] += hr + p[k] * mc[k]
            RI = (Rk[:, :, None, :] * Ic[k][None, :, :, :]).sum(axis=1)        # R I
            RIRt = (RI[:, None, :, :] * Rk[None, :, :, :]).sum(axis=2)        # (R I) R^T
            outer = p[k][:, None, :] * hr[None, :, :]                          # p (R h)^T
            Ic[i] += (RIRt + Pshift[k] + 2.0 * (p[k] * hr).sum(axis=0) * eye
                      - outer - outer.transpose(1, 0, 2))
    return M


def inverse_dynamics(chain: RigidBodyChain, q: NDArray[np.float64] | Sequence[float],
                     q_dot: NDArray[np.float64] | Sequence[float],
                     q_ddot: NDArray[np.float64] | Sequence[float], g: float = 9.81
                     ) -> NDArray[np.float64]:
    """Joint torques tau = M(q) q_ddot + C(q, q_dot) q_dot + g(q) (recursive Newton-Euler).

    q (rad), q_dot (rad/s), q_ddot (rad/s^2): (B, n) or (n,) each, ``chain.joint_names`` order;
    g: gravitational acceleration (m/s^2) along -z of the base. Returns tau: (B, n) or (n,), N m.
    """
    (qT, qd, qdd), single = _batch(chain, 'inverse_dynamics(q, q_dot, q_ddot)', q, q_dot,
                                   q_ddot)
    tau = _rnea(chain, qT, qd, qdd, float(g))
    return tau[:, 0] if single else np.ascontiguousarray(tau.T)


def bias_forces(chain: RigidBodyChain, q: NDArray[np.float64] | Sequence[float],
                q_dot: NDArray[np.float64] | Sequence[float], g: float = 9.81,
                inertia: BatchInertia | None = None) -> NDArray[np.float64]:
    """h(q, q_dot) = C(q, q_dot) q_dot + g(q): the torques at q_ddot = 0 (recursive Newton-Euler).

    q (rad), q_dot (rad/s): (B, n) or (n,) each, ``chain.joint_names`` order; g (m/s^2) along -z
    of the base (g = 0: the Coriolis and centrifugal torques alone); ``inertia``: per-run
    inertial parameters (:func:`stack_inertia`). Returns h: (B, n) or (n,), N m.
    """
    (qT, qd), single = _batch(chain, 'bias_forces(q, q_dot)', q, q_dot)
    _check_inertia(inertia, *qT.shape)
    h = _rnea(chain, qT, qd, None, float(g), inertia)
    return h[:, 0] if single else np.ascontiguousarray(h.T)


def _check_inertia(inertia: BatchInertia | None, n: int, B: int) -> None:
    if inertia is not None and inertia.m.shape != (n, B):
        raise ParameterError(f'inertia is for {inertia.m.shape[1]} runs of {inertia.m.shape[0]} '
                             f'joints; the state has {B} of {n}')


def _rnea(chain: RigidBodyChain, q: Arr, qd: Arr, qdd: Arr | None, g: float,
          inertia: BatchInertia | None = None, R: Arr | None = None) -> Arr:
    """Recursive Newton-Euler on (n, B) arrays (batch last); qdd None: zero. Returns (n, B).

    Forward, per link k in its own frame: angular velocity w, angular acceleration wd, linear
    acceleration a of its origin (the base accelerates upward at g: gravity). Then the force F
    and the moment N about the origin that make link k move so; backward, each link's totals
    are carried to its parent, and tau_k = a_k . N_k.
    """
    c, par = chain._c, chain.parent
    n, B = q.shape
    R = _rotations(chain, q) if R is None else R
    ax, Sp = c['a'][:, :, None], c['Sp'][..., None]                # a_k, [p_k]x
    W, WD, A = np.empty((n, 3, B)), np.empty((n, 3, B)), np.empty((n, 3, B))
    a0 = np.array([[0.0], [0.0], [g]])
    for k in chain.sweep:
        Rk = R[k]
        i = par[k]
        wq = ax[k] * qd[k]                                       # a_k q_dot_k
        if i < 0:                                                # on the base: at rest, but
            A[k] = _mtv(Rk, a0)                                  # accelerating up at g
            W[k] = wq
            WD[k] = 0.0 if qdd is None else ax[k] * qdd[k]
            continue
        wp, wdp = W[i], WD[i]
        # a_k = R^T (a_i + wd_i x p + w_i x (w_i x p)), with x x p = -[p]x x
        A[k] = _mtv(Rk, A[i] - _mv(Sp[k], wdp) - _cross(wp, _mv(Sp[k], wp)))
        w_in = _mtv(Rk, wp)                                      # R^T w_i
        W[k] = w_in + wq
        wd = _mtv(Rk, wdp) + _cross(w_in, wq)
        WD[k] = wd if qdd is None else wd + ax[k] * qdd[k]
    # Every link at once: F = m a + wd x h + w x (w x h);  N = I_O wd + w x (I_O w) + h x a
    if inertia is None:
        m, h, IO = c['m'][:, None, None], c['h'][:, :, None], c['IO'][:, :, :, None]
    else:
        m, h, IO = inertia.m[:, None, :], inertia.h, inertia.IO
    F = m * A + _cross(WD, h) + _cross(W, _cross(W, h))
    N = ((IO * WD[:, None, :, :]).sum(axis=2) + _cross(W, (IO * W[:, None, :, :]).sum(axis=2))
         + _cross(h, A))
    tau = np.empty((n, B))
    for k in reversed(chain.sweep):
        tau[k] = (N[k] * ax[k]).sum(axis=0)
        i = par[k]
        if i >= 0:
            Fp = _mv(R[k], F[k])
            F[i] += Fp
            N[i] += _mv(R[k], N[k]) + _mv(Sp[k], Fp)
    return tau
