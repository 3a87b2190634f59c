"""The operator's hand in the twin: holds the object still where it stands, then lets go.

On the bench a person holds the object with the contact X on the floor at the commanded rocking angle and the
apex in the cage, and releases it; the controller sees the release in the IMU and takes over. In the twin the
hand is a fixed constraint between the object and the world at the object's pose when `hold()` is called
(at rest: a hand cannot hold a moving object still without a jolt), removed by `release()`. While held, the
object rests on the floor and against the cage as in `Scene.reset_rest`; the constraint carries what the floor
and the cage do not.
"""
from __future__ import annotations

import pybullet as p


class Hand:
    def __init__(self, scene):
        self.scene = scene
        self.constraint: int | None = None
        self.released_at: float | None = None

    @property
    def holding(self) -> bool:
        return self.constraint is not None

    def hold(self, max_force: float = 500.0) -> None:
        """Hold the object at its current pose (call right after `Scene.reset_rest`)."""
        if self.constraint is not None:
            return
        s = self.scene
        pos, orn = p.getBasePositionAndOrientation(s.object, physicsClientId=s.client)
        self.constraint = p.createConstraint(s.object, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos,
                                             childFrameOrientation=orn, physicsClientId=s.client)
        p.changeConstraint(self.constraint, maxForce=max_force, physicsClientId=s.client)
        self.released_at = None

    def release(self) -> None:
        """Let go (the object starts to rock from rest)."""
        if self.constraint is None:
            return
        s = self.scene
        p.removeConstraint(self.constraint, physicsClientId=s.client)
        p.resetBaseVelocity(s.object, [0, 0, 0], [0, 0, 0], physicsClientId=s.client)
        self.constraint = None
        self.released_at = s.time


__all__ = ["Hand"]
