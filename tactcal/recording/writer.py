"""Writing a session recording (MCAP): every raw stream of a run, off the control tick.

One run, one ``.mcap`` file; its channels are :mod:`tactcal.recording.channels`. Log
times are wall-clock (UTC); the run's own clock stays in the messages.

Crash safety: the recorder's calls only enqueue; a writer (a thread, or a child process:
:mod:`tactcal.recording.writer_process`) encodes and closes an MCAP chunk at least every
``flush_interval_s`` (0.2 s) of wall time, then fsyncs. A crash or power cut loses what was
queued or in the open chunk: at most about ``flush_interval_s`` plus one fsync. Shorter
chunks compress worse and cost one fsync each; 0.2 s keeps the loss under a quarter of a
second at about five small writes a second. A writer process outlives a crash of the run's
own: it sees its input end and closes the file with what it was handed.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import os
import queue
import tempfile
import threading
import time
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np

from tactcal import __version__
from tactcal.atomic import check_writable
from tactcal.devices import RobotState, TactileFrame
from tactcal.errors import InputError
from tactcal.recording import cdr
from tactcal.recording.channels import (
    CHANNELS,
    ESTIMATE_FRAME,
    FORMAT,
    FORMAT_VERSION,
    LATCHED_QOS,
    TOOL_FRAME,
    TOPIC_COMMAND,
    TOPIC_DESCRIPTION,
    TOPIC_EVENTS,
    TOPIC_FRAME,
    TOPIC_IMAGE,
    TOPIC_IMAGE_DISPLAY,
    TOPIC_JOINTS,
    TOPIC_META,
    TOPIC_POSE,
    TOPIC_TF,
    TOPIC_TF_STATIC,
    TOPIC_TICK,
    TOPIC_TRUTH,
)
from tactcal.recording.errors import RecordingError
from tactcal.recording.messages import link_level
from tactcal.recording.tftree import TfTree, Transform
from tactcal.recording.tftree import quat_xyzw as _quat_xyzw

if TYPE_CHECKING:
    from tactcal.profile import RobotProfile
    from tactcal.recording.live_view import LiveView
    from tactcal.recording.writer_process import WriterProcess
    from tactcal.result.toolframe import ToolFrame
    from tactcal.result.urdf_export import PadBox

TF_INTERVAL_S = 0.02  # /tf at 50 Hz of the run's clock: smooth in a 3D view, 1/50 of the ticks
_DISPLAY_MIN_SPAN = 64  # raw counts: a flat, unloaded frame stays dark in the display image
FLUSH_INTERVAL_S = 0.2
_CHUNK_CAP = 8 << 20  # bytes: a size cap besides the time-based flush
_COMPRESSION = {"zstd": "ZSTD", "lz4": "LZ4", "none": "NONE"}  # mcap's CompressionType names


# --------------------------------------------------------------------------- JSON


def _plain(obj: Any) -> Any:
    """Plain JSON types; non-finite floats become null so the JSON stays strict."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [_plain(v) for v in obj]
    if isinstance(obj, bool | int | str) or obj is None:
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return _plain(obj.item())
    if isinstance(obj, enum.Enum):
        return _plain(obj.value)
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "model_dump"):  # pydantic models (profiles)
        return _plain(obj.model_dump(mode="json"))
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return _plain(dataclasses.asdict(obj))
    if isinstance(obj, bytes):
        return obj.hex()
    return str(obj)


def _json_bytes(obj: Any) -> bytes:
    return json.dumps(_plain(obj), allow_nan=False, separators=(",", ":")).encode()


def _extra_json(extra: dict) -> str:
    # Python's float repr round-trips exactly; NaN/Infinity tokens are kept (read back by us)
    return json.dumps(extra, default=lambda o: _plain(o), separators=(",", ":")) if extra else ""



# --------------------------------------------------------------------------- tick and frame


def encode_tick(host_time: float, robot_time: float, q: np.ndarray, q_cmd_robot: np.ndarray,
                q_cmd: np.ndarray | None, mode: str, quality: int, power_on: bool, error: str,
                phase: str, frame_seq: int, extra_json: str) -> bytes:
    """tactcal_msgs/msg/Tick (no command: ``has_command`` false, ``q_cmd`` empty)."""
    return cdr.TICK.encode(host_time, robot_time, q, q_cmd_robot, q_cmd is not None,
                           _EMPTY if q_cmd is None else q_cmd, mode, quality, bool(power_on),
                           error, phase, frame_seq, extra_json)


def encode_frame(host_time: float, device_time: float, seq: int, raw: np.ndarray,
                 pressure: np.ndarray) -> bytes:
    """tactcal_msgs/msg/TactileFrame; the pressure goes in the field of its precision."""
    rows, cols = raw.shape
    p32 = pressure.dtype == np.float32
    return cdr.TACTILE_FRAME.encode(host_time, device_time, seq, rows, cols, raw,
                                    pressure if p32 else _EMPTY, _EMPTY if p32 else pressure)


_EMPTY = np.empty(0)


# --------------------------------------------------------------------------- writing


def session_dir() -> Path:
    """Where recordings go unless ``--record`` says otherwise: ``$TACTCAL_SESSION_DIR``, else
    ``$XDG_DATA_HOME/tactcal/sessions`` (``~/.local/share/tactcal/sessions``): one place per
    user, whatever the working directory."""
    if os.environ.get("TACTCAL_SESSION_DIR"):
        return Path(os.environ["TACTCAL_SESSION_DIR"])
    data = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(data) / "tactcal" / "sessions"


def default_session_path(command: str, folder: str | Path | None = None,
                         now: datetime | None = None) -> Path:
    """``FOLDER/YYYYmmdd-HHMMSS-<command>.mcap`` (default :func:`session_dir`), with -2, -3 ...
    if that one exists."""
    folder = session_dir() if folder is None else folder
    stamp = (now or datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = Path(folder) / f"{stamp}-{command}"
    path, n = base.with_suffix(".mcap"), 2
    while path.exists():
        path, n = Path(f"{base}-{n}.mcap"), n + 1
    return path


def _numbered(path: Path, n: int) -> Path:
    """``run.mcap`` -> ``run-2.mcap``: the name a recording takes when another run took its own."""
    return path.with_name(f"{path.stem}-{n}{path.suffix}")


class _Lost(Exception):
    """The recording's file was removed (or replaced) while the run wrote it."""


class McapRecorder:
    """The :class:`tactcal.recording.Recorder` that writes one MCAP file.

    Every call only copies its arguments and enqueues them; a writer encodes, chunks,
    compresses and fsyncs: a thread of this process, or with ``process`` a child process
    (:mod:`tactcal.recording.writer_process`), so that the encoding does not hold the
    interpreter lock the control loop needs. Both write the same bytes. If writing fails the
    recorder goes quiet (the run goes on) and :meth:`close` raises :class:`RecordingError`;
    ``failure`` says why meanwhile. A writer process that ends before the run closes it is
    such a failure: the file keeps what it had flushed, and the error says so.

    ``joint_names`` label ``/joint_states`` (otherwise taken from the
    metadata's ``robot.joints`` or numbered). ``flange_pose(q) -> 4x4`` gives
    ``/flange_pose``; pass a callable with kinematics of its own (it runs where the writer
    runs; Pinocchio data is not shareable with the control loop; with ``process`` it must
    pickle, as :class:`tactcal.kinematics.FlangePose` does). A driver's own
    ``extra['msr_cart_pos']`` (12 floats, 3 x 4 row major, FRI) is preferred where present.
    ``tool``: the tool frame a run uses (verify, track-edge), on ``/tf_static`` and in
    ``/robot_description`` from the start. ``live``: a live view handed every message (in
    this process: a recorder with one writes from a thread, as one on a single core does).

    The file is written under a hidden temporary name beside ``path`` and takes ``path`` with
    the run's first tick or event: a run whose devices fail to open leaves no stub, and with
    ``force`` replaces an earlier recording only once it has data of its own. Without
    ``force`` the name is taken only if it is still free then (a link, never over a file);
    if another run took it meanwhile, the next free ``NAME-2.mcap`` ... is taken and
    ``note`` says so. A file removed or replaced during the run is a failure, said at close.
    """

    def __init__(self, path: str | Path, force: bool = False, *,
                 joint_names: list[str] | None = None,
                 flange_pose: Callable[[np.ndarray], np.ndarray] | None = None,
                 flush_interval_s: float = FLUSH_INTERVAL_S, fsync: bool = True,
                 compression: str = "zstd", robot: RobotProfile | None = None,
                 tool: ToolFrame | None = None, pad: PadBox | None = None,
                 live: LiveView | None = None, process: bool = False) -> None:
        target = Path(path)
        if compression not in _COMPRESSION:
            raise ValueError(f"compression: one of {sorted(_COMPRESSION)}")
        # frame ids are links of the robot's URDF: its root, the flange, tactile_tool
        urdf_path = robot.urdf_path() if robot is not None else None
        urdf_text = urdf_path.read_text() if urdf_path is not None else None
        check_writable(target, force, "--force-record")
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".partial",
                                       dir=target.parent)
            umask = os.umask(0)
            os.umask(umask)
            os.fchmod(fd, 0o666 & ~umask)  # as open() would: mkstemp makes files 0600
        except OSError as exc:
            raise InputError(f"cannot write recording {target}: {exc.strerror or exc}") from None
        self._closed = False
        self.n_ticks = 0
        self._last_seq: int | None = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        # log times: the wall clock (UTC) at the start, advanced by the run's own clock, whose
        # float seconds stay in the messages
        config = {"tmp": tmp, "target": str(target), "force": force,
                  "joint_names": list(joint_names) if joint_names else None,
                  "flange_pose": flange_pose, "flush_interval_s": flush_interval_s,
                  "fsync": fsync, "compression": compression, "urdf_path": urdf_path,
                  "urdf_text": urdf_text,
                  "flange": robot.flange_link if robot is not None else "flange", "pad": pad,
                  "wall0_ns": time.time_ns()}
        self._child: WriterProcess | None = None
        self._thread: threading.Thread
        if process and live is None and _cores() > 1:
            from tactcal.recording.writer_process import NoWriterProcess, WriterProcess

            try:
                self._child = WriterProcess(fd, config, self._queue)
            except NoWriterProcess:  # this process writes, as without ``process``
                self._child = None
        if self._child is not None:
            self._state: Writing | WriterState = self._child.state
            self._thread = threading.Thread(target=self._child.feed, name="tactcal-recorder",
                                            daemon=True)
        else:
            writing = Writing(os.fdopen(fd, "wb"), live=live, **config)  # closed by the thread
            self._state = writing
            self._thread = threading.Thread(target=writing.run, args=(self._queue.get,),
                                            name="tactcal-recorder", daemon=True)
        self._enqueue(("meta", _json_bytes({"recording": {
            "format": FORMAT, "format_version": FORMAT_VERSION, "tactcal_version": __version__,
            "created_unix": time.time(), "flush_interval_s": flush_interval_s}})))
        if tool is not None:  # a run that uses a known frame shows it from the start
            self.tool_frame(tool)
        elif urdf_text:
            self._enqueue(("description", urdf_text))
            self._enqueue(("static",))
        self._thread.start()

    # the writer's state, as it last said (a writer process: as it last reported)
    @property
    def failure(self) -> str | None:
        return self._state.failure

    @property
    def lost(self) -> bool:
        return self._state.lost

    @property
    def note(self) -> str:
        """Another run took the recording's name meanwhile: which one this recording has."""
        return self._state.note

    @property
    def path(self) -> str | None:
        return self._state.path

    @property
    def live_problem(self) -> str | None:
        return self._state.live_problem

    # ----------------------------------------------------------------- Recorder protocol

    def metadata(self, meta: dict) -> None:
        self._enqueue(("meta", _json_bytes(meta)))

    def tick(self, state: RobotState, frame: TactileFrame | None, q_cmd: np.ndarray | None,
             phase: str) -> None:
        if self.failure is not None or self._closed:
            return
        seq = -1
        if frame is not None:
            seq = frame.seq
            if seq != self._last_seq:
                self._last_seq = seq
                self._queue.put(("frame", frame.host_time, frame.device_time, seq,
                                 np.array(frame.raw, copy=True),
                                 np.array(frame.pressure, copy=True)))
        # copies: the caller may reuse its arrays on the next tick
        self._queue.put(("tick", state.host_time, state.robot_time,
                         np.array(state.q, dtype=float), np.array(state.q_cmd, dtype=float),
                         None if q_cmd is None else np.array(q_cmd, dtype=float),
                         state.mode.value, link_level(state.link), bool(state.power_on),
                         str(state.error), phase, seq, dict(state.extra) if state.extra else None))
        self.n_ticks += 1

    def event(self, host_time: float, kind: str, text: str, data: dict | None = None) -> None:
        # serialised now: a snapshot, so the caller may change ``data`` afterwards
        if kind == "estimate" and data and "e_T_s" in data:
            self._enqueue(("estimate", host_time, np.array(data["e_T_s"], dtype=float)))
        self._enqueue(("event", host_time, cdr.EVENT.encode(
            float(host_time), str(kind), str(text), _json_bytes(data).decode() if data else "")))

    def truth(self, data: dict) -> None:
        self._enqueue(("truth", _json_bytes(data)))

    def tool_frame(self, frame: ToolFrame) -> None:
        """The tool frame: ``/tf_static`` (flange -> tactile_tool) and ``/robot_description``
        (the URDF with the tool), for a 3D view of the run."""
        self._enqueue(("tool", np.array(frame.T, dtype=float), frame.parent_frame,
                       frame.child_frame, frame))

    def close(self) -> None:
        """Write everything queued, the summary and the footer; raise if writing failed."""
        if not self._closed:
            self._closed = True
            self._queue.put(("close",))
            stop: KeyboardInterrupt | None = None
            while self._thread.is_alive():
                try:
                    self._thread.join()
                except KeyboardInterrupt as exc:  # a stop signal: the footer first, then it
                    stop = exc
            if self._child is not None:
                stop = self._child.finish() or stop
            if stop is not None:
                raise stop
        if self.failure is not None:
            if self.lost:
                raise RecordingError(f"recording {self.failure}")
            raise RecordingError(f"recording {self.path or self._state.target}: {self.failure}")

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _enqueue(self, item: tuple) -> None:
        if self.failure is None and not self._closed:
            self._queue.put(item)


class WriterState:
    """What a writer says of its recording (a :class:`Writing` has the same attributes)."""

    def __init__(self, target: str) -> None:
        self.target = target  # the name the recording was asked for
        self.path: str | None = target  # the one it has (None: no recording)
        self.note = ""
        self.failure: str | None = None
        self.lost = False
        self.live_problem: str | None = None
        self.published = False  # the file has its name (it holds a tick or an event)

    def said(self) -> dict:
        return {k: getattr(self, k) for k in ("target", "path", "note", "failure", "lost",
                                              "live_problem", "published")}


class Writing(WriterState):
    """The writing itself: encodes what the recorder enqueued, chunks, compresses, fsyncs.
    :meth:`run` is the writer thread's (or the writer process's) loop; ``report`` is told
    when the state a recorder shows changes (the file took its name, writing failed, done)."""

    def __init__(self, fh: BinaryIO, *, tmp: str, target: str, force: bool,
                 joint_names: list[str] | None,
                 flange_pose: Callable[[np.ndarray], np.ndarray] | None,
                 flush_interval_s: float, fsync: bool, compression: str,
                 urdf_path: Path | None, urdf_text: str | None, flange: str,
                 pad: PadBox | None, wall0_ns: int, live: LiveView | None = None,
                 report: Callable[[WriterState], None] | None = None) -> None:
        from mcap.writer import CompressionType
        from mcap.writer import __version__ as mcap_version

        from tactcal.recording.mcap_packed import PackedWriter

        super().__init__(target)
        self._fh = fh
        self._report = report
        self._urdf_path = urdf_path
        self._urdf_text = urdf_text
        self._base = _root_link(urdf_text) if urdf_text else "world"
        self._flange = flange
        self._pad = pad
        # every message written is also handed to the live view, from the writer thread; a
        # view that fails is dropped (the recording goes on) and live_problem says why
        self._live = live
        self._tree: TfTree | None = None  # made on the first tick, when the joint names are known
        # /tf_static's transforms (the URDF's fixed joints, then the tool), all in each message
        self._static: list[Transform] = TfTree(urdf_text, []).fixed if urdf_text else []
        self._tmp: Path | None = Path(tmp)  # until the file takes its name
        self._target = Path(target)
        self._force = force
        self._joint_names = joint_names
        self._wall0_ns = wall0_ns
        self._host0_ns: int | None = None
        self._next_tf = -math.inf
        self._display_span = _DISPLAY_MIN_SPAN
        self._display_base: np.ndarray | None = None
        self._flange_pose = flange_pose
        self._interval = flush_interval_s
        self._fsync = fsync
        self._writer = PackedWriter(self._fh, chunk_size=_CHUNK_CAP,
                                    compression=CompressionType[_COMPRESSION[compression]])
        self._writer.start(profile="ros2", library=f"tactcal/{__version__} mcap-python/{mcap_version}")
        self._channels = self._register()
        self._seq: dict[str, int] = dict.fromkeys(self._channels, 0)
        self._log_ns = self._wall0_ns
        self._first_ns: int | None = None  # the rosbag2 record's span
        self._last_ns = self._wall0_ns

    def _register(self) -> dict[str, int]:
        w = self._writer
        ids: dict[str, int] = {}
        schema_ids: dict[str, int] = {}
        for topic, msg, latched in CHANNELS:
            if msg.name not in schema_ids:
                schema_ids[msg.name] = w.register_schema(msg.name, "ros2msg", msg.schema().encode())
            meta = {"offered_qos_profiles": LATCHED_QOS if latched else ""}
            if topic == TOPIC_TRUTH:
                meta["estimators_read"] = "never"
            ids[topic] = w.register_channel(topic, "cdr", schema_ids[msg.name], meta)
            if self._live is not None:
                self._live.add_channel(topic, msg.name, "ros2msg", msg.schema().encode(), "cdr",
                                       meta)
        return ids

    # ----------------------------------------------------------------- the writer's loop

    def run(self, get: Callable[..., tuple]) -> None:
        """Write what ``get`` (a queue's, with a ``timeout``) hands out, up to ``("close",)``.
        The state is reported when writing fails and when done."""
        dirty_since: float | None = None
        item: tuple | None = None
        try:
            while True:
                timeout = None
                if dirty_since is not None:
                    timeout = max(0.0, dirty_since + self._interval - time.monotonic())
                try:
                    item = get(timeout=timeout)
                except queue.Empty:
                    item = None
                if item is not None:
                    if item[0] == "close":
                        self._rosbag2_record()
                        break
                    self._write(item)
                    if dirty_since is None:
                        dirty_since = time.monotonic()
                if dirty_since is not None and time.monotonic() - dirty_since >= self._interval:
                    self._flush()
                    dirty_since = None
            self._writer.finish()
            self._fh.flush()
            if self._fsync:
                os.fsync(self._fh.fileno())
            self._check_still_there(at_close=True)
        except Exception as exc:  # reported by close(), the run goes on
            self.failure = str(exc) if isinstance(exc, _Lost) else f"{type(exc).__name__}: {exc}"
            if self._report is not None:
                self._report(self)
            while not (item is not None and item[0] == "close"):  # drop the rest until close()
                item = get()
        finally:
            try:
                self._fh.close()
            except OSError:
                pass
            if self._tmp is not None:  # no tick, no event: nothing of the run to keep
                self._tmp.unlink(missing_ok=True)
                self._tmp = None
                self.path = None
            if self.lost:
                self.path = None
            if self._report is not None:
                self._report(self)

    def _rosbag2_record(self) -> None:
        """The MCAP metadata record rosbag2's MCAP writer adds at the end (name ``rosbag2``):
        the bag's metadata.yaml as YAML under ``serialized_metadata`` (read by Jazzy's
        plugin and later), and ``ROS_DISTRO`` (what Humble's and Iron's plugin read). Version
        8 of that YAML keeps the QoS as the same text as the channels' metadata."""
        import yaml

        self._writer.flush()  # the open chunk first: the record follows the data, as rosbag2's
        first = self._wall0_ns if self._first_ns is None else self._first_ns
        span = {"nanoseconds": self._last_ns - first}
        start = {"nanoseconds_since_epoch": first}
        count = sum(self._seq.values())
        name = Path(self.path).name if self.path else ""
        distro = os.environ.get("ROS_DISTRO") or "none"  # no ROS installation made the file
        info = {
            "version": 8, "storage_identifier": "mcap", "duration": span, "starting_time": start,
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": topic, "type": msg.name, "serialization_format": "cdr",
                                    "offered_qos_profiles": LATCHED_QOS if latched else "",
                                    "type_description_hash": ""},
                 "message_count": self._seq[topic]} for topic, msg, latched in CHANNELS],
            "compression_format": "", "compression_mode": "",  # MCAP compresses its chunks
            "relative_file_paths": [name],
            "files": [{"path": name, "starting_time": start, "duration": span,
                       "message_count": count}],
            "custom_data": {"recorded_by": f"tactcal {__version__}"},
            "ros_distro": distro,
        }
        self._writer.add_metadata("rosbag2", {
            "serialized_metadata": yaml.safe_dump(info, sort_keys=False),
            "ROS_DISTRO": distro})

    def _flush(self) -> None:
        self._writer.flush()  # closes the open chunk and flushes the stream
        if self._fsync:
            os.fsync(self._fh.fileno())
        self._check_still_there()

    def _publish(self) -> None:
        """The run has data: the file takes its name (see the class docstring)."""
        tmp, self._tmp = self._tmp, None
        target, n = self._target, 2
        if self._force:
            os.replace(tmp, target)
        else:
            while True:
                try:
                    os.link(tmp, target)  # fails if the name exists: nothing is replaced
                    os.unlink(tmp)
                    break
                except FileExistsError:
                    target, n = _numbered(self._target, n), n + 1
                except OSError:  # no hard links on this file system: a rename, checked first
                    if target.exists() or target.is_symlink():
                        target, n = _numbered(self._target, n), n + 1
                        continue
                    os.rename(tmp, target)
                    break
        if target != self._target:
            self.note = (f"{self._target} was taken by another run meanwhile: this run's "
                         f"recording is {target}")
        self._target = target
        self.path = str(target)
        self.published = True
        if self._report is not None:
            self._report(self)

    def _check_still_there(self, at_close: bool = False) -> None:
        """A recording removed (or its directory) or replaced during the run is lost: said, not
        printed as if it were there."""
        if self._tmp is not None:
            return
        mine = os.fstat(self._fh.fileno())
        gone = mine.st_nlink == 0
        if not gone and at_close:
            try:
                there = os.stat(self._target)
                gone = (there.st_ino, there.st_dev) != (mine.st_ino, mine.st_dev)
            except OSError:
                gone = True
        if gone:
            self.lost = True
            raise _Lost(f"{self._target} was removed or replaced during the run: this run's "
                        "recording is lost")

    def _put(self, topic: str, log_ns: int, data: bytes) -> None:
        self._seq[topic] += 1
        if self._first_ns is None:
            self._first_ns = log_ns
        self._first_ns, self._last_ns = min(self._first_ns, log_ns), max(self._last_ns, log_ns)
        self._writer.add_message(self._channels[topic], log_ns, data, log_ns, self._seq[topic])
        if self._live is not None:
            try:
                self._live.log(topic, log_ns, data)
            except Exception as exc:  # a live view must never cost the recording
                self.live_problem = f"the live view stopped: {exc}"
                self._live = None

    def _wall(self, t: float) -> int:
        """Log time (ns since the epoch) of a message stamped ``t`` in the run's clock."""
        if not math.isfinite(t):
            return self._log_ns
        ns = round(t * 1e9)
        if self._host0_ns is None:
            self._host0_ns = ns
        return max(0, self._wall0_ns + ns - self._host0_ns)

    def _write(self, item: tuple) -> None:
        kind = item[0]
        if self._tmp is not None and kind in ("tick", "event"):
            self._publish()
        if kind == "tick":
            (_, host, robot_t, q, qcr, qc, mode, quality, power, error, phase, seq,
             extra) = item
            ns = self._wall(host)
            self._log_ns = max(self._log_ns, ns)
            self._put(TOPIC_TICK, ns, encode_tick(host, robot_t, q, qcr, qc, mode, quality,
                                                  power, error, phase, seq,
                                                  _extra_json(extra) if extra else ""))
            names = self._names(len(q))
            # the ROS views' header stamps are the log time, to the nanosecond
            self._put(TOPIC_JOINTS, ns, cdr.joint_state(ns, names, q))
            if qc is not None:
                self._put(TOPIC_COMMAND, ns, cdr.joint_state(ns, names, qc))
            T = self._pose(q, extra)
            if T is not None:
                xyz, quat = T[:3, 3], _quat_xyzw(T[:3, :3])
                self._put(TOPIC_POSE, ns, cdr.pose_stamped(ns, self._base, xyz, quat))
            if host >= self._next_tf and (self._urdf_text or T is not None):
                nxt = self._next_tf + TF_INTERVAL_S  # 50 Hz, whatever the tick's period
                self._next_tf = nxt if nxt > host else host + TF_INTERVAL_S
                if self._urdf_text:  # every moving joint, as robot_state_publisher
                    if self._tree is None:
                        self._tree = TfTree(self._urdf_text, names)
                    self._put(TOPIC_TF, ns, cdr.tf_message(ns, self._tree.moving(q)))
                else:  # no robot model: the flange in the base, the one pose there is
                    self._put(TOPIC_TF, ns, cdr.tf_message(
                        ns, [(self._base, self._flange, xyz, quat)]))
        elif kind == "frame":
            _, host, dev, seq, raw, pressure = item
            ns = self._wall(host)
            self._put(TOPIC_FRAME, ns, encode_frame(host, dev, seq, raw, pressure))
            if raw.ndim == 2:
                self._put(TOPIC_IMAGE, ns, cdr.mono16_image(ns, TOOL_FRAME, raw))
                self._put(TOPIC_IMAGE_DISPLAY, ns,
                          cdr.mono8_image(ns, TOOL_FRAME, self._display(raw)))
        elif kind == "estimate":
            _, host, T = item
            ns = self._wall(host)
            self._put(TOPIC_TF, ns, cdr.tf_message(ns, [
                (self._flange, ESTIMATE_FRAME, T[:3, 3], _quat_xyzw(T[:3, :3]))]))
        elif kind == "tool":
            _, T, parent, child, frame = item
            ns = self._log_ns
            if self._urdf_path is not None:
                from tactcal.result.urdf_export import merge

                self._put(TOPIC_DESCRIPTION, ns, cdr.STRING.encode(
                    merge(frame, self._urdf_path, pad=self._pad)))
            # the tool's quaternion as the YAML spells it (w >= 0); like tf2's static
            # broadcaster, each /tf_static message holds all the static transforms, so a
            # late subscriber of the latched topic gets the whole set
            self._static = [t for t in self._static if t[1] != child]
            self._static.append((parent, child, T[:3, 3].copy(), _quat_xyzw(T[:3, :3])))
            self._write(("static",))
        elif kind == "static":
            if self._static:
                self._put(TOPIC_TF_STATIC, self._log_ns, cdr.tf_message(self._log_ns, self._static))
        elif kind == "description":
            self._put(TOPIC_DESCRIPTION, self._log_ns, cdr.STRING.encode(item[1]))
        elif kind == "meta":
            if self._joint_names is None:
                self._joint_names = _joint_names_from(json.loads(item[1]))
            self._put(TOPIC_META, self._log_ns, cdr.METADATA.encode(item[1].decode()))
        elif kind == "event":
            self._put(TOPIC_EVENTS, self._wall(item[1]), item[2])
        elif kind == "truth":
            self._put(TOPIC_TRUTH, self._log_ns, cdr.SIM_TRUTH.encode(item[1].decode()))
        elif kind == "unreadable":  # a writer process's input ends here: the file is closed whole
            self.failure = (f"its writer process could not read the run's records ({item[1]}): "
                            "the file holds the run up to that point")
            if self._report is not None:
                self._report(self)

    def _display(self, raw: np.ndarray) -> np.ndarray:
        """The raw grid scaled to its range for the eye (mono8): 12-bit readings in a 16-bit
        image are black. How far each reading moved from the first frame's (the pad is unloaded
        at the start: a run refuses a loaded one; the move's sign is the module's polarity, a
        fall for myrmex16), over the largest move seen so far, so a light touch after a firm
        one looks light."""
        if self._display_base is None or self._display_base.shape != raw.shape:
            self._display_base = raw.astype(np.int32)
        rise = np.abs(raw.astype(np.int32) - self._display_base)
        self._display_span = max(self._display_span, int(rise.max()))
        return np.clip(rise * 255 // self._display_span, 0, 255)

    def _names(self, n: int) -> list[str]:
        names = self._joint_names
        if names is None or len(names) != n:
            names = self._joint_names = [f"joint_{i + 1}" for i in range(n)]
        return names

    def _pose(self, q: np.ndarray, extra: dict | None) -> np.ndarray | None:
        if extra and "msr_cart_pos" in extra:
            m = np.asarray(extra["msr_cart_pos"], dtype=float).reshape(3, 4)
            return np.vstack([m, [0.0, 0.0, 0.0, 1.0]])
        if self._flange_pose is not None:
            return np.asarray(self._flange_pose(q), dtype=float)
        return None


def _cores() -> int:
    """The cores this process may run on: a writer process gains only with a second one (on
    one it costs its own start-up and the pickling, with nothing to run beside)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _root_link(urdf: str) -> str:
    """The URDF's root link: the one link that is no joint's child."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(urdf)
    children = {c.get("link") for j in root.iter("joint") for c in j.iter("child")}
    roots = [ln.get("name") for ln in root.findall("link") if ln.get("name") not in children]
    return roots[0] if len(roots) == 1 else "world"


def _joint_names_from(meta: dict) -> list[str] | None:
    robot = meta.get("robot") if isinstance(meta, dict) else None
    joints = robot.get("joints") if isinstance(robot, dict) else None
    if isinstance(joints, list) and all(isinstance(j, str) for j in joints):
        return joints
    return None

