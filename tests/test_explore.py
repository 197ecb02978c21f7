"""Exploring only as long as the data ask for it (issue: half the robot time, same accuracy):
the primitives' stop rules, the profiles that switch them, and whole runs of both."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import pose_errors, simulate

from tactcal.perception.tactile import Contact
from tactcal.profile import ProfileError, load_procedure, load_sensor
from tactcal.run.primitives import EP2, EP3, Tick

TOUCH = Contact(True, 2000.0, 1.0, 0.0, 0.0, 9, 300.0)
DT = 0.004


def _roll_axes(prim: EP3, seconds: float) -> list[str]:
    """The axis each tick rolls about (or '' when the primitive has ended)."""
    axes = []
    for i in range(int(round(seconds / DT))):
        goal = prim.step(Tick(i * DT, DT, TOUCH, np.eye(4)))
        if goal is None:
            break
        w = goal.w_e
        axes.append("xyz"[int(np.argmax(np.abs(w)))] if np.any(w) else "")
    return axes


def _per_cycle(axes: list[str], period_s: float) -> list[str]:
    n = int(round(period_s / DT))
    return [max(set(axes[k:k + n]), key=axes[k:k + n].count) for k in range(0, len(axes), n)]


def test_ep3_rolls_in_the_papers_order_or_in_passes():
    pp = load_procedure("paper")
    paper = _roll_axes(EP3(pp.ep3, 1.0), 60.0)
    assert _per_cycle(paper, pp.ep3.period_s) == ["x", "x", "y", "y", "z", "z"]
    p = pp.ep3.model_copy(update={"interleave": True})
    assert _per_cycle(_roll_axes(EP3(p, 1.0), 60.0), p.period_s) == ["x", "y", "z", "x", "y", "z"]


def test_ep3_asks_after_every_axis_has_rolled_and_ends_when_told():
    p = load_procedure("default").ep3
    asked: list[int] = []

    def enough() -> bool:
        asked.append(1)
        return len(asked) == 2  # not after the first pass, but after one cycle more

    prim = EP3(p, 1.0, enough)
    axes = _roll_axes(prim, 100.0)
    # asked first after a whole pass (x y z), then after one cycle more: ends there
    assert len(axes) * DT == pytest.approx((len(p.axes) + 1) * p.period_s, abs=2 * DT)
    assert prim.report() == {"cycles": len(p.axes) + 1, "ended_early": True}


def test_ep3_without_enough_runs_every_cycle():
    p = load_procedure("default").ep3
    axes = _roll_axes(EP3(p, 1.0, lambda: False), 200.0)
    assert len(axes) * DT == pytest.approx(p.cycles_per_axis * len(p.axes) * p.period_s,
                                           abs=2 * DT)


def _square(prim: EP2, sensor) -> int:
    """Drive the contact exactly where EP2 steers it; the number of ticks until it ends."""
    xy = np.zeros(2)
    for i in range(100000):
        goal = prim.step(Tick(i * DT, DT, TOUCH._replace(x=xy[0], y=xy[1]), np.eye(4)))
        if goal is None:
            return i
        xy = xy - goal.v_s * DT  # the contact moves against the pad
    raise AssertionError("EP2 never ended")


def test_ep2_ends_at_the_first_goal_after_min_goals_where_the_data_suffice():
    pp, sp = load_procedure("default"), load_sensor("myrmex16")
    whole = EP2(pp.ep2, sp)
    _square(whole, sp)
    assert whole.i == len(pp.ep2.corners_taxel)
    never = EP2(pp.ep2, sp, lambda: False, 3)
    _square(never, sp)
    assert never.i == len(pp.ep2.corners_taxel) and not never.ended_early
    early = EP2(pp.ep2, sp, lambda: True, 3)
    _square(early, sp)
    assert early.i == 3 and early.report() == {"goals_reached": 3, "ended_early": True}


def test_a_gate_tighter_than_the_explore_target_is_what_exploring_aims_for():
    from tactcal.profile import load_robot
    from tactcal.run.procedure import Calibration

    pp = load_procedure("default", ["quality.max_std_translation_m=1e-4"])
    cal = Calibration(None, None, load_robot("lwr4plus"), load_sensor("myrmex16"), pp)
    assert cal._targets == (1e-4, pp.explore.target_std_rotation_rad)


def test_the_default_run_stops_early_and_the_paper_run_does_not():
    res, world = simulate(4)
    dt, dr = pose_errors(res.frame.T, world.e_T_s)
    assert dt < 0.5e-3 and np.degrees(dr) < 0.3
    ep3 = next(p for p in res.phases if p["phase"] == "ep3")
    assert ep3["ended_early"] and ep3["cycles"] < 9
    assert not any(p["phase"] == "round" for p in res.phases)  # the data asked for no round
    assert res.robot_time_s < 45.0
    paper, world_p = simulate(4, procedure="paper")
    dt, dr = pose_errors(paper.frame.T, world_p.e_T_s)
    assert dt < 0.5e-3 and np.degrees(dr) < 0.3
    # on the paper's sequence the paper's online estimators land near the truth, less precisely
    # (with active exploration EST3 only steers: the contact slides while the flange rolls
    # about combined axes, which biases its regressor)
    assert np.linalg.norm(paper.online_r_es - world_p.e_T_s[:3, 3]) < 0.01
    names = [p["phase"] for p in paper.phases]
    assert names.count("ep1") >= 2 and "round" in names  # rounds until the rotation settles
    assert next(p for p in paper.phases if p["phase"] == "ep3")["duration_s"] == pytest.approx(
        30.0, abs=0.01)
    assert res.robot_time_s < paper.robot_time_s / 2


def test_a_roll_faster_than_the_arm_may_turn_is_refused_before_the_run():
    from tactcal import run

    with pytest.raises(ProfileError, match="ep3.amplitude_rad_s: 0.4 rad/s is above the arm's "
                                           "max_angular_speed_rad_s 0.3"):
        run.load_setup("lwr4plus", "myrmex16", "default", ["ep3.amplitude_rad_s=0.4"])
    from tactcal.profile import check_together, load_robot

    slow = load_robot("lwr4plus").model_copy(update={"max_linear_speed_m_s": 0.02})
    with pytest.raises(ProfileError, match="ep2.speed_m_s: 0.03 m/s is above the arm's "
                                           "max_linear_speed_m_s 0.02"):
        check_together(slow, load_sensor("myrmex16"), load_procedure("default"))


def test_the_model_defaults_are_the_default_profile():
    """A procedure file that leaves a key out gets the default profile's value, not the
    paper's older one."""
    from tactcal.profile import ProcedureProfile

    assert load_procedure("default").model_dump() == ProcedureProfile(name="default").model_dump()
