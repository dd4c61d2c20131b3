"""The result of a ring-road run: trajectories, metrics, and the ``.npz`` file format."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from stability.io import atomic_output

from .config import RingConfig
from .metrics import Summary, ring_headways, speed_envelope

__all__ = ["SimulationResult", "load_npz", "NPZ_SUFFIXES"]

#: File names :meth:`SimulationResult.save` accepts.
NPZ_SUFFIXES = (".npz",)


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Trajectories and metrics of one run.

    Attributes
    ----------
    config : RingConfig
        The run's parameters.
    seed : int
        The seed actually used (equal to ``config.seed`` unless that was ``None``).
    t : ndarray, shape (frames,)
        Stored times, s.
    x, v : ndarray, shape (frames, vehicles)
        Unwrapped positions (m, non-decreasing in time when speeds are kept ``>= 0``) and
        speeds (m/s). Vehicle ``i + 1`` is ahead of ``i``; vehicle 0 is the rear of the first cell.
    eq_headway : ndarray, shape (vehicles,)
        Equilibrium headways, m.
    eq_speed : float
        Equilibrium speed, m/s.
    metrics : Summary
        Metrics measured at every time step.
    final_x, final_v : ndarray, shape (vehicles,)
        State at ``T`` (stored even when ``T`` is not a save time).
    elapsed : float
        Wall-clock seconds of the time stepping (shared by a batch).
    """

    config: RingConfig
    seed: int
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    eq_headway: np.ndarray
    eq_speed: float
    metrics: Summary
    final_x: np.ndarray
    final_v: np.ndarray
    elapsed: float = field(default=0.0)

    @cached_property
    def headway(self) -> np.ndarray:
        """Headways ``x_{i+1} - x_i`` (m), shape ``(frames, vehicles)``."""
        return ring_headways(self.x, self.config.L)

    def speed_range(self) -> tuple[np.ndarray, np.ndarray]:
        """Minimum and maximum speed over vehicles at each stored time, m/s."""
        return speed_envelope(self.v)

    def summary(self) -> dict[str, Any]:
        """The metrics as a JSON-ready dictionary (``settled``, ``settling_time``, ...)."""
        return self.metrics.to_dict()

    def parameters(self) -> dict[str, Any]:
        """The run's parameters, with the seed used."""
        out = self.config.to_dict()
        out["seed"] = self.seed
        return out

    def to_npz(self, file: BinaryIO) -> None:
        """Write the ``.npz`` content (see :meth:`save`) to an open binary file."""
        np.savez_compressed(
            file,
            t=self.t, x=self.x, v=self.v, headway=self.headway,
            final_x=self.final_x, final_v=self.final_v,
            eq_headway=self.eq_headway, eq_speed=np.float64(self.eq_speed),
            parameters=np.array(json.dumps(self.parameters())),
            summary=np.array(json.dumps(self.summary())),
        )

    def save(self, path: str | Path) -> Path:
        """Write ``t``, ``x``, ``v``, ``headway`` (``(time, vehicle)``), the final state, the
        equilibrium, the metrics and the parameters (JSON strings) to a ``.npz`` file.

        The file is written at exactly ``path``, atomically (:func:`stability.io.atomic_output`):
        a failed write leaves no partial file and an existing file untouched.

        Raises
        ------
        ValueError
            ``path`` does not end in ``.npz``, is a folder, a device or in a missing folder.
        """
        # through an open file: given a name, numpy appends ".npz" to one without it
        with atomic_output(path, suffix_check=NPZ_SUFFIXES) as tmp, open(tmp, "wb") as fh:
            self.to_npz(fh)
        return Path(path)


def load_npz(path: str | Path) -> dict[str, Any]:
    """Read a file written by :meth:`SimulationResult.save`: arrays, and the parameters and
    summary as dictionaries."""
    with np.load(path, allow_pickle=False) as data:
        out: dict[str, Any] = {k: data[k] for k in data.files}
    out["parameters"] = json.loads(str(out["parameters"]))
    out["summary"] = json.loads(str(out["summary"]))
    return out
