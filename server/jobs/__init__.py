"""Jobs: the worker that owns the rig and runs one job at a time, and one module per job.

``worker`` (queue, e-stop, how a job ends), ``trial``, ``collect``, ``train``,
``experiment`` (the job functions), ``recorder`` (a trial and its samples in the store),
``context`` (what a job function gets), ``toolkit`` (the controllers-side functions).
"""

from server.jobs.context import ActiveJobState, JobContext
from server.jobs.toolkit import ExperimentSpec, Toolkit, paper_experiments
from server.jobs.train import training_fraction
from server.jobs.worker import Worker

__all__ = [
    "ActiveJobState",
    "ExperimentSpec",
    "JobContext",
    "Toolkit",
    "Worker",
    "paper_experiments",
    "training_fraction",
]
