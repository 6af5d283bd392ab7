"""Tests of the Adams–Bashforth–Moulton integrators (jaxnav.math.integrate.abm).

References used: exact solutions of :mod:`jaxnav.math.integrate.problems`
(exponentials, sin/cos, Jacobi elliptic functions from SciPy), SciPy's
``solve_ivp`` (DOP853), the classic Adams coefficient tables of Hairer,
Nørsett & Wanner, *Solving ODEs I*, §III.1, exact polynomial integrals from
NumPy, and finite differences.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from jaxnav.math.integrate import problems
from jaxnav.math.integrate._base import solve
from jaxnav.math.integrate.abm import ABM4, ABMVar, _adams_tables
from jaxnav.math.integrate.rk4 import RK4

PROBLEMS = {
    "linear_decay": problems.linear_decay(),
    "harmonic_oscillator": problems.harmonic_oscillator(),
    "euler_rigid_body": problems.euler_rigid_body(),
    "arenstorf_orbit": problems.arenstorf_orbit(),
}

# Output grids shared by several tests, so compiled solves are reused.
EULER_TS = np.linspace(0.0, 12.0, 25)
ARENSTORF_TS = np.linspace(0.0, problems.ARENSTORF_PERIOD, 21)


@functools.lru_cache(maxsize=None)
def _jit_solve(name, **config):
    """A jitted ``solve(ABMVar(**config), fun, ts, y0, args)`` for a named problem."""
    solver = ABMVar(**config)
    fun = PROBLEMS[name].fun
    return jax.jit(lambda ts, y0, args: solve(solver, fun, ts, y0, args))


def _run(name, ts, **config):
    prob = PROBLEMS[name]
    sol = _jit_solve(name, **config)(jnp.asarray(ts), prob.y0, prob.args)
    return np.asarray(sol.ys), sol.state


def _np_euler_rigid_body(t, y):
    """Euler's free rigid body, HNW §II.10 (NumPy, for SciPy references)."""
    return [y[1] * y[2], -y[0] * y[2], -0.51 * y[0] * y[1]]


def _np_arenstorf(t, y):
    """Restricted three-body problem, HNW §II.0 eq. (0.1) (NumPy, for SciPy references)."""
    mu = 0.012277471
    mup = 1.0 - mu
    x, yy, vx, vy = y
    d1 = ((x + mu) ** 2 + yy**2) ** 1.5
    d2 = ((x - mup) ** 2 + yy**2) ** 1.5
    return [vx, vy, x + 2.0 * vy - mup * (x + mu) / d1 - mu * (x - mup) / d2,
            yy - 2.0 * vx - mup * yy / d1 - mu * yy / d2]


NUMPY_FIELDS = {"euler_rigid_body": _np_euler_rigid_body, "arenstorf_orbit": _np_arenstorf}


@functools.lru_cache(maxsize=None)
def _dop853(name, ts_key, rtol):
    """SciPy DOP853 solution of a named problem at the times ``ts_key``."""
    prob = PROBLEMS[name]
    ts = np.asarray(ts_key)
    sol = solve_ivp(NUMPY_FIELDS[name], (ts[0], ts[-1]), np.asarray(prob.y0), method="DOP853",
                    rtol=rtol, atol=rtol, t_eval=ts)
    assert sol.success
    return sol.y.T


# ----------------------------------------------------------------------------
# ABM4
# ----------------------------------------------------------------------------


def _abm4_runner(prob, n_out, reset_args=None):
    """Jitted ABM4 run with ``m`` (traced) steps per output interval.

    Returns the state after each of ``n_out`` equal output intervals. With
    ``reset_args`` (n_out,) the field's ``args`` switch to ``reset_args[j]``
    at the start of interval j, with a ``reset`` there when ``do_reset``.
    """
    solver = ABM4()
    t0 = prob.t0
    dt_out = (prob.t1 - prob.t0) / n_out

    @jax.jit
    def run(m, do_reset=False):
        h = dt_out / m.astype(jnp.float64)
        args0 = prob.args if reset_args is None else reset_args[0]
        st = solver.init(prob.fun, t0, prob.y0, args0)

        def outer(c, j):
            y, st = c
            args = prob.args if reset_args is None else reset_args[j]
            if reset_args is not None:
                t_j = t0 + (j * m).astype(jnp.float64) * h
                st = jax.lax.cond(do_reset, lambda s: solver.reset(prob.fun, t_j, y, args, s),
                                  lambda s: s, st)

            def inner(i, c):
                y, st = c
                n = (j * m + i).astype(jnp.float64)
                return solver.step(prob.fun, t0 + n * h, t0 + (n + 1.0) * h, y, args, st)

            c = jax.lax.fori_loop(0, m, inner, (y, st))
            return c, c[0]

        (_, st), ys = jax.lax.scan(outer, (prob.y0, st), jnp.arange(n_out))
        return ys, st

    return run


@pytest.mark.parametrize("name, n_out", [("harmonic_oscillator", 10), ("euler_rigid_body", 12)])
def test_abm4_global_error_converges_at_order_four(name, n_out):
    prob = PROBLEMS[name]
    run = _abm4_runner(prob, n_out)
    exact = np.stack([prob.exact(prob.t0 + (j + 1) * (prob.t1 - prob.t0) / n_out) for j in range(n_out)])
    ms = [40, 80, 160]
    errs = []
    for m in ms:
        ys, st = run(jnp.asarray(m))
        errs.append(np.max(np.abs(np.asarray(ys) - exact)))
        # 3 RK4 start-up steps (3 new stages + the history entry each), then PECE.
        assert int(st.nfev) == 1 + 3 * 4 + 2 * (n_out * m - 3)
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - 4.0) < 0.3), (errs, orders)


def test_abm4_is_exact_for_cubic_derivative_but_not_quartic():
    # AB4 and AM4 integrate cubic f(t) exactly (HNW §III.1: order 4), and so does
    # the RK4 start-up (Simpson's rule); a quartic term is not integrated exactly.
    def fun(t, y, c):
        return jnp.stack([1.0 + t - 3.0 * t**2 + 4.0 * t**3 + c * t**4])

    ts = jnp.linspace(0.0, 2.0, 21)
    f = jax.jit(lambda c: solve(ABM4(), fun, ts, jnp.array([0.5]), c).ys[:, 0])
    tt = np.asarray(ts)
    exact = 0.5 + tt + tt**2 / 2 - tt**3 + tt**4
    np.testing.assert_allclose(np.asarray(f(0.0)), exact, rtol=0, atol=1e-13)
    exact4 = exact + tt**5 / 5
    assert np.max(np.abs(np.asarray(f(1.0)) - exact4)) > 1e-7


def test_abm4_first_three_steps_are_rk4_then_pece():
    prob = PROBLEMS["euler_rigid_body"]
    ts = jnp.linspace(0.0, 1.0, 11)
    abm = jax.jit(lambda y0: solve(ABM4(), prob.fun, ts, y0, prob.args))(prob.y0)
    rk = jax.jit(lambda y0: solve(RK4(), prob.fun, ts, y0, prob.args))(prob.y0)
    np.testing.assert_allclose(np.asarray(abm.ys[:4]), np.asarray(rk.ys[:4]), rtol=1e-14, atol=1e-15)
    # From step 4 on, the predictor-corrector takes over (a different method).
    assert np.max(np.abs(np.asarray(abm.ys[4:]) - np.asarray(rk.ys[4:]))) > 1e-12
    assert int(abm.state.count) == 4
    assert int(abm.state.nfev) == 1 + 3 * 4 + 7 * 2


def test_abm4_restarts_history_when_step_size_changes():
    prob = PROBLEMS["harmonic_oscillator"]
    # Intervals alternating 0.05 s and 0.08 s: every call has a new h, so every
    # step is an RK4 start-up step and the result is RK4's.
    dts = np.tile([0.05, 0.08], 10)
    ts = jnp.asarray(np.concatenate([[0.0], np.cumsum(dts)]))
    abm = jax.jit(lambda y0: solve(ABM4(), prob.fun, ts, y0, prob.args))(prob.y0)
    rk = jax.jit(lambda y0: solve(RK4(), prob.fun, ts, y0, prob.args))(prob.y0)
    np.testing.assert_allclose(np.asarray(abm.ys), np.asarray(rk.ys), rtol=1e-13, atol=1e-14)
    assert int(abm.state.nfev) == 1 + 4 * 20
    # A uniform grid whose intervals differ only by rounding does not restart.
    ts_u = jnp.linspace(0.0, 1.7, 171) + 1e4
    uni = jax.jit(lambda y0: solve(ABM4(), prob.fun, ts_u, y0, prob.args))(prob.y0)
    assert int(uni.state.nfev) == 1 + 3 * 4 + 2 * (170 - 3)


def test_abm4_substeps_equal_separate_calls():
    prob = PROBLEMS["euler_rigid_body"]
    one_call = jax.jit(lambda y0: solve(ABM4(substeps=8), prob.fun, jnp.array([0.0, 2.0]), y0, prob.args))
    many = jax.jit(lambda y0: solve(ABM4(), prob.fun, jnp.linspace(0.0, 2.0, 9), y0, prob.args))
    a, b = one_call(prob.y0), many(prob.y0)
    np.testing.assert_allclose(np.asarray(a.ys[-1]), np.asarray(b.ys[-1]), rtol=1e-14, atol=1e-15)
    assert int(a.state.nfev) == int(b.state.nfev)


def _forced_oscillator(omega=2.0):
    """x'' = −ω² x + u with u held constant (args); exact solution per hold."""

    def fun(t, y, u):
        return jnp.stack([y[1], -(omega**2) * y[0] + u])

    def exact(y0, us, dt):
        x, v = float(y0[0]), float(y0[1])
        out = []
        for u in us:
            xe = u / omega**2
            c, s = math.cos(omega * dt), math.sin(omega * dt)
            x, v = xe + (x - xe) * c + v / omega * s, -omega * (x - xe) * s + v * c
            out.append((x, v))
        return np.array(out)

    return fun, exact


def test_abm4_reset_at_input_switch_keeps_fourth_order():
    fun, exact = _forced_oscillator()
    us = np.array([0.0, 3.0, -2.0, 1.0, -4.0, 2.5])
    prob = problems.OdeProblem("forced", fun, 0.0, 3.0, jnp.array([1.0, 0.0]), None, None)
    run = _abm4_runner(prob, len(us), reset_args=jnp.asarray(us))
    ex = exact(prob.y0, us, 0.5)
    err = {}
    for do_reset in (True, False):
        err[do_reset] = [np.max(np.abs(np.asarray(run(jnp.asarray(m), do_reset)[0]) - ex)) for m in (20, 40)]
    order_reset = math.log2(err[True][0] / err[True][1])
    assert abs(order_reset - 4.0) < 0.3, err
    # Without the reset the history straddles the switch and accuracy is lost.
    assert err[False][1] > 100.0 * err[True][1], err


def test_abm4_accepts_pytree_state():
    prob = PROBLEMS["harmonic_oscillator"]
    omega = prob.args

    def fun_dict(t, y, w):
        return {"x": y["v"], "v": -(w**2) * y["x"]}

    ts = jnp.linspace(0.0, 1.0, 21)
    d = jax.jit(lambda: solve(ABM4(), fun_dict, ts, {"x": jnp.array(1.0), "v": jnp.array(0.0)}, omega))()
    a = jax.jit(lambda: solve(ABM4(), prob.fun, ts, prob.y0, omega))()
    np.testing.assert_allclose(np.asarray(d.ys["x"]), np.asarray(a.ys[:, 0]), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(np.asarray(d.ys["v"]), np.asarray(a.ys[:, 1]), rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_abm4_rejects_bad_substeps(bad):
    with pytest.raises(ValueError, match="substeps"):
        ABM4(substeps=bad)


# ----------------------------------------------------------------------------
# ABMVar: coefficients
# ----------------------------------------------------------------------------


def test_adams_coefficients_match_published_constant_step_tables():
    # HNW §III.1, Tables 1.1 (γ_i, Adams–Bashforth) and 1.2 (γ*_m, Adams–Moulton).
    gamma = [1, 1 / 2, 5 / 12, 3 / 8, 251 / 720, 95 / 288, 19087 / 60480]
    gamma_star = [1, -1 / 2, -1 / 12, -1 / 24, -19 / 720, -3 / 160, -863 / 60480]
    K = 6
    sig = -jnp.arange(K + 1, dtype=jnp.float64)  # constant step: t_{n-j} = t_n − j h
    _, omega1, G, C = _adams_tables(sig)
    fact = np.array([math.factorial(i) for i in range(K + 2)], dtype=float)
    np.testing.assert_allclose(np.asarray(G)[:7] / fact[:7], gamma, rtol=1e-13)
    np.testing.assert_allclose(np.asarray(C)[1:7] / fact[1:7], gamma_star[1:], rtol=1e-13)
    np.testing.assert_allclose(np.asarray(omega1), fact, rtol=1e-14)


def test_variable_step_predictor_integrates_interpolated_polynomial_exactly():
    # On an uneven grid, sum_{i<k} G_i D_i must be (1/h) ∫_{t_n}^{t_n+h} f for any
    # polynomial f of degree < k (its interpolant is itself); the corrector adds
    # one node (degree k). Compared with NumPy's exact polynomial integral.
    rng = np.random.default_rng(3)
    K = 7
    h = 0.3
    gaps = rng.uniform(0.2, 0.6, K)
    t_hist = np.concatenate([[0.0], -np.cumsum(gaps)])  # t_n = 0, decreasing
    sig = jnp.asarray(t_hist / h)
    M, omega1, G, C = _adams_tables(sig)
    for k in (1, 3, 5, 7):
        coef = rng.normal(size=k)  # degree k−1
        poly = np.polynomial.Polynomial(coef)
        D = np.asarray(M) @ poly(t_hist)
        pred = h * np.sum(np.asarray(G)[:k] * D[:k])
        exact = poly.integ()(h) - poly.integ()(0.0)
        np.testing.assert_allclose(pred, exact, rtol=1e-12)
        # Degree k: predictor misses, corrector (extra node at t_n + h) is exact.
        poly_k = np.polynomial.Polynomial(rng.normal(size=k + 1))
        D = np.asarray(M) @ poly_k(t_hist)
        S = np.concatenate([[0.0], np.cumsum(D * np.asarray(omega1)[:-1])])
        E_k = (poly_k(h) - S[k]) / np.asarray(omega1)[k]
        corr = h * np.sum(np.asarray(G)[:k] * D[:k]) + h * np.asarray(G)[k] * E_k
        exact_k = poly_k.integ()(h) - poly_k.integ()(0.0)
        np.testing.assert_allclose(corr, exact_k, rtol=1e-12)


# ----------------------------------------------------------------------------
# ABMVar: accuracy against references
# ----------------------------------------------------------------------------

SWEEP_RTOLS = (1e-4, 1e-6, 1e-8, 1e-10)


def _euler_errors(rtol):
    prob = PROBLEMS["euler_rigid_body"]
    ys, st = _run("euler_rigid_body", EULER_TS, rtol=rtol, atol=rtol)
    exact = np.stack([prob.exact(t) for t in EULER_TS])
    return np.max(np.abs(ys - exact)), ys, st


def test_abmvar_global_error_proportional_to_rtol():
    # Tolerance proportionality: the global error of
    # the Euler rigid body over 12 s follows rtol with log-log slope in [0.85, 1.15]
    # over rtol = 1e-4 ... 1e-10, and stays within 100 rtol.
    errs = np.array([_euler_errors(r)[0] for r in SWEEP_RTOLS])
    slope = np.polyfit(np.log(SWEEP_RTOLS), np.log(errs), 1)[0]
    assert 0.85 <= slope <= 1.15, (errs, slope)
    assert np.all(errs <= 100.0 * np.array(SWEEP_RTOLS)), errs


def test_abmvar_euler_rigid_body_matches_dop853_and_elliptic_functions():
    rtol = 1e-8
    err_exact, ys, st = _euler_errors(rtol)
    ref = _dop853("euler_rigid_body", tuple(EULER_TS), 1e-12)
    assert np.max(np.abs(ys - ref)) <= 100.0 * rtol
    assert err_exact <= 100.0 * rtol
    assert not bool(st.failed)


def test_abmvar_order_varies_and_reaches_high_order_on_smooth_problem():
    _, _, loose = _euler_errors(1e-4)
    _, _, tight = _euler_errors(1e-10)
    assert int(tight.max_order_used) >= 5
    assert int(loose.max_order_used) < int(tight.max_order_used)
    # Higher order at tight tolerance pays: far fewer steps than a fixed order 2.
    _, low = _run("euler_rigid_body", EULER_TS, rtol=1e-10, atol=1e-10, max_order=2, max_steps=100_000)
    assert int(low.max_order_used) == 2
    assert int(tight.naccept) * 5 < int(low.naccept)


def test_abmvar_arenstorf_orbit_one_period_matches_dop853():
    # The orbit's close approach near t = T amplifies local errors by ~1e4 for
    # any method (SciPy's DOP853 at the same tolerance shows it too), so the
    # end point is compared with DOP853 at the same tolerance (within 30x its
    # error) and the orbit before 0.95 T with a DOP853 1e-12 reference within
    # 2000 rtol (DOP853 itself at the same tolerance: up to ~200 rtol).
    rtol = 1e-10
    ys, st = _run("arenstorf_orbit", ARENSTORF_TS, rtol=rtol, atol=rtol)
    ref = _dop853("arenstorf_orbit", tuple(ARENSTORF_TS), 1e-12)
    before = ARENSTORF_TS <= 0.95 * problems.ARENSTORF_PERIOD
    assert np.max(np.abs(ys[before] - ref[before])) <= 2000.0 * rtol
    same_tol = _dop853("arenstorf_orbit", tuple(ARENSTORF_TS), rtol)
    y_T = problems.ARENSTORF_Y0
    err_T = np.max(np.abs(ys[-1] - y_T))
    assert err_T <= 30.0 * np.max(np.abs(same_tol[-1] - y_T)), err_T
    assert int(st.max_order_used) >= 5
    assert not bool(st.failed)


def test_abmvar_fixed_order_converges_at_order_k_plus_one():
    # With min_order == max_order == k the error is controlled at order k and
    # the corrector returns order k+1 (local extrapolation), so over a
    # tolerance sweep the error falls as (number of steps)^-(k+1).
    k = 4
    prob = PROBLEMS["harmonic_oscillator"]
    errs, steps = [], []
    for rtol in (1e-6, 1e-7, 1e-8, 1e-9):
        ys, st = _run("harmonic_oscillator", [prob.t0, prob.t1], rtol=rtol, atol=rtol,
                      min_order=k, max_order=k, max_steps=100_000)
        errs.append(np.max(np.abs(ys[-1] - prob.exact(prob.t1))))
        steps.append(int(st.naccept))
        assert int(st.max_order_used) == k
    slope = np.polyfit(np.log(steps), np.log(errs), 1)[0]
    assert abs(-slope - (k + 1)) < 0.3, (steps, errs, slope)


# ----------------------------------------------------------------------------
# ABMVar: protocol behaviour
# ----------------------------------------------------------------------------


def test_abmvar_reset_at_input_switches_matches_piecewise_exact_solution():
    # Held input u switches every 8 major steps of 0.1 s; the loop calls reset
    # at each switch (as the closed loop does when its held inputs change).
    fun, exact = _forced_oscillator()
    rng = np.random.default_rng(0)
    us = np.repeat(rng.uniform(-3.0, 3.0, 5), 8)
    switch = np.concatenate([[False], us[1:] != us[:-1]])
    T = 0.1
    y0 = jnp.array([1.0, 0.0])
    rtol = 1e-6
    solver = ABMVar(rtol=rtol, atol=rtol)

    @jax.jit
    def run(us, switch, use_reset):
        st = solver.init(fun, 0.0, y0, us[0])

        def body(c, x):
            y, st = c
            j, u, sw = x
            t = j * T
            st = jax.lax.cond(sw & use_reset, lambda s: solver.reset(fun, t, y, u, s), lambda s: s, st)
            y, st = solver.step(fun, t, t + T, y, u, st)
            return (y, st), y

        xs = (jnp.arange(len(us)).astype(jnp.float64), us, switch)
        (_, st), ys = jax.lax.scan(body, (y0, st), xs)
        return ys, st

    ex = exact(y0, us, T)
    ys, st = run(jnp.asarray(us), jnp.asarray(switch), True)
    err = np.max(np.abs(np.asarray(ys) - ex))
    assert err <= 10.0 * rtol, err
    assert not bool(st.failed)
    ys_nr, _ = run(jnp.asarray(us), jnp.asarray(switch), False)
    assert np.max(np.abs(np.asarray(ys_nr) - ex)) > 100.0 * err


def test_abmvar_reset_restarts_at_order_one_and_keeps_smaller_hint():
    prob = PROBLEMS["euler_rigid_body"]
    solver = ABMVar(rtol=1e-8, atol=1e-8)

    @jax.jit
    def run(y0, args):
        st = solver.init(prob.fun, 0.0, y0, args)
        y, st = solver.step(prob.fun, 0.0, 3.0, y0, args, st)
        return y, st, solver.reset(prob.fun, 3.0, y, args, st)

    y, st, st2 = run(prob.y0, prob.args)
    assert int(st.order) > 1 and int(st.nhist) > 1
    assert int(st2.order) == 1 and int(st2.nhist) == 1
    assert 0.0 < float(st2.h) <= float(st.h)
    np.testing.assert_allclose(np.asarray(st2.f_hist[0]), np.asarray(prob.fun(3.0, y, prob.args)), rtol=1e-15)
    assert int(st2.nfev) == int(st.nfev) + 1


def test_abmvar_lands_exactly_on_each_output_time():
    prob = PROBLEMS["linear_decay"]
    solver = ABMVar(rtol=1e-9, atol=1e-12)
    ts = jnp.asarray(np.cumsum([0.0, math.pi / 7, 1.0 / 3.0, 0.001, math.e / 5, 0.123456789]))

    @jax.jit
    def run(y0):
        st = solver.init(prob.fun, ts[0], y0, prob.args)

        def body(c, tt):
            y, st = c
            y, st = solver.step(prob.fun, tt[0], tt[1], y, prob.args, st)
            return (y, st), (y, st.t_hist[0])

        _, (ys, t_reached) = jax.lax.scan(body, (y0, st), (ts[:-1], ts[1:]))
        return ys, t_reached

    ys, t_reached = run(prob.y0)
    assert np.array_equal(np.asarray(t_reached), np.asarray(ts[1:]))
    exact = np.stack([prob.exact(t) for t in np.asarray(ts[1:])])
    np.testing.assert_allclose(np.asarray(ys), exact, rtol=1e-7, atol=0)


def test_abmvar_vmap_over_initial_conditions_equals_python_loop():
    prob = PROBLEMS["harmonic_oscillator"]
    solver = ABMVar(rtol=1e-6, atol=1e-8)
    ts = jnp.linspace(0.0, 5.0, 6)

    def one(y0):
        sol = solve(solver, prob.fun, ts, y0, prob.args)
        return sol.ys, sol.state.naccept, sol.state.nfev

    y0s = jnp.array([[1.0, 0.0], [0.3, -2.0], [-2.0, 5.0]])
    ys_b, na_b, nf_b = jax.jit(jax.vmap(one))(y0s)
    one_j = jax.jit(one)
    for i in range(y0s.shape[0]):
        ys_i, na_i, nf_i = one_j(y0s[i])
        # Same steps, same orders; values agree to round-off amplified by the
        # step-size control (XLA rounds the batched program's multiply-adds
        # differently in the last bit, and the controller feeds the round-off
        # of high-order differences into h at ~1e-8 relative).
        np.testing.assert_allclose(np.asarray(ys_b[i]), np.asarray(ys_i), rtol=1e-9, atol=1e-10)
        assert int(na_b[i]) == int(na_i) and int(nf_b[i]) == int(nf_i)
    # The lanes really differ in their step patterns.
    assert len(set(np.asarray(na_b).tolist())) > 1


GRAD_TS = (0.0, 0.7, 2.0)


def test_abmvar_scan_and_while_forms_agree():
    prob = PROBLEMS["linear_decay"]
    a_ys, a = _run("linear_decay", GRAD_TS, rtol=1e-10, atol=1e-12, max_steps=200)
    b_ys, b = _run("linear_decay", GRAD_TS, rtol=1e-10, atol=1e-12, max_steps=200, adjoint="scan")
    np.testing.assert_allclose(a_ys, b_ys, rtol=1e-14, atol=0)
    for field in ("naccept", "nreject", "nfev", "order", "max_order_used"):
        assert int(getattr(a, field)) == int(getattr(b, field)), field
    np.testing.assert_allclose(a_ys[-1], prob.exact(2.0), rtol=1e-8)


def test_abmvar_reverse_gradient_through_scan_matches_finite_differences():
    # d y(2)/d p for y' = −p y is −2 y(2). Frozen-step reverse-mode gradient vs a
    # 4th-order central difference of tight-tolerance solves (step 1e-3: its
    # truncation error is ~1e-12 and the step-pattern noise ~1e-8).
    prob = PROBLEMS["linear_decay"]
    ts = jnp.asarray(GRAD_TS)
    scan_solve = _jit_solve("linear_decay", rtol=1e-10, atol=1e-12, max_steps=200, adjoint="scan")
    while_solve = _jit_solve("linear_decay", rtol=1e-10, atol=1e-12, max_steps=200)
    p0 = 0.7

    def y_end(solve_fn, p):
        return solve_fn(ts, prob.y0, p).ys[-1, 1]

    grad = float(jax.jit(jax.grad(lambda p: y_end(scan_solve, p)))(p0))
    d = 1e-3
    f = [float(y_end(while_solve, p0 + s * d)) for s in (-2, -1, 1, 2)]
    fd = (f[0] - 8.0 * f[1] + 8.0 * f[2] - f[3]) / (12.0 * d)
    exact = -2.0 * prob.exact(2.0)[1]
    assert abs(grad - fd) <= 1e-6 * abs(fd), (grad, fd)
    assert abs(grad - exact) <= 1e-6 * abs(exact), (grad, exact)
    # Forward mode through the while form gives the same frozen-step derivative.
    fwd = float(jax.jit(jax.jacfwd(lambda p: y_end(while_solve, p)))(p0))
    assert abs(fwd - grad) <= 1e-10 * abs(grad)


def test_abmvar_second_call_with_new_values_does_not_recompile():
    prob = PROBLEMS["linear_decay"]
    solver = ABMVar(rtol=1e-6, atol=1e-9)
    traces = []

    @jax.jit
    def run(y0, p):
        traces.append(1)
        return solve(solver, prob.fun, jnp.array([0.0, 1.0, 2.0]), y0, p).ys[-1]

    a = run(jnp.array([1.0, 2.0]), jnp.asarray(0.7))
    b = run(jnp.array([3.0, -1.0]), jnp.asarray(1.3))
    assert len(traces) == 1
    np.testing.assert_allclose(np.asarray(a), np.array([1.0, 2.0]) * np.exp(-1.4), rtol=1e-4)
    np.testing.assert_allclose(np.asarray(b), np.array([3.0, -1.0]) * np.exp(-2.6), rtol=1e-4)


def test_abmvar_sets_failed_when_max_steps_too_small():
    for adjoint in ("while", "scan"):
        _, st = _run("euler_rigid_body", [0.0, 12.0], rtol=1e-8, atol=1e-8, max_steps=5, adjoint=adjoint)
        assert bool(st.failed), adjoint
        assert int(st.naccept) + int(st.nreject) == 5


def test_abmvar_accepts_pytree_state():
    class Osc(NamedTuple):
        x: jax.Array
        v: jax.Array

    prob = PROBLEMS["harmonic_oscillator"]
    solver = ABMVar(rtol=1e-7, atol=1e-9, max_order=5)

    def fun_tree(t, y, w):
        return Osc(x=y.v, v=-(w**2) * y.x)

    ts = jnp.linspace(0.0, 3.0, 4)
    sol = jax.jit(lambda: solve(solver, fun_tree, ts, Osc(jnp.array(1.0), jnp.array(0.0)), prob.args))()
    exact = np.stack([prob.exact(t) for t in np.asarray(ts)])
    np.testing.assert_allclose(np.asarray(sol.ys.x), exact[:, 0], atol=1e-5)
    np.testing.assert_allclose(np.asarray(sol.ys.v), exact[:, 1], atol=1e-5)
    assert sol.state.f_hist.shape == (6, 2) and sol.state.f_hist.dtype == jnp.float64


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"rtol": 0.0}, "rtol"),
        ({"rtol": 1e-20}, "rtol"),
        ({"rtol": 2.0}, "rtol"),
        ({"atol": -1.0}, "atol"),
        ({"max_order": 0}, "max_order"),
        ({"max_order": 13}, "max_order"),
        ({"max_order": 2, "min_order": 3}, "min_order"),
        ({"max_steps": 0}, "max_steps"),
        ({"adjoint": "backsolve"}, "adjoint"),
    ],
)
def test_abmvar_rejects_bad_configuration(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ABMVar(**kwargs)
