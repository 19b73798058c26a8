"""The sky: radiance L(ω) (W/m²/sr, linear RGB) arriving from every direction ω around the asset.

Three kinds (`--sky`):
- `uniform`: L the same from every direction (`--sky-radiance R G B`), the whole sphere;
- `gradient`: above the horizon L goes from the horizon colour to the zenith colour linearly in
  the sine of the elevation; below it, the ground colour (`--sky-zenith`, `--sky-horizon`,
  `--sky-ground`; a black ground, the default, leaves the lower hemisphere out of the bake);
- an environment image (`.hdr` or `.exr`, read with OpenImageIO), equirectangular (2:1):
  row 0 is the zenith, the last row the nadir; the centre column looks along +X and the column
  a quarter of the width right of it along +Z (three.js's and Blender's convention). Its
  pixel values are radiance as they are.

glTF's up is +Y. `--sky-rotation DEG` turns the sky about +Y, right-handed: at 90 what the
image shows at +X arrives from -Z.

A cell of directions (a rectangle in z = cos θ and φ, lights/sky_views.py) gets the light
the sky sends through it, `Sky.cell_light`: in closed form for uniform and gradient skies; for
an environment, summed over the image's pixels, a radiance constant over each pixel, each
pixel in the cell of its centre. A pixel of row i and column k of an H x W image spans polar
angles (from +Y) θ in [π i / H, π (i + 1) / H] and azimuths φ = atan2(z, x) in
[2π (k / W - 1/2), 2π ((k + 1) / W - 1/2)]; its solid angle Δφ (cos θ0 - cos θ1) and its
moment ∫ ω dω are exact (`pixel_moments`), so what the views carry adds up to the image's
light to rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..basecolor import LUMINANCE  # Rec. 709 / sRGB primaries
from ..errors import SceneError

SKY_KINDS = ("uniform", "gradient")
ENVIRONMENT_SUFFIXES = (".hdr", ".exr")
MAX_ROWS = 1024  # an environment with more rows is averaged down (by solid angle) to this many


@dataclass(frozen=True)
class Sky:
    """A sky's radiance (see the module): a formula (uniform, gradient) or an image."""

    kind: str  # "uniform" | "gradient" | "environment"
    rotation: float  # degrees about +Y: world direction = world_from_sky @ sky direction
    analytic: tuple = ()  # uniform: (L,); gradient: (zenith, horizon, ground); each (3,) float64 W/m²/sr
    image: np.ndarray | None = None  # environment: (H, W, 3) float64 radiance W/m²/sr, row 0 the zenith, W = 2H
    description: dict = field(default_factory=dict)  # for the report

    @property
    def world_from_sky(self) -> np.ndarray:
        """(3, 3) the rotation by `rotation` degrees about +Y, right-handed."""
        a = math.radians(self.rotation)
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])

    @property
    def ground_is_black(self) -> bool:
        """No light from below the horizon at all (a gradient whose ground colour is black)."""
        return self.kind == "gradient" and not np.any(self.analytic[2] > 0)

    def radiance(self, direction: np.ndarray) -> np.ndarray:
        """(n, 3) float64 radiance arriving from the unit world directions (n, 3) (pointing
        away from the scene, towards the sky): the formula, or the image's pixel."""
        direction = np.asarray(direction, dtype=np.float64).reshape(-1, 3)
        if self.kind == "uniform":
            return np.broadcast_to(self.analytic[0], direction.shape).copy()
        if self.kind == "gradient":
            zenith, horizon, ground = self.analytic
            y = direction[:, 1:2]
            return np.where(y >= 0, horizon + (zenith - horizon) * np.clip(y, 0.0, 1.0), ground)
        local = direction @ self.world_from_sky  # rows times R: R^T d, the sky's frame
        height, width = self.image.shape[:2]
        theta = np.arccos(np.clip(local[:, 1], -1.0, 1.0))
        phi = np.arctan2(local[:, 2], local[:, 0])
        row = np.minimum((theta / math.pi * height).astype(np.int64), height - 1)
        col = np.floor((phi / (2 * math.pi) + 0.5) * width).astype(np.int64) % width
        return self.image[row, col]

    def light_through(self, z_low, z_high, phi_low, phi_width):
        """Uniform and gradient skies, in closed form, through rectangles z = cos θ in
        [z_low, z_high] (all on one side of the horizon), φ in [phi_low, phi_low + phi_width]
        of the sky's frame (arrays (C,)): (∫ L dω (C, 3), ∫ L ω dω (C, 3 channels, 3 axes),
        solid angle (C,)). With dω = dz dφ and ω = (r cos φ, z, r sin φ), r = sqrt(1 - z²):
        ∫ r dz = [(z r + asin z) / 2], ∫ z r dz = [-r³ / 3]."""
        z0, z1 = np.asarray(z_low, dtype=np.float64), np.asarray(z_high, dtype=np.float64)
        p0 = np.asarray(phi_low, dtype=np.float64)
        width = np.asarray(phi_width, dtype=np.float64)
        p1 = p0 + width

        def r_integral(z):
            return 0.5 * (z * np.sqrt(np.maximum(1 - z * z, 0.0)) + np.arcsin(np.clip(z, -1.0, 1.0)))

        def zr_integral(z):
            return -np.maximum(1 - z * z, 0.0) ** 1.5 / 3

        cos_part, sin_part = np.sin(p1) - np.sin(p0), np.cos(p0) - np.cos(p1)
        # Radiance a + b z over the rectangle (uniform: b = 0; gradient: above the horizon
        # a = horizon, b = zenith - horizon, below a = ground, b = 0).
        if self.kind == "uniform":
            a = np.broadcast_to(self.analytic[0], (len(z0), 3))
            b = np.zeros_like(a)
        else:
            zenith, horizon, ground = self.analytic
            upper = (z0 + z1)[:, None] >= 0
            a = np.where(upper, horizon, ground)
            b = np.where(upper, zenith - horizon, 0.0)
        dz, dz2, dz3 = z1 - z0, (z1**2 - z0**2) / 2, (z1**3 - z0**3) / 3
        r1, zr1 = r_integral(z1) - r_integral(z0), zr_integral(z1) - zr_integral(z0)
        light = width[:, None] * (a * dz[:, None] + b * dz2[:, None])
        radial = a * r1[:, None] + b * zr1[:, None]  # ∫ L r dz, (C, 3)
        vertical = width[:, None] * (a * dz2[:, None] + b * dz3[:, None])  # ∫∫ L z dz dφ
        vector = np.stack([radial * cos_part[:, None], vertical, radial * sin_part[:, None]], axis=2)
        return light, vector, width * dz

    def total(self) -> np.ndarray:
        """(3,) ∫ L dω over the sphere, W/m²."""
        if self.image is not None:
            solid_angle = row_solid_angles(*self.image.shape[:2])
            return np.einsum("hwc,h->c", self.image, solid_angle)
        light, _, _ = self.light_through([0.0, -1.0], [1.0, 0.0], [-math.pi, -math.pi], [2 * math.pi] * 2)
        return light.sum(axis=0)


def row_edges(height: int) -> np.ndarray:
    """(H + 1,) polar angles of the rows' edges, from the zenith (0) to the nadir (pi)."""
    return np.linspace(0.0, math.pi, height + 1)


def row_solid_angles(height: int, width: int) -> np.ndarray:
    """(H,) the solid angle of one pixel of each row, sr."""
    cos = np.cos(row_edges(height))
    return (cos[:-1] - cos[1:]) * (2 * math.pi / width)


def pixel_moments(height: int, width: int) -> np.ndarray:
    """(H, W, 3) float64 ∫ ω dω over each pixel, in the sky's frame (exact):
    x = S (sin φ1 - sin φ0), y = Δφ (sin² θ1 - sin² θ0) / 2, z = S (cos φ0 - cos φ1),
    S = ∫ sin² θ dθ = [θ / 2 - sin 2θ / 4] over the row."""
    theta = row_edges(height)
    phi = 2 * math.pi * (np.arange(width + 1) / width - 0.5)
    s = (theta[1:] / 2 - np.sin(2 * theta[1:]) / 4) - (theta[:-1] / 2 - np.sin(2 * theta[:-1]) / 4)
    out = np.empty((height, width, 3))
    out[..., 0] = s[:, None] * (np.sin(phi[1:]) - np.sin(phi[:-1]))[None, :]
    out[..., 1] = ((np.sin(theta[1:]) ** 2 - np.sin(theta[:-1]) ** 2) / 2 * (2 * math.pi / width))[:, None]
    out[..., 2] = s[:, None] * (np.cos(phi[:-1]) - np.cos(phi[1:]))[None, :]
    return out


def pixel_directions(height: int, width: int) -> np.ndarray:
    """(H, W, 3) unit direction of each pixel's centre, in the sky's frame."""
    theta = (np.arange(height) + 0.5) * math.pi / height
    phi = 2 * math.pi * ((np.arange(width) + 0.5) / width - 0.5)
    st = np.sin(theta)[:, None]
    return np.stack([st * np.cos(phi)[None, :], np.broadcast_to(np.cos(theta)[:, None], (height, width)),
                     st * np.sin(phi)[None, :]], axis=-1)


def sky_from_options(options) -> Sky | None:
    """The sky `options.sky` names (with its radiance, colours and rotation), or None."""
    spec = options.sky
    if spec is None:
        return None
    if spec == "uniform":
        return uniform_sky(options.sky_radiance, options.sky_rotation)
    if spec == "gradient":
        return gradient_sky(options.sky_zenith, options.sky_horizon, options.sky_ground, options.sky_rotation)
    return environment_sky(spec, options.sky_rotation)


def uniform_sky(radiance, rotation: float = 0.0) -> Sky:
    radiance = np.asarray(radiance, dtype=np.float64)
    return Sky("uniform", float(rotation), (radiance,),
               description={"kind": "uniform", "radiance": radiance.tolist(), "rotation_deg": float(rotation)})


def gradient_sky(zenith, horizon, ground, rotation: float = 0.0) -> Sky:
    zenith, horizon, ground = (np.asarray(c, dtype=np.float64) for c in (zenith, horizon, ground))
    return Sky("gradient", float(rotation), (zenith, horizon, ground),
               description={"kind": "gradient", "zenith": zenith.tolist(), "horizon": horizon.tolist(),
                            "ground": ground.tolist(), "rotation_deg": float(rotation)})


def environment_sky(path: str | Path, rotation: float = 0.0) -> Sky:
    """An equirectangular environment image; larger than MAX_ROWS rows, averaged down."""
    path = Path(path)
    where = f"--sky {path}"
    if path.suffix.lower() not in ENVIRONMENT_SUFFIXES:
        raise SceneError(f"{where}: an environment must be an .hdr or .exr image")
    if not path.is_file():
        raise SceneError(f"{where}: no such file")
    from ..errors import ExportError
    from ..export import read_exr

    try:
        pixels, _ = read_exr(path)
    except ExportError as error:
        raise SceneError(f"--sky {' '.join(str(error).split())}") from None
    if pixels is None or pixels.ndim != 3:
        raise SceneError(f"{where}: cannot read the image's pixels")
    pixels = np.asarray(pixels, dtype=np.float64)
    height, width = pixels.shape[:2]
    if width != 2 * height or height < 2:
        raise SceneError(f"{where}: an equirectangular environment is twice as wide as high, got {width}x{height}")
    channels = pixels.shape[2]
    rgb = np.repeat(pixels[..., :1], 3, axis=2) if channels < 3 else pixels[..., :3]
    if not np.all(np.isfinite(rgb)):
        raise SceneError(f"{where}: the image holds NaN or Inf")
    negative = int((rgb < 0).any(axis=2).sum())
    rgb = np.maximum(rgb, 0.0)
    while rgb.shape[0] > MAX_ROWS and rgb.shape[0] % 2 == 0:
        rgb = _halved(rgb)
    description = {"kind": "environment", "path": str(path), "rotation_deg": float(rotation),
                   "image": [width, height], "integrated_at": [rgb.shape[1], rgb.shape[0]]}
    if negative:
        description["negative_pixels_taken_as_zero"] = negative
    return Sky("environment", float(rotation), image=rgb, description=description)


def _halved(image: np.ndarray) -> np.ndarray:
    """The image at half its rows and columns, each pixel the solid-angle-weighted mean of the
    four it covers (so the light it holds is unchanged)."""
    height, width = image.shape[:2]
    weight = row_solid_angles(height, width)[:, None, None]
    weighted = (image * weight).reshape(height // 2, 2, width // 2, 2, 3).sum(axis=(1, 3))
    return weighted / row_solid_angles(height // 2, width // 2)[:, None, None]


def luminance(rgb: np.ndarray) -> np.ndarray:
    return np.asarray(rgb) @ LUMINANCE
