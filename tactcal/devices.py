"""The I/O edge: what crosses it, the two device protocols, and how a device family declares itself.

The core never imports a concrete driver: drivers in ``tactcal.drivers`` (or a distribution
of their own) implement :class:`Robot` and :class:`TactileSensor`, and the CLI picks one by
URL through :mod:`tactcal.registry`. This module is the only part of the core a driver
imports: the protocols, states and frames, the URL helper and the context, the errors, the
health check's verdict, the emulator's interface and the :class:`Family` declaration
(docs/writing-a-driver.md).

Clocks: every driver stamps what it hands out with ``host_time`` in one clock
of its own choosing (``time.monotonic`` on hardware, the simulated clock in
the in-process simulation). Within one run the robot and the sensor share
that clock, so the age of a tactile frame is ``state.host_time -
frame.host_time``.
"""

from __future__ import annotations

import enum
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable
from urllib.parse import parse_qs, urlsplit

import numpy as np

from tactcal.errors import DeviceError, InputError, SafetyStop  # noqa: F401 - re-exported for drivers


class ControlMode(enum.Enum):
    """What the robot does with our commands."""

    MONITOR = "monitor"  # the robot holds itself; we only mirror and watch
    GRAVITY = "gravity"  # joint impedance, zero stiffness: a person guides the arm
    POSITION = "position"  # joint impedance with stiffness: the arm follows our joint commands


@dataclass(slots=True)
class RobotState:
    """One measurement of the arm, once per robot cycle."""

    host_time: float  # s, the run's clock (see module docstring)
    robot_time: float  # s, the robot's own clock (its controller's timestamp)
    q: np.ndarray  # measured joint angles, rad, shape (n,)
    q_cmd: np.ndarray  # the robot's current joint command (what it is holding), rad
    mode: ControlMode = ControlMode.MONITOR
    # the link's health as the driver judges it: 1 = every cycle on time, 0 = no usable link
    # (a driver maps its protocol's own measure onto this); 1 where there is no such notion
    link: float = 1.0
    power_on: bool = True
    error: str = ""  # non-empty when the robot reports a fault
    extra: dict = field(default_factory=dict)  # driver-specific fields for the recorder
    link_reason: str = ""  # what holds ``link`` below 1, in the driver's words; "" at 1


@dataclass(slots=True)
class TactileFrame:
    """One taxel image, on the sensor's grid (rows x cols), after the channel map."""

    host_time: float  # s, arrival in the run's clock
    device_time: float  # s, the sensor's own timestamp (NaN where it has none)
    seq: int  # frame counter of the driver
    raw: np.ndarray  # uint16 (rows, cols), readings as the device sent them (12 bit)
    pressure: np.ndarray  # float32 (rows, cols), load above the baseline's, clamped at 0


@runtime_checkable
class Robot(Protocol):
    """An arm that is driven one cycle at a time.

    Each cycle: ``read()`` blocks until the robot's next measurement, then
    ``command(q)`` answers it. The robot's cycle is the run's clock.
    """

    cycle_s: float
    n_joints: int

    def open(self) -> RobotState:
        """Connect and return the first measurement (the robot in monitor mode)."""
        ...

    def read(self) -> RobotState:
        """Block until the next measurement and return it."""
        ...

    def command(self, q: np.ndarray) -> None:
        """Answer the current measurement with a joint position command (rad).

        Outside POSITION mode the driver mirrors the robot instead and ignores
        ``q``. The driver bounds every command again (limits, speed,
        acceleration) as the last line of defence.
        """
        ...

    def set_mode(self, mode: ControlMode) -> RobotState:
        """Switch control mode, answering every cycle meanwhile; returns the state after it.

        Entering POSITION starts from the measured position: no jump.
        """
        ...

    def close(self) -> None:
        """Leave command mode safely and release the link."""
        ...


@runtime_checkable
class TactileSensor(Protocol):
    """A taxel matrix sensor read on its own thread (or in-process in simulation)."""

    rows: int
    cols: int

    def open(self) -> None:
        """Configure the device, record the unloaded baseline, start streaming."""
        ...

    def latest(self) -> TactileFrame | None:
        """The newest frame, without blocking; None before the first one."""
        ...

    def close(self) -> None:
        """Stop streaming and release the port."""
        ...


@runtime_checkable
class RecordedSource(Protocol):
    """A device that plays a recording back (``replay://``): it declares the recording's
    metadata, so a run can take what the live run was set up with (the estimators' noise)."""

    recording_metadata: dict


# Optional capabilities: declared here, checked with isinstance (a driver that has one says so
# by having the member)

@runtime_checkable
class ReportsStats(Protocol):
    """A driver that keeps statistics (doctor, ``--json``, the recorder)."""

    def stats(self) -> dict: ...


@runtime_checkable
class HasBaseline(Protocol):
    """A sensor whose pressure is its load above the unloaded baseline recorded on open()
    (``baseline``: the unloaded readings; :func:`tactcal.perception.tactile.pressure_of`)."""

    baseline: np.ndarray


@runtime_checkable
class WatchesStops(Protocol):
    """A driver that answers the robot on its own in a safe stop (holding the arm while it
    returns the controller to monitor mode) hands each of those cycles to the run, so the
    run's force check and recording go on through the stop: ``fn(state, q_sent, what)``,
    ``what`` "fault" for the measurement that caused the stop, then "hold"; a non-empty
    return ends the hold at once and is added to the stop's reason."""

    def watch_stops(self, fn: Callable[[RobotState, np.ndarray, str], str]) -> None: ...


@runtime_checkable
class PacedByRun(Protocol):
    """A robot whose clock moves only when the run reads it (the in-process simulation): a
    pause of the run misses no cycle of it, so a run may start before the kernels it needs
    only later are compiled (:mod:`tactcal.warmup`)."""

    paced_by_run: bool


@runtime_checkable
class Describes(Protocol):
    """A device that can say what it is (version, serial number, configuration)."""

    def describe(self) -> dict: ...


@runtime_checkable
class ListensOn(Protocol):
    """A driver bound to a network address of this host once it is made (FRI's UDP port;
    port 0 in its URL takes a free one, which this names)."""

    address: tuple[str, int]


@runtime_checkable
class Preflights(Protocol):
    """A driver with cheap checks to run after it is made and before any file is (a port that
    is not there, a lock held by another run)."""

    def preflight(self) -> None: ...


@runtime_checkable
class ComparesForce(Protocol):
    """A robot with a force reading of its own (the FR3's external wrench estimate): each tick
    the run hands it the pad's normal force (0 without a contact) and warns with the text it
    returns once the two disagree (None: they agree, or it cannot tell now)."""

    def compare_force(self, state: RobotState, pad_force_n: float) -> str | None: ...


def robot_stats(robot: Robot) -> dict:
    """Driver statistics if the driver keeps any (for doctor and the recorder)."""
    return dict(robot.stats()) if isinstance(robot, ReportsStats) else {}


def sensor_stats(sensor: TactileSensor) -> dict:
    """Driver statistics if the driver keeps any."""
    return dict(sensor.stats()) if isinstance(sensor, ReportsStats) else {}


@runtime_checkable
class NeedsLink(Protocol):
    """A driver that stops a run when :attr:`RobotState.link` falls below a figure of its own
    (doctor judges the link by it)."""

    link_needed: float


# --------------------------------------------------------------------------- URLs and context


class UrlError(InputError):
    """A device URL that names no driver or has bad options."""


@dataclass
class DeviceContext:
    """What a driver factory may need besides its URL."""

    robot_profile: Any = None
    sensor_profile: Any = None
    world: Any = None  # the simulated world, for sim:// drivers
    extra: dict = field(default_factory=dict)


def split_url(url: str) -> tuple[str, str, dict[str, str]]:
    """``scheme://rest?query`` -> (scheme, rest, {key: last value})."""
    if "://" not in url:
        raise UrlError(f"device URL '{url}': expected SCHEME://..., e.g. sim:// or "
                       "replay://FILE.mcap")
    try:
        parts = urlsplit(url)
    except ValueError as exc:  # e.g. an unclosed [ of an IPv6 address
        raise UrlError(f"device URL '{url}': not a valid URL ({exc})") from None
    query = {k: v[-1] for k, v in parse_qs(parts.query, keep_blank_values=True).items()}
    rest = url.split("://", 1)[1].split("?", 1)[0]
    return parts.scheme, rest, query


# --------------------------------------------------------------------------- health verdicts


class Status(enum.Enum):
    OK = "ok"
    WARN = "warn"  # a run may go on, but the operator should know
    FAIL = "fail"  # not healthy: a run would fail or be unsafe


@dataclass(frozen=True, slots=True)
class Check:
    """A judgement of one measured figure (``value`` against ``limit`` where it has them):
    doctor's checks, the core's and a family's alike."""

    name: str
    status: Status
    advice: str = ""  # what was found and what to do; empty when ok
    value: float | None = None
    limit: float | None = None


# --------------------------------------------------------------------------- emulators


class SimulatedArm(Protocol):
    """What a robot emulator may use of the simulated world it plays (tactcal.sim.world):
    step it under its lock, read the arm, and take the commands and modes the driver asks."""

    lock: AbstractContextManager
    n_joints: int
    q: np.ndarray  # the true joint angles (an emulator of a guided arm may move them)
    time: float

    def step(self, dt: float) -> None: ...
    def measured_q(self) -> np.ndarray: ...
    def commanded_q(self) -> np.ndarray: ...
    def set_mode(self, mode: ControlMode) -> None: ...
    def set_command(self, q: np.ndarray) -> None: ...


class SimulatedPad(Protocol):
    """What a sensor emulator may use of the simulated world: the taxel readings now."""

    lock: AbstractContextManager

    def taxel_raw(self) -> np.ndarray: ...


@dataclass(frozen=True)
class EmulatorOptions:
    """How the simulated cell, ``calibrate --sim --wire`` and ``bench loop`` start an emulator.

    ``cycle_s``: the robot's cycle or the sensor's frame period. ``peer``: for a protocol in
    which the device sends first (FRI), where our driver will listen; None: the emulator
    takes a free loopback port for it. ``settings``: the family's own, as text (``sim cell
    --emulator-set KEY=VALUE``); an emulator refuses a key it does not know (InputError).
    """

    cycle_s: float
    bind: tuple[str, int] = ("127.0.0.1", 0)
    peer: tuple[str, int] | None = None
    rt_priority: int = 0
    settings: Mapping[str, str] = field(default_factory=dict)


@runtime_checkable
class Emulator(Protocol):
    """A running emulator: the device's side of the wire, over the simulated world."""

    def driver_url(self, lenient: bool = False, rt_priority: int = 0) -> str:
        """The URL our driver opens to reach it. ``lenient``: one that tolerates an emulator
        stalled for a few cycles by a shared machine (benches), where the driver has such a
        bound; ``rt_priority``: asks the driver to run its loop at this real-time priority,
        where it can (0: ordinary scheduling)."""
        ...

    def describe(self) -> dict:
        """Where it is (JSON data): an address, a path, for the operator."""
        ...

    def stats(self) -> dict:
        """What it counted (JSON data). A robot emulator that ``bench loop`` uses names
        ``on_time_share_cmd`` and ``on_time_share`` (answers on time in command mode, and
        over the whole run, as the device counts them)."""
        ...

    def stop(self) -> None: ...


# --------------------------------------------------------------------------- families


@dataclass(frozen=True)
class Family:
    """A device family: one folder under ``drivers/`` (or a distribution of its own, found
    through the entry point group ``tactcal.families``) that declares all it brings.

    Every reference is ``"module:name"`` text, loaded only when used, so a declaration costs
    nothing to read. ``robot_schemes`` / ``sensor_schemes``: URL scheme -> factory called as
    ``factory(url, context)``. ``aliases``: an older scheme -> the one it means now.
    ``robot_section`` / ``sensor_section``: a pydantic model of the profile's section named
    after the family (``NAME:``), validated with the profile (so a typo is refused) and read as
    ``profile.NAME``. ``robot_moved_keys`` / ``sensor_moved_keys``: a key of an older profile
    -> where it is now (a dotted path), so that it is refused naming its new place. ``robot_emulator`` /
    ``sensor_emulator``: ``start(world, profile, options) -> Emulator``. ``robot_checks`` /
    ``sensor_checks``: ``checks(stats, profile) -> list[Check]`` that doctor adds for a
    device of the family; ``robot_rows``: ``rows(stats) -> list[(label, text)]`` for doctor's
    table; ``sensor_rows``: ``rows(stats, config) -> list[(label, text)]`` likewise, from the
    sensor's statistics and what it describes itself as (``config``: ``{}`` when it gave none).
    ``commands``: modules that add the family's own commands to ``tactcal sim`` and
    ``tactcal bench`` when imported (the command line's part of a family: these alone may
    import ``tactcal.cli`` and ``tactcal.commands.common``). ``tool_exports``: a name ->
    ``export(frame, arg) -> str``, the calibrated frame in the family's own form (a
    controller's tool table line), printed by ``tactcal export-urdf --for NAME:ARG``; the
    function's docstring is its line in ``--for help``. ``docs``: the family's page.
    """

    name: str
    title: str
    docs: str = ""
    robot_schemes: Mapping[str, str] = field(default_factory=dict)
    sensor_schemes: Mapping[str, str] = field(default_factory=dict)
    aliases: Mapping[str, str] = field(default_factory=dict)
    robot_section: str = ""
    sensor_section: str = ""
    robot_moved_keys: Mapping[str, str] = field(default_factory=dict)
    sensor_moved_keys: Mapping[str, str] = field(default_factory=dict)
    robot_emulator: str = ""
    sensor_emulator: str = ""
    robot_checks: str = ""
    sensor_checks: str = ""
    robot_rows: str = ""
    sensor_rows: str = ""
    commands: tuple[str, ...] = ()
    tool_exports: Mapping[str, str] = field(default_factory=dict)


def load_ref(ref: str) -> Any:
    """``"module:name"`` -> the object."""
    import importlib

    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)


# What else of the core a driver may use, loaded on first use (so that importing the edge types
# costs no kinematics library): the profile models and loaders, the base of a family's profile
# section, the arm model and the bounded command (the last line of defence), real-time
# scheduling, the taxel maps, and a reading's load (the profile's ``reading``).
_LAZY = {
    "ProfileSection": "tactcal.profile:Section",
    "ProfileError": "tactcal.profile:ProfileError",
    "RobotProfile": "tactcal.profile:RobotProfile",
    "SensorProfile": "tactcal.profile:SensorProfile",
    "load_robot": "tactcal.profile:load_robot",
    "load_sensor": "tactcal.profile:load_sensor",
    "ArmModel": "tactcal.kinematics:ArmModel",
    "JointLimits": "tactcal.kinematics:JointLimits",
    "bound_command": "tactcal.kinematics:bound_command",
    "MAX_PRIORITY": "tactcal.run.realtime:MAX_PRIORITY",
    "enter_realtime": "tactcal.run.realtime:enter_realtime",
    "leave_realtime": "tactcal.run.realtime:leave_realtime",
    "taxel_maps": "tactcal.taxel_maps",
    "load_from_reading": "tactcal.perception.tactile:load_from_reading",
    "pressure_of": "tactcal.perception.tactile:pressure_of",
    "reading_from_load": "tactcal.perception.tactile:reading_from_load",
    # for an emulator that runs a loop of its own: stop when the process that started it is gone
    "parent_alive": "tactcal.run.stopsignals:parent_alive",
}


def __getattr__(name: str) -> Any:  # PEP 562: ``from tactcal.devices import ArmModel``
    ref = _LAZY.get(name)
    if ref is None:
        raise AttributeError(f"module 'tactcal.devices' has no attribute '{name}'")
    if ":" not in ref:
        import importlib

        return importlib.import_module(ref)
    return load_ref(ref)
