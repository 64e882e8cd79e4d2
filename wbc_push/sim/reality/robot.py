"""A simulated robot that lies as a real one does: one trial's drawn reality, put into the MuJoCo world.

`RealRobot` changes the trial's own model once (link masses and COMs, payload, floor friction, joint
friction, armature, drive strength) and then stands between the simulation and the controller: every
sample the simulation measures goes through the sensor models (`measure`: IMU, encoders, tau_est) and the
state stream (`deliver`: delay, jitter, drops), every command through the command link (`send` / `due`) and
the drives as they are (`write`). The controller still sees only `RobotState`s. Its per-sample noise comes
from the trial seed's runtime stream (`wbc_push.sim.reality.draw.streams`).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from wbc_push.sim.reality.actuator import Drives, scale_armature, set_joint_friction
from wbc_push.sim.reality.draw import RUNTIME_STREAM, RealityParams, streams
from wbc_push.sim.reality.encoder import Encoders
from wbc_push.sim.reality.imu import AttitudeError, ImuModel
from wbc_push.sim.reality.latency import CommandQueue, StateStream
from wbc_push.sim.reality.mismatch import apply_masses, set_floor_friction
from wbc_push.sim.reality.torque import TorqueSensor
from wbc_push.types import JointCommand, RobotState


class RealRobot:
    """One trial's reality in the simulation (see the module docstring)."""

    def __init__(self, params: RealityParams, model: mujoco.MjModel, dof_adr: np.ndarray, control_period: float,
                 physics_step: float) -> None:
        self.params = p = params
        self.control_period, self.physics_step = control_period, physics_step
        v, s = p.value, p.scalar
        self.imu = ImuModel.from_params(s("imu.yaw_drift_deg_per_min"),
                                        s("imu.mounting_roll_deg"), s("imu.mounting_pitch_deg"),
                                        v("imu.gyro_bias_rps"), s("imu.gyro_noise_rps"),
                                        v("imu.accelerometer_bias_mps2"), s("imu.accelerometer_noise_mps2"))
        self.imu_active = any(not p.neutral(f"imu.{k}") for k in (   # (a correlation time alone does nothing)
            "roll_pitch_noise_rad", "yaw_drift_deg_per_min", "mounting_roll_deg", "mounting_pitch_deg",
            "gyro_bias_rps", "gyro_noise_rps", "accelerometer_bias_mps2", "accelerometer_noise_mps2"))
        self.torque_active = any(not p.neutral(f"joint_torque.{k}") for k in ("scale", "offset_nm", "noise_nm",
                                                                              "time_constant_s"))
        self.encoders = Encoders(s("encoder.position_noise_rad"), s("encoder.velocity_noise_rps"),
                                 s("encoder.resolution_rad"))
        self.encoders_active = any(not p.neutral(f"encoder.{k}") for k in ("position_noise_rad",
                                                                           "velocity_noise_rps", "resolution_rad"))
        self.drives = Drives(v("actuator.strength_scale"), v("actuator.kp_scale"), v("actuator.kd_scale"))
        self.drives_active = not self.drives.nominal
        self.initial_yaw_deg = s("model.initial_yaw_deg")
        self._apply_to_model(model, dof_adr)
        self.reset()

    def _apply_to_model(self, model: mujoco.MjModel, dof_adr: np.ndarray) -> None:
        p = self.params
        if self.drives_active:
            self.drives.write_limits(model)
        if not p.neutral("actuator.friction_nm"):
            set_joint_friction(model, dof_adr, p.value("actuator.friction_nm"))
        if not p.neutral("actuator.armature_scale"):
            scale_armature(model, dof_adr, p.value("actuator.armature_scale"))
        masses = not p.neutral("model.link_mass_scale")
        coms = not p.neutral("model.link_com_offset_m")
        payload = not p.neutral("model.payload_kg")
        if masses or coms or payload:
            apply_masses(model, p.link_names, p.value("model.link_mass_scale") if masses else None,
                         p.value("model.link_com_offset_m") if coms else None,
                         p.payload_body if payload else None, p.scalar("model.payload_kg"))
        if "model.floor_friction" in p.set_by_profile:
            set_floor_friction(model, p.scalar("model.floor_friction"))

    def reset(self) -> None:
        """Afresh: the runtime noise stream from its seed, empty filters, stream and command link."""
        p, s = self.params, self.params.scalar
        self.rng = streams(p.trial_seed)[RUNTIME_STREAM]
        self.attitude = AttitudeError(s("imu.roll_pitch_noise_rad"), s("imu.roll_pitch_correlation_s"),
                                      self.control_period, self.rng)
        self.torque = TorqueSensor(p.value("joint_torque.scale"), p.value("joint_torque.offset_nm"),
                                   s("joint_torque.noise_nm"), s("joint_torque.time_constant_s"), self.control_period)
        self.stream: StateStream[RobotState] = StateStream(s("latency.state_delay_s"), s("latency.state_jitter_s"),
                                                           s("latency.state_drop_probability"), self.control_period)
        self.commands: CommandQueue[JointCommand] = CommandQueue(s("latency.command_delay_s"),
                                                                 s("latency.command_jitter_s"), self.physics_step)

    def measure(self, state: RobotState) -> RobotState:
        """What the robot's sensors report for the exact readings `state` (taken at `state.t`)."""
        changes: dict[str, np.ndarray] = {}
        if self.encoders_active:
            changes["q"], changes["dq"] = self.encoders.read(state.q, state.dq, self.rng)
        if self.torque_active:
            changes["tau"] = self.torque.read(state.tau, self.rng)
        if self.imu_active:
            changes["imu_quat"] = self.imu.orientation(state.imu_quat, state.t, self.attitude.sample())
            changes["imu_gyro"] = self.imu.gyro(state.imu_gyro, self.rng)
            changes["imu_acc"] = self.imu.accelerometer(state.imu_acc, self.rng)
        return dataclasses.replace(state, **changes) if changes else state

    def deliver(self, state: RobotState) -> RobotState:
        """The sample the controller gets now, `state` being the newest measured."""
        return self.stream.deliver(state, self.rng) if self.stream.active else state

    def write(self, model: mujoco.MjModel, data: mujoco.MjData, command: JointCommand) -> None:
        self.drives.write(model, data, command.q, command.dq, command.tau, command.kp, command.kd)
