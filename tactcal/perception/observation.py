"""The one way measurements reach an estimator, live and offline.

Per tick: the contact features of the taxel frame the tick used (Eq. 1), and
the flange pose of the instant that frame was sampled (:mod:`tactcal.perception.pairing`),
handed to a :class:`PhaseSink` between its ``begin(phase)`` and ``end()``, and first to the
run's capture where it has one (:class:`tactcal.estimators.capture.Capture`, the sample store
the sink reads its windows from and the batch solve takes). The
live tick loop (:mod:`tactcal.run.loop`, also when its devices are ``replay://``
drivers) and offline re-estimation (:mod:`tactcal.run.reestimate`) both feed an
:class:`Observer`, so a recording gives the live run's numbers bit for bit.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

from tactcal.devices import TactileFrame
from tactcal.perception.pairing import PosePairing
from tactcal.perception.tactile import NO_CONTACT, Contact, FeatureExtractor
from tactcal.perception.taxel_health import TaxelHealth
from tactcal.phases import Phase
from tactcal.profile import SensorProfile

if TYPE_CHECKING:  # the recording reader's lean frame; the loop does not import the reader
    from tactcal.recording import FrameSample


class PhaseSink(Protocol):
    """What observes a run: the calibration's estimators, verify's sample log."""

    def begin(self, phase: Phase) -> None: ...

    def observe(self, t: float, g_T_e: np.ndarray, contact: Contact,
                q: np.ndarray | None = None) -> None: ...

    def end(self) -> dict: ...


class Observer:
    """Contact features and pose pairing in front of a :class:`PhaseSink` (and of the run's
    ``capture``, a sink that keeps each sample before ``sink`` steers by it)."""

    def __init__(self, sensor_profile: SensorProfile, sink: PhaseSink,
                 capture: PhaseSink | None = None) -> None:
        self.sink = sink
        self.capture = capture
        self._features = FeatureExtractor(sensor_profile)
        self._pairing = PosePairing()
        self.taxel_health = TaxelHealth(sensor_profile)  # dead or hot taxels, from the run

    def contact(self, frame: TactileFrame | FrameSample | None, health: bool = True) -> Contact:
        """The contact features of a tick's frame (no frame yet: no contact); a frame with a
        contact also goes to the taxel health (its neighbours pressed, a taxel must answer),
        unless ``health`` is False (a safe stop's check, outside the run's data)."""
        if frame is None:
            return NO_CONTACT
        contact = self._features(frame.pressure)
        if contact.found and health:
            self.taxel_health.add(frame.pressure)
        return contact

    def take_sensor_delay(self, delay_s: float) -> None:
        """Pair each frame with the pose ``delay_s`` before its sample time: the sensor's delay
        a calibration of this cell fitted (``ToolFrame.sensor_delay_s``)."""
        self._pairing.sensor_delay_s = float(delay_s)

    def begin(self, phase: Phase | str) -> None:
        if self.capture is not None:
            self.capture.begin(Phase(phase))
        self.sink.begin(Phase(phase))

    def end(self) -> dict:
        out = self.sink.end()
        if self.capture is not None:
            self.capture.end()
        return out

    def observe(self, host_time: float, g_T_e: np.ndarray,
                frame: TactileFrame | FrameSample | None, contact: Contact,
                q: np.ndarray | None = None) -> None:
        """One tick: its time, flange pose and measured joints ``q``, the frame it used and that
        frame's contact; the sink gets the contact with the pose at the frame's sample time
        (and the tick's joints, for the arm's kinematic uncertainty)."""
        self._pairing.add(host_time, g_T_e)
        t, pose = self._pairing.pair(frame)
        if self.capture is not None:
            self.capture.observe(t, pose, contact, q=q)
        self.sink.observe(t, pose, contact, q=q)
