"""Analytic INS error curves of the thesis' navigational validation (thesis §6.2).

The thesis validates its strapdown INS by running it with one sensor error
(or one initial error) at a time and comparing the error against closed-form
solutions of simplified error equations. This module holds those reference
curves as functions, for the tests, notebooks and plots.

**Along-track errors** (thesis §6.2.1; level flight along the equator, vertical
channel held, earth rate ignored). With the Schuler frequency ω_s = √(g/R)
(thesis (6.8): T_s = 2π√(R/g) ≈ 84 min) and t the time [s]:

* accelerometer bias b along the body x-axis, thesis (6.5)–(6.7):
  v_e = (b/ω_s) sin ω_s t,  s_e = (b/ω_s²)(1 − cos ω_s t),  θ_e = (b/g)(1 − cos ω_s t)
* initial pitch error θ_0, thesis (6.9)–(6.11):
  v_e = −θ_0 √(gR) sin ω_s t,  s_e = θ_0 R (cos ω_s t − 1),  θ_e = θ_0 cos ω_s t
* pitch-gyro (body y) bias ε, thesis (6.14)–(6.16):
  θ_e = (ε/ω_s) sin ω_s t,  v_e = ε R (cos ω_s t − 1),  s_e = ε R (sin(ω_s t)/ω_s − t)

s_e is the along-track position error [m] (estimate ahead of the truth > 0),
v_e the along-track velocity error [m/s], θ_e the pitch-angle error
θ_est − θ_true [rad].

**Cross-track errors** (thesis §6.2.2, (6.17)). The printed signs of (6.17) are
not legible in the source; :func:`cross_track_matrices` re-derives the
equations from the linear φ-angle error model of
:mod:`jaxnav.nav.error_model` for flight due east along the equator at speed V
(body x east, y south, z down). With s_e, v_e the position and velocity errors
along the body y-axis (right wing), φ_e, ψ_e the roll and yaw errors
(estimate − truth), Ω = W_e + V/R_E the angular rate of the local frame
(about north), f = −f_D the vertical specific force and R_N, R_E the
meridian and prime-vertical radii plus height:

    ṡ_e = v_e
    v̇_e = f φ_e − c s_e + b_ay,          c = (2W_e + V/R_E) V / R_N
    φ̇_e = −v_e / R_N + Ω ψ_e + b_gx
    ψ̇_e = −Ω φ_e − Ω s_e / R_N + b_gz

(b_gx, b_gz the x and z gyro biases [rad/s], b_ay the y accelerometer bias
[m/s²]). The thesis writes one radius R0 for both; on the WGS-84 ellipsoid
the cross-track (north–south) Schuler loop runs on R_N, which at the equator
is 0.7 % shorter than R_E = a (with one radius the curves move by up to 1 %
of their peaks over 5000 s). The Coriolis term c s_e (from the latitude
dependence of the earth rate and transport rate, c/ω_s² ≈ 0.4 %) is not in
the thesis' equations; everything else is. The solution for constant biases
is exact: :func:`cross_track_errors`. Since d(φ_e + s_e/R_N)/dt = Ω ψ_e + b_gx
(c neglected), the yaw error does not take part in the Schuler oscillation:
ψ_e = −(b_gx/Ω)(1 − cos Ω t) for a roll-gyro bias and (b_gz/Ω) sin Ω t for a
yaw-gyro bias, with the 17-hour period 2π/Ω.

**Attitude-change errors** (thesis §6.2.3). The Euler-angle kinematics
(thesis (6.19), :func:`jaxnav.math.rotations.euler_rates`) linearised in the
angles, with the gyro errors δω = ge − ω (ge = (1 + scale)·ω + bias, thesis
§6.2.3) as input, give thesis (6.20): :func:`euler_error_matrices`,
:func:`propagate_euler_error`.

**Linear error model with a held vertical channel.**
:func:`baro_loop_error_dynamics` adds the third-order baro-inertial loop of
:func:`jaxnav.nav.strapdown.strapdown_derivative_baro` (with an error-free
barometer) to the 9-state model, and :func:`propagate_error_piecewise`
propagates a model whose (F, G) change from step to step.

Everything works on one trajectory and is jit-, vmap- and grad-safe. The
tests that compare these curves with the INS are ``tests/test_ins_validation.py``.

Example (thesis (6.8) and Fig. 6.5: half a Schuler period after the start, a
1e-4 m/s² accelerometer bias has put the position ≈ 130 m ahead):

    >>> from jaxnav.math import earth
    >>> g = earth.normal_gravity_mps2(0.0, 0.0)
    >>> T = schuler_period_s(g, earth.A_M)
    >>> round(float(T) / 60.0, 1)
    84.6
    >>> round(float(along_track_accel_bias(T / 2.0, 1e-4, g, earth.A_M).pos_m), 1)
    130.4
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.linalg import expm

from jaxnav.math import earth
from jaxnav.nav.error_model import discretize
from jaxnav.nav.strapdown import BaroGains
from jaxnav.nav.strapdown import _check_shape, _f64  # shared argument checks

__all__ = [
    "AlongTrackErrors",
    "CrossTrackErrors",
    "schuler_frequency_radps",
    "schuler_period_s",
    "along_track_accel_bias",
    "along_track_initial_pitch",
    "along_track_pitch_gyro_bias",
    "cross_track_matrices",
    "cross_track_errors",
    "euler_error_matrices",
    "propagate_euler_error",
    "baro_loop_error_dynamics",
    "propagate_error_piecewise",
    "peak_normalised_deviation",
]




class AlongTrackErrors(NamedTuple):
    """Along-track error curves (thesis §6.2.1).

    Attributes:
        pos_m: along-track position error s_e [m] (estimate ahead > 0), shape of t.
        vel_mps: along-track velocity error v_e [m/s].
        pitch_rad: pitch-angle error θ_e = θ_est − θ_true [rad].
    """

    pos_m: jax.Array
    vel_mps: jax.Array
    pitch_rad: jax.Array


class CrossTrackErrors(NamedTuple):
    """Cross-track error curves (thesis §6.2.2), see :func:`cross_track_errors`.

    Attributes:
        pos_m: position error along the body y-axis (right wing) s_e [m], shape of t.
        vel_mps: velocity error along the body y-axis v_e [m/s].
        roll_rad: roll-angle error φ_e = φ_est − φ_true [rad].
        yaw_rad: yaw-angle error ψ_e = ψ_est − ψ_true [rad].
    """

    pos_m: jax.Array
    vel_mps: jax.Array
    roll_rad: jax.Array
    yaw_rad: jax.Array


def schuler_frequency_radps(g_mps2, radius_m) -> jax.Array:
    """Schuler angular frequency ω_s = √(g/R) [rad/s] (thesis (6.5), (6.8)).

    Args:
        g_mps2: gravity (or vertical specific force) magnitude g [m/s²].
        radius_m: distance R from the earth's centre (radius of curvature plus height) [m].

    Returns:
        ω_s [rad/s] (≈ 1.24e-3 at the earth's surface).
    """
    return jnp.sqrt(_f64(g_mps2) / _f64(radius_m))


def schuler_period_s(g_mps2, radius_m) -> jax.Array:
    """Schuler period T_s = 2π √(R/g) [s], thesis (6.8) (≈ 5040 s ≈ 84 min).

    Args:
        g_mps2: gravity magnitude g [m/s²].
        radius_m: R [m].

    Returns:
        T_s [s].
    """
    return 2.0 * jnp.pi / schuler_frequency_radps(g_mps2, radius_m)


def along_track_accel_bias(t_s, bias_mps2, g_mps2, radius_m) -> AlongTrackErrors:
    """Errors from a constant along-track (body x) accelerometer bias, thesis (6.5)–(6.7).

        v_e = (b/ω_s) sin ω_s t,   s_e = (b/ω_s²)(1 − cos ω_s t),   θ_e = (b/g)(1 − cos ω_s t)

    the solution of v̈_e = −(g/R) v_e (thesis (6.4)) with v_e(0) = 0,
    v̇_e(0) = b, and θ_e = s_e/R (thesis (6.2)).

    Args:
        t_s: time(s) since the start [s] (any shape).
        bias_mps2: accelerometer bias b [m/s²].
        g_mps2: gravity magnitude g [m/s²].
        radius_m: R [m].

    Returns:
        :class:`AlongTrackErrors` with the shape of ``t_s``.
    """
    t, b, g = _f64(t_s), _f64(bias_mps2), _f64(g_mps2)
    w = schuler_frequency_radps(g, radius_m)
    one_minus_cos = 1.0 - jnp.cos(w * t)
    return AlongTrackErrors(b / w**2 * one_minus_cos, b / w * jnp.sin(w * t), b / g * one_minus_cos)


def along_track_initial_pitch(t_s, pitch0_rad, g_mps2, radius_m) -> AlongTrackErrors:
    """Errors from an initial pitch error θ_0, thesis (6.9)–(6.11).

        v_e = −θ_0 √(gR) sin ω_s t,   s_e = θ_0 R (cos ω_s t − 1),   θ_e = θ_0 cos ω_s t

    (thesis (6.4) with v_e(0) = 0, v̇_e(0) = −g θ_0).

    Args:
        t_s: time(s) [s].
        pitch0_rad: initial pitch error θ_0 = θ_est − θ_true [rad].
        g_mps2: gravity magnitude g [m/s²].
        radius_m: R [m].

    Returns:
        :class:`AlongTrackErrors`.
    """
    t, th0, g, r = _f64(t_s), _f64(pitch0_rad), _f64(g_mps2), _f64(radius_m)
    w = schuler_frequency_radps(g, r)
    c = jnp.cos(w * t)
    return AlongTrackErrors(th0 * r * (c - 1.0), -th0 * jnp.sqrt(g * r) * jnp.sin(w * t), th0 * c)


def along_track_pitch_gyro_bias(t_s, bias_radps, g_mps2, radius_m) -> AlongTrackErrors:
    """Errors from a constant pitch-rate (body y) gyro bias ε, thesis (6.12)–(6.16).

        θ_e = (ε/ω_s) sin ω_s t,   v_e = ε R (cos ω_s t − 1),   s_e = ε R (sin(ω_s t)/ω_s − t)

    (θ̇_e = ε + v_e/R, v̇_e = −g θ_e, all zero at t = 0).

    Args:
        t_s: time(s) [s].
        bias_radps: gyro bias ε [rad/s].
        g_mps2: gravity magnitude g [m/s²].
        radius_m: R [m].

    Returns:
        :class:`AlongTrackErrors`.
    """
    t, eps, r = _f64(t_s), _f64(bias_radps), _f64(radius_m)
    w = schuler_frequency_radps(g_mps2, r)
    s = jnp.sin(w * t)
    return AlongTrackErrors(eps * r * (s / w - t), eps * r * (jnp.cos(w * t) - 1.0), eps / w * s)


def cross_track_matrices(
    specific_force_mps2, radius_north_m, radius_east_m, speed_mps, earth_rate_radps=earth.OMEGA_E_RADPS
):
    """System and input matrices of the cross-track errors, thesis (6.17) re-derived.

    State x = (s_e [m], v_e [m/s], φ_e [rad], ψ_e [rad]) (body-y position and
    velocity errors, roll and yaw errors), input u = (b_gx [rad/s], b_gz [rad/s],
    b_ay [m/s²]); ẋ = A x + B u with

        A = [[ 0,       1,      0, 0],        B = [[0, 0, 0],
             [−c,       0,      f, 0],             [0, 0, 1],
             [ 0,    −1/R_N,    0, Ω],             [1, 0, 0],
             [−Ω/R_N,   0,     −Ω, 0]]             [0, 1, 0]]

    Ω = W_e + V/R_E, c = (2W_e + V/R_E) V / R_N. Derivation (flight due east
    along the equator, body x east, y south, z down; φ-angle error model of
    :mod:`jaxnav.nav.error_model`, Titterton & Weston 2nd ed. §12.3.3):
    s_e = −δp_N, v_e = −δv_N, φ_e = −ψ_E, ψ_e = −ψ_D, δl = δp_N/R_N;
    ω_in = Ω·north, so ψ̇_E = Ω ψ_D − δv_N/R_N − δω_x (δω_en,E = −δv_N/R_N) and
    ψ̇_D = −Ω ψ_E − Ω δl − δω_z (∂(ω_ie + ω_en)_D/∂l = −(W_e + V/R_E) at l = 0);
    δv̇_N = −f_D ψ_E − δf_y − (2W_e + V/R_E) V δl (from −(f_n × ψ) and
    −(2δω_ie + δω_en) × v). These are four rows of the full model, decoupled
    from the along-track and vertical errors on this trajectory; only the
    latitude gradient of the small north gravity component at height,
    (∂g_N/∂l)/R_N ≈ 2.6e-12 s⁻² per km of height (2e-6 of ω_s²), is left out.

    Args:
        specific_force_mps2: f = −f_D, the vertical specific force magnitude
            [m/s²] (g − (2W_e + V/R_E)V in level eastward flight).
        radius_north_m: R_N + h, meridian radius of curvature plus height [m].
        radius_east_m: R_E + h, prime-vertical radius plus height [m].
        speed_mps: ground speed V (east) [m/s].
        earth_rate_radps: W_e [rad/s] (default WGS-84).

    Returns:
        (A (4, 4) [1/s, 1/s², …], B (4, 3)).
    """
    f, v, we = _f64(specific_force_mps2), _f64(speed_mps), _f64(earth_rate_radps)
    rn, re = _f64(radius_north_m), _f64(radius_east_m)
    om = we + v / re
    c = (2.0 * we + v / re) * v / rn
    z, one = jnp.zeros((), jnp.float64), jnp.ones((), jnp.float64)
    A = jnp.stack(
        [
            jnp.stack([z, one, z, z]),
            jnp.stack([-c, z, f, z]),
            jnp.stack([z, -1.0 / rn, z, om]),
            jnp.stack([-om / rn, z, -om, z]),
        ]
    )
    B = jnp.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return A, B


def cross_track_errors(
    t_s,
    gyro_x_bias_radps,
    gyro_z_bias_radps,
    accel_y_bias_mps2,
    specific_force_mps2,
    radius_north_m,
    radius_east_m,
    speed_mps,
    earth_rate_radps=earth.OMEGA_E_RADPS,
) -> CrossTrackErrors:
    """Cross-track error curves for constant biases, the exact solution of thesis (6.17).

        x(t) = (∫₀ᵗ e^{Aτ} dτ) B u,   x(0) = 0

    with (A, B) from :func:`cross_track_matrices`, evaluated for each t by one
    matrix exponential exp([[A, B u], [0, 0]] t) (upper-right column; Van Loan,
    IEEE Trans. Automatic Control 23(3), 1978, §1).

    Args:
        t_s: (K,) times [s].
        gyro_x_bias_radps: roll-gyro bias b_gx [rad/s].
        gyro_z_bias_radps: yaw-gyro bias b_gz [rad/s].
        accel_y_bias_mps2: body-y accelerometer bias b_ay [m/s²].
        specific_force_mps2, radius_north_m, radius_east_m, speed_mps,
            earth_rate_radps: as in :func:`cross_track_matrices`.

    Returns:
        :class:`CrossTrackErrors`, each (K,).
    """
    t = _f64(t_s)
    if t.ndim != 1:
        raise ValueError(f"cross_track_errors: t_s must be a 1-D array of times, got shape {t.shape}")
    A, B = cross_track_matrices(specific_force_mps2, radius_north_m, radius_east_m, speed_mps, earth_rate_radps)
    u = jnp.stack([_f64(gyro_x_bias_radps), _f64(gyro_z_bias_radps), _f64(accel_y_bias_mps2)])
    M = jnp.zeros((5, 5), jnp.float64).at[:4, :4].set(A).at[:4, 4].set(B @ u)
    x = jax.vmap(lambda tk: expm(M * tk)[:4, 4])(t)
    return CrossTrackErrors(x[:, 0], x[:, 1], x[:, 2], x[:, 3])


def euler_error_matrices(roll_rad, pitch_rad, omega_lb_b_radps):
    """Linearised Euler-angle error equations, thesis (6.20).

    Thesis (6.19) (:func:`jaxnav.math.rotations.euler_rates`), with ω = (P, Q, R):

        φ̇ = P + (Q sin φ + R cos φ) tan θ
        θ̇ = Q cos φ − R sin φ
        ψ̇ = (Q sin φ + R cos φ) / cos θ

    Differentiated in the angles and in the rates: for errors e = (φ_e, θ_e, ψ_e)
    and a rate error δω (gyro error, body axes), ė = A e + M δω with
    (a = Q sin φ + R cos φ, b = Q cos φ − R sin φ)

        A = [[b tan θ,   a / cos²θ,          0],
             [−a,        0,                  0],
             [b / cos θ, a sin θ / cos²θ,    0]]

        M = [[1, sin φ tan θ, cos φ tan θ],
             [0, cos φ,       −sin φ     ],
             [0, sin φ/cos θ, cos φ/cos θ]]

    Args:
        roll_rad: () roll φ [rad].
        pitch_rad: () pitch θ [rad] (|θ| < π/2).
        omega_lb_b_radps: (3,) body rate relative to L, (P, Q, R) [rad/s].

    Returns:
        (A (3, 3) [1/s], M (3, 3)) in the order (roll, pitch, yaw).
    """
    phi = _check_shape("euler_error_matrices", "roll_rad", roll_rad, ())
    th = _check_shape("euler_error_matrices", "pitch_rad", pitch_rad, ())
    w = _check_shape("euler_error_matrices", "omega_lb_b_radps", omega_lb_b_radps, (3,))
    q, r = w[1], w[2]
    sp, cp = jnp.sin(phi), jnp.cos(phi)
    st, ct = jnp.sin(th), jnp.cos(th)
    tt = st / ct
    a = q * sp + r * cp
    b = q * cp - r * sp
    z, one = jnp.zeros((), jnp.float64), jnp.ones((), jnp.float64)
    A = jnp.stack(
        [
            jnp.stack([b * tt, a / ct**2, z]),
            jnp.stack([-a, z, z]),
            jnp.stack([b / ct, a * st / ct**2, z]),
        ]
    )
    M = jnp.stack(
        [
            jnp.stack([one, sp * tt, cp * tt]),
            jnp.stack([z, cp, -sp]),
            jnp.stack([z, sp / ct, cp / ct]),
        ]
    )
    return A, M


def propagate_euler_error(roll_seq_rad, pitch_seq_rad, omega_lb_b_seq_radps, delta_omega_b_seq_radps, dt, err0_rad=None):
    """Integrate the linearised Euler-angle errors of thesis (6.20) along a trajectory.

    ė = A(t) e + M(t) δω_k on [t_k, t_k + dt] (:func:`euler_error_matrices`),
    with the true angles and rates given at the sample times and the gyro error
    δω_k held over each interval (zero-order hold, as the INS receives it);
    Heun's (trapezoidal predictor–corrector) method, second order in dt.

    Args:
        roll_seq_rad: (N+1,) true roll φ at t_k [rad].
        pitch_seq_rad: (N+1,) true pitch θ at t_k [rad].
        omega_lb_b_seq_radps: (N+1, 3) true body rates relative to L at t_k [rad/s].
        delta_omega_b_seq_radps: (N, 3) gyro errors δω_k = ge_k − ω_k held over
            interval k [rad/s] (e.g. scale ⊙ ω_ib + bias).
        dt: sample time [s].
        err0_rad: (3,) initial errors (φ_e, θ_e, ψ_e) [rad]; default zero.

    Returns:
        (N+1, 3) errors (φ_e, θ_e, ψ_e) at t_k [rad].
    """
    func = "propagate_euler_error"
    phi = _f64(roll_seq_rad)
    if phi.ndim != 1 or phi.shape[0] < 2:
        raise ValueError(f"{func}: roll_seq_rad must have shape (N+1,) with N >= 1, got {phi.shape}")
    n1 = phi.shape[0]
    th = _check_shape(func, "pitch_seq_rad", pitch_seq_rad, (n1,))
    w = _check_shape(func, "omega_lb_b_seq_radps", omega_lb_b_seq_radps, (n1, 3))
    dw = _check_shape(func, "delta_omega_b_seq_radps", delta_omega_b_seq_radps, (n1 - 1, 3))
    e0 = jnp.zeros(3, jnp.float64) if err0_rad is None else _check_shape(func, "err0_rad", err0_rad, (3,))
    dt = _f64(dt)
    A, M = jax.vmap(euler_error_matrices)(phi, th, w)

    def step(e, k):
        du = dw[k]
        d0 = A[k] @ e + M[k] @ du
        e_pred = e + dt * d0
        d1 = A[k + 1] @ e_pred + M[k + 1] @ du
        e1 = e + 0.5 * dt * (d0 + d1)
        return e1, e1

    _, es = jax.lax.scan(step, e0, jnp.arange(n1 - 1))
    return jnp.concatenate([e0[None], es], axis=0)


def baro_loop_error_dynamics(F, G, gains: BaroGains):
    """The 9-state error model with the third-order baro-inertial loop and an error-free barometer.

    The loop of :func:`jaxnav.nav.strapdown.strapdown_derivative_baro`
    (ḣ = −v_D − k1 δh, v̇_D = a_D + k2 δh + δa, δȧ = k3 δh, δh = h − h_baro)
    with h_baro = h_true gives, for the error state extended by the loop's
    acceleration estimate δa (index 9) and δh = −δp_D:

        δṗ_D = (F δx)_D − k1 δp_D,   δv̇_D = (F δx + G u)_{v_D} − k2 δp_D + δa,   δȧ = −k3 δp_D

    (the reference INS with perfect sensors keeps δh = δa = 0).

    Args:
        F: (9, 9) error dynamics (:func:`jaxnav.nav.error_model.error_dynamics_published`).
        G: (9, 6) input matrix.
        gains: :class:`jaxnav.nav.strapdown.BaroGains`.

    Returns:
        (F (10, 10), G (10, 6)).
    """
    F = _check_shape("baro_loop_error_dynamics", "F", F, (9, 9))
    G = _check_shape("baro_loop_error_dynamics", "G", G, (9, 6))
    if not isinstance(gains, BaroGains):
        raise ValueError(f"baro_loop_error_dynamics: gains must be a BaroGains, got {type(gains).__name__}")
    Fa = jnp.zeros((10, 10), jnp.float64).at[:9, :9].set(F)
    Fa = Fa.at[2, 2].add(-_f64(gains.k1_per_s))
    Fa = Fa.at[5, 2].add(-_f64(gains.k2_per_s2)).at[5, 9].set(1.0)
    Fa = Fa.at[9, 2].set(-_f64(gains.k3_per_s3))
    Ga = jnp.zeros((10, 6), jnp.float64).at[:9].set(G)
    return Fa, Ga


def propagate_error_piecewise(Fs, Gs, dx0, us, dt):
    """Error propagation with a different (F, G, u) on each step (time-varying model).

        δx_{k+1} = Φ_k δx_k + Γ_k u_k,   (Φ_k, Γ_k) = :func:`jaxnav.nav.error_model.discretize` (F_k, G_k, T)

    exact for δẋ = F_k δx + G_k u_k on [t_k, t_k + T]; with F_k evaluated at
    the interval midpoint it is second-order accurate for a smoothly varying
    F(t). With all F_k equal it equals :func:`jaxnav.nav.error_model.propagate_error`.

    Args:
        Fs: (K, n, n) system matrices [1/s].
        Gs: (K, n, m) input matrices.
        dx0: (n,) initial error.
        us: (K, m) inputs held over each step.
        dt: step T [s].

    Returns:
        (K+1, n): δx_0 … δx_K.
    """
    func = "propagate_error_piecewise"
    Fs, Gs, us = _f64(Fs), _f64(Gs), _f64(us)
    if Fs.ndim != 3 or Fs.shape[1] != Fs.shape[2]:
        raise ValueError(f"{func}: Fs must have shape (K, n, n), got {Fs.shape}")
    k, n = Fs.shape[0], Fs.shape[1]
    if Gs.ndim != 3 or Gs.shape[:2] != (k, n):
        raise ValueError(f"{func}: Gs must have shape ({k}, {n}, m), got {Gs.shape}")
    m = Gs.shape[2]
    if us.shape != (k, m):
        raise ValueError(f"{func}: us must have shape ({k}, {m}), got {us.shape}")
    dx0 = _check_shape(func, "dx0", dx0, (n,))
    Phis, Gams = jax.vmap(lambda F, G: discretize(F, G, dt))(Fs, Gs)

    def step(x, inp):
        Phi, Gam, u = inp
        x = Phi @ x + Gam @ u
        return x, x

    _, xs = jax.lax.scan(step, dx0, (Phis, Gams, us))
    return jnp.concatenate([dx0[None], xs], axis=0)


def peak_normalised_deviation(sim, ref) -> jax.Array:
    """Peak-normalised deviation of a curve from a reference: max|sim − ref| / max|ref|.

    The measure the validation tests bound (thesis §6.2 compares simulated and
    calculated curves by eye; this makes it a number). Maxima over all elements.

    Args:
        sim: simulated curve(s), any shape.
        ref: reference curve(s), same shape (not identically zero).

    Returns:
        () the ratio [–].
    """
    sim, ref = _f64(sim), _f64(ref)
    if sim.shape != ref.shape:
        raise ValueError(f"peak_normalised_deviation: sim and ref must have the same shape, got {sim.shape} and {ref.shape}")
    return jnp.max(jnp.abs(sim - ref)) / jnp.max(jnp.abs(ref))
