"""Interactive flight planner (jaxnav.planner_gui) driven by synthetic matplotlib events.

Events are built like a backend builds them: a display point from the map's
data→display transform, then ``MouseEvent``/``KeyEvent`` on the figure's
canvas, which compute ``inaxes``, ``xdata`` and ``ydata`` themselves. The GUI
documents that a waypoint gets ``lon_deg = xdata`` and ``lat_deg = ydata``
unchanged, and the TOML writer writes shortest round-trip reprs, so the
saved and reloaded coordinates are compared with ``==``.
"""

import math

import matplotlib

matplotlib.use("Agg")

import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.backend_bases import KeyEvent, MouseEvent  # noqa: E402

from jaxnav import planner_gui, scenario  # noqa: E402
from jaxnav.math import terrain  # noqa: E402


@pytest.fixture(scope="module")
def base():
    return scenario.load_example("simple_ins")


@pytest.fixture
def gui(base):
    fig = plt.figure(figsize=(10, 6))
    g = planner_gui.FlightPlanner(base, fig)
    fig.canvas.draw()
    yield g
    plt.close(fig)


def _mouse(g, name, lon, lat, button=1, key=None):
    x, y = g.ax_map.transData.transform((lon, lat))
    return MouseEvent(name, g.fig.canvas, float(x), float(y), button=button, key=key)


def _key(g, key):
    return KeyEvent("key_press_event", g.fig.canvas, key)


def _bilinear_np(grid, lat_deg, lon_deg):
    """Thesis (5.4) written independently with NumPy on the grid nodes."""
    e = np.asarray(grid.elevation_m)
    u = (math.radians(lat_deg) - float(grid.lat0_rad)) / float(grid.dlat_rad)
    v = (math.radians(lon_deg) - float(grid.lon0_rad)) / float(grid.dlon_rad)
    i, j = int(math.floor(u)), int(math.floor(v))
    t, s = u - i, v - j
    west = e[i, j] * (1 - t) + e[i + 1, j] * t
    east = e[i, j + 1] * (1 - t) + e[i + 1, j + 1] * t
    return west * (1 - s) + east * s


def test_click_drag_delete_save_reload(gui, base, tmp_path):
    g = gui
    g.on_key(_key(g, "C"))  # clear the example's route
    assert g.waypoints == () and g.plan is None
    g.default_alt_m = 2000.0
    g.default_airspeed_mps = 220.0
    clicks = [(-84.30, 36.30), (-84.20, 36.33), (-84.25, 36.24)]
    expected = []
    for lon, lat in clicks:
        ev = _mouse(g, "button_press_event", lon, lat)
        assert ev.inaxes is g.ax_map
        # the first click goes through the canvas (checks the mpl_connect wiring)
        if not expected:
            g.fig.canvas.callbacks.process("button_press_event", ev)
        else:
            g.on_press(ev)
        g.on_release(_mouse(g, "button_release_event", lon, lat))
        expected.append((ev.xdata, ev.ydata))
        # the display → data round trip is good to ~1e-12 deg (float64 affine maps)
        assert abs(ev.xdata - lon) < 1e-9 and abs(ev.ydata - lat) < 1e-9
    assert [(w.lon_deg, w.lat_deg) for w in g.waypoints] == expected
    assert all(w.alt_m == 2000.0 and w.airspeed_mps == 220.0 and w.tolerance_m == 200.0 for w in g.waypoints)
    assert g.report.n_waypoints == 3 and all(t is not None for t in g.report.arrival_times_s)
    # arrivals are in route order
    assert list(g.report.arrival_times_s) == sorted(g.report.arrival_times_s)

    # drag waypoint 2: press on it, move, release elsewhere
    lon1, lat1 = expected[1]
    g.on_press(_mouse(g, "button_press_event", lon1, lat1))
    assert g.selected == 1
    g.on_motion(_mouse(g, "motion_notify_event", -84.21, 36.31))
    rel = _mouse(g, "button_release_event", -84.22, 36.29)
    g.on_release(rel)
    expected[1] = (rel.xdata, rel.ydata)
    assert [(w.lon_deg, w.lat_deg) for w in g.waypoints] == expected
    # the plan was recomputed for the moved waypoint
    assert g.report.waypoints_deg[1][:2] == pytest.approx((rel.ydata, rel.xdata), abs=1e-12)

    # delete the first waypoint with a middle click near it
    g.on_press(_mouse(g, "button_press_event", expected[0][0] + 0.002, expected[0][1], button=2))
    del expected[0]
    assert [(w.lon_deg, w.lat_deg) for w in g.waypoints] == expected
    assert g.report.n_waypoints == 2

    out = tmp_path / "planned.toml"
    g.save(out)
    s = scenario.load_scenario(out)
    assert [(w.lon_deg, w.lat_deg) for w in s.route] == expected
    assert s.initial == base.initial and s.terrain == base.terrain and s.gcas == base.gcas

    # the planner's own loader gives the same route back
    g.clear()
    g.load(out)
    assert [(w.lon_deg, w.lat_deg) for w in g.waypoints] == expected


def test_right_click_reports_ground_height(gui):
    g = gui
    lon, lat = -84.2345, 36.2711
    ev = _mouse(g, "button_press_event", lon, lat, button=3)
    n_before = len(g.waypoints)
    g.on_press(ev)
    assert len(g.waypoints) == n_before  # probing adds nothing
    p = g.probe
    assert (p.lon_deg, p.lat_deg) == (ev.xdata, ev.ydata)
    h = float(terrain.height_m(g.grid, jnp.asarray(math.radians(p.lat_deg)), jnp.asarray(math.radians(p.lon_deg))))
    assert p.height_m == h
    # independent bilinear: equal up to float64 rounding of ~1000 m heights
    assert abs(p.height_m - _bilinear_np(g.grid, p.lat_deg, p.lon_deg)) < 1e-6
    assert p.terrain_type_name == terrain.TERRAIN_TYPES[p.terrain_type] and p.on_map
    assert f"{p.height_m:.0f} m" in g._probe_artist.get_text()


def test_reorder_keys_and_shift_delete(gui):
    g = gui
    names = [w.name for w in g.waypoints]  # the example's six
    g.on_key(_key(g, "]"))
    g.on_key(_key(g, "]"))
    assert g.selected == 1
    g.on_key(_key(g, "down"))
    assert [w.name for w in g.waypoints] == [names[0], names[2], names[1]] + names[3:]
    assert g.selected == 2
    g.on_key(_key(g, "up"))
    g.on_key(_key(g, "up"))
    assert [w.name for w in g.waypoints] == [names[1], names[0]] + names[2:]
    w = g.waypoints[3]
    g.on_press(_mouse(g, "button_press_event", w.lon_deg, w.lat_deg, button=1, key="shift"))
    assert [x.name for x in g.waypoints] == [names[1], names[0], names[2]] + names[4:]
    g.on_key(_key(g, "escape"))
    g.on_key(_key(g, "delete"))  # nothing selected: nothing deleted
    assert len(g.waypoints) == 5


def test_crash_warning_shown(gui):
    g = gui
    g.clear()
    g.default_alt_m = 100.0  # below the Cumberland ridges (400–1076 m)
    g.on_press(_mouse(g, "button_press_event", -84.22, 36.32))
    assert g.report.crash is not None
    assert g.plan is not None and bool(g.plan.crashed)
    markers = [ln for ln in g.ax_map.lines if ln.get_marker() == "X"]
    assert len(markers) == 1
    assert markers[0].get_xdata()[0] == pytest.approx(g.report.crash.lon_deg, abs=1e-12)
    assert "CRASH" in " ".join(g.report.warnings)


def test_widgets_set_defaults(gui):
    g = gui
    g.text_boxes["default_alt_m"].set_val("2500")
    assert g.default_alt_m == 2500.0
    g.text_boxes["default_airspeed_mps"].set_val("abc")
    assert g.default_airspeed_mps == 180.0 and "abc" in g.status  # rejected, value kept
    g.text_boxes["default_tolerance_m"].set_val("-5")
    assert g.default_tolerance_m == 200.0 and "default_tolerance_m" in g.status
    g.mode_buttons.set_active(1)
    assert g.default_terrain_follow is True
    g.on_press(_mouse(g, "button_press_event", -84.25, 36.35))
    assert g.waypoints[-1].terrain_follow and g.waypoints[-1].alt_m == 2500.0


def test_bad_input(gui, base):
    g = gui
    with pytest.raises(ValueError, match="default_airspeed_mps"):
        g.default_airspeed_mps = 10.0
    with pytest.raises(ValueError, match="default_terrain_follow"):
        g.default_terrain_follow = "yes"
    with pytest.raises(ValueError, match="lat_deg"):
        g.add_waypoint(-84.25, 50.0)  # off the Jacksboro map
    with pytest.raises(ValueError, match="scenario"):
        planner_gui.FlightPlanner("simple_ins")
    g.clear()
    with pytest.raises(ValueError, match="empty"):
        g.save("never.toml")
