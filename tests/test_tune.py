"""wbc-push tune: the search space's checks, the tuned file, the bound pruner, common random numbers, the retry
of a crashed candidate, and a study killed with SIGKILL and rerun (the candidate count goes on)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import tomllib
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna")

from wbc_push.analysis.trials_report import mcnemar_p  # noqa: E402
from wbc_push.config import ConfigError  # noqa: E402
from wbc_push.taskfile import load_tasks  # noqa: E402
from wbc_push.tune import (  # noqa: E402
    ROW_FIELDS,
    Batch,
    BatchEvaluator,
    BoundPruner,
    TuneSettings,
    base_samples,
    candidate_count,
    load_space,
    open_storage,
    run_study,
    score,
    score_bound,
    shipped_spaces,
    tuned_text,
)

REPO = Path(__file__).resolve().parents[1]

# a base whose trials are short (0.3 s settle, 0.3 s recovery window): the real pipeline, a cheap evaluation
SHORT_BASE = textwrap.dedent("""
    extends = "default"
    [trial]
    settle_s = 0.3
    recovery_window_s = 0.3
""")

TINY_SPACE = textwrap.dedent("""
    base = "{base}"
    [batch]
    size = 2
    first_seed = 500
    directions_deg = [0.0, 90.0, 180.0, 270.0]
    dv_mps = [0.1, 0.2]
    [params]
    "wbc.com.weight" = {{ low = 50.0, high = 200.0, log = true }}
    "wbc.swing_foot.kp" = {{ low = 0.5, high = 2.0, scale = true }}
""")


def write_space(folder: Path, params: str = "", batch: str = "", base: str = "default") -> Path:
    text = (f'base = "{base}"\n[batch]\ndirections_deg = [0.0, 180.0]\ndv_mps = [0.2]\n{batch}\n[params]\n'
            + (params or '"wbc.com.weight" = { low = 10.0, high = 1000.0, log = true }\n'))
    path = folder / "space.toml"
    path.write_text(text)
    return path


def tiny(tmp_path: Path) -> tuple[Path, Path]:
    base = tmp_path / "short.toml"
    base.write_text(SHORT_BASE)
    space = tmp_path / "tiny.toml"
    space.write_text(TINY_SPACE.format(base=base))
    return base, space


# --- the search space -----------------------------------------------------------------------------------------

def test_the_shipped_space_loads_and_covers_the_tasks_the_issue_names():
    assert "default" in shipped_spaces()
    space = load_space("default")
    keys = {p.key for p in space.params}
    for table in ("wbc.com", "wbc.angular_momentum", "wbc.posture", "wbc.torso_orientation",
                  "wbc.pelvis_orientation", "wbc.swing_foot", "push_monitor"):
        assert any(k.startswith(table + ".") for k in keys), table
    assert base_samples(space) is not None          # the base is inside the ranges: candidate #0


@pytest.mark.parametrize(("params", "key", "allowed"), [
    ('"wbc.com.wieght" = { low = 1.0, high = 2.0 }', "params.wbc.com.wieght", "wbc.com.weight"),
    ('"wbc.solver" = { low = 1.0, high = 2.0 }', "params.wbc.solver", "a numeric key"),
    ('"wbc.com.weight" = { low = "1", high = 2.0 }', "params.wbc.com.weight.low", "a finite number"),
    ('"wbc.com.weight" = { low = 5.0, high = 5.0 }', "params.wbc.com.weight.high", "not empty"),
    ('"wbc.com.weight" = { low = 0.0, high = 5.0, log = true }', "params.wbc.com.weight.low", "log = true"),
    ('"push_monitor.threshold_m" = { low = 0.015, high = 2.0 }', "params.push_monitor.threshold_m.high",
     "push_monitor.threshold_m: a number in [0.0001, 1.0]"),
    ('"push_monitor.threshold_m" = { low = 0.01, high = 0.03 }', "params.push_monitor.threshold_m.low",
     "push_monitor.release_threshold_m: a number below its threshold"),
    ('"wbc.com.kp" = { low = 1.0, high = 2.0 }', "params.wbc.com.kp", "scale = true for an array key"),
    ('"wbc.com.weight" = { low = 1.0, high = 2.0, step = 1 }', "params.wbc.com.weight.step", "a known key"),
    ('"wbc.com.weight" = { low = 1.5, high = 20, type = "int" }', "params.wbc.com.weight.low", "an integer"),
])
def test_a_bad_space_names_the_file_the_key_and_what_is_allowed(tmp_path, params, key, allowed):
    path = write_space(tmp_path, params + "\n")
    with pytest.raises(ConfigError) as caught:
        load_space(str(path))
    assert caught.value.path == str(path)
    assert caught.value.key == key
    assert allowed in caught.value.expected


def test_an_integer_key_and_a_scaled_scalar_key_are_written_as_such(tmp_path):
    path = write_space(tmp_path, '"wbc.solver_max_iter" = { low = 100, high = 400, type = "int" }\n'
                                 '"wbc.com.weight" = { low = 0.5, high = 2.0, scale = true }\n')
    space = load_space(str(path))
    values = space.values({"wbc.solver_max_iter": 250, "wbc.com.weight": 1.5})
    assert values == {"wbc.solver_max_iter": 250, "wbc.com.weight": 150.0}
    tuned = tmp_path / "tuned.toml"
    tuned.write_text(tuned_text("default", values))
    assert load_tasks(str(tuned)).wbc.solver_max_iter == 250
    assert base_samples(space) == {"wbc.solver_max_iter": 200, "wbc.com.weight": 1.0}


def test_a_space_table_nothing_reads_and_a_bad_batch_are_errors(tmp_path):
    path = write_space(tmp_path, batch="sizes = 3")
    with pytest.raises(ConfigError, match=r"batch.sizes.*a known key"):
        load_space(str(path))
    path = write_space(tmp_path, batch='gaits = ["run"]')
    with pytest.raises(ConfigError, match=r"batch.gaits.*\['stand', 'walk'\]"):
        load_space(str(path))


def test_the_tuned_file_extends_the_base_holds_only_the_tuned_keys_and_loads(tmp_path):
    space = load_space("default")
    samples = {p.key: (p.low * p.high) ** 0.5 if p.log else (p.low + p.high) / 2 for p in space.params}
    path = tmp_path / "tuned.toml"
    path.write_text(tuned_text("default", space.values(samples), ["a header"]))
    data = tomllib.loads(path.read_text())
    assert data.pop("extends") == "default"

    def dotted(table: dict, prefix: str = "") -> set[str]:
        out = set()
        for k, v in table.items():
            out |= dotted(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k}
        return out

    assert dotted(data) == {p.key for p in space.params}
    tasks, base = load_tasks(str(path)), load_tasks("default")
    assert tasks.wbc.com.weight == pytest.approx(samples["wbc.com.weight"], rel=1e-5)
    assert list(tasks.wbc.com.kp) == pytest.approx(list(base.wbc.com.kp * samples["wbc.com.kp"]), rel=1e-5)
    assert (tasks.regulator, tasks.gait, tasks.trial) == (base.regulator, base.gait, base.trial)   # not tuned: the base


# --- objective and pruner -------------------------------------------------------------------------------------

def test_one_more_recovered_push_always_beats_any_excursion():
    assert score(11, 16, 10.0) > score(10, 16, 0.0)
    assert score(10, 16, 0.05) > score(10, 16, 0.20)
    assert score_bound(10, 16, 16) >= score(10, 16, 0.0)


def _study_with_best(value: float):
    study = optuna.create_study(direction="maximize", pruner=BoundPruner())
    study.add_trial(optuna.trial.create_trial(value=value, params={}, distributions={}))
    return study


def test_the_pruner_stops_a_candidate_that_can_no_longer_beat_the_best():
    best = score(13, 16, 0.2)                      # 13/16 recovered, a COG excursion
    study = _study_with_best(best)
    pruner = study.pruner
    # 4 failures in 6 pushes: even all 10 others recovered make 12/16 < the best
    trial = study.ask()
    for s, k in enumerate([1, 1, 1, 1, 1, 2], start=1):
        trial.report(score_bound(k, s, 16), s)
    assert pruner.prune(study, study._storage.get_trial(trial._trial_id))
    # 3 failures: it can still recover 13 with a smaller excursion, and win: not pruned
    trial = study.ask()
    for s, k in enumerate([1, 1, 1, 2, 3], start=1):
        trial.report(score_bound(k, s, 16), s)
    assert not pruner.prune(study, study._storage.get_trial(trial._trial_id))


def test_nothing_is_pruned_before_a_candidate_completed():
    study = optuna.create_study(direction="maximize", pruner=BoundPruner())
    trial = study.ask()
    trial.report(0.0, 1)
    assert not study.pruner.prune(study, study._storage.get_trial(trial._trial_id))


# --- common random numbers ------------------------------------------------------------------------------------

def test_two_candidates_meet_the_same_pushes_and_the_same_drawn_robots(tmp_path, g1):
    from wbc_push.sim.trial import TrialRun
    from wbc_push.trials import TrialEvaluator

    space = load_space("default")
    files = []
    for i, factor in enumerate((0.6, 1.7)):
        path = tmp_path / f"c{i}.toml"
        samples = {p.key: min(max(factor * (1.0 if p.scale else p.base), p.low), p.high) for p in space.params}
        path.write_text(tuned_text("default", space.values(samples)))
        files.append(str(path))
    batch = Batch(size=4, first_seed=123, dv_values=(0.3, 0.4))
    evaluator = BatchEvaluator("g1", "sim2real", batch, {})
    for index in range(batch.size):
        pushes = [evaluator.push(index, f) for f in files]
        assert pushes[0] == pushes[1]
        realities = [TrialRun(TrialEvaluator(evaluator.plan("stand", f)).spec(pushes[0]), g1, load_tasks(f),
                              metrics=False).sim.reality_params.columns() for f in files]
        assert realities[0] == realities[1]
    assert len({evaluator.push(i).trial_seed for i in range(batch.size)}) == batch.size


def test_a_stratified_batch_meets_every_direction_and_phase_in_turn():
    """Stratified: of each gait's trials, the k-th has direction k mod 8 and (walking) phase (k div 8) mod 4, so
    a batch of 2 gaits x 32 holds every standing direction 4 times and every walking cell once; a drawn batch
    of the same seeds does not (its pushes come from each seed's push stream)."""
    batch = Batch(gaits=("stand", "walk"), size=64, first_seed=7, dv_values=(0.3,), stratified=True)
    evaluator = BatchEvaluator("g1", "sim2real", batch, {})
    pushes = [(batch.gait(i), evaluator.push(i)) for i in range(batch.size)]
    stand = [p.direction_deg for g, p in pushes if g == "stand"]
    walk = {(p.direction_deg, p.phase) for g, p in pushes if g == "walk"}
    assert sorted(stand) == sorted(list(batch.directions) * 4)
    assert walk == {(d, ph) for d in batch.directions for ph in batch.phases}
    drawn_batch = Batch(gaits=("stand", "walk"), size=64, first_seed=7, dv_values=(0.3,))
    drawn = BatchEvaluator("g1", "sim2real", drawn_batch, {})
    cells = {(drawn.push(i).direction_deg, drawn.push(i).phase) for i in range(1, 64, 2)}
    assert cells != walk
    assert [evaluator.push(i).trial_seed for i in range(4)] == [7, 8, 9, 10]


# --- crashes and kills ----------------------------------------------------------------------------------------

def test_a_candidate_that_crashed_is_retried_once_then_recorded_failed(tmp_path):
    space = load_space(str(write_space(tmp_path)))
    calls: list[tuple] = []

    def evaluate(job):           # every trial raises: the study's bookkeeping, not a simulation
        calls.append(job)
        return {"candidate": job[0], "index": job[2], "trial_seed": 0, "gait": "stand", "error": "RuntimeError: x"}

    settings = TuneSettings(space=space, study="crash", storage=f"sqlite:///{tmp_path / 's.db'}",
                            out_dir=tmp_path, trials=2, batch=3)
    summary = run_study(settings, progress=False, evaluate=evaluate)
    study = optuna.load_study(study_name="crash", storage=open_storage(settings.storage))
    states = [t.state for t in study.trials]
    assert states == [optuna.trial.TrialState.FAIL] * 4      # two candidates, each tried twice
    assert study.trials[1].user_attrs["retry_of"] == 0 and study.trials[1].params == study.trials[0].params
    assert study.trials[3].user_attrs["retry_of"] == 2
    assert candidate_count(study) == (2, 0) and summary["tuned"] is None
    assert len(calls) == 4                                   # the first push of each try: then it stops


def test_mcnemar_on_the_discordant_pairs():
    assert mcnemar_p(0, 0) == 1.0
    assert mcnemar_p(10, 0) == pytest.approx(2 / 2**10)
    assert mcnemar_p(3, 3) == 1.0


def _tune_command(base: Path, space: Path, out: Path, trials: int) -> list[str]:
    return [sys.executable, "-m", "wbc_push.cli", "tune", "--space", str(space), "--base", str(base), "--trials",
            str(trials), "--study", "tiny", "--storage", f"journal:{out / 'tiny.journal'}", "--out", str(out)]


def _rows(path: Path) -> list[dict[str, str]]:
    from wbc_push.executors import RowFile

    return RowFile(path, ROW_FIELDS).read() if path.exists() else []


@pytest.mark.slow      # three fresh interpreters and ~10 short closed-loop trials: ~30 s of CPU
def test_a_study_killed_mid_candidate_and_rerun_continues_its_count(tmp_path):
    base, space = tiny(tmp_path)
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    process = subprocess.Popen(_tune_command(base, space, out, 3), env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    rows_path = out / "tiny" / "trials.csv"
    deadline = time.monotonic() + 240
    # kill it once candidate #1 is under way: its first push written, its second not
    while time.monotonic() < deadline and not any(r["candidate"] == "1" for r in _rows(rows_path)):
        assert process.poll() is None, process.stderr.read()
        time.sleep(0.05)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    storage = open_storage(f"journal:{out / 'tiny.journal'}")
    study = optuna.load_study(study_name="tiny", storage=storage)
    assert [t.state for t in study.trials][:2] == [optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.RUNNING]
    first_value = study.trials[0].value

    rerun = subprocess.run(_tune_command(base, space, out, 3), env=env, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert "resuming study 'tiny': 1/3 candidates already finished" in rerun.stderr
    assert "candidate #1 was interrupted; queued again with the same parameters" in rerun.stderr
    assert "tune: candidate 2/3 (#2)" in rerun.stderr and "tune: candidate 3/3 (#3)" in rerun.stderr
    study = optuna.load_study(study_name="tiny", storage=open_storage(f"journal:{out / 'tiny.journal'}"))
    trials = study.trials
    assert trials[0].value == first_value and trials[0].user_attrs.get("base")     # kept, not rerun
    assert trials[1].state == optuna.trial.TrialState.FAIL
    assert trials[2].user_attrs["retry_of"] == 1 and trials[2].params == trials[1].params
    assert candidate_count(study) == (3, 0)
    # the same pushes for every candidate (common random numbers), in the rows of both runs
    by_index: dict[str, set] = {}
    for r in _rows(rows_path):
        by_index.setdefault(r["index"], set()).add((r["trial_seed"], r["direction_deg"], r["dv_mps"]))
    assert all(len(v) == 1 for v in by_index.values())
    # the tuned file extends the base, holds the tuned keys only, and loads
    tuned = out / "tasks" / "tuned" / "tiny.toml"
    data = tomllib.loads(tuned.read_text())
    assert set(data) == {"extends", "wbc"} and set(data["wbc"]) == {"com", "swing_foot"}
    assert load_tasks(str(tuned)).trial.settle == 0.3            # through the base it extends
    assert (out / "tiny" / "report.md").exists() and (out / "tiny" / "history.png").exists()

    # once it has its candidates, rerunning changes nothing
    again = subprocess.run(_tune_command(base, space, out, 3), env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert len(optuna.load_study(study_name="tiny", storage=open_storage(f"journal:{out / 'tiny.journal'}")
                                 ).trials) == len(trials)


def test_tune_rejects_a_space_that_is_not_there_and_a_missing_envelope(tmp_path, capsys):
    from wbc_push.cli import main

    assert main(["tune", "--space", "nope", "--out", str(tmp_path)]) == 2
    assert "wbc-push tune: --space: one of ['default']" in capsys.readouterr().err
    assert main(["tune", "--space", "default", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--envelope: an envelope CSV" in err and "full stand rows" in err


def test_the_comparison_puts_both_files_side_by_side_with_the_paired_counts(tmp_path):
    from wbc_push.analysis.trials_report import write_comparison
    from wbc_push.trials import TrialsPlan

    def rows(recovered: list[int]) -> list[dict[str, str]]:
        return [{"trial_seed": str(i), "direction_deg": str(float(90 * (i % 2))), "phase": "0.0",
                 "recovered": str(r)} for i, r in enumerate(recovered)]

    a, b = [1] * 18 + [0] * 2, [1] * 10 + [0] * 10
    summary = write_comparison(tmp_path, TrialsPlan(n=20, dv_values=(0.4,)), [("tuned.toml", rows(a), 10.0),
                                                                                ("default", rows(b), 11.0)])
    assert summary["only_first"] == 8 and summary["only_second"] == 0
    assert summary["mcnemar_p"] == pytest.approx(mcnemar_p(8, 0))
    assert summary["files"][0]["recovered"] == 18 and summary["files"][1]["recovered"] == 10
    assert summary["outside_both_intervals"]          # 90 % against 50 % on 20 trials
    text = (tmp_path / "comparison.md").read_text()
    assert "| tuned.toml | 18/20 | 90.0 % |" in text and "| default | 10/20 | 50.0 % |" in text


def test_trials_compare_must_be_another_valid_task_file(tmp_path, capsys):
    from wbc_push.cli import main

    common = ["trials", "--dv", "0.2", "--n", "1", "--out", str(tmp_path)]
    assert main([*common, "--compare", "default"]) == 2
    assert "--compare: a task file other than --tasks" in capsys.readouterr().err
    assert main([*common, "--compare", "nope"]) == 2
    assert "--compare: one of" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["sqlite", "journal"])
def test_a_candidate_left_running_is_failed_and_queued_again_once(tmp_path, kind):
    from wbc_push.tune import recover_interrupted

    url = f"sqlite:///{tmp_path / 's.db'}" if kind == "sqlite" else f"journal:{tmp_path / 's.journal'}"
    study = optuna.create_study(study_name="s", storage=open_storage(url), direction="maximize")
    trial = study.ask()
    trial.suggest_float("x", 0.0, 1.0)                  # then the process is killed: left RUNNING
    study = optuna.load_study(study_name="s", storage=open_storage(url))   # the rerun
    assert recover_interrupted(study) == [0]
    states = [t.state for t in study.get_trials()]
    assert states == [optuna.trial.TrialState.FAIL, optuna.trial.TrialState.WAITING]
    retry = study.ask()                                  # the retry: the same parameters ...
    assert retry.suggest_float("x", 0.0, 1.0) == trial.params["x"] and retry.number == 1
    study = optuna.load_study(study_name="s", storage=open_storage(url))   # ... killed again
    assert recover_interrupted(study) == [1]
    assert [t.state for t in study.get_trials()] == [optuna.trial.TrialState.FAIL] * 2     # not queued a third time
    assert candidate_count(study) == (1, 0)
