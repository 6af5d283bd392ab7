"""Tests of waypoint guidance and GCAS (jaxnav.guidance; thesis §4.2.1, §4.2.2)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav.math import earth, rotations
from jaxnav import guidance
from jaxnav.guidance import GuidanceParams, NavInputs

LAT0 = math.radians(58.4)
LON0 = math.radians(15.6)
G = guidance.G0_MPS2
PARAMS = GuidanceParams()


def flat_ground(lat_rad, lon_rad):
    return jnp.zeros_like(lat_rad)


STEP = jax.jit(guidance.guidance_step, static_argnums=(4,))


def offset_to_latlon(north_m, east_m, alt_m=0.0, lat0=LAT0, lon0=LON0):
    """Latitude and longitude of a point at local metre offsets (inverse of the guidance scaling)."""
    s = earth.north_east_m_per_rad(lat0, alt_m)
    return float(lat0 + north_m / s.north_m_per_rad), float(lon0 + east_m / s.east_m_per_rad)


def route_at(offsets_km, alts=None, *, speed=200.0, tf=False, tol=200.0):
    wps = []
    for k, (n_km, e_km) in enumerate(offsets_km):
        lat, lon = offset_to_latlon(1000.0 * n_km, 1000.0 * e_km)
        wps.append(
            {
                "lat_deg": math.degrees(lat),
                "lon_deg": math.degrees(lon),
                "alt_m": 1000.0 if alts is None else alts[k],
                "airspeed_mps": speed,
                "terrain_follow": tf,
                "tolerance_m": tol,
            }
        )
    return guidance.make_route(wps)


def nav_at(lat=LAT0, lon=LON0, alt=1000.0, vel=(200.0, 0.0, 0.0), yaw=0.0, pitch=0.0, roll=0.0,
           alpha=0.0, beta=0.0, speed=200.0):
    f = jnp.float64
    return NavInputs(
        lat_rad=jnp.asarray(lat, f), lon_rad=jnp.asarray(lon, f), alt_m=jnp.asarray(alt, f),
        vel_ned_mps=jnp.asarray(vel, f), yaw_rad=jnp.asarray(yaw, f), pitch_rad=jnp.asarray(pitch, f),
        roll_rad=jnp.asarray(roll, f), alpha_rad=jnp.asarray(alpha, f), beta_rad=jnp.asarray(beta, f),
        airspeed_mps=jnp.asarray(speed, f),
    )


def exact_ned_offset(lat0, lon0, h0, lat1, lon1, h1):
    """NED offset of point 1 from point 0: the ECEF chord projected on the local frame at point 0."""
    d = np.asarray(earth.geodetic_to_ecef(lat1, lon1, h1)) - np.asarray(earth.geodetic_to_ecef(lat0, lon0, h0))
    return np.asarray(earth.C_en(lat0, lon0)) @ d


# --- course control -----------------------------------------------------------------


@pytest.mark.parametrize("bearing_deg", [0.0, 45.0, 90.0, 135.0, 180.0, -135.0, -90.0, -45.0])
def test_desired_heading_points_along_ecef_projected_offset(bearing_deg):
    d = 2000.0
    b = math.radians(bearing_deg)
    route = route_at([(d / 1000 * math.cos(b), d / 1000 * math.sin(b))])
    _, cmd = STEP(guidance.init_guidance_state(), nav_at(), route, PARAMS, flat_ground)
    ned = exact_ned_offset(LAT0, LON0, 1000.0, float(route.lat_rad[0]), float(route.lon_rad[0]), 1000.0)
    expected = math.atan2(ned[1], ned[0])
    # the flat lat/lon scaling and the chord differ by O(d tan(l) / 2R) ~ 2.5e-4 rad at 2 km
    assert abs(float(earth.wrap_angle_rad(cmd.heading_des_rad - expected))) < 5e-4
    # and along the nominal compass bearing the route was laid out on (wrap keeps -pi == pi)
    assert abs(float(earth.wrap_angle_rad(cmd.heading_des_rad - b))) < 1e-6
    assert float(cmd.distance_m) == pytest.approx(math.hypot(ned[0], ned[1]), rel=1e-3)
    assert -math.pi < float(cmd.heading_des_rad) <= math.pi


def test_first_order_radii_option_changes_distance_by_less_than_flattening():
    route = route_at([(3.0, 4.0)])
    _, exact = STEP(guidance.init_guidance_state(), nav_at(), route, PARAMS, flat_ground)
    _, first = guidance.guidance_step(guidance.init_guidance_state(), nav_at(), route, PARAMS, flat_ground,
                                      first_order_radii=True)
    rel = abs(float(first.distance_m) / float(exact.distance_m) - 1.0)
    assert 0.0 < rel < earth.FLATTENING  # the first-order radii are wrong by O(e^2) only


@pytest.mark.parametrize("psi_c", [0.0, 1.0, -2.5])
def test_right_turn_rule_near_pi_and_shortest_way_otherwise(psi_c):
    for sign in (1.0, -1.0):
        d_big = float(guidance.heading_error_rad(psi_c + sign * 0.96 * math.pi, psi_c))
        assert d_big == pytest.approx(0.96 * math.pi, abs=1e-12)  # always right (positive)
        d_half = float(guidance.heading_error_rad(psi_c + sign * 0.5 * math.pi, psi_c))
        assert d_half == pytest.approx(sign * 0.5 * math.pi, abs=1e-12)
        d_small = float(guidance.heading_error_rad(psi_c + sign * 0.94 * math.pi, psi_c))
        assert d_small == pytest.approx(sign * 0.94 * math.pi, abs=1e-12)


def test_waypoint_behind_left_gives_right_turn_and_right_roll():
    b = -0.96 * math.pi  # bearing of the waypoint, aircraft heading north
    route = route_at([(5.0 * math.cos(b), 5.0 * math.sin(b))])
    _, cmd = STEP(guidance.init_guidance_state(), nav_at(), route, PARAMS, flat_ground)
    assert float(cmd.dpsi_rad) > 0.9 * math.pi
    assert float(cmd.yaw_rate_des_radps) > 0.0 and float(cmd.roll_des_rad) > 0.0


def test_yaw_rate_ratio_and_its_max_min_limits():
    p = PARAMS
    k = p.course_gain_s_per_m
    # inside the limits: r = dpsi / (K d)
    assert float(guidance.desired_yaw_rate_radps(0.3, 2000.0, p)) == pytest.approx(0.3 / (k * 2000.0), rel=1e-12)
    assert float(guidance.desired_yaw_rate_radps(-0.3, 2000.0, p)) == pytest.approx(-0.3 / (k * 2000.0), rel=1e-12)
    # upper limit
    assert float(guidance.desired_yaw_rate_radps(2.0, 300.0, p)) == pytest.approx(p.yaw_rate_max_radps, rel=1e-12)
    assert float(guidance.desired_yaw_rate_radps(-2.0, 300.0, p)) == pytest.approx(-p.yaw_rate_max_radps, rel=1e-12)
    # lower limit for a far waypoint and a clear heading error
    assert 0.5 / (k * 1e6) < p.yaw_rate_min_radps
    assert float(guidance.desired_yaw_rate_radps(0.5, 1e6, p)) == pytest.approx(p.yaw_rate_min_radps, rel=1e-12)
    # ... fading to zero as dpsi -> 0 (no bang-bang around the course)
    small = 0.01
    assert float(guidance.desired_yaw_rate_radps(small, 1e6, p)) == pytest.approx(small / p.heading_hold_time_s)
    assert float(guidance.desired_yaw_rate_radps(0.0, 1e6, p)) == 0.0


@pytest.mark.parametrize("speed", [120.0, 200.0, 280.0])
def test_coordinated_turn_roll_satisfies_level_turn_balance(speed):
    for r in (0.005, 0.02, 0.03):
        phi = float(guidance.coordinated_turn_roll_rad(r, speed, math.radians(80.0)))
        psi_dot = r / math.cos(phi)  # (4.12): body rate r = psi_dot cos(phi)
        assert math.tan(phi) == pytest.approx(speed * psi_dot / G, rel=1e-10)  # (4.11)
        lift = G / math.cos(phi)  # per unit mass, (4.10) second equation
        assert lift * math.sin(phi) == pytest.approx(speed * psi_dot, rel=1e-10)  # (4.10) first equation
    # the roll limit
    phi_max = math.radians(60.0)
    assert float(guidance.coordinated_turn_roll_rad(0.2, speed, phi_max)) == pytest.approx(phi_max, rel=1e-12)
    assert float(guidance.coordinated_turn_roll_rad(-0.2, speed, phi_max)) == pytest.approx(-phi_max, rel=1e-12)


# --- altitude control ----------------------------------------------------------------


def test_thesis_flight_path_angle_matches_velocity_vector():
    def exact(theta, alpha, beta, phi):
        v_b = np.array([math.cos(alpha) * math.cos(beta), math.sin(beta), math.sin(alpha) * math.cos(beta)])
        v_l = np.asarray(rotations.euler_to_dcm(0.3, theta, phi)) @ v_b
        return v_l, math.atan2(-v_l[2], math.hypot(v_l[0], v_l[1]))

    # wings level, no sideslip: (4.16) is exact, gamma = theta - alpha
    v_l, g_exact = exact(0.2, 0.07, 0.0, 0.0)
    assert float(guidance.true_flight_path_angle_rad(0.2, 0.07, 0.0, 0.0)) == pytest.approx(g_exact, abs=1e-12)
    assert float(guidance.flight_path_angle_from_velocity_rad(jnp.asarray(v_l))) == pytest.approx(g_exact, abs=1e-12)
    # banked with sideslip: (4.16) is the small-angle form, error second order in the angles
    v_l, g_exact = exact(0.1, 0.05, 0.02, 0.5)
    assert abs(float(guidance.true_flight_path_angle_rad(0.1, 0.05, 0.02, 0.5)) - g_exact) < 3e-3
    assert float(guidance.flight_path_angle_from_velocity_rad(jnp.asarray(v_l))) == pytest.approx(g_exact, abs=1e-12)


def test_desired_flight_path_angle_is_atan_and_clipped():
    p = PARAMS
    assert float(guidance.desired_flight_path_angle_rad(100.0, 4000.0, p)) == pytest.approx(
        math.atan(100.0 / (p.altitude_gain * 4000.0)), rel=1e-12)
    assert float(guidance.desired_flight_path_angle_rad(5000.0, 1000.0, p)) == pytest.approx(p.gamma_max_rad)
    assert float(guidance.desired_flight_path_angle_rad(-5000.0, 1000.0, p)) == pytest.approx(p.gamma_min_rad)


def test_load_factor_trim_values_and_limits_per_mode():
    p = PARAMS
    nz = guidance.normal_load_factor_command_g
    assert float(nz(0.0, 0.0, 0.0, 200.0, False, p)) == pytest.approx(1.0, abs=1e-12)  # level: 1 g
    # level 60 degree banked turn: n = 1 / cos(60) = 2 g
    assert float(nz(0.0, 0.0, math.radians(60.0), 200.0, False, p)) == pytest.approx(2.0, rel=1e-12)
    # unsaturated: V gamma_dot = g (n - cos gamma), gamma_dot = k dgamma
    dg = 0.02
    assert float(nz(dg, 0.0, 0.0, 200.0, False, p)) == pytest.approx(1.0 + 200.0 * p.gamma_gain_wp_per_s * dg / G)
    # limits: -1..5 g waypoint, -2..9 g terrain follow (thesis §4.2.1.2)
    assert float(nz(0.5, 0.0, 0.0, 250.0, False, p)) == pytest.approx(5.0)
    assert float(nz(-0.5, 0.0, 0.0, 250.0, False, p)) == pytest.approx(-1.0)
    assert float(nz(0.5, 0.0, 0.0, 250.0, True, p)) == pytest.approx(9.0)
    assert float(nz(-0.5, 0.0, 0.0, 250.0, True, p)) == pytest.approx(-2.0)


def test_body_z_acceleration_gives_thesis_roll_compensation():
    # level flight: 1 g and no kinematic acceleration
    assert float(guidance.body_z_acceleration_mps2(1.0, 0.0, 0.0)) == pytest.approx(0.0, abs=1e-12)
    # level banked turn, n = 1/cos(phi): q = -a_z / U equals (g/V) tan(phi) sin(phi), thesis (4.19)
    phi, u = math.radians(50.0), 180.0
    a_z = float(guidance.body_z_acceleration_mps2(1.0 / math.cos(phi), 0.0, phi))
    assert -a_z / u == pytest.approx(G / u * math.tan(phi) * math.sin(phi), rel=1e-12)


def test_step_uses_terrain_follow_limits_of_active_waypoint():
    for tf, hi in ((False, 5.0), (True, 9.0)):
        route = route_at([(1.0, 0.0)], alts=[3000.0], tf=tf, speed=250.0)
        _, cmd = STEP(guidance.init_guidance_state(), nav_at(speed=250.0), route, PARAMS, flat_ground)
        assert float(cmd.nz_des_g) == pytest.approx(hi)
        assert bool(cmd.terrain_follow) == tf


# --- waypoint switching ---------------------------------------------------------------


def test_waypoint_switches_inside_tolerance_and_not_outside():
    route = route_at([(0.0, 0.0), (5.0, 0.0)], alts=[1000.0, 1000.0], tol=300.0)
    # waypoint 0 moved to 299 m and 301 m north of the aircraft; altitude 800 m off: not required
    for dist, expect in ((299.0, 1), (301.0, 0)):
        lat, _ = offset_to_latlon(-dist, 0.0, alt_m=1800.0)
        state, cmd = STEP(guidance.init_guidance_state(), nav_at(lat=lat, alt=1800.0), route, PARAMS, flat_ground)
        assert int(state.wp_index) == expect and int(cmd.wp_index) == expect
        assert not bool(state.finished)
    assert int(route.count) == 2


def test_route_end_sets_finished_and_holds_heading_and_altitude():
    route = route_at([(0.1, 0.0)], alts=[1500.0])
    state, _ = STEP(guidance.init_guidance_state(), nav_at(yaw=0.7), route, PARAMS, flat_ground)
    assert bool(state.finished) and int(state.wp_index) == 0
    assert float(state.hold_yaw_rad) == pytest.approx(0.7)
    lat, lon = offset_to_latlon(9000.0, 4000.0)
    state2, cmd = STEP(state, nav_at(lat=lat, lon=lon, yaw=0.9, alt=1200.0), route, PARAMS, flat_ground)
    assert bool(state2.finished)
    assert float(cmd.heading_des_rad) == pytest.approx(0.7)
    assert float(cmd.dpsi_rad) == pytest.approx(-0.2)
    expected_gamma = math.atan(300.0 / (PARAMS.altitude_gain * PARAMS.hold_distance_m))
    assert float(cmd.gamma_des_rad) == pytest.approx(expected_gamma, rel=1e-12)
    assert float(cmd.airspeed_des_mps) == pytest.approx(200.0)


# --- GCAS ------------------------------------------------------------------------------


def _scan_steps(terrain_fn, params=PARAMS):
    def run(state, route, navs):
        def body(s, nav):
            s, cmd = guidance.guidance_step(s, nav, route, params, terrain_fn)
            return s, (s, cmd)

        return jax.lax.scan(body, state, navs)

    return jax.jit(run)


RUN_FLAT = _scan_steps(flat_ground)
FAR_ROUTE = route_at([(200.0, 0.0)])


def _descent_navs(h0, v_down, v_north, n_steps, dt):
    t = np.arange(n_steps) * dt
    s = earth.north_east_m_per_rad(LAT0, h0)
    lat = LAT0 + v_north * t / float(s.north_m_per_rad)
    alt = h0 - v_down * t
    gamma = -math.atan2(v_down, v_north)
    ones = np.ones(n_steps)
    return NavInputs(
        lat_rad=jnp.asarray(lat), lon_rad=jnp.asarray(LON0 * ones), alt_m=jnp.asarray(alt),
        vel_ned_mps=jnp.asarray(np.stack([v_north * ones, 0 * ones, v_down * ones], axis=1)),
        yaw_rad=jnp.zeros(n_steps), pitch_rad=jnp.asarray(gamma * ones), roll_rad=jnp.zeros(n_steps),
        alpha_rad=jnp.zeros(n_steps), beta_rad=jnp.zeros(n_steps),
        airspeed_mps=jnp.asarray(math.hypot(v_down, v_north) * ones),
    )


def test_gcas_triggers_when_predicted_clearance_falls_below_threshold():
    h0, vd, dt = 1000.3, 50.0, PARAMS.dt_s
    n = 2000
    _, (states, cmds) = RUN_FLAT(guidance.init_guidance_state(), FAR_ROUTE, _descent_navs(h0, vd, 200.0, n, dt))
    active = np.asarray(states.gcas_active)
    k = int(np.argmax(active))
    assert active[k] and not active[:k].any()
    t_hand = (h0 - PARAMS.gcas_threshold_m - PARAMS.gcas_horizon_s * vd) / vd  # 18.106 s
    assert t_hand <= k * dt < t_hand + dt + 1e-9
    assert active[k:].all()  # still descending: stays active
    assert (np.asarray(cmds.mode)[k:] == guidance.MODE_LOADFACTOR).all()
    # the avoidance vector's body-z component at pitch theta = -atan(v_D / v_N): -n_max cos(theta)
    n_z_body = np.asarray(cmds.loadfactor_des_b_g)[k:, 2]
    assert n_z_body == pytest.approx(-PARAMS.gcas_nmax_g * math.cos(math.atan2(vd, 200.0)))


def test_gcas_does_not_trigger_with_high_clearance_or_when_disabled():
    _, (states, _) = RUN_FLAT(guidance.init_guidance_state(), FAR_ROUTE, _descent_navs(3000.0, 50.0, 200.0, 2000, 0.01))
    assert not np.asarray(states.gcas_active).any()
    off = GuidanceParams(gcas_enabled=False)
    _, cmd = STEP(guidance.init_guidance_state(), nav_at(alt=10.0, vel=(200.0, 0.0, 50.0)), FAR_ROUTE, off, flat_ground)
    assert int(cmd.mode) == guidance.MODE_WAYPOINT


def _ridge_at(north_m):
    lat_ridge = offset_to_latlon(north_m, 0.0)[0]

    def terrain(lat_rad, lon_rad):
        return jnp.where(lat_rad > lat_ridge, 490.0, 0.0)

    return terrain


def test_gcas_looks_ahead_along_velocity_at_the_terrain():
    nav = nav_at(alt=500.0, vel=(200.0, 0.0, 0.0))  # level, 300 m covered in 1.5 s
    _, near = guidance.guidance_step(guidance.init_guidance_state(), nav, FAR_ROUTE, PARAMS, _ridge_at(250.0))
    _, far = guidance.guidance_step(guidance.init_guidance_state(), nav, FAR_ROUTE, PARAMS, _ridge_at(350.0))
    assert int(near.mode) == guidance.MODE_LOADFACTOR and float(near.clearance_pred_m) == pytest.approx(10.0, abs=1e-6)
    assert int(far.mode) == guidance.MODE_WAYPOINT and float(far.clearance_pred_m) == pytest.approx(500.0, abs=1e-6)


@pytest.mark.parametrize("roll_deg", [0.0, 60.0, -60.0])
def test_gcas_avoidance_vector_points_up_in_local_frame(roll_deg):
    phi = math.radians(roll_deg)
    n_b = np.asarray(guidance.gcas_avoidance_vector_b_g(0.4, 0.0, phi, 9.0))
    # level: body components of "up" are (0, -sin(phi), -cos(phi)) (y right wing, z down)
    np.testing.assert_allclose(n_b, [0.0, -9.0 * math.sin(phi), -9.0 * math.cos(phi)], atol=1e-12)
    # in a general attitude the vector resolved back into L is (0, 0, -9)
    n_b = guidance.gcas_avoidance_vector_b_g(0.4, 0.3, phi, 9.0)
    np.testing.assert_allclose(np.asarray(rotations.euler_to_dcm(0.4, 0.3, phi) @ n_b), [0, 0, -9.0], atol=1e-12)
    # through the step: loadfactor mode, wings-level roll demand, n_z = lift-axis component
    _, cmd = STEP(guidance.init_guidance_state(), nav_at(alt=15.0, roll=phi), FAR_ROUTE, PARAMS, flat_ground)
    assert int(cmd.mode) == guidance.MODE_LOADFACTOR
    np.testing.assert_allclose(np.asarray(cmd.loadfactor_des_b_g), [0.0, -9.0 * math.sin(phi), -9.0 * math.cos(phi)],
                               atol=1e-12)
    assert float(cmd.nz_des_g) == pytest.approx(9.0 * math.cos(phi))
    assert float(cmd.roll_des_rad) == 0.0 and float(cmd.yaw_rate_des_radps) == 0.0


def test_gcas_recovers_after_clearance_and_climb_held_for_recovery_time():
    dt, t_rec = PARAMS.dt_s, PARAMS.gcas_recovery_time_s
    state, _ = STEP(guidance.init_guidance_state(), nav_at(alt=15.0), FAR_ROUTE, PARAMS, flat_ground)
    assert bool(state.gcas_active)
    n = 200
    # climbing (gamma = 10 deg) but predicted clearance 40 m < 20 + 30 m: stays in loadfactor mode
    low = _descent_navs(40.0, 0.0, 200.0, n, dt)._replace(pitch_rad=jnp.full(n, math.radians(10.0)))
    _, (s_low, _) = RUN_FLAT(state, FAR_ROUTE, low)
    assert np.asarray(s_low.gcas_active).all()
    # high clearance but descending: stays
    _, (s_desc, _) = RUN_FLAT(state, FAR_ROUTE, _descent_navs(800.0, 5.0, 200.0, n, dt))
    assert np.asarray(s_desc.gcas_active).all()
    # high clearance and climbing: back to waypoint mode after the recovery time
    climb = low._replace(alt_m=jnp.full(n, 500.0))
    _, (s_up, c_up) = RUN_FLAT(state, FAR_ROUTE, climb)
    active = np.asarray(s_up.gcas_active)
    k = int(np.argmin(active))
    assert not active[k] and active[:k].all() and not active[k:].any()
    assert (k + 1) * dt == pytest.approx(t_rec, abs=1.5 * dt)
    assert int(np.asarray(c_up.mode)[-1]) == guidance.MODE_WAYPOINT


# --- circling detection -----------------------------------------------------------------


def _orbit_navs(center_n, center_e, radius, speed, n_steps, dt):
    t = np.arange(n_steps) * dt
    w = speed / radius
    ang = w * t  # clockwise (right-hand) orbit seen from above: heading = ang + pi/2
    north = center_n + radius * np.cos(ang)
    east = center_e + radius * np.sin(ang)
    yaw = np.asarray(earth.wrap_angle_rad(jnp.asarray(ang + math.pi / 2)))
    s = earth.north_east_m_per_rad(LAT0, 1000.0)
    lat = LAT0 + north / float(s.north_m_per_rad)
    lon = LON0 + east / float(s.east_m_per_rad)
    v = np.stack([speed * np.cos(yaw), speed * np.sin(yaw), 0 * t], axis=1)
    z = jnp.zeros(n_steps)
    return NavInputs(
        lat_rad=jnp.asarray(lat), lon_rad=jnp.asarray(lon), alt_m=jnp.full(n_steps, 1000.0),
        vel_ned_mps=jnp.asarray(v), yaw_rad=jnp.asarray(yaw), pitch_rad=z, roll_rad=z, alpha_rad=z, beta_rad=z,
        airspeed_mps=jnp.full(n_steps, speed),
    )


@pytest.mark.parametrize("center_offset_km, expected_orbits", [(0.0, 2.0), (1.0, 2.5)])
def test_circling_flag_on_orbit_around_unreachable_waypoint(center_offset_km, expected_orbits):
    """Flag rises after 4 pi of turning without progress.

    Centred orbit: the distance never shrinks, so the count starts at once and the flag
    rises after 2 orbits. Orbit centred 1 km north of the waypoint, starting at its far
    (northern) point: the distance shrinks for half an orbit, then the count starts, so
    the flag rises after 2.5 orbits.
    """
    route = route_at([(0.0, 0.0)])
    radius, speed, dt = 3000.0, 200.0, 0.1
    period = 2 * math.pi * radius / speed
    n = int(2.7 * period / dt)
    navs = _orbit_navs(1000.0 * center_offset_km, 0.0, radius, speed, n, dt)
    _, (states, _) = RUN_FLAT(guidance.init_guidance_state(), route, navs)
    circling = np.asarray(states.circling)
    k = int(np.argmax(circling))
    assert circling[k] and not circling[:k].any() and circling[k:].all()  # sticky
    assert k * dt / period == pytest.approx(expected_orbits, abs=0.02)
    assert not np.asarray(states.gcas_active).any()


def test_no_circling_for_u_turn_towards_waypoint_then_approach():
    route = route_at([(20.0, 0.0)])
    speed, dt, radius = 200.0, 0.1, 1500.0
    # heading south, semicircle turn to the right onto north, then straight north
    n_turn = int(math.pi * radius / speed / dt)
    ang = np.arange(n_turn) * dt * speed / radius
    north_t, east_t = radius * np.sin(ang), -radius + radius * np.cos(ang)
    yaw_t = math.pi + ang
    n_str = 400
    north_s = north_t[-1] + speed * dt * np.arange(1, n_str + 1)
    north = np.concatenate([north_t, north_s])
    east = np.concatenate([east_t, np.full(n_str, east_t[-1])])
    yaw = np.asarray(earth.wrap_angle_rad(jnp.asarray(np.concatenate([yaw_t, np.full(n_str, 2 * math.pi)]))))
    m = north.size
    s = earth.north_east_m_per_rad(LAT0, 1000.0)
    z = jnp.zeros(m)
    navs = NavInputs(
        lat_rad=jnp.asarray(LAT0 + north / float(s.north_m_per_rad)),
        lon_rad=jnp.asarray(LON0 + east / float(s.east_m_per_rad)), alt_m=jnp.full(m, 1000.0),
        vel_ned_mps=jnp.asarray(np.stack([speed * np.cos(yaw), speed * np.sin(yaw), 0 * north], axis=1)),
        yaw_rad=jnp.asarray(yaw), pitch_rad=z, roll_rad=z, alpha_rad=z, beta_rad=z, airspeed_mps=jnp.full(m, speed),
    )
    _, (states, _) = RUN_FLAT(guidance.init_guidance_state(), route, navs)
    assert not np.asarray(states.circling).any()
    turn = np.asarray(states.no_progress_turn_rad)
    # the distance grows while the heading is still southward: about the first half of the turn counts...
    assert 0.45 * math.pi < turn.max() < 0.7 * math.pi
    assert turn[-1] == 0.0  # ...and progress reset it


# --- transformations ----------------------------------------------------------------------


def _random_cases(n, seed=0):
    rng = np.random.default_rng(seed)
    navs, states = [], []
    for _ in range(n):
        lat, lon = offset_to_latlon(rng.uniform(-6000, 6000), rng.uniform(-6000, 6000))
        yaw = rng.uniform(-math.pi, math.pi)
        navs.append(nav_at(lat=lat, lon=lon, alt=rng.uniform(30, 3000), yaw=yaw, pitch=rng.uniform(-0.2, 0.2),
                           roll=rng.uniform(-1, 1), alpha=rng.uniform(0, 0.1), beta=rng.uniform(-0.02, 0.02),
                           vel=(150 * math.cos(yaw), 150 * math.sin(yaw), rng.uniform(-40, 40)), speed=150.0))
        states.append(guidance.init_guidance_state()._replace(
            wp_index=jnp.asarray(rng.integers(0, 3), jnp.int32), primed=jnp.asarray(True),
            prev_yaw_rad=jnp.asarray(yaw - 0.01), gcas_active=jnp.asarray(bool(rng.integers(0, 2)))))
    stack = lambda xs: jax.tree_util.tree_map(lambda *a: jnp.stack(a), *xs)  # noqa: E731
    return states, navs, stack(states), stack(navs)


ROUTE3 = route_at([(3.0, 1.0), (5.0, -4.0), (-2.0, -1.0)], alts=[800.0, 1500.0, 1200.0])


def _assert_trees_close(a, b, rtol=1e-12):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_allclose(np.asarray(x, dtype=float), np.asarray(y, dtype=float), rtol=rtol, atol=1e-12)


def test_vmap_over_states_equals_loop_and_jit_equals_no_jit():
    states, navs, s_b, n_b = _random_cases(6)
    vstep = jax.jit(jax.vmap(guidance.guidance_step, in_axes=(0, 0, None, None, None)), static_argnums=(4,))
    out_b = vstep(s_b, n_b, ROUTE3, PARAMS, flat_ground)
    for i in range(len(states)):
        one = STEP(states[i], navs[i], ROUTE3, PARAMS, flat_ground)
        _assert_trees_close(jax.tree_util.tree_map(lambda x: x[i], out_b), one)
    eager = guidance.guidance_step(states[0], navs[0], ROUTE3, PARAMS, flat_ground)
    _assert_trees_close(eager, STEP(states[0], navs[0], ROUTE3, PARAMS, flat_ground))


def test_roll_demand_gradient_wrt_position_matches_finite_differences():
    b = math.radians(20.0)
    route = route_at([(5.0 * math.cos(b), 5.0 * math.sin(b))])

    def roll_of(latlon):
        nav = nav_at(lat=latlon[0], lon=latlon[1], speed=120.0, vel=(120.0, 0.0, 0.0))
        return guidance.guidance_step(guidance.init_guidance_state(), nav, route, PARAMS, flat_ground)[1].roll_des_rad

    x = jnp.array([LAT0, LON0])
    grad = np.asarray(jax.jit(jax.grad(roll_of))(x))
    assert np.isfinite(grad).all() and np.abs(grad).min() > 0.0
    f = jax.jit(roll_of)
    h = 1e-7
    for j in range(2):
        e = jnp.zeros(2).at[j].set(h)
        fd = (float(f(x + e)) - float(f(x - e))) / (2 * h)
        assert grad[j] == pytest.approx(fd, rel=1e-5)
    # also finite exactly at a waypoint (zero offset)
    at_wp = jnp.array([route.lat_rad[0], route.lon_rad[0]])
    assert np.isfinite(np.asarray(jax.grad(roll_of)(at_wp))).all()


# --- closed loop --------------------------------------------------------------------------


def test_kinematic_closed_loop_reaches_every_waypoint():
    dt, speed, tau_roll = 0.02, 150.0, 0.5
    params = GuidanceParams(dt_s=dt)
    offsets = [(8.0, 0.0), (8.0, 8.0), (0.0, 8.0), (0.0, 0.0)]
    alts = [1500.0, 1200.0, 1000.0, 1300.0]
    route = route_at(offsets, alts=alts, speed=speed)

    def run(route):
        def body(carry, _):
            x, s = carry
            lat, lon, alt, psi, phi, gam = x
            vel = speed * jnp.stack([jnp.cos(gam) * jnp.cos(psi), jnp.cos(gam) * jnp.sin(psi), -jnp.sin(gam)])
            nav = NavInputs(lat, lon, alt, vel, psi, gam, phi, jnp.zeros(()), jnp.zeros(()), jnp.asarray(speed))
            s, cmd = guidance.guidance_step(s, nav, route, params, flat_ground)
            rates = earth.position_rates(lat, alt, vel)
            x_dot = jnp.stack([
                rates.lat_radps, rates.lon_radps, rates.alt_mps,
                G * jnp.tan(phi) / speed,  # coordinated turn, thesis (4.11)
                (cmd.roll_des_rad - phi) / tau_roll,  # first-order roll response
                G * (cmd.nz_des_g * jnp.cos(phi) - jnp.cos(gam)) / speed,  # vertical-plane path equation
            ])
            return (x + dt * x_dot, s), (x, s.finished, s.circling, s.gcas_active)

        x0 = jnp.array([LAT0, LON0, 1000.0, 0.0, 0.0, 0.0])
        return jax.lax.scan(body, (x0, guidance.init_guidance_state()), None, length=int(320.0 / dt))

    _, (xs, finished, circling, gcas) = jax.jit(run)(route)
    xs = np.asarray(xs)
    assert bool(np.asarray(finished)[-1]) and not np.asarray(circling).any() and not np.asarray(gcas).any()
    i0 = 0  # the closest approach to waypoint k is searched after that to waypoint k - 1
    for k in range(4):
        off = earth.delta_north_east_m(xs[i0:, 0], xs[i0:, 1], route.lat_rad[k], route.lon_rad[k], xs[i0:, 2])
        d = np.hypot(np.asarray(off.north_m), np.asarray(off.east_m))
        i = int(np.argmin(d))
        d, i = d[i:], i0 + i
        i0 = i
        assert d[0] < 200.0, f"waypoint {k} missed by {d[0]:.0f} m"
        assert abs(xs[i, 2] - alts[k]) < 50.0, f"waypoint {k} passed {xs[i, 2] - alts[k]:.0f} m off altitude"


# --- validation ---------------------------------------------------------------------------


def test_make_route_tuple_and_dict_forms_agree_and_pad():
    r1 = guidance.make_route([(58.0, 15.0, 1000.0, 200.0), (58.1, 15.2, 500.0, 180.0, True, 150.0)], max_waypoints=4)
    r2 = guidance.make_route([
        {"lat_deg": 58.0, "lon_deg": 15.0, "alt_m": 1000.0, "airspeed_mps": 200.0},
        {"lat_deg": 58.1, "lon_deg": 15.2, "alt_m": 500.0, "airspeed_mps": 180.0, "terrain_follow": True,
         "tolerance_m": 150.0},
    ], max_waypoints=4)
    _assert_trees_close(r1, r2)
    assert r1.lat_rad.shape == (4,) and int(r1.count) == 2
    assert np.asarray(r1.mask).tolist() == [True, True, False, False]
    assert float(r1.lat_rad[0]) == pytest.approx(math.radians(58.0))
    assert float(r1.tolerance_m[0]) == guidance.DEFAULT_TOLERANCE_M and float(r1.tolerance_m[1]) == 150.0
    assert np.asarray(r1.terrain_follow).tolist() == [False, True, True, True]


@pytest.mark.parametrize(
    "bad, words",
    [
        ({"lat_deg": 95.0}, ["waypoint 1", "lat_deg", "95.0"]),
        ({"lon_deg": float("nan")}, ["waypoint 1", "lon_deg", "finite"]),
        ({"airspeed_mps": 0.0}, ["waypoint 1", "airspeed_mps"]),
        ({"tolerance_m": -5.0}, ["waypoint 1", "tolerance_m"]),
        ({"terrain_follow": 1}, ["waypoint 1", "terrain_follow", "bool"]),
        ({"alt_m": "high"}, ["waypoint 1", "alt_m", "number"]),
        ({"speed": 3.0}, ["waypoint 1", "unknown", "speed"]),
    ],
)
def test_make_route_errors_name_waypoint_and_field(bad, words):
    good = {"lat_deg": 58.0, "lon_deg": 15.0, "alt_m": 1000.0, "airspeed_mps": 200.0}
    with pytest.raises(ValueError) as err:
        guidance.make_route([good, {**good, **bad}])
    for w in words:
        assert w in str(err.value)


def test_make_route_structural_errors():
    good = (58.0, 15.0, 1000.0, 200.0)
    with pytest.raises(ValueError, match="at least one"):
        guidance.make_route([])
    with pytest.raises(ValueError, match="max_waypoints"):
        guidance.make_route([good, good], max_waypoints=1)
    with pytest.raises(ValueError, match="waypoint 0.*missing.*airspeed_mps"):
        guidance.make_route([{"lat_deg": 58.0, "lon_deg": 15.0, "alt_m": 1000.0}])
    with pytest.raises(ValueError, match="waypoint 1.*4 to 6"):
        guidance.make_route([good, (58.0, 15.0)])


def test_step_option_errors():
    s, n = guidance.init_guidance_state(), nav_at()
    with pytest.raises(ValueError, match="gamma_source"):
        guidance.guidance_step(s, n, FAR_ROUTE, PARAMS, flat_ground, gamma_source="pitch")
    with pytest.raises(ValueError, match="terrain_height_fn"):
        guidance.guidance_step(s, n, FAR_ROUTE, PARAMS, 0.0)
    with pytest.raises(ValueError, match="vel_ned_mps"):
        guidance.guidance_step(s, n._replace(vel_ned_mps=jnp.zeros(2)), FAR_ROUTE, PARAMS, flat_ground)
