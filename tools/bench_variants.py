"""Bake option variants side by side, each one's time beside its error against the Monte Carlo
reference: how a change of a default is judged (issue 16: speed-ups with the accuracy they cost).

    python tools/bench_variants.py ASSET [ASSET ...] --variant NAME "FLAGS" [--variant NAME "FLAGS" ...]
                                   [--reference-texels 2000] [--out results.json]

    python tools/bench_variants.py cornell_box.glb kenney_city_builder/road-straight.glb \\
        --variant default "" --variant share-0.003 "--texel-rays-share 0.003"

ASSET: a bundled asset's name (assets/), a shared real asset's path under ../shared/assets/real,
or any path. A real asset is lit as tools/bench_real.py lights it (its own lights and that
rig's sun and point light). A variant's FLAGS are the bake's own command-line flags, on top of
the defaults. Per asset, every variant bakes in this process (numba's cache warmed first), and
the first one's bake gives the reference (baker.reference on --reference-texels random texels,
as many bounces as the bake), which every variant is compared with: relative RMSE with the
reference's noise removed, and the 95th percentile, beside total and second-bounce seconds,
rays cast, and what the report says of its own error (the approximation measured against the
exact sum, the visibility estimate). The variants run in turn, so their times share the load.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import baker  # noqa: E402
from baker.cli import add_option_flags  # noqa: E402
from baker.errors import BakeError, BakeWarning  # noqa: E402
from baker.reference import compare, reference  # noqa: E402
from bench_real import REAL, rig  # noqa: E402


class _FlagParser(argparse.ArgumentParser):
    def error(self, message):  # one line, not the bake's whole usage
        raise BakeError(f"variant flags: {message}")


def options_of(flags: str) -> baker.BakeOptions:
    """BakeOptions from the bake's command-line flags (the defaults where none is given)."""
    parser = _FlagParser(prog="variant", add_help=False)
    add_option_flags(parser, baker.BakeOptions)
    args = parser.parse_args(shlex.split(flags))
    return baker.BakeOptions(**{f.name: getattr(args, f.name) for f in dataclasses.fields(baker.BakeOptions)
                                if hasattr(args, f.name)}).validated()


def asset_path(name: str) -> tuple[Path, bool]:
    """The asset's file, and whether it is a shared real asset (lit by the rig)."""
    for path in (ROOT / "assets" / name, REAL / name, Path(name)):  # a path given whole: the last
        if path.is_file():
            return path, REAL.resolve() in path.resolve().parents
    return Path(name), False


def bake_variant(asset: Path, lights: Path | None, name: str, options: baker.BakeOptions) -> tuple[dict, object]:
    began = time.perf_counter()
    result = baker.bake(asset, options, lights_file=lights)
    seconds = time.perf_counter() - began
    second = result.report["second_bounce"]
    error = second.get("error", {})
    return {"asset": asset.name, "variant": name, "total_s": seconds, "indirect_s": result.report["timings_s"]["indirect"],
            "rays": second.get("visibility", {}).get("rays", 0),
            "approx_rmse": (error.get("approximation_measured") or {}).get("rmse_relative"),
            "visibility_mean": (error.get("visibility_estimate") or {}).get("mean_relative")}, result


def percent(value) -> str:
    return "-" if value is None else f"{value:.2%}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("assets", nargs="+")
    parser.add_argument("--variant", nargs=2, action="append", metavar=("NAME", "FLAGS"), required=True)
    parser.add_argument("--reference-texels", type=int, default=2000)
    parser.add_argument("--out", type=Path, help="also write the rows as JSON here")
    args = parser.parse_args()
    try:
        variants = [(name, options_of(flags)) for name, flags in args.variant]
    except BakeError as error:
        parser.error(str(error))
    assets = [asset_path(name) for name in args.assets]
    for (asset, _), name in zip(assets, args.assets):
        if not asset.is_file():
            parser.error(f"{name}: no such asset (a bundled asset's name, a real asset's path under {REAL}, or a path)")
    warnings.simplefilter("ignore", BakeWarning)
    baker.bake(ROOT / "assets" / "cornell_box.glb", baker.BakeOptions(resolution=64))  # numba's cache, warm
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for asset, real in assets:
            lights = rig(asset, Path(folder)) if real else None
            truth = None
            for variant, options in variants:
                row, result = bake_variant(asset, lights, variant, options)
                if truth is None:
                    began = time.perf_counter()
                    truth = reference(result, texels=args.reference_texels, noise=0.003, max_samples=4096)
                    print(f"{asset.name}: reference in {time.perf_counter() - began:.1f} s", file=sys.stderr, flush=True)
                error = compare(result, truth)
                row.update(rmse=error["relative_rmse_noise_removed"], p95=error["relative_error_p95"],
                           reference_noise=error["reference_noise_rms"])
                rows.append(row)
                print(f"{asset.name} {variant}: {row['total_s']:.2f} s, {row['rmse']:.2%}", file=sys.stderr, flush=True)
    print("| asset | variant | total s | indirect s | rays | vs reference RMSE | p95 | reference noise "
          "| approx. measured | visibility est. |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['asset']} | {r['variant']} | {r['total_s']:.2f} | {r['indirect_s']:.2f} | {r['rays']:.3g} | "
              f"{r['rmse']:.2%} | {r['p95']:.2%} | {r['reference_noise']:.2%} | {percent(r['approx_rmse'])} | "
              f"{percent(r['visibility_mean'])} |")
    if args.out:
        args.out.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
