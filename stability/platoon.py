"""Platoon car-following models: who follows whom, with which weight and delay.

The single source of truth for the vehicles' equations, shared by the stability engine and the
simulator. Every vehicle's acceleration is a weighted sum of the base law, ::

    x_i'' = sum_k w_k f(H_k, dH_k/dt, v_i),      sum_k w_k = 1,

evaluated on the state delayed by the reaction time ``tau_r``, where each term ``k`` reads an
effective headway ``H_k`` spanning ``g_k`` gaps to another vehicle:

* HDV, or platoon leader with no connection (paper eq. ``leadernocon``):
  one term, the vehicle directly ahead (``g = 1``).
* Platoon follower ``k`` gaps behind its leader (eq. ``follower``): one term, ``H = (x_L - x_j)/k``.
* Leader with front connection: one term, the leader of the platoon ahead, ``g = n_ahead``,
  delayed by ``tau_f``.
* Leader with two-way connection (eq. ``mp-ovm``): weight ``1 + p`` on the forward term and
  ``-p`` on the backward term ``H_b = (x_L - x_{L,behind})/n_own`` delayed by ``tau_b``.

For the OVM base law ``f = a [V(h) - v]`` this is exactly the paper's
``a [(1+p) V(D_f/n_ahead) - p V(D_b/n_own) - v]``.

Vehicles are indexed in the direction of travel (vehicle ``i + 1`` is ahead of ``i``, as in the
paper's OVM). Within a cell, index 0 is the rearmost vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import sympy as sp

from .arrangement import Arrangement, Platoon
from .base import CarFollowingModel, ovm
from .options import CONNECTIONS  # the connection levels: all HDVs; no, front or two-way connection
from .symbols import p as p_sym, tau_b, tau_f, tau_r

__all__ = ["CONNECTIONS", "Term", "VehicleLaw", "PlatoonModel"]

Connection = Literal["ovm", "none", "front", "twoway"]
DelayTarget = Literal["headway", "remote"]


@dataclass(frozen=True)
class Term:
    """One weighted headway term of a vehicle's law.

    Attributes
    ----------
    weight : sympy.Expr
        ``1``, ``1 + p`` or ``-p``.
    offset : int
        Ring offset of the other vehicle: ``+k`` is ``k`` vehicles ahead, ``-k`` behind. The
        effective headway spans ``|offset|`` gaps.
    delay : sympy.Expr
        Communication delay on this term (``0``, ``tau_f`` or ``tau_b``).
    """

    weight: sp.Expr
    offset: int
    delay: sp.Expr = sp.S.Zero

    @property
    def gaps(self) -> int:
        """Gaps spanned by the effective headway."""
        return abs(self.offset)


@dataclass(frozen=True)
class VehicleLaw:
    """The acceleration law of one vehicle: its role and its terms."""

    role: Literal["hdv", "leader", "follower"]
    terms: tuple[Term, ...]


@dataclass(frozen=True, eq=False)
class PlatoonModel:
    """A multi-platoon car-following model (paper Section 2) on a ring.

    Parameters
    ----------
    connection : {"ovm", "none", "front", "twoway"}
        ``"ovm"``: every vehicle is an HDV. ``"none"``: platoon leaders follow the vehicle
        ahead. ``"front"``: leaders follow the leader of the CAV platoon ahead.
        ``"twoway"``: also the leader of the CAV platoon behind, with smoothing factor ``p``.
        Communication exists only between CAV platoons: a leader behind an HDV follows it
        directly (no delay), and a leader with an HDV behind has no backward term.
    base : CarFollowingModel
        The base law; default the OVM with the paper's cosine OVF.
    p : float
        Smoothing factor (two-way only), ``p >= 0``.
    delay : float
        Forward communication delay ``tau_f``, s.
    delay_bwd : float, optional
        Backward communication delay ``tau_b``, s; default ``delay``.
    delay_target : {"headway", "remote"}
        ``"headway"`` (the paper): the whole headway ``D(t - tau)`` is delayed. ``"remote"``:
        only the remote vehicle's position is delayed (own position current); the equilibrium
        headways are then no longer uniform (see :func:`~stability.equilibrium.equilibrium`).
    reaction_delay : float
        Reaction time ``tau_r`` of every vehicle, s: the whole law acts on the state at
        ``t - tau_r`` (Bando et al. 1998).

    Examples
    --------
    >>> from stability import PlatoonModel, Arrangement
    >>> m = PlatoonModel("twoway", p=0.3, delay=0.5)
    >>> [(l.role, [t.offset for t in l.terms]) for l in m.laws(Arrangement.uniform(3))]
    [('follower', [2]), ('follower', [1]), ('leader', [3, -3])]
    """

    connection: Connection = "none"
    base: CarFollowingModel = field(default_factory=ovm)
    p: float = 0.3
    delay: float = 0.0
    delay_bwd: float | None = None
    delay_target: DelayTarget = "headway"
    reaction_delay: float = 0.0

    def __post_init__(self) -> None:
        if self.connection not in CONNECTIONS:
            raise ValueError(
                f"unknown model {self.connection!r}: expected one of {', '.join(CONNECTIONS)}"
            )
        if not (np.isfinite(self.p) and self.p >= 0):
            raise ValueError(f"smoothing factor p must be >= 0, got {self.p}")
        for name in ("delay", "delay_bwd", "reaction_delay"):
            val = getattr(self, name)
            if val is not None and not (np.isfinite(val) and val >= 0):
                raise ValueError(f"{name.replace('_', ' ')} must be >= 0 s, got {val}")
        if self.delay_target not in ("headway", "remote"):
            raise ValueError(
                f"unknown delay target {self.delay_target!r}: expected 'headway' or 'remote'"
            )

    @property
    def tau_f(self) -> float:
        """Forward communication delay, s."""
        return float(self.delay)

    @property
    def tau_b(self) -> float:
        """Backward communication delay, s (the forward one unless given)."""
        return float(self.delay if self.delay_bwd is None else self.delay_bwd)

    @property
    def values(self) -> dict[sp.Symbol, float]:
        """Numeric values of the model's symbols ``p``, ``tau_f``, ``tau_b``, ``tau_r``."""
        p = self.p if self.connection == "twoway" else 0.0
        return {p_sym: float(p), tau_f: self.tau_f, tau_b: self.tau_b, tau_r: float(self.reaction_delay)}

    @property
    def label(self) -> str:
        """A one-line description for reports."""
        parts = {"ovm": "OVM (all HDV)", "none": "no connection", "front": "front connection",
                 "twoway": f"two-way connection, p={self.p:g}"}[self.connection]
        return f"{parts}; {self.base.name}"

    def laws(self, arrangement: Arrangement) -> tuple[VehicleLaw, ...]:
        """The law of every vehicle of one cell, rear (index 0) to front."""
        hdv = VehicleLaw("hdv", (Term(sp.S.One, 1),))
        if self.connection == "ovm":
            return (hdv,) * arrangement.size
        platoons: list[Platoon] = list(reversed(arrangement.platoons))  # rear to front
        P = len(platoons)
        out: list[VehicleLaw] = []
        for i, pl in enumerate(platoons):
            if not pl.cav:
                out.append(hdv)
                continue
            for k in range(pl.size - 1, 0, -1):  # followers, k gaps behind the leader
                out.append(VehicleLaw("follower", (Term(sp.S.One, k),)))
            ahead, behind = platoons[(i + 1) % P], platoons[(i - 1) % P]
            out.append(VehicleLaw("leader", self._leader_terms(pl, ahead, behind)))
        return tuple(out)

    def _leader_terms(self, own: Platoon, ahead: Platoon, behind: Platoon) -> tuple[Term, ...]:
        if self.connection == "none" or not ahead.cav:
            fwd = Term(sp.S.One, 1)
        else:
            fwd = Term(sp.S.One, ahead.size, tau_f)
        if self.connection != "twoway" or not behind.cav:
            return (fwd,)
        return (
            Term(1 + p_sym, fwd.offset, fwd.delay),
            Term(-p_sym, -own.size, tau_b),
        )
