"""Classic initial-value problems for checking and benchmarking the integrators.

Each problem is an :class:`OdeProblem` with a JAX vector field
``fun(t, y, args)`` and, where one exists, an exact solution evaluated
independently of any integrator (NumPy / SciPy special functions):

* :func:`linear_decay` — y' = −p·y, y(t) = y0·exp(−p t); the parameter ``p``
  is in ``args`` so gradients d y(t1) / d p = −t1·y(t1) can be checked.
* :func:`harmonic_oscillator` — x'' = −ω² x as a first-order system.
* :func:`euler_rigid_body` — Euler's equations of a free rigid body in the
  normalised form of Hairer, Nørsett & Wanner, *Solving ODEs I*, §II.10
  (also MATLAB's ``rigidode``): y1' = y2 y3, y2' = −y1 y3, y3' = −0.51 y1 y2,
  y(0) = (0, 1, 1); exact solution y = (sn, cn, dn)(t | m = 0.51).
* :func:`arenstorf_orbit` — the restricted three-body Arenstorf orbit
  (Hairer, Nørsett & Wanner, §II.0, eq. (0.1)); periodic with period
  T = 17.0652165601579625588917206249, so y(T) = y(0) exactly.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp
import numpy as np


class OdeProblem(NamedTuple):
    """A test problem.

    Attributes:
        name: short identifier.
        fun: vector field ``fun(t, y, args) -> dy/dt`` (JAX).
        t0, t1: integration interval.
        y0: (n,) float64 initial state.
        args: parameters passed to ``fun``.
        exact: ``exact(t) -> (n,) numpy array`` or None when no closed form.
    """

    name: str
    fun: Callable[[Any, Any, Any], Any]
    t0: float
    t1: float
    y0: jnp.ndarray
    args: Any
    exact: Callable[[float], np.ndarray] | None


def linear_decay(p: float = 0.7, t1: float = 2.0) -> OdeProblem:
    """y' = −p y, y(0) = (1, 2); exact y(t) = y0 exp(−p t)."""
    y0 = np.array([1.0, 2.0])

    def fun(t, y, args):
        return -args * y

    return OdeProblem("linear_decay", fun, 0.0, t1, jnp.asarray(y0), jnp.asarray(p),
                      lambda t: y0 * np.exp(-p * t))


def harmonic_oscillator(omega: float = 2.0, t1: float = 10.0) -> OdeProblem:
    """x'' = −ω² x, (x, v)(0) = (1, 0); exact (cos ωt, −ω sin ωt)."""

    def fun(t, y, args):
        return jnp.stack([y[1], -(args**2) * y[0]])

    return OdeProblem("harmonic_oscillator", fun, 0.0, t1, jnp.array([1.0, 0.0]),
                      jnp.asarray(omega),
                      lambda t: np.array([np.cos(omega * t), -omega * np.sin(omega * t)]))


def euler_rigid_body(t1: float = 12.0) -> OdeProblem:
    """Euler's free rigid body (HNW §II.10); exact (sn, cn, dn)(t | 0.51)."""
    m = 0.51

    def fun(t, y, args):
        return jnp.stack([y[1] * y[2], -y[0] * y[2], -args * y[0] * y[1]])

    def exact(t):
        from scipy.special import ellipj

        sn, cn, dn, _ = ellipj(t, m)
        return np.array([sn, cn, dn])

    return OdeProblem("euler_rigid_body", fun, 0.0, t1, jnp.array([0.0, 1.0, 1.0]),
                      jnp.asarray(m), exact)


ARENSTORF_PERIOD = 17.0652165601579625588917206249
ARENSTORF_Y0 = np.array([0.994, 0.0, 0.0, -2.00158510637908252240537862224])


def arenstorf_orbit(periods: float = 1.0) -> OdeProblem:
    """Arenstorf orbit (HNW §II.0, (0.1)), μ = 0.012277471, state (x, y, x', y').

    Exact solution known at whole periods only: y(k T) = y(0).
    """
    mu = 0.012277471

    def fun(t, y, args):
        mu_ = args
        mup = 1.0 - mu_
        x, yy, vx, vy = y[0], y[1], y[2], y[3]
        d1 = ((x + mu_) ** 2 + yy**2) ** 1.5
        d2 = ((x - mup) ** 2 + yy**2) ** 1.5
        ax = x + 2.0 * vy - mup * (x + mu_) / d1 - mu_ * (x - mup) / d2
        ay = yy - 2.0 * vx - mup * yy / d1 - mu_ * yy / d2
        return jnp.stack([vx, vy, ax, ay])

    t1 = periods * ARENSTORF_PERIOD

    def exact(t):
        k = t / ARENSTORF_PERIOD
        if abs(k - round(k)) > 1e-12:
            raise ValueError(f"arenstorf_orbit: exact solution only at whole periods, t={t}")
        return ARENSTORF_Y0.copy()

    return OdeProblem("arenstorf_orbit", fun, 0.0, t1, jnp.asarray(ARENSTORF_Y0),
                      jnp.asarray(mu), exact)
