"""F-16 engine: throttle gearing, power lag with afterburner, thrust tables.

Stevens & Lewis, *Aircraft Control and Simulation*, App. A.7 (functions
TGEAR, PDOT, RTAU, THRUST), the engine model of NASA TP-1538 in the book's
simplified form. The engine state is the power level POW in percent: 0 idle,
50 military (maximum dry) power, 100 maximum afterburner. Thrust acts along
the body x axis through the c.g.

The thesis (§3.1, Fig. 3.1) quotes 105 kN as the F-16's maximum afterburner
thrust for its own engine data; this public model's maximum-thrust table
gives 20 000 lbf (89.0 kN) at sea level, Mach 0, rising to 28 886 lbf
(128.5 kN) at sea level, Mach 1, and falling with altitude.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxnav.math.interp import segment

__all__ = [
    "engine_command_pct",
    "engine_power_rate_pctps",
    "engine_rtau_per_s",
    "engine_thrust_N",
]


def engine_command_pct(throttle, params):
    """Commanded power level from the throttle, TGEAR (Stevens & Lewis App. A.7).

        P_c = 64.94 δt                  for δt ≤ 0.77
        P_c = 217.38 δt − 117.38        for δt > 0.77

    (military power, 50 %, at δt = 0.77: 50.0038 % from below, 50.0026 %
    from above, as published; 100 % at δt = 1). The throttle is not clipped
    here (neither in the source); callers keep it in [0, 1].

    Args:
        throttle: () throttle δt, 0 … 1.
        params: :class:`jaxnav.aircraft.F16Params`.

    Returns:
        () commanded power level [%].
    """
    e = params.engine
    return jnp.where(
        throttle <= e.tgear_break,
        e.tgear_slope_low_pct * throttle,
        e.tgear_slope_high_pct * throttle + e.tgear_intercept_high_pct,
    )


def engine_rtau_per_s(dp_pct, params):
    """Reciprocal time constant of the power lag, RTAU (Stevens & Lewis App. A.7).

        1/τ = 1.0 1/s            for ΔP ≤ 25 %
        1/τ = 1.9 − 0.036 ΔP      for 25 % < ΔP < 50 %
        1/τ = 0.1 1/s            for ΔP ≥ 50 %

    (large increases of power spool up slowly; decreases use 1.0 1/s).

    Args:
        dp_pct: () power-level error ΔP = P_target − POW [%].
        params: :class:`jaxnav.aircraft.F16Params`.

    Returns:
        () 1/τ [1/s].
    """
    e = params.engine
    mid = e.rtau_intercept_per_s + e.rtau_slope_per_s_pct * dp_pct
    return jnp.where(
        dp_pct <= e.rtau_dp_low_pct,
        e.rtau_low_per_s,
        jnp.where(dp_pct >= e.rtau_dp_high_pct, e.rtau_high_per_s, mid),
    )


def engine_power_rate_pctps(power_pct, throttle, params):
    """Power-lag dynamics dPOW/dt, PDOT with TGEAR (Stevens & Lewis App. A.7).

    With P_c = TGEAR(δt) and POW the actual power level (military power
    P_mil = 50 %):

        P_c ≥ 50, POW ≥ 50:  dPOW/dt = 5 (P_c − POW)              (afterburner)
        P_c ≥ 50, POW < 50:  dPOW/dt = RTAU(60 − POW) (60 − POW)   (lighting it)
        P_c < 50, POW ≥ 50:  dPOW/dt = 5 (40 − POW)               (cancelling it)
        P_c < 50, POW < 50:  dPOW/dt = RTAU(P_c − POW) (P_c − POW) (dry)

    Written branch-free with ``jnp.where``.

    Args:
        power_pct: () actual power level POW [%].
        throttle: () throttle δt, 0 … 1.
        params: :class:`jaxnav.aircraft.F16Params`.

    Returns:
        () dPOW/dt [%/s].
    """
    e = params.engine
    cmd = engine_command_pct(throttle, params)
    cmd_ab = cmd >= e.mil_power_pct
    pow_ab = power_pct >= e.mil_power_pct
    target = jnp.where(
        cmd_ab,
        jnp.where(pow_ab, cmd, e.ab_light_target_pct),
        jnp.where(pow_ab, e.ab_cancel_target_pct, cmd),
    )
    err = target - power_pct
    rate = jnp.where(pow_ab, e.ab_rate_per_s, engine_rtau_per_s(err, params))
    return rate * err


def engine_thrust_N(power_pct, alt_m, mach, params):
    """Engine thrust, THRUST (Stevens & Lewis App. A.7).

    T_idle, T_mil, T_max are bilinear in (Mach, altitude), extrapolated
    linearly outside 0 … 1 and 0 … 50 000 ft as the source does (its index
    arithmetic is defined down to −10 000 ft; the extrapolation here continues
    below that); then

        T = T_idle + (T_mil − T_idle) POW/50          for POW < 50
        T = T_mil + (T_max − T_mil) (POW − 50)/50     for POW ≥ 50

    Args:
        power_pct: () power level POW [%], 0 … 100.
        alt_m: () altitude [m].
        mach: () Mach number.
        params: :class:`jaxnav.aircraft.F16Params`.

    Returns:
        () thrust along body x [N].
    """
    e = params.engine

    # the three tables share both axes: one segment search per axis, one slice
    i, t = segment(mach, e.mach, edge="extrapolate")
    j, u = segment(alt_m, e.alt_m, edge="extrapolate")
    zero = jnp.zeros((), jnp.int32)
    c = jax.lax.dynamic_slice(jnp.stack([e.thrust_idle_N, e.thrust_mil_N, e.thrust_max_N]), (zero, i, j), (3, 2, 2))
    t_idle, t_mil, t_max = (1.0 - u) * ((1.0 - t) * c[:, 0, 0] + t * c[:, 1, 0]) + u * ((1.0 - t) * c[:, 0, 1] + t * c[:, 1, 1])
    p_mil = e.mil_power_pct
    dry = t_idle + (t_mil - t_idle) * (power_pct / p_mil)
    wet = t_mil + (t_max - t_mil) * ((power_pct - p_mil) / p_mil)
    return jnp.where(power_pct < p_mil, dry, wet)
