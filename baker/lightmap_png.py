"""The lightmap as an image a glTF can embed: RGBE8, a shared exponent in an RGBA PNG.

glTF images are PNG or JPEG, 8 bits a channel as browsers load them, while a lightmap spans
1e4 and more between the texels beside a light and dim indirect light. A shared exponent keeps
the same relative precision over any range (the tool `tools/lightmap_encodings.py` measures
it beside 8-bit linear, 8-bit sRGB and RGBM with the maximum in `intensity`):

    encode  m = max(r, g, b) = f * 2^e with f in [0.5, 1)   (frexp)
            R, G, B = round(c * 2^(8 - e)),  A = e + 128     (R, G, B, A in 0..255)
            if the largest rounds to 256, e + 1 is used instead; m < 2^-128 is stored as 0
    decode  (r, g, b) = (R, G, B) * 2^(A - 136) where A > 0, else 0

The largest channel keeps 8 significant bits (mantissa 128..255): its rounding error is at most
1/256 of its value, 0.1-0.2% RMS. Encoded texels must not be filtered: decode first, then
filter the linear values bilinearly (the viewer decodes on the CPU into a half-float texture).
"""

from __future__ import annotations

from io import BytesIO

import numpy as np

from .errors import ExportError

ENCODING = "RGBE8"
DECODE = ("RGBE8 in an RGBA PNG (no colour space: the bytes as they are): linear (r, g, b) = "
          "(R, G, B) * 2^(A - 136) where A > 0, else 0; R, G, B, A are the 8-bit channel values "
          "(0..255); decode each texel, then filter the decoded values (bilinear, clamp to edge), "
          "never the encoded bytes; multiply by the material's MOZ_lightmap intensity")
# The same, short enough to repeat in every material's MOZ_lightmap.
DECODE_SHORT = ("(r, g, b) = (R, G, B) * 2^(A - 136) where A > 0, else 0, from the PNG's 8-bit values; "
                "filter after decoding")
_EXPONENT_BIAS = 128
_SMALLEST = 2.0 ** -128  # below this a texel is stored as black (A = 0)
_LARGEST = 2.0 ** 126  # A = 255 holds up to 2^127

# Texels dimmer than this share of the median lit texel are not held to the figure.
LIT_SHARE_OF_MEDIAN = 0.01


# Rows encoded, decoded and compared at once: the float64 temporaries of a whole 4096² lightmap
# would be gigabytes.
_BAND_ROWS = 256


def _bands(height: int) -> list[slice]:
    return [slice(first, first + _BAND_ROWS) for first in range(0, height, _BAND_ROWS)]


def encode_rgbe(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) non-negative linear values to (H, W, 4) uint8 RGBE (the formula above)."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an (H, W, 3) image, got {image.shape}")
    if not np.all(np.isfinite(image)) or float(image.min(initial=0.0)) < 0:
        raise ExportError("the lightmap holds negative or non-finite values; RGBE cannot encode them")
    largest = float(image.max(initial=0.0))  # a Python float: 2^126 is beyond a half float's range
    if largest >= _LARGEST:
        raise ExportError(f"a lightmap value of {largest:.3g} is beyond RGBE8's range (2^126)")
    out = np.empty(image.shape[:2] + (4,), dtype=np.uint8)
    for rows in _bands(image.shape[0]):
        out[rows] = _encoded(image[rows].astype(np.float64))
    return out


def _encoded(image: np.ndarray) -> np.ndarray:
    largest = image.max(axis=2)
    _, exponent = np.frexp(largest)
    mantissa = np.rint(image * np.ldexp(1.0, 8 - exponent)[..., None])
    carry = mantissa.max(axis=2) >= 256  # rounded up to the next power of two
    exponent = exponent + carry
    mantissa = np.where(carry[..., None], np.rint(image * np.ldexp(1.0, 8 - exponent)[..., None]), mantissa)
    black = largest < _SMALLEST
    out = np.empty(image.shape[:2] + (4,), dtype=np.uint8)
    out[..., :3] = np.where(black[..., None], 0, np.clip(mantissa, 0, 255)).astype(np.uint8)
    out[..., 3] = np.where(black, 0, exponent + _EXPONENT_BIAS).astype(np.uint8)
    return out


def decode_rgbe(pixels: np.ndarray) -> np.ndarray:
    """(H, W, 4) uint8 RGBE to (H, W, 3) float64 linear values."""
    pixels = np.asarray(pixels)
    exponent = pixels[..., 3].astype(np.int64)
    scale = np.where(exponent > 0, np.ldexp(1.0, exponent - _EXPONENT_BIAS - 8), 0.0)
    return pixels[..., :3].astype(np.float64) * scale[..., None]


def rgbe_png_bytes(image: np.ndarray) -> bytes:
    """The lightmap (H, W, 3) as RGBE8 PNG bytes (no gamma or colour chunks)."""
    from .export import png_bytes

    return png_bytes(encode_rgbe(image))


def read_png_rgba(blob: bytes) -> np.ndarray:
    """(H, W, 4) uint8 pixels of PNG bytes, as stored."""
    from PIL import Image

    image = Image.open(BytesIO(blob))
    if image.mode != "RGBA":
        raise ExportError(f"expected an RGBA PNG, got mode {image.mode}")
    return np.asarray(image)


def lit_texels(reference: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """(H, W) bool: covered texels whose luminance is above LIT_SHARE_OF_MEDIAN of the median
    lit texel's (covered, luminance > 0), the texels an encoding is held to. (Of the median of
    all covered texels, where more than half are dark: the threshold would be 0.)"""
    luminance = reference[..., :3] @ np.array([0.2126, 0.7152, 0.0722])
    values = luminance[covered & (luminance > 0)]
    if values.size == 0:
        return np.zeros(covered.shape, dtype=bool)
    return covered & (luminance > LIT_SHARE_OF_MEDIAN * float(np.median(values)))


def relative_error(decoded: np.ndarray, reference: np.ndarray, covered: np.ndarray, decode=None) -> dict:
    """How far `decoded` (H, W, 3) is from `reference` over the lit texels (`lit_texels`);
    with `decode`, `decoded` is what it decodes (RGBE's (H, W, 4) bytes: decode_rgbe), band by band.

    A texel's relative error is |decoded - reference| / |reference|, Euclidean over RGB.
    Returns the relative RMSE over the lit texels, the largest, and the share above 1%.
    """
    lit = lit_texels(reference, covered)
    compared = int(lit.sum())
    if compared == 0:
        return {"texels_compared": 0, "relative_rmse": 0.0, "max_relative": 0.0, "share_above_1pct": 0.0}
    squares, largest, above = 0.0, 0.0, 0
    for rows in _bands(lit.shape[0]):
        band = decoded[rows] if decode is None else decode(decoded[rows])
        ref = reference[rows][..., :3][lit[rows]].astype(np.float64)
        got = band[..., :3][lit[rows]].astype(np.float64)
        error = np.linalg.norm(got - ref, axis=1) / np.linalg.norm(ref, axis=1)
        squares += float(np.sum(error**2))
        largest = max(largest, float(error.max(initial=0.0)))
        above += int((error > 0.01).sum())
    return {
        "texels_compared": compared,
        "relative_rmse": float(np.sqrt(squares / compared)),
        "max_relative": largest,
        "share_above_1pct": above / compared,
    }
