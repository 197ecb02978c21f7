"""In-process drivers over the simulated world (``--robot sim:// --sensor sim://``).

They implement the same protocols as the hardware drivers and hand out only
what hardware would: measured joint angles and raw taxel images. Time is the
world's simulated clock, so a run goes as fast as the computer allows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from tactcal.devices import (
    ArmModel,
    ControlMode,
    DeviceContext,
    InputError,
    RobotState,
    TactileFrame,
    UrlError,
    bound_command,
    load_from_reading,
    pressure_of,
    split_url,
)

if TYPE_CHECKING:
    from tactcal.sim.world import SimWorld


class SimRobot:
    """The simulated arm, one cycle per ``read``."""

    paced_by_run = True  # its clock is the world's, stepped by read()

    def __init__(self, world: SimWorld, profile, cycle_s: float) -> None:
        self.world = world
        self.cycle_s = cycle_s
        self.n_joints = world.n_joints
        self.limits = ArmModel(profile).limits
        self._q_last = world.commanded_q()
        self._dq_last = np.zeros(self.n_joints)
        self._cycles = 0

    def _state(self) -> RobotState:
        w = self.world
        return RobotState(host_time=w.time, robot_time=w.time, q=w.measured_q(),
                          q_cmd=w.commanded_q(), mode=w.mode)

    def open(self) -> RobotState:
        return self._state()

    def read(self) -> RobotState:
        with self.world.lock:
            self.world.step(self.cycle_s)
            self._cycles += 1
            return self._state()

    def command(self, q: np.ndarray) -> None:
        with self.world.lock:
            if self.world.mode is not ControlMode.POSITION:
                self._q_last = self.world.commanded_q()
                self._dq_last[:] = 0.0
                return
            q, self._dq_last, _ = bound_command(np.asarray(q, float), self._q_last,
                                                self._dq_last, self.cycle_s, self.limits)
            self._q_last = q
            self.world.set_command(q)

    def set_mode(self, mode: ControlMode) -> RobotState:
        with self.world.lock:
            self.world.set_mode(mode)
            self._q_last = self.world.commanded_q()
            self._dq_last[:] = 0.0
        return self.read()

    def close(self) -> None:
        with self.world.lock:
            self.world.set_mode(ControlMode.MONITOR)

    def stats(self) -> dict:
        return {"cycles": self._cycles, "cycle_s": self.cycle_s, "sim_time_s": self.world.time}


class SimSensor:
    """The simulated pad; a frame is rendered for the world's current state."""

    def __init__(self, world: SimWorld, profile) -> None:
        self.world = world
        self.profile = profile
        self.rows, self.cols = profile.rows, profile.cols
        self.baseline: np.ndarray | None = None  # the unloaded readings, recorded on open()
        self._base_load = np.zeros((self.rows, self.cols), np.float32)
        self._seq = 0

    def open(self) -> None:
        with self.world.lock:
            frames = [self.world.taxel_raw() for _ in range(self.profile.baseline_frames)]
        mean = np.mean(load_from_reading(np.array(frames), self.profile, np.float64), axis=0)
        self._base_load = mean.astype(np.float32)
        self.baseline = load_from_reading(mean, self.profile)

    def latest(self) -> TactileFrame:
        with self.world.lock:
            raw, t_sample = self.world.taxel_sample()  # sampled a latency ago (harsh), or now
            t = self.world.time
        self._seq += 1
        pressure = pressure_of(raw, self._base_load, self.profile)
        return TactileFrame(host_time=t, device_time=t_sample, seq=self._seq, raw=raw,
                            pressure=pressure)

    def close(self) -> None:
        pass

    def stats(self) -> dict:
        return {"frames": self._seq}


def _world(ctx: DeviceContext) -> SimWorld:
    if ctx.world is None:
        raise InputError("sim:// needs the simulated world: use --sim (or both sim:// URLs)")
    return ctx.world


def _options(url: str, known: tuple[str, ...]) -> dict[str, str]:
    _, _, query = split_url(url)
    unknown = sorted(set(query) - set(known))
    if unknown:
        takes = f"it takes {', '.join(known)}" if known else "it takes none"
        raise UrlError(f"sim URL '{url}': unknown option(s) {', '.join(unknown)} ({takes})")
    return query


def robot_from_url(url: str, ctx: DeviceContext) -> SimRobot:
    query = _options(url, ("cycle",))
    cycle = ctx.robot_profile.cycle_s
    if "cycle" in query:
        try:
            cycle = float(query["cycle"])
        except ValueError:
            cycle = float("nan")
        if not 0.001 <= cycle <= 0.1:  # as the profile's cycle_s; 'not' also catches nan
            raise UrlError(f"sim URL '{url}': cycle={query['cycle']!r} must be a cycle time "
                           "in 0.001..0.1 s")
    return SimRobot(_world(ctx), ctx.robot_profile, cycle)


def sensor_from_url(url: str, ctx: DeviceContext) -> SimSensor:
    _options(url, ())
    return SimSensor(_world(ctx), ctx.sensor_profile)
