"""Every compiled kernel a control loop can reach is loaded by warm_up(), before the loop, and
a fresh install compiles them in the background while the command starts."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

from numba.core.registry import CPUDispatcher

from tactcal import jit
from tactcal.warmup import warm_up

# the modules whose kernels run inside the loops (live ticks, emulators)
LOOP_MODULES = ["tactcal.kinematics", "tactcal.estimators.signals", "tactcal.perception.pairing",
                "tactcal.perception.tactile", "tactcal.perception.taxel_health"]
HELPERS = {"_slope_into", "_log_so3"}  # called only from other kernels, compiled within them


def test_warm_up_compiles_every_loop_kernel() -> None:
    warm_up()
    for name in LOOP_MODULES:
        module = importlib.import_module(name)
        kernels = [v for v in vars(module).values() if isinstance(v, CPUDispatcher)]
        assert kernels, name
        for k in kernels:
            if k.py_func.__name__ in HELPERS:
                continue
            assert k.signatures, f"{name}.{k.py_func.__name__} is not compiled by warm_up()"


def _fresh(code: str, cache: Path, **env: str) -> str:
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "NUMBA_CACHE_DIR": str(cache), **env})
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout.strip()


COUNT_MISSES = """
from numba.core.registry import CPUDispatcher
import importlib
misses = 0
for ref in {kernels!r}:
    module, name = ref.rsplit(".", 1)
    misses += sum(getattr(importlib.import_module(module), name).stats.cache_misses.values())
print(misses)
"""

# the kernels of the parts the child compiles (jit.BACKGROUND_PARTS: "sensing", "online")
BACKGROUND_KERNELS = ["tactcal.perception.tactile._region_features",
                      "tactcal.estimators.signals._flange_velocity",
                      "tactcal.estimators.signals._contact_velocity"]


def test_a_fresh_cache_is_filled_in_the_background(tmp_path: Path) -> None:
    """No marker: one child compiles its parts' kernels into the cache while the warm-up
    compiles the rest, then loads the child's from there (no cache miss); the markers then
    stop a second start."""
    assert jit.BACKGROUND_PARTS == ("sensing", "online")
    got = _fresh("from tactcal import jit\n"
                 "assert not jit.kernels_cached()\n"
                 "jit.compile_in_background()\n"
                 "print(len(jit._children))\n"
                 "from tactcal.warmup import warm_up\n"
                 "warm_up()\n" + COUNT_MISSES.format(kernels=BACKGROUND_KERNELS), tmp_path)
    children, misses = got.splitlines()
    assert int(children) == 1 and int(misses) == 0
    assert _fresh("from tactcal import jit\njit.compile_in_background()\n"
                  "print(jit.kernels_cached(), len(jit._children))", tmp_path) == "True 0"


def test_a_run_paced_by_its_robot_starts_before_the_online_kernels(tmp_path: Path) -> None:
    """warm_up(later=True) waits for the child's first part only and leaves the online
    estimators' kernels alone; their first call waits for the child's second part and loads it
    from the cache (no miss). A robot that keeps its own time is not paced by the run."""
    online = BACKGROUND_KERNELS[1:]
    got = _fresh("from tactcal import jit\n"
                 "jit.compile_in_background()\n"
                 "from tactcal.warmup import warm_up\n"
                 "from tactcal.estimators import signals\n"
                 "warm_up(later=True)\n"
                 "print(len(signals._flange_velocity.signatures))\n"
                 "import numpy as np\n"
                 "t = np.arange(9) * 0.004\n"
                 "signals.flange_velocity(t, np.zeros((9, 3)), np.tile(np.eye(3), (9, 1, 1)), 4, 2)\n"
                 "print(len(signals._flange_velocity.signatures),"
                 " len(signals._contact_velocity.signatures))\n"
                 + COUNT_MISSES.format(kernels=online), tmp_path)
    assert got.splitlines() == ["0", "1 1", "0"]
    from tactcal.devices import PacedByRun
    from tactcal.drivers.fri.driver import FriRobot
    from tactcal.drivers.sim import SimRobot

    assert SimRobot.paced_by_run and not hasattr(FriRobot, "paced_by_run")
    assert isinstance(SimRobot.__new__(SimRobot), PacedByRun)


def test_a_child_marks_its_parts_so_no_command_needs_a_loop_for_them(tmp_path: Path) -> None:
    """A command that runs no loop (no warm-up of its own) still fills the cache once: the
    child marks each part when done, and only missing parts start again."""
    got = _fresh("from tactcal import jit\n"
                 "jit.compile_in_background()\n"
                 "jit.wait_for_background()\n"
                 "print(jit.kernels_cached())\n"
                 "jit.compile_in_background()\n"
                 "print(len(jit._children))", tmp_path)
    assert got.splitlines() == ["True", "0"]


def test_the_marker_follows_the_kernels_sources(tmp_path: Path, monkeypatch) -> None:
    """An edited kernel source is another marker: its cache entry is stale, so a background
    compile is due again."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(jit, "_cache", True)
    jit.mark_cached()
    assert jit.kernels_cached()
    src = tmp_path / "src"
    src.mkdir()
    for name in jit.KERNEL_SOURCES:
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        (src / name).write_text("x = 1\n")
    monkeypatch.setattr(jit, "__file__", str(src / "jit.py"))
    assert not jit.kernels_cached()


def test_no_cache_starts_no_background_compile(monkeypatch) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(jit, "_writable_dir", lambda p: False)
    monkeypatch.setattr(jit, "_children", [])
    jit.compile_in_background()
    assert jit._children == []


def test_the_command_line_starts_the_compile_only_for_a_loop(monkeypatch) -> None:
    """The first thing the tactcal script does: a command with compiled loops starts the child,
    help, completion and the other commands do not."""
    started: list[bool] = []
    monkeypatch.setattr(jit, "compile_in_background", lambda: started.append(True))
    monkeypatch.delenv("_TACTCAL_COMPLETE", raising=False)
    for argv in (["calibrate", "--help"], ["--help"], ["export-urdf", "t.yaml"], ["doctor"], []):
        jit.start_for(argv)
    assert started == []
    monkeypatch.setenv("_TACTCAL_COMPLETE", "complete_bash")
    jit.start_for(["calibrate"])
    assert started == []
    monkeypatch.delenv("_TACTCAL_COMPLETE")
    jit.start_for(["--json", "calibrate", "--sim"])
    jit.start_for(["track-edge"])
    assert started == [True, True]


def test_every_kernel_source_the_cache_marker_names_exists() -> None:
    # a moved module would otherwise read as "missing" forever, and a change to it would
    # leave a stale cache marked valid
    here = Path(jit.__file__).parent
    assert [n for n in jit.KERNEL_SOURCES if not (here / n).is_file()] == []


def test_the_collector_is_paused_for_the_compile_and_back_after() -> None:
    """Paused while the kernels compile (numba's garbage is not walked pass after pass), on
    again afterwards, and nothing frozen (that would change the collector for the run)."""
    got = _fresh("import gc\n"
                 "from tactcal import warmup\n"
                 "seen = []\n"
                 "part = warmup.PARTS['control']\n"
                 "warmup.PARTS['control'] = lambda: (seen.append(gc.isenabled()), part())\n"
                 "warmup.warm_up(later=True)\n"
                 "print(seen, gc.isenabled(), gc.get_freeze_count())",
                 Path(os.environ.get("NUMBA_CACHE_DIR") or Path(jit.__file__).parent / "__pycache__"),
                 TACTCAL_NO_BACKGROUND_COMPILE="1")
    assert got == "[False] True 0"
