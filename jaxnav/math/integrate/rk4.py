"""Classic fourth-order Runge–Kutta, fixed step.

Order 4, no error estimate, no dense output. Over an interval [t0, t1] it
takes ``substeps`` equal steps h = (t1 − t0) / substeps:

    k1 = f(t, y)
    k2 = f(t + h/2, y + h k1 / 2)
    k3 = f(t + h/2, y + h k2 / 2)
    k4 = f(t + h, y + h k3)
    y(t + h) = y + h (k1 + 2 k2 + 2 k3 + k4) / 6

(Hairer, Nørsett & Wanner, *Solving ODEs I*, §II.1, Table 1.2.) This is the
closed loop's default solver: with the thesis' 0.01 s zero-order-held inputs
one step per major step is what the thesis' fixed-step runs did.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxnav.math.integrate._base import as_time, flatten_field


class RK4State(NamedTuple):
    """Solver state of :class:`RK4`.

    Attributes:
        nfev: () int64, function evaluations so far.
        failed: () bool, always False (a fixed-step method cannot fail).
    """

    nfev: jax.Array
    failed: jax.Array


def rk4_step(fun, t, y, args, h):
    """One classic RK4 step of size ``h`` on pytree ``y``; returns y(t + h)."""
    y_flat, unravel, flat_fun = flatten_field(fun, y)
    return unravel(_rk4_flat(flat_fun, t, y_flat, args, h))


def _rk4_flat(f, t, y, args, h):
    k1 = f(t, y, args)
    k2 = f(t + 0.5 * h, y + (0.5 * h) * k1, args)
    k3 = f(t + 0.5 * h, y + (0.5 * h) * k2, args)
    k4 = f(t + h, y + h * k3, args)
    return y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@dataclass(frozen=True)
class RK4:
    """Classic RK4 with ``substeps`` equal steps per :meth:`step` interval.

    Attributes:
        substeps: static number of RK4 steps per call of :meth:`step` (>= 1).
    """

    substeps: int = 1
    order: int = 4

    def __post_init__(self):
        if not isinstance(self.substeps, int) or self.substeps < 1:
            raise ValueError(f"RK4.substeps must be an integer >= 1, got {self.substeps!r}")

    def init(self, fun, t0, y0, args) -> RK4State:
        del fun, t0, y0, args
        return RK4State(nfev=jnp.zeros((), jnp.int64), failed=jnp.zeros((), bool))

    def reset(self, fun, t0, y0, args, state: RK4State) -> RK4State:
        del fun, t0, y0, args
        return state

    def step(self, fun, t0, t1, y0, args, state: RK4State):
        t0 = as_time(t0)
        t1 = as_time(t1)
        y_flat, unravel, flat_fun = flatten_field(fun, y0)
        h = (t1 - t0) / self.substeps

        def body(i, y):
            return _rk4_flat(flat_fun, t0 + i.astype(jnp.float64) * h, y, args, h)

        if self.substeps == 1:
            y_flat = _rk4_flat(flat_fun, t0, y_flat, args, h)
        else:
            y_flat = jax.lax.fori_loop(0, self.substeps, body, y_flat)
        nfev = state.nfev + jnp.asarray(4 * self.substeps, jnp.int64)
        return unravel(y_flat), state._replace(nfev=nfev)
