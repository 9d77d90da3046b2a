"""B sampled control loops advanced at once: the control side of the batched backend
(tools/batch.py).

Every array has a leading batch axis b = 0..B-1: one run per row, the same law and joint count n
(and RBF size l) in every row, the design free per row (K, Lambda, p, r, es, Gamma, sigma,
sigma1, widths, input ranges, filter tau, Kp, Kd). One :meth:`BatchControlLoop.step` is, row by
row, what :meth:`tsmc_ros.core.controllers.ControlLoop.step` computes: velocity from the dirty
derivative, then the law, then the weight update (explicit Euler, W_hat += T Gamma phi S^T).

The per-run designs are parsed by :func:`make_control_loop` itself, so validation and defaults
are those of the single-run code; only the stacking is here. The sample itself is one compiled
call (:func:`_law`, Numba, ``cache=True``) that loops over the runs: in numpy it was ~40 array
calls whatever B is, the fixed cost that made small batches slow. Rows never mix, so a NaN in one
run stays in that run and a run's result does not depend on its batch. The single-run laws use
BLAS for the network's products and ``math.hypot`` for ||S||; the loop here sums in its own
order, so the two agree to rounding (~1e-16 relative per sample, test_batch_laws), not bit for
bit.

Units: q (rad), q_dot (rad/s), S (rad/s), u (A).
"""
# mypy: disable-error-code="no-untyped-def"
# (the Numba kernels' arguments are typed by Numba at their first call)
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from tsmc_ros.core.controllers import (PD, ControlLoop, ControlOutput, _NeuralSlidingMode,
                                       make_control_loop)
from tsmc_ros.core.manifold import TerminalManifold
from tsmc_ros.io.arm import DEFAULT_ARM
from tsmc_ros.errors import ParameterError

Array = NDArray[np.float64]

#: One run of a batch: (controller_type, nested or dotted params over the arm's defaults).
RunSpec = tuple[str, dict[str, Any]]

# One sample of B runs is a ControlOutput whose fields have a leading batch axis: (B, n), phi
# (B, l) (empty for PD).


@dataclass(frozen=True)
class BatchDesign:
    """The stacked per-run designs (immutable). (B, 1) columns broadcast over joints.

    Attributes:
        kind: 'tsmc', 'lsmc' or 'pd'; n joints; l RBF centres (0 for PD); T sample period (s).
        f_a, f_b: dirty-derivative coefficients tau/(tau+T) (1) and 1/(tau+T) (1/s), (B, 1).
        K: feedback gain, (B, n); r: its exponent (1 for LSMC), (B, 1); rho: robust gain
            sigma + sigma1 (TSMC) or sigma (LSMC), A, (B, 1).
        Lambda, es, K1, K2: manifold, (B, n); p: (B, 1) (1 for LSMC, es/K1/K2 unused).
        offset, half_range: RBF input scaling c, h, (B, 4n); M: exponent matrix, (B, l, 8n+1)
            (see rbf.RBFNetwork); alpha: (B, 1), x_gain: (B, l) such that the update is
            W_hat += alpha * (x_gain phi) S^T exactly as rbf.RBFNetwork.update orders it.
        Kp (A/rad), Kd (A s/rad): PD gains, (B, n).
    """

    kind: str
    n: int
    l: int  # noqa: E741 - the paper's symbol
    T: float
    f_a: Array
    f_b: Array
    K: Array | None = None
    r: Array | None = None
    rho: Array | None = None
    Lambda: Array | None = None
    p: Array | None = None
    es: Array | None = None
    K1: Array | None = None
    K2: Array | None = None
    offset: Array | None = None
    half_range: Array | None = None
    M: Array | None = None
    alpha: Array | None = None
    x_gain: Array | None = None
    Kp: Array | None = None
    Kd: Array | None = None


def _col(values: Sequence[float]) -> Array:
    return np.asarray(values, dtype=float).reshape(-1, 1)


def stack_loops(loops: Sequence[ControlLoop]) -> BatchDesign:
    """Stack the designs of single-run loops (same law, n, l, period), or ParameterError."""
    if not loops:
        raise ParameterError('batch: at least one run is needed')
    kinds = {type(lp.controller).__name__.lower() for lp in loops}
    if len(kinds) != 1:
        raise ParameterError(f'batch: every run must use the same controller_type, got '
                             f'{", ".join(sorted(kinds))}')
    ns = {lp.n for lp in loops}
    if len(ns) != 1:
        raise ParameterError(f'batch: every run must have the same joint count, got '
                             f'{sorted(ns)}')
    periods = {lp.period for lp in loops}
    if len(periods) != 1:
        raise ParameterError(f'batch: every run must have the same period, got {sorted(periods)}')
    kind, n, T = kinds.pop(), ns.pop(), periods.pop()
    fp = [lp.filter for lp in loops]
    common: dict[str, Any] = dict(kind=kind, n=n, T=T, f_a=_col([f._a for f in fp]),
                                  f_b=_col([f._b for f in fp]))
    ctrls = [lp.controller for lp in loops]
    if kind == 'pd':
        pds: list[PD] = ctrls  # type: ignore[assignment]
        return BatchDesign(l=0, Kp=np.stack([c.params.Kp for c in pds]),
                           Kd=np.stack([c.params.Kd for c in pds]), **common)
    nets = [c.net for c in ctrls]                                  # type: ignore[union-attr]
    ls = {net.params.l for net in nets}
    if len(ls) != 1:
        raise ParameterError(f'batch: every run must have the same rbf.num_centres, got '
                             f'{sorted(ls)}')
    l = ls.pop()  # noqa: E741
    sm: list[_NeuralSlidingMode] = ctrls  # type: ignore[assignment]
    # Update as RBFNetwork.update orders it: scalar Gamma -> alpha = T gamma, x = phi;
    # per-centre Gamma -> alpha = 1, x = (T Gamma) phi (phi * 1.0 is phi, bit for bit).
    alpha = _col([T * net._gamma if net._gamma is not None else 1.0 for net in nets])
    x_gain = np.stack([np.ones(l) if net._gamma is not None else T * net.Gamma for net in nets])
    design: dict[str, Any] = dict(
        l=l, K=np.stack([np.asarray(c._K) for c in sm]), r=_col([c._r for c in sm]),
        rho=_col([c._rho for c in sm]),
        Lambda=np.stack([c.params.manifold.Lambda for c in sm]),
        offset=np.stack([net.params.offset for net in nets]),
        half_range=np.stack([net.params.half_range for net in nets]),
        M=np.stack([net._M for net in nets]), alpha=alpha, x_gain=x_gain)
    if kind == 'tsmc':
        mans: list[TerminalManifold] = [c.params.manifold for c in sm]  # type: ignore[misc]
        design.update(p=_col([m.p for m in mans]), es=np.stack([m.es for m in mans]),
                      K1=np.stack([m.K1 for m in mans]), K2=np.stack([m.K2 for m in mans]))
    return BatchDesign(**design, **common)


class BatchControlLoop:
    """B sampled controllers (filter + law + weight update) stepped together.

    Evolving state (everything else is the frozen :class:`BatchDesign`):
        W_hat: (B, l, n) weights (a view of the (B, n, l) row-major W_hat^T, so that per run
            W_hat^T phi reads each joint's weights contiguously), zero initially;
        q_prev, v: filter state (B, n), rad and rad/s.
    """

    def __init__(self, runs: Sequence[RunSpec], joint_count: int | Sequence[int] = 3,
                 period: float = 1e-3, arm: str = DEFAULT_ARM) -> None:
        runs = list(runs)
        counts = ([int(joint_count)] * len(runs) if isinstance(joint_count, (int, np.integer))
                  else [int(c) for c in joint_count])
        if len(counts) != len(runs):
            raise ParameterError(f'batch: {len(runs)} runs but {len(counts)} joint counts')
        types = {t for t, _ in runs}
        if len(types) > 1:     # before parsing: a clear message rather than a parse error
            raise ParameterError(f'batch: every run must use the same controller_type, got '
                                 f'{", ".join(sorted(types))}')
        if len(set(counts)) > 1:
            raise ParameterError(f'batch: every run must have the same joint count, got '
                                 f'{sorted(set(counts))}')
        loops = [make_control_loop(t, p, c, period, arm) for (t, p), c in zip(runs, counts)]
        self._init(stack_loops(loops), len(loops))

    @classmethod
    def from_loops(cls, loops: Sequence[ControlLoop]) -> 'BatchControlLoop':
        """Batch of already-built single-run loops (their designs; their state is not copied)."""
        self = cls.__new__(cls)
        self._init(stack_loops(loops), len(loops))
        return self

    def _init(self, design: BatchDesign, B: int) -> None:
        self.design, self.B = design, B
        d = design
        self._Wt = np.zeros((B, d.n, d.l))             # W_hat^T per run, row-major
        self.q_prev = np.zeros((B, d.n))
        self.v = np.zeros((B, d.n))
        self._started = False
        self.samples = 0
        # the kernel's arguments: every law's, zeros where a law has none
        zn, z1, zl = np.zeros((B, d.n)), np.zeros(B), np.zeros((B, d.l))

        def row(x: Array | None, like: Array) -> Array:
            return like if x is None else np.ascontiguousarray(
                np.broadcast_to(x, like.shape) if x.ndim == like.ndim else x[:, 0], dtype=float)
        self._kind = _KINDS[d.kind]
        self._args = (
            row(d.f_a, z1), row(d.f_b, z1), row(d.K, zn), row(d.r, z1), row(d.rho, z1),
            row(d.Lambda, zn), row(d.p, z1), row(d.es, zn), row(d.K1, zn), row(d.K2, zn),
            row(None if d.p is None else d.Lambda * d.p, zn),
            row(None if d.K2 is None else 2.0 * d.K2, zn),
            row(None if d.p is None else d.p - 1.0, z1),
            row(d.offset, np.zeros((B, 4 * d.n))), row(d.half_range, np.ones((B, 4 * d.n))),
            row(d.M, np.zeros((B, d.l, 8 * d.n + 1))), row(d.alpha, z1), row(d.x_gain, zl),
            row(d.Kp, zn), row(d.Kd, zn))
        self._no_qdot = zn

    @property
    def n(self) -> int:
        return self.design.n

    @property
    def W(self) -> Array:
        """W_hat, shape (B, l, n) (a view: writing it changes the state)."""
        return self._Wt.transpose(0, 2, 1)

    def reset(self) -> None:
        self._Wt[:] = 0.0
        self.q_prev[:] = 0.0
        self.v[:] = 0.0
        self._started = False
        self.samples = 0

    def step(self, q: Array, ref: Any, q_dot: Array | None = None) -> ControlOutput:
        """One sample of every run: q (B, n) measured (rad); ``ref`` has q_d, q_d_dot, q_d_ddot
        ((B, n), or (n,) for every run: a Setpoint, or a 3-tuple). ``q_dot`` None: filter
        velocity."""
        d, B, n = self.design, self.B, self.design.n
        q = np.ascontiguousarray(q, dtype=float)
        if q.shape != (B, n):
            raise ParameterError(f'batch step: q has shape {q.shape}, expected {(B, n)}')
        refs = ((ref.q_d, ref.q_d_dot, ref.q_d_ddot) if hasattr(ref, 'q_d') else ref)
        q_d, q_d_dot, q_d_ddot = (_rows(x, B, n) for x in refs)
        if not q_d.shape == q_d_dot.shape == q_d_ddot.shape:       # mixed: every run's row
            q_d, q_d_dot, q_d_ddot = (np.ascontiguousarray(np.broadcast_to(x, (B, n)))
                                      for x in (q_d, q_d_dot, q_d_ddot))
        qv_in = self._no_qdot if q_dot is None else np.ascontiguousarray(q_dot, dtype=float)
        out = np.empty((9, B, n))
        phi = np.empty((B, d.l))
        _law(self._kind, self._started, q, qv_in, q_dot is not None, q_d, q_d_dot, q_d_ddot,
             self.v, self.q_prev, self._Wt, *self._args, out, phi)
        self._started = True
        self.samples += 1
        u, e, e_dot, S, nn, fb, robust, w_norm, qv = out
        return ControlOutput(u, e, e_dot, S, nn, fb, robust, w_norm, qv,
                             phi if d.kind != 'pd' else np.zeros(0))


_KINDS = {'pd': 0, 'lsmc': 1, 'tsmc': 2}


def _rows(x: Any, B: int, n: int) -> Array:
    """A reference quantity as (B, n) or, the same for every run, (1, n); ParameterError
    otherwise."""
    a = np.asarray(x, dtype=float)
    if a.shape == (n,):
        return a[None]
    if a.shape != (B, n) and a.shape != (1, n):
        raise ParameterError(f'batch step: a reference of shape {a.shape}, expected {(B, n)} '
                             f'or {(n,)}')
    return a


@njit(cache=True)
def _law(kind, started, q, qv_in, has_qdot, q_d, q_d_dot, q_d_ddot,
         v, q_prev, Wt, f_a, f_b, K, r, rho, Lam, p, es, K1, K2, Lp, K2x2, pm1, offset,
         half_range, Mexp, alpha, x_gain, Kp, Kd, out, phi):
    """One sample of B runs of one law (kind 0 PD, 1 LSMC, 2 TSMC), run by run, each as
    ControlLoop.step orders it: the dirty derivative, the sliding variable branch by branch as
    the manifolds' sliding_floats, the network phi = exp(M [x~, x~^2, 1]) and W_hat^T phi, the
    law, then W_hat += alpha (x_gain phi) S^T. out rows: u, e, e_dot, S, nn, feedback, robust,
    ||W_hat[:, i]|| (before the update), q_dot used."""
    B, n = q.shape
    l = Wt.shape[2]  # noqa: E741
    a4 = 4 * n
    one_ref = q_d.shape[0] == 1
    z = np.empty(2 * a4 + 1)
    qr_dot, qr_ddot = np.empty(n), np.empty(n)
    for b in range(B):
        rb = 0 if one_ref else b
        for j in range(n):                     # v_k = a v_{k-1} + b (q_k - q_{k-1}); v_0 = 0
            if started:
                v[b, j] = f_a[b] * v[b, j] + f_b[b] * (q[b, j] - q_prev[b, j])
            q_prev[b, j] = q[b, j]
            qv = qv_in[b, j] if has_qdot else v[b, j]
            out[8, b, j] = qv
            out[1, b, j] = q_d[rb, j] - q[b, j]
            out[2, b, j] = q_d_dot[rb, j] - qv
        e, e_dot = out[1, b], out[2, b]
        if kind == 0:                          # PD: u = feedback = Kp e + Kd e_dot
            for j in range(n):
                fb = Kp[b, j] * e[j] + Kd[b, j] * e_dot[j]
                out[0, b, j], out[5, b, j], out[3, b, j] = fb, fb, fb / Kd[b, j]
                out[4, b, j], out[6, b, j], out[7, b, j] = 0.0, 0.0, 0.0
            continue
        S = out[3, b]
        for j in range(n):
            if kind == 1:                      # linear manifold
                lam = Lam[b, j] * e[j]
                S[j] = e_dot[j] + lam
                qr_dot[j] = q_d_dot[rb, j] + lam
                qr_ddot[j] = q_d_ddot[rb, j] + Lam[b, j] * e_dot[j]
            else:                              # terminal manifold, its two branches
                ae = abs(e[j])
                ap1 = max(ae, es[b, j]) ** pm1[b]
                if ae > es[b, j]:
                    lam = Lam[b, j] * ap1 * e[j]
                    dlam = Lp[b, j] * ap1
                else:
                    lam = (K1[b, j] + K2[b, j] * ae) * e[j]
                    dlam = K1[b, j] + K2x2[b, j] * ae
                S[j] = e_dot[j] + lam
                qr_dot[j] = q_d_dot[rb, j] + lam
                qr_ddot[j] = q_d_ddot[rb, j] + dlam * e_dot[j]
        for j in range(n):                     # x~ = (x - c) / h of [q, q_dot, q_r_dot, q_r_ddot]
            z[j] = (q[b, j] - offset[b, j]) / half_range[b, j]
            z[n + j] = (out[8, b, j] - offset[b, n + j]) / half_range[b, n + j]
            z[2 * n + j] = (qr_dot[j] - offset[b, 2 * n + j]) / half_range[b, 2 * n + j]
            z[3 * n + j] = (qr_ddot[j] - offset[b, 3 * n + j]) / half_range[b, 3 * n + j]
        for k in range(a4):
            z[a4 + k] = z[k] * z[k]
        z[2 * a4] = 1.0
        for i in range(l):
            acc = 0.0
            for k in range(2 * a4 + 1):
                acc += Mexp[b, i, k] * z[k]
            phi[b, i] = np.exp(acc)
        norm2 = 0.0
        for j in range(n):
            norm2 += S[j] * S[j]
        norm = np.sqrt(norm2)
        for j in range(n):
            nn, w2 = 0.0, 0.0
            for i in range(l):
                nn += Wt[b, j, i] * phi[b, i]
                w2 += Wt[b, j, i] * Wt[b, j, i]
            fb = K[b, j] * np.copysign(abs(S[j]) ** r[b], S[j])     # K sig(S)^r
            robust = rho[b] * S[j] / norm if norm > 0.0 else 0.0    # NaN norm: 0, as single
            out[0, b, j] = (nn + fb) + robust
            out[4, b, j], out[5, b, j], out[6, b, j], out[7, b, j] = nn, fb, robust, np.sqrt(w2)
        for j in range(n):                     # W_hat += alpha (x_gain phi) S^T
            g = alpha[b] * S[j]
            for i in range(l):
                Wt[b, j, i] += g * (phi[b, i] * x_gain[b, i])
