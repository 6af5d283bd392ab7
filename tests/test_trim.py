"""Tests of jaxnav.aircraft.trim (and the flat-earth wrapper it trims).

Published values used:
* Stevens, Lewis & Johnson, *Aircraft Control and Simulation*, 3rd ed. 2015,
  Table 3.6-2 (p. 193): wings-level trims at sea level, x_cg = 0.35
  (throttle, alpha, elevator, printed to 3 digits), and the coordinated-turn
  trim of p. 192 (502 ft/s, sea level, 0.3 rad/s, x_cg = 0.35, 7 digits);
  the same numbers as in tests/test_f16.py. The book's model code uses
  g = 32.17 ft/s^2, hence ``g_mps2=SOURCE_GRAVITY_MPS2`` for those cases.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav.aircraft import SOURCE_GRAVITY_MPS2, F16Controls, default_params, engine_command_pct
from jaxnav.aircraft.flat_earth import (
    airspeed_alpha_beta,
    flat_earth_derivative,
    flat_earth_state,
    vel_b_from_airspeed,
)
from jaxnav.math import rotations
from jaxnav.math.integrate import RK4, solve
from jaxnav.aircraft.trim import (
    coordinated_turn_roll_rad,
    rate_of_climb_pitch_rad,
    trim_core,
    trim_level,
    trim_pullup,
    trim_turn,
)

FT = 0.3048  # ft -> m (exact)
DEG = math.pi / 180.0
G_BOOK = SOURCE_GRAVITY_MPS2

# 3rd ed. Table 3.6-2 (p. 193): VT ft/s, throttle, alpha deg, elevator deg (as printed)
TABLE_3_6_2 = [
    ("140", "0.736", "40.3", "-1.36"),
    ("150", "0.619", "34.6", "0.173"), ("170", "0.464", "27.2", "0.621"),
    ("200", "0.287", "19.7", "0.723"), ("260", "0.148", "11.6", "-0.09"),
    ("300", "0.122", "8.49", "-0.591"), ("350", "0.107", "5.87", "-0.539"),
    ("400", "0.108", "4.16", "-0.591"), ("440", "0.113", "3.19", "-0.671"),
    ("500", "0.137", "2.14", "-0.756"), ("540", "0.16", "1.63", "-0.798"),
    ("600", "0.2", "1.04", "-0.846"), ("640", "0.23", "0.742", "-0.871"),
    ("700", "0.282", "0.382", "-0.9"), ("800", "0.378", "-0.045", "-0.943"),
]  # fmt: skip

# 3rd ed. p. 192: coordinated turn, VT = 502 ft/s, h = 0, 0.3 rad/s, x_cg = 0.35
TURN_BOOK = {
    "throttle": 0.8349601, "alpha": 2.392628e-1, "beta": 5.061803e-4, "phi": 1.366289,
    "theta": 5.000808e-2, "P": -1.499617e-2, "Q": 2.933811e-1, "R": 6.084932e-2,
    "elevator_deg": -1.481766, "aileron_deg": 9.553108e-2, "rudder_deg": -4.118124e-1,
    "power": 6.412363e1,
}  # fmt: skip


def _half_ulp(text):
    decimals = len(text.split(".")[1]) if "." in text else 0
    return 0.5 * 10.0**-decimals


def _unknowns(res):
    _, alpha, beta = airspeed_alpha_beta(res.state.f16.vel_b_mps)
    c = res.controls
    return {
        "throttle": float(c.throttle), "alpha": float(alpha), "beta": float(beta),
        "phi": float(res.state.euler_rad[2]), "theta": float(res.state.euler_rad[1]),
        "P": float(res.state.f16.omega_b_radps[0]), "Q": float(res.state.f16.omega_b_radps[1]),
        "R": float(res.state.f16.omega_b_radps[2]), "elevator_deg": float(c.elevator_cmd_rad) / DEG,
        "aileron_deg": float(c.aileron_cmd_rad) / DEG, "rudder_deg": float(c.rudder_cmd_rad) / DEG,
        "power": float(res.state.f16.power_pct),
    }  # fmt: skip


# ---------------------------------------------------------------------------
# Flat-earth wrapper
# ---------------------------------------------------------------------------


def test_flat_earth_kinematics_gravity_and_airspeed_helpers_are_consistent():
    params = default_params(0.35)
    vel = vel_b_from_airspeed(200.0, 0.1, -0.05)
    vt, a, b = airspeed_alpha_beta(vel)
    assert (float(vt), float(a), float(b)) == pytest.approx((200.0, 0.1, -0.05), rel=1e-14)
    s = flat_earth_state(vel, 2000.0, omega_b_radps=[0.1, -0.2, 0.3], yaw_rad=0.4, pitch_rad=0.2, roll_rad=-0.7)
    zero = jnp.zeros(())
    c = F16Controls(jnp.asarray(0.5), zero, zero, zero)
    d = flat_earth_derivative(s, c, params, g_mps2=9.8)
    psi, th, ph = 0.4, 0.2, -0.7
    # position rate: independent DCM from three elementary rotations (thesis (2.8))
    def r1(x):
        return np.array([[1, 0, 0], [0, math.cos(x), math.sin(x)], [0, -math.sin(x), math.cos(x)]])

    def r2(x):
        return np.array([[math.cos(x), 0, -math.sin(x)], [0, 1, 0], [math.sin(x), 0, math.cos(x)]])

    def r3(x):
        return np.array([[math.cos(x), math.sin(x), 0], [-math.sin(x), math.cos(x), 0], [0, 0, 1]])

    C_lb = r1(ph) @ r2(th) @ r3(psi)
    np.testing.assert_allclose(np.asarray(d.pos_ned_m), C_lb.T @ np.asarray(vel), rtol=1e-13)
    # Euler rates: inverse of thesis (6.18), P = phi' - psi' sin(theta), ...
    P, Q, R = 0.1, -0.2, 0.3
    psid, thd, phd = (float(v) for v in d.euler_rad)
    assert phd - psid * math.sin(th) == pytest.approx(P, abs=1e-14)
    assert thd * math.cos(ph) + psid * math.cos(th) * math.sin(ph) == pytest.approx(Q, abs=1e-14)
    assert -thd * math.sin(ph) + psid * math.cos(th) * math.cos(ph) == pytest.approx(R, abs=1e-14)
    # gravity: with aero and thrust off, vel-dot = -omega x v + C_lb (0, 0, g)
    from jaxnav.aircraft import F16Config

    d0 = flat_earth_derivative(s, c, params, F16Config(aero=False, thrust=False), g_mps2=9.8)
    expected = -np.cross([P, Q, R], np.asarray(vel)) + C_lb @ np.array([0.0, 0.0, 9.8])
    np.testing.assert_allclose(np.asarray(d0.f16.vel_b_mps), expected, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="FlatEarthState"):
        flat_earth_derivative(s.f16, c, params)
    with pytest.raises(ValueError, match="euler_rad"):
        flat_earth_derivative(s._replace(euler_rad=jnp.zeros(2)), c, params)


# ---------------------------------------------------------------------------
# Published trims
# ---------------------------------------------------------------------------


def test_level_trims_reproduce_table_3_6_2_to_printed_digits():
    params = default_params(0.35)
    for vt, thr, alpha, el in TABLE_3_6_2:
        res = trim_level(float(vt) * FT, 0.0, params, g_mps2=G_BOOK)
        got = _unknowns(res)
        assert bool(res.converged) and float(res.residual_norm) < 1e-12
        # rounding our values to the printed digits gives the printed values
        for value, text in ((got["throttle"], thr), (got["alpha"] / DEG, alpha), (got["elevator_deg"], el)):
            assert abs(value - float(text)) <= _half_ulp(text) * (1.0 + 1e-9), (vt, value, text)
        # wings level: theta = alpha, no sideslip, rates or lateral controls
        assert got["theta"] == pytest.approx(got["alpha"], abs=1e-15)
        assert max(abs(got[k]) for k in ("beta", "phi", "P", "Q", "R", "aileron_deg", "rudder_deg")) < 1e-12


def test_table_3_6_2_at_130_ft_s_needs_alpha_beyond_table_so_no_trim():
    # the book prints alpha = 45.6 deg at 130 ft/s, beyond the 45 deg data limit; the message
    # names the α table bound (not "too slow") and the option that extrapolates the tables
    # (tests/test_limits.py checks the extrapolated trim against the book's column)
    with pytest.raises(ValueError, match=r"no trim at 39\.62 m/s, 0 m: .*α at its upper limit 45° "
                       r"\(the α range of the aero tables; trim_level\(\.\.\., extrapolate=True\)"):  # fmt: skip
        trim_level(130.0 * FT, 0.0, default_params(0.35), g_mps2=G_BOOK)


def test_coordinated_turn_reproduces_book_example_p_192():
    res = trim_turn(502.0 * FT, 0.0, 0.3, default_params(0.35), g_mps2=G_BOOK)
    assert bool(res.converged) and float(res.residual_norm) < 1e-12
    got = _unknowns(res)
    # Well-determined quantities agree to the 7 printed digits: within half a
    # unit in the last digit for alpha, phi, Q, R; within 1.5 units for the
    # throttle and elevator (the book's simplex optimiser stops with a small
    # residual: tests/test_f16.py finds |VT-dot| < 2e-5 ft/s^2 at its point).
    for k in ("alpha", "phi", "Q", "R"):
        ulp = 10.0 ** (math.floor(math.log10(abs(TURN_BOOK[k]))) - 6)
        assert abs(got[k] - TURN_BOOK[k]) <= 0.5 * ulp, k
    for k in ("throttle", "elevator_deg"):
        ulp = 10.0 ** (math.floor(math.log10(abs(TURN_BOOK[k]))) - 6)
        assert abs(got[k] - TURN_BOOK[k]) <= 1.5 * ulp, k
    # theta, P, power to 2e-6 relative; the weakly determined lateral trim
    # (beta, aileron, rudder: set by the engine's gyroscopic moment and small
    # cross terms, so tiny residuals move them most) to 2e-4 relative.
    for k in ("theta", "P", "power"):
        assert got[k] == pytest.approx(TURN_BOOK[k], rel=2e-6), k
    for k in ("beta", "aileron_deg", "rudder_deg"):
        assert got[k] == pytest.approx(TURN_BOOK[k], rel=2e-4), k
    # kinematics: psi-dot = 0.3 rad/s with phi-dot = theta-dot = 0
    s = res.state
    rates = rotations.euler_rates(s.euler_rad[0], s.euler_rad[1], s.euler_rad[2], s.f16.omega_b_radps)
    assert float(rates.yaw_rate_radps) == pytest.approx(0.3, abs=1e-14)
    assert abs(float(rates.pitch_rate_radps)) < 1e-14 and abs(float(rates.roll_rate_radps)) < 1e-14


def test_turn_coordination_and_climb_constraints_reduce_to_their_special_cases():
    a, b, vt, g = 0.2, 0.01, 150.0, 9.81
    # gamma = 0: tan(phi) = G cos(beta) / (cos(alpha) - G sin(alpha) sin(beta))   (S&L §3.6)
    G = 0.3 * vt / g
    phi = float(coordinated_turn_roll_rad(a, b, 0.0, 0.3, vt, g))
    assert math.tan(phi) == pytest.approx(G * math.cos(b) / (math.cos(a) - G * math.sin(a) * math.sin(b)), rel=1e-13)
    # beta = phi = 0: theta = alpha + gamma
    assert float(rate_of_climb_pitch_rad(a, 0.0, 0.0, 0.1)) == pytest.approx(a + 0.1, rel=1e-14)
    # general case: the flight-path angle of the resulting velocity is gamma
    for gam, ph in ((0.1, 0.5), (-0.2, -1.0)):
        th = float(rate_of_climb_pitch_rad(a, b, ph, gam))
        C_bl = np.asarray(rotations.euler_to_dcm(0.3, th, ph))
        v_ned = C_bl @ np.asarray(vel_b_from_airspeed(vt, a, b))
        assert -v_ned[2] / vt == pytest.approx(math.sin(gam), rel=1e-12)


def test_climb_and_pullup_trims_satisfy_their_kinematics_and_are_equilibria():
    params = default_params(0.35)
    climb = trim_level(180.0, 3000.0, params, gamma_rad=0.1)
    assert bool(climb.converged)
    d = flat_earth_derivative(climb.state, climb.controls, params)
    assert -float(d.pos_ned_m[2]) == pytest.approx(180.0 * math.sin(0.1), rel=1e-12)  # climb rate
    np.testing.assert_allclose(np.asarray(d.f16.vel_b_mps), 0.0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(d.f16.omega_b_radps), 0.0, atol=1e-12)
    pull = trim_pullup(160.0, 1000.0, 0.1, params)
    d = flat_earth_derivative(pull.state, pull.controls, params)
    assert float(d.euler_rad[1]) == pytest.approx(0.1, rel=1e-12)  # theta-dot
    assert float(pull.state.euler_rad[2]) == 0.0
    np.testing.assert_allclose(np.asarray(d.f16.vel_b_mps), 0.0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(d.f16.omega_b_radps), 0.0, atol=1e-12)
    # actuators at their commands and power at its commanded level: no rates
    for r in (climb, pull):
        dd = flat_earth_derivative(r.state, r.controls, params)
        assert float(dd.f16.power_pct) == 0.0
        assert float(r.state.f16.power_pct) == float(engine_command_pct(r.controls.throttle, params))
        for k in ("elevator_rad", "aileron_rad", "rudder_rad"):
            assert float(getattr(dd.f16, k)) == 0.0
    # a pull-up needs more lift than level flight: larger alpha
    lvl = trim_level(160.0, 1000.0, params)
    assert float(airspeed_alpha_beta(pull.state.f16.vel_b_mps)[1]) > float(airspeed_alpha_beta(lvl.state.f16.vel_b_mps)[1])


# ---------------------------------------------------------------------------
# Open-loop simulation of a trimmed state
# ---------------------------------------------------------------------------


def _simulate_60s(state, controls, params):
    def fun(t, y, args):
        c, p = args
        return flat_earth_derivative(y, c, p)

    ts = jnp.linspace(0.0, 60.0, 61)
    return solve(RK4(substeps=120), fun, ts, state, (controls, params)).ys  # 120 Hz


_simulate_60s_jit = jax.jit(_simulate_60s)


def test_trimmed_level_flight_stays_trimmed_for_60_s_open_loop():
    # 153 m/s (502 ft/s) at 1000 m, x_cg = 0.35 c-bar: statically unstable in
    # pitch (real root ~ +0.1/s), so errors grow by at most e^(0.1*60) ~ 400.
    # Bound: residual <= 1e-13 (asserted) -> acceleration errors <~ 1e-13 * VT;
    # x 400 amplification x 60 s gives |dVT| <~ 1e-9 m/s, |d alpha| <~ 1e-10 rad,
    # and twice integrated (60^2/2 s^2) |dh| <~ 1e-5 m; asserted with margin.
    params = default_params(0.35)
    res = trim_level(153.0, 1000.0, params)
    assert float(res.residual_norm) <= 1e-13
    ys = _simulate_60s_jit(res.state, res.controls, params)
    vt, alpha, beta = jax.vmap(airspeed_alpha_beta)(ys.f16.vel_b_mps)
    alt = -np.asarray(ys.pos_ned_m[:, 2])
    assert np.max(np.abs(np.asarray(vt) - 153.0)) < 1e-6
    assert np.max(np.abs(np.asarray(alpha) - float(alpha[0]))) < 1e-8
    assert np.max(np.abs(alt - 1000.0)) < 1e-4
    assert np.max(np.abs(np.asarray(beta))) < 1e-12 and np.max(np.abs(np.asarray(ys.euler_rad[:, 2]))) < 1e-12
    # the same run from a slightly mistrimmed state (throttle +0.001) drifts by
    # orders of magnitude more: the bound above is not vacuous
    off = res.controls._replace(throttle=res.controls.throttle + 1e-3)
    ys_off = _simulate_60s_jit(res.state, off, params)
    vt_off = jax.vmap(airspeed_alpha_beta)(ys_off.f16.vel_b_mps)[0]
    assert np.max(np.abs(np.asarray(vt_off) - 153.0)) > 1e-2


# ---------------------------------------------------------------------------
# No trim, bad input
# ---------------------------------------------------------------------------


def test_no_trim_raises_value_error_naming_condition_limit_and_residual():
    params = default_params(0.35)
    with pytest.raises(ValueError, match=r"trim_level: no trim at 40 m/s, 1000 m: .*α at its upper limit 45° "
                       r"\(the α range of the aero tables.*residual norm"):  # fmt: skip
        trim_level(40.0, 1000.0, params)
    # 15 km, 160 m/s: the public engine model's maximum thrust is too small
    # (175 m/s trims there with throttle 0.99; 200 m/s, the thesis' point, with 0.88)
    with pytest.raises(ValueError, match=r"no trim at 160 m/s, 1.5e\+04 m: throttle at its upper limit 1 \(not enough thrust\)"):
        trim_level(160.0, 15000.0, params)
    assert 0.85 < float(trim_level(200.0, 15000.0, params).controls.throttle) < 0.9
    with pytest.raises(ValueError, match="airspeed_mps must be positive"):
        trim_level(-10.0, 0.0, params)
    with pytest.raises(ValueError, match="alt_m must be a scalar"):
        trim_level(150.0, jnp.zeros(2), params)
    with pytest.raises(ValueError, match="config must be an F16Config"):
        trim_turn(150.0, 0.0, 0.1, params, config="adc")
    with pytest.raises(ValueError, match="gamma_rad"):
        trim_level(150.0, 0.0, params, gamma_rad=2.0)


# One compiled function serves the vmap and gradient tests: reverse-mode
# Jacobian (through jax.lax.custom_root) of the coordinated-turn trim at
# 0.3 rad/s, x_cg = 0.35, batched over airspeed; 40 m/s has no trim.
TURN_SPEEDS_MPS = (40.0, 502.0 * FT, 180.0)
CM_ENTRY = (5, 2)  # the book's turn: alpha 13.7 deg between CM rows 10, 15 deg; elevator between -12, 0 deg


def _turn_quantities(vt, xcg, dcm, p0):
    p = p0._replace(xcg=xcg, aero=p0.aero._replace(CM=p0.aero.CM.at[CM_ENTRY].add(dcm)))
    r = trim_core(vt, jnp.asarray(0.0), p, turn_rate_radps=jnp.asarray(0.3), g_mps2=G_BOOK)
    alpha = airspeed_alpha_beta(r.state.f16.vel_b_mps)[1]
    q = jnp.stack([alpha, r.controls.throttle, r.controls.elevator_cmd_rad])
    return q, (q, r.converged)


@functools.lru_cache(maxsize=1)
def _batched_turn_trims():
    f = jax.jit(jax.vmap(jax.jacrev(_turn_quantities, argnums=(1, 2), has_aux=True), in_axes=(0, None, None, None)))
    (d_xcg, d_cm), (q, converged) = f(jnp.asarray(TURN_SPEEDS_MPS), jnp.asarray(0.35), jnp.asarray(0.0), default_params(0.35))
    return np.asarray(d_xcg), np.asarray(d_cm), np.asarray(q), np.asarray(converged)


def _retrim_turn(vt, xcg, dcm):
    base = default_params(0.35)
    p = base._replace(xcg=jnp.asarray(xcg), aero=base.aero._replace(CM=base.aero.CM.at[CM_ENTRY].add(dcm)))
    u = _unknowns(trim_turn(vt, 0.0, 0.3, p, g_mps2=G_BOOK))
    return np.array([u["alpha"], u["throttle"], u["elevator_deg"] * DEG])


def test_trim_core_is_vmappable_and_flags_no_trim_without_raising():
    _, _, q, converged = _batched_turn_trims()
    np.testing.assert_array_equal(converged, [False, True, True])
    for k in (1, 2):  # the batched lanes equal single trims
        np.testing.assert_allclose(q[k], _retrim_turn(TURN_SPEEDS_MPS[k], 0.35, 0.0), rtol=1e-10)


# ---------------------------------------------------------------------------
# Gradients of trimmed quantities (implicit-function theorem)
# ---------------------------------------------------------------------------


def test_trim_gradients_wrt_table_entry_and_xcg_match_central_differences_of_retrimming():
    d_xcg, d_cm, _, _ = _batched_turn_trims()
    vt = TURN_SPEEDS_MPS[1]
    h_x, h_c = 1e-5, 1e-6
    fd_xcg = (_retrim_turn(vt, 0.35 + h_x, 0.0) - _retrim_turn(vt, 0.35 - h_x, 0.0)) / (2 * h_x)
    fd_cm = (_retrim_turn(vt, 0.35, h_c) - _retrim_turn(vt, 0.35, -h_c)) / (2 * h_c)
    # reached: ~1e-8 relative (trims converge to |r| ~ 1e-16)
    np.testing.assert_allclose(d_xcg[1], fd_xcg, rtol=1e-6)
    np.testing.assert_allclose(d_cm[1], fd_cm, rtol=1e-6)
    assert np.all(np.abs(fd_xcg) > 1e-2) and np.all(np.abs(fd_cm) > 1e-3)
