"""Numerical configuration that jaxnav needs from JAX.

jaxnav integrates inertial-navigation errors twice over hours of flight; single
precision loses metres there, so 64-bit floats are switched on when jaxnav is
imported (``jax_enable_x64``). This is a process-wide JAX setting: from then on
``jnp.array(1.0)`` is float64 in the user's own code too. Users who want
float32 elsewhere pass ``dtype=jnp.float32`` explicitly.
"""

from __future__ import annotations

import jax

FLOAT = "float64"


def enable_x64() -> None:
    """Turn on 64-bit floats and integers in JAX (idempotent)."""
    if not jax.config.read("jax_enable_x64"):
        jax.config.update("jax_enable_x64", True)


def f64(x) -> jax.Array:
    """``x`` as a float64 JAX array (``jnp.asarray(x, dtype=float64)``): the one conversion every module uses."""
    import jax.numpy as jnp

    return jnp.asarray(x, dtype=jnp.float64)
