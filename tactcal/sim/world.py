"""The simulated world: an arm, a tool with a hidden true transform, a sharp tip, a taxel pad.

Everything here may know the truth; nothing here is imported by the
estimators. Drivers (in-process, or the emulated KRC and sensor on the wire)
hand out only what hardware would: measured joint angles and raw taxel
images.

Physics, kept simple but honest:
- the arm follows its joint command through a first-order lag (realistic
  noise) or exactly; in GRAVITY mode a simulated person guides it instead;
- the object is a fixed point (a sharp tip) in the world (harsh: a sphere);
- the pad is foam: the tip indents it by ``compliance * force``; the force is
  linear in the indentation; the taxels see a Gaussian pressure blob around
  the tip, in load units on top of a per-taxel baseline, with noise, quantised to 12 bits
  and sent the way the sensor profile's ``reading`` says (myrmex16: falling, an unloaded
  taxel near full scale, a press lowering it);
- the tip off the 80 x 80 mm pad (or behind it) gives no pressure at all.

``harsh`` noise is ``realistic`` and what our estimators do not model (see
:mod:`tactcal.sim.harsh`): an arm that is not its URDF, a rounded tip, a
grasp that may slip, non-linear foam with hysteresis, dead and hot taxels,
jitter in the sensor's latency. ``truth()`` says what was drawn.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from tactcal.devices import ControlMode
from tactcal.frames import exp_so3, inv_T, make_T
from tactcal.kinematics import ArmModel
from tactcal.perception.tactile import reading_from_load, taxel_centres
from tactcal.profile import ObjectParams, RobotProfile, SensorProfile
from tactcal.sim.arm_errors import TrueArm, flange_error
from tactcal.sim.foam import Foam, FoamParams
from tactcal.sim.grasp import Grasp, SlipPlan
from tactcal.sim.harsh import LATENCY_MAX_S, HarshDraws, draw_harsh, keep_only, parse_effects
from tactcal.sim.taxel_faults import apply_to_pad
from tactcal.warmup import warm_up

NOISE_MODELS = ("none", "paper", "realistic", "harsh")  # and harsh:EFFECT,... (sim.harsh)
HISTORY_STEPS = 24  # arm states kept for a frame sampled before it arrives (latency, delay)
# the default estimators.velocity_window (10) takes its least-squares slope over 5 samples
# each side: white position noise sigma_p gives slope noise sigma_p / (dt sqrt(sum i^2))
PAPER_SLOPE_HALF = 5


def flange_position_sigma(velocity_sigma_m_s: float, cycle_s: float,
                          half: int = PAPER_SLOPE_HALF) -> float:
    """The white flange-position noise (m) whose least-squares slope over ``2 half + 1``
    samples ``cycle_s`` apart has a standard deviation of ``velocity_sigma_m_s``."""
    return velocity_sigma_m_s * cycle_s * float(np.sqrt(2 * sum(i * i for i in range(1, half + 1))))


# a hand holding a tool on a contact, end-point stiffness. Postural measurements (a robot
# displaces the held hand and reads the restoring force: Shadmehr and Mussa-Ivaldi 1993,
# Krutky et al. 2009) give some hundreds of N/m for a relaxed arm; 300 is assumed, the soft
# end, as a person lets the arm take over. No figure from those papers' tables was at hand.
HAND_STIFFNESS_N_M = 300.0


@dataclass(frozen=True)
class NoiseModel:
    taxel_sigma: float  # taxel units, per frame
    baseline: tuple[float, float]  # per-taxel unloaded load (from the scale's unloaded end), uniform
    gain_spread: float  # relative per-taxel gain error
    encoder_sigma: float  # rad
    lag_s: float  # arm's response to joint commands
    compliance_error: float  # relative error of the profile's foam compliance
    force_gain_error: float  # relative error of the profile's newton_per_unit
    tremor_m_s: float  # hand tremor during teach-in
    tilt_max_rad: float  # how far off the normal the person pushes
    harsh: bool = False  # and the effects of tactcal.sim.harsh
    # the paper's model (Table I): N(0, this) on the flange velocity the online estimators
    # take. Made as hardware would make it: white noise on the measured flange position
    # (through the joints), of the size that gives this velocity noise over the estimators'
    # slope window (PAPER_SLOPE_HALF samples each side of one tick)
    velocity_sigma_m_s: float = 0.0


def noise_model(name: str) -> NoiseModel:
    """The noise model a ``--sim-noise`` value names (``harsh:EFFECT,...`` too); ValueError."""
    if parse_effects(name) is not None:
        return NoiseModel(3.0, (60.0, 160.0), 0.03, 2e-5, 0.006, 0.05, 0.05, 0.004, 0.2, True)
    if name == "realistic":
        return NoiseModel(3.0, (60.0, 160.0), 0.03, 2e-5, 0.006, 0.05, 0.05, 0.004, 0.2)
    if name in ("none", "paper"):
        return NoiseModel(0.0, (100.0, 100.0), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2,
                          velocity_sigma_m_s=0.001 if name == "paper" else 0.0)
    raise ValueError(f"noise model '{name}': choose one of {', '.join(NOISE_MODELS)}")


def draw_tool(rng: np.random.Generator) -> np.ndarray:
    """A true ``e_T_s``: any rotation, translation 3-25 cm in any direction."""
    R = Rotation.random(random_state=rng).as_matrix()
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    return make_T(R, d * rng.uniform(0.03, 0.25))


class SimWorld:
    """The simulated robot cell. Hold ``lock`` around calls from other threads."""

    def __init__(self, robot: RobotProfile, sensor: SensorProfile, seed: int = 0,
                 noise: str = "realistic", true_tool: np.ndarray | None = None,
                 tip: ObjectParams | None = None) -> None:
        """``tip``: the procedure profile's object (the harsh world draws its radius from it)."""
        # the simulated person's IK is compiled, not in the first step that needs it; the
        # world needs no online estimator
        warm_up(later=True)
        self.lock = threading.RLock()
        self.noise_name = noise
        self.noise = noise_model(noise)
        self.rng = np.random.default_rng(seed)
        rng = np.random.default_rng([seed, 1])  # scene draws, independent of the noise stream
        self.arm = ArmModel(robot)  # the URDF: the simulated person's model, and the truth
        self.sensor = sensor
        self.n_joints = self.arm.n
        e_T_s = draw_tool(rng) if true_tool is None else np.array(true_tool, float)
        # harsh: from streams of its own, so realistic draws nothing more and stays as it was
        self.harsh: HarshDraws | None = None
        self._frame_rng: np.random.Generator | None = None
        self._true_arm = self.arm  # what the world's flange pose comes from
        self.tip_radius = 0.0
        slip = SlipPlan("none")
        self.harsh_effects = parse_effects(noise) or ()
        if self.noise.harsh:
            self.harsh = keep_only(
                draw_harsh(robot, sensor, tip or ObjectParams(), self.n_joints,
                           sensor.compliance_m_per_n, np.random.default_rng([seed, 2])),
                self.harsh_effects)
            self._frame_rng = np.random.default_rng([seed, 3])
            self._true_arm = TrueArm(robot, self.harsh.kinematics)
            self.tip_radius = self.harsh.tip_radius_m
            slip = self.harsh.slip
        self.grasp = Grasp(e_T_s, slip)
        # the paper's velocity noise, as position noise on the flange; a stream of its own
        self._flange_sigma = flange_position_sigma(self.noise.velocity_sigma_m_s, robot.cycle_s)
        self._flange_rng = np.random.default_rng([seed, 4])
        self.q = np.array(robot.home_q, float)
        self._q_cmd = self.q.copy()
        self.mode = ControlMode.MONITOR
        self.time = 0.0
        # for a sensor sampling on its own clock while the world is stepped in real time
        self.stepped_at: float | None = None  # time.monotonic() of the last step
        self._dq = np.zeros(self.n_joints)  # joint velocity over the last step
        self._dt = 0.0
        self._hist_t = np.full(HISTORY_STEPS, -np.inf)  # past arm states, for latency
        self._hist_q = np.tile(self.q, (HISTORY_STEPS, 1))
        # the object: a tip in front of the pad, a little off its centre (a sphere's centre)
        g_T_s = self._true_arm.fk(self.q) @ e_T_s
        off = rng.uniform(-0.006, 0.006, size=2)
        standoff = rng.uniform(0.02, 0.035)
        self.tip = (g_T_s @ np.array([off[0], off[1], standoff, 1.0]))[:3]
        # the person's push: the pad's normal tilted by up to tilt_max
        axis = rng.normal(size=3)
        axis -= axis @ g_T_s[:3, 2] * g_T_s[:3, 2]
        tilt = rng.uniform(0.3, 1.0) * self.noise.tilt_max_rad
        self._push_dir = exp_so3(axis / np.linalg.norm(axis) * tilt) @ g_T_s[:3, 2]
        self._tremor = np.zeros(3)
        # the pad (harsh: its real pitch off the profile's)
        self._x, self._y = taxel_centres(sensor)
        if self.harsh is not None and self.harsh.pitch_rel_error:
            self._x = self._x * (1.0 + self.harsh.pitch_rel_error)
            self._y = self._y * (1.0 + self.harsh.pitch_rel_error)
        n = self.noise
        self.baseline = rng.uniform(*n.baseline, size=(sensor.rows, sensor.cols))
        self.gain = 1.0 + rng.uniform(-n.gain_spread, n.gain_spread, size=self.baseline.shape)
        self.compliance = sensor.compliance_m_per_n * (1 + rng.uniform(-1, 1) * n.compliance_error)
        self.units_per_n = (1.0 / sensor.newton_per_unit) * (
            1 + rng.uniform(-1, 1) * n.force_gain_error)
        self.blob_sigma = 0.004
        self._noise_scale: np.ndarray | None = None
        # the hand's share of the tool's motion along the normal, in series with the foam
        self._hand_share = (HAND_STIFFNESS_N_M * self.compliance
                            / (1.0 + HAND_STIFFNESS_N_M * self.compliance))
        foam = FoamParams(self.compliance, self.blob_sigma)
        if self.harsh is not None:
            foam = replace(self.harsh.foam, compliance_m_per_n=self.compliance,
                           sigma0_m=self.blob_sigma)
            self.baseline, self.gain, self._noise_scale = apply_to_pad(
                self.harsh.taxels, self.baseline, self.gain)
        self.foam = Foam(foam)
        self._half = np.array(sensor.size_m) / 2.0
        if self.harsh is not None:
            self._half = self._half * (1.0 + self.harsh.pitch_rel_error)
        self._slide_p: np.ndarray | None = None  # the contact on the pad at the last step

    @property
    def e_T_s(self) -> np.ndarray:
        """The true tool: the grasp before any slip (what a calibration is judged against)."""
        return self.grasp.e_T_s0

    def flange_pose(self, q: np.ndarray | None = None) -> np.ndarray:
        """The real flange pose (truth) with the encoders at ``q`` (default: now)."""
        return self._true_arm.fk(self.q if q is None else q)

    # ------------------------------------------------------------------ the arm

    def set_mode(self, mode: ControlMode) -> None:
        self.mode = mode
        self._dq = np.zeros(self.n_joints)
        self._q_cmd = self.q.copy()  # any new mode starts holding where the arm is

    def set_command(self, q: np.ndarray) -> None:
        if self.mode is ControlMode.POSITION:
            self._q_cmd = np.array(q, float)

    def commanded_q(self) -> np.ndarray:
        return self._q_cmd.copy()

    def measured_q(self) -> np.ndarray:
        s = self.noise.encoder_sigma
        q = self.q + (self.rng.normal(0.0, s, self.n_joints) if s > 0 else 0.0)
        if self._flange_sigma > 0:  # joints that put the flange off by a white N(0, sigma) shift
            _, J = self.arm.fk_jacobian(q)
            shift = np.concatenate([self._flange_rng.normal(0.0, self._flange_sigma, 3),
                                    np.zeros(3)])
            q = q + np.linalg.lstsq(J, shift, rcond=None)[0]
        return q

    def step(self, dt: float) -> None:
        q0 = self.q
        if self.mode is ControlMode.POSITION:
            lag = self.noise.lag_s
            a = 1.0 if lag <= 0 else 1.0 - np.exp(-dt / lag)
            self.q = self.q + a * (self._q_cmd - self.q)
        elif self.mode is ControlMode.GRAVITY:
            self._person(dt)
            self._q_cmd = self.q.copy()
        self.time += dt
        self._dq = (self.q - q0) / dt if dt > 0 else np.zeros(self.n_joints)
        self._dt = dt
        self.stepped_at = time.monotonic()
        if self.harsh is not None:
            self._harsh_step(dt)

    def _harsh_step(self, dt: float) -> None:
        """The state the harsh world carries from step to step: the arm's recent past (for
        the sensor's latency), the foam's hysteresis, the grasp's slip."""
        self._hist_t = np.roll(self._hist_t, -1)
        self._hist_q = np.roll(self._hist_q, -1, axis=0)
        self._hist_t[-1], self._hist_q[-1] = self.time, self.q
        p = self.tip_in_sensor()
        depth = self._depth(p)
        force = self.foam.force(depth) if depth > 0 else 0.0
        if depth > 0 and self._slide_p is not None and dt > 0:
            before = self.grasp.e_T_s
            self.grasp.update(self.time, dt, (p[:2] - self._slide_p) / dt, force)
            if self.grasp.e_T_s is not before:  # the pad moved under the tip: not a slide
                p = self.tip_in_sensor()
                depth = self._depth(p)
        self._slide_p = p[:2].copy() if depth > 0 else None
        self.foam.update(depth, dt)

    def _person(self, dt: float) -> None:
        """A person pushes the pad towards the tip until they feel the contact."""
        n = self.noise
        # tremor: a low-passed random velocity, a few Hz
        a = np.exp(-dt / 0.08)
        self._tremor = a * self._tremor + np.sqrt(1 - a * a) * self.rng.normal(0, n.tremor_m_s, 3)
        force = self.contact_force()
        speed = 0.0 if force > 0.3 else min(0.02, 0.01 + 0.5 * self.time * 0.02)
        v = speed * self._push_dir + self._tremor
        if force > 0.0:
            # against the tip a hand is a spring, not a stage: along the pad's normal the tool
            # moves by the hand's share of the stiffness in series with the foam's (a rigid
            # hand pressed its tremor's millimetre into the foam: 4-21 N within 1.5 s, and
            # the arm switching to position control over FRI takes 0.5 s)
            n_g = self._sensor_pose()[:3, 2]
            v = v - (1.0 - self._hand_share) * float(v @ n_g) * n_g
        dq = self.arm.ik_velocity(self.q, np.concatenate([v, np.zeros(3)]))
        # a hand moves the arm up to its physical (URDF) limits: the margin inside them is
        # tactcal's own, which only its commands keep
        self.q = np.clip(self.q + dq * dt, self.arm.model.lowerPositionLimit,
                         self.arm.model.upperPositionLimit)

    # ------------------------------------------------------------------ the contact

    def _sensor_pose(self, q: np.ndarray | None = None) -> np.ndarray:
        """The pad's true pose (``g_T_s``) with the arm at ``q`` (default: its state) and the
        tool where it is in the hand now."""
        return self._true_arm.fk(self.q if q is None else q) @ self.grasp.e_T_s

    def tip_in_sensor(self, q: np.ndarray | None = None) -> np.ndarray:
        """The tip (a sphere's centre) in the sensor frame (truth), with the arm at ``q``
        (default: its state) and the tool where it is in the hand now."""
        return (inv_T(self._sensor_pose(q)) @ np.append(self.tip, 1.0))[:3]

    def _depth(self, p: np.ndarray) -> float:
        """How deep the tip presses the foam with its centre at ``p`` (sensor frame), 0 off
        the pad, behind it or through it; a sphere meets the pad one radius from its centre."""
        depth = self.tip_radius - p[2]
        if depth <= 0 or np.any(np.abs(p[:2]) > self._half) or depth >= 0.01:
            return 0.0
        return float(depth)

    def contact_force(self) -> float:
        depth = self._depth(self.tip_in_sensor())
        return self.foam.force(depth) if depth > 0 else 0.0

    def taxel_raw(self) -> np.ndarray:
        """The pad's raw 12-bit readings, grid order (rows, cols)."""
        return self._render(self.q)

    def taxel_sample(self) -> tuple[np.ndarray, float]:
        """A frame arriving now, and the world time it was sampled at (the sensor's stamp).

        Without latency jitter (all but harsh) it was sampled now. The harsh world's frame
        is a drawn latency old: the pad as the arm was then; and with a sensor delay it shows
        the pad as it was that much before its stamp.
        """
        if self.harsh is None:
            return self._render(self.q), self.time
        h = self.harsh
        latency = min(LATENCY_MAX_S, h.latency_base_s
                      + self._frame_rng.exponential(h.latency_jitter_mean_s))
        t = self.time - latency
        return self._render(self._q_at(t - h.sensor_delay_s)), t

    def _q_at(self, t: float) -> np.ndarray:
        """The encoder angles at world time ``t``, interpolated in the recent past."""
        ts = self._hist_t
        k = int(np.searchsorted(ts, t))
        if k <= 0 or not np.isfinite(ts[k - 1]):
            return self._hist_q[k].copy() if k < len(ts) and np.isfinite(ts[k]) else self.q.copy()
        if k >= len(ts):
            return self.q.copy()
        a = (t - ts[k - 1]) / (ts[k] - ts[k - 1])
        return self._hist_q[k - 1] + a * (self._hist_q[k] - self._hist_q[k - 1])

    def taxel_raw_at(self, wall_time: float) -> np.ndarray:
        """The readings of a sensor sampling at ``wall_time`` (``time.monotonic``) on its own
        clock, while the world is stepped in real time (the emulated KRC, every cycle).

        The arm moves on between two steps, so the pad is rendered for it where it is at that
        instant: moved on from the last step along that step's joint velocity (by at most a
        step either way), not held where the step left it. A held world would show a sensor
        sampling mid-cycle the arm of up to a cycle before the instant its timestamp names.
        """
        q = self.q
        if self.stepped_at is not None and self._dt > 0:
            ahead = min(self._dt, max(-self._dt, wall_time - self.stepped_at))
            q = q + self._dq * ahead
        return self._render(q)

    def _render(self, q: np.ndarray) -> np.ndarray:
        p = self.tip_in_sensor(q)
        depth = self._depth(p)
        img = self.baseline.copy()
        if depth > 0:
            force = self.foam.force(depth)
            units = force * self.units_per_n
            s2 = 2.0 * self.foam.sigma(force) ** 2
            w = np.exp(-((self._x - p[0]) ** 2 + (self._y - p[1]) ** 2) / s2)
            img += self.gain * w * (units * self.sensor.pitch_m**2 / (np.pi * s2))
        if self.noise.taxel_sigma > 0:
            noise = self.rng.normal(0.0, self.noise.taxel_sigma, img.shape)
            img += noise if self._noise_scale is None else noise * self._noise_scale
        if self.harsh is not None and self.harsh.mirror:  # the module wired the other way
            img = img[::-1] if self.harsh.mirror == "rows" else img[:, ::-1]
        return reading_from_load(img, self.sensor)  # the profile's polarity: falling for myrmex16

    # ------------------------------------------------------------------ truth, for reports only

    def truth(self) -> dict:
        """What the world is, for reports only: the true tool (before any slip), the tip, and
        in the harsh world everything it drew (and what of the slip has happened so far)."""
        out = {"e_T_s": self.e_T_s.tolist(), "tip_world_m": self.tip.tolist(),
               "foam_compliance_m_per_n": self.compliance, "noise": self.noise_name}
        if self.harsh is not None:
            h = self.harsh
            home = np.array(self.arm.profile.home_q, float)
            d_m, d_rad = flange_error(self.arm, self._true_arm, home)
            out["harsh"] = {
                "effects": list(self.harsh_effects),
                "kinematics": h.kinematics.summary(),
                "flange_error_home_m": d_m, "flange_error_home_rad": d_rad,
                "tip_radius_m": h.tip_radius_m, "slip": self.grasp.summary(),
                "foam": self.foam.p.summary(), "taxels": h.taxels.summary(),
                "latency_base_s": h.latency_base_s,
                "latency_jitter_mean_s": h.latency_jitter_mean_s,
                "latency_max_s": LATENCY_MAX_S,
                "sensor_delay_s": h.sensor_delay_s, "pitch_rel_error": h.pitch_rel_error,
                "mirror": h.mirror,
            }
        return out
