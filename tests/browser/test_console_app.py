"""End to end in chromium on the real app: click the table in the 3D console (fake rig),
press Go, and find the trial in the dashboard's history and on its own page; click phantom
target T3 (simulated bench, a PCC model), see the stage offset proposed, the job queued and
its result."""

from __future__ import annotations

import pytest
from live_console import live_console

pytestmark = pytest.mark.browser

TIMEOUT_MS = 60000


def test_click_in_the_scene_runs_a_trial_that_the_dashboard_shows(browser, tmp_path):
    with live_console(tmp_path) as console:
        console.prepare_model("nink")  # the panel's first controller, nnkm, runs on NINK
        context = browser.new_context(viewport={"width": 900, "height": 600})
        page = context.new_page()
        try:
            page.goto(console.scene_url, timeout=TIMEOUT_MS)
            page.get_by_text("Pose: x").wait_for(timeout=TIMEOUT_MS)
            page.locator("text=#1 (active)").first.wait_for(state="attached", timeout=TIMEOUT_MS)
            # Aim the browser's camera at the middle of the workspace: a click at the canvas
            # centre then comes back as a ray that the server intersects with z = 0 there.
            x_mm, y_mm = console.state.workspace_outline(None)[:-1].mean(axis=0)
            (client,) = console.state.scene.server.get_clients().values()
            client.camera.position = (float(x_mm) - 10.0, float(y_mm) - 30.0, 150.0)
            client.camera.look_at = (float(x_mm), float(y_mm), 0.0)  # after the position
            page.wait_for_timeout(1500)
            box = page.locator("canvas").first.bounding_box()
            page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
            page.get_by_text("Target (").wait_for(timeout=TIMEOUT_MS)
            target = console.state.scene.panel.selected_target()
            assert abs(target.x_mm - x_mm) < 3.0 and abs(target.y_mm - y_mm) < 3.0
            page.get_by_role("button", name="Go", exact=True).click()
            page.get_by_text("Trial 1: succeeded").wait_for(timeout=TIMEOUT_MS)

            page.goto(f"{console.base_url}/dashboard/", timeout=TIMEOUT_MS)
            row = page.locator("#trials tr[data-trial-id='1']")
            row.wait_for(timeout=TIMEOUT_MS)
            assert row.locator(".badge").inner_text() == "succeeded"
            assert f"({target.x_mm:.1f}, {target.y_mm:.1f}) mm" in row.inner_text()
            assert page.locator("#console-link").get_attribute("href") == console.scene_url

            row.locator("a", has_text="#1").click()
            page.wait_for_selector("body[data-ready=true]", timeout=TIMEOUT_MS)
            measured = page.locator("#trajectory-plot g[data-series='measured'] circle")
            assert measured.count() >= 2
            assert page.locator("#pressure-plot g[data-series='p1 commanded'] path").count() == 1
        finally:
            context.close()


def test_click_on_phantom_target_t3_proposes_the_offset_and_shows_the_result(browser,
                                                                              tmp_path):
    from controllers.phantom import load_phantom

    t3 = load_phantom().target(3)
    with live_console(tmp_path, simulated_bench=True, bootstrap="off") as console:
        console.prepare_model("pcc", trial_sizes=(150, 150, 150))
        panel = console.state.scene.panel
        context = browser.new_context(viewport={"width": 900, "height": 600})
        page = context.new_page()
        try:
            page.goto(console.scene_url, timeout=TIMEOUT_MS)
            page.get_by_text("Pose: x").wait_for(timeout=TIMEOUT_MS)
            panel.controller.value = "pcc"  # the client's dropdown follows
            page.locator("text=#1 (active)").first.wait_for(state="attached", timeout=TIMEOUT_MS)
            # Look down onto T3 from nearly straight above: the click at the canvas centre
            # comes back as a ray through the target's triangle on the phantom's wall.
            (client,) = console.state.scene.server.get_clients().values()
            client.camera.position = (t3.x_mm - 2.0, t3.y_mm - 5.0, 200.0)
            client.camera.look_at = (t3.x_mm, t3.y_mm, 0.0)
            page.wait_for_timeout(1500)
            box = page.locator("canvas").first.bounding_box()
            page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
            page.get_by_text("phantom target 3").wait_for(timeout=TIMEOUT_MS)
            proposed = page.get_by_text("mm proposed")
            proposed.wait_for(timeout=TIMEOUT_MS)
            offset = panel.stage_offset.value
            assert offset > 5.0 and f"Stage offset {offset:.1f} mm proposed" in \
                proposed.inner_text()
            page.get_by_role("button", name="Go", exact=True).click()
            page.get_by_text("queued").wait_for(timeout=TIMEOUT_MS)
            page.get_by_text("Trial 1: succeeded").wait_for(timeout=TIMEOUT_MS)
            shown = page.get_by_text("Error:").inner_text()
            trial = console.http.get("/api/v1/trials/1").json()
            assert f"{trial['position_error_mm']:.1f} mm" in shown
            assert trial["stage_offset_mm"] == pytest.approx(offset, abs=0.01)
            assert trial["provenance"]["stage"]["offset_auto"] is True
        finally:
            context.close()
