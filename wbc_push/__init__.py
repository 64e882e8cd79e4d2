"""wbc_push: a push-recovery whole-body controller for humanoid robots.

Implements Chang, Huang, Hsu, Cheng, "Humanoid Robot Push-Recovery Strategy Based on CMP Criterion and
Angular Momentum Regulation" as tasks of a whole-body inverse-dynamics QP on Pinocchio. The controller side
(this package's top level) never imports the simulator; `wbc_push.sim` is the MuJoCo side.
"""

import os

# Headless by default: MuJoCo picks its GL backend at import; EGL renders on the CPU without a display.
os.environ.setdefault("MUJOCO_GL", "egl")

from wbc_push.controller import PushRecoveryController
from wbc_push.robot import RobotSpec, load_robot
from wbc_push.taskfile import ControllerConfig, load_controller_config
from wbc_push.types import JointCommand, RobotState

__version__ = "0.1.0"
__all__ = ["ControllerConfig", "JointCommand", "PushRecoveryController", "RobotSpec", "RobotState",
           "load_controller_config", "load_robot"]
