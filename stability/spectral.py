"""Characteristic roots of a linear delay system by pseudospectral collocation.

The delay system ``u'(t) = sum_j B_j u(t - lags_j)`` generates a semigroup on the state space
of functions on ``[-tau, 0]`` (``tau = max(lags)``); its infinitesimal generator ``A`` acts as
``A phi = phi'`` with domain ``phi'(0) = sum_j B_j phi(-lags_j)``, and its spectrum is exactly
the set of characteristic roots (zeros of ``det(lambda I - sum_j B_j exp(-lambda lags_j))``).

Following Breda, Maset & Vermiglio (SIAM J. Sci. Comput. 27, 2005), the method behind
DDE-BIFTOOL and TRACE-DDE, ``A`` is discretized on the ``N + 1`` Chebyshev extremal points
``theta_k = tau (cos(k pi / N) - 1) / 2`` (``theta_0 = 0``, ``theta_N = -tau``): rows
``k = 1..N`` are the Chebyshev differentiation matrix and row ``0`` is the system's equation,
each delayed state ``phi(-lags_j)`` being the Lagrange interpolant through the nodes. The
rightmost eigenvalues of the ``(N + 1) d`` square matrix converge spectrally fast to the
rightmost characteristic roots.
"""

from __future__ import annotations

import numbers

import numpy as np

from .linear import DelaySystem

__all__ = ["spectral_eigenvalues"]


def _chebyshev(N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Extremal points ``cos(k pi / N)`` (descending), differentiation matrix, barycentric weights."""
    k = np.arange(N + 1)
    x = np.sin(np.pi * (N - 2 * k) / (2 * N))  # = cos(k pi / N), symmetric to rounding
    w = (-1.0) ** k
    w[[0, -1]] *= 0.5
    dx = x[:, None] - x[None, :]
    np.fill_diagonal(dx, 1.0)
    D = (w[None, :] / w[:, None]) / dx  # D_ij = (w_j / w_i) / (x_i - x_j) for i != j
    np.fill_diagonal(D, 0.0)
    np.fill_diagonal(D, -D.sum(axis=1))  # rows of D annihilate constants
    return x, D, w


def _lagrange_row(t: float, x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Values at ``t`` of the Lagrange basis polynomials on nodes ``x`` (barycentric form)."""
    diff = t - x
    hit = np.flatnonzero(diff == 0.0)
    if hit.size:
        row = np.zeros_like(x)
        row[hit[0]] = 1.0
        return row
    terms = w / diff
    return terms / terms.sum()


def spectral_eigenvalues(system: DelaySystem, nodes: int = 24) -> np.ndarray:
    """Approximate characteristic roots of a delay system by Chebyshev collocation.

    Parameters
    ----------
    system : DelaySystem
        ``u'(t) = sum_j B_j u(t - lags_j)`` with ``d x d`` matrices and lags ``>= 0``.
    nodes : int, default 24
        Degree ``N >= 2`` of the collocation polynomial (``N + 1`` Chebyshev extremal points on
        ``[-tau_max, 0]``). The rightmost roots converge spectrally in ``N``; roots with
        ``|Im lambda| tau_max`` large compared with ``N`` are not resolved.

    Returns
    -------
    numpy.ndarray
        The ``(N + 1) d`` eigenvalues of the discretized generator (complex), sorted by
        decreasing real part. Without a positive lag, the ``d`` eigenvalues of ``sum_j B_j``.

    Raises
    ------
    ValueError
        If ``nodes`` is not an integer ``>= 2``, or the lags are not finite and ``>= 0``.

    Examples
    --------
    ``u'(t) = -u(t - 1)``: the rightmost roots are ``W_0(-1)`` and its conjugate.

    >>> import numpy as np
    >>> from stability import DelaySystem
    >>> system = DelaySystem((0.0, 1.0), (np.zeros((1, 1)), -np.ones((1, 1))))
    >>> ev = spectral_eigenvalues(system, nodes=20)
    >>> ev.shape
    (21,)
    >>> print(f"{ev[0].real:.8f} {abs(ev[0].imag):.8f}")
    -0.31813151 1.33723570
    """
    if isinstance(nodes, bool) or not isinstance(nodes, numbers.Integral) or nodes < 2:
        raise ValueError(f"nodes must be an integer >= 2, got {nodes!r}")
    N = int(nodes)
    lags = np.asarray(system.lags, dtype=float)
    mats = [np.asarray(B, dtype=complex) for B in system.matrices]
    if len(mats) != lags.size or lags.size == 0:
        raise ValueError(f"need one matrix per lag, got {lags.size} lags and {len(mats)} matrices")
    if not np.all(np.isfinite(lags)) or np.any(lags < 0):
        raise ValueError(f"lags must be finite and >= 0, got {system.lags!r}")
    d = system.dimension
    tau = float(lags.max())
    if tau == 0.0:
        return _sorted(np.linalg.eigvals(sum(mats)))

    x, D, w = _chebyshev(N)
    eye = np.eye(d)
    A = np.empty(((N + 1) * d, (N + 1) * d), dtype=complex)
    A[d:] = np.kron(D[1:] * (2.0 / tau), eye)  # d/dtheta = (2 / tau) d/dx in the interior rows
    top = np.zeros((d, (N + 1) * d), dtype=complex)
    for lag, B in zip(lags, mats):
        top += np.kron(_lagrange_row(1.0 - 2.0 * lag / tau, x, w)[None, :], B)  # x(theta = -lag)
    A[:d] = top
    return _sorted(np.linalg.eigvals(A))


def _sorted(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=complex)
    return values[np.argsort(-values.real, kind="stable")]
