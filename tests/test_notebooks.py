"""The jaxnav notebooks: valid nbformat-4 files with stored outputs, and each runs top to bottom in fast mode.

Each notebook is executed by ``notebooks/run_notebooks.py`` (the runner that stands in for a Jupyter kernel)
with ``JAXNAV_FAST=1`` (small sizes) and without writing; a run passes when no cell raises and at least one
figure is produced. The checks of the stored copies are independent of the runner: the files are read with
:mod:`json` and checked against the nbformat 4 schema's required keys.
"""

import importlib.util
import json
import re
from pathlib import Path

import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NAMES = (
    "01_simple_ins",
    "02_gps_vs_dgps",
    "03_gcas",
    "04_ins_dgps_fusion",
    "05_monte_carlo_10000",
    "06_kalman_tuning",
    "07_trim_linearize",
    "08_allan_and_smoother",
    "09_tight_coupling",
)
CELL_ID = re.compile(r"^[a-zA-Z0-9_-]{1,64}$")  # nbformat 4.5 cell id pattern


def _runner():
    spec = importlib.util.spec_from_file_location("run_notebooks", NOTEBOOK_DIR / "run_notebooks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _load(name):
    return json.loads((NOTEBOOK_DIR / f"{name}.ipynb").read_text(encoding="utf-8"))


def test_every_shipped_notebook_is_listed():
    assert sorted(p.stem for p in NOTEBOOK_DIR.glob("*.ipynb")) == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_notebook_file_is_nbformat4_with_stored_outputs(name):
    nb = _load(name)
    assert nb["nbformat"] == 4 and nb["nbformat_minor"] >= 5
    assert nb["metadata"]["kernelspec"]["language"] == "python"
    cells = nb["cells"]
    assert cells[0]["cell_type"] == "markdown"
    intro = "".join(cells[0]["source"])
    assert "thesis" in intro.lower() and "§" in intro  # cites the thesis section it follows
    ids = [c["id"] for c in cells]
    assert len(set(ids)) == len(ids) and all(CELL_ID.match(i) for i in ids)
    code = [c for c in cells if c["cell_type"] == "code"]
    assert code
    for c in cells:
        assert c["cell_type"] in ("markdown", "code") and isinstance(c["metadata"], dict)
        assert isinstance(c["source"], list) and all(isinstance(s, str) for s in c["source"])
    for k, c in enumerate(code, start=1):
        assert c["execution_count"] == k, (name, k)  # run in order, top to bottom
        assert c["outputs"], (name, k, "code cell without stored output")
        for o in c["outputs"]:
            assert o["output_type"] in ("stream", "display_data", "execute_result")
    assert any("image/png" in o.get("data", {}) for c in code for o in c["outputs"])


def test_runner_reports_the_failing_cell(tmp_path):
    run = _runner()
    nb = {"nbformat": 4, "nbformat_minor": 5, "metadata": {}, "cells": [
        {"id": "a", "cell_type": "code", "metadata": {}, "execution_count": None, "outputs": [],
         "source": ["x = 2\n", "print(x * 3)\n", "x + 1"]},
        {"id": "b", "cell_type": "markdown", "metadata": {}, "source": ["text"]},
        {"id": "c", "cell_type": "code", "metadata": {}, "execution_count": None, "outputs": [],
         "source": ["import matplotlib.pyplot as plt\n", "plt.plot([0, 1])\n", "1 / 0"]},
    ]}
    path = tmp_path / "bad.ipynb"
    path.write_text(json.dumps(nb))
    with pytest.raises(run.NotebookError, match=r"bad\.ipynb: cell 2 raised ZeroDivisionError"):
        run.execute(path, fast=True, write=True)
    assert json.loads(path.read_text()) == nb  # nothing written after a failure
    nb["cells"][2]["source"] = ["import matplotlib.pyplot as plt\n", "plt.plot([0, 1]);"]
    path.write_text(json.dumps(nb))
    res = run.execute(path, fast=True, write=True)
    stored = json.loads(path.read_text())
    out_a = stored["cells"][0]["outputs"]
    assert out_a[0] == {"output_type": "stream", "name": "stdout", "text": ["6\n"]}
    assert out_a[1]["output_type"] == "execute_result" and out_a[1]["data"]["text/plain"] == ["3"]
    out_c = stored["cells"][2]["outputs"]
    assert [o["output_type"] for o in out_c] == ["display_data"] and res.n_figures == 1
    assert [c.get("execution_count") for c in stored["cells"]] == [1, None, 2]


@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs_in_fast_mode(name):
    run = _runner().execute(NOTEBOOK_DIR / f"{name}.ipynb", fast=True, write=False)
    assert run.n_figures >= 1
    assert len(run.outputs) == sum(c["cell_type"] == "code" for c in _load(name)["cells"])
