"""Render a baked asset from a camera, lit only by its lightmap, to look at a bake.

    python tools/render_view.py asset.glb lightmap.exr view.png --eye 0.5 0.5 2.2 --target 0.5 0.5 0

Each pixel shows the outgoing radiance albedo / pi * E of the surface it sees, E read from the
lightmap by a bilinear lookup at the surface's TEXCOORD_1, so seams and leaks show as they would
in an engine. Pass the baked .glb (the one beside the lightmap) so TEXCOORD_1 is the baked one.
The camera is tools/view.py's (vertical field of view --fov, square image, up +Y), and so are
the colours: radiance times --exposure (default: the bake's, extras.baker.exposure), clipped,
sRGB, so a screenshot of the viewer can be held against this render.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baker.basecolor import auto_exposure, tone_map_srgb8  # noqa: E402
from baker.export import png_bytes, read_exr  # noqa: E402
from baker.geometry import build_soup, no_opacity, surface_at  # noqa: E402
from baker.kernels.light_raster import PERSPECTIVE, bands_per_view, rasterize_views  # noqa: E402
from baker.options import BakeOptions  # noqa: E402
from baker.scene import load_scene  # noqa: E402
from baker.unwrap import unwrap  # noqa: E402


def _cut_out_only(soup) -> np.ndarray:
    """(T,) bool: triangles of MASK materials (BLEND and transmission are drawn as they are)."""
    flags = np.array([m.alpha_mode == "MASK" for m in soup.materials], dtype=bool)
    return flags[soup.material]


def render(asset, lightmap_path, eye, target, size=512, fov_degrees=60.0):
    """(size, size, 3) outgoing radiance of the surface each pixel sees, and (size, size) hit mask."""
    with tempfile.TemporaryDirectory() as folder:  # lights do not matter here, and a baked asset has none
        placeholder = Path(folder) / "lights.json"
        placeholder.write_text(json.dumps({"lights": [{"type": "directional", "direction": [0, -1, 0]}]}))
        scene = load_scene(asset, placeholder)
    atlas = unwrap(scene, BakeOptions())
    if atlas.source != "TEXCOORD_1":
        raise SystemExit(f"{asset}: has no usable TEXCOORD_1; pass the baked .glb")
    if len(atlas.page_list) > 1:
        raise SystemExit(f"{asset}: its lightmap has {len(atlas.page_list)} pages; render_view shows bakes of one")
    soup = build_soup(scene, atlas)
    lightmap, _ = read_exr(lightmap_path)
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    forward = (target - eye) / np.linalg.norm(target - eye)
    helper = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.99 else np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, helper)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    distance = np.full((1, size, size), np.inf)
    triangle = np.full((1, size, size), -1, dtype=np.int32)
    bary = np.zeros((1, size, size, 2))
    half = np.tan(np.radians(fov_degrees) / 2)
    # Cut-out texels are passed through, as a renderer's alpha test would.
    rasterize_views(soup.positions, np.array([PERSPECTIVE]), eye[None], right[None], up[None], forward[None],
                    np.array([half]), np.array([1e-6]), np.full((1, size, size), -np.inf),
                    soup.see_through & _cut_out_only(soup), soup.opacity or no_opacity(), distance, triangle, bary,
                    bands_per_view(1))
    hit = triangle[0] >= 0
    tri = triangle[0][hit]
    b = bary[0][hit]
    surface = surface_at(soup, tri, b)
    weights = np.stack([1 - b[:, 0] - b[:, 1], b[:, 0], b[:, 1]], axis=1)
    uv = np.einsum("nk,nkc->nc", weights, soup.lightmap_uv[tri])
    h, w = lightmap.shape[:2]
    x, y = uv[:, 0] * w - 0.5, uv[:, 1] * h - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    def tap(dx, dy):
        return lightmap[np.clip(y0 + dy, 0, h - 1), np.clip(x0 + dx, 0, w - 1), :3]
    irradiance = (tap(0, 0) * (1 - fx) * (1 - fy) + tap(1, 0) * fx * (1 - fy)
                  + tap(0, 1) * (1 - fx) * fy + tap(1, 1) * fx * fy)
    image = np.zeros((size, size, 3))
    image[hit] = surface.albedo / np.pi * irradiance
    return image, hit


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("asset", type=Path)
    parser.add_argument("lightmap", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--eye", type=float, nargs=3, required=True)
    parser.add_argument("--target", type=float, nargs=3, required=True)
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--fov", type=float, default=60.0, help="vertical field of view in degrees")
    parser.add_argument("--exposure", type=float, help="default: the bake's (extras.baker.exposure), "
                        "else the brightest hundredth of the image at white")
    args = parser.parse_args()
    image, hit = render(args.asset, args.lightmap, args.eye, args.target, args.size, args.fov)
    exposure = args.exposure or baked_exposure(args.asset) or auto_exposure(image[hit])
    args.out.write_bytes(png_bytes(tone_map_srgb8(image, exposure)))
    print(args.out)


def baked_exposure(asset) -> float | None:
    """The exposure a baked asset suggests (extras.baker.exposure), if it has one."""
    from baker.gltf_document import read_gltf

    extras = read_gltf(asset).gltf.get("extras", {})
    return extras.get("baker", {}).get("exposure") if isinstance(extras, dict) else None


if __name__ == "__main__":
    main()
