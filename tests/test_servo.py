"""The servo's twist: speed caps scale it whole, so a pivot stays a pivot."""

from __future__ import annotations

import numpy as np

from tactcal.kinematics import ArmModel
from tactcal.perception.tactile import Contact
from tactcal.run.servo import ServoGoal, TactileServo


def test_capped_pivot_keeps_the_contact_point_still(profiles):
    rp, sp, pp = profiles
    rp = rp.model_copy(update={"max_linear_speed_m_s": 0.005, "max_angular_speed_rad_s": 1.0})
    servo = TactileServo(ArmModel(rp), rp, pp.servo, sp.compliance_m_per_n)
    g_T_e = np.eye(4)
    e_R_s, r_es = np.eye(3), np.array([0.0, 0.0, 0.2])  # a long tool: the pivot needs speed
    contact = Contact(True, 100.0, pp.servo.f_des_n, 0.0, 0.0, 9, 20.0)
    goal = ServoGoal(w_e=np.array([0.3, 0.0, 0.0]), pivot=True)
    tw = servo.twist(g_T_e, e_R_s, r_es, contact, goal)
    v, w = tw[:3], tw[3:]
    assert np.linalg.norm(v) <= 0.005 + 1e-12  # the cap binds ...
    assert np.linalg.norm(w) < 0.3 - 1e-6  # ... and slows the rotation with it
    x_c = r_es + np.array([0.0, 0.0, -sp.compliance_m_per_n * contact.force_n])
    assert np.linalg.norm(v + np.cross(w, x_c)) < 1e-12  # the contact point stands still
