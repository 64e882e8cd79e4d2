"""Model mismatch: the simulated robot is not the controller's model.

Per link b with mass m_b: m_b ← k_b m_b and its inertia I_b ← k_b I_b (the same shape, scaled), its COM
moved by c_b in the link frame; a payload of p kg added to one link at its COM (its inertia unchanged: a
point mass there); the floor's and the robot's sliding friction set to μ (MuJoCo takes the larger of a
pair's, so both are set). The controller keeps the robot file's masses: it never learns of any of it.
Links are the bodies of the world that have mass (`massive_links`).
"""

from __future__ import annotations

import mujoco
import numpy as np


def massive_links(model: mujoco.MjModel) -> tuple[str, ...]:
    """The names of the robot's bodies with mass, in body order (the world body excluded)."""
    return tuple(model.body(b).name for b in range(1, model.nbody) if model.body_mass[b] > 0.0)


def apply_masses(model: mujoco.MjModel, links: tuple[str, ...], mass_scale: np.ndarray | None,
                 com_offset: np.ndarray | None, payload_body: str | None, payload_kg: float) -> None:
    """Change the links' masses, inertias and COMs and add the payload, then recompute the model's constants
    (subtree masses, inverse weights) as the compiler does."""
    ids = np.array([model.body(name).id for name in links], dtype=int)
    if mass_scale is not None:
        model.body_mass[ids] *= mass_scale
        model.body_inertia[ids] *= mass_scale[:, None]
    if com_offset is not None:
        model.body_ipos[ids] += com_offset
    if payload_body is not None and payload_kg != 0.0:
        body = model.body(payload_body).id
        mass = model.body_mass[body] + payload_kg
        if not mass > 0.0:
            raise ValueError(f"model.payload_kg {payload_kg:g} leaves {payload_body} with mass {mass:g} kg; "
                             "a link's mass must stay positive")
        model.body_mass[body] = mass
    mujoco.mj_setConst(model, mujoco.MjData(model))


def set_floor_friction(model: mujoco.MjModel, friction: float) -> None:
    """Sliding friction μ of every geom that collides (floor and robot)."""
    colliding = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    model.geom_friction[colliding, 0] = friction
