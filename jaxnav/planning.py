"""Preliminary flight-path calculator (thesis §5.1).

Before a closed-loop simulation is run, jaxnav can predict the path a route
will give, quickly and coarsely, to draw it on a map and to warn about
terrain impact and about waypoints the aircraft cannot reach. Like the
thesis' planner it

* uses **exactly the guidance laws of the closed loop** — waypoint switching,
  desired heading ψ_D (4.7), heading error dψ (4.8), desired body yaw rate
  r_D (4.9), coordinated-turn roll φ_D = asin(V_T r_D / g) (4.13) and desired
  flight-path angle γ_D (4.15) come from :func:`jaxnav.guidance.guidance_step`
  (GCAS is switched off: the planner shows where the waypoint laws lead, GCAS
  is what it warns about);
* replaces the aircraft and its autopilot by **first-order systems**, sampled
  with the exact zero-order-hold discretisation, thesis (5.1):

      φ_{k+1} = e^{−aT} φ_k + (1 − e^{−aT}) φ_D
      r_{k+1} = e^{−bT} r_k + (1 − e^{−bT}) r_D
      γ_{k+1} = e^{−cT} γ_k + (1 − e^{−cT}) γ_D

  (the thesis filters the pitch θ with pole c; with α = β = 0 in the planner
  θ = γ, the flight-path angle that (4.15)–(4.17) control), and the airspeed
  likewise with pole d towards the waypoint's airspeed;
* uses a **variable step**: T = ``dt_min_s`` (0.1 s) near a waypoint or while
  the aircraft turns or pitches, otherwise ``dt_max_s`` (2 s);
* computes the **new states** from these: the heading rate of the turn,
  the position along the arc flown in the step, and the terrain height below
  by bilinear interpolation (thesis (5.4), :func:`jaxnav.math.terrain.height_m`).

Heading rate. The roll and the body yaw rate are filtered separately, so in a
transient they need not agree. The heading rate is the rate of the
coordinated turn that the bank supports, ψ̇_φ = g tan φ / V (4.11), limited
to lie between 0 and the rate the yaw loop gives, ψ̇_r = r / cos φ (4.12):

    ψ̇ = clip(ψ̇_φ, min(0, ψ̇_r), max(0, ψ̇_r)).

In a steady turn the two agree (φ = asin(V r / g)); when the roll limit binds,
the bank sets the turn (radius V² / (g tan φ_max)); when the yaw-rate limit
binds, ψ̇ = r_max / cos φ (radius V cos φ / r_max, ≈ V / r_max for small
banks). The turn is level (γ does not enter ψ̇).

New position. Over a step the heading changes by Δψ = ½ (ψ̇_k + ψ̇_{k+1}) T
(trapezoid). The aircraft moves along the circular arc with that heading
change: the chord has length V̄ cos γ̄ T · sin(Δψ/2)/(Δψ/2) and the direction
ψ_k + Δψ/2, with V̄, γ̄ the step averages; the climb is V̄ sin γ̄ T. The chord
is turned into latitude and longitude with the WGS-84 metres per radian at
the step's mid-point (:func:`jaxnav.math.earth.north_east_m_per_rad`). The
heading, measured from the local north, also turns by the convergence of the
meridians, Δλ sin l (the vertical transport rate −v_E tan l / (R_E + h) of
thesis (3.8) integrated over the step; 0.09 % of the turn rate in a 3.7 km
circle at 58°N). A constant turn is therefore reproduced, whatever the step.

Events, all computed inside the traced core and returned in
:class:`PlannedPath`:

* **arrival times**: a waypoint is reached when the horizontal distance is
  below its tolerance (thesis §5.1, guidance §4.2.1); the time the tolerance
  circle was crossed is interpolated linearly in the distance between the two
  samples around the switch;
* **terrain**: clearance = altitude − terrain height at every sample; the
  first sample below 0 gives a crash (time and position interpolated linearly
  in the clearance); samples below ``clearance_warning_m`` give warnings;
* **unreachable waypoint**: the guidance's circling flag (heading change of
  more than ``circling_threshold_rad`` without getting closer), or, as a
  second, progress-free detector, a total heading change of more than
  ``circling_turn_rad`` (two turns) since the last waypoint switch — the
  thesis' "circles around the waypoint with equal radius but trimming the
  centre away". The plan stops there;
* **map**: waypoints outside the terrain grid, and samples off the grid
  (where the height lookup is clamped to the edge).

The core :func:`plan` is pure and unbatched (``jit``, ``vmap`` and ``grad``
safe; a ``lax.scan`` of ``max_steps`` steps with a validity mask). The user
layer :func:`plan_route` builds the route from degrees, runs the jitted core
and writes a :class:`PlanReport` with the warnings in words.

Example:
    >>> from jaxnav import planning
    >>> from jaxnav.math import terrain
    >>> grid = terrain.flat_terrain(0.0, (58.0, 58.5, 15.0, 16.0))
    >>> path, report = planning.plan_route(
    ...     [{"lat_deg": 58.30, "lon_deg": 15.5, "alt_m": 1000.0, "airspeed_mps": 200.0}],
    ...     {"lat_deg": 58.20, "lon_deg": 15.5, "alt_m": 1000.0, "heading_deg": 0.0,
    ...      "airspeed_mps": 200.0}, grid)
    >>> bool(path.finished), report.crash is None
    (True, True)
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav.math import earth, terrain
from jaxnav import guidance
from jaxnav.guidance import GuidanceParams, Route
from jaxnav._config import f64 as _f64

__all__ = [
    "PlannerParams",
    "PlanStart",
    "PlannedPath",
    "PlanReport",
    "CrashWarning",
    "ClearanceWarning",
    "make_start",
    "first_order_step",
    "turn_rate_radps",
    "fine_step_needed",
    "plan",
    "plan_route",
]


# --- parameters and start -------------------------------------------------------------------


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=[
        "roll_pole_per_s",
        "yaw_rate_pole_per_s",
        "gamma_pole_per_s",
        "gamma_pole_tf_per_s",
        "airspeed_pole_per_s",
        "airspeed_decel_pole_per_s",
        "dt_min_s",
        "dt_max_s",
        "near_waypoint_time_s",
        "heading_fine_rad",
        "gamma_fine_rad",
        "roll_fine_rad",
        "clearance_warning_m",
        "circling_turn_rad",
    ],
    meta_fields=["max_steps"],
)
@dataclasses.dataclass(frozen=True)
class PlannerParams:
    """Parameters of the preliminary flight-path calculator (thesis §5.1).

    A pytree: every number is a traced, differentiable leaf; ``max_steps``
    (the length of the output arrays) is static metadata.

    The poles are those of the first-order approximations (5.1) of the
    closed-loop aircraft. The defaults are plausible for the F-16 autopilot
    of jaxnav: roll a = 2/s, body yaw rate b = 1/s, flight-path angle c =
    0.5/s (the guidance's waypoint aggressiveness ``gamma_gain_wp_per_s``
    makes the commanded flight-path rate 0.5 Δγ per second) and 1.5/s in
    terrain-follow (``gamma_gain_tf_per_s``). The airspeed poles are fitted
    to the flown closed loop as described next (the shipped ``simple_ins``
    route, 0.1 s log, |V_T − V_D| > 2 m/s): 0.073/s while accelerating and
    0.027/s while decelerating, rounded to 0.07/s and 0.03/s; with them the
    planned arrival times of that route are within 5 s of the flown ones and
    the flown path stays within 300 m of the planned one
    (``tests/test_route_flight.py``).

    Fitting the poles to the flown model (the thesis: "empirically tested
    from simulations with the true model"): fly the closed loop with the same
    route and log, at the controller rate, each channel x ∈ {φ, r, γ, V_T}
    with its command x_D (``GuidanceCommand.roll_des_rad``,
    ``yaw_rate_des_radps``, ``gamma_des_rad``, ``airspeed_des_mps``). For a
    log step T the model is x_{k+1} − x_D,k = e^{−pT} (x_k − x_D,k), so
    ρ = e^{−pT} is the least-squares slope Σ e_k⁺ e_k / Σ e_k² with
    e_k = x_k − x_D,k, e_k⁺ = x_{k+1} − x_D,k (use samples with |e_k| well
    above the noise), and p = −ln ρ / T. Compare the fitted planner's path
    with the flown one (thesis Fig. 5.1) and refine p by minimising the
    position difference if needed (the planner is differentiable in p).

    Fields:
        roll_pole_per_s: a, roll pole [1/s].
        yaw_rate_pole_per_s: b, body yaw-rate pole [1/s].
        gamma_pole_per_s: c, flight-path-angle pole on waypoint legs [1/s].
        gamma_pole_tf_per_s: c on terrain-follow legs [1/s].
        airspeed_pole_per_s: d, airspeed pole while accelerating (V_T below
            the command) [1/s].
        airspeed_decel_pole_per_s: d while decelerating (V_T above the
            command) [1/s]; the F-16 slows down on idle thrust and drag far
            more slowly than it speeds up on military/afterburner thrust.
        dt_min_s: fine step near waypoints and in manoeuvres [s] (thesis 0.1 s).
        dt_max_s: coarse step in steady flight [s] (thesis 2 s).
        near_waypoint_time_s: fine steps while (distance − tolerance) <
            V_T · this time [s]; must be ≥ ``dt_max_s`` so that a coarse step
            cannot jump over a tolerance circle.
        heading_fine_rad: fine steps while |dψ| (4.8) exceeds this [rad].
        gamma_fine_rad: fine steps while |γ_D − γ| exceeds this [rad].
        roll_fine_rad: fine steps while |φ_D − φ| exceeds this [rad].
        clearance_warning_m: clearance below which a sample is a warning [m].
        circling_turn_rad: total heading change since the last waypoint
            switch that marks the active waypoint unreachable [rad] (two turns).
        max_steps: static number of steps in the scan (output length).
    """

    roll_pole_per_s: float = 2.0
    yaw_rate_pole_per_s: float = 1.0
    gamma_pole_per_s: float = 0.5
    gamma_pole_tf_per_s: float = 1.5
    airspeed_pole_per_s: float = 0.07
    airspeed_decel_pole_per_s: float = 0.03
    dt_min_s: float = 0.1
    dt_max_s: float = 2.0
    near_waypoint_time_s: float = 4.0
    heading_fine_rad: float = math.radians(5.0)
    gamma_fine_rad: float = math.radians(1.0)
    roll_fine_rad: float = math.radians(2.0)
    clearance_warning_m: float = 50.0
    circling_turn_rad: float = 4.0 * math.pi
    max_steps: int = 6000


class PlanStart(NamedTuple):
    """Initial state of the planned flight (SI units, radians).

    Fields:
        lat_rad: () geodetic latitude [rad].
        lon_rad: () longitude [rad].
        alt_m: () altitude above the ellipsoid [m].
        heading_rad: () heading (yaw) ψ, clockwise from north [rad].
        airspeed_mps: () true airspeed V_T [m/s], > 0.
        roll_rad: () roll φ [rad].
        yaw_rate_radps: () body yaw rate r [rad/s].
        gamma_rad: () flight-path angle γ, positive climbing [rad].
    """

    lat_rad: jax.Array
    lon_rad: jax.Array
    alt_m: jax.Array
    heading_rad: jax.Array
    airspeed_mps: jax.Array
    roll_rad: jax.Array = 0.0
    yaw_rate_radps: jax.Array = 0.0
    gamma_rad: jax.Array = 0.0


_START_FIELDS = ("lat_deg", "lon_deg", "alt_m", "heading_deg", "airspeed_mps", "roll_deg", "gamma_deg")
_START_REQUIRED = _START_FIELDS[:5]


def make_start(start: Mapping) -> PlanStart:
    """Build a :class:`PlanStart` from degrees (the edge of jaxnav).

    Args:
        start: mapping with ``lat_deg`` [°, −90…90], ``lon_deg`` [°, −180…360],
            ``alt_m`` [m, −1000…30000], ``heading_deg`` [°, finite],
            ``airspeed_mps`` [m/s, > 0, ≤ 1000], optionally ``roll_deg``
            [°, |·| < 90] and ``gamma_deg`` [°, |·| < 90].

    Returns:
        :class:`PlanStart` in radians (zero body yaw rate).

    Raises:
        ValueError: naming the field for a missing, unknown, non-numeric or
            out-of-range value.
    """
    if not isinstance(start, Mapping):
        raise ValueError(f"start must be a mapping with keys {list(_START_REQUIRED)}; got {type(start).__name__}")
    unknown = sorted(set(start) - set(_START_FIELDS))
    if unknown:
        raise ValueError(f"start: unknown field(s) {unknown}; allowed fields are {list(_START_FIELDS)}")
    missing = [f for f in _START_REQUIRED if f not in start]
    if missing:
        raise ValueError(f"start: missing required field(s) {missing}")
    limits = {
        "lat_deg": (-90.0, 90.0),
        "lon_deg": (-180.0, 360.0),
        "alt_m": (-1000.0, 30000.0),
        "heading_deg": (-math.inf, math.inf),
        "airspeed_mps": (0.0, 1000.0),
        "roll_deg": (-90.0, 90.0),
        "gamma_deg": (-90.0, 90.0),
    }
    vals = {}
    for key in _START_FIELDS:
        if key not in start:
            vals[key] = 0.0
            continue
        v = start[key]
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"start: field {key!r} must be a real number; got {v!r}")
        x = float(v)
        lo, hi = limits[key]
        if key == "airspeed_mps":
            bad, rng = not (lo < x <= hi), f"({lo}, {hi}]"
        elif key in ("roll_deg", "gamma_deg"):
            bad, rng = not (lo < x < hi), f"({lo}, {hi})"
        else:
            bad, rng = not (math.isfinite(x) and lo <= x <= hi), f"[{lo}, {hi}] (finite)"
        if bad:
            raise ValueError(f"start: field {key!r} = {v!r} is outside the allowed range {rng}")
        vals[key] = x
    f64 = jnp.float64
    return PlanStart(
        lat_rad=jnp.asarray(math.radians(vals["lat_deg"]), f64),
        lon_rad=jnp.asarray(math.radians(vals["lon_deg"]), f64),
        alt_m=jnp.asarray(vals["alt_m"], f64),
        heading_rad=jnp.asarray(math.radians(vals["heading_deg"]), f64),
        airspeed_mps=jnp.asarray(vals["airspeed_mps"], f64),
        roll_rad=jnp.asarray(math.radians(vals["roll_deg"]), f64),
        yaw_rate_radps=jnp.asarray(0.0, f64),
        gamma_rad=jnp.asarray(math.radians(vals["gamma_deg"]), f64),
    )


# --- output -----------------------------------------------------------------------------------


class PlannedPath(NamedTuple):
    """The predicted flight path (one trajectory; S = ``max_steps``, N = route capacity).

    Per-sample arrays, shape (S,): sample k is the state at time ``time_s[k]``
    before step k, with the guidance command evaluated there; only samples
    with ``valid`` are part of the path (a prefix; the last valid sample is
    where the route ended, circling was detected or the steps ran out).

    Fields:
        time_s: (S,) time since the start [s].
        dt_s: (S,) length of step k [s] (0 after the end).
        lat_rad, lon_rad: (S,) position [rad].
        alt_m: (S,) altitude [m].
        heading_rad: (S,) heading ψ in (−π, π] [rad].
        roll_rad: (S,) roll φ [rad].
        yaw_rate_radps: (S,) body yaw rate r [rad/s].
        gamma_rad: (S,) flight-path angle γ [rad].
        airspeed_mps: (S,) true airspeed [m/s].
        wp_index: (S,) int32, active waypoint after this sample's switching.
        roll_des_rad, yaw_rate_des_radps, gamma_des_rad, airspeed_des_mps:
            (S,) guidance commands φ_D (4.13), r_D (4.9), γ_D (4.15), V_D.
        terrain_m: (S,) terrain height below (thesis (5.4)) [m].
        clearance_m: (S,) altitude − terrain height [m].
        on_map: (S,) bool, the sample lies on the terrain grid.
        valid: (S,) bool, the sample belongs to the path.
        arrival_time_s: (N,) interpolated time the tolerance circle of each
            waypoint was crossed [s]; NaN where not reached or unused.
        reached: (N,) bool, the waypoint was reached.
        waypoint_on_map: (N,) bool, the waypoint lies on the terrain grid
            (True for unused slots).
        finished: () bool, the last waypoint was reached.
        circling: () bool, a waypoint was found unreachable (circling).
        circling_wp: () int32, index of that waypoint (−1 if none).
        circling_time_s: () time of the detection [s] (NaN if none).
        truncated: () bool, the steps ran out before the route ended.
        crashed: () bool, a valid sample has clearance < 0.
        crash_time_s, crash_lat_rad, crash_lon_rad, crash_alt_m: () the
            interpolated first terrain contact (NaN if none).
        min_clearance_m: () smallest clearance on the path [m].
        min_clearance_time_s: () its time [s].
        n_valid: () int32, number of valid samples.
    """

    time_s: jax.Array
    dt_s: jax.Array
    lat_rad: jax.Array
    lon_rad: jax.Array
    alt_m: jax.Array
    heading_rad: jax.Array
    roll_rad: jax.Array
    yaw_rate_radps: jax.Array
    gamma_rad: jax.Array
    airspeed_mps: jax.Array
    wp_index: jax.Array
    roll_des_rad: jax.Array
    yaw_rate_des_radps: jax.Array
    gamma_des_rad: jax.Array
    airspeed_des_mps: jax.Array
    terrain_m: jax.Array
    clearance_m: jax.Array
    on_map: jax.Array
    valid: jax.Array
    arrival_time_s: jax.Array
    reached: jax.Array
    waypoint_on_map: jax.Array
    finished: jax.Array
    circling: jax.Array
    circling_wp: jax.Array
    circling_time_s: jax.Array
    truncated: jax.Array
    crashed: jax.Array
    crash_time_s: jax.Array
    crash_lat_rad: jax.Array
    crash_lon_rad: jax.Array
    crash_alt_m: jax.Array
    min_clearance_m: jax.Array
    min_clearance_time_s: jax.Array
    n_valid: jax.Array


# --- kernels ------------------------------------------------------------------------------------


def first_order_step(x, x_des, pole_per_s, dt_s) -> jax.Array:
    """One exact zero-order-hold step of a first-order lag, thesis (5.1).

    x_{k+1} = e^{−pT} x_k + (1 − e^{−pT}) x_D

    the exact solution over [0, T] of ẋ = p (x_D − x) with x_D held constant.
    Steps compose: n steps with lengths T_i and a constant x_D give
    x_D + (x_0 − x_D) e^{−p Σ T_i}.

    Args:
        x: () state x_k (any unit).
        x_des: () command x_D (same unit), held over the step.
        pole_per_s: () pole p > 0 [1/s] (a, b or c of (5.1)).
        dt_s: () step T ≥ 0 [s].

    Returns:
        () x_{k+1}.
    """
    decay = jnp.exp(-_f64(pole_per_s) * _f64(dt_s))
    return decay * _f64(x) + (1.0 - decay) * _f64(x_des)


def turn_rate_radps(roll_rad, yaw_rate_radps, airspeed_mps, g_mps2=guidance.G0_MPS2) -> jax.Array:
    """Heading rate of the planner's aircraft (module notes).

    ψ̇ = clip( g tan φ / V,  min(0, r / cos φ),  max(0, r / cos φ) )

    the coordinated-turn rate of the bank, thesis (4.11), limited to the rate
    the body yaw rate gives, thesis (4.12) (cos φ floored at 0.2, as in the
    guidance's turn compensation).

    Args:
        roll_rad: () roll φ [rad].
        yaw_rate_radps: () body yaw rate r [rad/s].
        airspeed_mps: () true airspeed V [m/s], > 0.
        g_mps2: () gravity [m/s²].

    Returns:
        () ψ̇ [rad/s].
    """
    phi = _f64(roll_rad)
    cos_phi = jnp.maximum(jnp.cos(phi), 0.2)
    rate_bank = g_mps2 * jnp.sin(phi) / (cos_phi * _f64(airspeed_mps))
    rate_yaw = _f64(yaw_rate_radps) / cos_phi
    return jnp.clip(rate_bank, jnp.minimum(rate_yaw, 0.0), jnp.maximum(rate_yaw, 0.0))


def fine_step_needed(distance_m, tolerance_m, airspeed_mps, dpsi_rad, dgamma_rad, droll_rad,
                     params: PlannerParams) -> jax.Array:
    """Step-size rule of the planner (thesis §5.1: 0.1 s near waypoints, 2 s in level flight).

    fine ⇔ (d − tol < V · t_near) ∨ |dψ| > dψ_fine ∨ |γ_D − γ| > dγ_fine ∨ |φ_D − φ| > dφ_fine;
    T = dt_min if fine else dt_max.

    Args:
        distance_m: () horizontal distance to the active waypoint [m].
        tolerance_m: () its tolerance radius [m].
        airspeed_mps: () true airspeed [m/s].
        dpsi_rad: () heading error dψ (4.8) [rad].
        dgamma_rad: () γ_D − γ [rad].
        droll_rad: () φ_D − φ [rad].
        params: :class:`PlannerParams` (thresholds).

    Returns:
        () bool, True where the fine step is to be taken.
    """
    near = _f64(distance_m) - _f64(tolerance_m) < _f64(airspeed_mps) * params.near_waypoint_time_s
    return (
        near
        | (jnp.abs(_f64(dpsi_rad)) > params.heading_fine_rad)
        | (jnp.abs(_f64(dgamma_rad)) > params.gamma_fine_rad)
        | (jnp.abs(_f64(droll_rad)) > params.roll_fine_rad)
    )


class _Kin(NamedTuple):
    time_s: jax.Array
    lat_rad: jax.Array
    lon_rad: jax.Array
    alt_m: jax.Array
    heading_rad: jax.Array
    roll_rad: jax.Array
    yaw_rate_radps: jax.Array
    gamma_rad: jax.Array
    airspeed_mps: jax.Array


def _propagate(s: _Kin, roll_des, r_des, gamma_des, v_des, gamma_pole, dt, params: PlannerParams, g_mps2,
               first_order_radii: bool) -> tuple[_Kin, jax.Array]:
    """One planner step: filters (5.1), heading by the trapezoid, position along the arc."""
    phi1 = first_order_step(s.roll_rad, roll_des, params.roll_pole_per_s, dt)
    r1 = first_order_step(s.yaw_rate_radps, r_des, params.yaw_rate_pole_per_s, dt)
    gam1 = first_order_step(s.gamma_rad, gamma_des, gamma_pole, dt)
    v_pole = jnp.where(s.airspeed_mps > v_des, params.airspeed_decel_pole_per_s, params.airspeed_pole_per_s)
    v1 = first_order_step(s.airspeed_mps, v_des, v_pole, dt)
    rate0 = turn_rate_radps(s.roll_rad, s.yaw_rate_radps, s.airspeed_mps, g_mps2)
    rate1 = turn_rate_radps(phi1, r1, v1, g_mps2)
    dpsi = 0.5 * (rate0 + rate1) * dt
    v_bar = 0.5 * (s.airspeed_mps + v1)
    gam_bar = 0.5 * (s.gamma_rad + gam1)
    chord = v_bar * jnp.cos(gam_bar) * dt * jnp.sinc(dpsi / (2.0 * jnp.pi))  # sinc(x) = sin(πx)/(πx)
    course = s.heading_rad + 0.5 * dpsi
    d_n = chord * jnp.cos(course)
    d_e = chord * jnp.sin(course)
    d_h = v_bar * jnp.sin(gam_bar) * dt
    h_mid = s.alt_m + 0.5 * d_h
    scale0 = earth.north_east_m_per_rad(s.lat_rad, h_mid, first_order=first_order_radii)
    lat_mid = s.lat_rad + 0.5 * d_n / scale0.north_m_per_rad
    scale = earth.north_east_m_per_rad(lat_mid, h_mid, first_order=first_order_radii)
    d_lon = d_e / scale.east_m_per_rad
    new = _Kin(
        time_s=s.time_s + dt,
        lat_rad=s.lat_rad + d_n / scale.north_m_per_rad,
        lon_rad=s.lon_rad + d_lon,
        alt_m=s.alt_m + d_h,
        heading_rad=earth.wrap_angle_rad(s.heading_rad + dpsi + d_lon * jnp.sin(lat_mid)),
        roll_rad=phi1,
        yaw_rate_radps=r1,
        gamma_rad=gam1,
        airspeed_mps=v1,
    )
    return new, jnp.abs(dpsi)


class _Carry(NamedTuple):
    kin: _Kin
    gstate: guidance.GuidanceState
    done: jax.Array
    prev_time_s: jax.Array
    prev_distance_m: jax.Array
    turn_since_switch_rad: jax.Array


class _Sample(NamedTuple):
    kin: _Kin
    dt_s: jax.Array
    wp_index: jax.Array
    roll_des_rad: jax.Array
    yaw_rate_des_radps: jax.Array
    gamma_des_rad: jax.Array
    airspeed_des_mps: jax.Array
    terrain_m: jax.Array
    on_map: jax.Array
    valid: jax.Array
    reached_wp: jax.Array
    reach_time_s: jax.Array
    circling_now: jax.Array
    finished_now: jax.Array


def _check_plan_inputs(route, start, grid, params, guidance_params, first_order_radii) -> None:
    if not isinstance(route, Route):
        raise ValueError(f"route must be a jaxnav.guidance.Route (see make_route); got {type(route).__name__}")
    if not isinstance(start, PlanStart):
        raise ValueError(f"start must be a PlanStart (see make_start); got {type(start).__name__}")
    if not isinstance(grid, terrain.TerrainGrid):
        raise ValueError(f"terrain must be a jaxnav.math.terrain.TerrainGrid; got {type(grid).__name__}")
    if not isinstance(params, PlannerParams):
        raise ValueError(f"params must be a PlannerParams; got {type(params).__name__}")
    if not isinstance(guidance_params, GuidanceParams):
        raise ValueError(f"guidance_params must be a GuidanceParams; got {type(guidance_params).__name__}")
    ms = params.max_steps
    if isinstance(ms, bool) or not isinstance(ms, (int, np.integer)) or ms < 2:
        raise ValueError(f"params.max_steps must be an integer ≥ 2 (static); got {ms!r}")
    if not isinstance(first_order_radii, (bool, np.bool_)):
        raise ValueError(f"first_order_radii must be a Python bool (static option); got {first_order_radii!r}")
    n = route.lat_rad.shape
    if len(n) != 1:
        raise ValueError(f"route arrays must be 1-D (one route; vmap for batches); got lat_rad shape {n}")
    for name in ("lon_rad", "alt_m", "airspeed_mps", "terrain_follow", "tolerance_m"):
        if getattr(route, name).shape != n:
            raise ValueError(f"route.{name} must have shape {n} like route.lat_rad; got {getattr(route, name).shape}")
    for name, value in start._asdict().items():
        if jnp.shape(value) != ():
            raise ValueError(f"start.{name} must be a scalar (one trajectory; vmap for batches); got shape {jnp.shape(value)}")


def plan(
    route: Route,
    start: PlanStart,
    grid: terrain.TerrainGrid,
    params: PlannerParams = PlannerParams(),
    guidance_params: GuidanceParams = GuidanceParams(),
    *,
    first_order_radii: bool = False,
) -> PlannedPath:
    """Preliminary flight path of a route, thesis §5.1 (pure, unbatched core).

    A ``lax.scan`` of ``params.max_steps`` samples. At sample k:

    1. the guidance laws of the closed loop, :func:`jaxnav.guidance.guidance_step`
       with GCAS off and α = β = 0 (so γ_T = θ = γ), give the waypoint
       switching and the commands φ_D (4.13), r_D (4.9), γ_D (4.15), V_D;
    2. the terrain height below (5.4), the clearance h − h_terrain, and the
       arrival time if a waypoint was just reached (interpolated);
    3. unreachable-waypoint detection (guidance circling flag, or a heading
       change of more than ``circling_turn_rad`` since the last switch);
    4. the step T = ``dt_min_s`` or ``dt_max_s`` (:func:`fine_step_needed`);
    5. the first-order filters (5.1) over T (:func:`first_order_step`; pole c
       of the active leg's TF logic) and the new heading and position
       (module notes).

    The path ends (later samples invalid and frozen) when the last waypoint
    is reached or a waypoint is found unreachable.

    Args:
        route: :class:`jaxnav.guidance.Route` (from ``make_route``).
        start: :class:`PlanStart`, the initial state.
        grid: :class:`jaxnav.math.terrain.TerrainGrid` for heights below the path.
        params: :class:`PlannerParams` (poles, step rule, margins, max_steps).
        guidance_params: :class:`jaxnav.guidance.GuidanceParams` of the
            closed loop whose path is predicted (``gcas_enabled`` is ignored).
        first_order_radii: static; thesis' first-order radii in the metre
            scaling (guidance and propagation) instead of exact WGS-84.

    Returns:
        :class:`PlannedPath`.

    Raises:
        ValueError: for inputs of the wrong type or shape, or a bad static
            ``max_steps``.
    """
    _check_plan_inputs(route, start, grid, params, guidance_params, first_order_radii)
    gp = guidance_params._replace(gcas_enabled=False)
    g_mps2 = _f64(gp.g_mps2)
    last = route.count - 1

    def height_fn(lat, lon):
        return terrain.height_m(grid, lat, lon)

    kin0 = _Kin(
        time_s=_f64(0.0),
        lat_rad=_f64(start.lat_rad),
        lon_rad=_f64(start.lon_rad),
        alt_m=_f64(start.alt_m),
        heading_rad=earth.wrap_angle_rad(start.heading_rad),
        roll_rad=_f64(start.roll_rad),
        yaw_rate_radps=_f64(start.yaw_rate_radps),
        gamma_rad=_f64(start.gamma_rad),
        airspeed_mps=_f64(start.airspeed_mps),
    )
    carry0 = _Carry(
        kin=kin0,
        gstate=guidance.init_guidance_state(),
        done=jnp.asarray(False),
        prev_time_s=_f64(0.0),
        prev_distance_m=_f64(jnp.inf),
        turn_since_switch_rad=_f64(0.0),
    )

    def body(carry: _Carry, _):
        s = carry.kin
        gs = carry.gstate
        v_ned = s.airspeed_mps * jnp.stack(
            [jnp.cos(s.gamma_rad) * jnp.cos(s.heading_rad), jnp.cos(s.gamma_rad) * jnp.sin(s.heading_rad),
             -jnp.sin(s.gamma_rad)]
        )
        nav = guidance.NavInputs(
            lat_rad=s.lat_rad, lon_rad=s.lon_rad, alt_m=s.alt_m, vel_ned_mps=v_ned, yaw_rad=s.heading_rad,
            pitch_rad=s.gamma_rad, roll_rad=s.roll_rad, alpha_rad=_f64(0.0), beta_rad=_f64(0.0),
            airspeed_mps=s.airspeed_mps,
        )
        idx_pre = jnp.clip(gs.wp_index, 0, last)
        gs_new, cmd = guidance.guidance_step(gs, nav, route, gp, height_fn, first_order_radii=first_order_radii)

        # 2. arrival (distance to the waypoint active before this sample, as the guidance measures it)
        off = earth.delta_north_east_m(s.lat_rad, s.lon_rad, route.lat_rad[idx_pre], route.lon_rad[idx_pre],
                                       s.alt_m, first_order=first_order_radii)
        d_pre = jnp.sqrt(off.north_m**2 + off.east_m**2)
        tol = route.tolerance_m[idx_pre]
        reached = (gs_new.wp_index != gs.wp_index) | (gs_new.finished & ~gs.finished)
        d_prev = carry.prev_distance_m
        closing = jnp.isfinite(d_prev) & (d_prev > d_pre)
        denom = jnp.where(closing, d_prev - d_pre, 1.0)
        frac = jnp.where(closing, jnp.clip((jnp.where(closing, d_prev, tol) - tol) / denom, 0.0, 1.0), 1.0)
        reach_time = carry.prev_time_s + frac * (s.time_s - carry.prev_time_s)
        switched = gs_new.wp_index != gs.wp_index

        # 3. terrain and unreachable waypoint
        h_ter = terrain.height_m(grid, s.lat_rad, s.lon_rad)
        on_map = terrain.inside(grid, s.lat_rad, s.lon_rad)
        turn_acc = jnp.where(switched, 0.0, carry.turn_since_switch_rad)
        circling = (gs_new.circling | (turn_acc > params.circling_turn_rad)) & ~gs_new.finished
        done_now = carry.done | gs_new.finished | circling

        # 4. step size
        tf = route.terrain_follow[cmd.wp_index]
        fine = fine_step_needed(cmd.distance_m, route.tolerance_m[cmd.wp_index], s.airspeed_mps, cmd.dpsi_rad,
                                cmd.gamma_des_rad - s.gamma_rad, cmd.roll_des_rad - s.roll_rad, params)
        dt = jnp.where(done_now, 0.0, jnp.where(fine, params.dt_min_s, params.dt_max_s))

        # 5. filters and new states
        gamma_pole = jnp.where(tf, params.gamma_pole_tf_per_s, params.gamma_pole_per_s)
        kin1, abs_dpsi = _propagate(s, cmd.roll_des_rad, cmd.yaw_rate_des_radps, cmd.gamma_des_rad,
                                    cmd.airspeed_des_mps, gamma_pole, dt, params, g_mps2, first_order_radii)

        valid = ~carry.done
        sample = _Sample(
            kin=s,
            dt_s=jnp.where(valid, dt, 0.0),
            wp_index=cmd.wp_index,
            roll_des_rad=cmd.roll_des_rad,
            yaw_rate_des_radps=cmd.yaw_rate_des_radps,
            gamma_des_rad=cmd.gamma_des_rad,
            airspeed_des_mps=cmd.airspeed_des_mps,
            terrain_m=h_ter,
            on_map=on_map,
            valid=valid,
            reached_wp=jnp.where(valid & reached, idx_pre, -1).astype(jnp.int32),
            reach_time_s=reach_time,
            circling_now=valid & circling,
            finished_now=valid & gs_new.finished,
        )
        new_carry = _Carry(
            kin=kin1,
            gstate=gs_new,
            done=done_now,
            prev_time_s=s.time_s,
            prev_distance_m=cmd.distance_m,
            turn_since_switch_rad=turn_acc + abs_dpsi,
        )
        new_carry = jax.tree_util.tree_map(lambda old, new: jnp.where(carry.done, old, new), carry, new_carry)
        return new_carry, sample

    _, smp = jax.lax.scan(body, carry0, None, length=params.max_steps)

    valid = smp.valid
    k = smp.kin
    clearance = k.alt_m - smp.terrain_m

    # arrival times
    n_wp = route.lat_rad.shape[0]
    wp_ids = jnp.arange(n_wp, dtype=jnp.int32)
    hit = smp.reached_wp[None, :] == wp_ids[:, None]
    reached_wp = jnp.any(hit, axis=1)
    arrival = jnp.max(jnp.where(hit, smp.reach_time_s[None, :], -jnp.inf), axis=1)
    arrival = jnp.where(reached_wp, arrival, jnp.nan)

    # circling
    circling = jnp.any(smp.circling_now)
    i_circ = jnp.argmax(smp.circling_now)
    circling_wp = jnp.where(circling, smp.wp_index[i_circ], -1).astype(jnp.int32)
    circling_time = jnp.where(circling, k.time_s[i_circ], jnp.nan)
    finished = jnp.any(smp.finished_now)

    # crash: first valid sample below the terrain, interpolated from the previous one
    below = valid & (clearance < 0.0)
    crashed = jnp.any(below)
    i_c = jnp.argmax(below)
    i_p = jnp.maximum(i_c - 1, 0)
    c1 = clearance[i_c]
    c0 = clearance[i_p]
    has_prev = (i_c > 0) & (c0 >= 0.0)
    denom = jnp.where(has_prev, c0 - c1, 1.0)
    w = jnp.where(has_prev, c0 / denom, 1.0)  # weight of sample i_c

    def at_crash(x):
        return jnp.where(crashed, x[i_p] + w * (x[i_c] - x[i_p]), jnp.nan)

    big = jnp.finfo(jnp.float64).max
    masked_clear = jnp.where(valid, clearance, big)
    i_min = jnp.argmin(masked_clear)

    return PlannedPath(
        time_s=k.time_s,
        dt_s=smp.dt_s,
        lat_rad=k.lat_rad,
        lon_rad=k.lon_rad,
        alt_m=k.alt_m,
        heading_rad=k.heading_rad,
        roll_rad=k.roll_rad,
        yaw_rate_radps=k.yaw_rate_radps,
        gamma_rad=k.gamma_rad,
        airspeed_mps=k.airspeed_mps,
        wp_index=smp.wp_index,
        roll_des_rad=smp.roll_des_rad,
        yaw_rate_des_radps=smp.yaw_rate_des_radps,
        gamma_des_rad=smp.gamma_des_rad,
        airspeed_des_mps=smp.airspeed_des_mps,
        terrain_m=smp.terrain_m,
        clearance_m=clearance,
        on_map=smp.on_map,
        valid=valid,
        arrival_time_s=arrival,
        reached=reached_wp,
        waypoint_on_map=terrain.inside(grid, route.lat_rad, route.lon_rad) | ~route.mask,
        finished=finished,
        circling=circling,
        circling_wp=circling_wp,
        circling_time_s=circling_time,
        truncated=~finished & ~circling,
        crashed=crashed,
        crash_time_s=at_crash(k.time_s),
        crash_lat_rad=at_crash(k.lat_rad),
        crash_lon_rad=at_crash(k.lon_rad),
        crash_alt_m=at_crash(k.alt_m),
        min_clearance_m=clearance[i_min],
        min_clearance_time_s=k.time_s[i_min],
        n_valid=jnp.sum(valid, dtype=jnp.int32),
    )


_plan_jit = jax.jit(plan, static_argnames=("first_order_radii",))


# --- user layer: report ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class CrashWarning:
    """Predicted terrain impact (first sample with clearance < 0, interpolated).

    Fields:
        time_s: time of the impact [s].
        lat_deg, lon_deg: position [deg].
        alt_m: altitude there [m].
    """

    time_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclasses.dataclass(frozen=True)
class ClearanceWarning:
    """A stretch of the path with clearance below the warning margin.

    Fields:
        start_time_s, end_time_s: first and last sample of the stretch [s].
        min_clearance_m: smallest clearance in it [m] (negative: below ground).
        time_s: time of that minimum [s].
        lat_deg, lon_deg: position of that minimum [deg].
    """

    start_time_s: float
    end_time_s: float
    min_clearance_m: float
    time_s: float
    lat_deg: float
    lon_deg: float


@dataclasses.dataclass(frozen=True)
class PlanReport:
    """Human-readable summary of a :class:`PlannedPath` (host side, Python values).

    Fields:
        terrain_name: the terrain's name.
        n_waypoints: number of waypoints in the route.
        arrival_times_s: per waypoint, the arrival time [s] or ``None``.
        waypoints_deg: per waypoint, (lat_deg, lon_deg, alt_m).
        finished: the last waypoint is reached.
        truncated: the steps ran out first.
        duration_s: time of the last valid sample [s].
        crash: :class:`CrashWarning` or ``None``.
        clearance_warnings: list of :class:`ClearanceWarning`.
        clearance_warning_m: the warning margin used [m].
        unreachable_waypoint: index of the waypoint found unreachable (circling) or ``None``.
        circling_time_s: time of that detection [s] or ``None``.
        waypoints_off_map: indices of waypoints outside the terrain grid.
        off_map_time_s: first time the path leaves the grid [s] or ``None``.
        warnings: every warning as a sentence.
    """

    terrain_name: str
    n_waypoints: int
    arrival_times_s: tuple
    waypoints_deg: tuple
    finished: bool
    truncated: bool
    duration_s: float
    crash: CrashWarning | None
    clearance_warnings: tuple
    clearance_warning_m: float
    unreachable_waypoint: int | None
    circling_time_s: float | None
    waypoints_off_map: tuple
    off_map_time_s: float | None
    warnings: tuple

    @property
    def ok(self) -> bool:
        """True when the route ends at its last waypoint with no warning."""
        return self.finished and not self.warnings

    def __str__(self) -> str:
        lines = [
            f"Preliminary flight path over terrain {self.terrain_name!r}: "
            f"{'route completed' if self.finished else 'route NOT completed'} in {self.duration_s:.1f} s",
            "  wp   lat [deg]    lon [deg]    alt [m]   arrival [s]",
        ]
        for i, ((lat, lon, alt), t) in enumerate(zip(self.waypoints_deg, self.arrival_times_s)):
            ts = f"{t:11.1f}" if t is not None else "    not reached"
            lines.append(f"  {i:2d}  {lat:10.5f}  {lon:11.5f}  {alt:8.0f}  {ts}")
        if self.warnings:
            lines.append("Warnings:")
            lines.extend(f"  - {w}" for w in self.warnings)
        else:
            lines.append("No warnings.")
        return "\n".join(lines)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) indices of the runs of True in a 1-D bool array."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2])]


def _report(path: PlannedPath, route: Route, grid: terrain.TerrainGrid, params: PlannerParams) -> PlanReport:
    p = jax.tree_util.tree_map(np.asarray, path)
    n = int(route.count)
    valid = p.valid
    deg = np.degrees
    wps = tuple(
        (float(deg(route.lat_rad[i])), float(deg(route.lon_rad[i])), float(route.alt_m[i])) for i in range(n)
    )
    arrivals = tuple(float(p.arrival_time_s[i]) if bool(p.reached[i]) else None for i in range(n))
    t_end = float(p.time_s[valid][-1]) if valid.any() else 0.0
    warnings = []

    crash = None
    if bool(p.crashed):
        crash = CrashWarning(float(p.crash_time_s), float(deg(p.crash_lat_rad)), float(deg(p.crash_lon_rad)),
                             float(p.crash_alt_m))
        warnings.append(
            f"CRASH: the path hits the terrain at t = {crash.time_s:.1f} s, lat {crash.lat_deg:.5f}°, "
            f"lon {crash.lon_deg:.5f}°, altitude {crash.alt_m:.0f} m."
        )

    margin = float(params.clearance_warning_m)
    clearance_warnings = []
    low = valid & (p.clearance_m < margin)
    for a, b in _runs(low):
        j = a + int(np.argmin(p.clearance_m[a : b + 1]))
        cw = ClearanceWarning(float(p.time_s[a]), float(p.time_s[b]), float(p.clearance_m[j]), float(p.time_s[j]),
                              float(deg(p.lat_rad[j])), float(deg(p.lon_rad[j])))
        clearance_warnings.append(cw)
        warnings.append(
            f"low clearance: {cw.min_clearance_m:.0f} m above the terrain at t = {cw.time_s:.1f} s "
            f"(lat {cw.lat_deg:.5f}°, lon {cw.lon_deg:.5f}°); below {margin:.0f} m from t = "
            f"{cw.start_time_s:.1f} s to {cw.end_time_s:.1f} s."
        )

    unreachable = None
    circ_t = None
    if bool(p.circling):
        unreachable = int(p.circling_wp)
        circ_t = float(p.circling_time_s)
        warnings.append(
            f"waypoint {unreachable} unreachable: the path circles it without getting closer "
            f"(detected at t = {circ_t:.1f} s); separate the waypoints, lower the airspeed or enlarge the tolerance."
        )

    off_wps = tuple(i for i in range(n) if not bool(p.waypoint_on_map[i]))
    for i in off_wps:
        warnings.append(
            f"waypoint {i} (lat {wps[i][0]:.5f}°, lon {wps[i][1]:.5f}°) lies outside the terrain map {grid.name!r}."
        )
    off = valid & ~p.on_map
    off_t = float(p.time_s[np.argmax(off)]) if off.any() else None
    if off_t is not None:
        warnings.append(
            f"the path leaves the terrain map {grid.name!r} at t = {off_t:.1f} s; "
            "terrain heights beyond its edge are not known (clamped to the edge)."
        )
    if bool(p.truncated):
        warnings.append(
            f"plan truncated: max_steps = {params.max_steps} used up at t = {t_end:.1f} s "
            "before the last waypoint; raise PlannerParams.max_steps."
        )

    return PlanReport(
        terrain_name=grid.name,
        n_waypoints=n,
        arrival_times_s=arrivals,
        waypoints_deg=wps,
        finished=bool(p.finished),
        truncated=bool(p.truncated),
        duration_s=t_end,
        crash=crash,
        clearance_warnings=tuple(clearance_warnings),
        clearance_warning_m=margin,
        unreachable_waypoint=unreachable,
        circling_time_s=circ_t,
        waypoints_off_map=off_wps,
        off_map_time_s=off_t,
        warnings=tuple(warnings),
    )


def _check_params_values(params: PlannerParams) -> None:
    for f in dataclasses.fields(PlannerParams):
        if f.name == "max_steps":
            continue
        v = getattr(params, f.name)
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"PlannerParams.{f.name} must be a real number; got {v!r}") from None
        if not math.isfinite(x) or (x <= 0.0 and f.name != "clearance_warning_m"):
            raise ValueError(f"PlannerParams.{f.name} must be finite and > 0; got {v!r}")
    if float(params.dt_min_s) > float(params.dt_max_s):
        raise ValueError(f"PlannerParams.dt_min_s ({params.dt_min_s}) must not exceed dt_max_s ({params.dt_max_s})")
    if float(params.near_waypoint_time_s) < float(params.dt_max_s):
        raise ValueError(
            f"PlannerParams.near_waypoint_time_s ({params.near_waypoint_time_s}) must be ≥ dt_max_s "
            f"({params.dt_max_s}) so that a coarse step cannot jump over a tolerance circle"
        )


def plan_route(
    waypoints,
    start,
    terrain_map="jacksboro",
    *,
    params: PlannerParams | None = None,
    guidance_params: GuidanceParams | None = None,
    first_order_radii: bool = False,
) -> tuple[PlannedPath, PlanReport]:
    """Plan a route and report its warnings in words (thesis §5.1; user layer).

    Runs the jitted :func:`plan` and summarises it in a :class:`PlanReport`:
    arrival time at each waypoint, predicted crash (time and position),
    stretches with clearance below ``params.clearance_warning_m``, an
    unreachable (circled) waypoint, waypoints and path off the terrain map,
    and truncation. ``print(report)`` gives the table and the warnings.

    Args:
        waypoints: a :class:`jaxnav.guidance.Route`, or a list of waypoints in
            degrees as accepted by :func:`jaxnav.guidance.make_route`.
        start: a :class:`PlanStart`, or a mapping in degrees as accepted by
            :func:`make_start`.
        terrain_map: a :class:`jaxnav.math.terrain.TerrainGrid` or the name of a
            shipped terrain (:data:`jaxnav.math.terrain.TERRAIN_NAMES`).
        params: :class:`PlannerParams` (default ``PlannerParams()``).
        guidance_params: :class:`jaxnav.guidance.GuidanceParams` (default
            ``GuidanceParams()``).
        first_order_radii: static option of :func:`plan`.

    Returns:
        (:class:`PlannedPath`, :class:`PlanReport`).

    Raises:
        ValueError: for bad waypoints, start, terrain name or parameters.
    """
    route = waypoints if isinstance(waypoints, Route) else guidance.make_route(waypoints)
    st = start if isinstance(start, PlanStart) else make_start(start)
    if isinstance(terrain_map, str):
        grid = terrain.load_terrain(terrain_map)
    elif isinstance(terrain_map, terrain.TerrainGrid):
        grid = terrain_map
    else:
        raise ValueError(
            f"terrain_map must be a TerrainGrid or one of {terrain.TERRAIN_NAMES}; got {type(terrain_map).__name__}"
        )
    params = PlannerParams() if params is None else params
    guidance_params = GuidanceParams() if guidance_params is None else guidance_params
    if not isinstance(params, PlannerParams):
        raise ValueError(f"params must be a PlannerParams; got {type(params).__name__}")
    _check_params_values(params)
    path = _plan_jit(route, st, grid, params, guidance_params, first_order_radii=first_order_radii)
    return path, _report(path, route, grid, params)
