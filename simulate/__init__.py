"""Time-domain ring-road simulation of the platoon models of :mod:`stability` (paper Section 4).

Public names are loaded on first use (PEP 562): ``import simulate`` stays cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from stability.command import version as _version
from stability.lazy import lazy_exports

__version__ = _version()

#: public name -> the module that defines it
_EXPORTS = {
    "DelayNoise": "config", "Perturbation": "config", "RingConfig": "config",
    "Summary": "metrics", "summary_table": "metrics", "headway_spread": "metrics",
    "ring_headways": "metrics", "settling_time": "metrics", "speed_envelope": "metrics",
    "SimulationResult": "result", "load_npz": "result",
    "grid": "ring", "simulate": "ring", "simulate_ensemble": "ring",
    "Scenario": "scenarios", "evenly_mixed": "scenarios", "paper_scenarios": "scenarios",
    "scenario": "scenarios", "segregated": "scenarios",
}

__all__ = ["__version__", *_EXPORTS]


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)


if TYPE_CHECKING:
    from .config import DelayNoise as DelayNoise, Perturbation as Perturbation, RingConfig as RingConfig
    from .metrics import (
        Summary as Summary,
        headway_spread as headway_spread,
        ring_headways as ring_headways,
        settling_time as settling_time,
        speed_envelope as speed_envelope,
        summary_table as summary_table,
    )
    from .result import SimulationResult as SimulationResult, load_npz as load_npz
    from .ring import grid as grid, simulate as simulate, simulate_ensemble as simulate_ensemble
    from .scenarios import (
        Scenario as Scenario,
        evenly_mixed as evenly_mixed,
        paper_scenarios as paper_scenarios,
        scenario as scenario,
        segregated as segregated,
    )
