"""track-edge: a calibrated frame traces the edge, a moved frame shows, the servo's bounds and
safe stops, the command line's contract."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from _verify_helpers import calibrated
from conftest import run_cli
from session_util import tool_in_3d_view

from tactcal.devices import ControlMode
from tactcal.errors import SafetyStop
from tactcal.perception.line_features import NO_LINE, LineContact
from tactcal.perception.tactile import NO_CONTACT
from tactcal.profile import EdgeParams, load_procedure, load_robot, load_sensor
from tactcal.registry import DeviceContext, open_robot, open_sensor
from tactcal.result.toolframe import ToolFrame
from tactcal.run.primitives import Tick
from tactcal.run.tracking import EdgeTracking, FollowEdge
from tactcal.sim.edge import EdgeWorld, edge_from_summary

SEED = 2


def _frame(seed: int, shift_m: np.ndarray | None = None) -> ToolFrame:
    result, _ = calibrated(seed)  # the world of calibrate --sim --seed SEED
    T = result.frame.T.copy()
    if shift_m is not None:
        T[:3, 3] += T[:3, :3] @ shift_m  # along the sensor's own axes
    return ToolFrame(T=T, parent_frame=result.frame.parent_frame)


def _track(seed: int, frame: ToolFrame, shape: str, overrides: list[str] | None = None,
           wrap_robot=None, wrap_sensor=None):
    rp, sp = load_robot("lwr4plus"), load_sensor("myrmex16")
    pp = load_procedure("default", overrides or [])
    world = EdgeWorld(rp, sp, seed=seed, shape=shape)
    ctx = DeviceContext(rp, sp, world)
    robot, sensor = open_robot("sim://", ctx), open_sensor("sim://", ctx)
    robot = wrap_robot(robot) if wrap_robot else robot
    sensor = wrap_sensor(sensor) if wrap_sensor else sensor
    run = EdgeTracking(frame, robot, sensor, rp, sp, pp)
    try:
        result = run.run()
    finally:
        robot.close()
        sensor.close()
    result.add_truth(world.edge.distance)
    return result, world


@pytest.mark.parametrize("shape", ["straight", "arc", "s-curve"])
def test_a_calibrated_frame_traces_the_edge_within_half_a_millimetre(shape) -> None:
    result, world = _track(SEED, _frame(SEED), shape)
    assert result.passed
    assert result.ended == "length"
    assert result.traced_length_m >= 0.05
    assert result.edge_rms_error_mm < 0.5
    assert result.max_force_n < load_procedure("default").servo.max_force_n
    assert world.mode is ControlMode.MONITOR


def test_a_frame_moved_by_3_mm_shows_in_the_rms() -> None:
    """The trace comes through the chain: a frame 3 mm off along the normal puts it 3 mm off."""
    result, _ = _track(SEED, _frame(SEED, np.array([0.0, 0.0, 0.003])), "arc")
    assert result.traced_length_m >= 0.05  # it still follows the edge...
    assert 2.5 < result.edge_rms_error_mm < 3.5  # ...but 3 mm off it
    assert not result.passed


def test_held_on_the_pads_y_axis_a_frame_moved_along_x_shows() -> None:
    """Along pad x the servo holds the line on x, so an x error slides the points along the
    edge, unseen; holding the line on y makes the same error cross it."""
    moved = _frame(SEED, np.array([0.003, 0.0, 0.0]))
    along, _ = _track(SEED, moved, "straight")
    assert along.edge_rms_error_mm < 0.5
    rp, sp = load_robot("lwr4plus"), load_sensor("myrmex16")
    pp = load_procedure("default", ["edge.pad_axis=y"])
    world = EdgeWorld(rp, sp, seed=SEED, shape="straight", along="y")
    ctx = DeviceContext(rp, sp, world)
    result = EdgeTracking(moved, open_robot("sim://", ctx), open_sensor("sim://", ctx), rp, sp,
                          pp).run()
    result.add_truth(world.edge.distance)
    assert result.traced_length_m >= 0.05
    assert 2.5 < result.edge_rms_error_mm < 3.5


def test_the_trace_stops_where_the_edge_ends() -> None:
    result, world = _track(SEED, _frame(SEED), "straight", ["edge.length_m=0.3"])
    assert result.ended == "edge ended"
    # the edge runs 12-16 cm ahead of the pad's centre; the trace stops short of its end
    assert 0.08 < result.traced_length_m < world.edge.u_range[1]
    assert result.edge_rms_error_mm < 0.5


def test_past_the_edges_end_no_point_is_extrapolated() -> None:
    """Run on to where the line leaves the pad: the points stay on the edge, none past its end."""
    result, world = _track(SEED, _frame(SEED), "arc", ["edge.length_m=0.3", "edge.end_margin_m=0"])
    assert result.ended == "edge ended"
    assert result.edge_rms_error_mm < 0.5
    assert result.edge_max_error_mm < 1.0


class _Pose:
    def __init__(self) -> None:
        self.T = np.eye(4)

    def __call__(self) -> np.ndarray:
        return self.T


def _follow(p: EdgeParams, line: LineContact, traced: float = 0.0):
    pose = _Pose()
    prim = FollowEdge(p, np.eye(3), np.array([0.0, 0.0, 0.1]), lambda: line, lambda: traced, pose)
    return prim, pose


LINE = LineContact(True, 0.1, 0.002, 0.0, 0.03, 0.03, 20.0, 1.0, 60, 0.0, 0.002)


def test_follow_steers_to_centre_and_align_and_slides() -> None:
    p = EdgeParams()
    prim, _ = _follow(p, LINE)
    goal = prim.step(Tick(1.0, 0.004, NO_CONTACT, np.eye(4)))
    # along the line at speed, plus towards it (the line sits at +2 mm along its normal)
    along, across = goal.v_s @ LINE.direction, goal.v_s @ LINE.normal
    assert across == pytest.approx(p.k_offset * 0.002)
    assert goal.w_e == pytest.approx([0.0, 0.0, p.k_angle * 0.1])  # turn about the normal
    # slowed while the line is off the axis (0.1 of ALIGNED_RAD 0.35), and the turn rate capped
    assert along == pytest.approx(p.speed_m_s * (1 - 0.1 / 0.35))
    prim, _ = _follow(p, LINE._replace(angle=1.0))
    assert prim.step(Tick(1.0, 0.004, NO_CONTACT, np.eye(4))).w_e[2] == pytest.approx(p.max_turn_rate_rad_s)
    assert goal.pivot and goal.force


def test_follow_holds_without_a_line_and_ends_on_length_or_edge_end() -> None:
    p = EdgeParams()
    prim, _ = _follow(p, NO_LINE)
    goal = prim.step(Tick(1.0, 0.004, NO_CONTACT, np.eye(4)))
    assert goal.force and not goal.v_s.any() and not goal.w_e.any()
    prim, _ = _follow(p, LINE, traced=p.length_m)
    assert prim.step(Tick(1.0, 0.004, NO_CONTACT, np.eye(4))) is None and prim.ended == "length"
    prim, _ = _follow(p, LINE._replace(lead=p.end_margin_m / 2))
    assert prim.step(Tick(1.0, 0.004, NO_CONTACT, np.eye(4))) is None and prim.ended == "edge ended"


def test_follow_is_bounded_in_travel_and_turn() -> None:
    p = EdgeParams()
    prim, pose = _follow(p, LINE)
    prim.step(Tick(0.0, 0.004, NO_CONTACT, np.eye(4)))
    pose.T = np.eye(4)
    pose.T[0, 3] = p.length_m + 0.051  # the pad's centre beyond length + 5 cm
    with pytest.raises(SafetyStop, match="beyond the bound"):
        prim.step(Tick(0.1, 0.004, NO_CONTACT, np.eye(4)))
    prim, pose = _follow(p, LINE)
    prim.step(Tick(0.0, 0.004, NO_CONTACT, np.eye(4)))
    c, s = np.cos(p.max_turn_rad + 0.1), np.sin(p.max_turn_rad + 0.1)
    pose.T = np.eye(4)
    pose.T[:2, :2] = [[c, -s], [s, c]]
    pose.T[:3, 3] = -pose.T[:3, :3] @ np.array([0.0, 0.0, 0.1]) + np.array([0.0, 0.0, 0.1])
    with pytest.raises(SafetyStop, match="turned the tool"):
        prim.step(Tick(0.1, 0.004, NO_CONTACT, np.eye(4)))


class _HeavySensor:
    """A sensor whose pressure jumps tenfold after some frames (something presses the pad)."""

    def __init__(self, sensor, after: int) -> None:
        self._s, self._n, self._after = sensor, 0, after
        self.baseline = getattr(sensor, "baseline", None)

    def __getattr__(self, name):
        return getattr(self._s, name)

    def latest(self):
        f = self._s.latest()
        self._n += 1
        if f is not None and self._n > self._after:
            f = dataclasses.replace(f, pressure=f.pressure * 10)
        return f


class _InterruptingRobot:
    def __init__(self, robot, after: int) -> None:
        self._r, self._n, self._after = robot, 0, after

    def __getattr__(self, name):
        return getattr(self._r, name)

    def read(self):
        self._n += 1
        if self._n == self._after:
            raise KeyboardInterrupt
        return self._r.read()


def test_over_force_ends_in_a_safe_stop() -> None:
    worlds = []

    def robot(r):
        worlds.append(r)
        return r

    with pytest.raises(SafetyStop, match="over-force"):
        _track(SEED, _frame(SEED), "straight", wrap_robot=robot,
               wrap_sensor=lambda s: _HeavySensor(s, 3500))
    assert worlds[0].world.mode is ControlMode.MONITOR


def test_ctrl_c_while_following_ends_in_a_safe_stop() -> None:
    held = []

    def robot(r):
        held.append(r)
        return _InterruptingRobot(r, 3500)  # in the slide (approach and settle take ~2500)

    with pytest.raises(SafetyStop):
        _track(SEED, _frame(SEED), "straight", wrap_robot=robot)
    assert held[0].world.mode is ControlMode.MONITOR


# ---------------------------------------------------------------------- the command line


@pytest.fixture(scope="module")
def frame_file(tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("edge") / "tool.yaml"
    calibrated(SEED)[0].frame.save(path, force=True)
    return str(path)


def test_cli_json_outputs_and_replay(frame_file, tmp_path, monkeypatch, capsys) -> None:
    csv, rec = tmp_path / "trace.csv", tmp_path / "run.mcap"
    code, out, err = run_cli(monkeypatch, capsys, "track-edge", frame_file, "--sim", "--seed",
                             str(SEED), "--json", "-o", str(csv), "--record", str(rec))
    assert code == 0, err
    data = json.loads(out)
    assert data["passed"] is True
    assert data["traced_length_m"] >= 0.05
    assert 0.0 < data["edge_rms_error_mm"] < 0.5
    assert 0.0 < data["max_force_n"] < 5.0
    rows = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert rows.shape[1] == 8 and len(rows) > 100
    assert (tmp_path / "trace.png").read_bytes()[:4] == b"\x89PNG"
    tool_in_3d_view(rec, calibrated(SEED)[0].frame.T)  # as calibrate's recording shows it
    edge = edge_from_summary(data["edge"])  # the recorded truth rebuilds the same curve
    assert edge.length_m == pytest.approx(data["edge"]["length_m"])
    # the recording replays to the same trace
    code, out2, err = run_cli(monkeypatch, capsys, "track-edge", frame_file, "--replay", str(rec),
                              "--json", "-o", str(tmp_path / "again.csv"))
    assert code == 0, err
    again = json.loads(out2)
    assert again["traced_length_m"] == pytest.approx(data["traced_length_m"], abs=1e-9)
    assert again["edge_rms_error_mm"] == pytest.approx(data["edge_rms_error_mm"], abs=1e-9)


@pytest.mark.parametrize(("args", "message"), [
    ([], "give one of --sim"),
    (["--sim", "--sim-noise", "harsh"], "harsh effects"),
    (["--sim", "--sim-edge", "zigzag"], "--sim-edge zigzag"),
    (["--robot", "sim://"], "give both --robot URL and --sensor URL"),
    (["--sim", "--set", "edge.speed_m_s=1"], "edge.speed_m_s"),
])
def test_cli_bad_input_is_one_line(frame_file, tmp_path, monkeypatch, capsys, args, message) -> None:
    code, out, err = run_cli(monkeypatch, capsys, "track-edge", frame_file, *args,
                             "-o", str(tmp_path / "t.csv"))
    assert code == 2
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "t.csv").exists()


def test_cli_refuses_an_existing_csv_before_anything_moves(frame_file, tmp_path, monkeypatch,
                                                           capsys) -> None:
    csv = tmp_path / "t.csv"
    csv.write_text("keep")
    rec = tmp_path / "r.mcap"
    code, _, err = run_cli(monkeypatch, capsys, "track-edge", frame_file, "--sim", "-o", str(csv),
                           "--record", str(rec))
    assert code == 2 and "exists already" in err
    assert csv.read_text() == "keep" and not rec.exists()
