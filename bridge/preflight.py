"""The live run's checks before any motion, and what the operator is told after a robot fault: pure decisions on
what the robot, the IMU and the gait report, each failure a LiveRunRefused naming the flag to change (nothing
has moved). bridge.live_run runs them (`premotion_checks`) between connecting and the approach to the start
pose; bridge.dry_run runs the reachability check (`check_reachable`) before its walk too.

- the robot: it can take motion (robot mode RUNNING, safety mode NORMAL, the program PLAYING, no protective or
  emergency stop), its controller version and rate reported;
- the safety filter's caps against the gait's declared speeds (`check_caps`: a gait needing more is refused
  unless the operator raised the caps explicitly);
- the IMU: samples coming, at the BNO055's 100 Hz (80..120 Hz accepted), its calibration byte (a warning below
  gyro 3 / accel 1), the mount reported;
- the apex reachable along the whole planned walk (twin.control.workspace, the zigzag band included);
- after a robot fault: `recovery_advice` (protective stop, emergency stop, the link lost, the program's own stop,
  the host watchdog).

The arming flag for a robot not on loopback is bridge.safety.check_address_armed (checked before connecting).
"""
from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from bridge.safety import is_loopback
from twin.control.config import ControllerConfig
from twin.model.gait import GaitConfig
from twin.robot.interfaces import RobotMode, RuntimeState, SafetyMode


class LiveRunRefused(ValueError):
    """A pre-motion check failed (nothing moved); `flag` names the setting to change."""

    def __init__(self, flag: str, message: str):
        self.flag = flag
        super().__init__(f"{flag}: {message}")


def check_caps(gait: GaitConfig, frac: float, tcp: float) -> None:
    """The gait's declared joint-speed fraction and TCP speed within the safety filter's caps (`frac` of the joint
    maxima, `tcp` m/s); LiveRunRefused naming the flag that raises the cap otherwise."""
    if gait.speed_fraction > frac + 1e-12:
        raise LiveRunRefused("--speed-fraction", f"the gait {gait.name!r} declares joint speeds up to "
                                                 f"{gait.speed_fraction:g} of the UR10's maxima; the safety filter "
                                                 f"allows {frac:g}: raise it with --speed-fraction "
                                                 f"{gait.speed_fraction:g} once the robot's own safety limits allow "
                                                 f"it, or choose a slower gait")
    if gait.tcp_speed_max > tcp + 1e-12:
        raise LiveRunRefused("--tcp-speed-max", f"the gait {gait.name!r} declares a TCP speed up to "
                                                f"{gait.tcp_speed_max:g} m/s; the safety filter allows {tcp:g} m/s: "
                                                f"raise it with --tcp-speed-max {gait.tcp_speed_max:g} once the "
                                                f"robot's own safety limits allow it, or choose a slower gait")


def _name(enum_cls, v) -> str:
    try:
        return enum_cls(int(v)).name
    except ValueError:
        return str(v)


def calib_fields(calib: int) -> dict:
    """The BNO055's CALIB_STAT byte: sys, gyro, accel, mag, 0..3 each."""
    c = int(calib)
    return {"sys": (c >> 6) & 3, "gyro": (c >> 4) & 3, "accel": (c >> 2) & 3, "mag": c & 3}


def imu_check(imu, seconds: float) -> dict:
    """Read the IMU for `seconds`: its rate (from the device clock), the calibration byte of the last sample."""
    t_end = time.monotonic() + seconds
    got = []
    while time.monotonic() < t_end:
        s = imu.read(timeout=max(0.0, min(0.1, t_end - time.monotonic())))
        if s is not None:
            got.append(s)
    if len(got) < 3:
        raise LiveRunRefused("--imu", f"{len(got)} samples in {seconds:g} s: is the IMU streaming there?")
    span = got[-1].t_device - got[0].t_device
    rate = (len(got) - 1) / span if span > 0 else math.nan
    return {"samples": len(got), "rate_hz": rate, "delivered_hz": len(got) / seconds, "calib": int(got[-1].calib),
            "calib_fields": calib_fields(got[-1].calib)}


def premotion_checks(robot, imu, ccfg: ControllerConfig, cfg, mount, report: Callable[[str], None],
                     prediction=None, q_start=None) -> dict:
    """Each check printed with `report`; LiveRunRefused (nothing moved) when one fails. Returns the figures.
    `cfg`: the run's bridge.live_run.LiveRunConfig (its robot, armed, imu, imu_check and mount)."""
    st = robot.last_state
    version = ".".join(str(v) for v in (robot.client.controller_version or ()))
    out: dict = {"robot": cfg.robot, "loopback": is_loopback(cfg.robot), "armed": cfg.armed,
                 "controller_version": version, "rate_hz": 1.0 / robot.period,
                 "robot_mode": _name(RobotMode, st.robot_mode), "safety_mode": _name(SafetyMode, st.safety_mode),
                 "runtime_state": _name(RuntimeState, st.runtime_state)}
    report(f"robot {cfg.robot}: " + ("loopback (no arming needed)" if out["loopback"] else
                                    "NOT loopback, armed with --arm: it will move"))
    report(f"  controller {version or '?'}, {out['rate_hz']:.0f} Hz (period {1e3 * robot.period:.0f} ms); robot mode "
           f"{out['robot_mode']}, safety mode {out['safety_mode']}, program {out['runtime_state']} "
           f"(rockwalk_servo running)")
    if not st.can_move:
        raise LiveRunRefused("--robot", f"the robot cannot take motion (robot mode {out['robot_mode']}, safety "
                                        f"{out['safety_mode']}, program {out['runtime_state']})")
    f = robot.filter.config
    report(f"  safety filter: joints {f.speed_fraction:g} of the maxima, TCP {f.tcp_speed_max:g} m/s, stop "
           f"{f.stop_decel:g} rad/s^2, host watchdog {1e3 * f.watchdog_timeout:.0f} ms; the gait "
           f"{ccfg.gait.name!r} declares {ccfg.gait.speed_fraction:g} and {ccfg.gait.tcp_speed_max:g} m/s: ok")
    out["safety"] = {"speed_fraction": f.speed_fraction, "tcp_speed_max": f.tcp_speed_max,
                     "gait_speed_fraction": ccfg.gait.speed_fraction, "gait_tcp_speed_max": ccfg.gait.tcp_speed_max}
    i = imu_check(imu, cfg.imu_check)
    out["imu"] = i
    c = i["calib_fields"]
    report(f"IMU {cfg.imu}: {i['rate_hz']:.1f} Hz ({i['samples']} samples in {cfg.imu_check:g} s), calibration "
           f"sys {c['sys']} gyro {c['gyro']} accel {c['accel']} mag {c['mag']}")
    if not 80.0 <= i["rate_hz"] <= 120.0:
        raise LiveRunRefused("--imu", f"the IMU streams at {i['rate_hz']:.1f} Hz; the estimator expects the "
                                      f"BNO055's 100 Hz")
    if i["delivered_hz"] < 0.8 * i["rate_hz"]:  # by the device's clock it streams at rate_hz, but less arrives
        report(f"  warning: only {i['samples']} samples arrived in {cfg.imu_check:g} s of wall clock, while the "
               f"device's clock says {i['rate_hz']:.0f} Hz: the stream is not keeping real time (a slow link, or an "
               f"emulator that falls behind on a loaded machine); the controller's IMU silence limit will stop "
               f"the walk")
    if c["gyro"] < 3 or c["accel"] < 1:
        report("  warning: the BNO055 is not calibrated yet (gyro < 3 or accel < 1): keep it still a few seconds")
    if mount is None:
        report("  mount: none given (sensor axes = object axes); calibrate with `rockwalk calibrate-mount`")
        out["mount"] = None
    else:
        rpy = [round(math.degrees(a), 2) for a in mount.rpy]
        report(f"  mount: {cfg.mount} (roll/pitch/yaw {rpy[0]} {rpy[1]} {rpy[2]} deg)")
        out["mount"] = {"file": cfg.mount, "rpy_deg": rpy}
    q0 = np.asarray(st.q if q_start is None else q_start, dtype=float)
    try:
        check_reachable(ccfg, q0, ccfg.gait, prediction)
    except ValueError as exc:
        flag, _, why = str(exc).partition(": ")
        raise LiveRunRefused(flag if flag.startswith("--") else "--steps", why or str(exc)) from None
    length = prediction.displacement if prediction is not None else 0.016 * ccfg.gait.steps
    what = (f"the goal {ccfg.gait.goal}" if ccfg.gait.goal is not None else
            f"the planned walk ({ccfg.gait.steps} steps, about {length:.2f} m)")
    report(f"apex reachable along {what}: yes (twin.control.workspace, zigzag band included)")
    out["reachable"] = True
    return out


def check_reachable(ccfg: ControllerConfig, q0, gait: GaitConfig, prediction) -> None:
    """Before any motion: the goal (or, in heading mode, the walk the prediction expects) within the arm's
    reach along the whole way (twin.control.workspace), from the arm's joints q0 at the start. A goal out of
    reach is an error; a step count that would walk out of reach is one too (the walk would stop at the edge)."""
    from twin.control.workspace import expected_path, first_unreachable
    from twin.model import ur10, ur10_fast

    w = ccfg.workcell
    params = ur10.UR10 if w.arm == "ur10" else ur10.UR10E
    tool = ur10_fast.fk(q0, params)
    t_wb = w.world_from_base()
    apex_b = tool[:3, :3] @ np.asarray(w.tcp_offset) + tool[:3, 3]
    apex_w = t_wb[:3, :3] @ apex_b + t_wb[:3, 3]
    if gait.goal is not None:
        bad = first_unreachable(w, tool, q0, apex_w, np.array(gait.goal))
        if bad is not None:
            s, at, why = bad
            raise ValueError(f"--goal {gait.goal[0]:g} {gait.goal[1]:g}: out of the arm's reach: {s:.2f} m along the "
                             f"way the apex would be at ({at[0]:.2f}, {at[1]:.2f}) m: {why}")
        return
    way = np.asarray(prediction.waypoints, dtype=float) if prediction is not None else np.zeros((0, 3))
    if len(way) >= 2:
        # the path the prediction walks (the 3D model, the same rule: a turning walk's A' also jogs sideways at
        # every turn, about |GA'| times the turn, so its circle is wider than the turns alone make it)
        path = way[:, :2] - way[0, :2] + apex_w[:2]
        length = float(np.sum(np.linalg.norm(np.diff(path[::2], axis=0), axis=1)))  # along the pairs: no zigzag
    else:
        length = 0.016 * gait.steps
        path = expected_path(apex_w[:2], gait.heading, length, gait.turn_per_pair, 2.0 * length / max(gait.steps, 1))
    bad = first_unreachable(w, tool, q0, apex_w, path)
    if bad is not None:
        s, at, why = bad
        if len(way) >= 2:  # first_unreachable measures along every waypoint (the zigzag): say it along the pairs
            s = _along_pairs(path, s)
        raise ValueError(f"--steps {gait.steps}: the walk (about {length:.2f} m) leaves the arm's reach after about "
                         f"{s:.2f} m, at ({at[0]:.2f}, {at[1]:.2f}) m ({why}): walk fewer steps, turn (--turn-deg) "
                         f"or give a --goal")
    bad = pedestal_conflict(ccfg, gait, prediction, apex_w)
    if bad is not None:
        t, clear, at = bad
        raise ValueError(f"--steps {gait.steps}: the walk would bring the object within {100 * clear:.1f} cm of the "
                         f"robot's pedestal (margin {100 * w.pedestal_margin:.0f} cm) about {t:.0f} s in, the apex "
                         f"at ({at[0]:.2f}, {at[1]:.2f}) m: start further from the robot (--start-xy), walk fewer "
                         f"steps or another heading")


def _along_pairs(path: np.ndarray, s: float) -> float:
    """The distance `s` along every point of a zigzag `path` ((n, 2): a waypoint a step), as the distance along
    its pairs (points 0, 2, 4, ...) to the same point: to the pair point at or before it, then straight on."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.searchsorted(cum, s - 1e-9))  # the point first_unreachable stopped at
    k = min(k, len(path) - 1)
    pairs = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[::2], axis=0), axis=1))])
    j = k // 2
    return float(pairs[j] + np.linalg.norm(path[k] - path[2 * j]) + (s - cum[k]))


def pedestal_conflict(ccfg: ControllerConfig, gait: GaitConfig, prediction, apex_w, *, every: float = 0.1):
    """(time, clearance, apex) of the first instant of the predicted walk (its dense trace, every `every` s) at
    which the object comes nearer the pedestal than the workcell's margin (twin.control.workspace.object_distance),
    or None; None too without a prediction's trace or a pedestal. The prediction walks from its own start:
    shifted to the arm's apex `apex_w`."""
    from twin.control.workspace import object_distance
    from twin.model.geometry import load_preset
    from twin.model.kinematics import ConeKinematics

    w = ccfg.workcell
    if (w.pedestal_half_size is None or prediction is None or getattr(prediction, "psi", None) is None
            or len(prediction.t) == 0):
        return None
    geom = load_preset(ccfg.preset).geometry
    kin = ConeKinematics(geom, gait.ab)
    trace = np.asarray(prediction.apex_trace, dtype=float)
    shift = np.asarray(apex_w, dtype=float)[:2] - np.asarray(prediction.steps[0].apex, dtype=float)[:2]
    stride = max(1, int(round(every / max(float(prediction.t[1] - prediction.t[0]), 1e-9)))) if len(prediction.t) > 1 else 1
    for i in range(0, len(prediction.t), stride):
        apex = np.array([trace[i, 0] + shift[0], trace[i, 1] + shift[1], trace[i, 2]])
        try:
            conf = kin.configuration(apex, float(prediction.psi[i]), float(prediction.phi[i]))
        except ValueError:
            continue
        clear = object_distance(conf, geom, w)
        if clear < w.pedestal_margin:
            return float(prediction.t[i]), clear, apex
    return None


def recovery_advice(message: str) -> str:
    """What the operator does after a robot fault, from its message."""
    m = message.lower()
    if "protective" in m:
        return ("protective stop: find what the arm touched, clear the cell, then on the teach pendant (or "
                "the dashboard: `unlock protective stop`) release the stop; start `rockwalk run` again (it "
                "uploads its program anew)")
    if "emergency" in m:
        return "emergency stop: release the button, power on and release the brakes, then start `rockwalk run` again"
    if "link" in m or "package" in m or "closed the connection" in m:
        return ("the RTDE link dropped: check the controller is on and the cable/network; the program's watchdog "
                "stopped the arm; start `rockwalk run` again")
    if "stale" in m or "fault" in m:
        return ("the servo program stopped the arm (commands came too late: a stalled host); start `rockwalk run` "
                "again on a less loaded machine")
    if "watchdog" in m:
        return "the host watchdog stopped the arm (the controller loop stalled); start `rockwalk run` again"
    return "check the robot's state on the pendant, then start `rockwalk run` again"


__all__ = ["LiveRunRefused", "calib_fields", "check_caps", "check_reachable", "imu_check", "pedestal_conflict",
           "premotion_checks", "recovery_advice"]
