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


def test_no_core_module_names_a_device_family_outside_the_scheme_table():
    hits = []
    for path in sorted((ROOT / "tactcal").rglob("*.py")):
        for line, text in _code_words(path):
            if FAMILY_WORDS.search(text):
                hits.append(f"{path.relative_to(ROOT)}:{line}: {text[:60]!r}")
    table = [h for h in hits if h.startswith("tactcal/registry.py")]
    assert len(table) >= 2, table  # BUILTIN_FAMILIES: the fri and agni entries (and others)
    assert [h for h in hits if h not in table and not h.startswith(KNOWN)] == []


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
