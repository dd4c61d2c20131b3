"""Characteristic roots of each Fourier mode: rightmost roots, refined to machine precision.

* No delay, Pade or Taylor treatment: the mode's characteristic function is a rational
  function; its roots are the eigenvalues of a companion linearization of the matrix polynomial
  :meth:`.LinearRing.matrix_polynomial` (Pade poles, which may appear there, are removed).
* Exact delays: the quasi-polynomial's rightmost roots are first approximated by a Chebyshev
  spectral discretization of the mode's delay system (:func:`stability.spectral.spectral_eigenvalues`)
  and then refined by Newton's method on ``det P(lambda)`` itself.
* Long cells (whole rings given vehicle by vehicle, :attr:`.LinearRing.prefers_chain`): the
  roots of the Pade ``[2/2]`` matrix polynomial seed Newton's method on ``det P`` evaluated
  through the chain of platoons (:mod:`stability.chain`, O(n) per evaluation); a spectral
  discretization of ``2n`` states would cost minutes at ``n = 120``.

The translation root ``lambda = 0`` of mode ``theta = 0`` (a uniform shift of every vehicle) is
removed, never reported as neutral stability.

:func:`spectrum` gathers the rightmost root of every mode into one labelled array
(:class:`xarray.DataArray` over ``theta``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from .chain import common_scale as _common_scale
from .delays import DelayMethod
from .linear import LinearRing
from .spectral import spectral_eigenvalues

if TYPE_CHECKING:  # xarray is imported where it is used: ``import stability`` stays light
    import xarray

__all__ = ["ModeRoots", "RightmostRoot", "mode_roots", "rightmost_root", "ring_modes", "residual",
           "refine_root", "matrix_polynomial_roots", "spectrum"]


@dataclass(frozen=True)
class ModeRoots:
    """Roots of one mode, rightmost first.

    Attributes
    ----------
    theta : float
        Mode angle (per cell).
    roots : ndarray of complex
    residuals : ndarray of float
        Backward error of each root (:func:`residual`).
    """

    theta: float
    roots: np.ndarray
    residuals: np.ndarray

    @property
    def rightmost(self) -> complex:
        """The rightmost root (``roots[0]``)."""
        return complex(self.roots[0])


def ring_modes(cells: int) -> np.ndarray:
    """Mode angles ``2 pi k / m`` of a ring of ``m`` cells, one of each conjugate pair.

    Mode ``-theta`` has the complex-conjugate roots of mode ``theta``, so ``k = 0 .. m // 2``
    covers the spectrum.

    Examples
    --------
    >>> ring_modes(4) / np.pi
    array([0. , 0.5, 1. ])
    """
    if not (isinstance(cells, (int, np.integer)) and cells >= 1):
        raise ValueError(f"number of cells must be an integer >= 1, got {cells!r}")
    return 2 * np.pi * np.arange(cells // 2 + 1) / cells


def residual(ring: LinearRing, lam: complex, theta: float, h: float, a: float,
             method: DelayMethod | str = "exact") -> float:
    """Backward error ``sigma_min(P(lam)) / ||sum of |terms of P(lam)| ||_2`` (0 at an exact root).

    Cells of more than 256 vehicles: ``sigma_min`` is bounded from above by inverse iteration
    (``||P x|| / ||x||`` after three steps), so a small value still proves a small backward error.
    """
    x = np.array([lam])
    with np.errstate(divide="ignore", invalid="ignore"):
        P = ring.mode_matrix(x, theta, h, a, method)[0]
    if not np.all(np.isfinite(P)):  # at a pole of a rational delay treatment: no root
        return np.inf
    smin = _smallest_singular_value(P)
    absP = ring.mode_matrix(x, theta, h, a, method, absolute=True)[0]
    if P.shape[0] <= 256:
        scale = float(np.linalg.norm(absP, 2))
    else:  # sqrt(||.||_1 ||.||_inf) bounds the 2-norm from above: the error is not understated
        scale = float(np.sqrt(np.abs(absP).sum(0).max() * np.abs(absP).sum(1).max()))
    return float(smin / scale) if scale > 0 else (0.0 if smin == 0 else np.inf)


def _smallest_singular_value(P: np.ndarray) -> float:
    if P.shape[0] <= 256:
        try:
            return float(np.linalg.svd(P, compute_uv=False)[-1])
        except np.linalg.LinAlgError:  # (LAPACK did not converge): not accepted as a root
            return np.inf
    try:
        lu = scipy.linalg.lu_factor(P, check_finite=False)
    except (ValueError, np.linalg.LinAlgError):
        return 0.0
    if not np.all(np.isfinite(lu[0])):
        return 0.0
    x = np.random.default_rng(0).normal(size=P.shape[0]) + 0j
    for _ in range(3):
        y = scipy.linalg.lu_solve(lu, x / np.linalg.norm(x), check_finite=False)
        if not np.all(np.isfinite(y)) or not np.linalg.norm(y) > 0:
            return 0.0
        x = y
    return float(np.linalg.norm(P @ x) / np.linalg.norm(x))


def refine_root(ring: LinearRing, lam0: ArrayLike, theta: float, h: float, a: float,
                method: DelayMethod | str = "exact", iterations: int = 60) -> np.ndarray:
    """Newton's method on ``det P(lambda)``, batched over starting points ``lam0``.

    The Newton step is ``1 / tr(P^{-1} P')`` (Jacobi's formula); ``P'`` by a central difference
    of the analytic matrix function, which does not limit the final accuracy.
    """
    lam = np.array(lam0, dtype=complex, ndmin=1)
    pv = ring.partial_values(h, a)
    chain = ring.prefers_chain
    active = np.ones(lam.shape, dtype=bool)
    for _ in range(iterations):
        if not active.any():
            break
        x = lam[active]
        step_h = 1e-6 * np.maximum(1.0, np.abs(x))
        if chain:  # det P and its derivative on one scale per point: g / g'
            ld = ring.log_characteristic(np.concatenate((x, x + step_h, x - step_h)), theta, method, pv)
            ld = ld.reshape(3, -1)
            with np.errstate(all="ignore"):
                g = np.exp(ld - _common_scale(ld))
                step = g[0] * (2 * step_h) / (g[1] - g[2])
        else:  # (a start on a pole of a rational delay treatment gives no finite step: it stays,
            # and mode_roots' residual rejects it)
            with np.errstate(divide="ignore", invalid="ignore"):
                P = ring.mode_matrix(x, theta, h, a, method, partials=pv)
                dP = (ring.mode_matrix(x + step_h, theta, h, a, method, partials=pv)
                      - ring.mode_matrix(x - step_h, theta, h, a, method, partials=pv)) / (2 * step_h)[:, None, None]
                try:
                    tr = np.trace(np.linalg.solve(P, dP), axis1=-2, axis2=-1)
                except np.linalg.LinAlgError:
                    break
                step = np.where(tr != 0, 1.0 / tr, 0.0)
        step = np.where(np.isfinite(step), step, 0.0)
        # damp steps that would leave the neighbourhood of the current value
        limit = np.maximum(1.0, 0.25 * np.abs(x))
        big = np.abs(step) > limit
        step[big] = step[big] / np.abs(step[big]) * limit[big]
        lam[active] = x - step
        done = np.abs(step) <= 4e-16 * np.maximum(1.0, np.abs(x))
        idx = np.flatnonzero(active)
        active[idx[done]] = False
    return lam


def _dedupe(roots: np.ndarray, tol: float = 1e-8) -> np.ndarray:
    out: list[complex] = []
    for r in roots[np.argsort(-roots.real)]:
        if all(abs(r - s) > tol * max(1.0, abs(r)) for s in out):
            out.append(complex(r))
    return np.array(out, dtype=complex)


def matrix_polynomial_roots(C: np.ndarray) -> np.ndarray:
    """Eigenvalues of the matrix polynomial ``sum_j C_j lambda^j`` (finite ones).

    A generalized eigenvalue problem of the companion pencil; a standard one (real where the
    coefficients are) when the leading coefficient is a multiple of the identity.
    """
    d, n = C.shape[0] - 1, C.shape[1]
    if d == 0:
        return np.zeros(0, dtype=complex)
    lead = C[d]
    c = lead[0, 0]
    if c != 0 and np.allclose(lead, c * np.eye(n), rtol=0, atol=1e-14 * abs(c)):
        real = not np.iscomplexobj(C) or not np.any(C.imag)
        A1 = np.zeros((d * n, d * n), dtype=float if real else complex)
        A1[: (d - 1) * n, n:] = np.eye((d - 1) * n)
        low = np.concatenate([(x.real if real else x) for x in C[:d]], axis=1)
        A1[(d - 1) * n:, :] = -low / (c.real if real else c)
        return np.asarray(np.linalg.eigvals(A1), dtype=complex)
    A = np.zeros((d * n, d * n), dtype=complex)
    B = np.eye(d * n, dtype=complex)
    A[: (d - 1) * n, n:] = np.eye((d - 1) * n)
    A[(d - 1) * n :, :] = -np.concatenate(list(C[:d]), axis=1)
    B[(d - 1) * n :, (d - 1) * n :] = C[d]
    ev = scipy.linalg.eigvals(A, B)
    return cast(np.ndarray, ev[np.isfinite(ev)])  # scipy has no type information


def _default_nodes(ring: LinearRing, h: float, a: float) -> int:
    tau = ring.max_delay
    pv = np.abs(ring.partial_values(h, a)).max()
    return int(np.clip(20 + 3 * tau * (1 + pv), 20, 36))


def mode_roots(ring: LinearRing, theta: float, h: float, a: float,
               method: DelayMethod | str = "exact", count: int | None = None,
               nodes: int | None = None) -> ModeRoots:
    """The rightmost characteristic roots of mode ``theta`` at headway ``h`` and sensitivity ``a``.

    Parameters
    ----------
    ring : LinearRing
    theta : float
        Mode angle per cell.
    h, a : float
        Equilibrium headway (m) and sensitivity (1/s).
    method : DelayMethod or str
        ``"exact"``, ``"pade:K"`` or ``"taylor"``.
    count : int, optional
        Keep this many roots (default ``2 n``, the number without delay).
    nodes : int, optional
        Chebyshev nodes of the spectral discretization (exact delays).

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement, LinearRing
    >>> ring = LinearRing(PlatoonModel("ovm"), Arrangement.uniform(1))
    >>> r = mode_roots(ring, 2 * np.pi / 120, 22.0, 1.0)   # longest wave of a 120-car ring
    >>> bool(r.rightmost.real > 0)          # a = 1 < 2 V'(22) = 2.09: unstable
    True
    """
    method = DelayMethod.parse(method)
    n = ring.n
    count = 2 * n if count is None else count
    delayed = ring.delayed
    if ring.prefers_chain:
        roots = _chain_candidates(ring, theta, h, a, method, count)
    elif method.is_exact and delayed:
        sys = ring.delay_system(theta, h, a)
        approx = spectral_eigenvalues(sys, nodes or _default_nodes(ring, h, a))
        cand = approx[: max(4 * count, 16)]
        roots = refine_root(ring, cand, theta, h, a, method)
    else:
        roots = matrix_polynomial_roots(ring.matrix_polynomial(theta, h, a, method))
        if delayed:
            roots = refine_root(ring, roots, theta, h, a, method)
    roots = _dedupe(roots[np.isfinite(roots)])  # rightmost first
    res = np.full(roots.size, np.nan)

    def accepted(i: int) -> bool:  # drops spurious Pade poles and unconverged spectral values
        if np.isnan(res[i]):
            res[i] = residual(ring, roots[i], theta, h, a, method)
        return bool(res[i] < 1e-7)

    skip = -1
    if theta == 0.0:  # the translation root: the accepted root nearest 0, if within 1e-7
        near = [i for i in np.argsort(np.abs(roots)) if abs(roots[i]) < 1e-7 and accepted(int(i))]
        skip = int(near[0]) if near else -1
    kept: list[int] = []
    for i in range(roots.size):  # residuals only as far as needed: each costs an SVD
        if len(kept) == count:
            break
        if i != skip and accepted(i):
            kept.append(i)
    return ModeRoots(float(theta), roots[kept], res[kept])


def _chain_candidates(ring: LinearRing, theta: float, h: float, a: float, method: DelayMethod,
                      count: int) -> np.ndarray:
    """Roots of a long cell: the matrix polynomial's eigenvalues (Pade ``[2/2]`` for exact
    delays), the rightmost ``max(4 count, 16)`` refined by Newton's method through the chain.
    Where the coefficients are real (``theta = 0`` or ``pi``) the roots come in conjugate pairs:
    one of each pair is refined."""
    seed_method = DelayMethod.parse("pade:2") if (method.is_exact and ring.delayed) else method
    C = ring.matrix_polynomial(theta, h, a, seed_method)
    seeds = matrix_polynomial_roots(C)
    seeds = seeds[np.isfinite(seeds)]
    if not ring.delayed:
        return cast(np.ndarray, seeds)  # the eigenvalues are the roots
    real = not np.any(C.imag)
    if real:
        seeds = seeds[seeds.imag >= -1e-9 * np.maximum(1.0, np.abs(seeds))]
    seeds = seeds[np.argsort(-seeds.real)][: max(4 * count, 16)]
    roots = refine_root(ring, seeds, theta, h, a, method)
    if real:
        roots = np.concatenate((roots, np.conj(roots[np.abs(roots.imag) > 1e-9 * np.maximum(1.0, np.abs(roots))])))
    return roots


@dataclass(frozen=True)
class RightmostRoot:
    """The rightmost root over a set of modes."""

    root: complex
    theta: float

    @property
    def growth_rate(self) -> float:
        """``Re lambda``, 1/s."""
        return float(self.root.real)


def rightmost_root(ring: LinearRing, h: float, a: float, modes: ArrayLike, method: DelayMethod | str = "exact",
                   nodes: int | None = None) -> RightmostRoot:
    """The rightmost root over ``modes`` (translation root excluded).

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement, LinearRing
    >>> ring = LinearRing(PlatoonModel("ovm"), Arrangement.uniform(1))
    >>> rr = rightmost_root(ring, 22.0, 3.0, ring_modes(60))
    >>> bool(rr.growth_rate < 0)            # a = 3 > 2 V'(22): stable
    True
    """
    best: RightmostRoot | None = None
    for th in np.atleast_1d(modes):
        r = mode_roots(ring, float(th), h, a, method, count=1, nodes=nodes)
        if r.roots.size and (best is None or r.rightmost.real > best.root.real):
            best = RightmostRoot(r.rightmost, float(th))
    if best is None:
        raise RuntimeError("no characteristic root found")
    return best


def _undelayed_rightmost(ring: LinearRing, theta: np.ndarray, h: float, a: float) -> np.ndarray:
    """Rightmost root of every mode of an undelayed ring, all modes at once: the eigenvalues
    of the companion matrices ``[[0, I], [A_0(theta), A_1(theta)]]`` of
    ``lambda^2 xi = (A_0 + lambda A_1) xi``, assembled from :meth:`.LinearRing.couplings`."""
    n = ring.n
    cp = ring.couplings(h, a)
    phase = np.exp(1j * theta[:, None] * cp.shift[None, :])  # (modes, couplings)
    A = np.zeros((theta.size, 2 * n, 2 * n), dtype=complex)
    A[:, :n, n:] = np.eye(n)
    for order in (0, 1):
        sel = np.flatnonzero(cp.order == order)
        for e in sel:
            A[:, n + cp.row[e], order * n + cp.col[e]] += cp.coefficient[e] * phase[:, e]
    ev = np.linalg.eigvals(A)
    out = np.empty(theta.size, dtype=complex)
    for k, t in enumerate(theta):
        roots = ev[k]
        if t == 0.0:  # the translation root, as in mode_roots
            i = int(np.argmin(np.abs(roots)))
            if abs(roots[i]) < 1e-7:
                roots = np.delete(roots, i)
        out[k] = _rightmost(roots)
    return out


def _rightmost(roots: np.ndarray) -> complex:
    """The rightmost of ``roots``; of several with the same real part (to ``1e-10`` of the
    roots' scale: a conjugate pair of a real mode, repeated platoons) the one with the
    largest imaginary part, so that the choice does not depend on rounding."""
    if roots.size == 0:
        return complex(np.nan, np.nan)
    top = roots.real.max()
    tie = roots[roots.real >= top - 1e-10 * max(1.0, float(np.abs(roots).max()))]
    return complex(tie[np.argmax(tie.imag)])


def spectrum(ring: LinearRing, h: float, a: float, modes: ArrayLike, method: DelayMethod | str = "exact",
             nodes: int | None = None) -> xarray.DataArray:
    """The rightmost characteristic root of every mode, as a labelled array over ``theta``.

    Parameters
    ----------
    ring : LinearRing
    h, a : float
        Equilibrium headway (m) and sensitivity (1/s).
    modes : array_like of float
        Mode angles per cell, e.g. :func:`ring_modes`; a scalar gives one mode.
    method : DelayMethod or str
        ``"exact"`` (default), ``"pade:K"`` or ``"taylor"``; without delays every treatment
        is exact.
    nodes : int, optional
        Chebyshev nodes of the spectral discretization (exact delays; see :func:`mode_roots`).

    Returns
    -------
    xarray.DataArray
        Complex, 1/s, dimension ``theta`` (coordinate: the mode angles, rad); ``attrs`` hold
        ``h``, ``a``, ``units``, ``delay_method``, the model and the arrangement. The
        translation root of ``theta = 0`` is removed; a mode without any root found is
        ``nan``. Of roots with the same real part (a conjugate pair at ``theta = 0`` or
        ``pi``) the one with the largest imaginary part is given. ``spectrum(...).real.max()``
        is the growth rate of :func:`rightmost_root`.

    Notes
    -----
    Without delays the modes' companion matrices are solved together (one batched
    eigenvalue call); with delays each mode goes through :func:`mode_roots`.

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement, LinearRing
    >>> ring = LinearRing(PlatoonModel("ovm"), Arrangement.uniform(1))
    >>> s = spectrum(ring, 22.0, 1.0, ring_modes(120))
    >>> s.dims, s.sizes["theta"], s.attrs["units"]
    (('theta',), 61, '1/s')
    >>> bool(s.real.max() > 0), bool(s.real.isel(theta=-1) < 0)   # a = 1 < 2 V'(22); theta = pi
    (True, True)
    """
    import xarray as xr

    method = DelayMethod.parse(method)
    theta = np.atleast_1d(np.asarray(modes, dtype=float))
    if theta.ndim != 1 or not np.all(np.isfinite(theta)):
        raise ValueError("modes must be a 1-D array of finite mode angles")
    delayed = ring.delayed
    if not delayed:
        roots = _undelayed_rightmost(ring, theta, float(h), float(a))
    else:
        roots = np.empty(theta.size, dtype=complex)
        for k, t in enumerate(theta):
            # count=4 refines the same candidates as rightmost_root's count=1; the extra roots
            # let _rightmost break a tie in the real part
            r = mode_roots(ring, float(t), h, a, method, count=4, nodes=nodes)
            roots[k] = _rightmost(r.roots)
    return xr.DataArray(
        roots, dims=("theta",), name="rightmost_root",
        coords={"theta": ("theta", theta, {"long_name": "mode angle per cell", "units": "rad"})},
        attrs={"long_name": "rightmost characteristic root of each mode", "units": "1/s",
               "h": float(h), "a": float(a), "delay_method": method.label,
               "model": ring.model.label, "arrangement": ring.arrangement.label})
