"""Checks of argument-principle root counting against functions with known zeros."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st
from scipy.special import lambertw

from stability.counting import count_roots, winding_number
from stability.linear import DelaySystem
from stability.spectral import spectral_eigenvalues

LAMBERT = np.array([lambertw(-1.0, k) for k in range(-60, 61)])  # zeros of lam + exp(-lam)


def product(roots: np.ndarray):
    return lambda z: np.prod(z[:, None] - roots[None, :], axis=1)


def inside(roots: np.ndarray, re_min, re_max, im_min, im_max) -> int:
    return int(np.sum((roots.real > re_min) & (roots.real < re_max) & (roots.imag > im_min) & (roots.imag < im_max)))


def boundary_distance(roots: np.ndarray, re_min, re_max, im_min, im_max) -> float:
    """Distance from the roots to the rectangle's boundary (lines through its edges)."""
    return float(np.min(np.abs(np.concatenate([roots.real - re_min, roots.real - re_max,
                                               roots.imag - im_min, roots.imag - im_max]))))


def test_winding_number_basics():
    z = np.exp(2j * np.pi * np.arange(50) / 50)
    assert winding_number(z**4) == 4
    assert winding_number(z**-2) == -2
    assert winding_number(3 + z) == 0
    assert winding_number(np.append(z, z[0])) == 1  # explicitly closed sequence
    assert winding_number(list(z[::-1])) == -1


@pytest.mark.parametrize("values", [[1, 2], [1, 0, 1j, -1], [1, np.nan, 1j, -1], [1, np.inf, 1j]])
def test_winding_number_bad_input(values):
    with pytest.raises(ValueError):
        winding_number(values)


def test_multiplicity_and_polynomial_coefficients():
    roots = np.array([0.3 + 0.2j, 0.3 + 0.2j, 0.3 + 0.2j, -0.5j, 2.0 + 2.0j])
    coeffs = np.poly(roots)
    assert count_roots(lambda z: np.polyval(coeffs, z), -1, 1, -1, 1) == 4
    assert count_roots(lambda z: np.polyval(coeffs, z), -1, 3, 0, 3) == 4
    assert count_roots(lambda z: np.polyval(coeffs, z), 1, 3, -1, 1) == 0


@settings(max_examples=60, deadline=None)
@given(
    roots=st.lists(st.complex_numbers(max_magnitude=3.0, allow_nan=False, allow_infinity=False),
                   min_size=1, max_size=8),
    box=st.tuples(*[st.floats(-3.5, 3.5) for _ in range(4)]),
)
def test_polynomials_with_random_roots(roots, box):
    roots = np.array(roots, dtype=complex)
    re_min, re_max = sorted(box[:2])
    im_min, im_max = sorted(box[2:])
    assume(re_max - re_min > 0.1 and im_max - im_min > 0.1)
    assume(boundary_distance(roots, re_min, re_max, im_min, im_max) > 1e-3)
    expected = inside(roots, re_min, re_max, im_min, im_max)
    assert count_roots(product(roots), re_min, re_max, im_min, im_max) == expected


@pytest.mark.parametrize("rect", [(-2, 1, -10, 10), (-4, 0, -30, 30), (-3.5, -1, 5, 40), (-6, 2, -60, -1)])
def test_lambert_w_zeros_of_exponential_polynomial(rect):
    expected = inside(LAMBERT, *rect)
    assert expected > 0
    assert count_roots(lambda z: z + np.exp(-z), *rect) == expected


def test_counts_agree_with_spectral_roots():
    B0 = np.array([[0.0, 1.0], [-0.5, -0.2]], dtype=complex)
    B1 = np.array([[0.0, 0.0], [0.4j, -0.3]])
    B2 = np.array([[0.0, 0.0], [-0.6, 0.1 + 0.2j]])
    system = DelaySystem((0.0, 0.5, 2.0), (B0, B1, B2))
    roots = spectral_eigenvalues(system, 60)
    rect = (-1.0, 1.0, -6.0, 6.0)
    assert boundary_distance(roots[np.abs(roots) < 20], *rect) > 1e-2
    det = lambda z: np.linalg.det(system.characteristic_matrix(z))
    assert count_roots(det, *rect) == inside(roots, *rect) > 0


def test_zero_on_boundary_raises():
    with pytest.raises(RuntimeError, match="vanishes"):
        count_roots(lambda z: z - 1.0, -1, 1, -1, 1)  # zero at a sample (midpoint of an edge)
    with pytest.raises(RuntimeError, match="unresolved"):
        count_roots(lambda z: z - (1.0 + 1 / 3 * 1j), -1, 1, -1, 1, max_points=2**14)  # between samples
    with pytest.raises(RuntimeError, match="not finite"), np.errstate(divide="ignore", invalid="ignore"):
        count_roots(lambda z: 1 / (z - 0.5), 0.5, 1, -1, 1)  # pole on the boundary


def test_meromorphic_counts_zeros_minus_poles():
    assert count_roots(lambda z: (z - 0.1) / (z + 0.2j) ** 2, -1, 1, -1, 1) == -1


@pytest.mark.parametrize(
    "args, kwargs",
    [((1, -1, -1, 1), {}), ((-1, 1, 0, 0), {}), ((-1, np.inf, -1, 1), {}), ((-1, 1, -1, np.nan), {}),
     ((-1, 1, -1, 1), {"points": 4}), ((-1, 1, -1, 1), {"points": 100.0}),
     ((-1, 1, -1, 1), {"points": 4096, "max_points": 2048})],
)
def test_bad_arguments(args, kwargs):
    with pytest.raises(ValueError):
        count_roots(lambda z: z, *args, **kwargs)


def test_non_vectorized_function_rejected():
    with pytest.raises(ValueError, match="shape"):
        count_roots(lambda z: np.sum(z), -1, 1, -1, 1)
