"""The ``tactcal`` command line: a thin Typer app over the library.

Every command module registers itself here. Errors meant for the operator
(:class:`tactcal.errors.TactcalError`) are printed as one line on stderr with
their exit code: 2 bad input, 3 device fault or safe stop, 4 the data do not
support a frame (nothing written), 1 a check that failed (verify, doctor), and
128 + the signal's number after Ctrl-C (130), SIGTERM (143) or SIGHUP (129), each of
which ends a run in the same safe stop (:mod:`tactcal.stopsignals`).
"""

from __future__ import annotations

import importlib
import os
import sys

import typer
from rich.console import Console

from tactcal.errors import TactcalError
from tactcal.stopsignals import StopRequest, stop_in, stop_on_signals, what_stopped

app = typer.Typer(
    name="tactcal",
    help="Calibrate a tactile tool's transform on a robot flange by touch.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
bench_app = typer.Typer(help="Benchmarks: accuracy, control loop, parser, replay.",
                        no_args_is_help=True)
sim_app = typer.Typer(help="Emulated devices on this machine (KRC over UDP, sensor on a pty).",
                      no_args_is_help=True)
app.add_typer(bench_app, name="bench")
app.add_typer(sim_app, name="sim")

err_console = Console(stderr=True, soft_wrap=True)  # an error stays one line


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
# imports only its own command's modules, so `export-urdf` loads no compiler and no kinematics
COMMAND_MODULES = {
    "calibrate": ["calibrate"], "verify": ["verify"], "doctor": ["doctor"],
    "export-urdf": ["export_urdf"], "track-edge": ["track_edge"],
    "sim": ["sim_krc", "sim_sensor", "sim_cell"],
    "bench": ["bench_accuracy", "bench_loop", "bench_parser", "bench_replay"],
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


def _register(argv: list[str] | None = None) -> None:
    """Import the command modules ``argv`` needs (all of them for help, completion, or None)."""
    wanted = COMMAND_MODULES.get(_command(argv or []) or "")
    for name in wanted or [m for mods in COMMAND_MODULES.values() for m in mods]:
        importlib.import_module(f"tactcal.commands.{name}")


def main() -> None:
    if _command(sys.argv[1:]) in LOOP_COMMANDS:
        for var in BLAS_THREAD_VARS:
            os.environ.setdefault(var, "1")
    _register(sys.argv[1:])
    stopped = None
    try:
        with stop_on_signals() as stopped:
            app()
    except TactcalError as exc:
        err_console.print(f"[bold red]tactcal: error:[/] {exc}", highlight=False)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt as exc:  # a stop signal outside a run on the arm
        what, code = what_stopped(exc)
        err_console.print(f"tactcal: {what}; stopped before finishing: run the command again",
                          highlight=False)
        sys.exit(code)
    except SystemExit as exc:
        # Typer turns any KeyboardInterrupt it sees into a silent exit 130: say which signal
        if exc.code == 130 and stopped is not None and stopped.first is not None:
            what, code = what_stopped(StopRequest(stopped.first))
            err_console.print(f"tactcal: {what}; stopped before finishing: run the command again",
                              highlight=False)
            sys.exit(code)
        raise
    except Exception as exc:
        stop = stop_in(exc)  # a stop signal that C code wrapped into another error
        if stop is None:
            raise
        what, code = what_stopped(stop)
        err_console.print(f"tactcal: {what}; stopped before finishing: run the command again",
                          highlight=False)
        sys.exit(code)
