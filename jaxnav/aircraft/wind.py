"""Atmospheric disturbances: steady wind by altitude, the discrete 1 − cos gust, continuous turbulence.

A library of pure JAX functions (float64, ``jit``/``vmap``-able, SI units at
the interface). The closed loop flies them (:mod:`jaxnav.sim`,
``SimConfig.wind`` and ``SimConfig.turbulence``; the aircraft sees the
air-relative velocity, :func:`jaxnav.aircraft.f16_forces_moments`).

Steady wind (NED air-mass velocity [m/s], positive where the air moves to):

* :func:`wind_profile` / :func:`profile_wind_ned` — a table of
  (alt_m, wind_north_mps, wind_east_mps[, wind_down_mps]), linearly
  interpolated (:func:`jaxnav.math.interp.interp1d`, end values held).
* :func:`log_wind_speed_mps` — the MIL-F-8785C §3.7 mean-wind profile near the
  ground, u(h) = W20 · ln(h/z0) / ln(20 ft / z0), z0 = 0.15 ft for Category C
  (terminal) flight phases and 2.0 ft for all others, stated for
  3 ft < h < 1000 ft; :func:`power_law_wind_speed_mps` — u(h) = u_ref (h/h_ref)^α;
  :func:`horizontal_wind_ned` turns a speed and the direction it blows from
  into the NED vector.

Discrete gust (:func:`one_minus_cosine_gust_mps`, MIL-F-8785C §3.7): v = 0 for
x < 0, (V_m/2)(1 − cos(π x/d_m)) for 0 ≤ x ≤ d_m, V_m beyond, with x the
distance flown into the gust.

Continuous turbulence (MIL-F-8785C §3.7 / MIL-HDBK-1797), frozen field flown
through at true airspeed V: a spatial frequency Ω [rad/m] is heard at
ω = V Ω [rad/s], and a one-sided spatial PSD Φ(Ω) (∫₀^∞ Φ dΩ = σ²) is the
temporal Φ(ω/V)/V. In the MIL-F-8785C notation (which this module uses; MIL-HDBK-1797
writes the lateral and vertical forms with L/2, the same spectra):

* Dryden: Φ_u = σ_u² (2L_u/π) / (1 + (L_uΩ)²);
  Φ_v = σ_v² (L_v/π) (1 + 3(L_vΩ)²) / (1 + (L_vΩ)²)², Φ_w likewise with σ_w, L_w;
* von Kármán (a = 1.339): Φ_u = σ_u² (2L_u/π) / (1 + (aL_uΩ)²)^(5/6);
  Φ_v = σ_v² (L_v/π) (1 + (8/3)(aL_vΩ)²) / (1 + (aL_vΩ)²)^(11/6), Φ_w likewise;
* gust rates, both forms: Φ_p = σ_w² (0.8/L_w) (πL_w/(4b))^(1/3) / (1 + (4bΩ/π)²),
  Φ_q = Ω² / (1 + (4bΩ/π)²) · Φ_w, Φ_r = Ω² / (1 + (3bΩ/π)²) · Φ_v.

b is the wing span. q_g = ∂w_g/∂x and r_g = −∂v_g/∂x along the flight path,
i.e. H_q = +(s/V)/(1 + 4bs/(πV)) H_w and H_r = −(s/V)/(1 + 3bs/(πV)) H_v (the
specs write ± and ∓: the upper signs are taken). The components are those of
the turbulence axes: u along the flight path (horizontal mean-wind direction
at low altitude), w vertical at low altitude; turning them into body axes is
the caller's.

Scale lengths and intensities by altitude h (:func:`turbulence_intensity`):

* low altitude, h < 1000 ft (h in ft; values below 10 ft held at 10 ft, as
  JSBSim's FGWinds does): L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2,
  σ_w = 0.1 W20, σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4 (MIL-F-8785C
  Figs. 10 and 11); W20, the wind at 20 ft, is 15 / 30 / 45 kt for light /
  moderate / severe turbulence;
* medium/high altitude, h > 2000 ft: L_u = L_v = L_w = 1750 ft (Dryden) or
  2500 ft (von Kármán), σ_u = σ_v = σ_w read from the probability-of-
  exceedance chart of MIL-F-8785C (Fig. 7) at 10⁻² (light), 10⁻³ (moderate)
  or 10⁻⁵ (severe) — :data:`POE_SIGMA_FTPS`, the chart as tabulated in JSBSim's
  FGWinds (which cites "Figure 7, p. 49 of MIL-F-8785C") and MATLAB's
  Aerospace Blockset;
* 1000 ft ≤ h ≤ 2000 ft: σ and L linear in h between their values at 1000 ft
  (low-altitude forms, where σ_u = σ_w and L_u = L_w = 1000 ft) and at 2000 ft.

Time-domain generation. Each spectrum is |H(jΩ)|²/π of a rational shaping
filter H driven by unit-intensity white noise along the path; the filter is
realised in state space in the normalised distance ξ̂ = ξ/(aL) (a = 1 for
Dryden) and discretised *exactly* over the distance flown in one step,
Δ = V dt/(aL): x_{k+1} = Φ x_k + S z_k with Φ = e^{AΔ}, S Sᵀ = ∫₀^Δ e^{Aτ} B Bᵀ
e^{Aᵀτ} dτ (Van Loan's matrix exponential) and z_k ~ N(0, I), so the sampled
sequence has exactly the continuous process' variance and autocorrelation
(its PSD is the continuous PSD aliased at the sampling rate). For von Kármán
the irrational factor (1 + s)^(−5/6) is replaced by its [m/m+1] Padé
approximant, m = 2 by default — C. W. Campbell's rational approximation,
"Monte Carlo turbulence simulation using rational approximations to von
Karman spectra", AIAA J. 24(1), 62–66, 1986 (doi:10.2514/3.9223): real stable
poles, PSD rolling off as Ω⁻² (the exact spectrum: Ω^(−5/3)). With m = 2 the
realised u, v, w PSDs are within 0.25 % of von Kármán's for aLΩ ≤ 3 and within
11 % for aLΩ ≤ 20, their variances are 0.986 σ² (u) and 0.982 σ² (v, w), and,
the roll-off being steeper, the q variance is 0.57 of the exact von Kármán
value for the F-16's span at L = 2500 ft (a larger ``pade_order`` raises it).

White noise is counter-based (:func:`jaxnav.streams.counter_normal`): step k of
the draw whose turbulence key is K reads z_k from (K, TURB_NOISE_*, k) only.
The noise of the w and q channels is lower-triangularly coupled (S is a
Cholesky factor with the w filter's states first), so w_g is the same whether
or not q_g is used, and the same for v_g and r_g.

Example:
    >>> import jax
    >>> from jaxnav.aircraft import wind
    >>> params = wind.turbulence_params("dryden", "moderate")
    >>> key = wind.draw_turbulence_key(jax.random.key(0), 3)
    >>> _, vel_mps, rate_radps = wind.turbulence_series(key, 100, 200.0, 1500.0, params, 0.01)
    >>> vel_mps.shape, rate_radps.shape
    ((100, 3), (100, 3))
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav import streams
from jaxnav._concrete import concrete
from jaxnav.math.interp import interp1d

__all__ = [
    "FT_M",
    "KT_MPS",
    "Z0_CATEGORY_C_M",
    "Z0_OTHER_M",
    "REF_HEIGHT_20FT_M",
    "VON_KARMAN_A",
    "MODELS",
    "SEVERITIES",
    "CHANNELS",
    "W20_MPS",
    "EXCEEDANCE",
    "POE_ALT_FT",
    "POE_SIGMA_FTPS",
    "SCALE_HIGH_M",
    "F16_WINGSPAN_M",
    "WindProfile",
    "wind_profile",
    "profile_wind_ned",
    "log_wind_speed_mps",
    "power_law_wind_speed_mps",
    "horizontal_wind_ned",
    "one_minus_cosine_gust_mps",
    "TurbulenceParams",
    "turbulence_params",
    "pade_coefficients",
    "turbulence_intensity",
    "turbulence_psd",
    "turbulence_psd_temporal",
    "filter_psd",
    "TurbulenceState",
    "TurbulenceFilters",
    "draw_turbulence_key",
    "turbulence_noise_keys",
    "discretize_turbulence",
    "init_turbulence_state",
    "turbulence_output",
    "turbulence_output_at",
    "turbulence_advance",
    "turbulence_step",
    "turbulence_series",
]

# --- constants ---------------------------------------------------------------------------

FT_M = 0.3048
"""One foot [m]."""
KT_MPS = 1852.0 / 3600.0
"""One knot [m/s]."""
REF_HEIGHT_20FT_M = 20.0 * FT_M
"""The MIL-F-8785C reference height of the surface wind W20: 20 ft = 6.096 m."""
Z0_CATEGORY_C_M = 0.15 * FT_M
"""Surface roughness z0 of the log profile for Category C (terminal) flight phases: 0.15 ft."""
Z0_OTHER_M = 2.0 * FT_M
"""Surface roughness z0 of the log profile for all other flight phases: 2.0 ft."""
VON_KARMAN_A = 1.339
"""The von Kármán constant a of the spectra (makes ∫Φ dΩ = σ² to 1e-5)."""

MODELS = ("dryden", "von_karman")
"""Allowed turbulence models."""
SEVERITIES = ("light", "moderate", "severe")
"""Allowed turbulence severities."""
CHANNELS = ("u", "v", "w", "p", "q", "r")
"""Turbulence channels: gust velocities u, v, w [m/s] and gust rates p, q, r [rad/s]."""

W20_MPS = {"light": 15.0 * KT_MPS, "moderate": 30.0 * KT_MPS, "severe": 45.0 * KT_MPS}
"""Wind speed at 20 ft by severity (15 / 30 / 45 kt); low-altitude σ_w = 0.1 W20."""
EXCEEDANCE = {"light": 1e-2, "moderate": 1e-3, "severe": 1e-5}
"""Probability of exceedance of the medium/high-altitude intensity, by severity."""

POE_ALT_FT = (500.0, 1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0, 45000.0, 55000.0, 65000.0,
              75000.0, 80000.0)
"""Altitudes [ft] of the probability-of-exceedance chart (MIL-F-8785C Fig. 7)."""
POE_SIGMA_FTPS = {
    2e-1: (3.2, 2.2, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    1e-1: (4.2, 3.6, 3.3, 1.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    1e-2: (6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0),
    1e-3: (8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0.0, 0.0, 0.0),
    1e-4: (11.8, 13.0, 16.0, 15.1, 11.6, 9.7, 8.1, 8.2, 7.9, 4.9, 3.2, 2.1),
    1e-5: (15.6, 17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1),
    1e-6: (18.7, 21.5, 28.4, 30.2, 30.7, 31.0, 25.2, 23.1, 17.5, 10.7, 8.4, 7.2),
}
"""Medium/high-altitude σ_u = σ_v = σ_w [ft/s] at :data:`POE_ALT_FT`, by probability of exceedance (Fig. 7)."""

SCALE_HIGH_M = {"dryden": 1750.0 * FT_M, "von_karman": 2500.0 * FT_M}
"""Medium/high-altitude scale length L_u = L_v = L_w [m] by model (1750 ft / 2500 ft)."""
F16_WINGSPAN_M = 30.0 * FT_M
"""Wing span b of the F-16 model (30 ft) [m], the default of :func:`turbulence_params`."""

_LOW_MAX_FT = 1000.0
_HIGH_MIN_FT = 2000.0
_MIN_HEIGHT_FT = 10.0


# --- checks --------------------------------------------------------------------------------


def _fmt(value) -> str:
    v = concrete(value)
    if v is None or not np.issubdtype(np.asarray(v).dtype, np.number):
        return repr(value)
    v = np.asarray(v)
    return repr(v.item()) if v.ndim == 0 else np.array2string(v, separator=", ")


def _check_where(where: str, name: str, value, ok, allowed: str) -> None:
    """Raise ``ValueError`` "where.name: value is not allowed (allowed)" when a concrete value fails ``ok``."""
    if concrete(value) is None:
        return
    v = _as_float_array(value)
    if v is None or not np.all(np.isfinite(v)) or not np.all(ok(v)):
        raise ValueError(f"{where}.{name}: {_fmt(value)} is not allowed; it must be {allowed}")


def _f64(x) -> jax.Array:
    return jnp.asarray(x, dtype=jnp.float64)


# --- steady wind ---------------------------------------------------------------------------


class WindProfile(NamedTuple):
    """A steady-wind table by altitude (:func:`wind_profile`).

    Attributes:
        alt_m: (n,) strictly increasing altitudes [m], n ≥ 2.
        wind_ned_mps: (n, 3) air-mass velocity (north, east, down) at each altitude [m/s].
    """

    alt_m: jax.Array
    wind_ned_mps: jax.Array


def wind_profile(alt_m, wind_north_mps, wind_east_mps, wind_down_mps=None) -> WindProfile:
    """A :class:`WindProfile` from per-altitude components (checked).

    A single level is a constant wind (the table is given a second row 1 m above).

    Args:
        alt_m: (n,) altitudes [m], strictly increasing, n ≥ 1.
        wind_north_mps, wind_east_mps: (n,) horizontal components [m/s].
        wind_down_mps: (n,) vertical component [m/s] (positive down); default 0.

    Returns:
        :class:`WindProfile`.

    Raises:
        ValueError: naming the field, for lengths that differ, non-finite values,
            or altitudes that do not increase.
    """
    names = ("alt_m", "wind_north_mps", "wind_east_mps", "wind_down_mps")
    given = (alt_m, wind_north_mps, wind_east_mps, wind_down_mps)
    arrays = []
    for name, value in zip(names, given):
        if value is None:
            arrays.append(np.zeros_like(arrays[0]))
            continue
        v = _as_float_array(value)
        if v is None:
            raise ValueError(f"wind_profile.{name}: {value!r} is not allowed; it must be numbers [m or m/s]")
        arrays.append(np.atleast_1d(v))
    alt, cols = arrays[0], arrays[1:]
    if alt.ndim != 1 or alt.shape[0] < 1:
        raise ValueError(f"wind_profile.alt_m: shape {alt.shape} is not allowed; it must be (n,), n >= 1")
    for name, c in zip(("wind_north_mps", "wind_east_mps", "wind_down_mps"), cols):
        if c.shape != alt.shape:
            raise ValueError(f"wind_profile.{name}: shape {c.shape} is not allowed; it must be {alt.shape} like alt_m")
        if not np.all(np.isfinite(c)):
            raise ValueError(f"wind_profile.{name}: {np.array2string(c, separator=', ')} is not allowed; "
                             "it must be finite")
    if not np.all(np.isfinite(alt)):
        raise ValueError(f"wind_profile.alt_m: {np.array2string(alt, separator=', ')} is not allowed; it must be finite")
    if alt.shape[0] > 1 and not np.all(np.diff(alt) > 0.0):
        k = int(np.argmax(~(np.diff(alt) > 0.0)))
        raise ValueError(f"wind_profile.alt_m: alt_m[{k}] = {float(alt[k])!r} and alt_m[{k + 1}] = {float(alt[k + 1])!r} "
                         "are not allowed; it must be strictly increasing")
    table = np.stack(cols, axis=-1)
    if alt.shape[0] == 1:
        alt = np.array([alt[0], alt[0] + 1.0])
        table = np.concatenate([table, table], axis=0)
    return WindProfile(_f64(alt), _f64(table))


def profile_wind_ned(alt_m, profile: WindProfile) -> jax.Array:
    """Steady wind at ``alt_m`` from a :class:`WindProfile`, linearly interpolated (end values held).

    w(h) = (1 − t) w_i + t w_{i+1}, t = (h − h_i)/(h_{i+1} − h_i)
    (:func:`jaxnav.math.interp.interp1d`, ``edge="clamp"``).

    Args:
        alt_m: altitude(s) [m], any shape.
        profile: the table.

    Returns:
        NED wind [m/s], shape ``alt_m.shape + (3,)``.
    """
    h = _f64(alt_m)
    return jnp.stack([interp1d(h, profile.alt_m, profile.wind_ned_mps[:, j]) for j in range(3)], axis=-1)


def log_wind_speed_mps(h_m, W20_mps, z0_m=Z0_CATEGORY_C_M) -> jax.Array:
    """Mean wind speed of the MIL-F-8785C §3.7 logarithmic profile near the ground.

    u(h) = W20 · ln(h/z0) / ln(h20/z0), h20 = 20 ft = 6.096 m; 0 at and below z0.
    The specification states it for 3 ft < h < 1000 ft, with z0 = 0.15 ft
    (:data:`Z0_CATEGORY_C_M`) for Category C flight phases and 2.0 ft
    (:data:`Z0_OTHER_M`) otherwise.

    Args:
        h_m: height above ground [m], any shape.
        W20_mps: wind speed measured at 20 ft [m/s].
        z0_m: surface roughness [m], 0 < z0 < 6.096 m.

    Returns:
        speed [m/s], shape of ``h_m`` broadcast with the others.
    """
    _check_where("log_wind_speed_mps", "z0_m", z0_m, lambda v: (v > 0.0) & (v < REF_HEIGHT_20FT_M),
                 f"in (0, {REF_HEIGHT_20FT_M}) m")
    h, w20, z0 = _f64(h_m), _f64(W20_mps), _f64(z0_m)
    above = h > z0
    ratio = jnp.log(jnp.where(above, h, 2.0 * z0) / z0) / jnp.log(REF_HEIGHT_20FT_M / z0)
    return jnp.where(above, w20 * ratio, 0.0)


def power_law_wind_speed_mps(h_m, u_ref_mps, h_ref_m=REF_HEIGHT_20FT_M, alpha=1.0 / 7.0) -> jax.Array:
    """Mean wind speed of the power-law profile u(h) = u_ref (h/h_ref)^α (0 at and below the ground).

    α = 1/7, the default, is the usual exponent for neutral stability over open terrain.

    Args:
        h_m: height above ground [m], any shape.
        u_ref_mps: wind speed at the reference height [m/s].
        h_ref_m: reference height [m] (> 0); default 20 ft.
        alpha: exponent (≥ 0).

    Returns:
        speed [m/s].
    """
    _check_where("power_law_wind_speed_mps", "h_ref_m", h_ref_m, lambda v: v > 0.0, "> 0 m")
    _check_where("power_law_wind_speed_mps", "alpha", alpha, lambda v: v >= 0.0, ">= 0")
    h, u_ref, h_ref, a = _f64(h_m), _f64(u_ref_mps), _f64(h_ref_m), _f64(alpha)
    above = h > 0.0
    return jnp.where(above, u_ref * (jnp.where(above, h, h_ref) / h_ref) ** a, 0.0)


def horizontal_wind_ned(speed_mps, from_rad) -> jax.Array:
    """NED wind of a horizontal wind of speed V blowing *from* the direction ψ (clockwise from north).

    w_NED = (−V cos ψ, −V sin ψ, 0): a wind from the north (ψ = 0) moves the air south.

    Args:
        speed_mps: wind speed [m/s], any shape.
        from_rad: direction the wind blows from [rad], broadcast with ``speed_mps``.

    Returns:
        NED wind [m/s], shape ``broadcast + (3,)``.
    """
    v, psi = jnp.broadcast_arrays(_f64(speed_mps), _f64(from_rad))
    return jnp.stack([-v * jnp.cos(psi), -v * jnp.sin(psi), jnp.zeros_like(v)], axis=-1)


# --- discrete gust -------------------------------------------------------------------------


def one_minus_cosine_gust_mps(x_m, V_m_mps, d_m) -> jax.Array:
    """The MIL-F-8785C §3.7 discrete gust of "1 − cosine" shape.

    v(x) = 0 for x < 0, (V_m/2)(1 − cos(π x/d_m)) for 0 ≤ x ≤ d_m, V_m for x > d_m,
    x the distance flown into the gust. Arguments broadcast (e.g. a (3,) V_m
    and d_m give the gust on three axes).

    Args:
        x_m: distance flown into the gust [m].
        V_m_mps: gust amplitude [m/s].
        d_m: gust length (distance over which it builds up) [m], > 0.

    Returns:
        gust velocity [m/s], the broadcast shape.
    """
    _check_where("one_minus_cosine_gust_mps", "d_m", d_m, lambda v: v > 0.0, "> 0 m")
    x, vm, d = jnp.broadcast_arrays(_f64(x_m), _f64(V_m_mps), _f64(d_m))
    ramp = 0.5 * vm * (1.0 - jnp.cos(jnp.pi * jnp.clip(x, 0.0, d) / d))
    return jnp.where(x < 0.0, 0.0, jnp.where(x > d, vm, ramp))


# --- turbulence parameters -----------------------------------------------------------------


class TurbulenceParams(NamedTuple):
    """Parameters of the continuous turbulence (:func:`turbulence_params` builds and checks them).

    Every leaf is a float64 array, so the tuple is an ordinary ``jit`` argument;
    the model (Dryden or von Kármán, and the Padé order) is fixed by the
    shapes of the shaping-filter coefficients.

    Attributes:
        W20_mps: () wind speed at 20 ft; low-altitude σ_w = 0.1 W20 [m/s].
        sigma_alt_m: (n,) altitudes of the medium/high-altitude intensity table [m].
        sigma_high_mps: (n,) σ_u = σ_v = σ_w there [m/s].
        scale_high_m: () medium/high-altitude scale length L_u = L_v = L_w [m].
        wingspan_m: () wing span b of the p, q, r filters [m].
        freq_scale: () a of the normalised frequency aLΩ: 1 (Dryden), 1.339 (von Kármán).
        long_num, long_den: longitudinal filter Ĝ_u(z) = N(z)/D(z), ascending powers of z = aL·s.
        lat_num, lat_den: lateral/vertical filter Ĝ_v(z) (also Ĝ_w).
        fixed: () 1.0: use ``sigma_fixed_mps`` / ``scale_fixed_m`` at every altitude; 0.0: by altitude.
        sigma_fixed_mps: (3,) fixed σ_u, σ_v, σ_w [m/s].
        scale_fixed_m: (3,) fixed L_u, L_v, L_w [m].
    """

    W20_mps: jax.Array
    sigma_alt_m: jax.Array
    sigma_high_mps: jax.Array
    scale_high_m: jax.Array
    wingspan_m: jax.Array
    freq_scale: jax.Array
    long_num: jax.Array
    long_den: jax.Array
    lat_num: jax.Array
    lat_den: jax.Array
    fixed: jax.Array
    sigma_fixed_mps: jax.Array
    scale_fixed_m: jax.Array


def pade_coefficients(order: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The [m/m+1] Padé approximant N(z)/D(z) of (1 + z)^(−5/6) at z = 0 (ascending powers, D(0) = 1).

    (1 + z)^(−5/6) = Σ c_k z^k, c_0 = 1, c_k = c_{k−1} (−5/6 − k + 1)/k; D solves
    Σ_{j=0}^{m+1} d_j c_{k−j} = 0 for k = m+1 … 2m+1, and n_k = Σ_{j≤k} d_j c_{k−j}
    (k ≤ m), in exact rational arithmetic. Order 2 gives Campbell's approximation
    (AIAA J. 24(1), 1986): N = 1 + (13/15) z + (91/720) z²,
    D = 1 + (17/10) z + (187/240) z² + (187/2592) z³.

    Args:
        order: m ≥ 1.

    Returns:
        (num (m+1,), den (m+2,)) as float64 NumPy arrays.
    """
    m = int(order)
    c = [Fraction(1)]
    for k in range(1, 2 * m + 2):
        c.append(c[-1] * (Fraction(-5, 6) - k + 1) / k)
    nd = m + 1
    # rows k = m+1 … 2m+1: Σ_{j=1}^{m+1} d_j c_{k−j} = −c_k  (Gauss–Jordan on Fractions)
    rows = [[c[k - j] if k - j >= 0 else Fraction(0) for j in range(1, nd + 1)] + [-c[k]]
            for k in range(m + 1, 2 * m + 2)]
    for col in range(nd):
        piv = next(r for r in range(col, nd) if rows[r][col] != 0)
        rows[col], rows[piv] = rows[piv], rows[col]
        rows[col] = [x / rows[col][col] for x in rows[col]]
        for r in range(nd):
            if r != col and rows[r][col] != 0:
                f = rows[r][col]
                rows[r] = [x - f * y for x, y in zip(rows[r], rows[col])]
    d = [Fraction(1)] + [rows[j][nd] for j in range(nd)]
    n = [sum((d[j] * c[k - j] for j in range(0, min(k, nd) + 1)), Fraction(0)) for k in range(m + 1)]
    return np.array([float(x) for x in n]), np.array([float(x) for x in d])


def _filters_of(model: str, pade_order: int):
    """(a, long_num, long_den, lat_num, lat_den) of a model (ascending powers of z = aL·s)."""
    if model == "dryden":
        return 1.0, np.array([math.sqrt(2.0)]), np.array([1.0, 1.0]), np.array([1.0, math.sqrt(3.0)]), \
            np.array([1.0, 2.0, 1.0])
    n, d = pade_coefficients(pade_order)
    lat_num = np.convolve([1.0, math.sqrt(8.0 / 3.0)], n)
    lat_den = np.convolve([1.0, 1.0], d)
    return VON_KARMAN_A, math.sqrt(2.0) * n, d, lat_num, lat_den


def turbulence_params(model: str = "dryden", severity: str = "moderate", *, W20_mps=None,
                      sigma_uvw_mps=None, scale_uvw_m=None, wingspan_m=F16_WINGSPAN_M,
                      pade_order: int = 2) -> TurbulenceParams:
    """Checked :class:`TurbulenceParams` (MIL-F-8785C / MIL-HDBK-1797 intensities and scale lengths).

    By default σ and L follow the altitude (module docstring): W20 and the
    probability-of-exceedance curve come from ``severity``. Giving both
    ``sigma_uvw_mps`` and ``scale_uvw_m`` fixes σ and L at every altitude.

    Args:
        model: "dryden" or "von_karman".
        severity: "light", "moderate" or "severe" (W20 = 15 / 30 / 45 kt;
            exceedance 1e-2 / 1e-3 / 1e-5).
        W20_mps: wind at 20 ft [m/s] (≥ 0), overriding the severity's.
        sigma_uvw_mps: fixed σ_u, σ_v, σ_w [m/s] (a scalar or 3 values ≥ 0).
        scale_uvw_m: fixed L_u, L_v, L_w [m] (a scalar or 3 values > 0).
        wingspan_m: wing span b [m] (> 0), default the F-16's 30 ft.
        pade_order: m of the von Kármán [m/m+1] Padé approximant (1 … 6); 2 is Campbell's
            (ignored for Dryden, whose filters are exact).

    Returns:
        :class:`TurbulenceParams`.

    Raises:
        ValueError: "turbulence.<field>: <value> is not ...; it must be ..." for a bad field.
    """
    if not isinstance(model, str) or model not in MODELS:
        raise ValueError(f"turbulence.model: {model!r} is not one of 'dryden', 'von_karman'")
    if not isinstance(severity, str) or severity not in SEVERITIES:
        raise ValueError(f"turbulence.severity: {severity!r} is not one of 'light', 'moderate', 'severe'")
    if isinstance(pade_order, bool) or not isinstance(pade_order, (int, np.integer)) or not 1 <= pade_order <= 6:
        raise ValueError(f"turbulence.pade_order: {pade_order!r} is not allowed; it must be an integer in 1 … 6")
    if W20_mps is None:
        W20_mps = W20_MPS[severity]
    _check_scalar("W20_mps", W20_mps, lambda v: v >= 0.0, "a finite number >= 0 m/s")
    _check_scalar("wingspan_m", wingspan_m, lambda v: v > 0.0, "a finite number > 0 m")
    if (sigma_uvw_mps is None) != (scale_uvw_m is None):
        missing = "scale_uvw_m" if scale_uvw_m is None else "sigma_uvw_mps"
        raise ValueError(f"turbulence.{missing}: None is not allowed when "
                         f"{'sigma_uvw_mps' if missing == 'scale_uvw_m' else 'scale_uvw_m'} is given; "
                         "give both (fixed σ and L) or neither (by altitude)")
    fixed = sigma_uvw_mps is not None
    sig3 = _three("sigma_uvw_mps", 0.0 if not fixed else sigma_uvw_mps, lambda v: v >= 0.0, ">= 0 m/s")
    len3 = _three("scale_uvw_m", 1.0 if not fixed else scale_uvw_m, lambda v: v > 0.0, "> 0 m")
    a, ln, ld, vn, vd = _filters_of(model, int(pade_order))
    return TurbulenceParams(
        W20_mps=_f64(W20_mps),
        sigma_alt_m=_f64(np.asarray(POE_ALT_FT) * FT_M),
        sigma_high_mps=_f64(np.asarray(POE_SIGMA_FTPS[EXCEEDANCE[severity]]) * FT_M),
        scale_high_m=_f64(SCALE_HIGH_M[model]),
        wingspan_m=_f64(wingspan_m),
        freq_scale=_f64(a),
        long_num=_f64(ln), long_den=_f64(ld), lat_num=_f64(vn), lat_den=_f64(vd),
        fixed=_f64(1.0 if fixed else 0.0),
        sigma_fixed_mps=_f64(sig3), scale_fixed_m=_f64(len3),
    )


def _as_float_array(value):
    """``value`` as a float64 NumPy array, or None when it is traced or not numbers."""
    v = concrete(value)
    try:
        return None if v is None else np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        return None


def _check_scalar(name, value, ok, allowed):
    v = _as_float_array(value)
    if v is None or v.ndim != 0 or not np.isfinite(v) or not ok(v):
        raise ValueError(f"turbulence.{name}: {_fmt(value)} is not allowed; it must be {allowed}")


def _three(name, value, ok, allowed):
    v = _as_float_array(value)
    if v is None or v.ndim > 1 or (v.ndim == 1 and v.shape[0] != 3) or not np.all(np.isfinite(v)) \
            or not np.all(ok(v)):
        raise ValueError(f"turbulence.{name}: {_fmt(value)} is not allowed; it must be a number or 3 numbers, "
                         f"finite and {allowed}")
    return np.broadcast_to(v, (3,)).copy()


def _check_params(params, where: str) -> None:
    if not isinstance(params, TurbulenceParams):
        raise ValueError(f"{where}: params must be a TurbulenceParams (see turbulence_params); "
                         f"got {type(params).__name__}")


# --- intensities and scale lengths ---------------------------------------------------------


def _low_altitude(h_ft, w20_mps):
    """(σ (3,) [m/s], L (3,) [m]) of the low-altitude forms at h [ft] (MIL-F-8785C Figs. 10, 11)."""
    g = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * w20_mps
    sigma_uv = sigma_w / g ** 0.4
    l_uv = h_ft / g ** 1.2 * FT_M
    return jnp.stack([sigma_uv, sigma_uv, sigma_w]), jnp.stack([l_uv, l_uv, h_ft * FT_M])


def turbulence_intensity(h_m, params: TurbulenceParams) -> tuple[jax.Array, jax.Array]:
    """Intensities (σ_u, σ_v, σ_w) [m/s] and scale lengths (L_u, L_v, L_w) [m] at altitude h.

    Low altitude (h < 1000 ft, h ≥ 10 ft held): L_w = h, L_u = L_v = h/(0.177 + 0.000823 h)^1.2,
    σ_w = 0.1 W20, σ_u = σ_v = σ_w/(0.177 + 0.000823 h)^0.4 (h in ft); medium/high
    altitude (h > 2000 ft): L = ``params.scale_high_m``, σ_u = σ_v = σ_w from the
    exceedance table (linear in altitude, ends held); in between, σ and L linear
    in h from their 1000 ft to their 2000 ft values. ``params.fixed`` = 1 returns
    the fixed values instead.

    Args:
        h_m: altitude (height above ground for the low-altitude forms) [m], scalar.
        params: :class:`TurbulenceParams`.

    Returns:
        (sigma_uvw_mps (3,), scale_uvw_m (3,)).
    """
    _check_params(params, "turbulence_intensity")
    h_ft = jnp.maximum(_f64(h_m) / FT_M, _MIN_HEIGHT_FT)
    sig_lo, len_lo = _low_altitude(jnp.minimum(h_ft, _LOW_MAX_FT), params.W20_mps)
    h_hi_m = jnp.maximum(h_ft, _HIGH_MIN_FT) * FT_M
    sig_hi = jnp.broadcast_to(interp1d(h_hi_m, params.sigma_alt_m, params.sigma_high_mps), (3,))
    len_hi = jnp.broadcast_to(params.scale_high_m, (3,))
    t = jnp.clip((h_ft - _LOW_MAX_FT) / (_HIGH_MIN_FT - _LOW_MAX_FT), 0.0, 1.0)
    sig = (1.0 - t) * sig_lo + t * sig_hi
    scale = (1.0 - t) * len_lo + t * len_hi
    use_fixed = params.fixed > 0.5
    return (jnp.where(use_fixed, params.sigma_fixed_mps, sig), jnp.where(use_fixed, params.scale_fixed_m, scale))


# --- spectra -------------------------------------------------------------------------------


def _check_channel(channel, where):
    if not isinstance(channel, str) or channel not in CHANNELS:
        raise ValueError(f"{where}: channel {channel!r} is not one of 'u', 'v', 'w', 'p', 'q', 'r'")


def turbulence_psd(channel: str, Omega_radpm, sigma_uvw_mps, scale_uvw_m, *, model: str = "dryden",
                   wingspan_m=F16_WINGSPAN_M) -> jax.Array:
    """One-sided spatial PSD Φ(Ω) of a turbulence channel, the MIL-F-8785C forms (module docstring table).

    ∫₀^∞ Φ dΩ = σ² for u, v, w (von Kármán: to 1e-5, a = 1.339 being rounded).

    Args:
        channel: "u", "v", "w" (units (m/s)²/(rad/m)) or "p", "q", "r" ((rad/s)²/(rad/m)).
        Omega_radpm: spatial frequency Ω ≥ 0 [rad/m], any shape.
        sigma_uvw_mps: (σ_u, σ_v, σ_w) [m/s].
        scale_uvw_m: (L_u, L_v, L_w) [m].
        model: "dryden" or "von_karman".
        wingspan_m: wing span b [m] (p, q, r).

    Returns:
        Φ(Ω), shape of ``Omega_radpm``.
    """
    _check_channel(channel, "turbulence_psd")
    if model not in MODELS:
        raise ValueError(f"turbulence_psd: model {model!r} is not one of 'dryden', 'von_karman'")
    om = _f64(Omega_radpm)
    sig, L, b = _f64(sigma_uvw_mps), _f64(scale_uvw_m), _f64(wingspan_m)

    def vel(i):
        x = L[i] * om
        if model == "dryden":
            if i == 0:
                return sig[0] ** 2 * 2.0 * L[0] / jnp.pi / (1.0 + x ** 2)
            return sig[i] ** 2 * L[i] / jnp.pi * (1.0 + 3.0 * x ** 2) / (1.0 + x ** 2) ** 2
        ax2 = (VON_KARMAN_A * x) ** 2
        if i == 0:
            return sig[0] ** 2 * 2.0 * L[0] / jnp.pi / (1.0 + ax2) ** (5.0 / 6.0)
        return sig[i] ** 2 * L[i] / jnp.pi * (1.0 + 8.0 / 3.0 * ax2) / (1.0 + ax2) ** (11.0 / 6.0)

    return _channel_psd(channel, om, vel, sig, L, b)


def _channel_psd(channel, om, vel, sig, L, b):
    if channel in ("u", "v", "w"):
        return vel("uvw".index(channel))
    if channel == "p":
        return sig[2] ** 2 * 0.8 / L[2] * (jnp.pi * L[2] / (4.0 * b)) ** (1.0 / 3.0) / (1.0 + (4.0 * b * om / jnp.pi) ** 2)
    if channel == "q":
        return om ** 2 / (1.0 + (4.0 * b * om / jnp.pi) ** 2) * vel(2)
    return om ** 2 / (1.0 + (3.0 * b * om / jnp.pi) ** 2) * vel(1)


def turbulence_psd_temporal(channel: str, omega_radps, V_mps, sigma_uvw_mps, scale_uvw_m, *,
                            model: str = "dryden", wingspan_m=F16_WINGSPAN_M) -> jax.Array:
    """One-sided temporal PSD Φ_t(ω) = Φ(ω/V)/V of a channel heard at airspeed V (∫₀^∞ Φ_t dω = ∫₀^∞ Φ dΩ).

    Args:
        channel, sigma_uvw_mps, scale_uvw_m, model, wingspan_m: as :func:`turbulence_psd`.
        omega_radps: circular frequency ω ≥ 0 [rad/s].
        V_mps: true airspeed [m/s] (> 0).

    Returns:
        Φ_t(ω) [(m/s)²/(rad/s)] or [(rad/s)²/(rad/s)].
    """
    v = _f64(V_mps)
    return turbulence_psd(channel, _f64(omega_radps) / v, sigma_uvw_mps, scale_uvw_m, model=model,
                          wingspan_m=wingspan_m) / v


def _poly(coeffs, z):
    """Σ c_i z^i (ascending powers) by Horner."""
    c = coeffs.astype(z.dtype)
    out = jnp.zeros_like(z) + c[-1]
    for i in range(c.shape[0] - 2, -1, -1):
        out = out * z + c[i]
    return out


def filter_psd(channel: str, Omega_radpm, sigma_uvw_mps, scale_uvw_m, params: TurbulenceParams) -> jax.Array:
    """One-sided spatial PSD of what :func:`turbulence_step` generates (the realised rational filters).

    Φ(Ω) = σ² L |Ĝ(j aLΩ)|² / π for u, v, w with Ĝ from ``params`` (Dryden: the
    exact forms; von Kármán: the Padé approximation), and p, q, r as in
    :func:`turbulence_psd` built on these u, v, w spectra.

    Args:
        channel, Omega_radpm, sigma_uvw_mps, scale_uvw_m: as :func:`turbulence_psd`.
        params: :class:`TurbulenceParams` (its filters and wing span).

    Returns:
        Φ(Ω), shape of ``Omega_radpm``.
    """
    _check_channel(channel, "filter_psd")
    _check_params(params, "filter_psd")
    om = _f64(Omega_radpm)
    sig, L, b = _f64(sigma_uvw_mps), _f64(scale_uvw_m), params.wingspan_m
    a = params.freq_scale

    def vel(i):
        num, den = (params.long_num, params.long_den) if i == 0 else (params.lat_num, params.lat_den)
        z = jnp.asarray(a * L[i] * om, dtype=jnp.complex128) * 1j
        g2 = jnp.abs(_poly(num, z) / _poly(den, z)) ** 2
        return sig[i] ** 2 * L[i] * g2 / jnp.pi

    return _channel_psd(channel, om, vel, sig, L, b)


# --- state-space realisation and exact discretisation --------------------------------------


class TurbulenceState(NamedTuple):
    """Shaping-filter states (dimensionless, unit-intensity driven) of one draw.

    Attributes:
        x_u: (n_u,) longitudinal filter.
        x_v: (n_v + 1,) lateral filter, then the r_g lag.
        x_w: (n_w + 1,) vertical filter, then the q_g lag.
        x_p: (1,) roll-rate filter.
    """

    x_u: jax.Array
    x_v: jax.Array
    x_w: jax.Array
    x_p: jax.Array


class TurbulenceFilters(NamedTuple):
    """The exact discrete filters of one step (:func:`discretize_turbulence`): x⁺ = Φ x + S z, y = C x.

    Attributes:
        phi_u, phi_v, phi_w, phi_p: transition matrices Φ = e^{AΔ}.
        sq_u, sq_v, sq_w, sq_p: lower-triangular S, S Sᵀ = ∫₀^Δ e^{Aτ}BBᵀe^{Aᵀτ}dτ.
        out_u: (1, n_u) u_g [m/s]; out_v: (2, n_v+1) (v_g [m/s], r_g [rad/s]);
        out_w: (2, n_w+1) (w_g [m/s], q_g [rad/s]); out_p: (1, 1) p_g [rad/s].
    """

    phi_u: jax.Array
    sq_u: jax.Array
    phi_v: jax.Array
    sq_v: jax.Array
    phi_w: jax.Array
    sq_w: jax.Array
    phi_p: jax.Array
    sq_p: jax.Array
    out_u: jax.Array
    out_v: jax.Array
    out_w: jax.Array
    out_p: jax.Array


def _companion(num, den):
    """(A, B, C) of N(z)/D(z) (ascending powers, deg N < deg D): controllable canonical form."""
    n = den.shape[0] - 1
    lead = den[-1]
    a = jnp.zeros((n, n), dtype=jnp.float64)
    if n > 1:
        a = a.at[jnp.arange(n - 1), jnp.arange(1, n)].set(1.0)
    a = a.at[n - 1, :].set(-den[:n] / lead)
    b = jnp.zeros((n,), dtype=jnp.float64).at[n - 1].set(1.0)
    c = jnp.zeros((n,), dtype=jnp.float64).at[: num.shape[0]].set(num / lead)
    return a, b, c


def _with_lag(a, b, c, tau):
    """Append the lag state ż = (c·x − z)/τ to (A, B): the gradient filter s/(1 + τs) reads c·x − z."""
    n = a.shape[0]
    big = jnp.zeros((n + 1, n + 1), dtype=jnp.float64)
    big = big.at[:n, :n].set(a).at[n, :n].set(c / tau).at[n, n].set(-1.0 / tau)
    return big, jnp.concatenate([b, jnp.zeros((1,), dtype=jnp.float64)])


def _mm(a, b):
    """A B summed in a fixed order, element by element: no dot kernel, so the same bits in any program."""
    out = a[:, 0:1] * b[0:1, :]
    for k in range(1, a.shape[1]):
        out = out + a[:, k:k + 1] * b[k:k + 1, :]
    return out


def _expm(m):
    """e^M by scaling and squaring: Taylor degree 12 of M/2^s with ‖M/2^s‖₁ ≤ 1/8 (truncation < 1e-21), squared s times.

    The s squarings are a ``lax.fori_loop`` of traced length (a while loop): ``vmap`` and
    forward-mode differentiation (``jax.jvp``, ``jax.jacfwd``) work, reverse mode does not
    (as with the ``"while"`` adjoint of :mod:`jaxnav.math.integrate.rk45`).
    """
    n = m.shape[0]
    eye = jnp.eye(n, dtype=jnp.float64)
    norm = jnp.max(jnp.sum(jnp.abs(m), axis=0))
    _, s = jnp.frexp(jax.lax.stop_gradient(norm) * 8.0)  # norm · 8 < 2^s, exactly
    s = jnp.maximum(s, 0)
    x = jnp.ldexp(m, -s)  # exact scaling by 2^−s
    # Horner: e = I + x/j (I + x/(j+1) (…)), j = 12 … 1
    e = jax.lax.fori_loop(0, 12, lambda i, e: eye + _mm(x, e) / (12.0 - i), eye)
    return jax.lax.fori_loop(0, s, lambda _, a: _mm(a, a), e)


def _van_loan(a, b, delta):
    """(Φ, Q) of x' = A x + B w (unit-intensity w) over Δ: exp([[−A, BBᵀ], [0, Aᵀ]]Δ) (Van Loan 1978)."""
    n = a.shape[0]
    bb = jnp.outer(b, b)
    m = jnp.block([[-a, bb], [jnp.zeros((n, n), dtype=jnp.float64), a.T]]) * delta
    e = _expm(m)
    phi = e[n:, n:].T
    q = _mm(phi, e[:n, n:])
    return phi, 0.5 * (q + q.T)


def _chol_psd(q):
    """Lower-triangular S with S Sᵀ = Q for a symmetric positive semi-definite Q (zero pivots kept at 0)."""
    n = q.shape[0]
    s = [[None] * n for _ in range(n)]
    for j in range(n):
        d = q[j, j]
        for k in range(j):
            d = d - s[j][k] ** 2
        pos = d > 0.0
        sjj = jnp.sqrt(jnp.where(pos, d, 1.0))
        s[j][j] = jnp.where(pos, sjj, 0.0)
        for i in range(j + 1, n):
            e = q[i, j]
            for k in range(j):
                e = e - s[i][k] * s[j][k]
            s[i][j] = jnp.where(pos, e / sjj, 0.0)
    zero = jnp.zeros((), dtype=jnp.float64)
    return jnp.stack([jnp.stack([s[i][j] if j <= i else zero for j in range(n)]) for i in range(n)])


def _lyapunov(a, b):
    """Stationary covariance P∞ = ∫₀^∞ e^{Aτ}BBᵀe^{Aᵀτ}dτ of x' = A x + B w (A P + P Aᵀ + B Bᵀ = 0).

    By doubling: Q(2Δ) = Q(Δ) + Φ(Δ) Q(Δ) Φ(Δ)ᵀ from Q(1) (:func:`_van_loan`), 10 times, to Δ = 1024
    normalised lengths, where e^{AΔ} is below 1e-400 for every filter here (slowest pole −1).
    """
    def double(_, pq):
        phi, q = pq
        return _mm(phi, phi), q + _mm(_mm(phi, q), phi.T)

    _, q = jax.lax.fori_loop(0, 10, double, _van_loan(a, b, 1.0))
    return 0.5 * (q + q.T)


def _blocks(sigma, scale, params):
    """Continuous blocks: ((A, B), per-block Δ-per-metre factor, output matrix) for u, v+r, w+q, p."""
    a = params.freq_scale
    b_span = params.wingspan_m
    au, bu, cu = _companion(params.long_num, params.long_den)
    av, bv, cv = _companion(params.lat_num, params.lat_den)
    aw, bw, cw = av, bv, cv
    tau_r = 3.0 * b_span / jnp.pi / (a * scale[1])
    tau_q = 4.0 * b_span / jnp.pi / (a * scale[2])
    avr, bvr = _with_lag(av, bv, cv, tau_r)
    awq, bwq = _with_lag(aw, bw, cw, tau_q)
    g = sigma / jnp.sqrt(a)
    one = jnp.ones((1,), dtype=jnp.float64)
    zero = jnp.zeros((1,), dtype=jnp.float64)
    out_u = (g[0] * cu)[None, :]
    out_v = jnp.stack([g[1] * jnp.concatenate([cv, zero]),
                       -g[1] * jnp.pi / (3.0 * b_span) * jnp.concatenate([cv, -one])])
    out_w = jnp.stack([g[2] * jnp.concatenate([cw, zero]),
                       g[2] * jnp.pi / (4.0 * b_span) * jnp.concatenate([cw, -one])])
    # p: unit-variance first-order filter over the correlation distance 4b/π, gain σ_p
    sigma_p = sigma[2] * jnp.sqrt(0.1 * jnp.pi ** 2 / (b_span * scale[2])
                                  * (jnp.pi * scale[2] / (4.0 * b_span)) ** (1.0 / 3.0))
    ap = -jnp.ones((1, 1), dtype=jnp.float64)
    bp = jnp.sqrt(2.0) * one
    out_p = (sigma_p * one)[None, :]
    per_m = jnp.stack([1.0 / (a * scale[0]), 1.0 / (a * scale[1]), 1.0 / (a * scale[2]),
                       jnp.pi / (4.0 * b_span)])
    return ((au, bu), (avr, bvr), (awq, bwq), (ap, bp)), per_m, (out_u, out_v, out_w, out_p)


def _check_step_inputs(where, V_mps, dt_s, h_m=None):
    _check_where(where, "V_mps", V_mps, lambda v: v >= 0.0, "finite and >= 0 m/s (true airspeed)")
    _check_where(where, "dt_s", dt_s, lambda v: v > 0.0, "finite and > 0 s")
    if h_m is not None:
        _check_where(where, "h_m", h_m, lambda v: np.isfinite(v), "finite")


def discretize_turbulence(V_mps, h_m, params: TurbulenceParams, dt_s) -> TurbulenceFilters:
    """The exact discrete shaping filters of one step of dt at airspeed V and altitude h.

    Each block x' = A x + B w (in its normalised distance) is sampled over the
    distance flown, Δ = V dt/(aL) (p: V dt π/(4b)): Φ = e^{AΔ},
    Q = ∫₀^Δ e^{Aτ}BBᵀe^{Aᵀτ}dτ from exp([[−A, BBᵀ], [0, Aᵀ]]Δ) = [[·, Φ⁻¹Q], [0, Φᵀ]]
    (C. F. Van Loan, "Computing integrals involving the matrix exponential",
    IEEE Trans. Autom. Control 23(3), 1978), S = chol(Q). Differentiable in
    forward mode (``jax.jvp``, ``jax.jacfwd``); the matrix exponential squares a
    traced number of times, so reverse mode is not supported.

    Args:
        V_mps: true airspeed [m/s] (≥ 0), scalar.
        h_m: altitude [m], scalar.
        params: :class:`TurbulenceParams`.
        dt_s: step [s] (> 0).

    Returns:
        :class:`TurbulenceFilters`.
    """
    _check_params(params, "discretize_turbulence")
    _check_step_inputs("discretize_turbulence", V_mps, dt_s, h_m)
    sigma, scale = turbulence_intensity(h_m, params)
    blocks, per_m, outs = _blocks(sigma, scale, params)
    dist = _f64(V_mps) * _f64(dt_s)
    disc = [_van_loan(a, b, dist * per_m[i]) for i, (a, b) in enumerate(blocks)]
    (pu, qu), (pv, qv), (pw, qw), (pp, qp) = disc
    return TurbulenceFilters(pu, _chol_psd(qu), pv, _chol_psd(qv), pw, _chol_psd(qw), pp, _chol_psd(qp), *outs)


def draw_turbulence_key(master_key, draw_index) -> jax.Array:
    """The turbulence key of draw i: fold_in(fold_in(master, i), DRAW_TURBULENCE)."""
    return jax.random.fold_in(streams.draw_key(master_key, draw_index), streams.DRAW_TURBULENCE)


def turbulence_noise_keys(key) -> streams.NoiseKeys:
    """``streams.noise_keys(key, "TURB_NOISE")`` (entry s = fold_in(key, s)), folded in one vmap (one hash to compile).

    Args:
        key: the draw's turbulence key (:func:`draw_turbulence_key`); a
            ``NoiseKeys`` is returned as it is.

    Returns:
        :class:`jaxnav.streams.NoiseKeys` of the TURB_NOISE streams.
    """
    if isinstance(key, streams.NoiseKeys):
        return key
    n_streams = 1 + max(streams.LEVELS["TURB_NOISE"].values())
    return streams.NoiseKeys(jax.vmap(lambda sid: jax.random.fold_in(key, sid))(jnp.arange(n_streams)))


def _matvec(m, x):
    """M x summed in a fixed order, element by element (the same bits at any batch size)."""
    out = m[:, 0] * x[0]
    for j in range(1, x.shape[0]):
        out = out + m[:, j] * x[j]
    return out


def init_turbulence_state(key, h_m, params: TurbulenceParams, *, stationary: bool = True) -> TurbulenceState:
    """Initial filter states: a draw from the stationary distribution (or zeros).

    x₀ = S∞ z, S∞ S∞ᵀ = P∞ solving A P∞ + P∞ Aᵀ + B Bᵀ = 0, z the entries of counter
    sample 0 of stream TURB_NOISE_INIT (the u, v + r, w + q and p states, in that
    order), so the turbulence starts in its steady state at altitude h.

    Args:
        key: the draw's turbulence key (:func:`draw_turbulence_key`) or its
            ``streams.noise_keys(key, "TURB_NOISE")``.
        h_m: altitude [m] (sets the scale lengths of the q, r lags).
        params: :class:`TurbulenceParams`.
        stationary: False starts every filter at zero (static).

    Returns:
        :class:`TurbulenceState`.
    """
    _check_params(params, "init_turbulence_state")
    sigma, scale = turbulence_intensity(h_m, params)
    blocks, _, _ = _blocks(sigma, scale, params)
    sizes = [a.shape[0] for a, _ in blocks]
    if not stationary:
        return TurbulenceState(*(jnp.zeros((n,), dtype=jnp.float64) for n in sizes))
    z = streams.counter_normal(key, streams.TURB_NOISE_INIT, 0, (sum(sizes),))
    xs, start = [], 0
    for (a, b), n in zip(blocks, sizes):
        xs.append(_matvec(_chol_psd(_lyapunov(a, b)), z[start:start + n]))
        start += n
    return TurbulenceState(*xs)


def turbulence_output(state: TurbulenceState, filters: TurbulenceFilters) -> tuple[jax.Array, jax.Array]:
    """Gust velocities (u_g, v_g, w_g) [m/s] and rates (p_g, q_g, r_g) [rad/s] of the current state."""
    u = _matvec(filters.out_u, state.x_u)
    v = _matvec(filters.out_v, state.x_v)
    w = _matvec(filters.out_w, state.x_w)
    p = _matvec(filters.out_p, state.x_p)
    return jnp.stack([u[0], v[0], w[0]]), jnp.stack([p[0], w[1], v[1]])


def turbulence_output_at(state: TurbulenceState, h_m, params: TurbulenceParams) -> tuple[jax.Array, jax.Array]:
    """Gust velocities and rates of a state at altitude h: y = C(h) x without discretising a step.

    The output matrices C depend on σ(h), L(h) and the span only (not on V or
    dt), so this equals ``turbulence_output(state, discretize_turbulence(V, h, params, dt))``
    for any V, dt, at the cost of the output matrices alone.

    Args:
        state: :class:`TurbulenceState`.
        h_m: altitude [m] (height above ground for the low-altitude forms), scalar.
        params: :class:`TurbulenceParams`.

    Returns:
        (gust velocity (u_g, v_g, w_g) (3,) [m/s], gust rates (p_g, q_g, r_g) (3,) [rad/s]).
    """
    _check_params(params, "turbulence_output_at")
    sigma, scale = turbulence_intensity(h_m, params)
    _, _, (out_u, out_v, out_w, out_p) = _blocks(sigma, scale, params)
    zero = jnp.zeros((1, 1), dtype=jnp.float64)
    f = TurbulenceFilters(zero, zero, zero, zero, zero, zero, zero, zero, out_u, out_v, out_w, out_p)
    return turbulence_output(state, f)


def _noise(key, k, state: TurbulenceState):
    """The counter samples k of the TURB_NOISE_U … R streams, streams of one shape drawn in one vmap."""
    nu, nv, nw = state.x_u.shape[0], state.x_v.shape[0] - 1, state.x_w.shape[0] - 1
    wanted = {streams.TURB_NOISE_U: nu, streams.TURB_NOISE_V: nv, streams.TURB_NOISE_W: nw,
              streams.TURB_NOISE_P: 1, streams.TURB_NOISE_Q: 1, streams.TURB_NOISE_R: 1}
    by_size: dict[int, list[int]] = {}
    for sid, size in wanted.items():
        by_size.setdefault(size, []).append(sid)
    z = {}
    for size, sids in by_size.items():
        draws = jax.vmap(lambda sid, size=size: streams.counter_normal(key, sid, k, (size,)))(jnp.asarray(sids))
        z.update({sid: draws[i] for i, sid in enumerate(sids)})
    return (z[streams.TURB_NOISE_U],
            jnp.concatenate([z[streams.TURB_NOISE_V], z[streams.TURB_NOISE_R]]),
            jnp.concatenate([z[streams.TURB_NOISE_W], z[streams.TURB_NOISE_Q]]),
            z[streams.TURB_NOISE_P])


def _advance_with(state, noise, f: TurbulenceFilters) -> TurbulenceState:
    zu, zv, zw, zp = noise
    return TurbulenceState(_matvec(f.phi_u, state.x_u) + _matvec(f.sq_u, zu),
                           _matvec(f.phi_v, state.x_v) + _matvec(f.sq_v, zv),
                           _matvec(f.phi_w, state.x_w) + _matvec(f.sq_w, zw),
                           _matvec(f.phi_p, state.x_p) + _matvec(f.sq_p, zp))


def turbulence_advance(state: TurbulenceState, key, k, filters: TurbulenceFilters) -> TurbulenceState:
    """x_{k+1} = Φ x_k + S z_k, z_k the counter samples k of the TURB_NOISE_U … R streams."""
    return _advance_with(state, _noise(key, k, state), filters)


def turbulence_step(state: TurbulenceState, key, k, V_mps, h_m, params: TurbulenceParams, dt_s):
    """One scan-able step of the continuous turbulence: the gusts at step k, and the state at k + 1.

    (vel_k, rate_k) = C(V, h) x_k; x_{k+1} = Φ(V, h, dt) x_k + S(V, h, dt) z_k
    (:func:`discretize_turbulence`, :func:`turbulence_output`, :func:`turbulence_advance`).

    Args:
        state: :class:`TurbulenceState` at step k.
        key: the draw's turbulence key or its ``noise_keys(key, "TURB_NOISE")``.
        k: step counter (int, may be traced).
        V_mps: true airspeed [m/s] (≥ 0).
        h_m: altitude [m].
        params: :class:`TurbulenceParams`.
        dt_s: step [s] (> 0).

    Returns:
        (state at k + 1, gust velocity (u_g, v_g, w_g) (3,) [m/s] in turbulence axes,
        gust rates (p_g, q_g, r_g) (3,) [rad/s]).
    """
    filters = discretize_turbulence(V_mps, h_m, params, dt_s)
    vel, rate = turbulence_output(state, filters)
    return turbulence_advance(state, key, k, filters), vel, rate


def turbulence_series(key, n_steps: int, V_mps, h_m, params: TurbulenceParams, dt_s, state=None, filters=None):
    """``n_steps`` steps of :func:`turbulence_step` from step 0 (a ``lax.scan``).

    With scalar V and h the filters are discretised once and the noise of all
    steps is drawn at once (the same counter samples, so the same numbers as
    stepping); with (n_steps,) arrays each step is :func:`turbulence_step`.

    Args:
        key: the draw's turbulence key or its ``noise_keys(key, "TURB_NOISE")``.
        n_steps: number of steps (static int ≥ 1).
        V_mps: true airspeed [m/s], scalar or (n_steps,).
        h_m: altitude [m], scalar or (n_steps,).
        params: :class:`TurbulenceParams`.
        dt_s: step [s].
        state: initial :class:`TurbulenceState`; default the stationary draw of
            :func:`init_turbulence_state` at h[0].
        filters: the :class:`TurbulenceFilters` of :func:`discretize_turbulence` for
            constant V, h and dt, used as they are (scalar V and h only).

    Returns:
        (final state, velocities (n_steps, 3) [m/s], rates (n_steps, 3) [rad/s]).
    """
    _check_params(params, "turbulence_series")
    n = int(n_steps)
    if n < 1:
        raise ValueError(f"turbulence_series: n_steps {n_steps!r} is not allowed; it must be >= 1")
    v, h = _f64(V_mps), _f64(h_m)
    for name, x in (("V_mps", v), ("h_m", h)):
        if x.shape not in ((), (n,)):
            raise ValueError(f"turbulence_series: {name} shape {tuple(x.shape)} is not allowed; "
                             f"it must be () or ({n},)")
    _check_step_inputs("turbulence_series", v, dt_s, h)
    key = turbulence_noise_keys(key)
    if state is None:
        state = init_turbulence_state(key, h if h.ndim == 0 else h[0], params)
    ks = jnp.arange(n)
    if filters is not None and (v.ndim or h.ndim):
        raise ValueError("turbulence_series: filters are those of a constant V and h; V_mps and h_m must be scalars")
    if v.ndim == 0 and h.ndim == 0:
        if filters is None:
            filters = discretize_turbulence(v, h, params, dt_s)
        noise = jax.vmap(lambda k: _noise(key, k, state))(ks)

        def body(x, z):
            vel, rate = turbulence_output(x, filters)
            return _advance_with(x, z, filters), (vel, rate)

        final, (vel, rate) = jax.lax.scan(body, state, noise)
    else:
        vs, hs = jnp.broadcast_to(v, (n,)), jnp.broadcast_to(h, (n,))

        def body(x, inp):
            k, vk, hk = inp
            x, vel, rate = turbulence_step(x, key, k, vk, hk, params, dt_s)
            return x, (vel, rate)

        final, (vel, rate) = jax.lax.scan(body, state, (ks, vs, hs))
    return final, vel, rate
