"""SceneImu: the simulated IMU fixed to the scene's object, read as a twin.robot.interfaces.Imu.

    imu = scene.attach_imu(SimImu(SimImuConfig(seed=3)))  # a SceneImu: the scene feeds it from now on
    scene.step()                                          # (or scene.arm.step(duration))
    s = imu.read()                                        # the next delivered sample, or None
    got = list(imu.samples())                             # every sample delivered and not yet read

The controller reads the twin's IMU through this protocol only, as it reads the serial one (bridge.serial_imu).
What it may rely on:

- Delivery: the scene feeds the sensor (twin.sim.imu.SimImu) the object's motion every
  SceneConfig.imu_feed_steps physics steps (500 Hz at 1 kHz physics). A sample (poll time t_device - clock
  offset, arrival t_host = poll time + latency) is delivered at the physics step its t_host falls in: the
  first step whose time is >= t_host, exactly as with a feed every step (the feed interval, 2 ms, is below
  the latency). Until that step it cannot be read.
- Order: read() and samples() hand out each delivered sample once, in delivery order, which is t_host order
  (and seq order, modulo 2^16).
- Nothing delivered: read(timeout) returns None at once. Simulation time moves only when the scene steps, so
  waiting could never deliver anything: `timeout` (None or a number of seconds >= 0, as for the serial IMU)
  is checked and otherwise means "nothing delivered yet", never a wall-clock wait. Poll after each step.
- samples() yields the delivered, unread samples and ends when there are none left (it does not wait for
  more, unlike the serial reader's, which waits until close()).
- Queue: up to SimImuConfig.buffer unread samples are kept (4096, 41 s at 100 Hz); beyond that the oldest
  are dropped and counted in `overflowed`.
- close(): the scene stops feeding it and unread samples are discarded (the sensor is closed); from then on
  read() raises twin.robot.interfaces.ImuClosed (an ImuError, as the serial IMU's) and samples() ends at once.
  Closing twice is harmless.
  Attaching another IMU to the scene stops this one's feed too. Closing the scene ends the feed; what was
  delivered stays readable.
"""
from __future__ import annotations

import math
from typing import Callable, Iterator

import numpy as np

from twin.robot.interfaces import ImuClosed, ImuSample
from twin.sim.imu import SimImu


class SceneImu:
    """A SimImu fed by a Scene's physics steps; implements twin.robot.interfaces.Imu (see the module docstring).

    Built by Scene.attach_imu, which passes the object's frames and its state query."""

    def __init__(self, sensor: SimImu, *, feed_steps: int, com_body, r_body_inertial,
                 state: Callable[[], tuple]):
        """sensor: the SimImu (its mount_position is in the object's body frame); feed_steps: physics steps per
        feed; com_body / r_body_inertial: the object's centre of mass (body frame) and the body-from-inertial
        rotation (PyBullet's base frame is the centre-of-mass principal frame); state(): the scene's state
        query, (com, R_wi rows, v, omega) in plain floats."""
        if not (isinstance(feed_steps, int) and feed_steps >= 1):
            raise ValueError(f"feed_steps must be an integer >= 1, got {feed_steps!r}")
        self.sensor = sensor
        self.feed_steps = feed_steps
        self._state = state
        r_ib = np.asarray(r_body_inertial, dtype=float).T  # inertial-from-body
        self._m_ib = r_ib.tolist()  # R_wb = R_wi @ r_ib
        # the sensor point minus the centre of mass, in the inertial frame
        self._arm_i = (r_ib @ (np.asarray(sensor.config.mount_position, dtype=float)
                               - np.asarray(com_body, dtype=float))).tolist()
        self._prev_v: tuple | None = None  # (time, sensor-point velocity) of the last feed
        self._next_feed = 0  # the scene's step count at which the next feed is due
        self._closed = False

    # ---- twin.robot.interfaces.Imu -------------------------------------------------------------------------
    def read(self, timeout: float | None = None) -> ImuSample | None:
        """The oldest delivered, unread sample; None if there is none (never waits: see the module docstring).
        ImuClosed after close()."""
        if timeout is not None and not (isinstance(timeout, (int, float)) and not isinstance(timeout, bool)
                                        and math.isfinite(timeout) and timeout >= 0):
            raise ValueError(f"timeout must be None or a non-negative number of seconds, got {timeout!r}")
        if self._closed:
            raise ImuClosed("SceneImu is closed")
        return self.sensor.read()

    def samples(self) -> Iterator[ImuSample]:
        """The delivered, unread samples, oldest first; ends when none are left, or once closed."""
        while not self._closed:
            s = self.sensor.read()
            if s is None:
                return
            yield s

    def close(self) -> None:
        """Stop the feed and discard unread samples (closes the sensor)."""
        if not self._closed:
            self._closed = True
            self.sensor.close()

    # ---- state ---------------------------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def overflowed(self) -> int:
        """Delivered samples dropped unread because the queue was full."""
        return self.sensor.overflowed

    # ---- the scene's side (twin.sim.scene calls these) ---------------------------------------------------------
    def _start(self, steps: int, t: float) -> None:
        """Attached at the scene's step count `steps`, time t: feed now, then every feed_steps steps."""
        self._prev_v = None
        self._next_feed = steps + self.feed_steps
        self._feed(t)

    def _restart_motion(self) -> None:
        """The object was placed (not moved by physics): the next feed has no velocity to difference."""
        self._prev_v = None

    def _on_step(self, steps: int, t: float) -> None:
        """After physics step number `steps` (time t): feed the sensor if due, else deliver what has come due."""
        if self._closed:
            return
        if steps >= self._next_feed:
            self._next_feed = steps + self.feed_steps
            self._feed(t)
        else:
            sensor = self.sensor
            if sensor.next_delivery_time <= t + 1e-9 * max(1.0, t):
                sensor.deliver(t)

    def _feed(self, t: float) -> None:
        """The object's state now to the sensor: R_world_body, omega and the sensor point's mean acceleration
        since the last feed (differenced velocity; zero at the first feed), in plain floats (numpy is slow on
        3-vectors)."""
        com, (r0, r1, r2), v, w = self._state()
        (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = self._m_ib  # R_wb = R_wi @ m (unrolled)
        rows = [[r[0] * m00 + r[1] * m10 + r[2] * m20, r[0] * m01 + r[1] * m11 + r[2] * m21,
                 r[0] * m02 + r[1] * m12 + r[2] * m22] for r in (r0, r1, r2)]
        ax, ay, az = self._arm_i
        dx = r0[0] * ax + r0[1] * ay + r0[2] * az  # sensor point minus COM, world
        dy = r1[0] * ax + r1[1] * ay + r1[2] * az
        dz = r2[0] * ax + r2[1] * ay + r2[2] * az
        vs = (v[0] + w[1] * dz - w[2] * dy, v[1] + w[2] * dx - w[0] * dz, v[2] + w[0] * dy - w[1] * dx)
        prev = self._prev_v
        if prev is None or t <= prev[0]:
            acc = (0.0, 0.0, 0.0)
        else:  # mean acceleration of the sensor point since the last feed
            h = t - prev[0]
            pv = prev[1]
            acc = ((vs[0] - pv[0]) / h, (vs[1] - pv[1]) / h, (vs[2] - pv[2]) / h)
        self._prev_v = (t, vs)
        self.sensor.update_rows(t, rows, w, acc)


__all__ = ["SceneImu"]
