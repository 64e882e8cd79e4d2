"""Robot and task files mutated at random (keys, types, values, structure of the shipped TOML): every one
loads, or fails with a ConfigError naming the file and the key, never with another exception."""

from __future__ import annotations

import datetime
import math
import re
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wbc_push.config import ConfigError, resolve_data_file
from wbc_push.robot import load_robot
from wbc_push.taskfile import load_controller_config, load_tasks

BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


# --- writing TOML (the standard library only reads it) ----------------------------------------------------------

def _key(key: str) -> str:
    return key if BARE_KEY.fullmatch(key) else _string(key)


def _string(text: str) -> str:
    escaped = []
    for c in text:
        if c in '"\\':
            escaped.append("\\" + c)
        elif ord(c) < 0x20 or ord(c) == 0x7F:
            escaped.append(f"\\u{ord(c):04x}")
        else:
            escaped.append(c)
    return '"' + "".join(escaped) + '"'


def _value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, datetime.date | datetime.time):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(type(value))


def toml_text(data: dict, prefix: tuple[str, ...] = ()) -> str:
    """`data` as TOML: its values first, then each table under its dotted header."""
    lines = [f"{_key(k)} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    text = ""
    if prefix and (lines or not any(isinstance(v, dict) for v in data.values())):
        text += "[" + ".".join(_key(p) for p in prefix) + "]\n"
    text += "".join(line + "\n" for line in lines)
    for k, v in data.items():
        if isinstance(v, dict):
            text += "\n" + toml_text(v, (*prefix, k))
    return text


def test_the_writer_round_trips_the_shipped_files():
    for kind, name in (("robots", "g1"), ("tasks", "default"), ("tasks", "paper")):
        data = tomllib.loads(resolve_data_file(kind, name).read_text())
        assert tomllib.loads(toml_text(data)) == data


# --- mutations --------------------------------------------------------------------------------------------------

def _paths(data: dict, prefix: tuple = ()) -> list[tuple]:
    """Every key of `data` at any depth (tables and values; a list's entries are the "list" action's)."""
    out = []
    for k, v in data.items():
        out.append((*prefix, k))
        if isinstance(v, dict):
            out += _paths(v, (*prefix, k))
    return out


def scalars() -> st.SearchStrategy:
    return st.one_of(
        st.integers(-3, 3), st.integers(), st.integers(-2**63, 2**63 - 1),
        st.sampled_from((2**64, -2**65, 10**30, 10**400)),           # beyond int64, beyond a float
        st.floats(), st.sampled_from((0.0, -0.0, 1e-300, 1e300, math.inf, -math.inf, math.nan)),
        st.booleans(), st.text(max_size=8),
        st.sampled_from(("", "pelvis", "left", "g1", "default", "default.toml", "x" * 300, "x" * 300 + ".toml",
                         "/", "..", "\0")),
        st.dates(), st.datetimes(), st.times(),
    )


def toml_values() -> st.SearchStrategy:
    return st.recursive(scalars(), lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)), max_leaves=6)


def _container(data: dict, path: tuple) -> tuple[object, object]:
    node = data
    for p in path[:-1]:
        node = node[p]
    return node, path[-1]


@st.composite
def mutated(draw: st.DrawFn, base: dict) -> dict:
    """`base` (a parsed TOML file) with 1-3 mutations: a key removed, renamed or added; a value replaced by any
    TOML value (of another type, out of range, not finite, a table), scaled, or a list shortened, lengthened,
    nested or given an entry of another type."""
    data = tomllib.loads(toml_text(base))            # a deep copy
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(data)
        if not paths:
            break
        node, last = _container(data, draw(st.sampled_from(paths)))
        action = draw(st.sampled_from(("delete", "rename", "add", "replace", "replace", "scale", "list", "table")))
        value = node[last]
        if isinstance(node, list):
            action = "replace" if action in ("delete", "rename", "add", "table") else action
        if action == "delete":
            del node[last]
        elif action == "rename":
            new = draw(st.one_of(st.just(f"{last}_"), st.just(str(last)[:-1]), st.text(max_size=8)))
            node[new] = node.pop(last)
        elif action == "add":
            node[draw(st.text(max_size=8))] = draw(toml_values())
        elif action == "scale" and isinstance(value, int | float) and not isinstance(value, bool):
            node[last] = value * draw(st.sampled_from((-1, 0, 10, 1e6, -1e-6, 2**70)))
        elif action == "list" and isinstance(value, list):
            change = draw(st.sampled_from(("shorter", "longer", "nested", "entry")))
            if change == "shorter":
                node[last] = value[:-1]
            elif change == "longer":
                node[last] = [*value, value[-1] if value else 0.0]
            elif change == "nested":
                node[last] = [value]
            elif value:
                value[draw(st.integers(0, len(value) - 1))] = draw(scalars())
        elif action == "table":
            node[last] = draw(st.sampled_from(({}, {"x": 1}, [value], str(value))))
        else:
            node[last] = draw(toml_values())
    return data


def assert_loads_or_names_file_and_key(load, path: Path, files: set[str]) -> None:
    try:
        load(str(path))
    except ConfigError as exc:
        assert exc.path in files, (exc.path, str(exc))
        assert str(exc).startswith(f"{exc.path}: key '{exc.key}': expected ")     # (a key may be "")


ROBOT = tomllib.loads(resolve_data_file("robots", "g1").read_text())
TASKS = tomllib.loads(resolve_data_file("tasks", "default").read_text())
PAPER = tomllib.loads(resolve_data_file("tasks", "paper").read_text())
SHIPPED_TASKS = {str(resolve_data_file("tasks", name)) for name in ("default", "paper", "table1")}
FUZZ = settings(deadline=None, database=None, derandomize=True, suppress_health_check=list(HealthCheck))


def _robot_case(tmp_path_factory: pytest.TempPathFactory, data: dict) -> None:
    path = tmp_path_factory.getbasetemp() / "fuzzed_robot.toml"      # one file, rewritten by each example
    path.write_text(toml_text(data))
    assert_loads_or_names_file_and_key(load_robot, path, {str(path)})


def _tasks_case(tmp_path_factory: pytest.TempPathFactory, data: dict) -> None:
    path = tmp_path_factory.getbasetemp() / "fuzzed_tasks.toml"
    path.write_text(toml_text(data))
    for load in (load_tasks, load_controller_config):
        assert_loads_or_names_file_and_key(load, path, {str(path), *SHIPPED_TASKS})


@settings(FUZZ, max_examples=60)
@given(data=mutated(ROBOT))
def test_a_mutated_robot_file_loads_or_names_file_and_key(tmp_path_factory, data):
    _robot_case(tmp_path_factory, data)


@settings(FUZZ, max_examples=120)
@given(data=st.one_of(mutated(TASKS), mutated(PAPER)))
def test_a_mutated_task_file_loads_or_names_file_and_key(tmp_path_factory, data):
    _tasks_case(tmp_path_factory, data)


@pytest.mark.slow
@settings(FUZZ, max_examples=3000, derandomize=False)
@given(data=mutated(ROBOT))
def test_3000_mutated_robot_files_load_or_name_file_and_key(tmp_path_factory, data):
    _robot_case(tmp_path_factory, data)


@pytest.mark.slow
@settings(FUZZ, max_examples=5000, derandomize=False)
@given(data=st.one_of(mutated(TASKS), mutated(PAPER)))
def test_5000_mutated_task_files_load_or_name_file_and_key(tmp_path_factory, data):
    _tasks_case(tmp_path_factory, data)


def test_a_file_that_is_not_utf8_or_not_a_file_is_a_config_error(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes('[model]\nname = "caf\xe9"\n'.encode("latin-1"))
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    for path in (bad, folder, tmp_path / ("x" * 300 + ".toml")):
        for load in (load_robot, load_tasks):
            with pytest.raises(ConfigError) as err:
                load(str(path))
            assert err.value.key == "<file>"
