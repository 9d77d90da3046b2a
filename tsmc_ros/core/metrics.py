"""The paper's performance indices (Section IV-B; docs/MODEL.md, section 4). Pure numpy.

Per joint, over the run [0, Tf] with t measured from the first sample:

    L2[e] = sqrt( (1/Tf) * integral_0^Tf |e|^2 dt )     RMS tracking error       (rad)
    eF    = max |e(t)|,  Tf - 2 s <= t <= Tf             final tracking accuracy  (rad)
    L2[u] = sqrt( (1/Tf) * integral_0^Tf |u|^2 dt )     RMS control effort       (A)
    um    = max |u(t)|                                  peak control effort      (A)

Quadrature: the composite trapezoidal rule on the recorded sample times (the 1 ms grid; a missing
sample just widens one interval). For a function periodic over [0, Tf] on a uniform grid the
trapezoidal rule is exact up to rounding for trigonometric polynomials of low degree, so
e = A sin(w t) over whole periods gives L2[e] = A / sqrt(2) to ~1e-15.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

INDEX_NAMES: tuple[str, ...] = ('L2e', 'eF', 'L2u', 'um')


@dataclass(frozen=True)
class Indices:
    """The four indices of one joint: ``L2e``, ``eF`` (rad), ``L2u``, ``um`` (A)."""

    L2e: float
    eF: float
    L2u: float
    um: float

    def as_dict(self) -> dict[str, float]:
        return {'L2e': self.L2e, 'eF': self.eF, 'L2u': self.L2u, 'um': self.um}


def _check(t: np.ndarray, x: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    if t.ndim != 1 or t.shape[0] < 2:
        raise ValueError(f'{name}: need at least 2 samples, got times of shape {t.shape}')
    if x.shape[0] != t.shape[0]:
        raise ValueError(f'{name}: {x.shape[0]} values for {t.shape[0]} times')
    if np.any(np.diff(t) <= 0):
        raise ValueError(f'{name}: sample times must be strictly increasing')
    if not np.all(np.isfinite(x)):
        raise ValueError(f'{name}: non-finite values')
    return t, x


def rms(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """sqrt((1/Tf) * trapz(x^2, t)) per column; ``t`` (N,) s, ``x`` (N,) or (N, n)."""
    t, x = _check(t, x, 'rms')
    tf = t[-1] - t[0]
    return np.sqrt(np.trapezoid(x * x, t, axis=0) / tf)


def final_max(t: np.ndarray, x: np.ndarray, window: float = 2.0) -> np.ndarray:
    """max |x| over the last ``window`` seconds [t_end - window, t_end] (whole run if shorter)."""
    t, x = _check(t, x, 'final_max')
    sel = t >= t[-1] - window - 1e-12   # tolerance: stamps are k * 1e-9 * 1e6 floats
    return np.max(np.abs(x[sel]), axis=0)


def peak(x: np.ndarray) -> np.ndarray:
    """max |x| per column."""
    x = np.asarray(x, dtype=np.float64)
    if x.shape[0] == 0:
        raise ValueError('peak: no samples')
    return np.max(np.abs(x), axis=0)


def indices(t_e: np.ndarray, e: np.ndarray, t_u: np.ndarray, u: np.ndarray,
            final_window: float = 2.0) -> list[Indices]:
    """Indices per joint from the error ``e`` (N, n) rad at times ``t_e`` (N,) s and the input
    ``u`` (M, n) A at times ``t_u`` (M,) s (each series on its own stamps)."""
    e = np.atleast_2d(np.asarray(e, dtype=np.float64).T).T
    u = np.atleast_2d(np.asarray(u, dtype=np.float64).T).T
    if e.shape[1] != u.shape[1]:
        raise ValueError(f'error has {e.shape[1]} joints, input has {u.shape[1]}')
    l2e = rms(t_e, e)
    ef = final_max(t_e, e, final_window)
    l2u = rms(t_u, u)
    um = peak(u)
    return [Indices(float(l2e[i]), float(ef[i]), float(l2u[i]), float(um[i]))
            for i in range(e.shape[1])]


def match_stamps(a_ns: np.ndarray, b_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices (ia, ib) with a_ns[ia] == b_ns[ib]: samples present in both series (sorted,
    unique stamps)."""
    _, ia, ib = np.intersect1d(np.asarray(a_ns), np.asarray(b_ns), assume_unique=True,
                               return_indices=True)
    return ia, ib
