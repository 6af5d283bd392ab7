"""Snapshot RAIM/FDE: the weighted least-squares fix and its Cholesky solve against NumPy, the thresholds against
SciPy's χ² quantiles, the test statistic's distribution and the false-alarm rate over 1000 fault-free draws against
the design value, a 20 m step fault detected and excluded over 1000 draws, the slope and non-centrality against a
finite-difference re-fix with a NumPy projection matrix, the protection level's missed-detection rate, and named
errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from jaxnav.math import earth
from jaxnav.nav import gps, pseudorange, raim

SIGMA_M = 2.0
N_DRAWS = 1000
N_EPOCHS = 60
K_FAULT = 10  # fault onset: the 11th epoch
CLOCK_M = 30.0


@pytest.fixture(scope="module")
def sky():
    """A receiver 1 km above (0.6, 0.3) rad for 60 s of the shipped almanac's sky, 10° mask: 9 satellites."""
    r = earth.geodetic_to_ecef(0.6, 0.3, 1000.0)
    ts = 405504.0 + 3600.0 + jnp.arange(float(N_EPOCHS))
    pr = jax.vmap(lambda t: pseudorange.simulate_pseudoranges(gps.default_almanac(), t, r, 0.0, jax.random.key(0),
                                                              noise_sigma_m=0.0, mask_rad=np.radians(10.0)))(ts)
    return r, pr


def _run_draws(sky, key, sat_index, step_m, p_fa=1e-3, p_md=1e-3):
    """N_DRAWS draws of white noise σ on the sky's geometric ranges (+ clock), a step on ``sat_index[d]`` from K_FAULT."""
    r, pr = sky

    def one(k, s):
        rho = pr.range_m + CLOCK_M + SIGMA_M * jax.random.normal(k, pr.range_m.shape, jnp.float64)
        rho = raim.inject_fault(rho, jnp.arange(float(N_EPOCHS)), s, float(K_FAULT), step_m=step_m)
        return jax.vmap(lambda sa, rr, m: raim.raim_fde(sa, rr, m, r + 50.0, SIGMA_M, p_fa=p_fa, p_md=p_md))(
            pr.sat_ecef_m, rho, pr.mask)

    return jax.jit(jax.vmap(one))(jax.random.split(key, N_DRAWS), sat_index)


def _faulty(sky):
    vis = np.flatnonzero(np.asarray(sky[1].mask[K_FAULT]))
    return np.random.default_rng(0).choice(vis, N_DRAWS)


@pytest.fixture(scope="module")
def fault_free(sky):
    return _run_draws(sky, jax.random.key(1), jnp.zeros(N_DRAWS, jnp.int32), 0.0)


def test_cholesky_solve_and_fix_equal_numpy(sky):
    rng = np.random.default_rng(3)
    for _ in range(5):
        M = rng.normal(size=(6, 4))
        A = M.T @ M + 0.1 * np.eye(4)
        B = rng.normal(size=(4, 3))
        np.testing.assert_allclose(raim._chol_solve4(jnp.asarray(A), jnp.asarray(B)), np.linalg.solve(A, B),
                                   rtol=1e-10, atol=1e-12)
    # the fix: Gauss–Newton with numpy's lstsq, weights per satellite, two satellites unused
    r, pr = sky
    sat, rng_true, mask = (np.asarray(a[5]) for a in (pr.sat_ecef_m, pr.range_m, pr.mask))
    sig = rng.uniform(1.0, 4.0, mask.shape)
    rho = rng_true + CLOCK_M + sig * rng.normal(size=mask.shape)
    use = mask.copy()
    use[np.flatnonzero(mask)[:2]] = False
    x = np.concatenate([np.asarray(r) + 300.0, [0.0]])
    w = np.sqrt(use / sig**2)
    for _ in range(8):
        d = sat - x[:3]
        R = np.linalg.norm(d, axis=1)
        G = np.column_stack([-d / R[:, None], np.ones_like(R)])
        x = x + np.linalg.lstsq(G * w[:, None], (rho - R - x[3]) * w, rcond=None)[0]
    R = np.linalg.norm(sat - x[:3], axis=1)
    sse_np = np.sum(w**2 * (rho - R - x[3]) ** 2)
    x_j, sse_j, _, _ = raim.wls_fix(sat, rho, use, jnp.concatenate([r + 300.0, jnp.zeros(1)]), sig)
    np.testing.assert_allclose(x_j, x, rtol=0, atol=1e-6)
    np.testing.assert_allclose(sse_j, sse_np, rtol=1e-8)


def test_thresholds_equal_scipy_chi2_quantiles():
    for p_fa in (1e-2, 1e-3, 1e-5):
        t = raim.raim_thresholds(12, p_fa)
        assert np.isinf(t[0])
        np.testing.assert_allclose(t[1:], scipy.stats.chi2.isf(p_fa, np.arange(1, 13)), rtol=1e-10)


def test_statistic_is_chi2_and_false_alarm_rate_is_the_design_value(sky, fault_free):
    """60 000 fault-free epochs (1000 draws × 60 s, 9 satellites): SSE ~ χ²₅, false alarms at P_FA = 1e-3."""
    res = fault_free
    assert np.all(np.asarray(res.available)) and np.all(np.asarray(sky[1].mask).sum(-1) == 9)
    sse = np.asarray(res.test_statistic)
    # one epoch across the independent draws: Kolmogorov–Smirnov against χ²₅ (and the pooled mean)
    assert scipy.stats.kstest(sse[:, 30], scipy.stats.chi2(5).cdf).pvalue > 1e-3
    assert abs(sse.mean() / 5.0 - 1.0) < 0.02
    n = sse.size
    fa = float(np.mean(np.asarray(res.detected)))
    sd = np.sqrt(1e-3 * (1 - 1e-3) / n)
    assert abs(fa - 1e-3) < 4.0 * sd, (fa, sd)
    np.testing.assert_allclose(np.asarray(res.threshold), scipy.stats.chi2.isf(1e-3, 5), rtol=1e-10)
    # the fix is the least-squares one: its horizontal error is within a few HPL-free σ, and HPL covers it
    r, _ = sky
    g = earth.ecef_to_geodetic(r)
    e_ned = (np.asarray(res.pos_ecef_m) - np.asarray(r)) @ np.asarray(earth.C_en(g.lat_rad, g.lon_rad)).T
    e_h = np.hypot(e_ned[..., 0], e_ned[..., 1])
    assert np.all(e_h < np.asarray(res.hpl_m))
    np.testing.assert_allclose(np.asarray(res.clock_m).mean(), CLOCK_M, atol=0.1)


def test_20m_step_detected_and_excluded_within_two_epochs(sky, fault_free):
    """A 20 m step (10 σ) on one satellite, drawn per draw among the 9, from epoch 10 on: over 1000 draws the test
    detects it and excludes that satellite at the onset epoch or the next in ≥ 99 % of the draws (measured: 98.3 %
    at the first epoch, 100 % within two); wrong exclusions are rare, and the fix after exclusion is unbiased."""
    sat = _faulty(sky)
    res = _run_draws(sky, jax.random.key(2), jnp.asarray(sat), 20.0)
    exc = np.asarray(res.excluded)
    right = exc[:, K_FAULT:] == sat[:, None]
    assert np.mean(right[:, :2].any(axis=1)) >= 0.99
    assert np.mean(right[:, 0]) >= 0.95
    assert np.mean(np.asarray(res.detected)[:, K_FAULT:]) >= 0.97
    wrong = (exc[:, K_FAULT:] >= 0) & ~right
    assert np.mean(wrong) < 0.02
    det = np.asarray(res.detected)
    assert np.all((exc >= 0) <= det)  # an exclusion only follows a detection
    assert np.mean(exc[:, :K_FAULT] >= 0) < 3e-3  # before the onset: false alarms only
    r, _ = sky
    e = np.asarray(res.pos_ecef_m)[:, K_FAULT:][right] - np.asarray(r)
    assert np.all(np.abs(e.mean(axis=0)) < 0.2)  # the faulty satellite out: no bias left (σ_mean ≈ 0.02 m)
    assert np.all(np.asarray(res.n_used)[:, K_FAULT:][right] == 8)


_wls = jax.jit(lambda *a: raim.wls_fix(*a, n_iter=8))
_fde = jax.jit(raim.raim_fde)


def test_slope_and_noncentrality_equal_a_finite_difference_refix(sky):
    """Noise-free ranges, a bias β on satellite i: the fix moves by β w_i N⁻¹ g_i and SSE = β² w_i S_ii, with S from
    a NumPy projection matrix; HPL = max_i slope_i (√T + k_MD) from the same NumPy quantities."""
    r, pr = sky
    sat, rng_true, mask = (np.asarray(a[20]) for a in (pr.sat_ecef_m, pr.range_m, pr.mask))
    sig = np.where(mask, np.linspace(1.5, 3.0, mask.size), 1.0)
    x0 = jnp.concatenate([r + 20.0, jnp.zeros(1)])
    idx = np.flatnonzero(mask)
    d = sat[idx] - np.asarray(r)
    G = np.column_stack([-d / np.linalg.norm(d, axis=1)[:, None], np.ones(idx.size)])
    Wh = np.diag(1.0 / sig[idx])
    P = (Wh @ G) @ np.linalg.pinv(Wh @ G)
    S = np.eye(idx.size) - P
    g = earth.ecef_to_geodetic(r)
    C = np.asarray(earth.C_en(g.lat_rad, g.lon_rad))
    A = np.linalg.pinv(Wh @ G) @ Wh  # δx = A δρ
    slopes = []
    for j, i in enumerate(idx):
        beta = 5.0
        rho = rng_true.copy()
        rho[i] += beta
        x, sse, _, _ = _wls(sat, rho, mask, x0, sig)
        dx_ned = C @ (np.asarray(x[:3]) - np.asarray(r))
        np.testing.assert_allclose(dx_ned, C @ A[:3, j] * beta, rtol=0, atol=2e-6)
        np.testing.assert_allclose(float(sse), beta**2 * S[j, j] / sig[i] ** 2, rtol=1e-5)
        slopes.append(np.hypot(*(C @ A[:3, j])[:2]) * sig[i] / np.sqrt(S[j, j]))
    T = scipy.stats.chi2.isf(1e-3, idx.size - 4)
    want = max(slopes) * (np.sqrt(T) + scipy.stats.norm.isf(1e-3))
    out = raim.raim_fde(sat, rng_true, mask, x0, sig)
    np.testing.assert_allclose(float(out.hpl_m), want, rtol=1e-6)
    assert int(out.excluded) == -1 and not bool(out.detected)


def test_protection_level_bias_is_detected_with_one_minus_p_md(sky):
    """The bias that defines the HPL (on the satellite of the largest slope, √λ = √T + k_MD) is detected in at least
    1 − P_MD of 4000 draws (P_MD = 5 %: the approximation is conservative for ν = 5), and its horizontal error
    equals the HPL."""
    r, pr = sky
    k = 30
    sat, rng_true, mask = (np.asarray(a[k]) for a in (pr.sat_ecef_m, pr.range_m, pr.mask))
    p_md = 0.05
    idx = np.flatnonzero(mask)
    d = sat[idx] - np.asarray(r)
    G = np.column_stack([-d / np.linalg.norm(d, axis=1)[:, None], np.ones(idx.size)])
    S = np.eye(idx.size) - G @ np.linalg.pinv(G)
    A = np.linalg.pinv(G)
    g = earth.ecef_to_geodetic(r)
    C = np.asarray(earth.C_en(g.lat_rad, g.lon_rad))
    slope = np.array([np.hypot(*(C @ A[:3, j])[:2]) / np.sqrt(S[j, j]) for j in range(idx.size)]) * SIGMA_M
    j = int(np.argmax(slope))
    T = scipy.stats.chi2.isf(1e-3, idx.size - 4)
    root_lam = np.sqrt(T) + scipy.stats.norm.isf(p_md)
    beta = root_lam * SIGMA_M / np.sqrt(S[j, j])
    rho0 = rng_true.copy()
    rho0[idx[j]] += beta
    x0 = jnp.concatenate([r, jnp.zeros(1)])
    f = jax.jit(jax.vmap(lambda key: raim.raim_fde(
        sat, rho0 + SIGMA_M * jax.random.normal(key, rho0.shape, jnp.float64), mask, x0, SIGMA_M, p_md=p_md)))
    out = f(jax.random.split(jax.random.key(5), 4000))
    rate = float(np.mean(np.asarray(out.detected)))
    assert rate >= 1.0 - p_md - 3.0 * np.sqrt(p_md * (1 - p_md) / 4000), rate
    assert rate < 0.999  # and not trivially: the bias sits near the edge of detection
    hpl = float(raim.raim_fde(sat, rng_true, mask, x0, SIGMA_M, p_md=p_md).hpl_m)
    np.testing.assert_allclose(hpl, beta * np.hypot(*(C @ A[:3, j])[:2]), rtol=1e-6)


def test_too_few_satellites_for_a_test_or_an_exclusion(sky):
    r, pr = sky
    sat, rng_true, mask = (np.asarray(a[0]) for a in (pr.sat_ecef_m, pr.range_m, pr.mask))
    idx = np.flatnonzero(mask)
    x0 = jnp.concatenate([r, jnp.zeros(1)])
    for n_keep, avail in ((4, False), (5, True)):
        m = np.zeros_like(mask)
        m[idx[:n_keep]] = True
        rho = rng_true.copy()
        rho[idx[0]] += 500.0
        out = _fde(sat, rho, m, x0, SIGMA_M)
        assert bool(out.available) == avail and bool(out.detected) == avail
        assert int(out.excluded) == -1  # 5 satellites: detected, nothing to exclude with a check
        assert np.isinf(float(out.hpl_m)) == (not avail)


def test_inject_fault_step_and_ramp():
    rho = jnp.zeros((2, 5, 3))
    rate = jnp.ones((2, 5, 3))
    t = jnp.arange(5.0)
    f, fr = raim.inject_fault(rho, t, jnp.array([0, 2]), 2.0, step_m=10.0, ramp_mps=1.5, rate_mps=rate)
    want = np.zeros((2, 5, 3))
    want[0, 2:, 0] = 10.0 + 1.5 * (t[2:] - 2.0)
    want[1, 2:, 2] = 10.0 + 1.5 * (t[2:] - 2.0)
    np.testing.assert_array_equal(f, want)
    np.testing.assert_array_equal(fr, 1.0 + (want != 0) * 1.5)


def test_bad_inputs_are_named(sky):
    r, pr = sky
    sat, rho, mask = pr.sat_ecef_m[0], pr.range_m[0], pr.mask[0]
    with pytest.raises(ValueError, match="p_fa"):
        raim.raim_fde(sat, rho, mask, r, SIGMA_M, p_fa=0.7)
    with pytest.raises(ValueError, match="p_md"):
        raim.raim_fde(sat, rho, mask, r, SIGMA_M, p_md=0.0)
    with pytest.raises(ValueError, match="sigma_m"):
        raim.raim_fde(sat, rho, mask, r, -1.0)
    with pytest.raises(ValueError, match="rho_m"):
        raim.raim_fde(sat, rho[:3], mask, r, SIGMA_M)
    with pytest.raises(ValueError, match="sat_index"):
        raim.inject_fault(jnp.zeros((4, 3)), jnp.arange(4.0), 3, 0.0, step_m=1.0)
    with pytest.raises(ValueError, match="n_sat"):
        raim.raim_thresholds(0, 1e-3)
