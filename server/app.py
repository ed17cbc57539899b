"""The FastAPI app: the lifespan that builds the console and the state the routes share.

Lifespan order (and its reverse on the way down): open the database and migrate it to head;
open the hardware session; load the model registry (and, on a first start, collect and
train the defaults); start the viser scene; start the worker thread. :class:`ConsoleState`
is what the routes and the 3D scene call; it implements the scene's ``SceneBackend``, so
the scene and the REST API share one validation path and one queue.
"""

from __future__ import annotations

import gc
import json
import logging
import sys
from collections.abc import AsyncIterator, Callable
from contextlib import ExitStack, asynccontextmanager
from typing import Any

import anyio.to_thread
import numpy as np
from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import RedirectResponse
from fastapi.staticfiles import StaticFiles
from pydantic import ValidationError

from controllers.control import METHOD_KINDS, Target
from hardware.errors import (
    CameraUnavailableError,
    ConfigError,
    ConsoleError,
    UnreachableTargetError,
)
from hardware.pose import Pose
from hardware.session import RigConfig, open_session
from hardware.version import software_version
from server.admission import AdmissionMiddleware
from server.api.read_cache import ReadCacheMiddleware
from server.api.schemas import (
    DatasetCollect,
    ExperimentCreate,
    HealthPublic,
    JobCreate,
    ModelTrain,
    PosePublic,
)
from server.bootstrap import BootstrapProgress, bootstrap
from server.db import jobs as job_store
from server.db import migrate
from server.db import trials as trial_store
from server.db.engine import Database
from server.db.tables import ModelRow
from server.errors import ConflictError, UnavailableError
from server.events import EventBus
from server.exposure import ExposureMiddleware, ExposurePolicy
from server.jobs import Toolkit, Worker
from server.registry import ModelRegistry
from server.rig import ConsoleRig
from server.scene.backend import (
    ActiveJob,
    ModelChoice,
    SceneState,
    TargetCheck,
    TargetPose,
    TrialOutcome,
)
from server.settings import Settings, get_settings

log = logging.getLogger(__name__)

API_PREFIX = "/api/v1"
DOCS_URL = "/api/docs"
OPENAPI_URL = f"{API_PREFIX}/openapi.json"
DASHBOARD_PATH = "/dashboard"

RigOpener = Callable[[RigConfig], ConsoleRig]


def open_console_rig(config: RigConfig) -> ConsoleRig:
    """The app's rig: ``hardware.session.open_session`` (the simulated bench by default)."""
    return open_session(config)


class ConsoleState:
    """The console's parts and the operations the API and the scene share (thread-safe)."""

    def __init__(self, settings: Settings, db: Database, session: ConsoleRig,
                 registry: ModelRegistry, worker: Worker, bus: EventBus) -> None:
        self.settings = settings
        self.db = db
        self.session = session
        self.registry = registry
        self.worker = worker
        self.bus = bus
        self.scene: Any = None
        self._last_outcome: TrialOutcome | None = None
        self._health_json: tuple[tuple, str] | None = None

    # ----------------------------------------------------------------- submissions
    def _need_camera(self, job: str) -> None:
        """Refuse at once, by name, a job that needs the tip pose on a rig without camera."""
        if not self.session.has_camera:
            raise CameraUnavailableError(
                f"this rig has no camera ({self.settings.hardware_backend} backend without "
                f"CATHETER_CAMERA_SOURCE): {job} needs the tip pose from camera images")

    def submit_trial(self, request: JobCreate, operator: str) -> int:
        """Check the camera, the model and the target now (clear 4xx), then queue the trial
        with its stage offset resolved ("auto" becomes the shared rule's number)."""
        self._need_camera("a trial")
        row = self.registry.resolve(request.controller, request.model_id)
        t = request.target
        offset = self.stage_offset(row, Target(t.x_mm, t.y_mm, t.theta_deg),
                                   request.stage_offset_mm)
        params = request.model_dump(mode="json")
        params.update(model_id=row.id, stage_offset_mm=offset,
                      stage_offset_auto=request.stage_offset_mm == "auto")
        return self.worker.submit("trial", params, operator)

    def stage_offset(self, row: ModelRow, target: Target, offset_mm: float | str) -> float:
        """The checked stage offset for `target` (UnreachableTargetError with the nearest
        point when the model cannot reach it); "auto" takes the shared offset rule. Both
        from the stage where the trial will start: home (server/jobs/stage.py)."""
        stage_mm = self.worker.start_stage_mm()
        if offset_mm == "auto":
            found = self.registry.propose_offset(row, target, stage_mm)
            if found.retargeted:
                aim = found.aim
                raise UnreachableTargetError(
                    f"the model reaches y {target.y_mm:.2f} mm with heading "
                    f"{target.theta_deg:.1f} deg at no x; the nearest reachable pose is y "
                    f"{aim.y_mm:.2f} mm, heading {aim.theta_deg:.1f} deg",
                    nearest=(aim.x_mm + found.offset_mm, aim.y_mm, aim.theta_deg))
            offset_mm = found.offset_mm
        self.registry.check_reachable(row, target, stage_mm, float(offset_mm))
        return float(offset_mm)

    def _name_taken(self, job_kind: str, stored: Callable[[str], bool]) -> Callable[[str], bool]:
        """A name is taken when stored or claimed by a queued or running job of `job_kind`."""
        with self.db.session() as s:
            pending = {j.params.get("name") for j in job_store.unfinished_jobs(s)
                       if j.kind == job_kind}
        return lambda name: name in pending or stored(name)

    def submit_collect(self, request: DatasetCollect, operator: str) -> int:
        self._need_camera("a collection")
        taken = self._name_taken("collect", self.registry.dataset_name_taken)
        name = request.name or self.registry.unique_name(
            self.registry.rig_scoped_name("collected"), taken)
        if taken(name):
            raise ConflictError(f"a dataset named {name!r} exists already")
        return self.worker.submit("collect", {**request.model_dump(mode="json"), "name": name},
                                  operator)

    def submit_train(self, request: ModelTrain, operator: str) -> int:
        self.registry.get_dataset(request.dataset_id)
        taken = self._name_taken("train", self.registry.model_name_taken)
        states = "-xy" if request.position_only else ""
        name = request.name or self.registry.unique_name(
            f"{request.kind}{states}-d{request.dataset_id}-s{request.seed}", taken)
        if taken(name):
            raise ConflictError(f"a model named {name!r} exists already")
        return self.worker.submit("train", {**request.model_dump(mode="json"), "name": name},
                                  operator)

    def submit_experiment(self, request: ExperimentCreate, operator: str) -> int:
        """Check the camera, the runner and every controller's model now, then queue the
        experiment."""
        self._need_camera("an experiment")
        spec = self.worker.toolkit.experiments.get(request.experiment)
        if spec is None:
            raise UnavailableError(
                f"this build has no {request.experiment} runner in controllers.experiments; "
                "run single trials instead")
        for controller in request.controllers or METHOD_KINDS:
            self.registry.resolve_for_states(controller, spec.state_columns)
        return self.worker.submit("experiment", request.model_dump(mode="json"), operator)

    def delete_model(self, model_id: int) -> None:
        """Delete a model unless a queued or running job is about to use it."""
        self.registry.get_model(model_id)
        with self.db.session() as s:
            waiting = [j.id for j in job_store.unfinished_jobs(s)
                       if j.params.get("model_id") == model_id]
        if waiting:
            raise ConflictError(f"model {model_id} is used by jobs {waiting}; cancel them first")
        self.registry.delete(model_id)

    # ----------------------------------------------------------------- health
    def health(self) -> HealthPublic:
        """From memory only (the worker's snapshot and latch): never waits for the rig, the
        worker or the database, so the event loop may call it."""
        snap = self.worker.snapshot.get()
        latch = self.worker.latch.state()
        active = self.worker.active
        return HealthPublic(
            version=software_version(), backend=self.settings.hardware_backend,
            rig_id=self.db.rig_id,
            connected=snap.connected, estop_latched=latch.latched,
            latch_reason=latch.reason, latched_at=latch.latched_at,
            pressures_kpa=list(snap.pressures_kpa), commanded_kpa=list(snap.commanded_kpa),
            vented=snap.vented, sensor_faults=snap.sensor_faults, stage_mm=snap.stage_mm,
            camera_available=snap.camera_available,
            last_pose=PosePublic.from_pose(snap.last_pose), rig_time_s=snap.time_s,
            active_job_id=None if active is None else active.job_id,
            queued_jobs=len(self.worker.queued_ids()),
            token_required=self.settings.token_required,
            scene_url=None if self.scene is None else self.scene.url,
        )

    def health_token(self) -> tuple:
        """What :meth:`health` is made of, as it changes (the read cache's token)."""
        active = self.worker.active
        return (self.worker.snapshot.version, self.worker.latch.state(),
                None if active is None else active.job_id, len(self.worker.queued_ids()))

    def health_json(self) -> str:
        """:meth:`health` as JSON, made once per change however many streams send it."""
        token = self.health_token()
        cached = self._health_json
        if cached is None or cached[0] != token:
            cached = self._health_json = (token, json.dumps(self.health().model_dump(
                mode="json")))
        return cached[1]

    # ----------------------------------------------------------------- SceneBackend
    def submit_job(self, *, target_x_mm: float, target_y_mm: float,
                   target_theta_deg: float | None, controller: str, model_id: int | None,
                   imaging_budget: int, stage_offset_mm: float | str) -> int:
        try:
            request = JobCreate(
                target={"x_mm": target_x_mm, "y_mm": target_y_mm, "theta_deg": target_theta_deg},
                controller=controller, model_id=model_id,
                imaging_budget=imaging_budget, stage_offset_mm=stage_offset_mm)
        except (ValidationError, ValueError) as e:
            raise ConfigError(f"invalid job request: {e}") from e
        return self.submit_trial(request, self.settings.operator)

    def cancel_job(self, job_id: int) -> None:
        self.worker.cancel(job_id)

    def estop(self) -> None:
        """The scene's E-STOP: latches and sends the vent at once, without waiting for its
        reply (the panel calls it on viser's event loop); a vent that fails is logged by
        its thread, and the latch stays."""
        self.worker.estop()

    def reset_estop(self) -> None:
        self.worker.reset_estop()

    def list_controllers(self) -> list[str]:
        return list(METHOD_KINDS)

    def list_models(self) -> list[ModelChoice]:
        return [ModelChoice(model_id=m.id, kind=m.kind, name=m.name, active=m.is_active)
                for m in self.registry.list_models(rig=self.registry.rig_id)]

    def latest_state(self) -> SceneState:
        snap = self.worker.snapshot.get()
        latch = self.worker.latch.state()
        return SceneState(
            connected=snap.connected, pose=snap.last_pose, pressures_kpa=snap.pressures_kpa,
            stage_mm=snap.stage_mm, estop_latched=latch.latched, latch_reason=latch.reason,
            commanded_kpa=snap.commanded_kpa, vented=snap.vented,
            camera_available=snap.camera_available, backbone_mm=snap.backbone_mm,
            workspace_boundary_mm=self.workspace_outline(None),
            active_job=self._active_job(),
        )

    def workspace_outline(self, model_id: int | None, stage_offset_mm: float = 0.0
                          ) -> np.ndarray | None:
        """The reachable outline (world frame) of `model_id`, or of the scene's default
        model, with the stage where the next trial starts (home) moved by
        `stage_offset_mm`; None when unknown."""
        row = self.registry.scene_model() if model_id is None \
            else self.registry.get_model(model_id)
        reach = None if row is None else self.registry.reach(row)
        if reach is None:
            return None
        return reach.outline_mm(self.worker.start_stage_mm() + float(stage_offset_mm))

    def check_target(self, *, target_x_mm: float, target_y_mm: float,
                     target_theta_deg: float | None, controller: str, model_id: int | None,
                     stage_offset_mm: float | None) -> TargetCheck:
        """What the panel shows before Go: the stage offset a target gets (None: the shared
        rule) and whether the API would accept it, with the nearest point when not."""
        try:
            row = self.registry.resolve(controller, model_id)
            target = Target(target_x_mm, target_y_mm, target_theta_deg)
            offset = self.stage_offset(row, target, "auto" if stage_offset_mm is None
                                       else stage_offset_mm)
        except ConsoleError as e:
            return TargetCheck(False, None, str(e), getattr(e, "nearest", None))
        return TargetCheck(True, offset, f"reachable with a stage offset of {offset:.1f} mm")

    def _active_job(self) -> ActiveJob | None:
        active = self.worker.active
        if active is None or active.kind != "trial":
            return None
        p = active.params
        t = p["target"]
        predicted = np.array(active.predicted_states) if active.predicted_states else None
        return ActiveJob(
            job_id=active.job_id, status="running", controller=p["controller"],
            model_id=p["model_id"], target=TargetPose(t["x_mm"], t["y_mm"], t.get("theta_deg")),
            stage_offset_mm=p.get("stage_offset_mm") or 0.0, progress=active.progress,
            predicted_states=predicted, message=active.message,
        )

    def last_trial_result(self) -> TrialOutcome | None:
        """The newest finished trial; rebuilt only when another one finished (the scene
        asks several times a second)."""
        with self.db.session() as s:
            row = trial_store.latest_finished(s)
            if row is None:
                return None
            cached = self._last_outcome
            if cached is not None and cached.trial_id == row.id \
                    and cached.status == row.status:
                return cached
            full = trial_store.get_trial(s, row.id, with_samples=True)
            predicted = [(x.predicted_x_mm, x.predicted_y_mm) for x in full.samples
                         if x.predicted_x_mm is not None and x.predicted_y_mm is not None]
        final = None
        if row.final_x_mm is not None and row.final_y_mm is not None:
            final = Pose(row.final_x_mm, row.final_y_mm, row.final_theta_deg or 0.0)
        self._last_outcome = TrialOutcome(
            trial_id=row.id, job_id=row.job_id, status=row.status, controller=row.controller,
            model_id=row.model_id,
            target=TargetPose(row.target_x_mm, row.target_y_mm, row.target_theta_deg),
            final_pose=final, position_error_mm=row.position_error_mm,
            orientation_error_deg=row.orientation_error_deg,
            time_to_stable_s=row.time_to_stable_s,
            predicted_states=np.array(predicted) if predicted else None,
            error=row.error or None,
            nearest=tuple(row.provenance.get("nearest") or ()) or None,
        )
        return self._last_outcome


def build_console(settings: Settings, stack: ExitStack, open_rig: RigOpener,
                  toolkit: Toolkit, progress: BootstrapProgress | None) -> ConsoleState:
    """Build every part in lifespan order; `stack` tears them down in reverse."""
    db = Database.from_url(settings.resolved_database_url, rig_id=settings.resolved_rig_id)
    stack.callback(db.dispose)
    migrate.upgrade(db.engine, rig_id=db.rig_id)
    with db.session() as s:
        stale = job_store.interrupt_unfinished(s)
    if stale:
        log.warning("%d jobs left open by an earlier run were marked interrupted", stale)

    session = open_rig(settings.rig_config())
    stack.callback(session.close)

    registry = ModelRegistry(db, settings.resolved_artifact_dir, toolkit.load_model,
                             toolkit.save_model, toolkit.build_controller, session.limits,
                             settings.control_period_s)
    bootstrap(settings, session, registry, toolkit, progress)
    registry.preload_active()

    bus = EventBus()
    worker = Worker(db, session, registry, bus, toolkit, control_steps=settings.trial_steps,
                    control_period_s=settings.control_period_s,
                    max_queued=settings.max_queued_jobs, idle_refresh_s=settings.stream_interval_s)
    state = ConsoleState(settings, db, session, registry, worker, bus)

    if settings.scene_enabled:
        from server.scene import SceneConfig, start_scene

        limits = session.limits
        state.scene = start_scene(state, SceneConfig(
            host=settings.viser_host, port=settings.viser_port,
            stage_limits_mm=(limits.stage_min_mm, limits.stage_max_mm),
            handshake_refusal=ExposurePolicy.from_settings(settings).handshake_refusal,
            authorize=settings.token_matches if settings.token_required else None))
        stack.callback(state.scene.stop)

    worker.start()
    stack.callback(worker.stop)
    return state


def default_toolkit(settings: Settings) -> Toolkit:
    """The real toolkit; it trains on the configured device, the first start's models in
    parallel (controllers.training.parallel.Trainer)."""
    from controllers.training.parallel import Trainer

    return Toolkit(train_model=Trainer(device=settings.training_device))


def create_app(settings: Settings | None = None, *, open_rig: RigOpener = open_console_rig,
               toolkit: Toolkit | None = None,
               bootstrap_progress: BootstrapProgress | None = None,
               on_ready: Callable[[ConsoleState], None] | None = None) -> FastAPI:
    """The console app; `open_rig` and `toolkit` are injectable so tests can use fakes.

    `bootstrap_progress` sees the first start's collection and training; `on_ready` is
    called once everything runs (the CLI prints the URLs there)."""
    settings = settings or get_settings()
    settings.check_serving()
    toolkit = toolkit or default_toolkit(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # More threads add no throughput (they share the GIL) but each one delays the
        # event loop, which answers the e-stop and the health check; a shorter switch
        # interval bounds each wait of the loop's for the GIL.
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.api_threads
        with ExitStack() as stack:
            stack.callback(sys.setswitchinterval, sys.getswitchinterval())
            sys.setswitchinterval(settings.gil_switch_interval_s)
            app.state.console = build_console(settings, stack, open_rig, toolkit,
                                              bootstrap_progress)
            # What start-up built lives as long as the console: out of the collector's
            # sight, a full collection (which stops every thread, the e-stop's too) scans
            # only what came after, milliseconds instead of a tenth of a second.
            gc.freeze()
            stack.callback(gc.unfreeze)
            if on_ready is not None:
                on_ready(app.state.console)
            yield

    from server.api.docs import install_docs
    from server.api.errors import InternalErrorMiddleware, install_error_handlers
    from server.api.router import api_router

    title = "Catheter console"
    app = FastAPI(title=title, version=software_version(), lifespan=lifespan,
                  docs_url=None, redoc_url=None, openapi_url=OPENAPI_URL)
    app.state.settings = settings
    install_error_handlers(app)
    app.include_router(api_router, prefix=API_PREFIX)
    install_docs(app, DOCS_URL, OPENAPI_URL, title)
    estop_paths = frozenset({f"{API_PREFIX}/estop"})
    app.add_middleware(AdmissionMiddleware, limit=settings.api_concurrency,
                       exempt=estop_paths | {f"{API_PREFIX}/health"})
    if settings.read_cache_enabled:  # outside admission: a hit takes no slot
        from server.api.cached_reads import read_cache_rules

        app.add_middleware(ReadCacheMiddleware, rules=read_cache_rules(
            lambda: getattr(app.state, "console", None)))
    if settings.cors_origins:  # outside the cache: each answer gets its own origin's headers
        app.add_middleware(CORSMiddleware, allow_origins=list(settings.cors_origins),
                           allow_methods=["GET", "POST", "DELETE"],
                           allow_headers=["Authorization", "Content-Type"])
    # Outermost but one: a foreign Host or a change from a foreign page never reaches the
    # app.
    app.add_middleware(ExposureMiddleware, policy=ExposurePolicy.from_settings(settings),
                       open_paths=estop_paths)
    # Outside everything: a bug's 500 in the error body, and the connection kept.
    app.add_middleware(InternalErrorMiddleware)
    if settings.static_dir.is_dir():
        app.mount(DASHBOARD_PATH, StaticFiles(directory=settings.static_dir, html=True),
                  name="dashboard")
    else:
        log.warning("no dashboard: %s is not a folder", settings.static_dir)

    @app.get("/", include_in_schema=False)
    async def root() -> RedirectResponse:
        return RedirectResponse(f"{DASHBOARD_PATH}/")

    return app
