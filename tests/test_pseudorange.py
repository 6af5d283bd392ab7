"""Pseudorange simulation and least-squares fix (jaxnav.nav.pseudorange).

References are independent of the code under test: the true receiver state,
a NumPy geometry matrix built in the test from the published linearisation
(Misra & Enge 2nd ed. §6.1), NumPy's pseudo-inverse, finite differences,
jaxnav.nav.gps.dop, and the classic first-order Sagnac term.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav.math import earth
from jaxnav.nav import gps
from jaxnav.nav import pseudorange as pr

ALM = gps.default_almanac()
T_S = 405504.0 + 1800.0
LAT, LON, ALT = math.radians(58.4), math.radians(15.6), 300.0
RX = np.asarray(earth.geodetic_to_ecef(jnp.float64(LAT), jnp.float64(LON), jnp.float64(ALT)))
CLOCK_M = 1.0e-4 * pr.C_MPS  # 100 µs receiver clock offset, ~30 km
MASK = math.radians(5.0)


def _start_100km_off():
    d = np.array([60e3, -50e3, 58.3e3])
    d *= 100e3 / np.linalg.norm(d)
    return jnp.asarray(np.concatenate([RX + d, [0.0]]))


def _geometry_np(sat, rx, mask):
    """Rows (−u_iᵀ, 1) of the used satellites (Misra & Enge eq. 6.7), written with NumPy."""
    d = sat - rx
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    g = np.hstack([-u, np.ones((len(sat), 1))])
    return g[mask]


@pytest.fixture(scope="module")
def epoch():
    meas = pr.simulate_pseudoranges(ALM, T_S, jnp.asarray(RX), jnp.float64(CLOCK_M), jax.random.key(0),
                                    noise_sigma_m=0.0, mask_rad=MASK)  # fmt: skip
    return meas


fix_jit = jax.jit(pr.ls_fix, static_argnames=("n_iter",))


def test_noise_free_fix_recovers_truth_from_100km_off(epoch):
    assert int(jnp.sum(epoch.mask)) >= 6
    f = fix_jit(epoch.sat_ecef_m, epoch.rho_m, epoch.mask, _start_100km_off())
    # tolerances from the task's accuracy requirement; float64 round-off on 2e7 m ranges is ~4e-9 m
    assert np.linalg.norm(np.asarray(f.pos_ecef_m) - RX) < 1e-4
    assert abs(float(f.clock_bias_m) - CLOCK_M) < 1e-6
    # post-fit residuals of exact data vanish (round-off, 1e-6 m)
    assert np.max(np.abs(np.asarray(f.residuals_m))) < 1e-6
    assert int(f.n_used) == int(jnp.sum(epoch.mask))


def test_light_time_and_sagnac_against_first_order_formula(epoch):
    """Transit time is self-consistent and the rotation adds ω_e (x_s y_r − y_s x_r)/c (Kaplan & Hegarty §2.2.4)."""
    tau = np.asarray(epoch.transit_s)
    np.testing.assert_allclose(tau * pr.C_MPS, np.asarray(epoch.range_m), rtol=0, atol=1e-6)  # fixed point to 1 µm
    # same transmission-time positions without the rotation
    sat_tx = np.stack([np.asarray(gps.satellite_positions_ecef_m(ALM, T_S - t))[i] for i, t in enumerate(tau)])
    r_no = np.linalg.norm(sat_tx - RX, axis=1)
    sagnac = gps.OMEGA_E_DOT_RADPS * (sat_tx[:, 0] * RX[1] - sat_tx[:, 1] * RX[0]) / pr.C_MPS
    # second-order term ~ (ω_e τ)² |r_sat| ≈ (5e-6)² · 2.6e7 m ≈ 1e-3 m: tolerance 5e-3 m
    np.testing.assert_allclose(np.asarray(epoch.range_m) - r_no, sagnac, rtol=0, atol=5e-3)
    assert np.max(np.abs(sagnac)) > 1.0  # the effect is tens of metres, so the check has teeth


def test_dop_from_fix_equals_gps_dop():
    sat = gps.satellite_positions_ecef_m(ALM, T_S)
    vis = gps.visible(jnp.asarray(RX), LAT, LON, sat, MASK)
    rho = pr.pseudoranges(sat, jnp.asarray(RX), jnp.float64(CLOCK_M))
    # the simulator without light time and rotation uses this same geometry (NumPy ranges, 1e-6 m round-off)
    m = pr.simulate_pseudoranges(ALM, T_S, jnp.asarray(RX), jnp.float64(CLOCK_M), jax.random.key(1),
                                 noise_sigma_m=0.0, mask_rad=MASK, light_time=False, sagnac=False)  # fmt: skip
    ref_rho = np.linalg.norm(np.asarray(sat) - RX, axis=1) + CLOCK_M
    np.testing.assert_allclose(np.asarray(m.rho_m), ref_rho, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(m.mask), np.asarray(vis))
    f = fix_jit(sat, rho, vis, _start_100km_off())
    ref = gps.dop(jnp.asarray(RX), LAT, LON, sat, MASK)
    for name in ("gdop", "pdop", "hdop", "vdop", "tdop"):
        # the fix lies within 1e-4 m of the truth: DOP differs by ~1e-11 relative; 1e-9 covers round-off
        np.testing.assert_allclose(float(getattr(f.dop, name)), float(getattr(ref, name)), rtol=1e-9, err_msg=name)
    assert int(f.dop.n_visible) == int(ref.n_visible)


def test_monte_carlo_covariance_matches_sigma2_inverse_normal(epoch):
    """Cov(fix) = σ² (GᵀG)⁻¹ (Misra & Enge eq. 6.12) within the Wishart sampling spread."""
    n, sigma = 2000, 3.0
    keys = jax.random.split(jax.random.key(7), n)
    sim = jax.vmap(lambda k: pr.simulate_pseudoranges(ALM, T_S, jnp.asarray(RX), jnp.float64(CLOCK_M), k,
                                                      noise_sigma_m=sigma, mask_rad=MASK))  # fmt: skip
    fixes = jax.jit(jax.vmap(lambda m: pr.ls_fix(m.sat_ecef_m, m.rho_m, m.mask, _start_100km_off())))(sim(keys))
    err = np.hstack([np.asarray(fixes.pos_ecef_m) - RX, np.asarray(fixes.clock_bias_m)[:, None] - CLOCK_M])
    g = _geometry_np(np.asarray(epoch.sat_ecef_m), RX, np.asarray(epoch.mask))
    cov = sigma**2 * np.linalg.inv(g.T @ g)
    s = np.cov(err, rowvar=False)
    # Wishart: Var(S_ij) = (Σ_ij² + Σ_ii Σ_jj)/(n − 1); allow 5 standard deviations per element
    # (10 distinct elements: chance of a false failure < 1e-5)
    spread = np.sqrt((cov**2 + np.outer(np.diag(cov), np.diag(cov))) / (n - 1))
    assert np.all(np.abs(s - cov) < 5.0 * spread), (s, cov)
    # mean: unbiased to 5 standard errors √(Σ_ii / n) (nonlinearity bias ~σ²/|r| ≈ 1e-6 m)
    assert np.all(np.abs(err.mean(axis=0)) < 5.0 * np.sqrt(np.diag(cov) / n))
    # the returned (GᵀG)⁻¹ of each fix is the same matrix (geometry at the fix, σ = 3 m moves it ~1e-7)
    np.testing.assert_allclose(np.asarray(fixes.cov_ecef[0]) * sigma**2, cov, rtol=1e-5)
    # DOP relation: PDOP² σ² = trace of the position covariance
    np.testing.assert_allclose(float(fixes.dop.pdop[0]) ** 2 * sigma**2, np.trace(cov[:3, :3]), rtol=1e-5)


def test_gradient_of_fix_is_the_pseudo_inverse(epoch):
    mask = np.asarray(epoch.mask)

    def fix_vec(rho):
        f = pr.ls_fix(epoch.sat_ecef_m, rho, epoch.mask, _start_100km_off())
        return jnp.concatenate([f.pos_ecef_m, f.clock_bias_m[None]])

    jac = np.asarray(jax.jit(jax.jacfwd(fix_vec))(epoch.rho_m))
    g = _geometry_np(np.asarray(epoch.sat_ecef_m), RX, mask)
    pinv = np.linalg.pinv(g)  # (4, n_used)
    # exact at the converged fix; the Jacobian entries are O(1), round-off ~1e-9
    np.testing.assert_allclose(jac[:, mask], pinv, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(jac[:, ~mask], 0.0)
    # central finite differences with h = 1 m (the map is linear in ρ to ~h²/|r| ≈ 5e-8 of the step)
    h = 1.0
    f_jit = jax.jit(fix_vec)
    idx = np.flatnonzero(mask)[:3]
    for i in idx:
        e = np.zeros(mask.size)
        e[i] = h
        fd = (np.asarray(f_jit(epoch.rho_m + e)) - np.asarray(f_jit(epoch.rho_m - e))) / (2 * h)
        # differences of 2e7-m values: round-off ~4e-9 m / 2 m ≈ 2e-9; 1e-6 leaves room for the h² term
        np.testing.assert_allclose(fd, jac[:, i], rtol=0, atol=1e-6)


def test_weighted_fix_and_too_few_satellites(epoch):
    mask = np.asarray(epoch.mask)
    w = jnp.where(epoch.mask, 2.0, 1.0)
    f = pr.ls_fix(epoch.sat_ecef_m, epoch.rho_m, epoch.mask, _start_100km_off(), weights=w)
    assert np.linalg.norm(np.asarray(f.pos_ecef_m) - RX) < 1e-4  # exact data: any weights give the truth
    few = jnp.asarray(np.flatnonzero(mask)[:3])
    m3 = jnp.zeros(mask.size, bool).at[few].set(True)
    x0 = _start_100km_off()
    f3 = pr.ls_fix(epoch.sat_ecef_m, epoch.rho_m, m3, x0)
    np.testing.assert_array_equal(np.asarray(f3.pos_ecef_m), np.asarray(x0[:3]))
    assert np.isinf(float(f3.dop.pdop)) and int(f3.n_used) == 3


def test_range_error_step_stationary_statistics():
    n, sigma, tau, dt = 4000, 10.0, 100.0, 30.0
    k0, k1 = jax.random.split(jax.random.key(3))
    e0 = sigma * jax.random.normal(k0, (n,), dtype=jnp.float64)
    e1 = np.asarray(pr.range_error_step(e0, k1, dt, tau, sigma))
    e0 = np.asarray(e0)
    # variance σ² (std error σ²√(2/n) ≈ 2.2 %), correlation exp(−Δt/τ) (std error (1 − φ²)/√n ≈ 1.3e-2); 5σ tolerances
    assert abs(np.var(e1) / sigma**2 - 1.0) < 5 * math.sqrt(2.0 / n)
    phi = math.exp(-dt / tau)
    assert abs(np.corrcoef(e0, e1)[0, 1] - phi) < 5 * (1 - phi**2) / math.sqrt(n)


def test_bad_inputs_raise_value_error(epoch):
    with pytest.raises(ValueError, match="rho_m"):
        pr.ls_fix(epoch.sat_ecef_m, epoch.rho_m[:3], epoch.mask, _start_100km_off())
    with pytest.raises(ValueError, match="x0"):
        pr.ls_fix(epoch.sat_ecef_m, epoch.rho_m, epoch.mask, jnp.zeros(2))
    with pytest.raises(ValueError, match="n_iter"):
        pr.ls_fix(epoch.sat_ecef_m, epoch.rho_m, epoch.mask, _start_100km_off(), n_iter=0)
    with pytest.raises(ValueError, match="noise_sigma_m"):
        pr.simulate_pseudoranges(ALM, T_S, jnp.asarray(RX), jnp.float64(0.0), jax.random.key(0), noise_sigma_m=-1.0)
    with pytest.raises(ValueError, match="almanac"):
        pr.simulate_pseudoranges(None, T_S, jnp.asarray(RX), jnp.float64(0.0), jax.random.key(0))
    with pytest.raises(ValueError, match="tau_s"):
        pr.range_error_step(jnp.zeros(3), jax.random.key(0), 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="sat_ecef_m"):
        pr.pseudoranges(jnp.zeros((4, 2)), jnp.asarray(RX), jnp.float64(0.0))
