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

Against the truth (issue 6): per asset, the Monte Carlo reference (`baker.reference`, on
--reference-texels random texels) gives every method's row a second error column, direct +
indirect against the reference with its noise removed. Then whole default bakes (timed warm,
light images 64² to --light-resolution, each a point of baker's curve) face the reference's
own curve (its RMS noise against its time, scaled from the sampled texels to all of them):
for each bake, how long the reference takes to reach the same error. Both curves are drawn
in `reference.png`; `--no-reference` skips all of it.

Bounces (issue 19; `--bounce-assets`, default the Cornell box and the emissive room of
assets/features, `--max-bounces`, `--only-bounces` for this part alone): one default bake of
--max-bounces bounces holds every bake of fewer (bounce k's light does not depend on the
bounces after it), so each row is the bake of N bounces: bounce N's time and share of the
light, its gather's error against the exact sum (measured on 256 texels, its certified bound
beside it), the whole lightmap's error against the Monte Carlo reference of N bounces (the
bake's own error) and against the reference of the most bounces (what stopping at N leaves
out, too), each with the reference's noise removed; then the bake with --bounces auto.
The sky (issue 17): scenes without lights, written into --out (a closed box with a hole in its
roof and a block under it; a courtyard of walls, a table and boxes on a ground), baked under
the uniform sky at every --sky-views K (whole default bakes, warm), each against the Monte
Carlo reference of the sky itself (its rays that escape pick up the sky's radiance): error
(noise removed) against seconds, beside the error of the direct sky light that the bake
measures itself (its K views against 4096) and the sizes K sets: light G-buffer images,
VPLs before and after the sky's merge, tree nodes, rays. One more row per scene bakes the
largest K without the merge (sky views keeping every pixel as a VPL, one quad-tree per view),
to show what the merge saves. `--sky-assets a.glb ...` adds assets of one's own (without
lights, as the default sky bakes them) after the scenes. `sky.md` and `sky.png`; `--no-sky`
skips it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import baker  # noqa: E402
from baker.gather import indirect_light  # noqa: E402
from baker.reference import compare, reference  # noqa: E402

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


def measure(result, options, reference, occluder=None, ref=None):
    """Run one method on a bake's G-buffers: (seconds, metrics dict); with `ref` (a Monte
    Carlo reference) also the bake's error against it (direct + this indirect)."""
    run = (result.texels, result.light_gbuffers, result.lights, options, result.scene.bounds)
    indirect_light(*run, occluder=occluder)  # warm
    start = time.perf_counter()
    second = indirect_light(*run, occluder=occluder)
    got, bound, info = second.irradiance, second.bound, second.info
    seconds = time.perf_counter() - start
    value = reference.sum(1)
    lit = value > 1e-3 * value.max()
    relative = np.abs(got.sum(1) - value)[lit] / value[lit]
    return seconds, {
        "rmse": float(np.sqrt(np.mean(relative**2))),
        "max": float(relative.max()),
        "max_bound": float((bound[lit] / np.maximum(second.unoccluded[lit], 1e-300)).max()),
        "chosen": info["method"],
        "rays": info.get("visibility", {}).get("rays", 0),
        "ray_seconds": info.get("visibility", {}).get("ray_seconds", 0.0),
        **({} if ref is None else
           {"vs_reference": compare(result, ref, result.direct + got)["relative_rmse_noise_removed"]}),
    }


def run_asset(path, args):
    options = baker.BakeOptions(resolution=args.resolution, light_resolution=args.light_resolution, gather="exact",
                                indirect_visibility="none")
    result = baker.bake(path, options)
    occluder = occluder_of(result) if any("embree" in name for name in args.methods) else None
    ref = None if args.no_reference else reference(result, noise=0.0, max_samples=args.reference_samples,
                                                   texels=args.reference_texels)
    rows = []
    for name in args.methods:
        seconds, metrics = measure(result, dataclasses.replace(options, **METHODS[name]), result.indirect, occluder,
                                   ref)
        if "embree" in name:
            metrics["plain_rays_per_s"] = plain_rays_per_second(occluder, result)
        rows.append({"asset": path.name, "method": name, "seconds": seconds, **metrics})
        print(f"  {path.name:18s} {name:10s} {seconds:9.3f} s  rmse {metrics['rmse']:9.2e}  "
              f"max {metrics['max']:9.2e}", file=sys.stderr, flush=True)
    truth = None if ref is None else against_reference(path, args, result, ref)
    return rows, len(result.light_gbuffers.vpls.view), result.texels.count, truth


def against_reference(path, args, result, ref):
    """Default bakes at light resolutions 64..args.light_resolution, timed warm, and their
    error against the reference; the reference's curve; how much sooner each bake gets there."""
    scale = result.texels.count / len(ref.rows)  # the reference's time is per texel
    curve = [(h["seconds"] * scale, h["noise_rms"], h["samples"]) for h in ref.history if h["noise_rms"] > 0]
    bakes = []
    light = 64
    while light <= args.light_resolution:
        options = baker.BakeOptions(resolution=args.resolution, light_resolution=light)
        baker.bake(path, options)  # warm
        start = time.perf_counter()
        bake = baker.bake(path, options)
        seconds = time.perf_counter() - start
        error = compare(bake, ref)["relative_rmse_noise_removed"]
        reach, extrapolated = seconds_to_reach(curve, error)
        bakes.append({"light_resolution": light, "seconds": seconds, "error": error,
                      "reference_seconds": reach, "extrapolated": bool(extrapolated), "sooner": reach / seconds})
        print(f"  {path.name:18s} default bake, light {light:4d}: {seconds:7.2f} s, error {error:.2e}; reference "
              f"{reach:9.1f} s{' (extrapolated)' if extrapolated else ''}", file=sys.stderr, flush=True)
        light *= 2
    return {"asset": path.name, "texels": int(result.texels.count), "reference_texels": len(ref.rows),
            "reference_samples": ref.samples, "reference_seconds_sampled": ref.seconds,
            "reference_noise_rms": ref.history[-1]["noise_rms"], "curve": curve, "bakes": bakes}


def seconds_to_reach(curve, error):
    """The reference's time (all texels) to an RMS noise of `error`: interpolated in log-log
    along its curve, or beyond its last point with noise ~ 1 / sqrt(time) (then flagged)."""
    times, noise = np.array([c[0] for c in curve]), np.array([c[1] for c in curve])  # (seconds, noise, samples)
    if error >= noise[0]:
        return float(times[0] * (noise[0] / error) ** 2), error > noise[0]
    if error >= noise[-1]:
        return float(np.exp(np.interp(-np.log(error), -np.log(noise), np.log(times)))), False
    return float(times[-1] * (noise[-1] / error) ** 2), True


def scaling(path, args, repeats=5):
    """Tree at 1% with light images of R and 2R (4x the VPLs): the exact sum's seconds once
    each, the tree's best of `repeats` runs taken in turn on the two bakes (the machine's
    load drifts; side by side, both see the same)."""
    runs = []
    for light_resolution in (args.light_resolution, 2 * args.light_resolution):
        options = baker.BakeOptions(resolution=args.resolution, light_resolution=light_resolution, gather="exact",
                                    indirect_visibility="none")
        result = baker.bake(path, options)
        exact_seconds, _ = measure(result, options, result.indirect)
        runs.append((result, dataclasses.replace(options, **METHODS["tree 1%"]), exact_seconds))
    best = [math.inf, math.inf]
    for _ in range(repeats):
        for i, (result, options, _) in enumerate(runs):
            best[i] = min(best[i], measure(result, options, result.indirect)[0])
    return [{"light_resolution": options.light_resolution, "vpls": int(len(result.light_gbuffers.vpls.view)),
             "tree_seconds": seconds, "exact_seconds": exact_seconds, "repeats": repeats,
             "rmse": measure(result, options, result.indirect)[1]["rmse"]}
            for (result, options, exact_seconds), seconds in zip(runs, best)]


def bounce_rows(path, args) -> dict:
    """The bounces of one asset (see the module): a row per N up to args.max_bounces, and auto."""
    options = baker.BakeOptions(resolution=args.resolution, light_resolution=args.light_resolution,
                                bounces=args.max_bounces)
    baker.bake(path, dataclasses.replace(options, bounces=3))  # warm: every kernel compiled
    start = time.perf_counter()
    result = baker.bake(path, options)
    seconds = time.perf_counter() - start
    auto_options = dataclasses.replace(options, bounces="auto")
    start = time.perf_counter()
    auto = baker.bake(path, auto_options)
    auto_seconds = time.perf_counter() - start
    most = max(args.max_bounces, auto.report["bounces"]["done"])
    refs = {n: reference(result, noise=0.0, max_samples=args.bounce_reference_samples,
                         texels=args.bounce_reference_texels, bounces=n) for n in sorted({*range(1, args.max_bounces + 1),
                                                                                          most})}
    per_bounce = result.report["bounces"]["per_bounce"]
    stages = {k: v for k, v in result.report["timings_s"].items() if k not in ("emission", "indirect", "bounces")}
    before = sum(stages.values())  # every stage but the bounces' gathers (load, unwrap, G-buffers, direct, dilate)
    rows, elapsed = [], before
    for n in range(1, args.max_bounces + 1):
        light = sum((entry.irradiance for entry in result.bounces if entry.bounce <= n), np.zeros_like(result.direct))
        mine = [row for row in per_bounce if row["bounce"] == n]
        took = sum(row["seconds"] + row.get("carried_seconds", 0.0) for row in mine if row["source"] != "punctual "
                   "lights")
        elapsed += took
        gathers = [row for row in mine if row["source"] != "punctual lights"]
        measured = [(_gather_error(result, row) or {}) for row in gathers]
        rows.append({"bounces": n, "bounce_seconds": took, "seconds": elapsed,
                     "share": sum(row["share"] for row in mine),
                     "gather_rmse": max((m.get("rmse_relative", 0.0) for m in measured), default=0.0),
                     "bound_mean": max((_bound(result, row) for row in gathers), default=0.0),
                     "vs_reference": compare(result, refs[n], light)["relative_rmse_noise_removed"],
                     "vs_most": compare(result, refs[most], light)["relative_rmse_noise_removed"],
                     "reference_noise": compare(result, refs[n], light)["reference_noise_rms"]})
        print(f"  {path.name:18s} {n} bounces: bounce {took:7.2f} s, share {rows[-1]['share']:.3f}, vs ref(N) "
              f"{rows[-1]['vs_reference']:.2e}, vs ref({most}) {rows[-1]['vs_most']:.2e}", file=sys.stderr, flush=True)
    automatic = {"bounces": auto.report["bounces"]["done"], "seconds": auto_seconds,
                 "stopped": auto.report["bounces"]["stopped"],
                 "vs_most": compare(auto, refs[most])["relative_rmse_noise_removed"]}
    return {"asset": path.name, "texels": int(result.texels.count), "whole_seconds": seconds, "most": most,
            "reference_texels": len(refs[most].rows), "reference_samples": refs[most].samples, "rows": rows,
            "auto": automatic}


def _gather_error(result, row):
    """A bounce's gather measured against the exact sum (the report's approximation_measured)."""
    if row["bounce"] == 2:
        return result.report["second_bounce"]["error"].get("approximation_measured")
    return row.get("error", {}).get("approximation_measured")


def _bound(result, row) -> float:
    """A bounce's mean certified bound relative to its unoccluded light (0: exact)."""
    error = result.report["second_bounce"]["error"] if row["bounce"] == 2 else row.get("error", {})
    return error.get("certified", {}).get("mean_relative", 0.0)


def bounce_markdown(tables) -> str:
    lines = []
    for t in tables:
        lines += ["", f"{t['asset']}: bounces ({t['texels']} texels; one bake of {len(t['rows'])} bounces, "
                  f"{t['whole_seconds']:.1f} s warm, holds the bakes of fewer; reference: {t['reference_texels']} "
                  f"texels, {t['reference_samples']} samples, errors with its noise removed)", "",
                  f"| bounces N | bounce N seconds | bake seconds | bounce N share (of {len(t['rows'])}) | its gather vs "
                  "exact (RMSE) | its certified bound (mean) | vs reference of N | its noise (RMS) | vs reference of "
                  + str(t["most"]) + " |", "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in t["rows"]:
            lines.append(f"| {r['bounces']} | {r['bounce_seconds']:.2f} | {r['seconds']:.2f} | {r['share']:.3f} | "
                         f"{r['gather_rmse']:.2e} | {r['bound_mean']:.2f} | {r['vs_reference']:.2e} | "
                         f"{r['reference_noise']:.2e} | {r['vs_most']:.2e} |")
        a = t["auto"]
        lines += ["", f"--bounces auto: {a['bounces']} bounces in {a['seconds']:.2f} s, {a['vs_most']:.2e} against the "
                  f"reference of {t['most']} ({a['stopped']})"]
    return "\n".join(lines) + "\n"


SKY_SCENES = ("roof_hole", "courtyard")


def sky_scene(name, folder: Path) -> Path:
    """A scene without lights for the sky case: `roof_hole`, a closed 2 m box (walls 0.7)
    with a 1.2 m hole in its 0.1 m roof and a block under it; `courtyard`, a 12 m ground with an L of
    3 m walls, a table (a slab on four legs) and two boxes."""
    from baker.scene_builder import box, merge, part, quad, room_with_roof_hole, write_scene

    if name == "roof_hole":
        room, roof = room_with_roof_hole(2.0, 1.2, 0.1)
        parts = [part("room", room, (0.7, 0.7, 0.7)), part("roof", roof, (0.7, 0.7, 0.7)),
                 part("block", box((0.4, 0, 0.9), (1.0, 0.6, 1.5)), (0.6, 0.5, 0.4))]
    else:
        parts = [part("ground", quad((-6, 0, 6), (12, 0, 0), (0, 0, -12)), (0.5, 0.5, 0.5)),
                 part("wall_a", box((-4, 0, -4), (4, 3, -3.6)), (0.7, 0.65, 0.6)),
                 part("wall_b", box((-4, 0, -3.6), (-3.6, 3, 3)), (0.7, 0.65, 0.6)),
                 part("table", merge([box((-0.8, 0.9, -0.8), (0.8, 1.0, 0.8))] +
                                     [box((x, 0, z), (x + 0.1, 0.9, z + 0.1)) for x in (-0.7, 0.6) for z in (-0.7, 0.6)]),
                      (0.6, 0.4, 0.25)),
                 part("crate", box((1.5, 0, 1.5), (2.3, 0.8, 2.3)), (0.55, 0.55, 0.7)),
                 part("crate_small", box((-3.5, 0, 1.0), (-2.9, 0.6, 1.6)), (0.7, 0.55, 0.5))]
    return write_scene(folder / f"sky_{name}.glb", parts, [])


def sky_case(name, args, path: Path | None = None) -> dict:
    """Whole bakes of a sky scene (or of the asset at `path`, named `name`) at every K of
    args.sky_views, warm, against one reference."""
    import resource

    import baker.gather
    import baker.light_gbuffer

    path = path or sky_scene(name, args.out)
    options = baker.BakeOptions(resolution=args.resolution, light_resolution=args.light_resolution, sky="uniform")
    first = baker.bake(path, dataclasses.replace(options, sky_views=min(args.sky_views)))  # compiles the kernels
    ref = reference(first, noise=0.0, max_samples=args.reference_samples, texels=args.reference_texels)
    rows = []

    def run(views, label):
        o = dataclasses.replace(options, sky_views=views)
        start = time.perf_counter()
        bake = baker.bake(path, o)
        seconds = time.perf_counter() - start
        comparison = compare(bake, ref)
        second = bake.report["second_bounce"]
        gbuffers = bake.light_gbuffers
        row = {"scene": name, "views": views, "variant": label, "seconds": seconds,
               "second_bounce_seconds": bake.report["timings_s"].get("indirect", 0.0),
               "light_gbuffers_seconds": bake.report["timings_s"]["light_gbuffers"],
               "direct_seconds": bake.report["timings_s"]["direct"],
               "error": comparison["relative_rmse_noise_removed"], "error_p95": comparison["relative_error_p95"],
               "direct_error_measured": bake.report["sky"]["error"]["texels"]["rmse_relative"],
               "image_mib": (gbuffers.distance.nbytes + gbuffers.triangle.nbytes) / 2**20,
               "vpls": int(len(gbuffers.vpls.view)), "vpls_merged": second.get("sky_vpls", {}).get("merged_into"),
               "tree_nodes": second.get("tree", {}).get("nodes", 0), "rays": second.get("visibility", {}).get("rays", 0),
               "method": second["method"], "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
        rows.append(row)
        print(f"  sky {name:10s} K {views:4d} {label:9s} {seconds:7.2f} s (second bounce {row['second_bounce_seconds']:.2f} "
              f"s), error {row['error']:.2e}, direct error {row['direct_error_measured']:.2e}, VPLs {row['vpls']} -> "
              f"{row['vpls_merged']}, nodes {row['tree_nodes']}", file=sys.stderr, flush=True)

    for views in args.sky_views:
        run(views, "merged")
    if not args.no_sky_unmerged:
        # The same bake with every sky view's pixels as VPLs of its own quad-tree, as a punctual light's.
        merge, sampled = baker.gather.merge_sky_vpls, baker.light_gbuffer.sampled_sky_views
        baker.gather.merge_sky_vpls = lambda *arrays, **_: (arrays[:7], 0)
        baker.light_gbuffer.sampled_sky_views = lambda views, *_: views
        try:
            run(max(args.sky_views), "per view")
        finally:
            baker.gather.merge_sky_vpls, baker.light_gbuffer.sampled_sky_views = merge, sampled
    return {"scene": name, "texels": int(first.texels.count), "reference_texels": len(ref.rows),
            "reference_samples": ref.samples, "reference_noise_rms": ref.history[-1]["noise_rms"], "rows": rows}


def sky_markdown(cases, args) -> str:
    lines = [f"sky: uniform, lightmap {args.resolution}², light images {args.light_resolution}²; whole default bakes "
             "(warm); error: direct + indirect against the Monte Carlo reference of the sky itself, its noise removed; "
             "direct error: the bake's own measure of its K views against 4096 (sky.error.texels)", "",
             "| scene | K | sky VPLs | seconds | second bounce s | light G-buffers s | direct s | error | p95 | direct error | "
             "images MiB | VPLs | merged | tree nodes | rays |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for case in cases:
        for r in case["rows"]:
            lines.append(f"| {r['scene']} | {r['views']} | {r['variant']} | {r['seconds']:.2f} | "
                         f"{r['second_bounce_seconds']:.2f} | {r['light_gbuffers_seconds']:.2f} | "
                         f"{r['direct_seconds']:.2f} | {r['error']:.2e} | {r['error_p95']:.2e} | "
                         f"{r['direct_error_measured']:.2e} | {r['image_mib']:.0f} | {r['vpls']} | "
                         f"{r['vpls_merged'] if r['vpls_merged'] is not None else '-'} | {r['tree_nodes']} | {r['rays']} |")
        lines.append(f"| {case['scene']}: reference {case['reference_texels']} of {case['texels']} texels, "
                     f"{case['reference_samples']} samples, RMS noise {case['reference_noise_rms']:.1e} |||||||||||||||")
    return "\n".join(lines) + "\n"


def plot_sky(cases, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(cases), figsize=(4.5 * len(cases), 4), squeeze=False)
    for ax, case in zip(axes[0], cases):
        rows = [r for r in case["rows"] if r["variant"] == "merged"]
        ax.loglog([r["seconds"] for r in rows], [max(r["error"], 1e-9) for r in rows], "o-", label="vs reference")
        ax.loglog([r["seconds"] for r in rows], [max(r["direct_error_measured"], 1e-9) for r in rows], "s--",
                  label="direct sky, K vs 4096 views")
        for r in rows:
            ax.annotate(f"K={r['views']}", (r["seconds"], max(r["error"], 1e-9)), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")
        ax.set_title(f"sky: {case['scene']}")
        ax.set_xlabel("whole bake seconds")
        ax.set_ylabel("relative RMSE")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def markdown(rows, sizes, scaling_rows, truths, args) -> str:
    exact = {r["asset"]: r["seconds"] for r in rows if r["method"] == "exact"}
    lines = [f"lightmap {args.resolution}², light images {args.light_resolution}² per view; error vs the exact "
             "gather over texels with indirect light; vs reference: direct + indirect against the Monte Carlo "
             "reference, its noise removed", "",
             "| asset | texels x VPLs | method | seconds | x exact | rel. RMSE | max rel. err | max bound | chose "
             "| vs reference |",
             "|---|---|---|---:|---:|---:|---:|---:|---|---:|"]
    for r in rows:
        speed = exact[r["asset"]] / r["seconds"] if r["asset"] in exact else float("nan")
        texels, vpls = sizes[r["asset"]]
        truth = f"{r['vs_reference']:.2e}" if "vs_reference" in r else "-"
        lines.append(f"| {r['asset']} | {texels} x {vpls} | {r['method']} | {r['seconds']:.3f} | {speed:.1f} | "
                     f"{r['rmse']:.2e} | {r['max']:.2e} | {r['max_bound']:.2e} | {r['chosen']} | {truth} |")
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
        lines += ["", f"tree 1% with 4x the VPLs ({a['vpls']} -> {b['vpls']}; best of {a['repeats']}, in turn): time x "
                  f"{b['tree_seconds'] / a['tree_seconds']:.2f} (exact x {b['exact_seconds'] / a['exact_seconds']:.2f}); "
                  f"RMSE {a['rmse']:.2e} -> {b['rmse']:.2e}"]
    for t in truths:
        lines += ["", f"{t['asset']}: whole default bakes (warm) against the reference ({t['reference_texels']} of "
                  f"{t['texels']} texels, {t['reference_samples']} samples each, {t['reference_seconds_sampled']:.1f} s; "
                  f"RMS noise {t['reference_noise_rms']:.2e}); reference seconds scaled to all texels", "",
                  "| light images | bake seconds | error vs reference | reference seconds to that error | "
                  "x sooner |", "|---:|---:|---:|---:|---:|"]
        for b in t["bakes"]:
            mark = " (extrapolated)" if b["extrapolated"] else ""
            lines.append(f"| {b['light_resolution']}² | {b['seconds']:.2f} | {b['error']:.2e} | "
                         f"{b['reference_seconds']:.1f}{mark} | {b['sooner']:.1f} |")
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


def plot_truth(truths, path):
    """Error against the truth over time: baker's default bakes and the reference's curve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(truths), figsize=(4.5 * len(truths), 4), squeeze=False)
    for ax, t in zip(axes[0], truths):
        times, noise, samples = zip(*t["curve"])
        ax.loglog(times, noise, "-", color="tab:gray", label="reference (RMS noise, all texels)")
        for k in sorted({0, len(times) // 4, len(times) // 2, len(times) - 1}):  # its samples per texel
            ax.annotate(f"{samples[k]} spp", (times[k], noise[k]), fontsize=6, color="tab:gray", xytext=(3, -9),
                        textcoords="offset points")
        bakes = t["bakes"]
        ax.loglog([b["seconds"] for b in bakes], [max(b["error"], 1e-9) for b in bakes], "o-", color="tab:red",
                  label="baker, default, light 64²..")
        for b in bakes:
            ax.annotate(f"{b['light_resolution']}²", (b["seconds"], max(b["error"], 1e-9)), fontsize=7,
                        xytext=(3, 3), textcoords="offset points")
        ax.set_title(t["asset"])
        ax.set_xlabel("seconds (whole bake / reference)")
        ax.set_ylabel("relative RMSE against the truth")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--light-resolution", type=int, default=128)
    parser.add_argument("--assets", nargs="*", default=None)
    parser.add_argument("--methods", nargs="*", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--no-scaling", action="store_true", help="skip the 4x-VPL timing")
    parser.add_argument("--no-reference", action="store_true", help="skip the Monte Carlo reference and its curve")
    parser.add_argument("--reference-texels", type=int, default=4096)
    parser.add_argument("--reference-samples", type=int, default=4096)
    parser.add_argument("--bounce-assets", nargs="*", default=[str(ROOT / "assets" / "cornell_box.glb"),
                                                                   str(ROOT / "assets" / "features" / "emissive_room.glb")])
    parser.add_argument("--max-bounces", type=int, default=6)
    parser.add_argument("--bounce-reference-texels", type=int, default=500)
    parser.add_argument("--bounce-reference-samples", type=int, default=2048)
    parser.add_argument("--only-bounces", action="store_true", help="the bounces' table alone")
    parser.add_argument("--sky-views", type=int, nargs="*", default=[2, 4, 8, 16, 32, 64, 128, 256])
    parser.add_argument("--sky-scenes", nargs="*", default=list(SKY_SCENES), choices=SKY_SCENES)
    parser.add_argument("--sky-assets", nargs="*", type=Path, default=[],
                        help="assets (without lights) baked in the sky case too, after the scenes")
    parser.add_argument("--no-sky", action="store_true", help="skip the sky case")
    parser.add_argument("--no-sky-unmerged", action="store_true", help="skip the sky bake without the VPL merge")
    parser.add_argument("--only-sky", action="store_true", help="the sky case alone")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "error_vs_time")
    args = parser.parse_args()
    assets = [Path(a) for a in args.assets] if args.assets else sorted((ROOT / "assets").glob("*.glb"))
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.only_sky:
        bounce_tables = [bounce_rows(Path(a), args) for a in args.bounce_assets]
        bounce_table = bounce_markdown(bounce_tables)
        (args.out / "bounces.md").write_text(bounce_table)
        (args.out / "bounces.json").write_text(json.dumps(bounce_tables, indent=2))
        print(bounce_table)
        if args.only_bounces:
            print(f"wrote {args.out / 'bounces.md'}, bounces.json")
            return
    if not args.no_sky:
        cases = [sky_case(name, args) for name in args.sky_scenes]
        cases += [sky_case(path.stem, args, path) for path in args.sky_assets]
        (args.out / "sky.md").write_text(sky_markdown(cases, args))
        (args.out / "sky.json").write_text(json.dumps(cases, indent=2))
        plot_sky(cases, args.out / "sky.png")
        print(sky_markdown(cases, args))
        if args.only_sky:
            return
    rows, sizes, truths = [], {}, []
    for asset in assets:
        asset_rows, vpls, texels, truth = run_asset(asset, args)
        rows += asset_rows
        sizes[asset.name] = (texels, vpls)
        truths += [truth] if truth else []
    scaling_rows = [] if args.no_scaling else scaling(assets[0], args)
    table = markdown(rows, sizes, scaling_rows, truths, args)
    (args.out / "table.md").write_text(table)
    (args.out / "results.json").write_text(json.dumps({"rows": rows, "scaling": scaling_rows, "reference": truths},
                                                      indent=2))
    plot(rows, args.out / "error_vs_time.png")
    if truths:
        plot_truth(truths, args.out / "reference.png")
    print(table)
    print(f"wrote {args.out / 'table.md'}, results.json, error_vs_time.png" + (", reference.png" if truths else ""))


if __name__ == "__main__":
    main()
