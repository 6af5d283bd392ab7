"""INS/DGPS fusion studies of a scenario (thesis App. B §6.4, Example_4).

:func:`setup_from_scenario` flies a scenario's truth once in closed loop and
hands on what the 22-state filter of :mod:`jaxnav.estimation.ins_gps` needs:
the truth as a :class:`jaxnav.nav.trajectory.Trajectory` with its held IMU
samples, the truth-side :class:`~jaxnav.estimation.ins_gps.FusionSpec` and the
matching filter noise. The draws along it are
:func:`jaxnav.estimation.ins_gps.simulate_fusion_draws`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxnav import sim
from jaxnav.studies.setup import closed_loop_setup
from jaxnav.estimation.ins_gps import FilterNoise, FusionSpec, true_noise
from jaxnav.nav import gps
from jaxnav.nav.trajectory import Trajectory
from jaxnav._config import f64 as _f64

__all__ = ["FusionSetup", "gps_epochs", "setup_from_scenario"]

_F = jnp.float64


class FusionSetup(NamedTuple):
    """Everything a fusion study needs, from a scenario (:func:`setup_from_scenario`).

    Attributes:
        trajectory: truth :class:`~jaxnav.nav.trajectory.Trajectory` (``nav``,
            ``f_b_mps2``, ``omega_ib_b_radps``, ``t_s``; other fields None).
        spec: :class:`FusionSpec` (truth side).
        noise: :class:`FilterNoise` matching ``spec`` (:func:`true_noise`).
        samples_per_epoch: IMU samples per filter epoch (1 / (rate · T)).
    """

    trajectory: Trajectory
    spec: FusionSpec
    noise: FilterNoise
    samples_per_epoch: int


def gps_epochs(scenario) -> int:
    """Major steps per GPS epoch of a scenario's DGPS receiver: m = 1 / (``gps.rate_hz`` · T).

    Args:
        scenario: a :class:`jaxnav.scenario.Scenario` with a ``[gps]`` section of mode ``"dgps"``.

    Returns:
        m ≥ 1 (the filter's epoch is m major steps).

    Raises:
        ValueError: without a DGPS receiver (the 22-state filter has no
            Selective Availability states), or with a rate that does not divide the major-step rate.
    """
    g = getattr(scenario, "gps", None)
    if g is None or g.mode != "dgps":
        raise ValueError(
            f"setup_from_scenario: the scenario needs a [gps] section with mode = 'dgps' for the 22-state "
            f"INS/DGPS filter (Selective Availability is not among its states); got {None if g is None else g.mode!r}"
        )
    T = float(scenario.simulation.major_step_s)
    m = round(1.0 / (g.rate_hz * T))
    if m < 1 or abs(m * T * g.rate_hz - 1.0) > 1e-9:
        raise ValueError(
            f"setup_from_scenario: gps.rate_hz = {g.rate_hz} Hz must divide the major step rate {1.0 / T:g} Hz"
        )
    return m


def setup_from_scenario(scenario, *, max_time_s: float | None = None) -> FusionSetup:
    """The INS/DGPS fusion study of a scenario (thesis App. B §6.4, Example_4).

    The scenario's truth is flown once in closed loop
    (:func:`jaxnav.sim.fly_truth`, every major step kept): sensor errors do
    not act on the true INS that the autopilot flies on, so the truth is the
    same for every draw. Its true navigation states and the error-free held
    IMU samples that reproduce them (:func:`jaxnav.sim.ideal_held_sample`,
    recorded by the flight itself) form the trajectory, and the draws of
    :func:`simulate_fusion_draws` run the external INS with the scenario's
    IMU errors (:meth:`jaxnav.scenario.Scenario.imu_spec`), initial INS
    errors, barometer and DGPS along it. DGPS σ: :data:`jaxnav.nav.gps.DGPS_SIGMA_NED_M`.

    Args:
        scenario: a :class:`jaxnav.scenario.Scenario` with a ``[gps]`` section
            of mode ``"dgps"``.
        max_time_s: flight length [s] (default the scenario's
            ``simulation.max_time_s``); a whole number of GPS intervals.

    Returns:
        :class:`FusionSetup`.

    Raises:
        ValueError: without a DGPS receiver, with a GPS interval that is not a
            whole number of major steps, or if the flight crashes or leaves the map.
    """
    m = gps_epochs(scenario)
    setup = closed_loop_setup(scenario)
    T = float(setup.config.dt_s)
    t_end = float(scenario.simulation.max_time_s if max_time_s is None else max_time_s)
    n_epochs = int(math.floor(t_end / (m * T) + 1e-9))
    if n_epochs < 2:
        raise ValueError(f"setup_from_scenario: max_time_s = {t_end} s gives fewer than 2 GPS epochs")
    truth = sim.fly_truth_jit(setup.config, setup.params, setup.init, n_log=n_epochs * m, decimate=1)
    h = truth.health
    if bool(h.crashed) or not bool(np.all(np.asarray(truth.log.active))):
        raise ValueError(
            f"setup_from_scenario: the truth flight of '{scenario.name}' stopped before {n_epochs * m * T:g} s "
            f"(crashed={bool(h.crashed)}, route finished={bool(h.finished)}, non-finite={bool(h.nonfinite)}); "
            f"shorten max_time_s or lengthen the route"
        )
    # the true navigation state at every major step (row 0: t = 0) and the held ideal IMU samples between them
    navs, f_b, w_ib = truth.nav, truth.steps.f_b_mps2, truth.steps.w_ib_radps
    t = jnp.arange(navs.alt_m.shape[0], dtype=_F) * T
    traj = Trajectory(t, navs, None, None, None, None, None, f_b, w_ib, None, None)
    spec = FusionSpec(scenario.ins_draw_spec(), scenario.baro_spec(), _f64(gps.DGPS_SIGMA_NED_M))
    for name in ("accel_bias_mps2", "gyro_bias_radps", "accel_scale_factor", "gyro_scale_factor"):
        if np.any(np.asarray(getattr(spec.ins.imu, name).mean) != 0.0):
            raise ValueError(f"setup_from_scenario: sensors.imu {name} mean must be zero (the filter starts at x̂ = 0)")
    return FusionSetup(traj, spec, true_noise(spec), m)
