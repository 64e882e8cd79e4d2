"""Closed-loop MuJoCo simulation of one robot: motor law, sensors, pushes, ground truth for evaluation.

The controller sees only `read_state()` (what the real robot reports). Everything under "truth" is for
tests, logs and the fall test, never for the controller. The robot may start at any heading and horizontal
position (`StartPose`); truth is always in the world frame.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from wbc_push.robot import RobotSpec, sole_centre, standing_configuration
from wbc_push.sim.pose import StartPose
from wbc_push.sim.reality.draw import RealityParams, draw_reality
from wbc_push.sim.reality.mismatch import massive_links
from wbc_push.sim.reality.profile import RealityProfile
from wbc_push.sim.reality.robot import RealRobot
from wbc_push.sim.world import build_world
from wbc_push.taskfile import SensorNoise, SimConfig, TrialConfig, load_tasks
from wbc_push.types import JointCommand, PushSpec, RobotState


def motor_torque(cmd: JointCommand, q: np.ndarray, dq: np.ndarray, effort: np.ndarray) -> np.ndarray:
    """The drive's law, every physics step: τ = clip(tau + kp (q* − q) + kd (dq* − dq), ±effort) (the world's
    actuators compute it inside MuJoCo; this is its reference)."""
    return np.minimum(np.maximum(cmd.tau + cmd.kp * (cmd.q - q) + cmd.kd * (cmd.dq - dq), -effort), effort)


class Simulation:
    """A robot in MuJoCo, stepped one control period at a time under a `JointCommand`.

    `yaw_deg` and `position` place the robot: after every `reset` its base is turned by `yaw_deg` about world
    z and moved to `position` (x, y) horizontally, the soles flat on the floor as at the origin. Its sensors
    then read what a robot standing there would: the IMU's orientation includes the yaw.

    `reality` (a profile, `wbc_push.sim.reality`) makes it lie as a real robot does, with every parameter and
    every sample's noise drawn from `trial_seed`: `self.reality` (a `RealRobot`) changes this trial's model,
    stands between the sensors and `read_state`, and between `apply` and the drives. Without it (None) the
    simulation is the model itself, as it always was.
    """

    def __init__(self, robot: RobotSpec, sim: SimConfig | None = None, control_rate_hz: float | None = None,
                 ankle_ft: bool | None = None, seed: int = 0, noise: bool = False, yaw_deg: float = 0.0,
                 position: tuple[float, float] = (0.0, 0.0), reality: RealityProfile | None = None,
                 trial_seed: int = 0) -> None:
        self.robot = robot
        sim = load_tasks("default").sim if sim is None else sim   # (default: the shipped task file's [sim])
        self.noise = sim.noise if noise else SensorNoise()  # the task file's profile, when asked for
        self.rng = np.random.default_rng(seed)
        self.has_ft = robot.has_ankle_ft if ankle_ft is None else ankle_ft
        self.model, self.index = build_world(robot, sim, ankle_ft=self.has_ft)
        rate = control_rate_hz or robot.control_rate_hz
        if not (math.isfinite(rate) and rate > 0.0):
            raise ValueError(f"control rate must be a positive number of Hz, got {rate}")
        # the physics step: the longest that divides the control period and is at most the task file's
        self.control_period = 1.0 / rate
        self.substeps = math.ceil(self.control_period / sim.timestep - 1e-9)
        self.model.opt.timestep = self.control_period / self.substeps
        self.reality: RealRobot | None = None
        if reality is not None:
            params = draw_reality(reality, trial_seed, robot.joint_names, massive_links(self.model),
                                  sim.floor_friction)
            self.reality = RealRobot(params, self.model, self.index.dof_adr, self.control_period,
                                     float(self.model.opt.timestep))
            yaw_deg = float(yaw_deg) + self.reality.initial_yaw_deg
        x, y = position
        self.start = StartPose(float(yaw_deg), float(x), float(y))
        self.data = mujoco.MjData(self.model)
        self.pushes: list[PushSpec] = []
        self._push_body = {}
        self._foot_body_set = set(self.index.foot_bodies)
        self._foot_bodies = np.array(self.index.foot_bodies)
        # geom pair (a, b) as a·ngeom + b -> whether it is the floor against a robot geom that is not a foot's
        ngeom, floor = self.model.ngeom, self.index.floor_geom
        is_foot_body = np.zeros(self.model.nbody, dtype=bool)
        is_foot_body[list(self.index.foot_bodies)] = True
        not_foot = ~is_foot_body[self.model.geom_bodyid]
        not_foot[floor] = False
        self._non_foot_floor_pair = np.zeros((ngeom, ngeom), dtype=bool)
        self._non_foot_floor_pair[floor, :] = self._non_foot_floor_pair[:, floor] = not_foot
        self._non_foot_floor_pair = self._non_foot_floor_pair.ravel()
        self._sole_centres = np.array([foot.sole_offset + np.array([*sole_centre(foot), 0.0]) for foot in robot.feet])
        adr, names = self.index.sensor_adr, robot.joint_names
        self._q_adr = np.array([adr[f"{n}_pos"] for n in names])
        self._dq_adr = np.array([adr[f"{n}_vel"] for n in names])
        self._tau_adr = np.array([adr[f"{n}_tau"] for n in names])
        self.reset()

    # --- set-up --------------------------------------------------------------------------------
    def reset(self, q_joints: np.ndarray | None = None) -> None:
        """Standing posture, soles on the floor, at rest, at the start pose; commands hold that posture."""
        mujoco.mj_resetData(self.model, self.data)
        self._steps = 0             # physics steps since reset: keys the per-step caches below
        self._subtree_step = -1
        self._contact_step = -1
        self._contact_rows: tuple[np.ndarray, np.ndarray] = (np.zeros(0, dtype=int), np.zeros(0, dtype=int))
        q = standing_configuration(self.robot)
        if q_joints is not None:
            q[7:] = q_joints
        self.data.qpos[0:3] = q[0:3]
        self.data.qpos[3:7] = [q[6], q[3], q[4], q[5]]  # pinocchio (x,y,z,w) -> MuJoCo (w,x,y,z)
        self.data.qpos[self.index.qpos_adr] = q[7:]
        self._place_base()
        mujoco.mj_forward(self.model, self.data)
        n = self.robot.n_joints
        if self.reality is not None:
            self.reality.reset()
        self._write(JointCommand(q[7:].copy(), np.zeros(n), np.zeros(n), self.robot.kp, self.robot.kd))
        self.nominal_pelvis_height = float(q[2])

    @property
    def reality_params(self) -> RealityParams | None:
        """The drawn parameters of this trial's reality (None without one)."""
        return None if self.reality is None else self.reality.params

    def _place_base(self) -> None:
        """Turn the free joint's base pose about world z by the start yaw and move it by the start position
        (the whole robot turns and moves rigidly: the soles stay flat on the floor). At the zero pose nothing
        is touched, so the configuration is the one at the origin bit for bit."""
        start, qpos = self.start, self.data.qpos
        if start.rotated:
            turned = np.zeros(4)
            mujoco.mju_mulQuat(turned, start.quaternion(), qpos[3:7].copy())
            qpos[3:7] = turned
            qpos[0:2] = start.rotation() @ qpos[0:2]
        if start.moved:
            qpos[0] += start.x
            qpos[1] += start.y

    def add_push(self, push: PushSpec) -> None:
        """Apply `push` (its force is in the world frame) while it lasts."""
        self._push_body[push.body] = self.model.body(push.body).id
        self.pushes.append(push)

    # --- the loop ------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time)

    def read_state(self) -> RobotState:
        """What the real robot reports: IMU, joint encoders and torques, ankle F/T when it has them."""
        s, adr = self.data.sensordata, self.index.sensor_adr
        names = self.robot.joint_names
        q, dq, tau = s[self._q_adr], s[self._dq_adr], s[self._tau_adr]
        wrenches = None
        if self.has_ft:
            wrenches = np.zeros((2, 6))
            for i, foot in enumerate(self.robot.feet):
                # MuJoCo reports the force the child exerts on the parent in the site frame: the
                # ground reaction on the foot (plus the foot's own weight) has the opposite sign.
                wrenches[i, :3] = -s[adr[f"{foot.name}_force"]: adr[f"{foot.name}_force"] + 3]
                wrenches[i, 3:] = -s[adr[f"{foot.name}_torque"]: adr[f"{foot.name}_torque"] + 3]
        gyro = s[adr["imu_gyro"]: adr["imu_gyro"] + 3].copy()
        acc = s[adr["imu_acc"]: adr["imu_acc"] + 3].copy()
        nz = self.noise
        if nz.any():
            n = len(names)
            q = q + self.rng.normal(0.0, nz.joint_position, n)
            dq = dq + self.rng.normal(0.0, nz.joint_velocity, n)
            tau = tau + self.rng.normal(0.0, nz.joint_torque, n)
            gyro = gyro + self.rng.normal(0.0, nz.gyro, 3)
            acc = acc + self.rng.normal(0.0, nz.accelerometer, 3)
            if wrenches is not None:
                wrenches = wrenches + self.rng.normal(0.0, nz.force_torque, wrenches.shape)
        state = RobotState(
            t=self.time, q=q, dq=dq, tau=tau,
            imu_quat=s[adr["imu_quat"]: adr["imu_quat"] + 4].copy(),
            imu_gyro=gyro, imu_acc=acc, foot_wrenches=wrenches,
        )
        if self.reality is not None:
            state = self.reality.deliver(self.reality.measure(state))
        return state

    def apply(self, command: JointCommand) -> None:
        """Hand the command to the drives: the world's actuators hold it (see `wbc_push.sim.world`) until
        the next one, with ctrl = tau + kp q* + kd dq* and bias gains −kp, −kd. With a reality whose command
        link has latency it is sent on it, and reaches the drives when it is due (`step`)."""
        if self.reality is not None and self.reality.commands.active:
            self.reality.commands.send(command, self._steps, self.reality.rng)
            return
        self._write(command)

    def _write(self, command: JointCommand) -> None:
        """Write a command into the drives now."""
        if self.reality is not None and self.reality.drives_active:
            self.reality.write(self.model, self.data, command)
            return
        self.model.actuator_biasprm[:, 1] = -command.kp
        self.model.actuator_biasprm[:, 2] = -command.kd
        self.data.ctrl[:] = command.tau + command.kp * command.q + command.kd * command.dq

    def step(self) -> None:
        """Advance one control period under the last command; the motor law runs every physics step (the
        world's actuators, see `wbc_push.sim.world`), so between pushes MuJoCo takes the substeps alone."""
        m, d = self.model, self.data
        end = d.time + self.control_period
        link = self.reality.commands if self.reality is not None and self.reality.commands.active else None
        if link is None and not any(push.start < end and d.time < push.start + push.duration
                                    for push in self.pushes):
            mujoco.mj_step(m, d, self.substeps)
            self._steps += self.substeps
            return
        for _ in range(self.substeps):
            if link is not None and (command := link.due(self._steps)) is not None:
                self._write(command)
            d.xfrc_applied[:] = 0.0
            for push in self.pushes:
                if push.active(d.time):
                    body = self._push_body[push.body]
                    point = d.xpos[body] + d.xmat[body].reshape(3, 3) @ push.point
                    d.xfrc_applied[body, :3] += push.force
                    d.xfrc_applied[body, 3:] += np.cross(point - d.xipos[body], push.force)
            mujoco.mj_step(m, d)
            self._steps += 1
        d.xfrc_applied[:] = 0.0

    # --- truth (evaluation only) ---------------------------------------------------------------
    def true_com(self) -> np.ndarray:
        return self.data.subtree_com[self.index.base_body].copy()

    def _subtree_velocities(self) -> None:
        if self._subtree_step != self._steps:
            mujoco.mj_subtreeVel(self.model, self.data)
            self._subtree_step = self._steps

    def true_com_velocity(self) -> np.ndarray:
        self._subtree_velocities()
        return self.data.subtree_linvel[self.index.base_body].copy()

    def true_angular_momentum(self) -> np.ndarray:
        """Angular momentum of the whole robot about its COG (world frame)."""
        self._subtree_velocities()
        return self.data.subtree_angmom[self.index.base_body].copy()

    def pelvis_position(self) -> np.ndarray:
        return self.data.xpos[self.index.base_body].copy()

    def foot_positions(self) -> np.ndarray:
        """Sole centres of the feet in robot-file order, world (n_feet, 3)."""
        bodies = self._foot_bodies
        rotations = self.data.xmat[bodies].reshape(-1, 3, 3)
        return self.data.xpos[bodies] + np.matmul(rotations, self._sole_centres[:, :, None])[:, :, 0]

    def pelvis_roll_pitch(self) -> tuple[float, float]:
        w, x, y, z = self.data.xquat[self.index.base_body].tolist()
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(min(max(2 * (w * y - z * x), -1.0), 1.0))
        return roll, pitch

    def _floor_contact_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """Indices of the floor contacts and, for each, the robot geom touching the floor."""
        if self._contact_step == self._steps:
            return self._contact_rows
        d = self.data
        if d.ncon == 0:
            rows, other = np.zeros(0, dtype=int), np.zeros(0, dtype=int)
        else:
            geoms = d.contact.geom
            floor = self.index.floor_geom
            rows = np.flatnonzero((geoms[:, 0] == floor) | (geoms[:, 1] == floor))
            other = np.where(geoms[rows, 0] == floor, geoms[rows, 1], geoms[rows, 0])
        self._contact_rows, self._contact_step = (rows, other), self._steps
        return rows, other

    def non_foot_on_floor(self) -> bool:
        """Whether any robot body but the feet touches the floor."""
        d = self.data
        if d.ncon == 0:
            return False
        geoms = d.contact.geom
        return bool(self._non_foot_floor_pair[geoms[:, 0] * self.model.ngeom + geoms[:, 1]].any())

    def floor_contacts(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """Contact points and world forces between floor and robot; and whether a non-foot body touches."""
        m, d = self.model, self.data
        rows, _ = self._floor_contact_rows()
        other = self.non_foot_on_floor()
        wrenches = np.zeros((rows.size, 6))
        for k, i in enumerate(rows.tolist()):
            mujoco.mj_contactForce(m, d, i, wrenches[k])   # in the contact frame: normal first
        # contact frame rows are its axes in the world: world force = frameᵀ f; MuJoCo's force acts on the
        # contact's second geom, so it flips where the floor is not the first
        frames = d.contact.frame[rows].reshape(-1, 3, 3)
        forces = np.matmul(frames.transpose(0, 2, 1), wrenches[:, :3, None])[:, :, 0]
        forces[d.contact.geom[rows, 0] != self.index.floor_geom] *= -1.0
        return d.contact.pos[rows].copy(), forces, other

    def feet_on_floor(self) -> set[int]:
        """Foot bodies in contact with the floor."""
        _, robot_geoms = self._floor_contact_rows()
        bodies = self.model.geom_bodyid[robot_geoms]
        return {int(b) for b in bodies if int(b) in self._foot_body_set}

    def true_zmp(self) -> np.ndarray:
        """Centre of pressure of all floor contacts (the ZMP on flat ground); NaN in flight."""
        points, forces, _ = self.floor_contacts()
        fz = forces[:, 2].sum() if len(forces) else 0.0
        if fz < 1e-6:
            return np.full(2, np.nan)
        return (points[:, :2] * forces[:, 2:3]).sum(axis=0) / fz

    def fallen(self, trial: TrialConfig) -> bool:
        """DESIGN's fall test: pelvis low, torso tilted past the limits, or a non-foot body on the floor."""
        if self.pelvis_position()[2] < trial.fall_height_fraction * self.nominal_pelvis_height:
            return True
        roll, pitch = self.pelvis_roll_pitch()
        if abs(roll) > trial.fall_max_roll or abs(pitch) > trial.fall_max_pitch:
            return True
        return self.non_foot_on_floor()
