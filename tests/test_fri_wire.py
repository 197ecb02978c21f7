"""FRI 1.x packets: layout byte for byte, and no malformed datagram ever parsed."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tactcal.drivers.fri import wire


def _valid_msr(seq: int = 7) -> bytearray:
    rec = wire.new_msr()
    rec["sendSeqCount"] = seq
    rec["state"] = wire.STATE_MON
    rec["quality"] = wire.QUALITY_PERFECT
    rec["control"] = wire.CONTROL_JNT_IMP
    rec["msrJntPos"] = [0.1, 0.6, -0.2, -1.4, 0.3, 0.9, -0.5]
    rec["cmdJntPos"] = rec["msrJntPos"]
    return bytearray(rec.tobytes())


def test_sizes_ids_and_offsets_match_the_reference() -> None:
    assert wire.MSR_DTYPE.itemsize == 916 and wire.CMD_DTYPE.itemsize == 376
    assert (wire.MSR_DATAGRAM_ID, wire.CMD_DATAGRAM_ID) == (0x2006, 0x1005)
    off = {n: wire.MSR_DTYPE.fields[n][1] for n in wire.MSR_DTYPE.names}
    # header 8, krl 132, intf 40, robot state 36, data 700
    assert off["krl_real"] == 8 and off["krl_int"] == 72 and off["krl_bool"] == 136
    assert off["timestamp"] == 140 and off["state"] == 144 and off["quality"] == 146
    assert off["answerRate"] == 160 and off["missCounter"] == 176
    assert off["power"] == 180 and off["temperature"] == 188
    assert (off["msrJntPos"], off["msrCartPos"], off["cmdJntPos"], off["cmdJntPosFriOffset"],
            off["estExtTcpFT"], off["jacobian"], off["massMatrix"], off["gravity"]) == (
        216, 244, 292, 320, 500, 524, 692, 888)
    coff = {n: wire.CMD_DTYPE.fields[n][1] for n in wire.CMD_DTYPE.names}
    assert (coff["cmdFlags"], coff["jntPos"], coff["cartPos"], coff["addJntTrq"],
            coff["addTcpFT"], coff["jntStiffness"], coff["jntDamping"], coff["cartStiffness"],
            coff["cartDamping"]) == (140, 144, 172, 220, 248, 272, 300, 328, 352)


def test_flag_masks() -> None:
    assert (wire.FLAG_JNTPOS, wire.FLAG_JNTTRQ, wire.FLAG_JNTSTIFF, wire.FLAG_JNTDAMP,
            wire.FLAG_CARTPOS, wire.FLAG_TCPFT, wire.FLAG_CARTSTIFF, wire.FLAG_CARTDAMP) == (
        0x1, 0x4, 0x10, 0x20, 0x100, 0x400, 0x1000, 0x2000)


def test_little_endian_bytes_by_hand() -> None:
    """Encode with struct (independent of the dtype) and read with the dtype, and back."""
    data = _valid_msr()
    struct.pack_into("<4H", data, 0, 513, 65535, 916, 0x2006)
    struct.pack_into("<f2H", data, 140, 12.5, wire.STATE_CMD, wire.QUALITY_OK)
    struct.pack_into("<7f", data, 216, *[0.5 * i for i in range(7)])
    struct.pack_into("<I", data, 176, 123456)
    rec = wire.parse_msr(bytes(data))
    assert (int(rec["sendSeqCount"]), int(rec["reflSeqCount"])) == (513, 65535)
    assert float(rec["timestamp"]) == 12.5 and int(rec["state"]) == wire.STATE_CMD
    assert int(rec["quality"]) == wire.QUALITY_OK and int(rec["missCounter"]) == 123456
    assert np.allclose(rec["msrJntPos"], [0.5 * i for i in range(7)])
    cmd = wire.new_cmd()
    cmd["cmdFlags"] = wire.FLAG_JNTPOS | wire.FLAG_JNTSTIFF
    cmd["jntPos"] = np.arange(7) * 0.25
    cmd["jntStiffness"] = 500.0
    raw = cmd.tobytes()
    assert len(raw) == 376
    assert struct.unpack_from("<4H", raw, 0)[2:] == (376, 0x1005)
    assert struct.unpack_from("<I", raw, 140)[0] == 0x11
    assert struct.unpack_from("<7f", raw, 144) == tuple(0.25 * i for i in range(7))
    assert struct.unpack_from("<7f", raw, 272) == (500.0,) * 7
    assert wire.classify_cmd(raw, len(raw)) is None


def test_framing_errors_are_named() -> None:
    good = _valid_msr()
    assert wire.classify_msr(good, len(good)) is None
    assert wire.classify_msr(good[:915], 915) == wire.DROP_SIZE
    assert wire.classify_msr(good + b"\0", 917) == wire.DROP_SIZE
    bad_id = bytearray(good)
    struct.pack_into("<H", bad_id, 6, wire.CMD_DATAGRAM_ID)
    assert wire.classify_msr(bad_id, 916) == wire.DROP_ID
    bad_size = bytearray(good)
    struct.pack_into("<H", bad_size, 4, 900)
    assert wire.classify_msr(bad_size, 916) == wire.DROP_PACKET_SIZE
    bad_state = bytearray(good)
    struct.pack_into("<H", bad_state, 144, 3)
    assert wire.classify_msr(bad_state, 916) == wire.DROP_FIELD
    nan = bytearray(good)
    struct.pack_into("<f", nan, 216 + 8, float("nan"))
    assert wire.classify_msr(nan, 916) == wire.DROP_NONFINITE
    huge = bytearray(good)
    struct.pack_into("<f", huge, 292, 1e6)
    assert wire.classify_msr(huge, 916) == wire.DROP_IMPLAUSIBLE
    with pytest.raises(ValueError, match="size"):
        wire.parse_msr(bytes(good[:100]))
    # a command packet is never taken for a measurement, nor the other way round
    cmd = wire.new_cmd().tobytes()
    assert wire.classify_msr(cmd, len(cmd)) == wire.DROP_SIZE
    assert wire.classify_cmd(bytes(good), 916) == wire.DROP_SIZE


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=0, max_size=1200))
def test_arbitrary_bytes_never_raise_and_are_never_parsed_unless_framed(data: bytes) -> None:
    reason = wire.classify_msr(data, len(data))
    framed = (len(data) == 916 and struct.unpack_from("<H", data, 6)[0] == 0x2006
              and struct.unpack_from("<H", data, 4)[0] == 916)
    if not framed:
        assert reason in wire.DROP_REASONS
    creason = wire.classify_cmd(data, len(data))
    if len(data) != 376:
        assert creason == wire.DROP_SIZE


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=916 - 8, max_size=916 - 8))
def test_framed_garbage_is_parsed_only_when_every_checked_field_is_sane(body: bytes) -> None:
    data = struct.pack("<4H", 1, 0, 916, 0x2006) + body
    reason = wire.classify_msr(data, len(data))
    rec = np.frombuffer(data, wire.MSR_DTYPE, 1)[0]
    sane = (int(rec["state"]) <= 2 and int(rec["quality"]) <= 3 and int(rec["control"]) <= 3
            and np.isfinite(rec["msrJntPos"]).all() and np.isfinite(rec["cmdJntPos"]).all()
            and np.isfinite(rec["cmdJntPosFriOffset"]).all() and np.isfinite(rec["timestamp"])
            and np.abs(rec["msrJntPos"]).max() <= 2 * np.pi
            and np.abs(np.r_[rec["cmdJntPos"], rec["cmdJntPosFriOffset"]]).max() <= 4 * np.pi)
    assert (reason is None) == bool(sane)
    if reason is None:
        assert wire.parse_msr(data)["packetSize"] == 916
    else:
        with pytest.raises(ValueError):
            wire.parse_msr(data)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 915), st.integers(0, 255))
def test_any_single_byte_change_to_the_frame_is_caught(pos: int, value: int) -> None:
    data = _valid_msr()
    old = data[pos]
    data[pos] = value
    reason = wire.classify_msr(data, 916)
    if 4 <= pos < 8 and value != old:
        assert reason in (wire.DROP_ID, wire.DROP_PACKET_SIZE)


@given(st.integers(0, 65535), st.integers(1, 32767))
def test_sequence_order_wraps(a: int, d: int) -> None:
    b = (a + d) % 65536
    assert wire.seq_newer(b, a) and not wire.seq_newer(a, b)
    assert not wire.seq_newer(a, a)


def test_packet_buffer_views_follow_the_bytes() -> None:
    buf = wire.PacketBuffer(wire.MSR_DTYPE)
    view = buf.rec["msrJntPos"]
    data = _valid_msr()
    buf.data[:916] = data
    assert np.allclose(view, [0.1, 0.6, -0.2, -1.4, 0.3, 0.9, -0.5])
    assert len(buf.data) == 917  # one spare byte: an oversized datagram shows as oversized
