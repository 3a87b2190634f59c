"""bridge.rtde.rtde_server alone (no emulator, no arm): recipes per session, output packing at each recipe's rate,
inputs and their owners, the field table, the non-blocking send queue; and one server over loopback TCP read by
the project's client."""
import socket
import time

import pytest

from bridge.rtde import codec
from bridge.rtde.client import RtdeClient
from bridge.rtde.codec import PacketType
from bridge.rtde.dashboard import TcpListener
from bridge.rtde.rtde_server import SEND_BUFFER_LIMIT, RtdeFields, RtdeServer, RtdeSession, zero_value
from rtde_fixtures import loopback_host

VERSION = (5, 11, 0, 0)


@pytest.fixture
def server():
    return RtdeServer(500.0, VERSION, RtdeFields())


class Peer:
    """One client connection to `server`, over a socketpair, driven packet by packet through handle()."""

    def __init__(self, server: RtdeServer, protocol: int = codec.PROTOCOL_V2):
        self.server = server
        self.sock, theirs = socket.socketpair()
        self.session = RtdeSession(theirs, peer=("test", id(self)))
        server.sessions.add(self.session)
        self.reader = codec.PacketReader(self.sock)
        if protocol == codec.PROTOCOL_V2:
            assert self.request(codec.pack_protocol_request(2)) == (PacketType.REQUEST_PROTOCOL_VERSION, b"\x01")

    def request(self, packet: bytes):
        ptype, payload = codec.decode_packet(packet)
        self.server.handle(self.session, ptype, payload)
        return self.reader.read(1.0)

    def setup_outputs(self, names, frequency):
        v2 = self.session.protocol == codec.PROTOCOL_V2
        t, payload = self.request(codec.pack_setup_outputs_request(names, frequency, self.session.protocol))
        assert t == PacketType.SETUP_OUTPUTS
        rid, types = codec.unpack_setup_reply(payload, with_id=v2)
        return rid, types

    def setup_inputs(self, names):
        t, payload = self.request(codec.pack_setup_inputs_request(names))
        assert t == PacketType.SETUP_INPUTS
        return codec.unpack_setup_reply(payload)

    def start(self):
        assert self.request(codec.pack_empty_request(PacketType.START)) == (PacketType.START, b"\x01")

    def close(self):
        self.sock.close()
        self.session.sock.close()


def test_output_recipe_is_packed_from_the_current_outputs_at_its_divisor(server):
    p = Peer(server)
    names = ["timestamp", "actual_q", "robot_mode", "output_int_register_24", "output_bit_register_64"]
    rid, types = p.setup_outputs(names, 125.0)
    assert rid == 1 and types == ["DOUBLE", "VECTOR6D", "INT32", "INT32", "BOOL"]
    rid2, _ = p.setup_outputs(["timestamp"], 500.0)
    assert rid2 == 2  # ids count per connection from 1
    assert server.packets(4) == []  # not started: nothing published
    p.start()
    out = server.rtde_fields.outputs
    q = (0.1, -1.5, 1.4, -1.2, -1.6, 0.3)
    out.update(timestamp=12.5, actual_q=q, robot_mode=7, output_int_register_24=-3, output_bit_register_64=True)
    recipe = codec.Recipe(rid, tuple(names), tuple(types))
    by_tick = {k: server.packets(k) for k in range(1, 9)}
    # 125 Hz of a 500 Hz controller: every 4th period; the 500 Hz recipe every period
    assert [len(by_tick[k]) for k in range(1, 9)] == [1, 1, 1, 2, 1, 1, 1, 2]
    sess, pkt = by_tick[4][0]
    assert sess is p.session
    ptype, payload = codec.decode_packet(pkt)
    assert ptype == PacketType.DATA_PACKAGE
    assert recipe.unpack(payload) == {"timestamp": 12.5, "actual_q": q, "robot_mode": 7,
                                      "output_int_register_24": -3, "output_bit_register_64": True}
    assert codec.Recipe(2, ("timestamp",), ("DOUBLE",)).unpack(codec.decode_packet(by_tick[4][1][1])[1]) == {
        "timestamp": 12.5}
    # pause: nothing more for this session
    assert p.request(codec.pack_empty_request(PacketType.PAUSE)) == (PacketType.PAUSE, b"\x01")
    assert server.packets(4) == []
    p.close()


def test_protocol_v1_output_has_no_recipe_id_and_a_new_setup_replaces_the_old(server):
    p = Peer(server, protocol=codec.PROTOCOL_V1)
    assert p.setup_outputs(["actual_q"], 500.0) == (None, ["VECTOR6D"])
    assert p.setup_outputs(["timestamp", "runtime_state"], 500.0) == (None, ["DOUBLE", "UINT32"])
    p.start()
    server.rtde_fields.outputs.update(timestamp=3.0, runtime_state=2)
    [(_, pkt)] = server.packets(1)
    payload = codec.decode_packet(pkt)[1]
    v1 = codec.Recipe(0, ("timestamp", "runtime_state"), ("DOUBLE", "UINT32"), with_id=False)
    assert v1.unpack(payload) == {"timestamp": 3.0, "runtime_state": 2}
    p.close()


def test_output_setup_refusals(server):
    p = Peer(server)
    assert p.setup_outputs(["timestamp"], 501.0) == (0, [])  # faster than the controller
    assert p.setup_outputs([], 125.0) == (0, [])
    rid, types = p.setup_outputs(["timestamp", "no_such_field"], 125.0)
    assert rid == 0 and types == ["DOUBLE", "NOT_FOUND"]
    assert not p.session.outputs
    assert p.request(codec.pack_empty_request(PacketType.START)) == (PacketType.START, b"\x00")  # no recipe
    assert p.request(codec.pack_version_request())[1] == codec.pack_version_reply(VERSION)[3:]
    p.close()


def test_inputs_belong_to_one_session_and_packages_mark_them_updated(server):
    a, b = Peer(server), Peer(server)
    rid, types = a.setup_inputs(["input_int_register_24", "input_double_register_24"])
    assert rid == 1 and types == ["INT32", "DOUBLE"]
    assert b.setup_inputs(["input_double_register_24"]) == (0, ["IN_USE"])
    assert b.setup_inputs(["input_int_register_25"]) == (1, ["INT32"])  # another field is free
    recipe = codec.Recipe(1, ("input_int_register_24", "input_double_register_24"), ("INT32", "DOUBLE"))
    f = server.rtde_fields
    assert f.take_updated() == frozenset()
    ptype, payload = codec.decode_packet(recipe.pack([7, 0.5]))
    server.handle(a.session, ptype, payload)
    assert f.inputs["input_int_register_24"] == 7 and f.inputs["input_double_register_24"] == 0.5
    server.handle(a.session, ptype, payload)  # the same values again: still an update
    assert f.take_updated() == {"input_int_register_24", "input_double_register_24"}
    assert f.take_updated() == frozenset()  # taken once per period
    # a package for an unknown recipe, or of the wrong size, is answered with a message and changes nothing
    server.handle(a.session, PacketType.DATA_PACKAGE, b"\x09\x00")
    t, msg = a.reader.read(1.0)
    assert t == PacketType.TEXT_MESSAGE and "unknown input recipe 9" in codec.unpack_text_message(msg).message
    server.handle(a.session, PacketType.DATA_PACKAGE, b"\x01\x00")
    assert "bad data package" in codec.unpack_text_message(a.reader.read(1.0)[1]).message
    assert f.take_updated() == frozenset() and f.inputs["input_int_register_24"] == 7
    a.close()
    b.close()


def test_field_table_defaults_echo_and_validation():
    f = RtdeFields({"speed_scaling": 1.0})
    assert f.outputs["speed_scaling"] == 1.0 and f.outputs["actual_q"] == (0.0,) * 6
    assert f.inputs["speed_slider_fraction"] == 1.0 and f.inputs["input_bit_register_64"] is False
    assert zero_value("VECTOR6INT32") == (0,) * 6 and zero_value("UINT64") == 0
    f.write_inputs({"input_int_register_24": 5})
    f.echo_inputs()  # an RTDE client may read back the registers it writes
    assert f.outputs["input_int_register_24"] == 5
    with pytest.raises(ValueError, match="not RTDE inputs"):
        f.write_inputs({"actual_q": (0.0,) * 6})
    with pytest.raises(ValueError, match="not an RTDE output"):
        f.write_output("input_doubles", 1.0)
    with pytest.raises(ValueError, match="not an RTDE output"):
        RtdeFields({"no_such_output": 1})


def test_a_client_that_stops_reading_is_dropped_without_blocking():
    mine, theirs = socket.socketpair()
    s = RtdeSession(theirs, peer="test")
    chunk = b"\x00" * 65536
    sent = 0
    while s.send(chunk):  # never blocks: what the socket does not take is queued
        sent += len(chunk)
        assert sent < 4 * SEND_BUFFER_LIMIT
    assert s.closed and s.pending > SEND_BUFFER_LIMIT
    assert not s.send(b"x")
    mine.close()
    theirs.close()


def test_server_over_loopback_tcp_with_the_project_client():
    server = RtdeServer(125.0, (3, 15, 0, 0), RtdeFields())
    host = loopback_host()
    lst = TcpListener(host, 0, server.serve, "rtde")
    try:
        with RtdeClient(host, lst.port, timeout=2.0) as c:
            assert c.controller_version == (3, 15, 0, 0)
            inp = c.send_input_setup(["input_int_register_30"])
            c.send_output_setup(["timestamp", "input_int_register_30"], 125.0)
            c.start()
            c.send(inp, [41])
            deadline = time.monotonic() + 3.0
            while server.rtde_fields.inputs["input_int_register_30"] != 41:
                assert time.monotonic() < deadline, "the input never arrived"
                time.sleep(0.01)
            assert server.session_count == 1
            server.rtde_fields.outputs["timestamp"] = 1.25
            server.rtde_fields.echo_inputs()
            for s, pkt in server.packets(1):
                assert s.send(pkt)
            p = c.receive(timeout=2.0)
            assert p["timestamp"] == 1.25 and p["input_int_register_30"] == 41
        server.stop()
    finally:
        lst.close()
    assert server.session_count == 0 and not server.input_owner  # the connection's fields are free again
