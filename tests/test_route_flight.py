"""Acceptance flights of the closed loop (thesis Ch. 4, §5.1, Fig. 5.1, App. B §6).

* The shipped ``simple_ins`` route over the Jacksboro terrain (six
  waypoints, turns of 93°–120°, climbs and descents, 120–280 m/s) flown to
  its end by the F-16 under guidance and autopilot: waypoints, limits,
  sideslip, tracking, and the preliminary flight path against the flown one.
* The shipped ``gcas_ridge`` route into Cross Mountain with GCAS on and off.

Bounds are stated next to each assertion, with what was measured when they
were set (RK4, T = 0.01 s, log every 0.1 s).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav.math import earth, terrain
from jaxnav import planning, scenario, sim
from jaxnav.studies.setup import closed_loop_setup

ROUTE_TIME_S = 600.0  # the route ends at ≈ 527 s
DECIMATE = 10
LOG_DT_S = 0.1


@pytest.fixture(scope="module")
def route_setup():
    return closed_loop_setup(scenario.load_example("simple_ins"))


@pytest.fixture(scope="module")
def flight(route_setup):
    res = sim.run(route_setup, max_time_s=ROUTE_TIME_S, decimate=DECIMATE, key=jax.random.key(0))
    log = {k: np.asarray(v) for k, v in res.log._asdict().items()}
    return res, log


def _distance_to(log, lat_rad, lon_rad):
    off = jax.vmap(lambda la, lo, h: earth.delta_north_east_m(la, lo, lat_rad, lon_rad, h))(
        jnp.asarray(log["lat_rad"]), jnp.asarray(log["lon_rad"]), jnp.asarray(log["alt_m"])
    )
    return np.hypot(np.asarray(off.north_m), np.asarray(off.east_m))


def _arrival_rows(log, route):
    """First active log row inside each waypoint's tolerance circle (−1 if none)."""
    rows = []
    for k in range(route.lat_rad.shape[0]):
        d = _distance_to(log, route.lat_rad[k], route.lon_rad[k])
        inside = np.flatnonzero((d < float(route.tolerance_m[k])) & (log["wp_index"] >= k) & (log["wp_index"] <= k + 1))
        rows.append(int(inside[0]) if inside.size else -1)
    return rows


def test_every_waypoint_reached_in_order_within_tolerance_without_crash(route_setup, flight):
    res, log = flight
    route = route_setup.params.route
    n = route.lat_rad.shape[0]
    rows = _arrival_rows(log, route)
    assert all(r >= 0 for r in rows), rows  # each tolerance circle (200 m) entered
    assert np.all(np.diff(rows) > 0)  # in route order
    # the guidance switches to the next waypoint at the first 0.01 s step inside the circle
    for k in range(n - 1):
        assert log["wp_index"][rows[k] - 1] == k and log["wp_index"][rows[k]] == k + 1
    h = res.health
    assert bool(h.finished) and not bool(h.crashed) and not bool(h.nonfinite)
    assert not bool(h.envelope_exit) and not bool(h.circling) and not bool(h.supervisor.warning)
    assert float(np.min(log["alt_m"] - log["ground_m"])) > 300.0  # legs planned ≥ 300 m above the terrain
    assert not np.any(log["gcas_active"])
    # the route took ≈ 527 s (the last circle entered then)
    t_end = float(log["time_s"][rows[-1]])
    assert 480.0 < t_end < 580.0
    # past the route end the aircraft flies on to the end of the flight time (not frozen),
    # holding the heading it had there and the last waypoint's altitude
    assert bool(h.active) and bool(np.all(log["active"]))
    hold = log["time_s"] > t_end + 30.0
    assert hold.sum() * LOG_DT_S > 30.0
    yaw_end = log["euler_rad"][rows[-1], 0]
    assert np.degrees(np.abs(np.angle(np.exp(1j * (log["euler_rad"][hold, 0] - yaw_end))))).max() < 2.0
    assert np.abs(log["alt_m"][hold] - float(route.alt_m[n - 1])).max() < 30.0


def _en_route(log, route):
    """Active rows up to the arrival at the last waypoint (the hold past it is checked separately)."""
    last = _arrival_rows(log, route)[-1]
    return log["active"] & (np.arange(log["active"].size) <= last)


def test_load_factor_limits_and_sideslip_in_turns(route_setup, flight):
    _, log = flight
    act = _en_route(log, route_setup.params.route)
    nz_g = -log["load_factor_b"][act, 2]  # normal load factor, +1 in level flight
    # waypoint mode limits −1 … 5 g (thesis (4.17)); measured −0.64 … 2.46 g
    assert nz_g.min() >= -1.0 and nz_g.max() <= 5.0
    roll_deg = np.degrees(log["euler_rad"][act, 2])
    assert np.abs(roll_deg).max() > 55.0  # the 280 m/s turn banks to the 60° roll limit
    beta_deg = np.degrees(np.abs(log["beta_rad"][act]))
    turning = np.abs(roll_deg) > 20.0
    assert turning.sum() * LOG_DT_S > 60.0  # over a minute of turning flight
    # coordinated turns: |β| ≤ 2° throughout (measured 1.25°, in the roll-in at 280 m/s)
    assert beta_deg[turning].max() <= 2.0 and beta_deg.max() <= 2.0


def test_altitude_and_airspeed_tracking_in_steady_segments(route_setup, flight):
    _, log = flight
    route = route_setup.params.route
    gp = route_setup.params.guidance
    act = _en_route(log, route)
    wp = np.minimum(log["wp_index"], route.lat_rad.shape[0] - 1)
    v_err = log["airspeed_mps"] - np.asarray(route.airspeed_mps)[wp]
    rows = _arrival_rows(log, route)

    # Altitude: the guidance flies the glide path γ_D = clip(atan(Δh / (K_h d)), γ_min, γ_max)
    # (thesis (4.15)) to each waypoint. Recomputed here from the logged position:
    d = np.array([_distance_to(log, route.lat_rad[k], route.lon_rad[k]) for k in range(route.lat_rad.shape[0])])
    d_active = d[wp, np.arange(wp.size)]
    h_diff = np.asarray(route.alt_m)[wp] - log["alt_m"]
    gamma_des = np.clip(np.arctan(h_diff / (float(gp.altitude_gain) * np.maximum(d_active, 1.0))),
                        float(gp.gamma_min_rad), float(gp.gamma_max_rad))  # fmt: skip
    v = log["vel_ned_mps"]
    gamma = np.arcsin(-v[:, 2] / np.linalg.norm(v, axis=1))
    switch_t = np.concatenate([[0.0], log["time_s"][rows[:-1]]])
    since_switch = log["time_s"] - switch_t[wp]
    wings_level = np.abs(np.degrees(log["euler_rad"][:, 2])) < 3.0
    steady = act & wings_level & (since_switch > 20.0) & (d_active > 2000.0)
    assert steady.sum() * LOG_DT_S > 90.0  # well over a minute of steady flight along the legs (measured 100 s)
    # Steady state of the altitude channel: the pitch loop's integrator drives q_des to 0,
    # q_des = k Δγ − K_γ γ (guidance (4.17) through a_z,des, plus the vertical-velocity damping
    # K_γ v_D / V_T of the pitch channel), so γ_ss = k γ_D / (k + K_γ): with k = K_γ = 0.5/s and
    # K_h = 0.5 in (4.15) that is the straight line to the waypoint, γ ≈ atan(Δh / d).
    k = float(gp.gamma_gain_wp_per_s)
    k_gamma = float(route_setup.params.autopilot.flight_path_gain_per_s)
    gamma_ss = k * gamma_des / (k + k_gamma)
    # flight-path angle within 0.1° of that in steady flight (measured 0.05°, 100 s of such flight)
    assert np.degrees(np.abs(gamma - gamma_ss)[steady]).max() <= 0.1
    assert np.degrees(np.abs(gamma_des)[steady]).max() > 2.0  # real climbs and descents among them
    # altitude when a waypoint is reached: within 30 m of its altitude (measured ≤ 9.5 m)
    for k, r in enumerate(rows):
        assert abs(log["alt_m"][r] - float(route.alt_m[k])) <= 30.0, (k, log["alt_m"][r])

    # Airspeed: once a leg's speed error has settled into ±1 m/s it stays within ±1.5 m/s,
    # through the turns (measured ≤ 0.995 m/s; settling 14–61 s). Leg 3 (280 → 160 m/s in 62 s, idle thrust)
    # is too short to settle and is checked for deceleration instead.
    settled_legs = 0
    for k in range(route.lat_rad.shape[0]):
        leg = np.flatnonzero(act & (log["wp_index"] == k))
        inside = np.flatnonzero(np.abs(v_err[leg]) < 1.0)
        if inside.size == 0:
            assert k == 2 and np.all(np.diff(log["airspeed_mps"][leg][50:]) < 0.0)  # decelerating throughout
            continue
        settled_legs += 1
        assert np.abs(v_err[leg[inside[0]]:leg[-1] + 1]).max() <= 1.5, k
        assert (leg[inside[0]] - leg[0]) * LOG_DT_S < 70.0  # settles within 70 s of the switch
    assert settled_legs == 5


def test_preliminary_path_agrees_with_the_flown_path(route_setup, flight):
    """Thesis Fig. 5.1: the planner's first-order path against the flown one."""
    res, log = flight
    sc = scenario.load_example("simple_ins")
    route = route_setup.params.route
    si = sc.initial_state_si()
    start = planning.PlanStart(si.lat_rad, si.lon_rad, si.alt_m, si.yaw_rad, jnp.linalg.norm(si.vel_body_mps))
    path, report = planning.plan_route(route, start, route_setup.params.terrain, guidance_params=route_setup.params.guidance)
    assert report.finished and report.crash is None and report.unreachable_waypoint is None
    v = np.asarray(path.valid)
    plat, plon = np.asarray(path.lat_rad)[v], np.asarray(path.lon_rad)[v]
    act = _en_route(log, route)
    # horizontal distance of every flown point from the nearest planned point (planned
    # samples ≤ 2 s · 280 m/s apart on straight legs; 0.1 s in turns)
    n_per_rad = np.asarray(earth.north_east_m_per_rad(jnp.asarray(log["lat_rad"][act]), jnp.asarray(log["alt_m"][act])).north_m_per_rad)
    e_per_rad = np.asarray(earth.north_east_m_per_rad(jnp.asarray(log["lat_rad"][act]), jnp.asarray(log["alt_m"][act])).east_m_per_rad)
    dn = (log["lat_rad"][act][:, None] - plat[None, :]) * n_per_rad[:, None]
    de = (log["lon_rad"][act][:, None] - plon[None, :]) * e_per_rad[:, None]
    gap = np.hypot(dn, de).min(axis=1)
    # bound 400 m (measured 274 m, in the 280 m/s turn at WP2), 95 % of the path within 250 m
    assert gap.max() <= 400.0 and np.percentile(gap, 95) <= 250.0
    # arrival times: flown (first row inside the circle) vs planned, within 8 s (measured ≤ 4.6 s)
    rows = _arrival_rows(log, route)
    flown_t = log["time_s"][rows]
    planned_t = np.asarray(path.arrival_time_s)
    assert np.all(np.abs(planned_t - flown_t) <= 8.0), planned_t - flown_t
    # altitudes along the path agree at the arrivals too (both fly the same glide-path law)
    planned_alt = np.interp(flown_t, np.asarray(path.time_s)[v], np.asarray(path.alt_m)[v])
    assert np.all(np.abs(planned_alt - log["alt_m"][rows]) <= 60.0)


# --- GCAS ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ridge():
    setup = closed_loop_setup(scenario.load_example("gcas_ridge"))
    on = sim.run(setup, max_time_s=60.0, decimate=1)
    off_setup = setup._replace(
        params=setup.params._replace(guidance=setup.params.guidance._replace(gcas_enabled=jnp.zeros((), bool)))
    )
    off = sim.run(off_setup, max_time_s=60.0, decimate=1)
    return setup, on, off


def test_gcas_on_clears_the_ridge_and_reports_the_minimum_clearance(ridge):
    setup, on, _ = ridge
    log = on.log
    clearance = np.asarray(log.alt_m - log.ground_m)
    assert not bool(on.health.crashed) and not bool(on.health.nonfinite)
    assert np.any(np.asarray(log.gcas_active))
    # GCAS triggers at 20 m predicted clearance 1.5 s ahead; the pull-up keeps the aircraft
    # above the ground with margin (measured minimum 31.8 m)
    assert 5.0 < float(clearance.min()) < 200.0
    # it passed the summit latitude (Cross Mountain, 36.198° N) flying south
    assert float(np.degrees(np.asarray(log.lat_rad)).min()) < 36.198
    # and GCAS let go again after the recovery
    active = np.asarray(log.gcas_active)
    assert not active[-1]


def test_gcas_off_crashes_where_the_terrain_rises_through_the_flight_altitude(ridge):
    setup, _, off = ridge
    assert bool(off.health.crashed) and not bool(off.health.finished)
    t_crash = float(off.health.crash_time_s)
    # independent prediction: the aircraft flies level (750 m) due south from (36.30° N,
    # −84.23056°); the crash is where the terrain profile below that line first reaches the
    # flight altitude
    grid = setup.params.terrain
    lat0, lon0 = math.radians(36.30), math.radians(-84.23056)
    lat = np.linspace(lat0, math.radians(36.18), 24001)
    prof = np.asarray(jax.vmap(lambda la: terrain.height_m(grid, la, lon0))(jnp.asarray(lat)))
    log = off.log
    alt_before = np.asarray(log.alt_m)[np.asarray(log.active)]
    assert np.ptp(alt_before) < 1.0  # level flight until the impact
    h_flight = float(alt_before[-1])
    j = int(np.argmax(prof > h_flight))
    lat_hit = lat[j]
    dist_m = float(earth.delta_north_east_m(lat0, lon0, lat_hit, lon0, h_flight).north_m)
    speed = float(np.asarray(log.vel_ned_mps)[0, 0] * -1.0)  # southbound
    assert speed > 200.0
    # place: the frozen (crashed) position is within 30 m of the profile crossing
    crash_row = int(np.argmax(~np.asarray(log.active)))
    lat_crash = float(np.asarray(log.lat_rad)[crash_row])
    crash_gap_m = abs(float(earth.delta_north_east_m(lat_crash, lon0, lat_hit, lon0, h_flight).north_m))
    assert crash_gap_m < 30.0
    # time: distance / speed within 0.2 s (the heading and speed hold to < 0.1 %)
    assert abs(t_crash - abs(dist_m) / speed) < 0.2
    # the crash time lies inside the step where the clearance changed sign
    clear = np.asarray(log.alt_m - log.ground_m)
    t = np.asarray(log.time_s)
    k = int(np.argmax(clear < 0.0)) if np.any(clear < 0.0) else crash_row
    assert t[k] - 0.01 - 1e-9 <= t_crash <= t[k] + 1e-9
