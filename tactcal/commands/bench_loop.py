"""``tactcal bench loop``: the control tick's compute time, and answers on time on the wire.

Part one times a representative control tick (features of a 16 x 16 image,
FK and Jacobian, the online estimators, the servo's twist, damped least
squares and the bounded joint command). Part two runs that tick inside the
cycle of the robot family's emulator in a separate process (as a robot controller is a
separate machine) at the chosen cycle, in command mode, and reports the share of answers the
emulator received on time, as it counts them.
"""

from __future__ import annotations

import gc
import os
import time

import numpy as np
import typer
from rich.table import Table
from rich.text import Text

from tactcal import completion
from tactcal.cli import bench_app
from tactcal.commands.common import print_json
from tactcal.console import plain_console
from tactcal.errors import DeviceError, InputError, SafetyStop

GOAL_TICK_P99_S = 0.25e-3
GOAL_ON_TIME = 0.999


class ControlTick:
    """One tick of the calibration's inner loop, over synthetic but realistic inputs."""

    def __init__(self, robot_profile, sensor_profile, procedure) -> None:
        from tactcal.estimators.capture import Capture
        from tactcal.estimators.pipeline import CalibrationEstimator
        from tactcal.kinematics import ArmModel
        from tactcal.perception.tactile import FeatureExtractor, taxel_centres
        from tactcal.run.servo import ServoGoal, TactileServo

        self.arm = ArmModel(robot_profile)
        self.features = FeatureExtractor(sensor_profile)
        self.servo = TactileServo(self.arm, robot_profile, procedure.servo)
        self.capture = Capture(sensor_profile)
        self.est = CalibrationEstimator(sensor_profile, procedure.estimators, procedure.teach_in,
                                        capture=self.capture)
        self.capture.begin("ep2")
        self.est.begin("ep2")
        self.goal = ServoGoal(c_goal=np.zeros(2), k_c=procedure.ep2.k_contact)
        # a pressure blob circling 1 mm around the pad's centre, at about the desired force
        x, y = taxel_centres(sensor_profile)
        units = procedure.servo.f_des_n / sensor_profile.newton_per_unit
        self.images = []
        for a in np.linspace(0, 2 * np.pi, 64, endpoint=False):
            w = np.exp(-((x - 1e-3 * np.cos(a)) ** 2 + (y - 1e-3 * np.sin(a)) ** 2) / 3.2e-5)
            self.images.append((units * w / w.sum()).astype(np.float32))
        self.e_R_s = np.eye(3)
        self.r_es = np.array([0.0, 0.0, 0.1])
        self.k = 0

    def reset(self, q: np.ndarray) -> None:
        self.servo.reset(q)

    def __call__(self, t: float, q: np.ndarray, dt: float) -> np.ndarray:
        self.k += 1
        contact = self.features(self.images[self.k % 64])
        g_T_e, J = self.arm.fk_jacobian(q)
        self.capture.observe(t, g_T_e, contact)  # as the observation path: capture, then steer
        self.est.observe(t, g_T_e, contact)
        tw = self.servo.twist(g_T_e, self.e_R_s, self.r_es, contact, self.goal)
        return self.servo.step(J, tw, dt)


def _percentiles(x: np.ndarray) -> dict:
    return {"n": int(x.size), "median_ms": float(np.median(x) * 1e3),
            "p99_ms": float(np.percentile(x, 99) * 1e3), "max_ms": float(x.max() * 1e3)}


def time_ticks(tick: ControlTick, q0: np.ndarray, n: int,
               dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Wall-clock and CPU time of ``n`` ticks (CPU time leaves out preemption by others)."""
    tick.reset(q0)
    wall, cpu = np.empty(n), np.empty(n)
    q = q0.copy()
    for i in range(n):
        c0 = time.thread_time()
        t0 = time.perf_counter()
        q = tick(i * dt, q, dt)
        wall[i] = time.perf_counter() - t0
        cpu[i] = time.thread_time() - c0
    return wall, cpu


def live(tick: ControlTick, profile, profile_arg: str, sensor_arg: str, cycle_s: float,
         duration: float, rt_priority: int = 0, family: str | None = None) -> dict:
    """The tick inside the cycle of the robot family's emulator, the emulator in another
    process (``tactcal sim cell --robot-only``).

    With ``rt_priority`` both the driver's loop and the emulator's cycle run under
    SCHED_FIFO, as they would on a real-time PC and a real controller.
    """
    from tactcal.devices import ControlMode, robot_stats
    from tactcal.registry import DeviceContext, open_robot
    from tactcal.sim.process import EmulatorProcess

    args = ["sim", "cell", "--robot-only", "--bench-url", "--robot-profile", profile_arg,
            "--sensor-profile", sensor_arg, "--cycle-ms", f"{cycle_s * 1000:g}",
            "--rt-priority", str(rt_priority), "--parent-pid", str(os.getpid())]
    if family:
        args += ["--robot-family", family]
    child = EmulatorProcess(args, "bench loop: the robot's emulator")
    hello = child.ready()
    try:
        # a URL that rides out an emulator stalled by a shared machine: the emulator's own
        # count below shows every answer that was late
        robot = open_robot(hello["robot_url"], DeviceContext(profile, None))
    except BaseException:
        child.stop()
        raise
    result: dict = {"cycle_ms": cycle_s * 1000, "ended": "", "family": hello["robot_family"]}
    times: list[float] = []
    gc.collect()  # a full collection takes longer than many cycles: never inside the link
    gc.freeze()
    try:
        st = robot.open()
        st = robot.set_mode(ControlMode.POSITION)
        tick.reset(st.q_cmd)
        n0 = robot_stats(robot)
        t_end = time.monotonic() + duration
        q = st.q_cmd
        while st.host_time < t_end:
            t0 = time.perf_counter()
            q = tick(st.host_time, st.q, robot.cycle_s)
            times.append(time.perf_counter() - t0)
            robot.command(q)
            st = robot.read()
        robot.command(q)
        n1 = robot_stats(robot)
        robot.set_mode(ControlMode.MONITOR)
    except (SafetyStop, DeviceError) as exc:
        result["ended"] = str(exc)
        n0 = n0 if "n0" in locals() else robot_stats(robot)
        n1 = robot_stats(robot)
    finally:
        gc.unfreeze()
        robot.close()
        final = child.stop()  # SIGINT: it prints its statistics
    emulator = final.get("robot") if final else None
    if not emulator or "on_time_share_cmd" not in emulator:
        raise DeviceError(f"bench loop: the robot's emulator failed or counts no answers on "
                          f"time: {child.error_tail[-300:]}")
    result.update({
        "duration_s": duration,
        "on_time_share": emulator["on_time_share_cmd"],  # in command mode, the arm moving
        "on_time_share_all": emulator["on_time_share"],  # also monitor mode, start and end
        "realtime": {"driver": n1.get("realtime", "off"),
                     "emulator": emulator.get("realtime", "off")},
        "tick_in_loop": _percentiles(np.array(times)) if times else None,
        "emulator": emulator,  # everything the emulator counted, in its family's words
    })
    if "answers" in n1:  # the driver's own count, where it keeps one
        answers = n1["answers"] - n0["answers"]
        late = ((n1.get("late_answers", 0) - n0.get("late_answers", 0))
                + (n1.get("skipped", 0) - n0.get("skipped", 0)))
        result.update({"answers": answers,
                       "on_time_share_local": 1.0 - late / answers if answers else 0.0,
                       "late_or_skipped_local": late,
                       "answer_latency_s": n1.get("answer_latency_s")})
    return result


@bench_app.command("loop")
def bench_loop(
    duration: float = typer.Option(30.0, "--duration", help="Seconds against the robot's "
                                   "emulator."),
    cycle_ms: float = typer.Option(1.0, "--cycle-ms", help="The emulated robot's cycle."),
    family: str = typer.Option(None, "--robot-family", help="Whose robot emulator (default: "
                               "the family whose section the robot profile sets)."),
    ticks: int = typer.Option(20000, "--ticks", help="Ticks to time in isolation."),
    no_live: bool = typer.Option(False, "--no-live", help="Only time the tick."),
    check: bool = typer.Option(False, "--check", help="Exit 1 if a goal is missed."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    profile: str = typer.Option("lwr4plus", "--robot-profile", "--profile",
                                 help="Robot profile (name or file).",
                                autocompletion=completion.robot_profiles),
    sensor_profile: str = typer.Option("myrmex16", "--sensor-profile", help="Sensor profile.",
                                       autocompletion=completion.sensor_profiles),
    rt_priority: int = typer.Option(80, "--rt-priority", help="SCHED_FIFO priority of the "
                                    "driver's loop and the emulator's cycle in the live part "
                                    "(0: ordinary scheduling)."),
) -> None:
    """Time the control tick, and count answers on time against the robot's emulator."""
    from tactcal.profile import load_procedure, load_robot, load_sensor

    if ticks < 100:
        raise InputError("--ticks must be at least 100")
    if not 1.0 <= cycle_ms <= 100.0:
        raise InputError(f"--cycle-ms {cycle_ms:g}: must be 1 to 100 ms")
    if not no_live and not 0.5 <= duration <= 3600:
        raise InputError("--duration must be in 0.5..3600 s")
    if not 0 <= rt_priority <= 99:
        raise InputError(f"--rt-priority {rt_priority}: must be 0 (off) or 1..99")
    if rt_priority and not no_live:
        from tactcal.run.realtime import enter_realtime, leave_realtime

        done, msg = enter_realtime(rt_priority)
        leave_realtime()
        if not done:
            raise InputError(f"--rt-priority {rt_priority}: {msg}; pass --rt-priority 0 to "
                             "measure at ordinary priority")
    rp, sp, pp = load_robot(profile), load_sensor(sensor_profile), load_procedure("default")
    tick = ControlTick(rp, sp, pp)
    q0 = np.array(rp.home_q, float)
    time_ticks(tick, q0, 200, cycle_ms / 1000)  # warm-up: imports, caches
    gc.collect()
    gc.freeze()
    try:
        t, cpu = time_ticks(tick, q0, ticks, cycle_ms / 1000)
    finally:
        gc.unfreeze()
    report: dict = {"load_average": list(os.getloadavg()), "cpus": os.cpu_count(),
                    "tick": {**_percentiles(t), "cpu": _percentiles(cpu),
                             "goal_p99_ms": GOAL_TICK_P99_S * 1e3,
                             "ok": bool(np.percentile(t, 99) < GOAL_TICK_P99_S)}}
    if not no_live:
        lv = live(ControlTick(rp, sp, pp), rp, profile, sensor_profile, cycle_ms / 1000,
                  duration, rt_priority, family)
        lv["goal_on_time"] = GOAL_ON_TIME
        lv["ok"] = bool(not lv["ended"] and lv["on_time_share"] >= GOAL_ON_TIME)
        report["live"] = lv
    report["ok"] = all(report[k]["ok"] for k in ("tick", "live") if k in report)
    if json_out:
        print_json(report)
    else:
        _print(report)
    if check and not report["ok"]:
        raise typer.Exit(code=1)


def _print(report: dict) -> None:
    tk = report["tick"]
    t = Table(title="bench loop", show_header=False)
    t.add_row("tick (wall)", f"median {tk['median_ms']:.3f} ms, p99 {tk['p99_ms']:.3f} ms, "
              f"max {tk['max_ms']:.3f} ms over {tk['n']} ticks (goal p99 < "
              f"{tk['goal_p99_ms']:.2f} ms: {'met' if tk['ok'] else 'MISSED'})")
    c = tk["cpu"]
    t.add_row("tick (CPU time)", f"median {c['median_ms']:.3f} ms, p99 {c['p99_ms']:.3f} ms, "
              f"max {c['max_ms']:.3f} ms")
    t.add_row("machine", f"load average {report['load_average'][0]:.2f} on {report['cpus']} CPUs")
    lv = report.get("live")
    if lv:
        em = lv["emulator"]
        t.add_row("live", f"{lv['cycle_ms']:g} ms cycle for {lv['duration_s']:g} s against the "
                  f"{lv['family']} emulator" + (f", {lv['answers']} answers" if "answers" in lv
                                                else ""))
        t.add_row("on time (emulator)", f"{lv['on_time_share'] * 100:.3f} % in command mode"
                  + (f" ({em['cmd_packets']} packets, {em['cmd_missed']} missed)"
                     if "cmd_packets" in em else "")
                  + f" (goal {lv['goal_on_time'] * 100:.1f} %: {'met' if lv['ok'] else 'MISSED'}"
                  f"); {lv['on_time_share_all'] * 100:.3f} % of all, monitor mode and the ends "
                  "included")
        if "on_time_share_local" in lv:
            t.add_row("on time (here)", f"{lv['on_time_share_local'] * 100:.3f} %")
        counted = [f"{k.replace('_', ' ')} {em[k]}" for k in
                   ("missed", "overruns", "late_sends", "fell_back", "errors") if k in em]
        if counted:
            t.add_row("emulator", ", ".join(counted))
        t.add_row("scheduling", f"driver: {lv['realtime']['driver']}; emulator: "
                  f"{lv['realtime']['emulator']}")
        if lv["ended"]:
            t.add_row(Text("ended early", "red"), lv["ended"])
    plain_console(soft_wrap=False).print(t)  # messages on stderr, text as it is
