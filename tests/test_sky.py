"""The sky (issue 17): uniform, gradient and environment skies baked as K directional light
views, on analytic scenes, against the Monte Carlo reference, and on every real asset that
carries no light (the default sky)."""

import json
import math
import warnings

import numpy as np
import pytest

import baker
from baker.errors import BakeWarning, OptionsError, SceneError
from baker.lights.sky import LUMINANCE, environment_sky, gradient_sky, pixel_moments, row_solid_angles, uniform_sky
from baker.lights.sky_views import equal_area_cells, sky_views
from baker.scene_builder import box, directional_light, part, point_light, quad, room_with_roof_hole, write_scene

RADIANCE = (0.5, 1.0, 2.0)  # W/m²/sr, a colour so that every channel is checked


def _bake(path, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BakeWarning)
        return baker.bake(path, baker.BakeOptions(**options))


def _plane(tmp_path, name="plane.glb", lights=()):
    return write_scene(tmp_path / name, [part("ground", quad((-2, 0, 2), (4, 0, 0), (0, 0, -4)))], list(lights))


def _write_environment(path, image):
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(image.shape[1], image.shape[0], 3, "float")
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    out.write_image(np.ascontiguousarray(image, dtype=np.float32))
    out.close()
    return path


def _direction_of_pixel(row, col, height, width):
    """The unit direction of a pixel centre of an equirectangular image (lights/sky.py)."""
    theta = (row + 0.5) * math.pi / height
    phi = 2 * math.pi * ((col + 0.5) / width - 0.5)
    return np.array([math.sin(theta) * math.cos(phi), math.cos(theta), math.sin(theta) * math.sin(phi)])


# The sky's pieces on their own.

def test_cells_have_equal_solid_angle_and_the_views_carry_all_of_the_sky():
    for count in (2, 4, 8, 16, 64, 256):
        cells = equal_area_cells(count)
        assert len(cells) == count
        np.testing.assert_allclose((cells.z_high - cells.z_low) * cells.phi_width, 4 * math.pi / count, rtol=1e-9)
        assert np.all((cells.z_low >= 0) | (cells.z_high <= 0))  # no cell straddles the horizon
        views = sky_views(uniform_sky(RADIANCE), count)
        np.testing.assert_allclose(views.total, 4 * math.pi * np.array(RADIANCE), rtol=1e-9)
        assert sum(v["share"] for v in views.report()["view_list"]) == pytest.approx(1.0, abs=1e-9)
        # A plane facing up gets the upper cells' irradiance vectors exactly: pi L at every K.
        direction, illuminance = views.directions_and_illuminance()
        up = np.maximum(direction[:, 1], 0) @ illuminance
        np.testing.assert_allclose(up, math.pi * np.array(RADIANCE), rtol=1e-9)


def test_an_environments_light_is_its_pixels_and_its_centre_column_looks_along_plus_x(tmp_path):
    height, width = 32, 64
    image = np.random.default_rng(0).random((height, width, 3))
    path = _write_environment(tmp_path / "noise.exr", image)
    sky = environment_sky(path)
    total = np.einsum("hwc,h->c", image, row_solid_angles(height, width))
    np.testing.assert_allclose(sky_views(sky, 16).total, total, rtol=1e-6)
    np.testing.assert_allclose(pixel_moments(height, width).sum(axis=(0, 1)), 0, atol=1e-12)
    centre = _direction_of_pixel(height // 2, width // 2, height, width)
    assert centre[0] > 0.99  # the centre column looks along +X
    assert _direction_of_pixel(height // 2, 3 * width // 4, height, width)[2] > 0.99  # a quarter right: +Z
    np.testing.assert_allclose(sky.radiance(centre[None]), image[None, height // 2, width // 2], rtol=1e-6)
    turned = environment_sky(path, rotation=90)  # right-handed about +Y: what was at +X arrives from -Z
    np.testing.assert_allclose(turned.radiance(np.array([[0.0, centre[1], -centre[0]]])),
                               image[None, height // 2, width // 2], rtol=1e-6)
    with pytest.raises(SceneError, match="twice as wide as high"):
        environment_sky(_write_environment(tmp_path / "square.hdr", np.ones((16, 16, 3))))
    with pytest.raises(SceneError, match="no such file"):
        environment_sky(tmp_path / "nowhere.hdr")
    (tmp_path / "broken.exr").write_bytes(b"not an image")
    with pytest.raises(SceneError, match="cannot read"):
        environment_sky(tmp_path / "broken.exr")


def test_a_bright_patch_gets_a_view_of_its_own_pointing_at_it(tmp_path):
    height, width = 64, 128
    image = np.full((height, width, 3), 0.2)
    image[20:22, 40:42] = 5e3  # about 80% of the light, in 4 pixels
    sky = environment_sky(_write_environment(tmp_path / "sun.hdr", image))
    views = sky_views(sky, 32)
    patches = [v for v in views.views if v.kind == "bright patch"]
    assert len(views.views) == 33 and len(patches) == 1
    expected = _direction_of_pixel(20.5, 40.5, height, width)
    assert math.degrees(math.acos(min(1.0, patches[0].direction @ expected))) < 0.5
    assert patches[0].radiance_integral.sum() / views.total.sum() > 0.7


def test_a_gradient_with_a_black_ground_leaves_out_the_lower_hemisphere():
    views = sky_views(gradient_sky((0.3, 0.5, 1.0), (1, 1, 1), (0, 0, 0)), 64)
    assert len(views.views) == 32 and all(v.direction[1] > 0 for v in views.views)
    assert views.skipped == ({"what": "32 sky views below the horizon", "why": "the ground colour is black"},)
    # Above the horizon: pi (horizon + (zenith - horizon) / 2) for L linear in y, on a plane facing up
    # (∫ (h + c y) y dω = pi h + 2 pi c / 3 over the hemisphere).
    # A view has one direction, its cell's luminance's: luminance is exact, a channel whose light
    # leans another way within the cell (red, brighter at the horizon) errs by the cosine between.
    direction, illuminance = views.directions_and_illuminance()
    up = np.maximum(direction[:, 1], 0) @ illuminance
    expected = math.pi * 1 + 2 * math.pi / 3 * (np.array([0.3, 0.5, 1.0]) - 1)
    assert up @ LUMINANCE == pytest.approx(expected @ LUMINANCE, rel=1e-9)
    np.testing.assert_allclose(up, expected, rtol=0.02)


# Bakes against analytic answers.

def test_an_open_plane_under_a_uniform_sky_gets_pi_l(tmp_path):
    result = _bake(_plane(tmp_path), resolution=32, light_resolution=64, sky="uniform", sky_radiance=RADIANCE)
    expected = math.pi * np.array(RADIANCE)
    np.testing.assert_allclose(result.direct + result.indirect, np.broadcast_to(expected, result.direct.shape),
                               rtol=5e-3)
    sky = result.report["sky"]
    assert sky["kind"] == "uniform" and sky["views_requested"] == 64 and len(sky["view_list"]) == sky["views"] == 64
    assert sum(view["share"] for view in sky["view_list"]) == pytest.approx(1.0)
    # The lower hemisphere's views see only the plane's back: no VPL; each view's light is
    # listed with its share and direction.
    assert all(view["vpls"] == 0 for view in sky["view_list"] if view["elevation_deg"] < 0)
    assert {"texels", "unshadowed_normals"} <= set(sky["error"])


def _wall_scene(tmp_path, height=1.0):
    """A black wall (albedo 0) 20 m long and `height` high along z at x = 0, facing +x, and a
    floor strip beside it from x = 0 to 4.5 (a wall 10 times the floor's reach: the formula
    for an infinite wall is met within 0.04% at x = 4)."""
    floor = part("floor", quad((0, 0, 1), (4.5, 0, 0), (0, 0, -2)), (0.5, 0.5, 0.5))
    wall = part("wall", quad((0, 0, 10), (0, 0, -20), (0, height, 0)), (0, 0, 0))
    return write_scene(tmp_path / "wall.glb", [floor, wall])


def _wall_errors(result, height=1.0):
    """(x, relative error) of the floor's texels beside the wall's middle against
    E = pi L (1 - (1 - x / sqrt(x² + h²)) / 2)."""
    position = result.texels.position
    floor = (position[:, 1] < 1e-9) & (np.abs(position[:, 2]) < 0.9) & (position[:, 0] > 0.1)
    x = position[floor, 0]
    expected = math.pi * (1 - (1 - x / np.sqrt(x * x + height * height)) / 2)
    return x, (result.direct + result.indirect)[floor].mean(axis=1) / expected - 1


def test_the_floor_beside_a_black_wall_gets_the_sky_the_wall_leaves_it(tmp_path):
    result = _bake(_wall_scene(tmp_path), resolution=256, light_resolution=128, sky="uniform", sky_views=1024)
    x, error = _wall_errors(result)
    for at in (0.25, 0.5, 1.0, 2.0, 4.0):
        near = np.abs(x - at) < 0.06
        assert near.sum() >= 10, at
        assert np.abs(error[near]).max() < 0.02, (at, np.abs(error[near]).max())


def test_the_error_falls_as_the_views_grow(tmp_path):
    path = _wall_scene(tmp_path)
    rmse, measured = [], []
    for count in (16, 64, 256):
        result = _bake(path, resolution=256, light_resolution=128, sky="uniform", sky_views=count, bounces=1)
        rmse.append(float(np.sqrt(np.mean(_wall_errors(result)[1] ** 2))))
        measured.append(result.report["sky"]["error"]["texels"]["rmse_relative"])
    assert rmse[0] > 2 * rmse[1] > 4 * rmse[2], rmse  # measured: 7.7%, 3.0%, 0.76%
    assert measured[0] > measured[1] > measured[2], measured  # the report's own figure follows


# Against the Monte Carlo reference.

@pytest.mark.parametrize("visibility", ["embree", "none"])
def test_a_box_with_a_hole_in_its_roof_agrees_with_the_reference(tmp_path, visibility):
    """The sky reaches the room through the hole alone, directly on the floor below it and by
    its bounce everywhere else; K = 1024 views (measured at 64²: 4.0% with visibility, 4.2%
    without; 8.6% and 8.7% at K = 256). Direct shadows are ray traced in both: at 64² light
    images a shadow map lets the sky in under the roof slab where it meets the walls (178%)."""
    from test_stability import SMALL, _agrees

    room, roof = room_with_roof_hole(2.0, 1.2, 0.1)
    path = write_scene(tmp_path / "roof_hole.glb", [part("room", room, (0.7, 0.7, 0.7)),
                                                    part("roof", roof, (0.7, 0.7, 0.7))])
    result = _bake(path, resolution=SMALL.resolution, light_resolution=SMALL.light_resolution, sky="uniform",
                   sky_views=1024, indirect_visibility=visibility)
    assert result.report["second_bounce"]["visibility"]["mode"] == visibility
    assert result.report["direct_light"]["direct_shadows"] == "embree"
    _agrees(result)


def test_the_reference_sees_pi_l_on_an_open_plane_and_an_environments_sun(tmp_path):
    pytest.importorskip("embreex")
    from baker.reference import reference

    plane = _plane(tmp_path)
    result = _bake(plane, resolution=32, light_resolution=64, sky="uniform", sky_radiance=RADIANCE)
    ref = reference(result, max_samples=64)
    np.testing.assert_allclose(ref.irradiance, np.broadcast_to(math.pi * np.array(RADIANCE), ref.irradiance.shape),
                               rtol=1e-9)
    height, width = 64, 128
    image = np.full((height, width, 3), 0.2)
    image[20:22, 40:42] = 5e3
    path = _write_environment(tmp_path / "sun.hdr", image)
    result = _bake(plane, resolution=32, light_resolution=64, sky=str(path))
    ref = reference(result, max_samples=1024, texels=100)
    moments = pixel_moments(height, width)
    stored = environment_sky(path).image  # RGBE: 8 bits of mantissa
    expected = np.einsum("hwc,hw->c", stored, np.maximum(moments[..., 1], 0))  # ∫ L y dω over the upper half
    mean = ref.irradiance.mean(axis=0)
    np.testing.assert_allclose(mean, expected, rtol=0.01)
    np.testing.assert_allclose(result.direct.mean(axis=0), expected, rtol=1e-6)  # the bake: exact on a plane


def _rectangle_form_factor(x, z, x0, x1, z0, z1, height):
    """(n,) the share of a point's cosine-weighted hemisphere (facing +y, at (x, 0, z)) that a
    rectangle [x0, x1] x [z0, z1] at `height` above it, parallel to the floor, fills: the corner
    formula F(A, B) = (A / a atan(B / a) + B / b atan(A / b)) / 2 pi, a = sqrt(1 + A²),
    b = sqrt(1 + B²) (odd in A and B), summed over the corners with their signs."""
    def corner(u, v):
        a, b = u / height, v / height
        ra, rb = np.sqrt(1 + a * a), np.sqrt(1 + b * b)
        return (a / ra * np.arctan(b / ra) + b / rb * np.arctan(a / rb)) / (2 * math.pi)

    return corner(x1 - x, z1 - z) - corner(x0 - x, z1 - z) - corner(x1 - x, z0 - z) + corner(x0 - x, z0 - z)


@pytest.mark.parametrize("shadows", ["embree", "shadowmap"])
def test_the_skys_light_passes_see_through_panels_at_their_opacity(tmp_path, shadows):
    """tools/make_assets.py's half-transparent panels (BLEND alpha 0.5, transmission 0.5, 1 m
    over a floor) under a uniform sky: the floor below gets pi L less half the share of its
    hemisphere each panel fills (the asset's own sun, baked alone, taken away)."""
    from tools import make_assets

    path = make_assets.half_transparent(tmp_path / "half_transparent.glb")
    options = dict(resolution=96, light_resolution=128, bounces=1, direct_shadows=shadows)
    sun_alone = _bake(path, **options)
    both = _bake(path, sky="uniform", sky_views=256, **options)
    sky = (both.direct - sun_alone.direct).mean(axis=1)
    p = both.texels.position
    floor = (p[:, 1] < 0.5) & (np.abs(p[:, 2] - 1) < 0.6) & (p[:, 0] > 0.3) & (p[:, 0] < 3.7)
    x, z = p[floor, 0], p[floor, 2]
    blocked = sum(_rectangle_form_factor(x, z, x0, x0 + 1, 0.5, 1.5, 1.0) for x0 in (0.5, 2.5))
    expected = math.pi * (1 - 0.5 * blocked)
    assert floor.sum() > 300 and blocked.max() > 0.2  # texels under the panels and between them
    error = np.abs(sky[floor] / expected - 1)
    # Measured at K = 256: RMSE 0.74% (embree), 0.54% (shadow maps), max 2.9% and 2.0%, at the
    # panels' shadow edges; rays that took a see-through panel for opaque erred by 10.7%.
    assert np.sqrt(np.mean(error**2)) < 0.015 and error.max() < 0.05, (np.sqrt(np.mean(error**2)), error.max())


# Environments in the bake.

def _pole_scene(tmp_path):
    parts = [part("ground", quad((-3, 0, 3), (6, 0, 0), (0, 0, -6)), (0.6, 0.6, 0.6)),
             part("pole", box((-0.15, 0, -0.15), (0.15, 1.5, 0.15)), (0.5, 0.5, 0.5))]
    return write_scene(tmp_path / "pole.glb", parts)


@pytest.mark.parametrize("rotation", [0.0, 90.0])
def test_an_environments_bright_patch_casts_the_shadow_a_directional_light_from_there_would(tmp_path, rotation):
    height, width = 64, 128
    background, row, col = 0.05, 18, 90
    image = np.full((height, width, 3), background)
    image[row:row + 2, col:col + 2] = 2e4
    env = _write_environment(tmp_path / "sun.hdr", image)
    options = dict(resolution=128, light_resolution=128, sky_views=32, sky_rotation=rotation)
    lit = _bake(_pole_scene(tmp_path), sky=str(env), **options)
    patch = next(view for view in lit.report["sky"]["view_list"] if view["kind"] == "bright patch")
    # The same light as a uniform background and a directional light from the patch's view,
    # which points at the patch's pixels.
    a = math.radians(rotation)
    turn = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    towards = turn @ _direction_of_pixel(row + 0.5, col + 0.5, height, width)
    assert math.degrees(math.acos(min(1.0, float(np.dot(patch["direction"], towards))))) < 0.5
    sun_file = tmp_path / "sun.json"
    sun_file.write_text(json.dumps({"lights": [directional_light(-np.array(patch["direction"]), intensity=float(
        np.mean(patch["illuminance"])))]}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BakeWarning)
        expected = baker.bake(_pole_scene(tmp_path), baker.BakeOptions(sky="uniform", sky_radiance=(background,) * 3,
                                                                       **options), lights_file=sun_file)
    ground = lit.texels.position[:, 1] < 1e-9
    got, want = ((r.direct + r.indirect)[ground].mean(axis=1) for r in (lit, expected))
    shadow = want < 0.5 * np.median(want)
    assert shadow.sum() > 20  # the pole's shadow, on the far side from the patch
    offset = lit.texels.position[ground][shadow][:, [0, 2]].mean(axis=0)
    assert np.dot(offset, -towards[[0, 2]]) > 0
    assert np.all(got[shadow] < 0.5 * np.median(got))  # shadowed where the directional light shadows
    assert np.abs(got - want).max() < 0.03 * np.median(want)  # and as bright as that light and sky everywhere


# The default sky, and the sky beside the asset's own lights.

def test_an_asset_without_light_bakes_under_the_default_sky_and_says_so(tmp_path, capsys):
    from baker.cli import main

    plane = _plane(tmp_path)
    assert main([str(plane), "--out", str(tmp_path / "lm.exr"), "--report", str(tmp_path / "r.json"),
                 "--resolution", "32", "--light-resolution", "32"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "default sky" in err[0] and "--no-default-sky" in err[0], err
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["sky"]["kind"] == "uniform" and "default sky" in report["sky"]["default"]
    assert report["irradiance"]["total"]["mean"] == pytest.approx([math.pi] * 3, rel=5e-3)
    assert main([str(plane), "--out", str(tmp_path / "lm2.exr"), "--no-default-sky"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no light" in err[0] and not (tmp_path / "lm2.exr").exists()
    # Given lights or a sky, there is no default and no notice.
    lit = _plane(tmp_path, "lit.glb", [point_light((0, 1, 0), intensity=2.0)])
    assert main([str(lit), "--out", str(tmp_path / "lm3.exr"), "--report", str(tmp_path / "r3.json"),
                 "--resolution", "32", "--light-resolution", "32"]) == 0
    assert capsys.readouterr().err == "" and json.loads((tmp_path / "r3.json").read_text())["sky"] is None


def test_a_sky_adds_to_the_assets_lights(tmp_path):
    lamp = point_light((0, 1, 0), intensity=2.0)
    path = _plane(tmp_path, lights=[lamp])
    options = dict(resolution=32, light_resolution=64)
    alone = _bake(path, **options)
    both = _bake(path, sky="uniform", sky_radiance=RADIANCE, **options)
    np.testing.assert_allclose(both.direct, alone.direct + math.pi * np.array(RADIANCE), rtol=1e-6)
    assert [light["name"] for light in both.report["lights"]] == [light["name"] for light in alone.report["lights"]]
    assert both.report["warnings"] == []
    # A lightmap of the second bounce alone leaves the sky's direct light to an engine that has no sky from glTF.
    indirect = _bake(path, sky="uniform", lightmap_content="indirect", **options)
    assert [w["name"] for w in indirect.report["warnings"]] == ["sky_direct_not_baked"]


def test_seed_mode_normalizes_the_sky_as_one_light(tmp_path):
    from baker.gather import SEED_NC_PIXELS, vpl_weights

    path = write_scene(tmp_path / "corner.glb", [part("ground", quad((-2, 0, 2), (4, 0, 0), (0, 0, -4))),
                                                 part("wall", quad((-2, 0, -2), (4, 0, 0), (0, 2, 0)))])
    result = _bake(path, resolution=32, light_resolution=64, sky="uniform", sky_views=16, falloff="seed")
    assert np.all(np.isfinite(result.lightmap)) and result.indirect.max() > 0
    options = baker.BakeOptions(falloff="seed")
    weight = vpl_weights(result.light_gbuffers, result.lights, options)
    vpls = result.light_gbuffers.vpls
    # nc = 200 / |Pc| with |Pc| every sky view's VPLs together: the weights of a view, over its
    # own VPLs' seed intensity and albedo, are that one nc.
    nc = SEED_NC_PIXELS / len(vpls.view)
    light = result.lights[result.light_gbuffers.views[vpls.view[0]].light]
    rows = vpls.view == vpls.view[0]
    from baker.gather import seed_direct

    np.testing.assert_allclose(weight[rows], seed_direct(light, vpls.position[rows], vpls.normal[rows], 2.0)
                               * vpls.albedo[rows] * nc, rtol=1e-12)


def test_bad_skies_are_options_errors(tmp_path):
    for options, fragment in [(dict(sky="cloudy"), "--sky must be uniform, gradient"),
                              (dict(sky="uniform", sky_views=3), "--sky-views must be an even integer"),
                              (dict(sky="gradient", sky_ground=(0, -1, 0)), "--sky-ground must be three"),
                              (dict(sky_rotation=math.inf), "--sky-rotation must be a finite")]:
        with pytest.raises(OptionsError, match=fragment):
            baker.BakeOptions(**options).validated()


# Every shared real asset without lights, under the default sky.

def _openness(result, rays=64, seed=0):
    """(N,) the share of each texel's cosine-weighted hemisphere (shading normal) that reaches
    the sky: `rays` random cosine-weighted directions per texel, traced by Embree."""
    from baker.geometry import build_soup
    from baker.visibility import Occluder

    soup = build_soup(result.scene, result.atlas)
    occluder = Occluder.build(soup.positions, 0.5 * (result.scene.bounds[0] + result.scene.bounds[1]),
                              result.scene.extent)
    t = result.texels
    normal = np.repeat(t.normal, rays, axis=0)
    u = np.random.default_rng(seed).random((len(normal), 2))
    helper = np.where(np.abs(normal[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    tangent = np.cross(normal, helper)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    bitangent = np.cross(normal, tangent)
    r, phi = np.sqrt(u[:, :1]), 2 * math.pi * u[:, 1:]
    direction = r * np.cos(phi) * tangent + r * np.sin(phi) * bitangent + np.sqrt(1 - u[:, :1]) * normal
    geometric = np.repeat(t.geometric_normal, rays, axis=0)
    above = np.einsum("nc,nc->n", direction, geometric) > 0  # below the facet: the surface itself
    blocked = np.ones(len(direction), dtype=bool)
    blocked[above] = occluder.blocked_towards(np.repeat(t.position, rays, axis=0)[above], geometric[above],
                                              direction[above], np.repeat(t.texel_triangle, rays)[above])
    return (~blocked).reshape(-1, rays).mean(axis=1)


def test_every_real_asset_without_lights_bakes_under_the_default_sky(baked_assets):
    """tests/conftest.py bakes every shared real asset at 128² (light images 64², the default
    64 views), those without a light under the default sky: each is finite, and where an asset
    has crevices (texels that see less than 40% of the sky, by rays) as well as open faces
    (more than 90%), the open ones are brighter on average."""
    pytest.importorskip("embreex")
    from baker.surface_vpls import emits

    lightless = [asset for asset in baked_assets if not asset.name.startswith("assets/")
                 and not asset.result.scene.lights and not emits(asset.result.scene)]
    if not lightless:
        pytest.skip("shared real assets are not beside this checkout")
    # of the 42: 3 carry lights, 1 emits (MultiUVTest), 1 cannot bake (conftest.NOT_BAKING)
    assert len(lightless) == 37
    compared = []
    for asset in lightless:
        result = asset.result
        assert "default sky" in result.report["sky"]["default"], asset
        assert result.report["sky"]["views_requested"] == baker.BakeOptions().sky_views
        assert np.all(np.isfinite(result.lightmap)) and result.lightmap.max() > 0, asset
        total = (result.direct + result.indirect).mean(axis=1)
        openness = _openness(result)
        wide, narrow = openness > 0.9, openness < 0.4
        if wide.sum() >= 5 and narrow.sum() >= 5:
            compared.append(asset.name)
            assert total[wide].mean() > total[narrow].mean(), asset
    assert len(compared) >= 10, compared


def test_a_manifest_names_its_sky_and_the_cache_follows_the_images_content(tmp_path):
    from baker.batch.cache import cache_record
    from baker.batch.cli import run as run_batch
    from baker.batch.jobs import jobs_from_inputs

    (tmp_path / "props").mkdir()
    _plane(tmp_path / "props")
    env = _write_environment(tmp_path / "env.hdr", np.full((16, 32, 3), 0.5))
    (tmp_path / "bake.toml").write_text('out_dir = "baked"\n[defaults]\nresolution = 32\nlight_resolution = 32\n'
                                        'sky = "env.hdr"\nsky_views = 8\n[[asset]]\ninput = "props"\n')
    assert run_batch(["--manifest", str(tmp_path / "bake.toml"), "--quiet"]) == 0
    report = json.loads((tmp_path / "baked" / "plane" / "report.json").read_text())
    assert report["sky"]["kind"] == "environment" and report["sky"]["path"] == str(env.resolve())
    assert report["irradiance"]["total"]["mean"] == pytest.approx([0.5 * math.pi] * 3, rel=5e-3)

    def key(**settings):
        (job,) = jobs_from_inputs([str(tmp_path / "props")], tmp_path / "out", settings)
        return cache_record(job)["key"]

    lit = key(sky=str(env))
    assert key(sky=str(env)) == lit and key(sky="uniform") != lit
    assert key(sky="uniform", sky_radiance=[2, 2, 2]) != key(sky="uniform")
    _write_environment(env, np.full((16, 32, 3), 0.25))
    assert key(sky=str(env)) != lit  # the image's content, not its name
    with pytest.raises(OptionsError, match="no such file"):
        jobs_from_inputs([str(tmp_path / "props")], tmp_path / "out", {"sky": "gone.hdr"})
    with pytest.raises(OptionsError, match="sky_radiance must be three numbers"):
        jobs_from_inputs([str(tmp_path / "props")], tmp_path / "out", {"sky_radiance": [1, 2]})
