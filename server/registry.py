"""The model registry: datasets and model artifacts on disk, their rows in the store.

Artifacts live in the artifact folder (the setting ``artifact_dir``, by default ``data_dir``)
under ``datasets/<name>`` and ``models/<name>``; the database holds what they are (hash,
seed, metrics, provenance), their paths relative to the artifact folder, and which model is
active per kind for each rig. Consoles that share a database mount one shared artifact
folder, each where it likes: the relative paths resolve on every machine (paths stored
before, absolute, are used as they are). Loaded models are cached, so a trial does not
re-read weights. The registry also
knows each dataset's workspace (the convex hull of its measured tip positions with the stage
at 0 mm), which is how a job's target is checked for reachability before it is queued.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import shutil
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from controllers.control import METHOD_KINDS
from hardware.dataset import MANIFEST_NAME, Dataset
from hardware.errors import ConfigError, ConsoleError, UnreachableTargetError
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
REACH_MARGIN_MM = 1.0  # hull of noisy measurements: tolerate this much outside it

ModelLoader = Callable[[Path], Any]
ModelSaver = Callable[[Any, Path], Path]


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


@dataclasses.dataclass(frozen=True)
class Workspace:
    """Reachable tip positions with the stage at 0 mm: a closed (P, 2) hull polygon."""

    polygon_mm: np.ndarray

    @classmethod
    def from_dataset(cls, dataset: Dataset) -> Workspace | None:
        if not {"x_mm", "y_mm"} <= set(dataset.columns):
            return None
        xy = np.column_stack([dataset.column("x_mm"), dataset.column("y_mm")])
        if "stage_mm" in dataset.columns:
            xy[:, 0] -= dataset.column("stage_mm")
        try:
            hull = ConvexHull(xy)
        except QhullError:
            return None
        vertices = xy[hull.vertices]
        return cls(np.vstack([vertices, vertices[:1]]))

    def check(self, x_mm: float, y_mm: float, stage_mm: float) -> None:
        """Raise UnreachableTargetError, with the nearest reachable point, when (x, y) lies
        more than REACH_MARGIN_MM outside the hull placed at `stage_mm`."""
        point = np.array([x_mm - stage_mm, y_mm])
        distance, nearest = self._outside_distance(point)
        if distance > REACH_MARGIN_MM:
            nearest_world = (float(nearest[0] + stage_mm), float(nearest[1]))
            raise UnreachableTargetError(
                f"target ({x_mm:.1f}, {y_mm:.1f}) mm is {distance:.1f} mm outside the "
                f"workspace with the stage at {stage_mm:.1f} mm; nearest reachable point "
                f"({nearest_world[0]:.1f}, {nearest_world[1]:.1f}) mm",
                nearest=nearest_world,
            )

    def _outside_distance(self, point: np.ndarray) -> tuple[float, np.ndarray]:
        a, b = self.polygon_mm[:-1], self.polygon_mm[1:]
        edge = b - a
        # Hull vertices run counter-clockwise: inside means left of every edge.
        cross = edge[:, 0] * (point[1] - a[:, 1]) - edge[:, 1] * (point[0] - a[:, 0])
        if np.all(cross >= 0):
            return 0.0, point
        t = np.clip(np.einsum("ij,ij->i", point - a, edge) / np.einsum("ij,ij->i", edge, edge),
                    0.0, 1.0)
        candidates = a + t[:, None] * edge
        distances = np.linalg.norm(candidates - point, axis=1)
        best = int(np.argmin(distances))
        return float(distances[best]), candidates[best]


class ModelRegistry:
    """Datasets and models of one artifact folder (`data_dir`), as seen by the console of
    rig ``db.rig_id``; safe to call from any thread."""

    def __init__(self, db: Database, data_dir: Path, load_model: ModelLoader,
                 save_model: ModelSaver) -> None:
        self.db = db
        self.rig_id = db.rig_id
        self.data_dir = Path(data_dir)
        self.datasets_dir = Path(data_dir) / "datasets"
        self.models_dir = Path(data_dir) / "models"
        self._load_model = load_model
        self._save_model = save_model
        self._lock = threading.Lock()
        self._models: dict[int, Any] = {}
        self._workspaces: dict[int, Workspace | None] = {}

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
        with self.db.session() as s:
            return catalog.activate_model(s, model_id)

    def delete(self, model_id: int) -> ModelRow:
        """Remove the row and the artifact folder (trials keep the model's hash)."""
        with self.db.session() as s:
            row = catalog.delete_model(s, model_id)
        with self._lock:
            self._models.pop(model_id, None)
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
        """Load this rig's active models now, so the first trial after start-up does not pay
        for reading weights and importing torch (about 2 s, measured on the first click)."""
        for row in self.list_models(rig=self.rig_id):
            if row.is_active:
                try:
                    self.load(row)
                except ConsoleError as e:  # a broken artifact fails its own trials, clearly
                    log.warning("could not preload model %s (%s): %s", row.id, row.name, e)

    def load(self, row: ModelRow) -> Any:
        """The model object of `row`, loaded once and cached."""
        with self._lock:
            if row.id in self._models:
                return self._models[row.id]
        model = self._load_model(self.artifact_path(row))
        with self._lock:
            return self._models.setdefault(row.id, model)

    # ----------------------------------------------------------------- workspace
    def workspace(self, dataset_id: int | None) -> Workspace | None:
        """The workspace of a dataset (cached); None when unknown."""
        if dataset_id is None:
            return None
        with self._lock:
            if dataset_id in self._workspaces:
                return self._workspaces[dataset_id]
        try:
            workspace = Workspace.from_dataset(self.load_dataset(dataset_id))
        except (NotFoundError, UnavailableError, ConfigError, OSError, ValueError) as e:
            log.warning("no workspace for dataset %s: %s", dataset_id, e)
            workspace = None
        with self._lock:
            self._workspaces[dataset_id] = workspace
        return workspace

    def default_workspace(self) -> Workspace | None:
        """The workspace the scene draws: of the active models' dataset, else the newest."""
        with self.db.session() as s:
            dataset_id = catalog.workspace_dataset_id(s)
        return self.workspace(dataset_id)

    def check_reachable(self, row: ModelRow, x_mm: float, y_mm: float,
                        stage_mm: float) -> None:
        """UnreachableTargetError when the target is outside the model's training data."""
        if not (math.isfinite(x_mm) and math.isfinite(y_mm) and math.isfinite(stage_mm)):
            raise ConfigError(f"target ({x_mm}, {y_mm}) or stage {stage_mm} is not finite")
        workspace = self.workspace(row.dataset_id)
        if workspace is not None:
            workspace.check(x_mm, y_mm, stage_mm)
