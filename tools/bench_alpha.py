"""What see-through surfaces cost: one scene of cards over a ground, baked with the cards opaque,
alpha-masked (a checker: half of each card cut out) and blended (alpha 0.5), side by side in
one run. Prints a table of each stage's time and the rays cast, with the ratio to the opaque bake.

    python tools/bench_alpha.py [--cards 200] [--resolution 256] [--light-resolution 256] [--rounds 2]

Opaque cards are occluded by Embree's own occlusion query; masked and blended ones are left out
of it and crossed by rays traced again against them alone (baker/see_through.py), and the light
images gain layers behind the blended ones (light_gbuffer.py).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import baker  # noqa: E402
from baker.export import png_bytes  # noqa: E402
from baker.scene_builder import directional_light, merge, part, quad, write_scene  # noqa: E402

MODES = ("opaque", "mask", "blend")


def cards_scene(path: Path, cards: int, mode: str, seed: int = 0) -> Path:
    """A 20 x 20 m ground and `cards` 1 x 1 m cards standing on it at random places and turns."""
    rng = np.random.default_rng(seed)
    pieces = []
    for _ in range(cards):
        x, z = rng.uniform(-9, 9, 2)
        angle = rng.uniform(0, np.pi)
        u = np.array([np.cos(angle), 0.0, np.sin(angle)])
        pieces.append(quad((x, rng.uniform(0, 1), z), u, (0, 1, 0)))
    positions, triangles, normals = merge(pieces)
    uv = np.tile(np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32), (cards, 1))
    checker = (np.add.outer(np.arange(8), np.arange(8)) % 2 == 0)
    image = np.zeros((8, 8, 4), np.uint8)
    image[..., :3] = 180
    image[..., 3] = np.where(checker, 255, 0)
    material = {"doubleSided": True, "pbrMetallicRoughness": {
        "metallicFactor": 0.0, "baseColorFactor": [1, 1, 1, 0.5 if mode == "blend" else 1.0],
        "baseColorTexture": {"image": "checker", "sampler": {"magFilter": 9728, "minFilter": 9728}}}}
    if mode != "opaque":
        material["alphaMode"] = "MASK" if mode == "mask" else "BLEND"
    parts = [part("ground", quad((-10, 0, 10), (20, 0, 0), (0, 0, -20)), (0.7, 0.7, 0.7)),
             part("cards", (positions, triangles, normals), material=material, attributes={"TEXCOORD_0": uv})]
    sun = directional_light((-0.4, -0.7, -0.3), intensity=3.0, name="sun")
    return write_scene(path, parts, [sun], images={"checker": png_bytes(image)})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cards", type=int, default=200)
    parser.add_argument("--resolution", type=int, default=256)
    parser.add_argument("--light-resolution", type=int, default=256)
    parser.add_argument("--rounds", type=int, default=2, help="each mode baked this many times in turn; best kept")
    args = parser.parse_args()
    options = baker.BakeOptions(resolution=args.resolution, light_resolution=args.light_resolution,
                                indirect_visibility="embree")
    warnings.simplefilter("ignore")  # the cards' double-sided backs: the same in every mode
    with tempfile.TemporaryDirectory() as folder:
        assets = {mode: cards_scene(Path(folder) / f"{mode}.glb", args.cards, mode) for mode in MODES}
        for mode in MODES:  # compile the kernels
            baker.bake(assets[mode], baker.BakeOptions(resolution=128, light_resolution=32))
        best: dict[str, dict] = {}
        for _ in range(args.rounds):
            for mode in MODES:
                began = time.perf_counter()
                result = baker.bake(assets[mode], options)
                seconds = time.perf_counter() - began
                row = dict(result.report["timings_s"], total=seconds,
                           direct_rays=result.report["direct_light"]["rays"],
                           indirect_rays=result.report["second_bounce"].get("visibility", {}).get("rays", 0),
                           views=len(result.light_gbuffers.views))
                if mode not in best or seconds < best[mode]["total"]:
                    best[mode] = row
    print(f"{args.cards} cards, lightmap {args.resolution}², light images {args.light_resolution}², "
          f"best of {args.rounds}")
    print("| cards | light images (views) | direct (rays) | second bounce (rays) | whole bake | x opaque |")
    print("|---|---|---|---|---|---|")
    for mode in MODES:
        row = best[mode]
        ratio = row["total"] / best["opaque"]["total"]
        print(f"| {mode} | {row['light_gbuffers']:.2f} s ({row['views']}) | {row['direct']:.2f} s "
              f"({row['direct_rays']:.3g}) | {row['indirect']:.2f} s ({row['indirect_rays']:.3g}) | "
              f"{row['total']:.2f} s | {ratio:.2f} |")


if __name__ == "__main__":
    main()
