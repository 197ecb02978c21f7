"""Active exploration (issue: twenty seconds): each motion chosen by the information it adds
per second, every one inside the profile's bounds; the floor the bounds set."""

from __future__ import annotations

import numpy as np
import pytest

from tactcal.estimators.information import InformationMonitor, sample_terms
from tactcal.frames import exp_so3, log_so3
from tactcal.kinematics import ArmModel, dls_velocity
from tactcal.profile import load_procedure, load_robot, load_sensor
from tactcal.run.exploration import CANDIDATE_AXES, ExplorationPlanner, PlannerState, axis_name
from tactcal.run.time_floor import time_floor

SIGMA = 1.45e-4


def _monitor(n: int = 200, seed: int = 0, roll: bool = True) -> InformationMonitor:
    rng = np.random.default_rng(seed)
    mon = InformationMonitor(0.5, 0.005)
    for _ in range(n):
        R_e = exp_so3(rng.normal(0.0, 0.05, 3)) if roll else np.eye(3)
        c = np.array([rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), -3e-4])
        mon.add(R_e, c, np.eye(3), SIGMA, spacing_s=0.1, spacing_m=0.0)
    return mon


def test_a_prediction_is_what_adding_the_same_samples_gives():
    mon = _monitor()
    rng = np.random.default_rng(3)
    R_e = np.array([exp_so3(rng.normal(0.0, 0.1, 3)) for _ in range(40)])
    c = np.column_stack([rng.uniform(-0.02, 0.02, (40, 2)), np.full(40, -3e-4)])
    e_R_s = exp_so3(np.array([0.2, -0.1, 0.4]))
    w = np.array([mon.weight(SIGMA, 0.1, 0.002)] * 40)
    predicted = InformationMonitor.predicted(mon.sums(), sample_terms(R_e, c, e_R_s, w))
    # the monitor linearises every sample at the estimate it is given: re-add all at e_R_s
    again = InformationMonitor(0.5, 0.005)
    for k in range(mon.samples):  # the samples so far, as they were summed
        again._A[k], again._b[k], again._w[k] = mon._A[k], mon._b[k], mon._w[k]
    again.samples = mon.samples
    for Re, ci in zip(R_e, c, strict=True):
        again.add(Re, ci, e_R_s, SIGMA, spacing_s=0.1, spacing_m=0.002)
    assert np.allclose(predicted, again.information(), rtol=1e-9,
                       atol=1e-9 * np.abs(predicted).max())


def _planner(pp=None, faulty_xy=np.zeros((0, 2))) -> ExplorationPlanner:
    rp, sp = load_robot("lwr4plus"), load_sensor("myrmex16")
    pp = pp or load_procedure("default")
    return ExplorationPlanner(rp, sp, pp, ArmModel(rp), _monitor(roll=False),
                              (pp.explore.target_std_translation_m,
                               pp.explore.target_std_rotation_rad),
                              lambda: (faulty_xy, 2.0 * sp.pitch_m))


def _state(planner: ExplorationPlanner, q=None, xy=(0.0, 0.0)) -> PlannerState:
    rp = planner.robot
    q = np.asarray(rp.home_q if q is None else q, float)
    g_T_e = planner.arm.fk(q).copy()
    e_R_s = exp_so3(np.array([np.pi, 0.0, 0.0]))  # the pad facing back along the flange's z
    return PlannerState(q, g_T_e, e_R_s, np.array([0.0, 0.03, 0.15]), np.asarray(xy, float))


def test_the_weakest_translation_direction_gets_the_roll_across_it():
    """Rolls about z so far pin x and y and leave z (the flange's) unpinned: the roll chosen
    is about an axis across z, x or y or between them."""
    planner = _planner()
    for th in np.linspace(0.0, 0.25, 120):  # rolls so far: about z
        planner.monitor.add(exp_so3(np.array([0.0, 0.0, th])), np.array([0.0, 0.0, -3e-4]),
                            np.eye(3), SIGMA, 0.5, 0.0)
    roll = planner.next_roll(0.0, _state(planner))
    assert roll is not None
    assert abs(roll.axis[2]) < 0.75, axis_name(roll.axis)  # z pinned only by rolls across it
    d = planner.decisions[-1]
    assert d.kind == "roll" and d.gain_nats > 0 and d.std_after < d.std_before


@pytest.mark.parametrize("pose", ["home", "near_limit"])
def test_every_roll_chosen_keeps_inside_the_bounds(pose):
    """The rate against the roll amplitude, the angular and linear caps, T1's joint speed, the
    joints' acceleration and their travel inside the limits on the side the swing goes."""
    planner = _planner()
    rp, arm = planner.robot, planner.arm
    q = np.asarray(rp.home_q, float)
    if pose == "near_limit":  # the wrist a few degrees inside its margin
        q = q.copy()
        q[5] = arm.limits.upper[5] - 0.05
    s = _state(planner, q)
    v_t1 = rp.fri.t1_max_joint_velocity_rad_s
    for period in (2.0, 4.0, 8.0):
        for axis in CANDIDATE_AXES:
            for rate, _bound in planner._rate_bounds(axis, s, period):
                r = abs(rate)
                assert r <= planner.procedure.ep3.amplitude_rad_s + 1e-12
                assert r <= rp.max_angular_speed_rad_s + 1e-12
                R_e = s.g_T_e[:3, :3]
                d = R_e @ (s.r_es + s.e_R_s @ np.array([0.0, 0.0, -planner.depth]))
                w = R_e @ axis * rate
                twist = np.concatenate([-np.cross(w, d), w])
                assert np.linalg.norm(twist[:3]) + planner.roll_slide_speed \
                    <= rp.max_linear_speed_m_s + 1e-12
                _, J = arm.fk_jacobian(q)
                dq = dls_velocity(J, q, twist)
                assert np.abs(dq).max() <= v_t1 + 1e-9  # T1's joint speed
                assert np.abs(dq).max() * 2 * np.pi / period <= arm.limits.a_max + 1e-9
                swing = q + dq * period / np.pi  # the farthest the cycle turns the joints
                assert np.all(swing <= arm.limits.upper + 1e-9)
                assert np.all(swing >= arm.limits.lower - 1e-9)


def test_every_slide_goal_is_inside_the_border_and_off_faulty_taxels():
    sp = load_sensor("myrmex16")
    pp = load_procedure("default")
    half = np.array(sp.size_m) / 2.0 - pp.ep1.border_m
    bad = np.array([[0.025, 0.025]])  # a dead taxel at the square's corner
    planner = _planner(faulty_xy=bad)
    s = _state(planner)
    goals = []
    for _ in range(12):
        g = planner.next_goal(0.0, s)
        if g is None:
            break
        goals.append(g)
        s.contact_xy = g
    assert goals
    for g in goals:
        assert np.all(np.abs(g) <= half + 1e-12)
        assert np.linalg.norm(g - bad[0]) > 2.0 * sp.pitch_m  # its contacts would not count


def test_the_rolls_and_slides_end_when_the_targets_are_met():
    planner = _planner()
    assert planner.known() == (False, False)
    mon = planner.monitor
    rng = np.random.default_rng(1)
    for _ in range(4000):  # rolls about every axis, contacts all over the pad
        R_e = exp_so3(rng.normal(0.0, 0.15, 3))
        c = np.array([*rng.uniform(-0.025, 0.025, 2), -3e-4])
        mon.add(R_e, c, np.eye(3), SIGMA, 0.5, 0.0)
    assert planner.known() == (True, True)
    s = _state(planner)
    assert planner.next_roll(0.0, s) is None and planner.next_goal(0.0, s) is None


def test_the_floor_is_what_the_bounds_allow():
    """The floor falls with a faster arm and rises with a tighter target (it is computed, not
    a constant), and its parts are what the module's bounds give."""
    rp, sp, pp = load_robot("lwr4plus"), load_sensor("myrmex16"), load_procedure("default")
    f = time_floor(rp, sp, pp)
    nu = 1.0 / pp.explore.correlation_s + rp.max_linear_speed_m_s / sp.pitch_m
    assert f.samples_per_s == pytest.approx(nu)
    h = sp.size_m[0] / 2.0 - pp.ep1.border_m
    sigma2 = 2.0 * sp.centroid_bias_m**2 + (sp.compliance_rel_error * sp.compliance_m_per_n
                                             * pp.servo.f_des_n) ** 2
    assert f.rotation_s == pytest.approx(sigma2 / pp.explore.target_std_rotation_rad**2
                                         / (nu * h * h))
    assert f.omega_rad_s <= rp.max_angular_speed_rad_s
    tight = time_floor(rp, sp, load_procedure("default",
                                              ["explore.target_std_translation_m=1e-4"]))
    assert tight.translation_s > f.translation_s
    slow = rp.model_copy(update={"max_angular_speed_rad_s": 0.05})
    assert time_floor(slow, sp, pp).translation_s > f.translation_s
    assert "floor" in f.describe()


def test_a_whole_run_keeps_every_motion_inside_the_bounds():
    """One simulated calibration with active exploration: every commanded joint speed within
    T1's (the profile's fri.t1_max_joint_velocity_rad_s), every joint inside its limits with
    the profile's margin, the commanded acceleration within the profile's inside each
    primitive, the flange within its angular and linear speed caps, the contact inside the
    pad's border and the force under its cap; and the run is short."""
    from tactcal.drivers.sim import robot_from_url, sensor_from_url
    from tactcal.registry import DeviceContext
    from tactcal.run.procedure import Calibration
    from tactcal.sim.world import SimWorld

    rp, sp, pp = load_robot("lwr4plus"), load_sensor("myrmex16"), load_procedure("default")
    world = SimWorld(rp, sp, seed=3, noise="realistic")
    ctx = DeviceContext(rp, sp, world)
    robot = robot_from_url("sim://", ctx)
    cal = Calibration(robot, sensor_from_url("sim://", ctx), rp, sp, pp)
    sent: list[tuple[str, np.ndarray]] = []
    command = robot.command

    def record(q):
        sent.append((str(cal._phase), np.array(q, float)))
        return command(q)

    robot.command = record
    forces, xys = [], []
    observe = cal.est.observe

    def seen(t, g_T_e, contact, q=None):
        if contact.found and cal._phase is not None and str(cal._phase) == "ep3":
            forces.append(contact.force_n)
            xys.append(contact.xy)
        return observe(t, g_T_e, contact, q)

    cal.est.observe = seen
    res = cal.run()
    phase = np.array([p for p, _ in sent])
    Q = np.array([q for _, q in sent])
    moving = phase != "teach_in"  # teach-in mirrors the person's hand
    dq = np.diff(Q, axis=0) / rp.cycle_s
    same = (phase[1:] == phase[:-1]) & moving[1:]
    assert np.abs(dq[same]).max() <= rp.fri.t1_max_joint_velocity_rad_s
    # inside a primitive (the loop holds its last command on the tick a primitive ends: not
    # counted here)
    ddq = np.diff(dq, axis=0) / rp.cycle_s  # from commands i, i+1, i+2
    inner = same[:-1] & same[1:] & np.append(phase[3:] == phase[2:-1], False)
    assert np.abs(ddq[inner]).max() <= cal.arm.limits.a_max * 1.001
    lim = cal.arm.limits
    assert np.all(Q[moving] <= lim.upper + 1e-12) and np.all(Q[moving] >= lim.lower - 1e-12)
    arm = cal.arm
    poses = [arm.fk(q).copy() for q in Q[::5]]
    ph5 = phase[::5]
    for a, b, p, pn in zip(poses, poses[1:], ph5, ph5[1:], strict=False):
        if p != pn or p == "teach_in":
            continue
        dt = 5 * rp.cycle_s
        w = np.linalg.norm(log_so3(a[:3, :3].T @ b[:3, :3])) / dt
        v = np.linalg.norm(b[:3, 3] - a[:3, 3]) / dt
        assert w <= rp.max_angular_speed_rad_s * 1.01
        assert v <= rp.max_linear_speed_m_s * 1.01
    half = np.array(sp.size_m) / 2.0 - pp.ep1.border_m
    assert np.all(np.abs(np.array(xys)) <= half + 0.003)  # a goal's overshoot: under a taxel
    assert max(forces) < pp.servo.max_force_n
    ep3 = next(p for p in res.phases if p["phase"] == "ep3")
    assert ep3["decisions"] and ep3["ended_early"]
    assert res.robot_time_s < 25.0

