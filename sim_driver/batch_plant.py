"""B simulated arms advanced together in arrays: the model of :class:`sim_driver.plant.ArmPlant`
for batches of index-only runs (pure: numpy and Numba, no PyBullet, no rclpy). A period of every
run is one compiled call (:func:`sim_driver.batch_kernels.advance`); this class holds the state,
the per-run tables and the random streams, and turns a stopped run into its error.

The same model, step for step (docs/MODEL.md §2-3): current clamp and first-order current lag,
per substep the linearly implicit actuator solve (M + diag(G^2 Jm + dt dF/dq_dot)) q_ddot =
G Kt i - F(q_dot) - h(q, q_dot) + tau_dist, semi-implicit Euler (q_dot += dt q_ddot, then
q += dt q_dot, as PyBullet integrates the torque ArmPlant applies), encoders counting whole
resolutions after optional noise. Each run's random streams are seeded as ArmPlant seeds them
(``SeedSequence(seed).spawn(2)``: encoder noise, then the noise disturbance) and drawn in the
same order, in blocks: a block of draws is the same numbers as the draws one at a time.

Two things differ from ArmPlant, both by floating-point rounding only: M(q) and h(q, q_dot) come
from the recursions of :mod:`sim_driver.rigid_body` (equal to PyBullet's within ~1e-14; compiled
in :mod:`sim_driver.batch_kernels`, bit for bit the numpy reference), and the integrator takes
q_ddot as solved, where PyBullet re-derives it from the torque. A position within ~1e-13 rad of
an encoder count boundary can therefore read one count apart. For n != 3 the solve is Gaussian
elimination with partial pivoting where ArmPlant calls LAPACK: again rounding only.

The runs share the arm's structure (URDF, joint names, rate, physics step, payload link, gravity)
and may differ in every other plant parameter. A run that diverges (non-finite state) or gets a
non-finite command stops there: it is flagged with the error ArmPlant would raise, its state is
frozen, and the others go on unaffected. PyBullet also stops a joint at its URDF limit; this
model has no such stop, so a run that would cross a limit stops with :class:`JointLimitReached`
(the batched runner then simulates it on ArmPlant).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from sim_driver.plant import PlantParams
from sim_driver.rigid_body import BatchInertia, RigidBodyChain, stack_inertia
from sim_driver.batch_kernels import BAD_COMMAND, LIVE, KernelChain, advance, quantize
from tsmc_ros.errors import ParameterError, PlantDivergedError, TsmcError
from tsmc_ros.io.arm import _urdf_limits      # the URDF's joint limits, as load_arm reads them

Arr = NDArray[np.float64]
_BLOCK = 1024                 # random draws per run and refill (samples)
# What the runs of one batch must share (tools/batch.py groups runs by it)
SHARED = ('urdf_path', 'joint_names', 'rate', 'physics_dt', 'payload_link', 'gravity')


class JointLimitReached(TsmcError):
    """A run would cross a URDF joint limit: PyBullet stops a joint there (a limit constraint),
    this model does not, so from here the run is ArmPlant's to simulate."""


class _Stream:
    """Per-run normal draws of n values per sample, refilled ``_BLOCK`` samples at a time."""

    def __init__(self, rngs: list[np.random.Generator], n: int) -> None:
        self.rngs, self.n = rngs, n
        self.buf = np.empty((len(rngs), 0, n))
        self.pos = 0

    def next(self) -> Arr:
        """(R, n): each run's next n standard normal values."""
        if self.pos >= self.buf.shape[1]:
            self.buf = np.stack([r.standard_normal((_BLOCK, self.n)) for r in self.rngs])
            self.pos = 0
        z = self.buf[:, self.pos, :]
        self.pos += 1
        return z


class BatchPlant:
    """B arms of one structure; state arrays (B, n), batch first.

    ``measure()`` is y_k (encoder positions), ``step(u)`` applies the armature currents u (A,
    (B, n)) over one period. ``saturation_count`` (B,) counts clamps, ``failed`` (B,) marks runs
    that stopped, ``errors[b]`` is the exception ArmPlant would have raised for run b.
    """

    def __init__(self, params: Sequence[PlantParams], seeds: Sequence[int]) -> None:
        if not params or len(params) != len(seeds):
            raise ParameterError(f'BatchPlant: {len(params)} plants for {len(seeds)} seeds; '
                                 'one seed per plant, at least one plant')
        p0 = params[0]
        for p in params[1:]:
            diff = [f for f in SHARED if getattr(p, f) != getattr(p0, f)]
            if diff:
                raise ParameterError(f'BatchPlant: the runs of a batch share {", ".join(SHARED)}'
                                     f'; these differ: {", ".join(diff)}')
        self.params = list(params)
        self.B, self.n = len(params), p0.n
        self._m, self._dt, self._period_ns = p0.substeps, p0.physics_dt, p0.period_ns
        self._g = p0.gravity

        def col(name: str) -> Arr:
            return np.array([getattr(p, name) for p in params], dtype=float)

        G = col('gear_ratio')
        self._GKt = G * col('torque_constant')
        self._Jr = G * G * col('rotor_inertia')
        self._Bv = col('joint_viscous') + G * G * col('motor_viscous')
        self._Fp = G * col('motor_coulomb')
        self._Fn = G * np.array([p.motor_coulomb_negative or p.motor_coulomb for p in params])
        vc = col('coulomb_velocity')
        self._vc, self._Fp_vc, self._Fn_vc = vc, self._Fp / vc, self._Fn / vc
        self._imax = col('current_limit')
        self._res = col('encoder_resolution')
        self._alpha = np.array([1.0 - math.exp(-self._dt / p.current_lag) if p.current_lag > 0
                                else 1.0 for p in params])[:, None]
        self._lag = self._alpha[:, 0] < 1.0
        # disturbances: type, amplitude, frequency, start, duration per run
        self._dtype = [p.disturbance_type for p in params]
        self._amp = col('disturbance_amplitude')
        self._freq = col('disturbance_frequency')[:, None]
        self._start = col('disturbance_start')[:, None]
        self._dur = col('disturbance_duration')[:, None]
        self._const = np.array([t in ('step', 'pulse') for t in self._dtype])
        self._sine = np.array([t == 'sine' for t in self._dtype])
        self._noisy = np.flatnonzero([t == 'noise' for t in self._dtype])
        self._any_dist = any(t != 'none' for t in self._dtype)
        self._enc = np.flatnonzero([p.encoder_noise > 0.0 for p in params])
        self._enc_sd = np.array([params[i].encoder_noise for i in self._enc], dtype=float)
        self._enc_row = np.full(self.B, -1, dtype=np.int64)    # run -> its row of draws
        self._enc_row[self._enc] = np.arange(len(self._enc))
        self._no_draws = np.zeros((1, p0.n))
        # rigid body: one chain structure, each run's payload in its inertial parameters
        self._chain, self._inertia = _payload_chains(p0, [p.payload_mass for p in params])
        self._kernel = KernelChain(self._chain, self._inertia)
        self._snap = np.zeros((self.B, 6, self.n))     # a stopping run's last substep
        self._no_dist = np.zeros((1, 1, self.n))
        lim = _urdf_limits(p0.urdf_path, list(p0.joint_names))
        self._lower = np.array([x.lower for x in lim])
        self._upper = np.array([x.upper for x in lim])
        self._unbounded = bool(np.isinf(self._lower).any() or np.isinf(self._upper).any())
        self.seeds = [int(s) for s in seeds]
        self.reset()

    def reset(self) -> None:
        """Every run back to t = 0, k = 0, its initial state, zero current, fresh streams."""
        B, n = self.B, self.n
        self.q = np.array([p.initial_position for p in self.params], dtype=float).reshape(B, n)
        self.q_dot = np.array([p.initial_velocity for p in self.params],
                              dtype=float).reshape(B, n)
        self.current = np.zeros((B, n))
        self.k = 0
        self.saturation_count = np.zeros(B, dtype=np.int64)
        self.failed = np.zeros(B, dtype=bool)
        self.errors: list[Exception | None] = [None] * B
        streams = [[np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
                   for seed in self.seeds]
        self._enc_stream = _Stream([streams[i][0] for i in self._enc], n)
        self._dist_stream = _Stream([streams[i][1] for i in self._noisy], n)
        self._y = np.empty((B, n))
        self._quantize(np.ones(B, dtype=bool))

    @property
    def t(self) -> float:
        return self.k * self._period_ns * 1e-9

    def measure(self) -> Arr:
        """Encoder positions y_k (rad, (B, n)); a frozen run keeps its last reading."""
        return self._y.copy()

    def _quantize(self, live: Arr) -> None:
        """The live runs' encoder readings of their new q into ``_y`` (one draw per sample
        for every run with encoder noise, live or not, as each run's own stream goes)."""
        z = self._enc_stream.next() if len(self._enc) else self._no_draws
        quantize(self.q, self._enc_row, z, self._enc_sd, self._res, live, self._y)

    def _fail(self, b: int, exc: Exception) -> None:
        self.failed[b] = True
        self.errors[b] = exc

    def step(self, u: Arr) -> None:
        """Apply the commanded armature currents ``u`` (A, (B, n)) over one control period."""
        with np.errstate(invalid='ignore', over='ignore', divide='ignore'):
            self._step(u)

    def _step(self, u: Arr) -> None:
        u = np.ascontiguousarray(u, dtype=float)
        if u.shape != (self.B, self.n):
            raise ParameterError(f'BatchPlant.step: u of shape {u.shape}, expected '
                                 f'{(self.B, self.n)}')
        noise = self._dist_stream.next() * self._amp[self._noisy] if len(self._noisy) else None
        dist = self._no_dist
        if self._any_dist:
            dist = np.stack([self._disturbance(self.t + s * self._dt, noise)
                             for s in range(self._m)])
        live = ~self.failed
        code = np.full(self.B, LIVE, dtype=np.int64)
        fail_s = np.zeros(self.B, dtype=np.int64)
        # clamp, lag, rigid body, friction, solve, Euler and the box test: compiled, per run
        advance(self._kernel, self._g, self.q, self.q_dot, self.current, u, live, code, fail_s,
                self._snap, self.saturation_count, self._imax, self._alpha[:, 0], self._lag,
                self._GKt, self._Jr, self._Bv, self._Fp, self._Fn, self._Fp_vc, self._Fn_vc,
                self._vc, dist, self._any_dist, self._dt, self._m, self._lower, self._upper,
                self._unbounded)
        for b in np.flatnonzero(code != LIVE):
            b = int(b)
            if code[b] == BAD_COMMAND:
                self._fail(b, ParameterError(f'armature current command must be {self.n} '
                                             f'finite values, got {u[b]!r}'))
            else:
                snap = self._snap[b]
                self._fail(b, self._why(b, int(fail_s[b]), *snap))
        self.k += 1
        self._quantize(live)

    def _why(self, r: int, s: int, q: Arr, qd: Arr, i: Arr, qdd: Arr, q_new: Arr,
             qd_new: Arr) -> Exception:
        """The error of run r, which left the box of finite states within the joint limits in
        substep s: ArmPlant's divergence messages, or JointLimitReached."""
        t = self.t + s * self._dt
        if not np.isfinite(qdd).all():
            return PlantDivergedError(
                f'plant diverged at t = {t:.6f} s (k = {self.k}): non-finite acceleration '
                f'{qdd.tolist()} from q = {q.tolist()}, q_dot = {qd.tolist()}, current = '
                f'{i.tolist()}; check the actuator table, the URDF inertias and the command')
        if not (np.isfinite(q_new).all() and np.isfinite(qd_new).all()):
            return PlantDivergedError(
                f'plant diverged at t = {t + self._dt:.6f} s (k = {self.k}): q = '
                f'{q_new.tolist()}, q_dot = {qd_new.tolist()}; check the actuator table, the '
                'URDF and the command')
        j = int(np.flatnonzero((q_new < self._lower) | (q_new > self._upper))[0])
        return JointLimitReached(
            f'{self.params[r].joint_names[j]} reaches its URDF limit at t = {t + self._dt:.6f} s'
            f' (k = {self.k}); the batched plant has no limit stops')

    def _disturbance(self, t: float, noise: Arr | None) -> Arr:
        """tau_dist(t) (N m, (B, n)): nonzero on [start, start + duration) (duration 0: no end)."""
        on = (t >= self._start) & ~((self._dur > 0.0) & (self._dur <= t - self._start))
        out = np.zeros((self.B, self.n))
        if self._const.any():
            out = np.where(self._const[:, None] & on, self._amp, out)
        if self._sine.any():
            s = np.sin(2.0 * math.pi * self._freq * (t - self._start))
            out = np.where(self._sine[:, None] & on, self._amp * s, out)
        if noise is not None:
            out[self._noisy] = np.where(on[self._noisy], noise, 0.0)
        return out


def _payload_chains(p0: PlantParams, masses: list[float]
                    ) -> tuple[RigidBodyChain, BatchInertia | None]:
    """The chain of the batch and, when the payloads differ, each run's inertial parameters.

    A link's lumped parameters (mass, first moment, inertia) are linear in the payload mass for
    a payload > 0 (it replaces the link's own mass, as ArmPlant's changeDynamics does), so two
    parsed chains give every run's: P(m) = P(1) + (m - 1) (P(2) - P(1)), and P(0) is the
    link's own. Equal to a chain parsed per run within rounding (~1e-16 relative), and three
    URDF parses for a batch instead of one per distinct mass.
    """
    def chain(m: float) -> RigidBodyChain:
        return RigidBodyChain.from_urdf(p0.urdf_path, p0.joint_names, p0.payload_link, m)
    # Always the same formula for a given mass, whatever else is in the batch: a run's result
    # does not depend on its batch.
    c0 = chain(0.0)
    if not any(m > 0.0 for m in masses):
        return c0, None
    c1, c2 = chain(1.0), chain(2.0)
    parts = []
    for i0, i1, i2 in zip(*(dataclasses.astuple(stack_inertia([c])) for c in (c0, c1, c2))):
        m = np.asarray(masses)
        lin = i1 + (m - 1.0) * (i2 - i1)              # (..., B) by broadcasting the last axis
        parts.append(np.where(m > 0.0, lin, i0))
    return c0, BatchInertia(*parts)
