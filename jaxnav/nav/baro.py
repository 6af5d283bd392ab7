"""Barometric altimeter error model (the INS' baro-height input, thesis Appendix B §7.3).

The thesis' INS block takes a "barometer model measured altitude" input
(Appendix B §7.3) and its examples feed it the true altitude. jaxnav models
the altimeter as a static-pressure sensor read through the standard
atmosphere, with errors in the pressure domain (what the sensor and static
source get wrong) and in the altitude domain (what the standard-atmosphere
assumption gets wrong):

    p      = p_std(h)                                     (USSA76, jaxnav.math.atmosphere.pressure_Pa)
    h_p    = H_std(p + δp)                                (jaxnav.math.atmosphere.pressure_altitude_m)
    h̃_k    = (1 + s) h_p + b + σ_n z_k

=========  ===============================================================================
symbol     meaning (field)
=========  ===============================================================================
h          true geometric altitude above mean sea level [m] (``alt_true_m``)
δp         static-pressure bias [Pa] (``pressure_bias_Pa``): sensor offset, static-source
           error, or a non-standard sea-level pressure (−1 hPa ≈ +8.4 m near sea level);
           its altitude effect grows with height as the pressure falls
s          altitude scale-factor error [–] (``scale_factor``): e.g. a non-standard air
           temperature, which stretches the pressure–height relation by ≈ ΔT / T
b          altitude bias [m] (``alt_bias_m``)
σ_n z_k    white measurement noise, std σ_n [m] per sample (``noise_std_m``), z_k from
           ``fold_in(fold_in(key, streams.BARO_NOISE_WHITE), k)``
=========  ===============================================================================

δp, s and b are drawn once per run as mean + std · z (like the IMU errors,
thesis §5.2.2), each from its named stream ``jaxnav.streams.BARO_CONST_*``
(``docs/architecture.md``, "Random streams"); σ_n is a process parameter.
Each field is declared once, in :data:`BARO_ERROR_FIELDS`; :class:`BaroErrorSpec`,
the scenario's ``BaroConfig``, its parser and SI conversion are generated
from it. With every error zero h̃ = h to
round-off: :func:`jaxnav.math.atmosphere.pressure_altitude_m` is the exact inverse
of :func:`jaxnav.math.atmosphere.pressure_Pa` and both use *geometric* altitude
(the ICAO pressure altitude is geopotential; see that function's docstring).

Example:
    >>> import jax, jax.numpy as jnp
    >>> from jaxnav.nav import baro
    >>> spec = baro.BaroErrorSpec.zeros()
    >>> errors = baro.draw_baro_errors(jax.random.key(0), spec)
    >>> h = baro.baro_measure(1000.0, errors, jax.random.key(1), 0)
    >>> bool(jnp.abs(h - 1000.0) < 1e-6)
    True
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxnav import streams
from jaxnav.math.atmosphere import pressure_altitude_m, pressure_Pa
from jaxnav.nav.imu import PPM, ErrorField, MeanStd, attributes_doc, counter_normal, draw_gaussian

__all__ = ["BARO_ERROR_FIELDS", "BaroErrorSpec", "BaroErrors", "draw_baro_errors", "baro_measure"]


BARO_ERROR_FIELDS: tuple[ErrorField, ...] = (
    ErrorField("pressure_bias_Pa", "δp", "static-pressure bias", "Pa",
               "pressure_bias_Pa", "Pa", 1.0, 5000.0, True, "BARO_CONST_PRESSURE_BIAS"),
    ErrorField("scale_factor", "s", "altitude scale-factor error", "–",
               "scale_factor_ppm", "ppm", PPM, 2e5, True, "BARO_CONST_SCALE_FACTOR"),
    ErrorField("alt_bias_m", "b", "altitude bias", "m",
               "alt_bias_m", "m", 1.0, 1000.0, True, "BARO_CONST_ALT_BIAS", budget="baro_bias"),
    ErrorField("noise_std_m", "σ_n", "white-noise standard deviation per sample", "m",
               "noise_std_m", "m", 1.0, 1000.0, False, "BARO_NOISE_WHITE"),
)
"""The barometer's error fields (scalars), one :class:`~jaxnav.nav.imu.ErrorField` each, in the order of
:class:`BaroErrorSpec`; ranges and file units are those of the scenario's ``[sensors.baro]`` table."""


class BaroErrorSpec(NamedTuple("_BaroErrorSpecFields",
                               [(f.name, MeanStd if f.drawn else jax.Array) for f in BARO_ERROR_FIELDS])):
    __doc__ = attributes_doc(
        "Specification of a barometric altimeter's errors, SI scalars.\n\nGenerated from "
        ":data:`BARO_ERROR_FIELDS`: the drawn fields are :class:`~jaxnav.nav.imu.MeanStd` of scalars, "
        "the process parameter a scalar; ``stream`` is the field's id in :mod:`jaxnav.streams`.",
        [f.si_line() for f in BARO_ERROR_FIELDS])
    __slots__ = ()

    @classmethod
    def zeros(cls) -> "BaroErrorSpec":
        """An error-free specification (all means, stds and the noise zero)."""
        return cls(**{f.name: MeanStd(f.default_si, f.default_si) if f.drawn else f.default_si
                      for f in BARO_ERROR_FIELDS})


class BaroErrors(NamedTuple):
    """One drawn realisation of the barometer's errors (scalars).

    Attributes:
        pressure_bias_Pa: δp [Pa].
        scale_factor: s [–].
        alt_bias_m: b [m].
        noise_std_m: σ_n [m].
    """

    pressure_bias_Pa: jax.Array  # noqa: N815
    scale_factor: jax.Array
    alt_bias_m: jax.Array
    noise_std_m: jax.Array


def _scalar(name: str, x) -> jax.Array:
    if jnp.shape(x) != ():
        raise ValueError(f"{name} must be a scalar; got shape {jnp.shape(x)}")
    return jnp.asarray(x, dtype=jnp.float64)


def draw_baro_errors(key, spec: BaroErrorSpec) -> BaroErrors:
    """Draw one run's barometer constants: each = mean + std · z (thesis §5.2.2).

    Each drawn field f of :data:`BARO_ERROR_FIELDS` (δp, s, b) uses z from
    ``fold_in(key, f.stream_id)``, its named stream ``jaxnav.streams.BARO_CONST_*``.

    Args:
        key: a JAX PRNG key for this trajectory's barometer constants.
        spec: :class:`BaroErrorSpec`.

    Returns:
        :class:`BaroErrors`.
    """
    if not isinstance(spec, BaroErrorSpec):
        raise ValueError(f"spec must be a BaroErrorSpec; got {type(spec).__name__}")
    out = {}
    for f in BARO_ERROR_FIELDS:
        value = getattr(spec, f.name)
        if not f.drawn:
            out[f.name] = _scalar(f"spec.{f.name}", value)
            continue
        if not isinstance(value, MeanStd):
            raise ValueError(f"spec.{f.name} must be a MeanStd(mean, std); got {type(value).__name__}")
        ms = MeanStd(_scalar(f"spec.{f.name}.mean", value.mean), _scalar(f"spec.{f.name}.std", value.std))
        out[f.name] = draw_gaussian(key, f.stream_id, ms)
    return BaroErrors(**out)


def baro_measure(alt_true_m, errors: BaroErrors, key, k) -> jax.Array:
    """Sample k of the barometric altitude.

    h̃_k = (1 + s) H_std(p_std(h) + δp) + b + σ_n z_k,
    z_k = normal(fold_in(fold_in(key, streams.BARO_NOISE_WHITE), k))

    with p_std and H_std the U.S. Standard Atmosphere 1976 pressure and its
    exact inverse (:func:`jaxnav.math.atmosphere.pressure_Pa`,
    :func:`jaxnav.math.atmosphere.pressure_altitude_m`), both in geometric altitude.

    Args:
        alt_true_m: true geometric altitude above mean sea level h [m] (scalar).
        errors: :class:`BaroErrors` of the run.
        key: the trajectory's barometer noise key.
        k: sample counter (int, may be traced).

    Returns:
        measured altitude h̃_k [m] (scalar).
    """
    h = _scalar("alt_true_m", alt_true_m)
    h_p = pressure_altitude_m(pressure_Pa(h) + errors.pressure_bias_Pa)
    z = counter_normal(key, streams.BARO_NOISE_WHITE, k, shape=())
    return (1.0 + errors.scale_factor) * h_p + errors.alt_bias_m + errors.noise_std_m * z
