"""What the arm's kinematic inaccuracy does to a point carried by the flange.

The robot profile states, per joint, how far the real arm may differ from its
URDF (``RobotProfile.kinematic_accuracy``, 1-sigma): each joint's origin (its
placement in the parent link: 3 positions, 3 small tilts) and its zero offset.
A point ``x_e`` fixed in the flange frame is, in the world,
``w = g_T_e(q; kappa) x_e``; here its first-order change per 1-sigma of every
parameter ``kappa``:

- origin of joint j, a small twist (d_rho, d_phi) in the frame F_j where the
  joint sits on its parent (before its own motion):
  ``dw = R_Fj d_rho + R_Fj (d_phi x y)``, y = w in F_j;
- zero offset of joint j: ``dw = a_j x (w - o_j) dq_j`` with a_j, o_j the
  joint's axis and origin in the world.

The flange's own mount on the last joint is left out on purpose: an error
there moves every contact with the flange, so the calibration absorbs it one
for one. The frame is the tool on the URDF's flange, which is what the robot
stack uses, and that it gets right.

The batch refinement pushes these through its normal equations (a
consider-covariance): the frame's covariance gains what these unknowns do to
it, and the residual level the fit should expect gains what it cannot absorb.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from tactcal.kinematics import ArmModel
from tactcal.profile import KinematicAccuracy


def _skew_rows(y: np.ndarray) -> np.ndarray:
    """[y]x for one 3-vector."""
    return np.array([[0.0, -y[2], y[1]], [y[2], 0.0, -y[0]], [-y[1], y[0], 0.0]])


class KinematicUncertainty:
    """Sensitivities of flange-carried points to the profile's kinematic parameters."""

    def __init__(self, arm: ArmModel, accuracy: KinematicAccuracy) -> None:
        self.arm = arm
        self.acc = accuracy
        self._model = arm.model
        self._data = arm.model.createData()

    @property
    def active(self) -> bool:
        a = self.acc
        return max(a.joint_origin_std_m, a.joint_origin_std_rad, a.joint_offset_std_rad) > 0.0

    @property
    def n_params(self) -> int:
        return 7 * self.arm.n

    def point_sensitivity(self, q: np.ndarray, x_e: np.ndarray) -> np.ndarray:
        """(M, 3, n_params): world displacement of ``x_e[i]`` (flange frame) at joints ``q[i]``
        per 1-sigma of each kinematic parameter."""
        model, data, acc = self._model, self._data, self.acc
        n, m = self.arm.n, len(q)
        fid = self.arm.flange_id
        # the placements per sample (the only per-sample Python), then every product at once
        R_F, p_F = np.empty((m, n, 3, 3)), np.empty((m, n, 3))
        Jw = np.empty((m, 6, n))
        R_E, p_E = np.empty((m, 3, 3)), np.empty((m, 3))
        parents = [model.parents[j] for j in range(1, n + 1)]
        placements = [model.jointPlacements[j] for j in range(1, n + 1)]
        for i in range(m):
            pin.computeJointJacobians(model, data, q[i])  # also the joint placements oMi
            pin.updateFramePlacements(model, data)
            g_T_e = data.oMf[fid]
            R_E[i], p_E[i] = g_T_e.rotation, g_T_e.translation
            Jw[i] = data.J
            for k in range(n):
                F = data.oMi[parents[k]] * placements[k]
                R_F[i, k], p_F[i, k] = F.rotation, F.translation
        w = np.einsum("mij,mj->mi", R_E, x_e) + p_E  # the points in the world
        y = np.einsum("mkji,mkj->mki", R_F, w[:, None, :] - p_F)  # in each F_j
        G = np.zeros((m, 3, 7, n))
        G[:, :, 0:3, :] = (R_F * acc.joint_origin_std_m).transpose(0, 2, 3, 1)
        # R_F (d_phi x y) = -R_F [y]x d_phi
        sk = np.zeros((m, n, 3, 3))
        sk[..., 0, 1], sk[..., 0, 2] = -y[..., 2], y[..., 1]
        sk[..., 1, 0], sk[..., 1, 2] = y[..., 2], -y[..., 0]
        sk[..., 2, 0], sk[..., 2, 1] = -y[..., 1], y[..., 0]
        tilt = -np.einsum("mkij,mkjl->mkil", R_F, sk) * acc.joint_origin_std_rad
        G[:, :, 3:6, :] = tilt.transpose(0, 2, 3, 1)
        # the joint's world twist at the world origin: point velocity v + w x p
        v = Jw[:, :3, :] + np.cross(Jw[:, 3:, :], w[:, :, None], axis=1)
        G[:, :, 6, :] = v * acc.joint_offset_std_rad
        return G.transpose(0, 1, 3, 2).reshape(m, 3, 7 * n)
