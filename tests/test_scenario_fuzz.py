"""Fuzz test of scenario validation: a mutated shipped scenario loads or raises ScenarioError, never anything else.

Each case takes one of the shipped scenarios (``jaxnav/data/scenarios``) and
applies one to three mutations, either to its TOML dict (a field or section
removed, renamed, retyped, scaled out of range, made non-finite, a field
added, a route entry duplicated or dropped) or to its TOML text (a line or a
section header duplicated — which :mod:`tomllib` rejects — or the text cut
short). The outcome must be a :class:`jaxnav.scenario.Scenario` or a
:class:`jaxnav.scenario.ScenarioError` whose ``errors`` each name a field by
its dotted path; a scenario that loads must convert to the kernels' inputs
(the cheap ``Scenario`` methods; no flight) without raising.
"""

from __future__ import annotations

import copy
import math
import re
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxnav import scenario as S
from jaxnav.nav import imu as imu_mod

_NAMES = S.list_scenarios()
_TEXTS = {n: (S._examples_dir() / f"{n}.toml").read_text(encoding="utf-8") for n in _NAMES}
_DICTS = {n: tomllib.loads(t) for n, t in _TEXTS.items()}

# A field path as ScenarioError writes it: name(.name | [k])*, or a marker for the whole input.
_FIELD_PATH = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*(\.[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*)*")
_WHOLE_INPUT = ("<top>", "<toml>", "<file>", "<input>")

# Field names of every section, so that a mutation can add a field the shipped files leave out.
_FIELD_NAMES = sorted({
    f for cls in (S.Scenario, S.InitialState, S.Waypoint, S.TerrainConfig, S.AircraftConfig, S.MeanStd3,
                  S.ImuConfig, S.BaroConfig, S.SensorConfig, S.InsErrorConfig, S.GcasConfig, S.SubsystemConfig,
                  S.OutputConfig, S.SimulationConfig, S.MonteCarloConfig, S.GpsConfig)
    for f in cls.__dataclass_fields__ if f != "source_dir"
})
_WORDS = (list(S.SOLVERS) + list(S.TERRAIN_CHOICES) + list(S.GPS_MODES) + list(imu_mod.PRESETS)
          + list(S.AERO_OUTPUTS[:3]) + list(S.NAV_OUTPUTS[-3:]) + ["", "x.hgt", "missing.npz", "RK4", "é"])

_SPECIAL_NUMBERS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 0.0, -0.0, -1, 0, 1, 2**63 - 1,
                    -(2**63), 10**30, -(10**30), 1e-13, 0.5, 60.0, 450.0, 90.0, -90.0, 180.0, 360.0]

_numbers = st.one_of(
    st.sampled_from(_SPECIAL_NUMBERS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e4, 1e4),
    st.integers(-(2**70), 2**70),
)
_scalars = st.one_of(_numbers, st.booleans(), st.sampled_from(_WORDS), st.text(max_size=6))
_values = st.one_of(
    _scalars,
    st.lists(_numbers, max_size=4),
    st.lists(_scalars, max_size=4),
    st.lists(st.lists(_numbers, max_size=3), max_size=2),
    st.dictionaries(st.sampled_from(_FIELD_NAMES), _scalars, max_size=3),
    st.just({}),
    st.just([]),
    st.just(None),
)


def _paths(node, prefix=()):
    """Every path (tuple of keys and list indices) below ``node``, parents before children."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append(prefix + (k,))
            out.extend(_paths(v, prefix + (k,)))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append(prefix + (i,))
            out.extend(_paths(v, prefix + (i,)))
    return out


def _dotted(path) -> str:
    text = ""
    for p in path:
        text += f"[{p}]" if isinstance(p, int) else (f".{p}" if text else p)
    return text


def _parent(d, path):
    node = d
    for p in path[:-1]:
        node = node[p]
    return node


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


@st.composite
def _dict_mutation(draw, d):
    """Mutate ``d`` in place; return (description, path, kind) of the mutation."""
    paths = _paths(d)
    path = draw(st.sampled_from(paths))
    parent, key = _parent(d, path), path[-1]
    old = parent[key]
    ops = ["remove", "retype", "retype", "add"]
    if isinstance(key, str):
        ops.append("rename")
    if _is_number(old):
        ops += ["scale", "scale", "non_finite"]
    if isinstance(old, list) and old and all(isinstance(x, dict) for x in old):
        ops += ["duplicate_item", "empty"]
    op = draw(st.sampled_from(ops))
    if op == "remove":
        del parent[key]
    elif op == "rename":
        new_key = draw(st.sampled_from([key + "_", key.upper(), key[:-1] or "x", "unknown_field"]
                                       + _FIELD_NAMES))
        value = parent.pop(key)
        parent[new_key] = value
    elif op == "retype":
        parent[key] = draw(_values)
    elif op == "scale":
        parent[key] = old * draw(st.sampled_from([-1.0, 0.0, 1e3, 1e9, -1e9, 1e-9, 1.0 + 1e-12, 10**20]))
    elif op == "non_finite":
        parent[key] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    elif op == "add":
        node = old if isinstance(old, dict) else parent
        if isinstance(node, dict):
            # a known field name, or a key that no TOML file can hold (only a dict)
            node[draw(st.one_of(st.sampled_from(_FIELD_NAMES), st.sampled_from([1, None, ("a",)])))] = draw(_values)
    elif op == "duplicate_item":
        old.append(copy.deepcopy(old[draw(st.integers(0, len(old) - 1))]))
    elif op == "empty":
        parent[key] = []
    return op, path, old


def _text_mutation(draw, text: str) -> str:
    lines = text.splitlines()
    op = draw(st.sampled_from(["duplicate_line", "duplicate_section", "truncate"]))
    if op == "duplicate_line":
        keyed = [i for i, ln in enumerate(lines) if re.match(r"\s*[A-Za-z_]+\s*=", ln)]
        i = draw(st.sampled_from(keyed))
        lines.insert(i + 1, lines[i])
    elif op == "duplicate_section":
        headers = [i for i, ln in enumerate(lines) if re.match(r"\s*\[[^\[]", ln)]
        i = draw(st.sampled_from(headers))
        lines.append(lines[i])
        lines.append("")
    else:
        return text[: draw(st.integers(0, len(text)))]
    return "\n".join(lines) + "\n"


def _use_loaded(s: S.Scenario) -> None:
    """The cheap conversions to kernel inputs: none may raise for a validated scenario."""
    s.route_pytree()
    s.imu_spec()
    s.baro_spec()
    s.ins_error_spec()
    s.initial_state_si()
    s.solver()
    s.guidance_params()
    s.aircraft_params()
    s.terrain_grid()


def _check_error(exc: S.ScenarioError) -> None:
    assert exc.errors, "a ScenarioError must list at least one problem"
    for path, message in exc.errors:
        assert path in _WHOLE_INPUT or _FIELD_PATH.fullmatch(path), (path, message)
        assert message.strip(), path


@settings(max_examples=240, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_mutated_shipped_scenarios_load_or_raise_scenario_error(data):
    name = data.draw(st.sampled_from(_NAMES), label="scenario")
    if data.draw(st.integers(0, 4), label="text mutation?") == 0:
        text = _text_mutation(data.draw, _TEXTS[name])
        try:
            s = S.load_scenario(text)
        except S.ScenarioError as exc:
            _check_error(exc)
            return
        _use_loaded(s)
        return
    d = copy.deepcopy(_DICTS[name])
    n_mut = data.draw(st.integers(1, 3), label="mutations")
    done = []
    for _ in range(n_mut):
        if not _paths(d):
            break
        done.append(data.draw(_dict_mutation(d), label="mutation"))
    try:
        s = S.scenario_from_dict(d)
    except S.ScenarioError as exc:
        _check_error(exc)
        # one number field (or list of numbers) given a string, table, bool or None is reported at its path
        if len(done) == 1 and done[0][0] == "retype":
            _, path, old = done[0]
            new = _parent(d, path)[path[-1]]
            numeric = _is_number(old) or (isinstance(old, list) and bool(old) and all(map(_is_number, old)))
            if numeric and (new is None or isinstance(new, (str, dict, bool))):
                where = _dotted(path)
                assert any(p == where or p.startswith(where + "[") or where.startswith(p + "[") for p in exc.paths), (
                    where, exc.errors)
        return
    _use_loaded(s)
    # what loads also survives the TOML round trip
    assert S.load_scenario(S.dumps_toml(S.scenario_to_dict(s))) == s


def test_duplicate_keys_and_sections_are_scenario_errors():
    text = _TEXTS["simple_ins"]
    dup_key = text.replace("xcg = 0.35", "xcg = 0.35\nxcg = 0.30")
    dup_section = text + "\n[gcas]\nenabled = true\n"
    for bad in (dup_key, dup_section):
        with pytest.raises(S.ScenarioError) as info:
            S.load_scenario(bad)
        assert info.value.paths == ("<toml>",) and "not valid TOML" in info.value.errors[0][1]
