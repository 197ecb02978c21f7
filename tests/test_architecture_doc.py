"""docs/architecture.md's "Layout as built" is the tree as built: every folder of tactcal/ and
every device family under drivers/ is on it, and every module it names exists."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).parents[1]
DOC = ROOT / "docs" / "architecture.md"


def _layout() -> str:
    text = DOC.read_text()
    section = text[text.index("## Layout as built"):]
    return section[section.index("```") + 3:section.index("```", section.index("```") + 3)]


def test_every_folder_of_the_tree_is_on_the_layout():
    layout = _layout()
    named = set(re.findall(r"(?:^\s*|, )([a-z_]+)/", layout, flags=re.MULTILINE))
    folders = {p.parent.name for p in (ROOT / "tactcal").glob("*/*.py")}
    families = {p.name for p in (ROOT / "drivers").iterdir() if (p / "__init__.py").is_file()}
    assert (folders | families) - named == set()


def test_every_module_the_layout_names_exists():
    layout = _layout()
    modules = set(re.findall(r"\b([a-z_]+\.py)\b", layout))
    assert len(modules) > 20, modules
    here = {p.name for d in ("tactcal", "drivers") for p in (ROOT / d).rglob("*.py")}
    assert modules - here == set()
