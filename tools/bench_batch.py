"""The batch step against baking one asset per process: wall time and peak memory.

    python tools/bench_batch.py [--resolution 512] [--light-resolution 256] [--jobs 2] [--rounds 2]
                                [--assets a.glb ...]

Runs, one after another on the bundled assets (or --assets): a `bake asset.glb --out ...`
process per asset (what a pipeline looping over its assets pays, start-up included), then
`bake ASSETS... --out-dir DIR --force` with --jobs 1 and with --jobs N, then the same batch
again with nothing changed (every asset cached); all of it --rounds times in turn, each
figure the best of its rounds (the machine is shared: a busy moment slows one run, not one
kind of run). Peak memory is the largest sum of the resident set sizes of a run's process
and all its descendants (the batch's workers), sampled every 20 ms (psutil). The kernels are
compiled before anything is timed.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
BAKE = [sys.executable, "-m", "baker"]


def measured(args: list[str]) -> tuple[float, float]:
    """(wall seconds, peak MiB of the process tree) of a command, which must succeed."""
    started = time.perf_counter()
    process = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    peak = [0]
    watched = psutil.Process(process.pid)

    def sample():
        while process.poll() is None:
            try:
                tree = [watched, *watched.children(recursive=True)]
                peak[0] = max(peak[0], sum(_rss(p) for p in tree))
            except psutil.Error:
                pass
            time.sleep(0.02)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    _, err = process.communicate()
    seconds = time.perf_counter() - started
    sampler.join()
    if process.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed ({process.returncode}): {err.strip()}")
    return seconds, peak[0] / 2**20


def _rss(process) -> int:
    try:
        return process.memory_info().rss
    except psutil.Error:
        return 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=512)
    parser.add_argument("--light-resolution", type=int, default=256)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--assets", type=Path, nargs="*", default=sorted((ROOT / "assets").glob("*.glb")))
    args = parser.parse_args()
    sizes = ["--resolution", str(args.resolution), "--light-resolution", str(args.light_resolution)]
    assets = [str(a) for a in args.assets]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        measured([*BAKE, assets[0], "--out", str(tmp / "warm.exr"), "--resolution", "32", "--light-resolution",
                  "32", "--no-mesh"])  # numba compiles (or loads) every kernel once
        batch = [*BAKE, *assets, "--out-dir", str(tmp / "batch"), *sizes, "--quiet"]
        runs = {f"single {a}": [*BAKE, a, "--out", str(tmp / f"{Path(a).stem}.exr"), *sizes] for a in assets}
        runs.update(one=[*batch, "--jobs", "1", "--force"], many=[*batch, "--jobs", str(args.jobs), "--force"],
                    cached=[*batch, "--jobs", str(args.jobs), "--summary", str(tmp / "summary.json")])
        best: dict[str, tuple[float, float]] = {}
        checks = []
        for _ in range(args.rounds):
            for name, command in runs.items():
                seconds, peak = measured(command)
                best[name] = (min(seconds, best.get(name, (seconds,))[0]), max(peak, best.get(name, (0, peak))[1]))
            entries = json.loads((tmp / "summary.json").read_text())["assets"]
            assert all(e["status"] == "cached" for e in entries)
            checks += [e["seconds"] for e in entries]
        rows = [(Path(a).stem, *best[f"single {a}"]) for a in assets]
        single_sum = sum(r[1] for r in rows)
        single_peak = max(r[2] for r in rows)
        one, many, cached = best["one"], best["many"], best["cached"]

    print(f"--resolution {args.resolution} --light-resolution {args.light_resolution}, {psutil.cpu_count()} cores, "
          f"best of {args.rounds} rounds (peak memory: the largest), load average {os.getloadavg()[0]:.1f}\n")
    print("| run | wall s | peak MiB |")
    print("|---|---:|---:|")
    for stem, seconds, peak in rows:
        print(f"| bake {stem}.glb --out (one process) | {seconds:.2f} | {peak:.0f} |")
    print(f"| **sum of the {len(rows)} single bakes** (peak: the largest) | {single_sum:.2f} | {single_peak:.0f} |")
    print(f"| batch --jobs 1 | {one[0]:.2f} ({single_sum / one[0]:.2f}x sooner) | {one[1]:.0f} |")
    print(f"| **batch --jobs {args.jobs}** | {many[0]:.2f} ({single_sum / many[0]:.2f}x sooner) | {many[1]:.0f} "
          f"({many[1] / single_peak:.2f}x one bake's) |")
    print(f"| batch again, all cached | {cached[0]:.2f} (cache check: at most {max(checks) * 1000:.1f} ms "
          f"per asset) | {cached[1]:.0f} |")


if __name__ == "__main__":
    main()
