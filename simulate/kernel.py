"""The time-stepping kernel: a batch of ring-road runs advanced by the paper's modified Euler scheme.

The kernel knows nothing about platoons: every vehicle's law arrives as a table of weighted
headway terms (built by :mod:`simulate.ring` from :meth:`stability.PlatoonModel.laws`) and the
base law ``f(h, dv, v, a)`` is the shared model's own expression
(:attr:`stability.CarFollowingModel.scalar`), compiled by numba. The same Python source runs
uncompiled with ``backend="python"`` (slow; a fallback and a check of the compiled path).

State layout (per run ``b``): ring buffers ``hx[b, K, M]``, ``hv[b, K, M]`` hold positions and
speeds of the last ``K`` steps; step ``g`` lives in slot ``g % K``. A lag of ``n + frac`` steps
reads ``(1 - frac) * s[g - n] + frac * s[g - n - 1]`` (linear interpolation between stored
steps; exact when the lag is a whole number of steps).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

__all__ = ["split_lag", "make_kernel", "LAG_SNAP"]

#: A lag within this many steps of a whole number of steps is treated as exactly that number.
LAG_SNAP = 1e-9


def split_lag(lag: float, dt: float) -> tuple[int, float]:
    """Split a lag (s) into whole steps ``n`` and a fraction ``frac`` in ``[0, 1)``.

    Examples
    --------
    >>> split_lag(0.8, 0.1)
    (8, 0.0)
    >>> n, frac = split_lag(0.35, 0.1); n, round(frac, 12)
    (3, 0.5)
    """
    s = lag / dt
    r = math.floor(s + 0.5)
    if abs(s - r) < LAG_SNAP:
        return int(r), 0.0
    n = math.floor(s)
    return int(n), s - n


def _build(f: Callable, jit: bool):
    """Kernel functions around the base law ``f`` (compiled when ``jit``)."""
    if jit:
        import numba

        njit = numba.njit(cache=False, nogil=True, error_model="numpy")
        f = numba.njit(error_model="numpy")(f)
        prange = numba.prange
        pjit = numba.njit(parallel=True, cache=False, nogil=True, error_model="numpy")
    else:
        def njit(g):
            return g

        pjit = njit
        prange = range
    split = njit(split_lag)

    @njit
    def lagged(hist, c, K, n, frac, j):
        s = c - n
        if s < 0:
            s += K
        val = hist[s, j]
        if frac != 0.0:
            s1 = s - 1
            if s1 < 0:
                s1 += K
            val = (1.0 - frac) * val + frac * hist[s1, j]
        return val

    @njit
    def run_one(hx, hv, g0, nsteps, final, dt, K, L, a, a_max, a_brake, tau_safe, length,
                cap_on, brake_on, nonneg_on, settle_tol, tr_n, tr_f, eq_h,
                t_start, t_other, t_wrap, t_gaps, t_w, t_on, t_of, t_sn, t_sf,
                t_link, t_tau, t_tr, t_self, noise, has_noise,
                save_every, out_x, out_v, frame0,
                prev_brake, prev_coll, counters, extremes, acc):
        M = hx.shape[1]
        inv2ab = 1.0 / (2.0 * abs(a_brake))
        last = nsteps + 1 if final else nsteps
        for s in range(last):
            g = g0 + s
            c = g % K
            dmin = np.inf
            dmax = -np.inf
            vmin = extremes[0]
            vmax = extremes[1]
            hmin = extremes[2]
            for i in range(M):
                # observation of the current state (safety rule, metrics)
                xi = hx[c, i]
                vi = hv[c, i]
                if i == M - 1:
                    hi = hx[c, 0] + L - xi
                    vl = hv[c, 0]
                else:
                    hi = hx[c, i + 1] - xi
                    vl = hv[c, i + 1]
                dev = hi - eq_h[i]
                if dev < dmin:
                    dmin = dev
                if dev > dmax:
                    dmax = dev
                if vi < vmin:
                    vmin = vi
                if vi > vmax:
                    vmax = vi
                if hi < hmin:
                    hmin = hi
                coll = hi < length
                if coll and not prev_coll[i]:
                    counters[1] += 1
                prev_coll[i] = coll
                if s == nsteps:
                    continue
                # the car-following law on the delayed state
                vr = lagged(hv, c, K, tr_n, tr_f, i)
                total = 0.0
                for k in range(t_start[i], t_start[i + 1]):
                    jo = t_other[k]
                    if has_noise and t_link[k] >= 0:
                        tau = t_tau[k] + noise[s, t_link[k]]
                        on, of = split(t_tr + tau, dt)
                        if t_self[k]:
                            sn, sf = on, of
                        else:
                            sn, sf = tr_n, tr_f
                    else:
                        on = t_on[k]
                        of = t_of[k]
                        sn = t_sn[k]
                        sf = t_sf[k]
                    xo = lagged(hx, c, K, on, of, jo) + t_wrap[k] * L
                    vo = lagged(hv, c, K, on, of, jo)
                    xs = lagged(hx, c, K, sn, sf, i)
                    vs = lagged(hv, c, K, sn, sf, i)
                    gk = t_gaps[k]
                    total += t_w[k] * f((xo - xs) / gk, (vo - vs) / gk, vr, a)
                braking = False
                if brake_on:
                    dvp = vi - vl
                    if dvp < 0.0:
                        dvp = 0.0
                    if hi < dvp * dvp * inv2ab + tau_safe * dvp + length:
                        braking = True
                if braking:
                    total = a_brake
                    if not prev_brake[i]:
                        counters[0] += 1
                elif cap_on and total > a_max:
                    total = a_max
                prev_brake[i] = braking
                acc[i] = total
            extremes[0] = vmin
            extremes[1] = vmax
            extremes[2] = hmin
            if not (dmax - dmin < settle_tol):
                counters[2] = g
            if s == nsteps:
                break
            n1 = (g + 1) % K
            for i in range(M):
                vo = hv[c, i]
                xo = hx[c, i]
                vn = vo + acc[i] * dt
                if nonneg_on and vn < 0.0:
                    vn = 0.0
                hv[n1, i] = vn
                hx[n1, i] = xo + 0.5 * (vo + vn) * dt
            if save_every > 0 and (g + 1) % save_every == 0:
                fr = (g + 1) // save_every - frame0
                for i in range(M):
                    out_x[fr, i] = hx[n1, i]
                    out_v[fr, i] = hv[n1, i]

    @pjit
    def run_batch(hx, hv, g0, nsteps, final, dt, K, L, a, a_max, a_brake, tau_safe, length,
                  cap_on, brake_on, nonneg_on, settle_tol, tr_n, tr_f, eq_h,
                  t_start, t_other, t_wrap, t_gaps, t_w, t_on, t_of, t_sn, t_sf,
                  t_link, t_tau, t_tr, t_self, noise, has_noise,
                  save_every, out_x, out_v, frame0,
                  prev_brake, prev_coll, counters, extremes, acc):
        B = hx.shape[0]
        for b in prange(B):
            run_one(hx[b], hv[b], g0, nsteps, final, dt, K, L[b], a[b], a_max[b], a_brake[b],
                    tau_safe[b], length[b], cap_on[b], brake_on[b], nonneg_on[b], settle_tol[b],
                    tr_n[b], tr_f[b], eq_h[b],
                    t_start[b], t_other[b], t_wrap[b], t_gaps[b], t_w[b], t_on[b], t_of[b],
                    t_sn[b], t_sf[b], t_link[b], t_tau[b], t_tr[b], t_self[b], noise[b], has_noise,
                    save_every, out_x[b], out_v[b], frame0,
                    prev_brake[b], prev_coll[b], counters[b], extremes[b], acc[b])

    return run_batch


_KERNELS: dict[tuple[str, bool], Callable] = {}


def make_kernel(base, jit: bool = True):
    """The batch kernel for a base law (compiled once per law and process when ``jit``).

    Parameters
    ----------
    base : stability.CarFollowingModel
        Its :attr:`~stability.CarFollowingModel.scalar` function is the law evaluated.
    jit : bool
        Compile with numba (``True``) or run the same source as plain Python.
    """
    key = (sp_key(base), bool(jit))
    if key not in _KERNELS:
        _KERNELS[key] = _build(base.scalar, bool(jit))
    return _KERNELS[key]


def sp_key(base) -> str:
    """A key identifying a base law by its expression (one compilation per distinct law)."""
    return repr(base.law)
