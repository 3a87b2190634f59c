"""The shadow twin: a twin that runs beside a live robot, driven by the measured joint states (RTDE actual_q) as
they arrive, started from the estimated object state; it predicts the object's state and its IMU's readings
period by period, for the live run's folder to log beside the measured ones (columns `shadow_*`).

It is the replay (twin.experiments.replay.Follower) online: on each period's measured q[k] it holds, over the
period just ended, the setpoint that takes the twin's servo from q[k-1] to q[k] (the replay's drive "q"), so its
state at t[k] is computed once q[k] is known -- one period behind the robot, plus its own computing time.
`update()` returns the columns and the wall time it took; `keeps_up` says whether its running mean stays
within `budget` of the control period (the caller turns it off when it does not: `--shadow` auto).

Columns: shadow_phi, shadow_theta, shadow_psi (the twin's object), shadow_apex_x/y, shadow_centre_x/y,
shadow_contact_x/y, shadow_est_phi, shadow_est_theta (the run's estimator on the twin's simulated IMU: what the
live estimator should read if the twin is right), shadow_cost_ms (the update's wall time).
"""
from __future__ import annotations

import math
import time

import numpy as np

from twin.experiments.replay import Follower
from twin.model.gait import GaitConfig
from twin.sim.imu import SimImuConfig
from twin.sim.scene_config import SceneConfig
from twin.sim.world import WorldConfig

COLUMNS = ("shadow_phi", "shadow_theta", "shadow_psi", "shadow_apex_x", "shadow_apex_y", "shadow_centre_x",
           "shadow_centre_y", "shadow_contact_x", "shadow_contact_y", "shadow_est_phi", "shadow_est_theta",
           "shadow_cost_ms")


class ShadowTwin:
    def __init__(self, gait: GaitConfig, *, q0, start_apex_xy, period: float, t0: float = 0.0,
                 phi0: float | None = None, heading: float | None = None, scene: SceneConfig | None = None,
                 imu: SimImuConfig | None = None, world: WorldConfig | None = None, simulate_imu: bool = True,
                 hand: bool | None = None, budget: float = 0.8):
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"shadow period must be > 0 s, got {period!r}")
        scene = scene or SceneConfig(ab=gait.ab)
        self.follower = Follower(gait, scene, imu or SimImuConfig(), world, q0=q0, start_apex_xy=start_apex_xy,
                                 imu=simulate_imu, hand=hand, phi0=phi0, heading=heading)
        f = self.follower
        kp = f.scene.time_step / f.scene.arm.servo_time_constant
        self._a = 1.0 - (1.0 - kp) ** max(1, round(period / f.scene.time_step))
        self.period = period
        self.t0 = t0  # the run's clock at the shadow's time 0
        self.budget = budget
        self._q = np.asarray(q0, dtype=float)
        self._cost_mean = 0.0
        self.updates = 0

    @property
    def keeps_up(self) -> bool:
        return self.updates < 50 or self._cost_mean <= self.budget * self.period

    @property
    def cost_mean(self) -> float:
        return self._cost_mean

    def release(self) -> None:
        self.follower.release()

    def released(self) -> None:
        self.follower.released()

    def apex_moving(self, moving: bool) -> None:
        self.follower.apex_moving(moving)

    def update(self, t: float, q) -> dict:
        """The measured joints q at the run's time t: the twin advanced to t, its columns (module doc)."""
        w0 = time.perf_counter()
        q = np.asarray(q, dtype=float)
        setpoint = self._q + (q - self._q) / self._a
        self.follower.advance(t - self.t0, lambda _tau: setpoint)
        self._q = q
        r = self.follower.row(t)
        out = {"shadow_phi": r["true_phi"], "shadow_theta": r["true_theta"], "shadow_psi": r["true_psi"],
               "shadow_apex_x": r["true_apex_x"], "shadow_apex_y": r["true_apex_y"],
               "shadow_centre_x": r["true_centre_x"], "shadow_centre_y": r["true_centre_y"],
               "shadow_contact_x": r["true_contact_x"], "shadow_contact_y": r["true_contact_y"],
               "shadow_est_phi": r["est_phi"], "shadow_est_theta": r["est_theta"]}
        cost = time.perf_counter() - w0
        self.updates += 1
        self._cost_mean += (cost - self._cost_mean) / min(self.updates, 200)
        out["shadow_cost_ms"] = 1e3 * cost
        return out

    def close(self) -> None:
        self.follower.close()

    def __enter__(self) -> "ShadowTwin":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["COLUMNS", "ShadowTwin"]
