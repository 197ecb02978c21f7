"""``tactcal bench cli``: how long the command line takes to answer help, --version and TAB;
``tactcal bench first-run``: how long a fresh install's first ``calibrate --sim`` takes.

Each case runs the installed ``tactcal`` in a fresh process (as a shell does), several times;
the best run is the machine's answer without other work in the way, the median what a user
meets, and the CPU time (user + system, best run) what the wall time would be on an idle
machine when this one is shared. The goal, 0.3 s, is a reply that feels immediate. Help,
--version, completion of the command word and of the profile, noise and URL options' values
import no command (tactcal.cli's tables of them); completing other options imports the
command's module (its options live there).
"""

from __future__ import annotations

import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import typer
from rich.table import Table

from tactcal.cli import bench_app
from tactcal.commands.common import print_json
from tactcal.console import plain_console
from tactcal.errors import InputError

GOAL_S = 0.3
err = plain_console(soft_wrap=False)


def _cases() -> list[tuple[str, list[str], dict[str, str]]]:
    bash = {"_TACTCAL_COMPLETE": "complete_bash"}
    return [
        ("tactcal --help", ["--help"], {}),
        ("tactcal --version", ["--version"], {}),
        ("TAB: tactcal cal", [], {**bash, "COMP_WORDS": "tactcal cal", "COMP_CWORD": "1"}),
        ("TAB: tactcal calibrate --robot-profile", [],
         {**bash, "COMP_WORDS": "tactcal calibrate --robot-profile ", "COMP_CWORD": "3"}),
    ]


def _command() -> list[str]:
    script = shutil.which("tactcal", path=os.path.dirname(sys.executable)) or shutil.which("tactcal")
    return [script] if script else [sys.executable, "-m", "tactcal"]


@bench_app.command("cli")
def bench_cli(
    repeat: int = typer.Option(7, help="runs of each case"),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Wall time of help, --version and TAB completion, each in a fresh process."""
    if not 1 <= repeat <= 100:
        raise InputError("--repeat must be 1 to 100")
    cmd = _command()
    rows = []
    for label, args, env in _cases():
        times, cpus = [], []
        for _ in range(repeat):
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run([*cmd, *args], env={**os.environ, **env}, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, check=False, timeout=60)
            times.append(time.perf_counter() - t0)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
        rows.append({"case": label, "best_s": min(times), "median_s": statistics.median(times),
                     "cpu_s": min(cpus)})
    table = Table(title=f"command line answers ({' '.join(cmd)}), {repeat} runs each")
    for col in ("case", "best (s)", "median (s)", "cpu (s)", f"best under {GOAL_S} s"):
        table.add_column(col, justify="left" if col == "case" else "right")
    for r in rows:
        table.add_row(r["case"], f"{r['best_s']:.3f}", f"{r['median_s']:.3f}",
                      f"{r['cpu_s']:.3f}", "yes" if r["best_s"] < GOAL_S else "no")
    err.print(table)
    if json_out:
        print_json({"goal_s": GOAL_S, "command": cmd, "repeat": repeat, "cases": rows})


FIRST_RUN_GOAL_S = 10.0


def _timed(cmd: list[str], env: dict[str, str], cwd: Path) -> dict:
    """One run of ``cmd`` in a fresh process: wall, CPU of it and its children (the
    background compile), the load average before it, and its exit code."""
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, cwd=cwd, stdout=subprocess.DEVNULL,
                       stderr=subprocess.PIPE, text=True, check=False, timeout=600)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return {"wall_s": wall, "cpu_s": cpu, "load_before": load, "exit_code": r.returncode,
            "error": r.stderr.strip().splitlines()[-1] if r.returncode and r.stderr.strip() else ""}


@bench_app.command("first-run")
def bench_first_run(
    repeat: int = typer.Option(3, help="first runs, each with an empty kernel cache"),
    seed: int = typer.Option(0, help="the simulation's seed"),
    json_out: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Wall time of a fresh install's first calibrate --sim (an empty kernel cache) and of a
    warm one, each in a fresh process."""
    if not 1 <= repeat <= 20:
        raise InputError("--repeat must be 1 to 20")
    cmd = _command()
    runs = []
    with tempfile.TemporaryDirectory(prefix="tactcal-first-run-") as tmp:
        root = Path(tmp)
        cache = root / "cache-0"
        for i in range(repeat + 1):  # each first run with a cache of its own; then a warm one
            kind = "first" if i < repeat else "warm"
            if kind == "first":
                cache = root / f"cache-{i}"
                cache.mkdir()
            work = root / f"run-{i}"
            work.mkdir()
            # the kernel cache (numba's and the markers beside it) and the session folder:
            # empty, as a new user meets them; the command's own files in its folder
            env = {**os.environ, "NUMBA_CACHE_DIR": str(cache),
                   "TACTCAL_SESSION_DIR": str(work / "sessions")}
            env.pop("TACTCAL_NO_BACKGROUND_COMPILE", None)
            r = _timed([*cmd, "calibrate", "--sim", "--seed", str(seed), "-o", "tool_frame.yaml"],
                       env, work)
            if r["exit_code"] != 0:
                raise InputError(f"calibrate --sim failed (exit {r['exit_code']}): {r['error']}")
            r["kind"] = kind
            runs.append(r)
            err.print(f"{kind} run: {r['wall_s']:.2f} s wall, {r['cpu_s']:.2f} s CPU, load "
                      f"{r['load_before']:.2f}", highlight=False)
    firsts = [r for r in runs if r["kind"] == "first"]
    table = Table(title=f"calibrate --sim --seed {seed} ({' '.join(cmd)}): first runs with an "
                        "empty kernel cache, then a warm one")
    for col in ("run", "wall (s)", "cpu (s)", "load before", f"under {FIRST_RUN_GOAL_S:g} s"):
        table.add_column(col, justify="left" if col == "run" else "right")
    for r in runs:
        table.add_row(r["kind"], f"{r['wall_s']:.2f}", f"{r['cpu_s']:.2f}", f"{r['load_before']:.2f}",
                      "yes" if r["wall_s"] < FIRST_RUN_GOAL_S else "no")
    err.print(table)
    err.print(f"first run: best {min(r['wall_s'] for r in firsts):.2f} s, median "
              f"{statistics.median(r['wall_s'] for r in firsts):.2f} s wall on {os.cpu_count()} "
              "cores; the load average is the machine's other work (above about 1 per core, "
              "the wall time says more about it than about tactcal)", highlight=False)
    if json_out:
        print_json({"goal_s": FIRST_RUN_GOAL_S, "command": cmd, "seed": seed, "runs": runs})
