"""Linear stability analysis of multi-platoon car-following models on a ring road.

The public names are loaded on first use (PEP 562), so that ``import stability`` and the
commands' ``--help`` do not pay for SymPy, SciPy and Numba until they are needed.

Examples
--------
>>> import stability
>>> stability.PlatoonModel("twoway").connection
'twoway'
"""

from __future__ import annotations

import sys
import types
from typing import TYPE_CHECKING, Any

from .command import version as _version
from .lazy import lazy_exports

__version__ = _version()

#: public name -> the module that defines it
_EXPORTS = {
    "Arrangement": "arrangement", "Platoon": "arrangement", "parse_arrangement": "arrangement",
    "CarFollowingModel": "base", "ovm": "base",
    "LongWaveCriterion": "criteria", "printed_criterion": "criteria", "theorem1": "criteria",
    "theorem2": "criteria", "wilson_ward": "criteria",
    "DelayMethod": "delays",
    "Equilibrium": "equilibrium", "equilibrium": "equilibrium",
    "StableIntervals": "intervals",
    "Couplings": "linear", "DelaySystem": "linear", "LinearRing": "linear",
    "StabilityMap": "maps", "stability_map": "maps",
    "fvdm": "models", "idm": "models", "load_model": "models", "model_from_expression": "models",
    "validate_law": "models",
    "NeutralSolver": "neutral", "StableSet": "neutral",
    "CosineOVF": "ovf", "OptimalVelocity": "ovf", "TanhOVF": "ovf",
    "CONNECTIONS": "options", "OPTIONS": "options",
    "PlatoonModel": "platoon", "Term": "platoon", "VehicleLaw": "platoon",
    "mode_roots": "roots", "rightmost_root": "roots", "ring_modes": "roots", "spectrum": "roots",
    "pade_realization": "state_space", "ring_state_space": "state_space",
    "string_state_space": "state_space",
    "OpenString": "string_stability", "PeakGain": "string_stability",
    "head_to_tail_response": "string_stability", "head_to_tail_transfer": "string_stability",
    "leader_response": "string_stability", "leader_transfer": "string_stability",
    "peak_gain": "string_stability",
    "Distribution": "vehicles", "VehicleClass": "vehicles", "VehicleRing": "vehicles", "load_ring": "vehicles",
}

__all__ = ["__version__", *_EXPORTS]


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)


class _Package(types.ModuleType):
    """The package's module type: ``stability.equilibrium`` stays the function when its
    module (of the same name) is imported, as with an eager ``from .equilibrium import``."""

    def __setattr__(self, name: str, value: Any) -> None:
        if isinstance(value, types.ModuleType) and _EXPORTS.get(name) == name:
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


if TYPE_CHECKING:  # the names as static analysers and IDEs see them
    from .arrangement import Arrangement as Arrangement, Platoon as Platoon, parse_arrangement as parse_arrangement
    from .base import CarFollowingModel as CarFollowingModel, ovm as ovm
    from .criteria import (
        LongWaveCriterion as LongWaveCriterion,
        printed_criterion as printed_criterion,
        theorem1 as theorem1,
        theorem2 as theorem2,
        wilson_ward as wilson_ward,
    )
    from .delays import DelayMethod as DelayMethod
    from .equilibrium import Equilibrium as Equilibrium, equilibrium as equilibrium
    from .intervals import StableIntervals as StableIntervals
    from .linear import Couplings as Couplings, DelaySystem as DelaySystem, LinearRing as LinearRing
    from .maps import StabilityMap as StabilityMap, stability_map as stability_map
    from .models import (
        fvdm as fvdm,
        idm as idm,
        load_model as load_model,
        model_from_expression as model_from_expression,
        validate_law as validate_law,
    )
    from .neutral import NeutralSolver as NeutralSolver, StableSet as StableSet
    from .options import CONNECTIONS as CONNECTIONS, OPTIONS as OPTIONS
    from .ovf import CosineOVF as CosineOVF, OptimalVelocity as OptimalVelocity, TanhOVF as TanhOVF
    from .platoon import PlatoonModel as PlatoonModel, Term as Term, VehicleLaw as VehicleLaw
    from .roots import (
        mode_roots as mode_roots,
        rightmost_root as rightmost_root,
        ring_modes as ring_modes,
        spectrum as spectrum,
    )
    from .state_space import (
        pade_realization as pade_realization,
        ring_state_space as ring_state_space,
        string_state_space as string_state_space,
    )
    from .string_stability import (
        OpenString as OpenString,
        PeakGain as PeakGain,
        head_to_tail_response as head_to_tail_response,
        head_to_tail_transfer as head_to_tail_transfer,
        leader_response as leader_response,
        leader_transfer as leader_transfer,
        peak_gain as peak_gain,
    )
    from .vehicles import (
        Distribution as Distribution,
        VehicleClass as VehicleClass,
        VehicleRing as VehicleRing,
        load_ring as load_ring,
    )
