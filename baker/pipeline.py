"""The bake, stage by stage: `bake(path, options) -> BakeResult`, then `write_outputs`.

Each stage takes plain data and returns plain data (see each module); this file only runs
them in order, times them, reports progress through a callback, and gathers the report.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from . import __version__
from .basecolor import auto_exposure, baked_basecolor, outgoing_radiance
from .dilate import dilate
from .direct import direct_light
from .direct_sky import FINE_VIEWS, sky_direct, view_error
from .asset_warnings import (back_lit_warnings, front_only_warnings, layout_warnings, scene_warnings, warning,
                             warning_line)
from .atomic import atomic_path
from .errors import BakeError, BakeWarning, ExportError, OptionsError, SceneError, UnwrapError
from .export import (EXR_ATTRIBUTES, EXR_CONTENT, choose_exr_format, png_bytes, write_exr, write_mask_png,
                     write_preview_png, write_report)
from .bounces import BounceLight, emitted_light, error_report, run_bounces, stored_besides
from .gather import (GatherSums, IndirectPart, IndirectPlan, SecondBounce, assemble_indirect, indirect_light,
                     plan_indirect, with_measured_approximation)
from .gbuffer import TexelGBuffer, build_texel_gbuffer
from .geometry import build_soup
from .gltf_export import CONTENTS, BakedLight, baked_gltf
from .light_gbuffer import LightGBuffers, build_light_gbuffers
from .lights.sky import sky_from_options, uniform_sky
from .lights.sky_views import SkyViews, sky_views
from .lightmap_png import decode_rgbe, read_png_rgba, relative_error, rgbe_png_bytes
from .options import BakeOptions, OutputOptions
from .scene import Scene, load_scene
from .surface_vpls import emission_left_out, emits, emitter_vpls, texel_vpls
from .unwrap import Atlas, AtlasPage, unwrap
from .visibility import Occluder, embree_missing

# progress(stage, fraction of the whole bake done, message)
Progress = Callable[[str, float, str], None]


@dataclass(frozen=True)
class BakeResult:
    scene: Scene
    atlas: Atlas
    texels: TexelGBuffer
    light_gbuffers: LightGBuffers
    direct: np.ndarray  # (N, 3) float64 the lights' (punctual, the sky's views) direct irradiance per covered texel
    indirect: np.ndarray  # (N, 3) float64 the rest per covered texel: emitting surfaces' light and every bounce
    indirect_bound: np.ndarray  # (N,) float64 certified bound of the tree's approximation (channel sum), every bounce
    indirect_unoccluded: np.ndarray  # (N,) float64 the unoccluded light that bound is about (channel sum)
    visibility_error: np.ndarray  # (N,) float64 estimated error of the visibility rays (channel sum; 0 without)
    lightmap: np.ndarray  # (H, W, 3) float64 irradiance (direct + indirect, or indirect: the
    #                      options' lightmap_content), dilated into the padding
    report: dict = field(default_factory=dict)
    bounces: tuple[BounceLight, ...] = ()  # the light bounce by bounce (bounces.py), direct first
    sky: SkyViews | None = None  # the sky and its views, where one lit the bake

    @property
    def lights(self) -> tuple:
        """Every light the bake baked: the scene's, then the sky's views (light_gbuffers.per_light's order)."""
        return self.scene.lights + (self.sky.lights if self.sky is not None else ())


# Share of the bake's run time each stage usually takes, for the progress fraction.
_STAGES = (("load", 0.02), ("unwrap", 0.05), ("texel_gbuffer", 0.05), ("light_gbuffers", 0.08),
           ("direct", 0.05), ("emission", 0.1), ("indirect", 0.6), ("bounces", 0.3), ("dilate", 0.05))


class _Timer:
    """Times the stages and turns their progress into fractions of the whole bake."""

    def __init__(self, progress: Progress | None, skipped: tuple[str, ...] = ()):
        self.progress = progress
        self.timings: dict[str, float] = {}
        self.done = 0.0
        weights = {name: w for name, w in _STAGES if name not in skipped}
        self.weights = {name: w / sum(weights.values()) for name, w in weights.items()}

    def skip(self, name: str) -> None:
        """Stage `name` will not run after all: the stages still to run share its weight."""
        weight = self.weights.pop(name, 0.0)
        left = sum(w for stage, w in self.weights.items() if stage not in self.timings)
        if weight and left > 0:
            for stage in self.weights:
                if stage not in self.timings:
                    self.weights[stage] *= (left + weight) / left

    @contextlib.contextmanager
    def stage(self, name: str):
        """Time the stage `name`; yields a callable taking the stage's own fraction done."""
        start = time.perf_counter()
        weight = self.weights.get(name, 0.0)
        self._say(name, self.done, "started")
        yield lambda fraction: self._say(name, self.done + weight * fraction, f"{fraction:.0%}")
        elapsed = time.perf_counter() - start
        self.timings[name] = round(elapsed, 4)
        self.done += weight
        self._say(name, min(self.done, 1.0), f"done in {elapsed:.2f} s")

    def _say(self, name: str, fraction: float, message: str) -> None:
        if self.progress:
            self.progress(name, fraction, message)


def bake(path: str | Path, options: BakeOptions = BakeOptions(), lights_file: str | Path | None = None,
         progress: Progress | None = None, extra_lights=()) -> BakeResult:
    """Bake the asset at `path` into a lightmap of direct light plus, with options.bounces, the
    indirect light of every bounce asked for (bounces.py), emitting surfaces' light included.

    Lights from `lights_file` (JSON, see lights.load_lights_file) and `extra_lights` (its
    "lights" entries as plain data) are added to the asset's own."""
    options = options.validated()
    timer = _Timer(progress, skipped=_skipped_stages(options))
    prepared, occluder, occluder_missing = _up_to_second_bounce(path, options, lights_file, extra_lights, timer)
    second = None
    if options.bounces != 1:
        with timer.stage("indirect") as stage_progress:
            second = indirect_light(prepared.texels, prepared.light_gbuffers, prepared.lights, options,
                                    prepared.scene.bounds, progress=stage_progress, occluder=occluder,
                                    occluder_missing=occluder_missing, surface_vpls=_emitted_texel_vpls(prepared),
                                    known_light=_known_before_second(prepared))
    return _finished(prepared, second, timer, occluder, occluder_missing)


def _known_before_second(prepared: "PreparedBake") -> np.ndarray | None:
    """What the lightmap stores besides the second bounce, known before it (bounces.stored_besides)."""
    emission = () if prepared.emission is None else (prepared.emission.irradiance,)
    return stored_besides(prepared.direct, prepared.options, *emission)


def _skipped_stages(options: BakeOptions) -> tuple[str, ...]:
    """Stages a bake with these options never runs, for the progress fraction."""
    return (("indirect",) if options.bounces == 1 else ()) + (("bounces",) if options.bounces in (1, 2) else ())


@dataclass(frozen=True)
class PreparedBake:
    """A bake up to its second bounce, which `plan` describes (None with --bounces 1) but
    nobody has evaluated: prepare_bake makes it, the plan's parts are evaluated wherever
    (gather.evaluate_indirect), and finish_bake makes the BakeResult of them, identical to
    bake()'s (the bounces after the second run there, bounces.py)."""

    path: str | Path  # as bake() was given it
    options: BakeOptions
    scene: Scene
    atlas: Atlas
    texels: TexelGBuffer
    light_gbuffers: LightGBuffers
    direct: np.ndarray  # (N, 3) float64 direct irradiance per covered texel
    shadows: dict  # the report's direct_light entry
    timings: dict  # seconds per stage so far
    plan: IndirectPlan | None = None
    sky: SkyViews | None = None
    back_direct: tuple = ()  # (rows (n,), (n,) direct irradiance on the back of the double-sided texels)
    warnings: tuple = ()  # what the stages so far left out or approximated (asset_warnings.warning entries)
    emission: SecondBounce | None = None  # bounce 1 of the emitting surfaces' light; None: nothing emits
    emitters: dict | None = None  # the report's count of emitter VPLs; None where none were made
    occluder: object = None  # the visibility.Occluder the bounces after the second cast rays through, or None
    occluder_missing: str | None = None  # why there is none

    @property
    def lights(self) -> tuple:
        """The scene's lights, then the sky's views."""
        return self.scene.lights + (self.sky.lights if self.sky is not None else ())


def prepare_bake(path: str | Path, options: BakeOptions = BakeOptions(), lights_file: str | Path | None = None,
                 extra_lights=()) -> PreparedBake:
    """bake() up to its second bounce, planned (gather.plan_indirect) and not evaluated."""
    options = options.validated()
    timer = _Timer(None)
    prepared, occluder, occluder_missing = _up_to_second_bounce(path, options, lights_file, extra_lights, timer)
    if options.bounces == 1:
        return prepared
    with timer.stage("indirect"):
        plan = plan_indirect(prepared.texels, prepared.light_gbuffers, prepared.lights, options,
                             prepared.scene.bounds, occluder, occluder_missing, _emitted_texel_vpls(prepared),
                             _known_before_second(prepared))
    return dataclasses.replace(prepared, plan=plan, timings=dict(timer.timings))


def finish_bake(prepared: PreparedBake, parts: list[IndirectPart], seconds: float = 0.0,
                plan: IndirectPlan | None = None, sums: GatherSums | None = None,
                parts_count: int | None = None) -> BakeResult:
    """The BakeResult of a prepared bake whose plan was evaluated in `parts` (all of them;
    gather.indirect_parts), which took `seconds` (added to the indirect stage's time). A
    gather in rounds (gather.next_round) gives its last round's plan and parts, the sums of
    the rounds before it and the most parts a round had (parts_count)."""
    timer = _Timer(None)
    timer.timings.update(prepared.timings)
    second = None
    if prepared.plan is not None:
        plan = plan or prepared.plan
        second = with_measured_approximation(plan, assemble_indirect(plan, parts, sums))
        second.info["evaluated_in_parts"] = len(parts) if parts_count is None else parts_count
        timer.timings["indirect"] = round(timer.timings["indirect"] + seconds, 4)
    return _finished(prepared, second, timer, prepared.occluder, prepared.occluder_missing)


def _emitted_texel_vpls(prepared: PreparedBake):
    """The texel VPLs of the emitting surfaces' light (bounce 1), for the second bounce's
    gather beside the light images' VPLs (their views after the light views); None without."""
    if prepared.emission is None:
        return None
    return texel_vpls(prepared.texels, prepared.emission.irradiance, view_base=len(prepared.light_gbuffers.views))


def _up_to_second_bounce(path, options, lights_file, extra_lights, timer):
    """(PreparedBake without a plan, occluder or None, why there is none): the stages before
    the second bounce, the emitting surfaces' light included."""
    with timer.stage("load"):
        scene = load_scene(path, lights_file, extra_lights)
        sky, sky_notes = _sky(scene, options)
    lights = scene.lights + (sky.lights if sky is not None else ())
    emission_off = emission_left_out(scene, options)
    with timer.stage("unwrap"):
        atlas = unwrap(scene, options)
        soup = build_soup(scene, atlas)
    with timer.stage("texel_gbuffer"):
        texels = build_texel_gbuffer(soup, atlas.width, atlas.height)
    if texels.count == 0:
        if atlas.source == "xatlas":
            raise UnwrapError(f"{scene.source.name}: a {atlas.width}x{atlas.height} lightmap is too small for its "
                              "charts (no texel is covered); raise --resolution")
        raise UnwrapError(f"{scene.source.name}: no lightmap texel is covered by any triangle (degenerate UVs)")
    emitters, emitter_counts = (None, None) if emission_off else emitter_vpls(soup, texels)
    emitter_counts = emitter_counts if emitters is not None else None
    if not lights and emitters is None:
        raise SceneError(f"{scene.source.name}: the asset has no light: no KHR_lights_punctual light, and its "
                         "emissive materials cover no area; add some with --lights FILE or --sky")
    second_bounce = options.bounces != 1
    with timer.stage("light_gbuffers"):
        light_gbuffers = build_light_gbuffers(lights, soup, scene.bounds, options, with_vpls=second_bounce)
    occluder, occluder_missing, notes = _occluder(soup, scene, options, second_bounce or emitters is not None)
    with timer.stage("direct"):
        rays = occluder is not None and options.direct_shadows != "shadowmap"
        direct = _direct(texels, scene, sky, light_gbuffers, options, occluder, rays)
        back_direct = _back_direct(texels, soup, scene, sky, light_gbuffers, options, occluder, rays)
    if sky is not None:
        fine = sky_views(sky.sky, max(FINE_VIEWS, 4 * options.sky_views))
        sky = dataclasses.replace(sky, error=view_error(sky, fine, texels, occluder if rays else None))
    emission = None
    if emitters is None:
        timer.skip("emission")
    else:
        with timer.stage("emission") as stage_progress:
            emission = emitted_light(texels, emitters, options, scene.bounds, stage_progress, occluder,
                                     occluder_missing, stored_besides(direct, options))
    shadows = {"direct_shadows": "embree" if occluder is not None and options.direct_shadows != "shadowmap"
               else "shadowmap",
               "rays": occluder.rays if occluder is not None else 0,
               "ray_seconds": round(occluder.seconds, 4) if occluder is not None else 0.0,
               "embree": "available" if occluder is not None else occluder_missing}
    found = (sky_notes + notes + scene_warnings(scene, emission_off)
             + layout_warnings(scene, atlas, texels, options.padding) + front_only_warnings(scene, options.bounces))
    prepared = PreparedBake(path, options, scene, atlas, texels, light_gbuffers, direct, shadows,
                            dict(timer.timings), sky=sky, back_direct=back_direct, warnings=tuple(found),
                            emission=emission, emitters=emitter_counts, occluder=occluder,
                            occluder_missing=occluder_missing)
    return prepared, occluder, occluder_missing


def _sky(scene: Scene, options: BakeOptions) -> tuple[SkyViews | None, list[dict]]:
    """The sky's views: the one --sky names, or for an asset with no light at all the default
    sky (--sky uniform, said in a warning) unless --no-default-sky; None for no sky. And the
    warnings that go with it."""
    sky, notes = sky_from_options(options), []
    if sky is None and (scene.lights or (emits(scene) and not emission_left_out(scene, options))):
        return None, notes  # lit by its lights, or by its emitting surfaces
    if sky is None:
        if not options.default_sky:
            raise SceneError(f"{scene.source.name}: the asset has no light (KHR_lights_punctual, or emissive "
                             "materials with --emissive on); add some with --lights FILE or --sky, or leave out "
                             "--no-default-sky to bake under a uniform sky")
        sky = uniform_sky(options.sky_radiance, options.sky_rotation)
        radiance = " ".join(f"{c:g}" for c in options.sky_radiance)
        sky.description["default"] = (f"{scene.source.name} has no light: baked under the default sky, --sky "
                                      f"uniform of radiance {radiance} W/m^2/sr (--no-default-sky makes this an error)")
        notes.append(warning("default_sky", sky.description["default"]))
    if options.lightmap_content == "indirect":  # glTF has no sky to hand the engine
        notes.append(warning("sky_direct_not_baked", "--lightmap-content indirect: the sky's direct light is not in "
                             "the lightmap and the baked glTF carries no sky; light the asset by the same sky in the "
                             "engine"))
    return sky_views(sky, options.sky_views), notes


def _direct(texels, scene, sky, light_gbuffers, options, occluder, rays) -> np.ndarray:
    """(N, 3) direct irradiance of the scene's lights and the sky's views at `texels`; with
    rays the sky's views are cast in batches of their own (direct_sky.py)."""
    if sky is None or not rays:
        lights = scene.lights + (sky.lights if sky is not None else ())
        return direct_light(texels, lights, light_gbuffers, options, scene.extent, occluder)
    direct = direct_light(texels, scene.lights, light_gbuffers, options, scene.extent, occluder)
    return direct + sky_direct(texels.position, texels.normal, texels.geometric_normal, texels.texel_triangle,
                               *sky.directions_and_illuminance(), occluder)


def _back_direct(texels, soup, scene, sky, light_gbuffers, options, occluder, rays) -> tuple:
    """(rows, (n,) channel sum of the direct light on the back face) of the double-sided
    texels, whose lightmap stores their front: the report warns where the back gets more."""
    rows = np.flatnonzero(soup.double_sided[texels.texel_triangle])
    if not len(rows):
        return ()
    picked = texels.rows(rows)
    backs = dataclasses.replace(picked, normal=-picked.normal, geometric_normal=-picked.geometric_normal)
    return rows, _direct(backs, scene, sky, light_gbuffers, options, occluder, rays).sum(axis=1)


def _finished(prepared, second: SecondBounce | None, timer, occluder, occluder_missing) -> BakeResult:
    """The bounces after the second, the stages after them, and the report."""
    scene, texels, direct, options = prepared.scene, prepared.texels, prepared.direct, prepared.options
    seconds = {"direct": timer.timings.get("direct", 0.0), "emission": timer.timings.get("emission", 0.0),
               "second": timer.timings.get("indirect", 0.0)}
    later = options.bounces not in (1, 2)  # bounces after the second: a stage of their own
    with (timer.stage("bounces") if later else contextlib.nullcontext()) as stage_progress:
        bounces = run_bounces(texels, direct, prepared.emission, second, options, scene.bounds, seconds, occluder,
                              occluder_missing, stage_progress, prepared.emitters)
    indirect = bounces.total.irradiance
    total = direct + indirect
    if not np.all(np.isfinite(total)) or np.any(total < 0):
        raise BakeError(f"{scene.source.name}: the bake produced non-finite or negative irradiance")
    image = texels.to_image(indirect if options.lightmap_content == "indirect" else total)
    lit = bool(total.any())
    back_total = total[prepared.back_direct[0]].sum(axis=1) if prepared.back_direct else None
    del total  # the lightmap image holds it: at 4096² each per-texel copy is 300 MB
    with timer.stage("dilate"):
        lightmap, dilated = _dilate_pages(image, texels.covered, prepared.atlas)
    if second is None:
        gather_info = {"skipped": "--bounces 1: no VPLs of the light images built, no second bounce"}
    else:
        gather_info = second.info
        gather_info["error"] = error_report(second)
    report = _report(prepared.path, options, scene, prepared.atlas, texels, prepared.light_gbuffers, direct,
                     indirect, gather_info, dilated, timer.timings, bounces.info, prepared.sky)
    report["direct_light"] = prepared.shadows
    report["lightmap"]["content"] = CONTENTS[options.lightmap_content]
    found = list(prepared.atlas.notes) + list(prepared.warnings)
    if prepared.back_direct:
        rows, back = prepared.back_direct
        back_lit, report["double_sided"] = back_lit_warnings(scene, texels, rows, back, back_total)
        found += back_lit
    fallback = second.info.get("receivers", {}).get("fallback") if second is not None else None
    if fallback:
        found.append(warning("sparse_receivers_gathered_again", (
            f"--sparse-levels {options.sparse_levels}: {fallback}, after the base grid's round and that "
            "check; bake this asset with --sparse-levels 0")))
    if bounces.info.get("capped"):
        found.append(warning("bounces_capped", bounces.info["stopped"]))
    if not lit:
        found.append(warning("lightmap_black", (
            f"no texel receives any light: {'its lights' if prepared.lights else 'its emitting surfaces'} reach no "
            "surface the lightmap holds; add lights with --lights FILE")))
    report["warnings"] = found
    for entry in found:
        warnings.warn(warning_line(entry), BakeWarning, stacklevel=3)
    return BakeResult(scene, prepared.atlas, texels, prepared.light_gbuffers, direct, indirect, bounces.total.bound,
                      bounces.total.unoccluded, bounces.total.visibility_error, lightmap, report, bounces.light,
                      prepared.sky)


def _dilate_pages(image: np.ndarray, covered: np.ndarray, atlas: Atlas) -> tuple[np.ndarray, int]:
    """The canvas (in place) with every page dilated on its own (no texel takes a neighbouring
    page's light), the gaps between pages left as they are (black); and how many texels were filled."""
    if not atlas.pages:
        return dilate(image, covered)
    filled = 0
    for page in atlas.pages:
        rows = slice(page.row, page.row + page.height)
        filled += dilate(image[rows, :page.width], covered[rows, :page.width])[1]
    return image, filled


def page_images(result: BakeResult) -> list[tuple[AtlasPage, np.ndarray, np.ndarray]]:
    """(page, (H, W, 3) lightmap, (H, W) covered) of every page of a bake's atlas."""
    return [(page, result.lightmap[page.row:page.row + page.height, :page.width],
             result.texels.covered[page.row:page.row + page.height, :page.width])
            for page in result.atlas.page_list]


def page_path(out: str | Path, page: AtlasPage, pages: int) -> Path:
    """Where a page's EXR goes: `out` itself for an atlas of one page, else
    `<out stem>.<page name>.exr` beside it."""
    out = Path(out)
    return out if pages == 1 else out.with_name(f"{out.stem}.{page.name}{out.suffix}")


def _occluder(soup, scene, options, second_bounce):
    """An Embree scene of every triangle where a stage may cast rays: (occluder or None, why
    there is none, warnings). Asking for embree without embreex is an error; auto only warns."""
    wanted = options.direct_shadows != "shadowmap" or (second_bounce and options.indirect_visibility != "none")
    if not wanted:
        return None, "no stage casts rays", []
    missing = embree_missing()
    if missing is None:
        see_through = soup.see_through if soup.opacity is not None else None
        return Occluder.build(soup.positions, 0.5 * (scene.bounds[0] + scene.bounds[1]), max(scene.extent, 1e-300),
                              see_through, soup.opacity), None, []
    if options.direct_shadows == "embree" or options.indirect_visibility == "embree":
        raise OptionsError(f"embree was asked for but {missing}")
    return None, missing, [warning("embree_missing", f"{missing}: baking with shadow maps and without indirect "
                                                     "visibility")]


def write_outputs(result: BakeResult, out: str | Path, out_mesh: str | Path | None = None,
                  report: str | Path | None = None, preview: str | Path | None = None,
                  output: OutputOptions = OutputOptions()) -> dict:
    """Write the lightmap EXR and, where asked, the baked GLB, a preview PNG and the report.

    output (`OutputOptions`): 32-bit float or half float, error images, and how the baked GLB
    carries the light (lightmap or basecolor form, exposure, whether baked lights are kept).
    Error images are `<out>.bound.exr`, every texel's certified bound of the tree's
    approximation relative to its unoccluded second bounce (with rays, of the nodes not pruned as
    blocked; one channel), `<out>.visibility.exr`,
    the estimate of the visibility rays' error relative to the second bounce (zero where no rays
    were cast), and `<out>.approximated.png`, white where the tree gather approximated part of a texel's
    light.

    All or nothing: every file is written under a temporary name first, and only when all of
    them are written are they renamed into place. Returns the report, completed with what
    was written.
    """
    out = Path(out)
    content = result.report["options"]["lightmap_content"]
    output = output.validated(BakeOptions(**result.report["options"]))
    started = time.perf_counter()
    pixel_format, why = choose_exr_format(result.lightmap, result.texels.covered, not output.float)
    attributes = dict(EXR_ATTRIBUTES, **{"baker:version": __version__, "baker:asset": result.scene.source.name,
                                         EXR_CONTENT: CONTENTS[content]})
    pages = page_images(result)
    paths = [page_path(out, page, len(pages)) for page, _, _ in pages]
    written = {"lightmap": str(paths[0]), "lightmap_format": pixel_format, "lightmap_format_reason": why,
               "lightmaps": [{"page": page.name, "path": str(path), "width": page.width, "height": page.height}
                             for (page, _, _), path in zip(pages, paths)]}
    full = dict(result.report, outputs=written)
    with contextlib.ExitStack() as outputs:
        for (page, image, _), path in zip(pages, paths):
            write_exr(outputs.enter_context(atomic_path(path)), image, pixel_format,
                      dict(attributes, **({"baker:page": page.name} if len(pages) > 1 else {})))
        if out_mesh is not None:
            out_mesh = Path(out_mesh)
            uris = [os.path.relpath(path.resolve(), out_mesh.resolve().parent).replace(os.sep, "/") for path in paths]
            light = _baked_light(result, uris, pixel_format, content, output)
            builder, summary = baked_gltf(result.scene, result.atlas, light)
            builder.write(outputs.enter_context(atomic_path(out_mesh)))
            for message in summary["warnings"]:  # also in the report, under mesh_light
                entry = warning("baked_glb", message)
                full["warnings"] = full.get("warnings", []) + [entry]
                warnings.warn(warning_line(entry), BakeWarning, stacklevel=2)
            written["mesh"] = str(out_mesh)
            written["mesh_light"] = dict(summary, exposure=light.exposure, encoding_error=light.encoding_error)
        if preview is not None:
            tmp = outputs.enter_context(atomic_path(preview))
            written["preview"] = str(preview)
            written["preview_exposure"] = write_preview_png(tmp, result.lightmap, result.texels.covered)
        if output.error_images:
            bound_path, visibility_path, mask_path = error_image_paths(out)
            bound = _relative(result.indirect_bound, result.indirect_unoccluded)
            write_exr(outputs.enter_context(atomic_path(bound_path)), result.texels.to_image(bound[:, None]),
                      "float", {"baker:quantity": "certified bound of the tree's approximation / unoccluded "
                                                  "second-bounce irradiance (channels added)"})
            mask = result.texels.to_image((result.indirect_bound > 0)[:, None].astype(np.float64))
            write_mask_png(outputs.enter_context(atomic_path(mask_path)), mask[:, :, 0] > 0)
            estimate = _relative(result.visibility_error, result.indirect.sum(axis=1))
            rays = "visibility_estimate" in result.report["bounces"]["error"]
            write_exr(outputs.enter_context(atomic_path(visibility_path)), result.texels.to_image(estimate[:, None]),
                      "float", {"baker:quantity": "estimated visibility error / second-bounce irradiance (channels "
                                                  "added; not certified)" if rays else
                                                  "no visibility rays were cast: no visibility error (zero)"})
            written["error_images"] = [str(bound_path), str(visibility_path), str(mask_path)]
        full["timings_s"] = dict(full["timings_s"], write=round(time.perf_counter() - started, 4))
        if report is not None:
            write_report(outputs.enter_context(atomic_path(report)), full)
    return full


def _baked_light(result: BakeResult, masters: list[str], pixel_format: str, content: str,
                 output: OutputOptions) -> BakedLight:
    """The light the baked GLB carries, a PNG per atlas page: the lightmap as RGBE8 (encoded
    from the values the EXRs hold, with its decoded error against them), or the basecolor atlas."""
    texels = result.texels
    rows, cols = texels.texel_index.T
    exposure = output.exposure or auto_exposure(outgoing_radiance(texels.albedo, result.lightmap[rows, cols]))
    pages = result.atlas.page_list
    common = dict(form=output.bake_into, content=content, masters=tuple(masters), exposure=exposure,
                  keep_lights=output.keep_lights, page_names=tuple(page.name for page in pages))

    def page_of(image, page):
        return image[page.row:page.row + page.height, :page.width]

    if output.bake_into == "basecolor":
        emission = "emitters" in result.report["bounces"]  # the bake baked emission: the atlas shows it
        canvas = baked_basecolor(texels, result.lightmap, exposure, emission)
        return BakedLight(pngs=tuple(png_bytes(page_of(canvas, page)) for page in pages), emission=emission,
                          **common)
    stored = result.lightmap.astype(np.float16 if pixel_format == "half" else np.float32)
    pngs = tuple(rgbe_png_bytes(page_of(stored, page)) for page in pages)
    encoded = np.zeros(stored.shape[:2] + (4,), dtype=np.uint8)  # decoded band by band as it is compared
    for page, png in zip(pages, pngs):
        encoded[page.row:page.row + page.height, :page.width] = read_png_rgba(png)
    error = relative_error(encoded, stored, texels.covered, decode=decode_rgbe)
    return BakedLight(pngs=pngs, encoding_error=error, **common)


def error_image_paths(out: str | Path) -> tuple[Path, Path, Path]:
    """Where --error-images writes, beside the lightmap: (certified bound EXR, visibility
    estimate EXR, approximated-texels PNG)."""
    out = Path(out)
    return out.with_suffix(".bound.exr"), out.with_suffix(".visibility.exr"), out.with_suffix(".approximated.png")


def _relative(error: np.ndarray, value: np.ndarray) -> np.ndarray:
    """error / value where value > 0, else 0."""
    return np.where(value > 0, error / np.where(value > 0, value, 1.0), 0.0)


def check_output_paths(*paths: str | Path | None) -> None:
    """Fail before baking if an output could not be written at all."""
    for path in paths:
        if path is None:
            continue
        path = Path(path)
        if path.is_dir():
            raise ExportError(f"{path}: is a folder, not a file")
        if not path.parent.is_dir():
            raise ExportError(f"{path}: the folder {path.parent} does not exist")


def _pages_report(scene, atlas, texels) -> list[dict]:
    """Every page of the atlas: its name, size, covered texels and the primitives (mesh
    instances, by name) that read it."""
    readers: dict[int, list[str]] = {}
    for inst, chart in zip(scene.instances, atlas.instances):
        for page in (np.unique(chart.page) if chart.page is not None else [0]):
            readers.setdefault(int(page), []).append(inst.name)
    return [{"name": page.name, "width": page.width, "height": page.height,
             "texels_covered": int(texels.covered[page.row:page.row + page.height, :page.width].sum()),
             "primitives": readers.get(k, [])} for k, page in enumerate(atlas.page_list)]


def _report(path, options, scene, atlas, texels, light_gbuffers, direct, indirect, gather_info,
            dilated, timings, bounces: dict, sky=None) -> dict:
    total = direct + indirect
    lit = total.max(axis=1) > 0
    skipped = []
    if "skipped" in gather_info:
        skipped.append({"what": "second bounce", "why": gather_info["skipped"]})
    if "emitters" not in bounces:
        why = (emission_left_out(scene, options) or ("the emitting materials cover no area" if emits(scene) else
                                                 "no material the meshes use emits light"))
        skipped.append({"what": "emitting surfaces' light", "why": why})
    if options.bounces != 1:
        skipped.append({"what": f"bounces after bounce {bounces['done']}", "why": bounces["stopped"]})
    for why, count in gather_info.get("vpls_skipped", {}).items():
        if count:
            skipped.append({"what": f"{count} VPLs", "why": why})
    for why, count in gather_info.get("pixels_not_vpls", {}).items():
        if count:
            skipped.append({"what": f"{count} light-image pixels that see a surface", "why": f"no VPL: {why}"})
    for info in light_gbuffers.per_light[:len(scene.lights)]:
        if "skipped" in info:
            skipped.append({"what": f"light {info['name']}", "why": info["skipped"]})
        for face, why in info["skipped_views"].items():
            skipped.append({"what": f"light {info['name']} view {face}", "why": why})
    if sky is not None:
        skipped += sky.skipped_report(light_gbuffers.per_light[len(scene.lights):])
    if scene.stats["degenerate_triangles_skipped"]:
        skipped.append({"what": f"{scene.stats['degenerate_triangles_skipped']} degenerate triangles",
                        "why": "zero area: no normal, nothing to light"})
    for mode, count in scene.stats["primitives_skipped"].items():
        skipped.append({"what": f"{count} primitives of {mode}", "why": "not surfaces"})
    return {
        "baker_version": __version__,
        "asset": str(path),
        "options": options.as_dict(),
        "options_digest": options.digest(),
        "bounces": bounces,
        "second_bounce": dict(gather_info, seconds=timings.get("indirect", 0.0)),
        "scene": {
            "triangles": scene.triangle_count,
            "triangles_read": scene.stats["triangles_read"],
            "degenerate_triangles_skipped": scene.stats["degenerate_triangles_skipped"],
            "non_finite_triangles_skipped": scene.stats["non_finite_triangles_skipped"],
            "primitives_skipped": scene.stats["primitives_skipped"],
            "mesh_instances": len(scene.instances),
            "materials": len(scene.materials),
            "extent": scene.extent,
        },
        "lightmap": {
            "width": atlas.width,
            "height": atlas.height,
            "uv_source": atlas.source,
            "uv_source_reason": atlas.reason,
            "layout": atlas.layout,
            "pages": _pages_report(scene, atlas, texels),
            "charts": atlas.chart_count,
            "texels_per_unit": atlas.texels_per_unit,
            "texels_covered": texels.count,
            "texels_centre_covered": texels.centre_covered,
            "texels_conservative": texels.count - texels.centre_covered,
            "texels_dilated": dilated,
            "texels_unlit": int((~lit).sum()),
            "degenerate_uv_triangles": texels.degenerate_uv_triangles,
            "texels_cut_out": texels.cut_out,
        },
        "lights": [dict(info) for info in light_gbuffers.per_light[:len(scene.lights)]],
        "sky": None if sky is None else sky.report(light_gbuffers.per_light[len(scene.lights):]),
        "light_resolution": light_gbuffers.resolution,
        "vpls": int(len(light_gbuffers.vpls.view)) if light_gbuffers.vpls is not None else 0,
        "irradiance": {
            name: {"min": float(values.min()), "max": float(values.max()),
                   "mean": [float(v) for v in values.mean(axis=0)]}
            for name, values in (("total", total), ("direct", direct), ("indirect", indirect))
        },
        "skipped": skipped,
        "timings_s": dict(timings),
    }
