"""The MuJoCo world built from the G1 URDF: mass, sensors, motor law, pushes, fall test."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from wbc_push.controller import PushRecoveryController
from wbc_push.robot import standing_configuration
from wbc_push.sim.simulation import Simulation, motor_torque
from wbc_push.types import JointCommand, PushSpec

GRAVITY = 9.81


def test_world_mass_equals_urdf_mass(g1, tasks):
    sim = Simulation(g1, tasks.sim)
    model = sim.model
    assert model.nq == 7 + 29  # the free joint is there: the base is not welded to the world
    robot_mass = float(model.body_subtreemass[sim.index.base_body])
    urdf_mass = sum(float(m.get("value")) for m in ET.parse(g1.urdf_path).getroot().iter("mass"))
    assert urdf_mass == pytest.approx(33.34114202, abs=1e-6)
    assert robot_mass == pytest.approx(urdf_mass, abs=1e-6)


def test_joint_order_matches_robot_file(g1, tasks):
    sim = Simulation(g1, tasks.sim)
    hinge = mujoco.mjtJoint.mjJNT_HINGE
    names = [sim.model.joint(i).name for i in range(sim.model.njnt) if sim.model.jnt_type[i] == hinge]
    assert tuple(names) == g1.joint_names


def test_motor_law_clips_to_effort():
    n = 3
    cmd = JointCommand(q=np.ones(n), dq=np.zeros(n), tau=np.array([0.0, 5.0, -50.0]), kp=np.full(n, 100.0),
                       kd=np.full(n, 2.0))
    tau = motor_torque(cmd, q=np.zeros(n), dq=np.array([0.0, 1.0, 0.0]), effort=np.array([10.0, 200.0, 30.0]))
    # 0 + 100·1 → clipped to 10; 5 + 100 − 2·1 = 103 inside 200; −50 + 100 = 50 → clipped to 30.
    assert tau == pytest.approx([10.0, 103.0, 30.0])


def test_world_actuators_run_the_motor_law(g1, tasks):
    sim = Simulation(g1, tasks.sim)
    rng = np.random.default_rng(3)
    n, idx = g1.n_joints, sim.index
    sim.data.qvel[idx.dof_adr] = rng.normal(0.0, 1.0, n)
    # targets near and far: some joints inside their effort, some clipped at it
    cmd = JointCommand(q=g1.q_standing + rng.normal(0.0, 0.3, n), dq=rng.normal(0.0, 1.0, n),
                       tau=rng.normal(0.0, 20.0, n), kp=g1.kp * rng.uniform(0.5, 2.0, n),
                       kd=g1.kd * rng.uniform(0.5, 2.0, n))
    sim.apply(cmd)
    mujoco.mj_forward(sim.model, sim.data)
    expected = motor_torque(cmd, sim.data.qpos[idx.qpos_adr], sim.data.qvel[idx.dof_adr], g1.tau_max)
    assert np.any(np.abs(expected) == g1.tau_max) and np.any(np.abs(expected) < g1.tau_max)
    assert sim.data.actuator_force == pytest.approx(expected, rel=1e-9, abs=1e-9)


def _settled_sim(g1, tasks, seconds: float = 0.6) -> Simulation:
    sim = Simulation(g1, tasks.sim, ankle_ft=True)
    ctrl = PushRecoveryController(g1, tasks.controller, sim.control_period)
    while sim.time < seconds:
        sim.apply(ctrl.step(sim.read_state()))
        sim.step()
    return sim


def test_sensors_read_the_robot_weight_at_rest(g1, tasks):
    sim = _settled_sim(g1, tasks)
    state = sim.read_state()
    # The accelerometer reads the specific force: +g along the world's up axis at rest.
    R = pin.Quaternion(*state.imu_quat).toRotationMatrix()
    assert R @ state.imu_acc == pytest.approx([0.0, 0.0, GRAVITY], abs=0.05)
    # The ankle F/T sensors carry everything above them.
    feet_mass = sum(float(sim.model.body_subtreemass[b]) for b in sim.index.foot_bodies)
    total_fz = state.foot_wrenches[:, 2].sum()
    assert total_fz == pytest.approx((g1.total_mass - feet_mass) * GRAVITY, rel=0.01)
    # And the floor carries all of it.
    _, forces, other = sim.floor_contacts()
    assert forces[:, 2].sum() == pytest.approx(g1.total_mass * GRAVITY, rel=0.01)
    assert np.abs(forces[:, :2].sum(axis=0)).max() < 0.02 * g1.total_mass * GRAVITY   # no net horizontal force
    assert not other
    # The sole centres lie on the floor, left at +y, right at −y, and the centre of pressure between them.
    feet = sim.foot_positions()
    assert feet[:, 2] == pytest.approx([0.0, 0.0], abs=2e-3)
    assert feet[0, 1] > 0.05 and feet[1, 1] < -0.05
    zmp = sim.true_zmp()
    assert feet[1, 1] < zmp[1] < feet[0, 1] and abs(zmp[0] - feet[:, 0].mean()) < 0.05
    # Joint torque sensors report what the motors apply: the knees carry load.
    knee = [g1.joint_names.index("left_knee_joint"), g1.joint_names.index("right_knee_joint")]
    assert np.all(np.abs(state.tau[knee]) > 5.0)


def test_push_changes_momentum_by_its_impulse(g1, tasks):
    sim = Simulation(g1, tasks.sim)
    sim.model.opt.gravity[:] = 0.0  # free floating: momentum changes only by the push
    sim.model.geom_contype[:] = 0
    push = PushSpec.from_delta_v("pelvis", 90.0, 0.3, g1.total_mass, start=0.01, duration=0.1)
    sim.add_push(push)
    n = g1.n_joints
    hold = JointCommand(g1.q_standing, np.zeros(n), np.zeros(n), g1.kp, g1.kd)
    while sim.time < 0.2:
        sim.apply(hold)
        sim.step()
    assert sim.true_com_velocity()[:2] == pytest.approx([0.0, 0.3], abs=0.01)


def test_pd_alone_falls_and_fall_test_sees_it(g1, tasks):
    sim = Simulation(g1, tasks.sim)
    n = g1.n_joints
    hold = JointCommand(g1.q_standing, np.zeros(n), np.zeros(n), g1.kp, g1.kd)
    assert not sim.fallen(tasks.trial)
    while sim.time < 4.0 and not sim.fallen(tasks.trial):
        sim.apply(hold)
        sim.step()
    assert sim.fallen(tasks.trial)


def test_a_body_other_than_the_feet_on_the_floor_is_seen(g1, tasks):
    sim = Simulation(g1, tasks.sim)
    n = g1.n_joints
    hold = JointCommand(g1.q_standing, np.zeros(n), np.zeros(n), g1.kp, g1.kd)
    feet, floor, seen = set(sim.index.foot_bodies), sim.index.floor_geom, []
    while sim.time < 3.0:
        sim.apply(hold)
        sim.step()
        touching = {int(sim.model.geom_bodyid[b if a == floor else a]) for a, b in sim.data.contact.geom[:sim.data.ncon]
                    if floor in (a, b)}
        assert sim.non_foot_on_floor() == bool(touching - feet)
        seen.append(bool(touching - feet))
    assert not seen[0] and seen[-1]     # stands on its feet, then lies on the floor


@pytest.mark.parametrize("rate", [500.0, 200.0, 300.0, 1000.0])
def test_physics_step_divides_the_control_period(g1, tasks, rate):
    sim = Simulation(g1, tasks.sim, control_rate_hz=rate)
    assert sim.control_period == pytest.approx(1.0 / rate, rel=1e-12)
    assert sim.substeps * sim.model.opt.timestep == pytest.approx(sim.control_period, rel=1e-12)
    assert sim.model.opt.timestep <= tasks.sim.timestep * (1 + 1e-9)
    if sim.substeps > 1:   # the longest such step: one substep fewer would exceed the task file's
        assert sim.control_period / (sim.substeps - 1) > tasks.sim.timestep
    start = sim.time
    sim.step()
    assert sim.time - start == pytest.approx(1.0 / rate, rel=1e-9)


def test_control_rate_must_be_positive(g1, tasks):
    for rate in (-5.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="control rate"):
            Simulation(g1, tasks.sim, control_rate_hz=rate)


def test_noise_only_when_asked(g1, tasks):
    clean = Simulation(g1, tasks.sim)
    assert np.array_equal(clean.read_state().q, clean.read_state().q)
    noisy = Simulation(g1, tasks.sim, noise=True, seed=3)
    a, b = noisy.read_state(), noisy.read_state()
    assert not np.array_equal(a.dq, b.dq)
    assert np.std(a.dq - clean.read_state().dq) == pytest.approx(tasks.sim.noise.joint_velocity, rel=0.5)


# --- the start pose: any heading, any place ------------------------------------------------------
def _yaw_deg(quat_wxyz) -> float:
    w, x, y, z = (float(c) for c in quat_wxyz)
    return math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def test_a_zero_start_pose_is_todays_initial_configuration(g1, tasks):
    # what `reset` set before start poses existed: the standing configuration, pinocchio's base quaternion
    # reordered for MuJoCo
    q = standing_configuration(g1)
    for sim in (Simulation(g1, tasks.sim), Simulation(g1, tasks.sim, yaw_deg=0.0, position=(0.0, 0.0))):
        expected = np.zeros(sim.model.nq)
        expected[0:3] = q[0:3]
        expected[3:7] = [q[6], q[3], q[4], q[5]]
        expected[sim.index.qpos_adr] = q[7:]
        assert sim.data.qpos.tobytes() == expected.tobytes()


@pytest.mark.parametrize(("yaw", "position"), [(60.0, (1.5, -2.0)), (-135.0, (-3.0, 0.7))])
def test_a_yawed_start_turns_and_moves_the_whole_robot_feet_flat(g1, tasks, yaw, position):
    level = Simulation(g1, tasks.sim)
    sim = Simulation(g1, tasks.sim, yaw_deg=yaw, position=position)
    base = sim.index.base_body
    assert _yaw_deg(sim.data.xquat[base]) == pytest.approx(yaw, abs=1e-9)
    assert sim.pelvis_roll_pitch() == pytest.approx(level.pelvis_roll_pitch(), abs=1e-12)
    assert sim.pelvis_position() == pytest.approx([*position, level.pelvis_position()[2]], abs=1e-12)
    # the IMU reads the yaw: its orientation in the world is the level robot's turned about z
    turned = np.zeros(4)
    mujoco.mju_mulQuat(turned, sim.start.quaternion(), level.read_state().imu_quat)
    assert sim.read_state().imu_quat == pytest.approx(turned, abs=1e-12)
    # every sole where the level robot's is, turned about the base and moved: flat, on the floor
    R = sim.start.rotation()
    soles = sim.foot_positions()
    assert soles[:, :2] == pytest.approx(level.foot_positions()[:, :2] @ R.T + np.array(position), abs=1e-12)
    assert soles[:, 2] == pytest.approx([0.0, 0.0], abs=1e-12)
    for body in sim.index.foot_bodies:
        assert sim.data.xmat[body].reshape(3, 3)[2, 2] == pytest.approx(1.0, abs=1e-9)
    # held in the standing posture, both feet are on the floor
    for _ in range(5):
        sim.step()
    assert sim.feet_on_floor() == set(sim.index.foot_bodies)
