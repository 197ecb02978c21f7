"""Every message a recording carries, from its field table: arbitrary field values encode and
decode to the same values, with tactcal's decoder and with mcap_ros2's (from the schema text
the recorder writes), float64 bit for bit; and the shipped .msg files are the tables'."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tactcal.recording import cdr, messages
from tactcal.recording.messages import PRIMITIVES, Field, Message

decoder = pytest.importorskip("mcap_ros2.decoder")
records = pytest.importorskip("mcap.records")

# ROS strings are NUL-terminated: a NUL inside one is not a value a ROS tool can carry
_text = st.text(st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)),
                max_size=12)


def _scalar(kind: str) -> st.SearchStrategy:
    if kind == "string":
        return _text
    if kind == "bool":
        return st.booleans()
    if kind == "float64":
        return st.floats(width=64)  # NaN and infinities too
    if kind == "float32":
        return st.floats(width=32)
    code, size = PRIMITIVES[kind]
    bits = 8 * size
    return st.integers(0, 2**bits - 1) if code.isupper() else st.integers(-2**(bits - 1),
                                                                           2**(bits - 1) - 1)


def _field(f: Field) -> st.SearchStrategy:
    one = _values(f.type) if isinstance(f.type, Message) else _scalar(f.type)
    return st.lists(one, max_size=4) if f.sequence else one


def _values(msg: Message) -> st.SearchStrategy:
    return st.tuples(*(_field(f) for f in msg.fields))


def _same_number(kind: str, want, got) -> bool:
    if kind == "float64":  # exact: the same bits, NaN payloads included
        return struct.pack("<d", want) == struct.pack("<d", float(got))
    if kind == "float32":
        return (math.isnan(want) and math.isnan(got)) or want == got
    return want == got and type(got) is not float


def _same(msg: Message, want: tuple, got, by_name: bool) -> bool:
    """``got`` holds ``want`` field for field (by position, or by attribute for mcap_ros2)."""
    for i, f in enumerate(msg.fields):
        g = getattr(got, f.name) if by_name else got[i]
        w = want[i]
        if f.sequence:
            g = list(g)  # NumPy arrays, lists, and bytes for uint8[] (mcap_ros2)
            if len(g) != len(w):
                return False
            pairs = zip(w, g, strict=True)
        else:
            pairs = [(w, g)]
        for a, b in pairs:
            if isinstance(f.type, Message):
                ok = _same(f.type, a, b, by_name)
            elif f.type == "string":
                ok = a == b
            else:
                ok = _same_number(f.type, a, b.item() if isinstance(b, np.generic) else b)
            if not ok:
                return False
    return True


def _ros2(msg: Message, data: bytes):
    schema = records.Schema(id=1, name=msg.name, encoding="ros2msg", data=msg.schema().encode())
    return decoder.DecoderFactory().decoder_for("cdr", schema)(data)


@pytest.mark.parametrize("msg", messages.ALL, ids=lambda m: m.name)
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_every_message_round_trips_through_both_decoders(msg, data):
    values = data.draw(_values(msg))
    blob = cdr.CODECS[msg.name].encode(*values)
    assert _same(msg, values, cdr.CODECS[msg.name].decode(blob), by_name=False)
    assert _same(msg, values, _ros2(msg, blob), by_name=True)


def test_the_comparison_can_fail():
    """A value changed in one bit, one element or one nested field is told apart."""
    msg = messages.TF_MESSAGE
    v = ([(((1, 2), "a"), "b", ((0.0, 1.0, 2.0), (0.0, 0.0, 0.0, 1.0)))],)
    got = cdr.TF_MESSAGE.decode(cdr.TF_MESSAGE.encode(*v))
    assert _same(msg, v, got, False)
    assert not _same(msg, ([(((1, 2), "a"), "b", ((0.0, 1.0, 2.0), (0.0, 0.0, 0.0, -1.0)))],),
                     got, False)
    assert not _same(messages.EVENT, (-0.0, "", "", ""), cdr.EVENT.decode(
        cdr.EVENT.encode(0.0, "", "", "")), False)


def test_a_decoded_message_is_its_named_fields():
    e = cdr.EVENT.decode(cdr.EVENT.encode(1.5, "phase_start", "EP1", "{}"))
    assert e == cdr.EVENT.value(1.5, "phase_start", "EP1", "{}") and e.kind == "phase_start"


def test_shipped_msg_files_are_what_the_tables_define():
    folder = Path(cdr.__file__).parent / "msg"
    shipped = {p.name: p.read_text() for p in folder.glob("*.msg")}
    assert shipped == messages.msg_files()  # if not: messages.write_msg_files()
    assert set(shipped) == {"Tick.msg", "TactileFrame.msg", "Metadata.msg", "Event.msg",
                            "SimTruth.msg"}


def test_schema_text_is_the_definition_then_each_dependency_once():
    text = messages.TF_MESSAGE.schema()
    heads = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert heads == ["MSG: geometry_msgs/TransformStamped", "MSG: std_msgs/Header",
                     "MSG: builtin_interfaces/Time", "MSG: geometry_msgs/Transform",
                     "MSG: geometry_msgs/Vector3", "MSG: geometry_msgs/Quaternion"]
    assert text.startswith("geometry_msgs/TransformStamped[] transforms\n")
