"""Counting zeros of analytic functions in rectangles by the argument principle.

For ``f`` analytic on and inside a closed contour and without zeros on it, the number of zeros
inside (with multiplicity) is the winding number of ``f`` along the contour: the total change
of ``arg f`` divided by ``2 pi``. The phase is sampled along the boundary and unwrapped, which
is reliable once consecutive samples differ in phase by well under ``pi``; the sampling is
doubled until that holds and the count is stable. (For a meromorphic ``f`` the count is zeros
minus poles.)
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable

import numpy as np

__all__ = ["count_roots", "winding_number"]

#: Largest admissible phase increment between consecutive boundary samples.
MAX_STEP = np.pi / 4


def _phase_steps(values: np.ndarray) -> np.ndarray:
    """Principal phase increments ``arg(v[k+1] / v[k])`` of a closed sequence (wrapping around)."""
    phase = np.angle(values)
    steps = np.diff(phase, append=phase[:1])
    return (steps + np.pi) % (2 * np.pi) - np.pi


def winding_number(values) -> int:
    """Winding number about 0 of the closed polygon through ``values``.

    Parameters
    ----------
    values : array_like of complex
        Samples ``f(z_0), ..., f(z_{m-1})`` along a closed curve, in order; the segment from the
        last back to the first closes it (repeating the first sample at the end is harmless).
        Consecutive samples must differ in phase by less than ``pi`` for the result to be the
        winding number of the underlying curve.

    Returns
    -------
    int
        The sum of the unwrapped phase increments divided by ``2 pi``.

    Raises
    ------
    ValueError
        If there are fewer than 3 samples, or a sample is zero or not finite.

    Examples
    --------
    >>> import numpy as np
    >>> z = np.exp(2j * np.pi * np.arange(64) / 64)
    >>> winding_number(z**3), winding_number(1 / z), winding_number(z + 2)
    (3, -1, 0)
    """
    v = np.asarray(values, dtype=complex).ravel()
    if v.size < 3:
        raise ValueError(f"need at least 3 samples of a closed curve, got {v.size}")
    if not np.all(np.isfinite(v)):
        raise ValueError("samples must be finite")
    if np.any(v == 0):
        raise ValueError("a sample is zero: the winding number about 0 is undefined")
    return int(round(_phase_steps(v).sum() / (2 * np.pi)))


def _boundary(re_min: float, re_max: float, im_min: float, im_max: float, points: int) -> np.ndarray:
    """About ``points`` samples of the rectangle's boundary, counterclockwise, corners included."""
    corners = [complex(re_min, im_min), complex(re_max, im_min), complex(re_max, im_max),
               complex(re_min, im_max)]
    perimeter = 2 * ((re_max - re_min) + (im_max - im_min))
    edges = []
    for a, b in zip(corners, corners[1:] + corners[:1]):
        m = max(2, math.ceil(points * abs(b - a) / perimeter))
        edges.append(a + (b - a) * np.arange(m) / m)
    return np.concatenate(edges)


def _integer(value, name: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def count_roots(func: Callable[[np.ndarray], np.ndarray], re_min: float, re_max: float,
                im_min: float, im_max: float, *, points: int = 2048, max_points: int = 2**18) -> int:
    """Number of zeros of an analytic function inside a rectangle (argument principle).

    Parameters
    ----------
    func : callable
        Analytic function, vectorized: ``func(z)`` for a 1-D complex array ``z`` returns an
        array of the same shape.
    re_min, re_max, im_min, im_max : float
        The rectangle ``re_min < Re z < re_max``, ``im_min < Im z < im_max``.
    points : int, default 2048
        Initial number of boundary samples (at least 16).
    max_points : int, default 2**18
        Largest number of samples tried before giving up.

    Returns
    -------
    int
        The number of zeros inside, counted with multiplicity.

    Raises
    ------
    ValueError
        On an empty or non-finite rectangle, bad sample counts, or a result of the wrong shape.
    RuntimeError
        If ``func`` vanishes or is not finite on the boundary, or the phase is still unresolved
        at ``max_points`` samples (typically a zero on, or extremely close to, the boundary).

    Notes
    -----
    The boundary is sampled with ``points`` points, then twice as many, and so on, until the
    largest phase increment between consecutive samples is below ``pi / 4`` and the count equals
    that of the previous (half as fine) sampling.

    Examples
    --------
    >>> import numpy as np
    >>> count_roots(lambda z: (z - 0.5) ** 2 * (z + 3j), -1, 1, -1, 1)
    2
    >>> count_roots(lambda z: z + np.exp(-z), -2, 1, -10, 10)  # W_0(-1) and its conjugate
    2
    """
    bounds = np.array([re_min, re_max, im_min, im_max], dtype=float)
    if not np.all(np.isfinite(bounds)) or not (re_min < re_max and im_min < im_max):
        raise ValueError(f"need finite re_min < re_max and im_min < im_max, got {tuple(bounds)}")
    points = _integer(points, "points", 16)
    max_points = _integer(max_points, "max_points", points)

    previous: int | None = None
    n = points
    while True:
        z = _boundary(bounds[0], bounds[1], bounds[2], bounds[3], n)
        f = np.asarray(func(z), dtype=complex)
        if f.shape != z.shape:
            raise ValueError(f"func returned shape {f.shape} for input of shape {z.shape}")
        if not np.all(np.isfinite(f)):
            raise RuntimeError("func is not finite on the boundary (a pole or overflow there)")
        if np.any(f == 0):
            zero = z[np.flatnonzero(f == 0)[0]]
            raise RuntimeError(f"func vanishes on the boundary at {zero}: move the rectangle")
        steps = _phase_steps(f)
        count = int(round(steps.sum() / (2 * np.pi)))
        if np.max(np.abs(steps)) < MAX_STEP and count == previous:
            return count
        previous = count
        if 2 * n > max_points:
            worst = z[np.argmax(np.abs(steps))]
            raise RuntimeError(
                f"phase along the boundary unresolved with {z.size} samples (largest jump near "
                f"{worst:.6g}): a zero probably lies on or very close to the boundary")
        n *= 2
