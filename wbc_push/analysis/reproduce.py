"""`wbc-push reproduce`: the paper's §III (Chang et al.) on our robot, with its numbers beside ours.

The robot walks the task file's gait (the `paper` profile: slow 100 mm steps) and is pushed at the pelvis
in the middle of a single support, from the front (backward: the paper's "front push") and from the back
(forward), each with the full controller and with `no-regulator`. The push is the paper's, scaled by
mass: ΔV = F·T / m_paper (80 N × 0.15 s on 68 kg: 0.176 m/s), and again at each further scale of the
`[reproduce]` table. One unpushed walk per variant is the reference that the push-induced angular momentum
and the stop position are measured against.

Per scenario: recovered, `am_decay_s` (the trial metric: |L| below 10 % of its peak since the push, for
good), `am_decay_vs_walk_s` (the same on L − L_walk, the deviation from the unpushed walk: what the push
added, since a walk has angular momentum of its own), the peak-to-peak ZMP error against the pattern's ZMP
reference after the push, the step extension of the first capture step, and where the COG stops (against
where the unpushed walk stops). Figures in the style of Figs. 12-15: (a) measured ZMP and its reference,
(b) angular momentum about the COG, (c) COG and footsteps in the sagittal plane. The robot may start at any
heading and position (`run_reproduce`'s `yaw_deg`, `start_position`); everything is measured in the trial
log's start heading frame, so x is along the robot's initial facing (sagittal) and y to its left.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wbc_push.analysis.plots import DPI, Log
from wbc_push.config import ConfigError, Section
from wbc_push.output import atomic_write_text, json_text
from wbc_push.sim.metrics import angular_momentum_decay
from wbc_push.sim.trial import PushRequest, TrialSpec, run_trial
from wbc_push.taskfile import EXPERIMENT_TABLES, TaskConfig, load_tasks, task_table

REPRODUCE_KEYS = EXPERIMENT_TABLES["reproduce"]       # the [reproduce] table's keys
PAPER_KEYS = EXPERIMENT_TABLES["reproduce.paper"]     # and its [reproduce.paper] table's
SIDES = {"front": 180.0, "back": 0.0}    # pushed from the front: backward; from the back: forward
VARIANTS = ("full", "no-regulator")
COLOURS = {"full": "tab:blue", "no-regulator": "tab:orange"}
ZMP_WINDOW_S = 3.0    # the ZMP error's peak-to-peak is taken over this long after the push


@dataclass(frozen=True)
class PaperValues:
    """What the paper reports (§III), for the report's comparison columns."""

    am_decay_s: tuple[float, float]      # "decayed to zero quickly in 3-4 seconds"
    back_extension_m: float              # "extended the step trajectory about 40 mm forward"
    front_stop_m: float                  # experiment: "stopped at about 110 mm" (front push)
    back_stop_m: float                   # experiment: "at about 315 mm" (back push)
    back_stop_past_reference_m: float    # "15 mm ahead of the ZMP reference due to the extended step"


@dataclass(frozen=True)
class ReproduceSettings:
    """The `[reproduce]` table of the task file, validated."""

    path: Path
    paper_force: float
    paper_duration: float
    paper_mass: float
    scales: tuple[float, ...]
    steps: int
    push_body: str
    push_in_single_support: float        # fraction of the single support elapsed when the push starts
    paper: PaperValues

    @property
    def paper_dv(self) -> float:
        """ΔV of the paper's push on its 68 kg robot: the same ΔV is applied to ours."""
        return self.paper_force * self.paper_duration / self.paper_mass


@dataclass(frozen=True)
class Scenario:
    side: str | None          # "front", "back", or None for the unpushed reference walk
    scale: float
    variant: str

    @property
    def name(self) -> str:
        if self.side is None:
            return f"walk, no push ({self.variant})"
        return f"{self.side} push ×{self.scale:g} ({self.variant})"


def _number(sec: Section, key: str, low: float = 0.0) -> float:
    value = sec.number(key)
    if value <= low:
        raise ConfigError(sec.path, f"{sec.prefix}.{key}", f"a number above {low:g}", value)
    return value


def load_reproduce_settings(tasks: TaskConfig) -> ReproduceSettings:
    """Read and validate the `[reproduce]` table of the task file behind `tasks` (or what it extends)."""
    path = tasks.path
    sec = task_table(tasks, "reproduce", REPRODUCE_KEYS)
    scales = sec.array("scales")
    if scales.ndim != 1 or scales.size == 0 or np.any(scales <= 0):
        raise ConfigError(path, "reproduce.scales", "a non-empty list of positive push scales", sec.raw("scales"))
    steps = sec.raw("steps")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 2:
        raise ConfigError(path, "reproduce.steps", "an integer ≥ 2 (the push falls in the second step)", steps)
    paper = sec.section("paper")
    unknown = sorted(set(paper.keys()) - set(PAPER_KEYS))
    if unknown:
        raise ConfigError(path, f"reproduce.paper.{unknown[0]}", f"one of {list(PAPER_KEYS)}")
    decay = paper.array("am_decay_s", shape=(2,))
    return ReproduceSettings(
        path=path, paper_force=_number(sec, "paper_force_n"), paper_duration=_number(sec, "paper_duration_s"),
        paper_mass=_number(sec, "paper_mass_kg"), scales=tuple(float(s) for s in scales), steps=steps,
        push_body=sec.string("push_body"),
        push_in_single_support=sec.number("push_in_single_support", low=0.0, high=1.0),
        paper=PaperValues((float(decay[0]), float(decay[1])), paper.number("back_extension_m"),
                          paper.number("front_stop_m"), paper.number("back_stop_m"),
                          paper.number("back_stop_past_reference_m")))


def scenarios(settings: ReproduceSettings) -> list[Scenario]:
    """The unpushed reference walks first, then every (scale, side, variant)."""
    out = [Scenario(None, 0.0, v) for v in VARIANTS]
    out += [Scenario(side, scale, v) for scale in settings.scales for side in SIDES for v in VARIANTS]
    return out


def push_phase(tasks: TaskConfig, fraction_of_single_support: float) -> float:
    """The trial's stride phase (0 = start of the left single support) of a point in that single support."""
    g = tasks.gait
    return fraction_of_single_support * g.single_support / (2.0 * (g.single_support + g.double_support))


def trial_spec(scenario: Scenario, settings: ReproduceSettings, robot: str, tasks: str,
               task_config: TaskConfig, yaw_deg: float = 0.0,
               start_position: tuple[float, float] = (0.0, 0.0)) -> TrialSpec:
    push = None
    if scenario.side is not None:
        push = PushRequest(settings.push_body, SIDES[scenario.side], settings.paper_dv * scenario.scale,
                           settings.paper_duration)
    return TrialSpec(robot=robot, tasks=tasks, variant=scenario.variant, gait="walk", push=push,
                     steps=settings.steps, phase=push_phase(task_config, settings.push_in_single_support),
                     yaw_deg=yaw_deg, start_position=start_position)


def _run(scenario: Scenario, spec: TrialSpec) -> tuple[Scenario, dict[str, Any], Log, float]:
    start = time.perf_counter()
    result = run_trial(spec, keep_log=True)
    summary = {"fell": result.fell, "fall_time_s": result.fall_time, "recovered": result.recovered,
               "qp_failures": result.qp_failures, "duration_s": result.duration_s,
               "dv_mps": None if spec.push is None else spec.push.dv, **result.metrics}
    return scenario, summary, result.log, time.perf_counter() - start


# --- metrics against the reference walk -----------------------------------------------------------
def push_window(log: Log) -> tuple[float, float] | None:
    active = np.flatnonzero(log["push_active"])
    if active.size == 0:
        return None
    return float(log["t"][active[0]]), float(log["t"][active[-1]])


def am_decay_vs_walk(log: Log, walk: Log, push_start: float, push_end: float) -> float | None:
    """`angular_momentum_decay` of L − L_walk: the angular momentum the push added to the walk."""
    n = min(len(log["t"]), len(walk["t"]))
    deviation = {"t": log["t"][:n], "am_true": log["am_true"][:n] - walk["am_true"][:n]}
    return angular_momentum_decay(deviation, push_start, push_end)


def zmp_error_peak_to_peak(log: Log, push_end: float, window: float = ZMP_WINDOW_S) -> float | None:
    """Peak-to-peak of the measured ZMP minus the pattern's ZMP reference along x (the initial heading: the log is
    in the start heading frame), for `window` after the push."""
    t = log["t"]
    keep = (t >= push_end - 1e-9) & (t <= push_end + window)
    error = log["zmp_measured"][keep, 0] - log["zmp_reference"][keep, 0]
    error = error[np.isfinite(error)]
    return float(error.max() - error.min()) if error.size else None


def stop_position(log: Log) -> float:
    """Where the COG ends up along the robot's initial heading (the log's x), relative to where it started."""
    return float(log["com_true"][-1, 0] - log["com_true"][0, 0])


def scenario_row(scenario: Scenario, summary: dict[str, Any], log: Log, walk: Log) -> dict[str, Any]:
    row: dict[str, Any] = {"scenario": scenario.name, "side": scenario.side, "scale": scenario.scale,
                           "variant": scenario.variant, "recovered": summary["recovered"], "fell": summary["fell"],
                           "qp_failures": summary["qp_failures"], "steps_taken": summary.get("steps_taken"),
                           "capture_steps": summary.get("capture_steps"), "stop_m": stop_position(log),
                           "walk_stop_m": stop_position(walk)}
    row["stop_vs_walk_m"] = row["stop_m"] - row["walk_stop_m"]
    window = push_window(log)
    if window is None:
        return row
    start, end = window
    row.update(dv_mps=summary.get("dv_mps"), am_decay_s=summary.get("am_decay_s"),
               am_decay_vs_walk_s=am_decay_vs_walk(log, walk, start, end), zmp_p2p_m=summary.get("zmp_p2p_m"),
               zmp_error_p2p_m=zmp_error_peak_to_peak(log, end), step_extension_m=summary.get("step_extension_m"),
               push_start_s=start, push_end_s=end)
    if summary["fell"]:   # what a falling robot's momentum and ZMP do says nothing about recovery
        row.update(am_decay_s=None, am_decay_vs_walk_s=None, zmp_p2p_m=None, zmp_error_p2p_m=None)
    return row


def checks(rows: Sequence[dict[str, Any]], scales: Sequence[float]) -> dict[str, bool]:
    """The issue's claims, measured: paper-size pushes recovered; the regulator shortens the push's angular
    momentum in every scenario (a fall has no decay time: the claim fails there); the back push extends the
    step."""
    pushed = [r for r in rows if r["side"] is not None]
    paper_size = [r for r in pushed if r["scale"] == min(scales)]
    by_key = {(r["side"], r["scale"], r["variant"]): r for r in pushed}

    def shorter(key: str) -> bool:
        pairs = [(by_key[(s, k, "full")].get(key), by_key[(s, k, "no-regulator")].get(key))
                 for s, k, v in by_key if v == "full" and (s, k, "no-regulator") in by_key]
        return bool(pairs) and all(a is not None and b is not None and a < b for a, b in pairs)

    back = [r for r in pushed if r["side"] == "back" and r["variant"] == "full"]
    return {"paper_size_all_recovered": bool(paper_size) and all(r["recovered"] for r in paper_size),
            "regulator_shortens_am_decay": shorter("am_decay_s"),
            "regulator_shortens_am_decay_vs_walk": shorter("am_decay_vs_walk_s"),
            "back_push_extends_step": bool(back) and all((r.get("step_extension_m") or 0.0) > 0.0 for r in back)}


# --- figures ---------------------------------------------------------------------------------
def plot_scenario(logs: dict[str, Log], title: str, push: tuple[float, float], path: Path,
                  before: float = 3.0) -> Path:
    """Figs. 12-15 style for one push: (a) measured ZMP x with its reference, (b) angular momentum about the
    COG (pitch axis, true), (c) COG x and the feet's x (the footsteps) in the sagittal plane."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(9.0, 9.0), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    ax_zmp, ax_am, ax_com = figure.subplots(3, 1, sharex=True)
    for variant, log in logs.items():
        t = log["t"]
        keep = t >= push[0] - before
        colour = COLOURS.get(variant, "tab:green")
        ax_zmp.plot(t[keep], log["zmp_measured"][keep, 0], color=colour, lw=1.1, label=f"measured ZMP ({variant})")
        ax_am.plot(t[keep], log["am_true"][keep, 1], color=colour, lw=1.3, label=f"L_y ({variant})")
        ax_com.plot(t[keep], log["com_true"][keep, 0], color=colour, lw=1.5, label=f"COG x ({variant})")
        for i, style in enumerate(("-", "--")):
            ax_com.plot(t[keep], log["feet"][keep, i, 0], color=colour, lw=0.8, ls=style, alpha=0.7,
                        label=f"{'left' if i == 0 else 'right'} foot x ({variant})")
        if variant == "full":
            ax_zmp.plot(t[keep], log["zmp_reference"][keep, 0], color="0.2", lw=1.0, ls=":", label="ZMP reference")
    for ax in (ax_zmp, ax_am, ax_com):
        ax.axvspan(push[0], push[1], color="tab:red", alpha=0.2, label="push")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best", ncol=2)
    ax_zmp.set_ylabel("x [m]")
    ax_zmp.set_title("(a) measured ZMP and its reference (sagittal)")
    ax_am.set_ylabel("L_y [kg m²/s]")
    ax_am.set_title("(b) angular momentum about the COG, pitch axis (simulator truth)")
    ax_com.set_ylabel("x [m]")
    ax_com.set_xlabel("time [s]")
    ax_com.set_title("(c) COG and footsteps in the sagittal plane (sole centres, truth)")
    figure.suptitle(title)
    figure.savefig(path)
    return path


# --- report ------------------------------------------------------------------------------------
def _fmt(value: Any, scale: float = 1.0, digits: int = 2, unit: str = "") -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return f"{value * scale:.{digits}f}{unit}"


def _paper_column(row: dict[str, Any], paper: PaperValues) -> str:
    decay = f"AM back to 0 in {paper.am_decay_s[0]:g}-{paper.am_decay_s[1]:g} s"
    if row["side"] == "back":
        return (f"{decay}; step +{paper.back_extension_m * 1e3:.0f} mm; stops at {paper.back_stop_m * 1e3:.0f} mm, "
                f"{paper.back_stop_past_reference_m * 1e3:.0f} mm past the ZMP reference")
    return f"{decay}; stops at {paper.front_stop_m * 1e3:.0f} mm"


def _start_note(summary: dict[str, Any]) -> str:
    yaw, (x, y) = summary.get("yaw_deg", 0.0), summary.get("start_position_m", (0.0, 0.0))
    if yaw == 0.0 and x == 0.0 and y == 0.0:
        return ""
    return f" (yaw {yaw:g}° about world z, base starting at ({x:g}, {y:g}) m)"


def report_text(summary: dict[str, Any], paper: PaperValues) -> str:
    s = summary["settings"]
    lines = [
        "# wbc-push reproduce: the paper's §III on the robot",
        "",
        f"Robot `{summary['robot']}`, task file `{summary['tasks']}`: {s['steps']} steps of "
        f"{s['step_length_m'] * 1e3:.0f} mm, {s['single_support_s']:g} s single + {s['double_support_s']:g} s double "
        f"support. Pelvis pushes of ΔV = {s['paper_dv_mps']:.3f} m/s × {', '.join(f'{k:g}' for k in s['scales'])} "
        f"(the paper's {s['paper_force_n']:g} N × {s['paper_duration_s']:g} s on {s['paper_mass_kg']:g} kg) for "
        f"{s['paper_duration_s']:g} s, starting {s['push_in_single_support'] * 100:.0f} % into the second step's "
        f"single support; front = backward, back = forward along the robot's initial heading{_start_note(summary)}.",
        "",
        "Columns: AM decay = |L| about the COG below 10 % of its peak since the push, for good (walking has "
        "angular momentum of its own, so this ends near the end of the walk); AM decay vs walk = the same on "
        "L − L(unpushed walk of the same variant); ZMP error p2p = peak-to-peak of measured − reference ZMP "
        f"(x) over {ZMP_WINDOW_S:g} s after the push; stop = final COG x (along the initial heading) from its "
        "start (the unpushed walk's "
        "beside it).",
        "",
        "| scenario | recovered | AM decay [s] | AM decay vs walk [s] | ZMP error p2p [mm] | step extension [mm] "
        "| stop [mm] (walk) | capture steps | paper |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in summary["rows"]:
        if row["side"] is None:
            continue
        lines.append(
            f"| {row['scenario']} | {_fmt(row['recovered'])} | {_fmt(row.get('am_decay_s'))} | "
            f"{_fmt(row.get('am_decay_vs_walk_s'))} | {_fmt(row.get('zmp_error_p2p_m'), 1e3, 0)} | "
            f"{_fmt(row.get('step_extension_m'), 1e3, 0)} | {_fmt(row['stop_m'], 1e3, 0)} "
            f"({_fmt(row['walk_stop_m'], 1e3, 0)}) | {row.get('capture_steps')} | {_paper_column(row, paper)} |")
    lines += ["", "## Checks", ""]
    for name, ok in summary["checks"].items():
        lines.append(f"- {name.replace('_', ' ')}: **{'yes' if ok else 'no'}**")
    lines += ["", "## Figures", ""]
    for figure in summary["figures"]:
        lines += [f"![{Path(figure).stem}]({Path(figure).name})", ""]
    lines.append(f"Wall time {summary['wall_s']:.0f} s with {summary['workers']} worker(s).")
    return "\n".join(lines) + "\n"


def run_reproduce(robot: str = "g1", tasks: str = "paper", out_dir: Path = Path("out/reproduce"), workers: int = 2,
                  progress: bool = True, scales: Sequence[float] | None = None, steps: int | None = None,
                  yaw_deg: float = 0.0, start_position: tuple[float, float] = (0.0, 0.0)) -> dict:
    """Run every scenario (in `workers` processes), write `out_dir/report.md`, the figures and
    `summary.json`; return the summary. `scales` and `steps` override the task file's (for quick runs). Every
    trial starts the robot at heading `yaw_deg` (about world z) with its base at `start_position`."""
    started = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    task_config = load_tasks(tasks)
    settings = load_reproduce_settings(task_config)
    if scales is not None or steps is not None:
        from dataclasses import replace

        settings = replace(settings, scales=tuple(scales) if scales is not None else settings.scales,
                           steps=steps if steps is not None else settings.steps)
    todo = scenarios(settings)
    results: dict[Scenario, tuple[dict[str, Any], Log]] = {}
    stream = sys.stderr if progress else None
    with ProcessPoolExecutor(max(1, min(workers, len(todo)))) as pool:
        futures = [pool.submit(_run, sc, trial_spec(sc, settings, robot, tasks, task_config, yaw_deg, start_position))
                   for sc in todo]
        for done, future in enumerate(as_completed(futures), start=1):
            scenario, summary, log, wall = future.result()
            results[scenario] = (summary, log)
            if stream is not None:
                outcome = "fell" if summary["fell"] else ("recovered" if summary["recovered"] else "stood, not at rest")
                print(f"reproduce: {done}/{len(todo)} {scenario.name}: {outcome} ({wall:.0f} s, "
                      f"elapsed {time.perf_counter() - started:.0f} s)", file=stream, flush=True)
    walks = {sc.variant: results[sc][1] for sc in todo if sc.side is None}
    rows = [scenario_row(sc, results[sc][0], results[sc][1], walks[sc.variant]) for sc in todo]
    figures = []
    for scale in settings.scales:
        for side in SIDES:
            logs = {v: results[Scenario(side, scale, v)][1] for v in VARIANTS}
            window = push_window(logs["full"])
            if window is None:
                continue
            title = f"{side} push, ΔV {settings.paper_dv * scale:.3f} m/s (×{scale:g} the paper's)"
            figures.append(str(plot_scenario(logs, title, window, out_dir / f"{side}_x{scale:g}.png")))
    g = task_config.gait
    summary = {
        "robot": robot, "tasks": str(task_config.path), "out_dir": str(out_dir), "workers": workers,
        "yaw_deg": float(yaw_deg), "start_position_m": [float(start_position[0]), float(start_position[1])],
        "settings": {"paper_force_n": settings.paper_force, "paper_duration_s": settings.paper_duration,
                     "paper_mass_kg": settings.paper_mass, "paper_dv_mps": settings.paper_dv,
                     "scales": list(settings.scales), "steps": settings.steps,
                     "push_in_single_support": settings.push_in_single_support,
                     "step_length_m": g.step_length, "single_support_s": g.single_support,
                     "double_support_s": g.double_support},
        "rows": rows, "checks": checks(rows, settings.scales), "figures": figures,
        "paper": {"am_decay_s": list(settings.paper.am_decay_s), "back_extension_m": settings.paper.back_extension_m,
                  "front_stop_m": settings.paper.front_stop_m, "back_stop_m": settings.paper.back_stop_m,
                  "back_stop_past_reference_m": settings.paper.back_stop_past_reference_m},
    }
    summary["wall_s"] = round(time.perf_counter() - started, 1)
    summary["report"] = str(out_dir / "report.md")
    atomic_write_text(out_dir / "report.md", report_text(summary, settings.paper))
    atomic_write_text(out_dir / "summary.json", json_text(summary, indent=2))
    if stream is not None:
        print(f"reproduce: {len(todo)} trials in {summary['wall_s']:.0f} s, report {summary['report']}", file=stream,
              flush=True)
    return summary
