"""Monte Carlo error draws of a trajectory-driven external INS, and their linear prediction.

A kinematic truth (:func:`jaxnav.nav.trajectory.generate`) supplies the true
navigation state and the error-free held IMU samples. Each *draw* i

1. takes the key ``k_i = fold_in(master, i)`` for its global index i
   (``docs/architecture.md``, "Random streams") and from it, by
   :func:`jaxnav.streams.fan_out`, three named sub-keys:
   ``fold_in(k_i, DRAW_IMU_ERRORS)`` for the IMU error constants
   (:func:`jaxnav.nav.imu.draw_imu_errors`), ``fold_in(k_i, DRAW_IMU_NOISE)``
   for the IMU noise processes (:func:`jaxnav.nav.imu.imu_measure`) and
   ``fold_in(k_i, DRAW_INITIAL_NAV)`` for the initial navigation error;
2. starts the INS from the truth perturbed by an initial error
   δx0 = (δp_NED, δv_NED, ψ) with independent N(0, σ²) components,

       l̂ = l + δp_N/(R_N + h),  L̂ = L + δp_E/((R_E + h) cos l),  ĥ = h − δp_D,
       v̂ = v + δv,  Ĉ_bl = orth((I − [ψ×]) C_bl)

   (:func:`jaxnav.nav.error_model.perturb_nav`, then the Gram–Schmidt
   re-orthonormalisation of thesis §2.1.3);
3. feeds sample k of the erroneous IMU (thesis §3.5) to the strapdown
   mechanisation (thesis (2.6)/(2.7)/(2.15), one solver step per sample,
   :func:`jaxnav.nav.strapdown.strapdown_step`);
4. logs the errors ``nav_errors(INS, truth)`` every ``decimate`` samples.

:func:`run_ins_draws` runs ``n_draws`` of them as one ``jax.jit(jax.vmap(...))``
call; the measurement noise is generated inside the time loop, so memory is
that of the logged errors only. Because draw i depends only on ``(master, i)``,
a chunked run (``draw_offset``) reproduces one big run bit for bit.

:func:`linear_error_statistics` predicts the same statistics from the linear
error model of :mod:`jaxnav.nav.error_model`, augmented with the IMU error
states (see its docstring); ``sqrt(mean² + variance)`` of a component is the
RMS over infinitely many draws.
"""

from __future__ import annotations

import functools
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav.math import rotations
from jaxnav import streams
from jaxnav.math.integrate import RK4
from jaxnav.nav import error_model, imu
from jaxnav.nav.ins_draw import InsDrawSpec, check_ins_draw_spec, draw_initial_nav
from jaxnav.nav.strapdown import NavErrors, NavState, _ins_field, nav_errors, strapdown_step
from jaxnav.nav.trajectory import Trajectory
from jaxnav._config import f64 as _f64

__all__ = [
    "InsDrawResult",
    "LinearErrorStatistics",
    "N_AUGMENTED_STATES",
    "run_ins_draws",
    "pooled_rms",
    "linear_error_statistics",
]



class InsDrawResult(NamedTuple):
    """Errors of a batch of INS draws at the logged times.

    Attributes:
        t_s: (n_log,) logged times [s] (every ``decimate``-th sample, from 0).
        errors: :class:`jaxnav.nav.strapdown.NavErrors` with arrays of shape
            (n_draws, n_log, 3) (pos_ned_m [m], vel_ned_mps [m/s], psi_rad
            [rad]); ``None`` when ``keep_errors=False``.
        rms: :class:`~jaxnav.nav.strapdown.NavErrors` with arrays (n_log, 3):
            the RMS over this call's draws of each component,
            sqrt((1/n) Σ_i e_i²).
        n_draws: number of draws in the batch (Python int), the weight of
            ``rms`` when pooling chunks (:func:`pooled_rms`).
    """

    t_s: jax.Array
    errors: NavErrors | None
    rms: NavErrors
    n_draws: int


class LinearErrorStatistics(NamedTuple):
    """Mean and covariance of the augmented linear error state at the logged times.

    Attributes:
        t_s: (n_log,) logged times [s].
        mean: (n_log, 33) mean of the augmented state (layout in
            :func:`linear_error_statistics`).
        cov: (n_log, 33, 33) its covariance.
        rms: :class:`~jaxnav.nav.strapdown.NavErrors` of (n_log, 3) arrays:
            sqrt(mean² + variance) of δp_NED [m], δv_NED [m/s] and ψ [rad],
            the RMS a Monte Carlo run converges to.
    """

    t_s: jax.Array
    mean: jax.Array
    cov: jax.Array
    rms: NavErrors


N_AUGMENTED_STATES = 33
"""Size of the augmented error state of :func:`linear_error_statistics`."""


# ---------------------------------------------------------------------------
# checks
# ---------------------------------------------------------------------------


def _check_trajectory(func: str, trajectory) -> Trajectory:
    if not isinstance(trajectory, Trajectory):
        raise ValueError(f"{func}: trajectory must be a jaxnav.nav.trajectory.Trajectory, got {type(trajectory).__name__}")
    n = trajectory.f_b_mps2.shape[0]
    if trajectory.t_s.shape != (n + 1,) or trajectory.omega_ib_b_radps.shape != (n, 3) or n < 1:
        raise ValueError(
            f"{func}: trajectory must hold N >= 1 IMU samples and N+1 truth states; got t_s {trajectory.t_s.shape}, "
            f"f_b_mps2 {trajectory.f_b_mps2.shape}, omega_ib_b_radps {trajectory.omega_ib_b_radps.shape}"
        )
    return trajectory


def _check_int(func: str, name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{func}: {name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_decimate(func: str, decimate, n_samples: int) -> int:
    decimate = _check_int(func, "decimate", decimate, 1)
    if n_samples % decimate != 0:
        raise ValueError(
            f"{func}: decimate = {decimate} must divide the trajectory's number of IMU samples ({n_samples})"
        )
    return decimate


def _check_sharding(func: str, sharding, n_draws: int):
    if not isinstance(sharding, jax.sharding.NamedSharding):
        raise ValueError(f"{func}: sharding must be a jax.sharding.NamedSharding, got {type(sharding).__name__}")
    spec = tuple(sharding.spec)
    if len(spec) != 1 or not isinstance(spec[0], str):
        raise ValueError(f"{func}: sharding.spec must name one mesh axis for the draw axis, e.g. PartitionSpec('batch'); got {sharding.spec}")
    axis = spec[0]
    size = sharding.mesh.shape[axis]
    if n_draws % size != 0:
        raise ValueError(f"{func}: n_draws = {n_draws} must be divisible by the {size} devices of mesh axis {axis!r}")
    return sharding.mesh, axis


def _sample_dt(trajectory: Trajectory) -> jax.Array:
    """The sample time T = t_1 − t_0 [s] (the generator's grid is t_k = k T)."""
    return trajectory.t_s[1] - trajectory.t_s[0]


def _truth_at(trajectory: Trajectory, idx) -> NavState:
    return jax.tree_util.tree_map(lambda a: a[idx], trajectory.nav)


# ---------------------------------------------------------------------------
# one draw (unbatched kernels)
# ---------------------------------------------------------------------------


def _one_draw(draw_index, master_key, trajectory: Trajectory, spec: InsDrawSpec, decimate: int, solver):
    """Logged NavErrors (n_log, 3) of draw ``draw_index``."""
    keys = streams.fan_out(master_key, draw_index)
    errors = imu.draw_imu_errors(keys.imu_errors, spec.imu)
    noise_key = streams.noise_keys(keys.imu_noise, "IMU_NOISE")  # folded once
    gm0 = imu.init_imu_noise_state(errors, noise_key)
    nav0 = draw_initial_nav(_truth_at(trajectory, 0), spec, keys.initial_nav)
    dt = _sample_dt(trajectory)
    n = trajectory.f_b_mps2.shape[0]
    solver_state0 = solver.init(
        _ins_field, jnp.zeros((), jnp.float64), nav0, (trajectory.f_b_mps2[0], trajectory.omega_ib_b_radps[0])
    )

    def step(carry, x):
        nav, gm, st = carry
        k, f_true, w_true = x
        f_meas, w_meas, gm = imu.imu_measure(f_true, w_true, errors, noise_key, k, dt, gm)
        t0 = k.astype(jnp.float64) * dt
        nav, st = strapdown_step(solver, nav, f_meas, w_meas, t0, t0 + dt, st)
        return (nav, gm, st), None

    ks = jnp.arange(n, dtype=jnp.int64)
    blocks = jax.tree_util.tree_map(
        lambda a: a.reshape((n // decimate, decimate) + a.shape[1:]),
        (ks, trajectory.f_b_mps2, trajectory.omega_ib_b_radps),
    )

    def block(carry, xs):
        carry, _ = jax.lax.scan(step, carry, xs)
        return carry, carry[0]

    _, navs = jax.lax.scan(block, (nav0, gm0, solver_state0), blocks)
    navs = jax.tree_util.tree_map(lambda a0, a: jnp.concatenate([a0[None], a], axis=0), nav0, navs)
    truth = _truth_at(trajectory, slice(None, None, decimate))
    return jax.vmap(nav_errors)(navs, truth)


def _rms(errors: NavErrors) -> NavErrors:
    return jax.tree_util.tree_map(lambda e: jnp.sqrt(jnp.mean(e * e, axis=0)), errors)


def _batch(indices, master_key, trajectory, spec, decimate, solver, keep_errors):
    errs = jax.vmap(_one_draw, in_axes=(0, None, None, None, None, None))(
        indices, master_key, trajectory, spec, decimate, solver
    )
    t = trajectory.t_s[::decimate]
    return t, (errs if keep_errors else None), _rms(errs)


_batch_jit = jax.jit(_batch, static_argnames=("decimate", "solver", "keep_errors"))


@functools.lru_cache(maxsize=32)
def _sharded_batch(mesh, axis, decimate, solver, keep_errors):
    """The batch as a ``shard_map`` over ``axis`` of ``mesh``: each device runs the 1-device program on its draws."""
    P = jax.sharding.PartitionSpec

    def local(indices, master_key, trajectory, spec):
        errs = jax.vmap(_one_draw, in_axes=(0, None, None, None, None, None))(
            indices, master_key, trajectory, spec, decimate, solver
        )
        sum_sq = jax.tree_util.tree_map(lambda e: jax.lax.psum(jnp.sum(e * e, axis=0), axis), errs)
        return (errs, sum_sq) if keep_errors else sum_sq

    out_specs = (P(axis), P()) if keep_errors else P()
    mapped = jax.shard_map(local, mesh=mesh, in_specs=(P(axis), P(), P(), P()), out_specs=out_specs, check_vma=False)

    def run(indices, master_key, trajectory, spec):
        out = mapped(indices, master_key, trajectory, spec)
        errs, sum_sq = out if keep_errors else (None, out)
        n = float(indices.shape[0])
        rms = jax.tree_util.tree_map(lambda x: jnp.sqrt(x / n), sum_sq)
        return trajectory.t_s[::decimate], errs, rms

    return jax.jit(run)


# ---------------------------------------------------------------------------
# the batched call
# ---------------------------------------------------------------------------


def run_ins_draws(
    trajectory: Trajectory,
    spec: InsDrawSpec,
    key,
    n_draws: int,
    *,
    decimate: int,
    draw_offset: int = 0,
    solver=None,
    keep_errors: bool = True,
    sharding=None,
) -> InsDrawResult:
    """Run ``n_draws`` Monte Carlo error draws of the external INS along a trajectory.

    Draw i (global index g = draw_offset + i) uses the key fold_in(key, g)
    and integrates, for samples k = 0 … N−1 held over [kT, (k+1)T],

        f̃_k, ω̃_k = IMU error model of the true samples (thesis §3.5,
                     :func:`jaxnav.nav.imu.imu_measure`)
        x̂_{k+1}  = strapdown step of thesis (2.6)/(2.7)/(2.15) driven by
                     (f̃_k, ω̃_k), then re-orthonormalisation (thesis §2.1.3)

    from x̂_0 of :func:`jaxnav.nav.ins_draw.draw_initial_nav`, and logs
    e = ``nav_errors(x̂, x_true)`` (INS minus truth: δp_NED, δv_NED, ψ) at
    t = j·decimate·T. All draws run as one ``jax.jit(jax.vmap(...))``; the
    compiled program is cached per (trajectory shape, n_draws, decimate,
    solver, keep_errors), so chunked calls with the same chunk size do not
    recompile. Results are independent of the chunking: draws g of a run
    with offsets equal draws g of one big run exactly.

    Args:
        trajectory: :class:`jaxnav.nav.trajectory.Trajectory` (truth states
            ``nav`` at t_k and held ideal samples ``f_b_mps2``,
            ``omega_ib_b_radps``; the sample time T is t_1 − t_0).
        spec: :class:`jaxnav.nav.ins_draw.InsDrawSpec`.
        key: master PRNG key.
        n_draws: number of draws in this call (Python int ≥ 1).
        decimate: log every ``decimate``-th sample (Python int ≥ 1 dividing N).
        draw_offset: global index of this call's first draw (int ≥ 0; not
            static, changing it does not recompile).
        solver: a :mod:`jaxnav.math.integrate` solver; default ``RK4()``.
        keep_errors: static; return per-draw errors (True) or only the RMS.
        sharding: optional ``jax.sharding.NamedSharding`` of the draw axis
            (e.g. ``NamedSharding(mesh, PartitionSpec('batch'))`` on
            ``jax.make_mesh((n,), ('batch',))``). The draws are split with
            ``jax.shard_map``, so each device runs the 1-device program on its
            share. The per-draw errors equal the unsharded ones to rounding
            (XLA compiles the partitioned program on its own and its fusion
            choices can move the last bit: relative differences of order
            1e-15 have been seen in position and velocity); the RMS is
            summed across devices with ``psum``. ``n_draws`` must be
            divisible by the number of devices of the axis.

    Returns:
        :class:`InsDrawResult` (t_s (n_log,), errors (n_draws, n_log, 3) each,
        rms (n_log, 3) each, n_draws).
    """
    func = "run_ins_draws"
    trajectory = _check_trajectory(func, trajectory)
    spec = check_ins_draw_spec(func, spec)
    n_draws = _check_int(func, "n_draws", n_draws, 1)
    draw_offset = _check_int(func, "draw_offset", draw_offset, 0)
    decimate = _check_decimate(func, decimate, trajectory.f_b_mps2.shape[0])
    if not isinstance(keep_errors, (bool, np.bool_)):
        raise ValueError(f"{func}: keep_errors must be a Python bool, got {keep_errors!r}")
    solver = RK4() if solver is None else solver
    indices = np.arange(draw_offset, draw_offset + n_draws, dtype=np.int64)
    if sharding is None:
        t, errs, rms = _batch_jit(
            jnp.asarray(indices), key, trajectory, spec, decimate=decimate, solver=solver, keep_errors=bool(keep_errors)
        )
    else:
        mesh, axis = _check_sharding(func, sharding, n_draws)
        indices = jax.device_put(indices, sharding)
        t, errs, rms = _sharded_batch(mesh, axis, decimate, solver, bool(keep_errors))(indices, key, trajectory, spec)
    return InsDrawResult(t, errs, rms, n_draws)


def pooled_rms(results: Sequence[InsDrawResult]) -> NavErrors:
    """RMS over all draws of several chunks: sqrt(Σ_j n_j rms_j² / Σ_j n_j).

    Args:
        results: :class:`InsDrawResult` s of the same trajectory and decimation.

    Returns:
        :class:`~jaxnav.nav.strapdown.NavErrors` of (n_log, 3) RMS arrays.
    """
    results = list(results)
    if not results:
        raise ValueError("pooled_rms: results must not be empty")
    total = float(sum(r.n_draws for r in results))
    return jax.tree_util.tree_map(
        lambda *rs: jnp.sqrt(sum(float(r.n_draws) * x * x for r, x in zip(results, rs)) / total),
        *[r.rms for r in results],
    )


# ---------------------------------------------------------------------------
# linear prediction
# ---------------------------------------------------------------------------

# augmented state layout
_NAV = slice(0, 9)
_BA, _BG = slice(9, 12), slice(12, 15)  # constant bias + bias random walk
_GA, _GG = slice(15, 18), slice(18, 21)  # Gauss–Markov bias
_SA, _TA = slice(21, 24), slice(24, 27)  # accelerometer scale factor, misalignment
_SG, _TG = slice(27, 30), slice(30, 33)  # gyro scale factor, misalignment


def _augmented_system(nav: NavState, f_b, w_ib, spec: InsDrawSpec):
    """(F (33, 33), G (33, 18)) of the augmented error model at one truth point."""
    F9, G9 = error_model.error_dynamics_published(nav, f_b, w_ib)
    Ga, Gg = G9[:, :3], G9[:, 3:]
    # δf = c_a + β_a + diag(f) s_a + [f×] θ_a ;  δω likewise (first order in the errors)
    Bf = jnp.concatenate([jnp.diag(f_b), rotations.skew(f_b)], axis=1)
    Bw = jnp.concatenate([jnp.diag(w_ib), rotations.skew(w_ib)], axis=1)
    n = N_AUGMENTED_STATES
    F = jnp.zeros((n, n), jnp.float64)
    F = F.at[_NAV, _NAV].set(F9)
    F = F.at[_NAV, _BA].set(Ga).at[_NAV, _GA].set(Ga).at[_NAV, 21:27].set(Ga @ Bf)
    F = F.at[_NAV, _BG].set(Gg).at[_NAV, _GG].set(Gg).at[_NAV, 27:33].set(Gg @ Bw)
    p = spec.imu
    F = F.at[_GA, _GA].set(-jnp.diag(1.0 / _f64(p.accel_gm_time_s)))
    F = F.at[_GG, _GG].set(-jnp.diag(1.0 / _f64(p.gyro_gm_time_s)))
    # white inputs: (w_a, w_g, bias-rate noise a, g, Gauss–Markov drivers a, g)
    G = jnp.zeros((n, 18), jnp.float64)
    eye = jnp.eye(3, dtype=jnp.float64)
    G = G.at[_NAV, 0:3].set(Ga).at[_NAV, 3:6].set(Gg)
    G = G.at[_BA, 6:9].set(eye).at[_BG, 9:12].set(eye).at[_GA, 12:15].set(eye).at[_GG, 15:18].set(eye)
    return F, G


def _augmented_initial(spec: InsDrawSpec):
    p = spec.imu
    f = _f64
    zero = jnp.zeros(3, jnp.float64)
    mean = jnp.concatenate(
        [zero, zero, zero, f(p.accel_bias_mps2.mean), f(p.gyro_bias_radps.mean), zero, zero,
         f(p.accel_scale_factor.mean), f(p.accel_misalignment_rad.mean),
         f(p.gyro_scale_factor.mean), f(p.gyro_misalignment_rad.mean)]
    )
    std = jnp.concatenate(
        [spec.pos_std_ned_m, spec.vel_std_ned_mps, spec.att_std_rad, f(p.accel_bias_mps2.std), f(p.gyro_bias_radps.std),
         f(p.accel_gm_std_mps2), f(p.gyro_gm_std_radps),
         f(p.accel_scale_factor.std), f(p.accel_misalignment_rad.std),
         f(p.gyro_scale_factor.std), f(p.gyro_misalignment_rad.std)]
    )
    psd = jnp.concatenate(
        [f(p.accel_noise_density_mps2_rthz) ** 2, f(p.gyro_noise_density_radps_rthz) ** 2,
         f(p.accel_rw_density_mps3_rthz) ** 2, f(p.gyro_rw_density_radps2_rthz) ** 2,
         2.0 * f(p.accel_gm_std_mps2) ** 2 / f(p.accel_gm_time_s), 2.0 * f(p.gyro_gm_std_radps) ** 2 / f(p.gyro_gm_time_s)]
    )
    return mean, jnp.diag(std * std), jnp.diag(psd)


def linear_error_statistics(
    trajectory: Trajectory, spec: InsDrawSpec, *, decimate: int, stride: int = 1
) -> LinearErrorStatistics:
    """Mean and covariance of the INS errors predicted by the linear error model.

    Augmented state x (33,), all random constants or processes of the draws
    of :func:`run_ins_draws` made states:

    ======  ==========  =============================================================
    index   symbol      meaning
    ======  ==========  =============================================================
    0–8     δx          δp_NED [m], δv_NED [m/s], ψ [rad] (:mod:`jaxnav.nav.error_model`)
    9–11    c_a         accelerometer bias b_a + random walk r_a [m/s²]:  ċ_a = n_ra
    12–14   c_g         gyro bias b_g + random walk r_g [rad/s]:  ċ_g = n_rg
    15–17   β_a         accelerometer Gauss–Markov bias:  β̇ = −β/τ + n_βa
    18–20   β_g         gyro Gauss–Markov bias
    21–26   s_a, θ_a    accelerometer scale factor [–] and misalignment [rad]: constant
    27–32   s_g, θ_g    gyro scale factor and misalignment: constant
    ======  ==========  =============================================================

    The sensor errors to first order in the error magnitudes (thesis §3.5):

        δf = c_a + β_a + diag(f_b) s_a + [f_b×] θ_a + w_a
        δω = c_g + β_g + diag(ω_ib) s_g + [ω_ib×] θ_g + w_g

    so with (F₉, G₉ = [G_f G_ω]) of
    :func:`jaxnav.nav.error_model.error_dynamics_published` at the truth and
    the held ideal sample k,

        δẋ = F₉ δx + G_f δf + G_ω δω

    White inputs (PSD Q, diagonal): w_a, w_g (density² N², thesis §3.5 noise
    held over T with variance N²/T), bias-rate noise K², Gauss–Markov
    drivers 2σ²/τ. Initial mean: zero navigation error, the spec's means of
    b, s, θ; initial covariance: diag of the spec's stds² (β_0 stationary:
    σ²). Per sample k, with (Φ_k, Q_d,k) = :func:`jaxnav.nav.error_model.van_loan`
    (F_k, G_k, Q, T) (the time-varying form of
    :func:`jaxnav.nav.error_model.propagate_covariance`),

        m_{k+1} = Φ_k m_k,   P_{k+1} = Φ_k P_k Φ_kᵀ + Q_d,k

    and the RMS of a component over the draws tends to sqrt(m_i² + P_ii).

    ``stride`` > 1 propagates over intervals of ``stride`` samples
    (T_s = stride·T) with F and G taken at the truth of sample
    k0 + ⌊stride/2⌋ (the interval's midpoint for even strides) and the mean
    of the interval's held samples — the midpoint rule for the time-varying
    system, second-order accurate in T_s. It trades accuracy that is
    negligible while T_s is short against the manoeuvre time scales (a 1 s
    interval against turn rates of a few °/s) for ``stride`` times fewer
    matrix exponentials.
    Neglected: products of error magnitudes (e.g. s θ f, ψ², the scale
    factor times a misalignment), the difference between held and continuous
    white noise within a step, and the INS's own discretisation error.

    Args:
        trajectory: :class:`jaxnav.nav.trajectory.Trajectory`.
        spec: :class:`jaxnav.nav.ins_draw.InsDrawSpec`.
        decimate: log every ``decimate``-th sample (Python int ≥ 1 dividing N).
        stride: samples per propagation interval (Python int ≥ 1 dividing
            ``decimate``); 1 propagates sample by sample.

    Returns:
        :class:`LinearErrorStatistics` at t = j·decimate·T.
    """
    func = "linear_error_statistics"
    trajectory = _check_trajectory(func, trajectory)
    spec = check_ins_draw_spec(func, spec)
    n = trajectory.f_b_mps2.shape[0]
    decimate = _check_decimate(func, decimate, n)
    stride = _check_int(func, "stride", stride, 1)
    if decimate % stride != 0:
        raise ValueError(f"{func}: stride = {stride} must divide decimate = {decimate}")
    dt = _sample_dt(trajectory) * float(stride)
    m0, P0, Q = _augmented_initial(spec)

    def step(carry, x):
        m, P = carry
        nav, f_b, w_ib = x
        F, G = _augmented_system(nav, f_b, w_ib, spec)
        Phi, Qd = error_model.van_loan(F, G, Q, dt)
        P = Phi @ P @ Phi.T + Qd
        return (Phi @ m, 0.5 * (P + P.T)), None

    n_int = n // stride
    truth = _truth_at(trajectory, slice(stride // 2, n, stride))
    f_mean = trajectory.f_b_mps2.reshape(n_int, stride, 3).mean(axis=1)
    w_mean = trajectory.omega_ib_b_radps.reshape(n_int, stride, 3).mean(axis=1)
    per_log = decimate // stride
    blocks = jax.tree_util.tree_map(
        lambda a: a.reshape((n_int // per_log, per_log) + a.shape[1:]), (truth, f_mean, w_mean)
    )

    def block(carry, xs):
        carry, _ = jax.lax.scan(step, carry, xs)
        return carry, carry

    _, (ms, Ps) = jax.lax.scan(block, (m0, P0), blocks)
    ms = jnp.concatenate([m0[None], ms], axis=0)
    Ps = jnp.concatenate([P0[None], Ps], axis=0)
    var = jnp.diagonal(Ps, axis1=1, axis2=2)
    rms = jnp.sqrt(ms * ms + var)
    return LinearErrorStatistics(trajectory.t_s[::decimate], ms, Ps, NavErrors(rms[:, 0:3], rms[:, 3:6], rms[:, 6:9]))
