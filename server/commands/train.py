"""`catheter train`: fit one model kind (or all) on a dataset and save its artifact."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hardware.dataset import Dataset

STATE_SETS = {"pose": ("x_mm", "y_mm", "theta_deg"), "position": ("x_mm", "y_mm")}


def register(parser: argparse.ArgumentParser) -> None:
    from controllers.training import MODEL_KINDS, PRESETS
    from controllers.training.device import DEVICE_CHOICES

    parser.add_argument("--dataset", type=Path, required=True, help="dataset folder")
    parser.add_argument("--kind", choices=[*MODEL_KINDS, "all"], default="nink")
    parser.add_argument("--preset", choices=list(PRESETS), default="fast")
    parser.add_argument("--states", choices=list(STATE_SETS), default="pose",
                        help="pose (x, y, theta) or position (x, y)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--horizon", type=int, default=None, help="R of the R-step loss")
    parser.add_argument("--max-updates", type=int, default=None,
                        help="override the preset's budget in optimiser updates")
    parser.add_argument("--max-epochs", type=int, default=None,
                        help="train for this many epochs instead (an epoch budget)")
    parser.add_argument("--float64", action="store_true", help="train in float64")
    parser.add_argument("--device", choices=DEVICE_CHOICES, default="auto",
                        help="where NINK and LINK train: auto takes CUDA when torch sees it")
    parser.add_argument("--jobs", type=int, default=None,
                        help="models trained at once, one process each (default: one per "
                             "core; 1 trains them one after another here)")
    parser.add_argument("--out", type=Path, default=Path("data/models"),
                        help="folder; each model goes to OUT/<kind>")


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from controllers.models.artifact import save_model
    from controllers.training import MODEL_KINDS, TrainProgress
    from controllers.training.parallel import TrainJob, train_jobs

    dataset = Dataset.load(args.dataset)
    kinds = MODEL_KINDS if args.kind == "all" else (args.kind,)
    overrides: dict[str, object] = {}
    if args.horizon is not None:
        overrides["horizon"] = args.horizon
    if args.max_epochs is not None:
        overrides["max_epochs"] = args.max_epochs
    if args.max_updates is not None:
        overrides["max_updates"] = args.max_updates
    if args.float64:
        overrides["dtype"] = "float64"
    jobs = [TrainJob(kind, STATE_SETS[args.states], args.seed, args.preset, overrides)
            for kind in kinds]
    bars = [tqdm(desc=f"{kind} (waiting)", unit="round", position=i, leave=True)
            for i, kind in enumerate(kinds)]

    def progress(index: int, p: TrainProgress) -> None:
        bar = bars[index]
        if bar.total != p.max_epochs:
            bar.reset(total=p.max_epochs)
            bar.set_description(f"{kinds[index]} {p.phase}")
        bar.update(1)
        val = "-" if p.val_loss is None else f"{p.val_loss:.2e}"
        bar.set_postfix_str(f"train {p.train_loss:.2e} val {val}")

    try:
        for index, (model, report) in train_jobs(dataset, jobs, args.jobs, args.device,
                                                 progress):
            kind = kinds[index]
            bars[index].set_description(f"{kind} done")
            folder = save_model(model, args.out / kind)
            report.plot_curve(folder / "training_curve.png")
            (folder / "training_report.json").write_text(json.dumps(report.to_dict(),
                                                                    indent=2))
            rmse = ", ".join(f"{s} {v:.3f}" for s, v in report.held_out_rmse().items())
            tqdm.write(f"{kind}: {report.wall_time_s:.1f} s on {report.device}, "
                       f"{report.updates} updates, held-out trial {report.held_out_trials} "
                       f"R-step RMSE {rmse} -> {folder}")
    finally:
        for bar in bars:
            bar.close()
    return 0
