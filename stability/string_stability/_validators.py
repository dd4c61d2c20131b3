"""Input checks of the open-string functions (:mod:`stability.string_stability`).

Each returns the normalized value or raises ValueError naming the argument and what it expects;
:mod:`stability.state_space` uses the same checks.
"""

from __future__ import annotations

from typing import cast

import numpy as np

from ..arrangement import Arrangement, parse_arrangement
from ..platoon import Connection, PlatoonModel

__all__ = ["as_model", "as_arrangement", "check_count", "check_point", "check_index"]


def as_model(model: PlatoonModel | str) -> PlatoonModel:
    """A :class:`~stability.platoon.PlatoonModel`, or a connection name (``"ovm"``, ``"none"``,
    ...) with defaults.

    Examples
    --------
    >>> as_model("front").connection
    'front'
    """
    if isinstance(model, PlatoonModel):
        return model
    if isinstance(model, str):
        return PlatoonModel(cast(Connection, model))  # raises on an unknown connection, naming the choices
    raise ValueError(f"model must be a PlatoonModel or a connection name, got {model!r}")


def as_arrangement(arrangement: Arrangement | str | int) -> Arrangement:
    """An :class:`~stability.arrangement.Arrangement`, a spec for
    :func:`~stability.arrangement.parse_arrangement` (``"6,1,1"``; ``1`` is an HDV) or a platoon
    size ``N`` for :meth:`~stability.arrangement.Arrangement.uniform` (``1`` a connected CAV).

    Examples
    --------
    >>> as_arrangement("6,1,1").size, as_arrangement(4).label
    (8, '4')
    """
    if isinstance(arrangement, Arrangement):
        return arrangement
    if isinstance(arrangement, str):
        return parse_arrangement(arrangement)
    if isinstance(arrangement, (int, np.integer)) and not isinstance(arrangement, bool):
        return Arrangement.uniform(int(arrangement))
    raise ValueError(f"arrangement must be an Arrangement, a spec like '6,1,1' or a platoon size, "
                     f"got {arrangement!r}")


def check_count(value: object, name: str) -> int:
    """``value`` as an int, or ValueError unless it is an integer ``>= 1``.

    Examples
    --------
    >>> check_count(3, "number of cells K")
    3
    >>> check_count(0, "number of cells K")
    Traceback (most recent call last):
    ...
    ValueError: number of cells K must be an integer >= 1, got 0
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def check_point(h: float, a: float) -> tuple[float, float]:
    """The equilibrium headway ``h`` (m) and sensitivity ``a`` (1/s) as floats, each finite and ``> 0``.

    Examples
    --------
    >>> check_point(22, 0.6)
    (22.0, 0.6)
    """
    for name, val, unit in (("headway h", h, "m"), ("sensitivity a", a, "1/s")):
        if not (isinstance(val, (int, float, np.floating, np.integer)) and np.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be a finite number > 0 {unit}, got {val!r}")
    return float(h), float(a)


def check_index(value: object, size: int, name: str) -> int:
    """``value`` as an int, or ValueError unless it is a vehicle index in ``0..size - 1``.

    Examples
    --------
    >>> check_index(2, 8, "output vehicle")
    2
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < size:
        raise ValueError(f"{name} must be an integer in 0..{size - 1} (rear to front), got {value!r}")
    return int(value)
