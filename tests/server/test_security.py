"""Auth and exposure: loopback by default, a bearer token for changes, no wildcard CORS."""

from __future__ import annotations

import pytest
from server_fakes import TOKEN, make_settings, running_console

from hardware.errors import ConfigError
from server.app import create_app
from server.settings import is_loopback_host, load_settings

API = "/api/v1"
MUTATING = [
    ("post", "/jobs", {"target": {"x_mm": 58.0, "y_mm": 0.0}, "controller": "ssm"}),
    ("post", "/jobs/1/cancel", None),
    ("post", "/estop/reset", None),
    ("post", "/models/train", {"dataset_id": 1, "kind": "ssm"}),
    ("post", "/models/1/activate", None),
    ("delete", "/models/1", None),
    ("post", "/datasets/collect", {"trial_sizes": [10]}),
    ("post", "/experiments", {"experiment": "exp1"}),
]


def test_defaults_bind_loopback_without_a_token(tmp_path):
    settings = make_settings(tmp_path)
    assert settings.host == "127.0.0.1" and settings.is_loopback
    assert settings.api_token is None and not settings.token_required
    assert is_loopback_host("::1") and is_loopback_host("localhost")
    assert not is_loopback_host("0.0.0.0") and not is_loopback_host("192.168.1.5")


def test_serving_beyond_loopback_needs_a_strong_token(tmp_path):
    with pytest.raises(ConfigError, match="CATHETER_API_TOKEN"):
        create_app(make_settings(tmp_path, host="0.0.0.0"))
    with pytest.raises(ConfigError, match="at least 16"):
        create_app(make_settings(tmp_path, host="0.0.0.0", api_token="short"))
    with pytest.raises(ConfigError, match="required always"):
        create_app(make_settings(tmp_path, require_token_always=True))


@pytest.mark.parametrize("overrides", [{"host": "0.0.0.0"}, {"require_token_always": True}])
def test_changes_without_the_right_token_are_401(tmp_path, overrides):
    with running_console(tmp_path, api_token=TOKEN, **overrides) as console:
        client = console.client
        for method, path, body in MUTATING:
            for headers in ({}, {"Authorization": "Bearer wrong-token-xxxxxxxx"},
                            {"Authorization": f"Basic {TOKEN}"}):
                r = client.request(method, f"{API}{path}", json=body, headers=headers)
                assert r.status_code == 401, (method, path, headers, r.text)
                assert r.headers["www-authenticate"] == "Bearer"
                assert r.json()["error"] == "AuthError"
        assert client.get(f"{API}/health").json()["token_required"] is True
        assert client.get(f"{API}/trials").status_code == 200  # reads stay open
        ok = client.post(f"{API}/datasets/collect", json={"trial_sizes": [10]},
                         headers=console.headers)
        assert ok.status_code == 202
        assert console.wait_job(ok.json()["id"])["operator"] == "operator"


def test_the_estop_needs_no_token_but_its_reset_does(tmp_path):
    with running_console(tmp_path, api_token=TOKEN, host="0.0.0.0") as console:
        assert console.client.post(f"{API}/estop").json()["latched"] is True
        assert console.client.post(f"{API}/estop/reset").status_code == 401
        r = console.client.post(f"{API}/estop/reset",
                                headers={**console.headers, "X-Operator": "dr-lee"})
        assert r.status_code == 200 and r.json()["latched"] is False


def test_operator_header_names_who_submitted(console_app):
    r = console_app.post(f"{API}/datasets/collect", json={"trial_sizes": [10]},
                         headers={"X-Operator": "dr-lee"})
    assert console_app.wait_job(r.json()["id"])["operator"] == "dr-lee"


def test_cors_lists_exact_origins_only(tmp_path):
    with pytest.raises(ConfigError, match="wildcard"):
        load_settings(cors_origins=["*"])
    origin = "http://lab-pc:3000"
    with running_console(tmp_path, cors_origins=[origin]) as console:
        allowed = console.client.options(f"{API}/jobs", headers={
            "Origin": origin, "Access-Control-Request-Method": "POST"})
        assert allowed.headers["access-control-allow-origin"] == origin
        other = console.client.get(f"{API}/health", headers={"Origin": "http://evil"})
        assert "access-control-allow-origin" not in other.headers
    with running_console(tmp_path) as console:
        r = console.client.get(f"{API}/health", headers={"Origin": origin})
        assert "access-control-allow-origin" not in r.headers
