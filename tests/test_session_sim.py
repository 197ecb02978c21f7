"""A simulated calibration, recorded, gives the identical frame from the recording alone."""

from __future__ import annotations

import numpy as np
import pytest

from tactcal.devices import ControlMode
from tactcal.estimators.capture import Capture
from tactcal.estimators.kinematic_error import KinematicUncertainty
from tactcal.estimators.pipeline import CalibrationEstimator
from tactcal.estimators.solve import solve_capture
from tactcal.kinematics import ArmModel
from tactcal.perception.pairing import PosePairing
from tactcal.perception.tactile import NO_CONTACT, FeatureExtractor
from tactcal.profile import load_procedure, load_robot, load_sensor
from tactcal.recording import STATE_EVENT, EndOfRecording, McapRecorder, SessionEvent, open_session
from tactcal.registry import DeviceContext, open_robot, open_sensor
from tactcal.run.procedure import Calibration
from tactcal.sim.world import SimWorld


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    rp, sp = load_robot("lwr4plus"), load_sensor("myrmex16")
    pp = load_procedure("default", ["estimators.max_rounds=1"])
    world = SimWorld(rp, sp, seed=4, noise="realistic")
    ctx = DeviceContext(rp, sp, world)
    robot, sensor = open_robot("sim://", ctx), open_sensor("sim://", ctx)
    path = tmp_path_factory.mktemp("sim") / "cal.mcap"
    rec = McapRecorder(path, joint_names=rp.joints, flange_pose=ArmModel(rp).fk, robot=rp)
    rec.metadata({"command": "calibrate", "robot": rp, "sensor": sp, "procedure": pp,
                  "seed": 4, "noise": "realistic", "cycle_s": robot.cycle_s})
    rec.truth({"e_T_s": world.e_T_s})
    try:
        result = Calibration(robot, sensor, rp, sp, pp, recorder=rec).run()
        rec.tool_frame(result.frame)  # as calibrate does
    finally:
        rec.close()
        robot.close()
        sensor.close()
    return path, result, (rp, sp, pp), world.e_T_s.copy()


def reestimate(path, rp, sp, pp):
    """The estimators alone over the recorded ticks, as `calibrate --replay` does."""
    session = open_session(path)
    arm, fx = ArmModel(rp), FeatureExtractor(sp)
    capture = Capture(sp)
    est = CalibrationEstimator(sp, pp.estimators, pp.teach_in, capture=capture)
    pairing = PosePairing()
    for item in session.stream():
        if isinstance(item, SessionEvent):
            if item.kind == "phase_start":
                capture.begin(item.text)
                est.begin(item.text)
            elif item.kind == "phase_end":
                est.end()
                capture.end()
            continue
        state, frame, _, _ = item
        contact = NO_CONTACT if frame is None else fx(frame.pressure)
        g_T_e, _ = arm.fk_jacobian(state.q)
        pairing.add(state.host_time, g_T_e)
        t, pose = pairing.pair(frame)
        capture.observe(t, pose, contact, q=state.q)  # the capture first: the estimators read it
        est.observe(t, pose, contact, q=state.q)
    kin = KinematicUncertainty(arm, rp.kinematic_accuracy)  # as the live run's batch
    return solve_capture(capture, est.e_R_s, est.r_es, pp.estimators, kin, pp.object,
                         pp.quality), session


def test_reestimation_gives_the_identical_frame(live):
    path, result, (rp, sp, pp), truth = live
    batch, session = reestimate(path, rp, sp, pp)
    assert session.complete and session.n_ticks == result.ticks
    assert batch.e_R_s.tobytes() == result.batch.e_R_s.tobytes()
    assert batch.r_es.tobytes() == result.batch.r_es.tobytes()
    assert batch.covariance.tobytes() == result.batch.covariance.tobytes()
    # metadata as loaded, and the truth only in its own channel
    assert session.metadata["robot"]["name"] == "lwr4plus"
    assert session.metadata["procedure"]["estimators"]["max_rounds"] == 1
    assert np.array_equal(np.asarray(session.truth()[0]["e_T_s"]), truth)
    assert "e_T_s" not in str(session.metadata)


def test_replay_drivers_feed_the_recorded_ticks(live):
    path, result, (rp, sp, pp), _ = live
    ctx = DeviceContext(rp, sp)
    robot = open_robot(f"replay://{path}", ctx)
    sensor = open_sensor(f"replay://{path}", ctx)
    assert robot.n_joints == 7 and robot.cycle_s == 0.004 and (sensor.rows, sensor.cols) == (16, 16)
    assert sensor.latest() is None  # before the first tick, as a sensor before its first frame
    session = open_session(path)
    recorded = list(session.ticks())
    opened = next(e for e in session.events() if e.kind == STATE_EVENT)
    assert opened.text == "open"
    state = robot.open()  # the state the live robot's open() gave, not a recorded tick
    assert state.host_time == opened.data["host_time"] and state.q.tolist() == opened.data["q"]
    assert robot.stats()["ticks"] == 0
    for st, fr, q_cmd, _ in recorded:
        state = robot.read()
        assert state.host_time == st.host_time and state.q.tobytes() == st.q.tobytes()
        frame = sensor.latest()
        assert (frame is None) == (fr is None)
        if fr is not None:
            assert frame.seq == fr.seq and frame.pressure.tobytes() == fr.pressure.tobytes()
        if q_cmd is not None:
            robot.command(q_cmd)
    with pytest.raises(EndOfRecording, match="end of recording"):
        robot.read()
    assert robot.stats()["max_command_diff_rad"] == 0.0 and robot.stats()["ticks_left"] == 0
    robot.close()
    sensor.close()


def test_replay_set_mode_and_options(live, tmp_path):
    path, _, (rp, sp, _), _ = live
    ctx = DeviceContext(rp, sp)
    robot = open_robot(f"replay://{path}?rate=0", ctx)
    states = [e for e in open_session(path).events() if e.kind == STATE_EVENT]
    assert [e.text for e in states[:3]] == ["open", "gravity", "position"]
    robot.open()
    s = robot.set_mode(ControlMode.GRAVITY)  # the state the live set_mode gave, no tick taken
    assert s.host_time == states[1].data["host_time"] and s.mode is ControlMode(states[1].data["mode"])
    assert robot.stats()["ticks"] == 0 and robot.stats()["mode_mismatches"] == 0
    robot.set_mode(ControlMode.MONITOR)  # another mode than the live run asked for here
    assert robot.stats()["mode_mismatches"] == 1
    from tactcal.registry import UrlError
    with pytest.raises(UrlError, match="options differ"):
        open_sensor(f"replay://{path}?rate=1", ctx)
    with pytest.raises(UrlError, match="unknown option"):
        open_robot(f"replay://{path}?speed=2", DeviceContext())
    with pytest.raises(UrlError, match="rate must be"):
        open_robot(f"replay://{path}?rate=-1", DeviceContext())
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    from tactcal.recording import SessionError
    with pytest.raises(SessionError, match=r"\?partial=1"):
        open_robot(f"replay://{cut}", DeviceContext())
    r2 = open_robot(f"replay://{cut}?partial=1", DeviceContext())
    assert 0 < r2.feed.session.n_ticks < open_session(path).n_ticks


def test_replay_sensor_alone_steps_and_goes_stale(live):
    path, _, (rp, sp, _), _ = live
    sensor = open_sensor(f"replay://{path}", DeviceContext(rp, sp))
    recorded = [fr for _, fr, _, _ in open_session(path).ticks()]
    got = [sensor.latest() for _ in range(len(recorded) + 3)]
    assert [f.seq if f else None for f in got[:len(recorded)]] == \
        [f.seq if f else None for f in recorded]
    assert got[-1] is got[-2] is got[len(recorded) - 1]  # the last frame stays, and ages


def test_the_lean_reader_gives_what_the_full_one_does(live):
    path, *_ = live
    session = open_session(path)
    full = [i for i in session.stream()]
    lean = list(session.samples())
    assert len(full) == len(lean)
    for a, b in zip(full, lean, strict=True):
        if isinstance(a, SessionEvent):
            assert a == b
            continue
        state, frame, _, _ = a
        host_time, q, sample = b
        assert host_time == state.host_time and q.tobytes() == state.q.tobytes()
        assert (sample is None) == (frame is None)
        if frame is not None:
            assert sample.pressure.tobytes() == frame.pressure.tobytes()
            assert (sample.host_time, sample.device_time) == (frame.host_time, frame.device_time)


def test_a_3d_view_of_the_run(live):
    """What Foxglove's 3D and image panels need: /tf from the URDF's root to the flange at
    50 Hz, the estimate while it converges, /tf_static with the calibrated tactile_tool, the URDF
    with the tool, frame ids that are its links, wall-clock log times, a visible image."""
    from mcap.reader import make_reader

    decoder = pytest.importorskip("mcap_ros2.decoder")
    path, result, (rp, _, _), _ = live
    msgs: dict[str, list] = {}
    logs: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[decoder.DecoderFactory()])
        encodings = {c.message_encoding for c in reader.get_summary().channels.values()}
        for _, channel, message, msg in reader.iter_decoded_messages():
            msgs.setdefault(channel.topic, []).append(msg)
            logs.setdefault(channel.topic, []).append(message.log_time)
    assert encodings == {"cdr"}
    session = open_session(path)
    # log times: UTC at the start of the recording, advancing with the run's clock
    created_ns = session.metadata["recording"]["created_unix"] * 1e9
    ticks = msgs["/tactcal/tick"]
    assert abs(logs["/tactcal/tick"][0] - created_ns) < 5e9
    span_ns = logs["/tactcal/tick"][-1] - logs["/tactcal/tick"][0]
    assert span_ns == pytest.approx((ticks[-1].host_time - ticks[0].host_time) * 1e9, abs=2)
    # /tf: the arm's moving joints (lwr_base_link -> lwr_link_1 ... -> lwr_link_7) at 50 Hz of
    # the run's clock, the estimate beside them; tests/test_ros_tree.py checks them against
    # the URDF's forward kinematics
    arm = [m for m in msgs["/tf"] if m.transforms[0].child_frame_id != "tactile_tool_estimate"]
    assert {(t.header.frame_id, t.child_frame_id) for m in arm for t in m.transforms} == {
        ("lwr_base_link", "lwr_link_1"), *((f"lwr_link_{i}", f"lwr_link_{i + 1}") for i in range(1, 7))}
    assert len(arm) == pytest.approx(session.duration_s * 50, abs=2)
    est = [t for m in msgs["/tf"] for t in m.transforms if t.child_frame_id == "tactile_tool_estimate"]
    assert est and {t.header.frame_id for t in est} == {rp.flange_link}
    # /tf_static: the fixed flange joint from the start; at the end, with it, the calibrated
    # frame, float64 exact in translation, its quaternion the YAML's (w >= 0)
    start, end = msgs["/tf_static"]
    assert [(t.header.frame_id, t.child_frame_id) for t in start.transforms] == [
        ("lwr_link_7", rp.flange_link)]
    (tf,) = [t for t in end.transforms if t.child_frame_id == "tactile_tool"]
    assert tf.header.frame_id == rp.flange_link
    v, r = tf.transform.translation, tf.transform.rotation
    assert [v.x, v.y, v.z] == result.frame.T[:3, 3].tolist()
    assert np.allclose([r.x, r.y, r.z, r.w], result.frame.quaternion_xyzw, atol=1e-15)
    # /robot_description: the arm first, the arm with the tool at the end
    first, last = (m.data for m in msgs["/robot_description"][::len(msgs["/robot_description"]) - 1])
    assert '<link name="lwr_base_link"' in first and "tactile_tool" not in first
    assert '<link name="tactile_tool"' in last and last.startswith(first.split("</robot>")[0][:200])
    assert {m.header.frame_id for m in msgs["/flange_pose"]} == {"lwr_base_link"}
    # the image: raw (mono16, 12-bit values) and one for the eye that reaches white
    raw, shown = msgs["/tactile/image"], msgs["/tactile/image_display"]
    assert len(raw) == len(shown) and {m.header.frame_id for m in raw + shown} == {"tactile_tool"}
    assert {m.encoding for m in shown} == {"mono8"} and max(max(m.data) for m in shown) == 255
    peak = max(int(np.frombuffer(bytes(m.data), "<u2").max()) for m in raw)
    assert peak < 4096  # black in a 16-bit image: why the display image exists
