"""Quad-trees over the light images and the tree gather: structure, lossless modes, bounds."""

import dataclasses

import numpy as np
import pytest
from conftest import ASSETS

import baker
from baker.bounces import stored_besides
from baker.gather import indirect_light
from baker.light_tree import CELL_SPACINGS, build_light_tree, build_texel_tiles
from baker.scene_builder import part, point_light, quad, write_scene

BUNDLED = sorted(p.name for p in ASSETS.glob("*.glb"))
SMALL = baker.BakeOptions(resolution=48, light_resolution=64)


@pytest.fixture(scope="module")
def exact_bakes():
    """Bakes whose indirect light is the float64 double loop, the plainest sum to compare the
    tree gather with (its float32 blocks are offset from each tile's centre, so they keep more
    digits for nearly unlit texels than the exact kernel's scene-wide coordinates)."""
    return {asset: baker.bake(ASSETS / asset, dataclasses.replace(SMALL, gather="naive")) for asset in BUNDLED}


@pytest.mark.parametrize("leaf_pixels", [1, 2, 4])
def test_every_node_bounds_its_vpls(exact_bakes, leaf_pixels):
    result = exact_bakes["cornell_box.glb"]
    vpls = result.light_gbuffers.vpls
    weight = vpls.albedo * vpls.flux
    tree = build_light_tree(vpls.position, vpls.normal, weight, vpls.area / np.pi, vpls.view, vpls.pixel,
                            leaf_pixels=leaf_pixels)
    leaves = tree.child_count == 0
    block = vpls.pixel[tree.order] // leaf_pixels
    for m in np.flatnonzero(leaves)[:200]:  # a leaf is one block of pixels of one view
        a, b = tree.vpl_start[m], tree.vpl_stop[m]
        assert len(np.unique(block[a:b], axis=0)) == 1 and len(np.unique(vpls.view[tree.order[a:b]])) == 1
    facing = np.argmax(np.abs(vpls.normal), axis=1) * 2 + (vpls.normal.max(axis=1) == np.abs(vpls.normal).max(axis=1))
    assert len(tree.roots) == len(set(zip(vpls.view.tolist(), facing.tolist())))
    for m in range(len(tree.vpl_start)):
        a, b = tree.vpl_start[m], tree.vpl_stop[m]
        p = tree.position[a:b]
        assert np.all(p >= tree.box_min[m] - 1e-12) and np.all(p <= tree.box_max[m] + 1e-12)
        assert np.all(np.linalg.norm(p - tree.sphere_centre[m], axis=1) <= tree.sphere_radius[m] + 1e-12)
        angle = np.arccos(np.clip(tree.normal[a:b] @ tree.cone_axis[m], -1, 1))
        assert tree.cone_angle[m] >= np.pi or np.all(angle <= tree.cone_angle[m] + 1e-9)
        np.testing.assert_allclose(tree.weight[a:b].sum(0), tree.weight_sum[m], rtol=1e-12)
        # The visibility rays' ends: VPLs of the node, the brightest, and the farthest along each axis.
        assert a <= tree.rep_vpl[m] < b and a <= tree.central_vpl[m] < b
        assert tree.weight[tree.rep_vpl[m]].sum() == tree.weight[a:b].sum(1).max()
        np.testing.assert_array_equal(tree.position[tree.extreme_vpl[m], [0, 0, 1, 1, 2, 2]],
                                      np.ravel([(p[:, c].min(), p[:, c].max()) for c in range(3)]))
        if tree.child_count[m]:
            kids = range(tree.child_start[m], tree.child_start[m] + tree.child_count[m])
            assert tree.vpl_start[kids[0]] == a and tree.vpl_stop[kids[-1]] == b
            assert all(tree.vpl_stop[k] == tree.vpl_start[k + 1] for k in kids[:-1])


@pytest.mark.parametrize("method", ["intensity", "distance"])
@pytest.mark.parametrize("asset", BUNDLED)
def test_lossless_modes_match_the_exact_gather(exact_bakes, asset, method):
    result = exact_bakes[asset]
    options = dataclasses.replace(SMALL, gather=method)
    second = indirect_light(result.texels, result.light_gbuffers, result.scene.lights, options,
                            result.scene.bounds)
    got, bound, info = second.irradiance, second.bound, second.info
    np.testing.assert_allclose(got, result.indirect, rtol=1e-5, atol=1e-12 * result.indirect.max())
    assert info["method"] == method and info["nodes_approximated"] == 0


def test_tiles_hold_every_texel_once_and_stay_small():
    # Morton runs leap across sparse regions (at 128² a tile of the Cornell box reached 17 texel
    # spacings from its centre); tiles also break at octree cells at least CELL_SPACINGS and
    # less than twice that wide, so none reaches beyond such a cell's half-diagonal.
    result = baker.bake(ASSETS / "cornell_box.glb", dataclasses.replace(SMALL, resolution=128, light_resolution=32,
                                                                        gather="exact"))
    position = result.texels.position
    for tile_texels in (16, 32):
        tiles = build_texel_tiles(position, result.texels.normal, result.texels.instance, tile_texels)
        np.testing.assert_array_equal(np.sort(tiles.texel_order), np.arange(result.texels.count))
        assert np.diff(tiles.tile_start).max() <= tile_texels
        spacing = np.median(np.linalg.norm(np.diff(position[tiles.texel_order], axis=0), axis=1))
        assert tiles.radius.max() <= CELL_SPACINGS * np.sqrt(3) * spacing
        # Each tile's sphere, normal cone and slab hold every texel of it (the traversal's bounds rest on them).
        tile = np.repeat(np.arange(len(tiles.radius)), np.diff(tiles.tile_start))
        p, n = position[tiles.texel_order], result.texels.normal[tiles.texel_order]
        offset = p - tiles.centre[tile]
        assert np.all(np.linalg.norm(offset, axis=1) <= tiles.radius[tile])
        cos = np.clip(np.einsum("nc,nc->n", n, tiles.cone_axis[tile]), -1, 1)
        assert np.all(np.arccos(cos) <= tiles.cone_angle[tile])
        assert np.all(np.abs(np.einsum("nc,nc->n", offset, tiles.cone_axis[tile])) <= tiles.thickness[tile])
        assert np.all(tiles.cone_angle < np.pi)  # the box's faces: no tile's normals cancel


@pytest.mark.parametrize(("leaf_pixels", "tile_texels"), [(1, 7), (8, 300)])
def test_lossless_modes_match_the_exact_gather_at_any_leaf_and_tile_size(exact_bakes, leaf_pixels, tile_texels):
    result = exact_bakes["cornell_box.glb"]
    options = dataclasses.replace(SMALL, gather="distance", leaf_pixels=leaf_pixels, tile_texels=tile_texels)
    second = indirect_light(result.texels, result.light_gbuffers, result.scene.lights, options,
                            result.scene.bounds)
    got, info = second.irradiance, second.info
    np.testing.assert_allclose(got, result.indirect, rtol=1e-5, atol=1e-12 * result.indirect.max())
    assert info["tree"]["leaf_pixels"] == leaf_pixels and info["tree"]["tile_texels"] == tile_texels


@pytest.mark.parametrize("tolerance", [0.1, 0.03, 0.01])
@pytest.mark.parametrize("asset", BUNDLED)
def test_approximation_error_stays_within_its_bound(exact_bakes, asset, tolerance):
    result = exact_bakes[asset]
    options = dataclasses.replace(SMALL, gather="tree", tolerance=tolerance)
    second = indirect_light(result.texels, result.light_gbuffers, result.scene.lights, options,
                            result.scene.bounds)
    got, bound, info = second.irradiance, second.bound, second.info
    error = np.abs(got.sum(1) - result.indirect.sum(1))
    # The bound is certified: the measured error of every texel is within it, up to the
    # rounding of the tree's float32 evaluation, relative to the texel's own value (measured
    # at most 9e-7 in the lossless modes, which are held to 1e-5 too).
    value = result.indirect.sum(1)
    assert np.all(error <= bound * (1 + 1e-9) + 1e-5 * value + 1e-9 * value.max())
    if tolerance == 0.1:
        assert info["nodes_approximated"] > 0  # the approximation does happen


@pytest.mark.parametrize("asset", ["cornell_box.glb", "doghouse.glb"])
def test_a_tolerance_of_the_lightmap_counts_the_direct_light_the_texel_stores(exact_bakes, asset):
    # --tolerance-of lightmap (the default): the tree's nodes stand for their VPLs once their
    # bounds are under --tolerance of what the texel stores, direct light included. Under direct
    # light it refines less; its error, relative to the texel's whole light, stays within the
    # tolerance; and its bound is as certified as ever.
    result = exact_bakes[asset]
    options = dataclasses.replace(SMALL, gather="tree", tolerance=0.01, tile_texels=16)
    known = stored_besides(result.direct, options)
    run = (result.texels, result.light_gbuffers, result.scene.lights, options, result.scene.bounds)
    of_gather, of_lightmap = indirect_light(*run), indirect_light(*run, known_light=known)
    assert of_lightmap.info["cost_pairs"] < of_gather.info["cost_pairs"]
    assert "lightmap stores" in of_lightmap.info["tree"]["tolerance_of"]
    assert "lightmap stores" not in of_gather.info["tree"]["tolerance_of"]
    value = result.indirect.sum(1)
    error = np.abs(of_lightmap.irradiance.sum(1) - value)
    assert np.all(error <= of_lightmap.bound * (1 + 1e-9) + 1e-5 * value + 1e-9 * value.max())
    stored = value + known.sum(1)
    lit = stored > 1e-3 * stored.max()
    assert np.sqrt(np.mean((error[lit] / stored[lit]) ** 2)) <= options.tolerance
    measured = of_lightmap.info["approximation_measured"]["of_stored_light"]
    assert measured["rmse_relative"] <= options.tolerance


def test_what_the_lightmap_stores_besides_a_gather():
    direct = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]])
    earlier = np.array([[0.5, 0.5, 0.5], [1.0, 0.0, 0.0]])
    options = baker.BakeOptions()
    assert stored_besides(direct, options) is direct  # alone, itself: no copy of a big lightmap's
    assert stored_besides(direct, options, earlier).tolist() == (direct + earlier).tolist()
    assert direct.sum() == 6.0  # added into a new array, not into the direct light
    # the direct light is no part of an indirect-only lightmap; with --tolerance-of gather, nothing counts
    indirect_only = dataclasses.replace(options, lightmap_content="indirect")
    assert stored_besides(direct, indirect_only, earlier) is earlier
    assert stored_besides(direct, indirect_only) is None
    assert stored_besides(direct, dataclasses.replace(options, tolerance_of="gather"), earlier) is None


def test_a_surface_and_its_own_light_are_proved_to_exchange_nothing(tmp_path):
    # A lit floor alone: every VPL lies on the receivers' plane and faces as they do, so no
    # pair exchanges light, though the nodes touch the tiles (no distance bound holds). The
    # bound on both cosines from the normals alone proves it at the roots: no pair is evaluated.
    floor = part("floor", quad((-2, 0, 2), (4, 0, 0), (0, 0, -4)))
    path = write_scene(tmp_path / "floor.glb", [floor], [point_light((0.3, 1.0, -0.2), intensity=5.0)])
    result = baker.bake(path, dataclasses.replace(SMALL, resolution=64, gather="tree", indirect_visibility="none"))
    info = result.report["second_bounce"]
    assert info["vpls_used"] > 1000 and info["texels"] == result.texels.count
    assert info["pairs_evaluated"] == 0 and info["nodes_approximated"] > 0
    assert np.all(result.indirect == 0.0)


def test_auto_chooses_exact_where_the_tree_cannot_prune_and_says_so():
    # The report's second scene: one small spot of direct light, so few VPLs and nothing to prune.
    # Visibility off: with it, the gather must follow the tree's cut (where its rays go).
    result = baker.bake(ASSETS / "spot_room.glb", dataclasses.replace(SMALL, gather="auto", indirect_visibility="none"))
    info = result.report["second_bounce"]
    assert info["method"] == "exact" and info["auto"]["chosen"] == "exact"
    assert "exact" in info["auto"]["why"]


def test_auto_takes_the_tree_for_a_small_lightmap_with_many_vpls():
    # 2000 texels x 8e4 VPLs: the tree took 38 ms, the exact sum 146 ms (tile counts are no
    # measure of that: a tile holds 128 texels, fewer at chart borders).
    result = baker.bake(ASSETS / "cornell_box.glb", dataclasses.replace(SMALL, resolution=64, light_resolution=128,
                                                                        gather="auto", indirect_visibility="none"))
    info = result.report["second_bounce"]
    assert result.texels.count < 2500 and info["vpls_used"] > 50000
    assert info["method"] == "tree" and info["auto"]["sampled_tiles"] > 0, info["auto"]


def test_auto_never_loses_accuracy_against_the_tolerance():
    # Large enough (192², 6x128²) that auto picks the tree; the reference is the exact kernel.
    options = baker.BakeOptions(resolution=192, light_resolution=128, gather="exact")
    for asset in ("cornell_box.glb", "cube_lights.glb"):
        result = baker.bake(ASSETS / asset, options)
        value = result.indirect.sum(1)
        lit = value > 1e-3 * value.max()
        for sparse_levels in (0, 2):  # every texel gathered; the default sparse receivers
            auto = dataclasses.replace(options, gather="auto", tolerance=0.01, sparse_levels=sparse_levels)
            second = indirect_light(result.texels, result.light_gbuffers, result.scene.lights, auto,
                                    result.scene.bounds)
            got, bound, info = second.irradiance, second.bound, second.info
            assert info["method"] == "tree" and info["auto"]["chosen"] == "tree"
            error = np.abs(got.sum(1) - value)
            if not sparse_levels:  # certified per texel, up to the exact kernel's float32 rounding (below 4e-7)
                assert np.all(error <= bound * (1 + 1e-9) + 1e-6 * value + 1e-12 * value.max())
            assert np.sqrt(np.mean((error[lit] / value[lit]) ** 2)) <= auto.tolerance


def test_error_images_show_the_bound_and_the_approximated_texels(tmp_path):
    from baker.cli import main
    from baker.export import read_exr

    assert main([str(ASSETS / "cube_lights.glb"), "--out", str(tmp_path / "lm.exr"), "--resolution", "48",
                 "--light-resolution", "64", "--gather", "tree", "--tolerance", "0.1", "--error-images",
                 "--no-mesh"]) == 0
    bound, header = read_exr(tmp_path / "lm.bound.exr")
    assert header["format"] == "float" and bound.shape[2] == 1 and bound.max() > 0
    from PIL import Image

    mask = np.asarray(Image.open(tmp_path / "lm.approximated.png"))
    assert mask.shape == bound.shape[:2] and mask.max() == 255
    assert np.all(mask[bound[:, :, 0] > 0] == 255)  # a texel with a bound was approximated


def test_auto_bakes_every_lightmap_size_and_tile_size_that_holds_the_charts(tmp_path):
    # A floor and one light: at 40² the lightmap has over 1024 texels (auto samples tiles) but
    # only 11 tiles of 128, fewer than auto's smallest sample of 16; that crashed. Sizes too
    # small for the charts end in a BakeError that says so, never in an internal error.
    path = write_scene(tmp_path / "floor.glb", [part("floor", quad((-10, 0, 10), (20, 0, 0), (0, 0, -20)))],
                       [point_light((0, 3, 0), intensity=50)])
    sampled_few_tiles = False
    for resolution in (1, 2, 3, 5, 8, 16, 33, 40, 48, 64):
        for tile_texels in (0, 1, 7, 5000):
            options = baker.BakeOptions(resolution=resolution, light_resolution=32, tile_texels=tile_texels)
            try:
                result = baker.bake(path, options)
            except baker.BakeError as error:
                assert resolution <= 2 and "too small" in str(error), (resolution, tile_texels, error)
                continue
            assert np.all(np.isfinite(result.lightmap)) and result.lightmap.min() > 0
            info = result.report["second_bounce"]
            if info["auto"].get("sampled_tiles") and info["tree"]["tiles"] < 16:
                sampled_few_tiles = True
                assert info["auto"]["sampled_tiles"] == info["tree"]["tiles"]
    assert sampled_few_tiles


def test_a_flat_tiles_bound_holds_for_a_node_just_behind_its_plane():
    # A flat tile (normals within 5e-7 rad of +z, texels on z = 0) and a flat node of VPLs
    # 1e-7 below that plane, from 0.1 to 3 beyond the tile's sphere. A texel whose normal leans
    # towards the node sees its far VPLs above its own horizon: cos θp = 5e-7 - 1e-7 / d > 0
    # at d = 3. The bound h / d_min + lean said cos θp <= -5e-7 (the node discarded); for
    # h < 0 it is h / d_max + lean.
    from baker.kernels.tree_gather import TreeArrays, _bounds

    lean, depth = 5e-7, 1e-7
    box_min, box_max = np.array([[1.1, -0.1, -depth]]), np.array([[4.0, 0.1, -depth]])
    axis = np.array([-0.5, 0.0, 1.0]) / np.hypot(0.5, 1.0)  # the VPLs face up and towards the tile
    one = np.ones(1)
    tree = TreeArrays(
        vpl_position=np.zeros((1, 3)), vpl_normal=np.zeros((1, 3)), vpl_weight=np.ones((1, 3)), vpl_area=one,
        vpl_start=np.zeros(1, np.int64), vpl_stop=np.ones(1, np.int64), child_start=np.zeros(1, np.int64),
        child_count=np.zeros(1, np.int64), weight_sum=np.ones((1, 3)), weight_max=one, box_min=box_min,
        box_max=box_max, sphere_centre=0.5 * (box_min + box_max),
        sphere_radius=np.array([np.linalg.norm(box_max - box_min) / 2]), cone_axis=axis[None],
        cone_angle=np.array([1e-7]), cone_cos=np.cos([1e-7]), cone_sin=np.sin([1e-7]), disk_min=1e-6 * one,
        disk_max=1e-6 * one, rep_position=np.zeros((1, 3)), rep_disk=one, roots=np.zeros(1, np.int64),
        vpl_order=np.zeros(1, np.int64), vpl_centre=np.zeros(3), vpl_size=1.0, vpl_disk_scale=1.0)
    centre, radius, tile_axis = np.zeros(3), 1.0, np.array([0.0, 0.0, 1.0])
    lo, hi = _bounds(0, tree, centre, radius, tile_axis, lean, np.cos(lean), np.sin(lean), 0.0, 0.0)
    rng = np.random.default_rng(0)
    texels = np.c_[rng.uniform(-0.7, 0.7, (200, 2)), np.zeros(200)]
    texels[0] = [1.0, 0.0, 0.0]  # the tile's edge nearest the node
    vpls = np.c_[rng.uniform(box_min[0, :2], box_max[0, :2], (200, 2)), np.full(200, -depth)]
    vpls[0] = [4.0, 0.0, -depth]  # its farthest VPL
    for p in texels:
        towards = vpls - p
        d = np.linalg.norm(towards, axis=1)
        tilt = np.c_[towards[:, :2] / np.linalg.norm(towards[:, :2], axis=1, keepdims=True), np.zeros(len(d))]
        normal = np.cos(lean) * tile_axis + np.sin(lean) * tilt  # leaning towards each VPL
        cos_p = np.einsum("nc,nc->n", normal, towards) / d
        cos_c = -(towards @ axis) / d
        g = np.clip(cos_p, 0, None) * np.clip(cos_c, 0, None) / (np.pi * (d * d + 1e-6))
        assert np.all(g <= hi) and np.all(g >= lo), (p, g.max(), lo, hi)
    assert hi > 0  # the leaning texel at the edge does see the far VPLs
