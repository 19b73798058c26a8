"""A game level at lightmap sizes a level is baked at: time and peak memory beside error.

    python tools/bench_scale.py [--resolutions 2048 4096] [-- more bake options]

Bakes ../shared/assets/real/godot_occlusion_room (63.7k triangles, 17 meshes, no light of
its own) at the defaults, two bounces and visibility, lit inside by two point lights, each
size in a `bake` process of its own as a user runs it, the baked GLB written too
(bench_real.bake_one: its wall time and peak resident memory). Targets (issue 16): 2048² in
at most 60 s and 4 GiB; 4096² in at most 4 GiB.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_real import REAL, bake_one, percent, warm_up  # noqa: E402

ROOM = REAL / "godot_occlusion_room" / "room.glb"
# A ceiling light over the middle of the room and a lamp in one corner (the room's own units, metres).
LIGHTS = {"lights": [{"type": "point", "intensity": 40.0, "translation": [0.0, 3.5, 0.0]},
                     {"type": "point", "intensity": 15.0, "translation": [3.0, 2.0, -3.0]}]}
TARGETS = {2048: (60.0, 4096.0), 4096: (None, 4096.0)}  # seconds, MiB


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--resolutions", type=int, nargs="+", default=[2048, 4096])
    parser.add_argument("extra", nargs=argparse.REMAINDER, help="more bake options, after --")
    args = parser.parse_args()
    extra = [a for a in args.extra if a != "--"]
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        lights = folder / "room.lights.json"
        lights.write_text(json.dumps(LIGHTS))
        warm_up(folder)
        rows = [(size, bake_one(ROOM, folder, ["--resolution", str(size), *extra], lights, mesh=True))
                for size in args.resolutions]
    print(f"load average at the end: {os.getloadavg()[0]:.1f} (2 cores); bake options: "
          f"{' '.join(extra) or 'the defaults'}\n")
    print("| lightmap | texels | gathered | rays | indirect s | total s | peak MiB | approx. RMSE | visibility est. | "
          "interpolation | target |\n|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for size, r in rows:
        seconds, mib = TARGETS.get(size, (None, None))
        target = " and ".join(part for part in (f"<= {seconds:g} s" if seconds else "",
                                                 f"<= {mib / 1024:g} GiB" if mib else "") if part) or "-"
        if r["exit"] != 0:
            print(f"| {size}² | | | | | {r['seconds']} | {r['peak_mb']:.0f} | | | | failed: {r['error']} |")
            continue
        met = (seconds is None or r["seconds"] <= seconds) and (mib is None or r["peak_mb"] <= mib)
        print(f"| {size}² | {r['texels']} | {r['gathered']:.0%} | {r['rays']:.3g} | {r['indirect_s']:.1f} | "
              f"{r['seconds']:.1f} | {r['peak_mb']:.0f} | {percent(r['approx_rmse'])} | "
              f"{percent(r['visibility_mean'])} | {percent(r['interpolation_rmse'])} | {target}: "
              f"{'met' if met else 'NOT met'} |")


if __name__ == "__main__":
    main()
