"""Time-domain ring-road simulation of the platoon models of :mod:`stability` (paper Section 4)."""

from .config import DelayNoise, Perturbation, RingConfig
from .metrics import (Summary, headway_spread, ring_headways, settling_time, speed_envelope,
                      summary_table)
from .result import SimulationResult, load_npz
from .scenarios import Scenario, evenly_mixed, paper_scenarios, scenario, segregated
from .ring import grid, simulate, simulate_ensemble

__all__ = [
    "DelayNoise", "Perturbation", "RingConfig",
    "Summary", "summary_table", "headway_spread", "ring_headways", "settling_time", "speed_envelope",
    "SimulationResult", "load_npz",
    "grid", "simulate", "simulate_ensemble",
    "Scenario", "evenly_mixed", "paper_scenarios", "scenario", "segregated",
]
