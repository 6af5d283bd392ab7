"""Waypoint guidance and ground-collision avoidance (thesis §4.2.1 and §4.2.2).

The guidance turns the navigation solution and a route of waypoints into
reference signals for the autopilot, once per controller sample:

* **course** (thesis (4.5)–(4.13)): metre offsets to the active waypoint,
  desired yaw ψ_D = atan2(east, north), heading error dψ with the
  always-turn-right rule near ±π, desired body yaw rate
  r_D = dψ / (K · distance) limited in magnitude, and the coordinated-turn
  roll φ_D = asin(V_T r_D / g) limited to a maximum bank;
* **altitude** (thesis (4.14)–(4.17)): desired flight-path angle
  γ_D = atan(h_diff / (K_h · distance)) limited, true flight-path angle
  γ_T = θ − α cos φ − β sin φ, and from Δγ = γ_D − γ_T a normal load-factor
  demand n_z (and the equivalent body-z acceleration) limited to −1…5 g in
  waypoint mode and −2…9 g in terrain-follow (TF) mode; the command also
  carries the limits of its mode (``nz_min_g``, ``nz_max_g``), which the
  autopilot's command limiter keeps the *flown* n_z within
  (:mod:`jaxnav.control`);
* **waypoint switching**: a waypoint is reached when the *horizontal*
  distance is below its tolerance (altitude is not required); the last one
  sets ``finished``, after which the heading at that moment and the last
  waypoint's altitude and airspeed are held (the aircraft flies on: a route
  planned into the ground ends in the ground, :class:`jaxnav.sim.Health`);
* **GCAS** (thesis §4.2.2): the position ``gcas_horizon_s`` ahead is
  predicted by straight-line extrapolation of the NED velocity; if the
  predicted height above the terrain there is below ``gcas_threshold_m`` the
  guidance switches to loadfactor mode and demands a load-factor vector of
  magnitude ``gcas_nmax_g`` pointing up (−z of L), resolved into body axes;
* **health**: a circling detector (heading change accumulated while the
  distance to the active waypoint makes no progress) raises ``circling``.

Everything works on ONE trajectory and is free of Python branching on values
(``jnp.where``/``clip`` only), so :func:`guidance_step` can be jitted,
vmapped and differentiated. The static options (radius model, source of γ_T)
are keyword arguments; every number is a leaf of :class:`GuidanceParams`.

Load factor and body-z acceleration (signs). Body axes are x nose, y right
wing, z down. The accelerometers sense the specific force f_b = a_b − g_b
(a_b the kinematic acceleration, g_b = C_lb (0, 0, g) gravity in body
axes). The normal load factor is n_z = −f_z / g (1 in level flight, positive
when the lift pulls towards −z_b). The body-z acceleration handed to the
pitch loop, ``az_des_body_mps2``, is the *kinematic* acceleration
a_z = f_z + g cos θ cos φ = −g (n_z − cos θ cos φ) (positive down), so that
the thesis' pitch-rate reference q_des = −a_z,des / U (4.18) gives the
correct flight-path rate. Because n_z includes the 1/cos φ needed to hold
the flight path in a bank, q_des = −a_z,des / U already contains the
thesis' roll compensation (g / V_T) tan φ sin φ (4.19): a pitch loop driven
by ``az_des_body_mps2`` must not add (4.19) again (one driven by Δγ alone
would).

Example:
    >>> import jax.numpy as jnp
    >>> from jaxnav import guidance
    >>> route = guidance.make_route([
    ...     {"lat_deg": 58.45, "lon_deg": 15.0, "alt_m": 1000.0, "airspeed_mps": 200.0}])
    >>> nav = guidance.NavInputs(
    ...     lat_rad=jnp.deg2rad(58.4), lon_rad=jnp.deg2rad(15.0), alt_m=1000.0,
    ...     vel_ned_mps=jnp.array([200.0, 0.0, 0.0]), yaw_rad=0.0, pitch_rad=0.0,
    ...     roll_rad=0.0, alpha_rad=0.0, beta_rad=0.0, airspeed_mps=200.0)
    >>> state, cmd = guidance.guidance_step(
    ...     guidance.init_guidance_state(), nav, route, guidance.GuidanceParams(),
    ...     lambda lat, lon: 0.0 * lat)
    >>> round(float(cmd.heading_des_rad), 6), int(cmd.mode)
    (0.0, 0)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav.math import earth, rotations
from jaxnav._config import f64 as _f64

__all__ = [
    "G0_MPS2",
    "MODE_WAYPOINT",
    "MODE_LOADFACTOR",
    "DEFAULT_TOLERANCE_M",
    "Route",
    "make_route",
    "NavInputs",
    "GuidanceParams",
    "GuidanceState",
    "GuidanceCommand",
    "init_guidance_state",
    "desired_heading_rad",
    "heading_error_rad",
    "desired_yaw_rate_radps",
    "coordinated_turn_roll_rad",
    "desired_flight_path_angle_rad",
    "true_flight_path_angle_rad",
    "flight_path_angle_from_velocity_rad",
    "normal_load_factor_command_g",
    "body_z_acceleration_mps2",
    "predict_position",
    "gcas_avoidance_vector_b_g",
    "guidance_step",
]

G0_MPS2 = 9.80665
"""Standard gravity g0 [m/s²] (CGPM 1901; the thesis prints 9.8066), the unit of load factor."""

MODE_WAYPOINT = 0
"""Guidance mode: waypoint navigation (thesis §4.2.1, autopilot §4.3)."""
MODE_LOADFACTOR = 1
"""Guidance mode: loadfactor / GCAS avoidance (thesis §4.2.2, autopilot §4.4)."""

DEFAULT_TOLERANCE_M = 200.0
"""Default horizontal radius within which a waypoint counts as reached [m] (thesis §4.2.1)."""

_GAMMA_SOURCES = ("thesis", "velocity")
_MIN_DISTANCE_M = 1.0  # floor of the distance in the divisions of (4.9) and (4.15)
_MIN_COS_ROLL = 0.2  # floor of cos φ in the 1/cos φ turn compensation (φ ≈ 78°)


# --- route -------------------------------------------------------------------------


class Route(NamedTuple):
    """A route of waypoints as fixed-shape arrays (thesis §4.2.1).

    Arrays have length N = the route's capacity; only the first ``count`` are
    used (the rest repeat the last waypoint, so every gather is safe). Build
    it with :func:`make_route`.

    Attributes:
        lat_rad: (N,) float64, desired geodetic latitude l_D [rad].
        lon_rad: (N,) float64, desired longitude L_D [rad].
        alt_m: (N,) float64, desired altitude h_D [m].
        airspeed_mps: (N,) float64, desired true airspeed [m/s].
        terrain_follow: (N,) bool, TF logic: wider load-factor limits and
            a more aggressive altitude loop on the leg to this waypoint.
        tolerance_m: (N,) float64, horizontal reach radius [m].
        count: () int32, number of waypoints in use (≥ 1).
    """

    lat_rad: jax.Array
    lon_rad: jax.Array
    alt_m: jax.Array
    airspeed_mps: jax.Array
    terrain_follow: jax.Array
    tolerance_m: jax.Array
    count: jax.Array

    @property
    def mask(self) -> jax.Array:
        """(N,) bool, True for the waypoints in use."""
        return jnp.arange(self.lat_rad.shape[-1], dtype=jnp.int32) < self.count[..., None]


_WAYPOINT_FIELDS = ("lat_deg", "lon_deg", "alt_m", "airspeed_mps", "terrain_follow", "tolerance_m")
_REQUIRED_FIELDS = _WAYPOINT_FIELDS[:4]


def _number(i: int, field: str, value, lo: float, hi: float, *, lo_open: bool = False) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"waypoint {i}: field {field!r} must be a real number; got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"waypoint {i}: field {field!r} must be finite; got {value!r}")
    bad_lo = x <= lo if lo_open else x < lo
    if bad_lo or x > hi:
        left = "(" if lo_open else "["
        raise ValueError(f"waypoint {i}: field {field!r} = {value!r} is outside the allowed range {left}{lo}, {hi}]")
    return x


def make_route(waypoints: Sequence, *, max_waypoints: int | None = None) -> Route:
    """Build a :class:`Route` from waypoints given in degrees (the edge of jaxnav).

    Each waypoint is a mapping with the keys ``lat_deg`` [°, −90…90],
    ``lon_deg`` [°, −180…360], ``alt_m`` [m, −1000…30000], ``airspeed_mps``
    [m/s, > 0 and ≤ 1000], and optionally ``terrain_follow`` (bool, default
    False) and ``tolerance_m`` [m, > 0, default 200 — thesis §4.2.1]; or a
    tuple ``(lat_deg, lon_deg, alt_m, airspeed_mps[, terrain_follow[,
    tolerance_m]])``.

    Args:
        waypoints: non-empty sequence of waypoints as above.
        max_waypoints: capacity N of the arrays (so routes of different
            lengths can be stacked and vmapped); default ``len(waypoints)``.

    Returns:
        :class:`Route`, angles in radians, unused slots repeating the last
        waypoint.

    Raises:
        ValueError: naming the waypoint index and field for a missing,
            unknown, non-numeric, non-finite or out-of-range value, or for an
            empty route or too small ``max_waypoints``.
    """
    if isinstance(waypoints, (str, bytes, Mapping)) or not isinstance(waypoints, Sequence):
        raise ValueError(f"waypoints must be a list of waypoint dicts or tuples; got {type(waypoints).__name__}")
    if len(waypoints) == 0:
        raise ValueError("waypoints must contain at least one waypoint; got an empty list")
    n_used = len(waypoints)
    if max_waypoints is None:
        max_waypoints = n_used
    if isinstance(max_waypoints, bool) or not isinstance(max_waypoints, (int, np.integer)) or max_waypoints < n_used:
        raise ValueError(
            f"max_waypoints must be an integer ≥ the number of waypoints ({n_used}); got {max_waypoints!r}"
        )

    rows = []
    for i, wp in enumerate(waypoints):
        if isinstance(wp, Mapping):
            unknown = sorted(set(wp) - set(_WAYPOINT_FIELDS))
            if unknown:
                raise ValueError(
                    f"waypoint {i}: unknown field(s) {unknown}; allowed fields are {list(_WAYPOINT_FIELDS)}"
                )
            missing = [f for f in _REQUIRED_FIELDS if f not in wp]
            if missing:
                raise ValueError(f"waypoint {i}: missing required field(s) {missing}")
            d = dict(wp)
        elif isinstance(wp, (tuple, list)):
            if not 4 <= len(wp) <= 6:
                raise ValueError(
                    f"waypoint {i}: a tuple must have 4 to 6 entries {list(_WAYPOINT_FIELDS)}; got {len(wp)}"
                )
            d = dict(zip(_WAYPOINT_FIELDS, wp))
        else:
            raise ValueError(f"waypoint {i}: must be a dict or a tuple; got {type(wp).__name__}")
        tf = d.get("terrain_follow", False)
        if not isinstance(tf, (bool, np.bool_)):
            raise ValueError(f"waypoint {i}: field 'terrain_follow' must be a bool; got {tf!r}")
        rows.append(
            (
                math.radians(_number(i, "lat_deg", d["lat_deg"], -90.0, 90.0)),
                math.radians(_number(i, "lon_deg", d["lon_deg"], -180.0, 360.0)),
                _number(i, "alt_m", d["alt_m"], -1000.0, 30000.0),
                _number(i, "airspeed_mps", d["airspeed_mps"], 0.0, 1000.0, lo_open=True),
                bool(tf),
                _number(i, "tolerance_m", d.get("tolerance_m", DEFAULT_TOLERANCE_M), 0.0, 1.0e6, lo_open=True),
            )
        )
    rows += [rows[-1]] * (max_waypoints - n_used)
    cols = list(zip(*rows))
    f64 = jnp.float64
    return Route(
        lat_rad=jnp.asarray(cols[0], f64),
        lon_rad=jnp.asarray(cols[1], f64),
        alt_m=jnp.asarray(cols[2], f64),
        airspeed_mps=jnp.asarray(cols[3], f64),
        terrain_follow=jnp.asarray(cols[4], jnp.bool_),
        tolerance_m=jnp.asarray(cols[5], f64),
        count=jnp.asarray(n_used, jnp.int32),
    )


# --- inputs, parameters, state, outputs ----------------------------------------------


class NavInputs(NamedTuple):
    """What the guidance reads from the navigation solution (one trajectory).

    Attributes:
        lat_rad: () geodetic latitude l_C [rad].
        lon_rad: () longitude L_C [rad].
        alt_m: () altitude h_C [m].
        vel_ned_mps: (3,) velocity over the earth in NED [m/s].
        yaw_rad: () Euler yaw ψ_C [rad] (the current course of (4.8)).
        pitch_rad: () Euler pitch θ [rad].
        roll_rad: () Euler roll φ [rad].
        alpha_rad: () angle of attack α [rad].
        beta_rad: () sideslip angle β [rad].
        airspeed_mps: () true airspeed V_T [m/s].
    """

    lat_rad: jax.Array
    lon_rad: jax.Array
    alt_m: jax.Array
    vel_ned_mps: jax.Array
    yaw_rad: jax.Array
    pitch_rad: jax.Array
    roll_rad: jax.Array
    alpha_rad: jax.Array
    beta_rad: jax.Array
    airspeed_mps: jax.Array


class GuidanceParams(NamedTuple):
    """Guidance gains and limits (every field is a traced, differentiable leaf).

    Defaults are plausible for a fighter at 120–280 m/s; they are starting
    values for the autopilot, not the thesis' (unprinted) tuning.

    Attributes:
        dt_s: controller sample time [s] (thesis: 0.01 s).
        course_gain_s_per_m: K of (4.9) [s/m]; K · distance is the time
            allowed for the heading change (0.002 s/m: 10 s at 5 km).
        yaw_rate_max_radps: upper limit of |r_D| (4.9) [rad/s].
        yaw_rate_min_radps: lower limit of |r_D| (4.9) [rad/s] ("to avoid
            barely existent turns"); it fades in linearly over
            |dψ| < yaw_rate_min_radps · heading_hold_time_s so r_D stays
            continuous through dψ = 0.
        heading_hold_time_s: time constant of that fade-in [s].
        right_turn_threshold_rad: |dψ| at and above which the turn is always
            to the right (thesis §4.2.1: 0.95π).
        roll_max_rad: limit of |φ_D| (4.13) [rad].
        altitude_gain: K_h of (4.15) [-]; γ_D aims at the waypoint altitude
            after K_h of the remaining distance.
        gamma_min_rad, gamma_max_rad: limits of γ_D (4.15) [rad].
        gamma_gain_wp_per_s, gamma_gain_tf_per_s: aggressiveness of (4.17):
            the demanded flight-path rate is gain · Δγ [1/s], waypoint and TF.
        nz_min_wp_g, nz_max_wp_g: load-factor limits in waypoint mode [g]
            (thesis §4.2.1.2: −1…5 g).
        nz_min_tf_g, nz_max_tf_g: load-factor limits in TF mode [g] (−2…9 g).
        nz_min_lf_g, nz_max_lf_g: normal load-factor limits in loadfactor
            mode [g] (thesis Fig. 4.10: −2…9 g).
        hold_distance_m: distance used in (4.9) and (4.15) after the route
            is finished (heading and altitude hold) [m].
        gcas_enabled: bool, GCAS on/off.
        gcas_horizon_s: prediction time n of §4.2.2 [s] (thesis example 1.5 s).
        gcas_threshold_m: predicted height above terrain that triggers GCAS
            [m] (thesis example 20 m).
        gcas_nmax_g: magnitude of the avoidance load-factor vector [g]
            (thesis example 9 g).
        gcas_hysteresis_m: extra predicted clearance above the threshold
            needed before recovery [m].
        gcas_recovery_gamma_rad: γ_T must exceed this (climbing) for recovery [rad].
        gcas_recovery_time_s: both recovery conditions must hold this long [s].
        circling_threshold_rad: accumulated heading change without progress
            towards the waypoint that raises ``circling`` [rad] (two turns).
        circling_progress_m: a new closest distance counts as progress only
            if it beats the previous one by this much [m].
        g_mps2: gravity in the turn and load-factor relations [m/s²].
    """

    dt_s: float = 0.01
    course_gain_s_per_m: float = 0.002
    yaw_rate_max_radps: float = 0.15
    yaw_rate_min_radps: float = math.radians(1.0)
    heading_hold_time_s: float = 5.0
    right_turn_threshold_rad: float = 0.95 * math.pi
    roll_max_rad: float = math.radians(60.0)
    altitude_gain: float = 0.5
    gamma_min_rad: float = math.radians(-15.0)
    gamma_max_rad: float = math.radians(20.0)
    gamma_gain_wp_per_s: float = 0.5
    gamma_gain_tf_per_s: float = 1.5
    nz_min_wp_g: float = -1.0
    nz_max_wp_g: float = 5.0
    nz_min_tf_g: float = -2.0
    nz_max_tf_g: float = 9.0
    nz_min_lf_g: float = -2.0
    nz_max_lf_g: float = 9.0
    hold_distance_m: float = 3000.0
    gcas_enabled: bool = True
    gcas_horizon_s: float = 1.5
    gcas_threshold_m: float = 20.0
    gcas_nmax_g: float = 9.0
    gcas_hysteresis_m: float = 30.0
    gcas_recovery_gamma_rad: float = 0.0
    gcas_recovery_time_s: float = 1.0
    circling_threshold_rad: float = 4.0 * math.pi
    circling_progress_m: float = 1.0
    g_mps2: float = G0_MPS2


class GuidanceState(NamedTuple):
    """Discrete guidance state carried from one controller sample to the next.

    Attributes:
        wp_index: () int32, index of the active waypoint.
        finished: () bool, the last waypoint has been reached.
        mode: () int32, :data:`MODE_WAYPOINT` or :data:`MODE_LOADFACTOR`.
        gcas_active: () bool, GCAS has control (mode is loadfactor).
        gcas_recovery_s: () float64, time the recovery conditions have held [s].
        hold_yaw_rad: () float64, heading held after the route end [rad].
        prev_yaw_rad: () float64, yaw at the previous sample [rad].
        primed: () bool, ``prev_yaw_rad`` holds a real sample.
        best_distance_m: () float64, closest horizontal distance to the
            active waypoint so far (∞ right after a switch) [m].
        no_progress_turn_rad: () float64, |heading change| accumulated since
            the last progress towards the active waypoint [rad].
        circling: () bool, health flag (sticky): the aircraft turned more
            than ``circling_threshold_rad`` without getting closer.
    """

    wp_index: jax.Array
    finished: jax.Array
    mode: jax.Array
    gcas_active: jax.Array
    gcas_recovery_s: jax.Array
    hold_yaw_rad: jax.Array
    prev_yaw_rad: jax.Array
    primed: jax.Array
    best_distance_m: jax.Array
    no_progress_turn_rad: jax.Array
    circling: jax.Array


class GuidanceCommand(NamedTuple):
    """Reference signals for the autopilot, plus diagnostics.

    Attributes:
        mode: () int32, :data:`MODE_WAYPOINT` or :data:`MODE_LOADFACTOR`.
        roll_des_rad: () desired roll φ_D [rad] (0 in loadfactor mode: wings
            level puts the lift along the avoidance vector's roll plane).
        yaw_rate_des_radps: () desired body yaw rate r_D [rad/s] (0 in
            loadfactor mode).
        nz_des_g: () desired normal load factor n_z = −f_z / g [g], limited
            per mode.
        az_des_body_mps2: () desired kinematic body-z acceleration (positive
            down), a_z = −g (n_z − cos θ cos φ) [m/s²]; see the module notes.
        airspeed_des_mps: () desired true airspeed [m/s].
        loadfactor_des_b_g: (3,) demanded load-factor (specific-force
            direction) vector in body axes [g]: the GCAS avoidance vector in
            loadfactor mode, zero in waypoint mode.
        gamma_des_rad: () desired flight-path angle γ_D (4.15) [rad].
        gamma_true_rad: () current flight-path angle γ_T (4.16) [rad].
        heading_des_rad: () desired yaw ψ_D (4.7) [rad].
        dpsi_rad: () heading error dψ (4.8) after the right-turn rule [rad].
        distance_m: () horizontal distance to the active waypoint [m].
        clearance_pred_m: () GCAS predicted height above terrain [m].
        wp_index: () int32, active waypoint after this sample's switching.
        terrain_follow: () bool, TF logic of the active waypoint.
        nz_min_g, nz_max_g: () the normal load-factor limits of this sample's
            mode [g] (waypoint or TF leg; loadfactor mode): the bounds the
            autopilot keeps the flown n_z within (:mod:`jaxnav.control`,
            command limiter).
    """

    mode: jax.Array
    roll_des_rad: jax.Array
    yaw_rate_des_radps: jax.Array
    nz_des_g: jax.Array
    az_des_body_mps2: jax.Array
    airspeed_des_mps: jax.Array
    loadfactor_des_b_g: jax.Array
    gamma_des_rad: jax.Array
    gamma_true_rad: jax.Array
    heading_des_rad: jax.Array
    dpsi_rad: jax.Array
    distance_m: jax.Array
    clearance_pred_m: jax.Array
    wp_index: jax.Array
    terrain_follow: jax.Array
    nz_min_g: jax.Array
    nz_max_g: jax.Array


def init_guidance_state() -> GuidanceState:
    """Guidance state at the start of a flight: first waypoint, waypoint mode.

    Returns:
        :class:`GuidanceState` with ``wp_index = 0``, nothing finished, GCAS
        inactive and the circling detector empty (its first sample only
        records the yaw).
    """
    f64 = jnp.float64
    return GuidanceState(
        wp_index=jnp.asarray(0, jnp.int32),
        finished=jnp.asarray(False),
        mode=jnp.asarray(MODE_WAYPOINT, jnp.int32),
        gcas_active=jnp.asarray(False),
        gcas_recovery_s=jnp.asarray(0.0, f64),
        hold_yaw_rad=jnp.asarray(0.0, f64),
        prev_yaw_rad=jnp.asarray(0.0, f64),
        primed=jnp.asarray(False),
        best_distance_m=jnp.asarray(jnp.inf, f64),
        no_progress_turn_rad=jnp.asarray(0.0, f64),
        circling=jnp.asarray(False),
    )


# --- course control (4.5)-(4.13) ------------------------------------------------------


def _safe_norm2(north_m, east_m) -> jax.Array:
    """√(n² + e²) with a finite (zero) gradient at the origin."""
    d2 = north_m * north_m + east_m * east_m
    pos = d2 > 0.0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, d2, 1.0)), 0.0)


def desired_heading_rad(north_m, east_m) -> jax.Array:
    """Desired yaw towards the waypoint, thesis (4.7).

    ψ_D = atan2(L_diff · scale_E, l_diff · scale_N) = atan2(east, north), in (−π, π].

    At zero offset ψ_D = 0 with a zero (finite) gradient.

    Args:
        north_m: () northward offset of the waypoint [m].
        east_m: () eastward offset of the waypoint [m].

    Returns:
        () ψ_D [rad].
    """
    n = _f64(north_m)
    e = _f64(east_m)
    zero = (n == 0.0) & (e == 0.0)
    psi = jnp.arctan2(jnp.where(zero, 0.0, e), jnp.where(zero, 1.0, n))
    return jnp.where(psi == -jnp.pi, jnp.pi, psi)


def heading_error_rad(psi_des_rad, psi_cur_rad, right_turn_threshold_rad=0.95 * math.pi) -> jax.Array:
    """Heading error with the always-turn-right rule, thesis (4.8).

    dψ = wrap(ψ_D − ψ_C) in (−π, π];  if |dψ| ≥ threshold then dψ = |dψ|.

    The wrap removes the 2π discontinuity; near ±π the sign would flip
    between samples, so the thesis always turns right (positive dψ: yaw
    increasing, right wing down) once |dψ| ≥ 0.95π.

    Args:
        psi_des_rad: () desired yaw ψ_D [rad].
        psi_cur_rad: () current yaw ψ_C [rad].
        right_turn_threshold_rad: () |dψ| from which the turn is always right [rad].

    Returns:
        () dψ [rad], in (−threshold, π].
    """
    d = earth.wrap_angle_rad(_f64(psi_des_rad) - _f64(psi_cur_rad))
    return jnp.where(jnp.abs(d) >= right_turn_threshold_rad, jnp.abs(d), d)


def desired_yaw_rate_radps(dpsi_rad, distance_m, params: GuidanceParams) -> jax.Array:
    """Desired body yaw rate, thesis (4.9), limited by a max–min function.

    r_D = sign(dψ) · clip( max(|dψ| / (K · d), min(|dψ| / T_h, r_min)), 0, r_max )

    with K = ``course_gain_s_per_m``, d = max(distance, 1 m), T_h =
    ``heading_hold_time_s``. The magnitude of dψ / (K d) is limited to
    [r_min, r_max]; the lower limit fades in linearly for |dψ| < r_min T_h so
    that r_D is continuous (and zero) at dψ = 0.

    Args:
        dpsi_rad: () heading error dψ (4.8) [rad].
        distance_m: () horizontal distance to the waypoint √(l²_diff + L²_diff) [m].
        params: :class:`GuidanceParams` (course gain and yaw-rate limits).

    Returns:
        () r_D [rad/s].
    """
    dpsi = _f64(dpsi_rad)
    d = jnp.maximum(_f64(distance_m), _MIN_DISTANCE_M)
    mag = jnp.abs(dpsi)
    ratio = mag / (params.course_gain_s_per_m * d)
    floor = jnp.minimum(mag / params.heading_hold_time_s, params.yaw_rate_min_radps)
    r = jnp.minimum(jnp.maximum(ratio, floor), params.yaw_rate_max_radps)
    return jnp.sign(dpsi) * r


def coordinated_turn_roll_rad(yaw_rate_radps, airspeed_mps, roll_max_rad, g_mps2=G0_MPS2) -> jax.Array:
    """Roll angle of the coordinated turn with a given body yaw rate, thesis (4.10)–(4.13).

    Level coordinated turn (4.10): L sin φ = m V_T ψ̇, L cos φ = m g, so
    tan φ = V_T ψ̇ / g (4.11); the body-z rate is r = ψ̇ cos φ = (g / V_T)
    sin φ (4.12), hence

        φ_D = asin(V_T r_D / g)                                    (4.13)

    limited to |φ_D| ≤ φ_max. The asin form (body rate r) and the atan form
    (earth yaw rate ψ̇) are the same turn: φ = asin(V r / g) = atan(V ψ̇ / g)
    with ψ̇ = r / cos φ. The argument is clipped to ±sin φ_max before the asin
    (same result as clipping φ afterwards, φ_max < 90°), which keeps the
    gradient finite.

    Args:
        yaw_rate_radps: () desired body yaw rate r_D [rad/s].
        airspeed_mps: () true airspeed V_T [m/s].
        roll_max_rad: () maximum |φ_D| [rad], below π/2.
        g_mps2: () gravity [m/s²].

    Returns:
        () φ_D [rad].
    """
    s_max = jnp.sin(_f64(roll_max_rad))
    s = _f64(airspeed_mps) * _f64(yaw_rate_radps) / g_mps2
    return jnp.arcsin(jnp.clip(s, -s_max, s_max))


# --- altitude control (4.14)-(4.17) ---------------------------------------------------


def desired_flight_path_angle_rad(h_diff_m, distance_m, params: GuidanceParams) -> jax.Array:
    """Desired flight-path angle, thesis (4.15).

    γ_D = clip( atan(h_diff / (K_h · d)), γ_min, γ_max ),  d = max(distance, 1 m)

    Args:
        h_diff_m: () h_D − h_C (4.14) [m].
        distance_m: () horizontal distance to the waypoint [m].
        params: :class:`GuidanceParams` (``altitude_gain`` K_h, γ limits).

    Returns:
        () γ_D [rad].
    """
    d = jnp.maximum(_f64(distance_m), _MIN_DISTANCE_M)
    gamma = jnp.arctan(_f64(h_diff_m) / (params.altitude_gain * d))
    return jnp.clip(gamma, params.gamma_min_rad, params.gamma_max_rad)


def true_flight_path_angle_rad(pitch_rad, alpha_rad, beta_rad, roll_rad) -> jax.Array:
    """Current flight-path angle from attitude and air angles, thesis (4.16).

    γ_T = θ − α cos φ − β sin φ

    This is the small-α, small-β form of the exact relation that follows
    from v_L = C_bl V_T (cos α cos β, sin β, sin α cos β) with zero wind,
    sin γ = cos α cos β sin θ − (sin φ sin β + cos φ sin α cos β) cos θ;
    it is exact for φ = β = 0. :func:`flight_path_angle_from_velocity_rad`
    gives the angle from the velocity vector instead.

    Args:
        pitch_rad: () pitch θ [rad].
        alpha_rad: () angle of attack α [rad].
        beta_rad: () sideslip β [rad].
        roll_rad: () roll φ [rad].

    Returns:
        () γ_T [rad].
    """
    phi = _f64(roll_rad)
    return _f64(pitch_rad) - _f64(alpha_rad) * jnp.cos(phi) - _f64(beta_rad) * jnp.sin(phi)


def flight_path_angle_from_velocity_rad(vel_ned_mps) -> jax.Array:
    """Flight-path angle of the velocity over the earth: γ = atan2(−v_D, √(v_N² + v_E²)).

    Args:
        vel_ned_mps: (3,) NED velocity [m/s].

    Returns:
        () γ [rad], positive climbing.
    """
    v = _f64(vel_ned_mps)
    if v.shape != (3,):
        raise ValueError(f"vel_ned_mps must have shape (3,) (one trajectory); got shape {v.shape}")
    return jnp.arctan2(-v[2], _safe_norm2(v[0], v[1]))


def normal_load_factor_command_g(gamma_des_rad, gamma_true_rad, roll_rad, airspeed_mps, terrain_follow,
                                 params: GuidanceParams) -> jax.Array:
    """Normal load-factor demand from the flight-path error, thesis (4.17), limited.

    Δγ = γ_D − γ_T (4.17); the demanded flight-path rate is γ̇_D = k Δγ with
    k the waypoint or TF aggressiveness. In a coordinated turn at bank φ the
    vertical-plane equation V γ̇ = g (n_z cos φ − cos γ) gives

        n_z = (cos γ_T + V_T k Δγ / g) / cos φ,

    (cos φ floored at 0.2), limited to [n_min, n_max]: −1…5 g in waypoint
    mode and −2…9 g in TF mode (thesis §4.2.1.2).

    Args:
        gamma_des_rad: () γ_D [rad].
        gamma_true_rad: () γ_T [rad].
        roll_rad: () current roll φ [rad].
        airspeed_mps: () true airspeed V_T [m/s].
        terrain_follow: () bool, TF logic of the active waypoint.
        params: :class:`GuidanceParams` (gains, limits, g).

    Returns:
        () n_z,des [g] (= −f_z,des / g; 1 in level flight).
    """
    tf = jnp.asarray(terrain_follow, jnp.bool_)
    gain = jnp.where(tf, params.gamma_gain_tf_per_s, params.gamma_gain_wp_per_s)
    n_lo = jnp.where(tf, params.nz_min_tf_g, params.nz_min_wp_g)
    n_hi = jnp.where(tf, params.nz_max_tf_g, params.nz_max_wp_g)
    dgamma = _f64(gamma_des_rad) - _f64(gamma_true_rad)
    cos_phi = jnp.maximum(jnp.cos(_f64(roll_rad)), _MIN_COS_ROLL)
    nz = (jnp.cos(_f64(gamma_true_rad)) + _f64(airspeed_mps) * gain * dgamma / params.g_mps2) / cos_phi
    return jnp.clip(nz, n_lo, n_hi)


def body_z_acceleration_mps2(nz_g, pitch_rad, roll_rad, g_mps2=G0_MPS2) -> jax.Array:
    """Kinematic body-z acceleration that goes with a normal load factor.

    a_z = f_z + g cos θ cos φ = −g (n_z − cos θ cos φ)   (body z down)

    with f_z = −g n_z the sensed specific force and g cos θ cos φ the body-z
    component of gravity (third element of C_lb (0, 0, g)). The thesis'
    pitch-rate reference q_des = −a_z,des / U (4.18) then gives the right
    flight-path rate (module notes).

    Args:
        nz_g: () normal load factor n_z [g].
        pitch_rad: () pitch θ [rad].
        roll_rad: () roll φ [rad].
        g_mps2: () gravity [m/s²].

    Returns:
        () a_z [m/s²], positive down.
    """
    return -g_mps2 * (_f64(nz_g) - jnp.cos(_f64(pitch_rad)) * jnp.cos(_f64(roll_rad)))


# --- GCAS (§4.2.2) ---------------------------------------------------------------------


def predict_position(lat_rad, lon_rad, alt_m, vel_ned_mps, horizon_s, *, first_order: bool = False) -> earth.Geodetic:
    """Position ``horizon_s`` ahead by straight-line extrapolation of the NED velocity (thesis §4.2.2).

    l_p = l + v_N T / (R_N + h),  L_p = L + v_E T / ((R_E + h) cos l),  h_p = h − v_D T

    The prediction ignores the pull-up that GCAS itself would start: it is
    the thesis' "n-second ahead predicted altitude", which makes the trigger
    time of a steady descent over flat ground t = (h₀ − h_thr − T v_D) / v_D.

    Args:
        lat_rad, lon_rad, alt_m: () current position [rad, rad, m].
        vel_ned_mps: (3,) NED velocity [m/s].
        horizon_s: () prediction time T [s].
        first_order: static option; ``True`` scales with the thesis' first-order radii.

    Returns:
        :class:`jaxnav.math.earth.Geodetic` of the predicted point.
    """
    v = _f64(vel_ned_mps)
    if v.shape != (3,):
        raise ValueError(f"vel_ned_mps must have shape (3,) (one trajectory); got shape {v.shape}")
    t = _f64(horizon_s)
    scale = earth.north_east_m_per_rad(lat_rad, alt_m, first_order=first_order)
    return earth.Geodetic(
        lat_rad=_f64(lat_rad) + v[0] * t / scale.north_m_per_rad,
        lon_rad=_f64(lon_rad) + v[1] * t / scale.east_m_per_rad,
        alt_m=_f64(alt_m) - v[2] * t,
    )


def gcas_avoidance_vector_b_g(yaw_rad, pitch_rad, roll_rad, nmax_g) -> jax.Array:
    """GCAS avoidance load-factor vector in body axes (thesis §4.2.2).

    n_b = C_lb (0, 0, −n_max) = C_bl(ψ, θ, φ)ᵀ (0, 0, −n_max)
        = n_max (sin θ, −sin φ cos θ, −cos φ cos θ)

    a vector of magnitude n_max pointing up (−z of L), resolved into body
    axes with the present attitude. It is the demanded direction of the
    specific force (f_des = g n_b): wings level and level it is (0, 0, −n_max),
    a pure n_max pull.

    Args:
        yaw_rad, pitch_rad, roll_rad: () Euler angles ψ, θ, φ [rad].
        nmax_g: () magnitude n_max [g] (thesis example 9 g).

    Returns:
        (3,) n_b [g].
    """
    C_bl = rotations.euler_to_dcm(_f64(yaw_rad), _f64(pitch_rad), _f64(roll_rad))
    up_l = jnp.stack([jnp.zeros(()), jnp.zeros(()), -_f64(nmax_g)])
    return C_bl.T @ up_l


# --- step ------------------------------------------------------------------------------


def _check_step_options(terrain_height_fn, first_order_radii, gamma_source) -> None:
    if not callable(terrain_height_fn):
        raise ValueError(
            f"terrain_height_fn must be a callable (lat_rad, lon_rad) -> terrain height [m]; got {terrain_height_fn!r}"
        )
    if not isinstance(first_order_radii, (bool, np.bool_)):
        raise ValueError(f"first_order_radii must be a Python bool (static option); got {first_order_radii!r}")
    if gamma_source not in _GAMMA_SOURCES:
        raise ValueError(f"gamma_source must be one of {_GAMMA_SOURCES}; got {gamma_source!r}")


def guidance_step(
    gstate: GuidanceState,
    nav: NavInputs,
    route: Route,
    params: GuidanceParams,
    terrain_height_fn: Callable[[jax.Array, jax.Array], jax.Array],
    *,
    first_order_radii: bool = False,
    gamma_source: str = "thesis",
) -> tuple[GuidanceState, GuidanceCommand]:
    """One controller sample of waypoint guidance and GCAS (thesis §4.2).

    In order:

    1. **switching**: with the active waypoint i, offsets (4.5)–(4.6) from
       :func:`jaxnav.math.earth.delta_north_east_m` (scaled at the aircraft);
       if √(n² + e²) < tolerance_i the index advances; reaching the last
       waypoint sets ``finished`` and stores the current yaw for the hold;
    2. **course** for the (new) active waypoint: ψ_D (4.7), dψ (4.8),
       r_D (4.9), φ_D (4.13); after the route end ψ_D is the held yaw and the
       distance in (4.9)/(4.15) is ``hold_distance_m``;
    3. **altitude**: γ_D (4.15), γ_T (4.16) (or from the velocity with
       ``gamma_source="velocity"``), n_z from Δγ (4.17) with the waypoint/TF
       limits, a_z = −g (n_z − cos θ cos φ);
    4. **GCAS**: clearance c = h_p − terrain(l_p, L_p) at the straight-line
       predicted point (:func:`predict_position`); c < threshold ⇒ GCAS active
       (loadfactor mode); it hands back to waypoint mode once c > threshold +
       hysteresis *and* γ_T > ``gcas_recovery_gamma_rad`` have held together
       for ``gcas_recovery_time_s`` (a new trigger restarts that clock). In
       loadfactor mode the command is the avoidance vector
       (:func:`gcas_avoidance_vector_b_g`), φ_D = 0, r_D = 0 and
       n_z = clip(−n_b,z, −2, 9 g);
    5. **circling**: the yaw change since the last sample is accumulated while
       the distance has not beaten its best by ``circling_progress_m``
       (progress resets it; so does a waypoint switch); above
       ``circling_threshold_rad`` the sticky ``circling`` flag is raised.

    Args:
        gstate: :class:`GuidanceState` from the previous sample.
        nav: :class:`NavInputs`, current navigation solution.
        route: :class:`Route`.
        params: :class:`GuidanceParams`.
        terrain_height_fn: callable ``(lat_rad, lon_rad) -> height [m]`` of
            the terrain above the ellipsoid (same datum as ``alt_m``); traced,
            so it must itself be jit-safe.
        first_order_radii: static; ``True`` scales angles to metres with the
            thesis' first-order radii (4.6) instead of exact WGS-84.
        gamma_source: static; ``"thesis"`` for γ_T by (4.16), ``"velocity"``
            for the angle of ``vel_ned_mps``.

    Returns:
        (new :class:`GuidanceState`, :class:`GuidanceCommand`).
    """
    _check_step_options(terrain_height_fn, first_order_radii, gamma_source)
    lat = _f64(nav.lat_rad)
    lon = _f64(nav.lon_rad)
    alt = _f64(nav.alt_m)
    vel = _f64(nav.vel_ned_mps)
    if vel.shape != (3,):
        raise ValueError(f"nav.vel_ned_mps must have shape (3,) (one trajectory); got shape {vel.shape}")
    yaw = _f64(nav.yaw_rad)
    pitch = _f64(nav.pitch_rad)
    roll = _f64(nav.roll_rad)
    v_t = _f64(nav.airspeed_mps)
    last = route.count - 1

    def offsets(i):
        off = earth.delta_north_east_m(lat, lon, route.lat_rad[i], route.lon_rad[i], alt, first_order=first_order_radii)
        return off.north_m, off.east_m

    # 1. waypoint switching (horizontal distance only)
    idx = jnp.clip(gstate.wp_index, 0, last)
    n0, e0 = offsets(idx)
    reached = (_safe_norm2(n0, e0) < route.tolerance_m[idx]) & ~gstate.finished
    reached_last = reached & (idx == last)
    switched = reached & (idx < last)
    new_idx = jnp.where(switched, idx + 1, idx)
    finished = gstate.finished | reached_last
    hold_yaw = jnp.where(reached_last, yaw, gstate.hold_yaw_rad)

    # 2. course control for the active waypoint
    north, east = offsets(new_idx)
    distance = _safe_norm2(north, east)
    d_law = jnp.where(finished, params.hold_distance_m, distance)
    psi_des = jnp.where(finished, hold_yaw, desired_heading_rad(north, east))
    dpsi = heading_error_rad(psi_des, yaw, params.right_turn_threshold_rad)
    r_wp = desired_yaw_rate_radps(dpsi, d_law, params)
    roll_wp = coordinated_turn_roll_rad(r_wp, v_t, params.roll_max_rad, params.g_mps2)

    # 3. altitude control
    tf = route.terrain_follow[new_idx]
    gamma_des = desired_flight_path_angle_rad(route.alt_m[new_idx] - alt, d_law, params)
    if gamma_source == "thesis":
        gamma_true = true_flight_path_angle_rad(pitch, nav.alpha_rad, nav.beta_rad, roll)
    else:
        gamma_true = flight_path_angle_from_velocity_rad(vel)
    nz_wp = normal_load_factor_command_g(gamma_des, gamma_true, roll, v_t, tf, params)

    # 4. GCAS
    pred = predict_position(lat, lon, alt, vel, params.gcas_horizon_s, first_order=first_order_radii)
    clearance = pred.alt_m - _f64(terrain_height_fn(pred.lat_rad, pred.lon_rad))
    enabled = jnp.asarray(params.gcas_enabled, jnp.bool_)
    trigger = enabled & (clearance < params.gcas_threshold_m)
    recover_ok = (clearance > params.gcas_threshold_m + params.gcas_hysteresis_m) & (
        gamma_true > params.gcas_recovery_gamma_rad
    )
    timer = jnp.where(gstate.gcas_active & ~trigger & recover_ok, gstate.gcas_recovery_s + params.dt_s, 0.0)
    recovered = timer >= params.gcas_recovery_time_s
    gcas_active = enabled & (trigger | (gstate.gcas_active & ~recovered))
    timer = jnp.where(gcas_active, timer, 0.0)
    mode = jnp.where(gcas_active, MODE_LOADFACTOR, MODE_WAYPOINT).astype(jnp.int32)
    n_vec = gcas_avoidance_vector_b_g(yaw, pitch, roll, params.gcas_nmax_g)
    nz_lf = jnp.clip(-n_vec[2], params.nz_min_lf_g, params.nz_max_lf_g)

    nz_des = jnp.where(gcas_active, nz_lf, nz_wp)
    command = GuidanceCommand(
        mode=mode,
        roll_des_rad=jnp.where(gcas_active, 0.0, roll_wp),
        yaw_rate_des_radps=jnp.where(gcas_active, 0.0, r_wp),
        nz_des_g=nz_des,
        az_des_body_mps2=body_z_acceleration_mps2(nz_des, pitch, roll, params.g_mps2),
        airspeed_des_mps=route.airspeed_mps[new_idx],
        loadfactor_des_b_g=jnp.where(gcas_active, n_vec, jnp.zeros(3)),
        gamma_des_rad=gamma_des,
        gamma_true_rad=gamma_true,
        heading_des_rad=psi_des,
        dpsi_rad=dpsi,
        distance_m=distance,
        clearance_pred_m=clearance,
        wp_index=new_idx,
        terrain_follow=tf,
        nz_min_g=jnp.where(gcas_active, params.nz_min_lf_g, jnp.where(tf, params.nz_min_tf_g, params.nz_min_wp_g)),
        nz_max_g=jnp.where(gcas_active, params.nz_max_lf_g, jnp.where(tf, params.nz_max_tf_g, params.nz_max_wp_g)),
    )

    # 5. circling detector
    d_yaw = jnp.where(gstate.primed, jnp.abs(earth.wrap_angle_rad(yaw - gstate.prev_yaw_rad)), 0.0)
    best = jnp.where(switched, jnp.inf, gstate.best_distance_m)
    progress = distance < best - params.circling_progress_m
    turn = jnp.where(switched | progress, 0.0, gstate.no_progress_turn_rad + jnp.where(finished, 0.0, d_yaw))
    best = jnp.where(progress, distance, best)
    circling = gstate.circling | (turn > params.circling_threshold_rad)

    new_state = GuidanceState(
        wp_index=new_idx,
        finished=finished,
        mode=mode,
        gcas_active=gcas_active,
        gcas_recovery_s=timer,
        hold_yaw_rad=hold_yaw,
        prev_yaw_rad=yaw,
        primed=jnp.asarray(True),
        best_distance_m=best,
        no_progress_turn_rad=turn,
        circling=circling,
    )
    return new_state, command
