"""F-16 six-degree-of-freedom model: the public model of Stevens & Lewis.

Source: B. L. Stevens, F. L. Lewis (and E. N. Johnson, 3rd ed.), *Aircraft
Control and Simulation*, Wiley, 2nd ed. 2003 / 3rd ed. 2015: §3.5 (model
code, subroutine F, check case Table 3.5-2), Appendix A (data: mass
properties A.1, actuators A.4, engine A.5/A.7, air data A.6, aerodynamics
A.8), itself a subset of the NASA TP-1538 wind-tunnel data (Nguyen et al.,
1979). The data ship with jaxnav as ``jaxnav/data/f16_stevens_lewis.json``
(read at import with :mod:`importlib.resources`). Thesis context: §2.2, §2.3
(rigid body with Jxz, thesis (2.28)), §3.1 (hydraulics and engine, Figs
3.1–3.2), §3.2, §5.2.4 (outputs).

The thesis' own F-16 data (from an earlier Saab simulator) are not public;
this model replaces them. The thesis quotes 105 kN as the maximum
afterburner thrust of its engine data (§3.1, Fig. 3.1); the public engine
model here gives 20 000 lbf = 89.0 kN at sea level, Mach 0, up to 28 886 lbf
= 128.5 kN at sea level, Mach 1, decreasing with altitude (App. A.7).

Structure (pure, single-trajectory kernels; jit/vmap/grad-safe):

* :func:`f16_forces_moments` — air data, aerodynamic build-up and thrust from
  the body velocity, rates, surface *positions* and power level (so the
  actuators can be bypassed, as in the book's 13-state model);
* :func:`rigid_body_derivative` — thesis (2.28) / Stevens & Lewis (2.4-x)
  with the inertia constants C1 … C9 and the engine angular momentum h_x;
* :func:`actuator_rates_radps` — first-order actuators with position and
  rate limits (thesis §3.1, App. A.4);
* :func:`jaxnav.aircraft.engine_power_rate_pctps` — power lag (App. A.7);
* :func:`f16_derivative` / :func:`f16_outputs` — the SI model with actuator
  and engine states (:class:`F16State`), gravity supplied by the caller in
  body axes;
* :func:`stevens_lewis_state_derivative` — the book's 13-state form (VT, α, β,
  φ, θ, ψ, P, Q, R, north, east, altitude, POW in ft, rad, %), computed by the
  same kernels with flat-earth gravity 32.17 ft/s²; reproduces Table 3.5-2.

Units: SI and radians everywhere in the API; the aerodynamic tables are
looked up in degrees internally, as the source does. Body axes: x nose, y
right wing, z down.

Example:
    >>> from jaxnav.aircraft import stevens_lewis_state_derivative
    >>> x = [500, 0.5, -0.2, -1, 1, -1, 0.7, -0.8, 0.9, 1000, 900, 10000, 90]
    >>> xdot = stevens_lewis_state_derivative(x, [0.9, 20, -15, -20], 0.4)
    >>> round(float(xdot[0]), 3)   # Table 3.5-2: VT-dot = -75.23724 ft/s^2
    -75.237
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxnav.math import rotations as _rot
from jaxnav.aircraft import _f16_data as _data
from jaxnav.aircraft._f16_aero import AirData, F16AeroCoefficients, aero_coefficients, air_data
from jaxnav.aircraft._f16_engine import (
    engine_command_pct,
    engine_power_rate_pctps,
    engine_rtau_per_s,
    engine_thrust_N,
)
from jaxnav.aircraft._f16_params import (
    ATMOSPHERE_OPTIONS,
    F16ActuatorParams,
    F16AeroTables,
    F16AirDataParams,
    F16Config,
    F16EngineParams,
    F16Params,
    default_params,
    inertia_coefficients,
)

__all__ = [
    "ATMOSPHERE_OPTIONS",
    "STANDARD_GRAVITY_MPS2",
    "SOURCE_GRAVITY_MPS2",
    "AirData",
    "F16ActuatorParams",
    "F16AeroCoefficients",
    "F16AeroTables",
    "F16AirDataParams",
    "F16Config",
    "F16Controls",
    "F16EngineParams",
    "F16ForcesMoments",
    "F16Outputs",
    "F16Params",
    "F16State",
    "actuator_rates_radps",
    "aero_coefficients",
    "air_data",
    "default_params",
    "engine_command_pct",
    "engine_power_rate_pctps",
    "engine_rtau_per_s",
    "engine_thrust_N",
    "f16_derivative",
    "f16_forces_moments",
    "f16_outputs",
    "inertia_coefficients",
    "rigid_body_derivative",
    "stevens_lewis_state_derivative",
]

#: Standard gravity g0 [m/s²] (CGPM 1901), the unit of the load factors.
STANDARD_GRAVITY_MPS2 = 9.80665
#: Flat-earth gravity of the book's model code, 32.17 ft/s² [m/s²].
SOURCE_GRAVITY_MPS2 = _data.G_SOURCE_MPS2

_DEG_TO_RAD = jnp.pi / 180.0
_FT = _data.FT_TO_M


class F16State(NamedTuple):
    """Continuous state of the F-16 (SI); also the type of its derivative.

    Attributes:
        vel_b_mps: (3,) body velocity relative to the earth (U, V, W) [m/s]
            (inertial: the rigid body and the INS use it); the aerodynamics
            see the air-relative v_b − w_b when a wind w_b is passed
            (:func:`f16_forces_moments`).
        omega_b_radps: (3,) body rates (P, Q, R) [rad/s] relative to the
            earth, taken as inertial (thesis §2.3.1, assumption 4).
        elevator_rad: () elevator position [rad], positive trailing edge down.
        aileron_rad: () aileron position [rad].
        rudder_rad: () rudder position [rad].
        power_pct: () engine power level POW [%] (0 idle, 50 military, 100 max).
    """

    vel_b_mps: jax.Array
    omega_b_radps: jax.Array
    elevator_rad: jax.Array
    aileron_rad: jax.Array
    rudder_rad: jax.Array
    power_pct: jax.Array


class F16Controls(NamedTuple):
    """Pilot/autopilot commands.

    Attributes:
        throttle: () throttle δt, 0 … 1 (0.77 = military power).
        elevator_cmd_rad: () commanded elevator [rad] (limited to ±25°).
        aileron_cmd_rad: () commanded aileron [rad] (limited to ±21.5°).
        rudder_cmd_rad: () commanded rudder [rad] (limited to ±30°).
    """

    throttle: jax.Array
    elevator_cmd_rad: jax.Array
    aileron_cmd_rad: jax.Array
    rudder_cmd_rad: jax.Array


class F16ForcesMoments(NamedTuple):
    """Forces and moments on the F-16 and the air data behind them.

    Attributes:
        aero_force_b_N: (3,) aerodynamic force q̄ S (CX, CY, CZ) in body axes [N].
        thrust_N: () engine thrust along body x [N].
        moment_b_Nm: (3,) aerodynamic moment (L, M, N) about the c.g. [N m]
            (the thrust line passes through the c.g.; the engine's angular
            momentum enters :func:`rigid_body_derivative`).
        alpha_rad: () angle of attack α = atan2(W, U) [rad].
        beta_rad: () sideslip β = asin(V / V_T) [rad].
        airspeed_mps: () true airspeed V_T = |(U, V, W)| [m/s].
        air: :class:`AirData` (density, speed of sound, Mach, q̄).
        coefficients: :class:`F16AeroCoefficients` (zero when aero is off).
    """

    aero_force_b_N: jax.Array
    thrust_N: jax.Array
    moment_b_Nm: jax.Array
    alpha_rad: jax.Array
    beta_rad: jax.Array
    airspeed_mps: jax.Array
    air: AirData
    coefficients: F16AeroCoefficients


class F16Outputs(NamedTuple):
    """Aerodynamic output data of the F-16 (thesis §5.2.4 "aerodynamical data").

    Load factors and specific force use the aerodynamic plus thrust force
    F = F_aero + F_thrust (gravity excluded), in body axes (x nose, y right
    wing, z down):

        specific_force_b_mps2 = F / m          (what an accelerometer at the c.g. measures)
        load_factor_b         = F / (m g0),    g0 = 9.80665 m/s²

    so in steady level flight load_factor_b ≈ (0, 0, −1): the "g" a pilot
    reads is −load_factor_b[2] (Stevens & Lewis' normal acceleration
    AN = −AZ/g is the same quantity, normalised by their g = 32.17 ft/s²).

    Attributes:
        alpha_rad: () angle of attack [rad].
        beta_rad: () sideslip [rad].
        airspeed_mps: () true airspeed [m/s].
        mach: () Mach number.
        qbar_Pa: () dynamic pressure [Pa].
        load_factor_b: (3,) load factors (n_x, n_y, n_z) [g0], sign as above.
        vel_b_mps: (3,) (U, V, W) [m/s].
        omega_b_radps: (3,) (P, Q, R) [rad/s].
        thrust_N: () thrust [N].
        elevator_rad, aileron_rad, rudder_rad: () surface positions [rad].
        power_pct: () engine power level [%].
        drag_N: () aerodynamic drag, −F_aero · x_w with x_w the unit airspeed
            vector (wind axes; positive opposing the motion) [N]; the
            "measured drag" of the thrust autopilot (thesis §4.3.1).
        lift_N: () aerodynamic lift, −F_aero · z_w, z_w = (−sin α, 0, cos α)
            (positive towards the canopy) [N].
        side_force_N: () aerodynamic side force, F_aero · y_w, y_w =
            (−cos α sin β, cos β, −sin α sin β) (positive to the right) [N].
        specific_force_b_mps2: (3,) (F_aero + F_thrust)/m in body axes [m/s²].
        aero_force_b_N: (3,) aerodynamic force in body axes [N].
        moment_b_Nm: (3,) aerodynamic moment about the c.g. [N m].
    """

    alpha_rad: jax.Array
    beta_rad: jax.Array
    airspeed_mps: jax.Array
    mach: jax.Array
    qbar_Pa: jax.Array
    load_factor_b: jax.Array
    vel_b_mps: jax.Array
    omega_b_radps: jax.Array
    thrust_N: jax.Array
    elevator_rad: jax.Array
    aileron_rad: jax.Array
    rudder_rad: jax.Array
    power_pct: jax.Array
    drag_N: jax.Array
    lift_N: jax.Array
    side_force_N: jax.Array
    specific_force_b_mps2: jax.Array
    aero_force_b_N: jax.Array
    moment_b_Nm: jax.Array


# ---------------------------------------------------------------------------
# Static checks
# ---------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def _book_params() -> F16Params:
    # Built once: the arrays are immutable, so sharing them is safe.
    return default_params(inertia="book")


def _vec(func: str, name: str, value, n: int) -> jax.Array:
    arr = jnp.asarray(value, dtype=jnp.float64)
    if arr.shape != (n,):
        raise ValueError(
            f"{func}: {name} must have shape ({n},) (one trajectory; use jax.vmap for "
            f"batches), got shape {arr.shape}"
        )
    return arr


def _scalar(func: str, name: str, value) -> jax.Array:
    arr = jnp.asarray(value, dtype=jnp.float64)
    if arr.shape != ():
        raise ValueError(
            f"{func}: {name} must be a scalar (one trajectory; use jax.vmap for "
            f"batches), got shape {arr.shape}"
        )
    return arr


def _check_config(func: str, config) -> F16Config:
    if not isinstance(config, F16Config):
        raise ValueError(f"{func}: config must be an F16Config, got {type(config).__name__}")
    return config


# ---------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------


def actuator_rates_radps(position_rad, command_rad, params) -> jax.Array:
    """First-order hydraulic actuators with position and rate limits.

    Thesis §3.1 (Fig. 3.2: first-order hydraulics), Stevens & Lewis App. A.4
    (time constant 0.0495 s = 1/20.2 s, limits ±25°/±21.5°/±30°, rate limits
    60/80/120 deg/s for elevator/aileron/rudder):

        δ̇ = clip( (clip(δ_cmd, −δ_max, δ_max) − δ) / τ,  −δ̇_max, δ̇_max )

    A position that starts inside the limits stays inside them.

    Args:
        position_rad: (3,) surface positions (elevator, aileron, rudder) [rad].
        command_rad: (3,) commanded positions, same order [rad].
        params: :class:`F16Params` (its ``actuators`` field).

    Returns:
        (3,) surface rates [rad/s].
    """
    position_rad = _vec("actuator_rates_radps", "position_rad", position_rad, 3)
    command_rad = _vec("actuator_rates_radps", "command_rad", command_rad, 3)
    a = params.actuators
    cmd = jnp.clip(command_rad, -a.limit_rad, a.limit_rad)
    return jnp.clip((cmd - position_rad) / a.tau_s, -a.rate_limit_radps, a.rate_limit_radps)


def rigid_body_derivative(
    vel_b_mps, omega_b_radps, force_b_N, moment_b_Nm, gravity_b_mps2, params
) -> tuple[jax.Array, jax.Array]:
    """Rigid-body equations in body axes with Jxz and engine momentum (thesis (2.28)).

    Force equations (thesis (2.22)/(2.28), Stevens & Lewis (2.4-x)), with
    gravity supplied in body axes:

        U̇ = R V − Q W + F_x/m + g_x
        V̇ = P W − R U + F_y/m + g_y
        Ẇ = Q U − P V + F_z/m + g_z

    Moment equations J ω̇ = M − ω × (J ω + h), h = (h_x, 0, 0) the engine's
    angular momentum, solved with the inertia constants C1 … C9
    (:func:`inertia_coefficients`; as in the book's subroutine F):

        Ṗ = (C1 R + C2 P + C4 h_x) Q + C3 L + C4 N
        Q̇ = (C5 P − C7 h_x) R − C6 (P² − R²) + C7 M
        Ṙ = (C8 P − C2 R + C9 h_x) Q + C4 L + C9 N

    Args:
        vel_b_mps: (3,) (U, V, W) [m/s].
        omega_b_radps: (3,) (P, Q, R) [rad/s].
        force_b_N: (3,) applied force without gravity (aerodynamic + thrust) [N].
        moment_b_Nm: (3,) applied moment (L, M, N) about the c.g. [N m].
        gravity_b_mps2: (3,) gravity (the plumb-bob gravity of the caller's
            earth model) resolved in body axes [m/s²].
        params: :class:`F16Params` (mass, inertia, engine momentum).

    Returns:
        (vel_dot_b_mps2 (3,), omega_dot_b_radps2 (3,)).
    """
    func = "rigid_body_derivative"
    vel_b_mps = _vec(func, "vel_b_mps", vel_b_mps, 3)
    omega_b_radps = _vec(func, "omega_b_radps", omega_b_radps, 3)
    force_b_N = _vec(func, "force_b_N", force_b_N, 3)
    moment_b_Nm = _vec(func, "moment_b_Nm", moment_b_Nm, 3)
    gravity_b_mps2 = _vec(func, "gravity_b_mps2", gravity_b_mps2, 3)
    U, V, W = vel_b_mps[0], vel_b_mps[1], vel_b_mps[2]
    P, Q, R = omega_b_radps[0], omega_b_radps[1], omega_b_radps[2]
    accel = force_b_N / params.mass_kg + gravity_b_mps2
    vel_dot = jnp.stack(
        [R * V - Q * W + accel[0], P * W - R * U + accel[1], Q * U - P * V + accel[2]]
    )
    if params.inertia_C is None:
        C = inertia_coefficients(params.Jxx_kgm2, params.Jyy_kgm2, params.Jzz_kgm2, params.Jxz_kgm2)
    else:
        C = params.inertia_C
    c1, c2, c3, c4, c5, c6, c7, c8, c9 = (C[k] for k in range(9))
    L, M, N = moment_b_Nm[0], moment_b_Nm[1], moment_b_Nm[2]
    hx = params.engine_momentum_kgm2ps
    omega_dot = jnp.stack(
        [
            (c2 * P + c1 * R + c4 * hx) * Q + c3 * L + c4 * N,
            (c5 * P - c7 * hx) * R + c6 * (R * R - P * P) + c7 * M,
            (c8 * P - c2 * R + c9 * hx) * Q + c4 * L + c9 * N,
        ]
    )
    return vel_dot, omega_dot


def _wind_angles(vel_b_mps):
    U, V, W = vel_b_mps[0], vel_b_mps[1], vel_b_mps[2]
    uw = jnp.sqrt(U * U + W * W)
    vt = jnp.sqrt(U * U + V * V + W * W)
    return jnp.arctan2(W, U), jnp.arctan2(V, uw), vt


def _air_relative(func: str, vel, omega, wind_b_mps, gust_rates_b_radps):
    """(v_b − w_b, ω_b − ω_g): the air-relative velocity and the aerodynamic rates (unchanged when not given)."""
    if wind_b_mps is not None:
        vel = vel - _vec(func, "wind_b_mps", wind_b_mps, 3)
    if gust_rates_b_radps is not None:
        omega = omega - _vec(func, "gust_rates_b_radps", gust_rates_b_radps, 3)
    return vel, omega


def f16_forces_moments(
    vel_b_mps,
    omega_b_radps,
    elevator_rad,
    aileron_rad,
    rudder_rad,
    power_pct,
    alt_m,
    params,
    config: F16Config = F16Config(),
    wind_b_mps=None,
    gust_rates_b_radps=None,
) -> F16ForcesMoments:
    """Aerodynamic and thrust forces and moments from surface *positions*.

    In a moving air mass the aerodynamics see the air-relative velocity and
    rates (Stevens & Lewis, ch. 3, atmospheric disturbances: the forces
    depend on the velocity relative to the air mass; MIL-F-8785C §3.7 /
    MIL-HDBK-1797 for the turbulence rates, the rotary gusts acting as
    body rates of the opposite sign):

        v_air = v_b − w_b,   w_b = C_lb w_NED (+ gust velocity in body axes)
        ω_aero = ω_b − (p_g, q_g, r_g)

    with v_b, ω_b the earth-relative (inertial) body velocity and rates of
    the rigid body. Everything below uses (U, V, W) = v_air and
    (P, Q, R) = ω_aero; without a wind (``None``, the default) they are v_b
    and ω_b exactly (a zero wind gives the same bits).

    α = atan2(W, U), β = asin(V/V_T) (thesis (3.2)); air data per
    ``config.atmosphere`` (:func:`jaxnav.aircraft.air_data`); coefficients by
    the source's build-up (:func:`jaxnav.aircraft.aero_coefficients`); then
    (Stevens & Lewis §3.5, subroutine F; thesis (2.17)):

        F_aero = q̄ S (CX, CY, CZ),   M = q̄ S (b Cl, c̄ Cm, b Cn),
        T = THRUST(POW, h, M)  along body x.

    Taking surface positions (not commands) lets the caller bypass the
    actuators, as the book's 13-state model does.

    Args:
        vel_b_mps: (3,) earth-relative body velocity (U, V, W) [m/s], V_T of the
            air-relative velocity > 0.
        omega_b_radps: (3,) (P, Q, R) [rad/s].
        elevator_rad, aileron_rad, rudder_rad: () surface positions [rad].
        power_pct: () engine power level POW [%].
        alt_m: () altitude [m] (for air data and thrust).
        params: :class:`F16Params`.
        config: static :class:`F16Config` (atmosphere, aero/thrust switches).
        wind_b_mps: optional (3,) velocity of the air mass at the aircraft in
            body axes [m/s] (steady wind C_lb w_NED plus gust velocities).
        gust_rates_b_radps: optional (3,) turbulence angular rates
            (p_g, q_g, r_g) [rad/s], subtracted from (P, Q, R) in the
            aerodynamic (damping) terms.

    Returns:
        :class:`F16ForcesMoments` (α, β, V_T, Mach, q̄ of the air-relative velocity).
    """
    func = "f16_forces_moments"
    config = _check_config(func, config)
    vel = _vec(func, "vel_b_mps", vel_b_mps, 3)
    omega = _vec(func, "omega_b_radps", omega_b_radps, 3)
    vel, omega = _air_relative(func, vel, omega, wind_b_mps, gust_rates_b_radps)
    alpha, beta, vt = _wind_angles(vel)
    air = air_data(vt, alt_m, params, config.atmosphere)
    zero = jnp.zeros((), dtype=jnp.float64)
    if config.aero:
        coef = aero_coefficients(alpha, beta, vt, omega, elevator_rad, aileron_rad, rudder_rad, params)
        qs = air.qbar_Pa * params.wing_area_m2
        force = qs * jnp.stack([coef.CX, coef.CY, coef.CZ])
        moment = qs * jnp.stack(
            [params.span_m * coef.Cl, params.chord_m * coef.Cm, params.span_m * coef.Cn]
        )
    else:
        coef = F16AeroCoefficients(zero, zero, zero, zero, zero, zero)
        force = jnp.zeros(3, dtype=jnp.float64)
        moment = jnp.zeros(3, dtype=jnp.float64)
    thrust = engine_thrust_N(power_pct, alt_m, air.mach, params) if config.thrust else zero
    return F16ForcesMoments(force, thrust, moment, alpha, beta, vt, air, coef)


def _check_state(func: str, state, controls, gravity_b_mps2, alt_m):
    if not isinstance(state, F16State):
        raise ValueError(f"{func}: state must be an F16State, got {type(state).__name__}")
    if not isinstance(controls, F16Controls):
        raise ValueError(f"{func}: controls must be an F16Controls, got {type(controls).__name__}")
    _vec(func, "state.vel_b_mps", state.vel_b_mps, 3)
    _vec(func, "state.omega_b_radps", state.omega_b_radps, 3)
    for name in ("elevator_rad", "aileron_rad", "rudder_rad", "power_pct"):
        _scalar(func, f"state.{name}", getattr(state, name))
    for name in F16Controls._fields:
        _scalar(func, f"controls.{name}", getattr(controls, name))
    return _vec(func, "gravity_b_mps2", gravity_b_mps2, 3), _scalar(func, "alt_m", alt_m)


def _forces_from_state(state, alt_m, params, config, wind_b_mps=None, gust_rates_b_radps=None):
    return f16_forces_moments(
        state.vel_b_mps,
        state.omega_b_radps,
        state.elevator_rad,
        state.aileron_rad,
        state.rudder_rad,
        state.power_pct,
        alt_m,
        params,
        config,
        wind_b_mps,
        gust_rates_b_radps,
    )


def f16_derivative(
    state: F16State,
    controls: F16Controls,
    gravity_b_mps2,
    alt_m,
    params: F16Params,
    config: F16Config = F16Config(),
    wind_b_mps=None,
    gust_rates_b_radps=None,
) -> F16State:
    """Time derivative of the F-16 state (SI model with actuators and engine).

    Combines :func:`f16_forces_moments` (surface positions from the state),
    :func:`rigid_body_derivative` (thesis (2.28)) with
    F = F_aero + (T, 0, 0), :func:`actuator_rates_radps` (thesis §3.1) and
    :func:`jaxnav.aircraft.engine_power_rate_pctps` (Stevens & Lewis App. A.7).
    Position and attitude are not part of this state: the caller integrates
    them (navigation truth) and supplies gravity in body axes and altitude.

    Args:
        state: :class:`F16State`.
        controls: :class:`F16Controls`.
        gravity_b_mps2: (3,) gravity resolved in body axes [m/s²] (e.g.
            plumb-bob gravity rotated by C_lb; flat earth: g (−sin θ,
            sin φ cos θ, cos φ cos θ)).
        alt_m: () altitude [m].
        params: :class:`F16Params`.
        config: static :class:`F16Config`.
        wind_b_mps: optional (3,) air-mass velocity at the aircraft in body axes
            [m/s]: the aerodynamics see v_b − w_b (:func:`f16_forces_moments`;
            Stevens & Lewis ch. 3), the rigid body keeps the earth-relative v_b.
        gust_rates_b_radps: optional (3,) turbulence rates (p_g, q_g, r_g)
            [rad/s], subtracted from the body rates in the aerodynamic terms
            (MIL-F-8785C §3.7).

    Returns:
        :class:`F16State` whose fields are the time derivatives (m/s², rad/s²,
        rad/s, %/s).

    Raises:
        ValueError: for inputs of the wrong type or shape, or a bad config.
    """
    func = "f16_derivative"
    config = _check_config(func, config)
    gravity, alt = _check_state(func, state, controls, gravity_b_mps2, alt_m)
    fm = _forces_from_state(state, alt, params, config, wind_b_mps, gust_rates_b_radps)
    force = fm.aero_force_b_N + jnp.stack([fm.thrust_N, 0.0 * fm.thrust_N, 0.0 * fm.thrust_N])
    vel_dot, omega_dot = rigid_body_derivative(
        state.vel_b_mps, state.omega_b_radps, force, fm.moment_b_Nm, gravity, params
    )
    surf = jnp.stack([state.elevator_rad, state.aileron_rad, state.rudder_rad])
    cmd = jnp.stack([controls.elevator_cmd_rad, controls.aileron_cmd_rad, controls.rudder_cmd_rad])
    surf_dot = actuator_rates_radps(surf, cmd, params)
    pow_dot = engine_power_rate_pctps(state.power_pct, controls.throttle, params)
    return F16State(vel_dot, omega_dot, surf_dot[0], surf_dot[1], surf_dot[2], pow_dot)


def f16_outputs(
    state: F16State,
    controls: F16Controls,
    gravity_b_mps2,
    alt_m,
    params: F16Params,
    config: F16Config = F16Config(),
    wind_b_mps=None,
    gust_rates_b_radps=None,
) -> F16Outputs:
    """Aerodynamic output data (thesis §5.2.4) at one state.

    Wind-axis forces from the body-axis aerodynamic force F_a (Stevens &
    Lewis §2.3, wind axes: x_w along the airspeed vector):

        D = −F_a · (cos α cos β, sin β, sin α cos β)
        Y = F_a · (−cos α sin β, cos β, −sin α sin β)
        L = −F_a · (−sin α, 0, cos α)

    specific force f_b = (F_a + (T, 0, 0))/m, load factor n_b = f_b / g0
    (see :class:`F16Outputs` for the sign convention).

    Args:
        state: :class:`F16State`.
        controls: :class:`F16Controls` (checked; the outputs depend on the state only).
        gravity_b_mps2: (3,) gravity in body axes [m/s²] (checked; not used:
            gravity is not part of the measured specific force).
        alt_m: () altitude [m].
        params: :class:`F16Params`.
        config: static :class:`F16Config`.
        wind_b_mps: optional (3,) air-mass velocity at the aircraft in body axes
            [m/s]: the aerodynamics see v_b − w_b (:func:`f16_forces_moments`;
            Stevens & Lewis ch. 3), the rigid body keeps the earth-relative v_b.
        gust_rates_b_radps: optional (3,) turbulence rates (p_g, q_g, r_g)
            [rad/s], subtracted from the body rates in the aerodynamic terms
            (MIL-F-8785C §3.7).

    Returns:
        :class:`F16Outputs` (α, β, airspeed, Mach, q̄ and the wind-axis forces
        air-relative; ``vel_b_mps`` and ``omega_b_radps`` the earth-relative state).
    """
    func = "f16_outputs"
    config = _check_config(func, config)
    _, alt = _check_state(func, state, controls, gravity_b_mps2, alt_m)
    fm = _forces_from_state(state, alt, params, config, wind_b_mps, gust_rates_b_radps)
    fa = fm.aero_force_b_N
    ca, sa = jnp.cos(fm.alpha_rad), jnp.sin(fm.alpha_rad)
    cb, sb = jnp.cos(fm.beta_rad), jnp.sin(fm.beta_rad)
    drag = -(fa[0] * ca * cb + fa[1] * sb + fa[2] * sa * cb)
    side = -fa[0] * ca * sb + fa[1] * cb - fa[2] * sa * sb
    lift = fa[0] * sa - fa[2] * ca
    force = fa + jnp.stack([fm.thrust_N, 0.0 * fm.thrust_N, 0.0 * fm.thrust_N])
    specific = force / params.mass_kg
    return F16Outputs(
        alpha_rad=fm.alpha_rad,
        beta_rad=fm.beta_rad,
        airspeed_mps=fm.airspeed_mps,
        mach=fm.air.mach,
        qbar_Pa=fm.air.qbar_Pa,
        load_factor_b=specific / STANDARD_GRAVITY_MPS2,
        vel_b_mps=jnp.asarray(state.vel_b_mps, dtype=jnp.float64),
        omega_b_radps=jnp.asarray(state.omega_b_radps, dtype=jnp.float64),
        thrust_N=fm.thrust_N,
        elevator_rad=jnp.asarray(state.elevator_rad, dtype=jnp.float64),
        aileron_rad=jnp.asarray(state.aileron_rad, dtype=jnp.float64),
        rudder_rad=jnp.asarray(state.rudder_rad, dtype=jnp.float64),
        power_pct=jnp.asarray(state.power_pct, dtype=jnp.float64),
        drag_N=drag,
        lift_N=lift,
        side_force_N=side,
        specific_force_b_mps2=specific,
        aero_force_b_N=fa,
        moment_b_Nm=fm.moment_b_Nm,
    )


def stevens_lewis_state_derivative(x, u, xcg, params: F16Params | None = None, config=None) -> jax.Array:
    """The book's 13-state F-16 model (Stevens & Lewis §3.5, subroutine F).

    State x = (V_T [ft/s], α, β, φ, θ, ψ [rad], P, Q, R [rad/s], north, east,
    altitude [ft], POW [%]); controls u = (throttle 0…1, elevator, aileron,
    rudder [deg]); surfaces act directly (no actuator states). Computed with
    the SI kernels: (V_T, α, β) → (U, V, W) = V_T (cos α cos β, sin β,
    sin α cos β); flat-earth gravity g = 32.17 ft/s² resolved in body axes,
    g (−sin θ, sin φ cos θ, cos φ cos θ); :func:`f16_forces_moments` and
    :func:`rigid_body_derivative`; then back (Stevens & Lewis (2.5-x)):

        V̇_T = (U U̇ + V V̇ + W Ẇ)/V_T
        α̇ = (U Ẇ − W U̇)/(U² + W²)
        β̇ = (V_T V̇ − V V̇_T) cos β /(U² + W²)
        (φ̇, θ̇, ψ̇) from the Euler kinematics (thesis (6.19))
        (ṅ, ė, −ḣ) = C_bl (U, V, W)         (flat earth, NED)
        POẆ = PDOT(POW, TGEAR(throttle))

    With the default parameters (book inertia constants, ADC air data) this
    reproduces the check case of Table 3.5-2 (2nd ed. §3.5; 3rd ed. p. 185)
    to its printed 7 digits.

    Args:
        x: (13,) state as above.
        u: (4,) controls as above.
        xcg: () c.g. position, fraction of c̄ (the check case uses 0.4).
        params: optional :class:`F16Params` (default
            ``default_params(inertia="book")``); its ``xcg`` is replaced by ``xcg``.
        config: optional static :class:`F16Config` (default ADC air data,
            aero and thrust on).

    Returns:
        (13,) time derivative of x, same units per second.

    Raises:
        ValueError: for x not of shape (13,), u not of shape (4,), or a bad config.
    """
    func = "stevens_lewis_state_derivative"
    x = _vec(func, "x", x, 13)
    u = _vec(func, "u", u, 4)
    config = _check_config(func, F16Config() if config is None else config)
    if params is None:
        params = _book_params()
    params = params._replace(xcg=_scalar(func, "xcg", xcg))

    vt = x[0] * _FT
    alpha, beta, phi, theta, psi = x[1], x[2], x[3], x[4], x[5]
    omega = x[6:9]
    alt = x[11] * _FT
    power = x[12]
    ca, sa, cb, sb = jnp.cos(alpha), jnp.sin(alpha), jnp.cos(beta), jnp.sin(beta)
    vel = vt * jnp.stack([ca * cb, sb, sa * cb])
    C_bl = _rot.euler_to_dcm(psi, theta, phi)
    gravity = SOURCE_GRAVITY_MPS2 * C_bl[2, :]  # = C_lb @ (0, 0, g)

    surf = u[1:] * _DEG_TO_RAD
    fm = f16_forces_moments(vel, omega, surf[0], surf[1], surf[2], power, alt, params, config)
    force = fm.aero_force_b_N + jnp.stack([fm.thrust_N, 0.0 * fm.thrust_N, 0.0 * fm.thrust_N])
    vel_dot, omega_dot = rigid_body_derivative(vel, omega, force, fm.moment_b_Nm, gravity, params)

    U, V, W = vel[0], vel[1], vel[2]
    Ud, Vd, Wd = vel_dot[0], vel_dot[1], vel_dot[2]
    vt_dot = (U * Ud + V * Vd + W * Wd) / vt
    uw2 = U * U + W * W
    alpha_dot = (U * Wd - W * Ud) / uw2
    beta_dot = (vt * Vd - V * vt_dot) * cb / uw2
    rates = _rot.euler_rates(psi, theta, phi, omega)
    vel_ned = C_bl @ vel
    pow_dot = engine_power_rate_pctps(power, u[0], params)
    return jnp.stack(
        [
            vt_dot / _FT,
            alpha_dot,
            beta_dot,
            rates.roll_rate_radps,
            rates.pitch_rate_radps,
            rates.yaw_rate_radps,
            omega_dot[0],
            omega_dot[1],
            omega_dot[2],
            vel_ned[0] / _FT,
            vel_ned[1] / _FT,
            -vel_ned[2] / _FT,
            pow_dot,
        ]
    )
