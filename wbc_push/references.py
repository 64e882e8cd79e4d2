"""What the planners ask of the whole-body QP in one tick: the only input of `WholeBodyQP.solve` besides the
model terms (the TSID split: planners produce references, one formulation assembles the problem).

All vectors are in the world frame; orientations are 3x3 rotation matrices (world from body).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ComReference:
    """COG position, velocity and acceleration targets (3-D)."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    @staticmethod
    def at_rest(position: np.ndarray) -> ComReference:
        """A COG target held still at `position`."""
        return ComReference(np.asarray(position, float).copy(), np.zeros(3), np.zeros(3))


@dataclass(frozen=True)
class SwingReference:
    """The pose of the one sole frame in the air: position, velocity, acceleration (3-D) and orientation."""

    foot: str
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    rotation: np.ndarray


@dataclass(frozen=True)
class MomentumReference:
    """The centroidal angular-momentum task: target L*, its rate L̇*, and the task's weight this tick (0: off)."""

    target: np.ndarray
    rate: np.ndarray
    weight: float

    @staticmethod
    def off() -> MomentumReference:
        return MomentumReference(np.zeros(3), np.zeros(3), 0.0)


@dataclass(frozen=True)
class WholeBodyReferences:
    """Everything the QP's tasks track in one tick.

    `stance`: the feet the QP holds on the ground (the plan's, not the detected contacts). `com_feedback`:
    the COG position and velocity the COG task feeds back (the estimator's). `zmp_rate`: the planned ZMP
    velocity (the Kalman filter's virtual input on the next tick; None standing). `zmp`: the reference ZMP,
    for logs (the walking pattern's, else the COG target's ground point).
    """

    com: ComReference
    com_feedback: tuple[np.ndarray, np.ndarray]
    stance: tuple[str, ...]
    swing: SwingReference | None
    torso: np.ndarray
    pelvis: np.ndarray
    momentum: MomentumReference
    zmp_rate: np.ndarray | None
    zmp: np.ndarray

    def lifted(self, feet: tuple[str, ...]) -> tuple[str, ...]:
        """The feet of `feet` this plan has off the ground."""
        return tuple(f for f in feet if f not in self.stance)
