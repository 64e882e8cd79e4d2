"""The drives as they are, not as modelled: strength, gains at the drive, joint friction, rotor inertia.

Per joint, with s the strength scale and e_p, e_d the drive's gain errors, the motor law the world's affine
actuator evaluates every physics step (`wbc_push.sim.world`) becomes

    τ = clip(s (tau + e_p kp (q* − q) + e_d kd (dq* − dq)), ±s τ_max),

written as gain s on ctrl = tau + e_p kp q* + e_d kd dq* and bias gains −s e_p kp, −s e_d kd. Joint friction
is MuJoCo's `frictionloss` (Coulomb friction up to that torque, N m); the armature is the robot file's times
a scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class Drives:
    strength: np.ndarray      # per joint
    kp_scale: np.ndarray
    kd_scale: np.ndarray

    @property
    def nominal(self) -> bool:
        return bool(np.all(self.strength == 1.0) and np.all(self.kp_scale == 1.0) and np.all(self.kd_scale == 1.0))

    def write_limits(self, model: mujoco.MjModel) -> None:
        """Scale the actuators' gain and force range by the strength (once, on the trial's own model)."""
        model.actuator_gainprm[:, 0] = self.strength
        model.actuator_forcerange[:, :] *= self.strength[:, None]

    def write(self, model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray, dq: np.ndarray, tau: np.ndarray,
              kp: np.ndarray, kd: np.ndarray) -> None:
        """Hand one command (q*, dq*, tau, kp, kd) to the drives as they are."""
        kp_drive, kd_drive = self.kp_scale * kp, self.kd_scale * kd
        model.actuator_biasprm[:, 1] = -self.strength * kp_drive
        model.actuator_biasprm[:, 2] = -self.strength * kd_drive
        data.ctrl[:] = tau + kp_drive * q + kd_drive * dq


def set_joint_friction(model: mujoco.MjModel, dof_adr: np.ndarray, friction: np.ndarray) -> None:
    model.dof_frictionloss[dof_adr] = friction


def scale_armature(model: mujoco.MjModel, dof_adr: np.ndarray, scale: np.ndarray) -> None:
    model.dof_armature[dof_adr] = model.dof_armature[dof_adr] * scale
