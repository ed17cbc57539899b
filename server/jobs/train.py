"""The training job: fit a model on a stored dataset and register it."""

from __future__ import annotations

from typing import Any

from server.jobs.context import JobContext
from server.registry import to_json


def training_fraction(update: Any) -> float:
    """Progress of a training run from its per-epoch TrainProgress (epoch, max_epochs)."""
    return min(max(float(update.epoch) / max(float(update.max_epochs), 1.0), 0.0), 1.0)


def run_train_job(ctx: JobContext) -> dict[str, Any]:
    """Train a model on a stored dataset and register it (optionally as the active one)."""
    p = ctx.params
    kit = ctx.toolkit
    dataset = ctx.registry.load_dataset(p["dataset_id"])
    state_columns = ("x_mm", "y_mm") if p.get("position_only") else None

    def progress(update: Any) -> None:
        ctx.progress(0.99 * training_fraction(update),
                     f"training {getattr(update, 'phase', '')} epoch {update.epoch}")

    model, report = kit.train_model(p["kind"], dataset, preset=p["preset"], seed=p["seed"],
                                    state_columns=state_columns, progress=progress)
    row = ctx.registry.add_model(
        model, name=p["name"], kind=p["kind"], dataset_id=p["dataset_id"],
        preset=p["preset"], seed=p["seed"], metrics=to_json(report), operator=ctx.operator,
        activate=bool(p.get("activate")))
    return {"model_id": row.id, "name": row.name, "kind": row.kind}


