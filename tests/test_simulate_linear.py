"""Growth rates measured in the linear regime against the eigenvalues of the full ring.

The ``2M x 2M`` Jacobian is assembled here from the shared model's laws and the base law's
partial derivatives (:meth:`stability.CarFollowingModel.partials`), independently of the
simulator's kernel and of the stability engine.
"""

from __future__ import annotations

import numpy as np
import pytest

from simulate import Perturbation, RingConfig, headway_spread, simulate
from stability import Arrangement, PlatoonModel, equilibrium


def full_jacobian(model: PlatoonModel, arrangement, M: int, L: float, a: float) -> np.ndarray:
    """Linearization of the undelayed ring about its equilibrium, state ``(x, v)``."""
    laws = model.laws(arrangement)
    n, vals = len(laws), model.values
    eq = equilibrium(model, arrangement, L / M, a)
    gaps = np.tile(eq.headways, M // n)
    A = np.zeros((2 * M, 2 * M))
    for i in range(M):
        A[i, M + i] = 1.0
        for t in laws[i % n].terms:
            w, off = float(t.weight.subs(vals)), t.offset
            j = (i + off) % M
            span = np.arange(i, i + off) if off > 0 else np.arange(i + off, i)
            H = gaps[span % M].sum() / abs(off)
            fh, fdv, fv = (float(q) for q in model.base.partials(H, a, speed=eq.speed))
            A[M + i, j] += w * fh / off
            A[M + i, i] -= w * fh / off
            A[M + i, M + j] += w * fdv / off
            A[M + i, M + i] += w * (fv - fdv / off)
    return A


@pytest.mark.parametrize(
    "connection, N, dt, t1, t2, amplitude, rtol",
    [
        ("none", 4, 0.1, 200, 700, 1e-6, 0.05),
        ("front", 3, 0.1, 500, 1500, 1e-3, 0.02),
        ("twoway", 2, 0.05, 1000, 2000, 1e-3, 0.03),
    ],
)
def test_linear_growth_rate_matches_rightmost_eigenvalue(connection, N, dt, t1, t2, amplitude, rtol):
    model, arr = PlatoonModel(connection), Arrangement.uniform(N)
    ev = np.linalg.eigvals(full_jacobian(model, arr, 120, 2640.0, 0.6))
    growth = ev[np.abs(ev) > 1e-9].real.max()  # drop the translation root
    assert growth > 0
    cfg = RingConfig(model, arr, T=float(t2), dt=dt, perturbation=Perturbation(amplitude, amplitude),
                     save_interval=1.0).linear()
    res = simulate(cfg)
    spread = headway_spread(res.headway, res.eq_headway)
    measured = np.log(spread[t2] / spread[t1]) / (t2 - t1)
    assert measured == pytest.approx(growth, rel=rtol)
