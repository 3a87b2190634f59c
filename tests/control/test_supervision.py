"""The controller's supervision windows: the tilt / rocking-angle fall check is off while a relocation runs and
for `after_move` after it (the fused orientation is off by the apex's acceleration then), on otherwise."""
from __future__ import annotations

import numpy as np

from twin.control.controller import RockWalkController
from twin.control.relocation import Relocation
from twin.robot.clock import SimClock


class _Idle:
    """A robot and an IMU that are never used: only the controller's bookkeeping is exercised."""

    def __init__(self):
        self.clock = SimClock()

    def read(self, timeout=None):
        return None


def _move(t_start: float, duration: float) -> Relocation:
    z = np.zeros(3)
    return Relocation(index=1, t_zero=t_start, t_start=t_start, duration=duration, angle=0.1, delta=0.1, turn=0.0,
                      amplitude=0.2, path="arc", pivot=np.zeros(2), apex0=z, rod0=np.array([0, 0, 1.0]), force0=z,
                      hole0=z, push_mass=0.0, clearance=0.0, tool_rot0=np.eye(3), tool_yaw=0.0)


def test_a_running_or_recent_relocation_masks_the_fall_check_window():
    idle = _Idle()
    c = RockWalkController(idle, idle)
    after = c.config.supervisor.after_move
    c.move = _move(10.0, 0.6)
    end = 10.6 + c.lag
    # the window [now - after_move, now] overlaps the move: from its start (the old rule looked only at
    # now - after_move, which lies before the start for the move's first after_move seconds) to after_move past it
    for now in (10.0, 10.05, 10.0 + 0.9 * after, 10.3, end, end + 0.99 * after):
        assert c._moved_within(now - after, now), now
    for now in (9.99, end + 1.01 * after):
        assert not c._moved_within(now - after, now), now
    # the same once the move is over and only its times are kept
    c.move_start, c.move_end, c.move = 10.0, 10.6, None
    assert c._moved_within(end + 0.5 * after - after, end + 0.5 * after)
    assert not c._moved_within(end + 1.01 * after - after, end + 1.01 * after)
