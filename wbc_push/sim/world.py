"""The MuJoCo world, built with `mujoco.MjSpec` from the robot's own URDF.

Adds what a URDF cannot say: the free joint on the base (without it MuJoCo welds the base to the world
and its mass vanishes), a floor, motors, the IMU site and sensors, joint sensors, optional ankle F/T.
Collision: robot geoms touch the floor only (no self-collision), so any non-foot contact means a fall.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from wbc_push.robot import RobotSpec
from wbc_push.taskfile import SimConfig

ROBOT_COLLISION_TYPE = 2
FLOOR_COLLISION_TYPE = 1


@dataclass(frozen=True)
class WorldIndex:
    """Addresses into MjModel / MjData arrays for one robot."""

    qpos_adr: np.ndarray       # actuated joints
    dof_adr: np.ndarray
    base_body: int
    imu_site: int
    floor_geom: int
    foot_bodies: tuple[int, int]
    ft_sites: tuple[int, int] | None
    sensor_adr: dict[str, int]


def _urdf_for_mujoco(robot: RobotSpec) -> str:
    """The URDF text with package:// paths made absolute and MuJoCo compiler options added."""
    text = robot.urdf_path.read_text()
    text = text.replace("package://", f"{robot.package_dir}/")
    start = text.find("<robot")
    if start < 0:
        raise ValueError(f"{robot.urdf_path}: no <robot> element")
    end = text.find(">", start) + 1
    compiler = '<mujoco><compiler discardvisual="false" fusestatic="false" strippath="false"/></mujoco>'
    return text[:end] + compiler + text[end:]


_COMPILED: dict[tuple, tuple[mujoco.MjModel, WorldIndex]] = {}
_COMPILED_MAX = 4


def _world_key(robot: RobotSpec, sim: SimConfig, ankle_ft: bool) -> tuple:
    """Everything `build_world` reads, as a hashable key."""
    feet = tuple((f.name, f.link, tuple(f.sole_offset.tolist())) for f in robot.feet)
    return (str(robot.urdf_path), robot.urdf_path.stat().st_mtime_ns, str(robot.package_dir), robot.name,
            robot.base_link, robot.imu_link, robot.joint_names, tuple(robot.armature.tolist()),
            tuple(robot.tau_max.tolist()), feet, sim.timestep, sim.floor_friction, bool(ankle_ft))


def build_world(robot: RobotSpec, sim: SimConfig, ankle_ft: bool = False) -> tuple[mujoco.MjModel, WorldIndex]:
    """The compiled world (see `compile_world`), from a per-process cache: compiling takes ~0.6 s, a copy
    ~30 ms, and envelopes run thousands of trials. Every call returns its own copy of the model."""
    key = _world_key(robot, sim, ankle_ft)
    compiled = _COMPILED.get(key)
    if compiled is None:
        if len(_COMPILED) >= _COMPILED_MAX:
            _COMPILED.pop(next(iter(_COMPILED)))
        compiled = _COMPILED[key] = compile_world(robot, sim, ankle_ft)
    model, index = compiled
    return copy.deepcopy(model), index


def compile_world(robot: RobotSpec, sim: SimConfig, ankle_ft: bool = False) -> tuple[mujoco.MjModel, WorldIndex]:
    """Compile the world: robot from its URDF on a free joint, floor, motors, sensors."""
    spec = mujoco.MjSpec.from_string(_urdf_for_mujoco(robot))
    spec.option.timestep = sim.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.modelname = robot.name

    base = spec.body(robot.base_link)
    base.add_freejoint(name="floating_base")
    for geom in spec.geoms:
        if geom.contype or geom.conaffinity:
            geom.contype, geom.conaffinity = ROBOT_COLLISION_TYPE, 0
            geom.friction = [sim.floor_friction, 0.005, 0.0001]

    world = spec.worldbody
    tex = spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=512, height=512,
                           rgb1=[0.32, 0.36, 0.42], rgb2=[0.22, 0.25, 0.3])
    mat = spec.add_material(name="grid", texrepeat=[8, 8], reflectance=0.05)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], material="grid",
                   contype=FLOOR_COLLISION_TYPE, conaffinity=ROBOT_COLLISION_TYPE,
                   friction=[sim.floor_friction, 0.005, 0.0001])
    world.add_light(pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                    diffuse=[0.8, 0.8, 0.8])
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480

    # The drive's law as MuJoCo's affine actuator, evaluated every physics step inside `mj_step`:
    # force = ctrl + b1·q + b2·dq clipped to ±effort, with ctrl = tau + kp q* + kd dq*, b1 = −kp, b2 = −kd
    # (`Simulation.apply` writes them) is τ = clip(tau + kp (q* − q) + kd (dq* − dq), ±effort). The implicitfast
    # integrator takes the −kd dq part implicitly, as a drive's inner loop far faster than the physics step would.
    for name, armature, effort in zip(robot.joint_names, robot.armature, robot.tau_max, strict=True):
        joint = spec.joint(name)
        joint.armature = float(armature)
        spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          gaintype=mujoco.mjtGain.mjGAIN_FIXED, gainprm=[1.0] + [0.0] * 9,
                          biastype=mujoco.mjtBias.mjBIAS_AFFINE, biasprm=[0.0] * 10,
                          ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,
                          forcerange=[-effort, effort], forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE)

    imu_body = spec.body(robot.imu_link)
    imu_body.add_site(name="imu")
    st = mujoco.mjtSensor
    obj_site = mujoco.mjtObj.mjOBJ_SITE
    spec.add_sensor(name="imu_quat", type=st.mjSENS_FRAMEQUAT, objtype=obj_site, objname="imu")
    spec.add_sensor(name="imu_gyro", type=st.mjSENS_GYRO, objtype=obj_site, objname="imu")
    spec.add_sensor(name="imu_acc", type=st.mjSENS_ACCELEROMETER, objtype=obj_site, objname="imu")
    for name in robot.joint_names:
        spec.add_sensor(name=f"{name}_pos", type=st.mjSENS_JOINTPOS, objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=name)
        spec.add_sensor(name=f"{name}_vel", type=st.mjSENS_JOINTVEL, objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=name)
        spec.add_sensor(name=f"{name}_tau", type=st.mjSENS_ACTUATORFRC, objtype=mujoco.mjtObj.mjOBJ_ACTUATOR,
                        objname=name)
    if ankle_ft:
        for foot in robot.feet:
            spec.body(foot.link).add_site(name=f"{foot.name}_ft", pos=foot.sole_offset)
            spec.add_sensor(name=f"{foot.name}_force", type=st.mjSENS_FORCE, objtype=obj_site,
                            objname=f"{foot.name}_ft")
            spec.add_sensor(name=f"{foot.name}_torque", type=st.mjSENS_TORQUE, objtype=obj_site,
                            objname=f"{foot.name}_ft")

    model = spec.compile()
    actuated = [model.joint(n) for n in robot.joint_names]
    sensor_adr = {model.sensor(i).name: int(model.sensor_adr[i]) for i in range(model.nsensor)}
    index = WorldIndex(
        qpos_adr=np.array([int(j.qposadr[0]) for j in actuated]),
        dof_adr=np.array([int(j.dofadr[0]) for j in actuated]),
        base_body=model.body(robot.base_link).id,
        imu_site=model.site("imu").id,
        floor_geom=model.geom("floor").id,
        foot_bodies=(model.body(robot.feet[0].link).id, model.body(robot.feet[1].link).id),
        ft_sites=(model.site("left_ft").id, model.site("right_ft").id) if ankle_ft else None,
        sensor_adr=sensor_adr,
    )
    return model, index
