"""Task file validation."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from wbc_push.config import ConfigError, resolve_data_file, shipped_names
from wbc_push.taskfile import ControllerConfig, load_controller_config, load_tasks

DEFAULT_FILE = resolve_data_file("tasks", "default")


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
    ('expected_motion = "walking"', 'expected_motion = "sometimes"', "push_monitor.expected_motion"),
])
def test_broken_task_file_names_key(tmp_path, old, new, key):
    text = DEFAULT_FILE.read_text()
    assert old in text
    path = tmp_path / "t.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError) as err:
        load_tasks(str(path))
    assert err.value.key == key


def test_unknown_solver_error_lists_allowed(tmp_path):
    text = DEFAULT_FILE.read_text().replace('solver = "proxsuite"', 'solver = "x"')
    path = tmp_path / "t.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match="proxsuite"):
        load_tasks(str(path))


CONTROLLER_TABLES = ("wbc", "estimation", "push_monitor", "regulator", "gait", "stepping", "stream")


def _controller_only_text() -> str:
    """The default task file without its experiment tables ([sim], [trial], [fall], [demo], [reproduce])."""
    kept, keep = [], True
    for line in DEFAULT_FILE.read_text().splitlines(keepends=True):
        if line.startswith("["):
            keep = line[1:].split("]")[0].split(".")[0] in CONTROLLER_TABLES
        if keep:
            kept.append(line)
    return "".join(kept)


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_task_config_reads_the_controller_tables_through_its_controller(tasks):
    assert isinstance(tasks.controller, ControllerConfig)
    for name in CONTROLLER_TABLES:
        assert getattr(tasks, name) is getattr(tasks.controller, name)
    assert tasks.stepping.resume_rest_velocity == pytest.approx(0.05)
    assert load_controller_config("default").stepping == tasks.stepping
    assert tasks.with_controller(gait=load_tasks("paper").gait).gait.step_length == pytest.approx(0.10)


def test_a_controller_only_file_loads_as_a_controller_config(tmp_path, tasks):
    text = _controller_only_text()
    headers = re.findall(r"^\[([\w.]+)\]", text, re.MULTILINE)
    assert "wbc.com" in headers and not {"sim", "sim.noise", "trial", "fall", "demo"} & set(headers)
    path = _write(tmp_path, "deploy.toml", text)
    controller = load_controller_config(str(path))
    assert controller.path == path
    assert controller.gait == tasks.gait and controller.stepping == tasks.stepping
    assert np.array_equal(controller.wbc.com.kp, tasks.wbc.com.kp)


def test_load_tasks_on_a_controller_only_file_names_the_missing_sim_table(tmp_path):
    path = _write(tmp_path, "deploy.toml", _controller_only_text())
    with pytest.raises(ConfigError) as err:
        load_tasks(str(path))
    assert err.value.key == "sim"
    assert str(path) in str(err.value) and "[sim]" in str(err.value) and "load_controller_config" in str(err.value)


@pytest.mark.parametrize(("old", "new", "key"), [
    ("settle_s = 1.0", "settle_s = -1.0", "trial.settle_s"),
    ("settle_s = 1.0", "settle_s = 1.0\nsettle_time = 2.0", "trial.settle_time"),
    ("floor_friction = 1.0", "floor_friction = 1.0\nfloor = 2.0", "sim.floor"),
])
def test_a_controller_config_still_checks_the_experiment_tables_it_has(tmp_path, old, new, key):
    path = _write(tmp_path, "t.toml", DEFAULT_FILE.read_text().replace(old, new, 1))
    with pytest.raises(ConfigError) as err:
        load_controller_config(str(path))
    assert err.value.key == key


def test_a_misspelt_nested_key_names_file_key_and_allowed_keys(tmp_path):
    text = DEFAULT_FILE.read_text().replace("[wbc.com]\n", "[wbc.com]\nwieght = 1\n", 1)
    path = _write(tmp_path, "t.toml", text)
    with pytest.raises(ConfigError) as err:
        load_tasks(str(path))
    assert err.value.key == "wbc.com.wieght"
    assert str(path) in str(err.value) and "['kd', 'kp', 'weight']" in str(err.value)


def test_a_missing_key_points_at_its_misspelling(tmp_path):
    text = DEFAULT_FILE.read_text().replace("[wbc.com]\nweight = 100.0", "[wbc.com]\nwieght = 100.0", 1)
    path = _write(tmp_path, "t.toml", text)
    with pytest.raises(ConfigError, match=re.escape("is 'wieght' a misspelling of it?")) as err:
        load_tasks(str(path))
    assert err.value.key == "wbc.com.weight"


def test_an_unknown_table_names_file_and_allowed_tables(tmp_path):
    path = _write(tmp_path, "t.toml", DEFAULT_FILE.read_text() + "\n[walking]\nspeed = 1.0\n")
    with pytest.raises(ConfigError) as err:
        load_tasks(str(path))
    assert err.value.key == "walking"
    message = str(err.value)
    assert str(path) in message
    assert all(f"'{t}'" in message for t in (*CONTROLLER_TABLES, "sim", "trial", "fall", "demo", "extends"))


def test_an_unknown_key_in_a_file_that_extends_default_names_that_file(tmp_path):
    path = _write(tmp_path, "mine.toml", 'extends = "default"\n[gait]\nstep_lenght_m = 0.2\n')
    with pytest.raises(ConfigError) as err:
        load_tasks(str(path))
    assert err.value.key == "gait.step_lenght_m" and err.value.path == str(path)
    assert "'step_length_m'" in str(err.value)
    with pytest.raises(ConfigError, match=re.escape("gait.step_lenght_m")):
        load_controller_config(str(path))


def test_unknown_keys_of_the_command_tables_are_errors(tmp_path):
    path = _write(tmp_path, "mine.toml", 'extends = "paper"\n[reproduce.paper]\nfront_stop_mm = 110\n')
    with pytest.raises(ConfigError) as err:
        load_tasks(str(path))
    assert err.value.key == "reproduce.paper.front_stop_mm" and "'front_stop_m'" in str(err.value)


def test_extends_takes_a_path_relative_to_the_extending_file(tmp_path):
    (tmp_path / "base").mkdir()
    _write(tmp_path / "base", "slow.toml", 'extends = "paper"\n[gait]\nstep_length_m = 0.05\n')
    path = _write(tmp_path, "mine.toml", 'extends = "base/slow.toml"\n[stepping]\nresume_rest_velocity_mps = 0.02\n')
    tasks = load_tasks(str(path))
    assert tasks.gait.step_length == pytest.approx(0.05) and tasks.gait.single_support == pytest.approx(4.0)
    assert tasks.stepping.resume_rest_velocity == pytest.approx(0.02)
    # an unknown key is reported against the file it is written in, not the one loaded
    _write(tmp_path / "base", "slow.toml", 'extends = "paper"\n[gait]\nstep_lenght_m = 0.05\n')
    with pytest.raises(ConfigError) as err:
        load_tasks(str(path))
    assert err.value.path == str(tmp_path / "base" / "slow.toml") and err.value.key == "gait.step_lenght_m"
    # a wrong value too
    _write(tmp_path / "base", "slow.toml", 'extends = "paper"\n[gait]\nstep_length_m = -0.05\n')
    with pytest.raises(ConfigError) as err:
        load_tasks(str(path))
    assert err.value.path == str(tmp_path / "base" / "slow.toml") and err.value.key == "gait.step_length_m"


def test_extends_of_an_unknown_name_lists_the_shipped_task_files(tmp_path):
    path = _write(tmp_path, "mine.toml", 'extends = "defualt"\n')
    with pytest.raises(ConfigError, match=re.escape("['default', 'fast', 'paper', 'table1']")) as err:
        load_tasks(str(path))
    assert err.value.key == "extends" and err.value.path == str(path)


def test_an_unknown_task_name_lists_the_shipped_ones():
    assert shipped_names("tasks") == ["default", "fast", "paper", "table1"]
    with pytest.raises(ConfigError, match=re.escape("one of ['default', 'fast', 'paper', 'table1'] or a path")):
        load_tasks("quick")
