"""Push envelopes: the bisection, the sweep's CSV and resume logic (on a stub cell evaluation), one real run."""

from __future__ import annotations

import csv
import json
import os
import signal
import sys
import time

import pytest
from hypothesis import given
from hypothesis import strategies as st

from wbc_push.cli import main
from wbc_push.envelope import (
    CSV_FIELDS,
    KNOWN_KEY,
    REUSED_KEY,
    Cell,
    KnownTrials,
    bisect_threshold,
    directions,
    envelope_row,
    make_cells,
    read_envelope_csv,
    run_envelope,
    search_from,
    seeds_minimum_threshold,
)

BOUNDS = {"bound_dv0_mps": 0.3, "bound_dv1_mps": 0.6, "bound_dvN_mps": 0.9}


@pytest.mark.parametrize("threshold", [0.0123, 0.37, 1.19])
def test_bisection_finds_a_known_threshold(threshold):
    calls = []

    def succeeds(x: float) -> bool:
        calls.append(x)
        return x <= threshold

    found = bisect_threshold(succeeds, 0.0, 1.2, 0.01)
    assert found.threshold <= threshold < found.first_failure
    assert found.first_failure - found.threshold <= 0.01
    assert calls[0] == 1.2 and found.trials == len(calls)


def test_bisection_reports_high_when_it_succeeds_and_rejects_bad_intervals():
    assert bisect_threshold(lambda x: True, 0.0, 1.2, 0.01).threshold == 1.2
    assert bisect_threshold(lambda x: True, 0.0, 1.2, 0.01).trials == 1
    never = bisect_threshold(lambda x: False, 0.0, 1.2, 0.02)
    assert never.threshold == 0.0 and never.first_failure <= 0.02
    with pytest.raises(ValueError):
        bisect_threshold(lambda x: True, 1.0, 1.0, 0.01)
    with pytest.raises(ValueError):
        bisect_threshold(lambda x: True, 0.0, 1.0, 0.0)


@pytest.mark.parametrize("per_seed", [(0.5, 0.62, 0.7), (0.7, 0.41, 0.55), (0.3, 0.3, 0.05), (0.0, 0.4, 0.4)])
def test_seed_minimum_matches_one_bisection_per_seed_with_fewer_trials(per_seed):
    calls = []

    def succeeds(seed: int, x: float) -> bool:
        calls.append((seed, x))
        return x <= per_seed[seed]

    minimum, trials = seeds_minimum_threshold(succeeds, (0, 1, 2), 0.0, 1.2, 0.01)
    assert trials == len(calls)
    separate = [bisect_threshold(lambda x, t=t: x <= t, 0.0, 1.2, 0.01) for t in per_seed]
    assert minimum == min(b.threshold for b in separate)     # on the bisection's grid, bit for bit
    assert trials < sum(b.trials for b in separate)


@given(per_seed=st.lists(st.floats(-0.1, 1.3), min_size=1, max_size=4), start=st.none() | st.floats(0.0, 1.2))
def test_every_seed_minimum_is_a_point_of_the_bisections_grid(per_seed, start):
    minimum, _ = seeds_minimum_threshold(lambda s, x: x <= per_seed[s], range(len(per_seed)), 0.0, 1.2, 0.02,
                                         start)
    assert minimum == min(bisect_threshold(lambda x, t=t: x <= t, 0.0, 1.2, 0.02).threshold for t in per_seed)


def test_a_search_from_a_start_known_to_fail_does_not_try_it():
    bisected = bisect_threshold(lambda x: x <= 0.47, 0.0, 1.2, 0.02)      # 0.46875 ok, 0.4875 fails
    tried = []
    found = search_from(lambda x: tried.append(x) or x <= 0.47, 0.0, 1.2, 0.02, bisected.first_failure,
                        start_fails=True)
    assert (found.threshold, found.first_failure) == (bisected.threshold, bisected.first_failure)
    assert tried == [bisected.threshold] and found.trials == 1


@given(threshold=st.floats(-0.1, 1.3), start=st.floats(-0.2, 1.5), tolerance=st.sampled_from([0.01, 0.02, 0.05]))
def test_a_search_from_any_start_gives_the_bisections_answer(threshold, start, tolerance):
    bisected = bisect_threshold(lambda x: x <= threshold, 0.0, 1.2, tolerance)
    found = search_from(lambda x: x <= threshold, 0.0, 1.2, tolerance, start)
    assert (found.threshold, found.first_failure) == (bisected.threshold, bisected.first_failure)   # bit for bit


def test_a_search_started_at_the_threshold_takes_two_trials():
    bisected = bisect_threshold(lambda x: x <= 0.47, 0.0, 1.2, 0.02)      # 0.46875 ok, 0.4875 fails
    assert bisected.trials == 7
    found = search_from(lambda x: x <= 0.47, 0.0, 1.2, 0.02, bisected.threshold)
    assert (found.threshold, found.trials) == (bisected.threshold, 2)
    minimum, trials = seeds_minimum_threshold(lambda s, x: x <= 0.47, (0, 1, 2), 0.0, 1.2, 0.02, start=0.46)
    assert (minimum, trials) == (bisected.threshold, 4)


def test_bisection_with_a_high_known_to_fail_does_not_try_it():
    tried = []
    found = bisect_threshold(lambda x: tried.append(x) or x <= 0.3, 0.0, 0.5, 0.01, high_fails=True)
    assert 0.5 not in tried and 0.29 <= found.threshold <= 0.3 and found.trials == len(tried)


def test_directions_are_360_over_n_from_zero_and_standing_uses_phase_zero():
    assert directions(2) == [0.0, 180.0]
    assert directions(8)[1] == 45.0 and len(directions(8)) == 8
    stand = make_cells(["full", "pd"], "stand", 4, [0.0, 0.5])
    assert len(stand) == 8 and {c.phase for c in stand} == {0.0}
    walk = make_cells(["full"], "walk", 2, [0.0, 0.25, 0.5, 0.75])
    assert [(c.phase, c.direction_deg) for c in walk[:3]] == [(0.0, 0.0), (0.0, 180.0), (0.25, 0.0)]
    with pytest.raises(ValueError):
        make_cells(["full"], "walk", 2, [1.0])


def test_a_zero_or_missing_bound_gives_an_empty_fraction():
    row = envelope_row(Cell("pd", "stand", 0.0, 0.0), 0.0,
                       {"bound_dv0_mps": 0.0, "bound_dv1_mps": 0.4, "bound_dvN_mps": None}, 7)
    assert row["fraction_of_bound_0"] is None and row["fraction_of_bound_N"] is None
    assert row["fraction_of_bound_1"] == 0.0 and row["bound_dvN_mps"] is None
    full = envelope_row(Cell("full", "stand", 0.0, 90.0), 0.15, BOUNDS, 7)
    assert full["fraction_of_bound_0"] == pytest.approx(0.5) and full["fraction_of_bound_N"] == pytest.approx(0.1667)


def stub_cell(cell: Cell) -> dict:
    """A cell evaluation without MuJoCo: the threshold is 0.2 m/s plus 1 mm/s per degree."""
    found = bisect_threshold(lambda dv: dv <= 0.2 + 0.001 * cell.direction_deg, 0.0, 1.2, 0.01)
    return envelope_row(cell, found.threshold, BOUNDS, found.trials)


class FailingAfter:
    def __init__(self, n: int) -> None:
        self.n, self.calls = n, []

    def __call__(self, cell: Cell) -> dict:
        if len(self.calls) == self.n:
            raise KeyboardInterrupt
        self.calls.append(cell)
        return stub_cell(cell)


def test_csv_rows_are_written_as_cells_finish_and_resume_skips_them(tmp_path):
    cells = make_cells(["full", "no-stepping"], "walk", 2, [0.0, 0.5])
    interrupted = FailingAfter(3)
    with pytest.raises(KeyboardInterrupt):
        run_envelope(cells, interrupted, tmp_path, progress=False)
    with (tmp_path / "envelope.csv").open(newline="") as f:
        lines = list(csv.reader(f))
    assert tuple(lines[0]) == CSV_FIELDS and len(lines) == 4       # nothing lost at the interruption
    # a row cut short by a kill in the middle of a write is dropped, not parsed
    with (tmp_path / "envelope.csv").open("a") as f:
        f.write("no-stepping,walk,0.5,180,0.3")
    resumed = FailingAfter(100)
    rows = run_envelope(cells, resumed, tmp_path, resume=True, progress=False)
    assert len(resumed.calls) == len(cells) - 3
    assert {c.key for c in resumed.calls}.isdisjoint({c.key for c in interrupted.calls})
    assert [(r["variant"], r["phase"], r["direction_deg"]) for r in rows] == \
        [(c.variant, c.phase, c.direction_deg) for c in cells]
    on_disk = read_envelope_csv(tmp_path / "envelope.csv")
    assert len(on_disk) == len(cells)
    by_dir = {r["direction_deg"]: r["dv_max_mps"] for r in on_disk}
    assert by_dir[0.0] == pytest.approx(0.2, abs=0.01) and by_dir[180.0] == pytest.approx(0.38, abs=0.01)
    again = FailingAfter(100)
    assert run_envelope(cells, again, tmp_path, resume=True, progress=False) == rows and not again.calls
    fresh = FailingAfter(100)
    run_envelope(cells[:2], fresh, tmp_path, resume=False, progress=False)    # no --resume: start afresh
    assert len(fresh.calls) == 2 and len(read_envelope_csv(tmp_path / "envelope.csv")) == 2


def test_each_row_is_on_disk_before_the_next_cell_is_evaluated(tmp_path):
    cells = make_cells(["full"], "stand", 4, [0.0])
    seen = []

    def evaluate(cell: Cell) -> dict:      # reads the CSV as another process would, then answers
        seen.append(len(read_envelope_csv(tmp_path / "envelope.csv")))
        return stub_cell(cell)

    run_envelope(cells, evaluate, tmp_path, progress=False)
    assert seen == [0, 1, 2, 3]


def test_a_row_cut_inside_its_last_field_is_dropped_and_its_cell_runs_again_on_resume(tmp_path):
    cells = make_cells(["full"], "stand", 4, [0.0])
    run_envelope(cells[:2], stub_cell, tmp_path, progress=False)
    path = tmp_path / "envelope.csv"
    complete = path.read_text()
    # a row of 12 trials cut to "...,1" parses: only its missing newline says it is not whole
    third = ",".join(str(v) for v in {**stub_cell(cells[2]), "trials": 12}.values())
    for cut in (third[:-1], third[: third.rfind(",") + 1], third[:5]):
        path.write_text(complete + cut)
        assert [r["direction_deg"] for r in read_envelope_csv(path)] == [0.0, 90.0]
    path.write_text(complete + third[:-1])
    calls = FailingAfter(100)
    rows = run_envelope(cells, calls, tmp_path, resume=True, progress=False)
    assert [c.direction_deg for c in calls.calls] == [180.0, 270.0]
    assert [r["trials"] for r in rows] == [stub_cell(c)["trials"] for c in cells]
    assert path.read_text().startswith(complete) and path.read_text().endswith("\n")
    path.write_text(complete[:10])                              # the header itself cut short: no rows
    assert read_envelope_csv(path) == []


def test_a_resumed_sweep_at_another_yaw_runs_its_own_cells(tmp_path):
    level = make_cells(["full"], "stand", 2, [0.0])
    first = FailingAfter(100)
    run_envelope(level, first, tmp_path, progress=False)
    turned = make_cells(["full"], "stand", 2, [0.0], yaw_deg=60.0)
    assert {c.key for c in turned}.isdisjoint({c.key for c in level})
    again = FailingAfter(100)
    rows = run_envelope(turned, again, tmp_path, resume=True, progress=False)
    assert [c.yaw_deg for c in again.calls] == [60.0, 60.0]          # nothing taken from the yaw-0 rows
    assert [r["yaw_deg"] for r in rows] == [60.0, 60.0]
    assert sorted(r["yaw_deg"] for r in read_envelope_csv(tmp_path / "envelope.csv")) == [0.0, 0.0, 60.0, 60.0]
    # and the yaw-0 sweep resumed once more finds all its rows
    last = FailingAfter(100)
    assert [r["yaw_deg"] for r in run_envelope(level, last, tmp_path, resume=True, progress=False)] == [0.0, 0.0]
    assert not last.calls


def test_a_csv_from_before_the_yaw_column_resumes_as_yaw_0(tmp_path):
    cells = make_cells(["full"], "stand", 2, [0.0])
    rows = [stub_cell(c) for c in cells]
    old_fields = [k for k in CSV_FIELDS if k != "yaw_deg"]
    (tmp_path / "envelope.csv").write_text(",".join(old_fields) + "\n" + "".join(
        ",".join("" if r[k] is None else str(r[k]) for k in old_fields) + "\n" for r in rows))
    again = FailingAfter(100)
    resumed = run_envelope(cells, again, tmp_path, resume=True, progress=False)
    assert not again.calls and [r["yaw_deg"] for r in resumed] == [0.0, 0.0]
    with (tmp_path / "envelope.csv").open(newline="") as f:
        assert tuple(next(csv.reader(f))) == CSV_FIELDS     # rewritten with today's header


class Recording:
    """`stub_cell` that records the cells it was given (in one process)."""

    def __init__(self) -> None:
        self.calls: list[Cell] = []

    def __call__(self, cell: Cell) -> dict:
        self.calls.append(cell)
        return stub_cell(cell)


def test_a_cell_started_from_another_variant_waits_for_its_row(tmp_path):
    # no-regulator listed first: its cells still run after the full ones they start from
    cells = make_cells(["no-regulator", "full", "no-stepping"], "stand", 2, [0.0])
    recording = Recording()
    rows = run_envelope(cells, recording, tmp_path, progress=False, start_from={"no-regulator": "full"})
    order = [(c.variant, c.direction_deg) for c in recording.calls]
    full_dv = {r["direction_deg"]: r["dv_max_mps"] for r in rows if r["variant"] == "full"}
    for c in recording.calls:
        if c.variant == "no-regulator":   # right after its full cell (whose runs a worker still keeps)
            assert order.index(("full", c.direction_deg)) + 1 == order.index(("no-regulator", c.direction_deg))
            assert c.start_dv == full_dv[c.direction_deg]
        else:
            assert c.start_dv is None
    # resumed with the full rows on disk, the start comes from them
    kept = [r for r in read_envelope_csv(tmp_path / "envelope.csv") if r["variant"] == "full"]
    (tmp_path / "envelope.csv").write_text(",".join(CSV_FIELDS) + "\n" + "".join(
        ",".join("" if r[k] is None else str(r[k]) for k in CSV_FIELDS) + "\n" for r in kept))
    again = Recording()
    assert run_envelope(cells, again, tmp_path, resume=True, progress=False,
                        start_from={"no-regulator": "full"}) == rows
    assert sorted((c.direction_deg, c.start_dv) for c in again.calls if c.variant == "no-regulator") == \
        sorted(full_dv.items())
    with pytest.raises(ValueError, match="starts from another variant"):
        run_envelope(cells, stub_cell, tmp_path, progress=False, start_from={"no-regulator": "full", "full": "pd"})


class SharingTrials(Recording):
    """`stub_cell` whose full cells hand their (stub) trials to the cells that start from them."""

    def __call__(self, cell: Cell) -> dict:
        row = super().__call__(cell)
        if cell.variant == "full":
            row[KNOWN_KEY] = KnownTrials(((0, 0.3, True),), tuple((k, BOUNDS[k]) for k in BOUNDS))
        row[REUSED_KEY] = 0 if cell.known is None else 1
        return row


def test_a_cell_gets_the_trials_of_the_full_cell_it_starts_from_and_no_private_key_leaves(tmp_path, capsys):
    cells = make_cells(["full", "no-regulator", "no-stepping"], "stand", 2, [0.0])
    sharing = SharingTrials()
    rows = run_envelope(cells, sharing, tmp_path, progress=True, start_from={"no-regulator": "full",
                                                                             "no-stepping": "full"})
    for c in sharing.calls:
        # only a no-regulator cell may take the full controller's unregulated trials as its own
        assert (c.known is not None) == (c.variant == "no-regulator")
        if c.known is not None:
            assert c.known.outcome(0, 0.3) is True and c.known.outcome(1, 0.3) is None
            assert c.known.outcome(0, 0.3 + 1e-12) is None
    assert all(KNOWN_KEY not in r and REUSED_KEY not in r for r in rows)

    def order(r: dict) -> tuple:
        return r["variant"], r["direction_deg"]

    assert sorted(rows, key=order) == sorted(read_envelope_csv(tmp_path / "envelope.csv"), key=order)
    assert "2 trials not run" in capsys.readouterr().err
    # resumed, a full row read back from the CSV has no trials to give: the cell runs its own
    kept = [r for r in rows if r["variant"] == "full"]
    (tmp_path / "envelope.csv").write_text(",".join(CSV_FIELDS) + "\n" + "".join(
        ",".join("" if r[k] is None else str(r[k]) for k in CSV_FIELDS) + "\n" for r in kept))
    again = SharingTrials()
    assert run_envelope(cells, again, tmp_path, resume=True, progress=False,
                        start_from={"no-regulator": "full", "no-stepping": "full"}) == rows
    assert all(c.known is None for c in again.calls)


def test_cells_started_from_others_run_on_parallel_workers(tmp_path):
    cells = make_cells(["full", "no-regulator"], "stand", 4, [0.0])
    rows = run_envelope(cells, stub_cell, tmp_path, workers=2, progress=False, start_from={"no-regulator": "full"})
    assert rows == [stub_cell(c) for c in cells]


def test_parallel_workers_write_every_cell_once(tmp_path, capsys):
    cells = make_cells(["full"], "stand", 4, [0.0])
    rows = run_envelope(cells, stub_cell, tmp_path, workers=2)
    assert [r["direction_deg"] for r in rows] == [0.0, 90.0, 180.0, 270.0]
    assert sorted(r["direction_deg"] for r in read_envelope_csv(tmp_path / "envelope.csv")) == \
        [0.0, 90.0, 180.0, 270.0]
    err = capsys.readouterr().err
    assert "4/4 cells" in err and "ETA" in err


def test_a_local_dask_cluster_evaluates_every_cell_and_rows_are_written_here(tmp_path):
    cells = make_cells(["full", "no-regulator"], "stand", 4, [0.0])
    rows = run_envelope(cells, stub_cell, tmp_path, workers=2, executor="dask", progress=False,
                        start_from={"no-regulator": "full"})
    assert rows == [stub_cell(c) for c in cells]
    assert len(read_envelope_csv(tmp_path / "envelope.csv")) == len(cells)
    # resumed on processes, nothing is evaluated again
    again = FailingAfter(0)
    assert run_envelope(cells, again, tmp_path, resume=True, workers=2, progress=False) == rows


def slow_cell_interrupting_the_command(cell: Cell) -> dict:
    """A 1.5 s cell; the first one, 0.5 s in (both workers' cells are under way by then, whatever the pool's
    start-up took), sends the command a Ctrl-C."""
    if cell.direction_deg == 0.0:
        time.sleep(0.5)
        os.kill(os.getppid(), signal.SIGINT)
        time.sleep(1.0)
    else:
        time.sleep(1.5)
    return stub_cell(cell)


def test_an_interrupt_finishes_and_writes_the_cells_under_way_then_stops(tmp_path, capsys):
    cells = make_cells(["full"], "stand", 8, [0.0])
    # Ctrl-C reaches the whole process group; the workers ignore it, the command finishes their cells.
    # Python's own handler turns it into KeyboardInterrupt, whatever an earlier test left installed (twice,
    # on a clean clone's first full run, the interrupt was lost: all 8 cells ran and nothing was raised).
    saved = signal.signal(signal.SIGINT, signal.default_int_handler)
    print(f"SIGINT handler before the test: {saved!r}", file=sys.stderr)
    try:
        with pytest.raises(KeyboardInterrupt):
            run_envelope(cells, slow_cell_interrupting_the_command, tmp_path, workers=2)
    finally:
        signal.signal(signal.SIGINT, saved)
    written = read_envelope_csv(tmp_path / "envelope.csv")
    assert sorted(r["direction_deg"] for r in written) == [0.0, 45.0]     # the two under way, nothing more
    assert "finishing the 2 cell(s) under way" in capsys.readouterr().err
    rows = run_envelope(cells, stub_cell, tmp_path, resume=True, workers=2, progress=False)
    assert rows == [stub_cell(c) for c in cells]


def test_executor_choices_are_checked(tmp_path):
    cells = make_cells(["full"], "stand", 2, [0.0])
    with pytest.raises(ValueError, match="unknown executor 'ray'"):
        run_envelope(cells, stub_cell, tmp_path, workers=2, executor="ray", progress=False)
    with pytest.raises(ValueError, match="--scheduler needs --executor dask"):
        run_envelope(cells, stub_cell, tmp_path, workers=2, scheduler="tcp://127.0.0.1:1", progress=False)


def test_envelope_cli_on_the_g1(tmp_path, capsys):
    # 4 standing trials (1.2, 0.6, 0.9, 1.05 m/s), the falls among them short: about 10 s
    assert main(["envelope", "--gait", "stand", "--variants", "full", "--directions", "1", "--tolerance", "0.2",
                 "--workers", "1", "--out", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    (row,) = out["rows"]
    assert row["variant"] == "full" and row["direction_deg"] == 0.0 and row["trials"] >= 3
    assert 0.6 <= row["dv_max_mps"] < 1.2              # forward, the steps catch more than the ankle's 0.33
    assert row["bound_dv0_mps"] == pytest.approx(0.33, abs=0.03)
    assert row["bound_dv0_mps"] < row["bound_dv1_mps"] < row["bound_dvN_mps"]
    assert row["fraction_of_bound_0"] == pytest.approx(row["dv_max_mps"] / row["bound_dv0_mps"], abs=1e-3)
    for name in ("envelope.csv", "summary.md", "polar_stand_full.png", "heatmap_stand.png"):
        assert (tmp_path / name).exists(), name
    assert "polar_stand_full.png" in (tmp_path / "summary.md").read_text()


def test_envelope_cli_rejects_a_variant_that_cannot_walk(tmp_path, capsys):
    assert main(["envelope", "--gait", "walk", "--variants", "full,pd", "--out", str(tmp_path)]) == 2
    assert "pd" in capsys.readouterr().err


def csv_part(row: dict) -> dict:
    return {k: row[k] for k in CSV_FIELDS}


def test_cells_of_one_group_share_the_run_up_to_the_push_with_the_same_rows(monkeypatch):
    from wbc_push import envelope
    from wbc_push.envelope import TrialCellEvaluator
    from wbc_push.sim.trial import TrialRun

    runs_to_push = []
    original = TrialRun.run_until_push
    monkeypatch.setattr(TrialRun, "run_until_push", lambda run: (runs_to_push.append(run), original(run))[1])
    monkeypatch.setattr(envelope, "_pre_push_runs", {})
    evaluate = TrialCellEvaluator(high=0.4, tolerance=0.4)   # one trial per cell: 0.4 m/s sideways
    left = evaluate(Cell("full", "stand", 0.0, 90.0))
    right = evaluate(Cell("full", "stand", 0.0, 270.0))
    assert len(runs_to_push) == 1                          # the second cell forked the first one's run
    monkeypatch.setattr(envelope, "_pre_push_runs", {})
    # as from a fresh run, to the CSV's rounding (a fresh and a forked run may differ in the last bits, which
    # the raw bounds and outcomes a row hands on to other cells keep)
    assert csv_part(evaluate(Cell("full", "stand", 0.0, 270.0))) == csv_part(right)
    assert len(runs_to_push) == 2
    assert left["direction_deg"] == 90.0 and right["direction_deg"] == 270.0 and right["trials"] == 1
    # a no-regulator cell of the same group forks the full controller's run too (nothing acted before the push)
    unregulated = evaluate(Cell("no-regulator", "stand", 0.0, 270.0))
    assert len(runs_to_push) == 2 and unregulated["variant"] == "no-regulator"
    assert unregulated["dv_max_mps"] == right["dv_max_mps"] == 0.4   # both take 0.4 m/s sideways


def test_a_walking_no_regulator_cell_takes_the_full_cells_trials_and_gets_the_same_row(monkeypatch):
    from wbc_push import envelope
    from wbc_push.envelope import TrialCellEvaluator

    monkeypatch.setattr(envelope, "_pre_push_runs", {})
    evaluate = TrialCellEvaluator(high=0.3, tolerance=0.3, steps=2)   # one trial per cell
    full = evaluate(Cell("full", "walk", 0.5, 0.0))
    known = full[KNOWN_KEY]
    assert [(seed, dv) for seed, dv, _ in known.outcomes] == [(0, 0.3)]   # walking, the regulator stays off
    own = evaluate(Cell("no-regulator", "walk", 0.5, 0.0, start_dv=full["dv_max_mps"]))
    taken = evaluate(Cell("no-regulator", "walk", 0.5, 0.0, start_dv=full["dv_max_mps"], known=known))
    assert own[REUSED_KEY] == 0 and taken[REUSED_KEY] == taken["trials"] >= 1
    assert csv_part(taken) == csv_part(own)
    # a standing push is regulated: its trial stands for no other variant
    standing = evaluate(Cell("full", "stand", 0.0, 0.0))
    assert standing[KNOWN_KEY].outcomes == ()


def test_a_cells_trials_start_at_its_yaw_and_the_evaluators_position(monkeypatch):
    from wbc_push import envelope
    from wbc_push.envelope import TrialCellEvaluator
    from wbc_push.sim.pose import StartPose
    from wbc_push.sim.trial import TrialRun

    runs_to_push = []
    original = TrialRun.run_until_push
    monkeypatch.setattr(TrialRun, "run_until_push", lambda run: (runs_to_push.append(run), original(run))[1])
    monkeypatch.setattr(envelope, "_pre_push_runs", {})
    evaluate = TrialCellEvaluator(high=0.4, tolerance=0.4, start_position=(1.0, 2.0))   # one trial per cell
    row = evaluate(Cell("pd", "stand", 0.0, 90.0, yaw_deg=60.0))
    assert row["yaw_deg"] == 60.0 and runs_to_push[0].sim.start == StartPose(60.0, 1.0, 2.0)
    evaluate(Cell("pd", "stand", 0.0, 90.0))            # another yaw: not the run stopped at the first one's push
    assert len(runs_to_push) == 2 and runs_to_push[1].sim.start == StartPose(0.0, 1.0, 2.0)
