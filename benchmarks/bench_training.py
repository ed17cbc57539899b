"""Wall time and held-out error of NINK trained with the ``paper`` and the ``fast`` preset.

Data: the collected dataset at data/datasets/default when it exists; else a fresh
collection on the simulated bench when it is installed (hardware.plant); else the
synthetic catheter of controllers.training.synthetic with the paper's trial sizes,
labelled SYNTHETIC in the output. Both presets train on the same trials and are scored on
the same held-out last trial (R-step RMSE, R = 20).
Goals: fast <= 30 s, paper <= 120 s, fast's held-out error no worse than paper's.
"""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path

from controllers.training import train_model
from controllers.training.synthetic import simulate_catheter
from hardware.dataset import Dataset

DEFAULT_DATASET = Path("data/datasets/default")
PAPER_TRIALS = (500, 500, 500, 500, 586)


def load_dataset() -> tuple[Dataset, str]:
    """The best dataset available, with a label saying what it is."""
    if (DEFAULT_DATASET / "manifest.json").is_file():
        return Dataset.load(DEFAULT_DATASET), f"collected dataset {DEFAULT_DATASET}"
    if importlib.util.find_spec("hardware.plant") is not None:
        from hardware.collect import CollectionProtocol, collect_dataset
        from hardware.session import RigConfig, open_session

        with open_session(RigConfig(seed=0)) as session:
            data = collect_dataset(session, CollectionProtocol(trial_sizes=PAPER_TRIALS))
        return data, "fresh collection on the default simulated bench, seed 0"
    return (simulate_catheter(len(PAPER_TRIALS), list(PAPER_TRIALS), seed=0),
            "SYNTHETIC catheter (controllers.training.synthetic), not the simulated bench")


def main() -> None:
    dataset, label = load_dataset()
    print(f"data: {label}; {dataset.n_samples} samples in {len(dataset.trial_ids())} trials")
    results = {}
    for preset in ("fast", "paper"):
        started = time.perf_counter()
        _, report = train_model("nink", dataset, preset=preset, seed=0)
        wall = time.perf_counter() - started
        rmse = report.held_out_rmse()
        results[preset] = (wall, rmse)
        print(f"{preset:>5}: {wall:6.1f} s wall ({len(report.history)} epochs), held-out "
              f"trial {report.held_out_trials} R-step RMSE "
              + ", ".join(f"{s} {v:.3f}" for s, v in rmse.items()))
    (fast_s, fast_rmse), (paper_s, paper_rmse) = results["fast"], results["paper"]
    print(f"ratio paper / fast wall time: {paper_s / fast_s:.1f}x")
    worse = [s for s in fast_rmse if fast_rmse[s] > paper_rmse[s]]
    print("fast held-out RMSE no worse than paper on every state" if not worse
          else f"fast is worse than paper on {worse}")


if __name__ == "__main__":
    main()
