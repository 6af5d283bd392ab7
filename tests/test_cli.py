"""The command line: ``python -m jaxnav demo`` runs end to end and writes its plots."""

import pytest

from jaxnav.cli import main


def test_demo_runs_and_writes_both_figures(tmp_path, capsys):
    rc = main(["demo", "--batch", "4", "--seconds", "2", "--ins-draws", "8", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0
    assert (tmp_path / "demo.png").stat().st_size > 10_000
    assert (tmp_path / "demo_ins.png").stat().st_size > 10_000
    # The trim converged and the open-loop flights stayed near the trim speed.
    assert "residual" in out and "after 2 s: airspeed" in out
    assert "max over t > 10 s of |RMS/sigma - 1|" in out


@pytest.mark.parametrize("flag,value", [("--batch", "0"), ("--seconds", "-1"), ("--ins-draws", "0")])
def test_demo_rejects_bad_sizes_with_a_message(flag, value, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["demo", flag, value])
    assert exc.value.code == 2
    assert flag in capsys.readouterr().err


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
