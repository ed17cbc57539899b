"""The viser 3D console: scene, GUI panel, click picking and the backend it talks to.

The server implements :class:`SceneBackend` on its job queue and calls :func:`start_scene`;
nothing in this package touches the hardware.
"""

from server.scene.backend import (
    ActiveJob,
    ModelChoice,
    SceneBackend,
    SceneState,
    TargetCheck,
    TargetPose,
    TrialOutcome,
)
from server.scene.console import SceneConfig, SceneConsole, start_scene
from server.scene.picking import Pick, Picker
from server.scene.shape import CatheterGeometry, pcc_backbone_mm

__all__ = [
    "ActiveJob",
    "CatheterGeometry",
    "ModelChoice",
    "Pick",
    "Picker",
    "SceneBackend",
    "SceneConfig",
    "SceneConsole",
    "SceneState",
    "TargetCheck",
    "TargetPose",
    "TrialOutcome",
    "pcc_backbone_mm",
    "start_scene",
]
