"""Dormand–Prince 5(4): explicit Runge–Kutta with adaptive step size.

Order 5 (the propagated solution, "local extrapolation"), embedded order-4
error estimate, seven stages of which the last is the first of the next step
(FSAL, "first same as last"), so an accepted or rejected step costs six
evaluations of ``fun``. No dense output: instead every :meth:`RK45.step` lands
exactly on its end time (the last step is clipped to ``t1 − t`` and the time
is set to ``t1`` exactly), which is what :func:`~jaxnav.math.integrate.solve` and
the closed loop's fixed major step need.

Method (Dormand & Prince 1980; tableau of Hairer, Nørsett & Wanner, *Solving
ODEs I*, 2nd ed., §II.5, Table 5.2), one step of size h from (t, y):

    k_i = f(t + c_i h, y + h Σ_{j<i} a_ij k_j),       i = 1..7
    y1  = y + h Σ b_i k_i          (order 5; b = a_7j, so k_7 = f(t + h, y1))
    ŷ1  = y + h Σ b̂_i k_i          (order 4, embedded)
    err_i = (y1 − ŷ1)_i = h Σ (b_i − b̂_i) k_i

Error norm (HNW I §II.4, eq. (4.11)), RMS over the n components:

    ‖err‖ = sqrt( (1/n) Σ_i ( err_i / (atol + rtol · max(|y_i|, |y1_i|)) )² )

The step is accepted when ‖err‖ ≤ 1. The next step size comes from a PI
controller (Gustafsson 1991; HNW II §IV.2; Söderlind 2002):

    accepted:  h_new = h · clip(safety · ‖err‖^(−β1) · ‖err_prev‖^(β2),
                                factor_min, factor_max)
    rejected:  h_new = h · clip(safety · ‖err‖^(−1/5), factor_min, 1)

with ``err_prev`` the norm of the last accepted step (floored at 1e-4 as in
HNW's DOPRI5 code; 1 before the first step). The default gains are
Gustafsson's β1 = 0.7/k, β2 = 0.4/k with k = q + 1 = 5 for the order-4
estimate (HNW II §IV.2). The rejected branch is the elementary controller
with the exponent 1/k, and never enlarges the step; an accepted step straight
after a rejection does not enlarge it either (HNW I §II.4). If the proposed
step would end within 1 % of ``t1`` (or beyond it), the step is stretched or
clipped to end at ``t1``. A clipped last step that was easy (factor ≥ 1)
keeps the untried larger proposal and leaves ``err_prev`` as it was, so short
output intervals do not ratchet the step size down.

Initial step size (``dt0=None``): HNW I §II.4, "Starting Step Size", with
the order p = 5, computed in :meth:`RK45.init` (two evaluations of ``fun``).
The suggested step size and ``err_prev`` are carried in the state across
:meth:`RK45.step` calls, so a sequence of consecutive intervals does not
restart the controller. Because ``args`` may change between calls, each
:meth:`RK45.step` evaluates ``f(t0, y0)`` afresh (FSAL is used only inside a
call).

Differentiation ("discretise-then-optimise with frozen step sizes"): every
step-size-control quantity (error norm, step proposal, initial step size) is
wrapped in ``lax.stop_gradient``. The derivative returned by JAX is therefore
the exact derivative of the discrete Runge–Kutta map along the step sequence
the forward run chose, not the derivative of the step choice itself. With
tight tolerances it agrees with the derivative of the true solution to about
the integration tolerance. Two loop forms (static ``adjoint``):

* ``"while"``: ``lax.while_loop`` that stops once ``t1`` is reached. Fast;
  forward-mode (``jax.jvp``, ``jax.jacfwd``) and ``vmap`` work, reverse mode
  does not (JAX cannot transpose a while loop).
* ``"scan"``: ``lax.scan`` over exactly ``max_steps`` iterations; iterations
  after ``t1`` is reached (or after failure) are no-ops (``lax.cond`` on a
  done flag; a select under ``vmap``). The body is wrapped in
  ``jax.checkpoint`` so reverse-mode memory is one carry per iteration.
  ``jax.grad`` works. Cost grows with ``max_steps``, so set it to a small
  bound on the steps one interval needs.

Both forms execute the same step arithmetic and give identical results.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxnav.math.integrate._base import as_time, flatten_field

# Dormand–Prince 5(4) coefficients, Hairer, Nørsett & Wanner, Solving ODEs I,
# §II.5, Table 5.2 (Dormand & Prince 1980).
_C = (0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0)
_A = (
    (),
    (1.0 / 5.0,),
    (3.0 / 40.0, 9.0 / 40.0),
    (44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0),
    (19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0),
    (9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0),
    (35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0),
)
# Order-5 weights (equal to the last row of A: FSAL).
_B = (35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0, 0.0)
# Order-4 embedded weights b̂ (same table).
_B_HAT = (5179.0 / 57600.0, 0.0, 7571.0 / 16695.0, 393.0 / 640.0, -92097.0 / 339200.0,
          187.0 / 2100.0, 1.0 / 40.0)
# Error weights e = b − b̂.
_E = tuple(b - bh for b, bh in zip(_B, _B_HAT))

_ORDER = 5  # order of the propagated solution
_ERR_PREV_FLOOR = 1e-4  # HNW DOPRI5 code: facold = max(err, 1e-4)
_ERR_FLOOR = 1e-10  # keeps err**(-beta1) finite for an exact step
_STRETCH = 1.01  # end the step at t1 if it would end within 1 % of it
_EPS = float(np.finfo(np.float64).eps)


class RK45State(NamedTuple):
    """Solver state of :class:`RK45` (all fields are scalars).

    Attributes:
        t: () float64, the time the last :meth:`RK45.step` reached (equal to
            its ``t1`` unless it failed) [the problem's time unit].
        dt_next: () float64, magnitude of the suggested next step size
            [time unit]; carried from one ``step`` call to the next.
        err_prev: () float64, error norm of the last accepted step, floored at
            1e-4 (the PI controller's memory; 1.0 before any step).
        nfev: () int64, evaluations of ``fun`` so far (``init`` included).
        naccept: () int64, accepted steps so far.
        nreject: () int64, rejected steps so far.
        failed: () bool, True once a ``step`` call ran out of ``max_steps``
            before ``t1`` or its step size fell below ``dt_min`` (sticky).
    """

    t: jax.Array
    dt_next: jax.Array
    err_prev: jax.Array
    nfev: jax.Array
    naccept: jax.Array
    nreject: jax.Array
    failed: jax.Array


class _Carry(NamedTuple):
    """Inner-loop carry of one :meth:`RK45.step` call (flat y)."""

    t: jax.Array  # () float64
    y: jax.Array  # (n,) float64
    k1: jax.Array  # (n,) float64, f(t, y) (FSAL)
    dt: jax.Array  # () float64, trial step magnitude
    err_prev: jax.Array  # () float64
    last_rejected: jax.Array  # () bool
    n_iter: jax.Array  # () int64, attempted steps in this call
    naccept: jax.Array  # () int64, accepted steps in this call
    nreject: jax.Array  # () int64, rejected steps in this call
    done: jax.Array  # () bool, t1 reached
    failed: jax.Array  # () bool, step size underflow


def _dopri5_stages(f, t, y, k1, args, h):
    """One Dormand–Prince step of size ``h`` from (t, y) with k1 = f(t, y).

    Returns ``(y1, err, k7)``: the order-5 solution at t + h, the difference
    y1 − ŷ1 to the embedded order-4 solution, and k7 = f(t + h, y1) (the next
    step's k1). HNW I §II.5, Table 5.2. Flat float64 vectors.
    """
    ks = [k1]
    for i in range(1, 7):
        incr = sum(a * k for a, k in zip(_A[i], ks) if a != 0.0)
        ks.append(f(t + _C[i] * h, y + h * incr, args))
    y1 = y + h * sum(b * k for b, k in zip(_B, ks) if b != 0.0)
    err = h * sum(e * k for e, k in zip(_E, ks) if e != 0.0)
    return y1, err, ks[6]


def _rms_norm(x):
    return jnp.sqrt(jnp.mean(jnp.square(x)))


def _initial_step(f, t0, y0, f0, args, rtol, atol):
    """Starting step size, HNW I §II.4 ("Starting Step Size"), order p = 5.

    d0 = ‖y0‖, d1 = ‖f0‖ (weights atol + rtol |y0|); h0 = 0.01 d0/d1 (1e-6 if
    either is below 1e-5); one Euler step gives f1 = f(t0 + h0, y0 + h0 f0),
    d2 = ‖f1 − f0‖ / h0; h1 = (0.01 / max(d1, d2))^(1/(p+1)) (or
    max(1e-6, 1e-3 h0) if both are below 1e-15); h = min(100 h0, h1).
    """
    scale = atol + rtol * jnp.abs(y0)
    d0 = _rms_norm(y0 / scale)
    d1 = _rms_norm(f0 / scale)
    h0 = jnp.where((d0 < 1e-5) | (d1 < 1e-5), 1e-6, 0.01 * d0 / jnp.maximum(d1, 1e-300))
    f1 = f(t0 + h0, y0 + h0 * f0, args)
    d2 = _rms_norm((f1 - f0) / scale) / h0
    dmax = jnp.maximum(d1, d2)
    h1 = jnp.where(dmax <= 1e-15, jnp.maximum(1e-6, 1e-3 * h0),
                   (0.01 / jnp.maximum(dmax, 1e-300)) ** (1.0 / (_ORDER + 1)))
    h = jnp.minimum(100.0 * h0, h1)
    return jnp.where(jnp.isfinite(h) & (h > 0.0), h, 1e-6)


def _check_positive_float(name, value, *, allow_zero=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value >= 0.0 if allow_zero else value > 0.0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"RK45.{name} must be a finite number {bound}, got {value!r}")


@dataclass(frozen=True)
class RK45:
    """Adaptive Dormand–Prince 5(4) with PI step-size control.

    All attributes are static configuration (a change recompiles).

    Attributes:
        rtol: relative tolerance (> 0, at least 100 machine epsilons).
        atol: absolute tolerance [units of y] (>= 0; 0 needs every component
            to stay non-zero).
        max_steps: most attempted steps (accepted + rejected) per
            :meth:`step` call (integer >= 1). Running out sets ``failed``. In
            the ``"scan"`` form it is also the fixed iteration count.
        safety: safety factor of the step proposal, in (0, 1].
        factor_min, factor_max: bounds of the step-size ratio h_new / h
            (0 < factor_min < 1 < factor_max).
        beta1, beta2: PI controller exponents (beta1 > 0, beta2 >= 0;
            beta2 = 0 is the elementary controller); defaults 0.7/5 and
            0.4/5 (Gustafsson, HNW II §IV.2).
        dt0: initial step size [time unit], or None to choose it from the
            field (HNW I §II.4).
        dt_min: smallest allowed step size [time unit] (>= 0). A step size
            below max(dt_min, 16 eps |t|) sets ``failed``.
        adjoint: ``"while"`` (``lax.while_loop``; forward-mode AD only) or
            ``"scan"`` (bounded ``lax.scan`` with ``jax.checkpoint``;
            reverse-mode AD works).
        order: 5, the order of the propagated solution.

    Example:
        >>> import jax.numpy as jnp
        >>> from jaxnav.math.integrate import solve
        >>> from jaxnav.math.integrate.rk45 import RK45
        >>> sol = solve(RK45(rtol=1e-10, atol=1e-12), lambda t, y, a: -y,
        ...             jnp.array([0.0, 1.0]), jnp.array(1.0))
        >>> bool(abs(sol.ys[-1] - jnp.exp(-1.0)) < 1e-9), bool(sol.state.t == 1.0)
        (True, True)
    """

    rtol: float = 1e-6
    atol: float = 1e-9
    max_steps: int = 4096
    safety: float = 0.9
    factor_min: float = 0.2
    factor_max: float = 10.0
    beta1: float = 0.7 / 5.0
    beta2: float = 0.4 / 5.0
    dt0: float | None = None
    dt_min: float = 0.0
    adjoint: str = "while"
    order: int = _ORDER

    def __post_init__(self):
        _check_positive_float("rtol", self.rtol)
        if self.rtol < 100.0 * _EPS:
            raise ValueError(f"RK45.rtol must be at least 100 machine epsilons "
                             f"({100.0 * _EPS:.3g}) for float64, got {self.rtol!r}")
        _check_positive_float("atol", self.atol, allow_zero=True)
        if not isinstance(self.max_steps, (int, np.integer)) or isinstance(self.max_steps, bool) \
                or self.max_steps < 1:
            raise ValueError(f"RK45.max_steps must be an integer >= 1, got {self.max_steps!r}")
        _check_positive_float("safety", self.safety)
        if self.safety > 1.0:
            raise ValueError(f"RK45.safety must be in (0, 1], got {self.safety!r}")
        _check_positive_float("factor_min", self.factor_min)
        if self.factor_min >= 1.0:
            raise ValueError(f"RK45.factor_min must be in (0, 1), got {self.factor_min!r}")
        _check_positive_float("factor_max", self.factor_max)
        if self.factor_max <= 1.0:
            raise ValueError(f"RK45.factor_max must be > 1, got {self.factor_max!r}")
        _check_positive_float("beta1", self.beta1)
        _check_positive_float("beta2", self.beta2, allow_zero=True)
        if self.dt0 is not None:
            _check_positive_float("dt0", self.dt0)
        _check_positive_float("dt_min", self.dt_min, allow_zero=True)
        if self.adjoint not in ("while", "scan"):
            raise ValueError(f"RK45.adjoint must be 'while' or 'scan', got {self.adjoint!r}")
        if self.order != _ORDER:
            raise ValueError(f"RK45.order is fixed at {_ORDER}, got {self.order!r}")

    # ------------------------------------------------------------------ API

    def init(self, fun, t0, y0, args) -> RK45State:
        """Initial state at (t0, y0): the starting step size and zero counters.

        Args:
            fun: vector field ``fun(t, y, args) -> dy/dt``.
            t0: initial time [time unit].
            y0: initial state, any pytree of float64 arrays.
            args: parameters of ``fun`` at t0.

        With ``dt0=None`` the starting step size is chosen by HNW I §II.4
        (two evaluations of ``fun``, counted in ``nfev``) for forward time;
        its magnitude is used whatever the direction of the later steps.
        """
        t0 = as_time(t0)
        if self.dt0 is None:
            y_flat, _, flat_fun = flatten_field(fun, y0)
            f0 = flat_fun(t0, y_flat, args)
            dt = lax.stop_gradient(
                _initial_step(flat_fun, t0, y_flat, f0, args, self.rtol, self.atol))
            nfev = 2
        else:
            dt = jnp.asarray(self.dt0, jnp.float64)
            nfev = 0
        return RK45State(
            t=t0,
            dt_next=dt,
            err_prev=jnp.ones((), jnp.float64),
            nfev=jnp.asarray(nfev, jnp.int64),
            naccept=jnp.zeros((), jnp.int64),
            nreject=jnp.zeros((), jnp.int64),
            failed=jnp.zeros((), bool),
        )

    def reset(self, fun, t0, y0, args, state: RK45State) -> RK45State:
        """A one-step method keeps nothing that a jump in ``fun``/``args``
        invalidates: the state (step size and controller memory) is kept."""
        del fun, t0, y0, args
        return state

    def step(self, fun, t0, t1, y0, args, state: RK45State):
        """Advance from ``t0`` to exactly ``t1`` with adaptive steps.

        Args:
            fun: vector field ``fun(t, y, args) -> dy/dt``.
            t0, t1: start and end of the interval [time unit]; ``t1 < t0``
                integrates backwards, ``t1 == t0`` returns ``y0``.
            y0: state at t0, any pytree of float64 arrays.
            args: parameters of ``fun``, held over the interval.
            state: the :class:`RK45State` from :meth:`init` or the last call.

        Returns:
            ``(y1, state)``: y at ``state.t`` (which is exactly ``t1`` unless
            this call failed, in which case it is the time reached) and the
            updated state.
        """
        t0 = as_time(t0)
        t1 = as_time(t1)
        y_flat, unravel, f = flatten_field(fun, y0)
        direction = jnp.where(t1 >= t0, 1.0, -1.0)
        rtol, atol, safety = self.rtol, self.atol, self.safety
        fmin, fmax, beta1, beta2 = self.factor_min, self.factor_max, self.beta1, self.beta2
        dt_min = self.dt_min

        def body(c: _Carry) -> _Carry:
            rem = jnp.abs(t1 - c.t)
            last = rem <= _STRETCH * c.dt
            h_abs = jnp.where(last, rem, c.dt)
            h = direction * h_abs
            y1, err_vec, k7 = _dopri5_stages(f, c.t, c.y, c.k1, args, h)

            # Step-size control: frozen (no derivative through it).
            y_sg, y1_sg = lax.stop_gradient(c.y), lax.stop_gradient(y1)
            scale = atol + rtol * jnp.maximum(jnp.abs(y_sg), jnp.abs(y1_sg))
            err = _rms_norm(lax.stop_gradient(err_vec) / scale)
            err = jnp.where(jnp.isfinite(err), err, jnp.inf)
            accept = err <= 1.0
            h_sg = lax.stop_gradient(h_abs)
            dt_sg = lax.stop_gradient(c.dt)

            err_f = jnp.maximum(err, _ERR_FLOOR)
            fac_acc = jnp.clip(safety * err_f ** (-beta1) * c.err_prev ** beta2, fmin, fmax)
            fac_acc = jnp.where(c.last_rejected, jnp.minimum(fac_acc, 1.0), fac_acc)
            dt_acc = h_sg * fac_acc
            # An easy last step clipped to t1 says nothing against the untried
            # larger proposal: keep it, and keep the controller memory.
            keep = last & (h_sg < dt_sg) & (fac_acc >= 1.0)
            dt_acc = jnp.where(keep, jnp.maximum(dt_acc, dt_sg), dt_acc)
            fac_rej = jnp.clip(safety * err_f ** (-1.0 / _ORDER), fmin, 1.0)
            dt_rej = h_sg * fac_rej
            dt_new = jnp.where(accept, dt_acc, dt_rej)

            t_acc = jnp.where(last, t1, c.t + h)
            t_new = jnp.where(accept, t_acc, c.t)
            done = accept & last
            floor = jnp.maximum(dt_min, 16.0 * _EPS * jnp.abs(lax.stop_gradient(t_new)))
            failed = (~done) & (dt_new < floor)
            return _Carry(
                t=t_new,
                y=jnp.where(accept, y1, c.y),
                k1=jnp.where(accept, k7, c.k1),
                dt=lax.stop_gradient(dt_new),
                err_prev=jnp.where(accept & ~keep, jnp.maximum(err, _ERR_PREV_FLOOR), c.err_prev),
                last_rejected=~accept,
                n_iter=c.n_iter + 1,
                naccept=c.naccept + accept.astype(jnp.int64),
                nreject=c.nreject + (~accept).astype(jnp.int64),
                done=done,
                failed=failed,
            )

        zero = jnp.zeros((), jnp.int64)
        carry0 = _Carry(
            t=t0,
            y=y_flat,
            k1=f(t0, y_flat, args),
            dt=lax.stop_gradient(jnp.asarray(state.dt_next, jnp.float64)),
            err_prev=state.err_prev,
            last_rejected=jnp.zeros((), bool),
            n_iter=zero,
            naccept=zero,
            nreject=zero,
            done=t1 == t0,
            failed=jnp.zeros((), bool),
        )
        carry = self._loop(body, carry0)
        failed = carry.failed | ~carry.done
        new_state = RK45State(
            t=carry.t,
            dt_next=carry.dt,
            err_prev=carry.err_prev,
            nfev=state.nfev + 1 + 6 * carry.n_iter,
            naccept=state.naccept + carry.naccept,
            nreject=state.nreject + carry.nreject,
            failed=state.failed | failed,
        )
        return unravel(carry.y), new_state

    # ------------------------------------------------------------ internals

    def _loop(self, body, carry0: _Carry) -> _Carry:
        max_steps = self.max_steps

        def stopped(c):
            return c.done | c.failed

        if self.adjoint == "while":
            return lax.while_loop(lambda c: (~stopped(c)) & (c.n_iter < max_steps), body, carry0)

        body_ckpt = jax.checkpoint(body)

        def scan_body(c, _):
            return lax.cond(stopped(c), lambda c_: c_, body_ckpt, c), None

        carry, _ = lax.scan(scan_body, carry0, None, length=max_steps)
        return carry
