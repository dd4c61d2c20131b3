"""Treatments of a delay factor ``exp(-lambda tau)`` in characteristic functions.

* ``exact``: the transcendental factor itself (default; the reference).
* ``pade:K``: the diagonal Pade approximant ``[K/K]`` (coefficients from python-control).
* ``taylor``: the first-order expansion ``1 - lambda tau`` used in the paper's proof of Theorem 2.

Each physical delay (forward, backward, reaction) is one element; a term delayed by both a
reaction time and a communication delay gets the product of the two factors.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import numpy.typing as npt
import sympy as sp

__all__ = ["DelayMethod", "MAX_PADE_ORDER"]

#: Highest Pade order: the coefficients of [K/K] span ``(2K)!/K!`` and swamp double precision
#: well before K = 20.
MAX_PADE_ORDER = 20


@lru_cache(maxsize=256)
def _pade(tau: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    import control  # deferred: importing python-control costs about a second

    num, den = control.pade(tau, order)
    return np.asarray(num, dtype=float), np.asarray(den, dtype=float)


@dataclass(frozen=True)
class DelayMethod:
    """How ``exp(-lambda tau)`` is represented.

    Parameters
    ----------
    kind : {"exact", "pade", "taylor"}
    order : int
        Pade order ``K >= 1`` (``kind="pade"`` only).

    Examples
    --------
    >>> DelayMethod.parse("pade:3")
    DelayMethod(kind='pade', order=3)
    >>> complex(DelayMethod.parse("taylor").factor(1j, 0.5))
    (1-0.5j)
    """

    kind: str = "exact"
    order: int = 0

    def __post_init__(self) -> None:
        if self.kind not in ("exact", "pade", "taylor"):
            raise ValueError(f"unknown delay method {self.kind!r}: expected exact, pade:K or taylor")
        if self.kind == "pade" and not (isinstance(self.order, int) and 1 <= self.order <= MAX_PADE_ORDER):
            raise ValueError(f"Pade order K must be an integer from 1 to {MAX_PADE_ORDER}, got {self.order!r} "
                             f"(higher orders lose all accuracy in double precision)")

    @classmethod
    def parse(cls, spec: str | DelayMethod) -> DelayMethod:
        """Read ``exact``, ``taylor`` or ``pade:K``."""
        if isinstance(spec, DelayMethod):
            return spec
        text = spec.strip().lower()
        if text in ("exact", "taylor"):
            return cls(text)
        m = re.fullmatch(r"pade:(-?\d+)", text)
        if not m:
            raise ValueError(f"unknown delay method {spec!r}: expected exact, pade:K (1 <= K <= "
                             f"{MAX_PADE_ORDER}) or taylor")
        return cls("pade", int(m.group(1)))

    @property
    def label(self) -> str:
        """The spec that :meth:`parse` reads back (``exact``, ``taylor``, ``pade:K``)."""
        return f"pade:{self.order}" if self.kind == "pade" else self.kind

    @property
    def is_exact(self) -> bool:
        """The delay factor is ``exp(-lambda tau)`` itself (no rational approximation)."""
        return self.kind == "exact"

    def factor(self, lam: npt.ArrayLike, tau: float) -> npt.NDArray[Any]:
        """The factor standing for ``exp(-lam tau)`` (NumPy broadcasting over ``lam``)."""
        lam = np.asarray(lam)
        if tau == 0:
            return np.ones_like(lam, dtype=complex)
        if self.kind == "exact":
            return np.exp(-lam * tau)
        if self.kind == "taylor":
            return 1 - lam * tau
        num, den = _pade(float(tau), self.order)
        return np.polyval(num, lam) / np.polyval(den, lam)

    def derivative(self, lam: npt.ArrayLike, tau: float) -> npt.NDArray[Any]:
        """``d factor / d lam``."""
        lam = np.asarray(lam)
        if tau == 0:
            return np.zeros_like(lam, dtype=complex)
        if self.kind == "exact":
            return -tau * np.exp(-lam * tau)
        if self.kind == "taylor":
            return np.full_like(lam, -tau, dtype=complex)
        num, den = _pade(float(tau), self.order)
        n, d = np.polyval(num, lam), np.polyval(den, lam)
        out: npt.NDArray[Any] = (np.polyval(np.polyder(num), lam) * d - n * np.polyval(np.polyder(den), lam)) / d**2
        return out

    def polynomials(self, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator (highest power first) of a rational treatment."""
        if tau == 0:
            return np.ones(1), np.ones(1)
        if self.kind == "taylor":
            return np.array([-tau, 1.0]), np.ones(1)
        if self.kind == "pade":
            return _pade(float(tau), self.order)
        raise ValueError("the exact delay factor is not rational")

    def symbolic(self, lam: sp.Expr, tau: sp.Expr) -> sp.Expr:
        """SymPy form of the factor (for Pade, the classical closed-form coefficients)."""
        if self.kind == "exact":
            return sp.exp(-lam * tau)
        if self.kind == "taylor":
            return 1 - lam * tau
        K = self.order
        c = [sp.factorial(2 * K - k) * sp.factorial(K) / (sp.factorial(2 * K) * sp.factorial(k)
             * sp.factorial(K - k)) for k in range(K + 1)]
        num = sum(ck * (-lam * tau) ** k for k, ck in enumerate(c))
        den = sum(ck * (lam * tau) ** k for k, ck in enumerate(c))
        return num / den
