"""Thesis §6.1 numerical validation per solver: true INS against the quaternion supervisor over 5000 s.

The thesis validates its strapdown mechanisation numerically by running a
second, independent one beside it — the DCM-based true INS (thesis (2.6),
(2.7), (2.15), re-orthonormalised every step) and the quaternion-based
supervisor (thesis (2.29), (2.39)) driven by the same aircraft motion — and
plotting their differences over 5000 s of flight (thesis Figs. 6.1–6.4: for
the manoeuvring flight at most 0.016 m horizontally and 0.04 m in altitude).

Here both shipped flights are flown in closed loop by the F-16 under
guidance and autopilot:

* ``validation_level``: 5000 s straight and level, 200 m/s, 3000 m;
* ``validation_manoeuvring``: 5000 s of a triangle circuit with 120°
  coordinated turns every ~2 min and climbs/descents of 500–1500 m.

For every solver (RK4 — the default —, RK45, ABM4, ABMVar; the adaptive
ones at the scenario tolerances rtol 5e-3, atol 2e-6) the script prints one
JSON line per flight with the largest differences (horizontal, altitude,
velocity, attitude angle) over the flight, the final ones, the health flags
and the wall time. The thesis' bounds are checked in the summary line.

The default solver's numbers are also asserted by
``tests/test_numerical_validation.py``.

Run:  python benchmarks/numerical_validation.py [--solvers rk4,rk45,abm4,abmvar] [--time 5000]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time

THESIS_MANOEUVRING_HORIZONTAL_M = 0.016  # thesis Fig. 6.3
THESIS_MANOEUVRING_ALT_M = 0.04  # thesis Fig. 6.4
FLIGHTS = ("validation_level", "validation_manoeuvring")


def run_flight(name: str, solver_name: str, t_sim: float, decimate: int = 100) -> dict:
    import jax

    from jaxnav import scenario, sim
    from jaxnav.studies.setup import closed_loop_setup

    sc = scenario.load_example(name)
    sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, solver=solver_name))
    setup = closed_loop_setup(sc)  # the scenario's tolerances for the adaptive solvers
    t0 = time.perf_counter()
    res = jax.block_until_ready(sim.run(setup, max_time_s=t_sim, decimate=decimate))
    wall = time.perf_counter() - t0
    log, h = res.log, res.health
    return dict(
        kind="numerical_validation",
        flight=name,
        solver=solver_name,
        solver_object=repr(setup.config.solver),
        sim_time_s=t_sim,
        max_horizontal_m=float(log.sup_horizontal_m.max()),
        max_alt_m=float(log.sup_alt_m.max()),
        max_vel_mps=float(log.sup_vel_mps.max()),
        max_angle_rad=float(log.sup_angle_rad.max()),
        final_horizontal_m=float(log.sup_horizontal_m[-1]),
        final_alt_m=float(log.sup_alt_m[-1]),
        waypoints_passed=int(log.wp_index[-1]),
        crashed=bool(h.crashed),
        nonfinite=bool(h.nonfinite),
        envelope_exit=bool(h.envelope_exit),
        supervisor_warning=bool(h.supervisor.warning),
        max_roll_deg=float(abs(log.euler_rad[:, 2]).max() * 57.29577951308232),
        alt_range_m=[float(log.alt_m.min()), float(log.alt_m.max())],
        wall_s_incl_compile=wall,
        loadavg=list(os.getloadavg()),
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solvers", default="rk4,rk45,abm4,abmvar")
    ap.add_argument("--time", type=float, default=5000.0, help="simulated time per flight [s]")
    opts = ap.parse_args(argv)
    import jax

    import jaxnav  # noqa: F401

    print(json.dumps(dict(kind="machine", nproc=os.cpu_count(), jax=jax.__version__, python=platform.python_version(),
                          loadavg=list(os.getloadavg()))), flush=True)  # fmt: skip
    rows = []
    for solver in opts.solvers.split(","):
        for flight in FLIGHTS:
            row = run_flight(flight, solver, opts.time)
            rows.append(row)
            print(json.dumps(row), flush=True)
    man = [r for r in rows if r["flight"] == "validation_manoeuvring"]
    print(json.dumps(dict(
        kind="summary",
        thesis_manoeuvring_bounds_m=dict(horizontal=THESIS_MANOEUVRING_HORIZONTAL_M, alt=THESIS_MANOEUVRING_ALT_M),
        within_thesis_bounds={r["solver"]: r["max_horizontal_m"] <= THESIS_MANOEUVRING_HORIZONTAL_M
                              and r["max_alt_m"] <= THESIS_MANOEUVRING_ALT_M for r in man},
        all_healthy=all(not (r["crashed"] or r["nonfinite"] or r["envelope_exit"]) for r in rows),
    )), flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
