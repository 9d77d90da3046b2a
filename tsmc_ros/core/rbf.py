"""Gaussian RBF network of Section II-A (eq. 1-2) with the adaptive law of eq. 22.

    phi_j(x) = exp(-||x~ - mu~_j||^2 / (2 sigma_j^2)),   j = 1..l
    f_hat(x) = W_hat^T phi(x),   W_hat in R^(l x n)
    W_hat_dot = Gamma phi(x) S^T                 (explicit Euler at the sample period T)

x~ is the input scaled per component to [-1, 1] over its expected range,
x~_i = (x_i - c_i) / h_i with c, h the centre and half-width of the range of input i. The paper's
inputs x = [q, q_dot, q_r_dot, q_r_ddot] (12 values) span ranges two orders of magnitude apart;
an isotropic Gaussian on the raw x would see only q_r_ddot. With h_i = 1 and c_i = 0 the form is
literally eq. 2. Centres mu~_j lie on the diagonal of the scaled box, mu~_ij = -1 + 2 (j-1)/(l-1),
the usual choice for adaptive RBF control (one grid coordinate shared by all inputs), unless an
explicit centre matrix is given.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.blas import dger

from tsmc_ros.errors import ParameterError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RBFParams:
    """Structure of the network (immutable).

    Attributes:
        centres: mu~, shape (l, a), in scaled input units.
        widths: sigma_j, shape (l,), in scaled input units, > 0.
        offset: c, shape (a,), centre of each input's range (input units).
        half_range: h, shape (a,), half-width of each input's range (input units), > 0.
    """

    centres: Array
    widths: Array
    offset: Array
    half_range: Array

    def __post_init__(self) -> None:
        l, a = self.centres.shape
        if self.widths.shape != (l,):
            raise ParameterError(f'rbf.widths: expected {l} values (one per centre), '
                                 f'got {self.widths.size}')
        if self.offset.shape != (a,) or self.half_range.shape != (a,):
            raise ParameterError(f'rbf.input_min/input_max: expected {a} values each')
        for name, arr in (('rbf.centres', self.centres), ('rbf.widths', self.widths),
                          ('rbf.input_min/max', self.offset), ('rbf.input_min/max', self.half_range)):
            if not np.all(np.isfinite(arr)):
                raise ParameterError(f'{name}: every value must be finite')
        if np.any(self.widths <= 0):
            raise ParameterError(f'rbf.widths = {self.widths.tolist()}: every width must be > 0')
        if np.any(self.half_range <= 0):
            raise ParameterError('rbf.input_max must exceed rbf.input_min for every input')

    @property
    def l(self) -> int:  # noqa: E743 - the paper's symbol
        """Number of hidden neurons."""
        return int(self.centres.shape[0])

    @property
    def a(self) -> int:
        """Input size."""
        return int(self.centres.shape[1])

    @classmethod
    def from_ranges(cls, input_min: Array, input_max: Array, l: int, width: float | Array,  # noqa: E741
                    centres: Array | None = None) -> 'RBFParams':
        """Centres on the diagonal of the scaled box (or the given ``centres`` in input units)."""
        lo = np.asarray(input_min, dtype=float).reshape(-1)
        hi = np.asarray(input_max, dtype=float).reshape(-1)
        if lo.shape != hi.shape:
            raise ParameterError(f'rbf.input_min ({lo.size} values) and rbf.input_max '
                                 f'({hi.size} values) must have the same length')
        if not (isinstance(l, (int, np.integer)) and l >= 1):
            raise ParameterError(f'rbf.num_centres = {l!r}: must be an integer >= 1')
        offset, half = (hi + lo) / 2.0, (hi - lo) / 2.0
        if np.any(half <= 0):
            raise ParameterError(f'rbf.input_max must exceed rbf.input_min for every input '
                                 f'(min {lo.tolist()}, max {hi.tolist()})')
        if centres is None or np.asarray(centres).size == 0:
            grid = np.linspace(-1.0, 1.0, l) if l > 1 else np.zeros(1)
            mu = np.repeat(grid[:, None], lo.size, axis=1)
        else:
            raw = np.asarray(centres, dtype=float)
            if raw.size != l * lo.size:
                raise ParameterError(f'rbf.centres: expected {l} x {lo.size} = {l * lo.size} '
                                     f'values (row-major, input units), got {raw.size}')
            mu = (raw.reshape(l, lo.size) - offset) / half
        w = np.asarray(width, dtype=float).reshape(-1)
        if w.size == 1:
            w = np.full(l, float(w[0]))
        return cls(centres=mu, widths=w, offset=offset, half_range=half)


class RBFNetwork:
    """Evolving state: the weights W_hat (l x n), zero initially (paper).

    Per sample this is a handful of numpy calls on whole vectors (n = 3, l = 21, a = 12: the cost
    is the ~0.5 us overhead per call, not arithmetic), with every constant precomputed:

    * phi: ||x~ - mu~_j||^2 = sum_i x~_i^2 - 2 mu~_j . x~ + ||mu~_j||^2, so the l exponents
      -||x~ - mu~_j||^2 / (2 sigma_j^2) are one matrix-vector product M z with
      z = [x~, x~^2 (elementwise), 1] (2a + 1) and row j of M =
      [mu~_j / sigma_j^2, -1 / (2 sigma_j^2) (a times), -||mu~_j||^2 / (2 sigma_j^2)].
    * update: the rank-1 update W_hat += T Gamma phi S^T in place, one BLAS dger call
      (scipy.linalg.blas). W_hat is stored column-major (Fortran order) for it, so W_hat^T is a
      row-major (n, l) view for the products with phi.
    """

    def __init__(self, params: RBFParams, n: int, Gamma: float | Array) -> None:
        self.params = params
        self.n = n
        g = np.asarray(Gamma, dtype=float).reshape(-1)
        if g.size == 1:
            g = np.full(params.l, float(g[0]))
        if g.shape != (params.l,) or not np.all(np.isfinite(g)) or np.any(g <= 0):
            raise ParameterError(f'Gamma = {Gamma!r}: a positive scalar or {params.l} positive '
                                 'values (diagonal of Gamma)')
        self.Gamma = g
        self.W = np.zeros((params.l, n), order='F')
        l, a = params.l, params.a  # noqa: E741
        inv2s2 = 1.0 / (2.0 * params.widths ** 2)                        # 1 / (2 sigma_j^2), (l,)
        mu = params.centres                                               # mu~, (l, a)
        self._M = np.empty((l, 2 * a + 1))
        self._M[:, :a] = 2.0 * inv2s2[:, None] * mu
        self._M[:, a:2 * a] = -inv2s2[:, None]
        self._M[:, 2 * a] = -inv2s2 * np.einsum('ij,ij->i', mu, mu)
        self._z = np.ones(2 * a + 1)      # [x~, x~^2, 1]; z[2a] = 1 stays
        self._bind_views()
        # c = 0 (symmetric ranges, the default): x - c is x, skip the call.
        self._offset = params.offset if np.any(params.offset != 0.0) else None
        # Gamma = gamma I (a scalar Gamma, the default): T gamma is dger's scalar alpha.
        self._gamma = float(g[0]) if np.all(g == g[0]) else None
        self._TGphi = np.empty(l)         # T Gamma phi, for a per-centre Gamma
        self._W2 = np.empty((l, n), order='F')   # W_hat * W_hat, for the column norms
        self._ones = np.ones(l)

    def _bind_views(self) -> None:
        a = self.params.a
        self._xs, self._xs2 = self._z[:a], self._z[a:2 * a]   # x~, x~^2 written straight into z

    def __setstate__(self, state: dict[str, object]) -> None:
        # copy.deepcopy and pickle copy every array on its own: re-make the views into the new z.
        self.__dict__.update(state)
        self._bind_views()

    def reset(self) -> None:
        self.W[:] = 0.0

    def phi(self, x: Array | Sequence[float]) -> Array:
        """Hidden-layer output phi(x), shape (l,), in (0, 1]; x (a,) in input units.

        (At a centre the expanded square may round to -1e-16, so phi_j can be 1 + 1e-16.)
        """
        p, xs = self.params, self._xs
        if self._offset is None:
            np.divide(x, p.half_range, out=xs)                # x~ = x / h
        else:
            np.subtract(x, self._offset, out=xs)              # x~ = (x - c) / h
            np.divide(xs, p.half_range, out=xs)
        np.multiply(xs, xs, out=self._xs2)                    # x~^2
        arg = self._M.dot(self._z)                            # -||x~ - mu~_j||^2 / (2 sigma_j^2)
        return np.exp(arg, out=arg)

    def output(self, phi: Array) -> Array:
        """f_hat = W_hat^T phi, shape (n,)."""
        return self.W.T.dot(phi)

    def update(self, phi: Array, S: Array, T: float) -> None:
        """One explicit-Euler step of W_hat_dot = Gamma phi S^T over T seconds."""
        if self._gamma is not None:
            alpha, x = T * self._gamma, phi
        else:
            alpha, x = 1.0, np.multiply(T * self.Gamma, phi, out=self._TGphi)
        # W_hat += alpha x S^T in place (a copy only if W was replaced by a row-major array)
        W = dger(alpha, x, S, a=self.W, overwrite_a=True)
        if W is not self.W:
            self.W[:] = W

    def column_norms(self) -> Array:
        """||W_hat[:, i]|| for each joint i, shape (n,)."""
        sq = np.multiply(self.W, self.W, out=self._W2).T.dot(self._ones)
        return np.sqrt(sq, out=sq)
