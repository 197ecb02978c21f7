"""The arm's kinematics from its profile's URDF (Pinocchio).

Only the profile's joints move; every other joint of the URDF (fingers, for
instance) is locked at zero. Twists are ``(v, w)`` in the world frame, taken at
the flange's origin (Pinocchio's LOCAL_WORLD_ALIGNED).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from tactcal.jit import kernel
from tactcal.profile import ProfileError, RobotProfile


@dataclass(frozen=True, slots=True)
class JointLimits:
    """What any joint command must respect (margins already applied)."""

    lower: np.ndarray
    upper: np.ndarray
    v_max: float  # rad/s, every joint
    a_max: float  # rad/s^2, every joint


# the flange Jacobian's smallest singular value at home_q (m or rad per rad): the profiles'
# homes have 0.2, a stretched arm 0
MIN_HOME_SIGMA = 0.05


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
        if self.model.frames[self.flange_id].parentJoint == 0:
            raise ProfileError(f"{profile.where}: flange_link: '{profile.flange_link}' is fixed "
                               "to the arm's base (no joint moves it): name the link the tool is "
                               "mounted on")
        home = np.asarray(profile.home_q, float)
        for name, v, a, b in zip(profile.joints, home, lo, hi, strict=True):
            if not a <= v <= b:  # the simulated arm starts here; outside, nothing can move it
                raise ProfileError(f"{profile.where}: home_q: {name} at {v:g} rad "
                                   f"is outside its limits less the margin (allowed: {a:.4g} "
                                   f"<= value <= {b:.4g} rad)")
        self._J = np.zeros((6, self.n))
        # at a singular home (a stretched arm) some flange motion needs unbounded joint speed:
        # the primitives' first goal would never be reached, and the object be blamed
        sigma = float(np.linalg.svd(self.fk_jacobian(home)[1], compute_uv=False)[-1])
        if sigma < MIN_HOME_SIGMA:
            raise ProfileError(f"{profile.where}: home_q: the arm is singular there (the "
                               f"flange Jacobian's smallest singular value is {sigma:.2g}, at "
                               f"least {MIN_HOME_SIGMA:g} needed): some tool motion needs "
                               "unbounded joint speed; bend the elbow and wrist away from "
                               "straight")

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


class FlangePose:
    """``q -> g_T_e`` of a robot profile, as a value: it pickles as the profile's settings and
    folder (the profile's model is made at run time: it does not pickle), and builds its
    :class:`ArmModel` on its first call, where it is called (a recording's writer, in its
    thread or its process: Pinocchio data is not shared with the control loop)."""

    def __init__(self, profile: RobotProfile) -> None:
        self.profile = profile
        self._arm: ArmModel | None = None

    def __getstate__(self) -> dict:
        return {"robot": self.profile.model_dump(), "dir": self.profile._dir}

    def __setstate__(self, state: dict) -> None:
        from tactcal.profile import validate_profile

        self.profile = validate_profile("robot", state["robot"])
        object.__setattr__(self.profile, "_dir", state["dir"])  # as the loader sets it
        self._arm = None

    def __call__(self, q: np.ndarray) -> np.ndarray:
        if self._arm is None:
            self._arm = ArmModel(self.profile)
        return self._arm.fk(q)


def dls_velocity(J: np.ndarray, q: np.ndarray, twist: np.ndarray, damping: float = 0.02,
                 q_rest: np.ndarray | None = None, k_rest: float = 0.2) -> np.ndarray:
    """Joint velocity for a flange twist ``(v, w)`` by damped least squares.

    ``dq = J^T (J J^T + d^2 I)^-1 twist``; the redundant direction pulls gently
    towards ``q_rest`` (the start pose), so a long run does not drift towards
    the joint limits.
    """
    J = np.ascontiguousarray(J, dtype=np.float64)
    twist = np.ascontiguousarray(twist, dtype=np.float64)
    q = np.ascontiguousarray(q, dtype=np.float64)
    if q_rest is None:
        return _dls(J, q, twist, float(damping), q, 0.0)
    return _dls(J, q, twist, float(damping), np.ascontiguousarray(q_rest, dtype=np.float64),
                float(k_rest))


@kernel
def _dls(J, q, twist, damping, q_rest, k_rest):
    """dls_velocity's arithmetic; k_rest = 0: no null-space term. A Cholesky solve of the
    damped 6 x 6 (it is positive definite), for the task and the projector at once.

    Plain loops, no matrix products: at 6 x 7 they run as fast as BLAS, and they compile in
    a fraction of the time (a fresh install's first run compiles every kernel)."""
    m, n = J.shape
    A = np.empty((m, m))  # J J^T + d^2 I
    for i in range(m):
        for j in range(m):
            s = 0.0
            for k in range(n):
                s += J[i, k] * J[j, k]
            A[i, j] = s
        A[i, i] += damping * damping
    L = np.zeros((m, m))  # A = L L^T
    for i in range(m):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = np.sqrt(s) if i == j else s / L[j, j]
    z = np.empty(n)
    for k in range(n):
        z[k] = k_rest * (q_rest[k] - q[k])
    B = np.empty((m, 2))
    for i in range(m):
        s = 0.0
        for k in range(n):
            s += J[i, k] * z[k]
        B[i, 0] = twist[i]
        B[i, 1] = s
    for c in range(2):  # forward then back substitution
        for i in range(m):
            s = B[i, c]
            for k in range(i):
                s -= L[i, k] * B[k, c]
            B[i, c] = s / L[i, i]
        for i in range(m - 1, -1, -1):
            s = B[i, c]
            for k in range(i + 1, m):
                s -= L[k, i] * B[k, c]
            B[i, c] = s / L[i, i]
    dq = np.empty(n)
    for k in range(n):
        s = z[k]
        for i in range(m):
            s += J[i, k] * (B[i, 0] - B[i, 1])
        dq[k] = s
    return dq


def bound_command(q_next: np.ndarray, q_prev: np.ndarray, dq_prev: np.ndarray, dt: float,
                  limits: JointLimits) -> tuple[np.ndarray, np.ndarray, bool]:
    """Bound a joint command by acceleration, velocity and position limits.

    Returns the bounded command, its velocity, and whether anything was cut.
    The whole step is scaled (not each joint alone) so the direction of the
    motion is kept; the position clamp comes last and always holds.
    """
    q, dq, cut = _bound(np.asarray(q_next, dtype=np.float64), np.asarray(q_prev, np.float64),
                        np.asarray(dq_prev, np.float64), float(dt), limits.lower, limits.upper,
                        float(limits.v_max), float(limits.a_max))
    return q, dq, bool(cut)


@kernel
def _bound(q_next, q_prev, dq_prev, dt, lower, upper, v_max, a_max):
    n = q_next.shape[0]
    dq = (q_next - q_prev) / dt
    cut = False
    a_lim = a_max * dt
    peak = 0.0
    for i in range(n):
        peak = max(peak, abs(dq[i] - dq_prev[i]))
    if peak > a_lim:
        s = a_lim / peak
        for i in range(n):
            dq[i] = dq_prev[i] + (dq[i] - dq_prev[i]) * s
        cut = True
    peak = 0.0
    for i in range(n):
        peak = max(peak, abs(dq[i]))
    if peak > v_max:
        s = v_max / peak
        for i in range(n):
            dq[i] *= s
        cut = True
    q = q_prev + dq * dt
    clamped = np.minimum(np.maximum(q, lower), upper)
    for i in range(n):
        if clamped[i] != q[i]:  # NaN too: a command that is not a number is cut
            cut = True
            dq = (clamped - q_prev) / dt
            break
    return clamped, dq, cut
