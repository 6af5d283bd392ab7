"""Tests of the strapdown mechanisation, the ideal IMU outputs and run_ins."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav.math import earth, rotations
from jaxnav.nav import sensors
from jaxnav.nav import strapdown as sd

f64 = jnp.float64


def _nav(lat_deg, alt, vel, yaw, pitch, roll, lon=0.3):
    return sd.nav_from_euler(f64(np.deg2rad(lat_deg)), f64(lon), f64(alt), jnp.asarray(vel, f64), f64(yaw), f64(pitch), f64(roll))


@pytest.mark.parametrize("lat_deg", [0.0, 45.0, 80.0])
def test_stationary_with_ideal_sensors_has_zero_derivative(lat_deg):
    # hand-derived: at rest, f_b = -C_lb g and omega_ib = C_lb W_e (cos l, 0, -sin l)
    nav = _nav(lat_deg, 500.0, [0.0, 0.0, 0.0], 0.4, 0.1, -0.2)
    lat = np.deg2rad(lat_deg)
    w_ie = earth.OMEGA_E_RADPS * np.array([np.cos(lat), 0.0, -np.sin(lat)])
    C = np.asarray(nav.C_bl)
    g = np.asarray(earth.gravity_ned_mps2(nav.lat_rad, nav.alt_m))
    d = sd.strapdown_derivative(nav, jnp.asarray(-C.T @ g), jnp.asarray(C.T @ w_ie))
    for x in (d.lat_rad, d.lon_rad, d.alt_m):
        assert abs(float(x)) < 1e-20
    np.testing.assert_allclose(d.vel_ned_mps, 0.0, atol=1e-14)
    np.testing.assert_allclose(d.C_bl, 0.0, atol=1e-19)


def test_east_along_equator_hand_derived():
    # v = V east, level, heading east: transport rate V/r about north, Coriolis+centripetal (2W+V/r)V down
    V, h = 200.0, 1000.0
    nav = _nav(0.0, h, [0.0, V, 0.0], np.pi / 2, 0.0, 0.0, lon=0.0)
    r = earth.A_M + h  # prime-vertical radius at the equator is a
    W = earth.OMEGA_E_RADPS
    g_down = float(earth.normal_gravity_mps2(0.0, h))
    f_l = np.array([0.0, 0.0, -g_down + (2.0 * W + V / r) * V])
    w_il = np.array([W + V / r, 0.0, 0.0])
    C = np.asarray(nav.C_bl)
    d = sd.strapdown_derivative(nav, jnp.asarray(C.T @ f_l), jnp.asarray(C.T @ w_il))
    np.testing.assert_allclose(d.vel_ned_mps, 0.0, atol=1e-13)
    np.testing.assert_allclose(d.C_bl, 0.0, atol=1e-19)
    np.testing.assert_allclose(float(d.lon_rad), V / r, rtol=1e-14)
    assert abs(float(d.lat_rad)) < 1e-20 and abs(float(d.alt_m)) == 0.0


def _random_case(rng):
    nav = _nav(rng.uniform(-70, 70), rng.uniform(0, 10000), rng.normal(0, 150, 3), *rng.uniform(-1.2, 1.2, 3))
    return nav, jnp.asarray(rng.normal(0, 5, 3)), jnp.asarray(rng.normal(0, 0.3, 3))


def test_ideal_imu_outputs_invert_the_mechanisation():
    rng = np.random.default_rng(1)
    for _ in range(10):
        nav, acc, w_lb = _random_case(rng)
        d = sd.strapdown_derivative(nav, *sensors.ideal_imu_outputs(nav, acc, w_lb))
        np.testing.assert_allclose(d.vel_ned_mps, acc, atol=1e-12)
        np.testing.assert_allclose(d.C_bl, nav.C_bl @ rotations.skew(w_lb), atol=1e-15)


def test_body_motion_and_ned_forms_agree():
    # independent reference: v_L(t) = C_bl(t) v_b(t) differentiated numerically along exp(t [w x])
    rng = np.random.default_rng(2)
    for _ in range(5):
        nav, _, w_lb = _random_case(rng)
        v_b, vd_b = jnp.asarray(rng.normal(0, 100, 3)), jnp.asarray(rng.normal(0, 3, 3))
        eps = 1e-4

        def v_l(t):
            return nav.C_bl @ rotations.rotation_vector_to_dcm(w_lb * t) @ (v_b + vd_b * t)

        a_num = (v_l(eps) - v_l(-eps)) / (2 * eps)
        nav_v = nav._replace(vel_ned_mps=nav.C_bl @ v_b)
        f1, w1 = sensors.ideal_imu_from_body_motion(nav, v_b, vd_b, w_lb)
        f2, w2 = sensors.ideal_imu_outputs(nav_v, a_num, w_lb)
        np.testing.assert_allclose(f1, f2, atol=1e-6)
        np.testing.assert_allclose(w1, w2, atol=1e-16)


def _stationary_imu(nav):
    return sensors.ideal_imu_outputs(nav, jnp.zeros(3), jnp.zeros(3))


_run_1h = jax.jit(jax.vmap(lambda n0, f, w: sd.run_ins(n0, jnp.tile(f, (360000, 1)), jnp.tile(w, (360000, 1)), 0.01, decimate=3600)))


def test_stationary_ideal_imu_stays_put_for_one_hour_at_several_latitudes():
    navs0 = [_nav(lat, 100.0, [0.0, 0.0, 0.0], 0.7, 0.02, -0.03) for lat in (0.0, 45.0, 80.0)]
    batch = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *navs0)
    f, w = jax.vmap(_stationary_imu)(batch)
    out = _run_1h(batch, f, w)
    assert out.alt_m.shape == (3, 101)
    for i in range(3):
        e = jax.vmap(sd.nav_errors, in_axes=(0, None))(jax.tree_util.tree_map(lambda a: a[i], out), navs0[i])
        assert float(jnp.max(jnp.abs(e.pos_ned_m))) < 1e-3
        assert float(jnp.max(jnp.abs(e.psi_rad))) < 1e-9


def _vertical_run(baro):
    nav_true = _nav(0.0, 0.0, [0.0, 0.0, 0.0], 0.0, 0.0, 0.0, lon=0.0)
    f, w = _stationary_imu(nav_true)
    nav0 = nav_true._replace(alt_m=f64(1.0))
    n, dt = 2000, 1.0
    fs, ws = jnp.tile(f, (n, 1)), jnp.tile(w, (n, 1))
    if baro:
        gains = sd.baro_gains(60.0)
        navs, _ = sd.run_ins_baro(nav0, sd.BaroLoopState(f64(0.0)), fs, ws, jnp.zeros(n), gains, dt)
    else:
        navs = sd.run_ins(nav0, fs, ws, dt)
    return np.asarray(navs.alt_m)


def test_vertical_channel_diverges_at_the_free_air_gradient_rate():
    h = _vertical_run(False)
    t = np.arange(h.size) * 1.0
    # growth rate of cosh(lambda t): lambda^2 = free-air gradient (0.3086 mGal/m = 3.086e-6 1/s^2,
    # the standard normal-gravity gradient) minus the Coriolis coupling (2 W_e)^2 at the equator
    # (h up, v_E east; e = 2 W_e): h'' = lam0^2 h + e v_E', v_E' = -e h'  =>  h = A cosh(lam t) + c
    e2 = (2 * earth.OMEGA_E_RADPS) ** 2
    lam = np.sqrt(3.086e-6 - e2)
    c = -e2 * 1.0 / lam**2
    expected = (1.0 - c) * np.cosh(lam * t) + c
    np.testing.assert_allclose(h, expected, rtol=5e-3)
    assert h[-1] > 15.0  # grew more than tenfold
    del t


def test_baro_loop_damps_the_vertical_channel_as_the_placed_poles_predict():
    h = _vertical_run(True)
    t = np.arange(h.size) * 1.0
    tau = 60.0
    expected = (1 - 2 * t / tau + t**2 / (2 * tau**2)) * np.exp(-t / tau)  # triple pole at -1/tau
    np.testing.assert_allclose(h, expected, atol=0.01)
    assert abs(h[-1]) < 1e-3


def test_vmap_equals_loop_and_jit_equals_nojit():
    rng = np.random.default_rng(3)
    cases = [_random_case(rng) for _ in range(3)]
    n = 50

    def run(nav, acc, w):
        f, wi = sensors.ideal_imu_outputs(nav, acc, w)
        return sd.run_ins(nav, jnp.tile(f, (n, 1)), jnp.tile(wi, (n, 1)), 0.01, decimate=10)

    singles = [run(*c) for c in cases]
    batch = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *cases)
    batched = jax.jit(jax.vmap(run))(*batch)
    for i, s in enumerate(singles):
        for a, b in zip(s, batched):
            np.testing.assert_allclose(b[i], a, rtol=1e-13, atol=1e-15)


def test_gradient_through_run_ins_matches_finite_differences():
    nav_true = _nav(30.0, 1000.0, [100.0, 50.0, 0.0], 0.46, 0.0, 0.0)
    a = jnp.zeros(3)
    f, w = sensors.ideal_imu_outputs(nav_true, a, jnp.zeros(3))
    n = 600
    fs, ws = jnp.tile(f, (n, 1)), jnp.tile(w, (n, 1))

    def final_north_err(tilt):
        nav0 = nav_true._replace(C_bl=rotations.rotation_vector_to_dcm(jnp.stack([tilt, 0.0 * tilt, 0.0 * tilt])) @ nav_true.C_bl)
        out = sd.run_ins(nav0, fs, ws, 0.1, decimate=n, checkpoint=True)
        return sd.nav_errors(jax.tree_util.tree_map(lambda x: x[-1], out), nav_true).vel_ned_mps[1]

    g = jax.jit(jax.grad(final_north_err))(f64(1e-4))
    fd_fun = jax.jit(final_north_err)
    eps = 1e-6
    fd = (fd_fun(f64(1e-4 + eps)) - fd_fun(f64(1e-4 - eps))) / (2 * eps)
    assert abs(float(g)) > 1.0  # a tilt about north gives an east velocity error of order g t
    np.testing.assert_allclose(g, fd, rtol=1e-6)


def test_nav_errors_sign_convention_and_metres():
    nav = _nav(45.0, 100.0, [1.0, 2.0, 3.0], 0.0, 0.0, 0.0)
    eps = 1e-6
    est = nav._replace(
        lat_rad=nav.lat_rad + 10.0 / float(earth.meridian_radius_m(nav.lat_rad) + 100.0),
        alt_m=nav.alt_m + 5.0,
        C_bl=rotations.euler_to_dcm(f64(eps), f64(0.0), f64(0.0)),
    )
    e = sd.nav_errors(est, nav)
    np.testing.assert_allclose(e.pos_ned_m, [10.0, 0.0, -5.0], atol=1e-9)
    # C_est = (I - [psi x]) C_true with a yaw error +eps about down: psi = (0, 0, -eps)
    np.testing.assert_allclose(e.psi_rad, [0.0, 0.0, -eps], atol=1e-15)


def test_bad_shapes_raise_value_error_naming_the_argument():
    nav = _nav(0.0, 0.0, [0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="specific_force_b_mps2"):
        sd.strapdown_derivative(nav, jnp.zeros(2), jnp.zeros(3))
    with pytest.raises(ValueError, match="decimate"):
        sd.run_ins(nav, jnp.zeros((10, 3)), jnp.zeros((10, 3)), 0.01, decimate=3)
    with pytest.raises(ValueError, match="omega_ib_b_seq"):
        sd.run_ins(nav, jnp.zeros((10, 3)), jnp.zeros((9, 3)), 0.01)
