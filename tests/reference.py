"""Independent reference computations for the tests (no code shared with the engine's
linearization): the nonlinear ring's accelerations written out directly, its Jacobian by
central differences, and stability by the eigenvalues of the full 2M x 2M system."""

from __future__ import annotations

import numpy as np

from stability import Arrangement, PlatoonModel


def ring_accelerations(model: PlatoonModel, arrangement: Arrangement, M: int, L: float, a: float):
    """A function ``acc(x, v)`` of the whole ring (no delays), straight from the paper's laws."""
    laws = model.laws(arrangement) * (M // arrangement.size)
    f = model.base.numeric
    vals = model.values
    terms = [[(float(t.weight.subs(vals)), t.offset) for t in law.terms] for law in laws]

    def acc(x, v):
        out = np.zeros(M)
        for i, tl in enumerate(terms):
            for w, off in tl:
                j = (i + off) % M
                xj = x[j] + L * ((i + off) // M)
                g = abs(off)
                H = (xj - x[i]) / g if off > 0 else (x[i] - xj) / g
                DV = (v[j] - v[i]) / g if off > 0 else (v[i] - v[j]) / g
                out[i] += w * f(H, DV, v[i], a)
        return out

    return acc


def full_jacobian(model, arrangement, M, h, a, step=1e-6):
    """The 2M x 2M Jacobian of the ring at its uniform equilibrium, by central differences."""
    L = M * h
    acc = ring_accelerations(model, arrangement, M, L, a)
    x0 = h * np.arange(M)
    v0 = np.full(M, float(model.base.equilibrium_speed(h, a)))
    J = np.zeros((2 * M, 2 * M))
    J[:M, M:] = np.eye(M)
    for k in range(M):
        e = np.zeros(M)
        e[k] = step
        J[M:, k] = (acc(x0 + e, v0) - acc(x0 - e, v0)) / (2 * step)
        J[M:, M + k] = (acc(x0, v0 + e) - acc(x0, v0 - e)) / (2 * step)
    return J


class FullSystem:
    """The ring's full first-order system as a function of ``a`` (the OVM family is affine in a,
    so two finite-difference Jacobians give it exactly)."""

    def __init__(self, model, arrangement, M, h):
        self.J1 = full_jacobian(model, arrangement, M, h, 1.0)
        self.dJ = full_jacobian(model, arrangement, M, h, 2.0) - self.J1

    def growth_rate(self, a: float) -> float:
        """Largest real part of the eigenvalues, the translation root removed."""
        ev = np.linalg.eigvals(self.J1 + (a - 1.0) * self.dJ)
        ev = np.delete(ev, np.argmin(np.abs(ev)))
        return float(ev.real.max())


def stable_intervals_full(model, arrangement, M, h, a_max, samples=60, tol=1e-9):
    """Stable intervals of a in (0, a_max] from the full system: a scan, then bisection of
    every sign change of the growth rate (no monotonicity assumed)."""
    full = FullSystem(model, arrangement, M, h)
    grid = np.linspace(a_max / samples, a_max, samples)
    g = np.array([full.growth_rate(x) for x in grid])
    edges = []
    for k in np.flatnonzero(np.sign(g[:-1]) != np.sign(g[1:])):
        lo, hi = grid[k], grid[k + 1]
        glo = g[k]
        while hi - lo > tol * (1 + hi):
            mid = 0.5 * (lo + hi)
            gm = full.growth_rate(mid)
            if np.sign(gm) == np.sign(glo):
                lo, glo = mid, gm
            else:
                hi = mid
        edges.append(0.5 * (lo + hi))
    return grid, g, edges
