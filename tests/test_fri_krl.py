"""The shipped KRL program, checked against what the public KRL programs do.

The public originals: the Stanford FRI Library's ``FRIControl.src/.dat`` and
CentroEPiaggio/kuka-lwr's ``lwr_hw/krl/ros_control.src/.dat`` and
``ros_monitor.src``. No KRL compiler runs here, so these tests read the text:
each states a device fact and checks our files against it.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tactcal.drivers.fri import handshake as hs
from tactcal.profile import ProfileError, load_profile, load_robot

KRL = Path(hs.__file__).parent / "krl"
SRC = (KRL / "tactcal_fri.src").read_text()
DAT = (KRL / "tactcal_fri.dat").read_text()


def _code(text: str) -> list[str]:
    """The KRL lines without comments (``;`` to the end of the line), stripped, non-empty."""
    lines = (line.split(";", 1)[0].strip() for line in text.splitlines())
    return [line for line in lines if line]


CODE = _code(SRC)


def _body(name: str) -> list[str]:
    """The lines of ``DEF name(`` / ``DEFFCT ... name(`` up to its END / ENDFCT."""
    start = next(i for i, line in enumerate(CODE)
                 if re.match(rf"(DEF|DEFFCT \w+) {name}\(", line))
    end = next(i for i in range(start + 1, len(CODE)) if CODE[i] in ("END", "ENDFCT"))
    return CODE[start + 1:end]


def test_the_dat_declares_bas_before_the_src_calls_it() -> None:
    # FRIControl.dat and ros_control.dat both carry KUKA's basis declaration
    # `EXT BAS (BAS_COMMAND :IN,REAL :IN )` in the .dat; without it the .src's BAS(...) calls
    # do not compile
    assert any(line.startswith("BAS (") for line in CODE)
    assert "EXT BAS (BAS_COMMAND :IN,REAL :IN )" in _code(DAT)


def test_every_wait_is_bounded_by_a_timer() -> None:
    # ros_control.src waits `WAIT FOR ($FriState == #CMD)` with no way out: a friStart that
    # never reaches command mode hangs the program. KRL's $TIMER_FLAG[n] turns TRUE when
    # $TIMER[n] reaches 0 from below: every WAIT FOR here ends on it at the latest.
    waits = [line for line in CODE if line.startswith("WAIT FOR")]
    assert waits, "no WAIT FOR at all?"
    for line in waits:
        assert "$TIMER_FLAG[TIMER_NO]" in line, line
    start = _body("start_timer")
    assert "$TIMER[TIMER_NO] = -WAIT_MS" in start and "$TIMER_STOP[TIMER_NO] = FALSE" in start
    assert re.search(r"DECL INT WAIT_MS = \d+", DAT) and re.search(r"DECL INT TIMER_NO = \d+", DAT)


def test_position_control_is_committed_after_every_fristop_and_every_fall_back() -> None:
    # In monitor mode the KRL's $STIFFNESS governs the arm (Stanford's StopRobot() warns of
    # uncontrolled behaviour after friStop in joint impedance); the strategy may change only
    # in monitor mode, then COMMIT. So: to_position() commits strategy 10 ...
    to_pos = _body("to_position")
    assert "$STIFFNESS.STRATEGY = 10" in to_pos and to_pos.index(
        "$STIFFNESS.STRATEGY = 10") < to_pos.index("$STIFFNESS.COMMIT = TRUE")
    # ... friStop is called only at start-up (before to_position) and inside stop_fri() ...
    calls = [i for i, line in enumerate(CODE) if "friStop()" in line]
    first_to_pos = CODE.index("to_position()")
    stop_fri = CODE.index(next(line for line in CODE if line.startswith("DEFFCT BOOL stop_fri(")))
    for i in calls:
        assert i < first_to_pos or stop_fri < i < stop_fri + 5, CODE[i]
    # ... and every stop_fri() in the main program is followed by to_position() (or, when
    # monitor mode was not reached, the refusal the remote is told of)
    main = CODE[:CODE.index("END")]
    for i, line in enumerate(main):
        if "stop_fri()" in line:
            nxt = main[i + 1:i + 3]
            assert "to_position()" in nxt or "refuse(5)" in nxt, (line, nxt)
    # the fall-back branch (the KRC left command mode on its own) commits position control
    fell = main.index("IF $FriState <> #CMD THEN")
    assert main[fell + 1] == "to_position()"


def test_krl_stiffness_never_comes_from_a_request() -> None:
    # a GRAVITY request carries stiffness 0 (FRI command packet); copied into $STIFFNESS it
    # would govern the arm after friStop: only the .dat's HOLD_STIFF is ever committed
    assert not [line for line in CODE if "$FRI_FRM_REA" in line]
    for line in CODE:
        if line.startswith("$STIFFNESS.AXISSTIFFNESS ="):
            assert line == "$STIFFNESS.AXISSTIFFNESS = HOLD_STIFF", line
    hold = re.search(r"DECL E6AXIS HOLD_STIFF = \{([^}]*)\}", DAT).group(1)
    values = dict(p.split() for p in hold.split(","))
    assert all(float(values[a]) >= 500.0 for a in ("A1", "A2", "A3", "A4", "A5", "A6", "E1"))


def test_fristart_answer_is_checked() -> None:
    # FRIControl.src compares friStart's return value with #CMD; ours reports it to the remote
    # ($FRI_TO_INT[6]) and refuses (code 4) when command mode does not come
    i = next(i for i, line in enumerate(CODE) if line.startswith("ret = friStart("))
    after = CODE[i + 1:i + 14]
    assert "$FRI_TO_INT[6] = state_code(ret)" in after
    assert "IF $FriState == #CMD THEN" in after and "refuse(4)" in after
    assert hs.REFUSED_START == 4 and hs.START_ANSWER_I == 5  # $FRI_TO_INT[6], 0-based


def test_the_krcs_own_monitors_are_set_explicitly_with_the_public_values() -> None:
    # both public programs set $STIFFNESS.AXISMAXDELTA (100 per axis), MAXFORCE (300 N, 30 Nm);
    # ros_control/ros_monitor set AXISMAXDELTATRQ 100 Nm, 30 on A6 and E1
    for key, var in (("AXISMAXDELTA", "MAX_DELTA"), ("AXISMAXDELTATRQ", "MAX_DELTA_TRQ"),
                     ("MAXFORCE", "MAX_FORCE")):
        assert f"$STIFFNESS.{key} = {var}" in CODE
    def values(name: str) -> dict:
        body = re.search(rf"DECL \w+ {name} = \{{([^}}]*)\}}", DAT).group(1)
        return {k: float(v) for k, v in (p.split() for p in body.split(","))}
    assert all(values("MAX_DELTA")[a] == 100.0 for a in ("A1", "A2", "A3", "A4", "A5", "A6", "E1"))
    trq = values("MAX_DELTA_TRQ")
    assert [trq[a] for a in ("A1", "A2", "A3", "A4", "A5", "A6", "E1")] == [100.0] * 5 + [30.0] * 2
    force = values("MAX_FORCE")
    assert [force[a] for a in "XYZABC"] == [300.0] * 3 + [30.0] * 3
    # and set before FRI opens
    assert CODE.index("$STIFFNESS.MAXFORCE = MAX_FORCE") < next(
        i for i, line in enumerate(CODE) if line.startswith("ret = friOpen("))


def test_tool_and_load_are_selected_from_the_dat() -> None:
    # ros_control.src / ros_monitor.src select `BAS (#tool,1 )` ("input correct tool number
    # here"); BAS (#TOOL, n) sets $TOOL and $LOAD from TOOL_DATA[n] / LOAD_DATA[n]
    assert "BAS (#TOOL, TOOL_NO)" in CODE
    assert re.search(r"DECL INT TOOL_NO = \d+", DAT)
    load = _body("report_load")
    assert "$FRI_TO_REA[1] = $LOAD.M" in load and "$FRI_TO_INT[5] = TOOL_NO" in load


def test_the_handshake_tables_agree() -> None:
    assert f"$FRI_TO_INT[16] = {hs.HANDSHAKE_VERSION}" in CODE
    assert f"IF $FRI_FRM_INT[16] <> {hs.HANDSHAKE_VERSION} THEN" in CODE
    header = SRC[:SRC.index(";FOLD INI")]
    refusals = " ".join(header[header.index("$FRI_TO_INT[4]"):header.index("$FRI_TO_INT[5]")]
                        .replace(";", " ").split())
    for code, name in hs.REFUSED_NAMES.items():
        if code:
            assert f"{code} {name.split()[0]}" in refusals and f"refuse({code})" in CODE
    readme = (KRL / "README.md").read_text()
    assert f"version {hs.HANDSHAKE_VERSION}" in readme
    for var in ("$FRI_TO_INT[5]", "$FRI_TO_INT[6]", "$FRI_TO_INT[7]", "$FRI_TO_REA[1]",
                "$FRI_TO_REA[5..11]"):
        assert var in readme and var in SRC


def test_t1_limits_are_at_or_under_the_field_reports() -> None:
    # CentroEPiaggio/kuka-lwr issues #85/#89: "excessive commanded joint speed (in T1)"; the
    # limits used there: 0.24 rad/s, 0.5-0.8 rad/s^2
    rp = load_robot("lwr4plus")
    assert rp.fri.t1_max_joint_velocity_rad_s <= 0.24
    assert rp.fri.t1_max_joint_acceleration_rad_s2 <= 0.5
    with pytest.raises(ProfileError, match="fri.t1_max_joint_velocity_rad_s: .*allowed"):
        load_profile("robot", "lwr4plus", {"fri": {"t1_max_joint_velocity_rad_s": 0.35}})


def test_the_emulated_krc_runs_the_shipped_dat_values() -> None:
    # the emulator models this program: its settings are the .dat's, not ours
    from tactcal.drivers.fri.krc_emulator import KrlSettings

    k = KrlSettings()
    assert k.wait_s * 1000.0 == float(re.search(r"DECL INT WAIT_MS = (\d+)", DAT).group(1))
    assert k.tool_no == int(re.search(r"DECL INT TOOL_NO = (\d+)", DAT).group(1))
    hold = re.search(r"DECL E6AXIS HOLD_STIFF = \{A1 ([\d.]+),", DAT).group(1)
    damp = re.search(r"DECL E6AXIS HOLD_DAMP = \{A1 ([\d.]+),", DAT).group(1)
    assert k.hold_stiffness_nm_rad == float(hold) and k.hold_damping == float(damp)
