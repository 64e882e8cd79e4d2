"""Standing push envelope of the G1: the largest recovered pelvis push per direction, beside the 0-step bound.

    .venv/bin/python examples/standing_envelope.py [--variants full,pd] [--directions 8] [--tolerance 0.01]

Prints one row per (variant, direction): dv_max_mps, bound_dv0_mps and their ratio; `--json` prints the rows.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor

from wbc_push.envelope import bisect_threshold
from wbc_push.sim.trial import PushRequest, TrialSpec, run_trial


def envelope_cell(args: tuple[str, float, float, float]) -> dict:
    variant, direction, duration, tolerance = args
    bound = {}

    def recovered(dv: float) -> bool:
        result = run_trial(TrialSpec(variant=variant, push=PushRequest("pelvis", direction, dv, duration)))
        bound["dv0"] = result.bound_dv0_mps
        return result.recovered

    found = bisect_threshold(recovered, 0.0, 1.2, tolerance)
    # A bound of 0 means the COG had already left the support polygon when the push began (the robot was
    # falling without any push): the fraction is undefined, not zero.
    fraction = round(found.threshold / bound["dv0"], 3) if bound["dv0"] > 0 else None
    return {"variant": variant, "direction_deg": direction, "dv_max_mps": round(found.threshold, 4),
            "bound_dv0_mps": round(bound["dv0"], 4), "fraction_of_bound_0": fraction, "trials": found.trials}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", default="full,pd")
    parser.add_argument("--directions", type=int, default=8)
    parser.add_argument("--push-duration", type=float, default=0.1)
    parser.add_argument("--tolerance", type=float, default=0.01)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    cells = [(v, 360.0 * i / args.directions, args.push_duration, args.tolerance)
             for v in args.variants.split(",") for i in range(args.directions)]
    rows = []
    with ProcessPoolExecutor(args.workers) as pool:
        for row in pool.map(envelope_cell, cells):
            rows.append(row)
            print(f"{row['variant']:>5} {row['direction_deg']:6.1f}°  dv_max {row['dv_max_mps']:.3f}  "
                  f"bound {row['bound_dv0_mps']:.3f}  fraction {row['fraction_of_bound_0']}", file=sys.stderr)
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
