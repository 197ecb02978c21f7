"""The 16 x 16 tactile module on a serial line (AGNI protocol), read on its own thread.

URL: ``agni://PORT[?OPTIONS]`` (``serial://`` is its older spelling, still taken). Everything
after the scheme is handed to
pyserial's ``serial_for_url``, so ``agni:///dev/ttyACM0``,
``agni://socket://127.0.0.1:7777``, ``agni://loop://`` and
``agni://spy:///dev/ttyACM0?file=spy.txt`` all work. These query keys are
the driver's own and are removed before pyserial sees the URL:

``tick_s``      seconds per device-timestamp tick (default 1e-6: microseconds)
``address``     ``learn`` (default), ``check`` or ``ignore`` the words' channel nibbles:
                learn the module's nibble signature from its first frames and refuse
                frames that deviate; check the profile's ``address_layout``; or not at
                all (see :mod:`.nibbles`)
``timeout_s``   how long to wait for each configuration reply (default 1.0)
``baudrate``    nominal baud rate (default 115200; USB CDC ignores it)
``read_interval_s``  least time between two reads (default 0.001): at 1.9 kHz a read
                then takes about two frames at once, halving the reader's wake-ups
                (and its share of the interpreter lock) for at most 1 ms of latency

Open sequence: stop any stream, drain the line, request the configuration,
check the device type (the profile's ``device_id`` if it names one), take the
profile's ``board`` among the sensors with 512 bytes of data (of the profile's
``sensor_type_id`` if it names one; :func:`choose_board`), ask for serial
number and topology (optional answers), set
the profile's period, start streaming, then record ``baseline_frames``
unloaded frames as the baseline before ``open()`` returns. Pressure is a frame's load above the
baseline's (:func:`tactcal.perception.tactile.pressure_of`): the module's readings fall under force
(the profile's ``reading``), so that is the baseline minus the reading.

Safety: :meth:`AgniSensor.latest` and :meth:`AgniSensor.check` raise
:class:`~tactcal.errors.SafetyStop` when the newest frame is older than the
profile's ``max_frame_age_s`` and :class:`~tactcal.errors.DeviceError` once
the port is lost. The procedure calls ``latest()`` every tick, so either
ends the run in a safe stop.
"""

from __future__ import annotations

import collections
import errno
import os
import select
import threading
import time
from collections.abc import Callable
from urllib.parse import parse_qsl, urlencode

import numpy as np
import serial

from tactcal.devices import (
    DeviceContext,
    DeviceError,
    InputError,
    SafetyStop,
    SensorProfile,
    TactileFrame,
    UrlError,
    load_from_reading,
    load_sensor,
    pressure_of,
)

from . import protocol as P
from .module16 import DATA_LENGTH, Module16Codec
from .nibbles import MODES as ADDRESS_MODES
from .nibbles import AddressCheck
from .portaccess import access_problem, permission_advice
from .portlock import PortInUse, PortLock, holders

DEFAULT_TICK_S = 1e-6
DRIVER_KEYS = ("tick_s", "address", "timeout_s", "baudrate", "read_interval_s")
STREAM_DIDS = frozenset({P.DID_ERROR, P.DID_DEBUG})  # replies expected while streaming
_RATE_WINDOW = 1024  # frames in the rate estimate
_INTERVAL_WINDOW = 64  # frame intervals in the nominal-interval estimate
_LEARN_INTERVALS = 8  # intervals seen before drops are counted


# agni:// names the protocol (as pyserial's scheme names its handler); serial:// is the older
# spelling of the same, kept as an alias
SCHEMES = ("agni", "serial")


def parse_serial_url(url: str) -> tuple[str, dict[str, str]]:
    """``agni://REST?q`` (or ``serial://REST?q``) -> (pyserial URL, driver options)."""
    scheme = url.split("://", 1)[0] if "://" in url else ""
    if scheme not in SCHEMES:
        raise UrlError(f"sensor URL '{url}': expected agni://PORT, e.g. agni:///dev/ttyACM0")
    rest = url[len(scheme) + 3:]
    port, _, query = rest.partition("?")
    if not port:
        raise UrlError(f"sensor URL '{url}': no port after {scheme}://, e.g. "
                       "agni:///dev/ttyACM0")
    ours: dict[str, str] = {}
    theirs: list[tuple[str, str]] = []
    for key, value in parse_qsl(query, keep_blank_values=True):
        (ours.__setitem__(key, value) if key in DRIVER_KEYS else theirs.append((key, value)))
    if theirs and "://" not in port:
        raise UrlError(f"sensor URL '{url}': unknown option(s) {', '.join(k for k, _ in theirs)} "
                       f"(known: {', '.join(DRIVER_KEYS)})")
    if theirs:
        port += "?" + urlencode(theirs)
    return port, ours


def _float_option(url: str, opts: dict[str, str], key: str, default: float,
                  allow_zero: bool = False) -> float:
    try:
        value = float(opts.get(key, default))
    except ValueError:
        raise UrlError(f"sensor URL '{url}': {key}={opts[key]!r} is not a number") from None
    if not (value >= 0 if allow_zero else value > 0) or value != value or value == float("inf"):
        raise UrlError(f"sensor URL '{url}': {key} must be {'>=' if allow_zero else '>'} 0")
    return value


def sensor_from_url(url: str, ctx: DeviceContext) -> AgniSensor:
    """Registry factory for ``agni://`` (and its alias ``serial://``); returns the driver
    unopened."""
    port, opts = parse_serial_url(url)
    address = opts.get("address", "learn")
    if address not in ADDRESS_MODES:
        raise UrlError(f"sensor URL '{url}': address must be {', '.join(ADDRESS_MODES)}")
    profile = ctx.sensor_profile if ctx.sensor_profile is not None else load_sensor("myrmex16")
    return AgniSensor(
        port, profile, url=url,
        tick_s=_float_option(url, opts, "tick_s", DEFAULT_TICK_S),
        address=address,
        reply_timeout_s=_float_option(url, opts, "timeout_s", 1.0),
        baudrate=int(_float_option(url, opts, "baudrate", 115200)),
        read_interval_s=_float_option(url, opts, "read_interval_s", 0.001, allow_zero=True),
        clock=ctx.extra.get("clock") or time.monotonic,
    )


def bus_listing(cfg: P.Configuration) -> str:
    """What a configuration reply says is on the bus, for a message."""
    sensors = ", ".join(f"#{s.sensor_id} type 0x{s.type_id:04X} with {s.data_length} bytes"
                        for s in cfg.sensors) or "no sensor"
    return f"device type 0x{cfg.device_id:02X}, {sensors}"


def choose_board(cfg: P.Configuration, profile: SensorProfile, url: str) -> P.SensorDescription:
    """The profile's 16 x 16 board among the sensors a configuration reply lists.

    A board is a sensor with 512 bytes of data (256 words); with ``sensor_type_id`` set, of
    that type only, so another 512-byte sensor is not taken for the module. With several
    boards (the public driver makes one logical sensor per board, myrmex_sensor0, 1, ... in
    configuration order) the profile's ``board`` picks one. 512-byte sensors of several types
    with no type named, and anything else, are refused with what the device reports.
    """
    name = profile.name
    if profile.agni.device_id is not None and cfg.device_id != profile.agni.device_id:
        raise DeviceError(
            f"tactile sensor {url}: device type 0x{cfg.device_id:02X}, sensor profile '{name}' "
            f"expects device_id 0x{profile.agni.device_id:02X}; the device reports: "
            f"{bus_listing(cfg)}")
    want = profile.agni.sensor_type_id
    sized = [s for s in cfg.sensors if s.data_length == DATA_LENGTH]
    boards = [s for s in sized if want is None or s.type_id == want]
    if not boards:
        if sized:  # a sensor of the module's size but not of its type
            why = (f"no sensor of type 0x{want:04X} (sensor_type_id of profile '{name}'); "
                   f"{len(sized)} other {DATA_LENGTH}-byte sensor(s) are not taken for it")
        else:
            need = f" of type 0x{want:04X}" if want is not None else ""
            why = (f"no 16 x 16 module (a sensor with {DATA_LENGTH} bytes of data{need}, as "
                   f"profile '{name}' needs)")
        raise DeviceError(f"tactile sensor {url}: {why}; the device reports: {bus_listing(cfg)}")
    types = sorted({s.type_id for s in boards})
    if len(types) > 1:  # no type named, and 512-byte sensors of several kinds: which is it?
        raise DeviceError(
            f"tactile sensor {url}: {len(boards)} sensors with {DATA_LENGTH} bytes of data, of "
            f"types {', '.join(f'0x{t:04X}' for t in types)}: set the module's as "
            f"agni.sensor_type_id in sensor profile '{name}'; the device reports: "
            f"{bus_listing(cfg)}")
    if profile.agni.board >= len(boards):
        raise DeviceError(
            f"tactile sensor {url}: sensor profile '{name}' takes board {profile.agni.board}, the "
            f"device has {len(boards)} (0..{len(boards) - 1}); it reports: {bus_listing(cfg)}")
    return boards[profile.agni.board]


class AgniSensor:
    """A 16 x 16 module: configure, stream on a thread, hand out the newest frame."""

    def __init__(self, port_url: str, profile: SensorProfile, *, url: str | None = None,
                 tick_s: float = DEFAULT_TICK_S, address: str = "learn",
                 reply_timeout_s: float = 1.0, baudrate: int = 115200,
                 read_interval_s: float = 0.001,
                 clock: Callable[[], float] = time.monotonic) -> None:
        # frames are stamped in the run's clock (a robot may lend its own: DeviceContext.extra)
        self._clock = clock
        try:
            self._codec = Module16Codec(profile)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        self.rows, self.cols = profile.rows, profile.cols
        self.profile = profile
        self.port_url = port_url
        self.url = url or f"agni://{port_url}"
        self.tick_s = tick_s
        self.address_mode = address
        self._address = AddressCheck(address, profile.agni.address_layout)
        self._learn_skipped = 0  # frames used only to learn the nibble signature
        self.reply_timeout_s = reply_timeout_s
        self.baudrate = baudrate
        self.read_interval_s = read_interval_s

        self.configuration: P.Configuration | None = None
        self.sensor: P.SensorDescription | None = None
        self.serial_number: str | None = None
        self.topology: P.Topology | None = None
        self.baseline: np.ndarray | None = None  # float32 (rows, cols), the unloaded readings
        self._base_load: np.ndarray | None = None  # the same in load units (tactcal.perception.tactile)

        self._port = None
        self._lock: PortLock | None = None
        self._fd: int | None = None
        self._parser = P.ReplyParser()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._baseline_ready = threading.Event()
        self._lost: str | None = None
        self._newest: TactileFrame | None = None
        self._open = False

        # statistics (written by the reader thread only)
        self._frames = 0
        self._dropped = 0
        self._repeated_ts = 0
        self._device_errors = 0
        self._last_device_error = ""
        self._other_replies = 0
        self._last_ts: int | None = None
        self._ticks = 0  # unwrapped device time, ticks since the first frame
        self._intervals: collections.deque = collections.deque(maxlen=_INTERVAL_WINDOW)
        self._nominal = profile.period_s / tick_s  # ticks per frame, learnt from the stream
        self._since_nominal = 0
        self._dev_times: collections.deque = collections.deque(maxlen=_RATE_WINDOW)
        self._host_times: collections.deque = collections.deque(maxlen=_RATE_WINDOW)
        self._first_times: tuple[int, float] | None = None  # (ticks, host s) of frame 0
        self._base_sum: np.ndarray | None = None
        self._base_n = 0
        self._opened_at = 0.0

    # ------------------------------------------------------------------ TactileSensor

    def open(self) -> None:
        if self._open:
            return
        # one user per port: a second reader (doctor during a calibration) would take frames
        # from the run, which then stops on stale data blaming the cable
        lock = PortLock(self.port_url)
        try:
            lock.acquire()
        except PortInUse as exc:
            raise DeviceError(f"tactile sensor {self.url}: {exc}; stop that process first") from None
        self._lock = lock
        try:
            self._port = serial.serial_for_url(self.port_url, baudrate=self.baudrate,
                                               timeout=0.05, write_timeout=1.0, exclusive=True)
        except (serial.SerialException, ValueError, OSError) as exc:
            lock.release()
            self._lock = None
            if getattr(exc, "errno", None) == errno.EACCES or "Permission denied" in str(exc):
                raise DeviceError(f"tactile sensor {self.url}: permission denied on "
                                  f"{self.port_url}: {permission_advice(self.port_url)}") from None
            if "exclusively lock" in str(exc):
                pids = holders(self.port_url)
                who = f"process {', '.join(map(str, pids))}" if pids else "another process"
                raise DeviceError(f"tactile sensor {self.url}: {self.port_url} is in use by "
                                  f"{who} (it holds the port's exclusive lock); stop that "
                                  "process first") from None
            raise DeviceError(f"tactile sensor {self.url}: cannot open the port ({exc})") from None
        try:
            self._fd = self._port.fileno()
        except (AttributeError, serial.SerialException, OSError, NotImplementedError):
            self._fd = None
            self._port.timeout = 0  # no descriptor to wait on: poll without blocking
        try:
            self._configure()
            self._start()
        except BaseException:
            self.close()
            raise
        self._open = True

    def preflight(self) -> None:
        """Before a run makes its files: a port that is not there or is in use is refused now
        (``open`` would find the same, after the recording was started)."""
        path = self.port_url
        if path.startswith("/") and not os.path.exists(path):
            raise DeviceError(f"tactile sensor {self.url}: cannot open the port ({path} does not "
                              "exist): check the cable and the device name")
        denied = access_problem(path)
        if denied is not None:
            raise DeviceError(f"tactile sensor {self.url}: permission denied on {path}: {denied}")
        try:
            PortLock(path).check()
        except PortInUse as exc:
            raise DeviceError(f"tactile sensor {self.url}: {exc}; stop that process first") from None

    def latest(self) -> TactileFrame | None:
        """The newest frame; raises on a stale frame or a lost port (see :meth:`check`)."""
        self.check()
        return self._newest

    def check(self) -> None:
        """Raise DeviceError if the port is lost, SafetyStop if the newest frame is stale."""
        if self._lost is not None:
            raise DeviceError(self._lost)
        frame = self._newest
        if frame is None or not self._open:
            return
        age = self._clock() - frame.host_time
        limit = self.profile.max_frame_age_s
        if age > limit:
            raise SafetyStop(
                f"tactile sensor {self.url}: newest frame is {age * 1e3:.0f} ms old "
                f"(limit max_frame_age_s = {limit * 1e3:.0f} ms): the sensor stopped streaming "
                f"or the line is down; check the cable and run 'tactcal doctor --sensor URL'")

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._thread = None
        port, self._port = self._port, None
        if port is not None:
            try:
                if self._lost is None:
                    port.write(P.cmd_stop())
                    port.flush()
            except (serial.SerialException, OSError):
                pass
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass
        lock, self._lock = self._lock, None
        if lock is not None:
            lock.release()
        self._open = False

    def __enter__(self) -> AgniSensor:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ extras

    def stats(self) -> dict:
        now = time.monotonic()
        newest = self._newest
        dev = [x * self.tick_s for x in list(self._dev_times)]
        host = list(self._host_times)
        rate = (len(dev) - 1) / (dev[-1] - dev[0]) if len(dev) > 2 and dev[-1] > dev[0] else 0.0
        host_rate = ((len(host) - 1) / (host[-1] - host[0])
                     if len(host) > 2 and host[-1] > host[0] else 0.0)
        first = self._first_times
        host_span = (newest.host_time - first[1]) if first and newest else 0.0
        dev_span = (newest.device_time - first[0] * self.tick_s) if first and newest else 0.0
        ps = self._parser.stats
        errors = dict(ps.errors)
        errors["device"] = self._device_errors
        return {
            "url": self.url,
            "frames": self._frames,  # handed out (after the baseline)
            "parsed_frames": ps.data_frames,  # every data frame of the module that passed its checks
            "rate_hz": rate,
            "host_rate_hz": host_rate,
            # device seconds per host second since the first frame: 1 if tick_s is right
            "clock_ratio": dev_span / host_span if host_span > 0 else None,
            "clock_span_s": host_span,
            "period_s": self.profile.period_s,
            "dropped": self._dropped,
            "repeated_timestamps": self._repeated_ts,
            "checksum_errors": errors["checksum"],
            "errors": errors,
            "errors_total": sum(errors.values()),
            "address_mode": self.address_mode,
            "address_layout": self._address.layout,
            # every frame refused by the nibble check (errors["address"] counts episodes)
            "rejected_frames": self._address.rejected,
            "address_why": self._address.why(),
            "garbage_bytes": ps.garbage_bytes,
            "other_board_frames": ps.dropped_frames,  # the device's other sensors', dropped
            "last_device_error": self._last_device_error,
            "age_s": (now - newest.host_time) if newest is not None else None,
            "device_time_s": newest.device_time if newest is not None else None,
            "lost": self._lost,
        }

    def describe(self) -> dict:
        """What the device said about itself at open."""
        cfg = self.configuration
        topo = self.topology
        return {
            "version": cfg.version if cfg else None,
            "device_id": cfg.device_id if cfg else None,
            "sensors": [{"id": s.sensor_id, "type_id": s.type_id, "data_length": s.data_length}
                        for s in (cfg.sensors if cfg else ())],
            "module_sensor_id": self.sensor.sensor_id if self.sensor else None,
            "board": self.profile.agni.board,
            # what the profile checked: unset ids are not public for this module
            "sensor_type_id": self.profile.agni.sensor_type_id,
            "profile_device_id": self.profile.agni.device_id,
            "serial_number": self.serial_number,
            "topology": ({"rows": topo.rows, "cols": topo.cols, "cells": [list(c) for c in topo.cells]}
                         if topo else None),
            "period_s": self.profile.period_s,
            "tick_s": self.tick_s,
        }

    # ------------------------------------------------------------------ I/O

    def _write(self, data: bytes) -> None:
        try:
            self._port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise DeviceError(f"tactile sensor {self.url}: cannot write to the port ({exc})") from None

    def _read_some(self) -> bytes:
        port = self._port
        if self._fd is not None:
            ready, _, _ = select.select([self._fd], [], [], 0.05)
            if not ready:
                return b""
            return port.read(port.in_waiting or 1)
        data = port.read(65536)
        if not data:
            time.sleep(0.0005)
        return data

    def _drain(self, quiet_s: float = 0.03, max_s: float = 0.5) -> None:
        """Read and discard until the line has been quiet for ``quiet_s``."""
        end = time.monotonic() + max_s
        last = time.monotonic()
        while time.monotonic() < end and time.monotonic() - last < quiet_s:
            try:
                if self._read_some():
                    last = time.monotonic()
            except (serial.SerialException, OSError) as exc:
                raise DeviceError(f"tactile sensor {self.url}: port failed ({exc})") from None
        self._parser.clear()

    def _request(self, cmd: bytes, want: int, timeout_s: float) -> P.Reply | None:
        self._write(cmd)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                data = self._read_some()
            except (serial.SerialException, OSError) as exc:
                raise DeviceError(f"tactile sensor {self.url}: port failed ({exc})") from None
            for item in self._parser.feed(data):
                if isinstance(item, P.Reply):
                    if item.did == want:
                        return item
                    if item.did == P.DID_ERROR:
                        self._last_device_error = item.error_text()
        return None

    def _configure(self) -> None:
        reply = None
        for _ in range(3):
            self._write(P.cmd_stop())
            self._drain()
            reply = self._request(P.cmd_config_request(), P.DID_CONFIG, self.reply_timeout_s)
            if reply is not None:
                break
        if reply is None:
            hint = f" (it said: {self._last_device_error})" if self._last_device_error else ""
            raise DeviceError(f"tactile sensor {self.url}: no configuration reply to 3 requests"
                              f"{hint}; is this an AGNI serial device, powered and not in use?")
        try:
            cfg = reply.configuration()
        except (IndexError, ValueError):
            raise DeviceError(f"tactile sensor {self.url}: malformed configuration reply") from None
        self.configuration = cfg
        if not 0 < cfg.version <= P.PROTOCOL_VERSION:
            raise DeviceError(f"tactile sensor {self.url}: protocol version {cfg.version} is not "
                              f"supported (known: 1)")
        self.sensor = choose_board(cfg, self.profile, self.url)
        serial_reply = self._request(P.cmd_serial_request(), P.DID_SERIAL, 0.3)
        if serial_reply is not None:
            self.serial_number = serial_reply.serial_number()
        topo = self._request(P.cmd_topology_request(), P.DID_TOPOLOGY, 0.3)
        if topo is not None:
            try:
                self.topology = topo.topology()
            except IndexError:
                self.topology = None
        try:
            self._write(P.cmd_period(self.sensor.sensor_id, self.profile.period_s))
        except ValueError as exc:
            raise InputError(f"sensor profile '{self.profile.name}': period_s: {exc}") from None

    def attach(self, sensor: P.SensorDescription) -> None:
        """Expect data frames of ``sensor`` from now on (open() does this after configuring).

        Without a port, :meth:`feed_bytes` then decodes captured bytes: replay of
        a spy:// log, the parser benchmark.
        """
        self.sensor = sensor
        sid = sensor.sensor_id
        self._address = AddressCheck(self.address_mode, self.profile.agni.address_layout)  # learn anew
        self._learn_skipped = 0
        # the other sensors of the configuration stream too (start-all): their frames are
        # parsed by their own lengths and dropped, not taken for framing errors
        lengths = {s.sensor_id: s.data_length for s in
                   (self.configuration.sensors if self.configuration else ())}
        lengths[sid] = DATA_LENGTH
        self._parser = P.ReplyParser(
            lengths,
            {sid: self._address} if self.address_mode != "ignore" else None,
            accept=STREAM_DIDS | set(lengths), drop=set(lengths) - {sid})

    def feed_bytes(self, data: bytes, host_time: float) -> None:
        """Process bytes as if they had just been read from the port."""
        self._process(data, host_time)

    def _start(self) -> None:
        self.attach(self.sensor)
        self._baseline_ready.clear()
        self._stop.clear()
        self._write(P.cmd_start_all())
        self._opened_at = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="agni-reader", daemon=True)
        self._thread.start()
        n = self.profile.baseline_frames
        wait_s = 1.0 + 3.0 * n * self.profile.period_s
        if not self._baseline_ready.wait(wait_s):
            if self._lost is not None:
                raise DeviceError(self._lost)
            why = self._address.why()
            errors = {k: v for k, v in self._parser.stats.errors.items() if v}
            raise DeviceError(
                f"tactile sensor {self.url}: only {self._base_n} of {n} baseline frames within "
                f"{wait_s:.1f} s after starting the stream ({self._parser.stats.data_frames} "
                f"frames passed their checksum, errors {errors or 'none'}): "
                + (why if why else "is the period right and the line clean?"))

    # ------------------------------------------------------------------ reader thread

    def _run(self) -> None:
        last_read = 0.0
        while not self._stop.is_set():
            wait = last_read + self.read_interval_s - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            last_read = time.monotonic()
            try:
                data = self._read_some()
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                if not self._stop.is_set():
                    self._lost = (f"tactile sensor {self.url}: port lost ({exc}); stopped. "
                                  f"Check the USB cable, then run 'tactcal doctor --sensor URL'")
                return
            if not data:
                continue
            self._process(data, self._clock())

    def _process(self, data: bytes, t: float) -> None:
        """One read's bytes: parse, decode, publish (the whole hot path, also benchmarked)."""
        sid = self.sensor.sensor_id
        mine: list[P.DataFrames] = []
        for item in self._parser.feed(data):
            if isinstance(item, P.DataFrames):
                if item.did == sid:
                    mine.append(item)
            elif item.did == P.DID_ERROR:
                self._device_errors += 1
                self._last_device_error = item.error_text()
            else:
                self._other_replies += 1
        if len(mine) == 1:
            self._on_frames(mine[0], t)
        elif mine:  # the device's other sensors came between: decode this read's frames at once
            self._on_frames(P.DataFrames(sid, [s for b in mine for s in b.timestamps],
                                         np.concatenate([b.payload for b in mine])), t)

    def _on_frames(self, batch: P.DataFrames, t: float) -> None:
        raw = self._codec.decode(batch.payload)  # (n, 16, 16) uint16
        ticks = self._unwrap(batch.timestamps)
        learnt_on = self._address.learning_frames - self._learn_skipped
        if learnt_on:  # frames that only taught the nibble signature: not the baseline's
            learnt_on = min(learnt_on, raw.shape[0])
            self._learn_skipped += learnt_on
            raw, ticks = raw[learnt_on:], ticks[learnt_on:]
            if raw.shape[0] == 0:
                return
        start = 0
        if self.baseline is None:
            start = self._accumulate_baseline(raw)
            if self.baseline is None:
                return
            start = min(start, raw.shape[0] - 1)  # open() returns with a frame to hand out
            raw, ticks = raw[start:], ticks[start:]
        n = raw.shape[0]
        if n == 0:
            return
        # only the newest frame is handed out: only its pressure is needed
        pressure = pressure_of(raw[-1], self._base_load, self.profile)
        tick_s = self.tick_s
        seq0 = self._frames
        self._frames += n
        self._dev_times.extend(ticks)  # ticks, converted to seconds in stats()
        if self._first_times is None:
            self._first_times = (ticks[0], t)
        if n == 1:
            self._host_times.append(t)
        else:
            self._host_times.extend([t] * n)
        self._newest = TactileFrame(t, ticks[-1] * tick_s, seq0 + n - 1, raw[-1], pressure)

    def _unwrap(self, stamps: list[int]) -> list[int]:
        """uint32 device stamps -> ticks since the first frame (unwrapped); counts drops."""
        out = []
        last, ticks = self._last_ts, self._ticks
        for stamp in stamps:
            if last is not None:
                delta = (stamp - last) & 0xFFFFFFFF  # modulo 2**32: survives the wrap
                ticks += delta
                self._count_drop(delta)
            last = stamp
            out.append(ticks)
        self._last_ts, self._ticks = last, ticks
        return out

    def _count_drop(self, delta: int) -> None:
        """Frames missing before one arriving ``delta`` ticks after the previous one.

        The nominal interval is the median of recent regular intervals, learnt
        from the first frames (the baseline), so neither a device slower than
        commanded nor a wrong ``tick_s`` reads as a stream of drops.
        """
        if delta == 0:
            self._repeated_ts += 1
            return
        if len(self._intervals) < _LEARN_INTERVALS:
            self._intervals.append(delta)
            if len(self._intervals) == _LEARN_INTERVALS:
                self._nominal = float(np.median(self._intervals))
            return
        nominal = self._nominal
        if delta > 1.5 * nominal:
            self._dropped += round(delta / nominal) - 1
            return
        self._intervals.append(delta)
        self._since_nominal += 1
        if self._since_nominal >= 16:
            self._nominal = float(np.median(self._intervals))
            self._since_nominal = 0

    def _accumulate_baseline(self, raw: np.ndarray) -> int:
        """Add frames to the unloaded-baseline mean; returns how many this batch used."""
        need = self.profile.baseline_frames - self._base_n
        use = raw[:need]
        if self._base_sum is None:
            self._base_sum = np.zeros((self.rows, self.cols), dtype=np.float64)
        self._base_sum += load_from_reading(use, self.profile, np.float64).sum(axis=0)
        self._base_n += use.shape[0]
        if self._base_n >= self.profile.baseline_frames:
            mean = self._base_sum / self._base_n
            self._base_load = mean.astype(np.float32)
            self.baseline = load_from_reading(mean, self.profile)  # back to readings (an involution)
            self._baseline_ready.set()
        return use.shape[0]
