"""The report of a `wbc-push trials` run: `report.md` and PNG figures (matplotlib, Agg, no pyplot state).

- success against ΔV with Wilson 95 % intervals, one series per push direction (one panel per walking phase);
- the sensitivity: per parameter, the logistic fit of failure on it (log-odds per standard deviation, with
  its Wald interval) and the success per quartile of it (`wbc_push.analysis.trial_stats`), as a table and
  as two figures (the slopes, and the binned success of the four parameters with the largest |z|);
- the worst trials (failures at the smallest pushes first), each with the command that replays it with its log.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from wbc_push.analysis.trial_stats import binned_success, features, logistic_fit, wilson
from wbc_push.extras import missing_extra
from wbc_push.output import atomic_write_bytes, atomic_write_text
from wbc_push.trials import BASE_FIELDS, TrialsPlan, replay_command

try:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
except ModuleNotFoundError as exc:
    raise missing_extra(exc, "wbc_push.analysis.trials_report (the trials' figures)") from exc

DPI = 100
WORST = 10                # trials listed with their replay command
SENSITIVITY_ROWS = 20     # parameters in the table, by |z|
Row = Mapping[str, str]


def _save(fig: Figure, path: Path) -> Path:
    import io

    FigureCanvasAgg(fig)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI)
    atomic_write_bytes(path, buffer.getvalue())
    return path


def _ok(row: Row) -> bool:
    return row["recovered"] == "1"


def groups(rows: Sequence[Row], keys: Sequence[str]) -> dict[tuple, list[Row]]:
    out: dict[tuple, list[Row]] = {}
    for row in rows:
        out.setdefault(tuple(float(row[k]) for k in keys), []).append(row)
    return dict(sorted(out.items()))


def rate_line(rows: Sequence[Row]) -> tuple[int, int, float, float, float]:
    k, n = sum(_ok(r) for r in rows), len(rows)
    low, high = wilson(k, n)
    return k, n, (k / n if n else float("nan")), low, high


def success_vs_dv_figure(rows: Sequence[Row], gait: str, path: Path) -> Path:
    phases = sorted({float(r["phase"]) for r in rows}) if gait == "walk" else [0.0]
    fig = Figure(figsize=(6.4 * min(len(phases), 2), 4.2 * ((len(phases) + 1) // 2)))
    for i, phase in enumerate(phases):
        ax = fig.add_subplot((len(phases) + 1) // 2, min(len(phases), 2), i + 1)
        here = [r for r in rows if float(r["phase"]) == phase]
        by_direction = groups(here, ("direction_deg",))
        spread = 0.002 * (max((float(r["dv_mps"]) for r in here), default=0.0) or 1.0)
        for i, ((direction,), group) in enumerate(by_direction.items()):
            points = groups(group, ("dv_mps",))
            # directions with the same ΔV side by side (shifted by a fraction of a percent), not on top
            dv = np.array([key[0] for key in points]) + spread * (i - 0.5 * (len(by_direction) - 1))
            stats = [rate_line(g) for g in points.values()]
            rate = np.array([s[2] for s in stats])
            # (the interval's ends round to a hair past the rate at 0 or n of n: error bars are never negative)
            err = np.maximum(np.array([[s[2] - s[3] for s in stats], [s[4] - s[2] for s in stats]]), 0.0)
            ax.errorbar(dv, rate, yerr=err, marker="o", capsize=3, label=f"{direction:g}°")
        ax.set_xlabel("ΔV (m/s)")
        ax.set_ylabel("recovered (Wilson 95 %)")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{gait}" + (f", phase {phase:g}" if gait == "walk" else ""))
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return _save(fig, path)


def sensitivity(rows: Sequence[Row]) -> list[dict]:
    """Per feature: the logistic fit of failure and the binned success, sorted by |z| (largest first)."""
    parameter_columns = [k for k in rows[0] if k not in BASE_FIELDS]
    failed = np.array([not _ok(r) for r in rows], float)
    recovered = 1.0 - failed
    out = []
    for name, x in features(rows, parameter_columns).items():
        fit = logistic_fit(x, failed)
        if fit is None:
            continue
        out.append({"feature": name, "fit": fit, "bins": binned_success(x, recovered)})
    return sorted(out, key=lambda e: -abs(e["fit"].z))


def sensitivity_figures(entries: Sequence[dict], out_dir: Path) -> list[Path]:
    shown = list(entries[:SENSITIVITY_ROWS])[::-1]
    fig = Figure(figsize=(7.5, 0.32 * len(shown) + 1.4))
    ax = fig.add_subplot(1, 1, 1)
    slopes = np.array([e["fit"].slope for e in shown])
    half = np.array([e["fit"].interval[1] - e["fit"].slope for e in shown])
    ax.barh(range(len(shown)), slopes, xerr=half, color=["tab:red" if s > 0 else "tab:blue" for s in slopes],
            capsize=2)
    ax.set_yticks(range(len(shown)), [e["feature"] for e in shown], fontsize=7)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("log-odds of failure per standard deviation (95 % Wald)")
    ax.set_title("which drawn parameters predict failure")
    fig.tight_layout()
    paths = [_save(fig, out_dir / "sensitivity.png")]
    top = list(entries[:4])
    if top:
        fig = Figure(figsize=(9.6, 6.4))
        for i, e in enumerate(top):
            ax = fig.add_subplot(2, 2, i + 1)
            centres, rates, err = [], [], [[], []]
            for low, high, k, n in e["bins"]:
                if n == 0:          # (a quartile edge shared by tied values leaves a bin empty)
                    continue
                lo, hi = wilson(k, n)
                rate = k / n if n else float("nan")
                centres.append(0.5 * (low + high))
                rates.append(rate)
                err[0].append(max(rate - lo, 0.0))
                err[1].append(max(hi - rate, 0.0))
            ax.errorbar(centres, rates, yerr=err, marker="o", capsize=3)
            ax.set_ylim(-0.05, 1.05)
            ax.set_title(e["feature"], fontsize=8)
            ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3))    # (mm-sized offsets, ms delays)
            ax.locator_params(axis="x", nbins=5)
            ax.set_ylabel("recovered per quartile")
            ax.grid(True, alpha=0.3)
        fig.tight_layout()
        paths.append(_save(fig, out_dir / "sensitivity_binned.png"))
    return paths


def worst_trials(rows: Sequence[Row]) -> list[Row]:
    """The trials that did not recover, smallest push (fraction, then ΔV) first, then the earliest fall."""
    def key(r: Row) -> tuple:
        fraction = float(r["dv_fraction"]) if r["dv_fraction"] else float(r["dv_mps"])
        return fraction, float(r["fall_time_s"]) if r["fall_time_s"] else float("inf"), int(r["trial_seed"])

    return sorted((r for r in rows if not _ok(r)), key=key)


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def write_trials_report(out_dir: str | Path, rows: Sequence[Row], plan: TrialsPlan, elapsed_s: float | None = None,
                        workers: int = 1, resumed: int = 0, envelope: str | None = None) -> dict:
    """Write `out_dir/report.md` and its figures; returns the headline figures (for `--json`)."""
    out_dir = Path(out_dir)
    k, n, rate, low, high = rate_line(rows)
    figures = [success_vs_dv_figure(rows, plan.gait, out_dir / "success_vs_dv.png")] if rows else []
    entries = sensitivity(rows) if rows else []
    if entries:
        figures += sensitivity_figures(entries, out_dir)
    push = (f"ΔV = one of {', '.join(f'{f:g}' for f in plan.dv_fractions)} × the nominal dv_max of its direction"
            + (" and phase" if plan.gait == "walk" else "") + f" (from {envelope})" if plan.dv_fractions
            else f"ΔV one of {', '.join(f'{v:g}' for v in plan.dv_values)} m/s")
    lines = ["# Sim-to-real trials", "",
             f"- {n} trials (seeds {plan.first_seed}-{plan.first_seed + plan.n - 1}), robot {plan.robot}, task file "
             f"{plan.tasks}, reality profile **{plan.profile}**"
             + (f" without {', '.join(plan.without)}" if plan.without else "")
             + f", variant {plan.variant}, gait {plan.gait}",
             f"- push on {plan.body} for {plan.push_duration:g} s, direction one of "
             f"{', '.join(f'{d:g}°' for d in plan.directions)}"
             + (f", phase one of {', '.join(f'{p:g}' for p in plan.phases)}" if plan.gait == "walk" else "")
             + f"; {push}; everything drawn per trial seed",
             f"- **recovered {k}/{n} = {_pct(rate)}** (Wilson 95 %: {_pct(low)} - {_pct(high)})"]
    if elapsed_s is not None:
        lines.append(f"- wall time of this run: {elapsed_s:.0f} s on {workers} worker(s)"
                     + (f"; {resumed} trials resumed from an earlier run" if resumed else ""))
    lines += ["", "## Success per direction" + (" and phase" if plan.gait == "walk" else ""), "",
              "| " + ("phase | " if plan.gait == "walk" else "") + "direction | ΔV (m/s) | recovered | rate | "
              "Wilson 95 % |", "|" + "---|" * (6 if plan.gait == "walk" else 5)]
    keys = ("phase", "direction_deg", "dv_mps") if plan.gait == "walk" else ("direction_deg", "dv_mps")
    for key, group in groups(rows, keys).items():
        gk, gn, grate, glow, ghigh = rate_line(group)
        lead = f"| {key[0]:g} | " if plan.gait == "walk" else "| "
        lines.append(f"{lead}{key[-2]:g}° | {key[-1]:.4f} | {gk}/{gn} | {_pct(grate)} | {_pct(glow)} - {_pct(ghigh)} |")
    lines += ["", "![success against ΔV](success_vs_dv.png)", "", "## Sensitivity", ""]
    if not entries:
        lines.append("No trial failed (or every parameter was constant): there is nothing to fit.")
    else:
        lines += ["Univariate logistic fits of failure on each drawn parameter (per-joint ones as leg and all-joint "
                  "means, per-link ones as their mean), standardised: the change in the log-odds of failure per "
                  "standard deviation, with its 95 % Wald interval; and the success rate in each quartile of the "
                  "parameter (lowest to highest). Positive: failures come with larger values. Parameters are drawn "
                  "independently, so each slope is that parameter's own effect plus noise; with few failures the "
                  "intervals are wide.", "",
                  "| parameter | log-odds / SD | 95 % | z | recovered per quartile |", "|---|---|---|---|---|"]
        for e in entries[:SENSITIVITY_ROWS]:
            fit = e["fit"]
            lo, hi = fit.interval
            quartiles = ", ".join(f"{bk}/{bn}" for _, _, bk, bn in e["bins"])
            lines.append(f"| {e['feature']} | {fit.slope:+.2f} | {lo:+.2f} .. {hi:+.2f} | {fit.z:+.1f} | {quartiles} |")
        lines += ["", "![sensitivity](sensitivity.png)", "", "![binned success](sensitivity_binned.png)"]
    worst = worst_trials(rows)
    lines += ["", "## Worst trials", ""]
    if not worst:
        lines.append("Every trial recovered.")
    else:
        lines += [f"The {min(len(worst), WORST)} of {len(worst)} failed trials at the smallest pushes; each command "
                  "replays the trial (the same drawn robot, noise and push, bit for bit) and writes its log; the "
                  "controller's arithmetic is not bit-reproducible from process to process, and a trial near "
                  "its limit can end otherwise (docs/sim2real.md, Replay).", ""]
        for r in worst[:WORST]:
            log = f"trial-{r['trial_seed']}.npz"
            outcome = f"fell at {float(r['fall_time_s']):.2f} s" if r["fall_time_s"] else "not recovered"
            lines += [f"- seed {r['trial_seed']}: {float(r['direction_deg']):g}°"
                      + (f", phase {float(r['phase']):g}" if plan.gait == "walk" else "")
                      + f", ΔV {float(r['dv_mps']):.4f} m/s: {outcome}",
                      f"  `{replay_command(r, plan, log)}`"]
    lines.append("")
    path = out_dir / "report.md"
    atomic_write_text(path, "\n".join(lines))
    return {"trials": n, "recovered": k, "success": rate, "wilson_low": low, "wilson_high": high,
            "report": str(path), "figures": [str(f) for f in figures],
            "sensitivity": [{"feature": e["feature"], "log_odds_per_sd": e["fit"].slope, "z": e["fit"].z}
                            for e in entries[:SENSITIVITY_ROWS]],
            "worst": [{"trial_seed": int(r["trial_seed"]), "replay": replay_command(r, plan)} for r in worst[:WORST]]}


def mcnemar_p(only_first: int, only_second: int) -> float:
    """Exact two-sided McNemar p-value: the discordant pairs under "either file equally likely", a binomial
    with p = 1/2 (the paired test for two files run on the same seeds)."""
    n = only_first + only_second
    if n == 0:
        return 1.0
    k = min(only_first, only_second)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def write_comparison(out_dir: str | Path, plan: TrialsPlan, results: Sequence[tuple[str, Sequence[Row], float]],
                     envelope: str | None = None) -> dict:
    """`out_dir/comparison.md`: two task files on the same seeds (the same robots and pushes), side by side:
    each one's success with its Wilson 95 % interval, per direction (and phase) too, and the paired counts
    (recovered with one file only) with the exact McNemar p-value. Returns the figures (for `--json`)."""
    out_dir = Path(out_dir)
    (first, rows_a, _), (second, rows_b, _) = results
    by_seed_b = {r["trial_seed"]: r for r in rows_b}
    pairs = [(a, by_seed_b[a["trial_seed"]]) for a in rows_a if a["trial_seed"] in by_seed_b]
    only_a = sum(1 for a, b in pairs if _ok(a) and not _ok(b))
    only_b = sum(1 for a, b in pairs if _ok(b) and not _ok(a))
    p = mcnemar_p(only_a, only_b)
    sides = []
    for tasks, rows, elapsed in results:
        k, n, rate, low, high = rate_line(rows)
        sides.append({"tasks": tasks, "trials": n, "recovered": k, "success": rate, "wilson_low": low,
                      "wilson_high": high, "elapsed_s": round(elapsed, 1)})
    a, b = sides
    separated = a["success"] > b["wilson_high"] and b["success"] < a["wilson_low"]
    push = (f"ΔV {', '.join(f'{f:g}' for f in plan.dv_fractions)} × the nominal dv_max of its direction"
            + (f" (from {envelope})" if envelope else "") if plan.dv_fractions
            else f"ΔV one of {', '.join(f'{v:g}' for v in plan.dv_values)} m/s")
    lines = ["# Two task files on the same randomised trials", "",
             f"- {len(pairs)} trials (seeds {plan.first_seed}-{plan.first_seed + plan.n - 1}), each with the same "
             f"drawn robot (reality profile **{plan.profile}**) and push for both files; gait {plan.gait}, "
             f"variant {plan.variant}, {push}",
             "- reports of each: [tasks/report.md](tasks/report.md), [compare/report.md](compare/report.md)", "",
             "| task file | recovered | rate | Wilson 95 % | wall of this run (s; 0: resumed) |",
             "|---|---|---|---|---|"]
    for side in sides:
        lines.append(f"| {side['tasks']} | {side['recovered']}/{side['trials']} | {_pct(side['success'])} | "
                     f"{_pct(side['wilson_low'])} - {_pct(side['wilson_high'])} | {side['elapsed_s']:.0f} |")
    verdict = ("**outside both intervals**: the first file's rate is above the second's interval and the second's "
               "below the first's" if separated else
               "the rates are not outside both intervals" + (" (the first file lower)" if a["success"] < b["success"]
                                                              else ""))
    lines += ["", f"- paired: {only_a} trials recovered only with {first}, {only_b} only with {second}; exact "
              f"McNemar p = {p:.3g}", f"- {verdict}", "",
              "## Per direction" + (" and phase" if plan.gait == "walk" else ""), "",
              f"| {'phase | ' if plan.gait == 'walk' else ''}direction | {first} | {second} |",
              "|" + "---|" * (4 if plan.gait == "walk" else 3)]
    keys = ("phase", "direction_deg") if plan.gait == "walk" else ("direction_deg",)
    groups_b = groups(rows_b, keys)
    for key, group in groups(rows_a, keys).items():
        cells = []
        for g in (group, groups_b.get(key, [])):
            gk, gn, _, glow, ghigh = rate_line(g)
            cells.append(f"{gk}/{gn} ({_pct(glow)} - {_pct(ghigh)})")
        lead = f"{key[0]:g} | " if plan.gait == "walk" else ""
        lines.append(f"| {lead}{key[-1]:g}° | {cells[0]} | {cells[1]} |")
    lines.append("")
    path = out_dir / "comparison.md"
    atomic_write_text(path, "\n".join(lines))
    return {"files": sides, "paired_trials": len(pairs), "only_first": only_a, "only_second": only_b,
            "mcnemar_p": p, "outside_both_intervals": separated, "report": str(path)}
