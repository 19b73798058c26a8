"""Time every stage of a bake for every bundled asset, with the direct light's error beside it.

    python tools/bench_bake.py [--resolution 1024] [--light-resolution 512] [--bounces 1] [--assets a.glb ...]

Bounce one by default: the second bounce's cost is texels x VPLs, measured by bench_gather.py
(with --bounces 2 this table gains the `indirect` column).

Per asset: seconds per stage (a warm run: numba kernels already compiled), the G-buffer +
direct total the target speaks of, and the direct light's error against a brute-force
reference (exact ray visibility, DESIGN.md's analytic irradiance) on 600 random texels: the
relative L1 error and the share of texels whose lit/shadowed state differs. Then the wall
time of a whole `bake` process on the first asset, with the kernel cache cleared and again
with it filled: only the first bake after installing pays for compilation.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import baker  # noqa: E402
from conftest import direct_against_rays  # noqa: E402  (the tests' slow reference)

STAGES = ("load", "unwrap", "texel_gbuffer", "light_gbuffers", "direct", "indirect", "dilate")


def direct_error(result):
    got, expected = direct_against_rays(result)
    l1 = np.abs(got - expected).sum() / max(expected.sum(), 1e-300)
    flipped = np.mean((expected.max(1) > 0) != (got.max(1) > 0))
    return l1, flipped


def clear_kernel_cache() -> int:
    """Remove numba's cached compilations of baker's kernels, as a fresh install has none."""
    files = list((ROOT / "baker" / "kernels" / "__pycache__").glob("*.nb[ic]"))
    for f in files:
        f.unlink()
    return len(files)


def process_times(asset: Path, options: list[str]) -> tuple[float, float]:
    """Wall time of two `bake` processes in a row; the first compiles the kernels."""
    clear_kernel_cache()
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(2):
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "baker", str(asset), "--out", f"{tmp}/lm.exr", "--quiet", *options],
                           check=True, cwd=ROOT)
            times.append(time.perf_counter() - start)
    return times[0], times[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--resolution", type=int, default=1024)
    parser.add_argument("--light-resolution", type=int, default=512)
    parser.add_argument("--bounces", type=int, default=1, choices=(1, 2))
    parser.add_argument("--assets", nargs="*", default=None)
    args = parser.parse_args()
    assets = [Path(a) for a in args.assets] if args.assets else sorted((ROOT / "assets").glob("*.glb"))
    options = baker.BakeOptions(resolution=args.resolution, light_resolution=args.light_resolution,
                                bounces=args.bounces)
    print(f"cores: {os.cpu_count()}  lightmap {args.resolution}^2  light images {args.light_resolution}^2 (per view)"
          f"  bounces {args.bounces}")
    print("stage times in seconds, warm run (kernels compiled)")
    header = f"{'asset':18s} " + " ".join(f"{s:>14s}" for s in STAGES) + f" {'gbuf+direct':>12s} {'views':>5s}"
    header += f" {'direct L1 err':>13s} {'lit/shadow flips':>16s}"
    print(header)
    baker.bake(assets[0], baker.BakeOptions(resolution=64, light_resolution=64, bounces=args.bounces))  # warm up
    for asset in assets:
        result = baker.bake(asset, options)
        t = result.report["timings_s"]
        l1, flipped = direct_error(result)
        views = len(result.light_gbuffers.views)
        row = f"{asset.name:18s} " + " ".join(f"{t.get(s, 0.0):14.3f}" for s in STAGES)
        row += f" {t['texel_gbuffer'] + t['light_gbuffers'] + t['direct']:12.3f} {views:5d} {l1:13.2e} {flipped:16.2%}"
        print(row, flush=True)
    print()
    print("whole `bake` process, wall seconds: first after clearing the kernel cache (compiles), then cached")
    cli = ["--resolution", str(args.resolution), "--light-resolution", str(args.light_resolution),
           "--bounces", str(args.bounces)]
    first, second = process_times(assets[0], cli)
    print(f"{assets[0].name:18s} first {first:7.2f}  second {second:7.2f}")


if __name__ == "__main__":
    main()
