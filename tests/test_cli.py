"""The wbc-push command line: JSON keys, exit codes, clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from wbc_push.cli import main


def test_stand_json_has_the_documented_keys(capsys):
    assert main(["stand", "--duration", "0.5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"fell", "duration_s", "max_pelvis_drift_m", "qp_failures", "ticks"}
    assert out["ticks"] == 250 and out["fell"] is False


def test_push_json_and_log(tmp_path, capsys):
    log = tmp_path / "trial.npz"
    assert main(["push", "--dv", "0.1", "--direction", "90", "--json", "--log", str(log)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"recovered", "fell", "dv_mps", "direction_deg", "bound_dv0_mps", "qp_failures"}
    assert out["recovered"] is True and out["direction_deg"] == 90.0
    data = np.load(log)
    assert data["com_true"].shape[1] == 3 and len(data["t"]) == len(data["com_est"])


def test_bad_robot_file_exits_2_with_message(tmp_path, capsys):
    path = tmp_path / "r.toml"
    path.write_text("[model]\nname = 'x'\n")
    assert main(["stand", "--robot", str(path), "--duration", "0.1"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "model.package" in err


def test_stand_at_a_start_pose_reports_it(capsys):
    assert main(["stand", "--duration", "0.2", "--yaw", "60", "--start-x", "1.5", "--start-y", "-2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["yaw_deg"] == 60.0 and out["start_position_m"] == [1.5, -2.0] and out["fell"] is False


def test_every_trial_command_takes_a_start_pose():
    from wbc_push.cli import parse_args

    for command in (["stand"], ["walk"], ["push", "--dv", "0.1"], ["envelope"], ["demo"], ["reproduce"]):
        args = parse_args([*command, "--yaw", "-135", "--start-x", "0.5", "--start-y", "3"])
        assert (args.yaw, args.start_x, args.start_y) == (-135.0, 0.5, 3.0), command
        defaults = parse_args(command)
        assert (defaults.yaw, defaults.start_x, defaults.start_y) == (0.0, 0.0, 0.0), command


@pytest.mark.slow
def test_a_walk_from_a_yawed_start_goes_along_its_heading(capsys):
    # `wbc-push walk --robot g1 --steps 10 --yaw 60 --json` against the same walk at yaw 0. This needs the
    # controller to work in the heading frame (issue 19, the controller side): until then it walks along
    # world x whatever the yaw, and this test fails.
    runs = {}
    for yaw in ("0", "60"):
        assert main(["walk", "--robot", "g1", "--steps", "10", "--yaw", yaw, "--json"]) == 0
        runs[yaw] = json.loads(capsys.readouterr().out)
    level, turned = runs["0"], runs["60"]
    assert turned["yaw_deg"] == 60.0 and not turned["fell"]
    assert abs(turned["travel_heading_deg"]) <= 5.0
    assert turned["distance_m"] == pytest.approx(level["distance_m"], rel=0.05)
