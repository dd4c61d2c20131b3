"""Checks of the pseudospectral characteristic roots against independent references."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import lambertw

from stability.linear import DelaySystem
from stability.spectral import spectral_eigenvalues


def scalar(b: complex, tau: float, a: complex = 0.0) -> DelaySystem:
    """``u' = a u(t) + b u(t - tau)``."""
    return DelaySystem((0.0, tau), (np.array([[a]], dtype=complex), np.array([[b]], dtype=complex)))


def lambert_roots(b: complex, tau: float, branches: int = 40) -> np.ndarray:
    """Roots of ``lam = b exp(-lam tau)``: ``W_k(b tau) / tau``, sorted by decreasing real part."""
    r = np.array([lambertw(b * tau, k) / tau for k in range(-branches, branches + 1)])
    return r[np.argsort(-r.real)]


def nearest_error(approx: np.ndarray, exact: np.ndarray) -> np.ndarray:
    return np.abs(approx[:, None] - exact[None, :]).min(axis=0)


def newton(system: DelaySystem, lam: complex, steps: int = 30) -> complex:
    """Newton on ``det M(lam)`` with ``(det M)' / det M = tr(M^{-1} M')``."""
    eye = np.eye(system.dimension)
    for _ in range(steps):
        M = system.characteristic_matrix(lam)
        dM = eye + sum(lag * np.exp(-lam * lag) * B for lag, B in zip(system.lags, system.matrices))
        step = 1.0 / np.trace(np.linalg.solve(M, dM))
        lam = lam - step
        if abs(step) < 1e-15 * max(1.0, abs(lam)):
            break
    return complex(lam)


def test_lambert_w_real_coefficient():
    exact = lambert_roots(-1.0, 1.0)[:6]  # W_k(-1): u' = -u(t - 1)
    ev = spectral_eigenvalues(scalar(-1.0, 1.0), nodes=32)
    assert ev.shape == (33,)
    assert np.all(nearest_error(ev, exact) < 1e-10)
    # the rightmost computed values are the rightmost roots (no spurious ones to their right)
    np.testing.assert_allclose(np.sort(ev[:2].real), np.sort(exact[:2].real), atol=1e-12)


def test_convergence_in_nodes():
    exact = lambert_roots(-1.0, 1.0)[:4]
    errors = [nearest_error(spectral_eigenvalues(scalar(-1.0, 1.0), n), exact).max() for n in (6, 10, 16, 24)]
    assert all(b < a / 10 for a, b in zip(errors, errors[1:3]))  # spectral decay until rounding level
    assert errors[-1] < 1e-12


@pytest.mark.parametrize("b, tau", [(-0.7 + 1.3j, 1.0), (2.0 - 0.5j, 0.4), (-1.5j, 2.5)])
def test_complex_scalar_coefficient(b, tau):
    exact = lambert_roots(b, tau)[:5]
    ev = spectral_eigenvalues(scalar(b, tau), nodes=40)
    assert np.all(nearest_error(ev, exact) < 1e-9)
    assert abs(ev[0] - exact[0]) < 1e-9  # not conjugate-symmetric: one rightmost root


def test_two_lags_matches_newton_on_determinant():
    rng = np.random.default_rng(7)
    B = [rng.normal(size=(2, 2)) + 1j * rng.normal(size=(2, 2)) for _ in range(3)]
    system = DelaySystem((0.0, 0.3, 1.1), (B[0] * 0.5, B[1], B[2] * 0.5))
    ev = spectral_eigenvalues(system, nodes=48)
    assert ev.shape == (49 * 2,)
    for approx in ev[:6]:
        root = newton(system, approx)
        det = np.linalg.det(system.characteristic_matrix(root))
        assert abs(det) < 1e-10 * (1 + abs(root) ** 2)
        assert abs(root - approx) < 1e-8 * (1 + abs(root))


def test_more_nodes_agree_on_two_lag_system():
    B0 = np.array([[0.0, 1.0], [-0.5, -0.2]], dtype=complex)
    B1 = np.array([[0.0, 0.0], [0.4j, -0.3]])
    B2 = np.array([[0.0, 0.0], [-0.6, 0.1 + 0.2j]])
    system = DelaySystem((0.0, 0.5, 2.0), (B0, B1, B2))
    coarse, fine = spectral_eigenvalues(system, 30)[:4], spectral_eigenvalues(system, 60)[:4]
    np.testing.assert_allclose(coarse, fine, atol=1e-9)


def test_no_delay_is_matrix_eigenvalues():
    rng = np.random.default_rng(3)
    A, C = rng.normal(size=(3, 3)) + 1j * rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    ev = spectral_eigenvalues(DelaySystem((0.0,), (A,)))
    np.testing.assert_allclose(np.sort_complex(ev), np.sort_complex(np.linalg.eigvals(A)), atol=1e-12)
    ev2 = spectral_eigenvalues(DelaySystem((0.0, 0.0), (A, C)), nodes=5)
    np.testing.assert_allclose(np.sort_complex(ev2), np.sort_complex(np.linalg.eigvals(A + C)), atol=1e-12)
    assert np.all(np.diff(ev.real) <= 0)


def test_sorted_by_decreasing_real_part():
    ev = spectral_eigenvalues(scalar(-1.0 + 0.5j, 1.0, a=0.3), nodes=12)
    assert ev.shape == (13,) and np.all(np.diff(ev.real) <= 0)


def test_zero_lag_and_interior_node_lag():
    # u' = a u + b u(t - 1/2) + c u(t - 1); tau/2 is a Chebyshev node for even N
    system = DelaySystem((0.0, 0.5, 1.0), (np.array([[-0.2]]), np.array([[0.0]]), np.array([[-1.0]])))
    exact = lambert_roots(-1.0 * np.exp(0.2), 1.0)[:4] - 0.2  # shift lam -> lam - 0.2
    ev = spectral_eigenvalues(system, nodes=32)
    assert np.all(nearest_error(ev, exact) < 1e-10)


@pytest.mark.parametrize("nodes", [1, 0, -3, 2.5, "8", True, None])
def test_bad_nodes(nodes):
    with pytest.raises(ValueError, match="nodes"):
        spectral_eigenvalues(scalar(-1.0, 1.0), nodes=nodes)


def test_numpy_integer_nodes_accepted():
    assert spectral_eigenvalues(scalar(-1.0, 1.0), nodes=np.int64(4)).shape == (5,)


def test_negative_lag_rejected():
    with pytest.raises(ValueError, match="lags"):
        spectral_eigenvalues(scalar(-1.0, -1.0))
