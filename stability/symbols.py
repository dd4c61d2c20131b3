"""The SymPy symbols the package supplies, so that a model reads like the paper's equation.

Examples
--------
>>> from stability.symbols import h, dv, v, a
>>> a * (20 / (1 + (h / 10) ** 2) - v)   # a user-defined OVM-like law  # doctest: +SKIP
"""

from __future__ import annotations

import sympy as sp

__all__ = [
    "h", "dv", "v", "a", "p", "tau_f", "tau_b", "tau_r", "lam", "theta", "Vp",
]

#: Headway seen by the vehicle (front-to-front distance to the vehicle it follows), m.
h = sp.Symbol("h", real=True)
#: Relative speed ``dh/dt`` (speed of the vehicle followed minus own speed), m/s.
dv = sp.Symbol("Delta_v", real=True)
#: Own speed, m/s.
v = sp.Symbol("v", real=True)
#: Sensitivity (1/s): the parameter that stability maps sweep.
a = sp.Symbol("a", positive=True)
#: Smoothing factor for the platoon behind (two-way connection).
p = sp.Symbol("p", nonnegative=True)
#: Forward inter-platoon communication delay (from the platoon ahead), s.
tau_f = sp.Symbol("tau_f", nonnegative=True)
#: Backward inter-platoon communication delay (from the platoon behind), s.
tau_b = sp.Symbol("tau_b", nonnegative=True)
#: Driver (or controller) reaction time: the whole law acts on the delayed state, s.
tau_r = sp.Symbol("tau_r", nonnegative=True)
#: Characteristic exponent of the linearized ring.
lam = sp.Symbol("lambda")
#: Fourier mode angle of the linearized ring (phase shift from one cell to the next).
theta = sp.Symbol("theta", real=True)
#: Slope ``V'(h)`` of the optimal velocity function at the equilibrium, 1/s.
Vp = sp.Symbol("V'", positive=True)
