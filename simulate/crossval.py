"""Cross-validation of the two engines: simulated linear growth rates against predicted roots.

For each configuration the ring is simulated with the nonlinear modifications off
(:meth:`.RingConfig.linear`) from a small perturbation (``1e-3`` m and m/s), and the growth or
decay rate is measured as the least-squares slope of ``log ||u(t)||`` over a window after the
transients, where ``u`` stacks the headway deviations and the speed deviations of all vehicles
(both unaffected by the translation of the whole ring). The prediction is the rightmost root of
the SAME finite ring from :mod:`stability`:

* start in vehicle Fourier mode ``k`` (``x_i = A cos(2 pi k i / M)``): shifting by one cell of
  ``n`` vehicles multiplies the shape by ``exp(2 pi i k n / M) = exp(i theta)`` with
  ``theta = 2 pi k / m`` (``m = M / n`` cells), so only the Bloch modes ``+-theta`` are excited
  and the rightmost root of that mode governs;
* random start: every mode is excited, and the rightmost root over all modes
  (:func:`stability.roots.rightmost_root` over :func:`stability.roots.ring_modes`) governs.

The simulator's modified Euler scheme is first order in ``dt``: its growth rate is
``Re lambda + C dt + O(dt^2)`` (for an undamped oscillator of frequency ``omega`` the scheme adds
``dt omega^2 / 4``). Each configuration is therefore run at ``dt`` and ``dt / 2`` and the rate
is Richardson-extrapolated, ``2 s(dt/2) - s(dt)``; both raw rates are reported too. With the
RK4 integrator (``integrator="rk4"``, fourth order) the extrapolation is
``(16 s(dt/2) - s(dt)) / 15``, and without extrapolation (``extrapolate=False``) each case is
run once, at ``dt``, and that rate is the measurement: ``platoon-crossval --integrator rk4
--dt 0.1 --no-extrapolation`` checks that RK4's raw rates at ``dt = 0.1`` s need no
extrapolation.

Run ``platoon-crossval`` for the table (``--quick`` for the short-ring subset the
tests use, ``--vehicles 120`` for the paper's ring).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from stability import Arrangement, PlatoonModel, parse_arrangement
from stability.command import CommandParser, finite_float, run_command, version
from stability.platoon import Connection
from stability.roots import mode_roots, ring_modes

from .config import INTEGRATORS, Integrator, Perturbation, RingConfig
from .result import SimulationResult
from .ring import simulate_ensemble
from .scheme import SCHEME_ORDER, linear_ring

if TYPE_CHECKING:
    from stability.vehicles import VehicleRing

__all__ = ["CrossvalCase", "GrowthComparison", "ComparisonTable", "perturbation_norm",
           "fit_growth_rate", "predicted_root", "run_length", "growth_rate_comparison",
           "default_cases", "heterogeneous_cases", "ring_file_case_ring", "RING_FILE_TOML", "format_table", "main"]

#: Default tolerances of the agreement: relative, and absolute near zero (1/s).
RTOL, ATOL = 0.05, 1e-4

#: Seconds between the frames the growth rates are fitted to (``platoon-crossval``).
_FRAME_INTERVAL = 0.2


@dataclass(frozen=True)
class CrossvalCase:
    """One configuration to cross-validate.

    Parameters
    ----------
    name : str
        Row label.
    config : RingConfig
        Ring, model, ``a``; ``T``, ``dt``, the perturbation and the nonlinear switches are set by
        :func:`growth_rate_comparison` (``config.dt`` is the coarse step of the pair).
    mode : int, optional
        Vehicle Fourier mode ``k`` of the start; ``None``: random start (seeded by
        ``config.seed``); ``"auto"``: the mode of the predicted rightmost root.
    T : float, optional
        Run length, s; default from the predicted rate (:func:`run_length`).
    """

    name: str
    config: RingConfig
    mode: int | str | None = "auto"
    T: float | None = None


@dataclass(frozen=True)
class GrowthComparison:
    """Predicted and measured growth rate of one case.

    Attributes
    ----------
    name : str
    vehicles : int
        Ring size.
    mode : int or None
        Vehicle Fourier mode of the start (``None``: random).
    theta : float
        Bloch angle per cell whose root is the prediction.
    predicted : complex
        The rightmost root predicted by :mod:`stability`, 1/s.
    measured : float
        Measured rate, 1/s: Richardson-extrapolated from ``raw``, or ``raw[0]`` without
        extrapolation.
    raw : tuple of float
        Measured rates at ``dt`` and ``dt / 2`` (at ``dt`` only without extrapolation).
    dt : float
    T : float
    window : tuple of float
        Fit window, s.
    rtol, atol : float
    integrator : {"euler", "rk4"}
    extrapolated : bool
        Whether ``measured`` is extrapolated (else the rate at ``dt`` itself).
    """

    name: str
    vehicles: int
    mode: int | None
    theta: float
    predicted: complex
    measured: float
    raw: tuple[float, ...]
    dt: float
    T: float
    window: tuple[float, float]
    rtol: float = RTOL
    atol: float = ATOL
    integrator: Integrator = "euler"
    extrapolated: bool = True

    @property
    def error(self) -> float:
        """``measured - Re(predicted)``, 1/s."""
        return self.measured - self.predicted.real

    @property
    def relative_error(self) -> float:
        """``|error| / |Re predicted|`` (``inf`` at a zero prediction)."""
        den = abs(self.predicted.real)
        return abs(self.error) / den if den > 0 else math.inf

    @property
    def agrees(self) -> bool:
        """Within ``rtol`` relative, or within ``atol`` absolute."""
        return abs(self.error) <= max(self.rtol * abs(self.predicted.real), self.atol)


@dataclass(frozen=True)
class ComparisonTable:
    """Rows of :class:`GrowthComparison`."""

    rows: tuple[GrowthComparison, ...] = field(default_factory=tuple)

    @property
    def all_agree(self) -> bool:
        """Every row agrees within its tolerances."""
        return all(r.agrees for r in self.rows)

    def to_dicts(self) -> list[dict]:
        """JSON-ready rows."""
        return [dict(name=r.name, vehicles=r.vehicles, mode=r.mode, theta=r.theta, predicted_re=r.predicted.real,
                     predicted_im=r.predicted.imag, measured=r.measured, raw=list(r.raw),
                     dt=r.dt, T=r.T, relative_error=r.relative_error, agrees=r.agrees,
                     integrator=r.integrator, extrapolated=r.extrapolated)
                for r in self.rows]


def perturbation_norm(result: SimulationResult) -> np.ndarray:
    """``||(h - h*, v - v*)||_2`` over vehicles at each stored time (translation-invariant)."""
    dh = result.headway - result.eq_headway
    dv = result.v - result.eq_speed
    return np.sqrt((dh ** 2).sum(axis=-1) + (dv ** 2).sum(axis=-1))


def fit_growth_rate(t, norm, window: tuple[float, float]) -> float:
    """Least-squares slope of ``log norm`` against ``t`` over ``window`` (1/s).

    Examples
    --------
    >>> t = np.linspace(0, 10, 101)
    >>> round(fit_growth_rate(t, 3 * np.exp(-0.2 * t), (2.0, 10.0)), 12)
    -0.2
    """
    t, norm = np.asarray(t, float), np.asarray(norm, float)
    sel = (t >= window[0]) & (t <= window[1])
    if sel.sum() < 3:
        raise ValueError(f"fit window {window} holds fewer than 3 stored frames")
    if not np.all(np.isfinite(norm[sel]) & (norm[sel] > 0)):
        raise ValueError("perturbation norm is not finite and positive over the fit window")
    return float(np.polyfit(t[sel], np.log(norm[sel]), 1)[0])


def _bloch_theta(k: int, cells: int) -> float:
    """Bloch angle per cell in ``[0, pi]`` of vehicle mode ``k`` (``-theta``: conjugate roots)."""
    th = (2 * math.pi * k / cells) % (2 * math.pi)
    return min(th, 2 * math.pi - th)


def predicted_root(config: RingConfig, mode: int | None) -> tuple[complex, float, float]:
    """Rightmost root governing a start in vehicle mode ``mode``, its Bloch angle, and the gap.

    Returns
    -------
    root : complex
        For a mode start the rightmost root of that mode; for a random start (``None``) the
        rightmost root over all modes.
    theta : float
        Its Bloch angle per cell in ``[0, pi]``.
    gap : float
        ``Re root`` minus the largest real part of every other excited root (the conjugate
        twin of mode ``-theta`` excluded), 1/s: transients decay like ``exp(-gap t)``.

    Raises
    ------
    ValueError
        If ``mode`` is a multiple of the cell count (it excites ``theta = 0``, which carries the
        translation root).
    """
    ring, a = linear_ring(config)  # a heterogeneous ring: the vehicles' own laws and a
    m = config.cells
    if mode is not None and mode % m == 0:
        raise ValueError(f"vehicle mode {mode} is a multiple of the {m} cells: it excites theta = 0")
    thetas = ring_modes(m) if mode is None else [_bloch_theta(int(mode), m)]
    roots = [mode_roots(ring, float(th), config.headway, a, count=3) for th in thetas]
    best = max(range(len(roots)), key=lambda i: roots[i].rightmost.real)
    root = roots[best].rightmost
    tol = 1e-9 * max(1.0, abs(root))
    real_mode = min(abs(thetas[best]), abs(thetas[best] - math.pi)) < 1e-12
    twins = (root, root.conjugate()) if real_mode else (root,)  # the excited pair itself
    rest = [r.real for i, mr in enumerate(roots) for r in mr.roots
            if not (i == best and any(abs(r - z) < tol for z in twins))]
    gap = root.real - max(rest) if rest else math.inf
    return root, float(thetas[best]), float(gap)


def run_length(rate: float, lo: float = 60.0, hi: float = 1500.0, e_folds: float = 6.0) -> float:
    """Run length (s) giving about ``e_folds`` e-folds of growth or decay, clipped to ``[lo, hi]``.

    Six e-folds keep an unstable mode below ``1e-3 e^6 = 0.4`` m (linear regime; the cosine
    OVF has no curvature at ``h = 22`` m) and a stable one well above round-off.
    """
    if rate == 0:
        return hi
    return float(np.clip(10 * math.ceil(e_folds / abs(rate) / 10), lo, hi))


def growth_rate_comparison(cases: Sequence[CrossvalCase], amplitude: float = 1e-3,
                           rtol: float = RTOL, atol: float = ATOL,
                           fit_start: float = 1 / 3, save_interval: float = 0.2,
                           progress: Callable[[float], None] | None = None,
                           integrator: Integrator = "euler", extrapolate: bool = True,
                           dt: float | None = None) -> ComparisonTable:
    """Simulate every case in the linear regime and compare with the predicted rightmost root.

    Parameters
    ----------
    cases : sequence of CrossvalCase
    amplitude : float
        Position (m) and speed (m/s) amplitude of the start. A random start of an unstable
        ring whose run is lengthened to outlast the transients is scaled down so that it ends
        below 0.1 m (linear regime).
    rtol, atol : float
        Agreement tolerances (see :attr:`GrowthComparison.agrees`).
    fit_start : float
        The fit window is ``[fit_start T, T]``; for a random start it begins no earlier than
        ``4 / gap`` (see :func:`predicted_root`).
    save_interval : float
        Stored-frame interval, s (a multiple of both steps).
    progress : callable, optional
        Called with the completed fraction (0..1) of each batch of runs.
    integrator : {"euler", "rk4"}
        The simulator's time-stepping scheme (``RingConfig.integrator``).
    extrapolate : bool
        Run at ``dt`` and ``dt / 2`` and extrapolate with the scheme's order
        (:data:`simulate.scheme.SCHEME_ORDER`);
        ``False``: run at ``dt`` only and report that rate.
    dt : float, optional
        The (coarse) step, s; default each case's ``config.dt``. A multiple of it (and of
        ``dt / 2`` when extrapolating) must make up ``save_interval``.

    Returns
    -------
    ComparisonTable

    Examples
    --------
    >>> cfg = RingConfig(PlatoonModel("none"), Arrangement.uniform(4), vehicles=40, L=880.0)
    >>> row = growth_rate_comparison([CrossvalCase("none N=4", cfg)]).rows[0]
    >>> row.mode, row.agrees
    (2, True)
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"unknown integrator {integrator!r}: expected one of {', '.join(INTEGRATORS)}")
    if dt is not None and not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"require dt > 0, got {dt!r}")
    plans = []
    for case in cases:
        cfg = case.config
        if case.mode == "auto":  # the mode of the predicted rightmost root
            _, th, _ = predicted_root(cfg, None)
            mode: int | None = int(round(th * cfg.cells / (2 * math.pi)))
        else:
            mode = None if case.mode is None else int(case.mode)
        root, th, gap = predicted_root(cfg, mode)
        T = case.T if case.T is not None else run_length(root.real)
        t0 = fit_start * T
        amp = amplitude
        if mode is None and math.isfinite(gap) and gap > 0 and case.T is None:
            # a random start excites every mode: start the fit after the transients
            # (exp(-4) of the runner-up), and scale the start so the end stays linear (<= 0.1 m)
            # but above round-off (>= 1e-8 m at the start: at most 16 e-folds of growth)
            t_max = 4000.0 if root.real <= 0 else min(4000.0, 16.0 / root.real)
            t0 = min(max(t0, 4.0 / gap), t_max / 1.5)
            T = float(min(max(T, 10 * math.ceil(1.5 * t0 / 10)), 10 * math.floor(t_max / 10)))
            if root.real > 0:
                amp = min(amplitude, 0.1 * math.exp(-root.real * T))
        pert = Perturbation(amp, amp, mode=mode)
        step = cfg.dt if dt is None else dt
        runs = [cfg.replace(T=T, dt=d, perturbation=pert, save_interval=save_interval,
                            integrator=integrator).linear()
                for d in ((step, step / 2) if extrapolate else (step,))]
        plans.append((case, mode, th, root, T, (t0, T), runs))
    results = simulate_ensemble([r for p in plans for r in p[6]], progress=progress)
    rows = []
    per = 2 if extrapolate else 1
    weight = 2.0 ** SCHEME_ORDER[integrator]
    for i, (case, mode, th, root, T, window, runs) in enumerate(plans):
        raw = tuple(fit_growth_rate(res.t, perturbation_norm(res), window) for res in results[per * i: per * (i + 1)])
        measured = (weight * raw[1] - raw[0]) / (weight - 1) if extrapolate else raw[0]
        rows.append(GrowthComparison(case.name, case.config.vehicles, mode, th, complex(root), measured, raw,
                                     runs[0].dt, T, window, rtol, atol, integrator, extrapolate))
    return ComparisonTable(tuple(rows))


def _arr(spec: str) -> Arrangement:
    """A uniform CAV platoon for a bare size (``"1"`` is a connected single CAV), else a cell."""
    return Arrangement.uniform(int(spec)) if spec.isdigit() else parse_arrangement(spec)


def default_cases(vehicles: int = 40, quick: bool = False) -> list[CrossvalCase]:
    """The cross-validation table: no/front/two-way connection, ``N = 1..8``, mixed cells,
    delays up to 1.6 s, stable and unstable, single-mode and random starts.

    Parameters
    ----------
    vehicles : int
        Ring size for every case whose cell divides it (others use the nearest multiple of the
        cell size); the headway is 22 m (``L = 22 vehicles``).
    quick : bool
        The subset the tests run (one case per kind; homogeneous rings only).

    Notes
    -----
    The full table ends with the heterogeneous rings of :func:`heterogeneous_cases`.
    """
    rows: list[tuple[str, Connection, str, float, float, int | str | None]] = [
        # name, connection, cell, delay, a, mode ("auto" / None = random)
        ("OVM-like N=1", "none", "1", 0.0, 0.6, "auto"),
        ("none N=4", "none", "4", 0.0, 0.6, "auto"),
        ("none N=8", "none", "8", 0.0, 0.6, "auto"),
        ("none N=4 random", "none", "4", 0.0, 0.6, None),
        ("none 6,1,1", "none", "6,1,1", 0.0, 0.6, "auto"),
        ("none 3,1", "none", "3,1", 0.0, 0.6, "auto"),
        ("front N=3", "front", "3", 0.0, 0.6, "auto"),
        ("front N=2 a=1", "front", "2", 0.0, 1.0, "auto"),
        ("front 3,3,1", "front", "3,3,1", 0.0, 0.6, "auto"),
        ("twoway N=2", "twoway", "2", 0.0, 0.6, "auto"),
        ("twoway N=4 td=0.35", "twoway", "4", 0.35, 0.6, "auto"),
        ("twoway N=4 td=0.8", "twoway", "4", 0.8, 0.6, "auto"),
        ("twoway N=4 td=1.2", "twoway", "4", 1.2, 0.6, "auto"),
        ("twoway N=4 td=1.6", "twoway", "4", 1.6, 0.6, "auto"),
        ("twoway N=4 td=1.6 random", "twoway", "4", 1.6, 0.6, None),
        ("twoway N=6 td=0.5 a=1.5", "twoway", "6", 0.5, 1.5, "auto"),
        ("twoway 4,4,1 td=0.8", "twoway", "4,4,1", 0.8, 0.6, "auto"),
        ("twoway 4,4,1 td=0.8 random", "twoway", "4,4,1", 0.8, 0.6, None),
    ]
    if quick:
        keep = {"OVM-like N=1", "none N=4 random", "none 6,1,1", "front N=3", "twoway N=2",
                "twoway N=4 td=1.6", "twoway 4,4,1 td=0.8", "none 3,1"}
        rows = [r for r in rows if r[0] in keep]
    out = []
    for name, conn, spec, td, a, mode in rows:
        arr = _arr(spec)
        n = arr.size
        M = vehicles if vehicles % n == 0 else max(n, n * round(vehicles / n))
        cfg = RingConfig(PlatoonModel(conn, delay=td), arr, vehicles=M, L=22.0 * M, a=a,
                         dt=0.05, seed=1)
        out.append(CrossvalCase(name, cfg, mode))
    if not quick:
        out += heterogeneous_cases(vehicles)
    return out


#: The ring file of the ring-file case (TOML: class tables and one row per vehicle, front to
#: back): two FVDM platoons of three and HDVs whose drivers differ in ``a`` and ``v_f``.
RING_FILE_TOML = """[hdv]
base = "ovm"
a = 0.6

[cav]
base = "fvdm"
lambda_dv = 0.3

[[vehicle]]
class = "cav"
platoon = "p1"
a = 1.0
[[vehicle]]
class = "cav"
platoon = "p1"
a = 0.9
lambda_dv = 0.25
[[vehicle]]
class = "cav"
platoon = "p1"
a = 1.1
lambda_dv = 0.35
[[vehicle]]
class = "hdv"
a = 0.55
v_f = 19.0
[[vehicle]]
class = "hdv"
a = 0.65
v_f = 21.0
[[vehicle]]
class = "hdv"
[[vehicle]]
class = "hdv"
a = 0.7
v_f = 18.5
[[vehicle]]
class = "cav"
platoon = "p2"
a = 1.2
[[vehicle]]
class = "cav"
platoon = "p2"
a = 1.0
lambda_dv = 0.2
[[vehicle]]
class = "cav"
platoon = "p2"
a = 0.8
lambda_dv = 0.4
[[vehicle]]
class = "hdv"
a = 0.5
v_f = 20.5
[[vehicle]]
class = "hdv"
a = 0.62
"""


def ring_file_case_ring(folder: str | None = None) -> VehicleRing:
    """The ring of the ring-file case, read by :func:`stability.vehicles.load_ring` from
    :data:`RING_FILE_TOML` written to a file (in ``folder``, default a temporary folder).

    Examples
    --------
    >>> ring = ring_file_case_ring()
    >>> ring.arrangement.label, ring.classes[:4].tolist()
    ('3,1x4,3,1,1', ['hdv', 'hdv', 'cav', 'cav'])
    """
    import os
    import tempfile

    from stability.vehicles import load_ring

    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        path = os.path.join(tmp, "crossval-ring.toml")
        with open(path, "w") as fh:
            fh.write(RING_FILE_TOML)
        return load_ring(path, seed=0)


def heterogeneous_cases(vehicles: int = 40, quick: bool = False) -> list[CrossvalCase]:
    """Heterogeneous rings (:mod:`stability.vehicles`): drivers drawn at random, CAVs with
    another law than the HDVs (FVDM, IDM), a reaction time with a communication delay, every
    link and driver with its own delay, a ring file. The prediction is
    :class:`stability.LinearRing` with ``vehicles=`` of the same
    definition the simulator runs (``RingConfig.vehicle_ring``).

    A drawn cell repeats around the ring (every cell the same drivers: Bloch modes, a mode
    start) unless its name says *whole ring* (one cell of every vehicle, a random start). The
    HDV ring starts in vehicle mode 4: its Bloch angle ``2 pi / 5`` per cell is that of mode 1
    too, but the rightmost root of that angle is on the branch of wavenumber 4 (the OVM's
    fastest-growing wave), which a mode-1 start hardly excites.

    Parameters
    ----------
    vehicles : int
        Ring size of the repeated cells (the nearest multiple of the cell size); whole rings
        and the ring file keep their own sizes.
    quick : bool
        The subset the tests run.
    """
    from stability.vehicles import Distribution, VehicleClass, VehicleRing

    U = Distribution
    ovm_hdv = VehicleClass("ovm", {"a": U("U", 0.5, 0.7), "v_f": U("U", 18.0, 22.0)})
    fvdm_cav = VehicleClass("fvdm", {"a": 1.0, "lambda_dv": 0.3})
    idm_cav = VehicleClass("idm", {"a": 1.0})
    # drivers near the OVM's threshold 2 V'(22) = 2.09 (a = 0.6 grows 2.4 m within the shortest run)
    near = VehicleClass("ovm", {"a": U("U", 1.6, 2.0), "v_f": U("U", 18.0, 22.0)})
    rows: list[tuple[str, PlatoonModel, str, VehicleClass, VehicleClass, int, int | None, int | str | None]] = [
        # name, model, cell, hdv, cav, seed, whole-ring size (None: repeated cell), mode
        ("het HDVs a,v_f ~ U", PlatoonModel("ovm"), "1x8", near, fvdm_cav, 3, None, 4),
        ("het HDVs whole ring", PlatoonModel("ovm"), "1x20", near, fvdm_cav, 5, 20, None),
        ("FVDM CAVs none 4,1,1", PlatoonModel("none"), "4,1,1", ovm_hdv, fvdm_cav, 1, None, "auto"),
        ("IDM CAVs front 3,1", PlatoonModel("front"), "3,1", VehicleClass("ovm", {"a": 0.6}), idm_cav,
         0, None, "auto"),
        ("FVDM twoway 4,1 td=0.5 tr=0.2", PlatoonModel("twoway", delay=0.5, reaction_delay=0.2), "4,1",
         ovm_hdv, fvdm_cav, 2, None, "auto"),
        ("FVDM twoway whole td=0.8 tr=0.3", PlatoonModel("twoway", delay=0.8, reaction_delay=0.3),
         "3,1,1,3,1,1,1", ovm_hdv, VehicleClass("fvdm", {"a": U("U", 0.9, 1.3), "lambda_dv": 0.3}),
         4, 11, None),
        ("ring file front td=0.4", PlatoonModel("front", delay=0.4), "", ovm_hdv, fvdm_cav, 0, 12, None),
        # every link its own delay, every driver its own reaction time
        ("own delays whole td,tr ~ U", PlatoonModel("twoway"), "3,2,1,1,2,1,1",
         VehicleClass("ovm", {"a": U("U", 0.5, 0.7), "reaction_delay": U("U", 0.1, 0.4)}),
         VehicleClass("fvdm", {"a": 1.0, "lambda_dv": 0.3, "delay": U("U", 0.2, 0.8), "reaction_delay": 0.1}),
         6, 11, None),
    ]
    if quick:
        keep = {"het HDVs a,v_f ~ U", "FVDM CAVs none 4,1,1", "ring file front td=0.4", "own delays whole td,tr ~ U"}
        rows = [r for r in rows if r[0] in keep]
    out = []
    for name, model, spec, hdv, cav, seed, whole, mode in rows:
        if name.startswith("ring file"):
            ring = ring_file_case_ring()
        else:
            ring = VehicleRing(parse_arrangement(spec), hdv, cav, seed)
        arr = ring.arrangement
        n = arr.size
        M = n if whole is not None else (vehicles if vehicles % n == 0 else max(n, n * round(vehicles / n)))
        cfg = RingConfig(model, arr, vehicles=M, L=22.0 * M, dt=0.05, seed=1, vehicle_ring=ring)
        out.append(CrossvalCase(name, cfg, mode))
    return out


def format_table(table: ComparisonTable) -> str:
    """Plain-text table of the comparison (without extrapolation: the rate at ``dt`` alone)."""
    pairs = all(r.extrapolated for r in table.rows)
    rates = f"{'meas dt':>12} {'meas dt/2':>12} {'extrapolated':>13}" if pairs else f"{'meas dt':>12}"
    head = (f"{'case':<26} {'M':>4} {'mode':>5} {'theta':>6} {'predicted Re':>13} {'Im':>8} "
            f"{rates} {'rel err':>9}  ok")
    lines = [head, "-" * len(head)]
    for r in table.rows:
        mode = "rand" if r.mode is None else str(r.mode)
        rel = f"{r.relative_error:9.2e}" if math.isfinite(r.relative_error) else "      inf"
        got = (f"{r.raw[0]:12.5e} {r.raw[1]:12.5e} {r.measured:13.6e}" if pairs else f"{r.measured:12.5e}")
        lines.append(f"{r.name:<26} {r.vehicles:>4} {mode:>5} {r.theta:6.3f} {r.predicted.real:13.6e} "
                     f"{r.predicted.imag:8.4f} {got} {rel}  {'yes' if r.agrees else 'NO'}")
    return "\n".join(lines)


def build_parser() -> CommandParser:
    """The argument parser of ``platoon-crossval``."""
    from stability.options import add_format, add_quiet

    ap = CommandParser(prog="platoon-crossval", description=__doc__.split("\n")[0],
                       epilog="Exit status: 0 every row agrees; 1 a row disagrees; 2 bad input; "
                              "130 interrupted.")
    ap.add_argument("--vehicles", type=int, default=40, help="ring size [40; the paper: 120]")
    ap.add_argument("--quick", action="store_true", help="the short subset the tests run")
    ap.add_argument("--heterogeneous", action="store_true",
                    help="only the heterogeneous rings (drawn drivers, FVDM/IDM CAVs with OVM HDVs, "
                         "reaction time with communication delay, a ring file); with --quick their subset")
    ap.add_argument("--integrator", choices=INTEGRATORS, default="euler",
                    help="the simulator's scheme: the paper's modified Euler step or RK4 [euler]")
    ap.add_argument("--dt", type=finite_float, default=None,
                    help="the (coarse) time step, s; a divisor of the 0.2 s frame interval [0.05]")
    ap.add_argument("--no-extrapolation", action="store_true",
                    help="run each case at --dt only and compare that rate (no Richardson extrapolation)")
    add_format(ap)
    add_quiet(ap)
    ap.add_argument("--force", action="store_true",
                    help="run a table beyond the size limits (about 1e10 vehicle-steps or 4 GiB)")
    return ap


def _run(argv: Sequence[str] | None) -> int:
    from .limits import check_workload
    from .progress import Progress

    ap = build_parser()
    args = ap.parse_args(argv)
    if args.vehicles < 8:
        ap.error(f"--vehicles {args.vehicles}: expected an integer >= 8")
    extrapolate = not args.no_extrapolation
    if args.dt is not None:
        frames = _FRAME_INTERVAL / (args.dt / 2 if extrapolate else args.dt)
        if not (args.dt > 0 and abs(frames - round(frames)) < 1e-9 * max(1.0, frames)):
            ap.error(f"--dt {args.dt:g}: expected a step > 0 whose {'half ' if extrapolate else ''}"
                     f"divides the {_FRAME_INTERVAL:g} s frame interval (e.g. 0.1, 0.05)")
    cases = (heterogeneous_cases(args.vehicles, args.quick) if args.heterogeneous
             else default_cases(args.vehicles, args.quick))
    # the longest runs the table can make (run_length; random starts up to 4000 s), at dt and
    # dt / 2, frames every 0.2 s
    check_workload([c.config.replace(T=4000.0 if c.mode is None else 1500.0, dt=d,
                                     save_interval=_FRAME_INTERVAL, integrator=args.integrator).linear()
                    for c in cases
                    for d in (((args.dt or c.config.dt),) + (((args.dt or c.config.dt) / 2,) if extrapolate else ()))],
                   force=args.force)
    progress = None if args.quiet else Progress("platoon-crossval")
    try:
        table = growth_rate_comparison(cases, progress=progress, integrator=args.integrator,
                                       extrapolate=extrapolate, dt=args.dt, save_interval=_FRAME_INTERVAL)
    finally:
        if progress is not None:
            progress.close()
    if args.format == "json":
        import json
        print(json.dumps({"version": version(), "rows": table.to_dicts()}, indent=1))
    else:
        print(format_table(table))
        how = "extrapolated" if extrapolate else "not extrapolated"
        print(f"\n{sum(r.agrees for r in table.rows)}/{len(table.rows)} within "
              f"{RTOL:.0%} (or {ATOL:g} 1/s near zero); a = per case, h = 22 m, exact delays; "
              f"{args.integrator}, {how}")
    return 0 if table.all_agree else 1


def main(argv: Sequence[str] | None = None) -> int:
    """Print the agreement table; exit status 1 if a row disagrees (2 for bad input, one line on
    stderr; 130 after Ctrl-C)."""
    return run_command("platoon-crossval", _run, argv)

