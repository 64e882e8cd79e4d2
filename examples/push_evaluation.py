"""Push evaluation of the standing G1: estimator, push detection, false alarms and the regulator's effect.

    .venv/bin/python examples/push_evaluation.py [--parts a,b,c,d] [--workers 2] [--json]

Every push acts on the pelvis for 0.1 s, 1 s into the trial (the task file's settle time), and the trial
runs the default length (settle + push + recovery window) unless said otherwise. It measures:

a. estimator accuracy, sensor noise on, ΔV 0.2 m/s from 8 directions (0, 45, ..., 315°), once with the
   wrenches estimated from joint torques (`ankle_ft=None`, the G1 default) and once from simulated ankle
   F/T sensors (`ankle_ft=True`): per trial the RMS of the horizontal COG position, COG velocity and ZMP
   estimates against simulator truth; summary = the maximum over directions of each, per wrench source.
b. push detection, noise on, ΔV 0.1 and 0.2 m/s from the 8 directions: detected?, latency after the push
   start, and the error of the estimated push direction (wrapped to [-180, 180]°); summary = all detected?,
   the largest latency and the largest |direction error|.
c. false alarms: 60 s of quiet standing with noise on and no push: how many times the push flag rises.
d. regulator effect, ΔV 0.2 m/s from the 8 directions, noise off and on, variants "full" and
   "no-regulator": the angular-momentum decay time `am_decay_s` (after the push until |L| about the COG
   stays under 10 % of its peak) and the true ZMP's peak-to-peak along the push after it (`zmp_p2p_m`), and
   per direction the relative change (full - no-regulator) / no-regulator; summary = min/max of those.

Trials shared by several parts (e.g. the noisy full-controller ΔV 0.2 push) run once. A progress line per
trial goes to stderr; the tables go to stdout, or with `--json` exactly one JSON object does.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from wbc_push.sim.trial import PushRequest, TrialSpec, run_trial

PARTS = ("a", "b", "c", "d")
PUSH_BODY = "pelvis"
PUSH_DURATION_S = 0.1
ESTIMATOR_DV = 0.2
DETECTION_DVS = (0.1, 0.2)
REGULATOR_DV = 0.2
QUIET_DURATION_S = 60.0
RMS_KEYS = ("com_rms_m", "comd_rms_mps", "zmp_rms_m")
WRENCH_SOURCES = {"torque": None, "ankle_ft": True}      # label -> TrialSpec.ankle_ft
REGULATOR_VARIANTS = ("full", "no-regulator")
REGULATOR_METRICS = ("am_decay_s", "zmp_p2p_m")


# --- trials ------------------------------------------------------------------------------------
def _spec(direction: float | None, dv: float = 0.0, variant: str = "full", noise: bool = True,
          ankle_ft: bool | None = None, duration: float | None = None, seed: int = 0) -> TrialSpec:
    push = None if direction is None else PushRequest(PUSH_BODY, direction, dv, PUSH_DURATION_S)
    return TrialSpec(robot="g1", tasks="default", variant=variant, gait="stand", push=push, duration=duration,
                     seed=seed, ankle_ft=ankle_ft, noise=noise)


def run_one(spec: TrialSpec) -> dict[str, Any]:
    """One trial in a worker process: the result's scalars and metrics (no log, to keep the pickles small)."""
    start = time.perf_counter()
    r = run_trial(spec)
    return {"fell": bool(r.fell), "recovered": bool(r.recovered), "qp_failures": int(r.qp_failures),
            "duration_s": float(r.duration_s), "metrics": r.metrics, "wall_s": round(time.perf_counter() - start, 2)}


def describe(spec: TrialSpec) -> str:
    parts = [spec.variant]
    if spec.push is None:
        parts.append("no push")
    else:
        parts.append(f"{spec.push.direction_deg:g}° ΔV {spec.push.dv:g}")
    parts.append("noise" if spec.noise else "no noise")
    if spec.ankle_ft:
        parts.append("ankle F/T")
    if spec.duration is not None:
        parts.append(f"{spec.duration:g} s")
    return ", ".join(parts)


def run_all(specs: Sequence[TrialSpec], workers: int, attempts: int = 3) -> dict[TrialSpec, dict[str, Any]]:
    """Run each distinct spec once (longest first, so the 60 s trial does not finish last), in parallel.

    If a worker process dies (the pool breaks), the trials still missing run again in a fresh pool, up to
    `attempts` pools in all; the trials are deterministic, so a rerun gives the same result.
    """
    unique = sorted(dict.fromkeys(specs), key=lambda s: -(s.duration or 0.0))
    results: dict[TrialSpec, dict[str, Any]] = {}
    for attempt in range(1, attempts + 1):
        missing = [spec for spec in unique if spec not in results]
        if not missing:
            break
        if attempt > 1:
            print(f"worker pool broke; rerunning the {len(missing)} missing trials (attempt {attempt})",
                  file=sys.stderr, flush=True)
        try:
            with ProcessPoolExecutor(max_workers=max(1, workers)) as pool:
                futures = {pool.submit(run_one, spec): spec for spec in missing}
                for future in as_completed(futures):
                    spec = futures[future]
                    result = results[spec] = future.result()
                    verdict = "FELL" if result["fell"] else ("recovered" if result["recovered"] else "standing")
                    print(f"[{len(results)}/{len(unique)}] {describe(spec)} -> {verdict}, "
                          f"{result['qp_failures']} QP failures, {result['wall_s']:.1f} s", file=sys.stderr,
                          flush=True)
        except BrokenProcessPool:
            if attempt == attempts:
                raise
    return results


# --- the parts ---------------------------------------------------------------------------------
def wrap_deg(angle: float) -> float:
    """An angle in degrees wrapped to [-180, 180)."""
    return (angle + 180.0) % 360.0 - 180.0


def _max(values: Iterable[float | None]) -> float | None:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return max(finite) if finite else None


def _min(values: Iterable[float | None]) -> float | None:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return min(finite) if finite else None


def _health(results: Iterable[dict[str, Any]]) -> dict[str, int]:
    rows = list(results)
    return {"trials": len(rows), "fell": sum(r["fell"] for r in rows),
            "qp_failures": sum(r["qp_failures"] for r in rows)}


def part_a_specs(directions: Sequence[float], seed: int) -> list[TrialSpec]:
    return [_spec(d, ESTIMATOR_DV, ankle_ft=ft, seed=seed) for ft in WRENCH_SOURCES.values() for d in directions]


def part_a(results: dict[TrialSpec, dict[str, Any]], directions: Sequence[float], seed: int) -> dict[str, Any]:
    rows, summary = [], {}
    for source, ft in WRENCH_SOURCES.items():
        mine = []
        for d in directions:
            r = results[_spec(d, ESTIMATOR_DV, ankle_ft=ft, seed=seed)]
            mine.append(r)
            rows.append({"wrenches": source, "direction_deg": d, **{k: r["metrics"]["estimator"][k] for k in RMS_KEYS},
                         "fell": r["fell"]})
        summary[source] = {f"max_{k}": _max(row[k] for row in rows if row["wrenches"] == source) for k in RMS_KEYS}
        summary[source].update(_health(mine))
    return {"rows": rows, "summary": summary}


def part_b_specs(directions: Sequence[float], seed: int) -> list[TrialSpec]:
    return [_spec(d, dv, seed=seed) for dv in DETECTION_DVS for d in directions]


def part_b(results: dict[TrialSpec, dict[str, Any]], directions: Sequence[float], seed: int) -> dict[str, Any]:
    rows = []
    for dv in DETECTION_DVS:
        for d in directions:
            r = results[_spec(d, dv, seed=seed)]
            det = r["metrics"]["detection"]
            estimated = det["direction_deg"]
            error = None if estimated is None else wrap_deg(estimated - d)
            rows.append({"dv_mps": dv, "direction_deg": d, "detected": bool(det["detected"]),
                         "latency_s": det["latency_s"], "direction_est_deg": estimated, "direction_error_deg": error,
                         "push_detections": r["metrics"]["push_detections"], "fell": r["fell"]})
    summary = {"all_detected": all(row["detected"] for row in rows),
               "max_latency_s": _max(row["latency_s"] for row in rows),
               "max_abs_direction_error_deg": _max(None if row["direction_error_deg"] is None
                                                   else abs(row["direction_error_deg"]) for row in rows),
               "max_push_detections_per_trial": max(row["push_detections"] for row in rows)}
    for dv in DETECTION_DVS:
        mine = [row for row in rows if row["dv_mps"] == dv]
        summary[f"dv_{dv:g}"] = {"all_detected": all(row["detected"] for row in mine),
                                 "max_latency_s": _max(row["latency_s"] for row in mine),
                                 "max_abs_direction_error_deg": _max(None if row["direction_error_deg"] is None
                                                                     else abs(row["direction_error_deg"])
                                                                     for row in mine)}
    summary.update(_health(results[_spec(row["direction_deg"], row["dv_mps"], seed=seed)] for row in rows))
    return {"rows": rows, "summary": summary}


def part_c_specs(quiet_s: float, seed: int) -> list[TrialSpec]:
    return [_spec(None, duration=quiet_s, seed=seed)]


def part_c(results: dict[TrialSpec, dict[str, Any]], quiet_s: float, seed: int) -> dict[str, Any]:
    r = results[_spec(None, duration=quiet_s, seed=seed)]
    return {"summary": {"duration_s": r["duration_s"], "push_detections": r["metrics"]["push_detections"],
                        "fell": r["fell"], "qp_failures": r["qp_failures"]}}


def part_d_specs(directions: Sequence[float], seed: int) -> list[TrialSpec]:
    return [_spec(d, REGULATOR_DV, variant=v, noise=noise, seed=seed)
            for noise in (False, True) for v in REGULATOR_VARIANTS for d in directions]


def relative_change(full: float | None, baseline: float | None) -> float | None:
    """(full - baseline) / baseline, or None when undefined."""
    if full is None or baseline is None or baseline == 0.0:
        return None
    return (full - baseline) / baseline


def part_d(results: dict[TrialSpec, dict[str, Any]], directions: Sequence[float], seed: int) -> dict[str, Any]:
    rows, summary = [], {}
    for noise in (False, True):
        mine = []
        for d in directions:
            row: dict[str, Any] = {"noise": noise, "direction_deg": d}
            by_variant = {v: results[_spec(d, REGULATOR_DV, variant=v, noise=noise, seed=seed)]
                          for v in REGULATOR_VARIANTS}
            mine += by_variant.values()
            for key in REGULATOR_METRICS:
                for v, r in by_variant.items():
                    row[f"{key}_{v}"] = r["metrics"][key]
                row[f"{key}_rel_change"] = relative_change(*(row[f"{key}_{v}"] for v in REGULATOR_VARIANTS))
            row["fell"] = {v: r["fell"] for v, r in by_variant.items()}
            rows.append(row)
        label = "noise_on" if noise else "noise_off"
        summary[label] = {}
        for key in REGULATOR_METRICS:
            changes = [row[f"{key}_rel_change"] for row in rows if row["noise"] == noise]
            summary[label][f"{key}_rel_change_min"] = _min(changes)
            summary[label][f"{key}_rel_change_max"] = _max(changes)
        summary[label].update(_health(mine))
    return {"rows": rows, "summary": summary}


# --- output ------------------------------------------------------------------------------------
def _f(value: Any, scale: float = 1.0, digits: int = 3) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return f"{value * scale:.{digits}f}"


def print_tables(report: dict[str, Any], out: Any = sys.stdout) -> None:
    parts = report["parts"]
    if "a" in parts:
        print("a. estimator RMS (noise on, ΔV 0.2 m/s)", file=out)
        print(f"  {'wrenches':<9} {'dir [°]':>7} {'COG [mm]':>9} {'COG vel [mm/s]':>15} {'ZMP [mm]':>9}", file=out)
        for row in parts["a"]["rows"]:
            print(f"  {row['wrenches']:<9} {row['direction_deg']:7g} {_f(row['com_rms_m'], 1e3, 2):>9} "
                  f"{_f(row['comd_rms_mps'], 1e3, 2):>15} {_f(row['zmp_rms_m'], 1e3, 2):>9}", file=out)
        for source, s in parts["a"]["summary"].items():
            print(f"  max {source:<9}     {_f(s['max_com_rms_m'], 1e3, 2):>9} {_f(s['max_comd_rms_mps'], 1e3, 2):>15} "
                  f"{_f(s['max_zmp_rms_m'], 1e3, 2):>9}   ({s['fell']} fell of {s['trials']})", file=out)
    if "b" in parts:
        print("b. push detection (noise on)", file=out)
        print(f"  {'ΔV':>4} {'dir [°]':>7} {'detected':>8} {'latency [ms]':>12} {'est dir [°]':>11} "
              f"{'error [°]':>9} {'rises':>5}", file=out)
        for row in parts["b"]["rows"]:
            print(f"  {row['dv_mps']:4g} {row['direction_deg']:7g} {_f(row['detected']):>8} "
                  f"{_f(row['latency_s'], 1e3, 0):>12} {_f(row['direction_est_deg'], 1, 1):>11} "
                  f"{_f(row['direction_error_deg'], 1, 2):>9} {row['push_detections']:5d}", file=out)
        s = parts["b"]["summary"]
        print(f"  all detected: {_f(s['all_detected'])}, max latency {_f(s['max_latency_s'], 1e3, 0)} ms, "
              f"max |direction error| {_f(s['max_abs_direction_error_deg'], 1, 2)}°", file=out)
    if "c" in parts:
        s = parts["c"]["summary"]
        print(f"c. quiet standing {s['duration_s']:g} s (noise on): {s['push_detections']} push detections, "
              f"fell: {_f(s['fell'])}, {s['qp_failures']} QP failures", file=out)
    if "d" in parts:
        print("d. regulator effect (ΔV 0.2 m/s): full vs no-regulator", file=out)
        print(f"  {'noise':<5} {'dir [°]':>7} {'AM decay full/noreg [s]':>24} {'rel':>7} "
              f"{'ZMP p2p full/noreg [mm]':>24} {'rel':>7}", file=out)
        for row in parts["d"]["rows"]:
            decay = f"{_f(row['am_decay_s_full'])} / {_f(row['am_decay_s_no-regulator'])}"
            p2p = f"{_f(row['zmp_p2p_m_full'], 1e3, 1)} / {_f(row['zmp_p2p_m_no-regulator'], 1e3, 1)}"
            print(f"  {'on' if row['noise'] else 'off':<5} {row['direction_deg']:7g} {decay:>24} "
                  f"{_f(row['am_decay_s_rel_change'], 100, 1) + '%':>7} {p2p:>24} "
                  f"{_f(row['zmp_p2p_m_rel_change'], 100, 1) + '%':>7}", file=out)
        for label, s in parts["d"]["summary"].items():
            print(f"  {label}: AM decay change {_f(s['am_decay_s_rel_change_min'], 100, 1)}% .. "
                  f"{_f(s['am_decay_s_rel_change_max'], 100, 1)}%, ZMP p2p change "
                  f"{_f(s['zmp_p2p_m_rel_change_min'], 100, 1)}% .. {_f(s['zmp_p2p_m_rel_change_max'], 100, 1)}% "
                  f"({s['fell']} fell of {s['trials']})", file=out)
    print(f"{report['trials']} trials in {report['wall_s']:.1f} s", file=out)


# --- entry point -------------------------------------------------------------------------------
def parse_parts(text: str) -> tuple[str, ...]:
    parts = tuple(dict.fromkeys(p.strip().lower() for p in text.split(",") if p.strip()))
    bad = [p for p in parts if p not in PARTS]
    if bad or not parts:
        raise argparse.ArgumentTypeError(f"parts must be a comma-separated subset of {','.join(PARTS)}")
    return parts


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", type=parse_parts, default=PARTS, help="comma-separated subset of a,b,c,d")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--directions", type=int, default=8, help="push directions, evenly spaced (default 8)")
    parser.add_argument("--quiet-duration", type=float, default=QUIET_DURATION_S,
                        help="seconds of quiet standing for part c (default 60)")
    parser.add_argument("--seed", type=int, default=0, help="noise seed of every trial (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    args = parser.parse_args(argv)
    directions = [360.0 * i / args.directions for i in range(args.directions)]
    start = time.perf_counter()

    specs: list[TrialSpec] = []
    if "a" in args.parts:
        specs += part_a_specs(directions, args.seed)
    if "b" in args.parts:
        specs += part_b_specs(directions, args.seed)
    if "c" in args.parts:
        specs += part_c_specs(args.quiet_duration, args.seed)
    if "d" in args.parts:
        specs += part_d_specs(directions, args.seed)
    results = run_all(specs, args.workers)

    parts: dict[str, Any] = {}
    if "a" in args.parts:
        parts["a"] = part_a(results, directions, args.seed)
    if "b" in args.parts:
        parts["b"] = part_b(results, directions, args.seed)
    if "c" in args.parts:
        parts["c"] = part_c(results, args.quiet_duration, args.seed)
    if "d" in args.parts:
        parts["d"] = part_d(results, directions, args.seed)
    report = {"command": " ".join(["examples/push_evaluation.py", *(sys.argv[1:] if argv is None else argv)]),
              "directions_deg": directions, "seed": args.seed, "push_body": PUSH_BODY,
              "push_duration_s": PUSH_DURATION_S, "trials": len(results), "parts": parts,
              "summary": {name: part["summary"] for name, part in parts.items()},
              "wall_s": round(time.perf_counter() - start, 2)}
    if args.json:
        print(json.dumps(report))
    else:
        print_tables(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
