"""Reality profiles (`wbc_push/reality/<name>.toml`, or a path): how far the simulated robot lies, as ranges.

A profile has one table per effect group (`[imu]`, `[joint_torque]`, `[encoder]`, `[latency]`, `[actuator]`,
`[model]`); every key is a parameter given either as one number (fixed) or as `[low, high]`, from which a
trial draws uniformly (`wbc_push.sim.reality.draw`). A missing key is the neutral value (the effect is off).
A parameter is drawn once per trial (`trial`), once per joint (`joint`), per IMU axis (`axis`), per link
(`link`) or per link and axis (`link_axis`). `[model] payload_body` names the link the payload is added to.

Every key is validated: a number in its allowed range, `low <= high`, and a key that no parameter has is an
error naming the file, the key and the keys allowed beside it (as robot and task files are).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from wbc_push.config import ConfigError, Section, check_known_keys, load_toml, resolve_data_file

TRIAL, JOINT, AXIS, LINK, LINK_AXIS = "trial", "joint", "axis", "link", "link_axis"


@dataclass(frozen=True)
class Parameter:
    """One drawn quantity: its table and key, how many values a trial draws (`per`), the value that leaves
    the simulation as it is (`neutral`) and the range a profile may ask for (`low`, `high`)."""

    table: str
    key: str
    per: str
    neutral: float
    low: float
    high: float
    meaning: str

    @property
    def name(self) -> str:
        return f"{self.table}.{self.key}"


# The catalogue: what the simulator can be made to get wrong (validation limits: what the models can run).
PARAMETERS: tuple[Parameter, ...] = (
    Parameter("imu", "roll_pitch_noise_rad", TRIAL, 0.0, 0.0, 0.2,
              "std of the attitude filter's roll and pitch error"),
    Parameter("imu", "roll_pitch_correlation_s", TRIAL, 0.0, 0.0, 60.0,
              "correlation time of that error (Gauss-Markov; 0: white, a new draw every sample)"),
    Parameter("imu", "yaw_drift_deg_per_min", TRIAL, 0.0, -60.0, 60.0,
              "the attitude filter's yaw drifts at this rate about world z"),
    Parameter("imu", "mounting_roll_deg", TRIAL, 0.0, -10.0, 10.0, "IMU mounted rolled by this about its x"),
    Parameter("imu", "mounting_pitch_deg", TRIAL, 0.0, -10.0, 10.0, "IMU mounted pitched by this about its y"),
    Parameter("imu", "gyro_bias_rps", AXIS, 0.0, -0.5, 0.5, "constant gyro bias per axis"),
    Parameter("imu", "gyro_noise_rps", TRIAL, 0.0, 0.0, 1.0, "std of white gyro noise per sample and axis"),
    Parameter("imu", "accelerometer_bias_mps2", AXIS, 0.0, -2.0, 2.0, "constant accelerometer bias per axis"),
    Parameter("imu", "accelerometer_noise_mps2", TRIAL, 0.0, 0.0, 5.0,
              "std of white accelerometer noise per sample and axis"),
    Parameter("joint_torque", "scale", JOINT, 1.0, 0.2, 2.0, "tau_est = scale · low-passed torque + offset + noise"),
    Parameter("joint_torque", "offset_nm", JOINT, 0.0, -20.0, 20.0, "constant offset of tau_est"),
    Parameter("joint_torque", "noise_nm", TRIAL, 0.0, 0.0, 20.0, "std of white noise on tau_est"),
    Parameter("joint_torque", "time_constant_s", TRIAL, 0.0, 0.0, 0.5,
              "first-order low-pass of the current loop's torque (0: none)"),
    Parameter("encoder", "position_noise_rad", TRIAL, 0.0, 0.0, 0.05, "std of white noise on q"),
    Parameter("encoder", "velocity_noise_rps", TRIAL, 0.0, 0.0, 2.0, "std of white noise on dq"),
    Parameter("encoder", "resolution_rad", TRIAL, 0.0, 0.0, 0.05, "q is rounded to multiples of this (0: none)"),
    Parameter("latency", "state_delay_s", TRIAL, 0.0, 0.0, 0.1, "the state is this old when the controller gets it"),
    Parameter("latency", "state_jitter_s", TRIAL, 0.0, 0.0, 0.05, "plus U(0, this) per sample"),
    Parameter("latency", "state_drop_probability", TRIAL, 0.0, 0.0, 0.5,
              "a new sample is lost with this probability (the controller gets the last one again)"),
    Parameter("latency", "command_delay_s", TRIAL, 0.0, 0.0, 0.1, "a command reaches the drives this late"),
    Parameter("latency", "command_jitter_s", TRIAL, 0.0, 0.0, 0.05, "plus U(0, this) per command"),
    Parameter("actuator", "strength_scale", JOINT, 1.0, 0.2, 2.0, "the drive's torque and its limit scaled by this"),
    Parameter("actuator", "kp_scale", JOINT, 1.0, 0.2, 5.0, "the drive's kp is the commanded one times this"),
    Parameter("actuator", "kd_scale", JOINT, 1.0, 0.2, 5.0, "the drive's kd is the commanded one times this"),
    Parameter("actuator", "friction_nm", JOINT, 0.0, 0.0, 10.0, "Coulomb joint friction (MuJoCo frictionloss)"),
    Parameter("actuator", "armature_scale", JOINT, 1.0, 0.2, 5.0, "rotor inertia times this"),
    Parameter("model", "link_mass_scale", LINK, 1.0, 0.2, 5.0, "each link's mass (and inertia) times this"),
    Parameter("model", "link_com_offset_m", LINK_AXIS, 0.0, -0.1, 0.1, "each link's COM moved by this, link frame"),
    Parameter("model", "payload_kg", TRIAL, 0.0, -5.0, 20.0, "mass added at payload_body's COM"),
    Parameter("model", "floor_friction", TRIAL, 1.0, 0.01, 5.0, "sliding friction of floor and robot "
              "(missing: the task file's [sim] floor_friction)"),
    Parameter("model", "initial_yaw_deg", TRIAL, 0.0, -360.0, 360.0, "the robot starts turned by this about z"),
)
PARAMETER_BY_NAME = {p.name: p for p in PARAMETERS}
TABLES = tuple(dict.fromkeys(p.table for p in PARAMETERS))
DEFAULT_PAYLOAD_BODY = "torso_link"


@dataclass(frozen=True)
class RealityProfile:
    """A validated profile: the range of every parameter it sets (missing ones are neutral, never drawn)."""

    path: Path
    ranges: dict[str, tuple[float, float]]    # Parameter.name -> (low, high)
    payload_body: str = DEFAULT_PAYLOAD_BODY
    description: str = ""
    switched_off: frozenset[str] = frozenset()   # tables drawn as usual, then set neutral (`without`)

    def without(self, tables: frozenset[str] | set[str] | tuple[str, ...]) -> RealityProfile:
        """This profile with the effects of `tables` switched off, every other value drawn as before: the
        tables' parameters are still drawn (the draws after them stay the same), then set neutral. For
        finding which effect a failure comes from: the same trial seed, one group of effects less."""
        unknown = sorted(set(tables) - set(TABLES))
        if unknown:
            raise ValueError(f"unknown reality table '{unknown[0]}'; expected some of {list(TABLES)}")
        return dataclasses.replace(self, switched_off=self.switched_off | frozenset(tables))

    def range_of(self, name: str) -> tuple[float, float] | None:
        return self.ranges.get(name)

    @property
    def name(self) -> str:
        return self.path.stem


def _range(sec: Section, p: Parameter) -> tuple[float, float]:
    raw = sec.raw(p.key)
    allowed = f"a number in [{p.low:g}, {p.high:g}] or a range [low, high] within it ({p.meaning})"
    if isinstance(raw, list):
        arr = sec.array(p.key, (2,))
        low, high = float(arr[0]), float(arr[1])
    elif isinstance(raw, int | float) and not isinstance(raw, bool):
        low = high = sec.number(p.key)
    else:
        raise ConfigError(sec.file_of(p.key), p.name, allowed, raw)
    if not (p.low <= low <= high <= p.high):
        raise ConfigError(sec.file_of(p.key), p.name, allowed, raw)
    return low, high


def load_profile(name_or_path: str = "default") -> RealityProfile:
    """Load and validate a reality profile: a shipped name (`default`, `sim2real`) or a path to a .toml."""
    path = resolve_data_file("reality", name_or_path)
    root = Section(path, load_toml(path))
    description = root.string("description") if root.has("description") else ""
    ranges: dict[str, tuple[float, float]] = {}
    payload_body = DEFAULT_PAYLOAD_BODY
    for table in TABLES:
        if not root.has(table):
            continue
        sec = root.section(table)
        for p in PARAMETERS:
            if p.table == table and sec.has(p.key):
                ranges[p.name] = _range(sec, p)
        if table == "model" and sec.has("payload_body"):
            payload_body = sec.string("payload_body")
    check_known_keys(root)
    return RealityProfile(path, ranges, payload_body, description)
