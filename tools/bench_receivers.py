"""Sparse receivers (issue 16): the second bounce's time with every texel gathered and with
--sparse-levels, with and without visibility, each beside its error against the Monte Carlo
reference.

    python tools/bench_receivers.py [--assets a.glb ...] [--resolution 1024] [--levels 0 2]
                                    [--reference-texels 2000]

Per bundled asset, every (levels, visibility) bake runs in this process, warm, at the defaults
otherwise; the Monte Carlo reference (`baker.reference`, on --reference-texels random texels,
two bounces) is computed once from the first bake and every bake is compared with it: relative
RMSE with the reference's noise removed, and the 95th percentile. Beside each time: the
share of texels gathered, the interpolation error the bake's report measured, the rays, and
the ratio of the indirect stage's time with visibility to the time without it at the same
levels (issue 16 asks for at most 2x, at an error against the reference no worse than every
texel gathered with visibility gives).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import baker  # noqa: E402
from baker.errors import BakeWarning  # noqa: E402
from baker.reference import compare, reference  # noqa: E402

BUNDLED = ("cornell_box.glb", "doghouse.glb", "spot_room.glb", "two_rooms.glb", "cube_lights.glb")


def bake_row(asset: Path, levels: int, visibility: str, resolution: int) -> tuple[dict, object]:
    options = baker.BakeOptions(resolution=resolution, sparse_levels=levels, indirect_visibility=visibility)
    began = time.perf_counter()
    result = baker.bake(asset, options)
    seconds = time.perf_counter() - began
    second = result.report["second_bounce"]
    receivers = second.get("receivers", {})
    gathered = receivers.get("gathered", result.texels.count) / result.texels.count
    return {"asset": asset.name, "levels": levels, "visibility": second.get("visibility", {}).get("mode", "none"),
            "indirect_s": result.report["timings_s"]["indirect"], "total_s": seconds, "gathered": gathered,
            "interpolation_rmse": (receivers.get("interpolation_measured") or {}).get("rmse_relative"),
            "rays": second.get("visibility", {}).get("rays", 0)}, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--assets", nargs="*", default=list(BUNDLED))
    parser.add_argument("--resolution", type=int, default=1024)
    parser.add_argument("--levels", nargs="*", type=int, default=[0, 2])
    parser.add_argument("--reference-texels", type=int, default=2000)
    args = parser.parse_args()
    warnings.simplefilter("ignore", BakeWarning)
    baker.bake(ROOT / "assets" / "cornell_box.glb", baker.BakeOptions(resolution=64))  # numba's cache, warm
    rows = []
    for name in args.assets:
        asset = ROOT / "assets" / name
        truth = None
        for levels in args.levels:
            timed = {}
            for visibility in ("embree", "none"):
                row, result = bake_row(asset, levels, visibility, args.resolution)
                if truth is None:
                    began = time.perf_counter()
                    truth = reference(result, texels=args.reference_texels, noise=0.003, max_samples=4096)
                    print(f"{name}: reference in {time.perf_counter() - began:.1f} s", file=sys.stderr, flush=True)
                error = compare(result, truth)
                row.update(rmse=error["relative_rmse_noise_removed"], p95=error["relative_error_p95"])
                timed[visibility] = row
                rows.append(row)
                print(f"{name} levels {levels} {visibility}: {row['indirect_s']:.2f} s, {row['rmse']:.2%}",
                      file=sys.stderr, flush=True)
            timed["embree"]["ratio"] = timed["embree"]["indirect_s"] / max(timed["none"]["indirect_s"], 1e-9)
    print("| asset | sparse levels | visibility | indirect s | ratio to none | texels gathered | interpolation "
          "measured | rays | vs reference RMSE | p95 |\n|---|---:|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        interpolation = "-" if r["interpolation_rmse"] is None else f"{r['interpolation_rmse']:.2%}"
        ratio = f"{r['ratio']:.2f}x" if "ratio" in r else ""
        print(f"| {r['asset']} | {r['levels']} | {r['visibility']} | {r['indirect_s']:.2f} | {ratio} | "
              f"{r['gathered']:.1%} | {interpolation} | {r['rays']:.3g} | {r['rmse']:.2%} | {r['p95']:.2%} |")


if __name__ == "__main__":
    main()
