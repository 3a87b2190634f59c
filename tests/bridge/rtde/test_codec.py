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


# ---- pinned by mutation testing (issue 15): values past 127, size limits, every error named ----------------------
def _exact(exc, msg, fn, *args, **kw):
    with pytest.raises(exc) as e:
        fn(*args, **kw)
    assert str(e.value) == msg
    return e.value


def test_constants_and_error_types():
    assert (codec.HEADER_SIZE, codec.MAX_PACKET_SIZE, codec.PROTOCOL_V1, codec.PROTOCOL_V2) == (3, 65535, 1, 2)
    assert [int(t) for t in PacketType] == [86, 118, 77, 79, 73, 83, 80, 85]
    assert codec.PACKET_TYPES == frozenset([86, 118, 77, 79, 73, 83, 80, 85])
    assert [int(v) for v in codec.MessageLevel] == [0, 1, 2, 3]
    assert (codec.NOT_FOUND, codec.IN_USE) == ("NOT_FOUND", "IN_USE")
    assert issubclass(codec.MalformedPacket, ValueError) and issubclass(codec.TruncatedPacket, codec.MalformedPacket)
    assert issubclass(codec.UnknownPacketType, codec.MalformedPacket)
    assert issubclass(codec.ConnectionClosed, ConnectionError) and issubclass(codec.PacketTimeout, TimeoutError)
    e = codec.RecipeError("x")
    assert isinstance(e, ValueError) and e.not_found == () and e.in_use == ()


def test_packet_size_limit_both_sides():
    b = codec.encode_packet(PacketType.DATA_PACKAGE, b"\xab" * 65532)  # size field 65535: the largest packet
    assert b[:3] == b"\xff\xffU" and len(b) == 65535
    assert codec.decode_packet(b) == (0x55, b"\xab" * 65532)
    _exact(codec.MalformedPacket, "payload of 65533 bytes does not fit one RTDE packet (max 65532)",
           codec.encode_packet, PacketType.DATA_PACKAGE, b"\x00" * 65533)
    assert codec.encode_packet(PacketType.START) == b"\x00\x03S"  # the smallest: a header alone
    assert codec.decode_packet(b"\x00\x03S") == (0x53, b"")


def test_header_checks_exact():
    codec.check_header(3, 0x55)
    _exact(codec.MalformedPacket, "packet size field 2 is smaller than the 3-byte header", codec.check_header, 2, 0x55)
    _exact(codec.UnknownPacketType, "unknown RTDE packet type 90 ('Z')", codec.check_header, 3, 90)
    _exact(codec.UnknownPacketType, "unknown RTDE packet type 32 (' ')", codec.check_header, 3, 32)
    _exact(codec.UnknownPacketType, "unknown RTDE packet type 126 ('~')", codec.check_header, 3, 126)
    for t in (0, 31, 127, 200):
        _exact(codec.UnknownPacketType, f"unknown RTDE packet type {t} ('?')", codec.check_header, 3, t)


def test_decode_packet_exact():
    for n in (0, 1, 2):
        _exact(codec.TruncatedPacket, f"{n} bytes are not even a header", codec.decode_packet, b"\x00\x03S"[:n])
    _exact(codec.MalformedPacket, "packet size field says 4 bytes, got 5", codec.decode_packet, b"\x00\x04S\x01\x02")
    # a size field past 255 (two bytes, big-endian)
    payload = bytes(range(256)) + b"\x07"
    assert codec.decode_packet(struct.pack(">HB", 260, 0x55) + payload) == (0x55, payload)


def test_buffer_partial_header_payload_and_len():
    buf = codec.PacketBuffer()
    assert len(buf) == 0 and buf.pop() is None and buf.pop_all() == []
    buf.feed(b"\x00\x05")
    assert buf.pop() is None and len(buf) == 2
    buf.feed(b"V\x00")  # a whole header with the payload incomplete: nothing yet
    assert buf.pop() is None and len(buf) == 4
    buf.feed(b"\x02\x00\x03")  # the rest, and the start of a header-only packet
    assert buf.pop() == (0x56, b"\x00\x02") and len(buf) == 2
    buf.feed(b"S")
    assert buf.pop_all() == [(0x53, b"")] and len(buf) == 0
    bad = codec.PacketBuffer()
    bad.feed(b"\x00\x09Z")  # an unknown type is refused as soon as the header is whole
    with pytest.raises(codec.UnknownPacketType):
        bad.pop()


def test_reader_blocking_read_and_messages():
    a, b = _pair()
    try:
        r = codec.PacketReader(a, chunk=2)  # tiny reads: the packet is put together across recv calls
        b.sendall(codec.pack_version_reply((200, 300, 70000, 2**32 - 1)))
        assert r.read(None) == (ord("v"), struct.pack(">IIII", 200, 300, 70000, 2**32 - 1))
        assert a.gettimeout() is None  # a blocking read leaves the socket blocking
        _exact(codec.PacketTimeout, "no complete RTDE packet within 0.020 s (0 bytes pending)", r.read, 0.02)
        r2 = codec.PacketReader(a)
        b.sendall(b"\x00\x03S\x00\x03P")
        assert r2.read(1.0) == (0x53, b"")
        assert r2.read(0.0) == (0x50, b"")  # a whole packet already read comes back even with no time left
        b.sendall(b"\x00\x05V")
        with pytest.raises(codec.PacketTimeout, match=r"\(3 bytes pending\)$"):
            r.read(0.02)
        b.close()
        _exact(codec.TruncatedPacket, "connection closed inside a packet (3 bytes pending)", r.read, 1.0)
    finally:
        a.close()
    a2, b2 = _pair()
    b2.close()
    _exact(codec.ConnectionClosed, "connection closed by peer", codec.PacketReader(a2).read, None)
    a2.close()


def test_scalar_messages_past_127_and_lengths():
    assert codec.pack_protocol_request(0x1234) == b"\x00\x05V\x12\x34"
    assert codec.unpack_protocol_request(b"\xff\xfe") == 0xFFFE
    _exact(codec.MalformedPacket, "'V' request: payload must be 2 bytes, got 3", codec.unpack_protocol_request, b"\0\0\0")
    assert codec.unpack_success("'S' reply", b"\x01") is True
    assert codec.unpack_success("'S' reply", b"\xff") is True
    assert codec.unpack_success("'S' reply", b"\x00") is False
    _exact(codec.MalformedPacket, "'S' reply: payload must be 1 bytes, got 0", codec.unpack_success, "'S' reply", b"")
    _exact(codec.MalformedPacket, "'S' reply: payload must be 1 bytes, got 2", codec.unpack_success, "'S' reply",
           b"\x01\x01")
    big = (200, 65536, 2**31 + 1, 2**32 - 1)
    b = codec.pack_version_reply(big)
    assert b == b"\x00\x13v" + bytes.fromhex("000000c8" "00010000" "80000001" "ffffffff")
    assert codec.unpack_version_reply(b[3:]) == big
    _exact(codec.MalformedPacket, "'v' reply: payload must be 16 bytes, got 17", codec.unpack_version_reply, b"\0" * 17)
    for bad in ((5, 11, 2), (5, 11, 2, 0, 1)):
        _exact(ValueError, f"controller_version must have 4 parts (major, minor, bugfix, build), got {bad!r}",
               codec.pack_version_reply, bad)


def test_text_messages_lengths_levels_and_truncation():
    long_m, long_s = "m" * 300, "s" * 256
    b = codec.pack_text_message(codec.TextMessage(long_m, long_s, codec.MessageLevel.EXCEPTION))
    assert b[3] == 255 and b[3 + 1 + 255] == 255 and b[-1] == 0 and len(b) == 3 + 1 + 255 + 1 + 255 + 1
    assert codec.unpack_text_message(b[3:]) == codec.TextMessage("m" * 255, "s" * 255, 0)
    # exactly 255 fits whole; a 200-byte message (length byte past 127) round-trips
    for n in (128, 200, 255):
        m = codec.TextMessage("x" * n, "src", 3)
        assert codec.unpack_text_message(codec.pack_text_message(m)[3:]) == m
    # the default level is INFO, the default source empty
    assert codec.pack_text_message(codec.TextMessage("ok")) == b"\x00\x08M\x02ok\x00\x03"
    # v1: the level byte, then the whole message (no length byte, no 255 cut)
    v1 = codec.pack_text_message(codec.TextMessage(long_m, "ignored", 200), protocol=1)
    assert v1[:4] == struct.pack(">HB", 3 + 1 + 300, ord("M")) + b"\xc8"
    assert codec.unpack_text_message(v1[3:], protocol=1) == codec.TextMessage(long_m, "", 200)
    assert codec.unpack_text_message(b"\x02", protocol=1) == codec.TextMessage("", "", 2)
    # non-UTF-8 bytes are replaced, not raised
    assert codec.unpack_text_message(b"\x01\xff\x00\x01", protocol=2).message == "\ufffd"
    assert codec.unpack_text_message(b"\x01\xff", protocol=1).message == "\ufffd"


@pytest.mark.parametrize("payload, msg", [
    (b"", "'M' (v2): empty payload"),
    (b"\x02h", "'M' (v2): message length 2 overruns the 2-byte payload"),
    (b"\x02hi", "'M' (v2): message length 2 overruns the 3-byte payload"),  # truncated before the source length
    (b"\x02hi\x00", "'M' (v2): source length 0 does not fit the 4-byte payload"),  # truncated before the level
    (b"\x02hi\x02a\x03", "'M' (v2): source length 2 does not fit the 6-byte payload"),
    (b"\x02hi\x00\x03\x00", "'M' (v2): source length 0 does not fit the 6-byte payload"),  # a byte too many
    (b"\xc8" + b"x" * 10, "'M' (v2): message length 200 overruns the 11-byte payload"),
])
def test_truncated_text_messages_are_malformed_not_index_errors(payload, msg):
    _exact(codec.MalformedPacket, msg, codec.unpack_text_message, payload)


def test_truncated_text_message_every_prefix_is_malformed():
    whole = codec.pack_text_message(codec.TextMessage("hello", "src", 1))[3:]
    assert codec.unpack_text_message(whole) == codec.TextMessage("hello", "src", 1)
    for n in range(len(whole)):
        with pytest.raises(codec.MalformedPacket):
            codec.unpack_text_message(whole[:n])
    _exact(codec.MalformedPacket, "'M' (v1): empty payload, expected a level byte", codec.unpack_text_message, b"",
           protocol=1)


def test_split_csv():
    assert codec.split_csv(" a , b,,c, ") == ["a", "b", "c"]
    assert codec.split_csv(b"a,b") == ["a", "b"] and codec.split_csv(b"") == []
    with pytest.raises(codec.MalformedPacket, match=r"^field list is not ASCII text: 'ascii' codec can't decode"):
        codec.split_csv(b"a,\xe9")


def test_signed_and_unsigned_fields_past_127_golden():
    r = Recipe(200, ("i", "u", "b", "v", "w", "l"), ("INT32", "UINT32", "UINT8", "VECTOR6INT32", "VECTOR6UINT32",
                                                    "UINT64"))
    vals = {"i": -2, "u": 2**32 - 2, "b": 200, "v": (-1, 2**31 - 1, -2**31, 128, -129, 0),
            "w": (2**32 - 1, 128, 255, 256, 0, 2**31), "l": 2**64 - 1}
    b = r.pack(vals)
    expect = (b"\xc8" + bytes.fromhex("fffffffe" "fffffffe" "c8")
              + bytes.fromhex("ffffffff" "7fffffff" "80000000" "00000080" "ffffff7f" "00000000")
              + bytes.fromhex("ffffffff" "00000080" "000000ff" "00000100" "00000000" "80000000")
              + bytes.fromhex("ffffffffffffffff"))
    assert b == struct.pack(">HB", 3 + len(expect), 0x55) + expect
    assert r.size == len(expect) == 1 + 4 + 4 + 1 + 24 + 24 + 8
    assert r.unpack(expect) == vals
    assert codec.data_recipe_id(expect) == 200
    _exact(codec.MalformedPacket, "'U': empty payload, expected a recipe id", codec.data_recipe_id, b"")
    # the signed/unsigned ranges are the wire's: one past either end does not fit
    for name, v in (("i", 2**31), ("i", -2**31 - 1), ("u", -1), ("u", 2**32), ("b", 256), ("b", -1), ("l", -1)):
        with pytest.raises(ValueError, match="^data package values do not fit recipe 200: "):
            r.pack({**vals, name: v})
    r.pack({**vals, "i": -2**31, "u": 0, "b": 0, "l": 0})


def test_recipe_checks_exact():
    _exact(codec.RecipeError, "recipe has 2 names but 1 types", Recipe, 1, ("a", "b"), ("DOUBLE",))
    for rid in (-1, 256):
        _exact(codec.RecipeError, f"recipe id must fit a uint8, got {rid}", Recipe, rid, ("a",), ("DOUBLE",))
    assert Recipe(0, ("a",), ("DOUBLE",)).recipe_id == 0 and Recipe(255, ("a",), ("DOUBLE",)).pack([1.0])[3] == 255
    e = _exact(codec.RecipeError, "recipe refused: b=NOT_FOUND, c=IN_USE, d=FLOAT", Recipe, 1, ("a", "b", "c", "d"),
               ("DOUBLE", "NOT_FOUND", "IN_USE", "FLOAT"))
    assert e.not_found == ("b",) and e.in_use == ("c",)
    r = Recipe(4, ("q", "t"), ("VECTOR6D", "DOUBLE"))
    _exact(ValueError, "data package lacks value(s) for ['q', 't']", r.pack, {})
    _exact(ValueError, "data package lacks value(s) for ['t']", r.pack, {"q": (0.0,) * 6})
    _exact(ValueError, "data package needs 2 values, got 1", r.pack, [(0.0,) * 6])
    _exact(ValueError, "data package needs 2 values, got 3", r.pack, [(0.0,) * 6, 1.0, 2.0])
    _exact(ValueError, "q (VECTOR6D) needs 6 items, got 7", r.pack, [(0.0,) * 7, 1.0])
    assert r.pack({"t": 2.0, "q": (1.0,) * 6, "extra": 3}) == r.pack([(1.0,) * 6, 2.0])  # by name, extras ignored
    _exact(codec.MalformedPacket, "'U' for recipe 4: payload must be 57 bytes, got 56", r.unpack, b"\x04" + b"\0" * 55)
    _exact(codec.MalformedPacket, "'U': recipe id 5 where 4 was expected", r.unpack, b"\x05" + b"\0" * 56)
    v1 = Recipe(7, ("t", "q"), ("DOUBLE", "VECTOR3D"), with_id=False)
    assert v1.size == 32 and v1.unpack(struct.pack(">4d", 1.5, 1, 2, 3)) == {"t": 1.5, "q": (1.0, 2.0, 3.0)}


def test_setup_messages_golden_and_errors():
    b = codec.pack_setup_outputs_request(["a", "b"], 500)
    assert b == b"\x00\x0eO" + bytes.fromhex("407f400000000000") + b"a,b"
    assert codec.unpack_setup_outputs_request(b[3:]) == (500.0, ["a", "b"])
    assert codec.unpack_setup_outputs_request(bytes.fromhex("407f400000000000")) == (500.0, [])
    _exact(codec.MalformedPacket, "'O' (v2): payload of 7 bytes lacks the 8-byte frequency",
           codec.unpack_setup_outputs_request, b"\0" * 7)
    assert codec.unpack_setup_outputs_request(b"x,y", protocol=codec.PROTOCOL_V1) == (None, ["x", "y"])
    reply = codec.pack_setup_reply(PacketType.SETUP_INPUTS, 200, ["INT32", "UINT8"])
    assert reply == b"\x00\x0fI\xc8INT32,UINT8"
    assert codec.unpack_setup_reply(reply[3:]) == (200, ["INT32", "UINT8"])
    _exact(codec.MalformedPacket, "setup reply: empty payload, expected a recipe id", codec.unpack_setup_reply, b"")
    assert codec.unpack_setup_reply(b"", with_id=False) == (None, [])
    assert codec.pack_setup_inputs_request(["x", "y"]) == b"\x00\x06Ix,y"
    assert codec.unpack_setup_inputs_request(b"x,y") == ["x", "y"]


def test_recipe_from_reply_every_outcome():
    r = codec.recipe_from_reply(["a", "b"], 200, ["DOUBLE", "UINT8"], "outputs")
    assert (r.recipe_id, r.names, r.types, r.with_id) == (200, ("a", "b"), ("DOUBLE", "UINT8"), True)
    v1 = codec.recipe_from_reply(["a"], None, ["DOUBLE"], "outputs")
    assert (v1.recipe_id, v1.with_id) == (0, False)
    zero = codec.recipe_from_reply(["a"], 0, ["DOUBLE"], "outputs")  # id 0 with types is a recipe
    assert zero.recipe_id == 0 and zero.with_id
    _exact(codec.RecipeError, "inputs refused by the controller (recipe id 0, no types)", codec.recipe_from_reply,
           ["a"], 0, [], "inputs")
    _exact(codec.RecipeError, "inputs: asked for 2 fields, the reply typed 1: ['DOUBLE']", codec.recipe_from_reply,
           ["a", "b"], 1, ["DOUBLE"], "inputs")
    _exact(codec.RecipeError, "inputs: asked for 1 fields, the reply typed 0: []", codec.recipe_from_reply,
           ["a"], None, [], "inputs")
    e = _exact(codec.RecipeError, "outputs refused (NOT_FOUND: a, c)", codec.recipe_from_reply, ["a", "b", "c"], 1,
               ["NOT_FOUND", "DOUBLE", "NOT_FOUND"], "outputs")
    assert e.not_found == ("a", "c") and e.in_use == ()
    e = _exact(codec.RecipeError, "inputs refused (IN_USE: b)", codec.recipe_from_reply, ["a", "b"], 1,
               ["DOUBLE", "IN_USE"], "inputs")
    assert e.not_found == () and e.in_use == ("b",)
    e = _exact(codec.RecipeError, "inputs refused (NOT_FOUND: a; IN_USE: b)", codec.recipe_from_reply, ["a", "b"], 1,
               ["NOT_FOUND", "IN_USE"], "inputs")
    assert e.not_found == ("a",) and e.in_use == ("b",)


def test_types_table_is_the_rtde_guides():
    assert codec.TYPES == {"BOOL": ("?", 1), "UINT8": ("B", 1), "UINT32": ("I", 1), "UINT64": ("Q", 1),
                           "INT32": ("i", 1), "DOUBLE": ("d", 1), "VECTOR3D": ("d", 3), "VECTOR6D": ("d", 6),
                           "VECTOR6INT32": ("i", 6), "VECTOR6UINT32": ("I", 6)}
    r = Recipe(1, ("b",), ("BOOL",))
    assert r.pack([True]) == b"\x00\x05U\x01\x01" and r.pack([False]) == b"\x00\x05U\x01\x00"
    assert r.unpack(b"\x01\x01") == {"b": True}


def test_one_byte_payloads_are_enough():
    assert codec.data_recipe_id(b"\x05") == 5
    assert codec.unpack_setup_reply(b"\x07") == (7, [])
    _exact(codec.MalformedPacket, "'M' (v2): message length 0 overruns the 1-byte payload", codec.unpack_text_message,
           b"\x00")
    assert codec.unpack_text_message(b"\x00\x00\x01") == codec.TextMessage("", "", 1)


def test_unsigned_bytes_past_127_in_requests_and_messages():
    assert codec.pack_protocol_request(0xFFFE) == b"\x00\x05V\xff\xfe"  # uint16, not int16
    assert codec.pack_text_message(codec.TextMessage("a", "", 200)) == b"\x00\x07M\x01a\x00\xc8"  # uint8 level
    e = _exact(codec.RecipeError, "inputs refused (IN_USE: b, c)", codec.recipe_from_reply, ["a", "b", "c"], 1,
               ["DOUBLE", "IN_USE", "IN_USE"], "inputs")
    assert e.in_use == ("b", "c")
