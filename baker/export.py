"""Stage 8, write: the lightmap as HDR EXR (OpenImageIO), PNGs (preview, masks), the JSON report.

Every file is written beside its target under a temporary name and renamed into place, so a
failed bake never leaves a half-written output.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .atomic import atomic_path, atomic_write_bytes
from .basecolor import LUMINANCE, linear_to_srgb
from .errors import ExportError

HALF_MAX = 65504.0
HALF_NORMAL_MIN = 6.104e-5  # below this half floats are subnormal and lose relative precision
# Half float is kept while at most this share of the lit texels would fall below its normal range.
MAX_SUBNORMAL_SHARE = 0.01

EXR_ATTRIBUTES = {
    "baker:quantity": "irradiance E",
    "baker:units": "W/m^2 (lux where light intensities are photometric: candela, lux)",
    "baker:encoding": "linear RGB, not multiplied by albedo; outgoing radiance = albedo / pi * E",
    "baker:uv": "glTF TEXCOORD_1; uv (0,0) is the left edge of the top row, v grows downwards",
}
# The header attribute that says what the lightmap holds (--lightmap-content).
EXR_CONTENT = "baker:content"


def choose_exr_format(image: np.ndarray, covered: np.ndarray, prefer_half: bool) -> tuple[str, str]:
    """("half" | "float", why): half unless its range would overflow baked values to Inf, or
    leave many of them with a few bits of precision (or none)."""
    if not prefer_half:
        return "float", "--float was given"
    values = image[covered]
    if values.size and values.max() > HALF_MAX:
        return "float", f"the largest value {values.max():.3g} overflows half float (max {HALF_MAX})"
    positive = values[values > 0]
    share = float((positive < HALF_NORMAL_MIN).mean()) if positive.size else 0.0
    if share > MAX_SUBNORMAL_SHARE:
        return "float", (f"{share:.0%} of the lit values are below half float's normal range "
                         f"({HALF_NORMAL_MIN:.3g}) and would lose precision")
    return "half", "default"


def write_exr(path: str | Path, image: np.ndarray, pixel_format: str, attributes: dict) -> None:
    """Write an (H, W, 3) linear image to an OpenEXR file (zip compression), atomically."""
    import OpenImageIO as oiio

    path = Path(path)
    if not np.all(np.isfinite(image)):
        raise ExportError(f"{path}: refusing to write NaN or Inf")
    height, width, channels = image.shape
    with atomic_path(path) as tmp:
        spec = oiio.ImageSpec(width, height, channels, pixel_format)
        spec.attribute("compression", "zip")
        for key, value in attributes.items():
            spec.attribute(key, value if isinstance(value, (int, float)) else str(value))
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), spec):
            raise ExportError(f"{path}: cannot write EXR ({oiio.geterror() or 'no EXR writer'})")
        ok = out.write_image(np.ascontiguousarray(image, dtype=np.float32))
        out.close()
        if not ok:
            raise ExportError(f"{path}: writing the EXR failed ({oiio.geterror()})")


def read_exr(path: str | Path) -> tuple[np.ndarray, dict]:
    """(H, W, C) float32 pixels of an image file and its header attributes."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise ExportError(f"{path}: cannot read ({oiio.geterror()})")
    try:
        spec = inp.spec()
        pixels = inp.read_image("float")
        header = {a.name: a.value for a in spec.extra_attribs}
        header["format"] = str(spec.format)
    finally:
        inp.close()
    return np.asarray(pixels), header


def write_preview_png(path: str | Path, image: np.ndarray, covered: np.ndarray) -> float:
    """A tone-mapped sRGB PNG for people: exposure puts the 99th percentile of covered texels
    at white, then Reinhard. Returns the exposure used."""
    luminance = image[covered] @ LUMINANCE if covered.any() else np.zeros(1)
    white = float(np.percentile(luminance, 99)) if luminance.size else 0.0
    exposure = 1.0 / white if white > 0 else 1.0
    mapped = image * exposure
    mapped = mapped / (1.0 + mapped) * 2.0  # Reinhard, rescaled so exposure 1 maps to 1
    atomic_write_bytes(path, png_bytes(np.rint(linear_to_srgb(mapped) * 255).astype(np.uint8)))
    return exposure


def write_mask_png(path: str | Path, mask: np.ndarray) -> None:
    """An (H, W) bool mask as a black-and-white PNG."""
    atomic_write_bytes(path, png_bytes(np.where(mask, 255, 0).astype(np.uint8)))


def png_bytes(pixels: np.ndarray) -> bytes:
    """(H, W), (H, W, 3) or (H, W, 4) uint8 pixels as PNG bytes, as they are (no colour chunks)."""
    from io import BytesIO

    from PIL import Image

    buffer = BytesIO()
    Image.fromarray(np.ascontiguousarray(pixels)).save(buffer, format="PNG", compress_level=9)
    return buffer.getvalue()


def write_report(path: str | Path, report: dict) -> None:
    atomic_write_bytes(path, (json.dumps(_plain(report), indent=2, sort_keys=False) + "\n").encode())


def _plain(value):
    """JSON-ready copy: numpy scalars and arrays to Python, non-finite floats to strings."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return str(value)
    if isinstance(value, Path):
        return str(value)
    return value
