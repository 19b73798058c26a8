"""Direct light against analytic values, and shadows against a brute-force ray test."""

import math

import numpy as np
import pytest

import baker
from baker.scene_builder import directional_light, part, point_light, quad, spot_light, write_scene

GROUND = part("ground", quad((-10, 0, 10), (20, 0, 0), (0, 0, -20)))


def _bake(tmp_path, parts, lights, name="scene.glb", **options):
    path = write_scene(tmp_path / name, parts, lights)
    # Direct light only: the second bounce has tests of its own.
    return baker.bake(path, baker.BakeOptions(**{"resolution": 256, "light_resolution": 256, "bounces": 1, **options}))


@pytest.mark.parametrize("shadows", ["embree", "shadowmap"])
def test_point_light_over_a_plane_gives_i_h_over_d_cubed(tmp_path, shadows):
    # Nothing occludes: every texel, edges included, gets exactly I h / d³ (measured: 8e-16
    # relative at most), whatever the shadow test.
    intensity, h = 3.0, 1.5
    result = _bake(tmp_path, [GROUND], [point_light((0.5, h, -0.25), intensity=intensity)], direct_shadows=shadows)
    p = result.texels.position
    d = np.linalg.norm(p - [0.5, h, -0.25], axis=1)
    np.testing.assert_allclose(result.direct, np.repeat((intensity * h / d**3)[:, None], 3, axis=1), rtol=1e-6)


@pytest.mark.parametrize("inner_deg, outer_deg", [(20, 35), (50, 75)])  # one view; cube faces
def test_spot_light_cone_profile(tmp_path, inner_deg, outer_deg):
    inner, outer, h, intensity = math.radians(inner_deg), math.radians(outer_deg), 2.0, 50.0
    result = _bake(tmp_path, [GROUND], [spot_light((0, h, 0), (0, -1, 0), inner, outer, intensity=intensity)])
    p = result.texels.position
    d = np.linalg.norm(p - [0, h, 0], axis=1)
    cos_axis = h / d
    scale = 1 / (math.cos(inner) - math.cos(outer))
    a = np.clip((cos_axis - math.cos(outer)) * scale, 0, 1)
    expected = intensity * a * a * h / d**3
    # Measured: 1e-11 relative at most, in the ramp where the cone's cosines cancel.
    np.testing.assert_allclose(result.direct[:, 0], expected, rtol=1e-6, atol=0)
    inside = cos_axis > math.cos(inner)
    outside = cos_axis < math.cos(outer) - 1e-3
    assert inside.sum() > 100 and outside.sum() > 1000 and np.all(result.direct[outside] == 0)
    assert (~inside & ~outside).sum() > 100  # the ramp between the cones is sampled
    if outer_deg > 60:  # the cube face looking up, away from the cone, is left out and reported
        info = result.light_gbuffers.per_light[0]
        assert info["skipped_views"] == {"+y": "outside the spot cone"}
        assert any(s["why"] == "outside the spot cone" for s in result.report["skipped"])


def test_directional_light_gives_e0_cos_theta(tmp_path):
    # Three tiled planes facing up, tilted 30° and 60°; the sun shines straight down.
    parts = []
    for i, tilt in enumerate((0, 30, 60)):
        t = math.radians(tilt)
        parts.append(part(f"plane{tilt}", quad((4 * i, 0, 1), (math.cos(t), math.sin(t), 0), (0, 0, -2))))
    e0 = 7.0
    result = _bake(tmp_path, parts, [directional_light((0, -1, 0), intensity=e0)])
    normal = result.texels.normal
    expected = e0 * normal[:, 1]
    np.testing.assert_allclose(result.direct[:, 0], expected, rtol=1e-9)
    for tilt in (0, 30, 60):  # the GLB stores positions and normals in float32
        assert np.any(np.isclose(result.direct[:, 0], e0 * math.cos(math.radians(tilt)), rtol=1e-6))


def test_blocker_gives_zero_in_its_umbra_and_full_light_outside_its_penumbra(tmp_path):
    h_light, h_block, half = 4.0, 2.0, 0.5
    blocker = part("blocker", quad((-half, h_block, half), (2 * half, 0, 0), (0, 0, -2 * half)))
    options = dict(light_resolution=256, pcf_radius=1)
    result = _bake(tmp_path, [GROUND, blocker], [point_light((0, h_light, 0), intensity=10.0)], **options)
    on_ground = np.abs(result.texels.position[:, 1]) < 1e-9
    p = result.texels.position[on_ground]
    e = result.direct[on_ground, 0]
    # The blocker's shadow on the ground is the square |x|, |z| < half * h_light / (h_light - h_block).
    edge = half * h_light / (h_light - h_block)
    # Penumbra: the PCF kernel (2r+2 taps) of light pixels, seen at the ground, plus one texel.
    light_pixel_at_ground = h_light * 2.0 / options["light_resolution"] * 1.2
    margin = (2 * options["pcf_radius"] + 2) * light_pixel_at_ground + 20 / 256
    chebyshev = np.max(np.abs(p[:, [0, 2]]), axis=1)
    umbra = chebyshev < edge - margin
    lit = (chebyshev > edge + margin) & (np.max(np.abs(p[:, [0, 2]]), axis=1) < 8)
    assert umbra.sum() > 100 and lit.sum() > 1000
    assert np.all(e[umbra] == 0.0)
    d = np.linalg.norm(p - [0, h_light, 0], axis=1)
    np.testing.assert_allclose(e[lit], 10.0 * h_light / d[lit] ** 3, rtol=1e-9)


@pytest.mark.parametrize("asset", ["cornell_box.glb", "cube_lights.glb", "doghouse.glb", "spot_room.glb"])
def test_shadows_agree_with_brute_force_rays(asset):
    from conftest import ASSETS, direct_against_rays

    result = baker.bake(ASSETS / asset, baker.BakeOptions(resolution=128, light_resolution=512, bounces=1))
    got, expected = direct_against_rays(result)
    lit_ref, lit_bake = expected.max(1) > 0, got.max(1) > 0
    # Shadow maps disagree with exact rays only along shadow borders (the PCF penumbra).
    assert np.mean(lit_ref == lit_bake) > 0.97
    assert np.abs(got - expected).sum() / expected.sum() < 0.03


@pytest.mark.parametrize("scale", [1e-4, 1e4])
def test_direct_light_is_scale_invariant(tmp_path, scale):
    def scene(s):
        blocker = part("blocker", quad((-0.5 * s, 2 * s, 0.5 * s), (s, 0, 0), (0, 0, -s)))
        ground = part("ground", quad((-10 * s, 0, 10 * s), (20 * s, 0, 0), (0, 0, -20 * s)))
        return _bake(tmp_path, [ground, blocker], [point_light((0, 4 * s, 0), intensity=10.0 * s * s)],
                     name=f"s{s}.glb", resolution=128)
    reference, scaled = scene(1.0), scene(scale)
    np.testing.assert_allclose(scaled.lightmap, reference.lightmap, rtol=1e-4, atol=1e-6 * reference.lightmap.max())


def test_receiver_touching_a_point_light_stays_finite(tmp_path):
    result = _bake(tmp_path, [GROUND], [point_light((0, 1e-7, 0), intensity=1.0)], resolution=64)
    assert np.all(np.isfinite(result.lightmap)) and result.lightmap.max() > 0


def test_range_window_cuts_light_off(tmp_path):
    result = _bake(tmp_path, [GROUND], [point_light((0, 1, 0), intensity=1.0, range=3.0)], resolution=128)
    d = np.linalg.norm(result.texels.position - [0, 1, 0], axis=1)
    assert np.all(result.direct[d >= 3.0] == 0)
    near = d < 2.5
    expected = (1 / d**3) * np.clip(1 - (d / 3) ** 4, 0, 1) ** 2
    np.testing.assert_allclose(result.direct[near, 0], expected[near], rtol=1e-9)


def test_a_light_of_zero_intensity_is_skipped_and_said_so(tmp_path):
    result = _bake(tmp_path, [GROUND], [point_light((0, 1, 0), intensity=0.0)], resolution=32, light_resolution=32)
    assert np.all(result.lightmap == 0)
    assert {"what": "light light0", "why": "zero intensity or black colour"} in result.report["skipped"]
    assert result.light_gbuffers.views == ()


def test_seed_mode_direct_light_is_equation_1_1(tmp_path):
    intensity, h, exponent = 3.0, 1.5, 3.0
    result = _bake(tmp_path, [GROUND], [point_light((0, h, 0), intensity=intensity)], falloff="seed", exp=exponent)
    d = np.linalg.norm(result.texels.position - [0, h, 0], axis=1)
    np.testing.assert_allclose(result.direct[:, 0], intensity * (h / d) / (1 + d**exponent), rtol=1e-9)
