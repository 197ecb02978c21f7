"""Robot, sensor and procedure profiles: YAML files validated on load.

A profile is named either by a built-in name (``lwr4plus``, ``panda``,
``myrmex16``, ``default``) or by a path to a YAML file. A bad profile raises
:class:`ProfileError` with one line naming the file (or the ``--set`` option), the
key, the problem and the allowed range. Every number is finite, and every value a
run's safety rests on (forces, speeds, stiffness, durations) has a physical upper
bound, so a typo cannot disable a stop.
"""

from __future__ import annotations

import functools
import importlib.metadata
import re
from importlib import resources
from pathlib import Path
from typing import Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    create_model,
    field_validator,
    model_validator,
)

from tactcal import taxel_maps
from tactcal.errors import InputError
from tactcal.yamlfile import YamlProblem, load_yaml


class ProfileError(InputError):
    """A profile file that cannot be used; the message is one line for the operator."""


class _Strict(BaseModel):
    # allow_inf_nan=False: '.inf' or 'nan' in a limit would switch its check off
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _no_bool_numbers(cls, v, info: ValidationInfo):  # pydantic hook
        # pydantic reads YAML's yes/true as 1.0: a force cap of "yes" is a mistake, not 1 N
        if isinstance(v, bool) and cls.model_fields[info.field_name].annotation in (float, int):
            raise ValueError("must be a number, not true/false")
        return v


# the base of every profile model and of a device family's section: unknown keys refused, no
# inf/nan, no true/false for a number
Section = _Strict


# --------------------------------------------------------------------------- robot


class KinematicAccuracy(_Strict):
    """How far the real arm may differ from its URDF (1-sigma per joint); 0 = exactly known.

    Used by the harsh simulated world to draw an arm, and by the batch covariance to say what
    that uncertainty does to the frame. ``source`` says where the figures come from.
    """

    joint_origin_std_m: float = Field(0.0, ge=0.0, le=0.01, description="joint origin position")
    joint_origin_std_rad: float = Field(0.0, ge=0.0, le=0.01, description="joint origin tilt")
    joint_offset_std_rad: float = Field(0.0, ge=0.0, le=0.01, description="joint zero offset")
    source: str = ""


class RobotProfile(_Strict):
    name: str
    urdf: str = Field(description="URDF path (relative to the profile) or 'example-robot-data:REL'")
    flange_link: str
    joints: list[str] = Field(min_length=1)
    joint_limit_margin_rad: float = Field(0.035, ge=0.0, le=0.5)
    max_joint_velocity_rad_s: float = Field(gt=0.0, le=1.5)
    max_joint_acceleration_rad_s2: float = Field(gt=0.0, le=20.0)
    max_linear_speed_m_s: float = Field(0.05, gt=0.0, le=0.25)
    max_angular_speed_rad_s: float = Field(0.3, gt=0.0, le=1.0)
    max_tracking_error_rad: float = Field(
        0.05, gt=0.0, le=0.2, description="|q_cmd - q_msr| beyond this on any joint is a fault"
    )  # 0.2 rad (11 deg) behind the command is a collision, not compliance
    home_q: list[float]
    # the cycle the arm is driven at: the robot interface's period, the simulation's step
    cycle_s: float = Field(0.004, ge=0.001, le=0.1)
    kinematic_accuracy: KinematicAccuracy = KinematicAccuracy()
    # a device family's section (``fri:``, ...) is a field of the model load_profile
    # validates with (profile_model): the family registers its schema (tactcal.registry)

    @model_validator(mode="after")
    def _home_matches_joints(self) -> RobotProfile:
        if len(self.home_q) != len(self.joints):
            raise ValueError(
                f"home_q: has {len(self.home_q)} values for {len(self.joints)} joints"
            )
        return self

    # resolved at load time; not part of the file
    _dir: Path | None = None
    _file: Path | None = None  # the file the operator named (None: a built-in profile)

    @property
    def where(self) -> str:
        """How a message names this profile: its file, or a built-in's name."""
        return f"robot profile {self._file}" if self._file else f"robot profile '{self.name}'"

    def urdf_path(self) -> Path:
        """The URDF file this profile names, resolved."""
        if self.urdf.startswith("example-robot-data:"):
            rel = self.urdf.split(":", 1)[1]
            try:
                dist = importlib.metadata.distribution("example-robot-data")
            except importlib.metadata.PackageNotFoundError:
                raise ProfileError(
                    f"robot profile '{self.name}': its URDF comes from example-robot-data, which "
                    "is not installed: pip install 'tactcal[panda]'") from None
            path = Path(str(dist.locate_file(f"cmeel.prefix/share/example-robot-data/{rel}")))
        else:
            path = Path(self.urdf)
            if not path.is_absolute() and self._dir is not None:
                path = self._dir / path
        if not path.is_file():
            raise ProfileError(f"robot profile '{self.name}': urdf: no such file {path}")
        return path


# --------------------------------------------------------------------------- sensor

# A sharp tip on a foam-covered tactile pad: 20 N on a contact of about a square millimetre is
# some 20 MPa, enough to cut the cover or dent the taxels; the procedure holds about 1 N.
MAX_CONTACT_FORCE_N = 20.0


class SensorProfile(_Strict):
    name: str
    rows: int = Field(16, ge=2, le=64)
    cols: int = Field(16, ge=2, le=64)
    pitch_m: float = Field(0.005, gt=0.0, le=0.05)
    adc_bits: int = Field(12, ge=8, le=16)
    taxel_map: str | list[int] = Field(
        "identity", description="a named map (identity, myrmex_v2) or word index -> row-major "
                                "taxel index (see tactcal/taxel_maps.py)"
    )
    # which way force moves a reading: the AGNI 16 x 16 module's fall (an unloaded taxel reads
    # near full scale, see profiles/sensors/myrmex16.yaml for the public sources)
    reading: Literal["falling", "rising"] = Field(
        "falling", description="falling: force lowers a reading (unloaded near full scale); "
        "rising: force raises it (unloaded near 0)")
    # bounded against the pad's own physics in _force_scale below; the figure itself is
    # checked against a known weight by 'tactcal doctor --sensor URL --weigh KG'
    newton_per_unit: float = Field(gt=0.0, le=1.0, description="force per unit of summed "
                                   "pressure")
    compliance_m_per_n: float = Field(
        0.0, ge=0.0, le=0.01, description="foam indentation per newton at the contact"
    )
    contact_threshold: float = Field(20.0, gt=0.0, description="load units above the baseline")
    region_growth: int = Field(1, ge=0, le=4, description="rings of taxels added to the region")
    centroid_bias_m: float = Field(
        1e-4, ge=0.0, le=0.005, description="1-sigma bias of the centroid that averaging does "
        "not remove")
    compliance_rel_error: float = Field(0.1, ge=0.0, le=1.0,
                                        description="relative uncertainty of compliance_m_per_n")
    pairing_delay_std_s: float = Field(
        0.002, ge=0.0, le=0.05, description="1-sigma of the constant delay between a frame's "
        "sample and its timestamp that no clock shows (transfer, the fastest frames' own)")
    # the batch fits the sensor's delay behind the robot's clock (a firmware moving average
    # of 8 scans is 14 ms, a USB adapter's latency timer up to 16 ms): a fit beyond this is
    # refused as a timing fault, not taken as a delay
    max_sensor_delay_s: float = Field(
        0.04, ge=0.001, le=0.2, description="the largest sensor delay (either way) the batch "
        "fit accepts")
    min_contact_force_n: float = Field(0.1, gt=0.0, le=5.0)
    period_s: float = Field(0.004, ge=0.0005, le=0.1)
    baseline_frames: int = Field(50, ge=1, le=10000)
    max_baseline: float = Field(800.0, gt=0.0, description="an unloaded taxel reads less than "
                                "this far from the unloaded end of its scale (load units)")
    # stale data stops the run: at the 0.05 m/s speed cap, 0.2 s is 1 cm of blind sliding
    max_frame_age_s: float = Field(0.05, gt=0.0, le=0.2)

    @field_validator("taxel_map")
    @classmethod
    def _map_is_permutation(cls, v):  # pydantic validator
        if isinstance(v, str) and v not in taxel_maps.names():
            raise ValueError(f"no taxel map '{v}' (known: {', '.join(taxel_maps.names())})")
        if isinstance(v, list) and sorted(v) != list(range(len(v))):
            raise ValueError("must be a permutation of 0..N-1 (every taxel exactly once)")
        return v

    @model_validator(mode="after")
    def _map_size(self) -> SensorProfile:
        n = len(self.taxel_map) if isinstance(self.taxel_map, list) else (
            self.rows * self.cols if self.taxel_map == "identity"
            else len(taxel_maps.word_of_taxel(self.taxel_map)))
        if n != self.rows * self.cols:
            raise ValueError(f"taxel_map: has {n} entries, the {self.rows} x {self.cols} grid "
                             f"{self.rows * self.cols} (identity fits every grid)")
        # a threshold or baseline limit no taxel can reach switches its check off
        for key in ("contact_threshold", "max_baseline"):
            if getattr(self, key) >= self.full_scale:
                raise ValueError(f"{key}: {getattr(self, key):g} must be below the ADC's full "
                                 f"scale {self.full_scale} (adc_bits {self.adc_bits})")
        return self._force_scale()

    def _force_scale(self) -> SensorProfile:
        """Every force tactcal acts on scales with ``newton_per_unit``: bound it by what the pad
        can physically show. Too small, and the whole pad pressed to full scale would read less
        than the largest contact force any procedure may allow (the cap could never trip); too
        large, and one taxel at the contact threshold would already read more than the smallest
        contact force (light contacts could not be seen). A typo inside these bounds is what
        doctor's press test with a known weight finds."""
        npu = self.newton_per_unit
        lo = MAX_CONTACT_FORCE_N / (self.full_scale * self.rows * self.cols)
        hi = self.min_contact_force_n / self.contact_threshold
        if not lo <= npu <= hi:
            raise ValueError(
                f"newton_per_unit: {npu:g} N per unit is not physical for this pad (allowed: "
                f"{lo:.3g} <= value <= {hi:.3g}: the whole {self.rows} x {self.cols} pad at full "
                f"scale must read at least {MAX_CONTACT_FORCE_N:g} N, one taxel at "
                f"contact_threshold at most min_contact_force_n); measure it with 'tactcal "
                "doctor --sensor URL --weigh KG'")
        return self

    @property
    def size_m(self) -> tuple[float, float]:
        """Pad extent (x along columns, y along rows)."""
        return self.cols * self.pitch_m, self.rows * self.pitch_m

    @property
    def full_scale(self) -> int:
        return (1 << self.adc_bits) - 1


# --------------------------------------------------------------------------- procedure

_AXIS_RE = re.compile(r"^-?[xyz]([+-][xyz])*$")


# the force set point at most this share of the cap, so the servo's overshoot (foam, arm lag)
# does not trip the over-force stop in normal contact
F_DES_SHARE_OF_CAP = 0.5
# contact feedback gains (1/s): at the 4 ms cycle, 50/s corrects 20 % of the error per tick
MAX_CONTACT_GAIN = 50.0
# lists that make a run longer: four passes over x, y, z; a goal every square of a 16 x 16 pad's
# 4 x 4 grid and back. The whole run's robot time has its own bound (max_robot_time_s)
MAX_AXES = 12
MAX_GOALS = 32


class TeachInParams(_Strict):
    timeout_s: float = Field(60.0, gt=0.0, le=600.0, description="the operator's time to guide")
    window_s: float = Field(1.0, gt=0.0, le=10.0, description="approach motion used for the PCA")
    min_travel_m: float = Field(0.01, gt=0.0, le=0.05)  # the approach starts 2-4 cm away


class EP1Params(_Strict):
    speed_m_s: float = Field(0.02, gt=0.0, le=0.05)
    border_m: float = Field(0.012, ge=0.0, le=0.05, description="stop this far inside the "
                            "pad's edge")
    max_travel_m: float = Field(0.06, gt=0.0, le=0.2)  # beyond any pad: the tip slid off it
    start_offset_m: float = Field(0.004, ge=0.0, le=0.05, description="each later round first "
                                  "moves the contact this far inside border_m on +x, then slides")


class EP2Params(_Strict):
    speed_m_s: float = Field(0.03, gt=0.0, le=0.05)
    corners_taxel: list[tuple[float, float]] = Field(
        default=[(7.5, 7.5), (3, 3), (3, 12.5), (12.5, 12.5), (12.5, 3), (3, 3)], min_length=2,
        max_length=MAX_GOALS)
    reach_m: float = Field(0.0015, gt=0.0, le=0.01, description="goal counts as reached within this")
    k_contact: float = Field(4.0, ge=0.0, le=MAX_CONTACT_GAIN,
                             description="1/s, contact position feedback")


class EP3Params(_Strict):
    amplitude_rad_s: float = Field(0.22, gt=0.0, le=0.5)
    # a short period makes the sinusoid's angular acceleration (amplitude x 2 pi / period) jerk
    period_s: float = Field(4.0, ge=1.0, le=60.0)
    cycles_per_axis: int = Field(3, ge=1, le=20, description="at most, with explore.enabled")
    axes: list[Literal["x", "y", "z"]] = Field(default=["x", "y", "z"], min_length=1,
                                               max_length=MAX_AXES)
    interleave: bool = Field(True, description="cycles in passes over the axes (x y z x y z); "
                             "false: the paper's x x y y z z")
    k_contact: float = Field(6.0, ge=0.0, le=MAX_CONTACT_GAIN)


class ServoParams(_Strict):
    f_des_n: float = Field(1.0, gt=0.0, le=F_DES_SHARE_OF_CAP * MAX_CONTACT_FORCE_N)
    # m/s per newton of force error; with the foam's 0.3 mm/N at 250 Hz the force loop's gain
    # per tick is k / compliance x 4 ms = 0.67 at 0.05: beyond that it overshoots and rings
    k_stiff_m_s_n: float = Field(0.01, gt=0.0, le=0.05, description="Eq. 2 manipulation stiffness")
    max_force_n: float = Field(5.0, gt=0.0, le=MAX_CONTACT_FORCE_N)
    # the arm slides on without feedback this long: 1 s at the 0.05 m/s cap is 5 cm
    lost_contact_s: float = Field(0.3, gt=0.0, le=1.0)
    settle_s: float = Field(1.0, ge=0.0, le=30.0)

    @model_validator(mode="after")
    def _set_point_below_cap(self) -> ServoParams:
        limit = F_DES_SHARE_OF_CAP * self.max_force_n
        if self.f_des_n > limit:
            raise ValueError(f"f_des_n: {self.f_des_n:g} N is above {F_DES_SHARE_OF_CAP:g} x "
                             f"servo.max_force_n = {limit:g} N (allowed: 0 < value <= {limit:g} "
                             "N; raise max_force_n or lower f_des_n)")
        return self


class EstimatorParams(_Strict):
    # the laws' gradient steps are stable while gain x the largest eigenvalue of L stays under
    # 2 (ProcedureProfile._stable_laws); these bounds keep every figure finite on their own
    gamma_n: float = Field(2.0, gt=0.0, le=1000.0)
    beta_n: float = Field(0.99, gt=0.0, le=0.999)
    gamma_r: float = Field(1.5, gt=0.0, le=100.0)
    beta_r: float = Field(0.9, gt=0.0, le=0.999)
    update_every: int = Field(5, ge=1, le=1000, description="control ticks per online "
                              "estimator step")
    median_window: int = Field(15, ge=1, le=1000)  # filter windows in ticks: 4 s at 250 Hz
    derivative_window: int = Field(25, ge=1, le=1000)
    velocity_window: int = Field(10, ge=1, le=1000)
    max_rounds: int = Field(3, ge=1, le=10)
    settle_rad: float = Field(0.002, gt=0.0, le=0.1, description="rotation change that ends "
                              "the rounds")
    max_excitation_std_m: float = Field(
        2e-4, gt=0.0, le=0.01, description="warn if the data pin some translation direction "
        "worse")
    max_excitation_std_rad: float = Field(
        1e-3, gt=0.0, le=0.1, description="warn if the data pin some rotation direction worse")


class ExploreParams(_Strict):
    """When a primitive has seen enough: the noise part of the frame's 1-sigma each primitive
    aims for in its own directions (:mod:`tactcal.estimators.information`). Off: the paper's
    fixed sequence (every EP3 cycle, the whole EP2 square, rounds until the rotation settles)."""

    enabled: bool = True
    target_std_translation_m: float = Field(3e-4, gt=0.0, le=0.01, description="EP3 ends "
                                            "once the data pin the translation")
    target_std_rotation_rad: float = Field(1.2e-3, gt=0.0, le=0.1, description="EP2 ends once "
                                           "the data pin the rotation")
    # successive contact samples share their error (a centroid bias lasts while the contact
    # stays on a taxel): one sample per this time counts as independent
    correlation_s: float = Field(0.5, gt=0.0, le=10.0)
    ep2_min_goals: int = Field(1, ge=1, le=MAX_GOALS,
                               description="EP2 reaches at least this many goals")
    # active exploration (tactcal/exploration.py): EP3 chooses each roll and each slide of the
    # contact by the information it adds per second; off: EP3 rolls x y z in passes
    active: bool = True
    # EP1 ends once its trajectory gives the angle about the normal to this 1-sigma: enough
    # to steer what follows (the slides pin the rotation themselves)
    steer_angle_rad: float = Field(0.02, gt=0.0, le=0.2)
    # settle ends once the force is within this share of f_des for settle_steady_s (at the
    # latest after servo.settle_s)
    settle_tolerance: float = Field(0.15, gt=0.0, le=0.5)
    settle_steady_s: float = Field(0.1, ge=0.0, le=5.0)
    # the retreat backs the pad 2 cm off the tip at this speed (the paper's: 0.01 m/s)
    retreat_speed_m_s: float = Field(0.04, gt=0.0, le=0.05)


class VerifyParams(_Strict):
    """``tactcal verify``: the tests' motions and the verdict's thresholds (docs/verify.md)."""

    pivot_angle_rad: float = Field(0.2, gt=0.0, le=0.3, description="each pivot turns by +-this")
    pivot_quarter_s: float = Field(1.0, ge=0.2, le=30.0,
                                   description="time for each quarter 0 -> +a -> 0 ...")
    pivot_axes: list[str] = Field(default=["x", "y", "z"], min_length=1, max_length=MAX_AXES,
                                  description="tool-frame axes, e.g. x, y, z, x+y, -x+z")
    hold_s: float = Field(0.3, ge=0.05, le=10.0, description="still time before each pivot "
                          "and side")
    filter_samples: int = Field(25, ge=1, le=101, description="median over this many contacts")
    tracking_speed_m_s: float = Field(0.02, gt=0.0, le=0.05, description="mean speed on a side")
    # pass limits: beyond a few millimetres (degrees) a "pass" says nothing about a frame
    max_pivot_drift_mm: float = Field(0.2, gt=0.0, le=5.0)
    max_tracking_error_mm: float = Field(0.4, gt=0.0, le=5.0)
    max_chain_error_mm: float = Field(0.25, gt=0.0, le=5.0)
    # simulation only, against the true tool: wide enough to leave the verdict to the arm's
    # own checks, never so wide that a wrong tool on the pad's scale passes
    max_truth_translation_mm: float = Field(1.0, gt=0.0, le=100.0)
    max_truth_rotation_deg: float = Field(0.5, gt=0.0, le=90.0)

    @field_validator("pivot_axes")
    @classmethod
    def _axes(cls, v):  # pydantic validator
        for name in v:
            if not _AXIS_RE.match(name):
                raise ValueError(f"'{name}': an axis is x, y, z or a sum of them such as x+y or -x+z")
            terms = name.replace("-", "+-").split("+")
            if all(sum((t.lstrip("-") == a) * (-1 if t.startswith("-") else 1) for t in terms) == 0
                   for a in "xyz"):
                raise ValueError(f"'{name}': the terms cancel, so it is no direction")
        return v


class EdgeParams(_Strict):
    """``tactcal track-edge``: the edge-tracking servo and its bounds (docs/track-edge.md)."""

    speed_m_s: float = Field(0.01, gt=0.0, le=0.03, description="sliding speed along the edge")
    length_m: float = Field(0.08, gt=0.0, le=0.5, description="stop after tracing this length")
    min_length_m: float = Field(0.05, gt=0.0, le=0.5, description="a pass traces at least this")
    approach_max_m: float = Field(0.05, gt=0.0, le=0.1,
                                  description="approach along the normal at most this far")
    approach_speed_m_s: float = Field(0.005, gt=0.0, le=0.01,
                                      description="speed along the normal until the first touch")
    # a line of length L on the foam is some L / 8 mm times stiffer than a point: the point's
    # servo.k_stiff_m_s_n would overshoot and ring (k x stiffness x cycle must stay well under 1)
    k_stiff_m_s_n: float = Field(0.002, gt=0.0, le=0.05,
                                 description="Eq. 2 manipulation stiffness on the edge")
    k_offset: float = Field(4.0, ge=0.0, le=MAX_CONTACT_GAIN,
                            description="1/s, centring the line on the pad")
    k_angle: float = Field(3.0, ge=0.0, le=20.0, description="1/s, turning the line onto the "
                           "pad axis")
    max_turn_rate_rad_s: float = Field(0.3, gt=0.0, le=1.0, description="the turn about the "
                                       "normal at most this fast (the force servo keeps up)")
    filter_s: float = Field(0.03, ge=0.0, le=1.0, description="low-pass of the line features")
    fit_half_length_m: float = Field(0.025, gt=0.0, le=0.1,
                                     description="taxels this far along the line from the pad's "
                                     "centre enter the curve fit")
    end_margin_m: float = Field(0.012, ge=0.0, le=0.04,
                                description="the edge has ended when less than this of it is "
                                "left ahead of the pad's centre")
    max_turn_rad: float = Field(2.0, gt=0.0, le=3.2, description="the tool turns at most this "
                                "much about its normal")
    pad_axis: Literal["x", "y"] = Field("x", description="the pad axis the line is held on "
                                        "and slid along (+x or +y)")
    max_rms_mm: float = Field(0.5, gt=0.0, le=5.0, description="simulation: pass limit of the "
                              "traced points' RMS distance from the true edge")


class ObjectParams(_Strict):
    """The fixed object touched: a sphere-tipped point. No machined tip is sharper than a
    few hundredths of a millimetre and a "sharp" one is often rounded to 0.1-0.3 mm, so the
    default says 0.1 +- 0.1 mm; 0 and 0 claim an ideal point."""

    tip_radius_m: float = Field(1e-4, ge=0.0, le=0.01, description="nominal tip radius")
    tip_radius_std_m: float = Field(1e-4, ge=0.0, le=0.005, description="1-sigma of the radius")


class QualityParams(_Strict):
    """A frame is written only when its 1-sigma meets these in every direction."""

    # an honest covariance through an uncalibrated arm (kinematic_accuracy) is 0.2-0.3 mm
    max_std_translation_m: float = Field(5e-4, gt=0.0, le=0.01)
    max_std_rotation_rad: float = Field(3e-3, gt=0.0, le=0.1)


class ProcedureProfile(_Strict):
    name: str
    # the arm's commanded (or guided) time over a whole run, whatever its lists and durations
    # add up to: beyond it a safe stop (tactcal/run/loop.py); a calibration takes a few minutes
    max_robot_time_s: float = Field(1800.0, gt=0.0, le=3600.0, description="a run's robot time "
                                    "at most (calibrate, verify, track-edge)")
    servo: ServoParams = ServoParams()
    teach_in: TeachInParams = TeachInParams()
    ep1: EP1Params = EP1Params()
    ep2: EP2Params = EP2Params()
    ep3: EP3Params = EP3Params()
    estimators: EstimatorParams = EstimatorParams()
    explore: ExploreParams = ExploreParams()
    verify: VerifyParams = VerifyParams()
    edge: EdgeParams = EdgeParams()
    object: ObjectParams = ObjectParams()
    quality: QualityParams = QualityParams()

    @model_validator(mode="after")
    def _run_fits(self) -> ProcedureProfile:
        """The lists' planned robot time fits the whole run's: refused now, not after an hour."""
        ep3 = len(self.ep3.axes) * self.ep3.cycles_per_axis * self.ep3.period_s
        rounds = self.estimators.max_rounds
        pivots = len(self.verify.pivot_axes) * 4 * self.verify.pivot_quarter_s
        for key, what, planned in (("ep3", f"{rounds} rounds of EP3", rounds * ep3),
                                   ("verify", "the pivots", pivots)):
            if planned > self.max_robot_time_s:
                raise ValueError(f"{key}: {what} take {planned:g} s of robot time, more than "
                                 f"max_robot_time_s {self.max_robot_time_s:g} s (shorten the "
                                 "lists or cycles)")
        return self


# --------------------------------------------------------------------------- loading

_KINDS = {"robot": ("robots", RobotProfile), "sensor": ("sensors", SensorProfile),
          "procedure": ("procedures", ProcedureProfile)}


def joint_speed_bound(robot: RobotProfile) -> float:
    """The joints' speed a planned motion keeps to: the profile's, or a device family section's
    ``joint_speed_bound_rad_s`` where tighter (a controller's reduced-speed mode, whose driver
    holds every command to it)."""
    bound = robot.max_joint_velocity_rad_s
    for name in type(robot).model_fields:
        own = getattr(getattr(robot, name), "joint_speed_bound_rad_s", None)
        if isinstance(own, float):
            bound = min(bound, own)
    return bound


@functools.cache
def profile_model(kind: str) -> type[BaseModel]:
    """The model a ``kind`` profile is validated with: the core's, plus one field per device
    family section (``fri:``, ...) whose schema the family registers, so a typo inside a
    section is refused as anywhere else and ``profile.NAME`` is the section's settings."""
    from tactcal import registry

    _, base = _KINDS[kind]
    if kind == "procedure":
        return base
    fields: dict = {}
    for name, schema in registry.sections(kind).items():
        if name in base.model_fields:
            raise ProfileError(f"device family '{name}': its {kind} profile section would hide "
                               f"the core's key {name}")
        fields[name] = (schema, Field(default_factory=schema,
                                      description=f"the {name} device family's settings"))
    if not fields:
        return base
    return create_model(base.__name__, __base__=base, __module__=__name__, **fields)


def _moved(model: type[BaseModel]) -> dict:
    from tactcal import registry

    kind = next((k for k in ("robot", "sensor") if issubclass(model, _KINDS[k][1])), None)
    return registry.moved_keys(kind) if kind else {}


def validate_profile(kind: str, data: dict):
    """A profile's mapping (e.g. a recording's metadata) -> the validated profile."""
    return profile_model(kind).model_validate(data)


def _locate(kind: str, name_or_path: str) -> Path:
    folder, _ = _KINDS[kind]
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if path.exists() and not path.is_file():  # a directory, or a device such as /dev/zero
            raise ProfileError(f"{kind} profile {path}: not a regular file")
        if not path.is_file():
            raise ProfileError(f"{kind} profile: no such file {path}")
        return path
    builtin = resources.files("tactcal.profiles") / folder / f"{name_or_path}.yaml"
    if not builtin.is_file():
        raise ProfileError(
            f"{kind} profile '{name_or_path}': not a file and not built in "
            f"(built in: {', '.join(builtin_names(kind))})"
        )
    return Path(str(builtin))


def builtin_names(kind: str) -> list[str]:
    folder, _ = _KINDS[kind]
    return sorted(p.name[:-5] for p in (resources.files("tactcal.profiles") / folder).iterdir()
                  if p.name.endswith(".yaml"))


_UNITS = (("_m_s_n", "m/s/N"), ("_nm_rad", "Nm/rad"), ("_rad_s2", "rad/s^2"),
          ("_rad_s", "rad/s"), ("_m_s", "m/s"), ("_m_per_n", "m/N"), ("_mm", "mm"),
          ("_deg", "deg"), ("_rad", "rad"), ("_m", "m"), ("_n", "N"), ("_s", "s"))
_UNITLESS = {"gamma_n", "beta_n", "gamma_r", "beta_r"}  # the laws' gains: _n, _r are no units
_RANGE_ERRORS = ("greater_than", "greater_than_equal", "less_than", "less_than_equal",
                 "finite_number")
_KEY_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def _field(model: type[BaseModel], loc: tuple) -> tuple[str, object] | None:
    """(name, FieldInfo) of the field at ``loc`` (list indices skipped), or None."""
    info = None
    name = ""
    for part in loc:
        if isinstance(part, int):
            continue
        fields = getattr(model, "model_fields", None)
        if not fields or part not in fields:
            return None
        name, info = part, fields[part]
        ann = info.annotation
        model = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
    return (name, info) if info is not None else None


def allowed_range(model: type[BaseModel], loc: tuple) -> str:
    """``0 < value <= 20 N`` for the field at ``loc``, from its bounds; '' if it has none."""
    found = _field(model, loc)
    if found is None:
        return ""
    name, info = found
    lo = hi = ""
    for c in info.metadata:
        for attr, side, op in (("gt", "lo", "<"), ("ge", "lo", "<="), ("lt", "hi", "<"),
                               ("le", "hi", "<=")):
            v = getattr(c, attr, None)
            if v is not None:
                if side == "lo":
                    lo = f"{v:g} {op} "
                else:
                    hi = f" {op} {v:g}"
    if not (lo or hi):
        return ""
    unit = "" if name in _UNITLESS else next((u for suffix, u in _UNITS
                                              if name.endswith(suffix)), "")
    return f"{lo}value{hi}" + (f" {unit}" if unit and hi else "")


def _problem(model: type[BaseModel], err: ValidationError) -> tuple[tuple, str]:
    """The first error as (its key path, 'key: problem (allowed: range)')."""
    e = err.errors()[0]
    loc = tuple(e["loc"])
    msg = e["msg"].removeprefix("Value error, ")
    head = re.match(r"([A-Za-z_][A-Za-z0-9_]*): ", msg)
    if head and _field(model, (*loc, head.group(1))) is not None:
        # a check across fields names the field it refuses: make it the key
        loc, msg = (*loc, head.group(1)), msg[head.end():]
    moved = _moved(model) if e["type"] == "extra_forbidden" and len(loc) == 1 else {}
    if loc and loc[0] in moved:
        new, fam = moved[loc[0]]
        section = new.split(".", 1)[0]
        msg = f"moved: it is now {new}" + (
            f" (in the {section}: section of the {fam.name} device family, {fam.docs})"
            if "." in new and fam.docs else f" (in the {section}: section)" if "." in new else "")
    elif e["type"] == "extra_forbidden":
        parent = _field(model, loc[:-1]) if len(loc) > 1 else None
        section = parent[1].annotation if parent else model
        if isinstance(section, type) and issubclass(section, BaseModel):
            msg = f"not a known key (known here: {', '.join(section.model_fields)})"
    if e["type"] in _RANGE_ERRORS:
        rng = allowed_range(model, loc)
        if rng:
            value = e.get("input")
            # enough digits that a value just over a bound does not read as the bound itself
            shown = f"{value:.15g}" if isinstance(value, float) else str(value)
            msg = (f"must be a finite number (allowed: {rng})" if e["type"] == "finite_number"
                   else f"{shown} is out of range (allowed: {rng})")
    if e["type"] in ("too_long", "too_short"):
        ctx = e.get("ctx", {})
        bound = (f"at most {ctx.get('max_length')}" if e["type"] == "too_long"
                 else f"at least {ctx.get('min_length')}")
        msg = f"{ctx.get('actual_length')} entries, {bound} allowed"
    key = ".".join(str(p) for p in loc) or "(top level)"
    more = f" (+{err.error_count() - 1} more)" if err.error_count() > 1 else ""
    return loc, f"{key}: {msg}{more}"


def _first_error(path: Path, err: ValidationError, model: type[BaseModel] | None = None) -> str:
    if model is None:
        e = err.errors()[0]
        key = ".".join(str(p) for p in e["loc"]) or "(top level)"
        return f"{path}: {key}: {e['msg'].removeprefix('Value error, ')}"
    return f"{path}: {_problem(model, err)[1]}"


def _read_yaml(path: Path):  # any YAML value
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ProfileError(f"{path}: not a text file (not UTF-8 at byte {exc.start})") from None
    except OSError as exc:
        raise ProfileError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        return load_yaml(text)
    except YamlProblem as exc:
        raise ProfileError(f"{path}: not valid YAML: {exc}") from None


def load_profile(kind: str, name_or_path: str, overrides: dict | None = None,
                 set_options: list[str] | None = None):
    """Load and validate a profile; ``overrides`` is merged into the file's mapping.

    ``set_options``: the ``--set KEY=VALUE`` texts ``overrides`` came from, so that an
    error they cause names the option, not the file.
    """
    path = _locate(kind, name_or_path)
    data = _read_yaml(path)
    if not isinstance(data, dict):
        raise ProfileError(f"{path}: must be a YAML mapping of keys to values")
    file_data = data
    if overrides:
        data = _deep_merge(data, overrides)
    model = profile_model(kind)
    try:
        prof = model.model_validate(data)
    except ValidationError as err:
        loc, text = _problem(model, err)
        raise ProfileError(f"{_blame(model, path, file_data, loc, text, set_options)}: {text}"
                           ) from None
    if isinstance(prof, RobotProfile):
        object.__setattr__(prof, "_dir", path.parent)
        named = Path(name_or_path)
        if named.suffix in (".yaml", ".yml") or named.exists():
            object.__setattr__(prof, "_file", path)
    return prof


def _blame(model: type[BaseModel], path: Path, file_data: dict, loc: tuple, text: str,
           set_options: list[str] | None) -> str:
    """Who caused the error at ``loc``: the file, or the --set options that touch that key."""
    if not set_options:
        return str(path)
    try:
        model.model_validate(file_data)
    except ValidationError as err:
        if _problem(model, err)[1] == text:
            return str(path)  # the file alone has this very problem
    keys = {o: tuple(o.split("=", 1)[0].strip().split(".")) for o in set_options}

    def related(k: tuple, at: tuple) -> bool:
        n = min(len(k), len(at))
        return k[:n] == at[:n]

    named = ([o for o, k in keys.items() if related(k, loc)]
             or [o for o, k in keys.items() if related(k, loc[:-1])] or list(keys))
    return ", ".join(_option(o) for o in named)


def _deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _option(text: str) -> str:
    """An option as the operator typed it, kept on one line (and short: a value of thousands
    of characters is named by its start and its length)."""
    shown = text.encode("unicode_escape").decode("ascii")
    if len(shown) > 80:
        shown = f"{shown[:60]}... ({len(text)} characters)"
    return "--set " + shown


# what calibrate --replay re-runs reads of the procedure: the estimators, their stop rules,
# the object, the quality targets and teach-in's PCA window; the rest only shapes a motion the
# recording already holds
REESTIMATE_KEYS = ("estimators.", "explore.", "object.", "quality.", "teach_in.window_s",
                   "teach_in.min_travel_m")


def unused_on_reestimate(options: list[str]) -> list[str]:
    """The ``--set KEY=VALUE`` options a re-estimation would ignore (they change the motion)."""
    keys = [o.partition("=")[0].strip() for o in options]
    return [o for o, k in zip(options, keys, strict=True)
            if not any(k == r.rstrip(".") or k.startswith(r) for r in REESTIMATE_KEYS)]


def parse_override(text: str) -> dict:
    """``servo.f_des_n=1.5`` -> ``{'servo': {'f_des_n': 1.5}}`` (value parsed as YAML)."""
    if "=" not in text:
        raise ProfileError(f"{_option(text)}: expected KEY=VALUE, e.g. estimators.gamma_r=2.0")
    key, value = text.split("=", 1)
    parts = key.strip().split(".")
    if not all(_KEY_RE.fullmatch(p) for p in parts):
        raise ProfileError(f"{_option(text)}: '{key}' is not a key (dotted names such as "
                           "servo.f_des_n)")
    try:
        parsed = load_yaml(value)
    except YamlProblem as exc:
        raise ProfileError(f"{_option(text)}: the value is not valid YAML "
                           f"({str(exc).removeprefix('line 1: ')})") from None
    node: dict = {}
    cur = node
    for p in parts[:-1]:
        cur[p] = {}
        cur = cur[p]
    cur[parts[-1]] = parsed
    return node


def check_together(robot: RobotProfile, sensor: SensorProfile,
                   procedure: ProcedureProfile) -> None:
    """What one profile asks of another: refused before a run, with both names."""
    where = f"procedure profile '{procedure.name}' with sensor profile '{sensor.name}'"
    for col, row in procedure.ep2.corners_taxel:
        if not (0.0 <= col <= sensor.cols - 1 and 0.0 <= row <= sensor.rows - 1):
            raise ProfileError(f"{where}: ep2.corners_taxel: ({col:g}, {row:g}) is off the pad "
                               f"(allowed: 0 <= column <= {sensor.cols - 1}, "
                               f"0 <= row <= {sensor.rows - 1})")
    # a primitive asking more than the arm's bound would be clipped by the servo, silently
    # distorting the motion the stop rules count on
    arm = f"procedure profile '{procedure.name}' with robot profile '{robot.name}'"
    if procedure.ep3.amplitude_rad_s > robot.max_angular_speed_rad_s:
        raise ProfileError(f"{arm}: ep3.amplitude_rad_s: {procedure.ep3.amplitude_rad_s:g} rad/s "
                           f"is above the arm's max_angular_speed_rad_s "
                           f"{robot.max_angular_speed_rad_s:g}")
    for key, v in (("ep1.speed_m_s", procedure.ep1.speed_m_s),
                   ("ep2.speed_m_s", procedure.ep2.speed_m_s),
                   ("explore.retreat_speed_m_s", procedure.explore.retreat_speed_m_s)):
        if v > robot.max_linear_speed_m_s:
            raise ProfileError(f"{arm}: {key}: {v:g} m/s is above the arm's "
                               f"max_linear_speed_m_s {robot.max_linear_speed_m_s:g}")
    _check_stable_laws(procedure)
    if procedure.servo.f_des_n < sensor.min_contact_force_n:
        raise ProfileError(f"{where}: servo.f_des_n: {procedure.servo.f_des_n:g} N is below the "
                           f"sensor's min_contact_force_n {sensor.min_contact_force_n:g} N: the "
                           "contact would not count as one")


def _check_stable_laws(procedure: ProcedureProfile) -> None:
    """The online laws (tactcal/estimators) step ``x -= gamma (L x - b)``: stable while gamma
    times L's largest eigenvalue stays under 2. L sums ``v v^T / (1 + |v|^2)`` (EST2, v the
    sliding speed) and ``-[w]x^2`` (EST3, w the EP3 rate: eigenvalue |w|^2) with forgetting
    beta, so its eigenvalues are at most that over ``1 - beta``; beyond, the estimate and every
    joint command computed from it diverge. After the speeds' own checks: a too fast roll is
    named as such, not as a gain."""
    e = procedure.estimators
    v = max(procedure.ep1.speed_m_s, procedure.ep2.speed_m_s)
    w = procedure.ep3.amplitude_rad_s
    for key, gain, lam, speed in (
            ("gamma_n", e.gamma_n, v * v / (1.0 + v * v) / (1.0 - e.beta_n), f"{v:g} m/s"),
            ("gamma_r", e.gamma_r, w * w / (1.0 - e.beta_r), f"{w:g} rad/s")):
        if gain * lam >= 2.0:
            raise ProfileError(
                f"procedure profile '{procedure.name}': estimators.{key}: {gain:g} makes the "
                f"online law unstable at this profile's {speed} (allowed: {key} < "
                f"{2.0 / lam:.4g}; the limit falls as beta approaches 1)")


def load_robot(name_or_path: str) -> RobotProfile:
    return load_profile("robot", name_or_path)


def load_sensor(name_or_path: str) -> SensorProfile:
    return load_profile("sensor", name_or_path)


def load_procedure(name_or_path: str, overrides: list[str] | None = None) -> ProcedureProfile:
    merged: dict = {}
    for o in overrides or []:
        merged = _deep_merge(merged, parse_override(o))
    return load_profile("procedure", name_or_path, merged, set_options=list(overrides or []))
