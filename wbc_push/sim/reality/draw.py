"""One trial's reality: every parameter of a profile drawn from one trial seed.

The trial seed feeds numpy's `SeedSequence`, whose spawned children are independent streams (`streams`):
child 0 draws the parameters (`draw_reality`, in the fixed order of `PARAMETERS`), child 1 the per-sample
noise, jitter and drops of the running simulation, child 2 the trial's push (`wbc-push trials`). So the same
seed gives the same robot, the same sensor noise and the same push, in any process, in any order of trials.
Each parameter is drawn uniformly from its profile range: x = low + (high − low) u, u ~ U(0, 1), one u per
joint, axis or link as the parameter says; a parameter the profile does not set is neutral and not drawn.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from wbc_push.sim.reality.profile import (
    AXIS,
    JOINT,
    LINK,
    LINK_AXIS,
    PARAMETER_BY_NAME,
    PARAMETERS,
    TRIAL,
    Parameter,
    RealityProfile,
)

AXES = ("x", "y", "z")
PARAMS_STREAM, RUNTIME_STREAM, PUSH_STREAM = 0, 1, 2


def streams(trial_seed: int) -> list[np.random.Generator]:
    """The trial seed's three independent generators: parameters, runtime noise, push."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(int(trial_seed)).spawn(3)]


def _shape(p: Parameter, n_joints: int, n_links: int) -> tuple[int, ...]:
    return {TRIAL: (), JOINT: (n_joints,), AXIS: (3,), LINK: (n_links,), LINK_AXIS: (n_links, 3)}[p.per]


@dataclass(frozen=True)
class RealityParams:
    """Every parameter's value for one trial (arrays for per-joint, per-axis and per-link ones), with the
    names they are listed under (`columns`), the seed they came from and the profile's payload link."""

    trial_seed: int
    profile: str
    values: dict[str, np.ndarray]       # Parameter.name -> value (0-d for per-trial parameters)
    set_by_profile: frozenset[str]      # the parameters the profile set (the others are neutral)
    joint_names: tuple[str, ...]
    link_names: tuple[str, ...]
    payload_body: str

    def value(self, name: str) -> np.ndarray:
        return self.values[name]

    def scalar(self, name: str) -> float:
        return float(self.values[name])

    def neutral(self, name: str) -> bool:
        """Whether `name` leaves the simulation as it is (every entry at its neutral value)."""
        p = PARAMETER_BY_NAME[name]
        return name not in self.set_by_profile or bool(np.all(self.values[name] == p.neutral))

    def any_effect(self) -> bool:
        return any(not self.neutral(p.name) for p in PARAMETERS)

    def columns(self) -> dict[str, float]:
        """Every drawn value under a flat name: `imu.gyro_bias_rps.x`, `actuator.kp_scale.left_knee_joint`,
        `model.link_com_offset_m.pelvis.z`; only the parameters the profile sets (the others are neutral)."""
        out: dict[str, float] = {}
        for p in PARAMETERS:
            if p.name not in self.set_by_profile:
                continue
            v = self.values[p.name]
            if p.per == TRIAL:
                out[p.name] = float(v)
            elif p.per == JOINT:
                out.update({f"{p.name}.{j}": float(x) for j, x in zip(self.joint_names, v, strict=True)})
            elif p.per == AXIS:
                out.update({f"{p.name}.{a}": float(x) for a, x in zip(AXES, v, strict=True)})
            elif p.per == LINK:
                out.update({f"{p.name}.{b}": float(x) for b, x in zip(self.link_names, v, strict=True)})
            else:
                for b, row in zip(self.link_names, v, strict=True):
                    out.update({f"{p.name}.{b}.{a}": float(x) for a, x in zip(AXES, row, strict=True)})
        return out


def draw_reality(profile: RealityProfile, trial_seed: int, joint_names: Sequence[str],
                 link_names: Sequence[str], floor_friction: float) -> RealityParams:
    """Draw every parameter `profile` sets for the trial `trial_seed` (see the module docstring).
    `floor_friction` is the task file's, the neutral value of `model.floor_friction`."""
    rng = streams(trial_seed)[PARAMS_STREAM]
    values: dict[str, np.ndarray] = {}
    for p in PARAMETERS:
        shape = _shape(p, len(joint_names), len(link_names))
        bounds = profile.range_of(p.name)
        if bounds is None:
            neutral = floor_friction if p.name == "model.floor_friction" else p.neutral
            values[p.name] = np.full(shape, float(neutral))
            continue
        low, high = bounds
        values[p.name] = np.asarray(low + (high - low) * rng.random(shape), dtype=float)
        if p.table in profile.switched_off:       # drawn (the later draws stay the same), then neutral
            neutral = floor_friction if p.name == "model.floor_friction" else p.neutral
            values[p.name] = np.full(shape, float(neutral))
    set_by_profile = frozenset(n for n in profile.ranges if n.split(".")[0] not in profile.switched_off)
    return RealityParams(int(trial_seed), profile.name, values, set_by_profile, tuple(joint_names),
                         tuple(link_names), profile.payload_body)
