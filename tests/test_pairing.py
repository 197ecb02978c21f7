"""Each tactile frame is paired with the flange pose at its own sample time (tactcal.perception.pairing)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tactcal.devices import ControlMode, TactileFrame
from tactcal.frames import exp_so3, make_T
from tactcal.perception.pairing import FrameClock, PosePairing

CYCLE = 0.004
_RAW = np.zeros((16, 16), np.uint16)
_PRESSURE = np.zeros((16, 16), np.float32)


def frame(host: float, device: float, seq: int = 0) -> TactileFrame:
    return TactileFrame(host, device, seq, _RAW, _PRESSURE)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), drift=st.floats(-1e-4, 1e-4), floor=st.floats(0.0, 2e-3))
def test_frame_clock_follows_the_fastest_arrivals(seed: int, drift: float, floor: float) -> None:
    """Device stamps with a drifting clock and transfer delays: the mapped time is the sample
    time plus the (unobservable) least delay, and never later than the arrival."""
    rng = np.random.default_rng(seed)
    clock = FrameClock()
    t_sample = 10.0 + CYCLE * np.arange(3000)
    device = 1234.5 + (t_sample - 10.0) * (1.0 + drift)
    delay = floor + rng.exponential(1e-3, t_sample.size)
    delay[::10] = floor  # now and then a frame comes through at the least delay
    for i, (ts, d, dl) in enumerate(zip(t_sample, device, delay, strict=True)):
        got = clock(frame(ts + dl, d, i))
        assert got <= ts + dl + 1e-9  # up to rounding
        if i >= 10:
            assert abs(got - (ts + floor)) < 3e-5, (i, got - ts - floor)


def test_frame_clock_without_device_time_and_after_a_restart() -> None:
    clock = FrameClock()
    assert clock(frame(5.0, float("nan"))) == 5.0  # no device clock: its arrival
    assert clock(frame(5.002, 100.0)) == pytest.approx(5.002)
    assert clock(frame(5.006, 100.004)) == pytest.approx(5.006)
    # the device restarted its clock: start over rather than date the frame 100 s back
    assert clock(frame(5.010, 0.0)) == pytest.approx(5.010)
    assert clock.resyncs == 1


def _pose(t: float) -> np.ndarray:
    """A flange sliding at 20 mm/s and turning at 0.3 rad/s about a fixed body axis."""
    w = np.array([0.1, -0.2, 0.2]) / np.linalg.norm([0.1, -0.2, 0.2]) * 0.3
    R0 = exp_so3(np.array([0.3, -1.2, 2.0]))
    return make_T(R0 @ exp_so3(w * t), np.array([0.5, 0.1, 0.4]) + np.array([0.02, 0.0, 0.0]) * t)


def test_a_late_frame_gets_the_pose_of_its_sample_time() -> None:
    """Frames sampled between robot cycles, delivered up to a cycle late: the pose handed with
    each is the flange's at the frame's sample time, not the tick's."""
    rng = np.random.default_rng(3)
    pairing = PosePairing()
    sample = 2.0 + 0.37 * CYCLE + CYCLE * np.arange(-2, 402)  # offset from the robot's cycle
    delay = rng.uniform(0.0, 0.9 * CYCLE, sample.size)
    delay[::5] = 0.0  # now and then one comes straight through
    arrival = sample + delay
    off_tick = []
    for k in range(400):
        t = 2.0 + k * CYCLE
        pairing.add(t, _pose(t))
        j = int(np.flatnonzero(arrival <= t)[-1])  # the newest frame that has arrived
        ts = sample[j]
        tp, T = pairing.pair(frame(arrival[j], 50.0 + ts, j))
        if k < 10:
            continue
        # the clock's estimate may rise by 200 ppm between the fastest frames (a few us here)
        assert tp == pytest.approx(ts, abs=5e-6)
        assert np.allclose(T[:3, 3], _pose(tp)[:3, 3], atol=1e-12)  # exact between two states
        assert np.allclose(T[:3, :3], _pose(tp)[:3, :3], atol=1e-12)
        off_tick.append(np.linalg.norm(_pose(t)[:3, 3] - _pose(ts)[:3, 3]))
    assert len(off_tick) == 390
    assert np.mean(off_tick) > 4e-5  # the tick's own pose would have been 0.04 mm off and more


def test_where_the_clocks_agree_each_frame_gets_its_tick_pose_exactly() -> None:
    """The in-process simulation: frame and state share one instant; nothing is interpolated,
    so the numbers are those of the tick's own pose, bit for bit."""
    pairing = PosePairing()
    for k in range(50):
        t = k * CYCLE
        T = _pose(t)
        pairing.add(t, T)
        tp, Tp = pairing.pair(frame(t, t, k))
        assert tp == t and Tp.tobytes() == T.tobytes()
    tp, Tp = pairing.pair(None)  # no frame yet: the tick's own
    assert tp == t and Tp.tobytes() == T.tobytes()


def test_frames_beyond_the_states_take_the_nearest_state() -> None:
    pairing = PosePairing(history=4)
    gap = 1.0  # device clock = run clock - 1 s
    pairing.add(0.0, _pose(0.0))
    pairing.pair(frame(0.0, -gap, 0))  # the clock learns the offset
    for k in range(1, 11):
        pairing.add(k * CYCLE, _pose(k * CYCLE))
    # newer than the newest state (the sensor's clock a little ahead): the newest pose
    tp, T = pairing.pair(frame(10 * CYCLE, 10.2 * CYCLE - gap, 1))
    assert tp == 10 * CYCLE and np.array_equal(T, _pose(10 * CYCLE))
    # dated before the oldest state kept (7..10): the oldest, never a guess beyond it
    pairing = PosePairing(history=4)
    pairing.add(0.0, _pose(0.0))
    pairing.pair(frame(0.0, -gap, 0))
    for k in range(1, 11):
        pairing.add(k * CYCLE, _pose(k * CYCLE))
    tp, T = pairing.pair(frame(10 * CYCLE, 2 * CYCLE - gap, 1))
    assert tp == 7 * CYCLE and np.array_equal(T, _pose(7 * CYCLE))


def test_the_world_renders_the_arm_where_it_is_at_the_sample_instant(profiles) -> None:
    """A sensor on its own clock sampling between two real-time steps sees the arm moved on
    from the last step, not held where it left it."""
    from tactcal.sim.world import SimWorld

    rp, sp, _ = profiles
    worlds = [SimWorld(rp, sp, seed=2, noise="none") for _ in range(2)]
    for w in worlds:
        w.set_mode(ControlMode.POSITION)
        w.tip = (w.arm.fk(w.q) @ w.e_T_s @ np.array([0.004, -0.003, -0.0004, 1.0]))[:3]  # pressed
    q0 = worlds[0].q.copy()
    v = np.array([0.02, -0.03, 0.01, 0.04, -0.02, 0.03, 0.05])  # rad/s, a steady ramp
    for k in range(1, 6):
        for w in worlds:
            w.set_command(q0 + v * k * CYCLE)
            w.step(CYCLE)
    a, b = worlds
    assert np.array_equal(a.taxel_raw_at(a.stepped_at), a.taxel_raw())
    b.set_command(q0 + v * 6 * CYCLE)
    b.step(CYCLE)  # where the next step takes the arm
    ahead = a.taxel_raw_at(a.stepped_at + CYCLE)
    assert np.abs(ahead.astype(int) - b.taxel_raw().astype(int)).max() <= 1
    held = a.taxel_raw()
    assert (sp.full_scale - held.astype(int) - a.baseline.round()).max() > 100  # pressed (falling)
    assert np.abs(ahead.astype(int) - held.astype(int)).max() > 5  # and the arm moved on
    # at most a step either way: a stalled world is not extrapolated into the blue
    assert np.array_equal(a.taxel_raw_at(a.stepped_at + 1.0), ahead)


class LateSensor:
    """The in-process pad as a real one behaves: each tick gets the frame sampled a cycle
    before, stamped by a device clock of its own, arriving after a varying transfer."""

    def __init__(self, inner, seed: int = 0) -> None:  # a SimSensor
        self.inner = inner
        self.profile = inner.profile
        self.rows, self.cols = inner.rows, inner.cols
        self._rng = np.random.default_rng(seed)
        self._pending: TactileFrame | None = None

    @property
    def baseline(self) -> np.ndarray:
        return self.inner.baseline

    def open(self) -> None:
        self.inner.open()

    def latest(self) -> TactileFrame | None:
        now = self.inner.latest()  # sampled at this tick's instant; delivered next tick
        out, self._pending = self._pending, now
        if out is None:
            return None
        delay = 0.0 if out.seq % 4 == 0 else float(self._rng.uniform(0.0, 0.003))
        return TactileFrame(out.host_time + delay, 7.5 + out.host_time, out.seq, out.raw,
                            out.pressure)

    def close(self) -> None:
        self.inner.close()


def test_late_frames_calibrate_as_well_and_replay_identically(profiles, tmp_path) -> None:
    """Frames a cycle old (as over the wire) leave the accuracy of the in-process simulation,
    and the recording re-estimates to the identical frame. Paired with the tick's own pose,
    the same run is off by about 0.1 degree."""
    from conftest import pose_errors

    from tactcal.drivers.sim import SimRobot, SimSensor
    from tactcal.kinematics import ArmModel
    from tactcal.profile import load_procedure
    from tactcal.recording import McapRecorder
    from tactcal.run.procedure import Calibration
    from tactcal.run.reestimate import reestimate
    from tactcal.sim.world import SimWorld

    rp, sp, _ = profiles
    # the paper's full sequence: on its 90 s of data the thresholds tell right pairing from a
    # tick's own pose (0.1 deg); a 30 s default run's own spread reaches 0.03 deg
    pp = load_procedure("paper")
    world = SimWorld(rp, sp, seed=1, noise="realistic")
    path = tmp_path / "late.mcap"
    rec = McapRecorder(path, joint_names=rp.joints, flange_pose=ArmModel(rp).fk)
    rec.metadata({"command": "test", "robot": rp.model_dump()})
    sensor = LateSensor(SimSensor(world, sp))
    result = Calibration(SimRobot(world, rp, rp.cycle_s), sensor, rp, sp, pp,
                         recorder=rec).run()
    rec.close()
    t_err, r_err = pose_errors(result.frame.T, world.e_T_s)
    assert t_err < 0.3e-3 and np.degrees(r_err) < 0.02, (t_err, np.degrees(r_err))
    frame, _, info = reestimate(path, rp, sp, pp)
    assert info["complete"] and frame.T.tobytes() == result.frame.T.tobytes()
    assert frame.covariance.tobytes() == result.frame.covariance.tobytes()
