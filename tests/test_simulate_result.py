"""SimulationResult: save/load round trip, the deprecated load_npz, and to_xarray."""

import dataclasses
import json
import math

import numpy as np
import pytest

from simulate import RingConfig, SimulationResult, simulate
from simulate.config import DelayNoise, Perturbation
from simulate.metrics import ring_headways
from stability import Arrangement, PlatoonModel, TanhOVF, idm, model_from_expression, ovm


def assert_same_result(a: SimulationResult, b: SimulationResult) -> None:
    """Every field equal (the configuration by its full description and its base law)."""
    for f in dataclasses.fields(SimulationResult):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "config":
            assert x.to_dict() == y.to_dict()
            assert str(x.model.base.law) == str(y.model.base.law) and x.model.base.name == y.model.base.name
            assert x.model.base.partials(22.0, 0.7) == y.model.base.partials(22.0, 0.7)
            assert x.perturbation == y.perturbation and x.delay_noise == y.delay_noise
        elif f.name == "metrics":
            for k, u in dataclasses.asdict(x).items():  # NaN compares unequal: compare as numbers
                v = getattr(y, k)
                assert (u == v) or (isinstance(u, float) and math.isnan(u) and math.isnan(v)), k
        elif isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y, equal_nan=True), f.name
        else:
            assert x == y, f.name
    np.testing.assert_array_equal(a.headway, b.headway)


CONFIGS = {
    "defaults": dict(vehicles=20, L=440.0, T=10.0),
    "twoway-noise-mode": dict(model=PlatoonModel("twoway", p=0.4, delay=0.3, delay_bwd=0.2),
                              arrangement=Arrangement.uniform(4), vehicles=20, L=440.0, T=8.0,
                              delay_noise=DelayNoise("exponential", 0.05, 1.0),
                              perturbation=Perturbation(position=1.0, speed=0.5, mode=3, phase=0.2),
                              seed=None, save_interval=0.5),
    "idm-reaction": dict(model=PlatoonModel("none", base=idm(v0=30.0, T=1.2), reaction_delay=0.2),
                         arrangement=Arrangement.uniform(2), vehicles=20, L=600.0, T=6.0,
                         save_interval=None),
    "tanh-linear": dict(model=PlatoonModel("front", base=ovm(TanhOVF()), delay=0.5),
                        arrangement=Arrangement.uniform(3), vehicles=24, L=600.0, T=6.0,
                        cap_acceleration=False, emergency_braking=False, nonnegative_speed=False),
    "rk4-delay": dict(model=PlatoonModel("twoway", delay=0.35), arrangement=Arrangement.uniform(4),
                      vehicles=20, L=440.0, T=6.0, integrator="rk4"),
    "own-law": dict(model=PlatoonModel("ovm", base=model_from_expression(
        "a*(V(h) - v) + k*dv", {"k": 0.123456789012345678}, name="mine",
        ovf={"kind": "cosine", "h_s": 6.0, "h_f": 40.0, "v_f": 22.0})), vehicles=20, L=440.0, T=5.0),
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_save_load_round_trip_every_field(tmp_path, name):
    run = simulate(RingConfig(**CONFIGS[name]))
    path = run.save(tmp_path / "run.npz")
    back = SimulationResult.load(path)
    assert_same_result(run, back)
    # the rebuilt configuration runs the same simulation
    if name in ("defaults", "idm-reaction", "rk4-delay"):
        again = simulate(back.config.replace(seed=back.seed))
        np.testing.assert_array_equal(again.x, run.x)
    # given the configuration, it is used (and checked)
    assert SimulationResult.load(path, config=run.config).config is run.config


def test_non_finite_metrics_survive(tmp_path):
    """A run that blows up (explicit steps too long for a) has NaN and infinite metrics; the
    file keeps them as they are (the JSON summary writes null for both)."""
    run = simulate(RingConfig(vehicles=20, L=440.0, T=3000.0, a=2.9, dt=1.0, save_interval=100.0).linear())
    assert not run.metrics.finite
    assert math.isnan(run.metrics.final_headway_std) and math.isinf(run.metrics.final_spread)
    assert run.summary()["final_headway_std"] is None and run.summary()["final_spread"] is None
    back = SimulationResult.load(run.save(tmp_path / "run.npz"))
    assert_same_result(run, back)
    assert math.isinf(back.metrics.final_spread)


def test_load_refuses_what_it_cannot_rebuild(tmp_path):
    import sympy as sp

    from stability import CarFollowingModel
    from stability.symbols import a, h, v

    erf_law = CarFollowingModel(a * (20 * sp.erf(h / 20) - v), name="erf")
    cfg = RingConfig(model=PlatoonModel("ovm", base=erf_law), vehicles=20, L=440.0, T=4.0)
    run = simulate(cfg)
    path = run.save(tmp_path / "run.npz")
    with pytest.raises(ValueError, match="cannot be rebuilt.*erf.*pass config="):
        SimulationResult.load(path)
    assert_same_result(run, SimulationResult.load(path, config=cfg))
    with pytest.raises(ValueError, match="differs from the file's in L, vehicles"):
        SimulationResult.load(path, config=cfg.replace(vehicles=10, L=220.0))
    # the same names but another law's parameters
    path = simulate(RingConfig(model=PlatoonModel("none", base=idm()), vehicles=20, L=600.0, T=4.0)).save(
        tmp_path / "idm.npz")
    with pytest.raises(ValueError, match="differs from the file's in base_law"):
        SimulationResult.load(path, config=RingConfig(model=PlatoonModel("none", base=idm(T=1.2)),
                                                      vehicles=20, L=600.0, T=4.0))


def test_files_from_before_load_need_the_config(tmp_path):
    """A file of the earlier format (no config, metrics, elapsed entries) loads given its config."""
    run = simulate(RingConfig(vehicles=20, L=440.0, T=5.0))
    path = tmp_path / "old.npz"
    np.savez_compressed(path, t=run.t, x=run.x, v=run.v, headway=run.headway, final_x=run.final_x,
                        final_v=run.final_v, eq_headway=run.eq_headway, eq_speed=np.float64(run.eq_speed),
                        parameters=np.array(json.dumps(run.parameters())),
                        summary=np.array(json.dumps(run.summary())))
    with pytest.raises(ValueError, match="before SimulationResult.load existed"):
        SimulationResult.load(path)
    back = SimulationResult.load(path, config=run.config)
    assert_same_result(dataclasses.replace(run, elapsed=0.0), back)


def test_load_npz_still_works_but_warns(tmp_path):
    from simulate import load_npz

    run = simulate(RingConfig(vehicles=20, L=440.0, T=5.0))
    path = run.save(tmp_path / "run.npz")
    with pytest.warns(DeprecationWarning, match=r"SimulationResult\.load"):
        data = load_npz(path)
    np.testing.assert_array_equal(data["x"], run.x)
    assert data["parameters"] == run.parameters() and data["summary"] == run.summary()


def test_to_xarray(tmp_path):
    import xarray as xr

    run = simulate(RingConfig(**CONFIGS["twoway-noise-mode"]))
    ds = run.to_xarray()
    assert ds["x"].dims == ds["v"].dims == ds["headway"].dims == ("time", "vehicle")
    np.testing.assert_array_equal(ds["x"].values, run.x)
    np.testing.assert_array_equal(ds["v"].values, run.v)
    np.testing.assert_array_equal(ds["time"].values, run.t)
    # headways independently from the positions and the ring length
    np.testing.assert_allclose(ds["headway"].values, ring_headways(ds["x"].values, ds.attrs["L"]), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(ds["eq_headway"].values, run.eq_headway)
    assert ds["x"].attrs["units"] == "m" and ds["v"].attrs["units"] == "m/s" and ds["time"].attrs["units"] == "s"
    assert ds.attrs["connection"] == "twoway" and ds.attrs["seed"] == run.seed
    assert ds.attrs["perturbation_mode"] == 3 and ds.attrs["delay_noise_kind"] == "exponential"
    assert ds.attrs["summary_settled"] in ("true", "false") and ds.attrs["eq_speed"] == run.eq_speed
    ds.to_netcdf(tmp_path / "run.nc", engine="h5netcdf")
    with xr.open_dataset(tmp_path / "run.nc", engine="h5netcdf") as back:
        xr.testing.assert_identical(back.load(), ds)
