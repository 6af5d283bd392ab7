"""Error-free (ideal) IMU outputs: the inverse of the strapdown mechanisation.

Thesis (3.7)–(3.9): the aircraft's equations of motion treat the earth as
inertial and give body rates (P, Q, R) relative to the local frame L; the
true sensor outputs must add what the rotating earth and the curved path
contribute. The principle used here: the ideal outputs are exactly those
that make the strapdown mechanisation (:func:`jaxnav.nav.strapdown.strapdown_derivative`,
thesis (2.6)/(2.15)) reproduce the given kinematics,

    ω_ib^B = ω_lb^B + C_lb (ω_ie + ω_el)
    f_b    = C_lb (v̇_L + (2 ω_ie + ω_el) × v_L − g_pb)

with C_lb = C_blᵀ. Substituting them into thesis (2.6) returns v̇_L and into
thesis (2.15) returns Ċ_bl = C_bl [ω_lb×], the attitude rate of the given
motion.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxnav.math import earth
from jaxnav.nav.strapdown import NavState, _check_nav, _check_shape

__all__ = ["ideal_imu_outputs", "ideal_imu_from_body_motion", "body_motion_to_ned"]


def ideal_imu_outputs(nav: NavState, accel_ned_mps2, omega_lb_b_radps) -> tuple[jax.Array, jax.Array]:
    """Error-free specific force and gyro rate for a given motion, thesis (3.7)–(3.9).

        ω_ib^B = ω_lb^B + C_lb (ω_ie + ω_el)
        f_b    = C_lb (v̇_L + (2 ω_ie + ω_el) × v_L − g_pb)

    ω_ie earth rate, ω_el transport rate (thesis (3.8)), g_pb plumb-bob
    gravity, all in L at the position of ``nav`` and from
    :mod:`jaxnav.math.earth` exactly as the mechanisation uses them, so
    ``strapdown_derivative(nav, *ideal_imu_outputs(nav, a, w))`` has
    velocity derivative ``a`` and attitude derivative ``C_bl [w×]``.

    Args:
        nav: true :class:`~jaxnav.nav.strapdown.NavState` (position, v_L, C_bl).
        accel_ned_mps2: (3,) v̇_L, the time derivative of the NED velocity
            components [m/s²].
        omega_lb_b_radps: (3,) body rate relative to L, body axes (P, Q, R) [rad/s].

    Returns:
        (f_b (3,) [m/s²], ω_ib^B (3,) [rad/s]).
    """
    nav = _check_nav("ideal_imu_outputs", nav)
    a = _check_shape("ideal_imu_outputs", "accel_ned_mps2", accel_ned_mps2, (3,))
    w_lb = _check_shape("ideal_imu_outputs", "omega_lb_b_radps", omega_lb_b_radps, (3,))
    lat, h, v, C = nav.lat_rad, nav.alt_m, nav.vel_ned_mps, nav.C_bl
    w_ie = earth.earth_rate_ned_radps(lat)
    w_el = earth.transport_rate_ned_radps(lat, h, v)
    g = earth.gravity_ned_mps2(lat, h)
    f_b = C.T @ (a + jnp.cross(2.0 * w_ie + w_el, v) - g)
    w_ib = w_lb + C.T @ (w_ie + w_el)
    return f_b, w_ib


def body_motion_to_ned(C_bl, vel_b_mps, vel_b_dot_mps2, omega_lb_b_radps) -> tuple[jax.Array, jax.Array]:
    """NED velocity and its derivative from body-axis motion, thesis (2.29).

        v_L = C_bl v_B,   v̇_L = Ċ_bl v_B + C_bl v̇_B = C_bl (v̇_B + ω_lb × v_B)

    using Ċ_bl = C_bl [ω_lb×] for the body rate relative to L.

    Args:
        C_bl: (3, 3) body → NED DCM.
        vel_b_mps: (3,) velocity relative to the earth in body axes (U, V, W) [m/s].
        vel_b_dot_mps2: (3,) d/dt of the body-axis components (U̇, V̇, Ẇ) [m/s²].
        omega_lb_b_radps: (3,) (P, Q, R) relative to L [rad/s].

    Returns:
        (v_L (3,) [m/s], v̇_L (3,) [m/s²]).
    """
    C = _check_shape("body_motion_to_ned", "C_bl", C_bl, (3, 3))
    v_b = _check_shape("body_motion_to_ned", "vel_b_mps", vel_b_mps, (3,))
    vd_b = _check_shape("body_motion_to_ned", "vel_b_dot_mps2", vel_b_dot_mps2, (3,))
    w = _check_shape("body_motion_to_ned", "omega_lb_b_radps", omega_lb_b_radps, (3,))
    return C @ v_b, C @ (vd_b + jnp.cross(w, v_b))


def ideal_imu_from_body_motion(nav: NavState, vel_b_mps, vel_b_dot_mps2, omega_lb_b_radps) -> tuple[jax.Array, jax.Array]:
    """Error-free IMU outputs from the aircraft model's body-axis motion, thesis (3.9).

    The aircraft equations (thesis (2.28)) give (U, V, W), their derivatives
    and (P, Q, R), with the earth treated as inertial and the rates taken
    relative to L. Then (:func:`body_motion_to_ned`)

        v_L = C_bl v_B,   v̇_L = C_bl (v̇_B + ω_lb × v_B)

    and the outputs are :func:`ideal_imu_outputs` of (v̇_L, ω_lb) evaluated
    with the velocity v_L. ``nav.vel_ned_mps`` is not used (it is replaced
    by C_bl v_B); ``nav`` supplies the position and C_bl.

    Args:
        nav: true :class:`~jaxnav.nav.strapdown.NavState` (position and C_bl).
        vel_b_mps: (3,) (U, V, W) [m/s].
        vel_b_dot_mps2: (3,) (U̇, V̇, Ẇ) [m/s²].
        omega_lb_b_radps: (3,) (P, Q, R) [rad/s].

    Returns:
        (f_b (3,) [m/s²], ω_ib^B (3,) [rad/s]).
    """
    nav = _check_nav("ideal_imu_from_body_motion", nav)
    v_l, a_l = body_motion_to_ned(nav.C_bl, vel_b_mps, vel_b_dot_mps2, omega_lb_b_radps)
    return ideal_imu_outputs(nav._replace(vel_ned_mps=v_l), a_l, omega_lb_b_radps)
