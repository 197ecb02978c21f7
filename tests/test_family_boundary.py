"""The core knows no device family by name, and a family's driver knows the core only through
tactcal.devices (docs/writing-a-driver.md)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from tactcal import registry

ROOT = Path(__file__).parents[1]
# the families that ship, by the names a reader would spot: their protocols and controllers
FAMILY_WORDS = re.compile(r"\b(fri|krc|krl|agni)\b|fri_|krc_|agni_", re.IGNORECASE)
# known exceptions, each with the step that removes it (none left: the KRC's TOOL_DATA line is
# the FRI family's tool export, drivers/fri/krc_tool.py, behind export-urdf --for)
KNOWN: tuple[str, ...] = ()


def _docstrings(tree: ast.AST) -> set[int]:
    """ids of the string constants that are docstrings (text for the reader, like comments)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                out.add(id(body[0].value))
    return out


def _code_words(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every identifier, import and string of ``path`` that is not a comment
    or a docstring."""
    tree = ast.parse(path.read_text())
    docs = _docstrings(tree)
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            found.append((node.lineno, node.value))
        elif isinstance(node, ast.Name):
            found.append((node.lineno, node.id))
        elif isinstance(node, ast.Attribute):
            found.append((node.lineno, node.attr))
        elif isinstance(node, ast.FunctionDef | ast.ClassDef | ast.AsyncFunctionDef):
            found.append((node.lineno, node.name))
        elif isinstance(node, ast.ImportFrom):
            found.append((node.lineno, node.module or ""))
        elif isinstance(node, ast.alias):
            found.append((getattr(node, "lineno", 0), node.name))
    return found


def _named(path: Path) -> list[str]:
    return [f"{path.relative_to(ROOT)}:{line}: {text[:60]!r}"
            for line, text in _code_words(path) if FAMILY_WORDS.search(text)]


def _scheme_table() -> set[int]:
    """The lines of registry.py's built-in family table (BUILTIN_FAMILIES)."""
    tree = ast.parse((ROOT / "tactcal" / "registry.py").read_text())
    (node,) = [n for n in tree.body if isinstance(n, ast.Assign)
               and any(getattr(t, "id", "") == "BUILTIN_FAMILIES" for t in n.targets)]
    return set(range(node.lineno, node.end_lineno + 1))


def test_no_core_module_names_a_device_family_outside_the_scheme_table():
    # the core: tactcal/ and its own drivers (sim://, replay://), not the family folders
    core = [*sorted((ROOT / "tactcal").rglob("*.py")), *sorted((ROOT / "drivers").glob("*.py"))]
    hits = [h for path in core for h in _named(path)]
    table = _scheme_table()
    in_table = [h for h in hits if h.startswith("tactcal/registry.py:")
                and int(h.split(":")[1]) in table]
    assert len(in_table) >= 2, hits  # the fri and agni entries (and others)
    assert [h for h in hits if h not in in_table and not h.startswith(KNOWN)] == []


def test_a_family_named_in_code_is_seen_and_in_a_comment_or_docstring_is_not(tmp_path):
    path = tmp_path / "probe.py"
    code = ('"""Reads the FRI link, as the KRC sends it."""\n'
            "# AGNI's frames\n"
            'def f():\n    """The KRL side."""\n    return 1\n')
    path.write_text(code)
    assert [t for _, t in _code_words(path) if FAMILY_WORDS.search(t)] == []
    path.write_text(code + "QUALITY = 'fri'\ndef agni_frame():\n    pass\n"
                    "from tactcal.drivers.krc import x\n")
    assert sorted(t for _, t in _code_words(path) if FAMILY_WORDS.search(t)) == [
        "agni_frame", "fri", "tactcal.drivers.krc"]


# what the tactile module's family keeps of its own (its statistics and describe()): the channel
# nibbles, the other sensors on its bus, its protocol's device record; doctor shows them through
# the family's sensor_checks and sensor_rows, never by name
AGNI_KEYS = re.compile(r"\b(address_layout|address_why|rejected_frames|other_board_frames|"
                       r"module_sensor_id|sensor_type_id|serial_number)\b")


def test_the_core_reads_no_statistic_a_sensor_family_keeps_as_its_own():
    hits = [f"{path.relative_to(ROOT)}:{line}: {text[:60]!r}"
            for path in sorted((ROOT / "tactcal").rglob("*.py"))
            for line, text in _code_words(path) if AGNI_KEYS.search(text)]
    assert hits == []


def test_doctor_shows_a_sensor_familys_own_rows_and_checks():
    from tactcal.devices import Status

    stats = {"frames": 990, "rejected_frames": 10, "address_layout": "pipelined",
             "address_why": "word 37 carries 5, expected 4"}
    rows = dict(registry.sensor_doctor_rows("agni:///dev/ttyACM0", stats, {}))
    assert rows == {"channel nibbles": "pipelined, 10 frames refused"}
    (check,) = registry.doctor_checks("sensor", "agni:///dev/ttyACM0", stats, None)
    assert check.status is Status.FAIL and check.advice == stats["address_why"]
    # a sensor whose family adds nothing: no rows, no checks
    assert registry.sensor_doctor_rows("sim://", stats, {}) == []
    assert registry.doctor_checks("sensor", "sim://", stats, None) == []


def _family_folders() -> list[Path]:
    return sorted(p for p in (ROOT / "drivers").iterdir() if (p / "__init__.py").is_file())


@pytest.mark.parametrize("folder", _family_folders(), ids=lambda p: p.name)
def test_a_familys_driver_imports_only_the_edge_types_of_the_core(folder: Path):
    fam = registry.family(folder.name)
    # a family's command-line modules are the command line's (Family.commands)
    cli = {m.rsplit(".", 1)[1] for m in fam.commands}
    bad = []
    for path in sorted(folder.rglob("*.py")):
        if path.stem in cli:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0
                     else [a.name for a in node.names] if isinstance(node, ast.Import) else [])
            for name in names:
                if name.split(".")[0] == "tactcal" and name != "tactcal.devices" \
                        and not name.startswith(f"tactcal.drivers.{folder.name}"):
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {name}")
    assert bad == []


def test_every_family_folder_is_a_declared_family():
    declared = {f.name for f in registry.families()}
    assert {p.name for p in _family_folders()} <= declared


def test_re_estimation_imports_no_live_loop_module():
    import subprocess
    import sys

    live = ("tactcal.run.loop", "tactcal.run.procedure", "tactcal.run.servo", "tactcal.run.primitives",
            "tactcal.run.api", "tactcal.cli")
    code = ("import sys, tactcal.run.reestimate; print(' '.join(m for m in sys.modules "
            f"if m in {live!r}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
