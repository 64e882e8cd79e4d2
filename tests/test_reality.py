"""wbc_push.sim.reality: each effect does what it says, the draws are seeded, the default profile changes nothing.

Most tests step the MuJoCo world alone (the robot file's PD holding the standing posture, no controller):
two simulations stepped under the same commands are the same physics bit for bit, so a reading with an
effect is compared with the exact reading of a twin without it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from wbc_push.config import ConfigError
from wbc_push.sim import Simulation
from wbc_push.sim.reality import PARAMETERS, draw_reality, load_profile
from wbc_push.sim.reality.imu import yaw_of
from wbc_push.sim.reality.latency import StateStream
from wbc_push.sim.reality.mismatch import massive_links
from wbc_push.sim.reality.torque import TorqueSensor, lowpass_alpha
from wbc_push.sim.trial import PushRequest, TrialSpec, run_trial
from wbc_push.types import JointCommand


def profile_file(tmp_path: Path, text: str, name: str = "p.toml"):
    path = tmp_path / name
    path.write_text(text)
    return load_profile(str(path))


def hold(robot, tau: np.ndarray | None = None) -> JointCommand:
    n = robot.n_joints
    return JointCommand(robot.q_standing.copy(), np.zeros(n), np.zeros(n) if tau is None else tau, robot.kp, robot.kd)


def stepped(sim: Simulation, robot, ticks: int, command_at=None) -> list:
    """Read, command, step `ticks` times; `command_at(k)` gives tick k's command (default: hold)."""
    states = []
    for k in range(ticks):
        states.append(sim.read_state())
        sim.apply(command_at(k) if command_at is not None else hold(robot))
        sim.step()
    return states


def quat_angle(a: np.ndarray, b: np.ndarray) -> float:
    """The angle (rad) of the rotation between two unit quaternions."""
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(a, b)))))


# --- profiles --------------------------------------------------------------------------------------------------

def test_shipped_profiles_load_and_sim2real_sets_every_effect():
    default, sim2real = load_profile("default"), load_profile("sim2real")
    assert all(low == high for low, high in default.ranges.values())
    tables = {name.split(".")[0] for name in sim2real.ranges}
    assert tables == {"imu", "joint_torque", "encoder", "latency", "actuator", "model"}
    assert sim2real.range_of("model.floor_friction") == (0.4, 1.0)
    assert sim2real.range_of("actuator.kp_scale") == (0.75, 1.25)
    assert sim2real.payload_body == "pelvis"


def test_an_unknown_key_names_the_file_the_key_and_the_allowed_keys(tmp_path):
    with pytest.raises(ConfigError) as err:
        profile_file(tmp_path, "[imu]\nyaw_drift = 1.0\n")
    text = str(err.value)
    assert "p.toml" in text and "imu.yaw_drift" in text and "yaw_drift_deg_per_min" in text
    with pytest.raises(ConfigError, match=r"a known key, one of .*imu"):
        profile_file(tmp_path, "[imus]\n")


@pytest.mark.parametrize("text", ["[latency]\nstate_delay_s = [0.01, 0.0]\n",       # low above high
                                  "[latency]\nstate_delay_s = 1.0\n",                 # beyond what it can run
                                  "[latency]\nstate_delay_s = \"10 ms\"\n",
                                  "[latency]\nstate_delay_s = [0.0, 0.01, 0.02]\n"])
def test_a_bad_range_names_the_key_and_what_is_allowed(tmp_path, text):
    with pytest.raises(ConfigError, match=r"latency\.state_delay_s.*(number|array)"):
        profile_file(tmp_path, text)


# --- draws -----------------------------------------------------------------------------------------------------

def test_draws_are_seeded_within_their_ranges_and_neutral_where_unset(g1):
    profile = load_profile("sim2real")
    links = ("pelvis", "torso_link")
    a = draw_reality(profile, 7, g1.joint_names, links, 1.0)
    b = draw_reality(profile, 7, g1.joint_names, links, 1.0)
    c = draw_reality(profile, 8, g1.joint_names, links, 1.0)
    assert a.columns() == b.columns() and a.columns() != c.columns()
    for p in PARAMETERS:
        low, high = profile.range_of(p.name)
        assert np.all((a.value(p.name) >= low) & (a.value(p.name) <= high)), p.name
    assert {"actuator.kp_scale.left_knee_joint", "model.link_com_offset_m.pelvis.z", "imu.gyro_bias_rps.x",
            "latency.command_delay_s"} <= set(a.columns())
    assert a.value("actuator.kp_scale").shape == (g1.n_joints,)
    assert a.value("model.link_com_offset_m").shape == (2, 3)
    only = load_profile("default")
    neutral = draw_reality(only, 7, g1.joint_names, links, 0.8)
    assert not neutral.any_effect()


# --- the default profile changes nothing ----------------------------------------------------------------------

def test_the_default_profile_leaves_the_model_and_every_reading_as_they_are(g1, tasks):
    plain = Simulation(g1, tasks.sim)
    default = Simulation(g1, tasks.sim, reality=load_profile("default"), trial_seed=5)
    assert not default.reality_params.any_effect()
    for field in ("body_mass", "body_ipos", "body_inertia", "body_subtreemass", "geom_friction", "dof_armature",
                  "dof_frictionloss", "actuator_gainprm", "actuator_forcerange"):
        assert np.array_equal(getattr(plain.model, field), getattr(default.model, field)), field
    push = PushRequest("pelvis", 0.0, 0.3, 0.1).push_spec(g1.total_mass, 0.02)
    plain.add_push(push)
    default.add_push(push)
    for a, b in zip(stepped(plain, g1, 60), stepped(default, g1, 60), strict=True):
        for field in ("t", "q", "dq", "tau", "imu_quat", "imu_gyro", "imu_acc"):
            assert np.array_equal(getattr(a, field), getattr(b, field)), field


def test_a_standing_push_trial_is_the_same_with_and_without_the_default_profile():
    """Closed loop: the outcome is the same and the log the same up to the solver's rounding: two runs of the
    same trial without any profile, in one process, differ by ~1e-11 m and ~1e-5 N m already (numpy's array
    alignment; see `TrialRun.finish_forked`), so the bounds are 1e-7 m and 1e-3 N m."""
    spec = TrialSpec(push=PushRequest("pelvis", 0.0, 0.3, 0.1), duration=1.4)     # the push starts at 1 s
    plain = run_trial(spec, keep_log=True)
    default = run_trial(TrialSpec(push=spec.push, duration=1.4, reality="default", trial_seed=3), keep_log=True)
    assert (plain.recovered, plain.fell, plain.ticks) == (default.recovered, default.fell, default.ticks)
    for key, atol in (("com_true", 1e-7), ("com_est", 1e-7), ("pelvis", 1e-7), ("tau_cmd", 1e-3)):   # m, N m
        np.testing.assert_allclose(default.log[key], plain.log[key], rtol=0.0, atol=atol, err_msg=key)


# --- latency ---------------------------------------------------------------------------------------------------

def _onset(robot, tasks, profile, step_tick: int, joint: int, ticks: int = 30) -> int:
    """The first tick after which the drive's torque on `joint` differs by more than half of a 10 N m step
    commanded at `step_tick` from the twin that never got the step."""
    step_tau = np.zeros(robot.n_joints)
    step_tau[joint] = 10.0
    sims = [Simulation(robot, tasks.sim, reality=profile) for _ in range(2)]
    forces = [[], []]
    for k in range(ticks):
        for i, sim in enumerate(sims):
            sim.read_state()
            sim.apply(hold(robot, step_tau if (i == 1 and k >= step_tick) else None))
            sim.step()
            forces[i].append(float(sim.data.actuator_force[joint]))
    diff = np.abs(np.array(forces[1]) - np.array(forces[0]))
    return int(np.flatnonzero(diff > 5.0)[0])


def test_a_10_ms_command_delay_delays_the_applied_torque_by_10_ms(g1, tasks, tmp_path):
    knee = g1.joint_names.index("left_knee_joint")
    delayed = profile_file(tmp_path, "[latency]\ncommand_delay_s = 0.010\n")
    none = _onset(g1, tasks, None, 5, knee)
    late = _onset(g1, tasks, delayed, 5, knee)
    assert none == 5
    assert (late - none) * (1.0 / g1.control_rate_hz) == pytest.approx(0.010)


def test_a_state_delay_hands_the_controller_the_sample_that_old(g1, tasks, tmp_path):
    period = 1.0 / g1.control_rate_hz
    plain = stepped(Simulation(g1, tasks.sim), g1, 40)
    late = stepped(Simulation(g1, tasks.sim, reality=profile_file(tmp_path, "[latency]\nstate_delay_s = 0.006\n")),
                   g1, 40)
    lag = round(0.006 / period)
    for k in range(lag, 40):
        assert late[k].t == plain[k - lag].t
        assert np.array_equal(late[k].q, plain[k - lag].q) and np.array_equal(late[k].imu_quat, plain[k - lag].imu_quat)


def test_jitter_stays_in_order_within_its_bound_and_drops_repeat_the_last_sample():
    rng = np.random.default_rng(0)
    stream = StateStream(0.002, 0.004, 0.0, 0.002)
    got = [stream.deliver(k, rng) for k in range(3000)]
    lags = np.arange(3000) - np.array(got)
    assert np.all(np.diff(got) >= 0) and lags[10:].min() >= 1 and lags[10:].max() <= 3
    dropping = StateStream(0.0, 0.0, 0.2, 0.002)
    got = np.array([dropping.deliver(k, rng) for k in range(5000)])
    repeated = np.mean(np.diff(got) == 0)
    assert repeated == pytest.approx(0.2, abs=0.02)


# --- IMU -------------------------------------------------------------------------------------------------------

def test_the_drifting_imu_yaw_moves_at_the_stated_rate(g1, tasks, tmp_path):
    drifting = profile_file(tmp_path, "[imu]\nyaw_drift_deg_per_min = 30.0\n")
    plain = stepped(Simulation(g1, tasks.sim), g1, 250)
    drift = stepped(Simulation(g1, tasks.sim, reality=drifting), g1, 250)
    for k in (0, 100, 249):
        moved = math.degrees(yaw_of(drift[k].imu_quat) - yaw_of(plain[k].imu_quat))
        assert moved == pytest.approx(30.0 / 60.0 * plain[k].t, abs=1e-9)
    assert math.degrees(yaw_of(drift[249].imu_quat) - yaw_of(plain[249].imu_quat)) > 0.24


def test_mounting_offset_biases_and_noise_reach_the_imu_readings(g1, tasks, tmp_path):
    mounted = profile_file(tmp_path, "[imu]\nmounting_roll_deg = 2.0\ngyro_bias_rps = [0.01, 0.01]\n"
                                     "accelerometer_bias_mps2 = -0.1\n")
    plain = stepped(Simulation(g1, tasks.sim), g1, 20)
    sim = Simulation(g1, tasks.sim, reality=mounted)
    got = stepped(sim, g1, 20)
    c, s = math.cos(math.radians(2.0)), math.sin(math.radians(2.0))
    R_mount = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    for a, b in zip(plain[5:], got[5:], strict=True):
        assert math.degrees(quat_angle(a.imu_quat, b.imu_quat)) == pytest.approx(2.0, abs=1e-9)
        np.testing.assert_allclose(b.imu_gyro, R_mount.T @ a.imu_gyro + 0.01, atol=1e-12)
        np.testing.assert_allclose(b.imu_acc, R_mount.T @ a.imu_acc - 0.1, atol=1e-12)
    noisy = profile_file(tmp_path, "[imu]\nroll_pitch_noise_rad = 0.01\ngyro_noise_rps = 0.02\n"
                                   "accelerometer_noise_mps2 = 0.2\n", "n.toml")
    got = stepped(Simulation(g1, tasks.sim, reality=noisy), g1, 400)
    plain = stepped(Simulation(g1, tasks.sim), g1, 400)
    gyro = np.array([b.imu_gyro - a.imu_gyro for a, b in zip(plain, got, strict=True)])
    acc = np.array([b.imu_acc - a.imu_acc for a, b in zip(plain, got, strict=True)])
    tilt = np.array([quat_angle(a.imu_quat, b.imu_quat) for a, b in zip(plain, got, strict=True)])
    assert gyro.std() == pytest.approx(0.02, rel=0.1) and acc.std() == pytest.approx(0.2, rel=0.1)
    # the angle of two independent N(0, σ²) axis rotations is Rayleigh-distributed: mean σ √(π/2)
    assert tilt.mean() == pytest.approx(0.01 * math.sqrt(math.pi / 2), rel=0.1)


# --- joint torque and encoders ---------------------------------------------------------------------------------

def test_tau_est_has_its_scale_offset_and_low_pass(g1, tasks, tmp_path):
    scaled = profile_file(tmp_path, "[joint_torque]\nscale = 1.2\noffset_nm = 0.5\n")
    plain = stepped(Simulation(g1, tasks.sim), g1, 10)
    got = stepped(Simulation(g1, tasks.sim, reality=scaled), g1, 10)
    for a, b in zip(plain, got, strict=True):
        np.testing.assert_allclose(b.tau, 1.2 * a.tau + 0.5, atol=1e-12)
    period, tc = 0.002, 0.01
    sensor = TorqueSensor(np.ones(1), np.zeros(1), 0.0, tc, period)
    rng = np.random.default_rng(0)
    sensor.read(np.zeros(1), rng)
    step = [float(sensor.read(np.ones(1), rng)[0]) for _ in range(5)]   # a unit step: 1 − exp(−k T / τ_c)
    np.testing.assert_allclose(step, [1.0 - math.exp(-k * period / tc) for k in range(1, 6)], rtol=1e-12)
    assert lowpass_alpha(period, 0.0) == 1.0


def test_encoders_quantise_and_add_noise(g1, tasks, tmp_path):
    coarse = profile_file(tmp_path, "[encoder]\nresolution_rad = 0.001\nvelocity_noise_rps = 0.05\n")
    plain = stepped(Simulation(g1, tasks.sim), g1, 200)
    got = stepped(Simulation(g1, tasks.sim, reality=coarse), g1, 200)
    for a, b in zip(plain, got, strict=True):
        assert np.allclose(b.q / 0.001, np.round(b.q / 0.001), atol=1e-9)
        assert np.max(np.abs(b.q - a.q)) <= 0.0005 + 1e-12
    noise = np.array([b.dq - a.dq for a, b in zip(plain, got, strict=True)])
    assert noise.std() == pytest.approx(0.05, rel=0.1)


# --- actuators -------------------------------------------------------------------------------------------------

def test_strength_and_drive_gain_errors_change_the_motor_law(g1, tasks, tmp_path):
    wrong = profile_file(tmp_path, "[actuator]\nstrength_scale = 0.5\nkp_scale = 1.25\nkd_scale = 0.75\n")
    sim = Simulation(g1, tasks.sim, reality=wrong)
    n = g1.n_joints
    command = JointCommand(g1.q_standing + 0.05, np.full(n, 0.1), np.full(n, 1.0), g1.kp, g1.kd)
    q, dq = sim.data.qpos[sim.index.qpos_adr].copy(), sim.data.qvel[sim.index.dof_adr].copy()
    sim.apply(command)
    sim.step()
    law = 0.5 * (1.0 + 1.25 * g1.kp * (command.q - q) + 0.75 * g1.kd * (0.1 - dq))
    expected = np.clip(law, -0.5 * g1.tau_max, 0.5 * g1.tau_max)
    np.testing.assert_allclose(sim.data.actuator_force, expected, rtol=1e-9, atol=1e-9)


def test_friction_armature_masses_payload_floor_and_yaw_reach_the_model(g1, tasks, tmp_path):
    plain = Simulation(g1, tasks.sim)
    text = ("[actuator]\nfriction_nm = 0.2\narmature_scale = 1.05\n"
            "[model]\nlink_mass_scale = [0.9, 1.1]\nlink_com_offset_m = 0.01\npayload_body = \"torso_link\"\n"
            "payload_kg = 2.0\nfloor_friction = 0.5\ninitial_yaw_deg = 30.0\n")
    sim = Simulation(g1, tasks.sim, reality=profile_file(tmp_path, text), trial_seed=4)
    p, dofs = sim.reality_params, sim.index.dof_adr
    assert np.all(sim.model.dof_frictionloss[dofs] == 0.2)
    np.testing.assert_allclose(sim.model.dof_armature[dofs], 1.05 * plain.model.dof_armature[dofs])
    ids = [sim.model.body(b).id for b in massive_links(plain.model)]
    scale = p.value("model.link_mass_scale")
    torso = sim.model.body("torso_link").id
    expected = plain.model.body_mass[ids] * scale + 2.0 * (np.array(ids) == torso)
    np.testing.assert_allclose(sim.model.body_mass[ids], expected)
    np.testing.assert_allclose(sim.model.body_ipos[ids], plain.model.body_ipos[ids] + 0.01)
    assert sim.model.body_subtreemass[sim.index.base_body] == pytest.approx(expected.sum())
    floor = sim.index.floor_geom
    assert sim.model.geom_friction[floor, 0] == 0.5
    assert np.all(sim.model.geom_friction[sim.model.geom_contype != 0, 0] == 0.5)
    assert sim.start.yaw_deg == 30.0
    assert math.degrees(yaw_of(sim.read_state().imu_quat)) == pytest.approx(30.0, abs=0.5)


def test_switching_a_table_off_keeps_every_other_draw_and_makes_it_neutral(g1):
    profile = load_profile("sim2real")
    links = ("pelvis", "torso_link")
    full = draw_reality(profile, 12, g1.joint_names, links, 1.0)
    off = draw_reality(profile.without({"latency", "model"}), 12, g1.joint_names, links, 1.0)
    for p in PARAMETERS:
        if p.table in ("latency", "model"):
            assert off.neutral(p.name), p.name
        else:
            assert np.array_equal(off.value(p.name), full.value(p.name)), p.name
    assert not any(k.startswith(("latency.", "model.")) for k in off.columns())
    assert off.value("model.floor_friction") == 1.0       # the task file's, not a draw
    with pytest.raises(ValueError, match="unknown reality table 'imus'"):
        profile.without({"imus"})


def test_the_attitude_error_has_its_std_correlation_time_and_a_gyro_like_rate():
    from wbc_push.sim.reality.imu import AttitudeError

    period, tau, std = 0.002, 0.05, 0.01
    error = AttitudeError(std, tau, period, np.random.default_rng(3))
    n = np.array([error.sample() for _ in range(100_000)])[:, 0]
    assert n.std() == pytest.approx(std, rel=0.1)
    lag = round(tau / period)        # autocorrelation (1 + Δt/τ) e^(−Δt/τ): 2/e one correlation time apart
    assert np.corrcoef(n[:-lag], n[lag:])[0, 1] == pytest.approx(2.0 * math.exp(-1.0), abs=0.05)
    # its rate is smooth, σ/τ, not a first-order process's σ √(2/(τT)) (here 0.2 against 2.0 rad/s)
    assert (np.diff(n) / period).std() == pytest.approx(std / tau, rel=0.1)
    white = np.array([AttitudeError(std, 0.0, period, np.random.default_rng(4)).sample() for _ in range(2)])
    assert white.shape == (2, 2)
    assert AttitudeError(0.0, tau, period, np.random.default_rng(5)).sample() is None
