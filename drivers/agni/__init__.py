"""The AGNI family: a Myrmex-type tactile module over the AGNI serial protocol (a USB serial
port, or any pyserial URL), and an emulated module on a pty for the simulated cell
(docs/agni.md)."""

from tactcal.devices import Family

FAMILY = Family(
    "agni", "tactile module over the AGNI serial protocol (pyserial URL after the scheme)",
    docs="docs/agni.md",
    # agni:// names the protocol, as pyserial's scheme names its handler; serial:// is the
    # older spelling, kept as an alias
    sensor_schemes={"agni": "tactcal.drivers.agni.driver:sensor_from_url"},
    aliases={"serial": "agni"},
    sensor_section="tactcal.drivers.agni.settings:AgniSettings",
    sensor_moved_keys={k: f"agni.{k}" for k in ("address_layout", "sensor_type_id",
                                                 "device_id", "board")},
    sensor_emulator="tactcal.drivers.agni.cell:start_sensor_emulator",
    sensor_checks="tactcal.drivers.agni.doctor:checks",
    sensor_rows="tactcal.drivers.agni.doctor:rows",
    # tactcal sim sensor, tactcal bench parser
    commands=("tactcal.drivers.agni.sim_sensor", "tactcal.drivers.agni.bench_parser"),
)
