"""Stepping control, paper §II.C: orbital energy (9), the capture step (10), and where we go further.

Per horizontal axis, with ω = √(g / z0):

    (9)   E_LIP = ½ ẋ² − g / (2 z0) (x − x_sup)²
    (10)  x_new_sup = x + ẋ √(z0 / g)                 (E_LIP = 0 after the step: the COG comes to rest)

(10) is the instantaneous capture point ξ = x + ẋ / ω. A step lands only after the swing time still left,
T_remaining, during which the DCM keeps diverging from the current support point p:

    ξ_td = p + (ξ − p) e^{ω T_remaining}           (the delay-aware target)

Step targets are limited by the robot file's maximum step length and a lateral band that keeps the feet
from crossing (narrower for a long step, whose feet pass each other: it may land in line with the COG);
one step at a time (a second one follows from the state after the first lands).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wbc_push.physics import GRAVITY
from wbc_push.types import lateral_sign, other_foot

if TYPE_CHECKING:
    from wbc_push.taskfile import SteppingConfig


def orbital_energy(x: float, xd: float, x_support: float, cog_height: float, gravity: float = GRAVITY) -> float:
    """Eq. (9): the LIPM's orbital energy about the support point."""
    return 0.5 * xd * xd - gravity / (2.0 * cog_height) * (x - x_support) ** 2


def capture_step(x: np.ndarray | float, xd: np.ndarray | float, cog_height: float,
                 gravity: float = GRAVITY) -> np.ndarray | float:
    """Eq. (10): the support position that brings the orbital energy to zero (the capture point)."""
    return x + xd * math.sqrt(cog_height / gravity)


def delay_aware_target(xi: np.ndarray, support: np.ndarray, omega: float, time_remaining: float) -> np.ndarray:
    """ξ_td = p + (ξ − p) e^{ω T_remaining}: where the capture point will be when the swing foot lands."""
    return support + (xi - support) * math.exp(omega * max(time_remaining, 0.0))


@dataclass(frozen=True)
class StepLimits:
    """Reachable footholds relative to the stance foot, in the stance foot's heading frame.

    The lateral minimum keeps the feet apart where they are side by side: `min_width` up to a fore-aft
    distance |Δx| of `wide_until`, falling linearly to `long_min_width` at `long_from` and beyond (feet that
    far apart along the heading pass each other, and a long step lands under the COG, not beside it).
    """

    max_length: float        # |Δx|
    min_width: float         # lateral distance to the stance foot, toward the swing side (feet side by side)
    max_width: float
    long_min_width: float | None = None   # the lateral minimum for long steps (None: min_width throughout)
    wide_until: float = 0.0
    long_from: float = 0.0

    @classmethod
    def of(cls, max_length: float, stepping: SteppingConfig) -> StepLimits:
        """The limits of a robot file's `max_step_length_m` and a task file's `[stepping]` band."""
        st = stepping
        return cls(max_length, st.min_width, st.max_width, st.long_step_min_width, st.wide_until, st.long_step_from)

    def lateral_minimum(self, dx: float) -> float:
        """The lateral minimum for a foothold |dx| ahead of or behind the stance foot."""
        if self.long_min_width is None or abs(dx) <= self.wide_until:
            return self.min_width
        share = min((abs(dx) - self.wide_until) / max(self.long_from - self.wide_until, 1e-9), 1.0)
        return self.min_width + share * (self.long_min_width - self.min_width)


def limit_step(target: np.ndarray, stance: np.ndarray, swing_side: float, limits: StepLimits,
               heading: np.ndarray | None = None) -> np.ndarray:
    """Clamp a foothold (x, y, world) to the limits, which hold in the heading frame (`heading`: the 2x2
    rotation from it to the world; default the world's axes); `swing_side` is +1 when the swing foot is the
    left one. The lateral band is on the swing side of the stance foot: the legs never cross."""
    delta = target - stance if heading is None else heading.T @ (target - stance)
    dx = float(np.clip(delta[0], -limits.max_length, limits.max_length))
    lateral = float(np.clip(swing_side * delta[1], limits.lateral_minimum(dx), limits.max_width))
    local = np.array([dx, swing_side * lateral])
    return stance + (local if heading is None else heading @ local)


@dataclass(frozen=True)
class CaptureStep:
    """One reactive step: the swing sole frame moves from `start` to `target` (world, 3-D) in `duration`."""

    swing: str
    stance: str
    start_time: float
    duration: float
    start: np.ndarray
    target: np.ndarray
    target_centre: np.ndarray     # sole centre (x, y) at landing
    reason: str
    planned_centre: np.ndarray | None = None   # where the walking pattern had this foot land, if walking
    min_width: float | None = None             # this step's lateral minimum at any fore-aft distance (None: the
                                               # limits' band)
    forward: np.ndarray = dataclasses.field(default_factory=lambda: np.array([1.0, 0.0]))   # the heading (x, y)

    @property
    def extension(self) -> float | None:
        """Landing point minus the pattern's along the heading, for steps that replace a walking swing."""
        if self.planned_centre is None:
            return None
        return float(self.forward @ (self.target_centre - self.planned_centre))

    def progress(self, t: float) -> float:
        return (t - self.start_time) / self.duration


class StepController:
    """Decides capture steps: when the capture point ξ = c + ċ/ω leaves the support (standing), or when a
    push is detected while walking (front: the step shortens and the robot stops; back: it lengthens;
    side: a side step). The landing point is the delay-aware target ξ_td about the stance foot, clamped
    to the step limits."""

    def __init__(self, omega: float, limits: StepLimits, step_time: float,
                 sole_offsets: dict[str, np.ndarray], swing_choice_margin: float = math.inf,
                 side_step_ratio: float = 0.5, heading: np.ndarray | None = None) -> None:
        """`heading`: the 2x2 rotation from the heading frame to the world (default the world's axes); step
        limits, the legs' crossing and the side of a push are judged in it."""
        self.omega, self.limits, self.step_time = omega, limits, step_time
        self.sole_offsets = sole_offsets
        self.swing_choice_margin = swing_choice_margin
        self.side_step_ratio = side_step_ratio
        self.heading = heading

    def _local(self, vector: np.ndarray) -> np.ndarray:
        """A world vector (x, y) in the heading frame."""
        return vector if self.heading is None else self.heading.T @ vector

    def _step_toward(self, xi: np.ndarray, centres: dict[str, np.ndarray], swing: str,
                     duration: float) -> tuple[float, bool]:
        """For a step with `swing`: how far the step limits move the delay-aware target about the other
        foot (0: the step captures the LIPM), and whether reaching it would cross the legs (the target lies
        on the stance foot's other side, inside the lateral minimum: no step of this foot moves toward it)."""
        stance, side = other_foot(swing), lateral_sign(swing)
        target = delay_aware_target(xi, centres[stance], self.omega, duration)
        landing = limit_step(target, centres[stance], side, self.limits, self.heading)
        offset = self._local(target - centres[stance])
        crossing = side * float(offset[1]) < self.limits.lateral_minimum(float(offset[0]))
        return float(np.linalg.norm(target - landing)), crossing

    def crosses(self, xi: np.ndarray, centres: dict[str, np.ndarray], swing: str, duration: float) -> bool:
        """Whether a step of `swing` toward ξ_td would cross the legs (see `_step_toward`)."""
        return self._step_toward(xi, centres, swing, duration)[1]

    def capture_error(self, xi: np.ndarray, centres: dict[str, np.ndarray], swing: str, duration: float) -> float:
        """How far the landing point of a step with `swing` falls short of ξ_td (0: it captures the LIPM)."""
        return self._step_toward(xi, centres, swing, duration)[0]

    def choose_swing(self, xi: np.ndarray, centres: dict[str, np.ndarray], duration: float) -> str:
        """The swing foot for a capture step from double support. A foot whose step toward ξ_td would cross
        the legs is not lifted when the other's would not; between two that both can step toward it, the
        one whose step falls short of ξ_td by more than `swing_choice_margin` less (lifting the foot the COG
        stands over leaves the other far from ξ_td). Otherwise: the foot on the side ξ is heading to (when its
        sideways offset from the feet's middle exceeds `side_step_ratio` times its fore-aft one), or the one
        farther from ξ."""
        steps = {f: self._step_toward(xi, centres, f, duration) for f in ("left", "right")}
        open_feet = [f for f, (_, crossing) in steps.items() if not crossing]
        if len(open_feet) == 1:
            return open_feet[0]
        if len(open_feet) == 2 and abs(steps["left"][0] - steps["right"][0]) > self.swing_choice_margin:
            return min(open_feet, key=lambda f: steps[f][0])
        along, lateral = self._local(xi - 0.5 * (centres["left"] + centres["right"]))
        if abs(lateral) > self.side_step_ratio * abs(along):
            return "left" if lateral > 0 else "right"
        return max(centres, key=lambda f: float(np.linalg.norm(centres[f] - xi)))

    def sole_centres(self, soles: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Sole centres (x, y) of the feet whose sole frames are at `soles` (world)."""
        return {f: soles[f][:2] + self.sole_offsets[f] for f in soles}

    def capture_point(self, com: np.ndarray, com_velocity: np.ndarray) -> np.ndarray:
        return com[:2] + com_velocity[:2] / self.omega

    def needs_step(self, xi: np.ndarray, halfplanes: tuple[np.ndarray, np.ndarray]) -> bool:
        """ξ outside the support polygon given as outward half-planes N p ≤ d (shrunk by the margin)."""
        normals, offsets = halfplanes
        return bool(np.any(normals @ xi > offsets))

    def retarget(self, step: CaptureStep, t: float, com: np.ndarray, com_velocity: np.ndarray,
                 stance_sole: np.ndarray, lateral_only: bool = False) -> CaptureStep:
        """The same step with its landing point recomputed from the state now and the swing time left
        (a push still acting when the step started keeps moving the capture point); `lateral_only` keeps
        the landing point where it was along the heading and moves it only sideways."""
        stance_centre = stance_sole[:2] + self.sole_offsets[step.stance]
        target = delay_aware_target(self.capture_point(com, com_velocity), stance_centre, self.omega,
                                    step.start_time + step.duration - t)
        if lateral_only:
            if self.heading is None:
                target = np.array([step.target_centre[0], target[1]])
            else:
                forward, side = self.heading[:, 0], self.heading[:, 1]
                target = forward * float(forward @ step.target_centre) + side * float(side @ target)
        landing, end = self._landing(target, stance_centre, step.swing, step.min_width)
        return dataclasses.replace(step, target=end, target_centre=landing)

    def _landing(self, target: np.ndarray, stance_centre: np.ndarray, swing: str,
                 min_width: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Landing sole centre (x, y): the target (x, y) clamped to the limits (with `min_width` as the
        lateral minimum throughout, if given); and the swing sole frame's end point (x, y, 0) that puts the
        centre there."""
        limits = self.limits if min_width is None else dataclasses.replace(self.limits, min_width=min_width,
                                                                           long_min_width=None)
        landing = limit_step(target, stance_centre, lateral_sign(swing), limits, self.heading)
        offset = self.sole_offsets[swing]
        return landing, np.array([landing[0] - offset[0], landing[1] - offset[1], 0.0])

    def plan(self, t: float, com: np.ndarray, com_velocity: np.ndarray, soles: dict[str, np.ndarray],
             swing: str | None = None, reason: str = "capture point outside the support",
             planned_centre: np.ndarray | None = None, duration: float | None = None,
             min_width: float | None = None) -> CaptureStep:
        """A capture step now; `swing` forces the swing foot (a foot already in the air), else the foot
        whose step captures ξ_td best (see `choose_swing`). `duration`: the swing time (default the
        configured step time; a swing already under way keeps what it has left). `min_width`: the step's
        lateral minimum from the stance foot at any fore-aft distance (default: the limits' band)."""
        xi = self.capture_point(com, com_velocity)
        centres = self.sole_centres(soles)
        duration = self.step_time if duration is None else duration
        if swing is None:
            swing = self.choose_swing(xi, centres, duration)
        stance = other_foot(swing)
        landing, end = self._landing(delay_aware_target(xi, centres[stance], self.omega, duration), centres[stance],
                                     swing, min_width)
        return CaptureStep(swing, stance, t, duration, soles[swing].copy(), end, landing, reason,
                           None if planned_centre is None else np.asarray(planned_centre, float)[:2].copy(),
                           min_width, np.array([1.0, 0.0]) if self.heading is None else self.heading[:, 0].copy())
