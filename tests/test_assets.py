"""Every bundled asset, and the shared real-world assets, bake to a sane lightmap."""

import json

import numpy as np
import pytest
from conftest import ASSETS, FAST, REAL_ASSETS, unshadowed_direct

import baker
from baker.cli import main
from baker.surface_vpls import emits

BUNDLED = sorted(p.name for p in ASSETS.glob("*.glb"))


def test_the_report_scenes_are_bundled():
    assert {"cube_lights.glb", "spot_room.glb", "doghouse.glb", "cornell_box.glb"} <= set(BUNDLED)


@pytest.mark.parametrize("asset", BUNDLED)
def test_bundled_asset_bakes_finite_and_lit_where_light_reaches(asset):
    result = baker.bake(ASSETS / asset, baker.BakeOptions(**FAST))
    assert np.all(np.isfinite(result.lightmap)) and result.lightmap.min() >= 0
    # A texel the lights cannot reach even unshadowed (facing away, outside a cone) is dark;
    # of those they can reach, the bake lights most (the rest are in shadow).
    reach = sum(unshadowed_direct(light, result.texels.position, result.texels.normal)
                for light in result.scene.lights).max(axis=1) > 0
    lit = result.direct.max(axis=1) > 0
    assert not np.any(lit & ~reach)
    assert lit.sum() > 0.25 * reach.sum()
    # Dilation leaves no uncovered texel black next to a lit chart texel.
    assert result.report["lightmap"]["texels_dilated"] == (~result.texels.covered).sum()


def test_spot_room_is_lit_directly_only_in_a_small_circle():
    result = baker.bake(ASSETS / "spot_room.glb", baker.BakeOptions(**FAST))
    lit = result.direct.max(axis=1) > 0
    assert 0 < lit.mean() < 0.05


# Real assets that carry no light get a sun from --lights; each must bake or fail cleanly.
REAL = [
    ("bevy_Cubes_pointlight/Cubes.glb", True),
    ("LightsPunctualLamp/LightsPunctualLamp.gltf", True),
    ("bevy_VolumetricFogExample/VolumetricFogExample.glb", True),
    ("khronos_SimpleInstancing/SimpleInstancing.gltf", False),
    ("khronos_CesiumMilkTruck_Draco/CesiumMilkTruck.gltf", False),
    ("khronos_NegativeScaleTest/NegativeScaleTest.gltf", False),
    ("khronos_MeshPrimitiveModes/MeshPrimitiveModes.gltf", False),
    ("khronos_TriangleWithoutIndices/TriangleWithoutIndices.gltf", False),
    ("khronos_TwoSidedPlane/TwoSidedPlane.gltf", False),
    ("khronos_BoxTextured_Embedded/BoxTextured.gltf", False),
    ("khronos_BoxWithSpaces/Box With Spaces.gltf", False),
    ("khronos_MultiUVTest/MultiUVTest.gltf", False),
    ("assimp_BadBoxes/BoxBadNormals.glb", False),
    ("kenney_city_builder/building-small-a.glb", False),
    ("quaternius_modular_scifi/Staircase.glb", False),
    ("meshopt_BoxMeshopt/BoxMeshopt.glb", False),
]


@pytest.mark.parametrize("relative, has_lights", REAL, ids=[r[0].split("/")[0] for r in REAL])
def test_real_asset_bakes(tmp_path, sun_file, relative, has_lights):
    path = REAL_ASSETS / relative
    if not path.exists():
        pytest.skip("shared real assets are not beside this checkout")
    args = [str(path), "--out", str(tmp_path / "lm.exr"), "--report", str(tmp_path / "r.json"),
            "--resolution", "256", "--light-resolution", "64"]
    if not has_lights:
        args += ["--lights", str(sun_file)]
    assert main(args) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["lightmap"]["texels_covered"] > 0
    assert report["lightmap"]["texels_unlit"] < report["lightmap"]["texels_covered"]
    # The baked asset loads back with lightmap UVs on every primitive (its own lights, in the
    # lightmap, are dropped: the sun lights the second bake).
    baked = baker.bake(tmp_path / "lm.glb", baker.BakeOptions(resolution=32, light_resolution=32),
                       lights_file=sun_file)
    assert baked.atlas.source == "TEXCOORD_1"


# Every one of this box's 24 vertices has x = +-inf: every triangle touches one, so no finite part
# is left to bake (tests/test_loading.py bakes the finite part of a box with one such vertex).
@pytest.mark.parametrize("relative", ["assimp_BadBoxes/BoxWithInfinites.glb"])
def test_real_asset_that_cannot_bake_fails_cleanly(tmp_path, sun_file, relative, capsys):
    path = REAL_ASSETS / relative
    if not path.exists():
        pytest.skip("shared real assets are not beside this checkout")
    assert main([str(path), "--out", str(tmp_path / "lm.exr"), "--lights", str(sun_file)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "lm.exr").exists()


# What each shared real asset has that baker ignores or approximates, by warning name, at the
# settings tests/conftest.py's baked_assets bakes them with (128², light images 64², the default
# sky where they carry no light, no lamp and nothing emissive (MultiUVTest's material emits), which
# adds default_sky; 256² for conftest.LARGER); every asset not named here gets none. The
# layout's warnings (atlas_mostly_unused, few_texels_per_chart) are about that small lightmap.
REAL_WARNINGS = {
    "LightsPunctualLamp/LightsPunctualLamp.gltf": ["atlas_mostly_unused", "double_sided_back_lit",
                                                   "transmission_approximated"],
    "kenney_city_builder/building-small-b.glb": ["atlas_mostly_unused"],
    "kenney_city_builder/building-small-c.glb": ["atlas_mostly_unused", "few_texels_per_chart"],
    "kenney_city_builder/building-small-d.glb": ["atlas_mostly_unused"],
    "khronos_CesiumMilkTruck_Draco/CesiumMilkTruck.gltf": ["animations_at_rest_pose", "atlas_mostly_unused",
                                                           "few_texels_per_chart"],
    "khronos_MeshPrimitiveModes/MeshPrimitiveModes.gltf": ["primitives_not_baked"],
    "khronos_MultiUVTest/MultiUVTest.gltf": ["lightmap_uvs_replaced"],
    "khronos_SimpleInstancing/SimpleInstancing.gltf": ["atlas_mostly_unused"],
    "quaternius_modular_scifi/FloorTile_Corner.glb": ["atlas_mostly_unused"],
    "quaternius_modular_scifi/Props_Crate.glb": ["atlas_mostly_unused"],
    "quaternius_modular_scifi/Staircase.glb": ["atlas_mostly_unused"],
    "quaternius_modular_scifi/Wall_1.glb": ["atlas_mostly_unused"],
}


def test_every_shared_real_asset_bakes_finite_with_its_warnings(baked_assets):
    real = [asset for asset in baked_assets if not asset.name.startswith("assets/")]
    if not real:
        pytest.skip("shared real assets are not beside this checkout")
    assert set(REAL_WARNINGS) <= {asset.name for asset in real}
    for asset in real:
        lightmap = asset.result.lightmap
        assert np.all(np.isfinite(lightmap)) and lightmap.min() >= 0 and lightmap.max() > 0, asset
        names = sorted({w["name"] for w in asset.result.report["warnings"]})
        lit = asset.result.scene.lights or emits(asset.result.scene)  # its own lamps or emissive materials
        expected = REAL_WARNINGS.get(asset.name, []) + ([] if lit else ["default_sky"])
        assert names == sorted(expected), asset
    meshopt = next(asset for asset in real if asset.name == "meshopt_BoxMeshopt/BoxMeshopt.glb")
    assert meshopt.result.scene.triangle_count == 12
