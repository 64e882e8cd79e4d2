"""Trial metrics computed from a per-tick log (simulator truth beside the controller's estimates).

These are evaluation quantities: they read ground truth and never feed the controller. A trial's log is in
the start heading frame (`wbc_push.sim.trial.TrialLog`), so directions here are relative to the robot's
initial heading.
"""

from __future__ import annotations

import math

import numpy as np

from wbc_push.sim.pose import StartPose


def _rms(error: np.ndarray) -> float | None:
    norms = np.linalg.norm(error, axis=1)
    norms = norms[np.isfinite(norms)]
    return float(np.sqrt(np.mean(norms**2))) if norms.size else None


def estimator_rms(log: dict[str, np.ndarray]) -> dict[str, float | None]:
    """RMS of the horizontal COG position and velocity and of the ZMP, estimate against truth."""
    return {
        "com_rms_m": _rms(log["com_est"][:, :2] - log["com_true"][:, :2]),
        "comd_rms_mps": _rms(log["com_vel_est"][:, :2] - log["com_vel_true"][:, :2]),
        "zmp_rms_m": _rms(log["zmp_est"] - log["zmp_true"]),
    }


def detection(log: dict[str, np.ndarray], push_start: float) -> dict[str, object]:
    """First push detection at or after the push start: latency and the direction estimated then."""
    t, pushed = log["t"], log["pushed"].astype(bool)
    hits = np.flatnonzero(pushed & (t >= push_start - 1e-9))
    if hits.size == 0:
        return {"detected": False, "latency_s": None, "direction_deg": None}
    i = int(hits[0])
    direction = float(log["push_direction_deg"][i])
    return {"detected": True, "latency_s": float(t[i] - push_start),
            "direction_deg": direction if math.isfinite(direction) else None}


def false_detections(log: dict[str, np.ndarray]) -> int:
    """Rising edges of the push flag (for quiet trials: every one is a false alarm)."""
    pushed = log["pushed"].astype(int)
    return int(np.sum(np.diff(pushed, prepend=0) > 0))


def angular_momentum_decay(log: dict[str, np.ndarray], push_start: float, push_end: float) -> float | None:
    """Time from the push's end until |L| about the COG stays below 10 % of its peak since the push began."""
    t = log["t"]
    magnitude = np.linalg.norm(log["am_true"], axis=1)
    window = t >= push_start - 1e-9
    if not np.any(window):
        return None
    peak = float(np.max(magnitude[window]))
    if peak <= 0:
        return 0.0
    above = np.flatnonzero(window & (magnitude >= 0.1 * peak))
    return max(0.0, float(t[above[-1]] - push_end)) if above.size else 0.0


def zmp_peak_to_peak(log: dict[str, np.ndarray], push_end: float, direction_deg: float) -> float | None:
    """Peak-to-peak excursion of the true ZMP along the push direction, after the push ends."""
    after = log["t"] >= push_end - 1e-9
    u = np.array([math.cos(math.radians(direction_deg)), math.sin(math.radians(direction_deg))])
    along = log["zmp_true"][after] @ u
    along = along[np.isfinite(along)]
    return float(along.max() - along.min()) if along.size else None


def travel(start: np.ndarray, end: np.ndarray, yaw_deg: float = 0.0) -> dict[str, float]:
    """Where a point (the pelvis) went from `start` to `end` (world), for a robot that started at heading
    `yaw_deg`: `distance_m` along that heading (forward positive) and `travel_heading_deg`, the direction of
    the displacement relative to it (0 = straight ahead, positive toward the robot's initial left)."""
    moved = StartPose(yaw_deg).to_heading_vectors(np.asarray(end, dtype=float)[:2] - np.asarray(start, dtype=float)[:2])
    return {"distance_m": float(moved[0]), "travel_heading_deg": math.degrees(math.atan2(moved[1], moved[0]))}
