"""Tests of the hybrid closed-loop simulator (jaxnav.sim).

Every single-trajectory run below uses the same module-level jitted
``simulate`` with the same static arguments (config, 130 s, log every 10
steps), so it compiles once; the vmapped check compiles once more.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav.math import earth, rotations
from jaxnav import scenario, sim
from jaxnav.studies.setup import closed_loop_setup
from jaxnav.nav import imu
from jaxnav.nav.strapdown import NavState
from jaxnav.aircraft.trim import trim_level

MAX_T_S = 130.0  # ≥ 120 s: the first leg (WP1 reached at ≈ 75 s) and the start of the second
DECIMATE = 10
T_S = 0.01


@pytest.fixture(scope="module")
def setup():
    return closed_loop_setup(scenario.load_example("simple_ins"))


@pytest.fixture(scope="module")
def nominal(setup):
    return sim.run(setup, max_time_s=MAX_T_S, decimate=DECIMATE, key=jax.random.key(0))


def _perfect_imu(setup):
    spec = setup.init.imu_spec
    zero = jax.tree_util.tree_map(jnp.zeros_like, spec)
    # keep the Gauss-Markov correlation times (their std is zero, so they have no effect)
    zero = zero._replace(accel_gm_time_s=spec.accel_gm_time_s, gyro_gm_time_s=spec.gyro_gm_time_s)
    init = setup.init._replace(
        imu_spec=zero,
        ins_error_mean=jnp.zeros(9, jnp.float64),
        ins_error_std=jnp.zeros(9, jnp.float64),
    )
    return setup._replace(init=init)


def test_closed_loop_reaches_first_waypoint_tracks_airspeed_no_crash(setup, nominal):
    log, health = nominal.log, nominal.health
    route = setup.params.route
    # horizontal distance to WP1, computed from the logged truth with the WGS-84 radii
    off = jax.vmap(lambda la, lo, h: earth.delta_north_east_m(la, lo, route.lat_rad[0], route.lon_rad[0], h))(
        log.lat_rad, log.lon_rad, log.alt_m
    )
    dist = np.hypot(np.asarray(off.north_m), np.asarray(off.east_m))
    assert dist.min() < float(route.tolerance_m[0])  # 200 m (log spacing 0.1 s · 250 m/s = 25 m)
    assert int(log.wp_index[-1]) == 1
    assert not bool(health.crashed) and not bool(health.nonfinite) and not bool(health.envelope_exit)
    assert bool(health.active) and not bool(health.circling)
    t = np.asarray(log.time_s)
    v = np.asarray(log.airspeed_mps)
    t_switch = t[np.argmax(np.asarray(log.wp_index) == 1)]
    # leg 1 commands 250 m/s, leg 2 280 m/s: within 1.5 m/s once settled (40 s after the start / 25 s after the switch)
    leg1 = (t > 40.0) & (t < t_switch)
    leg2 = t > t_switch + 25.0
    assert leg1.sum() > 100 and leg2.sum() > 100
    assert np.max(np.abs(v[leg1] - 250.0)) < 1.5
    assert np.max(np.abs(v[leg2] - 280.0)) < 1.5
    # coordinated flight: |β| below 2° throughout (≈ 1.3° at the roll-in to 60° bank), below
    # 0.2° in the straight part of leg 1
    beta = np.abs(np.asarray(log.beta_rad))
    assert np.max(beta) < math.radians(2.0)
    assert np.max(beta[leg1]) < math.radians(0.2)
    assert np.max(np.abs(np.asarray(log.euler_rad)[:, 2])) > math.radians(45.0)  # it did turn


def test_supervisor_agrees_with_true_ins_to_micrometres(nominal):
    log, flags = nominal.log, nominal.health.supervisor
    # thesis Figs 6.3-6.4: ≤ 0.016 m horizontal, ≤ 0.04 m altitude over 5000 s of manoeuvring;
    # over 130 s here: bounds 1e-4 m, 1e-6 m/s, 1e-8 rad
    assert float(np.max(log.sup_horizontal_m)) < 1e-4
    assert float(np.max(log.sup_alt_m)) < 1e-4
    assert float(np.max(log.sup_vel_mps)) < 1e-5
    assert float(np.max(log.sup_angle_rad)) < 1e-8
    assert not bool(flags.warning)
    # the running maxima in the health flags cover the logged values (the flags see every step)
    assert float(flags.max_alt_m) >= float(np.max(log.sup_alt_m)) > 0.0
    assert float(flags.max_horizontal_m) >= float(np.max(log.sup_horizontal_m)) > 0.0


def test_perfect_imu_external_ins_tracks_true_ins_through_the_turns(setup):
    res = sim.run(_perfect_imu(setup), max_time_s=MAX_T_S, decimate=DECIMATE, key=jax.random.key(0))
    log = res.log
    # The held sample of each step is the constant (f, ω) that carries the mechanisation from
    # the true state at t_k to the true attitude and velocity at t_k + T, so with zero IMU
    # errors the external INS follows the true INS to the solvers' accuracy through the roll-in
    # to 60° bank (|ω| up to ≈ 1.6 rad/s). A sample taken at t_k and held instead lags by
    # ≈ T/2 · |ω| (8 mrad here, 2.4 m over the flight). Residuals: attitude and velocity are
    # matched per step up to the trapezoid on the earth/transport rates and on gravity and
    # Coriolis (O(T³) of their second derivatives) and the RK4 truncation (≈ 2e-10 rad, 1e-7 m/s
    # seen); position is not forced: for an acceleration linear within the step it is off by
    # −T²/12 · Δa per step, summing to T²/12 · |a_L(t) − a_L(0)| ≲ 8e-6 s² · 60 m/s² ≈ 5e-4 m
    # (≈ 1.2e-4 m seen). Bounds: 0.002 m, 1e-5 m/s, 1e-8 rad.
    pos = np.linalg.norm(np.asarray(log.ins_pos_err_ned_m), axis=1)
    vel = np.linalg.norm(np.asarray(log.ins_vel_err_ned_mps), axis=1)
    att = np.linalg.norm(np.asarray(log.ins_psi_rad), axis=1)
    w_max = np.max(np.linalg.norm(np.asarray(log.omega_b_radps), axis=1))
    assert w_max > 1.0  # the flight does roll hard
    assert np.max(pos) < 2e-3, np.max(pos)
    assert np.max(vel) < 1e-5, np.max(vel)
    assert np.max(att) < 1e-8, np.max(att)


def test_gyro_bias_gives_attitude_error_integral_of_rotated_bias(setup):
    # Only a constant gyro bias b: the attitude error obeys ψ̇ = −C_bl b − ω_il × ψ (Titterton &
    # Weston 2nd ed. §12.3.3, C_est = (I − [ψ×]) C_true), so ψ(t) ≈ −∫ C_bl(τ) b dτ; the
    # neglected ω_il × ψ term (|ω_il| ≈ 1e-4 rad/s) is ≲ 1.5 % of |ψ| after 130 s (0.8 % seen).
    # The reference integral uses the logged true attitude (trapezoid over the 0.1 s log
    # spacing; log row 0 is the start, t = 0).
    b = np.array([2e-5, -3e-5, 5e-5])
    perfect = _perfect_imu(setup)
    spec = perfect.init.imu_spec
    spec = spec._replace(gyro_bias_radps=spec.gyro_bias_radps._replace(mean=jnp.asarray(b)))
    res = sim.run(
        perfect._replace(init=perfect.init._replace(imu_spec=spec)),
        max_time_s=MAX_T_S, decimate=DECIMATE, key=jax.random.key(0),
    )
    log = res.log
    e = np.asarray(log.euler_rad)
    C = np.asarray(jax.vmap(rotations.euler_to_dcm)(e[:, 0], e[:, 1], e[:, 2]))
    Cb = C @ b
    t = np.asarray(log.time_s)
    assert t[0] == 0.0
    ref = -np.cumsum(0.5 * (Cb[1:] + Cb[:-1]) * np.diff(t)[:, None], axis=0)
    psi = np.asarray(log.ins_psi_rad)[1:]
    scale = np.linalg.norm(b) * t[1:]
    assert np.max(np.linalg.norm(psi - ref, axis=1) / scale) < 0.02
    # and the error is of the expected size at the end (not zero, not the hold lag)
    assert 0.5 * scale[-1] < np.linalg.norm(psi[-1]) <= 1.01 * scale[-1]


def test_open_loop_descent_into_flat_terrain_crashes_at_hand_computed_time(setup):
    # Flat terrain 500 m high (same grid shape: no recompilation), trimmed straight descent at
    # γ = -5°, 200 m/s, from 100 m above it, controls held at the trim, GCAS off. The aircraft
    # equations treat L as inertial and the true INS keeps ω_lb = 0, so v_L is constant:
    # ground contact at t_c = 100 m / (V sin 5°) = 5.737 s.
    H, dh, V, gam = 500.0, 100.0, 200.0, math.radians(-5.0)
    p = setup.params
    grid = p.terrain
    flat = dataclasses.replace(grid, elevation_m=jnp.full_like(grid.elevation_m, H))
    lat0, lon0 = setup.init.nav.lat_rad, setup.init.nav.lon_rad
    g0 = float(jnp.linalg.norm(earth.gravity_ned_mps2(lat0, H + dh)))
    tr = trim_level(V, H + dh, p.aircraft, gam, g_mps2=g0)
    e = tr.state.euler_rad
    C = rotations.euler_to_dcm(e[0], e[1], e[2])
    nav0 = NavState(lat0, lon0, jnp.asarray(H + dh, jnp.float64), C @ tr.state.f16.vel_b_mps, C)
    init = setup.init._replace(aircraft=tr.state.f16, nav=nav0, controls=tr.controls)
    params = p._replace(
        terrain=flat,
        open_loop=jnp.asarray(True),
        guidance=p.guidance._replace(gcas_enabled=jnp.asarray(False)),
    )
    res = sim.run(sim.SimSetup(setup.config, params, init), max_time_s=MAX_T_S, decimate=DECIMATE, key=jax.random.key(0))
    t_c = dh / (V * math.sin(-gam))
    h = res.health
    assert bool(h.crashed) and not bool(h.active)
    assert abs(float(h.crash_time_s) - t_c) < T_S
    # frozen: the step counter stopped at the crash step and the logged state no longer changes
    assert int(res.final.k) == math.ceil(t_c / T_S)
    after = np.asarray(res.log.time_s) > t_c + 0.1
    assert np.all(np.asarray(res.log.alt_m)[after] == float(res.final.true_nav.alt_m))
    assert float(res.final.true_nav.alt_m) < H < float(res.final.true_nav.alt_m) + 0.2
    assert not bool(np.any(np.asarray(res.log.gcas_active)))


VMAP_DRAWS = 256
VMAP_T_S = 10.0


def test_vmap_over_256_draws_is_one_jitted_call_and_draw_i_equals_a_single_run(setup):
    # random IMU errors (the tactical preset: non-zero stds and noise) and random initial INS errors
    spec = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), imu.PRESETS["tactical"])
    init = setup.init._replace(
        imu_spec=spec, ins_error_std=jnp.asarray([5.0, 5.0, 2.0, 0.1, 0.1, 0.05, 1e-4, 1e-4, 5e-4], jnp.float64)
    )
    setup = setup._replace(init=init)
    key = jax.random.key(7)
    n = int(round(VMAP_T_S / (DECIMATE * T_S)))

    @jax.jit
    def batch_fn(params, init, key, idx):
        return jax.vmap(lambda i: sim.simulate(setup.config, params, init, key, i, n_log=n, decimate=DECIMATE))(idx)

    idx = jnp.arange(VMAP_DRAWS, dtype=jnp.int32)
    lowered = batch_fn.lower(setup.params, setup.init, key, idx)
    assert lowered.as_text().count("func.func public @main") == 1  # one program for all 256 draws
    batch = lowered.compile()(setup.params, setup.init, key, idx)
    assert batch.log.alt_m.shape == (VMAP_DRAWS, n + 1)  # row 0: t = 0
    assert not np.any(np.asarray(batch.health.nonfinite)) and not np.any(np.asarray(batch.health.crashed))
    for i in (0, 1, 137, VMAP_DRAWS - 1):
        single = sim.run(setup, max_time_s=VMAP_T_S, decimate=DECIMATE, key=key, draw_index=i)
        for name in ("ins_pos_err_ned_m", "ins_vel_err_ned_mps", "ins_psi_rad", "alt_m", "lat_rad", "airspeed_mps"):
            a = np.asarray(getattr(batch.log, name)[i])
            b = np.asarray(getattr(single.log, name))
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * max(1.0, np.max(np.abs(b))), err_msg=f"{name} draw {i}")
    # the draws differ (random IMU and initial errors), the aircraft flies the same
    e = np.asarray(batch.log.ins_pos_err_ned_m[:, -1])
    assert np.min(np.linalg.norm(e[0] - e[1:], axis=-1)) > 0.0
    np.testing.assert_allclose(np.asarray(batch.log.alt_m[:, -1]), float(batch.log.alt_m[0, -1]), rtol=0, atol=1e-9)


def test_new_params_of_same_structure_do_not_recompile(setup, nominal):
    before = sim.simulate_jit._cache_size()
    p = setup.params
    params = p._replace(guidance=p.guidance._replace(course_gain_s_per_m=jnp.asarray(0.003, jnp.float64)))
    res = sim.run(setup._replace(params=params), max_time_s=MAX_T_S, decimate=DECIMATE, key=jax.random.key(3))
    assert sim.simulate_jit._cache_size() == before
    assert not bool(res.health.crashed)
    # and the new numbers were used (the first turn differs)
    assert float(np.max(np.abs(np.asarray(res.log.lat_rad) - np.asarray(nominal.log.lat_rad)))) > 0.0


def test_bad_static_inputs_raise_value_errors(setup):
    with pytest.raises(ValueError, match="decimate"):
        sim.run(setup, max_time_s=1.0, decimate=0)
    with pytest.raises(ValueError, match="max_time_s"):
        sim.run(setup, max_time_s=-1.0)
    with pytest.raises(ValueError, match="true_ins"):
        sim.SimConfig(true_ins=False)
    with pytest.raises(ValueError, match="fly_on_estimated_nav"):
        sim.SimConfig(external_ins=False, fly_on_estimated_nav=True)
    with pytest.raises(ValueError, match="baro_aiding"):
        sim.SimConfig(external_ins=False, baro_aiding=True)
    with pytest.raises(ValueError, match="baro_spec"):  # baro aiding without a barometer specification
        cfg = dataclasses.replace(setup.config, baro_aiding=True)
        sim.run(setup._replace(config=cfg, init=setup.init._replace(baro_spec=None)), max_time_s=0.1)
    with pytest.raises(ValueError, match=r"run: setup must be a jaxnav\.sim\.SimSetup, got str .*load the scenario first"):
        sim.run("simple_ins", max_time_s=1.0)
    with pytest.raises(ValueError, match=r"got Scenario .*jaxnav\.studies\.setup\.run_scenario"):
        sim.run(scenario.load_example("simple_ins"), max_time_s=1.0)
