"""The default sessions folder keeps a bounded history.

Every run without ``--record`` writes ``YYYYmmdd-HHMMSS-<command>.mcap`` into the sessions
folder (:func:`tactcal.recording.session_dir`), about 9 MB a calibration. After each such run
the oldest of those recordings are removed so that ``TACTCAL_SESSIONS_KEEP`` remain (default
:data:`DEFAULT_KEEP`; 0 keeps every one). Never removed: the recording the run just closed,
one another run may still be writing (changed in the last :data:`BUSY_S` seconds), and any
file whose name is not one of ours (a ``--record`` name, a copy the user made there).
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

from tactcal.errors import InputError

DEFAULT_KEEP = 30
KEEP_VAR = "TACTCAL_SESSIONS_KEEP"
MAX_KEEP = 100_000
BUSY_S = 120.0  # a running recorder flushes every fraction of a second
OURS = re.compile(r"\d{8}-\d{6}-[a-z-]+(-\d+)?\.mcap")  # default_session_path's names


def keep_count() -> int:
    """How many default recordings to keep (0: all), from ``TACTCAL_SESSIONS_KEEP``."""
    text = os.environ.get(KEEP_VAR, "").strip()
    if not text:
        return DEFAULT_KEEP
    try:
        keep = int(text)
    except ValueError:
        keep = -1
    if not 0 <= keep <= MAX_KEEP:
        raise InputError(f"{KEEP_VAR}={text!r}: give a whole number of recordings to keep, "
                         f"0 to {MAX_KEEP} (0 keeps all)")
    return keep


def prune(folder: Path, current: Path, keep: int, now: float | None = None) -> list[Path]:
    """Remove the oldest of our recordings in ``folder`` beyond ``keep``; the removed ones.
    ``current`` (the run's own recording) and busy ones are never removed."""
    if keep <= 0:
        return []
    now = time.time() if now is None else now
    found = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return []
    for e in entries:
        if not OURS.fullmatch(e.name):
            continue
        try:
            if not e.is_file(follow_symlinks=False):
                continue
            found.append((e.stat(follow_symlinks=False).st_mtime, e.name, Path(e.path)))
        except OSError:
            continue
    found.sort(reverse=True)  # newest first; the same second: the later name first
    current = current.resolve()
    removed = []
    for mtime, _, path in found[keep:]:
        if path.resolve() == current or now - mtime < BUSY_S:
            continue
        try:
            path.unlink()
        except OSError:  # gone already, or not ours to remove: the next run tries again
            continue
        removed.append(path)
    return removed
