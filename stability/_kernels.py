"""Compiled inner loops of the neutral-stability scan (numba).

The loops evaluate the factors ``F_j = num_j - a den_j`` of ``det P = prod_j F_j`` in the
common-point case, with ``num_j = lambda^2 - D_r [c0_v lambda + (c0_h + c0_dv lambda) kappa_j]``
and ``den_j = D_r [c1_v lambda + (c1_h + c1_dv lambda) kappa_j]`` (partials ``c0 + a c1``).
The scan needs only the phases of products of factors (one ``atan2`` for all ``n``); the root
count follows every factor's own phase, so that no full turn can hide in a product.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = ["branch_scan", "match_branches", "phase_steps"]


@njit(parallel=True, cache=True)
def branch_scan(lam, Dr, kappa, c0, c1):  # pragma: no cover - compiled
    """On the grid: ``sign Im(num_j conj(den_j))`` per branch (int8, shape ``(H, G, n)``) and,
    per grid interval (shape ``(G - 1,)``), the largest turn over the rows of the phase of
    ``prod_j num_j`` or of ``prod_j den_j`` (fast turning marks near-axis zeros or poles)."""
    H, G, n = c0.shape[0], lam.shape[0], kappa.shape[1]
    signs = np.empty((H, G, n), dtype=np.int8)
    turn = np.zeros((H, G - 1))
    for i in prange(H):
        pn = 0.0
        pd = 0.0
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
            qn = math.atan2(an.imag, an.real)
            qd = math.atan2(ad.imag, ad.real)
            if g > 0:
                turn[i, g - 1] = max(abs(_wrapped(qn - pn)), abs(_wrapped(qd - pd)))
            pn = qn
            pd = qd
    jump = np.zeros(G - 1)
    for i in range(H):
        for g in range(G - 1):
            jump[g] = max(jump[g], turn[i, g])
    return signs, jump


@njit(cache=True)
def _wrapped(x):  # pragma: no cover - compiled
    """``x`` wrapped into ``[-pi, pi)``."""
    return (x + math.pi) % (2.0 * math.pi) - math.pi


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
def phase_steps(lam, Dr, kappa, pv):  # pragma: no cover - compiled
    """Per segment of the path ``lam``: the change of ``sum_j arg F_j`` (shape ``(H, G-1)``),
    whether some factor turns there by more than ``pi/4`` (then the step is not trusted), and
    ``arg prod_j F_j`` at the first point (shape ``(H,)``).

    Factor by factor, a repeated zero near the path cannot hide a full turn of the product;
    three factors' changes of at most ``pi/4`` each are summed through one ``atan2``.
    """
    H, G, n = pv.shape[0], lam.shape[0], kappa.shape[1]
    steps = np.zeros((H, G - 1))
    flag = np.zeros((H, G - 1), dtype=np.bool_)
    first = np.empty(H)
    for i in prange(H):
        fh, fdv, fv = pv[i, 0], pv[i, 1], pv[i, 2]
        prev = np.empty(n, dtype=np.complex128)
        acc = 1.0 + 0j
        for j in range(n):
            prev[j] = lam[0] * lam[0] - Dr[0] * (fv * lam[0] + (fh + fdv * lam[0]) * kappa[0, j])
            acc *= prev[j] / (abs(prev[j]) + 1e-300)
        first[i] = math.atan2(acc.imag, acc.real)
        for g in range(1, G):
            L = lam[g]
            s = 0.0
            grp = 1.0 + 0j
            for j in range(n):
                F = L * L - Dr[g] * (fv * L + (fh + fdv * L) * kappa[g, j])
                r = F * prev[j].conjugate()
                # turned by more than pi/4: Re r < cos(pi/4) |r|, without a square root
                if r.real < 0.0 or r.real * r.real < 0.5 * (r.real * r.real + r.imag * r.imag):
                    flag[i, g - 1] = True
                grp *= r  # three factors' |F|^2 stay far inside the double range
                if j % 3 == 2 or j == n - 1:
                    s += math.atan2(grp.imag, grp.real)
                    grp = 1.0 + 0j
                prev[j] = F
            steps[i, g - 1] = s
    return steps, flag, first
