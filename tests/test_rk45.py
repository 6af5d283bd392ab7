"""Tests of the adaptive Dormand–Prince 5(4) solver :class:`RK45`.

References used: exact solutions (exp, cos/sin, Jacobi elliptic functions via
SciPy, the Arenstorf orbit's periodic return), SciPy's ``solve_ivp`` with
DOP853 at tight tolerances, and central finite differences.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from jaxnav.math.integrate import problems, solve
from jaxnav.math.integrate.rk45 import RK45, RK45State, _dopri5_stages

RIGID = problems.euler_rigid_body()
ARENSTORF = problems.arenstorf_orbit()
HARMONIC = problems.harmonic_oscillator()
DECAY = problems.linear_decay()


def _arenstorf_np(t, y, mu=0.012277471):
    """Arenstorf field in plain NumPy (HNW I §II.0, (0.1)) for SciPy."""
    mup = 1.0 - mu
    x, yy, vx, vy = y
    d1 = ((x + mu) ** 2 + yy**2) ** 1.5
    d2 = ((x - mup) ** 2 + yy**2) ** 1.5
    return [vx, vy, x + 2.0 * vy - mup * (x + mu) / d1 - mu * (x - mup) / d2,
            yy - 2.0 * vx - mup * yy / d1 - mu * yy / d2]


def _rigid_np(t, y, m=0.51):
    return [y[1] * y[2], -y[0] * y[2], -m * y[0] * y[1]]


def _dop853(fun, t_span, y0, t_eval=None):
    sol = solve_ivp(fun, t_span, np.asarray(y0), method="DOP853", rtol=1e-12, atol=1e-12,
                    t_eval=t_eval)
    assert sol.success
    return sol.y


def _solve_fn(solver, prob):
    """One jitted solve per (solver, problem): ts, y0 and args are traced."""
    return jax.jit(lambda ts, y0, args: solve(solver, prob.fun, ts, y0, args))


# --------------------------------------------------------------- the tableau


def _fixed_step_run(prob):
    """n equal Dormand–Prince steps (n traced): the order-5 solution and,
    separately propagated, the embedded order-4 solution ŷ = y1 − err."""

    @jax.jit
    def run(n):
        h = (prob.t1 - prob.t0) / n.astype(jnp.float64)
        f, a = prob.fun, prob.args

        def body(i, c):
            y5, y4 = c
            t = prob.t0 + i.astype(jnp.float64) * h
            y5_next, _, _ = _dopri5_stages(f, t, y5, f(t, y5, a), a, h)
            y_from4, err, _ = _dopri5_stages(f, t, y4, f(t, y4, a), a, h)
            return y5_next, y_from4 - err

        return jax.lax.fori_loop(0, n, body, (prob.y0, prob.y0))

    return run


@pytest.mark.parametrize("prob, ns", [(RIGID, (50, 100, 200, 400)),
                                      (HARMONIC, (100, 200, 400, 800)),
                                      (DECAY, (10, 20, 40, 80))],
                         ids=["rigid_body", "harmonic", "decay"])
def test_fixed_step_orders_are_five_and_embedded_four(prob, ns):
    run = _fixed_step_run(prob)
    exact = prob.exact(prob.t1)
    e5, e4 = [], []
    for n in ns:
        y5, y4 = run(jnp.asarray(n, jnp.int64))
        e5.append(np.max(np.abs(np.asarray(y5) - exact)))
        e4.append(np.max(np.abs(np.asarray(y4) - exact)))
    log_h = np.log((prob.t1 - prob.t0) / np.asarray(ns, float))
    slope5 = np.polyfit(log_h, np.log(e5), 1)[0]
    slope4 = np.polyfit(log_h, np.log(e4), 1)[0]
    assert abs(slope5 - 5.0) <= 0.3, (slope5, e5)
    assert abs(slope4 - 4.0) <= 0.3, (slope4, e4)


def test_fsal_last_stage_is_field_at_new_point():
    h = 0.3
    k1 = RIGID.fun(0.0, RIGID.y0, RIGID.args)
    y1, _, k7 = _dopri5_stages(RIGID.fun, 0.0, RIGID.y0, k1, RIGID.args, h)
    np.testing.assert_allclose(k7, RIGID.fun(h, y1, RIGID.args), rtol=0, atol=1e-15)


# ------------------------------------------------- tolerance proportionality


@pytest.mark.parametrize("prob, atol_factor", [(RIGID, 1.0), (HARMONIC, 1e-3)],
                         ids=["rigid_body_atol=rtol", "harmonic_atol=1e-3rtol"])
def test_global_error_proportional_to_tolerance(prob, atol_factor):
    """Local extrapolation with error-per-step control gives global error ∝
    tol (h ∝ tol^(1/5), local error ∝ h^6, steps ∝ tol^(-1/5)). Band on the
    log-log slope over rtol = 1e-4, 1e-6, 1e-8, 1e-10: 1 ± 0.1 (measured
    0.98 … 1.03); error ≤ 5 · rtol (measured 0.3 … 3.4 · rtol)."""
    rtols = 10.0 ** -np.arange(4, 11, 2)
    t1s = np.linspace(prob.t1 / 4, prob.t1, 4)  # max error over 4 end times
    errs = []
    for rtol in rtols:
        run = _solve_fn(RK45(rtol=float(rtol), atol=float(rtol) * atol_factor), prob)
        err = 0.0
        for t1 in t1s:
            sol = run(jnp.array([0.0, t1]), prob.y0, prob.args)
            assert not bool(sol.state.failed)
            err = max(err, np.max(np.abs(np.asarray(sol.ys[-1]) - prob.exact(t1))))
        errs.append(err)
    errs = np.asarray(errs)
    slope = np.polyfit(np.log(rtols), np.log(errs), 1)[0]
    assert abs(slope - 1.0) <= 0.1, (slope, errs / rtols)
    assert np.all(errs <= 5.0 * rtols), errs / rtols


# ------------------------------------------------ references: SciPy, exact


@pytest.fixture(scope="module")
def arenstorf_run():
    solver = RK45(rtol=1e-10, atol=1e-10, max_steps=20000)
    return _solve_fn(solver, ARENSTORF)(jnp.array([0.0, ARENSTORF.t1]), ARENSTORF.y0,
                                        ARENSTORF.args)


def test_arenstorf_one_period_matches_dop853_and_periodic_return(arenstorf_run):
    """Arenstorf's orbit is ill-conditioned: the norm of the state-transition
    matrix Φ(T, t) from a point of the orbit to its end is 8e2 … 2.4e6 (the
    orbit starts and ends close to the smaller body), so a local error of size
    rtol grows by some 1e4 (measured error 9e3 · rtol). The allowed factor is therefore 2e4 · rtol, not a small
    multiple (DOP853 at 1e-12 itself misses the exact return by 1.5e-9)."""
    sol = arenstorf_run
    assert not bool(sol.state.failed)
    assert float(sol.state.t) == ARENSTORF.t1
    y_end = np.asarray(sol.ys[-1])
    ref = _dop853(_arenstorf_np, (0.0, ARENSTORF.t1), ARENSTORF.y0)[:, -1]
    rtol = 1e-10
    assert np.max(np.abs(y_end - ref)) <= 2e4 * rtol
    assert np.max(np.abs(y_end - ARENSTORF.exact(ARENSTORF.t1))) <= 2e4 * rtol


def test_arenstorf_error_is_explained_by_its_conditioning():
    """The 2e4 factor above: the sensitivity ‖∂y(T)/∂y(T/2)‖ (forward mode
    through the while form; measured ≈ 7e3) exceeds 1e3, so errors far above
    rtol are the problem's conditioning, not the solver's."""
    solver = RK45(rtol=1e-10, atol=1e-10, max_steps=20000)
    half = 0.5 * ARENSTORF.t1
    y_half = _dop853(_arenstorf_np, (0.0, half), ARENSTORF.y0)[:, -1]

    def end(y):
        return solve(solver, ARENSTORF.fun, jnp.array([half, ARENSTORF.t1]), y,
                     ARENSTORF.args).ys[-1]

    phi = jax.jit(jax.jacfwd(end))(jnp.asarray(y_half))
    assert np.linalg.norm(np.asarray(phi), 2) > 1e3


def test_rigid_body_matches_dop853_and_jacobi_elliptic_on_nonuniform_grid():
    rtol = 1e-10
    solver = RK45(rtol=rtol, atol=rtol)
    rng = np.random.default_rng(0)
    ts = np.concatenate([[0.0], np.sort(rng.uniform(0.0, 12.0, 30)), [12.0]])
    sol = _solve_fn(solver, RIGID)(jnp.asarray(ts), RIGID.y0, RIGID.args)
    assert not bool(sol.state.failed)
    ys = np.asarray(sol.ys)
    exact = np.stack([RIGID.exact(t) for t in ts])
    ref = _dop853(_rigid_np, (0.0, 12.0), RIGID.y0, t_eval=ts).T
    # Factor 10: the measured error/rtol on this problem is 1 … 3.
    assert np.max(np.abs(ys - exact)) <= 10.0 * rtol
    assert np.max(np.abs(ys - ref)) <= 10.0 * rtol


# ---------------------------------------------------------- landing on t1


def test_every_step_call_lands_exactly_on_its_end_time():
    solver = RK45(rtol=1e-8, atol=1e-8)
    rng = np.random.default_rng(1)
    # Awkward grid: tiny intervals, 0.1 + 0.2 style decimals, long intervals.
    incr = np.concatenate([[0.1, 0.2, 1e-9, 3e-13, 0.7], rng.uniform(0.0, 1.3, 12)])
    ts = np.concatenate([[0.0], np.cumsum(incr)])

    @jax.jit
    def run(ts, y0, args):
        state0 = solver.init(RIGID.fun, ts[0], y0, args)

        def body(carry, pair):
            y, st = carry
            y1, st = solver.step(RIGID.fun, pair[0], pair[1], y, args, st)
            return (y1, st), (y1, st.t, st.failed)

        _, out = jax.lax.scan(body, (y0, state0), (ts[:-1], ts[1:]))
        return out

    ys, t_reached, failed = run(jnp.asarray(ts), RIGID.y0, RIGID.args)
    assert not np.any(np.asarray(failed))
    assert np.array_equal(np.asarray(t_reached), ts[1:])  # bit-for-bit
    exact = np.stack([RIGID.exact(t) for t in ts[1:]])
    assert np.max(np.abs(np.asarray(ys) - exact)) <= 10.0 * 1e-8


def test_zero_length_interval_returns_initial_state():
    solver = RK45()

    @jax.jit
    def run(y0, args):
        state = solver.init(RIGID.fun, 2.0, y0, args)
        return solver.step(RIGID.fun, 2.0, 2.0, y0, args, state)

    y1, state1 = run(RIGID.y0, RIGID.args)
    assert np.array_equal(np.asarray(y1), np.asarray(RIGID.y0))
    assert int(state1.naccept) == 0 and not bool(state1.failed)


def test_backward_integration_recovers_exact_initial_state():
    rtol = 1e-10
    solver = RK45(rtol=rtol, atol=rtol)
    y6 = jnp.asarray(RIGID.exact(6.0))
    sol = _solve_fn(solver, RIGID)(jnp.array([6.0, 0.0]), y6, RIGID.args)
    assert not bool(sol.state.failed) and float(sol.state.t) == 0.0
    assert np.max(np.abs(np.asarray(sol.ys[-1]) - RIGID.exact(0.0))) <= 10.0 * rtol


# ------------------------------------------------- step control and counts


def test_arenstorf_rejects_steps_and_counts_every_evaluation():
    solver = RK45(rtol=1e-6, atol=1e-6)
    calls = []

    def counted(t, y, args):
        jax.debug.callback(lambda: calls.append(1))
        return ARENSTORF.fun(t, y, args)

    ts = jnp.array([0.0, ARENSTORF.t1])
    sol = jax.jit(lambda y0, a: solve(solver, counted, ts, y0, a))(ARENSTORF.y0, ARENSTORF.args)
    jax.effects_barrier()
    st = sol.state
    assert not bool(st.failed)
    assert int(st.nreject) > 0
    # init: 2 evaluations (starting step size); step: f(t0, y0) + 6 per attempt.
    assert int(st.nfev) == 2 + 1 + 6 * (int(st.naccept) + int(st.nreject))
    assert int(st.nfev) == len(calls)


def test_too_large_initial_step_is_rejected_and_shrunk():
    solver = RK45(rtol=1e-8, atol=1e-8, dt0=12.0)
    state = solver.init(RIGID.fun, 0.0, RIGID.y0, RIGID.args)
    y1, state = jax.jit(lambda y, s: solver.step(RIGID.fun, 0.0, 12.0, y, RIGID.args, s))(
        RIGID.y0, state)
    assert int(state.nreject) >= 1
    assert not bool(state.failed)
    assert float(state.dt_next) < 12.0
    assert np.max(np.abs(np.asarray(y1) - RIGID.exact(12.0))) <= 10.0 * 1e-8


def test_step_size_is_carried_across_consecutive_calls():
    """Twelve unit intervals cost at most one extra (clipped) step per
    interval compared with one interval, and fewer steps than restarting
    the controller (re-``init``) on every interval."""
    solver = RK45(rtol=1e-8, atol=1e-8)
    run = _solve_fn(solver, RIGID)
    one = run(jnp.array([0.0, 12.0]), RIGID.y0, RIGID.args).state
    many = run(jnp.linspace(0.0, 12.0, 13), RIGID.y0, RIGID.args).state
    assert int(many.naccept) <= int(one.naccept) + 12
    restarted = 0
    y = RIGID.y0
    step = jax.jit(lambda t0, t1, y: solver.step(
        RIGID.fun, t0, t1, y, RIGID.args, solver.init(RIGID.fun, t0, y, RIGID.args)))
    for k in range(12):
        y, st = step(float(k), float(k + 1), y)
        restarted += int(st.naccept)
    assert int(many.naccept) < restarted


def test_reset_keeps_step_size_and_counters():
    solver = RK45()
    state = solver.init(RIGID.fun, 0.0, RIGID.y0, RIGID.args)
    _, state = solver.step(RIGID.fun, 0.0, 1.0, RIGID.y0, RIGID.args, state)
    again = solver.reset(RIGID.fun, 1.0, RIGID.y0, RIGID.args, state)
    for a, b in zip(state, again):
        assert np.array_equal(np.asarray(a), np.asarray(b))


def test_failed_when_max_steps_too_small():
    solver = RK45(rtol=1e-8, atol=1e-8, max_steps=5)
    sol = _solve_fn(solver, ARENSTORF)(jnp.array([0.0, ARENSTORF.t1]), ARENSTORF.y0,
                                       ARENSTORF.args)
    st = sol.state
    assert bool(st.failed)
    assert float(st.t) < ARENSTORF.t1
    assert int(st.naccept) + int(st.nreject) == 5


def test_failed_when_step_size_underflows_at_blow_up():
    """y' = y², y(0) = 1 blows up at t = 1: the step size must fall below
    dt_min before t = 1 and the solver reports failure instead of looping."""
    solver = RK45(rtol=1e-8, atol=1e-8, dt_min=1e-6, max_steps=100000)
    sol = solve(solver, lambda t, y, a: y * y, jnp.array([0.0, 2.0]), jnp.array(1.0))
    st = sol.state
    assert bool(st.failed)
    assert 0.99 < float(st.t) < 1.0
    assert int(st.naccept) + int(st.nreject) < 100000


# ------------------------------------------------------ loop forms and AD


def test_scan_form_equals_while_form():
    ts = jnp.linspace(0.0, ARENSTORF.t1, 41)
    out = {}
    for adjoint in ("while", "scan"):
        solver = RK45(rtol=1e-8, atol=1e-8, max_steps=128, adjoint=adjoint)
        out[adjoint] = _solve_fn(solver, ARENSTORF)(ts, ARENSTORF.y0, ARENSTORF.args)
    w, s = out["while"], out["scan"]
    assert not bool(w.state.failed) and int(w.state.nreject) > 0
    assert np.max(np.abs(np.asarray(w.ys) - np.asarray(s.ys))) <= 1e-15
    for a, b in zip(w.state, s.state):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-15, atol=0)


@pytest.fixture(scope="module")
def grad_solvers():
    # At most 45 attempted steps per interval below are needed.
    kw = dict(rtol=1e-11, atol=1e-13, max_steps=64)
    return RK45(adjoint="scan", **kw), RK45(adjoint="while", **kw)


def _decay_loss(p, solver):
    """sum(y(t1)) for y' = −p y over two output intervals, and ``failed``."""
    sol = solve(solver, DECAY.fun, jnp.array([0.0, 1.0, DECAY.t1]), DECAY.y0, p)
    return jnp.sum(sol.ys[-1]), sol.state.failed


@pytest.fixture(scope="module")
def decay_derivatives(grad_solvers):
    """Compiled once: reverse-mode gradient (scan form), forward-mode tangent
    (while form) and the plain value (while form) of :func:`_decay_loss`."""
    scan_s, while_s = grad_solvers
    grad_scan = jax.jit(jax.grad(lambda p: _decay_loss(p, scan_s), has_aux=True))
    jvp_while = jax.jit(lambda p: jax.jvp(lambda q: _decay_loss(q, while_s)[0], (p,),
                                          (jnp.ones(()),))[1])
    value_while = jax.jit(lambda p: _decay_loss(p, while_s))
    return grad_scan, jvp_while, value_while


DECAY_DLOSS_DP = -DECAY.t1 * float(np.sum(DECAY.exact(DECAY.t1)))  # −t1 Σ y0 e^(−p t1)


def test_reverse_mode_grad_through_scan_matches_fd_and_exact_on_decay(decay_derivatives):
    """Frozen step sizes: the gradient is that of the discrete scheme, equal
    to the exact d/dp up to about the tolerance; central FD of the adaptive
    (while) solution agrees to 1e-6 relative."""
    grad_scan, _, value_while = decay_derivatives
    p = float(DECAY.args)
    g, failed = grad_scan(jnp.asarray(p))
    assert not bool(failed)
    d = 1e-5 * p
    (up, f_up), (dn, f_dn) = value_while(jnp.asarray(p + d)), value_while(jnp.asarray(p - d))
    assert not (bool(f_up) or bool(f_dn))
    fd = (float(up) - float(dn)) / (2 * d)
    assert abs(float(g) - fd) <= 1e-6 * abs(fd)
    assert abs(float(g) - DECAY_DLOSS_DP) <= 1e-6 * abs(DECAY_DLOSS_DP)


def test_forward_mode_jvp_through_while_equals_scan_grad_and_exact(decay_derivatives):
    grad_scan, jvp_while, _ = decay_derivatives
    p = jnp.asarray(DECAY.args)
    tangent = float(jvp_while(p))
    g = float(grad_scan(p)[0])
    # Same discrete scheme and steps: forward and reverse mode agree closely.
    assert abs(tangent - g) <= 1e-12 * abs(DECAY_DLOSS_DP)
    assert abs(tangent - DECAY_DLOSS_DP) <= 1e-6 * abs(DECAY_DLOSS_DP)


def test_reverse_mode_grad_through_scan_matches_fd_on_rigid_body(grad_solvers):
    scan_s, while_s = grad_solvers
    ts = jnp.linspace(0.0, 6.0, 13)
    weights = jnp.array([1.0, -2.0, 3.0])

    def loss(m, solver):
        sol = solve(solver, RIGID.fun, ts, RIGID.y0, m)
        return jnp.dot(weights, sol.ys[-1]), sol.state.failed

    m = float(RIGID.args)
    g, failed = jax.jit(jax.grad(lambda m: loss(m, scan_s), has_aux=True))(jnp.asarray(m))
    assert not bool(failed)
    f = jax.jit(lambda m: loss(m, while_s)[0])
    d = 1e-5
    fd = (float(f(jnp.asarray(m + d))) - float(f(jnp.asarray(m - d)))) / (2 * d)
    assert abs(float(g) - fd) <= 1e-6 * abs(fd)


# ------------------------------------------------ transformations, pytrees


def test_vmap_over_initial_conditions_equals_loop():
    solver = RK45(rtol=1e-8, atol=1e-8)
    ts = jnp.linspace(0.0, 5.0, 6)
    run = _solve_fn(solver, RIGID)
    y0s = RIGID.y0[None, :] * jnp.array([[1.0], [0.9], [1.2]]) + jnp.array([[0.0, 0.0, 0.0],
                                                                             [0.1, 0.0, -0.05],
                                                                             [-0.2, 0.1, 0.0]])
    batched = jax.jit(jax.vmap(lambda y0: solve(solver, RIGID.fun, ts, y0, RIGID.args)))(y0s)
    for i in range(y0s.shape[0]):
        single = run(ts, y0s[i], RIGID.args)
        np.testing.assert_allclose(np.asarray(batched.ys[i]), np.asarray(single.ys), rtol=1e-14,
                                   atol=1e-15)
        assert int(batched.state.naccept[i]) == int(single.state.naccept)
        assert int(batched.state.nfev[i]) == int(single.state.nfev)


def test_second_call_with_new_values_does_not_recompile():
    solver = RK45(rtol=1e-8, atol=1e-8)
    traces = []

    @jax.jit
    def run(ts, y0, args):
        traces.append(1)
        return solve(solver, RIGID.fun, ts, y0, args).ys[-1]

    a = run(jnp.array([0.0, 3.0]), RIGID.y0, RIGID.args)
    b = run(jnp.array([0.0, 4.0]), RIGID.y0 * 1.01, jnp.asarray(0.4))
    jax.block_until_ready(b)
    assert len(traces) == 1
    assert not np.allclose(np.asarray(a), np.asarray(b))


class _Body(NamedTuple):
    xy: jax.Array  # (2,)
    z: jax.Array  # ()


def test_pytree_state_gives_same_result_as_flat_vector():
    solver = RK45(rtol=1e-9, atol=1e-9)

    def fun_tree(t, y, m):
        return _Body(xy=jnp.stack([y.xy[1] * y.z, -y.xy[0] * y.z]), z=-m * y.xy[0] * y.xy[1])

    ts = jnp.array([0.0, 2.0, 5.0])
    y0 = _Body(xy=RIGID.y0[:2], z=RIGID.y0[2])
    tree = jax.jit(lambda y0, m: solve(solver, fun_tree, ts, y0, m))(y0, RIGID.args)
    flat = _solve_fn(solver, RIGID)(ts, RIGID.y0, RIGID.args)
    assert isinstance(tree.ys, _Body) and tree.ys.xy.shape == (3, 2) and tree.ys.z.shape == (3,)
    np.testing.assert_allclose(np.asarray(tree.ys.xy), np.asarray(flat.ys[:, :2]), rtol=0,
                               atol=1e-15)
    np.testing.assert_allclose(np.asarray(tree.ys.z), np.asarray(flat.ys[:, 2]), rtol=0,
                               atol=1e-15)
    assert isinstance(tree.state, RK45State)


def test_state_fields_have_documented_dtypes():
    state = RK45().init(RIGID.fun, 0.0, RIGID.y0, RIGID.args)
    assert state.t.dtype == jnp.float64 and state.dt_next.dtype == jnp.float64
    assert state.err_prev.dtype == jnp.float64
    for name in ("nfev", "naccept", "nreject"):
        assert getattr(state, name).dtype == jnp.int64
    assert state.failed.dtype == jnp.bool_
    assert all(np.ndim(x) == 0 for x in state)


# ------------------------------------------------------------ validation


@pytest.mark.parametrize("kwargs, word", [
    (dict(rtol=0.0), "rtol"), (dict(rtol=-1e-6), "rtol"), (dict(rtol=1e-17), "rtol"),
    (dict(atol=-1.0), "atol"), (dict(max_steps=0), "max_steps"), (dict(max_steps=2.5), "max_steps"),
    (dict(safety=1.5), "safety"), (dict(factor_min=1.0), "factor_min"),
    (dict(factor_max=0.9), "factor_max"), (dict(beta1=0.0), "beta1"), (dict(beta2=-0.1), "beta2"),
    (dict(dt0=0.0), "dt0"), (dict(dt0=float("nan")), "dt0"), (dict(dt_min=-1.0), "dt_min"),
    (dict(adjoint="backsolve"), "adjoint"),
])
def test_invalid_configuration_raises_value_error_naming_field(kwargs, word):
    with pytest.raises(ValueError, match=word):
        RK45(**kwargs)
