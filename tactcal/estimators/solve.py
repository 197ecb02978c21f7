"""The batch solve: the frame over a capture's contact samples, the grasp-change policy, and
what the fit's figures say (a delay, a pitch, a residual beyond the noise model's).

It takes a :class:`~tactcal.estimators.dataset.ContactSamples` (what the observation path
captured, live or from a recording) and the online estimate it starts from; it knows nothing
of the live loop or of the online estimators' state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from tactcal.estimators.batch import DELAY_PRIOR_S, PAD_XY, SCALE_PRIOR, BatchResult, poses_at, refine
from tactcal.estimators.capture import Capture
from tactcal.estimators.consistency import GraspChange, grasp_change
from tactcal.estimators.dataset import ContactSamples
from tactcal.estimators.diagnosis import left_handed_message, structure_message
from tactcal.estimators.kinematic_error import KinematicUncertainty
from tactcal.perception.taxel_health import FaultyTaxel
from tactcal.profile import EstimatorParams, ObjectParams, QualityParams, SensorProfile

# a batch residual this many times the noise model's prediction is a warning: the rms over
# thousands of samples is known to a few per cent; a clean run sits at or below the
# prediction (its centroid bias is a 1-sigma figure)
RESIDUAL_WARN_RATIO = 1.5
# a fitted pitch this far off the profile's (and this many sigma) is said: it moves a contact
# at 30 mm from the pad's centre by 0.15 mm
PITCH_WARN_REL = 0.005
PITCH_WARN_SIGMA = 4.0
# a fit with the taxel map mirrored must cut the batch residual this many times to call the
# map mirrored (a right map's fit with a slip or a faulty taxel only gets worse mirrored)
MIRROR_BETTER = 3.0


def frame_too_uncertain(cov: np.ndarray, quality: QualityParams) -> str | None:
    """What of a 6 x 6 covariance misses the procedure's accuracy target (None: it meets it)."""
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    t, r = float(np.max(std[:3])), float(np.max(std[3:]))
    if not np.isfinite(t + r):
        return "the data do not determine every direction of the frame"
    parts = []
    if t > quality.max_std_translation_m:
        parts.append(f"translation 1-sigma {t * 1000:.3f} mm (target "
                     f"{quality.max_std_translation_m * 1000:.3f} mm)")
    if r > quality.max_std_rotation_rad:
        parts.append(f"rotation 1-sigma {np.degrees(r):.3f} deg (target "
                     f"{np.degrees(quality.max_std_rotation_rad):.3f} deg)")
    return "; ".join(parts) or None


class EstimationError(RuntimeError):
    """The data of a phase cannot give an estimate; the message says what to change."""


def solve_capture(capture: Capture, e_R_s: np.ndarray | None, r_es: np.ndarray,
                  params: EstimatorParams, kinematics: KinematicUncertainty | None = None,
                  obj: ObjectParams | None = None, quality: QualityParams | None = None,
                  faulty: Sequence[FaultyTaxel] = ()) -> BatchResult:
    """The batch frame over a capture (:class:`BatchSolve`), started from the estimate
    ``e_R_s``, ``r_es``. Contacts near ``faulty`` taxels are left out, of this solve and of
    the capture's dataset the gate reads after it."""
    if e_R_s is None:
        raise EstimationError("no rotation estimate: the primitives did not run")
    taxel_warnings = capture.exclude_faulty(faulty)
    solve = BatchSolve(capture.sensor, params, e_R_s, r_es)
    return solve(capture.dataset(), kinematics, obj or ObjectParams(), quality or QualityParams(),
                 t0=capture.t0, taxel_warnings=taxel_warnings)


GRASP_ALPHA = 0.01  # the grasp test's family-wise false-alarm rate, over its candidates and models
DELAY_AGREE_SIGMA = 4.0  # the delays fitted before and after a change agree within this
DELAY_STEP_S = 1e-3  # the delay's column by central differences over this step
DELAY_AGREE_MIN_SAMPLES = 30  # fewer contacts before a change: their delay is not judged


def _shared_columns(res: BatchResult, p_e: np.ndarray, R_e: np.ndarray, t: np.ndarray,
                    c: np.ndarray, c_fit: np.ndarray) -> np.ndarray:
    """(N, 3, 2): each contact's world shift per second more of the fitted delay (in the
    pad's plane, as the batch fits it: along the normal a late force reading rings) and per
    unit more of the pitch scale, at the whole fit."""
    def world(delay: float) -> tuple[np.ndarray, np.ndarray]:
        P, R = poses_at(p_e, R_e, t, delay)
        return P + np.einsum("nij,nj->ni", R, res.r_es + c_fit @ res.e_R_s.T), R

    d = res.sensor_delay_s
    (w_a, R_a), (w_b, _) = world(d + DELAY_STEP_S), world(d - DELAY_STEP_S)
    v = (w_a - w_b) / (2 * DELAY_STEP_S)
    n = np.einsum("nij,j->ni", R_a, res.e_R_s[:, 2])
    v -= np.sum(v * n, axis=1)[:, None] * n
    scale = np.einsum("nij,nj->ni", R_a, (c * PAD_XY) @ res.e_R_s.T)
    return np.stack([v, scale], axis=2)


class BatchSolve:
    """The batch solve over captured samples, from the online estimate ``e_R_s``, ``r_es``."""

    def __init__(self, sensor: SensorProfile, params: EstimatorParams, e_R_s: np.ndarray,
                 r_es: np.ndarray) -> None:
        self.sensor = sensor
        self.p = params
        self.e_R_s = e_R_s
        self.r_es = r_es

    def __call__(self, data: ContactSamples, kinematics: KinematicUncertainty | None,
                 obj: ObjectParams, quality: QualityParams, t0: float = 0.0,
                 taxel_warnings: Sequence[str] = ()) -> BatchResult:
        """The batch frame with its covariance, checked for a grasp that changed.

        ``kinematics`` (the arm's stated accuracy) and ``obj`` (the tip's radius) enter the fit
        and its covariance; ``quality`` decides whether the data after a change in the grasp
        pin the frame on their own (then only they are used, with a warning; otherwise the
        result carries ``refusal``). ``t0``: the capture's first time (the grasp test's
        origin); ``taxel_warnings``: what leaving faulty taxels out said.
        """
        taxel_warnings = list(taxel_warnings)
        p_e, R_e, c, ph = data.p_e, data.R_e, data.c, data.phase
        t, q = data.t, data.q
        try:
            res = self._fit(data, kinematics, obj)
        except ValueError as exc:
            raise EstimationError(f"batch refinement: {exc}") from None
        expected = self.expected_rms_m(c, res)
        res.expected_rms_m = expected
        # the grasp test sees the contacts paired with the poses at the fitted delay, where
        # the fitted pitch puts them
        p_d, R_d = poses_at(p_e, R_e, t, res.sensor_delay_s)
        c_fit = c * (1.0 + res.pitch_scale * PAD_XY) + np.array([0.0, 0.0, obj.tip_radius_m])
        if res.rms_m > RESIDUAL_WARN_RATIO * expected:
            # a mirrored taxel map: no rigid frame fits it, and the grasp test or the delay
            # would take the blame (the best right-handed fit flips the pad's normal)
            mirrored = self._mirror_refusal(data, res, kinematics, obj, expected)
            if mirrored:
                res.refusal = mirrored
                res.warnings[:0] = taxel_warnings
                res.faulty_taxels = "".join(taxel_warnings)
                return res
        change = self._grasp_test(res, p_e, R_e, p_d, R_d, c, c_fit, t, ph, t0, kinematics, q)
        res.consistency = change.summary()
        if change.found:
            after = t >= change.t
            ratio = res.rms_m / expected if expected > 0 else 0.0
            # a faulty taxel can also make the data before and after a time disagree
            said = structure_message(res.structure)
            hint = (f" (or a dead or hot taxel: the batch residual is {ratio:.1f} x the noise "
                    "model's level)" if ratio > RESIDUAL_WARN_RATIO else "")
            if said and ratio > RESIDUAL_WARN_RATIO:  # what the residual's structure says
                hint = (f" (or not the grasp: the batch residual is {ratio:.1f} x the noise "
                        f"model's level and {said})")
            res = self._after_change(res, change, data.select(after), kinematics, obj,
                                     quality, hint, before=data.select(~after))
        res.warnings[:0] = taxel_warnings
        res.faulty_taxels = "".join(taxel_warnings)
        if res.refusal is None:
            res.refusal = self._delay_refusal(res)
        pitch = self._pitch_warning(res)
        if pitch:
            res.warnings.append(pitch)
        if res.refusal is None and res.rms_m > RESIDUAL_WARN_RATIO * expected:
            said = structure_message(res.structure)
            res.warnings.append(
                f"the batch residual is {res.rms_m * 1000:.3f} mm rms, above the "
                f"{expected * 1000:.3f} mm the noise model predicts (x{RESIDUAL_WARN_RATIO:g} "
                f"allowed): {said + '; else' if said else 'likely'} the tool moved in its "
                "grasp, a dead or hot taxel on the pad, the object is not fixed, or the arm's "
                "kinematics differ from its URDF more than the robot profile's "
                "kinematic_accuracy states; the frame may be wrong")
        return res

    def _grasp_test(self, res: BatchResult, p_e: np.ndarray, R_e: np.ndarray, p_d: np.ndarray,
                    R_d: np.ndarray, c: np.ndarray, c_fit: np.ndarray, t: np.ndarray,
                    ph: np.ndarray, t0: float, kinematics: KinematicUncertainty | None,
                    q: np.ndarray | None) -> GraspChange:
        """The grasp test (:func:`grasp_change`) around the whole fit ``res``, where it fitted
        the sensor's delay and the pitch scale under two models, each at half the false-alarm
        rate: those held at the whole fit's values, and those re-fitted with the change. A
        slip the delay took up in the whole fit shows only in the second (a 0.25 mm step in
        EP3, d2 44 against 19 held), a short stretch after a late one only in the first (a
        0.95 mm step late in EP3, 33 against 19 re-fitted)."""
        kw = dict(t0=t0, kinematics=kinematics, q=q, centroid_bias_m=self.sensor.centroid_bias_m,
                  cell_m=self.sensor.pitch_m, depth_m=-c[:, 2],
                  depth_rel_std=self.sensor.compliance_rel_error)
        if res.sensor_delay_std_s is None:
            return grasp_change(res, p_d, R_d, c_fit, t, ph, alpha=GRASP_ALPHA, **kw)
        held = grasp_change(res, p_d, R_d, c_fit, t, ph, alpha=GRASP_ALPHA / 2, **kw)
        refit = grasp_change(res, p_d, R_d, c_fit, t, ph, alpha=GRASP_ALPHA / 2,
                             shared=_shared_columns(res, p_e, R_e, t, c, c_fit),
                             shared_std=(DELAY_PRIOR_S, SCALE_PRIOR), **kw)
        return max((held, refit), key=lambda g: g.statistic / g.threshold)

    def _delays_disagree(self, after: BatchResult | None, before: ContactSamples | None,
                         kinematics: KinematicUncertainty | None, obj: ObjectParams,
                         quality: QualityParams) -> str:
        """What the delays fitted before and after a change say when they differ by more than
        :data:`DELAY_AGREE_SIGMA` times their combined 1-sigma ('' if they agree, or the data
        before do not pin a frame on their own: a slide or two, whose delay trades with the
        translation along them)."""
        if after is None or after.sensor_delay_std_s is None or before is None \
                or len(before.c) < DELAY_AGREE_MIN_SAMPLES:
            return ""
        try:
            fit = self._fit(before, kinematics, obj)
        except ValueError:
            return ""
        if fit.sensor_delay_std_s is None or frame_too_uncertain(fit.covariance, quality) \
                or any(w.startswith("weak excitation") for w in fit.warnings):
            return ""
        diff = abs(after.sensor_delay_s - fit.sensor_delay_s)
        if diff <= DELAY_AGREE_SIGMA * np.hypot(after.sensor_delay_std_s, fit.sensor_delay_std_s):
            return ""
        return (f" (the data after it fit the sensor's delay as {after.sensor_delay_s * 1e3:.1f} "
                f"+- {after.sensor_delay_std_s * 1e3:.1f} ms and those before as "
                f"{fit.sensor_delay_s * 1e3:.1f} +- {fit.sensor_delay_std_s * 1e3:.1f} ms: the "
                "grasp moved again, or later)")

    def _mirror_refusal(self, data: ContactSamples, res: BatchResult,
                        kinematics: KinematicUncertainty | None, obj: ObjectParams,
                        expected: float) -> str | None:
        """Why the run is refused as a mirrored taxel map (None: the map's mirror image fits
        no better). One reflection stands for all three (rows, columns, transposed): they
        differ by a turn about the normal, which the fit takes up. It starts from the whole
        fit turned half a turn about its x axis, where the mirrored contacts sit as the
        whole fit had them, with the normal the right way."""
        flip = np.array([1.0, -1.0, 1.0])
        start = BatchSolve(self.sensor, self.p, res.e_R_s @ np.diag([1.0, -1.0, -1.0]), res.r_es)
        try:
            mirrored = start._fit(replace(data, c=data.c * flip), kinematics, obj)
        except ValueError:
            return None
        if mirrored.rms_m * MIRROR_BETTER > res.rms_m \
                or mirrored.rms_m > RESIDUAL_WARN_RATIO * expected:
            return None
        return left_handed_message(res.rms_m, expected, mirrored.rms_m)

    def _pitch_warning(self, res: BatchResult) -> str | None:
        """What a fitted pitch scale clearly off 1 says (None: the profile's pitch is right)."""
        s, std = res.pitch_scale, res.pitch_scale_std
        if std is None or abs(s) < PITCH_WARN_REL or abs(s) < PITCH_WARN_SIGMA * std:
            return None
        pitch = self.sensor.pitch_m
        return (f"the taxel pitch looks {100 * s:+.1f} % off the sensor profile's "
                f"{pitch * 1000:.3f} mm: the slides put it at {pitch * (1 + s) * 1000:.3f} +- "
                f"{pitch * std * 1000:.3f} mm, and the frame was fitted with that; check the "
                "module's model and set pitch_m in the sensor profile, then calibrate again")

    def _delay_refusal(self, res: BatchResult) -> str | None:
        """Why a fitted sensor delay beyond the profile's plausible bound refuses the frame."""
        d, std = res.sensor_delay_s, res.sensor_delay_std_s or 0.0
        bound = self.sensor.max_sensor_delay_s
        if abs(d) <= bound:
            return None
        fig = f"{d * 1000:.1f} +- {std * 1000:.1f} ms"
        if d > 0:
            return (f"the sensor's readings lag the robot's clock by {fig}, more than the "
                    f"{bound * 1000:.0f} ms the sensor profile allows (max_sensor_delay_s): "
                    "check the module's filter (a moving average delays it by half its "
                    "length) and the serial link's buffering (a USB adapter's latency timer), "
                    "and set max_sensor_delay_s if this delay is known to be right")
        return (f"the sensor's readings lead the robot's clock by {fig} (beyond the "
                f"{bound * 1000:.0f} ms of max_sensor_delay_s): a frame cannot show the pad "
                "before it is sampled, so its timestamps are wrong; check the module's clock "
                "and the driver's timestamps")

    def _fit(self, data: ContactSamples, kinematics: KinematicUncertainty | None,
             obj: ObjectParams) -> BatchResult:
        p_e, R_e, c, ph, q, t = data.p_e, data.R_e, data.c, data.phase, data.q, data.t
        res = refine(self.e_R_s, self.r_es, p_e, R_e, c, phases=ph,
                     max_std_m=self.p.max_excitation_std_m,
                     max_std_rad=self.p.max_excitation_std_rad, radius_m=obj.tip_radius_m,
                     radius_std_m=obj.tip_radius_std_m, q=q, kinematics=kinematics,
                     depth_rel_std=self.sensor.compliance_rel_error, t=t,
                     delay_std_s=self.sensor.pairing_delay_std_s, fit_delay=True)
        # What no amount of data averages away: the centroid's bias from the taxels' gain
        # pattern (the rolls keep the contact on one spot, so it goes straight into r_es).
        # Added to the translation's covariance, in the pad's plane.
        sp = self.sensor
        sys_s = np.diag([sp.centroid_bias_m**2, sp.centroid_bias_m**2, 0.0])
        res.covariance[:3, :3] += res.e_R_s @ sys_s @ res.e_R_s.T
        return res

    def expected_rms_m(self, c: np.ndarray, res: BatchResult) -> float:
        """The residual rms the noise model predicts: the centroid's bias in the pad's plane
        (it changes as the contact crosses taxels, so the fit sees it as noise), the foam
        depth's uncertainty along the normal, and what the arm's stated kinematic inaccuracy
        leaves that the fit cannot absorb."""
        sp = self.sensor
        depth = float(np.median(-c[:, 2])) if len(c) else 0.0
        return float(np.sqrt(2.0 * sp.centroid_bias_m**2 + (sp.compliance_rel_error * depth) ** 2
                             + res.expected_rms_kinematic_m**2))

    def _after_change(self, whole: BatchResult, change: GraspChange, data: ContactSamples,
                      kinematics: KinematicUncertainty | None, obj: ObjectParams,
                      quality: QualityParams, hint: str = "",
                      before: ContactSamples | None = None) -> BatchResult:
        """The data after a grasp change alone (``data``), if they pin the frame; else
        ``whole`` refused (the grasp-change policy). The sensor's delay is no part of the
        grasp: where the data ``before`` the change fit one too, the two must agree, or the
        change is not where the test put it and the data after still hold it (a 0.95 mm step
        late in EP3, too late to be a candidate, was placed 4.5 s early: the frame from the
        data after it fitted 21 ms of delay, those before -0.3 ms)."""
        c = data.c
        where = change.describe() + hint
        after = None
        if len(c) >= 30:
            try:
                after = self._fit(data, kinematics, obj)
            except ValueError:
                after = None
        disagree = self._delays_disagree(after, before, kinematics, obj, quality)
        if disagree:
            where += disagree
        if after is not None and not disagree and not frame_too_uncertain(after.covariance,
                                                                           quality) \
                and not any(w.startswith("weak excitation") for w in after.warnings):
            after.used_from_t = change.t
            after.consistency = whole.consistency
            after.expected_rms_m = self.expected_rms_m(c, after)
            after.warnings.insert(0, f"the tool moved in its grasp {where}: the frame uses only "
                                     "the data after that, which pin it on their own; grip the "
                                     "tool firmly and calibrate again to be sure")
            return after
        whole.refusal = (f"the tool moved in its grasp {where}: grip it firmly and calibrate "
                         "again")
        return whole
