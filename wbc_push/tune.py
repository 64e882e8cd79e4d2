"""Task-weight tuning (`wbc-push tune`): an optuna study over task-file keys, each candidate scored on a fixed
batch of randomised sim-to-real pushes (`wbc_push.trials`), resumable after a kill.

- **Search space** (`wbc_push/tasks/spaces/<name>.toml`, or a path; `load_space`): `[params]` maps dotted
  task-file keys to a range (`low`, `high`), a scale (`log`), a type (`type = "float"|"int"`) and, for a key
  whose value is an array (`kp = [40, 40, 60]`), `scale = true`: the sampled number multiplies the base's
  value. `[batch]` says what every candidate is scored on. Every range is checked against the base task file
  (the key exists and is a number, the range is not empty, both ends load with `load_tasks`), with errors
  that name the space file, the key and what is allowed (`ConfigError`).
- **Common random numbers**: trial i of the batch has the seed `first_seed + i`, its gait
  `gaits[i % len(gaits)]`, its push and its reality drawn from that seed (`wbc_push.trials.draw_push`): every
  candidate meets the same robots and the same pushes, so two candidates' difference is theirs, not the draw's.
- **Objective** (one value, maximised): with k of the B pushes recovered and ē the mean COG excursion
  (largest horizontal distance of the true COG from where it was when the push began) over the recovered ones,

      score = (k − τ) / B,   τ = ē / (ē + E_REF) ∈ [0, 1),   E_REF = 0.1 m

  so one more recovered push always wins, and among candidates recovering as many, the smaller excursion
  wins (τ is 0 with nothing recovered). `multi`: two values, the success rate k/B (maximised) and the mean
  angular-momentum decay time or the mean ZMP excursion over the recovered trials (minimised): the Pareto front.
- **Pruning** (`BoundPruner`): after each finished push of its batch a candidate reports the best score it
  can still reach, (k + B − s)/B after s pushes of which k recovered (every remaining push recovered, with no
  excursion); it is stopped when that is below the best score completed so far: it can no longer beat it.
  (Optuna does not prune multi-objective studies; `multi` runs every batch whole.)
- **Resuming**: the study lives in optuna storage (an RDB URL such as ``sqlite:///out/tune/studies.db``, or
  ``journal:PATH``, a journal file). Rerunning the same command continues it: finished candidates are kept,
  and the candidate a kill interrupted (left RUNNING in storage) is recorded FAIL and queued again with the
  same parameters, once; a candidate whose trial raised is handled the same way. `--trials N` is the number
  of candidates the study ends with, counted over every run (a retry is the same candidate). A new study's
  first candidate is the base task file itself (every scaled key at 1), where the space's ranges hold it.
- **Output**: `OUT/tasks/tuned/<study>.toml` (it `extends` the base and holds only the tuned keys: it loads
  with `load_tasks`), every candidate's file (`OUT/<study>/candidates/<number>.toml`, which replays a batch
  trial with `wbc-push push --tasks ... --profile ... --trial-seed N`), every batch trial's row
  (`OUT/<study>/trials.csv`), and the report (`wbc_push.analysis.tune_report`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import functools
import hashlib
import json
import math
import os
import shlex
import sys
import tempfile
import time
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from wbc_push.config import ConfigError, Section, check_known_keys, data_dir, is_file, load_toml, resolve_data_file
from wbc_push.executors import RowFile, duration_text, eta_seconds, run_jobs
from wbc_push.extras import require
from wbc_push.output import atomic_write_text

SPACES = "spaces"                 # wbc_push/tasks/spaces/<name>.toml
E_REF = 0.1                       # m: the excursion at which the tie-break term τ is 1/2
SECOND_OBJECTIVES = ("am-decay", "zmp-excursion")
STUDY_ATTR = "wbc_push"           # the study's user attribute holding what its candidates are scored on
RETRY_OF = "retry_of"             # a retried candidate's user attribute: the number of the trial it repeats
GAITS = ("stand", "walk")
ROW_FIELDS = ("candidate", "index", "trial_seed", "gait", "direction_deg", "phase", "dv_fraction", "dv_mps",
              "recovered", "fell", "cog_excursion_m", "am_decay_s", "zmp_excursion_m", "cpu_s", "error")


# --- the search space ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Param:
    """One tuned key: the sampled number is the key's value, or (`scale`) a factor on the base's value."""

    key: str                      # dotted task-file key, e.g. "wbc.com.weight"
    low: float
    high: float
    log: bool = False
    integer: bool = False
    scale: bool = False
    base: Any = None              # the base task file's value (a number, or a list for an array key)

    def value(self, sample: float) -> Any:
        """The task-file value for a sampled number (floats to 6 significant digits: the file is what runs)."""
        if self.scale:
            if isinstance(self.base, list):
                return [_digits(float(v) * sample) for v in self.base]
            return _digits(float(self.base) * sample)
        return int(sample) if self.integer else _digits(float(sample))


def _digits(value: float) -> float:
    return float(f"{value:.6g}")


@dataclass(frozen=True)
class Batch:
    """What every candidate is scored on (the space file's `[batch]`)."""

    gaits: tuple[str, ...] = ("stand",)
    size: int = 16
    first_seed: int = 1_000_000
    directions: tuple[float, ...] = (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0)
    phases: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75)
    dv_fractions: tuple[float, ...] = ()
    dv_values: tuple[float, ...] = ()
    push_duration: float = 0.1
    steps: int = 6
    body: str = "pelvis"
    stratified: bool = False     # trial i's direction (and walking phase) by i, not drawn: every one in turn

    def seeds(self, size: int | None = None) -> list[int]:
        return list(range(self.first_seed, self.first_seed + (self.size if size is None else size)))

    def gait(self, index: int) -> str:
        return self.gaits[index % len(self.gaits)]

    def cell(self, index: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The directions and phases trial `index` draws from: all of them, or, `stratified`, one of each. Of
        the trials of one gait (every len(gaits)-th), the k-th has direction k mod D and phase (k div D) mod P
        (D directions, P phases): a batch of D·P·len(gaits) trials holds every cell once."""
        if not self.stratified:
            return self.directions, self.phases
        k = index // len(self.gaits)
        return ((self.directions[k % len(self.directions)],),
                (self.phases[(k // len(self.directions)) % len(self.phases)],))


@dataclass(frozen=True)
class SearchSpace:
    path: Path
    base: str
    params: tuple[Param, ...]
    batch: Batch

    def values(self, samples: Mapping[str, float]) -> dict[str, Any]:
        """The task-file values of a candidate's sampled numbers, by dotted key."""
        return {p.key: p.value(samples[p.key]) for p in self.params}


def space_path(name_or_path: str) -> Path:
    """A shipped space (`wbc_push/tasks/spaces/<name>.toml`) or the path of one (ending in `.toml`)."""
    if name_or_path.endswith(".toml"):
        path = Path(name_or_path)
        if not is_file(path):
            raise ConfigError(path, "<file>", "an existing search space file")
        return path
    path = data_dir("tasks") / SPACES / f"{name_or_path}.toml"
    if not is_file(path):
        raise ConfigError(path, "<file>", f"one of {shipped_spaces()} or a path to a .toml file", name_or_path)
    return path


def shipped_spaces() -> list[str]:
    folder = data_dir("tasks") / SPACES
    return sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []


def _lookup(data: Mapping[str, Any], key: str) -> tuple[bool, Any, list[str]]:
    """Whether the dotted `key` is in the nested tables `data`, its value, and the keys beside it."""
    table: Any = data
    parts = key.split(".")
    for i, part in enumerate(parts):
        if not isinstance(table, dict) or part not in table:
            siblings = sorted(table) if isinstance(table, dict) else []
            prefix = ".".join(parts[:i])
            return False, None, [f"{prefix}.{s}" if prefix else s for s in siblings]
        table = table[part]
    return True, table, []


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _read_batch(sec: Section) -> Batch:
    default = Batch()
    gaits = tuple(sec.strings("gaits")) if sec.has("gaits") else default.gaits
    if not gaits or any(g not in GAITS for g in gaits):
        raise ConfigError(sec.file_of("gaits"), "batch.gaits", f"a non-empty list from {list(GAITS)}", list(gaits))

    def numbers(key: str, fallback: tuple[float, ...], low: float, high: float) -> tuple[float, ...]:
        if not sec.has(key):
            return fallback
        values = sec.raw(key)
        if (not isinstance(values, list) or not values or not all(_is_number(v) and low <= v <= high for v in values)
                or len(set(values)) != len(values)):
            raise ConfigError(sec.file_of(key), f"batch.{key}", f"a non-empty list of distinct numbers in [{low}, "
                              f"{high}]", values)
        return tuple(float(v) for v in values)

    fractions = numbers("dv_fractions", (), 1e-6, 5.0)
    values = numbers("dv_mps", (), 0.0, 10.0)
    if bool(fractions) == bool(values):
        raise ConfigError(sec.file_of("dv_fractions"), "batch.dv_fractions",
                          "exactly one of dv_fractions (of the nominal envelope's dv_max, --envelope) and dv_mps")
    phases = numbers("phases", default.phases, 0.0, 0.999999)
    return Batch(gaits=gaits, size=int(sec.number("size", low=1, high=100_000, default=default.size)),
                 first_seed=int(sec.number("first_seed", low=0, high=2**31, default=default.first_seed)),
                 directions=numbers("directions_deg", default.directions, -360.0, 360.0), phases=phases,
                 dv_fractions=fractions, dv_values=values,
                 push_duration=sec.number("push_duration_s", low=1e-3, high=10.0, default=default.push_duration),
                 steps=int(sec.number("steps", low=1, high=1000, default=default.steps)),
                 body=sec.string("body") if sec.has("body") else default.body,
                 stratified=sec.boolean("stratified") if sec.has("stratified") else default.stratified)


PARAM_KEYS = ("low", "high", "log", "type", "scale")


def _read_param(space: Path, key: str, spec: Any, base_data: Mapping[str, Any], base_path: Path) -> Param:
    where = f"params.{key}"
    if not isinstance(spec, dict):
        raise ConfigError(space, where, "a table such as { low = 1.0, high = 10.0, log = true }", spec)
    unknown = sorted(set(spec) - set(PARAM_KEYS))
    if unknown:
        raise ConfigError(space, f"{where}.{unknown[0]}", f"a known key, one of {sorted(PARAM_KEYS)}")
    found, base, siblings = _lookup(base_data, key)
    if not found:
        raise ConfigError(space, where, f"a key of the task file {base_path} (beside it: {siblings})")
    scale = spec.get("scale", False)
    log = spec.get("log", False)
    kind = spec.get("type", "float")
    for name, value in (("scale", scale), ("log", log)):
        if not isinstance(value, bool):
            raise ConfigError(space, f"{where}.{name}", "true or false", value)
    if kind not in ("float", "int"):
        raise ConfigError(space, f"{where}.type", "one of ['float', 'int']", kind)
    if isinstance(base, list):
        if not scale or not all(_is_number(v) for v in base):
            raise ConfigError(space, where, f"scale = true for an array key (the task file's {key} is {base!r}: the "
                              "sampled number multiplies it)", spec)
    elif not _is_number(base):
        raise ConfigError(space, where, f"a numeric key (the task file's {key} is {base!r})")
    if scale and kind == "int":
        raise ConfigError(space, f"{where}.type", "'float' with scale = true", kind)
    for name in ("low", "high"):
        if name not in spec:
            raise ConfigError(space, f"{where}.{name}", "a number (key is missing)")
        value = spec[name]
        if not _is_number(value) or (kind == "int" and not isinstance(value, int)):
            raise ConfigError(space, f"{where}.{name}", "an integer" if kind == "int" else "a finite number", value)
    low, high = spec["low"], spec["high"]
    if not low < high:
        raise ConfigError(space, f"{where}.high", f"a number above low ({low}): a range that is not empty", high)
    if log and low <= 0:
        raise ConfigError(space, f"{where}.low", "a number > 0 with log = true", low)
    return Param(key, float(low), float(high), log, kind == "int", scale, base)


def load_space(name_or_path: str, base: str | None = None) -> SearchSpace:
    """Load and check a search space file against its base task file (`base`, else the file's `base` key, else
    "default"): see the module docstring. Every error names the space file, the key and what is allowed."""
    path = space_path(name_or_path)
    data = load_toml(path)
    root = Section(path, data)
    base_name = base if base is not None else (root.string("base") if root.has("base") else "default")
    root.declare("base")
    try:
        base_path = resolve_data_file("tasks", base_name)
    except ConfigError as exc:
        raise ConfigError(path, "base", f"a shipped task file or the path of one ({exc})", base_name) from None
    from wbc_push.taskfile import load_tasks, read_task_file

    load_tasks(str(base_path))
    base_data = read_task_file(base_path).data
    batch = _read_batch(root.section("batch"))
    params_sec = root.section("params")
    raw = params_sec.data
    if not raw:
        raise ConfigError(path, "params", "at least one tuned key")
    params = tuple(_read_param(path, key, spec, base_data, base_path) for key, spec in raw.items())
    params_sec.declare(*raw)
    params_sec.declare(*(f"{key}.{name}" for key, spec in raw.items() for name in spec))   # (checked above)
    check_known_keys(root)
    space = SearchSpace(path, base_name, params, batch)
    _check_ends(space, base_path)
    return space


def _check_ends(space: SearchSpace, base_path: Path) -> None:
    """Each key at its low and at its high end (the others at the base's values) must load with `load_tasks`:
    a range the task file does not accept is the space file's error, naming the key and the task file's rule."""
    from wbc_push.taskfile import load_tasks

    with tempfile.TemporaryDirectory(prefix="wbc-space-") as folder:
        probe = Path(folder) / "probe.toml"
        for param in space.params:
            for end, sample in (("low", param.low), ("high", param.high)):
                probe.write_text(tuned_text(str(base_path.resolve()), {param.key: param.value(sample)}))
                try:
                    load_tasks(str(probe))
                except ConfigError as exc:
                    raise ConfigError(space.path, f"params.{param.key}.{end}",
                                      f"a value the task file accepts ({exc.key}: {exc.expected})", sample) from None


# --- candidate task files -----------------------------------------------------------------------------------

def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"a task-file value must be finite, got {value!r}")
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    raise TypeError(f"no TOML for {value!r}")


def tuned_text(extends: str, values: Mapping[str, Any], header: Sequence[str] = ()) -> str:
    """A task file that `extends` another (a shipped name or a path relative to the new file) and sets only
    `values` (dotted keys), grouped into their tables; `header` lines become comments at the top."""
    tables: dict[str, list[tuple[str, Any]]] = {}
    for key, value in values.items():
        table, _, name = key.rpartition(".")
        tables.setdefault(table, []).append((name, value))
    lines = [f"# {h}" if h else "#" for h in header]
    lines.append(f"extends = {json.dumps(extends)}")
    for table, items in tables.items():
        if table:
            lines += ["", f"[{table}]"]
        lines += [f"{name} = {_toml_value(value)}" for name, value in items]
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)      # what was written reads back
    return text


def extends_reference(base: str, target_dir: Path) -> str:
    """How a file in `target_dir` names the base task file: a shipped name as it is, a path relative to it."""
    if not base.endswith(".toml"):
        return base
    return os.path.relpath(Path(base).resolve(), target_dir.resolve())


def tuned_path(out_dir: str | Path, study: str) -> Path:
    return Path(out_dir) / "tasks" / "tuned" / f"{study}.toml"


def study_dir(out_dir: str | Path, study: str) -> Path:
    return Path(out_dir) / study


# --- one batch trial ----------------------------------------------------------------------------------------

@functools.cache
def _robot(name: str):
    from wbc_push.robot import load_robot

    return load_robot(name)


@functools.lru_cache(maxsize=4)
def _tasks(path: str):
    from wbc_push.taskfile import load_tasks

    return load_tasks(path)


@dataclass(frozen=True)
class BatchEvaluator:
    """Runs batch trial `index` of a candidate (its task file) and returns its row; picklable, for workers.
    An exception in the trial is returned as the row's `error`, never raised (the study retries the candidate)."""

    robot: str
    profile: str
    batch: Batch
    nominal: Mapping[str, tuple[tuple[float, float, float], ...]]     # gait -> (phase, direction, dv_max)
    zmp: bool = False     # also the ZMP excursion (the true ZMP every tick costs ~20 % more: only for --multi)

    def plan(self, gait: str, tasks: str, index: int | None = None):
        """The trials plan of `gait`; with `index`, the directions and phases that trial draws from
        (`Batch.cell`)."""
        from wbc_push.trials import TrialsPlan

        b = self.batch
        directions, phases = (b.directions, b.phases) if index is None else b.cell(index)
        return TrialsPlan(robot=self.robot, tasks=tasks, profile=self.profile, gait=gait, directions=directions,
                          phases=phases if gait == "walk" else (0.0,), dv_fractions=b.dv_fractions,
                          dv_values=b.dv_values, nominal_dv_max=tuple(self.nominal.get(gait, ())), body=b.body,
                          push_duration=b.push_duration, steps=b.steps)

    def push(self, index: int, tasks: str = "default"):
        from wbc_push.trials import draw_push

        seed = self.batch.first_seed + index
        return draw_push(self.plan(self.batch.gait(index), tasks, index), seed)

    def __call__(self, job: tuple[int, str, int]) -> dict:
        number, tasks_path, index = job
        started = time.process_time()
        gait = self.batch.gait(index)
        row: dict[str, Any] = {"candidate": number, "index": index, "trial_seed": self.batch.first_seed + index,
                               "gait": gait}
        try:
            row.update(self._run(tasks_path, index, gait))
        except Exception as exc:       # the study's to handle: the candidate is retried once, then FAIL
            row["error"] = f"{type(exc).__name__}: {exc}"
        row["cpu_s"] = round(time.process_time() - started, 3)
        return row

    def _run(self, tasks_path: str, index: int, gait: str) -> dict:
        import numpy as np

        from wbc_push.sim.metrics import angular_momentum_decay, zmp_peak_to_peak
        from wbc_push.sim.trial import TrialRun
        from wbc_push.trials import TrialEvaluator

        plan = self.plan(gait, tasks_path, index)
        push = self.push(index, tasks_path)
        run = TrialRun(TrialEvaluator(plan).spec(push), _robot(self.robot), _tasks(tasks_path), metrics=False)
        t, com, am, zmp = [], [], [], []

        def record(sim) -> None:
            if sim.time >= run.push_start - 1e-9:
                t.append(sim.time)
                com.append(sim.true_com()[:2].copy())
                am.append(sim.true_angular_momentum().copy())
                if self.zmp:
                    zmp.append(sim.true_zmp().copy())

        run.on_tick = record
        result = run.finish()
        excursion = None
        am_decay = zmp_excursion = None
        if t:
            points = np.asarray(com)
            excursion = float(np.max(np.linalg.norm(points - points[0], axis=1)))
            log = {"t": np.asarray(t), "am_true": np.asarray(am)}
            am_decay = angular_momentum_decay(log, run.push_start, run.push_end)
            if self.zmp:
                log["zmp_true"] = run.start.to_heading_positions(np.asarray(zmp))
                zmp_excursion = zmp_peak_to_peak(log, run.push_end, push.direction_deg)
        return {"direction_deg": push.direction_deg, "phase": push.phase, "dv_fraction": push.dv_fraction,
                "dv_mps": push.dv_mps, "recovered": bool(result.recovered), "fell": bool(result.fell),
                "cog_excursion_m": excursion, "am_decay_s": am_decay, "zmp_excursion_m": zmp_excursion}


# --- the objective and the pruner ---------------------------------------------------------------------------

def score(recovered: int, size: int, mean_excursion: float | None) -> float:
    """(k − τ)/B with τ = ē/(ē + E_REF) (module docstring): a success rate, ties broken by a smaller excursion."""
    tau = 0.0 if not recovered or mean_excursion is None else mean_excursion / (mean_excursion + E_REF)
    return (recovered - tau) / size


def score_bound(recovered: int, finished: int, size: int) -> float:
    """The largest score a candidate can still reach with `recovered` of `finished` pushes of `size` recovered:
    every remaining push recovered, with no excursion."""
    return (recovered + size - finished) / size


try:
    from optuna.pruners import BasePruner as _BasePruner
except ModuleNotFoundError:      # the `tune` extra is missing: `run_study` says so (`require`)
    _BasePruner = object


class BoundPruner(_BasePruner):     # type: ignore[misc, valid-type]
    """Prunes a candidate whose last intermediate value, an upper bound of its final score (`score_bound`), is
    below the best score completed so far (maximised studies): it can no longer beat the best."""

    def prune(self, study, trial) -> bool:
        step = trial.last_step
        if step is None:
            return False
        try:
            best = study.best_value
        except ValueError:       # nothing completed yet
            return False
        return trial.intermediate_values[step] < best


# --- storage and resuming -----------------------------------------------------------------------------------

def open_storage(url: str):
    """Optuna storage from `url`: ``journal:PATH`` (or a path ending in .journal / .log) is a journal file,
    anything else an RDB URL (``sqlite:///PATH``)."""
    import optuna
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    if url.startswith("journal:") or url.endswith((".journal", ".log")):
        path = Path(url.removeprefix("journal:"))
        path.parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(JournalFileBackend(str(path)))
    if url.startswith("sqlite:///"):
        Path(url.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    return optuna.storages.RDBStorage(url, engine_kwargs={"connect_args": {"timeout": 60}}
                                      if url.startswith("sqlite") else {})


def recover_interrupted(study, stream: TextIO | None = None) -> list[int]:
    """Trials left RUNNING by a process that is gone (a kill): each is recorded FAIL and, unless it was itself
    a retry, queued again with the same parameters (once). Returns their numbers. Only for a study no other
    process is running (`study_lock`)."""
    from optuna.trial import TrialState

    numbers = []
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        storage = study._storage
        storage.set_trial_user_attr(trial._trial_id, "failure", "interrupted (left running by a killed run)")
        storage.set_trial_state_values(trial._trial_id, TrialState.FAIL)
        retried = _retry(study, trial, "interrupted")
        numbers.append(trial.number)
        if stream is not None:
            print(f"tune: candidate #{trial.number} was interrupted; "
                  + ("queued again with the same parameters" if retried else "already a retry: recorded failed"),
                  file=stream, flush=True)
    return numbers


def _retry(study, trial, reason: str) -> bool:
    """Queue `trial`'s parameters again unless it is itself a retry; whether it was queued."""
    if RETRY_OF in trial.user_attrs:
        return False
    study.enqueue_trial(dict(trial.params), user_attrs={RETRY_OF: trial.number, "retry_reason": reason})
    return True


def candidate_count(study) -> tuple[int, int]:
    """(finished, queued) candidates: finished trials not superseded by a retry, and trials waiting to run."""
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    retried = {t.user_attrs[RETRY_OF] for t in trials if RETRY_OF in t.user_attrs}
    finished = sum(1 for t in trials if t.state.is_finished() and t.number not in retried)
    queued = sum(1 for t in trials if t.state == TrialState.WAITING)
    return finished, queued


@contextlib.contextmanager
def study_lock(folder: Path, study: str) -> Iterator[None]:
    """One `tune` process per study and output folder: a second one stops with a clear error."""
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "lock", "w") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ValueError(f"{folder}: study '{study}' is being run by another wbc-push tune process") from None
        yield


# --- the study ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TuneSettings:
    space: SearchSpace
    study: str
    storage: str
    out_dir: Path
    trials: int = 100
    batch: int | None = None              # None: the space's [batch] size
    robot: str = "g1"
    profile: str = "sim2real"
    multi: str | None = None              # None, or one of SECOND_OBJECTIVES
    workers: int = 1
    executor: str = "process"
    scheduler: str | None = None
    nominal: Mapping[str, tuple[tuple[float, float, float], ...]] = dataclasses.field(default_factory=dict)
    envelopes: tuple[str, ...] = ()
    sampler_seed: int = 0

    @property
    def size(self) -> int:
        return self.batch if self.batch is not None else self.space.batch.size

    def record(self) -> dict:
        """What decides a candidate's score: a study resumed with other settings would mix two objectives."""
        from wbc_push.config import resolve_data_file

        return json.loads(json.dumps({
            "space_sha256": hashlib.sha256(self.space.path.read_bytes()).hexdigest(),
            "base": self.space.base,
            "base_sha256": hashlib.sha256(resolve_data_file("tasks", self.space.base).read_bytes()).hexdigest(),
            "robot": self.robot, "profile": self.profile,
            "profile_sha256": hashlib.sha256(resolve_data_file("reality", self.profile).read_bytes()).hexdigest(),
            "batch": dataclasses.asdict(self.space.batch) | {"size": self.size},
            "nominal": {g: list(map(list, v)) for g, v in sorted(self.nominal.items())},
            "multi": self.multi,
        }))


class _Candidate:
    """A candidate under way: its optuna trial, its task file and its batch's results so far."""

    def __init__(self, trial, path: Path, size: int) -> None:
        self.trial, self.path, self.size = trial, path, size
        self.next_index = 0
        self.finished = 0
        self.rows: list[dict] = []
        self.closed = False
        self.started = time.monotonic()

    @property
    def recovered(self) -> int:
        return sum(1 for r in self.rows if r.get("recovered"))

    def mean(self, key: str) -> float | None:
        values = [r[key] for r in self.rows if r.get("recovered") and r.get(key) is not None]
        return sum(values) / len(values) if values else None


def suggest(trial, space: SearchSpace) -> dict[str, float]:
    """The candidate's sampled numbers (an enqueued retry gets its fixed ones back)."""
    out = {}
    for p in space.params:
        if p.integer:
            out[p.key] = trial.suggest_int(p.key, int(p.low), int(p.high), log=p.log)
        else:
            out[p.key] = trial.suggest_float(p.key, p.low, p.high, log=p.log)
    return out


def base_samples(space: SearchSpace) -> dict[str, float] | None:
    """The sampled numbers that give the base task file's values (1 for a scaled key); None when a base value
    is outside its range (the base is then not a candidate of the space)."""
    out: dict[str, float] = {}
    for p in space.params:
        value = 1.0 if p.scale else float(p.base)
        if not p.low <= value <= p.high:
            return None
        out[p.key] = int(value) if p.integer else value
    return out


def best_trial(study, multi: str | None):
    """The tuned candidate: the best score; with `multi`, on the Pareto front, the highest success rate, then
    the smaller second objective. None before anything completed."""
    from optuna.trial import TrialState

    if not study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        return None
    if multi is None:
        return study.best_trial
    return min(study.best_trials, key=lambda t: (-t.values[0], t.values[1], t.number))


def write_tuned(settings: TuneSettings, trial, command: str) -> Path:
    """`OUT/tasks/tuned/<study>.toml`: the base extended by the best candidate's tuned keys only."""
    path = tuned_path(settings.out_dir, settings.study)
    path.parent.mkdir(parents=True, exist_ok=True)
    space = settings.space
    values = space.values(trial.params)
    objective = (f"success {trial.values[0]:.4f}, {settings.multi} {trial.values[1]:.4g}" if settings.multi
                 else f"score {trial.value:.4f} ({trial.user_attrs.get('recovered')}/{settings.size} recovered, "
                      f"mean COG excursion {trial.user_attrs.get('cog_excursion_m')} m)")
    header = [f"Tuned by wbc-push tune: study '{settings.study}', candidate #{trial.number} of the batch "
              f"({settings.size} randomised pushes, seeds {space.batch.first_seed}-"
              f"{space.batch.first_seed + settings.size - 1}, profile {settings.profile})",
              f"{objective}; search space {space.path.name}", f"command: {command}",
              f"validate on held-out seeds: wbc-push trials --tasks THIS --compare {space.base} ... (docs/tuning.md)"]
    atomic_write_text(path, tuned_text(extends_reference(space.base, path.parent), values, header))
    return path


def run_study(settings: TuneSettings, command: str = "wbc-push tune", progress: TextIO | bool = True,
              evaluate=None) -> dict:
    """Run (or continue) the study until it has `settings.trials` candidates (module docstring); write the tuned
    file and the report. Returns a summary (for `--json`). `evaluate` replaces `BatchEvaluator` (tests)."""
    from wbc_push.trials import csv_cell

    optuna = require("optuna", "wbc-push tune")

    stream: TextIO | None = sys.stderr if progress is True else (progress or None)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    space, size = settings.space, settings.size
    folder = study_dir(settings.out_dir, settings.study)
    with study_lock(folder, settings.study):
        storage = open_storage(settings.storage)
        directions = ["maximize", "minimize"] if settings.multi else ["maximize"]
        existing = [s.study_name for s in optuna.get_all_study_summaries(storage)]
        if settings.study in existing:
            study = optuna.load_study(study_name=settings.study, storage=storage, pruner=BoundPruner())
            old = study.user_attrs.get(STUDY_ATTR)
            new = settings.record()
            for key in new:
                if old is not None and old.get(key) != new[key]:
                    raise ValueError(f"study '{settings.study}' in {settings.storage} scores its candidates with "
                                     f"{key} = {old.get(key)!r}, not {new[key]!r}; rerun with the same options "
                                     "or use another --study")
        else:
            study = optuna.create_study(study_name=settings.study, storage=storage, directions=directions,
                                        pruner=BoundPruner())
            study.set_user_attr(STUDY_ATTR, settings.record())
            base = base_samples(space)
            if base is not None:     # the first candidate is the base itself: the study's evidence of its score
                study.enqueue_trial(base, user_attrs={"base": True})
        # a resumed study's sampler draws on from where the stored history leaves it, not from seed 0 again
        study.sampler = optuna.samplers.TPESampler(seed=settings.sampler_seed + len(study.trials), multivariate=True)
        recover_interrupted(study, stream)
        finished, _ = candidate_count(study)
        if stream is not None and finished:
            print(f"tune: resuming study '{settings.study}': {finished}/{settings.trials} candidates already "
                  f"finished", file=stream, flush=True)
        evaluate = evaluate if evaluate is not None else BatchEvaluator(settings.robot, settings.profile,
                                                                         dataclasses.replace(space.batch, size=size),
                                                                         dict(settings.nominal),
                                                                         zmp=settings.multi == "zmp-excursion")
        rows_file = RowFile(folder / "trials.csv", ROW_FIELDS)
        kept = rows_file.read()
        candidates: dict[int, _Candidate] = {}
        state = {"finished": finished, "done_here": 0, "started": time.monotonic()}
        total = settings.trials
        parallel = max(1, settings.workers)

        def ask() -> _Candidate | None:
            running = sum(1 for c in candidates.values() if not c.closed)
            if state["finished"] + running >= total:
                return None
            trial = study.ask()
            samples = suggest(trial, space)
            path = folder / "candidates" / f"{trial.number}.toml"
            path.parent.mkdir(parents=True, exist_ok=True)
            retry = trial.user_attrs.get(RETRY_OF)
            header = [f"candidate #{trial.number} of study '{settings.study}'"
                      + (f" (a retry of #{retry})" if retry is not None else "")]
            atomic_write_text(path, tuned_text(extends_reference(space.base, path.parent), space.values(samples),
                                               header))
            candidate = _Candidate(trial, path, size)
            candidates[trial.number] = candidate
            return candidate

        def next_job() -> list:
            for c in candidates.values():
                if not c.closed and c.next_index < size:
                    c.next_index += 1
                    return [(c.trial.number, str(c.path), c.next_index - 1)]
            c = ask()
            if c is None:
                return []
            c.next_index = 1
            return [(c.trial.number, str(c.path), 0)]

        def close(c: _Candidate, verdict: str) -> None:
            c.closed = True
            state["finished"] += 1 if verdict != "retry" else 0
            state["done_here"] += 1
            if stream is not None:
                print(_progress_line(c, verdict, state, total, study, settings, parallel), file=stream, flush=True)

        def on_result(row: dict) -> list:
            rows_file.append([csv_cell(row.get(k)) for k in ROW_FIELDS])
            c = candidates.get(row["candidate"])
            if c is None or c.closed:
                return next_job()
            c.finished += 1
            if row.get("error"):
                c.trial.set_user_attr("failure", row["error"])
                study.tell(c.trial, state=optuna.trial.TrialState.FAIL)
                retried = _retry(study, study._storage.get_trial(c.trial._trial_id), "crashed")
                close(c, "retry" if retried else "failed")
                return next_job()
            c.rows.append(row)
            k, s = c.recovered, c.finished
            if settings.multi is None:
                c.trial.report(score_bound(k, s, size), s)
                if s < size and c.trial.should_prune():
                    _attrs(c)
                    study.tell(c.trial, state=optuna.trial.TrialState.PRUNED)
                    close(c, "pruned")
                    return next_job()
            if s == size:
                _attrs(c)
                if settings.multi is None:
                    study.tell(c.trial, score(k, size, c.mean("cog_excursion_m")))
                else:
                    study.tell(c.trial, [k / size, _second(c, settings)])
                close(c, "complete")
            return next_job()

        with rows_file:
            rows_file.start([r[k] for k in ROW_FIELDS] for r in kept)
            first = []
            for _ in range(parallel):
                first += next_job()
            run_jobs(first, evaluate, on_result, settings.workers, settings.executor, settings.scheduler, stream,
                     "tune", "batch trial")
        elapsed = time.monotonic() - state["started"]
        if state["done_here"]:     # the wall time of every run that evaluated candidates, for the report
            runs = sum(1 for k in study.user_attrs if k.startswith("wall_s_"))
            study.set_user_attr(f"wall_s_run{runs + 1}", round(elapsed, 1))
        best = best_trial(study, settings.multi)
        tuned = write_tuned(settings, best, command) if best is not None else None
        from wbc_push.analysis.tune_report import write_tune_report

        report = write_tune_report(folder, study, settings, best, tuned, command, elapsed)
    finished, _ = candidate_count(study)
    return {"study": settings.study, "candidates": finished, "tuned": None if tuned is None else str(tuned),
            "best": None if best is None else best.number, "report": str(report), "elapsed_s": round(elapsed, 1),
            **({"best_score": best.value} if best is not None and settings.multi is None else {})}


def _attrs(c: _Candidate) -> None:
    c.trial.set_user_attr("recovered", c.recovered)
    c.trial.set_user_attr("pushes", c.finished)
    for key in ("cog_excursion_m", "am_decay_s", "zmp_excursion_m"):
        value = c.mean(key)
        c.trial.set_user_attr(key, None if value is None else round(value, 6))
    c.trial.set_user_attr("wall_s", round(time.monotonic() - c.started, 1))


def _second(c: _Candidate, settings: TuneSettings) -> float:
    """The second objective: mean AM decay (s) or ZMP excursion (m) over the recovered pushes; with none
    recovered, 10 s or 1 m (worse than any candidate that recovers one)."""
    if settings.multi == "am-decay":
        value = c.mean("am_decay_s")
        return 10.0 if value is None else value
    value = c.mean("zmp_excursion_m")
    return 1.0 if value is None else value


def _progress_line(c: _Candidate, verdict: str, state: dict, total: int, study, settings: TuneSettings,
                   parallel: int) -> str:
    elapsed = time.monotonic() - state["started"]
    remaining = max(total - state["finished"], 0)
    eta = eta_seconds(elapsed, state["done_here"], remaining, parallel)
    k, s, size = c.recovered, c.finished, c.size
    if verdict == "complete":
        if settings.multi is None:
            what = f"score {score(k, size, c.mean('cog_excursion_m')):.4f} ({k}/{size} recovered)"
        else:
            what = f"success {k / size:.4f} ({k}/{size} recovered), {settings.multi} {_second(c, settings):.4g}"
    elif verdict == "pruned":
        what = f"pruned after {s}/{size} ({k} recovered: at most {score_bound(k, s, size):.4f})"
    else:
        what = f"{'FAILED' if verdict == 'failed' else 'crashed, queued again'}: {c.trial.user_attrs.get('failure')}"
    best = best_trial(study, settings.multi)
    best_text = "none yet" if best is None else (
        f"{best.value:.4f} (#{best.number})" if settings.multi is None
        else f"success {best.values[0]:.4f}, {settings.multi} {best.values[1]:.4g} (#{best.number})")
    label = f"#{c.trial.number}" + (", the base" if c.trial.user_attrs.get("base") else "")
    return (f"tune: candidate {state['finished']}/{total} ({label}) {what}  best {best_text}  "
            f"elapsed {duration_text(elapsed)}  ETA {duration_text(eta)}")


def validation_commands(settings: TuneSettings, tuned: Path, n: int = 300, first_seed: int = 0) -> list[str]:
    """The held-out comparison of the tuned file with its base, one per gait of the batch: `wbc-push trials
    --compare` on other seeds (0 on; the shipped space's batch is at 1000000 on)."""
    gaits = dict.fromkeys(settings.space.batch.gaits)
    return [validation_command(settings, tuned, gait, n, first_seed) for gait in gaits]


def validation_command(settings: TuneSettings, tuned: Path, gait: str, n: int = 300, first_seed: int = 0) -> str:
    """`validation_commands`' command for one gait."""
    b = settings.space.batch
    argv = ["wbc-push", "trials", "--tasks", str(tuned), "--compare", settings.space.base, "--robot", settings.robot,
            "--profile", settings.profile, "--gait", gait, "--n", str(n), "--first-seed", str(first_seed),
            "--directions", ",".join(f"{d:g}" for d in b.directions), "--push-duration", f"{b.push_duration:g}"]
    if b.dv_fractions:
        argv += ["--dv-fraction", ",".join(f"{f:g}" for f in b.dv_fractions)]
        envelope = _envelope_of(settings, gait)
        if envelope is not None:
            argv += ["--envelope", envelope]
    else:
        argv += ["--dv", ",".join(f"{v:g}" for v in b.dv_values)]
    if gait == "walk":
        argv += ["--phases", ",".join(f"{p:g}" for p in b.phases), "--steps", str(b.steps)]
    suffix = "" if len(set(b.gaits)) == 1 else f"-{gait}"
    argv += ["--out", str(settings.out_dir / f"{settings.study}-validate{suffix}")]
    return shlex.join(argv)


def _envelope_of(settings: TuneSettings, gait: str) -> str | None:
    """The --envelope CSV that gave `gait`'s nominal dv_max."""
    from wbc_push.trials import nominal_envelope

    for path in settings.envelopes:
        try:
            if nominal_envelope(path, gait) == tuple(settings.nominal.get(gait, ())):
                return path
        except (OSError, ValueError):
            continue
    return None
