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

Examples
--------
>>> scheme_is_stable(c=0.6, k=0.6 * 1.047, dt=0.1), scheme_is_stable(c=25.0, k=26.0, dt=0.1)
(True, False)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stability import equilibrium
from stability.equilibrium import term_headways

from .config import RingConfig

__all__ = ["scheme_is_stable", "StepLimit", "step_limit"]


def scheme_is_stable(c: float, k: float, dt: float) -> bool:
    """Whether the modified Euler step is stable on ``x'' = -c x' - k x`` (``c dt < 2`` and
    ``k dt < 2 c``; see the module docstring).

    Examples
    --------
    >>> [scheme_is_stable(a, a * 1.047, 0.1) for a in (0.6, 19.9, 20.1)]
    [True, True, False]
    """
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
    """

    dt: float
    damping: float
    min_damping: float
    stiffness: float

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

    @property
    def stable(self) -> bool:
        """Both ratios below 1."""
        return self.damping_ratio < 1.0 and self.stiffness_ratio < 1.0

    @property
    def max_dt(self) -> float:
        """The largest stable step, s (``inf`` when nothing limits it)."""
        lims = [2.0 / self.damping] if self.damping > 0 else []
        if self.min_damping > 0 and self.stiffness > 0:
            lims.append(2.0 * self.min_damping / self.stiffness)
        return min(lims) if lims else math.inf

    def message(self) -> str:
        """One line: which limit the step exceeds and the largest stable step."""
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
    """
    model, arr = config.model, config.arrangement
    eq = equilibrium(model, arr, config.headway, config.a)
    laws = model.laws(arr)
    values = model.values
    hs = term_headways(model, laws, eq.headways, eq.speed)
    c_max, c_min, k_max = -math.inf, math.inf, 0.0
    for law, H in zip(laws, hs):
        fh, fdv, fv = (np.atleast_1d(x) for x in model.base.partials(H, config.a, speed=eq.speed))
        w = np.array([float(t.weight.subs(values)) for t in law.terms])
        g = np.array([float(t.gaps) for t in law.terms])
        own_v = float(-(w * fv).sum())
        c_max = max(c_max, float((2 * np.abs(w * fdv) / g).sum()) + own_v)
        c_min = min(c_min, own_v)
        k_max = max(k_max, float((2 * np.abs(w * fh) / g).sum()))
    return StepLimit(float(config.dt), c_max, c_min, k_max)
