"""Device URLs -> driver objects, and the device families that bring them (as pyserial and
python-can do).

A device family (:class:`tactcal.devices.Family`) is one folder under ``drivers/`` that
declares its URL schemes, its profile section, its emulator, its doctor checks and its docs
page. Families are found from the built-in list below plus the entry point group
``tactcal.families`` (value: ``module:FAMILY``, a :class:`~tactcal.devices.Family`). A single
scheme can still be added through the groups ``tactcal.robots`` and ``tactcal.sensors``
(value: ``module:factory``). A factory is called as ``factory(url, context)`` where
``context`` holds the loaded profiles and, for ``sim://``, the simulated world.
"""

from __future__ import annotations

import functools
from importlib.metadata import entry_points
from typing import Any

from tactcal.devices import (  # noqa: F401 - UrlError, DeviceContext, split_url: re-exported
    DeviceContext,
    Family,
    Robot,
    TactileSensor,
    UrlError,
    load_ref,
    split_url,
)
from tactcal.errors import InputError

# the core's own drivers: the simulated world in this process, and a recording played back
CORE_FAMILIES = (
    Family("sim", "the simulated world, in this process", docs="README.md",
           robot_schemes={"sim": "tactcal.drivers.sim:robot_from_url"},
           sensor_schemes={"sim": "tactcal.drivers.sim:sensor_from_url"}),
    Family("replay", "a recorded session played back", docs="docs/recording.md",
           robot_schemes={"replay": "tactcal.drivers.replay:robot_from_url"},
           sensor_schemes={"replay": "tactcal.drivers.replay:sensor_from_url"}),
)
# the device families that ship with tactcal (each folder's FAMILY): the scheme table
BUILTIN_FAMILIES = ("tactcal.drivers.fri:FAMILY", "tactcal.drivers.agni:FAMILY",
                    "tactcal.drivers.franka:FAMILY")
FAMILY_GROUP = "tactcal.families"


class FamilyError(InputError):
    """A device family whose declaration cannot be used (named by its entry point)."""


@functools.cache
def families() -> tuple[Family, ...]:
    """Every device family: the core's, the built-in ones, then the installed ones."""
    found: list[Family] = list(CORE_FAMILIES)
    refs = [(ref, ref) for ref in BUILTIN_FAMILIES]
    refs += [(f"entry point {ep.name} = {ep.value}", ep.value)
             for ep in entry_points(group=FAMILY_GROUP)]
    for where, ref in refs:
        module = ref.partition(":")[0]
        try:
            fam = load_ref(ref)
        except ModuleNotFoundError as exc:
            if ref in BUILTIN_FAMILIES and module.startswith(str(exc.name)):
                continue  # a built-in family left out of this install
            raise FamilyError(f"device family {where}: cannot load it ({exc})") from None
        except (ImportError, AttributeError) as exc:
            raise FamilyError(f"device family {where}: cannot load it ({exc})") from None
        if not isinstance(fam, Family):
            raise FamilyError(f"device family {where}: is not a tactcal.devices.Family")
        if any(f.name == fam.name for f in found):
            raise FamilyError(f"device family {where}: the name '{fam.name}' is taken")
        found.append(fam)
    return tuple(found)


def family(name: str) -> Family:
    """The family called ``name``."""
    for fam in families():
        if fam.name == name:
            return fam
    raise UrlError(f"no device family '{name}' (known: {', '.join(f.name for f in families())})")


def _schemes(kind: str) -> dict[str, tuple[str, Family]]:
    out: dict[str, tuple[str, Family]] = {}
    for fam in families():
        table = fam.robot_schemes if kind == "robot" else fam.sensor_schemes
        for scheme, target in table.items():
            out.setdefault(scheme, (target, fam))
        for old, new in fam.aliases.items():
            if new in table:
                out.setdefault(old, (table[new], fam))
    return out


def schemes(kind: str) -> list[str]:
    """Every URL scheme a ``kind`` device is opened with: the families' (aliases too) and the
    lone entry points'."""
    names = set(_schemes(kind)) | {ep.name for ep in entry_points(group=f"tactcal.{kind}s")}
    return sorted(names)


def family_of(kind: str, url: str) -> Family | None:
    """The family whose driver serves ``url`` (None: a scheme added by a lone entry point)."""
    scheme = split_url(url)[0]
    hit = _schemes(kind).get(scheme)
    return hit[1] if hit else None


def _factory(kind: str, scheme: str):
    table = _schemes(kind)
    hit = table.get(scheme)
    if hit is None:
        for ep in entry_points(group=f"tactcal.{kind}s"):
            if ep.name == scheme:
                return ep.load()
        raise UrlError(f"{kind} URL scheme '{scheme}://' is unknown (known: "
                       f"{', '.join(s + '://' for s in sorted(table))})")
    return load_ref(hit[0])


def open_robot(url: str, ctx: DeviceContext) -> Robot:
    scheme, _, _ = split_url(url)
    return _factory("robot", scheme)(url, ctx)


def open_sensor(url: str, ctx: DeviceContext) -> TactileSensor:
    scheme, _, _ = split_url(url)
    return _factory("sensor", scheme)(url, ctx)


# --------------------------------------------------------------------------- what families add


def sections(kind: str) -> dict[str, Any]:
    """Section name -> the pydantic model a family registers for the ``kind`` profile."""
    out: dict[str, Any] = {}
    for fam in families():
        ref = fam.robot_section if kind == "robot" else fam.sensor_section
        if ref:
            out[fam.name] = load_ref(ref)
    return out


def moved_keys(kind: str) -> dict[str, tuple[str, Family]]:
    """An older ``kind`` profile's key -> (where it is now, the family that says so)."""
    return {old: (new, fam) for fam in families()
            for old, new in (fam.robot_moved_keys if kind == "robot"
                             else fam.sensor_moved_keys).items()}


def command_modules() -> list[str]:
    """The modules that add the families' own commands (``tactcal sim ...``, ``tactcal bench
    ...``) when imported."""
    return [m for fam in families() for m in fam.commands]


def tool_exports() -> dict[str, str]:
    """Every family's tool export: name -> ``"module:function"`` (export-urdf --for)."""
    return {name: ref for fam in families() for name, ref in fam.tool_exports.items()}


def emulator_families(kind: str) -> list[Family]:
    """The families that declare an emulator for a ``kind`` device."""
    return [f for f in families() if (f.robot_emulator if kind == "robot" else f.sensor_emulator)]


def emulator_family(kind: str, profile: Any, name: str | None = None) -> Family:
    """The family whose ``kind`` emulator plays ``profile``'s device: ``name`` if given, else the
    one whose section the profile sets, else the only family with such an emulator."""
    have = emulator_families(kind)
    if name is not None:
        fam = family(name)
        if fam not in have:
            raise InputError(f"device family '{name}' brings no {kind} emulator (those that "
                             f"do: {', '.join(f.name for f in have) or 'none'})")
        return fam
    named = [f for f in have if f.name in getattr(profile, "model_fields_set", ())]
    if len(named) == 1:
        return named[0]
    if len(have) == 1:
        return have[0]
    raise InputError(f"which {kind} emulator for profile '{getattr(profile, 'name', '?')}'? "
                     f"its profile sets no section of one family (families with one: "
                     f"{', '.join(f.name for f in have) or 'none'}); name one with "
                     f"--{kind}-family")


def start_emulator(kind: str, name: str, world: Any, profile: Any, options: Any):
    """Start family ``name``'s ``kind`` emulator (InputError if it declares none)."""
    fam = family(name)
    ref = fam.robot_emulator if kind == "robot" else fam.sensor_emulator
    if not ref:
        have = ", ".join(f.name for f in emulator_families(kind)) or "none"
        raise InputError(f"device family '{name}' brings no {kind} emulator (those that do: "
                         f"{have})")
    return load_ref(ref)(world, profile, options)


def doctor_checks(kind: str, url: str, stats: dict, profile: Any) -> list:
    """The checks the family of ``url`` adds to doctor's (``[]`` if it adds none)."""
    fam = family_of(kind, url)
    ref = fam and (fam.robot_checks if kind == "robot" else fam.sensor_checks)
    return list(load_ref(ref)(stats, profile)) if ref else []


def doctor_rows(url: str, stats: dict) -> list[tuple[str, str]]:
    """The rows the robot family of ``url`` adds to doctor's table."""
    fam = family_of("robot", url)
    return list(load_ref(fam.robot_rows)(stats)) if fam and fam.robot_rows else []


def sensor_doctor_rows(url: str, stats: dict, config: dict) -> list[tuple[str, str]]:
    """The rows the sensor family of ``url`` adds to doctor's table."""
    fam = family_of("sensor", url)
    return list(load_ref(fam.sensor_rows)(stats, config)) if fam and fam.sensor_rows else []
