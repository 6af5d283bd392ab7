"""The solver protocol shared by every jaxnav integrator.

Every solver is a small frozen object holding *static* configuration (order,
tolerances, step limits) and three pure methods::

    state = solver.init(fun, t0, y0, args)
    y1, state = solver.step(fun, t0, t1, y0, args, state)
    state = solver.reset(fun, t0, y0, args, state)

* ``fun(t, y, args) -> dy/dt`` is the vector field. ``y`` may be any pytree of
  float64 arrays (a NamedTuple of states, say); ``args`` is any pytree of
  parameters and inputs and is what gradients are usually taken against.
* ``step`` advances the solution from ``t0`` to exactly ``t1``. A fixed-step
  solver takes ``substeps`` equal steps over the interval; an adaptive solver
  takes as many accepted steps as its error control needs and lands exactly on
  ``t1``. This is the shape the hybrid closed loop needs (one call per major
  step ``T`` with zero-order-held inputs in ``args``) and the shape of
  :func:`solve` (one call per requested output time).
* ``reset`` is called when ``fun`` or ``args`` jump at ``t0`` (the closed
  loop's held inputs change at every major step): one-step methods have
  nothing to discard; multistep methods drop their history and restart at low
  order, keeping their step-size estimate.
* The solver state is a NamedTuple of arrays, so it can be carried through
  ``lax.scan``, batched by ``vmap`` and differentiated. Every state carries
  ``nfev`` (function evaluations so far, int64) and ``failed`` (bool: an
  adaptive solver ran out of steps or its step size underflowed).

Solvers work internally on one flat float64 vector (``ravel_pytree``), so the
error norms and multistep histories need no pytree bookkeeping; the public
methods take and return the user's pytree.

Library code never calls ``jit`` inside these methods; callers jit the loop
that uses them.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from jaxnav._concrete import check_increasing

VectorField = Callable[[Any, Any, Any], Any]


class Solver(Protocol):
    """What every integrator in :mod:`jaxnav.math.integrate` provides.

    Attributes:
        order: the nominal order of accuracy (global error ~ h**order). For a
            variable-order method, its maximum order.
    """

    order: int

    def init(self, fun: VectorField, t0, y0, args) -> Any: ...

    def step(self, fun: VectorField, t0, t1, y0, args, state) -> tuple[Any, Any]: ...

    def reset(self, fun: VectorField, t0, y0, args, state) -> Any: ...


def flatten_field(fun: VectorField, y0):
    """Return ``(y0_flat, unravel, flat_fun)`` for a pytree-valued field.

    ``flat_fun(t, y_flat, args)`` evaluates ``fun`` on ``unravel(y_flat)`` and
    ravels the result, so a solver can work on one float64 vector.
    """
    y0_flat, unravel = ravel_pytree(y0)

    def flat_fun(t, y_flat, args):
        dy = fun(t, unravel(y_flat), args)
        dy_flat, _ = ravel_pytree(dy)
        return dy_flat

    return y0_flat, unravel, flat_fun


def as_time(t) -> jax.Array:
    """A time value as a float64 scalar array."""
    return jnp.asarray(t, dtype=jnp.float64)


class Solution(NamedTuple):
    """Output of :func:`solve`.

    Attributes:
        ts: (N,) float64, the requested output times [s or the problem's unit].
        ys: pytree like ``y0`` with a leading axis of length N: ``ys[k]`` is
            the solution at ``ts[k]`` (``ys[0] == y0``).
        state: the solver state after the last interval (holds ``nfev`` and
            ``failed``, and for adaptive solvers the accepted/rejected counts).
    """

    ts: jax.Array
    ys: Any
    state: Any


def solve(solver: Solver, fun: VectorField, ts, y0, args=None) -> Solution:
    """Integrate ``dy/dt = fun(t, y, args)`` and return the solution at ``ts``.

    ``ts`` is a 1-D increasing array of output times with ``ts[0]`` the initial
    time. The loop over output intervals is a ``lax.scan`` of
    ``solver.step``, so this function is jit-, vmap- and grad-compatible
    (reverse mode needs an adaptive solver's bounded ``scan`` form).

    The arguments are checked before anything is integrated: ``solver`` must
    have ``init`` and ``step``, ``fun`` must be callable, every leaf of ``y0``
    a floating-point array, and ``fun(ts[0], y0, args)`` must return a pytree
    of the structure, shapes and dtypes of ``y0`` (found with
    :func:`jax.eval_shape`: abstract, nothing is computed; under ``jit`` it
    happens once, when tracing). Concrete ``ts`` must be finite and strictly
    increasing; traced ``ts`` cannot be inspected and are not checked.

    Args:
        solver: an integrator (:class:`Solver`), e.g. ``RK4()``.
        fun: the vector field ``fun(t, y, args) -> dy/dt``.
        ts: (N,) output times, N ≥ 2, strictly increasing.
        y0: initial state at ``ts[0]``, a pytree of float arrays.
        args: parameters passed to ``fun`` (any pytree).

    Returns:
        :class:`Solution`.

    Raises:
        ValueError: for any of the problems above, naming the argument (and
            for ``y0``, the leaf and its shapes).

    Example:
        >>> import jax.numpy as jnp
        >>> from jaxnav.math.integrate import RK4, solve
        >>> sol = solve(RK4(), lambda t, y, a: -y, jnp.linspace(0.0, 1.0, 101), jnp.array(1.0))
        >>> bool(abs(sol.ys[-1] - jnp.exp(-1.0)) < 1e-9)
        True
    """
    ts = jnp.asarray(ts, dtype=jnp.float64)
    if ts.ndim != 1 or ts.shape[0] < 2:
        raise ValueError(f"solve: ts must be a 1-D array of at least 2 times, got shape {ts.shape}")
    _check_problem(solver, fun, ts, y0, args)
    state0 = solver.init(fun, ts[0], y0, args)

    def body(carry, t_pair):
        y, state = carry
        t0, t1 = t_pair
        y1, state = solver.step(fun, t0, t1, y, args, state)
        return (y1, state), y1

    (_, state), ys_rest = jax.lax.scan(body, (y0, state0), (ts[:-1], ts[1:]))
    ys = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b], axis=0), y0, ys_rest)
    return Solution(ts=ts, ys=ys, state=state)


def _check_problem(solver, fun, ts, y0, args) -> None:
    """The argument checks of :func:`solve` (its docstring); raises ``ValueError``."""
    if not (callable(getattr(solver, "init", None)) and callable(getattr(solver, "step", None))):
        raise ValueError(f"solve: solver must be a jaxnav.math.integrate solver (RK4(), RK45(), ...); got {solver!r}")
    if not callable(fun):
        raise ValueError(f"solve: fun must be callable as fun(t, y, args); got {type(fun).__name__}")
    check_increasing("solve", "ts", ts)
    y_leaves, y_tree = jax.tree_util.tree_flatten_with_path(y0)
    if not y_leaves:
        raise ValueError("solve: y0 must hold at least one array; got an empty pytree")
    y_specs = []
    for path, leaf in y_leaves:
        dtype = jnp.result_type(leaf)
        if not jnp.issubdtype(dtype, jnp.floating):
            raise ValueError(
                f"solve: y0{jax.tree_util.keystr(path)} must be a floating-point array; got dtype {dtype}"
            )
        y_specs.append((jax.tree_util.keystr(path), tuple(np.shape(leaf)), dtype))
    out = jax.eval_shape(fun, ts[0], y0, args)
    out_leaves, out_tree = jax.tree_util.tree_flatten(out)
    if out_tree != y_tree:
        raise ValueError(
            f"solve: fun(ts[0], y0, args) must return a pytree of the structure of y0; y0 is {y_tree}, "
            f"fun returned {out_tree}"
        )
    for (where, shape, dtype), o in zip(y_specs, out_leaves):
        if tuple(o.shape) != shape:
            raise ValueError(
                f"solve: fun(ts[0], y0, args){where} has shape {tuple(o.shape)} but y0{where} has shape {shape}; "
                "the vector field must return dy/dt of the shape of y"
            )
        if o.dtype != dtype:
            raise ValueError(
                f"solve: fun(ts[0], y0, args){where} has dtype {o.dtype} but y0{where} has dtype {dtype}"
            )
