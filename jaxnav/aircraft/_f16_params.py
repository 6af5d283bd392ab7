"""F-16 parameters (traced pytrees, SI) and static model configuration.

All numbers come from the data file of :mod:`jaxnav.aircraft._f16_data`
(Stevens & Lewis, *Aircraft Control and Simulation*, 2nd/3rd ed., Appendix A),
converted to SI with the file's own conversion factors. Aerodynamic tables keep
their published breakpoints in degrees, because the source looks them up in
degrees (App. A.8); thrust tables are converted to newtons against altitude in
metres (linear interpolation commutes with these scalings, so the result is
the source's to rounding).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav.aircraft import _f16_data as _data

__all__ = [
    "ATMOSPHERE_OPTIONS",
    "F16ActuatorParams",
    "F16AeroTables",
    "F16AirDataParams",
    "F16Config",
    "F16EngineParams",
    "F16Params",
    "default_params",
    "inertia_coefficients",
]

#: Allowed values of :attr:`F16Config.atmosphere`.
ATMOSPHERE_OPTIONS = ("adc", "us1976")

_INERTIA_OPTIONS = ("book", "exact")
_DAMPING_OPTIONS = ("book", "morelli")


class F16AeroTables(NamedTuple):
    """Aerodynamic data of Stevens & Lewis App. A.8 (NASA TP-1538 subset).

    Angles on the breakpoint axes are in degrees (as the source looks them
    up); coefficients are dimensionless. 2-D tables are indexed
    ``[alpha, other]``, i.e. ``table[i, j]`` is the value at
    ``(alpha_deg[i], other_axis[j])``.

    Attributes:
        alpha_deg: (12,) angle-of-attack breakpoints, −10 … 45 deg.
        elevator_deg: (5,) elevator breakpoints, −24 … 24 deg.
        abs_beta_deg: (7,) |sideslip| breakpoints of CL, CN, 0 … 30 deg.
        beta_deg: (7,) sideslip breakpoints of DLDA … DNDR, −30 … 30 deg.
        CX: (12, 5) body-x force coefficient CX(alpha, elevator).
        CZ: (12,) body-z force base coefficient CZ0(alpha).
        CM: (12, 5) pitching moment Cm(alpha, elevator) about x_cgr.
        CL: (12, 7) rolling moment Cl0(alpha, |beta|) (odd in beta).
        CN: (12, 7) yawing moment Cn0(alpha, |beta|) (odd in beta).
        DLDA: (12, 7) rolling moment per (aileron_deg / 20), vs (alpha, beta).
        DLDR: (12, 7) rolling moment per (rudder_deg / 30).
        DNDA: (12, 7) yawing moment per (aileron_deg / 20).
        DNDR: (12, 7) yawing moment per (rudder_deg / 30).
        CXq, CYr, CYp, CZq, Clr, Clp, Cmq, Cnr, Cnp: (12,) each, damping
            derivatives vs alpha (subroutine DAMP), per radian of the
            nondimensional rate q c̄/(2 V_T), p b/(2 V_T), r b/(2 V_T).
        CY_per_beta_deg: () CY slope in sideslip, −0.02 per deg.
        CY_aileron: () CY per (aileron_deg / 20), 0.021.
        CY_rudder: () CY per (rudder_deg / 30), 0.086.
        CZ_beta_scale_deg: () 57.3 deg in CZ = CZ0 (1 − (β/57.3)²) − …
        CZ_elevator: () −0.19 per (elevator_deg / 25).
        aileron_norm_deg: () 20 deg (aileron normaliser of CY, DLDA, DNDA).
        rudder_norm_deg: () 30 deg (rudder normaliser of CY, DLDR, DNDR).
        elevator_norm_deg: () 25 deg (elevator normaliser of CZ).
    """

    alpha_deg: jax.Array
    elevator_deg: jax.Array
    abs_beta_deg: jax.Array
    beta_deg: jax.Array
    CX: jax.Array
    CZ: jax.Array
    CM: jax.Array
    CL: jax.Array
    CN: jax.Array
    DLDA: jax.Array
    DLDR: jax.Array
    DNDA: jax.Array
    DNDR: jax.Array
    CXq: jax.Array
    CYr: jax.Array
    CYp: jax.Array
    CZq: jax.Array
    Clr: jax.Array
    Clp: jax.Array
    Cmq: jax.Array
    Cnr: jax.Array
    Cnp: jax.Array
    CY_per_beta_deg: jax.Array
    CY_aileron: jax.Array
    CY_rudder: jax.Array
    CZ_beta_scale_deg: jax.Array
    CZ_elevator: jax.Array
    aileron_norm_deg: jax.Array
    rudder_norm_deg: jax.Array
    elevator_norm_deg: jax.Array


class F16EngineParams(NamedTuple):
    """Engine model of Stevens & Lewis App. A.7 (TGEAR, RTAU, PDOT, THRUST).

    Attributes:
        mach: (6,) Mach breakpoints of the thrust tables, 0 … 1.
        alt_m: (6,) altitude breakpoints, 0 … 15 240 m (0 … 50 000 ft).
        thrust_idle_N: (6, 6) idle thrust [N] at (mach[i], alt_m[j]) (POW = 0 %).
        thrust_mil_N: (6, 6) military (max dry) thrust [N] (POW = 50 %).
        thrust_max_N: (6, 6) maximum afterburner thrust [N] (POW = 100 %).
        tgear_break: () throttle 0.77 where the gearing slope changes.
        tgear_slope_low_pct: () 64.94 %/unit throttle below the break.
        tgear_slope_high_pct: () 217.38 %/unit throttle above the break.
        tgear_intercept_high_pct: () −117.38 % (intercept above the break).
        mil_power_pct: () 50 %, the military-power level (afterburner boundary).
        ab_light_target_pct: () 60 %, target while lighting the afterburner.
        ab_cancel_target_pct: () 40 %, target while cancelling it.
        ab_rate_per_s: () 5 1/s, power-lag rate inside the afterburner region.
        rtau_dp_low_pct: () 25 %; RTAU = rtau_low_per_s for ΔP at or below it.
        rtau_dp_high_pct: () 50 %; RTAU = rtau_high_per_s for ΔP at or above it.
        rtau_low_per_s: () 1.0 1/s.
        rtau_high_per_s: () 0.1 1/s.
        rtau_intercept_per_s: () 1.9 1/s, RTAU = 1.9 − 0.036 ΔP in between.
        rtau_slope_per_s_pct: () −0.036 1/(s %).
    """

    mach: jax.Array
    alt_m: jax.Array
    thrust_idle_N: jax.Array
    thrust_mil_N: jax.Array
    thrust_max_N: jax.Array
    tgear_break: jax.Array
    tgear_slope_low_pct: jax.Array
    tgear_slope_high_pct: jax.Array
    tgear_intercept_high_pct: jax.Array
    mil_power_pct: jax.Array
    ab_light_target_pct: jax.Array
    ab_cancel_target_pct: jax.Array
    ab_rate_per_s: jax.Array
    rtau_dp_low_pct: jax.Array
    rtau_dp_high_pct: jax.Array
    rtau_low_per_s: jax.Array
    rtau_high_per_s: jax.Array
    rtau_intercept_per_s: jax.Array
    rtau_slope_per_s_pct: jax.Array


class F16ActuatorParams(NamedTuple):
    """First-order hydraulic actuators (thesis §3.1, Fig. 3.2; Stevens & Lewis App. A.4).

    Each field is (3,), ordered (elevator, aileron, rudder).

    Attributes:
        tau_s: time constants [s], 0.0495 s (= 1/20.2) for all three.
        limit_rad: position limits [rad], ±25°, ±21.5°, ±30°.
        rate_limit_radps: rate limits [rad/s], 60, 80, 120 deg/s.
    """

    tau_s: jax.Array
    limit_rad: jax.Array
    rate_limit_radps: jax.Array


class F16AirDataParams(NamedTuple):
    """The source's own air-data routine ADC (Stevens & Lewis App. A.6), in SI.

    T_fac = 1 − lapse·h; T = T0·T_fac (T = T_strat for h ≥ h_strat);
    ρ = ρ0·T_fac^n; a = sqrt(γ R T).

    Attributes:
        rho0_kgpm3: () sea-level density, 2.377e-3 slug/ft³ = 1.2250 kg/m³.
        lapse_per_m: () 0.703e-5 per ft, in 1/m.
        T0_K: () 519 °R in kelvin.
        T_strat_K: () 390 °R in kelvin.
        h_strat_m: () 35 000 ft in metres.
        density_exponent: () 4.14.
        gamma: () 1.4.
        R_JpkgK: () gas constant 1716.3 ft·lbf/(slug·°R) in J/(kg·K).
    """

    rho0_kgpm3: jax.Array
    lapse_per_m: jax.Array
    T0_K: jax.Array
    T_strat_K: jax.Array
    h_strat_m: jax.Array
    density_exponent: jax.Array
    gamma: jax.Array
    R_JpkgK: jax.Array


class F16Params(NamedTuple):
    """All traced numbers of the F-16 model, SI (tables in their published degrees).

    Attributes:
        mass_kg: () mass, 1/RM with RM = 1.57e-3 1/slug of the book's model
            code (636.9 slug = 9295 kg; App. A.1 prints W = 20 500 lbf, but the
            check case and trim tables are reproduced only with RM).
        Jxx_kgm2, Jyy_kgm2, Jzz_kgm2, Jxz_kgm2: () moments and product of
            inertia [kg m²] (9496, 55 814, 63 100, 982 slug ft², App. A.1);
            the inertia matrix is [[Jxx, 0, −Jxz], [0, Jyy, 0], [−Jxz, 0, Jzz]].
        inertia_C: (9,) array or None. The constants C1 … C9 of Stevens &
            Lewis eq. (1.5-x) in SI (C1, C2, C5, C6, C8 dimensionless; C3, C4,
            C7, C9 in 1/(kg m²)), used by the angular equations. ``None``
            derives them from the J fields at run time
            (:func:`inertia_coefficients`, so gradients reach the J fields);
            an array (the book's rounded constants, ``default_params(inertia=
            "book")``) is used as given, and then the J fields do not enter
            the dynamics.
        wing_area_m2: () reference area S, 300 ft².
        span_m: () wing span b, 30 ft.
        chord_m: () mean aerodynamic chord c̄, 11.32 ft.
        xcg: () centre-of-gravity position, fraction of c̄ (default 0.35).
        xcgr: () reference c.g. of the moment data, 0.35 c̄.
        engine_momentum_kgm2ps: () engine angular momentum h_x along body x,
            160 slug ft²/s (App. A.5) in kg m²/s.
        aero: :class:`F16AeroTables`.
        engine: :class:`F16EngineParams`.
        actuators: :class:`F16ActuatorParams`.
        air: :class:`F16AirDataParams`.
    """

    mass_kg: jax.Array
    Jxx_kgm2: jax.Array
    Jyy_kgm2: jax.Array
    Jzz_kgm2: jax.Array
    Jxz_kgm2: jax.Array
    inertia_C: Optional[jax.Array]
    wing_area_m2: jax.Array
    span_m: jax.Array
    chord_m: jax.Array
    xcg: jax.Array
    xcgr: jax.Array
    engine_momentum_kgm2ps: jax.Array
    aero: F16AeroTables
    engine: F16EngineParams
    actuators: F16ActuatorParams
    air: F16AirDataParams


@dataclasses.dataclass(frozen=True)
class F16Config:
    """Static (compile-time) configuration of the F-16 model; never traced.

    Changing a field changes the computation graph, so it is hashable and
    meant to be closed over or passed as a static argument of ``jax.jit``.

    Attributes:
        atmosphere: "adc" (default) — the source's own air-data routine (App.
            A.6), which the published check values need; "us1976" — the U.S.
            Standard Atmosphere 1976 of :mod:`jaxnav.math.atmosphere`.
        aero: include aerodynamic forces and moments (default True).
        thrust: include engine thrust (default True). The power-lag state is
            integrated either way; the engine's angular momentum h_x stays in
            the moment equations (set ``engine_momentum_kgm2ps`` to zero to
            remove it).
    """

    atmosphere: str = "adc"
    aero: bool = True
    thrust: bool = True

    def __post_init__(self):
        if self.atmosphere not in ATMOSPHERE_OPTIONS:
            raise ValueError(
                f"F16Config: atmosphere must be one of {ATMOSPHERE_OPTIONS}, got {self.atmosphere!r}"
            )
        for name in ("aero", "thrust"):
            value = getattr(self, name)
            if not isinstance(value, bool):
                raise ValueError(f"F16Config: {name} must be a bool, got {value!r}")


def inertia_coefficients(Jxx, Jyy, Jzz, Jxz) -> jax.Array:
    """Inertia constants C1 … C9 of Stevens & Lewis eq. (1.5-x) (2nd ed. Table 2.4-1).

    With Γ = Jxx Jzz − Jxz² (inertia matrix [[Jxx, 0, −Jxz], [0, Jyy, 0],
    [−Jxz, 0, Jzz]]):

        C1 = ((Jyy − Jzz) Jzz − Jxz²)/Γ   C2 = (Jxx − Jyy + Jzz) Jxz/Γ   C3 = Jzz/Γ
        C4 = Jxz/Γ                         C5 = (Jzz − Jxx)/Jyy           C6 = Jxz/Jyy
        C7 = 1/Jyy                         C8 = (Jxx (Jxx − Jyy) + Jxz²)/Γ  C9 = Jxx/Γ

    Args:
        Jxx, Jyy, Jzz, Jxz: () moments and product of inertia (any consistent
            unit, e.g. kg m²).

    Returns:
        (9,) array (C1, …, C9); C3, C4, C7, C9 in 1/(unit of J).
    """
    Jxx, Jyy, Jzz, Jxz = (jnp.asarray(v, dtype=jnp.float64) for v in (Jxx, Jyy, Jzz, Jxz))
    gam = Jxx * Jzz - Jxz * Jxz
    return jnp.stack(
        [
            ((Jyy - Jzz) * Jzz - Jxz * Jxz) / gam,
            (Jxx - Jyy + Jzz) * Jxz / gam,
            Jzz / gam,
            Jxz / gam,
            (Jzz - Jxx) / Jyy,
            Jxz / Jyy,
            1.0 / Jyy,
            (Jxx * (Jxx - Jyy) + Jxz * Jxz) / gam,
            Jxx / gam,
        ]
    )


def _f(value) -> jax.Array:
    return jnp.asarray(np.asarray(value, dtype=np.float64))


def _aero_tables(damping: str) -> F16AeroTables:
    arrays = _data.aero_arrays()
    if damping == "morelli":
        arrays.update(_data.damping_variant("morelli"))
    cy = _data.DATA["aerodynamics"]["CY"]["coefficients"]
    cz = _data.DATA["aerodynamics"]["CZ"]
    return F16AeroTables(
        alpha_deg=_f(arrays["alpha_deg"]),
        elevator_deg=_f(arrays["elevator_deg"]),
        abs_beta_deg=_f(arrays["abs_beta_deg"]),
        beta_deg=_f(arrays["beta_deg"]),
        **{k: _f(arrays[k]) for k in ("CX", "CZ", "CM", "CL", "CN", "DLDA", "DLDR", "DNDA", "DNDR")},
        **{k: _f(arrays[k]) for k in ("CXq", "CYr", "CYp", "CZq", "Clr", "Clp", "Cmq", "Cnr", "Cnp")},
        CY_per_beta_deg=_f(cy["per_beta_deg"]),
        CY_aileron=_f(cy["aileron"]),
        CY_rudder=_f(cy["rudder"]),
        CZ_beta_scale_deg=_f(cz["beta_scale_deg"]),
        CZ_elevator=_f(cz["elevator_coefficient"]),
        aileron_norm_deg=_f(cy["aileron_normaliser_deg"]),
        rudder_norm_deg=_f(cy["rudder_normaliser_deg"]),
        elevator_norm_deg=_f(cz["elevator_normaliser_deg"]),
    )


def _engine_params() -> F16EngineParams:
    arrays = _data.engine_arrays()
    eng = _data.DATA["engine"]
    tg = eng["throttle_gearing_TGEAR"]
    low, high = tg["segments"]
    rt = eng["reciprocal_time_constant_RTAU"]
    pd = eng["power_lag_PDOT"]
    return F16EngineParams(
        mach=_f(arrays["mach"]),
        alt_m=_f(arrays["alt_ft"] * _data.FT_TO_M),
        thrust_idle_N=_f(arrays["T_IDLE"] * _data.LBF_TO_N),
        thrust_mil_N=_f(arrays["T_MIL"] * _data.LBF_TO_N),
        thrust_max_N=_f(arrays["T_MAX"] * _data.LBF_TO_N),
        tgear_break=_f(tg["breakpoint_thtl"]),
        tgear_slope_low_pct=_f(low["slope"]),
        tgear_slope_high_pct=_f(high["slope"]),
        tgear_intercept_high_pct=_f(high["intercept"]),
        mil_power_pct=_f(pd["mil_power_percent"]),
        ab_light_target_pct=_f(pd["afterburner_light_target_percent"]),
        ab_cancel_target_pct=_f(pd["afterburner_cancel_target_percent"]),
        ab_rate_per_s=_f(pd["afterburner_fast_time_constant_1_per_s"]),
        rtau_dp_low_pct=_f(rt["dp_breakpoints_percent"][0]),
        rtau_dp_high_pct=_f(rt["dp_breakpoints_percent"][1]),
        rtau_low_per_s=_f(rt["values_at_breakpoints"][0]),
        rtau_high_per_s=_f(rt["values_at_breakpoints"][1]),
        rtau_intercept_per_s=_f(rt["linear_segment"]["intercept"]),
        rtau_slope_per_s_pct=_f(rt["linear_segment"]["slope"]),
    )


def _actuator_params() -> F16ActuatorParams:
    act = _data.DATA["actuators"]
    names = ("elevator", "aileron", "rudder")
    deg = np.pi / 180.0
    return F16ActuatorParams(
        tau_s=_f([act[n]["first_order_lag_time_constant_s"] for n in names]),
        limit_rad=_f([act[n]["limit_deg"] * deg for n in names]),
        rate_limit_radps=_f([act[n]["rate_limit_deg_s"] * deg for n in names]),
    )


def _air_data_params() -> F16AirDataParams:
    adc = _data.DATA["atmosphere_air_data"]
    ft, rk = _data.FT_TO_M, _data.RANKINE_TO_KELVIN
    return F16AirDataParams(
        rho0_kgpm3=_f(adc["sea_level_density_R0_slug_ft3"] * _data.SLUG_PER_FT3_TO_KG_PER_M3),
        lapse_per_m=_f(adc["lapse_factor_per_ft"] / ft),
        T0_K=_f(adc["sea_level_temperature_R"] * rk),
        T_strat_K=_f(adc["stratosphere_temperature_R"] * rk),
        h_strat_m=_f(adc["stratosphere_altitude_ft"] * ft),
        density_exponent=_f(adc["density_exponent"]),
        gamma=_f(adc["gamma"]),
        # ft·lbf/(slug·°R) = ft²/(s²·°R) -> m²/(s²·K)
        R_JpkgK=_f(adc["gas_constant_ft_lbf_slug_R"] * ft * ft / rk),
    )


def _book_inertia_C() -> np.ndarray:
    c = np.asarray(_data.DATA["mass_geometry"]["inertia_constants_C1_to_C9"]["values"], np.float64)
    # C3, C4, C7, C9 are in 1/(slug ft²); the others are dimensionless.
    scale = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    scale[[2, 3, 6, 8]] = 1.0 / _data.SLUG_FT2_TO_KG_M2
    return c * scale


def default_params(xcg: float = 0.35, *, inertia: str = "book", damping: str = "book") -> F16Params:
    """The published F-16 model's parameters in SI (Stevens & Lewis App. A).

    Args:
        xcg: centre-of-gravity position as a fraction of c̄ (reference 0.35;
            the book's check case uses 0.4). May be a traced value.
        inertia: "book" (default) — the rounded constants C1 … C9 of the
            book's model code, which the published check case (Table 3.5-2)
            needs to 7 digits; "exact" — C1 … C9 derived from Jxx, Jyy, Jzz,
            Jxz at run time (consistent with the inertia matrix: energy and
            angular momentum are conserved exactly by the torque-free
            equations; differs from "book" by ≤ 2e-4 relative in ṗ, q̇, ṙ).
        damping: "book" (default) — the damping derivatives as printed in
            the 2nd/3rd editions; "morelli" — with the two entries that the
            NASA DAVE-ML F-16 model corrects (CYp at 45°, Cmq at −5°; see the
            data file's "variants").

    Returns:
        :class:`F16Params`.

    Raises:
        ValueError: for an unknown ``inertia`` or ``damping`` option.
    """
    if inertia not in _INERTIA_OPTIONS:
        raise ValueError(f"default_params: inertia must be one of {_INERTIA_OPTIONS}, got {inertia!r}")
    if damping not in _DAMPING_OPTIONS:
        raise ValueError(f"default_params: damping must be one of {_DAMPING_OPTIONS}, got {damping!r}")
    mg = _data.DATA["mass_geometry"]
    ft, j = _data.FT_TO_M, _data.SLUG_FT2_TO_KG_M2
    return F16Params(
        mass_kg=_f(_data.SLUG_TO_KG / mg["inverse_mass_RM_per_slug"]),
        Jxx_kgm2=_f(mg["Jxx_slug_ft2"] * j),
        Jyy_kgm2=_f(mg["Jyy_slug_ft2"] * j),
        Jzz_kgm2=_f(mg["Jzz_slug_ft2"] * j),
        Jxz_kgm2=_f(mg["Jxz_slug_ft2"] * j),
        inertia_C=_f(_book_inertia_C()) if inertia == "book" else None,
        wing_area_m2=_f(mg["wing_area_S_ft2"] * ft * ft),
        span_m=_f(mg["wing_span_b_ft"] * ft),
        chord_m=_f(mg["mean_aero_chord_cbar_ft"] * ft),
        xcg=jnp.asarray(xcg, dtype=jnp.float64),
        xcgr=_f(mg["reference_cg_xcgr_fraction_cbar"]),
        engine_momentum_kgm2ps=_f(mg["engine_angular_momentum_hx_slug_ft2_s"] * j),
        aero=_aero_tables(damping),
        engine=_engine_params(),
        actuators=_actuator_params(),
        air=_air_data_params(),
    )
