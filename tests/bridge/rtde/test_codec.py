"""RTDE codec: golden bytes written by hand from the protocol description, round trips, malformed input."""
import socket
import struct
import time

import pytest
from hypothesis import given, settings, strategies as st

from bridge.rtde import codec, fields
from bridge.rtde.codec import PacketType, Recipe


# ---- golden byte strings (from the protocol text: uint16 size incl. header, uint8 type, payload) -------------
def test_protocol_request_v2_golden():
    assert codec.pack_protocol_request(2) == bytes([0x00, 0x05, 0x56, 0x00, 0x02])


def test_protocol_request_v1_golden():
    assert codec.pack_protocol_request(1) == bytes.fromhex("0005560001")


def test_empty_requests_golden():
    assert codec.pack_version_request() == bytes.fromhex("000376")  # 'v'
    assert codec.pack_empty_request(PacketType.START) == bytes.fromhex("000353")  # 'S'
    assert codec.pack_empty_request(PacketType.PAUSE) == bytes.fromhex("000350")  # 'P'


def test_success_reply_golden():
    assert codec.pack_success(PacketType.REQUEST_PROTOCOL_VERSION, True) == bytes.fromhex("00045601")
    assert codec.pack_success(PacketType.START, False) == bytes.fromhex("00045300")


def test_version_reply_golden():
    b = codec.pack_version_reply((5, 11, 2, 108))
    assert b == bytes.fromhex("0013" "76" "00000005" "0000000b" "00000002" "0000006c")
    assert codec.unpack_version_reply(b[3:]) == (5, 11, 2, 108)


def test_setup_outputs_v2_golden():
    b = codec.pack_setup_outputs_request(["timestamp", "actual_q"], 125.0)
    payload = struct.pack(">d", 125.0) + b"timestamp,actual_q"
    assert b == struct.pack(">HB", 3 + len(payload), ord("O")) + payload
    assert b[3:11] == bytes.fromhex("405f400000000000")  # 125.0 as IEEE-754 big-endian
    assert codec.unpack_setup_outputs_request(b[3:]) == (125.0, ["timestamp", "actual_q"])


def test_setup_outputs_v1_has_no_frequency():
    b = codec.pack_setup_outputs_request(["timestamp"], 125.0, protocol=1)
    assert b == b"\x00\x0cOtimestamp"
    assert codec.unpack_setup_outputs_request(b[3:], protocol=1) == (None, ["timestamp"])


def test_trailing_comma_from_ur_rtde_is_ignored():
    assert codec.unpack_setup_inputs_request(b"input_int_register_0,input_double_register_0,") == [
        "input_int_register_0", "input_double_register_0"]


def test_setup_reply_golden():
    b = codec.pack_setup_reply(PacketType.SETUP_OUTPUTS, 1, ["DOUBLE", "VECTOR6D"])
    assert b == b"\x00\x13O\x01DOUBLE,VECTOR6D"
    assert codec.unpack_setup_reply(b[3:]) == (1, ["DOUBLE", "VECTOR6D"])
    v1 = codec.pack_setup_reply(PacketType.SETUP_OUTPUTS, None, ["DOUBLE"])
    assert v1 == b"\x00\x09ODOUBLE"
    assert codec.unpack_setup_reply(v1[3:], with_id=False) == (None, ["DOUBLE"])


def test_text_message_v2_golden():
    b = codec.pack_text_message(codec.TextMessage("hi", "ab", codec.MessageLevel.WARNING))
    assert b == bytes.fromhex("000a4d02686902616202")
    assert codec.unpack_text_message(b[3:]) == codec.TextMessage("hi", "ab", 2)


def test_text_message_v1_is_level_and_text():
    b = codec.pack_text_message(codec.TextMessage("hi", "ignored", 1), protocol=1)
    assert b == bytes.fromhex("00064d016869")
    assert codec.unpack_text_message(b[3:], protocol=1) == codec.TextMessage("hi", "", 1)


def test_data_package_golden():
    r = Recipe(3, ("robot_mode", "actual_q", "safety_status_bits", "output_bit_register_64", "speed_slider_mask"),
               ("INT32", "VECTOR6D", "UINT32", "BOOL", "UINT8"))
    q = (0.0, -1.5, 1.5, -1.5, -1.5, 0.25)
    b = r.pack({"robot_mode": 7, "actual_q": q, "safety_status_bits": 4, "output_bit_register_64": True,
                "speed_slider_mask": 255})
    expect_payload = b"\x03" + bytes.fromhex("00000007") + b"".join(struct.pack(">d", x) for x in q) \
        + bytes.fromhex("00000004") + b"\x01" + b"\xff"
    assert b == struct.pack(">HB", 3 + len(expect_payload), 0x55) + expect_payload
    assert r.unpack(b[3:]) == {"robot_mode": 7, "actual_q": q, "safety_status_bits": 4,
                               "output_bit_register_64": True, "speed_slider_mask": 255}


def test_every_type_round_trips():
    values = {"BOOL": True, "UINT8": 200, "UINT32": 4_000_000_000, "UINT64": 2**63 + 5, "INT32": -7,
              "DOUBLE": -1.25, "VECTOR3D": (1.0, 2.0, 3.0), "VECTOR6D": (1.0, 2.0, 3.0, 4.0, 5.0, 6.0),
              "VECTOR6INT32": (-1, 2, -3, 4, -5, 6), "VECTOR6UINT32": (1, 2, 3, 4, 5, 4_000_000_000)}
    names = tuple(f"f{i}" for i in range(len(values)))
    r = Recipe(9, names, tuple(values))
    b = r.pack(list(values.values()))
    assert r.size == 1 + 1 + 1 + 4 + 8 + 4 + 8 + 24 + 48 + 24 + 24
    assert list(r.unpack(codec.decode_packet(b)[1]).values()) == list(values.values())


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from(sorted(fields.OUTPUTS)), min_size=1, max_size=20, unique=True), st.data())
def test_recipe_round_trip_property(names, data):
    types = tuple(fields.OUTPUTS[n] for n in names)
    vals = []
    for t in types:
        code, n = codec.TYPES[t]
        el = {"?": st.booleans(), "B": st.integers(0, 255), "I": st.integers(0, 2**32 - 1),
              "Q": st.integers(0, 2**64 - 1), "i": st.integers(-2**31, 2**31 - 1),
              "d": st.floats(allow_nan=False)}[code]
        vals.append(data.draw(el) if n == 1 else tuple(data.draw(st.lists(el, min_size=n, max_size=n))))
    r = Recipe(1, tuple(names), types)
    assert list(r.unpack(codec.decode_packet(r.pack(vals))[1]).values()) == vals


def test_v1_output_package_has_no_recipe_id():
    r = Recipe(0, ("timestamp",), ("DOUBLE",), with_id=False)
    assert r.pack([2.0]) == b"\x00\x0bU" + struct.pack(">d", 2.0)


# ---- malformed input -----------------------------------------------------------------------------------------
def test_not_found_and_in_use_name_the_fields():
    with pytest.raises(codec.RecipeError) as e:
        codec.recipe_from_reply(["actual_q", "bogus", "input_int_register_0"], 1,
                                ["VECTOR6D", "NOT_FOUND", "IN_USE"], "setup")
    assert e.value.not_found == ("bogus",) and e.value.in_use == ("input_int_register_0",)
    assert "bogus" in str(e.value) and "input_int_register_0" in str(e.value)


def test_size_smaller_than_header_rejected():
    buf = codec.PacketBuffer()
    buf.feed(b"\x00\x02U")
    with pytest.raises(codec.MalformedPacket, match="smaller than the 3-byte header"):
        buf.pop()


def test_unknown_type_rejected():
    with pytest.raises(codec.UnknownPacketType, match="unknown RTDE packet type 90"):
        codec.decode_packet(b"\x00\x03Z")


def test_size_mismatch_rejected():
    with pytest.raises(codec.MalformedPacket, match="says 6 bytes, got 5"):
        codec.decode_packet(b"\x00\x06V\x00\x02")


def test_wrong_payload_lengths_rejected():
    with pytest.raises(codec.MalformedPacket):
        codec.unpack_version_reply(b"\x00" * 15)
    with pytest.raises(codec.MalformedPacket):
        codec.unpack_protocol_request(b"\x02")
    with pytest.raises(codec.MalformedPacket):
        codec.unpack_text_message(b"\x09abc")  # message length overruns
    r = Recipe(1, ("timestamp",), ("DOUBLE",))
    with pytest.raises(codec.MalformedPacket, match="must be 9 bytes"):
        r.unpack(b"\x01\x00\x00")
    with pytest.raises(codec.MalformedPacket, match="recipe id 2"):
        r.unpack(b"\x02" + b"\x00" * 8)


def test_bad_values_rejected_clearly():
    r = Recipe(1, ("actual_q",), ("VECTOR6D",))
    with pytest.raises(ValueError, match="needs 6 items"):
        r.pack([(1.0, 2.0)])
    with pytest.raises(ValueError, match="lacks value"):
        r.pack({})
    with pytest.raises(codec.RecipeError):
        Recipe(1, ("a",), ("FLOAT",))


def test_buffer_splits_a_stream_byte_by_byte():
    stream = codec.pack_protocol_request(2) + codec.pack_version_reply((3, 15, 0, 0)) + codec.pack_version_request()
    buf = codec.PacketBuffer()
    got = []
    for i in range(len(stream)):
        buf.feed(stream[i:i + 1])
        got += buf.pop_all()
    assert [t for t, _ in got] == [ord("V"), ord("v"), ord("v")]
    assert got[1][1] == struct.pack(">IIII", 3, 15, 0, 0)


# ---- the reader never hangs ------------------------------------------------------------------------------------
def _pair():
    a, b = socket.socketpair()
    return a, b


def test_reader_deadline_on_silence_and_on_a_partial_packet():
    a, b = _pair()
    try:
        r = codec.PacketReader(a)
        t0 = time.monotonic()
        with pytest.raises(codec.PacketTimeout):
            r.read(0.05)
        b.sendall(b"\x00\x05V\x00")  # one byte short
        with pytest.raises(codec.PacketTimeout, match="4 bytes pending"):
            r.read(0.05)
        assert time.monotonic() - t0 < 2.0
        b.sendall(b"\x02")  # the partial packet is completed later: nothing was lost
        assert r.read(1.0) == (ord("V"), b"\x00\x02")
    finally:
        a.close()
        b.close()


def test_reader_eof_inside_a_packet_is_truncated():
    a, b = _pair()
    r = codec.PacketReader(a)
    b.sendall(b"\x00\x10U\x01")
    b.close()
    with pytest.raises(codec.TruncatedPacket):
        r.read(1.0)
    a.close()


def test_reader_clean_eof_and_garbage():
    a, b = _pair()
    r = codec.PacketReader(a)
    b.sendall(b"GARBAGE!")
    with pytest.raises(codec.MalformedPacket):
        r.read(1.0)
    b.close()
    a2, b2 = _pair()
    b2.close()
    with pytest.raises(codec.ConnectionClosed):
        codec.PacketReader(a2).read(1.0)
    a.close()
    a2.close()


def test_output_table_types_match_the_rtde_guide():
    # spot checks of types ur_rtde decodes with its own table
    expect = {"timestamp": "DOUBLE", "actual_q": "VECTOR6D", "robot_mode": "INT32", "joint_mode": "VECTOR6INT32",
              "safety_mode": "INT32", "runtime_state": "UINT32", "actual_digital_input_bits": "UINT64",
              "actual_digital_output_bits": "UINT64", "robot_status_bits": "UINT32",
              "safety_status_bits": "UINT32", "actual_tool_accelerometer": "VECTOR3D", "payload_cog": "VECTOR3D",
              "payload_inertia": "VECTOR6D", "output_int_register_47": "INT32",
              "output_double_register_0": "DOUBLE", "output_bit_register_127": "BOOL",
              "script_control_line": "UINT32", "tool_output_voltage": "INT32", "tool_output_mode": "UINT8",
              "elbow_position": "VECTOR3D", "ft_raw_wrench": "VECTOR6D"}
    for n, t in expect.items():
        assert fields.OUTPUTS[n] == t, n
    assert fields.output_type("no_such_field") == "NOT_FOUND"
    assert fields.INPUTS["speed_slider_fraction"] == "DOUBLE"
    assert fields.INPUTS["standard_digital_output_mask"] == "UINT8"
    assert "output_int_register_0" not in fields.INPUTS
