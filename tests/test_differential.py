"""Randomized differential tests: the engine's stable intervals of ``a`` against independent references.

The engine (``NeutralSolver`` for finite rings, ``stability_map`` for maps and the continuum) is
compared with references that share no code with its linearization (``tests/reference.py``):

* no delay: the dense eigenvalues of the full, unreduced ``2M x 2M`` Jacobian of the ring,
  scanned in ``a`` with every sign change of the growth rate bracketed;
* delays: a Chebyshev collocation (Breda, Maset & Vermiglio) of the whole ring's delay system;
* the continuum and rings too long for the dense reference: closed forms (OVM ``a_c = 2 V'``,
  Theorem 1, an OVM ring's ``2 V' cos^2(pi / M)``).

Comparison rule: every reference boundary must lie within a relative tolerance of an engine
boundary and vice versa, and at every scanned ``a`` away from the boundaries the verdict
stable/unstable must agree. The tolerance is ``1e-6`` against dense eigenvalues and closed
forms, and ``1e-4`` against the collocation, whose boundaries are checked to be bracketed
within ``1e-5`` both by it and by the collocation with half as many nodes again (a tenfold
margin over the discretization's own convergence). Where rounding keeps the reference from
resolving a boundary that finely (tiny ``V'``, tiny roots clustered near 0), the tolerance of
that boundary widens to the resolution measured there (:func:`_resolution`) and the summary
counts such cases. A point the engine marks uncertified may disagree; it is counted and
reported, never silently passed. Each engine call runs in a child process under a time limit:
a hang is a failure with the case printed.

Two tiers:

* fast (default ``pytest``): the issue's known cases as regression tests, a few closed-form and
  convergence checks, and a small hypothesis sample;
* soak (``pytest -m soak tests/test_differential.py``): at least 2000 random cases across
  connections, cells, ring sizes, headways, ``a_max``, delays and ``p``, with a summary.

Environment (all optional): ``DIFF_SOAK_CASES`` (default 2000), ``DIFF_FAST_CASES`` (12),
``DIFF_TIMEOUT`` (seconds per engine call; fast tier 60, soak 120: slow is not hung), ``DIFF_WORKERS`` (soak
processes; default the CPU count, at most 2), ``DIFF_REPORT`` (a file to which every case's
outcome is written, one JSON object per line).
"""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing as mp
import os
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings, strategies as st
from threadpoolctl import threadpool_limits

import reference as R
from stability import CosineOVF, PlatoonModel, parse_arrangement

#: the paper's OVF: V' vanishes at h_s = 7 and h_f = 37, the ends of the headway range
OVF = CosineOVF()
H_S, H_F = OVF.h_s, OVF.h_f

#: relative tolerances of the comparison rule (see the module docstring)
RTOL_DENSE = 1e-6
RTOL_SPECTRAL = 1e-4
#: How well the reference resolves each boundary b: the smallest d of these for which the
#: growth rate at b (1 - d) and b (1 + d) has opposite signs, each beyond its rounding noise
#: (:func:`reference.rate_and_noise`) and, for the collocation, the same with half as many nodes
#: again. The boundary's tolerance is then max(RTOL_DENSE, 2 d) (dense: d = 5e-7 normally) or
#: max(RTOL_SPECTRAL, 10 d) (collocation: d = 1e-5 normally, a tenfold margin over the
#: discretization's own convergence); a boundary resolved by none is unresolved: it is matched
#: within UNRESOLVED_TOL, and a disagreement about it makes the case inconclusive, not failed.
DENSE_LEVELS = (5e-7, 5e-6, 5e-5, 5e-4)
UNRESOLVED_TOL = 1e-2
SPECTRAL_LEVELS = (1e-5, 1e-4, 1e-3)
SPECTRAL_NODES = (12, 18, 27, 40)
#: the dense reference is used up to this many vehicles (cost ~ M^3 per evaluation)
DENSE_MAX = 200
#: scan densities (points per decade near V', per decade elsewhere, evenly spaced points)
GRID = {"fast": dict(fine=12, coarse=4, linear=10, rtol=1e-10), "soak": dict(fine=6, coarse=2, linear=5, rtol=1e-9)}
#: budget of the reference per case: rows of the eigenvalue problem
SIZE_CAP = {"fast": 200, "soak": 240}
#: seconds per engine call (for rings of more than 500 vehicles, in proportion to M: the
#: engine's work grows with the number of modes)
TIMEOUT = {"fast": 60.0, "soak": 120.0}


def _env(name, default, kind=float):
    val = os.environ.get(name)
    return kind(val) if val else default


# ---------------------------------------------------------------------------------------------
# cases
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """One engine call: a model, a cell, a ring (``M=None``: the continuum) and a scan range.

    ``entry`` is ``"solver"`` (``NeutralSolver``, finite rings) or ``"map"`` (``stability_map``,
    what the ``stabmap`` command runs).
    """

    connection: str
    cell: str
    M: int | None
    h: float
    a_max: float
    tau_f: float = 0.0
    tau_b: float = 0.0
    tau_r: float = 0.0
    p: float = 0.3
    entry: str = "solver"

    def model(self) -> PlatoonModel:
        return PlatoonModel(self.connection, p=self.p, delay=self.tau_f, delay_bwd=self.tau_b,
                            reaction_delay=self.tau_r)

    def arrangement(self):
        return parse_arrangement(self.cell)

    @property
    def slope(self) -> float:
        return float(OVF.derivative(self.h))

    def cli(self) -> str:
        """The same case as a ``stabmap`` command line."""
        ring = "--continuum" if self.M is None else f"--ring-vehicles {self.M}"
        out = (f"stabmap --model {self.connection} --arrangement {self.cell} {ring} --h {self.h!r} "
               f"--a-max {self.a_max!r} --p {self.p!r} --delay {self.tau_f!r} --delay-bwd {self.tau_b!r}")
        return out + (f" --reaction-delay {self.tau_r!r}" if self.tau_r else "")


def _delayed(case: Case) -> bool:
    """Whether any state of the ring is read with a positive lag (communication or reaction)."""
    if case.tau_r > 0:
        return True
    terms = R.platoon_terms(case.connection, case.arrangement(), case.p, case.tau_f, case.tau_b)
    return any(lag > 0 for veh in terms for _, _, lag in veh)


def _ovm_equivalent(case: Case) -> bool:
    """Every vehicle follows the one directly ahead without delay: an OVM ring (closed form)."""
    if case.tau_r:
        return False
    terms = R.platoon_terms(case.connection, case.arrangement(), case.p, case.tau_f, case.tau_b)
    return all(veh == [(1.0, 1, 0.0)] for veh in terms)


# ---------------------------------------------------------------------------------------------
# the engine, in a child process under a time limit
# ---------------------------------------------------------------------------------------------

def engine_answer(case: Case) -> tuple[list, bool]:
    """The engine's stable intervals (upper end ``None`` = up to ``a_max``) and its certificate."""
    from stability import LinearRing, stability_map
    from stability.neutral import NeutralSolver
    from stability.roots import ring_modes

    model, arr = case.model(), case.arrangement()
    if case.entry == "solver":
        if case.M is None:
            raise ValueError("the solver entry needs a finite ring")
        res = NeutralSolver(LinearRing(model, arr), ring_modes(case.M // arr.size), case.a_max,
                            "exact").solve([case.h])[0]
        intervals = res.intervals
    else:
        sm = stability_map(model, arr, delays=[case.tau_f], delay_bwd=case.tau_b, headways=[case.h],
                           ring_vehicles=case.M, a_max=case.a_max)
        res = sm.curves[0].points[0]
        intervals = res.stable_a
    # an engine without certification certifies everything (the strict reading)
    certified = bool(getattr(res, "certified", True))
    return [(float(lo), None if hi is None else float(hi)) for lo, hi in intervals], certified


def _engine_child(conn) -> None:
    """Serve engine calls until told to stop (one BLAS and numba thread: the parent computes too)."""
    threadpool_limits(1)
    try:
        import numba
        numba.set_num_threads(1)
    except Exception:  # numba absent or threading layer fixed: nothing to limit
        pass
    while True:
        try:
            case = conn.recv()
        except EOFError:
            return
        if case is None:
            return
        t0 = time.perf_counter()
        try:
            out = ("ok", engine_answer(case))
        except Exception as exc:  # reported as a failure of the case
            out = ("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}")
        conn.send(out + (time.perf_counter() - t0,))


class EngineProcess:
    """A persistent child process running engine calls; a call over its time limit kills it.

    The child keeps its caches (compiled kernels, symbolic work) between calls; after a
    timeout it is killed by its process id and a fresh one is started.
    """

    def __init__(self) -> None:
        # spawn, not fork: by the time a full test run gets here, numba's OpenMP threads are
        # running in this process, and a forked child of it aborts
        self._ctx = mp.get_context("spawn")
        self._proc = None
        self._start()

    def _start(self) -> None:
        self._conn, child = self._ctx.Pipe()
        self._proc = self._ctx.Process(target=_engine_child, args=(child,), daemon=True)
        self._proc.start()
        child.close()

    def submit(self, case: Case) -> None:
        if not self._proc.is_alive():
            self._start()
        self._t0 = time.monotonic()
        self._conn.send(case)

    def collect(self, timeout: float):
        """``(status, payload, seconds)``; status ``"ok"``, ``"error"`` or ``"timeout"``."""
        left = max(0.0, self._t0 + timeout - time.monotonic())
        try:
            ready = self._conn.poll(left)
        except (EOFError, OSError):
            ready = False
        if ready:
            try:
                status, payload, secs = self._conn.recv()
            except (EOFError, OSError):
                self._restart()
                return "error", "engine process died", time.monotonic() - self._t0
            if secs > timeout:
                return "timeout", payload, secs
            return status, payload, secs
        self._restart()
        return "timeout", None, time.monotonic() - self._t0

    def _restart(self) -> None:
        if self._proc.is_alive():
            self._proc.kill()  # our own child, by its pid
        self._proc.join(5)
        self._conn.close()
        self._start()

    def close(self) -> None:
        try:
            self._conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self._proc.join(2)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(2)


# ---------------------------------------------------------------------------------------------
# references
# ---------------------------------------------------------------------------------------------

@dataclass
class Expected:
    """The reference's answer in the form the comparison rule needs.

    ``samples`` are ``(a, stable)`` verdicts at decided points; ``tolerances`` the relative
    tolerance of each boundary; boundaries below ``a_floor`` are not resolved by the reference.
    """

    kind: str
    intervals: list
    boundaries: list
    samples: list
    a_floor: float
    rtol: float
    tolerances: list = dataclasses.field(default_factory=list)
    unresolved: list = dataclasses.field(default_factory=list)
    note: str = ""
    inconclusive: str | None = None

    def __post_init__(self):
        if not self.tolerances:
            self.tolerances = [self.rtol] * len(self.boundaries)
        if not self.unresolved:
            self.unresolved = [False] * len(self.boundaries)


def _closed_form(kind: str, a_c: float, a_max: float) -> Expected:
    """A half-line ``a > a_c``, sampled on a geometric grid around it."""
    grid = np.geomspace(1e-3 * min(a_c, a_max) + 1e-300, a_max, 60)
    samples = [(float(x), bool(x > a_c)) for x in grid if abs(x - a_c) > 1e-4 * a_c]
    inside = a_c < a_max * (1 - 1e-12)
    return Expected(kind, [(a_c, None)] if inside else [], [a_c] if inside else [], samples,
                    float(grid[0]), RTOL_DENSE, note=f"a_c = {a_c:.10g}")


def closed_form_reference(case: Case) -> Expected | None:
    """The closed form that applies to ``case``, if one does."""
    vp = case.slope
    if case.M is None and not case.tau_r:
        arr = case.arrangement()
        if case.connection == "ovm" or _ovm_equivalent(case):
            return _closed_form("closed form 2V'", 2 * vp, case.a_max)
        if case.connection == "none" and arr.is_uniform and arr.platoons[0].cav:
            N = arr.platoons[0].size
            return _closed_form(f"Theorem 1, N={N}", R.theorem1_critical(vp, N), case.a_max)
        return None
    if case.M is not None and _ovm_equivalent(case):
        return _closed_form("closed form 2V'cos^2(pi/M)", R.ovm_ring_critical(vp, case.M), case.a_max)
    return None


def _from_scan(scan: R.ScanResult, kind: str, rtol: float, levels: list, factor: float) -> Expected:
    """The scan's answer; ``levels`` holds each boundary's resolution (``None``: unresolved)."""
    samples = [(float(a), bool(r < 0)) for k, (a, r) in enumerate(zip(scan.grid, scan.rates))
               if scan.decided(k)]
    tols = [UNRESOLVED_TOL if d is None else max(rtol, factor * d) for d in levels]
    return Expected(kind, scan.intervals, list(scan.boundaries), samples, scan.a_floor, rtol, tols,
                    [d is None for d in levels], note=f"{scan.evaluations} evaluations")


def _resolution(b: float, rates, levels) -> tuple[float | None, str]:
    """How well the references ``rates`` (``a -> (rate, noise)``) resolve the boundary ``b``.

    Returns ``(d, "ok")`` for the first level ``d`` at which every reference has one sign at
    ``b (1 - d)`` and the other at ``b (1 + d)``, beyond its noise; ``(d, "discretization")``
    if there the references are each decided but disagree; ``(None, "noise")`` otherwise.
    """
    for d in levels:
        lo = [f(b * (1 - d)) for f in rates]
        hi = [f(b * (1 + d)) for f in rates]
        if not all(abs(g) > noise for g, noise in lo + hi):
            continue
        s_lo, s_hi = {g > 0 for g, _ in lo}, {g > 0 for g, _ in hi}
        if len(s_lo) > 1 or len(s_hi) > 1:
            return d, "discretization"
        if s_lo != s_hi:
            return d, "ok"
    return None, "noise"


def _physics_key(case: Case, tier: str):
    """What the reference depends on: the whole ring's terms, the headway, the reaction time.

    Cases that differ only in ways that act on nothing (a delay without connection, a cell
    written as ``4x30`` instead of ``4``) share one reference; a smaller ``a_max`` truncates
    the answer computed for a larger one.
    """
    cell = R.platoon_terms(case.connection, case.arrangement(), case.p, case.tau_f, case.tau_b)
    return (tier, case.M, tuple(tuple(t) for t in cell) * (case.M // len(cell)), case.h, case.tau_r)


_CACHE: dict = {}


def _truncate(ref: Expected, a_max: float) -> Expected:
    """The reference's answer on ``(0, a_max]`` from one over a longer range."""
    intervals = [(lo, None if hi is None or hi >= a_max else hi) for lo, hi in ref.intervals if lo < a_max]
    keep = [k for k, b in enumerate(ref.boundaries) if b < a_max]
    return dataclasses.replace(ref, intervals=intervals, boundaries=[ref.boundaries[k] for k in keep],
                               tolerances=[ref.tolerances[k] for k in keep],
                               unresolved=[ref.unresolved[k] for k in keep],
                               samples=[(a, s) for a, s in ref.samples if a <= a_max])


def compute_reference(case: Case, tier: str) -> Expected:
    """The independent answer for ``case`` (cached per physics, see :func:`_physics_key`)."""
    if case.M is None or case.M > DENSE_MAX:
        return _compute_reference(case, tier)
    key = _physics_key(case, tier)
    hit = _CACHE.get(key)
    if hit is None or hit[0] < case.a_max:
        _CACHE[key] = hit = (case.a_max, _compute_reference(case, tier))
    return _truncate(hit[1], case.a_max)


def _compute_reference(case: Case, tier: str) -> Expected:
    closed = closed_form_reference(case)
    if case.M is None or case.M > DENSE_MAX:
        if closed is None:
            raise ValueError(f"no reference for {case}")
        return closed
    model, arr = case.model(), case.arrangement()
    grid = GRID[tier]
    if not _delayed(case):
        scan = R.reference_stable_set(model, arr, case.M, case.h, case.a_max, **grid)
        dense = scan.reference
        res = [_resolution(b, [lambda a: R.rate_and_noise(dense, a)], DENSE_LEVELS) for b in scan.boundaries]
        return _from_scan(scan, "dense", RTOL_DENSE, [d for d, _ in res], 2)
    for nodes in SPECTRAL_NODES:
        scan = R.reference_stable_set(model, arr, case.M, case.h, case.a_max, nodes=nodes, **grid)
        finer = R.SpectralReference(model, arr, case.M, case.h, nodes + nodes // 2)
        rates = [lambda a, r=scan.reference: R.rate_and_noise(r, a), lambda a, f=finer: R.rate_and_noise(f, a)]
        res = [_resolution(b, rates, SPECTRAL_LEVELS) for b in scan.boundaries]
        if not any(why == "discretization" for _, why in res):
            break  # more nodes help the discretization only, not rounding
    out = _from_scan(scan, f"spectral N={nodes}", RTOL_SPECTRAL, [d for d, _ in res], 10)
    if any(why == "discretization" for _, why in res):
        out.inconclusive = f"collocation not converged at N={nodes}"
    return out


# ---------------------------------------------------------------------------------------------
# the comparison rule
# ---------------------------------------------------------------------------------------------

def _inside(intervals, a) -> bool:
    return any(lo < a and (hi is None or a < hi) for lo, hi in intervals)


def compare(intervals, ref: Expected, a_max: float) -> tuple[list[str], list[str]]:
    """Disagreements between the engine's intervals and the reference.

    Returns ``(problems, doubtful)``: ``doubtful`` are disagreements about boundaries the
    reference does not resolve above rounding (both empty: they agree).
    """
    rtol = ref.rtol
    top = a_max * (1 - rtol)  # a boundary this close to a_max is the end of the range
    eng = sorted(x for lo, hi in intervals for x in (lo, hi) if x is not None and 0 < x < top)
    refb = [(b, t, u) for b, t, u in zip(ref.boundaries, ref.tolerances, ref.unresolved) if b < top]
    problems, doubtful = [], []
    for b, t, u in refb:
        if not any(abs(e - b) <= t * max(e, b) for e in eng):
            (doubtful if u else problems).append(
                f"reference boundary {b:.10g}{' (unresolved)' if u else ''} has no engine boundary "
                f"within rtol {t:.2g}")
    problems += [f"engine boundary {e:.10g} has no reference boundary within rtol {rtol:.2g}"
                 for e in eng if e > ref.a_floor * (1 + rtol)
                 and not any(abs(e - b) <= t * max(e, b) for b, t, _ in refb)]
    # verdicts away from every boundary (each with its own tolerance)
    edges = [(e, rtol) for e in eng] + [(b, t) for b, t, _ in refb]
    bad = [(a, s) for a, s in ref.samples
           if not any(abs(a - e) <= max(10 * rtol, 2 * t) * max(a, e) for e, t in edges)
           and _inside(intervals, a) != s]
    if bad:
        a, s = bad[0]
        problems.append(f"verdict differs at {len(bad)} sample(s), e.g. a={a:.6g}: reference "
                        f"{'stable' if s else 'unstable'}, engine {'unstable' if s else 'stable'}")
    if ref.inconclusive:  # the reference itself did not converge: nothing it says is certain
        doubtful, problems = doubtful + problems, []
    return problems, doubtful


def _fmt(intervals) -> str:
    if not intervals:
        return "[]"
    return "[" + ", ".join(f"({lo:.7g}, {'a_max' if hi is None else f'{hi:.7g}'})" for lo, hi in intervals) + "]"


def check_case(case: Case, tier: str, engine: EngineProcess, overlap: bool = True,
               timeout: float | None = None) -> dict:
    """Run the engine (in ``engine``'s child) and the reference, and apply the comparison rule.

    Returns a record with ``status``: ``agree``, ``uncertified`` (disagrees, engine did not
    certify: allowed, reported), ``inconclusive`` (the only disagreements concern boundaries the
    reference does not resolve, or its collocation did not converge), or a
    failure: ``fail`` (certified and wrong), ``timeout``, ``error``.
    """
    if timeout is None:
        timeout = _env("DIFF_TIMEOUT", TIMEOUT[tier]) * max(1.0, (case.M or 0) / 500)
    rec = {"case": dataclasses.asdict(case), "cli": case.cli()}
    if overlap:
        engine.submit(case)  # the child computes while this process does the reference
    t0 = time.perf_counter()
    try:
        with threadpool_limits(1):
            ref = compute_reference(case, tier)
    except Exception as exc:
        ref = None
        rec["reference_error"] = f"{type(exc).__name__}: {exc}"
    rec["reference_seconds"] = time.perf_counter() - t0
    if not overlap:
        engine.submit(case)
    status, payload, secs = engine.collect(timeout)
    rec["engine_seconds"] = secs
    if ref is not None:
        rec.update(reference=_fmt(ref.intervals), reference_kind=ref.kind, reference_note=ref.note,
                   tolerance=max(ref.tolerances, default=ref.rtol), unresolved=sum(ref.unresolved))
    if status == "timeout":
        rec.update(status="timeout", detail=f"engine exceeded {timeout:g} s")
        return rec
    if status == "error":
        rec.update(status="error", detail=payload)
        return rec
    intervals, certified = payload
    rec.update(engine=_fmt(intervals), certified=certified)
    if ref is None:
        rec.update(status="error", detail="reference failed: " + rec["reference_error"])
        return rec
    problems, doubtful = compare(intervals, ref, case.a_max)
    if problems:
        rec.update(status="fail" if certified else "uncertified", detail="; ".join(problems + doubtful))
    elif doubtful:
        rec.update(status="inconclusive", detail="; ".join(([ref.inconclusive] if ref.inconclusive else [])
                                                          + doubtful))
    else:
        rec.update(status="agree", detail="")
    return rec


FAILING = ("fail", "timeout", "error")


def describe(rec: dict) -> str:
    c = rec["case"]
    M = "continuum" if c["M"] is None else c["M"]
    return (f"[{rec['status']}] {c['connection']} cell={c['cell']} M={M} h={c['h']!r} "
            f"a_max={c['a_max']:.6g} tau_f={c['tau_f']:.4g} tau_b={c['tau_b']:.4g} tau_r={c['tau_r']:.4g} "
            f"p={c['p']:.4g} entry={c['entry']}: engine {rec.get('engine', '-')} "
            f"(certified={rec.get('certified', '-')}, {rec['engine_seconds']:.1f} s), reference "
            f"{rec.get('reference', '-')} ({rec.get('reference_kind', '-')}, rtol {rec.get('tolerance', 0):.2g}, "
            f"{rec['reference_seconds']:.1f} s)"
            f"{': ' + rec['detail'] if rec.get('detail') else ''}\n    {rec['cli']}")


def summarize(records: list[dict], seconds: float) -> str:
    counts = {k: sum(r["status"] == k for r in records)
              for k in ("agree", "uncertified", "inconclusive", "fail", "timeout", "error")}
    uncert = sum(r.get("certified") is False for r in records)
    lines = [f"{len(records)} cases in {seconds:.0f} s: {counts['agree']} agreeing, "
             f"{counts['uncertified']} disagreeing but uncertified ({uncert} uncertified in all), "
             f"{counts['inconclusive']} inconclusive (reference), "
             f"{counts['fail'] + counts['timeout'] + counts['error']} failures "
             f"({counts['fail']} wrong and certified, {counts['timeout']} timeouts, {counts['error']} errors)"]
    loose = sum(r.get("tolerance", 0) > (RTOL_SPECTRAL if "spectral" in r.get("reference_kind", "") else RTOL_DENSE)
                for r in records)
    lines[0] += f"; {loose} compared with a tolerance loosened to the reference's resolution"
    lines += [describe(r) for r in records if r["status"] not in ("agree",)]
    return "\n".join(lines)


def _report(records: list[dict]) -> None:
    path = os.environ.get("DIFF_REPORT")
    if path:
        with open(path, "a") as fh:
            for r in records:
                fh.write(json.dumps(r) + "\n")


@pytest.fixture(scope="module")
def engine():
    proc = EngineProcess()
    yield proc
    proc.close()


# ---------------------------------------------------------------------------------------------
# case generation (hypothesis)
# ---------------------------------------------------------------------------------------------

MIXED = ["6,1,1", "3,1", "4,2", "2,5", "6,3,4", "5,5", "2,1", "3,3,1", "4,1,2", "1,4,1,1", "2,2,1", "7,1"]


def _h(rng) -> float:
    """A headway in ``(h_s, h_f)``; one in five within ``1e-3`` of either end (tiny ``V'``)."""
    if rng.random() < 0.2:
        u = rng.uniform(2e-4, 1e-3)
        return H_S + u if rng.random() < 0.5 else H_F - u
    return rng.uniform(H_S + 1e-3, H_F - 1e-3)


def _a_max(rng) -> float:
    """Log-uniform in ``[0.5, 1e4]``, with both ends drawn one time in twenty each."""
    u = rng.random()
    return 0.5 if u < 0.05 else 1e4 if u < 0.1 else 10.0 ** rng.uniform(math.log10(0.5), 4.0)


def _delay(rng) -> float:
    """0 (two times in five), 3 s (one in twenty), else uniform in ``[0.01, 3]`` s (below 10 ms
    the history interval is a numerical artefact, for the engine and the reference alike)."""
    u = rng.random()
    return 0.0 if u < 0.4 else 3.0 if u < 0.45 else rng.uniform(0.01, 3.0)


def _p(rng) -> float:
    u = rng.random()
    return 0.0 if u < 0.1 else 5.0 if u < 0.15 else rng.uniform(0.0, 5.0)


def _choice(rng, weights: dict):
    return rng.choices(list(weights), weights=list(weights.values()))[0]


def _log_int(rng, lo: int, hi: int) -> int:
    """An integer in ``[lo, hi]``, log-uniform (short rings common, long ones present)."""
    return min(hi, int(math.exp(rng.uniform(math.log(lo), math.log(hi + 1)))))


def _rows_per_cell(case: Case) -> int:
    """Rows of the reference's eigenvalue problem per cell (first collocation): ``2 n`` states
    plus ``N`` history nodes for each state read with a delay."""
    n = case.arrangement().size
    if not _delayed(case):
        return 2 * n
    # three cells: in a one-cell ring a leader may follow itself (a constant headway)
    ref = R.SpectralReference(case.model(), case.arrangement(), 3 * n, case.h, SPECTRAL_NODES[0])
    return -(-ref.size() // 3)


def sample_finite(rng, tier: str) -> Case:
    """A finite ring: any connection; uniform, mixed or whole-ring cells; M within the budget."""
    connection = _choice(rng, {"ovm": 1, "none": 1, "front": 2, "twoway": 2})
    kind = _choice(rng, {"uniform": 4, "mixed": 3, "whole": 1})
    if kind == "uniform":
        N = rng.randint(1, 8)
        cell = "1c" if N == 1 else str(N)
    elif kind == "mixed":
        cell = (rng.choice(MIXED) if rng.random() < 0.5
                else ",".join(str(rng.randint(1, 6)) for _ in range(rng.randint(2, 4))))
    else:  # one cell is the whole ring (a single mode, theta = 0)
        cell = ",".join(str(rng.randint(1, 6)) for _ in range(rng.randint(2, 8)))
    n = parse_arrangement(cell).size
    tau_f = _delay(rng)
    tau_b = tau_f if rng.random() < 0.5 else _delay(rng)
    tau_r = rng.uniform(0.01, 1.0) if rng.random() < 0.07 else 0.0
    case = Case(connection, cell, n, _h(rng), _a_max(rng), tau_f, tau_b, tau_r, _p(rng),
                _choice(rng, {"solver": 4, "map": 1}))
    rows, cap = _rows_per_cell(case), SIZE_CAP[tier]
    if _delayed(case) and rows * (2 if n == 1 else 1) > cap:  # too many delayed states: no delay
        case = dataclasses.replace(case, tau_r=0.0, tau_f=0.0, tau_b=0.0)
        rows = 2 * n
    if kind == "whole":
        return case
    # ring size: up to 40 vehicles, one time in sixteen up to 200 (the dense reference costs
    # M^3 per evaluation); delayed rings within the collocation's budget
    m_min = 2 if n == 1 else 1
    m_max = DENSE_MAX // n if not _delayed(case) else min(DENSE_MAX // n, cap // rows)
    if rng.random() < 15 / 16:
        m_max = min(m_max, max(m_min, 40 // n))
    return dataclasses.replace(case, M=n * _log_int(rng, m_min, max(m_min, m_max)))


def sample_closed_form(rng) -> Case:
    """The continuum (OVM; no connection with identical platoons) or a long OVM-equivalent ring
    (``M`` from 201 to 2000), against closed forms. Delays here act on nothing."""
    delay = _delay(rng)
    if rng.random() < 0.75:
        connection, N = rng.choice([("ovm", 1), ("none", 1)] + [("none", N) for N in range(2, 9)])
        return Case(connection, "1c" if N == 1 else str(N), None, _h(rng), _a_max(rng), delay, delay,
                    0.0, _p(rng), "map")
    connection, cell = rng.choice([("ovm", "1"), ("none", "1c"), ("none", "2")])
    M = _log_int(rng, DENSE_MAX + 1, 2000)
    M += M % parse_arrangement(cell).size
    return Case(connection, cell, M, _h(rng), _a_max(rng), delay, delay, 0.0, 0.3, "solver")


def random_case(tier: str):
    """A random case: finite rings, and one in forty the continuum or a long ring.

    Hypothesis supplies the (derandomized, reproducible) seed of a standard random generator,
    and the explicit distributions above say what is drawn how often, including the edges
    (``p = 0``, ``a_max`` at both ends, headways within 1e-3 of the ends).
    """
    return st.randoms(use_true_random=True).map(
        lambda rng: sample_closed_form(rng) if rng.random() < 0.025 else sample_finite(rng, tier))


def draw_cases(strategy, count: int) -> list[Case]:
    """``count`` cases from ``strategy``: reproducible (derandomized, no database), no shrinking
    (cases are compared after generation, all of them, so a failure never stops the run)."""
    out: list[Case] = []

    # too_slow: drawing a case sizes its reference (a small Jacobian per draw), by design
    @settings(max_examples=count, derandomize=True, database=None, deadline=None,
              phases=[Phase.generate], suppress_health_check=[HealthCheck.too_slow])
    @given(strategy)
    def collect(case):
        out.append(case)

    collect()
    return out


# ---------------------------------------------------------------------------------------------
# fast tier: the issue's known cases
# ---------------------------------------------------------------------------------------------

KNOWN = [
    # crossings missed at low frequency: the issue quotes 2 V' cos^2(pi/120) = 2.0930
    pytest.param(Case("none", "2", 120, 22.0, 5.0, entry="map"), id="none-N2-M120"),
    # same critical a (0.32367 in the issue) for every a_max in [5, 1e4] (largest first: the
    # reference computed for it serves the others, truncated)
    pytest.param(Case("twoway", "4", 120, 22.0, 1e4, entry="map"), id="twoway-N4-M120-amax1e4"),
    pytest.param(Case("twoway", "4", 120, 22.0, 100.0, entry="map"), id="twoway-N4-M120-amax100"),
    pytest.param(Case("twoway", "4", 120, 22.0, 5.0, entry="map"), id="twoway-N4-M120-amax5"),
    # whole-ring cells (0.62128 in the issue)
    pytest.param(Case("none", "8x10,1x40", 120, 22.0, 5.0, entry="map"), id="none-8x10,1x40-M120"),
    # no connection: the delay acts on nothing, so this equals --N 4 (0.8347)
    pytest.param(Case("none", "4x30", 120, 22.0, 5.0, 0.5, 0.5, entry="map"), id="none-4x30-M120-delay0.5"),
    pytest.param(Case("none", "4", 120, 22.0, 5.0, 0.5, 0.5, entry="map"), id="none-N4-M120-delay0.5"),
    # front connection with mixed platoon sizes (0.3883)
    pytest.param(Case("front", "6,3,4", 52, 25.52, 5.0, entry="map"), id="front-6,3,4-M52"),
    # low frequency near the lower end of the headway range (0.1312)
    pytest.param(Case("none", "5,5", 20, 9.699, 5.0, entry="map"), id="none-5,5-M20"),
    # hang: two-way connection with platoons of different sizes
    pytest.param(Case("twoway", "4,2", 24, 22.0, 5.0, entry="map"), id="twoway-4,2-M24"),
    # tiny V' within 1e-3 of the ends, large a_max
    pytest.param(Case("twoway", "4", 40, H_S + 5e-4, 1e4), id="twoway-N4-M40-h7.0005-amax1e4"),
    pytest.param(Case("none", "3", 60, H_F - 5e-4, 1e4), id="none-N3-M60-h36.9995-amax1e4"),
]


@pytest.mark.parametrize("case", KNOWN)
def test_known_cases(case, engine):
    """The issue's cases: engine against the dense reference computed here."""
    rec = check_case(case, "fast", engine)
    _report([rec])
    assert rec["status"] in ("agree", "uncertified"), describe(rec)


FOUND = [
    # tiny V' (h within 3e-4 of h_s) and a large a_max: the lowest crossing, near 2e-6, was missed
    pytest.param(Case("none", "6", 12, H_S + 2.6e-4, 1000.0), id="none-N6-M12-h7.00026-amax1000"),
    # a one-cell ring (theta = 0 only) with a reaction time: the engine found no stable a
    pytest.param(Case("front", "6", 6, 17.416711727294427, 319.6905948483694, tau_r=0.2847225502062578,
                      entry="map"), id="front-N6-M6-reaction0.285"),
]


@pytest.mark.parametrize("case", FOUND)
def test_cases_found_by_the_soak(case, engine):
    """Certified disagreements the soak found, kept as regression tests."""
    rec = check_case(case, "fast", engine)
    _report([rec])
    assert rec["status"] in ("agree", "uncertified"), describe(rec)


@pytest.mark.parametrize("case", [
    pytest.param(Case("ovm", "1", None, 22.0, 5.0, entry="map"), id="ovm-continuum"),
    pytest.param(Case("ovm", "1", None, H_F - 5e-4, 1e4, entry="map"), id="ovm-continuum-h36.9995"),
    pytest.param(Case("none", "5", None, H_S + 5e-4, 50.0, 1.0, 1.0, entry="map"), id="none-N5-continuum-delay1"),
    pytest.param(Case("none", "8", None, 30.0, 5.0, entry="map"), id="none-N8-continuum"),
    pytest.param(Case("ovm", "1", 600, 22.0, 5.0), id="ovm-M600"),
])
def test_closed_forms(case, engine):
    """The continuum (OVM 2V', Theorem 1) and a long OVM ring (2V'cos^2(pi/M)) in closed form."""
    rec = check_case(case, "fast", engine)
    _report([rec])
    assert rec["status"] in ("agree", "uncertified"), describe(rec)


# ---------------------------------------------------------------------------------------------
# fast tier: the references themselves
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("h", [H_S + 5e-4, 22.0, H_F - 5e-4])
def test_dense_reference_matches_ovm_closed_form(h):
    """The dense reference reproduces ``2 V' cos^2(pi / M)`` to 1e-9, also where V' ~ 5e-5."""
    with threadpool_limits(1):
        scan = R.reference_stable_set(PlatoonModel("ovm"), parse_arrangement("1"), 50, h, 1e4, **GRID["fast"])
    a_c = R.ovm_ring_critical(float(OVF.derivative(h)), 50)
    assert len(scan.intervals) == 1 and scan.intervals[0][1] is None
    assert scan.intervals[0][0] == pytest.approx(a_c, rel=1e-9)


def test_reference_laws_match_platoon_laws():
    """Who follows whom, rebuilt from the paper, equals ``PlatoonModel.laws`` (two readings of
    the same text), for every connection and a range of cells."""
    for connection in ("ovm", "none", "front", "twoway"):
        for cell in ["1c", "1", "4", *MIXED, "6x3,1x4", "1c,1,2"]:
            arr = parse_arrangement(cell)
            model = PlatoonModel(connection, p=0.7, delay=0.4, delay_bwd=0.9)
            ours = R.platoon_terms(connection, arr, 0.7 if connection == "twoway" else 0.0, 0.4, 0.9)
            theirs = [[(float(t.weight.subs(model.values)), t.offset, float(t.delay.subs(model.values)))
                       for t in law.terms] for law in model.laws(arr)]
            assert ours == theirs, (connection, cell)


@pytest.mark.parametrize("case", [
    Case("twoway", "4", 16, 22.0, 5.0, 0.8, 0.8, p=0.3),
    Case("ovm", "1", 6, 30.0, 8.0, tau_r=0.3),
])
def test_spectral_reference_converges(case, engine):
    """Doubling the collocation nodes moves no boundary by more than 1e-8 (relative), far inside
    the 1e-4 tolerance; and the engine agrees with the reference."""
    model, arr = case.model(), case.arrangement()
    with threadpool_limits(1):
        coarse = R.reference_stable_set(model, arr, case.M, case.h, case.a_max, nodes=12, **GRID["soak"])
        fine = R.reference_stable_set(model, arr, case.M, case.h, case.a_max, nodes=24, **GRID["soak"])
    assert coarse.boundaries, "expected at least one boundary"
    assert len(coarse.boundaries) == len(fine.boundaries)
    np.testing.assert_allclose(coarse.boundaries, fine.boundaries, rtol=1e-8)
    rec = check_case(case, "fast", engine)
    _report([rec])
    assert rec["status"] in ("agree", "uncertified"), describe(rec)


@pytest.mark.parametrize("tau", [0.5, 1.0, 3.0])
def test_collocation_against_lambert_w(tau):
    """The collocation of ``u'(t) = -u(t - tau)``: its rightmost eigenvalues are
    ``W_k(-tau) / tau`` (Lambert W, branches 0 and -1), to 1e-10 with 24 nodes."""
    from scipy.special import lambertw

    A, S = R.collocated_generator([np.zeros((1, 1)), -np.ones((1, 1))], [0.0, tau], 24)
    ev = np.linalg.eigvals(A)
    exact = np.array([lambertw(-tau, k) / tau for k in (0, -1)])
    for root in np.concatenate([exact, exact.conj()]):
        assert np.min(np.abs(ev - root)) < 1e-10 * max(1.0, abs(root))
    assert ev.real.max() == pytest.approx(exact.real.max(), rel=1e-10)


# ---------------------------------------------------------------------------------------------
# random cases: a small sample in the fast tier, the soak on demand
# ---------------------------------------------------------------------------------------------

def test_random_cases_fast(engine):
    """A small reproducible hypothesis sample of random cases (all compared, then judged)."""
    cases = draw_cases(random_case("fast"), _env("DIFF_FAST_CASES", 12, int))
    t0 = time.perf_counter()
    records = [check_case(c, "fast", engine) for c in cases]
    _report(records)
    text = summarize(records, time.perf_counter() - t0)
    print(text)
    failures = [r for r in records if r["status"] in FAILING]
    assert not failures, text.splitlines()[0] + " (every case that did not agree is in the captured stdout)"


_WORKER_ENGINE: EngineProcess | None = None


def _soak_worker_init() -> None:
    threadpool_limits(1)


def _soak_one(case: Case) -> dict:
    global _WORKER_ENGINE
    if _WORKER_ENGINE is None:
        _WORKER_ENGINE = EngineProcess()
    # sequential within a worker: the workers themselves fill the cores
    return check_case(case, "soak", _WORKER_ENGINE, overlap=False)


@pytest.mark.soak
def test_soak(capsys):
    """At least 2000 random cases (``DIFF_SOAK_CASES``), spread over ``DIFF_WORKERS`` processes."""
    cases = draw_cases(random_case("soak"), _env("DIFF_SOAK_CASES", 2000, int))
    workers = _env("DIFF_WORKERS", min(2, os.cpu_count() or 1), int)
    t0 = time.perf_counter()
    ctx = mp.get_context("spawn")  # see EngineProcess
    records = []
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_soak_worker_init) as ex:
        for k, rec in enumerate(ex.map(_soak_one, cases, chunksize=1), 1):
            records.append(rec)
            if k % 100 == 0:
                with capsys.disabled():  # progress on the terminal, not in the captured output
                    print(f"\nsoak: {k}/{len(cases)} cases, {time.perf_counter() - t0:.0f} s, "
                          f"{sum(r['status'] in FAILING for r in records)} failures", flush=True)
    _report(records)
    text = summarize(records, time.perf_counter() - t0)
    print(text)
    failures = [r for r in records if r["status"] in FAILING]
    assert not failures, text.splitlines()[0] + " (every case that did not agree is in the captured stdout)"
