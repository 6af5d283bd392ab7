"""The supervisor: an alternative navigation solution and its divergence check.

Thesis §2.4: besides the true INS (the strapdown mechanisation driven by
error-free sensor outputs), the simulator integrates a second navigation
solution straight from the aircraft model's own quantities — the body-axis
velocity (U, V, W) and the body rates (P, Q, R) relative to L — with

* attitude, thesis (2.39):   q̇ = ½ q ⊗ (0, P, Q, R)
* velocity, thesis (2.29):   v_L = C_bl(q) (U, V, W)
* position, thesis (2.30) = (2.7):  l̇ = v_N/(R_N + h), L̇ = v_E/((R_E + h) cos l), ḣ = −v_D

The quaternion is renormalised after every integration step. Thesis §6.1:
the two solutions use different equations and different inputs, so when
they start to differ it signals numerical error (or inconsistent sensor
outputs); :func:`compare` measures the differences and
:func:`update_warning` keeps their running maxima and raises a warning flag
when one passes its threshold.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxnav.math import earth, rotations
from jaxnav.math.integrate import RK4
from jaxnav.nav.strapdown import NavState, _check_nav, _check_seq, _check_shape, _check_static_int, _f64, _scan_steps

__all__ = [
    "SupervisorState",
    "SupervisorDiffs",
    "SupervisorThresholds",
    "SupervisorFlags",
    "supervisor_from_nav",
    "supervisor_derivative",
    "supervisor_velocity_ned",
    "renormalize_supervisor",
    "supervisor_step",
    "run_supervisor",
    "compare",
    "init_flags",
    "update_warning",
]


class SupervisorState(NamedTuple):
    """State of the quaternion navigation solution (also used for its derivative).

    Attributes:
        lat_rad: () geodetic latitude [rad].
        lon_rad: () longitude [rad].
        alt_m: () height above the ellipsoid [m].
        q: (4,) scalar-first unit quaternion, body → NED (same rotation as C_bl).
    """

    lat_rad: jax.Array
    lon_rad: jax.Array
    alt_m: jax.Array
    q: jax.Array


class SupervisorDiffs(NamedTuple):
    """Absolute differences between the true INS and the supervisor (thesis §6.1).

    Attributes:
        alt_m: () |h_INS − h_sup| [m].
        horizontal_m: () horizontal position difference [m] (north/east metres).
        vel_mps: () |v_INS − v_sup| in NED [m/s].
        angle_rad: () rotation angle between the two attitudes [rad].
    """

    alt_m: jax.Array
    horizontal_m: jax.Array
    vel_mps: jax.Array
    angle_rad: jax.Array


class SupervisorThresholds(NamedTuple):
    """Warning thresholds of the supervisor check.

    The defaults are far above the numerical agreement of a healthy run
    (micrometres to centimetres over 5000 s, thesis Figs 6.1–6.4) and far
    below what a wrong sensor model produces.

    Attributes:
        alt_m: altitude difference [m]; default 1 m.
        horizontal_m: horizontal difference [m]; default 1 m.
        vel_mps: velocity difference [m/s]; default 0.01 m/s.
        angle_rad: attitude difference [rad]; default 1e-4 rad.
    """

    alt_m: float = 1.0
    horizontal_m: float = 1.0
    vel_mps: float = 0.01
    angle_rad: float = 1e-4


class SupervisorFlags(NamedTuple):
    """Running maxima of the differences and the divergence warning.

    Attributes:
        max_alt_m, max_horizontal_m, max_vel_mps, max_angle_rad: () running
            maxima of the :class:`SupervisorDiffs` fields (NaN once a
            difference was NaN).
        warning: () bool, True once any difference exceeded its threshold
            or was not finite; it stays True.
    """

    max_alt_m: jax.Array
    max_horizontal_m: jax.Array
    max_vel_mps: jax.Array
    max_angle_rad: jax.Array
    warning: jax.Array


def _check_sup(func, sup):
    if not isinstance(sup, SupervisorState):
        raise ValueError(f"{func}: sup must be a SupervisorState, got {type(sup).__name__}")
    return SupervisorState(
        _check_shape(func, "sup.lat_rad", sup.lat_rad, ()),
        _check_shape(func, "sup.lon_rad", sup.lon_rad, ()),
        _check_shape(func, "sup.alt_m", sup.alt_m, ()),
        _check_shape(func, "sup.q", sup.q, (4,)),
    )


def supervisor_from_nav(nav: NavState) -> SupervisorState:
    """Supervisor state with the position and attitude of a :class:`NavState`.

    q from C_bl by :func:`jaxnav.math.rotations.dcm_to_quat` (q0 ≥ 0).

    Args:
        nav: :class:`~jaxnav.nav.strapdown.NavState`.

    Returns:
        :class:`SupervisorState`.
    """
    nav = _check_nav("supervisor_from_nav", nav)
    return SupervisorState(nav.lat_rad, nav.lon_rad, nav.alt_m, rotations.dcm_to_quat(nav.C_bl))


def supervisor_velocity_ned(sup: SupervisorState, vel_b_mps) -> jax.Array:
    """NED velocity of the supervisor, thesis (2.29): v_L = C_bl(q) v_B.

    Args:
        sup: :class:`SupervisorState`.
        vel_b_mps: (3,) velocity relative to the earth in body axes (U, V, W) [m/s].

    Returns:
        (3,) v_L [m/s].
    """
    sup = _check_sup("supervisor_velocity_ned", sup)
    v_b = _check_shape("supervisor_velocity_ned", "vel_b_mps", vel_b_mps, (3,))
    return rotations.quat_rotate(sup.q, v_b)


def supervisor_derivative(sup: SupervisorState, vel_b_mps, omega_lb_b_radps) -> SupervisorState:
    """Time derivative of the supervisor state, thesis (2.29), (2.30), (2.39).

        q̇ = ½ q ⊗ (0, ω_lb^B)                    (2.39)
        v_L = C_bl(q) v_B                          (2.29)
        l̇ = v_N/(R_N + h),  L̇ = v_E/((R_E + h) cos l),  ḣ = −v_D   (2.30)

    No earth rate or transport rate enters: ω_lb is the body rate relative
    to L, as the aircraft model gives it.

    Args:
        sup: :class:`SupervisorState`.
        vel_b_mps: (3,) (U, V, W) [m/s].
        omega_lb_b_radps: (3,) (P, Q, R) relative to L [rad/s].

    Returns:
        :class:`SupervisorState` of derivatives (l̇ [rad/s], L̇ [rad/s], ḣ [m/s], q̇ [1/s]).
    """
    sup = _check_sup("supervisor_derivative", sup)
    w = _check_shape("supervisor_derivative", "omega_lb_b_radps", omega_lb_b_radps, (3,))
    v_l = supervisor_velocity_ned(sup, vel_b_mps)
    rates = earth.position_rates(sup.lat_rad, sup.alt_m, v_l)
    return SupervisorState(rates.lat_radps, rates.lon_radps, rates.alt_mps, rotations.quat_derivative(sup.q, w))


def renormalize_supervisor(sup: SupervisorState) -> SupervisorState:
    """Restore |q| = 1 after an integration step (:func:`jaxnav.math.rotations.quat_normalize`).

    Args:
        sup: :class:`SupervisorState`.

    Returns:
        the state with a unit quaternion.
    """
    return sup._replace(q=rotations.quat_normalize(sup.q))


def _sup_field(t, y, args):
    del t
    return supervisor_derivative(y, args[0], args[1])


def supervisor_step(solver, sup: SupervisorState, vel_b_mps, omega_lb_b_radps, t0, t1, solver_state):
    """Advance the supervisor over [t0, t1] with held inputs, then renormalise q.

    Args:
        solver: a :mod:`jaxnav.math.integrate` solver.
        sup: :class:`SupervisorState` at t0.
        vel_b_mps: (3,) (U, V, W) held over the step [m/s].
        omega_lb_b_radps: (3,) (P, Q, R) held over the step [rad/s].
        t0, t1: step start and end [s].
        solver_state: solver state.

    Returns:
        (SupervisorState at t1, solver state).
    """
    args = (_f64(vel_b_mps), _f64(omega_lb_b_radps))
    solver_state = solver.reset(_sup_field, t0, sup, args, solver_state)
    sup1, solver_state = solver.step(_sup_field, t0, t1, sup, args, solver_state)
    return renormalize_supervisor(sup1), solver_state


def run_supervisor(sup0: SupervisorState, vel_b_seq, omega_lb_b_seq, dt, solver=None, *, decimate: int = 1, checkpoint: bool = False):
    """Integrate the supervisor over held input samples (sample k held over [k·dt, (k+1)·dt]).

    Args:
        sup0: :class:`SupervisorState` at t = 0.
        vel_b_seq: (N, 3) body-axis velocity samples [m/s].
        omega_lb_b_seq: (N, 3) body-rate samples relative to L [rad/s].
        dt: step [s].
        solver: default ``RK4()``.
        decimate: static int ≥ 1, log every ``decimate``-th state (N a multiple of it).
        checkpoint: static bool, ``jax.checkpoint`` each step.

    Returns:
        :class:`SupervisorState` series of length N // decimate + 1 (entry 0 is ``sup0``).
    """
    solver = RK4() if solver is None else solver
    sup0 = _check_sup("run_supervisor", sup0)
    v_seq = _check_seq("run_supervisor", "vel_b_seq", vel_b_seq)
    n = v_seq.shape[0]
    w_seq = _check_seq("run_supervisor", "omega_lb_b_seq", omega_lb_b_seq, n)
    decimate = _check_static_int("run_supervisor", "decimate", decimate, 1)
    dt = _f64(dt)
    state0 = solver.init(_sup_field, jnp.zeros((), jnp.float64), sup0, (v_seq[0], w_seq[0]))

    def step(carry, k, inp):
        sup, st = carry
        t0 = k.astype(jnp.float64) * dt
        return supervisor_step(solver, sup, inp[0], inp[1], t0, t0 + dt, st)

    sups, _ = _scan_steps(step, (sup0, state0), (v_seq, w_seq), n, decimate, checkpoint)
    return sups


def compare(nav_true: NavState, sup: SupervisorState, vel_b_mps) -> SupervisorDiffs:
    """Differences between the true INS and the supervisor, thesis §6.1.

        alt        = |h_INS − h_sup|
        horizontal = √(δn² + δe²),  δn = δl (R_N + h),  δe = δL (R_E + h) cos l
        vel        = |v_INS − C_bl(q) v_B|
        angle      = rotation angle of C_bl,INS C_bl(q)ᵀ = 2 atan2(|q⃗_d|, |q_d0|)

    Args:
        nav_true: the true INS :class:`~jaxnav.nav.strapdown.NavState`.
        sup: :class:`SupervisorState` at the same time.
        vel_b_mps: (3,) the body-axis velocity (U, V, W) at that time [m/s].

    Returns:
        :class:`SupervisorDiffs`.
    """
    nav = _check_nav("compare", nav_true)
    sup = _check_sup("compare", sup)
    off = earth.delta_north_east_m(nav.lat_rad, nav.lon_rad, sup.lat_rad, sup.lon_rad, nav.alt_m)
    horizontal = jnp.hypot(off.north_m, off.east_m)
    alt = jnp.abs(nav.alt_m - sup.alt_m)
    vel = jnp.linalg.norm(nav.vel_ned_mps - supervisor_velocity_ned(sup, vel_b_mps))
    q_nav = rotations.dcm_to_quat(nav.C_bl)
    q_d = rotations.quat_multiply(rotations.quat_conjugate(rotations.quat_normalize(sup.q)), q_nav)
    angle = 2.0 * jnp.arctan2(jnp.linalg.norm(q_d[1:]), jnp.abs(q_d[0]))
    return SupervisorDiffs(alt, horizontal, vel, angle)


def init_flags() -> SupervisorFlags:
    """Flags before the first comparison: maxima 0, no warning."""
    z = jnp.zeros((), jnp.float64)
    return SupervisorFlags(z, z, z, z, jnp.zeros((), bool))


def update_warning(flags: SupervisorFlags, diffs: SupervisorDiffs, thresholds: SupervisorThresholds = SupervisorThresholds()) -> SupervisorFlags:
    """Update the running maxima and the divergence warning (thesis §6.1).

        max_x ← max(max_x, x),   warning ← warning ∨ ⋁_x ¬(x ≤ threshold_x)

    A NaN difference raises the warning (¬(NaN ≤ t) is True) and makes its
    maximum NaN: a failed solution is never silent.

    Args:
        flags: :class:`SupervisorFlags` so far (:func:`init_flags` at the start).
        diffs: :class:`SupervisorDiffs` now (:func:`compare`).
        thresholds: :class:`SupervisorThresholds` (defaults 1 m, 1 m,
            0.01 m/s, 1e-4 rad).

    Returns:
        the updated :class:`SupervisorFlags`.
    """
    if not isinstance(flags, SupervisorFlags):
        raise ValueError(f"update_warning: flags must be a SupervisorFlags, got {type(flags).__name__}")
    if not isinstance(diffs, SupervisorDiffs):
        raise ValueError(f"update_warning: diffs must be a SupervisorDiffs, got {type(diffs).__name__}")
    if not isinstance(thresholds, SupervisorThresholds):
        raise ValueError(f"update_warning: thresholds must be a SupervisorThresholds, got {type(thresholds).__name__}")
    d = [_f64(x) for x in diffs]
    m = [jnp.where(jnp.isnan(x), x, jnp.maximum(old, x)) for old, x in zip(flags[:4], d)]
    exceeded = [~(x <= _f64(t)) for x, t in zip(d, thresholds)]
    warning = flags.warning | exceeded[0] | exceeded[1] | exceeded[2] | exceeded[3]
    return SupervisorFlags(*m, warning)
