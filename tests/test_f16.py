"""Tests of the F-16 model (jaxnav.aircraft): published check values, an
independent NumPy re-implementation, physics (conservation, actuator and engine
step responses, steady-flight force balance) and JAX transformations.

Published values used:
* Stevens & Lewis, *Aircraft Control and Simulation*, 2nd ed. 2003 §3.5 /
  Stevens, Lewis & Johnson, 3rd ed. 2015, Table 3.5-2 (p. 185, 3rd ed.): the
  model check case of subroutine F, x_cg = 0.4.
* 3rd ed., Table 3.6-2 (p. 193): trim of wings-level flight at sea level,
  x_cg = 0.35 (throttle, alpha, elevator, printed to 3 digits), and the
  coordinated-turn trim example of p. 192 (502 ft/s, sea level, 0.3 rad/s,
  x_cg = 0.35, printed to 7 digits). Both as transcribed in the public test
  suites of the FlightMechanicsSimulator / F16SimStevens Julia packages.
"""

from __future__ import annotations

import json
import math
from importlib import resources

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from jaxnav.math import atmosphere
from jaxnav.aircraft import (
    STANDARD_GRAVITY_MPS2,
    F16Config,
    F16Controls,
    F16State,
    actuator_rates_radps,
    default_params,
    engine_command_pct,
    engine_power_rate_pctps,
    f16_derivative,
    f16_outputs,
    inertia_coefficients,
    stevens_lewis_state_derivative,
)
from jaxnav.math.integrate import RK4, solve

DEG = math.pi / 180.0

# ---------------------------------------------------------------------------
# Raw data for the independent reference (read straight from the package file)
# ---------------------------------------------------------------------------

RAW = json.loads(resources.files("jaxnav").joinpath("data/f16_stevens_lewis.json").read_text("utf-8"))
FT = RAW["unit_conversions"]["ft_to_m"]
LBF = RAW["unit_conversions"]["lbf_to_N"]
G_FT = RAW["mass_geometry"]["g_ft_s2"]

# Table 3.5-2: x = (VT, alpha, beta, phi, theta, psi, P, Q, R, north, east, alt, POW),
# u = (throttle, elevator deg, aileron deg, rudder deg), x_cg = 0.4.
CHECK_X = [500.0, 0.5, -0.2, -1.0, 1.0, -1.0, 0.7, -0.8, 0.9, 1000.0, 900.0, 10000.0, 90.0]
CHECK_U = [0.9, 20.0, -15.0, -20.0]
CHECK_XDOT = [
    -75.23724, -0.8813491, -0.4759990, 2.505734, 0.3250820, 2.145926,
    12.62679, 0.9649671, 0.5809759, 342.4439, -266.7707, 248.1241, -58.68999,
]  # fmt: skip

sl_jit = jax.jit(stevens_lewis_state_derivative, static_argnames=("config",))
sl_vmap = jax.jit(jax.vmap(stevens_lewis_state_derivative, in_axes=(0, 0, None)))


def _f16_derivative_cfg(state, controls, gravity, alt, params, config):
    return f16_derivative(state, controls, gravity, alt, params, config)


deriv_jit = jax.jit(_f16_derivative_cfg, static_argnames=("config",))
outputs_jit = jax.jit(f16_outputs, static_argnames=("config",))


# ---------------------------------------------------------------------------
# Independent plain-NumPy reference: the source's Fortran index arithmetic
# ---------------------------------------------------------------------------


def _fsign(a, b):
    """Fortran SIGN(a, b): |a| with the sign of b (+ for b = 0)."""
    return abs(a) if b >= 0.0 else -abs(a)


def _alpha_index(alpha_deg):
    s = 0.2 * alpha_deg
    k = int(s)  # Fortran INT truncates toward zero
    k = -1 if k <= -2 else k
    k = 8 if k >= 9 else k
    da = s - k
    return k, k + int(_fsign(1.1, da)), da  # indices -2..9


def _ref_1d(table, alpha_deg):
    k, l, da = _alpha_index(alpha_deg)
    return table[k + 2] + abs(da) * (table[l + 2] - table[k + 2])


def _ref_2d(rows, alpha_deg, s, lo, hi, offset):
    """rows[m + offset][alpha index + 2]; second-axis index m clamped to [lo, hi]."""
    k, l, da = _alpha_index(alpha_deg)
    m = int(s)
    m = lo if m < lo else m
    m = hi if m > hi else m
    d = s - m
    n = m + int(_fsign(1.1, d))
    t, u = rows[m + offset][k + 2], rows[n + offset][k + 2]
    v = t + abs(da) * (rows[m + offset][l + 2] - t)
    w = u + abs(da) * (rows[n + offset][l + 2] - u)
    return v + (w - v) * abs(d)


def _ref_thrust(pow_pct, alt_ft, mach):
    eng = RAW["engine"]
    h = 1.0e-4 * alt_ft
    i = int(h)
    i = 4 if i >= 5 else i
    dh = h - i
    rm = 5.0 * mach
    m = int(rm)
    m = 4 if m >= 5 else m
    dm = rm - m
    cdh = 1.0 - dh

    def table(name):  # JSON layout values[mach][alt] = Fortran A(alt, mach)
        a = eng[name]["values"]
        s = a[m][i] * cdh + a[m][i + 1] * dh
        t = a[m + 1][i] * cdh + a[m + 1][i + 1] * dh
        return s + (t - s) * dm

    tmil = table("T_MIL")
    if pow_pct < 50.0:
        tidl = table("T_IDLE")
        return tidl + (tmil - tidl) * pow_pct * 0.02
    tmax = table("T_MAX")
    return tmil + (tmax - tmil) * (pow_pct - 50.0) * 0.02


def _ref_rtau(dp):
    if dp <= 25.0:
        return 1.0
    if dp >= 50.0:
        return 0.1
    return 1.9 - 0.036 * dp


def _ref_pdot(p3, p1):
    if p1 >= 50.0:
        if p3 >= 50.0:
            t, p2 = 5.0, p1
        else:
            p2 = 60.0
            t = _ref_rtau(p2 - p3)
    else:
        if p3 >= 50.0:
            t, p2 = 5.0, 40.0
        else:
            p2 = p1
            t = _ref_rtau(p2 - p3)
    return t * (p2 - p3)


def reference_f(x, u, xcg):
    """Subroutine F of Stevens & Lewis §3.5 in feet, slugs and degrees.

    Returns (xdot (13,), (udot, vdot, wdot) ft/s², thrust lbf, mach, qbar lbf/ft²).
    """
    a = RAW["aerodynamics"]
    mg = RAW["mass_geometry"]
    vt, alpha, beta, phi, theta, psi, p, q, r, _, _, alt, pw = (float(v) for v in x)
    thtl, el, ail, rdr = (float(v) for v in u)
    rm = mg["inverse_mass_RM_per_slug"]
    s_ref, b_ref, cbar = mg["wing_area_S_ft2"], mg["wing_span_b_ft"], mg["mean_aero_chord_cbar_ft"]
    xcgr, hx = mg["reference_cg_xcgr_fraction_cbar"], mg["engine_angular_momentum_hx_slug_ft2_s"]
    c1, c2, c3, c4, c5, c6, c7, c8, c9 = mg["inertia_constants_C1_to_C9"]["values"]
    # ADC (App. A.6)
    tfac = 1.0 - 0.703e-5 * alt
    temp = 390.0 if alt >= 35000.0 else 519.0 * tfac
    rho = 2.377e-3 * tfac**4.14
    mach = vt / math.sqrt(1.4 * 1716.3 * temp)
    qbar = 0.5 * rho * vt * vt
    # engine (App. A.7)
    cpow = 64.94 * thtl if thtl <= 0.77 else 217.38 * thtl - 117.38
    pow_dot = _ref_pdot(pw, cpow)
    thrust = _ref_thrust(pw, alt, mach)
    # aerodynamics (App. A.8)
    ad, bd = alpha / DEG, beta / DEG
    cxt = _ref_2d(a["CX"]["values"], ad, el / 12.0, -1, 1, 2)
    cyt = -0.02 * bd + 0.021 * (ail / 20.0) + 0.086 * (rdr / 30.0)
    czt = _ref_1d(a["CZ"]["values"], ad) * (1.0 - (bd / 57.3) ** 2) - 0.19 * (el / 25.0)
    cl0 = _fsign(1.0, bd) * _ref_2d(a["CL"]["values"], ad, 0.2 * abs(bd), 1, 5, 0)
    cn0 = _fsign(1.0, bd) * _ref_2d(a["CN"]["values"], ad, 0.2 * abs(bd), 1, 5, 0)

    def beta_table(name):
        return _ref_2d(a[name]["values"], ad, 0.1 * bd, -2, 2, 3)

    clt = cl0 + beta_table("DLDA") * (ail / 20.0) + beta_table("DLDR") * (rdr / 30.0)
    cmt = _ref_2d(a["CM"]["values"], ad, el / 12.0, -1, 1, 2)
    cnt = cn0 + beta_table("DNDA") * (ail / 20.0) + beta_table("DNDR") * (rdr / 30.0)
    d = [_ref_1d(a["damping"][k], ad) for k in ("CXq", "CYr", "CYp", "CZq", "Clr", "Clp", "Cmq", "Cnr", "Cnp")]
    tvt = 0.5 / vt
    b2v = b_ref * tvt
    cq = cbar * q * tvt
    cxt += cq * d[0]
    cyt += b2v * (d[1] * r + d[2] * p)
    czt += cq * d[3]
    clt += b2v * (d[4] * r + d[5] * p)
    cmt += cq * d[6] + czt * (xcgr - xcg)
    cnt += b2v * (d[7] * r + d[8] * p) - cyt * (xcgr - xcg) * cbar / b_ref
    # equations of motion
    cb = math.cos(beta)
    U, V, W = vt * math.cos(alpha) * cb, vt * math.sin(beta), vt * math.sin(alpha) * cb
    sth, cth, sph, cph = math.sin(theta), math.cos(theta), math.sin(phi), math.cos(phi)
    sps, cps = math.sin(psi), math.cos(psi)
    qs = qbar * s_ref
    udot = r * V - q * W - G_FT * sth + rm * (qs * cxt + thrust)
    vdot = p * W - r * U + G_FT * cth * sph + rm * qs * cyt
    wdot = q * U - p * V + G_FT * cth * cph + rm * qs * czt
    xd = np.zeros(13)
    xd[0] = (U * udot + V * vdot + W * wdot) / vt
    dum = U * U + W * W
    xd[1] = (U * wdot - W * udot) / dum
    xd[2] = (vt * vdot - V * xd[0]) * cb / dum
    xd[3] = p + (sth / cth) * (q * sph + r * cph)
    xd[4] = q * cph - r * sph
    xd[5] = (q * sph + r * cph) / cth
    roll, pitch, yaw = qs * b_ref * clt, qs * cbar * cmt, qs * b_ref * cnt
    xd[6] = (c2 * p + c1 * r + c4 * hx) * q + c3 * roll + c4 * yaw
    xd[7] = (c5 * p - c7 * hx) * r + c6 * (r * r - p * p) + c7 * pitch
    xd[8] = (c8 * p - c2 * r + c9 * hx) * q + c4 * roll + c9 * yaw
    t1, t2, t3 = sph * cps, cph * sth, sph * sps
    xd[9] = U * cth * cps + V * (t1 * sth - cph * sps) + W * (t2 * cps + t3)
    xd[10] = U * cth * sps + V * (t3 * sth + cph * cps) + W * (t2 * sps - t1)
    xd[11] = U * sth - V * sph * cth - W * cph * cth
    xd[12] = pow_dot
    return xd, np.array([udot, vdot, wdot]), thrust, mach, qbar


def _random_cases(n, seed):
    """Random states/controls over (and beyond) the data range: extrapolation in
    alpha (< -10, > 45 deg), |beta| > 30 deg, Mach > 1, altitude > 50 000 ft, and
    both sides of the 35 000 ft ADC switch and of the 50 % power boundary."""
    rng = np.random.default_rng(seed)
    xs = np.column_stack(
        [
            rng.uniform(250.0, 1300.0, n),
            rng.uniform(-20.0, 55.0, n) * DEG,
            rng.uniform(-40.0, 40.0, n) * DEG,
            rng.uniform(-3.0, 3.0, n),
            rng.uniform(-1.3, 1.3, n),
            rng.uniform(-3.0, 3.0, n),
            rng.uniform(-2.0, 2.0, n),
            rng.uniform(-1.0, 1.0, n),
            rng.uniform(-1.0, 1.0, n),
            rng.uniform(-1e4, 1e4, n),
            rng.uniform(-1e4, 1e4, n),
            rng.uniform(0.0, 60000.0, n),
            rng.uniform(0.0, 100.0, n),
        ]
    )
    us = np.column_stack(
        [
            rng.uniform(0.0, 1.0, n),
            rng.uniform(-25.0, 25.0, n),
            rng.uniform(-21.5, 21.5, n),
            rng.uniform(-30.0, 30.0, n),
        ]
    )
    xcg = rng.uniform(0.2, 0.45, n)
    return xs, us, xcg


def _si_state(x, u):
    """F16State/controls/gravity/altitude equivalent to a 13-state point (surfaces at u)."""
    vt, alpha, beta, phi, theta = x[0] * FT, x[1], x[2], x[3], x[4]
    vel = vt * np.array([math.cos(alpha) * math.cos(beta), math.sin(beta), math.sin(alpha) * math.cos(beta)])
    state = F16State(
        vel_b_mps=jnp.asarray(vel),
        omega_b_radps=jnp.asarray(x[6:9]),
        elevator_rad=jnp.asarray(u[1] * DEG),
        aileron_rad=jnp.asarray(u[2] * DEG),
        rudder_rad=jnp.asarray(u[3] * DEG),
        power_pct=jnp.asarray(x[12]),
    )
    controls = F16Controls(*(jnp.asarray(v) for v in (u[0], u[1] * DEG, u[2] * DEG, u[3] * DEG)))
    g = G_FT * FT
    gravity = jnp.asarray(
        g * np.array([-math.sin(theta), math.sin(phi) * math.cos(theta), math.cos(phi) * math.cos(theta)])
    )
    return state, controls, gravity, jnp.asarray(x[11] * FT)


# ---------------------------------------------------------------------------
# (i) published check case
# ---------------------------------------------------------------------------


def test_book_check_case_table_3_5_2_reproduced_to_printed_digits():
    xdot = np.asarray(stevens_lewis_state_derivative(CHECK_X, CHECK_U, 0.4))
    # printed to 7 significant digits: half a unit in the 7th digit is >= 5e-7 relative
    np.testing.assert_allclose(xdot, CHECK_XDOT, rtol=1e-6, atol=0.0)
    jitted = np.asarray(sl_jit(jnp.asarray(CHECK_X), jnp.asarray(CHECK_U), 0.4))
    np.testing.assert_allclose(jitted, xdot, rtol=1e-13)


def test_check_case_needs_book_inertia_constants_exact_ones_differ_by_2e_4():
    # The book code's rounded C1..C9 are what reproduce Table 3.5-2; constants
    # derived exactly from Jxx..Jxz change only pdot, qdot, rdot, by < 3e-4 relative.
    params = default_params(inertia="exact")
    exact = np.asarray(stevens_lewis_state_derivative(CHECK_X, CHECK_U, 0.4, params))
    rel = np.abs(exact / np.asarray(CHECK_XDOT) - 1.0)
    assert np.all(rel[[0, 1, 2, 3, 4, 5, 9, 10, 11, 12]] < 1e-6)
    assert np.all(rel[6:9] < 3e-4) and np.max(rel[6:9]) > 1e-5


def test_book_inertia_constants_agree_with_inertia_matrix_in_si():
    p_book = default_params(inertia="book")
    jxx, jyy, jzz, jxz = (float(v) for v in (p_book.Jxx_kgm2, p_book.Jyy_kgm2, p_book.Jzz_kgm2, p_book.Jxz_kgm2))
    c_exact = np.asarray(inertia_coefficients(jxx, jyy, jzz, jxz))
    np.testing.assert_allclose(np.asarray(p_book.inertia_C), c_exact, rtol=5e-3)
    # C3, C4, C9 form the inverse of the x-z block of the inertia matrix
    J_xz = np.array([[jxx, -jxz], [-jxz, jzz]])
    inv_block = [[c_exact[2], c_exact[3]], [c_exact[3], c_exact[8]]]
    np.testing.assert_allclose(np.linalg.inv(J_xz), inv_block, rtol=1e-12)
    assert c_exact[6] == pytest.approx(1.0 / jyy, rel=1e-15)
    # mass from RM = 1.57e-3 1/slug (App. A.1 / model code)
    assert float(p_book.mass_kg) == pytest.approx(14.59390293720636 / 1.57e-3, rel=1e-14)


# ---------------------------------------------------------------------------
# (ii) independent NumPy evaluation at random states
# ---------------------------------------------------------------------------


def test_thirteen_state_model_matches_independent_numpy_fortran_reference():
    xs, us, xcg = _random_cases(120, seed=1)
    batched = jax.vmap(lambda x, u, c: stevens_lewis_state_derivative(x, u, c))
    ours = np.asarray(batched(jnp.asarray(xs), jnp.asarray(us), jnp.asarray(xcg)))
    ref = np.array([reference_f(x, u, c)[0] for x, u, c in zip(xs, us, xcg)])
    scale = np.maximum(np.abs(ref), 1.0)
    np.testing.assert_array_less(np.abs(ours - ref) / scale, 1e-9)


def test_si_kernel_with_actuator_bypass_matches_numpy_reference():
    xs, us, xcg = _random_cases(40, seed=2)
    params = default_params()
    for x, u, c in zip(xs, us, xcg):
        state, controls, gravity, alt = _si_state(x, u)
        p = params._replace(xcg=jnp.asarray(c))
        d = deriv_jit(state, controls, gravity, alt, p, F16Config())
        out = outputs_jit(state, controls, gravity, alt, p, config=F16Config())
        xd, uvw_dot, thrust, mach, qbar = reference_f(x, u, c)
        np.testing.assert_allclose(np.asarray(d.vel_b_mps), uvw_dot * FT, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(np.asarray(d.omega_b_radps), xd[6:9], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(float(d.power_pct), xd[12], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(float(out.thrust_N), thrust * LBF, rtol=1e-11, atol=1e-8)
        np.testing.assert_allclose(float(out.mach), mach, rtol=1e-12)
        np.testing.assert_allclose(float(out.qbar_Pa), qbar * LBF / FT**2, rtol=1e-12)
        np.testing.assert_allclose(float(out.alpha_rad), x[1], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(float(out.beta_rad), x[2], rtol=1e-12, atol=1e-14)
        # surface positions equal to commands: actuators at rest
        np.testing.assert_allclose(
            [float(d.elevator_rad), float(d.aileron_rad), float(d.rudder_rad)], 0.0, atol=1e-12
        )


# ---------------------------------------------------------------------------
# Published trims: derivatives near zero
# ---------------------------------------------------------------------------

# 3rd ed. Table 3.6-2 (p. 193): VT ft/s, throttle, alpha deg, elevator deg (as printed)
TABLE_3_6_2 = [
    ("130", "0.816", "45.6", "20.1"), ("140", "0.736", "40.3", "-1.36"),
    ("150", "0.619", "34.6", "0.173"), ("170", "0.464", "27.2", "0.621"),
    ("200", "0.287", "19.7", "0.723"), ("260", "0.148", "11.6", "-0.09"),
    ("300", "0.122", "8.49", "-0.591"), ("350", "0.107", "5.87", "-0.539"),
    ("400", "0.108", "4.16", "-0.591"), ("440", "0.113", "3.19", "-0.671"),
    ("500", "0.137", "2.14", "-0.756"), ("540", "0.16", "1.63", "-0.798"),
    ("600", "0.2", "1.04", "-0.846"), ("640", "0.23", "0.742", "-0.871"),
    ("700", "0.282", "0.382", "-0.9"), ("800", "0.378", "-0.045", "-0.943"),
]  # fmt: skip


def _half_ulp(text):
    decimals = len(text.split(".")[1]) if "." in text else 0
    return 0.5 * 10.0**-decimals


def test_level_flight_trims_of_table_3_6_2_are_equilibria_within_printed_precision():
    params = default_params(0.35)

    def residual(z, vt):
        thtl, alpha_deg, el_deg = z[0], z[1], z[2]
        a = alpha_deg * DEG
        x = jnp.stack([vt, a, 0.0, 0.0, a, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, engine_command_pct(thtl, params)])
        xd = stevens_lewis_state_derivative(x, jnp.stack([thtl, el_deg, 0.0, 0.0]), 0.35, params)
        return jnp.stack([xd[0], xd[1], xd[7]]), xd

    def residual_and_jacobian(z, vt):
        return residual(z, vt), jax.jacfwd(lambda zz: residual(zz, vt)[0])(z)

    res_and_jac = jax.jit(jax.vmap(residual_and_jacobian))
    z = jnp.asarray([[float(t), float(a), float(e)] for _, t, a, e in TABLE_3_6_2])
    vts = jnp.asarray([float(v) for v, *_ in TABLE_3_6_2])
    (res, xd), jac = res_and_jac(z, vts)
    half = np.array([[_half_ulp(t), _half_ulp(a), _half_ulp(e)] for _, t, a, e in TABLE_3_6_2])
    # first-order bound of the effect of rounding the printed trim values
    bound = np.einsum("nij,nj->ni", np.abs(np.asarray(jac)), half)
    assert np.all(np.abs(np.asarray(res)) <= 1.25 * bound), (np.asarray(res), bound)
    # lateral-directional derivatives vanish by symmetry
    np.testing.assert_allclose(np.asarray(xd)[:, [2, 3, 5, 6, 8]], 0.0, atol=1e-14)


def test_coordinated_turn_trim_of_p_192_is_an_equilibrium():
    # 3rd ed. p. 192: VT = 502 ft/s, h = 0, turn rate 0.3 rad/s, x_cg = 0.35
    params = default_params(0.35)
    thtl = 0.8349601
    x = [502.0, 2.392628e-1, 5.061803e-4, 1.366289, 5.000808e-2, 2.340769e-1,
         -1.499617e-2, 2.933811e-1, 6.084932e-2, 0.0, 0.0, 0.0, float(engine_command_pct(thtl, params))]  # fmt: skip
    u = [thtl, -1.481766, 9.553108e-2, -4.118124e-1]
    xd = np.asarray(stevens_lewis_state_derivative(x, u, 0.35, params))
    # Rounding the 7 printed digits changes these derivatives by <= 1.6e-5 ft/s^2
    # (VT) and <= 3.3e-7 rad/s, rad/s^2 (angles, rates); the book's own trim
    # residual is not printed, so allow 2e-5 ft/s^2 and 1e-6.
    assert abs(xd[0]) < 2e-5
    assert np.all(np.abs(xd[[1, 2, 3, 4, 6, 7, 8]]) < 1e-6)
    assert xd[5] == pytest.approx(0.3, abs=1e-6)  # the turn rate
    assert xd[12] == 0.0  # POW at its commanded value
    # the same state with the c.g. 0.05 c-bar forward is far from equilibrium
    xd_fwd = np.asarray(stevens_lewis_state_derivative(x, u, 0.30, params))
    assert abs(xd_fwd[7]) > 0.1


def test_steady_level_flight_forces_balance_drag_lift_and_accelerometer_reading():
    # Table 3.6-2, 500 ft/s: thrust along the flight path balances drag and
    # lift balances weight, up to the (small) residual accelerations.
    params = default_params(0.35)
    vt_ft, thtl, alpha_deg, el = 500.0, 0.137, 2.14, -0.756
    a = alpha_deg * DEG
    pw = float(engine_command_pct(thtl, params))
    x = np.array([vt_ft, a, 0, 0, a, 0, 0, 0, 0, 0, 0, 0, pw])
    u = np.array([thtl, el, 0.0, 0.0])
    xd = np.asarray(stevens_lewis_state_derivative(x, u, 0.35, params))
    state, controls, gravity, alt = _si_state(x, u)
    out = outputs_jit(state, controls, gravity, alt, params, config=F16Config())
    m, g, vt = float(params.mass_kg), G_FT * FT, vt_ft * FT
    T = float(out.thrust_N)
    # along the airspeed vector: m dVT/dt = T cos(alpha) - D   (gamma = 0, beta = 0)
    assert float(out.drag_N) == pytest.approx(T * math.cos(a) - m * xd[0] * FT, rel=1e-10)
    # normal to it: m VT dalpha/dt = m g - L - T sin(alpha)    (q = 0)
    assert float(out.lift_N) == pytest.approx(m * g - T * math.sin(a) - m * vt * xd[1], rel=1e-10)
    assert float(out.side_force_N) == pytest.approx(0.0, abs=1e-9)
    fa = np.asarray(out.aero_force_b_N)
    assert np.linalg.norm(fa) == pytest.approx(math.hypot(float(out.drag_N), float(out.lift_N)), rel=1e-12)
    # an accelerometer in steady flight reads minus gravity; load factor ~ (0, 0, -1)
    np.testing.assert_allclose(np.asarray(out.specific_force_b_mps2), -np.asarray(gravity), atol=0.02)
    np.testing.assert_allclose(
        np.asarray(out.load_factor_b), np.asarray(out.specific_force_b_mps2) / STANDARD_GRAVITY_MPS2, rtol=1e-14
    )
    assert float(out.load_factor_b[2]) == pytest.approx(-math.cos(a) * g / STANDARD_GRAVITY_MPS2, abs=2e-3)


def test_wind_axis_forces_are_projections_on_the_airspeed_frame_in_sideslip():
    # wind frame built geometrically from the velocity vector: x_w = v/|v|,
    # z_w in the body x-z plane normal to x_w (towards +z_b), y_w = z_w x x_w
    params = default_params(0.4)
    xs, us, _ = _random_cases(8, seed=4)
    for x, u in zip(xs, us):
        state, controls, gravity, alt = _si_state(x, u)
        out = outputs_jit(state, controls, gravity, alt, params, config=F16Config())
        v = np.asarray(state.vel_b_mps)
        x_w = v / np.linalg.norm(v)
        z_w = np.cross(x_w, [0.0, 1.0, 0.0])
        z_w /= np.linalg.norm(z_w)
        y_w = np.cross(z_w, x_w)
        f = np.asarray(out.aero_force_b_N)
        assert float(out.drag_N) == pytest.approx(-f @ x_w, rel=1e-12, abs=1e-9)
        assert float(out.side_force_N) == pytest.approx(f @ y_w, rel=1e-12, abs=1e-9)
        assert float(out.lift_N) == pytest.approx(-f @ z_w, rel=1e-12, abs=1e-9)
        thrust_b = np.array([float(out.thrust_N), 0.0, 0.0])
        expected = (f + thrust_b) / float(params.mass_kg)
        np.testing.assert_allclose(np.asarray(out.specific_force_b_mps2), expected, rtol=1e-13)


# ---------------------------------------------------------------------------
# (iii) torque-free rigid body: conservation and independent integration
# ---------------------------------------------------------------------------


def test_rigid_body_without_aero_and_thrust_conserves_energy_and_angular_momentum():
    params = default_params(inertia="exact")
    cfg = F16Config(aero=False, thrust=False)
    zero = jnp.zeros(())
    controls = F16Controls(jnp.asarray(0.77), zero, zero, zero)
    gravity = jnp.zeros(3)
    vel0, omega0 = jnp.asarray([200.0, 10.0, -15.0]), jnp.asarray([0.6, -0.4, 0.9])
    y0 = F16State(vel0, omega0, zero, zero, zero, jnp.asarray(50.0))

    def fun(t, y, args):
        return f16_derivative(y, controls, gravity, jnp.asarray(1000.0), args, cfg)

    ts = jnp.linspace(0.0, 20.0, 401)
    ys = jax.jit(lambda p: solve(RK4(substeps=10), fun, ts, y0, p).ys)(params)
    J = np.array(
        [
            [float(params.Jxx_kgm2), 0.0, -float(params.Jxz_kgm2)],
            [0.0, float(params.Jyy_kgm2), 0.0],
            [-float(params.Jxz_kgm2), 0.0, float(params.Jzz_kgm2)],
        ]
    )
    h = np.array([float(params.engine_momentum_kgm2ps), 0.0, 0.0])
    v, w = np.asarray(ys.vel_b_mps), np.asarray(ys.omega_b_radps)
    m = float(params.mass_kg)
    energy = 0.5 * m * np.sum(v * v, axis=1) + 0.5 * np.einsum("ti,ij,tj->t", w, J, w)
    H = np.linalg.norm(w @ J.T + h, axis=1)
    assert np.max(np.abs(energy / energy[0] - 1.0)) < 1e-10
    assert np.max(np.abs(H / H[0] - 1.0)) < 1e-10
    assert np.max(np.abs(np.linalg.norm(v, axis=1) / np.linalg.norm(v[0]) - 1.0)) < 1e-10
    assert np.ptp(w[:, 0]) > 0.1  # the motion is far from a trivial spin

    # independent solution of J w' = -w x (J w + h), v' = -w x v with scipy
    def rhs(t, y):
        vv, ww = y[:3], y[3:]
        return np.concatenate([-np.cross(ww, vv), np.linalg.solve(J, -np.cross(ww, J @ ww + h))])

    z0 = np.concatenate([np.asarray(vel0), np.asarray(omega0)])
    sol = solve_ivp(rhs, (0.0, 20.0), z0, t_eval=np.asarray(ts), rtol=1e-12, atol=1e-12, method="DOP853")
    np.testing.assert_allclose(w, sol.y[3:].T, atol=1e-8)
    np.testing.assert_allclose(v, sol.y[:3].T, atol=1e-6)


# ---------------------------------------------------------------------------
# (iv) actuators and engine: step responses against first-order / PDOT theory
# ---------------------------------------------------------------------------


def _first_order_rate_limited(t, cmd, tau, rate):
    """Analytic response from 0 to a (position-limited) step cmd with rate limit."""
    c = abs(cmd)
    s = math.copysign(1.0, cmd)
    if c / tau <= rate:
        return cmd * (1.0 - np.exp(-t / tau))
    t1 = (c - rate * tau) / rate  # ramp ends when the linear demand falls to the rate limit
    return np.where(t < t1, s * rate * t, s * (c - rate * tau * np.exp(-(t - t1) / tau)))


def test_actuator_steps_follow_first_order_lag_rate_limit_and_position_limit():
    params = default_params()
    a = params.actuators
    # elevator 40 deg -> limited to 25, rate-limited; aileron 2 deg linear; rudder -50 -> -30, rate-limited
    cmd = jnp.asarray([40.0, 2.0, -50.0]) * DEG

    def fun(t, y, args):
        return actuator_rates_radps(y, cmd, args)

    ts = jnp.linspace(0.0, 0.8, 161)
    ys = np.asarray(jax.jit(lambda p: solve(RK4(substeps=40), fun, ts, jnp.zeros(3), p).ys)(params))
    tau = np.asarray(a.tau_s)
    assert tau == pytest.approx(0.0495)
    limit = np.asarray(a.limit_rad)
    rate = np.asarray(a.rate_limit_radps)
    t = np.asarray(ts)
    for k, c in enumerate(np.clip(np.asarray(cmd), -limit, limit)):
        expected = _first_order_rate_limited(t, float(c), float(tau[k]), float(rate[k]))
        np.testing.assert_allclose(ys[:, k], expected, atol=2e-7)
    # which regime each surface is in (so the test covers all three)
    assert 2.0 * DEG / tau[1] < rate[1] and 25.0 * DEG / tau[0] > rate[0] and 30.0 * DEG / tau[2] > rate[2]
    assert np.max(np.abs(ys)) <= 30.0 * DEG + 1e-12


def test_f16_derivative_wires_actuators_to_commands():
    params = default_params()
    state, controls, gravity, alt = _si_state(np.array(CHECK_X), np.array(CHECK_U))
    state = state._replace(
        elevator_rad=jnp.asarray(0.0), aileron_rad=jnp.asarray(0.0), rudder_rad=jnp.asarray(-29.9 * DEG)
    )
    controls = controls._replace(
        elevator_cmd_rad=jnp.asarray(1.0 * DEG), rudder_cmd_rad=jnp.asarray(-45.0 * DEG)
    )
    d = deriv_jit(state, controls, gravity, alt, params, F16Config())
    assert float(d.elevator_rad) == pytest.approx(1.0 * DEG / 0.0495, rel=1e-12)  # below the 60 deg/s limit
    assert float(d.aileron_rad) == pytest.approx(-80.0 * DEG, rel=1e-12)  # -15 deg step: rate limited
    assert float(d.rudder_rad) == pytest.approx(-0.1 * DEG / 0.0495, rel=1e-10)  # command limited to -30


def _power_response(throttle, pow0, t_end, n_out, substeps):
    params = default_params()

    def fun(t, y, args):
        return engine_power_rate_pctps(y, throttle, args)

    ts = jnp.linspace(0.0, t_end, n_out)
    ys = jax.jit(lambda p: solve(RK4(substeps=substeps), fun, ts, jnp.asarray(pow0), p).ys)(params)
    return np.asarray(ts), np.asarray(ys)


def _dry_error(t, e0):
    """Error e = P_target - POW of de/dt = -RTAU(e) e from e0 <= 50 (RTAU of App. A.7)."""
    a, b = 1.9, 0.036
    if e0 <= 25.0:
        return e0 * np.exp(-t)
    # 25 < e < 50: de/dt = -(a - b e) e, so ln(e / (a - b e)) = ln(e0 / (a - b e0)) - a t
    k0 = e0 / (a - b * e0)
    t25 = (math.log(k0) - math.log(25.0 / (a - b * 25.0))) / a
    kt = k0 * np.exp(-a * t)
    return np.where(t < t25, a * kt / (1.0 + b * kt), 25.0 * np.exp(-(t - t25)))


def test_engine_power_lag_small_and_large_dry_steps_match_pdot_theory():
    # small step: POW 0 -> 20 %: first order with RTAU = 1/s
    t, y = _power_response(20.0 / 64.94, 0.0, 8.0, 81, 100)
    np.testing.assert_allclose(y, 20.0 - _dry_error(t, 20.0), atol=1e-7)
    # large step: POW 0 -> 40 %: RTAU = 1.9 - 0.036 dP until dP = 25, then 1/s
    t, y = _power_response(40.0 / 64.94, 0.0, 8.0, 81, 100)
    np.testing.assert_allclose(y, 40.0 - _dry_error(t, 40.0), atol=1e-6)
    # TGEAR: 64.94 * 0.77 = 50.0038 below the break, 217.38 * 0.77 - 117.38 = 50.0026 above
    params = default_params()
    assert float(engine_command_pct(0.77, params)) == pytest.approx(50.0038, abs=1e-12)
    assert float(engine_command_pct(np.nextafter(0.77, 1.0), params)) == pytest.approx(50.0026, abs=1e-9)
    assert float(engine_command_pct(1.0, params)) == pytest.approx(100.0, abs=1e-12)


def test_engine_afterburner_light_and_cancel_follow_pdot_regions():
    # full throttle from idle: target 60 % (RTAU 0.1 while dP >= 50, ...) until
    # POW = 50, then the afterburner region: dPOW/dt = 5 (100 - POW)
    t, y = _power_response(1.0, 0.0, 12.0, 1201, 100)
    e_end_dry = 10.0  # POW = 50 when the error to the 60 % target is 10
    t_a = 10.0 * math.log(60.0 / 50.0)  # e: 60 -> 50 at rate 0.1
    e_dry = np.where(t < t_a, 60.0 * np.exp(-0.1 * t), _dry_error(np.maximum(t - t_a, 0.0), 50.0))
    a, b = 1.9, 0.036
    t_b = t_a + (math.log(50.0 / (a - 50.0 * b)) - math.log(25.0 / (a - 25.0 * b))) / a
    t_c = t_b + math.log(25.0 / e_end_dry)
    expected = np.where(t < t_c, 60.0 - e_dry, 100.0 - 50.0 * np.exp(-5.0 * (t - t_c)))
    # RK4 smears the jump of dPOW/dt at POW = 50 (10 -> 250 %/s) over one 1e-4 s step
    np.testing.assert_allclose(y, expected, atol=0.03)
    assert y[-1] == pytest.approx(100.0, abs=1e-6)
    # throttle cut from max: 5 (40 - POW) above 50 %, then first order to 0 at 1/s
    t, y = _power_response(0.0, 100.0, 6.0, 601, 100)
    t1 = math.log(6.0) / 5.0
    expected = np.where(t < t1, 40.0 + 60.0 * np.exp(-5.0 * t), 50.0 * np.exp(-(t - t1)))
    np.testing.assert_allclose(y, expected, atol=1e-4)


def test_engine_power_rate_matches_reference_pdot_on_a_grid():
    params = default_params()
    pw, th = np.meshgrid(np.linspace(0.0, 100.0, 41), np.linspace(0.0, 1.0, 41))
    ours = np.asarray(jax.vmap(lambda p, t: engine_power_rate_pctps(p, t, params))(pw.ravel(), th.ravel()))
    cmd = np.where(th.ravel() <= 0.77, 64.94 * th.ravel(), 217.38 * th.ravel() - 117.38)
    ref = np.array([_ref_pdot(p, c) for p, c in zip(pw.ravel(), cmd)])
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-10)


# ---------------------------------------------------------------------------
# Options: atmosphere, damping variant, input checks
# ---------------------------------------------------------------------------


def test_us1976_atmosphere_option_uses_jaxnav_atmosphere():
    params = default_params()
    state, controls, gravity, _ = _si_state(np.array(CHECK_X), np.array(CHECK_U))
    alt = jnp.asarray(6000.0)
    out = outputs_jit(state, controls, gravity, alt, params, config=F16Config(atmosphere="us1976"))
    vt = float(jnp.linalg.norm(state.vel_b_mps))
    assert float(out.qbar_Pa) == pytest.approx(0.5 * float(atmosphere.density_kgpm3(alt)) * vt**2, rel=1e-12)
    assert float(out.mach) == pytest.approx(vt / float(atmosphere.speed_of_sound_mps(alt)), rel=1e-12)
    adc = outputs_jit(state, controls, gravity, alt, params, config=F16Config())
    # the source's ADC is a close fit of the standard atmosphere in the troposphere
    assert float(adc.qbar_Pa) == pytest.approx(float(out.qbar_Pa), rel=0.02)
    assert float(adc.qbar_Pa) != float(out.qbar_Pa)


def test_morelli_damping_variant_changes_only_the_two_documented_entries():
    book, mor = default_params().aero, default_params(damping="morelli").aero
    for name in ("CXq", "CYr", "CZq", "Clr", "Clp", "Cnr", "Cnp"):
        np.testing.assert_array_equal(np.asarray(getattr(book, name)), np.asarray(getattr(mor, name)))
    diff_cyp = np.flatnonzero(np.asarray(book.CYp) != np.asarray(mor.CYp))
    diff_cmq = np.flatnonzero(np.asarray(book.Cmq) != np.asarray(mor.Cmq))
    assert list(np.asarray(book.alpha_deg)[diff_cyp]) == [45.0] and float(mor.CYp[11]) == -0.227
    assert list(np.asarray(book.alpha_deg)[diff_cmq]) == [-5.0] and float(mor.Cmq[1]) == -5.4


def test_bad_inputs_raise_value_errors_naming_the_argument():
    with pytest.raises(ValueError, match="atmosphere"):
        F16Config(atmosphere="isa")
    with pytest.raises(ValueError, match="inertia"):
        default_params(inertia="rounded")
    with pytest.raises(ValueError, match="damping"):
        default_params(damping="nasa")
    with pytest.raises(ValueError, match="x must have shape"):
        stevens_lewis_state_derivative(CHECK_X[:12], CHECK_U, 0.4)
    with pytest.raises(ValueError, match="u must have shape"):
        stevens_lewis_state_derivative(CHECK_X, CHECK_U + [0.0], 0.4)
    state, controls, gravity, alt = _si_state(np.array(CHECK_X), np.array(CHECK_U))
    with pytest.raises(ValueError, match="gravity_b_mps2"):
        f16_derivative(state, controls, gravity[:2], alt, default_params())
    with pytest.raises(ValueError, match="vel_b_mps"):
        f16_derivative(state._replace(vel_b_mps=jnp.zeros((2, 3))), controls, gravity, alt, default_params())
    with pytest.raises(ValueError, match="config"):
        f16_derivative(state, controls, gravity, alt, default_params(), "adc")


# ---------------------------------------------------------------------------
# (v) jit / vmap / grad
# ---------------------------------------------------------------------------


def test_gradient_wrt_table_entries_matches_central_differences():
    base = default_params(0.4)
    x, u = jnp.asarray(CHECK_X), jnp.asarray(CHECK_U)

    def qdot_of_cm(cm):
        return sl_jit(x, u, 0.4, base._replace(aero=base.aero._replace(CM=cm)))[7]

    def udot_of_tmax(tmax):
        p = base._replace(engine=base.engine._replace(thrust_max_N=tmax))
        state, controls, gravity, alt = _si_state(np.array(CHECK_X), np.array(CHECK_U))
        return f16_derivative(state, controls, gravity, alt, p).vel_b_mps[0]

    g_cm = np.asarray(jax.jit(jax.grad(qdot_of_cm))(base.aero.CM))
    # alpha = 28.6 deg lies between breakpoints 25 and 30 (rows 7, 8), elevator 20 between 12 and 24 (cols 3, 4)
    assert set(zip(*np.nonzero(g_cm))) == {(7, 3), (7, 4), (8, 3), (8, 4)}
    g_tmax = np.asarray(jax.jit(jax.grad(udot_of_tmax))(base.engine.thrust_max_N))
    for fn, table, g, idx, step in (
        (qdot_of_cm, base.aero.CM, g_cm, (8, 4), 1e-4),
        (qdot_of_cm, base.aero.CM, g_cm, (7, 3), 1e-4),
        (udot_of_tmax, base.engine.thrust_max_N, g_tmax, (2, 1), 10.0),
    ):
        e = jnp.zeros_like(table).at[idx].set(step)
        fd = (float(fn(table + e)) - float(fn(table - e))) / (2 * step)
        assert g[idx] == pytest.approx(fd, rel=1e-7)
        assert abs(fd) > 0.0


def test_gradient_wrt_xcg_matches_central_differences():
    x, u = jnp.asarray(CHECK_X), jnp.asarray(CHECK_U)
    jac = np.asarray(jax.jit(jax.jacfwd(lambda c: sl_jit(x, u, c)))(0.4))
    grad_r = float(jax.jit(jax.grad(lambda c: sl_jit(x, u, c)[8]))(0.4))
    h = 1e-5
    fd = (np.asarray(sl_jit(x, u, 0.4 + h)) - np.asarray(sl_jit(x, u, 0.4 - h))) / (2 * h)
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-9)
    assert grad_r == pytest.approx(fd[8], rel=1e-6)
    assert abs(fd[7]) > 1.0 and abs(fd[8]) > 1e-3  # c.g. moves pitch and yaw moments
    np.testing.assert_array_equal(jac[[0, 1, 2, 3, 4, 5, 9, 10, 11, 12]], 0.0)


def test_vmap_equals_loop_and_jit_equals_eager():
    xs, us, xcg = _random_cases(6, seed=3)
    batched = np.asarray(sl_vmap(jnp.asarray(xs), jnp.asarray(us), 0.3))
    looped = np.array([np.asarray(sl_jit(jnp.asarray(x), jnp.asarray(u), 0.3)) for x, u in zip(xs, us)])
    np.testing.assert_allclose(batched, looped, rtol=1e-13, atol=1e-13)
    eager = np.asarray(stevens_lewis_state_derivative(xs[0], us[0], 0.3))
    np.testing.assert_allclose(looped[0], eager, rtol=1e-13, atol=1e-13)

    params = default_params()
    states = [_si_state(x, u) for x, u in zip(xs, us)]
    stack = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *states)
    vm = jax.jit(jax.vmap(lambda s, c, g, h: f16_derivative(s, c, g, h, params)))(*stack)
    for k, (s, c, g, h) in enumerate(states):
        one = deriv_jit(s, c, g, h, params, F16Config())
        for a, b in zip(jax.tree_util.tree_leaves(vm), jax.tree_util.tree_leaves(one)):
            np.testing.assert_allclose(np.asarray(a)[k], np.asarray(b), rtol=1e-13, atol=1e-13)


def test_new_parameter_values_do_not_recompile():
    f = jax.jit(lambda p: stevens_lewis_state_derivative(jnp.asarray(CHECK_X), jnp.asarray(CHECK_U), 0.4, p))
    a = f(default_params(0.4))
    b = f(default_params(0.3)._replace(mass_kg=jnp.asarray(9000.0, dtype=jnp.float64)))
    assert f._cache_size() == 1
    assert not np.allclose(np.asarray(a), np.asarray(b))
