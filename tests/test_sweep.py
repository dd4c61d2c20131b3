"""Parameter sweeps: grids, the chunk store, resuming, and the stability task against the engine."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import xarray as xr
from threadpoolctl import threadpool_limits

from stability import Arrangement, LinearRing, PlatoonModel, parse_arrangement
from stability.maps import stability_map
from stability.roots import rightmost_root, ring_modes
from stability.sweep_stability import StabilityTask, stability_sweep
from stability.sweeps import Grid, Parameter, parse_values, run_sweep, sweep_key


# -- value syntax and grids -------------------------------------------------------------------
@pytest.mark.parametrize("text, kind, expected", [
    ("0.35", float, [0.35]),
    ("0,0.35,0.8", float, [0.0, 0.35, 0.8]),
    (["0", "0.35", "0.8"], float, [0.0, 0.35, 0.8]),
    ("0.4:1.0:7", float, [0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]),
    ("0:1.6:5", float, [0.0, 0.4, 0.8, 1.2, 1.6]),
    ("1e-1,2E0", float, [0.1, 2.0]),
    ("0:999", int, list(range(1000))),
    ("2,4:8:3", int, [2, 4, 6, 8]),
    ("-3:-1", int, [-3, -2, -1]),
    ("none,twoway", str, ["none", "twoway"]),
])
def test_parse_values(text, kind, expected):
    assert parse_values(text, kind) == expected


@pytest.mark.parametrize("text, kind, match", [
    ("0.4:1.0", float, "START:STOP:COUNT"),
    ("0.4:1.0:1", float, "COUNT .* >= 2"),
    ("0.4:1.0:2.5", float, "COUNT"),
    ("abc", float, "expected a number"),
    ("1,,2", float, "empty value"),
    ("4.5", int, "expected an integer"),
    ("5:2", int, "START <= STOP"),
    ("0:3:3", int, "not all integers"),
    ("1:2:3:4", float, "expected a number"),
])
def test_parse_values_rejects(text, kind, match):
    with pytest.raises(ValueError, match=match):
        parse_values(text, kind, "--x")


def test_grid_points_run_in_c_order():
    g = Grid.of(a=[1.0, 2.0], b=["x", "y", "z"], c=range(4), d=7)
    assert g.shape == (2, 3, 4) and g.size == 24
    expected = [{"a": [1.0, 2.0][i], "b": "xyz"[j], "c": k, "d": 7} for i, j, k in np.ndindex(2, 3, 4)]
    assert g.points(range(24)) == expected
    with pytest.raises(IndexError):
        g.points([24])
    with pytest.raises(ValueError, match="appears twice"):
        Grid.of(a=[1.0, 1.0])


def test_parameter_coercion():
    p = Parameter("delay", float, 0.0, "s", "delay", minimum=0)
    assert p.coerce(1) == 1.0 and isinstance(p.coerce(1), float)
    for bad, match in [(-0.1, ">= 0 s"), (float("nan"), "finite"), (float("inf"), "finite"),
                       (True, "number"), ("1", "number")]:
        with pytest.raises(ValueError, match=match):
            p.coerce(bad)
    n = Parameter("N", int, 4, "1", "size", minimum=1)
    assert n.coerce(np.int64(3)) == 3
    with pytest.raises(ValueError, match="integer"):
        n.coerce(2.5)


def test_prepare_rejects_bad_grids():
    t = StabilityTask()
    cases = [
        (Grid.of(foo=[1, 2]), "unknown stability sweep parameter 'foo'"),
        (Grid.of(a_max=[4.0, 5.0]), "a_max cannot be swept"),
        (Grid.of(N=[2, 4], arrangement="6,1,1"), "either N or arrangement"),
        (Grid.of(h=[5.0, 22.0]), "h 5: expected 7 < h < 37"),
        (Grid.of(a=[0.5, 6.0]), r"a 6: expected 0 < a <= a_max = 5"),
        (Grid.of(N=[3, 4], ring_vehicles=30), "ring_vehicles 30: expected a multiple of the cell size 4"),
        (Grid.of(method="pade:0"), "Pade order"),
        (Grid.of(connection=["none", "bogus"]), "connection 'bogus'"),
    ]
    for grid, match in cases:
        with pytest.raises(ValueError, match=match):
            t.prepare(grid)


def test_sweep_key_depends_on_everything_that_changes_results():
    t = StabilityTask()
    k = lambda task, **kw: sweep_key(task, task.prepare(Grid.of(**kw)))
    base = k(t, N=[2, 4], h=22.0)
    assert base == k(StabilityTask(), N=[2, 4], h=22.0)          # same sweep, new objects
    assert base == k(t, N=[2, 4])                                 # h = 22 is the default
    others = {k(t, N=[2, 4], h=20.0), k(t, N=[4, 2], h=22.0), k(t, N=[2, 4], h=[22.0]),
              k(StabilityTask(growth_rate=False), N=[2, 4], h=22.0),
              k(t, N=[2, 4], h=22.0, delay=0.35)}
    from stability import CosineOVF, ovm
    others.add(k(StabilityTask(base=ovm(CosineOVF(7.0, 37.0, 25.0))), N=[2, 4], h=22.0))
    assert base not in others and len(others) == 6


# -- the stability task against direct engine calls -------------------------------------------
def test_stability_sweep_equals_direct_engine_calls():
    kw = dict(connection="twoway", N=[2, 4], p=0.3, delay=[0.0, 0.35], h=[18.0, 26.0], a=0.6,
              ring_vehicles=40)
    ds = stability_sweep(workers=1, **kw).dataset
    assert ds["stable"].dims == ("N", "delay", "h")
    assert set(ds.data_vars) >= {"critical_a", "stable_lo", "stable_hi", "growth_rate", "stable"}
    checked = 0
    for N in (2, 4):
        for d in (0.0, 0.35):
            model = PlatoonModel("twoway", p=0.3, delay=d)
            ring = LinearRing(model, Arrangement.uniform(N))
            for h in (18.0, 26.0):
                pt = stability_map(model, Arrangement.uniform(N), delays=[d], headways=[h],
                                   ring_vehicles=40).curves[0].points[0]
                at = dict(N=N, delay=d, h=h)
                assert float(ds["critical_a"].sel(at)) == pt.critical_a
                lo = ds["stable_lo"].sel(at).values
                assert list(lo[np.isfinite(lo)]) == [iv[0] for iv in pt.stable_a]
                assert bool(ds["stable"].sel(at)) == (pt.critical_a < 0.6)
                with threadpool_limits(limits=1, user_api="blas"):  # as the sweep evaluates
                    rr = rightmost_root(ring, h, 0.6, ring_modes(40 // N))
                assert float(ds["growth_rate"].sel(at)) == rr.growth_rate
                assert float(ds["frequency"].sel(at)) == rr.root.imag
                assert float(ds["theta"].sel(at)) == rr.theta
                checked += 1
    assert checked == 8
    # both stable and unstable points, so the comparisons above are not all of one kind
    assert ds["stable"].any() and not ds["stable"].all()
    assert ((ds["growth_rate"] < 0) == ds["stable"]).all()


def test_stability_sweep_arrangements_and_continuum():
    run = stability_sweep(connection="none", arrangement=["[3]", "2,1"], h=22.0, ring_vehicles=30,
                          growth_rate=False, workers=1)
    ds = run.dataset
    assert list(ds["arrangement"].values) == ["3", "2,1"]  # canonical spelling
    assert "stable" not in ds and "growth_rate" not in ds
    for spec in ("3", "2,1"):
        pt = stability_map(PlatoonModel("none"), parse_arrangement(spec), headways=[22.0],
                           ring_vehicles=30).curves[0].points[0]
        assert float(ds["critical_a"].sel(arrangement=spec)) == pt.critical_a
    assert ds["critical_a"].sel(arrangement="3") != ds["critical_a"].sel(arrangement="2,1")
    # the continuum (no ring_vehicles): Theorem 1 for N = 3, 2 N V' / ((N - 1)^2 + 1) = 6 (pi/3) / 5
    ds = stability_sweep(connection="none", N=3, h=22.0, growth_rate=False, workers=1).dataset
    assert ds.attrs["ring_vehicles"].startswith("continuum") and ds["critical_a"].dims == ()
    assert float(ds["critical_a"]) == pytest.approx(6 * np.pi / 15, rel=1e-9)
    assert float(ds["theorem"]) == pytest.approx(6 * np.pi / 15, rel=1e-12)


def test_stability_sweep_with_a_as_axis():
    a = [0.2, 0.4, 0.8, 1.6]
    ds = stability_sweep(connection="none", N=3, h=[18.0, 22.0], a=a, ring_vehicles=60, workers=1).dataset
    assert ds["stable"].dims == ("h", "a") and "critical_a" not in ds
    crit = stability_sweep(connection="none", N=3, h=[18.0, 22.0], ring_vehicles=60,
                           growth_rate=False, workers=1).dataset["critical_a"]
    expected = np.asarray(a)[None, :] > crit.values[:, None]
    assert (ds["stable"].values == expected).all()
    assert expected.any() and not expected.all()
    assert ((ds["growth_rate"] < 0) == ds["stable"]).all()


def test_reaction_delay_gives_a_window_closed_on_both_sides():
    ds = stability_sweep(connection="ovm", N=1, reaction_delay=0.3, h=22.0, a_max=8.0,
                         ring_vehicles=120, growth_rate=False, workers=1).dataset
    lo, hi = float(ds["stable_lo"][0]), float(ds["stable_hi"][0])
    assert int(ds["n_intervals"]) == 1 and 0 < lo < hi < 8.0 and np.isnan(float(ds["critical_a"]))


# -- chunking, executors, the store ----------------------------------------------------------------
DELAYED = dict(connection="twoway", N=[2, 3], delay=[0.35, 0.8], h=22.0, a=0.6, ring_vehicles=24)


def test_results_do_not_depend_on_chunking_or_workers(tmp_path):
    ref = stability_sweep(workers=1, chunk=1, **DELAYED).dataset
    same = stability_sweep(workers=1, chunk=3, **DELAYED).dataset
    pool = stability_sweep(tmp_path / "s.nc", workers=2, chunk=1, **DELAYED)
    assert pool.executor == "2 processes" and pool.chunks == 4
    assert ref.identical(same) and ref.identical(pool.dataset)
    assert xr.load_dataset(tmp_path / "s.nc", engine="h5netcdf").identical(ref)
    assert np.ptp(ref["growth_rate"].values) > 0  # distinct values: the comparison means something


def test_dataset_layout_units_and_attributes(tmp_path):
    out = tmp_path / "s.nc"
    run = stability_sweep(out, connection=["none", "front"], N=2, delay=[0.0, 0.5], h=22.0,
                          ring_vehicles=20, a=1.0, growth_rate=False, workers=1)
    ds = xr.load_dataset(out, engine="h5netcdf")
    assert ds.identical(run.dataset)
    assert list(ds.sizes) == ["connection", "delay", "interval"]
    assert ds["delay"].attrs == {"long_name": "forward communication delay tau_f", "units": "s"}
    assert ds["critical_a"].attrs["units"] == "1/s" and "long_name" in ds["stable"].attrs
    assert ds["stable"].dtype == bool and ds["n_intervals"].dtype == np.int64
    a = ds.attrs
    assert (a["N"], a["h"], a["a"], a["ring_vehicles"], a["sweep_kind"]) == (2, 22.0, 1.0, 20, "stability")
    assert a["delay_bwd"] == "same as delay" and a["base_model"] == "OVM"
    assert a["sweep_key"] == run.key and "a: 1/s" in a["fixed_units"]
    assert run.store == out.with_name("s.nc.parts") / run.key


class Stop(Exception):
    pass


def _stop_after(n):
    seen = []

    def cb(report):
        seen.append(report)
        if len(seen) == n:
            raise Stop
    return cb, seen


def test_interrupted_stability_sweep_resumes_with_another_chunk_size(tmp_path):
    out = tmp_path / "s.nc"
    kw = dict(connection="none", N=[2, 3, 4], h=[15.0, 20.0, 25.0, 30.0], ring_vehicles=24,
              growth_rate=False, workers=1)
    cb, seen = _stop_after(2)
    with pytest.raises(Stop):
        stability_sweep(out, chunk=2, on_chunk=cb, **kw)
    assert not out.exists()
    first = np.concatenate([r.indices for r in seen])
    assert first.size == 4
    again = []
    run = stability_sweep(out, chunk=5, on_chunk=again.append, **kw)
    second = np.concatenate([r.indices for r in again])
    assert (run.skipped, run.computed) == (4, 8)
    assert not set(first) & set(second) and set(first) | set(second) == set(range(12))
    assert run.dataset.identical(stability_sweep(**kw).dataset)


def test_changed_grid_with_same_output_does_not_reuse_chunks(tmp_path):
    out = tmp_path / "s.nc"
    kw = dict(connection="twoway", N=2, h=[18.0, 22.0], ring_vehicles=40, growth_rate=False, workers=1)
    a = stability_sweep(out, p=[0.1, 0.3], **kw)
    b = stability_sweep(out, p=[0.1, 0.5], **kw)              # one axis value changed
    c = stability_sweep(out, p=[0.1, 0.3], delay=0.35, **kw)  # a fixed value changed
    assert (a.computed, b.computed, c.computed) == (4, 4, 4) and b.skipped == c.skipped == 0
    assert len({a.key, b.key, c.key}) == 3
    stored = xr.load_dataset(out, engine="h5netcdf")
    assert stored.identical(c.dataset) and stored.attrs["delay"] == 0.35
    assert not b.dataset["critical_a"].sel(p=0.5).equals(a.dataset["critical_a"].sel(p=0.3).drop_vars("p"))
    assert b.dataset.identical(stability_sweep(p=[0.1, 0.5], **kw).dataset)
    again = stability_sweep(out, p=[0.1, 0.3], **kw)           # the first sweep is still stored
    assert (again.computed, again.skipped) == (0, 4) and again.dataset.identical(a.dataset)
    fresh = stability_sweep(out, p=[0.1, 0.3], fresh=True, **kw)
    assert fresh.computed == 4 and fresh.dataset.identical(a.dataset)


def test_damaged_chunk_file_is_recomputed(tmp_path):
    out = tmp_path / "s.nc"
    kw = dict(connection="none", N=[2, 3], h=22.0, ring_vehicles=60, growth_rate=False, workers=1, chunk=1)
    run = stability_sweep(out, **kw)
    files = sorted(run.store.glob("chunk-*.npz"))
    assert len(files) == 2
    files[0].write_bytes(b"not a chunk")
    (run.store / "chunk-0000000009-000001.npz.x.tmp").write_bytes(b"partial")  # a killed writer's
    again = stability_sweep(out, **kw)
    assert (again.computed, again.skipped) == (1, 1) and again.dataset.identical(run.dataset)
    assert not list(run.store.glob("*.tmp"))


def test_run_sweep_rejects_bad_run_options(tmp_path):
    t, g = StabilityTask(), Grid.of(N=[2, 3])
    for kw, match in [(dict(workers=0), "workers 0"), (dict(chunk=0), "chunk 0"),
                      (dict(workers=2, scheduler="tcp://127.0.0.1:1"), "either a Dask scheduler"),
                      (dict(out=tmp_path / "nope" / "s.nc"), "does not exist"),
                      (dict(out=tmp_path), "is a folder")]:
        with pytest.raises(ValueError, match=match):
            run_sweep(t, g, **kw)


def test_task_pickles_without_its_caches():
    import cloudpickle

    t = StabilityTask()
    g = t.prepare(Grid.of(connection="none", N=[2], ring_vehicles=20))
    t.evaluate(g, np.arange(1))
    assert t._cache
    assert "_partials" in t.base.__dict__  # the engine cached its derivatives on the law
    copy = cloudpickle.loads(cloudpickle.dumps(t))
    assert copy._cache == {} and copy.growth_rate and copy.base.name == "OVM"
    # the law travels without its cached (lambdified) functions: a worker builds its own, so the
    # simulator finds their source and loads its compiled kernels from the disk cache
    assert "_partials" not in copy.base.__dict__ and repr(copy.base.law) == repr(t.base.law)
    assert dataclasses.fields(copy)[0].name == "base"


# -- the store trusts only chunks that match their index ----------------------------------------
STORE_KW = dict(connection="none", N=[2, 3, 4], h=22.0, ring_vehicles=24, growth_rate=False,
                workers=1, chunk=1)


def _chunk_files(run):
    return sorted(run.store.glob("chunk-*.npz"))


def _rewrite(path, change):
    with np.load(path) as f:
        data = {k: f[k] for k in f.files}
    change(data)
    with open(path, "wb") as fh:
        np.savez(fh, **data)


@pytest.mark.parametrize("change", [
    pytest.param(lambda d: d.update(critical_a=d["critical_a"][:0]), id="wrong-length"),
    pytest.param(lambda d: d.update(stable_lo=d["stable_lo"].ravel()), id="wrong-dimensions"),
    pytest.param(lambda d: d.pop("theorem"), id="missing-variable"),
    pytest.param(lambda d: d.update({"coord.N": np.array(["7"])}), id="wrong-coordinates"),
    pytest.param(lambda d: d.pop("coord.N"), id="no-coordinates"),
    pytest.param(lambda d: d.update(index=np.array([99])), id="index-out-of-range"),
    pytest.param(lambda d: d.update(index=np.array([[1]])), id="index-not-flat"),
    pytest.param(lambda d: d.update(n_intervals=d["n_intervals"].astype(float)), id="wrong-kind"),
])
def test_a_chunk_that_does_not_match_its_index_is_recomputed(tmp_path, change):
    out = tmp_path / "s.nc"
    run = stability_sweep(out, **STORE_KW)
    files = _chunk_files(run)
    assert len(files) == 3
    _rewrite(files[1], change)
    again = stability_sweep(out, **STORE_KW)
    assert (again.computed, again.skipped) == (1, 2)
    assert again.dataset.identical(run.dataset)
    assert xr.load_dataset(out, engine="h5netcdf").identical(run.dataset)


def test_a_chunk_of_another_grid_is_not_trusted(tmp_path):
    """Coordinates are stored with the values: a chunk copied from a sweep with the same shape
    but other values (under this sweep's key) is recomputed."""
    a = stability_sweep(tmp_path / "a.nc", **STORE_KW)
    b = stability_sweep(tmp_path / "b.nc", **{**STORE_KW, "N": [6, 8, 12]})
    for fa, fb in zip(_chunk_files(a), _chunk_files(b)):
        fa.write_bytes(fb.read_bytes())  # same index, other N
    again = stability_sweep(tmp_path / "a.nc", **STORE_KW)
    assert again.computed == 3 and again.dataset.identical(a.dataset)


def test_a_damaged_sweep_json(tmp_path):
    out = tmp_path / "s.nc"
    run = stability_sweep(out, **STORE_KW)
    meta = run.store / "sweep.json"
    meta.write_text('{"key": "trunc')
    with pytest.raises(ValueError, match=r"sweep.json is damaged .*--fresh"):
        stability_sweep(out, **STORE_KW)
    fresh = stability_sweep(out, fresh=True, **STORE_KW)  # replaced, not an error
    assert fresh.computed == 3 and fresh.dataset.identical(run.dataset)
    assert json.loads(meta.read_text())["key"] == run.key
    meta.write_text("[]")  # valid JSON, not a description
    with pytest.raises(ValueError, match="sweep.json is damaged"):
        stability_sweep(out, **STORE_KW)


def test_a_damaged_sweep_json_under_fresh_on_the_command_line(tmp_path, capsys):
    from simulate.sweep_cli import main

    out = tmp_path / "s.nc"
    args = ["stability", "--model", "none", "--N", "2,3", "--h", "22", "--ring-vehicles", "24",
            "--no-growth-rate", "--workers", "1", "--quiet", "--out", str(out)]
    assert main(args) == 0
    (next((tmp_path / "s.nc.parts").glob("*/sweep.json"))).write_text("{not json")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "sweep.json is damaged" in err and "--fresh" in err and len(err.strip().splitlines()) == 1
    assert main([*args, "--fresh"]) == 0
    assert "2 computed" in capsys.readouterr().out


# -- failures leave nothing behind ---------------------------------------------------------------
class Boom(Exception):
    pass


def test_a_sweep_that_fails_before_its_first_chunk_leaves_no_store(tmp_path, monkeypatch):
    out = tmp_path / "s.nc"

    def fail(self, grid, indices):
        raise Boom("first chunk")

    monkeypatch.setattr(StabilityTask, "evaluate", fail)
    with pytest.raises(Boom):
        stability_sweep(out, **STORE_KW)
    assert list(tmp_path.iterdir()) == []


def test_a_failed_netcdf_write_leaves_no_partial_file(tmp_path, monkeypatch):
    out = tmp_path / "s.nc"
    run = stability_sweep(out, **STORE_KW)
    before = out.read_bytes()

    def half(self, path, **kw):
        with open(path, "wb") as fh:
            fh.write(b"\x89HDF half a file")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", half)
    with pytest.raises(OSError, match="No space left"):
        stability_sweep(out, **STORE_KW)
    assert out.read_bytes() == before  # the previous result, untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.nc", "s.nc.parts"]
    assert not list(run.store.glob("*.tmp"))


@pytest.mark.parametrize("name, match", [("s.txt", "expected a file name ending in .nc"),
                                         ("pipe.nc", "is a FIFO")])
def test_output_names_are_checked_first(tmp_path, name, match):
    import os

    if name == "pipe.nc":
        os.mkfifo(tmp_path / name)
    with pytest.raises(ValueError, match=match):
        stability_sweep(tmp_path / name, **STORE_KW)
    assert [p.name for p in tmp_path.iterdir()] == ([name] if name == "pipe.nc" else [])


# -- Ctrl-C inside compiled code ----------------------------------------------------------------
def test_an_interrupt_surfacing_as_system_error_is_an_interrupt():
    from stability.sweeps import caused_by_interrupt, evaluate_chunk

    class Interrupted(StabilityTask):
        def evaluate(self, grid, indices):
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as exc:  # what numba raises when Ctrl-C hits compiled code
                raise SystemError("CPUDispatcher(...) returned a result with an exception set") from exc

    t = Interrupted()
    g = t.prepare(Grid.of(N=[2]))
    with pytest.raises(KeyboardInterrupt):
        evaluate_chunk(t, g, np.arange(1))
    assert not caused_by_interrupt(RuntimeError("other"))


# -- values -------------------------------------------------------------------------------------
def test_nan_and_options_without_effect_are_named(capsys):
    from simulate.sweep_cli import main

    for args, match in [(["--h", "nan"], "--h 'nan': expected a number"),
                        (["--h", "inf"], "--h inf: expected a finite number"),
                        (["--model", "none", "--p", "0.5"],
                         "--p: no effect at any point of the sweep (only the two-way connection uses p)"),
                        (["--model", "ovm", "--N", "1", "--delay", "0.3"], "--delay: no effect"),
                        (["--model", "front", "--delay-bwd", "0.3"], "--delay-bwd: no effect"),
                        (["--model", "none", "--delay-target", "remote"], "--delay-target: no effect")]:
        assert main(["stability", *args, "--workers", "1"]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and match in err, err
        assert "V'(h)" not in err
    # an option that acts at some point of the grid is fine
    t = StabilityTask()
    g = t.prepare(Grid.of(connection=["none", "twoway"], p=[0.1, 0.5], N=2))
    assert g.shape == (2, 2)
    with pytest.raises(ValueError, match="h nan: expected a finite number"):
        t.check(Grid.of(h=float("nan"), connection="none", N=2, a_max=5.0, method="exact",
                        ring_vehicles=None))
