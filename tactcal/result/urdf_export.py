"""A tool frame as URDF: a fragment, the arm's URDF with the tool added, or a xacro macro.

Each text is checked before anyone sees it: it is loaded with Pinocchio and the
flange -> tool transform of the loaded model must equal the tool frame's
``e_T_s`` to :data:`CHECK_TOL` (a fragment is wrapped in a minimal robot whose
root is the parent link; the xacro is expanded first, with the ``xacro``
package when installed). The URDF holds (REP-199)::

    <joint name="PARENT_to_CHILD" type="fixed">   parent link = the tool frame's parent_frame
    <link name="CHILD">                            default child = its child_frame (tactile_tool)

Origins are written with ``repr`` floats, the shortest text that reads back to
the same double, so nothing is lost on the way. The optional pad box lies
behind the sensing surface: its top face is the tool frame's z = 0 plane.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tactcal.errors import InputError, TactcalError
from tactcal.frames import R_from_quat
from tactcal.profile import SensorProfile
from tactcal.result.toolframe import ToolFrame, rpy_exact, valid_name

CHECK_TOL = 1e-9  # largest |entry| of the 4 x 4 difference (rotation and metres)
XACRO_NS = "http://www.ros.org/wiki/xacro"
DEFAULT_PAD_THICKNESS_M = 0.004
_CLOSE_ROBOT = re.compile(r"</robot\s*>")
_CHILD_INDENT = re.compile(r"^([ \t]*)<(?:link|joint)\b", re.MULTILINE)
# xacro's own tags: a macro of that name could not be called
_XACRO_RESERVED = {"arg", "attribute", "call", "element", "if", "include", "insert_block",
                   "load_yaml", "macro", "property", "unless"}


class URDFCheckError(TactcalError):
    """An exported URDF did not load back to the same transform (a check that failed)."""

    exit_code = 1


@dataclass(frozen=True)
class PadBox:
    """The sensor pad as a box (m): x, y extent and the thickness behind the surface."""

    size_x: float
    size_y: float
    thickness: float

    def __post_init__(self) -> None:
        for name in ("size_x", "size_y", "thickness"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0.0 < v <= 1.0):
                raise InputError(f"pad box: {name} = {v!r} m: must be in (0, 1] m")

    @classmethod
    def from_sensor(cls, sensor: SensorProfile,
                    thickness_m: float = DEFAULT_PAD_THICKNESS_M) -> PadBox:
        """The pad of a sensor profile (x along the columns, y along the rows)."""
        sx, sy = sensor.size_m
        return cls(float(sx), float(sy), float(thickness_m))


def joint_name(parent: str, child: str) -> str:
    return f"{parent}_to_{child}"


def _f(x: float) -> str:
    # repr: the shortest text that reads back to the same double; + 0.0 turns -0.0 into 0.0
    return repr(float(x) + 0.0)


def _v(xs: Sequence[float]) -> str:
    return " ".join(_f(x) for x in xs)


def _checked_names(frame: ToolFrame, child: str | None) -> tuple[str, str]:
    """(parent, child) for the export; both must be plain names, and different."""
    child = frame.child_frame if child is None else child
    for what, name in (("parent frame", frame.parent_frame), ("child name", child)):
        if not valid_name(name):
            raise InputError(f"{what} {name!r}: not a valid link name "
                             "(letters, digits, underscore; not starting with a digit)")
    if child == frame.parent_frame:
        raise InputError(f"child name {child!r}: must differ from the parent frame")
    return frame.parent_frame, child


def _tool_lines(frame: ToolFrame, parent: str, child: str, pad: PadBox | None) -> list[str]:
    """The joint and link elements, one line each, indented by two spaces per level.

    ``parent`` and ``child`` are validated names or fixed xacro expressions;
    nothing else from the input reaches the XML.
    """
    lines = [
        f'<joint name="{joint_name(parent, child)}" type="fixed">',
        f'  <parent link="{parent}"/>',
        f'  <child link="{child}"/>',
        f'  <origin xyz="{_v(frame.translation)}" rpy="{_v(rpy_exact(frame.rotation))}"/>',
        "</joint>",
    ]
    if pad is None:
        lines.append(f'<link name="{child}"/>')
        return lines
    lines.append(f'<link name="{child}">')
    # box centre half a thickness behind the surface, so its top face is z = 0
    box = [f'    <origin xyz="0.0 0.0 {_f(-pad.thickness / 2)}" rpy="0.0 0.0 0.0"/>',
           "    <geometry>",
           f'      <box size="{_v((pad.size_x, pad.size_y, pad.thickness))}"/>',
           "    </geometry>"]
    for tag in ("visual", "collision"):
        lines += [f"  <{tag}>", *box, f"  </{tag}>"]
    lines.append("</link>")
    return lines


def _indent(lines: list[str], prefix: str, newline: str = "\n") -> str:
    return "".join(prefix + line + newline for line in lines)


# --------------------------------------------------------------------------- generators


def fragment(frame: ToolFrame, child: str | None = None, pad: PadBox | None = None) -> str:
    """The joint and link to paste inside an arm's ``<robot>`` element."""
    parent, child = _checked_names(frame, child)
    head = (f"<!-- tactile tool frame from tactcal: {child} in {parent} (e_T_s); "
            "paste inside the arm's robot element -->\n")
    return head + _indent(_tool_lines(frame, parent, child, pad), "")


def merge(frame: ToolFrame, robot_urdf: Path, child: str | None = None,
          pad: PadBox | None = None) -> str:
    """The arm's URDF with the tool's joint and link added before ``</robot>``.

    Everything else is kept byte for byte (line endings included).
    """
    parent, child = _checked_names(frame, child)
    robot_urdf = Path(robot_urdf)
    if robot_urdf.exists() and not robot_urdf.is_file():
        raise InputError(f"{robot_urdf}: not a regular file")
    try:
        raw = robot_urdf.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{robot_urdf}: no such file") from None
    except OSError as exc:
        raise InputError(f"{robot_urdf}: cannot read ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{robot_urdf}: not UTF-8 text") from None
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        line, col = exc.position
        raise InputError(f"{robot_urdf}: not well-formed XML (line {line}, column {col + 1})"
                         ) from None
    if root.tag != "robot":
        raise InputError(f"{robot_urdf}: root element is <{root.tag}>, not <robot>")
    if any(el.tag.startswith(f"{{{XACRO_NS}}}") for el in root.iter()):
        raise InputError(f"{robot_urdf}: contains xacro elements; expand it first "
                         f"(xacro {robot_urdf.name} > arm.urdf)")
    links = {el.get("name") for el in root.findall("link")}
    joints = {el.get("name") for el in root.findall("joint")}
    if parent not in links:
        raise InputError(f"{robot_urdf}: no link '{parent}' (the tool frame's parent_frame); "
                         "is this the arm the tool was calibrated on?")
    if child in links or child in joints:
        raise InputError(f"{robot_urdf}: the name '{child}' is used already; "
                         "choose another with --child, or start from the arm's own URDF")
    if joint_name(parent, child) in joints or joint_name(parent, child) in links:
        raise InputError(f"{robot_urdf}: the name '{joint_name(parent, child)}' is used already; "
                         "choose another tool link name with --child")
    ends = list(_CLOSE_ROBOT.finditer(text))
    if not ends:
        raise InputError(f"{robot_urdf}: no closing </robot> tag to add the tool before")
    at = ends[-1].start()
    nl = "\r\n" if "\r\n" in text else "\n"
    line_start = text.rfind("\n", 0, at) + 1
    if text[line_start:at].strip() == "":
        at = line_start  # </robot> on its own line: insert whole lines above it
        lead = ""
    else:
        lead = nl
    m = _CHILD_INDENT.search(text)  # follow the file's own indentation
    ind = m.group(1) if m else "  "
    step = ind or "  "
    lines = [step * ((len(line) - len(line.lstrip(" "))) // 2) + line.lstrip(" ")
             for line in _tool_lines(frame, parent, child, pad)]
    block = (lead + f"{ind}<!-- tactile tool frame from tactcal: {child} in {parent} (e_T_s) -->"
             + nl + _indent(lines, ind, nl))
    return text[:at] + block + text[at:]


def default_macro_name(frame: ToolFrame, child: str) -> str:
    """``CHILD_xxxxxxxx``: the frame's own digest, so two tools' macros never share a name
    (a second definition would silently replace the first) and a re-export keeps it."""
    digest = hashlib.sha256(np.ascontiguousarray(frame.T, dtype="<f8").tobytes()).hexdigest()
    return f"{child}_{digest[:8]}"


def xacro_macro(frame: ToolFrame, child: str | None = None, pad: PadBox | None = None,
                macro: str | None = None) -> str:
    """A xacro file defining one macro with parameters ``parent`` and ``prefix``.

    The macro is named ``macro`` (default :func:`default_macro_name`). Expanded with the
    defaults it gives the same joint and link as :func:`fragment`.
    """
    parent, child = _checked_names(frame, child)
    macro = default_macro_name(frame, child) if macro is None else macro
    if not valid_name(macro):
        raise InputError(f"macro name {macro!r}: not a valid xacro name "
                         "(letters, digits, underscore; not starting with a digit)")
    if macro in _XACRO_RESERVED:
        raise InputError(f"macro name {macro!r}: is a xacro keyword; choose another with --macro")
    body = _tool_lines(frame, "${parent}", "${prefix}" + child, pad)
    return (
        '<?xml version="1.0"?>\n'
        f"<!-- tactile tool frame from tactcal ({child} in {parent}, e_T_s). Use:\n"
        '       <xacro:include filename="THIS_FILE"/>\n'
        f'       <xacro:{macro} parent="{parent}" prefix=""/>\n'
        f"     It adds the fixed joint <parent>_to_<prefix>{child} and the link <prefix>{child}."
        " -->\n"
        f'<robot name="{macro}" xmlns:xacro="{XACRO_NS}">\n'
        f"  <xacro:macro name=\"{macro}\" params=\"parent:={parent} prefix:=''\">\n"
        + _indent(body, "    ")
        + "  </xacro:macro>\n"
        "</robot>\n"
    )


def ros2_static_tf_command(frame: ToolFrame, child: str | None = None,
                           quaternion_xyzw: Sequence[float] | None = None) -> str:
    """The ROS 2 (Humble or later) command that publishes ``e_T_s`` as a static TF.

    ``quaternion_xyzw``: the file's own numbers, to print them digit for digit
    (the frame's rotation gives the same quaternion to ~1e-16).
    """
    parent, child = _checked_names(frame, child)
    x, y, z = frame.translation
    q = frame.quaternion_xyzw if quaternion_xyzw is None else np.asarray(quaternion_xyzw, float)
    if q.shape != (4,) or np.max(np.abs(R_from_quat(q) - frame.rotation)) > 1e-6:
        raise InputError("quaternion_xyzw: does not match the tool frame's rotation")
    qx, qy, qz, qw = q
    return ("ros2 run tf2_ros static_transform_publisher "
            f"--x {_f(x)} --y {_f(y)} --z {_f(z)} "
            f"--qx {_f(qx)} --qy {_f(qy)} --qz {_f(qz)} --qw {_f(qw)} "
            f"--frame-id {parent} --child-frame-id {child}")


def launch_file(tool_yaml: Path) -> str:
    """The shipped ROS 2 launch file (``tactcal/ros/tactile_tool.launch.py``) with
    ``tool_yaml`` as its ``tool_frame`` default: it reads that file each time it starts."""
    from importlib.resources import files

    text = (files("tactcal") / "ros" / "tactile_tool.launch.py").read_text(encoding="utf-8")
    line = 'DEFAULT_TOOL_FRAME = "tool_frame.yaml"'
    if line not in text:  # the template and this function are kept together by a test
        raise AssertionError("tactile_tool.launch.py lost its DEFAULT_TOOL_FRAME line")
    return text.replace(line, f"DEFAULT_TOOL_FRAME = {str(tool_yaml)!r}", 1)


# --------------------------------------------------------------------------- checks


def loaded_transform(urdf_text: str, parent: str, child: str, what: str = "URDF") -> np.ndarray:
    """``parent_T_child`` of a URDF text as Pinocchio loads it (4 x 4)."""
    import pinocchio as pin  # heavy; only the export needs it

    try:
        model = pin.buildModelFromXML(urdf_text)
    except (RuntimeError, ValueError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{what}: does not load in Pinocchio ({msg})") from None
    ids = {}
    for name in (parent, child):
        if not model.existFrame(name, pin.FrameType.BODY):
            raise URDFCheckError(f"{what}: loaded model has no link '{name}'")
        ids[name] = model.getFrameId(name, pin.FrameType.BODY)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    return (data.oMf[ids[parent]].actInv(data.oMf[ids[child]])).homogeneous


def check(urdf_text: str, frame: ToolFrame, child: str, what: str = "URDF") -> float:
    """Load ``urdf_text`` and compare its parent -> child transform with ``frame.T``.

    Returns the largest absolute difference; raises :class:`URDFCheckError`
    above :data:`CHECK_TOL`.
    """
    T = loaded_transform(urdf_text, frame.parent_frame, child, what)
    err = float(np.max(np.abs(T - frame.T)))
    if not err <= CHECK_TOL:
        raise URDFCheckError(f"{what}: loaded back with a flange -> tool difference of "
                             f"{err:.3g} (allowed {CHECK_TOL:g}); nothing was written")
    return err


def _wrap_fragment(text: str, parent: str) -> str:
    return f'<robot name="tactcal_check">\n<link name="{parent}"/>\n{text}</robot>\n'


def expand_xacro(text: str, parent: str, macro: str) -> tuple[str, str]:
    """The macro file called once with its defaults under a root link ``parent``.

    Returns (URDF text, how it was expanded). Uses the ``xacro`` package when
    installed; otherwise substitutes the two parameters by hand, which is
    enough for the text :func:`xacro_macro` writes and nothing more.
    """
    ends = list(_CLOSE_ROBOT.finditer(text))
    if not ends:
        raise URDFCheckError("xacro: no closing </robot> tag")
    at = ends[-1].start()
    call = f'<link name="{parent}"/>\n<xacro:{macro} parent="{parent}" prefix=""/>\n'
    top = text[:at] + call + text[at:]
    try:
        import xacro
    except ImportError:
        return _expand_by_hand(text, parent, macro), "by hand (xacro not installed)"
    try:
        doc = xacro.parse(top)
        xacro.process_doc(doc)
    except Exception as exc:  # xacro raises many kinds; any is a failed check
        raise URDFCheckError(f"xacro: does not expand ({exc})") from None
    return doc.toxml(), f"with xacro {importlib.metadata.version('xacro')}"


def _expand_by_hand(text: str, parent: str, macro: str) -> str:
    root = ET.fromstring(text)
    macros = [m for m in root if m.tag == f"{{{XACRO_NS}}}macro" and m.get("name") == macro]
    if len(macros) != 1:
        raise URDFCheckError(f"xacro: no macro named '{macro}'")
    body = "".join(ET.tostring(el, encoding="unicode") for el in macros[0])
    body = body.replace("${parent}", parent).replace("${prefix}", "")
    if "${" in body or "$(" in body:
        raise URDFCheckError("xacro: unexpected expressions left after expansion")
    return _wrap_fragment(body, parent)


@dataclass(frozen=True)
class Export:
    """An export that passed its check."""

    text: str
    kind: str       # "fragment", "merged" or "xacro"
    child: str
    error: float    # largest |difference| of the loaded transform
    how: str        # how it was checked, for the operator


def export(frame: ToolFrame, kind: str = "fragment", *, robot_urdf: Path | None = None,
           child: str | None = None, pad: PadBox | None = None,
           macro: str | None = None) -> Export:
    """Generate one kind of export and check it with Pinocchio."""
    parent, child = _checked_names(frame, child)
    if kind == "fragment":
        text = fragment(frame, child, pad)
        err = check(_wrap_fragment(text, parent), frame, child, "URDF fragment")
        how = "Pinocchio, fragment under a root link"
    elif kind == "merged":
        if robot_urdf is None:
            raise InputError("merged export: needs the arm's URDF (--robot-urdf)")
        text = merge(frame, robot_urdf, child, pad)
        err = check(text, frame, child, f"{Path(robot_urdf).name} with the tool")
        how = "Pinocchio, whole arm"
    elif kind == "xacro":
        macro = default_macro_name(frame, child) if macro is None else macro
        text = xacro_macro(frame, child, pad, macro)
        urdf, expanded = expand_xacro(text, parent, macro)
        err = check(urdf, frame, child, "xacro macro")
        how = f"Pinocchio, macro {macro} expanded {expanded}"
    else:
        raise ValueError(f"unknown export kind {kind!r}")
    return Export(text=text, kind=kind, child=child, error=err, how=how)
