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
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "assets")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name, build in ASSETS.items():
        print(build(args.out / name))


if __name__ == "__main__":
    main()
