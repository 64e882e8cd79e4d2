"""Figures and report of a push-envelope sweep (matplotlib, Agg, no pyplot state).

Every function takes the rows of `wbc_push.envelope.run_envelope` (or `read_envelope_csv`): a polar plot per
variant (dv_max and the capturability bounds against the push direction, one panel per walking phase) and a
heatmap of dv_max as a fraction of the N-step bound (variant x direction, one panel per walking phase).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from wbc_push.extras import missing_extra
from wbc_push.output import atomic_write_text

try:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
except ModuleNotFoundError as exc:
    raise missing_extra(exc, "wbc_push.analysis.envelope_plots (the envelope's figures)") from exc

DPI = 100
Row = Mapping[str, object]

_BOUND_STYLE = (("bound_dv0_mps", "ΔV₀ bound (no step)", "tab:green"),
                ("bound_dv1_mps", "ΔV₁ bound (1 step)", "tab:orange"),
                ("bound_dvN_mps", "ΔV_N bound (N steps)", "tab:red"))


def _new_figure(width_in: float, height_in: float) -> Figure:
    figure = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _unique(values: Sequence) -> list:
    return sorted(set(values))


def _value(row: Row, key: str) -> float:
    value = row.get(key)
    return math.nan if value is None else float(value)


def _phase_title(gait: str, phase: float) -> str:
    return f"walk, phase {phase:.2f}" if gait == "walk" else "stand"


def _closed(theta: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return (np.append(theta, theta[0]), np.append(r, r[0])) if len(theta) > 2 else (theta, r)


def polar_plot(rows: Sequence[Row], variant: str, path: str | Path) -> Path:
    """dv_max and the ΔV_0/ΔV_1/ΔV_N bounds against the push direction (0° = forward along the initial heading,
    counter-clockwise)."""
    mine = [r for r in rows if r["variant"] == variant]
    if not mine:
        raise ValueError(f"no rows for variant '{variant}'")
    gait = str(mine[0]["gait"])
    phases = _unique(float(r["phase"]) for r in mine)
    cols = min(len(phases), 2)
    nrows = math.ceil(len(phases) / cols)
    figure = _new_figure(max(4.4 * cols, 5.6), 4.4 * nrows + 0.6)
    rmax = max([_value(r, k) for r in mine for k in ("dv_max_mps", *(s[0] for s in _BOUND_STYLE))
                if not math.isnan(_value(r, k))] or [1.0])
    for i, phase in enumerate(phases):
        ax = figure.add_subplot(nrows, cols, i + 1, projection="polar")
        cells = sorted((r for r in mine if float(r["phase"]) == phase),
                       key=lambda r: float(r["direction_deg"]))
        theta = np.deg2rad([float(r["direction_deg"]) for r in cells])
        for key, label, color in _BOUND_STYLE:
            t, r = _closed(theta, np.array([_value(c, key) for c in cells]))
            ax.plot(t, r, "--o", color=color, lw=1.2, ms=3, label=label)
        t, r = _closed(theta, np.array([_value(c, "dv_max_mps") for c in cells]))
        ax.plot(t, r, "-o", color="tab:blue", lw=2.2, ms=5, label="dv_max (recovered)")
        ax.set_ylim(0.0, 1.08 * rmax)
        ax.set_title(_phase_title(gait, phase), fontsize=10)
        if i == 0:
            ax.legend(loc="upper left", bbox_to_anchor=(-0.25, 1.18), fontsize=7)
    figure.suptitle(f"Push envelope, variant {variant}\n(m/s; 0° = forward, 90° = left of the initial heading)",
                    fontsize=11)
    path = Path(path)
    figure.savefig(path)
    return path


def heatmap(rows: Sequence[Row], path: str | Path) -> Path:
    """dv_max / ΔV_N per variant (rows) and direction (columns), one panel per walking phase; empty = no bound."""
    if not rows:
        raise ValueError("no rows to plot")
    gait = str(rows[0]["gait"])
    variants = list(dict.fromkeys(str(r["variant"]) for r in rows))
    dirs = _unique(float(r["direction_deg"]) for r in rows)
    phases = _unique(float(r["phase"]) for r in rows)
    grids = []
    for phase in phases:
        grid = np.full((len(variants), len(dirs)), np.nan)
        for r in rows:
            if float(r["phase"]) == phase:
                grid[variants.index(str(r["variant"])), dirs.index(float(r["direction_deg"]))] = \
                    _value(r, "fraction_of_bound_N")
        grids.append(grid)
    finite = [g[np.isfinite(g)] for g in grids]
    vmax = max(1.0, *(float(f.max()) for f in finite if f.size))
    cols = min(len(phases), 2)
    nrows = math.ceil(len(phases) / cols)
    figure = _new_figure(max(5.6, max(4.0, 0.8 * len(dirs) + 2.2) * cols), (0.55 * len(variants) + 1.4) * nrows + 0.8)
    image = None
    for i, (phase, grid) in enumerate(zip(phases, grids, strict=True)):
        ax = figure.add_subplot(nrows, cols, i + 1)
        image = ax.imshow(np.ma.masked_invalid(grid), cmap="viridis", vmin=0.0, vmax=vmax, aspect="auto")
        ax.set_facecolor("0.85")
        ax.set_xticks(range(len(dirs)), [f"{d:g}°" for d in dirs])
        ax.set_yticks(range(len(variants)), variants)
        for (y, x), value in np.ndenumerate(grid):
            text = "—" if math.isnan(value) else f"{value:.2f}"
            light = not math.isnan(value) and value < 0.6 * vmax
            ax.text(x, y, text, ha="center", va="center", fontsize=8, color="white" if light else "black")
        ax.set_xlabel("push direction")
        ax.set_title(_phase_title(gait, phase), fontsize=10)
    if image is not None:
        figure.colorbar(image, ax=figure.axes, label="dv_max / ΔV_N bound", shrink=0.9)
    figure.suptitle("Recovered push dv_max as a fraction\nof the N-step capturability bound ΔV_N", fontsize=11)
    path = Path(path)
    figure.savefig(path)
    return path


def write_figures(rows: Sequence[Row], out_dir: str | Path) -> list[Path]:
    """The polar plot of every variant and the heatmap, as PNGs in `out_dir`."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if not rows:
        return []
    gait = str(rows[0]["gait"])
    figures = [polar_plot(rows, v, out_dir / f"polar_{gait}_{v}.png")
               for v in dict.fromkeys(str(r["variant"]) for r in rows)]
    figures.append(heatmap(rows, out_dir / f"heatmap_{gait}.png"))
    return figures


def _cell(value: object, digits: int = 3) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


TABLE_COLUMNS = (("variant", "variant"), ("gait", "gait"), ("phase", "phase"), ("direction_deg", "dir °"),
                 ("dv_max_mps", "dv_max"), ("bound_dv0_mps", "ΔV0"), ("bound_dv1_mps", "ΔV1"),
                 ("bound_dvN_mps", "ΔVN"), ("fraction_of_bound_0", "f0"), ("fraction_of_bound_1", "f1"),
                 ("fraction_of_bound_N", "fN"), ("trials", "trials"))


def table_cells(rows: Sequence[Row]) -> list[list[str]]:
    out = []
    for r in rows:
        line = []
        for key, _ in TABLE_COLUMNS:
            value = r.get(key)
            line.append(_cell(value, 2 if key == "phase" else 1 if key == "direction_deg" else 3))
        out.append(line)
    return out


def text_table(rows: Sequence[Row]) -> str:
    """The rows as an aligned plain-text table (speeds in m/s)."""
    header = [h for _, h in TABLE_COLUMNS]
    body = table_cells(rows)
    widths = [max(len(header[i]), *(len(b[i]) for b in body)) if body else len(header[i]) for i in range(len(header))]
    lines = ["  ".join(h.rjust(w) for h, w in zip(header, widths, strict=True))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(b, widths, strict=True)) for b in body]
    return "\n".join(lines)


def markdown_table(rows: Sequence[Row]) -> str:
    header = [h for _, h in TABLE_COLUMNS]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(b) + " |" for b in table_cells(rows)]
    return "\n".join(lines)


def push_side(direction_deg: float, support: str) -> str:
    """A walking push's direction named from the support foot, as IHMC's push tests do: inward is toward the
    stance foot's side, outward toward the swing foot's; forward and backward along the heading; a diagonal
    joins the two ("forward-inward")."""
    angle = math.radians(direction_deg)
    along, across = math.cos(angle), math.sin(angle)
    sagittal = "forward" if along > 1e-9 else "backward" if along < -1e-9 else ""
    toward_left = across > 1e-9
    lateral = "" if abs(across) <= 1e-9 else "inward" if toward_left == (support == "left") else "outward"
    return "-".join(name for name in (sagittal, lateral) if name)


def swing_phase_table(rows: Sequence[Row], single_support: float, double_support: float) -> str:
    """Walking rows by support foot and fraction of its single support (`gait.support_of_stride_phase`), each
    direction named from the support foot (`push_side`)."""
    from wbc_push.gait import support_of_stride_phase

    lines = ["| variant | support | swing phase | dir ° | push | dv_max |", "|---|---|---|---|---|---|"]
    for r in rows:
        if r["gait"] != "walk":
            continue
        where = support_of_stride_phase(float(r["phase"]), single_support, double_support)
        if where is None:
            continue
        foot, fraction = where
        lines.append(f"| {r['variant']} | {foot} | {fraction:.2f} | {float(r['direction_deg']):g} | "
                     f"{push_side(float(r['direction_deg']), foot)} | {float(r['dv_max_mps']):.3f} |")
    return "\n".join(lines)


def write_summary(out_dir: str | Path, rows: Sequence[Row], figures: Sequence[Path], command: str,
                  notes: Sequence[str] = (), sections: Sequence[tuple[str, str]] = ()) -> Path:
    """`out_dir/summary.md`: the command, the figures, the table and any further (title, markdown) sections."""
    out_dir = Path(out_dir)
    lines = ["# Push envelope", "", f"`{command}`", ""]
    lines += [f"- {n}" for n in notes]
    lines += ["", "dv_max: the largest recovered ΔV (m/s, bisection, smallest over the seeds). ΔV0/ΔV1/ΔVN: LIPM",
              "capturability bounds at the push (0, 1 and N steps). f0/f1/fN: dv_max over each bound; — where the",
              "bound is 0: the COG was already past the support polygon along the push when it began (standing: the",
              "robot was falling without a push; walking: the COG is past the stance foot in single support).", "",
              "## Figures", ""]
    for fig in figures:
        lines += [f"### {fig.name}", "", f"![{fig.stem}]({fig.name})", ""]
    lines += ["## Table", "", markdown_table(rows), ""]
    for title, text in sections:
        lines += [f"## {title}", "", text, ""]
    path = out_dir / "summary.md"
    atomic_write_text(path, "\n".join(lines))
    return path
