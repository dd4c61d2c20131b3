"""Neutral stability: every interval of the sensitivity ``a`` in ``(0, a_max]`` where a ring is stable.

The method is D-subdivision (the D-partition of Neimark) over each Fourier mode, with nothing
assumed about monotonicity:

1. **Crossings.** A root crosses the imaginary axis at ``lambda = i omega`` for a real ``a``
   exactly when one of the ``n`` roots ``a_j(omega)`` of ``det P(i omega; a) = 0`` (a polynomial
   of degree ``n`` in ``a``, since the base law's partials are affine in ``a``) is real. On a
   grid of ``omega`` covering every possible crossing frequency, sign changes of
   ``prod_j sign(Im a_j(omega))`` (a symmetric, hence branch-order-free, function) locate the
   crossings; each is then refined by a 2-D Newton iteration on ``det P(i omega; a) = 0`` in
   ``(omega, a)``, and its direction ``sign Re(d lambda / d a)`` is taken from the same
   derivatives.
2. **Anchor.** The number of roots in the closed right half-plane at ``a = a_max`` is counted by
   the argument principle along the boundary of a half-disk that provably contains them all
   (on ``Re lambda >= 0`` every delay factor has modulus ``<= 1``, so ``P(lambda)`` is
   diagonally dominant beyond a radius ``R`` computed from the model's coefficients).
3. **Intervals.** Walking down from ``a_max`` through the crossings, each crossing changes the
   count by its direction (twice for real modes, whose roots come in conjugate pairs); the ring
   is stable where the count is zero in every mode.

In the common-point case (delays on whole headways) the roots ``a_j(omega)`` come from the
eigenvalues of the coupling matrix ``K(i omega, theta)``, which depend on neither ``h`` nor ``a``:
they are computed once per mode and reused for every headway.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .delays import DelayMethod
from .linear import LinearRing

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
    intervals : list of (float, float or None)
        Maximal stable intervals within ``(0, a_max]``; ``None`` as upper end means stable up to
        ``a_max``.
    crossings : list of Crossing
        Every crossing in ``(0, a_max]``, ascending in ``a``.
    unstable_at_a_max : int
        Roots in the right half-plane at ``a_max`` (all modes; a conjugate pair counts twice).
    """

    h: float
    intervals: list[tuple[float, float | None]]
    crossings: list[Crossing] = field(default_factory=list)
    unstable_at_a_max: int = 0

    @property
    def critical_a(self) -> float | None:
        """Lower end of the stable interval that reaches ``a_max`` (``None`` if there is none)."""
        if self.intervals and self.intervals[-1][1] is None:
            return self.intervals[-1][0]
        return None


def _wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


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
        Frequency grid spacing for crossing detection (default: ``R/400`` and at most
        ``0.05 / tau_max``).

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

    def __init__(self, ring: LinearRing, modes, a_max: float,
                 method: DelayMethod | str = "exact", omega_step: float | None = None) -> None:
        if not (np.isfinite(a_max) and a_max > 0):
            raise ValueError(f"a_max must be > 0, got {a_max}")
        self.ring = ring
        self.modes = np.asarray(modes, dtype=float)
        if np.any((self.modes < 0) | (self.modes > np.pi + 1e-12)):
            raise ValueError("modes must lie in [0, pi] (one of each conjugate pair)")
        self.a_max = float(a_max)
        self.method = DelayMethod.parse(method)
        if self.method.kind == "taylor":
            raise NotImplementedError("neutral curves with the Taylor treatment: use stability_map, "
                                      "which handles it through polynomial roots")
        base = ring.model.base
        if not base.affine_in_sensitivity:
            raise NotImplementedError(f"{base.name}: partial derivatives are not affine in a")
        self.omega_step = omega_step
        self._fast = ring.common_point
        self._real_mode = np.isclose(self.modes, 0.0) | np.isclose(self.modes, np.pi)
        self._tau = max(ring.lags) + ring.reaction_delay

    # -- bounds and grids ---------------------------------------------------------------------
    def _radius(self, c0: np.ndarray, c1: np.ndarray) -> float:
        """Radius beyond which no root with ``Re lambda >= 0`` exists, for every ``a <= a_max``.

        On ``Re lambda >= 0`` every delay factor has modulus ``<= 1``, so row ``i`` of
        ``P - lambda^2 I`` is bounded by ``A_i |lambda| + B_i``; ``P`` is nonsingular where
        ``|lambda|^2 > max_i (A_i |lambda| + B_i)``.
        """
        r = self.ring
        f = (np.abs(c0) + self.a_max * np.abs(c1)).max(axis=0)  # (points, 3)
        mag = np.abs(r._factor) * f[r._point, r._partial]
        A, B = np.zeros(r.n), np.zeros(r.n)
        np.add.at(A, r._row[r._kind == 1], mag[r._kind == 1])
        np.add.at(B, r._row[r._kind == 0], mag[r._kind == 0])
        A, B = A.max(), B.max()
        return 1.05 * (A + np.sqrt(A * A + 4 * B)) / 2 + 0.05

    def _omega_grid(self, R: float, real: bool) -> np.ndarray:
        step = self.omega_step or min(R / 400, 0.05 / self._tau if self._tau > 0 else np.inf)
        m = int(np.ceil(R / step))
        pos = (np.arange(m) + 0.5) * (R / m)  # never omega = 0 (translation root)
        return pos if real else np.concatenate((-pos[::-1], pos))

    def _affine(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Partials at a = 0 and their slopes in a, shape ``(H, points, 3)``."""
        c0 = np.array([self.ring.partial_values(x, 0.0) for x in h])
        c1 = np.array([self.ring.partial_values(x, 1.0) for x in h]) - c0
        return c0, c1

    # -- per-mode factors ------------------------------------------------------------------------
    def _kappa(self, theta: float, lam: np.ndarray) -> np.ndarray:
        return np.linalg.eigvals(self.ring.coupling_matrix(lam, theta, self.method))

    def _factors(self, lam, kappa, c0, c1):
        """Fast path: ``F_j = Num_j - a Den_j``; shapes ``(H, G, n)``."""
        Dr = self.method.factor(lam, self.ring.reaction_delay)[None, :, None]
        L = lam[None, :, None]
        c0 = c0[:, 0, :][:, None, None, :]
        c1 = c1[:, 0, :][:, None, None, :]
        k = kappa[None]
        num = L**2 - Dr * (c0[..., 2] * L + (c0[..., 0] + c0[..., 1] * L) * k)
        den = Dr * (c1[..., 2] * L + (c1[..., 0] + c1[..., 1] * L) * k)
        return num, den

    def _branches_generic(self, theta, lam, h, c0, c1):
        """Generic path: ``P = P0 + a P1``; branch values ``a_j = eig(-P1^{-1} P0)``."""
        r = self.ring
        P0 = np.array([r.mode_matrix(lam, theta, x, 0.0, self.method, partials=c0[i]) for i, x in enumerate(h)])
        Pa = np.array([r.mode_matrix(lam, theta, x, 1.0, self.method, partials=c0[i] + c1[i])
                       for i, x in enumerate(h)])
        return P0, Pa - P0

    # -- main ------------------------------------------------------------------------------------
    def solve(self, h_values, progress=None) -> list[StableSet]:
        """Stable sets at each headway in ``h_values``.

        Parameters
        ----------
        h_values : array_like of float
        progress : callable, optional
            Called as ``progress(done, total)`` after each mode.
        """
        h = np.atleast_1d(np.asarray(h_values, dtype=float))
        c0, c1 = self._affine(h)
        R = self._radius(c0, c1)
        H = h.size
        crossings: list[list[Crossing]] = [[] for _ in range(H)]
        anchor = np.zeros(H, dtype=int)
        for mi, theta in enumerate(self.modes):
            real = bool(self._real_mode[mi])
            omega = self._omega_grid(R, real)
            lam = 1j * omega
            if self._fast:
                kappa = self._kappa(theta, lam)
                num, den = self._factors(lam, kappa, c0, c1)
            else:
                P0, P1 = self._branches_generic(theta, lam, h, c0, c1)
                with np.errstate(divide="ignore", invalid="ignore"):
                    num = np.linalg.eigvals(-np.linalg.solve(P1, P0))
                den = np.ones_like(num)
            cands = self._candidates(omega, num, den)
            found = self._refine(theta, real, c0, c1, cands)
            weight = 2 if real else 1
            for hi, om, a, d in found:
                crossings[hi].append(Crossing(a, float(theta), om, weight * d))
            anchor += self._count(theta, real, R, omega, h, c0, c1)
            if progress is not None:
                progress(mi + 1, len(self.modes))
        return [self._intervals(h[i], crossings[i], int(anchor[i])) for i in range(H)]

    def _candidates(self, omega, num, den):
        """Grid intervals where some branch ``a_j = num_j / den_j`` becomes real and positive.

        Returns (headway index, omega0, a0): ``num`` and ``den`` of the branch nearest to the
        real axis are interpolated linearly across the interval (both are smooth in ``omega``,
        unlike their ratio) and ``Im(num conj(den)) = 0``, a quadratic in the interpolation
        parameter, is solved exactly.
        """
        with np.errstate(all="ignore"):
            a_branch = num / den
        im = a_branch.imag
        s = np.prod(np.sign(np.where(np.isfinite(im), im, 1.0)), axis=-1)
        hi, g = np.nonzero((s[:, :-1] * s[:, 1:]) < 0)
        empty = (np.zeros(0, dtype=int), np.zeros(0), np.zeros(0))
        if hi.size == 0:
            return empty
        idx = np.arange(hi.size)
        ab0 = a_branch[hi, g]
        with np.errstate(invalid="ignore"):
            near = np.where(np.isfinite(ab0), np.abs(np.sin(np.angle(ab0))), np.inf)
        j0 = np.argmin(near, axis=-1)
        n0, d0 = num[hi, g, j0], den[hi, g, j0]
        # the same branch at the next grid point: the nearest value of num/den
        ab1 = a_branch[hi, g + 1]
        dist = np.abs(ab1 - ab0[idx, j0][:, None])
        j1 = np.argmin(np.where(np.isfinite(dist), dist, np.inf), axis=-1)
        n1, d1 = num[hi, g + 1, j1], den[hi, g + 1, j1]
        # Im((n0 + t dn) conj(d0 + t dd)) = c0 + c1 t + c2 t^2
        dn, dd = n1 - n0, d1 - d0
        c0_ = (n0 * d0.conj()).imag
        c1_ = (dn * d0.conj() + n0 * dd.conj()).imag
        c2_ = (dn * dd.conj()).imag
        t = np.full(hi.size, 0.5)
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
        keep = np.isfinite(aa) & (aa > 1e-9 * self.a_max) & (aa < 1.5 * self.a_max + 1)
        return hi[keep], om[keep], aa[keep]

    def _det(self, theta, lam, a, hi, c0, c1):
        """``det P(lam; a)`` for candidates (arrays over candidates)."""
        pv = c0[hi] + a[:, None, None] * c1[hi]
        if self._fast:
            K = self.ring.coupling_matrix(lam, theta, self.method)
            Dr = self.method.factor(lam, self.ring.reaction_delay)
            fh, fdv, fv = (pv[:, 0, k][:, None, None] for k in range(3))
            L = lam[:, None, None]
            P = L**2 * np.eye(self.ring.n) - Dr[:, None, None] * (fv * L * np.eye(self.ring.n) + (fh + fdv * L) * K)
            return np.linalg.det(P)
        out = np.empty(lam.shape, dtype=complex)
        for k in range(lam.size):
            out[k] = np.linalg.det(self.ring.mode_matrix(lam[k:k + 1], theta, 0.0, 0.0, self.method,
                                                         partials=pv[k])[0])
        return out

    def _refine(self, theta, real, c0, c1, cands):
        hi, om, aa = cands
        if hi.size == 0:
            return []
        ok = np.ones(hi.size, dtype=bool)
        for _ in range(12):
            g = self._det(theta, 1j * om, aa, hi, c0, c1)
            dw = 1e-7 * (1 + np.abs(om))
            da = 1e-7 * (1 + np.abs(aa))
            gw = (self._det(theta, 1j * (om + dw), aa, hi, c0, c1) - self._det(theta, 1j * (om - dw), aa, hi, c0, c1)) / (2 * dw)
            ga = (self._det(theta, 1j * om, aa + da, hi, c0, c1) - self._det(theta, 1j * om, aa - da, hi, c0, c1)) / (2 * da)
            J = np.stack([np.stack([gw.real, ga.real], -1), np.stack([gw.imag, ga.imag], -1)], -2)
            rhs = -np.stack([g.real, g.imag], -1)
            with np.errstate(all="ignore"):
                det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
                step_w = (rhs[:, 0] * J[:, 1, 1] - J[:, 0, 1] * rhs[:, 1]) / det
                step_a = (J[:, 0, 0] * rhs[:, 1] - J[:, 1, 0] * rhs[:, 0]) / det
            bad = ~np.isfinite(step_w) | ~np.isfinite(step_a)
            ok &= ~bad
            step_w, step_a = np.where(bad, 0, step_w), np.where(bad, 0, step_a)
            om, aa = om + step_w, aa + step_a
            if np.all(np.abs(step_w) + np.abs(step_a) < 1e-13 * (1 + np.abs(om) + np.abs(aa))):
                break
        # converged, in range, and a genuine crossing (residual relative to the matrix scale)
        g = self._det(theta, 1j * om, aa, hi, c0, c1)
        scale = (1 + np.abs(om)) ** (2 * self.ring.n)
        ok &= np.isfinite(om) & (aa > 0) & (aa <= self.a_max) & (np.abs(g) < 1e-8 * scale)
        if real:
            ok &= om > 1e-9
        dw = 1e-7 * (1 + np.abs(om))
        da = 1e-7 * (1 + np.abs(aa))
        gw = (self._det(theta, 1j * (om + dw), aa, hi, c0, c1) - self._det(theta, 1j * (om - dw), aa, hi, c0, c1)) / (2 * dw)
        ga = (self._det(theta, 1j * om, aa + da, hi, c0, c1) - self._det(theta, 1j * om, aa - da, hi, c0, c1)) / (2 * da)
        with np.errstate(all="ignore"):
            direction = np.sign((ga / gw).imag)  # Re(dlambda/da) = Re(-i g_a / g_omega)
        ok &= direction != 0
        out: list[tuple[int, float, float, int]] = []
        seen: dict[int, list[tuple[float, float]]] = {}
        for k in np.flatnonzero(ok):
            key = int(hi[k])
            prev = seen.setdefault(key, [])
            if any(abs(om[k] - w) < 1e-7 * (1 + abs(w)) and abs(aa[k] - x) < 1e-7 * (1 + x) for w, x in prev):
                continue
            prev.append((om[k], aa[k]))
            out.append((key, float(om[k]), float(aa[k]), int(direction[k])))
        return out

    def _count(self, theta, real, R, omega, h, c0, c1) -> np.ndarray:
        """Roots with ``Re lambda > 0`` at ``a_max`` per headway, by the argument principle.

        The path runs up the imaginary axis and back along the arc ``|lambda| = R`` in the right
        half-plane: a clockwise loop, so the count is minus its winding number. For a real mode
        only the upper half is walked; by conjugate symmetry the lower half adds as much.
        """
        phi = np.linspace(np.pi / 2, 0.0 if real else -np.pi / 2, 257)
        path = np.concatenate((1j * omega, R * np.exp(1j * phi)))
        if not real:
            path = np.append(path, path[0])
        total = self._phase_change(theta, path, h, c0, c1)
        if real:  # the path starts just above 0, where the function is real: add that bit
            start = self._phase(theta, path[:1], h, c0, c1)[:, 0]
            total = total + (start - np.pi * np.round(start / np.pi))
        winding = (2 if real else 1) * total / (2 * np.pi)
        count = np.rint(-winding).astype(int)
        if np.any(np.abs(winding + count) > 0.1):
            raise RuntimeError(f"argument-principle count did not resolve at theta={theta:g}")
        return count

    def _phase_change(self, theta, path, h, c0, c1, depth: int = 0) -> np.ndarray:
        """Continuous change of ``arg det P`` along ``path``, subdividing fast-turning segments."""
        phase = self._phase(theta, path, h, c0, c1)
        steps = _wrap(np.diff(phase, axis=-1))
        bad = np.abs(steps) > np.pi / 4
        if np.any(bad):
            if depth >= 5:
                raise RuntimeError(f"phase of the characteristic function unresolved at theta={theta:g}")
            for i in np.flatnonzero(bad.any(axis=-1)):
                seg = np.flatnonzero(bad[i])
                for k in seg:
                    sub = np.linspace(path[k], path[k + 1], 17)
                    steps[i, k] = self._phase_change(theta, sub, h[i:i + 1], c0[i:i + 1], c1[i:i + 1],
                                                     depth + 1)[0]
        return steps.sum(axis=-1)

    def _phase(self, theta, path, h, c0, c1) -> np.ndarray:
        """``arg det P`` at ``a_max`` along ``path`` for every headway, shape ``(H, len(path))``."""
        a = self.a_max
        if self._fast:
            kappa = self._kappa(theta, path)
            num, den = self._factors(path, kappa, c0, c1)
            phase = np.angle(num - a * den).sum(axis=-1)
            return phase if theta != 0.0 else phase - np.angle(path)[None, :]  # deflate lambda = 0
        out = np.empty((len(h), path.size))
        for i, x in enumerate(h):
            P = self.ring.mode_matrix(path, theta, x, a, self.method, partials=c0[i] + a * c1[i])
            out[i] = np.angle(np.linalg.det(P))
        return out if theta != 0.0 else out - np.angle(path)[None, :]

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
        if intervals and intervals[-1][1] == self.a_max:
            intervals[-1] = (intervals[-1][0], None)
        return StableSet(float(h), intervals, crossings, anchor)
