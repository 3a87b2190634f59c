"""A loopback address of 127.0.0.0/8 on which the emulator's three ports (RTDE 30004, dashboard 29999, script
30003) are free: the benchmarks start their own emulator there, away from anything else running."""
from __future__ import annotations

import socket

UR_PORTS = (30004, 29999, 30003)


def free_host(subnet: int) -> str:
    """127.0.<subnet>.n, the first n in 2..249 whose UR ports all bind."""
    for n in range(2, 250):
        host = f"127.0.{subnet}.{n}"
        ok = True
        for port in UR_PORTS:
            s = socket.socket()
            try:
                s.bind((host, port))
            except OSError:
                ok = False
            finally:
                s.close()
        if ok:
            return host
    raise RuntimeError("no free loopback address")
