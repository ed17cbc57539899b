"""The console's first start on the simulated bench: collect the default dataset and train
the ten default models (five kinds, full pose and x-y), wall time until the app is ready.

The app is the real one (create_app, simulated bench, the console's Trainer) in a fresh data
folder, the 3D scene off. The baseline is the same first start with the models trained one
after another (a Trainer limited to one process), in the same run, in a second fresh folder.
Goal: <= 60 s wall, collection included, on 2 cores.

    python -m benchmarks.bench_bootstrap
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from fastapi.testclient import TestClient

from controllers.training.parallel import Trainer
from server.app import create_app
from server.jobs import Toolkit
from server.settings import Settings


def first_start(data_dir: Path, processes: int | None) -> tuple[float, float, int]:
    """(seconds to ready, seconds of them collecting, models registered)."""
    settings = Settings(data_dir=data_dir, scene_enabled=False, bootstrap="paper",
                        training_device="cpu")
    collected: list[float] = []
    started = time.perf_counter()

    def progress(step: str, done: int, total: int) -> None:
        if step == "collect" and done == total and not collected:
            collected.append(time.perf_counter() - started)

    app = create_app(settings, toolkit=Toolkit(train_model=Trainer("cpu", processes)),
                     bootstrap_progress=progress)
    with TestClient(app, base_url="http://127.0.0.1") as client:  # the Host it answers
        ready = time.perf_counter() - started
        models = len(client.get("/api/v1/models").json())
    return ready, collected[0] if collected else float("nan"), models


def main(argv: list[str] | None = None) -> None:
    del argv
    with tempfile.TemporaryDirectory() as parallel_dir, \
            tempfile.TemporaryDirectory() as serial_dir:
        ready, collect_s, models = first_start(Path(parallel_dir), None)
        print(f"first start, parallel training: {ready:.1f} s wall ({collect_s:.1f} s "
              f"collecting, {ready - collect_s:.1f} s training and loading), {models} models "
              "(goal <= 60 s)")
        serial, serial_collect, _ = first_start(Path(serial_dir), 1)
        print(f"first start, serial training: {serial:.1f} s wall ({serial_collect:.1f} s "
              f"collecting)")
    print(f"ratio serial / parallel: {serial / ready:.2f}x")


if __name__ == "__main__":
    main(sys.argv[1:])
