"""The mathematical floor of jaxnav: everything the models are built from.

Modules (import them directly):

* :mod:`jaxnav.math.earth` — WGS-84 constants, radii, gravity, earth and
  transport rate, geodetic ↔ ECEF.
* :mod:`jaxnav.math.rotations` — Euler angles, DCMs, quaternions and their kinematics.
* :mod:`jaxnav.math.atmosphere` — the 1976 US Standard Atmosphere.
* :mod:`jaxnav.math.interp` — 1-D / 2-D table lookup.
* :mod:`jaxnav.math.integrate` — RK4, RK45, ABM4, ABMVar and the ``solve`` driver.
* :mod:`jaxnav.math.terrain` — gridded elevation with bilinear lookup.

Nothing here imports a jaxnav module outside :mod:`jaxnav.math`
(``docs/architecture.md``, "Floors").
"""
