"""The light beyond the lights' direct light, bounce by bounce, every bounce through
the second bounce's gather (gather.py: the same trees, texel tiles and visibility rays).

- Bounce 1 is the light straight from its sources: the lights' (punctual lights and the sky's
  views, direct.py) and the
  emitting surfaces' (their emitter VPLs gathered, surface_vpls.py).
- Bounce 2 is the second bounce: the light images' VPLs (gather.indirect_light), joined by
  the texel VPLs of the emitted light's bounce 1.
- Bounce k + 1, k >= 2: the texel VPLs of bounce k (Φr = ρ E_k A) gathered. DESIGN.md's
  closed sphere: E = (I / R²) Σ_{k<N} ρ^k.

How many: `--bounces N` stops after bounce N. `--bounces auto` stops after the first bounce
k >= 2 whose light S_k (summed over the lightmap's texels) is under --tolerance of the
lightmap's total so far, and whose tail is under half of it: the bounces after it, were the
ratio r = S_k / S_(k-1) of its last two kept, add S_k r / (1 - r) (the first rule alone would
leave out 9x the last bounce at albedo 0.9); at the latest after MAX_AUTO_BOUNCES.

Error across bounces. Each gather's certified bound covers its own approximation of the
unoccluded light of its VPLs (but those pruned as blocked, traversal.py), its visibility
estimate its own rays. The next bounce's VPLs
carry both on: where bounce k's texels err by at most B, its texel VPLs err by at most
max(ρ) B A, and the gather being positive and linear (visibility only takes light away), the
unoccluded gather of those errors bounds what they add to bounce k + 1. That gather (one
more traversal, without rays, at CARRIED_TOLERANCE, plus its own certified bound) is each
later bounce's `carried` part; the whole's bound and estimate add every bounce's own and
carried parts, so they cover every bounce.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from .gather import SecondBounce, VplSet, gather_light
from .gbuffer import TexelGBuffer
from .options import BakeOptions
from .surface_vpls import texel_vpls

MAX_AUTO_BOUNCES = 64
# auto leaves out at most this share of --tolerance (the tail's estimate), so that what it leaves
# out and the bounces' own discretization error stay within --tolerance together (closed sphere
# at 64² texels: stopping on the whole tolerance left its texels 0.79-0.97% dark of the limit).
AUTO_TAIL_SHARE = 0.5
CARRIED_TOLERANCE = 0.1  # the carried errors' gather: its own bound is added, so any tolerance holds
_CAPPED = "auto: stopped at the most it bakes"


@dataclass(frozen=True)
class BounceLight:
    """The light of one bounce, from one kind of source, at every covered texel."""

    bounce: int  # 1: straight from the sources; k: after k - 1 reflections
    source: str  # "lights" (punctual and the sky's views), "emitting surfaces", or "reflected" for bounce 2 on
    irradiance: np.ndarray  # (N, 3) float64
    seconds: float


@dataclass(frozen=True)
class Bounces:
    """Every bounce's light but the lights' direct light, and their sum."""

    total: SecondBounce  # the sum (N, 3), its bound and visibility estimate covering every bounce
    light: tuple[BounceLight, ...]  # bounce by bounce, the direct light first
    info: dict  # the report's `bounces`


def stored_besides(direct: np.ndarray, options: BakeOptions, *gathered: np.ndarray) -> np.ndarray | None:
    """(N, 3) the light the lightmap stores besides a gather that is known before it: the direct
    light (N, 3) where --lightmap-content keeps it, and the irradiance (N, 3) of each gather
    before it; None where --tolerance-of gather asks for none, or none is stored
    (gather.IndirectPlan.known_light). One of them alone is that array itself, not a copy (a
    4096² lightmap's is 300 MB)."""
    if options.tolerance_of != "lightmap":
        return None
    parts = ([direct] if options.lightmap_content == "all" else []) + list(gathered)
    if len(parts) <= 1:
        return parts[0] if parts else None
    known = parts[0].copy()
    for irradiance in parts[1:]:
        known += irradiance
    return known


def emitted_light(texels: TexelGBuffer, emitters: VplSet, options: BakeOptions, bounds: np.ndarray,
                  progress=None, occluder=None, occluder_missing: str | None = None,
                  known_light: np.ndarray | None = None) -> SecondBounce:
    """Bounce 1 of the emitting surfaces: their emitter VPLs gathered at every texel
    (known_light: stored_besides's, the direct light)."""
    return gather_light(texels, emitters, options, bounds, progress, occluder, occluder_missing,
                        what="emitting surfaces' VPLs", known_light=known_light)


def run_bounces(texels: TexelGBuffer, direct: np.ndarray, emission: SecondBounce | None,
                second: SecondBounce | None, options: BakeOptions, bounds: np.ndarray, seconds: dict,
                occluder=None, occluder_missing: str | None = None, progress=None,
                emitters: dict | None = None) -> Bounces:
    """The bounces after the second (as many as options.bounces asks), each bounce's share,
    time and error, and their sum with emission and the second bounce (see the module).
    seconds: the times of the "direct", "emission" and "second" bounce stages; emitters: the
    emitter VPLs' counts (surface_vpls.emitter_vpls), or None where none were made."""
    light = [BounceLight(1, "lights", direct, seconds.get("direct", 0.0))]
    gathered: list[tuple[BounceLight, SecondBounce, tuple]] = []  # every gather: its light, itself, its carried part
    zero = np.zeros(texels.count)
    if emission is not None:
        gathered.append((BounceLight(1, "emitting surfaces", emission.irradiance, seconds.get("emission", 0.0)),
                         emission, (zero, zero, 0.0)))
    sums = [float(direct.sum() + (emission.irradiance.sum() if emission is not None else 0.0))]
    stop = "--bounces 1: the light straight from the lights and emitting surfaces alone" if second is None else ""
    if second is not None:
        carried = (zero, zero, 0.0) if emission is None else _carried(texels, emission, (zero, zero), options, bounds)
        gathered.append((BounceLight(2, "reflected", second.irradiance, seconds.get("second", 0.0) + carried[2]),
                         second, carried))
        sums.append(float(second.irradiance.sum()))
    bounce = 2
    while not stop:
        stop = _stop_reason(bounce, sums, options)
        if stop:
            break
        began = time.perf_counter()
        last, previous, last_carried = gathered[-1][0], gathered[-1][1], gathered[-1][2]
        known = stored_besides(direct, options, *(entry.irradiance for entry, _, _ in gathered))
        following = gather_light(texels, texel_vpls(texels, last.irradiance), options, bounds, None, occluder,
                                 occluder_missing, what=f"texels' light of bounce {bounce}", known_light=known)
        carried = _carried(texels, previous, last_carried[:2], options, bounds)
        bounce += 1
        gathered.append((BounceLight(bounce, "reflected", following.irradiance, time.perf_counter() - began),
                         following, carried))
        sums.append(float(following.irradiance.sum()))
        if progress is not None:
            progress(min(1.0, (bounce - 2) / max(_asked(options) - 2, 1)))
    light += [entry for entry, _, _ in gathered]
    total = _total(texels, gathered)
    return Bounces(total, tuple(light), _report(light, gathered, total, stop, options, emitters))


def _asked(options: BakeOptions) -> int:
    return MAX_AUTO_BOUNCES if options.bounces == "auto" else int(options.bounces)


def _stop_reason(bounce: int, sums: list[float], options: BakeOptions) -> str:
    """Why no bounce follows bounce `bounce` (sums: each bounce's light so far), or ""."""
    if options.bounces != "auto":
        return f"--bounces {options.bounces}" if bounce >= options.bounces else ""
    total, last = sum(sums), sums[-1]
    if last <= 0.0:
        return f"auto: bounce {bounce} carries no light"
    ratio = last / sums[-2] if sums[-2] > 0 else 0.0
    tail = last * ratio / (1.0 - ratio) if ratio < 1.0 else np.inf
    tolerance = options.tolerance
    if last < tolerance * total and tail < AUTO_TAIL_SHARE * tolerance * total:
        return (f"auto: bounce {bounce} added {last / total:.3g} of the light and the bounces after it would add "
                f"about {tail / total:.3g} (its ratio to bounce {bounce - 1}, {ratio:.3g}, kept): under "
                f"--tolerance {tolerance:g} and half of it")
    if bounce >= MAX_AUTO_BOUNCES:
        return (f"{_CAPPED}, {MAX_AUTO_BOUNCES} bounces, with bounce {bounce} still adding "
                f"{last / total:.3g} of the light (albedo near 1 in a closed scene?)")
    return ""


def _carried(texels: TexelGBuffer, source: SecondBounce, source_carried: tuple, options: BakeOptions,
             bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(bound (N,), visibility estimate (N,), seconds): what the errors of the bounce `source`
    (its own and what it carried, `source_carried`) add to the bounce its texels send on."""
    bound = source.bound + source_carried[0]
    estimate = source.visibility_error + source_carried[1]
    if not (bound.any() or estimate.any()):
        return np.zeros(texels.count), np.zeros(texels.count), 0.0
    began = time.perf_counter()
    carried = np.zeros((texels.count, 3))
    carried[:, 0], carried[:, 1] = bound, estimate
    vpls = texel_vpls(dataclasses.replace(texels, albedo=np.repeat(texels.reflectance.max(axis=1, keepdims=True), 3,
                                                                   axis=1), opacity=None), carried)
    settings = dataclasses.replace(options, gather="auto", tolerance=CARRIED_TOLERANCE, indirect_visibility="none")
    errors = gather_light(texels, vpls, settings, bounds, what="texels' errors")
    return errors.irradiance[:, 0] + errors.bound, errors.irradiance[:, 1], time.perf_counter() - began


def _total(texels: TexelGBuffer, gathered) -> SecondBounce:
    """The sum of every gathered bounce, with every bound and estimate, own and carried. A lone
    gather that carried nothing (the second bounce alone) is the sum itself: its arrays, uncopied."""
    floor = sum(own.info.get("tolerance_floor_irradiance", 0.0) for _, own, _ in gathered)
    rays = any(own.info.get("visibility", {}).get("mode") == "embree" for _, own, _ in gathered)
    info = {"tolerance_floor_irradiance": floor, "visibility": {"mode": "embree" if rays else "none"}}
    if len(gathered) == 1:
        _, own, (carried_bound, carried_estimate, _) = gathered[0]
        if not (carried_bound.any() or carried_estimate.any()):
            return SecondBounce(own.irradiance, own.bound, own.unoccluded, own.visibility_error, info)
    n = texels.count
    irradiance, bound, unoccluded, estimate = np.zeros((n, 3)), np.zeros(n), np.zeros(n), np.zeros(n)
    for _, own, (carried_bound, carried_estimate, _) in gathered:
        irradiance += own.irradiance
        bound += own.bound
        bound += carried_bound
        unoccluded += own.unoccluded
        estimate += own.visibility_error
        estimate += carried_estimate
    return SecondBounce(irradiance, bound, unoccluded, estimate, info)


def _report(light, gathered, total: SecondBounce, stop: str, options: BakeOptions, emitters: dict | None) -> dict:
    """The report's `bounces`: each bounce's share of the light, time and error; why they stopped."""
    every = sum(float(entry.irradiance.sum()) for entry in light)
    rows = [{"bounce": 1, "source": "lights", "share": _share(light[0].irradiance, every),
             "seconds": round(light[0].seconds, 4)}]
    for entry, own, (carried_bound, carried_estimate, carried_seconds) in gathered:
        row = {"bounce": entry.bounce, "source": entry.source,
               "share": _share(entry.irradiance, every), "seconds": round(entry.seconds, 4),
               "vpls": own.info.get("vpls_used", 0), "method": own.info.get("method", ""),
               "visibility": own.info.get("visibility", {}).get("mode", "none")}
        if "skipped" in own.info:
            row["skipped"] = own.info["skipped"]
        elif entry.bounce > 2 or entry.source == "emitting surfaces":
            row["error"] = error_report(own)  # the second bounce's is the report's second_bounce.error
        if carried_bound.any() or carried_estimate.any():
            carried = SecondBounce(np.zeros_like(own.irradiance), carried_bound, own.unoccluded, carried_estimate,
                                   {"visibility": own.info.get("visibility", {})})
            row["carried_error"] = _relative_summary(carried)
            row["carried_seconds"] = round(carried_seconds, 4)
        rows.append(row)
    done = max(entry.bounce for entry in light)
    report = {"asked": options.bounces, "done": done, "stopped": stop, "capped": stop.startswith(_CAPPED),
              "per_bounce": rows,
              "error": dict(error_report(total), covers=(
                  "every bounce after the direct light: each gather's own certified bound and visibility estimate, "
                  "and what the errors of the bounce before it carried into its VPLs (bounces.py)"))}
    if emitters is not None:
        report["emitters"] = emitters
    return report


def _share(irradiance: np.ndarray, every: float) -> float:
    return float(irradiance.sum() / every) if every > 0 else 0.0


def _relative_summary(second: SecondBounce) -> dict:
    """Mean and largest relative values of a carried bound and estimate, over the texels with light."""
    lit = second.unoccluded > 0
    bound = second.bound[lit] / second.unoccluded[lit]
    estimate = second.visibility_error[lit] / second.unoccluded[lit]
    return {"relative_to": "each texel's unoccluded light of this bounce",
            "bound_mean_relative": float(bound.mean()) if bound.size else 0.0,
            "bound_max_relative": float(bound.max()) if bound.size else 0.0,
            "visibility_estimate_mean_relative": float(estimate.mean()) if estimate.size else 0.0}


def _spread(relative: np.ndarray, which: tuple[str, ...]) -> dict:
    """{"<which>_relative": value} of relative errors (n,): their mean, 95th percentile, max (0 for none)."""
    reduce = {"mean": np.mean, "p95": lambda v: np.quantile(v, 0.95), "max": np.max}
    return {f"{name}_relative": float(reduce[name](relative)) if relative.size else 0.0 for name in which}


def error_report(second: SecondBounce) -> dict:
    """What is known of a gather's error, per texel: certified, the tree's approximation
    relative to the unoccluded sum it bounds (and that approximation's error measured on a
    sample of texels); estimated, visibility's, relative to the (visible) light. Texels without
    light are left out of both; texels darker than the tree's tolerance floor, which it holds to
    the floor absolutely, are counted apart."""
    unoccluded, bound = second.unoccluded, second.bound
    floor = second.info.get("tolerance_floor_irradiance", 0.0)
    above = unoccluded > max(floor, 0.0)
    relative = bound[above] / unoccluded[above]
    below = (unoccluded > 0) & ~above
    certified = {
        "covers": "the tree gather's approximation of the unoccluded light of its VPLs (no visibility; with rays, "
                  "but those of the nodes pruned from a tile's cut as blocked, second_bounce.visibility.pruned_*, "
                  "whose light is in visibility_estimate alone): the sum "
                  "of the intervals of every node it approximated, in exact arithmetic (the float32 evaluation adds "
                  "its rounding, measured under 1e-5 of a texel's value); a worst case for every gathered texel "
                  "(texels interpolated from their neighbours, second_bounce.receivers, carry their neighbours' "
                  "mean, not a bound of the interpolation): approximation_measured is the error itself on a "
                  "sample of texels, interpolated ones among them",
        "relative_to": "each texel's unoccluded light of the gather",
        **_spread(relative, ("mean", "p95", "max")),
        "texels_with_approximation": int((bound > 0).sum()),
    }
    if below.any():
        certified["texels_below_floor"] = int(below.sum())
        certified["max_below_floor_relative_to_floor"] = float(bound[below].max() / floor)
    report = {"certified": certified}
    if "approximation_measured" in second.info:
        report["approximation_measured"] = second.info["approximation_measured"]
    visible = second.irradiance.sum(axis=1)
    seen = visible > 0
    if second.info.get("visibility", {}).get("mode") == "embree":
        relative = second.visibility_error[seen] / np.maximum(visible[seen], floor)
        report["visibility_estimate"] = {
            "covers": "the visibility rays' error, estimated (not certified): where a tile's probe rays agree "
                      "on a node, the share of its light they may misjudge, from how many of the tile's nodes its "
                      "texels see in different shares; where they disagree, the expected squared error of each "
                      "texel's share of rays; both scaled to what a traced sample of the bake measured",
            "relative_to": "each texel's light of the gather (with visibility), or the tree's tolerance floor "
                           "where that is larger",
            "texels_below_floor": int((seen & (visible < floor)).sum()),
            **_spread(relative, ("mean", "p95")),
            # (a texel whose nodes were all pruned as blocked has no unoccluded light left, only an estimate)
            "texels_fully_blocked": int((((unoccluded > 0) | (second.visibility_error > 0)) & ~seen).sum()),
            "calibration": second.info["visibility"].get("estimate_calibration")}
    return report
