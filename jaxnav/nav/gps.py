"""GPS constellation geometry from a YUMA almanac, DOP, and the SA / DGPS error processes.

The GPS block of the navigation simulator has two halves:

* **Geometry.** Satellite positions from almanac orbits with the user
  algorithm of IS-GPS-200 (Table 20-IV, with the almanac parameters of
  §20.3.3.5.1.2 / Table 20-VI in place of the ephemeris ones and no harmonic
  corrections), look angles at the receiver, the visible set above an
  elevation mask, and the dilution of precision (GDOP, PDOP, HDOP, VDOP,
  TDOP) of that set.
* **Errors.** The position error of the receiver's fix: Selective
  Availability (SA) as a first-order Gauss–Markov process per local axis
  (:func:`sa_step`, an exact discretisation), and differential GPS (DGPS) as
  white noise (:func:`dgps_error_ned_m`).

Shipped almanac. :func:`default_almanac` reads
``jaxnav/data/gps/yuma0682.405504.alm`` through :mod:`importlib.resources`.
It is a real YUMA almanac as published by the U.S. Coast Guard Navigation
Center (NAVCEN), GPS week 682 in the almanac's 10-bit week count (full week
1706, the week starting 2012-09-16; the almanac is from 2012), time of
applicability 405504 s of week (2012-09-20 16:38:24 GPS time), 31 satellites
(PRN 01–32 without PRN 24), all with health 000. The file is a byte-for-byte
copy (SHA-256 6d349d796dfdf4d8dbd41dcec2de3916b5d4b2f41899751619e691fcaa4e9964,
18414 bytes) of ``ASEN5090-GPS/Homework/3/yuma0682.405504.alm`` in the public
repository github.com/ZachDischner/SchoolCode (commit b0ce7fd, 2013), where
it accompanied the University of Colorado ASEN 5090 course's visibility tool;
U.S. Government almanac data are in the public domain. It is a 2012
constellation, not the one of the late 1990s; for SA-era studies only its
geometry is used and the SA / DGPS errors are applied on top.

Conventions: times are GPS seconds of week [s]; positions are ECEF (WGS-84)
[m]; the local frame at the receiver is NED (:func:`jaxnav.math.earth.C_en`),
elevation is positive above the local horizontal, azimuth is measured from
north towards east in [0, 2π). All functions are pure and free of
data-dependent Python branching, so they go through ``jit`` and ``vmap``
(e.g. ``vmap`` of :func:`satellite_positions_ecef_m` over times).

Example:
    >>> import jax.numpy as jnp
    >>> from jaxnav.math import earth
    >>> from jaxnav.nav import gps
    >>> alm = gps.default_almanac()
    >>> int(alm.prn.shape[0])
    31
    >>> sat = gps.satellite_positions_ecef_m(alm, 405504.0)
    >>> r = jnp.linalg.norm(sat, axis=-1)  # A (1 - e cos E), A ≈ 26 560 km, e ≤ 0.022
    >>> bool(jnp.all(jnp.abs(r / 26_560e3 - 1.0) < 0.025))
    True
    >>> lat, lon = jnp.deg2rad(58.4), jnp.deg2rad(15.6)
    >>> rx = earth.geodetic_to_ecef(lat, lon, 0.0)
    >>> d = gps.dop(rx, lat, lon, sat, jnp.deg2rad(5.0))
    >>> bool(d.pdop < 6.0) and int(d.n_visible) >= 4
    True
"""

from __future__ import annotations

import functools
import importlib.resources
import math
import os
import re
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxnav.math import earth
from jaxnav._concrete import concrete
from jaxnav._config import f64 as _f64

__all__ = [
    "MU_M3PS2",
    "OMEGA_E_DOT_RADPS",
    "SECONDS_PER_WEEK",
    "Almanac",
    "parse_yuma",
    "load_yuma",
    "default_almanac",
    "satellite_positions_ecef_m",
    "LookAngles",
    "look_angles",
    "visible",
    "DilutionOfPrecision",
    "dop",
    "SA_TAU_S",
    "SA_SIGMA_NED_M",
    "DGPS_SIGMA_NED_M",
    "SaParams",
    "SaState",
    "sa_init",
    "sa_step",
    "DgpsParams",
    "dgps_error_ned_m",
]

# --- constants of the GPS user algorithm (IS-GPS-200, Table 20-IV) -----------
MU_M3PS2 = 3.986005e14
"""WGS-84 value of the earth's gravitational constant for GPS users μ [m³/s²] (IS-GPS-200 Table 20-IV).

This is the value the control segment fits the broadcast orbits with; it
differs from :data:`jaxnav.math.earth.GM_M3PS2` (3.986004418e14) on purpose.
"""
OMEGA_E_DOT_RADPS = 7.2921151467e-5
"""WGS-84 earth rotation rate Ω̇_e used by the GPS user algorithm [rad/s] (IS-GPS-200 Table 20-IV)."""
SECONDS_PER_WEEK = 604800.0
"""Length of a GPS week [s]."""
_HALF_WEEK_S = 302400.0
_WEEK_ROLLOVER = 1024.0  # almanac week numbers are modulo 1024 (10 bits)
_KEPLER_ITERATIONS = 8
"""Newton steps on Kepler's equation. From the start E₀ = M + 0.85 e sign(sin M)
(Danby, *Fundamentals of Celestial Mechanics*, 2nd ed. 1988, §6.6) three steps
reach float64 round-off for e ≤ 0.03 (all GPS orbits), six for e ≤ 0.9 and
eight for e ≤ 0.99 (checked on a dense grid of M)."""


# --- almanac ------------------------------------------------------------------


class Almanac(NamedTuple):
    """Almanac of a GPS constellation, one entry per satellite (YUMA fields).

    All fields are (n_sat,) arrays; ``prn`` is int32, the rest float64.

    Attributes:
        prn: satellite PRN number (YUMA "ID").
        health: health word (0 = healthy).
        e: eccentricity [-].
        toa_s: time of applicability t_oa [s of GPS week].
        i0_rad: orbital inclination i (absolute, as YUMA gives it) [rad].
        omega_dot_radps: rate of right ascension Ω̇ [rad/s].
        sqrt_a: square root of the semi-major axis √A [m^½].
        omega0_rad: longitude of the ascending node at the weekly epoch Ω₀ [rad].
        argp_rad: argument of perigee ω [rad].
        m0_rad: mean anomaly at t_oa, M₀ [rad].
        af0_s: satellite clock bias a_f0 [s].
        af1_sps: satellite clock drift a_f1 [s/s].
        week: almanac GPS week number (10-bit, as broadcast).
    """

    prn: jax.Array
    health: jax.Array
    e: jax.Array
    toa_s: jax.Array
    i0_rad: jax.Array
    omega_dot_radps: jax.Array
    sqrt_a: jax.Array
    omega0_rad: jax.Array
    argp_rad: jax.Array
    m0_rad: jax.Array
    af0_s: jax.Array
    af1_sps: jax.Array
    week: jax.Array


# YUMA record labels (lower case, blanks removed) -> Almanac field, in file order.
_YUMA_LABELS = (
    ("id", "prn"),
    ("health", "health"),
    ("eccentricity", "e"),
    ("timeofapplicability", "toa_s"),
    ("orbitalinclination", "i0_rad"),
    ("rateofrightascen", "omega_dot_radps"),
    ("sqrt(a)", "sqrt_a"),
    ("rightascenatweek", "omega0_rad"),
    ("argumentofperigee", "argp_rad"),
    ("meananom", "m0_rad"),
    ("af0", "af0_s"),
    ("af1", "af1_sps"),
    ("week", "week"),
)
_INTEGER_FIELDS = ("prn", "health", "week")


def _field_of_label(label: str) -> str | None:
    key = re.sub(r"\s+", "", label.lower())
    for prefix, field in _YUMA_LABELS:
        if key.startswith(prefix):
            return field
    return None


def _check_record(record: dict, header_line: int, source: str, seen_prn: dict) -> None:
    """Check one parsed record's completeness and value ranges."""
    missing = [f for _, f in _YUMA_LABELS if f not in record]
    if missing:
        raise ValueError(f"{source}: almanac record starting at line {header_line} lacks field(s) {missing}")

    def bad(field, allowed):
        value, line = record[field]
        raise ValueError(f"{source}: line {line}: field {field!r} = {value!r}; allowed: {allowed}")

    for field in _INTEGER_FIELDS:
        if record[field][0] != math.floor(record[field][0]):
            bad(field, "an integer")
    if not 1 <= record["prn"][0] <= 63:
        bad("prn", "an integer PRN in 1..63")
    if record["health"][0] < 0:
        bad("health", "a non-negative health word")
    if record["week"][0] < 0:
        bad("week", "a non-negative week number")
    if not 0.0 <= record["e"][0] < 1.0:
        bad("e", "0 <= e < 1 (an elliptical orbit)")
    if not 0.0 <= record["toa_s"][0] < SECONDS_PER_WEEK:
        bad("toa_s", f"0 <= toa < {SECONDS_PER_WEEK:.0f} s")
    if not record["sqrt_a"][0] > 0.0:
        bad("sqrt_a", "a positive sqrt(A)")
    prn = int(record["prn"][0])
    if prn in seen_prn:
        raise ValueError(
            f"{source}: line {record['prn'][1]}: PRN {prn} appears twice (first at line {seen_prn[prn]}); "
            "each satellite may have one record"
        )
    seen_prn[prn] = record["prn"][1]


def parse_yuma(text: str, *, source: str = "<yuma text>") -> Almanac:
    """Parse a YUMA almanac (the text format published by the U.S. Coast Guard NAVCEN).

    A YUMA file is a sequence of records, each opened by a header line of
    asterisks ("******** Week 682 almanac for PRN-01 ********") and holding
    13 ``label: value`` lines: ID, Health, Eccentricity, Time of
    Applicability(s), Orbital Inclination(rad), Rate of Right Ascen(r/s),
    SQRT(A) (m 1/2), Right Ascen at Week(rad), Argument of Perigee(rad),
    Mean Anom(rad), Af0(s), Af1(s/s), week. Labels are matched without regard
    to case or blanks; blank lines are ignored. The angles are in radians
    already and the inclination is absolute (YUMA does not give the δi offset
    from 0.30 semicircles of the broadcast almanac, IS-GPS-200 Table 20-VI).

    Args:
        text: contents of the YUMA file.
        source: name used in error messages (e.g. the file path).

    Returns:
        :class:`Almanac` with one entry per record, in file order.

    Raises:
        ValueError: naming the line and field, when a line is neither a header
            nor ``label: value``, a label is unknown or repeated, a value is not
            a finite number, a record lacks a field, a value is out of range
            (PRN not an integer in 1..63, health or week not a non-negative
            integer, e outside [0, 1), t_oa outside [0, 604800) s,
            √A ≤ 0), a PRN appears twice, or there are no records at all.
    """
    if not isinstance(text, str):
        raise ValueError(f"text must be a str holding a YUMA almanac; got {type(text).__name__}")
    records = []  # (header line, {field: (value, line)})
    current = None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("*"):
            current = (number, {})
            records.append(current)
            continue
        if ":" not in line:
            raise ValueError(f"{source}: line {number}: {raw!r} is neither a record header ('*** ... ***') nor 'label: value'")
        label, value_text = (part.strip() for part in line.split(":", 1))
        if current is None:
            raise ValueError(f"{source}: line {number}: field {label!r} before the first record header ('*** ... ***')")
        field = _field_of_label(label)
        if field is None:
            allowed = ", ".join(p for p, _ in _YUMA_LABELS)
            raise ValueError(f"{source}: line {number}: unknown label {label!r}; allowed (case and blanks ignored): {allowed}")
        if field in current[1]:
            raise ValueError(f"{source}: line {number}: field {field!r} repeated in the record starting at line {current[0]}")
        try:
            value = float(value_text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise ValueError(f"{source}: line {number}: field {field!r} has value {value_text!r}; allowed: a finite number")
        current[1][field] = (value, number)
    if not records:
        raise ValueError(f"{source}: no almanac records found (expected '*** ... ***' headers followed by 'label: value' lines)")
    seen_prn: dict = {}
    for header_line, record in records:
        _check_record(record, header_line, source, seen_prn)
    columns = {}
    for _, field in _YUMA_LABELS:
        values = np.array([record[field][0] for _, record in records], dtype=np.float64)
        dtype = jnp.int32 if field == "prn" else jnp.float64
        columns[field] = jnp.asarray(values.astype(np.int32) if field == "prn" else values, dtype=dtype)
    return Almanac(**columns)


def load_yuma(path) -> Almanac:
    """Read and parse a YUMA almanac file (:func:`parse_yuma`).

    Args:
        path: file path (str or path-like) or an :mod:`importlib.resources` traversable.

    Returns:
        :class:`Almanac`.

    Raises:
        ValueError: if the file does not exist or its contents do not parse
            (the message names the file, line and field).
    """
    name = os.fspath(path) if isinstance(path, (str, os.PathLike)) else str(path)
    try:
        if isinstance(path, (str, os.PathLike)):
            with open(path, encoding="ascii") as f:
                text = f.read()
        else:
            text = path.read_text(encoding="ascii")
    except FileNotFoundError as exc:
        raise ValueError(f"path {name!r} does not exist; expected a YUMA almanac file") from exc
    except UnicodeDecodeError as exc:
        raise ValueError(f"path {name!r} is not an ASCII text file; expected a YUMA almanac") from exc
    return parse_yuma(text, source=name)


@functools.lru_cache(maxsize=1)
def default_almanac() -> Almanac:
    """The almanac shipped with jaxnav: YUMA week 682, t_oa 405504 s, 31 satellites (2012).

    Read from ``jaxnav/data/gps/yuma0682.405504.alm`` with
    :mod:`importlib.resources`; provenance in the module docstring. The
    result is cached (its arrays are immutable).

    Returns:
        :class:`Almanac`.
    """
    return load_yuma(importlib.resources.files("jaxnav") / "data" / "gps" / "yuma0682.405504.alm")


# --- helpers ------------------------------------------------------------------


def _scalar(name: str, x) -> jax.Array:
    if np.shape(x) != ():
        raise ValueError(f"{name} must be a scalar; got shape {np.shape(x)}")
    return _f64(x)


def _vector3(name: str, x) -> jax.Array:
    shape = np.shape(x)
    if len(shape) == 0 or shape[-1] != 3:
        raise ValueError(f"{name} must have a last axis of length 3; got shape {shape}")
    return _f64(x)


_concrete = concrete  # one check for "is this value known now" (jaxnav._concrete)


def _check_positive(name: str, x, *, allow_zero: bool = False) -> None:
    """Raise ValueError for a concrete non-finite or non-positive value (traced values pass)."""
    v = _concrete(x)
    if v is None:
        return
    ok = np.isfinite(v) & ((v >= 0.0) if allow_zero else (v > 0.0))
    if not np.all(ok):
        allowed = "finite and >= 0" if allow_zero else "finite and > 0"
        raise ValueError(f"{name} must be {allowed}; got {v.tolist()!r}")


def _check_almanac(almanac) -> None:
    if not isinstance(almanac, Almanac):
        raise ValueError(f"almanac must be an Almanac (see parse_yuma); got {type(almanac).__name__}")
    shapes = {name: np.shape(value) for name, value in almanac._asdict().items()}
    n = shapes["prn"]
    if len(n) != 1 or any(s != n for s in shapes.values()):
        raise ValueError(f"almanac fields must all be 1-D arrays of the same length (n_sat,); got shapes {shapes}")


# --- satellite positions ----------------------------------------------------------


def satellite_positions_ecef_m(almanac: Almanac, t_week_s, week=None) -> jax.Array:
    """ECEF positions of all almanac satellites at one GPS time (IS-GPS-200 Table 20-IV).

    The user algorithm for ephemeris, with almanac parameters and without the
    harmonic corrections (IS-GPS-200 §20.3.3.5.2.1 and Table 20-VI):

        A   = (√A)²,   n₀ = √(μ / A³)
        t_k = t − t_oa,  wrapped by ±604800 s into [−302400, 302400] (week crossover)
        M_k = M₀ + n₀ t_k
        M_k = E_k − e sin E_k                      (Kepler, solved by Newton)
        ν_k = atan2(√(1 − e²) sin E_k, cos E_k − e)
        Φ_k = ν_k + ω,   r_k = A (1 − e cos E_k),   i_k = i₀
        x'  = r_k cos Φ_k,   y' = r_k sin Φ_k
        Ω_k = Ω₀ + (Ω̇ − Ω̇_e) t_k − Ω̇_e t_oa
        x = x' cos Ω_k − y' cos i_k sin Ω_k
        y = x' sin Ω_k + y' cos i_k cos Ω_k
        z = y' sin i_k

    with μ = :data:`MU_M3PS2` and Ω̇_e = :data:`OMEGA_E_DOT_RADPS`.
    Kepler's equation is solved with :data:`_KEPLER_ITERATIONS` Newton steps
    E ← E − (E − e sin E − M) / (1 − e cos E), a fixed count so that the
    function is ``jit``- and ``vmap``-safe. The position is in the ECEF frame
    at the time of transmission t; no light-time or earth-rotation correction
    is applied (for visibility and DOP they are far below what matters).

    Args:
        almanac: :class:`Almanac` of n_sat satellites.
        t_week_s: GPS time t [s of week] (scalar; ``vmap`` over times).
        week: optional GPS week number of t (scalar, may be traced). ``None``
            takes t in the almanac's week and applies the ±302400 s crossover
            rule of Table 20-IV. Given, t_k = Δw · 604800 + t − t_oa without
            wrapping, with Δw = week − almanac week reduced modulo 1024 into
            [−512, 512), so a 10-bit (e.g. 682) or full (e.g. 1706) week
            number both work.

    Returns:
        (n_sat, 3) ECEF positions [m].

    Raises:
        ValueError: if ``almanac`` is not an :class:`Almanac` of 1-D fields of
            one length, or ``t_week_s`` / ``week`` is not a scalar.
    """
    _check_almanac(almanac)
    t = _scalar("t_week_s", t_week_s)
    toa = _f64(almanac.toa_s)
    dt = t - toa
    if week is None:
        t_k = jnp.where(dt > _HALF_WEEK_S, dt - SECONDS_PER_WEEK, jnp.where(dt < -_HALF_WEEK_S, dt + SECONDS_PER_WEEK, dt))
    else:
        w = _scalar("week", week)
        dweek = jnp.mod(w - _f64(almanac.week) + 0.5 * _WEEK_ROLLOVER, _WEEK_ROLLOVER) - 0.5 * _WEEK_ROLLOVER
        t_k = dweek * SECONDS_PER_WEEK + dt
    e = _f64(almanac.e)
    a = _f64(almanac.sqrt_a) ** 2
    n0 = jnp.sqrt(MU_M3PS2 / (a * a * a))
    m_k = earth.wrap_angle_rad(_f64(almanac.m0_rad) + n0 * t_k)
    ecc_anom = m_k + 0.85 * e * jnp.sign(jnp.sin(m_k))
    for _ in range(_KEPLER_ITERATIONS):
        ecc_anom = ecc_anom - (ecc_anom - e * jnp.sin(ecc_anom) - m_k) / (1.0 - e * jnp.cos(ecc_anom))
    sin_e, cos_e = jnp.sin(ecc_anom), jnp.cos(ecc_anom)
    nu = jnp.arctan2(jnp.sqrt(1.0 - e * e) * sin_e, cos_e - e)
    phi = nu + _f64(almanac.argp_rad)
    r = a * (1.0 - e * cos_e)
    x_orb, y_orb = r * jnp.cos(phi), r * jnp.sin(phi)
    inc = _f64(almanac.i0_rad)
    node = _f64(almanac.omega0_rad) + (_f64(almanac.omega_dot_radps) - OMEGA_E_DOT_RADPS) * t_k - OMEGA_E_DOT_RADPS * toa
    cos_node, sin_node, cos_i = jnp.cos(node), jnp.sin(node), jnp.cos(inc)
    x = x_orb * cos_node - y_orb * cos_i * sin_node
    y = x_orb * sin_node + y_orb * cos_i * cos_node
    z = y_orb * jnp.sin(inc)
    return jnp.stack([x, y, z], axis=-1)


# --- look angles, visibility, DOP ----------------------------------------------------


class LookAngles(NamedTuple):
    """Direction and distance from the receiver to each satellite.

    Attributes:
        elev_rad: elevation above the local horizontal plane [rad], in [−π/2, π/2].
        az_rad: azimuth from north towards east [rad], in [0, 2π).
        range_m: geometric distance receiver → satellite [m].
    """

    elev_rad: jax.Array
    az_rad: jax.Array
    range_m: jax.Array


def _los_ned(receiver_ecef_m, lat_rad, lon_rad, sat_ecef_m):
    rx = receiver_ecef_m
    if np.shape(rx) != (3,):
        raise ValueError(f"receiver_ecef_m must have shape (3,); got shape {np.shape(rx)}")
    rx = _f64(rx)
    lat = _scalar("lat_rad", lat_rad)
    lon = _scalar("lon_rad", lon_rad)
    sat = _vector3("sat_ecef_m", sat_ecef_m)
    los_ecef = sat - rx
    return los_ecef @ earth.C_en(lat, lon).T


def look_angles(receiver_ecef_m, lat_rad, lon_rad, sat_ecef_m) -> LookAngles:
    """Elevation, azimuth and range of satellites seen from a receiver.

    d = C_en (r_sat − r_rx) = (d_N, d_E, d_D),  ρ = |d|
    elevation = atan2(−d_D, √(d_N² + d_E²)),  azimuth = atan2(d_E, d_N) mod 2π

    (the local-level construction of Groves, *Principles of GNSS, Inertial,
    and Multisensor Integrated Navigation Systems*, 2nd ed., §2.4, also in
    Misra & Enge, *Global Positioning System*, 2nd ed. 2006, ch. 2.) C_en is the
    ECEF → NED rotation :func:`jaxnav.math.earth.C_en` at the receiver's geodetic
    latitude and longitude, so the horizontal plane is normal to the
    ellipsoid.

    Args:
        receiver_ecef_m: (3,) receiver ECEF position [m].
        lat_rad: receiver geodetic latitude [rad] (scalar).
        lon_rad: receiver longitude [rad] (scalar).
        sat_ecef_m: (..., 3) satellite ECEF positions [m].

    Returns:
        :class:`LookAngles`, each of shape (...).

    Raises:
        ValueError: on wrong shapes.
    """
    d = _los_ned(receiver_ecef_m, lat_rad, lon_rad, sat_ecef_m)
    horizontal = jnp.hypot(d[..., 0], d[..., 1])
    elev = jnp.arctan2(-d[..., 2], horizontal)
    az = jnp.mod(jnp.arctan2(d[..., 1], d[..., 0]), 2.0 * jnp.pi)
    return LookAngles(elev, az, jnp.linalg.norm(d, axis=-1))


def visible(receiver_ecef_m, lat_rad, lon_rad, sat_ecef_m, mask_rad) -> jax.Array:
    """Which satellites are above the elevation mask: elevation > mask.

    Elevation as in :func:`look_angles`. Satellite health is not looked at;
    select healthy satellites with ``almanac.health == 0`` if needed.

    Args:
        receiver_ecef_m: (3,) receiver ECEF position [m].
        lat_rad: receiver geodetic latitude [rad] (scalar).
        lon_rad: receiver longitude [rad] (scalar).
        sat_ecef_m: (..., 3) satellite ECEF positions [m].
        mask_rad: elevation mask angle [rad] (scalar, in [−π/2, π/2]).

    Returns:
        (...) boolean array.

    Raises:
        ValueError: on wrong shapes, or a concrete mask outside [−π/2, π/2].
    """
    mask = _scalar("mask_rad", mask_rad)
    v = _concrete(mask)
    if v is not None and not (np.isfinite(v) and abs(float(v)) <= 0.5 * math.pi):
        raise ValueError(f"mask_rad must be an elevation in [-pi/2, pi/2] rad; got {float(v)!r}")
    return look_angles(receiver_ecef_m, lat_rad, lon_rad, sat_ecef_m).elev_rad > mask


class DilutionOfPrecision(NamedTuple):
    """Dilution-of-precision figures of a satellite geometry.

    Attributes:
        gdop: geometric DOP, √(tr Q).
        pdop: position DOP, √(Q_NN + Q_EE + Q_DD).
        hdop: horizontal DOP, √(Q_NN + Q_EE).
        vdop: vertical DOP, √Q_DD.
        tdop: time DOP, √Q_tt (clock bias in range units, c·δt).
        n_visible: number of satellites above the mask (int32).
    """

    gdop: jax.Array
    pdop: jax.Array
    hdop: jax.Array
    vdop: jax.Array
    tdop: jax.Array
    n_visible: jax.Array


def dop(receiver_ecef_m, lat_rad, lon_rad, sat_ecef_m, mask_rad) -> DilutionOfPrecision:
    """GDOP, PDOP, HDOP, VDOP and TDOP of the satellites above the elevation mask.

    With u_i the NED unit vector from the receiver to satellite i, the
    geometry (design) matrix of the pseudorange equations linearised in
    (position NED, clock c·δt) has rows h_i = (−u_iᵀ, 1), and

        N = Σ_i w_i h_i h_iᵀ,   w_i = 1 if elevation_i > mask else 0,
        Q = N⁻¹,
        GDOP = √(tr Q),  PDOP = √(Q₁₁ + Q₂₂ + Q₃₃),  HDOP = √(Q₁₁ + Q₂₂),
        VDOP = √Q₃₃,     TDOP = √Q₄₄

    (Kaplan & Hegarty, *Understanding GPS: Principles and Applications*,
    2nd ed. 2006, ch. 7; Misra & Enge 2nd ed., ch. 6). The 0/1 weights make N equal to HᵀH of the visible
    rows only, while every shape stays fixed (``jit``/``vmap``-safe). With
    fewer than 4 satellites visible N is singular and all five DOPs are
    returned as +inf. A degenerate geometry with 4 or more visible (e.g. all
    on one cone) gives very large values or NaN.

    Args:
        receiver_ecef_m: (3,) receiver ECEF position [m].
        lat_rad: receiver geodetic latitude [rad] (scalar).
        lon_rad: receiver longitude [rad] (scalar).
        sat_ecef_m: (n_sat, 3) satellite ECEF positions [m].
        mask_rad: elevation mask angle [rad] (scalar).

    Returns:
        :class:`DilutionOfPrecision` (scalars).

    Raises:
        ValueError: on wrong shapes, or a concrete mask outside [−π/2, π/2].
    """
    if len(np.shape(sat_ecef_m)) != 2:
        raise ValueError(f"sat_ecef_m must have shape (n_sat, 3); got shape {np.shape(sat_ecef_m)}")
    w = visible(receiver_ecef_m, lat_rad, lon_rad, sat_ecef_m, mask_rad).astype(jnp.float64)
    d = _los_ned(receiver_ecef_m, lat_rad, lon_rad, sat_ecef_m)
    u = d / jnp.linalg.norm(d, axis=-1, keepdims=True)
    h = jnp.concatenate([-u, jnp.ones_like(u[:, :1])], axis=-1)
    normal = jnp.einsum("i,ij,ik->jk", w, h, h)
    n_vis = jnp.sum(w)
    enough = n_vis >= 4.0
    q = jnp.linalg.inv(jnp.where(enough, normal, jnp.eye(4, dtype=jnp.float64)))
    qd = jnp.diagonal(q)

    def fig(x):
        return jnp.where(enough, jnp.sqrt(x), jnp.inf)

    return DilutionOfPrecision(
        gdop=fig(jnp.sum(qd)),
        pdop=fig(qd[0] + qd[1] + qd[2]),
        hdop=fig(qd[0] + qd[1]),
        vdop=fig(qd[2]),
        tdop=fig(qd[3]),
        n_visible=n_vis.astype(jnp.int32),
    )


# --- error processes: Selective Availability and DGPS ----------------------------------

SA_TAU_S = 180.0
"""Default correlation time of the SA position error τ [s] (3 minutes).

SA's dither made the stand-alone position wander with correlation times of
a few minutes (Braasch, Fink & Duffus, "Improved modeling of GPS Selective
Availability", Proc. ION National Technical Meeting 1993, pp. 121–130,
identified SA from Block II data and found it correlated over minutes). The
value 180 s is a representative choice in that range, not a specification.
"""
SA_SIGMA_NED_M = (100.0 / (2.0 * math.sqrt(2.0)), 100.0 / (2.0 * math.sqrt(2.0)), 156.0 / 1.96)
"""Default stationary σ of the SA position error per NED axis [m]: (35.36, 35.36, 79.59).

The SA-era civil (SPS) accuracy was 100 m horizontal (2drms, 95 %) and 156 m
vertical (95 %) (U.S. Federal Radionavigation Plan 1994 and 1996, DOT/DoD;
GPS SPS Signal Specification, 2nd ed. 1995). With equal, independent north
and east errors of σ_h, 2drms = 2√(σ_N² + σ_E²) = 2√2 σ_h = 100 m gives
σ_h = 35.36 m; the vertical 95 % bound of a Gaussian is 1.96 σ_v, so
σ_v = 79.59 m.
"""
DGPS_SIGMA_NED_M = (2.0, 2.0, 3.0)
"""Default σ of the DGPS position error per NED axis [m]: (2, 2, 3).

DGPS removes SA and the other errors common to the reference station and the
user, leaving a few metres (the U.S. Coast Guard maritime DGPS service was
specified at 10 m 2drms horizontal in the Federal Radionavigation Plan of the
1990s and typically did several times better near the reference station).
2 m per horizontal axis is 5.7 m 2drms; vertical errors are larger than
horizontal ones by the usual VDOP/HDOP ratio (≈ 1.5). A representative value,
not a specification.
"""


class SaParams(NamedTuple):
    """Parameters of the SA first-order Gauss–Markov position error.

    Attributes:
        tau_s: correlation time τ [s] (scalar > 0); default :data:`SA_TAU_S`.
        sigma_ned_m: (3,) stationary standard deviation per NED axis [m]
            (≥ 0); default :data:`SA_SIGMA_NED_M`.
    """

    tau_s: jax.Array = SA_TAU_S
    sigma_ned_m: jax.Array = SA_SIGMA_NED_M


class SaState(NamedTuple):
    """State of the SA error process.

    Attributes:
        err_ned_m: (3,) SA position error (indicated − true) in NED [m].
    """

    err_ned_m: jax.Array


class DgpsParams(NamedTuple):
    """Parameters of the DGPS white position error.

    Attributes:
        sigma_ned_m: (3,) standard deviation per NED axis [m] (≥ 0); default
            :data:`DGPS_SIGMA_NED_M`.
    """

    sigma_ned_m: jax.Array = DGPS_SIGMA_NED_M


def _sigma3(name: str, sigma) -> jax.Array:
    if np.shape(sigma) != (3,):
        raise ValueError(f"{name} must have shape (3,) (one σ per NED axis); got shape {np.shape(sigma)}")
    _check_positive(name, sigma, allow_zero=True)
    return _f64(sigma)


def _check_sa_params(params) -> tuple[jax.Array, jax.Array]:
    if not isinstance(params, SaParams):
        raise ValueError(f"params must be an SaParams; got {type(params).__name__}")
    tau = _scalar("params.tau_s", params.tau_s)
    _check_positive("params.tau_s", tau)
    return tau, _sigma3("params.sigma_ned_m", params.sigma_ned_m)


def sa_init(key, params: SaParams = SaParams()) -> SaState:
    """Draw the SA error from its stationary distribution: x₀ = σ ⊙ z, z ~ N(0, I₃).

    Starting stationary makes the process statistics independent of time
    (the stationary law of :func:`sa_step`'s Gauss–Markov process).

    Args:
        key: JAX PRNG key.
        params: :class:`SaParams`.

    Returns:
        :class:`SaState`.

    Raises:
        ValueError: on a wrong parameter type, shape or (concrete) value.
    """
    _, sigma = _check_sa_params(params)
    return SaState(sigma * jax.random.normal(key, (3,), dtype=jnp.float64))


def sa_step(state: SaState, key, dt_s, params: SaParams = SaParams()) -> SaState:
    """Advance the SA position error by dt: exact discrete first-order Gauss–Markov step.

    The continuous process dx/dt = −x/τ + √(2σ²/τ) ξ(t) (ξ unit white noise),
    per NED axis, has the exact discretisation

        x(t + Δt) = φ x(t) + σ √(1 − φ²) z,   φ = exp(−Δt/τ),  z ~ N(0, I₃)

    (Gelb (ed.), *Applied Optimal Estimation*, 1974, ch. 3; Brown & Hwang,
    *Introduction to Random Signals and Applied Kalman Filtering*, 3rd ed.
    1997, chs. 2 and 5), for any Δt, with stationary variance σ²
    and autocorrelation σ² exp(−|Δt|/τ). 1 − φ² is evaluated as
    −expm1(−2Δt/τ) so that small steps keep their precision.

    Args:
        state: :class:`SaState` at t.
        key: JAX PRNG key for this step's z (use a fresh key per step).
        dt_s: step Δt [s] (scalar ≥ 0, may be traced).
        params: :class:`SaParams`.

    Returns:
        :class:`SaState` at t + Δt.

    Raises:
        ValueError: on wrong types or shapes, a (concrete) negative or
            non-finite ``dt_s``, or invalid parameters.
    """
    if not isinstance(state, SaState):
        raise ValueError(f"state must be an SaState (see sa_init); got {type(state).__name__}")
    x = _vector3("state.err_ned_m", state.err_ned_m)
    if np.shape(x) != (3,):
        raise ValueError(f"state.err_ned_m must have shape (3,); got shape {np.shape(x)}")
    tau, sigma = _check_sa_params(params)
    dt = _scalar("dt_s", dt_s)
    _check_positive("dt_s", dt, allow_zero=True)
    phi = jnp.exp(-dt / tau)
    drive = sigma * jnp.sqrt(-jnp.expm1(-2.0 * dt / tau))
    return SaState(phi * x + drive * jax.random.normal(key, (3,), dtype=jnp.float64))


def dgps_error_ned_m(key, params: DgpsParams = DgpsParams()) -> jax.Array:
    """One DGPS position error sample: white Gaussian noise e = σ ⊙ z, z ~ N(0, I₃).

    Samples drawn with different keys are independent (white in time).

    Args:
        key: JAX PRNG key (a fresh one per fix).
        params: :class:`DgpsParams`.

    Returns:
        (3,) DGPS position error in NED [m].

    Raises:
        ValueError: on a wrong parameter type, shape or (concrete) value.
    """
    if not isinstance(params, DgpsParams):
        raise ValueError(f"params must be a DgpsParams; got {type(params).__name__}")
    sigma = _sigma3("params.sigma_ned_m", params.sigma_ned_m)
    return sigma * jax.random.normal(key, (3,), dtype=jnp.float64)
