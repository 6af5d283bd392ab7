"""The F-16 over a flat earth under the autopilot: a closed-loop flight for autopilot studies.

A scanned hybrid loop of :mod:`jaxnav.aircraft.flat_earth` and
:func:`jaxnav.control.autopilot_step` (thesis §4.3–4.4), with the commands
given per major step: the test bench of the autopilots (step responses,
gradients through the loop) without the navigation system of
:mod:`jaxnav.sim`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxnav.aircraft.f16 import STANDARD_GRAVITY_MPS2, F16Config, F16Controls, F16Params
from jaxnav.aircraft.flat_earth import FlatEarthState, flat_earth_derivative
from jaxnav.control import (
    AutopilotCommand,
    AutopilotMeasurements,
    AutopilotParams,
    AutopilotState,
    autopilot_step,
    measurements_from_flat_earth,
)
from jaxnav.math.integrate.rk4 import rk4_step

__all__ = ["FlatEarthTrajectory", "simulate_flat_earth"]

_F = jnp.float64


class FlatEarthTrajectory(NamedTuple):
    """Logged closed-loop flight, one row per major step (after the step).

    Attributes:
        state: :class:`jaxnav.aircraft.flat_earth.FlatEarthState`, leading axis N.
        controls: :class:`jaxnav.aircraft.F16Controls` applied over each step, (N,).
        measurements: :class:`AutopilotMeasurements` used at each step, (N, ...).
        ap_state: :class:`AutopilotState` after each step, (N,).
    """

    state: FlatEarthState
    controls: F16Controls
    measurements: AutopilotMeasurements
    ap_state: AutopilotState


def simulate_flat_earth(
    state0: FlatEarthState,
    ap_state0: AutopilotState,
    commands: AutopilotCommand,
    ap_params: AutopilotParams,
    aircraft: F16Params,
    *,
    config: F16Config = F16Config(),
    g_mps2=STANDARD_GRAVITY_MPS2,
    substeps: int = 1,
) -> FlatEarthTrajectory:
    """Fly the F-16 over a flat earth under the autopilot (hybrid closed loop).

    ``lax.scan`` over N major steps of T = ``ap_params.dt_s``: at step k the
    autopilot reads the true measurements (:func:`measurements_from_flat_earth`)
    and ``commands[k]``, then RK4 (``substeps`` steps) integrates
    :func:`jaxnav.aircraft.flat_earth.flat_earth_derivative` over T with the
    controls held (zero-order hold, as the thesis' Simulink model).
    Pure: jit, vmap and grad it from outside.

    Args:
        state0: initial :class:`jaxnav.aircraft.flat_earth.FlatEarthState`.
        ap_state0: initial :class:`AutopilotState`.
        commands: :class:`AutopilotCommand` whose leaves have a leading axis N
            (one command per major step).
        ap_params: :class:`AutopilotParams`.
        aircraft: :class:`jaxnav.aircraft.F16Params`.
        config: static :class:`jaxnav.aircraft.F16Config`.
        g_mps2: () gravity [m/s²].
        substeps: static number of RK4 steps per major step (≥ 1).

    Returns:
        :class:`FlatEarthTrajectory` with N rows.

    Raises:
        ValueError: for a bad ``substeps`` or commands without a time axis.
    """
    if not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"simulate_flat_earth: substeps must be an integer >= 1, got {substeps!r}")
    if not isinstance(commands, AutopilotCommand) or jnp.ndim(commands.mode) != 1:
        raise ValueError("simulate_flat_earth: commands must be an AutopilotCommand with a leading time axis")
    T = ap_params.dt_s

    def field(t, y, u):
        return flat_earth_derivative(y, u, aircraft, config, g_mps2)

    def body(carry, cmd):
        x, s = carry
        prev = F16Controls(*(jnp.zeros((), _F) for _ in range(4)))
        meas = measurements_from_flat_earth(x, prev, aircraft, config, g_mps2)
        s, u = autopilot_step(s, cmd, meas, ap_params)
        h = T / substeps
        y = x
        for _ in range(substeps):
            y = rk4_step(field, 0.0, y, u, h)
        return (y, s), FlatEarthTrajectory(y, u, meas, s)

    # checkpointed body: reverse-mode memory does not grow with the flight's length
    _, traj = jax.lax.scan(jax.checkpoint(body), (state0, ap_state0), commands)
    return traj
