"""Fixtures: headless Debian chromium through Playwright, and the dashboard's test API.

The browser is the system's chromium (`which chromium`), never a downloaded one; the tests
skip only where it is not installed. SwiftShader gives the viser client WebGL headless.
`dashboard_api` serves browser_fakes.build_app on a free port.
"""

from __future__ import annotations

import shutil
import threading
import time
from collections.abc import Iterator

import pytest
import uvicorn
from browser_fakes import CHROMIUM_ARGS, DashboardApi, build_app, default_trials


@pytest.fixture(scope="session")
def chromium_path() -> str:
    path = shutil.which("chromium")
    if path is None:
        pytest.skip("Debian's chromium is not installed (apt-get install chromium)")
    return path


@pytest.fixture(scope="session")
def browser(chromium_path):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=chromium_path, args=CHROMIUM_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    p = context.new_page()
    errors: list[str] = []
    p.on("pageerror", lambda e: errors.append(str(e)))
    p.js_errors = errors
    try:
        yield p
    finally:
        context.close()


@pytest.fixture
def dashboard_api() -> Iterator[DashboardApi]:
    api = DashboardApi(trials=default_trials())
    server = uvicorn.Server(uvicorn.Config(build_app(api), host="127.0.0.1", port=0,
                                           log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20.0
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            pytest.fail("the dashboard test API did not start")
        time.sleep(0.02)
    port = server.servers[0].sockets[0].getsockname()[1]
    api.base_url = f"http://127.0.0.1:{port}"
    try:
        yield api
    finally:
        server.should_exit = True
        thread.join(timeout=10.0)
