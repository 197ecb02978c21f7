"""One word, one thing: the core defines each of these names once."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]


def _definitions(name: str) -> list[str]:
    out = []
    for path in sorted((ROOT / "tactcal").rglob("*.py")):
        for node in ast.parse(path.read_text()).body:  # module level: methods are their own
            if isinstance(node, ast.ClassDef | ast.FunctionDef) and node.name == name:
                out.append(str(path.relative_to(ROOT)))
    return out


@pytest.mark.parametrize("name,home", [
    ("Check", "tactcal/devices.py"),  # a health verdict: doctor's and a family's checks
    ("check_frame", "tactcal/result/gate.py"),  # the gate: a frame the data do not support
    ("tool_frame", "tactcal/result/toolframe.py"),  # a solve's frame, beside ToolFrame
])
def test_one_definition(name: str, home: str) -> None:
    assert _definitions(name) == [home]
