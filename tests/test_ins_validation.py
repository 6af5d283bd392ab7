"""Navigational validation of the strapdown INS, thesis §6.2, as tests.

Each run compares an INS driven by erroneous sensors (or started with an
initial error) with an INS driven by perfect sensors along the same
trajectory (thesis §6.2: "the simulator is run with the assumed errors and the
results are compared"); the error curve is ``nav_errors(ins_erroneous,
ins_perfect)`` and its Euler-angle differences. The references are the
analytic curves of :mod:`jaxnav.nav.validation` and the linear error model of
:mod:`jaxnav.nav.error_model` — neither uses the nonlinear runs. Every
comparison is the peak-normalised deviation max|sim − ref| / max|ref|
(:func:`jaxnav.nav.validation.peak_normalised_deviation`); the bound is
stated in each test.

Set-up (thesis §6.2.1–§6.2.2): level flight due east along the equator at
200 m/s and 1000 m (the thesis does not state its speed), 5000 s, IMU samples
from :func:`jaxnav.nav.trajectory.generate`, sensor errors from
:func:`jaxnav.nav.imu.imu_measure`, the INS :func:`jaxnav.nav.strapdown.run_ins_baro`
(a jitted ``lax.scan``; RK4), all cases in one ``vmap``.

Vertical channel: the unaided vertical channel diverges (time constant
≈ 570 s, so over 5000 s by a factor e^8.8); the thesis' analytic curves
assume constant height, and the thesis' own INS has "a stabilising filter with
true altitude input" (thesis §6.2). So both INSes here run the third-order
baro-inertial loop (:func:`jaxnav.nav.strapdown.baro_gains`, τ = 30 s) fed
with the true altitude (a perfect barometer); the linear model of the
30-minute comparison carries the same loop
(:func:`jaxnav.nav.validation.baro_loop_error_dynamics`).
``test_vertical_channel_is_held_by_the_perfect_baro_loop`` checks that the
altitude error stays below 2 cm.

Step: dt = 0.1 s for the 5000 s runs (Schuler-scale dynamics; RK4). Against
dt = 0.05 s the error curves of all the cases below agree to 1e-8 of their
peaks, so dt is not a factor in any bound. The attitude-change
runs (thesis §6.2.3) use the thesis' 0.01 s.

Where the thesis' simplified formulas and the INS differ, the difference is
measured and explained: along track the Schuler loop sees the vertical
specific force f = g − (2W_e + V/R)V (0.36 % below g at 200 m/s east), which
shifts the phase by 0.18 % of ω_s t (about 1.2 % of the peaks at 5000 s);
across track the loop runs on the meridian radius R_N, 0.7 % shorter than R_E
at the equator, which the thesis' single R0 ignores.

The equality of the jacfwd linearisation and the published error equations
is tested in ``tests/test_error_model.py``
(``test_jacfwd_linearisation_equals_published_error_equations``) and not
repeated here.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

from jaxnav.math import earth, rotations
from jaxnav.nav import error_model as em
from jaxnav.nav import imu
from jaxnav.nav import strapdown as sd
from jaxnav.nav import trajectory as tr
from jaxnav.nav import validation as va

f64 = jnp.float64

DT_S = 0.1
T_END_S = 5000.0
LOG_S = 10.0
DECIMATE = int(round(LOG_S / DT_S))
T_LOG = np.arange(int(round(T_END_S / LOG_S)) + 1) * LOG_S
SPEED_MPS = 200.0
ALT_M = 1000.0
BARO_GAINS = sd.baro_gains(30.0)

EQUATOR_EAST = tr.KinematicState(f64(0.0), f64(0.0), f64(ALT_M), f64(SPEED_MPS), f64(np.pi / 2), f64(0.0), f64(0.0))
# a mid-latitude rhumb line for the linear-model check (F varies slowly along it)
MIDLAT_NE = tr.KinematicState(
    f64(np.deg2rad(45.0)), f64(np.deg2rad(10.0)), f64(3000.0), f64(SPEED_MPS), f64(np.pi / 4), f64(0.0), f64(0.0)
)

# thesis §6.2 error sizes (Figs 6.5–6.10)
ACCEL_BIAS_MPS2 = 1e-4
GYRO_BIAS_RADPS = 1e-8
PITCH0_RAD = 1e-4

# navigation-grade initial errors of the linear-model check: δp_NED [m], δv_NED [m/s], ψ [rad]
MIX_DX0 = np.array([10.0, -8.0, 3.0, 0.05, -0.03, 0.02, 3e-5, -2e-5, 5e-4])


def _thesis_errors(accel_bias=(0.0, 0.0, 0.0), gyro_bias=(0.0, 0.0, 0.0), gyro_scale=(0.0, 0.0, 0.0)):
    """Deterministic single-error IMU (thesis preset without its all-axis means, then the given ones)."""
    z = np.zeros(3)
    spec = imu.PRESETS["thesis"]._replace(
        accel_bias_mps2=imu.MeanStd(np.asarray(accel_bias, np.float64), z),
        gyro_bias_radps=imu.MeanStd(np.asarray(gyro_bias, np.float64), z),
        gyro_scale_factor=imu.MeanStd(np.asarray(gyro_scale, np.float64), z),
    )
    return imu.draw_imu_errors(jax.random.key(0), spec)


def _navigation_grade_errors():
    """Turn-on misalignment, scale factor and bias drawn from the navigation preset; no noise or drift."""
    z = np.zeros(3)
    spec = imu.PRESETS["navigation"]._replace(
        accel_noise_density_mps2_rthz=z, gyro_noise_density_radps_rthz=z, accel_gm_std_mps2=z, gyro_gm_std_radps=z,
        accel_rw_density_mps3_rthz=z, gyro_rw_density_radps2_rthz=z,
    )
    return imu.draw_imu_errors(jax.random.key(7), spec)


def _stack(trees):
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *trees)


def _measure(f_seq, w_seq, errors):
    """IMU samples through :func:`jaxnav.nav.imu.imu_measure` (noise-free errors: the state stays zero)."""
    state = imu.ImuNoiseState(*(jnp.zeros(3, f64) for _ in range(4)))
    key = jax.random.key(1)
    ks = jnp.arange(f_seq.shape[0])
    f, w, _ = jax.vmap(lambda fk, wk, k: imu.imu_measure(fk, wk, errors, key, k, DT_S, state))(f_seq, w_seq, ks)
    return f, w


def _run_baro_case(nav0, f_seq, w_seq, baro_seq, errors):
    f, w = _measure(f_seq, w_seq, errors)
    navs, _ = sd.run_ins_baro(nav0, sd.BaroLoopState(f64(0.0)), f, w, baro_seq, BARO_GAINS, DT_S, decimate=DECIMATE)
    return navs


_generate_straight = jax.jit(jax.vmap(lambda s: tr.generate(s, tr.straight(T_END_S), DT_S)))
_run_baro_cases = jax.jit(jax.vmap(_run_baro_case))


def _at(tree, i):
    return jax.tree_util.tree_map(lambda a: a[i], tree)


def _euler_errors(navs_est, navs_ref):
    """Euler-angle differences (roll, pitch, yaw) estimate − reference [rad], yaw wrapped."""
    e = jax.vmap(rotations.dcm_to_euler)(navs_est.C_bl)
    r = jax.vmap(rotations.dcm_to_euler)(navs_ref.C_bl)
    return np.stack([np.asarray(e.roll_rad - r.roll_rad), np.asarray(e.pitch_rad - r.pitch_rad),
                     np.asarray(earth.wrap_angle_rad(e.yaw_rad - r.yaw_rad))], axis=-1)


def _errors(navs_est, navs_ref):
    e = jax.vmap(sd.nav_errors)(navs_est, navs_ref)
    return {
        "pos": np.asarray(e.pos_ned_m), "vel": np.asarray(e.vel_ned_mps), "psi": np.asarray(e.psi_rad),
        "euler": _euler_errors(navs_est, navs_ref), "alt": np.asarray(navs_est.alt_m - navs_ref.alt_m),
    }


# case name -> (trajectory index, IMU errors, initial pitch error [rad])
_CASES = {
    "equator_perfect": (0, _thesis_errors(), 0.0),
    "accel_x_bias": (0, _thesis_errors(accel_bias=(ACCEL_BIAS_MPS2, 0.0, 0.0)), 0.0),
    "initial_pitch": (0, _thesis_errors(), PITCH0_RAD),
    "gyro_y_bias": (0, _thesis_errors(gyro_bias=(0.0, GYRO_BIAS_RADPS, 0.0)), 0.0),
    "gyro_x_bias": (0, _thesis_errors(gyro_bias=(GYRO_BIAS_RADPS, 0.0, 0.0)), 0.0),
    "gyro_z_bias": (0, _thesis_errors(gyro_bias=(0.0, 0.0, GYRO_BIAS_RADPS)), 0.0),
    "accel_y_bias": (0, _thesis_errors(accel_bias=(0.0, ACCEL_BIAS_MPS2, 0.0)), 0.0),
    "midlat_perfect": (1, _thesis_errors(), 0.0),
    "midlat_mix": (1, _navigation_grade_errors(), 0.0),
}
_REFERENCE = {0: "equator_perfect", 1: "midlat_perfect"}


@pytest.fixture(scope="module")
def straight_runs():
    """All 5000 s cases in one vmapped call; errors against the perfect-sensor INS of the same trajectory."""
    trajs = _generate_straight(_stack([EQUATOR_EAST, MIDLAT_NE]))
    navs0, f_seqs, w_seqs, baro_seqs, errs = [], [], [], [], []
    for name, (i, errors, pitch0) in _CASES.items():
        true0 = _at(trajs.nav, (i, 0))
        if name == "initial_pitch":
            ypr = rotations.dcm_to_euler(true0.C_bl)
            nav0 = true0._replace(C_bl=rotations.euler_to_dcm(ypr.yaw_rad, ypr.pitch_rad + pitch0, ypr.roll_rad))
        elif name == "midlat_mix":
            nav0 = _perturb(true0, MIX_DX0)
        else:
            nav0 = true0
        navs0.append(nav0)
        f_seqs.append(trajs.f_b_mps2[i])
        w_seqs.append(trajs.omega_ib_b_radps[i])
        baro_seqs.append(trajs.nav.alt_m[i, :-1])
        errs.append(errors)
    out = _run_baro_cases(_stack(navs0), jnp.stack(f_seqs), jnp.stack(w_seqs), jnp.stack(baro_seqs), _stack(errs))
    names = list(_CASES)
    res = {}
    for k, name in enumerate(names):
        ref = names.index(_REFERENCE[_CASES[name][0]])
        res[name] = _errors(_at(out, k), _at(out, ref))
    res["_trajs"] = trajs
    res["_ins_perfect_vs_truth"] = _errors(_at(out, 0), jax.tree_util.tree_map(lambda a: a[0, ::DECIMATE], trajs.nav))
    return res


def _perturb(nav, dx):
    """The state with error ``dx`` (δp_NED, δv_NED, ψ) relative to ``nav``; attitude by an exact rotation."""
    scale = earth.north_east_m_per_rad(nav.lat_rad, nav.alt_m)
    return sd.NavState(
        nav.lat_rad + dx[0] / scale.north_m_per_rad,
        nav.lon_rad + dx[1] / scale.east_m_per_rad,
        nav.alt_m - dx[2],
        nav.vel_ned_mps + jnp.asarray(dx[3:6]),
        rotations.rotation_vector_to_dcm(-jnp.asarray(dx[6:9])) @ nav.C_bl,
    )


def _pnd(sim, ref):
    return float(va.peak_normalised_deviation(jnp.asarray(sim), jnp.asarray(ref)))


def _equator_g_and_radii():
    g = float(earth.normal_gravity_mps2(0.0, ALT_M))
    r_east = float(earth.prime_vertical_radius_m(0.0)) + ALT_M
    r_north = float(earth.meridian_radius_m(0.0)) + ALT_M
    return g, r_north, r_east


def _vertical_specific_force(res):
    return -float(res["_trajs"].f_b_mps2[0, 0, 2])


# ---------------------------------------------------------------------------
# thesis §6.2.1: errors parallel to the flight path
# ---------------------------------------------------------------------------

# flying east the along-track errors are the east position/velocity components and the pitch error
_PITCH = 1


def _along_track_check(res, name, analytic_fn, amplitude):
    """Deviations of the east position, east velocity and pitch errors from the analytic curves."""
    e = res[name]
    g, _, r_east = _equator_g_and_radii()
    f = _vertical_specific_force(res)
    out = {}
    for label, gg in (("thesis_g", g), ("specific_force", f)):
        a = analytic_fn(T_LOG, amplitude, gg, r_east)
        out[label] = (
            _pnd(e["pos"][:, 1], a.pos_m),
            _pnd(e["vel"][:, 1], a.vel_mps),
            _pnd(e["euler"][:, _PITCH], a.pitch_rad),
        )
    # the cross-track and roll/yaw channels stay untouched (decoupled at the equator flying east)
    assert np.max(np.abs(e["pos"][:, 0])) < 1e-6 * np.max(np.abs(e["pos"][:, 1]))
    assert np.max(np.abs(e["euler"][:, [0, 2]])) < 1e-6 * np.max(np.abs(e["euler"][:, _PITCH]))
    return out


def test_accel_x_bias_gives_the_thesis_schuler_errors(straight_runs):
    """Thesis (6.5)–(6.7), Fig. 6.5: body-x accelerometer bias 1e-4 m/s², 5000 s.

    Bound: peak-normalised deviation ≤ 2 % for position, velocity and pitch
    against the thesis' formulas with g the local normal gravity and R = R_E + h
    (measured ≈ 0.6 %, 1.2 %, 0.6 %), and ≤ 0.1 % with g replaced by the
    vertical specific force the Schuler loop sees in flight (measured ≈ 0.03 %).
    """
    d = _along_track_check(straight_runs, "accel_x_bias", va.along_track_accel_bias, ACCEL_BIAS_MPS2)
    assert max(d["thesis_g"]) <= 0.02, d
    assert max(d["specific_force"]) <= 1e-3, d
    # the thesis' figure: position error peaks at ≈ 130 m, velocity at ≈ 0.08 m/s
    e = straight_runs["accel_x_bias"]
    assert 125.0 < e["pos"][:, 1].max() < 135.0
    assert 0.078 < e["vel"][:, 1].max() < 0.083


def test_initial_pitch_error_gives_the_thesis_schuler_errors(straight_runs):
    """Thesis (6.9)–(6.11), Fig. 6.6: initial pitch error 1e-4 rad, 5000 s.

    Bound: ≤ 2 % (thesis formulas, g local; measured ≈ 0.5 %, 1.1 %, 0.9 %) and
    ≤ 0.1 % with the in-flight vertical specific force (measured ≈ 0.03 %).
    """
    d = _along_track_check(straight_runs, "initial_pitch", va.along_track_initial_pitch, PITCH0_RAD)
    assert max(d["thesis_g"]) <= 0.02, d
    assert max(d["specific_force"]) <= 1e-3, d
    # Fig. 6.6: position error down to ≈ −1280 m, |v_e| ≈ 0.8 m/s
    e = straight_runs["initial_pitch"]
    assert -1300.0 < e["pos"][:, 1].min() < -1260.0
    assert 0.77 < np.abs(e["vel"][:, 1]).max() < 0.80


def test_pitch_gyro_bias_gives_the_thesis_schuler_errors(straight_runs):
    """Thesis (6.14)–(6.16), Fig. 6.7: body-y gyro bias 1e-8 rad/s, 5000 s.

    Bound: ≤ 2 % (thesis formulas, g local; measured ≈ 0.2 %, 0.4 %, 1.2 %) and
    ≤ 0.1 % with the in-flight vertical specific force (measured ≈ 0.03 %).
    """
    d = _along_track_check(straight_runs, "gyro_y_bias", va.along_track_pitch_gyro_bias, GYRO_BIAS_RADPS)
    assert max(d["thesis_g"]) <= 0.02, d
    assert max(d["specific_force"]) <= 1e-3, d
    # Fig. 6.7: v_e from 0 to ≈ −0.13 m/s, s_e ≈ −330 m at 5000 s
    e = straight_runs["gyro_y_bias"]
    assert -0.135 < e["vel"][:, 1].min() < -0.12
    assert -345.0 < e["pos"][-1, 1] < -315.0


def test_schuler_period_measured_from_the_simulation_is_within_half_a_percent(straight_runs):
    """Thesis (6.8): T_s = 2π√(R/g) ≈ 84 min, R = R_E + h (equator), g the local normal gravity.

    The period of a sine fitted (scipy ``curve_fit``) to the simulated east
    velocity error of the accelerometer-bias run is within 0.5 % of T_s; it
    is within 0.02 % of 2π√(R/f) with f the in-flight vertical specific force
    (which makes it 0.18 % longer than T_s at 200 m/s east).
    """
    v = straight_runs["accel_x_bias"]["vel"][:, 1]
    g, _, r_east = _equator_g_and_radii()
    f = _vertical_specific_force(straight_runs)
    w0 = float(va.schuler_frequency_radps(g, r_east))

    def model(t, a, w, p):
        return a * np.sin(w * t + p)

    (a, w, p), _ = scipy.optimize.curve_fit(model, T_LOG, v, p0=[np.max(np.abs(v)), w0, 0.0])
    period = 2.0 * np.pi / w
    t_s = float(va.schuler_period_s(g, r_east))
    assert abs(period / t_s - 1.0) < 5e-3, (period, t_s)
    assert abs(period / float(va.schuler_period_s(f, r_east)) - 1.0) < 2e-4
    assert 84.0 < t_s / 60.0 < 84.6


# ---------------------------------------------------------------------------
# thesis §6.2.2: errors orthogonal to the direction of travel
# ---------------------------------------------------------------------------

_CROSS_IDX = [0, 3, 7, 8]  # δp_N, δv_N, ψ_E, ψ_D in the 9-state model


def test_cross_track_equations_are_rows_of_the_linear_error_model(straight_runs):
    """The re-derived thesis (6.17) is the cross-track block of the published linear model.

    On the equatorial east trajectory, with s_e = −δp_N, v_e = −δv_N,
    φ_e = −ψ_E, ψ_e = −ψ_D (a sign flip of every state, so the block is
    unchanged), the hand-written matrix of
    :func:`jaxnav.nav.validation.cross_track_matrices` equals rows/columns
    (0, 3, 7, 8) of :func:`jaxnav.nav.error_model.error_dynamics_published`
    to 1e-9 relative per entry, except for what the derivation neglects in the
    velocity row: the latitude gradient of the north gravity component at
    height, (∂g_N/∂l)/R_N ≈ 2.6e-12 s⁻² (2e-6 of ω_s²), allowed 1e-11 s⁻²
    absolute. Those rows and columns couple to the other five states only at
    round-off (≤ 1e-12 of the row's largest entry). The input columns for
    (b_gx, b_gz, b_ay) match G.
    """
    trajs = straight_runs["_trajs"]
    nav = _at(trajs.nav, (0, 0))
    F, G = jax.jit(em.error_dynamics_published)(nav, trajs.f_b_mps2[0, 0], trajs.omega_ib_b_radps[0, 0])
    F, G = np.asarray(F), np.asarray(G)
    _, r_north, r_east = _equator_g_and_radii()
    A, B = va.cross_track_matrices(_vertical_specific_force(straight_runs), r_north, r_east, SPEED_MPS)
    A, B = np.asarray(A), np.asarray(B)
    block = F[np.ix_(_CROSS_IDX, _CROSS_IDX)]
    atol = np.zeros((4, 4))
    atol[1] = 1e-11  # velocity row [1/s², m/s²/rad]
    np.testing.assert_array_less(np.abs(block - A), 1e-9 * np.abs(A) + atol + 1e-25)
    rest = [i for i in range(9) if i not in _CROSS_IDX]
    row_scale = np.max(np.abs(F[_CROSS_IDX]), axis=1, keepdims=True)
    assert np.all(np.abs(F[np.ix_(_CROSS_IDX, rest)]) <= 1e-12 * row_scale)
    col_scale = np.max(np.abs(F[:, _CROSS_IDX]), axis=0, keepdims=True)
    assert np.all(np.abs(F[np.ix_(rest, _CROSS_IDX)]) <= 1e-12 * col_scale)
    # inputs (b_gx, b_gz, b_ay) are G columns (3, 5, 1); the sign flip of the states flips G
    np.testing.assert_allclose(-G[np.ix_(_CROSS_IDX, [3, 5, 1])], B, atol=1e-15)


def _cross_track_sim(e):
    """(s_e, v_e, φ_e, ψ_e) of the simulation: body y is south flying east."""
    return -e["pos"][:, 0], -e["vel"][:, 0], e["euler"][:, 0], e["euler"][:, 2]


_cross_track_curves = jax.jit(va.cross_track_errors)


def _cross_track_deviations(res, name, u, curves):
    g, r_north, r_east = _equator_g_and_radii()
    sim = dict(zip(("pos", "vel", "roll", "yaw"), _cross_track_sim(res[name])))
    derived = _cross_track_curves(jnp.asarray(T_LOG), *u, _vertical_specific_force(res), r_north, r_east, SPEED_MPS)
    # the thesis' form: one radius R0 = R_E + h, and g
    single_r = _cross_track_curves(jnp.asarray(T_LOG), *u, g, r_east, r_east, SPEED_MPS)
    fields = {"pos": "pos_m", "vel": "vel_mps", "roll": "roll_rad", "yaw": "yaw_rad"}
    d = {c: _pnd(sim[c], getattr(derived, fields[c])) for c in curves}
    d_single = {c: _pnd(sim[c], getattr(single_r, fields[c])) for c in curves}
    # the along-track channel stays untouched
    e = res[name]
    assert np.max(np.abs(e["pos"][:, 1])) < 1e-4 * np.max(np.abs(e["pos"][:, 0]))
    return d, d_single, derived


def test_roll_gyro_bias_gives_the_derived_cross_track_errors(straight_runs):
    """Thesis (6.17) (re-derived), Fig. 6.8: body-x gyro bias 1e-8 rad/s, 5000 s.

    Bound: peak-normalised deviation of position, velocity, roll and yaw from
    the exact solution of the derived equations ≤ 2 % (measured ≤ 2e-5), and
    ≤ 2 % from the same equations in the thesis' form with one radius
    R0 = R_E + h and g (measured ≈ 0.8 %, 0.8 %, 1.0 %, 1e-9).
    """
    d, d_single, derived = _cross_track_deviations(
        straight_runs, "gyro_x_bias", (GYRO_BIAS_RADPS, 0.0, 0.0), ("pos", "vel", "roll", "yaw")
    )
    assert max(d.values()) <= 0.02, d
    assert max(d.values()) <= 1e-3, d
    assert max(d_single.values()) <= 0.02, d_single
    # Fig. 6.8: roll error ≈ 1e-5 rad, velocity ≈ 0.13 m/s, position ≈ 310 m at their peaks
    assert 0.11 < np.max(np.abs(derived.vel_mps)) < 0.14
    assert 280.0 < np.max(np.abs(derived.pos_m)) < 350.0


def test_yaw_gyro_bias_gives_the_derived_cross_track_errors(straight_runs):
    """Thesis (6.17) (re-derived), Fig. 6.9: body-z gyro bias 1e-8 rad/s, 5000 s.

    Bound: ≤ 2 % for position, velocity, roll and yaw against the derived
    equations (measured ≤ 2e-5) and against the thesis' single-radius form
    (measured ≈ 0.7 %, 0.8 %, 0.5 %, 3e-11).
    """
    d, d_single, derived = _cross_track_deviations(
        straight_runs, "gyro_z_bias", (0.0, GYRO_BIAS_RADPS, 0.0), ("pos", "vel", "roll", "yaw")
    )
    assert max(d.values()) <= 0.02, d
    assert max(d.values()) <= 1e-3, d
    assert max(d_single.values()) <= 0.02, d_single
    # Fig. 6.9: yaw error to ≈ 5e-5 rad, velocity ≈ 0.03 m/s, position ≈ 80 m
    assert 4.5e-5 < np.max(np.abs(derived.yaw_rad)) < 5.0e-5
    assert 70.0 < np.max(np.abs(derived.pos_m)) < 90.0


def test_y_accel_bias_gives_the_derived_cross_track_errors(straight_runs):
    """Thesis (6.17) (re-derived), Fig. 6.10: body-y accelerometer bias 1e-4 m/s², 5000 s.

    Bound: ≤ 2 % for position, velocity and roll against the derived equations
    (measured ≤ 5e-6) and against the thesis' single-radius form (measured
    ≈ 0.5 %, 1.0 %, 0.4 %). The yaw error stays zero in both (its drivers
    Ω φ_e and Ω s_e/R_N cancel for a Schuler-tuned loop): |ψ_e| ≤ 1e-9 rad.
    """
    d, d_single, derived = _cross_track_deviations(
        straight_runs, "accel_y_bias", (0.0, 0.0, ACCEL_BIAS_MPS2), ("pos", "vel", "roll")
    )
    assert max(d.values()) <= 0.02, d
    assert max(d.values()) <= 1e-3, d
    assert max(d_single.values()) <= 0.02, d_single
    assert np.max(np.abs(straight_runs["accel_y_bias"]["euler"][:, 2])) <= 1e-9
    assert np.max(np.abs(derived.yaw_rad)) <= 1e-9
    # Fig. 6.10: position ≈ 130 m, velocity ≈ 0.08 m/s
    assert 125.0 < np.max(np.abs(derived.pos_m)) < 135.0


def test_vertical_channel_is_held_by_the_perfect_baro_loop(straight_runs):
    """With the true altitude fed to the baro loop, no equatorial run's altitude error exceeds 2 cm over 5000 s.

    Without the loop an altitude error grows like cosh(√(2g/R) t) (e-folding
    time ≈ 570 s); the loop keeps the vertical channel out of the horizontal
    comparisons. The perfect-sensor INS also stays within 1e-3 m and 1e-9 rad
    of the generator's truth.
    """
    for name, (i, _, _) in _CASES.items():
        if i == 0:  # the equatorial runs (the mid-latitude mix starts with a 3 m height error)
            assert np.max(np.abs(straight_runs[name]["alt"])) < 0.02, name
    e = straight_runs["_ins_perfect_vs_truth"]
    assert np.max(np.abs(e["pos"])) < 1e-3
    assert np.max(np.abs(e["psi"])) < 1e-9


# ---------------------------------------------------------------------------
# the linear error model against the nonlinear INS, 30 min
# ---------------------------------------------------------------------------


_N_LOG_30MIN = int(round(1800.0 / LOG_S))


@jax.jit
def _linear_model_midlat(navs, f_b, w_ib, dx0):
    """Linear-model errors at the 10 s log times over 30 min on the mid-latitude trajectory (index 1)."""
    mid = DECIMATE // 2 + DECIMATE * np.arange(_N_LOG_30MIN)
    nav_mid = jax.tree_util.tree_map(lambda a: a[1, mid], navs)
    f_true, w_true = f_b[1], w_ib[1]
    F, G = jax.vmap(em.error_dynamics_published)(nav_mid, f_true[mid], w_true[mid])
    F, G = jax.vmap(lambda a, b: va.baro_loop_error_dynamics(a, b, BARO_GAINS))(F, G)
    n_steps = _N_LOG_30MIN * DECIMATE
    f_meas, w_meas = _measure(f_true[:n_steps], w_true[:n_steps], _navigation_grade_errors())
    u = jnp.concatenate([f_meas - f_true[:n_steps], w_meas - w_true[:n_steps]], axis=1)
    u = u.reshape(_N_LOG_30MIN, DECIMATE, 6).mean(axis=1)
    return va.propagate_error_piecewise(F, G, dx0, u, LOG_S)


def test_linear_error_model_matches_the_ins_error_over_30_minutes(straight_runs):
    """A navigation-grade mix of errors on a mid-latitude rhumb line, 1800 s.

    Initial errors δp = (10, −8, 3) m, δv = (0.05, −0.03, 0.02) m/s,
    ψ = (3e-5, −2e-5, 5e-4) rad, plus misalignment, scale-factor and bias
    errors drawn from the "navigation" preset (no noise). The linear model:
    :func:`jaxnav.nav.error_model.error_dynamics_published` evaluated at the
    midpoint of every 10 s interval along the true trajectory, with the same
    perfect-baro loop (:func:`jaxnav.nav.validation.baro_loop_error_dynamics`),
    propagated by :func:`jaxnav.nav.validation.propagate_error_piecewise`; the
    input is the sensor error (measured − true samples), interval means.

    Bound: per group (position, velocity, attitude ψ; all three NED
    components together), peak-normalised deviation ≤ 5 % (the validation
    bound) and ≤ 1 % (measured ≈ 0.02 %, 0.03 %, 0.001 %: the model is
    linear in errors of 1e-4 rad and 100 m).
    """
    trajs = straight_runs["_trajs"]
    sim = straight_runs["midlat_mix"]
    dx0 = np.concatenate([sim["pos"][0], sim["vel"][0], sim["psi"][0], [0.0]])
    xs = np.asarray(_linear_model_midlat(trajs.nav, trajs.f_b_mps2, trajs.omega_ib_b_radps, jnp.asarray(dx0)))
    n_log = xs.shape[0] - 1
    dev = {
        "pos": _pnd(sim["pos"][: n_log + 1], xs[:, 0:3]),
        "vel": _pnd(sim["vel"][: n_log + 1], xs[:, 3:6]),
        "psi": _pnd(sim["psi"][: n_log + 1], xs[:, 6:9]),
    }
    assert max(dev.values()) <= 0.05, dev
    assert max(dev.values()) <= 0.01, dev  # measured ≈ 0.03 %, 0.03 %, 0.001 %
    # the errors are not trivially small: the mix drives hundreds of metres
    assert np.max(np.abs(xs[:, 0:2])) > 100.0


def test_piecewise_propagation_with_a_constant_model_equals_propagate_error():
    """propagate_error_piecewise with equal (F, G, u) on every step equals error_model.propagate_error."""
    n = 50

    @jax.jit
    def both(dx0, u):
        nav = sd.nav_from_euler(0.7, 0.1, 500.0, jnp.array([100.0, 50.0, 0.0]), 0.4, 0.0, 0.0)
        f_b = -nav.C_bl.T @ earth.gravity_ned_mps2(nav.lat_rad, nav.alt_m)
        F, G = em.error_dynamics_published(nav, f_b, jnp.zeros(3))
        ref = em.propagate_error(F, G, dx0, u, 10.0, n)
        Fs, Gs, us = jnp.broadcast_to(F, (n, 9, 9)), jnp.broadcast_to(G, (n, 9, 6)), jnp.broadcast_to(u, (n, 6))
        got = va.propagate_error_piecewise(Fs, Gs, dx0, us, 10.0)
        return ref, got

    ref, got = both(jnp.asarray(MIX_DX0), jnp.array([1e-4, -2e-4, 3e-4, 1e-8, 2e-8, -1e-8]))
    np.testing.assert_allclose(np.asarray(got), np.asarray(ref), rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------------
# thesis §6.2.3: errors resulting from attitude changes
# ---------------------------------------------------------------------------

TURN_DT_S = 0.01
TURN_START = tr.KinematicState(f64(0.5), f64(0.1), f64(2000.0), f64(SPEED_MPS), f64(0.3), f64(0.0), f64(0.0))
TURN_SEGMENTS = (
    tr.straight(2.0) + tr.level_turn(0.05, SPEED_MPS, 8.0, 3.0) + tr.climb(0.15, 4.0, 3.0)
    + tr.level_turn(-0.07, SPEED_MPS, 6.0, 3.0) + tr.straight(2.0)
)
GYRO_SCALE = 1e-4  # thesis Fig. 6.11
_TURN_CASES = {
    "perfect": _thesis_errors(),
    "scale_x": _thesis_errors(gyro_scale=(GYRO_SCALE, 0.0, 0.0)),
    "scale_y": _thesis_errors(gyro_scale=(0.0, GYRO_SCALE, 0.0)),
    "scale_z": _thesis_errors(gyro_scale=(0.0, 0.0, GYRO_SCALE)),
    "bias_x": _thesis_errors(gyro_bias=(GYRO_BIAS_RADPS, 0.0, 0.0)),
    "bias_y": _thesis_errors(gyro_bias=(0.0, GYRO_BIAS_RADPS, 0.0)),
    "bias_z": _thesis_errors(gyro_bias=(0.0, 0.0, GYRO_BIAS_RADPS)),
}


def _run_turn_case(nav0, f_seq, w_seq, errors):
    state = imu.ImuNoiseState(*(jnp.zeros(3, f64) for _ in range(4)))
    key = jax.random.key(1)
    ks = jnp.arange(f_seq.shape[0])
    f, w, _ = jax.vmap(lambda fk, wk, k: imu.imu_measure(fk, wk, errors, key, k, TURN_DT_S, state))(f_seq, w_seq, ks)
    return sd.run_ins(nav0, f, w, TURN_DT_S)


@pytest.fixture(scope="module")
def turn_runs():
    traj = jax.jit(lambda s: tr.generate(s, TURN_SEGMENTS, TURN_DT_S))(TURN_START)
    nav0 = _at(traj.nav, 0)
    k = len(_TURN_CASES)
    rep = lambda a: jnp.broadcast_to(a, (k,) + a.shape)  # noqa: E731
    out = jax.jit(jax.vmap(_run_turn_case))(
        jax.tree_util.tree_map(rep, nav0), rep(traj.f_b_mps2), rep(traj.omega_ib_b_radps), _stack(list(_TURN_CASES.values()))
    )
    names = list(_TURN_CASES)
    ref = _at(out, 0)
    return traj, {name: _euler_errors(_at(out, i), ref) for i, name in enumerate(names)}


def test_linearised_euler_error_matrices_equal_the_jacobian_of_the_euler_rates():
    """Thesis (6.20) as written in validation.euler_error_matrices equals jacfwd of thesis (6.19).

    rotations.euler_rates is thesis (6.19); its Jacobian in (roll, pitch) and in
    (P, Q, R) must be A and M. Bound: 1e-12 absolute at three attitudes.
    """
    for roll, pitch, w in ((0.3, 0.2, [0.05, -0.02, 0.1]), (-0.8, -0.4, [0.1, 0.2, -0.3]), (1.2, 0.05, [0.0, 0.0, 0.05])):
        w = jnp.asarray(w, dtype=f64)
        A, M = va.euler_error_matrices(f64(roll), f64(pitch), w)

        def rates(angles, omega):
            r = rotations.euler_rates(f64(0.0), angles[1], angles[0], omega)
            return jnp.stack([r.roll_rate_radps, r.pitch_rate_radps, r.yaw_rate_radps])

        J_ang, J_w = jax.jacfwd(rates, argnums=(0, 1))(jnp.array([roll, pitch]), w)
        np.testing.assert_allclose(np.asarray(A[:, :2]), np.asarray(J_ang), atol=1e-12)
        np.testing.assert_allclose(np.asarray(A[:, 2]), 0.0, atol=0)
        np.testing.assert_allclose(np.asarray(M), np.asarray(J_w), atol=1e-12)


_euler_reference = jax.jit(va.propagate_euler_error)


@pytest.mark.parametrize("name", ["scale_x", "scale_y", "scale_z", "bias_x", "bias_y", "bias_z"])
def test_gyro_errors_during_manoeuvres_give_the_linearised_euler_angle_errors(turn_runs, name):
    """Thesis (6.18)–(6.20), Figs 6.11–6.13: a 40 s turn–climb–turn with one gyro error.

    The trajectory rolls to 46° and −55° in two coordinated turns (roll rates
    up to 0.32 rad/s) with a climb to γ = 0.15 rad between them; dt = 0.01 s.
    Gyro errors: scale factor 1e-4 (thesis Fig. 6.11) or bias 1e-8 rad/s
    (Fig. 6.12), one axis per case. Reference: thesis (6.20)
    (:func:`jaxnav.nav.validation.propagate_euler_error`) driven by the gyro
    error of the thesis, δω = ge − ω = scale ⊙ ω_ib + bias (ω_ib the true
    gyro input), along the true angles and body rates relative to L; the sim
    is the Euler-angle difference of the two INSes. Bound: peak-normalised
    over the three angles together, deviation ≤ 2 % (measured 0.1–0.2 %,
    the size of the earth and transport rates' coupling |ω_il| t ≈ 0.4 %
    over 40 s, which (6.20) leaves out); and each angle
    whose peak is at least 10 % of the largest one within 2 % of its own peak
    (measured ≤ 0.8 %).
    """
    traj, errs = turn_runs
    errors = _TURN_CASES[name]
    dw = np.asarray(errors.gyro_scale_factor) * np.asarray(traj.omega_ib_b_radps) + np.asarray(errors.gyro_bias_radps)
    ref = _euler_reference(traj.kin.bank_rad, traj.kin.gamma_rad, traj.omega_lb_b_radps, jnp.asarray(dw), TURN_DT_S)
    ref = np.asarray(ref)
    sim = errs[name]
    assert _pnd(sim, ref) <= 0.02, _pnd(sim, ref)
    peaks = np.max(np.abs(ref), axis=0)
    for j in range(3):
        if peaks[j] >= 0.1 * peaks.max():
            assert _pnd(sim[:, j], ref[:, j]) <= 0.02, (j, _pnd(sim[:, j], ref[:, j]))


def test_bad_inputs_raise_value_errors_naming_the_argument():
    t = jnp.linspace(0.0, 10.0, 3)
    with pytest.raises(ValueError, match="t_s"):
        va.cross_track_errors(t[None], 1e-8, 0.0, 0.0, 9.8, 6.3e6, 6.4e6, 200.0)
    with pytest.raises(ValueError, match="pitch_seq_rad"):
        va.propagate_euler_error(jnp.zeros(4), jnp.zeros(3), jnp.zeros((4, 3)), jnp.zeros((3, 3)), 0.01)
    with pytest.raises(ValueError, match="delta_omega_b_seq_radps"):
        va.propagate_euler_error(jnp.zeros(4), jnp.zeros(4), jnp.zeros((4, 3)), jnp.zeros((4, 3)), 0.01)
    with pytest.raises(ValueError, match="omega_lb_b_radps"):
        va.euler_error_matrices(f64(0.0), f64(0.0), jnp.zeros(2))
    with pytest.raises(ValueError, match="gains"):
        va.baro_loop_error_dynamics(jnp.zeros((9, 9)), jnp.zeros((9, 6)), (1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="F"):
        va.baro_loop_error_dynamics(jnp.zeros((10, 10)), jnp.zeros((9, 6)), BARO_GAINS)
    with pytest.raises(ValueError, match="us"):
        va.propagate_error_piecewise(jnp.zeros((5, 9, 9)), jnp.zeros((5, 9, 6)), jnp.zeros(9), jnp.zeros((4, 6)), 1.0)
    with pytest.raises(ValueError, match="Gs"):
        va.propagate_error_piecewise(jnp.zeros((5, 9, 9)), jnp.zeros((4, 9, 6)), jnp.zeros(9), jnp.zeros((5, 6)), 1.0)
    with pytest.raises(ValueError, match="same shape"):
        va.peak_normalised_deviation(jnp.zeros(3), jnp.ones(4))
