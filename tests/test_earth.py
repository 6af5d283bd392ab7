"""Tests of the WGS-84 earth model (jaxnav.math.earth).

References used here, independent of the code under test:
* NIMA TR8350.2, 3rd ed. (2000), Tables 3.3 and 3.4 (published derived
  constants: b, e², e'², m, polar radius of curvature a²/b = 6399593.6258 m,
  meridian radius at the equator 6335439.327 m, γe, γp);
* the International Gravity Formula 1980 series (GRS80), good to ~1e-6 m/s²;
* the exact normal gravity field of the level ellipsoid in ellipsoidal-harmonic
  coordinates (Heiskanen & Moritz, Physical Geodesy, ch. 2; TR8350.2
  ch. 4), written out below in numpy;
* plane geometry of the meridian ellipse (radii of curvature from its
  parametric form);
* extended-precision (long double) evaluation, finite differences, frame
  kinematics and hand-derived cases.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxnav.math import earth

A = 6378137.0
F = 1.0 / 298.257223563
GM = 3.986004418e14
OMEGA = 7.292115e-5
B = A * (1.0 - F)
E2 = F * (2.0 - F)

# published check values, NIMA TR8350.2 3rd ed. Tables 3.3 / 3.4
B_PUBLISHED = 6356752.3142
E2_PUBLISHED = 6.69437999014e-3
EP2_PUBLISHED = 6.73949674228e-3
M_PUBLISHED = 0.00344978650684
POLAR_RADIUS_OF_CURVATURE = 6399593.6258  # c = a²/b
MERIDIAN_RADIUS_EQUATOR = 6335439.327  # M(0) = a(1 - e²)
GAMMA_E = 9.7803253359
GAMMA_P = 9.8321849378

DEG = math.pi / 180.0


# --- independent references ---------------------------------------------------------


def exact_normal_gravity_ned(lat_rad, alt_m):
    """Exact normal gravity (north, down) of the WGS-84 level ellipsoid, numpy.

    Closed form in ellipsoidal-harmonic coordinates (u, β): with linear
    eccentricity E, w = √((u² + E² sin²β)/(u² + E²)),
    q(u) = ½[(1 + 3u²/E²) atan(E/u) − 3u/E], q0 = q(b),
    q'(u) = 3(1 + u²/E²)(1 − (u/E) atan(E/u)) − 1,
    γ_u = −(1/w)[GM/(u² + E²) + ω²a²E/(u² + E²) (q'/q0)(½ sin²β − 1/6) − ω²u cos²β],
    γ_β = −(1/w)[−ω²a²/√(u² + E²) (q/q0) + ω²√(u² + E²)] sinβ cosβ
    (Heiskanen & Moritz, Physical Geodesy, ch. 2). The vector is resolved on the geodetic north and
    down directions.
    """
    lat = np.asarray(lat_rad, dtype=np.float64)
    h = np.asarray(alt_m, dtype=np.float64)
    lin_e = math.sqrt(A * A - B * B)
    n = A / np.sqrt(1.0 - E2 * np.sin(lat) ** 2)
    p = (n + h) * np.cos(lat)
    z = (n * (1.0 - E2) + h) * np.sin(lat)
    r2 = p * p + z * z
    u = np.sqrt(0.5 * (r2 - lin_e**2) * (1.0 + np.sqrt(1.0 + 4.0 * lin_e**2 * z * z / (r2 - lin_e**2) ** 2)))
    beta = np.arctan2(z * np.sqrt(u * u + lin_e**2), u * p)

    def q(uu):
        return 0.5 * ((1.0 + 3.0 * uu * uu / lin_e**2) * np.arctan(lin_e / uu) - 3.0 * uu / lin_e)

    q0 = q(B)
    qp = 3.0 * (1.0 + u * u / lin_e**2) * (1.0 - u / lin_e * np.arctan(lin_e / u)) - 1.0
    su = np.sqrt(u * u + lin_e**2)
    w = np.sqrt((u * u + lin_e**2 * np.sin(beta) ** 2) / (u * u + lin_e**2))
    g_u = -(1.0 / w) * (
        GM / (u * u + lin_e**2)
        + OMEGA**2 * A * A * lin_e / (u * u + lin_e**2) * qp / q0 * (0.5 * np.sin(beta) ** 2 - 1.0 / 6.0)
        - OMEGA**2 * u * np.cos(beta) ** 2
    )
    g_b = -(1.0 / w) * (-(OMEGA**2) * A * A / su * q(u) / q0 + OMEGA**2 * su) * np.sin(beta) * np.cos(beta)
    # unit vectors of u and beta in the meridian plane (p, z): r = (su cos beta, u sin beta)
    e_u = np.stack([u / su * np.cos(beta), np.sin(beta)])
    e_u = e_u / np.linalg.norm(e_u, axis=0)
    e_b = np.stack([-su * np.sin(beta), u * np.cos(beta)])
    e_b = e_b / np.linalg.norm(e_b, axis=0)
    g = g_u * e_u + g_b * e_b
    up = np.stack([np.cos(lat), np.sin(lat)])
    north = np.stack([-np.sin(lat), np.cos(lat)])
    return np.sum(g * north, axis=0), -np.sum(g * up, axis=0)


def somigliana_original_form(lat_rad):
    """Somigliana's formula in its original form (a γe cos² + b γp sin²)/√(a² cos² + b² sin²)."""
    c2 = np.cos(lat_rad) ** 2
    s2 = np.sin(lat_rad) ** 2
    return (A * GAMMA_E * c2 + B * GAMMA_P * s2) / np.sqrt(A * A * c2 + B * B * s2)


def radii_from_ellipse_geometry(lat_rad):
    """M and N from the meridian ellipse (a cos β, b sin β), β the reduced latitude.

    M is the inverse curvature |x'z'' − z'x''|⁻¹ (x'² + z'²)^{3/2}; N is the length
    of the normal from the surface point to the polar axis, p / cos l.
    """
    beta = np.arctan2(B * np.sin(lat_rad), A * np.cos(lat_rad))
    m = (A * A * np.sin(beta) ** 2 + B * B * np.cos(beta) ** 2) ** 1.5 / (A * B)
    n = A * np.cos(beta) / np.cos(lat_rad)
    return m, n


def enu_error_m(lat_true, lon_true, alt_true, lat, lon, alt):
    """North, east, up position differences in metres between two geodetic points (numpy)."""
    s2 = np.sin(lat_true) ** 2
    n = A / np.sqrt(1.0 - E2 * s2)
    m = A * (1.0 - E2) / (1.0 - E2 * s2) ** 1.5
    d_lon = np.angle(np.exp(1j * (np.asarray(lon, np.float64) - lon_true)))
    return (
        np.abs(np.asarray(lat, np.float64) - lat_true) * (m + alt_true),
        np.abs(d_lon) * (n + alt_true) * np.cos(lat_true),
        np.abs(np.asarray(alt, np.float64) - alt_true),
    )


# --- jitted kernels reused across tests (one compilation each) ------------------------

_to_ecef = jax.jit(earth.geodetic_to_ecef)
_to_geodetic = jax.jit(earth.ecef_to_geodetic)


@jax.jit
def _round_trip(lat, lon, alt):
    return earth.ecef_to_geodetic(earth.geodetic_to_ecef(lat, lon, alt))


_jac_forward = jax.jit(jax.jacfwd(lambda g: earth.geodetic_to_ecef(g[0], g[1], g[2])))
_jac_inverse = jax.jit(jax.jacrev(lambda r: jnp.stack(earth.ecef_to_geodetic(r))))


# --- constants ------------------------------------------------------------------------


def test_derived_constants_match_tr8350_tables():
    assert earth.A_M == A
    assert earth.FLATTENING == F
    assert earth.B_M == pytest.approx(B_PUBLISHED, abs=1e-4)
    assert earth.E2 == pytest.approx(E2_PUBLISHED, abs=1e-14)
    assert earth.EP2 == pytest.approx(EP2_PUBLISHED, abs=1e-14)
    assert earth.M_GRAV == pytest.approx(M_PUBLISHED, abs=1e-14)
    assert earth.A_M**2 / earth.B_M == pytest.approx(POLAR_RADIUS_OF_CURVATURE, abs=1e-4)
    assert earth.OMEGA_E_RADPS == OMEGA
    assert earth.GM_M3PS2 == GM


# --- gravity --------------------------------------------------------------------------


def test_normal_gravity_at_equator_and_poles_equals_published_values():
    lat = jnp.array([0.0, math.pi / 2, -math.pi / 2])
    g = np.asarray(earth.normal_gravity_ellipsoid_mps2(lat))
    np.testing.assert_allclose(g, [GAMMA_E, GAMMA_P, GAMMA_P], rtol=0, atol=2e-10)


def test_normal_gravity_matches_original_somigliana_form_and_igf80_series():
    lat = np.linspace(-90.0, 90.0, 37) * DEG
    g = np.asarray(earth.normal_gravity_ellipsoid_mps2(lat))
    np.testing.assert_allclose(g, somigliana_original_form(lat), rtol=1e-14, atol=0)
    # International Gravity Formula 1980 (GRS80), series form accurate to ~1e-6 m/s²;
    # its γe differs from WGS-84's by 1.4e-6 m/s².
    igf80 = 9.780327 * (1.0 + 0.0053024 * np.sin(lat) ** 2 - 0.0000058 * np.sin(2.0 * lat) ** 2)
    np.testing.assert_allclose(g, igf80, rtol=0, atol=3e-6)
    g45 = float(earth.normal_gravity_ellipsoid_mps2(45.0 * DEG))
    assert g45 == pytest.approx(float(somigliana_original_form(45.0 * DEG)), abs=1e-12)


def test_somigliana_equals_exact_normal_field_on_the_ellipsoid():
    lat = np.linspace(-90.0, 90.0, 73) * DEG
    north_exact, down_exact = exact_normal_gravity_ned(lat, np.zeros_like(lat))
    np.testing.assert_allclose(np.asarray(earth.normal_gravity_ellipsoid_mps2(lat)), down_exact, rtol=0, atol=1e-9)
    g = np.asarray(earth.gravity_ned_mps2(lat, 0.0))
    np.testing.assert_allclose(g[:, 0], north_exact, rtol=0, atol=1e-12)  # normal field is along the normal
    np.testing.assert_array_equal(g[:, 1], 0.0)


@pytest.mark.parametrize("alt_m, down_tol", [(1e3, 2e-7), (1e4, 1e-6), (2e4, 2e-6)])
def test_gravity_at_height_matches_exact_normal_field(alt_m, down_tol):
    lat = np.linspace(-90.0, 90.0, 37) * DEG
    north_exact, down_exact = exact_normal_gravity_ned(lat, np.full_like(lat, alt_m))
    g = np.asarray(earth.gravity_ned_mps2(lat, alt_m))
    np.testing.assert_allclose(g[:, 2], down_exact, rtol=0, atol=down_tol)
    # north component (plumb-line curvature): good to 1e-4 of its ~1e-4 m/s² size
    np.testing.assert_allclose(g[:, 0], north_exact, rtol=0, atol=1e-4 * 8.2e-9 * alt_m)
    # and the north component is what Groves (2.140) quotes, -8.08e-9 h sin 2l, to 1 %
    np.testing.assert_allclose(g[:, 0], -8.08e-9 * alt_m * np.sin(2.0 * lat), rtol=0, atol=0.01 * 8.08e-9 * alt_m)


def test_gravity_without_north_component_is_along_the_normal():
    g = np.asarray(earth.gravity_ned_mps2(40.0 * DEG, 5000.0, north_component=False))
    assert g[0] == 0.0 and g[1] == 0.0
    assert g[2] == pytest.approx(float(earth.normal_gravity_mps2(40.0 * DEG, 5000.0)), abs=0)


def test_gravity_altitude_gradient_matches_finite_difference_and_free_air_gradient():
    lat = 45.0 * DEG
    dgdh = jax.grad(lambda h: earth.gravity_ned_mps2(lat, h)[2])
    grad0 = float(dgdh(0.0))
    step = 10.0
    fd = float((earth.gravity_ned_mps2(lat, step)[2] - earth.gravity_ned_mps2(lat, -step)[2]) / (2.0 * step))
    assert grad0 == pytest.approx(fd, rel=1e-7)
    # free-air gradient, 0.3086 mGal/m = 3.086e-6 s^-2 (conventional mean value)
    assert grad0 == pytest.approx(-3.086e-6, rel=1e-3)
    # against the exact normal field's vertical gradient (central difference, 100 m)
    _, dn_plus = exact_normal_gravity_ned(lat, 100.0)
    _, dn_minus = exact_normal_gravity_ned(lat, -100.0)
    assert grad0 == pytest.approx(float((dn_plus - dn_minus) / 200.0), rel=1e-4)


def test_gravity_latitude_gradient_matches_finite_difference():
    def g_vec(lat):
        return earth.gravity_ned_mps2(lat, 8000.0)

    lat0 = 37.0 * DEG
    jac = np.asarray(jax.jacfwd(g_vec)(lat0))
    step = 1e-5
    fd = (np.asarray(g_vec(lat0 + step)) - np.asarray(g_vec(lat0 - step))) / (2.0 * step)
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-14)


# --- radii of curvature ---------------------------------------------------------------


def test_radii_at_equator_and_poles_equal_published_values():
    lat = jnp.array([0.0, math.pi / 2, -math.pi / 2])
    m = np.asarray(earth.meridian_radius_m(lat))
    n = np.asarray(earth.prime_vertical_radius_m(lat))
    assert m[0] == pytest.approx(MERIDIAN_RADIUS_EQUATOR, abs=1e-3)
    assert n[0] == A
    np.testing.assert_allclose(m[1:], POLAR_RADIUS_OF_CURVATURE, rtol=0, atol=1e-4)
    np.testing.assert_allclose(n[1:], POLAR_RADIUS_OF_CURVATURE, rtol=0, atol=1e-4)


def test_radii_match_meridian_ellipse_geometry():
    lat = np.linspace(-89.0, 89.0, 179) * DEG
    lat = lat[lat != 0.0]
    m_ref, n_ref = radii_from_ellipse_geometry(lat)
    np.testing.assert_allclose(np.asarray(earth.meridian_radius_m(lat)), m_ref, rtol=1e-13)
    np.testing.assert_allclose(np.asarray(earth.prime_vertical_radius_m(lat)), n_ref, rtol=1e-13)
    m45, n45 = radii_from_ellipse_geometry(np.array([45.0 * DEG]))
    assert float(earth.meridian_radius_m(45.0 * DEG)) == pytest.approx(float(m45[0]), rel=1e-14)
    assert float(earth.prime_vertical_radius_m(45.0 * DEG)) == pytest.approx(float(n45[0]), rel=1e-14)


def test_first_order_radii_are_within_flattening_squared_of_exact():
    lat = np.linspace(-90.0, 90.0, 181) * DEG
    bound = 1.5 * F**2 * A  # about 108 m; a first-order (O(f a), ~2e4 m) slip would fail
    dm = np.asarray(earth.meridian_radius_first_order_m(lat) - earth.meridian_radius_m(lat))
    dn = np.asarray(earth.prime_vertical_radius_first_order_m(lat) - earth.prime_vertical_radius_m(lat))
    assert np.max(np.abs(dm)) < bound
    assert np.max(np.abs(dn)) < bound
    # at the equator both are exact to first order: R0(1 - 2f) vs a(1 - e²) = a(1 - 2f + f²)
    assert float(dm[90]) == pytest.approx(-(F**2) * A, rel=1e-9)
    assert float(dn[90]) == 0.0


# --- ECEF <-> geodetic ----------------------------------------------------------------


def test_geodetic_to_ecef_of_known_points():
    np.testing.assert_allclose(np.asarray(_to_ecef(0.0, 0.0, 0.0)), [A, 0.0, 0.0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(_to_ecef(0.0, math.pi / 2, 1000.0)), [0.0, A + 1000.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(np.asarray(_to_ecef(0.0, math.pi, 0.0)), [-A, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(np.asarray(_to_ecef(math.pi / 2, 0.3, 0.0)), [0.0, 0.0, B_PUBLISHED], atol=1e-3)
    np.testing.assert_allclose(np.asarray(_to_ecef(-math.pi / 2, 0.0, 500.0)), [0.0, 0.0, -B - 500.0], atol=1e-9)


def test_ecef_to_geodetic_of_known_points():
    cases = [
        ([A + 100.0, 0.0, 0.0], (0.0, 0.0, 100.0)),
        ([0.0, -(A - 1000.0), 0.0], (0.0, -math.pi / 2, -1000.0)),
        ([0.0, 0.0, B + 20.0], (math.pi / 2, 0.0, 20.0)),
        ([0.0, 0.0, -B - 1e6], (-math.pi / 2, 0.0, 1e6)),
    ]
    for r, (lat, lon, alt) in cases:
        out = _to_geodetic(jnp.array(r))
        assert float(out.lat_rad) == pytest.approx(lat, abs=1e-15)
        assert float(out.lon_rad) == pytest.approx(lon, abs=1e-15)
        assert float(out.alt_m) == pytest.approx(alt, abs=2e-9)


def _grid():
    lat = np.concatenate(
        [
            np.linspace(-90.0, 90.0, 181) * DEG,
            [
                math.pi / 2,
                -math.pi / 2,
                math.pi / 2 - 1e-9,
                -math.pi / 2 + 1e-12,
                1e-12,
                -1e-15,
                89.9999 * DEG,
            ],
        ]
    )
    lon = np.array([-math.pi, -2.1, 0.0, 0.7, 1.9, math.pi - 1e-12])
    alt = np.array([-1000.0, 0.0, 1.0, 1e3, 1.2e4, 1e5, 4e5, 1e6])
    la, lo, al = np.meshgrid(lat, lon, alt, indexing="ij")
    return la.ravel(), lo.ravel(), al.ravel()


# float64 limits: one ulp of an ECEF coordinate near the surface is 0.93e-9 m and one
# ulp of a latitude above 57° is 1.4e-9 m of northing, so 1e-9 m is not representable
# everywhere; the bound below is about four ulps.
ROUND_TRIP_TOL_M = 4e-9


def test_geodetic_ecef_round_trip_on_grid_including_poles_and_high_altitude():
    lat, lon, alt = _grid()
    out = _round_trip(lat, lon, alt)
    en, ee, eu = enu_error_m(lat, lon, alt, *out)
    assert en.max() < ROUND_TRIP_TOL_M
    assert ee.max() < ROUND_TRIP_TOL_M
    assert eu.max() < ROUND_TRIP_TOL_M
    # and back to ECEF: the recovered point is the same point
    r0 = np.asarray(_to_ecef(lat, lon, alt))
    r1 = np.asarray(_to_ecef(*out))
    assert np.linalg.norm(r1 - r0, axis=-1).max() < ROUND_TRIP_TOL_M
    lon_out = np.asarray(out.lon_rad)
    assert np.all(lon_out > -math.pi) and np.all(lon_out <= math.pi)


@given(
    lat=st.floats(-math.pi / 2, math.pi / 2),
    lon=st.floats(-math.pi, math.pi),
    alt=st.floats(-1000.0, 1e6),
)
def test_geodetic_ecef_round_trip_property(lat, lon, alt):
    out = _round_trip(lat, lon, alt)
    errors = enu_error_m(lat, lon, alt, *out)
    assert max(float(np.max(e)) for e in errors) < ROUND_TRIP_TOL_M


@pytest.mark.skipif(np.finfo(np.longdouble).eps > 1e-18, reason="needs an extended-precision long double")
def test_ecef_to_geodetic_is_within_two_ulps_of_extended_precision_solution():
    lat, lon, alt = _grid()
    r = np.asarray(_to_ecef(lat, lon, alt))
    out = _to_geodetic(r)

    # reference: Bowring's iteration run to convergence in long double
    ld = np.longdouble
    a, f = ld(A), ld(1) / ld("298.257223563")
    b, e2 = a * (1 - f), f * (2 - f)
    ep2 = e2 / (1 - e2)
    x, y, z = (r[:, i].astype(ld) for i in range(3))
    p = np.sqrt(x * x + y * y)
    beta = np.arctan2(z, (1 - f) * p)
    for _ in range(10):
        lat_ref = np.arctan2(z + ep2 * b * np.sin(beta) ** 3, p - e2 * a * np.cos(beta) ** 3)
        beta = np.arctan2((1 - f) * np.sin(lat_ref), np.cos(lat_ref))
    s = np.sin(lat_ref)
    alt_ref = p * np.cos(lat_ref) + z * s - a * np.sqrt(1 - e2 * s * s)
    lon_ref = np.arctan2(y, x)

    d_lat = (np.asarray(out.lat_rad).astype(ld) - lat_ref).astype(np.float64)
    d_lon = (np.asarray(out.lon_rad).astype(ld) - lon_ref).astype(np.float64)
    d_alt = (np.asarray(out.alt_m).astype(ld) - alt_ref).astype(np.float64)
    s2 = np.sin(lat) ** 2
    n = A / np.sqrt(1.0 - E2 * s2)
    m = A * (1.0 - E2) / (1.0 - E2 * s2) ** 1.5
    two_ulps = 2.0 * np.spacing(8.0e6)  # 1.86e-9 m
    assert np.max(np.abs(d_lat) * (m + alt)) < two_ulps
    assert np.max(np.abs(np.angle(np.exp(1j * d_lon))) * (n + alt) * np.cos(lat)) < two_ulps
    assert np.max(np.abs(d_alt)) < two_ulps


@pytest.mark.parametrize(
    "lat_deg, alt_m",
    [(0.0, 0.0), (1e-7, 3000.0), (45.0, 1e5), (-63.0, -500.0), (89.9999, 1e3), (-89.99, 0.0)],
)
def test_ecef_to_geodetic_jacobian_is_inverse_of_forward_jacobian(lat_deg, alt_m):
    geo = jnp.array([lat_deg * DEG, 0.4, alt_m])
    r = _to_ecef(geo[0], geo[1], geo[2])
    j_fwd = np.asarray(_jac_forward(geo))
    j_inv = np.asarray(_jac_inverse(r))
    assert np.all(np.isfinite(j_inv))
    np.testing.assert_allclose(j_inv @ j_fwd, np.eye(3), rtol=0, atol=1e-7)


def test_ecef_to_geodetic_gradient_is_finite_on_the_polar_axis():
    r = jnp.array([0.0, 0.0, B + 1000.0])
    jac = np.asarray(_jac_inverse(r))
    assert np.all(np.isfinite(jac))
    assert jac[2, 2] == pytest.approx(1.0, abs=1e-12)  # d alt / d z
    assert jac[0, 2] == pytest.approx(0.0, abs=1e-18)  # d lat / d z


# --- C_en ----------------------------------------------------------------------------------


def test_C_en_is_a_proper_rotation():
    lat = np.linspace(-90.0, 90.0, 13) * DEG
    lon = np.linspace(-180.0, 180.0, 13) * DEG
    c = np.asarray(earth.C_en(lat, lon))
    assert c.shape == (13, 3, 3)
    np.testing.assert_allclose(c @ np.swapaxes(c, -1, -2), np.broadcast_to(np.eye(3), c.shape), atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(c), 1.0, atol=1e-14)


def test_C_en_maps_ellipsoid_normal_to_up_and_coordinate_lines_to_north_east():
    lat, lon, alt = 52.0 * DEG, -1.3, 300.0
    jac = np.asarray(_jac_forward(jnp.array([lat, lon, alt])))
    c = np.asarray(earth.C_en(lat, lon))
    d_lat, d_lon, d_alt = jac[:, 0], jac[:, 1], jac[:, 2]
    np.testing.assert_allclose(c @ d_alt, [0.0, 0.0, -1.0], atol=1e-15)  # up = -down
    np.testing.assert_allclose(c @ (d_lat / np.linalg.norm(d_lat)), [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(c @ (d_lon / np.linalg.norm(d_lon)), [0.0, 1.0, 0.0], atol=1e-15)
    # hand cases: at (0, 0) ECEF x is up; at the north pole ECEF z is up
    np.testing.assert_allclose(np.asarray(earth.C_en(0.0, 0.0)) @ [1.0, 0.0, 0.0], [0.0, 0.0, -1.0], atol=1e-16)
    np.testing.assert_allclose(np.asarray(earth.C_en(math.pi / 2, 0.0)) @ [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], atol=1e-16)


# --- earth and transport rates ---------------------------------------------------------


def test_earth_rate_has_wgs84_magnitude_and_points_along_the_polar_axis():
    lat = np.linspace(-90.0, 90.0, 19) * DEG
    lon = np.linspace(-170.0, 170.0, 19) * DEG
    w_ned = np.asarray(earth.earth_rate_ned_radps(lat))
    np.testing.assert_allclose(np.linalg.norm(w_ned, axis=-1), 7.292115e-5, rtol=1e-15)
    w_ecef = np.einsum("nji,nj->ni", np.asarray(earth.C_en(lat, lon)), w_ned)
    np.testing.assert_allclose(w_ecef, np.broadcast_to([0.0, 0.0, 7.292115e-5], w_ecef.shape), atol=1e-19)
    assert np.all(w_ned[:, 1] == 0.0)


def test_transport_rate_flying_east_along_equator_is_v_over_a_plus_h():
    v, h = 250.0, 9000.0
    w = np.asarray(earth.transport_rate_ned_radps(0.0, h, jnp.array([0.0, v, 0.0])))
    np.testing.assert_allclose(w, [v / (A + h), 0.0, 0.0], rtol=1e-15, atol=0)


def test_transport_rate_flying_north_is_minus_v_over_meridian_radius():
    v, h, lat = 200.0, 3000.0, 45.0 * DEG
    m_ref, _ = radii_from_ellipse_geometry(np.array([lat]))
    w = np.asarray(earth.transport_rate_ned_radps(lat, h, jnp.array([v, 0.0, -5.0])))
    np.testing.assert_allclose(w, [0.0, -v / (m_ref[0] + h), 0.0], rtol=1e-13, atol=1e-20)


def _skew(w):
    return jnp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


@pytest.mark.parametrize("first_order", [False, True])
def test_transport_rate_is_the_turn_rate_of_the_ned_frame(first_order):
    # d/dt C_en = -[w_en x] C_en along the motion given by position_rates (thesis (2.7))
    lat, lon, alt = 61.0 * DEG, 0.3, 2500.0
    vel = jnp.array([120.0, -230.0, 15.0])
    rates = earth.position_rates(lat, alt, vel, first_order=first_order)
    _, c_dot = jax.jvp(earth.C_en, (lat, lon), (rates.lat_radps, rates.lon_radps))
    w_en = earth.transport_rate_ned_radps(lat, alt, vel, first_order=first_order)
    np.testing.assert_allclose(np.asarray(c_dot), np.asarray(-_skew(w_en) @ earth.C_en(lat, lon)), atol=1e-19)


def test_position_rates_reproduce_ecef_velocity():
    # d/dt geodetic_to_ecef(l, L, h) = C_en^T v_ned
    lat, lon, alt = -33.0 * DEG, 2.5, 11000.0
    vel = jnp.array([-80.0, 310.0, -12.0])
    rates = earth.position_rates(lat, alt, vel)
    _, r_dot = jax.jvp(earth.geodetic_to_ecef, (lat, lon, alt), tuple(rates))
    np.testing.assert_allclose(np.asarray(r_dot), np.asarray(earth.C_en(lat, lon).T @ vel), rtol=1e-13, atol=1e-11)
    assert float(rates.alt_mps) == 12.0


# --- local metre scaling -------------------------------------------------------------


def test_north_east_scaling_at_equator_and_pole():
    s = earth.north_east_m_per_rad(0.0, 100.0)
    assert float(s.north_m_per_rad) == pytest.approx(MERIDIAN_RADIUS_EQUATOR + 100.0, abs=1e-3)
    assert float(s.east_m_per_rad) == A + 100.0
    s_pole = earth.north_east_m_per_rad(math.pi / 2, 0.0)
    assert float(s_pole.north_m_per_rad) == pytest.approx(POLAR_RADIUS_OF_CURVATURE, abs=1e-4)
    assert abs(float(s_pole.east_m_per_rad)) < 1e-9


def test_delta_north_east_matches_ned_projection_of_small_offsets():
    lat0, lon0, alt = 58.4 * DEG, 15.6 * DEG, 1500.0
    d_lat = np.array([1e-5, -1.3e-5, 0.0, 4e-6])
    d_lon = np.array([0.0, 2e-5, -1.7e-5, -9e-6])
    out = earth.delta_north_east_m(lat0, lon0, lat0 + d_lat, lon0 + d_lon, alt)
    r0 = np.asarray(earth.geodetic_to_ecef(lat0, lon0, alt))
    r1 = np.asarray(earth.geodetic_to_ecef(lat0 + d_lat, lon0 + d_lon, alt))
    ned = (np.asarray(earth.C_en(lat0, lon0)) @ (r1 - r0).T).T
    # offsets are ~100 m: the flat approximation differs from the chord by O(d²/R) ~ 1e-3 m
    np.testing.assert_allclose(np.asarray(out.north_m), ned[:, 0], atol=3e-3)
    np.testing.assert_allclose(np.asarray(out.east_m), ned[:, 1], atol=3e-3)


def test_delta_north_east_wraps_longitude_across_the_antimeridian():
    lat = 10.0 * DEG
    out = earth.delta_north_east_m(lat, math.pi - 1e-4, lat, -math.pi + 1e-4, 0.0)
    n = A / math.sqrt(1.0 - E2 * math.sin(lat) ** 2)
    assert float(out.east_m) == pytest.approx(2e-4 * n * math.cos(lat), rel=1e-9)
    assert float(out.north_m) == 0.0
    back = earth.delta_north_east_m(lat, -math.pi + 1e-4, lat, math.pi - 1e-4, 0.0)
    assert float(back.east_m) == pytest.approx(-2e-4 * n * math.cos(lat), rel=1e-9)


def test_wrap_angle_maps_into_half_open_interval():
    x = jnp.array([math.pi, -math.pi, 3.0 * math.pi, 0.0, -0.5, 7.0, -7.0])
    expected = np.array([math.pi, math.pi, math.pi, 0.0, -0.5, 7.0 - 2.0 * math.pi, -7.0 + 2.0 * math.pi])
    np.testing.assert_allclose(np.asarray(earth.wrap_angle_rad(x)), expected, atol=1e-15)


def test_first_order_scaling_is_within_flattening_squared_of_exact():
    lat = np.linspace(-80.0, 80.0, 17) * DEG
    exact = earth.north_east_m_per_rad(lat, 2000.0)
    approx = earth.north_east_m_per_rad(lat, 2000.0, first_order=True)
    np.testing.assert_allclose(np.asarray(approx.north_m_per_rad), np.asarray(exact.north_m_per_rad), rtol=1.5 * F**2)
    np.testing.assert_allclose(np.asarray(approx.east_m_per_rad), np.asarray(exact.east_m_per_rad), rtol=1.5 * F**2)


# --- JAX transformations and dtypes ----------------------------------------------------


def _all_outputs(lat, lon, alt, vel):
    geo = earth.ecef_to_geodetic(earth.geodetic_to_ecef(lat, lon, alt))
    return (
        earth.meridian_radius_m(lat),
        earth.prime_vertical_radius_m(lat),
        earth.gravity_ned_mps2(lat, alt),
        earth.earth_rate_ned_radps(lat),
        earth.transport_rate_ned_radps(lat, alt, vel),
        tuple(earth.position_rates(lat, alt, vel)),
        tuple(geo),
        earth.C_en(lat, lon),
        tuple(earth.delta_north_east_m(lat, lon, lat + 1e-4, lon - 2e-4, alt)),
    )


def _samples():
    lat = jnp.array([-80.0, -20.0, 0.0, 33.0, 71.0]) * DEG
    lon = jnp.array([-3.0, -1.0, 0.0, 2.0, 3.1])
    alt = jnp.array([-500.0, 0.0, 1e3, 1e4, 2e5])
    vel = jnp.array([[10.0, 200.0, -3.0], [-50.0, 0.0, 1.0], [0.0, 250.0, 0.0], [150.0, -90.0, 7.0], [3.0, 4.0, 5.0]])
    return lat, lon, alt, vel


def test_vmap_equals_python_loop():
    lat, lon, alt, vel = _samples()
    batched = jax.vmap(_all_outputs)(lat, lon, alt, vel)
    for i in range(lat.shape[0]):
        single = _all_outputs(lat[i], lon[i], alt[i], vel[i])
        jax.tree_util.tree_map(
            lambda b, s: np.testing.assert_allclose(np.asarray(b)[i], np.asarray(s), rtol=1e-15, atol=1e-12),
            batched,
            single,
        )


def test_jit_equals_no_jit():
    lat, lon, alt, vel = _samples()
    eager = _all_outputs(lat, lon, alt, vel)
    jitted = jax.jit(_all_outputs)(lat, lon, alt, vel)
    jax.tree_util.tree_map(
        # XLA fuses and reorders differently under jit: agree to rounding (1e-8 m on
        # ~7e6 m intermediates), not bit for bit
        lambda e, j: np.testing.assert_allclose(np.asarray(j), np.asarray(e), rtol=1e-13, atol=1e-8),
        eager,
        jitted,
    )


def test_outputs_are_float64_for_integer_and_float32_inputs():
    outs = [
        earth.meridian_radius_m(0),
        earth.gravity_ned_mps2(jnp.float32(0.5), 100),
        earth.geodetic_to_ecef(0, 0, 0),
        earth.ecef_to_geodetic(jnp.array([6378137, 0, 0])).lat_rad,
        earth.C_en(jnp.float32(0.1), 0),
        earth.transport_rate_ned_radps(0.3, 10.0, jnp.array([1, 2, 3])),
    ]
    for out in outs:
        assert out.dtype == jnp.float64
    np.testing.assert_array_equal(np.asarray(earth.geodetic_to_ecef(0, 0, 0)), [A, 0.0, 0.0])


def test_broadcasting_of_scalar_latitude_against_batched_velocity():
    vel = jnp.array([[0.0, 100.0, 0.0], [50.0, 0.0, 0.0]])
    w = earth.transport_rate_ned_radps(0.2, 1000.0, vel)
    assert w.shape == (2, 3)
    g = earth.gravity_ned_mps2(jnp.zeros(4), 1000.0)
    assert g.shape == (4, 3)


# --- static argument checking ------------------------------------------------------------


def test_bad_static_arguments_raise_value_error_naming_the_argument():
    with pytest.raises(ValueError, match="vel_ned_mps"):
        earth.transport_rate_ned_radps(0.0, 0.0, jnp.zeros(2))
    with pytest.raises(ValueError, match="vel_ned_mps"):
        earth.position_rates(0.0, 0.0, 5.0)
    with pytest.raises(ValueError, match="r_ecef_m"):
        earth.ecef_to_geodetic(jnp.zeros((2, 4)))
    with pytest.raises(ValueError, match="first_order"):
        earth.north_east_m_per_rad(0.0, 0.0, first_order="yes")
    with pytest.raises(ValueError, match="north_component"):
        earth.gravity_ned_mps2(0.0, 0.0, north_component=1)
