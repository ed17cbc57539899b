"""First start on the simulator: collect the default dataset and train the default models.

Everything is cached under the artifact folder (``datasets/default``, ``models/default-<kind>``;
on a store several rigs share, ``<rig_id>-default`` and so on) and recorded in the store, so
a later start finds this rig's rows and returns at once; a store that
was deleted is rebuilt from the cached folders without collecting or training again. The
preset ``paper`` uses the paper's protocol (2,586 samples), ``small`` a short one (a quick
first look); ``off`` skips it. Both train with the ``fast`` preset: about 8x quicker than
the ``paper`` training preset, at a held-out error 8 to 21 % higher (mean of five seeds,
docs/models.md); train with ``paper`` through the API or ``catheter train`` to reproduce
the paper's protocol.

Besides the active full-state model per kind, it trains the variants the experiments need
(Exp 1 plans on x, y only: ``default-<kind>-xy``), inactive, so that a first start can run
every experiment. With ``small`` they add about as much training as the defaults (seconds).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from controllers.control import METHOD_KINDS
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
PROTOCOL_SIZES = {"paper": (500, 500, 500, 500, 586), "small": (150, 150, 150, 150)}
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
    dataset_row = _default_dataset(settings, session, registry, toolkit, report)
    full = tuple(dataset_row.state_columns)
    needed = dict.fromkeys(tuple(spec.state_columns) for spec in toolkit.experiments.values())
    for columns in (full, *(c for c in needed if c != full)):
        for kind in DEFAULT_KINDS:
            if any(tuple(m.state_columns) == columns
                   for m in registry.list_models(kind, rig=registry.rig_id)):
                continue
            try:
                _default_model(kind, None if columns == full else columns, dataset_row,
                               registry, toolkit, report)
            except (ConfigError, DatasetError) as e:
                log.error("no default %s model on %s: %s", kind, ", ".join(columns), e)


def states_suffix(state_columns: tuple[str, ...] | None) -> str:
    """"" for the dataset's own states, "-xy" for ("x_mm", "y_mm"): model names say which."""
    if state_columns is None:
        return ""
    return "-" + "".join(c.split("_")[0] for c in state_columns)


def _default_dataset(settings: Settings, session: RigSession, registry: ModelRegistry,
                     toolkit: Any, report: BootstrapProgress) -> DatasetRow:
    rows = registry.list_datasets(rig=registry.rig_id)
    if rows:
        return rows[0]
    name = registry.rig_scoped_name(DEFAULT_DATASET)
    folder = registry.datasets_dir / name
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


def _default_model(kind: str, state_columns: tuple[str, ...] | None, dataset_row: DatasetRow,
                   registry: ModelRegistry, toolkit: Any, report: BootstrapProgress) -> None:
    """Register (cached) or train one default model; only the full-state one is active."""
    preset = TRAINING_PRESET
    suffix = states_suffix(state_columns)
    name = registry.rig_scoped_name(f"default-{kind}{suffix}")
    activate = state_columns is None
    folder = registry.models_dir / name
    if folder.is_dir():
        log.info("registering the cached model %s", folder)
        model = toolkit.load_model(folder)
        metrics = to_json(model.manifest).get("metrics", {})
        registry.add_model(model, name=name, kind=kind, dataset_id=dataset_row.id,
                           preset=preset, seed=BOOTSTRAP_SEED, metrics=metrics,
                           operator=OPERATOR, activate=activate, folder=Path(folder))
        return
    log.info("first start: training the default %s model (preset %s)", name, preset)
    dataset = Dataset.load(registry.artifact_path(dataset_row))
    step = f"train {kind}{suffix}"

    def on_progress(update: Any) -> None:
        report(step, int(100 * training_fraction(update)), 100)

    model, train_report = toolkit.train_model(kind, dataset, preset=preset, seed=BOOTSTRAP_SEED,
                                              state_columns=state_columns, progress=on_progress)
    registry.add_model(model, name=name, kind=kind, dataset_id=dataset_row.id, preset=preset,
                       seed=BOOTSTRAP_SEED, metrics=to_json(train_report), operator=OPERATOR,
                       activate=activate)
    report(step, 100, 100)
