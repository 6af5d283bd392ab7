"""Execute the jaxnav notebooks without Jupyter and, optionally, store their outputs.

Run:  python notebooks/run_notebooks.py [--fast] [--write] [names...]

Each notebook (nbformat 4 JSON) is executed cell by cell, in order, in one
fresh namespace, with matplotlib's non-interactive Agg backend — the same
semantics as a Jupyter kernel running "Restart & Run All":

* a cell's standard output (and standard error, if any) becomes a ``stream``
  output;
* every matplotlib (pyplot) figure still open at the end of a cell is
  rendered to PNG and stored as a ``display_data`` output (``image/png``,
  base64), then closed;
* the value of a cell's last line, when that line is an expression whose value
  is not ``None``: a matplotlib Figure (such as those the functions of
  :mod:`jaxnav.plots` return), an Axes, or a list of them is shown as its
  figure(s) like the open figures above; any other value becomes an
  ``execute_result`` with its ``repr`` as ``text/plain``. As in IPython, a
  trailing ``;`` on that line suppresses the value.

``--fast`` sets the environment variable ``JAXNAV_FAST=1`` before running;
the notebooks read it as their size switch
(``FAST = os.environ.get("JAXNAV_FAST") == "1"``) and shrink draws and flight
times. Without ``--fast`` the variable is removed for the run (full size).
``--write`` stores the outputs and execution counts back into the ``.ipynb``
files (only after every cell of that notebook succeeded). ``names`` select
notebooks by file name, stem or number prefix (``01``, ``01_simple_ins``,
``01_simple_ins.ipynb``) or by path; default all ``*.ipynb`` next to this
script, in name order.
"""

from __future__ import annotations

import argparse
import ast
import base64
import contextlib
import io
import json
import os
import sys
import time
from pathlib import Path
from typing import NamedTuple

NOTEBOOK_DIR = Path(__file__).resolve().parent
PNG_DPI = 80


class NotebookError(RuntimeError):
    """A code cell of a notebook raised; the message names the notebook and the cell index."""


class NotebookRun(NamedTuple):
    """The outcome of :func:`execute`.

    Attributes:
        path: the notebook file.
        outputs: per code cell (in order), the list of nbformat output dicts.
        n_figures: number of ``image/png`` outputs over all cells.
        cell_wall_s: wall-clock seconds per code cell.
        wall_s: total wall-clock seconds.
    """

    path: Path
    outputs: list
    n_figures: int
    cell_wall_s: list
    wall_s: float


def _lines(text: str) -> list[str]:
    """nbformat multi-line string: a list of lines, each keeping its newline."""
    return text.splitlines(keepends=True)


def _is_matplotlib_object(value) -> bool:
    mod = type(value).__module__ or ""
    if mod.startswith("matplotlib"):
        return True
    if isinstance(value, (list, tuple)) and value:
        return all((type(v).__module__ or "").startswith("matplotlib") for v in value)
    return False


def _result_figures(value) -> list:
    """Figures a displayed value stands for: a Figure, an Axes' figure, or a list/tuple of those."""
    from matplotlib.artist import Artist
    from matplotlib.figure import Figure

    items = value if isinstance(value, (list, tuple)) else [value]
    figs = []
    for v in items:
        if isinstance(v, Figure):
            figs.append(v)
        elif isinstance(v, Artist) and v.get_figure() is not None:
            figs.append(v.get_figure())
    return figs


def _figure_outputs(plt, extra=()) -> list[dict]:
    figs = [plt.figure(num) for num in plt.get_fignums()]
    figs += [f for f in extra if all(f is not g for g in figs)]
    outs = []
    for fig in figs:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=PNG_DPI, bbox_inches="tight")
        w, h = fig.get_size_inches() * fig.dpi
        outs.append({
            "output_type": "display_data",
            "data": {
                "image/png": base64.b64encode(buf.getvalue()).decode("ascii"),
                "text/plain": [f"<Figure size {w:g}x{h:g} with {len(fig.axes)} Axes>"],
            },
            "metadata": {},
        })
        plt.close(fig)
    return outs


def _compile_cell(source: str, filename: str):
    """Split a cell into (body code, last-expression code or None)."""
    tree = ast.parse(source, filename=filename, mode="exec")
    last = None
    if tree.body and isinstance(tree.body[-1], ast.Expr):
        last = ast.Expression(tree.body.pop().value)
    body = compile(tree, filename, "exec")
    expr = compile(last, filename, "eval") if last is not None else None
    return body, expr


def load_notebook(path) -> dict:
    """Read an ``.ipynb`` file and check it is nbformat 4.

    Raises:
        ValueError: the file is not JSON, or not an nbformat-4 notebook with a
            ``cells`` list.
    """
    path = Path(path)
    try:
        nb = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ValueError(f"notebook {path.name!r} is not valid JSON: {e}") from e
    if not isinstance(nb, dict) or nb.get("nbformat") != 4 or not isinstance(nb.get("cells"), list):
        raise ValueError(f"notebook {path.name!r} must be nbformat 4 with a 'cells' list, "
                         f"got nbformat={nb.get('nbformat') if isinstance(nb, dict) else None!r}")
    return nb


def execute(path, fast: bool, write: bool) -> NotebookRun:
    """Run every code cell of one notebook in order in a fresh namespace.

    Args:
        path: the ``.ipynb`` file.
        fast: set ``JAXNAV_FAST=1`` for the run (small sizes); otherwise the
            variable is removed for the run (full size). The previous value is
            restored afterwards.
        write: store outputs and execution counts back into the file.

    Returns:
        :class:`NotebookRun` with the outputs of each code cell.

    Raises:
        ValueError: the file is not an nbformat-4 notebook.
        NotebookError: a cell raised (the message names the notebook and the
            zero-based index of the cell among all cells).
    """
    path = Path(path).resolve()
    nb = load_notebook(path)

    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    plt.close("all")
    old_env = os.environ.get("JAXNAV_FAST")
    old_cwd = os.getcwd()
    if fast:
        os.environ["JAXNAV_FAST"] = "1"
    else:
        os.environ.pop("JAXNAV_FAST", None)
    namespace = {"__name__": "__main__", "__file__": str(path)}
    all_outputs, cell_wall, count, n_fig = [], [], 0, 0
    t_start = time.perf_counter()
    try:
        os.chdir(path.parent)
        for index, cell in enumerate(nb["cells"]):
            if cell.get("cell_type") != "code":
                continue
            count += 1
            source = cell["source"] if isinstance(cell["source"], str) else "".join(cell["source"])
            out_buf, err_buf = io.StringIO(), io.StringIO()
            outputs, result = [], None
            t0 = time.perf_counter()
            try:
                body, expr = _compile_cell(source, f"<{path.name} cell {index}>")
                with contextlib.redirect_stdout(out_buf), contextlib.redirect_stderr(err_buf):
                    exec(body, namespace)
                    if expr is not None:
                        result = eval(expr, namespace)
            except Exception as e:
                plt.close("all")
                sys.stderr.write(err_buf.getvalue())
                raise NotebookError(f"notebook {path.name}: cell {index} raised "
                                    f"{type(e).__name__}: {e}") from e
            cell_wall.append(time.perf_counter() - t0)
            for name, buf in (("stdout", out_buf), ("stderr", err_buf)):
                if buf.getvalue():
                    outputs.append({"output_type": "stream", "name": name, "text": _lines(buf.getvalue())})
            if result is not None and source.rstrip().endswith(";"):
                result = None
            shown = _result_figures(result) if result is not None else []
            figs = _figure_outputs(plt, shown)
            n_fig += len(figs)
            outputs.extend(figs)
            if result is not None and not shown and not _is_matplotlib_object(result):
                outputs.append({
                    "output_type": "execute_result",
                    "execution_count": count,
                    "data": {"text/plain": _lines(repr(result))},
                    "metadata": {},
                })
            all_outputs.append(outputs)
            cell.update(outputs=outputs, execution_count=count)
    finally:
        os.chdir(old_cwd)
        if old_env is None:
            os.environ.pop("JAXNAV_FAST", None)
        else:
            os.environ["JAXNAV_FAST"] = old_env
    wall = time.perf_counter() - t_start
    if write:
        nb.setdefault("metadata", {})["jaxnav"] = {"outputs_from": "fast" if fast else "full"}
        path.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    return NotebookRun(path, all_outputs, n_fig, cell_wall, wall)


def find_notebooks(names=()) -> list[Path]:
    """The notebooks selected by ``names`` (see the module docstring).

    Raises:
        ValueError: a name matches no notebook, or more than one.
    """
    available = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
    if not names:
        return available
    chosen = []
    for name in names:
        p = Path(name)
        if p.suffix == ".ipynb" and p.is_file():
            chosen.append(p.resolve())
            continue
        hits = [a for a in available if a.name == name or a.stem == name or a.stem.startswith(name + "_")]
        if len(hits) != 1:
            raise ValueError(f"notebook name {name!r} matches {len(hits)} notebooks; "
                             f"allowed: {[a.stem for a in available]}")
        chosen.append(hits[0])
    return chosen


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fast", action="store_true", help="small sizes (JAXNAV_FAST=1)")
    p.add_argument("--write", action="store_true", help="store outputs back into the .ipynb files")
    p.add_argument("names", nargs="*", help="notebooks to run (default all)")
    args = p.parse_args(argv)
    try:
        paths = find_notebooks(args.names)
    except ValueError as e:
        p.error(str(e))
    failed = 0
    for path in paths:
        try:
            run = execute(path, fast=args.fast, write=args.write)
        except NotebookError as e:
            print(f"FAILED {e}", file=sys.stderr)
            failed += 1
            continue
        mode = "fast" if args.fast else "full"
        print(f"{path.name}: {mode} run {run.wall_s:.1f} s, {len(run.outputs)} code cells, "
              f"{run.n_figures} figures" + (", written" if args.write else ""), flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
