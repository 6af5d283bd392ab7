"""Evaluation plots of a flight, a plan and a Monte Carlo study (thesis §5.3, App. B §5).

The thesis' Evaluation Tool (``evalgui``) plots, after a run, the data the
simulator exported:

* **error plots** (App. B §5.1, first three buttons): position, attitude and
  velocity component-wise, true against estimated or as errors —
  :func:`plot_nav_errors` (the external INS' errors of a
  :class:`jaxnav.sim.SimLog`) and :func:`plot_true_vs_estimated` (any
  estimate against the truth, e.g. a filter-corrected INS);
* the **position plot** (App. B §5.1, fourth button, Fig. 5.1): a horizontal
  plot of the true position, the estimated position and the preliminary
  flight path (thesis §5.1, :mod:`jaxnav.planning`) over the map —
  :func:`plot_map`; jaxnav adds a 3-D view, :func:`plot_3d`, and the
  altitude profile with the planner's warnings, :func:`plot_altitude`;
* the **GCAS evaluation plot** (App. B §5.2, Fig. 5.2): terrain profile,
  trajectory height and the periods in which GCAS (thesis §4.2.2) had
  control — :func:`plot_gcas`;
* the Monte Carlo RMS estimates of ``batchsim`` (App. B §4.2) —
  :func:`plot_mc_rms` (RMS, mean ± σ, percentile fans of a
  :class:`jaxnav.studies.montecarlo.StudyResult`) and :func:`plot_rms_vs_sigma`
  (a filter's RMS error against a noise σ);
* the linearisation sigma plot (thesis §4.1, Figs. 4.1–4.2) —
  :func:`plot_sigma`.

Every function builds its figure with :class:`matplotlib.figure.Figure` (or
draws into the ``ax``/``fig`` it is given) and returns the Figure; none
selects a backend or shows a window. Inputs are converted to NumPy float64
on the host.

What the figures say is taken from one table, :data:`jaxnav.labels.QUANTITIES`
(beside the SI units of :data:`jaxnav.sim.LOG_UNITS`): every axis label is a
quantity in words with the unit it is drawn in ("north position error [m]",
"attitude error ψ [mrad]"), and every value is drawn converted to that unit
by the table's factor (angles in degrees, small attitude errors in
milliradians, along-track distance in km). Time axes end at the first and
last sample; the ground below a height profile is filled down to the axes'
lower edge; legends list only labelled artists that show data; terrain maps
carry an elevation colour bar.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = [
    "plot_nav_errors",
    "plot_true_vs_estimated",
    "plot_map",
    "plot_3d",
    "plot_altitude",
    "plot_gcas",
    "plot_mc_rms",
    "plot_rms_vs_sigma",
    "plot_sigma",
    "estimated_lat_lon_rad",
    "along_track_m",
    "activation_intervals",
]

#: Colours of the terrain types (:data:`jaxnav.math.terrain.TERRAIN_TYPES`) drawn over the hillshade.
_TYPE_RGBA = {0: (0.25, 0.45, 0.85, 0.75), 2: (0.85, 0.2, 0.85, 0.6)}


# ---------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------


def _new_figure(fig, figsize):
    from matplotlib.figure import Figure

    if fig is None:
        return Figure(figsize=figsize, layout="constrained")
    if not hasattr(fig, "add_subplot"):
        raise ValueError(f"fig must be a matplotlib Figure or None, got {type(fig).__name__}")
    return fig


def _ax_figure(ax, fig, figsize, **subplot_kw):
    """(figure, axes): the given axes and its figure, or one new axes on ``fig`` / a new Figure."""
    if ax is not None:
        if not hasattr(ax, "plot") or not hasattr(ax, "get_figure"):
            raise ValueError(f"ax must be a matplotlib Axes or None, got {type(ax).__name__}")
        return ax.get_figure(), ax
    f = _new_figure(fig, figsize)
    return f, f.add_subplot(**subplot_kw)


def _labels():
    from jaxnav import labels

    return labels


def _has_data(artist) -> bool:
    """Whether an artist shows anything: a line with a finite point, a collection with a vertex, any patch."""
    from matplotlib.collections import Collection
    from matplotlib.lines import Line2D

    if isinstance(artist, Line2D):
        data = artist.get_data_3d() if hasattr(artist, "get_data_3d") else artist.get_data()
        cols = [np.asarray(c, dtype=np.float64).ravel() for c in data]
        if any(c.size == 0 for c in cols) or len({c.size for c in cols}) != 1:
            return False
        return bool(np.any(np.all([np.isfinite(c) for c in cols], axis=0)))
    if isinstance(artist, Collection):
        return any(len(p.vertices) for p in artist.get_paths())
    return True


def _legend(ax, extra=(), **kwargs):
    """A legend of the artists with a label in words that show data (plus ``extra`` (handle, label) pairs).

    Labels that are empty or start with an underscore (matplotlib's "no
    legend" convention) and artists without data are left out; no legend is
    made when nothing remains. Returns the Legend or None.
    """
    handles, texts = ax.get_legend_handles_labels()
    keep = [(h, t) for h, t in zip(handles, texts) if isinstance(t, str) and t.strip() and not t.startswith("_")
            and _has_data(h)]  # fmt: skip
    keep += [(h, t) for h, t in extra if t.strip() and not t.startswith("_")]
    if not keep:
        return None
    return ax.legend([h for h, _ in keep], [t for _, t in keep], **kwargs)


def _x_to_data(ax, xs) -> None:
    """Time (or distance) axis limits at the first and last sample (no margin past the data)."""
    xs = np.asarray(xs, dtype=np.float64)
    xs = xs[np.isfinite(xs)]
    if xs.size and xs.min() < xs.max():
        ax.set_xlim(float(xs.min()), float(xs.max()))


def _fill_ground(ax, xs, ground, **kwargs):
    """Fill below a terrain profile down to the axes' lower y limit (drawn beneath everything else).

    The y limits are fixed first (autoscaled to the lines already drawn) so
    that the fill's lower edge is the axes' lower edge: the ground is solid
    to the bottom of the plot.
    """
    lo, hi = ax.get_ylim()
    poly = ax.fill_between(xs, lo, ground, lw=0, zorder=0.9, gid="ground fill", **kwargs)
    ax.set_ylim(lo, hi)
    return poly


def _array(name: str, value, ndim: tuple[int, ...], trailing: int | None = None) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array, got {type(value).__name__}") from None
    if a.ndim not in ndim:
        raise ValueError(f"{name} must have {' or '.join(str(n) for n in ndim)} dimension(s), got shape {a.shape}")
    if trailing is not None and a.ndim == 2 and a.shape[1] != trailing:
        raise ValueError(f"{name} must have shape (n, {trailing}), got {a.shape}")
    return a


def _same_length(n: int, **arrays) -> None:
    for name, a in arrays.items():
        if a is not None and a.shape[0] != n:
            raise ValueError(f"{name} has {a.shape[0]} rows but time_s has {n}; they must be equal")


def _log_fields(log, fields: Sequence[str], func: str) -> dict:
    missing = [f for f in fields if not hasattr(log, f)]
    if missing:
        raise ValueError(f"{func}: log must be a jaxnav.sim.SimLog (missing fields {missing}), got {type(log).__name__}")
    out = {f: np.asarray(getattr(log, f)) for f in fields}
    n = out[fields[0]].shape[0] if out[fields[0]].ndim else 0
    if n < 1:
        raise ValueError(f"{func}: log must hold at least one logged row, got {n}")
    for f, a in out.items():
        if a.ndim == 0 or a.shape[0] != n:
            raise ValueError(f"{func}: log.{f} has shape {a.shape}, expected {n} rows like log.{fields[0]}")
    return out


def _check_choice(name: str, value, allowed: Sequence[str]) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {tuple(allowed)}, got {value!r}")
    return value


def along_track_m(lat_rad, lon_rad, alt_m) -> np.ndarray:
    """Horizontal distance flown along a path of logged points [m].

    s_0 = 0,  s_k = s_{k−1} + √((Δl (R_N + h))² + (ΔL (R_E + h) cos l)²)

    with the WGS-84 meridian and prime-vertical radii R_N, R_E at the
    midpoint of each segment (the north/east metre scaling of thesis (4.6),
    :func:`jaxnav.math.earth.north_east_m_per_rad`) — a chord sum, exact in the
    limit of closely spaced samples.

    Args:
        lat_rad: (n,) geodetic latitudes [rad].
        lon_rad: (n,) longitudes [rad].
        alt_m: (n,) heights [m].

    Returns:
        (n,) float64 distance from the first point [m].

    Raises:
        ValueError: for non 1-D or mismatched inputs.
    """
    from jaxnav.math import earth

    lat = _array("lat_rad", lat_rad, (1,))
    lon = _array("lon_rad", lon_rad, (1,))
    h = _array("alt_m", alt_m, (1,))
    if not (lat.shape == lon.shape == h.shape):
        raise ValueError(f"lat_rad, lon_rad, alt_m must have equal shapes, got {lat.shape}, {lon.shape}, {h.shape}")
    if lat.size < 2:
        return np.zeros_like(lat)
    mid_lat = 0.5 * (lat[1:] + lat[:-1])
    mid_h = 0.5 * (h[1:] + h[:-1])
    s = earth.north_east_m_per_rad(mid_lat, mid_h)
    dn = np.diff(lat) * np.asarray(s.north_m_per_rad)
    de = np.diff(lon) * np.asarray(s.east_m_per_rad)
    return np.concatenate([[0.0], np.cumsum(np.hypot(dn, de))])


def estimated_lat_lon_rad(log) -> tuple[np.ndarray, np.ndarray]:
    """Latitude and longitude of the external INS from a log's true position and INS error.

    Inverts the flat error projection of :func:`jaxnav.nav.strapdown.nav_errors`
    (thesis (4.5)–(4.6)):

        l_est = l + δn / (R_N + h),   L_est = L + δe / ((R_E + h) cos l)

    with (δn, δe) = ``log.ins_pos_err_ned_m[:, :2]`` and the WGS-84 radii at
    the true point.

    Args:
        log: a :class:`jaxnav.sim.SimLog`.

    Returns:
        (lat_est_rad, lon_est_rad), each (n,).

    Raises:
        ValueError: when ``log`` lacks the fields.
    """
    from jaxnav.math import earth

    d = _log_fields(log, ("lat_rad", "lon_rad", "alt_m", "ins_pos_err_ned_m"), "estimated_lat_lon_rad")
    s = earth.north_east_m_per_rad(d["lat_rad"].astype(np.float64), d["alt_m"].astype(np.float64))
    err = d["ins_pos_err_ned_m"]
    return (d["lat_rad"] + err[:, 0] / np.asarray(s.north_m_per_rad),
            d["lon_rad"] + err[:, 1] / np.asarray(s.east_m_per_rad))  # fmt: skip


def activation_intervals(time_s, active) -> list[tuple[float, float]]:
    """(first, last) logged times of each run of consecutive True samples of a flag.

    Args:
        time_s: (n,) times [s].
        active: (n,) bool flag (e.g. ``SimLog.gcas_active``).

    Returns:
        list of (t_start_s, t_end_s), in time order (empty when never True).

    Raises:
        ValueError: for mismatched lengths.
    """
    t = _array("time_s", time_s, (1,))
    a = np.asarray(active).astype(bool)
    if a.shape != t.shape:
        raise ValueError(f"active must have the shape of time_s {t.shape}, got {a.shape}")
    padded = np.concatenate([[False], a, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return [(float(t[i]), float(t[j - 1])) for i, j in zip(edges[::2], edges[1::2])]


# ---------------------------------------------------------------------------
# Error plots (App. B §5.1)
# ---------------------------------------------------------------------------


def plot_nav_errors(log, *, fig=None, title: str | None = None):
    """The external INS' navigation errors vs time (thesis App. B §5.1, error plots).

    Three panels sharing the time axis: position error δp = (δn, δe, δd)
    [m] (:func:`jaxnav.nav.strapdown.nav_errors`: δn = (l̂ − l)(R_N + h),
    δe = (L̂ − L)(R_E + h) cos l, δd = −(ĥ − h)), velocity error
    δv = v̂ − v in NED [m/s] and the attitude error vector ψ
    (Ĉ = (I − [ψ×]) C, Titterton & Weston §12.3.1) in NED [mrad]. Line j of
    each panel is component j (north, east, down) of ``log.ins_pos_err_ned_m``,
    ``log.ins_vel_err_ned_mps`` and ``log.ins_psi_rad`` in the display unit of
    :data:`jaxnav.labels.QUANTITIES` (ψ: 10³ · rad = mrad); the y labels
    ("position error [m]", …) and legends come from the same table, the time
    axis spans the logged times.

    Args:
        log: a :class:`jaxnav.sim.SimLog` (leading axis: logged times).
        fig: optional Figure to draw into (three axes are added).
        title: optional figure title.

    Returns:
        the matplotlib Figure.

    Raises:
        ValueError: when ``log`` is not a SimLog or its rows disagree.
    """
    d = _log_fields(log, ("time_s", "ins_pos_err_ned_m", "ins_vel_err_ned_mps", "ins_psi_rad"), "plot_nav_errors")
    f = _new_figure(fig, (8.0, 7.0))
    axes = f.subplots(3, 1, sharex=True)
    lab = _labels()
    t = d["time_s"].astype(np.float64)
    for ax, name in zip(axes, ("ins_pos_err_ned_m", "ins_vel_err_ned_mps", "ins_psi_rad")):
        x = lab.to_display(name, d[name])
        for j, comp in enumerate(lab.component_names(name)):
            ax.plot(t, x[:, j], label=comp)
        ax.set_ylabel(lab.axis_label(name))
        ax.grid(True, alpha=0.3)
        _legend(ax, loc="upper left", fontsize="small")
        _x_to_data(ax, t)
    axes[-1].set_xlabel(lab.axis_label("time_s"))
    f.suptitle(title or "External INS errors")
    return f


def _continuous_angles(true_att: np.ndarray, est_att: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(yaw, pitch, roll) [rad] without ±π jumps.

    Yaw and roll of the truth unwrapped, the estimate at truth + wrap(est − truth)
    with wrap(x) = x − 2π·round(x / 2π); pitch ∈ [−π/2, π/2] is left as is.
    """
    a, b = true_att.copy(), est_att.copy()
    for j in (0, 2):
        a[:, j] = np.unwrap(true_att[:, j])
        diff = est_att[:, j] - true_att[:, j]
        b[:, j] = a[:, j] + (diff - 2.0 * np.pi * np.round(diff / (2.0 * np.pi)))
    return a, b


def plot_true_vs_estimated(
    time_s,
    true_pos,
    true_vel,
    true_att,
    est_pos,
    est_vel,
    est_att,
    *,
    pos_labels: Sequence[str] | None = None,
    vel_labels: Sequence[str] | None = None,
    att_labels: Sequence[str] | None = None,
    fig=None,
    title: str | None = None,
):
    """True against estimated position, velocity and attitude, component-wise (thesis App. B §5.1).

    The Evaluation Tool's first three buttons: each quantity "true against
    the estimated data" — here a 3 × 3 grid, rows position / velocity /
    attitude, columns the three components; in every axes line 0 is the
    truth x_j(t) and line 1 the estimate x̂_j(t). A pair given as
    ``None``/``None`` leaves its row out. Works for any estimate: the
    external INS, a filter-corrected INS, GPS. The time axis spans ``time_s``.

    Units: by default the inputs are SI — position NED [m] from a point,
    velocity NED [m/s], attitude (yaw, pitch, roll) [rad] — and are drawn in
    the display units of :data:`jaxnav.labels.QUANTITIES` (entries
    ``pos_ned_m``, ``vel_ned_mps``, ``euler_rad``: metres, m/s, degrees) with
    its labels ("north position [m]", "yaw angle [deg]", …). Yaw and roll
    are drawn without the ±180° jumps: the true angle is unwrapped
    (``numpy.unwrap``) and the estimate drawn as truth + (x̂ − x) wrapped to
    (−180°, 180°], so a heading through south is one continuous line and
    the gap between the lines stays the estimation error. A row whose
    labels are given is drawn as given, unconverted and not unwrapped: the
    labels must then name the units of the values passed.

    Args:
        time_s: (n,) times [s].
        true_pos, est_pos: (n, 3) position NED [m] (e.g. from a point) or None.
        true_vel, est_vel: (n, 3) velocity NED [m/s] or None.
        true_att, est_att: (n, 3) attitude (yaw, pitch, roll) [rad] or None.
        pos_labels, vel_labels, att_labels: None (labels and conversion from
            the table) or three y-labels with units for values drawn as given.
        fig: optional Figure to draw into.
        title: optional figure title.

    Returns:
        the matplotlib Figure.

    Raises:
        ValueError: for a shape other than (n, 3), a length different from
            ``time_s``, only one of a true/estimated pair, no pair at all or
            labels that are not three strings.
    """
    lab = _labels()
    t = _array("time_s", time_s, (1,))
    rows = []
    for kind, tr, es, labels, quantity in (("pos", true_pos, est_pos, pos_labels, "pos_ned_m"),
                                           ("vel", true_vel, est_vel, vel_labels, "vel_ned_mps"),
                                           ("att", true_att, est_att, att_labels, "euler_rad")):  # fmt: skip
        if tr is None and es is None:
            continue
        if (tr is None) != (es is None):
            raise ValueError(f"true_{kind} and est_{kind} must both be given or both be None, got one only")
        a = _array(f"true_{kind}", tr, (2,), 3)
        b = _array(f"est_{kind}", es, (2,), 3)
        _same_length(t.shape[0], **{f"true_{kind}": a, f"est_{kind}": b})
        if labels is None:
            if kind == "att":
                a, b = _continuous_angles(a, b)
            a, b = lab.to_display(quantity, a), lab.to_display(quantity, b)
            labels = tuple(lab.axis_label(quantity, j) for j in range(3))
        elif isinstance(labels, str):
            raise ValueError(f"{kind}_labels must be three strings or None, got {labels!r}")
        labels = tuple(labels)
        if len(labels) != 3 or not all(isinstance(x, str) and x.strip() for x in labels):
            raise ValueError(f"{kind}_labels must be three non-empty strings or None, got {labels!r}")
        rows.append((a, b, labels))
    if not rows:
        raise ValueError("plot_true_vs_estimated: at least one of the pos/vel/att pairs must be given, got none")
    f = _new_figure(fig, (11.0, 2.6 * len(rows) + 0.6))
    axes = f.subplots(len(rows), 3, sharex=True, squeeze=False)
    for i, (a, b, labels) in enumerate(rows):
        for j in range(3):
            ax = axes[i, j]
            ax.plot(t, a[:, j], "k-", lw=1.2, label="true")
            ax.plot(t, b[:, j], "r--", lw=1.0, label="estimated")
            ax.set_ylabel(labels[j])
            ax.grid(True, alpha=0.3)
            _x_to_data(ax, t)
            if i == 0 and j == 0:
                _legend(ax, loc="best", fontsize="small")
    for j in range(3):
        axes[-1, j].set_xlabel(lab.axis_label("time_s"))
    f.suptitle(title or "True and estimated navigation states")
    return f


# ---------------------------------------------------------------------------
# Map, 3-D and altitude (App. B §5.1 position plot)
# ---------------------------------------------------------------------------


def _check_grid(grid, func: str):
    from jaxnav.math import terrain

    if not isinstance(grid, terrain.TerrainGrid):
        raise ValueError(f"{func}: grid must be a jaxnav.math.terrain.TerrainGrid, got {type(grid).__name__}")
    return grid


def _waypoints_deg(waypoints) -> np.ndarray:
    """(k, 2) latitude, longitude [deg] of a Route, a PlanReport or a list of waypoints in degrees."""
    from jaxnav import guidance, planning

    if isinstance(waypoints, guidance.Route):
        n = int(np.asarray(waypoints.count))
        return np.degrees(np.stack([np.asarray(waypoints.lat_rad)[:n], np.asarray(waypoints.lon_rad)[:n]], axis=1))
    if isinstance(waypoints, planning.PlanReport):
        return np.array([[w[0], w[1]] for w in waypoints.waypoints_deg], dtype=np.float64).reshape(-1, 2)
    if isinstance(waypoints, (str, bytes)) or not isinstance(waypoints, Sequence) or len(waypoints) == 0:
        raise ValueError(
            "waypoints must be a jaxnav.guidance.Route, a PlanReport or a non-empty list of waypoints "
            f"(dicts with lat_deg/lon_deg or tuples (lat_deg, lon_deg, ...)), got {waypoints!r}"
        )
    out = []
    for i, w in enumerate(waypoints):
        try:
            lat, lon = (w["lat_deg"], w["lon_deg"]) if isinstance(w, dict) else (w[0], w[1])
            out.append((float(lat), float(lon)))
        except (KeyError, IndexError, TypeError, ValueError):
            raise ValueError(f"waypoints[{i}] must give lat_deg and lon_deg, got {w!r}") from None
    return np.array(out, dtype=np.float64)


def _elevation_norm(elev: np.ndarray):
    """The colour scale of the terrain: the ``terrain`` colormap over the elevations' range [m]."""
    from matplotlib.colors import Normalize

    lo, hi = float(np.min(elev)), float(np.max(elev))
    return Normalize(vmin=lo, vmax=hi if hi > lo else lo + 1.0)


def _hillshade_rgb(elev: np.ndarray, dx_m: float, dy_m: float, vert_exag: float) -> np.ndarray:
    from matplotlib import colormaps
    from matplotlib.colors import LightSource

    ls = LightSource(azdeg=315.0, altdeg=45.0)
    return ls.shade(elev, cmap=colormaps["terrain"], norm=_elevation_norm(elev), blend_mode="soft",
                    vert_exag=vert_exag, dx=dx_m, dy=dy_m)  # fmt: skip


def _elevation_colorbar(f, ax, elev: np.ndarray, **kwargs):
    """Colour bar of the terrain colours, labelled "terrain elevation [m]" (the hillshade's colormap and range)."""
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable

    sm = ScalarMappable(norm=_elevation_norm(elev), cmap=colormaps["terrain"])
    return f.colorbar(sm, ax=ax, label=_labels().axis_label("elevation_m"), **kwargs)


def _grid_arrays(grid):
    lat = np.degrees(np.asarray(grid.lat_rad, dtype=np.float64))
    lon = np.degrees(np.asarray(grid.lon_rad, dtype=np.float64))
    elev = np.asarray(grid.elevation_m, dtype=np.float64)
    types = np.asarray(grid.terrain_type)
    return lat, lon, elev, types


def _cell_m(grid) -> tuple[float, float]:
    """(east, north) node spacing [m] at the grid's centre (thesis (4.6))."""
    from jaxnav.math import earth

    lat_c = 0.5 * float(grid.lat_rad[0] + grid.lat_rad[-1])
    s = earth.north_east_m_per_rad(lat_c, 0.0)
    return float(grid.dlon_rad) * float(s.east_m_per_rad), float(grid.dlat_rad) * float(s.north_m_per_rad)


def plot_map(
    grid,
    log=None,
    planned=None,
    waypoints=None,
    landmarks=None,
    estimated=None,
    *,
    contours: int = 0,
    ax=None,
    fig=None,
    title: str | None = None,
):
    """Horizontal position plot over the terrain (thesis App. B §5.1, Fig. 5.1; §5.1 preliminary path).

    Longitude [deg] on x, latitude [deg] on y, with the aspect ratio
    1 / cos(l_mid) so that a metre north and a metre east have the same
    length. The terrain is drawn as a hillshade (matplotlib
    :class:`~matplotlib.colors.LightSource`, sun from the north-west at 45°,
    elevation coloured with the ``terrain`` colormap) over the grid's extent;
    nodes of type water or void (:data:`jaxnav.math.terrain.TERRAIN_TYPES`) are
    overlaid in blue / magenta (legend entries "water" / "void" when the grid
    has them); ``contours`` > 0 adds that many elevation contour levels. A
    colour bar beside the map gives the elevation of the colours
    ("terrain elevation [m]", the colormap over the grid's elevation range).
    On top, in this order (each one :class:`Line2D`):

    * ``log`` → the true path (``log.lon_rad``, ``log.lat_rad`` in degrees),
      label "true path";
    * ``estimated`` → the estimated path, label "estimated path":
      ``"ins"`` derives it from ``log`` (:func:`estimated_lat_lon_rad`), or
      give a pair (lat_rad, lon_rad) of arrays;
    * ``planned`` → the valid samples of a :class:`jaxnav.planning.PlannedPath`,
      label "preliminary path", with its predicted crash point (× marker,
      label "predicted crash") when ``planned.crashed``;
    * ``waypoints`` → circles numbered 0, 1, … (the indices of
      ``SimLog.wp_index`` and :class:`jaxnav.planning.PlanReport`),
      label "waypoints";
    * ``landmarks`` → :class:`jaxnav.math.terrain.Landmark` triangles with names.

    Args:
        grid: the :class:`jaxnav.math.terrain.TerrainGrid`.
        log: optional :class:`jaxnav.sim.SimLog`.
        planned: optional :class:`jaxnav.planning.PlannedPath`.
        waypoints: optional :class:`jaxnav.guidance.Route`, :class:`jaxnav.planning.PlanReport`
            or list of waypoints in degrees (dicts or tuples, as :func:`jaxnav.guidance.make_route`).
        landmarks: optional sequence of :class:`jaxnav.math.terrain.Landmark`.
        estimated: optional ``"ins"`` or (lat_rad, lon_rad) arrays.
        contours: number of contour levels (0: none).
        ax: optional Axes to draw into.
        fig: optional Figure to add the axes to.
        title: optional axes title.

    Returns:
        the matplotlib Figure.

    Raises:
        ValueError: for a grid that is not a TerrainGrid, a bad log, plan,
            waypoint, landmark or estimated path, or a negative ``contours``.
    """
    from jaxnav import planning
    from jaxnav.math import terrain

    _check_grid(grid, "plot_map")
    if isinstance(contours, bool) or not isinstance(contours, (int, np.integer)) or contours < 0:
        raise ValueError(f"contours must be an integer >= 0, got {contours!r}")
    if planned is not None and not isinstance(planned, planning.PlannedPath):
        raise ValueError(f"planned must be a jaxnav.planning.PlannedPath or None, got {type(planned).__name__}")
    est = None
    if estimated is not None:
        if isinstance(estimated, str):
            _check_choice("estimated", estimated, ("ins",))
            if log is None:
                raise ValueError("estimated='ins' needs the log (its external INS errors), got log=None")
            est = estimated_lat_lon_rad(log)
        else:
            try:
                lat_e, lon_e = estimated
            except (TypeError, ValueError):
                raise ValueError(f"estimated must be 'ins' or a pair (lat_rad, lon_rad), got {estimated!r}") from None
            lat_e = _array("estimated[0] (lat_rad)", lat_e, (1,))
            lon_e = _array("estimated[1] (lon_rad)", lon_e, (1,))
            if lat_e.shape != lon_e.shape:
                raise ValueError(f"estimated lat_rad and lon_rad must have equal lengths, got {lat_e.shape}, {lon_e.shape}")
            est = (lat_e, lon_e)
    d = _log_fields(log, ("lat_rad", "lon_rad"), "plot_map") if log is not None else None
    wps = _waypoints_deg(waypoints) if waypoints is not None else None
    lms = []
    if landmarks is not None:
        for i, lm in enumerate(landmarks):
            if not isinstance(lm, terrain.Landmark):
                raise ValueError(f"landmarks[{i}] must be a jaxnav.math.terrain.Landmark, got {lm!r}")
            lms.append(lm)

    f, ax = _ax_figure(ax, fig, (8.0, 7.0))
    lat, lon, elev, types = _grid_arrays(grid)
    dx, dy = _cell_m(grid)
    hl_lat, hl_lon = 0.5 * float(np.degrees(grid.dlat_rad)), 0.5 * float(np.degrees(grid.dlon_rad))
    extent = (lon[0] - hl_lon, lon[-1] + hl_lon, lat[0] - hl_lat, lat[-1] + hl_lat)
    ax.imshow(_hillshade_rgb(elev, dx, dy, 1.0), origin="lower", extent=extent, interpolation="nearest")
    overlay = np.zeros(types.shape + (4,))
    type_handles = []
    for code, rgba in _TYPE_RGBA.items():
        here = types == code
        overlay[here] = rgba
        if here.any():
            from matplotlib.patches import Patch

            type_handles.append((Patch(facecolor=rgba, edgecolor="none"), terrain.TERRAIN_TYPES[code]))
    if overlay[..., 3].any():
        ax.imshow(overlay, origin="lower", extent=extent, interpolation="nearest")
    if contours:
        cs = ax.contour(lon, lat, elev, levels=int(contours), colors="k", linewidths=0.4, alpha=0.6)
        ax.clabel(cs, fontsize=6, fmt="%.0f")

    if d is not None:
        ax.plot(np.degrees(d["lon_rad"]), np.degrees(d["lat_rad"]), "k-", lw=1.6, label="true path")
    if est is not None:
        ax.plot(np.degrees(est[1]), np.degrees(est[0]), "r--", lw=1.2, label="estimated path")
    if planned is not None:
        v = np.asarray(planned.valid).astype(bool)
        ax.plot(np.degrees(np.asarray(planned.lon_rad)[v]), np.degrees(np.asarray(planned.lat_rad)[v]), "b:",
                lw=1.6, label="preliminary path")  # fmt: skip
        if bool(np.asarray(planned.crashed)):
            ax.plot([math.degrees(float(planned.crash_lon_rad))], [math.degrees(float(planned.crash_lat_rad))],
                    "rx", ms=11, mew=2.5, label="predicted crash")  # fmt: skip
    if wps is not None:
        ax.plot(wps[:, 1], wps[:, 0], "o", mfc="yellow", mec="k", ms=8, ls="none", label="waypoints")
        for i, (la, lo) in enumerate(wps):
            ax.annotate(str(i), (lo, la), xytext=(6, 6), textcoords="offset points", fontsize=9, fontweight="bold")
    for lm in lms:
        ax.plot([lm.lon_deg], [lm.lat_deg], "^", color="0.15", ms=7, ls="none")
        ax.annotate(lm.name, (lm.lon_deg, lm.lat_deg), xytext=(5, -10), textcoords="offset points", fontsize=8)

    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect(1.0 / math.cos(math.radians(0.5 * (lat[0] + lat[-1]))))
    lab = _labels()
    ax.set_xlabel(lab.axis_label("lon_rad"))
    ax.set_ylabel(lab.axis_label("lat_rad"))
    ax.set_title(title or f"Position plot over terrain '{grid.name}'")
    _legend(ax, extra=type_handles, loc="best", fontsize="small")
    _elevation_colorbar(f, ax, elev, shrink=0.85)
    return f


def plot_3d(grid, log, *, max_nodes: int = 80, margin: float = 0.15, fig=None, title: str | None = None):
    """The true 3-D flight path over a shaded terrain surface (thesis App. B §5.1, position plot in 3-D).

    The grid is cropped to a box, square in metres, centred on the path and
    of the path's larger horizontal extent widened by ``margin`` of it on
    each side (at least two nodes; clipped to the grid), subsampled to
    at most ``max_nodes`` per direction, and drawn as an
    :mod:`mpl_toolkits.mplot3d` surface coloured by a
    :class:`~matplotlib.colors.LightSource` hillshade, with its elevation
    colour bar ("terrain elevation [m]", the colormap over the cropped
    surface's range); the path is the line (longitude [deg], latitude [deg],
    altitude [m]) of ``log`` (label "true path"). Axis labels come from
    :data:`jaxnav.labels.QUANTITIES`.

    Args:
        grid: the :class:`jaxnav.math.terrain.TerrainGrid`.
        log: a :class:`jaxnav.sim.SimLog`.
        max_nodes: largest number of surface nodes per direction (≥ 2).
        margin: widening of the path's box, a fraction ≥ 0 of its size.
        fig: optional Figure to add the 3-D axes to.
        title: optional axes title.

    Returns:
        the matplotlib Figure.

    Raises:
        ValueError: for a bad grid, log, ``max_nodes`` or ``margin``.
    """
    from mpl_toolkits.mplot3d import Axes3D  # noqa: F401  (registers the 3-D projection)

    _check_grid(grid, "plot_3d")
    if isinstance(max_nodes, bool) or not isinstance(max_nodes, (int, np.integer)) or max_nodes < 2:
        raise ValueError(f"max_nodes must be an integer >= 2, got {max_nodes!r}")
    if not (isinstance(margin, (int, float)) and math.isfinite(margin) and margin >= 0.0):
        raise ValueError(f"margin must be a finite number >= 0, got {margin!r}")
    d = _log_fields(log, ("lat_rad", "lon_rad", "alt_m"), "plot_3d")
    lat, lon, elev, _ = _grid_arrays(grid)
    plat, plon = np.degrees(d["lat_rad"]), np.degrees(d["lon_rad"])
    # a square box (in metres) around the path: a straight leg still shows the terrain beside it
    coslat = math.cos(math.radians(0.5 * (float(plat.min()) + float(plat.max()))))
    half_lat = 0.5 * (1.0 + 2.0 * margin) * max(float(np.ptp(plat)), float(np.ptp(plon)) * coslat,
                                                2.0 * float(np.degrees(grid.dlat_rad)))  # fmt: skip
    half_lon = half_lat / coslat
    c_lat, c_lon = 0.5 * (float(plat.min()) + float(plat.max())), 0.5 * (float(plon.min()) + float(plon.max()))
    i0 = max(int(np.searchsorted(lat, c_lat - half_lat)) - 1, 0)
    i1 = min(int(np.searchsorted(lat, c_lat + half_lat)) + 1, lat.size)
    j0 = max(int(np.searchsorted(lon, c_lon - half_lon)) - 1, 0)
    j1 = min(int(np.searchsorted(lon, c_lon + half_lon)) + 1, lon.size)
    if i1 - i0 < 2:  # path off the grid's rows: keep the two nearest
        i0 = min(max(i0, 0), lat.size - 2)
        i1 = i0 + 2
    if j1 - j0 < 2:
        j0 = min(max(j0, 0), lon.size - 2)
        j1 = j0 + 2
    si = max(1, -(-(i1 - i0) // max_nodes))
    sj = max(1, -(-(j1 - j0) // max_nodes))
    la, lo = lat[i0:i1:si], lon[j0:j1:sj]
    z = elev[i0:i1:si, j0:j1:sj]
    dx, dy = _cell_m(grid)
    rgb = _hillshade_rgb(z, dx * sj, dy * si, 1.0)
    LO, LA = np.meshgrid(lo, la)

    f = _new_figure(fig, (9.0, 7.0))
    # drawn in call order (no depth sorting): the path stays visible above the surface
    ax = f.add_subplot(projection="3d", computed_zorder=False)
    ax.plot_surface(LO, LA, z, facecolors=rgb, rstride=1, cstride=1, linewidth=0, antialiased=False, shade=False,
                    zorder=1)  # fmt: skip
    ax.plot(plon, plat, d["alt_m"].astype(np.float64), "r-", lw=2.0, label="true path", zorder=10)
    lab = _labels()
    ax.set_xlabel(lab.axis_label("lon_rad"))
    ax.set_ylabel(lab.axis_label("lat_rad"))
    ax.set_zlabel(lab.axis_label("alt_m"))
    ax.set_title(title or f"3-D path over terrain '{grid.name}'")
    _legend(ax, loc="upper left", fontsize="small")
    _elevation_colorbar(f, ax, z, shrink=0.6, pad=0.1)
    return f


def _warning_items(warnings):
    """(crashes, clearance stretches) from a PlanReport or a sequence of CrashWarning/ClearanceWarning."""
    from jaxnav import planning

    if isinstance(warnings, planning.PlanReport):
        crashes = [warnings.crash] if warnings.crash is not None else []
        return crashes, list(warnings.clearance_warnings)
    if isinstance(warnings, (planning.CrashWarning, planning.ClearanceWarning)):
        warnings = [warnings]
    if isinstance(warnings, (str, bytes)) or not isinstance(warnings, Sequence):
        raise ValueError(
            "warnings must be a jaxnav.planning.PlanReport or a list of CrashWarning/ClearanceWarning, "
            f"got {type(warnings).__name__}"
        )
    crashes, stretches = [], []
    for i, w in enumerate(warnings):
        if isinstance(w, planning.CrashWarning):
            crashes.append(w)
        elif isinstance(w, planning.ClearanceWarning):
            stretches.append(w)
        else:
            raise ValueError(f"warnings[{i}] must be a CrashWarning or ClearanceWarning, got {w!r}")
    return crashes, stretches


def plot_altitude(
    log,
    warnings=None,
    *,
    x: str = "time",
    clearance_warning_m: float | None = None,
    ax=None,
    fig=None,
    title: str | None = None,
):
    """Altitude and ground height below the aircraft, with crash and low-clearance warnings (thesis §5.1).

    Line 0 is the true altitude h (``log.alt_m``, label "altitude"), line 1
    the terrain height h_t(l, L) below (``log.ground_m``, label "terrain
    height", bilinear, thesis (5.4)), the ground filled from it down to the
    axes' lower edge. Against time [s] (``x="time"``) or the horizontal
    along-track distance [km] (``x="distance"``, :func:`along_track_m`); the
    x axis spans the logged samples. Warnings of the preliminary flight path
    (thesis §5.1, :func:`jaxnav.planning.plan_route`): each
    :class:`jaxnav.planning.ClearanceWarning` stretch is shaded (label
    "planned clearance < margin") and each
    :class:`jaxnav.planning.CrashWarning` is a vertical red line at its
    time (label "predicted crash"); only the part of a warning inside the
    logged time span is drawn (a stretch is cut at the first/last logged
    time; a warning wholly outside is left out). With ``x="distance"`` their
    times are mapped to the flown distance by linear interpolation in
    ``log.time_s``. ``clearance_warning_m`` marks the logged samples with
    h − h_t below it (orange dots, label "clearance < … m"; in the legend only
    when some sample is that low). Labels and units come from
    :data:`jaxnav.labels.QUANTITIES`.

    Args:
        log: a :class:`jaxnav.sim.SimLog`.
        warnings: optional :class:`jaxnav.planning.PlanReport` or list of
            CrashWarning / ClearanceWarning.
        x: ``"time"`` or ``"distance"``.
        clearance_warning_m: optional margin [m] for the flown clearance.
        ax: optional Axes; fig: optional Figure.
        title: optional axes title.

    Returns:
        the matplotlib Figure.

    Raises:
        ValueError: for a bad log, ``x``, warnings or margin.
    """
    _check_choice("x", x, ("time", "distance"))
    if clearance_warning_m is not None and not (
        isinstance(clearance_warning_m, (int, float)) and math.isfinite(clearance_warning_m)
    ):
        raise ValueError(f"clearance_warning_m must be a finite number of metres or None, got {clearance_warning_m!r}")
    d = _log_fields(log, ("time_s", "lat_rad", "lon_rad", "alt_m", "ground_m"), "plot_altitude")
    crashes, stretches = _warning_items(warnings) if warnings is not None else ([], [])
    lab = _labels()
    t = d["time_s"].astype(np.float64)
    t_lo, t_hi = float(np.min(t)), float(np.max(t))
    xs, xlabel = _profile_x(d, x)
    if x == "time":

        def to_x(ts):
            return ts
    else:

        def to_x(ts):
            return float(np.interp(ts, t, xs))

    f, ax = _ax_figure(ax, fig, (9.0, 4.0))
    h, g = lab.to_display("alt_m", d["alt_m"]), lab.to_display("ground_m", d["ground_m"])
    ax.plot(xs, h, "b-", lw=1.5, label=lab.quantity("alt_m").label)
    ax.plot(xs, g, color="saddlebrown", lw=1.2, label=lab.quantity("ground_m").label)
    k = 0
    for w in stretches:
        a, b = max(float(w.start_time_s), t_lo), min(float(w.end_time_s), t_hi)
        if a <= b:
            ax.axvspan(to_x(a), to_x(b), color="orange", alpha=0.25,
                       label="planned clearance < margin" if k == 0 else None)  # fmt: skip
            k += 1
    k = 0
    for c in crashes:
        if t_lo <= float(c.time_s) <= t_hi:
            ax.axvline(to_x(c.time_s), color="r", lw=1.5, label="predicted crash" if k == 0 else None)
            k += 1
    if clearance_warning_m is not None:
        low = (d["alt_m"] - d["ground_m"]) < float(clearance_warning_m)
        ax.plot(xs[low], h[low], ".", color="darkorange", ms=5, label=f"clearance < {clearance_warning_m:g} m")
    _x_to_data(ax, xs)
    _fill_ground(ax, xs, g, color="tan", alpha=0.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(lab.axis_label("alt_m"))
    ax.grid(True, alpha=0.3)
    _legend(ax, loc="best", fontsize="small")
    ax.set_title(title or "Altitude and terrain height")
    return f


def _profile_x(d: dict, x: str) -> tuple[np.ndarray, str]:
    """(x values, x label) of a height profile: the logged times [s] or the along-track distance [km]."""
    lab = _labels()
    if x == "time":
        return lab.to_display("time_s", d["time_s"]), lab.axis_label("time_s")
    s_m = along_track_m(d["lat_rad"], d["lon_rad"], d["alt_m"])
    return lab.to_display("along_track_m", s_m), lab.axis_label("along_track_m")


def plot_gcas(log, *, x: str = "time", ax=None, fig=None, title: str | None = None):
    """The GCAS evaluation plot (thesis App. B §5.2, Fig. 5.2; GCAS thesis §4.2.2).

    The terrain profile below the aircraft (line 0, ``log.ground_m``, filled
    down to the axes' lower edge, label "terrain profile"), the trajectory
    height (line 1, ``log.alt_m``,
    label "trajectory"), each period in which GCAS had control shaded from
    its first to its last logged sample with ``log.gcas_active`` (one
    ``axvspan`` per period, label "GCAS active") and the trajectory points
    logged while it had control marked (line 2, red dots, label
    "GCAS in control"; only when it activated). Against time [s] or the
    along-track distance [km] (:func:`along_track_m`); the x axis spans the
    logged samples, labels and units come from :data:`jaxnav.labels.QUANTITIES`.
    The title gives the number of activations.

    Args:
        log: a :class:`jaxnav.sim.SimLog`.
        x: ``"time"`` or ``"distance"``.
        ax: optional Axes; fig: optional Figure.
        title: optional axes title.

    Returns:
        the matplotlib Figure.

    Raises:
        ValueError: for a bad log or ``x``.
    """
    _check_choice("x", x, ("time", "distance"))
    d = _log_fields(log, ("time_s", "lat_rad", "lon_rad", "alt_m", "ground_m", "gcas_active"), "plot_gcas")
    lab = _labels()
    xs, xlabel = _profile_x(d, x)
    active = d["gcas_active"].astype(bool)
    h, g = lab.to_display("alt_m", d["alt_m"]), lab.to_display("ground_m", d["ground_m"])
    f, ax = _ax_figure(ax, fig, (9.0, 4.5))
    ax.plot(xs, g, color="saddlebrown", lw=1.2, label="terrain profile")
    ax.plot(xs, h, "b-", lw=1.5, label="trajectory")
    periods = activation_intervals(xs, active)
    for k, (a, b) in enumerate(periods):
        ax.axvspan(a, b, color="red", alpha=0.15, label="GCAS active" if k == 0 else None)
    if periods:
        ax.plot(xs[active], h[active], "r.", ms=5, label="GCAS in control")
    _x_to_data(ax, xs)
    _fill_ground(ax, xs, g, color="tan", alpha=0.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(lab.axis_label("alt_m"))
    ax.grid(True, alpha=0.3)
    _legend(ax, loc="best", fontsize="small")
    ax.set_title(title or f"GCAS evaluation: {len(periods)} activation(s)")
    return f


# ---------------------------------------------------------------------------
# Monte Carlo and sigma plots
# ---------------------------------------------------------------------------


def plot_mc_rms(
    result,
    variable: str,
    *,
    components: Sequence[int] | None = None,
    band: bool = True,
    fans: bool = True,
    fig=None,
    title: str | None = None,
):
    """Monte Carlo RMS vs time with the mean ± σ band and percentile fans (thesis App. B §4.2, batchsim).

    For each component j of ``variable`` (one axes per component; one axes
    for a scalar variable such as ``ins_horiz_err_m``), over the n draws in
    the statistics of a :class:`jaxnav.studies.montecarlo.StudyResult`:

    * line 0: RMS_j(t) = √(Σ_i x_ij(t)² / n) (label "RMS");
    * line 1: mean m_j(t) (label "mean");
    * ``band``: m_j ± s_j filled, s the sample standard deviation
      (ddof = 1; label "mean ± σ");
    * ``fans``: the percentile levels p_k < 50 % filled against their mirror
      100 − p_k when that level is in the study too (label "p–(100 − p) %"),
      and the median (when present) as a dotted line (label "median").

    Every value is drawn in the display unit of :data:`jaxnav.labels.QUANTITIES`
    (radian errors in mrad, metres in m, …); each axes' y label is the
    component in words with that unit ("north position error [m]"), the time
    axis spans the study's logged times.

    Args:
        result: a :class:`jaxnav.studies.montecarlo.StudyResult`.
        variable: one of ``result.variables``.
        components: indices of the components to draw (default all).
        band: draw the mean ± σ band.
        fans: draw the percentile fans.
        fig: optional Figure.
        title: optional figure title.

    Returns:
        the matplotlib Figure.

    Raises:
        ValueError: for an object that is not a StudyResult, an unknown
            variable or a component index out of range.
    """
    from jaxnav.studies import montecarlo

    if not isinstance(result, montecarlo.StudyResult):
        raise ValueError(f"result must be a jaxnav.studies.montecarlo.StudyResult, got {type(result).__name__}")
    if variable not in result.variables:
        raise ValueError(f"variable must be one of the study's variables {tuple(result.variables)}, got {variable!r}")
    t = np.asarray(result.time_s, dtype=np.float64)
    rms = np.asarray(result.rms[variable], dtype=np.float64)
    scalar = rms.ndim == 1
    n_comp = 1 if scalar else int(np.prod(rms.shape[1:]))

    def col(a, j):
        a = np.asarray(a, dtype=np.float64)
        return a if scalar else a.reshape(a.shape[0], -1)[:, j]

    if components is None:
        comps = list(range(n_comp))
    else:
        comps = list(components)
        bad = [c for c in comps if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or not 0 <= c < n_comp]
        if not comps or bad:
            raise ValueError(f"components must be indices in 0…{n_comp - 1} of {variable!r}, got {components!r}")
    lab = _labels()
    q = lab.quantity(variable)
    scale = q.scale
    levels = tuple(float(p) for p in result.percentiles)
    pct = np.asarray(result.pct[variable], dtype=np.float64) if levels else None
    pairs = [(k, levels.index(100.0 - p)) for k, p in enumerate(levels) if p < 50.0 and (100.0 - p) in levels]
    median = levels.index(50.0) if 50.0 in levels else None

    f = _new_figure(fig, (8.0, 2.6 * len(comps) + 0.6))
    axes = f.subplots(len(comps), 1, sharex=True, squeeze=False)[:, 0]
    for ax, j in zip(axes, comps):
        m = scale * col(result.mean[variable], j)
        s = scale * col(result.std[variable], j)
        ax.plot(t, scale * col(rms, j), "k-", lw=1.6, label="RMS")
        ax.plot(t, m, "b-", lw=1.0, label="mean")
        if band:
            ax.fill_between(t, m - s, m + s, color="tab:blue", alpha=0.25, lw=0, label="mean ± σ")
        if fans and pct is not None:
            for n, (lo, hi) in enumerate(pairs):
                ax.fill_between(t, scale * col(pct[lo], j), scale * col(pct[hi], j), color="0.5",
                                alpha=0.15 + 0.1 * n, lw=0, label=f"{levels[lo]:g}–{levels[hi]:g} %")  # fmt: skip
            if median is not None:
                ax.plot(t, scale * col(pct[median], j), "k:", lw=1.0, label="median")
        if scalar:
            ylabel = lab.axis_label(variable)
        elif len(q.component_labels) == n_comp:
            ylabel = lab.axis_label(variable, j)
        else:
            ylabel = f"{q.label} [{j}] [{q.unit}]"
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        _legend(ax, loc="upper left", fontsize="x-small")
        _x_to_data(ax, t)
    axes[-1].set_xlabel(lab.axis_label("time_s"))
    f.suptitle(title or f"{result.scenario}: {q.label}, {result.n_used} of {result.n_draws} draws")
    return f


def plot_rms_vs_sigma(
    sigmas,
    rms,
    *,
    labels: Sequence[str] | None = None,
    logx: bool = True,
    logy: bool = True,
    xlabel: str = "noise σ",
    ylabel: str = "RMS error",
    ax=None,
    fig=None,
    title: str | None = None,
):
    """A filter's RMS error against a noise standard deviation (one curve per column of ``rms``).

    RMS(σ) = √(E[(x̂ − x)²]) estimated, for each σ_k of a sweep, from a
    Monte Carlo study (thesis App. B §4.2) — a sensitivity plot of the
    estimation error to a noise model, as used to tune and compare filters
    (Grewal & Andrews, *Kalman Filtering: Theory and Practice*, on
    sensitivity analysis and error budgets). Line c is (σ_k, rms[k, c])
    with markers; log axes by default.

    Args:
        sigmas: (k,) noise standard deviations (> 0 for a log x axis).
        rms: (k,) or (k, c) RMS values (> 0 for a log y axis).
        labels: optional c curve labels.
        logx, logy: logarithmic axes.
        xlabel, ylabel: axis labels (give the units).
        ax: optional Axes; fig: optional Figure.
        title: optional axes title.

    Returns:
        the matplotlib Figure.

    Raises:
        ValueError: for mismatched lengths, non-finite values, values ≤ 0
            on a log axis or a wrong number of labels.
    """
    s = _array("sigmas", sigmas, (1,))
    r = _array("rms", rms, (1, 2))
    if r.shape[0] != s.shape[0]:
        raise ValueError(f"rms has {r.shape[0]} rows but sigmas has {s.shape[0]} values; they must be equal")
    if s.size == 0 or not (np.all(np.isfinite(s)) and np.all(np.isfinite(r))):
        raise ValueError("sigmas and rms must be non-empty and finite")
    if logx and np.any(s <= 0.0):
        raise ValueError(f"sigmas must be > 0 for a log x axis (logx=True), got min {s.min()!r}")
    if logy and np.any(r <= 0.0):
        raise ValueError(f"rms must be > 0 for a log y axis (logy=True), got min {r.min()!r}")
    r2 = r[:, None] if r.ndim == 1 else r
    if labels is not None:
        labels = list(labels)
        if len(labels) != r2.shape[1]:
            raise ValueError(f"labels must give {r2.shape[1]} names (one per rms column), got {len(labels)}")
    f, ax = _ax_figure(ax, fig, (6.4, 4.4))
    for c in range(r2.shape[1]):
        ax.plot(s, r2[:, c], "o-", label=None if labels is None else labels[c])
    ax.set_xscale("log" if logx else "linear")
    ax.set_yscale("log" if logy else "linear")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    _legend(ax, loc="best", fontsize="small")
    ax.set_title(title or "RMS error vs noise σ")
    return f


def plot_sigma(freq_radps, singular_values, *, ax=None, fig=None, title: str = "Singular values"):
    """The linearisation sigma plot: singular values in dB against log frequency (thesis §4.1, Figs. 4.1–4.2).

    Line i is 20 log10 σ_i(G(jω)) against ω on a logarithmic axis, with
    G(jω) = C (jωI − A)⁻¹ B + D (:func:`jaxnav.aircraft.linearize.sigma` computes
    the σ_i; Skogestad & Postlethwaite, *Multivariable Feedback Control*,
    §3.3).

    Args:
        freq_radps: (k,) frequencies ω > 0 [rad/s].
        singular_values: (k,) or (k, r) singular values ≥ 0 (absolute, not dB).
        ax: optional Axes; fig: optional Figure.
        title: axes title.

    Returns:
        the matplotlib Figure.

    Raises:
        ValueError: for mismatched lengths, frequencies ≤ 0 or non-finite,
            negative or non-finite singular values.
    """
    w = _array("freq_radps", freq_radps, (1,))
    sv = _array("singular_values", singular_values, (1, 2))
    if sv.shape[0] != w.shape[0]:
        raise ValueError(f"singular_values has {sv.shape[0]} rows but freq_radps has {w.shape[0]}; they must be equal")
    if w.size == 0 or not np.all(np.isfinite(w)) or np.any(w <= 0.0):
        raise ValueError("freq_radps must be non-empty, finite and > 0 (log frequency axis)")
    if not np.all(np.isfinite(sv)) or np.any(sv < 0.0):
        raise ValueError("singular_values must be finite and >= 0")
    sv2 = sv[:, None] if sv.ndim == 1 else sv
    db = 20.0 * np.log10(np.maximum(sv2, 1e-300))
    f, ax = _ax_figure(ax, fig, (6.4, 4.0))
    for i in range(db.shape[1]):
        ax.semilogx(w, db[:, i], label=f"σ{i + 1}")
    ax.set_xlabel("frequency [rad/s]")
    ax.set_ylabel("singular values [dB]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    _x_to_data(ax, w)
    _legend(ax, loc="best", fontsize="small")
    return f
