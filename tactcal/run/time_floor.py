"""The least robot time the exploration targets allow under the physical bounds: the floor.

Under the information model the stop rules use (:mod:`tactcal.estimators.information`): a
contact sample has the error ``sigma`` (the centroid's bias and the foam depth's uncertainty at
``f_des``), and of the samples only one per ``correlation_s``, or per taxel pitch the contact
travels on the pad, counts as independent. So at most

    nu = 1 / correlation_s + v_max / pitch

independent samples come per second, ``v_max`` the fastest the contact may move on the pad
(the arm's linear speed cap: the pad moves at the flange's speed at the contact).

- Rotation (the translation taken as known): a sample's information about a tilt of the pad
  is its contact's squared distance from the contacts' mean, across the tilt's axis; the worst
  direction gets at most half the sum over both in-plane axes, and on a pad whose usable half
  width (inside ``ep1.border_m``) is ``h`` no spread of contacts has a variance above ``h^2``
  per axis. So the worst rotation information grows at most at ``nu h^2 / sigma^2`` per second.
- Translation (the rotation known): a sample's information is ``(R_e - mean R_e)^T (...)``,
  whose trace is ``2 theta^2`` for a flange turned by ``theta`` from the mean pose; the worst
  direction gets at most a third of the trace. Within a time ``T`` a flange turning at most
  ``omega`` per second strays at most ``omega T / 2`` from its mean pose, so the worst
  translation information after ``T`` is at most ``(2/3) nu T (omega T / 2)^2 / sigma^2``;
  starting from rest with an angular acceleration of at most ``alpha`` it turns through at
  most ``alpha T^2 / 4``, which takes the place of ``omega T`` where smaller. ``omega`` and
  ``alpha`` are the arm's angular speed cap, and no more than the joints' speed (T1's where
  the profile has it) and acceleration bounds allow about the best axis at the arm's home
  pose, pivoting about a contact where the tool would put it.

Both blocks fill at once at best, so exploring takes at least the longer of the two times; the
phases around it add their least: settle (the force held for ``settle_steady_s``), EP1 (two
taxel pitches, enough for an angle, at the linear cap), the retreat (2 cm at the cap). The
person's teach-in is not the robot's to shorten and is not in the floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tactcal.kinematics import ArmModel, dls_velocity
from tactcal.profile import ProcedureProfile, RobotProfile, SensorProfile, joint_speed_bound

RETREAT_M = 0.02  # the retreat's distance off the tip (tactcal.run.primitives.Retreat)


@dataclass(frozen=True)
class TimeFloor:
    rotation_s: float
    translation_s: float
    fixed_s: float  # settle, EP1, retreat at their least
    omega_rad_s: float  # the fastest roll the bounds allow
    alpha_rad_s2: float  # ... and its fastest change
    samples_per_s: float  # independent samples per second at most

    @property
    def total_s(self) -> float:
        """Teach-in excluded."""
        return max(self.rotation_s, self.translation_s) + self.fixed_s

    def describe(self) -> str:
        return (f"floor {self.total_s:.1f} s besides teach-in: exploring "
                f"{max(self.rotation_s, self.translation_s):.1f} s (rotation "
                f"{self.rotation_s:.1f} s, translation {self.translation_s:.1f} s at "
                f"{self.samples_per_s:.0f} independent samples/s, rolls at most "
                f"{self.omega_rad_s:.2f} rad/s), settle, EP1 and retreat {self.fixed_s:.1f} s")


def best_roll_rate(robot: RobotProfile, arm: ArmModel, lever_m: float) -> tuple[float, float]:
    """The fastest roll (rad/s) and its fastest change (rad/s^2) about any flange axis at the
    home pose, pivoting about a point ``lever_m`` out along the flange's z axis, that keep
    every joint within its speed bound (T1's where the profile has it) and acceleration bound
    and the arm within its angular speed cap."""
    q = np.asarray(robot.home_q, float)
    g_T_e, J = arm.fk_jacobian(q)
    R_e = g_T_e[:3, :3]
    v_joint = min(arm.limits.v_max, joint_speed_bound(robot))
    d = R_e @ np.array([0.0, 0.0, lever_m])
    best, best_acc = 0.0, 0.0
    rng = np.random.default_rng(0)  # a fixed spread of axes: the floor is the same every time
    axes = np.vstack([np.eye(3), rng.normal(size=(200, 3))])
    for a in axes / np.linalg.norm(axes, axis=1)[:, None]:
        w = R_e @ a
        dq = np.abs(dls_velocity(J, q, np.concatenate([-np.cross(w, d), w])))
        if dq.max() > 0:
            best = max(best, v_joint / float(dq.max()))
            best_acc = max(best_acc, arm.limits.a_max / float(dq.max()))
    return min(best, robot.max_angular_speed_rad_s), best_acc


def time_floor(robot: RobotProfile, sensor: SensorProfile, procedure: ProcedureProfile,
               arm: ArmModel | None = None, lever_m: float = 0.15) -> TimeFloor:
    """The floor for these profiles (see the module). ``lever_m``: the flange-to-contact
    distance assumed for the best roll (a tool held in a hand: 0.1-0.2 m)."""
    pp, sp = procedure, sensor
    e = pp.explore
    t_tra, t_rot = (min(e.target_std_translation_m, pp.quality.max_std_translation_m),
                    min(e.target_std_rotation_rad, pp.quality.max_std_rotation_rad))
    depth = sp.compliance_m_per_n * pp.servo.f_des_n
    sigma2 = 2.0 * sp.centroid_bias_m**2 + (sp.compliance_rel_error * depth) ** 2
    v_max = robot.max_linear_speed_m_s
    nu = 1.0 / e.correlation_s + v_max / sp.pitch_m
    h = float(min(sp.size_m) / 2.0 - pp.ep1.border_m)
    rotation_s = (sigma2 / t_rot**2) / (nu * h * h)
    omega, alpha = best_roll_rate(robot, arm or ArmModel(robot), lever_m)

    def short(T: float) -> bool:  # (2/3) nu T (turn / 2)^2 / sigma^2 < 1 / t_tra^2
        turn = min(omega * T, alpha * T * T / 4.0)
        return (2.0 / 3.0) * nu * T * (turn / 2.0) ** 2 / sigma2 < 1.0 / t_tra**2

    lo, hi = 0.0, 1.0
    while short(hi):
        lo, hi = hi, 2.0 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if short(mid) else (lo, mid)
    translation_s = hi
    fixed_s = (e.settle_steady_s + 2.0 * sp.pitch_m / v_max + RETREAT_M / v_max)
    return TimeFloor(float(rotation_s), float(translation_s), float(fixed_s), float(omega),
                     float(alpha), float(nu))
