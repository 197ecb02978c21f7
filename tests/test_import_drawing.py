"""The import drawing of tactcal at folder scale: the stages and the drivers, each importing only
what lies below it, with no circle (docs/architecture.md, "Import order").

An arrow is an import statement, at a module's top or inside a function (a deferred import is
still a dependency), that is not under ``if TYPE_CHECKING:`` (a name for the type checker is not
imported at run time). A name a module takes from ``tactcal.devices``'s lazy re-exports (PEP 562,
``devices._LAZY``) is an arrow from that module to where the name lives: the edge module lends
it, it does not import it itself. The registry's ``"module:name"`` references to a family's parts
are the plug-in boundary (loaded by name, as an entry point is) and draw no arrow.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

from tactcal import devices, registry

ROOT = Path(__file__).parents[1]

# The allowed order, top to bottom, in tiers: a stage may import the stages of the tiers below
# it (and itself), never one above and never one beside it. The chain the method reads is the
# command line -> run -> recording -> result -> estimators -> perception -> the shared modules;
# the others sit where their imports put them.
ORDER = (
    ("command line",),  # cli.py, __main__.py, completion.py, commands/, a family's own commands
    # drivers/: the device families and the core's sim and replay drivers; above the run, whose
    # real-time clock and stop signals a driver takes through devices' lent names
    ("drivers",),
    ("run",  # the live run, verification, tracking, re-estimation
     "health"),  # doctor's checks: they open a simulated world, never the run
    ("recording",  # the record
     "sim"),  # the simulated world (the sim driver's and the emulators')
    ("result",  # the gate, the frame, its exports and report
     "warmup"),  # warmup.py: compiles the estimators' and perception's kernels before a run
    ("estimators",),
    ("perception",),
    ("shared",),  # the other top-level modules: profiles, devices, registry, kinematics, ...
)
RANK = {s: i for i, tier in enumerate(ORDER) for s in tier}
TOP = {"cli": "command line", "__main__": "command line", "completion": "command line",
       "warmup": "warmup"}
FOLDERS = {"commands": "command line", "health": "health", "run": "run", "sim": "sim",
           "recording": "recording", "result": "result", "estimators": "estimators",
           "perception": "perception"}


def _family_commands() -> set[str]:
    """The modules of the families' own commands (Family.commands): the command line's part."""
    return {m for fam in registry.families() for m in fam.commands}


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = ["tactcal", "drivers", *rel.parts[1:]] if rel.parts[0] == "drivers" else list(rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _node(module: str, commands: set[str]) -> tuple[str, str] | None:
    """(node, stage) of a module of ours: a folder, a driver, or a shared module on its own."""
    parts = module.split(".")
    if parts[0] != "tactcal":
        return None
    if any(module == c or module.startswith(c + ".") for c in commands):
        return "commands/", "command line"
    if len(parts) == 1:
        return "tactcal", "shared"
    if parts[1] == "drivers":
        return "drivers/" + (parts[2] if len(parts) > 2 else ""), "drivers"
    if parts[1] in FOLDERS:
        return parts[1] + "/", FOLDERS[parts[1]]
    if parts[1] in TOP:
        return parts[1], TOP[parts[1]]
    return parts[1], "shared"


def _type_checking_only(tree: ast.AST) -> set[int]:
    """ids of the import nodes under ``if TYPE_CHECKING:``."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            out |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return out


def _existing(module: str) -> str:
    """``module``, or its package when the last part is a name imported from it."""
    rel = module.split(".")[1:]
    if rel and rel[0] == "drivers":
        base, rel = ROOT / "drivers", rel[1:]
    else:
        base = ROOT / "tactcal"
    if not rel or (base.joinpath(*rel).with_suffix(".py")).is_file() or \
            base.joinpath(*rel).is_dir():
        return module
    return module.rpartition(".")[0]


def _imports(path: Path, module: str) -> list[tuple[str, int]]:
    """(imported module, line) of every run-time import of ``path``."""
    tree = ast.parse(path.read_text())
    skip = _type_checking_only(tree)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    lazy = getattr(devices, "_LAZY", {})
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            out.append((source, node.lineno))
            for alias in node.names:
                if source == "tactcal.devices" and alias.name in lazy:
                    out.append((lazy[alias.name].partition(":")[0], node.lineno))
                elif source.startswith("tactcal"):
                    out.append((_existing(f"{source}.{alias.name}"), node.lineno))
    return out


def drawing() -> tuple[dict[str, str], dict[tuple[str, str], list[str]]]:
    """(node -> stage, (from, to) -> where) over tactcal/ and drivers/."""
    commands = _family_commands()
    stage: dict[str, str] = {}
    arrows: dict[tuple[str, str], list[str]] = defaultdict(list)
    for path in sorted([*(ROOT / "tactcal").rglob("*.py"), *(ROOT / "drivers").rglob("*.py")]):
        if path.name.endswith(".launch.py"):  # ROS 2 launch files: read by ros2 launch
            continue
        module = _module(path)
        me = _node(module, commands)
        stage[me[0]] = me[1]
        for target, line in _imports(path, module):
            to = _node(target, commands)
            if to is not None and to[0] != me[0]:
                stage[to[0]] = to[1]
                arrows[me[0], to[0]].append(f"{path.relative_to(ROOT)}:{line} {target}")
    return stage, arrows


def _circles(nodes: set[str], arrows) -> list[list[str]]:
    """The strongly connected parts of more than one node (Tarjan)."""
    out_of = defaultdict(list)
    for a, b in arrows:
        out_of[a].append(b)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in out_of[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                on.discard(w)
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                found.append(sorted(part))

    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return found


def test_every_stage_of_the_drawing_is_in_the_stated_order():
    stage, _ = drawing()
    assert set(stage.values()) <= set(RANK)
    # the stages the layout has as folders are all there
    assert {"run/", "perception/", "estimators/", "result/", "recording/", "health/", "sim/",
            "commands/", "drivers/fri", "drivers/agni"} <= set(stage)


def _against_the_order(stage: dict[str, str], arrows) -> list[str]:
    """The arrows up a tier or across to a stage beside (the same stage's nodes may import each
    other: the circle test watches them)."""
    return [f"{a} ({stage[a]}) -> {b} ({stage[b]}): {where[0]}"
            for (a, b), where in sorted(arrows.items())
            if RANK[stage[b]] < RANK[stage[a]]
            or (RANK[stage[b]] == RANK[stage[a]] and stage[b] != stage[a])]


def test_no_arrow_points_back_up_or_across():
    stage, arrows = drawing()
    assert _against_the_order(stage, arrows) == []


def test_an_arrow_up_or_across_is_seen():
    stage = {"perception/": "perception", "run/": "run", "health/": "health", "cli": "command line"}
    arrows = {("perception/", "run/"): ["up"], ("run/", "health/"): ["across"],
              ("cli", "run/"): ["down"]}
    assert [line.split(":")[0] for line in _against_the_order(stage, arrows)] == [
        "perception/ (perception) -> run/ (run)", "run/ (run) -> health/ (health)"]


def test_the_drawing_has_no_circle():
    stage, arrows = drawing()
    circles = _circles(set(stage), arrows)
    said = [" <-> ".join(c) + ": " + "; ".join(
        arrows[a, b][0] for a in c for b in c if (a, b) in arrows) for c in circles]
    assert said == []


def test_the_drawing_sees_a_deferred_import_and_skips_a_type_checking_one(tmp_path):
    code = ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from tactcal.run import api\n"
            "def f():\n    from tactcal.result import gate\n")
    path = tmp_path / "m.py"
    path.write_text(code)
    got = [m for m, _ in _imports(path, "tactcal.perception.m")]
    assert any(m.startswith("tactcal.result") for m in got)
    assert not any(m.startswith("tactcal.run") for m in got)


def test_a_circle_is_seen():
    assert _circles({"a", "b", "c"}, {("a", "b"): [], ("b", "a"): [], ("b", "c"): []}) == [
        ["a", "b"]]
