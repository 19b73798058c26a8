"""Lightmap layouts real assets need: a lightmap per mesh where their own TEXCOORD_1 says so,
and several atlas pages where the asked texel density needs more than one."""

import json

import numpy as np
import pytest

import baker
from baker.cli import main
from baker.gltf_document import read_gltf
from tools import make_assets


def _baked(tmp_path, build, *flags):
    source = build(tmp_path / f"{build.__name__}.glb")
    out = tmp_path / "out"
    out.mkdir()
    args = [str(source), "--out", str(out / "lm.exr"), "--report", str(out / "report.json"),
            "--light-resolution", "64", "--quiet", *flags]
    assert main(args) == 0
    return out, json.loads((out / "report.json").read_text())


def _reads(gltf: dict) -> dict:
    """{lightmap name: [primitive]} from the baked glTF: each baked primitive's extras, and the
    MOZ_lightmap texture its material links, which must agree."""
    by_name, textures = {}, {}
    for node in gltf["nodes"]:
        for prim in gltf["meshes"][node["mesh"]]["primitives"] if "mesh" in node else []:
            name = prim["extras"]["baker"]["lightmap"]
            link = gltf["materials"][prim["material"]]["extensions"]["MOZ_lightmap"]
            assert link["extras"]["lightmap"] == name
            textures.setdefault(name, set()).add(link["index"])
            by_name.setdefault(name, []).append(prim)
    assert all(len(t) == 1 for t in textures.values())  # one texture per lightmap ...
    assert len({next(iter(t)) for t in textures.values()}) == len(textures)  # ... each its own
    return by_name


def test_texcoord1_that_overlaps_across_meshes_gets_a_lightmap_per_mesh(tmp_path):
    out, report = _baked(tmp_path, make_assets.per_mesh_uv, "--resolution", "128")
    lightmap = report["lightmap"]
    assert lightmap["uv_source"] == "TEXCOORD_1" and lightmap["layout"] == "per-mesh"
    pages = {page["name"]: page for page in lightmap["pages"]}
    assert set(pages) == {"floor", "wall", "crate"}
    assert {name: page["primitives"] for name, page in pages.items()} == {
        "floor": ["floor/floor/0"], "wall": ["wall/wall/0"], "crate": ["crate/crate/0"]}
    # Each page keeps its mesh's own UVs, at one density: the 16 m² floor gets the largest page.
    assert pages["floor"]["width"] > pages["wall"]["width"]
    for name in pages:
        path = out / f"lm.{name}.exr"
        assert path.exists()
        image, _ = baker.export.read_exr(path)
        assert image.shape[:2] == (pages[name]["height"], pages[name]["width"]) and np.isfinite(image).all()
        assert image.max() > 0
    assert not (out / "lm.exr").exists()
    gltf = read_gltf(out / "lm.glb").gltf
    assert set(_reads(gltf)) == {"floor", "wall", "crate"}
    assert [entry["name"] for entry in gltf["extras"]["baker"]["lightmaps"]] == ["floor", "wall", "crate"]
    # The baked asset, baked again, keeps the same layout from its UVs.
    again = baker.bake(out / "lm.glb", baker.BakeOptions(resolution=64, light_resolution=32),
                       extra_lights=[{"type": "point", "intensity": 4, "translation": [0, 1.8, 1]}])
    assert again.atlas.layout == "per-mesh" and again.atlas.source == "TEXCOORD_1"


def test_shared_atlas_of_texcoord1_that_overlaps_across_meshes_is_unwrapped(tmp_path):
    _, report = _baked(tmp_path, make_assets.per_mesh_uv, "--resolution", "128", "--atlas", "shared")
    lightmap = report["lightmap"]
    assert lightmap["uv_source"] == "xatlas" and lightmap["layout"] == "shared" and len(lightmap["pages"]) == 1
    assert "overlaps itself" in lightmap["uv_source_reason"]
    assert "lightmap_uvs_replaced" in [w["name"] for w in report["warnings"]]


def test_charts_that_do_not_fit_one_page_go_on_several(tmp_path):
    out, report = _baked(tmp_path, make_assets.level_pages, "--texel-density", "16", "--max-resolution", "128")
    lightmap = report["lightmap"]
    pages = lightmap["pages"]
    assert len(pages) >= 2 and all(p["width"] <= 128 and p["height"] <= 128 for p in pages)
    assert lightmap["texels_per_unit"] == pytest.approx(16.0, rel=1e-3)  # the density asked for, not shrunk
    assert sum(p["texels_covered"] for p in pages) == lightmap["texels_covered"]
    # Every primitive is on a page, and the baked glTF carries each page as its own lightmap.
    named = {name for p in pages for name in p["primitives"]}
    assert len(named) == 4
    gltf = read_gltf(out / "lm.glb").gltf
    reads = _reads(gltf)
    assert set(reads) == {p["name"] for p in pages}
    for page in pages:
        image, _ = baker.export.read_exr(out / f"lm.{page['name']}.exr")
        assert np.isfinite(image).all() and image.max() > 0
    # Without pages the same density is refused no more: one page would need 4x the limit's texels.
    single = baker.bake(tmp_path / "level_pages.glb", baker.BakeOptions(texel_density=16, max_resolution=512,
                                                                        light_resolution=32))
    assert len(single.atlas.page_list) == 1
