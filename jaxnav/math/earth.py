"""WGS-84 earth model: radii of curvature, normal gravity, earth and transport rates.

This is the lowest floor of jaxnav. The strapdown mechanisation (thesis
(2.6)/(2.7)/(2.15)), the sensor models, guidance and GPS all take their earth
from here.

Frames (thesis §2.1.1): E is earth-centred earth-fixed (ECEF: x through
(0°, 0°), z through the north pole), L / n is the local-level north-east-down
frame (NED) whose down axis is the ellipsoid normal (geodetic vertical).
Position is geodetic (latitude l, longitude L, height h above the ellipsoid).

Every function works on scalars or on arrays that broadcast against each
other; three-vectors lie on the last axis. Outputs are float64. Nothing here
branches on traced values, so everything is ``jit``-, ``vmap``- and
``grad``-safe.

Constants are those of the World Geodetic System 1984, NIMA TR8350.2, 3rd
edition (2000): Table 3.1 (defining parameters), Table 3.3 (derived geometric
constants) and Table 3.4 (derived physical constants). The thesis writes R0
for the equatorial radius and e for the flattening in its first-order forms;
those are :data:`A_M` and :data:`FLATTENING`.

Example:
    >>> import jax.numpy as jnp
    >>> from jaxnav.math import earth
    >>> r = earth.geodetic_to_ecef(jnp.deg2rad(58.4), jnp.deg2rad(15.6), 100.0)
    >>> pos = earth.ecef_to_geodetic(r)
    >>> bool(jnp.abs(pos.alt_m - 100.0) < 1e-8)
    True
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxnav._config import f64 as _f64
import numpy as np

# --- WGS-84 defining parameters: NIMA TR8350.2 (3rd ed.), Table 3.1 ---------
A_M = 6378137.0
"""Semi-major (equatorial) axis a [m]; the thesis' R0."""
FLATTENING = 1.0 / 298.257223563
"""Flattening f = (a − b) / a [-]; the thesis' "e" in its first-order radii."""
GM_M3PS2 = 3.986004418e14
"""Earth's gravitational constant GM, atmosphere included [m³/s²]."""
OMEGA_E_RADPS = 7.292115e-5
"""Earth's angular velocity ω relative to inertial space [rad/s]; thesis W_e."""

# --- derived geometric constants (TR8350.2 Table 3.3) ------------------------
B_M = A_M * (1.0 - FLATTENING)
"""Semi-minor (polar) axis b = a(1 − f) [m] (Table 3.3: 6356752.3142 m)."""
E2 = FLATTENING * (2.0 - FLATTENING)
"""First eccentricity squared e² = f(2 − f) [-] (Table 3.3: 6.69437999014e-3)."""
EP2 = E2 / (1.0 - E2)
"""Second eccentricity squared e'² = e² / (1 − e²) [-] (Table 3.3: 6.73949674228e-3)."""

# --- normal gravity (TR8350.2 Table 3.4 and §4) ------------------------------
GAMMA_E_MPS2 = 9.7803253359
"""Normal gravity at the equator γe [m/s²] (Table 3.4)."""
GAMMA_P_MPS2 = 9.8321849378
"""Normal gravity at the poles γp [m/s²] (Table 3.4)."""
K_SOMIGLIANA = B_M * GAMMA_P_MPS2 / (A_M * GAMMA_E_MPS2) - 1.0
"""Somigliana's constant k = bγp / (aγe) − 1 [-], computed from the published γe, γp.

Table 3.4 prints 0.00193185265241; the definition with the printed γe, γp gives
0.0019318526464. The difference moves γ by less than 1e-10 m/s².
"""
M_GRAV = OMEGA_E_RADPS**2 * A_M**2 * B_M / GM_M3PS2
"""m = ω²a²b / GM [-], used in the free-air series (Table 3.4: 0.00344978650684)."""


class Geodetic(NamedTuple):
    """Geodetic position on WGS-84.

    Attributes:
        lat_rad: geodetic latitude l [rad], in [−π/2, π/2].
        lon_rad: longitude L [rad], in (−π, π].
        alt_m: height h above the ellipsoid along its normal [m].
    """

    lat_rad: jax.Array
    lon_rad: jax.Array
    alt_m: jax.Array


class PositionRates(NamedTuple):
    """Time derivatives of geodetic position (thesis (2.7)).

    Attributes:
        lat_radps: dl/dt [rad/s].
        lon_radps: dL/dt [rad/s].
        alt_mps: dh/dt [m/s].
    """

    lat_radps: jax.Array
    lon_radps: jax.Array
    alt_mps: jax.Array


class NorthEastScale(NamedTuple):
    """Metres per radian of latitude and of longitude at a point (thesis (4.6)).

    Attributes:
        north_m_per_rad: R_N + h [m/rad].
        east_m_per_rad: (R_E + h) cos l [m/rad].
    """

    north_m_per_rad: jax.Array
    east_m_per_rad: jax.Array


class NorthEastOffset(NamedTuple):
    """Horizontal offset of one point from another, in metres (thesis (4.5)-(4.6)).

    Attributes:
        north_m: northward offset [m].
        east_m: eastward offset [m].
    """

    north_m: jax.Array
    east_m: jax.Array


# --- helpers ------------------------------------------------------------------


def _check_vector3(name: str, x) -> jax.Array:
    shape = jnp.shape(x)
    if len(shape) == 0 or shape[-1] != 3:
        raise ValueError(f"{name} must have a last axis of length 3 (a 3-vector); got shape {shape}")
    return _f64(x)


def _check_flag(name: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a Python bool (static option); got {value!r}")
    return bool(value)


def _radii(lat_rad, first_order: bool):
    if first_order:
        return meridian_radius_first_order_m(lat_rad), prime_vertical_radius_first_order_m(lat_rad)
    return meridian_radius_m(lat_rad), prime_vertical_radius_m(lat_rad)


# --- radii of curvature ------------------------------------------------------


def meridian_radius_m(lat_rad) -> jax.Array:
    """Meridian (north–south) radius of curvature R_N = M, exact.

    M(l) = a (1 − e²) / (1 − e² sin² l)^{3/2}

    (Titterton & Weston, *Strapdown Inertial Navigation Technology*, 2nd ed.,
    §3.7; Groves, *Principles of GNSS, Inertial, and Multisensor Integrated
    Navigation Systems*, 2nd ed., §2.4.) This is the thesis'
    r_N less the height.

    Args:
        lat_rad: geodetic latitude l [rad].

    Returns:
        M [m]: a(1 − e²) = 6335439.327 m at the equator, a²/b at the poles.
    """
    s = jnp.sin(_f64(lat_rad))
    w2 = 1.0 - E2 * s * s
    return A_M * (1.0 - E2) / (w2 * jnp.sqrt(w2))


def prime_vertical_radius_m(lat_rad) -> jax.Array:
    """Prime-vertical (east–west) radius of curvature R_E = N, exact.

    N(l) = a / (1 − e² sin² l)^{1/2}

    (Titterton & Weston 2nd ed. §3.7; Groves 2nd ed. §2.4.)
    This is the thesis' r_E less the height.

    Args:
        lat_rad: geodetic latitude l [rad].

    Returns:
        N [m]: a at the equator, a²/b at the poles.
    """
    s = jnp.sin(_f64(lat_rad))
    return A_M / jnp.sqrt(1.0 - E2 * s * s)


def meridian_radius_first_order_m(lat_rad) -> jax.Array:
    """Meridian radius of curvature to first order in the flattening (thesis (4.6)).

    R_N ≈ R0 (1 − 2e + 3e sin² l),  R0 = a, e = f (the flattening)

    The thesis' form (after Britting, *Inertial Navigation Systems Analysis*,
    and Titterton & Weston §3.7), the first-order Taylor expansion of
    :func:`meridian_radius_m` in f (using e² = 2f − f²). Its error is
    O(f² a): at most 72 m (at the equator, where it is −f²a).

    Args:
        lat_rad: geodetic latitude l [rad].

    Returns:
        R_N (first order) [m].
    """
    s = jnp.sin(_f64(lat_rad))
    return A_M * (1.0 - 2.0 * FLATTENING + 3.0 * FLATTENING * s * s)


def prime_vertical_radius_first_order_m(lat_rad) -> jax.Array:
    """Prime-vertical radius of curvature to first order in the flattening (thesis (4.6)).

    R_E ≈ R0 (1 + e sin² l),  R0 = a, e = f (the flattening)

    First-order Taylor expansion of :func:`prime_vertical_radius_m` in f
    (Britting; Titterton & Weston §3.7). Error O(f² a), at most 72 m.

    Args:
        lat_rad: geodetic latitude l [rad].

    Returns:
        R_E (first order) [m].
    """
    s = jnp.sin(_f64(lat_rad))
    return A_M * (1.0 + FLATTENING * s * s)


# --- gravity -------------------------------------------------------------------


def normal_gravity_ellipsoid_mps2(lat_rad) -> jax.Array:
    """Normal gravity on the ellipsoid surface, Somigliana's closed formula.

    γ(l) = γe (1 + k sin² l) / (1 − e² sin² l)^{1/2},  k = bγp / (aγe) − 1

    (NIMA TR8350.2 3rd ed., eq. (4-1).) Normal gravity is gravitation plus the
    centrifugal acceleration of the earth's rotation (the thesis' plumb-bob
    gravity, thesis §2.1.3 (2.5)); on the ellipsoid it points along the
    ellipsoid normal, i.e. straight down in NED.

    Args:
        lat_rad: geodetic latitude l [rad].

    Returns:
        γ [m/s²]: γe = 9.7803253359 at the equator, γp = 9.8321849378 at the poles.
    """
    s2 = jnp.sin(_f64(lat_rad)) ** 2
    return GAMMA_E_MPS2 * (1.0 + K_SOMIGLIANA * s2) / jnp.sqrt(1.0 - E2 * s2)


def normal_gravity_mps2(lat_rad, alt_m) -> jax.Array:
    """Magnitude of normal gravity at height h, second-order free-air series.

    γ_h = γ(l) [1 − (2/a)(1 + f + m − 2f sin² l) h + (3/a²) h²],  m = ω²a²b/GM

    (NIMA TR8350.2 3rd ed., eq. (4-3); the same series is Groves 2nd ed.
    eq. (2.140), down component.) γ(l) is :func:`normal_gravity_ellipsoid_mps2`.
    At the surface the vertical gradient is ≈ −3.086e-6 s⁻² (the free-air
    gradient). Against the exact normal field of the WGS-84 level ellipsoid
    (its closed form in ellipsoidal-harmonic coordinates, TR8350.2 chapter 4)
    the series is good to about 1e-7 m/s² at 1 km
    and 1.5e-6 m/s² at 20 km; it is meant for aircraft heights, not orbits.

    Args:
        lat_rad: geodetic latitude l [rad].
        alt_m: height h above the ellipsoid [m].

    Returns:
        γ_h [m/s²].
    """
    lat = _f64(lat_rad)
    h = _f64(alt_m)
    s2 = jnp.sin(lat) ** 2
    c1 = (2.0 / A_M) * (1.0 + FLATTENING + M_GRAV - 2.0 * FLATTENING * s2)
    return normal_gravity_ellipsoid_mps2(lat) * (1.0 - c1 * h + (3.0 / A_M**2) * h * h)


def _normal_gravity_ellipsoid_dlat(lat_rad) -> jax.Array:
    """dγ/dl of Somigliana's formula [m/s² per rad]."""
    s = jnp.sin(lat_rad)
    s2 = s * s
    w2 = 1.0 - E2 * s2
    dgamma_ds2 = GAMMA_E_MPS2 * (K_SOMIGLIANA * w2 + 0.5 * E2 * (1.0 + K_SOMIGLIANA * s2)) / (w2 * jnp.sqrt(w2))
    return dgamma_ds2 * jnp.sin(2.0 * lat_rad)


def gravity_ned_mps2(lat_rad, alt_m, *, north_component: bool = True) -> jax.Array:
    """Plumb-bob (normal) gravity vector in NED: gravitation plus centripetal term.

    g_pb = (g_N, 0, γ_h),
    g_N = −[γ'(l) (h − c₁h²/2) + γ(l) (2f/a) sin 2l · h²] / (M + h)
        ≈ −8.15e-9 · h · sin 2l  [m/s², h in m],
    c₁ = (2/a)(1 + f + m − 2f sin² l),  γ' = dγ/dl

    This is the g_pb of thesis §2.1.3 (2.5)/(2.6): the gravitational
    acceleration together with −W_e × (W_e × r), modelled by the WGS-84 normal
    gravity field. The down component γ_h is :func:`normal_gravity_mps2`
    (TR8350.2 eq. (4-3)); γ(l) is :func:`normal_gravity_ellipsoid_mps2`.

    On the ellipsoid the normal field lies exactly along the ellipsoid normal.
    Above it the normal plumb line curves, tilting gravity towards the equator
    relative to the geodetic vertical. g_N is the north component that makes
    the field curl-free given its down component: in the orthogonal
    coordinates (l, h) of the geodetic normals, ∂((M + h) g_N)/∂h = ∂g_up/∂l
    with g_up = −γ_h and g_N = 0 at h = 0; integrating the series (4-3) to
    O(h²) gives the formula above. Its leading term −(h/M) dγ/dl is the
    −8.08e-9 h sin 2l of Groves 2nd ed. eq. (2.140) (there with a rounded
    coefficient), i.e. the normal plumb-line curvature of about 0.17″ per
    km of height given in Heiskanen & Moritz, *Physical Geodesy*. Against the
    exact normal field of the WGS-84 level ellipsoid it is good to 2e-5 of
    itself (3e-9 m/s²) at 20 km.

    Args:
        lat_rad: geodetic latitude l [rad].
        alt_m: height h above the ellipsoid [m].
        north_component: static option; ``False`` gives the pure down vector
            (0, 0, γ_h), i.e. gravity taken along the geodetic vertical.

    Returns:
        (..., 3) gravity vector in NED [m/s²].
    """
    north_component = _check_flag("north_component", north_component)
    lat = _f64(lat_rad)
    h = _f64(alt_m)
    g_down = normal_gravity_mps2(lat, h)
    if north_component:
        s2 = jnp.sin(lat) ** 2
        c1 = (2.0 / A_M) * (1.0 + FLATTENING + M_GRAV - 2.0 * FLATTENING * s2)
        gamma0 = normal_gravity_ellipsoid_mps2(lat)
        dgamma0_dlat = _normal_gravity_ellipsoid_dlat(lat)
        curvature_term = gamma0 * (2.0 * FLATTENING / A_M) * jnp.sin(2.0 * lat) * h * h
        integral = dgamma0_dlat * (h - 0.5 * c1 * h * h) + curvature_term
        g_north = -integral / (meridian_radius_m(lat) + h)
    else:
        g_north = jnp.zeros_like(g_down)
    g_north, g_down = jnp.broadcast_arrays(g_north, g_down)
    return jnp.stack([g_north, jnp.zeros_like(g_down), g_down], axis=-1)


# --- rotation rates ------------------------------------------------------------


def earth_rate_ned_radps(lat_rad) -> jax.Array:
    """Earth's rotation rate relative to inertial space, resolved in NED.

    ω_ie^n = W_e (cos l, 0, −sin l)

    (Thesis §2.1, (2.6); Titterton & Weston 2nd ed. §3.5.) W_e is
    :data:`OMEGA_E_RADPS`.

    Args:
        lat_rad: geodetic latitude l [rad].

    Returns:
        (..., 3) rate in NED [rad/s].
    """
    lat = _f64(lat_rad)
    return OMEGA_E_RADPS * jnp.stack([jnp.cos(lat), jnp.zeros_like(lat), -jnp.sin(lat)], axis=-1)


def transport_rate_ned_radps(lat_rad, alt_m, vel_ned_mps, *, first_order: bool = False) -> jax.Array:
    """Transport rate ω_EL: the turn rate of the NED frame relative to the earth.

    ω_EL = ( v_E / (R_E + h),  −v_N / (R_N + h),  −v_E tan l / (R_E + h) )

    (Thesis (3.8); Titterton & Weston 2nd ed. §3.5.) It is singular at
    the poles (tan l), as is every NED mechanisation.

    Args:
        lat_rad: geodetic latitude l [rad].
        alt_m: height h [m].
        vel_ned_mps: (..., 3) velocity relative to the earth in NED, (v_N, v_E, v_D) [m/s].
        first_order: static option; ``True`` uses the thesis' first-order radii
            (:func:`meridian_radius_first_order_m`, :func:`prime_vertical_radius_first_order_m`).

    Returns:
        (..., 3) transport rate in NED [rad/s].
    """
    first_order = _check_flag("first_order", first_order)
    vel = _check_vector3("vel_ned_mps", vel_ned_mps)
    lat = _f64(lat_rad)
    h = _f64(alt_m)
    r_n, r_e = _radii(lat, first_order)
    v_n, v_e = vel[..., 0], vel[..., 1]
    rate_e = v_e / (r_e + h)
    w = jnp.broadcast_arrays(rate_e, -v_n / (r_n + h), -rate_e * jnp.tan(lat))
    return jnp.stack(w, axis=-1)


def position_rates(lat_rad, alt_m, vel_ned_mps, *, first_order: bool = False) -> PositionRates:
    """Geodetic position derivatives from NED velocity (thesis (2.7)).

    dl/dt = v_N / (R_N + h),  dL/dt = v_E / ((R_E + h) cos l),  dh/dt = −v_D

    (Thesis (2.7); Titterton & Weston 2nd ed. §3.5.) dL/dt is
    singular at the poles.

    Args:
        lat_rad: geodetic latitude l [rad].
        alt_m: height h [m].
        vel_ned_mps: (..., 3) velocity relative to the earth in NED [m/s].
        first_order: static option; ``True`` uses the thesis' first-order radii.

    Returns:
        :class:`PositionRates` (lat_radps, lon_radps, alt_mps).
    """
    first_order = _check_flag("first_order", first_order)
    vel = _check_vector3("vel_ned_mps", vel_ned_mps)
    lat = _f64(lat_rad)
    h = _f64(alt_m)
    r_n, r_e = _radii(lat, first_order)
    lat_dot = vel[..., 0] / (r_n + h)
    lon_dot = vel[..., 1] / ((r_e + h) * jnp.cos(lat))
    alt_dot = -vel[..., 2]
    return PositionRates(*jnp.broadcast_arrays(lat_dot, lon_dot, alt_dot))


# --- ECEF <-> geodetic -------------------------------------------------------------


def geodetic_to_ecef(lat_rad, lon_rad, alt_m) -> jax.Array:
    """ECEF position of a geodetic point.

    x = (N + h) cos l cos L,  y = (N + h) cos l sin L,  z = (N (1 − e²) + h) sin l

    (Titterton & Weston 2nd ed. §3.7; Groves 2nd ed. §2.4;
    N = :func:`prime_vertical_radius_m`.)

    Args:
        lat_rad: geodetic latitude l [rad].
        lon_rad: longitude L [rad].
        alt_m: height h above the ellipsoid [m].

    Returns:
        (..., 3) ECEF position [m].
    """
    lat = _f64(lat_rad)
    lon = _f64(lon_rad)
    h = _f64(alt_m)
    s = jnp.sin(lat)
    c = jnp.cos(lat)
    n = A_M / jnp.sqrt(1.0 - E2 * s * s)
    nh = n + h
    r = jnp.broadcast_arrays(nh * c * jnp.cos(lon), nh * c * jnp.sin(lon), (n * (1.0 - E2) + h) * s)
    return jnp.stack(r, axis=-1)


_BOWRING_ITERATIONS = 4


def ecef_to_geodetic(r_ecef_m) -> Geodetic:
    """Geodetic latitude, longitude and height of an ECEF position.

    Bowring's iteration on the reduced (parametric) latitude β, run a fixed
    number of times (Bowring, "Transformation from spatial to geographical
    coordinates", Survey Review 23 (181), 1976):

        tan l = (z + e'² b sin³β) / (p − e² a cos³β),   tan β = (1 − f) tan l,

    with p = √(x² + y²) and the start β₀ = atan2(z, (1 − f) p). The map
    converges cubically; two passes already reach float64 round-off from −1 km
    to 1000 km, and :data:`_BOWRING_ITERATIONS` = 4 leaves margin. The height
    is the distance from the foot point on the ellipsoid (a cos β, b sin β),
    projected on the normal:

        h = (p − a cos β) cos l + (z − b sin β) sin l,

    which has no singularity at the poles or the equator. Inside the loop sin β
    and cos β come from normalising the atan2 arguments (no trigonometric
    calls); the final l and β are taken through atan2, sin and cos, which keeps
    h about one rounding more accurate. L = atan2(y, x) in (−π, π].

    Accuracy: float64 itself limits what is possible here. One ulp of an ECEF
    coordinate near the earth's surface is 0.93e-9 m, and one ulp of a
    latitude above 57° is 2.2e-16 rad = 1.4e-9 m of northing. The result is
    within about 1.6e-9 m (north, east and up) of the exact geodetic
    coordinates of the given float64 point; a geodetic → ECEF → geodetic round
    trip, which adds the rounding of :func:`geodetic_to_ecef`, returns to
    within about 3e-9 m.

    Gradients are finite everywhere except the earth's centre. On the polar
    axis (x = y = 0) longitude is returned as 0, and the derivatives with
    respect to x and y (which do not exist there: l has a corner) are
    returned as zero rather than NaN.

    Args:
        r_ecef_m: (..., 3) ECEF position [m].

    Returns:
        :class:`Geodetic` (lat_rad, lon_rad, alt_m).
    """
    r = _check_vector3("r_ecef_m", r_ecef_m)
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    p2 = x * x + y * y
    on_axis = p2 == 0.0
    p = jnp.where(on_axis, 0.0, jnp.sqrt(jnp.where(on_axis, 1.0, p2)))
    lon = jnp.arctan2(jnp.where(on_axis, 0.0, y), jnp.where(on_axis, 1.0, x))
    lon = jnp.where(lon == -jnp.pi, jnp.pi, lon)  # atan2 gives -pi for y = -0 (or tiny y < 0)

    # reduced latitude: start from the point's own direction, scaled by (1 - f)
    num = z
    den = (1.0 - FLATTENING) * p
    inv = 1.0 / jnp.hypot(num, den)
    sin_b, cos_b = num * inv, den * inv
    for _ in range(_BOWRING_ITERATIONS):
        num = z + (EP2 * B_M) * sin_b**3
        den = p - (E2 * A_M) * cos_b**3
        t_num = (1.0 - FLATTENING) * num
        inv = 1.0 / jnp.hypot(t_num, den)
        sin_b, cos_b = t_num * inv, den * inv
    lat = jnp.arctan2(num, den)
    sin_l, cos_l = jnp.sin(lat), jnp.cos(lat)
    beta = jnp.arctan2((1.0 - FLATTENING) * sin_l, cos_l)
    alt = (p - A_M * jnp.cos(beta)) * cos_l + (z - B_M * jnp.sin(beta)) * sin_l
    return Geodetic(lat, lon, alt)


def C_en(lat_rad, lon_rad) -> jax.Array:
    """Rotation matrix from ECEF to NED at a geodetic point: v_ned = C_en @ v_ecef.

              ⎡ −sin l cos L   −sin l sin L    cos l ⎤
    C_en =    ⎢ −sin L          cos L          0     ⎥
              ⎣ −cos l cos L   −cos l sin L   −sin l ⎦

    (Titterton & Weston 2nd ed. §3.5; Groves 2nd ed. §2.4.) Its rows are the
    north, east and down unit vectors in ECEF; down is minus the ellipsoid
    normal. C_ne = C_en.T.

    Args:
        lat_rad: geodetic latitude l [rad].
        lon_rad: longitude L [rad].

    Returns:
        (..., 3, 3) rotation matrix.
    """
    lat, lon = jnp.broadcast_arrays(_f64(lat_rad), _f64(lon_rad))
    sl, cl = jnp.sin(lat), jnp.cos(lat)
    sL, cL = jnp.sin(lon), jnp.cos(lon)
    zero = jnp.zeros_like(lat)
    rows = (
        jnp.stack([-sl * cL, -sl * sL, cl], axis=-1),
        jnp.stack([-sL, cL, zero], axis=-1),
        jnp.stack([-cl * cL, -cl * sL, -sl], axis=-1),
    )
    return jnp.stack(rows, axis=-2)


# --- local metre scaling (guidance) ---------------------------------------------


def north_east_m_per_rad(lat_rad, alt_m, *, first_order: bool = False) -> NorthEastScale:
    """Metres per radian of latitude and of longitude at a point (thesis (4.6)).

    north = R_N + h,  east = (R_E + h) cos l

    The thesis' guidance scales latitude and longitude differences into metres
    with the first-order radii R0(1 − 2e + 3e sin² l) and R0(1 + e sin² l);
    jaxnav uses the exact WGS-84 radii by default and keeps the thesis' form
    as ``first_order=True``.

    Args:
        lat_rad: geodetic latitude l [rad].
        alt_m: height h [m].
        first_order: static option; ``True`` uses the thesis' first-order radii.

    Returns:
        :class:`NorthEastScale` (north_m_per_rad, east_m_per_rad).
    """
    first_order = _check_flag("first_order", first_order)
    lat = _f64(lat_rad)
    h = _f64(alt_m)
    r_n, r_e = _radii(lat, first_order)
    return NorthEastScale(*jnp.broadcast_arrays(r_n + h, (r_e + h) * jnp.cos(lat)))


def wrap_angle_rad(angle_rad) -> jax.Array:
    """Wrap an angle into (−π, π]: π − ((π − x) mod 2π).

    Args:
        angle_rad: angle [rad].

    Returns:
        the equivalent angle in (−π, π] [rad].
    """
    x = _f64(angle_rad)
    return jnp.pi - jnp.mod(jnp.pi - x, 2.0 * jnp.pi)


def delta_north_east_m(lat0_rad, lon0_rad, lat1_rad, lon1_rad, alt_m, *, first_order: bool = False) -> NorthEastOffset:
    """North and east metre offsets of point 1 from point 0 (thesis (4.5)-(4.6)).

    Δn = (l1 − l0) (R_N + h),  Δe = wrap(L1 − L0) (R_E + h) cos l0

    with the scaling of :func:`north_east_m_per_rad` taken at point 0 (the
    aircraft's current position in the thesis' guidance) and the longitude
    difference wrapped into (−π, π] (:func:`wrap_angle_rad`), so a waypoint
    across the antimeridian lies the short way round. This is a local flat
    approximation: for offsets d it differs from the exact NED projection by
    O(d²/R) (about 0.1 m at 1 km).

    Args:
        lat0_rad, lon0_rad: latitude and longitude of the reference point [rad].
        lat1_rad, lon1_rad: latitude and longitude of the other point [rad].
        alt_m: height h used in the scaling [m].
        first_order: static option; ``True`` uses the thesis' first-order radii.

    Returns:
        :class:`NorthEastOffset` (north_m, east_m).
    """
    scale = north_east_m_per_rad(lat0_rad, alt_m, first_order=first_order)
    d_lat = _f64(lat1_rad) - _f64(lat0_rad)
    d_lon = wrap_angle_rad(_f64(lon1_rad) - _f64(lon0_rad))
    return NorthEastOffset(*jnp.broadcast_arrays(d_lat * scale.north_m_per_rad, d_lon * scale.east_m_per_rad))
