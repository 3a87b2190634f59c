"""bridge.rtde.script_server alone: uploads on the script port framed by a pause or by the client closing, the size
limit, and the program / command-line distinction."""
import socket
import threading
import time

import pytest

from bridge.rtde.dashboard import TcpListener
from bridge.rtde.script_server import ScriptServer, is_program, is_stop_command
from rtde_fixtures import loopback_host

PROGRAM = "def rtde_control():\n  global reg_offset_int = 0\n  rtde_cmd()\nend\n"


class Uploads:
    def __init__(self):
        self.texts: list[str] = []
        self.cv = threading.Condition()

    def __call__(self, text: str) -> None:
        with self.cv:
            self.texts.append(text)
            self.cv.notify_all()

    def wait(self, n: int, timeout: float = 3.0) -> list[str]:
        with self.cv:
            assert self.cv.wait_for(lambda: len(self.texts) >= n, timeout), f"{len(self.texts)} of {n} uploads"
            return list(self.texts)


@pytest.fixture
def served():
    uploads = Uploads()
    server = ScriptServer(uploads)
    host = loopback_host()
    lst = TcpListener(host, 0, server.serve, "script")
    yield server, uploads, (host, lst.port)
    server.stop()
    lst.close()


def test_an_upload_ends_when_the_client_closes(served):
    server, uploads, addr = served
    with socket.create_connection(addr, timeout=2.0) as s:
        half = len(PROGRAM) // 2
        s.sendall(PROGRAM[:half].encode())
        time.sleep(0.02)  # two segments, well within the pause: one upload
        s.sendall(PROGRAM[half:].encode())
    assert uploads.wait(1) == [PROGRAM] and server.uploads == 1


def test_a_pause_ends_an_upload_on_an_open_connection(served):
    server, uploads, addr = served
    with socket.create_connection(addr, timeout=2.0) as s:
        s.sendall(PROGRAM.encode())
        assert uploads.wait(1) == [PROGRAM]  # taken after UPLOAD_PAUSE of silence, the socket still open
        s.sendall(b"stopj(2.0)\n")
        assert uploads.wait(2)[1] == "stopj(2.0)\n"
    time.sleep(0.3)
    assert server.uploads == 2  # nothing left over to pass on at close


def test_bad_bytes_are_replaced_not_fatal(served):
    _, uploads, addr = served
    with socket.create_connection(addr, timeout=2.0) as s:
        s.sendall(b"def p():\n  textmsg(\"\xff\")\nend\n")
    assert uploads.wait(1)[0] == 'def p():\n  textmsg("\ufffd")\nend\n'


def test_an_upload_over_the_limit_drops_the_client_and_passes_nothing():
    uploads = Uploads()
    server = ScriptServer(uploads, max_upload=1000)
    host = loopback_host()
    lst = TcpListener(host, 0, server.serve, "script")
    try:
        with socket.create_connection((host, lst.port), timeout=2.0) as s:
            s.sendall(b"#" * 5000)
            s.settimeout(3.0)
            try:
                assert s.recv(1) == b""  # the server closed the connection
            except ConnectionResetError:
                pass
        time.sleep(0.3)
        assert uploads.texts == [] and server.uploads == 0
    finally:
        server.stop()
        lst.close()
    with pytest.raises(ValueError, match="upload_pause"):
        ScriptServer(uploads, upload_pause=0.0)


def test_program_or_command_line():
    assert is_program(PROGRAM) and is_program("  def p():\nend") and is_program("# header\ndef p():\nend\n")
    assert not is_program("stopj(2.0)") and not is_program("textmsg(\"define\")")
    assert is_stop_command(" stopj(2.0)\n") and is_stop_command("stopl (1.0)")
    assert not is_stop_command("movej([0,0,0,0,0,0])") and not is_stop_command("x = stopj(1)")
