"""The command line: ``python -m jaxnav demo`` runs end to end and writes its plots."""

import pytest

from jaxnav.cli import main


MC_DRAWS = 2
MC_TIME_S = 20.0  # with the flight's 0.5 s logging: the run test's (n_log 40, decimate 50) compiled flight
DEMO_PNGS = ("demo.png", "demo_ins.png", "demo_map.png", "demo_errors.png", "demo_mc_rms.png", "demo_altitude.png")


def test_demo_runs_and_writes_all_figures(tmp_path, capsys):
    import numpy as np

    from jaxnav import montecarlo, sim
    from jaxnav.cli import _demo_scenario

    rc = main(["demo", "--batch", "4", "--seconds", "2", "--ins-draws", "8", "--mc-draws", str(MC_DRAWS),
               "--mc-time", f"{MC_TIME_S:g}", "--out", str(tmp_path)])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == 0
    for name in DEMO_PNGS:
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
        assert f"wrote {tmp_path / name}" in out
    # The trim converged and the open-loop flights stayed near the trim speed.
    assert "residual" in out and "after 2 s: airspeed" in out
    assert "max over t > 10 s of |RMS/sigma - 1|" in out
    # Step 5: the study of simple_ins on the Jacksboro terrain, its summary and the preliminary path's report.
    assert "[5] Monte Carlo study of the shipped scenario simple_ins on the Jacksboro terrain" in out
    assert f"Monte Carlo study of 'simple_ins_tactical_imu': {MC_DRAWS} draws (seed 0), {MC_DRAWS} in the statistics" in out
    assert "Preliminary flight path over terrain 'jacksboro'" in out

    # The written study against the draws flown one at a time by sim.run (independent of the study's
    # batching, chunk files and Welford statistics), reduced with NumPy.
    res = montecarlo.load_result(str(tmp_path / "simple_ins_mc"))
    sc = _demo_scenario("tactical")
    runs = [sim.run(sc, max_time_s=MC_TIME_S, decimate=50, draw_index=i).log for i in range(MC_DRAWS)]
    pos = np.stack([np.asarray(r.ins_pos_err_ned_m)[1::2] for r in runs])  # rows at 1, 2, ... s
    np.testing.assert_allclose(res.time_s, np.asarray(runs[0].time_s)[1::2], rtol=0, atol=1e-9)
    horiz = np.hypot(pos[..., 0], pos[..., 1])
    # rtol 1e-6: a vmapped batch of another size may round differently in the last bit (montecarlo docs);
    # over 2000 steps that stays far below 1e-6 of errors of 0.01-1 m. atol 1e-9 m for the first rows.
    tol = dict(rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(res.rms["ins_pos_err_ned_m"], np.sqrt(np.mean(pos**2, axis=0)), **tol)
    np.testing.assert_allclose(res.std["ins_pos_err_ned_m"], np.std(pos, axis=0, ddof=1), **tol)
    np.testing.assert_allclose(res.rms[montecarlo.HORIZONTAL], np.sqrt(np.mean(horiz**2, axis=0)), **tol)
    # The draws fly with different IMU errors, so the study has a spread (the shipped preset has none).
    assert np.all(res.std["ins_pos_err_ned_m"][-1] > 1e-3)


def test_demo_scenario_changes_only_the_imu_errors_of_simple_ins():
    from jaxnav import scenario as S
    from jaxnav.cli import DEMO_MC_IMU, _demo_scenario

    shipped = S.scenario_to_dict(S.load_example("simple_ins"))
    assert S.scenario_to_dict(_demo_scenario("scenario")) == shipped
    for preset in DEMO_MC_IMU[:-1]:
        d = S.scenario_to_dict(_demo_scenario(preset))
        assert d["name"] == f"simple_ins_{preset}_imu"
        assert d["sensors"]["imu"]["preset"] == preset
        rest = {k: v for k, v in d.items() if k not in ("name", "sensors")}
        assert rest == {k: v for k, v in shipped.items() if k not in ("name", "sensors")}
        assert d["sensors"]["baro"] == shipped["sensors"]["baro"]
    with pytest.raises(ValueError, match="mc_imu must be one of"):
        _demo_scenario("perfect")


@pytest.mark.parametrize("flag,value", [("--batch", "0"), ("--seconds", "-1"), ("--ins-draws", "0"),
                                        ("--mc-draws", "0"), ("--mc-time", "0.5"), ("--mc-time", "nan"),
                                        ("--mc-imu", "perfect")])  # fmt: skip
def test_demo_rejects_bad_sizes_with_a_message(flag, value, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["demo", flag, value])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert flag in err and value in err


def test_run_flies_a_shipped_scenario_and_writes_named_results(tmp_path, capsys):
    import numpy as np

    out = tmp_path / "res.npz"
    rc = main(["run", "simple_ins", "--max-time", "20", "--decimate", "50", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "crashed=False" in text and "non-finite=False" in text
    data = np.load(out)
    assert data["time_s"].shape == (40,)
    np.testing.assert_allclose(data["time_s"][-1], 20.0, rtol=1e-12)
    assert str(data["units__alt_m"]).startswith("m")
    assert not bool(data["health__crashed"])


def test_run_rejects_an_unknown_scenario_name():
    with pytest.raises(SystemExit, match="neither a scenario file nor a shipped example"):
        main(["run", "no_such_scenario"])


def test_console_script_is_declared_and_points_at_the_cli_main():
    import importlib
    import pathlib
    import tomllib

    pyproject = tomllib.loads((pathlib.Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    target = pyproject["project"]["scripts"]["jaxnav"]
    module, func = target.split(":")
    assert getattr(importlib.import_module(module), func) is main
