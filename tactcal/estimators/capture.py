"""The sample store of a run: every observed sample, as the observation path hands it on.

The observation path (:class:`tactcal.perception.observation.Observer`, live and offline) puts
each tick's sample here before the online estimators steer by it; the estimators read their
windows from it, and what the batch solve and the gate take is its :meth:`Capture.dataset`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from tactcal.estimators.dataset import ContactSamples
from tactcal.perception.tactile import Contact, taxel_centres
from tactcal.perception.taxel_health import EXCLUDE_PITCHES, HOT_EXCLUDE_PITCHES, FaultyTaxel
from tactcal.phases import Phase
from tactcal.profile import SensorProfile

CONTACT_PHASES = tuple(p.value for p in (Phase.SETTLE, Phase.EP1, Phase.EP2, Phase.EP3, Phase.GOTO))
EDGE_MARGIN_M = 0.006  # blobs cut by the pad's edge bias their centroids: the batch skips them


class Capture:
    """Per sample: time, flange pose g_T_e, contact point in the sensor frame, whether there
    was a contact, the phase, and the measured joints where given. Preallocated; grows by
    doubling."""

    def __init__(self, sensor: SensorProfile, cap: int = 1 << 16) -> None:
        self.sensor = sensor
        self._t = np.zeros(cap)
        self._pe = np.zeros((cap, 3))
        self._Re = np.zeros((cap, 3, 3))
        self._c = np.zeros((cap, 3))
        self._ok = np.zeros(cap, bool)
        self._phase = np.zeros(cap, dtype=object)
        self._q: np.ndarray | None = None  # measured joints per sample, when given
        self._exclude_xy = np.zeros((0, 2))  # faulty taxels' centres (m): contacts kept away
        self._exclude_r = np.zeros(0)  # ... by this much (m)
        self.n = 0
        self.phase = ""  # the recorded name the next samples carry ("" between phases)

    # ------------------------------------------------------------------ filling

    def begin(self, phase: Phase | str) -> None:
        self.phase = Phase(phase).value  # the recorded name: the arrays hold plain strings

    def end(self) -> dict:
        self.phase = ""
        return {}

    def _grow(self) -> None:
        for name in ("_t", "_pe", "_Re", "_c", "_ok", "_phase", "_q"):
            a = getattr(self, name)
            if a is not None:
                setattr(self, name, np.concatenate([a, np.zeros_like(a)]))

    def observe(self, t: float, g_T_e: np.ndarray, contact: Contact,
                q: np.ndarray | None = None) -> None:
        """Append one sample; ``q`` (the tick's measured joints) lets the batch covariance carry
        the arm's kinematic uncertainty."""
        k = self.n
        if k >= len(self._t):
            self._grow()
        if q is not None:
            if self._q is None:
                self._q = np.zeros((len(self._t), len(q)))
            self._q[k] = q
        self._t[k] = t
        self._pe[k] = g_T_e[:3, 3]
        self._Re[k] = g_T_e[:3, :3]
        ok = contact.found
        self._ok[k] = ok
        if ok:
            self._c[k] = (contact.x, contact.y, -self.sensor.compliance_m_per_n * contact.force_n)
        self._phase[k] = self.phase
        self.n = k + 1

    # ------------------------------------------------------------------ reading

    @property
    def samples(self) -> int:
        return self.n

    @property
    def t0(self) -> float:
        """The first sample's time (0 before any)."""
        return float(self._t[0]) if self.n else 0.0

    def buffers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t, p_e, R_e, c, ok), the preallocated arrays themselves (valid up to ``n``; a later
        sample may replace them): the online estimators' windows, with no copy per tick."""
        return self._t, self._pe, self._Re, self._c, self._ok

    def arrays(self) -> dict:
        """The raw sample arrays (for reports and the diagnoses)."""
        n = self.n
        return {"t": self._t[:n], "p_e": self._pe[:n], "R_e": self._Re[:n], "c": self._c[:n],
                "ok": self._ok[:n], "phase": self._phase[:n]}

    def contact_mask(self) -> np.ndarray:
        """The samples the batch takes: in contact, in a contact phase, well inside the pad,
        away from the faulty taxels excluded."""
        n = self.n
        use = self._ok[:n] & np.isin(self._phase[:n], CONTACT_PHASES)
        half = np.array(self.sensor.size_m) / 2.0 - EDGE_MARGIN_M
        use &= np.all(np.abs(self._c[:n, :2]) <= half, axis=1)
        if len(self._exclude_xy):  # blobs over a dead or hot taxel: their centroids are pulled
            d = np.linalg.norm(self._c[:n, None, :2] - self._exclude_xy[None], axis=2)
            use &= np.all(d > self._exclude_r, axis=1)
        return use

    def faulty_xy(self, faulty: Sequence[FaultyTaxel]) -> np.ndarray:
        """(K, 2): the centres (m) of ``faulty`` taxels on the pad."""
        xs, ys = taxel_centres(self.sensor)
        return np.array([(xs[f.row, f.col], ys[f.row, f.col]) for f in faulty]).reshape(-1, 2)

    def faulty_radii(self, faulty: Sequence[FaultyTaxel]) -> np.ndarray:
        """(K,): how near ``faulty`` taxels (m) contacts are left out."""
        return np.array([f.exclude_pitches * self.sensor.pitch_m for f in faulty])

    def exclude_faulty(self, faulty: Sequence[FaultyTaxel]) -> list[str]:
        """Leave contacts near ``faulty`` taxels out of :meth:`dataset` from now on; the
        warnings that say so."""
        if not faulty:
            self._exclude_xy, self._exclude_r = np.zeros((0, 2)), np.zeros(0)
            return []
        before = int(np.count_nonzero(self.contact_mask()))
        self._exclude_xy, self._exclude_r = self.faulty_xy(faulty), self.faulty_radii(faulty)
        left_out = before - int(np.count_nonzero(self.contact_mask()))
        names = "; ".join(f.describe() for f in faulty)
        pitch_mm = self.sensor.pitch_m * 1000
        kinds = {f.kind for f in faulty}
        if kinds == {"dead", "hot"}:
            near = (f"{EXCLUDE_PITCHES * pitch_mm:.0f} mm of a dead one or "
                    f"{HOT_EXCLUDE_PITCHES * pitch_mm:.0f} mm of a hot one")
        else:
            near = (f"{faulty[0].exclude_pitches * pitch_mm:.0f} mm of "
                    f"{'it' if len(faulty) == 1 else 'them'}")
        return [f"{names}: the {left_out} contact samples within {near} were left out of "
                "the fit (check the pad with `tactcal doctor --sensor URL --watch`)"]

    def dataset(self, finished: Sequence[str] = ()) -> ContactSamples:
        """The contact samples the batch solve takes (:meth:`contact_mask`). ``finished``: the
        run's phases that ended, as the run or its recording says (the gate's; the solve does
        not read them)."""
        n, use = self.n, self.contact_mask()
        return ContactSamples(self._t[:n][use], self._pe[:n][use], self._Re[:n][use],
                              self._c[:n][use], self._phase[:n][use],
                              self._q[:n][use] if self._q is not None else None,
                              tuple(str(p) for p in finished))
