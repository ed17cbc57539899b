"""One trial as an MCAP file, for Foxglove: typed channels over the trial's time.

Messages are JSON with a JSON Schema per channel. The geometric channels use Foxglove's
well-known schemas by name (``foxglove.PoseInFrame``, ``foxglove.PosesInFrame``,
``foxglove.SceneUpdate``), so Foxglove draws them in its 3D panel; those are in metres in
the ``table`` frame (x along the insertion axis, z up), as Foxglove expects. The console's
own channels keep the console's units in their field names (kPa, mm, deg), for the Plot
panel. Every stored sample is also one ``/trial/sample`` message, so nothing recorded is
left out.

Time: a sample's log time is the trial's start (UTC) plus its rig time since the trial's
first sample (the simulator's virtual clock on the bench).

| topic | schema | what |
| --- | --- | --- |
| /tip/measured | foxglove.PoseInFrame | each measured tip pose |
| /tip/predicted | foxglove.PoseInFrame | each predicted pose of the plan, at its step |
| /pressure/commanded | catheter.Pressures | each command, kPa per chamber |
| /pressure/measured | catheter.Pressures | each reading, kPa per chamber |
| /stage | catheter.Stage | the stage position, mm |
| /plan | foxglove.PosesInFrame | the whole predicted path, once, at the start |
| /target | foxglove.PoseInFrame | the target, once, at the start |
| /phantom | foxglove.SceneUpdate | the atrium phantom's wall and target triangles, once |
| /trial/sample | catheter.TrialSample | every stored sample, as stored |
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from controllers.phantom import Phantom
from hardware.version import software_version
from server.db.tables import TrialRow, TrialSampleRow

FRAME = "table"
MM = 1e-3  # Foxglove's geometry is in metres
WALL_RGBA = {"r": 0.92, "g": 0.67, "b": 0.67, "a": 0.55}
TARGET_RGBA = {"r": 0.98, "g": 0.78, "b": 0.16, "a": 1.0}

_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"}}

SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": {
        "type": "object", "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                                         "pose": _POSE}},
    "foxglove.PosesInFrame": {
        "type": "object", "properties": {"timestamp": _TIME, "frame_id": {"type": "string"},
                                         "poses": {"type": "array", "items": _POSE}}},
    "foxglove.SceneUpdate": {
        "type": "object", "properties": {
            "deletions": {"type": "array"},
            "entities": {"type": "array", "items": {"type": "object", "properties": {
                "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
                "lifetime": _TIME, "frame_locked": {"type": "boolean"},
                "metadata": {"type": "array"},
                "triangles": {"type": "array", "items": {"type": "object", "properties": {
                    "pose": _POSE, "points": {"type": "array", "items": _VEC3},
                    "color": _COLOR, "colors": {"type": "array"},
                    "indices": {"type": "array", "items": {"type": "integer"}}}}},
                "texts": {"type": "array", "items": {"type": "object", "properties": {
                    "pose": _POSE, "billboard": {"type": "boolean"},
                    "font_size": {"type": "number"}, "scale_invariant": {"type": "boolean"},
                    "color": _COLOR, "text": {"type": "string"}}}},
                **{k: {"type": "array"} for k in ("arrows", "cubes", "spheres", "cylinders",
                                                   "lines", "models")}}}}}},
    "catheter.Pressures": {
        "type": "object", "properties": {
            "timestamp": _TIME, "phase": {"type": "string"},
            "pressures_kpa": {"type": "array", "items": {"type": "number"}}}},
    "catheter.Stage": {
        "type": "object", "properties": {"timestamp": _TIME, "stage_mm": {"type": "number"}}},
    "catheter.TrialSample": {
        "type": "object", "properties": {
            "timestamp": _TIME, "trial_id": {"type": "integer"}, "seq": {"type": "integer"},
            "time_s": {"type": "number"}, "phase": {"type": "string"},
            "stage_mm": {"type": ["number", "null"]},
            "commanded_kpa": {"type": "array", "items": {"type": "number"}},
            "measured_kpa": {"type": ["array", "null"], "items": {"type": "number"}},
            **{f"{kind}_{c}": {"type": ["number", "null"]} for kind in ("predicted", "measured")
               for c in ("x_mm", "y_mm", "theta_deg")}}},
}

TOPICS: dict[str, str] = {
    "/tip/measured": "foxglove.PoseInFrame", "/tip/predicted": "foxglove.PoseInFrame",
    "/pressure/commanded": "catheter.Pressures", "/pressure/measured": "catheter.Pressures",
    "/stage": "catheter.Stage", "/plan": "foxglove.PosesInFrame",
    "/target": "foxglove.PoseInFrame", "/phantom": "foxglove.SceneUpdate",
    "/trial/sample": "catheter.TrialSample",
}


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _pose(x_mm: float, y_mm: float, theta_deg: float | None, z_mm: float = 0.0) -> dict:
    half = math.radians(theta_deg or 0.0) / 2.0
    return {"position": {"x": x_mm * MM, "y": y_mm * MM, "z": z_mm * MM},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}}


def _phantom_update(phantom: Phantom, ns: int) -> dict:
    vertices, faces = phantom.mesh()
    identity = _pose(0.0, 0.0, 0.0)
    triangles = [{"pose": identity, "color": WALL_RGBA, "colors": [],
                  "points": [{"x": float(x) * MM, "y": float(y) * MM, "z": float(z) * MM}
                             for x, y, z in vertices],
                  "indices": [int(i) for i in faces.ravel()]}]
    texts = []
    for t in phantom.targets:
        corners = phantom.target_triangle_mm(t)
        triangles.append({"pose": identity, "color": TARGET_RGBA, "colors": [], "indices": [],
                          "points": [{"x": float(x) * MM, "y": float(y) * MM, "z": 0.0003}
                                     for x, y in corners]})
        cx, cy = corners.mean(axis=0)
        texts.append({"pose": _pose(float(cx), float(cy), 0.0, 4.0), "billboard": True,
                      "font_size": 14.0, "scale_invariant": True,
                      "color": {"r": 0.1, "g": 0.1, "b": 0.1, "a": 1.0}, "text": f"T{t.id}"})
    entity = {"timestamp": _stamp(ns), "frame_id": FRAME, "id": "phantom",
              "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": True, "metadata": [],
              "triangles": triangles, "texts": texts,
              **{k: [] for k in ("arrows", "cubes", "spheres", "cylinders", "lines", "models")}}
    return {"deletions": [], "entities": [entity]}


def _sample_record(trial_id: int, s: TrialSampleRow, ns: int) -> dict:
    return {"timestamp": _stamp(ns), "trial_id": trial_id, "seq": s.seq, "time_s": s.time_s,
            "phase": s.phase, "stage_mm": s.stage_mm,
            "commanded_kpa": list(s.commanded_kpa or []),
            "measured_kpa": None if s.measured_kpa is None else list(s.measured_kpa),
            **{f"{kind}_{c}": getattr(s, f"{kind}_{c}") for kind in ("predicted", "measured")
               for c in ("x_mm", "y_mm", "theta_deg")}}


def _messages(trial: TrialRow, phantom: Phantom) -> Iterable[tuple[str, int, dict]]:
    """(topic, log time ns, message) in time order."""
    start_ns = int(trial.started_at.timestamp() * 1e9)
    samples = list(trial.samples)
    t0 = samples[0].time_s if samples else 0.0
    yield "/phantom", start_ns, _phantom_update(phantom, start_ns)
    yield "/target", start_ns, {"timestamp": _stamp(start_ns), "frame_id": FRAME, "pose": _pose(
        trial.target_x_mm, trial.target_y_mm, trial.target_theta_deg)}
    plan = [s for s in samples if s.predicted_x_mm is not None and s.predicted_y_mm is not None]
    yield "/plan", start_ns, {"timestamp": _stamp(start_ns), "frame_id": FRAME, "poses": [
        _pose(s.predicted_x_mm, s.predicted_y_mm, s.predicted_theta_deg) for s in plan]}
    for s in samples:
        ns = start_ns + int(round((s.time_s - t0) * 1e9))
        stamp = _stamp(ns)
        yield "/trial/sample", ns, _sample_record(trial.id, s, ns)
        if s.measured_x_mm is not None and s.measured_y_mm is not None:
            yield "/tip/measured", ns, {"timestamp": stamp, "frame_id": FRAME, "pose": _pose(
                s.measured_x_mm, s.measured_y_mm, s.measured_theta_deg)}
        if s.predicted_x_mm is not None and s.predicted_y_mm is not None:
            yield "/tip/predicted", ns, {"timestamp": stamp, "frame_id": FRAME, "pose": _pose(
                s.predicted_x_mm, s.predicted_y_mm, s.predicted_theta_deg)}
        if s.commanded_kpa:
            yield "/pressure/commanded", ns, {"timestamp": stamp, "phase": s.phase,
                                              "pressures_kpa": list(s.commanded_kpa)}
        if s.measured_kpa:
            yield "/pressure/measured", ns, {"timestamp": stamp, "phase": s.phase,
                                             "pressures_kpa": list(s.measured_kpa)}
        if s.stage_mm is not None:
            yield "/stage", ns, {"timestamp": stamp, "stage_mm": s.stage_mm}


def write_trial_mcap(trial: TrialRow, phantom: Phantom, out: IO[bytes]) -> None:
    """Write `trial` (with its samples loaded) and the phantom to `out` as MCAP."""
    writer = Writer(out, compression=CompressionType.ZSTD)
    writer.start(profile="", library=f"catheter-console {software_version()}")
    schema_ids = {name: writer.register_schema(name, "jsonschema",
                                               json.dumps(schema).encode())
                  for name, schema in SCHEMAS.items()}
    channels = {topic: writer.register_channel(topic, "json", schema_ids[schema])
                for topic, schema in TOPICS.items()}
    writer.add_metadata("trial", {
        "trial_id": str(trial.id), "controller": trial.controller,
        "model_id": str(trial.model_id), "model_hash": trial.model_hash or "",
        "status": trial.status, "experiment": trial.experiment or "",
        "position_error_mm": str(trial.position_error_mm),
        "orientation_error_deg": str(trial.orientation_error_deg),
        "stage_offset_mm": str(trial.stage_offset_mm), "seed": str(trial.seed),
        "plant_config_hash": trial.plant_config_hash or "",
        "software_version": trial.software_version, "operator": trial.operator,
        "provenance": json.dumps(trial.provenance)})
    sequence: dict[str, int] = {}
    for topic, ns, message in _messages(trial, phantom):
        sequence[topic] = sequence.get(topic, -1) + 1
        writer.add_message(channels[topic], log_time=ns, publish_time=ns,
                           sequence=sequence[topic], data=json.dumps(message).encode())
    writer.finish()
