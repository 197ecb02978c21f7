"""The AGNI family's doctor: what ``tactcal doctor --sensor agni://...`` adds to the core's
checks (frames the channel-nibble check refused) and to its table (the module as it describes
itself, the other sensors on its bus, the channel nibbles)."""

from __future__ import annotations

from typing import Any

from tactcal.devices import Check, Status

MAX_REJECTED_SHARE = 0.001  # as the core's framing errors: at most 0.1 % of frames


def checks(stats: dict, profile: Any) -> list[Check]:
    """The family's checks (:attr:`tactcal.devices.Family.sensor_checks`)."""
    rejected = int(stats.get("rejected_frames", 0))
    if not rejected:
        return []
    # the why names the nibble that did not fit and what to try (drivers/agni/nibbles.py)
    share = rejected / (int(stats.get("frames", 0)) + rejected)
    return [Check("channel nibbles", Status.FAIL if share > MAX_REJECTED_SHARE else Status.WARN,
                  str(stats.get("address_why", "")), share, MAX_REJECTED_SHARE)]


def _fmt(v: object) -> str:
    return "-" if v is None else str(v)


def rows(stats: dict, config: dict) -> list[tuple[str, str]]:
    """Rows for doctor's sensor table (:attr:`tactcal.devices.Family.sensor_rows`)."""
    out = []
    if config:
        sensors = ", ".join(f"#{s['id']} type 0x{s['type_id']:04X} {s['data_length']} B"
                            for s in config.get("sensors", []))
        out.append(("device", f"protocol v{_fmt(config.get('version'))}, device id "
                    f"{_fmt(config.get('device_id'))}, serial "
                    f"{_fmt(config.get('serial_number'))}"))
        out.append(("sensors", sensors or "-"))
        mine_id = config.get("module_sensor_id")
        if mine_id is not None:
            mine = next((s for s in config.get("sensors", []) if s["id"] == mine_id), None)
            checked = ("type checked" if config.get("sensor_type_id") is not None else
                       "type not checked: the profile names no sensor_type_id"
                       + (f" (this one is 0x{mine['type_id']:04X})" if mine else ""))
            other = stats.get("other_board_frames") or 0
            out.append(("module", f"#{mine_id}, board {config.get('board', 0)}; {checked}"
                        + (f"; {other} frames of other sensors dropped" if other else "")))
    if stats.get("address_layout") is not None:
        out.append(("channel nibbles", f"{stats['address_layout']}, "
                    f"{stats.get('rejected_frames', 0)} frames refused"))
    return out
