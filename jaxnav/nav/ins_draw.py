"""The random errors of one INS draw: what is drawn, and the perturbed initial state.

:class:`InsDrawSpec` holds the IMU error model (:class:`jaxnav.nav.imu.ImuErrorSpec`)
and the standard deviations of the initial position, velocity and attitude
error; :func:`draw_initial_nav` perturbs a true initial state by one draw of
that initial error (thesis §5.2.3). The draws themselves (a batch of INS runs
along a trajectory) are :mod:`jaxnav.studies.ins_draws`; the key of each
random quantity is named in :mod:`jaxnav.streams` (``docs/architecture.md``,
"Random streams").
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxnav.nav import error_model, imu
from jaxnav.nav.strapdown import NavState, renormalize
from jaxnav._config import f64 as _f64

__all__ = ["InsDrawSpec", "check_ins_draw_spec", "draw_initial_nav"]


class InsDrawSpec(NamedTuple):
    """What is random in one INS error draw.

    Attributes:
        imu: :class:`jaxnav.nav.imu.ImuErrorSpec` of the IMU (thesis §3.5).
        pos_std_ned_m: (3,) std of the initial position error δp (north, east,
            down) [m].
        vel_std_ned_mps: (3,) std of the initial velocity error δv (NED) [m/s].
        att_std_rad: (3,) std of the initial attitude error ψ (NED components,
            Ĉ_bl = (I − [ψ×]) C_bl) [rad].
    """

    imu: imu.ImuErrorSpec
    pos_std_ned_m: jax.Array
    vel_std_ned_mps: jax.Array
    att_std_rad: jax.Array


def check_ins_draw_spec(func: str, spec) -> InsDrawSpec:
    """``spec`` as an :class:`InsDrawSpec` with float64 (3,) stds; ``ValueError`` naming ``func`` otherwise."""
    if not isinstance(spec, InsDrawSpec):
        raise ValueError(f"{func}: spec must be an InsDrawSpec, got {type(spec).__name__}")
    if not isinstance(spec.imu, imu.ImuErrorSpec):
        raise ValueError(f"{func}: spec.imu must be an ImuErrorSpec, got {type(spec.imu).__name__}")
    out = []
    for name in ("pos_std_ned_m", "vel_std_ned_mps", "att_std_rad"):
        x = getattr(spec, name)
        if jnp.shape(x) != (3,):
            raise ValueError(f"{func}: spec.{name} must have shape (3,) (north, east, down), got {jnp.shape(x)}")
        out.append(_f64(x))
    return InsDrawSpec(spec.imu, *out)


def draw_initial_nav(nav_true: NavState, spec: InsDrawSpec, key) -> NavState:
    """The initial INS state of one draw: the truth perturbed by a random initial error.

        δx0 = σ ⊙ z,  z ~ N(0, I₉) from ``key``,  σ = (σ_p, σ_v, σ_ψ)
        l̂ = l + δp_N/(R_N + h),  L̂ = L + δp_E/((R_E + h) cos l),  ĥ = h − δp_D
        v̂ = v + δv,  Ĉ_bl = orth((I − [ψ×]) C_bl)

    (:func:`jaxnav.nav.error_model.perturb_nav`, the inverse of
    :func:`jaxnav.nav.strapdown.nav_errors`; ``orth`` the Gram–Schmidt step of
    thesis §2.1.3, which changes ψ only at second order.)

    Args:
        nav_true: true :class:`~jaxnav.nav.strapdown.NavState` at t = 0.
        spec: :class:`InsDrawSpec` (initial error stds).
        key: PRNG key of the initial error (the draw's ``streams.fan_out(...).initial_nav``).

    Returns:
        the perturbed, orthonormal :class:`~jaxnav.nav.strapdown.NavState`.
    """
    spec = check_ins_draw_spec("draw_initial_nav", spec)
    sigma = jnp.concatenate([spec.pos_std_ned_m, spec.vel_std_ned_mps, spec.att_std_rad])
    z = jax.random.normal(key, (9,), dtype=jnp.float64)
    return renormalize(error_model.perturb_nav(nav_true, sigma * z))
