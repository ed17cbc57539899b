"""The API's contract at its edges (issue 13): no request gives a 500, every error has the
documented body, job parameters are checked when submitted, and the OpenAPI document says
what is sent. On the fake rig and SQLite; tests/server/test_api_fuzz.py fuzzes the same
contract from the document.
"""

from __future__ import annotations

import http.client
import json
import logging
from datetime import UTC, datetime, timedelta

import pytest
from live_console import live_console
from server_fakes import FakeToolkit

from hardware.dataset import MANIFEST_NAME
from hardware.errors import DeviceError
from server.api.deps import operator_text
from server.api.schemas import ErrorPublic
from server.api.schemas.catalog import MAX_COLLECT_SAMPLES, MAX_TRIAL_SAMPLES
from server.api.schemas.common import DB_INT_MAX
from server.errors import HeaderError

API = "/api/v1"
TOO_BIG = DB_INT_MAX + 1  # 2**63
CSV_HEADER = b"trial,p1_cmd_kpa,p2_cmd_kpa,x_mm,y_mm,theta_deg\n"
CSV_ROWS = b"0,1,2,60,1,2\n0,2,1,61,2,3\n1,1,1,60,0,0\n1,3,2,62,1,1\n"


def assert_error_body(r, status: int, error: str | None = None) -> dict:
    assert r.status_code == status, r.text
    body = r.json()
    assert set(body) == set(ErrorPublic.model_fields), body
    if error is not None:
        assert body["error"] == error, body
    return body


@pytest.mark.parametrize("method, url", [
    ("GET", f"jobs/{TOO_BIG}"), ("POST", f"jobs/{TOO_BIG}/cancel"),
    ("GET", f"trials/{TOO_BIG}"), ("GET", f"trials/{TOO_BIG}/samples.csv"),
    ("GET", f"models/{TOO_BIG}"), ("POST", f"models/{TOO_BIG}/activate"),
    ("DELETE", f"models/{TOO_BIG}"), ("GET", f"datasets/{TOO_BIG}"),
    ("GET", f"jobs?offset={TOO_BIG}"), ("GET", f"trials?offset={TOO_BIG}"),
    ("GET", f"trials?model_id={TOO_BIG}"), ("GET", f"trials/export.csv?model_id={TOO_BIG}"),
])
def test_integers_beyond_the_store_are_422_naming_the_parameter(console_app, method, url):
    r = console_app.client.request(method, f"{API}/{url}", headers=console_app.headers)
    body = assert_error_body(r, 422, "ValidationError")
    assert str(DB_INT_MAX) in body["detail"]
    assert console_app.client.get(f"{API}/health").status_code == 200


@pytest.mark.parametrize("path, body, field", [
    ("jobs", {"target": {"x_mm": 60.0, "y_mm": 0.0}, "controller": "ssm",
              "model_id": TOO_BIG}, "model_id"),
    ("datasets/collect", {"trial_sizes": [5], "seed": 2**64}, "seed"),
    ("models/train", {"dataset_id": 1, "kind": "ssm", "seed": 2**64}, "seed"),
    ("models/train", {"dataset_id": TOO_BIG, "kind": "ssm"}, "dataset_id"),
    ("experiments", {"experiment": "exp1", "seed": TOO_BIG}, "seed"),
    ("datasets/collect", {"trial_sizes": [0]}, "trial_sizes.0"),
    ("datasets/collect", {"trial_sizes": [-5]}, "trial_sizes.0"),
    ("datasets/collect", {"trial_sizes": [30, 1]}, "trial_sizes.1"),
    ("datasets/collect", {"trial_sizes": [10**9]}, "trial_sizes.0"),
    ("datasets/collect", {"trial_sizes": [MAX_TRIAL_SAMPLES] * 5}, str(MAX_COLLECT_SAMPLES)),
    ("models/train", {"dataset_id": 1, "kind": "ssm", "preset": "no-such-preset"}, "preset"),
    ("experiments", {"experiment": "exp1", "controllers": []}, "controllers"),
    ("experiments", {"experiment": "exp1", "controllers": ["ssm", "ssm"]}, "twice"),
    ("datasets/collect", {"name": ".."}, "name"),
    ("models/train", {"dataset_id": 1, "kind": "ssm", "name": "."}, "name"),
])
def test_job_parameters_are_checked_when_submitted(ready, path, body, field):
    console, _, _ = ready
    jobs_before = console.client.get(f"{API}/jobs").json()["total"]
    r = console.post(f"{API}/{path}", json=body)
    assert field in assert_error_body(r, 422, "ValidationError")["detail"]
    assert console.client.get(f"{API}/jobs").json()["total"] == jobs_before  # none queued


def test_the_collection_limits_are_accepted_up_to_the_maximum(console_app):
    r = console_app.post(f"{API}/datasets/collect",
                         json={"trial_sizes": [2, MAX_TRIAL_SAMPLES], "seed": DB_INT_MAX})
    assert r.status_code == 202, r.text
    console_app.post(f"{API}/jobs/{r.json()['id']}/cancel")


def test_training_presets_are_the_controllers_presets():
    from typing import get_args

    from controllers.training import PRESETS
    from server.api.schemas.common import TrainingPreset

    assert set(get_args(TrainingPreset)) == set(PRESETS)


def test_times_without_a_zone_are_taken_as_utc(ready):
    console, _, _ = ready
    r = console.post(f"{API}/jobs", json=console.trial_body())
    console.wait_job(r.json()["id"])
    started = datetime.fromisoformat(console.client.get(f"{API}/trials").json()["items"][0]
                                     ["started_at"]).astimezone(UTC)
    before = (started - timedelta(minutes=1)).replace(tzinfo=None)
    queries = {
        started.date().isoformat(): 1,  # a date: midnight UTC
        (started.date() + timedelta(days=1)).isoformat(): 0,
        before.isoformat(timespec="seconds"): 1,  # a local-looking time: UTC
        (before + timedelta(minutes=2)).isoformat(timespec="seconds"): 0,
    }
    for since, expected in queries.items():
        r = console.client.get(f"{API}/trials", params={"since": since})
        assert r.status_code == 200 and r.json()["total"] == expected, (since, r.text)
    r = console.client.get(f"{API}/trials", params={"until": "9999-12-31T23:00:00-05:00"})
    assert "outside the years" in assert_error_body(r, 422, "QueryError")["detail"]


@pytest.mark.parametrize("body, reason", [
    (CSV_HEADER + b"0,1,2,\xff,4,5\n", "line 2: byte 0xff is not UTF-8"),
    (CSV_HEADER + b"0,1,2," + b"1" * 140_000 + b",4,5\n", "line 2: malformed CSV: field larger"),
    (CSV_HEADER + CSV_ROWS + b'1,1,2,3,4,"5\n', "line 6: malformed CSV: unexpected end"),
    (CSV_HEADER + b"0,1,2,1e999,4,5\n0,1,2,3,4,5\n", "non-finite"),
    (CSV_HEADER + b"0,1,2," + b"x" * 500 + b",4,5\n", "..."),
])
def test_a_bad_csv_is_422_naming_the_upload_and_line(console_app, body, reason):
    r = console_app.post(f"{API}/datasets/import", params={"name": "lab", "filename": "run7.csv"},
                         content=body, headers={"Content-Type": "text/csv"})
    detail = assert_error_body(r, 422, "DatasetError")["detail"]
    assert detail.startswith("run7.csv") and reason in detail, detail
    assert "/tmp" not in detail and len(detail) < 300
    assert console_app.client.get(f"{API}/datasets").json() == []


def test_a_csv_with_a_byte_order_mark_imports_and_records_the_uploaded_name(console_app):
    for name, params, origin in (("bom", {"filename": "lab 2024.csv"}, "lab 2024.csv"),
                                 ("plain", {}, "plain.csv")):
        r = console_app.post(f"{API}/datasets/import", params={"name": name, **params},
                             content=b"\xef\xbb\xbf" + CSV_HEADER + CSV_ROWS)
        assert r.status_code == 201, r.text
        assert r.json()["n_samples"] == 4 and r.json()["n_trials"] == 2
        registry = console_app.state.registry
        folder = registry.artifact_path(registry.get_dataset(r.json()["id"]))
        assert json.loads((folder / MANIFEST_NAME).read_text())["imported_from"] == origin


@pytest.mark.parametrize("params, field", [
    ({"name": "."}, "name"), ({"name": ".."}, "name"), ({"name": ".hidden"}, "name"),
    ({"name": "a/b"}, "name"), ({"name": "a\\b"}, "name"),
    ({"name": "x", "input_columns": "p1\x00"}, "input_columns"),  # a NUL: no argument
    ({"name": "x", "state_columns": "x_mm\n"}, "state_columns"),
    ({"name": "x", "filename": "a\x00.csv"}, "filename"),
])
def test_import_names_and_arguments_that_could_escape_are_refused(console_app, params, field):
    r = console_app.post(f"{API}/datasets/import", params=params,
                         content=CSV_HEADER + CSV_ROWS)
    assert field in assert_error_body(r, 422, "ValidationError")["detail"]
    data_dir = console_app.state.registry.data_dir
    assert not list(data_dir.rglob(MANIFEST_NAME))


def test_starlettes_own_errors_have_the_console_body(console_app):
    client = console_app.client
    for url in ("/nope", f"{API}/nope", "/dashboard/nope.js"):
        assert "no such path" in assert_error_body(client.get(url), 404, "NotFound")["detail"]
    for method, url, allowed in (("PUT", f"{API}/estop", "GET, HEAD, POST"),
                                 ("PATCH", f"{API}/models/1", "DELETE, GET, HEAD"),
                                 ("DELETE", f"{API}/health", "GET, HEAD")):
        r = client.request(method, url)
        assert_error_body(r, 405, "MethodNotAllowed")
        assert r.headers["allow"] == allowed, (url, r.headers)
    json_headers = {**console_app.headers, "Content-Type": "application/json"}
    for body in (b"[" * 100_000, b'{"seed": ' + b"9" * 5000 + b"}"):
        r = client.post(f"{API}/datasets/collect", content=body, headers=json_headers)
        assert "could not be parsed" in assert_error_body(r, 400, "BadRequest")["detail"]
    assert client.get(f"{API}/health").status_code == 200


def test_a_bug_is_a_500_with_a_logged_request_id_and_the_connection_stays_open(
        tmp_path, monkeypatch, caplog):
    with live_console(tmp_path, scene_enabled=False) as live:
        def broken(*_args, **_kwargs):
            raise RuntimeError("a bug in the store")

        monkeypatch.setattr(live.state.registry, "list_datasets", broken)
        host, port = live.base_url.removeprefix("http://").split(":")
        conn = http.client.HTTPConnection(host, int(port), timeout=10)
        with caplog.at_level(logging.ERROR, logger="server.api.errors"):
            conn.request("GET", f"{API}/datasets")
            r = conn.getresponse()
            body = json.loads(r.read())
        socket = conn.sock
        assert r.status == 500 and body["error"] == "InternalError"
        assert set(body) == set(ErrorPublic.model_fields)
        assert r.getheader("X-Request-ID") == body["request_id"]
        assert body["request_id"] in body["detail"]
        logged = [rec for rec in caplog.records if body["request_id"] in rec.getMessage()]
        assert logged and logged[0].exc_info is not None
        conn.request("GET", f"{API}/health")  # the same keep-alive connection
        again = conn.getresponse()
        assert again.status == 200 and json.loads(again.read())["connected"] is True
        assert conn.sock is socket
        conn.close()


def test_x_operator_is_read_as_utf8(console_app):
    name = "Zoë 🚀 操作员"
    r = console_app.post(f"{API}/datasets/collect", json={"trial_sizes": [5]},
                         headers={"X-Operator": name.encode()})
    assert r.status_code == 202, r.text
    assert console_app.wait_job(r.json()["id"])["operator"] == name
    # TestClient re-encodes header bytes it cannot read as UTF-8, so bytes that are not
    # UTF-8 (as Starlette hands them over: Latin-1) go to the decoding itself.
    with pytest.raises(HeaderError, match="X-Operator is not UTF-8"):
        operator_text("op\xff\xfe")


def test_reset_with_nothing_latched_says_so_while_a_job_runs(held):
    job_id = held.start_held()
    held.state.worker.snapshot.update(estop_latched=True)  # a stale read from before
    r = held.post(f"{API}/estop/reset")
    assert "nothing to reset" in assert_error_body(r, 409, "ConflictError")["detail"]
    held.fakes.hold.set()
    assert held.wait_job(job_id)["state"] == "succeeded"


def test_a_job_that_fails_leaves_no_artifact_and_frees_its_name(tmp_path, monkeypatch):
    from server_fakes import running_console

    fakes = FakeToolkit()
    with running_console(tmp_path, fakes=fakes) as console:
        dataset_id = console.collect()
        registry = console.state.registry

        def save_then_fail(model, folder):
            fakes.save_model(model, folder)
            raise OSError("disk full")

        monkeypatch.setattr(registry, "_save_model", save_then_fail)
        body = {"dataset_id": dataset_id, "kind": "ssm", "name": "m1"}
        failed = console.wait_job(console.post(f"{API}/models/train", json=body).json()["id"])
        assert failed["state"] == "failed" and "disk full" in failed["error"]
        assert not (registry.models_dir / "m1").exists()
        monkeypatch.setattr(registry, "_save_model", fakes.save_model)
        again = console.wait_job(console.post(f"{API}/models/train", json=body).json()["id"])
        assert again["state"] == "succeeded", again

        console.session.fail_next(DeviceError("pump fault"))
        body = {"trial_sizes": [10], "name": "d1"}
        failed = console.wait_job(console.post(f"{API}/datasets/collect", json=body).json()["id"])
        assert failed["state"] == "failed" and not (registry.datasets_dir / "d1").exists()
        again = console.wait_job(console.post(f"{API}/datasets/collect", json=body).json()["id"])
        assert again["state"] == "succeeded", again


def test_the_openapi_document_says_what_is_sent(console_app):
    doc = console_app.client.get(f"{API}/openapi.json").json()
    schemas = doc["components"]["schemas"]
    assert "HTTPValidationError" not in schemas
    error_ref = {"$ref": "#/components/schemas/ErrorPublic"}
    for path, operations in doc["paths"].items():
        for method, op in operations.items():
            where = f"{method.upper()} {path}"
            responses = op["responses"]
            for code in ("400", "500", "503"):
                assert responses[code]["content"]["application/json"]["schema"] == error_ref
            takes_input = op.get("parameters") or op.get("requestBody")
            assert ("422" in responses) == bool(takes_input), where
            if "{" in path:
                assert "404" in responses, where
            if method in ("post", "delete") and path != f"{API}/estop":
                assert {"401", "403"} <= set(responses), where
    imports = doc["paths"][f"{API}/datasets/import"]["post"]
    assert imports["requestBody"]["content"]["text/csv"]["schema"] == {"type": "string"}
    sort = next(p for p in doc["paths"][f"{API}/trials"]["get"]["parameters"]
                if p["name"] == "sort")
    assert "-position_error_mm" in sort["schema"]["enum"]
    assert "409" in doc["paths"][f"{API}/estop/reset"]["post"]["responses"]
    assert "request_id" in schemas["ErrorPublic"]["properties"]
