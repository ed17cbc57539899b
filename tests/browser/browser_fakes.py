"""An in-memory HTTP API for the dashboard's browser tests, and the chromium flags.

`build_app` serves static/ at /dashboard beside an in-memory /api/v1 with the server's
response schemas (TrialPublic, TrialDetail, Table1Row, ...), so the pages are tested
against the documented field names; it records every query it answers. Imported by name
(`from browser_fakes import ...`; pyproject puts tests/browser on the path), not through
conftest.py, which holds only the fixtures.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path

from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import PlainTextResponse
from fastapi.staticfiles import StaticFiles

from controllers.metrics_tables import trial_count_row
from server.api.schemas import (
    ControllerPublic,
    HealthPublic,
    Page,
    Table1Row,
    Table2Row,
    TrialDetail,
    TrialPublic,
)
from server.api.schemas.rigs import RigPublic
from server.db.trials import SORTABLE_FIELDS

STATIC_DIR = Path(__file__).resolve().parents[2] / "static"
CHROMIUM_ARGS = ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-dev-shm-usage"]


def _sample(seq: int, target: tuple[float, float], start: tuple[float, float]) -> dict:
    """A trial sample converging on the target: what the worker stores per control step."""
    f = 1.0 - math.exp(-seq / 3.0)
    g = 1.0 - math.exp(-(seq + 1) / 3.0)
    x = start[0] + (target[0] - start[0]) * f
    y = start[1] + (target[1] - start[1]) * f
    return {
        "seq": seq, "time_s": 0.5 * seq, "phase": "execute", "stage_mm": 0.0,
        "commanded_kpa": [30.0 * g, 12.0 * g], "measured_kpa": [29.0 * f, 11.5 * f],
        "predicted_pose": {"x_mm": start[0] + (target[0] - start[0]) * g,
                           "y_mm": start[1] + (target[1] - start[1]) * g, "theta_deg": 5.0 * g},
        "measured_pose": {"x_mm": x + 0.4, "y_mm": y - 0.3, "theta_deg": 5.0 * f},
    }


def make_trial(trial_id: int, controller: str, status: str, experiment: str | None,
               error_mm: float | None, started_at: datetime, n_samples: int = 12,
               rig: str = "rig-a") -> dict:
    target = (70.0 + trial_id, -10.0 + 2.0 * trial_id)
    start = (80.0, 0.0)
    samples = [_sample(k, target, start) for k in range(n_samples)]
    final = samples[-1]["measured_pose"] if status == "succeeded" else None
    trial = {
        "id": trial_id, "job_id": trial_id, "rig_id": rig, "experiment": experiment,
        "controller": controller,
        "model_id": 1 if controller == "nnkm" else 5, "model_hash": "ab" * 32, "status": status,
        "target": {"x_mm": target[0], "y_mm": target[1], "theta_deg": 10.0},
        "imaging_budget": 0, "stage_offset_mm": 0.0, "steps": n_samples,
        "initial_pose": {"x_mm": 80.0, "y_mm": 0.0, "theta_deg": 0.0}, "final_pose": final,
        "position_error_mm": error_mm, "orientation_error_deg": None if error_mm is None else 1.0,
        "time_to_stable_s": None if error_mm is None else 4.5, "images_used": 0,
        "clipped_steps": 0, "seed": 0, "plant_config_hash": "cd" * 32,
        "software_version": "0.1.0", "operator": "operator",
        "error": None if status == "succeeded" else f"{status} by the test",
        "started_at": started_at.isoformat(), "finished_at": None,
        "provenance": {"seed": 0, "plant_config_hash": "cd" * 32}, "samples": samples,
    }
    return TrialDetail.model_validate(trial).model_dump(mode="json")


@dataclass
class DashboardApi:
    """The in-memory API and where it listens."""

    trials: list[dict]
    base_url: str = ""
    queries: list[dict] = field(default_factory=list)
    scene_url: str | None = "http://127.0.0.1:8080/"

    def add_trial(self, controller: str, status: str, experiment: str | None,
                  error_mm: float | None, started_at: datetime, rig: str = "rig-a") -> dict:
        trial = make_trial(len(self.trials) + 1, controller, status, experiment, error_mm,
                           started_at, rig=rig)
        self.trials.append(trial)
        return trial


def build_app(api: DashboardApi) -> FastAPI:
    app = FastAPI()

    def select(request: Request) -> list[dict]:
        q = dict(request.query_params)
        api.queries.append(q)
        rows = list(api.trials)
        for name in ("controller", "status", "experiment"):
            if q.get(name):
                rows = [r for r in rows if r[name] == q[name]]
        if q.get("rig"):
            rows = [r for r in rows if r["rig_id"] == q["rig"]]
        if q.get("model_id"):
            rows = [r for r in rows if r["model_id"] == int(q["model_id"])]
        if q.get("since"):
            since = datetime.fromisoformat(q["since"])
            rows = [r for r in rows if datetime.fromisoformat(r["started_at"]) >= since]
        if q.get("until"):
            until = datetime.fromisoformat(q["until"])
            rows = [r for r in rows if datetime.fromisoformat(r["started_at"]) < until]
        sort = q.get("sort", "-id")
        key = sort.lstrip("-")
        if key not in SORTABLE_FIELDS:  # the server's own list
            raise HTTPException(422, f"cannot sort by {key}")
        present = [r for r in rows if r[key] is not None]
        present.sort(key=lambda r: r[key], reverse=sort.startswith("-"))
        return present + [r for r in rows if r[key] is None]

    def public(row: dict) -> dict:
        return TrialPublic.model_validate(row).model_dump(mode="json")

    @app.get("/api/v1/trials")
    def trials(request: Request, limit: int = 50, offset: int = 0) -> dict:
        rows = select(request)
        items = [public(r) for r in rows[offset : offset + limit]]
        return Page[dict](items=items, total=len(rows), offset=offset, limit=limit).model_dump()

    def to_csv(rows: list[dict]) -> str:
        out = io.StringIO()
        writer = csv.writer(out)
        writer.writerow(["id", "controller", "status", "position_error_mm"])
        for r in rows:
            writer.writerow([r["id"], r["controller"], r["status"], r["position_error_mm"]])
        return out.getvalue()

    @app.get("/api/v1/trials/export.csv", response_class=PlainTextResponse)
    def trials_csv(request: Request) -> str:
        return to_csv(select(request))

    def find(trial_id: int) -> dict:
        for r in api.trials:
            if r["id"] == trial_id:
                return r
        raise HTTPException(404, f"no trial with id {trial_id}")

    @app.get("/api/v1/trials/{trial_id}")
    def trial(trial_id: int) -> dict:
        return find(trial_id)

    @app.get("/api/v1/trials/{trial_id}/samples.csv", response_class=PlainTextResponse)
    def trial_csv(trial_id: int) -> str:
        return to_csv([find(trial_id)])

    @app.get("/api/v1/summary/table1")
    def table1(request: Request) -> list[dict]:
        api.queries.append({"summary": "table1", **request.query_params})
        return [Table1Row(controller="nnkm", n_trials=3, avg_mm=1.234, std_mm=0.5, max_mm=2.0,
                          acc_1_5_pct=66.7, acc_3_5_pct=100.0).model_dump()]

    @app.get("/api/v1/summary/table2")
    def table2() -> list[dict]:
        return [Table2Row(controller="pcc", n_trials=5, position_avg_mm=3.21,
                          position_std_mm=1.0, orientation_avg_deg=4.56,
                          orientation_std_deg=2.0, mean_time_s=12.3).model_dump()]

    @app.get("/api/v1/summary/interactive")
    def interactive() -> list[dict]:
        return [trial_count_row("nnkm", 1, "nink-default",
                                ["succeeded", "succeeded", "failed", "cancelled"],
                                [1.0, 2.0, None, None]).model_dump()]

    @app.get("/api/v1/health")
    def health() -> dict:
        return HealthPublic(
            version="0.1.0", backend="simulated", rig_id="rig-a", connected=True,
            estop_latched=False,
            pressures_kpa=[0.0, 0.0], stage_mm=0.0, last_pose=None, rig_time_s=0.0,
            active_job_id=None, queued_jobs=0, token_required=False, scene_url=api.scene_url,
        ).model_dump(mode="json")

    @app.get("/api/v1/controllers")
    def controllers() -> list[dict]:
        return [
            ControllerPublic(name=n, model_kind=k, description=n, active_model_id=None)
            .model_dump() for n, k in (("nnkm", "nink"), ("pcc", "pcc"))
        ]

    @app.get("/api/v1/rigs")
    def rigs() -> list[dict]:
        seen = sorted({r["rig_id"] for r in api.trials} | {"rig-a"})
        return [RigPublic(rig_id=rig, this_console=rig == "rig-a", jobs=0,
                          trials=sum(r["rig_id"] == rig for r in api.trials)).model_dump()
                for rig in seen]

    @app.get("/api/v1/models")
    def models() -> dict:
        items = [{"id": 1, "name": "nink-default", "kind": "nink"},
                 {"id": 5, "name": "pcc-default", "kind": "pcc"}]
        return {"items": items, "total": 2, "offset": 0, "limit": 50}

    app.mount("/dashboard", StaticFiles(directory=STATIC_DIR, html=True), name="dashboard")
    return app


def default_trials() -> list[dict]:
    t0 = datetime(2026, 1, 5, 9, 0, tzinfo=UTC)
    plan = [("nnkm", "succeeded", "exp1", 1.2), ("pcc", "succeeded", "exp2", 3.4),
            ("nnkm", "failed", None, None), ("pcc", "cancelled", "exp1", None),
            ("nnkm", "succeeded", "exp1", 0.7)]
    return [make_trial(i + 1, c, s, e, err, t0 + timedelta(hours=i))
            for i, (c, s, e, err) in enumerate(plan)]
