"""Stiff and extreme cases (issue 6's stability suite): every bake stays finite, non-negative
and physical, is the same at every scene scale, and agrees with the Monte Carlo reference.

Agreement tolerance: relative RMSE against the reference, its noise removed, <= 6% at these
64² lightmaps with 64² light images. Measured on these scenes: 1.4-3.8% (light-image
discretization, visibility per tile, reference noise ~0.4% RMS); 6% fails a real fault (no
indirect visibility: 197% on a 64² Cornell box; texels sampled on room corners: 10-30% dark at
those texels) without failing on the discretization the light resolution sets."""

import dataclasses

import numpy as np
import pytest
from conftest import ASSETS

import baker
from baker.scene_builder import box, directional_light, merge, part, point_light, quad, spot_light, write_scene

SMALL = baker.BakeOptions(resolution=64, light_resolution=64)
AGREEMENT = 0.06  # see the module


def _agrees(result, tolerance=AGREEMENT, texels=600):
    """The bake against the Monte Carlo reference on `texels` random texels: the relative RMSE
    with the reference's noise removed is within `tolerance`; returns the comparison."""
    pytest.importorskip("embreex")
    from baker.reference import compare, reference

    ref = reference(result, noise=0.005, max_samples=2048, texels=texels)
    comparison = compare(result, ref)
    assert comparison["relative_rmse_noise_removed"] <= tolerance, comparison
    return ref, comparison


def _room_with_block(tmp_path, scale=1.0, name="block.glb"):
    s = scale
    parts = [part("room", box((0, 0, 0), (2 * s, 2 * s, 2 * s), inward=True)),
             part("block", box((0.5 * s, 0, 0.5 * s), (1 * s, 0.7 * s, 1 * s)))]
    return write_scene(tmp_path / name, parts, [point_light((1.2 * s, 1.6 * s, 1.3 * s), intensity=3.0 * s * s)])


def _room(tmp_path, lights, name="room.glb", pieces=()):
    parts = [part("room", box((0, 0, 0), (2, 2, 2), inward=True)), *pieces]
    return write_scene(tmp_path / name, parts, lights)


def _physical(result):
    assert np.all(np.isfinite(result.lightmap)) and np.all(result.lightmap >= 0)
    assert np.all(np.isfinite(result.indirect)) and np.all(result.indirect >= 0)


def test_intensities_from_1e_minus_6_to_1e9_in_one_scene(tmp_path):
    # Two lights fifteen decades apart: the bright one's light is summed without swamping the
    # dim one's where only the dim one reaches (a wall between them).
    wall = part("wall", box((0.95, 0, 0), (1.05, 2, 2)))
    path = _room(tmp_path, [point_light((0.5, 1, 1), intensity=1e-6), point_light((1.5, 1, 1), intensity=1e9)],
                 pieces=[wall])
    # Ray-traced direct shadows: at 64² light images a 1e9 cd shadow map leaks at the wall's seams.
    result = baker.bake(path, dataclasses.replace(SMALL, indirect_visibility="embree", gather="tree",
                                                  direct_shadows="embree"))
    _physical(result)
    x = result.texels.position[:, 0]
    dim_side = (x < 0.9) & (result.direct.sum(1) > 0)
    assert dim_side.sum() > 100
    assert result.direct[dim_side].sum(1).max() < 1e-4  # 1e-6 cd at about a metre: no 1e9 leaking in
    assert result.direct[x > 1.1].sum(1).max() > 1e8
    _agrees(result)


def test_a_light_a_hairs_breadth_from_a_wall(tmp_path):
    path = _room(tmp_path, [point_light((1, 1, 2 - 1e-7), intensity=1.0)])
    result = baker.bake(path, SMALL)
    _physical(result)
    assert result.lightmap.max() < np.inf and result.direct.max() > 1e6  # ~1/d² of the nearest texel
    _agrees(result)


def test_a_light_inside_a_closed_box_lights_nothing_outside(tmp_path):
    closed = part("closed", box((0.8, 0.8, 0.8), (1.2, 1.2, 1.2), inward=True))
    outer = part("outer", box((0.7, 0.7, 0.7), (1.3, 1.3, 1.3)))
    path = _room(tmp_path, [point_light((1, 1, 1), intensity=5.0)], pieces=[closed, outer])
    result = baker.bake(path, dataclasses.replace(SMALL, indirect_visibility="embree", gather="tree"))
    _physical(result)
    inside = np.all(np.abs(result.texels.position - 1.0) <= 0.2 + 1e-6, axis=1)  # float32 corners
    assert result.direct[inside].sum(1).max() > 0
    assert result.direct[~inside].max() == 0 and result.indirect[~inside].max() <= 1e-9 * result.indirect.max()
    _agrees(result)


def test_grazing_receivers_and_coincident_faces(tmp_path):
    # A floor lit at 89.9 degrees, and a second quad lying exactly on the floor.
    floor = part("floor", quad((-2, 0, 2), (4, 0, 0), (0, 0, -4)))
    twin = part("twin", quad((-1, 0, 1), (2, 0, 0), (0, 0, -2)))
    light = point_light((0, 4 * np.tan(np.radians(0.1)), -40), intensity=1e4)
    path = write_scene(tmp_path / "graze.glb", [floor, twin], [light])
    result = baker.bake(path, SMALL)
    _physical(result)
    _agrees(result)


def _room_open_to_the_sky():
    """A 2 m room (faces inward) with a 0.8 m square hole in the middle of its ceiling."""
    positions, triangles, normals = box((0, 0, 0), (2, 2, 2), inward=True)
    walls = np.all(np.abs(positions[triangles][:, :, 1] - 2) > 1e-9, axis=1)  # all but the ceiling
    ceiling = [quad((0, 2, 0), (0.6, 0, 0), (0, 0, 2)), quad((1.4, 2, 0), (0.6, 0, 0), (0, 0, 2)),
               quad((0.6, 2, 0), (0.8, 0, 0), (0, 0, 0.6)), quad((0.6, 2, 1.4), (0.8, 0, 0), (0, 0, 0.6))]
    return merge([(positions, triangles[walls], normals)] + ceiling)


@pytest.mark.parametrize("kind", ["spot", "directional"])
def test_the_second_bounce_of_spot_and_directional_lights_agrees_with_the_reference(tmp_path, kind):
    # A spot lighting a room and its block off-axis (light images through the spot's own
    # view), and the sun through a hole in a ceiling (an orthographic view; most of the room
    # is lit only by the bounce). Measured: 4.0% and 3.5% with the reference's noise removed.
    block = part("block", box((0.5, 0, 0.5), (1, 0.7, 1)), color=(0.9, 0.3, 0.2))
    if kind == "spot":
        parts = [part("room", box((0, 0, 0), (2, 2, 2), inward=True)), block]
        light = spot_light((1.3, 1.8, 1.2), (-0.3, -1, -0.2), np.radians(25), np.radians(40), intensity=20.0)
    else:
        parts = [part("room", _room_open_to_the_sky()), block]
        light = directional_light((0.35, -1, 0.25), intensity=5.0)
    result = baker.bake(write_scene(tmp_path / f"{kind}.glb", parts, [light]), SMALL)
    _physical(result)
    assert result.light_gbuffers.views[0].face == ("spot" if kind == "spot" else "sun")
    shadowed = result.direct.sum(1) == 0
    assert shadowed.mean() > 0.3 and (result.indirect[shadowed].sum(1) > 0).mean() > 0.5  # lit by the bounce alone
    _agrees(result)


@pytest.mark.parametrize("exponent", [0.5, 2.0, 8.0])
def test_seed_mode_exponents(tmp_path, exponent):
    path = _room(tmp_path, [point_light((1, 1.5, 1), intensity=2.0)], pieces=[part("block", box((0.5, 0, 0.5), (1, 0.5, 1)))])
    result = baker.bake(path, dataclasses.replace(SMALL, falloff="seed", exp=exponent))
    _physical(result)
    assert result.indirect.max() > 0


def test_scene_scales_from_1e_minus_4_to_1e5_bake_the_same_lightmap(tmp_path):
    # Physical mode: the scene scaled by s and the intensities by s² give the same irradiance.
    # Scales are powers of two (2^-13 ~ 1.2e-4, 2^17 ~ 1.3e5) so that the scaled asset is the
    # same asset: at 1e-4 itself, float32 storage moves vertices by ~1e-8 of the scene, and
    # xatlas, chaotic in its input, packs some charts differently (then texels differ, not
    # light).
    results = {s: baker.bake(_room_with_block(tmp_path, s, f"b{s}.glb"), SMALL) for s in (1.0, 2.0**-13, 2.0**17)}
    base = results[1.0]
    assert base.report["second_bounce"]["visibility"]["mode"] == "embree"  # the block occludes
    for scale, result in results.items():
        _physical(result)
        np.testing.assert_allclose(result.lightmap, base.lightmap, rtol=1e-6, atol=1e-9 * base.lightmap.max())
        _agrees(result)


def test_a_wall_a_thousandth_of_the_scene_thick_stops_all_light(tmp_path):
    extent = np.sqrt(4.0**2 + 2**2 + 2**2)
    thickness = 1e-3 * extent
    parts = [part("lit", box((0, 0, 0), (2, 2, 2), inward=True)),
             part("dark", box((2 + thickness, 0, 0), (4 + thickness, 2, 2), inward=True))]
    result = baker.bake(write_scene(tmp_path / "thin.glb", parts, [point_light((1, 1.5, 1), intensity=3.0)]), SMALL)
    _physical(result)
    dark = result.texels.position[:, 0] > 2 + thickness / 2
    assert dark.sum() > 500
    assert result.direct[dark].max() == 0
    assert result.indirect[dark].sum(1).max() <= 1e-6 * result.indirect[~dark].sum(1).mean()
    ref, _ = _agrees(result)
    in_dark = dark[ref.rows]
    assert ref.irradiance[in_dark].max() == 0  # the reference sees none either


def test_a_fan_of_degenerate_triangles_is_skipped_and_counted(tmp_path):
    centre = np.array([1.0, 0.5, 1.0])
    fan = []
    for k in range(12):  # zero-area slivers 1e-12 long around one point, then collinear ones
        a, b = 2 * np.pi * k / 12, 2 * np.pi * (k + 1) / 12
        fan.append([centre, centre + 1e-12 * np.array([np.cos(a), 0, np.sin(a)]),
                    centre + 1e-12 * np.array([np.cos(b), 0, np.sin(b)])])
        fan.append([centre, centre + [0.1 * k, 0, 0], centre + [0.2 * k, 0, 0]])
    points = np.array(fan).reshape(-1, 3)
    geometry = (points, np.arange(len(points)).reshape(-1, 3), np.repeat([[0, 1.0, 0]], len(points), axis=0))
    parts = [part("room", box((0, 0, 0), (2, 2, 2), inward=True)), part("fan", geometry)]
    result = baker.bake(write_scene(tmp_path / "fan.glb", parts, [point_light((1, 1.5, 1), intensity=3.0)]), SMALL)
    _physical(result)
    assert result.report["scene"]["degenerate_triangles_skipped"] == 24
    _agrees(result)


@pytest.mark.parametrize("resolution", [16, 64, 256, 1024])
def test_lightmap_resolutions_from_16_to_1024(tmp_path, resolution):
    options = dataclasses.replace(SMALL, resolution=resolution, padding=1 if resolution < 64 else 2)
    result = baker.bake(_room_with_block(tmp_path), options)
    _physical(result)
    assert result.texels.count > 0.3 * resolution**2
    _agrees(result)


def test_a_4096_lightmap_stays_exact_in_its_direct_light(tmp_path):
    # 1.1e7 texels: one bounce (the second at 4096² took 414 s here, and agreed with the
    # reference to 2.7%); the direct light, ray traced, must equal the reference's exactly.
    pytest.importorskip("embreex")
    from baker.reference import reference

    result = baker.bake(_room_with_block(tmp_path), dataclasses.replace(SMALL, resolution=4096, bounces=1))
    assert np.all(np.isfinite(result.lightmap)) and result.texels.count > 1e7
    ref = reference(result, max_samples=2, round_samples=1, texels=2000)
    np.testing.assert_allclose(result.direct[ref.rows], ref.direct, rtol=1e-9, atol=1e-12)


def test_a_closed_box_lit_by_one_emissive_wall_agrees_with_the_reference(tmp_path):
    # No light but the x = 0 wall's emission (W/m²/sr), four bounces of it. Measured on 400
    # texels: 4.2% with the reference's noise removed at 64² (its corners dark by up to 46%:
    # texel VPLs a texel away from their receivers, where the disk term is coarse), 1.6% at 128².
    positions, triangles, normals = box((0, 0, 0), (2, 2, 2), inward=True)
    wall = np.all(np.abs(positions[triangles][:, :, 0]) < 1e-9, axis=1)
    glow = {"pbrMetallicRoughness": {"baseColorFactor": [0.7, 0.7, 0.7, 1.0]}, "emissiveFactor": [1.0, 0.8, 0.6]}
    parts = [part("walls", (positions, triangles[~wall], normals), (0.7, 0.7, 0.7)),
             part("glow", (positions, triangles[wall], normals), material=glow)]
    result = baker.bake(write_scene(tmp_path / "glow.glb", parts, []), dataclasses.replace(SMALL, bounces=4))
    _physical(result)
    assert result.direct.max() == 0 and result.report["bounces"]["done"] == 4
    ref, _ = _agrees(result, texels=400)
    assert ref.bounces == 4


def test_the_cornell_box_with_four_bounces_agrees_with_the_reference():
    # Measured on 400 texels: 3.9% with the reference's noise removed (its noise 1.7% RMS at 2048
    # samples; 2.2% for two bounces), 2.2% at 128².
    result = baker.bake(ASSETS / "cornell_box.glb", dataclasses.replace(SMALL, bounces=4))
    _physical(result)
    shares = [row["share"] for row in result.report["bounces"]["per_bounce"]]
    assert len(shares) == 4 and shares[0] > shares[1] > shares[2] > shares[3] > 0
    ref, _ = _agrees(result, texels=400)
    assert ref.bounces == 4
