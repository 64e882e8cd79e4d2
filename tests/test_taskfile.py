"""Task file validation."""

from __future__ import annotations

import pytest

from wbc_push.config import REPO_ROOT, ConfigError
from wbc_push.taskfile import load_tasks


def test_default_task_file_loads(tasks):
    assert tasks.wbc.solver == "proxsuite"
    assert tasks.wbc.com.kp.shape == (3,)
    assert 0 < tasks.sim.timestep <= 0.002
    assert tasks.sim.noise.any()  # a profile, applied only when a trial asks for noise


@pytest.mark.parametrize(("old", "new", "key"), [
    ('solver = "proxsuite"', 'solver = "magic"', "wbc.solver"),
    ("timestep_s = 0.002", "timestep_s = 0.01", "sim.timestep_s"),
    ("kp = [40.0, 40.0, 60.0]", "kp = [40.0, 40.0]", "wbc.com.kp"),
    ("gyro = 0.005", "gyro = -1.0", "sim.noise.gyro"),
    ("gyro = 0.005", "gyroscope = 0.1", "sim.noise.gyroscope"),
    ("release_threshold_m = 0.01", "release_threshold_m = 0.05", "push_monitor.release_threshold_m"),
    ("R = [[1e-6, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 10.0]]",
     "R = [[1e-6, 0.0, 0.0], [0.0, -1e-4, 0.0], [0.0, 0.0, 10.0]]", "estimation.kalman.R"),
    ("off_fraction_of_weight = 0.05", "off_fraction_of_weight = 0.5", "estimation.contact.off_fraction_of_weight"),
    ("final_hold_s = 1.0", "final_hold_s = 1.5", "gait.final_hold_s"),
])
def test_broken_task_file_names_key(tmp_path, old, new, key):
    text = (REPO_ROOT / "tasks" / "default.toml").read_text()
    assert old in text
    path = tmp_path / "t.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError) as err:
        load_tasks(str(path))
    assert err.value.key == key


def test_unknown_solver_error_lists_allowed(tmp_path):
    text = (REPO_ROOT / "tasks" / "default.toml").read_text().replace('solver = "proxsuite"', 'solver = "x"')
    path = tmp_path / "t.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match="proxsuite"):
        load_tasks(str(path))
