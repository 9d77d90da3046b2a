"""Velocity estimation from quantized positions (the paper's first-order filter).

Dirty derivative G(s) = s / (tau s + 1), discretised with backward Euler at the sample period T:

    v_k = (tau v_{k-1} + (q_k - q_{k-1})) / (tau + T)

Backward Euler keeps the pole inside the unit circle for any tau >= 0 (tau = 0 is the plain
finite difference). The first sample initialises q_{k-1} = q_0, v_0 = 0.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from tsmc_ros.errors import ParameterError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class DirtyDerivativeParams:
    """tau: time constant (s), >= 0; T: sample period (s), > 0."""

    tau: float = 0.005
    T: float = 1e-3

    def __post_init__(self) -> None:
        if not (np.isfinite(self.tau) and self.tau >= 0.0):
            raise ParameterError(f'velocity_filter.time_constant = {self.tau!r}: must be finite '
                                 'and >= 0 s')
        if not (np.isfinite(self.T) and self.T > 0.0):
            raise ParameterError(f'period = {self.T!r}: must be finite and > 0 s')


@dataclass
class DirtyDerivative:
    """State of the filter for n channels.

    The state is kept as plain floats: per sample the filter is 3 n float operations, cheaper
    in Python than the numpy calls on n = 3 elements.
    """

    params: DirtyDerivativeParams
    n: int
    _q_prev: list[float] | None = field(default=None, repr=False)     # q_{k-1} (rad)
    _v: list[float] = field(init=False, repr=False)                   # v_{k-1} (rad/s)

    def __post_init__(self) -> None:
        self._v = [0.0] * self.n
        self._a = self.params.tau / (self.params.tau + self.params.T)
        self._b = 1.0 / (self.params.tau + self.params.T)

    def reset(self) -> None:
        self._q_prev = None
        self._v = [0.0] * self.n

    def update(self, q: Array) -> Array:
        """Feed q_k (rad), shape (n,); return the velocity estimate v_k (rad/s), a new array."""
        # tolist gives the float values of any real array; asarray only for other sequences
        qk = q.tolist() if isinstance(q, np.ndarray) else np.asarray(q, dtype=float).tolist()
        if self._q_prev is not None:
            a, b = self._a, self._b
            v: list[float] = []
            for v_i, q_i, qp_i in zip(self._v, qk, self._q_prev):
                v.append(a * v_i + b * (q_i - qp_i))
            self._v = v
        self._q_prev = qk             # first sample: q_{k-1} = q_0, v_0 = 0
        return np.array(self._v)
