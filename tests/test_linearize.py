"""Tests of jaxnav.aircraft.linearize: Jacobians, modes, singular values, coupling table.

Published values used:
* Stevens, Lewis & Johnson, *Aircraft Control and Simulation*, 3rd ed. 2015,
  F-16 trimmed in level flight at 502 ft/s, sea level, x_cg = 0.3: the
  lateral-directional A matrix of Example 3.8-1 (states beta, phi, p, r) and
  its eigenvalues (Dutch roll -0.4399 +/- 3.220j, spiral -0.0128, roll
  -3.601), and the longitudinal eigenvalues of §3.7 with states
  (VT, alpha, theta, q, POW) (short period -1.2039 +/- 1.4922j, phugoid
  -0.0087 +/- 0.0739j); as transcribed in the test suite of the archimedes
  F-16 example (PineTreeLabs/archimedes, tests of its stability module).
* MIL-F-8785C (Flying Qualities of Piloted Airplanes, 1980), Class IV,
  Level 1 bounds used as "plausible fighter values": short-period damping
  0.35 <= zeta <= 1.30 (§3.2.2.1.2, Category A), roll-mode time constant
  <= 1.0 s (§3.3.1.2), Dutch roll zeta >= 0.08, omega_n >= 0.4 rad/s
  (§3.3.1.1, Category B), spiral time to double >= 12 s (§3.3.1.3).
* Thesis §4.1: input/output coupling table (which scaled input reaches which
  accelerometer/gyro) at 1000 m / 300 m/s.
"""

from __future__ import annotations

import importlib.util
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxnav.aircraft import SOURCE_GRAVITY_MPS2, default_params, stevens_lewis_state_derivative
from jaxnav.aircraft.linearize import (
    DEFAULT_F16_STATES,
    THESIS_OUTPUTS,
    THESIS_STATES,
    coupling_table,
    f16_input_scales,
    frequency_response,
    linearize,
    linearize_f16,
    modes,
    scale_inputs,
    sigma,
)
from jaxnav.aircraft.trim import trim_level

FT = 0.3048
DEG = math.pi / 180.0
G_BOOK = SOURCE_GRAVITY_MPS2
BOOK_STATES = ("VT", "alpha", "beta", "phi", "theta", "psi", "P", "Q", "R", "north", "east", "alt", "power")

lin_jit = jax.jit(linearize_f16, static_argnames=("states", "inputs", "outputs", "config"))

_TRIMS = {}


def _book_trim(xcg):
    """Level trim at 502 ft/s, sea level (the book's linearisation point)."""
    if xcg not in _TRIMS:
        params = default_params(xcg)
        _TRIMS[xcg] = (trim_level(502.0 * FT, 0.0, params, g_mps2=G_BOOK), params)
    return _TRIMS[xcg]


def _block(ss, names):
    idx = [ss.state_names.index(n) for n in names]
    return np.asarray(ss.A)[np.ix_(idx, idx)]


def _by_name(mode_list, name):
    return [m for m in mode_list if m.name == name]


# ---------------------------------------------------------------------------
# Jacobians
# ---------------------------------------------------------------------------


def test_generic_linearize_matches_analytic_jacobians_for_pytree_state():
    # damped pendulum with torque input: theta' = w, w' = -a sin(theta) - c w + b u0 u1
    a, c, b = 9.0, 0.3, 2.0

    def f(x, u):
        return {"theta": x["w"], "w": -a * jnp.sin(x["theta"]) - c * x["w"] + b * u[0] * u[1]}

    def h(x, u):
        return jnp.stack([x["theta"] ** 2, x["w"] + u[1]])

    x0 = {"theta": jnp.asarray(0.4), "w": jnp.asarray(-0.2)}
    u0 = jnp.asarray([1.5, -0.5])
    ss = linearize(f, x0, u0, h)
    # ravel_pytree orders dict leaves by key: (theta, w)
    np.testing.assert_allclose(np.asarray(ss.A), [[0.0, 1.0], [-a * math.cos(0.4), -c]], rtol=1e-15)
    np.testing.assert_allclose(np.asarray(ss.B), [[0.0, 0.0], [b * -0.5, b * 1.5]], rtol=1e-15)
    np.testing.assert_allclose(np.asarray(ss.C), [[0.8, 0.0], [0.0, 1.0]], rtol=1e-15)
    np.testing.assert_allclose(np.asarray(ss.D), [[0.0, 0.0], [0.0, 1.0]], rtol=1e-15)
    np.testing.assert_allclose(np.asarray(ss.xdot0), [-0.2, -a * math.sin(0.4) + 0.06 - 1.5], rtol=1e-15)
    assert linearize(f, x0, u0).C.shape == (0, 2)


def test_f16_a_and_b_match_central_differences_of_the_books_13_state_model():
    # independent path: the book's 13-state function (ft, deg) differenced numerically
    res, params = _book_trim(0.3)
    ss = lin_jit(res, params, states=BOOK_STATES, g_mps2=G_BOOK)
    np.testing.assert_allclose(np.asarray(ss.xdot0)[[0, 1, 2, 6, 7, 8]], 0.0, atol=1e-12)
    scale_x = np.array([FT, 1, 1, 1, 1, 1, 1, 1, 1, FT, FT, FT, 1.0])  # SI = scale * book
    scale_u = np.array([1.0, DEG, DEG, DEG])
    x_book = np.asarray(ss.x0) / scale_x
    u_book = np.asarray(ss.u0) / scale_u
    f = jax.jit(lambda x, u: stevens_lewis_state_derivative(x, u, 0.3, params))

    def fd(fun, z, steps):
        cols = []
        for k, hk in enumerate(steps):
            e = np.zeros_like(z)
            e[k] = hk
            cols.append((np.asarray(fun(z + e)) - np.asarray(fun(z - e))) / (2 * hk))
        return np.stack(cols, axis=1)

    hx = np.array([1e-3, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1.0, 1.0, 1e-2, 1e-4])
    A_book = fd(lambda x: f(jnp.asarray(x), jnp.asarray(u_book)), x_book, hx)
    B_book = fd(lambda u: f(jnp.asarray(x_book), jnp.asarray(u)), u_book, [1e-6, 1e-5, 1e-5, 1e-5])
    A_si = scale_x[:, None] * A_book / scale_x[None, :]
    B_si = scale_x[:, None] * B_book / scale_u[None, :]
    A, B = np.asarray(ss.A), np.asarray(ss.B)
    np.testing.assert_allclose(A, A_si, rtol=1e-6, atol=1e-9 * np.max(np.abs(A)))
    np.testing.assert_allclose(B, B_si, rtol=1e-6, atol=1e-9 * np.max(np.abs(B)))
    assert np.count_nonzero(np.abs(A) > 1e-6) > 30  # a non-trivial matrix


# ---------------------------------------------------------------------------
# Published linear models and modes
# ---------------------------------------------------------------------------


def test_lateral_and_longitudinal_models_match_the_books_502_ft_s_example():
    res, params = _book_trim(0.3)
    ss = lin_jit(res, params, states=DEFAULT_F16_STATES, g_mps2=G_BOOK)
    # Example 3.8-1: rows/cols (beta, phi, p, r); printed to 5 digits. The book's
    # own trim differs from ours in the last digits (see test_trim), so 1e-4.
    A_lat_book = np.array([
        [-0.32200, 0.064032, 0.038904, -0.99156],
        [0.0, 0.0, 1.0, 0.039385],
        [-30.919, 0.0, -3.6730, 0.67425],
        [9.4724, 0.0, -0.026358, -0.49849],
    ])  # fmt: skip
    A_lat = _block(ss, ("beta", "phi", "P", "R"))
    np.testing.assert_allclose(A_lat, A_lat_book, rtol=1e-4, atol=1e-12)

    def close_to_printed(value, printed, digits_after_point):
        # within one unit of the last printed digit
        return abs(value - printed) <= 10.0**-digits_after_point

    lam = np.linalg.eigvals(A_lat)
    dutch = lam[np.argmax(lam.imag)]
    assert close_to_printed(dutch.real, -0.4399, 4) and close_to_printed(dutch.imag, 3.220, 3)
    real = np.sort(lam[np.abs(lam.imag) < 1e-12].real)
    assert close_to_printed(real[0], -3.601, 3) and close_to_printed(real[1], -0.0128, 4)
    lam = np.linalg.eigvals(_block(ss, ("VT", "alpha", "theta", "Q", "power")))
    sp = lam[np.argmax(lam.imag)]
    ph = lam[np.argmin(np.where(lam.imag > 0, lam.imag, np.inf))]
    assert close_to_printed(sp.real, -1.2039, 4) and close_to_printed(sp.imag, 1.4922, 4)
    assert close_to_printed(ph.real, -0.0087, 4) and close_to_printed(ph.imag, 0.0739, 4)
    # the mode identification finds the same modes in the full 11-state model
    found = modes(ss.A, ss.state_names)
    (m_sp,) = _by_name(found, "short_period")
    (m_dr,) = _by_name(found, "dutch_roll")
    (m_roll,) = _by_name(found, "roll")
    (m_sp_ph,) = _by_name(found, "phugoid")
    assert m_sp.eigenvalue == pytest.approx(sp, abs=2e-3)
    assert m_dr.eigenvalue == pytest.approx(dutch, abs=1e-3)
    assert m_roll.eigenvalue.real == pytest.approx(real[0], abs=1e-3)
    assert 60.0 < m_sp_ph.period_s < 100.0  # 2 pi / 0.0739 = 85 s; altitude coupling shifts it
    # plausible fighter values (MIL-F-8785C, Class IV, Level 1)
    assert 0.35 <= m_sp.zeta <= 1.30
    assert 0.0 < m_roll.time_constant_s <= 1.0
    assert m_dr.zeta >= 0.08 and m_dr.wn_radps >= 0.4


def test_modes_at_the_books_trim_point_xcg_035_are_plausible():
    res, params = _book_trim(0.35)
    ss = lin_jit(res, params, states=DEFAULT_F16_STATES, g_mps2=G_BOOK)
    found = modes(ss.A, ss.state_names)
    # every eigenvalue is reported once (pairs by their Im > 0 member)
    lam = np.linalg.eigvals(np.asarray(ss.A))
    listed = np.array([m.eigenvalue for m in found])
    full = np.concatenate([listed, np.conj(listed[listed.imag > 0])])
    np.testing.assert_allclose(np.sort_complex(full), np.sort_complex(lam), atol=1e-12)
    (dr,) = _by_name(found, "dutch_roll")
    (roll,) = _by_name(found, "roll")
    (spiral,) = _by_name(found, "spiral")
    (ph,) = _by_name(found, "phugoid")
    assert 0.08 <= dr.zeta < 0.3 and 1.0 < dr.wn_radps < 6.0  # lightly damped
    assert 0.0 < roll.time_constant_s < 1.0
    assert abs(spiral.time_constant_s) * math.log(2.0) > 12.0
    assert 20.0 < ph.period_s < 120.0  # tens of seconds
    assert dr.participation["beta"] + dr.participation["R"] > 0.8
    assert roll.participation["P"] > 0.8 and spiral.participation["phi"] > 0.8
    # at x_cg = 0.35 c-bar the short period is no longer oscillatory: its
    # alpha/Q mode is real (fast pitch subsidence)
    sp = _by_name(found, "short_period")
    assert sp and all(abs(m.eigenvalue.imag) < 1e-12 for m in sp)
    assert sp[0].participation["alpha"] + sp[0].participation["Q"] > 0.9


def test_moving_the_cg_aft_reduces_pitch_stiffness_by_cz_alpha_times_the_shift():
    # dQdot/dalpha changes by qbar S cbar / Jyy * (-dCZ/dalpha) * (0.35 - 0.30)
    # (Cm = ... + CZ (xcgr - xcg), App. A.8); CZ0 slope between the 0 and 5 deg
    # breakpoints of the data table, per radian.
    res30, p30 = _book_trim(0.3)
    res35, p35 = _book_trim(0.35)
    a30 = _block(lin_jit(res30, p30, states=DEFAULT_F16_STATES, g_mps2=G_BOOK), ("alpha", "Q"))[1, 0]
    a35 = _block(lin_jit(res35, p35, states=DEFAULT_F16_STATES, g_mps2=G_BOOK), ("alpha", "Q"))[1, 0]
    cz = np.asarray(p30.aero.CZ)
    cz_alpha = (cz[3] - cz[2]) / (5.0 * DEG)  # alpha_deg[2] = 0, alpha_deg[3] = 5
    qbar = 0.5 * float(p30.air.rho0_kgpm3) * (502.0 * FT) ** 2  # ADC sea-level density
    jyy = 1.0 / float(p30.inertia_C[6])
    expected = qbar * float(p30.wing_area_m2) * float(p30.chord_m) / jyy * (-cz_alpha) * 0.05
    assert a35 - a30 == pytest.approx(expected, rel=0.03)
    assert a30 < 0.0 < a35  # statically stable at 0.30, pitch-unstable stiffness at 0.35


# ---------------------------------------------------------------------------
# Frequency response and coupling (thesis §4.1)
# ---------------------------------------------------------------------------


def _thesis_model(vt, alt):
    params = default_params(0.35)
    res = trim_level(vt, alt, params)
    ss = lin_jit(res, params, states=THESIS_STATES, outputs=THESIS_OUTPUTS)
    return scale_inputs(ss, f16_input_scales(params, ss.input_names)), ss


def test_sigma_equals_numpy_svd_of_the_transfer_matrix():
    ss, raw = _thesis_model(300.0, 1000.0)
    A, B, C, D = (np.asarray(m) for m in (ss.A, ss.B, ss.C, ss.D))
    w = 1.3
    G = C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) + D
    np.testing.assert_allclose(np.asarray(frequency_response(A, B, C, D, jnp.asarray([w])))[0], G, rtol=1e-12)
    sv = np.asarray(sigma(ss.A, ss.B, ss.C, ss.D, jnp.asarray([0.1, w, 10.0])))
    np.testing.assert_allclose(sv[1], np.linalg.svd(G, compute_uv=False), rtol=1e-12)
    assert sv.shape == (3, 4) and np.all(np.diff(sv, axis=1) <= 0.0)
    # scaling: a full-range input column is the per-unit column times the range
    # (throttle 1; elevator, aileron, rudder 25, 21.5, 30 deg, App. A.4)
    ranges = np.array([1.0, 25.0 * DEG, 21.5 * DEG, 30.0 * DEG])
    np.testing.assert_allclose(np.asarray(ss.B), np.asarray(raw.B) * ranges, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(ss.D), np.asarray(raw.D) * ranges, rtol=1e-14, atol=0)


def test_coupling_table_reproduces_the_thesis_crosses_at_point_1():
    # thesis §4.1 table at 1000 m / 300 m/s (columns reconstructed from its
    # per-row counts and text: longitudinal thrust/elevator, lateral
    # aileron/rudder cross-coupled)
    thesis = {
        "accel_x": {"throttle", "elevator"}, "accel_y": {"aileron", "rudder"},
        "accel_z": {"elevator"}, "gyro_p": {"aileron", "rudder"},
        "gyro_q": {"elevator"}, "gyro_r": {"aileron", "rudder"},
    }  # fmt: skip
    omega = jnp.logspace(-2.0, 2.0, 80)
    table = coupling_table(_thesis_model(300.0, 1000.0)[0], omega)
    for i, out in enumerate(table.output_names):
        got = {inp for j, inp in enumerate(table.input_names) if table.coupled[i, j]}
        assert got == thesis[out], (out, table.format())
    # symmetric flight: longitudinal and lateral blocks decouple by orders of
    # magnitude, at both thesis points (at 15 km the afterburner thrust also
    # reaches accel_z and gyro_q: not in the thesis' point-1 table)
    table2 = coupling_table(_thesis_model(200.0, 15000.0)[0], omega)
    for t in (table, table2):
        lat_rows = [t.output_names.index(n) for n in ("accel_y", "gyro_p", "gyro_r")]
        lon_rows = [t.output_names.index(n) for n in ("accel_x", "accel_z", "gyro_q")]
        lon_cols = [t.input_names.index(n) for n in ("throttle", "elevator")]
        lat_cols = [t.input_names.index(n) for n in ("aileron", "rudder")]
        assert np.max(t.normalized[np.ix_(lat_rows, lon_cols)]) < 1e-2
        assert np.max(t.normalized[np.ix_(lon_rows, lat_cols)]) < 1e-2


def test_bad_names_raise_value_errors():
    res, params = _book_trim(0.35)
    with pytest.raises(ValueError, match="states has unknown name"):
        linearize_f16(res, params, states=("VT", "speed"))
    with pytest.raises(ValueError, match="repeated"):
        linearize_f16(res, params, inputs=("throttle", "throttle"))
    with pytest.raises(ValueError, match="outputs must be a tuple"):
        linearize_f16(res, params, outputs="nz")
    with pytest.raises(ValueError, match="names must have"):
        modes(np.eye(3), ("a", "b"))


def test_trim_linearize_script_runs_and_writes_sigma_plots(tmp_path, capsys):
    path = pathlib.Path(__file__).resolve().parents[1] / "notebooks" / "f16_trim_linearize.py"
    spec = importlib.util.spec_from_file_location("f16_trim_linearize", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    results = module.main(["--out", str(tmp_path), "--n-freq", "6"])
    out = capsys.readouterr().out
    assert len(results["figures"]) == 2
    for fig in results["figures"]:
        assert pathlib.Path(fig).stat().st_size > 1000
    assert "dutch_roll" in out and "same crosses as the thesis' table: True" in out
