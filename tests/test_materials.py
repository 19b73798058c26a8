"""The materials real assets use: texture transforms, vertex colours, alpha (MASK, BLEND),
transmission and double-sided surfaces, each on a small asset of tools/make_assets.py."""

import numpy as np
import pytest

import baker
from baker.geometry import build_soup, srgb_to_linear
from tools import make_assets

BOUNCE_ONCE = dict(resolution=64, light_resolution=64, bounces=1)


def _bake(tmp_path, build, **options):
    path = build(tmp_path / f"{build.__name__}.glb")
    return baker.bake(path, baker.BakeOptions(**{**BOUNCE_ONCE, **options}))


def test_a_transformed_texture_is_read_at_the_texels_its_transform_names(tmp_path):
    result = _bake(tmp_path, make_assets.texture_transform)
    p, albedo = result.texels.position, result.texels.albedo
    # uv' = (z / 2, 1 - x / 2): x < 1 is the bottom row of the texture, z > 1 its right column.
    away = (np.abs(p[:, 0] - 1) > 0.1) & (np.abs(p[:, 2] - 1) > 0.1)
    assert away.sum() > 0.6 * len(p)
    expected = np.array([srgb_to_linear(np.array(make_assets.QUADRANT_COLOURS[(int(x < 1), int(z > 1))]) / 255)
                         for x, z in p[away][:, [0, 2]]])
    np.testing.assert_allclose(albedo[away], expected, atol=1e-9)
    # Each quadrant of the floor shows its own colour: all four are there.
    assert len(np.unique(np.round(albedo[away], 3), axis=0)) == 4


def test_vertex_colours_multiply_the_base_colour_in_every_encoding(tmp_path):
    result = _bake(tmp_path, make_assets.vertex_colors)
    p, albedo = result.texels.position, result.texels.albedo
    for i, (_, _, linear) in enumerate(make_assets.VERTEX_COLOURS):
        on_quad = (p[:, 0] > i + 0.05) & (p[:, 0] < i + 0.95)
        assert on_quad.sum() > 20
        expected = np.array(make_assets.VERTEX_COLOUR_FACTOR) * np.array(linear)
        np.testing.assert_allclose(albedo[on_quad], np.broadcast_to(expected, (on_quad.sum(), 3)), atol=1e-6)


def _checker_alpha(u, v):
    """cutout_card's alpha, sampled bilinearly (clamp to edge) at uv: 1 on its even squares."""
    n = make_assets.CUTOUT_CHECKER
    image = (np.add.outer(np.arange(n), np.arange(n)) % 2 == 0).astype(float)
    x, y = u * n - 0.5, v * n - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0

    def texel(i, j):
        return image[np.clip(j, 0, n - 1), np.clip(i, 0, n - 1)]

    return ((1 - fx) * (1 - fy) * texel(x0, y0) + fx * (1 - fy) * texel(x0 + 1, y0)
            + (1 - fx) * fy * texel(x0, y0 + 1) + fx * fy * texel(x0 + 1, y0 + 1))


@pytest.mark.parametrize("shadows", ["embree", "shadowmap"])
def test_a_cut_out_cards_shadow_has_holes_exactly_where_alpha_is_below_the_cutoff(tmp_path, shadows):
    result = _bake(tmp_path, make_assets.cutout_card, direct_shadows=shadows, resolution=128, light_resolution=256)
    p = result.texels.position
    floor = p[:, 1] < 0.5
    under = floor & (np.abs(p[:, 0] - 1) < 0.5) & (np.abs(p[:, 2] - 1) < 0.5)
    alpha = _checker_alpha(p[:, 0] - 0.5, p[:, 2] - 0.5)  # the card point straight above
    lit = result.direct[:, 0] > 0.5
    # Away from the cutoff's line (where the shadow map's filter blurs it), a floor texel under
    # the card is lit exactly where the card's alpha above it is below the cutoff.
    margin = 0.1 if shadows == "embree" else 0.35
    clear = under & (np.abs(alpha - 0.5) > margin)
    assert clear.sum() > 100
    np.testing.assert_array_equal(lit[clear], alpha[clear] < 0.5)
    assert lit[floor & ~under].mean() > 0.97  # in the open (but beside the card's edge)
    # The light G-buffer passes the cut-out texels too: VPLs on the floor under the card exist
    # only below its holes.
    if shadows == "embree":
        vpls = baker.bake(tmp_path / "cutout_card.glb", baker.BakeOptions(resolution=64, light_resolution=256))
        q = vpls.light_gbuffers.vpls.position
        below = (q[:, 1] < 0.5) & (np.abs(q[:, 0] - 1) < 0.5) & (np.abs(q[:, 2] - 1) < 0.5)
        a = _checker_alpha(q[below, 0] - 0.5, q[below, 2] - 0.5)
        assert below.sum() > 100 and np.all(a[np.abs(a - 0.5) > 0.1] < 0.5)


def test_cut_out_parts_of_a_receiver_are_not_receivers(tmp_path):
    result = _bake(tmp_path, make_assets.cutout_card, resolution=128)
    p = result.texels.position
    card = p[:, 1] > 0.5
    alpha = _checker_alpha(p[card, 0] - 0.5, p[card, 2] - 0.5)
    assert card.sum() > 100 and result.texels.cut_out > 100
    assert np.all(alpha >= 0.5 - 1e-9)  # every texel left on the card lies where alpha keeps it
    assert np.all(np.isfinite(result.lightmap)) and result.report["lightmap"]["texels_cut_out"] == result.texels.cut_out


@pytest.mark.parametrize("shadows", ["embree", "shadowmap"])
def test_half_transparent_panels_let_through_half_the_light(tmp_path, shadows):
    result = _bake(tmp_path, make_assets.half_transparent, direct_shadows=shadows, resolution=96, bounces=2,
                   light_resolution=128)
    p = result.texels.position
    floor = p[:, 1] < 0.5
    for centre in (1.0, 3.0):  # BLEND alpha 0.5, then transmission 0.5
        under = floor & (np.abs(p[:, 0] - centre) < 0.4) & (np.abs(p[:, 2] - 1) < 0.4)
        assert under.sum() > 50
        np.testing.assert_allclose(result.direct[under, 0], 0.5, atol=1e-6 if shadows == "embree" else 0.02)
    # In the bounce: the floor under a panel reflects half the light the open floor does, and
    # the panel itself reflects the half it stops (opacity 0.5 x albedo 0.8).
    vpls = result.light_gbuffers.vpls
    q, reflected = vpls.position, (vpls.albedo * vpls.flux)[:, 0]
    open_floor = (q[:, 1] < 0.5) & (np.abs(q[:, 0] - 2) < 0.3)
    for centre in (1.0, 3.0):
        below = (q[:, 1] < 0.5) & (np.abs(q[:, 0] - centre) < 0.4) & (np.abs(q[:, 2] - 1) < 0.4)
        panel = (q[:, 1] > 0.5) & (np.abs(q[:, 0] - centre) < 0.4)
        np.testing.assert_allclose(reflected[below], 0.5 * reflected[open_floor].mean(), rtol=1e-9)
        np.testing.assert_allclose(vpls.albedo[panel, 0], 0.5 * 0.8, rtol=1e-9)
        np.testing.assert_allclose(vpls.transmitted[below], 0.5)


def test_rays_pass_see_through_surfaces_at_their_transmittance(tmp_path):
    from baker.visibility import Occluder

    result = _bake(tmp_path, make_assets.half_transparent)
    soup = build_soup(result.scene, result.atlas)
    occluder = Occluder.build(soup.positions, np.zeros(3), 4.0, soup.see_through, soup.opacity)
    starts = np.array([[1.0, 2.0, 1.0], [3.0, 2.0, 1.0], [2.0, 2.0, 1.0], [1.0, 2.0, 1.0]])
    ends = np.array([[1.0, 0.0, 1.0], [3.0, 0.0, 1.0], [2.0, 0.0, 1.0], [1.0, 1.5, 1.0]])
    up = np.tile([0.0, 1.0, 0.0], (4, 1))
    passed = occluder.transmittance(starts, np.zeros((4, 3)), ends, up)
    np.testing.assert_allclose(passed, [0.5, 0.5, 1.0, 1.0], atol=1e-6)
    cut = _bake(tmp_path, make_assets.cutout_card)
    soup = build_soup(cut.scene, cut.atlas)
    occluder = Occluder.build(soup.positions, np.zeros(3), 4.0, soup.see_through, soup.opacity)
    # Straight down through the middle of each checker square of the card: blocked on the opaque ones.
    centres = (np.arange(4) + 0.5) / 4
    u, v = (a.ravel() for a in np.meshgrid(centres, centres))
    top = np.stack([u + 0.5, np.full_like(u, 2.0), v + 0.5], axis=1)
    bottom = top * [1, 0, 1] + [0, 0.01, 0]
    passed = occluder.transmittance(top, np.zeros_like(top), bottom, np.tile([0.0, 1.0, 0.0], (16, 1)))
    np.testing.assert_array_equal(passed, (_checker_alpha(u, v) < 0.5).astype(np.float32))


def test_a_double_sided_card_lit_from_behind_reflects_from_its_back_face(tmp_path):
    result = _bake(tmp_path, make_assets.double_sided_card, bounces=2, resolution=64)
    vpls = result.light_gbuffers.vpls
    on_card = np.abs(vpls.position[:, 2]) < 1e-6
    assert on_card.sum() > 100
    np.testing.assert_allclose(vpls.normal[on_card], np.tile([0.0, 0.0, -1.0], (on_card.sum(), 1)), atol=1e-9)
    p = result.texels.position
    wall, card = p[:, 2] < -0.5, np.abs(p[:, 2]) < 1e-6
    assert np.all(result.direct[wall] == 0) and np.all(result.direct[card] == 0)  # both face away from the sun
    assert result.indirect[wall].min() > 0  # the card's back lights the wall behind it
    # One-sided, the same card reflects nothing towards the wall.
    one_sided = baker.bake(_one_sided(tmp_path / "double_sided_card.glb", tmp_path / "one_sided.glb"),
                           baker.BakeOptions(resolution=64, light_resolution=64))
    q = one_sided.texels.position
    assert one_sided.indirect[q[:, 2] < -0.5].max() == 0


def _one_sided(source, target):
    """`source` again with every material single-sided."""
    import copy

    from baker.gltf_document import read_gltf
    from baker.gltf_export import _copy_buffers
    from baker.gltf_write import GlbBuilder

    doc = read_gltf(source)
    gltf = copy.deepcopy(doc.gltf)
    builder = GlbBuilder(gltf)
    _copy_buffers(doc, gltf, builder)
    for material in gltf["materials"]:
        material.pop("doubleSided", None)
    builder.write(target)
    return target


def test_the_report_warns_where_a_double_sided_back_receives_more_than_its_front(tmp_path):
    result = _bake(tmp_path, make_assets.double_sided_card, bounces=2)
    names = [w["name"] for w in result.report["warnings"]]
    assert "double_sided_back_lit" in names
    shares = result.report["double_sided"]["back_brighter_share_by_mesh"]
    assert shares["card"] > 0.9  # the light sees its back alone
    lit_front = _bake(tmp_path, make_assets.cutout_card)  # not double-sided: nothing to say
    assert "double_sided_back_lit" not in [w["name"] for w in lit_front.report["warnings"]]
