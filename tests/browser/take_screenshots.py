"""Take the README's screenshots (docs/screenshots/*.png) with Debian's headless chromium.

Run from the repository root: ``.venv/bin/python tests/browser/take_screenshots.py``. It
serves the real app on the simulated bench (a small first-start bootstrap collects a dataset
and trains the default models), runs a few trials through the API, and photographs the
console, the trial history and one trial.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

from playwright.sync_api import sync_playwright

from controllers.phantom import load_phantom

# The test helpers by name, as pyproject's pytest pythonpath has them.
HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent / "server")]
from browser_fakes import CHROMIUM_ARGS  # noqa: E402
from live_console import live_console  # noqa: E402

OUT = Path(__file__).resolve().parents[2] / "docs" / "screenshots"
TIMEOUT_MS = 90000


def main() -> None:
    chromium = shutil.which("chromium")
    if chromium is None:
        raise SystemExit("Debian's chromium is not installed (apt-get install chromium)")
    OUT.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp, \
            live_console(Path(tmp), simulated_bench=True) as console:
        for k, (x_mm, y_mm) in enumerate(((82.0, -8.0), (81.0, 12.0), (79.0, 25.0))):
            console.run_job("/api/v1/jobs", {
                "target": {"x_mm": x_mm, "y_mm": y_mm}, "controller": "nnkm",
                "imaging_budget": k,
            })
        # A click ray from straight above phantom target T3: the panel snaps to its pose.
        phantom = load_phantom()
        tri = phantom.target_triangle_mm(phantom.target(3)).mean(axis=0)
        console.state.scene.panel.click((float(tri[0]), float(tri[1]), 150.0), (0.0, 0.0, -1.0))
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 860})
            page.goto(console.scene_url, timeout=TIMEOUT_MS)
            page.get_by_text("Trial 3:").wait_for(timeout=TIMEOUT_MS)
            page.wait_for_timeout(6000)
            close = page.locator("button.mantine-Notification-closeButton")
            if close.count():
                close.first.click()
            page.wait_for_timeout(1500)
            page.screenshot(path=str(OUT / "console-3d.png"))
            page.goto(f"{console.base_url}/dashboard/", timeout=TIMEOUT_MS)
            page.locator("#trials tr[data-trial-id='3']").wait_for(timeout=TIMEOUT_MS)
            page.screenshot(path=str(OUT / "dashboard-trials.png"))
            page.goto(f"{console.base_url}/dashboard/trial.html?id=3", timeout=TIMEOUT_MS)
            page.wait_for_selector("body[data-ready=true]", timeout=TIMEOUT_MS)
            page.screenshot(path=str(OUT / "dashboard-trial.png"), full_page=True)
            browser.close()
    print(f"screenshots in {OUT}")


if __name__ == "__main__":
    main()
