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

Modules
-------
The names below are importable from here (and from :mod:`stability`); the code is split by
concern: ``_validators`` (the input checks, shared with :mod:`stability.state_space`),
``_open_string`` (:class:`OpenString` and the frequency responses), ``_transfer`` (rational
transfer functions and the peak-gain search). The Bode plot of a :class:`PeakGain` is
:func:`stability.plot.plot_peak_gain`.
"""

from __future__ import annotations

from ..plot import plot_peak_gain  # its home is stability.plot; importable here as before
from . import _open_string
from ._open_string import OpenString, head_to_tail_response, leader_response
from ._transfer import PeakGain, head_to_tail_transfer, leader_transfer, peak_gain
from ._validators import as_arrangement, as_model, check_count, check_index, check_point

#: Delay treatment of the functions that return rational transfer functions or state spaces.
DEFAULT_PADE = _open_string.DEFAULT_PADE  # assigned here so that the API reference documents it

__all__ = ["DEFAULT_PADE", "OpenString", "leader_transfer", "leader_response",
           "head_to_tail_transfer", "head_to_tail_response", "PeakGain", "peak_gain"]

# The public objects live here for users, the API reference, pickles and reprs: the modules
# they are defined in are an implementation detail. (pytest therefore collects their doctests
# from this package; the doctests of their methods would not be collected anywhere.)
for _obj in (OpenString, PeakGain, leader_transfer, leader_response, head_to_tail_transfer,
             head_to_tail_response, peak_gain):
    _obj.__module__ = __name__
del _obj
