"""Cost and held-out error of NINK under training presets compared in one run.

Presets: ``fast`` (the preset: a budget in optimiser updates), ``fast-epochs`` (the fast
recipe with its earlier epoch budget, 60 epochs, every validation window scored: its cost
grows with the dataset) and ``paper`` (the paper's schedule, in epochs). Each trains NINK on
the same trials and is scored on the same held-out last trial, R-step (R = 20) and whole-trial
rollout RMSE; with several seeds the comparison uses the mean RMSE over them. The baseline
(the first preset named) is measured in the same run: the ratios are of the summed wall and
CPU times.

Data: ``--dataset DIR`` (any dataset folder: a large collection, an imported CSV); without
it the collected dataset at data/datasets/default when it exists, else a fresh collection
on the default simulated bench (seed 0), else the synthetic catheter of
controllers.training.synthetic with the paper's trial sizes, labelled SYNTHETIC.

    python -m benchmarks.bench_training                       # fast against paper, seed 0
    python -m benchmarks.bench_training --presets fast-epochs fast --seeds 0 1 2 \\
        --dataset DIR                                         # one of the datasets below
    python -m benchmarks.bench_training --presets fast-epochs fast --max-updates 2400 3600 \\
        --dataset DIR     # also the fast recipe with other update budgets (fast-2400, ...)

The datasets of docs/models.md "Training at scale":

    catheter collect --seed 0 --trials paper --out /tmp/tr/default  # the paper's 2,586 samples
    catheter collect --seed 0 --out /tmp/tr/sim45k \\
        --trials $(python -c "print(','.join(['2660'] * 17))")  # 45,220 simulated samples
    python -m benchmarks.hysteresis_arm_csv --csv /tmp/tr/arm.csv \\
        --dataset /tmp/tr/arm                                 # 45,248 samples, 3 inputs, CSV

Goals: on the default dataset fast's error no worse than fast-epochs' (today's preset before
the budget) and, against paper, fast <= 30 s at paper's error (missed, see docs/models.md);
on a 45,000-sample dataset fast <= 60 s, its error no worse than fast-epochs' in both
regimes over 3 seeds.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from controllers.training import train_model
from controllers.training.synthetic import simulate_catheter
from hardware.dataset import Dataset

DEFAULT_DATASET = Path("data/datasets/default")
PAPER_TRIALS = (500, 500, 500, 500, 586)
PRESETS: dict[str, tuple[str, dict[str, Any]]] = {
    "fast": ("fast", {}),
    "fast-epochs": ("fast", {"max_epochs": 60, "validation_windows": None}),
    "paper": ("paper", {}),
}
REGIMES = ("r_step", "open_loop")


def load_dataset(folder: Path | None = None) -> tuple[Dataset, str]:
    """The dataset asked for, or the best one available, with a label saying what it is."""
    if folder is not None:
        data = Dataset.load(folder)
        return data, f"{folder} ({data.manifest.get('source', 'collected')})"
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
    return " / ".join(f"{v:.3f}" for v in rmse.values())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").partition("\n")[0])
    parser.add_argument("--presets", nargs="+", choices=list(PRESETS), default=["fast", "paper"],
                        help="the first is the baseline of the ratios")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0],
                        help="training seeds; the comparison uses the mean RMSE over them")
    parser.add_argument("--max-updates", type=int, nargs="+", default=[], metavar="N",
                        help="also the fast recipe with a budget of N updates (fast-N), "
                             "after the presets")
    parser.add_argument("--dataset", type=Path, default=None, help="dataset folder")
    args = parser.parse_args(argv or [])
    presets = {**PRESETS, **{f"fast-{n}": ("fast", {"max_updates": n})
                             for n in args.max_updates}}
    args.presets += [f"fast-{n}" for n in args.max_updates]
    dataset, label = load_dataset(args.dataset)
    print(f"data: {label}; {dataset.n_samples} samples in {len(dataset.trial_ids())} trials")
    print(f"RMSE {' / '.join(dataset.state_columns)} on the held-out trial")
    walls = dict.fromkeys(args.presets, 0.0)
    cpus = dict.fromkeys(args.presets, 0.0)
    per_seed: dict[str, list[dict[str, dict[str, float]]]] = {n: [] for n in args.presets}
    # Seed by seed, every preset: a run cut short still compares the presets on its seeds.
    for seed in args.seeds:
        for name in args.presets:
            preset, overrides = presets[name]
            started, cpu_started = time.perf_counter(), time.process_time()
            _, report = train_model("nink", dataset, preset=preset, seed=seed, **overrides)
            wall = time.perf_counter() - started
            cpu = time.process_time() - cpu_started
            walls[name] += wall
            cpus[name] += cpu
            per_seed[name].append({r: report.held_out_rmse(r) for r in REGIMES})
            print(f"{name:>11} seed {seed}: {wall:6.1f} s wall, {cpu:6.1f} s CPU, "
                  f"{report.updates} updates ({len(report.history)} rounds); R-step "
                  f"{_rmse_text(per_seed[name][-1]['r_step'])}, open loop "
                  f"{_rmse_text(per_seed[name][-1]['open_loop'])}", flush=True)
    means = {name: {r: {s: float(np.mean([p[r][s] for p in runs])) for s in runs[0][r]}
                    for r in REGIMES} for name, runs in per_seed.items()}
    if len(args.seeds) > 1:
        for name in args.presets:
            print(f"{name:>11} mean of {len(args.seeds)} seeds: R-step "
                  f"{_rmse_text(means[name]['r_step'])}, open loop "
                  f"{_rmse_text(means[name]['open_loop'])}")
    base = args.presets[0]
    summed = " (summed over the seeds)" if len(args.seeds) > 1 else ""
    for name in args.presets[1:]:
        print(f"{name} / {base}{summed}: wall {walls[name] / walls[base]:.2f}x, "
              f"CPU {cpus[name] / cpus[base]:.2f}x")
        change = {f"{r} {s}": means[name][r][s] / means[base][r][s] - 1.0
                  for r in REGIMES for s in means[name][r]}
        print(f"{name} against {base}, mean held-out RMSE: "
              + ", ".join(f"{k} {100 * v:+.1f} %" for k, v in change.items()))
        worse = [k for k, v in change.items() if v > 0]
        print(f"{name} held-out RMSE no worse than {base} in every state and regime"
              if not worse else f"{name} is worse than {base} in {', '.join(worse)}")


if __name__ == "__main__":
    main(sys.argv[1:])
