"""The result: a calibrated tool frame, its YAML file, and a small loading API.

File format ``tactcal/tool_frame`` version 1::

    format: tactcal/tool_frame
    version: 1
    parent_frame: lwr_flange          # the robot profile's flange link
    child_frame: tactile_tool
    translation_m: [x, y, z]          # r_es, in the parent frame
    quaternion_xyzw: [x, y, z, w]     # e_R_s
    rpy_rad: [roll, pitch, yaw]       # URDF convention, fixed axes X, Y, Z
    matrix: 4 x 4 rows                # e_T_s
    covariance: 6 x 6 rows            # (x, y, z, rotX, rotY, rotZ), REP-103 order;
                                      # rotations are small angles about the parent's axes
    quality: {...}                    # residuals, excitation, online vs refined
    provenance: {...}                 # tactcal version, profiles, devices or seed, time

Loading: ``tactcal.toolframe.load(path)`` returns a :class:`ToolFrame`
(``.T`` is the 4 x 4 ``e_T_s``, ``.covariance`` the 6 x 6). The matrix,
quaternion and rpy must agree (to 1e-6) or the file is refused.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from tactcal.atomic import atomic_write
from tactcal.errors import InputError
from tactcal.frames import R_from_quat, R_from_rpy, make_T, orthonormalize, quat_xyzw, rpy

FORMAT = "tactcal/tool_frame"
VERSION = 1
NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class ToolFrameError(InputError):
    """A tool-frame file that cannot be used; one line for the operator."""


@dataclass
class ToolFrame:
    """``e_T_s``: the sensor frame (child) in the flange frame (parent)."""

    T: np.ndarray
    parent_frame: str
    child_frame: str = "tactile_tool"
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    quality: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)

    @property
    def translation(self) -> np.ndarray:
        return self.T[:3, 3].copy()

    @property
    def rotation(self) -> np.ndarray:
        return self.T[:3, :3].copy()

    @property
    def quaternion_xyzw(self) -> np.ndarray:
        return quat_xyzw(self.T[:3, :3])

    @property
    def rpy(self) -> np.ndarray:
        return rpy(self.T[:3, :3])

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "parent_frame": self.parent_frame,
            "child_frame": self.child_frame,
            "translation_m": [float(v) for v in self.translation],
            "quaternion_xyzw": [float(v) for v in self.quaternion_xyzw],
            "rpy_rad": [float(v) for v in self.rpy],
            "matrix": [[float(v) for v in row] for row in self.T],
            "covariance": [[float(v) for v in row] for row in self.covariance],
            "quality": _plain(self.quality),
            "provenance": _plain(self.provenance),
        }

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None, width=120)

    def save(self, path: Path, force: bool = False) -> None:
        atomic_write(Path(path), self.to_yaml(), force=force)


def _plain(obj: Any) -> Any:
    """NumPy values -> plain Python, so safe_dump accepts them."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _vec(d: dict, key: str, n: int, where: str) -> np.ndarray:
    v = d.get(key)
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ToolFrameError(f"{where}: {key}: must be a list of {n} numbers") from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ToolFrameError(f"{where}: {key}: must be a list of {n} finite numbers")
    return a


def from_dict(d: Any, where: str = "tool frame") -> ToolFrame:
    """Validate a parsed tool-frame mapping."""
    if not isinstance(d, dict):
        raise ToolFrameError(f"{where}: not a tool-frame file (expected a YAML mapping)")
    if d.get("format") != FORMAT:
        raise ToolFrameError(f"{where}: format: expected '{FORMAT}', got {d.get('format')!r}")
    if d.get("version") != VERSION:
        raise ToolFrameError(f"{where}: version: {d.get('version')!r} is not supported (this "
                             f"tactcal reads version {VERSION})")
    for key in ("parent_frame", "child_frame"):
        name = d.get(key)
        if not isinstance(name, str) or not NAME_RE.match(name):
            raise ToolFrameError(f"{where}: {key}: {name!r} is not a valid frame name "
                                 "(letters, digits, underscore; not starting with a digit)")
    t = _vec(d, "translation_m", 3, where)
    q = _vec(d, "quaternion_xyzw", 4, where)
    if abs(np.linalg.norm(q) - 1.0) > 1e-6:
        raise ToolFrameError(f"{where}: quaternion_xyzw: not a unit quaternion (norm "
                             f"{np.linalg.norm(q):.6f})")
    R = R_from_quat(q)
    if "rpy_rad" in d:
        Rr = R_from_rpy(_vec(d, "rpy_rad", 3, where))
        if np.max(np.abs(Rr - R)) > 1e-6:
            raise ToolFrameError(f"{where}: rpy_rad and quaternion_xyzw disagree")
    if "matrix" in d:
        try:
            M = np.asarray(d["matrix"], dtype=float)
        except (TypeError, ValueError):
            raise ToolFrameError(f"{where}: matrix: must be 4 rows of 4 numbers") from None
        if M.shape != (4, 4):
            raise ToolFrameError(f"{where}: matrix: must be 4 rows of 4 numbers")
        if np.max(np.abs(M[:3, :3] - R)) > 1e-6 or np.max(np.abs(M[:3, 3] - t)) > 1e-9:
            raise ToolFrameError(f"{where}: matrix disagrees with translation_m/quaternion_xyzw")
    cov = np.zeros((6, 6))
    if d.get("covariance") is not None:
        try:
            cov = np.asarray(d["covariance"], dtype=float)
        except (TypeError, ValueError):
            raise ToolFrameError(f"{where}: covariance: must be 6 rows of 6 numbers") from None
        if cov.shape != (6, 6) or not np.all(np.isfinite(cov)):
            raise ToolFrameError(f"{where}: covariance: must be 6 rows of 6 finite numbers")
    return ToolFrame(T=make_T(orthonormalize(R), t), parent_frame=d["parent_frame"],
                     child_frame=d["child_frame"], covariance=cov,
                     quality=d.get("quality") or {}, provenance=d.get("provenance") or {})


def load(path: str | Path) -> ToolFrame:
    """Read and check a tool-frame YAML file."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ToolFrameError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ToolFrameError(f"{path}: cannot read ({exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}:" if mark else ""
        raise ToolFrameError(f"{path}:{where} not valid YAML") from None
    return from_dict(data, str(path))
