"""The interactive API docs (Swagger UI) from files this repository ships, not a CDN.

FastAPI's own docs page loads Swagger UI's script and CSS from cdn.jsdelivr.net, which a rig
PC without internet cannot reach (the page stays blank). The bundle, its CSS, the icon and
the licence are vendored, unchanged, in ``static/vendor/swagger-ui-dist-<version>/`` (the
npm package swagger-ui-dist) and served from under the docs' own path; the validator badge,
which would call validator.swagger.io, is off.
"""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from server.settings import REPO_STATIC_DIR

SWAGGER_UI_VERSION = "5.36.0"
SWAGGER_UI_DIR = REPO_STATIC_DIR / "vendor" / f"swagger-ui-dist-{SWAGGER_UI_VERSION}"


def install_docs(app: FastAPI, docs_url: str, openapi_url: str, title: str) -> None:
    """`docs_url` serves the page, `docs_url`/assets the vendored files."""
    assets = f"{docs_url}/assets"
    app.mount(assets, StaticFiles(directory=SWAGGER_UI_DIR), name="swagger-ui")

    @app.get(docs_url, include_in_schema=False)
    async def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=openapi_url, title=f"{title} - API docs",
            swagger_js_url=f"{assets}/swagger-ui-bundle.js",
            swagger_css_url=f"{assets}/swagger-ui.css",
            swagger_favicon_url=f"{assets}/favicon-32x32.png",
            swagger_ui_parameters={"validatorUrl": None})
