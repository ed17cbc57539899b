"""The API docs page works on a rig PC without internet: in chromium with every request
beyond the console refused, /api/docs lists every operation of the OpenAPI document."""

from __future__ import annotations

from urllib.parse import urlsplit

import pytest
from live_console import live_console

pytestmark = pytest.mark.browser

TIMEOUT_MS = 60000
LOCAL_HOSTS = ("127.0.0.1",)


def test_the_api_docs_list_every_operation_with_the_network_cut_off(browser, tmp_path):
    with live_console(tmp_path, scene_enabled=False) as console:
        doc = console.http.get("/api/v1/openapi.json").json()
        operations = sum(len(ops) for ops in doc["paths"].values())
        context = browser.new_context()
        refused: list[str] = []

        def offline(route) -> None:
            url = route.request.url
            if urlsplit(url).hostname in LOCAL_HOSTS:
                route.continue_()
            else:
                refused.append(url)
                route.abort("internetdisconnected")

        context.route("**/*", offline)
        page = context.new_page()
        try:
            page.goto(f"{console.base_url}/api/docs", timeout=TIMEOUT_MS)
            page.locator(".opblock").nth(operations - 1).wait_for(timeout=TIMEOUT_MS)
            assert page.locator(".opblock").count() == operations
            summaries = page.locator(".opblock-summary-path").all_inner_texts()
            assert any("/api/v1/estop" in s for s in summaries)
            assert refused == []  # nothing tried to leave the rig PC
        finally:
            context.close()
