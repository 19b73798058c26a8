"""The Monte Carlo reference (issue 6's start): analytic cases and its own noise."""

import numpy as np
import pytest
from conftest import ASSETS

import baker
from baker.scene_builder import icosphere, part, point_light, write_scene

pytest.importorskip("embreex")
from baker.reference import reference  # noqa: E402


def test_closed_sphere_matches_the_analytic_two_bounce_irradiance(tmp_path):
    # A light at the centre of a closed sphere: E_direct = I / R², and every bounce sample
    # sees the same albedo x E_direct, so E = (1 + albedo) I / R² with (almost) no noise.
    radius, albedo, intensity = 2.0, 0.5, 3.0
    path = write_scene(tmp_path / "sphere.glb", [part("sphere", icosphere(radius, 4, inward=True), [albedo] * 3)],
                       [point_light((0, 0, 0), intensity=intensity)])
    result = baker.bake(path, baker.BakeOptions(resolution=64, light_resolution=64))
    ref = reference(result, max_samples=32)
    e0 = intensity / radius**2
    # Facets: a texel is at most the sagitta inside the radius (1/d² off by < 0.3%).
    np.testing.assert_allclose(ref.direct, e0, rtol=3e-3)
    np.testing.assert_allclose(ref.irradiance, (1 + albedo) * e0, rtol=3e-3)
    assert ref.standard_error.max() < 1e-3 * e0


def test_noise_falls_as_one_over_the_root_of_the_samples():
    result = baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(resolution=32, light_resolution=64))
    few = reference(result, noise=0.0, max_samples=64, round_samples=16)
    many = reference(result, noise=0.0, max_samples=1024, round_samples=64, seed=1)
    assert few.samples == 64 and many.samples == 1024
    lit = few.irradiance.sum(1) > 0
    ratio = np.median(many.standard_error[lit] / np.maximum(few.standard_error[lit], 1e-300))
    # sqrt(64 / 1024) = 0.25; the few-sample error is itself noisy (the light is heavy-tailed).
    assert 0.15 < ratio < 0.4
    # Independent estimates agree within their noise (5 standard errors, both combined).
    gap = np.abs(many.irradiance.sum(1) - few.irradiance.sum(1))[lit]
    spread = np.hypot(many.standard_error, few.standard_error)[lit]
    assert np.mean(gap <= 5 * spread + 1e-12) > 0.99
