"""The dashboard in headless chromium: the trial table, its filters, sorting, paging and CSV
link, a trial's plots, and the summary tables."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from urllib.parse import parse_qs, urlparse

import pytest

pytestmark = pytest.mark.browser

TIMEOUT_MS = 15000


def wait_rows(page, expected: list[int]) -> None:
    page.wait_for_function(
        "ids => JSON.stringify([...document.querySelectorAll('#trials tbody tr[data-trial-id]')]"
        ".map(r => Number(r.dataset.trialId))) === JSON.stringify(ids)",
        arg=expected, timeout=TIMEOUT_MS,
    )


def test_history_lists_trials_newest_first_with_badges(page, dashboard_api):
    page.goto(f"{dashboard_api.base_url}/dashboard/", timeout=TIMEOUT_MS)
    wait_rows(page, [5, 4, 3, 2, 1])
    badge = page.locator("tr[data-trial-id='3'] .badge")
    assert badge.inner_text() == "failed"
    assert "badge-failed" in badge.get_attribute("class")
    row = page.locator("tr[data-trial-id='5']").inner_text()
    assert "nnkm" in row and "0.70" in row and "exp1" in row
    assert page.locator("#page-info").inner_text().endswith("5 trials")
    # The nav links to the 3D console the health endpoint names.
    assert page.locator("#console-link").get_attribute("href") == dashboard_api.scene_url
    assert page.js_errors == []


def test_filters_sorting_paging_and_csv_follow_the_api(page, dashboard_api):
    t0 = datetime(2026, 1, 5, 9, 0, tzinfo=UTC)
    for k in range(30):
        started = t0 + timedelta(days=1, minutes=k)
        dashboard_api.add_trial("pcc", "succeeded", "exp2", 0.1 * k, started)
    page.goto(f"{dashboard_api.base_url}/dashboard/index.html", timeout=TIMEOUT_MS)
    wait_rows(page, list(range(35, 10, -1)))
    assert page.locator("#page-info").inner_text() == "Page 1 of 2 \u00b7 35 trials"

    page.click("#next")
    wait_rows(page, list(range(10, 0, -1)))
    assert dashboard_api.queries[-1]["offset"] == "25"

    page.select_option("select[name=controller]", "nnkm")
    page.select_option("select[name=status]", "succeeded")
    page.click("button[type=submit]")
    wait_rows(page, [5, 1])
    q = dashboard_api.queries[-1]
    assert (q["controller"], q["status"], q["offset"]) == ("nnkm", "succeeded", "0")
    # The filtered view is bookmarkable.
    assert "controller=nnkm" in page.url and "status=succeeded" in page.url

    page.click("th[data-sort=position_error_mm]")
    wait_rows(page, [1, 5])  # 1.2 mm, then 0.7 mm
    assert dashboard_api.queries[-1]["sort"] == "-position_error_mm"
    page.click("th[data-sort=position_error_mm]")
    wait_rows(page, [5, 1])
    assert dashboard_api.queries[-1]["sort"] == "position_error_mm"
    assert page.get_attribute("th[data-sort=position_error_mm]", "aria-sort") == "ascending"

    csv = urlparse(page.get_attribute("#csv-link", "href"))
    assert csv.path == "/api/v1/trials/export.csv"
    assert parse_qs(csv.query) == {
        "controller": ["nnkm"], "status": ["succeeded"], "sort": ["position_error_mm"]
    }
    assert page.request.get(page.get_attribute("#csv-link", "href")).text().count("\n") == 3

    page.fill("input[name=since]", "2026-01-06T00:00")
    page.select_option("select[name=controller]", "")
    page.click("button[type=submit]")
    wait_rows(page, list(range(6, 31)))
    assert dashboard_api.queries[-1]["since"] == "2026-01-06T00:00:00Z"
    assert page.js_errors == []


def test_trial_page_plots_trajectory_error_and_pressures(page, dashboard_api):
    page.goto(f"{dashboard_api.base_url}/dashboard/trial.html?id=2", timeout=TIMEOUT_MS)
    page.wait_for_selector("body[data-ready=true]", timeout=TIMEOUT_MS)
    assert page.locator("#title").inner_text().startswith("Trial #2")
    facts = page.locator("#facts").inner_text()
    assert "3.40 mm" in facts and "pcc" in facts
    n = len(dashboard_api.trials[1]["samples"])
    # Trajectory: planned and measured paths (one marker per sample) and the target cross.
    planned = page.locator("#trajectory-plot g[data-series='planned (predicted)'] circle")
    measured = page.locator("#trajectory-plot g[data-series='measured'] circle")
    assert planned.count() == n and measured.count() == n
    assert page.locator("#trajectory-plot g[data-series='target'] path").count() == 1
    assert page.locator("#error-plot g[data-series='measured'] path").count() == 1
    for series in ("p1 commanded", "p1 measured", "p2 commanded", "p2 measured"):
        assert page.locator(f"#pressure-plot g[data-series='{series}'] path").count() == 1
    assert page.get_attribute("#csv-link", "href").endswith("/api/v1/trials/2/samples.csv")
    assert page.js_errors == []


def test_trial_page_names_a_missing_trial(page, dashboard_api):
    page.goto(f"{dashboard_api.base_url}/dashboard/trial.html?id=999", timeout=TIMEOUT_MS)
    page.wait_for_selector(".error", timeout=TIMEOUT_MS)
    assert "no trial with id 999" in page.locator(".error").inner_text()


def test_summary_shows_table_one_and_two(page, dashboard_api):
    page.goto(f"{dashboard_api.base_url}/dashboard/summary.html", timeout=TIMEOUT_MS)
    page.wait_for_selector("body[data-ready=true]", timeout=TIMEOUT_MS)
    t1 = page.locator("#table1 tr[data-controller=nnkm]").inner_text().split("\t")
    assert t1 == ["nnkm", "3", "1.23", "0.50", "2.00", "66.7", "100.0"]
    t2 = page.locator("#table2 tr[data-controller=pcc]").inner_text().split("\t")
    assert t2 == ["pcc", "5", "3.21", "1.00", "4.56", "2.00", "12.3"]
    row = page.locator("#interactive tr[data-controller=nnkm]").inner_text().split("\t")
    assert row == ["nnkm", "nink-default #1", "4", "2", "1", "1", "66.7", "1.50", "0.50",
                   "2.00"]


def _range(page, selector: str, axis: str = "x") -> list[float]:
    text = page.get_attribute(f"{selector} svg.plot", f"data-{axis}-range")
    return [float(v) for v in text.split(",")]


def test_trial_plots_zoom_pan_and_show_values_on_hover(page, dashboard_api):
    page.goto(f"{dashboard_api.base_url}/dashboard/trial.html?id=2", timeout=TIMEOUT_MS)
    page.wait_for_selector("body[data-ready=true]", timeout=TIMEOUT_MS)
    plot = "#error-plot"
    # Hover over the first measured point: its values appear beside it.
    point = page.locator(f"{plot} g[data-series='measured'] circle").first
    box = point.bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    tooltip = page.locator(f"{plot} .plot-tooltip")
    tooltip.wait_for(state="visible", timeout=TIMEOUT_MS)
    assert tooltip.inner_text().startswith("measured: time (s) ")
    assert "error (mm)" in tooltip.inner_text()

    home = _range(page, plot)
    frame = page.locator(f"{plot} svg.plot").bounding_box()
    cx, cy = frame["x"] + frame["width"] / 2, frame["y"] + frame["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.wheel(0, -300)  # zoom in around the pointer
    page.wait_for_function(f"document.querySelector('{plot} svg.plot').dataset.xRange "
                           f"!== '{','.join(f'{v:.3f}' for v in home)}'", timeout=TIMEOUT_MS)
    zoomed = _range(page, plot)
    assert zoomed[1] - zoomed[0] < 0.9 * (home[1] - home[0])
    assert zoomed[0] > home[0] and zoomed[1] < home[1]

    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx + 60, cy, steps=4)  # drag right: the view moves left
    page.mouse.up()
    panned = _range(page, plot)
    assert panned[0] < zoomed[0] and panned[1] - panned[0] == pytest.approx(
        zoomed[1] - zoomed[0], rel=1e-3)

    page.dblclick(f"{plot} svg.plot")
    assert _range(page, plot) == pytest.approx(home, abs=1e-3)
    page.click(f"{plot} .plot-tools button[aria-label='zoom in']")
    assert _range(page, plot)[1] - _range(page, plot)[0] < home[1] - home[0]
    page.click(f"{plot} .plot-tools button[aria-label^='show everything']")
    assert _range(page, plot) == pytest.approx(home, abs=1e-3)
    # The trajectory keeps one mm as long on x as on y while zooming.
    traj = "#trajectory-plot"
    before = _range(page, traj), _range(page, traj, "y")
    page.click(f"{traj} .plot-tools button[aria-label='zoom in']")
    after = _range(page, traj), _range(page, traj, "y")
    ratio = lambda r: (r[0][1] - r[0][0]) / (r[1][1] - r[1][0])  # noqa: E731
    assert ratio(after) == pytest.approx(ratio(before), rel=1e-6)
    assert page.js_errors == []
    assert page.get_attribute("#mcap-link", "href").endswith("/api/v1/trials/2/export.mcap")
