"""Integrators for jaxnav: one module per method behind one protocol.

* :class:`RK4` (:mod:`jaxnav.math.integrate.rk4`): classic fixed-step RK4.
* :class:`RK45` (:mod:`jaxnav.math.integrate.rk45`): Dormand–Prince 5(4), adaptive.
* :class:`ABM4` and :class:`ABMVar` (:mod:`jaxnav.math.integrate.abm`):
  Adams–Bashforth–Moulton predictor–corrector, fixed step order 4 and
  variable step / variable order.

See :mod:`jaxnav.math.integrate._base` for the protocol and :func:`solve`.
"""

from jaxnav.math.integrate._base import Solution, Solver, solve
from jaxnav.math.integrate.rk4 import RK4, RK4State, rk4_step
from jaxnav.math.integrate.rk45 import RK45, RK45State
from jaxnav.math.integrate.abm import ABM4, ABM4State, ABMVar, ABMVarState

__all__ = ["Solution", "Solver", "solve", "RK4", "RK4State", "rk4_step", "RK45", "RK45State", "ABM4", "ABM4State", "ABMVar", "ABMVarState"]
