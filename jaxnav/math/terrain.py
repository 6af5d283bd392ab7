"""Terrain database: gridded elevation and terrain type, bilinear ground height.

The closed-loop simulator keeps track of the ground below the aircraft — its
height and its type (thesis §1, §5.1). jaxnav stores a terrain as a regular
geodetic grid, :class:`TerrainGrid`, and reads it with

* :func:`height_m` — bilinear interpolation of the four surrounding grid
  heights (thesis (5.4); the thesis' database has a 50 m grid), branch-free
  and differentiable: its gradient with respect to latitude and longitude is
  the terrain slope;
* :func:`slope` — that gradient in metres per metre (north, east);
* :func:`terrain_type_at` — the type code of the nearest grid node;
* :func:`inside` — whether a point lies on the map (a traced point off the
  map is clamped to the edge by the lookups, so a caller flags leaving the
  map with this).

Points off the grid. The lookups take ``off_grid``:

* ``"raise"`` (the default): a *concrete* point (a Python number, a NumPy
  array, a JAX array outside ``jit``) off the grid raises ``ValueError``
  naming the point and the grid's bounds in degrees. A *traced* point (inside
  ``jit``, ``vmap``, ``grad``, ``lax.scan``) cannot be inspected: it is
  clamped to the nearest edge (constant extension, zero gradient across the
  edge), as with ``"clamp"``; use :func:`inside` for the in-grid flag.
* ``"clamp"``: every point off the grid is clamped to the nearest edge.

Whatever ``off_grid`` says, a concrete latitude or longitude that is not
finite, or that cannot be an angle in radians (|lat| > π/2, |lon| > 2π:
almost always degrees passed by mistake), raises ``ValueError``. These checks
run only on concrete values, so compiled code pays nothing for them.

Grid layout. Row ``i`` lies at latitude ``lat0 + i·dlat`` and column ``j`` at
longitude ``lon0 + j·dlon``, with ``dlat, dlon > 0``: row 0 is the *southern*
edge and column 0 the *western* edge (raster files that store the northern row
first are flipped on load). Because the spacing is regular, the cell holding a
point is found in O(1) from ``(lat − lat0)/dlat`` — no search.

Heights. Every data set shipped with or read by jaxnav gives heights above
mean sea level (orthometric heights). jaxnav treats them as heights above the
WGS-84 ellipsoid, the vertical datum of its navigation states; the geoid
undulation (about −30 m in Tennessee, about −17 m around Vancouver Island) is
ignored. A user who needs ellipsoidal heights adds the undulation to
``elevation_m`` before building the grid.

Terrain type codes (int8, :data:`TERRAIN_TYPES`):

====  ========  ========================================================
code  name      meaning
====  ========  ========================================================
0     water     sea or lake surface (``topobathy``: elevation < 0 m)
1     land      ground
2     void      no data in the source; height filled (see
                :func:`read_srtm_hgt`)
====  ========  ========================================================

Shipped data (``jaxnav/data/terrain/``, provenance in its ``README.txt``):
the two digital elevation models that matplotlib ships as sample data —
``jacksboro_fault_dem.npz`` (3 arc-second grid over the Cumberland Mountains
around Jacksboro, Tennessee) and ``topobathy.npz`` (topography and bathymetry
around Vancouver Island, British Columbia). Load them with
:func:`load_terrain`; named places on them are in :data:`LANDMARKS`.

Example:
    >>> import jax.numpy as jnp
    >>> from jaxnav.math import terrain
    >>> grid = terrain.plane_terrain(0.1, 0.0, height_m=500.0)
    >>> lat, lon = terrain.grid_center_rad(grid)
    >>> print(f"{float(terrain.height_m(grid, lat, lon)):.6f}")
    500.000000
    >>> s = terrain.slope(grid, lat, lon)
    >>> print(f"{float(s.north_m_per_m):.4f} {float(s.east_m_per_m):.4f}")
    0.1000 0.0000
"""

from __future__ import annotations

import dataclasses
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

__all__ = [
    "LAND",
    "LANDMARKS",
    "OFF_GRID_OPTIONS",
    "RIDGE_ORIENTATIONS",
    "SRTM_VOID",
    "TERRAIN_NAMES",
    "TERRAIN_TYPES",
    "VOID",
    "VOID_FILL_OPTIONS",
    "WATER",
    "Landmark",
    "TerrainGrid",
    "TerrainSlope",
    "bounds_deg",
    "flat_terrain",
    "from_numpy",
    "grid_center_rad",
    "height_m",
    "inside",
    "load_terrain",
    "plane_terrain",
    "read_srtm_hgt",
    "ridge_terrain",
    "slope",
    "terrain_type_at",
]

# --- terrain type codes ------------------------------------------------------------

WATER = 0
"""Terrain type code of water (sea, lake)."""
LAND = 1
"""Terrain type code of land."""
VOID = 2
"""Terrain type code of a cell without data in the source (height filled)."""

#: Terrain type code → name.
TERRAIN_TYPES = {WATER: "water", LAND: "land", VOID: "void"}

#: Names accepted by :func:`load_terrain`.
TERRAIN_NAMES = ("jacksboro", "vancouver")

#: Values of the lookups' ``off_grid`` option (module docs).
OFF_GRID_OPTIONS = ("raise", "clamp")


# --- pytrees -----------------------------------------------------------------------


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=[
        "lat0_rad",
        "lon0_rad",
        "dlat_rad",
        "dlon_rad",
        "lat_rad",
        "lon_rad",
        "elevation_m",
        "terrain_type",
    ],
    meta_fields=["name"],
)
@dataclasses.dataclass(frozen=True)
class TerrainGrid:
    """A terrain on a regular geodetic grid (a pytree; ``name`` is static).

    Build one with :func:`from_numpy`, :func:`load_terrain`,
    :func:`read_srtm_hgt` or the analytic terrains; the constructors check
    shapes and spacing. The array fields are traced leaves (so a grid can be
    passed through ``jit``/``vmap`` and differentiated with respect to
    ``elevation_m``); ``name`` is static metadata.

    Fields:
        lat0_rad: () latitude of row 0, the southern edge [rad], float64.
        lon0_rad: () longitude of column 0, the western edge [rad], float64.
        dlat_rad: () row spacing in latitude, > 0 [rad], float64.
        dlon_rad: () column spacing in longitude, > 0 [rad], float64.
        lat_rad: (n,) latitudes of the rows, ``lat0 + i·dlat``, increasing [rad].
        lon_rad: (m,) longitudes of the columns, ``lon0 + j·dlon``, increasing [rad].
        elevation_m: (n, m) terrain height at the nodes [m], float64 (see the
            module docs on the vertical datum).
        terrain_type: (n, m) int8 type code at the nodes (:data:`TERRAIN_TYPES`).
        name: static label of the terrain (str).
    """

    lat0_rad: jax.Array
    lon0_rad: jax.Array
    dlat_rad: jax.Array
    dlon_rad: jax.Array
    lat_rad: jax.Array
    lon_rad: jax.Array
    elevation_m: jax.Array
    terrain_type: jax.Array
    name: str = "terrain"

    @property
    def shape(self) -> tuple[int, int]:
        """(n, m): number of rows (latitudes) and columns (longitudes)."""
        return tuple(self.elevation_m.shape)


class TerrainSlope(NamedTuple):
    """Terrain gradient: rise of the ground per metre moved north / east [m/m]."""

    north_m_per_m: jax.Array
    east_m_per_m: jax.Array


class Landmark(NamedTuple):
    """A named place on a shipped terrain.

    Fields:
        name: place name.
        lat_deg: geodetic latitude [deg], north positive.
        lon_deg: longitude [deg], east positive.
        elevation_m: published elevation above mean sea level [m], or ``None``.
    """

    name: str
    lat_deg: float
    lon_deg: float
    elevation_m: float | None = None


# Coordinates and elevations: the infobox of each place's English Wikipedia
# article (which quotes the U.S. GNIS / Canadian Geographical Names Database).
#: Named places inside each shipped terrain, keyed like :func:`load_terrain`.
LANDMARKS: dict[str, tuple[Landmark, ...]] = {
    "jacksboro": (
        # Jacksboro, Tennessee: 36°19′53″N 84°11′20″W, 335 m.
        Landmark("Jacksboro, TN", 36.331511, -84.188793, 335.0),
        # Caryville, Tennessee: 36°19′12″N 84°12′58″W (36.319933, −84.216040), 333 m.
        Landmark("Caryville, TN", 36.319933, -84.216040, 333.0),
        # LaFollette, Tennessee: 36°22′30″N 84°7′39″W (36.375006, −84.127623), 327 m.
        Landmark("LaFollette, TN", 36.375006, -84.127623, 327.0),
        # Cross Mountain (Tennessee), summit "The Flag Pole": 36°11′54″N 84°13′50″W, 1077 m.
        Landmark("Cross Mountain", 36.19833, -84.23056, 1077.0),
    ),
    "vancouver": (
        # Victoria, British Columbia: 48°25′43″N 123°21′56″W, 23 m.
        Landmark("Victoria, BC", 48.42861, -123.36556, 23.0),
        # Nanaimo, British Columbia: 49°09′51″N 123°56′11″W.
        Landmark("Nanaimo, BC", 49.16417, -123.93639),
        # Vancouver, British Columbia: 49°15′39″N 123°06′50″W.
        Landmark("Vancouver, BC", 49.26083, -123.11389),
        # Mount Arrowsmith: 49°13′25″N 124°35′40″W, 1819 m.
        Landmark("Mount Arrowsmith", 49.22361, -124.59444, 1819.0),
    ),
}


# --- construction (host side, NumPy) ---------------------------------------------------


def _finite_float(name: str, value) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number; got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite; got {value!r}")
    return out


def _check_bounds(bounds) -> tuple[float, float, float, float]:
    try:
        vals = tuple(_finite_float("bounds_deg", b) for b in bounds)
    except TypeError:
        raise ValueError(f"bounds_deg must be (south, north, west, east) in degrees; got {bounds!r}") from None
    if len(vals) != 4:
        raise ValueError(f"bounds_deg must be (south, north, west, east) in degrees; got {bounds!r}")
    south, north, west, east = vals
    if not (-90.0 <= south < north <= 90.0):
        raise ValueError(f"bounds_deg must have −90 ≤ south < north ≤ 90; got south={south}, north={north}")
    if not (west < east and east - west <= 360.0):
        raise ValueError(f"bounds_deg must have west < east, at most 360° apart; got west={west}, east={east}")
    return vals


def _check_shape(shape) -> tuple[int, int]:
    try:
        n, m = (int(s) for s in shape)
    except (TypeError, ValueError):
        raise ValueError(f"shape must be (rows, columns), each ≥ 2; got {shape!r}") from None
    if n < 2 or m < 2:
        raise ValueError(f"shape must be (rows, columns), each ≥ 2; got {shape!r}")
    return n, m


_MIN_SPACING_RAD = 1e-12  # about 6 µm: below it the fractional index (l − l0)/Δl loses all meaning


def from_numpy(
    elevation_m,
    lat0_deg,
    lon0_deg,
    dlat_deg,
    dlon_deg,
    terrain_type=None,
    *,
    name: str = "custom",
) -> TerrainGrid:
    """Build a :class:`TerrainGrid` from an elevation array and its grid geometry.

    Node (i, j) of ``elevation_m`` lies at latitude ``lat0_deg + i·dlat_deg``
    and longitude ``lon0_deg + j·dlon_deg``. A negative spacing means the rows
    (columns) run south-ward (west-ward), as in most raster files whose first
    row is the northern one; the arrays are then flipped so that the stored
    grid always runs south → north and west → east.

    Args:
        elevation_m: (n, m) array of heights [m], n, m ≥ 2, all finite.
        lat0_deg: latitude of row 0 [deg].
        lon0_deg: longitude of column 0 [deg].
        dlat_deg: latitude step from one row to the next [deg], non-zero.
        dlon_deg: longitude step from one column to the next [deg], non-zero.
        terrain_type: optional (n, m) integer array of type codes
            (:data:`TERRAIN_TYPES`); ``None`` makes every node land.
        name: label of the terrain (static metadata).

    Returns:
        The :class:`TerrainGrid` (float64 geometry and heights, int8 types).

    Raises:
        ValueError: on a wrong shape, non-finite heights, zero spacing, a grid
        reaching past ±90° latitude or unknown type codes.
    """
    elev = np.array(elevation_m, dtype=np.float64)
    if elev.ndim != 2 or elev.shape[0] < 2 or elev.shape[1] < 2:
        raise ValueError(f"elevation_m must be a 2-D array with at least 2 rows and 2 columns; got shape {elev.shape}")
    if not np.all(np.isfinite(elev)):
        raise ValueError("elevation_m must be finite everywhere (fill voids first, see read_srtm_hgt)")
    lat0 = _finite_float("lat0_deg", lat0_deg)
    lon0 = _finite_float("lon0_deg", lon0_deg)
    dlat = _finite_float("dlat_deg", dlat_deg)
    dlon = _finite_float("dlon_deg", dlon_deg)
    for arg, step in (("dlat_deg", dlat), ("dlon_deg", dlon)):
        if not abs(math.radians(step)) >= _MIN_SPACING_RAD:
            raise ValueError(f"{arg} must be non-zero, at least {math.degrees(_MIN_SPACING_RAD):.3g}° in size; got {step!r}")
    if terrain_type is None:
        ttype = np.full(elev.shape, LAND, dtype=np.int8)
    else:
        raw = np.asarray(terrain_type)
        if raw.shape != elev.shape:
            raise ValueError(f"terrain_type must have the shape of elevation_m {elev.shape}; got {raw.shape}")
        if not np.issubdtype(raw.dtype, np.integer):
            raise ValueError(f"terrain_type must hold integer codes; got dtype {raw.dtype}")
        unknown = sorted(set(np.unique(raw).tolist()) - set(TERRAIN_TYPES))
        if unknown:
            raise ValueError(f"terrain_type holds unknown codes {unknown}; allowed: {TERRAIN_TYPES}")
        ttype = raw.astype(np.int8)
    n, m = elev.shape
    if dlat < 0.0:  # rows run north → south: flip to south → north
        lat0, dlat = lat0 + (n - 1) * dlat, -dlat
        elev, ttype = elev[::-1], ttype[::-1]
    if dlon < 0.0:
        lon0, dlon = lon0 + (m - 1) * dlon, -dlon
        elev, ttype = elev[:, ::-1], ttype[:, ::-1]
    lat_last = lat0 + (n - 1) * dlat
    if lat0 < -90.0 - 1e-9 or lat_last > 90.0 + 1e-9:
        raise ValueError(f"the grid's latitudes must lie in [−90°, 90°]; got {lat0}° … {lat_last}°")
    if (m - 1) * dlon > 360.0 + 1e-9:
        raise ValueError(f"the grid's longitudes span more than 360°: {(m - 1) * dlon}°")
    lat0_r, dlat_r = math.radians(lat0), math.radians(dlat)
    lon0_r, dlon_r = math.radians(lon0), math.radians(dlon)
    f64 = functools.partial(jnp.asarray, dtype=jnp.float64)
    return TerrainGrid(
        lat0_rad=f64(lat0_r),
        lon0_rad=f64(lon0_r),
        dlat_rad=f64(dlat_r),
        dlon_rad=f64(dlon_r),
        lat_rad=f64(lat0_r + dlat_r * np.arange(n, dtype=np.float64)),
        lon_rad=f64(lon0_r + dlon_r * np.arange(m, dtype=np.float64)),
        elevation_m=f64(np.ascontiguousarray(elev)),
        terrain_type=jnp.asarray(np.ascontiguousarray(ttype), dtype=jnp.int8),
        name=str(name),
    )


def _grid_from_bounds(func, bounds, shape, name) -> TerrainGrid:
    south, north, west, east = _check_bounds(bounds)
    n, m = _check_shape(shape)
    lat_deg = np.linspace(south, north, n)
    lon_deg = np.linspace(west, east, m)
    elev = func(np.radians(lat_deg)[:, None], np.radians(lon_deg)[None, :])
    elev = np.broadcast_to(np.asarray(elev, dtype=np.float64), (n, m))
    return from_numpy(elev, south, west, (north - south) / (n - 1), (east - west) / (m - 1), name=name)


_DEFAULT_BOUNDS_DEG = (58.0, 58.5, 15.0, 16.0)  # a half-degree by one-degree patch near Linköping


def flat_terrain(height_m=0.0, bounds_deg=_DEFAULT_BOUNDS_DEG, *, shape=(2, 2)) -> TerrainGrid:
    """A flat terrain of constant height, all land (for tests and open-sea runs).

    h(l, λ) = height_m.

    Args:
        height_m: ground height [m].
        bounds_deg: (south, north, west, east) edges of the grid [deg].
        shape: (rows, columns) of the grid, each ≥ 2.

    Returns:
        The :class:`TerrainGrid`, named ``"flat"``.
    """
    h = _finite_float("height_m", height_m)
    return _grid_from_bounds(lambda lat, lon: h + 0.0 * (lat + lon), bounds_deg, shape, "flat")


def _center_scale(bounds) -> tuple[float, float, float, float]:
    south, north, west, east = _check_bounds(bounds)
    lat_c, lon_c = math.radians(0.5 * (south + north)), math.radians(0.5 * (west + east))
    scale = earth.north_east_m_per_rad(lat_c, 0.0)
    return lat_c, lon_c, float(scale.north_m_per_rad), float(scale.east_m_per_rad)


def plane_terrain(
    north_slope,
    east_slope,
    *,
    height_m=0.0,
    bounds_deg=_DEFAULT_BOUNDS_DEG,
    shape=(5, 7),
) -> TerrainGrid:
    """A tilted plane: height linear in latitude and longitude (bilinear-exact check).

    h(l, λ) = h0 + s_N (l − l_c) M(l_c) + s_E (λ − λ_c) N(l_c) cos l_c

    with (l_c, λ_c) the centre of ``bounds_deg`` and M, N the WGS-84 meridian
    and prime-vertical radii there (:func:`jaxnav.math.earth.north_east_m_per_rad`
    at zero height). The height is linear in (l, λ), so bilinear
    interpolation (thesis (5.4)) reproduces it exactly everywhere on the grid;
    :func:`slope` returns (s_N, s_E) at the centre (and values within the
    radius ratio, ≲ 1 %, elsewhere).

    Args:
        north_slope: s_N, rise per metre moved north [m/m].
        east_slope: s_E, rise per metre moved east [m/m].
        height_m: h0, height at the centre [m].
        bounds_deg: (south, north, west, east) edges of the grid [deg].
        shape: (rows, columns) of the grid, each ≥ 2.

    Returns:
        The :class:`TerrainGrid`, named ``"plane"``.
    """
    s_n = _finite_float("north_slope", north_slope)
    s_e = _finite_float("east_slope", east_slope)
    h0 = _finite_float("height_m", height_m)
    lat_c, lon_c, m_n, m_e = _center_scale(bounds_deg)
    return _grid_from_bounds(
        lambda lat, lon: h0 + s_n * (lat - lat_c) * m_n + s_e * (lon - lon_c) * m_e, bounds_deg, shape, "plane"
    )


#: Allowed values of ``orientation`` in :func:`ridge_terrain`.
RIDGE_ORIENTATIONS = ("north-south", "east-west")


def ridge_terrain(
    peak_m=1000.0,
    *,
    width_m=2000.0,
    base_m=0.0,
    orientation: str = "north-south",
    bounds_deg=_DEFAULT_BOUNDS_DEG,
    shape=(101, 201),
) -> TerrainGrid:
    """A straight Gaussian ridge across the grid centre (terrain for GCAS tests).

    h = base + peak · exp(−x² / (2 w²))

    where x is the distance [m] from the ridge line through the centre of
    ``bounds_deg``: x = (λ − λ_c) N(l_c) cos l_c for a north-south ridge and
    x = (l − l_c) M(l_c) for an east-west ridge (radii at the centre, as in
    :func:`plane_terrain`). Choose ``shape`` so that the grid spacing is well
    below ``width_m`` (the default grid has about 340 m by 330 m cells for a
    2 km wide ridge).

    Args:
        peak_m: ridge height above the base [m].
        width_m: w, the Gaussian's standard deviation across the ridge [m], > 0.
        base_m: height of the surrounding plain [m].
        orientation: ``"north-south"`` (an aircraft flying east meets it) or
            ``"east-west"``; static option.
        bounds_deg: (south, north, west, east) edges of the grid [deg].
        shape: (rows, columns) of the grid, each ≥ 2.

    Returns:
        The :class:`TerrainGrid`, named ``"ridge"``.
    """
    if orientation not in RIDGE_ORIENTATIONS:
        raise ValueError(f"orientation must be one of {RIDGE_ORIENTATIONS}; got {orientation!r}")
    peak = _finite_float("peak_m", peak_m)
    width = _finite_float("width_m", width_m)
    if width <= 0.0:
        raise ValueError(f"width_m must be > 0; got {width_m!r}")
    base = _finite_float("base_m", base_m)
    lat_c, lon_c, m_n, m_e = _center_scale(bounds_deg)

    def func(lat, lon):
        x = (lon - lon_c) * m_e + 0.0 * lat if orientation == "north-south" else (lat - lat_c) * m_n + 0.0 * lon
        return base + peak * np.exp(-0.5 * (x / width) ** 2)

    return _grid_from_bounds(func, bounds_deg, shape, "ridge")


# --- shipped data -----------------------------------------------------------------------

_DATA_FILES = {"jacksboro": "jacksboro_fault_dem.npz", "vancouver": "topobathy.npz"}


def _open_npz(filename: str) -> dict[str, np.ndarray]:
    """The arrays of a shipped file; falls back to matplotlib's own copy."""
    resource = importlib.resources.files("jaxnav") / "data" / "terrain" / filename
    try:
        with resource.open("rb") as stream, np.load(stream) as data:
            return {k: np.array(data[k]) for k in data.files}
    except FileNotFoundError:
        from matplotlib import cbook  # matplotlib is a run-time dependency of jaxnav

        with np.load(cbook.get_sample_data(filename, asfileobj=False)) as data:
            return {k: np.array(data[k]) for k in data.files}


def _jacksboro() -> TerrainGrid:
    d = _open_npz(_DATA_FILES["jacksboro"])
    elev = d["elevation"]  # (344, 403) int16 metres, first row = northern row
    n, m = elev.shape
    dlat, dlon = float(d["dy"]), float(d["dx"])  # 3 arc-seconds
    # The file's ``xmin``/``xmax`` and ``ymax`` are outer cell edges (they lie
    # half a 3″ post from whole multiples of 3″, and xmax − xmin = m·dx). Its
    # ``ymin`` (36.7329°) equals ymax + n·dy, i.e. it lies *north* of ymax; the
    # grid's true southern edge is ymax − n·dy. Checked against the landscape:
    # the grid's highest sample (1076 m) then falls at 36.198°N 84.231°W, the
    # published summit of Cross Mountain (1077 m, 36°11′54″N 84°13′50″W), and
    # Jacksboro, Caryville and LaFollette get their published elevations.
    north_edge = float(d["ymax"])
    west_edge = float(d["xmin"])
    lat_north_row = north_edge - 0.5 * dlat
    lon_west_col = west_edge + 0.5 * dlon
    return from_numpy(elev.astype(np.float64), lat_north_row, lon_west_col, -dlat, dlon, name="jacksboro")


def _vancouver() -> TerrainGrid:
    d = _open_npz(_DATA_FILES["vancouver"])
    topo = d["topo"].astype(np.float64)  # (91, 120) metres, first row = southern row
    lat_src = d["latitude"].astype(np.float64)  # (91,) deg, Mercator-spaced
    lon_src = d["longitude"].astype(np.float64)  # (120,) deg east, 234.0167 … 237.9834
    m = lon_src.size
    # Columns: 1′ + k·2′ east of 234°, to float32 rounding (< 1e-4°).
    dlon = 2.0 / 60.0
    lon0 = np.round((lon_src[0] - 1.0 / 60.0) / dlon) * dlon + 1.0 / 60.0 - 360.0
    if np.max(np.abs(lon0 + 360.0 + dlon * np.arange(m) - lon_src)) > 1e-4:
        raise ValueError("topobathy.npz: longitudes are not on the expected 2′ grid")
    # Rows are equally spaced in the Mercator ordinate, not in latitude; resample
    # each column linearly in latitude onto as many equally spaced rows.
    n = lat_src.size
    lat_reg = np.linspace(lat_src[0], lat_src[-1], n)
    k = np.clip(np.searchsorted(lat_src, lat_reg, side="right") - 1, 0, n - 2)
    t = ((lat_reg - lat_src[k]) / (lat_src[k + 1] - lat_src[k]))[:, None]
    elev = (1.0 - t) * topo[k] + t * topo[k + 1]
    ttype = np.where(elev < 0.0, WATER, LAND).astype(np.int8)
    return from_numpy(elev, lat_reg[0], lon0, (lat_reg[-1] - lat_reg[0]) / (n - 1), dlon, ttype, name="vancouver")


@functools.lru_cache(maxsize=None)
def load_terrain(name: str) -> TerrainGrid:
    """Load a shipped terrain by name.

    * ``"jacksboro"``: matplotlib's ``jacksboro_fault_dem.npz``, 344 × 403
      posts at 3″ (≈ 93 m north-south, ≈ 75 m east-west), 36.160°…36.446°N,
      84.413°…84.078°W, heights 236…1076 m, all land. The file's southern
      bound is mis-stated; jaxnav places the grid from its northern, western
      and eastern bounds (see ``jaxnav/data/terrain/README.txt``).
    * ``"vancouver"``: matplotlib's ``topobathy.npz``, 91 × 120 nodes,
      48.016°…49.984°N, 125.983°…122.017°W, heights −1437…2205 m; water
      (code 0) where the height is below 0 m, land elsewhere. Its rows are
      equally spaced in the Mercator ordinate; jaxnav resamples each column
      linearly in latitude onto 91 equally spaced rows (≈ 1.31′).

    The arrays come from ``jaxnav/data/terrain``; if that copy is missing,
    from matplotlib's sample data. Results are cached.

    Args:
        name: one of :data:`TERRAIN_NAMES`.

    Returns:
        The :class:`TerrainGrid`.

    Raises:
        ValueError: for an unknown name.
    """
    if name == "jacksboro":
        return _jacksboro()
    if name == "vancouver":
        return _vancouver()
    raise ValueError(f"unknown terrain name {name!r}; allowed: {TERRAIN_NAMES}")


# --- SRTM tiles ---------------------------------------------------------------------

_HGT_NAME = re.compile(r"^([NS])(\d{2})([EW])(\d{3})\.hgt$", re.IGNORECASE)
_HGT_SIZES = {1201: 3, 3601: 1}  # samples per side → arc-seconds
SRTM_VOID = -32768
"""Value of a void (no data) sample in an SRTM ``.hgt`` file."""
#: Allowed values of ``void_fill`` in :func:`read_srtm_hgt` besides a number.
VOID_FILL_OPTIONS = ("neighbours",)


def _fill_voids_by_neighbours(elev: np.ndarray, void: np.ndarray) -> np.ndarray:
    """Fill void cells from the rim inward with the mean of their valid 8-neighbours."""
    elev = np.where(void, 0.0, elev)
    valid = ~void
    while not valid.all():
        total = np.zeros_like(elev)
        count = np.zeros(elev.shape, dtype=np.int64)
        padded_e = np.pad(np.where(valid, elev, 0.0), 1)
        padded_v = np.pad(valid, 1)
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                if di == 0 and dj == 0:
                    continue
                sl = (slice(1 + di, padded_e.shape[0] - 1 + di), slice(1 + dj, padded_e.shape[1] - 1 + dj))
                total += padded_e[sl]
                count += padded_v[sl]
        ring = ~valid & (count > 0)
        elev = np.where(ring, total / np.maximum(count, 1), elev)
        valid = valid | ring
    return elev


def read_srtm_hgt(path, *, void_fill="neighbours", name: str | None = None) -> TerrainGrid:
    """Read an SRTM ``.hgt`` elevation tile.

    Format (NASA/USGS SRTM documentation): a square array of big-endian
    signed 16-bit heights in metres above mean sea level (EGM96 geoid), 1201 ×
    1201 samples (3 arc-second) or 3601 × 3601 (1 arc-second), no header. The
    first row is the northern edge; samples sit on whole multiples of the
    spacing and the edge rows and columns overlap the neighbouring tiles. The
    file name gives the south-west corner: ``N36W085.hgt`` covers 36°…37°N,
    85°…84°W. Voids are ``-32768``.

    Void policy: void samples are typed :data:`VOID`; their heights are filled
    from the rim of each void inward, each with the mean of its already-valid
    eight neighbours (``void_fill="neighbours"``, the default), or set to a
    given number of metres (``void_fill=0.0``, say). All heights are treated as
    heights above the ellipsoid (see the module docs).

    Args:
        path: path of the ``.hgt`` file; its name must follow the SRTM pattern.
        void_fill: ``"neighbours"`` or a finite height [m] for void samples.
        name: label of the terrain; default the file's stem (``"N36W085"``).

    Returns:
        The :class:`TerrainGrid`, rows south → north.

    Raises:
        ValueError: for a file name not of the form ``N36W085.hgt``, a size
        that is neither 1201² nor 3601² samples, a bad ``void_fill`` or a tile
        holding only voids.
    """
    base = os.path.basename(os.fspath(path))
    match = _HGT_NAME.match(base)
    if match is None:
        raise ValueError(f"SRTM file name must look like 'N36W085.hgt' (south-west corner); got {base!r}")
    ns, lat_s, ew, lon_s = match.groups()
    lat_sw = float(lat_s) * (1.0 if ns.upper() == "N" else -1.0)
    lon_sw = float(lon_s) * (1.0 if ew.upper() == "E" else -1.0)
    if isinstance(void_fill, str):
        if void_fill not in VOID_FILL_OPTIONS:
            raise ValueError(f"void_fill must be one of {VOID_FILL_OPTIONS} or a height in metres; got {void_fill!r}")
        fill_value = None
    else:
        fill_value = _finite_float("void_fill", void_fill)
    n_bytes = os.path.getsize(path)
    side = {2 * s * s: s for s in _HGT_SIZES}.get(n_bytes)
    if side is None:
        allowed = ", ".join(f"{2 * s * s} bytes ({s}×{s})" for s in _HGT_SIZES)
        raise ValueError(f"SRTM file {base!r} has {n_bytes} bytes; allowed: {allowed}")
    raw = np.fromfile(path, dtype=">i2").reshape(side, side)
    void = raw == SRTM_VOID
    if void.all():
        raise ValueError(f"SRTM file {base!r} holds only voids")
    elev = raw.astype(np.float64)
    if void.any():
        elev = _fill_voids_by_neighbours(elev, void) if fill_value is None else np.where(void, fill_value, elev)
    ttype = np.where(void, VOID, LAND).astype(np.int8)
    step = 1.0 / (side - 1)
    return from_numpy(
        elev, lat_sw + 1.0, lon_sw, -step, step, ttype, name=base[:-4] if name is None else str(name)
    )


# --- lookups (traced; jit/vmap/grad-safe) ---------------------------------------------------

_LAT_LIMIT_RAD = 0.5 * math.pi
_LON_LIMIT_RAD = 2.0 * math.pi


def _check_lookup(func: str, grid, lat_rad, lon_rad, off_grid: str | None) -> None:
    """Host-side checks of a lookup's arguments (module docs); traced values pass unchecked.

    Raises ``ValueError`` for a grid that is not a :class:`TerrainGrid`, an
    unknown ``off_grid``, a concrete non-finite or non-radian coordinate and,
    with ``off_grid="raise"``, a concrete point off the grid (the bounds are
    those of :func:`inside`, so a point that :func:`inside` accepts passes).
    """
    if not isinstance(grid, TerrainGrid):
        raise ValueError(f"{func}: grid must be a jaxnav.math.terrain.TerrainGrid; got {type(grid).__name__}")
    if off_grid is not None and (not isinstance(off_grid, str) or off_grid not in OFF_GRID_OPTIONS):
        raise ValueError(f"{func}: off_grid must be one of {OFF_GRID_OPTIONS}; got {off_grid!r}")
    values = {}
    for name, x, limit, text in (
        ("lat_rad", lat_rad, _LAT_LIMIT_RAD, "[-pi/2, pi/2]"),
        ("lon_rad", lon_rad, _LON_LIMIT_RAD, "[-2 pi, 2 pi]"),
    ):
        v = concrete(x)
        if v is None:
            continue
        if not (np.issubdtype(v.dtype, np.floating) or np.issubdtype(v.dtype, np.integer)):
            raise ValueError(f"{func}: {name} must be a real number [rad]; got dtype {v.dtype}")
        v = v.astype(np.float64)
        bad = ~np.isfinite(v)
        if np.any(bad):
            raise ValueError(f"{func}: {name} must be finite [rad]; got {float(v[bad].flat[0])!r}")
        big = np.abs(v) > limit
        if np.any(big):
            raise ValueError(
                f"{func}: {name} = {float(v[big].flat[0])!r} is outside {text}: angles are in "
                "radians; did you pass degrees?"
            )
        values[name] = v
    if off_grid != "raise" or len(values) != 2:
        return
    geometry = [concrete(x) for x in (grid.lat0_rad, grid.dlat_rad, grid.lon0_rad, grid.dlon_rad)]
    if any(g is None for g in geometry):
        return
    lat0, dlat, lon0, dlon = (np.float64(g) for g in geometry)
    n, m = grid.shape
    lat_n, lon_e = lat0 + float(n - 1) * dlat, lon0 + float(m - 1) * dlon  # as in inside()
    try:
        la, lo = np.broadcast_arrays(values["lat_rad"], values["lon_rad"])
    except ValueError:
        return  # shapes that do not broadcast: JAX reports them
    off = ~((la >= lat0) & (la <= lat_n) & (lo >= lon0) & (lo <= lon_e))
    if np.any(off):
        k = np.flatnonzero(off.ravel())[0]
        raise ValueError(
            f"{func}: the point lat {math.degrees(la.ravel()[k]):.6f}°, lon {math.degrees(lo.ravel()[k]):.6f}° "
            f"lies off the terrain grid {grid.name!r} ({math.degrees(lat0):.6f}…{math.degrees(lat_n):.6f} °N, "
            f"{math.degrees(lon0):.6f}…{math.degrees(lon_e):.6f} °E); allowed: a point on the grid "
            "(check with jaxnav.math.terrain.inside), or off_grid='clamp' to hold the edge value"
        )



def _fractional_index(grid: TerrainGrid, lat_rad, lon_rad):
    lat = jnp.asarray(lat_rad, dtype=jnp.float64)
    lon = jnp.asarray(lon_rad, dtype=jnp.float64)
    n, m = grid.shape
    u = jnp.clip((lat - grid.lat0_rad) / grid.dlat_rad, 0.0, float(n - 1))
    v = jnp.clip((lon - grid.lon0_rad) / grid.dlon_rad, 0.0, float(m - 1))
    return u, v


def _bilinear(grid: TerrainGrid, lat_rad, lon_rad):
    """Height and its derivatives with respect to the fractional row/column indices."""
    u, v = _fractional_index(grid, lat_rad, lon_rad)
    n, m = grid.shape
    i_f = jnp.clip(jnp.floor(u), 0.0, float(n - 2))
    j_f = jnp.clip(jnp.floor(v), 0.0, float(m - 2))
    t = u - i_f  # fraction north of row i, in [0, 1]
    s = v - j_f  # fraction east of column j, in [0, 1]
    i = i_f.astype(jnp.int32)
    j = j_f.astype(jnp.int32)
    e = grid.elevation_m
    h_sw, h_se = e[i, j], e[i, j + 1]
    h_nw, h_ne = e[i + 1, j], e[i + 1, j + 1]
    h_w = h_sw + (h_nw - h_sw) * t  # west column, interpolated north-south
    h_e = h_se + (h_ne - h_se) * t  # east column
    h = h_w + (h_e - h_w) * s
    dh_dt = (h_nw - h_sw) + ((h_ne - h_se) - (h_nw - h_sw)) * s
    dh_ds = h_e - h_w
    return h, dh_dt, dh_ds


def height_m(grid: TerrainGrid, lat_rad, lon_rad, *, off_grid: str = "raise") -> jax.Array:
    """Ground height below a point by bilinear interpolation (thesis (5.4)).

    With the four surrounding nodes h11 (upper left, north-west), h12 (upper
    right), h21 (lower left, south-west), h22 (lower right) and the point's
    fractions t = (l − l_i)/Δl north of the southern row and s = (λ − λ_j)/Δλ
    east of the western column,

        h_W = h21 + (h11 − h21) t,   h_E = h22 + (h12 − h22) t
        h   = h_W + (h_E − h_W) s

    — the thesis' (5.4), written there with the distances d1, d2 on its 50 m
    grid. Grid nodes are reproduced exactly. Off the grid a concrete point
    raises and a traced one is clamped to the nearest edge (constant
    extension; zero gradient across the edge; module docs, ``off_grid``):
    use :func:`inside` to flag leaving the map. The gradient with respect to
    ``lat_rad``/``lon_rad`` is the slope of the bilinear surface (one-sided,
    from the northern/eastern cell, on a grid line).

    Args:
        grid: the :class:`TerrainGrid`.
        lat_rad: geodetic latitude l [rad] (scalar; ``vmap`` for batches).
        lon_rad: longitude λ [rad], in the grid's longitude range (no wrap).
        off_grid: ``"raise"`` (a concrete point off the grid raises; a
            traced one is clamped) or ``"clamp"`` (module docs).

    Returns:
        Terrain height [m], float64.

    Raises:
        ValueError: for a concrete coordinate that is not finite or not in
            radians (|lat| > π/2, |lon| > 2π), or, with ``off_grid="raise"``,
            a concrete point off the grid (naming the point and the grid's
            bounds in degrees).
    """
    _check_lookup("height_m", grid, lat_rad, lon_rad, off_grid)
    return _bilinear(grid, lat_rad, lon_rad)[0]


def slope(grid: TerrainGrid, lat_rad, lon_rad, *, off_grid: str = "raise") -> TerrainSlope:
    """Terrain gradient in metres of rise per metre moved north and east.

    ∂h/∂x_N = (∂h/∂l) / (M + h),   ∂h/∂x_E = (∂h/∂λ) / ((N + h) cos l)

    with ∂h/∂l, ∂h/∂λ the derivatives of the bilinear surface of
    :func:`height_m` (thesis (5.4)) and the metres-per-radian scales of
    :func:`jaxnav.math.earth.north_east_m_per_rad` (thesis (4.6), exact WGS-84
    radii) at the terrain height. Zero across a clamped edge outside the grid.

    Args:
        grid: the :class:`TerrainGrid`.
        lat_rad: geodetic latitude l [rad].
        lon_rad: longitude λ [rad].
        off_grid: ``"raise"`` or ``"clamp"``, as in :func:`height_m`.

    Returns:
        :class:`TerrainSlope` (north_m_per_m, east_m_per_m).

    Raises:
        ValueError: as :func:`height_m`.
    """
    _check_lookup("slope", grid, lat_rad, lon_rad, off_grid)
    lat = jnp.asarray(lat_rad, dtype=jnp.float64)
    lon = jnp.asarray(lon_rad, dtype=jnp.float64)
    h, dh_dt, dh_ds = _bilinear(grid, lat, lon)
    n, m = grid.shape
    u_raw = (lat - grid.lat0_rad) / grid.dlat_rad
    v_raw = (lon - grid.lon0_rad) / grid.dlon_rad
    on_lat = (u_raw >= 0.0) & (u_raw <= float(n - 1))
    on_lon = (v_raw >= 0.0) & (v_raw <= float(m - 1))
    dh_dlat = jnp.where(on_lat, dh_dt / grid.dlat_rad, 0.0)
    dh_dlon = jnp.where(on_lon, dh_ds / grid.dlon_rad, 0.0)
    scale = earth.north_east_m_per_rad(lat, h)
    return TerrainSlope(dh_dlat / scale.north_m_per_rad, dh_dlon / scale.east_m_per_rad)


def terrain_type_at(grid: TerrainGrid, lat_rad, lon_rad, *, off_grid: str = "raise") -> jax.Array:
    """Terrain type code of the grid node nearest to a point (clamped to the grid).

    i = round((l − l0)/Δl), j = round((λ − λ0)/Δλ), each clipped to the grid;
    returns ``terrain_type[i, j]`` (codes in :data:`TERRAIN_TYPES`). Nearest
    node in index space: the thesis colours its map by terrain type at the
    terrain grid's resolution (§5.1).

    Args:
        grid: the :class:`TerrainGrid`.
        lat_rad: geodetic latitude [rad].
        lon_rad: longitude [rad].
        off_grid: ``"raise"`` or ``"clamp"``, as in :func:`height_m`.

    Returns:
        int8 type code.

    Raises:
        ValueError: as :func:`height_m`.
    """
    _check_lookup("terrain_type_at", grid, lat_rad, lon_rad, off_grid)
    u, v = _fractional_index(grid, lat_rad, lon_rad)
    return grid.terrain_type[jnp.round(u).astype(jnp.int32), jnp.round(v).astype(jnp.int32)]


def inside(grid: TerrainGrid, lat_rad, lon_rad) -> jax.Array:
    """Whether a point lies on the grid (edges included).

    l0 ≤ l ≤ l0 + (n − 1)Δl  and  λ0 ≤ λ ≤ λ0 + (m − 1)Δλ

    Args:
        grid: the :class:`TerrainGrid`.
        lat_rad: geodetic latitude [rad].
        lon_rad: longitude [rad].

    Returns:
        bool; ``False`` where :func:`height_m` raises (concrete point) or
        clamps to the edge (traced point).

    Raises:
        ValueError: for a concrete coordinate that is not finite or not in
            radians (|lat| > π/2, |lon| > 2π: did you pass degrees?).
    """
    _check_lookup("inside", grid, lat_rad, lon_rad, None)
    lat = jnp.asarray(lat_rad, dtype=jnp.float64)
    lon = jnp.asarray(lon_rad, dtype=jnp.float64)
    n, m = grid.shape
    return (
        (lat >= grid.lat0_rad)
        & (lat <= grid.lat0_rad + float(n - 1) * grid.dlat_rad)
        & (lon >= grid.lon0_rad)
        & (lon <= grid.lon0_rad + float(m - 1) * grid.dlon_rad)
    )


# --- small helpers (host side) -------------------------------------------------------


def bounds_deg(grid: TerrainGrid) -> tuple[float, float, float, float]:
    """(south, north, west, east) of the grid's outer nodes [deg], as Python floats.

    Args:
        grid: the :class:`TerrainGrid`.
    """
    lat = np.degrees(np.asarray(grid.lat_rad))
    lon = np.degrees(np.asarray(grid.lon_rad))
    return float(lat[0]), float(lat[-1]), float(lon[0]), float(lon[-1])


def grid_center_rad(grid: TerrainGrid) -> tuple[jax.Array, jax.Array]:
    """(latitude, longitude) of the grid's centre [rad].

    Args:
        grid: the :class:`TerrainGrid`.
    """
    return 0.5 * (grid.lat_rad[0] + grid.lat_rad[-1]), 0.5 * (grid.lon_rad[0] + grid.lon_rad[-1])
