"""Compiled inner loops of the neutral-stability scan (numba).

Both loops evaluate the factors ``F_j = num_j - a den_j`` of ``det P = prod_j F_j`` in the
common-point case, with ``num_j = lambda^2 - D_r [c0_v lambda + (c0_h + c0_dv lambda) kappa_j]``
and ``den_j = D_r [c1_v lambda + (c1_h + c1_dv lambda) kappa_j]`` (partials ``c0 + a c1``).
Phases are taken of the products, renormalised as they grow, so one ``atan2`` serves all
``n`` factors: only phase differences modulo ``2 pi`` are ever used.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["branch_scan", "match_branches", "phase_sum"]


@njit(parallel=True, cache=True)
def branch_scan(lam, Dr, kappa, c0, c1):  # pragma: no cover - compiled
    """On the grid: ``sign Im(num_j conj(den_j))`` per branch (int8, shape ``(H, G, n)``) and
    the phases of ``prod_j num_j`` and ``prod_j den_j`` (shape ``(H, G)``)."""
    H, G, n = c0.shape[0], lam.shape[0], kappa.shape[1]
    signs = np.empty((H, G, n), dtype=np.int8)
    pnum = np.empty((H, G))
    pden = np.empty((H, G))
    for i in prange(H):
        for g in range(G):
            L = lam[g]
            an = 1.0 + 0j
            ad = 1.0 + 0j
            for j in range(n):
                k = kappa[g, j]
                num = L * L - Dr[g] * (c0[i, 2] * L + (c0[i, 0] + c0[i, 1] * L) * k)
                den = Dr[g] * (c1[i, 2] * L + (c1[i, 0] + c1[i, 1] * L) * k)
                signs[i, g, j] = 1 if (num * den.conjugate()).imag >= 0.0 else -1
                an *= num
                ad *= den
                if j % 8 == 7:  # keep the running products in range
                    an /= abs(an) + 1e-300
                    ad /= abs(ad) + 1e-300
            pnum[i, g] = math.atan2(an.imag, an.real)
            pden[i, g] = math.atan2(ad.imag, ad.real)
    return signs, pnum, pden


@njit(cache=True)
def match_branches(values):  # pragma: no cover - compiled
    """Reorder ``values`` (shape ``(R, G, n)``) along the last axis so that each column
    continues smoothly along ``G``: at every step each branch takes the nearest unclaimed
    value, closest pairs first (a greedy assignment)."""
    R, G, n = values.shape
    out = values.copy()
    used = np.zeros(n, dtype=np.bool_)
    done = np.zeros(n, dtype=np.bool_)
    row = np.empty(n, dtype=values.dtype)
    for r in range(R):
        for g in range(1, G):
            used[:] = False
            done[:] = False
            for _ in range(n):
                best, bi, bj = np.inf, 0, 0
                for i in range(n):
                    if done[i]:
                        continue
                    for j in range(n):
                        if not used[j]:
                            d = abs(out[r, g - 1, i] - values[r, g, j])
                            if d < best or not np.isfinite(best):
                                best, bi, bj = d, i, j
                done[bi] = True
                used[bj] = True
                row[bi] = values[r, g, bj]
            out[r, g, :] = row
    return out


@njit(parallel=True, cache=True)
def phase_sum(lam, Dr, kappa, pv):  # pragma: no cover - compiled
    """``sum_j arg F_j`` (modulo ``2 pi``) with partials ``pv[i] = (f_h, f_dv, f_v)`` of row ``i``
    along ``lam``, shape ``(H, G)``."""
    H, G, n = pv.shape[0], lam.shape[0], kappa.shape[1]
    out = np.empty((H, G))
    for i in prange(H):
        fh, fdv, fv = pv[i, 0], pv[i, 1], pv[i, 2]
        for g in range(G):
            L = lam[g]
            acc = 1.0 + 0j
            for j in range(n):
                acc *= L * L - Dr[g] * (fv * L + (fh + fdv * L) * kappa[g, j])
                if j % 8 == 7:
                    acc /= abs(acc) + 1e-300
            out[i, g] = math.atan2(acc.imag, acc.real)
    return out
