"""The linearized ring road, and the open string, as python-control state-space systems.

For controller design and the rest of python-control's toolbox (``control.bode``,
``control.lqr``, ``control.feedback``, ...). The systems are assembled from the engine's own
linearization (:meth:`~stability.linear.LinearRing.couplings`): vehicle ``i``'s linearized law is

    xi_i'' = R_r[ sum_lag R_lag( sum_e c_e (d/dt)^{k_e} xi_{j_e} ) ] + w_i,

where the inner sum runs over the couplings of vehicle ``i`` with communication delay ``lag``,
``R_tau`` stands for ``exp(-s tau)`` and ``R_r`` for the reaction time.

Realisation of the delays
-------------------------
Without delays the system is exact (``A`` is the ring's Jacobian). With delays each delay
element is replaced by the Pade approximant ``[K/K]`` of ``control.pade(tau, K)``
(``method="pade:K"``, the engine's :class:`~stability.delays.DelayMethod`), realised as a SISO
state-space block of order ``K``: the controllable canonical form of ``num/den``, then a
diagonal similarity from ``scipy.linalg.matrix_balance`` (the canonical form alone is badly
scaled: its coefficients grow like ``tau^-K``). One block per vehicle and distinct delay value,
fed with the sum of that vehicle's couplings with that delay (the forward and backward links of
a two-way leader with ``tau_f = tau_b`` share one block: by linearity the same transfer, with
half the states and no unobservable copy of the Pade poles), and one block per vehicle for the
reaction time. The disturbance ``w_i`` enters undelayed.

Exact delays have no finite state space: ``method="exact"`` is accepted only for an undelayed
model, and the first-order ``taylor`` treatment (``1 - s tau``) is not proper.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

from .arrangement import Arrangement
from .delays import DelayMethod
from .linear import LinearRing
from .platoon import PlatoonModel
from .string_stability import DEFAULT_PADE, OpenString
from .string_stability._validators import as_arrangement, as_model, check_count, check_index, check_point

if TYPE_CHECKING:
    import control

__all__ = ["pade_realization", "ring_state_space", "string_state_space"]


def pade_realization(tau: float, method: DelayMethod | str = DEFAULT_PADE
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C, D)`` of the Pade approximant of ``exp(-s tau)`` (module docstring).

    Parameters
    ----------
    tau : float
        Delay, s, ``> 0``.
    method : DelayMethod or str
        ``"pade:K"``.

    Examples
    --------
    >>> import numpy as np
    >>> A, B, C, D = pade_realization(0.5, "pade:3")
    >>> s = 0.4j
    >>> G = (C @ np.linalg.solve(s * np.eye(3) - A, B) + D)[0, 0]
    >>> bool(abs(G - np.exp(-s * 0.5)) < 1e-7)
    True
    """
    method = DelayMethod.parse(method)
    if method.kind != "pade":
        raise ValueError(f"a delay element needs a Pade approximant: expected 'pade:K' (K >= 1), "
                         f"got {method.label!r}")
    if not (np.isfinite(tau) and tau > 0):
        raise ValueError(f"delay tau must be a finite number > 0 s, got {tau!r}")
    num, den = (np.asarray(p, dtype=float) for p in method.polynomials(float(tau)))
    K = den.size - 1
    num = np.pad(num, (K + 1 - num.size, 0)) / den[0]
    den = den / den[0]
    D = num[0]
    rest = num[1:] - D * den[1:]  # strictly proper part, s^{K-1} .. s^0
    A = np.zeros((K, K))
    A[0] = -den[1:]
    A[1:, :-1] = np.eye(K - 1)
    B = np.zeros((K, 1))
    B[0, 0] = 1.0
    C = rest[None, :]
    _, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    return A * (1 / scale)[:, None] * scale[None, :], B / scale[:, None], C * scale[None, :], np.array([[D]])


def _assemble(n: int, base: int, n_in: int, row: np.ndarray, state: np.ndarray, inp: np.ndarray,
              lag: np.ndarray, coef: np.ndarray, reaction: float, method: DelayMethod,
              label: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``A, B`` and the delay states' names of ``n`` vehicles whose couplings read base state
    ``state[e]`` (or, where ``state[e] < 0``, input ``inp[e]``); positions are base states
    ``0..n-1`` and speeds ``n..2n-1``."""
    keep = coef != 0
    row, state, inp, lag, coef = row[keep], state[keep], inp[keep], lag[keep], coef[keep]
    delayed = bool(np.any(lag > 0) or reaction > 0)
    if delayed and method.kind != "pade":
        raise ValueError(f"{label} has delays, which need rational, proper delay elements: expected "
                         f"method 'pade:K' (K >= 1), got {method.label!r}")
    blocks = sorted({(int(i), float(t)) for i, t in zip(row, lag) if t > 0})
    if reaction > 0:
        blocks += [(i, -1.0) for i in range(n)]  # -1 marks the reaction-time block
    real = {t: pade_realization(t if t > 0 else reaction, method) for _, t in blocks}
    size = {t: r[0].shape[0] for t, r in real.items()}
    offset, names, total = {}, [], base
    for i, t in blocks:
        offset[(i, t)] = total
        tag = f"react_v{i}" if t < 0 else f"pade_v{i}_tau{t:g}"
        names += [f"{tag}_{j}" for j in range(size[t])]
        total += size[t]
    A = np.zeros((total, total))
    B = np.zeros((total, n_in))
    A[np.arange(n), n + np.arange(n)] = 1.0  # positions' derivatives are the speeds

    def signal(sel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The linear form (over states, over inputs) of a sum of couplings."""
        s, u = np.zeros(total), np.zeros(n_in)
        np.add.at(s, state[sel & (state >= 0)], coef[sel & (state >= 0)])
        np.add.at(u, inp[sel & (state < 0)], coef[sel & (state < 0)])
        return s, u

    def through(block: tuple[int, float], s: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Feed the form ``(s, u)`` into ``block``; return the form of the block's output."""
        Ab, Bb, Cb, Db = real[block[1]]
        k = offset[block]
        sl = slice(k, k + Ab.shape[0])
        A[sl, sl] += Ab
        A[sl] += Bb @ s[None, :]
        B[sl] += Bb @ u[None, :]
        out_s = Db[0, 0] * s
        out_s[sl] += Cb[0]
        return out_s, Db[0, 0] * u

    for i in range(n):
        mine = row == i
        s, u = signal(mine & (lag == 0))
        for t in sorted(set(lag[mine & (lag > 0)].tolist())):
            ds, du = through((i, t), *signal(mine & (lag == t)))
            s, u = s + ds, u + du
        if reaction > 0:
            s, u = through((i, -1.0), s, u)
        A[n + i] += s
        B[n + i] += u
    return A, B, names


def ring_state_space(model: PlatoonModel | str, arrangement: Arrangement | str | int, h: float, a: float,
                     cells: int = 1, *, method: DelayMethod | str = DEFAULT_PADE) -> control.StateSpace:
    """The linearized ring of ``cells`` cells (``M = cells n`` vehicles) as a state space.

    Parameters
    ----------
    model, arrangement : PlatoonModel or str, Arrangement or str or int
        As for :class:`~stability.string_stability.OpenString` (here ``delay_target="remote"``
        is supported too: each term is linearized at its own steady state).
    h, a : float
        Mean headway (m) and sensitivity (1/s).
    cells : int
        Cells around the ring (``>= 1``).
    method : DelayMethod or str
        ``"pade:K"`` for the delays; ignored without delays (then also ``"exact"``).

    Returns
    -------
    control.StateSpace
        States ``x0..x{M-1}`` (position deviations, m), ``v0..v{M-1}`` (speed deviations, m/s),
        then the delay blocks' states (``pade_v{i}_tau{tau}_{j}``, ``react_v{i}_{j}``). Inputs
        ``w0..w{M-1}``: an acceleration disturbance added to each vehicle's law, m/s^2.
        Outputs ``h0..h{M-1}``, the headway deviations ``xi_{i+1} - xi_i`` (vehicle ``M-1``'s
        vehicle ahead is vehicle 0), then ``v0..v{M-1}``. Vehicles are numbered rear to front
        within a cell, cell after cell in the direction of travel (vehicle ``i + 1`` is ahead of
        ``i``), as in :func:`stability.mixed.ring_jacobian`.

    Notes
    -----
    The eigenvalues of ``A`` are the ring's characteristic roots (all Fourier modes, with the
    same delay treatment; one root 0 is the translation of the whole ring), and the poles of
    the communication-delay blocks once more for the uniform mode ``theta = 0``: there no
    headway changes, nothing enters those blocks, and their own (Pade) poles stay eigenvalues,
    ``K`` per leader and delay value of one cell, all in the left half-plane.

    Examples
    --------
    >>> import numpy as np
    >>> sys = ring_state_space("twoway", 4, 22.0, 0.6, cells=3)
    >>> sys.nstates, sys.ninputs, sys.noutputs
    (24, 12, 24)
    >>> ev = np.linalg.eigvals(sys.A)
    >>> bool(abs(ev).min() < 1e-12)         # the translation root
    True
    """
    import control

    model, arr = as_model(model), as_arrangement(arrangement)
    h, a = check_point(h, a)
    m = check_count(cells, "number of cells")
    method = DelayMethod.parse(method)
    n = arr.size
    M = m * n
    cp = LinearRing(model, arr).couplings(h, a)
    c = np.repeat(np.arange(m), cp.row.size)  # every coupling in every cell
    row = np.tile(cp.row, m) + n * c
    col = np.tile(cp.col, m) + n * ((c + np.tile(cp.shift, m)) % m)
    state = col + M * np.tile(cp.order, m)
    A, B, names = _assemble(M, 2 * M, M, row, state, np.zeros_like(row), np.tile(cp.lag, m),
                            np.tile(cp.coefficient, m), cp.reaction_delay, method,
                            f"{model.label}")
    B[M:2 * M] += np.eye(M)  # the disturbances, undelayed
    C = np.zeros((2 * M, A.shape[0]))
    ahead = (np.arange(M) + 1) % M
    C[np.arange(M), ahead] += 1.0
    C[np.arange(M), np.arange(M)] -= 1.0
    C[M + np.arange(M), M + np.arange(M)] = 1.0
    return control.ss(A, B, C, np.zeros((2 * M, M)),
                      states=[f"x{i}" for i in range(M)] + [f"v{i}" for i in range(M)] + names,
                      inputs=[f"w{i}" for i in range(M)],
                      outputs=[f"h{i}" for i in range(M)] + [f"v{i}" for i in range(M)])


def string_state_space(model: PlatoonModel | str, arrangement: Arrangement | str | int, h: float, a: float,
                       cells: int = 1, *, output: int = 0,
                       method: DelayMethod | str = DEFAULT_PADE) -> control.StateSpace:
    """The open string of :func:`~stability.string_stability.head_to_tail_transfer` as a state space.

    Input ``v_in``: the speed deviation of the vehicle the string's front vehicle follows (its
    position deviation is the state ``x_in``, the integral of the input). Output ``v_out``: the
    speed deviation of string vehicle ``output``. The transfer function is the head-to-tail
    ``G(s)`` (speeds and positions give the same ``G``) with the same delay treatment; the state
    ``x_in`` adds one eigenvalue 0, a uniform shift of the input vehicle and the string, which
    ``v_out`` does not see (it cancels in ``G``).

    Returns
    -------
    control.StateSpace
        States ``x0..x{N-1}``, ``v0..v{N-1}`` (string vehicles rear to front), ``x_in``, then the
        delay blocks' states (as :func:`ring_state_space`).

    Examples
    --------
    >>> import numpy as np
    >>> from stability import PlatoonModel
    >>> from stability.string_stability import head_to_tail_response
    >>> m = PlatoonModel("twoway", delay=0.35)
    >>> sys = string_state_space(m, 4, 22.0, 0.6, cells=2, method="pade:3")
    >>> G = head_to_tail_response(m, 4, 22.0, 0.6, 0.4, cells=2, method="pade:3")
    >>> bool(abs(sys(0.4j) - G) < 1e-12)
    True
    """
    import control

    string = OpenString(model, arrangement, h, a, cells)
    out = check_index(output, string.size, "output vehicle")
    method = DelayMethod.parse(method)
    N = string.size
    cp = string.couplings()
    # the input vehicle (column N): its position is state 2N, its speed the input
    state = np.where(cp.col == N, np.where(cp.order == 0, 2 * N, -1), cp.col + N * cp.order)
    A, B, names = _assemble(N, 2 * N + 1, 1, cp.row, state, np.zeros_like(cp.row), cp.lag,
                            cp.coefficient, cp.reaction_delay, method, string.model.label)
    B[2 * N, 0] = 1.0  # x_in' = v_in
    C = np.zeros((1, A.shape[0]))
    C[0, N + out] = 1.0
    return control.ss(A, B, C, np.zeros((1, 1)),
                      states=[f"x{i}" for i in range(N)] + [f"v{i}" for i in range(N)] + ["x_in"] + names,
                      inputs=["v_in"], outputs=["v_out"])
