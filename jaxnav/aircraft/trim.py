"""Trim of the F-16 over a flat earth: level flight, climbs, coordinated turns, pull-ups.

Method of Stevens, Lewis & Johnson, *Aircraft Control and Simulation*, 3rd ed.
2015, §3.6 ("Steady-state flight" and "The trim problem"): the flight
condition (airspeed V_T, altitude h, flight-path angle γ, turn rate ψ̇ or pull-up
rate θ̇) is given; the unknowns are

    x = (δt throttle, δe, δa, δr [rad], α, β [rad])

and the remaining state follows from the kinematic constraints (below). The
trim equations are the six rigid-body accelerations of the flat-earth model
(:func:`jaxnav.aircraft.flat_earth.flat_earth_derivative`),

    r(x) = (V̇_T / V_T, α̇, β̇, Ṗ, Q̇, Ṙ) = 0       [1/s, rad/s, rad/s, rad/s², rad/s², rad/s²]

with the surfaces at their commanded positions and the engine power at its
commanded level P_c(δt) (App. A.7), so the actuator and engine rates vanish
too. The book minimises a weighted sum of squares with the simplex method;
jaxnav solves the same square system r(x) = 0 by a projected
Levenberg–Marquardt iteration (Jacobian by forward-mode automatic
differentiation) on the scaled unknowns s = (x − c)/w ∈ [−1, 1]⁶, each step
clipped to the box (c, w: centre and half-width of the bounds):

    throttle 0 … 1; δe, δa, δr within the actuator position limits
    (±25°, ±21.5°, ±30°, App. A.4); α within the table range −10° … 45°;
    β within ±30° (App. A.8).

Kinematic constraints (S&L 3rd ed. §3.6, turn-coordination and rate-of-climb constraints):

* coordinated turn (zero lateral body acceleration), with G = ψ̇ V_T / g,
  a = 1 − G tan α sin β, b = sin γ / cos β, c = 1 + G² cos² β:

      tan φ = G (cos β / cos α) · [(a − b²) + b tan α √(c (1 − b²) + G² sin² β)]
                                 / [a² − b² (1 + c tan² α)]

  (φ = 0 for ψ̇ = 0: wings level; the pull-up is wings level, φ = 0);
* rate of climb, with a = cos α cos β, b = sin φ sin β + cos φ sin α cos β:

      tan θ = [a b + sin γ √(a² − sin² γ + b²)] / (a² − sin² γ)

  (θ = α + γ for β = φ = 0);
* body rates of a steady turn plus pull-up (φ̇ = 0, Euler kinematics thesis (6.18)):

      (P, Q, R) = ψ̇ (−sin θ, sin φ cos θ, cos φ cos θ) + θ̇ (0, cos φ, −sin φ).

A pull-up (θ̇ ≠ 0) is an instantaneous trim: the accelerations vanish at the
instant θ = α + γ, as in the book.

Layers:

* :func:`trim_core` — pure and traced (jit/vmap/grad-safe), returns a
  :class:`TrimResult` with a ``converged`` flag. Its derivatives with respect
  to any traced input (a table entry, xcg, the airspeed ...) are those of the
  exact trim, by the implicit-function theorem (``jax.lax.custom_root``):
  dx/dp = −(∂r/∂x)⁻¹ ∂r/∂p at the root; the iterations are not differentiated.
* :func:`trim_level`, :func:`trim_turn`, :func:`trim_pullup` — user-facing:
  they check their inputs, run a jit-compiled :func:`trim_core` (compiled
  once per configuration and reused) and raise :class:`ValueError` when no
  trim exists.

Example:
    >>> from jaxnav.aircraft import SOURCE_GRAVITY_MPS2, default_params
    >>> from jaxnav.aircraft.trim import trim_level
    >>> res = trim_level(500 * 0.3048, 0.0, default_params(0.35), g_mps2=SOURCE_GRAVITY_MPS2)
    >>> round(float(res.controls.throttle), 3)   # S&L 3rd ed. Table 3.6-2: 0.137
    0.137
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxnav.aircraft.f16 import (
    STANDARD_GRAVITY_MPS2,
    F16Config,
    F16Controls,
    F16Params,
    F16State,
    air_data,
    default_params,
    engine_command_pct,
)
from jaxnav.aircraft.flat_earth import (
    FlatEarthState,
    airspeed_alpha_beta,
    flat_earth_derivative,
    vel_b_from_airspeed,
)

__all__ = [
    "TRIM_UNKNOWNS",
    "TRIM_RESIDUALS",
    "TrimResult",
    "trim_bounds",
    "coordinated_turn_roll_rad",
    "rate_of_climb_pitch_rad",
    "trim_core",
    "trim_level",
    "trim_turn",
    "trim_pullup",
]

#: Names of the trim unknowns, in order.
TRIM_UNKNOWNS = ("throttle", "elevator_rad", "aileron_rad", "rudder_rad", "alpha_rad", "beta_rad")
#: Names of the trim residuals, in order (units 1/s, rad/s, rad/s, rad/s², rad/s², rad/s²).
TRIM_RESIDUALS = ("vt_dot_over_vt", "alpha_dot", "beta_dot", "p_dot", "q_dot", "r_dot")

_DEG = math.pi / 180.0
#: α range of the aerodynamic tables, S&L App. A.8 [rad].
_ALPHA_LIMITS_RAD = (-10.0 * _DEG, 45.0 * _DEG)
# with ``extrapolate``: one α-table step (5°) beyond each end, where the tables' linear
# extrapolation from the end segment (the book's own table routines, App. A) is used
_ALPHA_LIMITS_EXTRAPOLATED_RAD = (-15.0 * _DEG, 50.0 * _DEG)
#: β range of the sideslip tables, S&L App. A.8 [rad].
_BETA_LIMIT_RAD = 30.0 * _DEG


class TrimResult(NamedTuple):
    """Result of a trim.

    Attributes:
        state: :class:`jaxnav.aircraft.flat_earth.FlatEarthState` at the trim
            (actuators at their commanded positions, engine power at its
            commanded level, position (0, 0, −h), Euler angles (ψ, θ, φ)).
        controls: :class:`jaxnav.aircraft.F16Controls` of the trim.
        residual: (6,) r = (V̇_T/V_T [1/s], α̇, β̇ [rad/s], Ṗ, Q̇, Ṙ [rad/s²])
            at the returned point (names in :data:`TRIM_RESIDUALS`).
        residual_norm: () Euclidean norm of ``residual``.
        converged: () bool, ``residual_norm <= tol`` and every unknown
            strictly inside its bounds.
        iterations: () int, Levenberg–Marquardt iterations used.
    """

    state: FlatEarthState
    controls: F16Controls
    residual: jax.Array
    residual_norm: jax.Array
    converged: jax.Array
    iterations: jax.Array


# ---------------------------------------------------------------------------
# Kinematic constraints
# ---------------------------------------------------------------------------


def coordinated_turn_roll_rad(alpha_rad, beta_rad, gamma_rad, turn_rate_radps, airspeed_mps, g_mps2):
    """Roll angle of a coordinated turn (turn-coordination constraint, S&L 3rd ed. §3.6).

    With G = ψ̇ V_T / g, a = 1 − G tan α sin β, b = sin γ / cos β,
    c = 1 + G² cos² β:

        tan φ = G (cos β / cos α) [(a − b²) + b tan α √(c (1 − b²) + G² sin² β)]
                / [a² − b² (1 + c tan² α)]

    (γ = 0: tan φ = G cos β / (cos α − G sin α sin β)).

    Args:
        alpha_rad, beta_rad: () angle of attack and sideslip [rad].
        gamma_rad: () flight-path angle γ [rad].
        turn_rate_radps: () turn rate ψ̇ [rad/s] (positive: to the right).
        airspeed_mps: () true airspeed V_T [m/s].
        g_mps2: () gravity [m/s²].

    Returns:
        () roll angle φ [rad], in (−π/2, π/2).
    """
    G = turn_rate_radps * airspeed_mps / g_mps2
    ta, sb, cb = jnp.tan(alpha_rad), jnp.sin(beta_rad), jnp.cos(beta_rad)
    a = 1.0 - G * ta * sb
    b = jnp.sin(gamma_rad) / cb
    c = 1.0 + G * G * cb * cb
    num = (a - b * b) + b * ta * jnp.sqrt(c * (1.0 - b * b) + G * G * sb * sb)
    den = a * a - b * b * (1.0 + c * ta * ta)
    return jnp.arctan(G * cb / jnp.cos(alpha_rad) * num / den)


def rate_of_climb_pitch_rad(alpha_rad, beta_rad, roll_rad, gamma_rad):
    """Pitch angle that gives flight-path angle γ (rate-of-climb constraint, S&L 3rd ed. §3.6).

    With a = cos α cos β, b = sin φ sin β + cos φ sin α cos β:

        tan θ = [a b + sin γ √(a² − sin² γ + b²)] / (a² − sin² γ)

    (θ = α + γ for β = φ = 0).

    Args:
        alpha_rad, beta_rad: () angle of attack and sideslip [rad].
        roll_rad: () roll angle φ [rad].
        gamma_rad: () flight-path angle γ [rad] (climb positive).

    Returns:
        () pitch angle θ [rad], in (−π/2, π/2).
    """
    a = jnp.cos(alpha_rad) * jnp.cos(beta_rad)
    b = jnp.sin(roll_rad) * jnp.sin(beta_rad) + jnp.cos(roll_rad) * jnp.sin(alpha_rad) * jnp.cos(beta_rad)
    sg = jnp.sin(gamma_rad)
    return jnp.arctan((a * b + sg * jnp.sqrt(a * a - sg * sg + b * b)) / (a * a - sg * sg))


# ---------------------------------------------------------------------------
# Core
# ---------------------------------------------------------------------------


def trim_bounds(params: F16Params, *, extrapolate: bool = False) -> tuple[jax.Array, jax.Array]:
    """Lower and upper bounds of the trim unknowns (order :data:`TRIM_UNKNOWNS`).

    Throttle 0 … 1; surfaces within the actuator position limits (S&L App.
    A.4: ±25°, ±21.5°, ±30°); α within the table range −10° … 45° (with
    ``extrapolate``: −15° … 50°, one 5° table step beyond each end, where the
    aero tables are extrapolated linearly from their end segments as the
    book's table routines do) and β within ±30° (App. A.8).

    Args:
        params: :class:`jaxnav.aircraft.F16Params` (its actuator limits).
        extrapolate: static; widen the α bounds past the tables.

    Returns:
        (lower (6,), upper (6,)).
    """
    a_lo, a_hi = _ALPHA_LIMITS_EXTRAPOLATED_RAD if extrapolate else _ALPHA_LIMITS_RAD
    lim = jnp.asarray(params.actuators.limit_rad, dtype=jnp.float64)
    lo = jnp.concatenate([jnp.zeros(1), -lim, jnp.asarray([a_lo, -_BETA_LIMIT_RAD])])
    hi = jnp.concatenate([jnp.ones(1), lim, jnp.asarray([a_hi, _BETA_LIMIT_RAD])])
    return lo, hi


class _Condition(NamedTuple):
    airspeed_mps: jax.Array
    alt_m: jax.Array
    gamma_rad: jax.Array
    turn_rate_radps: jax.Array
    pitch_rate_radps: jax.Array
    yaw_rad: jax.Array
    g_mps2: jax.Array


def _state_and_controls(x, cond: _Condition, params):
    thr, el, ail, rud, alpha, beta = (x[k] for k in range(6))
    phi = coordinated_turn_roll_rad(alpha, beta, cond.gamma_rad, cond.turn_rate_radps, cond.airspeed_mps, cond.g_mps2)
    theta = rate_of_climb_pitch_rad(alpha, beta, phi, cond.gamma_rad)
    sth, cth, sph, cph = jnp.sin(theta), jnp.cos(theta), jnp.sin(phi), jnp.cos(phi)
    w, q = cond.turn_rate_radps, cond.pitch_rate_radps
    omega = jnp.stack([-w * sth, w * sph * cth + q * cph, w * cph * cth - q * sph])
    f16 = F16State(
        vel_b_mps=vel_b_from_airspeed(cond.airspeed_mps, alpha, beta),
        omega_b_radps=omega,
        elevator_rad=el,
        aileron_rad=ail,
        rudder_rad=rud,
        power_pct=engine_command_pct(thr, params),
    )
    zero = jnp.zeros((), dtype=jnp.float64)
    state = FlatEarthState(f16, jnp.stack([cond.yaw_rad, theta, phi]), jnp.stack([zero, zero, -cond.alt_m]))
    return state, F16Controls(thr, el, ail, rud)


def _residual(x, cond: _Condition, params, config):
    state, controls = _state_and_controls(x, cond, params)
    d = flat_earth_derivative(state, controls, params, config, cond.g_mps2)
    vel, vel_dot = state.f16.vel_b_mps, d.f16.vel_b_mps
    U, V, W = vel[0], vel[1], vel[2]
    vt = cond.airspeed_mps
    vt_dot = (U * vel_dot[0] + V * vel_dot[1] + W * vel_dot[2]) / vt
    uw2 = U * U + W * W
    alpha_dot = (U * vel_dot[2] - W * vel_dot[0]) / uw2
    beta_dot = (vt * vel_dot[1] - V * vt_dot) / (vt * jnp.sqrt(uw2))
    w_dot = d.f16.omega_b_radps
    return jnp.stack([vt_dot / vt, alpha_dot, beta_dot, w_dot[0], w_dot[1], w_dot[2]])


def _initial_guess(cond: _Condition, params, config):
    # α from lift = n W with CL ≈ 0.1 + 0.063 per degree (slope of −CZ0 of
    # App. A.8 between 0° and 25°), n the load factor of a level turn or pull-up.
    air = air_data(cond.airspeed_mps, cond.alt_m, params, config.atmosphere)
    G = cond.turn_rate_radps * cond.airspeed_mps / cond.g_mps2
    n = jnp.sqrt(1.0 + G * G) + cond.pitch_rate_radps * cond.airspeed_mps / cond.g_mps2
    cl = n * params.mass_kg * cond.g_mps2 / (air.qbar_Pa * params.wing_area_m2)
    alpha = jnp.clip((cl - 0.1) / 0.063, -5.0, 40.0) * _DEG
    zero = jnp.zeros((), dtype=jnp.float64)
    return jnp.stack([jnp.asarray(0.3), zero, zero, zero, alpha, zero])


def _levenberg_marquardt(fun, z0, max_iter: int, xtol: float):
    """Minimise ½|fun(z)|² over z ∈ [−1, 1]ⁿ from z0 by projected Levenberg–Marquardt.

    Step (JᵀJ + λ diag(JᵀJ)) δ = −Jᵀr (Marquardt's scaling), z ← clip(z + δ)
    if the cost decreases (λ ← λ/3), else λ ← 4λ; stops at |r| ≤ xtol, after
    8 rejections in a row, or after max_iter iterations.
    """
    jac = jax.jacfwd(fun)

    def cond_fn(carry):
        z, r, lam, it, stall = carry
        return (it < max_iter) & (jnp.sqrt(r @ r) > xtol) & (stall < 8)

    def body_fn(carry):
        z, r, lam, it, stall = carry
        J = jac(z)
        H = J.T @ J
        g = J.T @ r
        D = jnp.diag(H) + 1e-12 * jnp.max(jnp.diag(H)) + 1e-300
        step = -jnp.linalg.solve(H + lam * jnp.diag(D), g)
        z_new = jnp.clip(z + step, -1.0, 1.0)
        r_new = fun(z_new)
        ok = jnp.all(jnp.isfinite(r_new)) & (r_new @ r_new < r @ r)
        z = jnp.where(ok, z_new, z)
        r = jnp.where(ok, r_new, r)
        lam = jnp.where(ok, jnp.maximum(lam / 3.0, 1e-12), jnp.minimum(lam * 4.0, 1e12))
        stall = jnp.where(ok, 0, stall + 1)
        return z, r, lam, it + 1, stall

    r0 = fun(z0)
    init = (z0, r0, jnp.asarray(1e-3), jnp.asarray(0), jnp.asarray(0))
    z, r, _, it, _ = jax.lax.while_loop(cond_fn, body_fn, init)
    return z, it


def trim_core(
    airspeed_mps,
    alt_m,
    params: F16Params,
    gamma_rad=0.0,
    turn_rate_radps=0.0,
    pitch_rate_radps=0.0,
    *,
    yaw_rad=0.0,
    config: F16Config = F16Config(),
    g_mps2=STANDARD_GRAVITY_MPS2,
    max_iter: int = 100,
    tol: float = 1e-9,
    extrapolate: bool = False,
) -> TrimResult:
    """Trim the F-16 (pure, traced; jit/vmap/grad-safe; never raises on values).

    Solves r(x) = 0 (module docstring; S&L 3rd ed. §3.6) for
    x = (δt, δe, δa, δr, α, β) by Levenberg–Marquardt in the bounded
    box (projected steps on s = (x − c)/w ∈ [−1, 1]), iterating until
    |r| ≤ 1e-14 or eight rejected steps in a row (at most ``max_iter``
    iterations), from an α guess by lift = load factor × weight and
    throttle 0.3. A trim that needs an unknown beyond its bound (α above
    45°, throttle above 1, ...) ends on the bound with |r| > 0: not
    converged. Derivatives of every output with respect to any traced input
    are those of the exact root (implicit-function theorem,
    ``jax.lax.custom_root``): they are valid where the trim exists
    (``converged``).

    Set ``turn_rate_radps`` for a coordinated turn, ``pitch_rate_radps`` for a
    wings-level pull-up, neither for straight flight (level or, with γ, a
    steady climb); at most one of them should be non-zero.

    Args:
        airspeed_mps: () true airspeed V_T [m/s].
        alt_m: () altitude h [m].
        params: :class:`jaxnav.aircraft.F16Params` (xcg, tables, ...).
        gamma_rad: () flight-path angle γ [rad] (climb positive).
        turn_rate_radps: () turn rate ψ̇ [rad/s] (positive: right turn).
        pitch_rate_radps: () pull-up rate θ̇ [rad/s] (instantaneous, φ = 0).
        yaw_rad: () heading ψ of the returned state [rad] (does not affect the trim).
        config: static :class:`jaxnav.aircraft.F16Config`.
        g_mps2: () gravity [m/s²] (the book's trims use 32.17 ft/s² =
            :data:`jaxnav.aircraft.SOURCE_GRAVITY_MPS2`).
        max_iter: static maximum number of iterations.
        tol: static residual-norm tolerance of ``converged``.
        extrapolate: static; let α go one table step past the aero tables
            (:func:`trim_bounds`: −15° … 50°, the tables extrapolated
            linearly) instead of stopping at −10° … 45°.

    Returns:
        :class:`TrimResult`.
    """
    f = jnp.float64
    cond = _Condition(
        *(jnp.asarray(v, dtype=f) for v in (airspeed_mps, alt_m, gamma_rad, turn_rate_radps, pitch_rate_radps, yaw_rad, g_mps2))
    )
    lo, hi = trim_bounds(params, extrapolate=extrapolate)
    mid, half = 0.5 * (hi + lo), 0.5 * (hi - lo)

    def residual(x):
        return _residual(x, cond, params, config)

    def solve(fun, x0):
        # projected Levenberg–Marquardt on s = (x − c)/w ∈ [−1, 1]⁶
        s0 = jnp.clip((x0 - mid) / half, -1.0, 1.0)
        s, it = _levenberg_marquardt(lambda s: fun(mid + half * s), s0, max_iter, 1e-14)
        # aux returned as float: custom_root differentiates it like a primal output
        return mid + half * s, it.astype(jnp.float64)

    def tangent_solve(g, y):
        return jnp.linalg.solve(jax.jacfwd(g)(y), y)

    x0 = _initial_guess(cond, params, config)
    x, iterations = jax.lax.custom_root(residual, x0, solve, tangent_solve, has_aux=True)
    iterations = jax.lax.stop_gradient(iterations).astype(jnp.int32)
    state, controls = _state_and_controls(x, cond, params)
    r = residual(x)
    norm = jnp.sqrt(r @ r)
    # strictly inside the bounds (a projected iterate sits exactly on a bound)
    margin = 1e-9 * half
    inside = jnp.all((x > lo + margin) & (x < hi - margin))
    converged = (norm <= tol) & inside & jnp.all(jnp.isfinite(x))
    return TrimResult(state, controls, r, norm, converged, iterations)


# ---------------------------------------------------------------------------
# User-facing wrappers
# ---------------------------------------------------------------------------

_trim_core_jit = jax.jit(trim_core, static_argnames=("config", "max_iter", "tol", "extrapolate"))


def _scalar(func: str, name: str, value) -> float:
    arr = jnp.asarray(value, dtype=jnp.float64)
    if arr.shape != ():
        raise ValueError(f"{func}: {name} must be a scalar, got shape {arr.shape}")
    v = float(arr)
    if not math.isfinite(v):
        raise ValueError(f"{func}: {name} must be finite, got {v}")
    return v


def _no_trim_reason(x, params, extrapolate: bool) -> str:
    """Which bounds of :func:`trim_bounds` stop the solver, with their values."""
    lo, hi = (jax.device_get(b) for b in trim_bounds(params, extrapolate=extrapolate))
    names = ("throttle", "elevator", "aileron", "rudder", "α", "β")
    what = {
        0: "not enough thrust", 1: "the elevator's deflection limit", 2: "the aileron's deflection limit",
        3: "the rudder's deflection limit",
        4: ("the α range of the extrapolated aero tables" if extrapolate else
            "the α range of the aero tables; trim_level(..., extrapolate=True) extrapolates them to "
            f"{_ALPHA_LIMITS_EXTRAPOLATED_RAD[0] / _DEG:.4g}° … {_ALPHA_LIMITS_EXTRAPOLATED_RAD[1] / _DEG:.4g}°"),
        5: "the β range of the aero tables",
    }
    reasons = []
    for k, name in enumerate(names):
        width = hi[k] - lo[k]
        scale = 1.0 if k == 0 else 1.0 / _DEG
        unit = "" if k == 0 else "°"
        if x[k] >= hi[k] - 1e-2 * width:
            side, bound = "upper", hi[k]
        elif x[k] <= lo[k] + 1e-2 * width:
            side, bound = "lower", lo[k]
        else:
            continue
        reason = f"{name} at its {side} limit {bound * scale:.4g}{unit}"
        if k == 0 and side == "lower":
            reason += " (too much thrust at idle)"
        else:
            reason += f" ({what[k]})"
        reasons.append(reason)
    if not reasons:
        return "the solver found no root inside the bounds"
    return ", ".join(reasons)


def _run(func, airspeed_mps, alt_m, params, gamma_rad, turn_rate_radps, pitch_rate_radps, yaw_rad, config, g_mps2, max_iter, tol,
         extrapolate=False):
    vt = _scalar(func, "airspeed_mps", airspeed_mps)
    if vt <= 0.0:
        raise ValueError(f"{func}: airspeed_mps must be positive, got {vt}")
    h = _scalar(func, "alt_m", alt_m)
    gam = _scalar(func, "gamma_rad", gamma_rad)
    if abs(gam) >= 0.5 * math.pi:
        raise ValueError(f"{func}: gamma_rad must lie in (-pi/2, pi/2), got {gam}")
    w = _scalar(func, "turn_rate_radps", turn_rate_radps)
    q = _scalar(func, "pitch_rate_radps", pitch_rate_radps)
    yaw = _scalar(func, "yaw_rad", yaw_rad)
    g = _scalar(func, "g_mps2", g_mps2)
    if not isinstance(config, F16Config):
        raise ValueError(f"{func}: config must be an F16Config, got {type(config).__name__}")
    if params is None:
        params = default_params()
    if not isinstance(params, F16Params):
        raise ValueError(f"{func}: params must be an F16Params, got {type(params).__name__}")
    if not isinstance(max_iter, int) or max_iter < 1:
        raise ValueError(f"{func}: max_iter must be a positive integer, got {max_iter!r}")
    if not isinstance(extrapolate, bool):
        raise ValueError(f"{func}: extrapolate must be True or False, got {extrapolate!r}")
    f = jnp.float64
    # strong float64 leaves: a weak-typed leaf (jnp.asarray(0.3)) would retrace
    params = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype=f), params)
    res = _trim_core_jit(
        jnp.asarray(vt, f), jnp.asarray(h, f), params, jnp.asarray(gam, f), jnp.asarray(w, f), jnp.asarray(q, f),
        yaw_rad=jnp.asarray(yaw, f), config=config, g_mps2=jnp.asarray(g, f), max_iter=max_iter, tol=float(tol),
        extrapolate=extrapolate,
    )  # fmt: skip
    if not bool(res.converged):
        c = res.controls
        x = [float(c.throttle), float(c.elevator_cmd_rad), float(c.aileron_cmd_rad), float(c.rudder_cmd_rad)]
        _, alpha, beta = airspeed_alpha_beta(res.state.f16.vel_b_mps)
        x += [float(alpha), float(beta)]
        extra = ""
        if gam != 0.0:
            extra += f", γ = {gam / _DEG:.4g}°"
        if w != 0.0:
            extra += f", turn rate {w:.4g} rad/s"
        if q != 0.0:
            extra += f", pull-up rate {q:.4g} rad/s"
        raise ValueError(
            f"{func}: no trim at {vt:.4g} m/s, {h:.4g} m{extra}: {_no_trim_reason(x, params, extrapolate)}; "
            f"residual norm {float(res.residual_norm):.3g} (tolerance {tol:.3g}) after "
            f"{int(res.iterations)} iterations"
        )
    return res


def trim_level(
    airspeed_mps,
    alt_m,
    params: F16Params | None = None,
    gamma_rad=0.0,
    *,
    yaw_rad=0.0,
    config: F16Config = F16Config(),
    g_mps2=STANDARD_GRAVITY_MPS2,
    max_iter: int = 100,
    tol: float = 1e-9,
    extrapolate: bool = False,
) -> TrimResult:
    """Trim steady wings-level flight: level (γ = 0) or a steady climb/descent.

    S&L 3rd ed. §3.6 (Table 3.6-2 for level flight): φ = 0, P = Q = R = 0,
    θ from the rate-of-climb constraint (θ = α + γ at β = 0); see
    :func:`trim_core`. Runs a jit-compiled :func:`trim_core` (compiled once
    per ``config``/``max_iter``/``tol`` and parameter structure).

    Args:
        airspeed_mps: () true airspeed V_T [m/s] (> 0).
        alt_m: () altitude h [m].
        params: :class:`jaxnav.aircraft.F16Params` (default
            ``default_params()``, x_cg = 0.35).
        gamma_rad: () flight-path angle γ [rad], |γ| < π/2.
        yaw_rad: () heading of the returned state [rad].
        config: :class:`jaxnav.aircraft.F16Config`.
        g_mps2: () gravity [m/s²] (book values: SOURCE_GRAVITY_MPS2).
        max_iter: maximum solver iterations.
        tol: residual-norm tolerance.
        extrapolate: allow α one table step past the aero tables (−15° … 50°,
            tables extrapolated linearly; :func:`trim_bounds`), e.g. the
            book's 130 ft/s point at α ≈ 45.6°. Default False: α stays in
            the tables' −10° … 45°.

    Returns:
        :class:`TrimResult` (converged).

    Raises:
        ValueError: for bad arguments, or when no trim exists within the
            bounds (the message names the flight condition, each unknown
            stopped at a bound with that bound's value and what it stands for
            — the α table range, the throttle (thrust), a surface's
            deflection limit — and the residual).
    """
    return _run("trim_level", airspeed_mps, alt_m, params, gamma_rad, 0.0, 0.0, yaw_rad, config, g_mps2, max_iter, tol,
                extrapolate=extrapolate)


def trim_turn(
    airspeed_mps,
    alt_m,
    turn_rate_radps,
    params: F16Params | None = None,
    gamma_rad=0.0,
    *,
    yaw_rad=0.0,
    config: F16Config = F16Config(),
    g_mps2=STANDARD_GRAVITY_MPS2,
    max_iter: int = 100,
    tol: float = 1e-9,
    extrapolate: bool = False,
) -> TrimResult:
    """Trim a steady coordinated turn (optionally climbing), S&L 3rd ed. §3.6.

    φ from the turn-coordination constraint, θ from the rate-of-climb
    constraint, (P, Q, R) = ψ̇ (−sin θ, sin φ cos θ, cos φ cos θ);
    see :func:`trim_core`. The book's example (p. 192: 502 ft/s, sea level,
    0.3 rad/s, x_cg = 0.35) gives φ = 1.366 rad.

    Args:
        airspeed_mps: () true airspeed V_T [m/s] (> 0).
        alt_m: () altitude h [m].
        turn_rate_radps: () turn rate ψ̇ [rad/s] (positive: right turn).
        params: :class:`jaxnav.aircraft.F16Params` (default ``default_params()``).
        gamma_rad: () flight-path angle γ [rad].
        yaw_rad, config, g_mps2, max_iter, tol, extrapolate: as :func:`trim_level`.

    Returns:
        :class:`TrimResult` (converged).

    Raises:
        ValueError: for bad arguments, or when no trim exists within the bounds.
    """
    return _run("trim_turn", airspeed_mps, alt_m, params, gamma_rad, turn_rate_radps, 0.0, yaw_rad, config, g_mps2, max_iter, tol,
                extrapolate=extrapolate)


def trim_pullup(
    airspeed_mps,
    alt_m,
    pitch_rate_radps,
    params: F16Params | None = None,
    gamma_rad=0.0,
    *,
    yaw_rad=0.0,
    config: F16Config = F16Config(),
    g_mps2=STANDARD_GRAVITY_MPS2,
    max_iter: int = 100,
    tol: float = 1e-9,
    extrapolate: bool = False,
) -> TrimResult:
    """Trim a wings-level pull-up at the instant θ = α + γ, S&L 3rd ed. §3.6.

    φ = 0, (P, Q, R) = (0, θ̇, 0), θ from the rate-of-climb constraint; the
    accelerations vanish at this instant (θ then changes); see :func:`trim_core`.

    Args:
        airspeed_mps: () true airspeed V_T [m/s] (> 0).
        alt_m: () altitude h [m].
        pitch_rate_radps: () pull-up rate θ̇ = Q [rad/s].
        params: :class:`jaxnav.aircraft.F16Params` (default ``default_params()``).
        gamma_rad: () flight-path angle γ at the instant [rad].
        yaw_rad, config, g_mps2, max_iter, tol, extrapolate: as :func:`trim_level`.

    Returns:
        :class:`TrimResult` (converged).

    Raises:
        ValueError: for bad arguments, or when no trim exists within the bounds.
    """
    return _run("trim_pullup", airspeed_mps, alt_m, params, gamma_rad, 0.0, pitch_rate_radps, yaw_rad, config, g_mps2, max_iter, tol,
                extrapolate=extrapolate)
