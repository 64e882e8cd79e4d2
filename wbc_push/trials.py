"""Randomised sim-to-real trials (`wbc-push trials`): N trials, each a robot drawn from a reality profile and
a push drawn beside it, all from the trial's seed, one CSV row per trial.

Trial i has the seed `first_seed + i`. From it (`wbc_push.sim.reality.draw.streams`) come the reality's
parameters, the per-sample noise, and the push: a direction from `directions`, a stride phase from `phases`
(walking; standing uses 0) and a ΔV, each uniformly from its list. ΔV is a fraction (from `dv_fractions`) of
the nominal envelope's dv_max for that direction (and phase) — the full controller's, without reality — or an
absolute value from `dv_values`. A row holds the trial seed, the push, the outcome (`recovered`, `fell`,
`fall_time_s`, ...) and every drawn parameter (`RealityParams.columns`, written exactly: `repr`), so that
`replay_command(row)` runs the same trial again: `wbc-push push ... --profile P --trial-seed N`.

The rows go to `OUT/trials.csv` as trials finish (`wbc_push.executors.RowFile`: `--resume` after a kill keeps
the complete rows and runs only the trials missing); the workers are `wbc_push.executors`'s, as the envelope's.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from wbc_push.executors import RowFile, duration_text, eta_seconds, run_jobs
from wbc_push.output import atomic_write_text, json_text

CSV_NAME = "trials.csv"
PLAN_NAME = "trials-plan.json"   # what the rows were drawn with: a resume must draw the same way
BASE_FIELDS = ("trial_seed", "gait", "variant", "direction_deg", "phase", "dv_fraction", "dv_mps", "recovered",
               "fell", "fall_time_s", "final_com_speed_mps", "steps_taken", "qp_failures", "stale_inputs")


@dataclass(frozen=True)
class DrawnPush:
    """One trial's push, drawn from its seed."""

    trial_seed: int
    direction_deg: float
    phase: float
    dv_fraction: float | None    # None: an absolute ΔV
    dv_mps: float


@dataclass(frozen=True)
class TrialsPlan:
    """What every trial of a run shares, and the lists its push is drawn from."""

    robot: str = "g1"
    tasks: str = "default"
    profile: str = "sim2real"
    variant: str = "full"
    gait: str = "stand"
    n: int = 500
    first_seed: int = 0
    directions: tuple[float, ...] = (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0)
    phases: tuple[float, ...] = (0.0,)
    dv_fractions: tuple[float, ...] = ()
    dv_values: tuple[float, ...] = ()
    nominal_dv_max: tuple[tuple[float, float, float], ...] = ()    # (phase, direction, dv_max) of the envelope
    body: str = "pelvis"
    push_duration: float = 0.1
    steps: int = 6
    without: tuple[str, ...] = ()        # reality tables switched off (drawn, then neutral: the same other draws)

    @property
    def seeds(self) -> list[int]:
        return list(range(self.first_seed, self.first_seed + self.n))

    def dv_max(self, phase: float, direction_deg: float) -> float:
        for p, d, dv in self.nominal_dv_max:
            if math.isclose(p, phase, abs_tol=1e-6) and math.isclose(d % 360.0, direction_deg % 360.0, abs_tol=1e-6):
                return dv
        raise ValueError(f"the nominal envelope has no full {self.gait} cell at phase {phase:g}, direction "
                         f"{direction_deg:g}°")


def nominal_envelope(path: str | Path, gait: str, variant: str = "full") -> tuple[tuple[float, float, float], ...]:
    """The (phase, direction, dv_max) of every `variant` `gait` cell at start yaw 0 of an envelope CSV."""
    from wbc_push.envelope import read_envelope_csv

    rows = read_envelope_csv(path)
    cells = tuple((float(r["phase"]), float(r["direction_deg"]), float(r["dv_max_mps"])) for r in rows
                  if r["variant"] == variant and r["gait"] == gait and not r["yaw_deg"])
    if not cells:
        raise ValueError(f"{path}: no {variant} {gait} rows at yaw 0 (an envelope CSV of `wbc-push envelope`)")
    return cells


def draw_push(plan: TrialsPlan, trial_seed: int) -> DrawnPush:
    """The push of trial `trial_seed`: direction, phase and ΔV, each uniformly from the plan's lists, from the
    seed's push stream (the same push whatever else is drawn)."""
    from wbc_push.sim.reality.draw import PUSH_STREAM, streams

    rng = streams(trial_seed)[PUSH_STREAM]
    direction = plan.directions[int(rng.integers(len(plan.directions)))]
    phase = plan.phases[int(rng.integers(len(plan.phases)))] if plan.gait == "walk" else 0.0
    if plan.dv_values:
        return DrawnPush(trial_seed, direction, phase, None, plan.dv_values[int(rng.integers(len(plan.dv_values)))])
    fraction = plan.dv_fractions[int(rng.integers(len(plan.dv_fractions)))]
    return DrawnPush(trial_seed, direction, phase, fraction, fraction * plan.dv_max(phase, direction))


@functools.cache
def _load(robot: str, tasks: str):
    from wbc_push.robot import load_robot
    from wbc_push.taskfile import load_tasks

    return load_robot(robot), load_tasks(tasks)


def reality_columns(plan: TrialsPlan) -> tuple[str, ...]:
    """The names of the drawn parameters every row of `plan` holds (the same for every seed)."""
    from wbc_push.sim.reality import draw_reality, load_profile
    from wbc_push.sim.reality.mismatch import massive_links
    from wbc_push.sim.world import build_world

    robot, tasks = _load(plan.robot, plan.tasks)
    model, _ = build_world(robot, tasks.sim, ankle_ft=robot.has_ankle_ft)
    params = draw_reality(load_profile(plan.profile).without(plan.without), 0, robot.joint_names,
                          massive_links(model), tasks.sim.floor_friction)
    return tuple(params.columns())


def csv_fields(plan: TrialsPlan) -> tuple[str, ...]:
    return (*BASE_FIELDS, *reality_columns(plan))


def csv_cell(value: object) -> str:
    """A CSV cell: floats as `repr` (they read back bit for bit), None as empty."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _rounded(value: float | None) -> float | None:
    """A measured float to 6 significant digits: what a replay must reproduce (the solver's last bits vary
    from run to run, see `TrialRun.finish_forked`)."""
    return None if value is None else float(f"{value:.6g}")


@dataclass(frozen=True)
class TrialEvaluator:
    """Runs one trial of `plan` (picklable, for worker processes) and returns its row (Python values)."""

    plan: TrialsPlan

    def spec(self, push: DrawnPush):
        from wbc_push.sim.trial import PushRequest, TrialSpec

        p = self.plan
        return TrialSpec(robot=p.robot, tasks=p.tasks, variant=p.variant, gait=p.gait,
                         push=PushRequest(p.body, push.direction_deg, push.dv_mps, p.push_duration),
                         phase=push.phase, steps=p.steps, reality=p.profile, trial_seed=push.trial_seed,
                         reality_off=p.without)

    def __call__(self, trial_seed: int) -> dict:
        from wbc_push.sim.trial import TrialRun

        push = draw_push(self.plan, trial_seed)
        robot, tasks = _load(self.plan.robot, self.plan.tasks)
        run = TrialRun(self.spec(push), robot, tasks, metrics=False)
        result = run.finish()
        row: dict[str, object] = {
            "trial_seed": trial_seed, "gait": self.plan.gait, "variant": self.plan.variant,
            "direction_deg": push.direction_deg, "phase": push.phase, "dv_fraction": push.dv_fraction,
            "dv_mps": push.dv_mps, "recovered": bool(result.recovered), "fell": bool(result.fell),
            "fall_time_s": _rounded(result.fall_time), "final_com_speed_mps": _rounded(result.final_com_speed_mps),
            "steps_taken": result.metrics.get("steps_taken"), "qp_failures": result.qp_failures,
            "stale_inputs": run.controller.stats.stale_inputs,     # samples it rejected (dropped, repeated)
        }
        row.update(run.sim.reality_params.columns())
        return row


def replay_command(row: Mapping[str, str], plan: TrialsPlan, log: str | None = None) -> str:
    """The `wbc-push push` command line that runs the trial of `row` again (with its log, when `log` names a
    file)."""
    p = plan
    argv = ["wbc-push", "push", "--robot", p.robot, "--tasks", p.tasks, "--variant", p.variant, "--gait", p.gait,
            "--body", p.body, "--direction", str(row["direction_deg"]), "--dv", str(row["dv_mps"]),
            "--push-duration", repr(p.push_duration), "--profile", p.profile, "--trial-seed", str(row["trial_seed"])]
    if p.gait == "walk":
        argv += ["--phase", str(row["phase"]), "--steps", str(p.steps)]
    if p.without:
        argv += ["--without", ",".join(p.without)]
    if log is not None:
        argv += ["--log", log]
    return shlex.join(argv)


def read_trials_csv(path: str | Path, fields: Sequence[str] | None = None) -> list[dict[str, str]]:
    """The complete rows of a trials CSV, as strings; with `fields`, its header must be exactly that."""
    path = Path(path)
    if fields is None:
        if not path.exists():
            return []
        with path.open(newline="") as f:
            header = f.readline().rstrip("\r\n").split(",")
        fields = header
    return RowFile(path, fields).read()


def _progress(done: int, total: int, row: Mapping, recovered: int, started: float, evaluated: int,
              remaining: int, parallel: int) -> str:
    elapsed = time.monotonic() - started
    eta = eta_seconds(elapsed, evaluated, remaining, parallel)
    fraction = row["dv_fraction"]
    share = "" if fraction is None else f" ({fraction:.2f} of dv_max)"
    phase = f" phase {row['phase']:.2f}" if row["gait"] == "walk" else ""
    verdict = "recovered" if row["recovered"] else "FELL" if row["fell"] else "not recovered"
    return (f"trials: {done}/{total}  seed {row['trial_seed']} {row['gait']}{phase} {row['direction_deg']:.0f}° "
            f"dv {row['dv_mps']:.3f} m/s{share}: {verdict}  recovered {recovered}/{done}  "
            f"elapsed {duration_text(elapsed)}  ETA {duration_text(eta)}")


def plan_record(plan: TrialsPlan) -> dict:
    """What decides a seed's trial (everything but how many trials there are), with the SHA-256 of the
    profile's text: a profile edited between a run and its resume draws other trials from the same seeds."""
    import hashlib

    from wbc_push.config import resolve_data_file

    record = dataclasses.asdict(plan)
    for key in ("n", "first_seed"):
        record.pop(key)
    record["profile_sha256"] = hashlib.sha256(resolve_data_file("reality", plan.profile).read_bytes()).hexdigest()
    return json.loads(json.dumps(record))       # tuples as lists, as the file holds them


def check_plan(path: Path, plan: TrialsPlan) -> None:
    """Raise a ValueError naming the first setting in which `plan` differs from the one at `path`."""
    if not path.exists():
        return
    old, new = json.loads(path.read_text()), plan_record(plan)
    for key in new:
        if old.get(key) != new[key]:
            raise ValueError(f"{path}: the trials there were drawn with {key} = {old.get(key)!r}, not "
                             f"{new[key]!r}; resume with the same options or use another --out")


def run_trials(plan: TrialsPlan, out_dir: str | Path, resume: bool = False, workers: int = 1,
               executor: str = "process", scheduler: str | None = None, progress: TextIO | bool = True,
               evaluate=None) -> list[dict[str, str]]:
    """Run the trials of `plan` into `out_dir/trials.csv` (see the module docstring): with `resume`, the
    complete rows already there are kept and their seeds skipped. Returns every row, sorted by seed, as
    strings (as the CSV holds them). `evaluate` replaces `TrialEvaluator(plan)` (tests)."""
    stream: TextIO | None = sys.stderr if progress is True else (progress or None)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / CSV_NAME
    if resume:
        check_plan(out_dir / PLAN_NAME, plan)
    atomic_write_text(out_dir / PLAN_NAME, json_text(plan_record(plan)) + "\n")
    fields = csv_fields(plan)
    rows_file = RowFile(path, fields)
    wanted = set(plan.seeds)
    kept = rows_file.read() if resume else []
    done = {int(r["trial_seed"]): r for r in kept}
    todo = [s for s in plan.seeds if s not in done]
    total = len(plan.seeds)
    recovered = sum(1 for s, r in done.items() if s in wanted and r["recovered"] == "1")
    n_done = sum(1 for s in done if s in wanted)
    if stream is not None and n_done:
        print(f"trials: resuming, {n_done}/{total} trials already in {path}", file=stream, flush=True)
    started = time.monotonic()
    evaluated = 0
    parallel = max(1, min(workers, len(todo)))
    evaluate = evaluate if evaluate is not None else TrialEvaluator(plan)
    with rows_file:
        rows_file.start([r[k] for k in fields] for r in kept)

        def record(row: dict) -> list:
            nonlocal n_done, evaluated, recovered
            text = {k: csv_cell(row.get(k)) for k in fields}
            rows_file.append([text[k] for k in fields])
            done[int(row["trial_seed"])] = text
            n_done += 1
            evaluated += 1
            recovered += bool(row["recovered"])
            if stream is not None:
                print(_progress(n_done, total, row, recovered, started, evaluated, len(todo) - evaluated, parallel),
                      file=stream, flush=True)
            return []

        run_jobs(todo, evaluate, record, parallel, executor, scheduler, stream, "trials", "trial")
    return [done[s] for s in plan.seeds]
