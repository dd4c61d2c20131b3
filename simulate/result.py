"""The result of a ring-road run: trajectories, metrics, and the ``.npz`` file format.

The file :meth:`SimulationResult.save` writes holds the arrays ``t``, ``x``, ``v``,
``headway`` (``(time, vehicle)``), ``final_x``, ``final_v``, ``eq_headway``, ``eq_speed`` and
``elapsed``, and JSON strings: ``parameters`` (:meth:`SimulationResult.parameters`),
``summary`` (:meth:`SimulationResult.summary`), ``metrics`` (the same, non-finite values kept)
and ``config`` (the configuration with a description of the base law, from which
:meth:`SimulationResult.load` rebuilds it). Nothing in it is pickled.
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from dataclasses import asdict, dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, cast

import numpy as np

from stability.io import atomic_output

from .config import DelayNoise, Perturbation, RingConfig
from .metrics import Summary, ring_headways, speed_envelope

if TYPE_CHECKING:  # xarray is imported where it is used: ``import simulate`` stays light
    import xarray

    from stability.base import CarFollowingModel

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
        config = self.config.to_dict()
        config["base_law"] = _describe_base(self.config.model.base)
        np.savez_compressed(
            file,
            t=self.t, x=self.x, v=self.v, headway=self.headway,
            final_x=self.final_x, final_v=self.final_v,
            eq_headway=self.eq_headway, eq_speed=np.float64(self.eq_speed),
            elapsed=np.float64(self.elapsed),
            parameters=np.array(json.dumps(self.parameters())),
            summary=np.array(json.dumps(self.summary())),
            # the metrics as they are (NaN and infinity kept), for load
            metrics=np.array(json.dumps(asdict(self.metrics))),
            config=np.array(json.dumps(config)),
        )

    @classmethod
    def load(cls, path: str | Path, config: RingConfig | None = None) -> SimulationResult:
        """The result :meth:`save` wrote to ``path``.

        Parameters
        ----------
        path : str or Path
            A ``.npz`` file written by :meth:`save`.
        config : RingConfig, optional
            The run's configuration, for a file whose base law cannot be rebuilt from its
            description (a law outside the expression whitelist of
            :func:`stability.models.model_from_expression`, or a file from before this method
            existed). It must describe the same run as the file's parameters.

        Returns
        -------
        SimulationResult
            Equal field by field to the one saved; the configuration is rebuilt (an equal
            :meth:`~simulate.config.RingConfig.to_dict`, not the same objects).

        Raises
        ------
        ValueError
            The configuration cannot be rebuilt, or ``config`` describes another run.

        Examples
        --------
        >>> import os, tempfile
        >>> from simulate import RingConfig, simulate
        >>> run = simulate(RingConfig(vehicles=20, L=440.0, T=5.0))
        >>> path = run.save(os.path.join(tempfile.mkdtemp(), "run.npz"))
        >>> back = SimulationResult.load(path)
        >>> bool(np.array_equal(back.x, run.x)), back.config.to_dict() == run.config.to_dict()
        (True, True)
        """
        with np.load(path, allow_pickle=False) as data:
            arrays: dict[str, Any] = {k: data[k] for k in data.files}
        parameters = json.loads(str(arrays["parameters"]))
        stored = json.loads(str(arrays["config"])) if "config" in arrays else None
        if config is None:
            if stored is None:
                raise ValueError(f"{path}: written before SimulationResult.load existed, the file does "
                                 f"not describe the base law: pass config=RingConfig(...) of the run")
            config = _config_from(stored, path)
        wanted = {k: v for k, v in (stored or parameters).items() if k not in ("seed", "base_law")}
        have = {k: v for k, v in config.to_dict().items() if k != "seed"}
        if stored is not None and stored.get("base_law") is not None:  # the law's parameters too
            wanted["base_law"] = stored["base_law"]
            have["base_law"] = _describe_base(config.model.base)
        if have != wanted:
            diff = sorted(k for k in set(have) | set(wanted) if have.get(k) != wanted.get(k))
            raise ValueError(f"{path}: the configuration differs from the file's in {', '.join(diff)}")
        if "metrics" in arrays:
            metrics = Summary(**json.loads(str(arrays["metrics"])))
        else:  # the JSON summary writes non-finite numbers as null
            summ = json.loads(str(arrays["summary"]))
            optional = ("settling_time", "nonfinite_time", "vehicles_braked", "jams")
            kwargs: dict[str, Any] = {k: (math.nan if v is None and k not in optional else v)
                                    for k, v in summ.items()}
            metrics = Summary(**kwargs)
        return cls(config, int(parameters["seed"]), arrays["t"], arrays["x"], arrays["v"],
                   arrays["eq_headway"], float(arrays["eq_speed"]), metrics, arrays["final_x"],
                   arrays["final_v"], float(arrays["elapsed"]) if "elapsed" in arrays else 0.0)

    def to_xarray(self) -> xarray.Dataset:
        """The trajectories as an :class:`xarray.Dataset` over ``(time, vehicle)``.

        Variables ``x`` (positions, m), ``headway`` (m) and ``v`` (speeds, m/s) over
        ``(time, vehicle)``; ``eq_headway``, ``final_x`` and ``final_v`` over ``vehicle``.
        ``attrs`` hold the run's parameters (:meth:`parameters`, nested entries flattened as
        ``perturbation_mode``...), the equilibrium speed, the elapsed time and the metrics
        (``summary_settled``...); ``None`` is written ``"none"`` and booleans ``"true"`` /
        ``"false"``, so the Dataset can be written to netCDF as it is.

        Examples
        --------
        >>> from simulate import RingConfig, simulate
        >>> ds = simulate(RingConfig(vehicles=20, L=440.0, T=5.0)).to_xarray()
        >>> ds["x"].dims, ds["v"].attrs["units"], ds.attrs["vehicles"]
        (('time', 'vehicle'), 'm/s', 20)
        """
        import xarray as xr

        tv, veh = ("time", "vehicle"), ("vehicle",)
        data = {
            "x": (tv, self.x, {"long_name": "position (unwrapped)", "units": "m"}),
            "headway": (tv, self.headway, {"long_name": "headway to the vehicle ahead", "units": "m"}),
            "v": (tv, self.v, {"long_name": "speed", "units": "m/s"}),
            "eq_headway": (veh, self.eq_headway, {"long_name": "equilibrium headway", "units": "m"}),
            "final_x": (veh, self.final_x, {"long_name": "position at T", "units": "m"}),
            "final_v": (veh, self.final_v, {"long_name": "speed at T", "units": "m/s"}),
        }
        coords = {"time": ("time", self.t, {"long_name": "time", "units": "s"}),
                  "vehicle": ("vehicle", np.arange(self.x.shape[1]),
                              {"long_name": "vehicle (0: rear of the first cell; i + 1 ahead of i)"})}
        attrs = _flat_attrs(self.parameters())
        attrs.update(eq_speed=float(self.eq_speed), elapsed=float(self.elapsed))
        attrs.update(_flat_attrs(self.summary(), prefix="summary_"))
        return xr.Dataset(data, coords, attrs)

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
    summary as dictionaries.

    .. deprecated:: 0.1
        Use :meth:`SimulationResult.load`, which returns the :class:`SimulationResult` (its
        fields are the arrays); ``load_npz`` will be removed in the next release.
    """
    warnings.warn("simulate.load_npz is deprecated: use SimulationResult.load(path), which returns the "
                  "SimulationResult", DeprecationWarning, stacklevel=2)
    with np.load(path, allow_pickle=False) as data:
        out: dict[str, Any] = {k: data[k] for k in data.files}
    out["parameters"] = json.loads(str(out["parameters"]))
    out["summary"] = json.loads(str(out["summary"]))
    return out


def _flat_attrs(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """netCDF-ready attributes: nested dictionaries flattened, ``None`` as ``"none"``,
    booleans as ``"true"`` / ``"false"``."""
    out: dict[str, Any] = {}
    for k, val in d.items():
        if isinstance(val, dict):
            out.update(_flat_attrs(val, f"{prefix}{k}_"))
        elif val is None:
            out[prefix + k] = "none"
        elif isinstance(val, (bool, np.bool_)):
            out[prefix + k] = "true" if val else "false"
        else:
            out[prefix + k] = val
    return out


def _describe_base(base: CarFollowingModel) -> dict[str, Any] | None:
    """The base law as text that :func:`_base_from` reads back: the expression (with ``V(h)``
    where the law has an OVF template), the parameters and their symbols' assumptions, the OVF,
    the headway range, and the law itself (to check the reading); ``None`` for an OVF that is
    neither the cosine nor the tanh one."""
    from stability import CosineOVF, TanhOVF

    ovf: Any = None
    if base.ovf is not None:
        if base.template is None or type(base.ovf) not in (CosineOVF, TanhOVF):
            return None
        kind = "cosine" if isinstance(base.ovf, CosineOVF) else "tanh"
        ovf = {"kind": kind, **{f.name: float(getattr(base.ovf, f.name))
                                for f in dataclasses.fields(base.ovf) if f.init}}
    expr = base.template if base.ovf is not None else base.acceleration
    return {"name": base.name, "acceleration": _exact_text(expr), "law": _exact_text(base.law),
            "parameters": {str(k): float(v) for k, v in base.parameters.items()},
            # a symbol's assumptions (positive...) change how SymPy evaluates the law
            "assumptions": {str(k): {q: bool(x) for q, x in k.assumptions0.items()}
                            for k in base.parameters},
            "ovf": ovf, "headway_range": None if base.headway_range is None else list(base.headway_range)}


def _exact_text(expr: Any) -> str:
    """``expr`` as text with every float written to full precision (``repr``: it reads back
    to the same double)."""
    from sympy.printing.str import StrPrinter

    class Exact(StrPrinter):  # type: ignore[misc]  # SymPy has no type information
        def _print_Float(self, f: Any) -> str:
            return repr(float(f))

    return cast(str, Exact().doprint(expr))


def _base_from(law: dict[str, Any]) -> CarFollowingModel:
    """The base law of :func:`_describe_base`'s description, read by the whitelist parser
    (never evaluated as code), its parameters as the original symbols."""
    import sympy as sp

    from stability import CarFollowingModel, CosineOVF, TanhOVF
    from stability.base import V_function
    from stability.expression import parse_expression
    from stability.symbols import h

    names = list(law["parameters"])
    expr = parse_expression(law["acceleration"], names)
    syms = {k: sp.Symbol(k, **law["assumptions"][k]) for k in names}
    expr = expr.subs({s: syms[str(s)] for s in expr.free_symbols if str(s) in syms}, simultaneous=True)
    params = {syms[k]: float(x) for k, x in law["parameters"].items()}
    # a (lo, hi) pair: _describe_base writes list(base.headway_range)
    hr = cast("tuple[float, float] | None",
              None if law["headway_range"] is None else tuple(map(float, law["headway_range"])))
    if law["ovf"] is None:
        return CarFollowingModel(expr, params, name=law["name"], headway_range=hr)
    spec = dict(law["ovf"])
    V = {"cosine": CosineOVF, "tanh": TanhOVF}[spec.pop("kind")](**spec)
    return CarFollowingModel(expr.subs(V_function(h), V.expression), params, name=law["name"], ovf=V,
                             template=expr, headway_range=hr)


def _config_from(d: dict[str, Any], path: str | Path) -> RingConfig:
    """The :class:`RingConfig` of a file's ``config`` entry (see :meth:`SimulationResult.to_npz`)."""
    from stability import PlatoonModel, parse_arrangement

    if d.get("vehicle_ring") is not None:  # every vehicle's law: the file describes, not rebuilds, them
        raise ValueError(f"{path}: a heterogeneous ring (vehicle_ring) cannot be rebuilt from the file: "
                         f"pass config=RingConfig(..., vehicle_ring=...) of the run")
    law = d.get("base_law")
    if law is None:
        raise ValueError(f"{path}: the base law {d.get('base')!r} cannot be rebuilt from the file "
                         f"(an OVF other than the cosine or tanh one): pass config=RingConfig(...) of the run")
    try:
        base = _base_from(law)
    except ValueError as exc:
        raise ValueError(f"{path}: the base law {law['name']!r} cannot be rebuilt ({exc}): pass "
                         f"config=RingConfig(...) of the run") from None
    if _exact_text(base.law) != law["law"]:  # the text did not read back to the same law
        raise ValueError(f"{path}: the base law {law['name']!r} does not read back exactly from its "
                         f"description: pass config=RingConfig(...) of the run")
    model = PlatoonModel(d["connection"], base=base, p=d["p"], delay=d["delay"], delay_bwd=d["delay_bwd"],
                         delay_target=d["delay_target"], reaction_delay=d["reaction_delay"])
    noise = None if d["delay_noise"] is None else DelayNoise(**d["delay_noise"])
    scalars = {k: d[k] for k in ("vehicles", "L", "T", "dt", "a", "a_max", "a_brake", "tau_safe",
                                 "vehicle_length", "cap_acceleration", "emergency_braking",
                                 "nonnegative_speed", "seed", "save_interval", "settle_tol")}
    return RingConfig(model=model, arrangement=parse_arrangement(d["arrangement"]),
                      perturbation=Perturbation(**d["perturbation"]), delay_noise=noise,
                      integrator=d.get("integrator", "euler"), **scalars)  # (the key only for RK4 runs)
