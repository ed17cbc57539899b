"""The dashboard's rig filter in headless chromium: the rigs come from /rigs, the choice
goes to the API as ?rig= and into the bookmarkable URL and the CSV link."""

from __future__ import annotations

from datetime import UTC, datetime
from urllib.parse import parse_qs, urlparse

import pytest
from test_dashboard_browser import TIMEOUT_MS, wait_rows

pytestmark = pytest.mark.browser


def test_the_history_filters_by_rig(page, dashboard_api):
    for minute in range(3):
        dashboard_api.add_trial("pcc", "succeeded", None, 1.0,
                                datetime(2026, 1, 6, 9, minute, tzinfo=UTC), rig="rig-b")
    page.goto(f"{dashboard_api.base_url}/dashboard/", timeout=TIMEOUT_MS)
    wait_rows(page, [8, 7, 6, 5, 4, 3, 2, 1])
    assert page.locator("tr[data-trial-id='8']").inner_text().split("\t")[2] == "rig-b"
    options = page.locator("select[name=rig] option")
    page.wait_for_function("document.querySelectorAll('select[name=rig] option').length === 3",
                           timeout=TIMEOUT_MS)
    assert options.all_inner_texts() == ["any", "rig-a (this console)", "rig-b"]

    page.select_option("select[name=rig]", "rig-b")
    page.click("button[type=submit]")
    wait_rows(page, [8, 7, 6])
    assert dashboard_api.queries[-1]["rig"] == "rig-b" and "rig=rig-b" in page.url
    csv = urlparse(page.get_attribute("#csv-link", "href"))
    assert parse_qs(csv.query)["rig"] == ["rig-b"]

    page.goto(f"{dashboard_api.base_url}/dashboard/?rig=rig-a", timeout=TIMEOUT_MS)
    wait_rows(page, [5, 4, 3, 2, 1])  # a bookmarked rig view
    page.wait_for_function("document.querySelector('select[name=rig]').value === 'rig-a'",
                           timeout=TIMEOUT_MS)
    page.goto(f"{dashboard_api.base_url}/dashboard/trial.html?id=7", timeout=TIMEOUT_MS)
    page.wait_for_selector("body[data-ready=true]", timeout=TIMEOUT_MS)
    assert "rig-b" in page.locator("#facts").inner_text()
    assert page.js_errors == []


def test_the_summary_filters_by_rig(page, dashboard_api):
    dashboard_api.add_trial("pcc", "succeeded", None, 1.0, datetime(2026, 1, 6, tzinfo=UTC),
                            rig="rig-b")
    page.goto(f"{dashboard_api.base_url}/dashboard/summary.html", timeout=TIMEOUT_MS)
    page.wait_for_selector("body[data-ready=true]", timeout=TIMEOUT_MS)
    assert "rig" not in dashboard_api.queries[-1]  # every rig's trials by default
    page.select_option("#filters select[name=rig]", "rig-b")
    page.wait_for_function("location.search === '?rig=rig-b'", timeout=TIMEOUT_MS)
    for _ in range(TIMEOUT_MS // 50):  # the page asks the API after the URL changes
        if dashboard_api.queries[-1] == {"summary": "table1", "rig": "rig-b"}:
            break
        page.wait_for_timeout(50)
    assert dashboard_api.queries[-1] == {"summary": "table1", "rig": "rig-b"}
    assert page.js_errors == []
