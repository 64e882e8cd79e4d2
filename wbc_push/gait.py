"""Walking patterns from footsteps: a DCM/LIPM COG trajectory whose ZMP stays in the support polygon, and
smooth swing-foot trajectories (paper §II.C's walking pattern generator).

The ZMP reference sits at the stance sole's centre during single support and moves linearly from one
sole to the next during double support. With ω = √(g/z0), the divergent component of motion ξ = c + ċ/ω
obeys ξ̇ = ω (ξ − p); it is integrated backwards from rest at the last ZMP (exact per sample for a ZMP
held over the sample), and the COG follows forwards, ċ = ω (ξ − c). Then c̈ = ω² (c − p): the LIPM holds.

Swing feet move with a quintic blend horizontally (zero velocity and acceleration at lift-off and
touch-down) and a 64 τ³ (1 − τ)³ bump vertically (peak `swing_height` at mid-swing, zero velocity at both
ends).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from wbc_push.physics import GRAVITY
from wbc_push.types import other_foot


@dataclass(frozen=True)
class GaitParameters:
    step_length: float
    step_width: float          # lateral distance between the feet's sole centres
    single_support: float      # s
    double_support: float      # s
    swing_height: float        # m
    cog_height: float          # z0 of the LIPM


@dataclass(frozen=True)
class Footstep:
    side: str                  # "left" or "right": the foot that lands here
    position: np.ndarray       # sole centre (x, y), world


@dataclass(frozen=True)
class Phase:
    """One interval of the pattern: double support (both feet) or single support with one swing foot."""

    start: float
    duration: float
    stance: tuple[str, ...]
    swing: str | None = None
    swing_from: np.ndarray | None = None
    swing_to: np.ndarray | None = None


@dataclass(frozen=True)
class WalkingPattern:
    period: float
    times: np.ndarray          # (N,)
    zmp: np.ndarray            # (N, 2)
    zmp_rate: np.ndarray       # (N, 2)
    com: np.ndarray            # (N, 2)
    com_velocity: np.ndarray   # (N, 2)
    com_acceleration: np.ndarray
    phases: tuple[Phase, ...]
    footsteps: tuple[Footstep, ...]

    def __post_init__(self) -> None:
        # `GaitPlayer.reference` hands out rows of these arrays themselves
        for samples in (self.times, self.zmp, self.zmp_rate, self.com, self.com_velocity, self.com_acceleration):
            samples.flags.writeable = False

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def index(self, t: float) -> int:
        return int(min(max(round(t / self.period), 0), len(self.times) - 1))

    def phase_at(self, t: float) -> Phase:
        for phase in self.phases:
            if t < phase.start + phase.duration - 1e-12:
                return phase
        return self.phases[-1]


def stride_phase(support: str, swing_fraction: float, single_support: float, double_support: float) -> float:
    """The stride phase (the trials' `phase`: 0 = the start of the left single support, a stride being two
    steps, 2 (T_ss + T_ds)) at `swing_fraction` of the single support on the `support` foot: the left one
    starts at 0, the right one a step later, at (T_ss + T_ds) / stride."""
    if support not in ("left", "right"):
        raise ValueError(f"support foot must be 'left' or 'right', got {support!r}")
    if not 0.0 <= swing_fraction < 1.0:
        raise ValueError(f"swing fraction must be in [0, 1), got {swing_fraction}")
    step = single_support + double_support
    return ((0.0 if support == "left" else step) + swing_fraction * single_support) / (2.0 * step)


def support_of_stride_phase(phase: float, single_support: float, double_support: float
                            ) -> tuple[str, float] | None:
    """The inverse of `stride_phase`: (support foot, fraction of its single support), or None in a double
    support."""
    step = single_support + double_support
    t = phase * 2.0 * step
    support = "left" if t < step else "right"
    into = t - (0.0 if support == "left" else step)
    return (support, into / single_support) if into < single_support - 1e-12 else None


def quintic_blend(tau: float) -> tuple[float, float, float]:
    """s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its first two derivatives in τ."""
    tau = min(max(tau, 0.0), 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau * tau)
    ds = 30 * tau * tau * (1 - tau) ** 2
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return s, ds, dds


def swing_bump(tau: float) -> tuple[float, float, float]:
    """b(τ) = 64 τ³ (1 − τ)³ (peak 1 at τ = ½) and its first two derivatives in τ."""
    tau = min(max(tau, 0.0), 1.0)
    b = 64 * tau**3 * (1 - tau) ** 3
    db = 192 * tau * tau * (1 - tau) ** 2 * (1 - 2 * tau)
    ddb = 384 * tau * (1 - tau) * (1 - 5 * tau + 5 * tau * tau)
    return b, db, ddb


def swing_trajectory(start: np.ndarray, end: np.ndarray, height: float, duration: float,
                     t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Swing sole position, velocity, acceleration (3-D) at time t into a swing from start to end (x, y, z)."""
    tau = t / duration
    s, ds, dds = quintic_blend(tau)
    b, db, ddb = swing_bump(tau)
    delta = end - start
    pos = start + delta * s + np.array([0.0, 0.0, height * b])
    vel = (delta * ds + np.array([0.0, 0.0, height * db])) / duration
    acc = (delta * dds + np.array([0.0, 0.0, height * ddb])) / duration**2
    return pos, vel, acc


def plan_footsteps(left: np.ndarray, right: np.ndarray, n_steps: int, params: GaitParameters,
                   first: str = "left", heading: np.ndarray | None = None,
                   centre_line: float | None = None) -> list[Footstep]:
    """`n_steps` steps forward from the feet's sole centres (world x, y), alternating from `first`, then a
    closing step that brings the trailing foot beside the leading one. Forward is the heading's x axis
    (`heading`: the 2x2 rotation from the heading frame to the world; default the world's axes). Each step
    lands `step_length` ahead of the other foot, `step_width` apart laterally, but travels at most a walking
    stride (2 · `step_length`) forward: from feet far apart fore-aft (a walk resumed after a long capture
    step) the first step is a shorter one, not a lunge past the front foot (0.58 m in one swing, measured:
    its landing fell short and the walk drifted sideways until it fell).

    `centre_line`: the walk's centre line, lateral in the heading frame (default the feet's middle now); the
    footsteps move to it in equal shares, step k of n by k/n of the way (a walk resumed off its line)."""
    if heading is not None:
        steps = plan_footsteps(heading.T @ np.asarray(left, float)[:2], heading.T @ np.asarray(right, float)[:2],
                               n_steps, params, first, centre_line=centre_line)
        return [Footstep(step.side, heading @ step.position) for step in steps]
    positions = {"left": np.asarray(left, float)[:2].copy(), "right": np.asarray(right, float)[:2].copy()}
    mid_y = 0.5 * (positions["left"][1] + positions["right"][1])
    shift = 0.0 if centre_line is None else centre_line - mid_y
    half = {"left": 0.5 * params.step_width, "right": -0.5 * params.step_width}
    steps = []
    side = first
    for k in range(1, n_steps + 1):
        ahead = min(positions[other_foot(side)][0] + params.step_length,
                    positions[side][0] + 2.0 * params.step_length + 1e-9)   # (a walk's own strides: exact)
        target = np.array([ahead, mid_y + shift * k / n_steps + half[side]])
        steps.append(Footstep(side, target))
        positions[side] = target
        side = other_foot(side)
    steps.append(Footstep(side, np.array([positions[other_foot(side)][0], mid_y + shift + half[side]])))
    return steps


def steps_to_goal(left: np.ndarray, right: np.ndarray, goal: np.ndarray, params: GaitParameters, first: str,
                  heading: np.ndarray | None = None, tolerance: float = math.inf,
                  max_shift: float = math.inf) -> tuple[int, float, float]:
    """How to walk from the feet's sole centres `left`, `right` (world x, y), `first` foot first, to `goal`
    (where the COG is to come to rest between the feet): (n steps, their length, the centre line's lateral
    position), in the heading frame (`heading`: the 2x2 rotation from it to the world).

    n is the fewest steps of at most the gait's length whose `plan_footsteps` walk ends at or past the goal
    along the heading, and the length the one (found by bisection: the walk's end grows with it) that ends
    there. Within half a step length of the goal along the heading, or past it: n = 0, or, with the feet's
    middle more than `tolerance` off the goal's line sideways, side steps of length 0 (at least two). Either
    way each step moves the centre line by at most `max_shift` (the step width's room in the legs' lateral
    band): more steps, shorter ones, when the goal's line is far to the side."""
    rotation = np.eye(2) if heading is None else heading
    feet = {f: rotation.T @ np.asarray(p, float)[:2] for f, p in (("left", left), ("right", right))}
    target = rotation.T @ np.asarray(goal, float)[:2]

    def end(n: int, length: float) -> float:
        steps = plan_footsteps(feet["left"], feet["right"], n, dataclasses.replace(params, step_length=length), first)
        return 0.5 * float(steps[-1].position[0] + steps[-2].position[0])

    middle = 0.5 * (feet["left"] + feet["right"])
    shift = abs(float(target[1] - middle[1]))
    sideways = math.ceil(shift / max_shift - 1e-9) if max_shift < math.inf else 1
    if target[0] - middle[0] < 0.5 * params.step_length:
        # at the goal along the heading: side steps onto its line
        if shift <= tolerance:
            return 0, params.step_length, float(target[1])
        return max(2, sideways), 0.0, float(target[1])
    n = max(1, sideways)
    while end(n, params.step_length) < target[0] - 1e-9:
        n += 1
    low, high = 0.0, params.step_length
    for _ in range(40):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if end(n, mid) < target[0] else (low, mid)
    return n, high, float(target[1])


def walking_pattern(left: np.ndarray, right: np.ndarray, footsteps: list[Footstep], params: GaitParameters,
                    period: float, initial_double_support: float = 0.6,
                    final_double_support: float = 1.0, initial_hold: float = 0.8,
                    start_com: np.ndarray | None = None, gravity: float = GRAVITY,
                    final_hold: float = 0.0) -> WalkingPattern:
    """The COG/ZMP pattern and phases (time from 0) for walking through `footsteps` from the feet's sole
    centres `left`, `right`, starting and ending at rest; it starts with the COG at `start_com` (the measured
    one; default between the feet), so that it takes over without a jump.

    The last `final_hold` of the final double support holds the ZMP at the stance centre ξ. The DCM ends on
    ξ, and over the hold the COG closes on it as c − ξ ∝ e^{−ωt}: without a hold the pattern ends with the
    COG still moving (the G1's slow walk: 10 mm short of ξ at −0.04 m/s), and the COG task kept that last
    target, velocity and acceleration for good."""
    if not 0.0 <= final_hold < final_double_support:
        raise ValueError(f"final_hold ({final_hold} s) must be in [0, final_double_support = "
                         f"{final_double_support} s)")
    omega = math.sqrt(gravity / params.cog_height)
    feet = {"left": np.asarray(left, float)[:2].copy(), "right": np.asarray(right, float)[:2].copy()}
    phases: list[Phase] = []
    zmp_knots: list[tuple[float, np.ndarray]] = []
    t = 0.0
    centre = 0.5 * (feet["left"] + feet["right"]) if start_com is None else np.asarray(start_com, float)[:2].copy()
    zmp_knots.append((t, centre.copy()))
    # Hold the ZMP at the centre first: the DCM anticipates the shift that follows by e^{−ω·hold}, so the
    # pattern starts with the COG at rest (ξ ≈ c) instead of with a velocity step.
    t += initial_hold
    zmp_knots.append((t, centre.copy()))
    first_stance = other_foot(footsteps[0].side)  # the ZMP moves onto the foot that does not swing first
    phases.append(Phase(0.0, t + initial_double_support, ("left", "right")))
    t += initial_double_support
    zmp_knots.append((t, feet[first_stance].copy()))
    for i, step in enumerate(footsteps):
        stance = other_foot(step.side)
        start3 = np.array([*feet[step.side], 0.0])
        end3 = np.array([*step.position, 0.0])
        phases.append(Phase(t, params.single_support, (stance,), step.side, start3, end3))
        t += params.single_support
        zmp_knots.append((t, feet[stance].copy()))
        feet[step.side] = step.position.copy()
        last = i == len(footsteps) - 1
        ds = final_double_support if last else params.double_support
        phases.append(Phase(t, ds, ("left", "right")))
        target = 0.5 * (feet["left"] + feet["right"]) if last else feet[step.side].copy()
        if last and final_hold > 0.0:
            zmp_knots.append((t + ds - final_hold, target))
        t += ds
        zmp_knots.append((t, target))
    times = np.arange(0.0, t + 1e-9, period)
    knot_t = np.array([k[0] for k in zmp_knots])
    knot_p = np.array([k[1] for k in zmp_knots])
    zmp = np.column_stack([np.interp(times, knot_t, knot_p[:, i]) for i in range(2)])
    com, com_velocity, com_acceleration = lipm_from_zmp(zmp, centre, omega, period)
    zmp_rate = np.gradient(zmp, period, axis=0)
    return WalkingPattern(period, times, zmp, zmp_rate, com, com_velocity, com_acceleration,
                          tuple(phases), tuple(footsteps))


def lipm_from_zmp(zmp: np.ndarray, start_com: np.ndarray, omega: float, period: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The COG position, velocity and acceleration of the LIPM over a sampled ZMP path that ends at rest: the
    DCM integrated backwards from the last ZMP, ξ_k = p_k + (ξ_{k+1} − p_k) e^{−ωT} (exact for a ZMP held over
    the sample), the COG forwards from `start_com`, c_{k+1} = ξ_k + (c_k − ξ_k) e^{−ωT}; ċ = ω (ξ − c),
    c̈ = ω² (c − p)."""
    decay = math.exp(-omega * period)
    # both recursions are first-order filters, y_j = (1 − d) u_j + d y_{j−1}: run as one compiled pass each
    # (a Python loop over the samples took tens of ms per walk, in the tick the walk starts)
    b, a = [1.0 - decay], [1.0, -decay]
    backward = zmp[::-1]
    dcm = lfilter(b, a, backward, axis=0, zi=decay * backward[:1])[0][::-1]
    com = np.empty_like(zmp)
    com[0] = start_com
    com[1:] = lfilter(b, a, dcm[:-1], axis=0, zi=decay * com[:1])[0]
    com_velocity = omega * (dcm - com)
    com_acceleration = omega**2 * (com - zmp)
    return com, com_velocity, com_acceleration


@dataclass(frozen=True)
class GaitReference:
    """What the pattern asks for at one instant."""

    com: np.ndarray                    # (x, y)
    com_velocity: np.ndarray
    com_acceleration: np.ndarray
    zmp: np.ndarray                    # the pattern's ZMP (x, y)
    zmp_rate: np.ndarray
    stance: tuple[str, ...]
    swing: str | None
    swing_position: np.ndarray | None  # sole frame origin (x, y, z), world
    swing_velocity: np.ndarray | None
    swing_acceleration: np.ndarray | None
    steps_done: int
    finished: bool


@dataclass(frozen=True)
class WalkShift:
    """The rest of a walk moved by `delta` (x, y) from the swing `phase_index` on, blended in from `t0` to
    `t1` (that swing's landing, pattern time)."""

    phase_index: int
    t0: float
    t1: float
    delta: np.ndarray


@dataclass(frozen=True)
class StepAdjustment:
    """The footstep of swing `phase_index` and every later one moved by `delta` (x, y), decided at `t0`
    (pattern time) for the landing at `t1`, with the COG reference the LIPM's answer to that move. The ZMP
    reference moves by Δ at the landing; the DCM's, ahead of it, by δξ = Δ e^{ω (t − t1)} (so at t0 the
    reference takes the DCM error Δ e^{−ω (t1 − t0)} that made the move as its own); the COG's follows the
    DCM, δċ = ω (δξ − δc) from δc(t0) = 0:

        t0 < t < t1:  δc = ½ (e^{ω (t − t1)} − e^{ω (t0 − t1)} e^{−ω (t − t0)})
        t ≥ t1:       δc = 1 − (1 − δc(t1)) e^{−ω (t − t1)}          (per unit of Δ)

    with δc̈ = ω² (δc − δp): the reference stays a LIPM trajectory, continuous in position."""

    phase_index: int
    t0: float
    t1: float
    delta: np.ndarray
    omega: float

    def offsets(self, tr: float) -> tuple[float, float, float, float]:
        """(δc, δċ, δc̈, δp) per unit of delta at pattern time tr."""
        w, t0, t1 = self.omega, self.t0, self.t1
        if tr <= t0:
            return 0.0, 0.0, 0.0, 0.0
        if tr < t1:
            xi = math.exp(w * (tr - t1))
            c = 0.5 * (xi - math.exp(w * (t0 - t1)) * math.exp(-w * (tr - t0)))
            return c, w * (xi - c), w * w * c, 0.0
        c1 = 0.5 * (1.0 - math.exp(-2.0 * w * (t1 - t0)))
        c = 1.0 - (1.0 - c1) * math.exp(-w * (tr - t1))
        return c, w * (1.0 - c), w * w * (c - 1.0), 1.0


@dataclass(frozen=True)
class PatternBlend:
    """The COG and ZMP references move from the `old` pattern's to the new one's over [t0, t1] (pattern time)
    by a quintic s(τ), τ = (t − t0) / (t1 − t0): r = r_old + s (r_new − r_old), differentiated as such
    (ṙ = ṙ_old + s (ṙ_new − ṙ_old) + ṡ (r_new − r_old), and r̈ likewise): no jump in position, velocity or
    acceleration when the rest of a walk is planned anew (`GaitPlayer.replace_pattern`)."""

    old: WalkingPattern
    t0: float
    t1: float

    def mix(self, tr: float, k: int, new: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        """(c, ċ, c̈, p, ṗ) at pattern time `tr` (sample `k`) from the new pattern's `new`, blended."""
        o = self.old
        j = min(k, len(o.times) - 1)
        c0, v0, a0, p0, r0 = o.com[j], o.com_velocity[j], o.com_acceleration[j], o.zmp[j], o.zmp_rate[j]
        c1, v1, a1, p1, r1 = new
        span = self.t1 - self.t0
        s, ds, dds = quintic_blend(min(max((tr - self.t0) / span, 0.0), 1.0))
        ds, dds = ds / span, dds / (span * span)
        return (c0 + s * (c1 - c0), v0 + s * (v1 - v0) + ds * (c1 - c0),
                a0 + s * (a1 - a0) + 2.0 * ds * (v1 - v0) + dds * (c1 - c0),
                p0 + s * (p1 - p0), r0 + s * (r1 - r0) + ds * (p1 - p0))


class GaitPlayer:
    """Plays a `WalkingPattern` from time `t0`; `sole_offsets` maps each foot's sole centre to its sole frame."""

    def __init__(self, pattern: WalkingPattern, t0: float, sole_offsets: dict[str, np.ndarray],
                 swing_height: float) -> None:
        self.pattern, self.t0, self.sole_offsets = pattern, t0, sole_offsets
        self.swing_height = swing_height
        self.shift: WalkShift | None = None
        self.adjustments: list[StepAdjustment] = []
        self.blend: PatternBlend | None = None
        # the last reference per `shifted`, with what it was computed from: a tick asks for the same one
        # several times (following the pattern, judging a push, the step adjustment)
        self._last: dict[bool, tuple[float, WalkShift | None, int, GaitReference]] = {}

    def adjust_step(self, t: float, delta: np.ndarray, omega: float) -> StepAdjustment | None:
        """Move the footstep of the swing under way at `t` (and every later one) by `delta`, with the COG
        reference of `StepAdjustment`. Once per swing; None outside a single support."""
        tr = t - self.t0
        for i, phase in enumerate(self.pattern.phases):
            if phase.swing is not None and phase.start <= tr < phase.start + phase.duration:
                if any(a.phase_index == i for a in self.adjustments):
                    return None
                adjustment = StepAdjustment(i, tr, phase.start + phase.duration, np.asarray(delta, float), omega)
                self.adjustments.append(adjustment)
                return adjustment
        return None

    def correct_landing(self, t: float, delta: np.ndarray, omega: float) -> StepAdjustment | None:
        """The footstep of the swing that landed last before `t` is `delta` off its plan: it and every later
        footstep move by `delta`, as a `StepAdjustment` decided at its landing (t0 = t1 = t: the ZMP reference
        moves under the foot where it is, the COG's follows, δc = 1 − e^{−ω (t − t1)}, continuous in position).
        None when no swing has landed yet."""
        tr = t - self.t0
        landed = [i for i, phase in enumerate(self.pattern.phases)
                  if phase.swing is not None and phase.start + phase.duration <= tr + 1e-9]
        if not landed:
            return None
        adjustment = StepAdjustment(landed[-1], tr, tr, np.asarray(delta, float), omega)
        self.adjustments.append(adjustment)
        return adjustment

    def shift_rest(self, t: float, delta: np.ndarray, min_time_left: float) -> WalkShift | None:
        """Move the rest of the walk by `delta`: the first swing that lands at least `min_time_left` after
        `t` lands `delta` further, every later footstep with it, and the COG and ZMP references follow,
        blended in over [t, that landing] by a quintic (no jump in position, velocity or acceleration).
        A second call while a shift is set only changes its `delta`. None when no swing is left."""
        if self.shift is not None:
            self.shift = WalkShift(self.shift.phase_index, self.shift.t0, self.shift.t1, np.asarray(delta, float))
            return self.shift
        tr = t - self.t0
        for i, phase in enumerate(self.pattern.phases):
            end = phase.start + phase.duration
            if phase.swing is not None and end >= tr + min_time_left:
                self.shift = WalkShift(i, tr, end, np.asarray(delta, float))
                return self.shift
        return None

    def replace_pattern(self, t: float, pattern: WalkingPattern, blend_time: float) -> None:
        """Play `pattern` (on the same time base, the same up to `t`: the rest of the walk planned anew) from
        `t` on, its COG and ZMP references blended in from the old ones over `blend_time` (`PatternBlend`).
        The shift and the adjustments made so far stay, on the new pattern's phases of the same index."""
        tr = t - self.t0
        self.blend = PatternBlend(self.pattern, tr, tr + max(blend_time, 1e-6))
        self.pattern = pattern
        self._last.clear()

    def _blend(self, tr: float) -> tuple[float, float, float]:
        sh = self.shift
        if sh is None:
            return 0.0, 0.0, 0.0
        span = max(sh.t1 - sh.t0, 1e-9)
        s, ds, dds = quintic_blend(min(max((tr - sh.t0) / span, 0.0), 1.0))
        if tr >= sh.t1:
            return 1.0, 0.0, 0.0
        return s, ds / span, dds / span**2

    def reference(self, t: float, shifted: bool = True) -> GaitReference:
        """What the pattern asks for at `t`; with `shifted` False, ignoring `shift` and the adjustments (the
        plan as made). Asked again for the same `t` with no new shift or adjustment, the same object (its
        arrays are shared: read them, do not modify them)."""
        shift, n = (self.shift, len(self.adjustments)) if shifted else (None, 0)
        last = self._last.get(shifted)
        if last is not None and last[0] == t and last[1] is shift and last[2] == n:
            return last[3]
        ref = self._reference(t, shifted)
        self._last[shifted] = (t, shift, n, ref)
        return ref

    def _reference(self, t: float, shifted: bool) -> GaitReference:
        p = self.pattern
        tr = t - self.t0
        k = p.index(tr)
        phase = p.phase_at(tr)
        finished = tr >= p.duration
        steps_done = sum(1 for ph in p.phases if ph.swing is not None and ph.start + ph.duration <= tr)
        swing = None if finished else phase.swing
        r, dr, ddr = self._blend(tr) if shifted else (0.0, 0.0, 0.0)
        delta = self.shift.delta if self.shift is not None and shifted else np.zeros(2)
        pos = vel = acc = None
        if swing is not None:
            offset = np.array([*self.sole_offsets[swing], 0.0])
            start, end = phase.swing_from - offset, phase.swing_to - offset
            # footstep moves (the shift, the adjustments): (first swing moved, move, share landed so far)
            moves = []
            if shifted:
                if self.shift is not None:
                    moves.append((self.shift.phase_index, delta, r))
                moves += [(a.phase_index, a.delta, quintic_blend((tr - a.t0) / max(a.t1 - a.t0, 1e-9))[0])
                          for a in self.adjustments]
            if moves:
                index = next(i for i, ph in enumerate(p.phases) if ph is phase)
                for first, moved, share in moves:
                    move = np.array([*moved, 0.0])
                    if index >= first + 2:     # lifted from where a moved step put it
                        start = start + move
                    if index > first:
                        end = end + move
                    elif index == first:
                        end = end + share * move
            pos, vel, acc = swing_trajectory(start, end, self.swing_height, phase.duration, tr - phase.start)
        stance = ("left", "right") if finished else phase.stance
        com, com_velocity, com_acceleration = p.com[k], p.com_velocity[k], p.com_acceleration[k]
        zmp, zmp_rate = p.zmp[k], p.zmp_rate[k]
        if self.blend is not None and tr < self.blend.t1:
            com, com_velocity, com_acceleration, zmp, zmp_rate = self.blend.mix(
                tr, k, (com, com_velocity, com_acceleration, zmp, zmp_rate))
        if shifted and self.shift is not None:
            com, com_velocity = com + r * delta, com_velocity + dr * delta
            com_acceleration = com_acceleration + ddr * delta
            zmp, zmp_rate = zmp + r * delta, zmp_rate + dr * delta
        for adj in self.adjustments if shifted else ():
            c, dc, ddc, dp = adj.offsets(tr)
            d = adj.delta
            com, com_velocity, com_acceleration = com + c * d, com_velocity + dc * d, com_acceleration + ddc * d
            zmp = zmp + dp * d
        return GaitReference(com, com_velocity, com_acceleration, zmp, zmp_rate, stance, swing, pos, vel, acc,
                             steps_done, finished)
