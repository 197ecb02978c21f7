"""The estimation side of a calibration, fed tick by tick, the same live and offline.

It sees only what hardware gives: the flange pose from the measured joints
and the contact features of each tick's taxel frame, tagged with the phase.
The live procedure reads its estimates to steer the next primitive; offline
re-estimation (``calibrate --replay``) feeds it the recorded ticks in the
same order and so gets the same numbers.

Phase by phase (paper Sec. III-B):
- ``teach_in``: the approach direction (PCA of the flange's path before the
  first contact) is the first normal; the virtual frame s' is built on it.
- ``ep1``: EST1 angle about the normal from the contact trajectory; EST2 runs
  on the slide too.
- ``ep3``: EST3 translation, online.
- ``ep2``: EST2 normal, online.
Afterwards :meth:`refine` runs the batch solve (:mod:`tactcal.estimators.solve`) over the
captured contact samples (:meth:`dataset`, :mod:`tactcal.estimators.dataset`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from tactcal.estimators.angle import estimate_alpha, principal_axis
from tactcal.estimators.batch import BatchResult
from tactcal.estimators.dataset import ContactSamples
from tactcal.estimators.diagnosis import Handedness, NormalLag, handedness, normal_lag
from tactcal.estimators.information import InformationMonitor
from tactcal.estimators.kinematic_error import KinematicUncertainty
from tactcal.estimators.normal import NormalEstimator
from tactcal.estimators.signals import contact_velocity, flange_velocity
from tactcal.estimators.solve import (  # noqa: F401 - re-exported: the run's and the gate's
    BatchSolve,
    EstimationError,
    frame_too_uncertain,
)
from tactcal.estimators.translation import TranslationEstimator, regressor_target
from tactcal.frames import Rz, frame_from_normal, rotation_angle
from tactcal.perception.tactile import Contact, taxel_centres
from tactcal.perception.taxel_health import EXCLUDE_PITCHES, FaultyTaxel
from tactcal.phases import Phase
from tactcal.profile import (
    EstimatorParams,
    ExploreParams,
    ObjectParams,
    QualityParams,
    SensorProfile,
    TeachInParams,
)

CONTACT_PHASES = tuple(p.value for p in (Phase.SETTLE, Phase.EP1, Phase.EP2, Phase.EP3, Phase.GOTO))
EDGE_MARGIN_M = 0.006  # blobs cut by the pad's edge bias their centroids: the batch skips them


def align_normal(R: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Turn R by the smallest rotation that takes its z axis onto n."""
    z = R[:, 2]
    n = n / np.linalg.norm(n)
    axis = np.cross(z, n)
    s, c = np.linalg.norm(axis), float(z @ n)
    if s < 1e-12:
        return R.copy()
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    A = np.eye(3) + s * K + (1 - c) * (K @ K)
    return A @ R


@dataclass
class Snapshot:
    """The estimate after a phase, for the report and the convergence plots."""

    phase: str
    t: float
    e_R_s: np.ndarray
    r_es: np.ndarray


@dataclass
class Trace:
    """Online estimator outputs over time, for plots and the paper-style statistics."""

    t: list = field(default_factory=list)
    phase: list = field(default_factory=list)
    value: list = field(default_factory=list)


class CalibrationEstimator:
    def __init__(self, sensor: SensorProfile, params: EstimatorParams, teach: TeachInParams,
                 explore: ExploreParams | None = None) -> None:
        self.sensor = sensor
        self.p = params
        self.teach = teach
        # what the contacts so far pin: the procedure's stop rules read it
        self.information = InformationMonitor((explore or ExploreParams()).correlation_s,
                                              sensor.pitch_m)
        self._info_t: float | None = None
        self._info_c = np.zeros(2)
        self._info_half = np.array(sensor.size_m) / 2.0 - EDGE_MARGIN_M
        cap = 1 << 16
        self._t = np.zeros(cap)
        self._pe = np.zeros((cap, 3))
        self._Re = np.zeros((cap, 3, 3))
        self._c = np.zeros((cap, 3))
        self._ok = np.zeros(cap, bool)
        self._phase = np.zeros(cap, dtype=object)
        self._q: np.ndarray | None = None  # measured joints per sample, when given
        self._exclude_xy = np.zeros((0, 2))  # faulty taxels' centres (m): contacts kept away
        self.n = 0
        self.phase = ""
        self._phase_start = 0
        self.e_R_s: np.ndarray | None = None  # current estimate of e_R_s
        self.r_es = np.zeros(3)
        self.alpha = 0.0
        self._normal: NormalEstimator | None = None
        self._trans: TranslationEstimator | None = None
        self.snapshots: list[Snapshot] = []
        self.normal_trace = Trace()
        self.translation_trace = Trace()
        self.ep1_results: list[dict] = []
        self.x_hint = np.array([1.0, 0.0, 0.0])
        self._half = max(self.p.derivative_window, self.p.velocity_window) // 2
        self._lag = self._half + self.p.median_window // 2 + 1

    # ------------------------------------------------------------------ feeding

    def _grow(self) -> None:
        for name in ("_t", "_pe", "_Re", "_c", "_ok", "_phase", "_q"):
            a = getattr(self, name)
            if a is not None:
                setattr(self, name, np.concatenate([a, np.zeros_like(a)]))

    def begin(self, phase: Phase | str) -> None:
        self.phase = Phase(phase).value  # the recorded name: the sample arrays hold plain strings
        self._phase_start = self.n
        if phase in ("ep1", "ep2") and self.e_R_s is not None:
            if self._normal is None:
                self._normal = NormalEstimator(self.e_R_s[:, 2], self.p.gamma_n, self.p.beta_n)
            self._normal.n = self.e_R_s[:, 2].copy()  # EST1 may have turned the frame about it
        if phase == "ep3" and self._trans is None:
            self._trans = TranslationEstimator(self.r_es, self.p.gamma_r, self.p.beta_r)

    def observe(self, t: float, g_T_e: np.ndarray, contact: Contact,
                q: np.ndarray | None = None) -> None:
        """One sample; ``q`` (the measured joints of the tick) lets the batch covariance carry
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
        if ok and k % self.p.update_every == 0:
            self._add_information(t, g_T_e[:3, :3], self._c[k])
        if self.phase in ("ep1", "ep2", "ep3") and (k - self._phase_start) % self.p.update_every == 0:
            self._online_update()

    def _add_information(self, t: float, R_e: np.ndarray, c: np.ndarray) -> None:
        """A contact the batch will use adds to the running information (every
        ``update_every``-th tick: the information of its neighbours is nearly the same)."""
        if (self.e_R_s is None or self.phase not in CONTACT_PHASES
                or np.any(np.abs(c[:2]) > self._info_half)):
            return
        first = self._info_t is None
        spacing_s = 0.0 if first else t - self._info_t
        spacing_m = 0.0 if first else float(np.hypot(*(c[:2] - self._info_c)))
        self._info_t, self._info_c = t, c[:2].copy()
        sp = self.sensor
        sigma = float(np.sqrt(2.0 * sp.centroid_bias_m**2 + (sp.compliance_rel_error * c[2]) ** 2))
        self.information.add(R_e, c, self.e_R_s, sigma, spacing_s, spacing_m)

    def _online_update(self) -> None:
        m = self.n - 1 - self._lag
        lo = m - self._lag
        if lo < self._phase_start or self.e_R_s is None:
            return
        if not self._ok[lo:self.n].all():
            return
        v_e, w_e = flange_velocity(self._t, self._pe, self._Re, m, self.p.velocity_window // 2)
        if self.phase in ("ep1", "ep2") and self._normal is not None:
            n = self._normal.update(v_e)
            self.normal_trace.t.append(self._t[m])
            self.normal_trace.phase.append(self.phase)
            self.normal_trace.value.append(n.copy())
        elif self.phase == "ep3" and self._trans is not None:
            c, c_dot = contact_velocity(self._t, self._c[:, :2], m, self.p.median_window,
                                        self.p.derivative_window // 2)
            c3 = np.array([c[0], c[1], self._c[m, 2]])
            y = regressor_target(self.e_R_s, c3, np.append(c_dot, 0.0), v_e, w_e)
            r = self._trans.update(w_e, y)
            self.r_es = r.copy()
            self.translation_trace.t.append(self._t[m])
            self.translation_trace.phase.append(self.phase)
            self.translation_trace.value.append(r.copy())

    def end(self) -> dict:
        """Close the current phase; returns what it estimated."""
        sl = slice(self._phase_start, self.n)
        phase = self.phase
        out: dict = {"phase": phase, "samples": self.n - self._phase_start}
        if phase == "teach_in":
            out.update(self._end_teach_in(sl))
        elif phase == "ep1":
            out.update(self._end_ep1(sl))
        elif phase == "ep2" and self._normal is not None:
            before = self.e_R_s.copy()
            self.e_R_s = align_normal(self.e_R_s, self._normal.n)
            out["normal_change_rad"] = rotation_angle(before, self.e_R_s)
        elif phase == "ep3" and self._trans is not None:
            out["r_es"] = self.r_es.tolist()
        if self.e_R_s is not None and phase in ("teach_in", "ep1", "ep2", "ep3"):
            self.snapshots.append(Snapshot(phase, float(self._t[self.n - 1]), self.e_R_s.copy(),
                                           self.r_es.copy()))
        self.phase = ""
        return out

    def _end_teach_in(self, sl: slice) -> dict:
        t, ok = self._t[sl], self._ok[sl]
        if not ok.any():
            raise EstimationError("teach-in ended without a contact on the pad")
        first = int(np.argmax(ok))
        t_contact = t[first]
        use = (t >= t_contact - self.teach.window_s) & (t < t_contact)
        pts = self._pe[sl][use]
        if len(pts) < 5:
            raise EstimationError("teach-in: the contact came before any approach was seen; start "
                                  "a few centimetres away from the tip and guide the tool to it")
        travel = float(np.linalg.norm(pts[-1] - pts[0]))
        if travel < self.teach.min_travel_m:
            raise EstimationError(
                f"teach-in: the tool moved only {travel * 1000:.1f} mm in the last "
                f"{self.teach.window_s:.1f} s before the contact; guide it at least "
                f"{self.teach.min_travel_m * 1000:.0f} mm straight towards the tip")
        d, linearity = principal_axis(pts)
        R_e = self._Re[sl][first]
        n_e = R_e.T @ d
        self.x_hint = np.array([1.0, 0.0, 0.0])
        self.e_R_s = frame_from_normal(n_e, self.x_hint)
        return {"normal": n_e.tolist(), "travel_m": travel, "linearity": linearity}

    def _end_ep1(self, sl: slice) -> dict:
        ok = self._ok[sl]
        pts = self._c[sl][ok][:, :2]
        try:
            alpha, linearity, travel = estimate_alpha(pts)
        except ValueError as exc:
            raise EstimationError(f"EP1: {exc}; the slide lost the contact") from None
        before = self.e_R_s.copy()
        R = self.e_R_s @ Rz(alpha)  # the slide ran along this phase's x'
        if self._normal is not None:
            R = align_normal(R, self._normal.n)
        self.e_R_s = R
        self.alpha = alpha
        res = {"alpha_rad": alpha, "linearity": linearity, "travel_m": travel,
               "rotation_change_rad": rotation_angle(before, R)}
        self.ep1_results.append(res)
        return res

    # ------------------------------------------------------------------ results

    def _contact_mask(self) -> np.ndarray:
        n = self.n
        use = self._ok[:n] & np.isin(self._phase[:n], CONTACT_PHASES)
        half = np.array(self.sensor.size_m) / 2.0 - EDGE_MARGIN_M
        use &= np.all(np.abs(self._c[:n, :2]) <= half, axis=1)
        if len(self._exclude_xy):  # blobs over a dead or hot taxel: their centroids are pulled
            d = np.linalg.norm(self._c[:n, None, :2] - self._exclude_xy[None], axis=2)
            use &= np.all(d > EXCLUDE_PITCHES * self.sensor.pitch_m, axis=1)
        return use

    def _exclude_faulty(self, faulty: Sequence[FaultyTaxel]) -> list[str]:
        """Leave contacts near faulty taxels out of the fit; the warnings that say so."""
        if not faulty:
            self._exclude_xy = np.zeros((0, 2))
            return []
        before = int(np.count_nonzero(self._contact_mask()))
        self._exclude_xy = self.faulty_xy(faulty)
        left_out = before - int(np.count_nonzero(self._contact_mask()))
        names = "; ".join(f.describe() for f in faulty)
        return [f"{names}: the {left_out} contact samples within "
                f"{EXCLUDE_PITCHES * self.sensor.pitch_m * 1000:.0f} mm of "
                f"{'it' if len(faulty) == 1 else 'them'} were left out of "
                "the fit (check the pad with `tactcal doctor --sensor URL --watch`)"]

    def faulty_xy(self, faulty: Sequence[FaultyTaxel]) -> np.ndarray:
        """(K, 2): the centres (m) of ``faulty`` taxels on the pad."""
        xs, ys = taxel_centres(self.sensor)
        return np.array([(xs[f.row, f.col], ys[f.row, f.col]) for f in faulty]).reshape(-1, 2)

    def pinned(self, faulty: Sequence[FaultyTaxel] = ()) -> tuple[float, float]:
        """(translation, rotation): the worst 1-sigma (m, rad) the contacts so far allow, the
        noise part (:mod:`tactcal.estimators.information`), leaving out those the batch will
        leave out near the ``faulty`` taxels found so far."""
        xy = self.faulty_xy(faulty)
        radius = EXCLUDE_PITCHES * self.sensor.pitch_m
        return self.information.pinned(xy, radius)

    def handedness(self) -> Handedness:
        """Whether the contacts so far move as the mirror image of the flange's motion (a
        mirrored or transposed taxel map), over the slides (EP1, the moves on the pad, EP2)
        and EP3 (its servo's moves to hold the spot run the mirror way too: a goto along
        EP1's line leaves the slides one direction only)."""
        n = self.n
        if self.e_R_s is None or n < 3:
            return Handedness(0.0, 0.0, 0)
        ok = self._ok[:n] & np.isin(self._phase[:n], ("ep1", "goto", "ep3", "ep2"))
        return handedness(self._t[:n], self._pe[:n], self._Re[:n], self._c[:n], ok, self.e_R_s,
                          self.r_es)

    def normal_lag(self) -> NormalLag:
        """How far the force reading lags the flange's travel along the normal, over the
        position-controlled contacts so far."""
        n = self.n
        if self.e_R_s is None or n < 3:
            return NormalLag(0.0, 0.0)
        ok = self._ok[:n] & np.isin(self._phase[:n], CONTACT_PHASES)
        return normal_lag(self._t[:n], self._pe[:n], self._Re[:n], self._c[:n], ok, self.e_R_s,
                          self.r_es)

    def dataset(self, finished: Sequence[str] = ()) -> ContactSamples:
        """The captured contact samples the batch solve takes: every in-contact sample well
        inside the pad (away from faulty taxels once :meth:`refine` has named them).
        ``finished``: the run's phases that ended, as the run or its recording says (the
        gate's; the solve does not read them)."""
        n, use = self.n, self._contact_mask()
        return ContactSamples(self._t[:n][use], self._pe[:n][use], self._Re[:n][use],
                              self._c[:n][use], self._phase[:n][use],
                              self._q[:n][use] if self._q is not None else None,
                              tuple(str(p) for p in finished))

    def refine(self, kinematics: KinematicUncertainty | None = None,
               obj: ObjectParams | None = None, quality: QualityParams | None = None,
               faulty: Sequence[FaultyTaxel] = (),
               ) -> BatchResult:
        """The batch frame over the captured samples (:class:`BatchSolve`), started from the
        online estimate. Contacts near ``faulty`` taxels are left out."""
        if self.e_R_s is None:
            raise EstimationError("no rotation estimate: the primitives did not run")
        taxel_warnings = self._exclude_faulty(faulty)
        solve = BatchSolve(self.sensor, self.p, self.e_R_s, self.r_es)
        return solve(self.dataset(), kinematics, obj or ObjectParams(), quality or QualityParams(),
                     t0=float(self._t[0]) if self.n else 0.0, taxel_warnings=taxel_warnings)

    @property
    def samples(self) -> int:
        return self.n

    def arrays(self) -> dict:
        """The raw sample arrays (for reports)."""
        n = self.n
        return {"t": self._t[:n], "p_e": self._pe[:n], "R_e": self._Re[:n], "c": self._c[:n],
                "ok": self._ok[:n], "phase": self._phase[:n]}
