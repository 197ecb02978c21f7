"""The tool frame as Franka's Desk takes a custom end effector: ``endeffector-config.json``.

Franka's documentation of end-effector commissioning (the RIDE CLI manual, "End effector
commissioning") names the file an end-effector archive uploaded on Desk's end-effector
settings page must hold: ``id`` (no ``ee-`` prefix, a URI reference), ``name``, ``color``,
``mass`` (kg), ``centerOfMass`` (x, y, z), ``transformation`` (16 numbers: the 4 x 4 transform
of the end effector with respect to the flange, column by column) and ``inertia`` (9 numbers,
the symmetric 3 x 3 tensor column by column). The transformation is the tool-frame file's
``e_T_s`` when its parent is Franka's flange frame F (``fr3_link8``); the mass, centre of mass
and inertia are the load tactcal does not measure: the robot profile's ``franka.load_*``.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np

from tactcal.devices import InputError, load_robot

EE_ID = "tactcal-tactile-tool"
EE_NAME = "Tactile tool (tactcal)"
EE_COLOR = "#1f77b4"


def column_major(M: np.ndarray) -> list[float]:
    """A matrix's entries column by column (Desk's and libfranka's order)."""
    return [float(v) + 0.0 for v in np.asarray(M, float).T.reshape(-1)]


def endeffector_config(T: np.ndarray, mass_kg: float, com_m: list[float],
                       inertia_kgm2: list[float]) -> str:
    """``endeffector-config.json`` for the flange-to-tool transform ``T`` and the tool's load
    (``inertia_kgm2``: 9 numbers, row or column order alike, the tensor is symmetric)."""
    inertia = np.asarray(inertia_kgm2, float).reshape(3, 3)
    if not np.allclose(inertia, inertia.T):
        raise ValueError("the inertia tensor is not symmetric")
    doc = {"id": EE_ID, "name": EE_NAME, "color": EE_COLOR, "mass": float(mass_kg),
           "centerOfMass": [float(v) for v in com_m], "transformation": column_major(T),
           "inertia": column_major(inertia)}
    return json.dumps(doc, indent=2) + "\n"


def export(frame: Any, arg: str) -> str:
    """Desk's endeffector-config.json (ARG: the robot profile with the tool's load, fr3 if none)."""
    profile_name = arg or "fr3"
    rp = load_robot(profile_name)
    franka = getattr(rp, "franka", None)  # every profile has the section's defaults
    if franka is None or "franka" not in rp.model_fields_set:
        raise InputError(f"--for franka-desk:{profile_name}: not a Franka profile (no franka: "
                         "section with the tool's load)")
    if frame.parent_frame != rp.flange_link:
        raise InputError(f"--for franka-desk: the frame is in {frame.parent_frame}, Desk's "
                         f"transformation is from Franka's flange {rp.flange_link} (--parent "
                         "only renames it)")
    if franka.load_mass_kg <= 0.0:
        sys.stderr.write(f"warning: {profile_name}'s franka.load_mass_kg is 0: enter the "
                         "tool's mass, centre of mass and inertia in Desk, or set them in "
                         "the profile\n")
    return endeffector_config(frame.T, franka.load_mass_kg, franka.load_com_m,
                              franka.load_inertia_kgm2)
