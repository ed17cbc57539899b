"""A training pool in a fresh, single-threaded process; run as a script, its checks.

A pool forks its workers only in a process that runs one thread, which a pytest process
need not be (earlier tests may leave threads), so the fork is checked in a process of its
own: ``python tests/controllers/forked_pool.py`` (test_training_scale.py does), with the
workers' progress coming back through the queue. The parent runs two BLAS/OpenMP threads
here, and a forked worker inherits its parent's loaded libraries with their thread counts,
so the job records the threads it trains with: one, as in serial, or the weights could
differ (a multi-threaded least squares sums in another order); and after it a large op,
which hangs in a forked child that runs several OpenMP threads after its parent ran a team
of them. Prints one line per check.
"""
from __future__ import annotations

import faulthandler
import sys
import threading
import warnings
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parents[2]))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from threadpoolctl import threadpool_info, threadpool_limits  # noqa: E402

from controllers.training import parallel  # noqa: E402
from controllers.training.synthetic import simulate_catheter  # noqa: E402


def _threads() -> list[int]:
    """Threads of torch and of every BLAS and OpenMP library loaded in this process."""
    return sorted({lib["num_threads"] for lib in threadpool_info()} | {torch.get_num_threads()})


def _large_op() -> None:
    """An op large enough for torch to run on all its threads (as a large dataset's
    evaluation does): in a forked child with several, GNU OpenMP hangs."""
    torch.tanh(torch.ones(4_000_000))


def _recording_threads(train: Callable[..., tuple]) -> Callable[..., tuple]:
    """`train`, then a large op, returning the threads it ran with after (model, report)."""
    def run(*args, **kwargs) -> tuple:
        outcome = (*train(*args, **kwargs), _threads())
        _large_op()
        return outcome
    return run


def main() -> None:
    assert threading.active_count() == 1, threading.enumerate()
    faulthandler.dump_traceback_later(300, exit=True)  # a hung worker fails the check
    threadpool_limits(limits=2)  # the parent's libraries: two threads each
    torch.set_num_threads(2)
    _large_op()  # the parent has run an OpenMP team of two threads
    parallel.train_model = _recording_threads(parallel.train_model)  # forked workers too
    data = simulate_catheter(n_trials=3, n_samples=120, seed=0)
    short = {"max_updates": 6, "validations": 3, "horizon": 5}
    jobs = [parallel.TrainJob("nink", seed=1, overrides=short),
            parallel.TrainJob("link", ("x_mm", "y_mm"), seed=2, overrides=short),
            parallel.TrainJob("mbkm"), parallel.TrainJob("ssm")]
    serial = dict(parallel.train_jobs(data, jobs, processes=1))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a fork with threads running warns (3.12+)
        with parallel.WorkerPool(2) as pool:
            print(f"start method {pool.start_method}")
            seen: list[tuple[int, int]] = []
            forked = dict(pool.run(data, jobs,
                                   progress=lambda index, p: seen.append((index, p.epoch))))
    print(f"progress from the workers: {sorted(seen)}")
    for index, job in enumerate(jobs):
        (a, _, threads_a), (b, _, threads_b) = serial[index], forked[index]
        if job.kind in ("nink", "link"):
            state_a, state_b = a.inner.net.state_dict(), b.inner.net.state_dict()
            same = all(torch.equal(state_a[k], state_b[k]) for k in state_a)
        else:
            same = np.array_equal(a.inner.A, b.inner.A) and np.array_equal(a.inner.B, b.inner.B)
        print(f"{job.kind}: {'same' if same else 'DIFFERENT'} weights forked and serial; "
              f"threads {threads_b} forked, {threads_a} serial")
    print(f"threads here after the pool: {_threads()}")

if __name__ == "__main__":
    main()
