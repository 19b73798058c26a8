"""Embree visibility: the second bounce stops at walls, and exact ray-traced direct shadows."""

import dataclasses

import numpy as np
import pytest
from conftest import ASSETS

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
    # (the automatic sizes are smaller with rays), so the same traversal is compared.
    s = scale
    scene = [part("ground", quad((-3 * s, 0, 3 * s), (6 * s, 0, 0), (0, 0, -6 * s))),
             part("block", box((-0.5 * s, 0.0, -0.5 * s), (0.5 * s, 1.0 * s, 0.5 * s)), color=(0.9, 0.2, 0.2))]
    path = write_scene(tmp_path / "open.glb", scene, [point_light((1.5 * s, 3 * s, 1 * s), intensity=20.0 * s * s)])
    plain = baker.bake(path, dataclasses.replace(SMALL, indirect_visibility="none", leaf_pixels=2,
                                                  tile_texels=32))
    traced = baker.bake(path, dataclasses.replace(SMALL, indirect_visibility="embree"))
    assert traced.report["second_bounce"]["tree"]["tile_texels"] == 32
    assert traced.report["second_bounce"]["tree"]["leaf_pixels"] == 2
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


def test_a_node_partly_behind_a_box_counts_for_the_share_of_rays_that_reach_it():
    # The Cornell box's two blocks hide parts of the light-tree nodes the cut keeps. Against
    # one ray per texel and VPL, the visible bake errs (relative to each texel's total light)
    # by what its rays per node resolve: more rays, less error, and at the default 4 a little
    # (measured 1.8% and 1.1% RMSE over 400 texels at 128², 1.6% and 1.5% with the VPLs
    # listed row by row rather than in Morton order: 80 texels, which this test took before,
    # read 0.6% or 0.9% for the same two orders, too few to tell; one ray to one chosen VPL
    # from five probes erred by 48% at some texels of a 64² bake).
    rng = np.random.default_rng(0)
    errors = {}
    for samples in (1, 4):
        result = baker.bake(ASSETS / "cornell_box.glb", dataclasses.replace(
            SMALL, resolution=128, light_resolution=128, indirect_visibility="embree", visibility_samples=samples))
        if not errors:
            rows = rng.choice(result.texels.count, 400, replace=False)
            exact = _exactly_visible(result, rows)
        total = exact + result.direct[rows].sum(1)
        lit = total > 0
        errors[samples] = np.sqrt(np.mean(((result.indirect[rows].sum(1) - exact)[lit] / total[lit]) ** 2))
    assert errors[4] < errors[1]
    assert errors[4] < 0.015, errors
