"""The arm's kinematics from its profile's URDF (Pinocchio).

Only the profile's joints move; every other joint of the URDF (fingers, for
instance) is locked at zero. Twists are ``(v, w)`` in the world frame, taken at
the flange's origin (Pinocchio's LOCAL_WORLD_ALIGNED).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from tactcal.profile import ProfileError, RobotProfile


@dataclass(frozen=True, slots=True)
class JointLimits:
    """What any joint command must respect (margins already applied)."""

    lower: np.ndarray
    upper: np.ndarray
    v_max: float  # rad/s, every joint
    a_max: float  # rad/s^2, every joint


class ArmModel:
    """Forward kinematics, Jacobian and a bounded differential IK step."""

    def __init__(self, profile: RobotProfile) -> None:
        self.profile = profile
        try:
            full = pin.buildModelFromUrdf(str(profile.urdf_path()))
        except (RuntimeError, ValueError) as exc:
            raise ProfileError(f"robot profile '{profile.name}': URDF does not load ({exc})") from None
        missing = [j for j in profile.joints if not full.existJointName(j)]
        if missing:
            raise ProfileError(f"robot profile '{profile.name}': joints: not in the URDF: {missing}")
        lock = [full.getJointId(n) for n in full.names[1:] if n not in profile.joints]
        self.model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
        if list(self.model.names[1:]) != list(profile.joints):
            raise ProfileError(
                f"robot profile '{profile.name}': joints: must list the URDF's movable joints in "
                f"chain order {list(self.model.names[1:])}"
            )
        if not self.model.existFrame(profile.flange_link):
            raise ProfileError(
                f"robot profile '{profile.name}': flange_link: no link '{profile.flange_link}'"
            )
        self.data = self.model.createData()
        self.flange_id = self.model.getFrameId(profile.flange_link)
        self.n = self.model.nq
        m = profile.joint_limit_margin_rad
        lo = np.asarray(self.model.lowerPositionLimit, float) + m
        hi = np.asarray(self.model.upperPositionLimit, float) - m
        if np.any(lo >= hi):
            raise ProfileError(f"robot profile '{profile.name}': joint_limit_margin_rad too large")
        self.limits = JointLimits(lo, hi, profile.max_joint_velocity_rad_s,
                                  profile.max_joint_acceleration_rad_s2)
        self._J = np.zeros((6, self.n))

    def fk(self, q: np.ndarray) -> np.ndarray:
        """``g_T_e``: the flange pose in the world (URDF base) frame."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.flange_id].homogeneous

    def fk_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``g_T_e`` and the 6 x n Jacobian (v, w) in world axes at the flange."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        J = pin.getFrameJacobian(self.model, self.data, self.flange_id,
                                 pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return self.data.oMf[self.flange_id].homogeneous, J

    def ik_velocity(self, q: np.ndarray, twist: np.ndarray, damping: float = 0.02,
                    q_rest: np.ndarray | None = None, k_rest: float = 0.2) -> np.ndarray:
        """Joint velocity for a flange twist by damped least squares (see :func:`dls_velocity`)."""
        _, J = self.fk_jacobian(q)
        return dls_velocity(J, q, twist, damping, q_rest, k_rest)


def dls_velocity(J: np.ndarray, q: np.ndarray, twist: np.ndarray, damping: float = 0.02,
                 q_rest: np.ndarray | None = None, k_rest: float = 0.2) -> np.ndarray:
    """Joint velocity for a flange twist ``(v, w)`` by damped least squares.

    The redundant direction pulls gently towards ``q_rest`` (the start pose),
    so a long run does not drift towards the joint limits.
    """
    JJt = J @ J.T
    JJt.flat[::7] += damping**2
    if q_rest is None:
        return J.T @ np.linalg.solve(JJt, twist)
    # one solve for both the task and the null-space projector of the damped pseudo-inverse
    z = k_rest * (q_rest - q)
    sol = np.linalg.solve(JJt, np.column_stack([twist, J @ z]))
    return J.T @ sol[:, 0] + z - J.T @ sol[:, 1]


def bound_command(q_next: np.ndarray, q_prev: np.ndarray, dq_prev: np.ndarray, dt: float,
                  limits: JointLimits) -> tuple[np.ndarray, np.ndarray, bool]:
    """Bound a joint command by acceleration, velocity and position limits.

    Returns the bounded command, its velocity, and whether anything was cut.
    The whole step is scaled (not each joint alone) so the direction of the
    motion is kept; the position clamp comes last and always holds.
    """
    dq = (q_next - q_prev) / dt
    cut = False
    dv = dq - dq_prev
    a_lim = limits.a_max * dt
    peak = np.max(np.abs(dv)) if dv.size else 0.0
    if peak > a_lim:
        dq = dq_prev + dv * (a_lim / peak)
        cut = True
    peak = np.max(np.abs(dq)) if dq.size else 0.0
    if peak > limits.v_max:
        dq = dq * (limits.v_max / peak)
        cut = True
    q = q_prev + dq * dt
    clamped = np.clip(q, limits.lower, limits.upper)
    if np.any(clamped != q):
        cut = True
        dq = (clamped - q_prev) / dt
    return clamped, dq, cut
