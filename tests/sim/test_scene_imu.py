"""twin.sim.scene_imu: the scene-fed simulated IMU as a twin.robot.interfaces.Imu (read order, the empty queue, the
step a sample is delivered at, the bounded queue, close)."""
from __future__ import annotations

import math
import time

import pytest

from twin.robot.interfaces import Imu, ImuClosed, ImuError
from twin.sim.imu import SimImu, SimImuConfig
from twin.sim.scene import Scene
from twin.sim.scene_config import SceneConfig
from twin.sim.scene_imu import SceneImu

HEE = 1.26


@pytest.fixture(scope="module")
def scene():
    with Scene(SceneConfig(holder="pivot")) as s:
        yield s


def _rest(s: Scene) -> None:
    s.reset_rest([0.0, 0.0, HEE + s.rim_floor_offset], math.radians(10), 0.0)


def test_attach_imu_returns_an_imu_that_reads_in_delivery_order(scene):
    _rest(scene)
    imu = scene.attach_imu(SimImu(SimImuConfig(seed=1)))
    assert isinstance(imu, SceneImu) and isinstance(imu, Imu) and scene.imu is imu
    assert imu.read() is None  # attached at rest: nothing delivered before the first poll's latency
    scene.step_for(0.3)
    got = []
    while (s := imu.read()) is not None:
        got.append(s)
    assert 29 <= len(got) <= 31  # 100 Hz for 0.3 s
    assert [s.seq for s in got] == list(range(got[0].seq, got[0].seq + len(got)))
    assert all(a.t_host < b.t_host for a, b in zip(got, got[1:]))
    assert all(s.t_host <= scene.time + 1e-9 for s in got)
    # each sample once: the queue is empty now, and read() says so at once whatever the timeout
    assert imu.read() is None and list(imu.samples()) == []
    t0 = time.monotonic()
    assert imu.read(timeout=30.0) is None
    assert time.monotonic() - t0 < 5.0  # simulation time: a timeout is "nothing delivered yet", not a wait
    for bad in (-1.0, math.nan, math.inf, "1", True):
        with pytest.raises(ValueError, match="timeout"):
            imu.read(timeout=bad)
    scene.step_for(0.1)
    more = list(imu.samples())  # samples() yields what is delivered and ends
    assert 9 <= len(more) <= 11 and more[0].seq == (got[-1].seq + 1) % (1 << 16)


@pytest.mark.parametrize("feed_rate", [500.0, 1000.0])
def test_a_sample_is_delivered_at_the_step_its_t_host_falls_in(feed_rate):
    """Read after every physics step: each sample first appears at the first step whose time is >= its t_host,
    whether the sensor is fed every step or every second step."""
    cfg = SimImuConfig(seed=2, sample_age_max=0.0)
    with Scene(SceneConfig(holder="pivot", imu_feed_rate=feed_rate)) as s:
        _rest(s)
        imu = s.attach_imu(SimImu(cfg))
        n, before = 0, s.time
        for _ in range(400):
            s.step()
            for smp in imu.samples():
                assert before + 1e-9 < smp.t_host <= s.time + 1e-9, (before, smp.t_host, s.time)
                n += 1
            before = s.time
        assert n >= 39


def test_the_queue_keeps_the_newest_samples_and_counts_the_dropped(scene):
    _rest(scene)
    imu = scene.attach_imu(SimImu(SimImuConfig(seed=3, buffer=5)))
    scene.step_for(0.2)  # ~20 samples delivered, none read
    got = list(imu.samples())
    assert len(got) == 5 and imu.overflowed == 20 - 5  # polls at 0, 10, ..., 190 ms delivered by 0.2 s
    assert [s.seq for s in got] == list(range(got[0].seq, got[0].seq + 5))
    assert got[-1].t_host > scene.time - 0.011  # the newest kept


def test_closed_imu_is_no_longer_fed_and_raises_imu_closed(scene):
    """After close() nothing more is delivered or handed out: read() raises ImuClosed (an ImuError, as the serial
    IMU's), samples() ends at once, and the scene steps on without feeding the sensor."""
    _rest(scene)
    sensor = SimImu(SimImuConfig(seed=4))
    imu = scene.attach_imu(sensor)
    scene.step_for(0.1)
    assert not imu.closed and sensor.emitted >= 10
    imu.close()  # 10 samples delivered and unread: discarded
    assert imu.closed and list(imu.samples()) == []
    with pytest.raises(ImuClosed):
        imu.read()
    assert issubclass(ImuClosed, ImuError)
    emitted = sensor.emitted
    scene.step_for(0.1)  # the scene steps on without feeding it
    assert sensor.emitted == emitted and list(imu.samples()) == []
    with pytest.raises(ImuClosed):
        imu.read(timeout=0.0)
    imu.close()  # twice: harmless


def test_attaching_another_imu_stops_the_first_ones_feed(scene):
    _rest(scene)
    first = scene.attach_imu(SimImu(SimImuConfig(seed=5)))
    scene.step_for(0.1)
    kept = list(first.samples())
    assert len(kept) >= 9
    second = scene.attach_imu(SimImu(SimImuConfig(seed=6)))
    scene.step_for(0.1)
    assert first.read() is None and len(list(second.samples())) >= 9
    with pytest.raises(TypeError, match="SimImu"):
        scene.attach_imu(second)
