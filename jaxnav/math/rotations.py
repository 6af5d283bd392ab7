"""Attitude mathematics: Euler angles, direction cosine matrices, quaternions.

Conventions (thesis §2.1.1–§2.1.3, §2.4.3):

* Local frame L is north–east–down (NED); body frame B has x along the nose,
  y along the right wing, z down.
* Euler angles are yaw ψ, pitch θ, roll φ in the aerospace 3-2-1 sequence:
  starting from L, rotate by ψ about z, then by θ about the new y, then by φ
  about the new x to reach B.
* ``C_bl`` is the direction cosine matrix (DCM) that maps body-frame
  components into local-frame components, ``v_L = C_bl @ v_B`` (the thesis'
  CBL). Its transpose ``C_lb`` maps local into body.
* Quaternions are scalar-first, ``q = (q0, q1, q2, q3)``, of unit norm, with
  the Hamilton product of thesis (2.35). A quaternion represents the same
  rotation as ``C_bl``: ``v_L = q ⊗ (0, v_B) ⊗ q*`` (thesis (2.36)–(2.37)),
  so ``q = (cos(ϑ/2), sin(ϑ/2) n)`` rotates by ϑ about the body axis n.

Every function works on ONE attitude (shapes (), (3,), (3, 3), (4,)); use
``jax.vmap`` to batch. Shapes are checked when the function is traced and a
wrong one raises ``ValueError`` naming the argument.

Values are checked when they are concrete (a Python number, a NumPy array, a
JAX array outside ``jit``): a non-finite entry, a zero quaternion where a
rotation is meant (:func:`quat_to_dcm`, :func:`quat_to_euler`,
:func:`quat_rotate`, :func:`quat_normalize`) and a matrix with det ≤ 0 where
a rotation is meant (:func:`dcm_to_euler`, :func:`dcm_to_quat`,
:func:`dcm_to_rotation_vector`, :func:`orthonormalize`) raise ``ValueError``
naming the argument. Traced values (inside ``jit``, ``vmap``, ``grad``,
``lax.scan``) cannot be inspected and are not checked, so compiled code pays
nothing: there a zero quaternion gives the zero matrix from
:func:`quat_to_dcm` (the homogeneous form, |q|² times a rotation) and NaN
from :func:`quat_normalize`, and non-finite inputs give non-finite outputs.
All functions are free of
Python branching on values, so they can be jitted, vmapped and differentiated;
the rotation-vector functions switch to Taylor series near zero angle with
``jnp.where`` on a clamped angle so that their gradients stay finite at zero.

Re-orthonormalisation: the thesis' strapdown mechanisation integrates
``C_bl`` with thesis (2.15) and restores orthonormality with the Gram–Schmidt
process at every integration step (thesis §2.1.3). :func:`orthonormalize`
is that Gram–Schmidt step and is the default that jaxnav's INS uses.
:func:`orthonormalize_symmetric` is an alternative that converges to the
nearest rotation matrix (it spreads the correction over all three rows
instead of keeping the first row's direction).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav._concrete import concrete

__all__ = [
    "EulerAngles",
    "EulerRates",
    "skew",
    "unskew",
    "euler_to_dcm",
    "dcm_to_euler",
    "euler_to_quat",
    "quat_to_euler",
    "quat_to_dcm",
    "dcm_to_quat",
    "quat_multiply",
    "quat_conjugate",
    "quat_normalize",
    "quat_rotate",
    "dcm_derivative",
    "quat_derivative",
    "euler_rates",
    "orthonormalize",
    "orthonormalize_symmetric",
    "rotation_vector_to_dcm",
    "dcm_to_rotation_vector",
    "rotation_vector_to_quat",
    "solve_3x3",
]


class EulerAngles(NamedTuple):
    """Aerospace 3-2-1 Euler angles of the body frame relative to L.

    Attributes:
        yaw_rad: () float64, yaw ψ [rad], in (−π, π] when produced by jaxnav.
        pitch_rad: () float64, pitch θ [rad], in [−π/2, π/2].
        roll_rad: () float64, roll φ [rad], in (−π, π].
    """

    yaw_rad: jax.Array
    pitch_rad: jax.Array
    roll_rad: jax.Array


class EulerRates(NamedTuple):
    """Time derivatives of the 3-2-1 Euler angles.

    Attributes:
        yaw_rate_radps: () float64, ψ̇ [rad/s].
        pitch_rate_radps: () float64, θ̇ [rad/s].
        roll_rate_radps: () float64, φ̇ [rad/s].
    """

    yaw_rate_radps: jax.Array
    pitch_rate_radps: jax.Array
    roll_rate_radps: jax.Array


# ---------------------------------------------------------------------------
# Input handling
# ---------------------------------------------------------------------------


def _as_float(x) -> jax.Array:
    """``x`` as a JAX array with a floating dtype (integers become float64)."""
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.inexact):
        x = x.astype(jnp.float64)
    return x


def _checked(func: str, name: str, x, shape: tuple[int, ...], *, kind: str | None = None) -> jax.Array:
    """``x`` as a float array, raising ``ValueError`` for a wrong shape or a bad concrete value.

    Concrete values (module docs) must be finite; ``kind="quaternion"`` also
    asks for a non-zero norm, ``kind="rotation"`` for det > 0. Traced values
    are only shape-checked.
    """
    x = _as_float(x)
    if x.shape != shape:
        raise ValueError(
            f"{func}: argument {name!r} must have shape {shape} (one attitude; use "
            f"jax.vmap for batches), got shape {x.shape}"
        )
    v = concrete(x)
    if v is None:
        return x
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{func}: argument {name!r} must be finite, got {v.tolist()!r}")
    if kind == "quaternion" and not np.any(v != 0.0):
        raise ValueError(
            f"{func}: argument {name!r} must be a non-zero quaternion (a rotation), got {v.tolist()!r}"
        )
    if kind == "rotation":
        det = float(np.linalg.det(v.astype(np.float64)))
        if not det > 0.0:
            raise ValueError(
                f"{func}: argument {name!r} must be a rotation matrix (det = +1), got det = {det:.6g}: "
                f"{v.tolist()!r}"
            )
    return x


# ---------------------------------------------------------------------------
# Cross-product matrix
# ---------------------------------------------------------------------------


def skew(v) -> jax.Array:
    """The cross-product (skew-symmetric) matrix of a 3-vector.

    ``skew(v) @ w == v × w`` for every w:

        skew(v) = [[ 0,  −v3,  v2],
                   [ v3,  0,  −v1],
                   [−v2,  v1,  0 ]]

    This is the Ω (W) matrix of thesis (2.13)–(2.15).

    Args:
        v: (3,) vector, any unit (the matrix carries the same unit).

    Returns:
        (3, 3) skew-symmetric matrix.
    """
    v = _checked("skew", "v", v, (3,))
    z = jnp.zeros_like(v[0])
    return jnp.stack(
        [
            jnp.stack([z, -v[2], v[1]]),
            jnp.stack([v[2], z, -v[0]]),
            jnp.stack([-v[1], v[0], z]),
        ]
    )


def unskew(M) -> jax.Array:
    """The vector of a skew-symmetric matrix, the inverse of :func:`skew`.

    Returns ``v = (M32, M13, M21)``, averaged with the mirrored entries
    ``(−M23, −M31, −M12)`` so that only the skew-symmetric part of ``M``
    contributes: ``v = unskew(½(M − Mᵀ))``.

    Args:
        M: (3, 3) matrix, ideally skew-symmetric.

    Returns:
        (3,) vector with ``skew(v) == ½(M − Mᵀ)``.
    """
    M = _checked("unskew", "M", M, (3, 3))
    return 0.5 * jnp.stack([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])


# ---------------------------------------------------------------------------
# Euler angles and DCM
# ---------------------------------------------------------------------------


def euler_to_dcm(yaw_rad, pitch_rad, roll_rad) -> jax.Array:
    """Body-to-local DCM ``C_bl`` from 3-2-1 Euler angles, thesis (2.8).

    ``C_bl = R3(ψ)ᵀ R2(θ)ᵀ R1(φ)ᵀ`` with R1, R2, R3 the frame rotations about
    x, y, z (thesis (2.8) multiplies them out):

        C_bl = [[cθcψ, −cφsψ + sφsθcψ,  sφsψ + cφsθcψ],
                [cθsψ,  cφcψ + sφsθsψ, −sφcψ + cφsθsψ],
                [ −sθ,  sφcθ,            cφcθ          ]]

    Args:
        yaw_rad: () yaw ψ [rad].
        pitch_rad: () pitch θ [rad].
        roll_rad: () roll φ [rad].

    Returns:
        (3, 3) ``C_bl``, with ``v_L = C_bl @ v_B``.
    """
    psi = _checked("euler_to_dcm", "yaw_rad", yaw_rad, ())
    theta = _checked("euler_to_dcm", "pitch_rad", pitch_rad, ())
    phi = _checked("euler_to_dcm", "roll_rad", roll_rad, ())
    cps, sps = jnp.cos(psi), jnp.sin(psi)
    cth, sth = jnp.cos(theta), jnp.sin(theta)
    cph, sph = jnp.cos(phi), jnp.sin(phi)
    return jnp.stack(
        [
            jnp.stack([cth * cps, -cph * sps + sph * sth * cps, sph * sps + cph * sth * cps]),
            jnp.stack([cth * sps, cph * cps + sph * sth * sps, -sph * cps + cph * sth * sps]),
            jnp.stack([-sth, sph * cth, cph * cth]),
        ]
    )


def dcm_to_euler(C_bl) -> EulerAngles:
    """3-2-1 Euler angles from the body-to-local DCM, thesis (2.9).

    Thesis (2.9) reads (c_ij one-based)

        ψ = atan2(c21, c11),   θ = −asin(c31),   φ = atan2(c32, c33).

    jaxnav evaluates the same angles in a form that stays accurate up to and
    at gimbal lock (|θ| = π/2):

        ψ = atan2(c21, c11)
        θ = atan2(−c31, √(c32² + c33²))
        φ = atan2(sin ψ c13 − cos ψ c23,  cos ψ c22 − sin ψ c12)

    For an orthonormal C these equal thesis (2.9): √(c32² + c33²) = cos θ =
    √(1 − c31²), and the roll arguments are row 2 of R3(ψ) C_bl, which is
    (0, cos φ, −sin φ). The reasons for the change: −asin(c31) loses about
    half the digits as |c31| → 1 (an error of 1e-16/δ at θ = π/2 − δ), while
    the atan2 form does not and needs no clipping; and at gimbal lock, where
    c11 = c21 = c32 = c33 = 0 and only ψ ∓ φ is defined, (2.9) returns
    ψ = φ = 0 (atan2(0, 0)) and loses the attitude, while here ψ = 0 and φ
    carries ψ ∓ φ, so ``euler_to_dcm(*dcm_to_euler(C))`` reproduces C to
    rounding at every attitude. Away from |θ| = π/2 the two forms agree to
    rounding. The result is finite for any finite C.

    Args:
        C_bl: (3, 3) body-to-local DCM.

    Returns:
        :class:`EulerAngles` (yaw ψ ∈ (−π, π], pitch θ ∈ [−π/2, π/2],
        roll φ ∈ (−π, π]) [rad]; unpacks as ``yaw, pitch, roll``.
    """
    C = _checked("dcm_to_euler", "C_bl", C_bl, (3, 3), kind="rotation")
    return _euler_from_dcm_elements(C)


def _euler_from_dcm_elements(C) -> EulerAngles:
    yaw = jnp.arctan2(C[1, 0], C[0, 0])
    pitch = jnp.arctan2(-C[2, 0], jnp.sqrt(C[2, 1] * C[2, 1] + C[2, 2] * C[2, 2]))
    s, c = jnp.sin(yaw), jnp.cos(yaw)
    roll = jnp.arctan2(s * C[0, 2] - c * C[1, 2], c * C[1, 1] - s * C[0, 1])
    return EulerAngles(yaw, pitch, roll)


# ---------------------------------------------------------------------------
# Quaternions
# ---------------------------------------------------------------------------


def euler_to_quat(yaw_rad, pitch_rad, roll_rad) -> jax.Array:
    """Unit quaternion from 3-2-1 Euler angles, thesis (2.38).

    With half angles (ψ/2, θ/2, φ/2) and c·, s· their cosines and sines:

        q0 = cφ cθ cψ + sφ sθ sψ
        q1 = sφ cθ cψ − cφ sθ sψ
        q2 = cφ sθ cψ + sφ cθ sψ
        q3 = cφ cθ sψ − sφ sθ cψ

    It is the product ``q_ψ ⊗ q_θ ⊗ q_φ`` of the three elementary rotations
    and represents the same rotation as :func:`euler_to_dcm`. No sign is
    imposed on q0 (it is ≥ 0 for angles within their principal ranges except
    on the boundary).

    Args:
        yaw_rad: () yaw ψ [rad].
        pitch_rad: () pitch θ [rad].
        roll_rad: () roll φ [rad].

    Returns:
        (4,) scalar-first unit quaternion (body → local).
    """
    psi = _checked("euler_to_quat", "yaw_rad", yaw_rad, ())
    theta = _checked("euler_to_quat", "pitch_rad", pitch_rad, ())
    phi = _checked("euler_to_quat", "roll_rad", roll_rad, ())
    cps, sps = jnp.cos(0.5 * psi), jnp.sin(0.5 * psi)
    cth, sth = jnp.cos(0.5 * theta), jnp.sin(0.5 * theta)
    cph, sph = jnp.cos(0.5 * phi), jnp.sin(0.5 * phi)
    return jnp.stack(
        [
            cph * cth * cps + sph * sth * sps,
            sph * cth * cps - cph * sth * sps,
            cph * sth * cps + sph * cth * sps,
            cph * cth * sps - sph * sth * cps,
        ]
    )


def quat_to_euler(q) -> EulerAngles:
    """3-2-1 Euler angles from a quaternion, thesis (2.40).

    Thesis (2.40) is thesis (2.9) applied to the elements of
    :func:`quat_to_dcm`:

        ψ = atan2(2(q1q2 + q0q3), q0² + q1² − q2² − q3²)
        θ = asin(−2(q1q3 − q0q2))
        φ = atan2(2(q2q3 + q0q1), q0² − q1² − q2² + q3²)

    jaxnav evaluates it as ``dcm_to_euler(quat_to_dcm(q))``, i.e. with the
    gimbal-lock-safe forms described in :func:`dcm_to_euler`; the values
    agree with the lines above to rounding away from |θ| = π/2. Every
    argument is homogeneous of degree 2 in q, so the angles do not depend on
    |q| (a slowly drifting norm does not bias the pitch, as it would in the
    asin form).

    Args:
        q: (4,) scalar-first quaternion (body → local), non-zero.

    Returns:
        :class:`EulerAngles` [rad].
    """
    q = _checked("quat_to_euler", "q", q, (4,), kind="quaternion")
    return _euler_from_dcm_elements(quat_to_dcm(q))


def quat_to_dcm(q) -> jax.Array:
    """Body-to-local DCM of a unit quaternion.

    The matrix of ``v ↦ q ⊗ (0, v) ⊗ q*`` (thesis (2.36)):

        C_bl = [[q0²+q1²−q2²−q3², 2(q1q2 − q0q3),   2(q1q3 + q0q2)],
                [2(q1q2 + q0q3),   q0²−q1²+q2²−q3², 2(q2q3 − q0q1)],
                [2(q1q3 − q0q2),   2(q2q3 + q0q1),   q0²−q1²−q2²+q3²]]

    consistent with thesis (2.40) read through thesis (2.9). The homogeneous
    form is used: for a non-unit q the result is |q|² times a rotation, so
    normalise first (:func:`quat_normalize`) if |q| may have drifted.

    Args:
        q: (4,) scalar-first unit quaternion (body → local).

    Returns:
        (3, 3) ``C_bl``.

    Raises:
        ValueError: for a shape other than (4,), or a concrete ``q`` that is
            zero or not finite (a traced zero ``q`` gives the zero matrix).
    """
    q = _checked("quat_to_dcm", "q", q, (4,), kind="quaternion")
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    q00, q11, q22, q33 = q0 * q0, q1 * q1, q2 * q2, q3 * q3
    q01, q02, q03 = q0 * q1, q0 * q2, q0 * q3
    q12, q13, q23 = q1 * q2, q1 * q3, q2 * q3
    return jnp.stack(
        [
            jnp.stack([q00 + q11 - q22 - q33, 2.0 * (q12 - q03), 2.0 * (q13 + q02)]),
            jnp.stack([2.0 * (q12 + q03), q00 - q11 + q22 - q33, 2.0 * (q23 - q01)]),
            jnp.stack([2.0 * (q13 - q02), 2.0 * (q23 + q01), q00 - q11 - q22 + q33]),
        ]
    )


def dcm_to_quat(C_bl) -> jax.Array:
    """Unit quaternion (q0 ≥ 0) of a body-to-local DCM, branch-free.

    From :func:`quat_to_dcm`, the symmetric matrix K with K_ij = 4 q_i q_j is

        K = [[1+c11+c22+c33, c32−c23,       c13−c31,       c21−c12      ],
             [c32−c23,       1+c11−c22−c33, c12+c21,       c13+c31      ],
             [c13−c31,       c12+c21,       1−c11+c22−c33, c23+c32      ],
             [c21−c12,       c13+c31,       c23+c32,       1−c11−c22+c33]]

    Any row k gives ``q = K[k] / (4 |q_k|)`` with ``4 |q_k| = 2 √K_kk``. The
    row with the largest diagonal is taken (Shepperd, J. Guidance and
    Control 1(3), 1978): its divisor is at least 2 for a rotation
    (the diagonals sum to 4), so the result is accurate at every attitude,
    180° rotations included. The row is chosen with ``argmax`` and a one-hot
    product (no Python branch, gradients only through the chosen row), and
    the sign is then set so that q0 ≥ 0 (``q`` and ``−q`` are the same
    rotation).

    For a matrix that is not exactly orthonormal the result is close to, but
    not the same as, the quaternion of the nearest rotation; normalise the
    output or the input if that matters.

    Args:
        C_bl: (3, 3) body-to-local DCM.

    Returns:
        (4,) scalar-first unit quaternion with q0 ≥ 0.
    """
    C = _checked("dcm_to_quat", "C_bl", C_bl, (3, 3), kind="rotation")
    c11, c22, c33 = C[0, 0], C[1, 1], C[2, 2]
    d0 = 1.0 + c11 + c22 + c33
    d1 = 1.0 + c11 - c22 - c33
    d2 = 1.0 - c11 + c22 - c33
    d3 = 1.0 - c11 - c22 + c33
    a01 = C[2, 1] - C[1, 2]
    a02 = C[0, 2] - C[2, 0]
    a03 = C[1, 0] - C[0, 1]
    s12 = C[0, 1] + C[1, 0]
    s13 = C[0, 2] + C[2, 0]
    s23 = C[1, 2] + C[2, 1]
    K = jnp.stack(
        [
            jnp.stack([d0, a01, a02, a03]),
            jnp.stack([a01, d1, s12, s13]),
            jnp.stack([a02, s12, d2, s23]),
            jnp.stack([a03, s13, s23, d3]),
        ]
    )
    diag = jnp.stack([d0, d1, d2, d3])
    onehot = (jnp.arange(4) == jnp.argmax(diag)).astype(C.dtype)
    row = onehot @ K
    d_sel = onehot @ diag
    # A rotation has max diagonal >= 1; the floor only guards garbage input.
    q = row / (2.0 * jnp.sqrt(jnp.maximum(d_sel, 1e-300)))
    return jnp.where(q[0] < 0.0, -q, q)


def quat_multiply(p, q) -> jax.Array:
    """Hamilton product ``p ⊗ q`` of scalar-first quaternions, thesis (2.35).

        p ⊗ q = (p0 q0 − p⃗·q⃗,  p0 q⃗ + q0 p⃗ + p⃗ × q⃗)

    Composition: ``quat_to_dcm(p ⊗ q) == quat_to_dcm(p) @ quat_to_dcm(q)``,
    e.g. ``q_bl = q_ml ⊗ q_bm`` for body → M → local.

    Args:
        p: (4,) quaternion.
        q: (4,) quaternion.

    Returns:
        (4,) quaternion ``p ⊗ q``.
    """
    p = _checked("quat_multiply", "p", p, (4,))
    q = _checked("quat_multiply", "q", q, (4,))
    p0, pv = p[0], p[1:]
    q0, qv = q[0], q[1:]
    s = p0 * q0 - jnp.dot(pv, qv)
    v = p0 * qv + q0 * pv + jnp.cross(pv, qv)
    return jnp.concatenate([s[None], v])


def quat_conjugate(q) -> jax.Array:
    """Quaternion conjugate ``q* = (q0, −q1, −q2, −q3)`` (thesis (2.34)).

    For a unit quaternion this is the inverse: it represents ``C_lb = C_blᵀ``.

    Args:
        q: (4,) quaternion.

    Returns:
        (4,) conjugate quaternion.
    """
    q = _checked("quat_conjugate", "q", q, (4,))
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quat_normalize(q) -> jax.Array:
    """``q / |q|``, restoring the unit norm (the quaternion's one constraint).

    Args:
        q: (4,) non-zero quaternion.

    Returns:
        (4,) unit quaternion with the same direction as ``q``.

    Raises:
        ValueError: for a concrete ``q`` that is zero or not finite (a traced
            zero ``q`` gives NaN).
    """
    q = _checked("quat_normalize", "q", q, (4,), kind="quaternion")
    return q / jnp.sqrt(jnp.dot(q, q))


def quat_rotate(q, v_b) -> jax.Array:
    """Resolve a body-frame vector in the local frame: ``v_L = q ⊗ (0, v_B) ⊗ q*``.

    Thesis (2.36). Evaluated without forming the products, for unit q and
    u = (q1, q2, q3):

        v_L = v_B + 2 q0 (u × v_B) + 2 u × (u × v_B)

    which equals ``quat_to_dcm(q) @ v_b``.

    Args:
        q: (4,) scalar-first unit quaternion (body → local).
        v_b: (3,) vector in body axes, any unit.

    Returns:
        (3,) the same vector in local (NED) axes, same unit.
    """
    q = _checked("quat_rotate", "q", q, (4,), kind="quaternion")
    v = _checked("quat_rotate", "v_b", v_b, (3,))
    u = q[1:]
    t = jnp.cross(u, v)
    return v + 2.0 * q[0] * t + 2.0 * jnp.cross(u, t)


# ---------------------------------------------------------------------------
# Kinematics
# ---------------------------------------------------------------------------


def dcm_derivative(C_bl, omega_ib_b_radps, omega_il_l_radps) -> jax.Array:
    """Strapdown attitude kinematics, thesis (2.15).

        Ċ_bl = C_bl Ω_ib − Ω_il C_bl

    with Ω_ib = skew(ω_ib^B) (body rate relative to inertial space in body
    axes, what the gyros measure) and Ω_il = skew(ω_il^L) (rate of L relative
    to inertial space in L axes: earth rate plus transport rate). For
    constant rates the solution is
    ``C(t) = expm(−Ω_il t) C(0) expm(Ω_ib t)``.

    Args:
        C_bl: (3, 3) body-to-local DCM.
        omega_ib_b_radps: (3,) ω_ib in body axes [rad/s].
        omega_il_l_radps: (3,) ω_il in local axes [rad/s].

    Returns:
        (3, 3) Ċ_bl [1/s].
    """
    C = _checked("dcm_derivative", "C_bl", C_bl, (3, 3))
    w_ib = _checked("dcm_derivative", "omega_ib_b_radps", omega_ib_b_radps, (3,))
    w_il = _checked("dcm_derivative", "omega_il_l_radps", omega_il_l_radps, (3,))
    return C @ skew(w_ib) - skew(w_il) @ C


def quat_derivative(q, omega_lb_b_radps) -> jax.Array:
    """Quaternion kinematics, thesis (2.39): ``q̇ = ½ q ⊗ (0, ω)``.

    With ω = (P, Q, R) the body rate relative to L in body axes:

        q̇0 = −½ (P q1 + Q q2 + R q3)
        q̇1 =  ½ (P q0 + R q2 − Q q3)
        q̇2 =  ½ (Q q0 − R q1 + P q3)
        q̇3 =  ½ (R q0 + Q q1 − P q2)

    The norm is an invariant of the exact solution (q·q̇ = 0); a numerical
    integrator lets it drift slowly, see :func:`quat_normalize`.

    Args:
        q: (4,) scalar-first unit quaternion (body → local).
        omega_lb_b_radps: (3,) ω_lb in body axes [rad/s].

    Returns:
        (4,) q̇ [1/s].
    """
    q = _checked("quat_derivative", "q", q, (4,))
    w = _checked("quat_derivative", "omega_lb_b_radps", omega_lb_b_radps, (3,))
    q0, qv = q[0], q[1:]
    dq0 = -0.5 * jnp.dot(qv, w)
    dqv = 0.5 * (q0 * w + jnp.cross(qv, w))
    return jnp.concatenate([dq0[None], dqv])


def euler_rates(yaw_rad, pitch_rad, roll_rad, omega_lb_b_radps) -> EulerRates:
    """3-2-1 Euler-angle rates from body rates, thesis (6.19).

    With ω = (P, Q, R) the body rate relative to L in body axes:

        φ̇ = P + (Q sin φ + R cos φ) tan θ
        θ̇ = Q cos φ − R sin φ
        ψ̇ = (Q sin φ + R cos φ) / cos θ

    This inverts thesis (6.18) (P = φ̇ − ψ̇ sin θ, ...). Singular at
    |θ| = π/2 (gimbal lock); there the result is ±inf or NaN.

    Args:
        yaw_rad: () yaw ψ [rad] (does not enter the rates).
        pitch_rad: () pitch θ [rad].
        roll_rad: () roll φ [rad].
        omega_lb_b_radps: (3,) (P, Q, R) [rad/s].

    Returns:
        :class:`EulerRates` (ψ̇, θ̇, φ̇) [rad/s].
    """
    _checked("euler_rates", "yaw_rad", yaw_rad, ())
    theta = _checked("euler_rates", "pitch_rad", pitch_rad, ())
    phi = _checked("euler_rates", "roll_rad", roll_rad, ())
    w = _checked("euler_rates", "omega_lb_b_radps", omega_lb_b_radps, (3,))
    P, Q, R = w[0], w[1], w[2]
    sph, cph = jnp.sin(phi), jnp.cos(phi)
    qr = Q * sph + R * cph
    yaw_rate = qr / jnp.cos(theta)
    pitch_rate = Q * cph - R * sph
    # (Q sin φ + R cos φ) tan θ = ψ̇ sin θ: no tan (sin θ and cos θ are shared with the DCM when both are needed)
    roll_rate = P + yaw_rate * jnp.sin(theta)
    return EulerRates(yaw_rate, pitch_rate, roll_rate)


# ---------------------------------------------------------------------------
# Re-orthonormalisation
# ---------------------------------------------------------------------------


def orthonormalize(C) -> jax.Array:
    """Gram–Schmidt re-orthonormalisation of the rows of a DCM (thesis §2.1.3).

    The thesis restores the six orthonormality conditions of ``C_bl`` after
    every integration step with the Gram–Schmidt process on its rows; this is
    the default in jaxnav's INS. With r1, r2, r3 the rows of ``C``:

        e1 = r1 / |r1|
        e2 = (r2 − (r2·e1) e1) / |r2 − (r2·e1) e1|
        e3 = e1 × e2

    The third row is the cross product rather than a third projection step,
    so the result is always right-handed (det = +1); for an input close to a
    rotation it equals classical Gram–Schmidt of the third row. The process
    is not symmetric: row 1 keeps its direction and rows 2 and 3 absorb the
    correction. An exact rotation is returned unchanged (to rounding).

    Args:
        C: (3, 3) nearly orthonormal matrix with det > 0 (an integrated DCM).

    Returns:
        (3, 3) rotation matrix.
    """
    C = _checked("orthonormalize", "C", C, (3, 3), kind="rotation")
    r1, r2 = C[0], C[1]
    e1 = r1 / jnp.sqrt(jnp.dot(r1, r1))
    u2 = r2 - jnp.dot(r2, e1) * e1
    e2 = u2 / jnp.sqrt(jnp.dot(u2, u2))
    e3 = jnp.cross(e1, e2)
    return jnp.stack([e1, e2, e3])


def orthonormalize_symmetric(C, n_iter: int = 4) -> jax.Array:
    """Nearest rotation matrix by the Björck–Bowie (Newton–Schulz) iteration.

        C ← 1.5 C − 0.5 C Cᵀ C     (repeated ``n_iter`` times)

    which is C ← C − ½ (C Cᵀ − I) C, the first-order Björck–Bowie iteration
    (Björck & Bowie, SIAM J. Numer. Anal. 8(2), 1971; the Newton–Schulz
    iteration for the polar decomposition, Higham, *Functions of Matrices*,
    2008, ch. 8). It converges quadratically to the orthogonal polar factor
    of C (the rotation closest to C in the Frobenius norm) when the singular
    values of C lie in (0, √3); for a DCM with orthonormality error ε, k
    iterations leave an error of order ε^(2^k). Unlike :func:`orthonormalize`
    it treats all rows alike. jaxnav's INS uses :func:`orthonormalize` (the
    thesis' method) by default; this is the alternative.

    Args:
        C: (3, 3) nearly orthonormal matrix.
        n_iter: static number of iterations (int ≥ 1); 4 takes an error of
            1e-3 to rounding level.

    Returns:
        (3, 3) orthonormal matrix.
    """
    if isinstance(n_iter, bool) or not isinstance(n_iter, int) or n_iter < 1:
        raise ValueError(
            f"orthonormalize_symmetric: n_iter must be an integer >= 1, got {n_iter!r}"
        )
    C = _checked("orthonormalize_symmetric", "C", C, (3, 3))
    for _ in range(n_iter):  # static, small: unrolled
        C = 1.5 * C - 0.5 * (C @ (C.T @ C))
    return C


# ---------------------------------------------------------------------------
# Rotation vector
# ---------------------------------------------------------------------------

# Below this angle the rotation-vector coefficients use their Taylor series.
# With three terms the truncation error is below ϑ^6/5040 < 1e-21 there.
_SMALL_ANGLE_RAD = 1e-3


def _safe_angle(phi_vec):
    """Return (ϑ², ϑ_safe, small) with ϑ_safe clamped away from zero."""
    theta2 = jnp.dot(phi_vec, phi_vec)
    small = theta2 < _SMALL_ANGLE_RAD**2
    theta_safe = jnp.sqrt(jnp.where(small, 1.0, theta2))
    return theta2, theta_safe, small


def rotation_vector_to_dcm(phi_vec) -> jax.Array:
    """DCM of a rotation vector (Rodrigues' formula): ``C = expm(skew(φ))``.

        C = I + (sin ϑ / ϑ) Φ + ((1 − cos ϑ) / ϑ²) Φ²,   Φ = skew(φ), ϑ = |φ|

    i.e. a rotation by ϑ about the axis φ/ϑ. With ``C_bl(t+h) =
    C_bl(t) @ rotation_vector_to_dcm(ω_lb h)`` this is the exact attitude
    update for a constant body rate. (1 − cos ϑ)/ϑ² is evaluated as
    ½ (sin(ϑ/2)/(ϑ/2))² to avoid cancellation; below ϑ = 1e-3 rad both
    coefficients come from their Taylor series (1 − ϑ²/6 + ϑ⁴/120 and
    ½ − ϑ²/24 + ϑ⁴/720) selected with ``jnp.where`` on a clamped angle, so
    the value and its gradient are finite at φ = 0 (where dC/dφ_i =
    skew(e_i)).

    Args:
        phi_vec: (3,) rotation vector [rad].

    Returns:
        (3, 3) rotation matrix.
    """
    phi = _checked("rotation_vector_to_dcm", "phi_vec", phi_vec, (3,))
    theta2, th, small = _safe_angle(phi)
    half = 0.5 * th
    sinc_half = jnp.sin(half) / half
    a = jnp.where(small, 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0, jnp.sin(th) / th)
    b = jnp.where(
        small, 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0, 0.5 * sinc_half * sinc_half
    )
    P = skew(phi)
    return jnp.eye(3, dtype=phi.dtype) + a * P + b * (P @ P)


def dcm_to_rotation_vector(C) -> jax.Array:
    """Rotation vector φ of a rotation matrix, the inverse of :func:`rotation_vector_to_dcm` (ϑ = |φ| ≤ π).

    Via the quaternion q = (q0, u) = :func:`dcm_to_quat` (q0 ≥ 0):

        φ = 2 atan2(|u|, q0) u / |u|

    and for |u|² < 1e-12 the series (2/q0)(1 − |u|²/(3 q0²)) u, so the value
    and its gradient are finite at φ = 0.

    Args:
        C: (3, 3) rotation matrix.

    Returns:
        (3,) rotation vector [rad].
    """
    q = dcm_to_quat(_checked("dcm_to_rotation_vector", "C", C, (3, 3), kind="rotation"))
    u = q[1:]
    s2 = jnp.dot(u, u)
    small = s2 < 1e-12
    s = jnp.sqrt(jnp.where(small, 1.0, s2))
    scale = jnp.where(small, 2.0 / q[0] * (1.0 - s2 / (3.0 * q[0] * q[0])), 2.0 * jnp.arctan2(s, q[0]) / s)
    return scale * u


def rotation_vector_to_quat(phi_vec) -> jax.Array:
    """Unit quaternion of a rotation vector: ``q = (cos(ϑ/2), sin(ϑ/2) φ/ϑ)``.

    The same rotation as :func:`rotation_vector_to_dcm` (thesis (2.37) with
    axis φ/ϑ and angle ϑ = |φ|). sin(ϑ/2)/ϑ uses its Taylor series
    ½ − ϑ²/48 + ϑ⁴/3840 below ϑ = 1e-3 rad, selected with ``jnp.where`` on a
    clamped angle, so the gradient is finite at φ = 0.

    Args:
        phi_vec: (3,) rotation vector [rad].

    Returns:
        (4,) scalar-first unit quaternion (q0 ≥ 0 for ϑ ≤ π).
    """
    phi = _checked("rotation_vector_to_quat", "phi_vec", phi_vec, (3,))
    theta2, th, small = _safe_angle(phi)
    k = jnp.where(small, 0.5 - theta2 / 48.0 + theta2 * theta2 / 3840.0, jnp.sin(0.5 * th) / th)
    c = jnp.where(small, 1.0 - theta2 / 8.0 + theta2 * theta2 / 384.0, jnp.cos(0.5 * th))
    return jnp.concatenate([c[None], k * phi])


def solve_3x3(A, b) -> jax.Array:
    """x with A x = b for one 3 × 3 matrix, in closed form (Cramer's rule).

        A⁻¹ = adj(A) / det A,  adj(A) = [a₂ × a₃, a₃ × a₁, a₁ × a₂] (columns),

    with a₁, a₂, a₃ the rows of A, det A = a₁ · (a₂ × a₃). Its relative error
    is a few ulp times the condition number, like LU with pivoting, for the
    near-orthonormal matrices it is used on (averages of DCMs, the IMU
    sample construction of :mod:`jaxnav.sim` and
    :mod:`jaxnav.nav.trajectory`). It is plain elementwise arithmetic:
    vmapped over many draws it fuses with its neighbours, where
    ``jnp.linalg.solve`` calls LAPACK, whose batched kernel shares XLA's CPU
    thread pool with the other devices and stalls when several virtual CPU
    devices run large batches at once.

    Args:
        A: (3, 3) matrix (not singular; a concrete singular A raises, a
            traced one gives inf/NaN).
        b: (3,) right-hand side.

    Returns:
        (3,) solution x.

    Raises:
        ValueError: for wrong shapes, or concrete non-finite entries or a
            concrete A with det = 0.
    """
    A = jnp.asarray(A, dtype=jnp.float64)
    b = jnp.asarray(b, dtype=jnp.float64)
    if A.shape != (3, 3) or b.shape != (3,):
        raise ValueError(f"solve_3x3: A must have shape (3, 3) and b shape (3,), got {A.shape} and {b.shape}")
    for name, x in (("A", A), ("b", b)):
        v = concrete(x)
        if v is not None and not np.all(np.isfinite(v)):
            raise ValueError(f"solve_3x3: {name} must be finite, got {v.tolist()!r}")
    a = concrete(A)
    if a is not None and np.linalg.det(a) == 0.0:
        raise ValueError(f"solve_3x3: A is singular (det = 0): {a.tolist()!r}")
    c1 = jnp.cross(A[1], A[2])
    c2 = jnp.cross(A[2], A[0])
    c3 = jnp.cross(A[0], A[1])
    det = jnp.dot(A[0], c1)
    return (c1 * b[0] + c2 * b[1] + c3 * b[2]) / det
