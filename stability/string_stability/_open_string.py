"""The open string: a linearized string of cells behind a prescribed input vehicle, and its
frequency responses.

:class:`OpenString` builds the string's couplings once; :func:`leader_response` and
:func:`head_to_tail_response` are ``G(i w)`` with any delay treatment. What the input and
output are, and how the transfer functions are built: :mod:`stability.string_stability`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from ..arrangement import Arrangement, Platoon
from ..delays import DelayMethod
from ..linear import Couplings, DelaySystem, LinearRing
from ..platoon import PlatoonModel, VehicleLaw
from ..roots import matrix_polynomial_roots
from ..spectral import spectral_eigenvalues
from ._validators import as_arrangement, as_model, check_count, check_index, check_point

if TYPE_CHECKING:  # python-control is imported lazily: importing it costs about a second
    import control

__all__ = ["DEFAULT_PADE", "OpenString", "leader_response", "head_to_tail_response"]

#: Delay treatment of the functions that return rational transfer functions or state spaces.
DEFAULT_PADE = "pade:4"


# -- small polynomial helpers (coefficients highest power first, as in python-control) ---------
def _product(polys: Iterable[np.ndarray]) -> np.ndarray:
    out: np.ndarray = np.ones(1)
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
    What the input and output are: :mod:`stability.string_stability`.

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
    def matrix(self, s: ArrayLike, method: DelayMethod | str = "exact") -> np.ndarray:
        """The string's rows of the engine's mode matrix, columns ``(string..., input)``.

        Shape ``s.shape + (K n, K n + 1)``: ``P_SS X_S + p_in X_in = 0``.
        """
        N = self.size
        P = self._ring.mode_matrix(np.asarray(s, dtype=complex), 0.0, self.h, self.a, method,
                                  partials=self._partials)
        cols = list(range(1, N + 1)) + [self._input_col]
        return P[..., 1:N + 1, :][..., cols]

    def response(self, omega: ArrayLike, output: int = 0, method: DelayMethod | str = "exact") -> np.ndarray:
        """``G(i w)``: input vehicle to string vehicle ``output``, batched over ``omega`` (rad/s)."""
        out = check_index(output, self.size, "output vehicle")
        P = self.matrix(1j * np.asarray(omega, dtype=float), method)
        X = np.linalg.solve(P[..., :-1], -P[..., -1:])
        return X[..., out, 0]

    def vehicle_response(self, vehicle: int, omega: ArrayLike, method: DelayMethod | str = "exact") -> np.ndarray:
        """String vehicle ``vehicle``'s own transfer from the vehicle it follows, at ``i w``.

        Raises ValueError for a two-way leader (it reads two vehicles).
        """
        i = self._one_way(vehicle)
        P = self.matrix(1j * np.asarray(omega, dtype=float), method)
        G: np.ndarray = -P[..., i, self._fwd[i]] / P[..., i, i]
        return G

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

        def rat(tau: float) -> tuple[np.ndarray, np.ndarray]:
            return method.polynomials(float(tau))  # ones for tau = 0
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
                 method: DelayMethod | str = DEFAULT_PADE) -> control.TransferFunction:
        """The head-to-tail ``G(s)`` as a python-control transfer function (inputs ``x_in``)."""
        import control

        num, den = self.transfer_polynomials(output, method)
        return control.tf(num, den, inputs=["x_in"], outputs=[f"x_{int(output)}"])

    def vehicle_transfer(self, vehicle: int,
                         method: DelayMethod | str = DEFAULT_PADE) -> control.TransferFunction:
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

    def delay_system(self, members: Iterable[int] | None = None) -> DelaySystem:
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
        rows = [] if spectral else self.row_polynomials(method)
        n_nodes = 0 if nodes is None else nodes
        if spectral and nodes is None:
            tau = float(np.max(self._lag)) + self.reaction_delay
            n_nodes = int(np.clip(20 + 3 * tau * (1 + float(np.max(np.abs(self._coef)))), 20, 36))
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
                found[key] = (spectral_eigenvalues(system, n_nodes) if spectral
                              else matrix_polynomial_roots(C))
            out.append(found[key])
        ev = np.concatenate(out)
        return ev[np.argsort(-ev.real, kind="stable")]

    @staticmethod
    def _polynomial_matrix(rows: list[dict[int, np.ndarray]], group: Sequence[int]) -> np.ndarray:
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


# -- frequency responses of the public API ----------------------------------------------------
def leader_response(model: PlatoonModel | str, arrangement: Arrangement | str | int, h: float, a: float,
                    omega: ArrayLike, vehicle: int = 0, *, method: DelayMethod | str = "exact") -> np.ndarray:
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

    def effective(law: VehicleLaw) -> list[tuple[int, float]]:
        return sorted((t.offset, float(t.delay.subs(vals))) for t in law.terms
                      if float(t.weight.subs(vals)) != 0)

    if any(off < 0 for off, _ in effective(ring_law)):
        raise ValueError(f"vehicle {vehicle} is a two-way leader: it follows two vehicles, so it has no "
                         "single leader-to-follower transfer; use head_to_tail_transfer")
    if effective(ring_law) != effective(string.laws[vehicle]):
        raise RuntimeError(f"internal: vehicle {vehicle} has another law in the open string")


def head_to_tail_response(model: PlatoonModel | str, arrangement: Arrangement | str | int, h: float, a: float,
                          omega: ArrayLike, cells: int = 1, *, output: int = 0,
                          method: DelayMethod | str = "exact") -> np.ndarray:
    """``G(i w)`` of :func:`head_to_tail_transfer` with any delay treatment (default exact).

    Examples
    --------
    >>> G = head_to_tail_response("twoway", 4, 22.0, 0.6, [0.0, 0.3], cells=2)
    >>> [round(float(g), 6) for g in abs(G)]
    [1.0, 0.618255]
    """
    return OpenString(model, arrangement, h, a, cells).response(omega, output, method)
