"""`catheter train`: fit one model kind (or all) on a dataset and save its artifact."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hardware.dataset import TRIAL_COLUMN, Dataset
from hardware.errors import ConfigError

STATE_SETS = {"pose": ("x_mm", "y_mm", "theta_deg"), "position": ("x_mm", "y_mm")}


def register(parser: argparse.ArgumentParser) -> None:
    from controllers.training import MODEL_KINDS, PRESETS
    from controllers.training.device import DEVICE_CHOICES

    parser.add_argument("--dataset", type=Path, required=True, help="dataset folder")
    parser.add_argument("--kind", choices=[*MODEL_KINDS, "all"], default="nink")
    parser.add_argument("--preset", choices=list(PRESETS), default="fast")
    parser.add_argument("--states", default="pose",
                        help="pose (x, y, theta), position (x, y), or comma-separated state "
                             "columns of the dataset (e.g. x_mm,y_mm,bend_deg)")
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


def state_columns(choice: str, dataset: Dataset) -> tuple[str, ...]:
    """The states to train on: a named set, or any columns of the dataset that are not its
    inputs or its trial column."""
    columns = STATE_SETS.get(choice) or tuple(c.strip() for c in choice.split(",")
                                              if c.strip())
    unknown = [c for c in columns if c not in dataset.columns]
    if not columns or unknown:
        raise ConfigError(f"--states {choice!r}: {unknown or 'no columns'} not in the "
                          f"dataset's columns {list(dataset.columns)}; or use "
                          f"{' or '.join(STATE_SETS)}")
    reserved = [c for c in columns if c in dataset.input_columns or c == TRIAL_COLUMN]
    if reserved:
        raise ConfigError(f"--states {choice!r}: {reserved} are inputs or the trial column")
    return columns


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from controllers.models.artifact import save_model
    from controllers.training import MODEL_KINDS, TrainProgress
    from controllers.training.parallel import TrainJob, train_jobs

    dataset = Dataset.load(args.dataset)
    states = state_columns(args.states, dataset)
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
    jobs = [TrainJob(kind, states, args.seed, args.preset, overrides)
            for kind in kinds]
    # No monitor thread (it only retunes a stalled bar's refresh): a process that runs one
    # thread forks its training workers (controllers.training.parallel.start_method).
    tqdm.monitor_interval = 0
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
