"""wbc-push trials: seeded pushes, the CSV that survives kill -9, the statistics, and the exact replay of a row."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from wbc_push.analysis.trial_stats import binned_success, logistic_fit, wilson
from wbc_push.cli import main
from wbc_push.envelope import CSV_FIELDS
from wbc_push.trials import (
    CSV_NAME,
    TrialEvaluator,
    TrialsPlan,
    csv_fields,
    draw_push,
    nominal_envelope,
    read_trials_csv,
    replay_command,
    run_trials,
)

NOMINAL = ((0.0, 0.0, 0.6), (0.0, 90.0, 0.5), (0.0, 180.0, 0.75), (0.0, 270.0, 0.5))


def write_envelope(path: Path) -> Path:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(CSV_FIELDS)
        for phase, direction, dv in NOMINAL:
            writer.writerow(["full", "stand", phase, direction, 0.0, dv, 0.3, 0.6, 0.9, "", "", "", 7])
        writer.writerow(["no-stepping", "stand", 0.0, 0.0, 0.0, 0.3, 0.3, 0.6, 0.9, "", "", "", 7])
    return path


# --- pushes and the nominal envelope -----------------------------------------------------------------------------

def test_pushes_are_drawn_from_the_seed_out_of_the_plans_lists(tmp_path):
    nominal = nominal_envelope(write_envelope(tmp_path / "envelope.csv"), "stand")
    assert nominal == NOMINAL          # only the full controller's cells
    plan = TrialsPlan(directions=(0.0, 90.0, 180.0, 270.0), dv_fractions=(0.5, 0.7), nominal_dv_max=nominal)
    pushes = [draw_push(plan, s) for s in range(200)]
    assert pushes == [draw_push(plan, s) for s in range(200)]
    assert {p.direction_deg for p in pushes} == {0.0, 90.0, 180.0, 270.0}
    assert {p.dv_fraction for p in pushes} == {0.5, 0.7}
    for p in pushes:
        assert p.dv_mps == p.dv_fraction * dict(((d, dv) for _, d, dv in NOMINAL))[p.direction_deg]
    with pytest.raises(ValueError, match="no full stand cell at phase 0, direction 45"):
        draw_push(TrialsPlan(directions=(45.0,), dv_fractions=(0.7,), nominal_dv_max=nominal), 0)


# --- the CSV: rows as they finish, resume, kill -9 ----------------------------------------------------------------

def stub_trial(trial_seed: int) -> dict:
    """A trial's row without the simulation: recovered unless the seed is a multiple of 3."""
    return {"trial_seed": trial_seed, "gait": "stand", "variant": "full", "direction_deg": 0.0, "phase": 0.0,
            "dv_fraction": 0.7, "dv_mps": 0.42, "recovered": trial_seed % 3 != 0, "fell": trial_seed % 3 == 0,
            "fall_time_s": 2.0 if trial_seed % 3 == 0 else None, "final_com_speed_mps": 0.01 * trial_seed,
            "steps_taken": 1, "qp_failures": 0, "stale_inputs": 0, "imu.gyro_noise_rps": trial_seed / 1000.0}


@pytest.fixture
def stub_fields(monkeypatch):
    import wbc_push.trials as trials

    monkeypatch.setattr(trials, "reality_columns", lambda plan: ("imu.gyro_noise_rps",))


def test_rows_are_written_as_trials_finish_and_resume_runs_only_the_missing(tmp_path, stub_fields):
    plan = TrialsPlan(n=6, dv_values=(0.42,))
    first = run_trials(TrialsPlan(n=3, dv_values=(0.42,)), tmp_path, evaluate=stub_trial, progress=False)
    assert [r["trial_seed"] for r in first] == ["0", "1", "2"]
    ran = []
    rows = run_trials(plan, tmp_path, resume=True, evaluate=lambda s: ran.append(s) or stub_trial(s), progress=False)
    assert ran == [3, 4, 5] and [int(r["trial_seed"]) for r in rows] == list(range(6))
    assert rows == read_trials_csv(tmp_path / CSV_NAME)
    assert rows[3]["recovered"] == "0" and rows[4]["recovered"] == "1" and rows[4]["final_com_speed_mps"] == "0.04"


def test_a_resume_with_another_plan_is_refused_naming_the_setting(tmp_path, stub_fields):
    run_trials(TrialsPlan(n=2, dv_values=(0.42,)), tmp_path, evaluate=stub_trial, progress=False)
    with pytest.raises(ValueError, match=r"trials-plan.json: the trials there were drawn with dv_values"):
        run_trials(TrialsPlan(n=4, dv_values=(0.3,)), tmp_path, resume=True, evaluate=stub_trial, progress=False)
    assert len(run_trials(TrialsPlan(n=4, dv_values=(0.42,)), tmp_path, resume=True, evaluate=stub_trial,
                          progress=False)) == 4
    profile = tmp_path / "mine.toml"
    profile.write_text("[latency]\nstate_delay_s = 0.002\n")
    run_trials(TrialsPlan(n=2, profile=str(profile), dv_values=(0.42,)), tmp_path / "b", evaluate=stub_trial,
               progress=False)
    profile.write_text("[latency]\nstate_delay_s = 0.004\n")       # edited between the run and its resume
    with pytest.raises(ValueError, match="profile_sha256"):
        run_trials(TrialsPlan(n=4, profile=str(profile), dv_values=(0.42,)), tmp_path / "b", resume=True,
                   evaluate=stub_trial, progress=False)


def test_a_row_cut_short_is_dropped_and_runs_again_on_resume(tmp_path, stub_fields):
    plan = TrialsPlan(n=4, dv_values=(0.42,))
    run_trials(plan, tmp_path, evaluate=stub_trial, progress=False)
    path = tmp_path / CSV_NAME
    path.write_text(path.read_text()[:-7])          # the last row loses its end, as a kill mid-write leaves it
    assert [r["trial_seed"] for r in read_trials_csv(path)] == ["0", "1", "2"]
    ran = []
    run_trials(plan, tmp_path, resume=True, evaluate=lambda s: ran.append(s) or stub_trial(s), progress=False)
    assert ran == [3]


KILLED_RUN = textwrap.dedent("""
    import time
    import wbc_push.trials as trials
    trials.reality_columns = lambda plan: ("imu.gyro_noise_rps",)
    def slow(seed):
        time.sleep(0.05)
        return {{"trial_seed": seed, "gait": "stand", "variant": "full", "direction_deg": 0.0, "phase": 0.0,
                "dv_fraction": 0.7, "dv_mps": 0.42, "recovered": seed % 3 != 0, "fell": seed % 3 == 0,
                "fall_time_s": 2.0 if seed % 3 == 0 else None, "final_com_speed_mps": 0.01 * seed,
                "steps_taken": 1, "qp_failures": 0, "stale_inputs": 0, "imu.gyro_noise_rps": seed / 1000.0}}
    trials.run_trials(trials.TrialsPlan(n=20, dv_values=(0.42,)), {out!r}, resume={resume}, evaluate=slow,
                      progress=False)
""")


@pytest.mark.slow        # two fresh interpreters importing wbc_push: ~5 s of CPU
def test_kill_9_half_way_then_resume_gives_the_same_table(tmp_path, stub_fields):
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    run_trials(TrialsPlan(n=20, dv_values=(0.42,)), whole, evaluate=stub_trial, progress=False)
    process = subprocess.Popen([sys.executable, "-c", KILLED_RUN.format(out=str(killed), resume=False)])
    path = killed / CSV_NAME
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(read_trials_csv(path) if path.exists() else []) < 5:
        time.sleep(0.02)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    done = len(read_trials_csv(path))
    assert 5 <= done < 20
    subprocess.run([sys.executable, "-c", KILLED_RUN.format(out=str(killed), resume=True)], check=True, timeout=120)
    assert read_trials_csv(path) == read_trials_csv(whole / CSV_NAME)      # the same rows, the same text
    assert path.read_text() == (whole / CSV_NAME).read_text()


# --- statistics ------------------------------------------------------------------------------------------------

def test_wilson_intervals_match_their_formula_and_stay_inside_0_1():
    low, high = wilson(9, 10)
    assert (round(low, 3), round(high, 3)) == (0.596, 0.982)
    assert wilson(0, 20)[0] == 0.0 and wilson(0, 20)[1] == pytest.approx(0.161, abs=1e-3)
    assert wilson(20, 20)[1] == 1.0 and wilson(20, 20)[0] == pytest.approx(0.839, abs=1e-3)
    assert wilson(450, 500) == pytest.approx((0.8706, 0.9233), abs=1e-4)    # by hand from the formula


def test_the_logistic_fit_finds_a_known_slope_and_none_for_a_constant():
    rng = np.random.default_rng(1)
    x = rng.normal(2.0, 0.5, 4000)
    u = (x - x.mean()) / x.std()
    failed = rng.random(4000) < 1.0 / (1.0 + np.exp(-(-1.0 + 1.5 * u)))
    fit = logistic_fit(x, failed)
    assert fit.slope == pytest.approx(1.5, abs=0.15) and fit.intercept == pytest.approx(-1.0, abs=0.15)
    assert fit.interval[0] < 1.5 < fit.interval[1]
    assert logistic_fit(np.ones(50), failed[:50]) is None
    noise = logistic_fit(rng.random(4000), failed)
    assert abs(noise.z) < 3.5
    bins = binned_success(x, ~failed)
    assert sum(n for *_, n in bins) == 4000 and bins[0][2] / bins[0][3] > bins[-1][2] / bins[-1][3]


# --- the command line ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("argv, argument", [
    (["--dv-fraction", "0.7"], "--envelope"),
    (["--dv-fraction", "0.7", "--dv", "0.3"], "--dv-fraction"),
    ([], "--dv-fraction"),
    (["--dv", "0.3", "--profile", "nosuch"], "--profile"),
    (["--dv", "0.3", "--n", "0"], "--n"),
    (["--dv", "0.3", "--directions", "0,0"], "--directions"),
    (["--dv-fraction", "0.7", "--envelope", "/nonexistent/envelope.csv"], "--envelope"),
])
def test_bad_trials_arguments_end_with_one_line_naming_them(tmp_path, capsys, argv, argument):
    assert main(["trials", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"wbc-push trials: {argument}:" in err


def test_a_profile_with_an_unknown_key_is_rejected_with_file_and_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[latency]\ncommand_delay = 0.01\n")
    assert main(["push", "--dv", "0.1", "--profile", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "--profile" in err and "bad.toml" in err and "latency.command_delay" in err and "command_delay_s" in err


# --- replay: a row, run again by its command ---------------------------------------------------------------------

def _replay(row: dict, plan: TrialsPlan, capsys) -> dict:
    argv = [*replay_command({k: str(v) for k, v in row.items()}, plan).split()[1:], "--json"]
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def _assert_replayed(row: dict, replayed: dict) -> None:
    assert replayed["reality"] == {k: v for k, v in row.items() if "." in k}     # every drawn value, bit for bit
    assert (replayed["recovered"], replayed["fell"], replayed["steps_taken"]) == (
        row["recovered"], row["fell"], row["steps_taken"])
    assert replayed["stale_inputs"] == row["stale_inputs"]
    if row["fall_time_s"] is not None:
        assert float(f"{replayed['fall_time_s']:.6g}") == row["fall_time_s"]
    assert float(f"{replayed['final_com_speed_mps']:.6g}") == pytest.approx(row["final_com_speed_mps"], rel=1e-5)


def test_a_row_of_a_falling_trial_is_replayed_exactly_by_its_command(capsys):
    plan = TrialsPlan(n=1, first_seed=11, directions=(0.0,), dv_values=(1.5,))     # falls soon after the push
    row = TrialEvaluator(plan)(11)
    assert row["fell"] and set(csv_fields(plan)) == set(row)
    _assert_replayed(row, _replay(row, plan, capsys))


@pytest.mark.slow
def test_a_row_of_a_recovered_trial_is_replayed_exactly_by_its_command(capsys):
    plan = TrialsPlan(n=1, first_seed=3, directions=(90.0,), dv_values=(0.25,))
    row = TrialEvaluator(plan)(3)
    assert row["recovered"]
    _assert_replayed(row, _replay(row, plan, capsys))


def test_the_report_has_rates_intervals_sensitivity_and_replay_commands(tmp_path, stub_fields):
    plan = TrialsPlan(n=30, directions=(0.0, 90.0), dv_values=(0.3, 0.42))
    rows = run_trials(plan, tmp_path, evaluate=stub_trial, progress=False)
    from wbc_push.analysis.trials_report import write_trials_report

    report = write_trials_report(tmp_path, rows, plan, elapsed_s=1.0)
    text = (tmp_path / "report.md").read_text()
    assert (report["recovered"], report["trials"]) == (20, 30)      # seeds 0, 3, ... 27 fail
    assert report["wilson_low"] == pytest.approx(wilson(20, 30)[0]) and "Wilson 95 %" in text
    assert report["sensitivity"][0]["feature"] in ("imu.gyro_noise_rps", "push.dv_mps")
    assert "wbc-push push --robot g1" in text and "--profile sim2real --trial-seed 0" in text
    for name in ("success_vs_dv.png", "sensitivity.png", "sensitivity_binned.png"):
        assert (tmp_path / name).stat().st_size > 1000, name
