"""Studies: the drivers that turn a scenario into results.

Modules (import them directly):

* :mod:`jaxnav.studies.setup` — a scenario turned into the closed loop's SI kernel inputs once
  (:func:`~jaxnav.studies.setup.closed_loop_setup`) and flown (:func:`~jaxnav.studies.setup.run_scenario`).
* :mod:`jaxnav.studies.montecarlo` — closed-loop Monte Carlo studies of a
  scenario (thesis App. B §4.2, batchsim): chunked, resumable, over all devices.
* :mod:`jaxnav.studies.ins_draws` — Monte Carlo draws of a free INS along a
  given trajectory (open loop).
* :mod:`jaxnav.studies.fusion` — the INS/DGPS fusion study of a scenario: the truth flown once.
* :mod:`jaxnav.studies.flat_earth` — the F-16 over a flat earth under the autopilot (autopilot test bench).
* :mod:`jaxnav.studies.tuning` — Kalman noise tuning with optax and error budgets.

A study may import every floor below it (``docs/architecture.md``, "Floors").
"""
