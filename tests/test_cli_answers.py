"""The command line answers at once and loses no text: help, --version and completion of the
command word import no command, errors print as plain text (brackets survive), --json on a
failure is one object, COLUMNS=0 still prints, ``python -m tactcal`` works, and option values
complete. How fast is `tactcal bench cli`'s to measure, not a test's."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tactcal import cli

TACTCAL = [sys.executable, "-m", "tactcal"]


def _run(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*TACTCAL, *args], capture_output=True, text=True, timeout=120,
                          env={**os.environ, **(env or {})})


def _complete(line: str) -> list[str]:
    words = line.split()
    cword = len(words) if line.endswith(" ") else len(words) - 1
    r = _run(env={"_TACTCAL_COMPLETE": "complete_bash", "COMP_WORDS": line,
                  "COMP_CWORD": str(cword)})
    assert r.returncode == 0, r.stderr
    return r.stdout.split()


def test_help_and_version_load_no_command():
    code = ("import sys, runpy; sys.argv = ['tactcal', '--help']\n"
            "try:\n    runpy.run_module('tactcal', run_name='__main__')\n"
            "except SystemExit:\n    pass\n"
            "heavy = [m for m in ('numpy', 'scipy', 'pinocchio', 'numba', 'tactcal.run.api',"
            " 'tactcal.commands.calibrate') if m in sys.modules]\n"
            "print('HEAVY', heavy, file=sys.stderr)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "HEAVY []" in r.stderr, r.stderr[-500:]
    for name in cli.COMMAND_HELP:  # every command is listed all the same
        assert name in r.stdout
    v = _run("--version")
    assert v.returncode == 0 and v.stdout.startswith("tactcal ")


def test_the_placeholder_help_is_each_commands_own():
    cli._register()
    real = {cli.command_name(c): (c.help or c.callback.__doc__ or "").strip().split("\n")[0]
            for c in cli.app.registered_commands}
    assert real == cli.COMMAND_HELP


def test_brackets_in_an_error_survive(monkeypatch, capsys, tmp_path):
    from conftest import run_cli

    path = tmp_path / "a[b]" / "tool[1].yaml"
    code, out, err = run_cli(monkeypatch, capsys, "export-urdf", str(path))
    assert code == 2 and f"tactcal: error: {path}: no such file" in err


def test_json_on_failure_is_one_object(monkeypatch, capsys, tmp_path):
    from conftest import run_cli

    code, out, err = run_cli(monkeypatch, capsys, "calibrate", "--sim", "--json",
                             "--seed", "-3")
    doc = json.loads(out)
    assert doc["ok"] is False and doc["exit_code"] == code == 2
    assert doc["message"] and f"tactcal: error: {doc['message']}" in err
    code, out, _ = run_cli(monkeypatch, capsys, "calibrate", "--json", "--no-such-option")
    doc = json.loads(out)
    assert doc == {"ok": False, "exit_code": 2, "message": "No such option: --no-such-option"}


def test_columns_0_still_prints_errors_and_help():
    r = _run("export-urdf", "/nonexistent[x]/tool.yaml", env={"COLUMNS": "0"})
    assert r.returncode == 2
    assert r.stderr.strip() == "tactcal: error: /nonexistent[x]/tool.yaml: no such file"
    h = _run("--help", env={"COLUMNS": "0"})
    assert "calibrate" in h.stdout


def test_completion_of_commands_and_option_values():
    assert _complete("tactcal cal") == ["calibrate"]
    assert {"lwr4plus", "panda"} <= set(_complete("tactcal calibrate --robot-profile "))
    assert _complete("tactcal verify --procedure pa") == ["paper"]
    assert "myrmex16" in _complete("tactcal export-urdf --sensor-profile ")
    assert set(_complete("tactcal calibrate --sim-noise ")) == {
        "none", "paper", "realistic", "harsh", "harsh:"}
    assert "harsh:slip,tip" in _complete("tactcal calibrate --sim-noise harsh:slip,")
    assert {"fri://", "sim://", "replay://"} <= set(_complete("tactcal doctor --robot "))
    assert "serial://" in _complete("tactcal calibrate --sensor ")
    assert {"krc-tool", "help"} <= set(_complete("tactcal export-urdf t.yaml --for "))


@pytest.mark.parametrize("args", [["--version"], ["export-urdf", "--help"]])
def test_python_dash_m(args):
    r = _run(*args)
    assert r.returncode == 0 and r.stdout


def test_progress_is_a_line_per_tenth_off_a_terminal(capsys):
    from tactcal.commands.common import StepProgress, err

    with StepProgress("seeds done", 40) as shown:
        for done in range(1, 41):
            shown.update(done)
    lines = capsys.readouterr().err.splitlines()
    assert not err.is_terminal
    assert lines == [f"seeds done: {4 * k}/40" for k in range(1, 11)]


def test_progress_is_a_bar_on_a_terminal():
    import io

    from rich.console import Console

    from tactcal.commands.common import StepProgress

    out = io.StringIO()
    tty = Console(file=out, force_terminal=True, width=80)
    with StepProgress("ticks", 3, tty) as shown:
        shown.update(2)
    assert "ticks" in out.getvalue() and "2/3" in out.getvalue()


def test_value_completion_needs_no_command_and_agrees_with_each():
    """The option values TAB completes from cli's table are each command's own options with
    the same completion, and the noise names completion keeps are the simulator's."""
    import inspect

    from tactcal import completion
    from tactcal.sim.harsh import EFFECTS
    from tactcal.sim.world import NOISE_MODELS

    assert completion.NOISE_MODELS == NOISE_MODELS and completion.EFFECTS == EFFECTS
    cli._register()
    real = {}
    for c in cli.app.registered_commands:
        opts = {}
        for p in inspect.signature(c.callback).parameters.values():
            fn = getattr(p.default, "autocompletion", None)
            if fn is not None:
                opts.update(dict.fromkeys(p.default.param_decls, fn.__name__))
        if opts:
            real[cli.command_name(c)] = opts
    assert real == cli.VALUE_COMPLETIONS
    code = ("import os, sys\n"
            "os.environ.update(_TACTCAL_COMPLETE='complete_bash', COMP_CWORD='3',\n"
            "                  COMP_WORDS='tactcal calibrate --robot-profile ')\n"
            "from tactcal.cli import main\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "print('LOADED', [m for m in ('numpy', 'tactcal.commands.calibrate') "
            "if m in sys.modules], file=sys.stderr)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "LOADED []" in r.stderr and {"lwr4plus", "fr3"} <= set(r.stdout.split())


def test_bench_first_run_gives_each_first_run_an_empty_cache(monkeypatch, capsys):
    """Each first run meets an empty kernel cache and session folder of its own, the warm run
    the last first run's cache; a failed run is an error, not a figure."""
    from tactcal.commands import bench_cli
    from tactcal.errors import InputError

    seen = []

    def fake(cmd, env, cwd):
        cache = env["NUMBA_CACHE_DIR"]
        seen.append((cache, os.listdir(cache), env["TACTCAL_SESSION_DIR"], cwd))
        open(os.path.join(cache, "kernel.nbi"), "w").close()  # what a run leaves behind
        return {"wall_s": 1.0, "cpu_s": 1.0, "load_before": 0.0, "exit_code": 0, "error": ""}

    monkeypatch.setattr(bench_cli, "_timed", fake)
    bench_cli.bench_first_run(repeat=2, seed=0, json_out=True)
    assert [files for _, files, _, _ in seen] == [[], [], ["kernel.nbi"]]
    assert seen[0][0] != seen[1][0] == seen[2][0]
    assert len({s for _, _, s, _ in seen}) == len({c for _, _, _, c in seen}) == 3
    out = json.loads(capsys.readouterr().out)
    assert [r["kind"] for r in out["runs"]] == ["first", "first", "warm"]

    monkeypatch.setattr(bench_cli, "_timed", lambda cmd, env, cwd: {
        "wall_s": 1.0, "cpu_s": 1.0, "load_before": 0.0, "exit_code": 3, "error": "no"})
    with pytest.raises(InputError, match="exit 3"):
        bench_cli.bench_first_run(repeat=1, seed=0, json_out=False)
