"""Simulation sweeps: local processes against a Dask cluster, resuming after an interruption or a
killed process, the seed rule, and the ``platoon-sweep`` command's errors."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from simulate import simulate
from simulate.cli import build_parser as ringsim_parser, config_from_args
from simulate.sweep import SimulationTask, simulation_sweep
from simulate.sweep_cli import main
from stability.sweeps import Grid

ROOT = Path(__file__).resolve().parents[1]
SWEEP = [sys.executable, "-m", "simulate.sweep_cli"]

# 4 x 250 = 1000 short runs of 32 vehicles (T = 40 s)
THOUSAND = ["simulate", "--model", "none,twoway", "--N", "4", "--delay", "0,0.8", "--seed", "0:249",
            "--vehicles", "32", "--T", "40", "--quiet"]


def _env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


def sweep_cmd(*args, timeout=180):
    return subprocess.run([*SWEEP, *args], capture_output=True, text=True, timeout=timeout, env=_env())


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None, processes=True) as c:
        yield c


def test_thousand_runs_on_dask_equal_local_processes(tmp_path, cluster, capsys):
    local, dask = tmp_path / "local.nc", tmp_path / "dask.nc"
    assert _main([*THOUSAND, "--workers", "2", "--out", str(local)]) == 0
    assert _main([*THOUSAND, "--scheduler", cluster.scheduler_address, "--chunk", "90",
                 "--out", str(dask)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "1000 computed" in out[0] and "2 processes" in out[0]
    assert "1000 computed in 12 chunks" in out[1] and "dask tcp://127.0.0.1:" in out[1]
    a = xr.load_dataset(local, engine="h5netcdf")
    b = xr.load_dataset(dask, engine="h5netcdf")
    assert a.sizes == {"connection": 2, "delay": 2, "seed": 250}
    assert a.identical(b)
    for name in a.data_vars:  # exact equality, NaN where both are NaN
        assert np.array_equal(a[name].values, b[name].values, equal_nan=True), name
    # the runs differ from each other, so equality is not trivial; without connection the
    # communication delay has no effect, so 750 of the 1000 runs are distinct
    spread = a["final_spread"]
    assert np.unique(spread.values).size == 750
    assert np.array_equal(spread.sel(connection="none", delay=0.0), spread.sel(connection="none", delay=0.8))
    assert 0 < int(a["settled"].sum()) < 1000 and int(a["braking_events"].sum()) > 0


def test_stability_sweep_on_dask_equals_serial(cluster):
    from stability.sweep_stability import stability_sweep

    kw = dict(connection="twoway", N=[2, 3], delay=[0.0, 0.6], h=22.0, a=0.6, ring_vehicles=24)
    run = stability_sweep(scheduler=cluster.scheduler_address, chunk=1, **kw)
    assert run.executor.startswith("dask") and run.chunks == 4
    assert run.dataset.identical(stability_sweep(workers=1, **kw).dataset)


def test_points_equal_ringsim_runs_with_their_seed():
    """The seed rule: a point's run is ringsim's with the same options and --seed."""
    kw = dict(connection="twoway", N=4, delay=[0.0, 0.8], seed=[3, 11], vehicles=40, T=60.0,
              delay_noise="uniform")
    ds = simulation_sweep(workers=1, chunk=3, **kw).dataset
    for d in (0.0, 0.8):
        for s in (3, 11):
            args = ringsim_parser().parse_args(
                ["--model", "twoway", "--N", "4", "--delay", str(d), "--seed", str(s), "--vehicles", "40",
                 "--L", str(40 * 22.0), "--T", "60", "--delay-noise", "uniform"])
            m = simulate(config_from_args(args).replace(save_interval=None)).metrics
            pt = ds.sel(delay=d, seed=s)
            assert bool(pt["settled"]) == m.settled
            assert float(pt["final_spread"]) == m.final_spread
            assert float(pt["min_headway"]) == m.min_headway
            assert int(pt["braking_events"]) == m.braking_events
            for name in ("braking_time", "vehicles_braked", "stopped_fraction", "jams", "wave_speed_kmh",
                         "mean_speed", "mean_flow", "speed_std"):
                assert np.array_equal(pt[name].values, np.asarray(getattr(m, name), dtype=float),
                                      equal_nan=True), name
    assert ds["final_spread"].sel(seed=3).values.tolist() != ds["final_spread"].sel(seed=11).values.tolist()


def test_integrator_axis_equals_ringsim_runs():
    ds = simulation_sweep(workers=1, connection="twoway", N=4, delay=0.3, integrator=["euler", "rk4"],
                          vehicles=20, T=30.0, seed=2).dataset
    for integ in ("euler", "rk4"):
        args = ringsim_parser().parse_args(["--model", "twoway", "--N", "4", "--delay", "0.3", "--seed", "2",
                                            "--vehicles", "20", "--L", "440", "--T", "30", "--integrator", integ])
        m = simulate(config_from_args(args).replace(save_interval=None)).metrics
        assert float(ds["final_spread"].sel(integrator=integ)) == m.final_spread
    assert float(ds["final_spread"].sel(integrator="euler")) != float(ds["final_spread"].sel(integrator="rk4"))


class Stop(Exception):
    pass


@pytest.mark.parametrize("workers", [1, 2])
def test_interrupted_sweep_resumes_only_the_remaining_chunks(tmp_path, workers):
    out = tmp_path / "sim.nc"
    kw = dict(connection=["none", "front"], N=5, delay=0.5, seed=range(60), vehicles=30, T=30.0,
              chunk=10, workers=workers)
    first = []

    def stop_after_three(report):
        first.append(report.indices)
        if len(first) == 3:
            raise Stop("injected")

    with pytest.raises(Stop):
        simulation_sweep(out, on_chunk=stop_after_three, **kw)
    stored = np.concatenate(first)
    files = sorted((tmp_path / "sim.nc.parts").glob("*/chunk-*.npz"))
    assert len(files) == 3 and not out.exists()
    second = []
    run = simulation_sweep(out, on_chunk=lambda r: second.append(r.indices), **kw)
    again = np.concatenate(second)
    assert (run.skipped, run.computed, run.chunks) == (30, 90, 9)
    assert not set(stored) & set(again) and set(stored) | set(again) == set(range(120))
    whole = simulation_sweep(**{**kw, "workers": 1, "chunk": 120}).dataset
    assert run.dataset.identical(whole)
    assert xr.load_dataset(out, engine="h5netcdf").identical(whole)


def _wait_for_chunks(folder: Path, n: int, proc, timeout=120.0) -> int:
    t0 = time.time()
    while time.time() - t0 < timeout:
        count = len(list(folder.glob("*/chunk-*.npz"))) if folder.exists() else 0
        if count >= n:
            return count
        if proc.poll() is not None:
            raise AssertionError(f"sweep ended early: {proc.communicate()}")
        time.sleep(0.02)
    raise AssertionError("no chunks appeared")


# 30 chunks of about 0.1 s each: long enough to be interrupted reliably after the first ones
SLOW = ["simulate", "--model", "twoway", "--N", "4", "--delay", "0.35", "--seed", "0:599",
        "--vehicles", "40", "--T", "600", "--chunk", "20"]


def test_killed_sweep_resumes(tmp_path):
    out = tmp_path / "k.nc"
    proc = subprocess.Popen([*SWEEP, *SLOW, "--workers", "1", "--out", str(out)], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_chunks(tmp_path / "k.nc.parts", 2, proc)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL and not out.exists()
    files = list((tmp_path / "k.nc.parts").glob("*/chunk-*.npz"))
    stored = sum(np.load(f)["index"].size for f in files)
    assert 40 <= stored < 600 and not list((tmp_path / "k.nc.parts").glob("*/*.tmp"))
    r = sweep_cmd(*SLOW, "--workers", "1", "--out", str(out), "--chunk", "50")
    assert r.returncode == 0, r.stderr
    assert f"{600 - stored} computed" in r.stdout and f"{stored} skipped" in r.stdout
    ds = xr.load_dataset(out, engine="h5netcdf")
    ref = simulation_sweep(connection="twoway", N=4, delay=0.35, seed=range(600), vehicles=40,
                           T=600.0, workers=1).dataset
    assert ds.identical(ref)


def test_ctrl_c_stops_the_workers_and_the_sweep_resumes(tmp_path):
    out = tmp_path / "c.nc"
    proc = subprocess.Popen([*SWEEP, *SLOW, "--workers", "2", "--out", str(out)], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_chunks(tmp_path / "c.nc.parts", 1, proc)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    assert len(err.strip().splitlines()) == 1 and "interrupted" in err and "rerun" in err, err
    said = int(re.search(r"(\d+) of 600 points are stored", err).group(1))
    files = list((tmp_path / "c.nc.parts").glob("*/chunk-*.npz"))
    stored = sum(np.load(f)["index"].size for f in files)
    assert 20 <= said <= stored < 600
    r = sweep_cmd(*SLOW, "--workers", "1", "--out", str(out))
    assert r.returncode == 0 and f"{600 - stored} computed" in r.stdout, r.stdout + r.stderr
    assert f"{stored} skipped" in r.stdout


@pytest.mark.parametrize("args, match", [
    (["--a", "0.4:1.0"], "--a '0.4:1.0': expected a number, a list like 0.1,0.3 or a range START:STOP:COUNT"),
    (["--seed", "0:x"], "--seed '0:x': expected an integer"),
    (["--seed", "5:2"], "START <= STOP"),
    (["--model", "twoway,bogus"], "--model 'bogus': expected one of ovm, none, front, twoway"),
    (["--delay", "-1"], "--delay -1.0: expected >= 0 s"),
    (["--delay", "0,0.5,0"], "--delay: value 0.0 appears twice"),
    (["--N", "4", "--arrangement", "6,1,1"], "either N or arrangement"),
    (["--N", "4", "--vehicles", "30"], "does not divide 30 vehicles"),
    (["--N", "2,4", "--vehicles", "10:40:4"], "does not divide 10 vehicles .at N=4, vehicles=10"),
    (["--h", "22", "--L", "400"], "either h or L"),
    (["--vehicles", "100", "--L", "400"], "ring too short"),
    (["--workers", "0"], "--workers 0: expected an integer >= 1"),
    (["--chunk", "0"], "--chunk 0"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"], "either --scheduler or --workers"),
    (["--scheduler", "not an address"], "--scheduler 'not an address': expected a Dask scheduler address"),
    (["--ovf", "7,37"], "--ovf '7,37': expected three numbers"),
    (["--delay-noise", "gauss"], "--delay-noise 'gauss': expected one of none, uniform, exponential"),
    (["--T", "abc"], "--T 'abc': expected a number"),
    (["--out", "/nonexistent-folder/s.nc"], "folder '/nonexistent-folder' does not exist"),
    (["--frobnicate"], "unrecognized arguments: --frobnicate"),
    (["--base", "idm", "--ovf", "7,37,20"], "the IDM has no optimal velocity function"),
    (["--base", "nope"], "unknown base model 'nope'"),
    (["--base", "idm", "--base-param", "T=x"], "bad model parameter 'T=x'"),
])
def test_cli_errors_are_one_line_with_exit_code_2(args, match, capsys):
    assert _main(["simulate", "--T", "10", "--vehicles", "20", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("platoon-sweep: error: ") and len(err.strip().splitlines()) == 1
    assert re.search(match, err), err


def _main(argv) -> int:
    """``main`` as the console script runs it (argparse's own errors exit through SystemExit)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize("args, match", [
    (["--h", "5"], "--h 5: expected 7 < h < 37 m"),
    (["--a", "7"], r"--a 7: expected 0 < a <= a_max = 5"),
    (["--N", "4", "--ring-vehicles", "30"], "--ring-vehicles 30: expected a multiple"),
    (["--delay-method", "pade:x"], "unknown delay method 'pade:x'"),
    (["--theta-points", "1"], "--theta-points 1: expected >= 2"),
    (["--a-max", "-1"], "--a-max -1.0: expected > 0"),
    (["--arrangement", "6,1,x"], "malformed arrangement '6,1,x'"),
])
def test_stability_cli_errors(args, match, capsys, tmp_path):
    assert _main(["stability", *args, "--out", str(tmp_path / "x.nc")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("platoon-sweep: error: ") and len(err.strip().splitlines()) == 1
    assert match in err and not list(tmp_path.iterdir())


@pytest.mark.parametrize("args, match", [
    (["--figure", "fd.png"], "needs the density swept"),
    (["--h", "20,22", "--a", "0.5,0.6", "--figure", "fd.png"], "a is swept too"),
    (["--h", "20,22", "--figure", "fd.jpg"], "expected a name ending in .png, .pdf or .svg"),
    (["--h", "20,22", "--figure", "/nonexistent-folder/fd.png"], "does not exist"),
])
def test_fundamental_diagram_cli_errors(args, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert _main(["simulate", "--T", "10", "--vehicles", "20", "--out", "s.nc", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("platoon-sweep: error: ") and len(err.strip().splitlines()) == 1
    assert re.search(match, err), err
    assert not list(tmp_path.iterdir())  # refused before any work


def _ovm_band(a: float, vehicles: int) -> tuple[float, float]:
    """Headways where the OVM ring of ``vehicles`` cars is linearly unstable: mode theta is
    unstable iff ``a < 2 V'(h) cos^2(theta / 2)`` (the neutral root of
    ``lambda^2 + a lambda + a V' (1 - e^{i theta}) = 0``), the longest wave first; the cosine
    OVF (7, 37, 20) has ``V'(h) = (pi / 3) sin(pi (h - 7) / 30)``."""
    s = a / (2 * np.cos(np.pi / vehicles) ** 2) / (np.pi / 3)
    x = np.arcsin(s)
    return 7 + 30 * x / np.pi, 7 + 30 * (np.pi - x) / np.pi


@pytest.mark.parametrize("a, vehicles", [(1.5, 60), (1.0, 24)])
def test_unstable_band_against_the_closed_form(a, vehicles):
    from simulate.sweep import unstable_headways
    from stability import Arrangement, PlatoonModel

    lo, hi = _ovm_band(a, vehicles)
    (b_lo, b_hi), = unstable_headways(PlatoonModel("ovm"), Arrangement.uniform(1), vehicles, a, 8.0, 36.0,
                                      points=21)
    assert b_lo == pytest.approx(lo, abs=2e-3) and b_hi == pytest.approx(hi, abs=2e-3)


@pytest.mark.slow
def test_fundamental_diagram_band_agrees_with_the_runs_that_do_not_settle(tmp_path, capsys):
    """OVM ring of 60 cars at a = 1.5: the unstable band from stability_map against the closed
    form, and the runs (32 ring lengths, small perturbations, T = 1000 s): every run inside the
    band fails to settle, every run outside it settles, except where the OVF is flat (beyond
    h_f = 37 m nothing restores the headways, so a perturbed ring stays perturbed)."""
    from simulate.sweep import fundamental_diagram

    lo, hi = _ovm_band(1.5, 60)
    fig = tmp_path / "fd.png"
    argv = ["simulate", "--model", "ovm", "--N", "1", "--a", "1.5", "--vehicles", "60", "--h", "8.5:39.5:32",
            "--T", "1000", "--perturbation", "0.5", "--speed-perturbation", "0.5", "--workers", "1",
            "--quiet", "--out", str(tmp_path / "fd.nc"), "--figure", str(fig)]
    assert _main(argv) == 0
    out = capsys.readouterr().out
    assert fig.stat().st_size > 10000 and "runs disagreeing with the prediction at (veh/km): none" in out
    band = re.search(r"predicted linearly unstable \(veh/km\): ([\d.]+)-([\d.]+);", out)
    assert band and float(band[1]) == pytest.approx(1000 / hi, rel=1e-3) and float(band[2]) == pytest.approx(
        1000 / lo, rel=1e-3)
    ds = xr.load_dataset(tmp_path / "fd.nc", engine="h5netcdf")
    h = ds["h"].values
    inside, flat = (h > lo) & (h < hi), h > 37.0
    settled = ds["settled"].values
    assert inside.sum() >= 10 and (~inside & ~flat).sum() >= 10 and flat.sum() >= 2
    assert not settled[inside].any() and settled[~inside & ~flat].all() and not settled[flat].any()
    # the library function gives the same diagram: densities, flows on the equilibrium curve where settled
    task = SimulationTask()
    grid = task.prepare(Grid.of(connection="ovm", N=1, a=1.5, vehicles=60, h=list(h), T=1000.0,
                                perturbation=0.5, speed_perturbation=0.5))
    fd = fundamental_diagram(ds, task, grid, points=31)
    assert len(fd.unstable) == 1  # edges located to about 1 mm of headway (31 points, two refinements)
    assert 1000 / fd.unstable[0][1] == pytest.approx(lo, abs=1.5e-3) and 1000 / fd.unstable[0][0] == pytest.approx(
        hi, abs=1.5e-3)
    np.testing.assert_allclose(fd.density, 1000 / h)
    eq_flow = np.interp(fd.density, fd.curve_density[::-1], fd.curve_flow[::-1])
    np.testing.assert_allclose(fd.flow[settled], eq_flow[settled], rtol=1e-3)
    std = ds["speed_std"].values  # stop-and-go inside the band, uniform flow outside
    assert std[inside].min() > 10 * std[~inside & ~flat].max()
    assert fd.disagreements.size == 0
    # undecided (growth too slow for T): only next to the band's edges
    slow = fd.density[~fd.decided]
    assert np.all(np.minimum(np.abs(1000 / slow - lo), np.abs(1000 / slow - hi)) < 1.0)


@pytest.mark.parametrize("args, match", [
    (["stability", "--h", "5"], "--h 5: expected 7 < h < 37 m"),
    (["simulate", "--frobnicate"], "unrecognized arguments: --frobnicate"),
    (["nonsense"], "invalid choice: 'nonsense'"),
    ([], "required: {stability,simulate}"),
])
def test_cli_errors_as_a_subprocess(args, match):
    r = sweep_cmd(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("platoon-sweep: error: ") and match in lines[0], r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""


def test_cli_summary_rerun_and_quiet_progress(tmp_path):
    out = tmp_path / "s.nc"
    args = ["simulate", "--model", "front", "--N", "4", "--delay", "0.3,0.6", "--seed", "0:9",
            "--vehicles", "24", "--T", "20", "--workers", "1", "--out", str(out)]
    r = sweep_cmd(*args)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("platoon-sweep simulate: 20 runs: 20 computed") and "runs/s" in r.stdout
    assert r.stderr == ""  # no progress bar when stderr is not a terminal
    r = sweep_cmd(*args)
    assert "0 computed in 0 chunks" in r.stdout and "20 skipped" in r.stdout
    ds = xr.load_dataset(out, engine="h5netcdf")
    assert ds.attrs["connection"] == "front" and ds.attrs["seed_rule"].startswith("seed of a point")
    assert ds["seed"].attrs["units"] == "1" and ds["settling_time"].attrs["units"] == "s"


def test_corners_of_the_grid_are_validated_before_any_work():
    task = SimulationTask()
    with pytest.raises(ValueError, match=r"longer than the run .*\(at T=2.0"):
        task.prepare(Grid.of(connection="front", delay=3.0, T=[2.0, 4.0, 6.0, 8.0]))
    g = task.prepare(Grid.of(connection="front", delay=1.0, T=[2.0, 4.0, 6.0, 8.0], vehicles=20))
    assert g.size == 4 and dict(g.fixed)["h"] == 22.0 and "L" not in dict(g.fixed)
    assert task.config(g.points([3])[0]).L == 440.0


def test_cli_base_law_goes_through_to_the_model(tmp_path, capsys):
    from stability import Arrangement, PlatoonModel
    from stability.maps import stability_map
    from stability.models import fvdm

    out = tmp_path / "f.nc"
    assert _main(["stability", "--base", "fvdm", "--base-param", "lambda_dv=0.3", "--model", "ovm",
                  "--N", "1", "--h", "15,25", "--ring-vehicles", "40", "--workers", "1", "--out",
                  str(out)]) == 0
    ds = xr.load_dataset(out, engine="h5netcdf")
    assert ds.attrs["base_model"] == "FVDM"
    model = PlatoonModel("ovm", base=fvdm(lambda_dv=0.3))
    for h in (15.0, 25.0):
        pt = stability_map(model, Arrangement.uniform(1), headways=[h], ring_vehicles=40).curves[0].points[0]
        assert float(ds["critical_a"].sel(h=h)) == pt.critical_a
    # the OVM's boundary is another one: the law really reached the engine
    assert _main(["stability", "--model", "ovm", "--N", "1", "--h", "15,25", "--ring-vehicles", "40",
                  "--workers", "1", "--out", str(tmp_path / "o.nc")]) == 0
    other = xr.load_dataset(tmp_path / "o.nc", engine="h5netcdf")
    assert not np.allclose(other["critical_a"], ds["critical_a"]) and other.attrs["base_model"] == "OVM"


def test_ctrl_c_from_a_terminal_leaves_one_line_and_no_stray_exception(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group, often more than once. Neither the
    workers (they ignore SIGINT; the sweep stops them) nor the interpreter's exit (joining the
    pool's threads, which printed "Exception ignored in: <module 'threading'> ...
    KeyboardInterrupt") may print anything but the one line."""
    out = tmp_path / "g.nc"
    proc = subprocess.Popen([*SWEEP, *SLOW, "--workers", "2", "--out", str(out)], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        _wait_for_chunks(tmp_path / "g.nc.parts", 1, proc)
        for _ in range(40):
            if proc.poll() is not None:
                break
            os.killpg(proc.pid, signal.SIGINT)
            time.sleep(0.005)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert len(err.strip().splitlines()) == 1 and "interrupted" in err, err
    assert "Exception ignored" not in err and "Traceback" not in err and "leaked" not in err
    assert not list((tmp_path / "g.nc.parts").glob("*/*.tmp")) and not out.exists()


@pytest.mark.parametrize("args, match", [
    (["--model", "none", "--p", "0.5"], "--p: no effect at any point of the sweep"),
    (["--model", "ovm", "--N", "1", "--delay", "0.3"], "--delay: no effect at any point"),
    (["--model", "twoway", "--delay-noise-scale", "0.3"], "--delay-noise-scale: no effect without random delays"),
    (["--no-cap", "--acc-max", "2"], "--acc-max: no effect with cap_acceleration off"),
    (["--linear", "--a-brake=-9"], "--a-brake: no effect with emergency_braking off"),
    (["--perturbation", "10", "--seed", "0:20"], r"overlapping vehicles in the initial state: .* \(at seed=\d+\)"),
    (["--T", "1e9"], r"vehicle-steps .* above the limit of 1e\+10"),
    (["--a", "25", "--linear"], "beyond the explicit scheme's stability limit"),
    (["--T", "nan"], "--T 'nan': expected a number"),
])
def test_simulation_sweep_refuses_what_ringsim_refuses(args, match, capsys, tmp_path):
    assert _main(["simulate", "--vehicles", "20", "--T", "10", *args, "--out", str(tmp_path / "x.nc")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("platoon-sweep: error: ") and len(err.strip().splitlines()) == 1, err
    assert re.search(match, err), err
    assert not list(tmp_path.iterdir())


def test_simulation_sweep_warnings_and_force(capsys, tmp_path):
    # an unstable time step with the nonlinear modifications on: one warning line, then the sweep
    assert _main(["simulate", "--a", "25", "--vehicles", "20", "--T", "10", "--seed", "0,1",
                  "--workers", "1", "--quiet", "--out", str(tmp_path / "w.nc")]) == 0
    err = capsys.readouterr().err
    assert err.startswith("platoon-sweep: warning: time step dt = 0.1 s") and len(err.splitlines()) == 1
    # the same in linear mode is refused, unless forced; the runs then end non-finite
    task = SimulationTask(force=True)
    g = task.prepare(Grid.of(a=25.0, vehicles=20, T=400.0, cap_acceleration=False,
                             emergency_braking=False, nonnegative_speed=False))
    assert task.warnings and task.evaluate(g, np.arange(1))["finite"].tolist() == [False]
    with pytest.raises(ValueError, match="stability limit"):
        SimulationTask().prepare(Grid.of(a=25.0, vehicles=20, T=400.0, cap_acceleration=False,
                                         emergency_braking=False, nonnegative_speed=False))
    # the options that act somewhere in the grid are fine: delays with one of two connections
    assert SimulationTask().prepare(Grid.of(connection=["none", "twoway"], delay=[0.0, 0.8])).size == 4


def test_chunks_are_split_into_batches_that_fit_in_memory(monkeypatch):
    import simulate.sweep as sweep

    task = SimulationTask()
    g = task.prepare(Grid.of(seed=range(6), vehicles=20, T=10.0))
    whole = task.evaluate(g, np.arange(6))
    monkeypatch.setattr(sweep, "BATCH_BYTES", 1)  # one run per batch
    split = task.evaluate(g, np.arange(6))
    assert sweep._batches([task.config(p) for p in g.points(range(6))], 1) != []
    for name in whole:
        assert np.array_equal(whole[name], split[name], equal_nan=True), name


def test_old_max_acceleration_flag_of_the_sweep_still_works(capsys):
    from simulate.sweep_cli import build_parser, grid_from_args

    old = grid_from_args(build_parser().parse_args(["simulate", "--a-max", "2,2.5"]))
    assert "--a-max is deprecated" in capsys.readouterr().err
    assert old == grid_from_args(build_parser().parse_args(["simulate", "--acc-max", "2,2.5"]))
    assert old["a_max"] == [2.0, 2.5]
