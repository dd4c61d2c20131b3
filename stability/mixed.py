"""Mixed CAV/HDV rings analysed exactly, and the order-invariance of the no-connection model.

For an undelayed model the whole ring is one linear system ``u' = J u`` of size ``2M``
(``u = (xi, xi')``); :func:`ring_jacobian` assembles ``J`` from the shared laws
(:meth:`stability.PlatoonModel.laws`) and the base law's partial derivatives, and
:func:`growth_rate` is its largest real part with the translation root removed. Mixed rings of
the paper (120 vehicles, one whole-ring cell) are small enough for dense eigenvalues.

Order invariance (no connection)
--------------------------------
In the no-connection model every vehicle follows exactly one other vehicle: an HDV or a
platoon leader the vehicle directly ahead (one gap), a follower ``k`` gaps behind its leader
that leader. Write ``c(lam) = f_h + f_dv lam`` and ``D_k(lam) = lam^2 - f_v lam + c(lam)/k``;
the linearized law of vehicle ``i`` is ``D_{k_i} xi_i = (c / k_i) xi_{target(i)}``. The matrix
``diag(D_{k_i}) - (c / k_i) E_{i, target(i)}`` is that of a functional graph with a single
cycle: the leaders, the HDVs and the tails of the platoons of size ``>= 2``; the other
followers hang off it. Its determinant is (Laplace expansion along the tree vehicles, then the
determinant of a diagonal-minus-weighted-cycle matrix, ``prod d - prod w``) ::

    chi(lam) = prod_p prod_{k=1}^{n_p - 2} D_k(lam)
               * [ prod_p L_p(lam) - prod_p W_p(lam) ],

with ``L_p = D_1 D_{n_p - 1}`` and ``W_p = c^2 / (n_p - 1)`` for a platoon of ``n_p >= 2``,
``L_p = D_1`` and ``W_p = c`` for ``n_p = 1``. Every factor depends on one platoon only and
products commute, so the characteristic polynomial depends only on the MULTISET of platoon
sizes, not on their order around the ring. Equivalently ``prod_p T_p(lam) = 1`` with the
per-platoon loop transfer ``T_p = W_p / L_p``. (:func:`loop_characteristic` evaluates it.)

With front connection every vehicle still has one target, but a leader's target and weight
depend on its neighbour: the leader of the CAV platoon ahead (``n_ahead`` gaps, delayed) or the
HDV directly ahead. The loop factors then belong to adjacent PAIRS of platoons, which a
reordering changes; two-way connection adds a backward term (two targets). In both cases the
order matters (:func:`order_check`, ``tests/test_mixed.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arrangement import Arrangement
from .equilibrium import equilibrium
from .intervals import StableIntervals
from .platoon import PlatoonModel

__all__ = ["ring_jacobian", "ring_eigenvalues", "growth_rate", "stable_intervals",
           "loop_characteristic", "permuted", "OrderCheck", "order_check"]


def ring_jacobian(model: PlatoonModel, arrangement: Arrangement, h: float, a: float,
                  cells: int = 1) -> np.ndarray:
    """The ``2M x 2M`` linearization of an undelayed ring about its equilibrium.

    Parameters
    ----------
    model : PlatoonModel
        Without delays (``tau_f = tau_b = tau_r = 0`` where they act).
    arrangement : Arrangement
        The cell, repeated ``cells`` times (``M = cells * arrangement.size``).
    h, a : float
        Mean headway (m) and sensitivity (1/s).

    Examples
    --------
    >>> from stability import parse_arrangement
    >>> J = ring_jacobian(PlatoonModel("none"), parse_arrangement("3,1"), 22.0, 1.0, cells=2)
    >>> J.shape
    (16, 16)
    """
    laws = model.laws(arrangement)
    vals = model.values
    delays = {float(t.delay.subs(vals)) for law in laws for t in law.terms}
    if max(delays | {float(model.reaction_delay)}) > 0:
        raise ValueError("ring_jacobian needs an undelayed model (use stability.roots for delays)")
    n, M = len(laws), len(laws) * cells
    eq = equilibrium(model, arrangement, h, a)
    gaps = np.tile(eq.headways, cells)
    J = np.zeros((2 * M, 2 * M))
    J[:M, M:] = np.eye(M)
    weights = [[(float(t.weight.subs(vals)), t.offset) for t in law.terms] for law in laws]
    partials: dict[float, tuple[float, ...]] = {}  # (f_h, f_dv, f_v) per headway
    for i in range(M):
        for w, off in weights[i % n]:
            j = (i + off) % M
            span = np.arange(i, i + off) if off > 0 else np.arange(i + off, i)
            H = float(gaps[span % M].sum() / abs(off))
            if H not in partials:
                partials[H] = tuple(float(q) for q in model.base.partials(H, a, speed=eq.speed))
            fh, fdv, fv = partials[H]
            J[M + i, j] += w * fh / off
            J[M + i, i] -= w * fh / off
            J[M + i, M + j] += w * fdv / off
            J[M + i, M + i] += w * (fv - fdv / off)
    return J


def ring_eigenvalues(model: PlatoonModel, arrangement: Arrangement, h: float, a: float,
                     cells: int = 1) -> np.ndarray:
    """Eigenvalues of :func:`ring_jacobian`, the translation root (smallest modulus) removed,
    sorted by decreasing real part."""
    ev = np.linalg.eigvals(ring_jacobian(model, arrangement, h, a, cells))
    ev = np.delete(ev, np.argmin(np.abs(ev)))
    return ev[np.argsort(-ev.real, kind="stable")]


def growth_rate(model: PlatoonModel, arrangement: Arrangement, h: float, a: float,
                cells: int = 1) -> float:
    """``max Re lambda`` of the ring (translation root excluded), 1/s.

    Examples
    --------
    >>> from stability import Arrangement
    >>> growth_rate(PlatoonModel("ovm"), Arrangement.uniform(1), 22.0, 3.0, cells=20) < 0
    True
    """
    return float(ring_eigenvalues(model, arrangement, h, a, cells)[0].real)


def stable_intervals(model: PlatoonModel, arrangement: Arrangement, h: float, a_max: float = 5.0,
                     cells: int = 1, samples: int = 50, tol: float = 1e-8) -> StableIntervals:
    """Intervals of ``a`` in ``(0, a_max]`` where the ring is linearly stable.

    A scan of :func:`growth_rate` on ``samples`` points, then bisection of every sign change
    (no monotonicity assumed). ``None`` as upper end: stable up to ``a_max``.

    Returns
    -------
    StableIntervals
        The stable set (it iterates as ``(lo, hi)`` pairs).

    Examples
    --------
    >>> from stability import Arrangement
    >>> iv = stable_intervals(PlatoonModel("ovm"), Arrangement.uniform(1), 22.0, cells=40)
    >>> round(iv.critical_a, 4)          # 2 V'(22) cos^2(pi/40)
    2.0815
    """
    if not a_max > 0:
        raise ValueError(f"a_max must be > 0, got {a_max}")
    if model.base.affine_in_sensitivity:
        # J is affine in a (equilibrium independent of a): two assemblies give every a exactly
        J1 = ring_jacobian(model, arrangement, h, 1.0, cells)
        dJ = ring_jacobian(model, arrangement, h, 2.0, cells) - J1

        def rate(x: float) -> float:
            ev = np.linalg.eigvals(J1 + (x - 1.0) * dJ)
            return float(np.delete(ev, np.argmin(np.abs(ev))).real.max())
    else:
        def rate(x: float) -> float:
            return growth_rate(model, arrangement, h, x, cells)
    grid = np.linspace(a_max / samples, a_max, samples)
    g = np.array([rate(x) for x in grid])
    edges: list[float] = []
    for k in np.flatnonzero(np.sign(g[:-1]) != np.sign(g[1:])):
        lo, hi, glo = grid[k], grid[k + 1], g[k]
        while hi - lo > tol * (1 + hi):
            mid = 0.5 * (lo + hi)
            gm = rate(mid)
            if np.sign(gm) == np.sign(glo):
                lo, glo = mid, gm
            else:
                hi = mid
        edges.append(float(0.5 * (lo + hi)))
    points = [0.0, *edges, a_max]
    out: list[tuple[float, float | None]] = []
    for left, right in zip(points[:-1], points[1:]):
        if rate(0.5 * (left + right)) < 0:
            out.append((left, None if right == a_max else right))
    return StableIntervals(out, a_max)


def loop_characteristic(model: PlatoonModel, arrangement: Arrangement, h: float, a: float, lam,
                        cells: int = 1) -> np.ndarray:
    """``chi(lam)`` of the no-connection ring from the per-platoon product (module docstring).

    Only the platoon sizes enter; compare :func:`ring_eigenvalues` (its roots) and
    :func:`permuted` (its invariance).

    Examples
    --------
    >>> from stability import parse_arrangement
    >>> m, arr = PlatoonModel("none"), parse_arrangement("6,1,1")
    >>> lam = ring_eigenvalues(m, arr, 22.0, 0.6, cells=3)[:4]
    >>> bool(np.all(np.abs(loop_characteristic(m, arr, 22.0, 0.6, lam, cells=3))
    ...             < 1e-8 * np.abs(loop_characteristic(m, arr, 22.0, 0.6, lam + 0.1, cells=3))))
    True
    """
    if model.connection not in ("none", "ovm"):
        raise ValueError("the loop product holds for the no-connection model only")
    if model.reaction_delay:
        raise ValueError("loop_characteristic needs an undelayed model")
    lam = np.asarray(lam, dtype=complex)
    eq = equilibrium(model, arrangement, h, a)
    fh, fdv, fv = (float(q) for q in model.base.partials(float(eq.headways[0]), a, speed=eq.speed))
    c = fh + fdv * lam

    def D(k: int):
        return lam ** 2 - fv * lam + c / k

    sizes = [1] * arrangement.size if model.connection == "ovm" else \
        [pl.size for pl in arrangement.platoons]
    tree = np.ones_like(lam)
    loop = np.ones_like(lam)
    weight = np.ones_like(lam)
    for n in sizes * cells:
        for k in range(1, n - 1):
            tree = tree * D(k)
        if n == 1:
            loop, weight = loop * D(1), weight * c
        else:
            loop, weight = loop * D(1) * D(n - 1), weight * c ** 2 / (n - 1)
    return tree * (loop - weight)


def permuted(arrangement: Arrangement, rng: np.random.Generator) -> Arrangement:
    """The same platoons in a random order around the ring."""
    pls = list(arrangement.platoons)
    order = rng.permutation(len(pls))
    return Arrangement(tuple(pls[i] for i in order))


@dataclass(frozen=True)
class OrderCheck:
    """Spectra of random reorderings of one arrangement.

    Attributes
    ----------
    model_label : str
    arrangement : str
        Label of the reference order.
    permutations : int
    max_spectrum_difference : float
        Largest ``|lambda_perm - lambda_ref|`` over matched eigenvalues and permutations, 1/s.
    growth_rates : tuple of float
        ``max Re lambda`` of the reference and of each permutation.
    """

    model_label: str
    arrangement: str
    permutations: int
    max_spectrum_difference: float
    growth_rates: tuple[float, ...]

    @property
    def growth_rate_range(self) -> float:
        """Spread (max - min) of ``growth_rates``, 1/s."""
        return float(max(self.growth_rates) - min(self.growth_rates))


def _match(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance after optimally pairing two equal-size spectra."""
    from scipy.optimize import linear_sum_assignment

    cost = np.abs(a[:, None] - b[None, :])
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].max())


def order_check(model: PlatoonModel, arrangement: Arrangement, h: float, a: float,
                permutations: int = 5, seed: int = 0) -> OrderCheck:
    """Compare the spectrum of ``arrangement`` with those of random reorderings of its platoons.

    Examples
    --------
    >>> from stability import parse_arrangement
    >>> chk = order_check(PlatoonModel("none"), parse_arrangement("6,6,1,1,1,3,1"), 22.0, 0.6)
    >>> chk.max_spectrum_difference < 1e-8
    True
    """
    rng = np.random.default_rng(seed)
    ref = ring_eigenvalues(model, arrangement, h, a)
    diffs, rates = [], [float(ref[0].real)]
    for _ in range(permutations):
        ev = ring_eigenvalues(model, permuted(arrangement, rng), h, a)
        diffs.append(_match(ref, ev))
        rates.append(float(ev[0].real))
    return OrderCheck(model.label, arrangement.label, permutations, float(max(diffs)), tuple(rates))
