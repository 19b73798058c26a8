"""The Monte Carlo reference: analytic cases, honest noise, and both sampling strategies
estimating the same integral for every kind of light."""

import dataclasses

import numpy as np
import pytest
from conftest import ASSETS

import baker
from baker.scene_builder import (
    directional_light,
    icosphere,
    part,
    point_light,
    quad,
    spot_light,
    write_scene,
)

pytest.importorskip("embreex")
from baker.reference import reference


def _lit(ref):
    total = ref.irradiance.sum(1)
    return total > 1e-3 * total.max()


def _z(a, b):
    """Per-texel difference of two independent estimates in units of their joint noise."""
    spread = np.hypot(a.standard_error, b.standard_error)
    return (a.irradiance.sum(1) - b.irradiance.sum(1)) / np.maximum(spread, 1e-300)


def test_closed_sphere_matches_the_analytic_two_bounce_irradiance(tmp_path):
    # A light at the centre of a closed sphere: E_direct = I / R², and every bounce point
    # has the same albedo x E_direct, so E = (1 + albedo) I / R². Hemisphere samples alone
    # see exactly that (no noise); combined with photons, the weights vary from sample to
    # sample (noise) but not the mean.
    radius, albedo, intensity = 2.0, 0.5, 3.0
    path = write_scene(tmp_path / "sphere.glb", [part("sphere", icosphere(radius, 4, inward=True), [albedo] * 3)],
                       [point_light((0, 0, 0), intensity=intensity)])
    result = baker.bake(path, baker.BakeOptions(resolution=64, light_resolution=64))
    e0 = intensity / radius**2
    alone = reference(result, max_samples=32, strategies=("hemisphere",))
    # Facets: a texel is at most the sagitta inside the radius (1/d² off by < 0.3%).
    np.testing.assert_allclose(alone.direct, e0, rtol=3e-3)
    np.testing.assert_allclose(alone.irradiance, (1 + albedo) * e0, rtol=3e-3)
    assert alone.standard_error.max() < 1e-3 * e0
    both = reference(result, max_samples=256)
    gap = np.abs(both.irradiance.sum(1) / 3 - (1 + albedo) * e0)
    assert np.all(gap <= 3e-3 * (1 + albedo) * e0 + 5 * both.standard_error / 3)
    assert abs(np.mean(both.irradiance.sum(1) / 3) / ((1 + albedo) * e0) - 1) < 2e-3


def test_noise_falls_as_one_over_the_root_of_the_samples():
    result = baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(resolution=32, light_resolution=64))
    few = reference(result, noise=0.0, max_samples=64, round_samples=4)
    many = reference(result, noise=0.0, max_samples=1024, round_samples=16, seed=1)
    assert few.samples == 64 and many.samples == 1024
    lit = _lit(few)
    ratio = np.median(many.standard_error[lit] / np.maximum(few.standard_error[lit], 1e-300))
    # sqrt(64 / 1024) = 0.25 without stratification; 4x4 strata per round (against 2x2)
    # lower it a little more. The few-sample error is itself noisy.
    assert 0.1 < ratio < 0.3
    assert np.mean(np.abs(_z(many, few)[lit]) <= 5) > 0.99


def test_the_standard_error_is_honest():
    # Two independent runs differ by their joint standard error: z has spread ~1.
    result = baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(resolution=48, light_resolution=64))
    a = reference(result, noise=0.0, max_samples=256, seed=1)
    b = reference(result, noise=0.0, max_samples=256, seed=2)
    z = _z(a, b)[_lit(a)]
    assert 0.85 < z.std() < 1.2
    assert np.mean(np.abs(z) > 4) < 0.005


@pytest.mark.parametrize("light", [point_light((0, 0.5, 0)), spot_light((0, 0.5, 0), (0, -1, 0), 0.3, 0.8),
                                   directional_light((0.3, -1, 0.2))], ids=["point", "spot", "directional"])
def test_each_strategy_alone_and_both_together_estimate_the_same_light(tmp_path, light):
    # Two parallel planes and a light between them: no corner, no hot spot, so hemisphere
    # samples alone and photons alone both have finite variance, and each light kind emits
    # its photons its own way. The balance-heuristic combination must not move the mean.
    floor, ceiling = quad((-1, 0, -1), (0, 0, 2), (2, 0, 0)), quad((-1, 1, -1), (2, 0, 0), (0, 0, 2))
    path = write_scene(tmp_path / "planes.glb", [part("floor", floor, [0.7] * 3), part("ceiling", ceiling, [0.6] * 3)],
                       [light])
    result = baker.bake(path, baker.BakeOptions(resolution=32, light_resolution=64))
    runs = [reference(result, noise=0.0, max_samples=512, seed=seed, strategies=strategies)
            for seed, strategies in enumerate([("hemisphere",), ("photon",), ("hemisphere", "photon")])]
    lit = _lit(runs[2])
    for a, b in [(0, 1), (0, 2), (1, 2)]:
        z = _z(runs[a], runs[b])[lit]
        assert abs(z.mean()) < 4 / np.sqrt(lit.sum())  # no bias beyond 4 standard errors of the mean z
        assert np.mean(np.abs(z) > 4) < 0.01


@pytest.mark.parametrize("asset", ["cornell_box.glb", "spot_room.glb"])
def test_photons_tame_the_hot_spots_that_hemisphere_samples_miss(asset):
    # A light just under the Cornell box's ceiling, a narrow spot on the spot room's floor:
    # hemisphere samples rarely find those bright patches. With photons, a quarter of the
    # samples is less noisy, and the means agree where hemisphere samples are trustworthy.
    result = baker.bake(ASSETS / asset, baker.BakeOptions(resolution=32, light_resolution=64))
    both = reference(result, noise=0.0, max_samples=256, seed=3)
    alone = reference(result, noise=0.0, max_samples=1024, seed=4, strategies=("hemisphere",))
    lit = _lit(both)
    indirect = lambda r: np.maximum(r.irradiance.sum(1) - r.direct.sum(1), 1e-300)[lit]
    noise_both = np.median(both.standard_error[lit] / indirect(both))
    noise_alone = np.median(alone.standard_error[lit] / indirect(alone))
    assert noise_both < 0.7 * noise_alone
    # The total indirect light (a sum over many texels averages hemisphere's tail) agrees.
    assert abs(indirect(both).sum() / indirect(alone).sum() - 1) < 0.05


def test_a_subset_of_texels_estimates_the_same_values():
    result = baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(resolution=48, light_resolution=64))
    full = reference(result, noise=0.0, max_samples=256, seed=5)
    part_ = reference(result, noise=0.0, max_samples=256, seed=6, texels=300)
    assert len(part_.rows) == 300 and np.all(np.diff(part_.rows) > 0)
    gap = np.abs(part_.irradiance.sum(1) - full.irradiance.sum(1)[part_.rows])
    spread = np.hypot(part_.standard_error, full.standard_error[part_.rows])
    assert np.mean(gap <= 4 * spread + 1e-12) > 0.98


def test_light_leaking_into_a_dark_room_counts_as_error():
    # Texels without light have no relative error of their own; the light a bake puts there
    # (a wall letting light through) is compared with the mean light instead.
    from baker.reference import compare

    options = baker.BakeOptions(resolution=64, light_resolution=64)
    sealed = baker.bake(ASSETS / "two_rooms.glb", options)
    leaking = baker.bake(ASSETS / "two_rooms.glb", dataclasses.replace(options, indirect_visibility="none"))
    ref = reference(sealed, max_samples=256, texels=800)
    good, bad = compare(sealed, ref), compare(leaking, ref)
    assert good["texels_dark"] > 100  # the dark room
    assert good["dark_texels_light_max"] < 1e-6 and bad["dark_texels_light_max"] > 1e-3, (good, bad)
    assert good["relative_rmse_noise_removed"] < 0.06
