"""The PCC fit on a large dataset: the sign search on a subsample plus one refinement, against
the search on every pair (the fit before; lsmr steps), in the same run.

Both fit the dataset's training trials (all but the last) and are scored on the held-out
last trial (R-step and whole-trial RMSE). Goal: <= 10 s on 45,000 samples at the same
held-out error.

    python -m benchmarks.bench_pcc [--dataset DIR] [--states x_mm y_mm]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from benchmarks.bench_training import load_dataset
from controllers.evaluation.report import evaluate_models
from controllers.models import pcc
from controllers.models.pcc import PCCModel


def _fit(train, test, search_pairs: int) -> tuple[float, float, dict]:
    saved, pcc.SEARCH_PAIRS = pcc.SEARCH_PAIRS, search_pairs
    try:
        started, cpu = time.perf_counter(), time.process_time()
        model = PCCModel().fit(train)
        wall, cpu = time.perf_counter() - started, time.process_time() - cpu
    finally:
        pcc.SEARCH_PAIRS = saved
    metrics = evaluate_models({"pcc": model}, test, 20).metrics_of("pcc")
    return wall, cpu, {r: {s: v["rmse"] for s, v in m.items()} for r, m in metrics.items()}


def _text(rmse: dict[str, float]) -> str:
    return " / ".join(f"{v:.4f}" for v in rmse.values())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").partition("\n")[0])
    parser.add_argument("--dataset", type=Path, default=None, help="dataset folder")
    parser.add_argument("--states", nargs="+", default=None, help="state columns to fit")
    args = parser.parse_args(argv or [])
    dataset, label = load_dataset(args.dataset)
    if args.states:
        dataset = dataset.with_states(args.states)
    train, test = dataset.split_by_trial()
    print(f"data: {label}; {train.n_samples} training samples, {dataset.n_input} inputs, "
          f"states {', '.join(dataset.state_columns)}")
    results = {}
    for name, pairs in (("subsample search + refinement", pcc.SEARCH_PAIRS),
                        ("search on every pair (before)", sys.maxsize)):
        wall, cpu, rmse = results[name] = _fit(train, test, pairs)
        print(f"  {name}: {wall:.1f} s wall, {cpu:.1f} s CPU; held-out R-step "
              f"{_text(rmse['r_step'])}, open loop {_text(rmse['open_loop'])}", flush=True)
    (new_wall, new_cpu, new), (old_wall, old_cpu, old) = results.values()
    print(f"ratio before / now: {old_wall / new_wall:.1f}x wall, {old_cpu / new_cpu:.1f}x CPU "
          "(goal: now <= 10 s at 45,000 samples)")
    worst = max(new[r][s] / old[r][s] - 1.0 for r in new for s in new[r])
    print(f"held-out RMSE now against before: at most {100 * worst:+.2f} %")


if __name__ == "__main__":
    main(sys.argv[1:])
