"""Recording round trip: exact values, MCAP readable by the mcap library, no overwrite."""

from __future__ import annotations

import json
from datetime import datetime

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from session_util import make_ticks, record, same_tick

from tactcal.atomic import OutputExists
from tactcal.devices import ControlMode, RobotState, TactileFrame
from tactcal.recording import McapRecorder, SessionEvent, cdr, default_session_path, open_session
from tactcal.recording.channels import TOPIC_TICK, TOPIC_TRUTH
from tactcal.recording.messages import link_level
from tactcal.recording.reader import decode_frame, decode_tick
from tactcal.recording.writer import encode_frame, encode_tick


def test_round_trip_is_bit_exact(tmp_path):
    ticks = make_ticks(400)
    path = tmp_path / "run.mcap"
    record(path, ticks)
    s = open_session(path)
    assert s.complete and s.problem is None
    back = list(s.ticks())
    assert len(back) == len(ticks) == s.n_ticks
    assert all(same_tick(a, b) for a, b in zip(ticks, back, strict=True))
    # a frame used by several ticks comes back as one object, as latest() gives it live
    assert back[4][1] is back[5][1] and back[3][1] is not back[4][1]
    assert s.metadata["command"] == "test" and s.metadata["recording"]["format_version"] == 2
    assert [e.kind for e in s.events()] == ["phase_start"] * 8
    assert s.events()[1].data == {"i": 50}
    assert s.truth() == [{"e_T_s": np.eye(4).tolist(), "note": "hidden"}]
    assert s.duration_s == pytest.approx(ticks[-1][0].host_time - ticks[0][0].host_time)


finite = st.floats(allow_nan=False, allow_infinity=True, width=64)


@settings(max_examples=60, deadline=None)
@given(host=st.floats(width=64), robot=finite, q=st.lists(st.floats(width=64), max_size=9),
       cmd=st.none() | st.lists(finite, min_size=1, max_size=9),
       text=st.text(max_size=20), phase=st.text(max_size=12), seq=st.integers(-1, 2**62),
       quality=st.integers(0, 3), extra=st.dictionaries(st.text(max_size=5), finite,
                                                          max_size=3))
def test_tick_codec_exact(host, robot, q, cmd, text, phase, seq, quality, extra):
    qa = np.array(q, dtype=float)
    data = encode_tick(host, robot, qa, qa[::-1].copy(), None if cmd is None else np.array(cmd),
                       "gravity", quality, False, text, phase, seq,
                       json.dumps(extra) if extra else "")
    state, q_cmd, ph, sq = decode_tick(data)
    assert np.float64(state.host_time).tobytes() == np.float64(host).tobytes()
    assert np.float64(state.robot_time).tobytes() == np.float64(robot).tobytes()
    assert state.q.tobytes() == qa.tobytes() and state.q_cmd.tobytes() == qa[::-1].tobytes()
    assert (q_cmd is None) == (cmd is None)
    if cmd is not None:
        assert q_cmd.tobytes() == np.array(cmd).tobytes()
    # the link figure is kept in four levels (3 = 1.0, a full link)
    assert (state.mode, state.link, state.power_on, state.error, ph, sq) == (
        ControlMode.GRAVITY, quality / 3, False, text, phase, seq)
    assert state.extra == extra


@settings(max_examples=30, deadline=None)
@given(rows=st.integers(2, 20), cols=st.integers(2, 20), dev=st.floats(width=64),
       wide=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_frame_codec_exact(rows, cols, dev, wide, seed):
    rng = np.random.default_rng(seed)
    raw = rng.integers(0, 65536, (rows, cols)).astype(np.uint16)
    pressure = rng.normal(size=(rows, cols)).astype(np.float64 if wide else np.float32)
    f = decode_frame(encode_frame(0.5, dev, 12, raw, pressure))
    assert f.raw.dtype == np.uint16 and f.raw.tobytes() == raw.tobytes()
    assert f.pressure.dtype == pressure.dtype and f.pressure.tobytes() == pressure.tobytes()
    assert np.float64(f.device_time).tobytes() == np.float64(dev).tobytes() and f.seq == 12


def test_mcap_library_reads_every_channel_with_its_schema(tmp_path):
    path = tmp_path / "run.mcap"
    ticks = make_ticks(120)
    record(path, ticks, flange_pose=lambda q: np.eye(4))
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {c.topic: (c.message_encoding, summary.schemas[c.schema_id].name,
                             summary.schemas[c.schema_id].encoding)
                   for c in summary.channels.values()}
        counts = summary.statistics.channel_message_counts
        by_topic = {c.topic: counts.get(c.id, 0) for c in summary.channels.values()}
        n_msgs = sum(1 for _ in reader.iter_messages())
    assert schemas == {
        "/tactcal/metadata": ("cdr", "tactcal_msgs/msg/Metadata", "ros2msg"),
        "/tactcal/events": ("cdr", "tactcal_msgs/msg/Event", "ros2msg"),
        "/sim/truth": ("cdr", "tactcal_msgs/msg/SimTruth", "ros2msg"),
        "/tactcal/tick": ("cdr", "tactcal_msgs/msg/Tick", "ros2msg"),
        "/tactcal/tactile_frame": ("cdr", "tactcal_msgs/msg/TactileFrame", "ros2msg"),
        "/joint_states": ("cdr", "sensor_msgs/msg/JointState", "ros2msg"),
        "/joint_command": ("cdr", "sensor_msgs/msg/JointState", "ros2msg"),
        "/flange_pose": ("cdr", "geometry_msgs/msg/PoseStamped", "ros2msg"),
        "/tactile/image": ("cdr", "sensor_msgs/msg/Image", "ros2msg"),
        "/tactile/image_display": ("cdr", "sensor_msgs/msg/Image", "ros2msg"),
        "/tf": ("cdr", "tf2_msgs/msg/TFMessage", "ros2msg"),
        "/tf_static": ("cdr", "tf2_msgs/msg/TFMessage", "ros2msg"),
        "/robot_description": ("cdr", "std_msgs/msg/String", "ros2msg"),
    }
    n_frames = len({t[1].seq for t in ticks if t[1] is not None})
    n_cmds = sum(t[2] is not None for t in ticks)
    assert by_topic == {"/tactcal/metadata": 2, "/tactcal/events": 3, "/sim/truth": 1,
                        "/tactcal/tick": 120, "/tactcal/tactile_frame": n_frames,
                        "/joint_states": 120, "/joint_command": n_cmds, "/flange_pose": 120,
                        "/tactile/image": n_frames, "/tactile/image_display": n_frames,
                        "/tf": 24, "/tf_static": 0, "/robot_description": 0}  # /tf: 0.48 s, 50 Hz
    assert n_msgs == sum(by_topic.values())
    assert summary.statistics.chunk_count >= 1


def test_ros2_decoder_agrees_with_hand_written_cdr(tmp_path):
    decoder = pytest.importorskip("mcap_ros2.decoder")  # cross-check where it is installed
    path = tmp_path / "run.mcap"
    ticks = make_ticks(30)
    pose = np.eye(4)
    pose[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # 90 deg about z
    pose[:3, 3] = [0.1, 0.2, 0.3]
    record(path, ticks, flange_pose=lambda q: pose)
    seen: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[decoder.DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(
                topics=["/tactcal/tick", "/joint_states", "/flange_pose", "/tactile/image",
                        "/tactcal/tactile_frame"]):
            seen.setdefault(channel.topic, []).append(msg)
    tick, js = seen["/tactcal/tick"][5], seen["/joint_states"][5]
    state = ticks[5][0]
    assert tick.host_time == state.host_time and list(tick.q) == state.q.tolist()
    assert tick.phase == ticks[5][3] and tick.mode == state.mode.value
    assert list(js.position) == state.q.tolist() and list(js.name) == [f"j{i}" for i in range(7)]
    p = seen["/flange_pose"][0].pose
    assert [p.position.x, p.position.y, p.position.z] == [0.1, 0.2, 0.3]
    assert [p.orientation.z, p.orientation.w] == pytest.approx([2 ** -0.5, 2 ** -0.5])
    img, fr = seen["/tactile/image"][0], seen["/tactcal/tactile_frame"][0]
    first = next(t[1] for t in ticks if t[1] is not None)
    assert (img.height, img.width, img.encoding, img.step) == (16, 16, "mono16", 32)
    assert bytes(img.data) == first.raw.astype("<u2").tobytes()
    assert list(fr.raw) == first.raw.reshape(-1).tolist() and fr.seq == first.seq


def test_every_message_decodes_with_the_ros2_decoder(tmp_path):
    """One serialization for every channel (rosbag2 refuses a file that mixes them), and every
    message of every channel decodes with mcap_ros2 from the schema text in the file."""
    decoder = pytest.importorskip("mcap_ros2.decoder")
    path = tmp_path / "run.mcap"
    record(path, make_ticks(120), flange_pose=lambda q: np.eye(4))
    by_topic: dict[str, list] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[decoder.DecoderFactory()])
        encodings = {c.message_encoding for c in reader.get_summary().channels.values()}
        for _, channel, _, msg in reader.iter_decoded_messages():
            by_topic.setdefault(channel.topic, []).append(msg)
    assert encodings == {"cdr"}
    meta = [json.loads(m.json) for m in by_topic["/tactcal/metadata"]]
    assert meta[0]["recording"]["format"] == "tactcal-session" and meta[1]["seed"] == 7
    ev = by_topic["/tactcal/events"][1]
    assert (ev.kind, ev.text, json.loads(ev.data_json)) == ("phase_start", "EP3", {"i": 50})
    assert json.loads(by_topic["/sim/truth"][0].json)["note"] == "hidden"
    s = open_session(path)  # and tactcal reads its own events back, by every path
    streamed = [x for x in s.stream() if isinstance(x, SessionEvent)]
    sampled = [x for x in s.samples() if isinstance(x, SessionEvent)]
    assert streamed == sampled == s.events() and len(streamed) == 3
    assert (streamed[1].host_time, streamed[1].data) == (ev.host_time, {"i": 50})


def test_truth_is_only_in_its_own_channel(tmp_path):
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path)
    rec.truth({"secret_marker": 123.456})
    rec.tick(RobotState(0.0, 0.0, np.zeros(7), np.zeros(7)), None, None, "x")
    rec.close()
    with open(path, "rb") as fh:
        hits = [c.topic for _, c, m in make_reader(fh).iter_messages()
                if b"secret_marker" in m.data]
    assert hits == [TOPIC_TRUTH]
    s = open_session(path)
    assert s.truth() == [{"secret_marker": 123.456}] and "secret_marker" not in s.metadata


def test_no_overwrite_without_force(tmp_path):
    path = tmp_path / "run.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(OutputExists, match="--force"):
        McapRecorder(path)
    assert path.read_bytes() == b"precious"
    rec = McapRecorder(path, force=True)
    rec.tick(RobotState(1.0, 1.0, np.zeros(2), np.zeros(2)), None, None, "x")
    rec.close()
    assert open_session(path).n_ticks == 1


def test_recorder_copies_reused_arrays(tmp_path):
    path = tmp_path / "run.mcap"
    q = np.zeros(3)
    raw = np.zeros((4, 4), np.uint16)
    rec = McapRecorder(path)
    for k in range(5):  # the caller reuses its buffers in place, as a tight loop would
        q[:] = k
        raw[:] = k
        frame = TactileFrame(k, k, k, raw, raw.astype(np.float32))
        rec.tick(RobotState(float(k), 0.0, q, q), frame, q, "x")
    rec.close()
    got = [(st.q[0], fr.raw[0, 0], cmd[0]) for st, fr, cmd, _ in open_session(path).ticks()]
    assert got == [(k, k, k) for k in range(5)]


def test_session_dir_is_per_user(monkeypatch, tmp_path):
    from tactcal.recording import session_dir

    monkeypatch.delenv("TACTCAL_SESSION_DIR", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "data"))
    assert session_dir() == tmp_path / "data" / "tactcal" / "sessions"
    monkeypatch.delenv("XDG_DATA_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert session_dir() == tmp_path / "home" / ".local" / "share" / "tactcal" / "sessions"
    monkeypatch.setenv("TACTCAL_SESSION_DIR", str(tmp_path / "mine"))
    assert default_session_path("verify").parent == tmp_path / "mine"


def test_default_session_path(tmp_path):
    now = datetime(2024, 3, 5, 14, 7, 9)
    p = default_session_path("calibrate", tmp_path / "sessions", now)
    assert p == tmp_path / "sessions" / "20240305-140709-calibrate.mcap"
    p.parent.mkdir()
    p.write_bytes(b"")
    assert default_session_path("calibrate", tmp_path / "sessions", now).name == \
        "20240305-140709-calibrate-2.mcap"


def test_writer_failure_is_reported_at_close(tmp_path, monkeypatch):
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path)

    def broken(item):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rec._state, "_write", broken)  # the writing thread's
    rec.tick(RobotState(0.0, 0.0, np.zeros(2), np.zeros(2)), None, None, "x")
    from tactcal.recording import RecordingError
    with pytest.raises(RecordingError, match="No space left"):
        rec.close()
    rec.tick(RobotState(0.0, 0.0, np.zeros(2), np.zeros(2)), None, None, "x")  # quiet now


def test_schema_texts_name_their_dependencies():
    assert "MSG: std_msgs/Header" in cdr.JOINT_STATE.schema
    assert "MSG: geometry_msgs/Quaternion" in cdr.POSE_STAMPED.schema
    assert TOPIC_TICK == "/tactcal/tick"


def test_bench_replay_command(tmp_path):
    from typer.testing import CliRunner

    from tactcal.cli import _register, app
    from tactcal.commands.bench_replay import bench_replay, write_synthetic_session

    _register()
    out = CliRunner().invoke(app, ["bench", "replay", "--seconds", "2"])
    assert out.exit_code == 0, out.output
    assert "x real time" in out.output and "MB per recorded minute" in out.output
    path = tmp_path / "syn.mcap"
    write_synthetic_session(path, seconds=2.0)
    calls = []
    r = bench_replay(path, reestimate=lambda s: calls.append(s.n_ticks))
    assert calls == [500] and r["ticks"] == 500 and r["frames"] == 500
    assert r["recorded_s"] == pytest.approx(1.996) and r["x_realtime_total"] > 0


def _format1_recording(path, ticks):
    """A recording as tactcal wrote it before format 2: metadata, events, truth as JSON."""
    from mcap.writer import Writer

    from tactcal.recording.writer import encode_tick

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="tactcal/0.1.0 mcap-python/1.2")
        ids = {}
        for topic in ("/tactcal/metadata", "/tactcal/events", "/sim/truth"):
            sid = w.register_schema(topic, "jsonschema", b"{}")
            ids[topic] = w.register_channel(topic, "json", sid)
        sid = w.register_schema(cdr.TICK.name, "ros2msg", cdr.TICK.schema.encode())
        ids[TOPIC_TICK] = w.register_channel(TOPIC_TICK, "cdr", sid)
        put = lambda topic, seq, data: w.add_message(ids[topic], 0, data, 0, seq)  # noqa: E731
        put("/tactcal/metadata", 1, json.dumps({"recording": {"format_version": 1}}).encode())
        put("/tactcal/metadata", 2, json.dumps({"seed": 7}).encode())
        put("/tactcal/events", 1, json.dumps({"host_time": 0.5, "kind": "phase_start",
                                              "text": "EP1", "data": {"i": 0}}).encode())
        for k, (state, _, q_cmd, phase) in enumerate(ticks):
            put(TOPIC_TICK, k + 1, encode_tick(
                state.host_time, state.robot_time, state.q, state.q_cmd, q_cmd, state.mode.value,
                link_level(state.link), state.power_on, state.error, phase, -1, ""))
        put("/sim/truth", 1, json.dumps({"note": "hidden"}).encode())
        w.finish()


def test_format1_recording_with_json_channels_still_reads(tmp_path):
    path = tmp_path / "old.mcap"
    ticks = [(s, None, c, p) for s, _, c, p in make_ticks(20)]
    for t in ticks:
        t[0].extra.clear()
    _format1_recording(path, ticks)
    s = open_session(path)
    assert s.n_ticks == 20 and s.metadata["seed"] == 7 and s.truth() == [{"note": "hidden"}]
    assert [(e.kind, e.text, e.data) for e in s.events()] == [("phase_start", "EP1", {"i": 0})]
    assert all(same_tick(a, b) for a, b in zip(s.ticks(), ticks, strict=True))
    streamed = [x for x in s.stream() if isinstance(x, SessionEvent)]
    sampled = [x for x in s.samples() if isinstance(x, SessionEvent)]
    assert streamed == sampled == s.events()


def test_bench_replay_messages_on_stderr(monkeypatch, capsys):
    from conftest import run_cli

    code, out, err = run_cli(monkeypatch, capsys, "bench", "replay", "--seconds", "1")
    assert code == 0 and out == "" and "x real time" in err
    assert "tactcal's walk" in err and "mcap's reader" in err  # the walk's measured case

