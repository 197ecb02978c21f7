"""The Franka family: a Franka Research 3 through libfranka (pylibfranka, the optional extra
``franka``), and its simulated cell on franky-sim's MuJoCo (the extra ``franka-sim``;
docs/franka.md)."""

from tactcal.devices import Family

FAMILY = Family(
    "franka", "Franka Research 3 through libfranka (pylibfranka), 1 kHz",
    docs="docs/franka.md",
    robot_schemes={"franka": "tactcal.drivers.franka.driver:robot_from_url"},
    robot_section="tactcal.drivers.franka.settings:FrankaSettings",
    robot_emulator="tactcal.drivers.franka.cell:start_robot_emulator",
    robot_checks="tactcal.drivers.franka.doctor:checks",
    robot_rows="tactcal.drivers.franka.doctor:rows",
    tool_exports={"franka-desk": "tactcal.drivers.franka.desk:export"},  # endeffector-config.json
)
