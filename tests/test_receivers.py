"""Sparse receivers: the grid hierarchy, the interpolation, and a bake gathered in rounds."""

import dataclasses

import numpy as np
import pytest
from conftest import ASSETS, real_asset

import baker
from baker.gather import evaluate_indirect, gather_sums, next_round
from baker.gbuffer import build_texel_gbuffer
from baker.pipeline import prepare_bake
from baker.receivers import (AUTO_LEVELS, chosen_sparse_levels, grid_steps, interpolate, interpolation_allowed,
                             receiver_level, texel_grids)
from baker.scene import load_scene
from baker.geometry import build_soup
from baker.unwrap import unwrap


def _texels(path, resolution):
    """The texel G-buffer of the asset at `path` unwrapped at `resolution`."""
    options = baker.BakeOptions(resolution=resolution).validated()
    scene = load_scene(path)
    atlas = unwrap(scene, options)
    return build_texel_gbuffer(build_soup(scene, atlas), atlas.width, atlas.height)


@pytest.fixture(scope="module")
def cornell_texels():
    return _texels(ASSETS / "cornell_box.glb", 96)


def _slow_parents(texels, step, row, column):
    """The parents a texel at (row, column) of grid `step` has, by the module's rule, or None."""
    index = {tuple(rc): i for i, rc in enumerate(texels.texel_index.tolist())}
    rows = [row - step, row + step] if (row // step) % 2 else [row]
    columns = [column - step, column + step] if (column // step) % 2 else [column]
    found = [index.get((r, c)) for r in rows for c in columns]
    return None if None in found else found


def test_every_texel_is_on_one_grid_and_its_parents_on_the_coarser_one(cornell_texels):
    texels = cornell_texels
    assert grid_steps(2) == (4, 2, 1) and grid_steps(0) == ()
    levels = [receiver_level(texels, 4, step) for step in grid_steps(2)]
    every = np.concatenate([level.texel for level in levels])
    assert np.array_equal(np.sort(every), np.arange(texels.count))
    assert np.all(texels.texel_index[levels[0].texel] % 4 == 0) and np.all(levels[0].parent == -1)
    rng = np.random.default_rng(0)
    for level in levels[1:]:
        coarser = level.step * 2
        rc = texels.texel_index[level.texel].astype(np.int64)
        assert np.all(rc % level.step == 0) and not np.any(np.all(rc % coarser == 0, axis=1))
        has = level.parent[:, 0] >= 0
        assert has.mean() > 0.5  # most of the box's walls are inside charts
        assert np.all(texels.texel_index[level.parent[has].ravel()] % coarser == 0)
        for i in rng.choice(len(level.texel), 200, replace=False):
            slow = _slow_parents(texels, level.step, *rc[i])
            if level.parent[i, 0] >= 0:  # found where the slow rule finds them, on the same wall
                assert slow is not None and sorted(set(level.parent[i].tolist())) == sorted(set(slow))
                assert np.all(texels.instance[level.parent[i]] == texels.instance[level.texel[i]])
                assert np.all(texels.normal[level.parent[i]] @ texels.normal[level.texel[i]] > 0.9)


def test_a_linear_field_is_interpolated_exactly_and_a_step_is_not_interpolated_across(cornell_texels):
    texels = cornell_texels
    levels = [receiver_level(texels, 4, step) for step in grid_steps(2)]
    rc = texels.texel_index.astype(np.float64)
    smooth = 1.0 + 0.001 * rc[:, 0] + 0.002 * rc[:, 1]  # spreads by far less than 5% between parents
    light = np.repeat(smooth[:, None] / 3, 3, axis=1)
    bound, unoccluded, error = 1e-3 * smooth, smooth.copy(), np.zeros(texels.count)
    truth = light.copy()
    for level in levels[1:]:
        light[level.texel] = -1.0  # to be filled
        done = interpolate(level, light, bound, unoccluded, error, 0.05, 0.0)
        assert np.array_equal(done, level.parent[:, 0] >= 0)
        np.testing.assert_allclose(light[level.texel[done]], truth[level.texel[done]], rtol=1e-12)
        light[level.texel[~done]] = truth[level.texel[~done]]  # as their gather would give them
    # A shadow's edge: light 1 left of column 40, 0.2 right of it. No texel whose parents lie on
    # both sides is interpolated.
    step_field = np.where(rc[:, 1] < 40, 1.0, 0.2)
    light = np.repeat(step_field[:, None] / 3, 3, axis=1)
    unoccluded = np.ones(texels.count)
    for level in levels[1:]:
        done = interpolate(level, light, np.zeros(texels.count), unoccluded, np.zeros(texels.count), 0.05, 0.0)
        parents = level.parent[done]
        assert np.all(step_field[parents].min(axis=1) == step_field[parents].max(axis=1))


def test_a_sparse_bake_gathers_few_texels_and_stays_close_to_every_texel_gathered():
    options = dict(resolution=512, light_resolution=128)
    dense = baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(sparse_levels=0, **options))
    sparse = baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(sparse_levels=2, **options))
    receivers = sparse.report["second_bounce"]["receivers"]
    assert "receivers" not in dense.report["second_bounce"] and "fallback" not in receivers
    assert receivers["gathered"] + receivers["interpolated"] == sparse.texels.count
    assert receivers["gathered"] < 0.5 * sparse.texels.count  # 31% measured
    assert sum(grid["texels"] for grid in receivers["per_grid"]) == sparse.texels.count
    measured = receivers["interpolation_measured"]
    # within --tolerance or the gathered texels' visibility estimate, else every texel is gathered again
    assert measured["texels"] > 100 and interpolation_allowed(measured, 0.01)
    # Each grid's interpolation was checked on its own texels; the whole measure is all of them.
    checked = [grid["interpolation_measured"] for grid in receivers["per_grid"][1:]]
    assert [grid["step"] for grid in receivers["per_grid"]] == [4, 2, 1] and all(one["texels"] for one in checked)
    assert measured["texels"] == sum(one["texels"] for one in checked)
    assert min(one["rmse_relative"] for one in checked) <= measured["rmse_relative"]
    assert measured["rmse_relative"] <= max(one["rmse_relative"] for one in checked)
    assert np.all(np.isfinite(sparse.indirect)) and np.all(sparse.indirect >= 0)
    value, reference = sparse.indirect.sum(axis=1), dense.indirect.sum(axis=1)
    lit = reference > 1e-3 * reference.max()
    relative = np.abs(value[lit] - reference[lit]) / reference[lit]
    assert np.sqrt(np.mean(relative**2)) < 0.03
    # Interpolation keeps the unoccluded light, which the tree's bound is about, close too.
    unoccluded = sparse.report["second_bounce"]["error"]["approximation_measured"]
    assert unoccluded["rmse_relative"] < 0.02


def test_where_the_interpolation_errs_by_more_than_the_tolerance_every_texel_is_gathered():
    # Every texel whose neighbours lie on its surface interpolated, however their light differs
    # (threshold 1): the check of grid 2 measures the error, and every texel is gathered again
    # before grid 1 costs anything.
    options = dict(resolution=256, light_resolution=96)
    dense = baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(sparse_levels=0, **options))
    sparse = baker.bake(ASSETS / "cornell_box.glb",
                        baker.BakeOptions(sparse_levels=2, interpolation_threshold=1.0, **options))
    receivers = sparse.report["second_bounce"]["receivers"]
    measured = receivers["per_grid"][1]["interpolation_measured"]
    assert measured["rmse_relative"] > max(0.01, measured["gathered_visibility_estimate_rms_relative"])
    assert receivers["interpolation_measured"] == {"texels": 0}  # no interpolated texel is left
    assert "every texel gathered" in receivers["fallback"] and receivers["interpolated"] == 0
    assert "grid 2" in receivers["fallback"] and [grid["step"] for grid in receivers["per_grid"]] == [4, 2]
    assert np.array_equal(sparse.indirect, dense.indirect)
    assert [w["name"] for w in sparse.report["warnings"]].count("sparse_receivers_gathered_again") == 1


def test_a_grid_whose_texels_mostly_differ_from_their_neighbours_stops_the_interpolation():
    # A 384² Cornell box: 61% of grid 2's texels differ from their neighbours by over 5% of their
    # second bounce (of the light they store, direct light too, fewer: --tolerance-of gather).
    sparse = baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(resolution=384, light_resolution=128,
                                                                       sparse_levels=2, tolerance_of="gather"))
    receivers = sparse.report["second_bounce"]["receivers"]
    assert "it and every finer grid gathered" in receivers["stopped"]
    assert receivers["interpolated"] == 0 and receivers["gathered"] == sparse.texels.count
    assert [grid["step"] for grid in receivers["per_grid"]] == [4, 2]
    assert np.all(np.isfinite(sparse.indirect)) and sparse.indirect.sum(axis=1).min() >= 0


def test_sparse_levels_and_threshold_are_checked():
    for bad in (dict(sparse_levels=-1), dict(sparse_levels=7), dict(sparse_levels=1.5),
                dict(interpolation_threshold=-0.1), dict(interpolation_threshold=2.0)):
        with pytest.raises(baker.OptionsError):
            baker.BakeOptions(**bad).validated()


def test_auto_interpolates_wide_charts_where_rays_make_texels_costly():
    # At 1024², the Cornell box's walls are wide charts: with rays, auto gathers on grids;
    # without, every texel (the gather is cheap). A floor tile's many small parts lie mostly on
    # chart borders, where interpolation fails its first check and every texel is gathered after
    # the base grid's (measured: 13.8 s against 10.8 s): auto gathers every texel.
    wide = _texels(ASSETS / "cornell_box.glb", 1024)
    levels, why = chosen_sparse_levels(wide, "auto", rays=True)
    assert levels == AUTO_LEVELS and "smooth surface" in why, why
    levels, why = chosen_sparse_levels(wide, "auto", rays=False)
    assert levels == 0 and "no visibility rays" in why
    assert chosen_sparse_levels(wide, 1, rays=True) == (1, None)  # asked: as asked
    small = _texels(real_asset("quaternius_modular_scifi/FloorTile_Basic.glb"), 1024)
    levels, why = chosen_sparse_levels(small, "auto", rays=True)
    assert levels == 0 and "too small" in why, why


def test_a_bake_says_what_auto_chose_for_its_receivers():
    # At 96² the Cornell box's charts are a few texels wide: most texels lie on their borders.
    report = baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(resolution=96, light_resolution=96)).report
    receivers = report["second_bounce"]["receivers"]
    assert report["second_bounce"]["visibility"]["mode"] == "embree"
    assert receivers["sparse_levels"] == 0 and receivers["why"].startswith("auto:"), receivers
    assert "too small" in receivers["why"]


@pytest.mark.parametrize("levels, resolution, step", [(2, 512, 1), (3, 1024, 2)])
def test_a_later_grid_that_fails_its_check_is_gathered_with_the_finer_ones_and_the_coarser_grids_stand(
        levels, resolution, step):
    # Every grid coarser than `step` passes its check; grid `step`'s check is handed gathered light
    # 1.5x its interpolation (levels 2: grid 1 is the finest; levels 3: grid 1 lies below grid 2).
    options = baker.BakeOptions(resolution=resolution, light_resolution=128, sparse_levels=levels)
    plan = prepare_bake(ASSETS / "cornell_box.glb", options).plan
    sums = gather_sums(plan)
    parts = [evaluate_indirect(plan, into=sums)]  # the base
    while not (plan.checking and plan.levels[(plan.round + 1) // 2] == step):  # coarser grids: check, texels
        assert not plan.last_round(), plan.info["receivers"]
        plan = next_round(plan, sums, parts)
        parts = [evaluate_indirect(plan, into=sums)]
    assert not plan.last_round() and "stopped" not in plan.info["receivers"]
    grids = texel_grids(plan.texels, plan.levels[0])
    standing = sums.interpolated & (grids > step)
    assert standing.any() and (sums.interpolated & (grids == step)).any()
    plan = next_round(plan, sums, [dataclasses.replace(part, light=1.5 * part.light) for part in parts])
    receivers = plan.info["receivers"]
    assert plan.last_round() and "fallback" not in receivers
    assert f"grid {step} erred by" in receivers["stopped"] and "every finer grid gathered" in receivers["stopped"]
    assert np.array_equal(plan.receivers, np.flatnonzero(grids <= step))
    assert np.array_equal(sums.interpolated, standing)  # the coarser grids' interpolation stands
    assert receivers["interpolated"] == standing.sum()
    assert receivers["gathered"] + receivers["interpolated"] == plan.texels.count
    failed = receivers["per_grid"][-1]
    assert failed["step"] == step and failed["gathered"] == failed["texels"]
    assert failed["interpolation_measured"]["rmse_relative"] > 0.2
    assert receivers["interpolation_measured"]["texels"] == sum(
        grid["interpolation_measured"]["texels"] for grid in receivers["per_grid"][1:-1])
