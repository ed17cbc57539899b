"""The dashboard ships every asset itself (no CDN) and the app serves it at /dashboard."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

STATIC = Path(__file__).resolve().parents[2] / "static"
PAGES = ("index.html", "trial.html", "summary.html")
# Loopback is the only outside address a page may name: the 3D console's default port.
ALLOWED_URL = re.compile(r"https?://127\.0\.0\.1(:\d+)?/")
URL = re.compile(r"""(?:https?:)?//[\w.-]+[^\s"'`)]*""")
LOCAL_REF = re.compile(r"""(?:src|href)="([^"#?]+)""")
IMPORT = re.compile(r"""from\s+"(\./[^"]+)\"""")


def text_files() -> list[Path]:
    return [p for p in STATIC.rglob("*") if p.suffix in {".html", ".js", ".css"}]


def test_no_asset_comes_from_outside():
    for path in text_files():
        for match in URL.finditer(path.read_text(encoding="utf-8")):
            url = match.group(0)
            if url.startswith("http://www.w3.org/2000/svg"):  # an XML namespace, not a fetch
                continue
            assert ALLOWED_URL.match(url), f"{path.name} refers to {url}"


@pytest.mark.parametrize("page", PAGES)
def test_every_local_reference_of_a_page_exists(page):
    html = (STATIC / page).read_text(encoding="utf-8")
    refs = [r for r in LOCAL_REF.findall(html) if not r.startswith(("http", "../"))]
    assert refs, page
    for ref in refs:
        assert (STATIC / ref).is_file(), f"{page} refers to missing {ref}"
        if ref.endswith(".js"):
            for module in IMPORT.findall((STATIC / ref).read_text(encoding="utf-8")):
                assert (STATIC / "js" / module).is_file(), f"{ref} imports missing {module}"


def test_the_status_filter_offers_every_final_and_running_trial_status():
    from server.db.jobs import FINISHED

    match = re.search(r"export const STATUSES = \[([^\]]*)\]",
                      (STATIC / "js" / "api.js").read_text(encoding="utf-8"))
    offered = re.findall(r'"(\w+)"', match.group(1))
    assert set(offered) == {"running", *FINISHED}
    css = (STATIC / "css" / "dashboard.css").read_text(encoding="utf-8")
    for status in offered:
        assert f".badge-{status} " in css, status


def test_the_app_serves_the_dashboard(console_app):
    index = console_app.client.get("/dashboard/")
    assert index.status_code == 200 and "Trial history" in index.text
    script = console_app.client.get("/dashboard/js/trials.js")
    assert script.status_code == 200 and "javascript" in script.headers["content-type"]
    assert console_app.client.get("/", follow_redirects=False).headers["location"] == (
        "/dashboard/"
    )
