"""`catheter evaluate`: score saved models on a dataset's held-out trial (paper Fig. 5)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from hardware.dataset import Dataset

log = logging.getLogger(__name__)


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", type=Path, required=True, help="dataset folder")
    parser.add_argument("--models", type=Path, nargs="+", required=True,
                        help="model artifact folders, or folders holding several")
    parser.add_argument("--horizon", type=int, default=None,
                        help="R of the R-step regime (default: each model's training R)")
    parser.add_argument("--out", type=Path, default=Path("data/evaluation"))


def _artifact_folders(paths: list[Path]) -> list[Path]:
    found = []
    for path in paths:
        if (path / "manifest.json").is_file():
            found.append(path)
        else:
            found += sorted(p.parent for p in path.glob("*/manifest.json"))
    return found


def run(args: argparse.Namespace) -> int:
    from controllers.evaluation import evaluate_models
    from controllers.models.artifact import load_model
    from controllers.training import DEFAULT_HORIZON
    from hardware.errors import ModelArtifactError

    dataset = Dataset.load(args.dataset)
    _, held_out = dataset.split_by_trial()
    folders = _artifact_folders(args.models)
    if not folders:
        raise ModelArtifactError(f"no model artifacts under {[str(p) for p in args.models]}")
    models, horizons = {}, set()
    for folder in folders:
        model = load_model(folder)
        name = model.kind if model.kind not in models else f"{model.kind}:{folder.name}"
        trained_on = model.manifest.get("dataset", {}).get("content_hash")
        if trained_on != dataset.content_hash():
            print(f"warning: {name} was trained on another dataset; its held-out trial "
                  "may have been training data for it")
        horizons.add(model.manifest.get("metrics", {}).get("horizon", DEFAULT_HORIZON))
        models[name] = model
    horizon = args.horizon or (horizons.pop() if len(horizons) == 1 else DEFAULT_HORIZON)
    result = evaluate_models(models, held_out, horizon)
    paths = result.write(args.out)
    print(result.markdown())
    ranking = " > ".join(name for name, _ in result.ranking())
    print(f"ranking by R-step RMSE / range, best first: {ranking}")
    print(f"written: {', '.join(str(p) for p in paths.values())}")
    return 0
