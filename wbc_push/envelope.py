"""Push-recovery envelopes: the largest ΔV a controller recovers from, found by bisection.

An envelope sweep (`wbc-push envelope`) evaluates cells, each a (variant, gait, phase, direction, start yaw):
per seed a bisection on ΔV, the cell's dv_max the smallest over the seeds, beside the LIPM capturability
bounds ΔV_0, ΔV_1 and ΔV_N at the push. Directions are spaced by 360/N degrees starting at 0° (forward along
the robot's initial heading, which is the start yaw about world z); standing uses phase 0. The yaw is part of
a cell's key and of its CSV row, so a resumed sweep at another yaw runs its own cells beside the others.
A cell may start its search from a related cell's answer (`run_envelope`'s `start_from`: the CLI starts
no-regulator cells at the full controller's), on the bisection's own grid (`search_from`).
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from wbc_push.executors import EXECUTORS, RowFile, duration_text, eta_seconds, job_executor, run_jobs

if TYPE_CHECKING:
    from wbc_push.sim.trial import TrialRun

cell_executor = job_executor          # (the executors, the CSV and the job loop are wbc_push.executors's)
__all__ = ["EXECUTORS", "cell_executor"]


@dataclass(frozen=True)
class BisectionResult:
    threshold: float          # largest value seen to succeed
    first_failure: float      # smallest value seen to fail (or `high` if never tried / never failed)
    trials: int


def bisect_threshold(succeeds: Callable[[float], bool], low: float, high: float, tolerance: float,
                     max_trials: int = 30, high_fails: bool = False) -> BisectionResult:
    """Largest x in [low, high] with `succeeds(x)`, assuming success is monotone (true below, false above).

    `low` is assumed to succeed and is not tried; `high` is tried first (unless `high_fails` says it is
    already known to fail), so an envelope that reaches it is reported as `high` rather than silently capped.
    """
    if not low < high or tolerance <= 0:
        raise ValueError(f"need low < high and tolerance > 0, got {low}, {high}, {tolerance}")
    trials = 0
    if not high_fails:
        trials = 1
        if succeeds(high):
            return BisectionResult(high, high, trials)
    ok, bad = low, high
    while bad - ok > tolerance * (1.0 + 1e-9) and trials < max_trials:   # (an interval of exactly it is done)
        mid = 0.5 * (ok + bad)
        trials += 1
        if succeeds(mid):
            ok = mid
        else:
            bad = mid
    return BisectionResult(ok, bad, trials)


def search_from(succeeds: Callable[[float], bool], low: float, high: float, tolerance: float, start: float,
                start_fails: bool = False) -> BisectionResult:
    """`bisect_threshold`'s answer on [low, high], searched from a first guess `start`.

    The values a bisection can try lie on the grid x_j = low + j·δ, δ = (high − low) / 2^k, with k the
    halvings that bring the interval within `tolerance`. From the grid point nearest `start` this steps up
    while it succeeds (or down while it fails) by 1, 2, 4, ... grid points until the outcome flips, `high`
    succeeds or `low` (assumed to succeed) is reached, then bisects the bracket on the grid. With success
    monotone the answer is the bisection's, bit for bit: the largest grid point that succeeds (`high` if it
    does), with the next one up as the first failure. A start within a grid point of the threshold takes 2
    trials, where the bisection takes k + 1. `start_fails`: the grid point nearest `start` is known to fail
    and is not tried."""
    if not low < high or tolerance <= 0:
        raise ValueError(f"need low < high and tolerance > 0, got {low}, {high}, {tolerance}")
    halvings = 0
    while (high - low) / 2 ** halvings > tolerance * (1.0 + 1e-9):
        halvings += 1
    n = 2 ** halvings
    trials = 0

    def point(j: int) -> float:
        """x_j as the bisection computes it (the same midpoints, bit for bit)."""
        ok_x, bad_x, ok_j, bad_j = low, high, 0, n
        while ok_j != j and bad_j != j:
            mid_x, mid_j = 0.5 * (ok_x + bad_x), (ok_j + bad_j) // 2
            if j < mid_j:
                bad_x, bad_j = mid_x, mid_j
            else:
                ok_x, ok_j = mid_x, mid_j
        return ok_x if ok_j == j else bad_x

    def tried(j: int) -> bool:
        nonlocal trials
        trials += 1
        return succeeds(point(j))

    first = min(max(round((start - low) * n / (high - low)), 1), n)
    ok, bad, step = 0, first, 1
    if not start_fails and tried(first):
        ok = first
        while True:
            if ok == n:
                return BisectionResult(high, high, trials)
            j = min(ok + step, n)
            if not tried(j):
                bad = j
                break
            ok, step = j, 2 * step
    else:
        while bad - step > 0:
            if tried(bad - step):
                ok = bad - step
                break
            bad, step = bad - step, 2 * step
    while bad - ok > 1:
        mid = (ok + bad) // 2
        if tried(mid):
            ok = mid
        else:
            bad = mid
    return BisectionResult(point(ok), point(bad), trials)


def seeds_minimum_threshold(succeeds: Callable[[int, float], bool], seeds: Sequence[int], low: float, high: float,
                            tolerance: float, start: float | None = None) -> tuple[float, int]:
    """min over `seeds` of each seed's bisection threshold, with fewer trials than one bisection per seed.

    The first seed is bisected on [low, high] (searched from `start` when given: `search_from`). Every further
    seed is tried at the running minimum m: a seed that succeeds there has its own threshold at or above m
    (monotone success), so the minimum stands; one that fails is searched from m down on the same bisection
    grid (`search_from` with m known to fail: seeds differ by sensor noise only, so their thresholds are
    close). Every answer is a point of that one grid, so two cells' answers compare point by point. Returns
    (minimum, trials run).
    """
    minimum, trials = high, 0
    for i, seed in enumerate(seeds):
        if i == 0 and start is None:
            found = bisect_threshold(lambda x, s=seed: succeeds(s, x), low, high, tolerance)
        elif i == 0:
            found = search_from(lambda x, s=seed: succeeds(s, x), low, high, tolerance, start)
        else:
            if minimum <= low:
                break
            trials += 1
            if succeeds(seed, minimum):
                continue
            found = search_from(lambda x, s=seed: succeeds(s, x), low, high, tolerance, minimum, start_fails=True)
        minimum, trials = min(minimum, found.threshold), trials + found.trials
    return minimum, trials


# --- envelope sweeps: cells, their evaluation and the CSV ---------------------------------------------------

CSV_NAME = "envelope.csv"
CSV_FIELDS = ("variant", "gait", "phase", "direction_deg", "yaw_deg", "dv_max_mps", "bound_dv0_mps",
              "bound_dv1_mps", "bound_dvN_mps", "fraction_of_bound_0", "fraction_of_bound_1", "fraction_of_bound_N",
              "trials")
# the header before the start yaw was a column: its rows are read as yaw 0 (every trial then started facing +x)
_CSV_FIELDS_WITHOUT_YAW = tuple(k for k in CSV_FIELDS if k != "yaw_deg")
BOUND_KEYS = ("bound_dv0_mps", "bound_dv1_mps", "bound_dvN_mps")
FRACTION_KEYS = ("fraction_of_bound_0", "fraction_of_bound_1", "fraction_of_bound_N")
_FLOAT_FIELDS = ("phase", "direction_deg", "yaw_deg", "dv_max_mps", *BOUND_KEYS, *FRACTION_KEYS)
# a row's keys beside the CSV's, from the evaluator to `run_envelope` (never written, dropped from its rows)
KNOWN_KEY = "_known_trials"      # KnownTrials for the cells that start from this one
REUSED_KEY = "_reused_trials"    # how many of the row's trials were known ones, not run


@dataclass(frozen=True)
class KnownTrials:
    """Trials a cell need not run: the outcomes (seed, ΔV, recovered) of another variant's trials that computed
    exactly what this cell's variant computes (`SAME_UNTIL_DIFFERENT`: a full controller whose regulator never
    acted is a no-regulator one, tick for tick), and that cell's capturability bounds (the same state at the
    push)."""

    outcomes: tuple[tuple[int, float, bool], ...]
    bounds: tuple[tuple[str, float | None], ...]

    def outcome(self, seed: int, dv: float) -> bool | None:
        for s, x, ok in self.outcomes:
            if s == seed and x == dv:
                return ok
        return None


@dataclass(frozen=True)
class Cell:
    """One point of an envelope: a controller variant, a gait, a stride phase (walking), a push direction
    (relative to the robot's initial heading) and the robot's start yaw; `start_dv`, when set, is where its ΔV
    search starts (`search_from`), not part of what the cell is."""

    variant: str
    gait: str
    phase: float
    direction_deg: float
    yaw_deg: float = 0.0
    start_dv: float | None = field(default=None, compare=False)
    known: KnownTrials | None = field(default=None, compare=False)

    @property
    def key(self) -> tuple[str, str, float, float, float]:
        return cell_key(self.variant, self.gait, self.phase, self.direction_deg, self.yaw_deg)


def cell_key(variant: str, gait: str, phase: float, direction_deg: float,
             yaw_deg: float = 0.0) -> tuple[str, str, float, float, float]:
    return variant, gait, round(float(phase), 6), round(float(direction_deg), 6), round(float(yaw_deg), 6)


def row_key(row: Mapping) -> tuple[str, str, float, float, float]:
    """The key of the cell a CSV row (or an evaluated row) belongs to."""
    return cell_key(row["variant"], row["gait"], row["phase"], row["direction_deg"], row.get("yaw_deg") or 0.0)


def directions(n: int) -> list[float]:
    """N push directions evenly spaced by 360/N degrees, starting at 0° (forward along the initial heading):
    2 -> [0, 180]."""
    if n < 1:
        raise ValueError(f"need at least one direction, got {n}")
    return [360.0 * i / n for i in range(n)]


def make_cells(variants: Sequence[str], gait: str, n_directions: int, phases: Sequence[float],
               yaw_deg: float = 0.0) -> list[Cell]:
    """The cells of a sweep in report order: variant, then phase, then direction, all with the robot starting
    at heading `yaw_deg`. Standing uses phase 0 only."""
    use_phases = [float(p) for p in phases] if gait == "walk" else [0.0]
    for p in use_phases:
        if not 0.0 <= p < 1.0:
            raise ValueError(f"push phase must be in [0, 1), got {p}")
    return [Cell(v, gait, p, d, float(yaw_deg)) for v in variants for p in use_phases for d in directions(n_directions)]


def _fraction(dv_max: float, bound: float | None) -> float | None:
    # A bound of 0 (or none at all) means the COG had already left the support polygon, along the push, when
    # the push began: standing, the robot was falling without any push (pd); walking, the COG is past the
    # stance foot, as it is in single support. The fraction is then undefined, not zero.
    if bound is None or not bound > 0.0:
        return None
    return round(dv_max / bound, 4)


def envelope_row(cell: Cell, dv_max: float, bounds: Mapping[str, float | None], trials: int) -> dict:
    """A CSV row (as Python values; None = empty) from a cell's threshold and capturability bounds."""
    row: dict[str, object] = {"variant": cell.variant, "gait": cell.gait, "phase": cell.phase,
                              "direction_deg": cell.direction_deg, "yaw_deg": cell.yaw_deg,
                              "dv_max_mps": round(dv_max, 4)}
    for key, fraction_key in zip(BOUND_KEYS, FRACTION_KEYS, strict=True):
        bound = bounds.get(key)
        row[key] = None if bound is None else round(float(bound), 4)
        row[fraction_key] = _fraction(dv_max, None if bound is None else float(bound))
    row["trials"] = int(trials)
    return row


@dataclass(frozen=True)
class TrialCellEvaluator:
    """Evaluates a cell in MuJoCo: the smallest over the seeds of the largest ΔV in [0, high] recovered from
    (`seeds_minimum_threshold`: bisection per seed, conservative). The bounds come from the cell's first
    trial: they depend on the state when the push starts, not on ΔV. Picklable, so that worker processes
    can run it. The robot starts at the cell's yaw and at `start_position` (world x, y).

    Per seed the trial runs once up to the push; every ΔV tried then finishes a forked copy of that state
    (`TrialRun.finish_forked`), and stops at its recovery verdict (DESIGN's 5 s window). Seeds differ only
    through the sensor noise (`noise`): without it every seed is the same trial. Up to the push a trial does
    not depend on the push's direction, so a process keeps its runs stopped at the push (`PRE_PUSH_CACHE`
    of them, the most recent groups) for the next cell of the same variant, gait and phase: cells come in
    that order, and a forked copy leaves the run it was forked from untouched. A no-regulator cell forks the
    full controller's run (`SAME_UNTIL_DIFFERENT`: until its regulator first acts, the full controller
    computes what the no-regulator one does), made into a no-regulator one in the copy. So a full cell's trial
    in which the regulator never acted is that no-regulator trial: the full row hands such trials on
    (`KNOWN_KEY`), and the no-regulator cell that starts from it (`Cell.known`) takes their outcomes."""

    robot: str = "g1"
    tasks: str = "default"
    body: str = "pelvis"
    push_duration: float = 0.1
    seeds: tuple[int, ...] = (0,)
    tolerance: float = 0.02
    high: float = 1.2
    steps: int = 6
    noise: bool = False
    start_position: tuple[float, float] = (0.0, 0.0)

    def __call__(self, cell: Cell) -> dict:
        from wbc_push.sim.trial import PushRequest, TrialRun, TrialSpec
        from wbc_push.variants import SAME_UNTIL_DIFFERENT, can_switch

        robot, tasks = _load(self.robot, self.tasks)
        bounds: dict[str, float | None] = {}

        def pre_push_run(variant: str, seed: int) -> TrialRun:
            key = (self, variant, cell.gait, cell.phase, cell.yaw_deg, seed)
            run = _pre_push_runs.pop(key, None)
            if run is None:
                spec = TrialSpec(robot=self.robot, tasks=self.tasks, variant=variant, gait=cell.gait,
                                 push=PushRequest(self.body, 0.0, 0.0, self.push_duration),
                                 seed=seed, phase=cell.phase, steps=self.steps, noise=self.noise,
                                 yaw_deg=cell.yaw_deg, start_position=self.start_position)
                run = TrialRun(spec, robot, tasks, metrics=False, stop_when_decided=True)
                run.run_until_push()
            _pre_push_runs[key] = run          # (re)inserted last: the most recently used
            while len(_pre_push_runs) > PRE_PUSH_CACHE:
                del _pre_push_runs[next(iter(_pre_push_runs))]
            return run

        shares = cell.variant in SAME_UNTIL_DIFFERENT.values()   # its unregulated trials stand for another's
        same_trials: list[tuple[int, float, bool]] = []
        reused = 0

        def recovered(seed: int, dv: float) -> bool:
            nonlocal reused
            known = cell.known.outcome(seed, dv) if cell.known is not None else None
            if known is not None:
                reused += 1
                if not bounds:
                    bounds.update(dict(cell.known.bounds))
                return known
            same = SAME_UNTIL_DIFFERENT.get(cell.variant)
            run = pre_push_run(same, seed) if same is not None else None
            if run is None or not can_switch(run.controller, cell.variant):
                run = pre_push_run(cell.variant, seed)
            result = run.finish_forked(PushRequest(self.body, cell.direction_deg, dv, self.push_duration),
                                       cell.variant)
            if not bounds:
                # a robot that fell before the push began has no bounds at all: same as a bound of 0
                bounds.update({k: result.metrics.get(k) for k in BOUND_KEYS})
            if shares and result.metrics.get("regulated_ticks") == 0:
                same_trials.append((seed, dv, bool(result.recovered)))
            return result.recovered

        dv_max, trials = seeds_minimum_threshold(recovered, self.seeds, 0.0, self.high, self.tolerance,
                                                 cell.start_dv)
        row = envelope_row(cell, dv_max, bounds, trials)
        row[REUSED_KEY] = reused
        if shares:
            row[KNOWN_KEY] = KnownTrials(tuple(same_trials), tuple((k, bounds.get(k)) for k in BOUND_KEYS))
        return row


PRE_PUSH_CACHE = 12          # trial runs kept stopped at their push, per process (4 groups of 3 seeds)
_pre_push_runs: dict[tuple, TrialRun] = {}   # (evaluator, variant, gait, phase, yaw, seed) -> run


@functools.cache
def _load(robot: str, tasks: str):
    from wbc_push.robot import load_robot
    from wbc_push.taskfile import load_tasks

    return load_robot(robot), load_tasks(tasks)


def _format(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _parse(row: Mapping[str, str]) -> dict:
    out: dict[str, object] = {}
    for key in CSV_FIELDS:
        text = (row.get(key) or "").strip()
        if key == "yaw_deg" and not text:
            out[key] = 0.0       # a row from before the yaw was a column: its robot started facing +x
        elif key in _FLOAT_FIELDS:
            out[key] = float(text) if text else None
        elif key == "trials":
            out[key] = int(text)
        else:
            out[key] = text
    return out


def read_envelope_csv(path: str | Path) -> list[dict]:
    """The complete rows of an envelope CSV. A row is complete when its line ends: a last line without its
    newline was cut short by a kill in the middle of a write and is dropped (so is any row that does not parse)."""
    rows = []
    for raw in RowFile(path, CSV_FIELDS, (_CSV_FIELDS_WITHOUT_YAW,)).read():
        try:
            rows.append(_parse(raw))
        except (TypeError, ValueError):
            continue
    return rows


def _progress(done: int, total: int, row: Mapping, started: float, evaluated: int, remaining: int,
              parallel: int = 1) -> str:
    elapsed = time.monotonic() - started
    eta = eta_seconds(elapsed, evaluated, remaining, parallel)
    phase = f" phase {row['phase']:.2f}" if row["gait"] == "walk" else ""
    fraction = row["fraction_of_bound_N"]
    return (f"envelope: {done}/{total} cells  {row['variant']} {row['gait']}{phase} {row['direction_deg']:.1f}°: "
            f"dv_max {row['dv_max_mps']:.3f} m/s, fraction of bound N "
            f"{'—' if fraction is None else f'{fraction:.2f}'}  elapsed {duration_text(elapsed)}  "
            f"ETA {duration_text(eta)}")


def run_envelope(cells: Sequence[Cell], evaluate_cell: Callable[[Cell], dict], out_dir: str | Path,
                 resume: bool = False, workers: int = 1, progress: TextIO | bool = True,
                 executor: str = "process", scheduler: str | None = None,
                 start_from: Mapping[str, str] | None = None) -> list[dict]:
    """Evaluate `cells` with `evaluate_cell` and write `out_dir/envelope.csv`, one row appended and flushed as
    each cell finishes (an interrupted run loses nothing). With `resume`, cells already in the CSV are kept and
    skipped; without it the CSV starts afresh. `workers` > 1 evaluates cells in that many processes, and
    `executor` = "dask" on a Dask distributed cluster (`scheduler`'s, else a local one; see `cell_executor`);
    `evaluate_cell` must then be picklable. Rows are always written here, in the calling process. A progress
    line per finished cell goes to `progress` (True: stderr, False: none). `start_from` maps a variant to
    another whose row for the same (gait, phase, direction) starts its ΔV search (`Cell.start_dv`): such a cell
    waits for that row, from this run or a resumed one, so its search does not depend on which worker is
    faster. Returns the rows of `cells`, in their order."""
    stream: TextIO | None = sys.stderr if progress is True else (progress or None)
    for variant, source in (start_from or {}).items():
        if source in (start_from or {}):
            raise ValueError(f"start_from: {variant} starts from {source}, which starts from another variant "
                             "itself; a start's variant must be searched on its own")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / CSV_NAME
    wanted = {c.key for c in cells}
    kept = read_envelope_csv(path) if resume else []
    done = {row_key(r): r for r in kept}
    todo = [c for c in cells if c.key not in done]
    total = len(cells)
    n_done = sum(1 for k in done if k in wanted)
    if stream is not None and n_done:
        print(f"envelope: resuming, {n_done}/{total} cells already in {path}", file=stream, flush=True)
    started = time.monotonic()
    evaluated = reused = 0
    known_trials: dict[tuple, KnownTrials] = {}
    parallel = max(1, min(workers, len(todo)))
    # rewrite what is kept (atomically), so that a row cut short by an interruption does not corrupt the next append
    with RowFile(path, CSV_FIELDS) as rows_file:
        rows_file.start([_format(row[k]) for k in CSV_FIELDS] for row in kept)
        waiting: dict[tuple, list[Cell]] = {}
        ready: list[Cell] = []
        for cell in todo:
            source = _start_source(cell, start_from, wanted)
            if source is None or source in done:
                ready.append(_with_start(cell, source, done, known_trials))
            else:
                waiting.setdefault(source, []).append(cell)

        def record(row: dict) -> list[Cell]:
            """Write a finished cell's row; the cells that waited for it are released."""
            nonlocal n_done, evaluated, reused
            key = row_key(row)
            known = row.pop(KNOWN_KEY, None)
            if known is not None:
                known_trials[key] = known
            reused += row.pop(REUSED_KEY, 0)
            rows_file.append([_format(row[k]) for k in CSV_FIELDS])
            done[key] = row
            n_done += 1
            evaluated += 1
            if stream is not None:
                print(_progress(n_done, total, row, started, evaluated, len(todo) - evaluated, parallel),
                      file=stream, flush=True)
            return [_with_start(c, key, done, known_trials) for c in waiting.pop(key, [])]

        run_jobs(ready, evaluate_cell, record, parallel, executor, scheduler, stream, "envelope", "cell")
    if stream is not None and reused:
        print(f"envelope: {reused} trials not run: the same trial of the cell its search started from (its "
              "regulator never acted)", file=stream, flush=True)
    return [done[c.key] for c in cells]


def _start_source(cell: Cell, start_from: Mapping[str, str] | None, wanted: set[tuple]) -> tuple | None:
    """The key of the cell whose row starts `cell`'s search, if that cell is part of the sweep."""
    variant = (start_from or {}).get(cell.variant)
    if variant is None:
        return None
    key = cell_key(variant, cell.gait, cell.phase, cell.direction_deg, cell.yaw_deg)
    return key if key in wanted else None


def _with_start(cell: Cell, source: tuple | None, done: Mapping[tuple, dict],
                known_trials: Mapping[tuple, KnownTrials]) -> Cell:
    """`cell` starting from its source's row: the search from its dv_max, and the source's trials that stand
    for this cell's variant (only a cell evaluated in this run has them; a row read back by `--resume` not)."""
    if source is None:
        return cell
    from wbc_push.variants import SAME_UNTIL_DIFFERENT

    known = known_trials.get(source)
    if known is not None and SAME_UNTIL_DIFFERENT.get(cell.variant) != source[0]:
        known = None
    return replace(cell, start_dv=float(done[source]["dv_max_mps"]), known=known)
