"""``tactcal bench accuracy``: calibrate on many seeds and compare with the truth and Table I.

Two experiments:
- ``realistic`` noise: the refined frame's error against the truth on every
  seed (goal: under 0.5 mm and 0.3 deg on every one);
- ``paper`` noise (N(0, 0.001) m/s on the velocities the online estimators
  use, as the paper's simulation), on the paper's sequence (procedure profile
  ``paper``): the paper's online estimators alone, in the paper's statistics:
  per run, the mean deviation from the truth and the standard deviation over
  the stable stage (the second half of the last EP2's normal updates, the
  second half of EP3's translation updates), averaged over the runs, next to
  Table I. Either table also gives the robot's time per seed and phase.

With ``--sim-noise harsh``, one experiment instead: the harsh world (an arm
off its URDF, a rounded tip, a grasp that may slip, non-linear foam, faulty
taxels, latency jitter; :mod:`tactcal.sim.harsh`), and per seed the error,
the 1-sigma the frame reports along it, the Mahalanobis distances of the
error against the frame's covariance, and what the world drew: how honest
the reported covariance is, and the verdict (frame written, warned, refused by
the validity gate, stopped) and the coverage: the share of seeds whose frame
is within 3.37 sigma or that were warned about, refused or stopped
(:mod:`tactcal.result.coverage`; goals: coverage >= 95 %, every slip of 0.2 mm or more
warned about or refused, every frame written without a warning within 0.5 mm
and 0.3 deg). The realistic table has the same columns; its goals: every seed
within 0.5 mm and 0.3 deg and within 3.37 sigma, at most one false alarm.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np
import typer
from rich import box
from rich.table import Table

from tactcal import completion
from tactcal.cli import bench_app
from tactcal.commands.common import StepProgress, err, print_json
from tactcal.frames import log_so3
from tactcal.result.coverage import (
    DELAY_WITHIN_S,
    MAHALANOBIS_99,
    SLIP_MUST_FLAG_M,
    covered,
    drawn_causes,
    names_cause,
    summarize,
)

TABLE_I = {"normal_dev": [0.0002, 0.0027, 0.004], "normal_std": [0.0256, 0.0228, 0.0111],
           "translation_dev_mm": [-0.9, 0.6, 0.2], "translation_std_mm": [1.5, 1.2, 1.4]}


TABLE_WIDTH = 120


def print_table(t: Table) -> None:
    """On stderr; into a log or a pipe (80 columns by default: too few for these tables'
    headings) at least TABLE_WIDTH wide. A terminal keeps its own width."""
    width = err.width
    if not err.is_terminal:
        err.width = max(width, TABLE_WIDTH)
    try:
        err.print(t)
    finally:
        err.width = width


PHASE_COLUMNS = ("teach_in", "settle", "ep1", "goto", "ep3", "ep2", "retreat")
PHASE_HEADS = ("teach", "settle", "ep1", "goto", "ep3", "ep2", "retreat")


def phase_times(phases: list[dict]) -> dict[str, float]:
    """Seconds per phase, summed over its runs (the rounds run EP1, EP2 and goto again)."""
    out = dict.fromkeys(PHASE_COLUMNS, 0.0)
    for p in phases:
        if "duration_s" in p:
            out[p["phase"]] = out.get(p["phase"], 0.0) + float(p["duration_s"])
    return out


def motions(phases: list[dict]) -> list[dict]:
    """The motions active exploration chose, in order, with what each was to teach."""
    return [d for p in phases for d in p.get("decisions", ())]


def one_trial(args: tuple[int, str, str, str]) -> dict:
    """One simulated calibration; returns errors and the online estimators' statistics."""
    from tactcal import run
    from tactcal.errors import RefusedFrame, SafetyStop
    from tactcal.frames import rotation_angle

    seed, noise, profile, procedure = args
    setup = run.load_setup(profile, "myrmex16", procedure)
    run.simulate(setup, seed, noise)
    verdict, why = "frame", ""
    harsh = noise.startswith("harsh")
    try:
        res = run.calibrate(setup, "sim://", "sim://", recording=None).result
    except RefusedFrame as exc:  # the gate wrote nothing: judge what would have been written
        verdict, why, res = "refused", str(exc), exc.result
    except SafetyStop as exc:  # a safe stop writes nothing either
        verdict, why, res = "stopped", str(exc), None
    except Exception as exc:  # a failed seed is a result, reported as such
        out = {"seed": seed, "noise": noise, "failed": f"{type(exc).__name__}: {exc}"}
        if harsh:
            out["world"] = setup.world.truth()
        return out
    world = setup.world.truth()
    slip = (world.get("harsh") or {}).get("slip") or {}
    base = {"seed": seed, "noise": noise, "failed": None, "verdict": verdict, "why": why,
            "slip_m": float(slip.get("applied_m") or 0.0)}
    if harsh:
        base["world"] = world
    if res is None:
        return {**base, "warnings": [], **NO_FRAME}
    base["phase_times_s"] = phase_times(res.phases)
    base["motions"] = motions(res.phases)
    base["rounds"] = 1 + sum(1 for p in res.phases if p.get("phase") == "round")
    if verdict == "frame" and res.warnings:
        base["verdict"], base["why"] = "warned", res.warnings[0]
    truth = setup.world.e_T_s
    if harsh:
        h = world.get("harsh") or {}
        # what no clock shows: the sensor's delay, and the least transfer latency (the frame
        # clock takes the fastest frames as arriving at once)
        true_delay = h.get("sensor_delay_s", 0.0) + h.get("latency_base_s", 0.0)
        return {**base, "warnings": list(res.warnings), "robot_time_s": res.robot_time_s,
                "batch_rms_residual_m": res.batch.rms_m,
                "sensor_delay_s": res.batch.sensor_delay_s,
                "sensor_delay_std_s": res.batch.sensor_delay_std_s,
                "true_sensor_delay_s": true_delay,
                **frame_consistency(res.frame.T, truth, res.frame.covariance)}
    out = {**base, "warnings": list(res.warnings),
           **frame_consistency(res.frame.T, truth, res.frame.covariance),
           "online_translation_mm": float(np.linalg.norm(res.online_r_es - truth[:3, 3]) * 1000),
           "online_rotation_deg": float(np.degrees(rotation_angle(res.online_e_R_s,
                                                                  truth[:3, :3]))),
           "robot_time_s": res.robot_time_s}
    est = res.estimator
    nt = est.normal_trace
    ph = np.array(nt.phase)
    last_ep2 = np.flatnonzero(ph == "ep2")
    if len(last_ep2):
        # the last EP2 run: its updates form the final contiguous block of "ep2"
        stop = last_ep2[-1] + 1
        start = stop
        while start > 0 and ph[start - 1] == "ep2":
            start -= 1
        vals = np.array(nt.value[start:stop])
        stable = vals[len(vals) // 2:]
        out["normal_dev"] = (stable.mean(axis=0) - truth[:3, 2]).tolist()
        out["normal_std"] = stable.std(axis=0).tolist()
    tt = np.array(est.translation_trace.value)
    if len(tt):
        stable = tt[len(tt) // 2:]
        out["translation_dev_mm"] = ((stable.mean(axis=0) - truth[:3, 3]) * 1000).tolist()
        out["translation_std_mm"] = (stable.std(axis=0) * 1000).tolist()
    return out


CHI3_99 = 3.368  # sqrt of chi-square(3 dof) at 99 %: a 3-D error beyond this many sigma


def frame_consistency(T: np.ndarray, T_true: np.ndarray, cov: np.ndarray) -> dict:
    """The error of frame ``T`` against the truth, and against the frame's own 6 x 6 covariance.

    The error is ``(r - r_true, log(R R_true^T))`` in the flange's axes, the covariance's
    order and convention (x, y, z, rotX, rotY, rotZ; rotations left-multiplied). Reported:
    its sizes, the 1-sigma the covariance gives along it (translation, rotation), and the
    Mahalanobis distances ``sqrt(e^T C^-1 e)`` of each 3-D block and of all six.
    """
    e = np.concatenate([T[:3, 3] - T_true[:3, 3], log_so3(T[:3, :3] @ T_true[:3, :3].T)])
    cov = np.asarray(cov, float)

    def mahalanobis(v: np.ndarray, C: np.ndarray) -> float:
        try:
            return float(np.sqrt(max(0.0, v @ np.linalg.solve(C, v))))
        except np.linalg.LinAlgError:
            return float("inf")

    def sigma_along(v: np.ndarray, C: np.ndarray) -> float:
        n = np.linalg.norm(v)
        return float(np.sqrt(max(0.0, (v / n) @ C @ (v / n)))) if n > 0 else 0.0

    et, er = e[:3], e[3:]
    return {"translation_mm": float(np.linalg.norm(et) * 1000),
            "rotation_deg": float(np.degrees(np.linalg.norm(er))),
            "error_vector": e.tolist(),
            "sigma_along_translation_mm": sigma_along(et, cov[:3, :3]) * 1000,
            "sigma_along_rotation_deg": float(np.degrees(sigma_along(er, cov[3:, 3:]))),
            "mahalanobis_translation": mahalanobis(et, cov[:3, :3]),
            "mahalanobis_rotation": mahalanobis(er, cov[3:, 3:]),
            "mahalanobis_6d": mahalanobis(e, cov)}


NO_FRAME = {k: float("nan") for k in (
    "translation_mm", "rotation_deg", "sigma_along_translation_mm", "sigma_along_rotation_deg",
    "mahalanobis_translation", "mahalanobis_rotation", "mahalanobis_6d")}


def _slip_cell(r: dict) -> str:
    return f"{r['slip_m'] * 1000:.2f}" if r.get("slip_m") else "-"


def _delay_cell(r: dict) -> str:
    if r.get("sensor_delay_s") is None or r.get("true_sensor_delay_s") is None:
        return "-"
    return f"{r['sensor_delay_s'] * 1000:.1f}/{r['true_sensor_delay_s'] * 1000:.1f}"


def _cause_cell(r: dict) -> str:
    named = names_cause(r)
    cause = "+".join(drawn_causes(r.get("world") or {})) or "-"
    return cause if named is None else f"{cause}: {'named' if named else 'NOT named'}"


def _delay_within(r: dict) -> bool | None:
    """Fitted delay within DELAY_WITHIN_S of the truth, for a frame written (None: none)."""
    if r.get("failed") or r.get("verdict") not in ("frame", "warned") \
            or r.get("sensor_delay_s") is None:
        return None
    return abs(r["sensor_delay_s"] - r["true_sensor_delay_s"]) <= DELAY_WITHIN_S


# Further per-seed columns of the harsh table, (title, cell from a trial's dict).
HARSH_COLUMNS: list[tuple[str, Callable[[dict], str]]] = [
    ("delay ms fit/true", _delay_cell),
    ("cause", _cause_cell),
    ("slip mm", _slip_cell),
    ("verdict", lambda r: r.get("verdict", "")),
    ("covered", lambda r: "" if r["failed"] else ("yes" if covered(r) else "NO")),
]


def _verdict_lines(trials: list[dict]) -> str:
    ok = [r for r in trials if not r["failed"]]
    lines = [f"seed {r['seed']}: {r['verdict']}: {r['why']}" for r in ok if r["verdict"] != "frame"]
    s = summarize(ok)
    v = s["verdicts"]
    lines.append(f"verdicts: {v['frame']} frame, {v['warned']} warned, {v['refused']} refused, "
                 f"{v['stopped']} stopped; {len(trials) - len(ok)} failed")
    lines.append(f"coverage: {s['coverage'] * 100:.0f} % of {s['trials']} seeds within "
                 f"{MAHALANOBIS_99:.2f} sigma (translation and rotation) or warned/refused/stopped")
    lines.append(f"frames written without a warning within 0.5 mm and 0.3 deg: "
                 f"{s['frames_within_goal']}/{s['frames']}")
    return "\n".join(lines)


def _slip_line(trials: list[dict]) -> str:
    s = summarize([r for r in trials if not r["failed"]])
    return (f"slips of {SLIP_MUST_FLAG_M * 1000:.1f} mm or more: {s['slips_to_flag']}, warned "
            f"or refused: {s['slips_flagged']}")


def _cause_line(trials: list[dict]) -> str:
    ok = [r for r in trials if not r["failed"]]
    s = summarize(ok)
    wrong = [f"seed {r['seed']} ({'+'.join(drawn_causes(r['world']))})" for r in ok
             if names_cause(r) is False]
    delays = [d for d in (_delay_within(r) for r in ok) if d is not None]
    return (f"refusals, stops and warned frames outside their sigma that name a drawn cause: "
            f"{s['causes_named']}/"
            f"{s['causes_to_name']}{' (not: ' + ', '.join(wrong) + ')' if wrong else ''}; "
            f"frames written whose fitted sensor delay is within "
            f"{DELAY_WITHIN_S * 1000:.0f} ms of the true one: {sum(delays)}/{len(delays)}")


# Further summary lines under the harsh table, from all the trials.
HARSH_SUMMARIES: list[Callable[[list[dict]], str]] = [_verdict_lines, _slip_line, _cause_line]


def harsh_passed(trials: list[dict]) -> bool:
    """Coverage >= 95 %, every slip of 0.2 mm or more flagged, unwarned frames within goal."""
    ok = [r for r in trials if not r["failed"]]
    s = summarize(ok)
    return (len(ok) == len(trials) and s["coverage"] >= 0.95
            and s["slips_flagged"] == s["slips_to_flag"]
            and s["frames_within_goal"] == s["frames"])


def realistic_table(rows: list[dict], trials: int) -> bool:
    """Per seed the error, the 1-sigma along it, the Mahalanobis distances and the verdict;
    then the goals: every seed within 0.5 mm and 0.3 deg and within its sigma, at most one
    false alarm."""
    t = Table(title=f"refined frame vs truth, realistic noise, {trials} seeds")
    for c in ("seed", "mm", "deg", "1-sigma mm", "1-sigma deg", "d_t", "d_r", "online mm",
              "online deg", "verdict"):
        t.add_column(c, justify="right")
    for r in rows:
        if r["failed"]:
            t.add_row(str(r["seed"]), "FAILED", r["failed"][:40], *[""] * 7)
            continue
        t.add_row(str(r["seed"]), f"{r['translation_mm']:.3f}", f"{r['rotation_deg']:.4f}",
                  f"{r['sigma_along_translation_mm']:.3f}", f"{r['sigma_along_rotation_deg']:.4f}",
                  f"{r['mahalanobis_translation']:.1f}", f"{r['mahalanobis_rotation']:.1f}",
                  f"{r.get('online_translation_mm', float('nan')):.2f}",
                  f"{r.get('online_rotation_deg', float('nan')):.3f}", r["verdict"])
    print_table(t)
    ok = [r for r in rows if not r["failed"]]
    for r in ok:
        if r["verdict"] != "frame":
            err.print(f"seed {r['seed']}: {r['verdict']}: {r['why']}")
    s = summarize(ok)
    worst_t = max((r["translation_mm"] for r in ok), default=float("nan"))
    worst_r = max((r["rotation_deg"] for r in ok), default=float("nan"))
    err.print(f"worst: {worst_t:.3f} mm, {worst_r:.4f} deg over {len(ok)}/{len(rows)} seeds "
              "(goal < 0.5 mm and < 0.3 deg on every seed)")
    err.print(f"error within {MAHALANOBIS_99:.2f} sigma (translation and rotation): "
              f"{s['within_sigma']}/{s['trials']}; false alarms (warned, refused or stopped on "
              f"a world the estimators model): {s['flagged']} (goal: at most one)")
    passed = (len(ok) == len(rows) and worst_t < 0.5 and worst_r < 0.3 and s["flagged"] <= 1
              and s["within_sigma"] == s["trials"])
    err.print(f"realistic goals: {'PASS' if passed else 'FAIL'}")
    return passed


def print_harsh(trials: list[dict], noise: str = "harsh") -> None:
    from tactcal.sim.harsh import describe

    t = Table(title=f"refined frame vs truth (the grasp before any slip), {noise} world, "
                    f"{len(trials)} seeds")
    cols = ["seed", "mm", "deg", "1-sigma mm", "1-sigma deg", "d_t", "d_r", "warn",
            *[c for c, _ in HARSH_COLUMNS]]
    for c in cols:
        t.add_column(c, justify="right")
    for r in trials:
        extra = [f(r) for _, f in HARSH_COLUMNS]
        if r["failed"]:
            t.add_row(str(r["seed"]), "FAILED", "", "", "", "", "", "", *extra)
            continue
        t.add_row(str(r["seed"]), f"{r['translation_mm']:.3f}", f"{r['rotation_deg']:.4f}",
                  f"{r['sigma_along_translation_mm']:.3f}",
                  f"{r['sigma_along_rotation_deg']:.4f}", f"{r['mahalanobis_translation']:.1f}",
                  f"{r['mahalanobis_rotation']:.1f}", str(len(r["warnings"])), *extra)
    print_table(t)
    err.print("mm, deg: the error; 1-sigma: what the frame's covariance says along the error; "
              "d_t, d_r: Mahalanobis distance of the translation, rotation error (3-D each); "
              "warn: warnings given")
    for r in trials:
        line = f"seed {r['seed']}: {describe(r['world'])}" if "world" in r else ""
        if r["failed"]:
            line += f"; failed: {r['failed']}"
        err.print(line)
    ok = [r for r in trials if not r["failed"]]
    if ok:
        within = [r for r in ok if r["mahalanobis_translation"] <= CHI3_99
                  and r["mahalanobis_rotation"] <= CHI3_99]
        d = np.array([max(r["mahalanobis_translation"], r["mahalanobis_rotation"]) for r in ok])
        kept = [r for r in ok if r["verdict"] in ("frame", "warned")] or ok
        err.print(f"frames: {len(ok)}/{len(trials)}; worst of those written (warned "
                  f"included) {max(r['translation_mm'] for r in kept):.3f}"
                  f" mm, {max(r['rotation_deg'] for r in kept):.4f} deg; error within "
                  f"{CHI3_99:.2f} sigma (99 % of a 3-D chi, translation and rotation): "
                  f"{len(within)}/{len(ok)}; Mahalanobis (worse block) median {np.median(d):.1f}, "
                  f"max {d.max():.1f}; warned {sum(1 for r in ok if r['warnings'])}/{len(ok)}")
    for summary in HARSH_SUMMARIES:
        err.print(summary(trials))


def print_robot_times(rows: list[dict], title: str) -> None:
    """Per seed the robot's time in each phase beside the error, and the median of each."""
    t = Table(title=f"robot time per seed and phase (s), {title}", box=box.SIMPLE_HEAD,
              pad_edge=False)
    for c in ("seed", "total", *PHASE_HEADS, "rounds", "mm", "deg"):
        t.add_column(c, justify="right")
    timed = [r for r in rows if not r["failed"] and "phase_times_s" in r]
    for r in timed:
        t.add_row(str(r["seed"]), f"{r['robot_time_s']:.1f}",
                  *[f"{r['phase_times_s'].get(c, 0.0):.1f}" for c in PHASE_COLUMNS],
                  str(r["rounds"]), f"{r['translation_mm']:.3f}", f"{r['rotation_deg']:.3f}")
    if timed:
        t.add_row("median", f"{np.median([r['robot_time_s'] for r in timed]):.1f}",
                  *[f"{np.median([r['phase_times_s'].get(c, 0.0) for r in timed]):.1f}"
                    for c in PHASE_COLUMNS], "", "", "")
    print_table(t)
    if timed:
        times = np.array([r["robot_time_s"] for r in timed])
        err.print(f"robot time (teach-in to retreat): median {np.median(times):.1f} s, max "
                  f"{times.max():.1f} s over {len(timed)} runs")


def _motion_why(m: dict) -> str:
    """What a motion was for: its block's worst 1-sigma before and as predicted after."""
    roll = m["kind"] == "roll"
    scale, unit = (1000.0, "mm") if roll else (float(np.degrees(1.0)), "deg")
    what = "translation" if roll else "rotation"
    return (f"{what} worst {m['std_before'] * scale:.3g} -> {m['std_after'] * scale:.3g} "
            f"{unit}")


def print_motions(rows: list[dict]) -> None:
    """Per seed the motions active exploration chose and why: the information each was
    predicted to add (nats: the drop of the block's log shortfall against its target), per
    second, and the bound that cut a roll's rate."""
    shown = [r for r in rows if not r["failed"] and r.get("motions")]
    if not shown:
        return
    t = Table(title="motions chosen per seed (active exploration)", box=box.SIMPLE_HEAD,
              pad_edge=False)
    for c, j in (("seed", "right"), ("t s", "right"), ("motion", "left"), ("why", "left"),
                 ("nats", "right"), ("nats/s", "right"), ("bound", "left")):
        t.add_column(c, justify=j)
    for r in shown:
        for i, m in enumerate(r["motions"]):
            t.add_row(str(r["seed"]) if i == 0 else "", f"{m['t']:.1f}",
                      f"{m['kind']} {m['what']}", _motion_why(m), f"{m['gain_nats']:.2f}",
                      f"{m['per_s']:.2f}", m.get("bound", ""))
    print_table(t)
    n = [len(r["motions"]) for r in shown]
    err.print(f"motions chosen: median {np.median(n):.0f} per seed ({sum(n)} over {len(shown)} "
              "seeds)")


def print_floor(rows: list[dict], profile: str, procedure: str) -> None:
    """The least robot time the targets allow under the physical bounds, and how far the
    median is above it."""
    from tactcal import run
    from tactcal.run.time_floor import time_floor

    setup = run.load_setup(profile, "myrmex16", procedure)
    floor = time_floor(setup.robot_profile, setup.sensor_profile, setup.procedure)
    timed = [r for r in rows if not r["failed"] and "phase_times_s" in r]
    err.print(floor.describe())
    if timed:
        med = float(np.median([r["robot_time_s"] for r in timed]))
        teach = float(np.median([r["phase_times_s"]["teach_in"] for r in timed]))
        err.print(f"median robot time {med:.1f} s = the floor {floor.total_s:.1f} s + the "
                  f"person's teach-in {teach:.1f} s + {med - floor.total_s - teach:.1f} s above")


def run_trials(trials: int, noise: str, profile: str, jobs: int,
               procedure: str = "default") -> list[dict]:
    """One trial per seed 0..trials-1, in seed order, with their progress on stderr."""
    args = [(seed, noise, profile, procedure) for seed in range(trials)]
    with StepProgress(f"{noise} noise, procedure '{procedure}': seeds done", trials) as shown:
        if jobs <= 1:
            out = []
            for a in args:
                out.append(one_trial(a))
                shown.update(len(out))
            return out
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(one_trial, a) for a in args]
            for done, _ in enumerate(as_completed(futures), 1):
                shown.update(done)
            return [f.result() for f in futures]


@bench_app.command("accuracy")
def bench_accuracy(
    trials: int = typer.Option(20, "--trials", min=1, help="Seeds 0..N-1 per noise model."),
    profile: str = typer.Option("lwr4plus", "--robot-profile", "--profile",
                                 help="Robot profile.", autocompletion=completion.robot_profiles),
    jobs: int = typer.Option(2, "--jobs", min=1, help="Parallel processes."),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
    procedure: str = typer.Option("default", "--procedure", help="Procedure profile (paper: "
                                  "the paper's fixed sequence).", autocompletion=completion.procedures),
    sim_noise: str = typer.Option("realistic", "--sim-noise", help="realistic (and the paper's "
                                  "noise beside Table I) or harsh (error against the reported "
                                  "covariance, and what was drawn); harsh:slip,tip,... keeps "
                                  "only those effects (see --sim-noise of calibrate).",
                                  autocompletion=completion.noise_models),
) -> None:
    """Accuracy and robot time over many simulated seeds, with the paper's Table I beside ours."""
    from tactcal import run

    run.load_setup(profile, "myrmex16", procedure)  # a bad profile: one line, not N trials
    if sim_noise != "realistic":
        from tactcal.commands.common import check_noise
        from tactcal.errors import InputError

        check_noise(sim_noise)
        if not sim_noise.startswith("harsh"):
            raise InputError(f"--sim-noise: '{sim_noise}': bench accuracy runs realistic or "
                             "harsh (harsh:EFFECT,...)")
        harsh = run_trials(trials, sim_noise, profile, jobs, procedure)
        print_harsh(harsh, sim_noise)
        print_robot_times(harsh, f"{sim_noise} world")
        print_motions(harsh)
        print_floor(harsh, profile, procedure)
        passed = harsh_passed(harsh)
        err.print("harsh goals (coverage >= 95 %, every slip >= 0.2 mm warned or refused, "
                  f"frames written without a warning within the goal): "
                  f"{'PASS' if passed else 'FAIL'}")
        if json_out:
            print_json({"harsh": harsh, "chi3_99": CHI3_99,
                        "summary": summarize([r for r in harsh if not r["failed"]]),
                        "passed": passed})
        raise typer.Exit(0 if passed else 1)
    real = run_trials(trials, "realistic", profile, jobs, procedure)
    passed = realistic_table(real, trials)
    print_robot_times(real, f"realistic noise, procedure '{procedure}'")
    print_motions(real)
    print_floor(real, profile, procedure)
    # Table I's statistics are of the paper's online estimators over the paper's sequence
    # (the stable stage of the last EP2, of EP3): compared on that sequence, not on one that
    # ends EP2 and EP3 as soon as the batch has what it needs
    paper = run_trials(trials, "paper", profile, jobs, "paper")
    pk = [r for r in paper if not r["failed"] and "normal_std" in r and "translation_std_mm" in r]
    ours = {k: np.mean([r[k] for r in pk], axis=0).tolist() if pk else [float("nan")] * 3
            for k in TABLE_I}
    t2 = Table(title=f"online estimators, paper noise, procedure 'paper', {len(pk)}/{trials} "
                     "runs (Table I beside)")
    for c in ("statistic", "ours (x, y, z)", "Table I (x, y, z)", "ratio std"):
        t2.add_column(c)
    ratios = {}
    for k, label in (("normal_dev", "normal: mean deviation"), ("normal_std", "normal: mean std"),
                     ("translation_dev_mm", "r_es: mean deviation (mm)"),
                     ("translation_std_mm", "r_es: mean std (mm)")):
        ratio = ""
        if k.endswith("std") or k.endswith("std_mm"):
            ratios[k] = (np.array(ours[k]) / np.array(TABLE_I[k])).tolist()
            ratio = ", ".join(f"{v:.2f}" for v in ratios[k])
        t2.add_row(label, ", ".join(f"{v:.4f}" for v in ours[k]),
                   ", ".join(f"{v:.4f}" for v in TABLE_I[k]), ratio)
    print_table(t2)
    within = all(0.5 <= v <= 2.0 for vs in ratios.values() for v in vs)
    no_wider = all(v <= 2.0 for vs in ratios.values() for v in vs)
    err.print(f"spread no wider than twice Table I's: {'yes' if no_wider else 'no'}; "
              f"within a factor of two either way: {'yes' if within else 'no'} "
              "(a ratio under 0.5 means ours is tighter than the paper's)")
    if json_out:
        print_json({"realistic": real, "paper": paper, "paper_summary": ours, "table_i": TABLE_I,
                    "std_ratio": ratios, "passed": passed, "paper_within_factor_two": within,
                    "paper_no_wider_than_two": no_wider})
    raise typer.Exit(0 if passed else 1)
