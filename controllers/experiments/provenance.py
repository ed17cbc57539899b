"""Is this the catheter the dataset was recorded on? Models must run on the rig they learned.

The simulated bench's seed draws the catheter's fabrication spread (curvature gains,
pre-bends, base angle), and its plant config fixes the design. A model trained on one seed's
data and run on another seed's bench meets a different catheter, and nothing in its errors
says so. So an experiment compares the dataset's recorded rig (``manifest["rig"]``) with the
session's provenance and refuses a mismatch, naming each field that differs.
"""

from __future__ import annotations

import logging
from typing import Any

from hardware.dataset import Dataset
from hardware.errors import ConfigError

log = logging.getLogger(__name__)

RIG_IDENTITY_KEYS = ("backend", "seed", "plant_config_hash")
"""What makes two rigs the same catheter: backend, bench seed, plant-config hash."""


class RigMismatchError(ConfigError):
    """The session's rig is not the one the dataset was recorded on."""


def dataset_bench_seed(dataset: Dataset) -> int | None:
    """The bench seed the dataset was recorded with, or None (real rig, imported data)."""
    seed = dataset.rig_provenance.get("seed")
    return None if seed is None else int(seed)


def rig_mismatches(recorded: dict[str, Any], session: dict[str, Any]) -> list[str]:
    """One line per identity field that both record and that differs."""
    lines = []
    for key in RIG_IDENTITY_KEYS:
        if key in recorded and recorded.get(key) != session.get(key):
            lines.append(f"{key}: dataset {recorded[key]!r}, session {session.get(key)!r}")
    return lines


def check_same_rig(dataset: Dataset, session_provenance: dict[str, Any],
                   label: str = "the dataset") -> None:
    """RigMismatchError unless the session's rig is the dataset's (when it recorded one)."""
    recorded = dataset.rig_provenance
    if not recorded:
        log.warning("%s records no rig; cannot check that it was recorded on this one", label)
        return
    lines = rig_mismatches(recorded, session_provenance)
    if lines:
        raise RigMismatchError(
            f"{label} was recorded on another rig than this session's ({'; '.join(lines)}). "
            "Models trained on it would run on a different catheter: open the session with "
            "the dataset's bench seed (--bench-seed, default: the dataset's) and plant config "
            "(--plant-config), or collect a dataset on this rig")
