"""The baked glTF: the lightmap inside it, the basecolor form, its lights, and what it keeps.

These read the files in Python; tests/test_viewer.py holds them against the Khronos validator,
three.js's GLTFLoader and a browser.
"""

import json

import numpy as np
import pytest
from conftest import ASSETS, FAST

import baker
from baker.basecolor import outgoing_radiance, tone_map_srgb8
from baker.cli import main
from baker.export import read_exr
from baker.gltf_document import read_gltf
from baker.lightmap_png import decode_rgbe, encode_rgbe, relative_error
from baker.options import OutputOptions

# The embedded lightmap's decoded error against the EXR over the lit texels: the figure the
# README states (measured 0.06-0.25% relative RMSE over the 45 assets baked, no texel 0.6% off).
MAX_RELATIVE_RMSE = 0.005
MAX_RELATIVE = 0.01


def _baked_primitives(gltf: dict):
    """(mesh index, primitive) of every triangle primitive a node places."""
    for mesh in sorted({n["mesh"] for n in gltf.get("nodes", []) if "mesh" in n}):
        for prim in gltf["meshes"][mesh]["primitives"]:
            if prim.get("mode", 4) == 4:
                yield mesh, prim


def _image_of(doc, texture: int) -> np.ndarray:
    """The pixels of texture `texture`'s image, as stored (H, W, channels) uint8."""
    from io import BytesIO

    from PIL import Image

    return np.asarray(Image.open(BytesIO(doc.image_bytes(doc.gltf["textures"][texture]["source"]))))


def test_rgbe_keeps_the_relative_precision_over_any_range():
    rng = np.random.default_rng(3)
    image = np.exp(rng.uniform(-40, 40, (64, 64, 3)))  # 1e-17 .. 1e17
    image[0, 0] = 0.0
    decoded = decode_rgbe(encode_rgbe(image))
    largest = image.max(axis=2)
    assert np.all(np.abs(decoded - image).max(axis=2) <= largest / 256 * (1 + 1e-12))  # half a step of 128
    assert np.all(decoded[0, 0] == 0)
    # A mantissa that rounds up to 256 moves to the next exponent instead of overflowing.
    edge = np.full((1, 1, 3), 255.9 / 256)
    assert encode_rgbe(edge)[0, 0].tolist() == [128, 128, 128, 129]


def test_rgbe_encodes_and_measures_a_tall_lightmap_band_by_band_as_a_whole():
    # Taller than the 256-row bands encode_rgbe and relative_error work in: the same bytes as
    # encoding each row alone, and the same error as measured on the whole decoded image.
    rng = np.random.default_rng(5)
    image = np.exp(rng.uniform(-20, 20, (600, 9, 3)))
    encoded = encode_rgbe(image)
    np.testing.assert_array_equal(encoded, np.concatenate([encode_rgbe(image[r:r + 1]) for r in range(600)]))
    covered = rng.random((600, 9)) < 0.7
    whole = relative_error(decode_rgbe(encoded), image, covered)
    banded = relative_error(encoded, image, covered, decode=decode_rgbe)
    assert banded["texels_compared"] == whole["texels_compared"] > 0
    assert banded["max_relative"] == whole["max_relative"] > 0
    assert banded["share_above_1pct"] == whole["share_above_1pct"]
    np.testing.assert_allclose(banded["relative_rmse"], whole["relative_rmse"], rtol=1e-12)


def test_every_baked_material_reads_the_embedded_lightmap_on_texcoord_1(baked_assets):
    for asset in baked_assets:
        doc = read_gltf(asset.meshes["lightmap"])
        gltf = doc.gltf
        assert "MOZ_lightmap" in gltf["extensionsUsed"], asset
        assert "MOZ_lightmap" not in gltf.get("extensionsRequired", []), asset
        prims = list(_baked_primitives(gltf))
        assert len(prims) == asset.reports["lightmap"]["outputs"]["mesh_light"]["primitives_baked"], asset
        textures = set()
        for _, prim in prims:
            assert {"TEXCOORD_0", "TEXCOORD_1"} <= set(prim["attributes"]), asset
            link = gltf["materials"][prim["material"]]["extensions"]["MOZ_lightmap"]
            assert link["texCoord"] == 1 and link["intensity"] == 1.0 and link["extras"]["encoding"] == "RGBE8"
            textures.add(link["index"])
        assert len(textures) == 1, asset  # one lightmap, embedded
        image = gltf["images"][gltf["textures"][textures.pop()]["source"]]
        assert image["mimeType"] == "image/png" and "bufferView" in image and "uri" not in image
        extras = gltf["extras"]["baker"]
        assert extras["encoding"] == "RGBE8" and "2^(A - 136)" in extras["decode"] and extras["content"] == "all"
        assert "buffers" not in gltf or len(gltf["buffers"]) == 1 and "uri" not in gltf["buffers"][0]


def test_the_embedded_lightmap_decodes_to_the_exr(baked_assets):
    """Decoding the PNG by the formula in extras reproduces the EXR within the stated figure."""
    worst = 0.0
    for asset in baked_assets:
        doc = read_gltf(asset.meshes["lightmap"])
        link = next(m["extensions"]["MOZ_lightmap"] for m in doc.gltf["materials"]
                    if "MOZ_lightmap" in m.get("extensions", {}))
        decoded = decode_rgbe(_image_of(doc, link["index"])) * link["intensity"]
        exr, _ = read_exr(asset.exr)
        error = relative_error(decoded, exr, asset.result.texels.covered)
        assert error["texels_compared"] > 0, asset
        assert error["relative_rmse"] <= MAX_RELATIVE_RMSE and error["max_relative"] < MAX_RELATIVE, (asset, error)
        # The report's figure is this one (measured before the EXR's half floats were read back).
        assert error == pytest.approx(asset.reports["lightmap"]["outputs"]["mesh_light"]["encoding_error"], rel=1e-3)
        worst = max(worst, error["relative_rmse"])
    assert worst > 0  # the figure is a measurement, not an identity


def test_basecolor_form_is_unlit_albedo_times_irradiance_on_texcoord_1(baked_assets):
    assert any("emitters" in asset.result.report["bounces"] for asset in baked_assets)  # one emits
    for asset in baked_assets:
        doc = read_gltf(asset.meshes["basecolor"])
        gltf = doc.gltf
        assert "KHR_materials_unlit" in gltf["extensionsUsed"] and "MOZ_lightmap" not in gltf["extensionsUsed"]
        assert "KHR_materials_unlit" not in gltf.get("extensionsRequired", [])
        textures = set()
        for _, prim in _baked_primitives(gltf):
            material = gltf["materials"][prim["material"]]
            assert "KHR_materials_unlit" in material["extensions"], asset
            info = material["pbrMetallicRoughness"]["baseColorTexture"]
            assert info["texCoord"] == 1 and material["pbrMetallicRoughness"]["baseColorFactor"][:3] == [1, 1, 1]
            textures.add(info["index"])
        assert len(textures) == 1, asset
        baked = _image_of(doc, textures.pop())
        exposure = gltf["extras"]["baker"]["exposure"]
        texels = asset.result.texels
        rows, cols = texels.texel_index.T
        radiance = outgoing_radiance(texels.albedo, asset.result.lightmap[rows, cols])
        if "emitters" in asset.result.report["bounces"]:  # an emitting surface shows its own radiance too
            radiance = radiance + texels.emission
        expected = tone_map_srgb8(radiance, exposure)
        assert baked.shape[:2] == texels.covered.shape
        assert np.abs(baked[rows, cols, :3].astype(int) - expected).max() <= 1, asset  # 1: rounding


def test_materials_that_share_a_texture_get_their_own_light(structured_asset):
    """brick and paint share one checker texture; in the basecolor form each of their texels
    holds its own albedo x E / pi, and the shared input texture is gone."""
    doc = read_gltf(structured_asset.meshes["basecolor"])
    texels, lightmap = structured_asset.result.texels, structured_asset.result.lightmap
    names = [structured_asset.result.scene.materials[i].name for i in
             np.array([inst.material for inst in structured_asset.result.scene.instances])[texels.instance]]
    rows, cols = texels.texel_index.T
    baked = _image_of(doc, doc.gltf["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["index"])
    exposure = doc.gltf["extras"]["baker"]["exposure"]
    expected = tone_map_srgb8(outgoing_radiance(texels.albedo, lightmap[rows, cols]), exposure)
    for name in ("brick", "paint"):
        mine = np.array(names) == name
        assert mine.sum() > 100
        assert np.abs(baked[rows[mine], cols[mine], :3].astype(int) - expected[mine]).max() <= 1
    assert len(doc.gltf["images"]) == 1  # the checker and the normal map: nothing reads them now


def test_structure_names_instances_and_animations_are_kept(structured_asset):
    source = read_gltf(structured_asset.source).gltf
    for form, path in structured_asset.meshes.items():
        doc = read_gltf(path)
        gltf = doc.gltf
        assert [n["name"] for n in gltf["nodes"]] == [n["name"] for n in source["nodes"]], form
        assert [n.get("children") for n in gltf["nodes"]] == [n.get("children") for n in source["nodes"]]
        assert [gltf["meshes"][n["mesh"]]["name"] if "mesh" in n else None for n in gltf["nodes"]] == \
            [source["meshes"][n["mesh"]]["name"] if "mesh" in n else None for n in source["nodes"]]
        assert [m["name"] for m in gltf["materials"]] == [m["name"] for m in source["materials"]]
        assert gltf["scenes"] == source["scenes"]
        # The crate is placed three times: three meshes with lightmap UVs of their own, one geometry.
        crates = [gltf["meshes"][gltf["nodes"][i]["mesh"]] for i in (3, 4, 5)]
        for p in range(2):
            assert len({c["primitives"][p]["attributes"]["POSITION"] for c in crates}) == 1
            assert len({c["primitives"][p]["indices"] for c in crates}) == 1
            assert len({c["primitives"][p]["attributes"]["TEXCOORD_1"] for c in crates}) == 3
        assert len(gltf["meshes"]) == 5  # ground, 3 crates, pillar: nothing left over
        assert [a["name"] for a in gltf["animations"]] == ["spin", "bob"]
        for new, old in zip(gltf["animations"], source["animations"]):
            assert new["channels"] == old["channels"]
            for sampler_new, sampler_old in zip(new["samplers"], old["samplers"]):
                assert sampler_new["interpolation"] == sampler_old["interpolation"]
                for key in ("input", "output"):
                    np.testing.assert_array_equal(doc.accessor(sampler_new[key]),
                                                  read_gltf(structured_asset.source).accessor(sampler_old[key]))
        textures = {"lightmap": 3, "basecolor": 1}[form]  # checker, bumps and the lightmap; or the baked one
        assert len(gltf["textures"]) == textures and len(gltf["images"]) == textures


def test_lights_in_the_lightmap_are_dropped_unless_kept(tmp_path):
    result = baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(**FAST))
    report = baker.write_outputs(result, tmp_path / "lm.exr", out_mesh=tmp_path / "lm.glb")
    gltf = read_gltf(tmp_path / "lm.glb").gltf
    assert "KHR_lights_punctual" not in gltf.get("extensions", {})
    assert "KHR_lights_punctual" not in gltf["extensionsUsed"]
    assert "ceiling_lamp" in [n.get("name") for n in gltf["nodes"]]  # the node stays, empty
    assert gltf["extras"]["baker"]["lights_dropped"] == ["ceiling_lamp"]
    assert report["outputs"]["mesh_light"]["lights_dropped"] == ["ceiling_lamp"]
    baker.write_outputs(result, tmp_path / "kept.exr", out_mesh=tmp_path / "kept.glb",
                        output=OutputOptions(keep_lights=True))
    kept = read_gltf(tmp_path / "kept.glb").gltf
    assert [light["name"] for light in kept["extensions"]["KHR_lights_punctual"]["lights"]] == ["ceiling_lamp"]
    assert kept["extras"]["baker"]["lights_dropped"] == [] and "KHR_lights_punctual" in kept["extensionsUsed"]


def test_indirect_content_is_the_second_bounce_and_keeps_every_light(tmp_path, sun_file):
    asset = ASSETS / "cube_lights.glb"
    result = baker.bake(asset, baker.BakeOptions(**FAST, lightmap_content="indirect"), lights_file=sun_file)
    report = baker.write_outputs(result, tmp_path / "lm.exr", out_mesh=tmp_path / "lm.glb",
                                 output=baker.OutputOptions(float=True))
    pixels, header = read_exr(tmp_path / "lm.exr")
    rows, cols = result.texels.texel_index.T
    np.testing.assert_allclose(pixels[rows, cols], result.indirect, rtol=1e-6, atol=1e-30)
    assert "indirect" in header["baker:content"] and "indirect" in report["lightmap"]["content"]
    gltf = read_gltf(tmp_path / "lm.glb").gltf
    names = [light["name"] for light in gltf["extensions"]["KHR_lights_punctual"]["lights"]]
    assert names == [f"lamp{i}" for i in range(6)] + ["sun[0]"]  # the asset's and the --lights file's
    assert gltf["extras"]["baker"]["content"] == "indirect" and gltf["extras"]["baker"]["lights_dropped"] == []
    # All: direct + indirect, and the lights file's sun is not added (it is in the lightmap).
    everything = baker.bake(asset, baker.BakeOptions(**FAST), lights_file=sun_file)
    baker.write_outputs(everything, tmp_path / "all.exr", out_mesh=tmp_path / "all.glb",
                        output=baker.OutputOptions(float=True))
    pixels, header = read_exr(tmp_path / "all.exr")
    np.testing.assert_allclose(pixels[rows, cols], everything.direct + everything.indirect, rtol=1e-6)
    assert "direct + indirect" in header["baker:content"]
    assert read_gltf(tmp_path / "all.glb").gltf["extras"]["baker"]["lights_dropped"] == \
        [f"lamp{i}" for i in range(6)] + ["sun[0]"]


def test_output_options_from_the_command_line(tmp_path, capsys):
    asset = str(ASSETS / "cornell_box.glb")
    small = ["--resolution", "32", "--light-resolution", "32"]
    assert main([asset, "--out", str(tmp_path / "b.exr"), *small, "--bake-into", "basecolor", "--exposure", "2",
                 "--report", str(tmp_path / "r.json")]) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["outputs"]["mesh_light"]["form"] == "basecolor" and report["outputs"]["mesh_light"]["exposure"] == 2
    capsys.readouterr()  # that bake's warnings (its 32² atlas is small for its charts)
    for flags, message in ((["--bake-into", "basecolor", "--lightmap-content", "indirect"],
                            "needs --lightmap-content all"),
                           (["--lightmap-content", "indirect", "--bounces", "1"], "needs --bounces 2"),
                           (["--exposure", "0"], "--exposure must be a positive number"),
                           (["--bake-into", "vertex"], "invalid choice")):
        target = tmp_path / "bad.exr"
        assert main([asset, "--out", str(target), *small, *flags]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (flags, err)
        assert not target.exists()


def test_the_output_is_about_the_input_plus_uvs_and_lightmap(baked_assets):
    """No input mesh, accessor or image is carried along unused: the baked file is the input,
    its vertices split at the new charts' seams (xatlas: about 10% more), the lightmap UVs and
    the PNG, and for each placement of a primitive the JSON of its own mesh and UV accessor
    (a GPU instance also of its node: about 400 bytes in all). Draco-compressed input is
    written uncompressed (the split invalidates its stream)."""
    for asset in baked_assets:
        if "Draco" in asset.name:
            continue
        doc = read_gltf(asset.source)
        given = len(json.dumps(doc.gltf)) + sum(map(len, doc.buffers)) + sum(
            len(doc.image_bytes(i)) for i, image in enumerate(doc.get("images")) if "uri" in image)
        out = read_gltf(asset.meshes["lightmap"])
        views = out.gltf["bufferViews"]
        uv1 = {prim["attributes"]["TEXCOORD_1"] for _, prim in _baked_primitives(out.gltf)}
        uv_bytes = sum(views[out.gltf["accessors"][a]["bufferView"]]["byteLength"] for a in uv1)
        png = views[out.gltf["images"][-1]["bufferView"]]["byteLength"]
        size = asset.meshes["lightmap"].stat().st_size
        placements = len(list(_baked_primitives(out.gltf)))
        assert size - png - uv_bytes <= 1.5 * given + 16 * 1024 + 512 * placements, (asset, size, given, png, uv_bytes)
