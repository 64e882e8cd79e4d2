"""The `wbc-push demo` report: the standing robot pushed from several sides, with plots and a GIF.

The pushes (ΔV, directions, duration, body) and the video settings come from the `[demo]` table of the
task file. For each push a closed-loop trial runs in MuJoCo; the demo writes `report.md` (a results
table with the figures embedded), one PNG per push, an overview PNG, `summary.json`, and a GIF of the
first push rendered headless with `mujoco.Renderer` and a camera tracking the pelvis. The robot may start at
any heading and position (`yaw_deg`, `start_position`): directions, figures and numbers are relative to its
initial heading (the trial log's start heading frame); only the camera and the arrow live in the world. A last
figure
(`regulator_effect.png`, in the style of Fig. 12 of Chang et al.) repeats the first push with the controller
variants "full" and "no-regulator" and overlays their measured ZMP and angular momentum about the COG.
"""

from __future__ import annotations

import copy
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from wbc_push.extras import missing_extra
from wbc_push.output import atomic_write_text, json_text

try:
    import imageio.v3 as iio
except ModuleNotFoundError as exc:
    raise missing_extra(exc, "wbc_push.analysis.demo (the demo's GIF)") from exc

from wbc_push.analysis.plots import PushPlot, RegulatorRun, plot_overview, plot_push, plot_regulator_effect
from wbc_push.config import ConfigError, Section
from wbc_push.robot import RobotSpec, load_robot
from wbc_push.sim.simulation import Simulation
from wbc_push.sim.trial import PushRequest, TrialResult, TrialSpec, run_trial, support_polygon
from wbc_push.taskfile import EXPERIMENT_TABLES, TaskConfig, load_tasks, task_table

DEMO_KEYS = EXPERIMENT_TABLES["demo"]      # the [demo] table's keys
WALK_PUSHES = {"back": 0.0, "front": 180.0}     # pushed from behind: forward; from the front: backward

ARROW_RGBA = np.array([0.9, 0.1, 0.1, 1.0], dtype=np.float32)   # the push, drawn while it acts
ARROW_LENGTH_M = 0.35
ARROW_GAP_M = 0.12          # arrow tip stops this far from the pelvis origin
ARROW_WIDTH_M = 0.025

REGULATOR_VARIANTS = ("full", "no-regulator")    # the regulator-effect figure: with and without regulation
REGULATOR_WINDOW_S = (0.25, 2.0)     # its time axis: this long before the push starts and after it ends,
REGULATOR_DECAY_MARGIN_S = 0.5       # extended to show every run's AM settling time with this margin


# --- settings ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class DemoSettings:
    """The `[demo]` table of a task file, validated."""

    path: Path
    dv: float
    directions: tuple[float, ...]
    push_duration: float
    push_body: str
    video_fps: float
    video_width: int
    video_height: int
    camera_distance: float
    camera_elevation: float
    camera_azimuth_offset: float
    walk_steps: int                  # the walking part: steps walked, pushed in the second one
    walk_dv: float
    walk_push_in_single_support: float


def _positive(sec: Section, key: str) -> float:
    value = sec.number(key)
    if value <= 0.0:
        raise ConfigError(sec.path, f"{sec.prefix}.{key}", "a positive number", value)
    return value


def _positive_int(sec: Section, key: str) -> int:
    value = sec.raw(key)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ConfigError(sec.path, f"{sec.prefix}.{key}", "a positive integer", value)
    return value


def _directions(sec: Section, key: str) -> tuple[float, ...]:
    arr = sec.array(key)
    if arr.ndim != 1 or arr.size == 0:
        raise ConfigError(sec.path, f"{sec.prefix}.{key}", "a non-empty list of angles in degrees",
                          sec.raw(key))
    return tuple(float(a) for a in arr)


def load_demo_settings(tasks: TaskConfig) -> DemoSettings:
    """Read and validate the `[demo]` table of the task file behind `tasks`."""
    sec = task_table(tasks, "demo", DEMO_KEYS)
    return DemoSettings(
        path=tasks.path,
        dv=_positive(sec, "dv_mps"),
        directions=_directions(sec, "directions_deg"),
        push_duration=_positive(sec, "push_duration_s"),
        push_body=sec.string("push_body"),
        video_fps=_positive(sec, "video_fps"),
        video_width=_positive_int(sec, "video_width"),
        video_height=_positive_int(sec, "video_height"),
        camera_distance=_positive(sec, "camera_distance_m"),
        camera_elevation=sec.number("camera_elevation_deg", low=-90.0, high=90.0),
        camera_azimuth_offset=sec.number("camera_azimuth_offset_deg"),
        walk_steps=_positive_int(sec, "walk_steps"),
        walk_dv=_positive(sec, "walk_dv_mps"),
        walk_push_in_single_support=sec.number("walk_push_in_single_support", low=0.0, high=1.0),
    )


# --- per-tick probes ---------------------------------------------------------------------------
class PolygonProbe:
    """`on_tick` callback keeping the support polygon at the first tick at or after the push start, in the start
    heading frame (that of the trial's log)."""

    def __init__(self, push_start: float) -> None:
        self.push_start = push_start
        self.polygon: np.ndarray | None = None

    def __call__(self, sim: Simulation) -> None:
        if self.polygon is None and sim.time >= self.push_start - 1e-9:
            self.polygon = sim.start.to_heading_positions(support_polygon(sim))


class FrameRecorder:
    """`on_tick` callback rendering every k-th control tick (k set by the frame rate) off-screen.

    It renders a copy of the model (no multisampling, no shadows, for speed on a CPU renderer), so the
    simulated model is never touched. The camera looks at the pelvis from the side of the push;
    `direction_deg` is the push's direction in the world (the heading-frame direction turned by the start yaw).
    """

    def __init__(self, settings: DemoSettings, direction_deg: float) -> None:
        self.settings = settings
        self.frames: list[np.ndarray] = []
        self.fps = settings.video_fps
        self._direction = np.deg2rad(direction_deg)
        self._camera = mujoco.MjvCamera()
        self._camera.distance = settings.camera_distance
        self._camera.elevation = settings.camera_elevation
        self._camera.azimuth = direction_deg + settings.camera_azimuth_offset
        self._renderer: Any = None
        self._every = 1
        self._ticks = 0

    def _open(self, sim: Simulation) -> None:
        s = self.settings
        buffer = sim.model.vis.global_
        if s.video_width > buffer.offwidth:
            raise ConfigError(s.path, "demo.video_width", f"at most the offscreen width {buffer.offwidth}",
                              s.video_width)
        if s.video_height > buffer.offheight:
            raise ConfigError(s.path, "demo.video_height",
                              f"at most the offscreen height {buffer.offheight}", s.video_height)
        model = copy.copy(sim.model)
        model.vis.quality.offsamples = 0
        self._renderer = mujoco.Renderer(model, s.video_height, s.video_width)
        self._every = max(1, round(1.0 / (s.video_fps * sim.control_period)))
        self.fps = 1.0 / (self._every * sim.control_period)

    def __call__(self, sim: Simulation) -> None:
        if self._renderer is None:
            self._open(sim)
        self._ticks += 1
        if (self._ticks - 1) % self._every:
            return
        self.frames.append(self._render(sim))

    def _render(self, sim: Simulation) -> np.ndarray:
        pelvis = sim.pelvis_position()
        self._camera.lookat[:] = pelvis
        self._renderer.update_scene(sim.data, self._camera)
        scene = self._renderer.scene
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        if any(push.active(sim.time) for push in sim.pushes):
            self._draw_arrow(scene, pelvis)
        return self._renderer.render().copy()

    def _draw_arrow(self, scene: Any, pelvis: np.ndarray) -> None:
        if scene.ngeom >= scene.maxgeom:
            return
        u = np.array([np.cos(self._direction), np.sin(self._direction), 0.0])
        tail = pelvis - (ARROW_GAP_M + ARROW_LENGTH_M) * u
        tip = pelvis - ARROW_GAP_M * u
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                            ARROW_RGBA)
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_ARROW, ARROW_WIDTH_M, tail, tip)
        scene.ngeom += 1

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def write_gif(self, path: Path) -> Path:
        iio.imwrite(path, np.stack(self.frames), duration=gif_frame_durations(len(self.frames), self.fps),
                    loop=0)
        return path


def gif_frame_durations(count: int, fps: float) -> list[int]:
    """Per-frame GIF delays in ms: GIF stores 10 ms steps, so round the cumulative time, not each frame."""
    ends = np.round(np.arange(count + 1) * 100.0 / fps) * 10.0
    return [max(10, int(d)) for d in np.diff(ends)]


def _chain(*callbacks: Callable[[Simulation], None] | None) -> Callable[[Simulation], None]:
    active = [c for c in callbacks if c is not None]

    def on_tick(sim: Simulation) -> None:
        for callback in active:
            callback(sim)

    return on_tick


# --- one push ----------------------------------------------------------------------------------
@dataclass
class PushOutcome:
    """One demo push: its trial result, the support polygon at the push, and where its figure went."""

    direction_deg: float
    result: TrialResult
    polygon: np.ndarray | None
    wall_s: float
    figure: Path | None = None
    video: Path | None = None


def max_cog_excursion(log: dict[str, np.ndarray], push_start: float) -> float:
    """Largest horizontal distance of the true COG from where it was when the push started."""
    t, com = log["t"], log["com_true"]
    if len(t) == 0:
        return 0.0
    i0 = min(int(np.searchsorted(t, push_start - 1e-9)), len(t) - 1)
    return float(np.max(np.linalg.norm(com[i0:, :2] - com[i0, :2], axis=1)))


def _file_stem(direction_deg: float) -> str:
    return f"push_{direction_deg:g}deg"


def _run_push(spec: TrialSpec, robot: RobotSpec, tasks: TaskConfig, recorder: FrameRecorder | None) -> PushOutcome:
    assert spec.push is not None
    probe = PolygonProbe(tasks.trial.settle)
    start = time.perf_counter()
    try:
        result = run_trial(spec, robot=robot, tasks=tasks, keep_log=True, on_tick=_chain(probe, recorder))
    finally:
        if recorder is not None:
            recorder.close()
    return PushOutcome(spec.push.direction_deg, result, probe.polygon, time.perf_counter() - start)


def _push_summary(outcome: PushOutcome, settings: DemoSettings, push_start: float) -> dict[str, Any]:
    r = outcome.result
    return {
        "direction_deg": outcome.direction_deg,
        "dv_mps": settings.dv,
        "push_duration_s": settings.push_duration,
        "bound_dv0_mps": None if r.bound_dv0_mps is None else float(r.bound_dv0_mps),
        "recovered": bool(r.recovered),
        "fell": bool(r.fell),
        "fall_time_s": None if r.fall_time is None else float(r.fall_time),
        "qp_failures": int(r.qp_failures),
        "max_cog_excursion_m": max_cog_excursion(r.log, push_start),
        "max_pelvis_drift_m": float(r.max_pelvis_drift_m),
        "final_com_speed_mps": float(r.final_com_speed_mps),
        "duration_s": float(r.duration_s),
        "wall_s": round(outcome.wall_s, 2),
        "figure": None if outcome.figure is None else str(outcome.figure),
        "video": None if outcome.video is None else str(outcome.video),
    }


def _progress_line(index: int, count: int, push: dict[str, Any]) -> str:
    verdict = "FELL" if push["fell"] else ("recovered" if push["recovered"] else "standing, not at rest")
    bound = "n/a" if push["bound_dv0_mps"] is None else f"{push['bound_dv0_mps']:.3f} m/s"
    return (f"push {index}/{count}: {push['direction_deg']:g}° ΔV {push['dv_mps']:g} m/s -> {verdict} "
            f"(bound ΔV0 {bound}, max COG excursion {push['max_cog_excursion_m'] * 1000:.1f} mm, "
            f"{push['qp_failures']} QP failures, {push['wall_s']:.1f} s)")


# --- the regulator effect (Fig. 12 style) ---------------------------------------------------------
def _variant_metrics(result: TrialResult, wall_s: float) -> dict[str, Any]:
    m = result.metrics

    def number(key: str) -> float | None:
        value = m.get(key)
        return None if value is None else float(value)

    return {"am_decay_s": number("am_decay_s"), "zmp_p2p_m": number("zmp_p2p_m"), "fell": bool(result.fell),
            "recovered": bool(result.recovered), "qp_failures": int(result.qp_failures),
            "wall_s": round(wall_s, 2)}


def _run_regulator_effect(first: PushOutcome, demo_variant: str, settings: DemoSettings, robot: str, tasks: str,
                          robot_spec: RobotSpec, task_config: TaskConfig, duration: float | None, out_dir: Path,
                          progress: bool, placement: dict[str, Any]) -> dict[str, Any]:
    """The first demo push once per variant of `REGULATOR_VARIANTS`, plotted together.

    The demo's own trial of that push is reused when the demo already ran one of these variants (the
    trials are deterministic, so rerunning it would give the same log).
    """
    angle = first.direction_deg
    push = PushRequest(settings.push_body, angle, settings.dv, settings.push_duration)
    runs: list[RegulatorRun] = []
    variants: dict[str, dict[str, Any]] = {}
    for variant in REGULATOR_VARIANTS:
        if variant == demo_variant:
            result, wall = first.result, first.wall_s
        else:
            spec = TrialSpec(robot=robot, tasks=tasks, variant=variant, gait="stand", push=push, duration=duration,
                             **placement)
            tic = time.perf_counter()
            result = run_trial(spec, robot=robot_spec, tasks=task_config, keep_log=True)
            wall = time.perf_counter() - tic
        variants[variant] = _variant_metrics(result, wall)
        variants[variant]["reused_demo_trial"] = variant == demo_variant    # its wall_s then includes the GIF
        runs.append(RegulatorRun(variant, result.log, variants[variant]["am_decay_s"]))
        if progress:
            print(f"regulator effect: {angle:g}° ΔV {settings.dv:g} m/s, variant {variant} -> "
                  f"{_decay_text(variants[variant])}", file=sys.stderr, flush=True)
    push_start = task_config.trial.settle
    push_end = push_start + settings.push_duration
    title = (f"regulator effect: push from {angle:g}°, ΔV {settings.dv:g} m/s for {settings.push_duration:g} s "
             f"({' vs '.join(REGULATOR_VARIANTS)})")
    decays = [m["am_decay_s"] for m in variants.values() if m["am_decay_s"] is not None]
    window_end = push_end + max([REGULATOR_WINDOW_S[1], *(d + REGULATOR_DECAY_MARGIN_S for d in decays)])
    figure = plot_regulator_effect(runs, PushPlot(title, push_start, push_end), angle,
                                   out_dir / "regulator_effect.png",
                                   window=(push_start - REGULATOR_WINDOW_S[0], window_end))
    return {"direction_deg": angle, "dv_mps": settings.dv, "push_duration_s": settings.push_duration,
            "figure": str(figure), "variants": variants}


def _optional(value: float | None, scale: float, unit: str, digits: int) -> str:
    return "n/a" if value is None else f"{value * scale:.{digits}f} {unit}"


def _decay_text(metrics: dict[str, Any]) -> str:
    return (f"am_decay_s {_optional(metrics['am_decay_s'], 1.0, 's', 3)}, "
            f"zmp_p2p_m {_optional(metrics['zmp_p2p_m'], 1000.0, 'mm', 1)}")


def _regulator_section(effect: dict[str, Any]) -> list[str]:
    caption = "; ".join(f"{name}: {_decay_text(m)}" for name, m in effect["variants"].items())
    return ["## Regulator effect", "",
            f"The push from {effect['direction_deg']:g}° (ΔV {effect['dv_mps']:g} m/s) with and without the "
            "angular-momentum regulator: (a) the measured ZMP along the push, (b) the angular momentum about "
            "the COG about the horizontal axis perpendicular to the push (solid) and its magnitude (dotted).",
            "", f"![regulator effect]({Path(effect['figure']).name})", "",
            f"*{caption} (am_decay_s: time after the push until |L| stays under 10 % of its peak; zmp_p2p_m: "
            "peak-to-peak of the true ZMP along the push after it ends).*", ""]


# --- the report --------------------------------------------------------------------------------
def _yes_no(flag: bool) -> str:
    return "yes" if flag else "no"


def _table(pushes: Sequence[dict[str, Any]]) -> list[str]:
    lines = ["| direction [°] | ΔV [m/s] | bound ΔV₀ [m/s] | recovered | fell | QP failures "
             "| max COG excursion [mm] | final COG speed [m/s] |",
             "|---:|---:|---:|:---:|:---:|---:|---:|---:|"]
    for p in pushes:
        bound = "n/a" if p["bound_dv0_mps"] is None else f"{p['bound_dv0_mps']:.3f}"
        lines.append(f"| {p['direction_deg']:g} | {p['dv_mps']:g} | {bound} | {_yes_no(p['recovered'])} "
                     f"| {_yes_no(p['fell'])} | {p['qp_failures']} | {p['max_cog_excursion_m'] * 1000:.1f} "
                     f"| {p['final_com_speed_mps']:.4f} |")
    return lines


def _start_text(summary: dict[str, Any]) -> str:
    yaw, (x, y) = summary.get("yaw_deg", 0.0), summary.get("start_position_m", (0.0, 0.0))
    if yaw == 0.0 and x == 0.0 and y == 0.0:
        return ""
    return f"The robot starts at yaw {yaw:g}° about world z with its base at ({x:g}, {y:g}) m; "


def _report_text(summary: dict[str, Any], settings: DemoSettings | None = None) -> str:
    s = summary["settings"]
    lines = [
        f"# Push-recovery demo: {summary['robot']}",
        "",
        f"Task file `{summary['tasks']}`, controller variant `{summary['variant']}`, standing. Each push acts "
        f"on the `{s['push_body']}` for {s['push_duration_s']:g} s, starting at t = {s['push_start_s']:g} s, "
        f"in a trial of {s['trial_duration_s']:g} s; "
        f"{_start_text(summary)}0° is forward, 90° is to the left of the robot's initial heading. ΔV is "
        "impulse / total mass; bound ΔV₀ = ω·r is the zero-step capturability bound along the push direction "
        "(LIPM), from the support polygon at the push. Recovered: not fallen and the COG back at rest at the end "
        "of the trial.",
        "",
        *_table(summary["pushes"]),
        "",
        f"Wall time: {summary['wall_s']:.1f} s.",
        "",
    ]
    if summary["video"] is not None:
        first = summary["pushes"][0]["direction_deg"]
        lines += ["## Video", "", f"The push from {first:g}° (the red arrow shows the push while it acts):",
                  "", f"![push from {first:g}°]({Path(summary['video']).name})", ""]
    lines += ["## All pushes", "", f"![COG paths]({Path(summary['overview']).name})", ""]
    for p in summary["pushes"]:
        name = Path(p["figure"]).name
        lines += [f"## Push from {p['direction_deg']:g}°", "",
                  f"![push from {p['direction_deg']:g}°]({name})", ""]
    if summary.get("regulator_effect") is not None:
        lines += _regulator_section(summary["regulator_effect"])
    if summary.get("walking") and settings is not None:
        lines += _walking_section(summary["walking"], settings)
    return "\n".join(lines)


def _plot_all(outcomes: Sequence[PushOutcome], settings: DemoSettings, push_start: float,
              out_dir: Path) -> Path:
    for o in outcomes:
        title = f"push from {o.direction_deg:g}°, ΔV {settings.dv:g} m/s for {settings.push_duration:g} s"
        plot = PushPlot(title, push_start, push_start + settings.push_duration, o.polygon)
        o.figure = plot_push(o.result.log, plot, out_dir / f"{_file_stem(o.direction_deg)}.png")
    polygon = outcomes[0].polygon if outcomes else None
    labels = [f"{o.direction_deg:g}°" for o in outcomes]
    return plot_overview([o.result.log for o in outcomes], labels, polygon, out_dir / "overview.png")


def _run_walking(settings: DemoSettings, robot: str, tasks: str, task_config: TaskConfig, variant: str,
                 out_dir: Path, progress: bool, placement: dict[str, Any]) -> list[dict[str, Any]]:
    """The walking part: the robot walks and is pushed at mid-step from behind and from the front."""
    from wbc_push.analysis.reproduce import plot_scenario, push_phase, push_window

    phase = push_phase(task_config, settings.walk_push_in_single_support)
    walks = []
    for side, angle in WALK_PUSHES.items():
        push = PushRequest(settings.push_body, angle, settings.walk_dv, settings.push_duration)
        spec = TrialSpec(robot=robot, tasks=tasks, variant=variant, gait="walk", push=push,
                         steps=settings.walk_steps, phase=phase, **placement)
        started = time.perf_counter()
        result = run_trial(spec, keep_log=True)
        m = result.metrics
        window = push_window(result.log)
        figure = None
        if window is not None:
            title = f"walking, pushed from the {side} at mid-step: ΔV {settings.walk_dv:g} m/s"
            figure = plot_scenario({variant: result.log}, title, window, out_dir / f"walk_{side}.png")
        walk = {"side": side, "direction_deg": angle, "dv_mps": settings.walk_dv, "fell": result.fell,
                "recovered": result.recovered, "steps_taken": m.get("steps_taken"),
                "capture_steps": m.get("capture_steps"), "step_extension_m": m.get("step_extension_m"),
                "distance_m": m.get("distance_m"), "travel_heading_deg": m.get("travel_heading_deg"),
                "qp_failures": result.qp_failures,
                "figure": None if figure is None else str(figure), "wall_s": round(time.perf_counter() - started, 1)}
        walks.append(walk)
        if progress:
            outcome = "FELL" if walk["fell"] else ("recovered" if walk["recovered"] else "stood, not at rest")
            print(f"demo: walking, pushed from the {side}: {outcome}, {walk['steps_taken']} steps, "
                  f"{walk['capture_steps']} capture step(s), {walk['distance_m']:.2f} m", file=sys.stderr, flush=True)
    return walks


def _walking_section(walks: Sequence[dict[str, Any]], settings: DemoSettings) -> list[str]:
    lines = ["## Walking pushes", "",
             f"The robot walks {settings.walk_steps} steps (the task file's gait) and is pushed at the pelvis "
             f"{settings.walk_push_in_single_support * 100:.0f} % into the second step's single support, "
             f"ΔV {settings.walk_dv:g} m/s for {settings.push_duration:g} s. Step extension: the first capture "
             "step's, or the walk's own extended step, along the heading; distance: the pelvis's, from start "
             "to end, along the initial heading.", "",
             "| pushed from | recovered | steps taken | capture steps | step extension [mm] | distance [m] "
             "| QP failures |", "|---|---|---|---|---|---|---|"]
    for w in walks:
        ext = "—" if w["step_extension_m"] is None else f"{w['step_extension_m'] * 1e3:.0f}"
        lines.append(f"| {w['side']} | {_yes_no(w['recovered'])} | {w['steps_taken']} | {w['capture_steps']} | "
                     f"{ext} | {w['distance_m']:.2f} | {w['qp_failures']} |")
    lines.append("")
    for w in walks:
        if w["figure"] is not None:
            lines += [f"![walking, pushed from the {w['side']}]({Path(w['figure']).name})", ""]
    return lines


# --- entry point -------------------------------------------------------------------------------
def run_demo(robot: str = "g1", tasks: str = "default", out_dir: Path = Path("out/demo"), video: bool = True,
             progress: bool = True, directions: Sequence[float] | None = None, duration: float | None = None,
             variant: str = "full", regulator_effect: bool = True, walking: bool = True, yaw_deg: float = 0.0,
             start_position: tuple[float, float] = (0.0, 0.0)) -> dict[str, Any]:
    """Push the standing robot from each direction of the task file's `[demo]` table; write the report.

    `directions` overrides the table's directions and `duration` the trial length (both for quick runs).
    With `regulator_effect` the first push is also run with the variants "full" and "no-regulator" for the
    regulator-effect figure; with `walking`, the walking part runs too (pushes from behind and the front at
    mid-step, `[demo] walk_*`). Every trial starts the robot at heading `yaw_deg` (about world z) with its base
    at `start_position`. Returns a JSON-serialisable summary: `out_dir`, `report`, `pushes` (one dict
    per push), `overview`, `video` (the GIF's path or None), `regulator_effect` (None, or the figure's path
    and each variant's `am_decay_s`, `zmp_p2p_m`, `fell`, `recovered`, `qp_failures`), `settings`, `wall_s`.
    """
    start = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    robot_spec, task_config = load_robot(robot), load_tasks(tasks)
    settings = load_demo_settings(task_config)
    angles = tuple(float(a) for a in (settings.directions if directions is None else directions))
    push_start = task_config.trial.settle
    placement = {"yaw_deg": float(yaw_deg), "start_position": (float(start_position[0]), float(start_position[1]))}
    pose = TrialSpec(**placement).start

    outcomes: list[PushOutcome] = []
    pushes: list[dict[str, Any]] = []
    for i, angle in enumerate(angles):
        push = PushRequest(settings.push_body, angle, settings.dv, settings.push_duration)
        spec = TrialSpec(robot=robot, tasks=tasks, variant=variant, gait="stand", push=push, duration=duration,
                         **placement)
        recorder = FrameRecorder(settings, pose.world_direction_deg(angle)) if video and i == 0 else None
        outcome = _run_push(spec, robot_spec, task_config, recorder)
        if recorder is not None and recorder.frames:
            outcome.video = recorder.write_gif(out_dir / f"{_file_stem(angle)}.gif")
        outcomes.append(outcome)
        pushes.append(_push_summary(outcome, settings, push_start))
        if progress:
            print(_progress_line(i + 1, len(angles), pushes[-1]), file=sys.stderr, flush=True)

    overview = _plot_all(outcomes, settings, push_start, out_dir)
    effect = None
    if regulator_effect and outcomes:
        effect = _run_regulator_effect(outcomes[0], variant, settings, robot, tasks, robot_spec, task_config,
                                       duration, out_dir, progress, placement)
    walks = _run_walking(settings, robot, tasks, task_config, variant, out_dir, progress, placement) if walking else []
    for summary_push, outcome in zip(pushes, outcomes, strict=True):
        summary_push["figure"] = str(outcome.figure)
    report_path = out_dir / "report.md"
    summary: dict[str, Any] = {
        "out_dir": str(out_dir),
        "report": str(report_path),
        "robot": robot,
        "tasks": str(task_config.path),
        "variant": variant,
        "yaw_deg": placement["yaw_deg"],
        "start_position_m": list(placement["start_position"]),
        "settings": {"dv_mps": settings.dv, "directions_deg": list(angles),
                     "push_duration_s": settings.push_duration, "push_body": settings.push_body,
                     "push_start_s": push_start,
                     "trial_duration_s": duration if duration is not None
                     else push_start + settings.push_duration + task_config.trial.recovery_window},
        "pushes": pushes,
        "overview": str(overview),
        "video": next((str(o.video) for o in outcomes if o.video is not None), None),
        "regulator_effect": effect,
        "walking": walks,
    }
    summary["wall_s"] = round(time.perf_counter() - start, 2)
    atomic_write_text(report_path, _report_text(summary, settings))
    atomic_write_text(out_dir / "summary.json", json_text(summary, indent=2))
    if progress:
        print(f"demo: {len(angles)} pushes in {summary['wall_s']:.1f} s, report {report_path}", file=sys.stderr,
              flush=True)
    return summary
