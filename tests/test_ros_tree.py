"""The recording's TF tree, read by tools nobody on the project wrote: rosbags (a rosbag2 reader
of its own) decodes the bag, Pinocchio's URDF parser and forward kinematics give the truth.

What a ROS user expects, from robot_state_publisher's own README (ros/robot_state_publisher,
README.md: from the URDF and the positions on joint_states, fixed joints go to the transient
local /tf_static once, movable joints to /tf whenever joint_states updates them):
every frame has one parent, the flange hangs under the arm's last link (``lwr_link_7``,
``panda_link7``), and /tf at a time is the URDF's forward kinematics at /joint_states of that
time. The calibrated tool is on /tf_static with the tool-frame YAML's quaternion (w >= 0),
the URDF at the end carries the pad, stamps are the log times to the nanosecond, and the file
ends with the metadata record rosbag2's MCAP plugin writes (ros2/rosbag2,
rosbag2_storage_mcap/src/mcap_storage.cpp: ``update_metadata`` writes a metadata record named
``rosbag2`` whose ``serialized_metadata`` is the bag's metadata YAML; ``read_metadata`` reads
it back, and ``ROS_DISTRO`` where older plugins put the distribution)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml

from tactcal.devices import ControlMode, RobotState, TactileFrame
from tactcal.profile import ProfileError, load_robot, load_sensor
from tactcal.recording import McapRecorder
from tactcal.result.toolframe import ToolFrame
from tactcal.result.urdf_export import PadBox

rosbags = pytest.importorskip("rosbags.highlevel")
pin = pytest.importorskip("pinocchio")

TICK_NS = 4_000_000  # a 4 ms cycle


def _rot(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _tool(parent: str) -> ToolFrame:
    # 170 deg about a tilted axis: the trace is negative, where a quaternion's sign is easy
    # to get opposite to the YAML's
    T = np.eye(4)
    T[:3, :3] = _rot([0.3, -0.9, 0.2], np.radians(170.0))
    T[:3, 3] = [0.011, -0.02, 0.083]
    return ToolFrame(T, parent)


def _record(path: Path, robot: str, n: int = 300) -> tuple[ToolFrame, list[np.ndarray]]:
    rp, sp = load_robot(robot), load_sensor("myrmex16")
    q0 = np.random.default_rng(3).uniform(-1.0, 1.0, 7)
    qs = []
    rec = McapRecorder(path, joint_names=rp.joints, robot=rp, pad=PadBox.from_sensor(sp))
    rec.metadata({"command": "test", "robot": {"joints": rp.joints}})
    for k in range(n):
        t = k * 0.004
        q = q0 + 0.8 * np.sin(np.arange(1, 8) * 0.9 * t)
        qs.append(q)
        frame = TactileFrame(t, float("nan"), k, np.full((16, 16), 2000, np.uint16),
                             np.zeros((16, 16), np.float32))
        rec.tick(RobotState(t, t, q, q, ControlMode.POSITION), frame, q, "EP1")
    tool = _tool(rp.flange_link)
    rec.tool_frame(tool)
    rec.close()
    return tool, qs


@pytest.fixture(scope="module", params=["lwr4plus", "panda"])
def bag(request, tmp_path_factory):
    try:
        load_robot(request.param).urdf_path()
    except ProfileError as exc:  # the Panda's URDF comes with tactcal[panda]
        pytest.skip(str(exc))
    path = tmp_path_factory.mktemp("ros") / f"{request.param}.mcap"
    tool, _ = _record(path, request.param)
    msgs: dict[str, list] = {}
    with rosbags.AnyReader([path]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        start = reader.start_time
        for conn, log_ns, raw in reader.messages():
            if conn.topic.startswith("/tactcal") or conn.topic == "/sim/truth":
                continue
            msgs.setdefault(conn.topic, []).append((log_ns, reader.deserialize(raw, conn.msgtype)))
    return request.param, path, tool, msgs, counts, start


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _T(tf) -> np.ndarray:
    t, r = tf.transform.translation, tf.transform.rotation
    q = pin.Quaternion(r.w, r.x, r.y, r.z)  # Pinocchio's constructor takes w first
    T = np.eye(4)
    T[:3, :3] = q.toRotationMatrix()
    T[:3, 3] = [t.x, t.y, t.z]
    return T


def test_one_parent_per_frame_and_the_flange_under_the_last_link(bag):
    robot, _, _, msgs, _, _ = bag
    parent: dict[str, set[str]] = {}
    for topic in ("/tf", "/tf_static"):
        for _, m in msgs[topic]:
            for tf in m.transforms:
                parent.setdefault(tf.child_frame_id, set()).add(tf.header.frame_id)
    assert all(len(p) == 1 for p in parent.values()), parent
    last = {"lwr4plus": ("lwr_link_7", "lwr_flange"), "panda": ("panda_link7", "panda_link8")}
    link7, flange = last[robot]
    assert parent[flange] == {link7}
    assert parent["tactile_tool"] == {flange}
    # the tree is the URDF's: every /tf and /tf_static edge is a joint of /robot_description
    urdf = ET.fromstring(msgs["/robot_description"][-1][1].data)
    joints = {(j.find("parent").get("link"), j.find("child").get("link"))
              for j in urdf.findall("joint")}
    assert {(next(iter(p)), c) for c, p in parent.items() if c != "tactile_tool_estimate"} <= joints


def test_tf_is_the_urdf_forward_kinematics_at_joint_states(bag):
    robot, _, _, msgs, _, _ = bag
    urdf = msgs["/robot_description"][0][1].data
    model = pin.buildModelFromXML(urdf)
    data = model.createData()
    static = {tf.child_frame_id: (tf.header.frame_id, _T(tf))
              for tf in msgs["/tf_static"][-1][1].transforms}
    joints = {log: m for log, m in msgs["/joint_states"]}
    flange = {"lwr4plus": "lwr_flange", "panda": "panda_link8"}[robot]
    fid = model.getFrameId(flange)
    worst, checked = 0.0, 0
    for log, m in msgs["/tf"]:
        if m.transforms[0].child_frame_id == "tactile_tool_estimate":
            continue
        js = joints[log]  # a /tf message has the /joint_states of its time
        q = pin.neutral(model)
        for name, v in zip(js.name, js.position, strict=True):
            jm = model.joints[model.getJointId(name)]
            q[jm.idx_q] = v
        pin.framesForwardKinematics(model, data, q)
        edges = {tf.child_frame_id: (tf.header.frame_id, _T(tf)) for tf in m.transforms}
        edges.update(static)
        T, link = np.eye(4), flange
        while link in edges:  # compose the chain from the flange up to the root
            up, T_up = edges[link]
            T, link = T_up @ T, up
        assert link == {"lwr4plus": "lwr_base_link", "panda": "panda_link0"}[robot]  # the root
        worst = max(worst, float(np.abs(T - data.oMf[fid].homogeneous).max()))
        checked += 1
    assert checked > 50
    assert worst < 1e-9, worst


def test_stamps_are_the_log_times_to_the_nanosecond(bag):
    _, _, _, msgs, _, _ = bag
    for topic in ("/joint_states", "/joint_command", "/flange_pose", "/tactile/image",
                  "/tactile/image_display", "/tf", "/tf_static"):
        for log, m in msgs.get(topic, []):
            stamps = [tf.header.stamp for tf in m.transforms] if hasattr(m, "transforms") \
                else [m.header.stamp]
            assert all(_ns(s) == log for s in stamps), topic
    logs = [log for log, _ in msgs["/joint_states"]]
    # a 4 ms cycle is 4 000 000 ns apart, not 3 999 744 (seconds since 1970 in a float64)
    assert set(np.diff(logs).tolist()) == {TICK_NS}


def test_the_tool_on_tf_static_as_the_yaml_writes_it(bag):
    _, _, tool, msgs, _, _ = bag
    (tf,) = [t for t in msgs["/tf_static"][-1][1].transforms if t.child_frame_id == "tactile_tool"]
    r, t = tf.transform.rotation, tf.transform.translation
    assert [r.x, r.y, r.z, r.w] == pytest.approx(tool.quaternion_xyzw.tolist(), abs=1e-15)
    assert r.w >= 0 and tool.quaternion_xyzw[3] >= 0
    assert [t.x, t.y, t.z] == tool.translation.tolist()
    assert tf.header.frame_id == tool.parent_frame


def test_the_end_of_run_urdf_has_the_tool_and_its_pad(bag):
    _, _, tool, msgs, _, _ = bag
    first, last = (ET.fromstring(m.data) for _, m in (msgs["/robot_description"][0],
                                                      msgs["/robot_description"][-1]))
    assert first.find("link[@name='tactile_tool']") is None
    link = last.find("link[@name='tactile_tool']")
    sx, sy = load_sensor("myrmex16").size_m
    for part in ("visual", "collision"):
        size = [float(v) for v in link.find(f"{part}/geometry/box").get("size").split()]
        assert size[:2] == pytest.approx([sx, sy])
    (joint,) = [j for j in last.findall("joint") if j.find("child").get("link") == "tactile_tool"]
    assert joint.find("parent").get("link") == tool.parent_frame


def test_the_rosbag2_metadata_record(bag):
    from mcap.reader import make_reader

    _, path, _, _, counts, start = bag
    with open(path, "rb") as fh:
        records = [m for m in make_reader(fh).iter_metadata() if m.name == "rosbag2"]
    assert len(records) == 1
    meta = yaml.safe_load(records[0].metadata["serialized_metadata"])
    assert records[0].metadata["ROS_DISTRO"] == meta["ros_distro"] != ""
    assert meta["storage_identifier"] == "mcap" and meta["relative_file_paths"] == [path.name]
    assert meta["starting_time"]["nanoseconds_since_epoch"] == start
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert {k: t["message_count"] for k, t in topics.items() if t["message_count"]} == \
        {k: v for k, v in counts.items() if v}
    assert meta["message_count"] == sum(counts.values())
    assert topics["/tf"]["topic_metadata"]["type"] == "tf2_msgs/msg/TFMessage"
    assert "durability: 1" in topics["/tf_static"]["topic_metadata"]["offered_qos_profiles"]
