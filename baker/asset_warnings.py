"""What a bake leaves out of an asset or approximates, as the report's `warnings` (each a name a
test or a tool can match, and a sentence for a person), also printed one line each on stderr.

Names: animations_at_rest_pose, skins_at_rest_pose, morph_targets_ignored,
transmission_approximated, diffuse_extension_ignored, emission_not_baked, unlit_baked_as_lit,
primitives_not_baked, non_finite_triangles_dropped, other_scenes_not_baked,
lightmap_uvs_replaced, few_texels_per_chart, atlas_mostly_unused, double_sided_back_lit (and,
from other stages, embree_missing, baked_glb, double_sided_bounces_front_only, bounces_capped,
lightmap_black).
"""

from __future__ import annotations

import math

import numpy as np

# Material extensions that change the diffuse colour (or what passes through) which baker does
# not read: it bakes baseColor x COLOR_0 (x opacity) alone.
DIFFUSE_EXTENSIONS = {
    "KHR_materials_pbrSpecularGlossiness": "its diffuseFactor / diffuseTexture are the diffuse colour",
    "KHR_materials_sheen": "sheen adds to the diffuse reflection",
    "KHR_materials_clearcoat": "a clear coat dims the base layer under it",
    "KHR_materials_specular": "specular colour and strength take energy from the diffuse layer",
    "KHR_materials_diffuse_transmission": "it lets diffuse light through the surface",
    "KHR_materials_iridescence": "iridescence tints the reflection",
    "KHR_materials_volume": "its attenuation tints the light transmission lets through",
}
# A chart needs this many texels to hold light that varies across it.
MIN_TEXELS_PER_CHART = 16.0
# Below this share of the atlas covered, by charts of under CHART_SIDE_PER_PADDING x --padding
# texels a side on average, the charts' padding takes most of the lightmap.
MIN_ATLAS_USE = 0.3
CHART_SIDE_PER_PADDING = 8
# A double-sided texel's back "receives much more" than its front above this ratio.
BACK_TO_FRONT = 2.0
BACK_LIT_SHARE = 0.1  # of a mesh's double-sided texels, for its warning


def warning(name: str, message: str) -> dict:
    return {"name": name, "message": message}


def warning_line(entry: dict) -> str:
    """The one line a warning gets on stderr (and in a batch summary)."""
    return f"{entry['message']} [{entry['name']}]"


def _names(items, most: int = 4) -> str:
    items = list(dict.fromkeys(items))
    shown = ", ".join(f"'{i}'" for i in items[:most])
    return shown + (f" and {len(items) - most} more" if len(items) > most else "")


def scene_warnings(scene, emission_off: str | None = None) -> list[dict]:
    """Warnings about the asset itself: what baker does not read, or reads approximately;
    emission_off: why this bake leaves the emitting materials' light out (None: it bakes it)."""
    gltf = scene.document.gltf
    out = []
    animations = gltf.get("animations", [])
    if animations:
        names = _names(a.get("name") or f"animation{i}" for i, a in enumerate(animations))
        out.append(warning("animations_at_rest_pose", (
            f"{len(animations)} animation(s) ({names}) "
            "not played: the asset is baked at rest pose (the nodes' own transforms), so what they move keeps "
            "that pose's light and shadows")))
    placed_nodes = {inst.node for inst in scene.instances}
    nodes = scene.document.get("nodes")
    skinned = [nodes[n].get("name") or f"node{n}" for n in sorted(placed_nodes) if "skin" in nodes[n]]
    if skinned:
        out.append(warning("skins_at_rest_pose", (
            f"{len(skinned)} skinned mesh node(s) ({_names(skinned)}) baked at rest pose: placed by their node, "
            "their joints not applied")))
    meshes = scene.document.get("meshes")
    morphed = sorted({inst.mesh for inst in scene.instances
                      if meshes[inst.mesh]["primitives"][inst.primitive].get("targets")})
    if morphed:
        names = _names(meshes[m].get("name") or f"mesh{m}" for m in morphed)
        out.append(warning("morph_targets_ignored", (
            f"{len(morphed)} mesh(es) with morph targets ({names}) "
            "baked without them: their base shape, whatever the weights")))
    used = sorted({inst.material for inst in scene.instances})
    materials = [scene.materials[m] for m in used]
    transmissive = [m.name for m in materials if m.transmission_factor > 0]
    if transmissive:
        out.append(warning("transmission_approximated", (
            f"KHR_materials_transmission of material(s) {_names(transmissive)} approximated: a thin surface that "
            "passes its transmission's share of the light, untinted and unrefracted, and reflects the rest "
            "diffusely")))
    for name, why in DIFFUSE_EXTENSIONS.items():
        users = [m.name for m in materials if name in m.extensions]
        if users:
            out.append(warning("diffuse_extension_ignored", (
                f"{name} of material(s) {_names(users)} not read ({why}): baker bakes baseColor x COLOR_0 alone")))
    emissive = [m.name for m in materials if m.emissive]
    if emissive and emission_off:
        out.append(warning("emission_not_baked", (
            f"material(s) {_names(emissive)} emit light (emissiveFactor / emissiveTexture), which this bake leaves out "
            f"({emission_off}): their light is not in the lightmap")))
    unlit = [m.name for m in materials if "KHR_materials_unlit" in m.extensions]
    if unlit:
        out.append(warning("unlit_baked_as_lit", (
            f"material(s) {_names(unlit)} are unlit (KHR_materials_unlit): baked as diffuse surfaces, but a viewer "
            "shows them without the lightmap")))
    skipped = scene.stats.get("primitives_skipped", {})
    if skipped:
        out.append(warning("primitives_not_baked", (
            f"{sum(skipped.values())} primitive(s) of points or lines ({', '.join(skipped)}) have no surface and are "
            "not baked")))
    dropped = scene.stats.get("non_finite_triangles_skipped", 0)
    if dropped:
        out.append(warning("non_finite_triangles_dropped", (
            f"{dropped} of {scene.stats['triangles_read']} triangles touch a vertex whose position is NaN or infinite: "
            "dropped, the rest baked")))
    scenes = gltf.get("scenes", [])
    if len(scenes) > 1:
        out.append(warning("other_scenes_not_baked", (
            f"the asset has {len(scenes)} scenes: only the default one (scene {gltf.get('scene', 0)}) is baked")))
    return out


def front_only_warnings(scene, bounces) -> list[dict]:
    """After the second bounce the texels' light bounces on from their front faces alone (the
    lightmap holds the front): a warning where double-sided surfaces lose their backs' share."""
    if bounces in (1, 2):
        return []
    sided = [scene.materials[m].name for m in sorted({inst.material for inst in scene.instances})
             if scene.materials[m].double_sided]
    if not sided:
        return []
    return [warning("double_sided_bounces_front_only", (
        f"double-sided material(s) {_names(sided)}: after the second bounce the light their texels reflect on is "
        "their front face's alone (the lightmap holds the front), so their backs' share of the later bounces is "
        "left out"))]


def layout_warnings(scene, atlas, texels, padding: int = 2) -> list[dict]:
    """Warnings about the lightmap layout: replaced UVs, and charts too small or too sparse."""
    out = []
    if atlas.source == "xatlas" and any(inst.uv1 is not None for inst in scene.instances):
        out.append(warning("lightmap_uvs_replaced", (
            f"the asset's own TEXCOORD_1 was replaced by new lightmap UVs (xatlas) because {atlas.reason}; the baked "
            "asset keeps it as TEXCOORD_2")))
    if atlas.source != "xatlas" or atlas.chart_count == 0:
        return out
    per_chart = texels.count / atlas.chart_count
    if per_chart < MIN_TEXELS_PER_CHART:
        out.append(warning("few_texels_per_chart", (
            f"{atlas.chart_count} charts share {texels.count} covered texels ({per_chart:.1f} each, "
            f"{atlas.texels_per_unit:.3g} texels per scene unit): too few to hold the light's variation; raise "
            "--resolution, or ask for --texel-density (baker writes as many atlas pages as that needs)")))
    # Over whole pages: the last of several holds what the others left, and may be nearly empty.
    pages = atlas.page_list
    full = pages[:-1] if len(pages) > 1 else pages
    covered = texels.covered
    count = sum(int(covered[p.row:p.row + p.height, :p.width].sum()) for p in full)
    total = sum(p.width * p.height for p in full)
    use = count / max(total, 1)
    if use < MIN_ATLAS_USE and math.sqrt(per_chart) < CHART_SIDE_PER_PADDING * max(padding, 1):
        where = "lightmap's" if len(pages) == 1 else f"{len(full)} full pages'"
        out.append(warning("atlas_mostly_unused", (
            f"the {atlas.chart_count} charts cover {use:.0%} of the {where} {total} texels: their padding "
            f"(--padding {padding}) and the gaps between them take the rest")))
    return out


def back_lit_warnings(scene, texels, rows: np.ndarray, back: np.ndarray, front: np.ndarray) -> tuple[list, dict]:
    """Where a double-sided surface's back receives much more light than its front (which the
    lightmap stores): rows (n,) the double-sided texels, back (n,) their back face's direct
    irradiance, front (n,) their front's total (channels added). Returns (warnings, the
    report's double_sided entry)."""
    if not len(rows):
        return [], {}
    floor = 1e-3 * max(float(back.max()), float(front.max()), 1e-300)
    brighter = (back > BACK_TO_FRONT * front) & (back > floor)
    names = np.array([scene.instances[i].name.split("/")[1] for i in texels.instance[rows]])
    shares = {}
    for name in sorted(set(names)):
        mine = names == name
        shares[name] = float(brighter[mine].mean())
    lit = {name: share for name, share in shares.items() if share > BACK_LIT_SHARE}
    entry = {"texels": int(len(rows)), "back_brighter_texels": int(brighter.sum()),
             "back_brighter_share_by_mesh": shares,
             "stored": "the light on the face the texel's normal points to (its front)"}
    if not lit:
        return [], entry
    listed = ", ".join(f"'{n}' ({s:.0%} of its texels)" for n, s in sorted(lit.items(), key=lambda x: -x[1])[:4])
    more = f" and {len(lit) - 4} more" if len(lit) > 4 else ""
    return [warning("double_sided_back_lit", (
        f"double-sided mesh(es) {listed}{more}: their back faces receive more than {BACK_TO_FRONT:g}x the light of "
        "their fronts there; the lightmap stores the front's (the face the normal points to), which a viewer "
        "shows on both faces"))], entry
