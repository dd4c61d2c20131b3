"""The characteristic function of a platoon ring in O(M) operations: a cyclic chain of platoons.

Every law of :mod:`stability.platoon` couples a vehicle to few others: a platoon follower to
its own leader only; a leader (or an HDV) to the vehicle directly ahead (the tail of the platoon
ahead), to the leader ahead (front connection) and to the leader behind (two-way connection).
So the mode matrix ``P(lambda)`` of a cell of ``n`` vehicles in ``U`` platoons has a structure
that a dense determinant ignores:

1. **Followers.** Their rows hold the diagonal and the own leader's column only, so they are
   eliminated exactly (a Schur complement with a diagonal block): each contributes its
   diagonal entry to the determinant, and the follower at the tail of a platoon passes the
   coupling of the leader behind it on to its own leader.
2. **Leaders.** What remains is a cyclic tridiagonal ``U x U`` matrix ``R`` (diagonal ``d_p``,
   ``u_p`` to the platoon ahead, ``w_p`` to the platoon behind), whose determinant is a
   product of ``2 x 2`` transfer matrices::

       det R = tr(T_{U-1} ... T_0) + (-1)^(U+1) (prod u_p + prod w_p),
       T_p = [[d_p, -w_p u_{p-1}], [1, 0]].

   Without a backward coupling (``w = 0``) this is the product formula
   ``prod d_p - (-prod u_p)`` of the no-connection ring (``docs/findings.md``).

The products are kept as a mantissa and a logarithmic scale, so rings of thousands of
vehicles neither overflow nor underflow; :meth:`ChainDeterminant.evaluate` returns
``log det P`` (any branch of the imaginary part). Rings with fewer than three platoons per
cell have no such chain: :meth:`ChainDeterminant.build` returns ``None`` and the dense
determinant serves.

Examples
--------
>>> import numpy as np
>>> from stability import PlatoonModel, LinearRing
>>> from stability.arrangement import parse_arrangement
>>> ring = LinearRing(PlatoonModel("twoway", delay=0.5), parse_arrangement("3,1,2,1,4"))
>>> chain = ChainDeterminant.build(ring.laws)
>>> lam = np.array([0.3 + 1.1j])
>>> pv = ring.partial_values(22.0, 0.8)
>>> dense = np.linalg.det(ring.mode_matrix(lam, 0.4, 22.0, 0.8))
>>> fast = np.exp(ring.log_characteristic(lam, 0.4, "exact", pv))
>>> bool(np.allclose(fast, dense, rtol=1e-12))
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

if TYPE_CHECKING:
    from .platoon import VehicleLaw

__all__ = ["ChainDeterminant", "common_scale"]


def common_scale(log_values: np.ndarray) -> np.ndarray:
    """The largest finite real part of ``log_values`` along the first axis (0 where none is
    finite): a scale on which ``exp(log_values - scale)`` neither overflows nor turns an exact
    zero (``-inf``) into ``nan``, for finite differences of ``det P``."""
    re = np.where(np.isfinite(log_values.real), log_values.real, -np.inf)
    top = re.max(axis=0)
    return np.where(np.isfinite(top), top, 0.0)


@dataclass(frozen=True, eq=False)
class ChainDeterminant:
    """Where each entry of a cell's mode matrix sits in the chain of platoons.

    Build it with :meth:`build` from the laws of one cell; :meth:`slots` maps couplings
    ``(row, col)`` to the chain's entries, and :meth:`evaluate` evaluates the determinant.

    Attributes
    ----------
    n : int
        Vehicles in the cell.
    leader : ndarray of int, shape (U,)
        Cell index of each platoon's leader, rear platoon first (an HDV is its own leader).
    tail : ndarray of int, shape (U,)
        Cell index of the vehicle directly ahead of each leader (the tail of the platoon
        ahead), or ``-1`` when that is the leader ahead itself (a platoon of one).
    follower : ndarray of bool, shape (n,)
        Platoon followers.
    """

    n: int
    leader: np.ndarray
    tail: np.ndarray
    follower: np.ndarray

    @classmethod
    def build(cls, laws: tuple[VehicleLaw, ...]) -> ChainDeterminant | None:
        """The chain of a cell with these laws (rear to front), or ``None`` when the cell holds
        fewer than three platoons (the leaders ahead and behind coincide: no chain)."""
        n = len(laws)
        follower = np.array([law.role == "follower" for law in laws])
        leaders = np.flatnonzero(~follower)
        U = leaders.size
        if U < 3:
            return None
        for q in np.flatnonzero(follower):  # a follower reads its own leader, nothing else
            (term,) = laws[q].terms
            if q + term.offset not in leaders or q + term.offset != leaders[np.searchsorted(leaders, q)]:
                return None
        ahead_start = (np.roll(leaders, 1) + 1) % n  # first vehicle of each platoon, rear first
        tail = np.roll(ahead_start, -1)
        tail = np.where(follower[tail], tail, -1)
        return cls(n, leaders.astype(np.int64), tail.astype(np.int64), follower)

    def slots(self, row: np.ndarray, col: np.ndarray) -> np.ndarray:
        """The chain entry each coupling ``(row, col)`` of the mode matrix adds to.

        Slots ``[0, n)`` are the diagonal, ``[n, 2n)`` a follower's own leader,
        ``[2n + p]`` leader ``p`` to the tail ahead, ``[2n + U + p]`` to the leader ahead, and
        ``[2n + 2U + p]`` to the leader behind.

        Raises
        ------
        ValueError
            For a coupling the chain has no place for (a structure this module does not know).
        """
        n, U = self.n, self.leader.size
        unit = np.full(n, -1)
        unit[self.leader] = np.arange(U)
        out = np.empty(row.size, dtype=np.int64)
        for e, (i, j) in enumerate(zip(row.tolist(), col.tolist())):
            p = unit[i]
            if i == j:
                out[e] = i
            elif self.follower[i]:
                out[e] = n + i
            elif j == self.tail[p]:
                out[e] = 2 * n + p
            elif j == self.leader[(p + 1) % U]:
                out[e] = 2 * n + U + p
            elif j == self.leader[(p - 1) % U]:
                out[e] = 2 * n + 2 * U + p
            else:
                raise ValueError(f"internal: coupling ({i}, {j}) does not fit the platoon chain")
        return out

    @property
    def factor_count(self) -> int:
        """Number of phases :meth:`evaluate` returns per point."""
        return self.n + 3 * self.leader.size + 4

    @property
    def free(self) -> np.ndarray:
        """Followers that no leader reads (their diagonal entry is a factor of ``det P``)."""
        out = self.follower.copy()
        out[self.tail[self.tail >= 0]] = False
        return out

    def evaluate(self, lam: np.ndarray, row_of: np.ndarray, coefficient: np.ndarray, slot: np.ndarray,
                 lag: np.ndarray, order: np.ndarray, delay: np.ndarray, reaction: np.ndarray,
                 sigma: np.ndarray | None = None,
                 deflate: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``log det P`` at points ``lam``, with the phases of its factors.

        ``det P = (-1)^(U+1) prod_f s_f prod_p u_p (mu_1 - 1)(mu_2 - 1)``: the free followers'
        diagonal entries ``s_f``, the couplings ``u_p`` of each platoon to the one ahead, and the
        Floquet multipliers ``mu_1`` (the larger) and ``mu_2`` of the chain's transfer matrices
        ``[[-d_p/u_p, -w_p/u_p], [1, 0]]``. The ratios of the periodic solution of ``mu_1``
        are ``rho_{p+1} = -(d_p / u_p) kappa_p`` with ``kappa_p = 1 + w_p / (d_p rho_p)``, so
        ``mu_1 = prod_p (-d_p / u_p) kappa_p`` and ``mu_2 = prod_p (w_p / u_p) / mu_1``, where
        ``d_p`` is the leader's diagonal entry times that of the tail ahead. Each of these
        factors is a low-degree function of ``lambda`` and the partials (``kappa_p`` stays near 1
        while the backward couplings are weak), so :meth:`steps` can follow
        ``arg det P`` factor by factor, however many times the whole product winds.

        Parameters
        ----------
        lam : ndarray of complex, shape (N,)
        row_of : ndarray of int, shape (N,)
            Which row of ``coefficient`` each point uses.
        coefficient : ndarray of complex, shape (rows, couplings) or (rows, D, couplings)
            Each coupling's coefficient, times ``exp(i theta shift)``; or its coefficients as a
            polynomial of degree ``D - 1`` in ``sigma`` (lowest power first).
        slot, lag, order : ndarray of int, shape (couplings,)
            :meth:`slots`; index into ``delay``'s columns; 0 for a position, 1 for a speed.
        delay : ndarray of complex, shape (N, lags)
            The delay factors of the distinct communication lags at every point.
        reaction : ndarray of complex, shape (N,)
            The reaction-time factor at every point.
        sigma : ndarray, shape (N,), optional
            Where a polynomial ``coefficient`` is evaluated, per point.
        deflate : bool
            ``log(det P / lambda)`` instead (the translation root of mode 0 removed), with
            ``arg(1 / lambda)`` as one more phase.

        Returns
        -------
        log_det : ndarray of complex, shape (N,)
            ``log det P`` (real part ``-inf`` at a zero).
        phases : ndarray, shape (N, factor_count + deflate)
            ``arg s_i`` of every vehicle's diagonal entry, ``arg u_p``, ``arg w_p``,
            ``arg kappa_p``, then ``arg(mu_1 - 1)``, ``arg(1 - 1/mu_1)``, ``arg(mu_2 - 1)``,
            ``arg(1 - 1/mu_2)`` (to 1e-8 rad: they only feed :meth:`steps`).
        moduli : ndarray, shape (N, 2)
            ``|mu_1|`` and ``|mu_2|`` (``inf`` where they do not fit a double).
        """
        coef = np.asarray(coefficient, dtype=np.complex128)
        if coef.ndim == 2:
            coef = coef[:, None, :]
        sig = np.zeros(len(lam)) if sigma is None else np.asarray(sigma, dtype=float)
        return _evaluate(np.ascontiguousarray(lam, dtype=np.complex128), np.ascontiguousarray(row_of, dtype=np.int64),
                         np.ascontiguousarray(coef), np.ascontiguousarray(sig), slot, lag, order,
                         np.ascontiguousarray(delay, dtype=np.complex128),
                         np.ascontiguousarray(reaction, dtype=np.complex128),
                         self.n, self.leader, self.tail, self.free, bool(deflate))

    def steps(self, phases: np.ndarray, moduli: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Change of ``arg det P`` between consecutive points along the middle axis, factor by
        factor, and whether some factor turned by more than ``pi/4`` there (the step is then not
        trusted: subdivide).

        ``phases`` of shape ``(R, P, factor_count [+ 1])`` and ``moduli`` of shape ``(R, P, 2)``
        as :meth:`evaluate` returns them (a last deflation column counts as one more factor),
        in any memory layout (a transposed view is not copied); results of shape ``(R, P - 1)``.
        ``arg(mu - 1)`` is followed directly while ``|mu| < 1`` at both ends (it stays within
        ``pi/2`` of ``pi``), else as ``arg mu + arg(1 - 1/mu)`` with ``arg mu`` as a sum.
        """
        is_leader = np.zeros(self.n, dtype=np.bool_)
        is_leader[self.leader] = True
        is_tail = np.zeros(self.n, dtype=np.bool_)
        is_tail[self.tail[self.tail >= 0]] = True
        return _phase_steps(phases, moduli, self.n, self.leader.size, self.free, is_leader, is_tail)



@njit(cache=True)
def _clog(z):  # pragma: no cover - compiled
    """``log z`` of a complex number (``-inf`` at 0)."""
    if z == 0:
        return complex(-np.inf, 0.0)
    return complex(math.log(abs(z)), math.atan2(z.imag, z.real))


#: Odd polynomial ``atan(t) ~ t sum_k c_k t^(2k)`` on ``[0, 1]``: the least-squares fit of degree
#: 17 on Chebyshev points, max error 6.3e-9 rad (``tests/test_chain.py`` checks it).
_ATAN = (0.999999905544559, -0.33332657845603464, 0.1998653737422673, -0.14164332554424863,
         0.10507316738367566, -0.07247944322361616, 0.03989948568639873, -0.014458651152701112,
         0.0024682350225119286)


@njit(cache=True)
def _arg(z):  # pragma: no cover - compiled
    """``arg z`` to 1e-8 rad at a third of ``atan2``'s cost: the phases only feed phase steps
    (winding numbers and the pi/4 test; a small continuous error cancels around a closed loop),
    ``log det P`` itself is exact."""
    x, y = z.real, z.imag
    ax, ay = abs(x), abs(y)
    big = max(ax, ay)
    if big == 0.0:
        return 0.0
    t = min(ax, ay) / big
    t2 = t * t
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = _ATAN
    a = t * (c0 + t2 * (c1 + t2 * (c2 + t2 * (c3 + t2 * (c4 + t2 * (c5 + t2 * (c6 + t2 * (c7 + t2 * c8))))))))
    if ay > ax:
        a = 0.5 * math.pi - a
    if x < 0.0:
        a = math.pi - a
    return -a if y < 0.0 else a


@njit(cache=True)
def _times(m, e, z):  # pragma: no cover - compiled
    """``(m z, e)`` renormalised: a running product ``m 2^e`` that neither overflows nor
    underflows (one logarithm at the end instead of one per factor)."""
    m = m * z
    size = abs(m.real) + abs(m.imag)
    if size > 1e150 or 0.0 < size < 1e-150:
        k = math.frexp(size)[1]
        m = complex(math.ldexp(m.real, -k), math.ldexp(m.imag, -k))
        e += k
    return m, e


@njit(cache=True)
def _log_product(m, e):  # pragma: no cover - compiled
    """``log(m 2^e)``."""
    return _clog(m) + e * math.log(2.0)


@njit(cache=True)
def _evaluate(lam, row_of, coef, sigma, slot, lag, order, delay, reaction, n, leader, tail,  # pragma: no cover
              free, deflate):
    """``log det P``, the factors' phases and the Floquet moduli at every point (one thread:
    OpenMP threads spin where other processes share the cores, measured 5x slower)."""
    N = lam.shape[0]
    U = leader.shape[0]
    F = n + 3 * U + 4
    D = coef.shape[1]
    logdet = np.empty(N, dtype=np.complex128)
    phases = np.empty((N, F + deflate))
    moduli = np.empty((N, 2))
    s = np.empty(2 * n + 3 * U, dtype=np.complex128)  # scratch
    d = np.empty(U, dtype=np.complex128)
    u = np.empty(U, dtype=np.complex128)
    w = np.empty(U, dtype=np.complex128)
    cf = np.empty(coef.shape[2], dtype=np.complex128)
    for k in range(N):
        r = row_of[k]
        cf[:] = coef[r, D - 1]
        for m in range(D - 2, -1, -1):  # Horner in sigma
            for e in range(cf.shape[0]):
                cf[e] = cf[e] * sigma[k] + coef[r, m, e]
        logdet[k] = _point(lam[k], cf, slot, lag, order, delay[k], reaction[k], n, leader,
                           tail, free, s, d, u, w, phases[k], moduli[k])
        if deflate:  # det P / lambda
            logdet[k] -= _clog(lam[k])
            phases[k, F] = -_arg(lam[k])
    return logdet, phases, moduli


@njit(cache=True)
def _point(L, coef, slot, lag, order, delay, reaction, n, leader, tail, free, s, d, u, w, ph, mod):  # pragma: no cover
    """``log det P`` at one point; the factors' phases into ``ph``, ``|mu_1|, |mu_2|`` into ``mod``."""
    U = leader.shape[0]
    s[:] = 0.0
    for e in range(coef.shape[0]):
        val = coef[e] * delay[lag[e]]
        if order[e] == 1:
            val *= L
        s[slot[e]] -= val
    for i in range(2 * n + 3 * U):  # P = lambda^2 I - E_r (couplings)
        s[i] *= reaction
    for i in range(n):
        s[i] += L * L
    total = complex(0.0, math.pi) if U % 2 == 0 else complex(0.0, 0.0)  # (-1)^(U+1)
    mt, et = 1.0 + 0j, 0  # the product of the free followers' entries and the u_p
    for i in range(n):
        ph[i] = _arg(s[i])
        if free[i]:
            mt, et = _times(mt, et, s[i])
    j = n
    # the reduced cyclic tridiagonal matrix, row p multiplied by the tail's diagonal
    for p in range(U):
        Lp = leader[p]
        t = tail[p]
        if t >= 0:
            At = s[t]
            d[p] = s[Lp] * At
            u[p] = s[2 * n + U + p] * At - s[2 * n + p] * s[n + t]
            w[p] = s[2 * n + 2 * U + p] * At
        else:
            d[p] = s[Lp]
            u[p] = s[2 * n + U + p] + s[2 * n + p]
            w[p] = s[2 * n + 2 * U + p]
    for p in range(U):
        if u[p] == 0:  # no transfer matrix at this point (measure zero): a step across it is not trusted
            ph[:] = np.nan
            mod[:] = np.nan
            return complex(np.nan, np.nan)
    mwu, ewu = 1.0 + 0j, 0  # prod (w_p / u_p) = det of the monodromy matrix
    has_w = True
    for p in range(U):
        ph[j + p] = _arg(u[p])
        mt, et = _times(mt, et, u[p])
        if w[p] == 0:
            has_w = False
            ph[j + U + p] = 0.0
        else:
            ph[j + U + p] = _arg(w[p])
            mwu, ewu = _times(mwu, ewu, w[p] / u[p])
    total += _log_product(mt, et)
    log_wu = _log_product(mwu, ewu) if has_w else complex(0.0, 0.0)
    # monodromy M = A_{U-1} ... A_0, A_p = [[-d_p/u_p, -w_p/u_p], [1, 0]], renormalised (only
    # its eigenvector is needed)
    m00, m01, m10, m11 = 1.0 + 0j, 0.0 + 0j, 0.0 + 0j, 1.0 + 0j
    for p in range(U):
        a0 = -d[p] / u[p]
        a1 = -w[p] / u[p]
        n00 = a0 * m00 + a1 * m10
        n01 = a0 * m01 + a1 * m11
        m10, m11 = m00, m01
        m00, m01 = n00, n01
        big = max(abs(m00), abs(m01), abs(m10), abs(m11))
        if big > 0.0 and math.isfinite(big):
            m00 /= big
            m01 /= big
            m10 /= big
            m11 /= big
    # the eigenvector of the larger eigenvalue, as the ratio rho_0 = x_0 / x_{-1}, from the
    # better-conditioned row of M - e1 I
    tr = m00 + m11
    disc = np.sqrt((m00 - m11) ** 2 + 4 * m01 * m10)
    e1 = 0.5 * (tr + disc) if abs(tr + disc) >= abs(tr - disc) else 0.5 * (tr - disc)
    if abs(m00 - e1) + abs(m01) >= abs(m10) + abs(m11 - e1):
        rho = m01 / (e1 - m00) if e1 != m00 else complex(np.inf, 0.0)
    else:
        rho = (e1 - m11) / m10 if m10 != 0 else complex(np.inf, 0.0)
    mr, er = 1.0 + 0j, 0
    for p in range(U):  # the periodic solution: rho_{p+1} = -(d_p / u_p) kappa_p
        kappa = 1.0 + 0j
        if math.isfinite(abs(rho)) and rho != 0 and d[p] != 0:
            kappa = 1.0 + w[p] / (d[p] * rho)
        rho = -(d[p] / u[p]) * kappa
        ph[j + 2 * U + p] = _arg(kappa)
        mr, er = _times(mr, er, rho)
    log_mu1 = _log_product(mr, er)
    c = j + 3 * U
    # mu_1 - 1 and mu_2 - 1, without overflow: through 1 - 1/mu where |mu| > 1
    mod[0] = math.exp(log_mu1.real) if log_mu1.real < 700 else np.inf
    if log_mu1.real < 0:
        mu1 = np.exp(log_mu1)
        f1 = _clog(mu1 - 1)
        ph[c] = f1.imag
        ph[c + 1] = _clog(1 - 1 / mu1).imag if mu1 != 0 else 0.0
    else:
        g1 = _clog(1 - np.exp(-log_mu1))
        f1 = log_mu1 + g1
        ph[c] = math.atan2(math.sin(f1.imag), math.cos(f1.imag))
        ph[c + 1] = g1.imag
    total += f1
    if has_w:
        log_mu2 = log_wu - log_mu1
        mod[1] = math.exp(log_mu2.real) if log_mu2.real < 700 else np.inf
        if log_mu2.real < 0:
            mu2 = np.exp(log_mu2)
            f2 = _clog(mu2 - 1)
            ph[c + 2] = f2.imag
            ph[c + 3] = _clog(1 - 1 / mu2).imag if mu2 != 0 else 0.0
        else:
            g2 = _clog(1 - np.exp(-log_mu2))
            f2 = log_mu2 + g2
            ph[c + 2] = math.atan2(math.sin(f2.imag), math.cos(f2.imag))
            ph[c + 3] = g2.imag
    else:  # no backward coupling somewhere: mu_2 = 0, the factor is -1
        mod[1] = 0.0
        f2 = complex(0.0, math.pi)
        ph[c + 2] = math.pi
        ph[c + 3] = 0.0
    total += f2
    return total


@njit(cache=True)
def _wrap(x):  # pragma: no cover - compiled
    return x - 2.0 * math.pi * round(x / (2.0 * math.pi))


@njit(cache=True)
def _phase_steps(ph, mod, n, U, free, is_leader, is_tail):  # pragma: no cover - compiled
    """:meth:`ChainDeterminant.steps` (one thread, as :func:`_evaluate`)."""
    R, P, W = ph.shape
    F = n + 3 * U + 4
    steps = np.zeros((R, P - 1))
    flag = np.zeros((R, P - 1), dtype=np.bool_)
    q = math.pi / 4
    for rp in range(R * (P - 1)):
        row = rp // (P - 1)
        k = rp % (P - 1)
        ph0 = ph[row, k]
        ph1 = ph[row, k + 1]
        s_free = s_lt = s_u = s_w = s_k = 0.0
        b_free = b_lt = b_u = b_w = b_k = False
        for i in range(n):
            d = _wrap(ph1[i] - ph0[i])
            b = abs(d) > q
            if free[i]:
                s_free += d
                b_free |= b
            if is_leader[i] or is_tail[i]:  # the diagonal entries in d_p
                s_lt += d
                b_lt |= b
        for p in range(U):
            d = _wrap(ph1[n + p] - ph0[n + p])
            s_u += d
            b_u |= abs(d) > q
            d = _wrap(ph1[n + U + p] - ph0[n + U + p])
            s_w += d
            b_w |= abs(d) > q
            d = _wrap(ph1[n + 2 * U + p] - ph0[n + 2 * U + p])
            s_k += d
            b_k |= abs(d) > q
        c = n + 3 * U
        e = np.empty(4)
        for j in range(4):
            e[j] = _wrap(ph1[c + j] - ph0[c + j])
        total = s_free + s_u
        bad = b_free or b_u
        # arg mu_1 = sum_p [arg s_L + arg s_tail - arg u_p + arg kappa_p] (+ a constant)
        mu1 = s_lt - s_u + s_k
        mu1_big = b_lt or b_u or b_k
        # |mu| >= 1 at both ends: 1 - 1/mu stays in Re > 0; |mu| < 1 at both: mu - 1 in Re < 0;
        # across |mu| = 1, 1 - 1/mu is trusted only while mu itself turns by less than pi/4
        for m in range(2):
            hi0 = not (mod[row, k, m] < 1.0)
            hi1 = not (mod[row, k + 1, m] < 1.0)
            arg_mu = mu1 if m == 0 else s_w - s_u - mu1
            if hi0 or hi1:
                total += arg_mu + e[2 * m + 1]
                bad = bad or mu1_big or abs(e[2 * m + 1]) > q or (m == 1 and b_w)
            else:
                total += e[2 * m]
                bad = bad or abs(e[2 * m]) > q
            if hi0 != hi1 and abs(arg_mu) > q:
                bad = True
        for j in range(F, W):  # the deflation factor
            d = _wrap(ph1[j] - ph0[j])
            total += d
            bad = bad or abs(d) > q
        if math.isfinite(total):
            steps[row, k] = total
            flag[row, k] = bad
        else:
            flag[row, k] = True
    return steps, flag
