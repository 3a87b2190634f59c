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
import tempfile
import time
from pathlib import Path

NAME = "calibrate-mount"
HELP = "calibrate the IMU's mounting rotation on the object from a rest and a small-rocking recording"

RATE_HZ = 100.0


def add_arguments(p) -> None:
    p.add_argument("--imu", required=True, metavar="URL",
                   help="IMU stream: device path, socket://127.0.0.1:PORT (rockwalk imu-emulate --tcp), loop://")
    p.add_argument("--ab", type=float, required=True, metavar="M", help="distance B to the caged apex along the rod, m")
    p.add_argument("--hee", type=float, required=True, metavar="M", help="apex height above the floor, m")
    p.add_argument("--out", required=True, metavar="FILE.toml", help="where to write the [mount] table")
    p.add_argument("--rest-s", type=float, default=3.0, metavar="S", help="rest recording, s (default 3)")
    p.add_argument("--rock-s", type=float, default=6.0, metavar="S", help="rocking recording, s (default 6)")
    p.add_argument("--preset", default="cad_1p04kg", help="object preset name or TOML path (geometry)")
    p.add_argument("--gravity", choices=("quat", "accel"), default="quat",
                   help="gravity direction at rest from the fused quaternion (default) or the accelerometer")
    p.add_argument("--motion-timeout", type=float, default=60.0, metavar="S",
                   help="how long to wait for the rocking to start, s (default 60)")
    p.add_argument("--motion-threshold-deg", type=float, default=2.0, metavar="DEG_PER_S",
                   help="gyro rate about the rest offset that counts as motion, deg/s (default 2)")
    p.add_argument("--force", action="store_true", help="replace an existing --out file")


def _check(args) -> None:
    for name, lo in (("ab", 0.0), ("hee", 0.0), ("rest_s", 0.5), ("rock_s", 1.0), ("motion_timeout", 0.0),
                     ("motion_threshold_deg", 0.0)):
        v = getattr(args, name)
        flag = "--" + name.replace("_", "-")
        if not (math.isfinite(v) and v > lo):
            raise ValueError(f"{flag} must be a finite number above {lo:g}, got {v!r}")
    if args.rest_s > 600 or args.rock_s > 600:
        raise ValueError("--rest-s and --rock-s must be at most 600 s")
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


def _record(imu, seconds: float, first=None, *, what: str) -> list:
    """Samples covering `seconds` of device time (starting with `first` if given); bounded in wall time."""
    out = [first] if first is not None else []
    deadline = time.monotonic() + seconds * 2.0 + 5.0
    while time.monotonic() < deadline:
        s = imu.read(timeout=0.5)
        if s is None:
            continue
        out.append(s)
        if out[-1].t_device - out[0].t_device >= seconds - 0.5 / RATE_HZ:
            return out
    raise ValueError(f"--imu: the {what} recording got only {len(out)} samples in {seconds * 2 + 5:.0f} s "
                     "(is the stream running at 100 Hz?)")


def _wait_motion(imu, bias, threshold: float, timeout: float) -> list:
    """Samples from the first of three consecutive ones rotating faster than `threshold` about `bias`."""
    import numpy as np

    run: list = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = imu.read(timeout=0.5)
        if s is None:
            continue
        if float(np.linalg.norm(np.asarray(s.gyro) - bias)) > threshold:
            run.append(s)
            if len(run) >= 3:
                return run
        else:
            run = []
    raise ValueError(f"no rocking seen within --motion-timeout {timeout:g} s (gyro never above "
                     f"{math.degrees(threshold):.1f} deg/s about its rest offset)")


def run(args) -> int:
    _check(args)
    import numpy as np

    from bridge.serial_imu import ImuLinkLost, SerialImu
    from twin.model.geometry import load_preset
    from twin.model.kinematics import ConeKinematics
    from twin.estimation.mount import calibrate_mount, load_mount, rotation_angle

    preset = load_preset(args.preset)
    kin = ConeKinematics(preset.geometry, args.ab)
    try:
        kin.check_height(args.hee)
    except ValueError as exc:
        raise ValueError(f"--hee/--ab: {exc}") from None
    try:
        imu = SerialImu(args.imu, wait_banner=True, banner_timeout=3.0)
    except ImuLinkLost as exc:
        raise ValueError(f"--imu: {exc}") from None
    try:
        theta0 = math.degrees(kin.tilt(0.0, args.hee))
        _say(f"calibrate-mount: object AB {args.ab} m, apex height {args.hee} m: rest tilt {theta0:.2f} deg")
        _say(f"step 1/2: hold the object STILL at rest: apex caged at {args.hee} m, the rod's foot B on the floor "
             f"(phi = 0). Recording {args.rest_s:g} s ...")
        first = imu.read(timeout=5.0)
        if first is None:
            raise ValueError(f"--imu: no samples from {args.imu!r} within 5 s")
        rest = _record(imu, args.rest_s, first, what="rest")
        bias = np.mean([s.gyro for s in rest], axis=0)
        _say(f"  rest: {len(rest)} samples; gyro offset {np.round(np.degrees(bias), 3).tolist()} deg/s")
        _say(f"step 2/2: now tilt it a few degrees (3-5 deg) about that pose and let it ROCK freely; "
             f"waiting for the motion (up to {args.motion_timeout:g} s) ...")
        start = _wait_motion(imu, bias, math.radians(args.motion_threshold_deg), args.motion_timeout)
        _say(f"  rocking started; recording {args.rock_s:g} s ...")
        rock = start + _record(imu, args.rock_s - (start[-1].t_device - start[0].t_device), what="rocking")
        st = imu.stats()
    except ImuLinkLost as exc:
        raise ValueError(f"--imu: link lost during the recording: {exc}") from None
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
