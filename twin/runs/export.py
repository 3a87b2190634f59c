"""A run folder as an MCAP file for Foxglove (`rockwalk export RUN_DIR --mcap FILE`), written with the `mcap`
library in JSON encoding with Foxglove's well-known schema names, so the 3D, Plot, Raw Messages and Log panels
read it as they are. Every topic and frame is under a prefix (default: the run folder's name), so two runs --
a live run and its replay, a "real" run and its dry run -- open side by side in one Foxglove layout.

Channels (P = the prefix), one message per control period unless said:

    /P/tf              foxglove.FrameTransform   world -> P/tcp (the arm's tool), world -> P/object (the disk
                                                 centre and the body rotation: the truth when the run has it,
                                                 else the estimate), world -> P/object_est (the estimate: the
                                                 estimator's angles at the commanded apex)
    /P/object/pose     foxglove.PoseInFrame      the object's pose in "world" (as the P/object frame)
    /P/object_est/pose foxglove.PoseInFrame      the estimated object's pose
    /P/tcp/pose        foxglove.PoseInFrame      the tool's pose
    /P/apex/path       foxglove.PosesInFrame     the apex A' so far (a message per step zero)
    /P/signals         rockwalk.Signals          the numeric columns of signals.csv, angles also in degrees
                                                 (phi_deg, ...): Plot panel paths like /P/signals.est_phi_deg
    /P/events          foxglove.Log              events.jsonl, one Log message per event (the event's JSON)

Time: the run's clock (s) as the log time, from the Unix epoch (a run's t is seconds since its start; Foxglove
shows both runs from 1970-01-01 00:00:00, so they line up by their own clocks).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from twin.model.kinematics import ConeKinematics, body_rotation
from twin.runs.folder import RunFolder

_TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                          "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VEC = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VEC, "orientation": _QUAT}}

#: the JSON schemas (Foxglove's field names and types, https://docs.foxglove.dev/docs/sdk/schemas)
SCHEMAS = {
    "foxglove.FrameTransform": {"title": "foxglove.FrameTransform", "type": "object", "properties": {
        "timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": _VEC, "rotation": _QUAT}},
    "foxglove.PoseInFrame": {"title": "foxglove.PoseInFrame", "type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}},
    "foxglove.PosesInFrame": {"title": "foxglove.PosesInFrame", "type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "poses": {"type": "array", "items": _POSE}}},
    "foxglove.Log": {"title": "foxglove.Log", "type": "object", "properties": {
        "timestamp": _TIME, "level": {"type": "integer", "description": "1 DEBUG 2 INFO 3 WARNING 4 ERROR 5 FATAL"},
        "message": {"type": "string"}, "name": {"type": "string"}, "file": {"type": "string"},
        "line": {"type": "integer"}}},
}
WORLD = "world"
ANGLES = ("est_phi", "est_theta", "est_psi", "true_phi", "true_theta", "true_psi", "meas_phi", "meas_theta",
          "amplitude", "arrival")


def _time(t: float) -> dict:
    ns = max(int(round(t * 1e9)), 0)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _quat(rot: np.ndarray) -> dict:
    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    return {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}


def _vec(p) -> dict:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def _signals_schema(columns: list[str]) -> dict:
    return {"title": "rockwalk.Signals", "type": "object", "description": "one row of signals.csv (SI, rad; *_deg: "
            "the angle in degrees)", "properties": {c: {"type": "number"} for c in columns}}


def export_mcap(run_dir: str | Path, path: str | Path, prefix: str | None = None) -> dict:
    """Write the run folder's MCAP (module doc); returns {topic: message count}."""
    from mcap.writer import CompressionType, Writer

    run = RunFolder(run_dir)
    s = run.signals
    t = np.asarray(s.get("t", []), dtype=float)
    if len(t) == 0:
        raise ValueError(f"{run.path}: signals.csv has no rows: nothing to export")
    p = (prefix if prefix is not None else run.path.resolve().name).strip("/")
    if not p or any(c in p for c in " #+"):
        raise ValueError(f"--prefix must be a non-empty topic name without spaces, got {prefix!r}")
    numeric = [c for c, v in s.items() if isinstance(v, np.ndarray)]
    deg = [c for c in ANGLES if c in s]
    sig_cols = numeric + [f"{c}_deg" for c in deg]
    gait = run.config.get("gait", {})
    ab, hee = float(gait.get("ab", 1.35)), float(gait.get("hee", 1.26))
    from twin.model.geometry import load_preset

    kin = ConeKinematics(load_preset(str(run.config.get("scene", {}).get("preset", "cad_1p04kg"))).geometry, ab)
    truth = all(f"true_{k}" in s for k in ("phi", "theta", "psi", "centre_x", "centre_y", "apex_z"))
    counts: dict[str, int] = {}
    out = Path(path)
    with open(out, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="", library="rockwalk-twin")
        sid = {name: w.register_schema(name=name, encoding="jsonschema", data=json.dumps(sch).encode())
               for name, sch in SCHEMAS.items()}
        sid["rockwalk.Signals"] = w.register_schema(name="rockwalk.Signals", encoding="jsonschema",
                                                    data=json.dumps(_signals_schema(sig_cols)).encode())
        topics = {"tf": "foxglove.FrameTransform", "object/pose": "foxglove.PoseInFrame",
                  "object_est/pose": "foxglove.PoseInFrame", "tcp/pose": "foxglove.PoseInFrame",
                  "apex/path": "foxglove.PosesInFrame", "signals": "rockwalk.Signals", "events": "foxglove.Log"}
        ch = {k: w.register_channel(topic=f"/{p}/{k}", message_encoding="json", schema_id=sid[v],
                                    metadata={"run": str(run.path.name)}) for k, v in topics.items()}
        seq = {k: 0 for k in ch}

        def put(key: str, tt: float, msg: dict) -> None:
            ns = max(int(round(tt * 1e9)), 0)
            w.add_message(channel_id=ch[key], log_time=ns, publish_time=ns, sequence=seq[key],
                          data=json.dumps(msg, allow_nan=False).encode())
            seq[key] += 1

        zeros = sorted(float(e.get("t_zero", e["t"])) for e in run.events_of("zero_velocity"))
        apex_path: list[dict] = []
        zi = 0
        for i in range(len(t)):
            ti = float(t[i])
            stamp = _time(ti)
            poses = {}
            if all(f"tcp_{k}" in s for k in ("x", "y", "z", "rx", "ry", "rz")):
                rv = [s[f"tcp_r{k}"][i] for k in "xyz"]
                pos = [s[f"tcp_{k}"][i] for k in "xyz"]
                if np.all(np.isfinite(rv)) and np.all(np.isfinite(pos)):
                    poses["tcp"] = (np.array(pos), Rotation.from_rotvec(rv).as_matrix())
            est = None
            ang = [s.get(f"est_{k}", np.full(len(t), math.nan))[i] for k in ("psi", "phi")]
            apex = [s.get(f"apex_cmd_{k}", np.full(len(t), math.nan))[i] for k in "xy"]
            if all(math.isfinite(x) for x in ang + apex):
                try:
                    c = kin.configuration(np.array([apex[0], apex[1], hee]), float(ang[0]), float(ang[1]))
                    est = (c.disk_centre, c.rotation)
                    poses["object_est"] = est
                except ValueError:
                    pass
            if truth:
                rot = body_rotation(float(s["true_psi"][i]), float(s["true_theta"][i]), float(s["true_phi"][i]))
                apex_w = np.array([s["true_apex_x"][i], s["true_apex_y"][i], s["true_apex_z"][i]])
                centre = apex_w - rot @ kin.apex_body
                if np.all(np.isfinite(centre)) and np.all(np.isfinite(rot)):
                    poses["object"] = (centre, rot)
            elif est is not None:
                poses["object"] = est
            for name, (pos, rot) in poses.items():
                put("tf", ti, {"timestamp": stamp, "parent_frame_id": WORLD, "child_frame_id": f"{p}/{name}",
                               "translation": _vec(pos), "rotation": _quat(rot)})
                put(f"{name}/pose", ti, {"timestamp": stamp, "frame_id": WORLD,
                                         "pose": {"position": _vec(pos), "orientation": _quat(rot)}})
            row = {}
            for c in numeric:
                v = float(s[c][i])
                row[c] = v if math.isfinite(v) else None
            for c in deg:
                v = float(s[c][i])
                row[f"{c}_deg"] = math.degrees(v) if math.isfinite(v) else None
            put("signals", ti, row)
            while zi < len(zeros) and zeros[zi] <= ti:
                ax = s.get("true_apex_x" if truth else "apex_cmd_x")
                ay = s.get("true_apex_y" if truth else "apex_cmd_y")
                if ax is not None and math.isfinite(ax[i]) and math.isfinite(ay[i]):
                    apex_path.append({"position": _vec((ax[i], ay[i], 0.0)),
                                      "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})
                    put("apex/path", ti, {"timestamp": stamp, "frame_id": WORLD, "poses": list(apex_path)})
                zi += 1
        levels = {"fault": 4, "warning": 3}
        for e in run.events:
            te = float(e.get("t", 0.0) or 0.0)
            put("events", te, {"timestamp": _time(te), "level": levels.get(e.get("event"), 2),
                               "message": json.dumps(e, allow_nan=False), "name": str(e.get("event", "")),
                               "file": "events.jsonl", "line": 0})
        w.finish()
    for k, n in seq.items():
        counts[f"/{p}/{k}"] = n
    return counts


__all__ = ["SCHEMAS", "export_mcap"]
