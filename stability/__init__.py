"""Linear stability analysis of multi-platoon car-following models on a ring road."""

from .arrangement import Arrangement, Platoon, parse_arrangement
from .base import CarFollowingModel, ovm
from .delays import DelayMethod
from .equilibrium import Equilibrium, equilibrium
from .linear import DelaySystem, LinearRing
from .ovf import CosineOVF, OptimalVelocity, TanhOVF
from .platoon import CONNECTIONS, PlatoonModel, Term, VehicleLaw

__all__ = [
    "Arrangement", "Platoon", "parse_arrangement",
    "CarFollowingModel", "ovm",
    "DelayMethod",
    "Equilibrium", "equilibrium",
    "DelaySystem", "LinearRing",
    "CosineOVF", "OptimalVelocity", "TanhOVF",
    "CONNECTIONS", "PlatoonModel", "Term", "VehicleLaw",
]
