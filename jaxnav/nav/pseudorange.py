"""Simulated GPS pseudoranges and the iterative least-squares position and clock fix.

Measurement model (Misra & Enge, *Global Positioning System: Signals,
Measurements, and Performance*, 2nd ed. 2006, §6.1; Kaplan & Hegarty,
*Understanding GPS: Principles and Applications*, 2nd ed. 2006, §7.1):

    ρ_i = |r_sat,i − r_rx| + b + e_i + ε_i,   b = c·δt_rx,  ε_i ~ N(0, σ_i²)

with r_sat,i the satellite position at the transmission time, expressed in
the ECEF frame of the reception time, b the receiver clock bias in range
units, e_i an optional correlated range error (an SA-like first-order
Gauss–Markov process per satellite, :func:`range_error_step`) and ε_i white
noise. Satellite clock, ionosphere and troposphere errors are taken as
corrected (or lumped into e_i).

Earth rotation during signal transit (IS-GPS-200, §20.3.3.4.3.4) **is
modelled** by :func:`simulate_pseudoranges` when ``sagnac=True``: the
satellite position computed at the transmission time t_rx − τ in the ECEF
frame of that time is rotated about the z axis by the angle Ω̇_e τ the earth
turns during the transit time τ,

    r_sat(rx frame) = R_z(Ω̇_e τ) r_sat(tx frame),
    R_z(θ) = [[cos θ, sin θ, 0], [−sin θ, cos θ, 0], [0, 0, 1]],

and τ solves τ = |r_sat(t_rx − τ, rotated) − r_rx| / c by a fixed number of
fixed-point iterations (:data:`LIGHT_TIME_ITERATIONS`; each divides the error
by about |ṙ|/c ≈ 1e-5, so 3 reach float64 round-off). The rotated satellite
positions are returned with the ranges: they are what a receiver that applies
the same correction uses in :func:`ls_fix`, so the fix sees no Sagnac error.
With ``sagnac=False`` (and ``light_time=False``) the satellites are taken at
the reception time in one frame, the geometry of :func:`jaxnav.nav.gps.dop`.

Everything is written with fixed shapes: n_sat satellites always, with a
boolean ``mask`` of those that are used (visible), so the functions go
through ``jit``, ``vmap`` and ``grad``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav.math import earth
from jaxnav.nav import gps
from jaxnav._config import f64 as _f

__all__ = [
    "C_MPS",
    "LIGHT_TIME_ITERATIONS",
    "Pseudoranges",
    "LsFix",
    "rotate_earth_z",
    "pseudoranges",
    "simulate_pseudoranges",
    "range_error_step",
    "ls_fix",
]

C_MPS = 299792458.0
"""Speed of light in vacuum c [m/s] (IS-GPS-200 §20.3.4.3, exact SI value)."""
LIGHT_TIME_ITERATIONS = 3
"""Fixed-point iterations on the transit time τ (module docstring)."""

_F = jnp.float64


def _check_shape(name: str, x, shape: tuple) -> None:
    got = np.shape(x)
    if len(got) != len(shape) or any(s is not None and g != s for g, s in zip(got, shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise ValueError(f"{name} must have shape {want}; got shape {got}")


class Pseudoranges(NamedTuple):
    """Simulated pseudorange measurements of one epoch (fixed size n_sat).

    Attributes:
        rho_m: (n_sat,) pseudoranges ρ_i [m] (defined for every satellite;
            use only those with ``mask``).
        range_m: (n_sat,) geometric ranges |r_sat,i − r_rx| [m].
        sat_ecef_m: (n_sat, 3) satellite positions at transmission time in
            the ECEF frame of the reception time [m].
        mask: (n_sat,) bool, satellite above the elevation mask (visible).
        transit_s: (n_sat,) signal transit time τ_i [s] (0 without light time).
    """

    rho_m: jax.Array
    range_m: jax.Array
    sat_ecef_m: jax.Array
    mask: jax.Array
    transit_s: jax.Array


class LsFix(NamedTuple):
    """Result of :func:`ls_fix`.

    Attributes:
        pos_ecef_m: (3,) estimated receiver ECEF position [m].
        clock_bias_m: () estimated receiver clock bias b = c·δt [m].
        residuals_m: (n_sat,) post-fit residuals ρ_i − (|r_sat,i − r̂| + b̂) [m],
            0 where ``mask`` is False.
        geometry: (n_sat, 4) geometry matrix G at the fix, rows
            (−u_iᵀ, 1) with u_i the ECEF unit vector receiver → satellite i;
            rows of unused satellites are 0.
        cov_ecef: (4, 4) (Gᵀ W G)⁻¹ in ECEF position and clock [m²] per unit
            weight; with weights w_i = 1/σ_i² it is the fix covariance.
        dop: :class:`jaxnav.nav.gps.DilutionOfPrecision` from the unweighted
            geometry at the fix, position block rotated to NED at the fix.
        n_used: () int32, number of satellites used.
    """

    pos_ecef_m: jax.Array
    clock_bias_m: jax.Array
    residuals_m: jax.Array
    geometry: jax.Array
    cov_ecef: jax.Array
    dop: gps.DilutionOfPrecision
    n_used: jax.Array


def rotate_earth_z(r_ecef_m, angle_rad) -> jax.Array:
    """Coordinates of a fixed inertial point after the ECEF frame turned by θ about z.

        r' = R_z(θ) r,  R_z(θ) = [[cos θ, sin θ, 0], [−sin θ, cos θ, 0], [0, 0, 1]]

    With θ = Ω̇_e τ this is the earth-rotation correction of IS-GPS-200
    §20.3.3.4.3.4 (also Misra & Enge 2nd ed. §4.2; Kaplan & Hegarty 2nd ed.
    §2.2.4).

    Args:
        r_ecef_m: (..., 3) ECEF positions [m].
        angle_rad: (...) or scalar rotation angle θ [rad].

    Returns:
        (..., 3) rotated positions [m].

    Raises:
        ValueError: if the last axis of ``r_ecef_m`` is not 3.
    """
    shape = np.shape(r_ecef_m)
    if len(shape) == 0 or shape[-1] != 3:
        raise ValueError(f"r_ecef_m must have a last axis of length 3; got shape {shape}")
    r = _f(r_ecef_m)
    th = _f(angle_rad)
    c, s = jnp.cos(th), jnp.sin(th)
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    return jnp.stack([c * x + s * y, -s * x + c * y, z + 0.0 * th], axis=-1)


def pseudoranges(sat_ecef_m, rx_ecef_m, clock_bias_m, noise_m=0.0, range_error_m=0.0) -> jax.Array:
    """Pseudoranges ρ_i = |r_sat,i − r_rx| + b + e_i + ε_i (Misra & Enge 2nd ed. §6.1, eq. 6.1).

    Args:
        sat_ecef_m: (n_sat, 3) satellite positions [m] (already in the
            reception-time ECEF frame).
        rx_ecef_m: (3,) receiver position [m].
        clock_bias_m: () receiver clock bias b = c·δt_rx [m].
        noise_m: (n_sat,) or scalar white error ε_i [m].
        range_error_m: (n_sat,) or scalar correlated error e_i [m].

    Returns:
        (n_sat,) pseudoranges [m].

    Raises:
        ValueError: on wrong shapes.
    """
    _check_shape("sat_ecef_m", sat_ecef_m, (None, 3))
    _check_shape("rx_ecef_m", rx_ecef_m, (3,))
    _check_shape("clock_bias_m", clock_bias_m, ())
    rng = jnp.linalg.norm(_f(sat_ecef_m) - _f(rx_ecef_m), axis=-1)
    return rng + _f(clock_bias_m) + _f(range_error_m) + _f(noise_m)


def simulate_pseudoranges(
    almanac: gps.Almanac,
    t_rx_s,
    rx_ecef_m,
    clock_bias_m,
    key,
    *,
    noise_sigma_m=1.0,
    mask_rad=0.0872664625997165,
    range_error_m=0.0,
    light_time: bool = True,
    sagnac: bool = True,
) -> Pseudoranges:
    """Pseudoranges of all almanac satellites at reception time t_rx, with the visible mask.

        τ⁰ = 0 (or 0.07 s with ``light_time``),  j = 1 … :data:`LIGHT_TIME_ITERATIONS`:
        r_i = R_z(Ω̇_e τ_i) r_sat,i(t_rx − τ_i)          (IS-GPS-200 Table 20-IV, §20.3.3.4.3.4)
        τ_i ← |r_i − r_rx| / c
        ρ_i = |r_i − r_rx| + b + e_i + σ_i z_i,  z ~ N(0, I)   (Misra & Enge 2nd ed. §6.1)
        mask_i = elevation_i > mask_rad                    (:func:`jaxnav.nav.gps.visible`)

    Satellite positions from :func:`jaxnav.nav.gps.satellite_positions_ecef_m`;
    Ω̇_e = :data:`jaxnav.nav.gps.OMEGA_E_DOT_RADPS`; the receiver's geodetic
    latitude and longitude for the elevation come from
    :func:`jaxnav.math.earth.ecef_to_geodetic`. Without ``light_time`` the
    satellites are taken at t_rx (the geometry of :func:`jaxnav.nav.gps.dop`
    when ``sagnac=False`` too; with ``sagnac`` they are rotated by
    Ω̇_e |r_sat − r_rx| / c); ``sagnac=False`` leaves out the rotation only.

    Args:
        almanac: :class:`jaxnav.nav.gps.Almanac` of n_sat satellites.
        t_rx_s: reception time [s of GPS week] (scalar).
        rx_ecef_m: (3,) true receiver position [m].
        clock_bias_m: () true receiver clock bias b = c·δt_rx [m].
        key: JAX PRNG key of the white noise.
        noise_sigma_m: scalar or (n_sat,) σ_i of the white error [m] (≥ 0).
        mask_rad: elevation mask [rad] (default 5°).
        range_error_m: scalar or (n_sat,) correlated error e_i [m]
            (e.g. the state of :func:`range_error_step`).
        light_time: static; iterate the transit time.
        sagnac: static; apply the earth-rotation correction.

    Returns:
        :class:`Pseudoranges`.

    Raises:
        ValueError: on wrong shapes, a bad almanac or a concrete negative σ.
    """
    _check_shape("rx_ecef_m", rx_ecef_m, (3,))
    _check_shape("clock_bias_m", clock_bias_m, ())
    if not isinstance(light_time, bool) or not isinstance(sagnac, bool):
        raise ValueError(f"light_time and sagnac must be bools; got {light_time!r}, {sagnac!r}")
    n_sat = int(np.shape(almanac.prn)[0]) if isinstance(almanac, gps.Almanac) else None
    if n_sat is None:
        raise ValueError(f"almanac must be a jaxnav.nav.gps.Almanac; got {type(almanac).__name__}")
    sig_shape = np.shape(noise_sigma_m)
    if sig_shape not in ((), (n_sat,)):
        raise ValueError(f"noise_sigma_m must be a scalar or shape ({n_sat},); got shape {sig_shape}")
    try:
        sig_c = np.asarray(noise_sigma_m)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        sig_c = None
    if sig_c is not None and not np.all(np.isfinite(sig_c) & (sig_c >= 0.0)):
        raise ValueError(f"noise_sigma_m must be finite and >= 0 m; got {sig_c.tolist()!r}")
    rx = _f(rx_ecef_m)
    t = _f(t_rx_s)

    idx = jnp.arange(n_sat)

    def sats_at(tau):
        # satellite i at its own transmission time t_rx − τ_i (row i of the i-th evaluation)
        pos = jax.vmap(lambda ti: gps.satellite_positions_ecef_m(almanac, t - ti))(tau)[idx, idx]
        return rotate_earth_z(pos, gps.OMEGA_E_DOT_RADPS * tau) if sagnac else pos

    if light_time:
        tau = jnp.full((n_sat,), 0.07, dtype=_F)
        for _ in range(LIGHT_TIME_ITERATIONS):
            tau = jnp.linalg.norm(sats_at(tau) - rx, axis=-1) / C_MPS
        sat = sats_at(tau)
    else:
        tau = jnp.zeros((n_sat,), _F)
        sat = gps.satellite_positions_ecef_m(almanac, t)
        if sagnac:
            sat = rotate_earth_z(sat, gps.OMEGA_E_DOT_RADPS * jnp.linalg.norm(sat - rx, axis=-1) / C_MPS)
    geo = earth.ecef_to_geodetic(rx)
    vis = gps.visible(rx, geo.lat_rad, geo.lon_rad, sat, mask_rad)
    eps = _f(noise_sigma_m) * jax.random.normal(key, (n_sat,), dtype=_F)
    rng = jnp.linalg.norm(sat - rx, axis=-1)
    rho = rng + _f(clock_bias_m) + _f(range_error_m) + eps
    return Pseudoranges(rho, rng, sat, vis, tau)


def range_error_step(err_m, key, dt_s, tau_s, sigma_m) -> jax.Array:
    """Advance an SA-like correlated range error per satellite by Δt (exact Gauss–Markov step).

        e(t + Δt) = φ e(t) + σ √(1 − φ²) z,   φ = exp(−Δt/τ),  z ~ N(0, I)

    the exact discretisation of de/dt = −e/τ + √(2σ²/τ) ξ (Gelb (ed.),
    *Applied Optimal Estimation*, 1974, ch. 3; Brown & Hwang, 3rd ed. 1997,
    ch. 2), stationary variance σ², the range-domain counterpart of
    :func:`jaxnav.nav.gps.sa_step` (SA was a dither of each satellite's
    clock, hence one process per satellite). Start it stationary with
    e₀ = σ z.

    Args:
        err_m: (n_sat,) errors at t [m].
        key: JAX PRNG key (fresh per step).
        dt_s: step Δt [s] (≥ 0).
        tau_s: correlation time τ [s] (> 0), scalar or (n_sat,).
        sigma_m: stationary σ [m] (≥ 0), scalar or (n_sat,).

    Returns:
        (n_sat,) errors at t + Δt [m].

    Raises:
        ValueError: if ``err_m`` is not 1-D, or a concrete Δt < 0, τ ≤ 0 or σ < 0.
    """
    if len(np.shape(err_m)) != 1:
        raise ValueError(f"err_m must have shape (n_sat,); got shape {np.shape(err_m)}")
    for name, v, ok, allowed in (
        ("dt_s", dt_s, lambda a: a >= 0.0, ">= 0 s"),
        ("tau_s", tau_s, lambda a: a > 0.0, "> 0 s"),
        ("sigma_m", sigma_m, lambda a: a >= 0.0, ">= 0 m"),
    ):
        try:
            a = np.asarray(v, dtype=np.float64)
        except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
            continue
        if not np.all(np.isfinite(a) & ok(a)):
            raise ValueError(f"{name} must be finite and {allowed}; got {a.tolist()!r}")
    e = _f(err_m)
    phi = jnp.exp(-_f(dt_s) / _f(tau_s))
    drive = _f(sigma_m) * jnp.sqrt(-jnp.expm1(-2.0 * _f(dt_s) / _f(tau_s)))
    return phi * e + drive * jax.random.normal(key, e.shape, dtype=_F)


def _geometry(sat, pos):
    d = sat - pos
    rng = jnp.linalg.norm(d, axis=-1)
    u = d / rng[:, None]
    g = jnp.concatenate([-u, jnp.ones_like(rng)[:, None]], axis=-1)
    return rng, g


def ls_fix(sat_ecef_m, rho_m, mask, x0, *, weights=None, n_iter: int = 10) -> LsFix:
    """Iterative (Gauss–Newton) least-squares position and clock fix from pseudoranges.

    Linearised about the estimate x̂_k = (r̂_k, b̂_k) (Misra & Enge 2nd ed.
    §6.1.1, eqs. 6.5–6.9; Kaplan & Hegarty 2nd ed. §7.1, eqs. 7.2–7.7):

        ρ̂_i = |r_sat,i − r̂_k| + b̂_k,   u_i = (r_sat,i − r̂_k) / |r_sat,i − r̂_k|
        G = [−u_iᵀ  1]  (rows of the used satellites; others 0),  δρ = ρ − ρ̂
        δx = (Gᵀ W G)⁻¹ Gᵀ W δρ,   x̂_{k+1} = x̂_k + δx

    W = diag(mask_i · w_i); the fixed ``n_iter`` steps (a ``lax.scan``) keep
    it ``jit``/``vmap``/``grad``-friendly — Gauss–Newton converges
    quadratically, ~1e-3 relative error per step from 100 km off. After the
    last step G, the residuals and Q = (Gᵀ W G)⁻¹ are evaluated at the fix.
    DOP (Misra & Enge §6.1.2, eq. 6.15; Kaplan & Hegarty §7.3.1) from the
    unweighted H = (Gᵀ M G)⁻¹, M = diag(mask), with its position block
    rotated to NED by C_en at the fix's geodetic latitude and longitude:
    GDOP = √tr H, PDOP = √tr H_NED, HDOP = √(H_NN + H_EE), VDOP = √H_DD,
    TDOP = √H_bb. With fewer than 4 used satellites the normal matrix is
    singular: the estimate is then left at x0 and the DOPs are +inf.

    Args:
        sat_ecef_m: (n_sat, 3) satellite positions in the reception-time ECEF frame [m].
        rho_m: (n_sat,) pseudoranges [m].
        mask: (n_sat,) bool, satellites to use.
        x0: (3,) start position [m] (clock starts at 0) or (4,) (position [m], b [m]).
        weights: optional (n_sat,) w_i > 0 (1/σ_i² for a minimum-variance fix).
        n_iter: static number of Gauss–Newton steps (≥ 1).

    Returns:
        :class:`LsFix`.

    Raises:
        ValueError: on wrong shapes or a bad ``n_iter``.
    """
    _check_shape("sat_ecef_m", sat_ecef_m, (None, 3))
    n_sat = np.shape(sat_ecef_m)[0]
    _check_shape("rho_m", rho_m, (n_sat,))
    _check_shape("mask", mask, (n_sat,))
    if np.shape(x0) not in ((3,), (4,)):
        raise ValueError(f"x0 must have shape (3,) or (4,) (ECEF position [m] and optionally clock bias [m]); got shape {np.shape(x0)}")
    if weights is not None:
        _check_shape("weights", weights, (n_sat,))
    if not isinstance(n_iter, int) or isinstance(n_iter, bool) or n_iter < 1:
        raise ValueError(f"n_iter must be an integer >= 1; got {n_iter!r}")
    sat = _f(sat_ecef_m)
    rho = _f(rho_m)
    m = jnp.asarray(mask, jnp.bool_).astype(_F)
    w = m if weights is None else m * _f(weights)
    x = _f(x0)
    if x.shape == (3,):
        x = jnp.concatenate([x, jnp.zeros((1,), _F)])
    n_used = jnp.sum(m)
    enough = n_used >= 4.0
    eye = jnp.eye(4, dtype=_F)

    def step(xk, _):
        rng, g = _geometry(sat, xk[:3])
        r = rho - (rng + xk[3])
        normal = jnp.einsum("i,ij,ik->jk", w, g, g)
        dx = jnp.linalg.solve(jnp.where(enough, normal, eye), g.T @ (w * r))
        return xk + jnp.where(enough, dx, 0.0), None

    x, _ = jax.lax.scan(step, x, None, length=n_iter)
    rng, g = _geometry(sat, x[:3])
    res = m * (rho - (rng + x[3]))
    gm = g * m[:, None]
    cov = jnp.linalg.inv(jnp.where(enough, jnp.einsum("i,ij,ik->jk", w, g, g), eye))
    h = jnp.linalg.inv(jnp.where(enough, gm.T @ gm, eye))
    geo = earth.ecef_to_geodetic(x[:3])
    c = earth.C_en(geo.lat_rad, geo.lon_rad)
    hp = c @ h[:3, :3] @ c.T

    def fig(v):
        return jnp.where(enough, jnp.sqrt(v), jnp.inf)

    d = gps.DilutionOfPrecision(
        gdop=fig(jnp.trace(hp) + h[3, 3]),
        pdop=fig(jnp.trace(hp)),
        hdop=fig(hp[0, 0] + hp[1, 1]),
        vdop=fig(hp[2, 2]),
        tdop=fig(h[3, 3]),
        n_visible=n_used.astype(jnp.int32),
    )
    return LsFix(x[:3], x[3], res, gm, cov, d, n_used.astype(jnp.int32))
