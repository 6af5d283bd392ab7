"""F-16 air data and aerodynamic coefficient build-up (Stevens & Lewis App. A.6, A.8).

Every table is read with :mod:`jaxnav.math.interp` using ``edge="extrapolate"`` on
every axis: the book's Fortran table routines clamp the *segment index* (for
alpha to [−1, 8] of the −2 … 9 index range, for elevator to [−1, 1], for
|beta| to [1, 5], for beta to [−2, 2]) and then interpolate with the unclamped
fraction, which is a linear extrapolation from the end segment — exactly
:func:`jaxnav.math.interp.interp1d`/``interp2d`` with ``edge="extrapolate"``
(see the data file's ``conventions.interpolation`` note). Inside the tables
both are the same piecewise-linear interpolation.

The lookups share their axes: one :func:`jaxnav.math.interp.segment` search per
axis (α, δe, β, |β|) and one slice per group of stacked tables. That is the
same arithmetic as ``interp1d``/``interp2d`` table by table, with four
segment searches instead of twenty-two and four gathers instead of
sixty-six (smaller compiled code and a faster vmapped step).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxnav.math import atmosphere as _atm
from jaxnav.math.interp import segment

__all__ = ["AirData", "F16AeroCoefficients", "aero_coefficients", "air_data"]

_RAD_TO_DEG = 180.0 / jnp.pi
_EX = "extrapolate"


class AirData(NamedTuple):
    """Air data at the aircraft.

    Attributes:
        density_kgpm3: () air density ρ [kg/m³].
        speed_of_sound_mps: () a [m/s].
        mach: () V_T / a.
        qbar_Pa: () dynamic pressure ½ ρ V_T² [Pa].
    """

    density_kgpm3: jax.Array
    speed_of_sound_mps: jax.Array
    mach: jax.Array
    qbar_Pa: jax.Array


class F16AeroCoefficients(NamedTuple):
    """Total body-axis aerodynamic coefficients (Stevens & Lewis App. A.8 build-up).

    Forces X = q̄ S CX, Y = q̄ S CY, Z = q̄ S CZ (body axes, x forward, y right,
    z down); moments about the actual c.g. L = q̄ S b Cl, M = q̄ S c̄ Cm,
    N = q̄ S b Cn.

    Attributes:
        CX, CY, CZ, Cl, Cm, Cn: () each, dimensionless.
    """

    CX: jax.Array
    CY: jax.Array
    CZ: jax.Array
    Cl: jax.Array
    Cm: jax.Array
    Cn: jax.Array


def _bilinear(seg_x, tables, seg_y) -> jax.Array:
    """(m,) bilinear lookups (Stevens & Lewis App. A.8) of m tables of shape (n, k) sharing both axes.

    One (m, 2, 2) slice of the stacked tables at the segments (i, t) and
    (j, u), then (1−u)((1−t) f00 + t f10) + u((1−t) f01 + t f11) as
    :func:`jaxnav.math.interp.interp2d`.
    """
    (i, t), (j, u) = seg_x, seg_y
    zero = jnp.zeros((), jnp.int32)
    c = jax.lax.dynamic_slice(jnp.stack(tables), (zero, i, j), (len(tables), 2, 2))
    return (1.0 - u) * ((1.0 - t) * c[:, 0, 0] + t * c[:, 1, 0]) + u * ((1.0 - t) * c[:, 0, 1] + t * c[:, 1, 1])


def air_data(airspeed_mps, alt_m, params, atmosphere: str = "adc") -> AirData:
    """Density, speed of sound, Mach number and dynamic pressure.

    ``atmosphere="adc"`` is the source's air-data routine (Stevens & Lewis
    App. A.6, subroutine ADC), in SI:

        T_fac = 1 − 0.703e-5 h[ft];  T = 519 °R · T_fac (T = 390 °R for h ≥ 35 000 ft)
        ρ = 2.377e-3 slug/ft³ · T_fac^4.14;  a = sqrt(1.4 · 1716.3 · T)
        M = V_T / a;  q̄ = ½ ρ V_T²

    ``atmosphere="us1976"`` takes ρ and a from the U.S. Standard Atmosphere
    1976 (:func:`jaxnav.math.atmosphere.density_kgpm3`,
    :func:`jaxnav.math.atmosphere.speed_of_sound_mps`).

    Args:
        airspeed_mps: () true airspeed V_T [m/s].
        alt_m: () altitude [m].
        params: :class:`jaxnav.aircraft.F16Params` (its ``air`` field).
        atmosphere: static, "adc" or "us1976".

    Returns:
        :class:`AirData`.
    """
    if atmosphere == "adc":
        air = params.air
        tfac = 1.0 - air.lapse_per_m * alt_m
        temp_K = jnp.where(alt_m >= air.h_strat_m, air.T_strat_K, air.T0_K * tfac)
        rho = air.rho0_kgpm3 * tfac**air.density_exponent
        a = jnp.sqrt(air.gamma * air.R_JpkgK * temp_K)
    elif atmosphere == "us1976":
        rho = _atm.density_kgpm3(alt_m)
        a = _atm.speed_of_sound_mps(alt_m)
    else:
        raise ValueError(f"air_data: atmosphere must be 'adc' or 'us1976', got {atmosphere!r}")
    return AirData(rho, a, airspeed_mps / a, 0.5 * rho * airspeed_mps * airspeed_mps)


def aero_coefficients(
    alpha_rad, beta_rad, airspeed_mps, omega_b_radps, elevator_rad, aileron_rad, rudder_rad, params
) -> F16AeroCoefficients:
    """Aerodynamic coefficient build-up of Stevens & Lewis App. A.8 / §3.5 subroutine F.

    With α, β, δe, δa, δr in degrees inside the lookups (as the source),
    da = δa/20, dr = δr/30, and the damping scalings c_q = c̄ q/(2 V_T),
    b2v = b/(2 V_T):

        CX = CX(α, δe) + c_q CXq(α)
        CY = −0.02 β + 0.021 da + 0.086 dr + b2v (CYr(α) r + CYp(α) p)
        CZ = CZ0(α) (1 − (β/57.3)²) − 0.19 δe/25 + c_q CZq(α)
        Cl = sign(β) Cl0(α, |β|) + DLDA(α, β) da + DLDR(α, β) dr + b2v (Clr r + Clp p)
        Cm = Cm(α, δe) + c_q Cmq(α) + CZ (x_cgr − x_cg)
        Cn = sign(β) Cn0(α, |β|) + DNDA(α, β) da + DNDR(α, β) dr + b2v (Cnr r + Cnp p)
             − CY (x_cgr − x_cg) c̄/b

    (sign(β) is +1 at β = 0, as Fortran's SIGN(1.0, BETA).) The last terms of
    Cm and Cn transfer the moments from the data's reference c.g. x_cgr to the
    actual c.g. x_cg (fractions of c̄).

    Args:
        alpha_rad: () angle of attack α [rad].
        beta_rad: () sideslip β [rad].
        airspeed_mps: () true airspeed V_T [m/s] (> 0).
        omega_b_radps: (3,) body rates (p, q, r) [rad/s].
        elevator_rad, aileron_rad, rudder_rad: () surface positions [rad]
            (elevator positive trailing edge down).
        params: :class:`jaxnav.aircraft.F16Params`.

    Returns:
        :class:`F16AeroCoefficients`.
    """
    omega_b_radps = jnp.asarray(omega_b_radps, dtype=jnp.float64)
    if omega_b_radps.shape != (3,):
        raise ValueError(
            f"aero_coefficients: omega_b_radps must have shape (3,), got shape {omega_b_radps.shape}"
        )
    t = params.aero
    alpha = alpha_rad * _RAD_TO_DEG
    beta = beta_rad * _RAD_TO_DEG
    el = elevator_rad * _RAD_TO_DEG
    da = aileron_rad * _RAD_TO_DEG / t.aileron_norm_deg
    dr = rudder_rad * _RAD_TO_DEG / t.rudder_norm_deg
    p, q, r = omega_b_radps[0], omega_b_radps[1], omega_b_radps[2]

    sign_beta = jnp.where(beta >= 0.0, 1.0, -1.0)
    abs_beta = jnp.abs(beta)
    ia, ta = segment(alpha, t.alpha_deg, edge=_EX)
    seg_e = segment(el, t.elevator_deg, edge=_EX)
    seg_b = segment(beta, t.beta_deg, edge=_EX)
    seg_ab = segment(abs_beta, t.abs_beta_deg, edge=_EX)
    # 1-D α tables: one (10, 2) slice at the α segment
    rows = jax.lax.dynamic_slice_in_dim(jnp.stack([t.CXq, t.CYr, t.CYp, t.CZ, t.CZq, t.Clr, t.Clp, t.Cmq, t.Cnr, t.Cnp]), ia, 2, axis=1)
    cxq, cyr, cyp, cz0, czq, clr, clp, cmq, cnr, cnp = (1.0 - ta) * rows[:, 0] + ta * rows[:, 1]
    cx0, cm0 = _bilinear((ia, ta), [t.CX, t.CM], seg_e)
    cl0, cn0 = _bilinear((ia, ta), [t.CL, t.CN], seg_ab)
    dlda, dldr, dnda, dndr = _bilinear((ia, ta), [t.DLDA, t.DLDR, t.DNDA, t.DNDR], seg_b)

    tvt = 0.5 / airspeed_mps
    b2v = params.span_m * tvt
    cq = params.chord_m * q * tvt
    dx = params.xcgr - params.xcg

    cx = cx0 + cq * cxq
    cy = t.CY_per_beta_deg * beta + t.CY_aileron * da + t.CY_rudder * dr + b2v * (cyr * r + cyp * p)
    beta_ratio = beta / t.CZ_beta_scale_deg
    cz = cz0 * (1.0 - beta_ratio * beta_ratio) + t.CZ_elevator * (el / t.elevator_norm_deg) + cq * czq
    cl = sign_beta * cl0 + dlda * da + dldr * dr + b2v * (clr * r + clp * p)
    cm = cm0 + cq * cmq + cz * dx
    cn = sign_beta * cn0 + dnda * da + dndr * dr + b2v * (cnr * r + cnp * p) - cy * dx * params.chord_m / params.span_m
    return F16AeroCoefficients(cx, cy, cz, cl, cm, cn)
