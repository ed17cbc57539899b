"""Phantom target headings per rig: the middle of the heading band a rig reaches at each y.

With two chambers the catheter reaches only a band of headings at each lateral position, and
that band depends on the catheter (plant config and fabrication). The atrium phantom's
headings were set once for the default simulated plant (docs/control.md); on another rig
many of them fall outside what it can reach, so every attempt there would be aimed
elsewhere. The same sweep derives them for any rig: the rig is settled from rest at every
pressure of an 11 x 11 grid over 0..60 kPa, the settled poses form a surface over the
grid (two triangles per cell, as the model workspace does), and the band at y is where
that surface crosses the line y = const in the (y, theta) plane. The result is stored
beside the rig's dataset (``phantom_headings.json``) with the rig's provenance, so every
method sees the same targets and a later run reuses them.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.control import Workspace
from controllers.experiments.common import settle
from controllers.experiments.provenance import RIG_IDENTITY_KEYS, RigMismatchError, rig_mismatches
from controllers.phantom import Phantom
from hardware.errors import ConfigError
from hardware.plant import load_plant_config

if TYPE_CHECKING:
    from hardware.session import RigSession

log = logging.getLogger(__name__)

HEADINGS_FILE = "phantom_headings.json"
SWEEP_GRID = 11
SWEEP_MAX_KPA = 60.0


def sweep_surface(session: RigSession, grid: int = SWEEP_GRID,
                  max_kpa: float = SWEEP_MAX_KPA) -> Workspace:
    """The rig's settled poses (x, y, theta) on a grid x grid pressure grid, each from rest."""
    def settled(pressures: np.ndarray) -> np.ndarray:
        poses = []
        for p in pressures:
            settle(session, np.zeros(session.n_inputs))
            poses.append(settle(session, p).as_array(3))
        settle(session, np.zeros(session.n_inputs))
        return np.array(poses)

    high = min(max_kpa, session.limits.max_pressure_kpa)
    return Workspace.from_steady_state_map(settled, np.zeros(2), np.full(2, high), grid)


def heading_band(surface: Workspace, y_mm: float) -> tuple[float, float] | None:
    """(lowest, highest) heading (deg) the surface reaches at lateral position y, or None."""
    tri = surface.triangles((1, 2))[0]               # (T, 3, 2): (y, theta) per corner
    a, b = tri, np.roll(tri, -1, axis=1)              # the three edges of every triangle
    ya, yb = a[..., 0], b[..., 0]
    crosses = (np.minimum(ya, yb) <= y_mm) & (np.maximum(ya, yb) >= y_mm) & (ya != yb)
    if not crosses.any():
        return None
    s = (y_mm - ya[crosses]) / (yb[crosses] - ya[crosses])
    theta = a[..., 1][crosses] + s * (b[..., 1][crosses] - a[..., 1][crosses])
    return float(theta.min()), float(theta.max())


def derive_headings(surface: Workspace, phantom: Phantom) -> list[dict[str, Any]]:
    """Per target: its wall y, the band the rig reaches there and the band's middle."""
    out = []
    for spec in phantom.target_specs:
        band = heading_band(surface, spec.wall_y_mm)
        if band is None:
            raise ConfigError(f"phantom target {spec.id} (y = {spec.wall_y_mm} mm) lies beyond "
                              "every y this rig reaches; no heading can be derived")
        out.append({"id": spec.id, "wall_y_mm": spec.wall_y_mm,
                    "band_deg": [round(band[0], 2), round(band[1], 2)],
                    "theta_deg": float(round((band[0] + band[1]) / 2.0))})
    return out


def with_headings(phantom: Phantom, headings: list[dict[str, Any]]) -> Phantom:
    """The phantom with each target's heading replaced (validated like the file)."""
    theta = {int(h["id"]): float(h["theta_deg"]) for h in headings}
    raw = phantom.model_dump(by_alias=True)
    for spec in raw["targets"]:
        if spec["id"] not in theta:
            raise ConfigError(f"the headings give no heading for phantom target {spec['id']}")
        spec["theta_deg"] = theta[spec["id"]]
    try:
        return Phantom.model_validate(raw)
    except ValueError as e:
        raise ConfigError(f"the derived headings do not fit the phantom: {e}") from e


def is_default_plant(provenance: dict[str, Any]) -> bool:
    """Whether the session runs the default simulated plant (whose headings the file holds)."""
    return (provenance.get("backend") == "simulated"
            and provenance.get("plant_config_hash") == load_plant_config(None).config_hash())


def phantom_for_rig(session: RigSession, phantom: Phantom, dataset_folder: Path) -> Phantom:
    """The phantom with this rig's headings: the file's on the default plant; otherwise the
    ones stored beside the dataset, derived by the sweep (and stored) when there are none."""
    provenance = session.provenance()
    if is_default_plant(provenance):
        return phantom
    path = Path(dataset_folder) / HEADINGS_FILE
    if path.is_file():
        stored = json.loads(path.read_text(encoding="utf-8"))
        lines = rig_mismatches(stored.get("rig", {}), provenance)
        if lines:
            raise RigMismatchError(f"{path} was derived on another rig ({'; '.join(lines)})")
        return with_headings(phantom, stored["targets"])
    log.info("deriving the phantom headings for this rig (%d x %d pressure sweep)",
             SWEEP_GRID, SWEEP_GRID)
    headings = derive_headings(sweep_surface(session), phantom)
    record = {"rig": {k: provenance.get(k) for k in RIG_IDENTITY_KEYS},
              "sweep": {"grid": SWEEP_GRID, "max_kpa": SWEEP_MAX_KPA,
                        "settle": "from rest, until stable"},
              "targets": headings}
    path.write_text(json.dumps(record, indent=2), encoding="utf-8")
    return with_headings(phantom, headings)
