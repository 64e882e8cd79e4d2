"""Two processes on this machine: `wbc-push sim-robot` and `wbc-push run`, over UDP or DDS on `lo`.

Scenarios (each prints the figures it measured, and with --json one JSON object):
  full   the robot stands, takes 4 pushes of --dv m/s (forward, left, back, right), then walks --steps steps;
         figures: fell or not, the runner's deadline misses, state-to-command latency median / p99 (the robot's
         count: a command's send stamp minus the publish stamp of the state it answers), walk distance
  stall  the robot process is frozen (SIGSTOP) for --stall s while standing, then resumed (SIGCONT); figures:
         when the runner went to damping (periods after the last state it had), that it ramped back, and
         whether the robot stayed up
  kill   the controller is killed (SIGKILL) while the robot stands; figure: how long after the kill the robot
         process went to damping (its drive timeout is the robot file's drive.command_timeout_s)

    python benchmarks/stream_two_process.py --transport udp --scenario full --duration 60 --priority 20 [--pin]
    python benchmarks/stream_two_process.py --transport dds --scenario stall --priority 20
    python benchmarks/stream_two_process.py --transport udp --scenario kill --priority 20

--priority N runs both processes under SCHED_FIFO N; --pin puts the robot on CPU 0 and the controller on CPU 1.
The two processes' own reports (JSON) and logs stay in the folder printed as "folder".
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

WBC = str(Path(sys.executable).with_name("wbc-push"))


def start(args: list[str], out: Path, err: Path) -> subprocess.Popen:
    return subprocess.Popen([WBC, *args, "--json"], stdout=out.open("w"), stderr=err.open("w"))


def wait_for(path: Path, text: str, timeout: float) -> float:
    """Block until `text` shows in the file at `path` (a process's log); returns the monotonic time then."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if text in path.read_text():
            return time.monotonic()
        time.sleep(0.01)
    raise TimeoutError(f"'{text}' not in {path} after {timeout} s")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--transport", default="udp", choices=["udp", "dds"])
    p.add_argument("--scenario", default="full", choices=["full", "stall", "kill"])
    p.add_argument("--duration", type=float, default=60.0, help="full: seconds the controller runs")
    p.add_argument("--dv", type=float, default=0.2)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--stall", type=float, default=0.5, help="stall: seconds the robot process is frozen")
    p.add_argument("--priority", type=int, default=None, help="SCHED_FIFO priority for both processes (default: none)")
    p.add_argument("--pin", action="store_true", help="the robot process on CPU 0, the controller on CPU 1")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    folder = Path(tempfile.mkdtemp(prefix=f"stream-{args.scenario}-{args.transport}-"))
    files = {name: folder / name for name in ("robot.json", "robot.log", "run.json", "run.log")}
    stream = ["--transport", args.transport] + ([] if args.priority is None else ["--priority", str(args.priority)])
    if args.scenario == "full":
        d = args.duration
        pushes = [f"{t:g}:{direction}:{args.dv:g}" for t, direction in zip((8, 16, 24, 32), (0, 90, 180, 270),
                                                                           strict=True)]
        robot_args = ["sim-robot", *stream, "--duration", f"{d + 8:g}"] + [a for x in pushes for a in ("--push", x)]
        run_args = ["run", *stream, "--duration", f"{d:g}", "--walk", str(args.steps), "--after", "34"]
    else:
        robot_args = ["sim-robot", *stream, "--duration", "40"]
        run_args = ["run", *stream, "--duration", "25"]
    if args.pin:
        robot_args += ["--cpu", "0"]
        run_args += ["--cpu", "1"]
    robot = start(robot_args, files["robot.json"], files["robot.log"])
    time.sleep(1.5)
    run = start(run_args, files["run.json"], files["run.log"])
    events: dict[str, float] = {}
    try:
        if args.scenario == "stall":
            wait_for(files["run.log"], "ramp -> control", 30)
            time.sleep(5.0)
            events["stop"] = time.monotonic()
            os.kill(robot.pid, signal.SIGSTOP)
            time.sleep(args.stall)
            os.kill(robot.pid, signal.SIGCONT)
            events["cont"] = time.monotonic()
            time.sleep(6.0)
            run.send_signal(signal.SIGTERM)
        elif args.scenario == "kill":
            wait_for(files["run.log"], "ramp -> control", 30)
            time.sleep(5.0)
            events["kill"] = time.monotonic()
            run.kill()
            time.sleep(2.0)
        run.wait(timeout=args.duration + 60)
        if args.scenario != "full":
            time.sleep(0.5)
            robot.send_signal(signal.SIGTERM)
        robot.wait(timeout=60)
    finally:
        for proc in (run, robot):
            if proc.poll() is None:
                proc.kill()
    robot_report = json.loads(files["robot.json"].read_text())
    run_report = json.loads(files["run.json"].read_text()) if args.scenario != "kill" else None
    out = {"transport": args.transport, "scenario": args.scenario, "priority": args.priority, "pinned": args.pin,
           "folder": str(folder),
           "robot_fell": robot_report["fell"], "robot_fell_at_s": robot_report["fell_at_s"],
           "robot_skipped_fraction": robot_report["skipped_fraction"],
           "state_to_command_ms": robot_report["state_to_command_ms"],
           "state_to_applied_ms": robot_report["state_to_applied_ms"],
           "robot_link": robot_report["link"], "pelvis_travel_m": robot_report["pelvis_travel_m"]}
    if run_report is not None:
        acc = run_report["accounting"]
        out.update(run_exit=run.returncode, deadline_misses=acc["deadline_misses"],
                   deadline_miss_fraction=acc["deadline_miss_fraction"], due_ticks=acc["ticks"] + acc["skipped_ticks"],
                   compute_ms=acc["compute_ms"], controller_step_ms=acc["controller_step_ms"],
                   state_age_ms=acc["state_age_ms"], runner_mode_changes=len(run_report["mode_changes"]),
                   walks_started=run_report["walks_started"], escalations=run_report["escalations"],
                   controller=run_report["controller"], run_link=run_report["transport"])
    if run_report is not None:
        # the robot falls once the controller stops (damping, kp = 0): only a fall before that counts
        stop = next(c for c in run_report["mode_changes"] if c["to"] == "stopping")
        stop_robot_time = run_report["t0_monotonic_s"] + stop["t_s"] - robot_report["t0_monotonic_s"]
        fell_wall = robot_report["fell_at_wall_s"]
        out["fell_while_controlled"] = fell_wall is not None and fell_wall < stop_robot_time
    if args.scenario == "stall":
        t0 = run_report["t0_monotonic_s"]
        changes = [c for c in run_report["mode_changes"] if t0 + c["t_s"] >= events["stop"] - 0.05]
        damping = next(c for c in changes if c["to"] == "damping")
        back = next(c for c in changes if c["to"] == "ramp" and c["t_s"] > damping["t_s"])
        control = next((c for c in changes if c["to"] == "control" and c["t_s"] > back["t_s"]), None)
        out.update(stall_s=events["cont"] - events["stop"],
                   damping_after_stop_ms=(t0 + damping["t_s"] - events["stop"]) * 1e3,
                   damping_reason=damping["reason"],
                   ramp_back_after_cont_ms=(t0 + back["t_s"] - events["cont"]) * 1e3,
                   control_again=control is not None, period_ms=acc["period_ms"], stall_changes=changes[:6])
    if args.scenario == "kill":
        timeouts = robot_report["timeouts"]
        first = timeouts[0] if timeouts else None
        out.update(timeouts=timeouts, damping_after_kill_ms=None if first is None else
                   (robot_report["t0_monotonic_s"] + first["start_s"] - events["kill"]) * 1e3)
    print(json.dumps(out, indent=None if args.json else 2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
