"""Tests of jaxnav.nav.gps: YUMA parsing, almanac orbits, look angles, DOP, SA and DGPS errors.

References are written here from the published equations (IS-GPS-200
Table 20-IV with a bracketing root finder for Kepler's equation; DOP from a
NumPy pseudo-inverse of the visible rows; Gauss–Markov statistics from
their closed forms), not taken from the module under test.
"""

import hashlib
import importlib.resources
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from jaxnav.math import earth
from jaxnav.nav import gps

ALM_RESOURCE = importlib.resources.files("jaxnav") / "data" / "gps" / "yuma0682.405504.alm"
TOA_S = 405504.0
LAT_RAD = math.radians(58.4)  # Linköping
LON_RAD = math.radians(15.6)
MASK_RAD = math.radians(5.0)
MU = 3.986005e14  # IS-GPS-200 Table 20-IV
OMEGA_E = 7.2921151467e-5
SIDEREAL_DAY_S = 86164.0905


@pytest.fixture(scope="module")
def alm():
    return gps.default_almanac()


@pytest.fixture(scope="module")
def alm_np(alm):
    return {k: np.asarray(v) for k, v in alm._asdict().items()}


@pytest.fixture(scope="module")
def positions_24h(alm):
    """Satellite positions every 15 min over 24 h from t_oa: (times (97,), (97, 31, 3))."""
    times = TOA_S + np.arange(97) * 900.0
    f = jax.jit(jax.vmap(gps.satellite_positions_ecef_m, in_axes=(None, 0)))
    return times, np.asarray(f(alm, jnp.asarray(times)))


def receiver():
    return np.asarray(earth.geodetic_to_ecef(LAT_RAD, LON_RAD, 0.0))


# --- independent NumPy references ---------------------------------------------------


def ref_position(a, j, t_k):
    """IS-GPS-200 Table 20-IV for satellite j at time t_k from t_oa, Kepler by brentq."""
    e = float(a["e"][j])
    big_a = float(a["sqrt_a"][j]) ** 2
    n0 = math.sqrt(MU / big_a**3)
    m = float(a["m0_rad"][j]) + n0 * t_k
    ecc = brentq(lambda x: x - e * math.sin(x) - m, m - 1.0, m + 1.0, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    nu = math.atan2(math.sqrt(1 - e * e) * math.sin(ecc), math.cos(ecc) - e)
    phi = nu + float(a["argp_rad"][j])
    r = big_a * (1 - e * math.cos(ecc))
    xp, yp = r * math.cos(phi), r * math.sin(phi)
    inc = float(a["i0_rad"][j])
    node = float(a["omega0_rad"][j]) + (float(a["omega_dot_radps"][j]) - OMEGA_E) * t_k - OMEGA_E * float(a["toa_s"][j])
    return np.array(
        [
            xp * math.cos(node) - yp * math.cos(inc) * math.sin(node),
            xp * math.sin(node) + yp * math.cos(inc) * math.cos(node),
            yp * math.sin(inc),
        ]
    )


def ref_enu_basis(lat, lon):
    """East, north, up unit vectors in ECEF (up = ellipsoid normal)."""
    east = np.array([-math.sin(lon), math.cos(lon), 0.0])
    north = np.array([-math.sin(lat) * math.cos(lon), -math.sin(lat) * math.sin(lon), math.cos(lat)])
    up = np.array([math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)])
    return east, north, up


def ref_elevation(rx, sat):
    east, north, up = ref_enu_basis(LAT_RAD, LON_RAD)
    u = (sat - rx) / np.linalg.norm(sat - rx, axis=-1, keepdims=True)
    return np.arcsin(np.clip(u @ up, -1, 1)), np.mod(np.arctan2(u @ east, u @ north), 2 * np.pi)


# --- shipped file and parser ---------------------------------------------------------


def test_shipped_file_is_the_reference_almanac():
    # SHA-256 and size of the published file (provenance in the module docstring).
    data = ALM_RESOURCE.read_bytes()
    assert len(data) == 18414
    assert hashlib.sha256(data).hexdigest() == "6d349d796dfdf4d8dbd41dcec2de3916b5d4b2f41899751619e691fcaa4e9964"


def test_parser_reads_31_satellites_and_first_record(alm):
    text = ALM_RESOURCE.read_text(encoding="ascii")
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert sum(ln.startswith("*") for ln in lines) == 31
    first = [float(ln.split(":", 1)[1]) for ln in lines[1:14]]  # the 13 fields after the first header
    fields = ["prn", "health", "e", "toa_s", "i0_rad", "omega_dot_radps", "sqrt_a", "omega0_rad", "argp_rad", "m0_rad", "af0_s", "af1_sps", "week"]
    assert alm.prn.shape == (31,) and alm.prn.dtype == jnp.int32
    for name, expected in zip(fields, first, strict=True):
        value = getattr(alm, name)
        assert value.shape == (31,)
        assert value.dtype == (jnp.int32 if name == "prn" else jnp.float64)
        assert float(value[0]) == expected, name
    # every record's ID, read the same plain way
    ids = [int(ln.split(":", 1)[1]) for ln in lines if ln.lower().startswith("id:")]
    assert np.asarray(alm.prn).tolist() == ids
    assert 24 not in ids and sorted(ids) == ids
    assert np.all(np.asarray(alm.week) == 682) and np.all(np.asarray(alm.toa_s) == TOA_S)


def test_load_yuma_equals_parse(tmp_path, alm):
    path = tmp_path / "copy.alm"
    path.write_bytes(ALM_RESOURCE.read_bytes())
    loaded = gps.load_yuma(path)
    for a, b in zip(loaded, alm, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _one_record(**override):
    values = {
        "ID": "05",
        "Health": "000",
        "Eccentricity": "0.5E-002",
        "Time of Applicability(s)": "405504.0000",
        "Orbital Inclination(rad)": "0.96",
        "Rate of Right Ascen(r/s)": "-0.8E-008",
        "SQRT(A)  (m 1/2)": "5153.6",
        "Right Ascen at Week(rad)": "0.3E+001",
        "Argument of Perigee(rad)": "0.4",
        "Mean Anom(rad)": "0.36",
        "Af0(s)": "0.0",
        "Af1(s/s)": "0.0",
        "week": "682",
    }
    values.update(override)
    body = "\n".join(f"{k}: {v}" for k, v in values.items() if v is not None)
    return "******** Week 682 almanac for PRN-05 ********\n" + body + "\n"


def test_parser_accepts_minimal_record():
    a = gps.parse_yuma(_one_record())
    assert a.prn.tolist() == [5] and float(a.e[0]) == 0.005


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("", "no almanac records"),
        (_one_record(Eccentricity="abc"), r"line 4: field 'e'"),
        (_one_record(Eccentricity="1.2"), r"line 4: field 'e'.*0 <= e < 1"),
        (_one_record(Eccentricity="nan"), r"line 4: field 'e'"),
        (_one_record(ID="0"), r"line 2: field 'prn'"),
        (_one_record(ID="3.5"), r"line 2: field 'prn'.*integer"),
        (_one_record(**{"SQRT(A)  (m 1/2)": "-1"}), r"line 8: field 'sqrt_a'"),
        (_one_record(**{"Time of Applicability(s)": "604800"}), r"line 5: field 'toa_s'"),
        (_one_record(**{"Mean Anom(rad)": None}), r"line 1 lacks field\(s\) \['m0_rad'\]"),
        (_one_record() + _one_record(), r"PRN 5 appears twice"),
        (_one_record() + "garbage line\n", r"line 15: .*neither a record header"),
        (_one_record() + "Colour: 3\n", r"line 15: unknown label 'Colour'"),
        (_one_record() + "Health: 000\n", r"line 15: field 'health' repeated"),
        ("ID: 01\n", r"line 1: field 'ID' before the first record header"),
    ],
)
def test_parser_rejects_bad_input(text, pattern):
    with pytest.raises(ValueError, match=pattern):
        gps.parse_yuma(text)


def test_bad_arguments_raise(alm, tmp_path):
    with pytest.raises(ValueError, match="text must be a str"):
        gps.parse_yuma(b"bytes")
    with pytest.raises(ValueError, match="does not exist"):
        gps.load_yuma(tmp_path / "missing.alm")
    with pytest.raises(ValueError, match="almanac must be an Almanac"):
        gps.satellite_positions_ecef_m((1, 2), 0.0)
    with pytest.raises(ValueError, match="same length"):
        gps.satellite_positions_ecef_m(alm._replace(e=alm.e[:3]), 0.0)
    with pytest.raises(ValueError, match="t_week_s must be a scalar"):
        gps.satellite_positions_ecef_m(alm, jnp.zeros(2))
    sat = gps.satellite_positions_ecef_m(alm, TOA_S)
    rx = receiver()
    with pytest.raises(ValueError, match="receiver_ecef_m must have shape"):
        gps.look_angles(rx[:2], LAT_RAD, LON_RAD, sat)
    with pytest.raises(ValueError, match="sat_ecef_m must have a last axis"):
        gps.look_angles(rx, LAT_RAD, LON_RAD, sat[:, :2])
    with pytest.raises(ValueError, match="mask_rad must be an elevation"):
        gps.visible(rx, LAT_RAD, LON_RAD, sat, 2.0)
    with pytest.raises(ValueError, match="sat_ecef_m must have shape"):
        gps.dop(rx, LAT_RAD, LON_RAD, sat[0], MASK_RAD)
    state = gps.sa_init(jax.random.key(0))
    with pytest.raises(ValueError, match="params.tau_s must be finite and > 0"):
        gps.sa_step(state, jax.random.key(1), 1.0, gps.SaParams(tau_s=-1.0))
    with pytest.raises(ValueError, match="params.sigma_ned_m must have shape"):
        gps.sa_init(jax.random.key(1), gps.SaParams(sigma_ned_m=(1.0, 2.0)))
    with pytest.raises(ValueError, match="dt_s must be finite and >= 0"):
        gps.sa_step(state, jax.random.key(1), -1.0)
    with pytest.raises(ValueError, match="state must be an SaState"):
        gps.sa_step(np.zeros(3), jax.random.key(1), 1.0)
    with pytest.raises(ValueError, match="params.sigma_ned_m must be finite and >= 0"):
        gps.dgps_error_ned_m(jax.random.key(1), gps.DgpsParams(sigma_ned_m=(1.0, -1.0, 1.0)))


# --- orbits -------------------------------------------------------------------------


def test_positions_match_independent_reference_over_24h(alm_np, positions_24h):
    # Tolerance 1 m (required); both sides are float64 evaluations of the same
    # closed-form equations, so the actual difference is at the mm level or below.
    times, pos = positions_24h
    worst = 0.0
    for i, t in enumerate(times):
        for j in range(pos.shape[1]):
            t_k = t - alm_np["toa_s"][j]
            worst = max(worst, float(np.linalg.norm(pos[i, j] - ref_position(alm_np, j, t_k))))
    assert worst <= 1.0, worst


def test_week_crossover_and_explicit_week(alm, alm_np):
    # 10 s into the next week: t - toa = -405494 s < -302400 s, so t_k = -405494 + 604800.
    t_k = 10.0 - TOA_S + 604800.0
    ref = np.stack([ref_position(alm_np, j, t_k) for j in range(31)])
    wrapped = np.asarray(gps.satellite_positions_ecef_m(alm, 10.0))
    week10 = np.asarray(gps.satellite_positions_ecef_m(alm, 10.0, week=683))
    week_full = np.asarray(gps.satellite_positions_ecef_m(alm, 10.0, week=683 + 1024))
    for p in (wrapped, week10, week_full):
        assert np.max(np.linalg.norm(p - ref, axis=-1)) <= 1.0
    # an explicit week is not wrapped: two weeks later is a different epoch
    later = np.asarray(gps.satellite_positions_ecef_m(alm, 10.0, week=684))
    assert np.min(np.linalg.norm(later - ref, axis=-1)) > 1e5


def test_jit_with_traced_almanac_matches_eager(alm):
    eager = gps.satellite_positions_ecef_m(alm, TOA_S + 1234.5)
    jitted = jax.jit(gps.satellite_positions_ecef_m)(alm, TOA_S + 1234.5)
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(eager), rtol=0, atol=1e-6)


def test_orbit_radii(alm_np, positions_24h):
    _, pos = positions_24h
    r = np.linalg.norm(pos, axis=-1)  # (97, 31)
    big_a = alm_np["sqrt_a"] ** 2
    e = alm_np["e"]
    # semi-major axes of the constellation: 26 560 km ± 1 %
    assert np.all(np.abs(big_a / 26_560e3 - 1.0) < 0.01)
    # the 24-h mean radius, A (1 + e²/2) in time average, also within 1 % of 26 560 km
    assert np.all(np.abs(r.mean(axis=0) / 26_560e3 - 1.0) < 0.01)
    # instantaneous radii lie between perigee A(1 - e) and apogee A(1 + e) (1 m slack for round-off);
    # with e up to 0.022 in this almanac that is up to ±2.2 % around 26 560 km
    assert np.all(r >= big_a * (1 - e) - 1.0) and np.all(r <= big_a * (1 + e) + 1.0)
    assert np.all(np.abs(r / 26_560e3 - 1.0) < 0.025)


def test_orbit_period_is_half_a_sidereal_day(alm, alm_np):
    # Rotate ECEF into an inertial frame (angle Ω̇_e t about z, Table 20-IV's Ω_k
    # contains -Ω̇_e t), accumulate the angle swept by the position vector and
    # find when it reaches 2π.
    times = TOA_S + np.arange(0.0, 46_000.0, 60.0)
    pos = np.asarray(jax.jit(jax.vmap(gps.satellite_positions_ecef_m, in_axes=(None, 0)))(alm, jnp.asarray(times)))
    ang = OMEGA_E * times
    c, s = np.cos(ang)[:, None], np.sin(ang)[:, None]
    eci = np.stack([c * pos[..., 0] - s * pos[..., 1], s * pos[..., 0] + c * pos[..., 1], pos[..., 2]], axis=-1)
    unit = eci / np.linalg.norm(eci, axis=-1, keepdims=True)
    step = np.arccos(np.clip(np.sum(unit[1:] * unit[:-1], axis=-1), -1, 1))  # (n-1, 31)
    swept = np.concatenate([np.zeros((1, 31)), np.cumsum(step, axis=0)])
    periods = np.array([np.interp(2 * np.pi, swept[:, j], times - times[0]) for j in range(31)])
    kepler = 2 * np.pi * np.sqrt((alm_np["sqrt_a"] ** 2) ** 3 / MU)
    # vs 2π/n0 of each orbit: the only differences are the node's drift Ω̇·T ≈ 3.5e-4 rad
    # (which tilts the plane, a second-order effect on the swept angle) and the
    # 60-s linear interpolation; 1e-4 relative (4 s) bounds both with margin.
    np.testing.assert_allclose(periods, kepler, rtol=1e-4)
    # vs half a sidereal day: the almanac's √A spread (5153.58 ... 5153.79) is 4e-5,
    # i.e. 6e-5 in period; 1e-3 relative (43 s) is the "≈" of the design.
    np.testing.assert_allclose(periods, SIDEREAL_DAY_S / 2, rtol=1e-3)


# --- look angles, visibility, DOP ------------------------------------------------------


def test_look_angles_match_numpy(positions_24h):
    _, pos = positions_24h
    rx = receiver()
    la = gps.look_angles(rx, LAT_RAD, LON_RAD, pos)
    elev, az = ref_elevation(rx, pos)
    # arcsin vs atan2 of the same float64 vector: 1e-9 rad allows arcsin's
    # conditioning near ±90° (not reached here) and leaves 4 orders of margin
    np.testing.assert_allclose(np.asarray(la.elev_rad), elev, rtol=0, atol=1e-9)
    daz = np.angle(np.exp(1j * (np.asarray(la.az_rad) - az)))
    assert np.max(np.abs(daz)) < 1e-9
    assert np.all((np.asarray(la.az_rad) >= 0) & (np.asarray(la.az_rad) < 2 * np.pi))
    np.testing.assert_allclose(np.asarray(la.range_m), np.linalg.norm(pos - rx, axis=-1), rtol=1e-14)


@pytest.fixture(scope="module")
def dop_24h(alm):
    times = TOA_S + np.arange(288) * 300.0  # every 5 min over 24 h
    rx = jnp.asarray(receiver())

    def at(t):
        sat = gps.satellite_positions_ecef_m(alm, t)
        return gps.dop(rx, LAT_RAD, LON_RAD, sat, MASK_RAD), gps.visible(rx, LAT_RAD, LON_RAD, sat, MASK_RAD)

    d, vis = jax.jit(jax.vmap(at))(jnp.asarray(times))
    return d, np.asarray(vis)


def test_visible_count_and_pdop_at_linkoping(dop_24h):
    d, vis = dop_24h
    n = np.asarray(d.n_visible)
    np.testing.assert_array_equal(n, vis.sum(axis=1))
    # 31 satellites in 6 planes at 55° inclination: at 58° N above a 5° mask one sees
    # roughly 8-12; 5...14 are generous plausibility bounds.
    assert n.min() >= 5 and n.max() <= 14, (n.min(), n.max())
    assert np.mean(np.asarray(d.pdop) < 6.0) >= 0.95


def test_dop_equals_numpy_pseudo_inverse(alm):
    rx = receiver()
    for t in TOA_S + np.array([0.0, 3333.0, 20_000.0, 61_000.0]):
        sat = np.asarray(gps.satellite_positions_ecef_m(alm, t))
        d = gps.dop(rx, LAT_RAD, LON_RAD, sat, MASK_RAD)
        elev, _ = ref_elevation(rx, sat)
        keep = elev > MASK_RAD
        east, north, up = ref_enu_basis(LAT_RAD, LON_RAD)
        u = (sat[keep] - rx) / np.linalg.norm(sat[keep] - rx, axis=-1, keepdims=True)
        h = np.column_stack([u @ east, u @ north, u @ up, np.ones(keep.sum())])  # ENU columns; sign irrelevant for Q's diagonal
        q = np.linalg.pinv(h) @ np.linalg.pinv(h).T  # (HᵀH)⁻¹
        qd = np.diag(q)
        ref = dict(gdop=np.sqrt(qd.sum()), pdop=np.sqrt(qd[:3].sum()), hdop=np.sqrt(qd[:2].sum()), vdop=np.sqrt(qd[2]), tdop=np.sqrt(qd[3]))
        assert int(d.n_visible) == keep.sum()
        # well-conditioned 4x4 problem (DOPs of order 1): 1e-9 relative is round-off with margin
        for name, value in ref.items():
            np.testing.assert_allclose(float(getattr(d, name)), value, rtol=1e-9, err_msg=name)


def test_dop_is_inf_with_fewer_than_four(alm):
    rx = receiver()
    sat = gps.satellite_positions_ecef_m(alm, TOA_S)
    for mask_deg, sats in ((5.0, sat[:3]), (89.9, sat)):
        d = gps.dop(rx, LAT_RAD, LON_RAD, sats, math.radians(mask_deg))
        assert int(d.n_visible) < 4
        for name in ("gdop", "pdop", "hdop", "vdop", "tdop"):
            assert float(getattr(d, name)) == math.inf


# --- SA and DGPS ------------------------------------------------------------------------


def test_sa_defaults_match_the_sps_specification():
    p = gps.SaParams()
    sigma = np.asarray(p.sigma_ned_m)
    # 2drms horizontal = 2 sqrt(σ_N² + σ_E²) = 100 m; vertical 95 % = 1.96 σ_D = 156 m
    assert abs(2 * math.hypot(sigma[0], sigma[1]) - 100.0) < 1e-9
    assert abs(1.96 * sigma[2] - 156.0) < 1e-9
    assert 60.0 <= float(p.tau_s) <= 600.0  # "a few minutes"


def test_sa_stationary_sigma_and_correlation():
    params = gps.SaParams()
    tau, sigma = float(params.tau_s), np.asarray(params.sigma_ned_m)
    dt, n = 30.0, 100_000
    phi = math.exp(-dt / tau)
    keys = jax.random.split(jax.random.key(42), n + 1)

    def body(state, key):
        new = gps.sa_step(state, key, dt, params)
        return new, new.err_ned_m

    _, xs = jax.lax.scan(body, gps.sa_init(keys[0], params), keys[1:])
    z = np.asarray(xs) / sigma  # unit-variance AR(1) per axis, coefficient φ
    # Standard errors of AR(1) sample statistics (Bartlett 1946; Box & Jenkins §2.1.6):
    #   mean:      sqrt((1 + φ) / ((1 - φ) n))
    #   variance:  sqrt(2 (1 + φ²) / ((1 - φ²) n))             (relative)
    #   ρ̂(k):     sqrt([(1 + φ²)(1 - φ^{2k}) / (1 - φ²) - 2 k φ^{2k}] / n)
    # Bounds are 5 standard errors (false-failure chance ~ 1e-6 per statistic).
    se_mean = math.sqrt((1 + phi) / ((1 - phi) * n))
    se_var = math.sqrt(2 * (1 + phi**2) / ((1 - phi**2) * n))
    assert np.all(np.abs(z.mean(axis=0)) < 5 * se_mean)
    assert np.all(np.abs(z.var(axis=0) - 1.0) < 5 * se_var)
    for k in (1, 6, 12):  # lags of 30 s, τ, 2τ
        zc = z - z.mean(axis=0)
        rho = np.sum(zc[k:] * zc[:-k], axis=0) / np.sum(zc * zc, axis=0)
        se_rho = math.sqrt(((1 + phi**2) * (1 - phi ** (2 * k)) / (1 - phi**2) - 2 * k * phi ** (2 * k)) / n)
        np.testing.assert_array_less(np.abs(rho - math.exp(-k * dt / tau)), 5 * se_rho)
    # horizontal 2drms of the simulated error: 100 m within the variance bound
    drms2 = 2 * math.sqrt(np.mean(np.asarray(xs)[:, 0] ** 2 + np.asarray(xs)[:, 1] ** 2))
    assert abs(drms2 / 100.0 - 1.0) < 5 * se_var


def test_sa_step_is_exact_for_a_long_step():
    # Conditional law of one step from a fixed state: N(φ x₀, σ²(1 - φ²)), φ = exp(-Δt/τ),
    # here with Δt = τ/2 (an Euler step would be far off). 20000 samples; 5 standard errors.
    params = gps.SaParams(tau_s=120.0, sigma_ned_m=(10.0, 20.0, 40.0))
    x0 = gps.SaState(jnp.array([30.0, -50.0, 100.0]))
    dt, m = 60.0, 20_000
    keys = jax.random.split(jax.random.key(7), m)
    xs = np.asarray(jax.vmap(lambda k: gps.sa_step(x0, k, dt, params).err_ned_m)(keys))
    phi = math.exp(-dt / 120.0)
    sd = np.array([10.0, 20.0, 40.0]) * math.sqrt(1 - phi**2)
    np.testing.assert_array_less(np.abs(xs.mean(axis=0) - phi * np.asarray(x0.err_ned_m)), 5 * sd / math.sqrt(m))
    np.testing.assert_array_less(np.abs(xs.std(axis=0) / sd - 1.0), 5 / math.sqrt(2 * m))
    # Δt = 0 leaves the state unchanged
    same = gps.sa_step(x0, jax.random.key(3), 0.0, params)
    np.testing.assert_array_equal(np.asarray(same.err_ned_m), np.asarray(x0.err_ned_m))


def test_dgps_white_noise_sigma():
    m = 20_000
    keys = jax.random.split(jax.random.key(11), m)
    xs = np.asarray(jax.vmap(gps.dgps_error_ned_m)(keys))
    sigma = np.asarray(gps.DgpsParams().sigma_ned_m)
    assert np.all((sigma >= 1.0) & (sigma <= 5.0))  # "a few metres"
    z = xs / sigma
    # independent N(0, 1) samples: mean SE 1/√m, std SE 1/√(2m), lag-1 correlation SE 1/√m; 5 SE bounds
    assert np.all(np.abs(z.mean(axis=0)) < 5 / math.sqrt(m))
    assert np.all(np.abs(z.std(axis=0) - 1.0) < 5 / math.sqrt(2 * m))
    rho1 = np.sum(z[1:] * z[:-1], axis=0) / np.sum(z * z, axis=0)
    assert np.all(np.abs(rho1) < 5 / math.sqrt(m))
