"""Characteristic roots: residuals, a second root finder, Pade convergence, the translation root."""

import numpy as np
import pytest

from stability import Arrangement, LinearRing, PlatoonModel, parse_arrangement
from stability.counting import count_roots
from stability.roots import mode_roots, rightmost_root, ring_modes

CASES = [("twoway", "4", 0.35), ("twoway", "4", 1.2), ("twoway", "4", 2.0), ("front", "3", 0.8),
         ("twoway", "2,1", 1.6)]


@pytest.mark.parametrize("conn, cell, delay", CASES)
def test_exact_delay_roots_residual_and_argument_principle(conn, cell, delay):
    ring = LinearRing(PlatoonModel(conn, delay=delay), parse_arrangement(cell))
    h, a = 22.0, 0.8
    for theta in (0.3, 2.0):
        r = mode_roots(ring, theta, h, a, count=40)
        assert np.all(r.residuals <= 1e-10)
        # every root in a box right of Re = -0.5 is found: count them independently
        box = (-0.5, 0.6, -6.0, 6.0)
        inside = np.sum((r.roots.real > box[0]) & (r.roots.real < box[1])
                        & (r.roots.imag > box[2]) & (r.roots.imag < box[3]))
        f = lambda z, theta=theta: ring.characteristic(z, theta, h, a)
        assert count_roots(f, *box) == inside


def test_translation_root_is_removed_not_reported():
    ring = LinearRing(PlatoonModel("none"), Arrangement.uniform(3))
    r = mode_roots(ring, 0.0, 22.0, 2.0)
    assert np.all(np.abs(r.roots) > 1e-3)
    assert abs(ring.characteristic(np.array([0.0]), 0.0, 22.0, 2.0)[0]) < 1e-14
    assert rightmost_root(ring, 22.0, 2.0, [0.0]).growth_rate < 0


@pytest.mark.parametrize("delay", [0.35, 1.6])
def test_pade_converges_to_exact(delay):
    """Error of the rightmost root with Pade [K/K] shrinks with K (the table in the
    delays notebook prints the same numbers)."""
    ring = LinearRing(PlatoonModel("twoway", delay=delay), Arrangement.uniform(4))
    exact = mode_roots(ring, 1.0, 22.0, 0.8).rightmost
    errs = [abs(mode_roots(ring, 1.0, 22.0, 0.8, method=f"pade:{K}").rightmost - exact) for K in range(1, 7)]
    assert errs[-1] < 1e-9
    assert all(b < a for a, b in zip(errs, errs[1:]) if a > 1e-12)


def test_no_delay_roots_equal_companion_eigenvalues():
    ring = LinearRing(PlatoonModel("twoway"), Arrangement.uniform(3))
    r = mode_roots(ring, 0.7, 18.0, 0.9, count=6)
    K = ring.coupling_matrix(0.0, 0.7)
    fh, fdv, fv = ring.model.base.partials(18.0, 0.9)
    n = 3
    A = np.block([[np.zeros((n, n)), np.eye(n)], [fh * K, fv * np.eye(n) + fdv * K]])
    ev = np.linalg.eigvals(A)
    assert r.roots.size == ev.size
    assert max(np.min(np.abs(r.roots - e)) for e in ev) < 1e-10


def test_ring_modes_validation():
    with pytest.raises(ValueError, match="integer >= 1"):
        ring_modes(0)


_LONG = [  # (cell, connection, delay, heterogeneous with own delays)
    ("4x30", "twoway", 0.5, False),
    ("6x15,1x30", "none", 0.0, False),
    ("3,1,2,1,4,1,1c,1x3", "front", 0.8, True),
    ("2x4,1x3,5,1", "twoway", 0.3, True),
]


@pytest.mark.parametrize("cell,conn,delay,own", _LONG, ids=[c[0] for c in _LONG])
def test_long_cells_through_the_chain(cell, conn, delay, own):
    """Roots of long cells (Pade-seeded Newton on the chain determinant): residuals, the
    argument-principle count in a box (a second root finder), and the rightmost root against
    the whole ring's own linearization (dense eigenvalues, or a Chebyshev collocation)."""
    from reference import DenseReference, SpectralReference
    from stability.vehicles import VehicleClass, VehicleRing, parse_value

    arr = parse_arrangement(cell)
    model = PlatoonModel(conn, delay=delay)
    vehicles = None
    if own:
        vehicles = VehicleRing(arr, hdv=VehicleClass(values={"a": parse_value("U(0.5,0.9)"),
                                                         "reaction_delay": parse_value("U(0.1,0.3)")}),
                               cav=VehicleClass("fvdm", {"a": 1.2, "lambda_dv": 0.2,
                                                         "delay": parse_value("U(0.3,0.9)")}),
                               seed=2)
    ring = LinearRing(model, arr, vehicles)
    assert ring.prefers_chain
    h, a = 22.0, 0.9
    r = mode_roots(ring, 0.0, h, a, count=16)
    assert r.roots.size == 16 and np.all(r.residuals <= 1e-10)
    # the box's left edge in the widest gap between the real parts of the 16 rightmost roots:
    # count the roots right of it independently
    re = r.roots.real
    k = int(np.argmax(-np.diff(re)[4:])) + 4
    box = (0.5 * (re[k] + re[k + 1]), 0.6, -3.0, 3.0)
    inside = np.sum((re > box[0]) & (np.abs(r.roots.imag) < 3.0))
    f = lambda z: ring.characteristic(z, 0.0, h, a) / z  # the translation root deflated
    assert count_roots(f, *box) == inside
    ref = (DenseReference(model, arr, arr.size, h, vehicles) if not ring.delayed
           else SpectralReference(model, arr, arr.size, h, nodes=12, vehicles=vehicles))
    want, _ = ref.growth_rate(a)
    assert rightmost_root(ring, h, a, [0.0]).growth_rate == pytest.approx(want, abs=1e-7)
