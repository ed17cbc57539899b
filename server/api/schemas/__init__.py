"""Request and response schemas (families like JobCreate / JobPublic).

Table1Row / Table2Row are defined once in controllers.metrics_tables, which the experiment
reports use too, and are re-exported here.

Field names carry their units (x_mm, theta_deg, pressures_kpa, time_s).
"""

from controllers.metrics_tables import Table1Row, Table2Row
from server.api.schemas.catalog import (
    ControllerPublic,
    DatasetCollect,
    DatasetPublic,
    ModelDetail,
    ModelPublic,
    ModelTrain,
)
from server.api.schemas.common import (
    ControllerName,
    ErrorPublic,
    JobState,
    ModelKind,
    Page,
    PosePublic,
    TargetIn,
)
from server.api.schemas.jobs import JobCreate, JobPublic
from server.api.schemas.status import EStopPublic, ExperimentCreate, HealthPublic
from server.api.schemas.trials import TrialDetail, TrialPublic, TrialSamplePublic

__all__ = [
    "ControllerName",
    "ControllerPublic",
    "DatasetCollect",
    "DatasetPublic",
    "EStopPublic",
    "ErrorPublic",
    "ExperimentCreate",
    "HealthPublic",
    "JobCreate",
    "JobPublic",
    "JobState",
    "ModelDetail",
    "ModelKind",
    "ModelPublic",
    "ModelTrain",
    "Page",
    "PosePublic",
    "TargetIn",
    "Table1Row",
    "Table2Row",
    "TrialDetail",
    "TrialPublic",
    "TrialSamplePublic",
]
