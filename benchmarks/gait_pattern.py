"""How long planning a walking pattern takes: the footsteps and the DCM/LIPM COG trajectory of a whole walk,
planned online when a walk starts (what replaces the paper's database of precomputed trajectories).

    .venv/bin/python benchmarks/gait_pattern.py [--tasks default] [--steps 4,10,20] [--repeats 20] [--json]

Prints the median and the slowest planning time per walk length, beside the control period: a walk is
planned within one tick when its time is below the period.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from wbc_push.gait import GaitParameters, plan_footsteps, walking_pattern
from wbc_push.robot import load_robot
from wbc_push.taskfile import load_controller_config


def plan_time(params: GaitParameters, gait, period: float, n_steps: int) -> float:
    left, right = np.array([0.0, 0.5 * params.step_width]), np.array([0.0, -0.5 * params.step_width])
    start = time.perf_counter()
    steps = plan_footsteps(left, right, n_steps, params, first="right")
    walking_pattern(left, right, steps, params, period, gait.initial_double_support, gait.final_double_support,
                    gait.initial_hold, start_com=np.zeros(2), final_hold=gait.final_hold)
    return time.perf_counter() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="g1")
    parser.add_argument("--tasks", default="default")
    parser.add_argument("--steps", default="4,10,20", help="comma-separated walk lengths (steps)")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    robot, config = load_robot(args.robot), load_controller_config(args.tasks)
    g = config.gait
    params = GaitParameters(g.step_length, g.step_width, g.single_support, g.double_support, g.swing_height,
                            robot.nominal_cog_height)
    period = 1.0 / robot.control_rate_hz
    rows = []
    for n in (int(s) for s in args.steps.split(",")):
        times = [plan_time(params, g, period, n) for _ in range(max(args.repeats, 1))]
        duration = (g.initial_hold + g.initial_double_support + (n + 1) * g.single_support + n * g.double_support
                    + g.final_double_support)
        rows.append({"steps": n, "walk_s": duration, "median_ms": 1e3 * statistics.median(times),
                     "max_ms": 1e3 * max(times)})
    out = {"robot": args.robot, "tasks": args.tasks, "control_period_ms": 1e3 * period, "repeats": args.repeats,
           "walks": rows}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"walking pattern planning, {args.tasks} gait, control period {1e3 * period:.1f} ms, "
          f"{args.repeats} repeats")
    for r in rows:
        print(f"  {r['steps']:3d} steps ({r['walk_s']:5.1f} s of walk): median {r['median_ms']:6.2f} ms, "
              f"max {r['max_ms']:6.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
