"""``train_model``: one call that fits any model kind on a dataset and scores it.

Split by whole trials, never by snapshots: the dataset's last trial is the held-out test
trial (never seen in training); neural models also hold out the next-to-last trial for
validation (early stopping, the training curve) when at least three trials exist.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controllers.evaluation.report import evaluate_models
from controllers.models.delay import DelayEmbedded, embed_dataset
from controllers.models.linear import LinearStateSpace
from controllers.models.monomial import MonomialKoopman
from controllers.models.pcc import PCCModel
from controllers.training.config import TrainConfig, resolve_config
from controllers.training.device import resolve_device
from controllers.training.neural import ProgressCallback, train_neural
from hardware.dataset import Dataset
from hardware.errors import ConfigError
from hardware.version import software_version

log = logging.getLogger(__name__)

MODEL_KINDS = ("nink", "link", "mbkm", "ssm", "pcc")


@dataclass
class TrainReport:
    """What one training run did and how well the model predicts the held-out trial."""

    kind: str
    preset: str
    config: TrainConfig
    seed: int
    wall_time_s: float
    train_trials: list[int]
    validation_trials: list[int]
    held_out_trials: list[int]
    metrics: dict[str, Any]
    history: list[dict[str, Any]] = field(default_factory=list)
    best_epoch: int | None = None
    updates: int = 0
    device: str = "cpu"

    def held_out_rmse(self, regime: str = "r_step") -> dict[str, float]:
        """{state: RMSE} on the held-out trial."""
        return {s: v["rmse"] for s, v in self.metrics[regime].items()}

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "preset": self.preset, "config": self.config.model_dump(),
                "seed": self.seed, "wall_time_s": self.wall_time_s,
                "train_trials": self.train_trials, "validation_trials": self.validation_trials,
                "held_out_trials": self.held_out_trials, "metrics": self.metrics,
                "best_epoch": self.best_epoch, "updates": self.updates, "device": self.device,
                "history": self.history}

    def plot_curve(self, path: str | Path) -> Path:
        """Training curve (train and validation loss per epoch, log scale) as a PNG."""
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib import pyplot as plt

        path = Path(path)
        fig, ax = plt.subplots(figsize=(6, 4))
        phases = list(dict.fromkeys(h["phase"] for h in self.history))
        offset = 0
        for phase in phases:
            rows = [h for h in self.history if h["phase"] == phase]
            xs = [offset + h["epoch"] for h in rows]
            ax.plot(xs, [h["train_loss"] for h in rows], label=f"{phase}: train")
            if rows and rows[0]["val_loss"] is not None:
                ax.plot(xs, [h["val_loss"] for h in rows], "--", label=f"{phase}: validation")
            offset += len(rows)
        if self.history:
            ax.set_yscale("log")
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, f"{self.kind}: closed-form fit, no epochs", ha="center",
                    transform=ax.transAxes)
        ax.set_xlabel("epoch")
        ax.set_ylabel("loss (scaled units)")
        ax.set_title(f"{self.kind}, preset {self.preset}, seed {self.seed}")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


def train_model(
    kind: str,
    dataset: Dataset,
    preset: str | TrainConfig = "fast",
    seed: int = 0,
    state_columns: tuple[str, ...] | list[str] | None = None,
    progress: ProgressCallback | None = None,
    device: str = "cpu",
    **overrides: Any,
) -> tuple[Any, TrainReport]:
    """Fit a model of `kind` (one of MODEL_KINDS) and score it on the held-out last trial.

    ``state_columns`` picks the states (e.g. ("x_mm", "y_mm") for position-only);
    ``device`` ("auto", "cpu" or "cuda") is where NINK and LINK train (the other kinds are
    numpy fits); ``overrides`` replace fields of the preset's TrainConfig (e.g.
    ``max_updates=500``, or ``max_epochs=5`` for an epoch budget). The model's manifest
    records the dataset hash, seed, config, device, updates run, version and metrics.
    """
    if kind not in MODEL_KINDS:
        raise ConfigError(f"unknown model kind {kind!r}; choose one of {MODEL_KINDS}")
    config = resolve_config(preset, **overrides)
    neural = kind in ("nink", "link")
    device_name = resolve_device(device) if neural else "cpu"
    preset_name = preset if isinstance(preset, str) else "custom"
    data = dataset.with_states(state_columns) if state_columns else dataset
    fit_set, test = data.split_by_trial()
    delays = config.delays if kind != "pcc" else 0  # PCC is static: no memory to give it
    if delays:  # the models learn the delay-embedded states (controllers/models/delay.py)
        fit_set = embed_dataset(fit_set, delays)
    started = time.perf_counter()
    history: list[dict[str, Any]] = []
    best_epoch = None
    updates = 0
    val_ids: list[int] = []
    if neural:
        if len(fit_set.trial_ids()) >= 2:
            train, val = fit_set.split_by_trial()
            val_ids = val.trial_ids()
        else:
            train, val = fit_set, None
        model, history, best_epoch, updates = train_neural(
            kind, train, val, config, seed, progress, device_name,
            input_state_dims=data.n_state if delays else None)
    else:
        train = fit_set
        model = {"mbkm": lambda: MonomialKoopman(degree=config.monomial_degree,
                                                 ridge=config.ridge),
                 "ssm": lambda: LinearStateSpace(ridge=config.ridge),
                 "pcc": PCCModel}[kind]().fit(train)
    if delays:
        model = DelayEmbedded(model, delays, data.state_columns, data.input_columns)
    wall = time.perf_counter() - started
    result = evaluate_models({kind: model}, test, config.horizon)
    metrics = result.metrics_of(kind)
    report = TrainReport(kind, preset_name, config, seed, wall, train.trial_ids(), val_ids,
                         test.trial_ids(), metrics, history, best_epoch, updates, device_name)
    model.provenance = {
        "dataset": {"content_hash": dataset.content_hash(),
                    "source": dataset.manifest.get("source"), "n_samples": dataset.n_samples,
                    "train_trials": report.train_trials, "validation_trials": val_ids,
                    "held_out_trials": report.held_out_trials},
        "seed": seed,
        "training": {"preset": preset_name, **config.model_dump(), "wall_time_s": wall,
                     "epochs_run": len(history), "best_epoch": best_epoch,
                     "updates_run": updates, "device": device_name},
        "software_version": software_version(),
        "metrics": {"horizon": config.horizon, **metrics},
    }
    log.info("%s trained in %.1f s; held-out R-step RMSE %s", kind, wall,
             report.held_out_rmse())
    return model, report
