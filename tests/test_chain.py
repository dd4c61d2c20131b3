"""The O(M) characteristic function of platoon rings (stability.chain) and the crossing search
of long cells built on it.

Independent checks: the determinant of the full, unreduced ``2M x 2M`` characteristic matrix of
the nonlinear ring (``tests/reference.py``: laws rebuilt from the paper, Jacobians by complex
steps, its own steady state); the engine's dense mode matrix; the block-circulant path of
homogeneous rings; the dense eigenvalue scans of ``stability.mixed``; and stable intervals from
full-system eigenvalues (no delay) or a Chebyshev collocation of the whole ring (delays).
"""

from __future__ import annotations

import numpy as np
import pytest

from reference import RingDDE, reference_stable_set
from simulate.mixed import paper_arrangements
from stability import Arrangement, LinearRing, PlatoonModel, parse_arrangement
from stability.arrangement import Platoon
from stability.chain import ChainDeterminant
from stability.maps import stability_map
from stability.mixed import stable_intervals
from stability.neutral import NeutralSolver
from stability.roots import ring_modes
from stability.vehicles import VehicleClass, VehicleRing, parse_value


def _random_ring(rng: np.random.Generator, M: int) -> Arrangement:
    platoons: list[Platoon] = []
    total = 0
    while total < M:
        size = min(int(rng.integers(1, 8)), M - total)
        platoons.append(Platoon(size, cav=size > 1 or bool(rng.random() < 0.3)))
        total += size
    if len(platoons) < 3:  # the chain needs three platoons
        platoons = [Platoon(1, False)] * 2 + platoons
    return Arrangement(tuple(platoons))


def _heterogeneous(arr: Arrangement, rng: np.random.Generator) -> VehicleRing:
    cav_law = str(rng.choice(["ovm", "fvdm"]))
    cav_vals = {"a": float(rng.uniform(0.3, 2.0))}
    if cav_law == "fvdm":
        cav_vals["lambda_dv"] = float(rng.uniform(0.0, 0.8))
    return VehicleRing(arr, hdv=VehicleClass(values={"a": parse_value("U(0.4,1.2)"), "v_f": parse_value("N(20,1.5)")}),
                       cav=VehicleClass(cav_law, cav_vals), seed=int(rng.integers(1000)))


def _full_characteristic(ref: RingDDE, lam: complex, a: float) -> tuple[complex, float]:
    """``sign`` and ``log|det|`` of ``lam I - sum_k B_k exp(-lam lag_k)`` of the whole ring."""
    mats = ref.jacobians(a)
    A = lam * np.eye(mats[0].shape[0]) - sum(B * np.exp(-lam * lag) for B, lag in zip(mats, ref.lags))
    sign, logabs = np.linalg.slogdet(A)
    return complex(sign), float(logabs)


@pytest.mark.parametrize("seed", range(32))
def test_chain_determinant_equals_the_full_unreduced_system(seed):
    """30+ random rings, M = 10-200, every connection, heterogeneous laws and parameters,
    communication and reaction delays: ``det P`` through the chain against the dense determinant
    of the nonlinear ring's own ``2M x 2M`` characteristic matrix, to 1e-10 relative."""
    rng = np.random.default_rng(seed)
    M = int(rng.integers(10, 201))
    arr = _random_ring(rng, M)
    model = PlatoonModel(["ovm", "none", "front", "twoway"][seed % 4], p=float(rng.uniform(0, 1)),
                         delay=float(rng.uniform(0, 1)), delay_bwd=float(rng.uniform(0, 1)),
                         reaction_delay=float(rng.uniform(0, 0.4)) * (seed % 3 == 0))
    vehicles = _heterogeneous(arr, rng)
    h, a = float(rng.uniform(12, 30)), float(rng.uniform(0.2, 3.0))
    ring = LinearRing(model, arr, vehicles)
    assert ring.chain is not None  # log_characteristic goes through it
    ref = RingDDE(model, arr, arr.size, h, vehicles)
    pv = ring.partial_values(h, a)
    for lam in rng.normal(size=2) * 0.5 + 1j * rng.normal(size=2) * 2:
        sign, logabs = _full_characteristic(ref, complex(lam), a)
        got = complex(ring.log_characteristic(np.array([lam]), 0.0, "exact", pv)[0])
        # the ratio of the two determinants is 1 to 1e-10 (the full matrix is 2M x 2M)
        assert abs(np.exp(got - logabs) / sign - 1) < 1e-10


def _own_delays(arr: Arrangement, rng: np.random.Generator) -> VehicleRing:
    """A heterogeneous ring whose vehicles have their own delays: drawn link delays of the CAV
    leaders, drawn reaction times of the HDVs, one reaction time of the CAVs."""
    return VehicleRing(arr, hdv=VehicleClass(values={"a": parse_value("U(0.4,1.2)"),
                                                     "reaction_delay": parse_value("U(0.0,0.5)")}),
                       cav=VehicleClass("fvdm", {"a": float(rng.uniform(0.3, 2.0)), "lambda_dv": 0.3,
                                                 "delay": parse_value("U(0.1,0.9)"),
                                                 "delay_bwd": parse_value("LN(-1,0.5)"),
                                                 "reaction_delay": float(rng.uniform(0, 0.3))}),
                       seed=int(rng.integers(1000)))


@pytest.mark.parametrize("seed", range(12))
def test_chain_determinant_with_each_vehicles_own_delays(seed):
    """Per-link communication delays and per-vehicle reaction times: the chain against the full
    unreduced system, whose rows the reference builds from each vehicle's own delays."""
    rng = np.random.default_rng(100 + seed)
    arr = _random_ring(rng, int(rng.integers(10, 121)))
    model = PlatoonModel(["none", "front", "twoway"][seed % 3], p=float(rng.uniform(0, 1)))
    vehicles = _own_delays(arr, rng)
    ring = LinearRing(model, arr, vehicles)
    assert ring.uniform_reaction == ("hdv" not in vehicles.classes)  # drawn HDV reaction times
    assert (len(ring.lags) > 2) == (model.connection != "none")
    h, a = float(rng.uniform(12, 30)), float(rng.uniform(0.2, 3.0))
    ref = RingDDE(model, arr, arr.size, h, vehicles)
    pv = ring.partial_values(h, a)
    for lam in rng.normal(size=2) * 0.5 + 1j * rng.normal(size=2) * 2:
        sign, logabs = _full_characteristic(ref, complex(lam), a)
        got = complex(ring.log_characteristic(np.array([lam]), 0.0, "exact", pv)[0])
        dense = np.linalg.slogdet(ring.mode_matrix(np.array([lam]), 0.0, h, a))
        assert abs(np.exp(got - logabs) / sign - 1) < 1e-10
        assert abs(np.exp(dense[1][0] - logabs) * dense[0][0] / sign - 1) < 1e-10


def test_own_delays_pade_polynomial_and_delay_system():
    """The other delay treatments of per-vehicle delays: the Pade matrix polynomial is
    ``Q(lambda) P(lambda)`` with ``Q`` the product of one Pade denominator per distinct link delay
    and per distinct reaction time, and the exact delay system's characteristic matrix has the
    determinant of the exact mode matrix."""
    from stability.delays import DelayMethod

    rng = np.random.default_rng(5)
    arr = parse_arrangement("3,2,1,4,1c,1")
    ring = LinearRing(PlatoonModel("twoway"), arr, _own_delays(arr, rng))
    assert len(ring.lags) > 2 and not ring.uniform_reaction
    pade = DelayMethod.parse("pade:2")
    C = ring.matrix_polynomial(0.7, 22.0, 0.9, pade)
    lam = np.array([0.3 + 0.8j, -0.2 + 1.7j, 1.1 - 0.4j])
    delays = [x for x in ring.lags if x] + [x for x in np.unique(ring.reaction_delays) if x]
    Q = np.prod([np.polyval(pade.polynomials(d)[1], lam) for d in delays], axis=0)
    got = np.polynomial.polynomial.polyval(lam, C)  # shape (n, n, points)
    want = Q[None, None, :] * np.moveaxis(ring.mode_matrix(lam, 0.7, 22.0, 0.9, pade), 0, -1)
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    sys = ring.delay_system(0.7, 22.0, 0.9)
    # det(lam I_2n - B(lam)) = det(lam^2 I - ...) for the first-order form u = (xi, xi')
    exact = np.linalg.det(ring.mode_matrix(lam, 0.7, 22.0, 0.9))
    assert np.allclose(np.linalg.det(sys.characteristic_matrix(lam)), exact, rtol=1e-10)


def test_own_delays_intervals_against_collocation():
    """Stable intervals of a ring with per-link delays and per-vehicle reaction times against
    a Chebyshev collocation of the whole ring (tests/reference.py)."""
    arr = parse_arrangement("3,1,2,1,1")
    vehicles = VehicleRing(arr, hdv=VehicleClass(values={"a": 0.6, "reaction_delay": parse_value("U(0.1,0.3)")}),
                           cav=VehicleClass(values={"a": 1.0, "delay": parse_value("U(0.2,0.6)"),
                                                    "reaction_delay": 0.1}), seed=4)
    model = PlatoonModel("twoway")
    sm = stability_map(model, arr, headways=[22.0], ring_vehicles=arr.size, vehicles=vehicles)
    pt = sm.curves[0].points[0]
    ref = reference_stable_set(model, arr, arr.size, 22.0, 5.0, nodes=16, vehicles=vehicles)
    assert pt.certified and len(list(pt.stable_a)) == len(ref.intervals) >= 1
    for (lo, hi), (rlo, rhi) in zip(pt.stable_a, ref.intervals):
        assert lo == pytest.approx(rlo, rel=1e-7)
        assert (hi is None) == (rhi is None) and (hi is None or hi == pytest.approx(rhi, rel=1e-7))


@pytest.mark.parametrize("target", ["headway", "remote"])
def test_chain_equals_dense_mode_matrix_at_every_angle(target):
    """Remote delays (no reference ring for them) and complex mode angles: the engine's dense
    mode matrix."""
    rng = np.random.default_rng(7)
    for _ in range(6):
        arr = _random_ring(rng, int(rng.integers(20, 80)))
        model = PlatoonModel("twoway", delay=0.4, delay_bwd=0.7, delay_target=target, reaction_delay=0.2)
        ring = LinearRing(model, arr)
        lam = rng.normal(size=4) + 1j * rng.normal(size=4)
        theta = float(rng.uniform(0, np.pi))
        sign, logabs = np.linalg.slogdet(ring.mode_matrix(lam, theta, 21.0, 0.9))
        got = ring.log_characteristic(lam, theta, "exact", ring.partial_values(21.0, 0.9))
        assert np.allclose(np.exp(got - logabs), sign, rtol=1e-11, atol=0)


def test_chain_phase_steps_follow_the_dense_phase():
    """Factor by factor, the phase of det P along a finely sampled path is that of the dense
    determinant, however often the whole product winds."""
    rng = np.random.default_rng(11)
    for conn in ("none", "front", "twoway"):
        arr = _random_ring(rng, 90)
        ring = LinearRing(PlatoonModel(conn, delay=0.5), arr, _heterogeneous(arr, rng))
        path = 1j * np.linspace(0.02, 2.0, 1501)
        ld, ph, mod = ring.chain_factors(path, 0.0, "exact", ring.partial_values(22.0, 0.7))
        steps, flag = (x[0] for x in ring.chain.steps(ph[None], mod[None]))
        sign, _ = np.linalg.slogdet(ring.mode_matrix(path, 0.0, 22.0, 0.7))
        dense = np.diff(np.unwrap(np.angle(sign)))
        assert not flag.any()
        assert np.allclose(steps, dense, atol=1e-9)
        assert abs(steps.sum()) > 8 * np.pi  # the product winds: a plain phase difference would alias


def test_no_chain_below_three_platoons():
    assert ChainDeterminant.build(PlatoonModel("twoway").laws(parse_arrangement("10,1"))) is None
    assert not LinearRing(PlatoonModel("twoway"), parse_arrangement("10,1")).prefers_chain


@pytest.mark.parametrize("conn,delay", [("none", 0.0), ("front", 0.5), ("twoway", 0.5)])
def test_homogeneous_whole_ring_equals_the_block_circulant_ring(conn, delay):
    """``--arrangement 4x30`` (one cell of 120, the chain) against ``--N 4 --ring-vehicles 120``
    (30 Fourier modes of a cell of 4): the same stable intervals to 1e-9."""
    model = PlatoonModel(conn, delay=delay)
    hs = [15.0, 22.0, 30.0]
    whole = stability_map(model, parse_arrangement("4x30"), headways=hs, ring_vehicles=120)
    cells = stability_map(model, Arrangement.uniform(4), headways=hs, ring_vehicles=120)
    assert LinearRing(model, parse_arrangement("4x30")).prefers_chain
    for p, q in zip(whole.curves[0].points, cells.curves[0].points):
        assert p.certified and q.certified
        a, b = p.stable_a.to_array(), q.stable_a.to_array()
        assert a.shape == b.shape and np.allclose(a, b, rtol=1e-9, atol=0)


@pytest.mark.parametrize("name", ["segregated-N6-h30", "evenly-N6-k3", "evenly-N8-k5", "all-HDV"])
def test_mixed_table_through_the_chain(name):
    """The rings of the ``platoon-mixed`` table (whole 120-vehicle rings, no connection): the
    chain's certified crossings against the dense eigenvalue scan of ``stability.mixed``."""
    arr = paper_arrangements()[name]
    model = PlatoonModel("none")
    ring = LinearRing(model, arr)
    assert ring.prefers_chain
    got = NeutralSolver(ring, ring_modes(1), 5.0).solve([22.0])[0]
    dense = stable_intervals(model, arr, 22.0, 5.0)
    assert got.certified
    assert np.allclose(got.intervals.to_array(), dense.to_array(), rtol=1e-6, atol=0)


# heterogeneous whole rings against the full system: (cell, M, connection, delay, scan)
_CASES = [
    ("3x5,1x10", 25, "twoway", 0.0, "cav.a"),
    ("3x5,1x10", 25, "none", 0.0, "a"),
    ("2,1,1", 24, "front", 0.0, "hdv.a"),
    ("6x15,1x30", 120, "twoway", 0.0, "a"),
    ("6x15,1x30", 120, "none", 0.0, "cav.a"),
    ("4,1,1", 120, "front", 0.0, "a"),
    ("2,1", 12, "twoway", 0.6, "a"),
    ("3,1", 12, "front", 0.8, "cav.a"),
]
_SLOW = [
    ("3x5,1x10", 25, "twoway", 0.5, "cav.a"),
    ("4,1,2,1", 24, "front", 0.8, "a"),
    ("5,1,1", 21, "twoway", 0.4, "hdv.a"),
]


def _check_against_reference(cell, M, conn, delay, scan):
    arr = parse_arrangement(cell)
    hdv = VehicleClass(values={"a": parse_value("U(0.5,0.7)"), "v_f": parse_value("N(20,1)")})
    vehicles = VehicleRing(arr, hdv=hdv, cav=VehicleClass("fvdm", {"a": 1.0, "lambda_dv": 0.3}),
                           seed=3).repeated(M // arr.size)
    model = PlatoonModel(conn, delay=delay)
    sm = stability_map(model, vehicles.arrangement, headways=[22.0], ring_vehicles=M, vehicles=vehicles, scan=scan)
    pt = sm.curves[0].points[0]
    ref = reference_stable_set(model, vehicles.arrangement, M, 22.0, 5.0, nodes=16, vehicles=vehicles, scan=scan)
    assert sm.scan == scan and sm.to_dict()["scan"] == scan
    assert pt.certified
    want = [(lo, hi) for lo, hi in ref.intervals]
    got = list(pt.stable_a)
    assert len(got) == len(want), (got, want)
    for (lo, hi), (rlo, rhi) in zip(got, want):
        assert lo == pytest.approx(rlo, rel=1e-7, abs=1e-9 if rlo == 0 else 0)
        assert (hi is None) == (rhi is None) and (hi is None or hi == pytest.approx(rhi, rel=1e-7))


@pytest.mark.parametrize("case", _CASES, ids=[f"{c[0]}-M{c[1]}-{c[2]}-d{c[3]}-{c[4]}" for c in _CASES])
def test_heterogeneous_intervals_against_the_full_system(case):
    _check_against_reference(*case)


@pytest.mark.slow
@pytest.mark.parametrize("case", _SLOW, ids=[f"{c[0]}-M{c[1]}-{c[2]}-d{c[3]}-{c[4]}" for c in _SLOW])
def test_heterogeneous_delayed_intervals_against_collocation(case):
    _check_against_reference(*case)


def test_fast_phase_of_the_factors():
    """The kernel's arg (a polynomial, not atan2) against NumPy's angle in every quadrant, on
    the axes, at tiny and huge moduli."""
    from stability.chain import _arg

    rng = np.random.default_rng(3)
    z = (rng.normal(size=4000) + 1j * rng.normal(size=4000)) * 10.0 ** rng.uniform(-300, 300, 4000)
    z = np.concatenate([z, [1, -1, 1j, -1j, 1 + 1j, -1 - 1j, -1 + 1e-300j, -1 - 1e-300j, 0]])
    err = np.array([abs(_arg(complex(q)) - np.angle(q)) for q in z])
    assert err.max() < 1e-8
