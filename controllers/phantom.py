"""The atrium phantom of Exp 2: a parametric cavity, its entry channel and five targets.

One JSON file (``controllers/data/atrium_phantom.json``, documented in docs/control.md)
describes the phantom, so that Exp 2 and the viser scene use the same geometry. Everything
is in the world frame of the table plane: mm and degrees, x along the insertion axis, y
lateral, z up from the table (the phantom's floor is z = 0).

The cavity is an ellipse (its ``length_mm`` along x, ``width_mm`` along y). The entry
channel, like the inferior vena cava, is a straight tube of ``diameter_mm`` along +x that
opens into the cavity's proximal (-x) side. Each target is a triangle lying on the floor
with one vertex touching the cavity's distal (+x) wall: the target position is that vertex
and the target orientation is the angle of the triangle's midline through it, as in the
paper. A target is given by ``wall_y_mm`` (where on the distal wall its vertex sits) and
``theta_deg`` (its midline), and its x follows from the wall.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from hardware.errors import ConfigError

log = logging.getLogger(__name__)

DEFAULT_PHANTOM_PATH = Path(__file__).resolve().parent / "data" / "atrium_phantom.json"

# A target's midline must point into the wall: within this angle of the wall's outward normal.
MAX_MIDLINE_TO_NORMAL_DEG = 75.0


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Units(_Spec):
    length: Literal["mm"] = "mm"
    angle: Literal["deg"] = "deg"


class CavitySpec(_Spec):
    """The elliptical cavity (the atrium)."""

    center_x_mm: float = Field(..., description="cavity centre along the insertion axis")
    center_y_mm: float = Field(0.0, description="cavity centre, lateral")
    length_mm: float = Field(..., gt=0.0, le=200.0, description="extent along x")
    width_mm: float = Field(..., gt=0.0, le=200.0, description="extent along y")
    n_wall_points: int = Field(96, ge=16, le=2048, description="outline resolution")


class EntryChannelSpec(_Spec):
    """The straight entry channel (the inferior vena cava) along +x, centred on the cavity."""

    diameter_mm: float = Field(..., gt=0.0)
    start_x_mm: float = Field(..., description="x where the channel begins (proximal end)")


class TriangleSpec(_Spec):
    """Size of every target triangle."""

    height_mm: float = Field(6.0, gt=0.0, description="vertex to base, along the midline")
    base_mm: float = Field(5.0, gt=0.0, description="base width")


class TargetSpec(_Spec):
    id: int = Field(..., ge=1)
    wall_y_mm: float = Field(..., description="y of the vertex on the distal wall")
    theta_deg: float = Field(..., gt=-90.0, lt=90.0, description="midline angle from +x")


@dataclass(frozen=True, slots=True)
class PhantomTarget:
    """A target pose on the wall (Pose-like: x_mm, y_mm, theta_deg) and its id."""

    id: int
    x_mm: float
    y_mm: float
    theta_deg: float


class Phantom(_Spec):
    """The phantom file's content; geometry is derived from it on demand."""

    description: str = ""
    units: Units = Units()
    wall_height_mm: float = Field(12.0, gt=0.0, description="height of the extruded wall")
    cavity: CavitySpec
    entry_channel: EntryChannelSpec
    target_triangle: TriangleSpec = TriangleSpec()
    target_specs: list[TargetSpec] = Field(..., alias="targets", min_length=1)

    @model_validator(mode="after")
    def _consistent(self) -> Phantom:
        half_width = self.cavity.width_mm / 2.0
        radius = self.entry_channel.diameter_mm / 2.0
        if radius >= half_width:
            raise ValueError(
                f"entry_channel.diameter_mm {self.entry_channel.diameter_mm} must be "
                f"narrower than cavity.width_mm {self.cavity.width_mm}"
            )
        if self.entry_channel.start_x_mm >= self._channel_join_x_mm():
            raise ValueError(
                f"entry_channel.start_x_mm {self.entry_channel.start_x_mm} must lie before "
                f"the cavity's proximal wall at x = {self._channel_join_x_mm():.1f} mm"
            )
        ids = [t.id for t in self.target_specs]
        if len(set(ids)) != len(ids):
            raise ValueError(f"target ids must be unique, got {ids}")
        for spec in self.target_specs:
            offset = abs(spec.wall_y_mm - self.cavity.center_y_mm)
            if offset >= half_width:
                raise ValueError(
                    f"target {spec.id}: wall_y_mm {spec.wall_y_mm} is off the cavity "
                    f"(|y - centre| must be below {half_width} mm)"
                )
            normal = self._distal_normal_deg(spec.wall_y_mm)
            if abs(spec.theta_deg - normal) > MAX_MIDLINE_TO_NORMAL_DEG:
                raise ValueError(
                    f"target {spec.id}: theta_deg {spec.theta_deg} points along the wall, "
                    f"not into it (wall normal {normal:.1f} deg)"
                )
        return self

    # ----------------------------------------------------------------- wall
    def _semi_axes(self) -> tuple[float, float]:
        return self.cavity.length_mm / 2.0, self.cavity.width_mm / 2.0

    def _channel_join_x_mm(self) -> float:
        """x where the channel's walls meet the cavity's proximal wall."""
        a, b = self._semi_axes()
        r = self.entry_channel.diameter_mm / 2.0
        return self.cavity.center_x_mm - a * math.sqrt(1.0 - (r / b) ** 2)

    def _distal_wall_x_mm(self, y_mm: float) -> float:
        a, b = self._semi_axes()
        v = (y_mm - self.cavity.center_y_mm) / b
        return self.cavity.center_x_mm + a * math.sqrt(1.0 - v * v)

    def _distal_normal_deg(self, y_mm: float) -> float:
        """Angle of the wall's outward normal where the distal wall passes through y."""
        a, b = self._semi_axes()
        x = self._distal_wall_x_mm(y_mm) - self.cavity.center_x_mm
        y = y_mm - self.cavity.center_y_mm
        return math.degrees(math.atan2(y / b**2, x / a**2))

    def wall_polyline_mm(self) -> np.ndarray:
        """(P, 2) open outline of the inner wall, counter-clockwise around the cavity.

        It runs from the channel's lower wall at its proximal end, around the cavity through
        its distal side, and back along the channel's upper wall; the cavity's interior lies
        to the left of every segment.
        """
        a, b = self._semi_axes()
        cx, cy = self.cavity.center_x_mm, self.cavity.center_y_mm
        r = self.entry_channel.diameter_mm / 2.0
        phi0 = math.asin(r / b)
        phi = np.linspace(-math.pi + phi0, math.pi - phi0, self.cavity.n_wall_points)
        arc = np.column_stack([cx + a * np.cos(phi), cy + b * np.sin(phi)])
        x0 = self.entry_channel.start_x_mm
        start = np.array([[x0, cy - r]])
        end = np.array([[x0, cy + r]])
        return np.vstack([start, arc, end])

    def wall_normals_deg(self) -> np.ndarray:
        """(P-1,) outward normal angle of each wall segment (pointing out of the cavity)."""
        d = np.diff(self.wall_polyline_mm(), axis=0)
        return np.degrees(np.arctan2(-d[:, 0], d[:, 1]))

    def nearest_wall_point_mm(self, xy_mm: np.ndarray) -> tuple[np.ndarray, float, float]:
        """(point (2,), distance mm, outward normal deg) of the wall point nearest to xy."""
        p = np.asarray(xy_mm, dtype=float).reshape(2)
        poly = self.wall_polyline_mm()
        a, d = poly[:-1], np.diff(poly, axis=0)
        s = np.clip(np.einsum("ij,ij->i", p - a, d) / np.einsum("ij,ij->i", d, d), 0.0, 1.0)
        feet = a + s[:, None] * d
        dist = np.linalg.norm(feet - p, axis=1)
        k = int(np.argmin(dist))
        return feet[k], float(dist[k]), float(self.wall_normals_deg()[k])

    # ----------------------------------------------------------------- targets
    @property
    def targets(self) -> list[PhantomTarget]:
        """The target poses in the world frame, in file order."""
        return [
            PhantomTarget(t.id, self._distal_wall_x_mm(t.wall_y_mm), t.wall_y_mm, t.theta_deg)
            for t in self.target_specs
        ]

    def target(self, target_id: int) -> PhantomTarget:
        for t in self.targets:
            if t.id == target_id:
                return t
        raise ConfigError(f"the phantom has no target {target_id}")

    def target_triangle_mm(self, target: PhantomTarget) -> np.ndarray:
        """(3, 2) corners of a target's triangle: its vertex first, then the base corners."""
        th = math.radians(target.theta_deg)
        u = np.array([math.cos(th), math.sin(th)])
        n = np.array([-u[1], u[0]])
        vertex = np.array([target.x_mm, target.y_mm])
        base = vertex - self.target_triangle.height_mm * u
        half = self.target_triangle.base_mm / 2.0
        return np.vstack([vertex, base + half * n, base - half * n])

    # ----------------------------------------------------------------- mesh
    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """The wall extruded from z = 0 to wall_height_mm: vertices (V, 3), faces (F, 3).

        Faces wind counter-clockwise seen from inside the cavity, so their normals point in.
        """
        poly = self.wall_polyline_mm()
        p = len(poly)
        low = np.column_stack([poly, np.zeros(p)])
        high = np.column_stack([poly, np.full(p, self.wall_height_mm)])
        vertices = np.vstack([low, high])
        i = np.arange(p - 1)
        faces = np.vstack(
            [np.column_stack([i, i + 1, p + i + 1]), np.column_stack([i, p + i + 1, p + i])]
        )
        return vertices.astype(float), faces.astype(np.int64)


def load_phantom(path: str | Path | None = None) -> Phantom:
    """Read and check a phantom file; None reads the default atrium phantom."""
    file = DEFAULT_PHANTOM_PATH if path is None else Path(path)
    try:
        raw = json.loads(file.read_text(encoding="utf-8"))
    except OSError as e:
        raise ConfigError(f"cannot read the phantom file {file}: {e}") from e
    except json.JSONDecodeError as e:
        raise ConfigError(f"phantom file {file} is not valid JSON: {e}") from e
    try:
        phantom = Phantom.model_validate(raw)
    except ValidationError as e:
        first = e.errors()[0]
        where = ".".join(str(part) for part in first["loc"]) or "(top level)"
        raise ConfigError(f"phantom file {file}: {where}: {first['msg']}") from e
    log.debug("loaded phantom %s with %d targets", file, len(phantom.target_specs))
    return phantom


def intersect_ray_plane(
    origin: np.ndarray, direction: np.ndarray, plane_z_mm: float = 0.0
) -> np.ndarray | None:
    """Where a ray meets the horizontal plane z = plane_z_mm: (3,), or None if it never does."""
    o = np.asarray(origin, dtype=float).reshape(3)
    d = np.asarray(direction, dtype=float).reshape(3)
    if abs(d[2]) < 1e-12:
        return None
    t = (plane_z_mm - o[2]) / d[2]
    return o + t * d if t > 0.0 else None


def intersect_ray_mesh(
    origin: np.ndarray, direction: np.ndarray, vertices: np.ndarray, faces: np.ndarray
) -> tuple[np.ndarray, int] | None:
    """The nearest hit of a ray on a triangle mesh (Moller-Trumbore, both sides).

    Returns (point (3,), face index), or None when the ray misses every face. Vectorised
    over the faces because the phantom has a few hundred; no spatial index is needed.
    """
    o = np.asarray(origin, dtype=float).reshape(3)
    d = np.asarray(direction, dtype=float).reshape(3)
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces)]
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    pvec = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = o - v0
    u = np.einsum("ij,ij->i", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    v = (qvec @ d) * inv
    t = np.einsum("ij,ij->i", e2, qvec) * inv
    hit = ok & (u >= 0.0) & (v >= 0.0) & (u + v <= 1.0) & (t > 1e-9)
    if not np.any(hit):
        return None
    k = int(np.flatnonzero(hit)[np.argmin(t[hit])])
    return o + t[k] * d, k
