"""Tests of jaxnav.math.rotations against independent references.

References: numpy cross products and QR, scipy.spatial.transform.Rotation
(its 'ZYX' intrinsic sequence is the aerospace yaw–pitch–roll sequence and
its matrices map body components into the reference frame, like C_bl),
scipy.linalg.expm / polar for closed-form rotations, central finite
differences, and algebraic identities. Every function is jitted once here so
that hypothesis examples (fixed shapes) reuse one compilation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from jaxnav.math import rotations as rot
from jaxnav.math.integrate import RK4, solve

# ---------------------------------------------------------------------------
# Jitted once at module level.
# ---------------------------------------------------------------------------
j_skew = jax.jit(rot.skew)
j_unskew = jax.jit(rot.unskew)
j_euler_to_dcm = jax.jit(rot.euler_to_dcm)
j_dcm_to_euler = jax.jit(rot.dcm_to_euler)
j_euler_to_quat = jax.jit(rot.euler_to_quat)
j_quat_to_euler = jax.jit(rot.quat_to_euler)
j_quat_to_dcm = jax.jit(rot.quat_to_dcm)
j_dcm_to_quat = jax.jit(rot.dcm_to_quat)
j_quat_multiply = jax.jit(rot.quat_multiply)
j_quat_conjugate = jax.jit(rot.quat_conjugate)
j_quat_normalize = jax.jit(rot.quat_normalize)
j_quat_rotate = jax.jit(rot.quat_rotate)
j_euler_rates = jax.jit(rot.euler_rates)
j_orthonormalize = jax.jit(rot.orthonormalize)
j_orthonormalize_symmetric = jax.jit(rot.orthonormalize_symmetric)
j_rotvec_to_dcm = jax.jit(rot.rotation_vector_to_dcm)
j_rotvec_to_quat = jax.jit(rot.rotation_vector_to_quat)

T_END_S = 2.0
N_OUT = 41
SUBSTEPS = 10  # RK4 step h = 2 s / 40 / 10 = 5 ms
TS = jnp.linspace(0.0, T_END_S, N_OUT)


def _dcm_field(t, C, args):
    omega_ib_b, omega_il_l = args
    return rot.dcm_derivative(C, omega_ib_b, omega_il_l)


def _quat_field(t, q, args):
    return rot.quat_derivative(q, args)


j_integrate_dcm = jax.jit(lambda C0, w_ib, w_il: solve(RK4(SUBSTEPS), _dcm_field, TS, C0, (w_ib, w_il)).ys)
j_integrate_quat = jax.jit(lambda q0, w: solve(RK4(SUBSTEPS), _quat_field, TS, q0, w).ys)

# ---------------------------------------------------------------------------
# Strategies and helpers
# ---------------------------------------------------------------------------
PI = np.pi


def f64(x):
    return np.asarray(x, dtype=np.float64)


def fl(lo, hi):
    """Floats in [lo, hi] without subnormals (XLA on CPU flushes them to zero)."""
    return st.floats(lo, hi, allow_subnormal=False)


yaw_st = fl(-PI + 1e-9, PI - 1e-9)
roll_st = fl(-PI + 1e-9, PI - 1e-9)
pitch_st = fl(-PI / 2 + 1e-4, PI / 2 - 1e-4)
vec_st = st.lists(fl(-10.0, 10.0), min_size=3, max_size=3).map(f64)
rate_st = st.lists(fl(-0.5, 0.5), min_size=3, max_size=3).map(f64)


def _unit_quat(xs):
    q = f64(xs)
    return q / np.linalg.norm(q)


quat_st = (
    st.lists(fl(-1.0, 1.0), min_size=4, max_size=4)
    .filter(lambda xs: np.linalg.norm(xs) > 0.1)
    .map(_unit_quat)
)


def _scipy_quat(q_scalar_first):
    """A scipy Rotation from a scalar-first quaternion."""
    q = np.asarray(q_scalar_first)
    return Rotation.from_quat([q[1], q[2], q[3], q[0]])


rotation_st = quat_st.map(lambda q: _scipy_quat(q).as_matrix())


def wrap(a):
    """Angle wrapped to (−π, π]."""
    return np.angle(np.exp(1j * np.asarray(a)))


def assert_rotation(C, atol=1e-14):
    C = np.asarray(C)
    np.testing.assert_allclose(C.T @ C, np.eye(3), rtol=0, atol=atol)
    np.testing.assert_allclose(C @ C.T, np.eye(3), rtol=0, atol=atol)
    assert abs(np.linalg.det(C) - 1.0) < 10 * atol


def assert_same_quat_up_to_sign(p, q, atol):
    p, q = np.asarray(p), np.asarray(q)
    err = min(np.max(np.abs(p - q)), np.max(np.abs(p + q)))
    assert err < atol, (p, q)


def np_skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


# ---------------------------------------------------------------------------
# skew / unskew
# ---------------------------------------------------------------------------
@given(vec_st, vec_st)
def test_skew_times_vector_equals_numpy_cross_product(v, w):
    S = np.asarray(j_skew(v))
    np.testing.assert_allclose(S @ w, np.cross(v, w), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(S, -S.T)
    np.testing.assert_array_equal(np.asarray(j_unskew(S)), v)


@given(vec_st, st.lists(fl(-10.0, 10.0), min_size=9, max_size=9).map(f64))
def test_unskew_returns_vector_of_skew_symmetric_part(v, m):
    M = m.reshape(3, 3)
    u = np.asarray(j_unskew(M))
    np.testing.assert_allclose(np_skew(u), 0.5 * (M - M.T), rtol=0, atol=1e-14)


# ---------------------------------------------------------------------------
# Euler angles, DCM, quaternion conversions
# ---------------------------------------------------------------------------
@given(yaw_st, pitch_st, roll_st)
def test_euler_to_dcm_matches_scipy_zyx_rotation_and_is_proper_rotation(yaw, pitch, roll):
    C = np.asarray(j_euler_to_dcm(f64(yaw), f64(pitch), f64(roll)))
    C_ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    np.testing.assert_allclose(C, C_ref, rtol=0, atol=1e-14)
    assert_rotation(C)


def test_euler_to_dcm_maps_body_nose_to_heading_direction():
    # Yaw 90 deg, level: the nose (body x) points east, the right wing south.
    C = np.asarray(j_euler_to_dcm(f64(PI / 2), f64(0.0), f64(0.0)))
    np.testing.assert_allclose(C @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(C @ [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], atol=1e-15)
    # Pitch up 30 deg: the nose points up, i.e. negative down component.
    C = np.asarray(j_euler_to_dcm(f64(0.0), f64(np.deg2rad(30.0)), f64(0.0)))
    np.testing.assert_allclose(C @ [1.0, 0.0, 0.0], [np.cos(PI / 6), 0.0, -0.5], atol=1e-15)
    # Roll right 30 deg: the right wing goes down.
    C = np.asarray(j_euler_to_dcm(f64(0.0), f64(0.0), f64(np.deg2rad(30.0))))
    np.testing.assert_allclose(C @ [0.0, 1.0, 0.0], [0.0, np.cos(PI / 6), 0.5], atol=1e-15)


@given(yaw_st, pitch_st, roll_st)
def test_euler_dcm_euler_round_trip(yaw, pitch, roll):
    e = j_dcm_to_euler(j_euler_to_dcm(f64(yaw), f64(pitch), f64(roll)))
    assert isinstance(e, rot.EulerAngles)
    np.testing.assert_allclose(wrap(np.asarray(e.yaw_rad) - yaw), 0.0, atol=1e-10)
    np.testing.assert_allclose(float(e.pitch_rad), pitch, rtol=0, atol=1e-10)
    np.testing.assert_allclose(wrap(np.asarray(e.roll_rad) - roll), 0.0, atol=1e-10)


@given(yaw_st, pitch_st, roll_st)
def test_euler_quat_euler_round_trip_and_quat_matches_scipy(yaw, pitch, roll):
    q = np.asarray(j_euler_to_quat(f64(yaw), f64(pitch), f64(roll)))
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-15)
    xyzw = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    assert_same_quat_up_to_sign(q, [xyzw[3], xyzw[0], xyzw[1], xyzw[2]], atol=1e-14)
    yaw2, pitch2, roll2 = j_quat_to_euler(q)
    np.testing.assert_allclose(wrap(np.asarray(yaw2) - yaw), 0.0, atol=1e-10)
    np.testing.assert_allclose(float(pitch2), pitch, rtol=0, atol=1e-10)
    np.testing.assert_allclose(wrap(np.asarray(roll2) - roll), 0.0, atol=1e-10)


@given(yaw_st, pitch_st, roll_st)
def test_euler_to_quat_and_euler_to_dcm_describe_same_rotation(yaw, pitch, roll):
    q = j_euler_to_quat(f64(yaw), f64(pitch), f64(roll))
    C = j_euler_to_dcm(f64(yaw), f64(pitch), f64(roll))
    np.testing.assert_allclose(np.asarray(j_quat_to_dcm(q)), np.asarray(C), rtol=0, atol=1e-14)


@given(quat_st)
def test_quat_to_dcm_matches_scipy_and_is_proper_rotation(q):
    C = np.asarray(j_quat_to_dcm(q))
    np.testing.assert_allclose(C, _scipy_quat(q).as_matrix(), rtol=0, atol=1e-14)
    assert_rotation(C)


@given(quat_st)
def test_quat_dcm_quat_round_trip_up_to_sign_with_nonnegative_scalar(q):
    q2 = np.asarray(j_dcm_to_quat(j_quat_to_dcm(q)))
    assert q2[0] >= 0.0
    np.testing.assert_allclose(np.linalg.norm(q2), 1.0, atol=1e-14)
    assert_same_quat_up_to_sign(q2, q, atol=1e-14)


@given(rotation_st)
def test_dcm_quat_dcm_round_trip(C):
    C2 = np.asarray(j_quat_to_dcm(j_dcm_to_quat(C)))
    np.testing.assert_allclose(C2, C, rtol=0, atol=1e-14)


@given(
    st.lists(fl(-1.0, 1.0), min_size=3, max_size=3)
    .filter(lambda xs: np.linalg.norm(xs) > 0.1)
    .map(lambda xs: f64(xs) / np.linalg.norm(xs)),
    fl(PI - 1e-6, PI),
)
def test_dcm_to_quat_accurate_near_and_at_half_turn(axis, angle):
    # trace(C) = -1 at a half turn: the q0-based formula would divide by zero.
    C = scipy.linalg.expm(np_skew(axis * angle))
    q = np.asarray(j_dcm_to_quat(C))
    assert np.all(np.isfinite(q))
    assert q[0] >= 0.0
    np.testing.assert_allclose(np.asarray(j_quat_to_dcm(q)), C, rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.abs(q[1:]), np.abs(axis) * np.sin(angle / 2), atol=1e-14)


@pytest.mark.parametrize(
    "C, q_expected",
    [
        (np.eye(3), [1.0, 0.0, 0.0, 0.0]),
        (np.diag([1.0, -1.0, -1.0]), [0.0, 1.0, 0.0, 0.0]),
        (np.diag([-1.0, 1.0, -1.0]), [0.0, 0.0, 1.0, 0.0]),
        (np.diag([-1.0, -1.0, 1.0]), [0.0, 0.0, 0.0, 1.0]),
    ],
)
def test_dcm_to_quat_of_identity_and_half_turns_about_axes(C, q_expected):
    q = np.asarray(j_dcm_to_quat(f64(C)))
    assert_same_quat_up_to_sign(q, q_expected, atol=1e-15)


@given(quat_st, vec_st)
def test_quat_rotate_equals_dcm_times_vector_and_scipy_apply(q, v):
    v_l = np.asarray(j_quat_rotate(q, v))
    np.testing.assert_allclose(v_l, np.asarray(j_quat_to_dcm(q)) @ v, rtol=0, atol=1e-13)
    np.testing.assert_allclose(v_l, _scipy_quat(q).apply(v), rtol=0, atol=1e-13)


@given(quat_st, quat_st, quat_st)
def test_quat_multiply_is_associative_and_composes_like_matrix_product(p, q, r):
    pq = j_quat_multiply(p, q)
    np.testing.assert_allclose(
        np.asarray(j_quat_multiply(pq, r)),
        np.asarray(j_quat_multiply(p, j_quat_multiply(q, r))),
        rtol=0,
        atol=1e-15,
    )
    np.testing.assert_allclose(
        np.asarray(j_quat_to_dcm(pq)),
        np.asarray(j_quat_to_dcm(p)) @ np.asarray(j_quat_to_dcm(q)),
        rtol=0,
        atol=1e-14,
    )
    # scipy composes rotations the same way: (P * Q).apply(v) = P.apply(Q.apply(v)).
    ref = (_scipy_quat(p) * _scipy_quat(q)).as_quat()
    assert_same_quat_up_to_sign(np.asarray(pq), [ref[3], ref[0], ref[1], ref[2]], atol=1e-14)


@given(quat_st)
def test_quat_conjugate_is_inverse_and_transposes_dcm(q):
    qc = j_quat_conjugate(q)
    np.testing.assert_allclose(np.asarray(j_quat_multiply(q, qc)), [1.0, 0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(
        np.asarray(j_quat_to_dcm(qc)), np.asarray(j_quat_to_dcm(q)).T, rtol=0, atol=1e-15
    )


@given(quat_st, fl(0.01, 100.0))
def test_quat_normalize_restores_unit_norm_and_direction(q, scale):
    qn = np.asarray(j_quat_normalize(f64(scale * q)))
    np.testing.assert_allclose(qn, q, rtol=0, atol=1e-15)


@given(quat_st)
def test_quat_to_euler_equals_dcm_to_euler_of_quat_to_dcm(q):
    a = j_quat_to_euler(q)
    b = j_dcm_to_euler(j_quat_to_dcm(q))
    for x, y in zip(a, b):
        np.testing.assert_allclose(wrap(np.asarray(x) - np.asarray(y)), 0.0, atol=1e-7)


# ---------------------------------------------------------------------------
# Gimbal lock and agreement with the printed thesis (2.9) / (2.40)
# ---------------------------------------------------------------------------
def _thesis_2_9(C):
    """Thesis (2.9) as printed, in numpy."""
    return np.array(
        [np.arctan2(C[1, 0], C[0, 0]), -np.arcsin(np.clip(C[2, 0], -1, 1)), np.arctan2(C[2, 1], C[2, 2])]
    )


def _thesis_2_40(q):
    """Thesis (2.40) as printed, in numpy."""
    q0, q1, q2, q3 = q
    return np.array(
        [
            np.arctan2(2 * (q1 * q2 + q0 * q3), q0**2 + q1**2 - q2**2 - q3**2),
            np.arcsin(np.clip(-2 * (q1 * q3 - q0 * q2), -1, 1)),
            np.arctan2(2 * (q2 * q3 + q0 * q1), q0**2 - q1**2 - q2**2 + q3**2),
        ]
    )


@given(quat_st.filter(lambda q: abs(2 * (q[1] * q[3] - q[0] * q[2])) < np.cos(1e-3)))
def test_euler_extraction_agrees_with_printed_thesis_formulas_away_from_gimbal_lock(q):
    C = _scipy_quat(q).as_matrix()
    e_dcm = np.array(j_dcm_to_euler(C))
    e_quat = np.array(j_quat_to_euler(q))
    np.testing.assert_allclose(wrap(e_dcm - _thesis_2_9(C)), 0.0, atol=1e-12)
    np.testing.assert_allclose(wrap(e_quat - _thesis_2_40(q)), 0.0, atol=1e-12)


@given(fl(-PI, PI), st.sampled_from([1.0, -1.0]), fl(0.0, 1e-12))
def test_dcm_to_euler_at_exact_gimbal_lock_is_finite_and_reproduces_dcm(delta, sign, excess):
    # At pitch = sign * 90 deg only delta = roll - sign * yaw is defined:
    C = np.array(
        [
            [0.0, sign * np.sin(delta), sign * np.cos(delta)],
            [0.0, np.cos(delta), -np.sin(delta)],
            [-sign, 0.0, 0.0],
        ]
    )
    assert_rotation(C)
    e = j_dcm_to_euler(f64(C))
    assert all(np.isfinite(np.asarray(x)) for x in e)
    np.testing.assert_allclose(float(e.pitch_rad), sign * PI / 2, atol=1e-15)
    np.testing.assert_allclose(np.asarray(j_euler_to_dcm(*e)), C, rtol=0, atol=1e-14)
    e_q = j_quat_to_euler(j_dcm_to_quat(f64(C)))
    np.testing.assert_allclose(np.asarray(j_euler_to_dcm(*e_q)), C, rtol=0, atol=1e-14)
    # A rounding excess beyond |c31| = 1 (not a rotation any more) stays finite.
    e2 = j_dcm_to_euler(f64(C * (1.0 + excess)))
    assert all(np.isfinite(np.asarray(x)) for x in e2)


@given(yaw_st, roll_st, st.sampled_from([1.0, -1.0]), fl(-12.0, -2.0))
def test_dcm_to_euler_near_gimbal_lock_reproduces_dcm(yaw, roll, sign, log10_gap):
    pitch = sign * (PI / 2 - 10.0**log10_gap)
    C = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    e = j_dcm_to_euler(C)
    np.testing.assert_allclose(np.asarray(j_euler_to_dcm(*e)), C, rtol=0, atol=1e-14)
    np.testing.assert_allclose(float(e.pitch_rad), pitch, rtol=0, atol=1e-14)


# ---------------------------------------------------------------------------
# Re-orthonormalisation
# ---------------------------------------------------------------------------
perturb_st = st.lists(fl(-1e-3, 1e-3), min_size=9, max_size=9).map(lambda xs: f64(xs).reshape(3, 3))


def _gram_schmidt_rows_reference(C):
    """Rows of Q from numpy's QR of Cᵀ with diag(R) > 0 (Gram–Schmidt on rows)."""
    Q, R = np.linalg.qr(C.T)
    Q = Q * np.sign(np.diag(R))
    return Q.T


@given(rotation_st, perturb_st)
def test_orthonormalize_of_perturbed_dcm_is_rotation_close_to_original(C, E):
    Cp = C + E
    Co = np.asarray(j_orthonormalize(Cp))
    assert_rotation(Co)
    np.testing.assert_allclose(Co, _gram_schmidt_rows_reference(Cp), rtol=0, atol=1e-13)
    # First row keeps its direction (Gram–Schmidt), and the result stays close.
    np.testing.assert_allclose(np.cross(Co[0], Cp[0]), 0.0, atol=1e-15)
    assert np.linalg.norm(Co - C) <= 4.0 * np.linalg.norm(E) + 1e-14


@given(rotation_st)
def test_orthonormalize_leaves_exact_rotation_unchanged(C):
    np.testing.assert_allclose(np.asarray(j_orthonormalize(C)), C, rtol=0, atol=2e-15)
    np.testing.assert_allclose(np.asarray(j_orthonormalize_symmetric(C)), C, rtol=0, atol=2e-15)


@given(rotation_st, perturb_st)
def test_orthonormalize_symmetric_converges_to_scipy_polar_factor(C, E):
    Cp = C + E
    Co = np.asarray(j_orthonormalize_symmetric(Cp))
    U, _ = scipy.linalg.polar(Cp)
    np.testing.assert_allclose(Co, U, rtol=0, atol=1e-14)
    assert_rotation(Co)


# ---------------------------------------------------------------------------
# Rotation vector
# ---------------------------------------------------------------------------
rotvec_st = st.one_of(
    st.lists(fl(-3.0, 3.0), min_size=3, max_size=3).map(f64),
    st.lists(fl(-1e-3, 1e-3), min_size=3, max_size=3).map(f64),
)


@given(rotvec_st)
def test_rotation_vector_to_dcm_equals_scipy_expm_and_quat_form(phi):
    C = np.asarray(j_rotvec_to_dcm(phi))
    np.testing.assert_allclose(C, Rotation.from_rotvec(phi).as_matrix(), rtol=0, atol=1e-14)
    # scipy's Pade expm is itself good only to about 1e-14 at angles of a few rad.
    np.testing.assert_allclose(C, scipy.linalg.expm(np_skew(phi)), rtol=0, atol=5e-14)
    assert_rotation(C)
    q = np.asarray(j_rotvec_to_quat(phi))
    np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=1e-15)
    np.testing.assert_allclose(np.asarray(j_quat_to_dcm(q)), C, rtol=0, atol=1e-14)
    xyzw = Rotation.from_rotvec(phi).as_quat()
    assert_same_quat_up_to_sign(q, [xyzw[3], xyzw[0], xyzw[1], xyzw[2]], atol=1e-15)


def test_rotation_vector_functions_have_finite_exact_gradient_at_zero():
    zero = jnp.zeros(3)
    J_fwd = np.asarray(jax.jit(jax.jacfwd(rot.rotation_vector_to_dcm))(zero))
    J_rev = np.asarray(jax.jit(jax.jacrev(rot.rotation_vector_to_dcm))(zero))
    # d expm(skew(phi)) / d phi_i at 0 is skew(e_i).
    J_ref = np.stack([np_skew(e) for e in np.eye(3)], axis=-1)
    np.testing.assert_array_equal(J_fwd, J_ref)
    np.testing.assert_array_equal(J_rev, J_ref)
    Jq = np.asarray(jax.jit(jax.jacrev(rot.rotation_vector_to_quat))(zero))
    np.testing.assert_array_equal(Jq, np.vstack([np.zeros(3), 0.5 * np.eye(3)]))


@pytest.mark.parametrize("scale", [1.0, 1e-3 * 0.999, 1e-3 * 1.001, 1e-7])
def test_rotation_vector_to_dcm_jacobian_matches_finite_differences_of_expm(scale):
    phi = scale * np.array([0.3, -0.7, 0.5]) / np.linalg.norm([0.3, -0.7, 0.5])
    J = np.asarray(jax.jacfwd(rot.rotation_vector_to_dcm)(jnp.asarray(phi)))
    h = 1e-6
    J_fd = np.stack(
        [
            (scipy.linalg.expm(np_skew(phi + h * e)) - scipy.linalg.expm(np_skew(phi - h * e))) / (2 * h)
            for e in np.eye(3)
        ],
        axis=-1,
    )
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-8)


# ---------------------------------------------------------------------------
# Kinematics
# ---------------------------------------------------------------------------
@settings(max_examples=10)
@given(rotation_st, rate_st)
def test_dcm_kinematics_rk4_matches_closed_form_body_rate(C0, w_ib):
    Cs = np.asarray(j_integrate_dcm(C0, w_ib, np.zeros(3)))
    for k in (N_OUT // 2, N_OUT - 1):
        C_ref = C0 @ scipy.linalg.expm(np_skew(w_ib) * float(TS[k]))
        np.testing.assert_allclose(Cs[k], C_ref, rtol=0, atol=1e-10)


@settings(max_examples=10)
@given(rotation_st, rate_st, rate_st.map(lambda w: 0.4 * w))
def test_dcm_kinematics_rk4_matches_closed_form_with_local_frame_rate(C0, w_ib, w_il):
    Cs = np.asarray(j_integrate_dcm(C0, w_ib, w_il))
    for k in (N_OUT // 2, N_OUT - 1):
        t = float(TS[k])
        C_ref = scipy.linalg.expm(-np_skew(w_il) * t) @ C0 @ scipy.linalg.expm(np_skew(w_ib) * t)
        np.testing.assert_allclose(Cs[k], C_ref, rtol=0, atol=1e-10)


@settings(max_examples=10)
@given(quat_st, rate_st)
def test_quat_kinematics_rk4_matches_closed_form_body_rate(q0, w):
    qs = np.asarray(j_integrate_quat(q0, w))
    C0 = _scipy_quat(q0).as_matrix()
    for k in (N_OUT // 2, N_OUT - 1):
        C_ref = C0 @ scipy.linalg.expm(np_skew(w) * float(TS[k]))
        np.testing.assert_allclose(np.linalg.norm(qs[k]), 1.0, atol=1e-10)
        np.testing.assert_allclose(np.asarray(j_quat_to_dcm(qs[k])), C_ref, rtol=0, atol=1e-10)
        ref = Rotation.from_matrix(C_ref).as_quat()
        assert_same_quat_up_to_sign(qs[k], [ref[3], ref[0], ref[1], ref[2]], atol=1e-10)


@given(
    fl(-3.0, 3.0),
    fl(-1.3, 1.3),
    fl(-3.0, 3.0),
    rate_st,
)
def test_euler_rates_match_finite_difference_of_dcm_to_euler_along_rotation(yaw, pitch, roll, w):
    C0 = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    h = 1e-5
    e_plus = np.array(j_dcm_to_euler(C0 @ scipy.linalg.expm(np_skew(w) * h)))
    e_minus = np.array(j_dcm_to_euler(C0 @ scipy.linalg.expm(np_skew(w) * -h)))
    rates_fd = wrap(e_plus - e_minus) / (2 * h)
    r = j_euler_rates(f64(yaw), f64(pitch), f64(roll), w)
    assert isinstance(r, rot.EulerRates)
    np.testing.assert_allclose(np.array(r), rates_fd, rtol=0, atol=1e-7)


def test_quat_derivative_equals_half_quaternion_product_with_pure_rate():
    q = _unit_quat([0.3, -0.2, 0.8, 0.4])
    w = f64([0.1, -0.4, 0.25])
    # Written out from thesis (2.39).
    q0, q1, q2, q3 = q
    P, Q, R = w
    ref = 0.5 * np.array(
        [
            -(P * q1 + Q * q2 + R * q3),
            P * q0 + R * q2 - Q * q3,
            Q * q0 - R * q1 + P * q3,
            R * q0 + Q * q1 - P * q2,
        ]
    )
    np.testing.assert_allclose(np.asarray(rot.quat_derivative(q, w)), ref, rtol=0, atol=1e-16)
    half_prod = 0.5 * np.asarray(rot.quat_multiply(q, np.concatenate([[0.0], w])))
    np.testing.assert_allclose(ref, half_prod, rtol=0, atol=1e-16)


# ---------------------------------------------------------------------------
# Differentiation, vmap, jit, recompiles, errors
# ---------------------------------------------------------------------------
def _central_fd_jacobian(f, x, h):
    x = np.asarray(x, dtype=np.float64)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e.flat[i] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1).reshape(np.shape(f(x)) + x.shape)


def test_dcm_to_quat_and_quat_to_euler_gradients_match_finite_differences():
    C = Rotation.from_euler("ZYX", [0.7, -0.4, 2.1]).as_matrix()
    J = np.asarray(jax.jit(jax.jacfwd(rot.dcm_to_quat))(jnp.asarray(C)))
    assert np.all(np.isfinite(J))
    np.testing.assert_allclose(J, _central_fd_jacobian(j_dcm_to_quat, C, 1e-6), rtol=0, atol=1e-8)
    q = np.asarray(j_dcm_to_quat(C))
    Je = np.asarray(jax.jit(jax.jacrev(lambda x: jnp.stack(rot.quat_to_euler(x))))(jnp.asarray(q)))
    Je_fd = _central_fd_jacobian(lambda x: np.array(j_quat_to_euler(x)), q, 1e-6)
    np.testing.assert_allclose(Je, Je_fd, rtol=0, atol=1e-8)


def test_vmap_equals_loop_and_jit_equals_no_jit():
    rng = np.random.default_rng(7)
    n = 12
    angles = rng.uniform([-3.0, -1.5, -3.0], [3.0, 1.5, 3.0], size=(n, 3))
    Cs = np.asarray(jax.vmap(rot.euler_to_dcm)(angles[:, 0], angles[:, 1], angles[:, 2]))
    # Add the half turns so every branch of dcm_to_quat is in the batch.
    half_turns = [np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])]
    Cs = np.concatenate([Cs, np.stack(half_turns)])
    qs = np.asarray(jax.vmap(rot.dcm_to_quat)(Cs))
    es = np.asarray(jnp.stack(jax.vmap(rot.dcm_to_euler)(Cs), axis=-1))
    for i in range(n):
        C_i = rot.euler_to_dcm(*angles[i])
        np.testing.assert_allclose(Cs[i], np.asarray(C_i), rtol=0, atol=1e-15)
        np.testing.assert_allclose(Cs[i], np.asarray(j_euler_to_dcm(*angles[i])), rtol=0, atol=1e-15)
    for i in range(len(Cs)):
        np.testing.assert_allclose(qs[i], np.asarray(rot.dcm_to_quat(Cs[i])), rtol=0, atol=1e-15)
        np.testing.assert_allclose(qs[i], np.asarray(j_dcm_to_quat(Cs[i])), rtol=0, atol=1e-15)
        np.testing.assert_allclose(es[i], np.array(j_dcm_to_euler(Cs[i])), rtol=0, atol=1e-15)
    phis = rng.normal(size=(5, 3)) * np.array([[1.0], [1e-2], [1e-4], [1e-8], [0.0]])
    Rs = np.asarray(jax.vmap(rot.rotation_vector_to_dcm)(phis))
    for i in range(5):
        np.testing.assert_allclose(Rs[i], np.asarray(j_rotvec_to_dcm(phis[i])), rtol=0, atol=1e-15)


def test_repeated_calls_with_new_values_do_not_recompile():
    j_dcm_to_quat(np.eye(3))
    before = j_dcm_to_quat._cache_size()
    for C in (np.diag([1.0, -1.0, -1.0]), Rotation.from_euler("ZYX", [1.0, 0.2, -0.3]).as_matrix()):
        j_dcm_to_quat(f64(C))
    assert j_dcm_to_quat._cache_size() == before


def test_outputs_are_float64():
    C = rot.euler_to_dcm(0.1, 0.2, 0.3)
    assert C.dtype == jnp.float64
    assert rot.dcm_to_quat(C).dtype == jnp.float64
    assert rot.euler_to_quat(0, 0, 0).dtype == jnp.float64  # integer input promoted
    assert rot.rotation_vector_to_quat(jnp.zeros(3)).dtype == jnp.float64


@pytest.mark.parametrize(
    "call, needle",
    [
        (lambda: rot.skew(np.zeros(4)), "'v'"),
        (lambda: rot.unskew(np.zeros(3)), "'M'"),
        (lambda: rot.euler_to_dcm(np.zeros(2), 0.0, 0.0), "'yaw_rad'"),
        (lambda: rot.dcm_to_quat(np.eye(4)), "'C_bl'"),
        (lambda: rot.quat_rotate(np.zeros(3), np.zeros(3)), "'q'"),
        (lambda: rot.dcm_derivative(np.eye(3), np.zeros(3), np.zeros(4)), "'omega_il_l_radps'"),
        (lambda: rot.orthonormalize_symmetric(np.eye(3), n_iter=0), "n_iter"),
        (lambda: rot.orthonormalize_symmetric(np.eye(3), n_iter=2.0), "n_iter"),
    ],
)
def test_bad_shapes_and_options_raise_value_error_naming_argument(call, needle):
    with pytest.raises(ValueError, match=needle):
        call()


def test_dcm_to_rotation_vector_inverts_rodrigues_including_small_and_near_pi_angles():
    rng = np.random.default_rng(5)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0.0, 3.1, 190), [0.0, 1e-9, 1e-7, 1e-5, 1e-3, 3.14, 3.1415, 0.5, 1.0, 2.0]])
    for ax, th in zip(axes, angles):
        phi = th * ax
        back = np.asarray(rot.dcm_to_rotation_vector(rot.rotation_vector_to_dcm(jnp.asarray(phi))))
        np.testing.assert_allclose(back, phi, rtol=0, atol=2e-12 if th < 3.0 else 1e-9)
    # finite gradient at zero, equal to the identity (d log(expm(skew φ)) / dφ = I at φ = 0)
    J = jax.jacfwd(lambda p: rot.dcm_to_rotation_vector(rot.rotation_vector_to_dcm(p)))(jnp.zeros(3))
    np.testing.assert_allclose(np.asarray(J), np.eye(3), atol=1e-12)
    with pytest.raises(ValueError, match="C"):
        rot.dcm_to_rotation_vector(jnp.eye(2))


def test_solve_3x3_equals_numpy_solve_and_contains_no_lapack_call():
    """Cramer's rule against LAPACK (numpy.linalg.solve) on random matrices of condition 1 … 1e4, and on
    averages of DCMs as the IMU sample construction uses; vmapped it compiles to plain arithmetic."""
    rng = np.random.default_rng(3)
    for cond in (1.0, 10.0, 1e2, 1e4):
        for _ in range(20):
            U, _r = np.linalg.qr(rng.normal(size=(3, 3)))
            V, _r = np.linalg.qr(rng.normal(size=(3, 3)))
            A = U @ np.diag([1.0, cond**0.5, cond]) @ V.T * rng.uniform(0.1, 10.0)
            b = rng.normal(size=3) * rng.uniform(0.1, 100.0)
            x_ref = np.linalg.solve(A, b)
            x = np.asarray(rot.solve_3x3(A, b))
            # forward error bound of a backward-stable solve: a few ulp × condition number
            assert np.linalg.norm(x - x_ref) <= 20.0 * cond * 2.2e-16 * np.linalg.norm(x_ref), (cond, x, x_ref)
    C0 = np.asarray(rot.euler_to_dcm(0.3, 0.2, -0.1))
    Cm = np.asarray(rot.euler_to_dcm(0.31, 0.19, -0.08))
    C1 = np.asarray(rot.euler_to_dcm(0.32, 0.18, -0.06))
    M, b = (C0 + 4.0 * Cm + C1) / 6.0, np.array([0.3, -0.2, 9.8])
    np.testing.assert_allclose(rot.solve_3x3(M, b), np.linalg.solve(M, b), rtol=1e-14, atol=1e-14)
    many = jax.jit(jax.vmap(rot.solve_3x3))
    As = jnp.asarray(rng.normal(size=(64, 3, 3)) + 3.0 * np.eye(3))
    bs = jnp.asarray(rng.normal(size=(64, 3)))
    np.testing.assert_allclose(many(As, bs), np.linalg.solve(np.asarray(As), np.asarray(bs)[..., None])[..., 0],
                               rtol=1e-11, atol=1e-12)  # fmt: skip
    text = many.lower(As, bs).compile().as_text()
    assert "ENTRY" in text and 'custom_call_target="lapack' not in text
    with pytest.raises(ValueError, match="solve_3x3: A must have shape"):
        rot.solve_3x3(np.eye(4), np.ones(4))


# --- value checks on concrete arguments ----------------------------------------------------


@pytest.mark.parametrize(
    "call, needle",
    [
        (lambda: rot.quat_to_dcm(np.zeros(4)), "quat_to_dcm: argument 'q' must be a non-zero quaternion"),
        (lambda: rot.quat_to_euler(np.zeros(4)), "quat_to_euler: argument 'q' must be a non-zero quaternion"),
        (lambda: rot.quat_normalize(jnp.zeros(4)), "quat_normalize: argument 'q' must be a non-zero quaternion"),
        (lambda: rot.quat_rotate(np.zeros(4), np.ones(3)), "quat_rotate: argument 'q' must be a non-zero"),
        (lambda: rot.quat_to_dcm(np.array([1.0, np.nan, 0.0, 0.0])), "quat_to_dcm: argument 'q' must be finite"),
        (lambda: rot.quat_rotate(np.array([1.0, 0, 0, 0]), [np.inf, 0, 0]), "quat_rotate: argument 'v_b' must be finite"),
        (lambda: rot.euler_to_dcm(np.nan, 0.0, 0.0), "euler_to_dcm: argument 'yaw_rad' must be finite"),
        (lambda: rot.dcm_to_quat(np.zeros((3, 3))), r"dcm_to_quat: argument 'C_bl' must be a rotation matrix \(det = \+1\), got det = 0"),
        (lambda: rot.dcm_to_euler(np.diag([1.0, 1.0, -1.0])), "dcm_to_euler: argument 'C_bl' must be a rotation matrix"),
        (lambda: rot.dcm_to_rotation_vector(-np.eye(3)), "dcm_to_rotation_vector: argument 'C' must be a rotation"),
        (lambda: rot.orthonormalize(np.ones((3, 3))), "orthonormalize: argument 'C' must be a rotation matrix"),
        (lambda: rot.rotation_vector_to_dcm([0.0, np.nan, 0.0]), "rotation_vector_to_dcm: argument 'phi_vec' must be finite"),
        (lambda: rot.solve_3x3(np.ones((3, 3)), np.ones(3)), r"solve_3x3: A is singular \(det = 0\)"),
        (lambda: rot.solve_3x3(np.eye(3), [1.0, np.nan, 0.0]), "solve_3x3: b must be finite"),
    ],
)
def test_bad_concrete_values_raise_value_error_naming_argument(call, needle):
    with pytest.raises(ValueError, match=needle):
        call()


def test_traced_values_are_not_checked_and_jit_gives_the_eager_numbers():
    # inside jit the value is unknown: a zero quaternion gives the zero matrix (homogeneous form),
    # quat_normalize gives NaN, a zero DCM passes -- no error is raised while tracing
    np.testing.assert_array_equal(np.asarray(j_quat_to_dcm(jnp.zeros(4))), np.zeros((3, 3)))
    assert np.all(np.isnan(np.asarray(jax.jit(rot.quat_normalize)(jnp.zeros(4)))))
    jax.jit(rot.dcm_to_quat)(jnp.zeros((3, 3)))
    jax.vmap(rot.quat_to_dcm)(jnp.zeros((2, 4)))
    # the checks do not change the numbers: eager (checked) equals jitted (unchecked) on valid input
    q = np.array([0.9, 0.1, -0.3, 0.2])
    np.testing.assert_allclose(np.asarray(rot.quat_to_dcm(q)), np.asarray(j_quat_to_dcm(q)), rtol=0, atol=1e-15)
    C = np.asarray(rot.euler_to_dcm(0.3, -0.2, 1.1))
    np.testing.assert_allclose(np.asarray(rot.dcm_to_quat(C)), np.asarray(j_dcm_to_quat(C)), rtol=0, atol=1e-15)
    # a non-unit quaternion is allowed (|q|² times the rotation, as documented)
    np.testing.assert_allclose(np.asarray(rot.quat_to_dcm(2.0 * q / np.linalg.norm(q))),
                               4.0 * np.asarray(rot.quat_to_dcm(q / np.linalg.norm(q))), atol=1e-14)
