"""Write the bundled sample scenes into assets/ (they are committed; rerun after changing them).

    python tools/make_assets.py [--out assets]

- cube_lights.glb  the report's first scene: a cube on a ground plane, six coloured point lights
- spot_room.glb    the report's second scene: a closed room where one narrow spot light lights a
                   small circle of the floor and everything else is lit only indirectly
- doghouse.glb     the report's third scene: a doghouse with green interior walls, lit from
                   outside by the sun through its door
- cornell_box.glb  a Cornell box (red left, green right wall, two blocks) with one point light
                   under the ceiling
- two_rooms.glb    two rooms side by side sharing a solid 0.2 m wall, a light in one only: where
                   the second bounce needs visibility
Units are metres; intensities candela (point, spot) and lux (sun).

In assets/features/, one small asset for each material feature and lightmap layout baker reads
(tests/test_materials.py and tests/test_layouts.py bake them):
- texture_transform.glb   quantized integer UVs read through KHR_texture_transform (scale,
                          rotation, offset, texCoord override) into a four-colour texture
- vertex_colors.glb       four quads whose COLOR_0 (float and normalized, RGB and RGBA) multiplies
                          their baseColor
- cutout_card.glb         an alpha-masked (MASK) checker card over a floor under a high sun
- half_transparent.glb    two panels over a floor that let half the light through: one BLEND at
                          alpha 0.5, one KHR_materials_transmission 0.5
- double_sided_card.glb   a double-sided card lit from behind, beside a wall it reflects onto
- per_mesh_uv.glb         three meshes whose TEXCOORD_1 each fill the unit square (one lightmap per
                          mesh, as Bevy ships them)
- level_pages.glb         a row of rooms that needs more than one atlas page at 16 texels per metre
                          in a lightmap of at most 128 texels a side
- emissive_room.glb       a closed room with no punctual light, lit by a screen (an emissive
                          texture, KHR_materials_emissive_strength) and a neon strip (a coloured
                          emissiveFactor, strength 40) under the ceiling, a crate between them
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baker.export import png_bytes  # noqa: E402
from baker.scene_builder import (  # noqa: E402
    box,
    directional_light,
    merge,
    part,
    point_light,
    quad,
    spot_light,
    write_scene,
)

WHITE = (0.73, 0.73, 0.73)
RED = (0.63, 0.065, 0.05)
GREEN = (0.14, 0.45, 0.091)


def cube_lights(path: Path) -> Path:
    parts = [
        part("ground", quad((-6, 0, 6), (12, 0, 0), (0, 0, -12)), WHITE),
        part("cube", box((-1, 0, -1), (1, 2, 1)), (0.6, 0.6, 0.8)),
    ]
    colours = [(1, 0.2, 0.2), (0.2, 1, 0.2), (0.2, 0.2, 1), (1, 1, 0.2), (0.2, 1, 1), (1, 0.2, 1)]
    lights = []
    for i, colour in enumerate(colours):
        angle = 2 * math.pi * i / len(colours)
        lights.append(point_light((4 * math.cos(angle), 3.0, 4 * math.sin(angle)), colour, 20.0, name=f"lamp{i}"))
    return write_scene(path, parts, lights)


def spot_room(path: Path) -> Path:
    parts = [
        part("room", box((-4, 0, -4), (4, 4, 4), inward=True), WHITE),
        part("blue_box", box((1.2, 0, -0.6), (2.4, 1.2, 0.6)), (0.1, 0.2, 0.8)),
    ]
    lights = [spot_light((0, 3.9, 0), (0, -1, 0), math.radians(7), math.radians(10), intensity=400.0, name="spot")]
    return write_scene(path, parts, lights)


def doghouse(path: Path) -> Path:
    w, h, d, t = 1.0, 1.6, 1.2, 0.06  # half width, height, half depth, wall thickness
    dw, dh = 0.4, 1.0  # half width and height of the door in the front (+z) wall
    brown, green = (0.6, 0.35, 0.2), (0.1, 0.7, 0.1)
    outer = [
        quad((-w, 0, -d), (0, 0, 2 * d), (0, h, 0)),  # left (-x), facing -x
        quad((w, 0, -d), (0, h, 0), (0, 0, 2 * d)),  # right (+x), facing +x
        quad((-w, 0, -d), (0, h, 0), (2 * w, 0, 0)),  # back (-z), facing -z
        quad((-w, h, -d), (0, 0, 2 * d), (2 * w, 0, 0)),  # roof, facing +y
        quad((-w, 0, d), (w - dw, 0, 0), (0, h, 0)),  # front left of the door
        quad((dw, 0, d), (w - dw, 0, 0), (0, h, 0)),  # front right of the door
        quad((-dw, dh, d), (2 * dw, 0, 0), (0, h - dh, 0)),  # above the door
    ]
    i_w, i_d, i_h = w - t, d - t, h - t
    inner = [
        quad((-i_w, 0, -i_d), (0, i_h, 0), (0, 0, 2 * i_d)),  # left, facing +x
        quad((i_w, 0, -i_d), (0, 0, 2 * i_d), (0, i_h, 0)),  # right, facing -x
        quad((-i_w, 0, -i_d), (2 * i_w, 0, 0), (0, i_h, 0)),  # back, facing +z
        quad((-i_w, i_h, -i_d), (2 * i_w, 0, 0), (0, 0, 2 * i_d)),  # ceiling, facing -y
        quad((-i_w, 0, i_d), (0, i_h, 0), (i_w - dw, 0, 0)),  # front inside, left of door
        quad((dw, 0, i_d), (0, i_h, 0), (i_w - dw, 0, 0)),  # front inside, right of door
        quad((-dw, dh, i_d), (0, i_h - dh, 0), (2 * dw, 0, 0)),  # front inside, above door
    ]
    reveals = [
        quad((-dw, 0, i_d), (0, dh, 0), (0, 0, t)),  # door jamb left, facing +x
        quad((dw, 0, i_d), (0, 0, t), (0, dh, 0)),  # door jamb right, facing -x
        quad((-dw, dh, i_d), (2 * dw, 0, 0), (0, 0, t)),  # lintel, facing -y
    ]
    parts = [
        part("ground", quad((-7, 0, 7), (14, 0, 0), (0, 0, -14)), WHITE),
        part("doghouse_outside", merge(outer + reveals), brown),
        part("doghouse_inside", merge(inner), green),
    ]
    # Low enough that the sun through the door reaches the green back and left walls inside.
    lights = [directional_light((-0.3, -0.35, -1.0), (1.0, 0.95, 0.85), 5.0, name="sun")]
    return write_scene(path, parts, lights)


def cornell_box(path: Path) -> Path:
    parts = [
        part("floor", quad((0, 0, 1), (1, 0, 0), (0, 0, -1)), WHITE),
        part("ceiling", quad((0, 1, 0), (1, 0, 0), (0, 0, 1)), WHITE),
        part("back", quad((0, 0, 0), (1, 0, 0), (0, 1, 0)), WHITE),
        part("left", quad((0, 0, 0), (0, 1, 0), (0, 0, 1)), RED),
        part("right", quad((1, 0, 0), (0, 0, 1), (0, 1, 0)), GREEN),
        # The blocks are placed by node rotation and translation, as an artist's scene would be.
        part("tall_block", box((-0.15, 0, -0.15), (0.15, 0.6, 0.15)), WHITE,
             translation=[0.33, 0, 0.35], rotation=_yaw(0.3)),
        part("short_block", box((-0.15, 0, -0.15), (0.15, 0.3, 0.15)), WHITE,
             translation=[0.68, 0, 0.65], rotation=_yaw(-0.3)),
    ]
    lights = [point_light((0.5, 0.95, 0.5), intensity=1.0, name="ceiling_lamp")]
    return write_scene(path, parts, lights)


def _yaw(angle: float) -> list[float]:
    return [0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)]


def two_rooms(path: Path) -> Path:
    """Rooms x in [0, 2] and [2.2, 4.2]; their inner walls at x = 2 and 2.2 are one solid wall."""
    rooms = [part("lit_room", box((0, 0, 0), (2, 2, 2), inward=True), WHITE),
             part("dark_room", box((2.2, 0, 0), (4.2, 2, 2), inward=True), WHITE)]
    return write_scene(path, rooms, [point_light((1, 1.5, 1), intensity=10.0, name="lamp")])


ASSETS = {
    "cube_lights.glb": cube_lights,
    "spot_room.glb": spot_room,
    "doghouse.glb": doghouse,
    "cornell_box.glb": cornell_box,
    "two_rooms.glb": two_rooms,
}

# The colours of texture_transform's four quadrants (sRGB 0 or 255: linear 0 or 1), by (row, column).
QUADRANT_COLOURS = {(0, 0): (255, 0, 0), (0, 1): (0, 255, 0), (1, 0): (0, 0, 255), (1, 1): (255, 255, 255)}
SUN_DOWN = (0.0, -1.0, 0.0)


def texture_transform(path: Path) -> Path:
    """A 2 x 2 m floor quad whose TEXCOORD_0 are uint16 integers (KHR_mesh_quantization),
    uv = 1000 x (x, z), read by a baseColorTexture that names TEXCOORD_1 (all zeros) but whose
    KHR_texture_transform overrides it with TEXCOORD_0, scales by 1 / 2000, turns by 90 degrees
    and offsets by (0, 1): uv' = (z / 2, 1 - x / 2), so each square metre of the floor shows one
    quadrant of the texture (see QUADRANT_COLOURS; test_materials.py checks which)."""
    image = np.zeros((16, 16, 3), dtype=np.uint8)
    for (row, col), colour in QUADRANT_COLOURS.items():
        image[row * 8:(row + 1) * 8, col * 8:(col + 1) * 8] = colour
    positions, triangles, normals = quad((0, 0, 2), (2, 0, 0), (0, 0, -2))
    uv = np.round(positions[:, [0, 2]] * 1000).astype(np.uint16)
    material = {"pbrMetallicRoughness": {"metallicFactor": 0.0, "baseColorTexture": {
        "image": "quadrants", "texCoord": 1, "sampler": {"wrapS": 33071, "wrapT": 33071},
        "extensions": {"KHR_texture_transform": {"texCoord": 0, "scale": [0.0005, 0.0005],
                                                 "rotation": math.pi / 2, "offset": [0.0, 1.0]}}}}}
    parts = [part("floor", (positions, triangles, normals), material=material,
                  attributes={"TEXCOORD_0": uv, "TEXCOORD_1": np.zeros((4, 2), np.float32)})]
    return write_scene(path, parts, [directional_light(SUN_DOWN, intensity=1.0, name="sun")],
                       images={"quadrants": png_bytes(image)},
                       extensions_used=("KHR_texture_transform", "KHR_mesh_quantization"))


# vertex_colors' quads, left to right: (COLOR_0 as stored, normalized, its linear RGB).
VERTEX_COLOURS = (
    (np.array([0.9, 0.5, 0.1], np.float32), False, (0.9, 0.5, 0.1)),
    (np.array([255, 51, 102, 128], np.uint8), True, (1.0, 0.2, 0.4)),
    (np.array([0, 32768, 65535], np.uint16), True, (0.0, 32768 / 65535, 1.0)),
    (np.array([0.25, 0.75, 0.5, 1.0], np.float32), False, (0.25, 0.75, 0.5)),
)
VERTEX_COLOUR_FACTOR = (0.8, 0.8, 0.8)


def vertex_colors(path: Path) -> Path:
    """Four 1 m floor quads side by side (x from 0 to 4) whose COLOR_0 is one colour per quad in
    the four encodings glTF allows (VERTEX_COLOURS), times baseColorFactor 0.8."""
    parts = []
    for i, (colour, normalized, _) in enumerate(VERTEX_COLOURS):
        positions, triangles, normals = quad((i, 0, 1), (1, 0, 0), (0, 0, -1))
        colours = np.repeat(colour[None], 4, axis=0)
        parts.append(part(f"quad{i}", (positions, triangles, normals), VERTEX_COLOUR_FACTOR,
                          attributes={"COLOR_0": (colours, normalized)}))
    return write_scene(path, parts, [directional_light(SUN_DOWN, intensity=1.0, name="sun")])


CUTOUT_CHECKER = 4  # cutout_card's alpha texture: 4 x 4 texels, alternately 255 and 0
CUTOUT_HEIGHT = 1.0


def cutout_card(path: Path) -> Path:
    """A 2 x 2 m floor (x, z in [0, 2]) and, 1 m above its middle, a 1 x 1 m card (x, z in
    [0.5, 1.5], uv = x - 0.5, z - 0.5) whose baseColorTexture alpha is a 4 x 4 checker, alphaMode
    MASK (cutoff 0.5): under a sun straight down its shadow is the checker's opaque squares."""
    checker = (np.add.outer(np.arange(CUTOUT_CHECKER), np.arange(CUTOUT_CHECKER)) % 2 == 0)
    image = np.zeros((CUTOUT_CHECKER, CUTOUT_CHECKER, 4), dtype=np.uint8)
    image[..., :3] = 200
    image[..., 3] = np.where(checker, 255, 0)
    positions, triangles, normals = quad((0.5, CUTOUT_HEIGHT, 1.5), (1, 0, 0), (0, 0, -1))
    card = {"alphaMode": "MASK", "alphaCutoff": 0.5, "pbrMetallicRoughness": {
        "metallicFactor": 0.0, "baseColorTexture": {"image": "checker", "sampler": {"wrapS": 33071, "wrapT": 33071}}}}
    parts = [part("floor", quad((0, 0, 2), (2, 0, 0), (0, 0, -2)), WHITE),
             part("card", (positions, triangles, normals), material=card,
                  attributes={"TEXCOORD_0": (positions[:, [0, 2]] - 0.5).astype(np.float32)})]
    return write_scene(path, parts, [directional_light(SUN_DOWN, intensity=1.0, name="sun")],
                       images={"checker": png_bytes(image)})


def half_transparent(path: Path) -> Path:
    """A 4 x 2 m floor (x in [0, 4], z in [0, 2]) and, 1 m above it, two 1 x 1 m panels: over
    x in [0.5, 1.5] a BLEND panel of alpha 0.5, over x in [2.5, 3.5] an opaque one with
    KHR_materials_transmission 0.5; a sun straight down."""
    blend = {"alphaMode": "BLEND", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.8, 0.5],
                                                            "metallicFactor": 0.0}}
    glass = {"pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.8, 1.0], "metallicFactor": 0.0},
             "extensions": {"KHR_materials_transmission": {"transmissionFactor": 0.5}}}
    parts = [part("floor", quad((0, 0, 2), (4, 0, 0), (0, 0, -2)), WHITE),
             part("blend_panel", quad((0.5, 1, 1.5), (1, 0, 0), (0, 0, -1)), material=blend),
             part("transmission_panel", quad((2.5, 1, 1.5), (1, 0, 0), (0, 0, -1)), material=glass)]
    return write_scene(path, parts, [directional_light(SUN_DOWN, intensity=1.0, name="sun")],
                       extensions_used=("KHR_materials_transmission",))


def double_sided_card(path: Path) -> Path:
    """A 2 m card standing at z = 0 (x in [-1, 1]), its front facing +z, double-sided, and a
    low white wall 1 m behind it (z = -1, 0.5 m tall, facing +z, towards the card's back); the
    sun comes from behind the card (-z side, above the wall's shadow), so the light sees the
    card's back face."""
    card = {"doubleSided": True, "pbrMetallicRoughness": {"baseColorFactor": [0.9, 0.9, 0.9, 1.0],
                                                          "metallicFactor": 0.0}}
    parts = [part("card", quad((-1, 0, 0), (2, 0, 0), (0, 2, 0)), material=card),
             part("wall", quad((-2, 0, -1), (4, 0, 0), (0, 0.5, 0)), WHITE)]
    sun = directional_light((0.0, -0.5, 1.0), intensity=1.0, name="sun")  # towards +z: onto the card's back
    return write_scene(path, parts, [sun])


def per_mesh_uv(path: Path) -> Path:
    """A floor, a wall and a box, each with a TEXCOORD_1 of its own that fills the unit square
    (so the three overlap in it, but none overlaps itself), and a point light."""
    def filling(geometry, columns: int):
        positions, triangles, normals = geometry
        quads = len(positions) // 4
        rows = math.ceil(quads / columns)
        uv = np.zeros((len(positions), 2))
        corners = np.array([[0.05, 0.95], [0.95, 0.95], [0.95, 0.05], [0.05, 0.05]])
        for q in range(quads):
            cell = np.array([q % columns, q // columns], dtype=float)
            uv[4 * q:4 * q + 4] = (cell + corners) / [columns, rows]
        return uv.astype(np.float32)

    floor = quad((-2, 0, 2), (4, 0, 0), (0, 0, -4))
    wall = quad((-2, 0, -2), (4, 0, 0), (0, 2, 0))
    crate = box((-0.5, 0, -0.5), (0.5, 1, 0.5))
    parts = [part("floor", floor, WHITE, attributes={"TEXCOORD_1": filling(floor, 1)}),
             part("wall", wall, RED, attributes={"TEXCOORD_1": filling(wall, 1)}),
             part("crate", crate, (0.6, 0.6, 0.8), attributes={"TEXCOORD_1": filling(crate, 3)})]
    return write_scene(path, parts, [point_light((0, 1.8, 1.0), intensity=4.0, name="lamp")])


def level_pages(path: Path) -> Path:
    """Four closed 2 m rooms in a row, a lamp in each: at 16 texels per metre their 24 walls
    (32 texels a side, and padding) need three 128 x 128 pages."""
    parts = [part(f"room{i}", box((3 * i, 0, 0), (3 * i + 2, 2, 2), inward=True), WHITE) for i in range(4)]
    return write_scene(path, parts, [point_light((3 * i + 1, 1.5, 1), intensity=2.0, name=f"lamp{i}")
                                     for i in range(4)])


# The screen's emissive texture: four quadrants of these sRGB colours ((row, column) -> RGB), the
# strength it is shown at, and the neon strip's colour and strength.
SCREEN_COLOURS = {(0, 0): (255, 255, 255), (0, 1): (255, 64, 64), (1, 0): (64, 128, 255), (1, 1): (128, 128, 128)}
SCREEN_STRENGTH = 4.0
NEON_FACTOR = (1.0, 0.3, 0.8)
NEON_STRENGTH = 40.0


def emissive_room(path: Path) -> Path:
    """A 3 x 2.5 x 3 m closed room (faces inward) lit only by what its materials emit: a 1.2 x
    0.8 m screen on the back wall (z = 0.01, facing +z) showing SCREEN_COLOURS at
    SCREEN_STRENGTH, and a 2 m neon strip under the ceiling by the front wall (facing down),
    with a crate on the floor between them."""
    screen_png = png_bytes(np.array([[SCREEN_COLOURS[(j // 2, i // 2)] for i in range(4)] for j in range(4)],
                                    dtype=np.uint8))
    strength = "KHR_materials_emissive_strength"
    screen = {"pbrMetallicRoughness": {"baseColorFactor": [0.05, 0.05, 0.05, 1.0], "metallicFactor": 0.0},
              "emissiveFactor": [1.0, 1.0, 1.0],
              "emissiveTexture": {"image": "screen", "sampler": {"magFilter": 9728, "minFilter": 9728,
                                                                 "wrapS": 33071, "wrapT": 33071}},
              "extensions": {strength: {"emissiveStrength": SCREEN_STRENGTH}}}
    neon = {"pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.8, 0.8, 1.0], "metallicFactor": 0.0},
            "emissiveFactor": list(NEON_FACTOR), "extensions": {strength: {"emissiveStrength": NEON_STRENGTH}}}
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], dtype=np.float32)  # the screen's image upright
    parts = [part("room", box((0, 0, 0), (3, 2.5, 3), inward=True), WHITE),
             part("screen", quad((0.9, 0.8, 0.01), (1.2, 0, 0), (0, 0.8, 0)), material=screen,
                  attributes={"TEXCOORD_0": uv}),
             part("neon", quad((0.5, 2.45, 2.9), (0, 0, -0.05), (2.0, 0, 0)), material=neon),
             part("crate", box((1.2, 0, 1.2), (1.8, 0.6, 1.8)), (0.6, 0.5, 0.4))]
    return write_scene(path, parts, [], images={"screen": screen_png}, extensions_used=(strength,))


FEATURE_ASSETS = {
    "texture_transform.glb": texture_transform,
    "vertex_colors.glb": vertex_colors,
    "cutout_card.glb": cutout_card,
    "half_transparent.glb": half_transparent,
    "double_sided_card.glb": double_sided_card,
    "per_mesh_uv.glb": per_mesh_uv,
    "level_pages.glb": level_pages,
    "emissive_room.glb": emissive_room,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "assets")
    args = parser.parse_args()
    (args.out / "features").mkdir(parents=True, exist_ok=True)
    for name, build in ASSETS.items():
        print(build(args.out / name))
    for name, build in FEATURE_ASSETS.items():
        print(build(args.out / "features" / name))


if __name__ == "__main__":
    main()
