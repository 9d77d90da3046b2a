"""Manifold of eq. 14-16 with the erratum of docs/MODEL.md section 1: continuity, oddness, no
singularity, eq. 12."""
from __future__ import annotations

import numpy as np
import pytest

from tsmc_ros.core.manifold import (LinearManifold, TerminalManifold, odd_ratio,
                                    positive_vector, sig, unmodified_terminal_qr_ddot)
from tsmc_ros.errors import ParameterError

P = 5 / 7


def paper_manifold(es: float = 1e-4, Lam: float = 10.0) -> TerminalManifold:
    return TerminalManifold(np.full(3, Lam), P, np.full(3, es))


@pytest.mark.parametrize('es', [1e-4, 1e-2, 0.3])
@pytest.mark.parametrize('Lam', [1.0, 10.0, 37.0])
def test_lambda_and_derivative_continuous_at_es(es: float, Lam: float) -> None:
    m = paper_manifold(es, Lam)
    h = es * 1e-9
    for s in (+1.0, -1.0):
        inside, outside = np.full(3, s * (es - h)), np.full(3, s * (es + h))
        lam_jump = np.abs(m.lam(outside) - m.lam(inside))
        dlam_jump = np.abs(m.dlam(outside) - m.dlam(inside))
        # A jump would be O(Lambda es^p) and O(Lambda es^(p-1)); differences here are O(h).
        assert np.all(lam_jump < 1e-6 * Lam * es ** P)
        assert np.all(dlam_jump < 1e-6 * Lam * es ** (P - 1))


def test_boundary_layer_uses_the_erratum_constants() -> None:
    """K1 = Lambda (2 - p) es^(p-1), K2 = Lambda (p - 1) es^(p-2) (the paper prints them without
    Lambda, and then lambda jumps at es: by more than half of Lambda es^p for Lambda = 10)."""
    es, Lam = 1e-4, 10.0
    m = paper_manifold(es, Lam)
    np.testing.assert_allclose(m.K1, Lam * (2 - P) * es ** (P - 1), rtol=1e-14)
    np.testing.assert_allclose(m.K2, Lam * (P - 1) * es ** (P - 2), rtol=1e-14)
    e = np.array([0.3 * es, -0.7 * es, es])                       # inside: K1 e + K2 e |e|
    np.testing.assert_allclose(m.lam(e), Lam * (2 - P) * es ** (P - 1) * e
                               + Lam * (P - 1) * es ** (P - 2) * e * np.abs(e), rtol=1e-12)
    printed = (2 - P) * es ** (P - 1) * es + (P - 1) * es ** (P - 2) * es * es
    assert abs(Lam * es ** P - printed) > 0.5 * Lam * es ** P


def test_lambda_derivative_matches_finite_difference() -> None:
    m = paper_manifold(1e-3)
    e = np.array([-0.2, -5e-4, 3e-4])
    h = 1e-9
    fd = (m.lam(e + h) - m.lam(e - h)) / (2 * h)
    np.testing.assert_allclose(m.dlam(e), fd, rtol=1e-5)


def test_lambda_is_odd() -> None:
    m = paper_manifold(1e-3)
    rng = np.random.default_rng(1)
    for _ in range(50):
        e = rng.normal(scale=rng.choice([1e-4, 1e-2, 1.0]), size=3)
        np.testing.assert_allclose(m.lam(-e), -m.lam(e), rtol=0, atol=1e-15)
        np.testing.assert_allclose(m.dlam(-e), m.dlam(e), rtol=0, atol=1e-12)
    assert np.all(m.lam(np.zeros(3)) == 0.0)


def test_sig_is_real_for_negative_arguments() -> None:
    x = np.array([-8.0, -1.0, 0.0, 1.0, 8.0])
    np.testing.assert_allclose(sig(x, 1 / 3), [-2.0, -1.0, 0.0, 1.0, 2.0])


def test_qr_ddot_bounded_where_unmodified_law_diverges() -> None:
    m = paper_manifold()
    e_dot = np.full(3, 0.1)
    q_d_ddot = np.zeros(3)
    bound = float(np.max(m.K1)) * 0.1 + 1e-12    # |lambda'| <= K1 inside |e| <= es
    modified, unmodified = [], []
    for e0 in np.logspace(-2, -14, 40):
        e = np.full(3, e0)
        modified.append(np.max(np.abs(q_d_ddot + m.dlam(e) * e_dot)))
        unmodified.append(np.max(np.abs(unmodified_terminal_qr_ddot(e, e_dot, m.Lambda, P,
                                                                    q_d_ddot))))
    assert max(modified) <= bound
    assert unmodified[-1] > 1e2 * bound         # grows like |e|^(p-1) -> infinity
    assert np.all(np.diff(unmodified) > 0)


def test_finite_time_reaching_eq12() -> None:
    """On S = 0 the error obeys e_dot = -lambda(e) (the project's lambda, RK4): it reaches
    |e| = es at t = (|e0|^(1-p) - es^(1-p)) / (Lambda (1-p)), before the eq. 12 time to e = 0."""
    Lam, es = 10.0, 1e-4
    m = paper_manifold(es, Lam)
    e0 = np.array([0.1, 0.5, -0.3])
    t_pred = (np.abs(e0) ** (1 - P) - es ** (1 - P)) / (Lam * (1 - P))
    t_zero = np.abs(e0) ** (1 - P) / (Lam * (1 - P))                # eq. 12
    e, t, dt = e0.copy(), 0.0, 1e-5
    reached = np.full(3, np.nan)
    while np.isnan(reached).any():
        k1 = -m.lam(e)
        k2 = -m.lam(e + dt / 2 * k1)
        k3 = -m.lam(e + dt / 2 * k2)
        k4 = -m.lam(e + dt * k3)
        e = e + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
        reached[np.isnan(reached) & (np.abs(e) <= es)] = t
        assert t < 1.0
    np.testing.assert_allclose(reached, t_pred, rtol=1e-3)
    assert np.all(reached < t_zero)


@pytest.mark.parametrize('manifold', [
    TerminalManifold(np.array([10.0, 7.0, 30.0]), P, np.array([1e-4, 1e-2, 0.3])),
    LinearManifold(np.array([30.0, 12.0, 5.0]))])
def test_sliding_floats_match_the_array_manifold(manifold: object) -> None:
    """The per-joint float path of the laws agrees with lam_dlam on arrays, in both branches."""
    rng = np.random.default_rng(8)
    for _ in range(300):
        scale = rng.choice([1e-5, 1e-3, 1e-1, 1.0], size=3)
        e, e_dot = rng.normal(size=3) * scale, rng.normal(size=3)
        q_d_dot, q_d_ddot = rng.normal(size=3), rng.normal(size=3)
        lam, dlam = manifold.lam_dlam(e)                                # type: ignore[attr-defined]
        S, qr_dot, qr_ddot = manifold.sliding_floats(                   # type: ignore[attr-defined]
            e.tolist(), e_dot.tolist(), q_d_dot.tolist(), q_d_ddot.tolist())
        np.testing.assert_allclose(S, e_dot + lam, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(qr_dot, q_d_dot + lam, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(qr_ddot, q_d_ddot + dlam * e_dot, rtol=1e-14, atol=1e-15)
        assert all(type(v) is float for v in S + qr_dot + qr_ddot)
    zero = [0.0] * 3
    assert manifold.sliding_floats(zero, zero, zero, zero) == (zero, zero, zero)  # type: ignore


def test_linear_manifold() -> None:
    m = LinearManifold(np.array([30.0, 30.0, 30.0]))
    e = np.array([0.1, -0.2, 0.0])
    np.testing.assert_allclose(m.lam(e), 30 * e)
    np.testing.assert_allclose(m.dlam(e), [30.0] * 3)


@pytest.mark.parametrize('bad', [[4, 7], [5, 6], [7, 5], [-5, 7], [5, 5], 0.714, 'five/seven',
                                 [5, 7, 9]])
def test_odd_ratio_rejects(bad: object) -> None:
    with pytest.raises(ParameterError, match='gains.p'):
        odd_ratio(bad, 'gains.p')


def test_odd_ratio_accepts() -> None:
    assert float(odd_ratio([5, 7], 'p')) == pytest.approx(5 / 7)
    assert float(odd_ratio('9/11', 'r')) == pytest.approx(9 / 11)


@pytest.mark.parametrize('bad', [[1.0, -1.0, 1.0], [1.0, np.nan, 1.0], [1.0, 1.0], 0.0, np.inf])
def test_positive_vector_rejects(bad: object) -> None:
    with pytest.raises(ParameterError, match='gains.K'):
        positive_vector(bad, 'gains.K', 3)
