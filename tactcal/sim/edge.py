"""The simulated world of ``track-edge``: a box whose top edge is a smooth curve in a plane.

The edge is a ridge (a knife edge of the box's top) drawn per seed: straight,
an arc (radius 15-30 cm) or an S-curve (a sine of 8-12 mm amplitude over a
20-26 cm wavelength). Its plane faces the pad as the tool hangs at the arm's
home pose, 2-3.5 cm in front of it, the curve crossing near the pad's centre
at up to 25 deg from the pad's x axis (or y, for ``edge.pad_axis: y``); it runs 3.5 cm behind the pad's centre
and 12-16 cm ahead.

Pressed into the foam it gives an elongated contact: every 0.5 mm of edge
under the pad indents the foam by its depth and carries ``depth * ds /
(compliance * LINE_WIDTH_M)`` newtons (a foam bed: the point contact's law
spread over an effective width), rendered as the tip's Gaussian pressure blob
per element. Baseline, gain pattern, taxel noise, quantisation, encoder noise
and arm lag are those of :class:`SimWorld`, and so are the drivers (the world
is handed to them as any other). The harsh effects model a point tip (its
radius, its slip, its foam); they are not drawn here.

Only the reported simulation error reads :attr:`EdgeWorld.edge`.
"""

from __future__ import annotations

import numpy as np

from tactcal.frames import exp_so3
from tactcal.perception.tactile import reading_from_load
from tactcal.profile import ObjectParams, RobotProfile, SensorProfile
from tactcal.sim.world import SimWorld

EDGE_SHAPES = ("straight", "arc", "s-curve")
LINE_WIDTH_M = 0.008  # the foam's effective width under a line (the blob's 2 sigma)
STEP_M = 0.0005  # spacing of the rendered edge elements


class EdgeCurve:
    """A planar curve in the world, densely sampled (``points``, N x 3, by arc length)."""

    def __init__(self, shape: str, origin: np.ndarray, u_axis: np.ndarray, v_axis: np.ndarray,
                 u_range: tuple[float, float], params: dict) -> None:
        self.shape, self.params = shape, dict(params)
        self.u_range = (float(u_range[0]), float(u_range[1]))
        self.origin, self.u_axis, self.v_axis = origin, u_axis, v_axis
        u = np.arange(u_range[0], u_range[1], STEP_M / 4)
        v = self._v(u)
        dense = origin + np.outer(u, u_axis) + np.outer(v, v_axis)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
        keep = np.searchsorted(s, np.arange(0.0, s[-1], STEP_M))
        self.points = dense[keep]
        self.length_m = float(s[-1])

    def _v(self, u: np.ndarray) -> np.ndarray:
        p = self.params
        if self.shape == "arc":
            R = p["radius_m"]
            return np.sign(R) * (abs(R) - np.sqrt(R * R - u * u))
        if self.shape == "s-curve":
            return p["amplitude_m"] * np.sin(2 * np.pi * u / p["wavelength_m"])
        return np.zeros_like(u)

    def distance(self, x: np.ndarray) -> np.ndarray:
        """Distance of each point of ``x`` (M x 3) from the curve (polyline at 0.5 mm)."""
        a, b = self.points[:-1], self.points[1:]
        ab = b - a
        L2 = np.einsum("ij,ij->i", ab, ab)
        out = np.empty(len(x))
        for k, p in enumerate(np.atleast_2d(x)):
            s = np.clip(np.einsum("ij,ij->i", p - a, ab) / L2, 0.0, 1.0)
            out[k] = float(np.min(np.linalg.norm(a + s[:, None] * ab - p, axis=1)))
        return out

    def summary(self) -> dict:
        """What the curve is (enough to rebuild it: :func:`edge_from_summary`)."""
        return {"shape": self.shape, "params": self.params, "length_m": self.length_m,
                "u_range_m": list(self.u_range), "origin_m": self.origin.tolist(),
                "u_axis": self.u_axis.tolist(), "v_axis": self.v_axis.tolist()}


def edge_from_summary(d: dict) -> EdgeCurve:
    """The curve a recording's truth describes (``EdgeCurve.summary``)."""
    return EdgeCurve(d["shape"], np.asarray(d["origin_m"], float), np.asarray(d["u_axis"], float),
                     np.asarray(d["v_axis"], float), tuple(d["u_range_m"]), d["params"])


def draw_edge(rng: np.random.Generator, g_T_s: np.ndarray, shape: str | None = None,
              along: str = "x") -> EdgeCurve:
    """An edge in front of the pad at ``g_T_s`` (shape drawn if None), running roughly along
    the pad's ``along`` axis (where an operator would set it up for ``edge.pad_axis``)."""
    shape = shape or EDGE_SHAPES[int(rng.integers(len(EDGE_SHAPES)))]
    if shape not in EDGE_SHAPES:
        raise ValueError(f"edge shape '{shape}': choose one of {', '.join(EDGE_SHAPES)}")
    R, n = g_T_s[:3, :3], g_T_s[:3, 2]
    phi = rng.uniform(-0.45, 0.45)  # the edge crosses the pad up to 25 deg off its x axis
    u_axis = exp_so3(n * phi) @ R[:, "xy".index(along)]
    v_axis = np.cross(n, u_axis)
    off = rng.uniform(-0.006, 0.006)
    origin = g_T_s[:3, 3] + n * rng.uniform(0.02, 0.035) + v_axis * off
    params: dict = {}
    if shape == "arc":
        params["radius_m"] = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.15, 0.30))
    elif shape == "s-curve":
        params["amplitude_m"] = float(rng.uniform(0.008, 0.012) * rng.choice([-1.0, 1.0]))
        params["wavelength_m"] = float(rng.uniform(0.20, 0.26))
    return EdgeCurve(shape, origin, u_axis, v_axis, (-0.035, rng.uniform(0.12, 0.16)), params)


class EdgeWorld(SimWorld):
    """:class:`SimWorld` with the box's edge as the object instead of the tip."""

    def __init__(self, robot: RobotProfile, sensor: SensorProfile, seed: int = 0,
                 noise: str = "realistic", true_tool: np.ndarray | None = None,
                 tip: ObjectParams | None = None, shape: str | None = None,
                 along: str = "x") -> None:
        super().__init__(robot, sensor, seed=seed, noise=noise, true_tool=true_tool, tip=tip)
        if self.harsh is not None:
            raise ValueError("the edge world models no harsh effects (they are a point tip's): "
                             "use --sim-noise none, paper or realistic")
        rng = np.random.default_rng([seed, 4])  # the edge's own stream: the rest stays as it was
        self.edge = draw_edge(rng, self.flange_pose() @ self.grasp.e_T_s, shape, along)
        self._edge_h = np.c_[self.edge.points, np.ones(len(self.edge.points))]

    def _edge_in_sensor(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The edge elements under the pad (sensor frame) and each one's force (N)."""
        s_T_g = np.linalg.inv(self._true_arm.fk(q) @ self.grasp.e_T_s)
        p = self._edge_h @ s_T_g[:3].T
        depth = -p[:, 2]
        on = (depth > 0) & (depth < 0.01) & np.all(np.abs(p[:, :2]) <= self._half, axis=1)
        f = depth[on] * STEP_M / (self.compliance * LINE_WIDTH_M)
        return p[on], f

    def contact_force(self) -> float:
        return float(self._edge_in_sensor(self.q)[1].sum())

    def _render(self, q: np.ndarray) -> np.ndarray:
        p, f = self._edge_in_sensor(q)
        img = self.baseline.copy()
        if len(f):
            s2 = 2.0 * self.blob_sigma**2
            units = f * self.units_per_n * self.sensor.pitch_m**2 / (np.pi * s2)
            # the Gaussian separates: rows x elements times elements x cols, no 3-D array
            gx = np.exp(-(self._x[0][:, None] - p[:, 0]) ** 2 / s2)  # cols x elements
            gy = np.exp(-(self._y[:, 0][:, None] - p[:, 1]) ** 2 / s2)  # rows x elements
            img += self.gain * ((gy * units) @ gx.T)
        if self.noise.taxel_sigma > 0:
            noise = self.rng.normal(0.0, self.noise.taxel_sigma, img.shape)
            img += noise if self._noise_scale is None else noise * self._noise_scale
        return reading_from_load(img, self.sensor)  # the profile's polarity: falling for myrmex16

    def truth(self) -> dict:
        out = super().truth()
        out["edge"] = self.edge.summary()
        return out
