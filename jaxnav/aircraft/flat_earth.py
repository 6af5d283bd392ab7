"""Flat, non-rotating earth six-degree-of-freedom wrapper of the F-16 model.

For open-loop studies, trim and linearisation (Stevens & Lewis, *Aircraft
Control and Simulation*, 3rd ed. 2015, §3.5–3.7, which use the same flat-earth
equations). The navigation-grade, rotating, ellipsoidal earth of the thesis
(§2.3) is not modelled here: the local level frame L is the north-east-down
(NED) frame of a flat earth taken as inertial, gravity is the constant vector
(0, 0, g) in NED and altitude is h = −pos_ned_m[2].

State (:class:`FlatEarthState`):

* ``f16`` — the :class:`jaxnav.aircraft.F16State` (body velocity, body rates,
  actuator positions, engine power);
* ``euler_rad`` — (ψ, θ, φ) = (yaw, pitch, roll) of the body frame relative to
  NED [rad] (3-2-1 sequence, thesis (2.8));
* ``pos_ned_m`` — position (north, east, down) relative to an arbitrary origin
  on the ground [m].

Example:
    >>> import jax.numpy as jnp
    >>> from jaxnav.aircraft import F16Controls, default_params
    >>> from jaxnav.aircraft.flat_earth import (
    ...     flat_earth_derivative, flat_earth_state, vel_b_from_airspeed)
    >>> s = flat_earth_state(vel_b_from_airspeed(153.0, 0.0373, 0.0), alt_m=0.0,
    ...                      pitch_rad=0.0373, elevator_rad=-0.0132, power_pct=8.9)
    >>> c = F16Controls(*(jnp.asarray(v) for v in (0.137, -0.0132, 0.0, 0.0)))
    >>> d = flat_earth_derivative(s, c, default_params())
    >>> round(float(d.pos_ned_m[0]), 1)   # north speed = U cos θ + W sin θ
    153.0
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxnav.math import rotations as _rot
from jaxnav.aircraft.f16 import (
    STANDARD_GRAVITY_MPS2,
    F16Config,
    F16Controls,
    F16Params,
    F16State,
    f16_derivative,
    f16_outputs,
    F16Outputs,
)
from jaxnav.aircraft.f16 import _scalar, _vec  # shared argument checks

__all__ = [
    "FlatEarthState",
    "airspeed_alpha_beta",
    "vel_b_from_airspeed",
    "flat_earth_state",
    "flat_earth_gravity_b_mps2",
    "flat_earth_derivative",
    "flat_earth_outputs",
]


class FlatEarthState(NamedTuple):
    """State of the F-16 over a flat, non-rotating earth; also its derivative's type.

    Attributes:
        f16: :class:`jaxnav.aircraft.F16State` (vel_b_mps (3,), omega_b_radps
            (3,), elevator_rad, aileron_rad, rudder_rad, power_pct ()).
        euler_rad: (3,) Euler angles (ψ yaw, θ pitch, φ roll) of the body
            relative to NED [rad], 3-2-1 sequence (thesis (2.8)).
        pos_ned_m: (3,) position (north, east, down) [m]; altitude = −down.
    """

    f16: F16State
    euler_rad: jax.Array
    pos_ned_m: jax.Array




def airspeed_alpha_beta(vel_b_mps) -> tuple[jax.Array, jax.Array, jax.Array]:
    """True airspeed, angle of attack and sideslip from the body velocity.

    Stevens & Lewis (2.3-x) / thesis (3.2), no wind:

        V_T = |(U, V, W)|,   α = atan2(W, U),   β = asin(V / V_T) = atan2(V, √(U² + W²))

    (the atan2 form of β is used: it is exact to rounding and finite for
    V_T → 0).

    Args:
        vel_b_mps: (3,) body velocity (U, V, W) [m/s].

    Returns:
        (airspeed_mps, alpha_rad, beta_rad), each ().
    """
    v = _vec("airspeed_alpha_beta", "vel_b_mps", vel_b_mps, 3)
    U, V, W = v[0], v[1], v[2]
    uw = jnp.sqrt(U * U + W * W)
    return jnp.sqrt(U * U + V * V + W * W), jnp.arctan2(W, U), jnp.arctan2(V, uw)


def vel_b_from_airspeed(airspeed_mps, alpha_rad, beta_rad) -> jax.Array:
    """Body velocity from airspeed, angle of attack and sideslip.

    Inverse of :func:`airspeed_alpha_beta` (Stevens & Lewis (2.3-x)):

        (U, V, W) = V_T (cos α cos β, sin β, sin α cos β)

    Args:
        airspeed_mps: () true airspeed V_T [m/s].
        alpha_rad: () angle of attack α [rad].
        beta_rad: () sideslip β [rad].

    Returns:
        (3,) (U, V, W) [m/s].
    """
    func = "vel_b_from_airspeed"
    vt = _scalar(func, "airspeed_mps", airspeed_mps)
    a = _scalar(func, "alpha_rad", alpha_rad)
    b = _scalar(func, "beta_rad", beta_rad)
    cb = jnp.cos(b)
    return vt * jnp.stack([jnp.cos(a) * cb, jnp.sin(b), jnp.sin(a) * cb])


def flat_earth_state(
    vel_b_mps,
    alt_m,
    *,
    omega_b_radps=(0.0, 0.0, 0.0),
    yaw_rad=0.0,
    pitch_rad=0.0,
    roll_rad=0.0,
    north_m=0.0,
    east_m=0.0,
    elevator_rad=0.0,
    aileron_rad=0.0,
    rudder_rad=0.0,
    power_pct=0.0,
) -> FlatEarthState:
    """Build a :class:`FlatEarthState` from named quantities (all float64).

    Args:
        vel_b_mps: (3,) body velocity (U, V, W) [m/s].
        alt_m: () altitude h [m] (pos_ned_m[2] = −h).
        omega_b_radps: (3,) body rates (P, Q, R) [rad/s].
        yaw_rad, pitch_rad, roll_rad: () Euler angles ψ, θ, φ [rad].
        north_m, east_m: () horizontal position [m].
        elevator_rad, aileron_rad, rudder_rad: () surface positions [rad].
        power_pct: () engine power level POW [%].

    Returns:
        :class:`FlatEarthState`.
    """
    func = "flat_earth_state"
    f16 = F16State(
        vel_b_mps=_vec(func, "vel_b_mps", vel_b_mps, 3),
        omega_b_radps=_vec(func, "omega_b_radps", omega_b_radps, 3),
        elevator_rad=_scalar(func, "elevator_rad", elevator_rad),
        aileron_rad=_scalar(func, "aileron_rad", aileron_rad),
        rudder_rad=_scalar(func, "rudder_rad", rudder_rad),
        power_pct=_scalar(func, "power_pct", power_pct),
    )
    euler = jnp.stack(
        [_scalar(func, n, v) for n, v in (("yaw_rad", yaw_rad), ("pitch_rad", pitch_rad), ("roll_rad", roll_rad))]
    )
    pos = jnp.stack([_scalar(func, "north_m", north_m), _scalar(func, "east_m", east_m), -_scalar(func, "alt_m", alt_m)])
    return FlatEarthState(f16, euler, pos)


def _check(func: str, state) -> tuple[jax.Array, jax.Array]:
    if not isinstance(state, FlatEarthState):
        raise ValueError(f"{func}: state must be a FlatEarthState, got {type(state).__name__}")
    return _vec(func, "state.euler_rad", state.euler_rad, 3), _vec(func, "state.pos_ned_m", state.pos_ned_m, 3)


def flat_earth_gravity_b_mps2(euler_rad, g_mps2=STANDARD_GRAVITY_MPS2) -> jax.Array:
    """Flat-earth gravity resolved in body axes.

        g_b = C_blᵀ (0, 0, g) = g (−sin θ, sin φ cos θ, cos φ cos θ)

    (Stevens & Lewis (2.5-x); C_bl of thesis (2.8)).

    Args:
        euler_rad: (3,) (ψ, θ, φ) [rad].
        g_mps2: () gravity magnitude [m/s²] (default standard gravity).

    Returns:
        (3,) gravity in body axes [m/s²].
    """
    e = _vec("flat_earth_gravity_b_mps2", "euler_rad", euler_rad, 3)
    C_bl = _rot.euler_to_dcm(e[0], e[1], e[2])
    return jnp.asarray(g_mps2, dtype=jnp.float64) * C_bl[2, :]


def flat_earth_derivative(
    state: FlatEarthState,
    controls: F16Controls,
    params: F16Params,
    config: F16Config = F16Config(),
    g_mps2=STANDARD_GRAVITY_MPS2,
) -> FlatEarthState:
    """Time derivative of the F-16 over a flat, non-rotating earth.

    Stevens & Lewis 3rd ed. §2.5/§3.5 (flat-earth equations), thesis (2.28)
    for the rigid body and (6.19) for the Euler kinematics:

        F16 state:  :func:`jaxnav.aircraft.f16_derivative` with
                    g_b = C_blᵀ (0, 0, g) and altitude h = −d
        φ̇ = P + (Q sin φ + R cos φ) tan θ
        θ̇ = Q cos φ − R sin φ
        ψ̇ = (Q sin φ + R cos φ) / cos θ
        (ṅ, ė, ḋ) = C_bl (U, V, W)

    Args:
        state: :class:`FlatEarthState`.
        controls: :class:`jaxnav.aircraft.F16Controls`.
        params: :class:`jaxnav.aircraft.F16Params`.
        config: static :class:`jaxnav.aircraft.F16Config`.
        g_mps2: () gravity magnitude [m/s²] (default 9.80665; the book's
            model code uses 32.17 ft/s² = 9.805416 m/s²,
            :data:`jaxnav.aircraft.SOURCE_GRAVITY_MPS2`).

    Returns:
        :class:`FlatEarthState` of time derivatives (euler_rad holds
        (ψ̇, θ̇, φ̇) [rad/s], pos_ned_m the NED velocity [m/s]).

    Raises:
        ValueError: for a state of the wrong type or shape.
    """
    func = "flat_earth_derivative"
    euler, pos = _check(func, state)
    psi, theta, phi = euler[0], euler[1], euler[2]
    C_bl = _rot.euler_to_dcm(psi, theta, phi)
    gravity_b = jnp.asarray(g_mps2, dtype=jnp.float64) * C_bl[2, :]
    f16_dot = f16_derivative(state.f16, controls, gravity_b, -pos[2], params, config)
    rates = _rot.euler_rates(psi, theta, phi, jnp.asarray(state.f16.omega_b_radps, dtype=jnp.float64))
    euler_dot = jnp.stack([rates.yaw_rate_radps, rates.pitch_rate_radps, rates.roll_rate_radps])
    pos_dot = C_bl @ jnp.asarray(state.f16.vel_b_mps, dtype=jnp.float64)
    return FlatEarthState(f16_dot, euler_dot, pos_dot)


def flat_earth_outputs(
    state: FlatEarthState,
    controls: F16Controls,
    params: F16Params,
    config: F16Config = F16Config(),
    g_mps2=STANDARD_GRAVITY_MPS2,
) -> F16Outputs:
    """Aerodynamic output data (thesis §5.2.4) of a flat-earth state.

    :func:`jaxnav.aircraft.f16_outputs` with g_b = C_blᵀ (0, 0, g) and
    altitude h = −pos_ned_m[2].

    Args:
        state: :class:`FlatEarthState`.
        controls: :class:`jaxnav.aircraft.F16Controls`.
        params: :class:`jaxnav.aircraft.F16Params`.
        config: static :class:`jaxnav.aircraft.F16Config`.
        g_mps2: () gravity magnitude [m/s²].

    Returns:
        :class:`jaxnav.aircraft.F16Outputs`.
    """
    euler, pos = _check("flat_earth_outputs", state)
    gravity_b = flat_earth_gravity_b_mps2(euler, g_mps2)
    return f16_outputs(state.f16, controls, gravity_b, -pos[2], params, config)
