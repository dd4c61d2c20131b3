"""Linear stability analysis of multi-platoon car-following models on a ring road."""

from .arrangement import Arrangement, Platoon, parse_arrangement
from .base import CarFollowingModel, ovm
from .criteria import LongWaveCriterion, printed_criterion, theorem1, theorem2, wilson_ward
from .delays import DelayMethod
from .equilibrium import Equilibrium, equilibrium
from .linear import Couplings, DelaySystem, LinearRing
from .maps import StabilityMap, stability_map
from .models import fvdm, idm, load_model, model_from_expression, validate_law
from .neutral import NeutralSolver, StableSet
from .ovf import CosineOVF, OptimalVelocity, TanhOVF
from .platoon import CONNECTIONS, PlatoonModel, Term, VehicleLaw
from .roots import mode_roots, rightmost_root, ring_modes
from .state_space import pade_realization, ring_state_space, string_state_space
from .string_stability import (OpenString, PeakGain, head_to_tail_response, head_to_tail_transfer,
                               leader_response, leader_transfer, peak_gain)

__all__ = [
    "Arrangement", "Platoon", "parse_arrangement",
    "CarFollowingModel", "ovm",
    "LongWaveCriterion", "printed_criterion", "theorem1", "theorem2", "wilson_ward",
    "DelayMethod",
    "Equilibrium", "equilibrium",
    "Couplings", "DelaySystem", "LinearRing",
    "StabilityMap", "stability_map",
    "fvdm", "idm", "load_model", "model_from_expression", "validate_law",
    "NeutralSolver", "StableSet",
    "CosineOVF", "OptimalVelocity", "TanhOVF",
    "CONNECTIONS", "PlatoonModel", "Term", "VehicleLaw",
    "mode_roots", "rightmost_root", "ring_modes",
    "pade_realization", "ring_state_space", "string_state_space",
    "OpenString", "PeakGain", "head_to_tail_response", "head_to_tail_transfer",
    "leader_response", "leader_transfer", "peak_gain",
]
