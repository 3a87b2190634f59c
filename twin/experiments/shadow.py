"""The shadow twin: a twin that runs beside a live robot, driven by the measured joint states (RTDE actual_q) as
they arrive, started from the estimated object state; it predicts the object's state and its IMU's readings
period by period, logged in the live run's folder beside the measured ones (shadow.csv: `rockwalk run --shadow`).

Three layers:

    ShadowTwin     the replay (twin.experiments.replay.Follower) online: on each period's measured q[k] it holds,
                   over the period just ended, the setpoint that takes the twin's servo from q[k-1] to q[k] (the
                   replay's drive "q"), so its state at t[k] is computed once q[k] is known -- one period behind
                   the robot, plus its own computing time. `update(t, q)` returns the columns.
    ShadowSession  what the live run's log says, turned into ShadowTwin calls, as the replay turns a recorded run
                   into Follower calls: the run's rows (t, q, phase, est_phi) and events (release, relocation,
                   kick). A hand start's object is held by the hand until an instant known only after the
                   controller's release event (replay.release_from_estimate: the last row at which the estimated
                   phi was still where the hand held it), so during the hold the session runs HOLD_LOOKBACK s
                   behind the rows (the arm is still: nothing is lost) and catches up at the release. The twin is
                   made once HOLD_LOOKBACK s of the hold are in, at rest at the estimated rocking angle (the
                   median of est_phi so far; the gait's lean while the estimator has none), A' where the run
                   started; a swing-up at the first row, upright.
    ShadowFeed     the session in its own process (multiprocessing, spawn; niced by 10), so it never takes the
                   controller's time: the live run's log hands it each row and event (a queue put: tens of
                   microseconds) and polls it, without blocking, for its one message "switched off". It is
                   spawned once the robot is connected, says when it has imported what it needs, and is
                   given the control period when the controller starts (`start`).

Keeping up: the shadow's lag is the time from a row's hand-over (the controller logged it) to the shadow having
taken it in (its state for that row computed; during a hold, the row queued HOLD_LOOKBACK behind), measured in
the shadow's process on the monotonic clock both processes share. It keeps up while that lag stays at most
`lag_limit` (LAG_LIMIT, 1 s: about a third of a rocking period -- a shadow further behind has not kept up with a
single swing, and one that is too slow at all falls further and further: its backlog grows by cost - period each
row). Not judged after a catch-up -- the twin's creation (its scene built) or a hand start's release
(HOLD_LOOKBACK and the detection's delay of rows simulated at once) -- until the rows queued meanwhile are in (its
queue empty again), for CATCH_UP_GRACE (5 s) at most: a shadow that has not caught up by then is too slow. Beyond the limit the shadow switches itself off: it stops, says so (the run's
events.jsonl gets `shadow_off` with the row's time and the lag), and the rest of the run has no shadow rows.
summary.json's "shadow" gives its figures (rows, lag and cost percentiles, state).

shadow.csv columns: t (the run's row it belongs to), shadow_phi, shadow_theta, shadow_psi (the twin's object),
shadow_apex_x/y, shadow_centre_x/y, shadow_contact_x/y, shadow_est_phi, shadow_est_theta, shadow_est_psi (the
run's estimator on the twin's simulated IMU and the heading as the controller tracks it: what the live estimator
should read if the twin is right), shadow_imu_qw/qx/qy/qz, shadow_imu_gx/gy/gz, shadow_imu_ax/ay/az (the twin's
simulated BNO055: its last sample, sensor frame, beside what the real one sent), shadow_cost_ms (the update's
wall time), shadow_lag_ms (the lag above).
"""
from __future__ import annotations

import math
import time

import numpy as np

from twin.experiments.replay import MoveCalls, Follower, controller_lag, release_from_estimate, rest_accel
from twin.model.gait import GaitConfig
from twin.sim.imu import SimImuConfig
from twin.sim.scene_config import SceneConfig
from twin.sim.world import WorldConfig

IMU_COLUMNS = ("shadow_imu_qw", "shadow_imu_qx", "shadow_imu_qy", "shadow_imu_qz", "shadow_imu_gx", "shadow_imu_gy",
               "shadow_imu_gz", "shadow_imu_ax", "shadow_imu_ay", "shadow_imu_az")
COLUMNS = ("shadow_phi", "shadow_theta", "shadow_psi", "shadow_apex_x", "shadow_apex_y", "shadow_centre_x",
           "shadow_centre_y", "shadow_contact_x", "shadow_contact_y", "shadow_est_phi", "shadow_est_theta",
           "shadow_est_psi", *IMU_COLUMNS, "shadow_cost_ms")
#: shadow.csv's columns (module doc)
FILE_COLUMNS = ("t", *COLUMNS, "shadow_lag_ms")
#: s behind the rows while a hand holds the object (the release is placed once the controller has seen it)
HOLD_LOOKBACK = 1.0
#: s: the shadow keeps up while its lag stays within this (module doc)
LAG_LIMIT = 1.0
#: s after a catch-up (the twin made; a hand start's release placed) before the lag is judged again
CATCH_UP_GRACE = 5.0


class ShadowTwin:
    def __init__(self, gait: GaitConfig, *, q0, start_apex_xy, period: float, t0: float = 0.0,
                 phi0: float | None = None, heading: float | None = None, scene: SceneConfig | None = None,
                 imu: SimImuConfig | None = None, world: WorldConfig | None = None, simulate_imu: bool = True,
                 hand: bool | None = None, budget: float = 0.8, heading_source: str = "imu"):
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"shadow period must be > 0 s, got {period!r}")
        scene = scene or SceneConfig(ab=gait.ab)
        self.follower = Follower(gait, scene, imu or SimImuConfig(), world, q0=q0, start_apex_xy=start_apex_xy,
                                 imu=simulate_imu, hand=hand, phi0=phi0, heading=heading,
                                 heading_source=heading_source)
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
        """Its running mean cost within `budget` of the period (a cost figure; the live run judges the lag:
        ShadowSession / ShadowFeed)."""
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

    def hold_until(self, t: float) -> None:
        """Advance to the run's time t holding the last setpoint (the arm still)."""
        q = self._setpoint = getattr(self, "_setpoint", self._q)
        self.follower.advance(t - self.t0, lambda _tau: q)

    def update(self, t: float, q) -> dict:
        """The measured joints q at the run's time t: the twin advanced to t, its columns (module doc)."""
        w0 = time.perf_counter()
        q = np.asarray(q, dtype=float)
        setpoint = self._q + (q - self._q) / self._a
        self._setpoint = setpoint
        self.follower.advance(t - self.t0, lambda _tau: setpoint)
        self._q = q
        r = self.follower.row(t)
        out = {"shadow_phi": r["true_phi"], "shadow_theta": r["true_theta"], "shadow_psi": r["true_psi"],
               "shadow_apex_x": r["true_apex_x"], "shadow_apex_y": r["true_apex_y"],
               "shadow_centre_x": r["true_centre_x"], "shadow_centre_y": r["true_centre_y"],
               "shadow_contact_x": r["true_contact_x"], "shadow_contact_y": r["true_contact_y"],
               "shadow_est_phi": r["est_phi"], "shadow_est_theta": r["est_theta"], "shadow_est_psi": r["est_psi"]}
        x = self.follower.last_sample
        vals = (*x.quat, *x.gyro, *x.accel) if x is not None else (math.nan,) * len(IMU_COLUMNS)
        out.update(zip(IMU_COLUMNS, (float(v) for v in vals)))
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


class ShadowSession:
    """A live run's rows and events in, the shadow's rows out (module doc). `row(...)` returns the shadow rows it
    produced (none while it waits during a hold, several when it catches up at the release), each a dict with the
    run's t and COLUMNS."""

    def __init__(self, gait: GaitConfig, *, start_xy, period: float, scene: SceneConfig | None = None,
                 imu: SimImuConfig | None = None, world: WorldConfig | None = None, heading_source: str = "imu",
                 hold_lookback: float = HOLD_LOOKBACK):
        self.gait = gait
        self.start_xy = tuple(float(v) for v in start_xy)
        self.period = float(period)
        self.scene, self.imu, self.world = scene, imu, world
        self.heading_source = heading_source
        self.hold_lookback = float(hold_lookback)
        self.hand = gait.start == "hand"
        self.twin: ShadowTwin | None = None
        self.phi0: float | None = None  # the estimated rocking angle the twin started from
        self._pending: list[tuple] = []  # rows (t, q) not yet simulated
        self._t: list[float] = []  # the hold's rows: their t, est_phi, phase (for the release estimate)
        self._phi: list[float] = []
        self._phase: list[str] = []
        self.t_seen: float | None = None  # the controller's release event
        self.t_hand: float | None = None  # the hand's release placed in the twin
        self._hand_released = not self.hand
        self._estimator_held = self.hand
        self._calls = MoveCalls(controller_lag(gait))  # when the controller told its estimator the apex moves

    # ---- the run's log ----------------------------------------------------------------------------------
    def event(self, kind: str, t: float, data: dict | None = None) -> None:
        data = data or {}
        if kind == "release" and self.t_seen is None:
            self.t_seen = float(t)
            if self.hand:
                accel = rest_accel(self.gait, (self.scene or SceneConfig()).preset)
                self.t_hand, phi0 = release_from_estimate(self._t, self._phi, self._phase, self.t_seen, accel=accel)
                if self.twin is None and phi0 is not None:
                    self.phi0 = phi0
        elif kind in ("relocation", "kick"):
            self._calls.add({"t": t, **data})

    def row(self, t: float, q, phase: str = "walk", est_phi: float = math.nan) -> list[dict]:
        t = float(t)
        if self.hand and self.t_seen is None:
            self._t.append(t)
            self._phi.append(float(est_phi))
            self._phase.append(str(phase))
        self._pending.append((t, np.asarray(q, dtype=float)))
        if self.twin is None:
            if self.hand and self.t_seen is None and t - self._pending[0][0] < self.hold_lookback:
                return []
            self._start()
        # during a hold the twin stays hold_lookback behind (the release is placed once it is seen)
        horizon = t - self.hold_lookback if (self.hand and self.t_seen is None) else math.inf
        out = []
        while self._pending and self._pending[0][0] <= horizon:
            out.append(self._advance(*self._pending.pop(0)))
        return out

    def _start(self) -> None:
        t0 = self._pending[0][0] - self.period
        phi0 = self.phi0
        if phi0 is None and self.hand:
            held = np.asarray(self._phi, dtype=float)
            held = held[np.isfinite(held)]
            phi0 = float(np.median(held)) if len(held) else None
        self.phi0 = phi0
        self.twin = ShadowTwin(self.gait, q0=self._pending[0][1], start_apex_xy=self.start_xy, period=self.period,
                               t0=t0, phi0=phi0, scene=self.scene, imu=self.imu, world=self.world,
                               hand=self.hand, heading_source=self.heading_source)

    def _advance(self, t: float, q: np.ndarray) -> dict:
        sh = self.twin
        if not self._hand_released and self.t_hand is not None and t >= self.t_hand - 1e-9:
            sh.hold_until(self.t_hand)
            sh.release()
            self._hand_released = True
        r = sh.update(t, q)
        # the estimator's modes change after the period's samples, as the controller changes them (the replay's)
        if self._estimator_held and self.t_seen is not None and t >= self.t_seen - 1e-9:
            sh.released()
            self._estimator_held = False
        if self._calls.at(t):
            sh.apex_moving(True)
        return {"t": t, **r}

    def close(self) -> None:
        if self.twin is not None:
            self.twin.close()
            self.twin = None


# ---- its own process ----------------------------------------------------------------------------------------
class _Ended(Exception):
    """The feed ended before it started the session."""


def _serve(inbox, outbox, path: str, kwargs: dict, lag_limit: float, nice: int) -> None:
    """The shadow process: rows and events from `inbox` into a ShadowSession, its rows into shadow.csv at `path`;
    ("off", ...) and at the end ("summary", {...}) into `outbox`."""
    import csv
    import os
    import queue
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the operator's Ctrl-C is the controller's to handle
    if nice:
        try:
            os.nice(nice)
        except OSError:
            pass
    parent = os.getppid()
    c0 = time.process_time()
    lags, costs = [], []
    judged = []  # the lags judged against the limit (outside a catch-up's grace)
    state, off = "on", None
    session = None
    rows = 0
    grace_until = -math.inf
    error = None
    fh = None
    try:
        import twin.sim.scene  # noqa: F401  (PyBullet: imported before "ready", before the run starts)

        outbox.put(("ready", time.monotonic()))
        while kwargs.get("period") is None:  # the live run knows the period once connected: ShadowFeed.start
            msg = inbox.get()
            if msg[0] == "end":
                raise _Ended
            if msg[0] == "start":
                kwargs = {**kwargs, "period": float(msg[1])}
        fh = open(path, "w", newline="")  # only once started: a run refused before it leaves no file
        w = csv.writer(fh)
        w.writerow(FILE_COLUMNS)
        session = ShadowSession(**kwargs)
        while True:
            try:
                msg = inbox.get(timeout=1.0)
            except queue.Empty:
                if os.getppid() != parent:  # the live run is gone
                    break
                continue
            kind = msg[0]
            if kind == "end":
                break
            if state != "on":
                continue
            if kind == "event":
                session.event(msg[1], msg[2], msg[3])
                continue
            _, t_sent, t, q, phase, est_phi = msg
            fresh = session.twin is None
            out = session.row(t, q, phase, est_phi)
            if not out:
                continue
            now = time.monotonic()
            lag = now - t_sent  # the live row's (the last)
            if len(out) > 1 or (fresh and session.twin is not None):  # a catch-up: the twin made, a release
                grace_until = now + CATCH_UP_GRACE
            for r in out:
                # t as signals.csv writes it (10 significant digits: twin.runs.folder), so a row's t is the key of
                # the signals row it belongs to, whatever the robot's clock reads
                w.writerow([f"{r['t']:.10g}", *(r[c] for c in COLUMNS), 1e3 * lag if r is out[-1] else math.nan])
                costs.append(r["shadow_cost_ms"])
            rows += len(out)
            lags.append(lag)
            if rows % 100 < len(out):
                fh.flush()
            if grace_until > now and inbox.empty():  # caught up: the rows queued meanwhile are in
                grace_until = now
            if now >= grace_until:
                judged.append(lag)
            if lag > lag_limit and now >= grace_until:
                state = "switched off"
                off = {"t": float(t), "lag_s": float(lag), "lag_limit_s": lag_limit, "rows": rows}
                outbox.put(("off", off))
                session.close()
    except _Ended:
        state = "not started"
    except Exception as exc:  # the shadow must not take the run down: it says why and stops
        state, error = "failed", f"{type(exc).__name__}: {exc}"
        outbox.put(("off", {"t": math.nan, "error": error}))
    finally:
        if session is not None:
            session.close()
        if fh is not None:
            fh.close()
    lag_ms, cost_ms = 1e3 * np.asarray(lags, dtype=float), np.asarray(costs, dtype=float)

    def pct(a):
        if not len(a):
            return None
        return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max()),
                "mean": float(a.mean())}

    outbox.put(("summary", {"state": state, "rows": rows, "lag_limit_s": lag_limit, "lag_ms": pct(lag_ms),
                            "judged_lag_ms": pct(1e3 * np.asarray(judged, dtype=float)),
                            "cost_ms": pct(cost_ms), "cpu_s": time.process_time() - c0, "off": off, "error": error,
                            "phi0_deg": (math.degrees(session.phi0) if session is not None and
                                         session.phi0 is not None else None),
                            "release_s": session.t_hand if session is not None else None,
                            "file": os.path.basename(path)}))


class ShadowFeed:
    """The live run's side of the shadow process (module doc): `signal(row)` and `event(kind, t, **data)` hand
    the run's log over without waiting; `poll()` returns the shadow's "switched off" message once (or None);
    `close()` ends it and returns its summary. `active` is False once it switched off."""

    def __init__(self, path, *, gait: GaitConfig, start_xy, period: float | None = None,
                 scene: SceneConfig | None = None,
                 imu: SimImuConfig | None = None, world: WorldConfig | None = None, heading_source: str = "imu",
                 lag_limit: float = LAG_LIMIT, nice: int = 10):
        import multiprocessing as mp

        if not (math.isfinite(lag_limit) and lag_limit > 0):
            raise ValueError(f"shadow lag_limit must be > 0 s, got {lag_limit!r}")
        ctx = mp.get_context("spawn")
        self._in, self._out = ctx.Queue(), ctx.Queue()
        kwargs = {"gait": gait, "start_xy": tuple(start_xy), "period": None if period is None else float(period),
                  "scene": scene, "imu": imu,
                  "world": world, "heading_source": heading_source}
        self.proc = ctx.Process(target=_serve, args=(self._in, self._out, str(path), kwargs, float(lag_limit),
                                                     int(nice)), name="rockwalk-shadow", daemon=True)
        self.proc.start()
        self.lag_limit = float(lag_limit)
        self.active = True
        self.off: dict | None = None
        self.summary: dict | None = None
        self._polls = 0

    def start(self, period: float) -> None:
        """The control period, for a feed made without one (its process waits for it before its session)."""
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"shadow period must be > 0 s, got {period!r}")
        self._in.put(("start", float(period)))

    def wait_ready(self, timeout: float) -> bool:
        """Wait (before the run: this one blocks) until the shadow process has started its session."""
        import queue

        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                msg = self._out.get(timeout=0.2)
            except queue.Empty:
                if not self.proc.is_alive():
                    return False
                continue
            if msg[0] == "ready":
                return True
            if msg[0] == "off":
                self.off, self.active = msg[1], False
                return False
            if msg[0] == "summary":
                self.summary = msg[1]
                return False
        return False

    def signal(self, row: dict) -> None:
        if not self.active or "q0" not in row:
            return
        self._in.put(("row", time.monotonic(), float(row["t"]), tuple(float(row[f"q{i}"]) for i in range(6)),
                      str(row.get("phase", "walk")), float(row.get("est_phi", math.nan))))

    def event(self, kind: str, t: float, **data) -> None:
        if self.active and kind in ("release", "relocation", "kick"):
            keep = {k: data[k] for k in ("t_start", "duration") if k in data}
            self._in.put(("event", kind, float(t), keep))

    def poll(self) -> dict | None:
        """The shadow's "switched off" message, once; None otherwise (never blocks)."""
        import queue

        while True:
            try:
                msg = self._out.get_nowait()
            except queue.Empty:
                return None
            if msg[0] == "off":
                self.active = False
                self.off = msg[1]
                return msg[1]
            if msg[0] == "summary":
                self.summary = msg[1]

    def abort(self) -> None:
        """End the shadow process now, without its summary (the run did not start: a refused connection)."""
        self.active = False
        if self.proc.is_alive():
            self.proc.terminate()  # this feed's own child, by its handle
        self.proc.join(5.0)
        self._in.close()
        self._in.cancel_join_thread()

    def close(self, timeout: float = 60.0) -> dict:
        """End the shadow (it finishes its backlog first, within `timeout` s) and return its summary."""
        import queue

        try:
            self._in.put(("end",))
        except (ValueError, OSError):
            pass
        deadline = time.monotonic() + timeout
        while self.summary is None and time.monotonic() < deadline and (self.proc.is_alive() or
                                                                        not self._out.empty()):
            try:
                msg = self._out.get(timeout=0.2)
            except queue.Empty:
                continue
            if msg[0] == "off" and self.off is None:
                self.off, self.active = msg[1], False
            elif msg[0] == "summary":
                self.summary = msg[1]
        self.proc.join(5.0)
        if self.proc.is_alive():
            self.proc.terminate()  # this feed's own child, by its handle
            self.proc.join(5.0)
        self._in.close()
        self._in.cancel_join_thread()
        self.active = False
        if self.summary is None:
            self.summary = {"state": "lost", "error": f"the shadow process ended without a summary (exit "
                                                      f"{self.proc.exitcode})"}
        if self.off is not None:
            self.summary.setdefault("off", self.off)
        return self.summary


__all__ = ["CATCH_UP_GRACE", "COLUMNS", "FILE_COLUMNS", "HOLD_LOOKBACK", "IMU_COLUMNS", "LAG_LIMIT", "ShadowFeed",
           "ShadowSession", "ShadowTwin"]
