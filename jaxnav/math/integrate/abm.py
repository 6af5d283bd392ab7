r"""Adams–Bashforth–Moulton predictor–corrector integrators.

Two solvers behind the protocol of :mod:`jaxnav.math.integrate._base`:

* :class:`ABM4` — fixed step, order 4, PECE.
* :class:`ABMVar` — variable step *and* variable order PECE in the spirit of
  MATLAB's ``ode113`` (Shampine & Gordon, *Computer Solution of Ordinary
  Differential Equations*, 1975; Shampine & Reichelt, "The MATLAB ODE
  Suite", SIAM J. Sci. Comput. 18, 1997), orders 1 to 12 (13 with local
  extrapolation, as ``ode113``). This is the thesis' suggested
  solver (thesis §3.6, eq. (3.11)), used there with a relative tolerance of
  5e-3 and an absolute tolerance of 2e-6: ``ABMVar(rtol=5e-3, atol=2e-6)``.

Adams methods integrate an interpolation polynomial of past derivatives
``f_j = f(t_j, y_j)`` (Hairer, Nørsett & Wanner, *Solving ODEs I*, §III.1;
Butcher, *Numerical Methods for Ordinary Differential Equations*, ch. 4):

    y_{n+1} = y_n + ∫_{t_n}^{t_{n+1}} P(t) dt.

PECE means: **P**redict with the explicit Adams–Bashforth formula (P
interpolates f_n, …, f_{n-k+1}), **E**valuate f at the prediction, **C**orrect
with the implicit Adams–Moulton formula (P also interpolates that new
derivative), **E**valuate f at the corrected value; the last derivative is the
one kept in the history. Two evaluations of ``fun`` per step, whatever the
order.

ABM4 (fixed step h)
-------------------
Predictor AB4 and corrector AM4 (the 3-step Adams–Moulton method, order 4),
HNW §III.1 (explicit and implicit Adams methods)::

    p       = y_n + h/24 (55 f_n − 59 f_{n−1} + 37 f_{n−2} − 9 f_{n−3})
    y_{n+1} = y_n + h/24 (9 f(t_{n+1}, p) + 19 f_n − 5 f_{n−1} + f_{n−2})
    f_{n+1} = f(t_{n+1}, y_{n+1})

The history (f_n, …, f_{n−3}) needs three steps after a start; those are
classic RK4 steps (HNW §II.1) that reuse the stored f_n as their first stage
(4 evaluations each, counting the one that enters the history).

ABMVar (variable step, variable order)
--------------------------------------
Variable-coefficient Adams formulas in Newton divided-difference form, the
form of Shampine & Gordon and of Krogh. With the current step
h = t_{n+1} − t_n, let s = (t − t_n)/h and a_j = (t_n − t_{n−j})/h ≥ 0, so
the past nodes sit at s = −a_j (a_0 = 0) and the new node at s = 1. With the
scaled divided differences D_i = h^i f[t_n, …, t_{n−i}] (computed afresh each
step from the stored times and derivatives, so any step pattern is exact, not
an interpolated constant-step one):

    ω_i(s) = Π_{j<i} (s + a_j),      G_i = ∫_0^1 ω_i(s) ds,
    C_m   = ∫_0^1 (s − 1) ω_{m−1}(s) ds,

    predictor (AB, order k):  p = y_n + h Σ_{i<k} G_i D_i
                              P_k(1) = Σ_{i<k} D_i ω_i(1)   (extrapolated f_{n+1})
    evaluate:                 f_p = f(t_{n+1}, p)
    new differences:          E_m = (f_p − P_m(1)) / ω_m(1)
                              (= h^m f[t_{n+1}, t_n, …, t_{n−m+1}], m = 0 … k+1)
    corrector (AM, order k+1): y_{n+1} = p + h G_k E_k
    evaluate:                 f_{n+1} = f(t_{n+1}, y_{n+1})

The integrals G_i and C_m are of polynomials of degree ≤ 13 and are done by
8-point Gauss–Legendre quadrature (exact to degree 15); for constant steps
G_i = i! γ_i and C_m = m! γ*_m with the classic Adams coefficients γ_i
(1, 1/2, 5/12, 3/8, …) and γ*_m (1, −1/2, −1/12, −1/24, …) of HNW §III.1.

**Error estimator.** The local error of the order-m Adams–Moulton formula
(nodes t_{n+1}, t_n, …, t_{n−m+2}) is its next Newton term,

    le_m = h C_m E_m,

so the controlled estimate at the working order k, le_k = (C_k/G_k)(y_{n+1} −
p), is the predictor–corrector difference scaled by a ratio of the variable
coefficients (Milne's device). As in ``ode113`` and Shampine–Gordon, the
error is controlled at order k while the corrector returns the order-k+1 value
(local extrapolation); ``state.order`` reports k. The step is accepted when

    ERR_k = max_i |le_k,i| / (atol + rtol · max(|y_n,i|, |y_{n+1},i|)) ≤ 1

(a max norm).

**Order and step selection.** From the same f_p, ERR_{k−1} and (when k+1
past points are stored) ERR_{k+1} cost nothing extra. Each order m proposes
the step ratio r_m = min(0.9 · ERR_m^{−1/(m+1)}, 2). The next order is k−1
if r_{k−1} ≥ r_k and r_k < 2; else k+1 if the step was accepted and
r_{k+1} > 1.1 r_k; else k. The cap at the largest growth factor keeps
decisions away from estimates near round-off (a small step early in a start,
where high-order differences are noise): while the working order already
allows the largest growth, the order does not change. After an accepted step
the step size is multiplied by r ∈ [0.5, 2]; after a rejected step by
r ∈ [0.2, 0.9], and the order can only fall. Orders stay in [``min_order``,
``max_order``] except just after a start, when the history holds fewer than
``min_order`` points and the order rises by one per accepted step.

**Start and restart.** :meth:`ABMVar.init` picks the first step by the
estimator of HNW §II.4 (one trial Euler step). :meth:`ABMVar.reset` drops the
history (order 1) and shrinks the step-size hint to the step whose order-1
error estimate would be 0.25, with y'' estimated from the last two stored
derivatives: a conservative restart that keeps the hint when it is smaller.

**Landing.** Each :meth:`ABMVar.step` call integrates from t0 to exactly t1;
a step that would come within 10 % of t1 is stretched or cut to land on t1
(the rule of MATLAB's solvers); the variable coefficients make the cut step exact. The
step-size hint after a cut landing step is the larger of the hint before the
cut and the new proposal, so short output intervals do not shrink it.

**Gradients.** Step sizes, orders and accept/reject decisions are computed
under ``lax.stop_gradient``: derivatives are those of the discrete solution
for the step pattern actually taken (frozen-step semantics, as in diffrax).
For a solve at tight tolerance they approximate the derivative of the exact
solution to about the tolerance. ``adjoint="while"`` runs a
``lax.while_loop`` (fastest; forward-mode only); ``adjoint="scan"`` runs a
``lax.scan`` over exactly ``max_steps`` attempts with a done mask and a
``jax.checkpoint``-ed body, which reverse mode accepts. Both execute the
same masked body and give identical results.

**Batching.** A ``vmap`` batch takes the same steps and orders as a loop
over its lanes; the values agree to round-off, not bit for bit, because XLA
compiles the batched program's arithmetic differently in the last bit (the
cap on r_m above keeps such round-off out of the order decisions).

**Failure.** ``state.failed`` turns True (and stays True) when a call needs
more than ``max_steps`` attempts, when the step size underflows, or when
t1 < t0 (integration runs forward only). Once failed, later calls return their
input unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav.math.integrate._base import as_time, flatten_field

_EPS = float(np.finfo(np.float64).eps)

# ----------------------------------------------------------------------------
# ABM4
# ----------------------------------------------------------------------------

# Adams–Bashforth 4-step and Adams–Moulton 3-step coefficients (HNW §III.1),
# multiplying (f_n, f_{n−1}, f_{n−2}, f_{n−3}) and
# (f_{n+1}, f_n, f_{n−1}, f_{n−2}); both divided by 24.
_AB4 = (55.0 / 24.0, -59.0 / 24.0, 37.0 / 24.0, -9.0 / 24.0)
_AM4 = (9.0 / 24.0, 19.0 / 24.0, -5.0 / 24.0, 1.0 / 24.0)

# Relative difference of step sizes above which ABM4 restarts its history.
_ABM4_H_RTOL = 1e-8


class ABM4State(NamedTuple):
    """Solver state of :class:`ABM4`.

    Attributes:
        fhist: (4, n) float64, the derivatives f_n, f_{n−1}, f_{n−2}, f_{n−3}
            (flat), newest first; rows at and past ``count`` are unused.
        count: () int64, how many rows of ``fhist`` are valid (1 … 4). PECE
            steps run when it is 4; otherwise RK4 start-up steps.
        h: () float64, the step size the history was built with.
        nfev: () int64, function evaluations so far.
        failed: () bool, always False (a fixed-step method cannot fail).
    """

    fhist: jax.Array
    count: jax.Array
    h: jax.Array
    nfev: jax.Array
    failed: jax.Array


def _rk4_from_k1(f, t, y, args, h, k1):
    """Classic RK4 step (HNW §II.1, Table 1.2) given its first stage k1 = f(t, y)."""
    k2 = f(t + 0.5 * h, y + (0.5 * h) * k1, args)
    k3 = f(t + 0.5 * h, y + (0.5 * h) * k2, args)
    k4 = f(t + h, y + h * k3, args)
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@dataclass(frozen=True)
class ABM4:
    """Fixed-step fourth-order Adams–Bashforth–Moulton PECE.

    AB4 predictor, AM4 (3-step Adams–Moulton, order 4) corrector, one
    evaluation after the correction (HNW §III.1; Butcher ch. 4); the equations
    are in the module docstring. Each :meth:`step` call takes ``substeps``
    equal steps h = (t1 − t0)/substeps. The history assumes equal spacing:
    when a call's h differs from the history's h by more than 1e-8 relative
    (a traced comparison, so it also works inside ``jit``/``scan``), the
    history restarts and the next three steps are RK4 start-up steps. The
    1e-8 allowance ignores the rounding of ``t1 − t0`` on long time grids.
    :meth:`reset` also restarts the history. Start-up steps cost 4
    evaluations of ``fun``, PECE steps 2. The choice between them is a
    ``lax.cond`` (under ``vmap`` both branches run).

    Attributes:
        substeps: static number of steps per :meth:`step` call (>= 1).
    """

    substeps: int = 1
    order: int = 4

    def __post_init__(self):
        if not isinstance(self.substeps, int) or isinstance(self.substeps, bool) or self.substeps < 1:
            raise ValueError(f"ABM4.substeps must be an integer >= 1, got {self.substeps!r}")

    def init(self, fun, t0, y0, args) -> ABM4State:
        """Start the history at (t0 [s], y0): f_0 = fun(t0, y0, args); 1 evaluation."""
        y_flat, _, flat_fun = flatten_field(fun, y0)
        f0 = flat_fun(as_time(t0), y_flat, args)
        fhist = jnp.zeros((4,) + f0.shape, jnp.float64).at[0].set(f0)
        return ABM4State(fhist=fhist, count=jnp.ones((), jnp.int64), h=jnp.zeros((), jnp.float64),
                         nfev=jnp.ones((), jnp.int64), failed=jnp.zeros((), bool))

    def reset(self, fun, t0, y0, args, state: ABM4State) -> ABM4State:
        """Drop the history after a jump of ``fun``/``args``/``y`` at t0 [s]; 1 evaluation.

        The next three steps are RK4 start-up steps.
        """
        y_flat, _, flat_fun = flatten_field(fun, y0)
        f0 = flat_fun(as_time(t0), y_flat, args)
        return state._replace(fhist=jnp.zeros_like(state.fhist).at[0].set(f0),
                              count=jnp.ones((), jnp.int64),
                              nfev=state.nfev + jnp.ones((), jnp.int64))

    def step(self, fun, t0, t1, y0, args, state: ABM4State):
        """Advance y from t0 to t1 [s] in ``substeps`` equal steps; returns (y1, state).

        ``y0`` must be the value the history ends at (the previous call's
        output); call :meth:`reset` when it, ``fun`` or ``args`` jump.
        """
        t0 = as_time(t0)
        t1 = as_time(t1)
        y_flat, unravel, flat_fun = flatten_field(fun, y0)
        h = (t1 - t0) / self.substeps
        h_sg = jax.lax.stop_gradient(h)
        same_h = jnp.abs(h_sg - state.h) <= _ABM4_H_RTOL * jnp.abs(h_sg)
        count = jnp.where(same_h, state.count, jnp.minimum(state.count, 1))

        def pece(y, fh, t):
            p = y + h * (_AB4[0] * fh[0] + _AB4[1] * fh[1] + _AB4[2] * fh[2] + _AB4[3] * fh[3])
            fp = flat_fun(t + h, p, args)
            y1 = y + h * (_AM4[0] * fp + _AM4[1] * fh[0] + _AM4[2] * fh[1] + _AM4[3] * fh[2])
            return y1, flat_fun(t + h, y1, args), jnp.asarray(2, jnp.int64)

        def startup(y, fh, t):
            y1 = _rk4_from_k1(flat_fun, t, y, args, h, fh[0])
            return y1, flat_fun(t + h, y1, args), jnp.asarray(4, jnp.int64)

        def body(i, carry):
            y, fh, cnt, nfev = carry
            t = t0 + i.astype(jnp.float64) * h
            y1, f1, nf = jax.lax.cond(cnt >= 4, pece, startup, y, fh, t)
            fh = jnp.concatenate([f1[None], fh[:-1]], axis=0)
            return y1, fh, jnp.minimum(cnt + 1, 4), nfev + nf

        carry = (y_flat, state.fhist, count, state.nfev)
        if self.substeps == 1:
            carry = body(jnp.zeros((), jnp.int64), carry)
        else:
            carry = jax.lax.fori_loop(0, self.substeps, body, carry)
        y_flat, fhist, count, nfev = carry
        return unravel(y_flat), state._replace(fhist=fhist, count=count, h=h_sg, nfev=nfev)


# ----------------------------------------------------------------------------
# ABMVar
# ----------------------------------------------------------------------------

# Gauss–Legendre nodes and weights on [0, 1]; 8 points integrate polynomials of
# degree <= 15 exactly (the Adams integrals here have degree <= 13).
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_GL_S = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W

_SAFETY = 0.9
_GROW_MAX = 2.0
_SHRINK_MIN_ACCEPT = 0.5
_SHRINK_MIN_REJECT = 0.2
_SHRINK_MAX_REJECT = 0.9
_RAISE_BIAS = 1.1
_LAND_STRETCH = 1.1
_ADJOINTS = ("while", "scan")
_MAX_ORDER_LIMIT = 12


class ABMVarState(NamedTuple):
    """Solver state of :class:`ABMVar` (K = ``max_order``, n = state size).

    Attributes:
        t_hist: (K+1,) float64, times t_n, t_{n−1}, … of the stored
            derivatives, newest first; entries at and past ``nhist`` unused.
        f_hist: (K+1, n) float64, derivatives f(t_j, y_j) (flat), newest first.
        nhist: () int64, number of valid history entries (1 … K+1).
        order: () int64, the working order k (1 … K) for the next step.
        h: () float64, step-size hint for the next step [time unit].
        nfev: () int64, function evaluations so far.
        naccept: () int64, accepted steps so far.
        nreject: () int64, rejected steps so far.
        failed: () bool, True once a call ran out of ``max_steps``, the step
            size underflowed or t1 < t0 (sticky).
        max_order_used: () int64, the highest order of any accepted step.
    """

    t_hist: jax.Array
    f_hist: jax.Array
    nhist: jax.Array
    order: jax.Array
    h: jax.Array
    nfev: jax.Array
    naccept: jax.Array
    nreject: jax.Array
    failed: jax.Array
    max_order_used: jax.Array


class _Carry(NamedTuple):
    t: jax.Array
    y: jax.Array
    state: ABMVarState
    done: jax.Array


def _divided_difference_matrix(sig):
    """Matrix M with (M @ f)_i = f[sig_0, ..., sig_i] for distinct nodes ``sig`` (m,).

    Newton's recursion f[x_j..x_{j+i}] = (f[x_j..x_{j+i-1}] − f[x_{j+1}..x_{j+i}])
    / (x_j − x_{j+i}) applied to the rows of the identity; row j of the carry
    holds the coefficients of f[x_j .. x_{j+i}] (rows past m − i wrap around
    and are never used, but stay finite because all nodes are distinct).
    """
    m = sig.shape[0]

    def level(carry, _):
        rows, far = carry
        far = jnp.roll(far, -1)
        rows = (rows - jnp.roll(rows, -1, axis=0)) / (sig - far)[:, None]
        return (rows, far), rows[0]

    eye = jnp.eye(m, dtype=jnp.float64)
    _, rest = jax.lax.scan(level, (eye, sig), None, length=m - 1)
    return jnp.concatenate([eye[:1], rest], axis=0)


def _adams_tables(sig):
    """Variable-coefficient Adams tables for scaled past nodes ``sig`` (K+1,).

    ``sig[j] = (t_{n-j} − t_n)/h`` (so ``sig[0] = 0``, strictly decreasing),
    a_j = −sig[j]. Returns

    * ``M`` (K+1, K+1): scaled divided differences, D = M @ f_hist;
    * ``omega1`` (K+2,): ω_i(1) = Π_{j<i} (1 + a_j);
    * ``G`` (K+2,): G_i = ∫_0^1 ω_i(s) ds;
    * ``C`` (K+2,): C_m = ∫_0^1 (s − 1) ω_{m−1}(s) ds (C_0 = 0, unused);

    the integrals by 8-point Gauss–Legendre quadrature (exact: degree ≤ 13).
    """
    a = -sig
    M = _divided_difference_matrix(sig)
    omega1 = jnp.concatenate([jnp.ones((1,), jnp.float64), jnp.cumprod(1.0 + a)])
    s = jnp.asarray(_GL_S)
    wq = jnp.asarray(_GL_W)
    P = jnp.concatenate([jnp.ones((1, s.shape[0]), jnp.float64),
                         jnp.cumprod(s[None, :] + a[:, None], axis=0)], axis=0)  # (K+2, Q)
    G = P @ wq
    C = jnp.concatenate([jnp.zeros((1,), jnp.float64),
                         ((s - 1.0)[None, :] * P[:-1]) @ wq])
    return M, omega1, G, C


def _max_norm(x, w):
    return jnp.max(jnp.abs(x) / w)


@dataclass(frozen=True)
class ABMVar:
    """Variable-step, variable-order Adams–Bashforth–Moulton PECE (``ode113``-like).

    Method, coefficients, error estimator, order/step selection and gradient
    semantics are in the module docstring. The thesis' setting (thesis §3.6)
    is ``ABMVar(rtol=5e-3, atol=2e-6)``. The closed loop calls :meth:`reset`
    at every major step, because its zero-order-held inputs jump there.

    Attributes:
        rtol: relative tolerance, in [100·eps, 1).
        atol: absolute tolerance (same unit as y), >= 0, applied to every
            component (with atol = 0 no component may pass through zero).
        max_order: highest working order k, 1 … 12 (the corrector then has
            order k+1, up to 13 as in ``ode113``).
        min_order: lowest working order, 1 … max_order; ``min_order ==
            max_order`` fixes the order once the start-up is over.
        max_steps: attempts (accepted + rejected steps) allowed per
            :meth:`step` call, >= 1; in ``adjoint="scan"`` every call runs
            exactly this many (masked) iterations.
        adjoint: ``"while"`` (``lax.while_loop``, forward-mode
            differentiable) or ``"scan"`` (bounded, checkpointed
            ``lax.scan``, reverse-mode differentiable).
    """

    rtol: float = 1e-3
    atol: float = 1e-6
    max_order: int = 12
    min_order: int = 1
    max_steps: int = 1024
    adjoint: str = "while"

    def __post_init__(self):
        def is_int(v):
            return isinstance(v, (int, np.integer)) and not isinstance(v, bool)

        if not isinstance(self.rtol, (int, float)) or not (100.0 * _EPS <= self.rtol < 1.0):
            raise ValueError(f"ABMVar.rtol must be a float in [{100.0 * _EPS:.3g}, 1), got {self.rtol!r}")
        if not isinstance(self.atol, (int, float)) or not (0.0 <= self.atol < np.inf):
            raise ValueError(f"ABMVar.atol must be a finite float >= 0, got {self.atol!r}")
        if not is_int(self.max_order) or not (1 <= self.max_order <= _MAX_ORDER_LIMIT):
            raise ValueError(f"ABMVar.max_order must be an integer in 1..{_MAX_ORDER_LIMIT}, got {self.max_order!r}")
        if not is_int(self.min_order) or not (1 <= self.min_order <= self.max_order):
            raise ValueError(f"ABMVar.min_order must be an integer in 1..max_order={self.max_order}, "
                             f"got {self.min_order!r}")
        if not is_int(self.max_steps) or self.max_steps < 1:
            raise ValueError(f"ABMVar.max_steps must be an integer >= 1, got {self.max_steps!r}")
        if self.adjoint not in _ADJOINTS:
            raise ValueError(f"ABMVar.adjoint must be one of {_ADJOINTS}, got {self.adjoint!r}")

    @property
    def order(self) -> int:
        """Nominal order: the highest working order ``max_order``."""
        return self.max_order

    # -- helpers ------------------------------------------------------------

    def _weights(self, y):
        return self.atol + self.rtol * jnp.abs(y)

    def _fresh_history(self, t0, f0):
        K = self.max_order
        t_hist = jnp.full((K + 1,), t0, jnp.float64)
        f_hist = jnp.zeros((K + 1,) + f0.shape, jnp.float64).at[0].set(f0)
        return t_hist, f_hist

    # -- protocol -------------------------------------------------------------

    def init(self, fun, t0, y0, args) -> ABMVarState:
        """Start at (t0, y0) with order 1; first step by HNW §II.4 (2 evaluations).

        With the weighted max norm ‖·‖ (weights atol + rtol|y0|): d0 = ‖y0‖,
        d1 = ‖f0‖, h0 = 0.01 d0/d1 (1e-6 if either is < 1e-5), one Euler
        step of h0 gives d2 = ‖f(t0+h0, y0+h0 f0) − f0‖/h0, and
        h = min(100 h0, (0.01/max(d1, d2))^{1/2}).
        """
        t0 = as_time(t0)
        y_flat, _, flat_fun = flatten_field(fun, y0)
        f0 = flat_fun(t0, y_flat, args)
        w = jax.lax.stop_gradient(self._weights(y_flat))
        y_sg, f0_sg = jax.lax.stop_gradient(y_flat), jax.lax.stop_gradient(f0)
        d0 = _max_norm(y_sg, w)
        d1 = _max_norm(f0_sg, w)
        small = (d0 < 1e-5) | (d1 < 1e-5)
        h0 = jnp.where(small, 1e-6, 0.01 * d0 / jnp.where(small, 1.0, d1))
        f1 = jax.lax.stop_gradient(flat_fun(t0 + h0, y_sg + h0 * f0_sg, args))
        d2 = _max_norm(f1 - f0_sg, w) / h0
        dmax = jnp.maximum(d1, d2)
        h1 = jnp.where(dmax <= 1e-15, jnp.maximum(1e-6, 1e-3 * h0),
                       jnp.sqrt(0.01 / jnp.where(dmax <= 1e-15, 1.0, dmax)))
        h = jax.lax.stop_gradient(jnp.minimum(100.0 * h0, h1))
        t_hist, f_hist = self._fresh_history(t0, f0)
        zero = jnp.zeros((), jnp.int64)
        one = jnp.ones((), jnp.int64)
        return ABMVarState(t_hist=t_hist, f_hist=f_hist, nhist=one, order=one, h=h,
                           nfev=jnp.asarray(2, jnp.int64), naccept=zero, nreject=zero,
                           failed=jnp.zeros((), bool), max_order_used=zero)

    def reset(self, fun, t0, y0, args, state: ABMVarState) -> ABMVarState:
        """Restart at order 1 after a jump of ``fun``/``args``/``y`` at t0; 1 evaluation.

        The history is replaced by f0 = fun(t0, y0, args). The step-size hint
        h becomes min(h, sqrt(0.5/‖y''‖)) — the step whose order-1 error
        estimate h²‖y''‖/2 is 0.25 — with y'' ≈ (f_n − f_{n−1})/(t_n − t_{n−1})
        from the two newest stored derivatives (kept unchanged when fewer are
        stored).
        """
        t0 = as_time(t0)
        y_flat, _, flat_fun = flatten_field(fun, y0)
        f0 = flat_fun(t0, y_flat, args)
        w = jax.lax.stop_gradient(self._weights(y_flat))
        th = jax.lax.stop_gradient(state.t_hist)
        fh = jax.lax.stop_gradient(state.f_hist)
        have2 = state.nhist >= 2
        dt = jnp.where(have2, th[0] - th[1], 1.0)
        ypp = _max_norm((fh[0] - fh[1]) / dt, w)
        h1 = jnp.sqrt(0.5 / jnp.maximum(ypp, 1e-300))
        h = jnp.where(have2, jnp.minimum(state.h, h1), state.h)
        t_hist, f_hist = self._fresh_history(t0, f0)
        one = jnp.ones((), jnp.int64)
        return state._replace(t_hist=t_hist, f_hist=f_hist, nhist=one, order=one,
                              h=jax.lax.stop_gradient(h), nfev=state.nfev + one)

    def step(self, fun, t0, t1, y0, args, state: ABMVarState):
        """Advance y from t0 to exactly t1 [s] with error control; returns (y1, state).

        ``y0`` must be the value the history ends at (the previous call's
        output, at ``state.t_hist[0] == t0``); call :meth:`reset` when it,
        ``fun`` or ``args`` jump.
        """
        t0 = as_time(t0)
        t1 = as_time(t1)
        y_flat, unravel, flat_fun = flatten_field(fun, y0)
        backwards = t1 < t0
        done0 = (t1 - t0 <= 4.0 * _EPS * jnp.abs(t1)) | backwards | state.failed
        carry = _Carry(t=t0, y=y_flat, state=state._replace(failed=state.failed | backwards), done=done0)

        def attempt(c: _Carry) -> _Carry:
            new = self._attempt(flat_fun, t1, args, c)
            return jax.tree_util.tree_map(lambda old, nw: jnp.where(c.done, old, nw), c, new)

        if self.adjoint == "while":
            def cond(ic):
                i, c = ic
                return (~c.done) & (i < self.max_steps)

            def body(ic):
                i, c = ic
                return i + 1, attempt(c)

            _, carry = jax.lax.while_loop(cond, body, (jnp.zeros((), jnp.int64), carry))
        else:
            ckpt = jax.checkpoint(attempt)

            def scan_body(c, _):
                return ckpt(c), None

            carry, _ = jax.lax.scan(scan_body, carry, None, length=self.max_steps)
        st = carry.state._replace(failed=carry.state.failed | ~carry.done)
        return unravel(carry.y), st

    # -- one attempted step ---------------------------------------------------

    def _attempt(self, f, t1, args, c: _Carry) -> _Carry:
        K = self.max_order
        st = c.state
        t, y = c.t, c.y
        k = st.order
        nh = st.nhist
        sg = jax.lax.stop_gradient

        # Step size: the hint, or the remainder when within 10 % of t1.
        h_hint = sg(st.h)
        rem = t1 - t
        last = sg(rem) <= _LAND_STRETCH * h_hint
        h = jnp.where(last, rem, h_hint)
        h = jnp.where(c.done, h_hint, h)  # keeps masked iterations finite
        t_new = jnp.where(last, t1, t + h)

        # Scaled past nodes sigma_j = (t_j - t_n)/h = -a_j; unused entries are
        # continued with unit spacing so every difference quotient is finite.
        idx = jnp.arange(K + 1, dtype=jnp.int64)
        sig = (st.t_hist - t) / h
        sig_last = sig[nh - 1]
        sig = jnp.where(idx < nh, sig, sig_last - (idx - (nh - 1)).astype(jnp.float64))

        # Scaled divided differences D_i = h^i f[t_n, ..., t_{n-i}], i = 0..K,
        # and the Newton-basis values and integrals, i = 0..K+1.
        M, omega1, G, C = _adams_tables(sig)
        D = M @ st.f_hist  # (K+1, n)

        # Predict (AB order k), evaluate.
        mask_k = (jnp.arange(K + 1, dtype=jnp.int64) < k).astype(jnp.float64)
        yp = y + h * ((mask_k * G[:-1]) @ D)
        S = jnp.concatenate([jnp.zeros((1,) + y.shape, jnp.float64),
                             jnp.cumsum(D * omega1[:-1, None], axis=0)], axis=0)  # (K+2, n): P_m(1)
        # A masked (already finished) iteration evaluates at the current point,
        # so nothing non-finite enters even the discarded branch.
        t_eval = jnp.where(c.done, t, t_new)
        fp = f(t_eval, jnp.where(c.done, y, yp), args)

        # New differences, correct (AM order k+1), evaluate.
        E = (fp[None, :] - S) / omega1[:, None]  # (K+2, n)
        yc = yp + (h * G[k]) * E[k]
        fc = f(t_eval, jnp.where(c.done, y, yc), args)

        # Error estimates at orders k-1, k, k+1 (decisions only: no gradient).
        w = sg(self.atol + self.rtol * jnp.maximum(jnp.abs(y), jnp.abs(yc)))
        err = sg(jnp.max(jnp.abs(h * C[:, None] * E) / w[None, :], axis=1))  # (K+2,)
        err = jnp.where(jnp.isfinite(err), err, jnp.inf)
        km1 = jnp.maximum(k - 1, 1)
        kp1 = jnp.minimum(k + 1, K + 1)
        err_k = err[k]
        accept = err_k <= 1.0

        def ratio(e, m):
            # Capped at the largest growth: beyond it (error estimates near
            # round-off, as early in a start) the estimates carry no decision.
            e = jnp.maximum(e, 1e-300)
            return jnp.minimum(_SAFETY * jnp.exp(-jnp.log(e) / (m + 1).astype(jnp.float64)), _GROW_MAX)

        r_k = ratio(err_k, k)
        r_km1 = jnp.where(k - 1 >= self.min_order, ratio(err[km1], km1), 0.0)
        kp1_ok = accept & (k + 1 <= K) & (nh >= k + 1)
        r_kp1 = jnp.where(kp1_ok, ratio(err[kp1], kp1), 0.0)
        k_capped = r_k >= _GROW_MAX
        lower = (r_km1 >= r_k) & ~k_capped
        raise_ = (~lower) & (r_kp1 > _RAISE_BIAS * r_k)
        forced = accept & (k < self.min_order) & (k + 1 <= K)
        k_next = jnp.where(forced, k + 1, jnp.where(lower, k - 1, jnp.where(raise_, k + 1, k)))
        r_next = jnp.where(forced, r_k, jnp.where(lower, r_km1, jnp.where(raise_, r_kp1, r_k)))
        factor = jnp.where(accept, jnp.clip(r_next, _SHRINK_MIN_ACCEPT, _GROW_MAX),
                           jnp.clip(r_next, _SHRINK_MIN_REJECT, _SHRINK_MAX_REJECT))
        h_next = sg(h) * factor
        h_next = jnp.where(accept & last, jnp.maximum(h_next, h_hint), h_next)
        h_next = sg(h_next)
        underflow = h_next <= 4.0 * _EPS * jnp.maximum(jnp.abs(t), jnp.abs(t1))

        one = jnp.ones((), jnp.int64)
        t_hist = jnp.where(accept, jnp.concatenate([t_new[None], st.t_hist[:-1]]), st.t_hist)
        f_hist = jnp.where(accept, jnp.concatenate([fc[None], st.f_hist[:-1]], axis=0), st.f_hist)
        new_state = ABMVarState(
            t_hist=t_hist,
            f_hist=f_hist,
            nhist=jnp.where(accept, jnp.minimum(nh + 1, K + 1), nh),
            order=k_next,
            h=h_next,
            nfev=st.nfev + 2 * one,
            naccept=st.naccept + accept.astype(jnp.int64),
            nreject=st.nreject + (~accept).astype(jnp.int64),
            failed=st.failed | underflow,
            max_order_used=jnp.where(accept, jnp.maximum(st.max_order_used, k), st.max_order_used),
        )
        t_out = jnp.where(accept, t_new, t)
        y_out = jnp.where(accept, yc, y)
        done = (accept & last) | new_state.failed
        return _Carry(t=t_out, y=y_out, state=new_state, done=done)
