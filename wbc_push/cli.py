"""The `wbc-push` command: stand, push and demo trials in MuJoCo.

Every subcommand takes `--json` to print exactly one JSON object on stdout; otherwise it prints a short
human-readable summary. Every command that runs trials takes `--yaw DEG` and `--start-x M --start-y M`: the
robot starts at that heading and place, push directions are relative to its initial heading, and what is
measured is in the start heading frame. Bad robot/task files end with a message naming the file, the key and what was
expected (exit code 2).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from wbc_push.config import ConfigError
from wbc_push.envelope import EXECUTORS
from wbc_push.extras import MissingExtraError
from wbc_push.sim.trial import GAITS, PushRequest, TrialResult, TrialSpec, run_trial
from wbc_push.variants import VARIANTS


def _print(payload: dict, as_json: bool, title: str) -> None:
    if as_json:
        print(json.dumps(payload))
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


def _start_pose(p: argparse.ArgumentParser) -> None:
    p.add_argument("--yaw", type=float, default=0.0, metavar="DEG",
                   help="the robot's heading at start, degrees about world z (default 0: facing +x); push "
                        "directions and measurements are relative to it")
    p.add_argument("--start-x", type=float, default=0.0, metavar="M", help="start position of the base, world x (m)")
    p.add_argument("--start-y", type=float, default=0.0, metavar="M", help="start position of the base, world y (m)")


def _start(args: argparse.Namespace) -> dict:
    """The start pose as `TrialSpec` keywords."""
    return {"yaw_deg": args.yaw, "start_position": (args.start_x, args.start_y)}


def _start_payload(args: argparse.Namespace) -> dict:
    return {"yaw_deg": args.yaw, "start_position_m": [args.start_x, args.start_y]}


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default="g1", help="robot file: a shipped name or a path (default g1)")
    p.add_argument("--tasks", default="default", help="task file: a shipped name or a path")
    p.add_argument("--variant", default="full", choices=VARIANTS, help="controller variant")
    p.add_argument("--rate", type=float, default=None, help="control rate in Hz (default: the robot file's)")
    p.add_argument("--noise", action="store_true", help="add the task file's [sim.noise] to every sensor reading")
    p.add_argument("--ankle-ft", action="store_true",
                   help="simulate ankle force/torque sensors and estimate foot wrenches from them")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    _start_pose(p)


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
            "bound_dv1_mps": m.get("bound_dv1_mps"), "bound_dvN_mps": m.get("bound_dvN_mps")}


def cmd_push(args: argparse.Namespace) -> int:
    push = PushRequest(args.body, args.direction, args.dv, args.push_duration)
    result = run_trial(TrialSpec(robot=args.robot, tasks=args.tasks, variant=args.variant, gait=args.gait,
                                 push=push, seed=args.seed, control_rate_hz=args.rate, noise=args.noise,
                                 ankle_ft=True if args.ankle_ft else None, phase=args.phase, steps=args.steps,
                                 **_start(args)),
                       keep_log=bool(args.log))
    if args.log:
        result.save_log(args.log)
    _print({**push_payload(result, push), **_start_payload(args)}, args.json,
           f"push: {args.robot}, {args.dv} m/s toward {args.direction}°, variant {args.variant}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from wbc_push.analysis.demo import run_demo

    report = run_demo(robot=args.robot, tasks=args.tasks, out_dir=Path(args.out), video=not args.no_video,
                      progress=not args.json, **_start(args))
    if args.json:
        print(json.dumps(report))
    else:
        print(f"demo report written to {Path(args.out).resolve() / 'report.md'}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from wbc_push.analysis.reproduce import run_reproduce

    summary = run_reproduce(robot=args.robot, tasks=args.tasks, out_dir=Path(args.out), workers=args.workers,
                            progress=not args.json, **_start(args))
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"reproduce report written to {Path(summary['report']).resolve()}")
        for name, ok in summary["checks"].items():
            print(f"  {name}: {'yes' if ok else 'no'}")
    return 0


def cmd_envelope(args: argparse.Namespace) -> int:
    from wbc_push.analysis.envelope_plots import text_table, write_figures, write_summary
    from wbc_push.envelope import (
        TrialCellEvaluator,
        directions,
        make_cells,
        read_envelope_csv,
        row_key,
        run_envelope,
    )
    from wbc_push.robot import load_robot
    from wbc_push.taskfile import load_tasks
    from wbc_push.variants import make_controller

    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    for v in variants:
        if v not in VARIANTS:
            raise ValueError(f"unknown controller variant '{v}'; expected one of {list(VARIANTS)}")
    if args.seeds < 1 or args.workers < 1 or args.high <= 0.0:
        raise ValueError("--seeds and --workers must be at least 1 and --high positive")
    phases = [float(p) for p in args.phases.split(",") if p.strip()]
    robot, tasks = load_robot(args.robot), load_tasks(args.tasks)
    if args.gait == "walk":
        for v in variants:
            if not hasattr(make_controller(v, robot, tasks.controller), "walk"):
                raise ValueError(f"variant '{v}' cannot walk; leave it out of --variants for --gait walk")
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
               + (f" --phases {args.phases}" if args.gait == "walk" else "")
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
    summary = write_summary(out, rows, figures, command, notes)
    if args.json:
        print(json.dumps({"rows": rows, "csv": str(out / "envelope.csv"), "summary": str(summary),
                          "figures": [str(f) for f in figures], "elapsed_s": round(elapsed, 1),
                          **_start_payload(args)}))
    else:
        print(text_table(rows))
        print(f"\n{len(rows)} cells in {elapsed:.0f} s; {out / 'envelope.csv'}, {summary}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wbc-push", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    stand = sub.add_parser("stand", help="stand still and report drift and QP health")
    _common(stand)
    stand.add_argument("--duration", type=float, default=10.0, help="seconds to stand (default 10)")
    stand.set_defaults(func=cmd_stand)

    walk = sub.add_parser("walk", help="walk N steps forward and stop")
    _common(walk)
    walk.add_argument("--steps", type=int, default=10, help="steps forward before the closing step")
    walk.add_argument("--seed", type=int, default=0)
    walk.set_defaults(func=cmd_walk)

    push = sub.add_parser("push", help="one push trial")
    _common(push)
    push.add_argument("--gait", default="stand", choices=GAITS)
    push.add_argument("--body", default="pelvis", help="body the push is applied to")
    push.add_argument("--direction", type=float, default=0.0,
                      help="push direction in degrees, relative to the robot's initial heading (0 = forward, "
                           "90 = left)")
    push.add_argument("--dv", type=float, required=True, help="push size: impulse / total mass (m/s)")
    push.add_argument("--push-duration", type=float, default=0.1, help="seconds the force acts")
    push.add_argument("--seed", type=int, default=0)
    push.add_argument("--phase", type=float, default=0.0,
                      help="walking: push at this fraction of the stride (0 = start of the left single support)")
    push.add_argument("--steps", type=int, default=6, help="walking: steps in the walk that is pushed")
    push.add_argument("--log", default=None, help="write the per-tick trial log to this .npz file")
    push.set_defaults(func=cmd_push)

    demo = sub.add_parser("demo", help="stand, take pushes from four sides, write a report")
    demo.add_argument("--robot", default="g1")
    demo.add_argument("--tasks", default="default")
    demo.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    demo.add_argument("--no-video", action="store_true", help="skip the rendered GIF")
    demo.add_argument("--json", action="store_true")
    _start_pose(demo)
    demo.set_defaults(func=cmd_demo)

    reproduce = sub.add_parser("reproduce", help="the paper's walking push experiments (§III), with a report")
    reproduce.add_argument("--robot", default="g1", help="robot file: a shipped name or a path (default g1)")
    reproduce.add_argument("--tasks", default="paper", help="task file (default paper: the paper's slow walk)")
    reproduce.add_argument("--out", default="out/reproduce", help="output folder (default out/reproduce)")
    reproduce.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    reproduce.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    _start_pose(reproduce)
    reproduce.set_defaults(func=cmd_reproduce)

    envelope = sub.add_parser("envelope", help="push envelopes: largest recovered ΔV per variant, phase, direction")
    envelope.add_argument("--robot", default="g1", help="robot file: a shipped name or a path (default g1)")
    envelope.add_argument("--tasks", default="default", help="task file: a shipped name or a path")
    envelope.add_argument("--gait", default="stand", choices=GAITS)
    envelope.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated controller variants")
    envelope.add_argument("--directions", type=int, default=8,
                          help="N push directions, 360/N degrees apart starting at 0° = forward along the "
                               "initial heading (2 = 0° and 180°)")
    envelope.add_argument("--phases", default="0,0.25,0.5,0.75",
                          help="walking: comma-separated stride phases of the push (standing uses phase 0)")
    envelope.add_argument("--seeds", type=int, default=1, help="seeds 0..N-1 per cell; dv_max is their minimum")
    envelope.add_argument("--noise", action="store_true",
                          help="sensor noise ([sim.noise] of the task file), drawn per seed; without it every "
                               "seed is the same trial and only seed 0 runs")
    envelope.add_argument("--body", default="pelvis", help="body the push is applied to")
    envelope.add_argument("--push-duration", type=float, default=0.1, help="seconds the force acts")
    envelope.add_argument("--high", type=float, default=1.2, help="upper end of the ΔV bisection (m/s)")
    envelope.add_argument("--tolerance", type=float, default=0.02, help="bisection tolerance on ΔV (m/s)")
    envelope.add_argument("--steps", type=int, default=6, help="walking: steps in the walk that is pushed")
    envelope.add_argument("--workers", type=int, default=2, help="worker processes")
    envelope.add_argument("--independent-searches", action="store_true",
                          help="bisect every cell from scratch (by default no-regulator cells start their search "
                               "at the full controller's dv_max)")
    envelope.add_argument("--executor", default="process", choices=EXECUTORS,
                          help="process: local worker processes; dask: a Dask distributed cluster (the "
                               "'distributed' extra), local unless --scheduler is given")
    envelope.add_argument("--scheduler", default=None,
                          help="Dask scheduler address (tcp://host:8786) of an existing cluster; --executor dask")
    envelope.add_argument("--resume", action="store_true", help="skip cells already in OUT/envelope.csv")
    envelope.add_argument("--out", default="out/envelope", help="output folder (default out/envelope)")
    envelope.add_argument("--json", action="store_true", help="print one JSON object with the rows on stdout")
    _start_pose(envelope)
    envelope.set_defaults(func=cmd_envelope)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"wbc-push: {exc}", file=sys.stderr)
        return 2
    except MissingExtraError as exc:
        print(f"wbc-push: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"wbc-push: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("wbc-push: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
