"""File export (jaxnav.export): npz, CSV, KML, netCDF of a real short run and of a study.

The run is the shipped scenario "simple_ins" flown for 1 s (10 logged rows);
everything written is read back with NumPy, the csv module or
xml.etree and compared with the in-memory log exactly (the formats are
lossless for float64: npz stores the bytes, CSV uses repr, the shortest
round-tripping decimal string).
"""

import csv
import json
import sys

import jax
import numpy as np
import pytest
import xml.etree.ElementTree as ET

from jaxnav import export, planning, scenario, sim
from jaxnav.studies import montecarlo
from jaxnav.studies.setup import run_scenario

KML = "{http://www.opengis.net/kml/2.2}"


@pytest.fixture(scope="module")
def run():
    sc = scenario.load_example("simple_ins")
    return sc, run_scenario(sc, max_time_s=1.0, decimate=10)


def _study():
    """A small hand-built StudyResult (the exporter only reads its arrays)."""
    rng = np.random.default_rng(5)
    n_log, n_draws = 4, 3
    names = ("ins_pos_err_ned_m", "ins_psi_rad", montecarlo.HORIZONTAL)
    shape = {"ins_pos_err_ned_m": (3,), "ins_psi_rad": (3,), montecarlo.HORIZONTAL: ()}
    stat = lambda lead: {k: rng.normal(size=lead + shape[k]) for k in names}  # noqa: E731
    flags = {k: np.zeros(n_draws, bool) for k in montecarlo.FAILURE_FLAGS + montecarlo.NOTED_FLAGS}
    flags["crashed"][1] = True
    return montecarlo.StudyResult(
        time_s=np.arange(1, n_log + 1) * 0.1, variables=names, rms=stat((n_log,)), mean=stat((n_log,)),
        std=stat((n_log,)), max_abs=stat((n_log,)), percentiles=(5.0, 95.0), pct=stat((2, n_log)),
        final=stat((n_draws,)), used=np.array([True, False, True]), flags=flags,
        failed=[{"draw": 1, "seed": [0, 1], "reasons": ["crashed"]}], n_draws=n_draws, n_used=2, seed=0,
        scenario="hand_built",
    )  # fmt: skip


def test_npz_round_trip_is_exact(run, tmp_path):
    _, res = run
    p = tmp_path / "run.npz"
    export.to_npz(res, p)
    with np.load(p) as z:
        for k, v in res.log._asdict().items():
            np.testing.assert_array_equal(z[k], np.asarray(v), err_msg=k)
            assert z[k].dtype == np.asarray(v).dtype, k
        units = json.loads(str(z["units_json"]))
        assert units == {k: sim.LOG_UNITS[k] for k in sim.SimLog._fields}
        assert bool(z["health__crashed"]) == bool(res.health.crashed)
        assert bool(z["health__supervisor__warning"]) == bool(res.health.supervisor.warning)
    back = export.from_npz(p)
    for k in sim.SimLog._fields:
        np.testing.assert_array_equal(getattr(back, k), np.asarray(getattr(res.log, k)), err_msg=k)


def test_csv_columns_units_and_values_exact(run, tmp_path):
    _, res = run
    p = tmp_path / "run.csv"
    export.to_csv(res.log, p)
    with open(p, newline="") as f:
        header = next(csv.reader(f))
    expected = []
    for k, v in res.log._asdict().items():
        unit = sim.LOG_UNITS[k].split(",")[0].strip()
        v = np.asarray(v)
        expected += [f"{k} [{unit}]"] if v.ndim == 1 else [f"{k}[{j}] [{unit}]" for j in range(v.shape[1])]
    assert header == expected
    assert "ins_pos_err_ned_m[0] [m]" in header and "time_s [s]" in header
    data = np.genfromtxt(p, delimiter=",", skip_header=1)
    assert data.shape == (res.log.time_s.shape[0], len(header))
    col = 0
    for k, v in res.log._asdict().items():
        v = np.asarray(v).astype(np.float64).reshape(v.shape[0], -1)
        np.testing.assert_array_equal(data[:, col : col + v.shape[1]], v, err_msg=k)  # exact: repr round-trips
        col += v.shape[1]


def test_kml_paths_and_waypoints(run, tmp_path):
    sc, res = run
    wps = [dict(lat_deg=w.lat_deg, lon_deg=w.lon_deg, alt_m=w.alt_m, airspeed_mps=w.airspeed_mps) for w in sc.route[:2]]
    start = dict(lat_deg=sc.initial.lat_deg, lon_deg=sc.initial.lon_deg, alt_m=sc.initial.alt_m, heading_deg=0.0,
                 airspeed_mps=200.0)  # fmt: skip
    planned, _ = planning.plan_route(wps, start)
    p = tmp_path / "route.kml"
    export.to_kml(p, flown=res.log, planned=planned, waypoints=sc)
    root = ET.parse(p).getroot()
    assert root.tag == f"{KML}kml"

    def line(pid):
        pm = [e for e in root.iter(f"{KML}Placemark") if e.get("id") == pid]
        assert len(pm) == 1
        ls = pm[0].find(f"{KML}LineString")
        assert ls.find(f"{KML}altitudeMode").text == "absolute"
        return np.array([[float(x) for x in t.split(",")] for t in ls.find(f"{KML}coordinates").text.split()])

    flown = line("flown")
    ref = np.column_stack([np.degrees(np.asarray(res.log.lon_rad)), np.degrees(np.asarray(res.log.lat_rad)),
                           np.asarray(res.log.alt_m)])  # fmt: skip
    np.testing.assert_array_equal(flown, ref)  # lon, lat, alt order; repr text is exact
    pl = line("planned")
    valid = np.asarray(planned.valid)
    assert pl.shape[0] == int(valid.sum())
    np.testing.assert_array_equal(pl[:, 1], np.degrees(np.asarray(planned.lat_rad)[valid]))
    pts = [e for e in root.iter(f"{KML}Placemark") if e.find(f"{KML}Point") is not None]
    assert [e.find(f"{KML}name").text for e in pts] == [w.name for w in sc.route]
    for e, w in zip(pts, sc.route):
        lon, lat, alt = (float(x) for x in e.find(f"{KML}Point/{KML}coordinates").text.split(","))
        assert (lon, lat, alt) == (w.lon_deg, w.lat_deg, w.alt_m)
    # a guidance.Route gives the same waypoint coordinates to round-off of deg→rad→deg (1e-12 deg)
    p2 = tmp_path / "route2.kml"
    export.to_kml(p2, waypoints=sc.route_pytree())
    pts2 = list(ET.parse(p2).getroot().iter(f"{KML}Point"))
    got = np.array([[float(x) for x in e.find(f"{KML}coordinates").text.split(",")] for e in pts2])
    np.testing.assert_allclose(got, [[w.lon_deg, w.lat_deg, w.alt_m] for w in sc.route], rtol=0, atol=1e-12)


def test_study_npz_and_csv(tmp_path):
    s = _study()
    p = tmp_path / "result.npz"
    export.study_to_npz(s, p)
    back = montecarlo.load_result(str(tmp_path))  # the study folder's own reader
    for stat in ("rms", "mean", "std", "max_abs", "pct", "final"):
        for k in s.variables:
            np.testing.assert_array_equal(getattr(back, stat)[k], getattr(s, stat)[k])
    assert back.failed == s.failed and back.n_used == 2
    c = tmp_path / "study.csv"
    export.study_to_csv(s, c)
    with open(c, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], np.array(rows[1:], dtype=np.float64)
    np.testing.assert_array_equal(body[:, header.index("time_s [s]")], s.time_s)
    np.testing.assert_array_equal(body[:, header.index("rms__ins_pos_err_ned_m[2] [m]")], s.rms["ins_pos_err_ned_m"][:, 2])
    np.testing.assert_array_equal(body[:, header.index("p95__ins_psi_rad[0] [rad]")], s.pct["ins_psi_rad"][1, :, 0])
    np.testing.assert_array_equal(body[:, header.index(f"std__{montecarlo.HORIZONTAL} [m]")], s.std[montecarlo.HORIZONTAL])
    assert len(header) == 1 + 6 * (3 + 3 + 1)


def test_netcdf_without_xarray_names_the_extra(run, tmp_path, monkeypatch):
    _, res = run
    monkeypatch.setitem(sys.modules, "xarray", None)  # makes `import xarray` raise ImportError
    with pytest.raises(ImportError, match=r"pip install 'jaxnav\[netcdf\]'"):
        export.to_netcdf(res.log, tmp_path / "x.nc")
    with pytest.raises(ImportError, match="jaxnav"):
        export.to_netcdf(_study(), tmp_path / "s.nc")


def test_netcdf_round_trip(run, tmp_path):
    xr = pytest.importorskip("xarray")
    _, res = run
    p = tmp_path / "run.nc"
    export.to_netcdf(res, p)
    ds = xr.open_dataset(p)
    np.testing.assert_array_equal(ds["time_s"].values, np.asarray(res.log.time_s))
    np.testing.assert_array_equal(ds["ins_pos_err_ned_m"].values, np.asarray(res.log.ins_pos_err_ned_m))
    assert ds["alt_m"].attrs["units"] == "m"
    ds.close()


def test_netcdf_study_round_trip(tmp_path):
    xr = pytest.importorskip("xarray")
    s = _study()
    p = tmp_path / "study.nc"
    export.to_netcdf(s, p)
    with xr.open_dataset(p) as ds:
        np.testing.assert_array_equal(ds["time_s"].values, s.time_s)
        np.testing.assert_array_equal(ds["percentile"].values, [5.0, 95.0])
        np.testing.assert_array_equal(ds["rms__ins_pos_err_ned_m"].values, s.rms["ins_pos_err_ned_m"])
        np.testing.assert_array_equal(ds["pct__ins_psi_rad"].values, s.pct["ins_psi_rad"])
        np.testing.assert_array_equal(ds[f"final__{montecarlo.HORIZONTAL}"].values, s.final[montecarlo.HORIZONTAL])
        np.testing.assert_array_equal(ds["used"].values, [1, 0, 1])
        np.testing.assert_array_equal(ds["flag__crashed"].values, [0, 1, 0])
        assert ds["rms__ins_pos_err_ned_m"].attrs["units"] == "m"
        assert ds.attrs["scenario"] == "hand_built" and ds.attrs["n_used"] == 2
        assert json.loads(ds.attrs["failed"]) == s.failed


def test_bad_inputs_raise_value_error(run, tmp_path):
    _, res = run
    with pytest.raises(ValueError, match="SimLog"):
        export.to_npz({"a": 1}, tmp_path / "x.npz")
    with pytest.raises(ValueError, match="SimLog"):
        export.to_csv(np.zeros(3), tmp_path / "x.csv")
    with pytest.raises(ValueError, match="path"):
        export.to_csv(res.log, 3)
    batched = jax.tree_util.tree_map(lambda x: np.stack([np.asarray(x)] * 2), res.log)
    with pytest.raises(ValueError, match="time_s must be 1-D"):
        export.to_csv(batched, tmp_path / "b.csv")
    with pytest.raises(ValueError, match="does not exist"):
        export.from_npz(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(2))
    with pytest.raises(ValueError, match="lacks SimLog field"):
        export.from_npz(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="at least one"):
        export.to_kml(tmp_path / "e.kml")
    with pytest.raises(ValueError, match="lat_rad"):
        export.to_kml(tmp_path / "e.kml", flown=np.zeros(3))
    with pytest.raises(ValueError, match=r"waypoints\[0\]"):
        export.to_kml(tmp_path / "e.kml", waypoints=[{"lat_deg": 95.0, "lon_deg": 0.0, "alt_m": 0.0}])
    with pytest.raises(ValueError, match="StudyResult"):
        export.study_to_csv(res.log, tmp_path / "s.csv")


def test_every_writer_is_atomic_and_keeps_an_earlier_result_when_interrupted(run, tmp_path, monkeypatch):
    """A writer killed mid-file leaves the earlier file as it was and no temporary file behind."""
    import os

    from jaxnav import export as E

    _, run = run
    writers = {
        "log.npz": lambda p: E.to_npz(run, p),
        "log.csv": lambda p: E.to_csv(run, p),
        "path.kml": lambda p: E.to_kml(p, flown=run),
    }
    for name, write in writers.items():
        path = tmp_path / name
        write(str(path))
        before = path.read_bytes()
        mask = os.umask(0o022)
        os.umask(mask)
        assert os.stat(path).st_mode & 0o777 == 0o666 & ~mask, name  # the usual permissions, not mkstemp's 0600

        real_replace = os.replace

        def killed(src, dst):  # the process dies after writing the temporary file, before the rename
            raise KeyboardInterrupt

        monkeypatch.setattr(os, "replace", killed)
        with pytest.raises(KeyboardInterrupt):
            write(str(path))
        monkeypatch.setattr(os, "replace", real_replace)
        assert path.read_bytes() == before, name
    assert sorted(os.listdir(tmp_path)) == sorted(writers)
    # to_npz adds the suffix as NumPy does, and says where it wrote
    E.to_npz(run, str(tmp_path / "plain"))
    assert (tmp_path / "plain.npz").exists()
