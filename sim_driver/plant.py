"""Simulated test bed (docs/MODEL.md section 2): a PyBullet arm, DC motors, harmonic drives.

Pure (PyBullet + numpy, no rclpy). The driver node and the in-process experiment backend both use
:class:`ArmPlant` through the same calls, so they produce the same floats for the same commands.

Model (the paper's eq. 3-8, per joint, joint side; G = gear ratio, motor turns per joint turn):

    (M(q) + G^2 Jm) q_ddot + C(q, q_dot) q_dot + g(q) + (B + G^2 Bm) q_dot + Fc(q_dot)
        = G Kt i + tau_dist,          i = lag(sat(u)),   Fc(q_dot) = G fc_m tanh(q_dot / v_c)

with fc_m the motor-side Coulomb level of the direction of motion (``motor_coulomb`` for
q_dot >= 0, ``motor_coulomb_negative`` below; equal on a symmetric arm).

PyBullet knows M and h = C q_dot + g but has no rotor inertia. Each physics substep of length dt
therefore solves for the acceleration itself,

    (M + G^2 Jm + dt D) q_ddot* = G Kt i + tau_dist - F(q_dot) - h,
    F = (B + G^2 Bm) q_dot + Fc(q_dot),   D = dF/dq_dot,

and hands PyBullet tau = M q_ddot* + h in TORQUE_CONTROL, so PyBullet's own integrator produces
exactly q_ddot*. The rotor inertia enters exactly (no one-step-delayed acceleration). The friction
is linearly implicit (the dt D term): the smoothed Coulomb slope fc/v_c = 1000 N m s/rad makes an
explicit friction step unstable at dt = 1 ms; with friction off, D = 0 and the solve is the plain
(M + G^2 Jm)^-1 of docs/MODEL.md section 2.

Encoder: positions are whole counts times the resolution, y = rint((q + n) / res) * res with
n ~ N(0, encoder_noise^2) (seeded; off by default).
"""
from __future__ import annotations

import dataclasses
import math
import operator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pybullet as pb
from numpy.typing import NDArray

from sim_driver.kinematics import SHIPPED_URDF
from sim_driver.rigid_body import PAYLOAD_RADIUS
from tsmc_ros.io.arm import DEFAULT_ARM, DRIVE_KEYS, SENSOR_KEYS, load_arm
from tsmc_ros.io.config import default_field, flatten, node_defaults
from tsmc_ros.errors import ParameterError, PlantDivergedError

Vec = NDArray[np.float64]

DEFAULT_URDF = SHIPPED_URDF                      # the default arm's URDF
DISTURBANCE_TYPES = ('none', 'sine', 'step', 'pulse', 'noise')

# Keys of config/sim_driver.yaml that belong to the driver node, not to the plant.
DRIVER_KEYS = frozenset({
    'mode', 'duration', 'seed', 'watchdog_timeout', 'lockstep_timeout', 'lockstep_retries',
    'lockstep_busy_wait',
    'startup_timeout', 'wait_for_subscribers', 'wait_for_recorder', 'discovery_wait', 'deadline',
    'publish_velocity',
    'diagnostics_period', 'sched_priority', 'gc_freeze', 'timer_slack_ns', 'cpu_affinity',
    'use_sim_time',
    'start_type_description_service',
    'tf_rate',
})

# Per-joint parameters: a scalar is broadcast to every joint.
_PER_JOINT = (*DRIVE_KEYS, *SENSOR_KEYS, 'disturbance_amplitude', 'initial_position',
              'initial_velocity')
# Per-joint parameters whose default is the arm's table (arm.yaml); the others default to zeros.
_FROM_ARM = frozenset((*DRIVE_KEYS, *SENSOR_KEYS))


def _default(name: str) -> Any:
    """A plant parameter's default: config/sim_driver.yaml (a per-joint one that the file leaves
    out is the arm's: its arm.yaml)."""
    return default_field('sim_driver', name)


@dataclass(frozen=True)
class PlantParams:
    """Parameters of the simulated arm (docs/MODEL.md §2).

    The arm (``arm``: a shipped arm's name or a folder of the user's, see :mod:`tsmc_ros.io.arm`)
    gives the URDF, the joint names, the tool link and the drive and sensor table; a field left
    empty (``()`` / ``''``) takes the arm's value, one given overrides it. Per-joint values are
    tuples of length n = len(joint_names), joint side unless said otherwise.
    """

    arm: str = _default('arm')                       # shipped arm name or folder path
    urdf: str = _default('urdf')                     # '' = the arm's URDF
    joint_names: tuple[str, ...] = ()                # () = the arm's, in controller order
    rate: float = _default('rate')                   # control rate 1/T (Hz)
    physics_dt: float = _default('physics_dt')       # physics step dt (s); T/dt must be an integer
    gravity: float = _default('gravity')             # m/s^2, along -z of the base
    gui: bool = _default('gui')                      # PyBullet GUI instead of DIRECT
    torque_constant: tuple[float, ...] = ()          # Kt (N m/A)
    rotor_inertia: tuple[float, ...] = ()            # Jm, rotor + wave generator (kg m^2)
    motor_viscous: tuple[float, ...] = ()            # Bm, motor side (N m s/rad)
    gear_ratio: tuple[float, ...] = ()               # G, motor turns per joint turn
    joint_viscous: tuple[float, ...] = ()            # B, joint side (N m s/rad)
    motor_coulomb: tuple[float, ...] = ()            # fc_m, Coulomb at the motor, q_dot > 0 (N m)
    motor_coulomb_negative: tuple[float, ...] = ()   # its magnitude for q_dot < 0; () = same
    coulomb_velocity: tuple[float, ...] = ()         # v_c, tanh smoothing at the joint (rad/s)
    current_limit: tuple[float, ...] = ()            # i_max (A)
    encoder_resolution: tuple[float, ...] = ()       # rad per count at the joint
    encoder_noise: float = _default('encoder_noise')  # std of position noise before counting (rad)
    payload_mass: float = _default('payload_mass')   # point mass at payload_link (kg)
    payload_link: str = _default('payload_link')     # '' = the arm's tool link
    disturbance_type: str = _default('disturbance_type')  # none | sine | step | pulse | noise
    disturbance_amplitude: tuple[float, ...] = ()    # joint torque (N m): amplitude / std; () = 0
    disturbance_frequency: float = _default('disturbance_frequency')  # sine frequency (Hz)
    disturbance_start: float = _default('disturbance_start')  # sim time it starts (s)
    disturbance_duration: float = _default('disturbance_duration')  # s; 0 = to the end
    current_lag: float = _default('current_lag')     # current-loop time constant (s); 0 = none
    initial_position: tuple[float, ...] = ()         # q(0) (rad); () = 0
    initial_velocity: tuple[float, ...] = ()         # q_dot(0) (rad/s); () = 0

    def __post_init__(self) -> None:
        fill = object.__setattr__                 # frozen: the arm's values fill empty fields
        if not self.arm:
            fill(self, 'arm', DEFAULT_ARM)
        arm = load_arm(self.arm)
        if not self.joint_names:
            fill(self, 'joint_names', arm.joint_names)
        if not self.payload_link:
            fill(self, 'payload_link', arm.tool_link)
        n = len(self.joint_names)
        given = {name for name in _PER_JOINT if len(getattr(self, name))}
        for name in _PER_JOINT:
            if name in given:
                continue
            if name == 'motor_coulomb_negative':
                # () = symmetric (motor_coulomb both ways); an asymmetric arm's own table applies
                # unless motor_coulomb itself is given
                if name in arm.drive and 'motor_coulomb' not in given and n == arm.n:
                    fill(self, name, arm.drive[name])
            elif name in _FROM_ARM:
                if n == arm.n:                # another joint count: the table must be given
                    fill(self, name, arm.drive[name])
            else:
                fill(self, name, (0.0,) * n)
        if n == 0 or len(set(self.joint_names)) != n:
            raise ParameterError(f'joint_names must be distinct and non-empty, got {self.joint_names}')
        for name in _PER_JOINT:
            v = getattr(self, name)
            if len(v) != n and not (name == 'motor_coulomb_negative' and len(v) == 0):
                raise ParameterError(f'{name} needs {n} values (one per joint), got {list(v)}')
            if not all(math.isfinite(x) for x in v):
                raise ParameterError(f'{name} must be finite, got {list(v)}')
        positive = ('torque_constant', 'gear_ratio', 'coulomb_velocity', 'current_limit',
                    'encoder_resolution')
        for name in positive:
            if any(x <= 0.0 for x in getattr(self, name)):
                raise ParameterError(f'{name} must be > 0, got {list(getattr(self, name))}')
        for name in ('rotor_inertia', 'motor_viscous', 'joint_viscous', 'motor_coulomb',
                     'motor_coulomb_negative'):
            if any(x < 0.0 for x in getattr(self, name)):
                raise ParameterError(f'{name} must be >= 0, got {list(getattr(self, name))}')
        for name in ('encoder_noise', 'payload_mass', 'current_lag', 'disturbance_frequency',
                     'disturbance_start', 'disturbance_duration'):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0.0:
                raise ParameterError(f'{name} must be finite and >= 0, got {v}')
        if not math.isfinite(self.gravity):
            raise ParameterError(f'gravity must be finite, got {self.gravity}')
        if not (math.isfinite(self.rate) and self.rate > 0.0):
            raise ParameterError(f'rate must be > 0 Hz, got {self.rate}')
        if not (math.isfinite(self.physics_dt) and self.physics_dt > 0.0):
            raise ParameterError(f'physics_dt must be > 0 s, got {self.physics_dt}')
        if self.disturbance_type not in DISTURBANCE_TYPES:
            raise ParameterError(f'disturbance_type must be one of {DISTURBANCE_TYPES}, '
                                 f'got {self.disturbance_type!r}')
        if self.disturbance_type == 'pulse' and self.disturbance_duration <= 0.0:
            raise ParameterError('disturbance_type pulse needs disturbance_duration > 0 s '
                                 f'(got {self.disturbance_duration}); use step for no end')
        self.substeps  # validates the period / physics step ratio

    # -- derived -------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    @property
    def period_ns(self) -> int:
        """Control period T in integer nanoseconds (stamps are k * period_ns)."""
        return int(round(1e9 / self.rate))

    @property
    def period(self) -> float:
        """Control period T (s), = period_ns * 1e-9."""
        return self.period_ns * 1e-9

    @property
    def substeps(self) -> int:
        """Physics steps per control period; ParameterError unless T / dt is an integer."""
        ratio = (1.0 / self.rate) / self.physics_dt
        m = int(round(ratio))
        if m < 1 or abs(ratio - m) > 1e-9 * max(1.0, ratio):
            raise ParameterError(
                f'control period 1/rate = {1.0 / self.rate:g} s is not an integer multiple of '
                f'physics_dt = {self.physics_dt:g} s (ratio {ratio:.6g}); choose rate and '
                f'physics_dt so that 1/(rate * physics_dt) is a whole number')
        return m

    @property
    def urdf_path(self) -> Path:
        """Resolved URDF file."""
        return Path(self.urdf).expanduser() if self.urdf else load_arm(self.arm).urdf

    # -- construction --------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, params: Mapping[str, Any]) -> 'PlantParams':
        """Build from a flat (``a.b``) or nested dict with the keys of ``config/sim_driver.yaml``.

        Accepts the whole YAML document, its ``ros__parameters`` mapping or a flat dict of ROS
        parameters. Driver-only keys are ignored; unknown keys are a ParameterError (typos).
        Per-joint values may be scalars (broadcast) or lists of length n.
        """
        d: Mapping[str, Any] = params
        if 'sim_driver' in d and isinstance(d['sim_driver'], Mapping):
            d = d['sim_driver']
        if 'ros__parameters' in d and isinstance(d['ros__parameters'], Mapping):
            d = d['ros__parameters']
        flat = flatten(dict(d))
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(k for k in flat if k not in fields and k not in DRIVER_KEYS
                         and not k.startswith('qos_overrides.'))
        if unknown:
            raise ParameterError(f'unknown sim_driver parameter(s) {unknown}; known: '
                                 f'{sorted(fields)} and {sorted(DRIVER_KEYS)}')
        arm = str(flat.get('arm') or DEFAULT_ARM)
        names = flat.get('joint_names') or load_arm(arm).joint_names
        if isinstance(names, str) or not all(isinstance(x, str) for x in names):
            raise ParameterError(f'joint_names must be a list of strings, got {names!r}')
        n = len(names)
        kw: dict[str, Any] = {'arm': arm, 'joint_names': tuple(names)}
        for key, value in flat.items():
            if key not in fields or key in ('joint_names', 'arm'):
                continue
            try:
                if key in _PER_JOINT:
                    if isinstance(value, (int, float)) and not isinstance(value, bool):
                        kw[key] = (float(value),) * n
                    else:
                        kw[key] = tuple(float(x) for x in value)
                elif key in ('urdf', 'payload_link', 'disturbance_type'):
                    kw[key] = str(value)
                elif key == 'gui':
                    if not isinstance(value, bool):
                        raise TypeError('expected true or false')
                    kw[key] = value
                else:
                    if isinstance(value, bool):
                        raise TypeError('expected a number')
                    kw[key] = float(value)
            except (TypeError, ValueError) as exc:
                raise ParameterError(f'sim_driver parameter {key} = {value!r}: {exc}') from exc
        return cls(**kw)

    @classmethod
    def default(cls) -> 'PlantParams':
        """The values of the installed ``config/sim_driver.yaml`` (and the arm's it leaves out)."""
        return cls.from_dict(node_defaults('sim_driver'))

    def to_dict(self) -> dict[str, Any]:
        """Flat dict of ROS-parameter-compatible values (lists, not tuples)."""
        return {k: (list(v) if isinstance(v, tuple) else v)
                for k, v in dataclasses.asdict(self).items()}


def solve_spd(A: Vec, b: Vec) -> Vec:
    """x = A^-1 b (shape (n,)) for a symmetric positive definite (n, n) A; numpy in and out."""
    return np.array(_solve_shifted(A.tolist(), [0.0] * len(b), np.asarray(b).tolist()))


def _solve_shifted(M: Sequence[Sequence[float]], d: Sequence[float],
                   b: Sequence[float]) -> list[float]:
    """x = (M + diag(d))^-1 b in Python floats: M n rows of n values, d and b n values each.

    n = 3 by cofactors: np.linalg.solve's dispatch costs ~7-30 us per call on a 3x3 here, the
    cofactors ~1 us. The actuator matrix A = M + diag(G^2 Jm + dt dF/dq_dot) is SPD and well
    conditioned (the rotor term dominates), so the explicit inverse loses nothing measurable.
    A singular A gives NaNs, which the caller reports as a divergence. Other n go to numpy.
    """
    if len(b) != 3:
        try:
            return np.linalg.solve(np.array(M, dtype=float) + np.diag(d), b).tolist()
        except np.linalg.LinAlgError:        # singular, or NaNs in A or b
            return [math.nan] * len(b)
    x1, x2, x3, det = cofactor_solve3(M, d, b)
    if det == 0.0:
        return [math.nan] * 3
    return [x1 / det, x2 / det, x3 / det]


def cofactor_solve3(M: Any, d: Any, b: Any) -> tuple[Any, Any, Any, Any]:
    """(M + diag(d)) x = b for n = 3 by cofactors: the numerators of x1, x2, x3 and the
    determinant (x_i = numerator_i / det). M indexes as M[r][c], d and b as d[r]: Python lists
    (ArmPlant) or arrays, and plain indexing and arithmetic, so :mod:`sim_driver.batch_kernels`
    compiles this same function for BatchPlant: the same operations in the same order."""
    a11, a22, a33 = M[0][0] + d[0], M[1][1] + d[1], M[2][2] + d[2]
    a12, a13, a21, a23, a31, a32 = M[0][1], M[0][2], M[1][0], M[1][2], M[2][0], M[2][1]
    b1, b2, b3 = b[0], b[1], b[2]
    c11 = a22 * a33 - a23 * a32
    c12 = a23 * a31 - a21 * a33
    c13 = a21 * a32 - a22 * a31
    det = a11 * c11 + a12 * c12 + a13 * c13
    return (c11 * b1 + (a13 * a32 - a12 * a33) * b2 + (a12 * a23 - a13 * a22) * b3,
            c12 * b1 + (a11 * a33 - a13 * a31) * b2 + (a13 * a21 - a11 * a23) * b3,
            c13 * b1 + (a12 * a31 - a11 * a32) * b2 + (a11 * a22 - a12 * a21) * b3, det)


def _mat_vec_add(M: Sequence[Sequence[float]], x: Sequence[float],
                 h: Sequence[float]) -> list[float]:
    """M x + h in Python floats (M n rows of n values; x, h n values); unrolled for n = 3."""
    if len(x) == 3:
        x1, x2, x3 = x
        return [m1 * x1 + m2 * x2 + m3 * x3 + hj for (m1, m2, m3), hj in zip(M, h)]
    return [sum(map(operator.mul, row, x)) + hj for row, hj in zip(M, h)]


def _finite(xs: Sequence[float]) -> bool:
    return all(map(math.isfinite, xs))


class _StateArray:
    """Read-only public state of :class:`ArmPlant`: an (n,) float array built from the list
    ``_<name>_list`` on the first read after each step, and the same object until the next.

    The step works on plain float lists (cheaper than numpy for n = 3); most samples read only
    some of the arrays.
    """

    def __init__(self, doc: str) -> None:
        self.__doc__ = doc

    def __set_name__(self, owner: type, name: str) -> None:
        self.name, self.list_attr, self.cache_attr = name, f'_{name}_list', f'_{name}_array'

    def __get__(self, obj: object, objtype: type | None = None) -> Any:
        if obj is None:
            return self
        a = getattr(obj, self.cache_attr)
        if a is None:
            a = np.array(getattr(obj, self.list_attr))
            setattr(obj, self.cache_attr, a)
        return a

    def __set__(self, obj: object, value: object) -> None:
        raise AttributeError(f'ArmPlant.{self.name} is read-only (set by step() and reset())')


class ArmPlant:
    """The simulated arm with its drives and encoders, advanced one control period at a time.

    State after construction or :meth:`reset`: q = initial_position (0), q_dot = initial_velocity
    (0), t = 0, k = 0. ``step(u)`` applies armature current u (A, shape (n,)) over [t_k, t_k+1].
    Bit-for-bit deterministic for the same params, seed and command sequence.

    The per-step arithmetic runs on Python floats (for n = 3, each numpy call costs more than the
    arithmetic it does). The state vectors are kept as lists; the public numpy arrays q, q_dot,
    q_ddot, current and tau_joint ((n,) float64) are built on first read after each step (most
    callers read only some of them) and then returned as the same object until the next step.
    """

    def __init__(self, params: PlantParams, seed: int = 0) -> None:
        self.params = params
        self.seed = int(seed)
        p = params
        self._n = p.n
        self._m = p.substeps
        self._dt = p.physics_dt
        self._T = p.period
        self._period_ns = p.period_ns
        # Actuator table (joint side).
        G = np.asarray(p.gear_ratio)
        GKt = G * np.asarray(p.torque_constant)
        self._Jr = G * G * np.asarray(p.rotor_inertia)                    # reflected rotor inertia
        Bv = np.asarray(p.joint_viscous) + G * G * np.asarray(p.motor_viscous)
        Fc = G * np.asarray(p.motor_coulomb)                              # Coulomb at the joint
        Fn = G * np.asarray(p.motor_coulomb_negative or p.motor_coulomb)  # ... for q_dot < 0
        vc = np.asarray(p.coulomb_velocity)
        # Per joint j: (G Kt, B + G^2 Bm, Fc, Fc / v_c, Fn, Fn / v_c, v_c, G^2 Jm) as Python
        # floats for step().
        self._act = tuple(zip(*(a.tolist() for a in (GKt, Bv, Fc, Fc / vc, Fn, Fn / vc, vc,
                                                      self._Jr))))
        self._GKt = GKt.tolist()
        self._imax = p.current_limit
        self._res = p.encoder_resolution
        self._enc_noise = p.encoder_noise
        self._amp = np.asarray(p.disturbance_amplitude)
        self._dist = p.disturbance_type
        self._lag_alpha = 1.0 - math.exp(-self._dt / p.current_lag) if p.current_lag > 0 else 1.0
        self._zeros = [0.0] * self._n
        self._client = -1
        self._body = -1
        self._jidx: list[int] = []
        self._connect()
        self.reset()

    # -- PyBullet world ------------------------------------------------------------------------
    def _connect(self) -> None:
        mode = pb.GUI if self.params.gui else pb.DIRECT
        self._client = pb.connect(mode)
        if self._client < 0:
            raise ParameterError(f'cannot start PyBullet ({"GUI" if self.params.gui else "DIRECT"})')

    def _build_world(self) -> None:
        """Fresh world (no warm-started constraint impulses survive a reset)."""
        p, c = self.params, self._client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0.0, 0.0, -p.gravity, physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=p.physics_dt, numSubSteps=0,
                                     deterministicOverlappingPairs=1, physicsClientId=c)
        path = p.urdf_path
        if not path.is_file():
            raise ParameterError(f'urdf: no such file {path}')
        try:
            # Without URDF_USE_INERTIA_FROM_FILE PyBullet recomputes inertia from collision shapes.
            body = pb.loadURDF(str(path), useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE,
                               physicsClientId=c)
        except pb.error as exc:
            raise ParameterError(f'urdf: PyBullet cannot load {path}: {exc}') from exc
        self._body = body
        by_name: dict[str, int] = {}
        links: dict[str, int] = {}
        movable = 0
        for j in range(pb.getNumJoints(body, physicsClientId=c)):
            info = pb.getJointInfo(body, j, physicsClientId=c)
            links[info[12].decode()] = j
            movable += info[3] > -1
            if info[2] == pb.JOINT_REVOLUTE:
                by_name[info[1].decode()] = j
        missing = [nm for nm in p.joint_names if nm not in by_name]
        if missing or len(by_name) != self._n or movable != self._n:
            raise ParameterError(
                f'joint_names {list(p.joint_names)} must name every revolute joint of {path} '
                f'(and it may have no other movable joint); it has {sorted(by_name)}')
        self._jidx = [by_name[nm] for nm in p.joint_names]
        # PyBullet's M and h are in URDF joint order; ours is joint_names order.
        # q_body = q[perm], M = M_body[inv][:, inv], h = h_body[inv] (None: same order).
        perm = np.argsort(self._jidx)
        self._perm = None if np.array_equal(perm, np.arange(self._n)) else perm.tolist()
        self._inv = np.argsort(perm).tolist()
        # No PyBullet damping: all friction comes from the actuator model.
        for link in range(-1, pb.getNumJoints(body, physicsClientId=c)):
            pb.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                              physicsClientId=c)
        if p.payload_mass > 0.0:
            if p.payload_link not in links:
                raise ParameterError(f'payload_link {p.payload_link!r} is not a link of {path}; '
                                     f'links: {sorted(links)}')
            r = PAYLOAD_RADIUS  # the payload as a solid sphere centred on the link frame
            pb.changeDynamics(body, links[p.payload_link], mass=p.payload_mass,
                              localInertiaDiagonal=[0.4 * p.payload_mass * r * r] * 3,
                              physicsClientId=c)
        # Disable the default velocity motors, or they act as a brake.
        pb.setJointMotorControlArray(body, self._jidx, pb.VELOCITY_CONTROL,
                                     forces=self._zeros, physicsClientId=c)

    def reset(self, q0: Sequence[float] | None = None, q_dot0: Sequence[float] | None = None) -> None:
        """Back to t = 0, k = 0, q = q0 (default initial_position), q_dot = q_dot0, zero current.

        The random streams (encoder noise, noise disturbance) restart from the seed.
        """
        p = self.params
        q = np.array(p.initial_position if q0 is None else q0, dtype=float)
        qd = np.array(p.initial_velocity if q_dot0 is None else q_dot0, dtype=float)
        if q.shape != (self._n,) or qd.shape != (self._n,) or not (
                np.isfinite(q).all() and np.isfinite(qd).all()):
            raise ParameterError(f'reset state must be {self._n} finite values each, '
                                 f'got q0={q0}, q_dot0={q_dot0}')
        self._build_world()
        for j, qi, qdi in zip(self._jidx, q.tolist(), qd.tolist()):
            pb.resetJointState(self._body, j, qi, qdi, physicsClientId=self._client)
        ss = np.random.SeedSequence(self.seed)
        self._rng_enc, self._rng_dist = (np.random.default_rng(s) for s in ss.spawn(2))
        self.k = 0
        self.t = 0.0
        self.saturation_count = 0
        self._set_state(q.tolist(), qd.tolist(), [0.0] * self._n, [0.0] * self._n)
        self._q_ddot_list, self._q_ddot_array = [0.0] * self._n, None
        self._y_prev = self._y = self._quantize(self._q_list)

    def _set_state(self, q: list[float], q_dot: list[float], current: list[float],
                   tau_joint: list[float]) -> None:
        """Store the state lists of a new sample; the public arrays are rebuilt on first read."""
        self._q_list, self._q_dot_list, self._current_list = q, q_dot, current
        self._tau_joint_list = tau_joint
        self._q_array = self._q_dot_array = self._current_array = self._tau_joint_array = None

    # -- state (rebuilt as numpy arrays on the first read after each step) -------------------
    q = _StateArray('Joint positions q_k (rad, (n,)), ground truth.')
    q_dot = _StateArray('Joint velocities q_dot_k (rad/s, (n,)), ground truth.')
    q_ddot = _StateArray('Acceleration of the last physics substep (rad/s^2, (n,)); 0 after a '
                         'reset.')
    current = _StateArray('Armature current applied over the last period, after clamp and lag '
                          '(A, (n,)).')
    tau_joint = _StateArray('Motor torque at the joint G Kt i for that current (N m, (n,)).')

    def close(self) -> None:
        """Disconnect from PyBullet (idempotent)."""
        if self._client >= 0:
            try:
                pb.disconnect(physicsClientId=self._client)
            except pb.error:
                pass
            self._client = -1

    def __enter__(self) -> 'ArmPlant':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass

    # -- measurement ---------------------------------------------------------------------------
    def _quantize(self, q: list[float]) -> list[float]:
        """Encoder reading of q (rad, n values): noise (if on) added, whole counts times res."""
        if self._enc_noise > 0.0:
            q = (np.asarray(q) + self._rng_enc.normal(0.0, self._enc_noise, self._n)).tolist()
        try:
            # round() rounds half to even like np.rint; + 0.0: no -0.0 in messages.
            return [round(x / r) * r + 0.0 for x, r in zip(q, self._res)]
        except OverflowError:   # q / res = +-inf (absurd noise or resolution): inf, as np.rint
            return (np.rint(np.divide(q, self._res)) * self._res + 0.0).tolist()

    def measure(self) -> Vec:
        """Encoder positions y_k (rad, (n,)): whole counts times the resolution.

        Drawn once per sample (noise included), so repeated calls return the same values
        (a new array each call).
        """
        return np.array(self._y)

    def measured_velocity(self) -> Vec:
        """The drive's velocity estimate (y_k - y_{k-1}) / T (rad/s, (n,)); 0 at k = 0."""
        return (np.array(self._y) - np.array(self._y_prev)) / self._T

    @property
    def time_ns(self) -> int:
        """Stamp of the current sample, k * T in integer nanoseconds."""
        return self.k * self._period_ns

    # -- dynamics ------------------------------------------------------------------------------
    def rigid_body_terms(self, q: Sequence[float], q_dot: Sequence[float]) -> tuple[Vec, Vec]:
        """PyBullet's M(q) ((n, n), kg m^2) and h(q, q_dot) = C q_dot + g ((n,), N m).

        Link side only (no rotor inertia, no friction); for checks and analysis.
        """
        M, h = self._terms(np.asarray(q, dtype=float).tolist(),
                           np.asarray(q_dot, dtype=float).tolist())
        return np.array(M), np.array(h)

    def _terms(self, q: list[float], qd: list[float]
               ) -> tuple[Sequence[Sequence[float]], Sequence[float]]:
        """M(q) (n rows of n) and h(q, q_dot) (n values) from PyBullet, in joint_names order."""
        c, body, perm = self._client, self._body, self._perm
        if perm is None:
            M = pb.calculateMassMatrix(body, q, physicsClientId=c)
            h = pb.calculateInverseDynamics(body, q, qd, self._zeros, physicsClientId=c)
            return M, h
        qb, qdb = [q[j] for j in perm], [qd[j] for j in perm]
        Mb = pb.calculateMassMatrix(body, qb, physicsClientId=c)
        hb = pb.calculateInverseDynamics(body, qb, qdb, self._zeros, physicsClientId=c)
        inv = self._inv
        return [[Mb[a][b] for b in inv] for a in inv], [hb[a] for a in inv]

    @property
    def reflected_inertia(self) -> Vec:
        """G^2 Jm per joint (kg m^2)."""
        return self._Jr.copy()

    def _disturbance(self, t: float, noise: list[float] | None) -> list[float] | None:
        """tau_dist(t) (N m, n values), None while it is zero: nonzero on [start, start + duration)
        (duration 0: no end). ``noise`` is this period's draw for the noise type."""
        p = self.params
        if (self._dist == 'none' or t < p.disturbance_start
                or 0.0 < p.disturbance_duration <= t - p.disturbance_start):
            return None
        if self._dist in ('step', 'pulse'):
            return p.disturbance_amplitude
        if self._dist == 'sine':
            s = math.sin(2.0 * math.pi * p.disturbance_frequency * (t - p.disturbance_start))
            return [a * s for a in p.disturbance_amplitude]
        assert noise is not None
        return noise

    def step(self, u_cmd: Sequence[float] | Vec) -> None:
        """Apply the commanded armature current u (A, (n,)) over one control period T.

        Clamps to +-current_limit (counted in ``saturation_count``), runs ``substeps`` physics
        steps and advances k, t. ParameterError on a wrong shape or non-finite command (the state
        is left untouched); PlantDivergedError if the state becomes non-finite.
        """
        u = np.asarray(u_cmd, dtype=float)
        ul = u.tolist() if u.shape == (self._n,) else None
        if ul is None or not _finite(ul):
            raise ParameterError(f'armature current command must be {self._n} finite values, got {u_cmd!r}')
        i_cmd = []                                  # sat(u)
        for uj, imax in zip(ul, self._imax):
            if uj > imax:
                uj = imax
                self.saturation_count += 1
            elif uj < -imax:
                uj = -imax
                self.saturation_count += 1
            i_cmd.append(uj)
        # One draw per period, so the stream does not depend on the substep count.
        noise = ((self._amp * self._rng_dist.standard_normal(self._n)).tolist()
                 if self._dist == 'noise' else None)
        c, body, jidx, dt = self._client, self._body, self._jidx, self._dt
        alpha, act, dist = self._lag_alpha, self._act, self._dist != 'none'
        q, qd, i = self._q_list, self._q_dot_list, self._current_list
        for s in range(self._m):
            i = [ij + alpha * (cj - ij) for ij, cj in zip(i, i_cmd)] if alpha < 1.0 else i_cmd
            t = self.t + s * dt
            M, h = self._terms(q, qd)
            # A = M + diag(d), d = G^2 Jm + dt D;  b = G Kt i - F - h (+ tau_dist), where
            # F = (B + G^2 Bm) q_dot + Fc tanh(q_dot / v_c) and D = dF/dq_dot (linearly implicit).
            d, b = [], []
            for (GKt, Bv, Fp, Fp_vc, Fn, Fn_vc, vc, Jr), v, ij, hj in zip(act, qd, i, h):
                # Coulomb level by the direction of motion (continuous: 0 at q_dot = 0)
                Fc, Fc_vc = (Fp, Fp_vc) if v >= 0.0 else (Fn, Fn_vc)
                th = math.tanh(v / vc)
                d.append(Jr + dt * (Bv + Fc_vc * (1.0 - th * th)))
                b.append(GKt * ij - (Bv * v + Fc * th) - hj)
            tau_dist = self._disturbance(t, noise) if dist else None
            if tau_dist is not None:
                b = [bj + wj for bj, wj in zip(b, tau_dist)]
            qdd = _solve_shifted(M, d, b)
            if not _finite(qdd):
                raise PlantDivergedError(
                    f'plant diverged at t = {t:.6f} s (k = {self.k}): non-finite acceleration '
                    f'{qdd} from q = {q}, q_dot = {qd}, current = {i}; '
                    f'check the actuator table, the URDF inertias and the command')
            tau = _mat_vec_add(M, qdd, h)         # PyBullet's integrator turns this into qdd
            pb.setJointMotorControlArray(body, jidx, pb.TORQUE_CONTROL, forces=tau,
                                         physicsClientId=c)
            pb.stepSimulation(physicsClientId=c)
            states = pb.getJointStates(body, jidx, physicsClientId=c)
            q = [st[0] for st in states]
            qd = [st[1] for st in states]
            if not (_finite(q) and _finite(qd)):
                raise PlantDivergedError(
                    f'plant diverged at t = {t + dt:.6f} s (k = {self.k}): q = {q}, '
                    f'q_dot = {qd}; check the actuator table, the URDF and the command')
            self._q_ddot_list, self._q_ddot_array = qdd, None
        self._set_state(q, qd, i, [g * ij for g, ij in zip(self._GKt, i)])
        self.k += 1
        self.t = self.k * self._period_ns * 1e-9
        self._y_prev = self._y
        self._y = self._quantize(q)
