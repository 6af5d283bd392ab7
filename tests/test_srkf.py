"""Tests of jaxnav.estimation.srkf against independent covariance-form filters.

References written here from the published equations (Grewal & Andrews,
*Kalman Filtering*, §5.2 and the Joseph form of §6.2; Bierman 1977 ch. II):

    x⁻ = F x,            P⁻ = F P Fᵀ + G Q Gᵀ
    C  = H P⁻ Hᵀ + R,    K = P⁻ Hᵀ C⁻¹,     ν = z − H x⁻
    x⁺ = x⁻ + K ν,       P⁺ = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ    (Joseph)
    NIS = νᵀ C⁻¹ ν,      ln L = −½ (NIS + ln det C + m ln 2π)
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav.estimation import (
    SRKFState,
    from_covariance,
    measurement_update,
    run_filter,
    time_update,
    to_covariance,
)

N_STEPS = 50


# --- random linear-Gaussian systems ------------------------------------------------


def _spd(rng, k, floor):
    A = rng.standard_normal((k, k))
    return A @ A.T / k + floor * np.eye(k)


def _system(seed, n, m, N=N_STEPS):
    """Random stable system, SPD Q, R, P0, a simulated measurement record."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    F = A * (0.95 / np.max(np.abs(np.linalg.eigvals(A))))  # spectral radius 0.95
    Q = _spd(rng, n, 0.05)
    R = _spd(rng, m, 0.1)
    P0 = _spd(rng, n, 0.5)
    H = rng.standard_normal((m, n))
    x0 = rng.standard_normal(n)
    has = rng.random(N) < 0.7
    has[[3, 4, 5, 6]] = False  # a gap of four steps in every record
    has[0] = True
    x_true = x0 + np.linalg.cholesky(P0) @ rng.standard_normal(n)
    zs = np.zeros((N, m))
    for k in range(N):
        x_true = F @ x_true + np.linalg.cholesky(Q) @ rng.standard_normal(n)
        zs[k] = H @ x_true + np.linalg.cholesky(R) @ rng.standard_normal(m)
    return dict(x0=x0, P0=P0, F=F, Q=Q, H=H, R=R, zs=zs, has=has)


def _joseph_numpy(x0, P0, F, GQG, H, R, zs, has):
    """Covariance-form Kalman filter, Joseph update, NumPy float64.

    F, GQG, H, R are per-step stacks (leading axis N)."""
    x, P = x0.copy(), P0.copy()
    out = dict(x=[], P=[], x_pred=[], P_pred=[], nis=[], ll=[], nu=[])
    n = x.size
    for k in range(zs.shape[0]):
        x = F[k] @ x
        P = F[k] @ P @ F[k].T + GQG[k]
        out["x_pred"].append(x.copy())
        out["P_pred"].append(P.copy())
        nis = ll = 0.0
        nu = np.zeros(zs.shape[1])
        if has[k]:
            Hk, Rk = H[k], R[k]
            C = Hk @ P @ Hk.T + Rk
            K = np.linalg.solve(C, Hk @ P).T
            nu = zs[k] - Hk @ x
            x = x + K @ nu
            IKH = np.eye(n) - K @ Hk
            P = IKH @ P @ IKH.T + K @ Rk @ K.T
            nis = float(nu @ np.linalg.solve(C, nu))
            ll = -0.5 * (nis + np.linalg.slogdet(C)[1] + Hk.shape[0] * math.log(2 * math.pi))
        out["x"].append(x.copy())
        out["P"].append(P.copy())
        out["nis"].append(nis)
        out["ll"].append(ll)
        out["nu"].append(nu)
    return {k: np.array(v) for k, v in out.items()}


def _stack(a, N):
    a = np.asarray(a)
    return a if a.ndim == 3 else np.broadcast_to(a, (N,) + a.shape)


def _rel(a, b):
    return np.max(np.abs(np.asarray(a) - b)) / max(np.max(np.abs(b)), 1e-300)


def _srkf_inputs(s):
    state0 = SRKFState(jnp.asarray(s["x0"]), jnp.asarray(np.linalg.cholesky(s["P0"])))
    return state0, jnp.asarray(np.linalg.cholesky(s["Q"])), jnp.asarray(np.linalg.cholesky(s["R"]))


_run = jax.jit(run_filter, static_argnames=("max_interval",))
_time_update = jax.jit(time_update)
_measurement_update = jax.jit(measurement_update)


# --- agreement with the Joseph-form filter ----------------------------------------

# 1e-9 relative: both filters are backward stable on these well-conditioned
# systems (cond(P) < 1e4), so over 50 steps they differ by a few hundred ulps
# (observed ~1e-14); 1e-9 leaves room without hiding a wrong equation, which
# shows up at O(1).
TOL = 1e-9


@pytest.mark.parametrize("seed,n,m", [(0, 4, 2), (1, 5, 3), (2, 6, 2), (3, 6, 3)])
def test_matches_joseph_form(seed, n, m):
    s = _system(seed, n, m)
    state0, Qs, Rs = _srkf_inputs(s)
    res = _run(state0, jnp.asarray(s["F"]), Qs, jnp.asarray(s["H"]), Rs, jnp.asarray(s["zs"]), jnp.asarray(s["has"]))
    N = N_STEPS
    ref = _joseph_numpy(s["x0"], s["P0"], _stack(s["F"], N), _stack(s["Q"], N), _stack(s["H"], N),
                        _stack(s["R"], N), s["zs"], s["has"])  # fmt: skip
    P = np.einsum("kij,klj->kil", res.S, res.S)
    P_pred = np.einsum("kij,klj->kil", res.S_pred, res.S_pred)
    for k in range(N):
        assert _rel(res.x[k], ref["x"][k]) < TOL
        assert _rel(P[k], ref["P"][k]) < TOL
        assert _rel(res.x_pred[k], ref["x_pred"][k]) < TOL
        assert _rel(P_pred[k], ref["P_pred"][k]) < TOL
    meas = s["has"]
    np.testing.assert_allclose(res.innovation.nis[meas], ref["nis"][meas], rtol=TOL)
    np.testing.assert_allclose(res.innovation.log_likelihood[meas], ref["ll"][meas], rtol=TOL)
    np.testing.assert_allclose(res.innovation.nu, ref["nu"], rtol=TOL, atol=TOL * np.max(np.abs(ref["nu"])))
    np.testing.assert_allclose(float(res.log_likelihood), np.sum(ref["ll"]), rtol=TOL)
    # Missing steps are time-only updates: filtered == predicted, no likelihood term.
    np.testing.assert_array_equal(res.x[~meas], res.x_pred[~meas])
    np.testing.assert_array_equal(res.S[~meas], res.S_pred[~meas])
    np.testing.assert_array_equal(res.innovation.nis[~meas], 0.0)
    # The factors are lower triangular with a non-negative diagonal (exactly).
    for S in (res.S, res.S_pred):
        assert np.all(np.triu(np.asarray(S), 1) == 0.0)
        assert np.all(np.diagonal(np.asarray(S), axis1=1, axis2=2) >= 0.0)
    assert not np.any(np.asarray(res.stale))  # max_interval None


@pytest.mark.parametrize("seed,n,m", [(4, 4, 2), (5, 6, 3)])
def test_matches_filterpy_kalman_filter(seed, n, m):
    """filterpy's KalmanFilter (an independent, widely used covariance-form implementation; Labbe,
    *Kalman and Bayesian Filters in Python*) on the same record: x, P, NIS-equivalent innovations and
    the log-likelihood agree to 1e-9 relative."""
    filterpy_kalman = pytest.importorskip("filterpy.kalman")
    s = _system(seed, n, m)
    state0, Qs, Rs = _srkf_inputs(s)
    res = _run(state0, jnp.asarray(s["F"]), Qs, jnp.asarray(s["H"]), Rs, jnp.asarray(s["zs"]), jnp.asarray(s["has"]))
    kf = filterpy_kalman.KalmanFilter(dim_x=n, dim_z=m)
    kf.x = s["x0"].copy()
    kf.P = s["P0"].copy()
    kf.F, kf.Q, kf.H, kf.R = s["F"], s["Q"], s["H"], s["R"]
    P = np.einsum("kij,klj->kil", res.S, res.S)
    ll = 0.0
    for k in range(N_STEPS):
        kf.predict()
        if s["has"][k]:
            kf.update(s["zs"][k])
            ll += kf.log_likelihood
            np.testing.assert_allclose(res.innovation.nu[k], kf.y, rtol=TOL, atol=TOL * np.max(np.abs(kf.y)))
        assert _rel(res.x[k], kf.x) < TOL
        assert _rel(P[k], kf.P) < TOL
    np.testing.assert_allclose(float(res.log_likelihood), ll, rtol=TOL)


def test_single_steps_match_joseph_with_G_and_per_step_matrices():
    """Per-step F, G, Q, H, R (leading axis N) against the NumPy filter; and
    time_update / measurement_update called one by one give the same run."""
    n, m, q, N = 5, 2, 3, 20
    rng = np.random.default_rng(7)
    s = _system(11, n, m, N)
    F = np.stack([s["F"] * (1.0 + 0.02 * math.sin(0.3 * k)) for k in range(N)])
    G = rng.standard_normal((N, n, q))
    Qs = np.stack([np.linalg.cholesky(_spd(rng, q, 0.1)) for _ in range(N)])
    H = s["H"][None] + 0.1 * rng.standard_normal((N, m, n))
    Rs = np.stack([np.linalg.cholesky(_spd(rng, m, 0.1)) for _ in range(N)])
    GQG = np.einsum("kij,kjl,kml,kpm->kip", G, Qs, Qs, G)  # G Qs Qsᵀ Gᵀ
    R = np.einsum("kij,klj->kil", Rs, Rs)
    ref = _joseph_numpy(s["x0"], s["P0"], F, GQG, H, R, s["zs"], s["has"])
    state0, _, _ = _srkf_inputs(s)
    res = _run(state0, F, Qs, H, Rs, s["zs"], s["has"], G=G)
    P = np.einsum("kij,klj->kil", res.S, res.S)
    for k in range(N):
        assert _rel(res.x[k], ref["x"][k]) < TOL
        assert _rel(P[k], ref["P"][k]) < TOL
    # Step by step with the public single-step functions (same equations).
    st = state0
    for k in range(N):
        st = _time_update(st, F[k], Qs[k], G=G[k])
        if s["has"][k]:
            st, inn = _measurement_update(st, s["zs"][k], H[k], Rs[k])
            assert abs(float(inn.nis) - ref["nis"][k]) < TOL * ref["nis"][k]
            # gain K = P⁻ Hᵀ C⁻¹ from the reference covariance
            C = H[k] @ ref["P_pred"][k] @ H[k].T + R[k]
            K_ref = np.linalg.solve(C, H[k] @ ref["P_pred"][k]).T
            assert _rel(inn.gain, K_ref) < TOL
            # whitened innovation: C_sqrt ν_w = ν and C_sqrt C_sqrtᵀ = C
            assert _rel(inn.C_sqrt @ inn.C_sqrt.T, C) < TOL
            assert _rel(inn.C_sqrt @ inn.nu_white, ref["nu"][k]) < TOL
        assert _rel(st.x, ref["x"][k]) < TOL
        assert _rel(to_covariance(st), ref["P"][k]) < TOL


# --- ill-conditioned problem --------------------------------------------------------


def _conventional_update_scalar_ops(P, h, r, dt):
    """P⁺ = P − K hᵀ P, K = P h / (hᵀ P h + r), one IEEE operation at a time in
    dtype ``dt`` (no BLAS, no fused multiply-add), so the rounding, and with it
    the result, is the same on every machine."""
    n = len(h)
    Ph = []
    for i in range(n):
        acc = dt(0)
        for j in range(n):
            acc = dt(acc + dt(P[i][j] * h[j]))
        Ph.append(acc)
    c = dt(0)
    for i in range(n):
        c = dt(c + dt(h[i] * Ph[i]))
    c = dt(c + r)
    K = [dt(Ph[i] / c) for i in range(n)]
    return [[dt(P[i][j] - dt(K[i] * Ph[j])) for j in range(n)] for i in range(n)]


def test_ill_conditioned_conventional_fails_srkf_stays_pd():
    """Dyer–McReynolds-type example (Grewal & Andrews §6.2, ill-conditioned
    measurement sensitivities): P0 = σ² I₃, σ = 1e3, two scalar measurements
    h₁ = [1, 1, 1], h₂ = [1, 1, 1 + δ], δ = 1e-5, R = δ² (so R/(hᵀ P h) ~ 3e-17,
    far below the float32 and float64 resolution), processed one after the other.

    The conventional update P − K hᵀ P in float32 gives a matrix that is not
    positive definite (float64 Cholesky of it fails; its smallest eigenvalue is
    about −2e-8·σ², 1e8 times the float64 eigenvalue error). The SRKF, also in
    float32, keeps a triangular factor with a positive diagonal, within a few per
    cent of the exact posterior (mpmath, 60 digits); in float64 it
    resolves even the 1.7e-11 eigenvalue of the posterior.
    """
    f32 = np.float32
    sigma = 1e3
    delta = float(f32(1e-5))  # inputs exactly representable in float32 and float64
    h2_last = float(f32(1.0 + delta))
    hs = [[1.0, 1.0, 1.0], [1.0, 1.0, h2_last]]

    # conventional (non-Joseph) update, float32
    P = [[f32(sigma * sigma) if i == j else f32(0) for j in range(3)] for i in range(3)]
    for h in hs:
        P = _conventional_update_scalar_ops(P, [f32(v) for v in h], f32(delta * delta), f32)
    P_conv = np.array(P, dtype=np.float64)
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(P_conv)
    assert np.min(np.linalg.eigvalsh(0.5 * (P_conv + P_conv.T))) < -1e-10 * sigma**2

    def srkf(dtype):
        st = SRKFState(jnp.zeros(3, dtype=dtype), jnp.asarray(sigma * np.eye(3), dtype=dtype))
        for h in hs:
            H = jnp.asarray([h], dtype=dtype)
            st, _ = _measurement_update(st, jnp.zeros(1, dtype=dtype), H, jnp.asarray([[delta]], dtype=dtype))
        assert st.S.dtype == dtype
        return np.asarray(st.S, dtype=np.float64)

    # Both SRKF factors are triangular with a positive diagonal, so the P = S Sᵀ
    # they represent is positive definite (det P = Π S_ii² > 0). (Forming S Sᵀ
    # in floating point and factoring it again would not show this: its
    # smallest eigenvalue, 1.7e-11, is below the rounding of the product.)
    S32 = srkf(jnp.float32)
    S64 = srkf(jnp.float64)
    for S in (S32, S64):
        assert np.all(np.diagonal(S) > 0.0) and np.all(np.triu(S, 1) == 0.0)

    import mpmath  # the high-precision reference (test extra)
    # exact posterior for the same inputs (R = δ² exactly), 60 digits
    mpmath.mp.dps = 60
    Pm = mpmath.eye(3) * mpmath.mpf(sigma) ** 2
    for h in hs:
        Hm = mpmath.matrix([[mpmath.mpf(v) for v in h]])
        c = (Hm * Pm * Hm.T)[0, 0] + mpmath.mpf(delta) ** 2
        Pm = Pm - (Pm * Hm.T) * (Hm * Pm) / c
    eig_ref = sorted(float(e) for e in mpmath.eigsy(Pm)[0])
    assert eig_ref[0] > 0.0 and eig_ref[0] < 1e-10  # ≈ 1.7e-11, 3.0, 1e6
    L_ref = mpmath.cholesky(Pm)
    L_ref = np.array([[float(L_ref[i, j]) for j in range(3)] for i in range(3)])
    P_ref = L_ref @ L_ref.T

    # float32 SRKF: the second measurement lies below float32 resolution (its
    # predicted variance h P hᵀ ≈ 7e-5 comes out of products of entries ~1e6,
    # rounded at ~0.1), so what float32 makes of it is rounding and differs
    # between CPUs (entries within 2.7e-6·‖P‖ of the exact P on one x86-64
    # machine, 1.6e-2·‖P‖ on another); what the square-root form guarantees is
    # the positive-definite factor checked above and an answer of the right size.
    assert np.max(np.abs(S32 @ S32.T - P_ref)) < 5e-2 * sigma**2

    # float64 SRKF: whitened with the exact factor it is the identity,
    # L⁻¹ S Sᵀ L⁻ᵀ = I, which tests every eigen-direction relative to its own
    # size, the 1.7e-11 one included. QR errors ~eps·‖S‖ ≈ 2e-13 against the
    # smallest singular value ≈ 4e-6 of S: ~1e-7 (observed 1.5e-8); tolerance 1e-5.
    W = np.linalg.solve(L_ref, S64)
    assert np.max(np.abs(W @ W.T - np.eye(3))) < 1e-5
    # the conventional float32 covariance is nowhere near that (observed 1e9)
    Wc = np.linalg.solve(L_ref, np.linalg.solve(L_ref, P_conv).T)
    assert np.max(np.abs(Wc - np.eye(3))) > 1.0


# --- gradients ----------------------------------------------------------------------


def _joseph_jax(x0, P0, F, Q, H, R, zs, has):
    """Covariance-form (Joseph) filter in JAX; total log-likelihood."""
    n, m = x0.shape[0], zs.shape[1]

    def step(carry, inp):
        x, P = carry
        z, hk = inp
        x = F @ x
        P = F @ P @ F.T + Q
        C = H @ P @ H.T + R
        K = jnp.linalg.solve(C, H @ P).T
        nu = z - H @ x
        IKH = jnp.eye(n) - K @ H
        x_u = x + K @ nu
        P_u = IKH @ P @ IKH.T + K @ R @ K.T
        ll = -0.5 * (nu @ jnp.linalg.solve(C, nu) + jnp.linalg.slogdet(C)[1] + m * math.log(2 * math.pi))
        return (jnp.where(hk, x_u, x), jnp.where(hk, P_u, P)), jnp.where(hk, ll, 0.0)

    _, lls = jax.lax.scan(step, (x0, P0), (zs, has))
    return jnp.sum(lls)


def test_loglik_gradient_fd_and_covariance_form():
    s = _system(5, 4, 2, 30)
    s["zs"] = s["zs"][:30]
    s["has"] = s["has"][:30]
    state0, Qs0, Rs0 = _srkf_inputs(s)
    F, H, zs, has = (jnp.asarray(s[k]) for k in ("F", "H", "zs", "has"))

    def ll_srkf(theta):  # theta = (ln r, ln q): R = r R0, Q = q Q0
        Rs = jnp.exp(0.5 * theta[0]) * Rs0
        Qs = jnp.exp(0.5 * theta[1]) * Qs0
        return run_filter(state0, F, Qs, H, Rs, zs, has).log_likelihood

    def ll_cov(theta):
        R = jnp.exp(theta[0]) * jnp.asarray(s["R"])
        Q = jnp.exp(theta[1]) * jnp.asarray(s["Q"])
        return _joseph_jax(jnp.asarray(s["x0"]), jnp.asarray(s["P0"]), F, Q, H, R, zs, has)

    theta = jnp.array([0.3, -0.2])
    f = jax.jit(ll_srkf)
    g = np.asarray(jax.jit(jax.grad(ll_srkf))(theta))
    g_cov = np.asarray(jax.jit(jax.grad(ll_cov))(theta))
    # same function value as the covariance form (1e-9, see TOL)
    assert abs(float(f(theta)) - float(jax.jit(ll_cov)(theta))) < TOL * abs(float(f(theta)))
    # central differences, step 1e-4: truncation ~h²·f'''/6 ~ 1e-8 · |f'''|,
    # rounding ~eps·|f|/h ~ 1e-10; both far below 1e-6 of |g| ~ 1–10.
    h = 1e-4
    for i in range(2):
        e = jnp.zeros(2).at[i].set(h)
        fd = (float(f(theta + e)) - float(f(theta - e))) / (2 * h)
        assert abs(g[i] - fd) < 1e-6 * abs(fd), (i, g[i], fd)
    # reverse mode through QR vs reverse mode through the covariance form:
    # same derivative of the same function, rounding-level differences only.
    np.testing.assert_allclose(g, g_cov, rtol=1e-8)
    assert np.all(np.abs(g) > 1e-3)  # non-trivial gradient


# --- vmap, jit, missing-measurement placeholders, maximum interval ---------------


def test_vmap_equals_loop():
    systems = [_system(100 + i, 4, 2, 25) for i in range(8)]
    inputs = []
    for s in systems:
        st, Qs, Rs = _srkf_inputs(s)
        inputs.append((st, jnp.asarray(s["F"]), Qs, jnp.asarray(s["H"]), Rs, jnp.asarray(s["zs"]), jnp.asarray(s["has"])))
    batched = jax.tree.map(lambda *a: jnp.stack(a), *inputs)
    res_v = jax.jit(jax.vmap(lambda *a: run_filter(*a, max_interval=3)))(*batched)
    for i, args in enumerate(inputs):
        res_i = _run(*args, max_interval=3)
        # 1e-12: the same arithmetic, batched LAPACK calls may order sums differently
        for a, b in zip(jax.tree.leaves(res_v), jax.tree.leaves(res_i)):
            a = np.asarray(a)[i]
            b = np.asarray(b)
            if b.dtype == bool:
                np.testing.assert_array_equal(a, b)
            else:
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * max(np.max(np.abs(b)), 1.0))


def test_stale_flag_and_nan_placeholders():
    s = _system(21, 4, 2, 30)
    has = np.ones(30, bool)
    has[5:12] = False  # 7 missing steps
    has[20:22] = False  # 2 missing steps
    zs = s["zs"].copy()
    zs[~has] = np.nan  # placeholders at missing steps must not leak
    state0, Qs, Rs = _srkf_inputs(s)
    args = (state0, jnp.asarray(s["F"]), Qs, jnp.asarray(s["H"]), Rs)
    res = _run(*args, jnp.asarray(zs), jnp.asarray(has), max_interval=3)
    # independent gap count
    gap, stale_ref = 0, []
    for k in range(30):
        gap = 0 if has[k] else gap + 1
        stale_ref.append(gap >= 3)
    np.testing.assert_array_equal(np.asarray(res.stale), stale_ref)
    assert np.sum(stale_ref) == 5  # steps 7…11
    assert all(np.all(np.isfinite(np.asarray(leaf))) for leaf in jax.tree.leaves(res))
    ref = _joseph_numpy(s["x0"], s["P0"], _stack(s["F"], 30), _stack(s["Q"], 30), _stack(s["H"], 30),
                        _stack(s["R"], 30), zs, has)  # fmt: skip
    assert _rel(res.final.x, ref["x"][-1]) < TOL

    # gradients stay finite with NaN placeholders (the unused branch sees H x⁻)
    def ll(log_r):
        return run_filter(args[0], args[1], args[2], args[3], jnp.exp(0.5 * log_r) * Rs, jnp.asarray(zs), has).log_likelihood

    assert np.isfinite(float(jax.jit(jax.grad(ll))(jnp.asarray(0.0))))


# --- conversions and argument checks --------------------------------------------


def test_covariance_round_trip():
    rng = np.random.default_rng(3)
    P = _spd(rng, 5, 0.2)
    x = rng.standard_normal(5)
    st = from_covariance(jnp.asarray(x), jnp.asarray(P))
    np.testing.assert_allclose(np.asarray(st.S), np.linalg.cholesky(P), rtol=1e-12, atol=1e-14)  # LAPACK rounding
    np.testing.assert_allclose(np.asarray(to_covariance(st)), P, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(np.asarray(st.x), x)


def _bad_cases():
    x, S = jnp.zeros(3), jnp.eye(3)
    st = SRKFState(x, S)
    F, Qs, H, Rs = jnp.eye(3), jnp.eye(3), jnp.ones((2, 3)), jnp.eye(2)
    zs, has = jnp.zeros((10, 2)), jnp.ones(10, bool)
    return [
        ("state.S", lambda: time_update(SRKFState(x, jnp.eye(2)), F, Qs)),
        ("state.x", lambda: time_update(SRKFState(jnp.zeros((3, 1)), S), F, Qs)),
        ("F", lambda: time_update(st, jnp.eye(4), Qs)),
        ("Q_sqrt", lambda: time_update(st, F, jnp.eye(2))),
        ("G", lambda: time_update(st, F, jnp.eye(2), G=jnp.ones((4, 2)))),
        ("Q_sqrt", lambda: time_update(st, F, jnp.eye(3), G=jnp.ones((3, 2)))),
        ("H", lambda: measurement_update(st, jnp.zeros(2), jnp.ones((2, 4)), Rs)),
        ("R_sqrt", lambda: measurement_update(st, jnp.zeros(2), H, jnp.eye(3))),
        ("z", lambda: measurement_update(st, jnp.zeros((2, 1)), H, Rs)),
        ("F", lambda: run_filter(st, jnp.zeros((9, 3, 3)), Qs, H, Rs, zs, has)),
        ("H", lambda: run_filter(st, F, Qs, jnp.ones((10, 3, 3)), Rs, zs, has)),
        ("R_sqrt", lambda: run_filter(st, F, Qs, H, jnp.eye(3), zs, has)),
        ("has_meas", lambda: run_filter(st, F, Qs, H, Rs, zs, jnp.ones(9, bool))),
        ("zs", lambda: run_filter(st, F, Qs, H, Rs, jnp.zeros(10), has)),
        ("max_interval", lambda: run_filter(st, F, Qs, H, Rs, zs, has, max_interval=0)),
        ("P", lambda: from_covariance(x, jnp.eye(2))),
        ("state.x", lambda: to_covariance(SRKFState(jnp.zeros(3, dtype=jnp.int64), S))),
    ]


@pytest.mark.parametrize("i", range(len(_bad_cases())))
def test_bad_shapes_raise_value_error_naming_argument(i):
    name, call = _bad_cases()[i]
    with pytest.raises(ValueError, match=r"\b" + name.replace(".", r"\.") + r"\b"):
        call()
