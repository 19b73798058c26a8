"""The second bounce: analytic sphere, convergence, stability, seed mode, energy, kernels."""

import math

import numpy as np
import pytest
from conftest import ASSETS, scaled_asset

import baker
from baker.gather import gather_exact_physical, gather_exact_seed, seed_direct
from baker.scene_builder import box, icosphere, part, point_light, write_scene


def _physical_reference(receiver_position, receiver_normal, vpl_position, vpl_normal, weight, area):
    """DESIGN.md's sum written plainly in float64 NumPy: (N, 3)."""
    out = np.zeros((len(receiver_position), 3))
    for i, (p, n) in enumerate(zip(receiver_position, receiver_normal)):
        d = vpl_position - p
        d2 = np.einsum("kc,kc->k", d, d)
        dist = np.sqrt(d2)
        cos_p = np.clip(d @ n / dist, 0, None)
        cos_c = np.clip(-np.einsum("kc,kc->k", vpl_normal, d) / dist, 0, None)
        out[i] = (weight * (cos_p * cos_c / (math.pi * (d2 + area / math.pi)))[:, None]).sum(0)
    return out


def _random_case(rng, receivers, vpls, flux_decades=(0, 0)):
    p = rng.uniform(-1, 1, (receivers, 3))
    n = rng.normal(size=(receivers, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    q = rng.uniform(-1, 1, (vpls, 3))
    m = rng.normal(size=(vpls, 3))
    m /= np.linalg.norm(m, axis=1, keepdims=True)
    w = 10.0 ** rng.uniform(*flux_decades, (vpls, 3))
    a = rng.uniform(1e-6, 1e-3, vpls)
    return p, n, q, m, w, a


def test_exact_kernel_matches_a_float64_reference_on_small_cases():
    rng = np.random.default_rng(3)
    for receivers, vpls in ((7, 1), (33, 130), (64, 1000)):
        p, n, q, m, w, a = _random_case(rng, receivers, vpls)
        got = gather_exact_physical(p, n, q, m, w, a, centre=np.zeros(3), size=2 * math.sqrt(3))
        expected = _physical_reference(p, n, q, m, w, a)
        lit = expected > 1e-12 * expected.max()
        np.testing.assert_allclose(got[lit], expected[lit], rtol=1e-5)
        assert np.all(got[~lit] <= 1e-6 * expected.max())


def test_exact_kernel_over_a_million_vpls_of_widely_varying_flux():
    rng = np.random.default_rng(4)
    p, n, q, m, w, a = _random_case(rng, 8, 1_000_000, flux_decades=(-6, 6))
    got = gather_exact_physical(p, n, q, m, w, a, centre=np.zeros(3), size=2 * math.sqrt(3))
    expected = _physical_reference(p, n, q, m, w, a)
    np.testing.assert_allclose(got, expected, rtol=1e-5)


def test_receiver_touching_a_vpl_stays_below_the_disk_bound():
    flux, area = 1.0, 1e-4
    for gap in (1e-6, 1e-9, 0.0):
        got = gather_exact_physical(np.array([[0, 0, gap]]), np.array([[0, 0, -1.0]]),
                                    np.zeros((1, 3)), np.array([[0, 0, 1.0]]), np.full((1, 3), flux),
                                    np.array([area]), centre=np.zeros(3), size=1.0)
        assert np.all(np.isfinite(got))
        assert np.all(got <= flux / area * (1 + 1e-5))  # the point-to-disk form factor's bound
        if gap:
            assert got[0, 0] > 0.99 * flux / area


def test_closed_sphere_with_a_light_at_its_centre(tmp_path):
    radius, albedo, intensity = 2.0, 0.5, 3.0
    path = write_scene(tmp_path / "sphere.glb", [part("sphere", icosphere(radius, 4, inward=True), [albedo] * 3)],
                       [point_light((0, 0, 0), intensity=intensity)])
    result = baker.bake(path, baker.BakeOptions(resolution=128, light_resolution=128))
    e0 = intensity / radius**2
    np.testing.assert_allclose(result.direct, e0, rtol=0.02)
    np.testing.assert_allclose(result.direct + result.indirect, (1 + albedo) * e0, rtol=0.02)


def _cornell_indirect(light_resolution):
    result = baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(resolution=32, light_resolution=light_resolution,
                                                                  indirect_visibility="none"))
    return result.indirect


def test_indirect_light_converges_with_the_light_image_resolution():
    # The method's own discretization, so without ray visibility (see _cornell_indirect).
    levels = [_cornell_indirect(r) for r in (128, 256, 512, 1024)]
    changes = [np.abs(b - a).sum() / np.abs(b).sum() for a, b in zip(levels, levels[1:])]
    assert changes[0] > changes[1] > changes[2]
    assert changes[2] < 0.03  # from the default 512 to 1024


@pytest.mark.parametrize("scale", [1e-4, 1e4])
def test_second_bounce_is_scale_invariant(tmp_path, scale):
    # The gather alone: binary ray visibility can flip for rays that graze an edge within
    # float32 rounding (tests/test_visibility.py checks visibility at every scale).
    options = baker.BakeOptions(resolution=48, light_resolution=64, indirect_visibility="none")
    reference = baker.bake(ASSETS / "cornell_box.glb", options)
    scaled = baker.bake(scaled_asset(ASSETS / "cornell_box.glb", tmp_path / "s.glb", scale, scale**2), options)
    assert reference.indirect.max() > 0
    np.testing.assert_allclose(scaled.indirect, reference.indirect, rtol=1e-4, atol=1e-6 * reference.indirect.max())
    np.testing.assert_allclose(scaled.lightmap, reference.lightmap, rtol=1e-4, atol=1e-6 * reference.lightmap.max())


def test_intensities_scale_linearly(tmp_path):
    options = baker.BakeOptions(resolution=48, light_resolution=64)
    results = [baker.bake(scaled_asset(ASSETS / "cornell_box.glb", tmp_path / f"i{k}.glb", 1.0, k), options)
               for k in (1e-6, 1.0, 1e9)]
    for k, result in zip((1e-6, 1.0, 1e9), results):
        assert np.all(np.isfinite(result.lightmap))
        np.testing.assert_allclose(result.indirect / k, results[1].indirect, rtol=1e-5)
        np.testing.assert_allclose(result.direct / k, results[1].direct, rtol=1e-9)


def test_naive_and_exact_give_the_same_answer():
    for asset in ("cornell_box.glb", "spot_room.glb"):
        exact, naive = (baker.bake(ASSETS / asset, baker.BakeOptions(resolution=32, light_resolution=48, gather=g))
                        for g in ("exact", "naive"))
        assert exact.indirect.max() > 0
        np.testing.assert_allclose(naive.indirect, exact.indirect, rtol=1e-5, atol=1e-7 * exact.indirect.max())
        assert naive.report["second_bounce"]["pairs_evaluated"] > exact.report["second_bounce"]["pairs_evaluated"]


def test_every_method_agrees_where_some_vpls_reflect_nothing(tmp_path):
    # A black block in a white room: its VPLs are culled for the fast methods but not for the
    # naive loop over every pixel, which must still pair each weight with its own pixel.
    scene = [part("room", box((-2, 0, -2), (2, 3, 2), inward=True), color=(0.8, 0.8, 0.8)),
             part("block", box((-0.5, 0, -0.5), (0.5, 1, 0.5)), color=(0.0, 0.0, 0.0))]
    path = write_scene(tmp_path / "black_block.glb", scene, [point_light((1.0, 2.5, 0.5), intensity=10.0)])
    results = {g: baker.bake(path, baker.BakeOptions(resolution=32, light_resolution=48, gather=g))
               for g in ("naive", "exact", "intensity")}
    assert 0 < results["exact"].report["second_bounce"]["vpls_used"] < results["exact"].report["second_bounce"]["vpls"]
    for g in ("naive", "intensity"):
        np.testing.assert_allclose(results[g].indirect, results["exact"].indirect, rtol=1e-5,
                                   atol=1e-7 * results["exact"].indirect.max())


def test_black_albedo_everywhere_skips_the_second_bounce(tmp_path):
    path = write_scene(tmp_path / "black.glb", [part("room", box((-1, 0, -1), (1, 2, 1), inward=True), (0, 0, 0))],
                       [point_light((0, 1, 0))])
    result = baker.bake(path, baker.BakeOptions(resolution=32, light_resolution=32))
    assert np.all(result.indirect == 0.0) and result.direct.max() > 0
    assert result.report["second_bounce"]["pairs_evaluated"] == 0
    assert any(s["what"] == "second bounce" and "black albedo" in s["why"] for s in result.report["skipped"])


def test_one_bounce_builds_no_vpls():
    result = baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(resolution=32, light_resolution=32, bounces=1))
    assert result.light_gbuffers.vpls is None and np.all(result.indirect == 0)
    assert {"what": "second bounce", "why": "--bounces 1: no VPLs of the light images built, no second bounce"} in \
        result.report["skipped"]


def test_seed_mode_reproduces_equation_1_2_on_two_vpls():
    # One receiver at the origin facing +z; two VPLs above it, hand-computed with exp = 2:
    # VPL a at (0, 0, 2) facing down: cos θp = 1, cos θc = 1, d = 2 -> 1 / (1 + 4) = 0.2
    # VPL b at (1, 0, 1) facing (-1, 0, 0): d = sqrt 2, cos θp = 1/sqrt 2, cos θc = 1/sqrt 2
    #   -> 0.5 / (1 + 2) = 1/6
    # weights (I_pc * pc_color * nc) 3 and 6: E = 3 * 0.2 + 6 / 6 = 1.6
    position = np.array([[0.0, 0, 0]])
    normal = np.array([[0.0, 0, 1]])
    vpl_position = np.array([[0.0, 0, 2], [1.0, 0, 1]])
    vpl_normal = np.array([[0.0, 0, -1], [-1.0, 0, 0]])
    weight = np.array([[3.0] * 3, [6.0] * 3])
    got = gather_exact_seed(position, normal, vpl_position, vpl_normal, weight, 2.0, centre=np.zeros(3))
    np.testing.assert_allclose(got, 1.6, rtol=1e-6)


def test_seed_mode_vpl_intensity_is_equation_1_1():
    from baker.lights import Light

    light = Light("l", "point", np.array([0.0, 0, 4]), np.array([0.0, 0, -1]), np.ones(3), 10.0,
                  math.inf, 0.0, math.pi / 4)
    # A VPL at (0, 0, 1) facing up: d = 3, f = 1 -> I = 10 / (1 + 3^exp)
    for exponent in (0.5, 2.0, 8.0):
        got = seed_direct(light, np.array([[0.0, 0, 1]]), np.array([[0.0, 0, 1]]), exponent)
        np.testing.assert_allclose(got, 10 / (1 + 3**exponent), rtol=1e-12)


def test_seed_mode_normalization_does_not_move_with_the_shadow_filter_or_the_light_resolution(tmp_path):
    # nc = 200 / |Pc| divides the sum over the pixels that become VPLs: the total seed weight
    # (200 times their mean intensity) is the same whatever the guard band's width (it grows
    # with --pcf-radius) and whatever the light images' size. Counting the guard band's pixels
    # in |Pc| made it fall 38% from --pcf-radius 0 to 3 at 32².
    from baker.gather import vpl_weights
    from baker.geometry import build_soup
    from baker.light_gbuffer import build_light_gbuffers
    from baker.scene import load_scene
    from baker.unwrap import unwrap

    path = write_scene(tmp_path / "room.glb", [part("room", box((-2, 0, -2), (2, 3, 2), inward=True))],
                       [point_light((0.3, 2.0, -0.2), intensity=10)])
    scene = load_scene(path)
    totals = []
    for light_resolution in (32, 64, 128, 512):
        for pcf_radius in (0, 1, 2, 3):
            options = baker.BakeOptions(resolution=16, light_resolution=light_resolution, falloff="seed",
                                        pcf_radius=pcf_radius)
            atlas = unwrap(scene, options)
            light_gbuffers = build_light_gbuffers(scene.lights, build_soup(scene, atlas), scene.bounds, options)
            totals.append(vpl_weights(light_gbuffers, scene.lights, options).sum())
    assert max(totals) / min(totals) - 1 < 0.01, totals
