"""The floors of docs/architecture.md hold in the code: no module imports from a higher floor.

The floor table is read from ``docs/architecture.md`` itself (its "Floors"
table), so the document and this check cannot drift apart: a module missing
from the table, a table entry naming no module, or an import that goes up a
floor each fail here with the module and the import named.
"""

import ast
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "jaxnav"
DOC = ROOT / "docs" / "architecture.md"


def _floor_table() -> list[tuple[int, str, tuple[str, ...]]]:
    """Rows (floor number, floor name, module patterns) of the doc's floor table."""
    text = DOC.read_text(encoding="utf-8")
    section = text.split("## Floors", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        m = re.match(r"\|\s*(\d+)\s*\|\s*([^|]+?)\s*\|\s*([^|]+?)\s*\|", line)
        if m:
            patterns = tuple(re.findall(r"`([\w.*]+)`", m.group(3)))
            rows.append((int(m.group(1)), m.group(2), patterns))
    return rows


def _modules() -> dict[str, pathlib.Path]:
    mods = {}
    for p in sorted(PACKAGE.rglob("*.py")):
        parts = p.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = p
    return mods


def _matches(module: str, pattern: str) -> bool:
    if pattern.endswith(".*"):
        base = pattern[:-2]
        return module == base or module.startswith(base + ".")
    return module == pattern


def _floor_of(module: str, table) -> int | None:
    """The floor of the most specific pattern that matches ``module``."""
    best = None
    for floor, _name, patterns in table:
        for pat in patterns:
            if _matches(module, pat):
                spec = len(pat.rstrip(".*"))
                if best is None or spec > best[0]:
                    best = (spec, floor)
    return None if best is None else best[1]


def _imports(path: pathlib.Path, module: str, known: set[str]) -> list[tuple[int, str]]:
    """(line, imported jaxnav module) of every import in a file, function-level ones included."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "jaxnav":
                    out.append((node.lineno, a.name))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                pkg = module if path.name == "__init__.py" else module.rpartition(".")[0]
                for _ in range(node.level - 1):
                    pkg = pkg.rpartition(".")[0]
                base = f"{pkg}.{node.module}" if node.module else pkg
            else:
                base = node.module or ""
            if base.split(".")[0] != "jaxnav":
                continue
            for a in node.names:
                sub = f"{base}.{a.name}"
                out.append((node.lineno, sub if sub in known else base))
    return out


TABLE = _floor_table()
MODULES = _modules()


def test_the_floor_table_is_read_and_ordered():
    floors = [f for f, _, _ in TABLE]
    assert len(TABLE) >= 7, TABLE
    assert floors == sorted(floors), floors


def test_every_module_has_a_floor_and_every_pattern_a_module():
    missing = [m for m in MODULES if _floor_of(m, TABLE) is None]
    assert not missing, f"modules not placed on a floor in docs/architecture.md: {missing}"
    for _floor, name, patterns in TABLE:
        for pat in patterns:
            assert any(_matches(m, pat) for m in MODULES), f"floor {name!r} names `{pat}`, which is no module"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_import_from_a_higher_floor(module):
    own = _floor_of(module, TABLE)
    bad = []
    for line, dep in sorted(set(_imports(MODULES[module], module, set(MODULES)))):
        dep_floor = _floor_of(dep, TABLE)
        if dep_floor is not None and dep_floor > own:
            bad.append(f"line {line}: imports {dep} (floor {dep_floor})")
    assert not bad, f"{module} (floor {own}) " + "; ".join(bad)


def test_the_checker_sees_an_upward_import(tmp_path):
    """The check itself can fail: a math-floor file importing the closed loop is caught."""
    f = tmp_path / "probe.py"
    f.write_text("def g():\n    from jaxnav import sim\n    from jaxnav.studies import montecarlo\n")
    deps = [d for _, d in _imports(f, "jaxnav.math.probe", set(MODULES))]
    assert deps == ["jaxnav.sim", "jaxnav.studies.montecarlo"]
    assert _floor_of("jaxnav.math.probe", TABLE) < _floor_of("jaxnav.sim", TABLE)
