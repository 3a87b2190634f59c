"""The controller's supervision decisions, as pure functions of the run state the controller keeps
(twin.control.controller calls them; docs/gait.md describes the stops):

- the IMU silent: no sample for `imu_timeout` (or none at all within `imu_timeout` + `FIRST_SAMPLE_GRACE` of the
  start);
- fall: the estimated tilt off its equilibrium by more than `tilt_margin`, or |phi| above `phi_max` -- not while
  a relocation runs or within `after_move` of one (`moved_within`: the fused orientation is off by the apex's
  acceleration then); an estimator re-initialised mid-walk with the measured tilt out of that range
  (`reset_fell`);
- stall: no zero within `stall_periods` free-rocking periods (and no relocation running);
- collapse: the arrival below `collapse_fraction` of the commanded amplitude at two zeros in a row;
- the hand start's release (|phi_dot| above `release_speed`, `RELEASE_GRACE` after the start) and its timeout;
- stopping: a fault ABORTs (the arm is stopped at once), the walk's end FINISHes (a running move ends first),
  a second stop changes nothing, and the link is kept alive `settle_time` after the stop.

A relocation's times are passed as (t_start, t_end) pairs: `running`, the relocation in progress (None when
there is none), and `last`, the last finished one (None before the first); `lag` is the servoj law's lag, the
time the arm executes a command after it was sent. Imports twin.control's config and phases only.
"""
from __future__ import annotations

import math

from twin.control.config import SupervisorConfig
from twin.control.phases import FAULTS, Phase, StopReason

#: phases in which the walk has stopped (or is stopping): no new decision is taken in them
STOPPING = (Phase.FINISH, Phase.ABORT, Phase.DONE)
#: s after the start within which the first IMU sample must come, beyond imu_timeout
FIRST_SAMPLE_GRACE = 0.5
#: s after the start before a hand start's release is looked for (the estimator settles)
RELEASE_GRACE = 0.3
#: the arrivals below collapse_fraction in a row that are a collapse
COLLAPSE_ZEROS = 2
#: the message of a fall found at an estimator reset
RESET_FALL_MESSAGE = ("the estimator re-initialised while walking and the measured tilt is outside the safe range "
                      "(the motion left its model)")

Verdict = tuple  # (StopReason, message)


def moved_within(t0: float, t1: float, running, last, lag: float) -> bool:
    """A relocation ran (as the arm executes it: until `lag` after its end) at some time in [t0, t1]."""
    if running is not None and running[0] <= t1 and running[1] + lag >= t0:
        return True
    return last is not None and last[0] <= t1 and last[1] + lag >= t0


def moving(now: float, running, last, lag: float) -> bool:
    """A relocation runs at `now` (its end as the arm executes it: `lag` after the commands). While one is
    running only it counts."""
    if running is not None:
        return running[0] <= now <= running[1] + lag
    return last is not None and last[0] <= now <= last[1] + lag


def out_of_range(theta: float, phi: float, theta_eq: float, sup: SupervisorConfig) -> bool:
    """The estimated tilt `theta` more than tilt_margin off the equilibrium `theta_eq`, or |phi| above phi_max; a
    non-finite estimate is out of range too (nothing says the object stands), as at a reset (`reset_fell`)."""
    return not (abs(theta - theta_eq) <= sup.tilt_margin and abs(phi) <= sup.phi_max)


def reset_fell(z, theta_eq: float, sup: SupervisorConfig) -> bool:
    """At an estimator reset mid-walk: the measured (theta, phi) `z` (None: no measurement) outside the safe range."""
    return (z is None or not abs(float(z[0]) - theta_eq) <= sup.tilt_margin
            or not abs(float(z[1])) <= sup.phi_max)


def supervise(now: float, sup: SupervisorConfig, *, phase: Phase, t_begin: float, last_sample: float | None,
              est, theta_eq: float, t_last_zero: float | None, period_free: float, running, last,
              lag: float) -> Verdict | None:
    """One period's supervision: (StopReason, message) of the stop it calls for, or None. `last_sample`: the host
    time of the last IMU sample (None: none yet); `est`: the estimate (its theta and phi), None before the first;
    `t_last_zero`: the last accepted zero (or the release); `period_free`: the free-rocking period."""
    if last_sample is None:
        if now - t_begin > sup.imu_timeout + FIRST_SAMPLE_GRACE:  # nothing ever came
            return StopReason.IMU_SILENT, f"no IMU sample within {sup.imu_timeout + FIRST_SAMPLE_GRACE:.2f} s of the start"
        return None
    if now - last_sample > sup.imu_timeout:
        return StopReason.IMU_SILENT, f"IMU silent for {now - last_sample:.3f} s (limit {sup.imu_timeout} s)"
    if est is None:
        return None
    if phase in (Phase.WALK, Phase.SWING_UP) and not moved_within(now - sup.after_move, now, running, last, lag):
        # not during a relocation (and `after_move` after it): the fused orientation the estimator reads is
        # off by the apex's acceleration then (the BNO055 takes it for tilt), and the fixed-apex model too
        if out_of_range(est.theta, est.phi, theta_eq, sup):
            return StopReason.FALL, (f"the object left the safe range: theta {math.degrees(est.theta):.1f} deg "
                                     f"(equilibrium {math.degrees(theta_eq):.1f}), phi {math.degrees(est.phi):.1f} deg")
    if phase is Phase.WALK and t_last_zero is not None:
        if now - t_last_zero > sup.stall_periods * period_free and not moving(now, running, last, lag):
            return StopReason.STALL, f"no zero for {now - t_last_zero:.2f} s ({sup.stall_periods} free periods)"
    if phase is Phase.HOLD and now - t_begin > sup.release_timeout:
        return StopReason.RELEASE_TIMEOUT, f"no release within {sup.release_timeout} s"
    return None


def released(now: float, t_begin: float, phi_dot: float, sup: SupervisorConfig) -> bool:
    """Hand start: the hand let go (|phi_dot| above release_speed, RELEASE_GRACE after the start)."""
    return now - t_begin > RELEASE_GRACE and abs(phi_dot) > sup.release_speed


def collapse(amp: float, rock: float, low: int, sup: SupervisorConfig) -> tuple[int, bool]:
    """At a step's zero, its arrival `amp` against the commanded amplitude `rock`, `low` the arrivals below
    collapse_fraction in a row before it: (that count now, whether the walk collapsed)."""
    if amp < sup.collapse_fraction * rock:
        low += 1
        return low, low >= COLLAPSE_ZEROS
    return 0, False


def collapse_message(amp: float) -> str:
    return f"the amplitude collapsed to {math.degrees(amp):.1f} deg"


def stop_phase(phase: Phase, why: StopReason) -> Phase | None:
    """The phase a stop for `why` leads to: ABORT for a fault (the arm is stopped at once), FINISH otherwise; None
    when the walk is already stopping (the first stop's reason is kept)."""
    if phase in STOPPING:
        return None
    return Phase.ABORT if why in FAULTS else Phase.FINISH


def settled(now: float, stop_at: float | None, sup: SupervisorConfig) -> bool:
    """The link has been kept alive settle_time since the arm was stopped at `stop_at` (None: not yet)."""
    return stop_at is not None and now - stop_at >= sup.settle_time


__all__ = ["COLLAPSE_ZEROS", "FIRST_SAMPLE_GRACE", "RELEASE_GRACE", "RESET_FALL_MESSAGE", "STOPPING", "collapse",
           "collapse_message", "moved_within", "moving", "out_of_range", "released", "reset_fell", "settled",
           "stop_phase", "supervise"]
