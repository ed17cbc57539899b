"""`catheter train --kind all` on the default dataset: parallel processes against serial.

The five kinds (NINK, LINK, MBKM, SSM, PCC; fast preset, seed 0, pose) are trained one
after another in this process, then in one worker process per core
(controllers.training.parallel.train_jobs, what the command runs), in the same run. The
ratio is serial wall time over parallel wall time (process start-up included); the weights
must be the same. This process runs one thread, so the workers are forked (they inherit
torch and the training code; the server's first start spawns them). Goal: >= 1.7x on 2
cores.

    python -m benchmarks.bench_parallel_training [--dataset DIR] [--processes N]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.bench_training import load_dataset
from controllers.training import MODEL_KINDS
from controllers.training.parallel import TrainJob, available_cores, start_method, train_jobs


def _timed(dataset, jobs, processes: int) -> tuple[float, dict[int, tuple]]:
    started = time.perf_counter()
    outcomes = dict(train_jobs(dataset, jobs, processes=processes))
    return time.perf_counter() - started, outcomes


def _weights(model) -> list[np.ndarray]:
    model = getattr(model, "inner", model)  # a delay-embedded model's own
    return [model.params_] if model.kind == "pcc" else [model.A, model.B]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").partition("\n")[0])
    parser.add_argument("--dataset", type=Path, default=None, help="dataset folder")
    parser.add_argument("--processes", type=int, default=None,
                        help="worker processes (default: one per core)")
    args = parser.parse_args(argv or [])
    dataset, label = load_dataset(args.dataset)
    processes = args.processes or available_cores()
    print(f"data: {label}; {dataset.n_samples} samples; {processes} processes on "
          f"{available_cores()} cores")
    jobs = [TrainJob(kind) for kind in MODEL_KINDS]
    serial_s, serial = _timed(dataset, jobs, 1)
    print(f"workers started by {start_method()}")
    parallel_s, parallel = _timed(dataset, jobs, processes)
    for index, job in enumerate(jobs):
        (_, report), (_, other) = serial[index], parallel[index]
        print(f"  {job.kind}: {report.wall_time_s:5.1f} s serial, {other.wall_time_s:5.1f} s "
              f"in a worker")
    same = all(np.array_equal(a, b) for i in serial
               for a, b in zip(_weights(serial[i][0]), _weights(parallel[i][0]), strict=True))
    print(f"serial {serial_s:.1f} s, parallel {parallel_s:.1f} s wall: "
          f"{serial_s / parallel_s:.2f}x (goal >= 1.7x on 2 cores)")
    print("the same weights in parallel as in serial" if same
          else "WEIGHTS DIFFER between parallel and serial")


if __name__ == "__main__":
    main(sys.argv[1:])
