"""The collection job: the paper's random-walk protocol through the guarded rig."""

from __future__ import annotations

from typing import Any

from server.jobs.context import JobContext


def run_collect_job(ctx: JobContext) -> dict[str, Any]:
    """Collect a dataset with the paper's protocol through the guarded rig and store it."""
    p = ctx.params
    kit = ctx.toolkit
    protocol = kit.collection_protocol(trial_sizes=tuple(p["trial_sizes"]))
    dataset = kit.collect_dataset(
        ctx.rig, protocol, seed=p["seed"],
        progress=lambda done, total: ctx.progress(0.99 * done / total,
                                                  f"{done} of {total} samples"))
    row = ctx.registry.add_dataset(dataset, p["name"], "collected", ctx.operator)
    return {"dataset_id": row.id, "name": row.name, "n_samples": row.n_samples}

