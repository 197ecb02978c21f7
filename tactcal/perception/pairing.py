"""Pairing each tactile frame with the flange pose at the instant the frame was sampled.

The robot and the sensor sample on their own clocks. A tick takes the
newest frame, which on hardware is typically a few milliseconds older than
the joint angles it is handed with (the sensor's cycle, the USB transfer,
the reader's polling). During a 20 mm/s slide, 4 ms are 0.08 mm of contact
travel against the flange pose; around EP2's square that reads as a
rotation about the normal of about 0.1 degree, and it biases EST3's
velocities. So the estimators get, per tick, the flange pose at the frame's
sample time, interpolated between the robot states around it.

The frame's sample time on the run's clock comes from its device timestamp:
``device_time + offset``, where the offset follows the lower envelope of
``host_time - device_time`` (the frames that arrived fastest) and may rise
by at most ``max_drift`` seconds per device second (two crystals drift
apart by tens of ppm; a transfer delay only ever adds). A frame without a
device clock (NaN) is taken at its arrival. A robot state is taken at its
arrival (``host_time``): the robot's packet is what the tick waits on.

Everything here is a function of what the recording holds (each tick's
state and the frame it used, in order), so the live run and offline
re-estimation compute the same pairs, bit for bit. Where both clocks agree
(the in-process simulation) every frame pairs with its own tick's pose.
"""

from __future__ import annotations

import math

import numpy as np

from tactcal.devices import TactileFrame
from tactcal.jit import kernel

MAX_DRIFT = 2e-4  # s per s: ten times a typical crystal's 20 ppm
RESYNC_S = 0.05  # a device clock this far behind its envelope was reset: start over
HISTORY = 64  # robot states kept (256 ms at 4 ms), beyond any frame the loop accepts


class FrameClock:
    """A frame's sample time on the run's clock, from its device timestamp."""

    def __init__(self, max_drift: float = MAX_DRIFT, resync_s: float = RESYNC_S) -> None:
        self.max_drift = max_drift
        self.resync_s = resync_s
        self.offset: float | None = None  # run clock minus device clock, lower envelope
        self._last_device = 0.0
        self.resyncs = 0

    def __call__(self, frame: TactileFrame) -> float:
        d, h = frame.device_time, frame.host_time
        if not math.isfinite(d):
            return h
        gap = h - d
        if self.offset is None:
            self.offset = gap
        else:
            rise = self.max_drift * max(0.0, d - self._last_device)
            offset = min(self.offset + rise, gap)
            if d < self._last_device or gap - offset > self.resync_s:
                offset = gap  # the device restarted its clock, or it jumped
                self.resyncs += 1
            self.offset = offset
        self._last_device = d
        return d + self.offset


class PosePairing:
    """The flange pose at a frame's sample time, from the last robot states.

    Feed every tick's state time and flange pose with :meth:`add`, then ask
    :meth:`pair` for the (time, pose) to hand the estimators with that tick's
    frame. A frame newer than the newest state pairs with the newest pose
    (no extrapolation); one older than the history with the oldest.
    """

    def __init__(self, history: int = HISTORY, sensor_delay_s: float = 0.0) -> None:
        self.clock = FrameClock()
        # a frame shows the pad this long before its sample time (a calibration's fitted
        # sensor_delay_s): no clock shows it, so it is taken from the tool frame
        self.sensor_delay_s = float(sensor_delay_s)
        self._t = np.full(history, -np.inf)
        self._T = np.zeros((history, 4, 4))
        self._n = 0  # states added
        self.last_offset_s = 0.0  # state time minus the paired frame's time, last tick

    def add(self, t: float, g_T_e: np.ndarray) -> None:
        i = self._n % len(self._t)
        self._t[i] = t
        self._T[i] = g_T_e
        self._n += 1

    def pair(self, frame: TactileFrame | None) -> tuple[float, np.ndarray]:
        """(time, g_T_e) for the estimators; the newest state's when there is no frame."""
        cap = len(self._t)
        newest = (self._n - 1) % cap
        t_new = float(self._t[newest])
        if frame is None:
            self.last_offset_s = 0.0
            return t_new, self._T[newest].copy()
        t_f = self.clock(frame) - self.sensor_delay_s
        self.last_offset_s = t_new - t_f
        if t_f >= t_new:
            return t_new, self._T[newest].copy()
        n = min(self._n, cap)
        # walk back to the state at or before the frame (a few steps: frames are ~1 cycle old)
        j = 1
        while j < n and self._t[(self._n - 1 - j) % cap] > t_f:
            j += 1
        if j >= n:
            oldest = (self._n - n) % cap
            return float(self._t[oldest]), self._T[oldest].copy()
        a_i, b_i = (self._n - 1 - j) % cap, (self._n - j) % cap
        return t_f, interpolate(self._t[a_i], self._T[a_i], self._t[b_i], self._T[b_i], t_f)


def interpolate(ta: float, Ta: np.ndarray, tb: float, Tb: np.ndarray, t: float) -> np.ndarray:
    """The pose at ``t`` between ``Ta`` (at ``ta``) and ``Tb`` (at ``tb``): linear in the
    position, along the geodesic in the rotation."""
    return _interpolate(float(ta), np.ascontiguousarray(Ta, np.float64), float(tb),
                        np.ascontiguousarray(Tb, np.float64), float(t))


@kernel
def _interpolate(ta, Ta, tb, Tb, t):
    """interpolate's arithmetic, compiled: it runs on every tick, live and in a replay.

    The rotation between the two ticks is small: its fraction by Rodrigues. Plain 3 x 3
    loops, no matrix products: as fast at this size, and quick to compile."""
    span = tb - ta
    s = 0.0 if span <= 0 else min(1.0, max(0.0, (t - ta) / span))
    R = np.empty((3, 3))  # Ra^T Rb
    for i in range(3):
        for j in range(3):
            R[i, j] = Ta[0, i] * Tb[0, j] + Ta[1, i] * Tb[1, j] + Ta[2, i] * Tb[2, j]
    vx, vy, vz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    sin2 = np.sqrt(vx * vx + vy * vy + vz * vz)  # 2 sin(theta)
    F = np.zeros((3, 3))  # the fraction s of the turn
    for i in range(3):
        F[i, i] = 1.0
    if sin2 >= 1e-15:
        theta = np.arctan2(0.5 * sin2, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0))
        k = (vx / sin2, vy / sin2, vz / sin2)
        ang = s * theta
        a, b = np.sin(ang), 1.0 - np.cos(ang)
        for i in range(3):  # I + sin K + (1 - cos) K^2, with K^2 = k k^T - I
            for j in range(3):
                F[i, j] += b * (k[i] * k[j] - (1.0 if i == j else 0.0))
        F[0, 1] -= a * k[2]
        F[0, 2] += a * k[1]
        F[1, 0] += a * k[2]
        F[1, 2] -= a * k[0]
        F[2, 0] -= a * k[1]
        F[2, 1] += a * k[0]
    T = np.zeros((4, 4))
    for i in range(3):
        for j in range(3):
            T[i, j] = Ta[i, 0] * F[0, j] + Ta[i, 1] * F[1, j] + Ta[i, 2] * F[2, j]
        T[i, 3] = Ta[i, 3] + s * (Tb[i, 3] - Ta[i, 3])
    T[3, 3] = 1.0
    return T
