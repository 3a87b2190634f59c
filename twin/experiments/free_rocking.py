"""The free-rocking experiment: the twin's period measured like the paper's Fig. 5 (arm holding still, IMU).

The arm holds the apex A still at the height that makes the dihedral angle at equilibrium equal the tilt
(hee = AB cos(tilt), phi = 0), the object is released at rest from the amplitude, and the period is measured
from the simulated IMU's quaternion: the rocking angle phi is recovered from each sample's orientation (the
IMUPLUS heading offset does not change phi) and the period is the mean spacing of its upward zero crossings
(linearly interpolated) over at least 3 full cycles. Compared with the paper's planar model (Eq. 2 linearised,
R = 0.35 m, a = 0.15 m, alpha = tilt) and with twin.model.dynamics' 3D model (linearised about phi = 0).
"""
from __future__ import annotations

import math

import numpy as np

from twin.analysis.oscillation import extremes, fit_damped_oscillation, period_from_signal
from twin.errors import MeasurementError


def measure_period(tilt: float, *, ab: float = 1.35, amplitude: float = math.radians(3.0),
                   damping: float | None = None, holder: str = "cage", cycles: int = 4,
                   preset: str = "cad_1p04kg", seed: int = 0, gui: bool = False, scene_config=None,
                   ideal_imu: bool = False) -> dict:
    """Run the experiment; angles in radians. Returns the figures (see the module doc and `run`).

    "period_s" is read from the simulated IMU (realistic BNO055 by default, as the paper measured; its fusion
    filter shifts the apparent period by up to ~1 %); "state_period_s" from the object's true state (the twin's
    physics)."""
    from twin.model.dynamics import RockingModel, planar_period
    from twin.model.geometry import load_preset
    from twin.model.kinematics import euler_from_rotation
    from twin.sim.scene import Scene
    from twin.sim.scene_config import HolderKind, SceneConfig
    from twin.sim.imu import SimImu, SimImuConfig, quat_to_matrix

    if not (math.isfinite(tilt) and math.radians(5) <= tilt <= math.radians(85)):
        raise ValueError(f"tilt-deg must be within 5..85 deg, got {math.degrees(tilt):.6g}")
    if not (math.isfinite(amplitude) and math.radians(0.2) <= amplitude <= math.radians(20)):
        raise ValueError(f"amplitude-deg must be within 0.2..20 deg, got {math.degrees(amplitude):.6g}")
    if not (isinstance(cycles, int) and 3 <= cycles <= 50):
        raise ValueError(f"cycles must be an integer in 3..50, got {cycles!r}")
    if damping is not None and not (math.isfinite(damping) and damping >= 0):
        raise ValueError(f"damping must be a number >= 0 N m s/rad, got {damping!r}")
    obj = load_preset(preset)
    obj.geometry.check_ab(ab)
    hee = ab * math.cos(tilt)
    base = scene_config or SceneConfig()
    changes = dict(preset=preset, ab=ab, holder=holder, gui=gui)
    if damping is not None:
        changes["damping"] = damping
    cfg = base.with_(**changes)
    model = RockingModel(obj, ab, hee, damping=cfg.damping)
    t3d = model.linearised_period()
    model.linearised_damped()  # a damper at or above critical cannot rock: refuse before simulating
    with Scene(cfg) as scene:
        conf = scene.reset_rest([0.0, 0.0, hee + scene.rim_floor_offset], amplitude, 0.0)
        sensor = SimImu(SimImuConfig.ideal(seed=seed) if ideal_imu else SimImuConfig(seed=seed))
        imu = scene.attach_imu(sensor)  # read as a twin.robot.interfaces.Imu, after every step
        samples = []
        duration = (cycles + 1.25) * t3d * 1.15
        max_rod_offset = 0.0
        n = int(round(duration / scene.time_step))
        st_t, st_phi = [], []
        for k in range(n):
            scene.step()
            samples.extend(imu.samples())
            if k % 10 == 0:
                max_rod_offset = max(max_rod_offset, scene.rod_offset_in_cage())
            st_t.append(scene.time)
            st_phi.append(scene.euler()[2])
        imu.close()
        apex_drift = float(np.linalg.norm(scene.apex_world() - conf.apex))
        clearance = scene.cage_clearance
    r_bs = sensor.r_body_sensor
    ts = np.array([s.t_host for s in samples])
    phis = np.array([euler_from_rotation(quat_to_matrix(s.quat) @ r_bs.T)[2] for s in samples])
    # the realistic IMU's fusion reads phi with an offset and a slow drift (its residual accelerometer offset
    # tilts the fused orientation; ~0.6 deg measured) while the damped swing shrinks towards it: fit a damped
    # oscillation with offset and drift to the whole record instead of timing zero crossings
    lin = model.linearised_damped()
    try:
        _, used = period_from_signal(ts, phis - float(np.median(phis)), 3)
        state_period, _ = period_from_signal(np.array(st_t), np.array(st_phi), 3)
    except MeasurementError as exc:
        decay = lin["decay_per_rock"]
        raise MeasurementError(
            f"the swing dies out before 3 full cycles ({exc}): with damping {cfg.damping:g} N m s/rad the 3D model "
            f"keeps {decay:.3f} of the amplitude per rock ({decay ** 6:.1e} after 3 cycles); use less damping "
            f"(the scene's calibrated default keeps about 0.7 per rock) or a larger release amplitude") from None
    fit = fit_damped_oscillation(ts, phis, t3d)
    period = fit["period"]
    ext = np.abs(extremes(phis))
    ratios = ext[1:] / ext[:-1] if len(ext) > 1 else np.array([])
    return {
        "period_s": period,
        "planar_model_period_s": planar_period(tilt, 0.35, 0.15),
        "model3d_period_s": t3d,
        "model3d_damped_period_s": lin["damped_period"],
        "model3d_decay_per_rock": lin["decay_per_rock"],
        "period_error_vs_3d": period / lin["damped_period"] - 1.0,
        "fit_decay_per_rock": fit["decay_per_rock"],
        "fit_rms_residual_deg": math.degrees(fit["rms_residual"]),
        "imu_phi_offset_deg": math.degrees(fit["offset"]),
        "state_period_s": state_period,
        "state_period_error_vs_3d": state_period / lin["damped_period"] - 1.0,
        "ideal_imu": bool(ideal_imu),
        "tilt_deg": math.degrees(tilt),
        "ab_m": ab,
        "hee_m": hee,
        "amplitude_deg": math.degrees(amplitude),
        "holder": str(cfg.holder),
        "damping_Nms_per_rad": cfg.damping,
        "cycles": used,
        "imu_samples": len(samples),
        # "per rock" = one half-period swing; mean over the first 4 swings (as benchmarks/bench_twin.py calibrates)
        "decay_per_rock": float(np.mean(ratios[:4])) if len(ratios) else float("nan"),
        "decay_ratios": [round(float(v), 4) for v in ratios],
        "first_extremes_deg": [round(math.degrees(v), 4) for v in ext[:6]],
        "max_rod_offset_m": max_rod_offset if cfg.holder is HolderKind.CAGE else 0.0,
        "cage_clearance_m": clearance,
        "apex_drift_m": apex_drift,
        "preset": preset,
    }


__all__ = ["measure_period"]
