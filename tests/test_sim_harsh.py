"""The harsh simulated world: every effect is drawn, applied, deterministic per seed, and none
of what it draws reaches what the drivers hand the estimators."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tactcal.devices import ControlMode, RobotState, TactileFrame
from tactcal.frames import inv_T, make_T
from tactcal.kinematics import ArmModel
from tactcal.perception.tactile import load_from_reading
from tactcal.profile import KinematicAccuracy, ObjectParams
from tactcal.sim.arm_errors import KinematicErrors, TrueArm, no_errors
from tactcal.sim.foam import Foam, FoamParams
from tactcal.sim.grasp import SLIP_FROM_S, SLIP_UNTIL_S, Grasp, SlipPlan, draw_slip
from tactcal.sim.harsh import SHARP_TIP_RADIUS_M, describe
from tactcal.sim.world import SimWorld


@pytest.fixture(scope="module")
def harsh(profiles):
    rp, sp, pp = profiles
    return SimWorld(rp, sp, seed=5, noise="harsh", tip=pp.object)


def _q(world, rng):
    lo, hi = world.arm.limits.lower, world.arm.limits.upper
    return world.q + rng.uniform(-0.2, 0.2, world.n_joints).clip(lo - world.q, hi - world.q)


def robot_and_sensor(world):
    from tactcal.drivers.sim import robot_from_url, sensor_from_url
    from tactcal.registry import DeviceContext

    ctx = DeviceContext(world.arm.profile, world.sensor, world)
    return robot_from_url("sim://", ctx), sensor_from_url("sim://", ctx)


def _press(world, xy, depth):
    """Put the (fixed) tip so that it presses the pad at ``xy`` (sensor frame) ``depth`` deep."""
    g_T_s = world.flange_pose() @ world.grasp.e_T_s
    world.tip = (g_T_s @ np.array([xy[0], xy[1], world.tip_radius - depth, 1.0]))[:3]


# --------------------------------------------------------------------------- the arm


def test_true_arm_without_errors_is_the_urdf(profiles):
    rp, _, _ = profiles
    arm, true = ArmModel(rp), TrueArm(rp, no_errors(7))
    q = np.array(rp.home_q) + 0.1
    assert np.allclose(true.fk(q), arm.fk(q), atol=1e-15)


def test_a_first_joint_origin_error_moves_the_flange_by_that_vector(profiles):
    rp, _, _ = profiles
    d = np.array([1e-3, -2e-3, 0.5e-3])
    origin = np.zeros((7, 3))
    origin[0] = d  # joint 1's parent is the base: the shift is in world axes at any q
    true, arm = TrueArm(rp, KinematicErrors(origin, np.zeros((7, 3)), np.zeros(7))), ArmModel(rp)
    for q in (np.array(rp.home_q), np.array(rp.home_q) + [0.3, -0.2, 0.1, 0.2, -0.4, 0.3, 1.0]):
        assert np.allclose(true.fk(q)[:3, 3] - arm.fk(q)[:3, 3], d, atol=1e-12)
        assert np.allclose(true.fk(q)[:3, :3], arm.fk(q)[:3, :3], atol=1e-12)


def test_a_zero_offset_is_the_encoder_reading_off_the_joint(profiles):
    rp, _, _ = profiles
    off = np.array([0.0, 0.0, 0.0, 2e-3, 0.0, 0.0, 0.0])
    true = TrueArm(rp, KinematicErrors(np.zeros((7, 3)), np.zeros((7, 3)), off))
    q = np.array(rp.home_q)
    assert np.allclose(true.fk(q), ArmModel(rp).fk(q + off), atol=1e-15)
    assert not np.allclose(true.fk(q)[:3, 3], ArmModel(rp).fk(q)[:3, 3], atol=1e-4)


def test_the_harsh_flange_differs_from_the_urdf_by_the_drawn_errors(harsh):
    k = harsh.harsh.kinematics
    acc = harsh.arm.profile.kinematic_accuracy
    assert acc.joint_origin_std_m > 0  # the profile states them, the world drew them
    assert 0 < np.std(k.origin_m) < 3 * acc.joint_origin_std_m
    assert 0 < np.std(k.offset_rad) < 3 * acc.joint_offset_std_rad
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = _q(harsh, rng)
        ref = TrueArm(harsh.arm.profile, k).fk(q)
        assert np.allclose(harsh.flange_pose(q), ref, atol=1e-15)
        gap = np.linalg.norm(harsh.flange_pose(q)[:3, 3] - harsh.arm.fk(q)[:3, 3])
        assert 1e-5 < gap < 0.01
    t = harsh.truth()["harsh"]
    assert t["flange_error_home_m"] > 1e-5 and t["kinematics"]["origin_m"] == k.origin_m.tolist()


def test_an_exact_profile_draws_an_exact_arm(profiles):
    rp, sp, pp = profiles
    exact = rp.model_copy(update={"kinematic_accuracy": KinematicAccuracy()})
    w = SimWorld(exact, sp, seed=5, noise="harsh", tip=pp.object)
    assert w.harsh.kinematics.is_zero
    assert np.allclose(w.flange_pose(), w.arm.fk(w.q), atol=1e-15)


def test_the_drivers_report_encoder_angles_not_the_true_joints(profiles):
    rp, sp, pp = profiles
    big = rp.model_copy(update={"kinematic_accuracy": KinematicAccuracy(
        joint_origin_std_m=1e-3, joint_origin_std_rad=1e-3, joint_offset_std_rad=5e-3)})
    w = SimWorld(big, sp, seed=2, noise="harsh", tip=pp.object)
    robot, _ = robot_and_sensor(w)
    state = robot.read()
    assert np.max(np.abs(w.harsh.kinematics.offset_rad)) > 1e-3
    assert np.max(np.abs(state.q - w.q)) < 2e-4  # encoder noise only, no offset


# --------------------------------------------------------------------------- the tip


def test_a_sharp_profile_tip_is_drawn_small_but_round(profiles):
    rp, sp, _ = profiles
    sharp = ObjectParams(tip_radius_m=0.0, tip_radius_std_m=0.0)  # a profile claiming a point
    radii = [SimWorld(rp, sp, seed=s, noise="harsh", tip=sharp).tip_radius for s in range(4)]
    lo, hi = SHARP_TIP_RADIUS_M
    assert all(lo <= r <= hi for r in radii) and len(set(radii)) == 4


def test_the_tip_radius_is_drawn_within_the_profile_tolerance(profiles):
    rp, sp, _ = profiles
    obj = ObjectParams(tip_radius_m=1e-3, tip_radius_std_m=1e-4)
    radii = [SimWorld(rp, sp, seed=s, noise="harsh", tip=obj).tip_radius for s in range(4)]
    assert all(0.8e-3 <= r <= 1.2e-3 for r in radii) and len(set(radii)) == 4


def test_a_sphere_meets_the_pad_one_radius_from_its_centre(harsh, profiles):
    rp, sp, _ = profiles
    r = harsh.tip_radius
    assert harsh._depth(np.array([0.0, 0.0, 0.6 * r])) == pytest.approx(0.4 * r)
    assert harsh._depth(np.array([0.0, 0.0, 1.01 * r])) == 0.0
    sharp = SimWorld(rp, sp, seed=5, noise="realistic")
    assert sharp._depth(np.array([0.0, 0.0, 0.6 * r])) == 0.0  # a point touches at its centre


# --------------------------------------------------------------------------- the grasp


def _step_plan(**kw):
    base = dict(kind="step", time_s=1.0, size_m=4e-4, rotation_rad=1e-3, axis_s=(0.0, 0.0, 1.0),
                creep_m_s_per_n=0.0)
    return SlipPlan(**{**base, **kw})


def test_a_step_slip_moves_the_tool_along_the_friction_after_its_time():
    T0 = make_T(np.eye(3), np.array([0.01, 0.02, 0.1]))
    g = Grasp(T0, _step_plan())
    slide = np.array([0.0, 0.01])  # the tip moves along +y over the pad
    g.update(0.5, 0.004, slide, 1.0)  # before its time
    assert np.array_equal(g.e_T_s, T0)
    g.update(1.2, 0.004, np.zeros(2), 1.0)  # not sliding
    g.update(1.3, 0.004, slide, 0.1)  # not loaded
    assert np.array_equal(g.e_T_s, T0)
    g.update(1.4, 0.004, slide, 1.0)
    d = inv_T(T0) @ g.e_T_s
    assert np.allclose(d[:3, 3], [0.0, 4e-4, 0.0], atol=1e-12)
    assert np.arccos((np.trace(d[:3, :3]) - 1) / 2) == pytest.approx(1e-3, rel=1e-6)
    assert np.array_equal(g.e_T_s0, T0) and g.started_s == 1.4 and g.ended_s == 1.4
    g.update(2.0, 0.004, slide, 1.0)  # done: no more
    assert np.allclose((inv_T(T0) @ g.e_T_s)[:3, 3], [0.0, 4e-4, 0.0], atol=1e-12)


def test_a_creep_moves_with_the_load_until_its_size():
    T0 = np.eye(4)
    g = Grasp(T0, _step_plan(kind="creep", creep_m_s_per_n=1e-3))
    slide = np.array([0.02, 0.0])
    g.update(1.0, 0.1, slide, 2.0)  # 1 mm/s/N * 2 N * 0.1 s = 0.2 mm
    assert g.moved_m == pytest.approx(2e-4) and g.ended_s is None
    for k in range(5):
        g.update(1.1 + 0.1 * k, 0.1, slide, 2.0)
    assert g.moved_m == pytest.approx(4e-4) and g.ended_s is not None
    assert np.allclose(g.e_T_s[:3, 3], [4e-4, 0.0, 0.0], atol=1e-12)


def test_a_grasp_that_gives_way_anywhere_moves_under_load_without_a_slide():
    # a roll keeps the contact on one spot: the tool still gives way, along its drawn direction
    T0 = np.eye(4)
    g = Grasp(T0, _step_plan(anywhere=True, direction_rad=np.pi / 2))
    g.update(0.5, 0.004, np.zeros(2), 1.0)  # before its time
    g.update(1.1, 0.004, np.zeros(2), 0.1)  # not loaded
    assert np.array_equal(g.e_T_s, T0)
    g.update(1.2, 0.004, np.zeros(2), 1.0)  # loaded, not sliding
    assert np.allclose(g.e_T_s[:3, 3], [0.0, 4e-4, 0.0], atol=1e-12) and g.started_s == 1.2


def test_slips_are_drawn_with_their_probability_and_sizes():
    plans = [draw_slip(np.random.default_rng(s)) for s in range(200)]
    slipping = [p for p in plans if p.kind != "none"]
    assert 70 < len(slipping) < 130
    assert {p.kind for p in slipping} == {"step", "creep", "step+creep"}
    assert all(0.05e-3 <= p.size_m <= 1e-3 for p in slipping)
    # over a run's contact, every part of it: teach-in's touch to EP2's end (about 20 s now)
    times = np.array([p.time_s for p in slipping])
    assert SLIP_FROM_S <= times.min() < SLIP_FROM_S + 2 and SLIP_UNTIL_S - 2 < times.max() <= SLIP_UNTIL_S
    assert 0.3 < np.mean(times < 0.5 * (SLIP_FROM_S + SLIP_UNTIL_S)) < 0.7
    assert all(0 < p.rotation_rad <= p.size_m / 0.2 + 1e-12 for p in slipping)
    anywhere = sum(p.anywhere for p in slipping)  # half give way in any phase, rolls included
    assert 0.3 * len(slipping) < anywhere < 0.7 * len(slipping)


def test_in_the_world_a_slip_moves_the_true_tool_after_its_time(profiles):
    rp, sp, pp = profiles
    w = SimWorld(rp, sp, seed=5, noise="harsh", tip=pp.object)
    w.grasp = Grasp(w.grasp.e_T_s0, _step_plan(time_s=0.2))
    truth_before = w.e_T_s.copy()
    w.set_mode(ControlMode.MONITOR)
    _press(w, (0.0, 0.0), 3e-4)
    g_T_s = w.flange_pose() @ w.grasp.e_T_s
    slip_seen_at = None
    for _ in range(100):  # the tip slides over the pad along sensor x at 10 mm/s
        w.tip = w.tip + g_T_s[:3, 0] * 0.01 * 0.004
        w.step(0.004)
        if slip_seen_at is None and not np.array_equal(w.grasp.e_T_s, w.grasp.e_T_s0):
            slip_seen_at = w.time
    assert slip_seen_at is not None and slip_seen_at >= 0.2
    assert np.array_equal(w.e_T_s, truth_before)  # the truth is the grasp before the slip
    moved = inv_T(w.grasp.e_T_s0) @ w.grasp.e_T_s
    assert np.linalg.norm(moved[:3, 3]) == pytest.approx(4e-4, rel=1e-9)
    assert abs(moved[0, 3]) > 0.99 * 4e-4  # along the friction: the tip's slide, sensor x
    s = w.truth()["harsh"]["slip"]
    assert s["started_s"] == pytest.approx(slip_seen_at) and s["applied_m"] == pytest.approx(4e-4)
    # the contact now follows the tool where it is in the hand
    p_now = w.tip_in_sensor()
    p_old = (inv_T(w.flange_pose() @ w.grasp.e_T_s0) @ np.append(w.tip, 1.0))[:3]
    assert np.linalg.norm(p_now - p_old) > 3e-4


# --------------------------------------------------------------------------- the foam


def test_linear_foam_is_depth_over_compliance():
    f = Foam(FoamParams(3e-4))
    assert f.force(3e-4) == 1.0 and f.sigma(5.0) == 0.004 and f.force(-1e-4) == 0.0


def test_harsh_foam_stiffens_and_unloads_below_its_loading_curve():
    f = Foam(FoamParams(3e-4, stiffen_depth_m=1e-3, hysteresis=0.5, play_m=3e-5,
                        widen_per_n=0.5, recover_s=0.5))
    depths = np.linspace(0.0, 4e-4, 81)
    up = []
    for d in depths:
        f.update(d, 0.004)
        up.append(f.force(d))
    down = {}
    for d in depths[::-1]:
        f.update(d, 0.004)
        down[d] = f.force(d)
    mid = depths[40]
    assert down[mid] < up[40] - 0.05  # hysteresis: less force letting go
    assert up[80] > 2 * up[40] * 1.02  # stiffening: more than linear


def test_the_blob_widens_with_force_and_stays_wide_a_while():
    f = Foam(FoamParams(3e-4, widen_per_n=0.5, recover_s=0.5))
    assert f.sigma(2.0) > f.sigma(0.5) > f.sigma(0.0) == 0.004
    f.update(6e-4, 0.004)  # 2 N
    wide = f.sigma(0.2)
    assert wide == pytest.approx(f.sigma(2.0))  # just after a hard press, still wide
    for _ in range(500):
        f.update(0.6e-4, 0.004)  # 0.2 N for 2 s
    assert f.sigma(0.2) < 0.5 * (wide + 0.004)


def test_the_harsh_world_blob_is_wider_under_more_force(profiles):
    rp, sp, pp = profiles
    w = SimWorld(rp, sp, seed=3, noise="harsh:foam", tip=pp.object)
    w.noise = dataclasses.replace(w.noise, taxel_sigma=0.0)
    w.gain[:] = 1.0  # a clean pad: only the blob
    xs, ys = w._x, w._y

    def spread(depth):
        _press(w, (0.0, 0.0), depth)
        img = _load(w) - w.baseline
        img = np.clip(img, 0, None)
        return np.sqrt(np.sum(img * (xs**2 + ys**2)) / np.sum(img))

    assert spread(6e-4) > spread(1.5e-4) * 1.05


# --------------------------------------------------------------------------- the pad


def _load(w) -> np.ndarray:
    """The pad's readings in load units (myrmex16 reads falling: full scale minus the reading)."""
    return load_from_reading(w.taxel_raw(), w.sensor, np.float64)


def _taxel_xy(w, rc):
    return w._x[rc], w._y[rc]


def test_a_dead_taxel_reads_its_baseline_under_load(harsh):
    rc = tuple(harsh.harsh.taxels.dead[0])
    _press(harsh, _taxel_xy(harsh, rc), 3e-4)
    img = _load(harsh)
    assert abs(img[rc] - harsh.baseline[rc]) < 20  # 3 units of noise, never the blob
    r, c = rc
    near = [(r + dr, c + dc) for dr, dc in ((0, 1), (0, -1), (1, 0), (-1, 0))
            if 0 <= r + dr < 16 and 0 <= c + dc < 16]
    assert all(img[n] - harsh.baseline[n] > 100 for n in near)


def test_a_hot_taxel_saturates_under_load_and_not_unloaded(profiles):
    rp, sp, pp = profiles
    w = next(w for s in range(20)
             if (w := SimWorld(rp, sp, seed=s, noise="harsh:taxels", tip=pp.object)).harsh.taxels.hot)
    rc = tuple(w.harsh.taxels.hot[0])
    assert _load(w)[rc] < sp.max_baseline  # unloaded it passes the baseline check
    _press(w, _taxel_xy(w, rc), 3e-4)
    assert _load(w)[rc] == sp.full_scale and w.taxel_raw()[rc] == 0  # falling: 0 is pressed


def test_faulty_taxels_are_a_few_distinct_ones(profiles):
    rp, sp, pp = profiles
    for s in range(6):
        t = SimWorld(rp, sp, seed=s, noise="harsh", tip=pp.object).harsh.taxels
        cells = [tuple(x) for x in t.dead + t.hot]
        assert 1 <= len(t.dead) <= 3 and len(t.hot) <= 2 and len(set(cells)) == len(cells)


# --------------------------------------------------------------------------- latency


def test_harsh_frames_are_sampled_a_jittered_latency_before_they_arrive(profiles):
    rp, sp, pp = profiles
    w = SimWorld(rp, sp, seed=4, noise="harsh", tip=pp.object)
    robot, sensor = robot_and_sensor(w)
    sensor.open()
    ages = []
    for _ in range(60):
        state = robot.read()
        frame = sensor.latest()
        assert frame.host_time == state.host_time
        ages.append(frame.host_time - frame.device_time)
    h = w.harsh
    assert min(ages) >= h.latency_base_s - 1e-12 and max(ages) <= 0.010 + 1e-12
    assert np.std(ages) > 1e-4  # jitter, not a constant
    real = SimWorld(rp, sp, seed=4, noise="realistic")
    robot, sensor = robot_and_sensor(real)
    robot.read()
    f = sensor.latest()
    assert f.host_time == f.device_time


def test_a_past_arm_state_is_interpolated(harsh):
    w = harsh
    w.set_mode(ControlMode.POSITION)
    w.set_command(w.q + 0.01)
    for _ in range(10):
        w.step(0.004)
    t = w.time - 0.006
    k = np.searchsorted(w._hist_t, t)
    a = (t - w._hist_t[k - 1]) / (w._hist_t[k] - w._hist_t[k - 1])
    assert np.allclose(w._q_at(t), (1 - a) * w._hist_q[k - 1] + a * w._hist_q[k])
    assert np.allclose(w._q_at(w.time), w.q)


# --------------------------------------------------------------------------- the whole


def test_harsh_is_deterministic_per_seed(profiles):
    rp, sp, pp = profiles
    a = SimWorld(rp, sp, seed=7, noise="harsh", tip=pp.object)
    b = SimWorld(rp, sp, seed=7, noise="harsh", tip=pp.object)
    c = SimWorld(rp, sp, seed=8, noise="harsh", tip=pp.object)
    assert a.truth() == b.truth() and a.truth() != c.truth()
    assert np.array_equal(a.taxel_raw(), b.taxel_raw())


def test_harsh_leaves_the_realistic_scene_as_it_was(profiles):
    rp, sp, pp = profiles
    h = SimWorld(rp, sp, seed=7, noise="harsh", tip=pp.object)
    r = SimWorld(rp, sp, seed=7, noise="realistic")
    assert np.array_equal(h.e_T_s, r.e_T_s) and r.harsh is None and "harsh" not in r.truth()
    dead, hot = h.harsh.taxels.masks(h.baseline.shape)
    ok = ~(dead | hot)
    assert np.array_equal(h.baseline[ok], r.baseline[ok]) and np.array_equal(h.gain[ok],
                                                                             r.gain[ok])


def test_the_report_says_what_was_drawn(harsh):
    t = harsh.truth()
    line = describe(t)
    assert f"{t['harsh']['tip_radius_m'] * 1e3:.3f} mm" in line
    assert "dead" in line and "hot" in line and "latency" in line and "URDF" in line
    assert t["e_T_s"] == harsh.grasp.e_T_s0.tolist()


def test_what_the_drivers_hand_out_carries_nothing_drawn(harsh):
    # the estimators' inputs are these two records: joint angles and taxel images, no more
    assert {f.name for f in dataclasses.fields(RobotState)} == {
        "host_time", "robot_time", "q", "q_cmd", "mode", "link", "power_on", "error", "extra", "link_reason"}
    assert {f.name for f in dataclasses.fields(TactileFrame)} == {
        "host_time", "device_time", "seq", "raw", "pressure"}
    robot, sensor = robot_and_sensor(harsh)
    assert robot.read().extra == {}  # and the free-form field stays empty


def test_harsh_effects_alone_are_the_whole_worlds_draws(profiles):
    rp, sp, pp = profiles
    whole = SimWorld(rp, sp, seed=0, noise="harsh", tip=pp.object)
    slip = SimWorld(rp, sp, seed=0, noise="harsh:slip,taxels", tip=pp.object)
    t, s = whole.truth()["harsh"], slip.truth()["harsh"]
    assert s["slip"] == t["slip"] and s["taxels"] == t["taxels"] and s["effects"] == [
        "slip", "taxels"]
    assert s["tip_radius_m"] == 0 and s["latency_base_s"] == 0 and slip.foam.p.linear
    assert slip.harsh.kinematics.is_zero and np.array_equal(slip.baseline, whole.baseline)
    assert describe(slip.truth()).startswith("only slip, taxels: ")


@pytest.mark.parametrize("bad", ["harsh:nope", "realistic:slip", "harsh:", "rough"])
def test_a_bad_noise_name_is_refused(profiles, bad):
    rp, sp, _ = profiles
    with pytest.raises(ValueError, match="noise model"):
        SimWorld(rp, sp, seed=0, noise=bad)


def test_the_sim_noise_help_names_every_harsh_effect():
    """--sim-noise's help is the list a user picks harsh:EFFECT,... from: it names them all."""
    from tactcal.commands.common import OPT_SIM_NOISE
    from tactcal.sim.harsh import EFFECTS

    listed = OPT_SIM_NOISE.help.rpartition("keeps only those of ")[2].rstrip(".")
    assert [e.strip() for e in listed.split(",")] == list(EFFECTS)
