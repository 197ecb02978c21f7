"""The package as it meets a machine: read-only installs, imports without side effects."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tactcal import jit
from tactcal.frames import make_T
from tactcal.result.toolframe import ToolFrame


def _frame() -> ToolFrame:
    return ToolFrame(T=make_T(np.eye(3), np.array([0.01, -0.02, 0.05])), parent_frame="lwr_flange",
                     covariance=np.diag([1e-8] * 3 + [1e-6] * 3))


def _python(code: str, env: dict | None = None) -> str:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                         text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_import_leaves_the_process_alone() -> None:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    got = _python("""
        import os, tactcal, tactcal.run.procedure, tactcal.estimators.batch
        print([os.environ.get(v) for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")])
    """, env)
    assert got == "[None, None]"


def test_importing_the_library_and_its_run_api_leaves_the_environment_alone() -> None:
    got = _python("""
        import os
        before = dict(os.environ)
        import tactcal, tactcal.run
        print(dict(os.environ) == before)
    """)
    assert got == "True"


@pytest.mark.parametrize("argv,threads", [
    (["calibrate", "--help"], "1"), (["sim", "krc", "--help"], "1"),
    (["export-urdf", "--help"], None), (["--version"], None),
])
def test_one_blas_thread_only_for_the_commands_that_run_loops(argv, threads) -> None:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    got = _python(f"""
        import os, sys
        sys.argv = ["tactcal", *{argv!r}]
        from tactcal.cli import main
        try:
            main()
        except SystemExit as exc:
            assert not exc.code, exc.code
        print(repr(os.environ.get("OPENBLAS_NUM_THREADS")))
    """, env)
    assert got.splitlines()[-1] == repr(threads)


def test_export_urdf_loads_no_compiler(tmp_path: Path) -> None:
    _frame().save(tmp_path / "t.yaml")
    got = _python(f"""
        import sys
        sys.argv = ["tactcal", "export-urdf", {str(tmp_path / "t.yaml")!r},
                    "-o", {str(tmp_path / "t.urdf")!r}]
        from tactcal.cli import main
        try:
            main()
        except SystemExit as exc:
            assert not exc.code, exc.code
        print("numba" in sys.modules, "llvmlite" in sys.modules)
    """)
    assert got == "False False"
    assert "<link name=\"tactile_tool\"" in (tmp_path / "t.urdf").read_text()


def test_version() -> None:
    from tactcal import __version__

    out = subprocess.run([sys.executable, "-c", "from tactcal.cli import main; main()",
                          "--version"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == f"tactcal {__version__}"


def test_cache_falls_back_to_a_writable_place(monkeypatch: pytest.MonkeyPatch,
                                              tmp_path: Path) -> None:
    """Package directory and HOME unwritable: the per-user temporary directory."""
    from numba.core import config

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "ro"))
    monkeypatch.setattr(jit.tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    monkeypatch.setattr(config, "CACHE_DIR", "")
    real = jit._writable_dir
    monkeypatch.setattr(jit, "_writable_dir",
                        lambda p: "ro" not in p.parts and "__pycache__" not in p.parts and real(p))
    assert jit._choose_cache()
    assert config.CACHE_DIR == str(tmp_path / "tmp" / f"tactcal-numba-{os.getuid()}")


def test_no_writable_place_compiles_in_memory(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(jit, "_writable_dir", lambda p: False)
    monkeypatch.setattr(jit, "_cache", None)
    assert not jit._choose_cache()

    @jit.kernel
    def twice(x: float) -> float:
        return 2.0 * x

    assert twice(2.5) == 5.0  # no cache, and no "no locator available" either


@pytest.mark.slow
def test_read_only_install_and_home(tmp_path: Path) -> None:
    """A non-editable install on a read-only mount, HOME read-only: both commands run."""
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("needs root and unshare(1) for a private read-only mount")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    root = Path(__file__).resolve().parents[1]
    subprocess.run([str(venv / "bin" / "pip"), "install", "-q", str(root)], check=True)
    _frame().save(tmp_path / "t.yaml")
    (tmp_path / "home").mkdir()
    (tmp_path / "work").mkdir()
    script = f"""
        set -e
        for d in {venv} {tmp_path / "home"}; do mount --bind $d $d; mount -o remount,bind,ro $d; done
        export HOME={tmp_path / "home"}
        cd {tmp_path / "work"}
        ! touch {venv}/probe 2>/dev/null
        {venv}/bin/tactcal export-urdf {tmp_path / "t.yaml"} -o out.urdf
        {venv}/bin/tactcal calibrate --sim --seed 1 -o t.yaml --record r.mcap
    """
    out = subprocess.run(["unshare", "-m", "bash", "-c", textwrap.dedent(script)],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (tmp_path / "work" / "t.yaml").is_file()


def test_panda_without_its_extra_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.metadata

    from tactcal.profile import ProfileError, load_robot

    real = importlib.metadata.distribution

    def missing(name: str) -> importlib.metadata.Distribution:
        if name == "example-robot-data":
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "distribution", missing)
    with pytest.raises(ProfileError, match=r"pip install 'tactcal\[panda\]'"):
        load_robot("panda").urdf_path()


def test_every_package_of_the_source_tree_is_installed() -> None:
    """An editable install finds every directory; ``pip install .`` ships only the packages
    pyproject.toml lists (tactcal.health was missing once: doctor died at import)."""
    root = Path(__file__).resolve().parent.parent
    text = (root / "pyproject.toml").read_text()
    listed = set(text.split("packages = [", 1)[1].split("]", 1)[0].replace('"', "").replace(
        ",", " ").split())
    dirs = {"tactcal": root / "tactcal", "tactcal.drivers": root / "drivers",
            "tactcal.profiles": root / "profiles"}
    found = set()
    for name, base in dirs.items():
        for init in base.rglob("__init__.py"):
            rel = init.parent.relative_to(base)
            if any(part.startswith(".") or part == "__pycache__" for part in rel.parts):
                continue
            found.add(".".join([name, *rel.parts]))
    assert found - listed == set(), "add these to [tool.setuptools] packages"
