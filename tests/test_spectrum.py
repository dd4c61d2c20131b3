"""spectrum(): the rightmost root of every mode, against the full unreduced ring and per-mode roots."""

import subprocess
import sys

import numpy as np
import pytest

from reference import DenseReference, SpectralReference
from stability import LinearRing, PlatoonModel, idm, parse_arrangement
from stability.roots import mode_roots, rightmost_root, ring_modes, spectrum


def bloch_basis(M: int, n: int, theta: float) -> np.ndarray:
    """Orthonormal basis of the states ``x_{c, q} = e^{i theta c} u_q``, ``v`` alike (cell ``c``
    ahead of ``c - 1``): the full ring's Jacobian maps it into itself (block-circulant)."""
    m = M // n
    U = np.zeros((2 * M, 2 * n), dtype=complex)
    for c in range(m):
        for q in range(n):
            U[c * n + q, q] = U[M + c * n + q, n + q] = np.exp(1j * theta * c) / np.sqrt(m)
    return U


def rightmost_with_ties(ev: np.ndarray) -> complex:
    """The rule spectrum() documents: max real part, ties (1e-10) to the largest imaginary part."""
    top = ev.real.max()
    tie = ev[ev.real >= top - 1e-10 * max(1.0, np.abs(ev).max())]
    return complex(tie[np.argmax(tie.imag)])


UNDELAYED = [
    ("ovm", "1", 20, 22.0, 1.0, None),
    ("ovm", "1", 20, 22.0, 3.0, None),
    ("twoway", "4", 24, 22.0, 0.8, None),
    ("none", "6,1,1", 16, 22.0, 0.6, None),
    ("front", "2", 12, 15.0, 1.5, None),
    ("twoway", "3,1", 16, 20.0, 0.5, None),
    ("none", "3", 12, 25.0, 1.2, "idm"),
]


@pytest.mark.parametrize("conn, cell, M, h, a, base", UNDELAYED)
def test_undelayed_spectrum_matches_the_full_unreduced_jacobian(conn, cell, M, h, a, base):
    model = PlatoonModel(conn, **({"base": idm()} if base == "idm" else {}))
    arr = parse_arrangement(cell)
    ring = LinearRing(model, arr)
    modes = ring_modes(M // arr.size)
    s = spectrum(ring, h, a, modes)
    ref = DenseReference(model, arr, M, h)
    J = ref.matrix(a)  # 2M x 2M, from the laws written out (tests/reference.py)
    full = ref.eigenvalues(a)  # translation root deflated exactly
    scale = max(1.0, np.abs(full).max())
    for k, th in enumerate(modes):
        U = bloch_basis(M, arr.size, th)
        np.testing.assert_allclose(J @ U, U @ (U.conj().T @ J @ U), atol=1e-12 * scale)
        ev = np.linalg.eigvals(U.conj().T @ J @ U)  # the full system's roots of this mode
        if th == 0.0:
            ev = np.delete(ev, np.argmin(np.abs(ev)))
        got = complex(s.values[k])
        assert abs(got - rightmost_with_ties(ev)) < 1e-9 * scale, (k, th)
        assert np.min(np.abs(full - got)) < 1e-9 * scale  # an eigenvalue of the whole ring
        # and the engine's own per-mode root finder agrees (up to the order of ties)
        assert mode_roots(ring, th, h, a).rightmost.real == pytest.approx(got.real, abs=1e-10 * scale)
    # over all modes (each +-theta pair counted once) the growth rate of the whole ring
    assert float(s.real.max()) == pytest.approx(float(full.real.max()), abs=1e-10 * scale)


@pytest.mark.parametrize("conn, cell, M, delay, tau_r", [
    ("twoway", "4", 16, 0.5, 0.0),
    ("front", "2", 12, 0.8, 0.0),
    ("ovm", "1", 12, 0.0, 0.3),
])
def test_delayed_spectrum_matches_rightmost_root_per_mode_and_the_whole_ring(conn, cell, M, delay, tau_r):
    model = PlatoonModel(conn, delay=delay, reaction_delay=tau_r)
    arr = parse_arrangement(cell)
    ring = LinearRing(model, arr)
    modes = ring_modes(M // arr.size)
    h, a = 22.0, 0.9
    s = spectrum(ring, h, a, modes)
    for k, th in enumerate(modes):
        rr = rightmost_root(ring, h, a, [th])
        got = complex(s.values[k])
        assert got.real == pytest.approx(rr.growth_rate, abs=1e-10)
        # a root of the mode's characteristic function
        P = ring.mode_matrix(np.array([got]), th, h, a)[0]
        assert np.linalg.svd(P, compute_uv=False)[-1] < 1e-9 * max(1.0, np.abs(P).max())
    # the whole ring's delay system collocated independently (Breda-Maset-Vermiglio)
    rate, _ = SpectralReference(model, arr, M, h, nodes=24).growth_rate(a)
    assert float(s.real.max()) == pytest.approx(rate, abs=1e-8)
    assert float(s.real.max()) == pytest.approx(rightmost_root(ring, h, a, modes).growth_rate, abs=1e-12)


def test_pade_and_labels():
    ring = LinearRing(PlatoonModel("twoway", delay=0.6), parse_arrangement("3"))
    modes = ring_modes(10)
    s = spectrum(ring, 22.0, 0.8, modes, method="pade:4")
    for k, th in enumerate(modes):
        assert complex(s.values[k]).real == pytest.approx(
            mode_roots(ring, th, 22.0, 0.8, method="pade:4").rightmost.real, abs=1e-12)
    assert s.dims == ("theta",) and s.dtype == complex and s.name == "rightmost_root"
    np.testing.assert_array_equal(s["theta"].values, modes)
    assert s["theta"].attrs["units"] == "rad"
    assert s.attrs["h"] == 22.0 and s.attrs["a"] == 0.8 and s.attrs["units"] == "1/s"
    assert s.attrs["delay_method"] == "pade:4" and s.attrs["arrangement"] == "3"
    one = spectrum(ring, 22.0, 0.8, 0.5)  # a scalar mode
    assert one.sizes["theta"] == 1
    with pytest.raises(ValueError, match="1-D"):
        spectrum(ring, 22.0, 0.8, [[0.1]])


def test_importing_the_packages_does_not_load_xarray():
    code = ("import sys, stability, stability.roots, stability.maps, stability.intervals, "
            "simulate, simulate.result; sys.exit('xarray' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], timeout=300).returncode == 0
