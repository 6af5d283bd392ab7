"""Linear INS error model in the local-level NED frame, and its discrete propagation.

Error state (9,), all resolved in NED at the true position:

======  =====================  ==========================================================
index   symbol                 definition
======  =====================  ==========================================================
0–2     δp = (δp_N, δp_E, δp_D)  δp_N = (R_N + h) δl,  δp_E = (R_E + h) cos l · δL,
                               δp_D = −δh  [m]  (δx = estimate − truth; radii at the truth)
3–5     δv                     v̂_L − v_L, NED components [m/s]
6–8     ψ                      attitude error [rad], Ĉ_bl = (I − [ψ×]) C_bl
======  =====================  ==========================================================

This is exactly :func:`jaxnav.nav.strapdown.nav_errors`. Sensor-error input
u = (δf_b, δω_b) (6,): accelerometer error [m/s²] and gyro error [rad/s] in
body axes (measured − true). The dynamics are δẋ = F δx + G u.

ψ is the attitude error of the computed body → local transformation with
respect to the true one (the "φ-angle" or perturbation form: Titterton &
Weston, *Strapdown Inertial Navigation Technology*, 2nd ed., §12.3.3, with
their sign convention Ĉ = (I − Ψ)C of §12.3.1; the same model as Groves,
*Principles of GNSS, Inertial, and Multisensor Integrated Navigation
Systems*, 2nd ed., §14.2.4 eqs. (14.63)–(14.71), whose attitude error is
δψ = −ψ and whose position error is in (δl, δL, δh)). Its equations:

    ψ̇   = −ω_in × ψ + δω_in − C_bl δω_b
    δv̇  = f_n × ψ + C_bl δf_b − (2ω_ie + ω_en) × δv − (2δω_ie + δω_en) × v + δg
    δṗ_N = δv_N + (−v_D δp_N + v_N δp_D) / (R_N + h)
    δṗ_E = δv_E + [ρ v_N / (R_N + h) − v_D / (R_E + h)] δp_E − ρ v_E δp_N / (R_N + h)
           + v_E δp_D / (R_E + h),      ρ = R_E' / (R_E + h) − tan l
    δṗ_D = δv_D

with f_n = C_bl f_b, ω_in = ω_ie + ω_en, R' = dR/dl, and the first-order
changes of the earth rate ω_ie = W_e (cos l, 0, −sin l), the transport rate
ω_en = (v_E/(R_E + h), −v_N/(R_N + h), −v_E tan l/(R_E + h)) (thesis (3.8)) and
the gravity g_pb(l, h) with position (δl = δp_N/(R_N + h), δh = −δp_D) and
velocity. The position rows come from differentiating the metre definition
above (the R_N' terms cancel; the R_E' term stays in ρ).

Gravity: δg = (∂g/∂l) δl + (∂g/∂h) δh. In the full model the partials are
those of jaxnav's gravity (:func:`jaxnav.math.earth.gravity_ned_mps2`, taken with
``jax.jacfwd``: that is the model of gravity the INS uses, not part of the
mechanisation being linearised). The vertical term is the gravity gradient
∂g_D/∂h ≈ −2g/R: it gives δv̇_D ≈ +(2g/R) δp_D, the unstable vertical channel
(time constant √(R/2g) ≈ 570 s). In this φ-angle form no explicit horizontal
g/R gravity term appears: the horizontal (Schuler) coupling runs through
f_n × ψ (≈ −g ẑ × ψ) and δω_en (δv/R), giving ω_s² = g/R; the ψ-angle form of
the same model (Titterton & Weston §12.3.2) shows it as a g/R gravity-error
term instead.

``textbook=True`` gives the usual printed simplification: R_N' = R_E' = 0 and
δg = (0, 0, (2g/R) δp_D) with R = √(R_N R_E) + h. It omits terms of relative
size O(e²) ≈ 0.7 % (radius derivatives) and O(f + m) ≈ 0.7 % of the vertical
gradient, plus the latitude and horizontal-component gradients of gravity
(below 1e-8 s⁻² at aircraft heights).

:func:`error_dynamics_jacfwd` gets (F, G) independently, by ``jax.jacfwd``
of the nonlinear mechanisation (:func:`jaxnav.nav.strapdown.strapdown_derivative`,
thesis (2.6)/(2.7)/(2.15)) through the error definition; the two agree to
round-off.

Discrete propagation over a step T uses Φ = exp(F T) and, for white input
noise of PSD matrix Q (E[u(t)u(s)ᵀ] = Q δ(t − s)), Van Loan's method
(C. F. Van Loan, "Computing integrals involving the matrix exponential",
IEEE Trans. Automatic Control 23(3), 1978):

    Q_d = ∫₀^T e^{Fs} G Q Gᵀ e^{Fᵀs} ds,   P_{k+1} = Φ P_k Φᵀ + Q_d.

Example:
    >>> import jax.numpy as jnp
    >>> from jaxnav.math import earth
    >>> from jaxnav.nav.strapdown import nav_from_euler
    >>> nav = nav_from_euler(0.0, 0.0, 0.0, jnp.zeros(3), 0.0, 0.0, 0.0)
    >>> F, G = error_dynamics_published(nav, -earth.gravity_ned_mps2(0.0, 0.0), earth.earth_rate_ned_radps(0.0))
    >>> F.shape, G.shape
    ((9, 9), (9, 6))
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import expm

from jaxnav.math import earth
from jaxnav.math.rotations import skew
from jaxnav.nav.strapdown import NavState, nav_errors, strapdown_derivative
from jaxnav.nav.strapdown import _check_nav, _check_shape, _f64  # shared argument checks

__all__ = [
    "N_STATES",
    "N_INPUTS",
    "error_dynamics_published",
    "error_dynamics_jacfwd",
    "perturb_nav",
    "discretize",
    "van_loan",
    "propagate_covariance",
    "propagate_error",
]

N_STATES = 9
"""Size of the error state (δp_NED, δv_NED, ψ)."""
N_INPUTS = 6
"""Size of the sensor-error input (δf_b, δω_b)."""




def _check_flag(func: str, name: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{func}: {name} must be a Python bool (static option); got {value!r}")
    return bool(value)




def _radius_derivatives(lat):
    """dR_N/dl and dR_E/dl of the WGS-84 radii [m/rad] (derivatives of Titterton & Weston §3.7)."""
    s, c = jnp.sin(lat), jnp.cos(lat)
    w2 = 1.0 - earth.E2 * s * s
    w = jnp.sqrt(w2)
    d_rn = 3.0 * earth.A_M * (1.0 - earth.E2) * earth.E2 * s * c / (w2 * w2 * w)
    d_re = earth.A_M * earth.E2 * s * c / (w2 * w)
    return d_rn, d_re


def error_dynamics_published(nav: NavState, f_b, omega_ib_b, *, textbook: bool = False):
    """F (9, 9) and G (9, 6) of the linear NED INS error model, written out.

    The φ-angle error equations of Titterton & Weston 2nd ed. §12.3.3 (Groves
    2nd ed. §14.2.4), with position error in NED metres; every equation and
    symbol is in the module docstring. Blocks (p = δp, v = δv, a = ψ):

        F_pp = position rows above,  F_pv = I,  F_pa = 0
        F_vp = [v×](2 ∂ω_ie/∂p + ∂ω_en/∂p) + ∂g/∂p,   F_vv = −[(2ω_ie + ω_en)×] + [v×] ∂ω_en/∂v
        F_va = [f_n×]
        F_ap = ∂ω_ie/∂p + ∂ω_en/∂p,   F_av = ∂ω_en/∂v,   F_aa = −[ω_in×]
        G_v,f = C_bl,   G_a,ω = −C_bl    (other blocks 0)

    with ∂/∂p = (1/(R_N + h)) ∂/∂l along δp_N and −∂/∂h along δp_D.

    Args:
        nav: true :class:`~jaxnav.nav.strapdown.NavState` about which to linearise.
        f_b: (3,) true specific force in body axes [m/s²].
        omega_ib_b: (3,) true body rate relative to inertial space [rad/s]; F and
            G do not depend on it in this error form (checked for shape only).
        textbook: static option; drop the radius-derivative terms and use the
            vertical-only gravity gradient 2g/R (see the module docstring).

    Returns:
        (F (9, 9) [mixed SI units, 1/s, 1/s²], G (9, 6)).
    """
    func = "error_dynamics_published"
    nav = _check_nav(func, nav)
    f_b = _check_shape(func, "f_b", f_b, (3,))
    _check_shape(func, "omega_ib_b", omega_ib_b, (3,))
    textbook = _check_flag(func, "textbook", textbook)

    lat, h, v, C = nav.lat_rad, nav.alt_m, nav.vel_ned_mps, nav.C_bl
    v_n, v_e, v_d = v[0], v[1], v[2]
    r_n = earth.meridian_radius_m(lat) + h
    r_e = earth.prime_vertical_radius_m(lat) + h
    s, c = jnp.sin(lat), jnp.cos(lat)
    t = s / c
    if textbook:
        d_rn = d_re = jnp.zeros((), jnp.float64)
    else:
        d_rn, d_re = _radius_derivatives(lat)
    zero = jnp.zeros((), jnp.float64)

    w_ie = earth.earth_rate_ned_radps(lat)
    w_en = earth.transport_rate_ned_radps(lat, h, v)
    w_in = w_ie + w_en
    f_n = C @ f_b

    # partial derivatives with respect to latitude and height
    dwie_dl = earth.OMEGA_E_RADPS * jnp.stack([-s, zero, -c])
    dwen_dl = jnp.stack([-v_e * d_re / r_e**2, v_n * d_rn / r_n**2, -v_e * (1.0 / (c * c * r_e) - t * d_re / r_e**2)])
    dwen_dh = jnp.stack([-v_e / r_e**2, v_n / r_n**2, v_e * t / r_e**2])
    dwen_dv = jnp.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]) * jnp.stack(
        [1.0 / r_e, 1.0 / r_n, zero]
    )[:, None]
    dwen_dv = dwen_dv.at[2, 1].set(-t / r_e)
    if textbook:
        r_mean = jnp.sqrt(earth.meridian_radius_m(lat) * earth.prime_vertical_radius_m(lat)) + h
        g_d = earth.normal_gravity_mps2(lat, h)
        dg_dl = jnp.zeros(3, jnp.float64)
        dg_dh = jnp.stack([zero, zero, -2.0 * g_d / r_mean])
    else:
        dg_dl, dg_dh = jax.jacfwd(earth.gravity_ned_mps2, argnums=(0, 1))(lat, h)

    # position error (metres) -> (δl, δh): δl = δp_N / r_n, δh = −δp_D
    e_n = jnp.array([1.0, 0.0, 0.0])
    e_d = jnp.array([0.0, 0.0, 1.0])

    def d_dp(d_dl, d_dh):
        return jnp.outer(d_dl, e_n) / r_n - jnp.outer(d_dh, e_d)

    dwie_dp = d_dp(dwie_dl, jnp.zeros(3, jnp.float64))
    dwen_dp = d_dp(dwen_dl, dwen_dh)
    dg_dp = d_dp(dg_dl, dg_dh)

    rho = d_re / r_e - t
    F_pp = jnp.stack(
        [
            jnp.stack([-v_d / r_n, zero, v_n / r_n]),
            jnp.stack([-rho * v_e / r_n, rho * v_n / r_n - v_d / r_e, v_e / r_e]),
            jnp.stack([zero, zero, zero]),
        ]
    )
    eye = jnp.eye(3, dtype=jnp.float64)
    V = skew(v)
    F_vp = V @ (2.0 * dwie_dp + dwen_dp) + dg_dp
    F_vv = -skew(2.0 * w_ie + w_en) + V @ dwen_dv
    F_va = skew(f_n)
    F_ap = dwie_dp + dwen_dp
    F_av = dwen_dv
    F_aa = -skew(w_in)
    Z = jnp.zeros((3, 3), jnp.float64)
    F = jnp.block([[F_pp, eye, Z], [F_vp, F_vv, F_va], [F_ap, F_av, F_aa]])
    G = jnp.block([[Z, Z], [C, Z], [Z, -C]])
    return F, G


def perturb_nav(nav: NavState, dx) -> NavState:
    """The navigation state whose error relative to ``nav`` is ``dx`` (to first order).

    l̂ = l + δp_N/(R_N + h),  L̂ = L + δp_E/((R_E + h) cos l),  ĥ = h − δp_D,
    v̂ = v + δv,  Ĉ_bl = (I − [ψ×]) C_bl

    the inverse of :func:`jaxnav.nav.strapdown.nav_errors` (exact for the
    position and velocity parts; Ĉ is orthonormal to first order in ψ).

    Args:
        nav: true :class:`~jaxnav.nav.strapdown.NavState`.
        dx: (9,) error state (δp_NED [m], δv_NED [m/s], ψ [rad]).

    Returns:
        the perturbed :class:`~jaxnav.nav.strapdown.NavState`.
    """
    nav = _check_nav("perturb_nav", nav)
    dx = _check_shape("perturb_nav", "dx", dx, (N_STATES,))
    scale = earth.north_east_m_per_rad(nav.lat_rad, nav.alt_m)
    return NavState(
        nav.lat_rad + dx[0] / scale.north_m_per_rad,
        nav.lon_rad + dx[1] / scale.east_m_per_rad,
        nav.alt_m - dx[2],
        nav.vel_ned_mps + dx[3:6],
        (jnp.eye(3, dtype=jnp.float64) - skew(dx[6:9])) @ nav.C_bl,
    )


def _error_vector(nav_est: NavState, nav_true: NavState) -> jax.Array:
    e = nav_errors(nav_est, nav_true)
    return jnp.concatenate([e.pos_ned_m, e.vel_ned_mps, e.psi_rad])


def error_dynamics_jacfwd(nav: NavState, f_b, omega_ib_b):
    """F (9, 9) and G (9, 6) by automatic differentiation of the nonlinear mechanisation.

    With x̂(δx) = :func:`perturb_nav` (nav, δx) and the error map
    e(x̂, x) = :func:`jaxnav.nav.strapdown.nav_errors`, the error rate is

        δẋ(δx, u) = ∂e/∂x̂ · f(x̂(δx), f_b + δf, ω_ib + δω) + ∂e/∂x · f(x, f_b, ω_ib)

    (a ``jax.jvp`` of e along both states' derivatives, f =
    :func:`jaxnav.nav.strapdown.strapdown_derivative`, thesis (2.6)/(2.7)/(2.15)),
    and F = ∂δẋ/∂δx, G = ∂δẋ/∂u at δx = 0, u = 0 (``jax.jacfwd``). The time
    change of the error definition itself (the radii and axes at the moving
    true point) is included because e depends on the true state.

    Args:
        nav: true :class:`~jaxnav.nav.strapdown.NavState` (C_bl orthonormal).
        f_b: (3,) true specific force in body axes [m/s²].
        omega_ib_b: (3,) true body rate relative to inertial space [rad/s].

    Returns:
        (F (9, 9), G (9, 6)).
    """
    func = "error_dynamics_jacfwd"
    nav = _check_nav(func, nav)
    f_b = _check_shape(func, "f_b", f_b, (3,))
    w_ib = _check_shape(func, "omega_ib_b", omega_ib_b, (3,))
    d_true = strapdown_derivative(nav, f_b, w_ib)

    def rate(dx, u):
        nav_hat = perturb_nav(nav, dx)
        d_hat = strapdown_derivative(nav_hat, f_b + u[:3], w_ib + u[3:])
        _, de = jax.jvp(_error_vector, (nav_hat, nav), (d_hat, d_true))
        return de

    dx0 = jnp.zeros(N_STATES, jnp.float64)
    u0 = jnp.zeros(N_INPUTS, jnp.float64)
    F, G = jax.jacfwd(rate, argnums=(0, 1))(dx0, u0)
    return F, G


# ---------------------------------------------------------------------------
# Discrete propagation
# ---------------------------------------------------------------------------


def _check_system(func, F, G):
    F = _f64(F)
    G = _f64(G)
    if F.ndim != 2 or F.shape[0] != F.shape[1]:
        raise ValueError(f"{func}: F must be a square (n, n) matrix, got shape {F.shape}")
    if G.ndim != 2 or G.shape[0] != F.shape[0]:
        raise ValueError(f"{func}: G must have shape ({F.shape[0]}, m), got {G.shape}")
    return F, G


def _check_steps(func, n):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"{func}: n must be a non-negative Python int (number of steps), got {n!r}")
    return int(n)


def discretize(F, G, dt):
    """Zero-order-hold discretisation: Φ = e^{FT}, Γ = ∫₀^T e^{Fs} ds G.

    Both from one matrix exponential: exp([[F, G], [0, 0]] T) = [[Φ, Γ], [0, I]]
    (Van Loan 1978, §1).

    Args:
        F: (n, n) system matrix [1/s].
        G: (n, m) input matrix.
        dt: step T [s].

    Returns:
        (Φ (n, n), Γ (n, m)).
    """
    F, G = _check_system("discretize", F, G)
    n, m = G.shape
    A = jnp.zeros((n + m, n + m), jnp.float64).at[:n, :n].set(F).at[:n, n:].set(G)
    E = expm(A * _f64(dt))
    return E[:n, :n], E[:n, n:]


def van_loan(F, G, Q, dt):
    """Φ and the discrete process-noise covariance Q_d by Van Loan's method.

    exp([[−F, G Q Gᵀ], [0, Fᵀ]] T) = [[·, Φ⁻¹ Q_d], [0, Φᵀ]]  ⇒  Φ = (lower-right)ᵀ,
    Q_d = Φ · (upper-right) = ∫₀^T e^{Fs} G Q Gᵀ e^{Fᵀs} ds

    (C. F. Van Loan, IEEE Trans. Automatic Control 23(3), 1978, Theorem 1;
    Brown & Hwang, *Introduction to Random Signals and Applied Kalman
    Filtering*, §3.9). Q_d is returned symmetrised.

    Args:
        F: (n, n) system matrix [1/s].
        G: (n, m) noise input matrix.
        Q: (m, m) PSD matrix of the white input noise [unit²/Hz = unit²·s].
        dt: step T [s].

    Returns:
        (Φ (n, n), Q_d (n, n)).
    """
    F, G = _check_system("van_loan", F, G)
    m = G.shape[1]
    Q = _check_shape("van_loan", "Q", Q, (m, m))
    n = F.shape[0]
    A = jnp.block([[-F, G @ Q @ G.T], [jnp.zeros((n, n), jnp.float64), F.T]]) * _f64(dt)
    E = expm(A)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T)


def propagate_covariance(F, G, Q, P0, dt, n):
    """Error covariance over n steps of a constant linear system driven by white noise.

    P_{k+1} = Φ P_k Φᵀ + Q_d,   (Φ, Q_d) = :func:`van_loan` (F, G, Q, T)

    Args:
        F: (N, N) error dynamics [1/s] (e.g. from :func:`error_dynamics_published`).
        G: (N, m) noise input matrix.
        Q: (m, m) PSD matrix of the input white noise (e.g. diag of the IMU noise
            densities squared, :mod:`jaxnav.nav.imu`).
        P0: (N, N) initial covariance.
        dt: step T [s].
        n: static number of steps (Python int ≥ 0).

    Returns:
        (n + 1, N, N): P_0 … P_n.
    """
    func = "propagate_covariance"
    F, G = _check_system(func, F, G)
    N = F.shape[0]
    P0 = _check_shape(func, "P0", P0, (N, N))
    n = _check_steps(func, n)
    Phi, Qd = van_loan(F, G, Q, dt)

    def step(P, _):
        P = Phi @ P @ Phi.T + Qd
        return P, P

    _, Ps = jax.lax.scan(step, P0, None, length=n)
    return jnp.concatenate([P0[None], Ps], axis=0)


def propagate_error(F, G, dx0, u, dt, n):
    """Deterministic error propagation under zero-order-held sensor errors.

    δx_{k+1} = Φ δx_k + Γ u_k,   (Φ, Γ) = :func:`discretize` (F, G, T)

    exact for δẋ = F δx + G u with u constant over each step.

    Args:
        F: (N, N) error dynamics [1/s].
        G: (N, m) input matrix.
        dx0: (N,) initial error.
        u: (m,) constant input (e.g. biases (δf_b [m/s²], δω_b [rad/s])) or
            (n, m) one input per step.
        dt: step T [s].
        n: static number of steps (Python int ≥ 0).

    Returns:
        (n + 1, N): δx_0 … δx_n.
    """
    func = "propagate_error"
    F, G = _check_system(func, F, G)
    N, m = G.shape
    dx0 = _check_shape(func, "dx0", dx0, (N,))
    n = _check_steps(func, n)
    u = _f64(u)
    if u.shape == (m,):
        u = jnp.broadcast_to(u, (n, m))
    elif u.shape != (n, m):
        raise ValueError(f"{func}: u must have shape ({m},) or ({n}, {m}), got {u.shape}")
    Phi, Gam = discretize(F, G, dt)

    def step(x, uk):
        x = Phi @ x + Gam @ uk
        return x, x

    _, xs = jax.lax.scan(step, dx0, u)
    return jnp.concatenate([dx0[None], xs], axis=0)
