"""Fig. 5 reproduction: every model's per-state RMSE and Acc in both regimes, as files.

``evaluate_models`` scores models on held-out data; ``EvaluationResult.write`` writes a
markdown table, a CSV file and a PNG bar chart (matplotlib's Agg backend, no display).
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.evaluation.metrics import ACC_FRACTION, accuracy, rmse, state_range
from controllers.evaluation.regimes import Predictor, open_loop_predictions, r_step_predictions
from controllers.models.delay import delay_view
from hardware.dataset import Dataset

REGIMES = ("r_step", "open_loop")
CSV_FIELDS = ("model", "regime", "state", "rmse", "acc", "state_range", "n_samples")


@dataclass(frozen=True)
class MetricRow:
    model: str
    regime: str
    state: str
    rmse: float
    acc: float
    state_range: float
    n_samples: int


@dataclass(frozen=True)
class EvaluationResult:
    """One row per (model, regime, state); ``horizon`` is R of the R-step regime."""

    rows: tuple[MetricRow, ...]
    horizon: int
    held_out_trials: tuple[int, ...]

    def metrics_of(self, model: str) -> dict[str, dict[str, dict[str, float]]]:
        """{regime: {state: {"rmse": .., "acc": ..}}} for one model (manifest-ready)."""
        out: dict[str, dict[str, dict[str, float]]] = {}
        for r in self.rows:
            if r.model == model:
                out.setdefault(r.regime, {})[r.state] = {"rmse": r.rmse, "acc": r.acc}
        return out

    def ranking(self, regime: str = "r_step") -> list[tuple[str, float]]:
        """Models by mean RMSE over the states normalised by their range, best first."""
        scores: dict[str, list[float]] = {}
        for r in self.rows:
            if r.regime == regime:
                scores.setdefault(r.model, []).append(r.rmse / max(r.state_range, 1e-12))
        return sorted(((m, float(np.mean(v))) for m, v in scores.items()), key=lambda t: t[1])

    def markdown(self) -> str:
        states = list(dict.fromkeys(r.state for r in self.rows))
        lines = []
        for regime in REGIMES:
            title = f"R-step (R = {self.horizon})" if regime == "r_step" else "Full open loop"
            lines += [f"### {title}, held-out trials {list(self.held_out_trials)}", "",
                      "| model | " + " | ".join(f"RMSE {s}" for s in states) + " | "
                      + " | ".join(f"Acc {s}" for s in states) + " |",
                      "| --- |" + " ---: |" * (2 * len(states))]
            for model in dict.fromkeys(r.model for r in self.rows):
                cells = {r.state: r for r in self.rows if r.model == model and r.regime == regime}
                rmses = [f"{cells[s].rmse:.3f}" if s in cells else "-" for s in states]
                accs = [f"{100 * cells[s].acc:.1f} %" if s in cells else "-" for s in states]
                lines.append(f"| {model} | " + " | ".join(rmses) + " | " + " | ".join(accs) + " |")
            lines.append("")
        lines.append(f"Acc: share of samples within {100 * ACC_FRACTION:.0f} % of the state's "
                     "range on the held-out data.")
        return "\n".join(lines) + "\n"

    def write(self, folder: str | Path) -> dict[str, Path]:
        """metrics.md, metrics.csv and metrics.png in `folder` (created)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        paths = {"markdown": folder / "metrics.md", "csv": folder / "metrics.csv",
                 "png": folder / "metrics.png"}
        paths["markdown"].write_text(self.markdown())
        with paths["csv"].open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(CSV_FIELDS)
            for r in self.rows:
                writer.writerow([r.model, r.regime, r.state, f"{r.rmse:.6g}", f"{r.acc:.6g}",
                                 f"{r.state_range:.6g}", r.n_samples])
        self._plot(paths["png"])
        return paths

    def _plot(self, path: Path) -> None:
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib import pyplot as plt

        models = list(dict.fromkeys(r.model for r in self.rows))
        states = list(dict.fromkeys(r.state for r in self.rows))
        fig, axes = plt.subplots(2, len(REGIMES), figsize=(5 * len(REGIMES), 7), squeeze=False)
        width = 0.8 / len(states)
        x = np.arange(len(models))
        for col, regime in enumerate(REGIMES):
            for row, metric in enumerate(("rmse", "acc")):
                ax = axes[row, col]
                for j, state in enumerate(states):
                    vals = [next((getattr(r, metric) for r in self.rows if r.model == m
                                  and r.regime == regime and r.state == state), np.nan)
                            for m in models]
                    ax.bar(x + (j - (len(states) - 1) / 2) * width,
                           np.asarray(vals) * (100 if metric == "acc" else 1), width, label=state)
                ax.set_xticks(x, models)
                ax.set_ylabel("Acc (%)" if metric == "acc" else "RMSE (mm or deg)")
                ax.set_title(f"{regime.replace('_', '-')}: {metric.upper()}")
        axes[0, 0].legend()
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)


def evaluate_models(models: Mapping[str, Predictor], held_out: Dataset, horizon: int,
                    ranges: np.ndarray | None = None) -> EvaluationResult:
    """Score each model on `held_out` in both regimes.

    Each model sees the held-out data with its own state columns, so position-only and pose
    models can be compared on the states they share. ``ranges`` (per state of the held-out
    dataset's columns) sets Acc's sigma; by default the held-out data's own range.
    """
    rows: list[MetricRow] = []
    all_ranges = dict(zip(held_out.state_columns,
                          state_range(held_out.states) if ranges is None else ranges,
                          strict=True))
    for name, model in models.items():
        data = held_out.with_states(model.state_columns_)
        model_ranges = np.array([all_ranges.get(c, np.ptp(data.column(c)))
                                 for c in model.state_columns_])
        # a model with memory predicts from each window's true history (its first states)
        predictor, scored = delay_view(model, data)
        n = len(model.state_columns_)
        for regime in REGIMES:
            if regime == "r_step":
                true, pred = r_step_predictions(predictor, scored, horizon)
            else:
                true, pred = open_loop_predictions(predictor, scored)
            true, pred = true[:, :n], pred[:, :n]
            errs, accs = rmse(true, pred), accuracy(true, pred, model_ranges)
            rows += [MetricRow(name, regime, s, float(e), float(a), float(g), len(true))
                     for s, e, a, g in zip(model.state_columns_, errs, accs, model_ranges,
                                           strict=True)]
    return EvaluationResult(tuple(rows), horizon, tuple(held_out.trial_ids()))
