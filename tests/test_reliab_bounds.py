"""Every number a run's safety or duration rests on has a physical bound, lists included.

A gain of 1e300, ten thousand EP3 axes, a verdict limit of a kilometre or a sensor type beyond
16 bits is refused on load with one line naming the key; the online laws' gains are bounded by
their stability at the profile's own speeds; the whole run's robot time has a profile limit,
checked on load against what the lists plan and at every tick; a joint command that is not a
number stops the run naming the estimate, not the setup.
"""

from __future__ import annotations

import numpy as np
import pytest

from tactcal.devices import ControlMode
from tactcal.drivers.sim import SimRobot, SimSensor
from tactcal.errors import SafetyStop
from tactcal.profile import ProfileError, load_procedure, load_profile
from tactcal.run.api import load_setup
from tactcal.run.procedure import Calibration
from tactcal.sim.world import SimWorld


@pytest.mark.parametrize("option,needle", [
    ("estimators.gamma_n=1e300", "estimators.gamma_n: 1e300 is out of range (allowed: 0 < "
                                 "value <= 1000)"),
    ("estimators.gamma_r=1e300", "estimators.gamma_r: 1e300 is out of range"),
    ("estimators.beta_n=0.9999999", "estimators.beta_n: 0.9999999 is out of range"),
    ("estimators.settle_rad=1e300", "estimators.settle_rad: 1e300 is out of range"),
    ("estimators.max_excitation_std_m=1e300", "estimators.max_excitation_std_m"),
    ("estimators.max_excitation_std_rad=1e300", "estimators.max_excitation_std_rad"),
    ("explore.ep2_min_goals=100000", "explore.ep2_min_goals: 100000 is out of range"),
    ("verify.max_pivot_drift_mm=1e300", "verify.max_pivot_drift_mm: 1e300 is out of range "
                                        "(allowed: 0 < value <= 5 mm)"),
    ("verify.max_tracking_error_mm=1e6", "verify.max_tracking_error_mm"),
    ("verify.max_chain_error_mm=1e6", "verify.max_chain_error_mm"),
    ("verify.max_truth_translation_mm=1e6", "verify.max_truth_translation_mm"),
    ("verify.max_truth_rotation_deg=1e6", "verify.max_truth_rotation_deg"),
    ("edge.max_rms_mm=1e300", "edge.max_rms_mm: 1e300 is out of range"),
    ("max_robot_time_s=1e9", "max_robot_time_s: 1e9 is out of range (allowed: 0 < value "
                             "<= 3600 s)"),
    ("ep3.axes=[" + ", ".join(["x"] * 10000) + "]", "ep3.axes: 10000 entries, at most 12 "
                                                     "allowed"),
    ("verify.pivot_axes=[" + ", ".join(["x"] * 10000) + "]", "verify.pivot_axes: 10000 "
                                                             "entries, at most 12 allowed"),
    ("ep2.corners_taxel=[" + ", ".join(["[3, 3]"] * 1000) + "]", "ep2.corners_taxel: 1000 "
                                                                 "entries, at most 32 allowed"),
])
def test_an_unbounded_number_or_list_is_refused_in_one_line(option, needle):
    with pytest.raises(ProfileError) as exc:
        load_procedure("default", [option])
    msg = str(exc.value)
    assert needle in msg and "\n" not in msg, msg
    assert "1000 N" not in msg  # the laws' gains have no unit ("_n" is not newtons)


def test_a_gain_the_online_law_cannot_take_at_the_profiles_speeds_is_refused():
    # EST3 steps r -= gamma_r (L r - b), L up to |w|^2 / (1 - beta_r): 0.22^2 / 0.1 = 0.48,
    # unstable from gamma_r = 2 / 0.48 = 4.13 on
    def setup(*options: str):
        return load_setup("lwr4plus", "myrmex16", "default", list(options))

    setup("estimators.gamma_r=4.1")
    with pytest.raises(ProfileError, match=r"'default': estimators.gamma_r: 4.2 makes the online "
                                           r"law unstable at this profile's 0.22 rad/s "
                                           r"\(allowed: gamma_r < 4.132"):
        setup("estimators.gamma_r=4.2")
    # the same gain with a longer memory: the bound falls with 1 - beta
    with pytest.raises(ProfileError, match="gamma_r: 1.5 makes the online law unstable"):
        setup("estimators.beta_r=0.99")
    with pytest.raises(ProfileError, match="gamma_n: 500 makes the online law unstable"):
        setup("estimators.gamma_n=500")


def test_lists_whose_planned_robot_time_exceeds_the_runs_limit_are_refused_on_load():
    # 12 axes x 20 cycles x 60 s x 3 rounds: 12 hours of rolling, refused before anything moves
    with pytest.raises(ProfileError, match=r"ep3: 3 rounds of EP3 take 43200 s of robot time, "
                                           r"more than max_robot_time_s 1800 s"):
        load_procedure("default", ["ep3.axes=[x, y, z, x, y, z, x, y, z, x, y, z]",
                                   "ep3.cycles_per_axis=20", "ep3.period_s=60"])
    with pytest.raises(ProfileError, match=r"verify: the pivots take 1440 s .* more than "
                                           r"max_robot_time_s 1000 s"):
        load_procedure("default", ["verify.pivot_axes=[x, y, z, x, y, z, x, y, z, x, y, z]",
                                   "verify.pivot_quarter_s=30", "max_robot_time_s=1000"])


def test_the_whole_runs_robot_time_limit_ends_a_run_in_a_safe_stop(profiles):
    rp, sp, _ = profiles
    # the lists fit (one EP3 cycle of 4 s, 3 rounds: 12 s) but the run as a whole does not
    pp = load_procedure("default", ["max_robot_time_s=13", "ep3.axes=[x]",
                                    "ep3.cycles_per_axis=1"])
    world = SimWorld(rp, sp, seed=1, noise="realistic")
    cal = Calibration(SimRobot(world, rp, 0.004), SimSensor(world, sp), rp, sp, pp)
    with pytest.raises(SafetyStop) as exc:
        cal.run()
    msg = str(exc.value)
    assert msg.startswith("the run reached its robot-time limit of 13 s (max_robot_time_s of "
                          "procedure profile 'default')"), msg
    assert 13.0 < cal._moving_s < 13.1
    assert world.mode is ControlMode.MONITOR
    assert np.max(np.abs(world.commanded_q() - world.q)) < 1e-9


def test_a_diverged_estimate_stops_the_run_naming_the_estimate(profiles):
    rp, sp, pp = profiles
    world = SimWorld(rp, sp, seed=1, noise="realistic")

    class Diverging(Calibration):
        def _tool(self):
            e_R_s, r_es = super()._tool()
            if self._phase is not None and self._phase.value == "ep1":
                e_R_s = np.full((3, 3), np.nan)  # as gains of 1e300 made it
            return e_R_s, r_es

    cal = Diverging(SimRobot(world, rp, 0.004), SimSensor(world, sp), rp, sp, pp)
    with pytest.raises(SafetyStop) as exc:
        cal.run()
    msg = str(exc.value)
    assert msg.startswith("the online estimate of the tool diverged (not finite)"), msg
    assert "estimators:" in msg and "check the setup" not in msg
    assert world.mode is ControlMode.MONITOR
    assert np.all(np.isfinite(world.commanded_q()))


def _sensor(**values):
    return load_profile("sensor", "myrmex16", values)


@pytest.mark.parametrize("value,ok", [(0.0005, True), (0.00005, True), (0.000001, False),
                                      (0.01, False)])
def test_newton_per_unit_is_bounded_by_what_the_pad_can_show(value, ok):
    # myrmex16: 256 taxels x 4095 at full scale must read >= 20 N (>= 1.91e-5 N per unit);
    # one taxel at the contact threshold (25) at most min_contact_force_n 0.15 N (<= 0.006)
    if ok:
        assert _sensor(newton_per_unit=value).newton_per_unit == value
        return
    with pytest.raises(ProfileError) as exc:
        _sensor(newton_per_unit=value)
    msg = str(exc.value)
    assert "newton_per_unit:" in msg and "not physical for this pad" in msg, msg
    assert "1.91e-05 <= value <= 0.006" in msg and "--weigh" in msg and "\n" not in msg


def test_a_sensor_type_beyond_16_bits_is_refused():
    with pytest.raises(ProfileError, match=r"sensor_type_id: 70000 is out of range \(allowed: "
                                           r"0 <= value <= 65535\)"):
        _sensor(agni={"sensor_type_id": 70000})
    assert _sensor(agni={"sensor_type_id": 65535}).agni.sensor_type_id == 65535

