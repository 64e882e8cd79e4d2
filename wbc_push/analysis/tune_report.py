"""The report of a `wbc-push tune` study: `OUT/<study>/report.md` and PNG figures.

- the history: every candidate's score (or success rate) in the order run, a pruned one's share of
  recovered pushes when it was stopped, and the best so far;
- the parameter importances (PED-ANOVA, optuna's evaluator that needs no scikit-learn) over the completed
  candidates;
- the parallel coordinates of the completed candidates over the most important keys (all keys are many);
- with `--multi`, the Pareto front of the success rate against the second objective;
- the tuned candidate's keys beside the base's values, the best candidates, the counts (complete, pruned,
  failed) and the held-out validation command.

Optuna's matplotlib figures go through pyplot: the backend is set to Agg first (no display is used), and
every figure is closed once written.
"""

from __future__ import annotations

import io
import math
import warnings
from pathlib import Path
from typing import Any

from wbc_push.extras import missing_extra
from wbc_push.output import atomic_write_bytes, atomic_write_text

try:
    import matplotlib
except ModuleNotFoundError as exc:
    raise missing_extra(exc, "wbc-push tune's report") from exc

DPI = 100
TOP = 10                 # best candidates listed
PARALLEL_KEYS = 8        # keys in the parallel-coordinate figure (the most important ones)


def _pyplot():
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(axes: Any, path: Path) -> Path:
    plt = _pyplot()
    ax = axes.flat[0] if hasattr(axes, "flat") else axes
    fig = ax.figure
    fig.set_size_inches(10, 6)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())
    return path


def _figures(folder: Path, study: Any, multi: str | None, importances: dict[str, float]) -> list[Path]:
    """The figures that the study's trials allow (a figure optuna cannot draw yet is left out)."""
    from optuna.visualization import matplotlib as ovm

    _pyplot()
    target = (lambda t: t.values[0]) if multi else None
    name = "success rate" if multi else "score"
    figures: list[Path] = [history_figure(study, multi, folder / "history.png")]
    drawers: list[tuple[str, Any]] = []
    if importances:
        drawers.append(("importances.png", lambda: ovm.plot_param_importances(
            study, evaluator=_evaluator(), target=target, target_name=name)))
        keys = list(importances)[:PARALLEL_KEYS]
        drawers.append(("parallel.png", lambda: ovm.plot_parallel_coordinate(study, params=keys, target=target,
                                                                              target_name=name)))
    if multi:
        drawers.append(("pareto.png", lambda: ovm.plot_pareto_front(study, target_names=["success rate", multi])))
    for file, draw in drawers:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")     # optuna's ExperimentalWarning for its matplotlib figures
            try:
                axes = draw()
            except (ValueError, ZeroDivisionError, RuntimeError):   # too few completed candidates for it
                continue
        figures.append(_save(axes, folder / file))
    return figures


def history_figure(study: Any, multi: str | None, path: Path) -> Path:
    """Every candidate in the order run: a completed one's score (or success rate), a pruned one's share of
    recovered pushes when it was stopped, the best so far as a line. (Optuna's own history figure shows only
    the completed ones.)"""
    from optuna.trial import TrialState

    plt = _pyplot()
    _, ax = plt.subplots(figsize=(10, 5))
    done, pruned, best_x, best_y = [], [], [], []
    best = -math.inf
    for t in study.get_trials(deepcopy=False):
        if t.state == TrialState.COMPLETE:
            value = t.values[0]
            done.append((t.number, value))
            best = max(best, value)
        elif t.state == TrialState.PRUNED and t.user_attrs.get("pushes"):
            pruned.append((t.number, t.user_attrs["recovered"] / t.user_attrs["pushes"]))
        if math.isfinite(best):
            best_x.append(t.number)
            best_y.append(best)
    if done:
        ax.plot(*zip(*done, strict=True), "o", color="tab:blue", label="completed: score" if not multi
                else "completed: success rate")
    if pruned:
        ax.plot(*zip(*pruned, strict=True), "v", color="tab:gray", alpha=0.6,
                label="pruned: its share recovered when stopped")
    if best_x:
        ax.step(best_x, best_y, where="post", color="tab:red", label="best so far")
    ax.set_xlabel("candidate (optuna trial number)")
    ax.set_ylabel("success rate" if multi else "score = (k − τ) / B")
    ax.set_title(f"study {study.study_name}")
    ax.grid(True, alpha=0.3)
    if done or pruned:
        ax.legend(loc="best")
    return _save(ax, path)


def _evaluator():
    from optuna.importance import PedAnovaImportanceEvaluator

    return PedAnovaImportanceEvaluator()


def importances_of(study: Any, multi: str | None) -> dict[str, float]:
    """Each key's importance for the score (or success rate), most important first; empty when the completed
    candidates are too few or all equal."""
    from optuna.importance import get_param_importances
    from optuna.trial import TrialState

    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len(complete) < 3:
        return {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            result = get_param_importances(study, evaluator=_evaluator(),
                                           target=(lambda t: t.values[0]) if multi else None)
        except (ValueError, ZeroDivisionError, RuntimeError):
            return {}
    return {k: float(v) for k, v in result.items() if math.isfinite(v)}


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return "—" if value is None else str(value)


def _value_text(trial: Any, multi: str | None) -> str:
    if multi:
        return f"{trial.values[0]:.4f} / {trial.values[1]:.4g}"
    return f"{trial.value:.4f}"


def write_tune_report(folder: Path, study: Any, settings: Any, best: Any, tuned: Path | None, command: str,
                      elapsed_s: float) -> Path:
    """Write `folder/report.md` and its figures; returns the report's path."""
    from optuna.trial import TrialState

    from wbc_push.tune import candidate_count, validation_commands

    trials = study.get_trials(deepcopy=False)
    counts = {s.name.lower(): sum(1 for t in trials if t.state == s)
              for s in (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)}
    finished, _ = candidate_count(study)
    multi = settings.multi
    space, size = settings.space, settings.size
    b = space.batch
    importances = importances_of(study, multi)
    figures = _figures(folder, study, multi, importances)
    pushes = sum(int(t.user_attrs.get("pushes", 0)) for t in trials)
    wall = [float(v) for k, v in study.user_attrs.items() if k.startswith("wall_s_")]
    push_text = (f"ΔV {', '.join(f'{f:g}' for f in b.dv_fractions)} × the nominal dv_max of its direction"
                 if b.dv_fractions else f"ΔV one of {', '.join(f'{v:g}' for v in b.dv_values)} m/s")
    objective = ("score = (k − τ)/B, τ = ē/(ē + 0.1 m): success rate, ties broken by the smaller mean COG "
                 "excursion ē of the recovered pushes" if multi is None else
                 f"Pareto front of the success rate (max) and the mean {multi} of the recovered pushes (min)")
    lines = [f"# Tuning study `{settings.study}`", "", f"`{command}`", "",
             f"- search space {space.path} ({len(space.params)} keys), base task file **{space.base}**, robot "
             f"{settings.robot}, reality profile **{settings.profile}**",
             f"- every candidate scored on the same {size} randomised pushes (seeds {b.first_seed}-"
             f"{b.first_seed + size - 1}, gaits {', '.join(b.gaits)}, directions "
             f"{', '.join(f'{d:g}°' for d in b.directions)}; {push_text}): common random numbers",
             f"- objective: {objective}",
             f"- candidates: {finished} finished of {settings.trials} ({counts['complete']} complete, "
             f"{counts['pruned']} pruned, {counts['fail']} failed; {len(trials)} optuna trials with the retries); "
             f"{pushes} batch trials run in all ({size * finished} without pruning)",
             f"- wall time: this run {elapsed_s:.0f} s on {settings.workers} worker(s); the study's "
             f"{len(wall)} run(s) that evaluated candidates {sum(wall):.0f} s in all", ""]
    if best is not None:
        lines += [f"## The tuned candidate: #{best.number}", "",
                  f"- {'score' if multi is None else 'success / ' + multi}: {_value_text(best, multi)}"
                  f" ({best.user_attrs.get('recovered')}/{size} recovered, mean COG excursion "
                  f"{_fmt(best.user_attrs.get('cog_excursion_m'))} m, AM decay "
                  f"{_fmt(best.user_attrs.get('am_decay_s'))} s"
                  + (f", ZMP excursion {_fmt(best.user_attrs['zmp_excursion_m'])} m"
                     if best.user_attrs.get("zmp_excursion_m") is not None else "") + ")",
                  f"- tuned task file: `{tuned}` (extends {space.base}, only the tuned keys)", "",
                  "| key | base | tuned | importance |", "|---|---|---|---|"]
        values = space.values(best.params)
        for p in space.params:
            imp = importances.get(p.key)
            lines.append(f"| {p.key} | {_fmt(p.base)} | {_fmt(values[p.key])} | "
                         f"{'—' if imp is None else f'{imp:.3f}'} |")
        lines += ["", "Held-out validation (other seeds, the same pushes for both files, Wilson intervals):", ""]
        lines += [f"    {command}" for command in (validation_commands(settings, tuned) if tuned else [])]
        lines.append("")
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    ranked = sorted(complete, key=lambda t: (-t.values[0], t.values[-1] if multi else 0.0, t.number))[:TOP]
    if ranked:
        lines += [f"## The best {len(ranked)} candidates", "",
                  "| # | " + ("score" if multi is None else f"success / {multi}") + " | recovered | COG excursion (m) |"
                  " AM decay (s) | ZMP excursion (m) |", "|---|---|---|---|---|---|"]
        for t in ranked:
            a = t.user_attrs
            lines.append(f"| {t.number} | {_value_text(t, multi)} | {a.get('recovered')}/{size} | "
                         f"{_fmt(a.get('cog_excursion_m'))} | {_fmt(a.get('am_decay_s'))} | "
                         f"{_fmt(a.get('zmp_excursion_m'))} |")
        lines.append("")
    failed = [t for t in trials if t.state == TrialState.FAIL]
    if failed:
        lines += ["## Failed trials", ""]
        lines += [f"- #{t.number}: {t.user_attrs.get('failure', 'no reason recorded')}" for t in failed]
        lines.append("")
    if figures:
        lines += ["## Figures", ""]
        lines += [f"![{f.stem}]({f.name})" for f in figures]
        lines.append("")
    path = folder / "report.md"
    atomic_write_text(path, "\n".join(lines))
    return path
