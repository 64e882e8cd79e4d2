"""CMP criterion and push detection, paper §II.B-C, eqs. (5), (6) and (8), for both horizontal axes.

Per horizontal axis k ∈ {x, y}, with F_hor,k the ground reaction force along k and F_ver the vertical one:

    (5)  k_CMP = k_COG − (F_hor,k / F_ver) z_COG = k_ZMP − T_COG,k / F_ver
    (6)  T_COG,k = F_ver (k_ZMP − k_COG) + F_hor,k z_COG

T_COG,k is the paper's planar moment of the ground reaction about the COG in the vertical plane through
axis k. In world components the moment about the COG is (T_COG,y, −T_COG,x, ·): T_COG,x is minus the moment
about +y (pitch), T_COG,y the moment about +x (roll).

The horizontal force fed to (5) and (6) is m ẍ_COG from the measured acceleration, so it holds the push:
without one, the LIPM gives m ẍ = F_ver (x_COG − x_ZMP) / z_COG and the CMP sits on the ZMP; a push
F_ext adds m ẍ = ... + F_ext and moves the CMP by −F_ext z_COG / F_ver.

Sign (checked in tests/test_cmp.py): a push toward +x puts the CMP behind the ZMP, x_CMP − x_ZMP < 0;
the push direction estimate is the angle of ZMP − CMP. The paper's classes follow: a push toward +x comes
from behind (a "back" push, answered by a longer step), a push toward −x from the front (a "front" push,
answered by stopping).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wbc_push.estimation import EstimatedState
from wbc_push.physics import GRAVITY, low_pass_alpha
from wbc_push.taskfile import PushMonitorConfig

if TYPE_CHECKING:
    from wbc_push.wbc.qp import PlannedReading


def cmp_position(com: np.ndarray, grf: Sequence[float] | np.ndarray) -> np.ndarray:
    """Eq. (5), first form: CMP (x, y) from the COG (x, y, z) and the total ground reaction force (in floats:
    every tick runs it twice)."""
    cx, cy, cz = com.tolist()
    fx, fy, fz = (float(f) for f in grf)
    return np.array([cx - fx / fz * cz, cy - fy / fz * cz])


def cog_moment(com: np.ndarray, zmp: np.ndarray, grf: np.ndarray) -> np.ndarray:
    """Eq. (6): T_COG per horizontal axis (x, y) from the COG, the ZMP and the ground reaction force."""
    return grf[2] * (zmp - com[:2]) + grf[:2] * com[2]


def expected_separation(com: np.ndarray, mass: float, planned: PlannedReading) -> np.ndarray:
    """The CMP − ZMP that push sensing would measure if the robot moved as planned with no push: eq. (5) with the
    horizontal force m a_IMU from the plan's IMU acceleration (what the measured CMP uses), the plan's vertical
    force and its ZMP. A swinging leg moves the COG against the pelvis and changes the angular momentum, so
    while walking this is not zero: (5) reads the pelvis acceleration, and CMP − ZMP = L̇_xy / F_z besides."""
    ax, ay, _ = planned.imu_acceleration.tolist()
    return cmp_position(com, (mass * ax, mass * ay, planned.force[2])) - planned.zmp


def cmp_from_moment(zmp: np.ndarray, moment: np.ndarray, vertical_force: float) -> np.ndarray:
    """Eq. (5), second form: CMP = ZMP − T_COG / F_ver."""
    return zmp - moment / vertical_force


class PushClass(enum.Enum):
    NONE = "none"
    FRONT = "front"      # pushed from the front: toward −x (backward)
    BACK = "back"        # pushed from behind: toward +x (forward)
    SIDE = "side"        # mostly lateral


@dataclass(frozen=True)
class PushState:
    pushed: bool
    direction_deg: float | None     # angle of ZMP − CMP in the ground plane, from the heading (0° = forward)
    push_class: PushClass
    separation_m: float             # ‖CMP − ZMP‖
    since_s: float | None           # time the current push was declared


def classify(direction_deg: float, side_within_deg: float = 45.0) -> PushClass:
    """Front/back as in the paper (sign of x_CMP − x_ZMP: negative = back push), side when the direction
    (in the heading frame, 0° = forward) is within `side_within_deg` of ±90°."""
    c = math.cos(math.radians(direction_deg))
    if abs(c) < math.cos(math.radians(90.0 - side_within_deg)):
        return PushClass.SIDE
    return PushClass.BACK if c > 0 else PushClass.FRONT


class PushMonitor:
    """Eq. (8): pushed while ‖CMP − ZMP‖ ≥ threshold, with hysteresis and a minimum duration.

    The push is declared once the separation has stayed above `threshold` for `min_duration` s, and
    released once it has stayed below `release_threshold` for `min_duration` s. Its direction (the angle of
    ZMP − CMP) is the one at its largest separation so far: the rebound after a push ends points the other
    way, more weakly, and does not relabel it.
    """

    def __init__(self, threshold: float, release_threshold: float, min_duration: float,
                 side_within_deg: float = 45.0) -> None:
        if not 0.0 < release_threshold < threshold:
            raise ValueError(f"push monitor needs 0 < release < threshold, got {release_threshold}, {threshold}")
        self.threshold, self.release_threshold, self.min_duration = threshold, release_threshold, min_duration
        self.side_within_deg = side_within_deg
        self.reset()

    def reset(self) -> None:
        self.pushed = False
        self._candidate_since: float | None = None
        self._since: float | None = None
        self._direction: float | None = None
        self._peak = 0.0              # the largest separation of the push held now: its direction is the push's
        self.detections = 0

    def set_thresholds(self, threshold: float, release_threshold: float) -> None:
        if not 0.0 < release_threshold < threshold:
            raise ValueError(f"push monitor needs 0 < release < threshold, got {release_threshold}, {threshold}")
        self.threshold, self.release_threshold = threshold, release_threshold

    def idle(self) -> PushState:
        """The state reported while the monitor is not yet looking (estimator warm-up)."""
        return PushState(False, None, PushClass.NONE, 0.0, None)

    def update(self, t: float, cmp: np.ndarray, zmp: np.ndarray, heading_deg: float = 0.0,
               expected: np.ndarray | None = None) -> PushState:
        """`heading_deg`: the heading's yaw; the push direction is reported relative to it (0° = forward).
        `expected`: the part of CMP − ZMP the robot's own motion makes. A push is declared on CMP − ZMP less
        it, and held until CMP − ZMP with and without it are both below the release threshold: the robot's
        answer to a push (ankles, hips, a step) keeps CMP − ZMP apart after the push itself has ended."""
        delta = cmp - zmp if expected is None else cmp - zmp - expected
        separation = float(math.hypot(delta[0], delta[1]))
        if not math.isfinite(separation):
            separation = 0.0
        held = separation if expected is None else max(separation, float(math.hypot(*(cmp - zmp))))
        if not math.isfinite(held):
            held = 0.0
        crossing = held < self.release_threshold if self.pushed else separation >= self.threshold
        if crossing:
            if self._candidate_since is None:
                self._candidate_since = t
            if t - self._candidate_since >= self.min_duration - 1e-9:
                self.pushed = not self.pushed
                self._candidate_since = None
                if self.pushed:
                    self.detections += 1
                    self._since, self._peak = t, 0.0
                else:
                    self._since, self._direction = None, None
        else:
            self._candidate_since = None
        if self.pushed and separation >= max(self.release_threshold, self._peak):
            self._peak = separation
            direction = math.degrees(math.atan2(-delta[1], -delta[0])) - heading_deg
            self._direction = direction - 360.0 if direction > 180.0 else direction + 360.0 if direction <= -180.0 \
                else direction
        direction = self._direction if self.pushed else None
        push_class = classify(direction, self.side_within_deg) if direction is not None else PushClass.NONE
        return PushState(self.pushed, direction, push_class, separation, self._since)


@dataclass(frozen=True)
class PushSensingOutput:
    """CMP (5), the moment about the COG (6) and the push state (8) of one tick."""

    cmp: np.ndarray                 # (x, y)
    cog_moment: np.ndarray          # T_COG per axis (x, y)
    push: PushState
    in_flight: bool                 # no ground reaction: no CMP, no moment
    expected_separation: np.ndarray  # the motion's own CMP − ZMP the monitor discounts (zeros when it does not)


class PushSensing:
    """The push-sensing stage: eqs. (5), (6), (8) from the estimate.

    The horizontal force on the COG is m ẍ from its measured acceleration, so that it holds what a push adds
    to the ground reaction; the vertical one is the measured ground reaction. With a vertical force below
    `flight_force_fraction_of_weight` of the robot's weight there is no CMP and no moment (flight). While
    walking the monitor uses its walking thresholds (the pelvis IMU sways apart from the COG).

    Eq. (8) is tested on CMP − ZMP less the motion's own (`expected_separation` of the last tick's plan,
    low-passed like the IMU's acceleration, `acceleration_cutoff_hz`) when `[push_monitor] expected_motion`
    says so: "walking" while a walking pattern plays, "always", or "none". The CMP and the moment (6) that
    the regulator takes are the paper's, unchanged."""

    def __init__(self, total_mass: float, config: PushMonitorConfig, acceleration_cutoff_hz: float,
                 period: float) -> None:
        self.mass, self.config = total_mass, config
        self.min_vertical_force = config.flight_force_fraction * total_mass * GRAVITY
        self.monitor = PushMonitor(config.threshold, config.release_threshold, config.min_duration,
                                   config.side_within_deg)
        self.period, self._alpha = period, low_pass_alpha(acceleration_cutoff_hz, period)
        self.reset()

    def reset(self) -> None:
        self.monitor.reset()
        self._expected: tuple[float, float] | None = None   # the low-passed expected separation ...
        self._last_t: float | None = None           # ... at this sample's time

    def update(self, est: EstimatedState, walking: bool, planned: PlannedReading | None = None) -> PushSensingOutput:
        """`walking`: a walking pattern plays (the last tick's locomotion said so); `planned`: the last tick's
        `WbcSolution.expected` (None: nothing planned; the expectation decays)."""
        com, zmp = est.com, est.zmp
        force = np.array([self.mass * est.com_acceleration[0], self.mass * est.com_acceleration[1], est.grf[2]])
        in_flight = not force[2] > self.min_vertical_force
        if in_flight:
            cmp, moment = zmp.copy(), np.zeros(2)
        else:
            cmp, moment = cmp_position(com, force), cog_moment(com, zmp, force)
        c = self.config
        if walking:
            self.monitor.set_thresholds(c.walking_threshold, c.walking_release_threshold)
        else:
            self.monitor.set_thresholds(c.threshold, c.release_threshold)
        expected = self._expected_separation(est, planned)
        if c.expected_motion == "none" or (c.expected_motion == "walking" and not walking) or in_flight:
            expected = np.zeros(2)
        heading_deg = math.degrees(math.atan2(est.heading[1, 0], est.heading[0, 0]))
        push = self.monitor.update(est.t, cmp, zmp, heading_deg, expected) if est.settled else self.monitor.idle()
        return PushSensingOutput(cmp, moment, push, in_flight, expected)

    def _expected_separation(self, est: EstimatedState, planned: PlannedReading | None) -> np.ndarray:
        """The motion's own CMP − ZMP, low-passed (stepping the control periods since the last sample); tracked
        on every tick so that it has settled when it is used."""
        periods = 1 if self._last_t is None else max(1, round((est.t - self._last_t) / self.period))
        self._last_t = est.t
        if planned is None or not planned.force[2] > self.min_vertical_force:
            rx = ry = 0.0
        else:
            rx, ry = expected_separation(est.com, self.mass, planned).tolist()
        if self._expected is None:
            self._expected = (rx, ry)
        else:
            alpha = self._alpha if periods == 1 else 1.0 - (1.0 - self._alpha) ** periods
            ex, ey = self._expected
            self._expected = (ex + alpha * (rx - ex), ey + alpha * (ry - ey))
        return np.array(self._expected)
