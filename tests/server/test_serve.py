"""`catheter serve`: flags over settings, the printed URLs, and a real start and stop."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import httpx

from server.cli import build_parser
from server.commands.serve import overrides, urls
from server.settings import load_settings

REPO = Path(__file__).resolve().parents[2]


def test_flags_override_only_what_they_name(tmp_path):
    argv = ["serve", "--port", "9001", "--data-dir", str(tmp_path), "--no-scene"]
    args = build_parser(argv).parse_args(argv)
    chosen = overrides(args)
    assert chosen == {"port": 9001, "data_dir": tmp_path, "scene_enabled": False}
    settings = load_settings(**chosen)
    assert settings.host == "127.0.0.1" and settings.viser_port == 8080


def test_urls_name_the_console_dashboard_and_docs(tmp_path):
    settings = load_settings(port=8123, data_dir=tmp_path)
    lines = urls(SimpleNamespace(settings=settings, scene=SimpleNamespace(
        url="http://127.0.0.1:8080")))
    assert lines == ["3D console:  http://127.0.0.1:8080",
                     "dashboard:   http://127.0.0.1:8123/dashboard/",
                     "API docs:    http://127.0.0.1:8123/api/docs"]
    assert "disabled" in urls(SimpleNamespace(settings=settings, scene=None))[0]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listen(port: int, opened: threading.Event) -> None:
    with contextlib.suppress(httpx.HTTPError), httpx.stream(
            "GET", f"http://127.0.0.1:{port}/api/v1/stream", timeout=None) as r:
        for _ in r.iter_lines():
            opened.set()


def test_serve_starts_answers_and_stops_cleanly(tmp_path):
    port = free_port()
    env = {**os.environ, "CATHETER_DATA_DIR": str(tmp_path)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--no-scene",
         "--bootstrap", "off"], cwd=REPO, env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    try:
        lines = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            lines.append(line)
            if "API docs" in line:
                break
        assert any(f"127.0.0.1:{port}/dashboard/" in x for x in lines), "".join(lines)
        for _ in range(100):
            try:
                health = httpx.get(f"http://127.0.0.1:{port}/api/v1/health").json()
                break
            except httpx.TransportError:
                time.sleep(0.1)
        assert health["connected"] is True and health["backend"] == "simulated"
        opened = threading.Event()
        threading.Thread(target=listen, args=(port, opened), daemon=True).start()
        assert opened.wait(30)  # an open live stream must not hold the shutdown
    finally:
        proc.send_signal(signal.SIGINT)
        output, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, output
    assert (tmp_path / "console.db").is_file()
