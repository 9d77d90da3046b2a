"""Sliding manifolds of Section III-A (eq. 9-16), with the erratum on K1, K2 (docs/MODEL.md §1).

Notation (per joint i, arrays of shape (n,)):

* e = q_d - q (rad), e_dot (rad/s).
* Terminal manifold: S = e_dot + lambda(e), with the modified lambda of eq. 15:
  lambda(e) = Lambda sig(e)^p for |e| > es, K1 e + K2 e |e| for |e| <= es, where
  K1 = Lambda (2 - p) es^(p-1) and K2 = Lambda (p - 1) es^(p-2). The paper prints K1, K2 without
  Lambda; only with it are lambda and lambda' continuous at |e| = es (Remark 1).
* Linear manifold (LSMC baseline): S = e_dot + Lambda e.

Both expose ``lam(e)`` and ``dlam(e)`` = d lambda / d e, so that
q_r_dot = q_d_dot + lam(e) and q_r_ddot = q_d_ddot + dlam(e) * e_dot (``lam_dlam(e)`` gives both),
on arrays of any shape. ``sliding_floats`` evaluates S, q_r_dot and q_r_ddot of one sample on
lists of n plain floats: the per-sample path of the laws, where for n = 3 float arithmetic costs
less than numpy calls on 3-element arrays (~0.5 us each, whatever the size).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
from numpy.typing import NDArray

from tsmc_ros.errors import ParameterError

Array = NDArray[np.float64]


def sig(x: Array | float, a: float) -> Array:
    """Odd power sig(x)^a = sign(x) |x|^a (the paper's x^p for p a ratio of odd integers)."""
    x = np.asarray(x, dtype=float)
    return np.sign(x) * np.abs(x) ** a


def odd_ratio(value: object, name: str, *, upper: float = 1.0) -> Fraction:
    """Validate ``value`` as p1/p2 with p1, p2 positive odd integers and 0 < p1/p2 < ``upper``.

    ``value`` is ``[p1, p2]`` or a string ``"p1/p2"``. A float is refused: 0.714 is not 5/7, and
    x^p is real for x < 0 only for odd ratios.
    """
    if isinstance(value, str) and '/' in value:
        parts: list[object] = list(value.split('/'))
    elif isinstance(value, (list, tuple, np.ndarray)) and len(value) == 2:
        parts = list(value)
    else:
        raise ParameterError(f'{name} = {value!r}: give it as [p1, p2] (or "p1/p2") with p1, p2 '
                             'positive odd integers, e.g. [5, 7]')
    try:
        num, den = (int(str(v)) for v in parts)
    except ValueError as exc:
        raise ParameterError(f'{name} = {value!r}: p1 and p2 must be integers') from exc
    if num <= 0 or den <= 0 or num % 2 == 0 or den % 2 == 0:
        raise ParameterError(f'{name} = {num}/{den}: p1 and p2 must be positive odd integers')
    if not num / den < upper:
        raise ParameterError(f'{name} = {num}/{den}: must be below {upper:g} (p2 > p1)')
    return Fraction(num, den)


def positive_vector(value: object, name: str, n: int) -> Array:
    """``value`` as a float array of shape (n,): a scalar is broadcast; all finite and > 0."""
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.full(n, float(arr[0]))
    if arr.shape != (n,):
        raise ParameterError(f'{name} = {value!r}: expected a scalar or {n} values, got {arr.size}')
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ParameterError(f'{name} = {value!r}: every value must be finite and > 0')
    return arr


@dataclass(frozen=True)
class TerminalManifold:
    """Modified terminal sliding manifold (eq. 14-16, erratum applied).

    Attributes:
        Lambda: diagonal of Lambda, shape (n,), 1/s^(1-p) scaled (rad^(1-p)/s).
        p: exponent p1/p2 in (1/2, 1).
        es: switching threshold es_i (rad), shape (n,).
    """

    Lambda: Array
    p: float
    es: Array

    def __post_init__(self) -> None:
        # Constants of the quadratic branch, computed once (frozen dataclass: object.__setattr__).
        object.__setattr__(self, 'K1', self.Lambda * (2.0 - self.p) * self.es ** (self.p - 1.0))
        object.__setattr__(self, 'K2', self.Lambda * (self.p - 1.0) * self.es ** (self.p - 2.0))
        # Per-sample constants, hoisted out of lam_dlam (same floats as computing them inline).
        object.__setattr__(self, '_Lp', self.Lambda * self.p)
        object.__setattr__(self, '_K2x2', 2.0 * self.K2)
        # ... and per joint as floats for sliding_floats: (Lambda, p Lambda, es, K1, K2, 2 K2).
        object.__setattr__(self, '_joints', tuple(zip(
            self.Lambda.tolist(), self._Lp.tolist(), self.es.tolist(), self.K1.tolist(),
            self.K2.tolist(), self._K2x2.tolist())))

    #: K1 = Lambda (2 - p) es^(p-1), shape (n,).
    K1: Array = field(init=False, repr=False, compare=False)
    #: K2 = Lambda (p - 1) es^(p-2), shape (n,).
    K2: Array = field(init=False, repr=False, compare=False)

    def lam(self, e: Array) -> Array:
        """lambda(e) (rad/s), shape (n,)."""
        return self.lam_dlam(e)[0]

    def dlam(self, e: Array) -> Array:
        """d lambda / d e (1/s), bounded by K1 at e = 0: the singularity-free q_r_ddot."""
        return self.lam_dlam(e)[1]

    def lam_dlam(self, e: Array) -> tuple[Array, Array]:
        """(lambda(e), lambda'(e)) in one pass (the 1 kHz path calls this)."""
        e = np.asarray(e, dtype=float)
        a = np.abs(e)
        outer = a > self.es
        if outer.all():
            # Every joint outside the boundary layer (the usual case): the np.where below would
            # pick exactly these values; skipping the inner branch saves ~9 numpy calls.
            ap1 = a ** (self.p - 1.0)
            return self.Lambda * ap1 * e, self._Lp * ap1
        am = np.maximum(a, self.es)          # keeps a^(p-1) finite in the unused branch
        ap1 = am ** (self.p - 1.0)           # |e|^(p-1)
        lam = np.where(outer, self.Lambda * ap1 * e, (self.K1 + self.K2 * a) * e)
        dlam = np.where(outer, self._Lp * ap1, self.K1 + self._K2x2 * a)
        return lam, dlam

    def sliding_floats(self, e: Sequence[float], e_dot: Sequence[float],
                       q_d_dot: Sequence[float], q_d_ddot: Sequence[float]
                       ) -> tuple[list[float], list[float], list[float]]:
        """S, q_r_dot, q_r_ddot of one sample, joint by joint on n plain floats each.

        S = e_dot + lambda(e) (rad/s), q_r_dot = q_d_dot + lambda(e) (rad/s),
        q_r_ddot = q_d_ddot + lambda'(e) e_dot (rad/s^2): the branches of :meth:`lam_dlam`,
        evaluated per joint (the laws call this every sample). All four inputs have n values
        (not checked here: the laws take them from (n,) arrays).
        """
        pm1 = self.p - 1.0
        S: list[float] = []
        qr_dot: list[float] = []
        qr_ddot: list[float] = []
        for e_i, ed_i, vd_i, ad_i, (L, Lp, es, K1, K2, K2x2) in zip(
                e, e_dot, q_d_dot, q_d_ddot, self._joints):
            a = abs(e_i)
            if a > es:                       # Lambda sig(e)^p, Lambda p |e|^(p-1)
                ap1 = a ** pm1               # |e|^(p-1); a > es >= 0, so finite
                lam, dlam = L * ap1 * e_i, Lp * ap1
            else:                            # boundary layer: K1 e + K2 e |e|, K1 + 2 K2 |e|
                lam, dlam = (K1 + K2 * a) * e_i, K1 + K2x2 * a
            S.append(ed_i + lam)
            qr_dot.append(vd_i + lam)
            qr_ddot.append(ad_i + dlam * ed_i)
        return S, qr_dot, qr_ddot


@dataclass(frozen=True)
class LinearManifold:
    """Linear sliding manifold S = e_dot + Lambda e (LSMC baseline)."""

    Lambda: Array

    def __post_init__(self) -> None:
        object.__setattr__(self, '_Lam', tuple(self.Lambda.tolist()))   # for sliding_floats

    def lam(self, e: Array) -> Array:
        return self.Lambda * np.asarray(e, dtype=float)

    def dlam(self, e: Array) -> Array:
        return np.array(self.Lambda, dtype=float, copy=True)

    def lam_dlam(self, e: Array) -> tuple[Array, Array]:
        return self.lam(e), self.dlam(e)

    def sliding_floats(self, e: Sequence[float], e_dot: Sequence[float],
                       q_d_dot: Sequence[float], q_d_ddot: Sequence[float]
                       ) -> tuple[list[float], list[float], list[float]]:
        """S = e_dot + Lambda e, q_r_dot = q_d_dot + Lambda e, q_r_ddot = q_d_ddot + Lambda e_dot
        of one sample, joint by joint on n plain floats each (see TerminalManifold)."""
        S: list[float] = []
        qr_dot: list[float] = []
        qr_ddot: list[float] = []
        for e_i, ed_i, vd_i, ad_i, L in zip(e, e_dot, q_d_dot, q_d_ddot, self._Lam):
            lam = L * e_i
            S.append(ed_i + lam)
            qr_dot.append(vd_i + lam)
            qr_ddot.append(ad_i + L * ed_i)
        return S, qr_dot, qr_ddot


def unmodified_terminal_qr_ddot(e: Array, e_dot: Array, Lambda: Array, p: float,
                                q_d_ddot: Array) -> Array:
    """q_r_ddot of the plain terminal manifold (eq. 9): q_d_ddot + p Lambda sig(e)^(p-1) e_dot.

    Diverges as e -> 0 with e_dot != 0 (the singularity the modified manifold avoids). Kept for
    the tests and for illustration only.
    """
    with np.errstate(divide='ignore', invalid='ignore'):
        return q_d_ddot + p * Lambda * np.abs(e) ** (p - 1.0) * e_dot
