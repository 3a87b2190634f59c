"""`rockwalk calibrate-mount`: record rest + small rocking from an IMU stream, solve the mounting rotation, write it.

    rockwalk calibrate-mount --imu URL --ab M --hee M [--rest-s S] [--rock-s S] --out mount.toml
                             [--preset NAME] [--gravity quat|accel] [--motion-timeout S] [--force]

Two recordings (twin.estimation.mount.calibrate_mount explains the method):
1. rest: the apex caged at height hee, the object still at its equilibrium (the rod's foot B on the floor, phi = 0):
   gravity's direction in the sensor frame, and the gyro's zero-rate offset;
2. small rocking: tilt the object a few degrees about that pose and let it rock freely: the rotation axis.
The command prints what to do, waits for the rocking to start (gyro above --motion-threshold-deg per s about the
rest offset), writes FILE.toml with a [mount] table (quat, gyro_bias) that `rockwalk estimate --mount FILE.toml`
loads, and prints the rotation as roll/pitch/yaw (R_bs = Rz(Y) Ry(P) Rx(R), sensor-in-body) and quality figures.
An existing --out file is not replaced without --force; nothing is written when the calibration fails.
"""
from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from pathlib import Path

from scripts import validate as v
from scripts.cli import UsageError

NAME = "calibrate-mount"
HELP = "calibrate the IMU's mounting rotation on the object from a rest and a small-rocking recording"

RATE_HZ = 100.0


def add_arguments(p) -> None:
    p.add_argument("--imu", required=True, metavar="URL",
                   help="IMU stream: device path, socket://127.0.0.1:PORT (rockwalk imu-emulate --tcp), loop://")
    p.add_argument("--ab", type=v.number(0.0, lo_open=True, unit="m"), required=True, metavar="M",
                   help="distance B to the caged apex along the rod, m (> 0)")
    p.add_argument("--hee", type=v.number(0.0, lo_open=True, unit="m"), required=True, metavar="M",
                   help="apex height above the floor, m (> 0 and below --ab)")
    p.add_argument("--out", required=True, metavar="FILE.toml", type=v.out_file(),
                   help="where to write the [mount] table (the folder must exist; an existing file needs --force)")
    p.add_argument("--rest-s", type=v.number(0.5, 600.0, lo_open=True, unit="s"), default=3.0, metavar="S",
                   help="rest recording, s, in (0.5, 600] (default 3; with `rockwalk imu-emulate --rest-s R` keep it "
                        "below R - 0.5: the emulated object is pushed R s after the connection)")
    p.add_argument("--rock-s", type=v.number(1.0, 600.0, lo_open=True, unit="s"), default=6.0, metavar="S",
                   help="rocking recording, s, in (1, 600] (default 6)")
    p.add_argument("--preset", default="cad_1p04kg", help="object preset name or TOML path (geometry)")
    p.add_argument("--gravity", choices=("quat", "accel"), default="quat",
                   help="gravity direction at rest from the fused quaternion (default) or the accelerometer")
    p.add_argument("--motion-timeout", type=v.number(0.0, lo_open=True, unit="s"), default=60.0, metavar="S",
                   help="how long to wait for the rocking to start, s (default 60)")
    p.add_argument("--motion-threshold-deg", type=v.number(0.0, lo_open=True, unit="deg/s"), default=2.0,
                   metavar="DEG_PER_S",
                   help="gyro rate about the rest offset that counts as motion, deg/s (default 2)")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")
    p.add_argument("--no-progress", action="store_true", help="no progress bars on stderr during the recordings")


def _check(args) -> None:
    # ranges are the validators' (scripts.validate); here the checks across flags and files
    if args.hee >= args.ab:
        raise ValueError(f"--hee ({args.hee} m) must be below --ab ({args.ab} m)")
    out = Path(args.out)
    if out.exists() and not args.force:
        raise ValueError(f"--out {str(out)!r} exists; pass --force to replace it")
    if out.exists() and not out.is_file():
        raise ValueError(f"--out {str(out)!r} is not a regular file")
    if not out.parent.resolve().is_dir():
        raise ValueError(f"--out: directory {str(out.parent)!r} does not exist")


def _say(msg: str) -> None:
    print(msg, flush=True)


def _bar(args, total: float, desc: str, unit: str = "s"):
    """A tqdm bar on stderr (only on a terminal, and not with --no-progress)."""
    from tqdm import tqdm

    return tqdm(total=round(total, 2), desc=desc, unit=unit, file=sys.stderr, leave=False,
                disable=True if args.no_progress else None,
                bar_format="{desc}: {bar} {n:.1f}/{total:.1f} {unit}")


def _record(imu, seconds: float, first=None, *, what: str, bar=None) -> list:
    """Samples covering `seconds` of device time (starting with `first` if given); bounded in wall time."""
    out = [first] if first is not None else []
    deadline = time.monotonic() + seconds * 2.0 + 5.0
    while time.monotonic() < deadline:
        s = imu.read(timeout=0.5)
        if s is None:
            continue
        out.append(s)
        span = out[-1].t_device - out[0].t_device
        if bar is not None:
            bar.n = round(min(span, seconds), 2)
            bar.refresh()
        if span >= seconds - 0.5 / RATE_HZ:
            return out
    raise UsageError("--imu", f"the {what} recording got only {len(out)} samples in {seconds * 2 + 5:.0f} s "
                              "(is the stream running at 100 Hz?)")


def _wait_motion(imu, bias, threshold: float, timeout: float, bar=None) -> list:
    """Samples from the first of three consecutive ones rotating faster than `threshold` about `bias`."""
    import numpy as np

    run: list = []
    t0 = time.monotonic()
    deadline = t0 + timeout
    while time.monotonic() < deadline:
        s = imu.read(timeout=0.5)
        if bar is not None:
            bar.n = round(min(time.monotonic() - t0, timeout), 2)
            bar.refresh()
        if s is None:
            continue
        if float(np.linalg.norm(np.asarray(s.gyro) - bias)) > threshold:
            run.append(s)
            if len(run) >= 3:
                return run
        else:
            run = []
    raise UsageError("--motion-timeout", f"no rocking seen within --motion-timeout {timeout:g} s (gyro never above "
                                         f"{math.degrees(threshold):.1f} deg/s about its rest offset)")


_REST_ADVICE = ("the object was not still while the rest was recorded. With `rockwalk imu-emulate --rest-s R`: each "
                "client gets R s of rest from its connection, so keep this --rest-s below R - 0.5 s (or raise R); "
                "an older emulator counted R from its launch: restart it just before calibrating. With a real "
                "object: hold it still until step 2 is announced")


def run(args) -> int:
    _check(args)
    import numpy as np

    from bridge.serial_imu import ImuLinkLost, SerialImu
    from twin.model.geometry import load_preset
    from twin.model.kinematics import ConeKinematics
    from twin.errors import MeasurementError
    from twin.estimation.mount import calibrate_mount, check_rest, load_mount, rotation_angle

    preset = load_preset(args.preset)
    kin = ConeKinematics(preset.geometry, args.ab)
    try:
        kin.check_height(args.hee)
    except ValueError as exc:
        raise ValueError(f"--hee/--ab: {exc}") from None
    try:
        imu = SerialImu(args.imu, wait_banner=True, banner_timeout=3.0)
    except ImuLinkLost as exc:
        raise UsageError("--imu", str(exc)) from None
    try:
        theta0 = math.degrees(kin.tilt(0.0, args.hee))
        _say(f"calibrate-mount: object AB {args.ab} m, apex height {args.hee} m: rest tilt {theta0:.2f} deg")
        _say(f"step 1/2: hold the object STILL at rest: apex caged at {args.hee} m, the rod's foot B on the floor "
             f"(phi = 0). Recording {args.rest_s:g} s ...")
        first = imu.read(timeout=5.0)
        if first is None:
            raise UsageError("--imu", f"no samples from {args.imu!r} within 5 s")
        with _bar(args, args.rest_s, "rest recording") as bar:
            rest = _record(imu, args.rest_s, first, what="rest", bar=bar)
        try:  # checked now, before the rocking is asked for
            bias, _, _ = check_rest(rest, gravity_source=args.gravity)
        except MeasurementError as exc:
            raise UsageError("--rest-s", f"{exc}: {_REST_ADVICE}") from None
        _say(f"  rest: {len(rest)} samples, still; gyro offset {np.round(np.degrees(bias), 3).tolist()} deg/s")
        _say(f"step 2/2: now tilt it a few degrees (3-5 deg) about that pose and let it ROCK freely; "
             f"waiting for the motion (up to {args.motion_timeout:g} s) ...")
        with _bar(args, args.motion_timeout, "waiting for the rocking") as bar:
            start = _wait_motion(imu, bias, math.radians(args.motion_threshold_deg), args.motion_timeout, bar=bar)
        _say(f"  rocking started; recording {args.rock_s:g} s ...")
        rest_of_rock = args.rock_s - (start[-1].t_device - start[0].t_device)
        with _bar(args, rest_of_rock, "rocking recording") as bar:
            rock = start + _record(imu, rest_of_rock, what="rocking", bar=bar)
        st = imu.stats()
    except ImuLinkLost as exc:
        raise UsageError("--imu", f"link lost during the recording: {exc}") from None
    finally:
        imu.close()

    cal = calibrate_mount(rest, rock, kin, args.hee, gravity_source=args.gravity)
    m = cal.mount
    r, p, y = (math.degrees(v) for v in m.rpy)
    peak = max(float(np.linalg.norm(np.asarray(s.gyro) - bias)) for s in rock)
    header = (f"# written by rockwalk calibrate-mount: AB {args.ab} m, hee {args.hee} m, preset {args.preset}, "
              f"gravity from {args.gravity}\n"
              f"# roll {r:.3f} deg, pitch {p:.3f} deg, yaw {y:.3f} deg (R_bs = Rz(yaw) Ry(pitch) Rx(roll))\n"
              f"# quality: axis residual {math.degrees(cal.axis_residual):.3f} deg, gravity spread "
              f"{math.degrees(cal.gravity_spread):.3f} deg rms, axis sharpness {cal.axis_sharpness:.4f}; "
              f"{cal.n_rest} rest + {cal.n_rock} rocking samples\n")
    out = Path(args.out)
    fd, tmp = tempfile.mkstemp(prefix=out.name + ".", suffix=".tmp", dir=str(out.parent.resolve()))
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(header + m.to_toml())
        back = load_mount(tmp)  # what `rockwalk estimate --mount` will read
        if rotation_angle(back.matrix, m.matrix) > 1e-9:
            raise RuntimeError("the written mount does not read back")
        os.replace(tmp, out)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _say(f"mount (sensor-in-body): roll {r:.3f} deg, pitch {p:.3f} deg, yaw {y:.3f} deg; "
         f"quat {tuple(round(v, 6) for v in m.quat)}")
    _say(f"quality: axis residual {math.degrees(cal.axis_residual):.3f} deg (0 = the measured axis-to-gravity angle "
         f"equals the kinematic {math.degrees(cal.axis_gravity_angle):.2f} deg); gravity spread "
         f"{math.degrees(cal.gravity_spread):.3f} deg rms at rest; axis sharpness {cal.axis_sharpness:.4f} "
         f"(0 = one clean axis); peak rocking rate {math.degrees(peak):.1f} deg/s")
    _say(f"link: {st.samples} samples, {st.bad} bad lines, {st.dropped} dropped")
    _say(f"wrote {out}; use it with: rockwalk estimate --imu URL --ab {args.ab} --hee {args.hee} --mount {out}")
    return 0
