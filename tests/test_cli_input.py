"""The command line's door: every argument checked before anything runs, one line and exit status 2 for a bad
one, never a traceback; `--json` output is strict JSON, errors included."""

from __future__ import annotations

import contextlib
import io
import json
import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wbc_push import cli
from wbc_push.cli import main, parse_command_line
from wbc_push.config import data_dir, resolve_data_file
from wbc_push.output import json_text, strict_json


def strict_loads(text: str) -> object:
    """JSON as the standard has it: NaN, Infinity and -Infinity are errors."""
    def refuse(constant: str) -> None:
        raise ValueError(f"not JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return status, out.getvalue(), err.getvalue()


# --- the rows -----------------------------------------------------------------------------------------

@pytest.mark.parametrize(("argv", "argument"), [
    (["push", "--dv", "0.2", "--push-duration", "0"], "--push-duration"),    # was a ZeroDivisionError
    (["stand", "--duration", "-5"], "--duration"),                           # was an IndexError
    (["push", "--dv", "0.2", "--body", "nosuch_link"], "--body"),            # was a KeyError
    (["push", "--dv", "nan", "--json"], "--dv"),                             # ran, fell, printed NaN
    (["push", "--dv", "-1"], "--dv"),                                        # pushed the other way
    (["walk", "--steps", "0"], "--steps"),
    (["push", "--dv", "0.2", "--phase", "1.0", "--gait", "walk"], "--phase"),
    (["envelope", "--variants", "full,nosuch"], "--variants"),
    (["stand", "--robot", "nosuch"], "--robot"),
    (["stand", "--tasks", "nosuch"], "--tasks"),
    (["stand", "--rate", "inf"], "--rate"),
    (["envelope", "--directions", "0"], "--directions"),
    (["reproduce", "--workers", "-2"], "--workers"),
])
def test_a_bad_argument_ends_with_one_line_naming_it_and_exit_status_2(argv, argument):
    started = time.perf_counter()
    status, out, err = run_cli(argv)
    assert status == 2
    assert err.count("\n") == 1 and err.startswith(f"wbc-push {argv[0]}: {argument}: ") and "(got " in err
    assert "Traceback" not in err
    if "--json" in argv:
        payload = strict_loads(out)
        assert payload["argument"] == argument and payload["exit_status"] == 2 and payload["error"] == err.strip()
    else:
        assert out == ""
    assert time.perf_counter() - started < 2.0          # refused before any trial ran


def test_a_bad_body_lists_the_robots_bodies(g1):
    _, _, err = run_cli(["push", "--dv", "0.2", "--body", "nosuch_link"])
    assert "pelvis" in err and "torso_link" in err and set(g1.body_names) >= {"pelvis", "torso_link"}


def test_the_shipped_robot_is_found_by_name_in_the_packages_data(tmp_path, monkeypatch):
    # (a wheel install: tests/test_packaging.py builds the wheel and, marked slow, runs `wbc-push stand --robot g1`
    # from a fresh virtual environment)
    monkeypatch.chdir(tmp_path)
    args = parse_command_line(["stand", "--robot", "g1", "--duration", "0.5"])
    assert not isinstance(args, int) and args.duration == 0.5
    assert resolve_data_file("robots", "g1").parent == data_dir("robots")


def test_json_output_of_a_run_is_strict_json():
    status, out, _ = run_cli(["stand", "--duration", "0.1", "--json"])
    assert status == 0 and strict_loads(out)["ticks"] == 50


def test_a_value_that_is_not_a_number_is_null_with_a_note():
    payload = {"a": math.nan, "b": [1.0, math.inf], "c": {"d": -math.inf}, "e": np.float64("nan"),
               "f": np.array([0.5, np.nan]), "g": 2, "rows": [{"x": math.nan}]}
    out = strict_loads(json_text(payload))
    assert out["a"] is None and out["a_note"] == "not a number: nan"
    assert out["b"] == [1.0, None] and out["b_note"] == "not a number at [1]: inf"
    assert out["c"] == {"d": None, "d_note": "not a number: -inf"}
    assert out["e"] is None and out["f"] == [0.5, None] and out["f_note"] == "not a number at [1]: nan"
    assert out["g"] == 2 and out["rows"] == [{"x": None, "x_note": "not a number: nan"}]
    assert strict_json({"a": 1.0}) == {"a": 1.0}


def test_an_unexpected_error_is_one_line_and_debug_shows_its_traceback(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("a bug")

    monkeypatch.setattr(cli, "run_trial", broken)        # a fault injected where the trial would run
    status, out, err = run_cli(["stand", "--duration", "0.1", "--json"])
    assert status == 1 and err.count("\n") == 1 and "RuntimeError: a bug" in err and "--debug" in err
    assert strict_loads(out)["exit_status"] == 1
    with pytest.raises(RuntimeError, match="a bug"):
        main(["stand", "--duration", "0.1", "--debug"])


@pytest.mark.parametrize(("argv", "says"), [
    (["envelope", "--gait", "walk", "--variants", "full", "--swing-phases", "0.1,1.0"], "--swing-phases"),
    (["envelope", "--gait", "walk", "--variants", "full", "--swing-phases", "0.1,0.1"], "--swing-phases"),
    (["envelope", "--gait", "walk", "--variants", "full", "--swing-phases", "x"], "--swing-phases"),
    (["envelope", "--gait", "stand", "--swing-phases", "0.1"], "only with --gait walk"),
])
def test_bad_swing_phases_are_one_line_naming_the_option(argv, says):
    status, _, err = run_cli(argv)
    assert status == 2 and err.count("\n") == 1 and says in err


# --- generated command lines ------------------------------------------------------------------------------------

POSE = ("--yaw", "--start-x", "--start-y")
TRIAL = ("--robot", "--tasks", "--variant", "--rate", *POSE)
OPTIONS = {        # each command's options with a value, and its flags
    "stand": ((*TRIAL, "--duration"), ("--noise", "--ankle-ft")),
    "walk": ((*TRIAL, "--steps", "--seed"), ("--noise", "--ankle-ft")),
    "push": ((*TRIAL, "--gait", "--body", "--direction", "--dv", "--push-duration", "--seed", "--phase", "--steps",
              "--log", "--profile", "--trial-seed", "--without"), ("--noise", "--ankle-ft")),
    "demo": (("--robot", "--tasks", "--out", *POSE), ("--no-video",)),
    "reproduce": (("--robot", "--tasks", "--out", "--workers", *POSE), ()),
    "envelope": (("--robot", "--tasks", "--gait", "--variants", "--directions", "--phases", "--swing-phases",
                  "--seeds", "--body",
                  "--push-duration", "--high", "--tolerance", "--steps", "--workers", "--executor", "--scheduler",
                  "--out", *POSE), ("--noise", "--independent-searches", "--resume")),
    "trials": (("--robot", "--tasks", "--gait", "--profile", "--variant", "--n", "--first-seed", "--directions",
                "--phases", "--dv-fraction", "--dv", "--envelope", "--body", "--push-duration", "--steps", "--workers",
                "--executor", "--scheduler", "--out", "--without", "--compare"), ("--resume",)),
    "tune": (("--space", "--base", "--robot", "--profile", "--trials", "--study", "--storage", "--batch", "--envelope",
              "--multi", "--sampler-seed", "--workers", "--executor", "--scheduler", "--out"), ("--multi",)),
}
FOREIGN = ("--nosuch", "-x", "--dv", "--duration", "--variants", "--out", "--log", "--phase")
WORDS = ("g1", "default", "paper", "table1", "full", "no-regulator", "no-stepping", "pd", "stand", "walk",
         "pelvis", "torso_link", "nosuch", "process", "dask", "tcp://127.0.0.1:1", "full,pd", "full,no-stepping",
         "0,0.5", "0.25,1", "0,nan", "", " ", "x.toml", "wbc_push/tasks/default.toml", "wbc_push/robots/g1.toml",
         "/nonexistent/x.npz", "out/x", "/proc/1/x", "--", "-", "-1", "=", "x" * 300, "x" * 300 + "/y",
         "x" * 300 + ".toml", "a\0b", "sim2real", "0,180", "0.7", "0.5,0.7", "latency", "imu,imu",
         "am-decay", "zmp-excursion", "journal:/nonexistent/j.journal", "sqlite:///x.db")


def numbers() -> st.SearchStrategy[str]:
    return st.one_of(
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.floats(-2.0, 2.0).map(lambda x: f"{x:g}"),
        st.integers(-3, 20).map(str),
        st.integers().map(str),
        st.sampled_from(("nan", "inf", "-inf", "1e400", "-0", "0x10", "1_0", "\uff11", "0.1.2", "2**8", "500", "0.5")),
    )


def values() -> st.SearchStrategy[str]:
    return st.one_of(numbers(), numbers(), st.sampled_from(WORDS), st.text(max_size=12))


@st.composite
def command_lines(draw: st.DrawFn) -> list[str]:
    """Mostly one command's own options with values of every kind; sometimes a wrong command, an option of
    another command, an option without its value, a stray value."""
    command = draw(st.sampled_from(tuple(OPTIONS)))
    options, flags = OPTIONS[command]
    argv = [command if draw(st.integers(0, 9)) else draw(st.text(max_size=6))]
    if command == "push" and draw(st.integers(0, 3)):
        argv += ["--dv", draw(numbers())]
    for _ in range(draw(st.integers(0, 5))):
        kind = draw(st.integers(0, 19))
        if kind < 14:
            argv += [draw(st.sampled_from(options)), draw(values())]
        elif kind < 17:
            argv.append(draw(st.sampled_from((*flags, "--json", "--debug", "-h"))))
        elif kind == 17:
            argv += [draw(st.sampled_from(FOREIGN)), draw(values())]
        elif kind == 18:
            argv.append(draw(st.sampled_from(options)))       # no value after it
        else:
            argv.append(draw(values()))                        # a stray value
    if draw(st.booleans()):
        argv.append("--json")
    return argv


def check_command_line(argv: list[str]) -> None:
    """Parse and validate only (nothing runs): a Namespace, or exit 0 (help) or 2 with one line, never a
    traceback; with --json an error is one strict JSON object on stdout."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        result = parse_command_line(argv)            # an exception here fails the test: it would be a traceback
    stdout, stderr = out.getvalue(), err.getvalue()
    assert "Traceback" not in stderr
    if not isinstance(result, int):
        assert stdout == "" and stderr == ""
        return
    assert result in (0, 2), (argv, result, stderr)
    if result == 2:
        assert stderr.count("\n") == 1 and stderr.startswith("wbc-push"), (argv, stderr)
        if "--json" in argv:
            payload = strict_loads(stdout)
            assert payload["exit_status"] == 2 and payload["error"] == stderr.strip()
        else:
            assert stdout == ""


@settings(max_examples=150, deadline=None, database=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(command_lines())
def test_150_generated_command_lines_parse_or_end_with_one_line(argv):
    check_command_line(argv)


@pytest.mark.slow
@settings(max_examples=10_000, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(command_lines())
def test_10000_generated_command_lines_parse_or_end_with_one_line(argv):
    check_command_line(argv)
