"""The ``tactcal`` command line: a thin Typer app over the library.

Every command module registers itself here. Errors meant for the operator
(:class:`tactcal.errors.TactcalError`) are printed as one line on stderr with
their exit code: 2 bad input, 3 device fault or safe stop, 4 the data do not
support a frame (nothing written), 1 a check that failed (verify, doctor), and
128 + the signal's number after Ctrl-C (130), SIGTERM (143) or SIGHUP (129), each of
which ends a run in the same safe stop (:mod:`tactcal.run.stopsignals`).
"""

from __future__ import annotations

import importlib
import json
import os
import sys

import typer
from typer.models import CommandInfo

from tactcal.console import fix_columns
from tactcal.errors import TactcalError
from tactcal.run.stopsignals import StopRequest, stop_in, stop_on_signals, what_stopped
from tactcal.stdout_guard import guarded_stdout

# Help and usage errors as plain text (Click's layout): Rich's would load Rich and Markdown
# for every --help (half a second), and read brackets in option values as markup
app = typer.Typer(
    name="tactcal",
    help="Calibrate a tactile tool's transform on a robot flange by touch.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
bench_app = typer.Typer(help="Benchmarks: accuracy, control loop, parser, replay, command line, first run.",
                        no_args_is_help=True, rich_markup_mode=None)
sim_app = typer.Typer(help="Emulated devices on this machine (the device families' emulators).",
                      no_args_is_help=True, rich_markup_mode=None)
app.add_typer(bench_app, name="bench")
app.add_typer(sim_app, name="sim")

fix_columns()  # COLUMNS=0 would leave every Rich console, help and errors alike, printing nothing


def _version(value: bool) -> None:
    if value:
        from tactcal import __version__

        typer.echo(f"tactcal {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """Calibrate a tactile tool's transform on a robot flange by touch."""


# each module adds its commands to app / bench_app / sim_app when imported; a command line
# imports only its own command's modules, so `export-urdf` loads no compiler and no kinematics,
# and help, --version and completion of the command word load none (their one-line help is
# here; a test holds it equal to each command's own)
COMMAND_MODULES = {
    "calibrate": ["calibrate"], "verify": ["verify"], "doctor": ["doctor"],
    "export-urdf": ["export_urdf"], "track-edge": ["track_edge"],
    "sim": ["sim_cell"],
    "bench": ["bench_accuracy", "bench_loop", "bench_replay", "bench_cli"],
}
COMMAND_HELP = {
    "calibrate": "Calibrate the tactile tool's transform on the flange by touch.",
    "verify": "Check a calibrated tool frame on the arm: pivot, tracking and chain tests.",
    "doctor": "Check the links to the robot and/or the sensor; exit 0 only if they are healthy.",
    "export-urdf": "Export a calibrated tool frame as URDF; every URDF is checked by loading it "
                   "back.",
    "track-edge": "Trace an edge by touch with a calibrated tool frame (the paper's "
                  "demonstration).",
}

# Loops and estimators: one BLAS thread. The matrices are small or tall-and-thin (9 columns),
# where a second thread costs more in hand-offs than it computes, and idle BLAS workers spin on
# the core the control loop or an emulator needs (an 18000 x 9 SVD took 10x longer with two
# threads on a 2-core machine). Set by the command line for the commands that run a control
# loop, an emulator or the estimators, before NumPy loads; not by importing the library, not
# for export-urdf; an explicit setting in the environment wins.
BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
LOOP_COMMANDS = ("calibrate", "verify", "doctor", "track-edge", "sim", "bench")


def _command(argv: list[str]) -> str | None:
    """The command word of ``argv`` (None: help, completion, --version)."""
    words = [a for a in argv if not a.startswith("-")]
    return words[0] if words else None


def _completion_words() -> list[str] | None:
    """The words of the command line being completed (None: not completing). Bash passes them
    in COMP_WORDS, zsh, fish and PowerShell (through Typer) in _TYPER_COMPLETE_ARGS."""
    if not os.environ.get("_TACTCAL_COMPLETE"):
        return None
    line = os.environ.get("COMP_WORDS") or os.environ.get("_TYPER_COMPLETE_ARGS") or ""
    return line.split()[1:]


# Click's base of usage errors (Typer may vendor Click): what a bad option raises
_CLICK_EXCEPTION = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")
_stubs: list[CommandInfo] = []


def command_name(info: CommandInfo) -> str:
    """A registered command's name (Typer's: the function's, dashed, unless one is given)."""
    return info.name or info.callback.__name__.lower().replace("_", "-")


def _stub(name: str) -> None:
    """A placeholder that gives a command's name and one-line help without importing it."""
    def placeholder() -> None:  # never run: a command line naming it imports the real one
        raise typer.Exit(2)

    placeholder.__doc__ = COMMAND_HELP[name]
    info = CommandInfo(name=name, callback=placeholder, help=COMMAND_HELP[name])
    _stubs.append(info)
    app.registered_commands.append(info)


# The option values TAB completes without importing the command (its imports take a second):
# option -> the tactcal.completion function; a test holds this equal to each command's own
_URLS = {"--robot": "robot_urls", "--sensor": "sensor_urls"}
_PROFILES = {"--robot-profile": "robot_profiles", "--profile": "robot_profiles",
             "--sensor-profile": "sensor_profiles"}
VALUE_COMPLETIONS = {
    "calibrate": {**_URLS, **_PROFILES, "--sim-noise": "noise_models", "--procedure": "procedures"},
    "verify": {**_URLS, **_PROFILES, "--sim-noise": "noise_models", "--procedure": "procedures"},
    "track-edge": {**_URLS, **_PROFILES, "--sim-noise": "noise_models",
                   "--procedure": "procedures"},
    "doctor": {**_URLS, **_PROFILES},
    "export-urdf": {"--for": "tool_exports",
                    "--sensor-profile": "sensor_profiles"},
}


def _value_being_completed() -> tuple[str, str] | None:
    """(command, option) when bash completes the value of one of VALUE_COMPLETIONS' options
    (COMP_WORDS and COMP_CWORD say which word the cursor is on), else None."""
    if os.environ.get("_TACTCAL_COMPLETE") != "complete_bash":
        return None
    words = os.environ.get("COMP_WORDS", "").split()
    try:
        cword = int(os.environ.get("COMP_CWORD", ""))
    except ValueError:
        return None
    command = _command(words[1:])
    if not 2 <= cword <= len(words) or command not in VALUE_COMPLETIONS:
        return None
    option = words[cword - 1]
    return (command, option) if option in VALUE_COMPLETIONS[command] else None


def _value_stub(command: str, option: str) -> None:
    """A placeholder of ``command`` with the one option being completed, the real one's
    completion function: Typer completes it without the command's module."""
    import inspect

    from tactcal import completion

    def placeholder(**_: object) -> None:  # never run: only completed
        raise typer.Exit(2)

    fn = getattr(completion, VALUE_COMPLETIONS[command][option])
    placeholder.__signature__ = inspect.Signature([inspect.Parameter(
        "value", inspect.Parameter.KEYWORD_ONLY, annotation=str,
        default=typer.Option(None, option, autocompletion=fn))])
    app.registered_commands.append(CommandInfo(name=command, callback=placeholder))


def _register(argv: list[str] | None = None, *, lazy: bool = False) -> None:
    """Import the command modules ``argv`` needs; with no command word, all of them, or with
    ``lazy`` (help, --version, completion of the command word) none: placeholders instead."""
    wanted = COMMAND_MODULES.get(_command(argv or []) or "")
    if wanted is None and lazy:
        loaded = {command_name(c) for c in app.registered_commands}
        for name in COMMAND_HELP:
            if name not in loaded:
                _stub(name)
        return
    for stub in _stubs:  # the real commands replace any placeholder
        app.registered_commands.remove(stub)
    _stubs.clear()
    for name in wanted or [m for mods in COMMAND_MODULES.values() for m in mods]:
        importlib.import_module(f"tactcal.commands.{name}")
    if wanted is None or _command(argv or []) in ("sim", "bench"):
        from tactcal.registry import command_modules

        for module in command_modules():  # a device family's own sim / bench commands
            importlib.import_module(module)


def _fail(message: str, code: int, as_json: bool, prefix: str = "tactcal: error: ") -> None:
    """The one line on stderr, and with --json one object on stdout a script can read instead
    (unless the command printed its own already)."""
    sys.stderr.write(prefix + message + "\n")  # one line, its text as it is, whatever COLUMNS says
    sys.stderr.flush()
    if as_json:
        from tactcal import console

        if not console.json_printed:
            try:
                sys.stdout.write(json.dumps({"ok": False, "exit_code": code,
                                             "message": message}) + "\n")
                sys.stdout.flush()
            except (OSError, AttributeError):  # stdout closed or full: the line above said it
                pass
    sys.exit(code)


def main() -> None:
    from tactcal import console

    console.json_printed = False
    argv = sys.argv[1:]
    completing = _completion_words()
    words = argv if completing is None else completing
    if _command(words) in LOOP_COMMANDS:
        for var in BLAS_THREAD_VARS:
            os.environ.setdefault(var, "1")
    if completing is None:
        from tactcal import jit

        jit.start_for(argv)  # started already by python -m tactcal and the tactcal script
    value = _value_being_completed()
    if value is not None:
        _value_stub(*value)
    else:
        _register(words, lazy=True)
    as_json = completing is None and "--json" in argv
    stopped = None
    try:
        os.getcwd()
    except FileNotFoundError:
        _fail("the working directory was deleted: cd to a directory that exists and run the "
              "command again", 2, as_json)
    try:
        with stop_on_signals() as stopped, guarded_stdout():
            code = app(prog_name="tactcal", standalone_mode=False)  # also as python -m tactcal
        if isinstance(code, int) and code != 0:  # typer.Exit(code) inside a command
            raise SystemExit(code)
    except TactcalError as exc:
        _fail(str(exc), exc.exit_code, as_json)
    except typer.Abort:
        _fail("aborted", 1, as_json, "tactcal: ")
    except KeyboardInterrupt as exc:  # a stop signal outside a run on the arm
        what, code = what_stopped(exc)
        _fail(f"{what}; stopped before finishing: run the command again", code, as_json,
              "tactcal: ")
    except SystemExit as exc:
        # Typer turns any KeyboardInterrupt it sees into exit 130: say which signal
        if exc.code == 130 and stopped is not None and stopped.first is not None:
            what, code = what_stopped(StopRequest(stopped.first))
            _fail(f"{what}; stopped before finishing: run the command again", code, as_json,
                  "tactcal: ")
        raise
    except Exception as exc:
        if isinstance(exc, _CLICK_EXCEPTION):  # a usage error: as Click words it, plain text
            if as_json:
                _fail(exc.format_message(), exc.exit_code, True)
            exc.show()
            sys.exit(exc.exit_code)
        stop = stop_in(exc)  # a stop signal that C code wrapped into another error
        if stop is None:
            raise
        what, code = what_stopped(stop)
        _fail(f"{what}; stopped before finishing: run the command again", code, as_json,
              "tactcal: ")
