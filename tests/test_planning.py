"""Tests of the preliminary flight-path calculator (jaxnav.planning; thesis §5.1)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.signal

from jaxnav.math import earth, terrain
from jaxnav import guidance, planning
from jaxnav.guidance import GuidanceParams
from jaxnav.planning import PlannerParams

G = guidance.G0_MPS2
GP = GuidanceParams()
PP = PlannerParams()
N_WP = 8  # one route capacity for every test on the ridge map: one compilation
RIDGE = terrain.ridge_terrain(1000.0, width_m=2000.0, base_m=0.0)  # ridge along 15.5°E, 58.0–58.5°N
PLAN = jax.jit(planning.plan)
LAT0, LON0 = 58.1, 15.2  # start point of most tests [deg], 17 km west of the ridge


def offset_deg(n_m, e_m, lat0=LAT0, lon0=LON0, alt_m=1000.0):
    """Latitude/longitude [deg] of a point at local metre offsets (the guidance's own metre scaling)."""
    s = earth.north_east_m_per_rad(math.radians(lat0), alt_m)
    return lat0 + math.degrees(n_m / float(s.north_m_per_rad)), lon0 + math.degrees(e_m / float(s.east_m_per_rad))


def wp(lat, lon, alt=1000.0, v=250.0, tol=200.0):
    return {"lat_deg": lat, "lon_deg": lon, "alt_m": alt, "airspeed_mps": v, "tolerance_m": tol}


def start(lat=LAT0, lon=LON0, alt=1000.0, heading_deg=0.0, v=250.0, **kw):
    return planning.make_start(
        {"lat_deg": lat, "lon_deg": lon, "alt_m": alt, "heading_deg": heading_deg, "airspeed_mps": v, **kw}
    )


def run(wps, st, grid=RIDGE, params=PP):
    route = guidance.make_route(wps, max_waypoints=N_WP)
    return jax.tree_util.tree_map(np.asarray, PLAN(route, st, grid, params, GP))


# --- first-order filters (5.1) -----------------------------------------------------------


def test_first_order_step_matches_scipy_zoh_and_exponential_over_variable_steps():
    pole = 2.0
    # scipy's zero-order-hold discretisation of x' = p (u - x): an independent reference
    for dt in (0.1, 0.5, 2.0):
        ad, bd, *_ = scipy.signal.cont2discrete(tuple(np.array(m) for m in ([[-pole]], [[pole]], [[1.0]], [[0.0]])), dt, method="zoh")
        x1 = planning.first_order_step(0.3, 1.7, pole, dt)
        np.testing.assert_allclose(float(x1), ad[0, 0] * 0.3 + bd[0, 0] * 1.7, rtol=1e-13)
    # irregular steps (the planner's variable step) compose to the continuous solution
    steps = [0.1] * 7 + [2.0, 2.0, 0.1, 2.0, 0.1, 0.1]
    x, x_des, x0 = 0.3, -0.8, 0.3
    for dt in steps:
        x = planning.first_order_step(x, x_des, pole, dt)
    t = sum(steps)
    np.testing.assert_allclose(float(x), x_des + (x0 - x_des) * math.exp(-pole * t), rtol=1e-12)


def test_flight_path_angle_follows_exp_minus_ct_through_fine_and_coarse_steps():
    # a climb to a far, high waypoint: γ_D = atan(Δh / (K_h d)) is clipped at γ_max for the whole
    # window, so the filter must give γ(t) = γ_max (1 − e^{−c t}) at every sample, whatever the step
    lat1, lon1 = offset_deg(40000.0, 0.0)
    p = run([wp(lat1, lon1, alt=25000.0)], start())
    c = PP.gamma_pole_per_s
    sat = p.valid & np.isclose(p.gamma_des_rad, GP.gamma_max_rad, rtol=0, atol=1e-15)
    window = np.flatnonzero(sat)
    assert window[0] == 0 and len(window) > 20
    window = window[: np.argmax(np.diff(window) > 1) or len(window)]  # the first contiguous stretch
    t = p.time_s[window]
    np.testing.assert_allclose(p.gamma_rad[window], GP.gamma_max_rad * (1.0 - np.exp(-c * t)), rtol=0, atol=1e-12)
    dts = set(np.round(p.dt_s[window[:-1]], 12))
    assert {PP.dt_min_s, PP.dt_max_s} <= dts  # both step sizes are exercised


def test_every_step_applies_the_thesis_filters_with_its_own_step_length():
    # thesis (5.1) evaluated in numpy on the recorded commands and steps of a two-leg flight
    la, lo = offset_deg(6000.0, 0.0)
    lb, lob = offset_deg(6000.0, 15000.0)
    lc, loc = offset_deg(20000.0, 15000.0)
    p = run([wp(la, lo), wp(lb, lob, alt=1500.0, v=220.0), wp(lc, loc)], start())
    k = np.flatnonzero(p.valid)[:-1]
    e = lambda pole: np.exp(-pole * p.dt_s[k])  # noqa: E731
    # airspeed: the accelerating pole below the command, the decelerating one above it
    v_pole = np.where(p.airspeed_mps[k] > p.airspeed_des_mps[k], PP.airspeed_decel_pole_per_s, PP.airspeed_pole_per_s)
    assert np.any(p.airspeed_mps[k] > p.airspeed_des_mps[k] + 1.0) and np.any(p.airspeed_mps[k] < p.airspeed_des_mps[k] - 1.0)
    for x, x_des, pole in (
        (p.roll_rad, p.roll_des_rad, PP.roll_pole_per_s),
        (p.yaw_rate_radps, p.yaw_rate_des_radps, PP.yaw_rate_pole_per_s),
        (p.gamma_rad, p.gamma_des_rad, PP.gamma_pole_per_s),
        (p.airspeed_mps, p.airspeed_des_mps, v_pole),
    ):
        np.testing.assert_allclose(x[k + 1], e(pole) * x[k] + (1.0 - e(pole)) * x_des[k], rtol=1e-12, atol=1e-13)
    assert {PP.dt_min_s, PP.dt_max_s} <= set(np.round(p.dt_s[k], 12))
    assert bool(p.finished)


# --- straight leg and turns ------------------------------------------------------------------


def test_straight_leg_arrival_time_is_distance_over_speed():
    lat1 = 58.35
    p = run([wp(lat1, LON0, tol=200.0)], start())
    # meridian arc at the flight altitude (the guidance's scaling uses R_N + h), by quadrature
    dist = scipy.integrate.quad(
        lambda lat: float(earth.meridian_radius_m(lat)) + 1000.0, math.radians(LAT0), math.radians(lat1)
    )[0]
    t_ref = (dist - 200.0) / 250.0
    # Error bound: the tolerance circle is detected at the first fine-step sample inside it, so
    # the raw sample time is late by at most dt_min = 0.1 s; the planner interpolates the crossing
    # linearly in the distance, exact on a straight constant-speed leg up to the metre scaling.
    last = p.n_valid - 1
    assert 0.0 <= p.time_s[last] - t_ref <= PP.dt_min_s
    assert abs(p.arrival_time_s[0] - t_ref) < 1e-3
    assert p.dt_s[p.valid].max() == PP.dt_max_s  # most of the leg flown with the coarse step
    assert bool(p.finished) and not bool(p.crashed) and not bool(p.circling)


@pytest.mark.parametrize("speed", [250.0, 50.0])
def test_turn_radius_matches_the_saturated_coordinated_turn(speed):
    # heading north, then a turn to the right; the limit that binds follows from the guidance params
    # at 50 m/s the second waypoint lies behind, so that the saturated turn lasts long enough
    la, lo = offset_deg(3000.0, 0.0)
    lb, lob = offset_deg(3000.0, 8000.0) if speed > 100.0 else offset_deg(1500.0, 300.0)
    p = run([wp(la, lo, v=speed), wp(lb, lob, v=speed)], start(v=speed))
    roll_limited = speed * GP.yaw_rate_max_radps / G >= math.sin(GP.roll_max_rad)
    if roll_limited:
        phi = GP.roll_max_rad
        radius = speed**2 / (G * math.tan(phi))  # V² / (g tan φ_max), thesis (4.11)
    else:
        phi = math.asin(speed * GP.yaw_rate_max_radps / G)  # (4.13) at r = r_max
        radius = speed * math.cos(phi) / GP.yaw_rate_max_radps  # V cos φ / r_max (≈ V / r_max), (4.12)
    assert roll_limited == (speed > 100.0)
    # samples of the steady turn: the binding limit reached (roll settled on φ_max with the yaw loop
    # asking for more, or yaw rate settled on r_max with the roll on its coordinated value)
    settled_roll = np.abs(p.roll_rad - phi) < 1e-6
    if roll_limited:
        steady = p.valid & settled_roll & (p.yaw_rate_radps > G * math.sin(phi) / speed)
    else:
        steady = p.valid & settled_roll & (np.abs(p.yaw_rate_radps - GP.yaw_rate_max_radps) < 1e-6)
    assert steady.sum() >= 10
    # Kasa circle fit in the tangent plane at the first steady sample (exact ECEF geometry)
    lat, lon, alt = p.lat_rad[steady], p.lon_rad[steady], p.alt_m[steady]
    r_e = np.asarray(jax.vmap(earth.geodetic_to_ecef)(lat, lon, alt))
    ned = (np.asarray(earth.C_en(lat[0], lon[0])) @ (r_e - r_e[0]).T).T  # v_ned = C_en v_ecef
    x, y = ned[:, 0], ned[:, 1]
    a = np.column_stack([x, y, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(a, x**2 + y**2, rcond=None)
    r_fit = math.sqrt(sol[2] + 0.25 * (sol[0] ** 2 + sol[1] ** 2))
    # the arc geometry is exact per step; what is left is the settling tolerance (1e-6) of the selection
    np.testing.assert_allclose(r_fit, radius, rtol=1e-4)
    assert bool(p.finished)
    t = p.arrival_time_s[:2]
    assert np.all(np.diff(t) > 0)


# --- terrain ---------------------------------------------------------------------------


def _ridge_crash_reference(alt_m, speed, lat_deg, lon_start_deg):
    """Hand computation: where the Gaussian ridge h = 1000 exp(−x²/2w²) rises to the altitude."""
    south, north, west, east = 58.0, 58.5, 15.0, 16.0  # default bounds of ridge_terrain
    lat_c, lon_c = math.radians(0.5 * (south + north)), math.radians(0.5 * (west + east))
    m_e_ridge = float(earth.north_east_m_per_rad(lat_c, 0.0).east_m_per_rad)
    x_star = 2000.0 * math.sqrt(2.0 * math.log(1000.0 / alt_m))  # distance west of the ridge line [m]
    lon_star = lon_c - x_star / m_e_ridge
    m_e_flight = float(earth.north_east_m_per_rad(math.radians(lat_deg), alt_m).east_m_per_rad)
    t_star = (lon_star - math.radians(lon_start_deg)) * m_e_flight / speed
    return t_star, math.degrees(lon_star)


def test_low_route_through_the_ridge_gets_a_crash_warning_at_the_ridge():
    alt, v, lat = 300.0, 250.0, 58.25
    route = [wp(lat, 15.8, alt=alt, v=v)]
    path, report = planning.plan_route(
        guidance.make_route(route, max_waypoints=N_WP), start(lat, 15.2, alt, 90.0, v), RIDGE
    )
    t_star, lon_star = _ridge_crash_reference(alt, v, lat, 15.2)
    # Error budget: linear interpolation of the clearance over one coarse step (≤ 500 m) of the
    # Gaussian flank (≈ 15 m) plus the bilinear grid (≈ 330 m cells, ≈ 6 m): allow 60 m / 0.25 s.
    assert report.crash is not None and bool(path.crashed)
    assert abs(report.crash.time_s - t_star) < 0.25
    m_per_deg = math.radians(1.0) * float(earth.north_east_m_per_rad(math.radians(lat), alt).east_m_per_rad)
    assert abs(report.crash.lon_deg - lon_star) * m_per_deg < 60.0
    assert abs(math.radians(report.crash.lat_deg - lat)) * 6.37e6 < 60.0  # the leg follows the parallel
    assert "CRASH" in str(report) and f"t = {report.crash.time_s:.1f} s" in str(report)
    assert report.clearance_warnings and report.clearance_warnings[0].min_clearance_m < -600.0


def test_route_above_the_ridge_gets_no_terrain_warning():
    path, report = planning.plan_route(
        guidance.make_route([wp(58.25, 15.8, alt=1500.0)], max_waypoints=N_WP), start(58.25, 15.2, 1500.0, 90.0),
        RIDGE,
    )
    assert report.crash is None and not report.clearance_warnings and report.ok
    # the ridge is crossed: the smallest clearance is the altitude above the 1000 m crest
    np.testing.assert_allclose(float(path.min_clearance_m), 500.0, atol=5.0)


def test_waypoint_and_path_off_the_map_are_reported():
    path, report = planning.plan_route(
        guidance.make_route([wp(58.25, 14.97, alt=1500.0)], max_waypoints=N_WP), start(58.25, 15.03, 1500.0, -90.0),
        RIDGE,
    )
    assert report.waypoints_off_map == (0,)
    assert report.off_map_time_s is not None and 0.0 < report.off_map_time_s < float(path.arrival_time_s[0])
    assert any("outside the terrain map" in w for w in report.warnings)


# --- unreachable waypoint ----------------------------------------------------------------


def test_too_tight_waypoint_pair_gets_the_circling_warning():
    # wp 1 lies 300 m abeam of wp 0 (tolerance 50 m) at 250 m/s: inside the smallest turn circle,
    # R = V² / (g tan φ_max) ≈ 3.7 km, so pure-pursuit guidance can only circle it.
    v, tol, sep = 250.0, 50.0, 300.0
    r_min = v**2 / (G * math.tan(GP.roll_max_rad))
    assert r_min - math.hypot(r_min - sep, 0.0) > tol  # the waypoint lies > tol inside the circle
    la, lo = offset_deg(3000.0, 0.0)
    lb, lob = offset_deg(3000.0, sep)
    path, report = planning.plan_route(
        guidance.make_route([wp(la, lo, v=v, tol=tol), wp(lb, lob, v=v, tol=tol)], max_waypoints=N_WP),
        start(v=v), RIDGE,
    )
    assert bool(path.circling) and int(path.circling_wp) == 1 and not bool(path.finished)
    assert report.unreachable_waypoint == 1 and report.arrival_times_s[1] is None
    assert any("waypoint 1 unreachable" in w for w in report.warnings)
    # detected after about two turns of the minimum circle, not before
    t_turn = 2.0 * math.pi * r_min / v
    assert 1.5 * t_turn < report.circling_time_s - report.arrival_times_s[0] < 3.0 * t_turn


# --- real terrain, transformations -------------------------------------------------------


def test_route_over_jacksboro_plans_and_reports_monotone_arrival_times():
    lm = {m.name: m for m in terrain.LANDMARKS["jacksboro"]}
    pts = [
        (36.30, -84.38),
        (36.42, -84.30),
        (lm["LaFollette, TN"].lat_deg, lm["LaFollette, TN"].lon_deg),
        (36.25, -84.10),
        (lm["Cross Mountain"].lat_deg, lm["Cross Mountain"].lon_deg),
        (lm["Caryville, TN"].lat_deg, lm["Caryville, TN"].lon_deg),
        (36.40, -84.20),
    ]
    wps = [wp(a, b, alt=1600.0, v=200.0) for a, b in pts]
    path, report = planning.plan_route(wps, start(36.18, -84.40, 1600.0, 0.0, 200.0), "jacksboro")
    assert report.finished and not report.truncated and report.unreachable_waypoint is None
    t = np.array(report.arrival_times_s, dtype=float)
    assert len(t) == 7 and np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)
    assert report.crash is None and not report.waypoints_off_map
    text = str(report)
    assert "arrival" in text and text.count("\n") >= 9 and f"{t[-1]:.1f}" in text
    # the clearance is the altitude over the shipped DEM (max 1076 m, Cross Mountain)
    v = np.asarray(path.valid)
    assert np.asarray(path.terrain_m)[v].max() > 900.0
    assert float(path.min_clearance_m) > 1600.0 - 1076.0 - 100.0


def test_vmap_over_start_headings_equals_a_loop():
    la, lo = offset_deg(5000.0, 0.0)
    lb, lob = offset_deg(5000.0, 9000.0)
    route = guidance.make_route([wp(la, lo), wp(lb, lob)], max_waypoints=N_WP)
    st = start()
    headings = jnp.deg2rad(jnp.array([0.0, 60.0, -120.0]))
    batched = jax.jit(jax.vmap(lambda h: planning.plan(route, st._replace(heading_rad=h), RIDGE, PP, GP)))(headings)
    for i in range(3):
        single = PLAN(route, st._replace(heading_rad=headings[i]), RIDGE, PP, GP)
        for name, a, b in zip(planning.PlannedPath._fields, batched, single):
            np.testing.assert_allclose(np.asarray(a)[i], np.asarray(b), rtol=1e-12, atol=1e-9, err_msg=name)


def test_jit_equals_eager_on_a_short_plan():
    params = PlannerParams(max_steps=200)
    route = guidance.make_route([wp(*offset_deg(3000.0, 300.0))], max_waypoints=2)
    st = start(heading_deg=-10.0)
    eager = planning.plan(route, st, RIDGE, params, GP)
    jitted = jax.jit(planning.plan)(route, st, RIDGE, params, GP)
    for name, a, b in zip(planning.PlannedPath._fields, eager, jitted):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-9, err_msg=name)
    assert bool(eager.finished)


PLANNER_SHORT = PlannerParams(max_steps=300)


def test_arrival_time_gradient_wrt_speed_is_minus_distance_over_speed_squared():
    lat1 = 58.2  # 11 km north: about 70 steps
    route0 = guidance.make_route([wp(lat1, LON0)], max_waypoints=N_WP)

    def arrival(v):
        route = route0._replace(airspeed_mps=jnp.full((N_WP,), 1.0) * v)
        return planning.plan(route, start()._replace(airspeed_mps=v), RIDGE, PLANNER_SHORT, GP).arrival_time_s[0]

    v = 250.0
    grad = float(jax.jit(jax.grad(arrival))(jnp.asarray(v)))
    dist = scipy.integrate.quad(
        lambda lat: float(earth.meridian_radius_m(lat)) + 1000.0, math.radians(LAT0), math.radians(lat1)
    )[0]
    np.testing.assert_allclose(grad, -(dist - 200.0) / v**2, rtol=1e-5)


# --- static input errors -------------------------------------------------------------------


def test_bad_inputs_raise_value_errors_naming_the_argument():
    route = guidance.make_route([wp(58.2, 15.2)])
    with pytest.raises(ValueError, match="heading_deg"):
        planning.make_start({"lat_deg": 58.0, "lon_deg": 15.0, "alt_m": 0.0, "airspeed_mps": 100.0})
    with pytest.raises(ValueError, match="airspeed_mps"):
        start(v=0.0)
    with pytest.raises(ValueError, match="unknown field"):
        planning.make_start({"lat_deg": 58.0, "lon_deg": 15.0, "alt_m": 0.0, "heading_deg": 0.0,
                             "airspeed_mps": 100.0, "speed": 1.0})
    with pytest.raises(ValueError, match="max_steps"):
        planning.plan(route, start(), RIDGE, PlannerParams(max_steps=1), GP)
    with pytest.raises(ValueError, match="terrain"):
        planning.plan(route, start(), "jacksboro", PP, GP)
    with pytest.raises(ValueError, match="start"):
        planning.plan(route, (0.0, 0.0, 0.0, 0.0, 1.0), RIDGE, PP, GP)
    with pytest.raises(ValueError, match="unknown terrain name"):
        planning.plan_route(route, start(), "atlantis")
    with pytest.raises(ValueError, match="near_waypoint_time_s"):
        planning.plan_route(route, start(), RIDGE, params=PlannerParams(near_waypoint_time_s=1.0))
