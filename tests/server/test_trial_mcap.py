"""GET /trials/{id}/export.mcap: read back with the mcap reader, every sample is there."""

from __future__ import annotations

import io
import json
import math

import pytest
from mcap.reader import make_reader
from test_api import run_trial

from controllers.phantom import load_phantom

API = "/api/v1"


def read_mcap(data: bytes) -> tuple[dict[str, list[dict]], dict[str, str], dict]:
    reader = make_reader(io.BytesIO(data))
    by_topic: dict[str, list[dict]] = {}
    schemas: dict[str, str] = {}
    for schema, channel, message in reader.iter_messages():
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        schemas[channel.topic] = schema.name
        by_topic.setdefault(channel.topic, []).append(json.loads(message.data))
    metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return by_topic, schemas, metadata


def test_a_trial_exports_as_mcap_with_typed_channels_and_every_sample(ready):
    console, _, _ = ready
    trial_id = run_trial(console, target={"x_mm": 58.0, "y_mm": 4.0, "theta_deg": 5.0}
                         )["result"]["trial_id"]
    r = console.client.get(f"{API}/trials/{trial_id}/export.mcap")
    assert r.status_code == 200 and r.headers["content-type"] == "application/octet-stream"
    assert f'filename="trial-{trial_id}.mcap"' in r.headers["content-disposition"]
    by_topic, schemas, metadata = read_mcap(r.content)
    samples = console.client.get(f"{API}/trials/{trial_id}").json()["samples"]

    assert [m["seq"] for m in by_topic["/trial/sample"]] == [s["seq"] for s in samples]
    assert [m["phase"] for m in by_topic["/trial/sample"]] == [s["phase"] for s in samples]
    measured = [s for s in samples if s["measured_pose"]]
    assert len(by_topic["/tip/measured"]) == len(measured)
    first = by_topic["/tip/measured"][0]["pose"]
    assert first["position"]["x"] == pytest.approx(measured[0]["measured_pose"]["x_mm"] / 1e3)
    half = math.radians(measured[0]["measured_pose"]["theta_deg"]) / 2
    assert first["orientation"]["z"] == pytest.approx(math.sin(half))
    predicted = [s for s in samples if s["predicted_pose"]]
    assert len(by_topic["/tip/predicted"]) == len(predicted) > 0
    assert len(by_topic["/plan"][0]["poses"]) == len(predicted)
    commanded = [s["commanded_kpa"] for s in samples if s["commanded_kpa"]]
    assert [m["pressures_kpa"] for m in by_topic["/pressure/commanded"]] == commanded
    assert [m["pressures_kpa"] for m in by_topic["/pressure/measured"]] == \
        [s["measured_kpa"] for s in samples if s["measured_kpa"]]
    assert [m["stage_mm"] for m in by_topic["/stage"]] == [s["stage_mm"] for s in samples]
    (target,) = by_topic["/target"]
    assert target["pose"]["position"]["x"] == pytest.approx(0.058)

    (scene,) = by_topic["/phantom"]
    wall, *targets = scene["entities"][0]["triangles"]
    _, faces = load_phantom().mesh()
    assert len(wall["indices"]) == 3 * len(faces) and len(targets) == 5
    assert [t["text"] for t in scene["entities"][0]["texts"]] == [f"T{i}" for i in range(1, 6)]

    assert schemas["/tip/measured"] == "foxglove.PoseInFrame"
    assert schemas["/plan"] == "foxglove.PosesInFrame"
    assert schemas["/phantom"] == "foxglove.SceneUpdate"
    assert metadata["trial"]["trial_id"] == str(trial_id)
    assert metadata["trial"]["controller"] == "ssm"


def test_an_unknown_trial_is_404(ready):
    console, _, _ = ready
    r = console.client.get(f"{API}/trials/999/export.mcap")
    assert r.status_code == 404 and "999" in r.json()["detail"]
