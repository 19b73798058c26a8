"""Unwrap a small room over and over in several processes at once, and tell which ones hung.

    python tools/stress_unwrap.py [--processes 3] [--unwraps 40000] [--hung-after 30]

xatlas 0.0.11 deadlocks now and then when an atlas is destroyed (baker/xatlas_atlas.py says
why and how baker avoids it); the processes load each other, which widens the race's window
as a loaded CI machine does. Before that fix, 3 processes of 40,000 unwraps each all hung,
within 1,500-22,500; run this after upgrading xatlas, or after touching baker/xatlas_atlas.py.
A process counts as hung when one unwrap has taken --hung-after seconds; it then prints every
thread's stack (faulthandler) and ends. Exits 1 if any hung.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_WORKER = """
import faulthandler, sys
sys.path.insert(0, {root!r})
import baker
from baker.scene import load_scene
from baker.scene_builder import box, part, point_light, write_scene
from baker.unwrap import unwrap

path = {path!r}
write_scene(path, [part("room", box((-2, 0, -2), (2, 3, 2), inward=True))], [point_light((0.3, 2.0, -0.2), intensity=10)])
scene, options = load_scene(path), baker.BakeOptions(resolution=16)
for done in range({unwraps}):
    faulthandler.dump_traceback_later({hung_after}, exit=True)
    unwrap(scene, options)
    if done % 500 == 0:
        print(done, flush=True)
faulthandler.cancel_dump_traceback_later()
print({unwraps})
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--processes", type=int, default=3)
    parser.add_argument("--unwraps", type=int, default=40000, help="per process")
    parser.add_argument("--hung-after", type=float, default=30.0, help="seconds one unwrap may take")
    args = parser.parse_args(argv)
    began = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder:
        workers = [subprocess.Popen([sys.executable, "-c", _WORKER.format(
            root=str(ROOT), path=str(Path(folder) / f"room{k}.glb"), unwraps=args.unwraps,
            hung_after=args.hung_after)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for k in range(args.processes)]
        outcomes = [worker.communicate() for worker in workers]
    hung = 0
    print("| process | unwraps done | outcome |\n|---:|---:|---|")
    for k, (worker, (out, err)) in enumerate(zip(workers, outcomes)):
        done = (out.split() or ["0"])[-1]
        if worker.returncode == 0:
            print(f"| {k} | {done} | finished |")
            continue
        stalled = "Timeout" in err  # faulthandler's words when --hung-after ran out
        hung += stalled
        print(f"| {k} | over {done} | {'hung' if stalled else f'failed, exit {worker.returncode}'} |")
        print(err, file=sys.stderr)
    print(f"\n{args.processes} processes x {args.unwraps} unwraps in {time.perf_counter() - began:.0f} s: {hung} hung")
    return 1 if hung or any(w.returncode for w in workers) else 0


if __name__ == "__main__":
    sys.exit(main())
