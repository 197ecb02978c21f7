"""Write files whole or not at all, and never over a result without leave."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from tactcal.errors import InputError


class OutputExists(InputError, FileExistsError):
    """The output file is there already and ``force`` was not given."""


def check_writable(path: Path, force: bool) -> None:
    """Fail before any work if ``path`` exists and may not be replaced."""
    if path.exists() and not force:
        raise OutputExists(f"{path} exists already; pass --force to replace it")


def atomic_write(path: Path, data: str | bytes, force: bool = False) -> None:
    """Write to a temporary file beside ``path``, fsync, then rename over it."""
    path = Path(path)
    check_writable(path, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # as open() would: mkstemp makes files 0600
        with os.fdopen(fd, mode) as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
