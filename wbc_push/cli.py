"""The `wbc-push` command: stand, push and demo trials in MuJoCo.

Every argument is checked before anything runs (`parse_args`): numbers finite and in range, names of robots,
task files, variants, gaits and bodies known, paths usable. A bad one ends the command with one line,
`wbc-push <command>: --<argument>: <what is allowed> (got <what was given>)`, and exit status 2; so does a
bad robot or task file (the line names the file, the key and what was expected). No traceback reaches the
user for bad input; an unexpected error (a bug) prints one line and exits with 1, and with `--debug` its
traceback.

Every subcommand takes `--json` to print exactly one JSON object on stdout, strict JSON (no NaN or Infinity:
a value that is not a number is `null`, with a sibling key `<key>_note` saying what it was, see
`wbc_push.output`); an error then prints `{"error": <the line>, "exit_status": 2, ...}` on stdout as well.
Otherwise a command prints a short human-readable summary. Every command that runs trials takes `--yaw DEG`
and `--start-x M --start-y M`: the robot starts at that heading and place, push directions are relative to its
initial heading, and what is measured is in the start heading frame.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from wbc_push.config import KIND_NAMES, ConfigError, resolve_data_file, shipped_names
from wbc_push.envelope import EXECUTORS
from wbc_push.extras import MissingExtraError, missing_extra
from wbc_push.gait import stride_phase
from wbc_push.output import json_text
from wbc_push.robot import RobotSpec, load_robot
from wbc_push.sim.trial import GAITS, PushRequest, TrialResult, TrialRun, TrialSpec, run_trial
from wbc_push.taskfile import TaskConfig, load_tasks, task_table
from wbc_push.variants import VARIANTS, can_walk

PROG = "wbc-push"
COMMANDS = ("stand", "walk", "push", "demo", "reproduce", "envelope", "trials", "tune", "run", "sim-robot")
TRANSPORTS = ("udp", "dds")
MAX_PORT = 65_535
MAX_DOMAIN = 232                 # DDS domain ids (the RTPS port mapping allows 0..232)
# Ranges of the arguments that no robot or task file sets: what the commands can run, not tuning.
ANGLE_LIMIT_DEG = 360.0          # --yaw, --direction: degrees in [-360, 360]
START_LIMIT_M = 1.0e4            # --start-x, --start-y: within 10 km of the origin (the floor is a plane)
MAX_STEPS = 10_000               # --steps: a walk of at most this many steps
MAX_SEED = 2**32 - 1             # --seed: numpy's usual seed range
MAX_SEEDS = 1_000                # --seeds: seeds per envelope cell
MAX_WORKERS = 1_024              # --workers
MAX_DIRECTIONS = 360             # --directions: at most one per degree
MAX_CONTROL_RATE_HZ = 10_000.0   # --rate: the robot file's sensors.control_rate_hz range
MAX_TRIALS = 1_000_000           # --n: trials of one `wbc-push trials` run
MAX_PUSH_DV = 10.0               # --dv (trials): m/s
MAX_DV_FRACTION = 5.0            # --dv-fraction: of the nominal dv_max
MAX_CANDIDATES = 100_000         # --trials (tune): candidates of one study
MAX_BATCH = 100_000              # --batch (tune): pushes per candidate


class UsageError(Exception):
    """A command line that cannot run: `argument` (an option, or "command"), what is `allowed` and what was
    given (`got`, None: nothing). `line()` is the one-line message."""

    def __init__(self, prog: str, argument: str, allowed: str, got: object = None) -> None:
        self.prog, self.argument, self.allowed, self.got = prog, argument, allowed, got
        super().__init__(self.line())

    def line(self) -> str:
        got = "" if self.got is None else f" (got {_shown(self.got)})"
        return _one_line(f"{self.prog}: {self.argument}: {self.allowed}{got}")

    def payload(self) -> dict:
        return {"error": self.line(), "exit_status": 2, "argument": self.argument, "allowed": self.allowed,
                "got": None if self.got is None else str(self.got)}


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _shown(value: object, limit: int = 80) -> str:
    """What was given, as typed: quoted when empty or with spaces or odd characters, cut to `limit`."""
    text = str(value)
    shown = text if text and text.isprintable() and not any(c.isspace() for c in text) else repr(text)
    return shown if len(shown) <= limit else shown[: limit - 1] + "…"


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as `UsageError`s (one line each) instead of a usage text and exit."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise _argparse_usage_error(self.prog, message)


def _argparse_usage_error(prog: str, message: str) -> UsageError:
    message = _one_line(message)
    argument = r"argument (\S+?)(?:/\S+)?"
    if m := re.fullmatch(argument + r": expected one argument", message):
        return UsageError(prog, _name(m[1]), "a value after it", "nothing")
    if m := re.fullmatch(argument + r": invalid choice: '(.*)' \(choose from (.*)\)", message):
        return UsageError(prog, _name(m[1]), f"one of {m[3].replace(chr(39), '')}", m[2])
    if m := re.fullmatch(r"the following arguments are required: (.*)", message):
        name = _name(m[1].split(", ")[0])
        if name == "command":
            return UsageError(prog, name, f"one of {', '.join(COMMANDS)}", "nothing")
        return UsageError(prog, name, "required (see --help)", "nothing")
    if m := re.fullmatch(argument + r": (.*)", message):
        return UsageError(prog, _name(m[1]), m[2])
    return UsageError(prog, "arguments", message)


def _name(argument: str) -> str:
    """An argument as argparse names it, as the messages name it: the subcommand's is "command"."""
    return "command" if argument.startswith("{") or argument == "command" else argument


def _print(payload: dict, as_json: bool, title: str) -> None:
    if as_json:
        print(json_text(payload))
        return
    print(title)
    for key, value in payload.items():
        if isinstance(value, dict):
            print(f"  {key}")
            for sub, inner in value.items():
                print(f"    {sub:<18} {f'{inner:.4f}' if isinstance(inner, float) else inner}")
            continue
        text = f"{value:.4f}" if isinstance(value, float) else str(value)
        print(f"  {key:<20} {text}")


def _start(args: argparse.Namespace) -> dict:
    """The start pose as `TrialSpec` keywords."""
    return {"yaw_deg": args.yaw, "start_position": (args.start_x, args.start_y)}


def _start_payload(args: argparse.Namespace) -> dict:
    return {"yaw_deg": args.yaw, "start_position_m": [args.start_x, args.start_y]}


def cmd_stand(args: argparse.Namespace) -> int:
    result = run_trial(TrialSpec(robot=args.robot, tasks=args.tasks, variant=args.variant,
                                 duration=args.duration, control_rate_hz=args.rate, noise=args.noise,
                                 ankle_ft=True if args.ankle_ft else None, **_start(args)))
    payload = {"fell": result.fell, "duration_s": round(result.duration_s, 6),
               "max_pelvis_drift_m": result.max_pelvis_drift_m, "qp_failures": result.qp_failures,
               "ticks": result.ticks, "push_detections": result.metrics["push_detections"], **_start_payload(args)}
    if result.fell:
        payload["fall_time_s"] = result.fall_time
    _print(payload, args.json, f"stand: {args.robot}, variant {args.variant}")
    return 0


def cmd_walk(args: argparse.Namespace) -> int:
    result = run_trial(TrialSpec(robot=args.robot, tasks=args.tasks, variant=args.variant, gait="walk",
                                 steps=args.steps, seed=args.seed, control_rate_hz=args.rate, noise=args.noise,
                                 ankle_ft=True if args.ankle_ft else None, **_start(args)))
    m = result.metrics
    payload = {"fell": result.fell, "steps_taken": m["steps_taken"], "distance_m": m["distance_m"],
               "travel_heading_deg": m["travel_heading_deg"], "com_tracking_rms_m": m["com_tracking_rms_m"],
               "qp_failures": result.qp_failures, "duration_s": round(result.duration_s, 6),
               "fall_time_s": result.fall_time, **_start_payload(args)}
    _print(payload, args.json, f"walk: {args.robot}, {args.steps} steps, task file {args.tasks}")
    return 0


def push_payload(result: TrialResult, push: PushRequest) -> dict:
    m = result.metrics
    return {"recovered": result.recovered, "fell": result.fell, "dv_mps": push.dv,
            "direction_deg": push.direction_deg, "bound_dv0_mps": result.bound_dv0_mps,
            "qp_failures": result.qp_failures, "fall_time_s": result.fall_time,
            "final_com_speed_mps": result.final_com_speed_mps, "estimator": m.get("estimator"),
            "detection": m.get("detection"), "am_decay_s": m.get("am_decay_s"), "zmp_p2p_m": m.get("zmp_p2p_m"),
            "steps_taken": m.get("steps_taken"), "step_extension_m": m.get("step_extension_m"),
            "bound_dv1_mps": m.get("bound_dv1_mps"), "bound_dvN_mps": m.get("bound_dvN_mps"),
            **({"capture_steps": m.get("capture_steps"), "goal_error_m": m.get("goal_error_m"),
                "distance_m": m.get("distance_m")} if "goal_error_m" in m else {})}


def cmd_push(args: argparse.Namespace) -> int:
    push = PushRequest(args.body, args.direction, args.dv, args.push_duration)
    run = TrialRun(TrialSpec(robot=args.robot, tasks=args.tasks, variant=args.variant, gait=args.gait,
                             push=push, seed=args.seed, control_rate_hz=args.rate, noise=args.noise,
                             ankle_ft=True if args.ankle_ft else None, phase=args.phase, steps=args.steps,
                             reality=args.profile, trial_seed=args.trial_seed, reality_off=tuple(args.without),
                             **_start(args)),
                   keep_log=bool(args.log))
    result = run.finish()
    if args.log:
        result.save_log(args.log)       # atomically: a kill leaves no log or a whole one
    payload = {**push_payload(result, push), **_start_payload(args)}
    params = run.sim.reality_params
    if params is not None:
        # the trial's reality: what `wbc-push trials` writes in its row (the same numbers, bit for bit)
        payload.update({"profile": args.profile, "trial_seed": args.trial_seed,
                        "stale_inputs": run.controller.stats.stale_inputs})
        if args.json:
            payload["reality"] = params.columns()
    _print(payload, args.json, f"push: {args.robot}, {args.dv} m/s toward {args.direction}°, variant {args.variant}"
           + (f", reality {args.profile} trial seed {args.trial_seed}" if params is not None else ""))
    return 0


def cmd_trials(args: argparse.Namespace) -> int:
    from wbc_push.analysis.trials_report import write_trials_report
    from wbc_push.trials import CSV_NAME, TrialsPlan, nominal_envelope, read_trials_csv, run_trials

    nominal = nominal_envelope(args.envelope, args.gait, args.variant) if args.envelope else ()
    plan = TrialsPlan(robot=args.robot, tasks=args.tasks, profile=args.profile, variant=args.variant, gait=args.gait,
                      n=args.n, first_seed=args.first_seed, directions=tuple(args.directions),
                      phases=tuple(args.phases) if args.gait == "walk" else (0.0,),
                      dv_fractions=tuple(args.dv_fraction or ()), dv_values=tuple(args.dv or ()),
                      nominal_dv_max=nominal, body=args.body, push_duration=args.push_duration, steps=args.steps,
                      without=tuple(args.without))
    for phase in plan.phases:            # every drawn push has its nominal dv_max, before anything runs
        for direction in plan.directions:
            if plan.dv_fractions:
                plan.dv_max(phase, direction)
    # falls are the point of the trials: the controller's warnings would bury the progress lines
    logging.getLogger("wbc_push").setLevel(logging.ERROR)
    out = Path(args.out)
    if args.compare is not None:
        return _compare_trials(args, plan, out)
    resumed = len(read_trials_csv(out / CSV_NAME)) if args.resume else 0
    started = time.monotonic()
    rows = run_trials(plan, out, resume=args.resume, workers=args.workers, executor=args.executor,
                      scheduler=args.scheduler, progress=not args.json)
    elapsed = time.monotonic() - started
    report = write_trials_report(out, rows, plan, elapsed_s=elapsed, workers=args.workers, resumed=resumed,
                                 envelope=args.envelope)
    if args.json:
        print(json_text({**report, "csv": str(out / CSV_NAME), "elapsed_s": round(elapsed, 1)}))
    else:
        print(f"{report['recovered']}/{report['trials']} recovered: {100 * report['success']:.1f} % "
              f"(Wilson 95 %: {100 * report['wilson_low']:.1f}-{100 * report['wilson_high']:.1f} %); "
              f"{elapsed:.0f} s; {out / CSV_NAME}, {report['report']}")
    return 0


def _compare_trials(args: argparse.Namespace, plan, out: Path) -> int:
    """`trials --compare B`: the same seeds (the same robots and pushes) with --tasks (OUT/tasks) and with B
    (OUT/compare), each with its report, then OUT/comparison.md side by side."""
    import dataclasses

    from wbc_push.analysis.trials_report import write_comparison, write_trials_report
    from wbc_push.trials import CSV_NAME, read_trials_csv, run_trials

    results = []
    for label, tasks in (("tasks", args.tasks), ("compare", args.compare)):
        sub_plan = dataclasses.replace(plan, tasks=tasks)
        folder = out / label
        resumed = len(read_trials_csv(folder / CSV_NAME)) if args.resume else 0
        started = time.monotonic()
        if not args.json:
            print(f"trials: {label} = {tasks}, into {folder}", file=sys.stderr, flush=True)
        rows = run_trials(sub_plan, folder, resume=args.resume, workers=args.workers, executor=args.executor,
                          scheduler=args.scheduler, progress=not args.json)
        elapsed = time.monotonic() - started
        write_trials_report(folder, rows, sub_plan, elapsed_s=elapsed, workers=args.workers, resumed=resumed,
                            envelope=args.envelope)
        results.append((tasks, rows, elapsed))
    summary = write_comparison(out, plan, results, envelope=args.envelope)
    if args.json:
        print(json_text(summary))
    else:
        for side in summary["files"]:
            print(f"{side['tasks']}: {side['recovered']}/{side['trials']} recovered: {100 * side['success']:.1f} % "
                  f"(Wilson 95 %: {100 * side['wilson_low']:.1f}-{100 * side['wilson_high']:.1f} %); "
                  f"{side['elapsed_s']:.0f} s")
        print(f"paired: {summary['only_first']} recovered only with {args.tasks}, {summary['only_second']} only "
              f"with {args.compare} (exact McNemar p = {summary['mcnemar_p']:.3g}); {summary['report']}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from wbc_push.extras import require

    require("optuna", "wbc-push tune")
    import wbc_push.analysis.tune_report  # noqa: F401  (the report's matplotlib: missing, say so before the study)
    from wbc_push.tune import TuneSettings, run_study, validation_commands

    settings = TuneSettings(space=args.space, study=args.study, storage=args.storage, out_dir=Path(args.out),
                            trials=args.trials, batch=args.batch, robot=args.robot, profile=args.profile,
                            multi=args.multi, workers=args.workers, executor=args.executor,
                            scheduler=args.scheduler, nominal=args.nominal, envelopes=tuple(args.envelope or ()),
                            sampler_seed=args.sampler_seed)
    # falls are what the candidates are scored on: the controller's warnings would bury the progress lines
    logging.getLogger("wbc_push").setLevel(logging.ERROR)
    summary = run_study(settings, command=args.command_line, progress=not args.json)
    if args.json:
        print(json_text(summary))
        return 0
    print(f"study '{args.study}': {summary['candidates']}/{args.trials} candidates, best #{summary['best']}"
          + (f" score {summary['best_score']:.4f}" if "best_score" in summary else "")
          + f"; {summary['elapsed_s']:.0f} s; tuned file {summary['tuned']}; report {summary['report']}")
    if summary["tuned"]:
        for line in validation_commands(settings, Path(summary["tuned"])):
            print(f"held-out validation: {line}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from wbc_push.analysis.demo import run_demo

    report = run_demo(robot=args.robot, tasks=args.tasks, out_dir=Path(args.out), video=not args.no_video,
                      progress=not args.json, **_start(args))
    if args.json:
        print(json_text(report))
    else:
        print(f"demo report written to {Path(args.out).resolve() / 'report.md'}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from wbc_push.analysis.reproduce import run_reproduce

    summary = run_reproduce(robot=args.robot, tasks=args.tasks, out_dir=Path(args.out), workers=args.workers,
                            progress=not args.json, **_start(args))
    if args.json:
        print(json_text(summary))
    else:
        print(f"reproduce report written to {Path(summary['report']).resolve()}")
        for name, ok in summary["checks"].items():
            print(f"  {name}: {'yes' if ok else 'no'}")
    return 0


def cmd_envelope(args: argparse.Namespace) -> int:
    from wbc_push.analysis.envelope_plots import swing_phase_table, text_table, write_figures, write_summary
    from wbc_push.envelope import (
        TrialCellEvaluator,
        directions,
        make_cells,
        read_envelope_csv,
        row_key,
        run_envelope,
    )
    variants, phases = args.variants, args.phases
    cells = make_cells(variants, args.gait, args.directions, phases, yaw_deg=args.yaw)
    seeds = tuple(range(args.seeds)) if args.noise else (0,)
    if args.seeds > 1 and not args.noise:
        # MuJoCo is deterministic: without sensor noise seed k's trial is seed 0's, bit for bit
        print(f"envelope: without --noise every seed runs the same trial; running seed 0 only "
              f"(not {args.seeds})", file=sys.stderr, flush=True)
    evaluate = TrialCellEvaluator(robot=args.robot, tasks=args.tasks, body=args.body,
                                  push_duration=args.push_duration, seeds=seeds,
                                  tolerance=args.tolerance, high=args.high, steps=args.steps, noise=args.noise,
                                  start_position=(args.start_x, args.start_y))
    # falls are the point of an envelope: their QP warnings would bury the progress lines
    logging.getLogger("wbc_push").setLevel(logging.ERROR)
    out = Path(args.out)
    wanted = {c.key for c in cells}
    resumed = sum(1 for r in read_envelope_csv(out / "envelope.csv") if row_key(r) in wanted) if args.resume else 0
    started = time.monotonic()
    # The regulator acts only while the feet take a push in place (walking: never), so the no-regulator
    # controller's threshold is near the full one's: its search starts there (same answer, fewer trials).
    start_from = {} if args.independent_searches else {"no-regulator": "full"}
    rows = run_envelope(cells, evaluate, args.out, resume=args.resume, workers=args.workers,
                        executor=args.executor, scheduler=args.scheduler, start_from=start_from)
    elapsed = time.monotonic() - started
    figures = write_figures(rows, out)
    command = (f"wbc-push envelope --robot {args.robot} --tasks {args.tasks} --gait {args.gait} "
               f"--variants {','.join(variants)} --directions {args.directions}"
               + ((f" --swing-phases {','.join(f'{p:g}' for p in args.swing_phases)}" if args.swing_phases else
                   f" --phases {','.join(f'{p:g}' for p in phases)}") if args.gait == "walk" else "")
               + f" --seeds {args.seeds}{' --noise' if args.noise else ''} --body {args.body}"
               f" --push-duration {args.push_duration} --high {args.high}"
               f" --tolerance {args.tolerance} --workers {args.workers} --executor {args.executor}"
               + (" --independent-searches" if args.independent_searches else "")
               + (f" --scheduler {args.scheduler}" if args.scheduler else "")
               + f" --yaw {args.yaw:g} --start-x {args.start_x:g} --start-y {args.start_y:g} --out {args.out}")
    notes = [f"robot {args.robot}, task file {args.tasks}, gait {args.gait}, push on {args.body} for "
             f"{args.push_duration} s; ΔV bisected in [0, {args.high}] m/s to {args.tolerance} m/s, "
             f"{len(seeds)} seed(s)" + (" (sensor noise of the task file's [sim.noise], one draw per seed)"
                                        if args.noise else " (no sensor noise)")
             + ("" if args.independent_searches or not {"full", "no-regulator"} <= set(variants) else
                "; no-regulator cells search from the full controller's dv_max on the bisection's grid (the same "
                "answer when recovery is monotone in ΔV, in fewer trials)"),
             "directions: " + ", ".join(f"{d:g}°" for d in directions(args.directions))
             + " (360/N apart, relative to the robot's initial heading: 0° = forward, 90° = left)",
             f"start: yaw {args.yaw:g}° about world z (0° = facing +x), base at x {args.start_x:g} m, "
             f"y {args.start_y:g} m (the CSV's yaw_deg column; a resumed run at another yaw runs its own cells)",
             f"wall time of this run: {elapsed:.0f} s on {args.workers} worker(s)"
             + (f"; {resumed} of {len(cells)} cells resumed from an earlier run" if resumed else "")]
    sections = []
    if args.gait == "walk":
        gait = load_tasks(args.tasks).gait
        sections.append(("By support foot", "Each walking cell by the foot it stood on when the push began and the "
                         "fraction of that single support; inward = toward the stance foot's side.\n\n"
                         + swing_phase_table(rows, gait.single_support, gait.double_support)))
    summary = write_summary(out, rows, figures, command, notes, sections)
    if args.json:
        print(json_text({"rows": rows, "csv": str(out / "envelope.csv"), "summary": str(summary),
                         "figures": [str(f) for f in figures], "elapsed_s": round(elapsed, 1),
                         **_start_payload(args)}))
    else:
        print(text_table(rows))
        print(f"\n{len(rows)} cells in {elapsed:.0f} s; {out / 'envelope.csv'}, {summary}")
    return 0


# --- the parser: structure only; every value is a string until `validate_args` ---------------------------

def _links(args: argparse.Namespace, robot: RobotSpec, side: str):
    """The transport of `run` (side "controller") or `sim-robot` (side "robot") from the command line."""
    if args.transport == "udp":
        from wbc_push.bridge.udp import UdpControllerLink, UdpRobotLink

        here, there = (args.controller_port, args.robot_port) if side == "controller" else \
            (args.robot_port, args.controller_port)
        cls = UdpControllerLink if side == "controller" else UdpRobotLink
        return cls(robot, listen=(args.host, here), peer=(args.host, there))
    try:
        from wbc_push.bridge.dds import DdsControllerLink, DdsRobotLink
    except ModuleNotFoundError as exc:          # the dds extra (cyclonedds) is not installed
        raise missing_extra(exc, "--transport dds") from exc
    cls = DdsControllerLink if side == "controller" else DdsRobotLink
    return cls(robot, domain=args.domain, interface=args.interface)


def _stream_summary(title: str, payload: dict, as_json: bool) -> None:
    if as_json:
        print(json_text(payload))
        return
    print(title)
    for key, value in payload.items():
        print(f"  {key:<22} {value}")


def cmd_run(args: argparse.Namespace) -> int:
    """The controller on a joint stream: the runner until SIGINT / SIGTERM (or --duration), then exit 0."""
    from wbc_push.bridge.config import load_runner_config
    from wbc_push.bridge.realtime import collect_young, quiet_gc, set_priority
    from wbc_push.bridge.runner import Runner, install_stop_signals
    from wbc_push.controller import PushRecoveryController

    logging.getLogger("wbc_push.bridge").setLevel(logging.INFO)
    robot, tasks = load_robot(args.robot), load_tasks(args.tasks)
    policy = set_priority(args.priority, args.cpu)     # before the transport: its threads inherit the policy
    link = _links(args, robot, "controller")

    runner = Runner(PushRecoveryController(robot, tasks.controller), link, load_runner_config(tasks),
                    between_ticks=collect_young)
    if args.walk is not None:
        runner.walk(args.walk, args.after)
    if args.stop_walk_after is not None:
        runner.stop_walking(args.stop_walk_after)
    install_stop_signals(runner)
    quiet_gc()
    try:
        report = runner.run(args.duration)
    finally:
        link.close()
    report = {"transport": args.transport, "scheduling": policy, **report}
    _stream_summary("wbc-push run", report, args.json)
    return 0


def cmd_sim_robot(args: argparse.Namespace) -> int:
    """Our MuJoCo world as a robot on a joint stream, in real time, until SIGINT / SIGTERM or --duration."""
    import signal

    from wbc_push.bridge.realtime import collect_young, quiet_gc, set_priority
    from wbc_push.sim.robot_process import SimRobot

    logging.getLogger("wbc_push.sim.robot_process").setLevel(logging.INFO)
    robot, tasks = load_robot(args.robot), load_tasks(args.tasks)
    policy = set_priority(args.priority, args.cpu)
    link = _links(args, robot, "robot")

    sim_robot = SimRobot(robot, tasks, link, tuple(args.push), noise=args.noise, seed=args.seed,
                         between_ticks=collect_young)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: sim_robot.request_stop())
    quiet_gc()
    try:
        report = sim_robot.run(args.duration)
    finally:
        link.close()
    _stream_summary("wbc-push sim-robot", {"transport": args.transport, "scheduling": policy, **report}, args.json)
    return 0


def _stream_options(p: argparse.ArgumentParser) -> None:
    _files(p)
    p.add_argument("--transport", default="udp", metavar="{" + ",".join(TRANSPORTS) + "}",
                   help="udp (our schema, docs/stream.md) or dds (Unitree's rt/lowcmd, rt/lowstate; the dds extra)")
    p.add_argument("--duration", default=None, metavar="S", help="stop after this many seconds (default: at a signal)")
    p.add_argument("--host", default="127.0.0.1", help="udp: the address both processes use (default 127.0.0.1)")
    p.add_argument("--robot-port", default="47001", metavar="PORT", help="udp: the robot listens here")
    p.add_argument("--controller-port", default="47002", metavar="PORT", help="udp: the controller listens here")
    p.add_argument("--domain", default="1", metavar="ID", help="dds: domain id (default 1, the simulator's; robot: 0)")
    p.add_argument("--interface", default="lo", help="dds: network interface (default lo)")
    p.add_argument("--priority", default=None, metavar="N",
                   help="run under SCHED_FIFO at priority N (1-99; needs CAP_SYS_NICE); default: the normal scheduler")
    p.add_argument("--cpu", default=None, metavar="N",
                   help="run on CPU N only (with --priority: one real-time loop per CPU, see docs/stream.md)")
    _output(p)


def _start_pose(p: argparse.ArgumentParser) -> None:
    p.add_argument("--yaw", default="0", metavar="DEG",
                   help="the robot's heading at start, degrees about world z in [-360, 360] (default 0: facing "
                        "+x); push directions and measurements are relative to it")
    p.add_argument("--start-x", default="0", metavar="M", help="start position of the base, world x (m)")
    p.add_argument("--start-y", default="0", metavar="M", help="start position of the base, world y (m)")


def _files(p: argparse.ArgumentParser, tasks: str = "default") -> None:
    p.add_argument("--robot", default="g1", help="robot file: a shipped name or a path (default g1)")
    p.add_argument("--tasks", default=tasks, help=f"task file: a shipped name or a path (default {tasks})")


def _output(p: argparse.ArgumentParser, json_help: str = "print one JSON object on stdout") -> None:
    p.add_argument("--json", action="store_true", help=json_help)
    p.add_argument("--debug", action="store_true", help="show the traceback of an unexpected error (a bug)")


def _executor_options(p: argparse.ArgumentParser, workers: str) -> None:
    """--workers, --executor and --scheduler: where a long run's trials go (`wbc_push.executors`)."""
    p.add_argument("--workers", default=workers, metavar="N", help=f"worker processes (default {workers})")
    p.add_argument("--executor", default="process", metavar="{" + ",".join(EXECUTORS) + "}",
                   help="process: local worker processes; dask: a Dask distributed cluster (the 'distributed' "
                        "extra), local unless --scheduler is given")
    p.add_argument("--scheduler", default=None,
                   help="Dask scheduler address (tcp://host:8786) of an existing cluster; --executor dask")


def _common(p: argparse.ArgumentParser) -> None:
    _files(p)
    p.add_argument("--variant", default="full", metavar="{" + ",".join(VARIANTS) + "}", help="controller variant")
    p.add_argument("--rate", default=None, metavar="HZ", help="control rate in Hz (default: the robot file's)")
    p.add_argument("--noise", action="store_true", help="add the task file's [sim.noise] to every sensor reading")
    p.add_argument("--ankle-ft", action="store_true",
                   help="simulate ankle force/torque sensors and estimate foot wrenches from them")
    _output(p)
    _start_pose(p)


def _without(p: argparse.ArgumentParser) -> None:
    p.add_argument("--without", default="", metavar="TABLES",
                   help="with --profile: switch off these comma-separated tables of it (imu, joint_torque, encoder, "
                        "latency, actuator, model), every other value drawn as without this")


def _gait(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gait", default="stand", metavar="{" + ",".join(GAITS) + "}", help="stand or walk")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (structure only: `parse_args` parses and validates)."""
    parser = _Parser(prog=PROG, description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="{" + ",".join(COMMANDS) + "}")

    stand = sub.add_parser("stand", help="stand still and report drift and QP health")
    _common(stand)
    stand.add_argument("--duration", default="10", metavar="S", help="seconds to stand, > 0 (default 10)")
    stand.set_defaults(func=cmd_stand)

    walk = sub.add_parser("walk", help="walk N steps forward and stop")
    _common(walk)
    walk.add_argument("--steps", default="10", metavar="N", help="steps forward before the closing step")
    walk.add_argument("--seed", default="0", metavar="N", help="sensor noise seed (with --noise)")
    walk.set_defaults(func=cmd_walk)

    push = sub.add_parser("push", help="one push trial")
    _common(push)
    _gait(push)
    push.add_argument("--body", default="pelvis", help="body the push is applied to (a link of the robot's URDF)")
    push.add_argument("--direction", default="0", metavar="DEG",
                      help="push direction in degrees, relative to the robot's initial heading (0 = forward, "
                           "90 = left)")
    push.add_argument("--dv", required=True, metavar="MPS", help="push size: impulse / total mass (m/s), >= 0")
    push.add_argument("--push-duration", default="0.1", metavar="S", help="seconds the force acts, > 0")
    push.add_argument("--seed", default="0", metavar="N", help="sensor noise seed (with --noise)")
    push.add_argument("--phase", default="0", metavar="F",
                      help="walking: push at this fraction of the stride, in [0, 1) (0 = start of the left single "
                           "support)")
    push.add_argument("--steps", default="6", metavar="N", help="walking: steps in the walk that is pushed")
    push.add_argument("--log", default=None, metavar="FILE.npz", help="write the per-tick trial log to this file")
    push.add_argument("--profile", default=None,
                      help="reality profile (a shipped name: default, sim2real; or a path): the simulated robot "
                           "lies as it says, drawn from --trial-seed (default: none, the model itself)")
    push.add_argument("--trial-seed", default="0", metavar="N",
                      help="with --profile: the seed of every drawn parameter and sample (a row of wbc-push trials)")
    _without(push)
    push.set_defaults(func=cmd_push)

    demo = sub.add_parser("demo", help="stand, take pushes from four sides, write a report")
    _files(demo)
    demo.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    demo.add_argument("--no-video", action="store_true", help="skip the rendered GIF")
    _output(demo)
    _start_pose(demo)
    demo.set_defaults(func=cmd_demo)

    reproduce = sub.add_parser("reproduce", help="the paper's walking push experiments (§III), with a report")
    _files(reproduce, tasks="paper")
    reproduce.add_argument("--out", default="out/reproduce", help="output folder (default out/reproduce)")
    reproduce.add_argument("--workers", default="2", metavar="N", help="worker processes (default 2)")
    _output(reproduce, "print the summary as one JSON object")
    _start_pose(reproduce)
    reproduce.set_defaults(func=cmd_reproduce)

    envelope = sub.add_parser("envelope", help="push envelopes: largest recovered ΔV per variant, phase, direction")
    _files(envelope)
    _gait(envelope)
    envelope.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated controller variants")
    envelope.add_argument("--directions", default="8", metavar="N",
                          help="N push directions, 360/N degrees apart starting at 0° = forward along the "
                               "initial heading (2 = 0° and 180°)")
    envelope.add_argument("--phases", default="0,0.25,0.5,0.75",
                          help="walking: comma-separated stride phases of the push, each in [0, 1) (standing "
                               "uses phase 0)")
    envelope.add_argument("--swing-phases", default=None, metavar="FRACTIONS",
                          help="walking, instead of --phases: comma-separated fractions of a single support, each "
                               "in [0, 1), run in both feet's single supports (IHMC's push protocol: 0.1,0.3,0.5,0.8)")
    envelope.add_argument("--seeds", default="1", metavar="N", help="seeds 0..N-1 per cell; dv_max is their minimum")
    envelope.add_argument("--noise", action="store_true",
                          help="sensor noise ([sim.noise] of the task file), drawn per seed; without it every "
                               "seed is the same trial and only seed 0 runs")
    envelope.add_argument("--body", default="pelvis", help="body the push is applied to")
    envelope.add_argument("--push-duration", default="0.1", metavar="S", help="seconds the force acts")
    envelope.add_argument("--high", default="1.2", metavar="MPS", help="upper end of the ΔV bisection (m/s)")
    envelope.add_argument("--tolerance", default="0.02", metavar="MPS", help="bisection tolerance on ΔV (m/s)")
    envelope.add_argument("--steps", default="6", metavar="N", help="walking: steps in the walk that is pushed")
    _executor_options(envelope, "2")
    envelope.add_argument("--independent-searches", action="store_true",
                          help="bisect every cell from scratch (by default no-regulator cells start their search "
                               "at the full controller's dv_max)")
    envelope.add_argument("--resume", action="store_true", help="skip cells already in OUT/envelope.csv")
    envelope.add_argument("--out", default="out/envelope", help="output folder (default out/envelope)")
    _output(envelope, "print one JSON object with the rows on stdout")
    _start_pose(envelope)
    envelope.set_defaults(func=cmd_envelope)

    trials = sub.add_parser("trials", help="randomised sim-to-real trials: reality and push drawn per trial seed")
    _files(trials)
    _gait(trials)
    trials.add_argument("--profile", default="sim2real", help="reality profile: a shipped name or a path")
    _without(trials)
    trials.add_argument("--variant", default="full", metavar="{" + ",".join(VARIANTS) + "}", help="controller variant")
    trials.add_argument("--n", default="500", metavar="N", help="trials, seeds --first-seed .. --first-seed + N - 1")
    trials.add_argument("--first-seed", default="0", metavar="N", help="the first trial seed (default 0)")
    trials.add_argument("--directions", default="0,45,90,135,180,225,270,315", metavar="DEGS",
                        help="comma-separated push directions each trial draws from (0 = forward, 90 = left)")
    trials.add_argument("--phases", default="0,0.25,0.5,0.75", metavar="FS",
                        help="walking: comma-separated stride phases each trial draws from, each in [0, 1)")
    trials.add_argument("--dv-fraction", default=None, metavar="FS",
                        help="comma-separated fractions of the nominal dv_max (--envelope) each trial draws from")
    trials.add_argument("--dv", default=None, metavar="MPS", help="or comma-separated absolute ΔV values (m/s)")
    trials.add_argument("--envelope", default=None, metavar="CSV",
                        help="the nominal envelope (wbc-push envelope's envelope.csv) --dv-fraction refers to")
    trials.add_argument("--body", default="pelvis", help="body the push is applied to")
    trials.add_argument("--push-duration", default="0.1", metavar="S", help="seconds the force acts")
    trials.add_argument("--steps", default="6", metavar="N", help="walking: steps in the walk that is pushed")
    _executor_options(trials, "1")
    trials.add_argument("--resume", action="store_true", help="keep the trials already in OUT/trials.csv")
    trials.add_argument("--compare", default=None, metavar="TASKS",
                        help="also run the same seeds with this task file (OUT/tasks, OUT/compare) and write "
                             "OUT/comparison.md side by side (e.g. a tuned file against its base)")
    trials.add_argument("--out", default="out/trials", help="output folder (default out/trials)")
    _output(trials, "print the report's figures as one JSON object")
    trials.set_defaults(func=cmd_trials)

    tune = sub.add_parser("tune", help="tune task-file weights and gains: an optuna study scored on randomised "
                                       "trials, resumable")
    tune.add_argument("--space", default="default",
                      help="search space: a shipped name (wbc_push/tasks/spaces) or a path (default default)")
    tune.add_argument("--base", default=None, help="base task file (default: the space file's base)")
    tune.add_argument("--robot", default="g1", help="robot file: a shipped name or a path (default g1)")
    tune.add_argument("--profile", default="sim2real", help="reality profile: a shipped name or a path")
    tune.add_argument("--trials", default="100", metavar="N", help="candidates the study ends with (default 100)")
    tune.add_argument("--study", default="tune", help="study name (default tune)")
    tune.add_argument("--storage", default=None, metavar="URL",
                      help="optuna storage: an RDB URL (sqlite:///PATH) or journal:PATH (default "
                           "sqlite:///OUT/studies.db)")
    tune.add_argument("--batch", default=None, metavar="N", help="pushes per candidate (default: the space's size)")
    tune.add_argument("--envelope", action="append", default=None, metavar="CSV",
                      help="the nominal envelope the space's dv_fractions refer to (once per gait it scores)")
    tune.add_argument("--multi", nargs="?", const="am-decay", default=None, metavar="{am-decay,zmp-excursion}",
                      help="two objectives: success rate and the mean AM decay (default) or ZMP excursion")
    tune.add_argument("--sampler-seed", default="0", metavar="N", help="the TPE sampler's seed (default 0)")
    _executor_options(tune, "1")
    tune.add_argument("--out", default="out/tune", help="output folder (default out/tune)")
    _output(tune, "print the study's summary as one JSON object")
    tune.set_defaults(func=cmd_tune)

    run = sub.add_parser("run", help="the controller on a joint stream (the runner), until a signal or --duration")
    _stream_options(run)
    run.add_argument("--walk", default=None, metavar="N", help="walk N steps along the heading, --after S into control")
    run.add_argument("--after", default="0", metavar="S", help="with --walk: seconds after control begins (default 0)")
    run.add_argument("--stop-walk-after", default=None, metavar="S",
                     help="end the walk at its next double support S seconds after control begins")
    run.set_defaults(func=cmd_run)

    sim_robot = sub.add_parser("sim-robot", help="the MuJoCo world as a robot on a joint stream, in real time")
    _stream_options(sim_robot)
    sim_robot.add_argument("--push", action="append", default=[], metavar="T:DIR:DV",
                           help="a push T s after the first command, toward DIR degrees (0 = forward), of DV m/s "
                                "(impulse / mass); repeat for more")
    sim_robot.add_argument("--push-duration", default="0.1", metavar="S", help="seconds each push acts (default 0.1)")
    sim_robot.add_argument("--body", default="pelvis", help="body the pushes act on")
    sim_robot.add_argument("--noise", action="store_true", help="add the task file's [sim.noise] to every reading")
    sim_robot.add_argument("--seed", default="0", metavar="N", help="sensor noise seed (with --noise)")
    sim_robot.set_defaults(func=cmd_sim_robot)
    return parser


# --- validation: every value checked and converted, or a UsageError naming it ---------------------------------

class _Checker:
    """Checks the values of one command line, each against what is allowed, converting them in place."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args, self.prog = args, f"{PROG} {args.command}"

    def fail(self, option: str, allowed: str, got: object = None) -> UsageError:
        return UsageError(self.prog, option, allowed, got)

    def _option(self, name: str) -> str:
        return "--" + name.replace("_", "-")

    def number(self, name: str, allowed: str, ok: Callable[[float], bool] = lambda x: True) -> float:
        text = getattr(self.args, name)
        try:
            value = float(text)
        except (TypeError, ValueError):
            raise self.fail(self._option(name), allowed, text) from None
        if not math.isfinite(value) or not ok(value):
            raise self.fail(self._option(name), allowed, text)
        setattr(self.args, name, value)
        return value

    def integer(self, name: str, low: int, high: int) -> int:
        text = getattr(self.args, name)
        allowed = f"an integer in [{low}, {high}]"
        try:
            value = int(text)
        except (TypeError, ValueError):
            raise self.fail(self._option(name), allowed, text) from None
        if not low <= value <= high:
            raise self.fail(self._option(name), allowed, text)
        setattr(self.args, name, value)
        return value

    def choice(self, name: str, allowed: Sequence[str]) -> str:
        value = getattr(self.args, name)
        if value not in allowed:
            raise self.fail(self._option(name), f"one of {', '.join(allowed)}", value)
        return value

    def folder(self, name: str) -> Path:
        """A folder to write into: it exists, or the nearest folder above it that exists is writable."""
        text = getattr(self.args, name)
        allowed = "a folder to write into (created if missing; not a file)"
        if not text or "\0" in text:
            raise self.fail(self._option(name), allowed, text)
        path = probe = Path(text)
        try:
            while not probe.exists() and probe != probe.parent:
                probe = probe.parent
            usable = probe.is_dir() and os.access(probe, os.W_OK | os.X_OK)
        except OSError:         # a name too long to look up
            usable = False
        if not usable:
            raise self.fail(self._option(name), allowed, text)
        return path

    def file_to_write(self, name: str, allowed: str) -> Path:
        text = getattr(self.args, name)
        if not text or "\0" in text:
            raise self.fail(self._option(name), allowed, text)
        path = Path(text)
        try:
            usable = not path.is_dir() and path.parent.is_dir() and os.access(path.parent, os.W_OK | os.X_OK)
        except OSError:         # a name too long to look up
            usable = False
        if not usable:
            raise self.fail(self._option(name), allowed, text)
        return path

    def start_pose(self) -> None:
        angle = f"degrees in [-{ANGLE_LIMIT_DEG:g}, {ANGLE_LIMIT_DEG:g}]"
        self.number("yaw", angle, lambda x: abs(x) <= ANGLE_LIMIT_DEG)
        metres = f"metres in [-{START_LIMIT_M:g}, {START_LIMIT_M:g}]"
        self.number("start_x", metres, lambda x: abs(x) <= START_LIMIT_M)
        self.number("start_y", metres, lambda x: abs(x) <= START_LIMIT_M)

    def _data_file(self, kind: str, flag: str, text: str) -> None:
        """`text` names a shipped file of `kind` ("robots", "tasks") or is the path of one."""
        try:
            resolve_data_file(kind, text)
        except ConfigError:
            raise self.fail(flag, f"one of {shipped_names(kind)} or the path of a {KIND_NAMES[kind]} file (.toml)",
                            text) from None

    def _loaded(self, kind: str, flag: str, text: str, load: Callable[[str], Any], what: str) -> Any:
        """`text` names a shipped file of `kind` or the path of one (`_data_file`), and `load` reads it; its
        `ConfigError` becomes `flag`'s error, "a valid `what`"."""
        self._data_file(kind, flag, text)
        try:
            return load(text)
        except ConfigError as exc:
            raise self.fail(flag, f"a valid {what}: {exc}") from None

    def robot(self) -> RobotSpec:
        return self._loaded("robots", "--robot", self.args.robot, load_robot, "robot file")

    def tasks(self, table: str | None = None) -> TaskConfig:
        def load(text: str) -> TaskConfig:
            tasks = load_tasks(text)
            if table is not None:
                task_table(tasks, table)
            return tasks
        return self._loaded("tasks", "--tasks", self.args.tasks, load, "task file")

    def body(self, robot: RobotSpec, body: str | None = None) -> str:
        if body is not None:        # a file's body (tune: the space's [batch] body)
            if body not in robot.body_names:
                raise self.fail("--space", f"a space whose [batch] body is one of {', '.join(robot.body_names)}",
                                body)
            return body
        return self.choice("body", robot.body_names)

    def compare(self) -> None:
        """trials --compare: a valid task file, not the one of --tasks."""
        text = self.args.compare
        self._loaded("tasks", "--compare", text, load_tasks, "task file")
        if resolve_data_file("tasks", text).resolve() == resolve_data_file("tasks", self.args.tasks).resolve():
            raise self.fail("--compare", "a task file other than --tasks", text)

    def space(self) -> None:
        """tune --space (and --base): a search space valid against its base task file."""
        from wbc_push.tune import load_space, shipped_spaces

        args = self.args
        if args.base is not None:
            self._data_file("tasks", "--base", args.base)
        try:
            args.space = load_space(args.space, args.base)
        except ConfigError as exc:
            if exc.key == "<file>":
                raise self.fail("--space", f"one of {shipped_spaces()} or the path of a search space file (.toml)",
                                args.space) from None
            raise self.fail("--space", f"a valid search space: {exc}") from None

    def tune_envelopes(self) -> None:
        """tune --envelope: with a space of dv_fractions, for every gait it scores, an envelope CSV with that
        gait's full cells for every direction (and phase); the cells as args.nominal."""
        from wbc_push.trials import TrialsPlan, nominal_envelope

        args, batch = self.args, self.args.space.batch
        args.nominal = {}
        if not batch.dv_fractions:
            return
        texts = args.envelope or []
        for gait in dict.fromkeys(batch.gaits):
            allowed = (f"an envelope CSV (wbc-push envelope's envelope.csv) with full {gait} rows for every "
                       "direction" + (" and phase" if gait == "walk" else "") + " of the space's [batch] (its "
                       "dv_fractions refer to it); once per gait")
            for text in texts:
                try:
                    cells = nominal_envelope(text, gait)
                except ValueError:
                    continue
                except OSError as exc:
                    raise self.fail("--envelope", f"{allowed}: {_one_line(str(exc))}", text) from None
                plan = TrialsPlan(gait=gait, nominal_dv_max=cells)
                try:
                    for phase in batch.phases if gait == "walk" else (0.0,):
                        for direction in batch.directions:
                            plan.dv_max(phase, direction)
                except ValueError as exc:
                    raise self.fail("--envelope", f"{allowed}: {_one_line(str(exc))}", text) from None
                args.nominal[gait] = cells
                break
            else:
                raise self.fail("--envelope", allowed, ",".join(texts) or "nothing")

    def rate(self, tasks: TaskConfig) -> None:
        if self.args.rate is None:
            return
        low = 1.0 / tasks.stream.max_gap
        allowed = (f"a control rate in Hz above 1 / stream.max_gap_s = {low:g} (task file {tasks.path.name}) and at "
                   f"most {MAX_CONTROL_RATE_HZ:g}")
        self.number("rate", allowed, lambda x: low < x <= MAX_CONTROL_RATE_HZ)

    def profile(self) -> None:
        """--profile: a shipped reality profile or the path of one, valid."""
        from wbc_push.sim.reality import load_profile

        self._loaded("reality", "--profile", self.args.profile, load_profile, "reality profile")

    def without(self) -> None:
        """--without: distinct tables of a reality profile, and only with --profile."""
        from wbc_push.sim.reality.profile import TABLES

        text = self.args.without
        tables = [t.strip() for t in text.split(",")] if text else []
        allowed = f"comma-separated distinct tables of a reality profile, from {', '.join(TABLES)}, with --profile"
        if tables and (self.args.profile is None or not all(t in TABLES for t in tables)
                       or len(set(tables)) != len(tables)):
            raise self.fail("--without", allowed, text)
        self.args.without = tables

    def executor(self) -> None:
        """--workers, --executor and --scheduler (a Dask address, only with the dask executor)."""
        args = self.args
        self.integer("workers", 1, MAX_WORKERS)
        self.choice("executor", EXECUTORS)
        if args.scheduler is not None and (args.executor != "dask" or not args.scheduler.strip()):
            raise self.fail("--scheduler", "a Dask scheduler address (tcp://HOST:PORT), with --executor dask",
                            args.scheduler)

    def numbers(self, name: str, allowed: str, ok: Callable[[float], bool]) -> list[float]:
        """A comma-separated list of distinct finite numbers, each `ok`."""
        text = getattr(self.args, name)
        try:
            values = [float(v) for v in str(text).split(",")]
        except ValueError:
            raise self.fail(self._option(name), allowed, text) from None
        if not all(math.isfinite(v) and ok(v) for v in values) or len(set(values)) != len(values):
            raise self.fail(self._option(name), allowed, text)
        return values

    def envelope_csv(self, gait: str, variant: str) -> None:
        """--envelope: an envelope CSV with the `variant` `gait` cells of every drawn direction (and phase)."""
        from wbc_push.trials import TrialsPlan, nominal_envelope

        text = self.args.envelope
        allowed = (f"an envelope CSV (wbc-push envelope's envelope.csv) with {variant} {gait} rows for every "
                   "--directions" + (" and --phases" if gait == "walk" else ""))
        try:
            cells = nominal_envelope(text, gait, variant)
            plan = TrialsPlan(gait=gait, nominal_dv_max=cells)
            for phase in self.args.phases if gait == "walk" else [0.0]:
                for direction in self.args.directions:
                    plan.dv_max(phase, direction)
        except (OSError, ValueError) as exc:
            raise self.fail("--envelope", f"{allowed}: {_one_line(str(exc))}", text) from None

    def walking_variant(self, option: str, variant: str) -> None:
        if not can_walk(variant):
            walkers = ", ".join(v for v in VARIANTS if can_walk(v))
            raise self.fail(option, f"a variant that walks ({walkers}) with walking", variant)


def validate_args(args: argparse.Namespace) -> argparse.Namespace:
    """Check and convert every value of a parsed command line (in place), loading the robot and task files
    it names; raises `UsageError` for the first value that is not allowed."""
    c = _Checker(args)
    command = args.command
    # (a trial draws its start heading from its profile; the stream's robot starts where its world puts it)
    if command not in ("trials", "tune", "run", "sim-robot"):
        c.start_pose()
    if command in ("stand", "walk", "push"):
        c.choice("variant", VARIANTS)
        if command == "stand":
            c.number("duration", "seconds, a number > 0", lambda x: x > 0.0)
        if command == "push":
            c.choice("gait", GAITS)
            c.number("direction", f"degrees in [-{ANGLE_LIMIT_DEG:g}, {ANGLE_LIMIT_DEG:g}]",
                     lambda x: abs(x) <= ANGLE_LIMIT_DEG)
            c.number("dv", "m/s, a number >= 0 (the push's impulse / total mass; its direction is --direction)",
                     lambda x: x >= 0.0)
            c.number("push_duration", "seconds, a number > 0", lambda x: x > 0.0)
            c.number("phase", "a stride fraction in [0, 1)", lambda x: 0.0 <= x < 1.0)
            if args.log is not None:
                c.file_to_write("log", "a file path (.npz) in an existing, writable folder")
            if args.profile is not None:
                c.profile()
            c.integer("trial_seed", 0, MAX_SEED)
            c.without()
        if command in ("walk", "push"):
            c.integer("steps", 1, MAX_STEPS)
            c.integer("seed", 0, MAX_SEED)
        if command == "walk" or getattr(args, "gait", "stand") == "walk":
            c.walking_variant("--variant", args.variant)
        robot, tasks = c.robot(), c.tasks()
        c.rate(tasks)
        if command == "push":
            c.body(robot)
    elif command in ("demo", "reproduce"):
        c.folder("out")
        if command == "reproduce":
            c.integer("workers", 1, MAX_WORKERS)
        c.robot()
        c.tasks(command)
    elif command in ("run", "sim-robot"):
        c.choice("transport", TRANSPORTS)
        if args.duration is not None:
            c.number("duration", "seconds, a number > 0", lambda x: x > 0.0)
        c.integer("robot_port", 1, MAX_PORT)
        c.integer("controller_port", 1, MAX_PORT)
        c.integer("domain", 0, MAX_DOMAIN)
        if args.priority is not None:
            c.integer("priority", 1, 99)
        if args.cpu is not None:
            c.integer("cpu", 0, max(os.cpu_count() or 1, 1) - 1)
        if not args.host or not args.interface:
            raise c.fail("--host" if not args.host else "--interface", "a non-empty name", "")
        if command == "run":
            if args.walk is not None:
                c.integer("walk", 1, MAX_STEPS)
            c.number("after", "seconds, a number >= 0", lambda x: x >= 0.0)
            if args.stop_walk_after is not None:
                c.number("stop_walk_after", "seconds, a number >= 0", lambda x: x >= 0.0)
        else:
            c.integer("seed", 0, MAX_SEED)
            duration = c.number("push_duration", "seconds, a number > 0", lambda x: x > 0.0)
        robot, tasks = c.robot(), c.tasks("runner")
        from wbc_push.bridge.config import load_runner_config

        try:
            load_runner_config(tasks)
        except ConfigError as exc:
            raise c.fail("--tasks", f"a valid task file: {exc}") from None
        if command == "sim-robot":
            from wbc_push.sim.robot_process import parse_push

            body = c.body(robot)
            pushes = []
            for text in args.push:
                try:
                    pushes.append(parse_push(text, body, duration))
                except ValueError as exc:
                    raise c.fail("--push", str(exc), text) from None
            args.push = pushes
        if args.transport == "dds" and robot.unitree is None:
            raise c.fail("--transport", "udp, or dds with a robot file that has a [unitree] table", "dds")
    elif command == "envelope":
        c.choice("gait", GAITS)
        variants = [v.strip() for v in args.variants.split(",")]
        allowed = f"a comma-separated list of distinct variants from {', '.join(VARIANTS)}"
        if not all(v in VARIANTS for v in variants) or len(set(variants)) != len(variants):
            raise c.fail("--variants", allowed, args.variants)
        if args.gait == "walk":
            for v in variants:
                c.walking_variant("--variants", v)
        args.variants = variants
        c.integer("directions", 1, MAX_DIRECTIONS)
        args.phases = c.numbers("phases", "comma-separated distinct stride fractions, each in [0, 1)",
                                lambda x: 0.0 <= x < 1.0)
        if args.swing_phases is not None:
            swing = c.numbers("swing_phases", "comma-separated distinct fractions of a single support, each in "
                              "[0, 1)", lambda x: 0.0 <= x < 1.0)
            if args.gait != "walk":
                raise c.fail("--swing-phases", "only with --gait walk", args.swing_phases)
            gait = c.tasks().gait
            args.swing_phases = swing
            args.phases = [stride_phase(foot, p, gait.single_support, gait.double_support)
                           for foot in ("left", "right") for p in swing]
        c.integer("seeds", 1, MAX_SEEDS)
        c.number("push_duration", "seconds, a number > 0", lambda x: x > 0.0)
        high = c.number("high", "m/s, a number > 0", lambda x: x > 0.0)
        c.number("tolerance", f"m/s, a number > 0 and below --high ({high:g})", lambda x: 0.0 < x < high)
        c.integer("steps", 1, MAX_STEPS)
        c.executor()
        c.folder("out")
        robot = c.robot()
        c.tasks()
        c.body(robot)
    elif command == "trials":
        c.choice("gait", GAITS)
        c.choice("variant", VARIANTS)
        if args.gait == "walk":
            c.walking_variant("--variant", args.variant)
        c.profile()
        c.without()
        c.integer("n", 1, MAX_TRIALS)
        c.integer("first_seed", 0, MAX_SEED - MAX_TRIALS)
        args.directions = c.numbers("directions", f"comma-separated distinct degrees in [-{ANGLE_LIMIT_DEG:g}, "
                                    f"{ANGLE_LIMIT_DEG:g}]", lambda x: abs(x) <= ANGLE_LIMIT_DEG)
        args.phases = c.numbers("phases", "comma-separated distinct stride fractions, each in [0, 1)",
                                lambda x: 0.0 <= x < 1.0)
        if (args.dv_fraction is None) == (args.dv is None):
            raise c.fail("--dv-fraction", "exactly one of --dv-fraction (with --envelope) and --dv",
                         args.dv_fraction if args.dv is None else f"{args.dv_fraction} and --dv {args.dv}")
        if args.dv_fraction is not None:
            args.dv_fraction = c.numbers("dv_fraction", f"comma-separated distinct fractions in (0, "
                                         f"{MAX_DV_FRACTION:g}]", lambda x: 0.0 < x <= MAX_DV_FRACTION)
            if args.envelope is None:
                raise c.fail("--envelope", "an envelope CSV (wbc-push envelope's envelope.csv) with --dv-fraction",
                             "nothing")
            c.envelope_csv(args.gait, args.variant)
        else:
            args.dv = c.numbers("dv", f"comma-separated distinct ΔV values in m/s, in [0, {MAX_PUSH_DV:g}]",
                                lambda x: 0.0 <= x <= MAX_PUSH_DV)
        c.number("push_duration", "seconds, a number > 0", lambda x: x > 0.0)
        c.integer("steps", 1, MAX_STEPS)
        c.executor()
        c.folder("out")
        robot = c.robot()
        c.tasks()
        if args.compare is not None:
            c.compare()
        c.body(robot)
    elif command == "tune":
        c.integer("trials", 1, MAX_CANDIDATES)
        if args.batch is not None:
            c.integer("batch", 1, MAX_BATCH)
        c.integer("sampler_seed", 0, MAX_SEED)
        if args.multi is not None:
            c.choice("multi", ("am-decay", "zmp-excursion"))
        if not args.study or not re.fullmatch(r"[A-Za-z0-9_.-]+", args.study) or args.study.startswith("."):
            raise c.fail("--study", "a name of letters, digits, '_', '-' and '.' (it names files)", args.study)
        c.executor()
        out = c.folder("out")
        if args.storage is None:
            args.storage = f"sqlite:///{(out / 'studies.db').resolve()}"
        elif not args.storage.strip():
            raise c.fail("--storage", "an RDB URL (sqlite:///PATH) or journal:PATH", args.storage)
        c.profile()
        robot = c.robot()
        c.space()
        c.body(robot, args.space.batch.body)
        c.tune_envelopes()
        args.command_line = _command_line(args)
    return args


def _command_line(args: argparse.Namespace) -> str:
    """The tune command as run (what the tuned file's header and the report quote)."""
    import shlex

    argv = sys.argv[1:] if sys.argv and sys.argv[0].endswith(("wbc-push", "cli.py", "__main__.py")) else []
    return shlex.join([PROG, *argv]) if argv and argv[0] == "tune" else f"{PROG} tune --study {args.study}"


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """Parse and validate a command line (`validate_args`); raises `UsageError` for one that cannot run.
    `-h` / `--help` print the help and raise SystemExit(0), as argparse does."""
    args, extra = build_parser().parse_known_args(list(argv))
    if extra:
        raise UsageError(f"{PROG} {args.command}", "arguments", f"only the options of '{PROG} {args.command} --help'",
                         " ".join(extra))
    return validate_args(args)


def _fail(line: str, payload: dict, as_json: bool, status: int) -> int:
    print(line, file=sys.stderr)
    if as_json:
        print(json_text({"error": line, "exit_status": status, **payload}))
    return status


def parse_command_line(argv: Sequence[str]) -> argparse.Namespace | int:
    """The parsed and validated command line, or, for one that cannot run, the exit status after saying why:
    2 and the one-line message on stderr (with `--json`, also a JSON object on stdout); 0 after `--help`."""
    try:
        return parse_args(argv)
    except UsageError as exc:
        return _fail(exc.line(), exc.payload(), "--json" in argv, 2)
    except SystemExit as exc:     # --help
        return exc.code if isinstance(exc.code, int) else 0


def main(argv: Sequence[str] | None = None) -> int:
    """The `wbc-push` command: 0 on success, 2 for bad input (a one-line message), 1 for an unexpected error
    (one line; with `--debug`, its traceback), 130 when interrupted."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    args = parse_command_line(list(sys.argv[1:] if argv is None else argv))
    if isinstance(args, int):
        return args
    prog = f"{PROG} {args.command}"
    try:
        return args.func(args)
    except (ConfigError, MissingExtraError, ValueError, OSError) as exc:   # bad input, or the file system's say
        return _fail(_one_line(f"{prog}: {exc}"), {}, args.json, 2)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if args.debug:
            raise
        line = _one_line(f"{prog}: unexpected error (a bug; run again with --debug for its traceback): "
                         f"{type(exc).__name__}: {exc}")
        return _fail(line, {}, args.json, 1)


if __name__ == "__main__":
    sys.exit(main())
