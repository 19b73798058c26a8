"""The sky as K directional light views (DESIGN.md, "Sky"): the sphere of directions split into
cells, each a directional light with an orthographic light image of its own, as the sun's.

Cells. Each hemisphere (above and below the horizon, so that no cell straddles it) is split
into K / 2 cells of equal solid angle 4π / K, zonally (after Leopardi's recursive zonal
partition): a cap around the pole, then collars of cells as square as their count allows, the
collar edges placed so that every cell has exactly its share of cos θ. Fewer than five cells
a hemisphere are sectors of it instead. For an environment image, patches far brighter than
the sky around them (a sun, a lamp in an interior) get a view of their own on top of the K
(at most MAX_BRIGHT_PATCHES): a pixel brighter than BRIGHT_FACTOR times the image's mean
radiance is bright; connected bright pixels form a patch; a patch with at least
MIN_PATCH_SHARE of the sky's light and no larger than a cell is taken out of its cells.

What a view carries. The cell's light, ∫ L(ω) dω over its directions Ω_j, arrives from a spread
of directions; the view stands for it as a directional light from d_j = V_j / |V_j| with
illuminance E_j,c = d_j . V_j,c, V the cell's irradiance vector ∫_Ωj L(ω) ω dω (per channel;
d from the luminance's). Any receiver that has the whole cell above its horizon gets exactly
the cell's irradiance n . V from it (the cosine is linear in ω): in luminance, and in every
channel whose light leans the luminance's way (a gradient's red, brighter at the horizon,
errs by 1.4% on a plane at K = 64); DESIGN.md's E_j = ∫ L dω
would make every such receiver brighter by 1 / |mean ω| (1.6% on an open plane at K = 64).
Receivers whose horizon cuts a cell, and shadows, which each view casts from one direction,
are where the K views err; the error falls as the cells shrink (tools/error_vs_time.py).

Views whose cell carries no light (a black ground, black parts of an image) are left out and
listed as skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .punctual import Light
from .sky import LUMINANCE, Sky, pixel_directions, pixel_moments, row_solid_angles

SKY = "sky"  # Light.part_of of every sky view
BRIGHT_FACTOR = 100.0
MIN_PATCH_SHARE = 0.01
MAX_BRIGHT_PATCHES = 4
_MIN_SECTORS = 5  # a hemisphere of fewer cells is split into sectors, not a cap and collars


@dataclass(frozen=True)
class Cells:
    """A partition of the sphere into cells, each a rectangle in (z = cos θ, φ) of the sky's
    frame, listed upper hemisphere first."""

    z_low: np.ndarray  # (C,) float64
    z_high: np.ndarray  # (C,)
    phi_low: np.ndarray  # (C,) radians in [-pi, pi), the cell's first azimuth
    phi_width: np.ndarray  # (C,) radians (2 pi for a cap)

    def __len__(self):
        return len(self.z_low)


def equal_area_cells(count: int) -> Cells:
    """`count` (even) cells of solid angle 4π / count, count / 2 a hemisphere (see the module)."""
    per = count // 2
    bands = _hemisphere_bands(per)  # (z_low, z_high, cells) from the pole down, z in [0, 1]
    z0, z1, p0, pw = [], [], [], []
    for upper in (True, False):
        for band, (low, high, n) in enumerate(bands):
            width = 2 * math.pi / n
            offset = 0.5 * width * (band % 2)  # collars alternate by half a cell: no edges in a line
            for k in range(n):
                z0.append(low if upper else -high)
                z1.append(high if upper else -low)
                p0.append(-math.pi + offset + k * width)
                pw.append(width)
    return Cells(*(np.array(a, dtype=np.float64) for a in (z0, z1, p0, pw)))


def _hemisphere_bands(cells: int) -> list[tuple[float, float, int]]:
    """A hemisphere (z in [0, 1]) in bands of equal-area cells: [(z_low, z_high, count)]."""
    if cells < _MIN_SECTORS:
        return [(0.0, 1.0, cells)]
    area = 2 * math.pi / cells
    cap = math.acos(1 - 1 / cells)  # a cap of one cell's area
    collars = max(1, round((math.pi / 2 - cap) / math.sqrt(area)))
    step = (math.pi / 2 - cap) / collars
    counts, carried = [], 0.0
    for i in range(collars):  # Leopardi: round each collar's ideal count, carrying the remainder
        top, bottom = cap + i * step, cap + (i + 1) * step
        ideal = 2 * math.pi * (math.cos(top) - math.cos(bottom)) / area + carried
        counts.append(max(1, round(ideal)))
        carried = ideal - counts[-1]
    counts[-1] += cells - 1 - sum(counts)
    bands, done = [(1 - 1 / cells, 1.0, 1)], 1
    for n in counts:  # the collar edges follow from the counts: z = 1 - (cells above) / cells
        bands.append((1 - (done + n) / cells, 1 - done / cells, n))
        done += n
    return [(max(low, 0.0), high, n) for low, high, n in bands]


def cell_of(cells: Cells, direction: np.ndarray) -> np.ndarray:
    """(n,) int64 the cell holding each unit direction (n, 3) of the sky's frame."""
    z = np.clip(direction[:, 1], -1.0, 1.0)
    phi = np.arctan2(direction[:, 2], direction[:, 0])
    out = np.full(len(z), -1, dtype=np.int64)
    # Cells of one band share z_low / z_high and tile [-pi, pi) from phi_low[first]: find the
    # band by z, then the sector by phi.
    band_key = np.stack([cells.z_low, cells.z_high], axis=1)
    _, first, counts = np.unique(band_key, axis=0, return_index=True, return_counts=True)
    for start, n in zip(first, counts):
        inside = (z >= cells.z_low[start]) & (z < cells.z_high[start]) if cells.z_high[start] < 1.0 else \
            (z >= cells.z_low[start])
        if cells.z_low[start] == -1.0:
            inside |= z <= -1.0
        rows = np.flatnonzero(inside & (out < 0))
        sector = np.floor(np.mod(phi[rows] - cells.phi_low[start], 2 * math.pi) / (2 * math.pi / n)).astype(np.int64)
        out[rows] = start + np.minimum(sector, n - 1)
    return out


@dataclass(frozen=True)
class SkyView:
    kind: str  # "cell" | "bright patch"
    direction: np.ndarray  # (3,) unit world direction towards the sky (the light travels along -direction)
    illuminance: np.ndarray  # (3,) W/m² the directional light carries: d . ∫ L ω dω per channel
    radiance_integral: np.ndarray  # (3,) W/m² ∫ L dω over the view's directions
    solid_angle: float  # sr


@dataclass(frozen=True)
class SkyViews:
    """The sky split into views: the lights that bake it, and what the report says of it."""

    sky: Sky
    requested: int  # K, the equal-area cells
    views: tuple[SkyView, ...]  # the views that carry light, cells first, then bright patches
    skipped: tuple[dict, ...]  # {"what", "why"} of cells left out
    total: np.ndarray  # (3,) ∫ L dω over the sphere, W/m²
    error: dict = field(default_factory=dict)  # what the bake measured of the views' error

    def directions_and_illuminance(self) -> tuple[np.ndarray, np.ndarray]:
        """(V, 3) unit directions towards the sky and (V, 3) illuminance of the views, W/m²."""
        return (np.array([v.direction for v in self.views]).reshape(-1, 3),
                np.array([v.illuminance for v in self.views]).reshape(-1, 3))

    @property
    def lights(self) -> tuple[Light, ...]:
        """Each view as a directional light (Light.part_of = "sky")."""
        out = []
        for j, view in enumerate(self.views):
            intensity = float(view.illuminance.max())
            out.append(Light(name=f"sky {j}", kind="directional", position=np.zeros(3), direction=-view.direction,
                             color=view.illuminance / intensity, intensity=intensity, range=math.inf,
                             inner_cone=0.0, outer_cone=math.pi / 4, part_of=SKY))
        return tuple(out)

    def report(self, per_view: tuple[dict, ...] = ()) -> dict:
        """The report's `sky` entry; per_view: the light G-buffers' per-light entries of the
        views (light_gbuffer.LightGBuffers.per_light, in view order), for their pixels and VPLs."""
        total = float(self.total @ LUMINANCE)
        views = []
        for j, view in enumerate(self.views):
            entry = {"view": f"sky {j}", "kind": view.kind,
                     "direction": [round(float(c), 6) for c in view.direction],
                     "elevation_deg": round(math.degrees(math.asin(float(np.clip(view.direction[1], -1, 1)))), 3),
                     "solid_angle_sr": float(view.solid_angle), "illuminance": view.illuminance.tolist(),
                     "share": float(view.radiance_integral @ LUMINANCE) / total if total > 0 else 0.0}
            if j < len(per_view):
                entry.update(pixels_hit=per_view[j]["pixels_hit"], vpls=per_view[j]["vpls"])
                if per_view[j]["skipped_views"]:
                    entry["skipped"] = "; ".join(per_view[j]["skipped_views"].values())
            views.append(entry)
        return {**self.sky.description, "views_requested": self.requested, "views": len(self.views),
                "bright_patches": sum(view.kind == "bright patch" for view in self.views),
                "radiance_integral": self.total.tolist(), "view_list": views,
                "skipped": self.skipped_report(per_view), **({"error": self.error} if self.error else {})}

    def skipped_report(self, per_view: tuple[dict, ...] = ()) -> list[dict]:
        """What of the sky was left out and why: cells without light, views that see nothing."""
        blind = [f"sky {j}" for j, info in enumerate(per_view) if info["skipped_views"]]
        return list(self.skipped) + ([{"what": f"{len(blind)} sky views ({', '.join(blind)})",
                                       "why": "they see no geometry"}] if blind else [])


def sky_views(sky: Sky, count: int) -> SkyViews:
    """The sky in `count` equal-area cells, and an environment's bright patches each in a view."""
    cells = equal_area_cells(count)
    if sky.image is None:
        light, vector, omega = sky.light_through(cells.z_low, cells.z_high, cells.phi_low, cells.phi_width)
        kinds = ["cell"] * len(cells)
    else:
        light, vector, omega, patches = _image_light(sky, cells)
        kinds = ["cell"] * len(cells) + ["bright patch"] * patches
    lit = (light > 0).any(axis=1)
    dark_upper, dark_lower = int((~lit[:len(cells) // 2]).sum()), int((~lit[len(cells) // 2:]).sum())
    axis = np.einsum("c,gca->ga", LUMINANCE, vector)
    grey = ~np.any(axis != 0, axis=1)  # no luminance vector (light that cancels out): the channels' sum
    axis[grey] = vector[grey].sum(axis=1)
    d = axis / np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-300)
    world = d @ sky.world_from_sky.T
    carried = np.maximum(np.einsum("gca,ga->gc", vector, d), 0.0)
    views = [SkyView(kinds[g], world[g], carried[g], light[g], float(omega[g])) for g in np.flatnonzero(lit)]
    skipped = []
    if dark_lower:
        why = "the ground colour is black" if sky.ground_is_black else "no light from those directions"
        skipped.append({"what": f"{dark_lower} sky views below the horizon", "why": why})
    if dark_upper:
        skipped.append({"what": f"{dark_upper} sky views above the horizon", "why": "no light from those directions"})
    return SkyViews(sky, count, tuple(views), tuple(skipped), light.sum(axis=0))


def _image_light(sky: Sky, cells: Cells):
    """An environment's light per cell and bright patch, summed over its pixels (each in the
    cell of its centre): (∫ L dω (G, 3), ∫ L ω dω (G, channel, axis), solid angle (G,), number
    of bright patches), G the cells and then the patches."""
    height, width = sky.image.shape[:2]
    cell = cell_of(cells, pixel_directions(height, width).reshape(-1, 3))
    radiance = sky.image.reshape(-1, 3)
    solid_angle = np.repeat(row_solid_angles(height, width), width)
    patches = _bright_patches(sky, radiance, solid_angle, 4 * math.pi / len(cells))
    for p, pixels in enumerate(patches):
        cell[pixels] = len(cells) + p
    groups = len(cells) + len(patches)
    moment = pixel_moments(height, width).reshape(-1, 3)
    light = np.stack([np.bincount(cell, radiance[:, c] * solid_angle, groups) for c in range(3)], axis=1)
    vector = np.stack([np.stack([np.bincount(cell, radiance[:, c] * moment[:, a], groups) for a in range(3)], axis=1)
                       for c in range(3)], axis=1)
    return light, vector, np.bincount(cell, solid_angle, groups), len(patches)


def _bright_patches(sky: Sky, radiance, solid_angle, cell_solid_angle) -> list[np.ndarray]:
    """Pixel indices of each bright patch of an environment (see the module), brightest first."""
    from scipy import ndimage

    height, width = sky.image.shape[:2]
    y = radiance @ LUMINANCE
    power = y * solid_angle
    total = power.sum()
    if total <= 0:
        return []
    bright = (y > BRIGHT_FACTOR * total / (4 * math.pi)).reshape(height, width)
    if not bright.any():
        return []
    labels, count = ndimage.label(bright, structure=np.ones((3, 3), dtype=bool))
    # The image wraps around in azimuth: a patch across the seam is one patch.
    for a, b in zip(labels[:, 0], labels[:, -1]):
        if a and b and a != b:
            labels[labels == b] = a
    labels = labels.reshape(-1)
    ids = np.unique(labels[labels > 0])
    found = []
    for label in ids:
        pixels = np.flatnonzero(labels == label)
        share = power[pixels].sum() / total
        if share >= MIN_PATCH_SHARE and solid_angle[pixels].sum() <= cell_solid_angle:
            found.append((share, pixels))
    found.sort(key=lambda item: -item[0])
    return [pixels for _, pixels in found[:MAX_BRIGHT_PATCHES]]
