"""Source of the time-stepping kernel (plain Python; see :mod:`simulate.kernel`).

This file is the single definition of the kernel. :mod:`simulate.kernel` executes its text
(with ``batch_serial``, the batch loop of ``batch_parallel`` with ``range`` for ``prange``)
with the base law bound to ``f``: as plain Python (``backend="python"``), or with every
function compiled by numba (written to a cache module beside the law's source, so that the
compiled code is cached across processes).

State layout (per run ``b``): ring buffers ``hx[K, M]``, ``hv[K, M]`` hold positions and speeds
of the last ``K`` steps; step ``g`` lives in slot ``g % K``. A lag of ``n + frac`` steps reads
``(1 - frac) * s[g - n] + frac * s[g - n - 1]`` (linear interpolation between stored steps; exact
when the lag is a whole number of steps). Every step: the delayed state of each distinct lag
(row 0: the current state) -> observation (metrics, safety rule) and the car-following law for
every vehicle -> the modified Euler update. A state with a NaN or an infinity ends the run.

With ``integrator = 1`` (classical RK4) the kernel also keeps the accelerations ``ha[K, M]``
(the speeds' derivatives; ``hv`` holds the positions' derivatives) and reads every delayed
state by cubic Hermite interpolation between stored steps (:func:`hermite`); each step has
four stages at ``t``, ``t + dt/2`` (twice) and ``t + dt``, each of which evaluates the law, the
braking rule and the cap on its own stage state. Observation (metrics, braking counts) happens
at the first stage only, on the state at the step, as for the Euler scheme. A lag shorter than
the stage offset reaches past the last stored step: the Hermite cubic of the last interval is
extrapolated; a lag shorter than one step at the first stage reads the interval up to the
current step with a provisional derivative there (the last step's fourth-stage acceleration,
replaced by the step's own first-stage one once known).
"""

import math

import numpy as np

__all__ = ["LAG_SNAP", "split_lag", "hermite", "EULER", "RK4"]

#: Integrator codes of the kernel's ``integrator`` argument.
EULER = 0
RK4 = 1

#: A lag within this many steps of a whole number of steps is treated as exactly that number.
LAG_SNAP = 1e-9

#: Bound by the executing namespace: the law of vehicle i, f(h, dv, v, a, i, kind, consts)
#: (the base law for every vehicle, or one branch per law structure: simulate._laws), the
#: compiled split_lag, prange.
f = None
prange = range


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


split = split_lag


def lagged(hist, c, K, n, frac, j):
    """Vehicle ``j``'s entry of ``hist`` (positions or speeds) ``n + frac`` steps before slot ``c``."""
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


def hermite(ya, yb, da, db, theta, dt):
    """Cubic Hermite interpolant on ``[t_a, t_a + dt]`` (values ``ya, yb``, derivatives
    ``da, db``) at ``t_a + theta dt``; ``theta > 1`` extrapolates. Exact at ``theta`` 0 and 1.

    Examples
    --------
    >>> hermite(0.0, 1.0, 0.0, 2.0, 0.5, 1.0)   # y = t^2 at t = 0.5
    0.25
    >>> hermite(1.0, 8.0, 3.0, 12.0, 1.5, 1.0)  # y = t^3 on [1, 2], extrapolated to 2.5
    15.625
    """
    t2 = theta * theta
    t3 = t2 * theta
    return ((2.0 * t3 - 3.0 * t2 + 1.0) * ya + (t3 - 2.0 * t2 + theta) * dt * da
            + (3.0 * t2 - 2.0 * t3) * yb + (t3 - t2) * dt * db)


def hermite_place(n, frac, cs):
    """The interval ``[off, off + 1]`` (steps from the current step) and the position ``theta``
    in it of the time ``cs - n - frac`` steps; ``off = -1, theta > 1`` past the current step
    (extrapolated from the last stored interval)."""
    u = cs - frac
    off = -n
    if u < 0.0:
        off -= 1
        u += 1.0
    if off >= 0:
        return -1, u + 1.0 + off
    return off, u


def hermite_lagged(hx, hv, ha, g, c, K, dt, n, frac, cs, j, sx, sv):
    """Vehicle ``j``'s position and speed ``n + frac`` steps before stage time ``cs`` of step
    ``g`` (slot ``c``): the stage state ``sx, sv`` at zero lag, else cubic Hermite (see the
    module docstring). Before ``t = 0`` the speeds' derivative is 0 (constant-speed motion),
    so an interval ending at step 0 takes its left-sided derivative there."""
    if n == 0 and frac == 0.0:
        return sx[j], sv[j]
    off, theta = hermite_place(n, frac, cs)
    sa = c + off
    if sa < 0:
        sa += K
    sb = sa + 1
    if sb >= K:
        sb -= K
    db = 0.0 if (g + off + 1 == 0 and theta <= 1.0) else ha[sb, j]
    return (hermite(hx[sa, j], hx[sb, j], hv[sa, j], hv[sb, j], theta, dt),
            hermite(hv[sa, j], hv[sb, j], ha[sa, j], db, theta, dt))


def hermite_rows(hx, hv, ha, g, c, K, dt, lag_n, lag_f, cs, DX, DV):
    """Rows ``q >= 1`` of ``DX, DV``: every vehicle's state at lag ``q`` before stage time
    ``cs`` of step ``g`` (row 0, the stage state, is set by the caller)."""
    M = DX.shape[1]
    for q in range(1, lag_n.shape[0]):
        n = lag_n[q]
        fr = lag_f[q]
        if n == 0 and fr == 0.0:  # a zero lag (a padded row of a batch): the stage state
            for i in range(M):
                DX[q, i] = DX[0, i]
                DV[q, i] = DV[0, i]
            continue
        off, theta = hermite_place(n, fr, cs)
        sa = c + off
        if sa < 0:
            sa += K
        sb = sa + 1
        if sb >= K:
            sb -= K
        left = g + off + 1 == 0 and theta <= 1.0
        for i in range(M):
            DX[q, i] = hermite(hx[sa, i], hx[sb, i], hv[sa, i], hv[sb, i], theta, dt)
            DV[q, i] = hermite(hv[sa, i], hv[sb, i], ha[sa, i], 0.0 if left else ha[sb, i], theta, dt)


def run_one(hx, hv, g0, nsteps, final, dt, K, L, a, law_kind, law_c, a_max, a_brake, tau_safe, length,
            cap_on, brake_on, nonneg_on, settle_tol, lag_n, lag_f, tr_id, eq_h,
            t_start, t_other, t_wrap, t_gaps, t_w, t_ol, t_sl,
            t_link, t_tau, t_tr, t_self, noise, has_noise,
            save_every, out_x, out_v, frame0, tail_start, tail_every, tail_v,
            brake_gap, stop_speed, last_brake, prev_coll, counters, extremes, acc, DX, DV):
    """Advance one run by ``nsteps`` steps from global step ``g0`` (``final``: also observe the
    last state) with the modified Euler scheme (:func:`run_one_rk4`: RK4). Vehicle ``i`` has
    sensitivity ``a[i]`` and its law's structure ``law_kind[i]``
    and literals ``law_c[i]`` (ignored by the homogeneous build). Term ``k`` of vehicle ``i``
    (``t_start[i] <= k < t_start[i+1]``) reads vehicle
    ``t_other[k]`` (``+ t_wrap[k] L``) at lag ``t_ol[k]`` and itself at lag ``t_sl[k]`` (indices
    into the lag table ``lag_n, lag_f``), over ``t_gaps[k]`` signed gaps, with weight ``t_w[k]``;
    vehicle ``i`` reads its own speed at lag ``tr_id[i]``, its reaction time ``t_tr[i]`` s.
    ``counters`` = (braking episodes, collision onsets, last unsettled step, the step whose state
    was not finite or -1, braking vehicle-steps, stopped vehicle-steps); ``extremes`` = (min
    speed, max speed, min headway). A braking step starts a new episode of its vehicle unless
    the vehicle braked less than ``brake_gap`` seconds before (``last_brake``: its last braking
    step, -1 if none), so that chattering in and out of the braking state, which depends on
    ``dt``, is one episode. A vehicle slower than ``stop_speed`` is stopped. The speeds of the
    states ``tail_start + k tail_every`` go to ``tail_v[k]``. A state with a NaN or an infinity
    ends the run: it is not observed, nothing is advanced from it, and later calls return at
    once."""
    if counters[3] >= 0:
        return
    M = hx.shape[1]
    nlag = lag_n.shape[0]
    inv2ab = 1.0 / (2.0 * abs(a_brake))
    last = nsteps + 1 if final else nsteps
    n_brake = counters[0]
    n_coll = counters[1]
    last_bad = counters[2]
    n_brake_steps = counters[4]
    n_stop = counters[5]
    hw = np.empty(M)
    vlead = np.empty(M)
    for s in range(last):
        g = g0 + s
        c = g % K
        # the delayed states each distinct lag reads (row 0: the current state)
        for q in range(nlag):
            s0 = c - lag_n[q]
            if s0 < 0:
                s0 += K
            fr = lag_f[q]
            if fr == 0.0:
                for i in range(M):
                    DX[q, i] = hx[s0, i]
                    DV[q, i] = hv[s0, i]
            else:
                s1 = s0 - 1
                if s1 < 0:
                    s1 += K
                for i in range(M):
                    DX[q, i] = (1.0 - fr) * hx[s0, i] + fr * hx[s1, i]
                    DV[q, i] = (1.0 - fr) * hv[s0, i] + fr * hv[s1, i]
        # observation of the current state (metrics; headways for the safety rule)
        for i in range(M - 1):
            hw[i] = DX[0, i + 1] - DX[0, i]
            vlead[i] = DV[0, i + 1]
        hw[M - 1] = DX[0, 0] + L - DX[0, M - 1]
        vlead[M - 1] = DV[0, 0]
        # a non-finite state ends the run: no later step means anything
        finite = True
        for i in range(M):
            if not (math.isfinite(hw[i]) and math.isfinite(DV[0, i])):
                finite = False
                break
        if not finite:
            counters[3] = g
            last_bad = g
            break
        dmin = np.inf
        dmax = -np.inf
        vmin = extremes[0]
        vmax = extremes[1]
        hmin = extremes[2]
        for i in range(M):
            hi = hw[i]
            vi = DV[0, i]
            dev = hi - eq_h[i]
            dmin = min(dmin, dev)
            dmax = max(dmax, dev)
            vmin = min(vmin, vi)
            vmax = max(vmax, vi)
            hmin = min(hmin, hi)
            coll = hi < length
            n_coll += coll and not prev_coll[i]
            prev_coll[i] = coll
        extremes[0] = vmin
        extremes[1] = vmax
        extremes[2] = hmin
        if not (dmax - dmin < settle_tol):
            last_bad = g
        if s == nsteps:
            break
        for i in range(M):
            hi = hw[i]
            vi = DV[0, i]
            vl = vlead[i]
            # the car-following law on the delayed state
            tri = tr_id[i]
            vr = DV[tri, i]
            ai = a[i]
            total = 0.0
            for k in range(t_start[i], t_start[i + 1]):
                jo = t_other[k]
                if has_noise and t_link[k] >= 0:
                    tau = t_tau[k] + noise[s, t_link[k]]
                    on, of = split(t_tr[i] + tau, dt)
                    if t_self[k]:
                        sn, sf = on, of
                    else:
                        sn, sf = lag_n[tri], lag_f[tri]
                    xo = lagged(hx, c, K, on, of, jo)
                    vo = lagged(hv, c, K, on, of, jo)
                    xs = lagged(hx, c, K, sn, sf, i)
                    vs = lagged(hv, c, K, sn, sf, i)
                else:
                    ol = t_ol[k]
                    sl = t_sl[k]
                    xo = DX[ol, jo]
                    vo = DV[ol, jo]
                    xs = DX[sl, i]
                    vs = DV[sl, i]
                gk = t_gaps[k]
                total += t_w[k] * f((xo + t_wrap[k] * L - xs) / gk, (vo - vs) / gk, vr, ai, i, law_kind, law_c)
            braking = False
            if brake_on:
                dvp = max(vi - vl, 0.0)
                braking = hi < dvp * dvp * inv2ab + tau_safe * dvp + length
            if braking:
                total = a_brake
                n_brake_steps += 1
                # a re-entry within brake_gap seconds continues the vehicle's episode
                lb = last_brake[i]
                if lb < 0 or (g - lb) * dt >= brake_gap:
                    n_brake += 1
                last_brake[i] = g
            elif cap_on and total > a_max:
                total = a_max
            n_stop += vi < stop_speed
            acc[i] = total
        n1 = (g + 1) % K
        for i in range(M):
            vo = DV[0, i]
            vn = vo + acc[i] * dt
            if nonneg_on and vn < 0.0:
                vn = 0.0
            hv[n1, i] = vn
            hx[n1, i] = DX[0, i] + 0.5 * (vo + vn) * dt
        if save_every > 0 and (g + 1) % save_every == 0:
            fr = (g + 1) // save_every - frame0
            for i in range(M):
                out_x[fr, i] = hx[n1, i]
                out_v[fr, i] = hv[n1, i]
        if tail_every > 0 and g + 1 >= tail_start and (g + 1 - tail_start) % tail_every == 0:
            fr = (g + 1 - tail_start) // tail_every
            for i in range(M):
                tail_v[fr, i] = hv[n1, i]
    counters[0] = n_brake
    counters[1] = n_coll
    counters[2] = last_bad
    counters[4] = n_brake_steps
    counters[5] = n_stop


def run_one_rk4(hx, hv, ha, g0, nsteps, final, dt, K, L, a, law_kind, law_c, a_max, a_brake, tau_safe,
            length, cap_on, brake_on, nonneg_on, settle_tol, lag_n, lag_f, tr_id, eq_h,
            t_start, t_other, t_wrap, t_gaps, t_w, t_ol, t_sl,
            t_link, t_tau, t_tr, t_self, noise, has_noise,
            save_every, out_x, out_v, frame0, tail_start, tail_every, tail_v,
            brake_gap, stop_speed, last_brake, prev_coll, counters, extremes, acc, DX, DV):
    """:func:`run_one` with classical RK4 (see the module docstring): the same arguments, and
    ``ha``, the ring buffer of accelerations. The observation and the law are :func:`run_one`'s,
    evaluated at each of the four stages (braking and stopped counts at the first only)."""
    if counters[3] >= 0:
        return
    M = hx.shape[1]
    inv2ab = 1.0 / (2.0 * abs(a_brake))
    last = nsteps + 1 if final else nsteps
    n_brake = counters[0]
    n_coll = counters[1]
    last_bad = counters[2]
    n_brake_steps = counters[4]
    n_stop = counters[5]
    hw = np.empty(M)
    vlead = np.empty(M)
    # the stages' derivative sums, and the last stage's speeds (its accelerations: acc)
    sum_x = np.empty(M)
    sum_v = np.empty(M)
    k_x = np.empty(M)
    for s in range(last):
        g = g0 + s
        c = g % K
        # the delayed states each distinct lag reads (row 0: the current state)
        for i in range(M):
            DX[0, i] = hx[c, i]
            DV[0, i] = hv[c, i]
        hermite_rows(hx, hv, ha, g, c, K, dt, lag_n, lag_f, 0.0, DX, DV)
        # observation of the current state (metrics; headways for the safety rule)
        for i in range(M - 1):
            hw[i] = DX[0, i + 1] - DX[0, i]
            vlead[i] = DV[0, i + 1]
        hw[M - 1] = DX[0, 0] + L - DX[0, M - 1]
        vlead[M - 1] = DV[0, 0]
        # a non-finite state ends the run: no later step means anything
        finite = True
        for i in range(M):
            if not (math.isfinite(hw[i]) and math.isfinite(DV[0, i])):
                finite = False
                break
        if not finite:
            counters[3] = g
            last_bad = g
            break
        dmin = np.inf
        dmax = -np.inf
        vmin = extremes[0]
        vmax = extremes[1]
        hmin = extremes[2]
        for i in range(M):
            hi = hw[i]
            vi = DV[0, i]
            dev = hi - eq_h[i]
            dmin = min(dmin, dev)
            dmax = max(dmax, dev)
            vmin = min(vmin, vi)
            vmax = max(vmax, vi)
            hmin = min(hmin, hi)
            coll = hi < length
            n_coll += coll and not prev_coll[i]
            prev_coll[i] = coll
        extremes[0] = vmin
        extremes[1] = vmax
        extremes[2] = hmin
        if not (dmax - dmin < settle_tol):
            last_bad = g
        if s == nsteps:
            break
        n1 = (g + 1) % K
        for st in range(4):
            observe = st == 0  # braking and stopped counts: the state at the step only
            cs = 0.0
            if st > 0:  # RK4 stage state y_g + c dt k (c = 1/2, 1/2, 1) and its delayed states
                cs = 1.0 if st == 3 else 0.5
                for i in range(M):
                    vy = hv[c, i] + cs * dt * acc[i]
                    if nonneg_on and vy < 0.0:
                        vy = 0.0
                    DX[0, i] = hx[c, i] + cs * dt * k_x[i]
                    DV[0, i] = vy
                hermite_rows(hx, hv, ha, g, c, K, dt, lag_n, lag_f, cs, DX, DV)
                for i in range(M - 1):
                    hw[i] = DX[0, i + 1] - DX[0, i]
                    vlead[i] = DV[0, i + 1]
                hw[M - 1] = DX[0, 0] + L - DX[0, M - 1]
                vlead[M - 1] = DV[0, 0]
            for i in range(M):
                hi = hw[i]
                vi = DV[0, i]
                vl = vlead[i]
                # the car-following law on the delayed state
                tri = tr_id[i]
                vr = DV[tri, i]
                ai = a[i]
                total = 0.0
                for k in range(t_start[i], t_start[i + 1]):
                    jo = t_other[k]
                    if has_noise and t_link[k] >= 0:
                        tau = t_tau[k] + noise[s, t_link[k]]
                        on, of = split(t_tr[i] + tau, dt)
                        if t_self[k]:
                            sn, sf = on, of
                        else:
                            sn, sf = lag_n[tri], lag_f[tri]
                        xo, vo = hermite_lagged(hx, hv, ha, g, c, K, dt, on, of, cs, jo, DX[0], DV[0])
                        xs, vs = hermite_lagged(hx, hv, ha, g, c, K, dt, sn, sf, cs, i, DX[0], DV[0])
                    else:
                        ol = t_ol[k]
                        sl = t_sl[k]
                        xo = DX[ol, jo]
                        vo = DV[ol, jo]
                        xs = DX[sl, i]
                        vs = DV[sl, i]
                    gk = t_gaps[k]
                    total += t_w[k] * f((xo + t_wrap[k] * L - xs) / gk, (vo - vs) / gk, vr, ai, i, law_kind, law_c)
                braking = False
                if brake_on:
                    dvp = max(vi - vl, 0.0)
                    braking = hi < dvp * dvp * inv2ab + tau_safe * dvp + length
                if braking:
                    total = a_brake
                    if observe:
                        n_brake_steps += 1
                        # a re-entry within brake_gap seconds continues the vehicle's episode
                        lb = last_brake[i]
                        if lb < 0 or (g - lb) * dt >= brake_gap:
                            n_brake += 1
                        last_brake[i] = g
                elif cap_on and total > a_max:
                    total = a_max
                if observe:
                    n_stop += vi < stop_speed
                if nonneg_on and vi <= 0.0 and total < 0.0:
                    total = 0.0  # a stopped vehicle stays stopped (v >= 0 as a constraint)
                acc[i] = total
            # the stage's derivatives into the sums (weights 1, 2, 2, 1)
            w = 1.0 if (st == 0 or st == 3) else 2.0
            for i in range(M):
                if st == 0:
                    ha[c, i] = acc[i]  # the step's own derivative replaces the provisional one
                    sum_x[i] = DV[0, i]
                    sum_v[i] = acc[i]
                else:
                    sum_x[i] += w * DV[0, i]
                    sum_v[i] += w * acc[i]
                k_x[i] = DV[0, i]
        for i in range(M):
            vn = hv[c, i] + sum_v[i] * (dt / 6.0)
            if nonneg_on and vn < 0.0:
                vn = 0.0
            xn = hx[c, i] + sum_x[i] * (dt / 6.0)
            hv[n1, i] = vn
            hx[n1, i] = xn
            ha[n1, i] = acc[i]  # provisional: the fourth stage's acceleration
        if save_every > 0 and (g + 1) % save_every == 0:
            fr = (g + 1) // save_every - frame0
            for i in range(M):
                out_x[fr, i] = hx[n1, i]
                out_v[fr, i] = hv[n1, i]
        if tail_every > 0 and g + 1 >= tail_start and (g + 1 - tail_start) % tail_every == 0:
            fr = (g + 1 - tail_start) // tail_every
            for i in range(M):
                tail_v[fr, i] = hv[n1, i]
    counters[0] = n_brake
    counters[1] = n_coll
    counters[2] = last_bad
    counters[4] = n_brake_steps
    counters[5] = n_stop


def batch_parallel(hx, hv, ha, integrator, g0, nsteps, final, dt, K, L, a, law_kind, law_c, a_max, a_brake,
        tau_safe, length,
        cap_on, brake_on, nonneg_on, settle_tol, lag_n, lag_f, tr_id, eq_h,
        t_start, t_other, t_wrap, t_gaps, t_w, t_ol, t_sl,
        t_link, t_tau, t_tr, t_self, noise, has_noise,
        save_every, out_x, out_v, frame0, tail_start, tail_every, tail_v,
        brake_gap, stop_speed, last_brake, prev_coll, counters, extremes, acc, DX, DV):
    B = hx.shape[0]
    for b in prange(B):
        if integrator == RK4:
            run_one_rk4(hx[b], hv[b], ha[b], g0, nsteps, final, dt, K, L[b], a[b], law_kind[b], law_c[b],
                    a_max[b], a_brake[b], tau_safe[b], length[b], cap_on[b], brake_on[b], nonneg_on[b], settle_tol[b],
                    lag_n[b], lag_f[b], tr_id[b], eq_h[b],
                    t_start[b], t_other[b], t_wrap[b], t_gaps[b], t_w[b], t_ol[b], t_sl[b],
                    t_link[b], t_tau[b], t_tr[b], t_self[b], noise[b], has_noise,
                    save_every, out_x[b], out_v[b], frame0, tail_start, tail_every, tail_v[b],
                    brake_gap, stop_speed, last_brake[b], prev_coll[b], counters[b], extremes[b], acc[b],
                    DX[b], DV[b])
        else:
            run_one(hx[b], hv[b], g0, nsteps, final, dt, K, L[b], a[b], law_kind[b], law_c[b],
                    a_max[b], a_brake[b], tau_safe[b], length[b], cap_on[b], brake_on[b], nonneg_on[b], settle_tol[b],
                    lag_n[b], lag_f[b], tr_id[b], eq_h[b],
                    t_start[b], t_other[b], t_wrap[b], t_gaps[b], t_w[b], t_ol[b], t_sl[b],
                    t_link[b], t_tau[b], t_tr[b], t_self[b], noise[b], has_noise,
                    save_every, out_x[b], out_v[b], frame0, tail_start, tail_every, tail_v[b],
                    brake_gap, stop_speed, last_brake[b], prev_coll[b], counters[b], extremes[b], acc[b],
                    DX[b], DV[b])
