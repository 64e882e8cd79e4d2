"""Figures of push trials (matplotlib, Agg, no pyplot state): COG, ZMP, pelvis height and angular momentum.

Every function takes a trial log as written by `run_trial(..., keep_log=True)` and saves a PNG.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wbc_push.extras import missing_extra

try:
    from matplotlib.axes import Axes
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
except ModuleNotFoundError as exc:
    raise missing_extra(exc, "wbc_push.analysis.plots (the figures)") from exc

Log = dict[str, np.ndarray]

DPI = 100


@dataclass(frozen=True)
class PushPlot:
    """What one push figure shows besides the log: a title, the push window and the support polygon."""

    title: str
    push_start: float
    push_end: float
    polygon: np.ndarray | None = None     # (K, 2) support-polygon vertices at the push, the log's frame


def _new_figure(width_in: float, height_in: float) -> Figure:
    figure = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _shade_push(ax: Axes, plot: PushPlot) -> None:
    ax.axvspan(plot.push_start, plot.push_end, color="tab:red", alpha=0.15, label="push")


def _axis_panel(ax: Axes, log: Log, plot: PushPlot, axis: int) -> None:
    """COG (true, estimated) and true ZMP along one horizontal axis, with the support limits."""
    name = "xy"[axis]
    t = log["t"]
    ax.plot(t, log["zmp_true"][:, axis], color="tab:green", lw=0.8, alpha=0.8, label="ZMP (true)")
    ax.plot(t, log["com_true"][:, axis], color="tab:blue", lw=1.6, label="COG (true)")
    ax.plot(t, log["com_est"][:, axis], color="tab:orange", lw=1.2, ls="--", label="COG (estimated)")
    if plot.polygon is not None and len(plot.polygon):
        for limit in (plot.polygon[:, axis].min(), plot.polygon[:, axis].max()):
            ax.axhline(limit, color="0.3", lw=0.9, ls=":")
        ax.plot([], [], color="0.3", lw=0.9, ls=":", label="support limits")
    _shade_push(ax, plot)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{name} [m]")
    ax.set_title(f"{name}: COG and ZMP")
    ax.grid(alpha=0.3)


def _height_panel(ax: Axes, log: Log, plot: PushPlot) -> None:
    ax.plot(log["t"], log["pelvis"][:, 2], color="tab:purple", lw=1.4, label="pelvis height")
    ax.plot(log["t"], log["com_true"][:, 2], color="tab:blue", lw=1.0, ls="--", label="COG height (true)")
    _shade_push(ax, plot)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("z [m]")
    ax.set_title("heights")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")


def _polygon_outline(ax: Axes, polygon: np.ndarray | None) -> None:
    if polygon is not None and len(polygon):
        closed = np.vstack([polygon, polygon[:1]])
        ax.fill(closed[:, 0], closed[:, 1], color="0.85", label="support polygon")


def _top_panel(ax: Axes, log: Log, plot: PushPlot) -> None:
    """Top view: the support polygon, the ZMP and the COG's horizontal path."""
    _polygon_outline(ax, plot.polygon)
    ax.plot(log["zmp_true"][:, 0], log["zmp_true"][:, 1], color="tab:green", lw=0.6, alpha=0.7,
            label="ZMP (true)")
    ax.plot(log["com_true"][:, 0], log["com_true"][:, 1], color="tab:blue", lw=1.6, label="COG (true)")
    ax.plot(log["com_est"][:, 0], log["com_est"][:, 1], color="tab:orange", lw=1.0, ls="--",
            label="COG (estimated)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("top view")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")


def plot_push(log: Log, plot: PushPlot, path: Path) -> Path:
    """One push on a 2x2 grid: x(t) and y(t) of COG/ZMP, heights over time, and a top view."""
    figure = _new_figure(11.0, 7.5)
    axes = figure.subplots(2, 2)
    _axis_panel(axes[0, 0], log, plot, 0)
    _axis_panel(axes[0, 1], log, plot, 1)
    axes[0, 0].legend(fontsize=7, loc="best")
    _height_panel(axes[1, 0], log, plot)
    _top_panel(axes[1, 1], log, plot)
    figure.suptitle(plot.title)
    figure.savefig(path)
    return path


def plot_overview(logs: Sequence[Log], labels: Sequence[str], polygon: np.ndarray | None, path: Path) -> Path:
    """Top view of every push's COG path over the support polygon, one colour per push."""
    figure = _new_figure(6.5, 6.0)
    ax = figure.subplots()
    _polygon_outline(ax, polygon)
    for log, label in zip(logs, labels, strict=True):
        ax.plot(log["com_true"][:, 0], log["com_true"][:, 1], lw=1.6, label=label)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("COG paths (true) of all pushes")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    figure.savefig(path)
    return path


@dataclass(frozen=True)
class RegulatorRun:
    """One controller variant's log of the regulator-effect push, with its label and AM decay time."""

    label: str
    log: Log
    am_decay_s: float | None = None


REGULATOR_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")


def push_axes(direction_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors in the ground plane: along the push (2,) and about the horizontal axis z x u (3,).

    A push along u tips the robot about z x u, so that component of the angular momentum is the one the
    push excites.
    """
    a = np.deg2rad(direction_deg)
    return np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a), 0.0])


def plot_regulator_effect(runs: Sequence[RegulatorRun], plot: PushPlot, direction_deg: float, path: Path,
                          window: tuple[float, float] | None = None) -> Path:
    """Fig. 12 style: measured ZMP along the push and angular momentum about the COG, variants overlaid.

    (a) the measured ZMP (the controller's sensor-based ZMP) projected on the push direction; (b) the
    angular momentum about the COG (simulator truth) about the horizontal axis perpendicular to the push,
    with |L| thin and dotted and a marker where each run's |L| settles (push end + `am_decay_s`).
    `window` = (start, end) plots only the ticks in that time span (so the axes scale to them).
    """
    u, axis = push_axes(direction_deg)
    figure = _new_figure(9.0, 6.5)
    ax_zmp, ax_am = figure.subplots(2, 1, sharex=True)
    for run, colour in zip(runs, REGULATOR_COLOURS, strict=False):
        t = run.log["t"]
        keep = np.ones(len(t), dtype=bool) if window is None else (t >= window[0]) & (t <= window[1])
        t = t[keep]
        ax_zmp.plot(t, run.log["zmp_measured"][keep] @ u, color=colour, lw=1.2, label=run.label)
        am = run.log["am_true"][keep]
        ax_am.plot(t, am @ axis, color=colour, lw=1.4, label=f"{run.label}: L about z×u")
        ax_am.plot(t, np.linalg.norm(am, axis=1), color=colour, lw=0.8, ls=":", label=f"{run.label}: |L|")
        if run.am_decay_s is not None:
            ax_am.axvline(plot.push_end + run.am_decay_s, color=colour, lw=0.9, ls="--")
    for ax in (ax_zmp, ax_am):
        _shade_push(ax, plot)
        ax.grid(alpha=0.3)
    ax_zmp.set_ylabel("ZMP along push [m]")
    ax_zmp.set_title("(a) measured ZMP along the push direction")
    ax_zmp.legend(fontsize=8, loc="best")
    ax_am.set_xlabel("time [s]")
    ax_am.set_ylabel("L about COG [kg m²/s]")
    ax_am.set_title("(b) angular momentum about the COG (true); dashed lines: |L| below 10 % of its peak for good")
    ax_am.legend(fontsize=7, loc="best", ncol=2)
    figure.suptitle(plot.title)
    figure.savefig(path)
    return path
