"""Bake every shared real asset at the defaults, as a user would, and print time and peak memory.

    python tools/bench_real.py [--assets DIR] [--only NAME ...] [--resolution N] [--out results.json]

Each asset bakes in a `bake` process of its own (its peak resident memory is that process's),
with its own lights plus a rig of two: a sun from above at an angle and a point light over the
asset, its intensity scaled with the asset's size so that it lights it alike at any scale.
Beside each time the table prints what the report says of the bake's error: the tree's
approximation measured against the exact sum, and the visibility estimate. Targets (issue 16):
every asset in at most 15 s and 1.5 GB. The first bake warms numba's cache and is not counted.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from baker.errors import BakeError  # noqa: E402
from baker.scene import load_scene  # noqa: E402

REAL = ROOT.parent / "shared" / "assets" / "real"
TARGET_SECONDS, TARGET_MB = 15.0, 1536.0


def real_assets(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.suffix.lower() in (".glb", ".gltf") and p.is_file())


def rig(asset: Path, folder: Path) -> Path:
    """A lights file: a sun and a point light a scene diagonal above the asset's centre, of an
    intensity that gives it about 1 W/m² there (I = d²)."""
    try:
        scene = load_scene(asset, extra_lights=[{"type": "directional", "direction": [0, -1, 0]}])
        centre, extent = 0.5 * (scene.bounds[0] + scene.bounds[1]), max(scene.extent, 1e-6)
    except BakeError:
        centre, extent = [0.0, 0.0, 0.0], 1.0
    path = folder / f"{asset.stem}.lights.json"
    path.write_text(json.dumps({"lights": [
        {"type": "directional", "intensity": 3.0, "direction": [-0.3, -0.8, -0.5]},
        {"type": "point", "intensity": float(extent**2), "translation": [float(centre[0]),
                                                                          float(centre[1] + 0.6 * extent),
                                                                          float(centre[2])]}]}))
    return path


def bake_one(asset: Path, folder: Path, extra: list[str], lights: Path | None = None, mesh: bool = False) -> dict:
    """Bake `asset` in a process of its own, lit by `lights` (a lights file; default: the rig),
    writing the baked GLB too with `mesh`: wall seconds, its peak RSS in MB, its report."""
    out = folder / f"{asset.stem}.exr"
    report = folder / f"{asset.stem}.json"
    command = [sys.executable, "-m", "baker", str(asset), "--out", str(out), "--quiet", "--report", str(report),
               "--lights", str(lights or rig(asset, folder)), *([] if mesh else ["--no-mesh"]), *extra]
    started = time.perf_counter()
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _, status, usage = os.wait4(proc.pid, 0)
    seconds = time.perf_counter() - started
    stderr = proc.stderr.read()
    proc.returncode = os.waitstatus_to_exitcode(status)
    result = {"asset": str(asset.relative_to(asset.parents[1])), "seconds": round(seconds, 2),
              "peak_mb": round(usage.ru_maxrss / 1024, 1), "exit": proc.returncode}
    if proc.returncode != 0:
        result["error"] = stderr.strip().splitlines()[-1] if stderr.strip() else "?"
        return result
    data = json.loads(report.read_text())
    second = data.get("second_bounce", {})
    error = second.get("error", {})
    result.update({
        "triangles": data["scene"]["triangles"], "texels": data["lightmap"]["texels_covered"],
        "vpls": data.get("vpls", 0), "method": second.get("method", "-"),
        "visibility": second.get("visibility", {}).get("mode", "-"),
        "rays": second.get("visibility", {}).get("rays", 0),
        "indirect_s": data["timings_s"].get("indirect", 0.0),
        "approx_rmse": (error.get("approximation_measured") or {}).get("rmse_relative"),
        # the same error relative to what the texel stores (--tolerance-of lightmap: direct light too)
        "approx_stored_rmse": ((error.get("approximation_measured") or {}).get("of_stored_light") or {})
        .get("rmse_relative"),
        "visibility_mean": (error.get("visibility_estimate") or {}).get("mean_relative"),
        # sparse receivers (--sparse-levels): the share of texels gathered, the interpolation's measured error
        "gathered": second.get("receivers", {}).get("gathered", data["lightmap"]["texels_covered"])
        / max(data["lightmap"]["texels_covered"], 1),
        "interpolation_rmse": (second.get("receivers", {}).get("interpolation_measured") or {}).get("rmse_relative"),
    })
    return result


def warm_up(folder: Path) -> None:
    """A small bake that fills numba's cache, so that no timed bake pays for compiling."""
    bake_one(ROOT / "assets" / "cornell_box.glb", folder, ["--resolution", "64", "--light-resolution", "64"])


def percent(value) -> str:
    return "-" if value is None else f"{value:.2%}"


def table(rows: list[dict]) -> str:
    head = ("| asset | triangles | texels | gathered | VPLs | method | visibility | rays | indirect s | total s | peak MB "
            "| approx. RMSE | of stored light | visibility est. | interpolation | within targets |\n"
            "|---|---:|---:|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    lines = [head]
    for r in rows:
        if r["exit"] != 0:
            lines.append(f"| {r['asset']} | | | | | | | | | {r['seconds']} | {r['peak_mb']} | | | | | failed: {r['error']} |")
            continue
        ok = r["seconds"] <= TARGET_SECONDS and r["peak_mb"] <= TARGET_MB
        lines.append(f"| {r['asset']} | {r['triangles']} | {r['texels']} | {r['gathered']:.0%} | {r['vpls']} | "
                     f"{r['method']} | {r['visibility']} | {r['rays']:.3g} | {r['indirect_s']:.2f} | "
                     f"{r['seconds']:.2f} | {r['peak_mb']:.0f} | {percent(r['approx_rmse'])} | "
                     f"{percent(r['approx_stored_rmse'])} | "
                     f"{percent(r['visibility_mean'])} | {percent(r['interpolation_rmse'])} | {'yes' if ok else 'NO'} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--assets", type=Path, default=REAL)
    parser.add_argument("--only", nargs="*", default=None, help="asset file names (stems) to bake, default all")
    parser.add_argument("--out", type=Path, help="also write the rows as JSON here")
    parser.add_argument("extra", nargs=argparse.REMAINDER, help="more bake options, after --")
    args = parser.parse_args()
    extra = [a for a in args.extra if a != "--"]
    assets = [a for a in real_assets(args.assets) if not args.only or a.stem in args.only]
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        warm_up(folder)
        rows = []
        for asset in assets:
            rows.append(bake_one(asset, folder, extra))
            print(f"{rows[-1]['asset']}: {rows[-1]['seconds']} s, {rows[-1]['peak_mb']} MB", file=sys.stderr, flush=True)
    load = os.getloadavg()[0]
    print(f"load average at the end: {load:.1f} (2 cores); bake options: {' '.join(extra) or 'the defaults'}\n")
    print(table(rows))
    if args.out:
        args.out.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
