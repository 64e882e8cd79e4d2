"""Robot description: a robot file (`wbc_push/robots/<name>.toml`, or a path) plus the URDF it names, as a
validated `RobotSpec`.

The URDF comes from an installed package (`example-robot-data` ships its files under
`site-packages/cmeel.prefix/share/example-robot-data/`); nothing robot-specific is written in Python.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from wbc_push.config import ConfigError, Section, check_known_keys, is_file, load_toml, resolve_data_file

FOOT_NAMES = ("left", "right")


def package_share_dir(package: str) -> Path:
    """The `cmeel.prefix/share/<package>` folder of an installed cmeel package."""
    for entry in sys.path:
        candidate = Path(entry) / "cmeel.prefix" / "share" / package
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"package '{package}' is not installed (no cmeel.prefix/share/{package} on sys.path)")


@dataclass(frozen=True)
class FootSpec:
    """One foot: URDF link, sole frame offset in that link, the sole polygon in the sole frame, and the leg's
    first (hip) joint with the hip-to-foot-link length in the standing posture (from the URDF)."""

    name: str
    link: str
    sole_offset: np.ndarray
    sole_polygon: np.ndarray  # (k, 2), counter-clockwise
    hip_joint: str = ""
    leg_length: float = 0.0

    @property
    def sole_frame(self) -> str:
        return f"{self.name}_sole"


def sole_centre(foot: FootSpec) -> np.ndarray:
    """The centre of a foot's sole (x, y in its sole frame): the mean of the sole polygon's corners."""
    return foot.sole_polygon.mean(axis=0)


@dataclass(frozen=True)
class DriveSpec:
    """The motor drives as the joint stream meets them (`[drive]` of the robot file).

    `damping_kd` (N m s/rad per joint) is the damping command's gain: kp = 0, kd = damping_kd, q = measured,
    dq = 0, tau = 0, which the runner sends when its stream is lost or it stops, and which a simulated drive
    applies when commands stop arriving for `command_timeout` seconds."""

    damping_kd: np.ndarray
    command_timeout: float


@dataclass(frozen=True)
class UnitreeSpec:
    """What the Unitree low-level DDS interface needs beyond the joints (`[unitree]` of the robot file):
    the IDL family (`unitree_hg` for the G1), `LowCmd_.mode_pr` (0 = PR: serial pitch/roll ankle and waist),
    the motor mode that enables a motor (1) and the motor slots the robot file's joints fill, in order."""

    idl: str
    mode_pr: int
    motor_mode: int
    motor_index: tuple[int, ...]
    tick_period: float          # LowState_.tick counts this long (s): the state's time is tick · tick_period
    simulated_mode_machine: int  # the LowState_.mode_machine our simulated robot reports


@dataclass(frozen=True)
class RobotSpec:
    """Everything robot-specific, read from one robot file and checked against its URDF."""

    path: Path
    name: str
    urdf_path: Path
    package_dir: Path
    base_link: str
    torso_link: str
    total_mass: float
    joint_names: tuple[str, ...]
    q_standing: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    armature: np.ndarray
    feet: tuple[FootSpec, FootSpec]
    imu_link: str
    has_ankle_ft: bool
    control_rate_hz: float
    nominal_cog_height: float
    max_step_length: float
    min_step_time: float
    drive: DriveSpec
    unitree: UnitreeSpec | None
    q_min: np.ndarray = field(repr=False)
    q_max: np.ndarray = field(repr=False)
    v_max: np.ndarray = field(repr=False)
    tau_max: np.ndarray = field(repr=False)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @cached_property
    def model(self) -> pin.Model:
        """Pinocchio model: free-flyer base, armature from the robot file, one frame per sole."""
        return build_pinocchio_model(self)

    @cached_property
    def body_names(self) -> tuple[str, ...]:
        """The URDF's links, in its order: the bodies a push can be applied to (the simulation's bodies)."""
        return tuple(f.name for f in self.model.frames if f.type == pin.FrameType.BODY)


def _polygon_is_ccw_convex(poly: np.ndarray) -> bool:
    edges = np.roll(poly, -1, axis=0) - poly
    nxt = np.roll(edges, -1, axis=0)
    cross = edges[:, 0] * nxt[:, 1] - edges[:, 1] * nxt[:, 0]
    return bool(np.all(cross > 0))


def load_robot(name_or_path: str) -> RobotSpec:
    """Load and validate a robot file: a shipped name (`g1`: `wbc_push/robots/g1.toml`) or a path to one.
    Every key is checked, and a key the loader does not read is an error."""
    path = resolve_data_file("robots", name_or_path)
    root = Section(path, load_toml(path))
    model_sec = root.section("model")
    share, urdf_path, full = _urdf_model(path, model_sec)
    urdf_joints = [full.names[i] for i in range(2, full.njoints)]
    joints = root.section("joints")
    names = joints.strings("names")
    if names != urdf_joints:
        raise ConfigError(path, "joints.names", f"the URDF's actuated joints in order {urdf_joints}", names)
    n = len(names)
    vec = (n,)
    base_link = model_sec.string("base_link")
    if not full.existFrame(base_link):
        raise ConfigError(path, "model.base_link", "a link of the URDF", base_link)
    torso_link = model_sec.string("torso_link")
    if not full.existFrame(torso_link):
        raise ConfigError(path, "model.torso_link", "a link of the URDF", torso_link)
    urdf_mass = float(pin.computeTotalMass(full))
    total_mass = model_sec.number("total_mass_kg", low=0.0)
    if abs(total_mass - urdf_mass) > 1e-6 * max(1.0, urdf_mass):
        raise ConfigError(path, "model.total_mass_kg", f"the URDF's total mass {urdf_mass:.8f} kg", total_mass)

    q_min = full.lowerPositionLimit[7:].copy()
    q_max = full.upperPositionLimit[7:].copy()
    q_standing = joints.array("standing", vec)
    outside = np.flatnonzero((q_standing < q_min) | (q_standing > q_max))
    if outside.size:
        raise ConfigError(path, "joints.standing", "values inside the URDF joint limits",
                          f"{[names[i] for i in outside]} out of range")
    kp = joints.array("kp", vec)
    kd = joints.array("kd", vec)
    armature = joints.array("armature", vec)
    for key, arr in (("kp", kp), ("kd", kd), ("armature", armature)):
        if np.any(arr < 0):
            raise ConfigError(path, f"joints.{key}", "non-negative numbers", arr.tolist())

    feet = _feet(path, root.section("feet"), full, q_standing)
    sensors = root.section("sensors")
    imu_link = sensors.string("imu_link")
    if not full.existFrame(imu_link):
        raise ConfigError(path, "sensors.imu_link", "a link of the URDF", imu_link)
    balance = root.section("balance")
    drive = _drive(path, root.section("drive"), n)
    unitree = _unitree(path, root.section("unitree"), n) if root.has("unitree") else None
    spec = RobotSpec(
        path=path,
        name=model_sec.string("name"),
        urdf_path=urdf_path,
        package_dir=share.parent,
        base_link=base_link,
        torso_link=torso_link,
        total_mass=urdf_mass,
        joint_names=tuple(names),
        q_standing=q_standing,
        kp=kp,
        kd=kd,
        armature=armature,
        feet=(feet[0], feet[1]),
        imu_link=imu_link,
        has_ankle_ft=sensors.boolean("ankle_force_torque"),
        control_rate_hz=sensors.number("control_rate_hz", low=1.0, high=10000.0),
        nominal_cog_height=balance.number("nominal_cog_height_m", low=0.05, high=3.0),
        max_step_length=balance.number("max_step_length_m", low=0.0, high=3.0),
        min_step_time=balance.number("min_step_time_s", low=0.01, high=10.0),
        drive=drive,
        unitree=unitree,
        q_min=q_min,
        q_max=q_max,
        v_max=full.velocityLimit[6:].copy(),
        tau_max=full.effortLimit[6:].copy(),
    )
    check_known_keys(root)
    return spec


def _drive(path: Path, sec: Section, n: int) -> DriveSpec:
    """The `[drive]` table: the damping gains (positive: a damping command must damp) and the drive timeout."""
    kd = sec.array("damping_kd", (n,))
    if not np.all(kd > 0):
        raise ConfigError(path, "drive.damping_kd", "positive numbers (a damping command has kd > 0)", kd.tolist())
    return DriveSpec(kd, sec.number("command_timeout_s", low=1e-3, high=10.0))


UNITREE_IDLS = ("unitree_hg",)
UNITREE_MOTOR_SLOTS = {"unitree_hg": 35}   # the IDL's fixed MotorCmd_/MotorState_ array length


def _unitree(path: Path, sec: Section, n: int) -> UnitreeSpec:
    """The `[unitree]` table, checked against the IDL family's motor slots."""
    idl = sec.string("idl", UNITREE_IDLS)
    mode_pr = sec.number("mode_pr", low=0, high=1)
    motor_mode = sec.number("motor_mode", low=0, high=255)
    index = sec.array("motor_index", (n,))
    slots = UNITREE_MOTOR_SLOTS[idl]
    if (not np.all(index == np.round(index)) or np.any(index < 0) or np.any(index >= slots)
            or len(set(index.tolist())) != n):
        raise ConfigError(path, "unitree.motor_index", f"{n} distinct integers in [0, {slots - 1}]", index.tolist())
    if mode_pr != int(mode_pr) or motor_mode != int(motor_mode):
        raise ConfigError(path, "unitree.mode_pr", "integers for mode_pr and motor_mode", [mode_pr, motor_mode])
    machine = sec.number("simulated_mode_machine", low=0, high=255)
    if machine != int(machine):
        raise ConfigError(path, "unitree.simulated_mode_machine", "an integer in [0, 255]", machine)
    return UnitreeSpec(idl, int(mode_pr), int(motor_mode), tuple(int(i) for i in index),
                       sec.number("tick_period_s", low=1e-6, high=1.0), int(machine))


def _urdf_model(path: Path, model_sec: Section) -> tuple[Path, Path, pin.Model]:
    """The `[model]` table's package share folder, URDF path and the URDF's Pinocchio model (free-flyer)."""
    package = model_sec.string("package")
    try:
        share = package_share_dir(package)
    except OSError as exc:     # not installed (FileNotFoundError), or a name the system cannot look up
        raise ConfigError(path, "model.package", "an installed cmeel package", package) from exc
    urdf_path = share / model_sec.string("urdf")
    if not is_file(urdf_path):
        raise ConfigError(path, "model.urdf", f"a URDF file under {share}", model_sec.string("urdf"))
    try:
        full = pin.buildModelFromUrdf(str(urdf_path), pin.JointModelFreeFlyer())
    except Exception as exc:  # Pinocchio raises ValueError, RuntimeError or its own for a file it cannot read
        raise ConfigError(path, "model.urdf", f"a URDF file Pinocchio can read ({type(exc).__name__})",
                          model_sec.string("urdf")) from exc
    return share, urdf_path, full


def _feet(path: Path, feet_sec: Section, full: pin.Model, q_standing: np.ndarray) -> list[FootSpec]:
    """The `[feet.left]` and `[feet.right]` tables, checked against the URDF, with each leg's length."""
    feet = []
    for foot in FOOT_NAMES:
        fs = feet_sec.section(foot)
        link = fs.string("link")
        if not full.existFrame(link):
            raise ConfigError(path, f"feet.{foot}.link", "a link of the URDF", link)
        poly = fs.array("sole_polygon")
        if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 3 or not _polygon_is_ccw_convex(poly):
            raise ConfigError(path, f"feet.{foot}.sole_polygon",
                              "a convex counter-clockwise list of at least 3 [x, y] points", poly.tolist())
        hip = fs.string("hip_joint")
        if not full.existJointName(hip):
            raise ConfigError(path, f"feet.{foot}.hip_joint", "a joint of the URDF (the leg's first)", hip)
        spec = FootSpec(foot, link, fs.array("sole_offset", (3,)), poly, hip)
        feet.append(dataclasses.replace(spec, leg_length=_leg_length(full, q_standing, spec)))
    return feet


def _leg_length(model: pin.Model, q_standing: np.ndarray, foot: FootSpec) -> float:
    """Distance from the hip joint to the foot link's origin in the standing posture."""
    data = model.createData()
    q = pin.neutral(model)
    q[7:] = q_standing
    pin.framesForwardKinematics(model, data, q)
    hip = data.oMi[model.getJointId(foot.hip_joint)].translation
    ankle = data.oMf[model.getFrameId(foot.link)].translation
    return float(np.linalg.norm(ankle - hip))


def build_pinocchio_model(spec: RobotSpec) -> pin.Model:
    """Free-flyer Pinocchio model of the robot with armature and sole frames added."""
    model = pin.buildModelFromUrdf(str(spec.urdf_path), pin.JointModelFreeFlyer())
    model.armature[6:] = spec.armature
    for foot in spec.feet:
        parent_frame = model.getFrameId(foot.link)
        parent = model.frames[parent_frame]
        placement = parent.placement * pin.SE3(np.eye(3), foot.sole_offset)
        model.addFrame(pin.Frame(foot.sole_frame, parent.parentJoint, parent_frame, placement, pin.FrameType.OP_FRAME))
    return model


def standing_configuration(spec: RobotSpec) -> np.ndarray:
    """Pinocchio configuration (x, y, z, qx, qy, qz, qw, joints) of the standing posture, soles at z = 0."""
    model = spec.model
    data = model.createData()
    q = pin.neutral(model)
    q[7:] = spec.q_standing
    pin.framesForwardKinematics(model, data, q)
    sole_z = np.mean([data.oMf[model.getFrameId(f.sole_frame)].translation[2] for f in spec.feet])
    q[2] = -sole_z
    return q
