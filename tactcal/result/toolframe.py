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
    sensor_delay_s: d                 # optional: the sensor's readings lag the robot's
    sensor_delay_std_s: s             # clock by d (s), 1-sigma s, as the calibration fitted
                                      # it; verify and track-edge pair frames with it
    quality: {...}                    # residuals, excitation, online vs refined
    provenance: {...}                 # tactcal version, profiles, devices or seed, time

Loading::

    from tactcal.result.toolframe import load
    tf = load("tool.yaml")        # raises ToolFrameError (an InputError) on a bad file
    tf.T                          # 4 x 4 e_T_s (from translation_m and quaternion_xyzw)
    tf.covariance                 # 6 x 6, REP-103 order
    tf.parent_frame, tf.child_frame, tf.translation, tf.quaternion_xyzw, tf.rpy

The quaternion and translation are the source of truth; the matrix and rpy,
when present, must agree with them (rotation to 1e-6, translation to 1e-9) or
the file is refused. Every refusal is one line naming the file and the key.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from tactcal.atomic import atomic_write
from tactcal.errors import InputError
from tactcal.frames import R_from_quat, R_from_rpy, make_T, orthonormalize, quat_xyzw, rotation_angle
from tactcal.yamlfile import YamlProblem, load_yaml

if TYPE_CHECKING:
    from tactcal.estimators.batch import BatchResult

FORMAT = "tactcal/tool_frame"
VERSION = 1
# URDF / TF frame names: also what keeps a name from carrying XML into an export.
# Used with fullmatch: "$" alone would let a trailing newline through.
NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
ROT_TOL = 1e-6      # matrix / rpy against the quaternion
TRANS_TOL = 1e-9    # matrix translation against translation_m (m)
# A tool longer than this is an input error (a unit or sign mistake), not a tool: it is more
# than the reach of the arms tactcal drives (LWR 4+ about 1.2 m from shoulder to flange), and
# a verify run would steer the arm about a point it cannot reach.
MAX_TOOL_LENGTH_M = 1.5
MAX_STD_ROTATION_RAD = math.pi  # a rotation known no better than this is not known at all
# a sensor delay beyond this is no delay the pairing can hold (it keeps 256 ms of robot
# states) nor one a live servo could work with
MAX_SENSOR_DELAY_S = 0.2


class ToolFrameError(InputError):
    """A tool-frame file that cannot be used; one line for the operator."""


def valid_name(name: object) -> bool:
    """True for a usable frame / link name (letters, digits, underscore)."""
    return isinstance(name, str) and NAME_RE.fullmatch(name) is not None


def rpy_exact(R: np.ndarray) -> np.ndarray:
    """URDF roll, pitch, yaw of ``R = Rz(yaw) Ry(pitch) Rx(roll)``, exact to rounding.

    SciPy's ``as_euler`` loses about 1e-7 near pitch = +-90 deg; here pitch comes
    from atan2 (well conditioned everywhere) and roll is solved after yaw, so the
    rebuilt matrix matches ``R`` to ~1e-15 even at gimbal lock.
    """
    R = np.asarray(R, dtype=float)
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    yaw = math.atan2(R[1, 0], R[0, 0])  # ill-defined at lock; roll absorbs its error
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    Rzy = np.array([[cy * cp, -sy, cy * sp], [sy * cp, cy, sy * sp], [-sp, 0.0, cp]])
    M = Rzy.T @ R  # = Rx(roll)
    roll = math.atan2(M[2, 1], M[1, 1])
    return np.array([roll, pitch, yaw])


@dataclass
class ToolFrame:
    """``e_T_s``: the sensor frame (child) in the flange frame (parent).

    ``T`` is the 4 x 4 homogeneous transform, ``covariance`` the 6 x 6 of
    (x, y, z, rotX, rotY, rotZ) in the parent frame (m, rad).
    """

    T: np.ndarray
    parent_frame: str
    child_frame: str = "tactile_tool"
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    quality: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    sensor_delay_s: float = 0.0  # the sensor's readings behind the robot's clock (s)
    sensor_delay_std_s: float | None = None  # its 1-sigma (None: not fitted)

    @property
    def translation(self) -> np.ndarray:
        """``r_es`` (m), in the parent frame."""
        return self.T[:3, 3].copy()

    @property
    def rotation(self) -> np.ndarray:
        """``e_R_s``."""
        return self.T[:3, :3].copy()

    @property
    def quaternion_xyzw(self) -> np.ndarray:
        """``e_R_s`` as [x, y, z, w], w >= 0."""
        return quat_xyzw(self.T[:3, :3])

    @property
    def rpy(self) -> np.ndarray:
        """URDF roll, pitch, yaw (rad) of ``e_R_s``."""
        return rpy_exact(self.T[:3, :3])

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
            **({} if self.sensor_delay_std_s is None else {
                "sensor_delay_s": float(self.sensor_delay_s),
                "sensor_delay_std_s": float(self.sensor_delay_std_s)}),
            "quality": _plain(self.quality),
            "provenance": _plain(self.provenance),
        }

    def to_yaml(self) -> str:
        # PyYAML writes floats with repr(), so every value reads back bit for bit
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None, width=120)

    def save(self, path: Path, force: bool = False) -> None:
        """Write the YAML file atomically; refuse to write one :func:`load` would refuse."""
        text = self.to_yaml()
        from_dict(yaml.safe_load(text), str(path))
        atomic_write(Path(path), text, force=force)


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


def _is_number(v: Any) -> bool:
    # bool is an int in Python, and "1.0" would pass np.asarray(float): refuse both
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_translation(t: np.ndarray, where: str = "tool frame") -> None:
    """Refuse a translation no tool can have (not finite, or longer than any arm's reach)."""
    t = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(t)):
        raise ToolFrameError(f"{where}: translation_m: must be finite numbers")
    length = math.hypot(*t)  # no overflow to inf for 1e300
    if length > MAX_TOOL_LENGTH_M:
        raise ToolFrameError(f"{where}: translation_m: the sensor is {length:.4g} m from the "
                             f"flange; a tool is at most {MAX_TOOL_LENGTH_M:g} m long (a unit "
                             "or sign mistake?)")


def _check_covariance_scale(cov: np.ndarray, where: str) -> None:
    """Each 1-sigma at most the longest tool / half a turn: beyond that nothing is known."""
    names = ("x", "y", "z", "rotX", "rotY", "rotZ")
    for i, name in enumerate(names):
        limit, unit = (MAX_TOOL_LENGTH_M, "m") if i < 3 else (MAX_STD_ROTATION_RAD, "rad")
        if cov[i, i] > limit ** 2:
            raise ToolFrameError(f"{where}: covariance: a 1-sigma of {math.sqrt(cov[i, i]):.3g} "
                                 f"{unit} on {name} is not plausible (at most {limit:.4g} {unit})")


def _array(d: dict, key: str, shape: tuple[int, ...], where: str) -> np.ndarray:
    """``d[key]`` as a finite float array of ``shape``, from YAML lists of numbers only."""
    what = (f"a list of {shape[0]} numbers" if len(shape) == 1
            else f"{shape[0]} rows of {shape[1]} numbers")
    if key not in d or d[key] is None:
        raise ToolFrameError(f"{where}: {key}: missing (expected {what})")
    v = d[key]
    rows = v if len(shape) == 2 and isinstance(v, list) else [v]
    ok = isinstance(v, list) and all(
        isinstance(r, list) and len(r) == shape[-1] and all(_is_number(x) for x in r)
        for r in rows) and len(v) == shape[0]
    if not ok:
        hint = ""
        flat = [x for r in rows if isinstance(r, list) for x in r]
        bad = next((x for x in flat if isinstance(x, str)), None)
        if bad is not None:
            try:
                float(bad)
                hint = f" ({bad!r} is read as text: YAML wants a dot, e.g. 1.0e-5, not 1e-5)"
            except ValueError:
                hint = f" ({bad!r} is not a number)"
        raise ToolFrameError(f"{where}: {key}: must be {what}{hint}")
    a = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ToolFrameError(f"{where}: {key}: must be finite numbers (no .inf or .nan)")
    return a


def from_dict(d: Any, where: str = "tool frame") -> ToolFrame:
    """Validate a parsed tool-frame mapping; every refusal is one line."""
    if not isinstance(d, dict):
        raise ToolFrameError(f"{where}: not a tool-frame file (expected a YAML mapping)")
    if d.get("format") != FORMAT:
        raise ToolFrameError(f"{where}: format: expected '{FORMAT}', got {d.get('format')!r}")
    version = d.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version != VERSION:
        raise ToolFrameError(f"{where}: version: {version!r} is not supported (this "
                             f"tactcal reads version {VERSION})")
    for key in ("parent_frame", "child_frame"):
        name = d.get(key)
        if not valid_name(name):
            raise ToolFrameError(f"{where}: {key}: {name!r} is not a valid frame name "
                                 "(letters, digits, underscore; not starting with a digit)")
    if d["parent_frame"] == d["child_frame"]:
        raise ToolFrameError(f"{where}: child_frame: must differ from parent_frame")
    t = _array(d, "translation_m", (3,), where)
    check_translation(t, where)
    q = _array(d, "quaternion_xyzw", (4,), where)
    if abs(np.linalg.norm(q) - 1.0) > 1e-6:
        raise ToolFrameError(f"{where}: quaternion_xyzw: not a unit quaternion (norm "
                             f"{np.linalg.norm(q):.6f})")
    R = orthonormalize(R_from_quat(q))
    if d.get("rpy_rad") is not None:
        Rr = R_from_rpy(_array(d, "rpy_rad", (3,), where))
        if np.max(np.abs(Rr - R)) > ROT_TOL:
            raise ToolFrameError(f"{where}: rpy_rad and quaternion_xyzw disagree")
    if d.get("matrix") is not None:
        M = _array(d, "matrix", (4, 4), where)
        if np.max(np.abs(M[3] - [0.0, 0.0, 0.0, 1.0])) > 0.0:
            raise ToolFrameError(f"{where}: matrix: last row must be [0, 0, 0, 1]")
        if np.max(np.abs(M[:3, :3] - R)) > ROT_TOL or np.max(np.abs(M[:3, 3] - t)) > TRANS_TOL:
            raise ToolFrameError(f"{where}: matrix disagrees with translation_m/quaternion_xyzw")
    cov = np.zeros((6, 6))
    if d.get("covariance") is not None:
        cov = _array(d, "covariance", (6, 6), where)
        _check_covariance_scale(cov, where)
        scale = max(float(np.max(np.abs(cov))), 1e-300)
        if np.max(np.abs(cov - cov.T)) > 1e-9 * scale:
            raise ToolFrameError(f"{where}: covariance: not symmetric")
        if np.min(np.linalg.eigvalsh(cov)) < -1e-9 * scale:
            raise ToolFrameError(f"{where}: covariance: not positive semi-definite")
    for key in ("quality", "provenance"):
        if d.get(key) is not None and not isinstance(d[key], dict):
            raise ToolFrameError(f"{where}: {key}: must be a mapping")
    delay, delay_std = _delay(d, where)
    return ToolFrame(T=make_T(R, t), parent_frame=d["parent_frame"],
                     child_frame=d["child_frame"], covariance=cov,
                     quality=d.get("quality") or {}, provenance=d.get("provenance") or {},
                     sensor_delay_s=delay, sensor_delay_std_s=delay_std)


def _delay(d: dict, where: str) -> tuple[float, float | None]:
    """(sensor_delay_s, sensor_delay_std_s) of a tool-frame mapping; (0, None) when absent."""
    if d.get("sensor_delay_s") is None and d.get("sensor_delay_std_s") is None:
        return 0.0, None
    out = []
    for key in ("sensor_delay_s", "sensor_delay_std_s"):
        v = d.get(key)
        if not _is_number(v) or not math.isfinite(v):
            raise ToolFrameError(f"{where}: {key}: must be a finite number of seconds (both "
                                 "sensor_delay_s and sensor_delay_std_s, or neither)")
        out.append(float(v))
    if abs(out[0]) > MAX_SENSOR_DELAY_S:
        raise ToolFrameError(f"{where}: sensor_delay_s: {out[0]:g} s is not plausible (at most "
                             f"{MAX_SENSOR_DELAY_S:g} s either way)")
    if not 0.0 <= out[1] <= MAX_SENSOR_DELAY_S:
        raise ToolFrameError(f"{where}: sensor_delay_std_s: {out[1]:g} s must be within 0-"
                             f"{MAX_SENSOR_DELAY_S:g} s")
    return out[0], out[1]


# a tool frame with its covariance and provenance is a few kB; a long provenance may be more
MAX_FILE_BYTES = 1_000_000


def load(path: str | Path) -> ToolFrame:
    """Read and check a tool-frame YAML file.

    Returns a :class:`ToolFrame`: ``.T`` (4 x 4 ``e_T_s``) and ``.covariance``
    (6 x 6). Raises :class:`ToolFrameError` with a one-line message on any
    problem (missing file, not YAML, wrong format or version, bad values).
    """
    path = Path(path)
    if path.exists() and not path.is_file() and not path.is_dir():
        # a device or a pipe: /dev/zero would be read until memory runs out
        raise ToolFrameError(f"{path}: not a regular file (a device or pipe)")
    try:
        size = path.stat().st_size if path.is_file() else 0
    except OSError:
        size = 0
    if size > MAX_FILE_BYTES:  # parsing 100 MB of YAML took 30 s, and longer each time again
        raise ToolFrameError(f"{path}: {size / 1e6:.1f} MB, not a tool frame (one is a few kB; "
                             f"at most {MAX_FILE_BYTES // 1000} kB are read)")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ToolFrameError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ToolFrameError(f"{path}: is a directory, not a tool-frame file") from None
    except OSError as exc:
        raise ToolFrameError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ToolFrameError(f"{path}: not a text file (not UTF-8)") from None
    try:
        data = load_yaml(text)  # also refuses a key given twice (PyYAML keeps the last)
    except YamlProblem as exc:
        line, _, problem = str(exc).partition(": ")
        if not line.startswith("line "):
            line, problem = "", str(exc)
        raise ToolFrameError(f"{path}:{' ' + line + ':' if line else ''} not valid YAML "
                             f"({problem})") from None
    return from_dict(data, str(path))


def tool_frame(batch: BatchResult, online_e_R_s: np.ndarray, online_r_es: np.ndarray, parent: str,
               warnings: list[str], provenance: dict) -> ToolFrame:
    """The refined frame of a batch solve with its quality figures, beside the online estimate
    that steered the run (live runs and offline re-estimation alike)."""
    T = make_T(batch.e_R_s, batch.r_es)
    online_T = make_T(online_e_R_s, online_r_es)
    quality = {
        "batch_rms_residual_m": batch.rms_m,
        "batch_samples": batch.n_samples,
        "batch_used_from_t_s": batch.used_from_t,
        "excitation": batch.excitation,
        "online_estimate": {"matrix": online_T.tolist()},
        "online_vs_refined": {
            "translation_m": float(np.linalg.norm(online_T[:3, 3] - T[:3, 3])),
            "rotation_rad": rotation_angle(online_T[:3, :3], T[:3, :3]),
        },
        "std_translation_m": np.sqrt(np.diag(batch.covariance)[:3]).tolist(),
        "std_rotation_rad": np.sqrt(np.diag(batch.covariance)[3:]).tolist(),
        "expected_rms_residual_m": batch.expected_rms_m,
        "consistency": batch.consistency,
        "warnings": warnings,
    }
    return ToolFrame(T=T, parent_frame=parent, covariance=batch.covariance, quality=quality,
                     provenance=provenance, sensor_delay_s=batch.sensor_delay_s,
                     sensor_delay_std_s=batch.sensor_delay_std_s)
