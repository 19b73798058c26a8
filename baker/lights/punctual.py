"""Light sources: KHR_lights_punctual lights in world space, and the `--lights` file.

Units (DESIGN.md): point and spot `intensity` in candela, used as W/sr; directional in lux,
used as W/m²; `color` linear RGB. No photometric conversion.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..kernels.falloff import INVERSE_SQUARE, falloffs
from ..transforms import node_local_matrix

KINDS = ("point", "spot", "directional")


@dataclass(frozen=True)
class Light:
    name: str
    kind: str  # "point" | "spot" | "directional"
    position: np.ndarray  # (3,) float64, world; unused for directional
    direction: np.ndarray  # (3,) float64 unit, world: where the light points (node -Z)
    color: np.ndarray  # (3,) float64 linear RGB
    intensity: float  # cd (point, spot) or lx (directional)
    range: float  # scene units; inf where the asset gives none
    inner_cone: float  # radians, spot only
    outer_cone: float  # radians, spot only
    part_of: str = ""  # what the light is a part of: "sky" for the sky's views (lights/sky_views.py)

    @property
    def radiant(self) -> np.ndarray:
        """Colour times intensity: (3,) W/sr for point and spot, W/m² for directional."""
        return self.color * self.intensity

    @property
    def spot_scale(self) -> float:
        """KHR_lights_punctual's cone: scale = 1 / max(0.001, cos(inner) - cos(outer))."""
        return 1.0 / max(0.001, math.cos(self.inner_cone) - math.cos(self.outer_cone))

    @property
    def spot_offset(self) -> float:
        """offset = -cos(outer) * scale."""
        return -math.cos(self.outer_cone) * self.spot_scale

    def falloff(self, distance, cos_axis, law: int = INVERSE_SQUARE, seed_exponent: float = 0.0) -> np.ndarray:
        """(n,) float64 factor on a point or spot light's intensity at `distance` (n,) from it and
        `cos_axis` (n,) = dot(its direction, -L) off its axis (kernels.falloff)."""
        distance = np.ascontiguousarray(distance, dtype=np.float64).reshape(-1)
        cos_axis = np.ascontiguousarray(np.broadcast_to(cos_axis, distance.shape), dtype=np.float64)
        out = np.empty(len(distance))
        falloffs(self.kind == "spot", distance, cos_axis, self.range, self.spot_scale, self.spot_offset, law,
                 seed_exponent, out)
        return out


def light_from_khr(spec: dict, world_from_light: np.ndarray, name: str, where: str) -> Light:
    """Build a Light from a KHR_lights_punctual light object and its node's world matrix."""
    if not isinstance(spec, dict):
        raise SceneError(f"{where}: a light must be a JSON object")
    kind = spec.get("type")
    if kind not in KINDS:
        raise SceneError(f"{where}: light type {kind!r} is not one of {', '.join(KINDS)}")
    color = _finite_vector(spec.get("color", [1.0, 1.0, 1.0]), 3, f"{where}: color")
    if np.any(color < 0):
        raise SceneError(f"{where}: color must not be negative")
    intensity = _finite_number(spec.get("intensity", 1.0), f"{where}: intensity")
    if intensity < 0:
        raise SceneError(f"{where}: intensity must not be negative, got {intensity}")
    light_range = math.inf
    if "range" in spec and kind != "directional":
        light_range = _finite_number(spec["range"], f"{where}: range")
        if light_range <= 0:
            raise SceneError(f"{where}: range must be positive, got {light_range}")
    inner, outer = 0.0, math.pi / 4
    if kind == "spot":
        cone = spec.get("spot", {})
        inner = _finite_number(cone.get("innerConeAngle", 0.0), f"{where}: innerConeAngle")
        outer = _finite_number(cone.get("outerConeAngle", math.pi / 4), f"{where}: outerConeAngle")
        if not (0 <= inner < outer <= math.pi / 2 + 1e-9):
            raise SceneError(
                f"{where}: spot cone needs 0 <= innerConeAngle < outerConeAngle <= pi/2, "
                f"got {inner} and {outer}"
            )
    linear = world_from_light[:3, :3]
    direction = linear @ np.array([0.0, 0.0, -1.0])
    norm = np.linalg.norm(direction)
    if not np.isfinite(norm) or norm < 1e-12:
        raise SceneError(f"{where}: the light's node transform is degenerate")
    return Light(
        name=name,
        kind=kind,
        position=np.array(world_from_light[:3, 3], dtype=np.float64),
        direction=direction / norm,
        color=color,
        intensity=intensity,
        range=light_range,
        inner_cone=inner,
        outer_cone=outer,
    )


def load_lights_file(path: str | Path) -> list[Light]:
    """Lights from a JSON file: {"lights": [KHR light object + node placement, ...]}.

    Each entry is a KHR_lights_punctual light object (type, color, intensity, range, spot)
    with its placement given as a node would: `matrix`, or `translation` / `rotation` /
    `scale`; `direction` ([x, y, z], world) may stand in for `rotation`.
    """
    path = Path(path)
    where = f"lights file {path}"
    if not path.is_file():
        raise SceneError(f"{where}: no such file")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SceneError(f"{where}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    entries = doc.get("lights") if isinstance(doc, dict) else None
    if not isinstance(entries, list):
        raise SceneError(f'{where}: expected an object with a "lights" list')
    return lights_from_entries(entries, where, path.stem)


def lights_from_entries(entries, where: str, name: str = "light") -> list[Light]:
    """Lights from the entries of a lights file's "lights" list (see load_lights_file), given
    as plain data; `where` names them in errors, `name` is the stem of unnamed lights' names."""
    lights = []
    for i, entry in enumerate(entries):
        entry_where = f"{where}: light {i}"
        if not isinstance(entry, dict):
            raise SceneError(f"{entry_where}: must be a JSON object")
        placement = dict(entry)
        if "direction" in entry:
            placement["rotation"] = rotation_to_direction(
                _finite_vector(entry["direction"], 3, f"{entry_where}: direction"), entry_where
            )
        world = node_local_matrix(placement, entry_where)
        lights.append(light_from_khr(entry, world, entry.get("name", f"{name}[{i}]"), entry_where))
    return lights


def rotation_to_direction(direction: np.ndarray, where: str) -> list[float]:
    """The quaternion (x, y, z, w) that turns -Z onto `direction`."""
    norm = np.linalg.norm(direction)
    if norm < 1e-12:
        raise SceneError(f"{where}: direction must not be zero")
    d = direction / norm
    src = np.array([0.0, 0.0, -1.0])
    c = float(np.dot(src, d))
    if c < -1 + 1e-12:  # opposite: half turn about Y
        return [0.0, 1.0, 0.0, 0.0]
    axis = np.cross(src, d)
    w = 1.0 + c
    q = np.array([axis[0], axis[1], axis[2], w])
    return list(q / np.linalg.norm(q))


def _finite_number(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SceneError(f"{what} must be a finite number, got {value!r}")
    return float(value)


def _finite_vector(value, n: int, what: str) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise SceneError(f"{what} must be a list of {n} numbers, got {value!r}")
    return np.array([_finite_number(v, what) for v in value], dtype=np.float64)
