"""Closed-loop simulation speed: simulated seconds per wall-clock second, standing and walking G1.

    .venv/bin/python benchmarks/sim_speed.py [--robot g1] [--seconds 10] [--json]

Each case runs the whole loop (MuJoCo physics with the motor law, sensor read-out, the full controller at
the robot file's control rate, the fall test), twice: as envelope trials run it ("closed loop": no per-tick
log), and as `wbc-push push` runs it ("with trial log": simulator truth and estimates logged every tick for
the trial's metrics).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from wbc_push.robot import load_robot
from wbc_push.sim.trial import TrialSpec, run_trial
from wbc_push.taskfile import load_tasks


def measure(spec: TrialSpec, robot_name: str, metrics: bool) -> dict[str, float]:
    robot, tasks = load_robot(robot_name), load_tasks(spec.tasks)
    start = time.perf_counter()
    result = run_trial(spec, robot, tasks, metrics=metrics)
    wall = time.perf_counter() - start
    return {"simulated_s": result.duration_s, "wall_s": wall, "realtime_factor": result.duration_s / wall,
            "fell": result.fell}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="g1")
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds of standing")
    parser.add_argument("--steps", type=int, default=10, help="steps of the walking case")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    cases = {"standing": TrialSpec(robot=args.robot, duration=args.seconds),
             "walking": TrialSpec(robot=args.robot, gait="walk", steps=args.steps)}
    measure(TrialSpec(robot=args.robot, duration=0.2), args.robot, False)   # untimed: compile and cache the world
    out = {}
    for case, spec in cases.items():
        out[case] = measure(spec, args.robot, metrics=False)
        out[f"{case}_with_trial_log"] = measure(spec, args.robot, metrics=True)
    if args.json:
        print(json.dumps(out))
    else:
        for case, m in out.items():
            label = case.replace("_with_trial_log", " (with trial log)") if "log" in case else f"{case} (closed loop)"
            print(f"{label:<28} {m['simulated_s']:6.1f} s simulated in {m['wall_s']:6.1f} s wall: "
                  f"{m['realtime_factor']:.2f}x real time{' (FELL)' if m['fell'] else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
