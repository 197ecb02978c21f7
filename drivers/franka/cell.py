"""A simulated FR3 cell on franky-sim's MuJoCo: a world nobody on the project wrote.

franky-sim (Apache-2.0, the authors of franky) serves the libfranka network protocol over a
MuJoCo model of the FR3; our driver talks to it through pylibfranka exactly as to a robot. Into
its scene this module adds what a calibration needs, and nothing of tactcal's own world:

- the tool on the flange (``fr3_link8``: 0.107 m along joint 7's axis, Franka's flange frame)
  at the pose ``e_T_s`` the cell's world drew, carrying the pad: an 80 x 80 mm plate on a slide
  joint along the pad's normal, whose spring is the foam (``1 / compliance_m_per_n``);
- the tip, a 0.1 mm sphere fixed in the world a few centimetres in front of the pad; the pad
  and the tip collide with each other only (the gripper of franky-sim's model, which the tool
  replaces, keeps its mass but touches nothing);
- the simulated person, during teach-in (the robot in torque control) a hand on the tool: a
  spring of 300 N/m (as tactcal's own simulated hand, assumed) and a rotational spring whose
  set-point moves towards the tip at 3 cm/s (from 3-4 cm away) and stops once the pad feels 0.3 N;
- the module's image, rendered from MuJoCo's contact between pad and tip (its point in the
  pad's frame and its normal force; a Gaussian blob as the foam spreads it, per-taxel baseline
  and gain, noise, the profile's polarity), which the sensor family's emulator serves
  (``taxel_raw``, :class:`tactcal.devices.SimulatedPad`).

The truth is read from MuJoCo's model after the scene is built: the pose of the pad's body
against franky-sim's link 7 and the flange offset.

What franky-sim 1.0.4 does not simulate and this world supplies: the external wrench estimate
(``O_F_ext_hat_K``: it reports zero; here the tip's and the person's forces on the tool) and
the collision reflex (a force above set_collision_behavior's upper threshold ends the motion
with ``cartesian_reflex``, held until an error recovery). It reports ``O_T_EE`` at the
commanded joints; the driver does not use it (the flange comes from the measured joints).

``tactcal sim cell --robot-profile fr3`` runs it (drivers/franka/__init__.py declares it the
family's robot emulator); ``calibrate --sim --wire --robot-profile fr3`` starts that cell.
"""

from __future__ import annotations

import random
import sys
import threading
import time
import xml.etree.ElementTree as ET
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from tactcal.devices import EmulatorOptions, InputError, load_robot, load_sensor, reading_from_load

FLANGE_M = 0.107  # Franka: the flange frame F is 0.107 m along joint 7's axis
HAND_STIFFNESS_N_M = 300.0  # as tactcal.sim.world: a relaxed hand holding a tool (assumed)
HAND_ROT_STIFFNESS = 3.0  # N m / rad: the wrist keeps the tool's orientation
HAND_SPEED_M_S = 0.03  # a person's unhurried guiding
HAND_STOP_N = 0.3  # the person stops pushing once they feel this on the pad
TIP_RADIUS_M = 0.0001  # a needle point: a rounded tip of radius r biases the frame r along the normal
PAD_HALF_M = 0.04
PAD_THICK_M = 0.004
BLOB_SIGMA_M = 0.004
BUMP_S = 0.2  # how long a bump (emulator setting bump_at_s) pushes
# the module's thread must send on time beside MuJoCo's loop: hand it the interpreter lock
# often (by default every 5 ms)
SWITCH_INTERVAL_S = 0.0002
# libfranka's 41 error flags in the order of its research_interface Error enum (src/errors.cpp
# names them in that order): 7 is cartesian_reflex; the reflex test reads its name back
CARTESIAN_REFLEX = 7
MISSING = 'the simulated FR3 cell needs franky-sim and mujoco: pip install ".[franka-sim]"'


def draw_scene(seed: int) -> dict:
    """The tool and the tip offsets, from the seed (as tactcal's world draws them, its own rng)."""
    rng = np.random.default_rng([seed, 71])
    R = Rotation.random(random_state=rng).as_matrix()
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    e_T_s = make_T(R, d * rng.uniform(0.05, 0.15))
    return {"e_T_s": e_T_s, "tip_xy": rng.uniform(-0.006, 0.006, size=2),
            "standoff": float(rng.uniform(0.03, 0.04)), "tilt": rng.normal(size=3),
            "pad_rng": int(rng.integers(1 << 31))}


def make_T(R: Any, t: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    R, t = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ t)


def taxel_centres(sensor: Any) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of every taxel centre (rows, cols), m: the sensor frame (docs/architecture.md)."""
    j = (np.arange(sensor.cols) - (sensor.cols - 1) / 2.0) * sensor.pitch_m
    i = (np.arange(sensor.rows) - (sensor.rows - 1) / 2.0) * sensor.pitch_m
    return np.meshgrid(j, i)


def _f(v: Any) -> str:
    return " ".join(repr(float(x)) for x in np.ravel(v))


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


class FrankaCell:
    """franky-sim's FR3 with our tool, pad and tip, its server, and the pad on a pty."""

    def __init__(self, seed: int = 0, host: str | None = None, robot_profile: Any = "fr3",
                 sensor_profile: Any = "myrmex16", noise: bool = True,
                 e_T_s: np.ndarray | None = None) -> None:
        try:
            from franky_sim.mujoco_simulator import MujocoSimulator
        except ImportError:
            raise InputError(MISSING) from None

        self.robot_profile = (load_robot(robot_profile) if isinstance(robot_profile, str)
                              else robot_profile)
        self.sensor = load_sensor(sensor_profile) if isinstance(sensor_profile, str) \
            else sensor_profile
        self.scene = draw_scene(seed)
        if e_T_s is not None:  # the tool another world drew (calibrate --sim --wire)
            self.scene["e_T_s"] = np.array(e_T_s, float)
        self.seed = seed
        self.noise = noise
        home = np.array(self.robot_profile.home_q, float)
        self.sim = MujocoSimulator()
        self.sim.init()
        self.robot = self.sim.add_robot(initial_q=tuple(home))
        self._track_velocity(self.robot)
        self._build(home)
        self.host = host
        self.server: Any = None
        self.lock = threading.RLock()
        self._contact = (0.0, 0.0, 0.0)  # x, y in the pad frame (m), normal force (N)
        self._hand: dict | None = None
        self.steps = 0
        self.max_force_n = 0.0
        self.wrench = np.zeros(6)  # O_F_ext_hat_K as this world supplies it (see _sense)
        self.upper_force_n: float | None = None  # set_collision_behavior's, when one came
        self.reflex: str = ""  # the error flag of a reflex, until error recovery
        self.reflexes = 0
        # (s after the first motion started, N): a collision with the tool
        self.bump: tuple[float, float] | None = None
        self._t_motion: float | None = None
        self._pad_draws()

    # ------------------------------------------------------------------ the scene

    def _build(self, home: np.ndarray) -> None:
        from tactcal.devices import ArmModel

        wb = self.sim.worldbody
        link7 = next(b for b in wb.iter("body") if b.get("name") == "robot0_fr3_link7")
        hand = next(b for b in link7.iter("body") if b.get("name") == "robot0_hand")
        for g in hand.iter("geom"):  # the gripper the tool replaces: its mass, no contacts
            g.set("contype", "0")
            g.set("conaffinity", "0")
            g.set("rgba", "0 0 0 0")
        e_T_s = self.scene["e_T_s"]
        l7_T_s = make_T(np.eye(3), [0.0, 0.0, FLANGE_M]) @ e_T_s
        tool = ET.SubElement(link7, "body", name="tactcal_tool", pos=_f(l7_T_s[:3, 3]),
                             quat=_f(_quat_wxyz(l7_T_s[:3, :3])))
        ET.SubElement(tool, "inertial", pos="0 0 -0.01", mass="0.01", diaginertia="1e-6 1e-6 1e-6")
        # a visual strut from the flange to the pad (no contacts)
        f_in_s = inv_T(e_T_s)[:3, 3]
        ET.SubElement(tool, "geom", type="capsule", size="0.006", fromto=f"0 0 -0.006 {_f(f_in_s)}",
                      contype="0", conaffinity="0", rgba="0.3 0.3 0.3 1", mass="0")
        pad = ET.SubElement(tool, "body", name="tactcal_pad")
        ET.SubElement(pad, "inertial", pos=f"0 0 {-PAD_THICK_M / 2}", mass="0.02",
                      diaginertia="1e-5 1e-5 2e-5")
        k = 1.0 / self.sensor.compliance_m_per_n
        c = 2.0 * float(np.sqrt(k * 0.02))  # critically damped plate
        ET.SubElement(pad, "joint", name="tactcal_foam", type="slide", axis="0 0 1",
                      stiffness=repr(k), damping=repr(c), range="-0.01 0.001", limited="true",
                      armature="0", frictionloss="0")
        ET.SubElement(pad, "geom", name="tactcal_pad_geom", type="box",
                      size=f"{PAD_HALF_M} {PAD_HALF_M} {PAD_THICK_M / 2}",
                      pos=f"0 0 {-PAD_THICK_M / 2}", contype="0", conaffinity="0",
                      rgba="0.1 0.5 0.9 1", mass="0")
        # the tip: in front of the pad at the home pose (placed with our kinematics; the truth
        # is read back from MuJoCo), on a post behind it
        arm = ArmModel(self.robot_profile)
        g_T_s = arm.fk(home) @ e_T_s
        x, y = self.scene["tip_xy"]
        tip = (g_T_s @ np.array([x, y, self.scene["standoff"] + TIP_RADIUS_M, 1.0]))[:3]
        n = g_T_s[:3, 2]
        t = self.scene["tilt"] - (self.scene["tilt"] @ n) * n
        # the hand moves the pad towards the tip, along its normal and up to ~9 deg off it
        approach = n + 0.15 * t / max(np.linalg.norm(t), 1e-9)
        self.approach = approach / np.linalg.norm(approach)
        tb = ET.SubElement(wb, "body", name="tactcal_tip", pos=_f(tip))
        ET.SubElement(tb, "geom", name="tactcal_tip_geom", type="sphere", size=repr(TIP_RADIUS_M),
                      contype="0", conaffinity="0", rgba="0.9 0.2 0.2 1")
        ET.SubElement(tb, "geom", type="capsule", size="0.0015", fromto=f"0 0 0 {_f(0.05 * n)}",
                      contype="0", conaffinity="0", rgba="0.6 0.6 0.6 1")
        contact = self.sim.scene.find("contact")
        ET.SubElement(contact, "pair", geom1="tactcal_pad_geom", geom2="tactcal_tip_geom",
                      condim="3", friction="0.2 0.2 0.005 0.0001 0.0001", solref="0.002 1",
                      solimp="0.95 0.99 0.0005 0.5 2", margin="0")

    def _pad_draws(self) -> None:
        s = self.sensor
        rng = np.random.default_rng(self.scene["pad_rng"])
        shape = (s.rows, s.cols)
        self.baseline = rng.uniform(60.0, 160.0, size=shape) if self.noise else np.full(shape, 100.0)
        self.gain = 1.0 + (rng.uniform(-0.03, 0.03, size=shape) if self.noise else 0.0)
        self.units_per_n = (1.0 / s.newton_per_unit) * (1 + (rng.uniform(-0.05, 0.05)
                                                            if self.noise else 0.0))
        self.taxel_sigma = 3.0 if self.noise else 0.0
        self._x, self._y = taxel_centres(s)
        self._rng = np.random.default_rng(self.scene["pad_rng"] + 1)

    # ------------------------------------------------------------------ running

    def start(self) -> None:
        """Build MuJoCo's model, bind the robot server, hook the person and the pad in."""
        import mujoco
        from franky_sim.simulation_server import SimulationServer

        self.server = SimulationServer(self.sim, hostname_candidates=_hosts(self.host))
        self.server.init()  # binds, then builds the model (sim.start)
        m, d = self.sim.model, self.sim.data
        self.m, self.d = m, d
        self._mj = mujoco
        self.b_tool = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tactcal_tool")
        self.b_pad = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "tactcal_pad")
        self.b_l7 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "robot0_fr3_link7")
        self.g_pad = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "tactcal_pad_geom")
        self.g_tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "tactcal_tip_geom")
        self._f6 = np.zeros(6)
        mujoco.mj_forward(m, d)
        self._truth = self._read_truth()
        self.sim.register_pre_step_callback(lambda _s: self._person())
        self.sim.register_post_step_callback(lambda _s: self._sense())
        self._supply(self.server.robot_servers[0])

    @property
    def robot_url(self) -> str:
        return f"franka://{self.server.robot_servers[0].hostname}"

    def _read_truth(self) -> dict:
        m, d, mj = self.m, self.d, self._mj
        # the foam unloaded: franky-sim's warm-up let the pad sag under its own weight
        foam = m.jnt_qposadr[mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, "tactcal_foam")]
        d.qpos[foam] = 0.0
        d.qvel[m.jnt_dofadr[mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, "tactcal_foam")]] = 0.0
        mj.mj_forward(m, d)

        def pose(b: int) -> np.ndarray:
            return make_T(d.xmat[b].reshape(3, 3).copy(), d.xpos[b].copy())

        g_T_e = pose(self.b_l7) @ make_T(np.eye(3), [0.0, 0.0, FLANGE_M])
        e_T_s = inv_T(g_T_e) @ pose(self.b_pad)  # the foam at rest: its slide joint at 0
        tip = d.geom_xpos[self.g_tip].copy()
        return {"e_T_s": e_T_s.tolist(), "tip_world_m": tip.tolist(),
                "foam_compliance_m_per_n": self.sensor.compliance_m_per_n,
                "source": "franky-sim MuJoCo model (pad body against link 7 + 0.107 m)"}

    def truth(self) -> dict:
        return self._truth

    def _torque_mode(self) -> bool:
        # franky-sim keeps the server's mode private; a test world may read it
        rs = self.server.robot_servers[0]
        return rs._FrankaRobotServer__control_mode.value == "torque"

    def _person(self) -> None:
        d = self.d
        if self.bump is not None and self._t_motion is None and \
                self.server.robot_servers[0].current_motion_id:
            self._t_motion = float(d.time)
        t_bump = None if self._t_motion is None else self._t_motion + self.bump[0]
        if t_bump is not None and t_bump <= d.time < t_bump + BUMP_S:
            # something hits the tool: a collision the pad does not feel
            d.xfrc_applied[self.b_tool, :3] = -self.approach * self.bump[1]
            d.xfrc_applied[self.b_tool, 3:] = 0.0
            return
        if not self._torque_mode():
            self._hand = None
            d.xfrc_applied[self.b_tool] = 0.0
            return
        p = d.xpos[self.b_pad].copy()
        R = d.xmat[self.b_pad].reshape(3, 3)
        if self._hand is None:
            self._hand = {"h": p.copy(), "R": R.copy()}
        h = self._hand
        with self.lock:
            force = self._contact[2]
        # simulated seconds: the run's clock is the robot's (FrankaRobot.clock), so the person
        # keeps pace with the arm however slowly the simulation runs
        v_hand = np.zeros(3)
        if force < HAND_STOP_N:
            v_hand = self.approach * HAND_SPEED_M_S
            h["h"] = h["h"] + v_hand * self.m.opt.timestep
        v = np.zeros(6)
        self._mj.mj_objectVelocity(self.m, d, self._mj.mjtObj.mjOBJ_BODY, self.b_pad, v, 0)
        w, lin = v[:3], v[3:]
        # a spring with damping relative to the hand's own motion (it does not brake itself)
        F = HAND_STIFFNESS_N_M * (h["h"] - p) + 2.0 * np.sqrt(HAND_STIFFNESS_N_M * 2.0) * (
            v_hand - lin)
        err = Rotation.from_matrix(h["R"] @ R.T).as_rotvec()
        tau = HAND_ROT_STIFFNESS * err - 0.3 * w
        com = d.xipos[self.b_tool]
        d.xfrc_applied[self.b_tool, :3] = F
        d.xfrc_applied[self.b_tool, 3:] = tau + np.cross(p - com, F)

    def _sense(self) -> None:
        d = self.d
        self.steps += 1
        x = y = f = 0.0
        F = np.zeros(3)  # on the pad, world frame
        for i in range(d.ncon):
            c = d.contact[i]
            pair = (int(c.geom1), int(c.geom2))
            if set(pair) != {self.g_pad, self.g_tip}:
                continue
            self._mj.mj_contactForce(self.m, d, i, self._f6)
            f += float(self._f6[0])
            # the contact frame's force acts on geom2 (its first axis points from geom1 to 2)
            Fc = c.frame.reshape(3, 3).T @ self._f6[:3]
            F += Fc if pair[1] == self.g_pad else -Fc
            R = d.xmat[self.b_pad].reshape(3, 3)
            local = R.T @ (c.pos - d.xpos[self.b_pad])
            x, y = float(local[0]), float(local[1])
        self.max_force_n = max(self.max_force_n, f)
        # the external wrench an FR3 estimates: the tip's and the person's forces on the tool,
        # with their moment about the flange (franky-sim 1.0.4 reports zero)
        Fh = d.xfrc_applied[self.b_tool, :3]
        flange = d.xpos[self.b_l7] + d.xmat[self.b_l7].reshape(3, 3)[:, 2] * FLANGE_M
        tau = np.cross(d.xpos[self.b_pad] - flange, F) + np.cross(
            d.xipos[self.b_tool] - flange, Fh) + d.xfrc_applied[self.b_tool, 3:]
        wrench = np.concatenate([F + Fh, tau])
        with self.lock:
            self._contact = (x, y, f)
            self.wrench = wrench
        self._collision_reflex(float(np.linalg.norm(F + Fh)))

    def _collision_reflex(self, force_n: float) -> None:
        """What franky-sim does not simulate: the FR3's collision reflex. A force above the
        upper threshold of set_collision_behavior ends the running motion with a reflex."""
        rs = self.server.robot_servers[0]
        if self.upper_force_n is None or self.reflex or not rs.current_motion_id:
            return
        if force_n > self.upper_force_n:
            from franky_sim.franka_robot_protocol import BaseCommand, MoveStatus, RobotCommand

            self.reflex = "cartesian_reflex"
            self.reflexes += 1
            mid = rs.current_motion_id
            rs.stop_motion(send_preemption_signal=False)
            rs.reset_current_motion_id()
            BaseCommand.send_response(rs._tcp_socket, RobotCommand.kMove, mid,
                                      MoveStatus.kReflexAborted)

    def _track_velocity(self, robot: Any) -> None:
        """franky-sim's joint position control is a PD on the commanded position alone
        (kp (q_d - q) - kv dq): it trails a moving command by kv / kp = 0.1 s, which an FR3's
        joint impedance controller, fed the motion generator's velocity as well, does not. The
        command's own velocity is fed forward here (kp (q_d - q) + kv (dq_d - dq)), so that
        the servo meets the arm it was written for, not a 0.1 s lag."""
        state = {"q": None, "dq": np.zeros(7)}

        class Tracking(type(robot)):
            def joint_position_control(self, target_q: Any, has_new_command: bool = True) -> None:
                q = np.asarray(target_q, float)
                if has_new_command and state["q"] is not None:
                    state["dq"] = (q - state["q"]) / 1e-3
                elif not has_new_command:
                    state["dq"] = state["dq"] * 0.9  # no command this step: let it fade
                state["q"] = q
                super().joint_position_control(q, has_new_command)

            def _joint_position_control(self, target_q: np.ndarray) -> None:
                super()._joint_position_control(target_q + (self.kv / self.kp) * state["dq"])

        robot.__class__ = Tracking

    def _supply(self, rs: Any) -> None:
        """Hook this world's wrench, its collision thresholds and its reflex into franky-sim's
        robot server (subclasses made at run time: franky-sim keeps these parts private)."""
        from franky_sim.franka_robot_protocol import RobotCommand, RobotMode

        cell = self
        mapped = rs._FrankaServer__command_class_map
        base_cmd = mapped[RobotCommand.kSetCollisionBehavior]

        class CollisionBehavior(base_cmd):
            def handle(self, server: Any) -> None:
                cell.upper_force_n = float(min(self.upper_force_thresholds_nominal[:3]))
                super().handle(server)

        mapped[RobotCommand.kSetCollisionBehavior] = CollisionBehavior
        base_rec = mapped[RobotCommand.kAutomaticErrorRecovery]

        class Recovery(base_rec):
            def handle(self, server: Any) -> None:
                cell.reflex = ""  # only an operator's recovery clears it
                super().handle(server)

        mapped[RobotCommand.kAutomaticErrorRecovery] = Recovery

        class Server(type(rs)):
            @property
            def robot_state(self) -> Any:
                st = super().robot_state
                with cell.lock:
                    w = tuple(float(v) for v in cell.wrench)
                extra: dict = {"O_F_ext_hat_K": w, "K_F_ext_hat_K": w}
                if cell.reflex:
                    err = tuple(i == CARTESIAN_REFLEX for i in range(41))
                    # the wire's two flag sets: the current errors and the last motion's
                    # (franky-sim's current_errors / last_motion_errors are not sent)
                    extra.update(robot_mode=RobotMode.kReflex, errors=err, reflex_reason=err)
                return st.replace(**extra)

        rs.__class__ = Server

    def taxel_raw(self) -> np.ndarray:
        """The module's readings now, from the last MuJoCo step's contact."""
        with self.lock:
            x, y, f = self._contact
        img = self.baseline.copy()
        if f > 0.0:
            s2 = 2.0 * BLOB_SIGMA_M ** 2
            w = np.exp(-((self._x - x) ** 2 + (self._y - y) ** 2) / s2)
            img += self.gain * w * (f * self.units_per_n * self.sensor.pitch_m ** 2 / (np.pi * s2))
        if self.taxel_sigma > 0:
            img += self._rng.normal(0.0, self.taxel_sigma, img.shape)
        return reading_from_load(img, self.sensor)

    def run(self, stop: list, parent_pid: int = 0, duration_s: float = 0.0) -> None:
        from tactcal.devices import parent_alive

        end = time.monotonic() + duration_s if duration_s > 0 else float("inf")
        n = 0
        while not stop and time.monotonic() < end:
            self.server.run_once(True)
            n += 1
            if parent_pid and n % 500 == 0 and not parent_alive(parent_pid):
                break

    def stats(self) -> dict:
        return {"steps": self.steps, "sim_time_s": float(self.d.time),
                "max_contact_force_n": self.max_force_n, "reflexes": self.reflexes,
                "upper_force_threshold_n": self.upper_force_n}

    def close(self) -> None:
        if self.server is not None:
            self.server.cleanup()
            self.server = None


class FrankaEmulator:
    """The simulated FR3 cell as a :class:`tactcal.devices.Emulator`: franky-sim's server and
    MuJoCo stepping on a thread of the cell's process. ``world`` is the MuJoCo world, which
    the tactile module's emulator renders from and whose truth the cell reports."""

    def __init__(self, cell: FrankaCell) -> None:
        self.world = cell
        self._stop: list[int] = []
        self._thread = threading.Thread(target=self._run, name="franky-sim", daemon=True)
        self.error = ""
        self._thread.start()

    def _run(self) -> None:
        try:
            self.world.run(self._stop)
        except Exception as exc:  # the cell ends; closed says so
            self.error = f"{type(exc).__name__}: {exc}"

    @property
    def closed(self) -> bool:
        return not self._thread.is_alive()

    def truth(self) -> dict:
        return self.world.truth()

    def driver_url(self, lenient: bool = False, rt_priority: int = 0) -> str:
        return self.world.robot_url  # libfranka has no bound to loosen; it dials port 1337

    def describe(self) -> dict:
        return {"server": self.world.robot_url, "simulator": "franky-sim on MuJoCo",
                "cycle_s": 0.001}

    def stats(self) -> dict:
        return {**self.world.stats(), **({"error": self.error} if self.error else {})}

    def stop(self) -> None:
        self._stop.append(1)
        self._thread.join(timeout=5.0)
        self.world.close()


def start_robot_emulator(world: Any, profile: Any, options: EmulatorOptions) -> FrankaEmulator:
    """The family's robot emulator (:attr:`tactcal.devices.Family.robot_emulator`): the FR3 on
    franky-sim's MuJoCo, with the tool ``world`` drew (its truth is read back from MuJoCo).
    libfranka runs at 1 kHz whatever ``options.cycle_s`` says; it always dials TCP port 1337,
    so the server binds to ``options.bind``'s host (a free one of 127/8 for 127.0.0.1)."""
    bump = _bump(options.settings)
    host, port = options.bind
    if port not in (0, 1337):
        raise InputError(f"--bind {host}:{port}: libfranka always dials port 1337 (give port 0)")
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    # the scene's own draws (the tip's place, the pad's taxels) follow the world's seed through
    # its generator; the tool is the world's, so calibrate --sim --wire reports against it
    seed = int(world.rng.integers(1 << 31))
    cell = FrankaCell(seed, None if host == "127.0.0.1" else host, profile, world.sensor,
                      world.noise_name != "none", e_T_s=world.e_T_s)
    cell.bump = bump
    cell.start()
    return FrankaEmulator(cell)


def _bump(settings: Any) -> tuple[float, float] | None:
    """``bump_at_s`` (simulated s after the first motion started) and ``bump_force_n``
    (default 60 N): a collision with the tool for 0.2 s, as the reflex test needs one
    (``sim cell --emulator-set robot.KEY=VALUE``)."""
    unknown = set(settings) - {"bump_at_s", "bump_force_n"}
    if unknown:
        raise InputError(f"the simulated FR3 has no setting {', '.join(sorted(unknown))} (it "
                         "has bump_at_s, bump_force_n)")
    if "bump_at_s" not in settings:
        return None
    try:
        at, force = float(settings["bump_at_s"]), float(settings.get("bump_force_n", 60.0))
    except ValueError:
        raise InputError("bump_at_s / bump_force_n: expected numbers") from None
    if not (0.0 <= at < 1e6 and 0.0 < force <= 200.0):
        raise InputError("bump_at_s must be >= 0 s, bump_force_n 0..200 N")
    return at, force


def _hosts(host: str | None):
    """Where the robot server binds (libfranka always dials TCP 1337): the given address, or
    random ones of 127.0.0.0/8, so runs side by side do not meet."""
    if host:
        yield host
        return
    r = random.Random()
    while True:
        yield f"127.{r.randrange(1, 255)}.{r.randrange(0, 256)}.{r.randrange(1, 255)}"
