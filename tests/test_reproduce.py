"""wbc_push.analysis.reproduce: settings, the metrics against the unpushed walk, the checks, a short run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wbc_push.analysis.reproduce import (
    Scenario,
    am_decay_vs_walk,
    checks,
    load_reproduce_settings,
    push_phase,
    run_reproduce,
    scenarios,
    trial_spec,
    zmp_error_peak_to_peak,
)
from wbc_push.config import ConfigError
from wbc_push.taskfile import load_tasks


def test_settings_come_from_the_task_file_it_extends() -> None:
    settings = load_reproduce_settings(load_tasks("paper"))
    assert settings.paper_dv == pytest.approx(80.0 * 0.15 / 68.0)
    assert settings.scales == (1.0, 2.0)
    assert settings.paper.back_extension_m == pytest.approx(0.04)


def test_bad_settings_name_the_key(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('extends = "default"\n[reproduce]\nscales = [1.0, -2.0]\n')
    with pytest.raises(ConfigError, match=r"reproduce\.scales"):
        load_reproduce_settings(load_tasks(str(path)))
    path.write_text('extends = "default"\n[reproduce]\nspeed = 3\n')
    with pytest.raises(ConfigError, match=r"reproduce\.speed"):
        load_reproduce_settings(load_tasks(str(path)))


def test_push_phase_is_the_middle_of_the_left_single_support() -> None:
    tasks = load_tasks("paper")
    g = tasks.gait
    phase = push_phase(tasks, 0.5)
    assert phase * 2.0 * (g.single_support + g.double_support) == pytest.approx(0.5 * g.single_support)


def test_scenarios_cover_both_sides_variants_and_scales() -> None:
    settings = load_reproduce_settings(load_tasks("paper"))
    names = {(s.side, s.scale, s.variant) for s in scenarios(settings)}
    assert (None, 0.0, "full") in names and (None, 0.0, "no-regulator") in names
    assert len(names) == 2 + 2 * 2 * len(settings.scales)


def test_every_scenario_starts_at_the_given_pose() -> None:
    tasks = load_tasks("paper")
    settings = load_reproduce_settings(tasks)
    for scenario in scenarios(settings):
        spec = trial_spec(scenario, settings, "g1", "paper", tasks, yaw_deg=-135.0, start_position=(1.0, 2.0))
        assert (spec.yaw_deg, spec.start_position) == (-135.0, (1.0, 2.0))
        if scenario.side is not None:    # pushed forward or backward along the robot's initial heading
            assert spec.push is not None and spec.push.direction_deg in (0.0, 180.0)


def _log(t: np.ndarray, am: np.ndarray) -> dict[str, np.ndarray]:
    return {"t": t, "am_true": am}


def test_am_decay_vs_walk_ignores_the_walks_own_momentum() -> None:
    t = np.arange(0.0, 10.0, 0.01)
    walk_am = np.zeros((t.size, 3))
    walk_am[:, 1] = 2.0 * np.sin(2 * np.pi * 0.5 * t)          # the gait's own angular momentum
    bump = np.where(t >= 2.0, 5.0 * np.exp(-(t - 2.0) / 0.3), 0.0)  # the push's, decaying from t = 2
    pushed = walk_am.copy()
    pushed[:, 1] += bump
    decay = am_decay_vs_walk(_log(t, pushed), _log(t, walk_am), 2.0, 2.0)
    # 10 % of the bump's peak is reached after 0.3 ln 10 ≈ 0.69 s
    assert decay == pytest.approx(0.3 * np.log(10.0), abs=0.02)


def test_zmp_error_peak_to_peak() -> None:
    t = np.arange(0.0, 5.0, 0.01)
    reference = np.column_stack([0.1 * t, np.zeros_like(t)])
    measured = reference.copy()
    measured[(t > 2.0) & (t < 2.5), 0] += 0.03
    measured[(t > 3.0) & (t < 3.2), 0] -= 0.01
    log = {"t": t, "zmp_measured": measured, "zmp_reference": reference}
    assert zmp_error_peak_to_peak(log, 1.5) == pytest.approx(0.04)
    assert zmp_error_peak_to_peak(log, 4.0) == pytest.approx(0.0)


def test_checks_compare_the_variants_scenario_by_scenario() -> None:
    def row(side: str, variant: str, decay: float, extension: float = 0.0, recovered: bool = True) -> dict:
        return {"side": side, "scale": 1.0, "variant": variant, "recovered": recovered, "am_decay_s": decay,
                "am_decay_vs_walk_s": decay, "step_extension_m": extension}

    rows = [row("front", "full", 1.0), row("front", "no-regulator", 2.0), row("back", "full", 1.0, 0.03),
            row("back", "no-regulator", 1.5)]
    result = checks(rows, [1.0])
    assert result == {"paper_size_all_recovered": True, "regulator_shortens_am_decay": True,
                      "regulator_shortens_am_decay_vs_walk": True, "back_push_extends_step": True}
    rows[1]["am_decay_s"] = 0.5
    rows[2]["step_extension_m"] = 0.0
    rows[3]["recovered"] = False
    result = checks(rows, [1.0])
    assert not result["regulator_shortens_am_decay"] and result["regulator_shortens_am_decay_vs_walk"]
    assert not result["back_push_extends_step"] and not result["paper_size_all_recovered"]


def test_scenario_names() -> None:
    assert Scenario("back", 2.0, "full").name == "back push ×2 (full)"
    assert Scenario(None, 0.0, "full").name == "walk, no push (full)"


@pytest.mark.slow
def test_a_short_run_writes_the_report(tmp_path: Path) -> None:
    summary = run_reproduce(out_dir=tmp_path, workers=2, progress=False, scales=[1.0], steps=2)
    report = (tmp_path / "report.md").read_text()
    assert "front push ×1 (full)" in report and "back push ×1 (no-regulator)" in report
    assert len(summary["figures"]) == 2 and all(Path(f).stat().st_size > 10_000 for f in summary["figures"])
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert len(saved["rows"]) == 6
    assert all(r["qp_failures"] == 0 for r in saved["rows"] if r["recovered"])
    assert saved["checks"]["paper_size_all_recovered"] and saved["checks"]["back_push_extends_step"]
