"""Kinematic trajectory generator: truth, body motion and ideal IMU samples.

The trajectory is a chain of :class:`Segment` s, each holding three rates
constant over its duration: the longitudinal acceleration V̇, the roll rate
φ̇ and the flight-path-angle rate γ̇. The kinematic state

    (l, L, h, V, χ, γ, φ)  latitude, longitude, height, speed, heading,
                           flight-path angle, bank

obeys

    V̇ = a,   γ̇ = p_γ,   φ̇ = p_φ,   χ̇ = g0 tan φ / V      (coordinated turn, thesis (4.10))
    v_L = V (cos γ cos χ, cos γ sin χ, −sin γ),   (l̇, L̇, ḣ) from thesis (2.7)

with g0 = :data:`G0_MPS2`. The attitude has zero angle of attack and
sideslip: C_bl = euler_to_dcm(χ, γ, φ), so v_B = (V, 0, 0), and the body
rates relative to L are thesis (6.18):

    P = φ̇ − χ̇ sin γ,   Q = γ̇ cos φ + χ̇ cos γ sin φ,   R = −γ̇ sin φ + χ̇ cos γ cos φ

Builders return segment lists that start and end wings-level in level
flight, so they chain freely: :func:`straight`, :func:`accelerate`,
:func:`level_turn` (roll in, hold the turn rate, roll out), :func:`climb`
(pull up to γ, hold, push over to level).

Discretisation (chosen so that a perfect-sensor INS tracks the truth).
Within a segment V, γ, φ are linear in time and χ̇ is smooth, and segment
boundaries fall on sample times, so the motion is smooth inside every
sample interval. The truth is integrated with RK4 on half steps (the
kinematics is then exact for V, γ, φ and accurate to rounding for the rest).
The held IMU sample k is the mean of the instantaneous ideal outputs
(:func:`jaxnav.nav.sensors.ideal_imu_outputs`) over [t_k, t_k + dt]
(Simpson's rule on the start, middle and end of the interval) — what an
error-free incremental IMU (Δθ/dt, Δv/dt) delivers. With these samples the
mechanisation driven by :func:`jaxnav.nav.strapdown.run_ins` differs from
the truth only by third-order (coning/sculling-type) terms per step, which
vanish wherever the body-axis quantities are constant: straight flight
(east along the equator the truth is a fixed point of the mechanisation) and
the steady part of a turn. The supervisor samples (v_B, ω_lb) are interval
means in the same way.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav.math import earth, rotations
from jaxnav.math.integrate import rk4_step
from jaxnav.nav.sensors import ideal_imu_outputs
from jaxnav.nav.strapdown import NavState, _check_seq, _f64

__all__ = [
    "G0_MPS2",
    "Segment",
    "KinematicState",
    "Trajectory",
    "straight",
    "accelerate",
    "level_turn",
    "climb",
    "kinematic_derivative",
    "kinematic_outputs",
    "generate",
    "from_nav_series",
]

G0_MPS2 = 9.80665
"""Standard gravity [m/s²] (CGPM 1901), used only in the coordinated-turn relation."""


class Segment(NamedTuple):
    """One piece of a kinematic trajectory with constant rates.

    Attributes:
        duration_s: length [s]; must be a whole number of sample steps.
        accel_mps2: longitudinal acceleration V̇ [m/s²].
        roll_rate_radps: bank-angle rate φ̇ [rad/s].
        gamma_rate_radps: flight-path-angle rate γ̇ [rad/s].
    """

    duration_s: float
    accel_mps2: float = 0.0
    roll_rate_radps: float = 0.0
    gamma_rate_radps: float = 0.0


class KinematicState(NamedTuple):
    """State of the kinematic generator.

    Attributes:
        lat_rad: () geodetic latitude [rad].
        lon_rad: () longitude [rad].
        alt_m: () height above the ellipsoid [m].
        speed_mps: () speed V relative to the earth [m/s], > 0.
        heading_rad: () heading χ (= yaw) [rad].
        gamma_rad: () flight-path angle γ (= pitch) [rad].
        bank_rad: () bank φ (= roll) [rad].
    """

    lat_rad: jax.Array
    lon_rad: jax.Array
    alt_m: jax.Array
    speed_mps: jax.Array
    heading_rad: jax.Array
    gamma_rad: jax.Array
    bank_rad: jax.Array


class Trajectory(NamedTuple):
    """Generated truth and sensor samples at the sample times t_k = k·dt, k = 0..N.

    Attributes:
        t_s: (N+1,) times [s].
        nav: :class:`NavState` series (N+1): true position, v_L, C_bl.
        kin: :class:`KinematicState` series (N+1).
        accel_ned_mps2: (N+1, 3) instantaneous v̇_L [m/s²].
        omega_lb_b_radps: (N+1, 3) instantaneous body rates relative to L [rad/s].
        vel_b_mps: (N+1, 3) instantaneous body-axis velocity [m/s].
        vel_b_dot_mps2: (N+1, 3) instantaneous d/dt of the body-axis velocity [m/s²].
        f_b_mps2: (N, 3) held accelerometer samples (interval means) [m/s²].
        omega_ib_b_radps: (N, 3) held gyro samples (interval means) [rad/s].
        vel_b_mean_mps: (N, 3) held body-velocity samples for the supervisor [m/s].
        omega_lb_b_mean_radps: (N, 3) held body-rate samples for the supervisor [rad/s].
    """

    t_s: jax.Array
    nav: NavState
    kin: KinematicState
    accel_ned_mps2: jax.Array
    omega_lb_b_radps: jax.Array
    vel_b_mps: jax.Array
    vel_b_dot_mps2: jax.Array
    f_b_mps2: jax.Array
    omega_ib_b_radps: jax.Array
    vel_b_mean_mps: jax.Array
    omega_lb_b_mean_radps: jax.Array


# ---------------------------------------------------------------------------
# Segment builders (plain Python, static)
# ---------------------------------------------------------------------------


def _positive(func, name, x):
    x = float(x)
    if not (x > 0.0 and math.isfinite(x)):
        raise ValueError(f"{func}: {name} must be a positive finite number, got {x!r}")
    return x


def straight(duration_s: float) -> list[Segment]:
    """Constant-velocity flight (all rates zero) for ``duration_s`` [s]."""
    return [Segment(_positive("straight", "duration_s", duration_s))]


def accelerate(accel_mps2: float, duration_s: float) -> list[Segment]:
    """Constant longitudinal acceleration ``accel_mps2`` [m/s²] for ``duration_s`` [s]."""
    return [Segment(_positive("accelerate", "duration_s", duration_s), accel_mps2=float(accel_mps2))]


def level_turn(turn_rate_radps: float, speed_mps: float, duration_s: float, roll_time_s: float = 4.0) -> list[Segment]:
    """Coordinated level turn at a given turn rate: roll in, hold, roll out.

    Bank for the turn rate (thesis (4.10)): φ_T = atan(V χ̇ / g0). The bank
    ramps linearly to φ_T over ``roll_time_s``, is held for ``duration_s``
    (turning at exactly ``turn_rate_radps``) and ramps back to zero.

    Args:
        turn_rate_radps: heading rate χ̇ in the steady part [rad/s] (> 0 right).
        speed_mps: the speed at which the turn is flown [m/s] (must match the
            trajectory's speed for the turn rate to be exact).
        duration_s: steady part [s].
        roll_time_s: roll-in and roll-out time each [s].

    Returns:
        three :class:`Segment` s.
    """
    v = _positive("level_turn", "speed_mps", speed_mps)
    d = _positive("level_turn", "duration_s", duration_s)
    tr = _positive("level_turn", "roll_time_s", roll_time_s)
    bank = math.atan(v * float(turn_rate_radps) / G0_MPS2)
    return [Segment(tr, roll_rate_radps=bank / tr), Segment(d), Segment(tr, roll_rate_radps=-bank / tr)]


def climb(gamma_rad: float, duration_s: float, transition_s: float = 5.0) -> list[Segment]:
    """Climb (γ > 0) or descent (γ < 0) at a given flight-path angle, from and back to level.

    γ ramps linearly to ``gamma_rad`` over ``transition_s``, is held for
    ``duration_s`` and ramps back to zero.

    Args:
        gamma_rad: flight-path angle of the steady part [rad].
        duration_s: steady part [s].
        transition_s: pull-up and push-over time each [s].

    Returns:
        three :class:`Segment` s.
    """
    d = _positive("climb", "duration_s", duration_s)
    tt = _positive("climb", "transition_s", transition_s)
    g = float(gamma_rad)
    return [Segment(tt, gamma_rate_radps=g / tt), Segment(d), Segment(tt, gamma_rate_radps=-g / tt)]


def _commands(segments: Sequence[Segment], dt: float) -> np.ndarray:
    rows = []
    for i, seg in enumerate(segments):
        if not isinstance(seg, Segment):
            raise ValueError(f"generate: segments[{i}] must be a Segment, got {type(seg).__name__}")
        n = seg.duration_s / dt
        n_int = int(round(n))
        if n_int < 1 or abs(n - n_int) > 1e-9 * max(1.0, n):
            raise ValueError(
                f"generate: segments[{i}].duration_s = {seg.duration_s!r} must be a positive whole number of steps dt = {dt!r}"
            )
        rows.append(np.tile(np.array([seg.accel_mps2, seg.roll_rate_radps, seg.gamma_rate_radps], np.float64), (n_int, 1)))
    if not rows:
        raise ValueError("generate: segments must not be empty")
    return np.concatenate(rows, axis=0)


# ---------------------------------------------------------------------------
# Kinematics
# ---------------------------------------------------------------------------


def _vel_ned(speed, heading, gamma):
    cg = jnp.cos(gamma)
    return speed * jnp.stack([cg * jnp.cos(heading), cg * jnp.sin(heading), -jnp.sin(gamma)])


def kinematic_derivative(kin: KinematicState, command) -> KinematicState:
    """Derivative of the kinematic state for a command (V̇, φ̇, γ̇).

        V̇ = a,  γ̇ = p_γ,  φ̇ = p_φ,  χ̇ = g0 tan φ / V,
        (l̇, L̇, ḣ) = thesis (2.7) with v_L = V (cγ cχ, cγ sχ, −sγ)

    Args:
        kin: :class:`KinematicState`.
        command: (3,) (a [m/s²], p_φ [rad/s], p_γ [rad/s]).

    Returns:
        :class:`KinematicState` of derivatives.
    """
    u = _f64(command)
    v = _vel_ned(kin.speed_mps, kin.heading_rad, kin.gamma_rad)
    r = earth.position_rates(kin.lat_rad, kin.alt_m, v)
    chi_dot = G0_MPS2 * jnp.tan(kin.bank_rad) / kin.speed_mps
    return KinematicState(r.lat_radps, r.lon_radps, r.alt_mps, u[0], chi_dot, u[2], u[1])


class _Outputs(NamedTuple):
    nav: NavState
    accel_ned_mps2: jax.Array
    omega_lb_b_radps: jax.Array
    vel_b_mps: jax.Array
    vel_b_dot_mps2: jax.Array
    f_b_mps2: jax.Array
    omega_ib_b_radps: jax.Array


def kinematic_outputs(kin: KinematicState, command) -> _Outputs:
    """Truth and instantaneous ideal sensor outputs at one point of the kinematics.

    v̇_L = ∂v_L/∂(V, χ, γ) · (V̇, χ̇, γ̇); body rates from thesis (6.18);
    v_B = (V, 0, 0), v̇_B = (V̇, 0, 0); (f_b, ω_ib) from
    :func:`jaxnav.nav.sensors.ideal_imu_outputs`.

    Args:
        kin: :class:`KinematicState`.
        command: (3,) (a [m/s²], p_φ [rad/s], p_γ [rad/s]).

    Returns:
        a NamedTuple (nav, accel_ned_mps2, omega_lb_b_radps, vel_b_mps,
        vel_b_dot_mps2, f_b_mps2, omega_ib_b_radps).
    """
    u = _f64(command)
    d = kinematic_derivative(kin, u)
    vel, acc = jax.jvp(_vel_ned, (kin.speed_mps, kin.heading_rad, kin.gamma_rad), (d.speed_mps, d.heading_rad, d.gamma_rad))
    C_bl = rotations.euler_to_dcm(kin.heading_rad, kin.gamma_rad, kin.bank_rad)
    sg, cg = jnp.sin(kin.gamma_rad), jnp.cos(kin.gamma_rad)
    sp, cp = jnp.sin(kin.bank_rad), jnp.cos(kin.bank_rad)
    chi_dot, gam_dot, phi_dot = d.heading_rad, d.gamma_rad, d.bank_rad
    w_lb = jnp.stack([phi_dot - chi_dot * sg, gam_dot * cp + chi_dot * cg * sp, -gam_dot * sp + chi_dot * cg * cp])
    zero = jnp.zeros((), jnp.float64)
    vel_b = jnp.stack([kin.speed_mps, zero, zero])
    vel_b_dot = jnp.stack([d.speed_mps, zero, zero])
    nav = NavState(kin.lat_rad, kin.lon_rad, kin.alt_m, vel, C_bl)
    f_b, w_ib = ideal_imu_outputs(nav, acc, w_lb)
    return _Outputs(nav, acc, w_lb, vel_b, vel_b_dot, f_b, w_ib)


def _held_samples(out0, out_mid, out1, dt):
    """Equivalent held samples over one interval from its start, middle and end."""
    C0, Cm, C1 = out0.nav.C_bl, out_mid.nav.C_bl, out1.nav.C_bl
    m = out_mid.nav
    w_il = earth.earth_rate_ned_radps(m.lat_rad) + earth.transport_rate_ned_radps(m.lat_rad, m.alt_m, m.vel_ned_mps)
    A_1 = rotations.rotation_vector_to_dcm(-dt * w_il)
    A_m = rotations.rotation_vector_to_dcm(-0.5 * dt * w_il)
    # gyro: the constant body rate whose body-side increment carries C0 into C1
    w_ib = rotations.dcm_to_rotation_vector(C0.T @ A_1.T @ C1) / dt
    C_ins_m = A_m @ C0 @ rotations.rotation_vector_to_dcm(0.5 * dt * w_ib)
    # accelerometer: the constant f_b with the same ∫ C_bl f_b dt as the motion
    rhs = (C0 @ out0.f_b_mps2 + 4.0 * Cm @ out_mid.f_b_mps2 + C1 @ out1.f_b_mps2) / 6.0
    f_b = rotations.solve_3x3((C0 + 4.0 * C_ins_m + C1) / 6.0, rhs)
    # supervisor: the same for (P, Q, R) relative to L and for v_B
    w_lb = rotations.dcm_to_rotation_vector(C0.T @ C1) / dt
    C_sup_m = C0 @ rotations.rotation_vector_to_dcm(0.5 * dt * w_lb)
    v_mean = (out0.nav.vel_ned_mps + 4.0 * m.vel_ned_mps + out1.nav.vel_ned_mps) / 6.0
    v_b = rotations.solve_3x3((C0 + 4.0 * C_sup_m + C1) / 6.0, v_mean)
    return f_b, w_ib, v_b, w_lb


def _kin_field(t, y, args):
    del t
    return kinematic_derivative(y, args)


def generate(start: KinematicState, segments: Sequence[Segment], dt: float, *, substeps: int = 1) -> Trajectory:
    """Generate a trajectory and its ideal sensor samples from a chain of segments.

    Each sample interval [t_k, t_k + dt] is integrated with 2·``substeps``
    RK4 steps (the command is constant on it); the held samples are the
    Simpson means (g(t_k) + 4 g(t_k + dt/2) + g(t_k + dt)) / 6 of the
    instantaneous outputs of :func:`kinematic_outputs`. See the module
    docstring for why.

    The segment list is static (plain Python); the start state may be
    traced. Call under ``jax.jit`` with ``segments`` and ``dt`` static for
    long trajectories.

    Args:
        start: :class:`KinematicState` at t = 0 (speed > 0).
        segments: sequence of :class:`Segment` (durations whole multiples of dt).
        dt: sample time [s], a positive Python float.
        substeps: static int ≥ 1, RK4 steps per half interval.

    Returns:
        :class:`Trajectory`.
    """
    if not isinstance(start, KinematicState):
        raise ValueError(f"generate: start must be a KinematicState, got {type(start).__name__}")
    if isinstance(substeps, bool) or not isinstance(substeps, int) or substeps < 1:
        raise ValueError(f"generate: substeps must be an integer >= 1, got {substeps!r}")
    dt = _positive("generate", "dt", dt)
    cmds = jnp.asarray(_commands(segments, dt))
    n = cmds.shape[0]
    kin0 = KinematicState(*(_f64(x) for x in start))
    h = 0.5 * dt / substeps

    def half(kin, u):
        for _ in range(substeps):  # static, small
            kin = rk4_step(_kin_field, 0.0, kin, u, h)
        return kin

    def body(kin, u):
        out0 = kinematic_outputs(kin, u)
        kin_mid = half(kin, u)
        out_mid = kinematic_outputs(kin_mid, u)
        kin1 = half(kin_mid, u)
        out1 = kinematic_outputs(kin1, u)

        held = _held_samples(out0, out_mid, out1, dt)
        return kin1, (kin, out0, held)

    kin_n, (kins, outs, held) = jax.lax.scan(body, kin0, cmds)
    # the outputs at the last sample use the last command (continuity from the left)
    out_n = kinematic_outputs(kin_n, cmds[-1])

    def app(a, b):
        return jnp.concatenate([a, b[None]], axis=0)

    kins = jax.tree_util.tree_map(app, kins, kin_n)
    outs = jax.tree_util.tree_map(app, outs, out_n)
    t = jnp.arange(n + 1, dtype=jnp.float64) * dt
    return Trajectory(
        t, outs.nav, kins, outs.accel_ned_mps2, outs.omega_lb_b_radps, outs.vel_b_mps, outs.vel_b_dot_mps2,
        held[0], held[1], held[2], held[3],
    )


# ---------------------------------------------------------------------------
# User-supplied series
# ---------------------------------------------------------------------------


def from_nav_series(navs: NavState, dt) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Held ideal IMU samples from a user-supplied truth series sampled every ``dt``.

    For each interval [t_k, t_{k+1}]:

    * body rate relative to L: ω̄_lb = log(C_kᵀ C_{k+1}) / dt, the constant
      rate that carries C_k into C_{k+1} (exact for a constant body rate);
    * v̇_L by the central difference (v_{k+1} − v_k)/dt, and the ideal
      outputs (:func:`jaxnav.nav.sensors.ideal_imu_outputs`) evaluated at
      the interval midpoint (position and velocity averaged, attitude
      C_k · exp(½ ω̄_lb dt)).

    This is second-order accurate in dt (an O(dt²) error in the held
    samples); for exact segments use :func:`generate`. A coarser series can
    be brought to the step ``dt`` with :mod:`jaxnav.math.interp` first.

    Args:
        navs: :class:`NavState` series with a leading axis of length N+1.
        dt: sample time [s].

    Returns:
        (f_b (N, 3) [m/s²], ω_ib (N, 3) [rad/s], ω_lb (N, 3) [rad/s]).
    """
    if not isinstance(navs, NavState):
        raise ValueError(f"from_nav_series: navs must be a NavState series, got {type(navs).__name__}")
    v = _check_seq("from_nav_series", "navs.vel_ned_mps", navs.vel_ned_mps)
    if v.shape[0] < 2:
        raise ValueError(f"from_nav_series: need at least 2 samples, got {v.shape[0]}")
    dt = _f64(dt)

    def one(nav0, nav1):
        w_lb = rotations.dcm_to_rotation_vector(nav0.C_bl.T @ nav1.C_bl) / dt
        C_mid = nav0.C_bl @ rotations.rotation_vector_to_dcm(0.5 * dt * w_lb)
        mid = NavState(
            0.5 * (nav0.lat_rad + nav1.lat_rad),
            nav0.lon_rad + 0.5 * earth.wrap_angle_rad(nav1.lon_rad - nav0.lon_rad),
            0.5 * (nav0.alt_m + nav1.alt_m),
            0.5 * (nav0.vel_ned_mps + nav1.vel_ned_mps),
            C_mid,
        )
        acc = (nav1.vel_ned_mps - nav0.vel_ned_mps) / dt
        f_b, w_ib = ideal_imu_outputs(mid, acc, w_lb)
        return f_b, w_ib, w_lb

    first = jax.tree_util.tree_map(lambda a: _f64(a)[:-1], navs)
    second = jax.tree_util.tree_map(lambda a: _f64(a)[1:], navs)
    return jax.vmap(one)(first, second)
