"""stability_map: which model is mapped, and the defaults it shares with the commands."""

from __future__ import annotations

import inspect

from stability import Arrangement, PlatoonModel, stability_map
from stability.options import OPTIONS


def _critical(**kw):
    return stability_map(arrangement=Arrangement.uniform(4), headways=[22.0], ring_vehicles=40, **kw) \
        .curves[0].points[0].critical_a


def test_a_delayed_model_is_mapped_with_its_own_delay():
    # without delays=, the model is mapped as it is (it used to be mapped at zero delay)
    own = _critical(model=PlatoonModel("twoway", delay=0.8))
    assert own == _critical(model=PlatoonModel("twoway"), delays=[0.8])
    assert own != _critical(model=PlatoonModel("twoway"), delays=[0.0])
    asym = PlatoonModel("twoway", delay=0.8, delay_bwd=0.2)
    assert _critical(model=asym) == _critical(model=PlatoonModel("twoway"), delays=[0.8], delay_bwd=0.2)


def test_defaults_come_from_the_parameter_schema():
    sig = inspect.signature(stability_map).parameters
    for name, option in (("a_max", "a_max"), ("theta_points", "theta_points"), ("method", "delay_method")):
        assert sig[name].default == OPTIONS[option].default
