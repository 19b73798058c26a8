"""Emitting surfaces and any number of bounces (baker/bounces.py, baker/surface_vpls.py): the
closed sphere bounce by bounce, a square emitter's analytic form factor, emissive materials as
read, the report's bounces, and emitters that are stiff."""

import math

import numpy as np
import pytest

import baker
from baker.errors import BakeWarning
from baker.geometry import srgb_to_linear
from baker.scene_builder import box, icosphere, part, point_light, quad, write_scene
from tools import make_assets

STRENGTH = "KHR_materials_emissive_strength"


def emissive(radiance, factor=(1.0, 1.0, 1.0), albedo=0.0, **extra) -> dict:
    """A material that emits `radiance` x factor (W/m²/sr) through KHR_materials_emissive_strength."""
    return {"pbrMetallicRoughness": {"baseColorFactor": [albedo, albedo, albedo, 1.0], "metallicFactor": 0.0},
            "emissiveFactor": list(factor), "extensions": {STRENGTH: {"emissiveStrength": radiance}}, **extra}


@pytest.fixture(scope="module")
def sphere(tmp_path_factory):
    """A closed sphere of radius 2 and albedo 0.5 with a 3 cd point light at its centre."""
    path = tmp_path_factory.mktemp("sphere") / "sphere.glb"
    return write_scene(path, [part("sphere", icosphere(2.0, 4, inward=True), [0.5] * 3)],
                       [point_light((0, 0, 0), intensity=3.0)])


SPHERE = dict(resolution=64, light_resolution=64)


def _sphere_limit(bounces: int) -> float:
    """E / (I / R²) after `bounces` bounces: sum over k < N of rho^k."""
    return sum(0.5**k for k in range(bounces))


def test_inside_a_closed_sphere_every_bounce_adds_rho_to_the_power_k(sphere):
    # One bake of 8 bounces holds the bakes of 2..7: bounce k's light does not depend on how
    # many follow it (the bake of 3 is its first three, bit for bit).
    e0 = 3.0 / 2.0**2
    eight = baker.bake(sphere, baker.BakeOptions(**SPHERE, bounces=8))
    assert [light.bounce for light in eight.bounces] == [1, 2, 3, 4, 5, 6, 7, 8]
    for n in range(2, 9):
        total = sum(light.irradiance for light in eight.bounces if light.bounce <= n)
        np.testing.assert_allclose(total / e0, _sphere_limit(n), rtol=0.01, err_msg=f"{n} bounces")
    np.testing.assert_allclose(eight.direct + eight.indirect, sum(light.irradiance for light in eight.bounces))
    three = baker.bake(sphere, baker.BakeOptions(**SPHERE, bounces=3))
    np.testing.assert_array_equal(three.indirect, eight.bounces[1].irradiance + eight.bounces[2].irradiance)
    shares = [row["share"] for row in eight.report["bounces"]["per_bounce"]]
    assert sum(shares) == pytest.approx(1.0)
    np.testing.assert_allclose(shares[1:], np.array(shares[:-1]) * 0.5, rtol=0.01)  # each half the one before


def test_auto_stops_within_one_percent_of_the_limit(sphere):
    result = baker.bake(sphere, baker.BakeOptions(**SPHERE, bounces="auto"))
    e0 = 3.0 / 2.0**2
    np.testing.assert_allclose((result.direct + result.indirect) / e0, 2.0, rtol=0.01)
    bounces = result.report["bounces"]
    assert bounces["asked"] == "auto" and 6 <= bounces["done"] <= 10
    assert bounces["stopped"].startswith(f"auto: bounce {bounces['done']} added")
    assert {"what": f"bounces after bounce {bounces['done']}", "why": bounces["stopped"]} in result.report["skipped"]
    assert all(row["seconds"] >= 0 for row in bounces["per_bounce"])


def _rectangle_form_factor(x, z, half, height):
    """Form factor from a point of a plane (facing up) to a parallel square of side 2 half
    centred `height` above the origin (facing down): the corner formula, four times."""
    def corner(a, b):
        a, b = a / height, b / height
        return (a / math.hypot(1, a) * math.atan(b / math.hypot(1, a))
                + b / math.hypot(1, b) * math.atan(a / math.hypot(1, b))) / (2 * math.pi)

    total = 0.0
    for edge_x, sign_x in ((half - x, 1), (-half - x, -1)):
        for edge_z, sign_z in ((half - z, 1), (-half - z, -1)):
            total += sign_x * sign_z * math.copysign(1, edge_x) * math.copysign(1, edge_z) * corner(abs(edge_x),
                                                                                                  abs(edge_z))
    return total


def test_a_square_emitter_lights_a_plane_by_the_analytic_form_factor(tmp_path):
    # E = pi L F at every point of the plane; a coloured factor times the strength is L.
    radiance, factor, height = 5.0, (1.0, 0.5, 0.25), 1.0
    lamp = part("lamp", quad((-0.5, height, -0.5), (1, 0, 0), (0, 0, 1)), material=emissive(radiance, factor))
    floor = part("floor", quad((-2, 0, 2), (4, 0, 0), (0, 0, -4)), (0.5, 0.5, 0.5))
    path = write_scene(tmp_path / "lamp.glb", [lamp, floor], [], extensions_used=(STRENGTH,))
    result = baker.bake(path, baker.BakeOptions(resolution=64, light_resolution=64))
    p, irradiance = result.texels.position, result.direct + result.indirect
    on_floor = np.flatnonzero(p[:, 1] < 1e-9)
    assert len(on_floor) > 1000
    expected = np.array([math.pi * radiance * _rectangle_form_factor(x, z, 0.5, height)
                         for x, z in p[on_floor][:, [0, 2]]])
    for channel, f in enumerate(factor):
        np.testing.assert_allclose(irradiance[on_floor, channel], f * expected, rtol=0.01)
    assert result.direct.max() == 0  # all of it the emitter's, none a punctual light's
    emitters = result.report["bounces"]["emitters"]
    np.testing.assert_allclose(emitters["flux_w"], math.pi * radiance * np.array(factor), rtol=1e-6)  # pi L A
    # The emitter's own texels store the light they receive (the floor's, its back is black), not L.
    on_lamp = p[:, 1] > height - 1e-9
    assert irradiance[on_lamp].max() < 0.1 * math.pi * radiance


def test_emissive_materials_are_read_as_factor_times_texture_times_strength(tmp_path):
    path = make_assets.emissive_room(tmp_path / "emissive_room.glb")
    result = baker.bake(path, baker.BakeOptions(resolution=96, light_resolution=64, bounces=1))
    texels = result.texels
    p = texels.position
    on_screen = np.abs(p[:, 2] - 0.01) < 1e-6
    # The screen's image upright on the wall: row 0 (its top, y > 1.2), column 0 at x < 1.5,
    # each quadrant two texture pixels a side (0.3 x 0.2 m); bilinear filtering blends them
    # within one pixel's half of the quadrants' borders.
    screen = np.flatnonzero(on_screen & (np.abs(p[:, 0] - 1.5) > 0.16) & (np.abs(p[:, 1] - 1.2) > 0.11))
    assert len(screen) > 20
    quadrant = list(zip((p[screen, 1] < 1.2).astype(int), (p[screen, 0] > 1.5).astype(int)))
    expected = make_assets.SCREEN_STRENGTH * srgb_to_linear(
        np.array([make_assets.SCREEN_COLOURS[q] for q in quadrant]) / 255.0)
    np.testing.assert_allclose(texels.emission[screen], expected, rtol=1e-9)
    neon = np.flatnonzero(np.abs(p[:, 1] - 2.45) < 1e-6)
    np.testing.assert_allclose(texels.emission[neon], np.broadcast_to(
        make_assets.NEON_STRENGTH * np.array(make_assets.NEON_FACTOR), (len(neon), 3)))
    walls = np.flatnonzero(texels.emission.max(axis=1) == 0)
    assert len(walls) > 0.9 * texels.count and result.indirect[walls].sum(1).min() >= 0
    assert result.report["bounces"]["emitters"]["emitting_texels"] == on_screen.sum() + len(neon)
    assert "emission_not_baked" not in [w["name"] for w in result.report["warnings"]]


def test_emissive_off_leaves_emission_out_and_says_so(tmp_path):
    lamp = part("lamp", quad((-0.5, 1, -0.5), (1, 0, 0), (0, 0, 1)), material=emissive(5.0))
    floor = part("floor", quad((-2, 0, 2), (4, 0, 0), (0, 0, -4)))
    path = write_scene(tmp_path / "lamp.glb", [lamp, floor], [point_light((1.5, 1, 0), intensity=1.0)],
                       extensions_used=(STRENGTH,))
    with pytest.warns(BakeWarning, match="emission_not_baked"):
        off = baker.bake(path, baker.BakeOptions(resolution=32, light_resolution=32, emissive="off"))
    on = baker.bake(path, baker.BakeOptions(resolution=32, light_resolution=32))
    assert [w["name"] for w in off.report["warnings"]] == ["emission_not_baked"] and on.report["warnings"] == []
    assert {"what": "emitting surfaces' light", "why": "--emissive off"} in off.report["skipped"]
    assert "emitters" not in off.report["bounces"] and on.report["bounces"]["emitters"]["vpls"] > 0
    np.testing.assert_array_equal(off.direct, on.direct)
    assert (on.indirect.sum() - off.indirect.sum()) > 10 * off.indirect.sum()
    # Without any emissive material the report says the step was left out, and why.
    plain = baker.bake(write_scene(tmp_path / "plain.glb", [floor], [point_light((0, 1, 0))]),
                       baker.BakeOptions(resolution=32, light_resolution=32))
    assert {"what": "emitting surfaces' light", "why": "no material the meshes use emits light"} in \
        plain.report["skipped"]


def test_an_asset_lit_by_nothing_at_all_is_a_clear_error(tmp_path):
    floor = part("floor", quad((-2, 0, 2), (4, 0, 0), (0, 0, -4)))
    dark = part("dark", quad((-0.5, 1, -0.5), (1, 0, 0), (0, 0, 1)), material=emissive(5.0))
    # (with --no-default-sky: else the default sky lights it, tests/test_sky.py)
    with pytest.raises(baker.SceneError, match="no light"):
        baker.bake(write_scene(tmp_path / "none.glb", [floor], []), baker.BakeOptions(resolution=32, default_sky=False))
    with pytest.raises(baker.SceneError, match="no light"):
        baker.bake(write_scene(tmp_path / "off.glb", [floor, dark], [], extensions_used=(STRENGTH,)),
                   baker.BakeOptions(resolution=32, emissive="off", default_sky=False))
    # an emitter is a light: it bakes without the default sky
    lit = baker.bake(write_scene(tmp_path / "on.glb", [floor, dark], [], extensions_used=(STRENGTH,)),
                     baker.BakeOptions(resolution=32, default_sky=False))
    assert lit.lightmap.max() > 0 and lit.sky is None


def test_an_emitter_of_no_size_and_one_of_radiance_1e9_next_to_a_wall_bake_finite(tmp_path):
    room = part("room", box((0, 0, 0), (2, 2, 2), inward=True))
    # 0.2 m panel of radiance 1e9 facing the x = 0 wall 1e-3 m away: the wall gets at most pi L
    # straight from it (the point-to-disk form factor of each texel keeps every term finite).
    panel = part("panel", quad((1e-3, 0.9, 1.1), (0, 0.2, 0), (0, 0, -0.2)), material=emissive(1e9, albedo=0.8))
    hot = baker.bake(write_scene(tmp_path / "hot.glb", [room, panel], [], extensions_used=(STRENGTH,)),
                     baker.BakeOptions(resolution=64, light_resolution=64, bounces=3))
    assert np.all(np.isfinite(hot.lightmap)) and hot.lightmap.min() >= 0
    first = next(light for light in hot.bounces if light.source == "emitting surfaces").irradiance
    assert 0.5 * math.pi * 1e9 < first.max() <= math.pi * 1e9 * (1 + 1e-6)
    # A 1e-6 m emitter has no area in the lightmap: its triangles are sampled instead, and a
    # zero-area one is dropped with the degenerate triangles.
    tiny = part("tiny", quad((1, 1, 1), (1e-6, 0, 0), (0, 0, 1e-6)), material=emissive(1e9, albedo=0.8))
    flat = part("flat", (np.array([[0.5, 1, 0.5], [0.6, 1, 0.5], [0.7, 1, 0.5]]), np.array([[0, 1, 2]]),
                         np.repeat([[0, -1.0, 0]], 3, axis=0)), material=emissive(1e9))
    small = baker.bake(write_scene(tmp_path / "tiny.glb", [room, tiny, flat], [], extensions_used=(STRENGTH,)),
                       baker.BakeOptions(resolution=64, light_resolution=64, bounces=3))
    assert np.all(np.isfinite(small.lightmap)) and small.lightmap.min() >= 0 and small.lightmap.max() > 0
    emitters = small.report["bounces"]["emitters"]
    assert emitters["triangles_without_texels_sampled"] == 2 and small.report["scene"]["degenerate_triangles_skipped"]
    inst = next(inst for inst in small.scene.instances if inst.name.startswith("tiny"))
    corners = inst.positions[inst.triangles]  # 1e-6 m in float32 beside 1 m: 9.5e-7 m
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1).sum()
    np.testing.assert_allclose(emitters["flux_w"], math.pi * 1e9 * area, rtol=1e-6)


def test_auto_at_its_most_bounces_and_double_sided_backs_after_the_second_are_warnings(tmp_path, monkeypatch):
    # A closed white box (albedo 1) keeps every bounce's light: auto stops only at its most.
    import baker.bounces

    monkeypatch.setattr(baker.bounces, "MAX_AUTO_BOUNCES", 5)
    white = write_scene(tmp_path / "white.glb", [part("room", box((0, 0, 0), (2, 2, 2), inward=True), (1, 1, 1))],
                        [point_light((1, 1, 1), intensity=1.0)])
    with pytest.warns(BakeWarning, match="bounces_capped"):
        capped = baker.bake(white, baker.BakeOptions(resolution=32, light_resolution=32, bounces="auto"))
    assert capped.report["bounces"]["done"] == 5 and capped.report["bounces"]["capped"]
    card = make_assets.double_sided_card(tmp_path / "card.glb")
    names = [w["name"] for w in baker.bake(card, baker.BakeOptions(resolution=32, light_resolution=32,
                                                                    bounces=3)).report["warnings"]]
    assert "double_sided_bounces_front_only" in names
