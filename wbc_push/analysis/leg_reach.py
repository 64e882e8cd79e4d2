"""How far and how fast a leg can step, from the robot model alone (the robot file's `[balance]` numbers).

Reach. With the hip roll and yaw at zero and the sole kept flat (ankle pitch = −(hip pitch + knee), the three
pitch axes being parallel), the sole's position relative to the hip pitch joint is swept over the hip pitch
and knee ranges; at each hip height H above the sole, the forward and backward extremes whose ankle pitch is
inside its limits give the longest fore-aft distance between two flat soles under one pelvis:
split(H) = x_max(H) − x_min(H). A capture step lowers the COG with the split (`stance_cog_height`), so the
step length is the split at the hip height that step leaves.

Swing time. The swing hip's torque limit τ_max against the leg's inertia about the hip pitch axis I (the
joint-space inertia's diagonal at the standing posture, rotor armature included) bounds the time of a
rest-to-rest swing through Δθ: bang-bang, T = 2 √(Δθ I / τ_max). It is a lower bound (the knee folds and the
foot lifts as well, and the QP tracks a smooth trajectory, not a bang-bang one).

    python -m wbc_push.analysis.leg_reach --robot g1
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from wbc_push.robot import RobotSpec, load_robot, sole_centre


@dataclass(frozen=True)
class Reach:
    hip_height: float      # hip pitch joint above the sole (m)
    forward: float         # sole centre ahead of the hip (m)
    backward: float        # ... behind it (negative)

    @property
    def split(self) -> float:
        return self.forward - self.backward


def _leg_joints(robot: RobotSpec, foot: str) -> tuple[int, int, int]:
    names = robot.joint_names
    side = foot + "_"
    return tuple(names.index(side + j) for j in ("hip_pitch_joint", "knee_joint", "ankle_pitch_joint"))


def sagittal_reach(robot: RobotSpec, hip_heights: list[float], foot: str = "left", samples: int = 400,
                   tolerance: float = 0.003) -> list[Reach]:
    """Fore-aft reach of one flat sole at each hip height (see the module docstring)."""
    model = robot.model
    data = model.createData()
    spec = next(f for f in robot.feet if f.name == foot)
    hip, knee, ankle = _leg_joints(robot, foot)
    hip_id = model.getJointId(robot.joint_names[hip])
    sole_id = model.getFrameId(spec.sole_frame)
    centre = np.array([*sole_centre(spec), 0.0])
    q = pin.neutral(model)
    lo, hi = robot.q_min, robot.q_max
    points = []
    for th in np.linspace(lo[hip], hi[hip], samples):
        for tk in np.linspace(lo[knee], hi[knee], samples // 2):
            ta = -(th + tk)
            if not lo[ankle] <= ta <= hi[ankle]:
                continue
            q[7 + hip], q[7 + knee], q[7 + ankle] = th, tk, ta
            pin.framesForwardKinematics(model, data, q)
            points.append(data.oMf[sole_id].act(centre) - data.oMi[hip_id].translation)
    points = np.array(points)
    result = []
    for h in hip_heights:
        near = points[np.abs(points[:, 2] + h) < tolerance]
        if len(near):
            result.append(Reach(h, float(near[:, 0].max()), float(near[:, 0].min())))
    return result


def min_swing_time(robot: RobotSpec, swing_angle: float, foot: str = "left") -> float:
    """Bang-bang lower bound on a rest-to-rest swing of the hip pitch through `swing_angle` (rad)."""
    model = robot.model
    data = model.createData()
    q = pin.neutral(model)
    q[7:] = robot.q_standing
    inertia = pin.crba(model, data, q)
    hip = _leg_joints(robot, foot)[0]
    i = 6 + hip
    return 2.0 * math.sqrt(swing_angle * float(inertia[i, i]) / float(robot.tau_max[hip]))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot", default="g1")
    args = parser.parse_args(argv)
    robot = load_robot(args.robot)
    heights = [round(h, 3) for h in np.arange(0.66, 0.535, -0.02)]
    print("hip height (m) | forward (m) | backward (m) | split (m) | swing angle (rad) | bang-bang swing (s)")
    print("---|---|---|---|---|---")
    for r in sagittal_reach(robot, heights):
        angle = math.atan2(r.forward, r.hip_height) - math.atan2(r.backward, r.hip_height)
        print(f"{r.hip_height:.3f} | {r.forward:.3f} | {r.backward:.3f} | {r.split:.3f} | {angle:.2f} | "
              f"{min_swing_time(robot, angle):.3f}")


if __name__ == "__main__":
    main()
