"""The contract runs over every driver tactcal ships and one from outside the tree: a family
registered without a rig here fails this test, not a calibration."""

from __future__ import annotations

from rigs import ROBOT_RIGS, SENSOR_RIGS, rig_id

from tactcal.registry import families

# the rig that opens a family's driver, by the rig's name (rigs.rig_id)
OUTSIDE = {"thirdparty": "looparm"}  # tests/contract/thirdparty, installed by its entry point


def _family(rig) -> str:
    name = getattr(rig, "family", rig_id(rig).split("-")[0])
    return OUTSIDE.get(name, name)


def test_every_family_that_ships_has_its_drivers_in_the_contract():
    robots = {_family(r) for r in ROBOT_RIGS}
    sensors = {_family(r) for r in SENSOR_RIGS}
    assert {f.name for f in families() if f.robot_schemes} <= robots
    assert {f.name for f in families() if f.sensor_schemes} <= sensors
    assert "looparm" in robots  # and a driver from outside the tree


def test_the_contract_runs_over_at_least_five_drivers_without_the_optional_extras():
    # the Franka rig is skipped where pylibfranka and franky-sim are not installed
    needs_extra = [r for r in ROBOT_RIGS if getattr(r, "requires", ())]
    drivers = len(ROBOT_RIGS) + len(SENSOR_RIGS) - len(needs_extra)
    assert drivers >= 5, [rig_id(r) for r in (*ROBOT_RIGS, *SENSOR_RIGS)]
