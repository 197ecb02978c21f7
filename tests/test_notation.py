"""One notation for transforms (docs/architecture.md, "Notation"): ``a_T_b`` the pose of frame b
in frame a, ``a_R_b`` its rotation, ``r_ab`` its translation; ``e_T_s`` the unknown. Pinocchio's
own spelling (``aMb``) only where its API is read (``data.oMf``, ``data.oMi``)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).parents[1]
# R_es, T_es, R_gs0, T_se: the frame pair after the letter, the older spelling
PAIR_AFTER = re.compile(r"(^|_)[RT]_[gesl][gesl]\d*($|_)")
# oMe, eMs: Pinocchio's aMb as a name of ours
PINOCCHIO = re.compile(r"^[a-z]M[a-z]\d*$")
PINOCCHIO_FIELDS = {"oMf", "oMi"}  # pinocchio.Data's frame and joint placements


def _names(path: Path) -> list[tuple[int, str, bool]]:
    """(line, name, is a field read off another object) of every name ``path`` binds or uses."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Name):
            out.append((node.lineno, node.id, False))
        elif isinstance(node, ast.Attribute):
            out.append((node.lineno, node.attr, True))
        elif isinstance(node, ast.arg):
            out.append((node.lineno, node.arg, False))
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            out.append((node.lineno, node.name, False))
        elif isinstance(node, ast.keyword) and node.arg:
            out.append((node.lineno, node.arg, False))
    return out


def offences(path: Path) -> list[str]:
    bad = []
    for line, name, field in _names(path):
        if PAIR_AFTER.search(name) or (PINOCCHIO.match(name)
                                       and not (field and name in PINOCCHIO_FIELDS)):
            bad.append(f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}:"
                       f"{line}: {name}")
    return bad


def test_the_code_spells_transforms_one_way():
    files = [p for d in ("tactcal", "drivers", "tests") for p in sorted((ROOT / d).rglob("*.py"))]
    assert [o for p in files for o in offences(p)] == []


def test_the_docs_spell_transforms_one_way():
    texts = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    bad = [f"{p.name}: {m.group(0)}" for p in texts
           for m in re.finditer(r"\b(R_es|T_es|R_gs|oMe|eMs)\b", p.read_text())]
    assert bad == []


def test_an_older_spelling_is_seen(tmp_path):
    path = tmp_path / "m.py"
    path.write_text("def f(R_es, g_T_e, data):\n    oMe = data.oMf[0]\n    T_es0 = 1\n"
                    "    return e_R_s, r_es, data.oMi\n")
    assert [o.rsplit(": ", 1)[1] for o in offences(path)] == ["R_es", "oMe", "T_es0"]
