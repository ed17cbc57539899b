"""Wall time and held-out error of NINK trained with the ``paper`` and the ``fast`` preset.

Data: the collected dataset at data/datasets/default when it exists; else a fresh
collection on the simulated bench when it is installed (hardware.plant); else the
synthetic catheter of controllers.training.synthetic with the paper's trial sizes,
labelled SYNTHETIC in the output. Both presets train on the same trials and are scored on
the same held-out last trial (R-step RMSE, R = 20).
Goals: fast <= 30 s, paper <= 120 s, fast's held-out error no worse than paper's.

One training seed (0) by default. The error of one seed moves by several per cent from seed
to seed (docs/models.md), so `python -m benchmarks.bench_training --seeds 0 1 2` trains both
presets once per seed and compares the mean RMSE; the ratio is that of the summed wall times.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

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


def _rmse_text(rmse: dict[str, float]) -> str:
    return ", ".join(f"{s} {v:.3f}" for s, v in rmse.items())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").partition("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0],
                        help="training seeds; the comparison uses the mean RMSE over them")
    seeds = parser.parse_args(argv or []).seeds
    dataset, label = load_dataset()
    print(f"data: {label}; {dataset.n_samples} samples in {len(dataset.trial_ids())} trials")
    walls: dict[str, float] = {}
    means: dict[str, dict[str, float]] = {}
    for preset in ("fast", "paper"):
        walls[preset], per_seed = 0.0, []
        for seed in seeds:
            started = time.perf_counter()
            _, report = train_model("nink", dataset, preset=preset, seed=seed)
            wall = time.perf_counter() - started
            walls[preset] += wall
            per_seed.append(report.held_out_rmse())
            print(f"{preset:>5} seed {seed}: {wall:6.1f} s wall ({len(report.history)} epochs), "
                  f"held-out trial {report.held_out_trials} R-step RMSE "
                  + _rmse_text(per_seed[-1]), flush=True)
        means[preset] = {s: float(np.mean([r[s] for r in per_seed])) for s in per_seed[0]}
        if len(seeds) > 1:
            print(f"{preset:>5} mean of {len(seeds)} seeds: {_rmse_text(means[preset])}")
    summed = " (summed over the seeds)" if len(seeds) > 1 else ""
    print(f"ratio paper / fast wall time{summed}: {walls['paper'] / walls['fast']:.1f}x")
    worse = [s for s in means["fast"] if means["fast"][s] > means["paper"][s]]
    print("fast held-out RMSE no worse than paper on every state" if not worse
          else f"fast is worse than paper on {worse}")


if __name__ == "__main__":
    main(sys.argv[1:])
