"""Neutral stability: every interval of the sensitivity ``a`` in ``(0, a_max]`` where a ring is stable.

The method is D-subdivision (the D-partition of Neimark) over each Fourier mode, with nothing
assumed about monotonicity, and an independent certificate of every answer:

1. **Crossings.** A root crosses the imaginary axis at ``lambda = i omega`` for a real ``a``
   exactly when one of the roots ``a_j(omega)`` of ``det P(i omega; a) = 0`` is real: a
   polynomial of degree ``n`` in ``a`` when the base law's partials are affine in ``a`` (OVM,
   FVDM), of degree ``n d`` in ``sigma = a^(1/k)`` when they are polynomials of degree ``d`` in
   ``sigma`` (the IDM: ``k = d = 2``; :attr:`~stability.base.CarFollowingModel.sensitivity_form`),
   where the scan runs in ``sigma``. In the common-point case ``det P = prod_j F_j`` with one
   factor per eigenvalue ``kappa_j`` of the coupling matrix ``K(i omega, theta)`` (which depends
   on neither ``h`` nor ``a``, so it is computed once per mode for every headway).
2. **Where crossings can be.** Every crossing with ``a <= a_max`` has ``|omega| <= R``, the
   radius beyond which ``P`` is diagonally dominant on ``Re lambda >= 0`` (every delay factor
   has modulus ``<= 1`` there). Towards ``omega = 0`` the branch factors are polynomials in
   ``lambda`` up to delay factors that vary on the scale ``1/tau``: below a thousandth of the
   smallest nonzero zero of the factors (of their ``a``-free and ``a``-proportional parts) and
   of ``1/tau``, every factor's phase is constant to about ``1e-3`` rad, so no branch can turn
   real there. That frequency is set by the problem itself (``V'``, the mode angle, the
   delays), never by ``a_max``: the set of crossings found does not depend on ``a_max``.
3. **Resolution.** Between those ends the frequencies are a geometric grid (4 %) merged with a
   uniform one fine for the delays (``0.05/tau``). A zero of a factor close to the imaginary
   axis (a resonance of a long wave, whose distance to the axis scales like ``theta^2 V'``)
   turns that factor's phase by nearly ``pi`` within twice its distance; wherever the phases
   of the products of the factors' ends turn by more than ``pi/8`` between grid points, the
   interval is subdivided until they do not. The sign of ``Im a_j`` is then followed branch by
   branch (eigenvalues continued along the grid), so two branches turning real between the
   same points are both seen; repeated branches (identical platoons in a cell) cross together
   and count with their multiplicity. Each sign change is refined by a 2-D Newton iteration on
   ``det P(i omega; a) = 0`` in ``(omega, a)``, and its direction ``sign Re(d lambda / d a)`` is
   taken from the same derivatives.
4. **Anchor.** The number of roots in the closed right half-plane at ``a = a_max`` is counted by
   the argument principle along the boundary of the half-disk of radius ``R``.
5. **Intervals.** Walking down from ``a_max`` through the crossings, each crossing changes the
   count by its direction; the ring is stable where the count is zero in every mode.
6. **Certificate.** The count the walk predicts is checked by independent argument-principle
   counts, per mode, just inside and just outside every reported end (and near the bottom of an
   interval that starts at 0, or across the segments when nothing is stable). On disagreement
   the headway is solved again on finer grids; what still disagrees is returned with
   ``certified=False``, never as if it were right.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ._kernels import branch_scan, match_branches, phase_steps
from .chain import common_scale as _common_scale
from .delays import DelayMethod
from .intervals import StableIntervals
from .linear import LinearRing
from .roots import matrix_polynomial_roots

__all__ = ["Crossing", "StableSet", "NeutralSolver"]


@dataclass(frozen=True)
class Crossing:
    """A root on the imaginary axis: mode ``theta``, frequency ``omega`` (rad/s), sensitivity ``a``.

    ``direction`` is ``+1`` when the root moves into the right half-plane as ``a`` increases.
    """

    a: float
    theta: float
    omega: float
    direction: int


@dataclass(frozen=True)
class StableSet:
    """The stable intervals of ``a`` at one headway.

    Attributes
    ----------
    h : float
        Equilibrium headway, m.
    intervals : StableIntervals
        Maximal stable intervals within ``(0, a_max]``; ``None`` as upper end means stable up to
        ``a_max``. (A plain list of ``(lo, hi)`` pairs is accepted and converted, with the
        range's top unknown.)
    crossings : list of Crossing
        Every crossing in ``(0, a_max]``, ascending in ``a``.
    unstable_at_a_max : int
        Roots in the right half-plane at ``a_max`` over every mode of the ring (modes
        ``theta`` and ``-theta`` both counted; a conjugate pair counts twice).
    certified : bool
        Whether independent root counts (argument principle) at points just inside and just
        outside every end, and inside every interval, equal those the crossings predict.
    """

    h: float
    intervals: StableIntervals
    crossings: list[Crossing] = field(default_factory=list)
    unstable_at_a_max: int = 0
    certified: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.intervals, StableIntervals):
            object.__setattr__(self, "intervals", StableIntervals(self.intervals))

    def count_at(self, a: float) -> int:
        """Unstable roots at sensitivity ``a`` implied by the anchor count and the crossings."""
        return self.unstable_at_a_max - sum(c.direction for c in self.crossings if c.a > a)

    @property
    def critical_a(self) -> float | None:
        """Lower end of the stable interval that reaches ``a_max`` (``None`` if there is none):
        :attr:`StableIntervals.critical_a <stability.intervals.StableIntervals.critical_a>`."""
        return self.intervals.critical_a


def _newton_update(g: np.ndarray, gw: np.ndarray, ga: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Newton step ``(d omega, d sigma)`` for the complex equation ``g(omega, sigma) = 0`` in two
    real unknowns, from ``g`` and its partial derivatives."""
    with np.errstate(all="ignore"):
        det = gw.real * ga.imag - ga.real * gw.imag
        return (-g.real * ga.imag + ga.real * g.imag) / det, (-gw.real * g.imag + gw.imag * g.real) / det


#: Segments a chain ring's phase may be subdivided into at once: beyond, the segment is left
#: unresolved (and the answer uncertified) rather than exhausting memory.
_SUBDIVISION_BUDGET = 20_000


def _wrap(x: np.ndarray) -> np.ndarray:
    """Phase differences to ``[-pi, pi]``."""
    return x - 2 * np.pi * np.rint(x / (2 * np.pi))


class NeutralSolver:
    """Stable intervals of ``a`` for a linearized ring over a set of modes.

    Parameters
    ----------
    ring : LinearRing
    modes : array_like of float
        Mode angles in ``[0, pi]`` (one of each conjugate pair), e.g. :func:`stability.roots.ring_modes`.
    a_max : float
        Upper end of the sensitivity range, 1/s.
    method : DelayMethod or str
        Delay treatment, ``"exact"`` (default), ``"pade:K"`` or ``"taylor"``.
    omega_step : float, optional
        Uniform part of the frequency grid of the crossing search (default: ``R/200`` and at
        most ``0.05 / tau_max``).
    certify : bool
        Check every stable set by independent root counts (default). Without it, every
        result has ``certified=False``: nothing vouches for it.

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement, LinearRing
    >>> from stability.roots import ring_modes
    >>> solver = NeutralSolver(LinearRing(PlatoonModel("ovm"), Arrangement.uniform(1)),
    ...                        ring_modes(120), a_max=5.0)
    >>> s = solver.solve([22.0])[0]
    >>> round(s.critical_a, 6)     # 2 V'(22) cos^2(pi/120): the longest wave of 120 cars
    2.09296
    """

    def __init__(self, ring: LinearRing, modes: ArrayLike, a_max: float,
                 method: DelayMethod | str = "exact", omega_step: float | None = None,
                 certify: bool = True) -> None:
        if not (np.isfinite(a_max) and a_max > 0):
            raise ValueError(f"a_max must be > 0, got {a_max}")
        self.ring = ring
        self.modes = np.asarray(modes, dtype=float)
        if np.any((self.modes < 0) | (self.modes > np.pi + 1e-12)):
            raise ValueError("modes must lie in [0, pi] (one of each conjugate pair)")
        self.a_max = float(a_max)
        self.method = DelayMethod.parse(method)
        base = ring.model.base
        form = ring.sensitivity_form
        if form is None:
            raise NotImplementedError(
                f"{base.name}: the partial derivatives at the steady state are not polynomials in a "
                f"or sqrt(a) (or the steady state depends on a); the neutral-stability solver needs one")
        self._k, self._degree = form
        #: long cells with a chain of platoons: O(n) determinants, crossings as their zeros in
        #: the (omega, sigma) plane (:meth:`_scan_chain`) instead of per-frequency eigenvalues
        self._chain = ring.prefers_chain
        self._fast = ring.common_point and not self._chain
        if self._degree > 1 and not (self._fast or self._chain):
            raise NotImplementedError(f"{base.name}: a law non-affine in a is supported with delays on "
                                      f"whole headways only (delay target 'headway')")
        #: the scan variable sigma = a^(1/k) and its upper end
        self._s_max = self.a_max ** (1.0 / self._k)
        self.omega_step = omega_step
        self._kappa_memo: dict[tuple[object, ...], np.ndarray] = {}
        self.certify = bool(certify)
        self._real_mode = np.isclose(self.modes, 0.0) | np.isclose(self.modes, np.pi)
        self._tau = ring.max_delay

    # -- bounds and grids ---------------------------------------------------------------------
    def _radius(self, C: np.ndarray) -> float:
        """Radius beyond which ``P(lambda)`` is nonsingular for every ``a <= a_max``.

        Row ``i`` of ``lambda^2 I - P`` is bounded by ``sum_e |c_e| |lambda|^{s_e} |E_e|`` (times
        ``|E(tau_r)|``). On ``Re lambda >= 0`` the exact and Pade factors have ``|E| <= 1``, so
        this bounds every unstable root and every crossing; the first-order Taylor factor obeys
        ``|E| <= 1 + |lambda| tau`` everywhere. ``P`` is nonsingular where ``|lambda|^2`` exceeds
        every row's bound (strict diagonal dominance).
        """
        r = self.ring
        taylor = self.method.kind == "taylor"
        powers = self._s_max ** np.arange(C.shape[-1])
        f = (np.abs(C) @ powers).max(axis=0)  # bounds of |f| per point over sigma <= sigma_max
        # the couplings weighted by those bounds: |weight| * bound (f >= 0, so this is exact)
        cp = r.couplings(partials=f)
        mag = np.abs(cp.coefficient)
        if not taylor:  # every row's bound is B0 + B1 |lambda|: the positive root of |l|^2 - B1 |l| - B0
            B0 = np.bincount(cp.row, weights=np.where(cp.order == 0, mag, 0.0), minlength=r.n)
            B1 = np.bincount(cp.row, weights=np.where(cp.order == 1, mag, 0.0), minlength=r.n)
            worst = float(np.max(0.5 * (B1 + np.sqrt(B1**2 + 4 * B0)), initial=0.0))
            return 1.05 * worst + 0.05
        P = np.polynomial.polynomial
        worst = 0.0
        for i in range(r.n):
            rhs: np.ndarray = np.zeros(1)
            for e in np.flatnonzero(cp.row == i):
                term = mag[e] * (np.array([0.0, 1.0]) if cp.order[e] else np.ones(1))
                if taylor and cp.lag[e]:
                    term = P.polymul(term, [1.0, cp.lag[e]])
                rhs = P.polyadd(rhs, term)
            if taylor and r.reaction_delays[i]:
                rhs = P.polymul(rhs, [1.0, r.reaction_delays[i]])
            gap = P.polysub([0.0, 0.0, 1.0], rhs)  # |lambda|^2 - bound
            gap = np.trim_zeros(gap, "b")
            if gap.size < 3 or gap[-1] <= 0 or gap.size > 3 and gap[-1] <= 0:
                raise ValueError("with the first-order Taylor treatment the characteristic roots escape "
                                 "to infinity for a <= a_max; use --delay-method exact or pade:K")
            roots = P.polyroots(gap)
            real = roots[np.abs(roots.imag) < 1e-9 * (1 + np.abs(roots))].real
            worst = max(worst, real.max(initial=0.0))
        return 1.05 * worst + 0.05

    def _coefficients(self, h: np.ndarray) -> np.ndarray:
        """Partials as polynomials in ``sigma = a^(1/k)``: coefficients, shape ``(H, points, 3, d + 1)``.

        Interpolated exactly from ``sigma = 1, ..., d + 1`` (at ``a = 0`` many laws have no
        restoring force, and no well-defined steady state)."""
        nodes = np.arange(1.0, self._degree + 2)
        if self._fast:
            base = self.ring.model.base
            vals = np.stack([np.stack(base.partials(h, s ** self._k), axis=-1)[:, None, :] for s in nodes])
        else:
            vals = np.stack([np.array([self.ring.partial_values(x, s ** self._k) for x in h]) for s in nodes])
        coef: np.ndarray = np.linalg.solve(np.vander(nodes, increasing=True), vals.reshape(nodes.size, -1))
        coef = np.moveaxis(coef.reshape(vals.shape), 0, -1)
        # the interpolation leaves rounding (~1e-16) where a coefficient is exactly 0, e.g. the
        # a-free part of the OVM's partials; left in, it makes spurious crossings at a ~ 1e-16
        scale = np.abs(coef).max(axis=-1, keepdims=True)
        return np.where(np.abs(coef) > 1e-12 * scale, coef, 0.0)

    def _at(self, C: np.ndarray, s: ArrayLike) -> np.ndarray:
        """Partials at ``sigma = s``: a scalar, or one value per row of ``C`` (candidates)."""
        s = np.asarray(s, dtype=float)
        powers = s[..., None] ** np.arange(C.shape[-1])
        return C @ powers if s.ndim == 0 else np.einsum("npjm,nm->npj", C, powers)

    # -- per-mode factors ------------------------------------------------------------------------
    def _kappa(self, theta: float | np.ndarray, lam: np.ndarray) -> np.ndarray:
        """Eigenvalues of ``K(lam, theta)``, shape ``lam.shape + (n,)``. Without communication
        lags ``K`` does not depend on ``lam``: one eigendecomposition per mode serves every
        point. Those along a counting path are kept, since every certification pass walks the
        same path of each mode again."""
        lam = np.asarray(lam)
        if len(self.ring.lags) == 1:
            th = np.broadcast_to(np.asarray(theta, dtype=float), lam.shape)
            out = np.empty(lam.shape + (self.ring.n,), dtype=complex)
            for t in np.unique(th):
                key: tuple[object, ...] = ("constant", float(t))
                if key not in self._kappa_memo:
                    self._kappa_memo[key] = np.linalg.eigvals(self.ring.coupling_matrix(0.0, float(t), self.method))
                out[th == t] = self._kappa_memo[key]
            return out
        if np.ndim(theta) or lam.size < 64:
            return np.linalg.eigvals(self.ring.coupling_matrix(lam, theta, self.method))
        key = (float(theta), lam.tobytes())
        if key not in self._kappa_memo:
            if len(self._kappa_memo) > 256:
                self._kappa_memo.clear()
            self._kappa_memo[key] = np.linalg.eigvals(self.ring.coupling_matrix(lam, theta, self.method))
        return self._kappa_memo[key]

    def _factors(self, lam: np.ndarray, kappa: np.ndarray, c0: np.ndarray,
                 c1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fast path: ``F_j = num_j - a den_j`` at points ``lam`` (``c0``, ``c1`` given per
        point), shape ``(points, n)``; the grid-wide version is the compiled kernel."""
        Dr = self.method.factor(lam, self.ring.reaction_delay)[:, None]
        L, k = lam[:, None], kappa
        c0, c1 = c0[:, 0, None, :], c1[:, 0, None, :]
        num = L**2 - Dr * (c0[..., 2] * L + (c0[..., 0] + c0[..., 1] * L) * k)
        den = Dr * (c1[..., 2] * L + (c1[..., 0] + c1[..., 1] * L) * k)
        return num, den

    def _branches_generic(self, theta: float, lam: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Generic path: ``P = P0 + a P1`` per row of ``C``; branch values ``a_j = eig(-P1^{-1} P0)``."""
        r = self.ring
        P0 = np.array([r.mode_matrix(lam, theta, 0.0, 0.0, self.method, partials=c[..., 0]) for c in C])
        Pa = np.array([r.mode_matrix(lam, theta, 0.0, 0.0, self.method, partials=c[..., 0] + c[..., 1])
                       for c in C])
        return P0, Pa - P0

    def _branches_polynomial(self, lam: np.ndarray, Dr: np.ndarray, kappa: np.ndarray,
                             C: np.ndarray) -> np.ndarray:
        """Fast path, partials of degree ``d > 1`` in ``sigma``: the ``n d`` roots ``sigma_j`` of
        the factors ``lam^2 - D_r [f_v lam + (f_h + f_dv lam) kappa_j]``, shape ``(H, G, n d)``."""
        L, k, D = lam[None, :, None], kappa[None, :, :], Dr[None, :, None]
        q = [-D * (C[:, 0, None, None, 2, m] * L + (C[:, 0, None, None, 0, m] + C[:, 0, None, None, 1, m] * L) * k)
             for m in range(self._degree + 1)]
        q[0] = q[0] + L**2
        if self._degree == 2:
            with np.errstate(all="ignore"):
                disc = np.sqrt(q[1] ** 2 - 4 * q[2] * q[0])
                # the two roots without cancellation: q1 + s disc chosen with |.| largest
                big = np.where(np.abs(q[1] + disc) >= np.abs(q[1] - disc), q[1] + disc, q[1] - disc)
                roots = np.concatenate((-big / (2 * q[2]), -2 * q[0] / big), axis=-1)
            return roots
        comp = np.zeros(q[0].shape + (self._degree, self._degree), dtype=complex)
        comp[..., 1:, :-1] = np.eye(self._degree - 1)
        with np.errstate(all="ignore"):
            comp[..., :, -1] = -np.stack(q[:-1], axis=-1) / q[-1][..., None]
        # a vanishing leading coefficient (an exactly zero part of the partials) sends roots to
        # infinity: no parameter value there
        bad = ~np.isfinite(comp).all(axis=(-2, -1))
        comp[bad] = 0.0
        roots = np.linalg.eigvals(comp)
        roots[bad] = np.nan
        return roots.reshape(q[0].shape[:2] + (-1,))

    # -- main ------------------------------------------------------------------------------------
    def solve(self, h_values: ArrayLike,
              progress: Callable[[int, int], object] | None = None) -> list[StableSet]:
        """Stable sets at each headway in ``h_values``, each certified by root counts.

        Parameters
        ----------
        h_values : array_like of float
        progress : callable, optional
            Called as ``progress(done, total)`` after each mode of the first pass.
        """
        h_all = np.atleast_1d(np.asarray(h_values, dtype=float))
        if not np.all(np.isfinite(h_all)):
            raise ValueError(f"headways must be finite numbers, got {h_all[~np.isfinite(h_all)][0]}")
        C = self._coefficients(h_all)
        if not np.all(np.isfinite(C)):
            bad = h_all[~np.isfinite(C).reshape(h_all.size, -1).all(axis=1)]
            raise ValueError(f"no steady state of {self.ring.model.base.name} at h={bad[0]:g} m "
                             f"(expected a headway in {self.ring.model.base.default_headway_range})")
        # headways with the same linearization (e.g. h and h_s + h_f - h under the cosine OVF)
        # share one computation
        key = np.round(C.reshape(h_all.size, -1), 12)
        _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
        h, C = h_all[first], C[first]
        sets = self._solve_certified(h, C, fine=0, progress=progress)
        retry = [i for i, s in enumerate(sets) if not s.certified] if self.certify else []
        for level in (1, 2):  # finer frequency grids for what could not be certified
            if not retry:
                break
            again = self._solve_certified(h[retry], C[retry], fine=level)
            for i, s in zip(retry, again):
                sets[i] = s
            retry = [i for i in retry if not sets[i].certified]
        return [dataclasses.replace(sets[i], h=float(x)) for x, i in zip(h_all, np.ravel(inverse))]

    def unstable_roots(self, h: float, a: float) -> int | None:
        """Roots with ``Re lambda > 0`` over every mode at one headway ``h`` and sensitivity ``a``
        (translation root excluded; modes ``theta`` and ``-theta`` both counted), by the argument
        principle; ``None`` where a count did not resolve. Cheaper than :meth:`solve` when only
        the verdict at one point is wanted.

        Examples
        --------
        >>> from stability import PlatoonModel, Arrangement, LinearRing
        >>> from stability.roots import ring_modes
        >>> s = NeutralSolver(LinearRing(PlatoonModel("ovm"), Arrangement.uniform(1)), ring_modes(20), 5.0)
        >>> s.unstable_roots(22.0, 1.0), s.unstable_roots(22.0, 3.0)     # 2 V'(22) = 2.09
        (10, 0)
        """
        if not (0 < a <= self.a_max):
            raise ValueError(f"sensitivity a={a:g} outside (0, a_max={self.a_max:g}]")
        C = self._coefficients(np.array([float(h)]))
        R = self._radius(C)
        s = np.array([float(a) ** (1.0 / self._k)])
        total = 0
        for mi, theta in enumerate(self.modes):
            cnt = int(self._mode_count(theta, bool(self._real_mode[mi]), R, self._low_frequency(theta, C), C, s)[0])
            if cnt < 0:
                return None
            total += self._weight(mi) * cnt
        return total

    def _solve_certified(self, h: np.ndarray, C: np.ndarray, fine: int,
                         progress: Callable[[int, int], object] | None = None) -> list[StableSet]:
        """One pass: crossings and anchor counts, intervals, then the counts that certify them."""
        R = self._radius(C)
        H = h.size
        crossings: list[list[Crossing]] = [[] for _ in range(H)]
        anchor = np.zeros(H, dtype=int)
        resolved = np.ones(H, dtype=bool)
        s_top = np.full(H, self._s_max)
        pending: list[tuple[np.ndarray, ...]] = []
        for mi, theta in enumerate(self.modes):
            real = bool(self._real_mode[mi])
            w_lo = self._low_frequency(theta, C)
            scan = self._scan_chain if self._chain else self._scan
            pending.append(scan(mi, theta, real, R, w_lo, C, fine))
            cnt = self._mode_count(theta, real, R, w_lo, C, s_top)
            resolved &= cnt >= 0
            anchor += self._weight(mi) * np.maximum(cnt, 0)
            if progress is not None:
                progress(mi + 1, len(self.modes))
        for hi, mi, om, s_, d in self._refine(C, *map(np.concatenate, zip(*pending))):
            # a complex mode's crossing has its twin in mode -theta; a real mode's, at -omega
            crossings[hi].append(Crossing(s_ ** self._k, float(self.modes[mi]), om, 2 * d))
        sets = [self._intervals(h[i], crossings[i], int(anchor[i])) for i in range(H)]
        if not self.certify:
            return [dataclasses.replace(st, certified=False) for st in sets]
        return self._certify(sets, h, C, R, resolved)

    def _weight(self, mi: int) -> int:
        """How many roots a count of mode ``mi`` stands for per root counted: a complex mode
        ``theta`` has the twin ``-theta`` with the conjugate roots (a real mode's count covers
        both halves of the plane already)."""
        return 1 if self._real_mode[mi] else 2

    def _certify(self, sets: list[StableSet], h: np.ndarray, C: np.ndarray, R: float,
                 resolved: np.ndarray) -> list[StableSet]:
        """Count roots (argument principle, every mode) at points just inside and just outside
        every reported end (relative ``1e-6``; near the bottom of an interval that starts at 0),
        and at the middles of the segments when nothing is stable; a count that differs from
        the one the crossings predict leaves the headway uncertified."""
        eps = 1e-6
        rows, sig, expect = [], [], []
        for i, st in enumerate(sets):
            pts = []
            for lo, hi in st.intervals:
                if lo == 0:  # no end to check below: near the bottom, and in between
                    top = self.a_max if hi is None else hi
                    pts += [1e-3 * top, 0.5 * top]
                if lo > 0:
                    pts += [lo * (1 + eps), lo * (1 - eps)]
                if hi is not None:
                    pts += [hi * (1 - eps), hi * (1 + eps)]
            if not st.intervals and st.crossings:  # nothing stable: check segments' middles, from
                # the lowest (where every missed crossing would show) to the top
                edges = [0.0] + [c.a for c in st.crossings] + [self.a_max]
                mids = [0.5 * (x + y) for x, y in zip(edges[:-1], edges[1:]) if y > x]
                pts += [mids[k] for k in np.unique(np.linspace(0, len(mids) - 1, 6).round().astype(int))]
            for a_ in pts:
                if 0 < a_ <= self.a_max:
                    rows.append(i)
                    sig.append(a_ ** (1.0 / self._k))
                    expect.append(st.count_at(a_))
        ok = resolved.copy()
        if rows:
            rows_, sig_ = np.array(rows), np.array(sig)
            total = np.zeros(rows_.size, dtype=int)
            good = np.ones(rows_.size, dtype=bool)
            for mi, theta in enumerate(self.modes):
                w_lo = self._low_frequency(theta, C)
                cnt = self._mode_count(theta, bool(self._real_mode[mi]), R, w_lo, C[rows_], sig_)
                good &= cnt >= 0
                total += self._weight(mi) * np.maximum(cnt, 0)
            bad = rows_[~good | (total != np.array(expect))]
            ok[bad] = False
        return [dataclasses.replace(st, certified=bool(ok[i])) for i, st in enumerate(sets)]

    def _low_frequency(self, theta: float, C: np.ndarray) -> float:
        """Lowest frequency the crossing search must resolve for mode ``theta``.

        Near ``lambda = 0`` the branch factors are polynomials in ``lambda`` (delay factors vary
        on the scale ``1 / tau`` only); below a thousandth of the smallest nonzero magnitude of
        their zeros, and of ``1 / tau``, every factor's phase is constant to about ``1e-3`` rad,
        so no branch can become real there. The scale comes from the problem (``V'``, the mode
        angle, the delays), never from ``a_max``.
        """
        scales = []
        if self._tau > 0:
            scales.append(1.0 / self._tau)
        if self._fast:
            kappa = self._kappa(theta, np.zeros(1))[0]
            for m in range(self._degree + 1):
                cm = C[:, 0, :, m]  # (H, 3): f_h, f_dv, f_v coefficients of sigma^m
                # q_m(lambda) = [m == 0] lambda^2 - (c_v lambda + (c_h + c_dv lambda) kappa_j)
                a2 = np.full((cm.shape[0], kappa.size), 1.0 if m == 0 else 0.0, dtype=complex)
                a1 = -(cm[:, None, 2] + cm[:, None, 1] * kappa[None, :])
                a0 = -cm[:, None, 0] * kappa[None, :]
                with np.errstate(all="ignore"):
                    lin = -a0 / a1
                    disc = np.sqrt(a1 ** 2 - 4 * a2 * a0)
                    quad = np.concatenate(((-a1 + disc) / (2 * a2), (-a1 - disc) / (2 * a2)), axis=-1)
                for z in (np.where(a2 == 0, lin, np.nan), np.where(a2 != 0, quad[..., :kappa.size], np.nan),
                          np.where(a2 != 0, quad[..., kappa.size:], np.nan)):
                    mag = np.abs(z[np.isfinite(z)])
                    scales.extend(mag[mag > 1e-12 * (1 + mag.max(initial=0.0))].tolist())
        if not scales:
            scales.append(1e-6)
        return 1e-3 * min(scales)

    def _omega_grid(self, R: float, real: bool, w_lo: float, fine: int = 0) -> np.ndarray:
        """Frequencies in ``[w_lo, R]`` (and their negatives for a complex mode).

        Geometric (4 % spacing, finer on retries) from ``w_lo`` (:meth:`_low_frequency`) to the
        bound ``R`` of every crossing frequency, merged with a uniform grid fine enough for the
        delay factors; ``omega = 0`` (the translation root) is never a grid point. Where the
        factors still turn fast between points the scan subdivides (:meth:`_scan`).
        """
        ratio = 1.04 ** (0.25 ** fine)
        w_lo = min(w_lo, 1e-3 * R) * 1e-3 ** fine
        geo = np.geomspace(w_lo, R, int(np.ceil(np.log(R / w_lo) / np.log(ratio))) + 1)
        step = self.omega_step or min(R / 200, 0.05 / self._tau if self._tau > 0 else np.inf)
        count = min(int(np.ceil(R / step)), 20000 * 4 ** fine)
        pos = np.union1d(geo, np.arange(1, count + 1) * (R / count))
        return pos if real else np.concatenate((-pos[::-1], pos))

    def _evaluate(self, theta: float, omega: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signs of every branch's ``Im a_j`` per grid point, and how fast the branches turn.

        Returns ``(signs, jump, data)``: ``signs`` of shape ``(H, G, n)`` changes where branch
        ``j`` becomes real (branches are continued along the grid, so a change is seen even
        when two branches cross the real axis between the same points); ``jump`` of shape
        ``(G - 1,)`` is the largest turn, over the rows, of the phases of two symmetric
        functions of the branches (products of the factors' ends) between neighbouring points:
        fast turning marks near-axis zeros or poles; ``data`` is what :meth:`_candidates` needs.
        """
        lam = 1j * omega
        if self._fast:
            kappa = self._kappa(theta, lam)
            if len(self.ring.lags) > 1:  # K varies with lambda: continue its eigenvalues
                kappa = match_branches(kappa[None])[0]
            Dr = self.method.factor(lam, self.ring.reaction_delay)
            if self._degree == 1:
                signs, jump = branch_scan(lam, Dr, kappa, C[:, 0, :, 0], C[:, 0, :, 1])
                return signs, jump, kappa
            ab = self._branches_polynomial(lam, Dr, kappa, C)
        else:
            P0, P1 = self._branches_generic(theta, lam, C)
            try:
                with np.errstate(divide="ignore", invalid="ignore"):
                    ab = np.linalg.eigvals(-np.linalg.solve(P1, P0))
            except np.linalg.LinAlgError:  # rows free of a (vehicles held while others scan):
                from scipy.linalg import eigvals  # the pencil's infinite eigenvalues are no branch

                with np.errstate(divide="ignore", invalid="ignore"):
                    ab = np.array([eigvals(-P0[i, g], P1[i, g]) for i in range(P0.shape[0])
                                   for g in range(P0.shape[1])]).reshape(P0.shape[:3])
        ab = match_branches(np.where(np.isfinite(ab), ab, 1e300))
        # branches at sigma < 0 are no parameter values and would give spurious changes
        # (the IDM's mirrored root often crosses in the same interval)
        signs = np.where((np.abs(ab) < 1e299) & (ab.real > 0), np.sign(ab.imag), 1).astype(np.int8)
        with np.errstate(all="ignore"):
            fin = np.where(np.abs(ab) < 1e299, ab, 1.0)
            pa = np.angle(np.prod(fin / (np.abs(fin) + 1e-300), axis=-1))
            shifted = fin - self._s_max
            pb = np.angle(np.prod(shifted / (np.abs(shifted) + 1e-300), axis=-1))
        jump = np.maximum(np.abs(_wrap(np.diff(pa, axis=-1))), np.abs(_wrap(np.diff(pb, axis=-1)))).max(axis=0)
        return signs, jump, ab

    def _scan(self, mi: int, theta: float, real: bool, R: float, w_lo: float, C: np.ndarray,
              fine: int) -> tuple[np.ndarray, ...]:
        """Candidate crossings of mode ``theta``: sign changes of each branch's ``Im a_j`` on a
        grid refined wherever the factors' phases turn by more than ``pi / 8`` between points."""
        omega = self._omega_grid(R, real, w_lo, fine)
        limit = np.pi / 8 * 0.5 ** fine
        for _ in range(12):
            signs, jump, data = self._evaluate(theta, omega, C)
            lo, hi = omega[:-1], omega[1:]
            flag = (jump > limit) & (lo * hi > 0) & (hi - lo > 1e-12 * np.abs(hi))
            if not flag.any():
                break
            a, b = lo[flag], hi[flag]
            # geometric midpoints: the grid is geometric and the structure scale-free near 0
            t = np.array([0.25, 0.5, 0.75])
            new = np.sign(a)[:, None] * np.abs(a)[:, None] ** (1 - t) * np.abs(b)[:, None] ** t
            omega = np.union1d(omega, new.ravel())
        hi_, g, j = np.nonzero(signs[:, :-1] != signs[:, 1:])
        if self._fast and self._degree == 1:
            kappa = data
            num, den = self._factors(1j * omega[np.r_[g, g + 1]], kappa[np.r_[g, g + 1]],
                                     C[..., 0][np.r_[hi_, hi_]], C[..., 1][np.r_[hi_, hi_]])
            m = hi_.size
            idx = np.arange(m)
            left = (num[:m][idx, j], den[:m][idx, j])
            right = (num[m:][idx, j], den[m:][idx, j])
            branch = kappa[g, j]
        else:
            left = (data[hi_, g, j], np.ones(hi_.size, dtype=complex))
            right = (data[hi_, g + 1, j], np.ones(hi_.size, dtype=complex))
            branch = np.full(hi_.size, np.nan, dtype=complex)
        cands = self._candidates(omega, hi_, g, left, right, branch)
        return (cands[0], np.full(cands[0].size, mi), *cands[1:])

    def _mode_count(self, theta: float, real: bool, R: float, w_lo: float, C: np.ndarray,
                    s: np.ndarray) -> np.ndarray:
        """Roots of mode ``theta`` with ``Re lambda > 0`` per row, at ``sigma = s`` (per row);
        ``-1`` where the count did not resolve."""
        if self.method.kind == "taylor":
            return self._count_polynomial(theta, C, s)
        try:
            return self._count(theta, real, R, w_lo, self._at(C, s))
        except RuntimeError:
            if C.shape[0] == 1:
                return np.array([-1])
            # resolve row by row, so one hard row does not spoil the others
            return np.concatenate([self._mode_count(theta, real, R, w_lo, C[i:i + 1], s[i:i + 1])
                                   for i in range(C.shape[0])])

    def _candidates(self, omega: np.ndarray, hi: np.ndarray, g: np.ndarray, left: tuple[np.ndarray, np.ndarray],
                    right: tuple[np.ndarray, np.ndarray], branch: np.ndarray) -> tuple[np.ndarray, ...]:
        """Starting points for the refinement of each flagged interval ``[omega[g], omega[g+1]]``.

        ``left`` and ``right`` are ``(num, den)`` of the flagged branch at both ends (headway
        ``hi``; ``branch``: its ``kappa``, or ``nan`` off the fast path). Returns (headway
        index, omega0, sigma0, grid step, branch): ``num`` and ``den`` are
        interpolated linearly across the interval (both are smooth in ``omega``, unlike their
        ratio) and ``Im(num conj(den)) = 0``, a quadratic in the interpolation parameter, is
        solved exactly.
        """
        # the interval around omega = 0 only holds the trivial root lambda = 0 at a = 0
        off = omega[g] * omega[g + 1] > 0
        hi, g, branch = hi[off], g[off], branch[off]
        n0, d0, n1, d1 = left[0][off], left[1][off], right[0][off], right[1][off]
        # Im((n0 + t dn) conj(d0 + t dd)) = c0 + c1 t + c2 t^2
        dn, dd = n1 - n0, d1 - d0
        c0_ = (n0 * d0.conj()).imag
        c1_ = (dn * d0.conj() + n0 * dd.conj()).imag
        c2_ = (dn * dd.conj()).imag
        with np.errstate(all="ignore"):
            disc = np.sqrt(np.maximum(c1_**2 - 4 * c2_ * c0_, 0))
            roots = np.stack([(-c1_ + disc) / (2 * c2_), (-c1_ - disc) / (2 * c2_), -c0_ / c1_], -1)
        roots = np.where(np.isfinite(roots) & (roots >= -1e-9) & (roots <= 1 + 1e-9), roots, np.nan)
        use_lin = np.abs(c2_) < 1e-14 * (np.abs(c1_) + 1e-300)
        first = np.where(use_lin, roots[:, 2], np.where(np.isnan(roots[:, 0]), roots[:, 1], roots[:, 0]))
        t = np.clip(np.where(np.isnan(first), 0.5, first), 0, 1)
        om = omega[g] + t * (omega[g + 1] - omega[g])
        with np.errstate(all="ignore"):
            aa = ((n0 + t * dn) / (d0 + t * dd)).real
        keep = np.isfinite(aa) & (aa > 0) & (aa < 1.5 * self._s_max + 1)
        step = omega[g + 1] - omega[g]
        return hi[keep], om[keep], aa[keep], step[keep], branch[keep]

    def _det(self, theta: np.ndarray, lam: np.ndarray, s: np.ndarray, hi: np.ndarray, C: np.ndarray) -> np.ndarray:
        """``det P(lam; sigma)`` for candidates (arrays over candidates; ``theta`` too)."""
        pv = self._at(C[hi], s)
        if self._fast:
            K = self.ring.coupling_matrix(lam, theta, self.method)
            Dr = self.method.factor(lam, self.ring.reaction_delay)
            fh, fdv, fv = (pv[:, 0, k][:, None, None] for k in range(3))
            L = lam[:, None, None]
            P = L**2 * np.eye(self.ring.n) - Dr[:, None, None] * (fv * L * np.eye(self.ring.n) + (fh + fdv * L) * K)
            return np.linalg.det(P)  # type: ignore[no-any-return]  # numpy types det of an untyped array as Any
        theta = np.broadcast_to(theta, lam.shape)
        out = np.empty(lam.shape, dtype=complex)
        for k in range(lam.size):
            out[k] = np.linalg.det(self.ring.mode_matrix(lam[k:k + 1], theta[k], 0.0, 0.0, self.method,
                                                         partials=pv[k])[0])
        return out

    def _log_det(self, theta: np.ndarray, lam: np.ndarray, pv: np.ndarray) -> np.ndarray:
        """``log det P`` through the chain of platoons: one point per row of partials ``pv``."""
        th = np.broadcast_to(np.asarray(theta, dtype=float), lam.shape)
        keys, first, inv = np.unique(np.column_stack((th, pv.reshape(lam.size, -1))), axis=0,
                                     return_index=True, return_inverse=True)
        return self.ring.log_characteristic(lam, th[first], self.method, pv[first], np.ravel(inv))

    def _chain_factors(self, theta: float, lam: np.ndarray, sigma: np.ndarray, hi: np.ndarray,
                       C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``log det P`` at points ``lam`` with ``sigma`` for headway rows ``hi``, and the phases and
        Floquet moduli of its factors (:meth:`.ChainDeterminant.evaluate`); at ``theta = 0`` the
        translation root is deflated (``det P / lambda``)."""
        rows, inv = np.unique(hi, return_inverse=True)  # partials as polynomials in sigma, per headway
        return self.ring.chain_factors(lam, theta, self.method, C[rows], np.ravel(inv), sigma, deflate=theta == 0.0)

    def _chain_steps(self, ph: np.ndarray, mod: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Factor by factor, the change of ``arg det P`` between consecutive points along the
        middle axis of ``(R, P, factors)`` phases, and whether a factor turned by more than
        ``pi/4`` there (:meth:`.ChainDeterminant.steps`)."""
        chain = self.ring.chain
        assert chain is not None
        return chain.steps(ph, mod)

    def _edge_turns(self, theta: float, hi: np.ndarray, w0: np.ndarray, s0: np.ndarray, w1: np.ndarray,
                    s1: np.ndarray, C: np.ndarray, points: int = 9) -> tuple[np.ndarray, np.ndarray]:
        """Change of ``arg det P(i omega; sigma)`` along straight edges ``(w0, s0) -> (w1, s1)`` of
        the ``(omega, sigma)`` plane, factor by factor, subdivided until no factor turns by more
        than ``pi / 4`` in a step; returns the changes and whether each edge resolved."""
        total = np.zeros(hi.size)
        ok = np.ones(hi.size, dtype=bool)
        idx = np.arange(hi.size)
        t = np.linspace(0.0, 1.0, points)
        for _ in range(8):
            if idx.size == 0:
                return total, ok
            if idx.size > _SUBDIVISION_BUDGET:  # a phase turning everywhere: give up, uncertified
                break
            W = w0[:, None] + t * (w1 - w0)[:, None]
            S = s0[:, None] + t * (s1 - s0)[:, None]
            _, ph, mod = self._chain_factors(theta, 1j * W.ravel(), S.ravel(), np.repeat(hi, t.size), C)
            steps, bad = self._chain_steps(ph.reshape(W.shape + (-1,)), mod.reshape(W.shape + (2,)))
            np.add.at(total, idx, np.where(bad, 0.0, steps).sum(axis=-1))
            r, c = np.nonzero(bad)
            idx, hi = idx[r], hi[r]
            w0, s0, w1, s1 = W[r, c], S[r, c], W[r, c + 1], S[r, c + 1]
        ok[idx] = False
        return total, ok

    def _scan_chain(self, mi: int, theta: float, real: bool, R: float, w_lo: float, C: np.ndarray,
                    fine: int) -> tuple[np.ndarray, ...]:
        """Candidate crossings of mode ``theta`` as the zeros of ``g = det P(i omega; sigma)`` in the
        ``(omega, sigma)`` plane, for chain rings (O(n) determinants, no eigenvalues).

        ``g`` is a complex function of two real unknowns, so a zero inside a cell of a grid
        shows as a winding of its phase around the cell (the degree of the map). The phase is
        followed factor by factor (:meth:`.ChainDeterminant.steps`): every edge along
        which some factor turns by more than ``pi/4`` is subdivided until none does, so a coarse
        grid suffices (frequencies 15 % apart and ``0.5 / tau``; ``sigma`` geometric from
        ``1e-6 sigma_max`` and uniform). Each cell of nonzero winding starts a Newton iteration
        at its centre. Finer grids on retries.
        """
        ratio = 1.15 ** (0.5 ** fine)
        w0 = min(w_lo, 1e-3 * R) * 1e-3 ** fine
        geo = np.geomspace(w0, R, int(np.ceil(np.log(R / w0) / np.log(ratio))) + 1)
        count = int(np.ceil(R / min(R / 48, 0.5 / self._tau if self._tau > 0 else np.inf))) * 2 ** fine
        pos = np.union1d(geo, np.arange(1, count + 1) * (R / count))
        omega = pos if real else np.concatenate((-pos[::-1], pos))
        s_max = self._s_max
        sig = np.union1d(np.geomspace(1e-6 * s_max, s_max, 21 * 2 ** fine),
                         np.linspace(0, s_max, 16 * 2 ** fine + 1)[1:])
        G, S = omega.size, sig.size
        # the factors' phases of a block of frequencies at a time (about 64 MB)
        block = max(2, int(64e6 / (8 * S * (self.ring.chain.factor_count + 3))))  # type: ignore[union-attr]
        out: list[tuple[np.ndarray, ...]] = []
        for row in range(C.shape[0]):
            e_w, f_w = np.zeros((G - 1, S)), np.zeros((G - 1, S), dtype=bool)
            e_s, f_s = np.zeros((G, S - 1)), np.zeros((G, S - 1), dtype=bool)
            prev: tuple[np.ndarray, np.ndarray] | None = None
            for g0 in range(0, G, block):
                om = omega[g0:g0 + block]
                W, Sg = (x.ravel() for x in np.meshgrid(om, sig, indexing="ij"))
                _, ph, mod = self._chain_factors(theta, 1j * W, Sg, np.full(W.size, row), C)
                ph, mod = ph.reshape(om.size, S, -1), mod.reshape(om.size, S, 2)
                e_s[g0:g0 + om.size], f_s[g0:g0 + om.size] = self._chain_steps(ph, mod)
                if prev is not None:  # the frequency step between blocks
                    ph, mod = np.concatenate((prev[0], ph)), np.concatenate((prev[1], mod))
                ew, fw = self._chain_steps(ph.transpose(1, 0, 2), mod.transpose(1, 0, 2))
                start = g0 - (prev is not None)
                e_w[start:start + ew.shape[1]], f_w[start:start + ew.shape[1]] = ew.T, fw.T
                prev = (ph[-1:], mod[-1:])
            for e, f, di, dk in ((e_w, f_w, 1, 0), (e_s, f_s, 0, 1)):
                i, k = np.nonzero(f)
                for c in range(0, i.size, 2000):  # in chunks: the subdivision budget is per call
                    ic, kc = i[c:c + 2000], k[c:c + 2000]
                    e[ic, kc], _ = self._edge_turns(theta, np.full(ic.size, row), omega[ic], sig[kc],
                                                    omega[ic + di], sig[kc + dk], C)
            wind = np.rint((e_w[:, :-1] + e_s[1:, :] - e_w[:, 1:] - e_s[:-1, :]) / (2 * np.pi))
            wind[omega[:-1] * omega[1:] <= 0, :] = 0  # the trivial root lambda = 0 at a = 0
            i, k = np.nonzero(wind)
            cells = np.stack((omega[i], omega[i + 1], sig[k], sig[k + 1]), axis=-1)
            om0, s0 = self._isolate(theta, row, cells, C)
            out.append((np.full(om0.size, row), om0, s0, np.full(om0.size, (omega[i + 1] - omega[i]).max(initial=0))))
        r, om0, s0, step_w = (np.concatenate(x) for x in zip(*out))
        return (r.astype(int), np.full(r.size, mi), om0, s0, step_w, np.full(r.size, np.nan, dtype=complex))

    def _isolate(self, theta: float, row: int, cells: np.ndarray, C: np.ndarray,
                 levels: int = 10) -> tuple[np.ndarray, np.ndarray]:
        """Shrink cells ``(w0, w1, s0, s1)`` of nonzero winding by bisection in both directions,
        keeping every quarter whose own winding is nonzero (several zeros separate), for
        ``levels`` halvings; returns the centres (where :meth:`_refine` starts Newton)."""
        for _ in range(levels):
            if cells.shape[0] == 0:
                break
            w0, w1, s0, s1 = cells.T
            wm, sm = 0.5 * (w0 + w1), 0.5 * (s0 + s1)
            # the 12 half-edges of the four quarters: bottom, top, left, right, and the cross
            x = [(w0, s0, wm, s0), (wm, s0, w1, s0), (w0, s1, wm, s1), (wm, s1, w1, s1),
                 (w0, s0, w0, sm), (w0, sm, w0, s1), (w1, s0, w1, sm), (w1, sm, w1, s1),
                 (wm, s0, wm, sm), (wm, sm, wm, s1), (w0, sm, wm, sm), (wm, sm, w1, sm)]
            a0, b0, a1, b1 = (np.concatenate(z) for z in zip(*x))
            e, _ = self._edge_turns(theta, np.full(a0.size, row), a0, b0, a1, b1, C, points=3)
            e = e.reshape(12, -1)
            quarters = [  # counter-clockwise: bottom + right - top - left
                (e[0] + e[8] - e[10] - e[4], (w0, wm, s0, sm)),
                (e[1] + e[6] - e[11] - e[8], (wm, w1, s0, sm)),
                (e[10] + e[9] - e[2] - e[5], (w0, wm, sm, s1)),
                (e[11] + e[7] - e[3] - e[9], (wm, w1, sm, s1)),
            ]
            cells = np.concatenate([np.stack(box, axis=-1)[np.rint(wind / (2 * np.pi)) != 0]
                                    for wind, box in quarters])
        return 0.5 * (cells[:, 0] + cells[:, 1]), 0.5 * (cells[:, 2] + cells[:, 3])

    def _newton_terms(self, theta: np.ndarray, om: np.ndarray, aa: np.ndarray, hi: np.ndarray,
                      C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``g = det P(i omega; sigma)`` and its partial derivatives (central differences)."""
        dw = 1e-7 * (1 + np.abs(om))
        da = 1e-7 * (1 + np.abs(aa))
        w5 = np.concatenate((om, om + dw, om - dw, om, om))
        a5 = np.concatenate((aa, aa, aa, aa + da, aa - da))
        if self._chain:  # one common scale per candidate: the five values stay comparable
            ld = self._log_det(np.tile(theta, 5), 1j * w5, self._at(C[np.tile(hi, 5)], a5)).reshape(5, -1)
            g = np.exp(ld - _common_scale(ld))
        else:
            g = self._det(np.tile(theta, 5), 1j * w5, a5, np.tile(hi, 5), C).reshape(5, -1)
        return g[0], (g[1] - g[2]) / (2 * dw), (g[3] - g[4]) / (2 * da)

    def _newton_step(self, theta: np.ndarray, om: np.ndarray, aa: np.ndarray, hi: np.ndarray,
                     C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One Newton step in ``(omega, sigma)`` on the complex equation ``det P(i omega; sigma) = 0``."""
        return _newton_update(*self._newton_terms(theta, om, aa, hi, C))

    def _branch_terms(self, theta: np.ndarray, om: np.ndarray, aa: np.ndarray, hi: np.ndarray, C: np.ndarray,
                      kref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Branch ``j``'s own factor ``F_j = num_j - a den_j`` at ``(omega, a)`` and its partial
        derivatives, ``kappa_j`` being the eigenvalue of ``K(i omega)`` nearest to ``kref``
        (fast path, partials affine in ``a``). Following the branch keeps Newton's method on it
        where branches lie close together (``det P`` would let it jump to a neighbour's root).
        Returns ``(F, F_omega, F_a, kappa_j)``."""
        m = om.size
        dw = 1e-7 * (1 + np.abs(om))
        W = np.concatenate((om, om + dw, om - dw))
        lam = 1j * W
        K = self._kappa(np.tile(theta, 3), lam)
        kr = np.tile(kref, 3)
        kap = K[np.arange(3 * m), np.argmin(np.abs(K - kr[:, None]), axis=-1)]
        c0, c1 = np.tile(C[hi][:, 0, :, 0], (3, 1)), np.tile(C[hi][:, 0, :, 1], (3, 1))
        Dr = self.method.factor(lam, self.ring.reaction_delay)
        num = lam**2 - Dr * (c0[:, 2] * lam + (c0[:, 0] + c0[:, 1] * lam) * kap)
        den = Dr * (c1[:, 2] * lam + (c1[:, 0] + c1[:, 1] * lam) * kap)
        F = (num - np.tile(aa, 3) * den).reshape(3, m)
        return F[0], (F[1] - F[2]) / (2 * dw), -den[:m], kap[:m]

    def _refine(self, C: np.ndarray, hi: np.ndarray, mi: np.ndarray, om0: np.ndarray, aa0: np.ndarray,
                grid_step: np.ndarray, branch: np.ndarray) -> list[tuple[int, int, float, float, int]]:
        """Newton in ``(omega, sigma)`` for candidates of every mode: on the candidate's own
        branch factor on the fast affine path, else on ``det P(i omega; sigma) = 0``.

        Returns (h index, mode index, omega, sigma, direction) of each crossing.
        """
        if hi.size == 0:
            return []
        theta, real = self.modes[mi], self._real_mode[mi]
        om, aa = om0.copy(), aa0.copy()
        kref = branch.copy()
        per_branch = self._fast and self._degree == 1

        def terms(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            if per_branch:
                F, Fw, Fa, kref[idx] = self._branch_terms(theta[idx], om[idx], aa[idx], hi[idx], C, kref[idx])
                return F, Fw, Fa
            return self._newton_terms(theta[idx], om[idx], aa[idx], hi[idx], C)

        ok = np.ones(hi.size, dtype=bool)
        active = np.ones(hi.size, dtype=bool)
        for _ in range(20):
            idx = np.flatnonzero(active)
            if idx.size == 0:
                break
            step_w, step_a = _newton_update(*terms(idx))
            bad = ~(np.isfinite(step_w) & np.isfinite(step_a))
            ok[idx[bad]] = False
            active[idx[bad]] = False
            good = idx[~bad]
            om[good] += step_w[~bad]
            aa[good] += step_a[~bad]
            done = np.abs(step_w[~bad]) + np.abs(step_a[~bad]) < 1e-13 * (1 + np.abs(om[good]) + np.abs(aa[good]))
            active[good[done]] = False
        ok &= ~active  # converged
        # stayed in its bracket, in range, and off the trivial root lambda = 0 at a = 0
        ok &= (np.abs(om - om0) < 4 * grid_step) & (aa > 0) & (aa <= self._s_max)
        ok &= ~real | (om > 1e-9)
        if not ok.any():
            return []
        hi, mi, om, aa, kref = hi[ok], mi[ok], om[ok], aa[ok], kref[ok]
        theta = self.modes[mi]
        if per_branch:
            _, gw, ga, _ = self._branch_terms(theta, om, aa, hi, C, kref)
        else:
            _, gw, ga = self._newton_terms(theta, om, aa, hi, C)
        with np.errstate(all="ignore"):
            # Re(dlambda/dsigma) = Re(-i g_sigma / g_omega), of the sign of Re(dlambda/da)
            direction = np.sign((ga / gw).imag).astype(int)
        # a crossing found from two neighbouring brackets is kept once
        order = np.lexsort((aa, om, mi, hi))
        hi, mi, om, aa, direction = hi[order], mi[order], om[order], aa[order], direction[order]
        dup = np.zeros(hi.size, dtype=bool)
        dup[1:] = (hi[1:] == hi[:-1]) & (mi[1:] == mi[:-1]) \
            & (np.abs(om[1:] - om[:-1]) < 1e-7 * (1 + np.abs(om[1:]))) \
            & (np.abs(aa[1:] - aa[:-1]) < 1e-7 * (1 + aa[1:]))
        keep = ~dup & (direction != 0)
        hi, mi, om, aa, direction = hi[keep], mi[keep], om[keep], aa[keep], direction[keep]
        direction = direction * self._multiplicity(mi, om, aa, hi, C)
        return list(zip(hi.tolist(), mi.tolist(), om.tolist(), aa.tolist(), direction.tolist()))

    def _multiplicity(self, mi: np.ndarray, om: np.ndarray, ss: np.ndarray, hi: np.ndarray,
                      C: np.ndarray) -> np.ndarray:
        """Number of branches through each crossing: repeated factors of ``det P`` (identical
        platoons in a cell) cross together."""
        out = np.ones(mi.size, dtype=int)
        if not (self._fast and self._degree == 1) or mi.size == 0:
            return out
        lam = 1j * om
        num, den = self._factors(lam, self._kappa(self.modes[mi], lam), C[hi][..., 0], C[hi][..., 1])
        with np.errstate(all="ignore"):
            rel = np.abs(num - ss[:, None] * den) / (np.abs(num) + np.abs(ss[:, None] * den))
        return np.maximum(1, np.sum(rel < 1e-6, axis=-1))  # type: ignore[no-any-return]  # numpy: Any

    def _count(self, theta: float, real: bool, R: float, w_lo: float, pv: np.ndarray) -> np.ndarray:
        """Roots with ``Re lambda > 0`` per row of partials ``pv``, by the argument principle.

        The path runs up the imaginary axis and back along the arc ``|lambda| = R`` in the right
        half-plane: a clockwise loop, so the count is minus its winding number. For a real mode
        only the upper half is walked; by conjugate symmetry the lower half adds as much.
        ``-1`` marks a row whose count did not resolve.
        """
        path = self._count_path(real, R, w_lo)
        total, start = self._phase_change(theta, path, pv)
        if real:  # the path starts a hair above 0, where the function is real: add that bit
            total = total + (start - np.pi * np.round(start / np.pi))
        winding = (2 if real else 1) * total / (2 * np.pi)
        fin = np.isfinite(winding)
        count = np.where(fin, np.rint(np.where(fin, -winding, 0.0)), -1).astype(int)
        count[fin & (np.abs(winding + count) > 0.1)] = -1  # unresolved
        return count

    def _count_path(self, real: bool, R: float, w_lo: float) -> np.ndarray:
        """The counting contour: a uniform and a geometric grid on the imaginary axis (down to
        the problem's own low frequency, where roots of long waves cluster), and the arc.

        Where a factor's phase (a determinant's, off the common-point case) turns by more than
        ``pi/4`` between points, :meth:`_phase_change` subdivides; the base sampling only has to
        keep the determinant's phase, which turns by about ``n pi`` along the axis and ``2 n pi``
        along the arc, from turning by a full ``2 pi`` unseen in the generic case.
        """
        n = self.ring.n
        factorwise = self._fast or self._chain
        m = max(48, 4 * n) if factorwise else max(96, 8 * n)
        w0 = min(w_lo, 1e-7 * R)
        ratio = 1.25 if factorwise else 1 + min(0.1, 0.5 / n)
        top = 2 * R / m if factorwise else R
        axis = np.union1d(np.linspace(0, R, m + 1)[1:],
                          np.geomspace(w0, top, int(np.ceil(np.log(top / w0) / np.log(ratio))) + 1))
        axis = axis if real else np.concatenate((-axis[::-1], axis))
        arc = max(25, 4 * n + 1) if factorwise else max(65, 16 * n + 1)
        phi = np.linspace(np.pi / 2, 0.0 if real else -np.pi / 2, arc)
        path = np.concatenate((1j * axis, R * np.exp(1j * phi)))
        return path if real else np.append(path, path[0])

    def _count_polynomial(self, theta: float, C: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Roots with ``Re lambda > 0`` per row from the eigenvalues of the matrix polynomial
        (first-order Taylor treatment, where the half-disk bound does not hold)."""
        pv = self._at(C, s)
        out = np.zeros(C.shape[0], dtype=int)
        for i in range(C.shape[0]):
            r = matrix_polynomial_roots(self.ring.matrix_polynomial(theta, 0.0, 0.0, self.method,
                                                                    partials=pv[i]))
            if theta == 0.0:
                r = np.delete(r, np.argmin(np.abs(r)))
            out[i] = int(np.sum(r.real > 0))
        return out

    def _phase_change(self, theta: float, path: np.ndarray, pv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Continuous change of ``arg det P`` along ``path`` for every row of partials ``pv``, and
        its value (modulo ``2 pi``) at the start; ``nan`` where it did not resolve.

        Segments over which a factor's phase turns by more than ``pi/4`` (a root close to the
        path) are subdivided, recursively, until every step is resolved. At ``theta = 0`` the
        translation root is deflated: the phase is that of ``det P / lambda``.
        """
        if self._chain:
            return self._phase_change_chain(theta, path, pv)
        if not self._fast:
            phase = self._phase(theta, path, pv)
            steps = _wrap(np.diff(phase, axis=-1))
            flag = np.abs(steps) > np.pi / 4
            start = phase[:, 0]
        else:
            kappa = self._kappa_along(theta, path)
            Dr = self.method.factor(path, self.ring.reaction_delay)
            steps, flag, start = phase_steps(path, Dr, kappa, np.ascontiguousarray(pv[:, 0, :]))
            if theta == 0.0:
                steps = steps - _wrap(np.diff(np.angle(path)))[None, :]
                start = start - np.angle(path[0])
        total = np.where(flag, 0.0, steps).sum(axis=-1)
        hi, k = np.nonzero(flag)
        z0, z1 = path[k], path[k + 1]
        k0 = kappa[k] if self._fast else None
        t = np.linspace(0.0, 1.0, 17)
        for _ in range(8):
            if hi.size == 0:
                return total, start
            pts = z0[:, None] + t[None, :] * (z1 - z0)[:, None]
            if self._fast:
                # k0 is an array (not None) whenever self._fast
                sub, bad, ksub = self._factor_steps(theta, pts, k0, pv[hi])  # type: ignore[arg-type]
            else:
                ph = self._phase_points(theta, pts.ravel(), np.repeat(hi, t.size), pv).reshape(pts.shape)
                sub = _wrap(np.diff(ph, axis=-1))
                bad = np.abs(sub) > np.pi / 4
            np.add.at(total, hi, np.where(bad, 0.0, sub).sum(axis=-1))
            r, c = np.nonzero(bad)
            hi, z0, z1 = hi[r], pts[r, c], pts[r, c + 1]
            if self._fast:
                k0 = ksub[r, c]
        total[np.unique(hi)] = np.nan  # unresolved rows
        return total, start

    def _phase_change_chain(self, theta: float, path: np.ndarray, pv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_phase_change` for chain rings: the phase followed factor by factor."""
        H = pv.shape[0]
        rows = np.repeat(np.arange(H), path.size)
        ld, ph, mod = self.ring.chain_factors(np.tile(path, H), theta, self.method, pv, rows, deflate=theta == 0.0)
        ph, mod = ph.reshape(H, path.size, -1), mod.reshape(H, path.size, 2)
        start = ld.reshape(H, path.size)[:, 0].imag
        steps, flag = self._chain_steps(ph, mod)
        total = np.where(flag, 0.0, steps).sum(axis=-1)
        hi, k = np.nonzero(flag)
        p0, p1, m0, m1 = ph[hi, k], ph[hi, k + 1], mod[hi, k], mod[hi, k + 1]
        z0, z1 = path[k], path[k + 1]
        t = np.linspace(0.0, 1.0, 17)
        for _ in range(8):
            if hi.size == 0:
                return total, start
            if hi.size > _SUBDIVISION_BUDGET:
                break
            pts = z0[:, None] + t[None, :] * (z1 - z0)[:, None]
            _, q, mq = self.ring.chain_factors(pts.ravel(), theta, self.method, pv, np.repeat(hi, t.size),
                                               deflate=theta == 0.0)
            q, mq = q.reshape(pts.shape + (-1,)), mq.reshape(pts.shape + (2,))
            q[:, 0], q[:, -1], mq[:, 0], mq[:, -1] = p0, p1, m0, m1  # the ends, as evaluated before
            sub, bad = self._chain_steps(q, mq)
            np.add.at(total, hi, np.where(bad, 0.0, sub).sum(axis=-1))
            r, c = np.nonzero(bad)
            hi, z0, z1 = hi[r], pts[r, c], pts[r, c + 1]
            p0, p1, m0, m1 = q[r, c], q[r, c + 1], mq[r, c], mq[r, c + 1]
        total[np.unique(hi)] = np.nan  # unresolved rows
        return total, start

    def _kappa_along(self, theta: float, path: np.ndarray) -> np.ndarray:
        """Eigenvalues of ``K`` along a path, continued from point to point when ``K`` varies."""
        kappa = self._kappa(theta, path)
        if len(self.ring.lags) > 1:
            key = ("matched", float(theta), path.tobytes())
            if key not in self._kappa_memo:
                self._kappa_memo[key] = match_branches(kappa[None])[0]
            kappa = self._kappa_memo[key]
        return kappa

    def _factor_steps(self, theta: float, pts: np.ndarray, k0: np.ndarray,
                      pv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Factor by factor, the phase steps along each row of points ``pts`` (shape ``(S, T)``)
        that starts where the eigenvalues are ``k0`` (ordered as on the path): the steps summed
        over factors, whether a factor turned by more than ``pi/4``, and the ordered eigenvalues.

        Rows of many headways share their segment: ``K``'s eigenvalues (and their continuation)
        depend on the points only, so they are computed once per distinct segment."""
        if len(self.ring.lags) > 1:
            _, first, inverse = np.unique(pts[:, [0, -1]], axis=0, return_index=True, return_inverse=True)
            kappa = self._kappa(theta, pts[first]).copy()
            kappa[:, 0] = k0[first]
            kappa = match_branches(kappa)[np.ravel(inverse)]
        else:
            kappa = self._kappa(theta, pts)
        Dr = self.method.factor(pts, self.ring.reaction_delay)[..., None]
        c = pv[:, 0, :]
        L = pts[..., None]
        F = L**2 - Dr * (c[:, None, None, 2] * L + (c[:, None, None, 0] + c[:, None, None, 1] * L) * kappa)
        step = np.angle(F[:, 1:] * F[:, :-1].conj())
        out = step.sum(axis=-1)
        if theta == 0.0:
            out = out - _wrap(np.diff(np.angle(pts), axis=-1))
        return out, (np.abs(step) > np.pi / 4).any(axis=-1), kappa

    def _phase(self, theta: float, path: np.ndarray, pv: np.ndarray) -> np.ndarray:
        """``arg det P`` with the partials ``pv`` of each row along ``path``, shape
        ``(rows, len(path))`` (generic path: the determinant of the mode matrix).

        At ``theta = 0`` the translation root is deflated: the phase is that of ``det P / lambda``.
        """
        if self._chain:
            rows = np.repeat(np.arange(pv.shape[0]), path.size)
            ld = self.ring.log_characteristic(np.tile(path, pv.shape[0]), theta, self.method, pv, rows)
            phase = ld.imag.reshape(pv.shape[0], path.size)
            return phase if theta != 0.0 else phase - np.angle(path)[None, :]
        phase = np.empty((pv.shape[0], path.size))
        for i in range(pv.shape[0]):
            P = self.ring.mode_matrix(path, theta, 0.0, 0.0, self.method, partials=pv[i])
            phase[i] = np.angle(np.linalg.det(P))
        return phase if theta != 0.0 else phase - np.angle(path)[None, :]

    def _phase_points(self, theta: float, lam: np.ndarray, hi: np.ndarray, pv: np.ndarray) -> np.ndarray:
        """``arg det P`` (deflated at ``theta = 0``) at points ``lam`` for rows ``hi`` (generic path)."""
        if self._chain:
            rows, inv = np.unique(hi, return_inverse=True)
            phase = self.ring.log_characteristic(lam, theta, self.method, pv[rows], inv).imag
            return phase if theta != 0.0 else phase - np.angle(lam)
        phase = np.array([np.angle(np.linalg.det(self.ring.mode_matrix(
            lam[k:k + 1], theta, 0.0, 0.0, self.method, partials=pv[i])[0]))
            for k, i in enumerate(hi)])
        return phase if theta != 0.0 else phase - np.angle(lam)

    def crossing_at(self, h: float, theta: float, omega0: float, a0: float) -> tuple[float, float] | None:
        """Newton-refine a crossing of mode ``theta`` near ``(omega0, a0)`` at headway ``h``;
        returns ``(omega, a)`` or ``None``."""
        C = self._coefficients(np.array([float(h)]))
        th, om, hi = np.array([theta]), np.array([omega0]), np.array([0])
        ss = np.array([a0 ** (1.0 / self._k)])
        for _ in range(30):
            sw, sa = self._newton_step(th, om, ss, hi, C)
            if not (np.isfinite(sw[0]) and np.isfinite(sa[0])):
                return None
            om, ss = om + sw, ss + sa
            if abs(sw[0]) + abs(sa[0]) < 1e-13 * (1 + abs(om[0]) + abs(ss[0])):
                # sigma <= 0 is no parameter value (with a = sigma^2, the mirrored branch)
                return (float(om[0]), float(ss[0]) ** self._k) if ss[0] > 0 else None
        return None

    def envelope(self, h: float, crossing: Crossing, bracket: tuple[float, float], sense: int) -> float:
        """Extreme (``sense=+1``: largest, ``-1``: smallest) ``a`` of a crossing branch over the
        mode angles in ``bracket``, by continuation in ``theta`` and bounded Brent search."""
        from scipy.optimize import minimize_scalar

        state = {"om": crossing.omega, "a": crossing.a}

        def f(theta: float) -> float:
            got = self.crossing_at(h, theta, state["om"], state["a"])
            if got is None:
                return -sense * crossing.a
            state["om"], state["a"] = got
            return -sense * got[1]

        res = minimize_scalar(f, bounds=bracket, method="bounded", options={"xatol": 1e-10})
        best: float = -sense * res.fun
        return max(best, crossing.a) if sense > 0 else min(best, crossing.a)

    def _intervals(self, h: float, crossings: list[Crossing], anchor: int) -> StableSet:
        crossings = sorted(crossings, key=lambda c: c.a)
        # counts on each sub-interval, walking down from a_max
        counts = [anchor]
        for c in reversed(crossings):
            counts.append(counts[-1] - c.direction)
        counts = counts[::-1]  # counts[0]: below the first crossing; counts[-1]: at a_max
        edges = [0.0] + [c.a for c in crossings] + [self.a_max]
        intervals: list[tuple[float, float | None]] = []
        for k, cnt in enumerate(counts):
            if cnt != 0 or edges[k + 1] <= edges[k]:
                continue
            lo, hi_ = edges[k], edges[k + 1]
            if intervals and intervals[-1][1] == lo:
                lo = intervals.pop()[0]
            intervals.append((lo, hi_))
        # an upper end at a_max reads as None ("up to a_max")
        return StableSet(float(h), StableIntervals(intervals, self.a_max), crossings, anchor)
