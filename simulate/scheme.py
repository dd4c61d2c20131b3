"""The stability limit of the simulator's explicit time step.

The kernel advances every vehicle with the paper's modified Euler scheme ::

    v_{n+1} = v_n + acc_n dt,        x_{n+1} = x_n + (v_n + v_{n+1}) dt / 2.

Derivation on the linear test equation ``x'' = -c x' - k x`` (``c``: damping, ``-d acc/d v``;
``k``: stiffness, ``-d acc/d x``; both positive for a car-following law at a steady state, e.g.
the OVM following a fixed leader: ``c = a``, ``k = a V'(h)``). One step maps ``(x, v)`` by ::

    A = [[1 - k dt^2 / 2,  dt (1 - c dt / 2)],
         [-k dt,           1 - c dt        ]],
    det A = 1 - c dt + k dt^2 / 2,      tr A = 2 - c dt - k dt^2 / 2.

Both eigenvalues lie inside the unit circle exactly when (Jury's conditions)
``1 + det A - tr A = k dt^2 > 0`` (always), ``1 + det A + tr A = 4 - 2 c dt > 0`` and
``det A < 1``, i.e. ::

    c dt < 2      and      k dt < 2 c,

(``det A > -1`` then follows). Past the first limit the scheme amplifies every step however well
damped the equation is: the OVM with ``a = 25`` 1/s and ``dt = 0.1`` s (``a dt = 2.5``) grows by
a factor of about 1.6 per step, so ``ringsim --a 25 --linear`` reached speeds of ``1e176`` m/s.
The second limit is the scheme's own growth on a stiff, weakly damped oscillation (``k / c`` is
``V'(h)`` for the OVM).

On the ring a vehicle's terms also act on the vehicles they read, and in a Fourier mode of the
ring those contributions add to the vehicle's own with a phase; the alternating mode can double
them. :func:`step_limit` therefore bounds, at the steady state and over every vehicle of the
cell, the largest damping ``c`` and stiffness ``k`` any mode can see and the smallest damping
(the long-wave limit, where the relative-speed terms vanish), from the base law's partial
derivatives ``(f_h, f_dv, f_v)`` at each term's effective headway and the term weights
``w`` over ``g`` gaps::

    c_max = max_i [ sum_k 2 |w_k f_dv| / g_k - sum_k w_k f_v ]
    c_min = min_i [ - sum_k w_k f_v ]
    k_max = max_i [ sum_k 2 |w_k f_h| / g_k ]

and checks ``c_max dt < 2`` and ``k_max dt < 2 c_min`` (the second only when ``c_min > 0``: a
law without damping has no stable steady state to protect). For the OVM ring of HDVs this reads
``a dt < 2`` and ``V'(h) dt < 1``. Delays are left out (a delayed term acts on an older state),
and so are the nonlinear modifications; the limit is a necessary condition for a meaningful run,
not a guarantee.

Within that limit the scheme still shifts growth rates. In a Fourier mode whose state is
multiplied by ``z = exp(mu dt)`` per step, the position update gives
``v = (2 / dt) (z - 1) / (z + 1) x = (mu + O(dt^2)) x`` and the speed update
``(z - 1) / dt v = acc`` with ``(z - 1) / dt = mu + mu^2 dt / 2 + O(dt^2)``; a delay of a whole
number of steps is read exactly (``z^-m = exp(-mu tau)``). The scheme's roots therefore solve
``det[P(mu) + (dt mu^3 / 2) I] = O(dt^2)``, ``P(lambda) = lambda^2 I - ...`` the engine's mode
matrix (:meth:`stability.LinearRing.mode_matrix`), and to first order in ``dt`` a root
``lambda`` of the model moves by ::

    delta = -(dt lambda^3 / 2) (u^H w) / (u^H P'(lambda) w),

``u``, ``w`` the left and right null vectors of ``P(lambda)``. On the oscillator
``x'' = -c x' - k x`` (``lambda = -c/2 + i omega``) this is ``Re delta = dt (omega^2 - 3 c^2 / 4) / 4``,
the expansion of ``ln(det A) / (2 dt)`` above, and about ``dt omega^2 / 4`` for a weakly damped
mode; with a reaction time the shift of the fast modes is up to about twice that.
:func:`growth_bias` evaluates it for every Fourier mode of a run at the stability engine's
rightmost root of that mode (:func:`stability.spectrum`, at the run's headway, sensitivity and
delays): a mode the model damps by less than ``Re delta`` grows in the simulation, so a
linearly stable ring may fail to settle because of ``dt`` alone. Each mode is held to its own
margin: comparing the ring's fastest frequency with its smallest margin pairs numbers of
different modes and warns far too often (the reaction-time OVM below settles at ``dt = 0.02``
s although its fastest mode, ``3.55`` rad/s, and its smallest margin, ``0.0034`` 1/s, would
fail that test at every ``dt`` above ``0.0011`` s). Interpolated (fractional-step) delays add
an error of second order, left out.

**RK4** (``RingConfig(integrator="rk4")``). One classical Runge-Kutta step multiplies a mode
``exp(lambda t)`` of a linear equation without delays by ``R(lambda dt)``,
``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24``; it is stable where ``|R(lambda dt)| < 1`` (the
real axis down to ``-2.785``, the imaginary axis up to ``+-2.828``). :func:`step_limit` asks
that of both roots of ``lambda^2 + c lambda + k = 0`` at the bounds ``(c_max, k_max)`` and
``(c_min, k_max)`` and of ``lambda = -c_max``: the OVM ring at ``dt = 0.1`` s is stable up to
``a = 27.8`` 1/s (Euler: 20). The scheme's growth rate of the mode is ``log R(lambda dt) / dt``,
so the shift is ``delta = log R(lambda dt) / dt - lambda = -dt^4 lambda^5 / 120 + O(dt^5)``
(:func:`rk4_shift`; exact for an equation without delays, where ``lambda`` is an eigenvalue of
the first-order system). For a weakly damped mode ``lambda = -sigma + i omega`` its real part is
``dt^4 sigma omega^4 / 24 - dt^5 omega^6 / 144``: four orders of ``dt omega`` below Euler's and
mostly damping: on the reaction-time OVM below at ``dt = 0.1`` s every mode's ``|Re delta|``
is below ``1e-3`` of its margin (Euler's bias at that step reaches 0.7 1/s). The Hermite
interpolation of delayed states adds an error of the same order, left out here; the simulated
mode rates of that ring at ``dt = 0.1`` s agree with the engine's roots to ``1e-5`` 1/s
(``tests/test_simulate_integrator.py``).

Examples
--------
>>> scheme_is_stable(c=0.6, k=0.6 * 1.047, dt=0.1), scheme_is_stable(c=25.0, k=26.0, dt=0.1)
(True, False)
>>> scheme_is_stable(c=25.0, k=26.0, dt=0.1, integrator="rk4")
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from stability import equilibrium
from stability.equilibrium import term_headways
from stability.vehicles import vehicle_values

from .config import INTEGRATORS, Integrator, RingConfig

if TYPE_CHECKING:
    from stability import LinearRing

__all__ = ["scheme_is_stable", "StepLimit", "step_limit", "GrowthBias", "growth_bias", "scheme_shift", "linear_ring",
           "MAX_BIAS_MODES", "rk4_factor", "rk4_shift", "SCHEME_ORDER"]

#: Order in ``dt`` of each integrator's error (of its growth-rate shift).
SCHEME_ORDER = {"euler": 1, "rk4": 4}

#: At most this many Fourier modes (evenly spaced, both ends kept) enter :func:`growth_bias`.
MAX_BIAS_MODES = 128


def rk4_factor(z: complex | np.ndarray) -> complex | np.ndarray:
    """``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24``: one RK4 step's factor on ``y' = lambda y``,
    ``z = lambda dt``.

    Examples
    --------
    >>> round(abs(rk4_factor(2.8284271247j)), 9)    # the edge on the imaginary axis
    1.0
    """
    return 1 + z * (1 + z * (0.5 + z * (1 / 6 + z / 24)))


def rk4_shift(lam: complex, dt: float) -> complex:
    """The RK4 step's shift of the root ``lam``: ``log R(lam dt) / dt - lam`` (see the module
    docstring; the branch of the logarithm nearest ``lam dt``).

    Examples
    --------
    >>> d = rk4_shift(-0.05 + 1.0j, 0.1)
    >>> round(d.real / (0.1**4 * 0.05 / 24 - 0.1**5 / 144), 2)   # the weakly damped mode's leading terms
    1.0
    """
    z = complex(lam) * dt
    return complex(np.log(complex(rk4_factor(z)) * np.exp(-z)) / dt)


def _rk4_oscillator_stable(c: float, k: float, dt: float) -> bool:
    roots = np.roots([1.0, c, k]) if k != 0 else np.array([-c, 0.0])
    return all(r == 0 or abs(complex(rk4_factor(complex(r) * dt))) < 1.0 for r in roots)


def scheme_is_stable(c: float, k: float, dt: float, integrator: Integrator = "euler") -> bool:
    """Whether the integrator's step is stable on ``x'' = -c x' - k x``: for the modified Euler
    step ``c dt < 2`` and ``k dt < 2 c``; for RK4 ``|R(lambda dt)| < 1`` at both roots (see
    the module docstring).

    Examples
    --------
    >>> [scheme_is_stable(a, a * 1.047, 0.1) for a in (0.6, 19.9, 20.1)]
    [True, True, False]
    >>> [scheme_is_stable(a, 0.0, 0.1, "rk4") for a in (27.8, 27.9)]
    [True, False]
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r}: expected one of {', '.join(INTEGRATORS)}")
    if integrator == "rk4":
        return _rk4_oscillator_stable(c, k, dt)
    return bool(c * dt < 2.0 and k * dt < 2.0 * c)


@dataclass(frozen=True)
class StepLimit:
    """The explicit step of one run against its stability limit (:func:`step_limit`).

    Attributes
    ----------
    dt : float
        The time step, s.
    damping : float
        ``c_max``, 1/s: the largest damping of any vehicle in any mode.
    min_damping : float
        ``c_min``, 1/s: the smallest (long waves).
    stiffness : float
        ``k_max``, 1/s^2: the largest stiffness.
    integrator : {"euler", "rk4"}
        The scheme the limit is for (the ratios are the Euler scheme's).
    """

    dt: float
    damping: float
    min_damping: float
    stiffness: float
    integrator: Integrator = "euler"

    @property
    def damping_ratio(self) -> float:
        """``c_max dt / 2`` (the scheme needs it below 1)."""
        return self.damping * self.dt / 2.0

    @property
    def stiffness_ratio(self) -> float:
        """``k_max dt / (2 c_min)`` (below 1 needed; 0 for a law without damping)."""
        if not self.min_damping > 0:
            return 0.0
        return self.stiffness * self.dt / (2.0 * self.min_damping)

    def _rk4_stable_at(self, dt: float) -> bool:
        """RK4 on the bounding oscillators ``(c_max, k_max)``, ``(c_min, k_max)`` and ``-c_max``."""
        c_lo = max(self.min_damping, 0.0)
        return (_rk4_oscillator_stable(self.damping, self.stiffness, dt)
                and _rk4_oscillator_stable(c_lo, self.stiffness, dt)
                and _rk4_oscillator_stable(self.damping, 0.0, dt))

    @property
    def stable(self) -> bool:
        """Euler: both ratios below 1; RK4: every bounding root inside its stability region."""
        if self.integrator == "rk4":
            return self._rk4_stable_at(self.dt)
        return self.damping_ratio < 1.0 and self.stiffness_ratio < 1.0

    @property
    def max_dt(self) -> float:
        """The largest stable step, s (``inf`` when nothing limits it)."""
        if self.integrator == "rk4":
            if self.damping <= 0 and self.stiffness <= 0:
                return math.inf
            lo, hi = 0.0, 2.8 / max(self.damping, math.sqrt(max(self.stiffness, 0.0)), 1e-300)
            while self._rk4_stable_at(hi):
                lo, hi = hi, 2 * hi
            for _ in range(60):  # bisection of the stable/unstable edge
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if self._rk4_stable_at(mid) else (lo, mid)
            return lo
        lims = [2.0 / self.damping] if self.damping > 0 else []
        if self.min_damping > 0 and self.stiffness > 0:
            lims.append(2.0 * self.min_damping / self.stiffness)
        return min(lims) if lims else math.inf

    def message(self) -> str:
        """One line: which limit the step exceeds and the largest stable step."""
        if self.integrator == "rk4":
            return (f"time step dt = {self.dt:g} s is beyond RK4's stability limit (|R(lambda dt)| >= 1 "
                    f"for damping up to {self.damping:.3g} 1/s and stiffness up to {self.stiffness:.3g} "
                    f"1/s^2); the numerical error grows every step: use dt < {self.max_dt:.3g} s")
        if self.damping_ratio >= 1.0:
            what = (f"c dt = {2 * self.damping_ratio:.3g} >= 2 (damping c = {self.damping:.3g} 1/s, "
                    "|f_v| + 2 f_dv: a for the OVM)")
        else:
            what = (f"k dt = {self.stiffness * self.dt:.3g} >= 2 c = {2 * self.min_damping:.3g} "
                    f"(stiffness k = {self.stiffness:.3g} 1/s^2)")
        return (f"time step dt = {self.dt:g} s is beyond the explicit scheme's stability limit: "
                f"{what}; the numerical error grows every step: use dt < {self.max_dt:.3g} s")


def step_limit(config: RingConfig) -> StepLimit:
    """The damping and stiffness bounds of a run at its steady state (see the module docstring).

    Examples
    --------
    >>> lim = step_limit(RingConfig(a=25.0))
    >>> round(lim.damping, 12), lim.stable, round(lim.max_dt, 3)
    (25.0, False, 0.08)
    >>> step_limit(RingConfig()).stable
    True
    >>> round(step_limit(RingConfig(a=25.0, integrator="rk4")).max_dt, 4)
    0.1114
    """
    model, arr = config.model, config.arrangement
    vd = config.vehicle_definition
    if vd is None:
        eq = equilibrium(model, arr, config.headway, config.a)
    else:  # every vehicle's own law and a, at the common-speed steady state
        eq = vd.equilibrium(model, config.headway)
    laws = model.laws(arr)
    values = vehicle_values(model, vd, len(laws))
    hs = term_headways(model, laws, eq.headways, eq.speed, values)
    c_max, c_min, k_max = -math.inf, math.inf, 0.0
    for q, (law, H) in enumerate(zip(laws, hs)):
        base, a = (model.base, config.a) if vd is None else (vd.law_at(q), float(vd.given_a[q]))
        fh, fdv, fv = (np.atleast_1d(x) for x in base.partials(H, a, speed=eq.speed))
        w = np.array([float(t.weight.subs(values[q])) for t in law.terms])
        g = np.array([float(t.gaps) for t in law.terms])
        own_v = float(-(w * fv).sum())
        c_max = max(c_max, float((2 * np.abs(w * fdv) / g).sum()) + own_v)
        c_min = min(c_min, own_v)
        k_max = max(k_max, float((2 * np.abs(w * fh) / g).sum()))
    return StepLimit(float(config.dt), c_max, c_min, k_max, config.integrator)


@dataclass(frozen=True)
class GrowthBias:
    """The scheme's growth-rate shift against the margin of every Fourier mode (:func:`growth_bias`).

    Attributes
    ----------
    dt : float
        The time step, s.
    theta : ndarray
        Mode angles per cell, rad.
    roots : ndarray of complex
        Rightmost characteristic root of each mode, 1/s (the translation root excluded).
    shift : ndarray of complex
        Shift of each root by the scheme, 1/s (see the module docstring): Euler's first-order
        one, or RK4's ``log R(lambda dt) / dt - lambda``.
    integrator : {"euler", "rk4"}
    """

    dt: float
    theta: np.ndarray
    roots: np.ndarray
    shift: np.ndarray
    integrator: Integrator = "euler"

    @property
    def bias(self) -> np.ndarray:
        """``Re delta`` per mode: how much faster the mode grows in the run, 1/s."""
        bias: np.ndarray = self.shift.real
        return bias

    @property
    def margin(self) -> np.ndarray:
        """``-Re lambda`` per mode, 1/s (negative: the mode grows in the model)."""
        margin: np.ndarray = -self.roots.real
        return margin

    @property
    def linearly_stable(self) -> bool:
        """Every mode decays in the model."""
        return bool(np.all(self.margin > 0))

    @property
    def at_risk(self) -> np.ndarray:
        """Modes that decay in the model by less than the bias (they grow in the run)."""
        risk: np.ndarray = (self.margin > 0) & (self.bias >= self.margin)
        return risk

    @property
    def verdict_may_depend_on_dt(self) -> bool:
        """A linearly stable ring with a mode at risk: settled or not may depend on ``dt``."""
        return self.linearly_stable and bool(self.at_risk.any())

    @property
    def max_dt(self) -> float:
        """The step (s) at which the first mode's bias reaches its margin, to leading order
        (the bias grows like ``dt`` for Euler, ``dt^4`` for RK4; ``inf`` if none can)."""
        p = SCHEME_ORDER[self.integrator]
        ok = (self.margin > 0) & (self.bias > 0)
        if not ok.any():
            return math.inf
        return float(np.min(self.dt * (self.margin[ok] / self.bias[ok]) ** (1.0 / p)))

    def message(self) -> str:
        """One line: the mode most at risk, its bias and margin, and the step that avoids it."""
        ratio = np.where(self.margin > 0, self.bias / np.where(self.margin > 0, self.margin, 1.0), -np.inf)
        i = int(np.argmax(ratio))
        what = "about dt omega^2/4" if self.integrator == "euler" else "RK4: log R(lambda dt)/dt - lambda"
        return (f"time step dt = {self.dt:g} s: the scheme's growth-rate bias ({what}) "
                f"{self.bias[i]:.3g} 1/s exceeds the stability margin {self.margin[i]:.3g} 1/s of mode "
                f"theta = {self.theta[i]:.3g} (omega = {abs(self.roots[i].imag):.3g} rad/s; "
                f"{int(self.at_risk.sum())} of {self.theta.size} modes): whether the run settles may "
                f"depend on dt; dt < {self.max_dt:.2g} s keeps every mode's bias below its margin")


def scheme_shift(ring, lam: complex, theta: float, h: float, a: float, dt: float) -> complex:
    """First-order shift ``delta`` of the root ``lam`` of mode ``theta`` by the modified Euler
    step ``dt`` (see the module docstring).

    Examples
    --------
    >>> from stability import Arrangement, LinearRing, PlatoonModel, mode_roots
    >>> ring = LinearRing(PlatoonModel("ovm"), Arrangement.uniform(1))
    >>> lam = mode_roots(ring, np.pi, 22.0, 0.1).rightmost
    >>> d = scheme_shift(ring, lam, np.pi, 22.0, 0.1, 0.01)
    >>> c, k = 0.1, 2 * 0.1 * np.pi / 3       # theta = pi: lambda^2 + a lambda + 2 a V'(22) = 0
    >>> omega2 = k - c ** 2 / 4
    >>> round(d.real / (0.01 * (omega2 - 0.75 * c ** 2) / 4), 6)   # the oscillator's dt (omega^2 - 3 c^2/4) / 4
    1.0
    """
    lam = complex(lam)
    P = ring.mode_matrix(np.array([lam]), theta, h, a)[0]
    step = 1e-6 * max(1.0, abs(lam))
    dP = (ring.mode_matrix(np.array([lam + step]), theta, h, a)[0]
          - ring.mode_matrix(np.array([lam - step]), theta, h, a)[0]) / (2 * step)
    U, _, Vh = np.linalg.svd(P)
    u, w = U[:, -1], Vh[-1].conj()
    return complex(-(dt * lam ** 3 / 2) * (u.conj() @ w) / (u.conj() @ dP @ w))


def linear_ring(config: RingConfig) -> tuple[LinearRing, float]:
    """The engine's linear ring of a run and the sensitivity argument that gives its vehicles'
    own ``a``: for a heterogeneous ring (``RingConfig.vehicle_ring``) the vehicles' mean
    ``a`` under ``scan="a"`` (:meth:`stability.vehicles.VehicleRing.sensitivities`), else ``a``.

    Examples
    --------
    >>> ring, a = linear_ring(RingConfig())
    >>> ring.vehicles is None, a
    (True, 0.6)
    """
    from stability import LinearRing

    vd = config.vehicle_definition
    if vd is None:
        return LinearRing(config.model, config.arrangement), float(config.a)
    return LinearRing(config.model, config.arrangement, vehicles=vd, scan="a"), float(np.mean(vd.given_a))


def growth_bias(config: RingConfig) -> GrowthBias:
    """The rightmost root of every Fourier mode of a run's ring, from :mod:`stability`, and the
    shift of each by the run's scheme (``config.integrator``; see the module docstring).

    The ring's modes (:func:`stability.ring_modes` of its cells; at most
    :data:`MAX_BIAS_MODES` of them, evenly spaced) at the run's headway and sensitivity, exact
    delays (a random delay's constant part). The nonlinear modifications are left out.

    Examples
    --------
    >>> from stability import Arrangement, PlatoonModel
    >>> cfg = RingConfig(PlatoonModel("ovm", reaction_delay=0.3), Arrangement.uniform(1),
    ...                  vehicles=20, L=440.0, a=2.25, dt=0.05)
    >>> gb = growth_bias(cfg)
    >>> gb.linearly_stable, gb.verdict_may_depend_on_dt, round(gb.max_dt, 4)
    (True, True, 0.0207)
    >>> growth_bias(cfg.replace(dt=0.01)).verdict_may_depend_on_dt
    False
    >>> growth_bias(cfg.replace(dt=0.1, integrator="rk4")).verdict_may_depend_on_dt
    False
    """
    from stability import ring_modes, spectrum

    theta = ring_modes(config.cells)
    if theta.size > MAX_BIAS_MODES:
        theta = theta[np.unique(np.round(np.linspace(0, theta.size - 1, MAX_BIAS_MODES)).astype(int))]
    ring, a = linear_ring(config)
    h = config.headway
    roots = np.asarray(spectrum(ring, h, a, theta).values, dtype=complex)
    keep = np.isfinite(roots)  # a mode without a root found
    theta, roots = theta[keep], roots[keep]
    if config.integrator == "rk4":
        shift = np.array([rk4_shift(lam, config.dt) for lam in roots], dtype=complex)
    else:
        shift = np.array([scheme_shift(ring, lam, th, h, a, config.dt) for lam, th in zip(roots, theta)],
                         dtype=complex)
    return GrowthBias(float(config.dt), theta, roots, shift, config.integrator)
