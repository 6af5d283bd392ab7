"""Interactive flight planner on the terrain map (thesis §5.1, App. B §3.2).

The thesis' flight-planning tool lets the user click waypoints onto a map of
the terrain ("Flight Path 2D"), each with latitude, longitude, altitude,
desired airspeed, flight mode (waypoint or terrain follow) and tolerance
(default 200 m); the waypoints can be bubbled up and down the list, deleted
one at a time or cleared; the preliminary flight path, a plot of altitude
against ground altitude, crash warnings and the estimated arrival time at
each waypoint are shown (thesis §5.1; App. B §3.2). :class:`FlightPlanner`
does this on a matplotlib figure, with matplotlib widgets only, so it works
in a desktop window and in an ipympl notebook.

Map coordinates: x is the longitude λ [deg], y the geodetic latitude l
[deg] (``Waypoint.lon_deg = xdata``, ``Waypoint.lat_deg = ydata``, taken
unchanged from the click's data coordinates), on the extent of the
scenario's :class:`jaxnav.math.terrain.TerrainGrid`, with the aspect
1 / cos(l_mid) so that north and east distances have the same scale.

Mouse and keys on the map (handlers :meth:`FlightPlanner.on_press`,
``on_motion``, ``on_release``, ``on_key``, connected with ``mpl_connect``):

=========================  ==========================================================
left click (empty spot)    add a waypoint there with the current defaults
                           (``default_alt_m``, ``default_airspeed_mps``,
                           ``default_terrain_follow``, ``default_tolerance_m``)
left press on a waypoint   select it; drag (motion, release) moves it
shift + left, middle       delete the waypoint nearest to the click
right click                report the ground height (bilinear, thesis (5.4)) and
                           terrain type at the point (``probe``)
``up`` / ``down``          move the selected waypoint earlier / later in the route
``delete`` / ``x``         delete the selected waypoint
``C`` (shift + c)          clear all waypoints
``[`` / ``]``              select the previous / next waypoint
``escape``                 clear the selection
=========================  ==========================================================

After every change the preliminary path is recomputed with
:func:`jaxnav.planning.plan_route` (thesis §5.1) from the scenario's initial
position, altitude, heading ψ0 = ``initial.yaw_deg`` and airspeed
|v_B| (wings level, as :func:`jaxnav.studies.setup.closed_loop_setup` trims it with ``initial.start = "trim"``),
and drawn with its crash point, warnings and arrival times.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
from typing import NamedTuple

import numpy as np

__all__ = ["TerrainProbe", "FlightPlanner"]


class TerrainProbe(NamedTuple):
    """What a right click on the map reports (thesis §5.1: terrain height and type).

    Fields:
        lat_deg, lon_deg: the clicked point [deg] (y and x data coordinates).
        height_m: ground height there, :func:`jaxnav.math.terrain.height_m` [m].
        terrain_type: type code, :func:`jaxnav.math.terrain.terrain_type_at`.
        terrain_type_name: its name in :data:`jaxnav.math.terrain.TERRAIN_TYPES`.
        on_map: whether the point lies on the grid (else the height is the edge's).
    """

    lat_deg: float
    lon_deg: float
    height_m: float
    terrain_type: int
    terrain_type_name: str
    on_map: bool


# Waypoint limits of jaxnav.scenario (App. B §3.2).
_ALT_RANGE = (-400.0, 20000.0)
_SPEED_RANGE = (60.0, 450.0)
_TOL_RANGE = (0.0, 100000.0)


def _number(name: str, v, lo: float, hi: float, *, lo_open: bool = False) -> float:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number; got {v!r}")
    x = float(v)
    bad = not math.isfinite(x) or x > hi or (x <= lo if lo_open else x < lo)
    if bad:
        rng = f"({lo:g}, {hi:g}]" if lo_open else f"[{lo:g}, {hi:g}]"
        raise ValueError(f"{name} must be a number in {rng}; got {v!r}")
    return x


class FlightPlanner:
    """Click-and-drag waypoint editor with the preliminary flight path (thesis §5.1, App. B §3.2).

    Args:
        scenario: the :class:`jaxnav.scenario.Scenario` to edit (its initial
            state, terrain and every other section are kept; the route is
            edited; its waypoints are the starting list).
        fig: the :class:`matplotlib.figure.Figure` to draw in (empty); default
            ``matplotlib.pyplot.figure()`` of the current backend (jaxnav never
            selects one), which is interactive in a window or ipympl notebook.
        planner_params: :class:`jaxnav.planning.PlannerParams` (default ones).
        widgets: add the matplotlib widgets (TextBoxes for the defaults,
            RadioButtons for the flight mode, buttons Up/Down/Delete/Clear).
        pick_radius_px: a press within this many pixels of a waypoint grabs it.
        auto_replan: recompute the preliminary path after every change.

    Attributes:
        waypoints: tuple of :class:`jaxnav.scenario.Waypoint`, the current route.
        selected: index of the selected waypoint or ``None``.
        default_alt_m, default_airspeed_mps, default_terrain_follow,
            default_tolerance_m: settings given to a new waypoint (validated
            on assignment).
        plan, report: the last :class:`jaxnav.planning.PlannedPath` and
            :class:`jaxnav.planning.PlanReport` (``None`` without waypoints).
        probe: the last :class:`TerrainProbe` (right click) or ``None``.
        status: the last message shown (e.g. a rejected click or input).
        ax_map, ax_profile: the map and the altitude/ground-height profile axes.

    Raises:
        ValueError: for a ``scenario`` that is not a Scenario, a ``fig`` that
            is not a Figure, or bad options.
    """

    KEY_UP = "up"
    KEY_DOWN = "down"
    KEYS_DELETE = ("delete", "x")
    KEY_CLEAR = "C"
    KEY_PREV = "["
    KEY_NEXT = "]"
    KEY_DESELECT = "escape"

    def __init__(self, scenario, fig=None, *, planner_params=None, widgets: bool = True,
                 pick_radius_px: float = 10.0, auto_replan: bool = True):
        from matplotlib.figure import Figure

        from jaxnav import planning
        from jaxnav import scenario as scenario_mod

        if not isinstance(scenario, scenario_mod.Scenario):
            raise ValueError(f"scenario must be a jaxnav.scenario.Scenario; got {type(scenario).__name__}")
        if fig is None:
            import matplotlib.pyplot as plt

            fig = plt.figure(figsize=(12.0, 7.5))
        if not isinstance(fig, Figure):
            raise ValueError(f"fig must be a matplotlib.figure.Figure or None; got {type(fig).__name__}")
        if planner_params is None:
            planner_params = planning.PlannerParams()
        if not isinstance(planner_params, planning.PlannerParams):
            raise ValueError(f"planner_params must be a jaxnav.planning.PlannerParams; got {type(planner_params).__name__}")
        self.pick_radius_px = _number("pick_radius_px", pick_radius_px, 0.0, 1e4, lo_open=True)
        if not isinstance(auto_replan, bool):
            raise ValueError(f"auto_replan must be a bool; got {auto_replan!r}")
        if not isinstance(widgets, bool):
            raise ValueError(f"widgets must be a bool; got {widgets!r}")
        self.fig = fig
        self.planner_params = planner_params
        self.auto_replan = auto_replan
        self.plan = None
        self.report = None
        self.probe = None
        self.status = ""
        self.selected = None
        self._drag = None
        self._moved = False
        self._resetting = False
        self._text_boxes = []
        self._plan_artists = []
        self._wp_artists = []
        self._terrain_image = None
        self._probe_artist = None
        last = scenario.route[-1]
        self._alt = float(last.alt_m)
        self._speed = float(last.airspeed_mps)
        self._tf = bool(last.terrain_follow)
        self._tol = float(last.tolerance_m)
        self._build_axes()
        if widgets:
            self._build_widgets()
        self._set_scenario(scenario)
        self._cids = [
            fig.canvas.mpl_connect("button_press_event", self.on_press),
            fig.canvas.mpl_connect("motion_notify_event", self.on_motion),
            fig.canvas.mpl_connect("button_release_event", self.on_release),
            fig.canvas.mpl_connect("key_press_event", self.on_key),
        ]

    # --- defaults (validated) ---------------------------------------------------------------------

    @property
    def default_alt_m(self) -> float:
        """Altitude of a new waypoint [m], −400…20000 (scenario limits)."""
        return self._alt

    @default_alt_m.setter
    def default_alt_m(self, v) -> None:
        self._alt = _number("default_alt_m", v, *_ALT_RANGE)

    @property
    def default_airspeed_mps(self) -> float:
        """Desired true airspeed of a new waypoint [m/s], 60…450."""
        return self._speed

    @default_airspeed_mps.setter
    def default_airspeed_mps(self, v) -> None:
        self._speed = _number("default_airspeed_mps", v, *_SPEED_RANGE)

    @property
    def default_terrain_follow(self) -> bool:
        """Flight mode of a new waypoint: ``False`` waypoint, ``True`` terrain follow."""
        return self._tf

    @default_terrain_follow.setter
    def default_terrain_follow(self, v) -> None:
        if not isinstance(v, (bool, np.bool_)):
            raise ValueError(f"default_terrain_follow must be a bool; got {v!r}")
        self._tf = bool(v)

    @property
    def default_tolerance_m(self) -> float:
        """Reach radius of a new waypoint [m], (0, 100000] (thesis default 200 m)."""
        return self._tol

    @default_tolerance_m.setter
    def default_tolerance_m(self, v) -> None:
        self._tol = _number("default_tolerance_m", v, *_TOL_RANGE, lo_open=True)

    # --- state --------------------------------------------------------------------------------------

    @property
    def waypoints(self) -> tuple:
        """The current route, a tuple of :class:`jaxnav.scenario.Waypoint`."""
        return tuple(self._wps)

    @property
    def scenario(self):
        """The edited :class:`jaxnav.scenario.Scenario`: the original one with the current route.

        Raises:
            ValueError: when the route is empty (a scenario needs one waypoint).
        """
        if not self._wps:
            raise ValueError("the route is empty: a scenario needs at least one waypoint (left click on the map)")
        return dataclasses.replace(self._base, route=tuple(self._wps))

    def save(self, path) -> None:
        """Write the edited scenario to a TOML file with :func:`jaxnav.scenario.save_scenario`.

        Args:
            path: file name (str or path-like).

        Raises:
            ValueError: for a bad path type, an empty route or an invalid scenario
                (:class:`jaxnav.scenario.ScenarioError`); nothing is written then.
        """
        from jaxnav import scenario as scenario_mod

        if not isinstance(path, (str, os.PathLike)):
            raise ValueError(f"path must be a file name; got {path!r}")
        scenario_mod.save_scenario(self.scenario, pathlib.Path(os.fspath(path)))
        self._say(f"saved {os.fspath(path)}")

    def load(self, path) -> None:
        """Replace the scenario by one read with :func:`jaxnav.scenario.load_scenario` and replan.

        Args:
            path: TOML file name (str or path-like; always read as a file).

        Raises:
            ValueError: for a bad path type; :class:`jaxnav.scenario.ScenarioError`
                for an unreadable or invalid file.
        """
        from jaxnav import scenario as scenario_mod

        if not isinstance(path, (str, os.PathLike)):
            raise ValueError(f"path must be a file name; got {path!r}")
        s = scenario_mod.load_scenario(pathlib.Path(os.fspath(path)))
        self._set_scenario(s)
        self._say(f"loaded {os.fspath(path)}")

    # --- editing (also the targets of keys and buttons) -----------------------------------------------

    def add_waypoint(self, lon_deg, lat_deg, index=None) -> None:
        """Add a waypoint at (λ, l) = (lon_deg, lat_deg) with the current defaults.

        Args:
            lon_deg: longitude [deg] (map x), on the terrain map.
            lat_deg: latitude [deg] (map y), on the terrain map.
            index: insert position (default: append at the end).

        Raises:
            ValueError: for a point off the terrain map or a bad index.
        """
        from jaxnav import scenario as scenario_mod

        lon = _number("lon_deg", lon_deg, self._west, self._east)
        lat = _number("lat_deg", lat_deg, self._south, self._north)
        n = len(self._wps)
        if index is None:
            index = n
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index <= n:
            raise ValueError(f"index must be an integer in [0, {n}]; got {index!r}")
        name = self._new_name()
        wp = scenario_mod.Waypoint(lat_deg=lat, lon_deg=lon, alt_m=self._alt, airspeed_mps=self._speed,
                                   terrain_follow=self._tf, tolerance_m=self._tol, name=name)
        self._wps.insert(int(index), wp)
        self.selected = int(index)
        self._changed(f"added {name} at {lat:.5f}°N {lon:.5f}°E")

    def move_waypoint(self, k, lon_deg, lat_deg, *, replan: bool = True) -> None:
        """Move waypoint ``k`` to (lon_deg, lat_deg), clamped to the terrain map.

        Raises:
            ValueError: for a bad index or non-numeric coordinates.
        """
        k = self._index(k)
        lon = min(max(_number("lon_deg", lon_deg, -360.0, 360.0), self._west), self._east)
        lat = min(max(_number("lat_deg", lat_deg, -90.0, 90.0), self._south), self._north)
        self._wps[k] = dataclasses.replace(self._wps[k], lat_deg=lat, lon_deg=lon)
        if replan:
            self._changed(f"moved {self._label(k)} to {lat:.5f}°N {lon:.5f}°E")
        else:
            self._draw_waypoints()
            self.fig.canvas.draw_idle()

    def delete_waypoint(self, k) -> None:
        """Delete waypoint ``k``.

        Raises:
            ValueError: for a bad index.
        """
        k = self._index(k)
        label = self._label(k)
        del self._wps[k]
        if self.selected is not None:
            if self.selected == k:
                self.selected = None
            elif self.selected > k:
                self.selected -= 1
        self._changed(f"deleted {label}")

    def move_selected(self, step: int) -> None:
        """Bubble the selected waypoint ``step`` places later (−1: earlier) in the route (App. B §3.2).

        Raises:
            ValueError: for a step that is not ±1.
        """
        if step not in (-1, 1) or isinstance(step, bool):
            raise ValueError(f"step must be -1 or +1; got {step!r}")
        k = self.selected
        if k is None:
            self._say("no waypoint selected")
            return
        j = k + step
        if not 0 <= j < len(self._wps):
            self._say(f"{self._label(k)} is already {'first' if step < 0 else 'last'}")
            return
        self._wps[k], self._wps[j] = self._wps[j], self._wps[k]
        self.selected = j
        self._changed(f"moved {self._label(j)} to position {j + 1}")

    def clear(self) -> None:
        """Delete all waypoints."""
        self._wps.clear()
        self.selected = None
        self._changed("cleared the route")

    def nearest_waypoint(self, x_px, y_px):
        """(index, distance in pixels) of the waypoint nearest to a display point, or (None, inf)."""
        if not self._wps:
            return None, math.inf
        pts = self.ax_map.transData.transform(np.array([[w.lon_deg, w.lat_deg] for w in self._wps]))
        d = np.hypot(pts[:, 0] - float(x_px), pts[:, 1] - float(y_px))
        k = int(np.argmin(d))
        return k, float(d[k])

    def probe_point(self, lon_deg, lat_deg) -> TerrainProbe:
        """Ground height and terrain type at (lon_deg, lat_deg) (thesis (5.4), §5.1); stored in ``probe``.

        h from :func:`jaxnav.math.terrain.height_m` (bilinear), type from
        :func:`jaxnav.math.terrain.terrain_type_at` (nearest node).

        Raises:
            ValueError: for non-numeric coordinates.
        """
        import jax.numpy as jnp

        from jaxnav.math import terrain

        lon = _number("lon_deg", lon_deg, -360.0, 360.0)
        lat = _number("lat_deg", lat_deg, -90.0, 90.0)
        la = jnp.asarray(math.radians(lat), jnp.float64)
        lo = jnp.asarray(math.radians(lon), jnp.float64)
        h = float(terrain.height_m(self.grid, la, lo, off_grid="clamp"))
        code = int(terrain.terrain_type_at(self.grid, la, lo, off_grid="clamp"))
        on = bool(terrain.inside(self.grid, la, lo))
        self.probe = TerrainProbe(lat, lon, h, code, terrain.TERRAIN_TYPES.get(code, f"type {code}"), on)
        if self._probe_artist is not None:
            self._probe_artist.remove()
        txt = f"ground {h:.0f} m\n{self.probe.terrain_type_name}" + ("" if on else " (off map)")
        self._probe_artist = self.ax_map.annotate(
            txt, (lon, lat), xytext=(12, 12), textcoords="offset points", fontsize=8, zorder=10,
            bbox=dict(boxstyle="round", facecolor="white", alpha=0.85), arrowprops=dict(arrowstyle="->"))
        self._say(f"{lat:.5f}°N {lon:.5f}°E: ground {h:.1f} m, {self.probe.terrain_type_name}")
        return self.probe

    def replan(self) -> None:
        """Recompute the preliminary path now and redraw (see :meth:`_replan`)."""
        self._replan()
        self.fig.canvas.draw_idle()

    def _replan(self) -> None:
        """Recompute the preliminary path with :func:`jaxnav.planning.plan_route` (thesis §5.1) and redraw.

        Start: the scenario's initial latitude, longitude, altitude, heading
        ψ0 = yaw_deg and airspeed |v_B| (wings level). Guidance parameters:
        :meth:`jaxnav.scenario.Scenario.guidance_params`. The route's arrays
        have a capacity of max(8, 2^⌈log2 n⌉) waypoints so that adding one
        seldom recompiles the planner.
        """
        from jaxnav import guidance, planning

        for a in self._plan_artists:
            a.remove()
        self._plan_artists = []
        if not self._wps:
            self.plan = self.report = None
            self._info_text.set_text("no waypoints: left click on the map to add one")
            self._draw_waypoints()
            return
        n = len(self._wps)
        cap = max(8, 1 << (n - 1).bit_length())
        route = guidance.make_route(
            [dict(lat_deg=w.lat_deg, lon_deg=w.lon_deg, alt_m=w.alt_m, airspeed_mps=w.airspeed_mps,
                  terrain_follow=w.terrain_follow, tolerance_m=w.tolerance_m) for w in self._wps],
            max_waypoints=cap)
        ini = self._base.initial
        start = dict(lat_deg=ini.lat_deg, lon_deg=ini.lon_deg, alt_m=ini.alt_m, heading_deg=ini.yaw_deg,
                     airspeed_mps=float(np.linalg.norm(np.asarray(ini.vel_body_mps, dtype=np.float64))))
        path, report = planning.plan_route(route, start, self.grid, params=self.planner_params,
                                           guidance_params=self._base.guidance_params())
        self.plan, self.report = path, report
        v = np.asarray(path.valid)
        lat = np.degrees(np.asarray(path.lat_rad)[v])
        lon = np.degrees(np.asarray(path.lon_rad)[v])
        t = np.asarray(path.time_s)[v]
        ax = self.ax_map
        (ln,) = ax.plot(lon, lat, color="black", linewidth=1.5, zorder=4, label="preliminary path")
        self._plan_artists.append(ln)
        if report.crash is not None:
            c = report.crash
            (cm,) = ax.plot([c.lon_deg], [c.lat_deg], marker="X", markersize=14, color="red",
                            markeredgecolor="white", linestyle="none", zorder=7)
            self._plan_artists.append(cm)
            self._plan_artists.append(ax.annotate(f"CRASH t={c.time_s:.0f} s", (c.lon_deg, c.lat_deg),
                                                  xytext=(8, -14), textcoords="offset points", color="red",
                                                  fontsize=9, weight="bold", zorder=7))
        # profile: altitude against ground height (App. B §3.2)
        axp = self.ax_profile
        (pa,) = axp.plot(t, np.asarray(path.alt_m)[v], color="black", linewidth=1.2)
        fill = axp.fill_between(t, np.asarray(path.terrain_m)[v], np.min(np.asarray(path.terrain_m)[v]) - 50.0,
                                color="saddlebrown", alpha=0.7)
        self._plan_artists += [pa, fill]
        for k, ta in enumerate(report.arrival_times_s):
            if ta is not None:
                self._plan_artists.append(axp.axvline(ta, color="tab:blue", linewidth=0.8, linestyle=":"))
        axp.relim()
        axp.autoscale_view()
        lines = [f"{'route completed' if report.finished else 'route NOT completed'} in {report.duration_s:.0f} s"]
        for k, ta in enumerate(report.arrival_times_s):
            lines.append(f"{k + 1:2d} {self._label(k)[:14]:14s} " + ("  --" if ta is None else f"{ta:6.0f} s"))
        for w in report.warnings[:4]:
            lines.append("! " + (w if len(w) <= 60 else w[:57] + "..."))
        self._info_text.set_text("\n".join(lines))
        self._draw_waypoints()

    # --- event handlers --------------------------------------------------------------------------------

    def on_press(self, event) -> None:
        """Mouse press on the map: add / grab (left), delete nearest (shift+left, middle), probe (right)."""
        if event.inaxes is not self.ax_map or event.xdata is None:
            return
        button = int(event.button) if event.button is not None else 0
        shift = event.key is not None and "shift" in str(event.key)
        if button == 2 or (button == 1 and shift):
            k, _ = self.nearest_waypoint(event.x, event.y)
            if k is None:
                self._say("no waypoint to delete")
            else:
                self.delete_waypoint(k)
            return
        if button == 3:
            self.probe_point(float(event.xdata), float(event.ydata))
            return
        if button != 1:
            return
        k, d = self.nearest_waypoint(event.x, event.y)
        if k is not None and d <= self.pick_radius_px:
            self._drag = k
            self.selected = k
            self._draw_waypoints()
            self._say(f"selected {self._label(k)}")
            return
        try:
            self.add_waypoint(float(event.xdata), float(event.ydata))
        except ValueError as exc:
            self._say(str(exc))

    def on_motion(self, event) -> None:
        """Mouse motion: while dragging, move the grabbed waypoint (the path is replanned on release)."""
        if self._drag is None or event.inaxes is not self.ax_map or event.xdata is None:
            return
        self.move_waypoint(self._drag, float(event.xdata), float(event.ydata), replan=False)
        self._moved = True

    def on_release(self, event) -> None:
        """Mouse release: end a drag at the release point (or the last motion point) and replan."""
        if self._drag is None:
            return
        k, self._drag = self._drag, None
        moved, self._moved = self._moved, False
        if event.inaxes is self.ax_map and event.xdata is not None:
            w = self._wps[k]
            if (float(event.xdata), float(event.ydata)) != (w.lon_deg, w.lat_deg):
                self.move_waypoint(k, float(event.xdata), float(event.ydata))
                return
        if moved:
            w = self._wps[k]
            self._changed(f"moved {self._label(k)} to {w.lat_deg:.5f}°N {w.lon_deg:.5f}°E")

    def on_key(self, event) -> None:
        """Keys: up/down reorder, delete/x delete, C clear, [ ] select, escape deselect (module docs)."""
        if any(tb.capturekeystrokes for tb in self._text_boxes):
            return
        key = event.key
        if key == self.KEY_UP:
            self.move_selected(-1)
        elif key == self.KEY_DOWN:
            self.move_selected(1)
        elif key in self.KEYS_DELETE:
            if self.selected is None:
                self._say("no waypoint selected")
            else:
                self.delete_waypoint(self.selected)
        elif key == self.KEY_CLEAR:
            self.clear()
        elif key in (self.KEY_PREV, self.KEY_NEXT) and self._wps:
            n = len(self._wps)
            if self.selected is None:
                self.selected = 0 if key == self.KEY_NEXT else n - 1
            else:
                self.selected = (self.selected + (1 if key == self.KEY_NEXT else -1)) % n
            self._draw_waypoints()
            self._say(f"selected {self._label(self.selected)}")
        elif key == self.KEY_DESELECT:
            self.selected = None
            self._draw_waypoints()
            self.fig.canvas.draw_idle()

    # --- internals --------------------------------------------------------------------------------------

    def _build_axes(self) -> None:
        fig = self.fig
        self.ax_map = fig.add_axes((0.06, 0.33, 0.58, 0.62))
        self.ax_profile = fig.add_axes((0.06, 0.06, 0.58, 0.18))
        self.ax_profile.set_xlabel("time [s]", fontsize=8)
        self.ax_profile.set_ylabel("altitude / ground [m]", fontsize=8)
        self.ax_profile.tick_params(labelsize=7)
        self.ax_map.set_xlabel("longitude [deg]", fontsize=8)
        self.ax_map.set_ylabel("latitude [deg]", fontsize=8)
        self.ax_map.tick_params(labelsize=7)
        self._info_text = fig.text(0.70, 0.40, "", fontsize=7.5, family="monospace", va="top")
        self._status_text = fig.text(0.70, 0.47, "", fontsize=8, va="center", wrap=True)
        fig.text(0.70, 0.07, "left: add / drag   shift+left, middle: delete\nright: ground height   "
                 "up/down: reorder\ndelete/x: delete selected   C: clear", fontsize=7, va="bottom", color="0.3")

    def _build_widgets(self) -> None:
        from matplotlib.widgets import Button, RadioButtons, TextBox

        fig = self.fig
        specs = [("altitude [m]", "default_alt_m", 0.90), ("airspeed [m/s]", "default_airspeed_mps", 0.85),
                 ("tolerance [m]", "default_tolerance_m", 0.80)]
        self.text_boxes = {}
        for label, attr, y in specs:
            ax = fig.add_axes((0.80, y, 0.12, 0.04))
            tb = TextBox(ax, label + " ", initial=f"{getattr(self, attr):g}", label_pad=0.02)
            tb.on_submit(lambda text, attr=attr: self._submit(attr, text))
            self._text_boxes.append(tb)
            self.text_boxes[attr] = tb
        ax = fig.add_axes((0.80, 0.66, 0.15, 0.11))
        self.mode_buttons = RadioButtons(ax, ("waypoint", "terrain follow"), active=1 if self._tf else 0)
        self.mode_buttons.on_clicked(self._mode_clicked)
        self.buttons = {}
        for j, (label, fn) in enumerate([("Up", lambda _e: self.move_selected(-1)),
                                         ("Down", lambda _e: self.move_selected(1)),
                                         ("Delete", lambda _e: self.on_key(_KeyLike("delete"))),
                                         ("Clear", lambda _e: self.clear())]):
            ax = fig.add_axes((0.70 + 0.07 * j, 0.55, 0.06, 0.045))
            b = Button(ax, label)
            b.on_clicked(fn)
            self.buttons[label] = b

    def _submit(self, attr: str, text: str) -> None:
        if self._resetting:
            return
        try:
            setattr(self, attr, float(text))
            self._say(f"{attr} = {getattr(self, attr):g}")
        except ValueError as exc:
            self._resetting = True
            try:  # show the kept value again without submitting it
                self.text_boxes[attr].set_val(f"{getattr(self, attr):g}")
            finally:
                self._resetting = False
            self._say(f"{attr}: rejected {text!r} ({exc})")

    def _mode_clicked(self, label: str) -> None:
        self.default_terrain_follow = label == "terrain follow"
        self._say(f"new waypoints: {label} mode")

    def _set_scenario(self, s) -> None:
        from jaxnav.math import terrain

        self._base = s
        self._wps = list(s.route)
        self.selected = None
        self._drag = None
        self.grid = s.terrain_grid()
        self._south, self._north, self._west, self._east = terrain.bounds_deg(self.grid)
        ax = self.ax_map
        if self._terrain_image is not None:
            self._terrain_image.remove()
        hl = 0.5 * math.degrees(float(self.grid.dlat_rad))
        hw = 0.5 * math.degrees(float(self.grid.dlon_rad))
        ext = (self._west - hw, self._east + hw, self._south - hl, self._north + hl)
        self._terrain_image = ax.imshow(np.asarray(self.grid.elevation_m), origin="lower", extent=ext,
                                        cmap="terrain", interpolation="nearest", zorder=0)
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim(ext[2], ext[3])
        ax.set_autoscale_on(False)
        ax.set_aspect(1.0 / math.cos(math.radians(0.5 * (self._south + self._north))), adjustable="box")
        ax.set_title(f"{s.name}: terrain {self.grid.name!r}", fontsize=9)
        ax.apply_aspect()
        if self._probe_artist is not None:
            self._probe_artist.remove()
            self._probe_artist = None
        self.probe = None
        if self.auto_replan:
            self._replan()
        else:
            self._draw_waypoints()

    def _draw_waypoints(self) -> None:
        for a in self._wp_artists:
            a.remove()
        self._wp_artists = []
        ax = self.ax_map
        ini = self._base.initial
        lons = [ini.lon_deg] + [w.lon_deg for w in self._wps]
        lats = [ini.lat_deg] + [w.lat_deg for w in self._wps]
        (route,) = ax.plot(lons, lats, linestyle="--", color="white", linewidth=1.0, zorder=5)
        (st,) = ax.plot([ini.lon_deg], [ini.lat_deg], marker="^", color="lime", markeredgecolor="black",
                        markersize=10, linestyle="none", zorder=6)
        (wp,) = ax.plot(lons[1:], lats[1:], marker="o", color="yellow", markeredgecolor="black", markersize=8,
                        linestyle="none", zorder=6)
        self._wp_artists += [route, st, wp]
        arrivals = self.report.arrival_times_s if self.report is not None else ()
        for k, w in enumerate(self._wps):
            ta = arrivals[k] if k < len(arrivals) else None
            txt = f"{k + 1}" + ("" if ta is None else f" t={ta:.0f}s")
            self._wp_artists.append(ax.annotate(txt, (w.lon_deg, w.lat_deg), xytext=(6, 6),
                                                textcoords="offset points", fontsize=8, zorder=6))
        if self.selected is not None and 0 <= self.selected < len(self._wps):
            w = self._wps[self.selected]
            (sel,) = ax.plot([w.lon_deg], [w.lat_deg], marker="o", markersize=14, markerfacecolor="none",
                             markeredgecolor="red", markeredgewidth=2.0, linestyle="none", zorder=7)
            self._wp_artists.append(sel)

    def _changed(self, message: str) -> None:
        if self.auto_replan:
            self._replan()
        else:
            self.plan = self.report = None
            self._draw_waypoints()
        self._say(message)

    def _say(self, message: str) -> None:
        self.status = message
        self._status_text.set_text(message)
        self.fig.canvas.draw_idle()

    def _index(self, k) -> int:
        n = len(self._wps)
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < n:
            raise ValueError(f"waypoint index must be an integer in [0, {n - 1}]; got {k!r}" if n else
                             f"waypoint index {k!r}: the route is empty")
        return int(k)

    def _label(self, k: int) -> str:
        w = self._wps[k]
        return w.name if w.name else f"waypoint {k + 1}"

    def _new_name(self) -> str:
        names = {w.name for w in self._wps}
        j = len(self._wps) + 1
        while f"WP{j}" in names:
            j += 1
        return f"WP{j}"


class _KeyLike(NamedTuple):
    key: str
