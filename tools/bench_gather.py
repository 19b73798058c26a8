"""Texel-VPL pairs per second of the second-bounce kernels, with their accuracy beside them.

    python tools/bench_gather.py [--receivers 2048] [--vpls 1048576] [--repeats 3]

Two cases: a fixed random one (uniform positions, random normals, fluxes over 12 decades) and
the Cornell box (64² lightmap, 6 x 256² light images). Per kernel: the best of `repeats` runs (kernels alternating),
pairs per second, the ratio to the yardstick timed in the same run (a plain float32
structure-of-arrays kernel, float32 accumulation, no blocking), and the maximum relative error
per texel against a float64 NumPy sum over a sample of receivers (the naive kernel: against
the exact one). Compilation is excluded (one warm-up call each).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import baker  # noqa: E402
from baker.gather import _naive, _pad, _soa, _soa_split, vpl_weights  # noqa: E402
from baker.kernels.gather import BLOCK, gather_physical, yardstick_float32  # noqa: E402


def float64_reference(p, n, q, m, w, a, rows):
    """DESIGN.md's sum in float64 NumPy, for receivers `rows`: (len(rows), 3)."""
    out = np.zeros((len(rows), 3))
    for i, r in enumerate(rows):
        d = q - p[r]
        d2 = np.einsum("kc,kc->k", d, d)
        dist = np.sqrt(d2)
        cos_p = np.clip(d @ n[r] / dist, 0, None)
        cos_c = np.clip(-np.einsum("kc,kc->k", m, d) / dist, 0, None)
        out[i] = (w * (cos_p * cos_c / (math.pi * (d2 + a / math.pi)))[:, None]).sum(0)
    return out


def best_time(fn, repeats):
    return best_times([fn], repeats)[0]


def best_times(fns, repeats):
    """Best wall time of each function, run round-robin so machine noise falls on all alike."""
    for fn in fns:
        fn()  # warm-up: compile or load the cached kernel
    best = [math.inf] * len(fns)
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            start = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - start)
    return best


def run_case(name, p, n, q, m, w, a, repeats, naive=None):
    """Time yardstick and exact kernels on one case (coordinates already normalized)."""
    padded = -len(q) % BLOCK
    receivers = _soa(p) + _soa(n)
    emitters = _soa(q, padded) + _soa(m, padded) + _soa(w, padded)
    # The exact kernel takes each coordinate as two floats (high part, remainder).
    split_receivers = _soa_split(p) + _soa(n)
    split_emitters = _soa_split(q, padded) + _soa(m, padded) + _soa(w, padded)
    area = _pad(a / math.pi, padded)
    pairs = len(p) * len(q)
    out32 = np.zeros((len(p), 3), np.float32)
    out64 = np.zeros((len(p), 3))

    def yard():
        yardstick_float32(*receivers, *emitters, area, out32)

    def exact():
        out64[:] = 0
        gather_physical(*split_receivers, *split_emitters, area, out64)

    t_yard, t_exact = best_times([yard, exact], repeats)
    rows = np.linspace(0, len(p) - 1, 16).astype(int)
    ref = float64_reference(p, n, q, m, w, a, rows)
    lit = ref > 1e-12 * ref.max()
    err_exact = float(np.max(np.abs(out64[rows] - ref)[lit] / ref[lit]))
    err_yard = float(np.max(np.abs(out32[rows] - ref)[lit] / ref[lit]))
    print(f"{name:22s} {'yardstick f32':14s} {pairs / t_yard:10.3g} {1.0:7.2f} {err_yard:12.2e}")
    print(f"{name:22s} {'exact':14s} {pairs / t_exact:10.3g} {t_yard / t_exact:7.2f} {err_exact:12.2e}")
    if naive is not None:
        t_naive, pairs_naive, err_naive = naive(out64.copy())
        print(f"{name:22s} {'naive':14s} {pairs_naive / t_naive:10.3g} {t_yard * pairs_naive / pairs / t_naive:7.2f} "
              f"{err_naive:12.2e}  (vs exact)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--receivers", type=int, default=2048)
    parser.add_argument("--vpls", type=int, default=1 << 20)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(f"cores: {os.cpu_count()}   block: {BLOCK} VPLs")
    print(f"{'case':22s} {'kernel':14s} {'pairs/s':>10s} {'x yard':>7s} {'max rel err':>12s}")

    rng = np.random.default_rng(0)
    p = rng.uniform(-0.5, 0.5, (args.receivers, 3))
    n = rng.normal(size=(args.receivers, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    q = rng.uniform(-0.5, 0.5, (args.vpls, 3))
    m = rng.normal(size=(args.vpls, 3))
    m /= np.linalg.norm(m, axis=1, keepdims=True)
    w = 10.0 ** rng.uniform(-6, 6, (args.vpls, 3))
    a = rng.uniform(1e-8, 1e-5, args.vpls)
    run_case("random", p, n, q, m, w, a, args.repeats)

    options = baker.BakeOptions(resolution=64, light_resolution=256, bounces=2)
    result = baker.bake(ROOT / "assets" / "cornell_box.glb", options)
    gb, texels = result.light_gbuffers, result.texels
    weight = vpl_weights(gb, result.lights, options)
    keep = weight.max(1) > 0
    bounds = result.scene.bounds
    centre, size = 0.5 * (bounds[0] + bounds[1]), result.scene.extent
    cp = (texels.position - centre) / size
    cq = (gb.vpls.position[keep] - centre) / size
    ca = gb.vpls.area[keep] / size**2

    def naive(exact_out):
        out = np.zeros((texels.count, 3))

        def call():
            out[:] = 0
            _naive(texels.position, texels.normal, gb, weight, options, out)

        t = best_time(call, 1)
        exact_world = exact_out / size**2
        lit = exact_world > 1e-12 * exact_world.max()
        return t, texels.count * gb.triangle.size, float(np.max(np.abs(out - exact_world)[lit] / exact_world[lit]))

    run_case(f"cornell {texels.count}x{int(keep.sum())}", cp, texels.normal, cq, gb.vpls.normal[keep],
             weight[keep], ca, args.repeats, naive=naive)


if __name__ == "__main__":
    main()
