"""The `wbc-push demo` report: a reduced demo writes the report, the figures (including the regulator
effect, full vs no-regulator) and (with video) a GIF."""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from PIL import Image

from wbc_push.analysis.demo import gif_frame_durations, load_demo_settings, max_cog_excursion, run_demo
from wbc_push.analysis.plots import push_axes
from wbc_push.config import ConfigError, resolve_data_file
from wbc_push.taskfile import load_tasks

SHORT_TRIAL_S = 1.5     # settle (1 s) + the push + a little recovery: enough to exercise the pipeline


def test_default_task_file_has_a_valid_demo_table(tasks):
    settings = load_demo_settings(tasks)
    assert settings.dv > 0 and settings.push_duration > 0
    assert len(settings.directions) >= 1
    assert settings.video_width >= 1 and settings.video_height >= 1


def _task_file_with_demo_line(tmp_path: Path, old: str, new: str) -> Path:
    text = resolve_data_file("tasks", "default").read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / "tasks.toml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


@pytest.mark.parametrize(("old", "new", "key"), [
    ("dv_mps = 0.2", "dv_mps = -0.2", "demo.dv_mps"),
    ("video_width = 480", "video_width = 48.5", "demo.video_width"),
    ("push_duration_s = 0.1", "push_duration_s = 0.1\nspeed = 3", "demo.speed"),
])
def test_bad_demo_values_name_the_key(tmp_path, old, new, key):
    path = _task_file_with_demo_line(tmp_path, old, new)
    with pytest.raises(ConfigError) as info:
        load_demo_settings(load_tasks(str(path)))
    assert info.value.key == key


def test_gif_delays_track_the_frame_rate_in_10ms_steps():
    delays = gif_frame_durations(30, 1.0 / 0.034)
    assert all(d % 10 == 0 and d > 0 for d in delays)
    assert abs(sum(delays) - 30 * 34) <= 10


def test_cog_excursion_is_measured_from_the_push_start():
    t = np.array([0.0, 1.0, 2.0])
    com = np.array([[5.0, 0.0, 0.7], [0.0, 0.0, 0.7], [0.03, 0.04, 0.7]])
    assert max_cog_excursion({"t": t, "com_true": com}, 1.0) == pytest.approx(0.05)


def test_push_axes_are_along_and_about_the_tipping_axis():
    along, about = push_axes(0.0)
    assert along == pytest.approx([1.0, 0.0]) and about == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)
    along, about = push_axes(90.0)
    assert along == pytest.approx([0.0, 1.0], abs=1e-12) and about == pytest.approx([-1.0, 0.0, 0.0], abs=1e-12)


def test_reduced_demo_writes_report_and_figures(tmp_path, capsys):
    summary = run_demo(out_dir=tmp_path, directions=[0.0, 180.0], duration=SHORT_TRIAL_S, video=False)
    json.dumps(summary)
    report = (tmp_path / "report.md").read_text(encoding="utf-8")
    assert Path(summary["report"]) == tmp_path / "report.md"
    assert summary["video"] is None and not list(tmp_path.glob("*.gif"))
    assert [p["direction_deg"] for p in summary["pushes"]] == [0.0, 180.0]
    for push in summary["pushes"]:
        assert Path(push["figure"]).is_file() and Path(push["figure"]).suffix == ".png"
        assert f"| {push['direction_deg']:g} |" in report
        assert Path(push["figure"]).name in report
        assert not push["fell"] and push["qp_failures"] == 0
    assert Path(summary["overview"]).is_file()
    effect = summary["regulator_effect"]
    assert effect["direction_deg"] == 0.0 and effect["dv_mps"] == summary["settings"]["dv_mps"]
    figure = Path(effect["figure"])
    assert figure == tmp_path / "regulator_effect.png" and figure.is_file()
    assert figure.name in report
    with Image.open(figure) as image:
        assert image.size[0] > 300 and image.size[1] > 300
    assert set(effect["variants"]) == {"full", "no-regulator"}
    for metrics in effect["variants"].values():
        assert not metrics["fell"] and metrics["qp_failures"] == 0
        assert metrics["am_decay_s"] is not None and metrics["zmp_p2p_m"] is not None
        assert f"{metrics['am_decay_s']:.3f} s" in report            # both variants' metrics in the caption
    walks = {w["side"]: w for w in summary["walking"]}
    assert set(walks) == {"back", "front"} and "## Walking pushes" in report
    for walk in walks.values():
        assert walk["recovered"] and not walk["fell"] and walk["qp_failures"] == 0
        assert walk["steps_taken"] >= 2 and Path(walk["figure"]).is_file() and Path(walk["figure"]).name in report
    assert walks["back"]["step_extension_m"] > 0 > walks["front"]["step_extension_m"]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) >= 5      # a progress line per push, the extra no-regulator trial and the two walks
    assert any("no-regulator" in line for line in err)
    assert any("walking, pushed from the back" in line for line in err)


def _gif_length_s(path: Path) -> float:
    """Total play time of a GIF (Pillow merges identical consecutive frames, so count delays, not frames)."""
    with Image.open(path) as gif:
        total_ms = 0
        for i in range(gif.n_frames):
            gif.seek(i)
            total_ms += gif.info["duration"]
    return total_ms / 1000.0


def test_demo_with_video_writes_a_gif(tmp_path):
    summary = run_demo(out_dir=tmp_path, directions=[90.0], duration=SHORT_TRIAL_S, video=True, progress=False,
                       regulator_effect=False, walking=False)
    assert summary["regulator_effect"] is None and not (tmp_path / "regulator_effect.png").exists()
    gif = Path(summary["video"])
    assert gif.is_file() and gif.name in (tmp_path / "report.md").read_text(encoding="utf-8")
    frames = iio.imread(gif)
    settings = load_demo_settings(load_tasks("default"))
    assert frames.shape[1:3] == (settings.video_height, settings.video_width)
    assert abs(_gif_length_s(gif) - SHORT_TRIAL_S) <= 0.1 * SHORT_TRIAL_S    # plays in about real time
    assert frames.std() > 1.0      # an actual picture, not a blank buffer


def test_the_support_polygon_is_drawn_in_the_start_heading_frame(g1, tasks):
    from wbc_push.analysis.demo import PolygonProbe
    from wbc_push.sim.simulation import Simulation

    polygons = []
    for yaw, position in ((0.0, (0.0, 0.0)), (60.0, (1.5, -2.0))):
        sim, probe = Simulation(g1, tasks.sim, yaw_deg=yaw, position=position), PolygonProbe(0.0)
        for _ in range(5):         # held in the standing posture: the soles on the floor
            sim.step()
        probe(sim)
        polygons.append(probe.polygon)
    level, turned = polygons
    # the same vertices (the hull may start at another one)
    gaps = np.linalg.norm(turned[:, None, :] - level[None, :, :], axis=2)
    assert turned.shape == level.shape and gaps.min(axis=0).max() < 1e-3 and gaps.min(axis=1).max() < 1e-3
