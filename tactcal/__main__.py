"""``python -m tactcal``: the command line, as the ``tactcal`` script runs it."""

from __future__ import annotations

import sys


def main() -> None:
    if sys.argv[1:] == ["--version"]:  # answered before Typer and Rich load
        from tactcal import __version__

        sys.stdout.write(f"tactcal {__version__}\n")
        return
    from tactcal import jit

    jit.start_for(sys.argv[1:])  # a fresh install's compile child first: it runs while Typer loads
    from tactcal.cli import main as cli_main

    cli_main()


if __name__ == "__main__":
    main()
