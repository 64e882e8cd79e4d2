"""The wbc-push command line: JSON keys, exit codes, clear errors."""

from __future__ import annotations

import json

import numpy as np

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
