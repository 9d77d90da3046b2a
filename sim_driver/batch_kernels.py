"""The rigid-body terms of a batch in compiled code: M(q) and h(q, q_dot) for B states of one
chain, the same composite-rigid-body and recursive Newton-Euler recursions as
:mod:`sim_driver.rigid_body` (its docstrings derive them), run by Numba one state at a time.

Why a second form of the same algorithms: in numpy a step of the recursions is ~200 array calls
whatever B is (~0.5 ms per batched step, measured at B = 10 and 100), which is the fixed cost
that kept small and middle batches slow. Compiled, a 3-joint state costs about a microsecond.
:mod:`sim_driver.rigid_body` stays the readable reference, and the public functions there
(``mass_matrix``, ``bias_forces``, ``inverse_dynamics``); ``test_rigid_body`` checks that the two
agree to rounding, and that both agree with PyBullet.

Each state is computed alone (no operation mixes runs), so a run's result does not depend on
the batch it is in. Compiled with ``cache=True``: the first call in a fresh checkout compiles
(about 12 s here) and later processes load the machine code from ``__pycache__`` (about 1 s).
"""
# mypy: disable-error-code="no-untyped-def"
# (the kernels' arguments are typed by Numba at their first call)
from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from sim_driver.plant import cofactor_solve3
from sim_driver.rigid_body import BatchInertia, RigidBodyChain

Arr = NDArray[np.float64]


class KernelChain:
    """A chain's constant arrays and each run's inertial parameters, batch first, as the kernel
    takes them (built once per batch: the layout of ``BatchInertia`` is batch last)."""

    def __init__(self, chain: RigidBodyChain, inertia: BatchInertia | None) -> None:
        c = chain._c
        self.sweep = np.array(chain.sweep, dtype=np.int64)
        self.parent = np.array(chain.parent, dtype=np.int64)
        # writable C-contiguous copies: one compiled signature for every call (a read-only
        # array is another type to Numba)
        self.E, self.E1, self.E2 = (np.array(c[k], order='C') for k in ('E', 'E1', 'E2'))
        self.a, self.p = np.array(c['a'], order='C'), np.array(c['p'], order='C')
        self.Sa, self.Sp = np.array(c['Sa'], order='C'), np.array(c['Sp'], order='C')
        if inertia is None:             # one set for every run (index 0 in the kernel)
            self.m, self.h, self.IO = c['m'][None], c['h'][None], c['IO'][None]
            self.mc, self.Pshift = c['mc'][None], c['Pshift'][None]
        else:
            self.m, self.mc = inertia.m.T, inertia.mc.T
            self.h = inertia.h.transpose(2, 0, 1)
            self.IO = inertia.IO.transpose(3, 0, 1, 2)
            self.Pshift = inertia.Pshift.transpose(3, 0, 1, 2)
        for k in ('m', 'h', 'IO', 'mc', 'Pshift'):
            setattr(self, k, np.array(getattr(self, k), dtype=np.float64, order='C'))

    @property
    def arrays(self) -> tuple[Arr, ...]:
        """The chain's arrays in the kernels' argument order."""
        return (self.sweep, self.parent, self.E, self.E1, self.E2, self.a, self.p, self.Sa,
                self.Sp, self.m, self.h, self.IO, self.mc, self.Pshift)

    def terms(self, q: Arr, q_dot: Arr, g: float, M: Arr, h: Arr) -> None:
        """M(q) (B, n, n) kg m^2 and h(q, q_dot) (B, n) N m into ``M`` and ``h``, for q (rad)
        and q_dot (rad/s) (B, n) float64, gravity g (m/s^2) along -z of the base."""
        _terms(*self.arrays, np.ascontiguousarray(q, dtype=np.float64),
               np.ascontiguousarray(q_dot, dtype=np.float64), float(g), M, h)


@njit(cache=True)
def _mv(R: Arr, x: Arr, out: Arr) -> None:
    for r in range(3):
        out[r] = R[r, 0] * x[0] + R[r, 1] * x[1] + R[r, 2] * x[2]


@njit(cache=True)
def _mtv(R: Arr, x: Arr, out: Arr) -> None:
    for r in range(3):
        out[r] = R[0, r] * x[0] + R[1, r] * x[1] + R[2, r] * x[2]


@njit(cache=True)
def _cross(a: Arr, b: Arr, out: Arr) -> None:
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0], out[1], out[2] = x, y, z


@njit(cache=True)
def _scratch(n):
    """Work arrays of :func:`_terms_one` for an n-joint chain."""
    return (np.empty((n, 3, 3)), np.empty((n, 3)), np.empty((n, 3, 3)), np.empty((n, 3)),
            np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)),
            np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty((3, 3)),
            np.empty(3))


@njit(cache=True)
def _terms_one(sweep, parent, E, E1, E2, a, p, Sa, Sp, m_, h_, IO_, mc_, Pshift_, ib,
               q, qd, g, M_out, h_out, work):
    """M(q) (n, n) into M_out and h(q, q_dot) (n,) into h_out for one state q, qd (n,), with
    run ib's inertial parameters (0 if the runs share them); work: :func:`_scratch`."""
    n = q.shape[0]
    R, hc, Ic, W, WD, A, F, N, L, P, t1, t2, t3, RI, a0 = work
    a0[0], a0[1], a0[2] = 0.0, 0.0, g
    # link rotations: R = E + sin q E1 + (1 - cos q) E2 (Rodrigues)
    for k in range(n):
        s = np.sin(q[k])
        v = 2.0 * np.sin(0.5 * q[k]) ** 2
        for r in range(3):
            for c in range(3):
                R[k, r, c] = (s * E1[k, r, c] + E[k, r, c]) + v * E2[k, r, c]
    # -- composite-rigid-body: M -------------------------------------------------------
    for k in range(n):
        for r in range(3):
            hc[k, r] = h_[ib, k, r]
            for c in range(3):
                Ic[k, r, c] = IO_[ib, k, r, c]
    for idx in range(n - 1, -1, -1):
        k = sweep[idx]
        _mv(Ic[k], a[k], L)
        _mv(Sa[k], hc[k], P)
        M_out[k, k] = L[0] * a[k, 0] + L[1] * a[k, 1] + L[2] * a[k, 2]
        j = k
        while parent[j] >= 0:
            _mv(R[j], P, t1)
            P[:] = t1
            _mv(R[j], L, t2)
            _mv(Sp[j], P, t3)
            for r in range(3):
                L[r] = t2[r] + t3[r]
            j = parent[j]
            mjk = L[0] * a[j, 0] + L[1] * a[j, 1] + L[2] * a[j, 2]
            M_out[j, k] = mjk
            M_out[k, j] = mjk
        i = parent[k]
        if i >= 0:
            Rk = R[k]
            _mv(Rk, hc[k], t1)                                   # hr = R h_c
            for r in range(3):
                hc[i, r] += t1[r] + p[k, r] * mc_[ib, k]
            for r in range(3):                                   # R I
                for c in range(3):
                    RI[r, c] = Rk[r, 0] * Ic[k, 0, c] + Rk[r, 1] * Ic[k, 1, c] \
                        + Rk[r, 2] * Ic[k, 2, c]
            ph = p[k, 0] * t1[0] + p[k, 1] * t1[1] + p[k, 2] * t1[2]
            for r in range(3):
                for c in range(3):
                    rirt = RI[r, 0] * Rk[c, 0] + RI[r, 1] * Rk[c, 1] + RI[r, 2] * Rk[c, 2]
                    eye = 2.0 * ph if r == c else 0.0
                    Ic[i, r, c] += (rirt + Pshift_[ib, k, r, c] + eye
                                    - p[k, r] * t1[c] - p[k, c] * t1[r])
    # -- recursive Newton-Euler at q_ddot = 0: h -----------------------------------------
    for idx in range(n):
        k = sweep[idx]
        i = parent[k]
        Rk = R[k]
        for r in range(3):
            t3[r] = a[k, r] * qd[k]                           # wq
        if i < 0:
            _mtv(Rk, a0, A[k])
            W[k, :] = t3
            WD[k, :] = 0.0
            continue
        _mv(Sp[k], WD[i], t1)
        _mv(Sp[k], W[i], t2)
        _cross(W[i], t2, L)
        for r in range(3):
            P[r] = A[i, r] - t1[r] - L[r]
        _mtv(Rk, P, A[k])
        _mtv(Rk, W[i], t1)                                       # w_in
        for r in range(3):
            W[k, r] = t1[r] + t3[r]
        _mtv(Rk, WD[i], t2)
        _cross(t1, t3, L)
        for r in range(3):
            WD[k, r] = t2[r] + L[r]
    for k in range(n):
        m = m_[ib, k]
        hk = h_[ib, k]
        IO = IO_[ib, k]
        _cross(WD[k], hk, t1)
        _cross(W[k], hk, t2)
        _cross(W[k], t2, t3)
        for r in range(3):
            F[k, r] = (m * A[k, r] + t1[r]) + t3[r]
        _mv(IO, WD[k], t1)
        _mv(IO, W[k], t2)
        _cross(W[k], t2, t3)
        _cross(hk, A[k], L)
        for r in range(3):
            N[k, r] = (t1[r] + t3[r]) + L[r]
    for idx in range(n - 1, -1, -1):
        k = sweep[idx]
        h_out[k] = N[k, 0] * a[k, 0] + N[k, 1] * a[k, 1] + N[k, 2] * a[k, 2]
        i = parent[k]
        if i >= 0:
            _mv(R[k], F[k], t1)
            _mv(R[k], N[k], t2)
            _mv(Sp[k], t1, t3)
            for r in range(3):
                F[i, r] += t1[r]
                N[i, r] += t2[r] + t3[r]


@njit(cache=True)
def _terms(sweep, parent, E, E1, E2, a, p, Sa, Sp, m_, h_, IO_, mc_, Pshift_,
           q, qd, g, M_out, h_out):
    B, n = q.shape
    shared = m_.shape[0] == 1
    work = _scratch(n)
    for b in range(B):
        _terms_one(sweep, parent, E, E1, E2, a, p, Sa, Sp, m_, h_, IO_, mc_, Pshift_,
                   0 if shared else b, q[b], qd[b], g, M_out[b], h_out[b], work)


# -- one control period of every run (BatchPlant.step) --------------------------------------------

_cofactor_solve3 = njit(cache=True)(cofactor_solve3)     # ArmPlant's own function, compiled

#: Why a run stopped in :func:`advance` (``code``): still running, a non-finite command, a state
#: that left the box of finite states within the joint limits (``fail_s``: in which substep).
LIVE, BAD_COMMAND, LEFT_BOX = 0, 1, 2


@njit(cache=True)
def _solve(A, x, n):
    """A x = b in place for n > 3 (b in x; A overwritten): Gaussian elimination with partial
    pivoting; NaN for a singular or non-finite A."""
    for r in range(n):
        for c in range(n):
            if not np.isfinite(A[r, c]):
                x[:] = np.nan
                return
    for c in range(n):
        piv, best = c, abs(A[c, c])
        for r in range(c + 1, n):
            if abs(A[r, c]) > best:
                piv, best = r, abs(A[r, c])
        if best == 0.0:
            x[:] = np.nan
            return
        if piv != c:
            for k in range(n):
                A[c, k], A[piv, k] = A[piv, k], A[c, k]
            x[c], x[piv] = x[piv], x[c]
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            for k in range(c, n):
                A[r, k] -= f * A[c, k]
            x[r] -= f * x[c]
    for r in range(n - 1, -1, -1):
        acc = x[r]
        for k in range(r + 1, n):
            acc -= A[r, k] * x[k]
        x[r] = acc / A[r, r]


def advance(chain: KernelChain, g: float, *state_and_params: object) -> None:
    """One control period of every live run, in place (BatchPlant.step gives the arguments:
    the state q, q_dot, current and command u (B, n); live, code, fail_s, snap, the saturation
    counts; the actuator table per run; the disturbance per substep; dt, substeps, limits)."""
    _advance(*chain.arrays, float(g), *state_and_params)


@njit(cache=True)
def _advance(sweep, parent, E, E1, E2, a, p, Sa, Sp, m_, h_, IO_, mc_, Pshift_, g,
             q, qd, cur, u, live, code, fail_s, snap, sat,
             imax, alpha, lag, GKt, Jr, Bv, Fp, Fn, Fp_vc, Fn_vc, vc,
             dist, has_dist, dt, substeps, lo, hi, unbounded):
    B, n = q.shape
    shared = m_.shape[0] == 1
    work = _scratch(n)
    M, h = np.empty((n, n)), np.empty(n)
    ic, qq, vv, ii, dd, x, qn, vn = (np.empty(n), np.empty(n), np.empty(n), np.empty(n),
                                     np.empty(n), np.empty(n), np.empty(n), np.empty(n))
    for b in range(B):
        if not live[b]:
            continue
        finite = True
        for j in range(n):
            if not np.isfinite(u[b, j]):
                finite = False
        if not finite:
            live[b], code[b] = False, BAD_COMMAND
            continue
        for j in range(n):                          # sat(u), clamps counted
            uj, lim = u[b, j], imax[b, j]
            if uj > lim:
                ic[j] = lim
                sat[b] += 1
            elif uj < -lim:
                ic[j] = -lim
                sat[b] += 1
            else:
                ic[j] = uj
            qq[j], vv[j], ii[j] = q[b, j], qd[b, j], cur[b, j]
        for s in range(substeps):
            for j in range(n):                      # current lag (or none)
                ii[j] = ii[j] + alpha[b] * (ic[j] - ii[j]) if lag[b] else ic[j]
            _terms_one(sweep, parent, E, E1, E2, a, p, Sa, Sp, m_, h_, IO_, mc_, Pshift_,
                       0 if shared else b, qq, vv, g, M, h, work)
            for j in range(n):                      # friction by direction; its slope implicit
                if vv[j] >= 0.0:
                    Fc, Fc_vc = Fp[b, j], Fp_vc[b, j]
                else:
                    Fc, Fc_vc = Fn[b, j], Fn_vc[b, j]
                th = np.tanh(vv[j] / vc[b, j])
                dd[j] = Jr[b, j] + dt * (Bv[b, j] + Fc_vc * (1.0 - th * th))
                x[j] = GKt[b, j] * ii[j] - (Bv[b, j] * vv[j] + Fc * th) - h[j]
                if has_dist:
                    x[j] = x[j] + dist[s, b, j]
            if n == 3:                              # ArmPlant's cofactors, in its order
                n1, n2, n3, det = _cofactor_solve3(M, dd, x)
                if det == 0.0:
                    x[0], x[1], x[2] = np.nan, np.nan, np.nan
                else:
                    x[0], x[1], x[2] = n1 / det, n2 / det, n3 / det
            else:
                for j in range(n):
                    M[j, j] += dd[j]
                _solve(M, x, n)
            inside = True                            # semi-implicit Euler, then the box test
            for j in range(n):
                vn[j] = vv[j] + dt * x[j]
                qn[j] = qq[j] + dt * vn[j]
                if not (qn[j] >= lo[j] and qn[j] <= hi[j]):
                    inside = False
                if unbounded and not (np.isfinite(qn[j]) and np.isfinite(vn[j])):
                    inside = False
            if not inside:                           # stopped: keeps its last finite state
                live[b], code[b], fail_s[b] = False, LEFT_BOX, s
                for j in range(n):
                    snap[b, 0, j], snap[b, 1, j], snap[b, 2, j] = qq[j], vv[j], ii[j]
                    snap[b, 3, j], snap[b, 4, j], snap[b, 5, j] = x[j], qn[j], vn[j]
                break
            for j in range(n):
                qq[j], vv[j] = qn[j], vn[j]
        for j in range(n):
            q[b, j], qd[b, j] = qq[j], vv[j]
            if live[b]:
                cur[b, j] = ii[j]


@njit(cache=True)
def quantize(q, enc_row, z, sd, res, live, y):
    """Encoder readings y = rint((q + noise) / res) res of the live runs, in place: run b's
    noise is z[enc_row[b]] sd[enc_row[b]] (rad), none where enc_row[b] < 0 (ArmPlant's
    order of operations; + 0.0 turns -0.0 into 0.0)."""
    B, n = q.shape
    for b in range(B):
        if not live[b]:
            continue
        r = enc_row[b]
        for j in range(n):
            x = q[b, j] + z[r, j] * sd[r] if r >= 0 else q[b, j]
            y[b, j] = np.rint(x / res[b, j]) * res[b, j] + 0.0
