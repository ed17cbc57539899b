"""Independent models trained side by side, one worker process per core.

Each job is one ``train_model`` call in a worker process. A process that runs one thread
(the CLI, the benchmarks) forks its workers: they inherit torch and the training code,
imported here first, and start in milliseconds rather than the 2 to 3 s a fresh
interpreter spends importing them. A process with other threads (the server at its first
start) spawns them instead (``spawn``: a fresh interpreter), since a fork copies whatever
lock another thread holds at that moment. Training uses one torch thread in a worker as it
does in serial (``TrainConfig.torch_threads``), so a job gives the same weights in parallel
as in serial, forked or spawned (tested). BLAS (numpy, scipy) runs one thread too, in the
workers and in serial alike, held there by ``threadpool_limits`` around each job (a forked
worker's BLAS was loaded by its parent, with its parent's thread count): a multi-threaded
least squares sums in another order (MBKM's weights differed by 1e-13), and two processes
with two BLAS threads each on two cores made the PCC fit's small matrix products up to 100x
slower (measured under load). The jobs start longest first (neural models before the
closed-form fits), so that the short ones fill in at the end.
A :class:`WorkerPool` can be started ahead of its jobs: a spawned worker imports torch and
the training code as it starts (seconds), which then overlaps the caller's other work (the
first start's collection).
Progress comes back through a queue and reaches the caller's callback in the calling
process, with the job's index.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from threadpoolctl import threadpool_limits

from controllers.training.api import TrainReport, train_model
from controllers.training.neural import TrainProgress
from hardware.dataset import Dataset

JobProgress = Callable[[int, TrainProgress], None]
"""progress(job index, TrainProgress) for the job at that index of the list."""

_START_ORDER = {"nink": 0, "link": 1, "pcc": 2, "mbkm": 3, "ssm": 4}
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_POLL_S = 0.1
_progress_queue: Any = None  # the worker's end of the progress queue


@dataclass(frozen=True)
class TrainJob:
    """One ``train_model`` call: kind, states (None: the dataset's), seed, preset, overrides."""

    kind: str
    state_columns: tuple[str, ...] | None = None
    seed: int = 0
    preset: str = "fast"
    overrides: Mapping[str, Any] = field(default_factory=dict)


def available_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


Outcome = tuple[Any, TrainReport] | Exception
"""(model, report), or with ``return_exceptions`` the exception a job raised."""


def train_jobs(dataset: Dataset, jobs: Sequence[TrainJob], processes: int | None = None,
               device: str = "cpu", progress: JobProgress | None = None,
               return_exceptions: bool = False,
               pool: WorkerPool | None = None) -> Iterator[tuple[int, Outcome]]:
    """Train every job on `dataset`; yields (job index, (model, report)) as each finishes.

    ``processes`` None: one per available core, at most one per job; 1 trains the jobs in
    this process, in order. ``pool``: train in these started workers instead (the caller
    closes them). A job that raises stops the rest, unless ``return_exceptions``: then its
    exception is yielded in place of its (model, report).
    """
    if pool is not None:
        yield from pool.run(dataset, jobs, device, progress, return_exceptions)
        return
    processes = min(processes or available_cores(), len(jobs))
    if processes <= 1:
        for index, job in enumerate(jobs):
            try:
                yield index, _train(dataset, job, device, _callback(progress, index))
            except Exception as e:
                if not return_exceptions:
                    raise
                yield index, e
        return
    with WorkerPool(processes) as own:
        yield from own.run(dataset, jobs, device, progress, return_exceptions)


def start_order(jobs: Sequence[TrainJob]) -> list[int]:
    """Job indices, longest kind first (neural before closed-form), else in list order."""
    return sorted(range(len(jobs)), key=lambda i: _START_ORDER.get(jobs[i].kind, 0))


def start_method() -> str:
    """How a pool made now starts its workers: ``fork`` when this process runs one thread
    and the platform forks, else ``spawn``."""
    if threading.active_count() == 1 and "fork" in multiprocessing.get_all_start_methods():
        return "fork"
    return "spawn"


class WorkerPool:
    """Training worker processes, started when the pool is made (:func:`start_method`).

    Forked workers inherit torch and the training code, imported in this process first;
    spawned ones import them in their initializer, so a pool made ahead of its jobs does
    that start-up (seconds a process) while the caller works on. Close it (or use it as a
    context manager) when done.
    """

    def __init__(self, processes: int | None = None) -> None:
        self.processes = processes or available_cores()
        self.start_method = start_method()
        if self.start_method == "fork":
            _import_training()  # once, here, for every worker to inherit
        context = multiprocessing.get_context(self.start_method)
        self._events = context.Queue()
        self._executor = ProcessPoolExecutor(self.processes, mp_context=context,
                                             initializer=_init_worker,
                                             initargs=(self._events,
                                                       self.start_method == "fork"))
        with _one_thread_in_new_processes():
            # The executor starts a process per submitted task while it has fewer than
            # `processes`: one no-op task each starts them all now. (Forking, it starts
            # them all at the first task, before its manager thread: none is copied.)
            for _ in range(self.processes):
                self._executor.submit(int)

    def run(self, dataset: Dataset, jobs: Sequence[TrainJob], device: str = "cpu",
            progress: JobProgress | None = None,
            return_exceptions: bool = False) -> Iterator[tuple[int, Outcome]]:
        """train_jobs on these workers, longest jobs first (:func:`start_order`)."""
        pending: dict[Future, int] = {
            self._executor.submit(_run_in_worker, i, dataset, jobs[i], device): i
            for i in start_order(jobs)}
        try:
            while pending:
                done, _ = wait(pending, timeout=_POLL_S, return_when=FIRST_COMPLETED)
                _forward(self._events, progress)
                for future in done:
                    index = pending.pop(future)
                    error = future.exception()
                    if error is not None and not return_exceptions:
                        raise error
                    yield index, error if error is not None else future.result()
        finally:
            for future in pending:
                future.cancel()
        _forward(self._events, progress)

    def close(self) -> None:
        """Stop the workers without waiting for them to exit: a worker's exit (tearing down
        torch) took 4 s under load, time the caller has better uses for (the first start's
        app is ready that much sooner). Jobs not started are cancelled."""
        self._executor.shutdown(wait=False, cancel_futures=True)

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@contextmanager
def _one_thread_in_new_processes() -> Iterator[None]:
    """Processes started inside the block run one BLAS/OpenMP thread, unless the caller's
    environment says otherwise; this process's environment is restored afterwards."""
    saved = {name: os.environ.get(name) for name in _THREAD_VARIABLES}
    for name in _THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _train(dataset: Dataset, job: TrainJob, device: str,
           progress: Callable[[TrainProgress], None] | None) -> tuple[Any, TrainReport]:
    """The job, with one BLAS thread: in serial, and in a worker whatever its parent's."""
    with threadpool_limits(limits=1):
        return train_model(job.kind, dataset, preset=job.preset, seed=job.seed,
                           state_columns=job.state_columns, progress=progress,
                           device=device, **job.overrides)


def _callback(progress: JobProgress | None,
              index: int) -> Callable[[TrainProgress], None] | None:
    if progress is None:
        return None
    return lambda update: progress(index, update)


def _init_worker(events: Any, forked: bool) -> None:
    """Keep the progress queue; have what every job needs imported (:func:`_import_training`),
    so that a pool started early has. A forked worker runs one torch thread, as a spawned one
    does from its environment: it inherits its parent's thread count, and GNU OpenMP (torch's)
    hangs in a forked child that runs several threads after its parent ran a team of them
    (seen here: a 4-million-element op never returned; with one thread it took 0.2 s)."""
    global _progress_queue
    _progress_queue = events
    _import_training()
    if forked:
        import torch

        torch.set_num_threads(1)


def _import_training() -> None:
    """Import what every job needs: the training code, and torch._dynamo, which torch's
    optimisers import at their first step (about 1 s, 2 s under load)."""
    import torch._dynamo  # noqa: F401

    import controllers.training.api  # noqa: F401


def _run_in_worker(index: int, dataset: Dataset, job: TrainJob,
                   device: str) -> tuple[Any, TrainReport]:
    return _train(dataset, job, device, lambda update: _progress_queue.put((index, update)))


def _forward(events: Any, progress: JobProgress | None) -> None:
    """Hand the workers' progress reports so far to `progress`, in the calling process."""
    while True:
        try:
            index, update = events.get_nowait()
        except queue.Empty:
            return
        if progress is not None:
            progress(index, update)


@dataclass(frozen=True)
class Trainer:
    """``train_model`` on one device, which can also train many models at once.

    The console's toolkit trains with one (its device is the ``training_device`` setting):
    called like ``train_model``, it trains one model; ``train_many`` trains independent jobs
    in parallel processes (the first start's default models).
    """

    device: str = "cpu"
    processes: int | None = None

    def __call__(self, kind: str, dataset: Dataset, **kwargs: Any) -> tuple[Any, TrainReport]:
        return train_model(kind, dataset, device=self.device, **kwargs)

    def train_many(self, dataset: Dataset, jobs: Sequence[TrainJob],
                   progress: JobProgress | None = None, return_exceptions: bool = False,
                   pool: WorkerPool | None = None) -> Iterator[tuple[int, Outcome]]:
        return train_jobs(dataset, jobs, self.processes, self.device, progress,
                          return_exceptions, pool)

    def start_workers(self) -> WorkerPool | None:
        """Workers for a later ``train_many(..., pool=)``, starting now; None when this
        trainer trains in its own process (``processes`` 1, or one core)."""
        processes = self.processes or available_cores()
        return WorkerPool(processes) if processes > 1 else None
