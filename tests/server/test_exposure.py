"""No way in from a web page (issue 10, section 4): the exact reproductions, refused.

A page open in the rig PC's browser can post a plain HTML form to 127.0.0.1 (no CORS
preflight), and by DNS rebinding send any Host; the 3D console's websocket is reachable
from any page too. Each test below is one of the tester's reproductions.
"""

from __future__ import annotations

import socket
import time

import pytest
from server_fakes import TOKEN, make_settings, running_console
from test_scene_client import VisClient, camera_message, uuid
from viser import _messages as vm
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from hardware.errors import ConfigError
from server.exposure import ExposurePolicy, origin_of

API = "/api/v1"
EVIL = "http://evil.example"
FORM = {"Origin": EVIL, "Content-Type": "application/x-www-form-urlencoded"}
WAIT_S = 20.0


def test_a_form_post_from_a_foreign_page_cannot_reset_the_estop(console_app):
    client = console_app.client
    assert client.post(f"{API}/estop").json()["latched"] is True
    r = client.post(f"{API}/estop/reset", headers=FORM, content=b"")
    assert r.status_code == 403 and r.json()["error"] == "OriginRefused"
    assert "evil.example" in r.json()["detail"]
    assert client.get(f"{API}/estop").json()["latched"] is True
    referred = client.post(f"{API}/estop/reset", content=b"",
                           headers={"Referer": f"{EVIL}/page.html"})
    assert referred.status_code == 403 and "Referer" in referred.json()["detail"]
    assert client.post(f"{API}/estop/reset", headers={"Origin": "null"}).status_code == 403
    assert client.get(f"{API}/estop").json()["latched"] is True
    ours = client.post(f"{API}/estop/reset", headers={"Origin": "http://127.0.0.1"})
    assert ours.status_code == 200 and ours.json()["latched"] is False


def test_a_foreign_page_cannot_activate_a_model_or_import_as_text_plain(ready):
    console, dataset_id, first = ready
    second = console.train(dataset_id, activate=False)
    r = console.client.post(f"{API}/models/{second}/activate", headers=FORM, content=b"")
    assert r.status_code == 403
    assert console.client.get(f"{API}/models/{first}").json()["is_active"] is True
    csv = b"trial,p1_cmd_kpa,p2_cmd_kpa,x_mm,y_mm,theta_deg\n0,1,2,60,4,5\n0,2,1,61,3,4\n"
    r = console.client.post(f"{API}/datasets/import", params={"name": "planted"},
                            content=csv, headers={"Origin": EVIL,
                                                  "Content-Type": "text/plain"})
    assert r.status_code == 403
    assert "planted" not in {d["name"] for d in console.client.get(f"{API}/datasets").json()}
    plain = console.client.post(f"{API}/datasets/import", params={"name": "scripted"},
                                content=csv, headers={"Content-Type": "text/plain"})
    assert plain.status_code == 201  # no Origin: a script, which the token policy governs


def test_an_unknown_host_is_refused_even_for_reads_but_the_estop_stays_open(console_app):
    client = console_app.client
    for method, path in (("get", f"{API}/health"), ("get", f"{API}/trials"),
                         ("post", f"{API}/jobs"), ("get", "/dashboard/")):
        r = client.request(method, path, headers={"Host": "evil.example"})
        assert r.status_code == 400 and r.json()["error"] == "HostRefused", path
        assert "evil.example" in r.json()["detail"]
    for host in ("localhost:8000", "127.0.0.1", "[::1]:8000"):
        assert client.get(f"{API}/health", headers={"Host": host}).status_code == 200, host
    r = client.post(f"{API}/estop", headers={"Host": "evil.example", **FORM})
    assert r.status_code == 200 and r.json()["latched"] is True


def test_cors_origins_and_the_consoles_own_origins_may_change_things(tmp_path):
    with running_console(tmp_path, cors_origins=["http://lab-pc:3000"]) as console:
        client = console.client
        for origin in ("http://lab-pc:3000", "http://localhost:8000", "http://127.0.0.1:8080",
                       "http://127.0.0.1"):
            r = client.post(f"{API}/datasets/collect", json={"trial_sizes": [10]},
                            headers={"Origin": origin})
            assert r.status_code == 202, (origin, r.text)
        for origin in ("http://lab-pc:3001", "https://localhost:8000", "http://localhost:9999"):
            r = client.post(f"{API}/datasets/collect", json={"trial_sizes": [10]},
                            headers={"Origin": origin})
            assert r.status_code == 403, origin


def test_beyond_loopback_the_lan_name_is_the_only_other_host(tmp_path):
    settings = make_settings(tmp_path, host="0.0.0.0", api_token=TOKEN,
                             lan_hostnames=["rig-pc.lab"])
    policy = ExposurePolicy.from_settings(settings)
    assert policy.host_refusal("rig-pc.lab:8000") is None
    assert policy.host_refusal("RIG-PC.lab") is None
    assert policy.host_refusal("localhost:8000") is None  # 0.0.0.0 includes loopback
    assert "lan_hostnames" in policy.host_refusal("192.168.1.20:8000")
    assert policy.origin_refusal("http://rig-pc.lab:8000", None, "http://x") is None
    on_loopback = ExposurePolicy.from_settings(make_settings(tmp_path,
                                                             lan_hostnames=["rig-pc.lab"]))
    assert on_loopback.host_refusal("rig-pc.lab") is not None
    assert origin_of("HTTP://Rig-PC.lab:80/x?y") == "http://rig-pc.lab"


def test_a_3d_console_beyond_loopback_needs_a_required_token(tmp_path):
    for overrides in ({}, {"api_token": TOKEN}):
        with pytest.raises(ConfigError, match="3D console would listen on 0.0.0.0"):
            make_settings(tmp_path, scene_enabled=True, viser_host="0.0.0.0",
                          **overrides).check_serving()
    make_settings(tmp_path, scene_enabled=True, viser_host="0.0.0.0", api_token=TOKEN,
                  require_token_always=True).check_serving()
    make_settings(tmp_path, scene_enabled=False, viser_host="0.0.0.0").check_serving()


def handshake(port: int, host: str, origin: str | None) -> str:
    """A raw websocket opening handshake (any Host): the response's status line."""
    lines = ["GET / HTTP/1.1", f"Host: {host}", "Upgrade: websocket", "Connection: Upgrade",
             "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==", "Sec-WebSocket-Version: 13"]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    with socket.create_connection(("127.0.0.1", port), timeout=WAIT_S) as s:
        s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        return s.recv(4096).decode(errors="replace").splitlines()[0]


def test_the_3d_consoles_websocket_refuses_foreign_origins_and_unknown_hosts(tmp_path):
    with running_console(tmp_path, scene_enabled=True, viser_port=0) as console:
        port = console.state.scene.port
        with pytest.raises(InvalidStatus) as refused:
            connect(f"ws://127.0.0.1:{port}", origin=EVIL, open_timeout=WAIT_S)
        assert refused.value.response.status_code == 403
        assert "403" in handshake(port, "evil.example", None)
        assert "403" in handshake(port, f"evil.example:{port}", f"http://evil.example:{port}")
        assert "101" in handshake(port, f"127.0.0.1:{port}", f"http://127.0.0.1:{port}")
        assert "101" in handshake(port, f"localhost:{port}", None)
        page = socket.create_connection(("127.0.0.1", port), timeout=WAIT_S)
        page.sendall(b"GET / HTTP/1.1\r\nHost: evil.example\r\n\r\n")
        assert "403" in page.recv(4096).decode(errors="replace").splitlines()[0]
        page.close()


def test_the_panel_honours_the_token_policy_on_every_press(tmp_path):
    with running_console(tmp_path, scene_enabled=True, viser_port=0, api_token=TOKEN,
                         require_token_always=True) as console:
        scene = console.state.scene
        client = VisClient(scene.port)
        try:
            client.send(camera_message(scene))
            client.wait_for_markdown(uuid(scene.panel.status_md), "Pose:")
            client.send(vm.GuiUpdateMessage(uuid(scene.panel.estop), {"value": True}))
            client.wait_for_markdown(uuid(scene.panel.status_md), "E-STOP LATCHED")
            client.send(vm.GuiUpdateMessage(uuid(scene.panel.reset_estop), {"value": True}))
            shown = client.wait_for_markdown(uuid(scene.panel.message_md), "refused")
            assert "Reset e-stop refused" in shown and "API token" in shown
            assert console.state.worker.latch.is_set()
            (field,) = scene.panel._tokens.values()
            client.send(vm.GuiUpdateMessage(uuid(field), {"value": "wrong-token-of-16+"}))
            client.send(vm.GuiUpdateMessage(uuid(scene.panel.go), {"value": True}))
            client.wait_for_markdown(uuid(scene.panel.message_md), "Go refused")
            client.send(vm.GuiUpdateMessage(uuid(field), {"value": TOKEN}))
            deadline = time.monotonic() + WAIT_S
            while field.value != TOKEN:
                assert time.monotonic() < deadline, "the token never reached the server"
                time.sleep(0.02)
            client.send(vm.GuiUpdateMessage(uuid(scene.panel.reset_estop), {"value": True}))
            client.wait_for_markdown(uuid(scene.panel.message_md), "Reset e-stop: done")
        finally:
            client.close()
        assert not console.state.worker.latch.is_set()
