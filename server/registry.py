"""The model registry: datasets and model artifacts on disk, their rows in the store.

Artifacts live in the artifact folder (the setting ``artifact_dir``, by default ``data_dir``)
under ``datasets/<name>`` and ``models/<name>``; the database holds what they are (hash,
seed, metrics, provenance), their paths relative to the artifact folder, and which model is
active per kind for each rig. Consoles that share a database mount one shared artifact
folder, each where it likes: the relative paths resolve on every machine (paths stored
before, absolute, are used as they are). Loaded models are cached, so a trial does not
re-read weights. So is, per model, its controller with everything built once (the workspace
sampled from the rest state, the MPC's QP) and the
:class:`~controllers.control.reach.ModelReach` that the API's check, the scene's outline,
the panel's offset and the controller's own check all use; the caches are keyed by the
model's hash, so a changed model is never served stale.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import shutil
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np

from controllers.control import METHOD_KINDS, METHODS, Target
from controllers.control.reach import ModelReach
from controllers.control.stage_offset import StageOffset
from hardware.dataset import MANIFEST_NAME, Dataset
from hardware.errors import ConfigError, ConsoleError
from hardware.limits import SafetyLimits
from hardware.version import software_version
from server.db import catalog
from server.db.engine import Database
from server.db.tables import DatasetRow, ModelRow
from server.errors import ConflictError, NotFoundError, UnavailableError

log = logging.getLogger(__name__)

CONTROLLER_DESCRIPTIONS: dict[str, str] = {
    "nnkm": "neural Koopman (NINK) model with lifted-space MPC",
    "lnkm": "linear-input neural Koopman (LINK) model with lifted-space MPC",
    "mbkm": "monomial-basis Koopman (EDMD) model with MPC",
    "ssm": "linear state-space model with MPC",
    "pcc": "piecewise-constant-curvature model with damped least squares",
}
METHOD_OF_KIND = {kind: method for method, kind in METHOD_KINDS.items()}

ModelLoader = Callable[[Path], Any]
ModelSaver = Callable[[Any, Path], Path]
ControllerBuilder = Callable[..., Any]


def directory_hash(folder: Path) -> str:
    """sha256 over the relative names and bytes of every file below `folder`."""
    h = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        h.update(path.relative_to(folder).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def to_json(value: Any) -> Any:
    """Training reports and manifests as JSON-ready data (to_dict, dataclasses, pydantic,
    numpy)."""
    if callable(getattr(value, "to_dict", None)):
        value = value.to_dict()
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        value = dataclasses.asdict(value)
    elif hasattr(value, "model_dump"):
        value = value.model_dump(mode="json")
    return json.loads(json.dumps(value, default=_json_default))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "model_dump"):
        return value.model_dump(mode="json")
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


class ModelRegistry:
    """Datasets and models of one artifact folder (`data_dir`), as seen by the console of
    rig ``db.rig_id``; safe to call from any thread."""

    def __init__(self, db: Database, data_dir: Path, load_model: ModelLoader,
                 save_model: ModelSaver, build_controller: ControllerBuilder | None = None,
                 limits: SafetyLimits | None = None, control_period_s: float = 0.5) -> None:
        self.db = db
        self.rig_id = db.rig_id
        self.data_dir = Path(data_dir)
        self.datasets_dir = Path(data_dir) / "datasets"
        self.models_dir = Path(data_dir) / "models"
        self._load_model = load_model
        self._save_model = save_model
        self._build_controller = build_controller
        self.limits = limits or SafetyLimits()
        self.control_period_s = float(control_period_s)
        self._lock = threading.Lock()
        self._prepare_lock = threading.Lock()  # one thread builds a model's controller
        self._models: dict[int, Any] = {}
        self._prepared: dict[tuple[int, str], tuple[Any, ModelReach | None]] = {}

    # ----------------------------------------------------------------- artifact paths
    def stored_path(self, folder: Path) -> str:
        """How the store records `folder`: relative to the artifact folder (absolute when
        outside it, as an artifact registered from elsewhere is)."""
        folder = Path(folder).resolve()
        try:
            return folder.relative_to(self.data_dir.resolve()).as_posix()
        except ValueError:
            return str(folder)

    def artifact_path(self, row: DatasetRow | ModelRow) -> Path:
        """Where `row`'s folder is on this machine; UnavailableError when it is not there
        (on a shared store: this console's ``artifact_dir`` is not the shared folder)."""
        folder = self.data_dir / row.path
        if not folder.is_dir():
            raise UnavailableError(
                f"the folder of {row.name!r} ({row.path}, made on rig {row.rig_id!r}) is not "
                f"in this console's artifact folder {self.data_dir}; consoles that share a "
                "database must set CATHETER_ARTIFACT_DIR to the shared artifact folder")
        return folder

    @staticmethod
    @contextmanager
    def _claimed(folder: Path) -> Iterator[Path]:
        """`folder`, created now and removed again if storing into it fails. One that exists
        is refused: on an artifact folder several consoles share, this mkdir (atomic, on
        NFS too) settles a name two of them chose at once, before either writes a file."""
        folder.parent.mkdir(parents=True, exist_ok=True)
        try:
            folder.mkdir()
        except FileExistsError as e:
            raise ConflictError(f"{folder.parent.name}/{folder.name} exists already in the "
                                f"artifact folder {folder.parent.parent}") from e
        try:
            yield folder
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise

    def rig_scoped_name(self, name: str) -> str:
        """`name` on an embedded (SQLite) store; ``<rig_id>-<name>`` on a server store that
        several rigs may share, where names are unique across the rigs (the first start's
        defaults, ``default`` and ``default-<kind>``, are then each rig's own)."""
        if self.db.engine.dialect.name == "sqlite":
            return name
        return f"{self.rig_id}-{name}"

    # ----------------------------------------------------------------- datasets
    def add_dataset(self, dataset: Dataset, name: str, source: str, operator: str,
                    folder: Path | None = None) -> DatasetRow:
        """Store `dataset` (saved to its folder unless `folder` already holds it)."""
        self._refuse_taken_dataset(name)
        claim = (self._claimed(self.datasets_dir / name) if folder is None
                 else nullcontext(folder))
        with claim as target:
            if folder is None:
                dataset.save(target)
            return self._record_dataset(
                name, target, source, operator, to_json(dataset.manifest),
                content_hash=dataset.content_hash(), n_samples=dataset.n_samples,
                n_trials=len(dataset.trial_ids()), input_columns=list(dataset.input_columns),
                state_columns=list(dataset.state_columns))

    def add_imported_dataset(self, staged: Path, name: str, operator: str) -> DatasetRow:
        """Move a dataset folder written elsewhere (server.dataset_import) into place as
        `name` and record it from its manifest.json, without reading the samples."""
        self._refuse_taken_dataset(name)
        folder = self.datasets_dir / name
        if folder.exists():
            raise ConflictError(f"a dataset folder named {name!r} exists already")
        staged.rename(folder)
        try:
            manifest = json.loads((folder / MANIFEST_NAME).read_text())
            return self._record_dataset(
                name, folder, "imported", operator, manifest,
                content_hash=manifest["content_hash"], n_samples=manifest["n_samples"],
                n_trials=len(manifest["trial_sizes"]),
                input_columns=manifest["input_columns"],
                state_columns=manifest["state_columns"])
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise

    def _refuse_taken_dataset(self, name: str) -> None:
        with self.db.session() as s:
            if catalog.dataset_name_taken(s, name):
                raise ConflictError(f"a dataset named {name!r} exists already")

    def _record_dataset(self, name: str, folder: Path, source: str, operator: str,
                        manifest: dict[str, Any], **contents: Any) -> DatasetRow:
        rig = manifest.get("rig", {}) if isinstance(manifest.get("rig"), dict) else {}
        with self.db.session() as s:
            return catalog.add_dataset(
                s, name=name, path=self.stored_path(folder), source=source,
                seed=manifest.get("seed"), plant_config_hash=rig.get("plant_config_hash"),
                software_version=software_version(), operator=operator, manifest=manifest,
                **contents)

    def list_datasets(self, rig: str | None = None) -> list[DatasetRow]:
        """Every rig's datasets, or `rig`'s."""
        with self.db.session() as s:
            return catalog.list_datasets(s, rig)

    def get_dataset(self, dataset_id: int) -> DatasetRow:
        with self.db.session() as s:
            return catalog.get_dataset(s, dataset_id)

    def load_dataset(self, dataset_id: int) -> Dataset:
        return Dataset.load(self.artifact_path(self.get_dataset(dataset_id)))

    def unique_name(self, base: str, taken: Callable[[str], bool]) -> str:
        name, n = base, 1
        while taken(name):
            n += 1
            name = f"{base}-{n}"
        return name

    def dataset_name_taken(self, name: str) -> bool:
        with self.db.session() as s:
            return catalog.dataset_name_taken(s, name) or (self.datasets_dir / name).exists()

    def model_name_taken(self, name: str) -> bool:
        with self.db.session() as s:
            return catalog.model_name_taken(s, name) or (self.models_dir / name).exists()

    # ----------------------------------------------------------------- models
    def add_model(self, model: Any, *, name: str, kind: str, dataset_id: int | None,
                  preset: str, seed: int, metrics: dict[str, Any], operator: str,
                  activate: bool, folder: Path | None = None) -> ModelRow:
        """Save `model`'s artifact (unless `folder` already holds it) and record it."""
        with self.db.session() as s:
            if catalog.model_name_taken(s, name):
                raise ConflictError(f"a model named {name!r} exists already")
        claim = self._claimed(self.models_dir / name) if folder is None else nullcontext(folder)
        with claim as target:
            if folder is None:
                target = Path(self._save_model(model, target))
            manifest = to_json(model.manifest)
            with self.db.session() as s:
                row = catalog.add_model(
                    s, name=name, kind=kind, dataset_id=dataset_id,
                    path=self.stored_path(target), model_hash=directory_hash(target), seed=seed,
                    preset=preset, state_columns=list(manifest.get("state_columns", [])),
                    metrics=metrics, manifest=manifest, is_active=False,
                    software_version=software_version(), operator=operator,
                )
                if activate:
                    row = catalog.activate_model(s, row.id)
        with self._lock:
            self._models[row.id] = model
        return row

    def list_models(self, kind: str | None = None, rig: str | None = None) -> list[ModelRow]:
        """Every rig's models (of `kind`), or `rig`'s."""
        with self.db.session() as s:
            return catalog.list_models(s, kind, rig)

    def get_model(self, model_id: int) -> ModelRow:
        with self.db.session() as s:
            return catalog.get_model(s, model_id)

    def activate(self, model_id: int) -> ModelRow:
        """Make the model its kind's active one and build its controller now (not at the
        first trial)."""
        with self.db.session() as s:
            row = catalog.activate_model(s, model_id)
        self._prepare_logged(row)
        return row

    def delete(self, model_id: int) -> ModelRow:
        """Remove the row and the artifact folder (trials keep the model's hash)."""
        with self.db.session() as s:
            row = catalog.delete_model(s, model_id)
        with self._lock:
            self._models.pop(model_id, None)
            for key in [k for k in self._prepared if k[0] == model_id]:
                del self._prepared[key]
        folder = self.data_dir / row.path
        if folder.is_dir() and folder.resolve().is_relative_to(self.models_dir.resolve()):
            shutil.rmtree(folder)
        return row

    @staticmethod
    def resolve_kind(controller: str) -> str:
        kind = METHOD_KINDS.get(controller)
        if kind is None:
            raise ConfigError(f"unknown controller {controller!r}; "
                              f"known: {', '.join(METHOD_KINDS)}")
        return kind

    def resolve(self, controller: str, model_id: int | None) -> ModelRow:
        """The model a trial with `controller` uses: `model_id`, or its kind's active one."""
        kind = self.resolve_kind(controller)
        if model_id is None:
            with self.db.session() as s:
                row = catalog.active_model(s, kind)
            if row is None:
                raise NotFoundError(f"no active {kind} model for controller {controller}; "
                                    "train or activate one")
            return row
        row = self.get_model(model_id)
        if row.kind != kind:
            raise ConfigError(f"controller {controller} needs a {kind} model; model "
                              f"{model_id} is {row.kind}")
        return row

    def resolve_for_states(self, controller: str, state_columns: tuple[str, ...]) -> ModelRow:
        """The model `controller` uses in an experiment whose models have `state_columns`:
        its kind's active model if that one fits, else this rig's newest that does."""
        kind = self.resolve_kind(controller)
        fitting = [m for m in self.list_models(kind, rig=self.rig_id)
                   if tuple(m.state_columns) == tuple(state_columns)]
        if not fitting:
            raise NotFoundError(
                f"no {kind} model with states {', '.join(state_columns)} for controller "
                f"{controller}; train one (position_only for x_mm, y_mm)")
        active = [m for m in fitting if m.is_active]
        return (active or fitting)[-1]

    def preload_active(self) -> None:
        """Load this rig's active models and build their controllers now, so the first trial
        after start-up does not pay for reading weights, importing torch (about 2 s, measured
        on the first click), sampling the workspace or setting up the MPC."""
        for row in self.list_models(rig=self.rig_id):
            if row.is_active:
                self._prepare_logged(row)

    def _prepare_logged(self, row: ModelRow) -> None:
        try:
            self.controller(row)
        except ConsoleError as e:  # a broken artifact fails its own trials, clearly
            log.warning("could not prepare model %s (%s): %s", row.id, row.name, e)

    def load(self, row: ModelRow) -> Any:
        """The model object of `row`, loaded once and cached."""
        with self._lock:
            if row.id in self._models:
                return self._models[row.id]
        model = self._load_model(self.artifact_path(row))
        with self._lock:
            return self._models.setdefault(row.id, model)

    # ----------------------------------------------------------------- controllers, reach
    def controller(self, row: ModelRow) -> Any:
        """The controller of `row`'s model, built once, its workspace sampled from the rest
        state; what a trial plans with (the same object every time)."""
        return self._prepare(row)[0]

    def reach(self, row: ModelRow) -> ModelReach | None:
        """The model's workspace and frame; None when it has no position states or no
        dataset to find its rest state in."""
        return self._prepare(row)[1]

    def _prepare(self, row: ModelRow) -> tuple[Any, ModelReach | None]:
        key = (row.id, row.model_hash)
        with self._lock:
            if key in self._prepared:
                return self._prepared[key]
        with self._prepare_lock:
            with self._lock:
                if key in self._prepared:
                    return self._prepared[key]
            if self._build_controller is None:
                raise ConfigError("this registry was made without a controller builder")
            controller = self._build_controller(
                METHOD_OF_KIND[row.kind], self.load(row), self.limits,
                control_period_s=self.control_period_s)
            reach = self._reach_of(row, controller)
            with self._lock:
                return self._prepared.setdefault(key, (controller, reach))

    def _reach_of(self, row: ModelRow, controller: Any) -> ModelReach | None:
        if tuple(row.state_columns[:2]) != ("x_mm", "y_mm"):
            log.warning("model %s has states %s: no position workspace", row.id,
                        row.state_columns)
            return None
        if row.dataset_id is None:
            log.warning("model %s has no dataset: its rest state is unknown", row.id)
            return None
        dataset = self.load_dataset(row.dataset_id)
        return ModelReach.of(controller, dataset, row.state_columns)

    def scene_model(self) -> ModelRow | None:
        """The model the scene draws by default: the active model of the first controller
        (in the panel's order) that has one."""
        active = {m.kind: m for m in self.list_models(rig=self.rig_id) if m.is_active}
        return next((active[METHOD_KINDS[c]] for c in METHODS if METHOD_KINDS[c] in active),
                    None)

    def check_reachable(self, row: ModelRow, target: Target, stage_mm: float,
                        offset_mm: float = 0.0) -> None:
        """UnreachableTargetError (with the nearest point) when `row`'s model cannot take the
        tip to `target` with the stage at `stage_mm` and then moved by `offset_mm`."""
        if not (np.isfinite(stage_mm) and np.isfinite(offset_mm)):
            raise ConfigError(f"stage {stage_mm} mm or offset {offset_mm} mm is not finite")
        reach = self.reach(row)
        if reach is not None:
            reach.check(target, stage_mm, offset_mm)

    def propose_offset(self, row: ModelRow, target: Target, stage_mm: float) -> StageOffset:
        """The shared stage-offset rule (controllers.control.stage_offset) for `target`."""
        reach = self.reach(row)
        if reach is None:
            raise ConfigError(f"model {row.id} has no position workspace: set the stage "
                              "offset by hand")
        return reach.propose_offset(target, stage_mm,
                                    (self.limits.stage_min_mm, self.limits.stage_max_mm))
