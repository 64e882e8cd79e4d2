"""The regulator's trade-off: angular-momentum decay against ZMP excursion, swept over its task weight.

    .venv/bin/python examples/regulator_tradeoff.py [--robot g1] [--tasks default] [--weights 0.3,1,3,10,30]
        [--frequencies HZ,...] [--directions 0,90,180] [--dv 0.2] [--noise] [--workers 2] [--plot FILE.png]
        [--json]

Issue 3 asks of the angular-momentum regulator (eq. 7) what the paper's Fig. 12 shows: after a standing
pelvis push, `am_decay_s` (until |L| about the COG stays under 10 % of its peak) at least 30 % shorter and
`zmp_p2p_m` (the true ZMP's peak-to-peak along the push, after it) at least 30 % smaller than without the
regulator. This sweeps what sets the regulator's strength in the whole-body QP: the weight of its
centroidal angular-momentum task (`[wbc.angular_momentum] weight`) and, optionally, its natural frequency
(`[regulator] natural_frequency_hz`). Everything else is the task file's (`--tasks`, default `default`).

Per (setting, direction) it runs the full controller and, once per direction, `--variant no-regulator`,
and reports the relative changes (full − no-regulator) / no-regulator of both metrics. `--plot` draws them
as a scatter (x: AM decay change, y: ZMP change, one point per setting and direction) with the issue's
target quadrant: a point there meets both claims.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from push_evaluation import relative_change  # examples/, beside this script

from wbc_push.config import ConfigError
from wbc_push.extras import MissingExtraError, require
from wbc_push.robot import load_robot
from wbc_push.sim.trial import PushRequest, TrialSpec, run_trial
from wbc_push.taskfile import TaskConfig, load_tasks

PUSH_BODY = "pelvis"
PUSH_DURATION_S = 0.1
TARGET_CHANGE = -0.30      # issue 3: both metrics at least 30 % lower with the regulator


@dataclasses.dataclass(frozen=True)
class Setting:
    """One regulator setting; None keeps the task file's value."""

    weight: float | None = None
    frequency_hz: float | None = None

    def label(self) -> str:
        parts = [f"weight {self.weight:g}" if self.weight is not None else "weight (file)"]
        if self.frequency_hz is not None:
            parts.append(f"f_n {self.frequency_hz:g} Hz")
        return ", ".join(parts)


def apply_setting(tasks: TaskConfig, setting: Setting) -> TaskConfig:
    """The task configuration with the setting's regulator weight and natural frequency."""
    if setting.weight is not None:
        tasks = tasks.with_controller(wbc=dataclasses.replace(tasks.wbc, angular_momentum_weight=setting.weight))
    if setting.frequency_hz is not None:
        tasks = tasks.with_controller(
            regulator=dataclasses.replace(tasks.regulator, natural_frequency_hz=setting.frequency_hz))
    return tasks


def meets_target(am_change: float | None, zmp_change: float | None, target: float = TARGET_CHANGE) -> bool:
    return am_change is not None and zmp_change is not None and am_change <= target and zmp_change <= target


def _trial(job: tuple[str, str, str, float, float, bool, int, Setting | None]) -> dict[str, Any]:
    robot, tasks_name, variant, direction, dv, noise, seed, setting = job
    tasks = load_tasks(tasks_name)
    if setting is not None:
        tasks = apply_setting(tasks, setting)
    spec = TrialSpec(robot=robot, tasks=tasks_name, variant=variant, gait="stand",
                     push=PushRequest(PUSH_BODY, direction, dv, PUSH_DURATION_S), seed=seed, noise=noise)
    result = run_trial(spec, tasks=tasks)
    return {"fell": bool(result.fell), "am_decay_s": result.metrics.get("am_decay_s"),
            "zmp_p2p_m": result.metrics.get("zmp_p2p_m")}


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got '{text}'") from exc


def pct(x: float | None) -> str:
    return "   —" if x is None else f"{100 * x:+5.0f}%"


def sec(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f}"


def mm(x: float | None) -> str:
    return "—" if x is None else f"{1000 * x:.1f}"


def plot(rows: Sequence[dict[str, Any]], path: str, target: float = TARGET_CHANGE) -> None:
    matplotlib = require("matplotlib", "--plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5.5))
    settings = list(dict.fromkeys(r["setting"] for r in rows))
    markers = {d: m for d, m in zip(sorted({r["direction_deg"] for r in rows}), "os^vD<>p*h", strict=False)}
    cmap = plt.get_cmap("viridis", max(len(settings), 2))
    for r in rows:
        if r["am_change"] is None or r["zmp_change"] is None:
            continue
        ax.scatter(100 * r["am_change"], 100 * r["zmp_change"], color=cmap(settings.index(r["setting"])),
                   marker=markers[r["direction_deg"]], s=50, edgecolor="k", linewidth=0.4)
    for i, s in enumerate(settings):
        ax.scatter([], [], color=cmap(i), label=s)
    for d, m in markers.items():
        ax.scatter([], [], color="w", edgecolor="k", marker=m, label=f"{d:g}°")
    x0, y0 = ax.get_xlim()[0], ax.get_ylim()[0]
    ax.fill_between([min(x0, 100 * target - 10), 100 * target], min(y0, 100 * target - 10), 100 * target,
                    color="tab:green", alpha=0.15, label="issue 3 target (both ≤ −30 %)")
    ax.axhline(0, color="0.6", lw=0.8)
    ax.axvline(0, color="0.6", lw=0.8)
    ax.set_xlabel("AM decay change vs no-regulator [%]")
    ax.set_ylabel("ZMP peak-to-peak change vs no-regulator [%]")
    ax.set_title("Angular-momentum regulator: decay against ZMP excursion")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="g1", help="robot file name or path (default: g1)")
    parser.add_argument("--tasks", default="default", help="task file name or path (default: default)")
    parser.add_argument("--weights", type=_floats, default=[0.3, 1.0, 3.0, 10.0, 30.0],
                        help="angular-momentum task weights to sweep (default 0.3,1,3,10,30)")
    parser.add_argument("--frequencies", type=_floats, default=None,
                        help="regulator natural frequencies [Hz] to sweep (default: the task file's)")
    parser.add_argument("--directions", type=_floats, default=[0.0, 90.0, 180.0],
                        help="push directions [deg] (default 0,90,180)")
    parser.add_argument("--dv", type=float, default=0.2, help="push ΔV [m/s] (default 0.2)")
    parser.add_argument("--noise", action="store_true", help="sensor noise on")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--plot", default=None, help="write the scatter plot here (PNG)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    args = parser.parse_args(argv)
    try:   # a wrong robot or task file fails here, with the loader's message, before any trial
        load_robot(args.robot)
        load_tasks(args.tasks)
    except ConfigError as exc:
        parser.error(str(exc))
    if args.plot:   # before the trials, not after them
        try:
            require("matplotlib", "--plot")
        except MissingExtraError as exc:
            parser.error(str(exc))
    if args.dv <= 0.0:
        parser.error(f"--dv must be > 0, got {args.dv}")
    if any(w < 0.0 for w in args.weights):
        parser.error(f"--weights must be >= 0 (a task weight), got {args.weights}")
    if args.frequencies is not None and any(f <= 0.0 for f in args.frequencies):
        parser.error(f"--frequencies must be > 0 Hz, got {args.frequencies}")
    settings = [Setting(w, f) for w in args.weights for f in (args.frequencies or [None])]
    common = (args.dv, args.noise, args.seed)
    jobs = [(args.robot, args.tasks, "no-regulator", d, *common, None) for d in args.directions]
    jobs += [(args.robot, args.tasks, "full", d, *common, s) for s in settings for d in args.directions]
    start = time.perf_counter()
    results: dict[tuple, dict[str, Any]] = {}
    with ProcessPoolExecutor(max(1, args.workers)) as pool:
        for i, (job, result) in enumerate(zip(jobs, pool.map(_trial, jobs), strict=True), 1):
            results[job] = result
            print(f"regulator_tradeoff: {i}/{len(jobs)} trials  {job[2]} {job[3]:g}°"
                  f"{'' if job[7] is None else '  ' + job[7].label()}  elapsed {time.perf_counter() - start:.0f} s",
                  file=sys.stderr, flush=True)
    rows = []
    for s in settings:
        for d in args.directions:
            base = results[(args.robot, args.tasks, "no-regulator", d, *common, None)]
            full = results[(args.robot, args.tasks, "full", d, *common, s)]
            am, zmp = (relative_change(full[k], base[k]) for k in ("am_decay_s", "zmp_p2p_m"))
            rows.append({"setting": s.label(), "weight": s.weight, "frequency_hz": s.frequency_hz,
                         "direction_deg": d, "fell": full["fell"] or base["fell"],
                         "am_decay_s": full["am_decay_s"], "am_decay_s_no_regulator": base["am_decay_s"],
                         "zmp_p2p_m": full["zmp_p2p_m"], "zmp_p2p_m_no_regulator": base["zmp_p2p_m"],
                         "am_change": am, "zmp_change": zmp, "meets_target": meets_target(am, zmp)})
    if args.plot:
        plot(rows, args.plot)
    report = {"command": " ".join(["examples/regulator_tradeoff.py", *(sys.argv[1:] if argv is None else argv)]),
              "dv_mps": args.dv, "noise": args.noise, "rows": rows,
              "settings_meeting_target_in_every_direction": [
                  s.label() for s in settings
                  if all(r["meets_target"] for r in rows if r["setting"] == s.label())],
              "wall_s": round(time.perf_counter() - start, 1)}
    if args.json:
        print(json.dumps(report))
        return 0
    print(f"{'setting':<24} {'dir':>5} {'AM decay [s]':>20} {'change':>7} {'ZMP p2p [mm]':>17} {'change':>7}")
    for r in rows:
        print(f"{r['setting']:<24} {r['direction_deg']:5.0f} "
              f"{sec(r['am_decay_s']):>9} / {sec(r['am_decay_s_no_regulator']):<8} {pct(r['am_change']):>7} "
              f"{mm(r['zmp_p2p_m']):>7} / {mm(r['zmp_p2p_m_no_regulator']):<7} {pct(r['zmp_change']):>7}"
              f"{'  FELL' if r['fell'] else ''}{'  meets both' if r['meets_target'] else ''}")
    met = report["settings_meeting_target_in_every_direction"]
    print(f"settings meeting both ≤ {100 * TARGET_CHANGE:.0f} % in every direction: {', '.join(met) or 'none'}")
    if args.plot:
        print(f"plot: {args.plot}")
    print(f"wall {report['wall_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
