"""Tests of the linear INS error model (jaxnav.nav.error_model)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from jaxnav.math import earth
from jaxnav.nav import error_model as em
from jaxnav.nav.strapdown import nav_from_euler


def _level_state(lat_deg, alt_m, vel_ned, yaw):
    nav = nav_from_euler(jnp.deg2rad(lat_deg), 0.3, alt_m, jnp.asarray(vel_ned, dtype=jnp.float64), yaw, 0.0, 0.0)
    g = earth.gravity_ned_mps2(nav.lat_rad, nav.alt_m)
    f_b = -nav.C_bl.T @ g
    w_ib = nav.C_bl.T @ earth.earth_rate_ned_radps(nav.lat_rad)
    return nav, f_b, w_ib


STATES = {
    "stationary_45deg": _level_state(45.0, 0.0, [0.0, 0.0, 0.0], 0.2),
    "east_200mps_equator": _level_state(0.0, 5000.0, [0.0, 200.0, 0.0], float(np.pi / 2)),
    "turning_accelerating": (
        nav_from_euler(jnp.deg2rad(58.0), 0.27, 3000.0, jnp.array([150.0, -80.0, 10.0]), 0.5, 0.09, 0.5),
        jnp.array([2.0, -1.0, -12.0]),
        jnp.array([0.05, -0.02, 0.1]),
    ),
}


@pytest.mark.parametrize("name", list(STATES))
def test_jacfwd_linearisation_equals_published_error_equations(name):
    nav, f_b, w_ib = STATES[name]
    F_pub, G_pub = em.error_dynamics_published(nav, f_b, w_ib)
    F_ad, G_ad = em.error_dynamics_jacfwd(nav, f_b, w_ib)
    F_pub, F_ad = np.asarray(F_pub), np.asarray(F_ad)
    # per entry: 1e-9 relative, plus round-off of the row's largest term
    # (entries that are exactly zero analytically come out ~1e-18 from
    # C_bl's orthonormality round-off)
    row_scale = np.max(np.abs(F_pub), axis=1, keepdims=True)
    np.testing.assert_array_less(np.abs(F_ad - F_pub), 1e-9 * np.abs(F_pub) + 1e-12 * row_scale + 1e-300)
    np.testing.assert_allclose(np.asarray(G_ad), np.asarray(G_pub), rtol=0, atol=1e-14)
    # G is C_bl and -C_bl in the velocity and attitude rows
    np.testing.assert_allclose(np.asarray(G_pub[3:6, 0:3]), np.asarray(nav.C_bl), atol=0)
    np.testing.assert_allclose(np.asarray(G_pub[6:9, 3:6]), -np.asarray(nav.C_bl), atol=0)


@pytest.mark.parametrize("name", list(STATES))
def test_textbook_simplification_differs_only_by_small_documented_terms(name):
    nav, f_b, w_ib = STATES[name]
    F_full = np.asarray(em.error_dynamics_published(nav, f_b, w_ib)[0])
    F_text = np.asarray(em.error_dynamics_published(nav, f_b, w_ib, textbook=True)[0])
    # vertical gravity gradient 2g/R against the WGS-84 free-air gradient: < 0.5 %
    assert abs(F_text[5, 2] / F_full[5, 2] - 1.0) < 5e-3
    assert 3.0e-6 < F_full[5, 2] < 3.2e-6  # ≈ 3.086e-6 s⁻², the free-air gradient
    diff = np.abs(F_text - F_full)
    # everything else: radius-derivative terms (< 0.5 % of the entry) or
    # latitude/horizontal gravity gradients (< 1e-8 s⁻²)
    ok = (diff <= 5e-3 * np.abs(F_full)) | (diff < 1e-8)
    assert ok.all(), np.argwhere(~ok)


def _schuler_pairs(F):
    ev = np.linalg.eigvals(np.asarray(F))
    im = np.sort(np.abs(ev.imag[(np.abs(ev.imag) > 5e-4) & (np.abs(ev.imag) < 5e-3)]))
    return im


def test_eigenvalues_give_schuler_period_and_foucault_splitting():
    lat = np.deg2rad(45.0)
    nav, f_b, w_ib = STATES["stationary_45deg"]
    F = em.error_dynamics_published(nav, f_b, w_ib)[0]
    freqs = np.unique(np.round(_schuler_pairs(F), 12))
    assert freqs.size == 2  # ω_s ± W_e sin l, each as a conjugate pair
    g = float(earth.normal_gravity_mps2(lat, 0.0))
    R = float(np.sqrt(earth.meridian_radius_m(lat) * earth.prime_vertical_radius_m(lat)))
    omega_s = np.sqrt(g / R)
    period_min = 2.0 * np.pi / freqs.mean() / 60.0
    assert abs(period_min / (2.0 * np.pi / omega_s / 60.0) - 1.0) < 5e-3
    assert abs(period_min - 84.4) < 0.005 * 84.4
    # Foucault: the two Schuler frequencies are split by ±W_e sin l
    split = 0.5 * (freqs[1] - freqs[0])
    assert abs(split / (earth.OMEGA_E_RADPS * np.sin(lat)) - 1.0) < 0.02
    # vertical channel: a real pair ±√(2g/R) (unstable)
    ev = np.linalg.eigvals(np.asarray(F))
    real = np.max(ev.real)
    assert abs(real / np.sqrt(2.0 * g / R) - 1.0) < 5e-3


# The thesis' INS has its vertical channel held by true altitude (thesis §6.2);
# the same here: keep the horizontal and attitude states only.
_HORIZONTAL = np.array([0, 1, 3, 4, 6, 7, 8])


def _horizontal(F, G):
    F, G = np.asarray(F), np.asarray(G)
    return F[np.ix_(_HORIZONTAL, _HORIZONTAL)], G[_HORIZONTAL]


def test_accel_bias_gives_thesis_schuler_position_error():
    # thesis (6.5)-(6.7), Fig. 6.5: along-track accel bias b = 1e-4 m/s² gives
    # s_e = b/ω_s² (1 − cos ω_s t), peaking at ≈ 130 m.
    nav, f_b, w_ib = _level_state(0.0, 0.0, [0.0, 0.0, 0.0], float(np.pi / 2))  # heading east
    F, G = _horizontal(*em.error_dynamics_published(nav, f_b, w_ib))
    b = 1e-4
    dt, n = 10.0, 500
    xs = np.asarray(em.propagate_error(F, G, jnp.zeros(7), jnp.array([b, 0, 0, 0, 0, 0.0]), dt, n))
    t = np.arange(n + 1) * dt
    R = float(earth.prime_vertical_radius_m(0.0))
    omega_s = np.sqrt(float(earth.normal_gravity_mps2(0.0, 0.0)) / R)
    s_analytic = b / omega_s**2 * (1.0 - np.cos(omega_s * t))
    v_analytic = b / omega_s * np.sin(omega_s * t)
    assert abs(xs[:, 1].max() - 130.0) < 5.0
    np.testing.assert_allclose(xs[:, 1], s_analytic, atol=0.02 * s_analytic.max())
    np.testing.assert_allclose(xs[:, 3], v_analytic, atol=0.02 * v_analytic.max())


def test_initial_pitch_error_gives_thesis_schuler_position_error():
    # thesis (6.9)-(6.11), Fig. 6.6: θ0 = 1e-4 rad, s_e = θ0 R0 (cos ω_s t − 1), down to ≈ −1280 m.
    nav, f_b, w_ib = _level_state(0.0, 0.0, [0.0, 0.0, 0.0], float(np.pi / 2))
    F, G = _horizontal(*em.error_dynamics_published(nav, f_b, w_ib))
    theta0 = 1e-4
    # heading east, body y points south: a pitch error δθ is ψ_N = +δθ
    dx0 = jnp.zeros(7).at[4].set(theta0)
    dt, n = 10.0, 500
    xs = np.asarray(em.propagate_error(F, G, dx0, jnp.zeros(6), dt, n))
    t = np.arange(n + 1) * dt
    R = float(earth.prime_vertical_radius_m(0.0))
    omega_s = np.sqrt(float(earth.normal_gravity_mps2(0.0, 0.0)) / R)
    s_analytic = theta0 * R * (np.cos(omega_s * t) - 1.0)
    assert abs(xs[:, 1].min() + 1280.0) < 20.0
    np.testing.assert_allclose(xs[:, 1], s_analytic, atol=0.02 * np.abs(s_analytic).max())


def _random_stable_system(seed, n=9, m=6):
    rng = np.random.default_rng(seed)
    F = rng.normal(size=(n, n)) * 0.3 - 0.5 * np.eye(n)
    G = rng.normal(size=(n, m))
    A = rng.normal(size=(m, m))
    Q = A @ A.T * 0.1
    return F, G, Q


def test_van_loan_qd_equals_numerical_integral():
    F, G, Q = _random_stable_system(1)
    dt = 0.7
    Phi, Qd = em.van_loan(F, G, Q, dt)

    def integrand(s):
        E = scipy.linalg.expm(F * s)
        return E @ G @ Q @ G.T @ E.T

    ref, _ = scipy.integrate.quad_vec(integrand, 0.0, dt, epsabs=1e-14, epsrel=1e-12)
    np.testing.assert_allclose(np.asarray(Qd), ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.asarray(Phi), scipy.linalg.expm(F * dt), rtol=1e-11, atol=1e-13)


def test_covariance_propagation_equals_scipy_expm_reference():
    nav, f_b, w_ib = STATES["turning_accelerating"]
    F, G = em.error_dynamics_published(nav, f_b, w_ib)
    Q = np.diag([1e-6] * 3 + [1e-10] * 3)
    P0 = np.diag([100.0, 100.0, 25.0, 0.01, 0.01, 0.01, 1e-8, 1e-8, 1e-6])
    dt, n = 1.0, 60
    Ps = np.asarray(em.propagate_covariance(F, G, Q, P0, dt, n))
    Fn, Gn = np.asarray(F), np.asarray(G)
    Phi = scipy.linalg.expm(Fn * dt)
    Qd, _ = scipy.integrate.quad_vec(
        lambda s: scipy.linalg.expm(Fn * s) @ Gn @ Q @ Gn.T @ scipy.linalg.expm(Fn * s).T, 0.0, dt, epsrel=1e-12
    )
    P = P0.copy()
    for k in range(n):
        P = Phi @ P @ Phi.T + Qd
    scale = np.sqrt(np.outer(np.diag(P), np.diag(P)))
    np.testing.assert_allclose(Ps[-1] / scale, P / scale, atol=1e-9)
    assert Ps.shape == (n + 1, 9, 9)
    np.testing.assert_array_equal(Ps[0], P0)


def test_covariance_propagation_equals_monte_carlo_of_linear_system():
    nav, f_b, w_ib = STATES["stationary_45deg"]
    F, G = em.error_dynamics_published(nav, f_b, w_ib)
    sig = np.array([10.0, 10.0, 1.0, 0.1, 0.1, 0.05, 1e-4, 1e-4, 1e-3])
    P0 = np.diag(sig**2)
    dt, n = 60.0, 40
    P_lin = np.asarray(em.propagate_covariance(F, G, np.zeros((6, 6)), P0, dt, n))[-1]
    M = 20000
    dx0 = jax.random.normal(jax.random.key(7), (M, 9), dtype=jnp.float64) * sig
    run = jax.jit(jax.vmap(lambda x: em.propagate_error(F, G, x, jnp.zeros(6), dt, n)[-1]))
    xs = np.asarray(run(dx0))
    P_mc = np.cov(xs, rowvar=False)
    # compare correlation-normalised entries; sampling std ≈ 1/√M ≈ 0.007
    d = np.sqrt(np.diag(P_lin))
    np.testing.assert_allclose(np.diag(P_mc) / np.diag(P_lin), 1.0, atol=6 * np.sqrt(2.0 / M))
    np.testing.assert_allclose(P_mc / np.outer(d, d), P_lin / np.outer(d, d), atol=6.0 / np.sqrt(M))


def test_propagate_error_equals_ode_solution_with_constant_input():
    F, G, _ = _random_stable_system(3)
    dx0 = np.linspace(-1.0, 1.0, 9)
    u = np.array([0.3, -0.2, 0.1, 0.5, 0.0, -0.4])
    dt, n = 0.25, 20
    xs = np.asarray(em.propagate_error(F, G, dx0, u, dt, n))
    sol = scipy.integrate.solve_ivp(
        lambda t, x: F @ x + G @ u, (0.0, n * dt), dx0, t_eval=np.arange(n + 1) * dt, rtol=1e-11, atol=1e-12
    )
    np.testing.assert_allclose(xs, sol.y.T, rtol=1e-8, atol=1e-9)


def test_bad_shapes_raise_value_error_naming_argument():
    nav, f_b, w_ib = STATES["stationary_45deg"]
    with pytest.raises(ValueError, match="f_b"):
        em.error_dynamics_published(nav, jnp.zeros(2), w_ib)
    with pytest.raises(ValueError, match="textbook"):
        em.error_dynamics_published(nav, f_b, w_ib, textbook="yes")
    with pytest.raises(ValueError, match="P0"):
        em.propagate_covariance(np.eye(9), np.zeros((9, 6)), np.eye(6), np.eye(8), 1.0, 3)
    with pytest.raises(ValueError, match="n must"):
        em.propagate_error(np.eye(9), np.zeros((9, 6)), np.zeros(9), np.zeros(6), 1.0, 2.5)
