"""U.S. Standard Atmosphere, 1976: temperature, pressure, density, speed of sound.

Source: NOAA / NASA / USAF, *U.S. Standard Atmosphere, 1976*, NOAA-S/T 76-1562,
U.S. Government Printing Office, Washington D.C., October 1976 (below referred
to as "USSA76"). Below 86 km geometric altitude the Standard is a chain of
layers in geopotential altitude ``H`` in each of which the molecular-scale
temperature ``T_M`` is linear in ``H`` (USSA76 §1.2.5, Table 4):

======  ==========  ===============  ==============
layer   H_b (m')    L_b (K/m')       T_b (K)
======  ==========  ===============  ==============
0       0           -0.0065          288.15
1       11 000      0                216.65
2       20 000      +0.0010          216.65
3       32 000      +0.0028          228.65
4       47 000      0                270.65
5       51 000      -0.0028          270.65
6       71 000      -0.0020          214.65
(top)   84 852      (0: extension)   186.946
======  ==========  ===============  ==============

and, with ``g0' M0 / R*`` from the Standard's constants (USSA76 eqs. 23, 33a, 33b):

    T_M(H) = T_b + L_b (H − H_b)
    p(H)   = p_b [T_b / T_M(H)]^(g0 M0 / (R* L_b))          (L_b ≠ 0)
    p(H)   = p_b exp[−g0 M0 (H − H_b) / (R* T_b)]            (L_b = 0)
    ρ      = p M0 / (R* T_M)                                  (USSA76 eq. 42)
    a      = sqrt(γ R* T_M / M0)                              (USSA76 eq. 50)

Geometric altitude ``Z`` (what every jaxnav model calls ``alt_m``) is converted
to geopotential altitude with the Standard's effective earth radius
``r0 = 6 356 766 m`` (USSA76 eq. 19):

    H = r0 Z / (r0 + Z),        Z = r0 H / (r0 − H).

Range and behaviour outside it
------------------------------
* The base pressures ``p_b`` are computed once, at import, by running the
  layer formulas up the chain from ``p0 = 101 325 Pa``; they agree with the
  Standard's Table 4 values to its printed digits and make every quantity
  continuous across layer boundaries.
* Below 0 m the first layer's law is continued, as the Standard's own tables do
  down to −5 km.
* From 86 km geometric (84 852 m') upwards the last temperature, 186.946 K, is
  held constant (an isothermal continuation). The Standard's temperature is
  also constant from 86 to 91 km, but above 86 km it uses a different model
  (diffusive separation, varying molecular weight), so pressure and density
  there are a smooth, finite *extension*, not the Standard. Nothing in
  jaxnav flies there; the extension exists so that no input gives NaN.
* The temperature returned is the molecular-scale temperature ``T_M``. It
  equals the Standard's kinetic temperature below 80 km; between 80 and 86 km
  the two differ by at most 0.042 % (the factor M/M0, 0.9995788 at 86 km). Density
  and speed of sound are exact with ``T_M``, as the Standard defines them.

Implementation
--------------
Branch-free: the layer index is ``searchsorted`` of ``H`` in the base table,
the layer's constants are gathered with it, and both the gradient-layer and
the isothermal formula are evaluated with guarded arguments (the lapse-rate
denominator is replaced by 1 and the unused formula's input by a harmless
value) before ``jnp.where`` selects one, so neither value nor gradient picks up
a NaN/inf from the branch that is not used. All functions are elementwise,
pure, and safe under ``jit``, ``vmap`` and ``grad``. At a layer boundary the
derivative is the upper layer's one-sided derivative.

Example:
    >>> import jax.numpy as jnp
    >>> from jaxnav.math.atmosphere import standard_atmosphere
    >>> atm = standard_atmosphere(jnp.array(11000.0))
    >>> print(f"{float(atm.temperature_K):.3f} K, {float(atm.pressure_Pa):.0f} Pa")
    216.774 K, 22700 Pa
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Atmosphere",
    "G0_MPS2",
    "R_STAR_J_PER_MOL_K",
    "M0_KG_PER_MOL",
    "GAMMA_AIR",
    "T0_K",
    "P0_PA",
    "R0_M",
    "geopotential_altitude_m",
    "geometric_altitude_m",
    "temperature_K",
    "pressure_Pa",
    "density_kgpm3",
    "speed_of_sound_mps",
    "standard_atmosphere",
    "pressure_altitude_m",
]

# --- Constants of USSA76 (NOAA-S/T 76-1562), §1.2 and Table 2 -------------------
#: Standard sea-level acceleration of gravity g0 (m/s²); USSA76 (g0' = 9.80665 m²/(s² m')).
G0_MPS2 = 9.80665
#: Universal gas constant R* (J/(mol K)); USSA76 Table 2: 8.31432e3 N m /(kmol K).
R_STAR_J_PER_MOL_K = 8.31432
#: Sea-level mean molecular weight of air M0 (kg/mol); USSA76 Table 2: 28.9644 kg/kmol.
M0_KG_PER_MOL = 0.0289644
#: Ratio of specific heats of air γ (dimensionless); USSA76 eq. 50.
GAMMA_AIR = 1.4
#: Sea-level temperature T0 (K); USSA76 Table 2.
T0_K = 288.15
#: Sea-level pressure p0 (Pa); USSA76 Table 2.
P0_PA = 101325.0
#: Effective earth radius r0 for geopotential altitude (m); USSA76 eq. 19.
R0_M = 6356766.0

# g0 M0 / R*  (K/m'): the hydrostatic constant of the layer formulas.
_GMR_K_PER_M = G0_MPS2 * M0_KG_PER_MOL / R_STAR_J_PER_MOL_K

# Layer bases in geopotential altitude (m') and lapse rates (K/m'); USSA76 Table 4.
# The last row, at the 86 km (geometric) top of the layered model, starts the
# isothermal continuation described in the module docstring.
_H_BASE_M = (0.0, 11000.0, 20000.0, 32000.0, 47000.0, 51000.0, 71000.0, 84852.0)
_LAPSE_K_PER_M = (-0.0065, 0.0, 0.0010, 0.0028, 0.0, -0.0028, -0.0020, 0.0)


def _layer_bases():
    """Base temperature and pressure of every layer, by the chain from sea level."""
    t_base = [T0_K]
    p_base = [P0_PA]
    for k in range(len(_H_BASE_M) - 1):
        dh = _H_BASE_M[k + 1] - _H_BASE_M[k]
        lapse = _LAPSE_K_PER_M[k]
        t_top = t_base[k] + lapse * dh
        if lapse == 0.0:
            p_top = p_base[k] * math.exp(-_GMR_K_PER_M * dh / t_base[k])
        else:
            p_top = p_base[k] * (t_base[k] / t_top) ** (_GMR_K_PER_M / lapse)
        t_base.append(t_top)
        p_base.append(p_top)
    return tuple(t_base), tuple(p_base)


_T_BASE_K, _P_BASE_PA = _layer_bases()

# numpy copies for gathering (cast to the input's dtype at use).
_H_BASE_NP = np.asarray(_H_BASE_M, dtype=np.float64)
_LAPSE_NP = np.asarray(_LAPSE_K_PER_M, dtype=np.float64)
_T_BASE_NP = np.asarray(_T_BASE_K, dtype=np.float64)
_P_BASE_NP = np.asarray(_P_BASE_PA, dtype=np.float64)
# Base pressures reversed (increasing), to locate a pressure's layer.
_P_BASE_INCREASING_NP = _P_BASE_NP[::-1].copy()


class Atmosphere(NamedTuple):
    """Standard-atmosphere state at one altitude (each field has the input's shape).

    Attributes:
        temperature_K: molecular-scale temperature T_M (K).
        pressure_Pa: static pressure p (Pa).
        density_kgpm3: air density ρ (kg/m³).
        speed_of_sound_mps: speed of sound a (m/s).
    """

    temperature_K: jax.Array
    pressure_Pa: jax.Array
    density_kgpm3: jax.Array
    speed_of_sound_mps: jax.Array


def _as_float(value) -> jax.Array:
    """``value`` as a JAX array of a floating dtype (integers become float64)."""
    arr = jnp.asarray(value)
    if not jnp.issubdtype(arr.dtype, jnp.floating):
        arr = arr.astype(jnp.float64)
    return arr


def geopotential_altitude_m(alt_m) -> jax.Array:
    """Geopotential altitude H from geometric altitude Z: H = r0 Z / (r0 + Z).

    USSA76 eq. 19, with the Standard's effective earth radius r0 = 6 356 766 m.

    Args:
        alt_m: geometric altitude Z above mean sea level (m), any shape.

    Returns:
        Geopotential altitude H (geopotential metres, m'), same shape.
    """
    z = _as_float(alt_m)
    return R0_M * z / (R0_M + z)


def geometric_altitude_m(geopotential_alt_m) -> jax.Array:
    """Geometric altitude Z from geopotential altitude H: Z = r0 H / (r0 − H).

    Inverse of :func:`geopotential_altitude_m` (USSA76 eq. 19).

    Args:
        geopotential_alt_m: geopotential altitude H (m'), any shape.

    Returns:
        Geometric altitude Z above mean sea level (m), same shape.
    """
    h = _as_float(geopotential_alt_m)
    return R0_M * h / (R0_M - h)


def _layer_constants(index, dtype):
    """Gather (H_b, L_b, T_b, p_b) of the layers at ``index`` (int array)."""
    return tuple(
        jnp.asarray(table, dtype=dtype)[index]
        for table in (_H_BASE_NP, _LAPSE_NP, _T_BASE_NP, _P_BASE_NP)
    )


def _temperature_pressure(alt_m):
    """Molecular-scale temperature (K) and pressure (Pa) at geometric altitude (m)."""
    h = geopotential_altitude_m(alt_m)
    dtype = h.dtype
    n_layers = _H_BASE_NP.shape[0]
    # Layer k holds H_b[k] <= H < H_b[k+1]; below 0 m' layer 0, above the top the last.
    index = jnp.clip(
        jnp.searchsorted(jnp.asarray(_H_BASE_NP, dtype=dtype), h, side="right") - 1,
        0,
        n_layers - 1,
    )
    h_b, lapse, t_b, p_b = _layer_constants(index, dtype)
    isothermal = lapse == 0.0
    dh = h - h_b
    temperature = t_b + lapse * dh
    # Gradient layer: p_b (T_b / T)^(g0 M0 / (R* L)), with L guarded where L = 0
    # (then T = T_b and the ratio is exactly 1, so value and gradient stay finite).
    lapse_safe = jnp.where(isothermal, 1.0, lapse)
    p_gradient = p_b * jnp.power(t_b / temperature, _GMR_K_PER_M / lapse_safe)
    # Isothermal layer: p_b exp(−g0 M0 ΔH / (R* T_b)), with ΔH zeroed where unused
    # (so a far-away gradient-layer input cannot overflow the unused exponential).
    dh_iso = jnp.where(isothermal, dh, 0.0)
    p_isothermal = p_b * jnp.exp(-_GMR_K_PER_M * dh_iso / t_b)
    pressure = jnp.where(isothermal, p_isothermal, p_gradient)
    return temperature, pressure


def temperature_K(alt_m) -> jax.Array:
    """Standard temperature T_M(Z) = T_b + L_b (H − H_b), H = r0 Z / (r0 + Z).

    USSA76 eq. 23 with Table 4 (layer bases and lapse rates); molecular-scale
    temperature, equal to the kinetic temperature below 80 km (module notes).

    Args:
        alt_m: geometric altitude above mean sea level (m), any shape.

    Returns:
        Temperature (K), same shape.
    """
    return _temperature_pressure(alt_m)[0]


def pressure_Pa(alt_m) -> jax.Array:
    """Standard static pressure p(Z).

    USSA76 eqs. 33a (L_b ≠ 0: p = p_b [T_b / T_M]^(g0 M0/(R* L_b))) and 33b
    (L_b = 0: p = p_b exp[−g0 M0 (H − H_b)/(R* T_b)]), H = r0 Z / (r0 + Z).

    Args:
        alt_m: geometric altitude above mean sea level (m), any shape.

    Returns:
        Pressure (Pa), same shape.
    """
    return _temperature_pressure(alt_m)[1]


def density_kgpm3(alt_m) -> jax.Array:
    """Standard air density ρ(Z) = p M0 / (R* T_M).

    USSA76 eq. 42 (ideal gas law with molecular-scale temperature).

    Args:
        alt_m: geometric altitude above mean sea level (m), any shape.

    Returns:
        Density (kg/m³), same shape.
    """
    temperature, pressure = _temperature_pressure(alt_m)
    return pressure * M0_KG_PER_MOL / (R_STAR_J_PER_MOL_K * temperature)


def speed_of_sound_mps(alt_m) -> jax.Array:
    """Standard speed of sound a(Z) = sqrt(γ R* T_M / M0), γ = 1.4.

    USSA76 eq. 50.

    Args:
        alt_m: geometric altitude above mean sea level (m), any shape.

    Returns:
        Speed of sound (m/s), same shape.
    """
    return jnp.sqrt(GAMMA_AIR * R_STAR_J_PER_MOL_K / M0_KG_PER_MOL * temperature_K(alt_m))


def standard_atmosphere(alt_m) -> Atmosphere:
    """All standard-atmosphere quantities at geometric altitude ``alt_m``, at once.

    Same equations as :func:`temperature_K`, :func:`pressure_Pa`,
    :func:`density_kgpm3` and :func:`speed_of_sound_mps` (USSA76 eqs. 23, 33a,
    33b, 42, 50), sharing one layer lookup.

    Args:
        alt_m: geometric altitude above mean sea level (m), any shape.

    Returns:
        :class:`Atmosphere` whose fields have the shape of ``alt_m``.
    """
    temperature, pressure = _temperature_pressure(alt_m)
    density = pressure * M0_KG_PER_MOL / (R_STAR_J_PER_MOL_K * temperature)
    sound = jnp.sqrt(GAMMA_AIR * R_STAR_J_PER_MOL_K / M0_KG_PER_MOL * temperature)
    return Atmosphere(
        temperature_K=temperature,
        pressure_Pa=pressure,
        density_kgpm3=density,
        speed_of_sound_mps=sound,
    )


def pressure_altitude_m(pressure_Pa) -> jax.Array:  # noqa: N803 (unit in the name)
    """Geometric altitude at which the standard atmosphere has pressure ``pressure_Pa``.

    The exact inverse of :func:`pressure_Pa`: the layer is found from the base
    pressures, then USSA76 eqs. 33a/33b are solved for H,

        H = H_b + (T_b / L_b) [(p / p_b)^(−R* L_b / (g0 M0)) − 1]     (L_b ≠ 0)
        H = H_b − (R* T_b / (g0 M0)) ln(p / p_b)                     (L_b = 0)

    and converted to geometric altitude, Z = r0 H / (r0 − H) (USSA76 eq. 19).

    Note: aviation "pressure altitude" (ICAO Doc 7488) is the *geopotential*
    H; this function returns the geometric Z so that
    ``pressure_Pa(pressure_altitude_m(p)) == p``, matching the geometric
    ``alt_m`` used throughout jaxnav. Apply :func:`geopotential_altitude_m`
    to the result for the ICAO value (they differ by about H²/r0: 19 m at 11 km).
    Pressures above p0 give negative altitudes (first layer continued); pressures
    must be positive.

    Args:
        pressure_Pa: static pressure (Pa), > 0, any shape.

    Returns:
        Geometric altitude above mean sea level (m), same shape.
    """
    p = _as_float(pressure_Pa)
    dtype = p.dtype
    n_layers = _P_BASE_NP.shape[0]
    # Base pressures decrease with the layer index; search the reversed table.
    # Layer k holds p_b[k+1] < p <= p_b[k].
    rev = jnp.searchsorted(jnp.asarray(_P_BASE_INCREASING_NP, dtype=dtype), p, side="left")
    index = jnp.clip(n_layers - 1 - rev, 0, n_layers - 1)
    h_b, lapse, t_b, p_b = _layer_constants(index, dtype)
    isothermal = lapse == 0.0
    ratio = p / p_b
    # Gradient layer, with L and the ratio guarded where the layer is isothermal.
    lapse_safe = jnp.where(isothermal, 1.0, lapse)
    ratio_gradient = jnp.where(isothermal, 1.0, ratio)
    h_gradient = h_b + (t_b / lapse_safe) * (
        jnp.power(ratio_gradient, -lapse_safe / _GMR_K_PER_M) - 1.0
    )
    # Isothermal layer, with the ratio guarded where the layer has a lapse rate.
    ratio_isothermal = jnp.where(isothermal, ratio, 1.0)
    h_isothermal = h_b - (t_b / _GMR_K_PER_M) * jnp.log(ratio_isothermal)
    h = jnp.where(isothermal, h_isothermal, h_gradient)
    return geometric_altitude_m(h)
