"""SE(3) conventions in one place.

Notation (docs/architecture.md): ``a_T_b`` is the pose of frame b in frame a as a 4 x 4
homogeneous matrix; g = world, e = flange, s = sensor. Quaternions are
``[x, y, z, w]``; URDF rpy is fixed-axis X, then Y, then Z
(``R = Rz(yaw) Ry(pitch) Rx(roll)``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous matrix from a rotation and a translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a homogeneous matrix (rigid, so no general inverse needed)."""
    R = T[:3, :3]
    return make_T(R.T, -R.T @ T[:3, 3])


def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrix: ``skew(a) @ b == cross(a, b)``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion [x, y, z, w] with w >= 0 (one sign, so files compare)."""
    q = Rotation.from_matrix(R).as_quat()
    return -q if q[3] < 0 else q


def R_from_quat(q_xyzw: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(q_xyzw).as_matrix()


def rpy(R: np.ndarray) -> np.ndarray:
    """URDF roll, pitch, yaw (fixed axes X, Y, Z)."""
    return Rotation.from_matrix(R).as_euler("xyz")


def R_from_rpy(r: np.ndarray) -> np.ndarray:
    return Rotation.from_euler("xyz", r).as_matrix()


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector."""
    return Rotation.from_rotvec(w).as_matrix()


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix."""
    return Rotation.from_matrix(R).as_rotvec()


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle (rad) of the rotation that takes Ra to Rb."""
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (SVD), for matrices read from files or float32 packets."""
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
    return U @ D @ Vt


def frame_from_normal(n: np.ndarray, x_hint: np.ndarray | None = None) -> np.ndarray:
    """A rotation whose z axis is ``n``; x is ``x_hint`` made orthogonal to n.

    This is the paper's virtual frame s': it fixes the normal and leaves the
    angle about it to EST1.
    """
    z = n / np.linalg.norm(n)
    hint = np.array([1.0, 0.0, 0.0]) if x_hint is None else np.asarray(x_hint, float)
    x = hint - z * (hint @ z)
    if np.linalg.norm(x) < 1e-6:  # hint along n: take any orthogonal direction
        hint = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
        x = hint - z * (hint @ z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def Rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
