"""ur_rtde 1.6.5 (a real third-party client) against the emulator backed by the PyBullet arm.

The emulator runs in a child process: ur_rtde's pybind11 calls keep the GIL while they block, which would
starve an emulator thread in this process.
"""
import time

import numpy as np
import pytest

from bridge.rtde.client import RtdeClient
from rtde_fixtures import ChildEmulator
from twin.model import ur10

rtde_receive = pytest.importorskip("rtde_receive")
rtde_control = pytest.importorskip("rtde_control")


@pytest.fixture(scope="module")
def emu_e():
    with ChildEmulator(arm="pybullet", controller_version="5.11") as e:
        assert e.info["arm"] == "Ur10Arm" and e.info["frequency"] == 500
        yield e


@pytest.mark.parametrize("version,rate", [("5.11", 500.0), ("3.15", 125.0)])
def test_receive_interface_reads_the_arm(version, rate):
    with ChildEmulator(arm="pybullet", controller_version=version) as e:
        assert e.info["frequency"] == rate
        rr = rtde_receive.RTDEReceiveInterface(e.host)
        try:
            # ur_rtde's own decoding (its built-in type table) must give what our client decodes from the same
            # stream, package for package (matched by timestamp)
            # (stall window 1 s: this test checks decoding; a loaded 2-core machine can pause the child emulator
            # for tens of ms, and stall detection has its own tests in test_rtde_client.py)
            with RtdeClient(e.host, timeout=2.0, stall_periods=rate) as c:
                c.send_output_setup(["timestamp", "actual_q", "actual_TCP_pose"], rate)
                c.start()
                ours = {}
                matched = 0
                for _ in range(int(rate // 2)):
                    p = c.receive()
                    ours[round(p["timestamp"], 6)] = p
                    t_ur, q_ur = rr.getTimestamp(), rr.getActualQ()
                    if round(t_ur, 6) in ours:  # (ur_rtde's two getters may straddle a package: then skip)
                        if q_ur == list(ours[round(t_ur, 6)]["actual_q"]):
                            matched += 1
            assert matched > 0.5 * len(ours)
            st = e.call("state")
            assert np.allclose(rr.getActualQ(), st["actual_q"], atol=1e-3)  # the child's arm, a few periods apart
            assert rr.getRobotMode() == 7 and rr.getSafetyMode() == 1 and rr.getRuntimeState() == 1
            pose = rr.getActualTCPPose()
            assert np.allclose(ur10.pose_to_matrix(*pose), ur10.fk(rr.getActualQ()), atol=1e-3)
            # timestamps step by exactly one period
            t1 = rr.getTimestamp()
            time.sleep(0.1)
            dt = rr.getTimestamp() - t1
            assert dt == pytest.approx(round(dt * rate) / rate, abs=1e-9) and dt > 0
        finally:
            rr.disconnect()


def test_control_interface_moves_the_pybullet_arm(emu_e):
    rc = rtde_control.RTDEControlInterface(emu_e.host)
    rr = rtde_receive.RTDEReceiveInterface(emu_e.host)
    try:
        assert rc.isProgramRunning()
        q1 = [0.2, -1.4, 1.4, -1.5, -1.5, 0.1]
        assert rc.moveJ(q1, 1.05, 1.4)
        assert np.allclose(rr.getActualQ(), q1, atol=1e-3)
        assert np.allclose(emu_e.call("state")["actual_q"], q1, atol=1e-3)

        pose = rr.getActualTCPPose()
        target = list(pose)
        target[2] += 0.05
        assert rc.moveL(target, 0.25, 1.2)
        assert np.allclose(rr.getActualTCPPose()[:3], target[:3], atol=1e-3)

        # servoJ stream: 200 periods ramping the base joint, then servoStop
        q = rr.getActualQ()
        for i in range(200):
            t = rc.initPeriod()
            qq = list(q)
            qq[0] += 0.1 * (i + 1) / 200
            rc.servoJ(qq, 0.0, 0.0, 0.002, 0.1, 300)
            rc.waitPeriod(t)
        for i in range(200):  # hold the last target 0.4 s: the servo filter (lag 0.1 + 1/300 s) settles
            t = rc.initPeriod()
            rc.servoJ(qq, 0.0, 0.0, 0.002, 0.1, 300)
            rc.waitPeriod(t)
        assert rc.servoStop()
        time.sleep(0.1)
        assert rr.getActualQ()[0] == pytest.approx(q[0] + 0.1, abs=3e-3)

        # speedJ: 0.2 rad/s on the base for 0.5 s, then speedStop
        q = rr.getActualQ()
        rc.speedJ([0.2, 0, 0, 0, 0, 0], 2.0, 0.002)
        time.sleep(0.5)
        assert rc.speedStop(10.0)
        deadline = time.monotonic() + 2.0  # 0.2 rad/s at 10 rad/s^2 stops in 20 ms; poll (loaded machine)
        while not np.allclose(rr.getActualQd(), 0, atol=1e-2) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert np.allclose(rr.getActualQd(), 0, atol=1e-2)
        moved = rr.getActualQ()[0] - q[0]
        assert 0.05 < moved < 0.15  # 0.2 rad/s for ~0.5 s (+ the command latency)

        rc.stopScript()
        time.sleep(0.1)
        assert emu_e.call("state")["runtime_state"] == 1
        assert not rc.isProgramRunning()
    finally:
        rc.disconnect()
        rr.disconnect()


def test_receive_interface_sees_the_emulator_die_and_protective_stop():
    with ChildEmulator(arm="kinematic", controller_version="5.11") as e:
        rr = rtde_receive.RTDEReceiveInterface(e.host)
        try:
            e.call("protective_stop")
            time.sleep(0.05)
            assert rr.getSafetyMode() == 3 and rr.isProtectiveStopped()
            e.kill()
            time.sleep(0.2)
            assert not rr.isConnected()
        finally:
            rr.disconnect()


def test_set_watchdog_stops_the_program_when_ur_rtde_goes_silent():
    """ur_rtde's setWatchdog (command 35): its script calls rtde_set_watchdog("input_int_register_0", f, "stop").
    kickWatchdog() (a package carrying that register, value unchanged) keeps it alive; silence stops it.
    5 Hz (200 ms window) so a loaded machine's scheduling pauses are not mistaken for silence."""
    with ChildEmulator(arm="kinematic", controller_version="5.11") as e:
        rc = rtde_control.RTDEControlInterface(e.host)
        try:
            assert rc.setWatchdog(5.0)
            t_end = time.monotonic() + 1.0
            while time.monotonic() < t_end:
                assert rc.kickWatchdog()
                time.sleep(0.02)
            assert e.call("state")["runtime_state"] == 2 and rc.isProgramRunning()
            time.sleep(0.6)
            st = e.call("state")
            assert st["runtime_state"] == 1 and st["protocol"] is None
            assert not rc.isProgramRunning()
        finally:
            rc.disconnect()
