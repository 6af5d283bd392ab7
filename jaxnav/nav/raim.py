"""Receiver autonomous integrity monitoring (RAIM): the snapshot residual test, fault detection and exclusion of one
satellite (FDE), and the horizontal protection level.

One epoch, n used satellites with pseudoranges ρ_i of white errors σ_i, unknowns x = (r, b) (ECEF position [m],
clock bias [m]). The weighted least-squares fix (Gauss–Newton from x₀, Kaplan & Hegarty, *Understanding GPS*,
2nd ed., §7.1; Misra & Enge, 2nd ed., §6.1)::

    g_i = [−u_iᵀ  1],  u_i = (s_i − r̂)/|s_i − r̂|,   W = diag(m_i/σ_i²)  (m_i the use mask)
    N = Gᵀ W G,   δx = N⁻¹ Gᵀ W (ρ − ρ̂)

and the residual test (Parkinson & Axelrad, *Navigation* 35(2), 1988; Groves, *Principles of GNSS, Inertial, and
Multisensor Integrated Navigation Systems*, 2nd ed., ch. 17)::

    SSE = Σ_i m_i (ρ_i − ρ̂_i(x̂))² / σ_i²  ~  χ²_{n−4}   without a fault
    fault detected  ⇔  SSE > T_{n−4},   T_ν = F⁻¹_{χ²_ν}(1 − P_FA)

so each epoch's false-alarm probability is P_FA by design (n ≥ 5). A bias β on satellite i adds
β W^{½}(I − P) e_i to the normalised residuals (P the projection onto the column space of W^{½} G) and makes
SSE non-central with λ_i = β² w_i (1 − w_i g_iᵀ N⁻¹ g_i) = β² w_i S_ii; it moves the fix by δx = β w_i N⁻¹ g_i.

**Exclusion** (n ≥ 6): after a detection each used satellite j is left out in turn; the subset fix's SSE_j is
tested against T_{n−5}; the satellite whose subset has the smallest SSE_j is excluded when that subset passes,
and the fix is that subset's. A detection whose best subset fails (or n = 5) is reported unexcluded.

**Horizontal protection level** (the slope method; Brown & Chin, *Global Positioning System: Theory and
Applications* vol. III, ION 1998; Groves ch. 17)::

    slope_i = |(w_i N⁻¹ g_i)_{N,E}| / √(w_i S_ii)      [m of horizontal error per unit √λ]
    HPL = max_i slope_i · (√T_{n−4} + k_MD),   k_MD = Φ⁻¹(1 − P_MD)

the horizontal error of the smallest bias on the worst satellite that the test detects with probability ≥ 1 − P_MD
(the non-centrality taken as (√T + k_MD)², exact for ν = 1 and conservative above: the noise orthogonal to the
fault direction only adds to SSE). The fix's own noise is not added.

Everything is fixed-size and branch-free (masks, ``jnp.where``): one compiled program serves any number of
tracked satellites, and ``vmap`` over epochs and draws is plain XLA. The 4 × 4 normal equations are solved by an
unrolled Cholesky factorisation (:func:`_chol_solve4`) instead of ``jnp.linalg``, whose batched LAPACK calls are
slow under ``vmap`` on a CPU.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav._concrete import concrete
from jaxnav._config import f64 as _f64
from jaxnav.math import earth
from jaxnav.nav.allan import chi2_ppf

__all__ = ["RaimResult", "raim_thresholds", "wls_fix", "raim_fde", "inject_fault"]

_F = jnp.float64


class RaimResult(NamedTuple):
    """One epoch's RAIM/FDE outcome (add leading axes with ``vmap``).

    Attributes:
        pos_ecef_m: (3,) the fix after exclusion (the all-satellite fix when nothing is excluded) [m].
        clock_m: () its clock bias [m].
        n_used: () int, satellites in the final fix.
        test_statistic: () SSE of the all-satellite fix (normalised by σ_i²).
        threshold: () T_{n−4} (+inf with n < 5: no test).
        detected: () bool, SSE > T_{n−4}.
        excluded: () int, index of the excluded satellite, −1 if none.
        excluded_ok: () bool, the subset without ``excluded`` passed its test T_{n−5}.
        hpl_m: () horizontal protection level of the final satellite set [m] (+inf where it has fewer than 5).
        available: () bool, n ≥ 5 (detection possible).
    """

    pos_ecef_m: jax.Array
    clock_m: jax.Array
    n_used: jax.Array
    test_statistic: jax.Array
    threshold: jax.Array
    detected: jax.Array
    excluded: jax.Array
    excluded_ok: jax.Array
    hpl_m: jax.Array
    available: jax.Array


def _check_prob(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 < float(value) < 0.5:
        raise ValueError(f"raim_fde: {name} must be a probability in (0, 0.5), got {value!r}")
    return float(value)


def raim_thresholds(n_sat: int, p_fa: float) -> np.ndarray:
    """T_ν = F⁻¹_{χ²_ν}(1 − P_FA) for ν = 0 … n_sat (index ν; T_0 = +inf: no redundancy, no test).

    Args:
        n_sat: the largest satellite count (static int ≥ 1).
        p_fa: false-alarm probability per test, in (0, 0.5).

    Returns:
        (n_sat + 1,) float64 NumPy array.
    """
    if isinstance(n_sat, bool) or not isinstance(n_sat, (int, np.integer)) or n_sat < 1:
        raise ValueError(f"raim_thresholds: n_sat must be an int >= 1, got {n_sat!r}")
    p_fa = _check_prob("p_fa", p_fa)
    with jax.ensure_compile_time_eval():
        t = np.asarray(chi2_ppf(np.full(n_sat, 1.0 - p_fa), np.arange(1, n_sat + 1, dtype=np.float64)))
    return np.concatenate([[np.inf], t])


def _chol_solve4(A, B):
    """Solve A X = B for a symmetric positive-definite 4 × 4 A (B: (4,) or (4, k)) by an unrolled Cholesky A = L Lᵀ."""
    n = 4
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        s = A[j, j] - sum(L[j][k] ** 2 for k in range(j))
        L[j][j] = jnp.sqrt(jnp.maximum(s, 1e-300))
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    y = [None] * n
    for i in range(n):
        y[i] = (B[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return jnp.stack(x)


def _geometry(sat, pos):
    d = sat - pos
    rng = jnp.sqrt(jnp.sum(d * d, axis=-1))
    return rng, jnp.concatenate([-d / rng[:, None], jnp.ones_like(rng)[:, None]], axis=-1)


def _normal(w, g, enough):
    N = jnp.einsum("i,ij,ik->jk", w, g, g)
    return jnp.where(enough, N, jnp.eye(4, dtype=_F))


def wls_fix(sat_ecef_m, rho_m, mask, x0, sigma_m, *, n_iter: int = 6):
    """Weighted least-squares position and clock (module docstring), fixed ``n_iter`` Gauss–Newton steps.

    Args:
        sat_ecef_m: (n_sat, 3) satellite positions, reception-time ECEF frame [m].
        rho_m: (n_sat,) pseudoranges [m].
        mask: (n_sat,) bool, satellites used.
        x0: (4,) start: ECEF position [m] and clock bias [m].
        sigma_m: () or (n_sat,) pseudorange σ_i [m].
        n_iter: static int ≥ 1.

    Returns:
        ``(x, sse, g, w)``: the (4,) fix (x0 where fewer than 4 satellites are used), the normalised SSE, the
        (n_sat, 4) geometry rows at the fix and the weights m_i/σ_i².
    """
    m = jnp.asarray(mask).astype(_F)
    w = m / jnp.broadcast_to(_f64(sigma_m), m.shape) ** 2
    enough = jnp.sum(m) >= 4.0
    sat, rho = _f64(sat_ecef_m), _f64(rho_m)

    def step(x, _):
        rng, g = _geometry(sat, x[:3])
        dx = _chol_solve4(_normal(w, g, enough), g.T @ (w * (rho - rng - x[3])))
        return x + jnp.where(enough, dx, 0.0), None

    x, _ = jax.lax.scan(step, _f64(x0), None, length=n_iter)
    rng, g = _geometry(sat, x[:3])
    r = rho - rng - x[3]
    return x, jnp.sum(w * r * r), g, w


def _hpl(x, g, w, n_used, thresholds, k_md):
    """Slope-method HPL of one satellite set (module docstring); +inf with fewer than 5 satellites."""
    enough = n_used >= 5
    N = _normal(w, g, n_used >= 4)
    Ninv_g = _chol_solve4(N, g.T)  # (4, n_sat): N⁻¹ g_i
    s_ii = 1.0 - w * jnp.sum(g.T * Ninv_g, axis=0)  # S_ii of the normalised residuals
    geo = earth.ecef_to_geodetic(x[:3])
    C = earth.C_en(geo.lat_rad, geo.lon_rad)
    dpos_ned = C @ (Ninv_g[:3] * w)  # (3, n_sat): horizontal error per metre of bias on satellite i
    num = jnp.sqrt(dpos_ned[0] ** 2 + dpos_ned[1] ** 2)
    den = jnp.sqrt(jnp.maximum(w * s_ii, 0.0))
    slope = jnp.where(den > 1e-12 * jnp.sqrt(jnp.maximum(w, 1e-300)), num / jnp.where(den > 0, den, 1.0), jnp.inf)
    slope = jnp.where(w > 0, slope, 0.0)
    T = thresholds[jnp.clip(n_used - 4, 0, thresholds.shape[0] - 1)]
    return jnp.where(enough, jnp.max(slope) * (jnp.sqrt(T) + k_md), jnp.inf)


def raim_fde(sat_ecef_m, rho_m, tracked, x0, sigma_m, *, p_fa: float = 1e-3, p_md: float = 1e-3,
             n_iter: int = 6) -> RaimResult:
    """One epoch of snapshot RAIM: residual test, exclusion of one satellite, horizontal protection level.

    The tests, thresholds and the protection level are those of the module docstring: SSE of the weighted
    least-squares fix against T_{n−4} = F⁻¹_{χ²}(1 − P_FA); on a detection every one-satellite-out subset
    (n ≥ 6) against T_{n−5}, the satellite of the smallest passing SSE excluded; HPL of the final set by the
    slope method with k_MD = Φ⁻¹(1 − P_MD).

    Args:
        sat_ecef_m: (n_sat, 3) satellite positions at transmission in the reception-time ECEF frame [m].
        rho_m: (n_sat,) pseudoranges [m].
        tracked: (n_sat,) bool, satellites available.
        x0: (3,) or (4,) start of the fix (ECEF position [m], clock [m]), e.g. the INS position.
        sigma_m: () or (n_sat,) pseudorange σ [m] (> 0).
        p_fa: false-alarm probability per epoch (static float in (0, 0.5)).
        p_md: missed-detection probability of the protection level (static float in (0, 0.5)).
        n_iter: Gauss–Newton steps of the all-satellite fix (the subset fixes start from it and take 2).

    Returns:
        :class:`RaimResult`.

    Raises:
        ValueError: on bad shapes, probabilities or σ.
    """
    sat = _f64(sat_ecef_m)
    if sat.ndim != 2 or sat.shape[1] != 3:
        raise ValueError(f"raim_fde: sat_ecef_m must have shape (n_sat, 3), got {sat.shape}")
    n_sat = sat.shape[0]
    for name, v in (("rho_m", rho_m), ("tracked", tracked)):
        if np.shape(v) != (n_sat,):
            raise ValueError(f"raim_fde: {name} must have shape ({n_sat},), got {np.shape(v)}")
    if np.shape(x0) not in ((3,), (4,)):
        raise ValueError(f"raim_fde: x0 must have shape (3,) or (4,), got {np.shape(x0)}")
    if np.shape(sigma_m) not in ((), (n_sat,)):
        raise ValueError(f"raim_fde: sigma_m must be a scalar or have shape ({n_sat},), got {np.shape(sigma_m)}")
    s = concrete(sigma_m)
    if s is not None and not np.all(np.isfinite(s) & (s > 0)):
        raise ValueError(f"raim_fde: sigma_m must be finite and > 0 [m], got {s!r}")
    if isinstance(n_iter, bool) or not isinstance(n_iter, int) or n_iter < 1:
        raise ValueError(f"raim_fde: n_iter must be an int >= 1, got {n_iter!r}")
    p_md = _check_prob("p_md", p_md)
    thresholds = jnp.asarray(raim_thresholds(n_sat, p_fa))
    with jax.ensure_compile_time_eval():
        k_md = float(jax.scipy.special.ndtri(1.0 - p_md))
    x0 = _f64(x0)
    if x0.shape == (3,):
        x0 = jnp.concatenate([x0, jnp.zeros(1, _F)])
    tr = jnp.asarray(tracked, bool)
    n = jnp.sum(tr.astype(jnp.int32))

    x_all, sse, g, w = wls_fix(sat, rho_m, tr, x0, sigma_m, n_iter=n_iter)
    T_all = thresholds[jnp.clip(n - 4, 0, n_sat)]
    available = n >= 5
    detected = available & (sse > T_all)

    # every one-out subset, from the all-satellite fix
    def subset(j):
        m_j = tr & (jnp.arange(n_sat, dtype=jnp.int32) != j)
        x_j, sse_j, g_j, w_j = wls_fix(sat, rho_m, m_j, x_all, sigma_m, n_iter=2)
        return x_j, sse_j

    x_sub, sse_sub = jax.vmap(subset)(jnp.arange(n_sat, dtype=jnp.int32))
    sse_sub = jnp.where(tr, sse_sub, jnp.inf)
    j_best = jnp.argmin(sse_sub)
    T_sub = thresholds[jnp.clip(n - 5, 0, n_sat)]
    ok = (n >= 6) & (sse_sub[j_best] <= T_sub)
    exclude = detected & ok
    excluded = jnp.where(exclude, j_best, -1).astype(jnp.int32)
    x = jnp.where(exclude, x_sub[j_best], x_all)
    final = tr & (jnp.arange(n_sat, dtype=jnp.int32) != excluded)
    n_final = jnp.sum(final.astype(jnp.int32))
    # the final set's geometry at its fix (no further Gauss–Newton step)
    g_f = _geometry(sat, x[:3])[1]
    w_f = final.astype(_F) / jnp.broadcast_to(_f64(sigma_m), (n_sat,)) ** 2
    hpl = _hpl(x, g_f, w_f, n_final, thresholds, k_md)
    return RaimResult(pos_ecef_m=x[:3], clock_m=x[3], n_used=n_final, test_statistic=sse,
                      threshold=jnp.where(available, T_all, jnp.inf), detected=detected, excluded=excluded,
                      excluded_ok=exclude, hpl_m=hpl, available=available)


def inject_fault(rho_m, t_s, sat_index, start_s, *, step_m=0.0, ramp_mps=0.0, rate_mps=None):
    """Add a step and/or ramp fault on one satellite's pseudorange (and the ramp on its rate) from ``start_s`` on.

        ρ_i(t) += H(t − t_f) (β + β̇ (t − t_f)),   ρ̇_i(t) += H(t − t_f) β̇     for i = sat_index

    Args:
        rho_m: (..., N, n_sat) pseudoranges [m] (leading axes e.g. draws).
        t_s: (N,) the measurement times [s].
        sat_index: int or an integer array of the leading shape (a satellite per draw).
        start_s: fault onset t_f [s] (scalar or of the leading shape).
        step_m: step β [m].
        ramp_mps: ramp rate β̇ [m/s].
        rate_mps: optional (..., N, n_sat) pseudorange rates to fault with the ramp.

    Returns:
        The faulted ``rho_m`` (and ``rate_mps`` when given, as a pair).
    """
    rho = _f64(rho_m)
    if rho.ndim < 2:
        raise ValueError(f"inject_fault: rho_m must have shape (..., N, n_sat), got {rho.shape}")
    N, n_sat = rho.shape[-2:]
    t = _f64(t_s)
    if t.shape != (N,):
        raise ValueError(f"inject_fault: t_s must have shape ({N},), got {t.shape}")
    lead = rho.shape[:-2]
    idx = jnp.broadcast_to(jnp.asarray(sat_index).astype(jnp.int32), lead)
    c = concrete(sat_index)
    if c is not None and (np.any(np.asarray(c) < 0) or np.any(np.asarray(c) >= n_sat)
                          or not np.issubdtype(np.asarray(c).dtype, np.integer)):
        raise ValueError(f"inject_fault: sat_index must be integers in [0, {n_sat}), got {sat_index!r}")
    t_f = jnp.broadcast_to(_f64(start_s), lead)[..., None]
    on = (t >= t_f).astype(_F)  # (..., N)
    sel = (jnp.arange(n_sat, dtype=jnp.int32) == idx[..., None]).astype(_F)[..., None, :]  # (..., 1, n_sat)
    bias = (on * (_f64(step_m) + _f64(ramp_mps) * (t - t_f)))[..., None] * sel
    if rate_mps is None:
        return rho + bias
    return rho + bias, _f64(rate_mps) + (on * _f64(ramp_mps))[..., None] * sel
