"""Model terms of one tick, computed once with Pinocchio and shared by every task and constraint.

This is the hot path of every tick: one `computeAllTerms` pass, then only reads. Its RNEA pass runs with
a = 0, so the frame and COG accelerations read afterwards are the drifts J̇v. Only the frames asked for are
placed (`updateFramePlacement` each, which also returns the placement: reading `data.oMf[i]` back costs more
than placing the frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
LOCAL = pin.ReferenceFrame.LOCAL


@dataclass(slots=True)
class ContactFrameTerms:
    """A contact frame: placement, LOCAL Jacobian (6 x nv, [linear; angular]) and drift J̇v (a = 0)."""

    rotation: np.ndarray
    translation: np.ndarray
    jacobian: np.ndarray
    drift: np.ndarray


@dataclass(slots=True)
class OrientationFrameTerms:
    """A frame's rotation, world angular Jacobian (3 x nv), angular drift and angular velocity (world)."""

    rotation: np.ndarray
    jacobian: np.ndarray
    drift: np.ndarray
    angular_velocity: np.ndarray


@dataclass(slots=True)
class ModelTerms:
    """M(q) a + h(q, v) = Sᵀτ + Σ Jᵢᵀ fᵢ, and the centroidal quantities, at one (q, v)."""

    q: np.ndarray
    v: np.ndarray
    mass_matrix: np.ndarray
    nonlinear: np.ndarray
    com: np.ndarray
    com_velocity: np.ndarray
    com_jacobian: np.ndarray          # 3 x nv
    com_drift: np.ndarray             # J̇_com v
    centroidal_map: np.ndarray        # A_g, 6 x nv: h_g = A_g v = [linear; angular] momentum at the COG
    centroidal_drift: np.ndarray      # Ȧ_g v
    momentum: np.ndarray              # h_g
    contacts: dict[str, ContactFrameTerms]
    orientations: dict[str, OrientationFrameTerms]


class ModelTermsComputer:
    """Computes `ModelTerms` for one model and a fixed set of contact and orientation frames."""

    def __init__(self, model: pin.Model, contact_frames: tuple[str, ...],
                 orientation_frames: tuple[str, ...]) -> None:
        self.model = model
        self.data = model.createData()
        self.contact_ids = {name: model.getFrameId(name) for name in contact_frames}
        self.orientation_ids = {name: model.getFrameId(name) for name in orientation_frames}
        # views into `data` (pinocchio's arrays keep their memory; reading them through `data` costs more each
        # time than the copy itself): M (full and symmetric from the Python computeAllTerms, tested), h, COG,
        # its rate, its drift (a = 0), J_com, A_g and Ȧ_g
        d = self.data
        pin.computeAllTerms(model, d, pin.neutral(model), np.zeros(model.nv))
        self._views = (d.M, d.nle, d.com[0], d.vcom[0], d.acom[0], d.Jcom, d.Ag, d.dAg)

    def compute(self, q: np.ndarray, v: np.ndarray) -> ModelTerms:
        model, data = self.model, self.data
        pin.computeAllTerms(model, data, q, v)
        pin.centerOfMass(model, data, pin.KinematicLevel.ACCELERATION, False)
        M, nle, com, vcom, acom, Jcom, Ag, dAg = self._views
        contacts = {}
        for name, fid in self.contact_ids.items():
            placement = pin.updateFramePlacement(model, data, fid)
            contacts[name] = ContactFrameTerms(
                placement.rotation.copy(), placement.translation.copy(),
                pin.getFrameJacobian(model, data, fid, LOCAL),
                pin.getFrameAcceleration(model, data, fid, LOCAL).vector,
            )
        orientations = {}
        for name, fid in self.orientation_ids.items():
            orientations[name] = OrientationFrameTerms(
                pin.updateFramePlacement(model, data, fid).rotation.copy(),
                pin.getFrameJacobian(model, data, fid, LWA)[3:],
                pin.getFrameClassicalAcceleration(model, data, fid, LWA).angular,
                pin.getFrameVelocity(model, data, fid, LWA).angular,
            )
        centroidal_map = Ag.copy()
        return ModelTerms(q, v, M.copy(), nle.copy(), com.copy(), vcom.copy(), Jcom.copy(), acom.copy(),
                          centroidal_map, dAg @ v, centroidal_map @ v, contacts, orientations)


def compute_model_terms(model: pin.Model, data: pin.Data | None, q: np.ndarray, v: np.ndarray,
                        contact_frames: tuple[str, ...], orientation_frames: tuple[str, ...]) -> ModelTerms:
    """One-off `ModelTerms` (tests, tools); the controller keeps a `ModelTermsComputer` instead."""
    return ModelTermsComputer(model, contact_frames, orientation_frames).compute(q, v)
