"""``tactcal sim cell``: the simulated robot cell (arm + pad over one world) in its own process.

The robot family's emulator and the sensor family's emulator (those that declare one,
:class:`tactcal.devices.Family`) share one simulated world, so the pad feels what the arm does.
Which families: ``--robot-family`` / ``--sensor-family``, by default the one whose section the
profile sets (else the only one that has an emulator). Run on its own, it is a whole cell to
point the real drivers at from another terminal::

    tactcal sim cell
    tactcal calibrate --robot ROBOT_URL --sensor SENSOR_URL      (the URLs it prints)

``calibrate --sim --wire`` starts it as a child process: a real cell is other
computers, and a cell in the controller's own process would share its
interpreter lock with the control tick.

On stdout it prints one JSON line when ready (the families, ``robot_url``, ``sensor_url``,
where each emulator is, ``truth`` of the simulated tool for the report) and, after Ctrl-C /
SIGINT / SIGTERM or ``--duration``, one JSON line of both emulators' statistics.
"""

from __future__ import annotations

import gc
import json
import signal
import sys
import threading
import time
from pathlib import Path

import typer

from tactcal.cli import sim_app
from tactcal.commands.common import (
    OPT_PROFILE,
    OPT_SENSOR_PROFILE,
    OPT_SIM_NOISE,
    OPT_SIM_TOOL,
    err,
    print_json,
)
from tactcal.errors import InputError
from tactcal.profile import load_robot, load_sensor
from tactcal.run.stopsignals import die_with_parent, parent_alive

# options the emulator commands share
OPT_REMOTE = typer.Option(None, "--remote", help="Where our robot driver listens, for a device "
                          "that sends first (HOST:PORT; default: a free loopback port).")
OPT_BIND = typer.Option("127.0.0.1:0", "--bind", help="The emulated robot's own address.")
OPT_CYCLE_MS = typer.Option(4.0, "--cycle-ms", help="The robot's cycle, 1 to 100 ms.")
OPT_DURATION = typer.Option(0.0, "--duration", help="Seconds to run; 0 = until Ctrl-C.")
OPT_SEED = typer.Option(0, "--seed", help="Draws the simulated tool, object and person.")
OPT_RT_PRIORITY = typer.Option(0, "--rt-priority", help="Run the emulated robot's cycle under "
                               "SCHED_FIFO at this priority (1..99; 0: off), as a real "
                               "controller runs in real time.")


def check_emulator_options(cycle_ms: float, duration: float, rt_priority: int) -> None:
    if not 1.0 <= cycle_ms <= 100.0:
        raise InputError(f"--cycle-ms {cycle_ms:g}: must be 1 to 100 ms")
    if duration < 0:
        raise InputError("--duration must be >= 0")
    if not 0 <= rt_priority <= 99:
        raise InputError(f"--rt-priority {rt_priority}: must be 0 (off) or 1..99")


def _address(text: str, what: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or int(port) > 65535:
        raise InputError(f"{what} '{text}': expected HOST:PORT, e.g. 127.0.0.1:49938")
    return host, int(port)


def parse_settings(texts: list[str]) -> dict[str, dict[str, str]]:
    """``--emulator-set robot.KEY=VALUE`` texts -> {"robot": {KEY: VALUE}, "sensor": {...}}."""
    out: dict[str, dict[str, str]] = {"robot": {}, "sensor": {}}
    for text in texts:
        key, sep, value = text.partition("=")
        kind, dot, name = key.strip().partition(".")
        if not sep or not dot or kind not in out or not name:
            raise InputError(f"--emulator-set '{text}': expected robot.KEY=VALUE or "
                             "sensor.KEY=VALUE")
        out[kind][name] = value
    return out


@sim_app.command("cell")
def sim_cell(
    remote: str = OPT_REMOTE,
    bind: str = OPT_BIND,
    cycle_ms: float = OPT_CYCLE_MS,
    duration: float = OPT_DURATION,
    profile: str = OPT_PROFILE,
    sensor_profile: str = OPT_SENSOR_PROFILE,
    seed: int = OPT_SEED,
    noise: str = OPT_SIM_NOISE,
    sim_tool: Path = OPT_SIM_TOOL,
    robot_family: str = typer.Option(None, "--robot-family", help="Whose robot emulator "
                                     "(default: the family whose section the profile sets)."),
    sensor_family: str = typer.Option(None, "--sensor-family", help="Whose sensor emulator "
                                      "(default: likewise)."),
    emulator_set: list[str] = typer.Option([], "--emulator-set", help="An emulator's own "
                                           "setting, robot.KEY=VALUE or sensor.KEY=VALUE "
                                           "(repeatable; its family's docs name them)."),
    rt_priority: int = OPT_RT_PRIORITY,
    robot_only: bool = typer.Option(False, "--robot-only", help="Only the arm's emulator, no "
                                    "pad (bench loop)."),
    bench_url: bool = typer.Option(False, "--bench-url", help="Print a robot URL for a "
                                   "benchmark: one that rides out an emulator stalled for a few "
                                   "cycles by a shared machine, the driver's loop at "
                                   "--rt-priority."),
    parent_pid: int = typer.Option(0, "--parent-pid", hidden=True, help="Stop when this "
                                   "process (calibrate --wire) is gone, even if it was killed."),
) -> None:
    """Play a whole cell: the arm's and the pad's emulators over one simulated world."""
    from tactcal.commands.common import Setup, sim_world
    from tactcal.devices import EmulatorOptions
    from tactcal.profile import load_procedure
    from tactcal.registry import emulator_family, start_emulator

    check_emulator_options(cycle_ms, duration, rt_priority)
    if parent_pid and not die_with_parent(parent_pid):
        raise InputError(f"--parent-pid {parent_pid}: that process is gone; not starting")
    settings = parse_settings(emulator_set)
    setup = Setup(load_robot(profile), load_sensor(sensor_profile), load_procedure("default"))
    arm = emulator_family("robot", setup.robot_profile, robot_family)
    pad_family = (None if robot_only
                  else emulator_family("sensor", setup.sensor_profile, sensor_family))
    peer = _address(remote, "--remote") if remote else None
    arm_options = EmulatorOptions(cycle_ms / 1000.0, bind=_address(bind, "--bind"), peer=peer,
                                  rt_priority=rt_priority, settings=settings["robot"])
    pad_options = EmulatorOptions(setup.sensor_profile.period_s, settings=settings["sensor"])
    world = sim_world(setup, seed, noise, sim_tool)
    stop: list[int] = []  # a flag only: a handler must not take locks the main thread holds
    main = threading.current_thread() is threading.main_thread()
    old = {s: signal.signal(s, lambda *_: stop.append(1))
           for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)} if main else {}
    gc.collect()  # a full collection would stall both emulators' cycles
    gc.freeze()
    robot = pad = None
    try:
        robot = start_emulator("robot", arm.name, world, setup.robot_profile, arm_options)
        robot_url = (robot.driver_url(lenient=True, rt_priority=rt_priority) if bench_url
                     else robot.driver_url())
        hello = {"robot_family": arm.name, "robot_url": robot_url, "robot": robot.describe()}
        # a robot emulator that plays a world of its own (franky-sim's MuJoCo for the FR3)
        # lends it to the pad's emulator, and the truth is that world's
        pad_world = getattr(robot, "world", world)
        if pad_family is not None:
            pad = start_emulator("sensor", pad_family.name, pad_world, setup.sensor_profile,
                                 pad_options)
            hello.update({"sensor_family": pad_family.name, "sensor_url": pad.driver_url(),
                          "sensor": pad.describe()})
        hello["truth"] = pad_world.truth()
        print(json.dumps(hello), flush=True)
        if pad is not None:
            err.print(f"simulated cell: {arm.name} robot every {cycle_ms:g} ms, "
                      f"{pad_family.name} sensor; run\n  tactcal calibrate --robot "
                      f"'{robot_url}' --sensor '{pad.driver_url()}'")
        else:
            err.print(f"simulated arm: {arm.name} robot every {cycle_ms:g} ms at '{robot_url}'")
        end = time.monotonic() + duration if duration > 0 else float("inf")
        while not stop and time.monotonic() < end and not getattr(robot, "closed", False):
            if parent_pid and not parent_alive(parent_pid):
                break  # our calibrate is gone (where the kernel's signal is not to be had)
            time.sleep(min(0.05, max(0.0, end - time.monotonic())))
    finally:
        for emulator in (pad, robot):
            if emulator is not None:
                emulator.stop()
        gc.unfreeze()
        for s, handler in old.items():
            signal.signal(s, handler)
    print_json({"robot": robot.stats(), "sensor": pad.stats() if pad is not None else None})
    sys.stdout.flush()
