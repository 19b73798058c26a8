"""How well 8-bit PNG encodings of a lightmap keep its light, measured on the bundled assets.

    python tools/lightmap_encodings.py [--resolution 256] [--light-resolution 256] [--json out.json]

Bakes every bundled asset and encodes its lightmap in each candidate a glTF image can carry,
decodes it again and prints, per asset and encoding, the relative RMSE and the largest relative
error over the lit texels (covered texels brighter than 1% of the median; baker.lightmap_png),
and the share of lit texels off by more than 1%. The "max in intensity" encodings store
E / max(E) and put max(E) in MOZ_lightmap's `intensity`. "RGBE8 -> half" is RGBE8 decoded into
the half-float texture the viewer draws with.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import baker  # noqa: E402
from baker.basecolor import linear_to_srgb  # noqa: E402
from baker.geometry import srgb_to_linear  # noqa: E402
from baker.lightmap_png import decode_rgbe, encode_rgbe, lit_texels, relative_error  # noqa: E402


def linear8(image):
    top = image.max() or 1.0
    return np.rint(np.clip(image / top, 0, 1) * 255) / 255 * top


def linear16(image):
    top = image.max() or 1.0
    return np.rint(np.clip(image / top, 0, 1) * 65535) / 65535 * top


def srgb8(image):
    top = image.max() or 1.0
    return srgb_to_linear(np.rint(linear_to_srgb(image / top) * 255) / 255) * top


def rgbm8(image):
    """RGBM: M = ceil(max channel / max * 255) / 255, RGB = round(c / (M max) * 255)."""
    top = image.max() or 1.0
    m = np.ceil(np.clip(image.max(axis=2, keepdims=True) / top, 1e-12, 1) * 255) / 255
    rgb = np.rint(np.clip(image / (m * top), 0, 1) * 255) / 255
    return rgb * m * top


def rgbe8(image):
    return decode_rgbe(encode_rgbe(image))


def rgbe8_half(image):
    """RGBE8 decoded, then stored as half float scaled by a power of two as the viewer does."""
    decoded = decode_rgbe(encode_rgbe(image))
    top = decoded.max()
    scale = 2.0 ** (14 - np.ceil(np.log2(top))) if top > 0 else 1.0
    return (decoded * scale).astype(np.float16).astype(np.float64) / scale


ENCODINGS = {
    "8-bit linear, max in intensity": linear8,
    "8-bit sRGB, max in intensity": srgb8,
    "RGBM8, max in intensity": rgbm8,
    "16-bit linear, max in intensity": linear16,
    "RGBE8": rgbe8,
    "RGBE8 -> half (viewer)": rgbe8_half,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--light-resolution", type=int, default=256)
    parser.add_argument("--json", type=Path, help="also write the table as JSON here")
    args = parser.parse_args()
    rows = []
    for asset in sorted((ROOT / "assets").glob("*.glb")):
        options = baker.BakeOptions(resolution=args.resolution, light_resolution=args.light_resolution)
        result = baker.bake(asset, options)
        image, covered = result.lightmap.astype(np.float32).astype(np.float64), result.texels.covered
        lit = lit_texels(image, covered)
        luminance = image @ np.array([0.2126, 0.7152, 0.0722])
        span = float(luminance[lit].max() / luminance[lit].min()) if lit.any() else 0.0
        for name, codec in ENCODINGS.items():
            error = relative_error(codec(image), image, covered)
            rows.append({"asset": asset.name, "encoding": name, "lit_texels": error["texels_compared"],
                         "range": span, **error})
    print("| asset | lit texels | max / min lit | encoding | rel. RMSE | max rel. | lit texels > 1% off |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['asset']} | {r['lit_texels']} | {r['range']:.3g} | {r['encoding']} | "
              f"{r['relative_rmse']:.4%} | {r['max_relative']:.3%} | {r['share_above_1pct']:.1%} |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
