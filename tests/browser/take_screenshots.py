"""Take the README's screenshots (docs/screenshots/*.png) with Debian's headless chromium.

Run from the repository root: ``.venv/bin/python tests/browser/take_screenshots.py``. It
serves the real app on the simulated bench (the default first-start bootstrap collects a dataset
and trains the default models), runs a few trials through the API, and photographs the
console, the trial history and one trial.
"""

from __future__ import annotations

import re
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
NEAREST = re.compile(r"nearest reachable point is \(([-\d.]+), ([-\d.]+)\)")


def _run_trial(console, x_mm: float, y_mm: float, imaging_budget: int) -> int:
    """One NNKM trial (its id); a target the model refuses is retried once at its nearest
    reachable point."""
    body = {"target": {"x_mm": x_mm, "y_mm": y_mm}, "controller": "nnkm",
            "imaging_budget": imaging_budget}
    job = console.wait_job(console.http.post("/api/v1/jobs", json=body).json()["id"])
    nearest = NEAREST.search(job.get("error") or "")
    if job["state"] == "failed" and nearest:
        body["target"] = {"x_mm": float(nearest[1]), "y_mm": float(nearest[2])}
        job = console.run_job("/api/v1/jobs", body)
    if job["state"] != "succeeded":
        raise SystemExit(f"trial to ({x_mm}, {y_mm}) failed: {job['error']}")
    return int(job["result"]["trial_id"])


def main() -> None:
    chromium = shutil.which("chromium")
    if chromium is None:
        raise SystemExit("Debian's chromium is not installed (apt-get install chromium)")
    OUT.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp, \
            live_console(Path(tmp), simulated_bench=True) as console:
        trial_ids = [_run_trial(console, x_mm, y_mm, imaging_budget=k)
                     for k, (x_mm, y_mm) in enumerate(((80.5, -8.0), (82.0, 10.0), (76.0, 28.0)))]
        last = trial_ids[-1]
        # A click ray from straight above phantom target T3: the panel snaps to its pose.
        phantom = load_phantom()
        tri = phantom.target_triangle_mm(phantom.target(3)).mean(axis=0)
        console.state.scene.panel.click((float(tri[0]), float(tri[1]), 150.0), (0.0, 0.0, -1.0))
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 860})
            page.goto(console.scene_url, timeout=TIMEOUT_MS)
            page.get_by_text(f"Trial {last}:").wait_for(timeout=TIMEOUT_MS)
            page.wait_for_timeout(6000)
            close = page.locator("button.mantine-Notification-closeButton")
            if close.count():
                close.first.click()
            page.wait_for_timeout(1500)
            page.screenshot(path=str(OUT / "console-3d.png"))
            page.goto(f"{console.base_url}/dashboard/", timeout=TIMEOUT_MS)
            page.locator(f"#trials tr[data-trial-id='{last}']").wait_for(timeout=TIMEOUT_MS)
            page.screenshot(path=str(OUT / "dashboard-trials.png"))
            page.goto(f"{console.base_url}/dashboard/trial.html?id={last}", timeout=TIMEOUT_MS)
            page.wait_for_selector("body[data-ready=true]", timeout=TIMEOUT_MS)
            page.screenshot(path=str(OUT / "dashboard-trial.png"), full_page=True)
            browser.close()
    print(f"screenshots in {OUT}")


if __name__ == "__main__":
    main()
