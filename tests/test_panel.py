"""Instrument panel (jaxnav.panel) drawn from a real closed-loop run of the shipped "gcas_ridge" scenario.

The run: 15 s simulated, a logged row every 0.1 s (decimate 10 × T = 0.01 s);
GCAS takes control shortly before the ridge (about t = 13.9 s), so the log
holds rows with the lamp both dark and lit. Expected instrument geometry is
recomputed here from the published convention of the module (horizon line
through R(φ)(0, −θ/θ_fs) with direction (cos φ, sin φ)), not read back from
the code's internals.
"""

import math

import matplotlib

matplotlib.use("Agg")

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.colors import to_rgba  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from PIL import Image  # noqa: E402

from jaxnav import panel, scenario  # noqa: E402
from jaxnav.studies.setup import run_scenario

# Trigonometry on float64 of O(1) values: a few ulps. 1e-9 leaves a wide
# margin and still fails for any wrong sign, offset or unit (degrees vs rad).
ANGLE_TOL_RAD = 1e-9
GEOM_TOL = 1e-9


@pytest.fixture(scope="module")
def run():
    sc = scenario.load_example("gcas_ridge")
    res = run_scenario(sc, max_time_s=15.0, decimate=10)
    return sc, res.log, sc.terrain_grid()


def _np(log, name):
    return np.asarray(getattr(log, name))


def _line_angle(line):
    x, y = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
    return math.atan2(y[1] - y[0], x[1] - x[0])


def _wrap_pi(a):
    """Angle difference modulo π (a line has no direction), in (−π/2, π/2]."""
    return (a + math.pi / 2) % math.pi - math.pi / 2


def _edited(log, i, *, pitch=None, roll=None, gcas=None):
    e = log.euler_rad
    if pitch is not None:
        e = e.at[i, 1].set(pitch)
    if roll is not None:
        e = e.at[i, 2].set(roll)
    g = log.gcas_active if gcas is None else log.gcas_active.at[i].set(gcas)
    return log._replace(euler_rad=e, gcas_active=g)


def test_run_has_gcas_on_and_off(run):
    _, log, _ = run
    g = _np(log, "gcas_active")
    assert g.shape == (151,)  # rows at t = 0, 0.1, ..., 15 s
    assert not g[0] and g.any(), "the ridge scenario must give rows with GCAS off and on"


def test_horizon_follows_roll_and_pitch(run):
    _, log, grid = run
    gcas_row = int(np.flatnonzero(_np(log, "gcas_active"))[0])
    cases = [(log, 0), (log, gcas_row + 5),
             (_edited(log, 20, pitch=math.radians(8.0), roll=math.radians(35.0)), 20),
             (_edited(log, 30, pitch=math.radians(-12.0), roll=math.radians(-120.0)), 30)]
    for lg, i in cases:
        p = panel.draw_panel(Figure(figsize=(8, 4)), lg, i, grid)
        _, pitch, roll = (float(v) for v in np.asarray(lg.euler_rad)[i])
        assert abs(_wrap_pi(_line_angle(p.horizon_line) - roll)) < ANGLE_TOL_RAD
        # signed distance of the horizon from the instrument centre along the
        # rotated "up" direction n = (−sin φ, cos φ): −θ / θ_fs
        x, y = np.asarray(p.horizon_line.get_xdata(), float), np.asarray(p.horizon_line.get_ydata(), float)
        n = np.array([-math.sin(roll), math.cos(roll)])
        for px, py in zip(x, y):
            assert abs(n @ np.array([px, py]) + pitch / panel.PITCH_FULL_SCALE_RAD) < GEOM_TOL
        # the ground polygon lies on the "down" side of the line
        xy = p.ground_patch.get_xy()
        centre = np.array([x.mean(), y.mean()])
        assert np.all((xy - centre) @ n <= GEOM_TOL)
        assert np.any((xy - centre) @ n < -1.0)


def test_tapes_and_heading_show_logged_values(run):
    _, log, grid = run
    p = panel.InstrumentPanel(Figure(figsize=(8, 4)), log, grid)
    alt, vt, e = _np(log, "alt_m"), _np(log, "airspeed_mps"), _np(log, "euler_rad")
    for i in (0, 75, 149, -1):
        p.draw(i)
        # read-outs are rounded for display: altitude to 1 m (±0.5), airspeed
        # to 0.1 m/s (±0.05), heading to 0.1° (±0.05)
        assert abs(float(p.altitude_text.get_text().split()[0]) - alt[i]) <= 0.5 + 1e-9
        assert abs(float(p.airspeed_text.get_text().split()[0]) - vt[i]) <= 0.05 + 1e-9
        hdg = float(p.heading_text.get_text().split()[1].rstrip("°"))
        d = (hdg - math.degrees(e[i, 0]) % 360.0 + 180.0) % 360.0 - 180.0
        assert abs(d) <= 0.05 + 1e-9
        # each tape is centred on the logged value (exact arithmetic mean of the limits)
        lo, hi = p.ax_altitude.get_ylim()
        assert abs(0.5 * (lo + hi) - alt[i]) < 1e-6
        lo, hi = p.ax_airspeed.get_ylim()
        assert abs(0.5 * (lo + hi) - vt[i]) < 1e-9
    assert abs(float(p.time_text.get_text().split()[2]) - float(_np(log, "time_s")[-1])) < 0.005 + 1e-9


def test_gcas_lamp_follows_log(run):
    _, log, grid = run
    g = _np(log, "gcas_active")
    on_row = int(np.flatnonzero(g)[0])
    p = panel.InstrumentPanel(Figure(figsize=(8, 4)), log, grid)
    p.draw(0)
    assert p.lamp.get_facecolor() == to_rgba(panel.LAMP_OFF_COLOR)
    p.draw(on_row)  # a real row where GCAS has control
    assert p.lamp.get_facecolor() == to_rgba(panel.LAMP_ON_COLOR)
    # an edited copy: row 0 forced on, the lit row forced off
    lg = _edited(_edited(log, 0, gcas=True), on_row, gcas=False)
    q = panel.InstrumentPanel(Figure(figsize=(8, 4)), lg, grid)
    q.draw(0)
    assert q.lamp.get_facecolor() == to_rgba(panel.LAMP_ON_COLOR)
    q.draw(on_row)
    assert q.lamp.get_facecolor() == to_rgba(panel.LAMP_OFF_COLOR)


def test_moving_map_track_and_aircraft(run):
    _, log, grid = run
    i = 100
    fig = Figure(figsize=(8, 4))
    p = panel.draw_panel(fig, log, i, grid)
    lat, lon = np.degrees(_np(log, "lat_rad")), np.degrees(_np(log, "lon_rad"))
    np.testing.assert_array_equal(p.track_line.get_xdata(), lon[: i + 1])
    np.testing.assert_array_equal(p.track_line.get_ydata(), lat[: i + 1])
    assert p.aircraft_marker.get_xdata()[0] == lon[i] and p.aircraft_marker.get_ydata()[0] == lat[i]
    # the window is centred on the aircraft and spans 2 × 8 km north-south
    # (spherical earth 6371 km: 8 km ↔ 0.07195°)
    lo, hi = p.ax_map.get_ylim()
    assert abs(0.5 * (lo + hi) - lat[i]) < 1e-9
    assert abs((hi - lo) - 2.0 * math.degrees(8000.0 / 6_371_000.0)) < 1e-12
    lo, hi = p.ax_map.get_xlim()
    assert abs(0.5 * (lo + hi) - lon[i]) < 1e-9
    assert len(p.ax_map.images) == 1  # the terrain
    fig.savefig(__import__("io").BytesIO(), format="png", dpi=40)  # renders without error


def test_gif_has_expected_frames(run, tmp_path):
    _, log, grid = run
    out = tmp_path / "panel.gif"
    stride = 40
    anim = panel.animate(log, grid, out, fps=5, stride=stride, dpi=40)
    assert isinstance(anim, animation.FuncAnimation)
    assert out.exists() and out.stat().st_size > 0
    with Image.open(out) as im:
        assert im.n_frames == len(range(0, 151, stride))  # rows 0, 40, 80, 120 of 151
    assert anim.panel.index == 120


def test_to_jshtml_for_notebooks(run):
    _, log, grid = run
    anim = panel.animate(log, grid, fps=2, stride=75, dpi=30)
    html = anim.to_jshtml()
    assert html.count("data:image/png;base64") == 3  # rows 0, 75 and 150


def test_mp4_needs_ffmpeg(run, tmp_path, monkeypatch):
    _, log, grid = run
    monkeypatch.setattr(animation.FFMpegWriter, "isAvailable", classmethod(lambda cls: False))
    with pytest.raises(RuntimeError, match="ffmpeg"):
        panel.animate(log, grid, tmp_path / "panel.mp4")
    assert not (tmp_path / "panel.mp4").exists()


def test_bad_input(run, tmp_path):
    _, log, grid = run
    p = panel.InstrumentPanel(Figure(), log, grid)
    with pytest.raises(ValueError, match="i = 151"):
        p.draw(151)
    with pytest.raises(ValueError, match="integer"):
        p.draw(1.5)
    batched = log._replace(alt_m=jnp.stack([log.alt_m, log.alt_m]))
    with pytest.raises(ValueError, match="alt_m"):
        panel.InstrumentPanel(Figure(), batched)
    with pytest.raises(ValueError, match="fig"):
        panel.InstrumentPanel("not a figure", log)
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        panel.animate(log, grid, tmp_path / "panel.avi")
    with pytest.raises(ValueError, match="stride"):
        panel.animate(log, grid, stride=0)
    with pytest.raises(ValueError, match="fps"):
        panel.animate(log, grid, fps=-1.0)
    with pytest.raises(ValueError, match="map_half_width_m"):
        panel.InstrumentPanel(Figure(), log, grid, map_half_width_m=0.0)
