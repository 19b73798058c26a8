"""Embree visibility: the second bounce stops at walls, and exact ray-traced direct shadows."""

import dataclasses

import numpy as np
import pytest
from conftest import ASSETS, real_asset

import baker
from baker.scene_builder import box, part, point_light, quad, write_scene

pytest.importorskip("embreex")

SMALL = baker.BakeOptions(resolution=96, light_resolution=96, gather="tree")


@pytest.fixture(scope="module")
def rooms():
    # Two rooms, x in [0, 2] and [2.2, 4.2], sharing one solid 0.2 m wall; a light in the first.
    path = ASSETS / "two_rooms.glb"
    return {vis: baker.bake(path, dataclasses.replace(SMALL, indirect_visibility=vis)) for vis in ("none", "embree")}


def test_a_solid_wall_stops_the_second_bounce(rooms):
    for visibility, result in rooms.items():
        dark = result.texels.position[:, 0] > 2.1
        lit_mean = result.indirect[~dark].sum(1).mean()
        leak = result.indirect[dark].sum(1).max()
        if visibility == "embree":
            assert leak <= 1e-6 * lit_mean, leak / lit_mean
            info = result.report["second_bounce"]["visibility"]
            assert info["mode"] == "embree" and info["rays"] > 0 and info["blocked"] > 0
        else:
            assert leak > 1e-3 * lit_mean  # the report's method lets light through the wall
    # Direct light never reaches the dark room either way (the shadow maps see the wall).
    assert np.all(rooms["embree"].direct[rooms["embree"].texels.position[:, 0] > 2.1] == 0)


def test_auto_turns_visibility_on_where_paths_are_blocked_and_says_why():
    info = baker.bake(ASSETS / "two_rooms.glb", dataclasses.replace(SMALL, gather="auto")).report["second_bounce"]["visibility"]
    assert info["mode"] == "embree" and "blocked" in info["why"] and info["blocked_paths"] > 0


def test_no_green_bleeds_onto_the_ground_outside_the_doghouse():
    options = dataclasses.replace(SMALL, resolution=128, light_resolution=128)
    results = {vis: baker.bake(ASSETS / "doghouse.glb", dataclasses.replace(options, indirect_visibility=vis))
               for vis in ("none", "embree")}
    texels = results["none"].texels
    # Ground outside the house and behind its front wall (z < 1.2), which cannot see in
    # through the door: all it can get is the sun off the brown outer walls (albedo
    # 0.6, 0.35, 0.2 times the sun's colour 1, 0.95, 0.85), green over red 0.35 * 0.95 / 0.6.
    x, y, z = texels.position.T
    outside = (texels.normal[:, 1] > 0.99) & (np.abs(y) < 1e-6) & (z < 1.1) & ((np.abs(x) > 1.05) | (z < -1.25))
    brown_ratio = 0.35 * 0.95 / 0.6
    for vis, result in results.items():
        red, green = result.indirect[outside, 0], result.indirect[outside, 1]
        seen = red > 1e-6 * result.indirect.max()
        assert seen.sum() > 100
        ratio = green[seen] / red[seen]
        if vis == "none":
            assert ratio.max() > brown_ratio + 0.01  # the green inside leaks through the walls
        else:
            np.testing.assert_allclose(ratio, brown_ratio, rtol=1e-6)


@pytest.mark.parametrize("scale", [1e-4, 1.0, 1e5])
def test_visibility_changes_nothing_where_nothing_occludes(tmp_path, scale):
    # One convex object (a box) standing on a plane, lit from above; at every scale the rays'
    # offsets keep surfaces from shadowing themselves. Both bakes use the same leaves and tiles
    # (the automatic sizes, with rays or without), so the same traversal is compared.
    s = scale
    scene = [part("ground", quad((-3 * s, 0, 3 * s), (6 * s, 0, 0), (0, 0, -6 * s))),
             part("block", box((-0.5 * s, 0.0, -0.5 * s), (0.5 * s, 1.0 * s, 0.5 * s)), color=(0.9, 0.2, 0.2))]
    path = write_scene(tmp_path / "open.glb", scene, [point_light((1.5 * s, 3 * s, 1 * s), intensity=20.0 * s * s)])
    plain = baker.bake(path, dataclasses.replace(SMALL, indirect_visibility="none"))
    traced = baker.bake(path, dataclasses.replace(SMALL, indirect_visibility="embree"))
    assert traced.report["second_bounce"]["tree"]["tile_texels"] == plain.report["second_bounce"]["tree"]["tile_texels"]
    assert traced.report["second_bounce"]["tree"]["leaf_pixels"] == plain.report["second_bounce"]["tree"]["leaf_pixels"]
    np.testing.assert_allclose(traced.indirect, plain.indirect, rtol=1e-5, atol=1e-12 * plain.indirect.max())
    auto = baker.bake(path, dataclasses.replace(SMALL, gather="auto"))
    assert auto.report["second_bounce"]["visibility"]["mode"] == "none"
    assert "none of" in auto.report["second_bounce"]["visibility"]["why"]


@pytest.mark.parametrize("asset", ["cornell_box.glb", "doghouse.glb", "spot_room.glb"])
def test_ray_traced_direct_shadows_agree_with_the_shadow_maps_away_from_borders(asset):
    options = baker.BakeOptions(resolution=128, light_resolution=512, bounces=1, direct_shadows="shadowmap")
    mapped = baker.bake(ASSETS / asset, options)
    traced = baker.bake(ASSETS / asset, dataclasses.replace(options, direct_shadows="embree"))
    assert traced.report["direct_light"]["direct_shadows"] == "embree" and traced.report["direct_light"]["rays"] > 0
    assert mapped.report["direct_light"]["direct_shadows"] == "shadowmap"
    default = baker.bake(ASSETS / asset, dataclasses.replace(options, direct_shadows="auto"))
    assert default.report["direct_light"]["direct_shadows"] == "embree"  # auto: embreex is here
    np.testing.assert_array_equal(default.direct, traced.direct)
    a, b = mapped.direct.sum(1), traced.direct.sum(1)
    from scipy.ndimage import binary_erosion

    from baker.direct import direct_light

    no_views = dataclasses.replace(mapped.light_gbuffers, views=())  # the kernel then tests no shadow
    full = direct_light(mapped.texels, mapped.scene.lights, no_views, options, mapped.scene.extent).sum(1)
    # Away from borders: two texels (in the lightmap) inside a region the shadow maps see fully
    # lit (PCF all in light) or fully dark.
    lit = mapped.texels.to_image((np.abs(a - full) <= 1e-12 * full.max())[:, None].astype(float))[:, :, 0] > 0
    dark = mapped.texels.to_image((a == 0)[:, None].astype(float))[:, :, 0] > 0
    inner = binary_erosion(lit, iterations=2) | binary_erosion(dark, iterations=2)
    rows, cols = mapped.texels.texel_index.T
    interior = inner[rows, cols]
    assert interior.mean() > 0.5
    np.testing.assert_allclose(b[interior], a[interior], rtol=1e-9, atol=1e-12 * a.max())
    assert np.mean((a > 0) != (b > 0)) < 0.02  # and they disagree on few texels at all


def _exactly_visible(result, rows):
    """Slow reference: every texel of `rows` against every VPL, one Embree ray per pair."""
    import math

    from baker.gather import vpl_weights
    from baker.geometry import build_soup
    from baker.visibility import Occluder

    lg, texels = result.light_gbuffers, result.texels
    vpls = lg.vpls
    weight = vpl_weights(lg, result.scene.lights, baker.BakeOptions()).sum(1)
    keep = weight > 0
    position, normal, area, weight = vpls.position[keep], vpls.normal[keep], vpls.area[keep], weight[keep]
    triangle = lg.triangle[vpls.view, vpls.pixel[:, 0], vpls.pixel[:, 1]][keep]
    soup = build_soup(result.scene, result.atlas)
    occluder = Occluder.build(soup.positions, 0.5 * (result.scene.bounds[0] + result.scene.bounds[1]),
                              result.scene.extent)
    out = np.zeros(len(rows))
    for n, i in enumerate(rows):
        offset = position - texels.position[i]
        d2 = (offset**2).sum(1)
        d = np.sqrt(d2)
        cos_p, cos_c = offset @ texels.normal[i] / d, -(offset * normal).sum(1) / d
        pair = np.flatnonzero((cos_p > 0) & (cos_c > 0))
        term = weight[pair] * cos_p[pair] * cos_c[pair] / (math.pi * (d2[pair] + area[pair] / math.pi))
        m = len(pair)
        blocked = occluder.blocked(np.repeat(texels.position[i][None], m, 0),
                                   np.repeat(texels.geometric_normal[i][None], m, 0), position[pair], normal[pair],
                                   np.full(m, texels.texel_triangle[i]), triangle[pair])
        out[n] = term[~blocked].sum()
    return out


def _against_one_ray_per_vpl(variants: dict) -> tuple[dict, dict]:
    """Bake the Cornell box at 128² (light images 128²) with rays, once per variant (key: its
    BakeOptions fields), and compare 400 random texels with _exactly_visible, relative to each
    texel's total light: (key: relative RMSE, key: the report's second_bounce.visibility)."""
    errors, visibility = {}, {}
    for key, fields in variants.items():
        result = baker.bake(ASSETS / "cornell_box.glb", dataclasses.replace(
            SMALL, resolution=128, light_resolution=128, indirect_visibility="embree", **fields))
        if not errors:
            rows = np.random.default_rng(0).choice(result.texels.count, 400, replace=False)
            exact = _exactly_visible(result, rows)
        total = exact + result.direct[rows].sum(1)
        lit = total > 0
        errors[key] = np.sqrt(np.mean(((result.indirect[rows].sum(1) - exact)[lit] / total[lit]) ** 2))
        visibility[key] = result.report["second_bounce"]["visibility"]
    return errors, visibility


def test_a_node_partly_behind_a_box_counts_for_the_share_of_rays_that_reach_it():
    # The Cornell box's two blocks hide parts of the light-tree nodes the cut keeps. Against
    # one ray per texel and VPL, the visible bake errs (relative to each texel's total light)
    # by what its rays per node resolve: more rays, less error, and at the default 4 a little
    # (measured 1.8% and 1.1% RMSE over 400 texels at 128², 1.6% and 1.5% with the VPLs
    # listed row by row rather than in Morton order: 80 texels, which this test took before,
    # read 0.6% or 0.9% for the same two orders, too few to tell; one ray to one chosen VPL
    # from five probes erred by 48% at some texels of a 64² bake).
    errors, _ = _against_one_ray_per_vpl({samples: {"visibility_samples": samples} for samples in (1, 4)})
    assert errors[4] < errors[1]
    assert errors[4] < 0.015, errors


def test_light_nodes_share_a_ray_only_while_together_they_are_light():
    # One shared answer for many light nodes errs them all alike. A coarse lightmap's tiles hold
    # many light nodes (at 128² with --texel-rays-share 0.003 they carry 5.6% of a tile's light,
    # 1.4% at 1024²), so there a group that carries more than --shared-ray-group-share of its
    # tile's light casts a ray per node. Against one ray per texel and VPL: measured 3.9% RMSE
    # always shared, 1.8% with groups of at most 1% (the defaults, 0.001 and always: 1.26%).
    from baker.traversal import _within_group_share

    row, ancestor, own = np.array([0, 0, 0, 1]), np.array([5, 5, 6, 5]), np.array([1, 2, 3, 4])
    share = np.array([0.004, 0.005, 0.02, 0.002])
    assert _within_group_share(row, ancestor, own, share, 0.01).tolist() == [5, 5, 3, 5]
    assert _within_group_share(row, ancestor, own, share, 0.005).tolist() == [1, 2, 3, 5]
    assert _within_group_share(row, ancestor, own, share, 1.0).tolist() == [5, 5, 6, 5]

    errors, visibility = _against_one_ray_per_vpl(
        {most: {"texel_rays_share": 0.003, "shared_ray_group_share": most} for most in (1.0, 0.01)})
    for most, seen in visibility.items():
        split = seen["light_pairs_in_too_heavy_groups"]
        assert (split > 0) == (most < 1.0), split  # the report says how many pairs lost their shared ray
    assert errors[0.01] < 0.6 * errors[1.0], errors


def test_a_light_node_its_ancestors_probes_missed_takes_their_answer():
    # A cut node under a coarse ancestor whose probes agree, none of whose rays went to one of
    # its own VPLs, may be the part they all missed: it is probed itself where it carries at
    # least --own-probes-share of its tile's light, and a lighter one takes the ancestor's
    # answer (FloorTile_Basic at 1024²: 94% of the nodes probed again were such, 99.2% of them
    # got the ancestor's answer). Against one ray per texel and VPL at 128², measured: 1.2598%
    # RMSE probing every such node (0), 1.2606% at 0.001 (the default), 2.17% taking the answer
    # always (1).
    errors, visibility = _against_one_ray_per_vpl({share: {"own_probes_share": share} for share in (0.0, 0.001, 1.0)})
    taken = {share: v["unsampled_light_nodes"] for share, v in visibility.items()}
    assert taken[0.0] == 0 < taken[0.001] < taken[1.0], taken
    for share in (0.001, 1.0):  # each node taken is one probed the less, and its nine rays spared
        assert visibility[0.0]["probed_fine"] - visibility[share]["probed_fine"] == taken[share]
        assert visibility[share]["rays"] < visibility[0.0]["rays"]
    assert errors[0.001] < 1.02 * errors[0.0], errors
    assert errors[1.0] > 1.3 * errors[0.0], errors  # the rule is what keeps the heavier ones right


def test_a_texel_no_vpl_of_the_node_lights_casts_no_ray():
    # A texel on the floor (z = 0, facing +z) and three nodes of two VPLs each: one below the
    # floor, one above it facing away, one whose quantile VPL (the first) lies below the floor
    # but whose second VPL lights the texel. Only the third casts a ray (to its first target);
    # a pair that casts none sees all of the node (nothing it sends is blocked).
    from baker.kernels.rays import node_ray_masks, ray_shares
    from baker.visibility import NodeReach, RayTargets

    texel_position, texel_normal = np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]])
    vpl_position = np.array([[0, 0, -1], [1, 0, -1], [0, 0, 1], [1, 0, 1], [0, 0, -1], [1, 0, 1]], dtype=float)
    vpl_normal = np.array([[0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, -1]], dtype=float)
    start, stop = np.array([0, 2, 4]), np.array([2, 4, 6])
    box = np.stack([[vpl_position[a:b].min(0), vpl_position[a:b].max(0)] for a, b in zip(start, stop)])
    leaves = np.zeros(3, dtype=np.int64)
    nodes = NodeReach(vpl_start=start, vpl_stop=stop, child_start=leaves, child_count=leaves, parent=np.full(3, -1),
                      box=box, cone_axis=np.zeros((3, 3)), cone_lean=np.full(3, np.inf))
    quantile = start[:, None].copy()  # one sample: each node's first VPL
    mask, count = np.empty(3, dtype=np.int64), np.empty(3, dtype=np.int64)
    targets = RayTargets(  # first targets, each node's first VPL: unlit; no ray ends are needed
        texel_end=np.zeros((1, 3), dtype=np.float32), vpl_position=vpl_position, vpl_normal=vpl_normal,
        vpl_end=np.zeros((6, 3), dtype=np.float32), vpl_area=np.zeros(6),
        representatives=np.repeat(start[:, None], 2, axis=1), extremes=np.repeat(start[:, None], 6, axis=1),
        nodes=nodes)
    node_ray_masks(np.zeros(3, dtype=np.int64), np.arange(3), quantile, texel_position, texel_normal, targets, mask,
                   count)
    assert mask.tolist() == [0, 0, 1] and count.tolist() == [0, 0, 1]
    share = np.empty(3, dtype=np.float32)
    first_ray = np.r_[0, np.cumsum(count)]
    ray_shares(first_ray, np.zeros(1, dtype=np.float32), np.ones(1), share)
    assert share.tolist() == [1.0, 1.0, 0.0]


def test_a_node_is_proved_dark_down_its_subtree():
    # A floor texel at the origin facing +z; node 0 has leaves 1 (VPLs on the floor, facing up
    # as the texel: a plane's own VPLs, which their box cannot tell) and 2 (VPLs above the
    # floor facing up: the texel lies behind their plane). Node 0's box spans the floor and
    # its cone is wide, so only its leaves prove it dark. A ceiling VPL facing down, added to
    # leaf 2, lights the texel; leaf 1 stays dark.
    from baker.kernels.rays import any_carries
    from baker.visibility import NodeReach

    up, down = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])

    def reach(position, normal, start, stop):
        box = np.stack([[position[a:b].min(0), position[a:b].max(0)] for a, b in zip(start, stop)])
        axis = np.stack([normal[a:b].mean(0) / np.linalg.norm(normal[a:b].mean(0)) for a, b in zip(start, stop)])
        lean = np.array([np.linalg.norm(normal[a:b] - axis[i], axis=1).max() + 1e-7
                         for i, (a, b) in enumerate(zip(start, stop))])
        lean[0] = np.inf  # the root: any normal
        return NodeReach(vpl_start=np.array(start), vpl_stop=np.array(stop), child_start=np.array([1, 0, 0]),
                         child_count=np.array([2, 0, 0]), parent=np.array([-1, 0, 0]), box=box, cone_axis=axis,
                         cone_lean=lean)

    position = np.array([[-1, 0, 0], [1, 1, 0], [0, 0, 1], [1, 0, 2]], dtype=float)
    normal = np.array([up, up, up, up])
    nodes = reach(position, normal, [0, 0, 2], [4, 2, 4])
    assert not any_carries(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0, position, normal, nodes)
    position = np.vstack([position, [[0.5, 0.0, 2.0]]])
    normal = np.vstack([normal, [down]])
    nodes = reach(position, normal, [0, 0, 2], [5, 2, 5])
    assert any_carries(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0, position, normal, nodes)
    assert not any_carries(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1, position, normal, nodes)


def test_probes_a_node_does_not_light_have_no_say():
    # Nine probes per cut node, NaN where the node lights the probe texel not at all: the lit
    # ones decide (agreeing: their share; differing: mixed), and a node lighting none is
    # evaluated as blocked with all its light in the estimate (NO_PROBE_LIT).
    from baker.kernels.cut_pairs import NO_PROBE_LIT, probe_verdicts

    nan = np.nan
    share = np.array([[nan] * 9, [nan, 1, 1, nan, 1, 1, 1, 1, 1], [0, nan, 1, 1, 1, 1, 1, 1, 1], [0] * 9],
                     dtype=np.float32)
    visible = np.empty((1, 4), dtype=np.float32)
    mixed, mixed_row, mixed_start, blocked, dark = probe_verdicts(share, np.array([4]), visible)
    assert visible.tolist() == [[NO_PROBE_LIT, 1.0, -1.0, 0.0]]
    assert mixed.tolist() == [2] and mixed_start.tolist() == [0, 1] and blocked == 1 and dark.tolist() == [1]


def _one_ray_per_vpl_of_the_cut(result, options, tiles, seed=0):
    """Slow reference for the visibility estimate: a texel of each of `tiles` random texel
    tiles, and for each its bake's own cut (the same nodes, exact, approximated or pruned as
    blocked) with every VPL of every node traced by its own ray: an exact node adds what its
    VPLs that arrive give, an approximated or pruned one its representative's light times the
    share of its light that arrives. The bake's value differs from this by its visibility's
    error alone. Returns (texel rows, that value, the unoccluded sum over every VPL but those
    of the nodes pruned from its tile's cut: what the bound is about), in the bake's units."""
    import math

    from baker.bounces import stored_besides
    from baker.gather import plan_indirect
    from baker.geometry import build_soup
    from baker.kernels.tree_gather import CUT_EXACT, CUT_PRUNED
    from baker.traversal import evaluated_cuts
    from baker.visibility import Occluder

    texels, scene = result.texels, result.scene
    occluder = Occluder.build(build_soup(scene, result.atlas).positions, 0.5 * (scene.bounds[0] + scene.bounds[1]),
                              scene.extent)
    plan = plan_indirect(texels, result.light_gbuffers, scene.lights, options, scene.bounds, occluder,
                         known_light=stored_besides(result.direct, options))
    tree, cells, size = plan.tree, plan.tiles, plan.frame.size
    rng = np.random.default_rng(seed)
    # `tiles` tiles, drawn at random (with repeats where the lightmap has fewer, each draw a
    # texel of its own)
    group = np.sort(rng.choice(len(cells.radius), tiles, replace=len(cells.radius) < tiles)).astype(np.int64)
    nodes, kind, count = evaluated_cuts(texels, plan.texel_position, tree, cells, options, plan.method, occluder,
                                        plan.vpl_triangle, group, plan.known_light, plan.frame)
    light = tree.weight.sum(1)

    def term(p, n, q, m, disk):  # the gather's G, tree units (0 where the two points coincide, as there)
        d = q - p
        d2 = (d * d).sum(1)
        d1 = np.where(d2 > 0, np.sqrt(d2), 1.0)
        g = np.clip(d @ n / d1, 0, None) * np.clip(-(d * m).sum(1) / d1, 0, None) / (math.pi * (d2 + disk))
        return np.where(d2 > 0, g, 0.0)

    rows, traced, unoccluded = [], [], []
    everything = np.arange(len(light))
    for g, t in enumerate(group):
        members = cells.texel_order[cells.tile_start[t]:cells.tile_start[t + 1]]
        i = members[rng.integers(0, len(members))]
        p, n = plan.texel_position[i], texels.normal[i]
        cut, cut_kind = nodes[g, :count[g]], kind[g, :count[g]]
        is_exact = cut_kind == CUT_EXACT
        kept = np.ones(len(light), dtype=bool)
        for m in cut[cut_kind == CUT_PRUNED]:
            kept[tree.vpl_start[m]:tree.vpl_stop[m]] = False
        unoccluded.append((light * term(p, n, tree.position, tree.normal, tree.disk))[kept].sum() / size**2)
        rows.append(i)
        if len(cut) == 0:
            traced.append(0.0)
            continue
        sizes = tree.vpl_stop[cut] - tree.vpl_start[cut]
        vpl = np.concatenate([everything[a:b] for a, b in zip(tree.vpl_start[cut], tree.vpl_stop[cut])])
        lit = light[vpl] * term(p, n, tree.position[vpl], tree.normal[vpl], tree.disk[vpl])
        carry = np.flatnonzero(lit > 0)
        arrives = np.zeros(len(vpl))
        arrives[carry[~occluder.blocked(
            np.repeat(texels.position[i][None], len(carry), 0), np.repeat(texels.geometric_normal[i][None], len(carry), 0),
            tree.world_position[vpl[carry]], tree.normal[vpl[carry]], np.full(len(carry), texels.texel_triangle[i]),
            plan.vpl_triangle[vpl[carry]])]] = 1.0
        starts = np.r_[0, np.cumsum(sizes)[:-1]]
        seen, total = np.add.reduceat(lit * arrives, starts), np.add.reduceat(lit, starts)
        representative = tree.weight_sum[cut].sum(1) * term(p, n, tree.rep_position[cut], tree.cone_axis[cut],
                                                            tree.rep_disk[cut])
        share = np.divide(seen, total, out=np.zeros_like(total), where=total > 0)
        traced.append(np.where(is_exact, seen, representative * share).sum() / size**2)
    return np.array(rows), np.array(traced), np.array(unoccluded)


@pytest.mark.parametrize("asset", sorted(p.name for p in ASSETS.glob("*.glb")))
def test_the_visibility_estimate_holds_against_one_ray_per_vpl(asset):
    # One texel of each of 300 tiles of every bundled asset, against its own cut traced VPL by
    # VPL: the estimate is at least the visibility's error at 90% of them and, on average, at
    # most 4x that error (or, where visibility errs by nothing, below 0.1% of the light).
    # Differences of 1e-5 of the light a texel stores (what the lightmap holds, direct light
    # too: --tolerance-of lightmap) are in neither. Relative to the second bounce alone, 80% of
    # the doghouse's texels are covered: its coarse cuts in direct light have tiles whose nodes
    # all agree, estimated at 0, and miss by 5.6e-4 of the bounce (median), 1.5e-6 of what the
    # texel stores. The certified bound holds against the unoccluded sum over every VPL the cut kept.
    options = dataclasses.replace(SMALL, gather="tree", indirect_visibility="embree")
    result = baker.bake(ASSETS / asset, options)
    rows, traced, unoccluded = _one_ray_per_vpl_of_the_cut(result, options, 300)
    value = result.indirect[rows].sum(1)
    estimate, error = result.visibility_error[rows], np.abs(value - traced)
    lit = (value > 0) | (traced > 0)
    assert lit.sum() > 80
    stored = value + result.direct[rows].sum(1)
    value, estimate, error, stored = value[lit], estimate[lit], error[lit], stored[lit]
    assert np.mean(estimate + 1e-5 * stored >= error) >= 0.9
    assert estimate.mean() <= 4 * error.mean() + 1e-3 * value.mean()
    bake_unoccluded = result.indirect_unoccluded[rows]
    assert np.all(np.abs(bake_unoccluded - unoccluded) <= result.indirect_bound[rows] * (1 + 1e-9) + 1e-5 * unoccluded)
    info = result.report["second_bounce"]["error"]
    assert set(info) == {"certified", "approximation_measured", "visibility_estimate"}
    assert info["approximation_measured"]["rmse_relative"] <= info["certified"]["mean_relative"]
    # --tolerance 0.01 of the light the texel stores (--tolerance-of lightmap), or of the
    # gather's own where the lightmap stores nothing besides it
    measured = info["approximation_measured"]
    assert measured.get("of_stored_light", measured)["rmse_relative"] < 0.01
    assert info["visibility_estimate"]["mean_relative"] < 0.05


def test_light_nodes_under_one_coarse_ancestor_share_a_ray_per_texel(tmp_path):
    # A roof tile's beams half-block most paths: most nodes its tiles' probes disagree on are
    # light ones, one ray per texel each. Sharing that ray among the light nodes under one
    # ancestor the tile sees under 0.4 rad casts 1.7x fewer of them (measured at 128²: 2.9e5
    # texel pairs, 1.7e5 rays; before nodes that light no probe stopped counting as disagreed
    # on, 1.10e6 and 4.5e5) at the error a ray per node has against one ray per VPL of the
    # cut (then: relative RMSE 27.1% both, mean absolute 5.33% alone, 5.31% shared; at 512², 8.8x
    # fewer, 26.2% both, 3.66% and 3.71%). The rays saved are the light rays saved.
    import json

    from tools.bench_real import rig

    asset = real_asset("quaternius_modular_scifi/RoofTile_Empty.glb")
    lights = rig(asset, tmp_path)
    errors, visibility = {}, {}
    for angle in (0.0, 0.4):
        # (cuts as fine as the bounce's own light asks: at the defaults' coarser ones in direct
        # light, fewer light nodes share an ancestor, and the shared rays were 0.61 of the pairs)
        options = baker.BakeOptions(resolution=128, light_resolution=128, gather="tree", indirect_visibility="embree",
                                    shared_ray_angle=angle, tolerance_of="gather")
        result = baker.bake(asset, options, lights_file=lights)
        rows, traced, _ = _one_ray_per_vpl_of_the_cut(result, options, 300)
        error = result.indirect[rows].sum(1) - traced
        errors[angle] = (np.sqrt(np.mean(error**2)) / traced.mean(), np.mean(np.abs(error)) / traced.mean())
        visibility[angle] = result.report["second_bounce"]["visibility"]
    assert json.dumps(visibility[0.4])  # plain numbers in the report
    alone, shared = visibility[0.0], visibility[0.4]
    assert alone["light_texel_rays"] == alone["light_texel_pairs"] > 10**5
    assert shared["light_texel_pairs"] == alone["light_texel_pairs"]
    assert shared["light_texel_rays"] < 0.6 * shared["light_texel_pairs"]
    assert alone["rays"] - shared["rays"] >= 0.9 * (alone["light_texel_rays"] - shared["light_texel_rays"])
    for measure in (0, 1):
        assert errors[0.4][measure] <= 1.05 * errors[0.0][measure] + 0.002, errors


def test_the_error_report_holds_texels_darker_than_the_floor_to_the_floor():
    # Two lit texels, one at 1e-12 of the floor: their errors are relative to their value or
    # to the floor, whichever is larger, and the dark one is counted apart.
    from baker.gather import SecondBounce
    from baker.pipeline import error_report

    floor = 1e-3
    irradiance = np.array([[1.0, 0.0, 0.0], [1e-15, 0.0, 0.0]])
    second = SecondBounce(irradiance=irradiance, bound=np.array([0.01, 1e-4]), unoccluded=np.array([1.0, 1e-15]),
                          visibility_error=np.array([0.02, 1e-4]),
                          info={"tolerance_floor_irradiance": floor, "visibility": {"mode": "embree"}})
    report = error_report(second)
    estimate = report["visibility_estimate"]
    assert estimate["texels_below_floor"] == 1
    assert estimate["mean_relative"] == pytest.approx((0.02 + 1e-4 / floor) / 2)
    assert report["certified"]["texels_below_floor"] == 1
    assert report["certified"]["mean_relative"] == pytest.approx(0.01)


def test_the_agreed_calibration_draws_its_pairs_by_light():
    # A texel's agreed estimate sums the model times each node's light, so the calibration
    # checks agreed pairs drawn by their share of the tile's light, each draw counting the
    # group's agreed light over the draws: a node that carries none is never checked, and
    # neither are mixed nodes (-1) or nodes that light no probe. Drawn alike, the many light
    # nodes set the factor for the heavy ones (grass-trees-tall at 1024²: estimate 21% -> 46%
    # with --own-probes-share 0.001 drawn alike, 10.5% -> 12.8% drawn by light).
    from baker.kernels.cut_pairs import NO_PROBE_LIT
    from baker.traversal import _Calibration

    calibration = _Calibration()
    visible = np.array([[1.0, 0.0, 1.0, -1.0, NO_PROBE_LIT]], dtype=np.float32)
    row, column, node = np.zeros(5, dtype=np.int64), np.arange(5), np.array([10, 11, 12, 13, 14])
    light_share = np.array([0.6, 0.0, 0.2, 0.15, 0.05])
    order, tile_start = np.arange(4), np.array([0, 4])
    for _ in range(200):
        calibration.add_agreed(np.array([0]), row, column, node, visible, np.full(1, 0.01), order, tile_start,
                               light_share)
    drawn, weight = np.concatenate(calibration.node), np.concatenate(calibration.weight)
    assert set(drawn.tolist()) == {10, 12}  # agreed and lit
    assert abs(np.mean(drawn == 10) - 0.75) < 0.05  # 0.6 of the 0.8 of agreed light
    assert np.allclose(weight, 0.8 / 3)  # three agreed pairs, three draws, 0.8 of the light
    before = len(calibration.node)
    calibration.add_agreed(np.array([0]), row, column, node, visible, np.full(1, 0.01), order, tile_start,
                           np.zeros(5))
    assert len(calibration.node) == before  # no agreed light: nothing to weigh


def test_nodes_all_probes_find_blocked_are_pruned_from_the_cut():
    # Two rooms through a wall: a tile's probes find most of the other room's nodes blocked, and
    # the tree is not refined under those. The lightmap stays what a cut refined everywhere
    # gives, within the visibility estimate's reach, and the pruned light is in that estimate.
    options = dataclasses.replace(SMALL, indirect_visibility="embree")
    pruned = baker.bake(ASSETS / "two_rooms.glb", options)
    refined = baker.bake(ASSETS / "two_rooms.glb", dataclasses.replace(options, prune_blocked=False))
    on, off = (r.report["second_bounce"]["visibility"] for r in (pruned, refined))
    assert on["pruned_blocked"] + on["pruned_lighting_no_probe"] > 0
    assert off["pruned_blocked"] == off["pruned_lighting_no_probe"] == 0
    assert on["cut_nodes"] < off["cut_nodes"]
    value, reference = pruned.indirect.sum(axis=1), refined.indirect.sum(axis=1)
    lit = reference > 1e-3 * reference.max()
    assert np.sqrt(np.mean((value[lit] - reference[lit]) ** 2)) < 0.02 * reference[lit].mean()
    assert np.all(np.isfinite(pruned.indirect)) and np.all(pruned.indirect >= 0)
    measured = pruned.report["second_bounce"]["error"]["approximation_measured"]
    assert "pruned" in measured["against"] and measured["rmse_relative"] < 0.01


def test_the_exact_sum_outside_pruned_ranges_is_the_exact_sum_over_the_rest():
    from baker.kernels.tree_gather import TreeVpls, exact_outside

    rng = np.random.default_rng(3)
    k = 5000  # more than one run of VPLs
    position, normal = rng.normal(size=(k, 3)), rng.normal(size=(k, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    light, disk = rng.random(k), 1e-3 * rng.random(k)
    vpls = TreeVpls(*(np.ascontiguousarray(c) for c in (*position.T, *normal.T, light, disk)))
    texel_position, texel_normal = rng.normal(size=(3, 3)), np.array([[0.0, 0.0, 1.0]] * 3)
    starts, stops = np.array([0, 100, 2047, 4990, 10]), np.array([50, 2040, 2060, 5000, 4999])
    first = np.array([0, 4, 4, 5])  # texel 0: four ranges, texel 1: none, texel 2: nearly all
    out = np.zeros(3)
    exact_outside(np.arange(3), texel_position, texel_normal, vpls, 0.0, starts, stops, first, out)
    for i in range(3):
        kept = np.ones(k, dtype=bool)
        for s in range(first[i], first[i + 1]):
            kept[starts[s]:stops[s]] = False
        d = position - texel_position[i]
        d2 = (d * d).sum(axis=1)
        term = (np.clip(d @ texel_normal[i], 0, None) * np.clip(-(d * normal).sum(axis=1), 0, None)
                / (np.sqrt(d2) * np.sqrt(d2) * np.pi * (d2 + disk)))
        assert out[i] == pytest.approx((light * term)[kept].sum(), rel=1e-12)
