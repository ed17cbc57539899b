"""First start on the simulator: collect the default dataset and train the default models.

Everything is cached under the artifact folder (``datasets/default``, ``models/default-<kind>``;
on a store several rigs share, ``<rig_id>-default`` and so on) and recorded in the store, so
a later start finds this rig's rows and returns at once; a store that
was deleted is rebuilt from the cached folders without collecting or training again. The
preset ``paper`` uses the paper's protocol (2,586 samples), ``small`` a short one (a quick
first look); ``off`` skips it. Both train with the ``fast`` preset, a budget of 1,200
updates: on the default dataset its held-out error is 1 to 5 % below the earlier
epoch-based fast preset's, which was 8 to 21 % above the ``paper`` training preset's at an
eighth of its time (docs/models.md); train with ``paper`` through the API or
``catheter train`` to reproduce the paper's protocol.

Besides the active full-state model per kind, it trains the variants the experiments need
(Exp 1 plans on x, y only: ``default-<kind>-xy``), inactive, so that a first start can run
every experiment. With ``small`` they add about as much training as the defaults (seconds).

The models are independent, so a toolkit whose ``train_model`` can train many at once
(``controllers.training.parallel.Trainer``, the console's) trains them in parallel
processes, one per core, started before the collection so that their start-up overlaps
it; each model is registered as it finishes. Any other ``train_model`` (a
test's fake) trains them one after another.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from controllers.control import METHOD_KINDS
from hardware.collect import TRIAL_SETS
from hardware.dataset import MANIFEST_NAME, Dataset
from hardware.errors import ConfigError, DatasetError
from hardware.session import RigSession
from server.db.tables import DatasetRow
from server.jobs import training_fraction
from server.registry import ModelRegistry, to_json
from server.settings import Settings

log = logging.getLogger(__name__)

BootstrapProgress = Callable[[str, int, int], None]
"""progress(step, done, total): step is "collect", "train <kind>" or, for the variant an
experiment needs, "train <kind>-<states>" (e.g. "train nink-xy")."""

DEFAULT_DATASET = "default"
DEFAULT_KINDS = tuple(dict.fromkeys(METHOD_KINDS.values()))
PROTOCOL_SIZES = {**TRIAL_SETS, "small": (150, 150, 150, 150)}
"""The first start's collection by the `bootstrap` setting: ``paper`` (the default, a start
within a minute), ``paper3x`` (the set that measured best, about three times the wait)."""
TRAINING_PRESET = "fast"
BOOTSTRAP_SEED = 0
OPERATOR = "bootstrap"


def bootstrap(settings: Settings, session: RigSession, registry: ModelRegistry, toolkit: Any,
              progress: BootstrapProgress | None = None) -> None:
    """Make sure a dataset and one active model per kind exist (simulator only)."""
    if settings.bootstrap == "off":
        return
    if not session.is_simulated:
        log.info("real rig: no automatic collection; collect a dataset through the API")
        return
    report = progress or (lambda step, done, total: None)
    # A toolkit that trains in worker processes starts them before a collection, so that
    # their start-up (torch's import, seconds each) overlaps it.
    start_workers = getattr(toolkit.train_model, "start_workers", None)
    workers = (start_workers() if start_workers is not None and _must_collect(registry)
               else None)
    try:
        _bootstrap(settings, session, registry, toolkit, report, workers)
    finally:
        if workers is not None:
            workers.close()


def _bootstrap(settings: Settings, session: RigSession, registry: ModelRegistry, toolkit: Any,
               report: BootstrapProgress, workers: Any) -> None:
    dataset_row = _default_dataset(settings, session, registry, toolkit, report)
    full = tuple(dataset_row.state_columns)
    needed = dict.fromkeys(tuple(spec.state_columns) for spec in toolkit.experiments.values())
    missing: list[tuple[str, tuple[str, ...] | None]] = []
    for columns in (full, *(c for c in needed if c != full)):
        for kind in DEFAULT_KINDS:
            if any(tuple(m.state_columns) == columns
                   for m in registry.list_models(kind, rig=registry.rig_id)):
                continue
            state_columns = None if columns == full else columns
            if not _register_cached(kind, state_columns, dataset_row, registry, toolkit):
                missing.append((kind, state_columns))
    if missing:
        _train_defaults(missing, dataset_row, registry, toolkit, report, workers)


def states_suffix(state_columns: tuple[str, ...] | None) -> str:
    """"" for the dataset's own states, "-xy" for ("x_mm", "y_mm"): model names say which."""
    if state_columns is None:
        return ""
    return "-" + "".join(c.split("_")[0] for c in state_columns)


def _must_collect(registry: ModelRegistry) -> bool:
    """True when this rig has no dataset, recorded or cached: a first start collects."""
    return not (registry.list_datasets(rig=registry.rig_id)
                or (_dataset_folder(registry) / MANIFEST_NAME).is_file())


def _dataset_folder(registry: ModelRegistry) -> Path:
    return registry.datasets_dir / registry.rig_scoped_name(DEFAULT_DATASET)


def _default_dataset(settings: Settings, session: RigSession, registry: ModelRegistry,
                     toolkit: Any, report: BootstrapProgress) -> DatasetRow:
    rows = registry.list_datasets(rig=registry.rig_id)
    if rows:
        return rows[0]
    name = registry.rig_scoped_name(DEFAULT_DATASET)
    folder = _dataset_folder(registry)
    if (folder / MANIFEST_NAME).is_file():
        log.info("registering the cached dataset %s", folder)
        dataset = Dataset.load(folder)
        return registry.add_dataset(dataset, name, "bootstrap", OPERATOR, folder=folder)
    protocol = toolkit.collection_protocol(trial_sizes=PROTOCOL_SIZES[settings.bootstrap])
    log.info("first start: collecting the default dataset (%d samples)", protocol.n_samples)
    with session.claim("console bootstrap"):
        dataset = toolkit.collect_dataset(
            session, protocol, seed=BOOTSTRAP_SEED,
            progress=lambda done, total: report("collect", done, total))
    return registry.add_dataset(dataset, name, "bootstrap", OPERATOR)


def _model_name(registry: ModelRegistry, kind: str,
                state_columns: tuple[str, ...] | None) -> str:
    return registry.rig_scoped_name(f"default-{kind}{states_suffix(state_columns)}")


def _register_cached(kind: str, state_columns: tuple[str, ...] | None, dataset_row: DatasetRow,
                     registry: ModelRegistry, toolkit: Any) -> bool:
    """Register the cached folder of a default model, if there is one; only the full-state
    one is active."""
    name = _model_name(registry, kind, state_columns)
    folder = registry.models_dir / name
    if not folder.is_dir():
        return False
    log.info("registering the cached model %s", folder)
    model = toolkit.load_model(folder)
    metrics = to_json(model.manifest).get("metrics", {})
    registry.add_model(model, name=name, kind=kind, dataset_id=dataset_row.id,
                       preset=TRAINING_PRESET, seed=BOOTSTRAP_SEED, metrics=metrics,
                       operator=OPERATOR, activate=state_columns is None, folder=Path(folder))
    return True


def _train_defaults(missing: list[tuple[str, tuple[str, ...] | None]], dataset_row: DatasetRow,
                    registry: ModelRegistry, toolkit: Any, report: BootstrapProgress,
                    workers: Any) -> None:
    """Train the missing default models, in parallel where the toolkit can (in `workers`
    when started early), and register each as it finishes."""
    dataset = Dataset.load(registry.artifact_path(dataset_row))
    steps = [f"train {kind}{states_suffix(columns)}" for kind, columns in missing]
    log.info("first start: training %s (preset %s)", ", ".join(s[6:] for s in steps),
             TRAINING_PRESET)

    def on_progress(index: int, update: Any) -> None:
        report(steps[index], int(100 * training_fraction(update)), 100)

    def register(index: int, model: Any, train_report: Any) -> None:
        kind, columns = missing[index]
        registry.add_model(model, name=_model_name(registry, kind, columns), kind=kind,
                           dataset_id=dataset_row.id, preset=TRAINING_PRESET,
                           seed=BOOTSTRAP_SEED, metrics=to_json(train_report),
                           operator=OPERATOR, activate=columns is None)
        report(steps[index], 100, 100)

    train_many = getattr(toolkit.train_model, "train_many", None)
    if train_many is not None:
        from controllers.training.parallel import TrainJob

        jobs = [TrainJob(kind, columns, BOOTSTRAP_SEED, TRAINING_PRESET)
                for kind, columns in missing]
        outcomes = train_many(dataset, jobs, on_progress, return_exceptions=True,
                              pool=workers)
    else:
        outcomes = ((index, _train_one(toolkit, dataset, kind, columns, index, on_progress))
                    for index, (kind, columns) in enumerate(missing))
    for index, outcome in outcomes:
        if isinstance(outcome, (ConfigError, DatasetError)):
            kind, columns = missing[index]
            log.error("no default %s model on %s: %s", kind,
                      ", ".join(columns or dataset.state_columns), outcome)
        elif isinstance(outcome, Exception):
            raise outcome
        else:
            register(index, *outcome)


def _train_one(toolkit: Any, dataset: Dataset, kind: str, columns: tuple[str, ...] | None,
               index: int, on_progress: Callable[[int, Any], None]) -> Any:
    """(model, report) of one serial training, or the ConfigError/DatasetError it raised."""
    try:
        return toolkit.train_model(kind, dataset, preset=TRAINING_PRESET, seed=BOOTSTRAP_SEED,
                                   state_columns=columns,
                                   progress=lambda update: on_progress(index, update))
    except (ConfigError, DatasetError) as e:
        return e
