"""The controller variants the evaluation compares (the paper's ablations), and the joint-PD baseline.

`full`: the whole controller; `no-regulator`: without the angular-momentum regulator; `no-stepping`: without
capture steps; `pd`: hold the nominal posture with the robot file's joint PD only.
"""

from __future__ import annotations

import numpy as np

from wbc_push.command import clip_command
from wbc_push.controller import ControllerStats, PushRecoveryController, TickInfo
from wbc_push.robot import RobotSpec
from wbc_push.taskfile import ControllerConfig
from wbc_push.types import JointCommand, RobotState

VARIANTS = ("full", "no-regulator", "no-stepping", "pd")
# variant -> the variant it computes exactly as until its difference first acts: the regulator acts only after
# a detected push, so until then a no-regulator controller computes what the full one does, tick for tick
SAME_UNTIL_DIFFERENT = {"no-regulator": "full"}


class JointPDController:
    """Baseline: hold the nominal posture with the robot file's joint PD only (it reads no sensor)."""

    def __init__(self, robot: RobotSpec) -> None:
        self.robot = robot
        self.stats = ControllerStats()
        self.last_info: TickInfo | None = None

    def reset(self) -> None:
        self.stats = ControllerStats()

    def step(self, state: RobotState) -> JointCommand:
        self.stats.ticks += 1
        n = self.robot.n_joints
        return clip_command(self.robot, self.robot.q_standing, np.zeros(n), np.zeros(n), safe=False)


Controller = PushRecoveryController | JointPDController


def can_walk(variant: str) -> bool:
    """Whether `variant` walks (`walk(n)`): every one but the PD baseline, which only holds a posture."""
    return variant in VARIANTS and variant != "pd"


def make_controller(variant: str, robot: RobotSpec, config: ControllerConfig,
                    control_period: float | None = None) -> Controller:
    if variant == "full":
        return PushRecoveryController(robot, config, control_period)
    if variant == "no-regulator":
        return PushRecoveryController(robot, config, control_period, regulator=False)
    if variant == "no-stepping":
        return PushRecoveryController(robot, config, control_period, stepping=False)
    if variant == "pd":
        return JointPDController(robot)
    raise ValueError(f"unknown controller variant '{variant}'; expected one of {list(VARIANTS)}")


def variant_of(controller: Controller) -> str:
    if isinstance(controller, JointPDController):
        return "pd"
    regulator, stepping = controller.regulator.enabled, controller.locomotion.stepping_enabled
    if not stepping:
        return "no-stepping" if regulator else "no-regulator, no-stepping"
    return "full" if regulator else "no-regulator"


def can_switch(controller: Controller, variant: str) -> bool:
    """Whether `switch_variant(controller, variant)` is allowed now (see `SAME_UNTIL_DIFFERENT`)."""
    current = variant_of(controller)
    if variant == current:
        return True
    return SAME_UNTIL_DIFFERENT.get(variant) == current and controller.regulator.regulated_ticks == 0


def switch_variant(controller: Controller, variant: str) -> None:
    """Run on as `variant`: allowed for a full controller whose regulator has not acted yet, since every tick
    so far computed what a no-regulator controller computes (the envelope finishes such a run as both)."""
    if not can_switch(controller, variant):
        raise ValueError(f"a '{variant_of(controller)}' controller cannot become '{variant}' now; allowed: "
                         f"{SAME_UNTIL_DIFFERENT}, before the regulator acts")
    if variant == "no-regulator":
        controller.regulator.enabled = False
