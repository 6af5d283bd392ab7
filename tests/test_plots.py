"""Evaluation plots (jaxnav.plots; thesis App. B §5) drawn from a real closed-loop flight.

One module-scoped flight: the shipped ``gcas_ridge`` route into Cross
Mountain with the external INS switched on (tactical-grade IMU errors and
random initial INS errors, so the INS errors are not zero), 30 s logged
every 0.2 s — GCAS takes control at about 14 s. Five more draws of the same
compiled flight give a small Monte Carlo study. Every plot is rendered to
PNG and its artists are compared with the data, recomputed in the test where
the plot derives something (estimated position, along-track distance,
activation periods, singular values). What the figures say is checked as
well: axis labels in words with the unit the numbers are drawn in (read back
from the line data against conversion factors written out here), elevation
colour bars, the ground filled down to the axes' edge, legends listing only
labelled artists with data and time axes ending at the data.
"""

import io
import math

import matplotlib

matplotlib.use("Agg")  # tests only: render without a display

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from jaxnav import labels, planning, plots  # noqa: E402
from jaxnav.aircraft import linearize  # noqa: E402
from jaxnav.studies import montecarlo  # noqa: E402
from jaxnav.math import terrain  # noqa: E402
from jaxnav import scenario as S  # noqa: E402
from jaxnav import sim  # noqa: E402
from jaxnav.studies.setup import closed_loop_setup

T_S = 30.0
DECIMATE = 20
N_DRAWS = 6
A_M = 6378137.0  # WGS-84 semi-major axis [m]
E2 = (1.0 / 298.257223563) * (2.0 - 1.0 / 298.257223563)  # WGS-84 first eccentricity squared


def _scenario():
    d = S.scenario_to_dict(S.load_example("gcas_ridge"))
    d["name"] = "gcas_ridge_ins"
    d["sensors"]["imu"] = {"preset": "tactical"}
    d["simulation"]["subsystems"]["external_ins"] = True
    d["initial_ins_errors"] = {
        "position_m": {"mean": [0.0, 0.0, 0.0], "std": [5.0, 5.0, 2.0]},
        "velocity_mps": {"mean": [0.0, 0.0, 0.0], "std": [0.1, 0.1, 0.05]},
        "attitude_deg": {"mean": [0.0, 0.0, 0.0], "std": [0.01, 0.01, 0.05]},
    }
    return S.scenario_from_dict(d)


def _render(fig):
    assert isinstance(fig, Figure)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=50)
    assert buf.tell() > 1000


#: Display unit → factor from the SI unit, written out independently of jaxnav.labels.
UNIT_FACTOR = {"m": 1.0, "m/s": 1.0, "s": 1.0, "km": 1e-3, "mrad": 1e3, "deg": 180.0 / math.pi,
               "deg/s": 180.0 / math.pi, "%": 100.0, "g": 1.0, "0/1": 1.0}  # fmt: skip


def _unit_of(label):
    """The unit in the trailing "[...]" of an axis label."""
    assert label.endswith("]") and " [" in label, label
    return label[label.rindex("[") + 1 : -1]


def _artist_has_data(a):
    if hasattr(a, "get_data_3d"):
        return len(a.get_data_3d()[0]) > 0
    if hasattr(a, "get_xdata"):
        return len(a.get_xdata()) > 0 and np.isfinite(np.asarray(a.get_ydata(), float)).any()
    if hasattr(a, "get_paths"):
        return any(len(p.vertices) for p in a.get_paths())
    return True


def _legend_labels(ax):
    """The legend's texts, checked: non-empty, no "_" names, each the label of an artist of ``ax`` with data."""
    leg = ax.get_legend()
    assert leg is not None
    texts = [t.get_text() for t in leg.get_texts()]
    drawn = {a.get_label() for a in ax.lines + ax.collections + ax.patches if _artist_has_data(a)}
    for t in texts:
        assert t.strip() and not t.startswith("_"), texts
        assert t in drawn or t in terrain.TERRAIN_TYPES.values(), (t, drawn)
    assert len(set(texts)) == len(texts)
    return texts


def _ground_fill(ax):
    fills = [c for c in ax.collections if c.get_gid() == "ground fill"]
    assert len(fills) == 1
    return fills[0]


def _check_ground_fill(ax, xs, ground):
    """The fill's lower edge is the axes' lower limit, its upper edge the terrain profile."""
    v = _ground_fill(ax).get_paths()[0].vertices
    y_lo, y_hi = ax.get_ylim()
    assert v[:, 1].min() == y_lo
    assert y_lo < ground.min() and y_hi > ground.max()
    # at each logged x the polygon spans [axes bottom, terrain height]
    for k in (0, len(xs) // 2, len(xs) - 1):
        ys = v[v[:, 0] == xs[k], 1]
        np.testing.assert_allclose([ys.min(), ys.max()], [y_lo, ground[k]], rtol=1e-14)


def _colorbar_axes(fig, main_ax):
    others = [a for a in fig.axes if a is not main_ax]
    assert len(others) == 1
    return others[0]


def _span_x(patch):
    """(x0, x1) of an axvspan patch in data coordinates (Rectangle or Polygon)."""
    if hasattr(patch, "get_width"):
        return patch.get_x(), patch.get_x() + patch.get_width()
    xy = np.asarray(patch.get_xy())
    return xy[:, 0].min(), xy[:, 0].max()


@pytest.fixture(scope="module")
def flight():
    sc = _scenario()
    setup = closed_loop_setup(sc)
    key = jax.random.key(7)
    runs = [sim.run(setup, max_time_s=T_S, decimate=DECIMATE, key=key, draw_index=i) for i in range(N_DRAWS)]
    log = jax.tree_util.tree_map(np.asarray, runs[0].log)
    logs = [jax.tree_util.tree_map(np.asarray, r.log) for r in runs]
    path, report = planning.plan_route(
        sc.route_pytree(),
        {"lat_deg": 36.30, "lon_deg": -84.23056, "alt_m": 750.0, "heading_deg": 180.0, "airspeed_mps": 230.0},
        sc.terrain_grid(),
    )
    return dict(sc=sc, grid=sc.terrain_grid(), log=log, logs=logs, path=path, report=report,
                route=sc.route_pytree())  # fmt: skip


def test_the_flight_used_has_gcas_activation_ins_errors_and_a_planned_crash(flight):
    log = flight["log"]
    assert log.gcas_active.any() and not log.gcas_active.all()
    assert np.abs(log.ins_pos_err_ned_m).max() > 0.1  # random initial errors of metres
    assert flight["report"].crash is not None and flight["report"].clearance_warnings


# --- error plots -----------------------------------------------------------------------------


def test_plot_nav_errors_draws_the_logged_ins_errors(flight):
    log = flight["log"]
    fig = plots.plot_nav_errors(log)
    _render(fig)
    assert len(fig.axes) == 3
    for ax, name, ylabel in zip(fig.axes, ("ins_pos_err_ned_m", "ins_vel_err_ned_mps", "ins_psi_rad"),
                                ("position error [m]", "velocity error [m/s]", "attitude error ψ [mrad]")):  # fmt: skip
        assert ax.get_ylabel() == ylabel
        scale = UNIT_FACTOR[_unit_of(ylabel)]
        assert len(ax.lines) == 3
        assert _legend_labels(ax) == ["north", "east", "down"]
        assert ax.get_xlim() == (log.time_s[0], log.time_s[-1])
        for j in range(3):
            np.testing.assert_array_equal(ax.lines[j].get_xdata(), log.time_s)
            # exact: the plot only scales by a power of ten (≤ 1 ulp from the multiplication)
            np.testing.assert_allclose(ax.lines[j].get_ydata(), scale * getattr(log, name)[:, j], rtol=1e-15)
    assert fig.axes[-1].get_xlabel() == "time [s]"
    with pytest.raises(ValueError, match="log must be a jaxnav.sim.SimLog"):
        plots.plot_nav_errors({"time_s": log.time_s})


def test_plot_true_vs_estimated_rows_and_lines(flight):
    log = flight["log"]
    est_vel = log.vel_ned_mps + log.ins_vel_err_ned_mps  # δv = v̂ − v
    est_att = log.euler_rad + 0.01
    fig = plots.plot_true_vs_estimated(log.time_s, None, log.vel_ned_mps, log.euler_rad, None, est_vel, est_att)
    _render(fig)
    assert len(fig.axes) == 6  # velocity and attitude rows, 3 components each
    ax_v = fig.axes[:3]
    ax_a = fig.axes[3:]
    assert [a.get_ylabel() for a in ax_v] == ["north velocity [m/s]", "east velocity [m/s]", "down velocity [m/s]"]
    assert [a.get_ylabel() for a in ax_a] == ["yaw angle [deg]", "pitch angle [deg]", "roll angle [deg]"]
    for j in range(3):
        np.testing.assert_array_equal(ax_v[j].lines[0].get_ydata(), log.vel_ned_mps[:, j])
        np.testing.assert_array_equal(ax_v[j].lines[1].get_ydata(), est_vel[:, j])
        assert ax_a[j].get_xlabel() == "time [s]"
        assert ax_a[j].get_xlim() == ax_v[j].get_xlim() == (log.time_s[0], log.time_s[-1])
    # pitch: degrees, as given
    np.testing.assert_allclose(ax_a[1].lines[1].get_ydata(), np.degrees(est_att[:, 1]), rtol=1e-15)
    # this flight heads south: the logged yaw jumps between ±180°; drawn as one line (steps < 1°) that
    # equals the given angle modulo 360°, and the estimate sits 0.01 rad above the truth throughout
    assert np.abs(np.diff(log.euler_rad[:, 0])).max() > math.pi
    for j in (0, 2):
        tr, es = ax_a[j].lines[0].get_ydata(), ax_a[j].lines[1].get_ydata()
        assert np.abs(np.diff(tr)).max() < 1.0
        wrapped = (tr - np.degrees(log.euler_rad[:, j]) + 180.0) % 360.0 - 180.0
        np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)
        np.testing.assert_allclose(es - tr, math.degrees(0.01), rtol=1e-9)
    assert _legend_labels(ax_v[0]) == ["true", "estimated"]
    # labels given: drawn as given (no conversion)
    fig = plots.plot_true_vs_estimated(log.time_s, None, None, log.euler_rad, None, None, est_att,
                                       att_labels=("yaw [rad]", "pitch [rad]", "roll [rad]"))  # fmt: skip
    assert fig.axes[1].get_ylabel() == "pitch [rad]"
    np.testing.assert_array_equal(fig.axes[1].lines[1].get_ydata(), est_att[:, 1])
    with pytest.raises(ValueError, match="att_labels must be three non-empty strings"):
        plots.plot_true_vs_estimated(log.time_s, None, None, log.euler_rad, None, None, est_att,
                                     att_labels=("yaw", "", "roll"))  # fmt: skip
    with pytest.raises(ValueError, match="est_vel has 3 rows but time_s has"):
        plots.plot_true_vs_estimated(log.time_s, None, log.vel_ned_mps, None, None, est_vel[:3], None)
    with pytest.raises(ValueError, match="true_pos and est_pos must both be given"):
        plots.plot_true_vs_estimated(log.time_s, log.vel_ned_mps, None, None, None, None, None)
    with pytest.raises(ValueError, match=r"must have shape \(n, 3\)"):
        plots.plot_true_vs_estimated(log.time_s, log.vel_ned_mps[:, :2], None, None, est_vel[:, :2], None, None)
    with pytest.raises(ValueError, match="at least one"):
        plots.plot_true_vs_estimated(log.time_s, None, None, None, None, None, None)


# --- map, 3-D, altitude ------------------------------------------------------------------------


def _estimated_deg_reference(log):
    """l̂ = l + δn/(R_N + h), L̂ = L + δe/((R_E + h) cos l) with the WGS-84 radii written out."""
    s2 = np.sin(log.lat_rad) ** 2
    r_n = A_M * (1.0 - E2) / (1.0 - E2 * s2) ** 1.5
    r_e = A_M / np.sqrt(1.0 - E2 * s2)
    lat = log.lat_rad + log.ins_pos_err_ned_m[:, 0] / (r_n + log.alt_m)
    lon = log.lon_rad + log.ins_pos_err_ned_m[:, 1] / ((r_e + log.alt_m) * np.cos(log.lat_rad))
    return np.degrees(lat), np.degrees(lon)


def test_plot_map_paths_waypoints_and_terrain(flight):
    log, grid, path = flight["log"], flight["grid"], flight["path"]
    lms = terrain.LANDMARKS["jacksboro"]
    fig = plots.plot_map(grid, log, planned=path, waypoints=flight["route"], landmarks=lms, estimated="ins",
                         contours=5)  # fmt: skip
    _render(fig)
    assert len(fig.axes) == 2  # the map and its elevation colour bar
    ax = fig.axes[0]
    assert ax.get_xlabel() == "longitude [deg]" and ax.get_ylabel() == "latitude [deg]"
    cax = _colorbar_axes(fig, ax)
    assert cax.get_ylabel() == "terrain elevation [m]"
    elev = np.asarray(grid.elevation_m)
    np.testing.assert_allclose(cax.get_ylim(), [elev.min(), elev.max()], rtol=1e-14)
    by_label = {ln.get_label(): ln for ln in ax.lines}
    np.testing.assert_array_equal(by_label["true path"].get_xdata(), np.degrees(log.lon_rad))
    np.testing.assert_array_equal(by_label["true path"].get_ydata(), np.degrees(log.lat_rad))
    lat_e, lon_e = _estimated_deg_reference(log)
    # the radii differ from jaxnav's only by rounding (~1e-16 relative); δ/R ~ 1e-6 rad, so 1e-12 deg is ample
    np.testing.assert_allclose(by_label["estimated path"].get_ydata(), lat_e, rtol=0, atol=1e-12)
    np.testing.assert_allclose(by_label["estimated path"].get_xdata(), lon_e, rtol=0, atol=1e-12)
    v = np.asarray(path.valid)
    np.testing.assert_array_equal(by_label["preliminary path"].get_ydata(), np.degrees(np.asarray(path.lat_rad)[v]))
    crash = flight["report"].crash
    np.testing.assert_allclose(by_label["predicted crash"].get_ydata(), [crash.lat_deg], rtol=1e-14)
    wp = by_label["waypoints"]
    np.testing.assert_allclose(wp.get_ydata(), [w[0] for w in flight["report"].waypoints_deg], rtol=1e-14)
    texts = [t.get_text() for t in ax.texts]
    assert "0" in texts and "1" in texts and all(lm.name in texts for lm in lms)
    assert set(_legend_labels(ax)) >= {"true path", "estimated path", "preliminary path", "waypoints",
                                       "predicted crash"}  # fmt: skip
    # the hillshade covers the grid: node centres ± half a cell
    s, n, w, e = terrain.bounds_deg(grid)
    x0, x1, y0, y1 = ax.images[0].get_extent()
    half_lat = 0.5 * math.degrees(float(grid.dlat_rad))
    np.testing.assert_allclose([y0, y1], [s - half_lat, n + half_lat], rtol=1e-14)
    assert x0 < w < e < x1
    # waypoints given as a list in degrees give the same markers
    fig2 = plots.plot_map(grid, waypoints=[(36.19833, -84.23056, 750.0, 230.0), {"lat_deg": 36.175, "lon_deg": -84.23}])
    np.testing.assert_allclose(fig2.axes[0].lines[0].get_ydata(), [36.19833, 36.175])

    with pytest.raises(ValueError, match="grid must be a jaxnav.math.terrain.TerrainGrid"):
        plots.plot_map(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="estimated must be one of"):
        plots.plot_map(grid, log, estimated="kalman")
    with pytest.raises(ValueError, match="needs the log"):
        plots.plot_map(grid, estimated="ins")
    with pytest.raises(ValueError, match=r"waypoints\[0\] must give lat_deg and lon_deg"):
        plots.plot_map(grid, waypoints=[{"lat": 1.0}])
    with pytest.raises(ValueError, match="planned must be a jaxnav.planning.PlannedPath"):
        plots.plot_map(grid, planned=flight["report"])


def test_plot_3d_path_over_surface(flight):
    log, grid = flight["log"], flight["grid"]
    fig = plots.plot_3d(grid, log, max_nodes=40)
    _render(fig)
    ax = fig.axes[0]
    assert ax.name == "3d"
    assert ax.get_zlabel() == "altitude [m]" and ax.get_xlabel() == "longitude [deg]"
    assert ax.get_ylabel() == "latitude [deg]"
    cax = _colorbar_axes(fig, ax)
    assert cax.get_ylabel() == "terrain elevation [m]"
    lo, hi = cax.get_ylim()
    # the bar covers the drawn (cropped) terrain: within the grid's range, spanning the ground flown over
    elev = np.asarray(grid.elevation_m)
    assert elev.min() <= lo < log.ground_m.min() and log.ground_m.max() < hi <= elev.max()
    assert _legend_labels(ax) == ["true path"]
    x, y, z = ax.lines[0].get_data_3d()
    np.testing.assert_array_equal(z, log.alt_m)
    np.testing.assert_array_equal(x, np.degrees(log.lon_rad))
    np.testing.assert_array_equal(y, np.degrees(log.lat_rad))
    assert len(ax.collections) == 1  # the terrain surface
    with pytest.raises(ValueError, match="max_nodes must be an integer >= 2"):
        plots.plot_3d(grid, log, max_nodes=1)
    with pytest.raises(ValueError, match="margin must be"):
        plots.plot_3d(grid, log, margin=-0.1)


def test_plot_altitude_time_and_distance_with_plan_warnings(flight):
    log, report = flight["log"], flight["report"]
    margin = 150.0
    fig = plots.plot_altitude(log, report, clearance_warning_m=margin)
    _render(fig)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "time [s]" and ax.get_ylabel() == "altitude [m]"
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), log.alt_m)
    np.testing.assert_array_equal(ax.lines[1].get_ydata(), log.ground_m)
    assert ax.get_xlim() == (log.time_s[0], log.time_s[-1])
    _check_ground_fill(ax, log.time_s, log.ground_m)
    crash_lines = [ln for ln in ax.lines if ln.get_label() == "predicted crash"]
    assert log.time_s[0] <= report.crash.time_s <= log.time_s[-1]
    assert len(crash_lines) == 1 and np.all(np.asarray(crash_lines[0].get_xdata()) == report.crash.time_s)
    # the planned stretches are drawn inside the logged time span (this one runs past the 30 s logged)
    t0, t1 = log.time_s[0], log.time_s[-1]
    spans = sorted(_span_x(p) for p in ax.patches)
    expected = sorted((max(w.start_time_s, t0), min(w.end_time_s, t1)) for w in report.clearance_warnings
                      if w.start_time_s <= t1 and w.end_time_s >= t0)  # fmt: skip
    assert expected and any(w.end_time_s > t1 for w in report.clearance_warnings)
    np.testing.assert_allclose(spans, expected, rtol=1e-14)
    low = [ln for ln in ax.lines if ln.get_label() == f"clearance < {margin:g} m"][0]
    mask = (log.alt_m - log.ground_m) < margin
    assert mask.any()
    np.testing.assert_array_equal(low.get_xdata(), log.time_s[mask])
    assert _legend_labels(ax) == ["altitude", "terrain height", "planned clearance < margin", "predicted crash",
                                  f"clearance < {margin:g} m"]  # fmt: skip

    # nothing below the margin, warnings after the logged span: no empty legend entries, no spans
    late = [planning.CrashWarning(t1 + 5.0, 36.2, -84.2, 700.0),
            planning.ClearanceWarning(t1 + 1.0, t1 + 9.0, 10.0, t1 + 2.0, 36.2, -84.2)]  # fmt: skip
    fig = plots.plot_altitude(log, late, clearance_warning_m=-1e4)
    _render(fig)
    ax = fig.axes[0]
    assert _legend_labels(ax) == ["altitude", "terrain height"]
    assert not ax.patches and len(ax.lines) == 3 and len(ax.lines[2].get_xdata()) == 0

    # along-track distance: compare with the trapezoidal integral of the logged horizontal speed
    fig = plots.plot_altitude(log, report, x="distance")
    _render(fig)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "along-track distance [km]"
    v_h = np.hypot(log.vel_ned_mps[:, 0], log.vel_ned_mps[:, 1])
    s_ref = np.concatenate([[0.0], np.cumsum(0.5 * (v_h[1:] + v_h[:-1]) * np.diff(log.time_s))]) / 1e3
    # chord sum vs speed integral over 0.2 s steps: the speed varies smoothly (pull-up ≲ 9 g), the
    # trapezoid error is O(Δt² v̈) per step — well under 1 m over the 6.5 km flown; allow 5 m
    xs = ax.lines[0].get_xdata()
    np.testing.assert_allclose(xs, s_ref, rtol=0, atol=5e-3)
    assert ax.get_xlim() == (0.0, xs[-1])
    _check_ground_fill(ax, xs, log.ground_m)
    (a, b), = [_span_x(p) for p in ax.patches]
    assert b == xs[-1] and 0.0 < a < b

    with pytest.raises(ValueError, match="x must be one of"):
        plots.plot_altitude(log, x="range")
    with pytest.raises(ValueError, match=r"warnings\[0\] must be a CrashWarning or ClearanceWarning"):
        plots.plot_altitude(log, ["crash"])
    with pytest.raises(ValueError, match="clearance_warning_m must be"):
        plots.plot_altitude(log, clearance_warning_m=float("nan"))


def _runs_reference(t, flag):
    out, start = [], None
    for k, f in enumerate(flag):
        if f and start is None:
            start = k
        if not f and start is not None:
            out.append((t[start], t[k - 1]))
            start = None
    if start is not None:
        out.append((t[start], t[-1]))
    return out


def test_plot_gcas_marks_the_activation_periods(flight):
    log = flight["log"]
    fig = plots.plot_gcas(log)
    _render(fig)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "time [s]" and ax.get_ylabel() == "altitude [m]"
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), log.ground_m)
    np.testing.assert_array_equal(ax.lines[1].get_ydata(), log.alt_m)
    assert ax.get_xlim() == (log.time_s[0], log.time_s[-1])
    _check_ground_fill(ax, log.time_s, log.ground_m)
    ref = _runs_reference(log.time_s, log.gcas_active)
    assert ref
    assert sorted(_span_x(p) for p in ax.patches) == ref
    mark = ax.lines[2]
    assert mark.get_label() == "GCAS in control"
    np.testing.assert_array_equal(mark.get_xdata(), log.time_s[log.gcas_active])
    np.testing.assert_array_equal(mark.get_ydata(), log.alt_m[log.gcas_active])
    assert {"terrain profile", "trajectory", "GCAS active", "GCAS in control"} == set(_legend_labels(ax))
    assert f"{len(ref)} activation" in ax.get_title()
    # the periods are where the aircraft climbs away from the ridge: vertical speed up at their ends
    for a, b in ref:
        k = int(np.flatnonzero(log.time_s == b)[0])
        assert log.vel_ned_mps[k, 2] < 0.0
    fig = plots.plot_gcas(log, x="distance")
    _render(fig)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "along-track distance [km]"
    xs = ax.lines[0].get_xdata()
    assert xs[0] == 0.0 and ax.get_xlim() == (0.0, xs[-1])
    _check_ground_fill(ax, xs, log.ground_m)
    # a flight without GCAS: no activation entries in the legend
    calm = log._replace(gcas_active=np.zeros_like(log.gcas_active))
    assert _legend_labels(plots.plot_gcas(calm).axes[0]) == ["terrain profile", "trajectory"]
    with pytest.raises(ValueError, match="x must be one of"):
        plots.plot_gcas(log, x="s")


# --- Monte Carlo, RMS vs σ, sigma plot ------------------------------------------------------------------


def _study_from_logs(logs, percentiles=(5.0, 50.0, 95.0)):
    variables = ("ins_pos_err_ned_m", "ins_psi_rad")
    x = {v: np.stack([getattr(lg, v) for lg in logs]) for v in variables}
    n = len(logs)
    return montecarlo.StudyResult(
        time_s=logs[0].time_s,
        variables=variables,
        rms={v: np.sqrt(np.mean(x[v] ** 2, axis=0)) for v in variables},
        mean={v: x[v].mean(axis=0) for v in variables},
        std={v: x[v].std(axis=0, ddof=1) for v in variables},
        max_abs={v: np.abs(x[v]).max(axis=0) for v in variables},
        percentiles=percentiles,
        pct={v: np.percentile(x[v], percentiles, axis=0) for v in variables},
        final={v: x[v][:, -1] for v in variables},
        used=np.ones(n, bool),
        flags={f: np.zeros(n, bool) for f in montecarlo.FAILURE_FLAGS + montecarlo.NOTED_FLAGS},
        failed=[],
        n_draws=n,
        n_used=n,
        seed=7,
        scenario="gcas_ridge_ins",
    )


def test_plot_mc_rms_lines_band_and_fans(flight):
    res = _study_from_logs(flight["logs"])
    fig = plots.plot_mc_rms(res, "ins_psi_rad")
    _render(fig)
    assert len(fig.axes) == 3
    t = res.time_s
    assert [ax.get_ylabel() for ax in fig.axes] == [f"{c} attitude error [mrad]" for c in ("north", "east", "down")]
    assert "attitude error ψ" in fig._suptitle.get_text()
    for j, ax in enumerate(fig.axes):
        assert ax.get_xlim() == (t[0], t[-1])
        np.testing.assert_allclose(ax.lines[0].get_ydata(), 1e3 * res.rms["ins_psi_rad"][:, j], rtol=1e-15)
        np.testing.assert_allclose(ax.lines[1].get_ydata(), 1e3 * res.mean["ins_psi_rad"][:, j], rtol=1e-15)
        labels = _legend_labels(ax)
        assert labels == ["RMS", "mean", "mean ± σ", "5–95 %", "median"]
        # band polygon: at each logged time its vertices span mean − σ … mean + σ (rounding only)
        band = ax.collections[0].get_paths()[0].vertices
        m, s = 1e3 * res.mean["ins_psi_rad"][:, j], 1e3 * res.std["ins_psi_rad"][:, j]
        for k in (0, len(t) // 2, len(t) - 1):
            ys = band[band[:, 0] == t[k], 1]
            np.testing.assert_allclose([ys.min(), ys.max()], [m[k] - s[k], m[k] + s[k]], rtol=1e-12, atol=1e-12)
        fan = ax.collections[1].get_paths()[0].vertices
        lo, hi = 1e3 * res.pct["ins_psi_rad"][0, :, j], 1e3 * res.pct["ins_psi_rad"][2, :, j]
        ys = fan[fan[:, 0] == t[-1], 1]
        np.testing.assert_allclose([ys.min(), ys.max()], [lo[-1], hi[-1]], rtol=1e-12, atol=1e-12)
    assert fig.axes[-1].get_xlabel() == "time [s]"
    one = plots.plot_mc_rms(res, "ins_pos_err_ned_m", components=[1], band=False, fans=False)
    assert len(one.axes) == 1 and one.axes[0].get_ylabel() == "east position error [m]"
    np.testing.assert_array_equal(one.axes[0].lines[0].get_ydata(), res.rms["ins_pos_err_ned_m"][:, 1])
    assert _legend_labels(one.axes[0]) == ["RMS", "mean"]
    with pytest.raises(ValueError, match="variable must be one of the study's variables"):
        plots.plot_mc_rms(res, "ins_vel_err_ned_mps")
    with pytest.raises(ValueError, match="components must be indices in 0…2"):
        plots.plot_mc_rms(res, "ins_psi_rad", components=[3])
    with pytest.raises(ValueError, match="result must be a jaxnav.studies.montecarlo.StudyResult"):
        plots.plot_mc_rms({"rms": {}}, "ins_psi_rad")


def test_plot_rms_vs_sigma_curves_and_axes():
    # averaging n independent samples of noise σ: RMS = σ / √n (analytic)
    sig = np.array([0.1, 0.3, 1.0, 3.0, 10.0])
    rms = np.stack([sig / math.sqrt(n) for n in (1, 4, 16)], axis=1)
    fig = plots.plot_rms_vs_sigma(sig, rms, labels=["n=1", "n=4", "n=16"], xlabel="σ [m]", ylabel="RMS [m]")
    _render(fig)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert ax.get_xlabel() == "σ [m]" and _legend_labels(ax) == ["n=1", "n=4", "n=16"]
    for c in range(3):
        np.testing.assert_array_equal(ax.lines[c].get_xdata(), sig)
        np.testing.assert_array_equal(ax.lines[c].get_ydata(), rms[:, c])
    lin = plots.plot_rms_vs_sigma(sig, rms[:, 0], logx=False, logy=False)
    assert lin.axes[0].get_xscale() == "linear"
    assert lin.axes[0].get_legend() is None  # no labels: no legend
    # empty and "_nolegend_" labels are left out of the legend
    some = plots.plot_rms_vs_sigma(sig, rms, labels=["n=1", "", "_nolegend_"])
    assert _legend_labels(some.axes[0]) == ["n=1"]
    with pytest.raises(ValueError, match="rms has 4 rows but sigmas has 5"):
        plots.plot_rms_vs_sigma(sig, rms[:4])
    with pytest.raises(ValueError, match="sigmas must be > 0 for a log x axis"):
        plots.plot_rms_vs_sigma(np.array([0.0, 1.0]), np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match="labels must give 3 names"):
        plots.plot_rms_vs_sigma(sig, rms, labels=["a"])


def test_plot_sigma_matches_the_analytic_first_order_gain():
    # G(s) = diag(1/(s + a), 10/(s + b)): σ = {|1/(jω + a)|, |10/(jω + b)|}, largest first
    a, b = 2.0, 50.0
    A = np.diag([-a, -b])
    B = np.eye(2)
    C = np.diag([1.0, 10.0])
    D = np.zeros((2, 2))
    w = np.logspace(-2, 3, 60)
    sv = np.asarray(linearize.sigma(A, B, C, D, w))
    g1, g2 = 1.0 / np.hypot(w, a), 10.0 / np.hypot(w, b)
    ref = 20.0 * np.log10(np.stack([np.maximum(g1, g2), np.minimum(g1, g2)], axis=1))
    fig = plots.plot_sigma(w, sv)
    _render(fig)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log"
    assert ax.get_xlabel() == "frequency [rad/s]" and ax.get_ylabel() == "singular values [dB]"
    for i in range(2):
        np.testing.assert_array_equal(ax.lines[i].get_xdata(), w)
        # SVD of a diagonal complex matrix: 1e-12 dB covers its rounding (~1e-15 relative)
        np.testing.assert_allclose(ax.lines[i].get_ydata(), ref[:, i], rtol=0, atol=1e-12)
    assert _legend_labels(ax) == ["σ1", "σ2"]
    assert ax.get_xlim() == (w[0], w[-1])
    with pytest.raises(ValueError, match="singular_values has 59 rows but freq_radps has 60"):
        plots.plot_sigma(w, sv[:-1])
    with pytest.raises(ValueError, match="freq_radps must be non-empty, finite and > 0"):
        plots.plot_sigma(np.concatenate([[0.0], w[1:]]), sv)
    with pytest.raises(ValueError, match="singular_values must be finite and >= 0"):
        plots.plot_sigma(w, -sv)


def test_functions_draw_into_given_axes(flight):
    log = flight["log"]
    fig = Figure()
    ax1, ax2 = fig.subplots(1, 2)
    assert plots.plot_gcas(log, ax=ax1) is fig
    assert plots.plot_altitude(log, ax=ax2) is fig
    assert len(fig.axes) == 2 and len(ax1.lines) == 3 and len(ax2.lines) == 2
    with pytest.raises(ValueError, match="ax must be a matplotlib Axes"):
        plots.plot_gcas(log, ax="left")


# --- labels: every logged quantity in words, with the unit its numbers are drawn in ----------------------


def test_every_logged_variable_has_a_label_and_a_display_unit(flight):
    log = flight["log"]
    for name in sim.SimLog._fields:
        q = labels.quantity(name)
        # words, not the variable name; the SI unit is the one sim.LOG_UNITS gives
        assert q.label.strip() and "_" not in q.label and q.label != name
        assert q.si_unit == sim.LOG_UNITS[name].split(",")[0].strip()
        # the factor to the display unit, against conversions written out here
        si_to_unit = {("rad", "deg"): 180.0 / math.pi, ("rad", "mrad"): 1e3, ("rad/s", "deg/s"): 180.0 / math.pi,
                      ("-", "%"): 100.0, ("g0", "g"): 1.0, ("bool", "0/1"): 1.0}  # fmt: skip
        expected = 1.0 if q.unit == q.si_unit else si_to_unit[(q.si_unit, q.unit)]
        assert q.scale == pytest.approx(expected, rel=1e-15), name
        # one component name per column of the logged array
        a = np.asarray(getattr(log, name))
        n_comp = a.shape[1] if a.ndim == 2 else 0
        assert len(q.components) == len(q.component_labels) == n_comp, name
        texts = [labels.axis_label(name, j) for j in range(n_comp)]
        assert len(set(texts)) == n_comp
        assert all(c in t and t.endswith(f"[{q.unit}]") for c, t in zip(q.components, texts))
        shown = labels.axis_label(name)
        assert shown == q.label if q.unit == "-" else shown == f"{q.label} [{q.unit}]"
    # angles are never shown in radians
    assert all(q.unit not in ("rad", "rad/s") for q in labels.QUANTITIES.values())
    assert labels.axis_label("ins_pos_err_ned_m", 0) == "north position error [m]"
    with pytest.raises(ValueError, match="quantity must be one of"):
        labels.quantity("ins_pos_err_m")
    with pytest.raises(ValueError, match="must be an index in 0…2"):
        labels.axis_label("vel_ned_mps", 3)
    with pytest.raises(ValueError, match="is a scalar"):
        labels.axis_label("alt_m", 0)


def _constant_study(time_s, variable, value):
    """A StudyResult whose every draw holds ``value`` at all times (RMS = mean = percentiles = value, σ = 0)."""
    x = np.broadcast_to(np.asarray(value, float), (len(time_s),) + np.shape(value)).copy()
    n = 4
    return montecarlo.StudyResult(
        time_s=time_s, variables=(variable,), rms={variable: x}, mean={variable: x}, std={variable: 0 * x},
        max_abs={variable: np.abs(x)}, percentiles=(50.0,), pct={variable: x[None]}, final={variable: x[-1]},
        used=np.ones(n, bool), flags={f: np.zeros(n, bool) for f in montecarlo.FAILURE_FLAGS + montecarlo.NOTED_FLAGS},
        failed=[], n_draws=n, n_used=n, seed=0, scenario="constant",
    )  # fmt: skip


@pytest.mark.parametrize(
    "variable, value_si, shown",
    [
        ("ins_psi_rad", [1e-3, -2e-3, 5e-4], [1.0, -2.0, 0.5]),  # mrad
        ("sup_angle_rad", 1e-3, 1.0),  # mrad
        ("alpha_rad", math.pi / 18.0, 10.0),  # deg
        ("omega_b_radps", [math.pi, 0.0, -math.pi / 2], [180.0, 0.0, -90.0]),  # deg/s
        ("ins_pos_err_ned_m", [3.0, -4.0, 0.5], [3.0, -4.0, 0.5]),  # m
        ("throttle", 0.25, 25.0),  # %
    ],
)
def test_the_unit_shown_is_the_unit_of_the_numbers_plotted(variable, value_si, shown):
    t = np.linspace(0.0, 10.0, 11)
    fig = plots.plot_mc_rms(_constant_study(t, variable, value_si), variable)
    _render(fig)
    shown, value_si = np.atleast_1d(shown), np.atleast_1d(value_si)
    assert len(fig.axes) == shown.size
    for ax, si, v in zip(fig.axes, value_si, shown):
        # the known value read back from the line, and the label's unit converts the SI value to it
        np.testing.assert_allclose(ax.lines[0].get_ydata(), v, rtol=1e-14)
        np.testing.assert_allclose(si * UNIT_FACTOR[_unit_of(ax.get_ylabel())], v, rtol=1e-14)
        assert ax.get_xlim() == (0.0, 10.0)


def test_nav_errors_show_a_known_attitude_error_in_mrad(flight):
    log = flight["log"]
    n = len(log.time_s)
    known = log._replace(ins_psi_rad=np.tile([1e-3, 0.0, -5e-4], (n, 1)),
                         ins_pos_err_ned_m=np.tile([2.0, -1.0, 0.25], (n, 1)))  # fmt: skip
    fig = plots.plot_nav_errors(known)
    ax_p, _, ax_a = fig.axes
    assert ax_a.get_ylabel() == "attitude error ψ [mrad]" and ax_p.get_ylabel() == "position error [m]"
    for j, v in enumerate([1.0, 0.0, -0.5]):
        np.testing.assert_allclose(ax_a.lines[j].get_ydata(), v, rtol=1e-14)
    for j, v in enumerate([2.0, -1.0, 0.25]):
        np.testing.assert_array_equal(ax_p.lines[j].get_ydata(), v)
