"""Instrument panel: replay a logged flight on aircraft-like instruments (thesis §5.2.3, App. B §3.4).

The thesis' simulator can show, while it runs, "an optional instrument panel
showing a pitch & roll instrument, GCAS warning lamp and also a map following
the aircraft's position" (thesis §5.2.3, subsystem *Instrument panel
displays*; App. B §3.4). jaxnav keeps the simulation pure and traced
(:func:`jaxnav.sim.run`), so the panel is drawn afterwards from the
:class:`jaxnav.sim.SimLog`, row by row, on a matplotlib figure:

* **artificial horizon** (attitude director): the horizon line through the
  point c = R(φ) (0, −k θ) with direction (cos φ, sin φ), where θ, φ are the
  logged pitch and roll (``SimLog.euler_rad`` = (ψ, θ, φ)), R(φ) the
  counter-clockwise rotation by φ and k = 1 / :data:`PITCH_FULL_SCALE_RAD`
  instrument radii per radian. Rolling right (φ > 0) tilts the horizon
  counter-clockwise as seen by the pilot; pitching up (θ > 0) moves it down.
  Sky above the line, ground below, a pitch ladder every 10°, the fixed
  aircraft symbol in the centre;
* **heading indicator**: a compass card turned so that the heading
  ψ (``euler_rad[0]``, clockwise from north) is under the lubber line at the
  top; a card mark at heading a is drawn at the screen angle 90° − (a − ψ);
  the heading is also written in degrees (0…360);
* **altitude tape** and **airspeed tape**: vertical scales centred on the
  logged altitude ``alt_m`` [m] and true airspeed ``airspeed_mps`` [m/s],
  with the current value written in the window; the altitude tape shades the
  terrain below the aircraft (``ground_m``);
* **GCAS warning lamp**: red while ``gcas_active`` (GCAS has control, thesis
  §4.2.2), dark otherwise;
* **moving map**: the terrain (:class:`jaxnav.math.terrain.TerrainGrid`) around
  the aircraft, the track flown so far and the aircraft symbol pointing
  along the heading; longitude on x, latitude on y [deg], with the aspect
  1 / cos(latitude) so that distances north and east have the same scale.

:class:`InstrumentPanel` builds the instruments once and updates them per
row (:meth:`InstrumentPanel.draw`); :func:`draw_panel` is the one-call form;
:func:`animate` returns a :class:`matplotlib.animation.FuncAnimation` over
the rows (``anim.to_jshtml()`` shows it in a notebook) and optionally saves
it as GIF (Pillow) or MP4 (ffmpeg). jaxnav never selects a matplotlib
backend: pass the figure you want to draw on (a ``pyplot`` figure for a live
window or an ipympl notebook), or let :func:`animate` make a plain
:class:`matplotlib.figure.Figure`.
"""

from __future__ import annotations

import math
import os
import pathlib

import numpy as np

__all__ = [
    "PITCH_FULL_SCALE_RAD",
    "LAMP_ON_COLOR",
    "LAMP_OFF_COLOR",
    "InstrumentPanel",
    "draw_panel",
    "animate",
]

#: Pitch that moves the horizon by one instrument radius [rad] (30°).
PITCH_FULL_SCALE_RAD = math.radians(30.0)
#: Colour of the lit GCAS lamp.
LAMP_ON_COLOR = "#ff2a1a"
#: Colour of the dark GCAS lamp.
LAMP_OFF_COLOR = "#3a3a3a"

_SKY = "#3d7fd1"
_GROUND = "#8b5a2b"
_TAPE_BG = "#202020"

_REQUIRED_FIELDS = ("time_s", "lat_rad", "lon_rad", "alt_m", "ground_m", "airspeed_mps", "euler_rad", "gcas_active")


def _host_log(log) -> dict[str, np.ndarray]:
    """The fields the panel needs as NumPy arrays, after checking them."""
    missing = [f for f in _REQUIRED_FIELDS if not hasattr(log, f)]
    if missing:
        raise ValueError(
            f"log must be a jaxnav.sim.SimLog (fields {list(_REQUIRED_FIELDS)}); "
            f"got a {type(log).__name__} without {missing}"
        )
    out = {f: np.asarray(getattr(log, f)) for f in _REQUIRED_FIELDS}
    n = out["time_s"].shape[0] if out["time_s"].ndim == 1 else -1
    if n < 1:
        raise ValueError(
            f"log must be one trajectory's SimLog with a time axis only; got time_s of shape "
            f"{out['time_s'].shape} (index a batched log first, e.g. log[k] via tree_map)"
        )
    for f, a in out.items():
        want = (n, 3) if f == "euler_rad" else (n,)
        if a.shape != want:
            raise ValueError(f"log.{f} must have shape {want} (one trajectory, {n} rows); got {a.shape}")
    return out


def _check_index(i, n: int) -> int:
    if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)):
        raise ValueError(f"i must be an integer row index of the log; got {i!r}")
    i = int(i)
    if not -n <= i < n:
        raise ValueError(f"i = {i} is outside the log's rows; allowed: -{n} <= i < {n}")
    return i % n


def _check_grid(grid):
    if grid is None:
        return None
    from jaxnav.math import terrain

    if isinstance(grid, str):
        return terrain.load_terrain(grid)
    if not isinstance(grid, terrain.TerrainGrid):
        raise ValueError(f"grid must be a jaxnav.math.terrain.TerrainGrid, a terrain name or None; got {type(grid).__name__}")
    return grid


def _rot(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


class InstrumentPanel:
    """The instrument panel of one logged flight on a matplotlib figure (thesis §5.2.3).

    The instruments are created once in ``fig`` (which should be empty);
    :meth:`draw` moves them to a logged row. The geometry is described in
    the module docs: horizon line through R(φ)(0, −θ/θ_fs) with direction
    (cos φ, sin φ), θ_fs = :data:`PITCH_FULL_SCALE_RAD`; compass card mark a
    at screen angle 90° − (a − ψ); tapes centred on the logged value.

    Attributes (updated by :meth:`draw`, for inspection):
        index: the row drawn last.
        horizon_line: :class:`matplotlib.lines.Line2D`, the horizon (two points).
        ground_patch: :class:`matplotlib.patches.Polygon`, the ground half-plane.
        heading_text, altitude_text, airspeed_text, time_text: the
            :class:`matplotlib.text.Text` read-outs.
        ax_horizon, ax_heading, ax_altitude, ax_airspeed, ax_lamp, ax_map: the axes.
        lamp: :class:`matplotlib.patches.Circle`, the GCAS lamp.
        track_line: :class:`matplotlib.lines.Line2D`, flown track (lon, lat) [deg].
        aircraft_marker: :class:`matplotlib.lines.Line2D`, the aircraft on the map.

    Args:
        fig: a :class:`matplotlib.figure.Figure` to draw in.
        log: a :class:`jaxnav.sim.SimLog` of one trajectory (leading axis: rows).
        grid: a :class:`jaxnav.math.terrain.TerrainGrid` or shipped terrain name for
            the moving map, or ``None`` (track only).
        map_half_width_m: half the side of the moving map's window [m] (> 0).
        altitude_span_m: altitude shown above and below the centre of the tape [m] (> 0).
        airspeed_span_mps: airspeed shown above and below the centre of the tape [m/s] (> 0).

    Raises:
        ValueError: for a ``fig`` that is not a Figure, a log that is not one
            trajectory's SimLog, a bad grid, or non-positive spans.
    """

    def __init__(self, fig, log, grid=None, *, map_half_width_m: float = 8000.0, altitude_span_m: float = 300.0,
                 airspeed_span_mps: float = 40.0):
        from matplotlib.figure import Figure

        if not isinstance(fig, Figure):
            raise ValueError(f"fig must be a matplotlib.figure.Figure; got {type(fig).__name__}")
        for name, v in (("map_half_width_m", map_half_width_m), ("altitude_span_m", altitude_span_m),
                        ("airspeed_span_mps", airspeed_span_mps)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0; got {v!r}")
        self.fig = fig
        self.data = _host_log(log)
        self.n_rows = int(self.data["time_s"].shape[0])
        self.grid = _check_grid(grid)
        self.map_half_width_m = float(map_half_width_m)
        self.altitude_span_m = float(altitude_span_m)
        self.airspeed_span_mps = float(airspeed_span_mps)
        self.index = None
        self._lat_deg = np.degrees(self.data["lat_rad"])
        self._lon_deg = np.degrees(self.data["lon_rad"])
        self._build()

    # --- construction ------------------------------------------------------------------------

    def _build(self) -> None:
        from matplotlib.patches import Circle, Polygon, Rectangle
        from matplotlib.ticker import MaxNLocator

        fig = self.fig
        gs = fig.add_gridspec(2, 4, width_ratios=[0.5, 1.2, 0.5, 1.6], height_ratios=[1.0, 0.55],
                              left=0.04, right=0.98, bottom=0.05, top=0.92, wspace=0.35, hspace=0.3)
        self.time_text = fig.text(0.5, 0.965, "", ha="center", va="center", fontsize=10, family="monospace")

        # airspeed tape (left), horizon (centre), altitude tape (right of horizon)
        self.ax_airspeed = fig.add_subplot(gs[0, 0])
        self.ax_horizon = fig.add_subplot(gs[0, 1])
        self.ax_altitude = fig.add_subplot(gs[0, 2])
        self.ax_heading = fig.add_subplot(gs[1, 1])
        self.ax_lamp = fig.add_subplot(gs[1, 0])
        self.ax_map = fig.add_subplot(gs[:, 3])

        # artificial horizon
        ax = self.ax_horizon
        ax.set_xlim(-1.05, 1.05)
        ax.set_ylim(-1.05, 1.05)
        ax.set_aspect("equal")
        ax.set_axis_off()
        face = Circle((0.0, 0.0), 1.0, facecolor=_SKY, edgecolor="black", linewidth=2.0, zorder=0)
        ax.add_patch(face)
        self.ground_patch = Polygon(np.zeros((4, 2)), closed=True, facecolor=_GROUND, edgecolor="none", zorder=1)
        ax.add_patch(self.ground_patch)
        self.ground_patch.set_clip_path(face)
        (self.horizon_line,) = ax.plot([0.0, 0.0], [0.0, 0.0], color="white", linewidth=2.0, zorder=3)
        self.horizon_line.set_clip_path(face)
        self._ladder = []
        for deg in (-20, -10, 10, 20):
            (ln,) = ax.plot([0.0, 0.0], [0.0, 0.0], color="white", linewidth=1.0, zorder=3)
            ln.set_clip_path(face)
            txt = ax.text(0.0, 0.0, f"{abs(deg)}", color="white", fontsize=7, ha="center", va="center", zorder=3)
            txt.set_clip_path(face)
            self._ladder.append((deg, ln, txt))
        ax.plot([-0.55, -0.2, -0.1, 0.0, 0.1, 0.2, 0.55], [0.0, 0.0, -0.1, 0.0, -0.1, 0.0, 0.0],
                color="orange", linewidth=3.0, zorder=5)
        ax.set_title("attitude", fontsize=9)

        # heading indicator
        ax = self.ax_heading
        ax.set_xlim(-1.25, 1.25)
        ax.set_ylim(-1.25, 1.25)
        ax.set_aspect("equal")
        ax.set_axis_off()
        ax.add_patch(Circle((0.0, 0.0), 1.0, facecolor=_TAPE_BG, edgecolor="black", linewidth=1.5))
        self._card = []
        labels = {0: "N", 90: "E", 180: "S", 270: "W"}
        for a in range(0, 360, 30):
            (tick,) = ax.plot([0.0, 0.0], [0.0, 0.0], color="white", linewidth=1.2)
            lab = ax.text(0.0, 0.0, labels.get(a, f"{a // 10}"), color="white", fontsize=7,
                          ha="center", va="center")
            self._card.append((a, tick, lab))
        ax.plot([0.0, 0.0], [1.0, 1.18], color="orange", linewidth=2.5)  # lubber line
        ax.plot([0.0, 0.0], [-0.35, 0.35], color="orange", linewidth=2.0)
        ax.plot([-0.3, 0.3], [0.1, 0.1], color="orange", linewidth=2.0)
        self.heading_text = ax.text(0.0, -1.22, "", ha="center", va="center", fontsize=9, family="monospace")

        # tapes
        self.airspeed_text = self._tape(self.ax_airspeed, "airspeed [m/s]")
        self.altitude_text = self._tape(self.ax_altitude, "altitude [m]")
        self._ground_fill = Rectangle((0.0, 0.0), 1.0, 0.0, transform=self.ax_altitude.get_yaxis_transform(),
                                      facecolor=_GROUND, alpha=0.8, zorder=1)
        self.ax_altitude.add_patch(self._ground_fill)

        # GCAS lamp
        ax = self.ax_lamp
        ax.set_xlim(-1.0, 1.0)
        ax.set_ylim(-1.0, 1.0)
        ax.set_aspect("equal")
        ax.set_axis_off()
        self.lamp = Circle((0.0, 0.1), 0.55, facecolor=LAMP_OFF_COLOR, edgecolor="black", linewidth=1.5)
        ax.add_patch(self.lamp)
        ax.text(0.0, 0.1, "GCAS", ha="center", va="center", fontsize=8, color="white", weight="bold")

        # moving map
        ax = self.ax_map
        if self.grid is not None:
            from jaxnav.math import terrain

            s, n, w, e = terrain.bounds_deg(self.grid)
            hl = 0.5 * math.degrees(float(self.grid.dlat_rad))
            hw = 0.5 * math.degrees(float(self.grid.dlon_rad))
            ax.imshow(np.asarray(self.grid.elevation_m), origin="lower", extent=(w - hw, e + hw, s - hl, n + hl),
                      cmap="terrain", interpolation="nearest", aspect="auto", zorder=0)
        (self.track_line,) = ax.plot([], [], color="red", linewidth=1.5, zorder=2)
        (self.aircraft_marker,) = ax.plot([], [], linestyle="none", marker=(3, 0, 0.0), markersize=12,
                                          color="black", markeredgecolor="white", zorder=3)
        ax.set_xlabel("longitude [deg]", fontsize=8)
        ax.set_ylabel("latitude [deg]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.set_title("moving map", fontsize=9)
        ax.set_autoscale_on(False)

    @staticmethod
    def _tape(ax, title: str):
        ax.set_facecolor(_TAPE_BG)
        ax.set_xlim(0.0, 1.0)
        ax.set_xticks([])
        ax.tick_params(axis="y", colors="black", labelsize=7)
        ax.set_title(title, fontsize=8)
        ax.axhline(0.0, color="orange", linewidth=1.5, zorder=4)  # moved with the centre in draw
        return ax.text(0.5, 0.5, "", transform=ax.transAxes, ha="center", va="center", fontsize=9,
                       family="monospace", color="white", zorder=5,
                       bbox=dict(boxstyle="square", facecolor="black", edgecolor="orange"))

    # --- per row -------------------------------------------------------------------------------

    def draw(self, i):
        """Move every instrument to logged row ``i`` (thesis §5.2.3).

        Horizon: centre c = R(φ)(0, −θ/θ_fs), direction d = (cos φ, sin φ),
        line c ± 1.5 d; ladder lines at θ' ∈ {±10°, ±20°} through
        R(φ)(0, (θ' − θ)/θ_fs). Card mark a at angle 90° − (a − ψ). Tapes:
        y-limits value ± span. Lamp: :data:`LAMP_ON_COLOR` iff
        ``gcas_active[i]``. Map: track rows 0…i, window ±``map_half_width_m``
        around the aircraft (metres to degrees by the spherical-earth scale
        R = 6 371 km, enough for a display window).

        Args:
            i: row index, −n ≤ i < n (negative counts from the end).

        Returns:
            list of the artists changed (for ``FuncAnimation``).

        Raises:
            ValueError: for a non-integer or out-of-range ``i``.
        """
        i = _check_index(i, self.n_rows)
        self.index = i
        d = self.data
        yaw, pitch, roll = (float(x) for x in d["euler_rad"][i])
        changed = []

        # horizon
        R = _rot(roll)
        k = 1.0 / PITCH_FULL_SCALE_RAD
        c = R @ np.array([0.0, -k * pitch])
        u = R @ np.array([1.0, 0.0])
        up = R @ np.array([0.0, 1.0])
        L = 3.0
        p0, p1 = c - 1.5 * u, c + 1.5 * u
        self.horizon_line.set_data([p0[0], p1[0]], [p0[1], p1[1]])
        self.ground_patch.set_xy(np.array([c - L * u, c + L * u, c + L * u - L * up, c - L * u - L * up]))
        for deg, ln, txt in self._ladder:
            cc = R @ np.array([0.0, k * (math.radians(deg) - pitch)])
            half = 0.25 if deg % 20 else 0.4
            a0, a1 = cc - half * u, cc + half * u
            ln.set_data([a0[0], a1[0]], [a0[1], a1[1]])
            tp = cc + (half + 0.12) * u
            txt.set_position((tp[0], tp[1]))
            txt.set_rotation(math.degrees(roll))
        changed += [self.horizon_line, self.ground_patch]

        # heading
        hdg_deg = math.degrees(yaw) % 360.0
        for a, tick, lab in self._card:
            ang = math.radians(90.0 - (a - hdg_deg))
            cs, sn = math.cos(ang), math.sin(ang)
            tick.set_data([0.85 * cs, 1.0 * cs], [0.85 * sn, 1.0 * sn])
            lab.set_position((0.68 * cs, 0.68 * sn))
            lab.set_rotation(math.degrees(ang) - 90.0)
        self.heading_text.set_text(f"HDG {hdg_deg:05.1f}°")
        changed.append(self.heading_text)

        # tapes
        alt = float(d["alt_m"][i])
        self._set_tape(self.ax_altitude, alt, self.altitude_span_m, 100.0)
        self.altitude_text.set_text(f"{alt:6.0f} m")
        self._ground_fill.set_y(alt - 10.0 * self.altitude_span_m)
        self._ground_fill.set_height(float(d["ground_m"][i]) - (alt - 10.0 * self.altitude_span_m))
        vt = float(d["airspeed_mps"][i])
        self._set_tape(self.ax_airspeed, vt, self.airspeed_span_mps, 10.0)
        self.airspeed_text.set_text(f"{vt:5.1f} m/s")
        changed += [self.altitude_text, self.airspeed_text]

        # lamp
        on = bool(d["gcas_active"][i])
        self.lamp.set_facecolor(LAMP_ON_COLOR if on else LAMP_OFF_COLOR)
        changed.append(self.lamp)

        # map
        lat, lon = self._lat_deg[i], self._lon_deg[i]
        self.track_line.set_data(self._lon_deg[: i + 1], self._lat_deg[: i + 1])
        self.aircraft_marker.set_data([lon], [lat])
        self.aircraft_marker.set_marker((3, 0, -hdg_deg))
        half_lat = math.degrees(self.map_half_width_m / 6_371_000.0)
        cos_l = max(math.cos(math.radians(lat)), 1e-6)
        half_lon = half_lat / cos_l
        self.ax_map.set_xlim(lon - half_lon, lon + half_lon)
        self.ax_map.set_ylim(lat - half_lat, lat + half_lat)
        self.ax_map.set_aspect(1.0 / cos_l, adjustable="box")
        changed += [self.track_line, self.aircraft_marker]

        self.time_text.set_text(f"t = {float(d['time_s'][i]):8.2f} s")
        changed.append(self.time_text)
        return changed

    @staticmethod
    def _set_tape(ax, value: float, span: float, step: float) -> None:
        ax.set_ylim(value - span, value + span)
        lo = math.ceil((value - span) / step) * step
        ticks = np.arange(lo, value + span + 0.5 * step, step)
        ticks = ticks[ticks <= value + span]  # ticks outside would widen the view
        ax.set_yticks(ticks)
        ax.set_yticklabels([f"{t:.0f}" for t in ticks])
        ax.set_ylim(value - span, value + span)
        ax.lines[0].set_ydata([value, value])


def draw_panel(fig, log, i, grid=None, **kwargs) -> InstrumentPanel:
    """Draw the instrument panel of logged row ``i`` in ``fig`` (thesis §5.2.3).

    Builds an :class:`InstrumentPanel` and calls :meth:`InstrumentPanel.draw`.

    Args:
        fig: an empty :class:`matplotlib.figure.Figure`.
        log: a :class:`jaxnav.sim.SimLog` of one trajectory.
        i: row index (−n ≤ i < n).
        grid: terrain for the moving map (:class:`jaxnav.math.terrain.TerrainGrid`,
            a shipped terrain name, or ``None``).
        kwargs: further :class:`InstrumentPanel` options.

    Returns:
        the :class:`InstrumentPanel` (its ``fig`` is ``fig``).

    Raises:
        ValueError: as :class:`InstrumentPanel` and :meth:`InstrumentPanel.draw`.
    """
    panel = InstrumentPanel(fig, log, grid, **kwargs)
    panel.draw(i)
    return panel


def animate(log, grid=None, path=None, *, fps: float = 10.0, stride: int = 1, fig=None, dpi: float = 80.0,
            **kwargs):
    """Animate the instrument panel over the logged rows 0, stride, 2·stride, … (thesis §5.2.3).

    Frame j shows row j · stride; the frames play at ``fps`` frames per
    second (interval 1000 / fps ms), so a log of rows every Δt s plays at
    fps · stride · Δt times real time. Show it in a notebook with
    ``IPython.display.HTML(anim.to_jshtml())``.

    Args:
        log: a :class:`jaxnav.sim.SimLog` of one trajectory.
        grid: terrain for the moving map (TerrainGrid, shipped name or ``None``).
        path: ``None`` (do not save), or a file name ending in ``.gif``
            (saved with :class:`matplotlib.animation.PillowWriter`) or
            ``.mp4`` (:class:`matplotlib.animation.FFMpegWriter`, needs the
            ``ffmpeg`` program).
        fps: frames per second, > 0.
        stride: log rows per frame, an integer ≥ 1.
        fig: the figure to draw in (empty); default a new
            :class:`matplotlib.figure.Figure` of 11 × 5.5 in (no pyplot, no backend).
        dpi: resolution of the saved file [dots per inch], > 0.
        kwargs: further :class:`InstrumentPanel` options.

    Returns:
        :class:`matplotlib.animation.FuncAnimation` (its ``panel`` attribute
        is the :class:`InstrumentPanel`).

    Raises:
        ValueError: for bad ``fps``, ``stride``, ``dpi``, ``path`` suffix, log or grid.
        RuntimeError: for an ``.mp4`` path when ffmpeg is not installed.
    """
    from matplotlib import animation
    from matplotlib.figure import Figure

    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a finite number > 0; got {fps!r}")
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ValueError(f"stride must be an integer >= 1; got {stride!r}")
    if isinstance(dpi, bool) or not isinstance(dpi, (int, float)) or not (math.isfinite(dpi) and dpi > 0):
        raise ValueError(f"dpi must be a finite number > 0; got {dpi!r}")
    writer = None
    if path is not None:
        if not isinstance(path, (str, os.PathLike)):
            raise ValueError(f"path must be None or a file name ending in .gif or .mp4; got {path!r}")
        suffix = pathlib.Path(os.fspath(path)).suffix.lower()
        if suffix == ".gif":
            writer = animation.PillowWriter(fps=fps)
        elif suffix == ".mp4":
            if not animation.FFMpegWriter.isAvailable():
                raise RuntimeError(
                    f"cannot write {os.fspath(path)!r}: saving .mp4 needs the ffmpeg program, which was not found "
                    f"(matplotlib rcParams['animation.ffmpeg_path'] = {_ffmpeg_path()!r}); install ffmpeg or save a .gif"
                )
            writer = animation.FFMpegWriter(fps=fps)
        else:
            raise ValueError(f"path must end in .gif or .mp4; got {os.fspath(path)!r}")
    if fig is None:
        fig = Figure(figsize=(11.0, 5.5))
    panel = InstrumentPanel(fig, log, grid, **kwargs)
    frames = list(range(0, panel.n_rows, int(stride)))
    anim = animation.FuncAnimation(fig, panel.draw, frames=frames, init_func=lambda: panel.draw(0),
                                   interval=1000.0 / fps, blit=False, repeat=False)
    anim.panel = panel
    if writer is not None:
        anim.save(os.fspath(path), writer=writer, dpi=dpi)
    return anim


def _ffmpeg_path() -> str:
    import matplotlib

    return str(matplotlib.rcParams["animation.ffmpeg_path"])
