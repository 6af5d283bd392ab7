"""Strapdown inertial navigation in the local-level NED frame.

The mechanisation of thesis §2.1 (after Titterton & Weston, *Strapdown
Inertial Navigation Technology*, 2nd ed., §3.5):

* velocity, thesis (2.6):   v̇_L = C_bl f_b − (2 ω_ie + ω_el) × v_L + g_pb
* position, thesis (2.7):   l̇ = v_N / (R_N + h),  L̇ = v_E / ((R_E + h) cos l),  ḣ = −v_D
* attitude, thesis (2.15):  Ċ_bl = C_bl [ω_ib×] − [ω_il×] C_bl,  ω_il = ω_ie + ω_el

with f_b the specific force and ω_ib the body rate relative to inertial
space (what accelerometers and gyros measure, body axes), ω_ie the earth
rate and ω_el the transport rate (both in L), g_pb the plumb-bob gravity
(:func:`jaxnav.math.earth.gravity_ned_mps2`), R_N, R_E the WGS-84 radii.

The derivative is continuous-time. The Gram–Schmidt re-orthonormalisation of
``C_bl`` (thesis §2.1.3, :func:`jaxnav.math.rotations.orthonormalize`) is applied
after every integration step, not inside the derivative: the integration
loop calls :func:`renormalize` on the state after each step
(:func:`strapdown_step` and :func:`run_ins` do this).

The vertical channel of a pure inertial system is unstable (an altitude
error grows like ``cosh(√(2g/R) t)``, time constant ≈ 570 s). An optional
third-order baro-inertial loop (:func:`strapdown_derivative_baro`) damps it.

Everything works on ONE trajectory; ``jax.vmap`` adds the batch.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxnav.math import earth, rotations
from jaxnav.math.integrate import RK4
from jaxnav._config import f64 as _f64

__all__ = [
    "NavState",
    "BaroLoopState",
    "BaroGains",
    "NavErrors",
    "strapdown_derivative",
    "strapdown_derivative_baro",
    "baro_gains",
    "renormalize",
    "strapdown_step",
    "run_ins",
    "run_ins_baro",
    "nav_from_euler",
    "nav_errors",
]


class NavState(NamedTuple):
    """Navigation state of one trajectory (also used for its time derivative).

    Attributes:
        lat_rad: () geodetic latitude l [rad] (derivative: l̇ [rad/s]).
        lon_rad: () longitude L [rad] (derivative: L̇ [rad/s]).
        alt_m: () height h above the WGS-84 ellipsoid [m] (derivative: ḣ [m/s]).
        vel_ned_mps: (3,) velocity relative to the earth in NED [m/s]
            (derivative: v̇_L [m/s²]).
        C_bl: (3, 3) body → local-level (NED) DCM (derivative: Ċ_bl [1/s]).
    """

    lat_rad: jax.Array
    lon_rad: jax.Array
    alt_m: jax.Array
    vel_ned_mps: jax.Array
    C_bl: jax.Array


class BaroLoopState(NamedTuple):
    """State of the third-order baro-inertial loop.

    Attributes:
        accel_correction_mps2: () estimate δa of the vertical (up)
            acceleration error, integrated from the baro–inertial altitude
            difference [m/s²]. Starts at 0.
    """

    accel_correction_mps2: jax.Array


class BaroGains(NamedTuple):
    """Gains of the third-order baro-inertial loop (see :func:`strapdown_derivative_baro`).

    Attributes:
        k1_per_s: () altitude feedback into ḣ [1/s].
        k2_per_s2: () altitude feedback into the vertical acceleration [1/s²].
        k3_per_s3: () altitude feedback into the acceleration-error estimate [1/s³].
    """

    k1_per_s: jax.Array
    k2_per_s2: jax.Array
    k3_per_s3: jax.Array


class NavErrors(NamedTuple):
    """Navigation errors of an estimate relative to the truth (:func:`nav_errors`).

    Attributes:
        pos_ned_m: (3,) position error north, east, down [m].
        vel_ned_mps: (3,) velocity error v_est − v_true in NED [m/s].
        psi_rad: (3,) attitude error vector ψ in NED [rad], defined by
            C_est = (I − [ψ×]) C_true.
    """

    pos_ned_m: jax.Array
    vel_ned_mps: jax.Array
    psi_rad: jax.Array


def _check_shape(func: str, name: str, x, shape) -> jax.Array:
    x = _f64(x)
    if x.shape != tuple(shape):
        raise ValueError(f"{func}: {name} must have shape {tuple(shape)}, got {x.shape}")
    return x


def _check_nav(func: str, nav: NavState) -> NavState:
    if not isinstance(nav, NavState):
        raise ValueError(f"{func}: nav must be a NavState, got {type(nav).__name__}")
    return NavState(
        _check_shape(func, "nav.lat_rad", nav.lat_rad, ()),
        _check_shape(func, "nav.lon_rad", nav.lon_rad, ()),
        _check_shape(func, "nav.alt_m", nav.alt_m, ()),
        _check_shape(func, "nav.vel_ned_mps", nav.vel_ned_mps, (3,)),
        _check_shape(func, "nav.C_bl", nav.C_bl, (3, 3)),
    )


# ---------------------------------------------------------------------------
# Continuous-time mechanisation
# ---------------------------------------------------------------------------


def strapdown_derivative(nav: NavState, specific_force_b_mps2, omega_ib_b_radps) -> NavState:
    """Time derivative of the strapdown NED navigation state.

    Thesis (2.6), (2.7), (2.15) (Titterton & Weston 2nd ed. §3.5):

        v̇_L  = C_bl f_b − (2 ω_ie + ω_el) × v_L + g_pb
        l̇    = v_N / (R_N + h),   L̇ = v_E / ((R_E + h) cos l),   ḣ = −v_D
        Ċ_bl = C_bl [ω_ib×] − [(ω_ie + ω_el)×] C_bl

    ω_ie = W_e (cos l, 0, −sin l) (:func:`jaxnav.math.earth.earth_rate_ned_radps`),
    ω_el = (v_E/(R_E+h), −v_N/(R_N+h), −v_E tan l/(R_E+h)) (thesis (3.8),
    :func:`jaxnav.math.earth.transport_rate_ned_radps`), g_pb the WGS-84 normal
    (plumb-bob) gravity with its small north component above the ellipsoid
    (:func:`jaxnav.math.earth.gravity_ned_mps2`). Re-orthonormalisation is not
    part of the derivative; see :func:`renormalize`. Singular at the poles.

    Args:
        nav: :class:`NavState` (lat [rad], lon [rad], alt [m], v_L [m/s], C_bl).
        specific_force_b_mps2: (3,) specific force f_b in body axes [m/s²]
            (accelerometer output).
        omega_ib_b_radps: (3,) body rate relative to inertial space in body
            axes [rad/s] (gyro output).

    Returns:
        :class:`NavState` holding the derivatives: (l̇ [rad/s], L̇ [rad/s],
        ḣ [m/s], v̇_L [m/s²], Ċ_bl [1/s]).

    Example:
        >>> import jax.numpy as jnp
        >>> from jaxnav.math import earth
        >>> nav = nav_from_euler(0.0, 0.0, 0.0, jnp.zeros(3), 0.0, 0.0, 0.0)
        >>> f_b = -earth.gravity_ned_mps2(0.0, 0.0)
        >>> w_ib = earth.earth_rate_ned_radps(0.0)
        >>> d = strapdown_derivative(nav, f_b, w_ib)
        >>> bool(jnp.max(jnp.abs(d.vel_ned_mps)) < 1e-12)
        True
    """
    nav = _check_nav("strapdown_derivative", nav)
    f_b = _check_shape("strapdown_derivative", "specific_force_b_mps2", specific_force_b_mps2, (3,))
    w_ib = _check_shape("strapdown_derivative", "omega_ib_b_radps", omega_ib_b_radps, (3,))
    lat, h, v, C = nav.lat_rad, nav.alt_m, nav.vel_ned_mps, nav.C_bl
    w_ie = earth.earth_rate_ned_radps(lat)
    w_el = earth.transport_rate_ned_radps(lat, h, v)
    g = earth.gravity_ned_mps2(lat, h)
    v_dot = C @ f_b - jnp.cross(2.0 * w_ie + w_el, v) + g
    rates = earth.position_rates(lat, h, v)
    C_dot = rotations.dcm_derivative(C, w_ib, w_ie + w_el)
    return NavState(rates.lat_radps, rates.lon_radps, rates.alt_mps, v_dot, C_dot)


def baro_gains(time_constant_s, lat_rad=0.0, alt_m=0.0) -> BaroGains:
    """Baro-inertial loop gains that place all three error poles at −1/τ.

    The loop of :func:`strapdown_derivative_baro` gives the altitude-error
    dynamics (baro error-free, earth-rate coupling neglected)

        s³ + k1 s² + (k2 − λ0²) s + k3 = 0,   λ0² = −∂γ_h/∂h ≈ 2g/R

    (the classic third-order loop; Widnall & Sinha, "Optimizing the gains of
    the baro-inertial vertical channel", J. Guidance and Control 3(2), 1980).
    Matching (s + 1/τ)³:

        k1 = 3/τ,   k2 = 3/τ² + λ0²,   k3 = 1/τ³

    λ0² is the vertical gradient of normal gravity at (lat, alt)
    (:func:`jaxnav.math.earth.normal_gravity_mps2`, ≈ 3.086e-6 s⁻²). With this
    choice an initial altitude error h0 decays as
    h0 (1 − 2t/τ + t²/(2τ²)) e^{−t/τ}.

    Args:
        time_constant_s: τ > 0 [s] (tens of seconds is typical).
        lat_rad: latitude at which λ0² is evaluated [rad].
        alt_m: height at which λ0² is evaluated [m].

    Returns:
        :class:`BaroGains`.
    """
    tau = _f64(time_constant_s)
    lam0_sq = -jax.grad(earth.normal_gravity_mps2, argnums=1)(_f64(lat_rad), _f64(alt_m))
    return BaroGains(3.0 / tau, 3.0 / tau**2 + lam0_sq, 1.0 / tau**3)


def strapdown_derivative_baro(
    nav: NavState, loop_state: BaroLoopState, specific_force_b_mps2, omega_ib_b_radps, baro_alt_m, gains: BaroGains
) -> tuple[NavState, BaroLoopState]:
    """Strapdown derivative with a third-order baro-inertial vertical channel.

    With δh = h − h_baro and v_U = −v_D (the classic third-order loop,
    Widnall & Sinha, J. Guidance and Control 3(2), 1980):

        ḣ   = −v_D − k1 δh
        v̇_U = a_U − k2 δh − δa      (i.e. v̇_D = a_D + k2 δh + δa)
        δȧ  = k3 δh

    where a_U, a_D are the pure inertial vertical accelerations of
    :func:`strapdown_derivative` (thesis (2.6)); everything else is that
    function unchanged. Gains from :func:`baro_gains`.

    Args:
        nav: :class:`NavState`.
        loop_state: :class:`BaroLoopState`.
        specific_force_b_mps2: (3,) f_b [m/s²].
        omega_ib_b_radps: (3,) ω_ib in body axes [rad/s].
        baro_alt_m: () barometric altitude (height above the ellipsoid) [m].
        gains: :class:`BaroGains`.

    Returns:
        (NavState derivative, BaroLoopState derivative).
    """
    if not isinstance(loop_state, BaroLoopState):
        raise ValueError(f"strapdown_derivative_baro: loop_state must be a BaroLoopState, got {type(loop_state).__name__}")
    if not isinstance(gains, BaroGains):
        raise ValueError(f"strapdown_derivative_baro: gains must be a BaroGains, got {type(gains).__name__}")
    d = strapdown_derivative(nav, specific_force_b_mps2, omega_ib_b_radps)
    dh = _f64(nav.alt_m) - _check_shape("strapdown_derivative_baro", "baro_alt_m", baro_alt_m, ())
    da = _check_shape("strapdown_derivative_baro", "loop_state.accel_correction_mps2", loop_state.accel_correction_mps2, ())
    alt_dot = d.alt_m - gains.k1_per_s * dh
    v_dot = d.vel_ned_mps.at[2].add(gains.k2_per_s2 * dh + da)
    return d._replace(alt_m=alt_dot, vel_ned_mps=v_dot), BaroLoopState(gains.k3_per_s3 * dh)


# ---------------------------------------------------------------------------
# Discrete stepping
# ---------------------------------------------------------------------------


def renormalize(nav: NavState) -> NavState:
    """Gram–Schmidt re-orthonormalisation of ``C_bl`` after an integration step.

    Thesis §2.1.3: the six orthonormality conditions of C_bl are restored
    after every integration step (:func:`jaxnav.math.rotations.orthonormalize`).
    Every integration loop over :func:`strapdown_derivative` calls this after
    each step.

    Args:
        nav: :class:`NavState`.

    Returns:
        the same state with an orthonormal ``C_bl``.
    """
    return nav._replace(C_bl=rotations.orthonormalize(nav.C_bl))


def _ins_field(t, y, args):
    del t
    f_b, w_ib = args
    return strapdown_derivative(y, f_b, w_ib)


def _ins_baro_field(t, y, args):
    del t
    f_b, w_ib, baro_alt, gains = args
    nav, loop = y
    return strapdown_derivative_baro(nav, loop, f_b, w_ib, baro_alt, gains)


def strapdown_step(solver, nav: NavState, specific_force_b_mps2, omega_ib_b_radps, t0, t1, solver_state):
    """Advance the INS over [t0, t1] with zero-order-held sensor outputs.

    Resets the solver (the held inputs jump at t0), integrates
    :func:`strapdown_derivative` with ``solver.step`` and re-orthonormalises
    C_bl (:func:`renormalize`, thesis §2.1.3).

    Args:
        solver: a :mod:`jaxnav.math.integrate` solver (e.g. ``RK4()``).
        nav: :class:`NavState` at t0.
        specific_force_b_mps2: (3,) f_b held over the step [m/s²].
        omega_ib_b_radps: (3,) ω_ib in body axes held over the step [rad/s].
        t0, t1: step start and end [s].
        solver_state: from ``solver.init(...)`` or the previous step.

    Returns:
        (NavState at t1, solver state).
    """
    args = (_f64(specific_force_b_mps2), _f64(omega_ib_b_radps))
    solver_state = solver.reset(_ins_field, t0, nav, args, solver_state)
    nav1, solver_state = solver.step(_ins_field, t0, t1, nav, args, solver_state)
    return renormalize(nav1), solver_state


def _check_static_int(func, name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{func}: {name} must be an integer >= {minimum}, got {value!r}")
    return value


def _scan_steps(step, carry0, inputs, n_steps, decimate, checkpoint):
    """Scan ``step(carry, k, inp) -> carry`` over n_steps; log every ``decimate``-th carry."""
    if n_steps % decimate != 0:
        raise ValueError(f"run_ins: the number of samples ({n_steps}) must be a multiple of decimate ({decimate})")
    body = jax.checkpoint(step) if checkpoint else step
    ks = jnp.arange(n_steps, dtype=jnp.int64)
    blocks = jax.tree_util.tree_map(lambda a: a.reshape((n_steps // decimate, decimate) + a.shape[1:]), (ks, inputs))

    def inner(carry, x):
        k, inp = x
        return body(carry, k, inp), None

    def outer(carry, block):
        carry, _ = jax.lax.scan(inner, carry, block)
        return carry, carry

    _, logged = jax.lax.scan(outer, carry0, blocks)
    return jax.tree_util.tree_map(lambda a0, a: jnp.concatenate([jnp.asarray(a0)[None], a], axis=0), carry0, logged)


def _check_seq(func, name, x, n=None, tail=(3,)):
    x = _f64(x)
    if x.ndim != 1 + len(tail) or x.shape[1:] != tuple(tail) or (n is not None and x.shape[0] != n):
        want = ("N" if n is None else str(n),) + tuple(str(t) for t in tail)
        raise ValueError(f"{func}: {name} must have shape ({', '.join(want)}), got {x.shape}")
    return x


def run_ins(nav0: NavState, f_b_seq, omega_ib_b_seq, dt, solver=None, *, decimate: int = 1, checkpoint: bool = False) -> NavState:
    """Run the strapdown INS over a sequence of zero-order-held IMU samples.

    Sample k is held over [t_k, t_k + dt], t_k = k·dt; each step integrates
    :func:`strapdown_derivative` (thesis (2.6)/(2.7)/(2.15)) with ``solver``
    and re-orthonormalises C_bl (thesis §2.1.3). The loop is a ``lax.scan``
    (nested when decimating), so the function is jit-, vmap- and
    grad-compatible; ``checkpoint=True`` rematerialises each step in reverse
    mode so memory does not grow with the flight length.

    Args:
        nav0: :class:`NavState` at t = 0.
        f_b_seq: (N, 3) specific force samples in body axes [m/s²].
        omega_ib_b_seq: (N, 3) gyro samples ω_ib in body axes [rad/s].
        dt: sample (step) time [s].
        solver: a :mod:`jaxnav.math.integrate` solver; default ``RK4()``.
        decimate: static int ≥ 1; log every ``decimate``-th state. N must be
            a multiple of it.
        checkpoint: static bool; wrap each step in ``jax.checkpoint``.

    Returns:
        :class:`NavState` time series with a leading axis of length
        N // decimate + 1: entry i is the state at t = i·decimate·dt
        (entry 0 is ``nav0``).
    """
    solver = RK4() if solver is None else solver
    nav0 = _check_nav("run_ins", nav0)
    f_b_seq = _check_seq("run_ins", "f_b_seq", f_b_seq)
    n = f_b_seq.shape[0]
    w_seq = _check_seq("run_ins", "omega_ib_b_seq", omega_ib_b_seq, n)
    decimate = _check_static_int("run_ins", "decimate", decimate, 1)
    dt = _f64(dt)
    args0 = (f_b_seq[0], w_seq[0])
    state0 = solver.init(_ins_field, jnp.zeros((), jnp.float64), nav0, args0)

    def step(carry, k, inp):
        nav, st = carry
        t0 = k.astype(jnp.float64) * dt
        nav, st = strapdown_step(solver, nav, inp[0], inp[1], t0, t0 + dt, st)
        return nav, st

    navs, _ = _scan_steps(step, (nav0, state0), (f_b_seq, w_seq), n, decimate, checkpoint)
    return navs


def run_ins_baro(
    nav0: NavState,
    loop0: BaroLoopState,
    f_b_seq,
    omega_ib_b_seq,
    baro_alt_seq,
    gains: BaroGains,
    dt,
    solver=None,
    *,
    decimate: int = 1,
    checkpoint: bool = False,
) -> tuple[NavState, BaroLoopState]:
    """:func:`run_ins` with the baro-damped vertical channel (:func:`strapdown_derivative_baro`).

    The barometric altitude sample k is held over [t_k, t_k + dt] like the
    IMU samples.

    Args:
        nav0: :class:`NavState` at t = 0.
        loop0: :class:`BaroLoopState` at t = 0 (usually zero).
        f_b_seq: (N, 3) specific force samples [m/s²].
        omega_ib_b_seq: (N, 3) gyro samples [rad/s].
        baro_alt_seq: (N,) barometric altitude samples [m].
        gains: :class:`BaroGains` (:func:`baro_gains`).
        dt: step [s].
        solver: default ``RK4()``.
        decimate, checkpoint: as in :func:`run_ins`.

    Returns:
        (NavState series, BaroLoopState series), each N // decimate + 1 long.
    """
    solver = RK4() if solver is None else solver
    nav0 = _check_nav("run_ins_baro", nav0)
    f_b_seq = _check_seq("run_ins_baro", "f_b_seq", f_b_seq)
    n = f_b_seq.shape[0]
    w_seq = _check_seq("run_ins_baro", "omega_ib_b_seq", omega_ib_b_seq, n)
    baro_seq = _check_seq("run_ins_baro", "baro_alt_seq", baro_alt_seq, n, tail=())
    decimate = _check_static_int("run_ins_baro", "decimate", decimate, 1)
    if not isinstance(loop0, BaroLoopState):
        raise ValueError(f"run_ins_baro: loop0 must be a BaroLoopState, got {type(loop0).__name__}")
    loop0 = BaroLoopState(_f64(loop0.accel_correction_mps2))
    gains = BaroGains(*(_f64(g) for g in gains))
    dt = _f64(dt)
    y0 = (nav0, loop0)
    state0 = solver.init(_ins_baro_field, jnp.zeros((), jnp.float64), y0, (f_b_seq[0], w_seq[0], baro_seq[0], gains))

    def step(carry, k, inp):
        y, st = carry
        t0 = k.astype(jnp.float64) * dt
        args = (inp[0], inp[1], inp[2], gains)
        st = solver.reset(_ins_baro_field, t0, y, args, st)
        (nav, loop), st = solver.step(_ins_baro_field, t0, t0 + dt, y, args, st)
        return (renormalize(nav), loop), st

    (navs, loops), _ = _scan_steps(step, (y0, state0), (f_b_seq, w_seq, baro_seq), n, decimate, checkpoint)
    return navs, loops


# ---------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------


def nav_from_euler(lat_rad, lon_rad, alt_m, vel_ned_mps, yaw_rad, pitch_rad, roll_rad) -> NavState:
    """Build a :class:`NavState` from position, NED velocity and 3-2-1 Euler angles.

    C_bl from thesis (2.8) (:func:`jaxnav.math.rotations.euler_to_dcm`).

    Args:
        lat_rad, lon_rad: () geodetic latitude and longitude [rad].
        alt_m: () height above the ellipsoid [m].
        vel_ned_mps: (3,) NED velocity [m/s].
        yaw_rad, pitch_rad, roll_rad: () Euler angles ψ, θ, φ [rad].

    Returns:
        :class:`NavState`.
    """
    return NavState(
        _check_shape("nav_from_euler", "lat_rad", lat_rad, ()),
        _check_shape("nav_from_euler", "lon_rad", lon_rad, ()),
        _check_shape("nav_from_euler", "alt_m", alt_m, ()),
        _check_shape("nav_from_euler", "vel_ned_mps", vel_ned_mps, (3,)),
        rotations.euler_to_dcm(_f64(yaw_rad), _f64(pitch_rad), _f64(roll_rad)),
    )


def nav_errors(nav_est: NavState, nav_true: NavState) -> NavErrors:
    """Position, velocity and attitude errors of an estimate relative to the truth.

    Position (local flat projection with the WGS-84 radii at the true point,
    as thesis (4.5)-(4.6)):

        δn = (l_est − l_true)(R_N + h_true)
        δe = wrap(L_est − L_true)(R_E + h_true) cos l_true
        δd = −(h_est − h_true)

    Attitude: the attitude error vector ψ (resolved in the true L frame) of
    the computed body → local transformation relative to the true one,
    defined by C_est = (I − [ψ×]) C_true. This is the φ-angle (perturbation)
    form of the attitude error, with Titterton & Weston's sign convention
    (2nd ed. §12.3.1, Ĉ = (I − Ψ)C; the model of their §12.3.3 and of
    :mod:`jaxnav.nav.error_model`), not the ψ-angle form (whose error angles
    refer to the computed frame). It is evaluated exactly as

        ψ = −unskew(C_est C_trueᵀ)

    (the skew part of C_est C_trueᵀ is −[ψ×] to first order). The sign:
    an estimate rotated by a small angle ε about an L axis beyond the truth
    gives ψ = −ε along that axis; for a level attitude heading north,
    ψ ≈ −(δroll, δpitch, δyaw).

    Works on single states or (with ``jax.vmap``) on series.

    Args:
        nav_est: estimated :class:`NavState`.
        nav_true: true :class:`NavState`.

    Returns:
        :class:`NavErrors` (pos_ned_m [m], vel_ned_mps [m/s], psi_rad [rad]).
    """
    nav_est = _check_nav("nav_errors", nav_est)
    nav_true = _check_nav("nav_errors", nav_true)
    off = earth.delta_north_east_m(nav_true.lat_rad, nav_true.lon_rad, nav_est.lat_rad, nav_est.lon_rad, nav_true.alt_m)
    pos = jnp.stack([off.north_m, off.east_m, -(nav_est.alt_m - nav_true.alt_m)])
    vel = nav_est.vel_ned_mps - nav_true.vel_ned_mps
    psi = -rotations.unskew(nav_est.C_bl @ nav_true.C_bl.T)
    return NavErrors(pos, vel, psi)
