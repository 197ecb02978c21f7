"""Tactile servoing (paper Eq. 2 plus the primitives' feed-forward) and the joint command.

The servo turns a :class:`ServoGoal` into a flange twist in world axes:

- force: ``v_n = k_stiff (f_des - f) n`` along the current normal estimate
  (Eq. 2); with no contact f = 0, so the pad approaches the tip slowly;
- contact position: to move the contact by dc on the pad the pad must move by
  -dc (the tip is fixed), so ``v_t = -k_c (c_goal - c)`` in the pad's plane;
- feed-forward of the primitive: a pad velocity in its plane (EP1, EP2) and
  an angular velocity about the flange's axes (EP3);
- pivot: while rotating, the flange also translates by ``-w x (x_c - p_e)``
  so that the estimated contact point x_c stands still; the better the
  estimate, the less the contact wanders (the self-learning part).

Over the profile's Cartesian speed caps the whole twist is scaled down, not
its linear and angular parts each on their own, so a pivot stays a pivot.

Then damped least squares gives joint velocities, integrated on the previous
command and bounded by acceleration, velocity and position limits.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tactcal.kinematics import ArmModel, bound_command, dls_velocity
from tactcal.perception.tactile import Contact
from tactcal.profile import RobotProfile, ServoParams


@dataclass
class ServoGoal:
    v_s: np.ndarray = field(default_factory=lambda: np.zeros(2))  # pad velocity in its plane
    w_e: np.ndarray = field(default_factory=lambda: np.zeros(3))  # flange frame, rad/s
    c_goal: np.ndarray | None = None  # contact goal on the pad (sensor frame, m)
    k_c: float = 0.0  # 1/s
    pivot: bool = False
    force: bool = True  # hold f_des along the normal
    v_n: float = 0.0  # extra speed along the normal (negative: away from the tip)


class TactileServo:
    def __init__(self, arm: ArmModel, robot: RobotProfile, params: ServoParams,
                 compliance_m_per_n: float = 0.0) -> None:
        self.arm = arm
        self.compliance = compliance_m_per_n
        self.robot = robot
        self.p = params
        self.q_cmd: np.ndarray | None = None
        self.dq = np.zeros(arm.n)
        self.q_rest: np.ndarray | None = None
        self._twist = np.zeros(6)

    def reset(self, q: np.ndarray) -> None:
        """Start from ``q``, at rest: the position the robot holds (no jump)."""
        self.q_cmd = np.array(q, float)
        self.dq = np.zeros(self.arm.n)
        if self.q_rest is None:
            self.q_rest = self.q_cmd.copy()

    def twist(self, g_T_e: np.ndarray, e_R_s: np.ndarray, r_es: np.ndarray, contact: Contact,
              goal: ServoGoal) -> np.ndarray:
        R_e, p_e = g_T_e[:3, :3], g_T_e[:3, 3]
        g_R_s = R_e @ e_R_s
        v = np.zeros(3)
        if goal.force:
            f = contact.force_n if contact.found else 0.0
            v += self.p.k_stiff_m_s_n * (self.p.f_des_n - f) * g_R_s[:, 2]
        v += goal.v_n * g_R_s[:, 2]
        v += g_R_s[:, :2] @ goal.v_s
        if goal.c_goal is not None and contact.found:
            v -= goal.k_c * (g_R_s[:, :2] @ (goal.c_goal - contact.xy))
        w = R_e @ goal.w_e
        if goal.pivot:
            # the tip sits compliance * f deep in the foam, under the pad's surface
            c = (np.array([contact.x, contact.y, -self.compliance * contact.force_n])
                 if contact.found else np.zeros(3))
            x_c = p_e + R_e @ (r_es + e_R_s @ c)
            d = x_c - p_e
            v -= (w[1] * d[2] - w[2] * d[1], w[2] * d[0] - w[0] * d[2], w[0] * d[1] - w[1] * d[0])
        # one scale for the whole twist: its direction is kept, and with it the pivot (a
        # translation slowed apart from its rotation would drag the contact over the pad)
        lin, ang = np.linalg.norm(v), np.linalg.norm(w)
        scale = min(1.0, self.robot.max_linear_speed_m_s / lin if lin > 0 else 1.0,
                    self.robot.max_angular_speed_rad_s / ang if ang > 0 else 1.0)
        self._twist[:3], self._twist[3:] = v * scale, w * scale
        return self._twist

    def step(self, J: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
        """Next joint command for a twist (J at the measured joints)."""
        dq = dls_velocity(J, self.q_cmd, twist, q_rest=self.q_rest)
        q, self.dq, _ = bound_command(self.q_cmd + dq * dt, self.q_cmd, self.dq, dt,
                                      self.arm.limits)
        self.q_cmd = q
        return q
