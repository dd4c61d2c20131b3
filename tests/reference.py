"""Independent reference computations for the tests (no code shared with the engine's
linearization): the nonlinear ring's accelerations written out directly, its Jacobian by
central differences, and stability by the eigenvalues of the full 2M x 2M system.

Below the first section: the same for delayed rings (Jacobians with respect to delayed states
by complex steps, a Chebyshev collocation of the whole ring's delay system), a robust scan of
the stable set of ``a``, and closed forms; used by ``tests/test_differential.py``."""

from __future__ import annotations

import numpy as np

from stability import Arrangement, PlatoonModel


def ring_accelerations(model: PlatoonModel, arrangement: Arrangement, M: int, L: float, a: float):
    """A function ``acc(x, v)`` of the whole ring (no delays), straight from the paper's laws."""
    laws = model.laws(arrangement) * (M // arrangement.size)
    f = model.base.numeric
    vals = model.values
    terms = [[(float(t.weight.subs(vals)), t.offset) for t in law.terms] for law in laws]

    def acc(x, v):
        out = np.zeros(M)
        for i, tl in enumerate(terms):
            for w, off in tl:
                j = (i + off) % M
                xj = x[j] + L * ((i + off) // M)
                g = abs(off)
                H = (xj - x[i]) / g if off > 0 else (x[i] - xj) / g
                DV = (v[j] - v[i]) / g if off > 0 else (v[i] - v[j]) / g
                out[i] += w * f(H, DV, v[i], a)
        return out

    return acc


def full_jacobian(model, arrangement, M, h, a, step=1e-6):
    """The 2M x 2M Jacobian of the ring at its uniform equilibrium, by central differences."""
    L = M * h
    acc = ring_accelerations(model, arrangement, M, L, a)
    x0 = h * np.arange(M)
    v0 = np.full(M, float(model.base.equilibrium_speed(h, a)))
    J = np.zeros((2 * M, 2 * M))
    J[:M, M:] = np.eye(M)
    for k in range(M):
        e = np.zeros(M)
        e[k] = step
        J[M:, k] = (acc(x0 + e, v0) - acc(x0 - e, v0)) / (2 * step)
        J[M:, M + k] = (acc(x0, v0 + e) - acc(x0, v0 - e)) / (2 * step)
    return J


class FullSystem:
    """The ring's full first-order system as a function of ``a`` (the OVM family is affine in a,
    so two finite-difference Jacobians give it exactly)."""

    def __init__(self, model, arrangement, M, h):
        self.J1 = full_jacobian(model, arrangement, M, h, 1.0)
        self.dJ = full_jacobian(model, arrangement, M, h, 2.0) - self.J1

    def growth_rate(self, a: float) -> float:
        """Largest real part of the eigenvalues, the translation root removed."""
        ev = np.linalg.eigvals(self.J1 + (a - 1.0) * self.dJ)
        ev = np.delete(ev, np.argmin(np.abs(ev)))
        return float(ev.real.max())


def stable_intervals_full(model, arrangement, M, h, a_max, samples=60, tol=1e-9):
    """Stable intervals of a in (0, a_max] from the full system: a scan, then bisection of
    every sign change of the growth rate (no monotonicity assumed)."""
    full = FullSystem(model, arrangement, M, h)
    grid = np.linspace(a_max / samples, a_max, samples)
    g = np.array([full.growth_rate(x) for x in grid])
    edges = []
    for k in np.flatnonzero(np.sign(g[:-1]) != np.sign(g[1:])):
        lo, hi = grid[k], grid[k + 1]
        glo = g[k]
        while hi - lo > tol * (1 + hi):
            mid = 0.5 * (lo + hi)
            gm = full.growth_rate(mid)
            if np.sign(gm) == np.sign(glo):
                lo, glo = mid, gm
            else:
                hi = mid
        edges.append(0.5 * (lo + hi))
    return grid, g, edges


# ---------------------------------------------------------------------------------------------
# Independent references for the differential tests (tests/test_differential.py).
#
# Nothing below reads the engine's linearization, its laws (``PlatoonModel.laws``) or its
# equilibrium: who follows whom is rebuilt from the paper's description (design.md, model notes
# 1-3 and 6), the nonlinear ring is written out from those laws, and its Jacobians (also with
# respect to delayed states) are taken by complex-step differentiation of the nonlinear law.
# Only the base law's SymPy expression (the model definition shared with the simulator) and the
# arrangement's list of platoons are read from the package.
# ---------------------------------------------------------------------------------------------

import math
from dataclasses import dataclass, field

import sympy as sp
from scipy.optimize import brentq


def platoon_terms(connection, arrangement, p=0.0, tau_f=0.0, tau_b=0.0):
    """Who follows whom in one cell, rebuilt from the paper (not from ``PlatoonModel.laws``).

    Parameters
    ----------
    connection : {"ovm", "none", "front", "twoway"}
    arrangement : Arrangement
        The cell, platoons listed front to back.
    p : float
        Smoothing factor (two-way connection only).
    tau_f, tau_b : float
        Forward and backward communication delays, s.

    Returns
    -------
    list of list of (float, int, float)
        For each cell vehicle, rear (index 0) to front: its terms ``(weight, offset, lag)``.
        ``offset`` is the ring offset of the other vehicle (``+k``: ``k`` ahead); the effective
        headway spans ``|offset|`` gaps; ``lag`` is the communication delay of the term.

    Notes
    -----
    An HDV, and a leader without connection, follow the vehicle directly ahead. A follower
    ``k`` gaps behind its leader reads ``(x_L - x_j) / k``. A connected leader follows the leader
    of the platoon ahead (``n_ahead`` gaps, delay ``tau_f``) if that platoon is a CAV platoon,
    else the HDV directly ahead (no delay); with two-way connection it also reads, with weight
    ``-p``, the leader of the CAV platoon behind (``n_own`` gaps, delay ``tau_b``), and its
    forward weight becomes ``1 + p``; a leader with an HDV behind has no backward term.
    """
    platoons = list(arrangement.platoons)[::-1]  # rear to front
    ahead_of = lambda i: platoons[(i + 1) % len(platoons)]
    behind_of = lambda i: platoons[(i - 1) % len(platoons)]
    out = []
    for i, pl in enumerate(platoons):
        if connection == "ovm" or not pl.cav:
            out.extend([[(1.0, 1, 0.0)]] * pl.size)
            continue
        for k in range(pl.size - 1, 0, -1):  # followers, rearmost first
            out.append([(1.0, k, 0.0)])
        ahead, behind = ahead_of(i), behind_of(i)
        if connection == "none":
            out.append([(1.0, 1, 0.0)])
            continue
        fwd = (ahead.size, tau_f) if ahead.cav else (1, 0.0)
        if connection == "twoway" and behind.cav:
            out.append([(1.0 + p, fwd[0], fwd[1]), (-p, -pl.size, tau_b)])
        else:
            out.append([(1.0, fwd[0], fwd[1])])
    return out


def _complex_law(base):
    """The base law ``f(H, DV, v, a)`` as a NumPy function that accepts complex arguments.

    The cosine OVF's clipping (SymPy ``Min``/``Max``) becomes NumPy ``minimum``/``maximum``,
    which order complex numbers by their real part first: away from the clipping points this is
    the analytic continuation complex-step differentiation needs.
    """
    from stability.symbols import a, dv, h, v

    return sp.lambdify((h, dv, v, a), base.law, "numpy")


@dataclass
class RingDDE:
    """The nonlinear ring of ``M`` vehicles as a delay system, written out from the laws.

    Every vehicle ``i`` obeys ``x_i''(t) = sum_k w_k f(H_k, dH_k/dt, v_i)`` where the whole
    effective headway of a term with communication delay ``tau_k`` is read at ``t - tau_k``
    (``delay_target="headway"``, the paper), and a reaction time ``tau_r`` delays the whole law,
    own speed included: the term reads its states at ``t - tau_k - tau_r`` and the own-speed
    argument at ``t - tau_r``.

    Parameters
    ----------
    model : PlatoonModel
    arrangement : Arrangement
    M : int
        Vehicles on the ring (a multiple of the cell size).
    h : float
        Equilibrium headway, m.

    Attributes
    ----------
    lags : list of float
        The distinct lags at which states are read, ``lags[0] == 0``.
    """

    model: object
    arrangement: object
    M: int
    h: float
    #: a heterogeneous ring (``stability.vehicles.VehicleRing`` of the whole ring): each vehicle
    #: its own law and sensitivity; ``scan`` says what the argument ``a`` sets
    vehicles: object = None
    scan: str = "a"
    lags: list = field(init=False)

    def __post_init__(self):
        m = self.model
        if m.delay_target != "headway":
            raise NotImplementedError("the reference implements delays on whole headways only")
        n = self.arrangement.size
        if self.M % n:
            raise ValueError(f"M={self.M} is not a multiple of the cell size {n}")
        p = m.p if m.connection == "twoway" else 0.0
        # the cell's terms with the links marked, then each vehicle's own delays put in
        cell = platoon_terms(m.connection, self.arrangement, p, "fwd", "bwd")
        own = (self.vehicles.delays(m) if self.vehicles is not None
               else np.tile([m.tau_f, m.tau_b, float(m.reaction_delay)], (self.M, 1)))
        link = {0.0: None, "fwd": 0, "bwd": 1}
        rows = []
        for c in range(self.M // n):
            for q, terms in enumerate(cell):
                i = c * n + q
                for w, off, mark in terms:
                    lag = 0.0 if link[mark] is None else own[i, link[mark]]
                    rows.append((i, w, off, lag + own[i, 2]))
        self.lags = sorted({0.0} | set(own[:, 2].tolist()) | {r[3] for r in rows})
        veh, w, off, lag = (np.array(x) for x in zip(*rows))
        self._veh, self._w, self._gaps = veh, w.astype(float), np.abs(off)
        self._tgt = (veh + off) % self.M
        self._sign = np.sign(off).astype(float)
        self._wrap = self.M * self.h * np.floor_divide(veh + off, self.M)  # ring length crossings
        self._lag_index = np.searchsorted(self.lags, lag)
        self._own_lag = np.searchsorted(self.lags, own[veh, 2])  # the own speed, at t - tau_r
        self._f = _complex_law(m.base)
        self._gaps0 = None
        if self.vehicles is not None:
            if self.vehicles.size != self.M:
                raise ValueError("the vehicles must be the whole ring")
            # each vehicle's own law (the package's SymPy expression, compiled here)
            self._laws = [_complex_law(law) for law in self.vehicles.laws]
            self._law_of_row = self.vehicles.law_of[veh]

    @property
    def delayed(self) -> bool:
        """Whether any state is read with a positive lag."""
        return len(self.lags) > 1

    def accelerations(self, X, V, a):
        """Accelerations of all vehicles from states at every lag.

        Parameters
        ----------
        X, V : ndarray, shape (len(lags), M, ...)
            Positions and speeds at ``t - lags[k]``; trailing axes are a batch.
        a : float
            Sensitivity.
        """
        l, i, j = self._lag_index, self._veh, self._tgt
        shape = (-1,) + (1,) * (X.ndim - 2)
        s, g = self._sign.reshape(shape), self._gaps.reshape(shape)
        H = s * (X[l, j] + self._wrap.reshape(shape) - X[l, i]) / g
        DV = s * (V[l, j] - V[l, i]) / g
        out = np.zeros((self.M,) + X.shape[2:], dtype=np.result_type(X, V))
        if self.vehicles is None:
            np.add.at(out, i, self._w.reshape(shape) * self._f(H, DV, V[self._own_lag, i], a))
            return out
        sens = self.vehicles.sensitivities(self.scan, a)[i].reshape(shape)
        vown = V[self._own_lag, i]
        f = np.zeros(H.shape, dtype=out.dtype)
        for L, law in enumerate(self._laws):
            rows = self._law_of_row == L
            f[rows] = law(H[rows], DV[rows], vown[rows], sens[rows])
        np.add.at(out, i, self._w.reshape(shape) * f)
        return out

    def steady_state(self, a: float):
        """Gaps (rear to front) and common speed with every acceleration zero and the gaps
        summing to ``M h``: the nonlinear ring's own equations, solved by ``scipy.optimize.root``
        from equal gaps (independent of the package's equilibrium solver)."""
        from scipy.optimize import root

        M, L = self.M, len(self.lags)
        if self.vehicles is None:
            return np.full(M, self.h), self.equilibrium_speed(a)

        sens = self.vehicles.sensitivities(self.scan, a)

        def residual(z):
            gaps, v0 = z[:M], z[M]
            x0 = np.concatenate(([0.0], np.cumsum(gaps)[:-1]))
            X0 = np.array([x0 - v0 * s for s in self.lags])
            acc = self.accelerations(X0, np.full((L, M), v0), a).real / sens  # each law in its own units
            return np.append(acc, gaps.sum() / M - self.h)

        def speed(q):  # each vehicle's own steady speed at the mean headway: the starting guess
            f = self._laws[self.vehicles.law_of[q]]
            g = lambda u: float(np.real(f(self.h, 0.0, u, sens[q])))
            hi = 1.0
            while g(hi) > 0 and hi < 1e6:
                hi *= 2
            return brentq(g, 0.0, hi) if g(0.0) > 0 else 0.0

        last = getattr(self, "_last_steady", None)
        if last is not None and np.max(np.abs(residual(last))) < 1e-10:  # still a steady state at this a
            return last[:M], float(last[M])
        v_start = float(np.mean([speed(q) for q in range(M)]))
        sol = root(residual, np.append(np.full(M, self.h), v_start), method="hybr", tol=1e-14)
        if np.max(np.abs(residual(sol.x))) > 1e-10:  # judged by the residual, not by the solver's flag
            raise RuntimeError(f"reference: no steady state ({sol.message})")
        self._last_steady = sol.x
        return sol.x[:M], float(sol.x[M])

    def equilibrium_speed(self, a: float) -> float:
        """Speed ``v`` with ``f(h, 0, v) = 0`` (bracketed root of the law itself)."""
        g = lambda u: float(np.real(self._f(self.h, 0.0, u, a)))
        if g(0.0) <= 0:
            return 0.0
        hi = 1.0
        while g(hi) > 0:
            hi *= 2
        return brentq(g, 0.0, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)

    def jacobians(self, a: float, step: float = 1e-30):
        """Linearization at the uniform steady state: one ``2M x 2M`` matrix per lag.

        The state is ``u = (x, v)``; ``u'(t) = sum_k B_k u(t - lags[k])``. Columns come from
        complex-step differentiation (``Im f(u + i s e_j) / s``), exact to rounding: no
        cancellation, whatever the size of ``V'`` near the ends of the headway range.

        Returns
        -------
        list of ndarray
            ``B_k`` for each lag; ``B_0`` includes ``x' = v``.
        """
        M, L = self.M, len(self.lags)
        gaps, v0 = self.steady_state(a)
        x0 = np.concatenate(([0.0], np.cumsum(gaps)[:-1]))
        # the steady motion seen at each lag: x_i(t - s) = x_i(t) - v0 s
        X0 = np.array([x0 - v0 * s for s in self.lags])
        V0 = np.full((L, M), v0)
        acc0 = self.accelerations(X0, V0, a)
        if np.max(np.abs(acc0)) > 1e-9 * (1 + abs(a) * (1 + v0)):
            raise RuntimeError(f"not a steady state: residual acceleration {np.max(np.abs(acc0)):g}")
        eye = 1j * step * np.eye(M)
        mats = []
        for k in range(L):
            B = np.zeros((2 * M, 2 * M))
            for part in (0, 1):
                Xp = np.repeat(X0[:, :, None], M, axis=2).astype(complex)
                Vp = np.repeat(V0[:, :, None], M, axis=2).astype(complex)
                (Xp if part == 0 else Vp)[k] += eye
                B[M:, part * M:(part + 1) * M] = self.accelerations(Xp, Vp, a).imag / step
            if k == 0:
                B[:M, M:] = np.eye(M)
            mats.append(B)
        return mats


def _deflate(A: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Remove a known eigenvector ``z`` with eigenvalue 0 (``A z = 0``) from ``A`` exactly.

    With the Householder reflection ``Q`` taking ``e_1`` to ``z/|z|``, ``Q A Q`` has a zero first
    column, so its trailing block carries every other eigenvalue. Used for the translation root
    (every vehicle shifted by the same distance), which is no instability.
    """
    z = z / np.linalg.norm(z)
    w = z.astype(complex if np.iscomplexobj(A) else float).copy()
    w[0] -= 1.0
    nw = np.linalg.norm(w)
    if nw == 0:
        return A[1:, 1:]
    w /= nw
    QA = A - 2.0 * np.outer(w, w @ A)
    QAQ = QA - 2.0 * np.outer(QA @ w, w)
    return QAQ[1:, 1:]


class DenseReference:
    """Growth rate of the undelayed ring from the dense eigenvalues of the full ``2M x 2M`` Jacobian.

    Parameters
    ----------
    model, arrangement, M, h
        As for :class:`RingDDE`; no state may be delayed.

    Notes
    -----
    The translation root is removed by exact deflation of its known eigenvector
    ``(1, ..., 1, 0, ..., 0)`` (:func:`_deflate`) rather than by dropping the eigenvalue nearest
    0: for large ``M`` the longest waves also have eigenvalues close to 0.
    """

    kind = "dense"
    #: growth rates below this fraction of the spectral radius are rounding (see
    #: :func:`scan_stable_set`; the observed spread under permutations is about 1e-15)
    noise_rel = 1e-12

    def __init__(self, model, arrangement, M, h, vehicles=None, scan="a"):
        self.ring = RingDDE(model, arrangement, M, h, vehicles, scan)
        if self.ring.delayed:
            raise ValueError("states are delayed: use SpectralReference")
        self.M = M

    def matrix(self, a: float) -> np.ndarray:
        """The full Jacobian at sensitivity ``a``."""
        return self.ring.jacobians(a)[0]

    def size(self, a: float = 1.0) -> int:
        """Rows of the matrix whose eigenvalues are computed."""
        return 2 * self.M

    def deflated(self, a: float) -> np.ndarray:
        """The Jacobian with the translation root deflated."""
        return _deflate(self.matrix(a), np.r_[np.ones(self.M), np.zeros(self.M)])

    def eigenvalues(self, a: float) -> np.ndarray:
        """Every eigenvalue but the translation root."""
        return np.linalg.eigvals(self.deflated(a))

    def scale_of(self, ev: np.ndarray) -> float:
        """The spectral radius."""
        return max(float(np.abs(ev).max()), 1e-300)

    def growth_rate(self, a: float) -> tuple[float, float]:
        """``(max Re lambda, scale)``; ``scale`` is the spectral radius, the unit of the
        rounding error of the eigenvalues (see :func:`scan_stable_set`)."""
        ev = self.eigenvalues(a)
        return float(ev.real.max()), self.scale_of(ev)


def _chebyshev(N: int):
    """Chebyshev extremal points ``cos(k pi / N)``, differentiation matrix, barycentric weights."""
    k = np.arange(N + 1)
    x = np.cos(np.pi * k / N)
    c = np.where((k == 0) | (k == N), 2.0, 1.0) * (-1.0) ** k
    X = x[:, None] - x[None, :]
    D = np.outer(c, 1.0 / c) / (X + np.eye(N + 1))
    D -= np.diag(D.sum(axis=1))  # negative-sum trick: rows annihilate constants
    w = (-1.0) ** k * np.where((k == 0) | (k == N), 0.5, 1.0)
    return x, D, w


def _lagrange(t: float, x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The Lagrange basis on the nodes ``x`` evaluated at ``t`` (barycentric formula)."""
    d = t - x
    if np.any(d == 0):
        return (d == 0).astype(float)
    q = w / d
    return q / q.sum()


def collocated_generator(mats, lags, nodes: int):
    """Chebyshev collocation of the generator of ``u'(t) = sum_k B_k u(t - lags[k])``.

    Parameters
    ----------
    mats : list of ndarray, shape (d, d)
        ``B_k``; ``lags[0]`` must be 0.
    lags : list of float
    nodes : int
        Degree ``N`` of the collocation polynomial on ``[-tau, 0]``, ``tau = max(lags)``.

    Returns
    -------
    A : ndarray
        The generator on ``(u(0), u_S(theta_1), ..., u_S(theta_N))``, ``d + N |S|`` rows.
    S : ndarray of int
        The components with a history (read at a positive lag by some ``B_k``).
    """
    d, N, tau = mats[0].shape[0], int(nodes), float(max(lags))
    x, D, w = _chebyshev(N)
    S = np.flatnonzero(np.any([np.any(B != 0, axis=0) for B in mats[1:]], axis=0))
    s = S.size
    A = np.zeros((d + N * s, d + N * s), dtype=np.result_type(*mats))
    A[:d, :d] = mats[0]
    # present rows: a delayed value is the Lagrange interpolant through the nodes; node 0 is
    # the present state u(0)[S], nodes 1..N are the history unknowns
    for lag, B in zip(lags[1:], mats[1:]):
        ell = _lagrange(1.0 - 2.0 * lag / tau, x, w)
        BS = B[:, S]
        A[:d, S] += ell[0] * BS
        for j in range(1, N + 1):
            A[:d, d + (j - 1) * s:d + j * s] += ell[j] * BS
    # history rows: the derivative of the interpolant (d/dtheta = (2/tau) d/dx)
    D = D * (2.0 / tau)
    eye = np.eye(s)
    for i in range(1, N + 1):
        r = slice(d + (i - 1) * s, d + i * s)
        A[r, S] = D[i, 0] * eye
        A[r, d:] = np.kron(D[i, 1:][None, :], eye)
    return A, S


class SpectralReference:
    """Growth rate of the delayed ring from a Chebyshev collocation of the WHOLE ring's generator.

    The linear delay system ``u'(t) = sum_k B_k u(t - lags[k])`` of all ``2M`` states (not one
    Fourier mode) generates a semigroup on histories over ``[-tau, 0]``; following Breda, Maset
    & Vermiglio (SIAM J. Sci. Comput. 27, 2005) its generator is collocated at the ``N + 1``
    Chebyshev points of ``[-tau, 0]`` and the rightmost eigenvalues of the resulting matrix
    converge spectrally to the rightmost characteristic roots.

    Parameters
    ----------
    model, arrangement, M, h
        As for :class:`RingDDE`.
    nodes : int
        Degree ``N`` of the collocation polynomial.

    Notes
    -----
    Only states that are ever read with a positive lag (the columns of some ``B_k``, ``k > 0``)
    carry a history; the others enter through their present value only. This is the same
    generator restricted to an equivalent state space (exact, not an approximation) and keeps
    the matrix at ``2M + N |S|`` rows instead of ``2M (N + 1)``. The translation root (the
    constant history ``x = 1``) is deflated exactly, as in :class:`DenseReference`.
    """

    kind = "spectral"
    #: the collocated generator is far from normal: its rounding is larger (observed up to
    #: about 1e-11 of the resolved spectral radius where tiny roots cluster near 0)
    noise_rel = 1e-9

    def __init__(self, model, arrangement, M, h, nodes: int = 20, vehicles=None, scan="a"):
        self.ring = RingDDE(model, arrangement, M, h, vehicles, scan)
        if not self.ring.delayed:
            raise ValueError("no state is delayed: use DenseReference")
        self.M, self.nodes = M, int(nodes)
        self.tau = max(self.ring.lags)

    def size(self, a: float = 1.0) -> int:
        """Rows of the discretized generator."""
        return self.matrix(a).shape[0]

    def matrix(self, a: float) -> np.ndarray:
        """The collocated generator at sensitivity ``a``."""
        A, self._S = collocated_generator(self.ring.jacobians(a), self.ring.lags, self.nodes)
        return A

    def deflated(self, a: float) -> np.ndarray:
        """The collocated generator with the translation root deflated."""
        A = self.matrix(a)
        S, d = self._S, 2 * self.M
        z = np.zeros(A.shape[0])
        z[:self.M] = 1.0  # constant history of positions: a rigid shift of the ring
        z[d:] = np.tile(np.where(S < self.M, 1.0, 0.0), self.nodes)
        return _deflate(A, z)

    def eigenvalues(self, a: float) -> np.ndarray:
        """Eigenvalues of the collocated generator, the translation root removed."""
        return np.linalg.eigvals(self.deflated(a))

    def scale_of(self, ev: np.ndarray) -> float:
        """Spectral radius over the resolved eigenvalues ``|lambda| tau < N`` (the far,
        unresolved ones are artefacts of the discretization)."""
        near = np.abs(ev) * self.tau < self.nodes
        return max(float(np.abs(ev[near] if near.any() else ev).max()), 1e-300)

    def growth_rate(self, a: float) -> tuple[float, float]:
        """``(max Re lambda, scale)``; ``scale`` as for :meth:`DenseReference.growth_rate`,
        over the resolved eigenvalues (:meth:`scale_of`)."""
        ev = self.eigenvalues(a)
        return float(ev.real.max()), self.scale_of(ev)


def rate_and_noise(ref, a: float, seed: int = 0) -> tuple[float, float]:
    """Growth rate at ``a`` and an estimate of its rounding error.

    The eigenvalues are computed twice, of the deflated matrix and of a random symmetric
    permutation of it (the same spectrum, different rounding); the noise estimate is ten times
    their difference in growth rate, plus ``1e-13`` of the spectral radius.

    Parameters
    ----------
    ref : DenseReference or SpectralReference
    a : float
    seed : int
        Of the permutation.
    """
    A = ref.deflated(a)
    perm = np.random.default_rng(seed).permutation(A.shape[0])
    ev = np.linalg.eigvals(A)
    g1, g2 = ev.real.max(), np.linalg.eigvals(A[np.ix_(perm, perm)]).real.max()
    return float(g1), float(10 * abs(g1 - g2) + 1e-13 * ref.scale_of(ev))


@dataclass
class ScanResult:
    """The stable set of ``a`` found by :func:`scan_stable_set`.

    Attributes
    ----------
    grid, rates, scales : ndarray
        Scanned sensitivities, growth rates and eigenvalue scales there.
    boundaries : list of float
        Every sign change of the growth rate, refined by bracketing.
    intervals : list of (float, float or None)
        Stable intervals in ``(0, a_max]``; ``None`` upper end: stable up to ``a_max``. A lower
        end ``0.0`` means stable down to the bottom of the grid, ``a_floor``.
    a_floor : float
        Smallest scanned ``a``: boundaries below it are not resolved.
    rtol : float
        Relative accuracy of the boundaries (bracket width).
    """

    grid: np.ndarray
    rates: np.ndarray
    scales: np.ndarray
    boundaries: list
    intervals: list
    a_floor: float
    a_max: float
    rtol: float
    evaluations: int = 0
    noise_rel: float = 1e-9

    def decided(self, k: int) -> bool:
        """Whether the sign of ``rates[k]`` is beyond rounding: ``|rate| > noise_rel * scale``."""
        return abs(self.rates[k]) > self.noise_rel * self.scales[k]

    def stable_at(self, a: float) -> bool:
        """Whether ``a`` lies in one of the stable intervals."""
        return any(lo < a and (hi is None or a < hi) for lo, hi in self.intervals)


def scan_grid(a_max: float, scale: float, fine: int = 25, coarse: int = 6, linear: int = 16):
    """Sensitivities to scan in ``(0, a_max]``.

    Boundaries of the undelayed OVM family scale exactly like ``V'(h)`` (``a / V'`` is the only
    parameter once time is measured in units of ``1/V'``), so the grid is geometric around
    ``scale = V'``: ``fine`` points per decade over ``[1e-2, 1e2] scale``, ``coarse`` per decade
    from ``1e-3 scale`` to ``a_max``, merged with ``linear`` evenly spaced points.
    """
    lo = min(1e-3 * scale, 1e-3 * a_max)
    parts = [np.linspace(a_max / linear, a_max, linear)]
    dec = np.log10(a_max / lo)
    parts.append(np.geomspace(lo, a_max, max(2, int(np.ceil(coarse * dec)) + 1)))
    f_lo, f_hi = max(1e-2 * scale, lo), min(1e2 * scale, a_max)
    if f_hi > f_lo:
        parts.append(np.geomspace(f_lo, f_hi, max(2, int(np.ceil(fine * np.log10(f_hi / f_lo))) + 1)))
    grid = np.unique(np.concatenate(parts))
    return grid[(grid > 0) & (grid <= a_max)]


def scan_stable_set(growth_rate, a_max: float, scale: float, rtol: float = 1e-10,
                    grid: np.ndarray | None = None, **grid_kw) -> ScanResult:
    """Stable intervals of ``a`` from a growth-rate function: a scan, then every sign change refined.

    Parameters
    ----------
    growth_rate : callable
        ``a -> (max Re lambda, scale)``.
    a_max : float
    scale : float
        Typical size of a boundary (``V'(h)``), for :func:`scan_grid`.
    rtol : float
        Relative width to which each sign change is bracketed (Brent's method).
    grid : ndarray, optional
        Overrides :func:`scan_grid`.

    Notes
    -----
    Nothing is assumed about monotonicity: the stable set may be several intervals. A point is
    stable when the growth rate is ``<= 0``; the refinement brackets where that verdict flips.
    Where ``|rate|`` dips towards 0 without changing sign, the scan is refined (a narrow window
    may hide there). Only the SIGN at scan points is compared with the engine, and only where
    ``|rate| > noise_rel * scale`` (:meth:`ScanResult.decided`; ``noise_rel`` is set by the
    caller from the reference's kind): the eigenvalues of a dense non-symmetric matrix carry
    rounding errors of order ``eps`` times its spectral radius, amplified by non-normality, and
    real parts within that band are undecided. How well a boundary itself is resolved is
    measured separately (:func:`rate_and_noise`).
    """
    grid = scan_grid(a_max, scale, **grid_kw) if grid is None else np.asarray(grid, float)
    res = [growth_rate(float(x)) for x in grid]
    rates = np.array([r[0] for r in res])
    scales = np.array([r[1] for r in res])
    count = [grid.size]
    # a pronounced dip of |rate| towards 0 without a sign change may hide a narrow window:
    # sample it more finely (twice at most)
    for _ in range(2):
        r = np.abs(rates)
        same = (np.sign(rates[:-2]) == np.sign(rates[1:-1])) & (np.sign(rates[1:-1]) == np.sign(rates[2:]))
        dip = np.flatnonzero(same & (r[1:-1] < 0.5 * np.minimum(r[:-2], r[2:]))) + 1
        if dip.size == 0:
            break
        new = np.unique(np.concatenate([np.sqrt(grid[dip - 1] * grid[dip]), np.sqrt(grid[dip] * grid[dip + 1])]))
        extra = [growth_rate(float(x)) for x in new]
        count[0] += new.size
        grid = np.concatenate([grid, new])
        rates = np.concatenate([rates, [e[0] for e in extra]])
        scales = np.concatenate([scales, [e[1] for e in extra]])
        order = np.argsort(grid)
        grid, rates, scales = grid[order], rates[order], scales[order]

    def g(x):
        count[0] += 1
        return growth_rate(x)[0]

    unstable = rates > 0
    boundaries = []
    for k in np.flatnonzero(unstable[:-1] != unstable[1:]):
        lo, hi = grid[k], grid[k + 1]
        if rates[k] == 0.0 or rates[k + 1] == 0.0:  # a grid point exactly on the boundary
            boundaries.append(float(lo if rates[k] == 0.0 else hi))
            continue
        boundaries.append(float(brentq(g, lo, hi, xtol=1e-300, rtol=max(rtol, 4e-16), maxiter=200)))
    edges = [0.0] + boundaries + [a_max]
    intervals = []
    for k in range(len(edges) - 1):
        inside = (grid > edges[k]) & (grid < edges[k + 1])
        if not inside.any():  # no scan point strictly inside: take the verdict next to it
            inside = np.zeros(grid.size, dtype=bool)
            inside[min(np.searchsorted(grid, edges[k]), grid.size - 1)] = True
        if not np.all(rates[inside] <= 0):
            continue
        lo, hi = edges[k], edges[k + 1]
        if intervals and intervals[-1][1] == lo:
            lo = intervals.pop()[0]
        intervals.append((lo, hi))
    if intervals and intervals[-1][1] == a_max:
        intervals[-1] = (intervals[-1][0], None)
    return ScanResult(grid, rates, scales, boundaries, intervals, float(grid[0]), float(a_max), rtol,
                      count[0])


def reference_stable_set(model, arrangement, M, h, a_max, nodes: int = 20, vehicles=None, scan="a", **scan_kw):
    """The stable intervals of ``a`` of a finite ring from the full, unreduced system.

    Dense eigenvalues of the ``2M x 2M`` Jacobian when no state is delayed (a communication
    delay on a model without connection acts on nothing), the Chebyshev collocation of the
    whole ring's delay system otherwise.

    Returns
    -------
    ScanResult
        With an extra attribute ``reference``, the :class:`DenseReference` or
        :class:`SpectralReference` used.
    """
    ring = RingDDE(model, arrangement, M, h, vehicles, scan)
    ref = (SpectralReference(model, arrangement, M, h, nodes, vehicles, scan) if ring.delayed
           else DenseReference(model, arrangement, M, h, vehicles, scan))
    scale = float(model.base.slope(h)) if model.base.ovf is not None else 1.0
    out = scan_stable_set(ref.growth_rate, a_max, scale, **scan_kw)
    out.reference, out.noise_rel = ref, ref.noise_rel
    return out


def ovm_ring_critical(slope: float, M: int) -> float:
    """Closed form for a ring of ``M`` OVM vehicles: stable iff ``a > 2 V' cos^2(pi / M)``.

    Mode ``k`` has ``lambda^2 + a lambda - a V' (e^{i theta} - 1) = 0`` with
    ``theta = 2 pi k / M``; it is stable iff ``a > 2 V' cos^2(theta / 2)``, and the longest wave
    (``k = 1``) decides.
    """
    return 2.0 * slope * math.cos(math.pi / M) ** 2


def theorem1_critical(slope: float, N: int) -> float:
    """Theorem 1 (no connection, identical platoons of ``N``, continuum): ``2 N V' / ((N-1)^2 + 1)``."""
    return 2.0 * N * slope / ((N - 1) ** 2 + 1)
