"""Compiled kernels: where their cache lives, and compiling them beside the start-up.

:func:`kernel` is how every module declares one. numba compiles a kernel on its first call
for each kind of argument (or loads it from the cache): numba caches compiled code next to
the module, which a read-only install (a container, a system service) does not allow, and
then refuses at import ("no locator available"): the cache goes to the first place the user
can write, else kernels are compiled in memory on each run. Nothing is compiled on import.

A fresh install has an empty cache, and compiling the control loops' kernels takes seconds
of one core. :func:`compile_in_background` starts part of that in a child process (``python
-m tactcal.warmup sensing online``) at the command line's start, while this process imports,
loads its profiles and compiles the rest itself on the other core; :func:`wait_for_background`
is where a loop's warm-up (:mod:`tactcal.warmup`) then waits for the parts it needs and loads
them from the cache. The child marks each part in a file beside the cache when it is done
(the parent waits for the marks, not for the child's end), so a later run starts no child.
"""

from __future__ import annotations

import atexit
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

_cache: bool | None = None
_children: list[subprocess.Popen] = []
_later: dict[str, Callable[[], None]] = {}  # the parts a warm-up left for later (defer)
# the parts python -m tactcal.warmup compiles in one child, in this order; the warm-up compiles
# the others (tactcal.warmup.PARTS) in the command's own process meanwhile: two cores, both busy
BACKGROUND_PARTS = ("sensing", "online")
_POLL_S = 0.01  # how often a waiting parent looks for the child's marks
# the sources of the loop kernels: a change to any of them makes the marker another
KERNEL_SOURCES = ("jit.py", "warmup.py", "kinematics.py", "perception/pairing.py",
                  "perception/tactile.py", "perception/taxel_health.py", "estimators/signals.py")
BACKGROUND_TIMEOUT_S = 300.0
# the commands whose loops run compiled kernels: on a fresh install part of them is compiled in
# a child process while the command imports
COMPILE_COMMANDS = ("calibrate", "verify", "track-edge", "sim", "bench")
# the child compiles and never multiplies matrices: no BLAS threads (the command line sets the
# command's own, tactcal.cli.BLAS_THREAD_VARS)
_CHILD_BLAS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _writable_dir(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError:
        return False
    return True


def _choose_cache() -> Path | None:
    """Point numba's cache at a writable place once per process; None: none can be had."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])  # the user's choice (numba reads it itself)
    beside = Path(__file__).parent / "__pycache__"
    if _writable_dir(beside):
        return beside  # an ordinary install: beside the modules, as numba does by default
    from numba.core import config

    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    for place in (Path(xdg) / "tactcal" / "numba",
                  Path(tempfile.gettempdir()) / f"tactcal-numba-{os.getuid()}"):
        if _writable_dir(place):
            config.CACHE_DIR = str(place)
            return place
    return None


def kernel(fn: Callable) -> Callable:
    """``numba.njit(nogil=True)``, cached where this user can write (compiled on first call)."""
    global _cache
    from numba import njit

    if _cache is None:
        _cache = _choose_cache() is not None
    return njit(cache=_cache, nogil=True)(fn)


def _marker(root: Path, part: str) -> Path:
    """The file that says this install's loop kernels of ``part`` (one of BACKGROUND_PARTS)
    are in the cache under ``root``."""
    import hashlib
    from importlib.metadata import PackageNotFoundError, version

    here = Path(__file__).parent
    key = [sys.version, sys.executable]
    try:
        key.append(version("numba"))
    except PackageNotFoundError:
        pass
    for name in KERNEL_SOURCES:
        try:
            st = (here / name).stat()
            key.append(f"{name}:{st.st_mtime_ns}:{st.st_size}")
        except OSError:
            key.append(f"{name}:missing")
    digest = hashlib.sha256("\n".join(key).encode()).hexdigest()[:16]
    return root / f"tactcal-kernels-{digest}-{part}.ok"


def _missing(root: Path) -> list[str]:
    return [part for part in BACKGROUND_PARTS if not _marker(root, part).exists()]


def kernels_cached() -> bool:
    """Whether this install's loop kernels are all in the cache (False: no cache at all)."""
    root = _choose_cache()
    return root is not None and not _missing(root)


def mark_cached(parts: tuple[str, ...] = BACKGROUND_PARTS) -> None:
    """Note that these parts' kernels are in the cache now (a warm-up or a background child
    just compiled or loaded them with caching on)."""
    if not _cache:
        return
    root = _choose_cache()
    if root is None:
        return
    for part in parts:
        marker = _marker(root, part)
        if not marker.exists():
            try:
                marker.write_bytes(b"")
            except OSError:  # a cache we could write a moment ago: the next start is slower
                pass


def start_for(argv: list[str]) -> None:
    """The command line's first step: a command whose loop runs compiled kernels starts the
    background compile (help and completion do not). Called before Typer loads, so the child
    compiles while this process imports; again by the command line (then nothing)."""
    if os.environ.get("_TACTCAL_COMPLETE") or "--help" in argv:
        return
    words = [a for a in argv if not a.startswith("-")]
    if words and words[0] in COMPILE_COMMANDS:
        compile_in_background()


def compile_in_background() -> None:
    """Start compiling the loop kernels the cache lacks in a child process; no cache
    (compiled in memory) or a cache that has them: nothing."""
    if _children or os.environ.get("TACTCAL_NO_BACKGROUND_COMPILE"):
        return
    root = _choose_cache()
    if root is None:
        return
    missing = _missing(root)
    if not missing:
        return
    try:
        child = subprocess.Popen([sys.executable, "-m", "tactcal.warmup", *missing],
                                 stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL,
                                 env={**dict.fromkeys(_CHILD_BLAS, "1"), **os.environ})
    except OSError:  # no process to be had: this one compiles them itself, later
        return
    _children.append(child)
    atexit.register(_end_children)


def defer(part: str, load: Callable[[], None]) -> None:
    """A warm-up left ``part`` for later (:mod:`tactcal.warmup`): ``load`` loads it where its
    kernels are first needed (:func:`ensure`), so their callers need not import the warm-up."""
    _later[part] = load


def ensure(part: str) -> None:
    """Where kernels of ``part`` are first needed: load it if a warm-up left it for later (a
    dict look-up otherwise)."""
    load = _later.pop(part, None)
    if load is not None:
        load()


def wait_for_background(parts: tuple[str, ...] = BACKGROUND_PARTS,
                        timeout_s: float = BACKGROUND_TIMEOUT_S) -> None:
    """Wait until the background compile has marked ``parts`` (or has ended); their kernels
    then load from the cache. A child that fails or hangs is ended, and this process compiles
    what it needs itself."""
    if not _children:
        return
    root = _choose_cache()
    marks = [_marker(root, p) for p in parts if p in BACKGROUND_PARTS] if root else []
    child = _children[0]
    deadline = time.monotonic() + timeout_s
    while child.poll() is None and not all(m.exists() for m in marks):
        if time.monotonic() > deadline:
            child.kill()
            child.wait()
            break
        time.sleep(_POLL_S)
    if child.poll() is None and root and not _missing(root):
        try:  # every part marked: the child is on its way out
            child.wait(5.0)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
    if child.poll() is not None:  # ended: whatever it did not mark, this process compiles
        _children.clear()


def _end_children() -> None:
    """A command that ends before its loop (a refused option) leaves no compiler running."""
    while _children:
        child = _children.pop()
        if child.poll() is None:
            child.terminate()
            try:
                child.wait(5.0)
            except subprocess.TimeoutExpired:
                child.kill()
