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
The samples themselves are the run's :class:`~tactcal.estimators.capture.Capture`, which the
observation path fills before the estimators see each one; they only steer the run. The batch
solve over the capture (:func:`tactcal.estimators.solve.solve_capture`) starts from their
estimate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from tactcal.estimators.angle import estimate_alpha, principal_axis
from tactcal.estimators.capture import CONTACT_PHASES, EDGE_MARGIN_M, Capture
from tactcal.estimators.diagnosis import Handedness, NormalLag, handedness, normal_lag
from tactcal.estimators.information import InformationMonitor
from tactcal.estimators.normal import NormalEstimator
from tactcal.estimators.signals import contact_velocity, flange_velocity
from tactcal.estimators.solve import (  # noqa: F401 - re-exported: the run's and the gate's
    EstimationError,
    frame_too_uncertain,
)
from tactcal.estimators.translation import TranslationEstimator, regressor_target
from tactcal.frames import Rz, frame_from_normal, rotation_angle
from tactcal.perception.tactile import Contact
from tactcal.perception.taxel_health import FaultyTaxel
from tactcal.phases import Phase
from tactcal.profile import (
    EstimatorParams,
    ExploreParams,
    SensorProfile,
    TeachInParams,
)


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
    """The online estimators over a run's :class:`Capture`: each :meth:`observe` comes after
    the capture took the same sample (the observation path keeps that order)."""

    def __init__(self, sensor: SensorProfile, params: EstimatorParams, teach: TeachInParams,
                 explore: ExploreParams | None = None, *, capture: Capture) -> None:
        self.sensor = sensor
        self.p = params
        self.teach = teach
        self.capture = capture  # filled by the observation path, read here
        # what the contacts so far pin: the procedure's stop rules read it
        self.information = InformationMonitor((explore or ExploreParams()).correlation_s,
                                              sensor.pitch_m)
        self._info_t: float | None = None
        self._info_c = np.zeros(2)
        self._info_half = np.array(sensor.size_m) / 2.0 - EDGE_MARGIN_M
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

    @property
    def n(self) -> int:
        """The samples captured so far."""
        return self.capture.n

    # ------------------------------------------------------------------ feeding

    def begin(self, phase: Phase | str) -> None:
        self.phase = Phase(phase).value
        self._phase_start = self.capture.n
        if phase in ("ep1", "ep2") and self.e_R_s is not None:
            if self._normal is None:
                self._normal = NormalEstimator(self.e_R_s[:, 2], self.p.gamma_n, self.p.beta_n)
            self._normal.n = self.e_R_s[:, 2].copy()  # EST1 may have turned the frame about it
        if phase == "ep3" and self._trans is None:
            self._trans = TranslationEstimator(self.r_es, self.p.gamma_r, self.p.beta_r)

    def observe(self, t: float, g_T_e: np.ndarray, contact: Contact,
                q: np.ndarray | None = None) -> None:
        """The sample the capture took last: it steers the estimates and the information."""
        k = self.capture.n - 1
        if contact.found and k % self.p.update_every == 0:
            self._add_information(t, g_T_e[:3, :3], self.capture.buffers()[3][k])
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
        n = self.capture.n
        m = n - 1 - self._lag
        lo = m - self._lag
        if lo < self._phase_start or self.e_R_s is None:
            return
        t_, pe, Re, c_, ok = self.capture.buffers()
        if not ok[lo:n].all():
            return
        v_e, w_e = flange_velocity(t_, pe, Re, m, self.p.velocity_window // 2)
        if self.phase in ("ep1", "ep2") and self._normal is not None:
            n_hat = self._normal.update(v_e)
            self.normal_trace.t.append(t_[m])
            self.normal_trace.phase.append(self.phase)
            self.normal_trace.value.append(n_hat.copy())
        elif self.phase == "ep3" and self._trans is not None:
            c, c_dot = contact_velocity(t_, c_[:, :2], m, self.p.median_window,
                                        self.p.derivative_window // 2)
            c3 = np.array([c[0], c[1], c_[m, 2]])
            y = regressor_target(self.e_R_s, c3, np.append(c_dot, 0.0), v_e, w_e)
            r = self._trans.update(w_e, y)
            self.r_es = r.copy()
            self.translation_trace.t.append(t_[m])
            self.translation_trace.phase.append(self.phase)
            self.translation_trace.value.append(r.copy())

    def end(self) -> dict:
        """Close the current phase; returns what it estimated."""
        n = self.capture.n
        sl = slice(self._phase_start, n)
        phase = self.phase
        out: dict = {"phase": phase, "samples": n - self._phase_start}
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
            t_ = self.capture.buffers()[0]
            self.snapshots.append(Snapshot(phase, float(t_[n - 1]), self.e_R_s.copy(),
                                           self.r_es.copy()))
        self.phase = ""
        return out

    def _end_teach_in(self, sl: slice) -> dict:
        t_, pe, Re, _, ok_ = self.capture.buffers()
        t, ok = t_[sl], ok_[sl]
        if not ok.any():
            raise EstimationError("teach-in ended without a contact on the pad")
        first = int(np.argmax(ok))
        t_contact = t[first]
        use = (t >= t_contact - self.teach.window_s) & (t < t_contact)
        pts = pe[sl][use]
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
        R_e = Re[sl][first]
        n_e = R_e.T @ d
        self.x_hint = np.array([1.0, 0.0, 0.0])
        self.e_R_s = frame_from_normal(n_e, self.x_hint)
        return {"normal": n_e.tolist(), "travel_m": travel, "linearity": linearity}

    def _end_ep1(self, sl: slice) -> dict:
        _, _, _, c_, ok_ = self.capture.buffers()
        pts = c_[sl][ok_[sl]][:, :2]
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

    # ------------------------------------------------------------------ steering

    def pinned(self, faulty: Sequence[FaultyTaxel] = ()) -> tuple[float, float]:
        """(translation, rotation): the worst 1-sigma (m, rad) the contacts so far allow, the
        noise part (:mod:`tactcal.estimators.information`), leaving out those the batch will
        leave out near the ``faulty`` taxels found so far."""
        return self.information.pinned(self.capture.faulty_xy(faulty),
                                       self.capture.faulty_radii(faulty))

    def handedness(self) -> Handedness:
        """Whether the contacts so far move as the mirror image of the flange's motion (a
        mirrored or transposed taxel map), over the slides (EP1, the moves on the pad, EP2)
        and EP3 (its servo's moves to hold the spot run the mirror way too: a goto along
        EP1's line leaves the slides one direction only)."""
        a = self.capture.arrays()
        if self.e_R_s is None or len(a["t"]) < 3:
            return Handedness(0.0, 0.0, 0)
        ok = a["ok"] & np.isin(a["phase"], ("ep1", "goto", "ep3", "ep2"))
        return handedness(a["t"], a["p_e"], a["R_e"], a["c"], ok, self.e_R_s, self.r_es)

    def normal_lag(self) -> NormalLag:
        """How far the force reading lags the flange's travel along the normal, over the
        position-controlled contacts so far."""
        a = self.capture.arrays()
        if self.e_R_s is None or len(a["t"]) < 3:
            return NormalLag(0.0, 0.0)
        ok = a["ok"] & np.isin(a["phase"], CONTACT_PHASES)
        return normal_lag(a["t"], a["p_e"], a["R_e"], a["c"], ok, self.e_R_s, self.r_es)
