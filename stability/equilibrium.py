"""Uniform-flow equilibrium of a platoon model on a ring.

With delays on whole headways (the paper's reading) every vehicle keeps the mean headway ``h``
and drives at the base law's equilibrium speed. When only the remote vehicle's position is
delayed, a delayed leader sees a gap shorter (or, behind, longer) by ``v tau / g``; the
steady state then has unequal headways within a cell, found here by solving
``x_i'' = 0`` for all cell vehicles with a common speed and the mean headway fixed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import root

from .arrangement import Arrangement
from .platoon import PlatoonModel, VehicleLaw

__all__ = ["Equilibrium", "equilibrium", "term_headways"]


@dataclass(frozen=True)
class Equilibrium:
    """Steady state of one cell: each vehicle's gap to the vehicle ahead and the common speed.

    Attributes
    ----------
    headways : ndarray, shape (n,)
        Gap (front-to-front, m) from each cell vehicle (rear to front) to the vehicle ahead.
    speed : float
        Common speed, m/s.
    """

    headways: np.ndarray
    speed: float

    @property
    def mean_headway(self) -> float:
        """Mean of the cell's headways, m."""
        return float(np.mean(self.headways))

    def positions(self, cells: int) -> np.ndarray:
        """Positions (m) of ``cells`` consecutive cells' vehicles, rear vehicle at 0."""
        gaps = np.tile(self.headways, cells)
        return np.concatenate(([0.0], np.cumsum(gaps)[:-1]))


def term_headways(model: PlatoonModel, laws: tuple[VehicleLaw, ...], headways: npt.ArrayLike,
                  speed: float, values: Sequence[Mapping[Any, float]] | None = None) -> list[npt.NDArray[np.float64]]:
    """Effective headway ``H_k`` of every term of every law at a steady state.

    ``values``: the symbols' values per vehicle (own delays, :func:`.vehicles.vehicle_values`);
    default the model's. Returns a list (one per vehicle) of arrays (one value per term).
    """
    n = len(laws)
    gaps = np.asarray(headways, dtype=float)
    out = []
    for q, law in enumerate(laws):
        vals = model.values if values is None else values[q]
        hs = []
        for t in law.terms:
            r = t.offset
            idx = np.arange(q, q + r) if r > 0 else np.arange(q + r, q)
            span = gaps[idx % n].sum()
            tau = float(t.delay.subs(vals)) if model.delay_target == "remote" else 0.0
            hs.append((span - np.sign(r) * speed * tau) / t.gaps)
        out.append(np.array(hs))
    return out


def equilibrium(
    model: PlatoonModel, arrangement: Arrangement, h: float, sensitivity: float = 0.6
) -> Equilibrium:
    """The ring's steady state at mean headway ``h`` (m).

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement
    >>> eq = equilibrium(PlatoonModel("twoway"), Arrangement.uniform(4), 22.0)
    >>> eq.headways.tolist(), round(eq.speed, 12)
    ([22.0, 22.0, 22.0, 22.0], 10.0)
    """
    n = arrangement.size
    v0 = float(model.base.equilibrium_speed(h, sensitivity))
    uniform = Equilibrium(np.full(n, float(h)), v0)
    if model.delay_target == "headway" or (model.tau_f == 0 and model.tau_b == 0):
        return uniform
    laws = model.laws(arrangement)
    f = model.base.numeric
    weights = [np.array([float(t.weight.subs(model.values)) for t in law.terms]) for law in laws]

    def residual(z: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        gaps, speed = z[:n], z[n]
        hs = term_headways(model, laws, gaps, speed)
        acc = [np.dot(w, f(hk, 0.0, speed, sensitivity)) for w, hk in zip(weights, hs)]
        return np.append(acc, gaps.sum() - n * h)

    sol = root(residual, np.append(uniform.headways, v0), method="hybr", tol=1e-13)
    if not sol.success or np.max(np.abs(residual(sol.x))) > 1e-8:
        raise ValueError(f"no steady state found at h={h:g} m with remote delays: {sol.message}")
    return Equilibrium(sol.x[:n].copy(), float(sol.x[n]))
