"""Robot file loading and validation against the real G1 URDF."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from wbc_push.config import ConfigError, resolve_data_file
from wbc_push.robot import load_robot, standing_configuration

G1_FILE = resolve_data_file("robots", "g1")


def test_g1_loads_with_urdf_mass_and_motor_order(g1):
    assert g1.n_joints == 29
    assert g1.joint_names[0] == "left_hip_pitch_joint" and g1.joint_names[-1] == "right_wrist_yaw_joint"
    assert g1.total_mass == pytest.approx(33.34114202, abs=1e-6)
    assert not g1.has_ankle_ft
    model = g1.model
    assert model.nq == 7 + 29 and model.nv == 6 + 29
    assert np.allclose(model.armature[6:], g1.armature)


def test_standing_configuration_puts_soles_on_the_floor(g1):
    q = standing_configuration(g1)
    data = g1.model.createData()
    pin.framesForwardKinematics(g1.model, data, q)
    for foot in g1.feet:
        assert data.oMf[g1.model.getFrameId(foot.sole_frame)].translation[2] == pytest.approx(0.0, abs=1e-9)
    com = pin.centerOfMass(g1.model, data, q)
    assert com[2] == pytest.approx(g1.nominal_cog_height, abs=5e-3)


def test_leg_length_is_hip_to_ankle_in_the_standing_posture(g1):
    model = g1.model
    data = model.createData()
    q = standing_configuration(g1)
    pin.framesForwardKinematics(model, data, q)
    for foot in g1.feet:
        hip = data.oMi[model.getJointId(foot.hip_joint)].translation
        ankle = data.oMf[model.getFrameId(foot.link)].translation
        assert foot.leg_length == pytest.approx(np.linalg.norm(ankle - hip), abs=1e-9)
        assert 0.5 < foot.leg_length < 0.7       # the G1's thigh + shank, knees bent


def _broken_copy(tmp_path: Path, old: str, new: str) -> Path:
    text = G1_FILE.read_text()
    assert old in text
    path = tmp_path / "broken.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(("old", "new", "key"), [
    ('"left_hip_pitch_joint", "left_hip_roll_joint"', '"left_hip_roll_joint", "left_hip_pitch_joint"',
     "joints.names"),
    ('imu_link = "imu_in_pelvis"', 'imu_link = "imu_in_nowhere"', "sensors.imu_link"),
    ("ankle_force_torque = false", 'ankle_force_torque = "no"', "sensors.ankle_force_torque"),
    ("total_mass_kg = 33.34114202", "total_mass_kg = 30.0", "model.total_mass_kg"),
    ("nominal_cog_height_m = 0.666", "nominal_cog_height_m = -1.0", "balance.nominal_cog_height_m"),
    ("[[-0.05, -0.025], [0.12, -0.03], [0.12, 0.03], [-0.05, 0.025]]",
     "[[-0.05, 0.025], [0.12, 0.03], [0.12, -0.03], [-0.05, -0.025]]", "feet.left.sole_polygon"),
    ('urdf = "robots/g1_description/urdf/g1_29dof_rev_1_0.urdf"', 'urdf = "robots/none.urdf"', "model.urdf"),
    ('hip_joint = "right_hip_pitch_joint"', 'hip_joint = "right_hip"', "feet.right.hip_joint"),
])
def test_broken_robot_file_names_file_and_key(tmp_path, old, new, key):
    path = _broken_copy(tmp_path, old, new)
    with pytest.raises(ConfigError) as err:
        load_robot(str(path))
    assert err.value.key == key
    assert str(path) in str(err.value) and key in str(err.value)


def test_missing_key_is_named(tmp_path):
    path = _broken_copy(tmp_path, "min_step_time_s = 0.28\n", "")
    with pytest.raises(ConfigError, match=re.escape("balance.min_step_time_s")):
        load_robot(str(path))


def test_unknown_robot_lists_allowed_names():
    with pytest.raises(ConfigError, match=re.escape("one of ['g1'")):
        load_robot("atlas")


def test_syntax_error_names_the_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[model\nname = 'x'")
    with pytest.raises(ConfigError, match=re.escape("bad.toml")):
        load_robot(str(path))


def test_an_unknown_key_in_the_robot_file_names_file_key_and_allowed_keys(tmp_path):
    path = _broken_copy(tmp_path, 'imu_link = "imu_in_pelvis"', 'imu_link = "imu_in_pelvis"\nimu_rate_hz = 500.0')
    with pytest.raises(ConfigError) as err:
        load_robot(str(path))
    assert err.value.key == "sensors.imu_rate_hz" and err.value.path == str(path)
    assert "['ankle_force_torque', 'control_rate_hz', 'imu_link']" in str(err.value)


def test_an_unknown_foot_table_is_an_error(tmp_path):
    path = _broken_copy(tmp_path, "[sensors]", "[feet.middle]\nlink = \"pelvis\"\n\n[sensors]")
    with pytest.raises(ConfigError, match=re.escape("['left', 'right']")) as err:
        load_robot(str(path))
    assert err.value.key == "feet.middle"
