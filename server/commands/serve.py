"""`catheter serve`: start the operator console (API, dashboard, 3D scene, worker).

Settings come from ``CATHETER_*`` variables and an optional settings file (``--env-file``);
the flags here override both. The first start on the simulator collects the default dataset
and trains the default models, with progress bars, before it serves.
"""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path
from typing import Any

KEEP_ALIVE_S = 65
"""How long an idle keep-alive connection stays open. uvicorn's default, 5 s, equals the
idle expiry of httpx's client pool, so a client reusing a connection at the moment the
server closes it got a read error (a connection reset, seen under the load benchmark):
clients drop idle connections before the server does when the server waits longest."""


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env-file", type=Path, default=None,
                        help="settings file (dotenv format; see docs/console.md)")
    parser.add_argument("--host", default=None, help="bind address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=None, help="API and dashboard port")
    parser.add_argument("--viser-port", type=int, default=None, help="3D console port")
    parser.add_argument("--data-dir", type=Path, default=None,
                        help="datasets, models and the SQLite file")
    parser.add_argument("--bootstrap", choices=("paper", "small", "off"), default=None,
                        help="first start: collect + train the defaults (default paper)")
    parser.add_argument("--no-scene", action="store_true", help="do not start the 3D console")


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The settings the flags set (flags left out keep the environment's values)."""
    values = {"host": args.host, "port": args.port, "viser_port": args.viser_port,
              "data_dir": args.data_dir, "bootstrap": args.bootstrap}
    chosen = {k: v for k, v in values.items() if v is not None}
    if args.no_scene:
        chosen["scene_enabled"] = False
    return chosen


def urls(console: Any) -> list[str]:
    """The lines `serve` prints: the console, the dashboard and the API docs."""
    settings = console.settings
    base = f"http://{_url_host(settings.host)}:{settings.port}"
    scene = console.scene.url if console.scene is not None else "(3D console disabled)"
    return [f"3D console:  {scene}", f"dashboard:   {base}/dashboard/",
            f"API docs:    {base}/api/docs"]


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


def run(args: argparse.Namespace) -> int:
    import uvicorn
    from tqdm import tqdm

    from server.app import create_app
    from server.settings import load_settings

    settings = load_settings(args.env_file, **overrides(args))
    bars: dict[str, tqdm] = {}

    def progress(step: str, done: int, total: int) -> None:
        bar = bars.get(step)
        if bar is None:
            bar = bars[step] = tqdm(total=total, desc=step, unit="sample" if step == "collect"
                                    else "%")
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    def ready(console: Any) -> None:
        for bar in bars.values():
            bar.close()
        print("\n".join(["catheter console is running:", *(f"  {u}" for u in urls(console))]),
              flush=True)

    app = create_app(settings, bootstrap_progress=progress, on_ready=ready)
    # Open live streams would hold a graceful shutdown forever; give them 5 s.
    # uvicorn re-raises Ctrl-C once it has shut down gracefully: that is the normal exit.
    with contextlib.suppress(KeyboardInterrupt):
        uvicorn.run(app, host=settings.host, port=settings.port, log_level="info",
                    timeout_graceful_shutdown=5, timeout_keep_alive=KEEP_ALIVE_S)
    print("catheter console stopped", flush=True)
    return 0
