"""Error against run time of every second-bounce method, like the report's Table 2.1.

    python tools/error_vs_time.py [--resolution 128] [--light-resolution 128] [--assets a.glb ...]
                                  [--methods naive exact ...] [--out out/error_vs_time]

Per bundled asset, one bake builds the G-buffers; then every method gathers the same VPLs
(`baker.gather.indirect_light`), timed alone, and its indirect light is compared with the
exact gather's over the texels that receive any (value above 1e-3 of the brightest): relative
RMSE, maximum relative error, and the largest certified bound relative to the value. Writes
`table.md`, `results.json` and `error_vs_time.png` (error against time, one panel per asset)
into --out, and prints the table. Rows with Embree visibility (`tree 1% + embree`) get a table
of their own: time beside the tree without visibility, rays cast, rays per second inside the
bake, and plain batched embreex occlusion rays per second on the same scene. A last line times
the tree at 1% with the light images doubled in size (4x the VPLs) on the first asset.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import baker  # noqa: E402
from baker.gather import indirect_light  # noqa: E402

NO_RAYS = {"indirect_visibility": "none"}
METHODS = {
    "naive": {"gather": "naive", **NO_RAYS},
    "exact": {"gather": "exact", **NO_RAYS},
    "intensity": {"gather": "intensity", **NO_RAYS},
    "distance": {"gather": "distance", **NO_RAYS},
    "tree 10%": {"gather": "tree", "tolerance": 0.1, **NO_RAYS},
    "tree 3%": {"gather": "tree", "tolerance": 0.03, **NO_RAYS},
    "tree 1%": {"gather": "tree", "tolerance": 0.01, **NO_RAYS},
    "tree 0.3%": {"gather": "tree", "tolerance": 0.003, **NO_RAYS},
    "auto": {"gather": "auto", "tolerance": 0.01, **NO_RAYS},
    # With Embree visibility the answer changes (light stops at walls): its error against the
    # exact sum without visibility is not an error; the table gives its time and rays instead.
    "tree 1% + embree": {"gather": "tree", "tolerance": 0.01, "indirect_visibility": "embree"},
}


def occluder_of(result):
    from baker.geometry import build_soup
    from baker.visibility import Occluder

    soup = build_soup(result.scene, result.atlas)
    return Occluder.build(soup.positions, 0.5 * (result.scene.bounds[0] + result.scene.bounds[1]), result.scene.extent)


def plain_rays_per_second(occluder, result, count=1 << 21):
    """embreex alone: batched occlusion rays between random texel and VPL pairs of the bake."""
    rng = np.random.default_rng(0)
    texel = rng.integers(0, result.texels.count, count)
    vpl = rng.integers(0, len(result.light_gbuffers.vpls.view), count)
    before_rays, before_seconds = occluder.rays, occluder.seconds
    occluder.blocked(result.texels.position[texel], result.texels.geometric_normal[texel],
                     result.light_gbuffers.vpls.position[vpl], result.light_gbuffers.vpls.normal[vpl])
    return (occluder.rays - before_rays) / (occluder.seconds - before_seconds)


def measure(result, options, reference, occluder=None):
    """Run one method on a bake's G-buffers: (seconds, metrics dict)."""
    run = (result.texels, result.light_gbuffers, result.scene.lights, options, result.scene.bounds)
    indirect_light(*run, occluder=occluder)  # warm
    start = time.perf_counter()
    got, bound, info = indirect_light(*run, occluder=occluder)
    seconds = time.perf_counter() - start
    value = reference.sum(1)
    lit = value > 1e-3 * value.max()
    relative = np.abs(got.sum(1) - value)[lit] / value[lit]
    return seconds, {
        "rmse": float(np.sqrt(np.mean(relative**2))),
        "max": float(relative.max()),
        "max_bound": float((bound[lit] / value[lit]).max()),
        "chosen": info["method"],
        "rays": info.get("visibility", {}).get("rays", 0),
        "ray_seconds": info.get("visibility", {}).get("ray_seconds", 0.0),
    }


def run_asset(path, args):
    options = baker.BakeOptions(resolution=args.resolution, light_resolution=args.light_resolution, gather="exact",
                                indirect_visibility="none")
    result = baker.bake(path, options)
    occluder = occluder_of(result) if any("embree" in name for name in args.methods) else None
    rows = []
    for name in args.methods:
        seconds, metrics = measure(result, dataclasses.replace(options, **METHODS[name]), result.indirect, occluder)
        if "embree" in name:
            metrics["plain_rays_per_s"] = plain_rays_per_second(occluder, result)
        rows.append({"asset": path.name, "method": name, "seconds": seconds, **metrics})
        print(f"  {path.name:18s} {name:10s} {seconds:9.3f} s  rmse {metrics['rmse']:9.2e}  "
              f"max {metrics['max']:9.2e}", file=sys.stderr, flush=True)
    return rows, len(result.light_gbuffers.vpls.view), result.texels.count


def scaling(path, args):
    """Tree at 1% with light images of R and 2R (4x the VPLs): seconds of each."""
    out = []
    for light_resolution in (args.light_resolution, 2 * args.light_resolution):
        options = baker.BakeOptions(resolution=args.resolution, light_resolution=light_resolution, gather="exact",
                                    indirect_visibility="none")
        result = baker.bake(path, options)
        seconds, metrics = measure(result, dataclasses.replace(options, **METHODS["tree 1%"]), result.indirect)
        exact_seconds, _ = measure(result, dataclasses.replace(options, gather="exact"), result.indirect)
        out.append({"light_resolution": light_resolution, "vpls": int(len(result.light_gbuffers.vpls.view)),
                    "tree_seconds": seconds, "exact_seconds": exact_seconds, "rmse": metrics["rmse"]})
    return out


def markdown(rows, sizes, scaling_rows, args) -> str:
    exact = {r["asset"]: r["seconds"] for r in rows if r["method"] == "exact"}
    lines = [f"lightmap {args.resolution}², light images {args.light_resolution}² per view; error vs the exact "
             "gather over texels with indirect light", "",
             "| asset | texels x VPLs | method | seconds | x exact | rel. RMSE | max rel. err | max bound | chose |",
             "|---|---|---|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        speed = exact[r["asset"]] / r["seconds"] if r["asset"] in exact else float("nan")
        texels, vpls = sizes[r["asset"]]
        lines.append(f"| {r['asset']} | {texels} x {vpls} | {r['method']} | {r['seconds']:.3f} | {speed:.1f} | "
                     f"{r['rmse']:.2e} | {r['max']:.2e} | {r['max_bound']:.2e} | {r['chosen']} |")
    rays = [r for r in rows if r.get("rays")]
    if rays:
        lines += ["", "| asset | method | seconds | x tree 1% | rays | rays/s in the bake | plain embreex rays/s |",
                  "|---|---|---:|---:|---:|---:|---:|"]
        tree = {r["asset"]: r["seconds"] for r in rows if r["method"] == "tree 1%"}
        for r in rays:
            ratio = r["seconds"] / tree[r["asset"]] if r["asset"] in tree else float("nan")
            lines.append(f"| {r['asset']} | {r['method']} | {r['seconds']:.3f} | {ratio:.2f} | {r['rays']} | "
                         f"{r['rays'] / max(r['ray_seconds'], 1e-9):.3g} | {r['plain_rays_per_s']:.3g} |")
    if scaling_rows:
        a, b = scaling_rows
        lines += ["", f"tree 1% with 4x the VPLs ({a['vpls']} -> {b['vpls']}): time x "
                  f"{b['tree_seconds'] / a['tree_seconds']:.2f} (exact x {b['exact_seconds'] / a['exact_seconds']:.2f}); "
                  f"RMSE {a['rmse']:.2e} -> {b['rmse']:.2e}"]
    return "\n".join(lines) + "\n"


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    assets = sorted({r["asset"] for r in rows})
    fig, axes = plt.subplots(1, len(assets), figsize=(4.5 * len(assets), 4), squeeze=False)
    for ax, asset in zip(axes[0], assets):
        mine = [r for r in rows if r["asset"] == asset]
        for r in mine:
            y = max(r["rmse"], 1e-9)
            ax.loglog(r["seconds"], y, "o")
            ax.annotate(r["method"], (r["seconds"], y), fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.set_title(asset)
        ax.set_xlabel("gather seconds")
        ax.set_ylabel("relative RMSE vs exact (floor 1e-9)")
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--light-resolution", type=int, default=128)
    parser.add_argument("--assets", nargs="*", default=None)
    parser.add_argument("--methods", nargs="*", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--no-scaling", action="store_true", help="skip the 4x-VPL timing")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "error_vs_time")
    args = parser.parse_args()
    assets = [Path(a) for a in args.assets] if args.assets else sorted((ROOT / "assets").glob("*.glb"))
    args.out.mkdir(parents=True, exist_ok=True)
    rows, sizes = [], {}
    for asset in assets:
        asset_rows, vpls, texels = run_asset(asset, args)
        rows += asset_rows
        sizes[asset.name] = (texels, vpls)
    scaling_rows = [] if args.no_scaling else scaling(assets[0], args)
    table = markdown(rows, sizes, scaling_rows, args)
    (args.out / "table.md").write_text(table)
    (args.out / "results.json").write_text(json.dumps({"rows": rows, "scaling": scaling_rows}, indent=2))
    plot(rows, args.out / "error_vs_time.png")
    print(table)
    print(f"wrote {args.out / 'table.md'}, results.json, error_vs_time.png")


if __name__ == "__main__":
    main()
