"""``replay://FILE``: a recorded session as a robot and a tactile sensor.

``--robot replay://run.mcap --sensor replay://run.mcap`` feeds the recording
back as the live run saw it: ``read()`` returns the next recorded tick's
RobotState and after it the sensor's ``latest()`` returns exactly the frame
that tick used (the two drivers share one reader through ``ctx.extra``);
``open()`` and ``set_mode()`` return the states the live robot returned there
(recorded as :data:`tactcal.recording.STATE_EVENT` events) without taking a
tick. So a run loop driven by a replay sees the live run's sequence again and
decides as it did: the same frame, bit for bit. ``command()`` is accepted and
ignored (there is no arm); it is compared with the recorded command, and
``stats()`` reports the largest difference.

A recording made before those events existed has no states to hand back:
``open()`` and ``set_mode()`` then return the last state read (or the first
tick's), still without taking a tick, so the ticks stay aligned.

Options (on either URL; both must agree where both give one):
``rate=R``      pace by the recorded clock, R times real time (default 0: as fast as possible)
``partial=1``   use the readable part of a truncated or damaged file

At the end, ``read()`` raises :class:`tactcal.recording.EndOfRecording` (a
:class:`~tactcal.errors.DeviceError`). A sensor replayed without a replay
robot advances one tick per ``latest()`` call and keeps its last frame at the
end (it goes stale, as a sensor that stopped would).
"""

from __future__ import annotations

import math
import time
from collections import deque
from pathlib import Path

import numpy as np

from tactcal.devices import ControlMode, DeviceContext, RobotState, TactileFrame, UrlError, split_url
from tactcal.recording import (
    STATE_EVENT,
    EndOfRecording,
    Session,
    SessionEvent,
    open_session,
    state_from_record,
)
from tactcal.registry import moved_keys

_OPTIONS = {"rate", "partial"}


class ReplayFeed:
    """One reader and one clock for every replay driver on the same file."""

    def __init__(self, session: Session, rate: float, partial: bool) -> None:
        self.session = session
        self.rate = rate
        self.partial = partial
        self._items = session.stream()
        # states the robot gave outside a tick, recorded before the look-ahead tick
        self._states: deque[tuple[str, RobotState]] = deque()
        self.has_states = any(e.kind == STATE_EVENT for e in session.events())
        self._next = self._next_tick()  # one tick of look-ahead
        if self._next is None:
            raise UrlError(f"replay://{session.path}: the recording holds no ticks")
        self.state: RobotState | None = None
        self.frame: TactileFrame | None = None
        self.q_cmd: np.ndarray | None = None
        self.phase = ""
        self.count = 0
        self.robot_attached = False
        self.users = 0
        self._t0: float | None = None
        self._wall0 = 0.0

    @property
    def first(self) -> tuple:
        return self._next if self.state is None else (self.state, self.frame, self.q_cmd,
                                                      self.phase)

    def _next_tick(self) -> tuple | None:
        for item in self._items:
            if not isinstance(item, SessionEvent):
                return item
            if item.kind == STATE_EVENT:
                self._states.append((item.text, state_from_record(item.data)))
        return None

    def state_outside_tick(self) -> tuple[str | None, RobotState]:
        """What ``open()`` / ``set_mode()`` returned live here: (what, state); (None, the
        current state) where the recording holds none (older recordings)."""
        if self._states:
            return self._states.popleft()
        return None, (self._next[0] if self.state is None else self.state)

    def advance(self) -> RobotState:
        if self._next is None:
            t = self.state.host_time if self.state is not None else math.nan
            raise EndOfRecording(f"replay: end of recording {self.session.path} after "
                                 f"{self.count} ticks (t={t:.3f} s)")
        self.state, self.frame, self.q_cmd, self.phase = self._next
        self._states.clear()  # states recorded before this tick that nobody asked for
        self._next = self._next_tick()
        self.count += 1
        self._pace(self.state.host_time)
        return self.state

    def _pace(self, t: float) -> None:
        if self.rate <= 0:
            return
        now = time.monotonic()
        if self._t0 is None:
            self._t0, self._wall0 = t, now
            return
        delay = self._wall0 + (t - self._t0) / self.rate - now
        if delay > 0:
            time.sleep(delay)


def _feed(url: str, ctx: DeviceContext) -> ReplayFeed:
    scheme, rest, query = split_url(url)
    unknown = set(query) - _OPTIONS
    if unknown:
        raise UrlError(f"{url}: unknown option(s) {', '.join(sorted(unknown))} "
                       f"(known: {', '.join(sorted(_OPTIONS))})")
    if not rest:
        raise UrlError(f"{url}: no file named; use replay://PATH.mcap")
    try:
        rate = float(query["rate"]) if "rate" in query else None
    except ValueError:
        rate = -1.0
    if rate is not None and not (math.isfinite(rate) and rate >= 0):
        raise UrlError(f"{url}: rate must be a number >= 0 (0: as fast as possible)")
    partial = None
    if "partial" in query:
        if query["partial"] not in ("0", "1", "true", "false", ""):
            raise UrlError(f"{url}: partial must be 0 or 1")
        partial = query["partial"] in ("1", "true", "")
    key = f"replay:{Path(rest).resolve()}"
    feed = ctx.extra.get(key)
    other = next((k for k in ctx.extra if k.startswith("replay:/") and k != key), None)
    if other is not None:  # one run's robot and sensor come back together, never two runs'
        raise UrlError(f"{url}: the other replay:// URL names another recording "
                       f"({other.removeprefix('replay:')}); the robot and the sensor replay one "
                       "run's recording together: give the same file to both")
    if feed is None:
        session = open_session(rest, allow_partial=bool(partial),
                               partial_hint="add ?partial=1 to the replay:// URL to use them")
        feed = ctx.extra[key] = ReplayFeed(session, rate or 0.0, bool(partial))
    elif (rate is not None and rate != feed.rate) or (partial is not None
                                                      and partial != feed.partial):
        raise UrlError(f"{url}: options differ from the other replay:// URL on the same file")
    feed.users += 1
    return feed


def _cycle_s(session: Session, ctx: DeviceContext) -> float:
    meta = session.metadata
    robot = meta.get("robot") if isinstance(meta.get("robot"), dict) else {}
    # the profile as recorded; a recording made before a family took its keys into its own
    # section holds the cycle under the older name that family names
    older = [robot.get(k) for k, (now, _) in moved_keys("robot").items() if now == "cycle_s"]
    for value in (meta.get("cycle_s"), robot.get("cycle_s"), *older,
                  ctx.robot_profile.cycle_s if ctx.robot_profile is not None else None):
        if isinstance(value, int | float) and value > 0:
            return float(value)
    if session.n_ticks > 1:
        return session.duration_s / (session.n_ticks - 1)
    return 0.004


class ReplayRobot:
    """:class:`tactcal.devices.Robot` over a recording."""

    def __init__(self, feed: ReplayFeed, ctx: DeviceContext) -> None:
        self.feed = feed
        feed.robot_attached = True
        self.recording_metadata = feed.session.metadata  # tactcal.devices.RecordedSource
        self.cycle_s = _cycle_s(feed.session, ctx)
        self.n_joints = int(feed.first[0].q.size)
        self._commands = 0
        self._max_diff = 0.0
        self._mode_mismatch = 0
        self._closed = False

    def open(self) -> RobotState:
        return self.feed.state_outside_tick()[1]

    def read(self) -> RobotState:
        return self.feed.advance()

    def command(self, q: np.ndarray) -> None:
        # no arm to move; compare with what the live run sent in this tick
        self._commands += 1
        rec = self.feed.q_cmd
        if rec is not None and rec.shape == np.shape(q):
            self._max_diff = max(self._max_diff, float(np.max(np.abs(rec - q), initial=0.0)))

    def set_mode(self, mode: ControlMode) -> RobotState:
        what, state = self.feed.state_outside_tick()
        if what != mode.value and (what is not None or self.feed.has_states):
            self._mode_mismatch += 1  # the replayed run asks for another mode than the live one
        return state

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.feed.users -= 1

    def stats(self) -> dict:
        return {"ticks": self.feed.count, "ticks_left": self.feed.session.n_ticks - self.feed.count,
                "commands": self._commands, "max_command_diff_rad": self._max_diff,
                "mode_mismatches": self._mode_mismatch}


class ReplaySensor:
    """:class:`tactcal.devices.TactileSensor` over a recording."""

    def __init__(self, feed: ReplayFeed, ctx: DeviceContext) -> None:
        self.feed = feed
        frame = feed.first[1]
        if frame is not None:
            self.rows, self.cols = frame.raw.shape
        elif ctx.sensor_profile is not None:
            self.rows, self.cols = ctx.sensor_profile.rows, ctx.sensor_profile.cols
        else:
            self.rows = self.cols = 16
        self._closed = False

    def open(self) -> None:
        """Nothing to configure: the baseline is in the recorded pressure."""

    def latest(self) -> TactileFrame | None:
        feed = self.feed
        if not feed.robot_attached:
            try:
                feed.advance()
            except EndOfRecording:
                pass  # keep the last frame: it goes stale, as a stopped sensor's would
        return feed.frame

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.feed.users -= 1

    def stats(self) -> dict:
        return {"ticks": self.feed.count}


def robot_from_url(url: str, ctx: DeviceContext) -> ReplayRobot:
    return ReplayRobot(_feed(url, ctx), ctx)


def sensor_from_url(url: str, ctx: DeviceContext) -> ReplaySensor:
    return ReplaySensor(_feed(url, ctx), ctx)
