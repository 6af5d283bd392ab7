"""Aircraft models for jaxnav.

:mod:`jaxnav.aircraft.f16` — the public F-16 six-degree-of-freedom model of
Stevens & Lewis, *Aircraft Control and Simulation* (2nd ed. 2003 / 3rd ed.
2015, §3.5 and Appendix A; data from NASA TP-1538): aerodynamic tables,
engine with afterburner power lag, first-order actuators with limits, and the
rigid-body equations with Jxz and engine angular momentum (thesis (2.28)).
Everything public there is re-exported here.

:mod:`jaxnav.aircraft.flat_earth` — the F-16 on a flat, non-rotating earth
(Euler angles and NED position added to the aircraft state) for open-loop
studies, trim (:mod:`jaxnav.aircraft.trim`) and linearisation (:mod:`jaxnav.aircraft.linearize`);
the navigation-grade earth is in :mod:`jaxnav.nav`.
"""

from jaxnav.aircraft.f16 import *  # noqa: F401,F403
from jaxnav.aircraft.f16 import __all__ as _f16_all

__all__ = list(_f16_all)
