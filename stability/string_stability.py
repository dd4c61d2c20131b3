"""Head-to-tail string stability: leader-to-follower transfer functions and the peak-gain test.

The control engineer's view of a platoon model. Cut the ring open: an OPEN STRING of ``K``
cells (``K n`` vehicles, the cell's platoons repeated front to back) drives behind one vehicle
whose motion is prescribed, the INPUT vehicle, and a disturbance of that motion travels down
the string. The string is string stable (head-to-tail, in the L2 sense) when no frequency is
amplified on the way, ``sup_w |G(i w)| <= 1``.

Input and output
----------------
``G(s) = X_out(s) / X_in(s)``, the ratio of the Laplace transforms of the deviations of two
vehicles' positions from the steady state (``x_j(t) = x*_j(t) + xi_j(t)``, zero initial
deviations). Speeds and accelerations are ``s`` and ``s^2`` times the positions, so the
speed-to-speed and acceleration-to-acceleration maps are the same transfer function: one gain
for all three.

* Input: the vehicle the string's front vehicle follows. That is the vehicle directly ahead,
  except for a connected leader (``front``, ``twoway``) behind a CAV platoon, which follows the
  leader of that platoon, ``n_ahead`` gaps ahead (``OpenString.input_gaps``). Its motion is
  prescribed: nothing the string does acts back on it.
* Output: a string vehicle, by default the rearmost (string index 0; indices run rear to front,
  as in a cell: index ``i`` is cell ``i // n`` from the rear, vehicle ``i % n`` of that cell).
* The rearmost platoon has no platoon behind it: its leader has the law of a leader with no CAV
  platoon behind (forward term only, weight 1), exactly as :meth:`~stability.platoon.PlatoonModel.laws` treats a
  leader followed by an HDV. So the head-to-tail transfer is well defined for two-way coupling.

Construction
------------
The string's laws are those :meth:`~stability.platoon.PlatoonModel.laws` gives the cell ``[platoon ahead] + K
cells + [HDV]`` (the platoon ahead gives the front leader its target; the HDV behind says that
no CAV platoon follows), linearized by :class:`~stability.linear.LinearRing` (the base law's
partials at the equilibrium, :meth:`~stability.linear.LinearRing.couplings`). Nothing is derived by hand here.

* Frequency responses: the engine's mode matrix ``P(s)`` (:meth:`~stability.linear.LinearRing.mode_matrix`; no
  coupling wraps around, so ``theta`` plays no role) restricted to the string's rows gives
  ``P_SS X_S = -p_in X_in``; ``G(i w)`` is one entry of the solution. Any delay treatment; with
  ``method="exact"`` every delay is the exact factor ``exp(-i w tau)``.
* Transfer functions (rational delay treatments): each row times its own delay denominators is
  polynomial, ``alpha_i X_i = beta_i X_f(i) + gamma_i X_b(i)``, with the forward target
  ``f(i)`` ahead and, for a two-way leader, the backward target ``b(i)`` behind (the leader of
  the platoon behind, whose forward target is ``i``). Eliminating vehicles rear to front gives
  ``X_i = T_i X_f(i)`` with ``T_i = beta_i d_b / (alpha_i d_b - gamma_i n_b)``
  (``T_b = n_b / d_b``), and ``G`` is the product of the ``T_i`` along the path from the output
  to the input, in which the ``d_b`` of successive vehicles cancel exactly. Without a backward
  term ``T_i = beta_i / alpha_i`` is the vehicle's own leader-to-follower transfer.

The peak-gain test
------------------
For these models ``G(0) = 1`` (a uniform shift of the whole string is a steady state), so the
supremum is at least 1, and it is often approached as ``w -> 0+``. :func:`peak_gain` therefore
combines (1) the low-frequency expansion ``|G(i w)|^2 = 1 + c_2 w^2 + c_4 w^4 + ...`` from the
Taylor series of ``P(s)`` at ``s = 0`` (exact for every treatment), which decides a peak too
small or too close to 0 for any grid (``c_2 > 0``: gain above 1 for small ``w``); (2) a
logarithmic frequency grid over eight decades, seeded with the string's pole frequencies and
the low-frequency estimate of the peak; (3) a bounded scalar optimiser (Brent) around every
local maximum of the grid. The test is only meaningful for an asymptotically stable string (a
finite L2 gain); the string's rightmost characteristic root is reported and checked as well.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg
from scipy.optimize import minimize_scalar

from .arrangement import Arrangement, Platoon, parse_arrangement
from .delays import DelayMethod
from .linear import Couplings, DelaySystem, LinearRing
from .platoon import PlatoonModel, VehicleLaw
from .roots import matrix_polynomial_roots
from .spectral import spectral_eigenvalues

if TYPE_CHECKING:  # python-control is imported lazily: importing it costs about a second
    import control

__all__ = ["DEFAULT_PADE", "OpenString", "leader_transfer", "leader_response",
           "head_to_tail_transfer", "head_to_tail_response", "PeakGain", "peak_gain",
           "plot_peak_gain"]

#: Delay treatment of the functions that return rational transfer functions or state spaces.
DEFAULT_PADE = "pade:4"


# -- input normalization ---------------------------------------------------------------------
def as_model(model: PlatoonModel | str) -> PlatoonModel:
    """A :class:`PlatoonModel`, or a connection name (``"ovm"``, ``"none"``, ...) with defaults."""
    if isinstance(model, PlatoonModel):
        return model
    if isinstance(model, str):
        return PlatoonModel(model)  # raises on an unknown connection, naming the choices
    raise ValueError(f"model must be a PlatoonModel or a connection name, got {model!r}")


def as_arrangement(arrangement: Arrangement | str | int) -> Arrangement:
    """An :class:`~stability.arrangement.Arrangement`, a spec for :func:`parse_arrangement` (``"6,1,1"``; ``1`` is an
    HDV) or a platoon size ``N`` for :meth:`~stability.arrangement.Arrangement.uniform` (``1`` a connected CAV)."""
    if isinstance(arrangement, Arrangement):
        return arrangement
    if isinstance(arrangement, str):
        return parse_arrangement(arrangement)
    if isinstance(arrangement, (int, np.integer)) and not isinstance(arrangement, bool):
        return Arrangement.uniform(int(arrangement))
    raise ValueError(f"arrangement must be an Arrangement, a spec like '6,1,1' or a platoon size, "
                     f"got {arrangement!r}")


def check_count(value, name: str) -> int:
    """``value`` as an int, or ValueError unless it is an integer ``>= 1``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def check_point(h: float, a: float) -> tuple[float, float]:
    for name, val, unit in (("headway h", h, "m"), ("sensitivity a", a, "1/s")):
        if not (isinstance(val, (int, float, np.floating, np.integer)) and np.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be a finite number > 0 {unit}, got {val!r}")
    return float(h), float(a)


def check_index(value, size: int, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < size:
        raise ValueError(f"{name} must be an integer in 0..{size - 1} (rear to front), got {value!r}")
    return int(value)


# -- small polynomial helpers (coefficients highest power first, as in python-control) ---------
def _product(polys) -> np.ndarray:
    out = np.ones(1)
    for p in polys:
        out = np.polymul(out, p)
    return out


def _trim(p: np.ndarray) -> np.ndarray:
    p = np.trim_zeros(np.asarray(p, dtype=float), "f")
    return p if p.size else np.zeros(1)


def _delay_series(method: DelayMethod, tau: float, order: int) -> np.ndarray:
    """Taylor coefficients (lowest power first) at ``s = 0`` of ``method``'s ``exp(-s tau)``."""
    out = np.zeros(order + 1)
    if tau == 0:
        out[0] = 1.0
        return out
    if method.is_exact:
        return np.array([(-tau) ** j / math.factorial(j) for j in range(order + 1)])
    num, den = (np.asarray(p, float)[::-1] for p in method.polynomials(tau))
    num = np.pad(num, (0, max(0, order + 1 - num.size)))
    den = np.pad(den, (0, max(0, order + 1 - den.size)))
    for j in range(order + 1):  # series division num / den
        out[j] = (num[j] - np.dot(den[1:j + 1], out[j - 1::-1][:j])) / den[0]
    return out


def _extended_cell(arrangement: Arrangement, cells: int) -> Arrangement:
    """``[platoon ahead] + cells x arrangement + [HDV]``, front to back.

    The platoon ahead of a cell is the rear platoon of the next cell; the HDV behind gives the
    rear platoon's leader the law of a leader with no CAV platoon behind.
    """
    platoons = arrangement.platoons
    return Arrangement((platoons[-1],) + platoons * cells + (Platoon(1, cav=False),))


class OpenString:
    """The linearization of an open string of ``cells`` cells behind a prescribed input vehicle.

    Normalizes the inputs and linearizes once; responses and transfer functions are then cheap.
    See the module docstring for what the input and output are.

    Parameters
    ----------
    model : PlatoonModel or str
        A connection name (``"ovm"``, ``"none"``, ``"front"``, ``"twoway"``) means that model
        with its defaults. Delays must act on whole headways (``delay_target="headway"``).
    arrangement : Arrangement, str or int
        The cell, front to back: an :class:`~stability.arrangement.Arrangement`, a spec (``"6,1,1"``, ``1`` an HDV) or
        a platoon size ``N`` (:meth:`~stability.arrangement.Arrangement.uniform`).
    h, a : float
        Equilibrium headway (m) and sensitivity (1/s), both ``> 0``.
    cells : int
        ``K >= 1`` copies of the cell.

    Attributes
    ----------
    size : int
        Vehicles in the string, ``K n``.
    input_gaps : int
        How many gaps ahead of the string's front vehicle the input vehicle is.
    laws : tuple of VehicleLaw
        The string vehicles' laws, rear (index 0) to front.

    Raises
    ------
    ValueError
        For a bad argument, delays on the remote position only, or a degenerate equilibrium
        (no restoring force, e.g. ``V'(h) = 0``).

    Examples
    --------
    >>> s = OpenString("front", 4, 22.0, 0.6, cells=2)
    >>> s.size, s.input_gaps, s.path()      # rear follower, its leader, the leader ahead
    (8, 4, (0, 3, 7))
    >>> round(abs(complex(s.response(0.0))), 12)   # a uniform shift of the string: G(0) = 1
    1.0
    """

    def __init__(self, model: PlatoonModel | str, arrangement: Arrangement | str | int,
                 h: float, a: float, cells: int = 1) -> None:
        self.model = as_model(model)
        self.arrangement = as_arrangement(arrangement)
        self.h, self.a = check_point(h, a)
        self.cells = check_count(cells, "number of cells K")
        self._ring = ring = LinearRing(self.model, _extended_cell(self.arrangement, self.cells))
        if not ring.common_point:
            raise ValueError("open strings need delays on whole headways (delay_target='headway'); "
                             f"got delay_target={self.model.delay_target!r} with delays")
        N = self.size = self.cells * self.arrangement.size
        self.laws: tuple[VehicleLaw, ...] = ring.laws[1:N + 1]
        self._partials = ring.partial_values(self.h, self.a)
        cp = ring.couplings(self.h, self.a)
        rows = (cp.row >= 1) & (cp.row <= N)  # extended index = string index + 1
        col = cp.col[rows] - 1
        ahead = np.unique(col[col >= N])
        if ahead.size != 1 or np.any(cp.shift[rows] != 0) or np.any(col < 0):
            raise RuntimeError("internal: the string must read exactly one vehicle ahead of it")
        self.input_gaps = int(ahead[0]) - N + 1
        self._input_col = int(ahead[0]) + 1  # in the extended cell
        col[col >= N] = N  # the input is column N
        self._row, self._col = cp.row[rows] - 1, col
        self._lag, self._order, self._coef = cp.lag[rows], cp.order[rows], cp.coefficient[rows]
        self.reaction_delay = cp.reaction_delay
        P0 = self._series(0, DelayMethod())[0]
        if np.linalg.cond(P0[:, :N]) > 1e12:
            raise ValueError(f"degenerate equilibrium at h={self.h:g} m: no restoring force (the string "
                             "does not follow its input at zero frequency); expected a headway "
                             "where the base law depends on the headway, e.g. V'(h) > 0")
        self._targets()

    def _targets(self) -> None:
        """Forward and backward target of every string vehicle (from its nonzero couplings)."""
        self._fwd, self._bwd = [], []
        for i in range(self.size):
            sel = (self._row == i) & (self._coef != 0)
            cols = set(self._col[sel].tolist()) - {i}
            fwd, bwd = [c for c in cols if c > i], [c for c in cols if c < i]
            if len(fwd) != 1 or len(bwd) > 1:
                raise RuntimeError(f"internal: vehicle {i} reads {sorted(cols)}")
            self._fwd.append(fwd[0])
            self._bwd.append(bwd[0] if bwd else None)
        for i, b in enumerate(self._bwd):
            if b is not None and self._fwd[b] != i:
                raise RuntimeError(f"internal: vehicle {i} reads {b} backwards, which does not follow it")

    def couplings(self) -> Couplings:
        """The string vehicles' couplings, :class:`~stability.linear.Couplings` in string indices
        (rear 0 to front ``K n - 1``; column ``K n`` is the input vehicle; no shifts)."""
        return Couplings(self._row.copy(), self._col.copy(), np.zeros_like(self._row), self._lag.copy(),
                         self._order.copy(), self._coef.copy(), self.reaction_delay)

    @property
    def label(self) -> str:
        cells = f" x {self.cells}" if self.cells > 1 else ""
        return f"{self.model.label}; cell {self.arrangement.label}{cells}; h={self.h:g}, a={self.a:g}"

    @property
    def delayed(self) -> bool:
        """Whether any coupling is delayed."""
        return bool(np.any(self._lag[self._coef != 0] > 0) or self.reaction_delay > 0)

    def path(self, output: int = 0) -> tuple[int, ...]:
        """String indices from ``output`` to the front, each the forward target of the previous."""
        i = check_index(output, self.size, "output vehicle")
        out = []
        while i < self.size:
            out.append(i)
            i = self._fwd[i]
        return tuple(out)

    def two_way(self, vehicle: int) -> bool:
        """Whether string vehicle ``vehicle`` also reads a vehicle behind it."""
        return self._bwd[check_index(vehicle, self.size, "vehicle")] is not None

    # -- frequency responses ----------------------------------------------------------------
    def matrix(self, s, method: DelayMethod | str = "exact") -> np.ndarray:
        """The string's rows of the engine's mode matrix, columns ``(string..., input)``.

        Shape ``s.shape + (K n, K n + 1)``: ``P_SS X_S + p_in X_in = 0``.
        """
        N = self.size
        P = self._ring.mode_matrix(np.asarray(s, dtype=complex), 0.0, self.h, self.a, method,
                                  partials=self._partials)
        cols = list(range(1, N + 1)) + [self._input_col]
        return P[..., 1:N + 1, :][..., cols]

    def response(self, omega, output: int = 0, method: DelayMethod | str = "exact") -> np.ndarray:
        """``G(i w)``: input vehicle to string vehicle ``output``, batched over ``omega`` (rad/s)."""
        out = check_index(output, self.size, "output vehicle")
        P = self.matrix(1j * np.asarray(omega, dtype=float), method)
        X = np.linalg.solve(P[..., :-1], -P[..., -1:])
        return X[..., out, 0]

    def vehicle_response(self, vehicle: int, omega, method: DelayMethod | str = "exact") -> np.ndarray:
        """String vehicle ``vehicle``'s own transfer from the vehicle it follows, at ``i w``.

        Raises ValueError for a two-way leader (it reads two vehicles).
        """
        i = self._one_way(vehicle)
        P = self.matrix(1j * np.asarray(omega, dtype=float), method)
        return -P[..., i, self._fwd[i]] / P[..., i, i]

    def _one_way(self, vehicle: int) -> int:
        if self.two_way(vehicle):
            raise ValueError(f"vehicle {vehicle} is a two-way leader: it follows two vehicles, so it "
                             "has no single leader-to-follower transfer; use the head-to-tail transfer")
        return int(vehicle)

    # -- rational transfer functions ---------------------------------------------------------
    @staticmethod
    def _rational(method: DelayMethod | str, delayed: bool) -> DelayMethod:
        method = DelayMethod.parse(method)
        if method.is_exact and delayed:
            raise ValueError("exact delays have no rational transfer function: expected method "
                             "'pade:K' (K >= 1) or 'taylor', or use the frequency response for G(i w)")
        return method

    def row_polynomials(self, method: DelayMethod | str = DEFAULT_PADE) -> list[dict[int, np.ndarray]]:
        """Each string row times its delay denominators: ``{column: polynomial}`` per vehicle.

        Row ``i`` reads ``sum_c poly[c](s) X_c = 0`` with column ``K n`` the input; highest
        power first. The diagonal entry is ``alpha_i``, the others ``-beta_i``, ``-gamma_i``.
        """
        method = self._rational(method, self.delayed)
        rat = lambda tau: method.polynomials(float(tau))  # noqa: E731  (ones for tau = 0)
        n_r, d_r = rat(self.reaction_delay)
        rows = []
        for i in range(self.size):
            sel = np.flatnonzero((self._row == i) & (self._coef != 0))
            lags = sorted({float(x) for x in self._lag[sel]} - {0.0})
            den = _product([d_r] + [rat(t)[1] for t in lags])
            poly: dict[int, np.ndarray] = {i: np.polymul([1.0, 0.0, 0.0], den)}
            for e in sel:
                lag = float(self._lag[e])
                factor = _product([n_r, rat(lag)[0]] + [rat(t)[1] for t in lags if t != lag])
                term = -self._coef[e] * np.polymul(factor, [1.0] + [0.0] * int(self._order[e]))
                c = int(self._col[e])
                poly[c] = np.polyadd(poly.get(c, np.zeros(1)), term)
            rows.append({c: _trim(p) for c, p in poly.items()})
        return rows

    def _eliminated(self, method: DelayMethod | str) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(beta_i, den_i)`` per vehicle: with every vehicle behind eliminated,
        ``X_i = T_i X_f(i)``, ``T_i = beta_i d_b / den_i`` (``d_b = den_b``; no ``d_b`` without a
        backward term)."""
        rows = self.row_polynomials(method)
        out: list[tuple[np.ndarray, np.ndarray]] = []
        for i, row in enumerate(rows):
            beta = -row[self._fwd[i]]
            b = self._bwd[i]
            if b is None:
                out.append((beta, row[i]))
            else:  # X_b = T_b X_i closes the backward term: alpha d_b - gamma beta_b d_bb
                beta_b, d_b = out[b]
                bb = self._bwd[b]
                n_b = beta_b if bb is None else np.polymul(beta_b, out[bb][1])
                out.append((beta, np.polyadd(np.polymul(row[i], d_b), np.polymul(row[b], n_b))))
        return out

    def transfer_polynomials(self, output: int = 0, method: DelayMethod | str = DEFAULT_PADE
                             ) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator of the head-to-tail ``G(s)`` (highest power first, monic)."""
        path = self.path(output)
        T = self._eliminated(method)
        # prod_i beta_i d_b(i) / den_i, where d_b(i) = den_b(i) cancels when b(i) precedes i
        num, den = [T[i][0] for i in path], []
        for k, i in enumerate(path):
            b = self._bwd[i]
            if b is not None and not (k > 0 and path[k - 1] == b):
                num.append(T[b][1])
            if k + 1 == len(path) or self._bwd[path[k + 1]] != i:
                den.append(T[i][1])
        return _monic(_product(num), _product(den))

    def vehicle_polynomials(self, vehicle: int, method: DelayMethod | str = DEFAULT_PADE
                            ) -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator of one vehicle's own transfer (unidirectional laws only)."""
        i = self._one_way(vehicle)
        row = self.row_polynomials(method)[i]
        return _monic(-row[self._fwd[i]], row[i])

    def transfer(self, output: int = 0,
                 method: DelayMethod | str = DEFAULT_PADE) -> "control.TransferFunction":
        """The head-to-tail ``G(s)`` as a python-control transfer function (inputs ``x_in``)."""
        import control

        num, den = self.transfer_polynomials(output, method)
        return control.tf(num, den, inputs=["x_in"], outputs=[f"x_{int(output)}"])

    def vehicle_transfer(self, vehicle: int,
                         method: DelayMethod | str = DEFAULT_PADE) -> "control.TransferFunction":
        """One vehicle's own transfer from the vehicle it follows (python-control)."""
        import control

        num, den = self.vehicle_polynomials(vehicle, method)
        f = self._fwd[vehicle]
        return control.tf(num, den, inputs=[f"x_{f}" if f < self.size else "x_in"],
                          outputs=[f"x_{int(vehicle)}"])

    # -- characteristic roots and low-frequency expansion ------------------------------------
    def components(self) -> list[tuple[int, ...]]:
        """Groups of vehicles that read each other (two-way leaders chained by their backward
        terms; every other vehicle alone). Every other coupling points forward, so the string's
        characteristic function is the product of the groups' own."""
        comp = list(range(self.size))
        for i, b in enumerate(self._bwd):
            if b is not None:
                comp[i] = comp[b]
        groups: dict[int, list[int]] = {}
        for i, c in enumerate(comp):
            groups.setdefault(c, []).append(i)
        return [tuple(g) for g in groups.values()]

    def delay_system(self, members=None) -> DelaySystem:
        """Vehicles ``members`` (default all) with every other vehicle and the input held still,
        as a delay system in ``u = (xi, xi')``."""
        members = list(range(self.size)) if members is None else list(members)
        m = len(members)
        local = np.full(self.size + 1, -1)
        local[members] = np.arange(m)
        keep = (local[self._row] >= 0) & (local[self._col] >= 0)
        total = self._lag + self.reaction_delay
        lags = sorted(set(total[keep].tolist()) | {0.0})
        mats = []
        for lag in lags:
            B = np.zeros((2 * m, 2 * m), dtype=complex)
            if lag == 0.0:
                B[:m, m:] = np.eye(m)
            sel = keep & (total == lag)
            np.add.at(B, (m + local[self._row[sel]], local[self._col[sel]] + m * self._order[sel]),
                      self._coef[sel])
            mats.append(B)
        return DelaySystem(tuple(lags), tuple(mats))

    def poles(self, method: DelayMethod | str = "exact", nodes: int | None = None) -> np.ndarray:
        """Characteristic roots of the string (input held still), rightmost first.

        Computed per group of :meth:`components` (identical groups once). Rational treatments:
        the eigenvalues of the group's polynomial matrix (exact; Pade poles of rows that need
        not carry them may be among them, all in the left half-plane). Exact delays: the
        spectral approximation of :func:`~stability.spectral.spectral_eigenvalues` with
        ``nodes`` Chebyshev nodes (its rightmost values are accurate to many digits).
        """
        method = DelayMethod.parse(method)
        spectral = method.is_exact and self.delayed
        rows = None if spectral else self.row_polynomials(method)
        if spectral and nodes is None:
            tau = float(np.max(self._lag)) + self.reaction_delay
            nodes = int(np.clip(20 + 3 * tau * (1 + float(np.max(np.abs(self._coef)))), 20, 36))
        found: dict[bytes, np.ndarray] = {}
        out = []
        for group in self.components():
            if spectral:
                system = self.delay_system(group)
                key = repr(system.lags).encode() + b"".join(B.tobytes() for B in system.matrices)
            else:
                C = self._polynomial_matrix(rows, group)
                key = C.tobytes() + repr(C.shape).encode()
            if key not in found:
                found[key] = (spectral_eigenvalues(system, nodes) if spectral
                              else matrix_polynomial_roots(C))
            out.append(found[key])
        ev = np.concatenate(out)
        return ev[np.argsort(-ev.real, kind="stable")]

    @staticmethod
    def _polynomial_matrix(rows: list[dict[int, np.ndarray]], group) -> np.ndarray:
        """Coefficients (lowest power first) of the rows and columns ``group`` of the string's
        polynomial matrix (:meth:`row_polynomials`)."""
        local = {v: k for k, v in enumerate(group)}
        deg = max(rows[i][c].size for i in group for c in rows[i] if c in local) - 1
        C = np.zeros((deg + 1, len(group), len(group)))
        for i in group:
            for c, p in rows[i].items():
                if c in local:
                    C[: p.size, local[i], local[c]] += p[::-1]
        return C

    def _series(self, order: int, method: DelayMethod) -> np.ndarray:
        """Taylor coefficients at ``s = 0`` of :meth:`matrix`, shape ``(order + 1, K n, K n + 1)``."""
        N = self.size
        P = np.zeros((order + 1, N, N + 1))
        if order >= 2:
            P[2, :, :N] += np.eye(N)
        react = _delay_series(method, self.reaction_delay, order)
        for lag in set(self._lag.tolist()):
            ser = np.convolve(react, _delay_series(method, lag, order))[: order + 1]
            for e in np.flatnonzero(self._lag == lag):
                k = int(self._order[e])
                P[k:, self._row[e], self._col[e]] -= self._coef[e] * ser[: order + 1 - k]
        return P

    def gain_expansion(self, output: int = 0,
                       method: DelayMethod | str = "exact") -> tuple[float, float, float]:
        """``(|G(0)|, c_2, c_4)`` with ``|G(i w)|^2 = |G(0)|^2 (1 + c_2 w^2 + c_4 w^4 + O(w^6))``.

        From the Taylor series of ``P(s)`` at 0, exact for every delay treatment.
        """
        out = check_index(output, self.size, "output vehicle")
        P = self._series(4, DelayMethod.parse(method))
        A, b = P[:, :, :-1], P[:, :, -1]
        lu = scipy.linalg.lu_factor(A[0])
        X: list[np.ndarray] = []
        for j in range(5):  # P_SS(s) X(s) = -p_in(s), order by order
            rhs = b[j] + sum((A[i] @ X[j - i] for i in range(1, j + 1)), np.zeros(self.size))
            X.append(-scipy.linalg.lu_solve(lu, rhs))
        g = np.array([x[out] for x in X]) * (1j ** np.arange(5))  # G(i w) in powers of w
        mag2 = np.convolve(g, np.conj(g))[:5].real
        return float(math.sqrt(mag2[0])), float(mag2[2] / mag2[0]), float(mag2[4] / mag2[0])

    def frequency_scale(self) -> float:
        """A natural frequency of the string's laws, rad/s (``sqrt`` of the largest position
        coupling, or the largest speed coupling)."""
        x = np.abs(self._coef[self._order == 0])
        v = np.abs(self._coef[self._order == 1])
        return float(max(math.sqrt(x.max()) if x.size else 0.0, v.max() if v.size else 0.0, 1e-6))


def _monic(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    num, den = _trim(num), _trim(den)
    return num / den[0], den / den[0]


# -- the public functions ----------------------------------------------------------------------
def leader_transfer(model: PlatoonModel | str, arrangement: Arrangement | str | int, h: float, a: float,
                    vehicle: int = 0, *,
                    method: DelayMethod | str = DEFAULT_PADE) -> "control.TransferFunction":
    """One vehicle's leader-to-follower transfer function ``X_i(s) / X_target(s)``.

    Input: the deviation of the position (equally: speed, acceleration) of the vehicle that
    vehicle ``vehicle`` of the cell follows (its law's single term); output: its own. The same
    law it has on the ring; for a unidirectional law only (``ovm``, ``none``, ``front``, and the
    followers and one-way leaders of ``twoway``).

    Parameters
    ----------
    model, arrangement, h, a
        As for :class:`OpenString`.
    vehicle : int
        Index in the cell, rear (0) to front.
    method : DelayMethod or str
        Delay treatment: ``"pade:K"`` (``K >= 1``), ``"taylor"``, or ``"exact"`` for an
        undelayed law (exact delays are not rational: see :func:`leader_response`).

    Returns
    -------
    control.TransferFunction
        SISO, denominator monic.

    Raises
    ------
    ValueError
        For a bad argument or a two-way leader.

    Examples
    --------
    The OVM follower ``a V' / (s^2 + a s + a V')``; at ``h = 22``, ``V' = pi/3``:

    >>> G = leader_transfer("ovm", "1", 22.0, 0.6)
    >>> [round(float(c), 6) for c in G.den[0][0]], [round(float(c), 6) for c in G.num[0][0]]
    ([1.0, 0.6, 0.628319], [0.628319])
    """
    arr = as_arrangement(arrangement)
    string = OpenString(model, arr, h, a, cells=1)
    i = check_index(vehicle, arr.size, "vehicle")
    _same_law_as_ring(string, i)
    return string.vehicle_transfer(i, method)


def leader_response(model: PlatoonModel | str, arrangement: Arrangement | str | int, h: float, a: float,
                    omega, vehicle: int = 0, *, method: DelayMethod | str = "exact") -> np.ndarray:
    """``G_i(i w)`` of :func:`leader_transfer`, with any delay treatment (default exact).

    Examples
    --------
    The leader of a front-connected platoon of four, told the motion of the leader ahead with a
    delay of 0.35 s:

    >>> import numpy as np
    >>> from stability import PlatoonModel
    >>> m = PlatoonModel("front", delay=0.35)
    >>> G = leader_response(m, 4, 22.0, 0.6, [0.0, 0.5], vehicle=3)
    >>> np.round(np.abs(G), 6)
    array([1.      , 0.543843])
    >>> bool(np.allclose(G, leader_response(m, 4, 22.0, 0.6, [0.0, 0.5], vehicle=3, method="pade:6")))
    True
    """
    arr = as_arrangement(arrangement)
    string = OpenString(model, arr, h, a, cells=1)
    i = check_index(vehicle, arr.size, "vehicle")
    _same_law_as_ring(string, i)
    return string.vehicle_response(i, omega, method)


def _same_law_as_ring(string: OpenString, vehicle: int) -> None:
    """The open string gives a vehicle the law it has on the ring unless it is a two-way leader
    (the rear platoon's leader loses its backward term); refuse that case."""
    ring_law = string.model.laws(string.arrangement)[vehicle]
    vals = string.model.values

    def effective(law: VehicleLaw):
        return sorted((t.offset, float(t.delay.subs(vals))) for t in law.terms
                      if float(t.weight.subs(vals)) != 0)

    if any(off < 0 for off, _ in effective(ring_law)):
        raise ValueError(f"vehicle {vehicle} is a two-way leader: it follows two vehicles, so it has no "
                         "single leader-to-follower transfer; use head_to_tail_transfer")
    if effective(ring_law) != effective(string.laws[vehicle]):
        raise RuntimeError(f"internal: vehicle {vehicle} has another law in the open string")


def head_to_tail_transfer(model: PlatoonModel | str, arrangement: Arrangement | str | int, h: float, a: float,
                          cells: int = 1, *, output: int = 0,
                          method: DelayMethod | str = DEFAULT_PADE) -> "control.TransferFunction":
    """Head-to-tail transfer function ``X_out(s) / X_in(s)`` of an open string of ``cells`` cells.

    Input: the deviation of the position (equally: speed, acceleration) of the vehicle the
    string's front vehicle follows; output: string vehicle ``output`` (default 0, the rearmost).
    Well defined for two-way coupling (module docstring).

    Parameters
    ----------
    model, arrangement, h, a, cells
        As for :class:`OpenString`.
    output : int
        String index of the output vehicle, rear (0) to front (``K n - 1``).
    method : DelayMethod or str
        ``"pade:K"``, ``"taylor"``, or ``"exact"`` without delays.

    Examples
    --------
    A unidirectional string is the product of its vehicles' transfers:

    >>> import numpy as np
    >>> G3 = head_to_tail_transfer("ovm", "1", 22.0, 0.6, cells=3)
    >>> G1 = leader_transfer("ovm", "1", 22.0, 0.6)
    >>> bool(np.isclose(G3(0.7j), G1(0.7j) ** 3, rtol=1e-12))
    True
    """
    return OpenString(model, arrangement, h, a, cells).transfer(output, method)


def head_to_tail_response(model: PlatoonModel | str, arrangement: Arrangement | str | int, h: float, a: float,
                          omega, cells: int = 1, *, output: int = 0,
                          method: DelayMethod | str = "exact") -> np.ndarray:
    """``G(i w)`` of :func:`head_to_tail_transfer` with any delay treatment (default exact).

    Examples
    --------
    >>> G = head_to_tail_response("twoway", 4, 22.0, 0.6, [0.0, 0.3], cells=2)
    >>> [round(float(g), 6) for g in abs(G)]
    [1.0, 0.618255]
    """
    return OpenString(model, arrangement, h, a, cells).response(omega, output, method)


# -- the peak-gain test ------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PeakGain:
    """Result of :func:`peak_gain`: ``sup_w |G(i w)|`` of a head-to-tail transfer.

    Attributes
    ----------
    peak : float
        ``sup_{w >= 0} |G(i w)|`` (at least ``|G(0)| = 1``).
    frequency : float
        Where it is attained, rad/s; ``0.0`` when the supremum is ``|G(0)|`` (the gain only
        decreases away from ``w = 0``).
    string_stable : bool
        ``peak <= 1`` (within ``rtol``), no low-frequency growth (``curvature <= 0``, or
        ``== 0`` and ``quartic <= 0``) and an asymptotically stable string.
    method : str
        Delay treatment of ``G`` (``"exact"``, ``"pade:K"``, ``"taylor"``).
    static_gain : float
        ``|G(0)|``.
    curvature, quartic : float
        ``c_2``, ``c_4`` of ``|G(i w)|^2 / |G(0)|^2 = 1 + c_2 w^2 + c_4 w^4 + ...``, s^2, s^4.
    growth_rate : float
        Largest real part of the string's characteristic roots (input held still), 1/s.
    internally_stable : bool
        ``growth_rate < 0``: otherwise the L2 gain is infinite whatever ``peak`` says.
    omega, gain : ndarray
        The sampled frequencies (rad/s, increasing) and ``|G(i w)|`` there (for plots).
    label : str
        Model, cell, ``K``, ``h`` and ``a``.
    cells, output, input_gaps : int
        The string (:class:`OpenString`).
    """

    peak: float
    frequency: float
    string_stable: bool
    method: str
    static_gain: float
    curvature: float
    quartic: float
    growth_rate: float
    internally_stable: bool
    omega: np.ndarray = field(repr=False)
    gain: np.ndarray = field(repr=False)
    label: str
    cells: int
    output: int
    input_gaps: int


def peak_gain(model: PlatoonModel | str, arrangement: Arrangement | str | int, h: float, a: float,
              cells: int = 1, *, output: int = 0, method: DelayMethod | str = "exact",
              points_per_decade: int = 100, rtol: float = 1e-9) -> PeakGain:
    """The peak-gain (head-to-tail, L2) string-stability test ``sup_w |G(i w)| <= 1``.

    ``G`` is :func:`head_to_tail_response`. The search (module docstring): the low-frequency
    expansion of ``|G|^2``, a logarithmic grid from ``1e-5`` to ``1e3`` times the laws' natural
    frequency seeded with the string's pole frequencies, then Brent's bounded method around
    each local maximum of the grid.

    Parameters
    ----------
    model, arrangement, h, a, cells, output
        As for :func:`head_to_tail_transfer`.
    method : DelayMethod or str
        Delay treatment, default exact.
    points_per_decade : int
        Grid density (``>= 1``).
    rtol : float
        Tolerance of ``peak <= 1`` and of ``curvature == 0`` (relative), ``>= 0``.

    Returns
    -------
    PeakGain

    Examples
    --------
    The OVM is string stable exactly when ``a >= 2 V'(h)`` (``2 V'(22) = 2.094``):

    >>> peak_gain("ovm", "1", 22.0, 2.2).string_stable
    True

    Below it the peak is ``V' / sqrt(a V' - a^2/4)`` at ``w^2 = a V' - a^2/2``:

    >>> r = peak_gain("ovm", "1", 22.0, 0.6)
    >>> r.string_stable, round(r.peak, 6), round(r.frequency, 6)
    (False, 1.427279, 0.669566)
    """
    if isinstance(points_per_decade, bool) or not isinstance(points_per_decade, (int, np.integer)) \
            or points_per_decade < 1:
        raise ValueError(f"points_per_decade must be an integer >= 1, got {points_per_decade!r}")
    if not (np.isfinite(rtol) and rtol >= 0):
        raise ValueError(f"rtol must be a finite number >= 0, got {rtol!r}")
    string = OpenString(model, arrangement, h, a, cells)
    out = check_index(output, string.size, "output vehicle")
    method = DelayMethod.parse(method)
    g0, c2, c4 = string.gain_expansion(out, method)
    poles = string.poles(method)
    growth = float(poles[0].real) if poles.size else -np.inf

    def gain(w):
        return np.abs(string.response(w, out, method))

    scale = string.frequency_scale()
    grid = np.logspace(np.log10(scale) - 5, np.log10(scale) + 3, 8 * points_per_decade + 1)
    seeds = [abs(float(p.imag)) for p in poles[:40]]
    if c2 > 0 and c4 < 0:
        seeds.append(math.sqrt(-c2 / (2 * c4)))  # where 1 + c2 w^2 + c4 w^4 peaks
    seeds = [w for w in seeds if grid[0] < w < grid[-1]]
    omega = np.unique(np.concatenate([grid, seeds]))
    g = gain(omega)
    best_w, best_g = 0.0, g0
    interior = np.flatnonzero((g[1:-1] >= g[:-2]) & (g[1:-1] >= g[2:])) + 1
    candidates = sorted(interior.tolist() + [0, len(g) - 1], key=lambda k: -g[k])[:8]
    extra_w, extra_g = [], []
    for k in candidates:
        # bracket of the grid maximum; below the grid, go two decades further down
        lo = np.log(omega[k - 1]) if k > 0 else np.log(omega[0]) - 2 * np.log(10)
        hi = np.log(omega[min(k + 1, len(omega) - 1)])
        res = minimize_scalar(lambda t: -float(gain(np.exp(t))), bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-10})
        if -res.fun > g[k]:
            w, val = float(np.exp(res.x)), -float(res.fun)
        else:
            w, val = float(omega[k]), float(g[k])
        extra_w.append(w)
        extra_g.append(val)
        if val > best_g:
            best_w, best_g = w, val
    if best_g <= g0 * (1 + 8 * np.finfo(float).eps):  # rounding above |G(0)| is not a peak
        best_w, best_g = 0.0, g0
    # c2 and c4 are compared with the laws' own time scale
    tol2, tol4 = rtol / scale**2, rtol / scale**4
    low_growth = c2 > tol2 or (abs(c2) <= tol2 and c4 > tol4)
    internally = growth < 0
    stable = bool(internally and best_g <= 1 + rtol and not low_growth)
    order = np.argsort(np.concatenate([omega, extra_w]))
    return PeakGain(
        peak=float(best_g), frequency=best_w, string_stable=stable, method=method.label,
        static_gain=g0, curvature=c2, quartic=c4, growth_rate=growth, internally_stable=internally,
        omega=np.concatenate([omega, extra_w])[order], gain=np.concatenate([g, extra_g])[order],
        label=string.label, cells=string.cells, output=out, input_gaps=string.input_gaps)


def plot_peak_gain(result: PeakGain, ax=None, title: str | None = None):
    """Bode magnitude ``20 log10 |G(i w)|`` of a :class:`PeakGain`, with the 0 dB line and the peak.

    Returns the matplotlib ``Axes``.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> ax = plot_peak_gain(peak_gain("ovm", "1", 22.0, 0.6))
    >>> ax.get_xscale(), ax.get_ylabel()
    ('log', '|G(iω)|, dB')
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    ax.semilogx(result.omega, 20 * np.log10(np.maximum(result.gain, 1e-300)), lw=1.5,
                label=f"head-to-tail, {result.method}")
    ax.axhline(0.0, color="0.4", lw=0.8, ls="--")
    if result.frequency > 0:
        ax.plot([result.frequency], [20 * np.log10(result.peak)], "o", color="C3",
                label=f"peak {result.peak:.4g} at {result.frequency:.3g} rad/s")
    ax.set_xlabel("ω, rad/s")
    ax.set_ylabel("|G(iω)|, dB")
    verdict = "string stable" if result.string_stable else "string unstable"
    ax.set_title(title if title is not None else f"{result.label}: {verdict}", fontsize=9)
    ax.legend(fontsize=8)
    return ax
