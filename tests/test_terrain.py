"""Tests of jaxnav.math.terrain: bilinear ground height (thesis (5.4)), slope, types, data, loaders."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from jaxnav.math import earth
from jaxnav.math import terrain as T

# Jitted, vmapped lookups reused by every test (the grid is an argument, so one
# compilation per grid shape).
_height = jax.jit(jax.vmap(T.height_m, in_axes=(None, 0, 0)))
_slope = jax.jit(jax.vmap(T.slope, in_axes=(None, 0, 0)))
_ttype = jax.jit(jax.vmap(T.terrain_type_at, in_axes=(None, 0, 0)))
_inside = jax.jit(jax.vmap(T.inside, in_axes=(None, 0, 0)))
_grad_height = jax.jit(jax.vmap(jax.grad(T.height_m, argnums=(1, 2)), in_axes=(None, 0, 0)))


def _random_points(grid, n, seed, *, margin=0.0):
    """Random (lat, lon) [rad] inside the grid, ``margin`` cells away from its edges."""
    rng = np.random.default_rng(seed)
    lat = np.asarray(grid.lat_rad)
    lon = np.asarray(grid.lon_rad)
    dlat, dlon = float(grid.dlat_rad), float(grid.dlon_rad)
    la = rng.uniform(lat[0] + margin * dlat, lat[-1] - margin * dlat, n)
    lo = rng.uniform(lon[0] + margin * dlon, lon[-1] - margin * dlon, n)
    return la, lo


@pytest.fixture(scope="module")
def jacksboro():
    return T.load_terrain("jacksboro")


@pytest.fixture(scope="module")
def vancouver():
    return T.load_terrain("vancouver")


# --- bilinear interpolation -------------------------------------------------------------


def test_bilinear_is_exact_on_a_plane_terrain():
    s_n, s_e, h0 = 0.12, -0.07, 800.0
    bounds = (36.0, 36.4, -84.5, -84.0)
    grid = T.plane_terrain(s_n, s_e, height_m=h0, bounds_deg=bounds, shape=(6, 9))
    la, lo = _random_points(grid, 400, seed=1)
    lat_c, lon_c = math.radians(36.2), math.radians(-84.25)
    # The plane's definition (T.plane_terrain docs) with the WGS-84 radii written out.
    a, e2 = 6378137.0, 6.69437999014e-3  # NIMA TR8350.2 Tables 3.1 and 3.3
    w = math.sqrt(1.0 - e2 * math.sin(lat_c) ** 2)
    m_merid, n_prime = a * (1.0 - e2) / w**3, a / w
    expected = h0 + s_n * (la - lat_c) * m_merid + s_e * (lo - lon_c) * n_prime * math.cos(lat_c)
    np.testing.assert_allclose(np.asarray(_height(grid, la, lo)), expected, rtol=0.0, atol=1e-7)


@pytest.mark.parametrize("name", T.TERRAIN_NAMES)
def test_height_equals_scipy_regular_grid_interpolator_on_shipped_dems(name):
    grid = T.load_terrain(name)
    ref = RegularGridInterpolator(
        (np.asarray(grid.lat_rad), np.asarray(grid.lon_rad)), np.asarray(grid.elevation_m), method="linear"
    )
    la, lo = _random_points(grid, 1000, seed=2)
    np.testing.assert_allclose(np.asarray(_height(grid, la, lo)), ref(np.stack([la, lo], axis=-1)), rtol=0, atol=1e-8)


def test_grid_node_heights_are_reproduced(jacksboro):
    rng = np.random.default_rng(3)
    n, m = jacksboro.shape
    i = np.concatenate([rng.integers(0, n, 300), [0, 0, n - 1, n - 1]])
    j = np.concatenate([rng.integers(0, m, 300), [0, m - 1, 0, m - 1]])
    la, lo = np.asarray(jacksboro.lat_rad)[i], np.asarray(jacksboro.lon_rad)[j]
    # exact up to the rounding of lat0 + i·dlat (heights are whole metres ≤ 1076 m)
    nodes = np.asarray(jacksboro.elevation_m)[i, j]
    np.testing.assert_allclose(np.asarray(_height(jacksboro, la, lo)), nodes, atol=1e-9)


def test_height_gradient_matches_central_differences(jacksboro):
    # Points kept inside a cell (fractions 0.2 … 0.8) so that ±1 % of a cell stays in it;
    # along one axis the bilinear surface is a straight line, so central differences are exact.
    rng = np.random.default_rng(4)
    n, m = jacksboro.shape
    dlat, dlon = float(jacksboro.dlat_rad), float(jacksboro.dlon_rad)
    i, j = rng.integers(0, n - 1, 200), rng.integers(0, m - 1, 200)
    la = np.asarray(jacksboro.lat_rad)[i] + rng.uniform(0.2, 0.8, 200) * dlat
    lo = np.asarray(jacksboro.lon_rad)[j] + rng.uniform(0.2, 0.8, 200) * dlon
    g_lat, g_lon = (np.asarray(g) for g in _grad_height(jacksboro, la, lo))
    hl, hl_ = 0.01 * dlat, 0.01 * dlon
    fd_lat = (np.asarray(_height(jacksboro, la + hl, lo)) - np.asarray(_height(jacksboro, la - hl, lo))) / (2 * hl)
    fd_lon = (np.asarray(_height(jacksboro, la, lo + hl_)) - np.asarray(_height(jacksboro, la, lo - hl_))) / (2 * hl_)
    np.testing.assert_allclose(g_lat, fd_lat, rtol=1e-6, atol=1e-3)  # [m/rad]; slopes are ~1e4…1e6 m/rad
    np.testing.assert_allclose(g_lon, fd_lon, rtol=1e-6, atol=1e-3)
    # slope() is the same gradient in metres per metre (thesis (4.6) scales at the terrain height)
    s = _slope(jacksboro, la, lo)
    h = np.asarray(_height(jacksboro, la, lo))
    scale = earth.north_east_m_per_rad(la, h)
    fd_north = fd_lat / np.asarray(scale.north_m_per_rad)
    fd_east = fd_lon / np.asarray(scale.east_m_per_rad)
    np.testing.assert_allclose(np.asarray(s.north_m_per_m), fd_north, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.asarray(s.east_m_per_m), fd_east, rtol=1e-6, atol=1e-9)


def test_slope_of_plane_terrain_is_the_prescribed_slope_at_its_centre():
    s_n, s_e, h0 = 0.05, 0.2, 300.0
    grid = T.plane_terrain(s_n, s_e, height_m=h0)
    lat_c, lon_c = T.grid_center_rad(grid)
    s = T.slope(grid, lat_c, lon_c)
    # slope() divides by (R + h) where the plane was built with R: relative difference h/R
    rtol = 2.0 * h0 / 6.3e6
    np.testing.assert_allclose(float(s.north_m_per_m), s_n, rtol=rtol)
    np.testing.assert_allclose(float(s.east_m_per_m), s_e, rtol=rtol)


def test_gradient_with_respect_to_the_table_is_the_four_bilinear_weights(jacksboro):
    lat = jacksboro.lat_rad[100] + 0.25 * jacksboro.dlat_rad
    lon = jacksboro.lon_rad[200] + 0.6 * jacksboro.dlon_rad
    g = jax.grad(lambda e: T.height_m(dataclasses.replace(jacksboro, elevation_m=e), lat, lon))(jacksboro.elevation_m)
    g = np.asarray(g)
    expected = np.zeros_like(g)
    expected[100, 200], expected[101, 200] = 0.75 * 0.4, 0.25 * 0.4
    expected[100, 201], expected[101, 201] = 0.75 * 0.6, 0.25 * 0.6
    np.testing.assert_allclose(g, expected, atol=1e-12)


def test_vmap_equals_a_loop_of_single_calls(vancouver):
    la, lo = _random_points(vancouver, 12, seed=5, margin=-3.0)  # some points off the map
    batched = [np.asarray(f(vancouver, la, lo)) for f in (_height, _ttype, _inside)]
    for k in range(la.size):
        single = (
            lambda g, a, b: T.height_m(g, a, b, off_grid="clamp"),  # eager points off the map would raise
            lambda g, a, b: T.terrain_type_at(g, a, b, off_grid="clamp"),
            T.inside,
        )
        for b, f in zip(batched, single):
            # equal up to rounding (jit may fuse multiply-adds differently from eager code)
            np.testing.assert_allclose(np.asarray(f(vancouver, la[k], lo[k])), b[k], rtol=1e-13, atol=1e-12)
    assert batched[0].dtype == np.float64 and batched[1].dtype == np.int8 and batched[2].dtype == np.bool_


def test_grids_of_one_shape_share_one_compilation():
    f = jax.jit(T.height_m)
    a = T.flat_terrain(100.0)
    b = T.flat_terrain(250.0)
    lat, lon = T.grid_center_rad(a)
    assert float(f(a, lat, lon)) == 100.0
    assert float(f(b, lat, lon)) == 250.0
    assert f._cache_size() == 1


# --- edges ------------------------------------------------------------------------------


def test_points_off_the_map_are_clamped_to_the_edge_and_flagged(jacksboro):
    south, north, west, east = (math.radians(v) for v in T.bounds_deg(jacksboro))
    lon_mid = 0.5 * (west + east)
    off = math.radians(0.05)
    h_edge = float(T.height_m(jacksboro, north, lon_mid))
    assert float(T.height_m(jacksboro, north + off, lon_mid, off_grid="clamp")) == pytest.approx(h_edge, abs=1e-9)
    # a traced point off the map is clamped whatever off_grid says (it cannot be inspected)
    assert float(jax.jit(T.height_m)(jacksboro, north + off, lon_mid)) == pytest.approx(h_edge, abs=1e-9)
    assert bool(T.inside(jacksboro, north, lon_mid))
    assert not bool(T.inside(jacksboro, north + off, lon_mid))
    assert not bool(T.inside(jacksboro, south - 1e-9, lon_mid))
    assert not bool(T.inside(jacksboro, 0.5 * (south + north), east + 1e-9))
    g_lat, _ = jax.grad(T.height_m, argnums=(1, 2))(jacksboro, north + off, lon_mid)
    assert float(g_lat) == 0.0
    assert float(T.slope(jacksboro, north + off, lon_mid, off_grid="clamp").north_m_per_m) == 0.0
    # nearest-node type at the far corner is the corner node's type
    corner = T.terrain_type_at(jacksboro, south - off, west - off, off_grid="clamp")
    assert int(corner) == int(jacksboro.terrain_type[0, 0])


# --- boundary checks on concrete arguments ----------------------------------------------


@pytest.mark.parametrize("lookup", [T.height_m, T.slope, T.terrain_type_at])
def test_a_concrete_point_off_the_map_raises_naming_the_point_and_the_bounds(jacksboro, lookup):
    south, north, west, east = T.bounds_deg(jacksboro)
    lat_deg, lon_deg = north + 0.05, 0.5 * (west + east)
    with pytest.raises(ValueError) as info:
        lookup(jacksboro, math.radians(lat_deg), math.radians(lon_deg))
    msg = str(info.value)
    assert lookup.__name__ in msg and "off the terrain grid 'jacksboro'" in msg
    assert f"{lat_deg:.6f}°" in msg and f"{lon_deg:.6f}°" in msg
    assert f"{south:.6f}…{north:.6f} °N" in msg and f"{west:.6f}…{east:.6f} °E" in msg
    # a batch with one point off the map raises too; the same batch on the map passes
    la = np.radians([south + 0.01, lat_deg])
    lo = np.radians([lon_deg, lon_deg])
    with pytest.raises(ValueError, match="off the terrain grid"):
        lookup(jacksboro, la, lo)


def test_every_point_that_inside_accepts_passes_the_concrete_check(jacksboro):
    # the edges themselves (computed as inside() computes them) and random interior points
    n, m = jacksboro.shape
    lat_n = jacksboro.lat0_rad + float(n - 1) * jacksboro.dlat_rad
    lon_e = jacksboro.lon0_rad + float(m - 1) * jacksboro.dlon_rad
    corners_la = jnp.stack([jacksboro.lat0_rad, lat_n, jacksboro.lat0_rad, lat_n])
    corners_lo = jnp.stack([jacksboro.lon0_rad, jacksboro.lon0_rad, lon_e, lon_e])
    assert bool(jnp.all(T.inside(jacksboro, corners_la, corners_lo)))
    h = T.height_m(jacksboro, corners_la, corners_lo)
    e = np.asarray(jacksboro.elevation_m)
    # the corner nodes, to rounding (the far edges are lat0 + (n − 1)·dlat, not the stored node latitudes)
    np.testing.assert_allclose(np.asarray(h), [e[0, 0], e[-1, 0], e[0, -1], e[-1, -1]], rtol=0.0, atol=1e-9)
    la, lo = _random_points(jacksboro, 50, seed=11)
    np.testing.assert_allclose(np.asarray(T.height_m(jacksboro, la, lo)), np.asarray(_height(jacksboro, la, lo)),
                               rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("lookup", [T.height_m, T.slope, T.terrain_type_at, T.inside])
@pytest.mark.parametrize(
    "lat, lon, match",
    [
        (36.3, math.radians(-84.2), r"lat_rad = 36.3 is outside \[-pi/2, pi/2\]: angles are in radians; did you pass degrees\?"),
        (math.radians(36.3), -84.2, r"lon_rad = -84.2 is outside \[-2 pi, 2 pi\]: angles are in radians; did you pass degrees\?"),
        (float("nan"), math.radians(-84.2), "lat_rad must be finite"),
        (math.radians(36.3), float("inf"), "lon_rad must be finite"),
    ],
)
def test_concrete_coordinates_must_be_finite_radians(jacksboro, lookup, lat, lon, match):
    with pytest.raises(ValueError, match=match):
        lookup(jacksboro, lat, lon)
    if lookup is not T.inside:
        with pytest.raises(ValueError, match=match):
            lookup(jacksboro, lat, lon, off_grid="clamp")


def test_traced_coordinates_are_not_checked_and_give_the_eager_numbers(jacksboro):
    la, lo = _random_points(jacksboro, 20, seed=5)
    eager = [np.asarray(T.height_m(jacksboro, a, b)) for a, b in zip(la, lo)]
    # equal up to rounding (jit may fuse multiply-adds differently from eager code)
    np.testing.assert_allclose(np.asarray(_height(jacksboro, la, lo)), eager, rtol=1e-13, atol=1e-12)
    # degrees and NaN inside jit raise nothing (the value is not known when tracing)
    out = jax.jit(T.height_m)(jacksboro, jnp.asarray([36.3, np.nan]), jnp.asarray([-84.2, -84.2]))
    assert out.shape == (2,)
    # under vmap/grad, too
    jax.grad(T.height_m, argnums=1)(jacksboro, math.radians(37.0), math.radians(-84.2))


def test_lookup_options_and_grid_type_are_checked(jacksboro):
    la, lo = T.grid_center_rad(jacksboro)
    with pytest.raises(ValueError, match=r"off_grid must be one of \('raise', 'clamp'\); got 'wrap'"):
        T.height_m(jacksboro, la, lo, off_grid="wrap")
    with pytest.raises(ValueError, match="grid must be a jaxnav.math.terrain.TerrainGrid; got dict"):
        T.height_m({"elevation_m": 0.0}, la, lo)


def test_flat_terrain_is_flat_everywhere():
    grid = T.flat_terrain(123.5, (10.0, 11.0, 20.0, 22.0), shape=(3, 4))
    la, lo = _random_points(grid, 50, seed=6, margin=-1.0)
    np.testing.assert_array_equal(np.asarray(_height(grid, la, lo)), 123.5)
    s = _slope(grid, la, lo)
    np.testing.assert_array_equal(np.asarray(s.north_m_per_m), 0.0)
    np.testing.assert_array_equal(np.asarray(s.east_m_per_m), 0.0)
    np.testing.assert_array_equal(np.asarray(_ttype(grid, la, lo)), T.LAND)


def test_ridge_terrain_is_a_gaussian_across_its_axis():
    peak, width, base = 900.0, 1500.0, 50.0
    grid = T.ridge_terrain(peak, width_m=width, base_m=base, shape=(11, 401))
    lat_c, lon_c = T.grid_center_rad(grid)
    e_scale = float(earth.north_east_m_per_rad(lat_c, 0.0).east_m_per_rad)
    # at the nodes, the Gaussian of the east distance from the central meridian
    x = (np.asarray(grid.lon_rad) - float(lon_c)) * e_scale
    gaussian = base + peak * np.exp(-0.5 * (x / width) ** 2)
    np.testing.assert_allclose(np.asarray(grid.elevation_m)[5], gaussian, atol=1e-9)
    # between nodes, within the bilinear error bound Δx²/8 · max|h''| = Δx²/8 · peak/w²
    lo = float(lon_c) + np.linspace(-4.0, 4.0, 97) * width / e_scale
    la = np.full_like(lo, float(lat_c) + 0.3 * float(grid.dlat_rad))
    xq = (lo - float(lon_c)) * e_scale
    dx = float(grid.dlon_rad) * e_scale
    err = np.asarray(_height(grid, la, lo)) - (base + peak * np.exp(-0.5 * (xq / width) ** 2))
    assert np.max(np.abs(err)) <= dx**2 / 8.0 * peak / width**2
    # east-west ridge: constant along longitude, peak on the central parallel
    ew = T.ridge_terrain(peak, width_m=width, orientation="east-west", shape=(101, 5))
    e = np.asarray(ew.elevation_m)
    np.testing.assert_allclose(e, e[:, :1] * np.ones((1, 5)))
    assert np.argmax(e[:, 0]) == 50 and e[50, 0] == pytest.approx(peak)


# --- shipped data -----------------------------------------------------------------------


def test_jacksboro_dem_loads_with_sane_heights_and_3_arcsecond_spacing(jacksboro):
    e = np.asarray(jacksboro.elevation_m)
    assert jacksboro.shape == (344, 403) and jacksboro.name == "jacksboro"
    assert e.min() == 236.0 and e.max() == 1076.0  # Cumberland Mountains: valleys ~300 m, ridges ~1000 m
    assert 300.0 < np.median(e) < 700.0
    assert float(jacksboro.dlat_rad) * 180 / math.pi * 3600 == pytest.approx(3.0, rel=1e-12)
    assert float(jacksboro.dlon_rad) * 180 / math.pi * 3600 == pytest.approx(3.0, rel=1e-12)
    np.testing.assert_array_equal(np.asarray(jacksboro.terrain_type), T.LAND)
    south, north, west, east = T.bounds_deg(jacksboro)
    assert (south, north, west, east) == pytest.approx((36.16, 36.4458333, -84.4133333, -84.0783333), abs=1e-6)


def test_jacksboro_landmarks_have_their_published_elevations(jacksboro):
    # Independent check of the grid's placement (the file's southern bound is mis-stated):
    # published elevations from GNIS via Wikipedia, within what a 90 m grid resolves.
    for lm in T.LANDMARKS["jacksboro"]:
        h = float(T.height_m(jacksboro, math.radians(lm.lat_deg), math.radians(lm.lon_deg)))
        assert abs(h - lm.elevation_m) < 15.0, (lm.name, h)
    # the DEM's highest sample is Cross Mountain's summit (within one 3″ post)
    i, j = np.unravel_index(np.argmax(np.asarray(jacksboro.elevation_m)), jacksboro.shape)
    cross = next(lm for lm in T.LANDMARKS["jacksboro"] if lm.name == "Cross Mountain")
    assert abs(math.degrees(float(jacksboro.lat_rad[i])) - cross.lat_deg) * 3600 < 3.0
    assert abs(math.degrees(float(jacksboro.lon_rad[j])) - cross.lon_deg) * 3600 < 3.0


def test_vancouver_water_is_below_sea_level_and_land_above(vancouver):
    e = np.asarray(vancouver.elevation_m)
    t = np.asarray(vancouver.terrain_type)
    assert set(np.unique(t).tolist()) == {T.WATER, T.LAND}
    assert np.all(e[t == T.WATER] < 0.0) and np.all(e[t == T.LAND] >= 0.0)
    assert 0.2 < np.mean(t == T.WATER) < 0.8  # island, straits and open Pacific
    assert e.min() == -1437.0 and 2000.0 < e.max() <= 2205.0
    # the deepest node is water; Mount Arrowsmith is land, high above the sea
    i, j = np.unravel_index(np.argmin(e), e.shape)
    assert int(T.terrain_type_at(vancouver, vancouver.lat_rad[i], vancouver.lon_rad[j])) == T.WATER
    arrow = next(lm for lm in T.LANDMARKS["vancouver"] if lm.name == "Mount Arrowsmith")
    la, lo = math.radians(arrow.lat_deg), math.radians(arrow.lon_deg)
    assert int(T.terrain_type_at(vancouver, la, lo)) == T.LAND
    assert 800.0 < float(T.height_m(vancouver, la, lo)) < arrow.elevation_m  # 2.4 km cells flatten the summit


def test_vancouver_rows_are_the_source_columns_resampled_linearly_in_latitude(vancouver):
    src = T._open_npz("topobathy.npz")
    lat_src, lon_src = src["latitude"].astype(np.float64), src["longitude"].astype(np.float64)
    assert np.ptp(np.diff(lat_src)) > 1e-4  # the source rows are not equally spaced in latitude
    ref = RegularGridInterpolator((lat_src, lon_src), src["topo"].astype(np.float64))
    lat_deg = np.degrees(np.asarray(vancouver.lat_rad))
    assert lat_deg[0] == pytest.approx(lat_src[0], abs=1e-9) and lat_deg[-1] == pytest.approx(lat_src[-1], abs=1e-9)
    np.testing.assert_allclose(np.diff(lat_deg), np.diff(lat_deg).mean(), atol=1e-12)
    np.testing.assert_allclose(np.degrees(np.asarray(vancouver.lon_rad)), lon_src - 360.0, atol=1e-4)
    ii, jj = np.meshgrid(np.arange(lat_deg.size), np.arange(lon_src.size), indexing="ij")
    expected = ref(np.stack([lat_deg[ii].ravel(), lon_src[jj].ravel()], axis=-1)).reshape(ii.shape)
    np.testing.assert_allclose(np.asarray(vancouver.elevation_m), expected, atol=1e-9)


@pytest.mark.parametrize("filename", ["jacksboro_fault_dem.npz", "topobathy.npz"])
def test_packaged_copy_equals_matplotlib_sample_data(filename):
    cbook = pytest.importorskip("matplotlib.cbook")
    try:
        path = cbook.get_sample_data(filename, asfileobj=False)
    except (OSError, ValueError):
        pytest.skip("matplotlib no longer ships this sample file")
    ours = T._open_npz(filename)
    with np.load(path) as theirs:
        assert sorted(theirs.files) == sorted(ours)
        for key in theirs.files:
            assert theirs[key].dtype == ours[key].dtype
            np.testing.assert_array_equal(theirs[key], ours[key])


@pytest.mark.parametrize("name", T.TERRAIN_NAMES)
def test_landmarks_lie_inside_their_terrain(name):
    grid = T.load_terrain(name)
    south, north, west, east = T.bounds_deg(grid)
    assert len(T.LANDMARKS[name]) >= 3
    for lm in T.LANDMARKS[name]:
        assert south <= lm.lat_deg <= north and west <= lm.lon_deg <= east, lm
        assert bool(T.inside(grid, math.radians(lm.lat_deg), math.radians(lm.lon_deg))), lm


def test_unknown_terrain_name_raises():
    with pytest.raises(ValueError, match=r"unknown terrain name 'alps'.*jacksboro"):
        T.load_terrain("alps")


# --- SRTM reader --------------------------------------------------------------------------


def _write_hgt(path, raw):
    np.asarray(raw, dtype=">i2").tofile(path)


def test_srtm_reader_puts_the_first_row_north_and_the_name_at_the_south_west_corner(tmp_path):
    side = 1201
    r, c = np.meshgrid(np.arange(side), np.arange(side), indexing="ij")
    raw = 1000 + 3 * c - 2 * r  # rises to the east, falls to the south (row 0 = north)
    path = tmp_path / "N36W085.hgt"
    _write_hgt(path, raw)
    grid = T.read_srtm_hgt(path)
    assert grid.name == "N36W085" and grid.shape == (side, side)
    assert T.bounds_deg(grid) == pytest.approx((36.0, 37.0, -85.0, -84.0), abs=1e-12)
    corners = {
        (37.0, -85.0): raw[0, 0],
        (37.0, -84.0): raw[0, -1],
        (36.0, -85.0): raw[-1, 0],
        (36.0, -84.0): raw[-1, -1],
    }
    for (la, lo), want in corners.items():
        assert float(T.height_m(grid, math.radians(la), math.radians(lo))) == pytest.approx(float(want), abs=1e-6)
    # a 3″ tile: the field is linear in (row, column), so bilinear is exact at any point
    la, lo = 36.0 + 0.3141, -85.0 + 0.2718
    want = 1000 + 3 * (lo + 85.0) * 1200 - 2 * (37.0 - la) * 1200
    assert float(T.height_m(grid, math.radians(la), math.radians(lo))) == pytest.approx(want, abs=1e-6)
    s = T.slope(grid, math.radians(la), math.radians(lo))
    assert float(s.north_m_per_m) > 0.0 and float(s.east_m_per_m) > 0.0
    np.testing.assert_array_equal(np.asarray(grid.terrain_type), T.LAND)


def test_srtm_southern_and_eastern_hemisphere_names(tmp_path):
    path = tmp_path / "s34e151.HGT"
    _write_hgt(path, np.zeros((1201, 1201)))
    assert T.bounds_deg(T.read_srtm_hgt(path)) == pytest.approx((-34.0, -33.0, 151.0, 152.0), abs=1e-12)


def test_srtm_voids_are_flagged_and_filled_from_their_neighbours(tmp_path):
    side = 1201
    rng = np.random.default_rng(7)
    raw = rng.integers(200, 400, (side, side))
    raw[500:505, 600:603] = T.SRTM_VOID
    raw[0, 0] = T.SRTM_VOID  # a void on the corner
    path = tmp_path / "N58E015.hgt"
    _write_hgt(path, raw)
    grid = T.read_srtm_hgt(path)
    t = np.asarray(grid.terrain_type)[::-1]  # back to the file's north-first rows
    e = np.asarray(grid.elevation_m)[::-1]
    void = raw == T.SRTM_VOID
    np.testing.assert_array_equal(t == T.VOID, void)
    np.testing.assert_array_equal(e[~void], raw[~void])
    ring = raw[499:506, 599:604]
    ring_valid = ring[ring != T.SRTM_VOID]
    assert np.all((e[void] >= ring_valid.min()) & (e[void] <= ring_valid.max()))
    assert e[0, 0] == pytest.approx(np.mean([raw[0, 1], raw[1, 0], raw[1, 1]]))
    zero = T.read_srtm_hgt(path, void_fill=0.0)
    np.testing.assert_array_equal(np.asarray(zero.elevation_m)[::-1][void], 0.0)


def test_srtm_bad_size_and_bad_name_raise(tmp_path):
    bad = tmp_path / "N36W085.hgt"
    _write_hgt(bad, np.zeros((100, 100)))
    with pytest.raises(ValueError, match=r"20000 bytes.*2884802 bytes \(1201×1201\)"):
        T.read_srtm_hgt(bad)
    named = tmp_path / "tile.hgt"
    _write_hgt(named, np.zeros((1201, 1201)))
    with pytest.raises(ValueError, match="N36W085"):
        T.read_srtm_hgt(named)
    with pytest.raises(ValueError, match="void_fill"):
        T.read_srtm_hgt(tmp_path / "N36W085.hgt", void_fill="nearest")


# --- from_numpy and input checks ----------------------------------------------------------


def test_from_numpy_with_north_first_rows_gives_the_same_grid():
    rng = np.random.default_rng(8)
    elev = rng.uniform(0.0, 500.0, (4, 6))
    south_first = T.from_numpy(elev, 10.0, 20.0, 0.5, 0.25)
    north_first = T.from_numpy(elev[::-1], 11.5, 20.0, -0.5, 0.25)
    for a, b in zip(jax.tree_util.tree_leaves(south_first), jax.tree_util.tree_leaves(north_first)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-15)
    np.testing.assert_allclose(np.degrees(np.asarray(south_first.lat_rad)), [10.0, 10.5, 11.0, 11.5], atol=1e-12)


def test_terrain_grid_is_a_pytree_with_static_name():
    grid = T.flat_terrain(5.0)
    leaves, treedef = jax.tree_util.tree_flatten(grid)
    assert all(isinstance(x, jax.Array) for x in leaves) and len(leaves) == 8
    assert jax.tree_util.tree_unflatten(treedef, leaves).name == "flat"


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: T.from_numpy(np.zeros(5), 0.0, 0.0, 1.0, 1.0), "elevation_m must be a 2-D array"),
        (lambda: T.from_numpy(np.zeros((1, 5)), 0.0, 0.0, 1.0, 1.0), "at least 2 rows"),
        (lambda: T.from_numpy(np.full((2, 2), np.nan), 0.0, 0.0, 1.0, 1.0), "elevation_m must be finite"),
        (lambda: T.from_numpy(np.zeros((2, 2)), 0.0, 0.0, 0.0, 1.0), "dlat_deg must be non-zero"),
        (lambda: T.from_numpy(np.zeros((3, 2)), 89.0, 0.0, 1.0, 1.0), r"latitudes must lie in \[−90°, 90°\]"),
        (lambda: T.from_numpy(np.zeros((2, 2)), 0.0, 0.0, 1.0, 1.0, np.zeros((2, 3), int)), "terrain_type must have"),
        (lambda: T.from_numpy(np.zeros((2, 2)), 0.0, 0.0, 1.0, 1.0, np.full((2, 2), 7)), r"unknown codes \[7\]"),
        (lambda: T.from_numpy(np.zeros((2, 2)), 0.0, 0.0, 1.0, 1.0, np.zeros((2, 2))), "integer codes"),
        (lambda: T.flat_terrain(0.0, (1.0, 0.0, 0.0, 1.0)), "south < north"),
        (lambda: T.flat_terrain(0.0, (0.0, 1.0, 0.0)), r"\(south, north, west, east\)"),
        (lambda: T.flat_terrain(0.0, shape=(1, 4)), "each ≥ 2"),
        (lambda: T.ridge_terrain(orientation="diagonal"), "orientation must be one of"),
        (lambda: T.ridge_terrain(width_m=0.0), "width_m must be > 0"),
        (lambda: T.plane_terrain("steep", 0.0), "north_slope must be a real number"),
    ],
)
def test_bad_inputs_raise_clear_value_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()
