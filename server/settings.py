"""The console's settings: environment variables (prefix ``CATHETER_``) and an optional file.

Priority, highest first: keyword overrides (the CLI flags), ``CATHETER_*`` environment
variables, the dotenv-style settings file, the defaults below. Nested safety limits use
``__``: ``CATHETER_LIMITS__MAX_PRESSURE_KPA=50``. Nothing is built at import time;
:func:`get_settings` builds and caches them on first use.
"""

from __future__ import annotations

import ipaddress
import os
import re
import secrets
import socket
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from hardware.errors import ConfigError
from hardware.limits import SafetyLimits
from hardware.session import RigConfig
from server.db.tables import RIG_ID_LENGTH

ENV_FILE_VARIABLE = "CATHETER_ENV_FILE"
MIN_TOKEN_LENGTH = 16
LOOPBACK_NAMES = frozenset({"localhost", "localhost.localdomain"})
REPO_STATIC_DIR = Path(__file__).resolve().parents[1] / "static"

RIG_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]*$"

BootstrapPreset = Literal["paper", "paper3x", "small", "off"]


class Settings(BaseSettings):
    """Everything `catheter serve` can be told; see docs/console.md for each setting."""

    model_config = SettingsConfigDict(
        env_prefix="CATHETER_", env_nested_delimiter="__", extra="forbid", frozen=True
    )

    data_dir: Path = Field(Path("data"), description="datasets, models and the SQLite file")
    database_url: str | None = Field(
        None, description="any SQLAlchemy URL; default sqlite:///<data_dir>/console.db"
    )
    rig_id: str | None = Field(
        None, min_length=1, max_length=RIG_ID_LENGTH, pattern=RIG_ID_PATTERN,
        description="the rig this console drives, stamped on every job, trial, dataset and "
        "model it makes; default <host name>-<hardware_backend>")
    artifact_dir: Path | None = Field(
        None, description="where dataset and model folders live (the store records paths "
        "relative to it); default data_dir. Consoles sharing a database mount one shared "
        "folder here")
    host: str = Field("127.0.0.1", description="bind address of the API and dashboard")
    port: int = Field(8000, ge=0, le=65535)
    viser_host: str = Field("127.0.0.1", description="bind address of the 3D console; beyond "
                            "loopback only with a required token (its panel then asks for "
                            "it)")
    viser_port: int = Field(8080, ge=0, le=65535, description="the 3D console (viser)")
    scene_enabled: bool = Field(True, description="start the viser scene with the app")
    static_dir: Path = Field(REPO_STATIC_DIR, description="the dashboard's files")

    hardware_backend: Literal["simulated", "serial"] = "simulated"
    serial_port: str | None = Field(None, description="device path or pyserial URL")
    camera_source: int | str | None = Field(None, description="cv2 device index or path")
    calibration_path: Path | None = Field(None, description="camera calibration JSON")
    plant_config: Path | None = Field(None, description="plant config JSON (simulator)")
    rig_seed: int = Field(0, ge=0, description="seed of the simulated bench")
    limits: SafetyLimits = SafetyLimits()
    control_period_s: float = Field(0.5, gt=0.0, le=10.0)

    api_token: SecretStr | None = Field(None, description="bearer token for changes")
    require_token_always: bool = Field(False, description="ask for the token on loopback too")
    cors_origins: tuple[str, ...] = Field((), description="exact origins; never '*'")
    lan_hostnames: tuple[str, ...] = Field(
        (), description="names the console answers to when bound beyond loopback (the Host "
        "header must be one of them, a bind address or a loopback name)")
    operator: str = Field("operator", min_length=1, description="default operator name")

    bootstrap: BootstrapPreset = Field(
        "paper", description="first start: collect + train the defaults (paper|paper3x|small|off)"
    )
    training_device: Literal["auto", "cpu", "cuda"] = Field(
        "auto", description="where NINK and LINK train: auto takes CUDA when torch sees it"
    )
    trial_steps: int = Field(20, ge=1, le=400, description="default plan length per trial")
    max_queued_jobs: int = Field(16, ge=1, le=1000)
    api_threads: int = Field(8, ge=1, le=200, description="threads that serve the plain "
                             "(store-reading) routes; few, because each competes for the "
                             "GIL with the event loop that answers the e-stop")
    api_concurrency: int = Field(8, ge=1, le=1000, description="requests worked on at once "
                                 "(the rest wait their turn; the e-stop never does): a short "
                                 "turn of the event loop for the e-stop's request")
    read_cache: bool | None = Field(
        None, description="answer repeated reads (health, trial and job lists, a trial and "
        "its CSV) from memory until a write changes them (server/api/read_cache.py); "
        "default: on for the embedded SQLite store, off for a server database, whose other "
        "consoles' writes this console does not see")
    stream_interval_s: float = Field(0.5, gt=0.0, le=10.0, description="SSE state period")
    gil_switch_interval_s: float = Field(
        0.001, gt=0.0, le=0.1, description="while the console serves, a thread waiting for "
        "the GIL gets it after this long (Python's default 0.005): the e-stop's few steps "
        "on the event loop wait less behind busy threads")

    @field_validator("camera_source", mode="before")
    @classmethod
    def _index_as_int(cls, value: Any) -> Any:
        """An environment variable is text; "0" means camera index 0, not a file named 0."""
        if isinstance(value, str) and value.strip().isdigit():
            return int(value)
        return value

    @field_validator("cors_origins")
    @classmethod
    def _no_wildcard(cls, origins: tuple[str, ...]) -> tuple[str, ...]:
        if any("*" in origin for origin in origins):
            raise ValueError("wildcard CORS origins are refused; list each origin exactly")
        return origins

    # ----------------------------------------------------------------- derived values
    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'console.db').resolve()}"

    @property
    def read_cache_enabled(self) -> bool:
        if self.read_cache is not None:
            return self.read_cache
        return self.resolved_database_url.startswith("sqlite")

    @property
    def resolved_rig_id(self) -> str:
        return self.rig_id or default_rig_id(self.hardware_backend)

    @property
    def resolved_artifact_dir(self) -> Path:
        return self.artifact_dir or self.data_dir

    @property
    def is_loopback(self) -> bool:
        return is_loopback_host(self.host)

    @property
    def token_required(self) -> bool:
        """Changes need the bearer token beyond loopback, and everywhere when asked to."""
        return self.require_token_always or not self.is_loopback

    def token_matches(self, given: str | None) -> bool:
        """Constant-time comparison with the API token (False when none is set)."""
        expected = self.api_token.get_secret_value() if self.api_token else ""
        return bool(expected and given) and secrets.compare_digest(
            str(given).encode(), expected.encode())

    def check_serving(self) -> None:
        """Refuse to serve without a token where one is required (and refuse weak ones),
        and the 3D console beyond loopback unless a token is required and set."""
        token = self.api_token.get_secret_value() if self.api_token else ""
        if self.scene_enabled and not is_loopback_host(self.viser_host) and not (
                self.token_required and token):
            raise ConfigError(
                f"the 3D console would listen on {self.viser_host}, beyond loopback, where "
                "anyone could press its buttons: keep CATHETER_VISER_HOST on 127.0.0.1, or "
                "set CATHETER_API_TOKEN with CATHETER_REQUIRE_TOKEN_ALWAYS=true (its panel "
                "then asks for the token)")
        if not self.token_required:
            return
        where = "always" if self.require_token_always else f"when bound to {self.host}"
        if not token:
            raise ConfigError(
                f"a bearer token is required {where}: set CATHETER_API_TOKEN "
                f"(at least {MIN_TOKEN_LENGTH} characters)"
            )
        if len(token) < MIN_TOKEN_LENGTH:
            raise ConfigError(
                f"CATHETER_API_TOKEN is {len(token)} characters; use at least "
                f"{MIN_TOKEN_LENGTH}"
            )

    def rig_config(self) -> RigConfig:
        try:
            return RigConfig(
                backend=self.hardware_backend,
                serial_port=self.serial_port,
                camera_source=self.camera_source,
                calibration_path=self.calibration_path,
                plant_config_path=self.plant_config,
                seed=self.rig_seed,
                limits=self.limits,
                control_period_s=self.control_period_s,
            )
        except ValueError as e:
            raise ConfigError(f"hardware settings are incomplete: {e}") from e


def default_rig_id(backend: str) -> str:
    """``<host name>-<backend>`` in the characters a rig id allows: one machine may drive a
    real rig and run a simulated one, and those must not share their jobs or models."""
    host = re.sub(r"[^A-Za-z0-9._-]+", "-", socket.gethostname()).strip("-._") or "host"
    return f"{host[:RIG_ID_LENGTH - len(backend) - 1]}-{backend}"


def is_loopback_host(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and localhost; False for 0.0.0.0 and every other address."""
    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def load_settings(env_file: str | Path | None = None, **overrides: Any) -> Settings:
    """Build settings from `overrides`, the environment and `env_file` (dotenv format)."""
    if env_file is not None and not Path(env_file).is_file():
        raise ConfigError(f"settings file {env_file} does not exist")
    try:
        return Settings(_env_file=env_file, **overrides)
    except ValueError as e:
        raise ConfigError(f"invalid settings: {e}") from e


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process's settings, built on first use; the file comes from $CATHETER_ENV_FILE."""
    return load_settings(os.environ.get(ENV_FILE_VARIABLE))
