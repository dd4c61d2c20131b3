"""Compiled inner loops of the neutral-stability scan (numba).

Both loops evaluate the factors ``F_j = num_j - a den_j`` of ``det P = prod_j F_j`` in the
common-point case, with ``num_j = lambda^2 - D_r [c0_v lambda + (c0_h + c0_dv lambda) kappa_j]``
and ``den_j = D_r [c1_v lambda + (c1_h + c1_dv lambda) kappa_j]`` (partials ``c0 + a c1``).
Plain NumPy versions of the same formulas are used in the tests as references.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["branch_signs", "phase_sum"]


@njit(parallel=True, cache=True)
def branch_signs(lam, Dr, kappa, c0, c1):  # pragma: no cover - compiled
    """``prod_j sign Im(num_j conj(den_j))`` on the grid, shape ``(H, G)``."""
    H, G, n = c0.shape[0], lam.shape[0], kappa.shape[1]
    out = np.empty((H, G), dtype=np.int8)
    for i in prange(H):
        for g in range(G):
            L = lam[g]
            s = 1
            for j in range(n):
                k = kappa[g, j]
                num = L * L - Dr[g] * (c0[i, 2] * L + (c0[i, 0] + c0[i, 1] * L) * k)
                den = Dr[g] * (c1[i, 2] * L + (c1[i, 0] + c1[i, 1] * L) * k)
                if (num * den.conjugate()).imag < 0.0:
                    s = -s
            out[i, g] = s
    return out


@njit(parallel=True, cache=True)
def phase_sum(lam, Dr, kappa, c0, c1, a):  # pragma: no cover - compiled
    """``sum_j arg F_j`` at sensitivity ``a`` along ``lam``, shape ``(H, G)``."""
    H, G, n = c0.shape[0], lam.shape[0], kappa.shape[1]
    out = np.empty((H, G))
    for i in prange(H):
        fh, fdv, fv = c0[i, 0] + a * c1[i, 0], c0[i, 1] + a * c1[i, 1], c0[i, 2] + a * c1[i, 2]
        for g in range(G):
            L = lam[g]
            acc = 0.0
            for j in range(n):
                F = L * L - Dr[g] * (fv * L + (fh + fdv * L) * kappa[g, j])
                acc += math.atan2(F.imag, F.real)
            out[i, g] = acc
    return out
