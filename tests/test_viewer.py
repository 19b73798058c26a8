"""The baked glTF as other software reads it: the Khronos glTF-Validator, three.js's GLTFLoader
with the viewer's MOZ_lightmap plugin, and the viewer's frame in headless Chromium.

These need node with tools/viewer's npm packages (`npm ci` in tools/viewer) and Chromium. A
machine without them skips; CI (CI or BAKER_REQUIRE_VIEWER set, as .ci/run does) fails instead,
so CI can never pass without running them.
"""

import copy
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import FORMS, ROOT
from test_gltf_output import MAX_RELATIVE, MAX_RELATIVE_RMSE

from baker.basecolor import tone_map_srgb8
from baker.export import read_exr
from baker.gltf_document import read_gltf
from baker.gltf_export import _copy_buffers
from baker.gltf_write import GlbBuilder
from baker.lightmap_png import relative_error

sys.path.insert(0, str(ROOT / "tools"))
import render_view  # noqa: E402
import view  # noqa: E402

VIEWER = ROOT / "tools" / "viewer"
REQUIRED = bool(os.environ.get("CI") or os.environ.get("BAKER_REQUIRE_VIEWER"))

# Warnings the validator may give a baked asset, by code, and only where the input has it too.
ALLOWED_WARNINGS = {
    # A normal texture on a primitive without TANGENT (Box With Spaces, VolumetricFogExample and
    # tests/conftest.py's level): viewers generate the tangents, and baker has none to add.
    "MESH_PRIMITIVE_GENERATED_TANGENT_SPACE",
}

# The screenshot of the baked Cornell box against tools/render_view.py's render of the same
# camera: mean absolute difference of the 8-bit sRGB images, in levels of 255. Measured 0.043 to
# 0.045 with 64² to 256² lightmaps (a few silhouette pixels the two rasterizers cover
# differently, and 8-bit rounding), 0.10-0.13 for the basecolor form (tone-mapped texels,
# filtered after); a lightmap shifted by half a texel measured 0.74, one 5% too bright 0.95, a
# flipped v 19-27, the wrong UV set 23-25, no lightmap 38.
SCREENSHOT_BOUND = 0.25
EYE, TARGET = (0.5, 0.5, 2.2), (0.5, 0.5, 0.0)


def _need(missing):
    if missing:
        if REQUIRED:
            pytest.fail(f"{missing} (CI must run the viewer tests)")
        pytest.skip(missing)


@pytest.fixture(scope="module")
def node():
    _need(None if shutil.which("node") else "node is not installed")
    _need(view.viewer_missing())
    _need(None if (VIEWER / "node_modules" / "gltf-validator").is_dir()
          else f"gltf-validator is missing: run `npm ci` in {VIEWER}")
    return shutil.which("node")


@pytest.fixture(scope="module")
def chromium(node):
    _need(None if view.chromium_path() else "Chromium is not installed (apt-get install chromium)")


def _outputs(baked_assets, structured_asset):
    """(asset, form, path) of every baked file."""
    return [(asset, form, asset.meshes[form]) for asset in [*baked_assets, structured_asset] for form in FORMS]


def _node_lines(node, script, *args) -> list[dict]:
    proc = subprocess.run([node, script, *map(str, args)], cwd=VIEWER, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return [json.loads(line) for line in proc.stdout.splitlines()]


def test_validator_finds_no_error_in_either_form(node, baked_assets, structured_asset):
    outputs = _outputs(baked_assets, structured_asset)
    sources = sorted({asset.source for asset, _, _ in outputs})
    reports = _node_lines(node, "validate.mjs", *[path for _, _, path in outputs], *sources)
    by_file = {report["file"]: report for report in reports}
    for asset, form, path in outputs:
        report = by_file[str(path)]
        assert report["errors"] == 0, (asset, form, [m for m in report["messages"] if m["severity"] == "error"])
        source_codes = {m["code"] for m in by_file[str(asset.source)]["messages"]}
        for message in report["messages"]:
            if message["severity"] == "warning":
                assert message["code"] in ALLOWED_WARNINGS and message["code"] in source_codes, (asset, form, message)
        # Lean: nothing unused but what the validator cannot see used (MOZ_lightmap's texture,
        # texture coordinates no core material reads).
        materials = read_gltf(path).gltf.get("materials", [])
        lightmap_textures = {f"/textures/{m['extensions']['MOZ_lightmap']['index']}"
                             for m in materials if "MOZ_lightmap" in m.get("extensions", {})}
        for message in report["messages"]:
            if message["code"] == "UNUSED_OBJECT":
                pointer = message["pointer"]
                assert pointer in lightmap_textures or "/attributes/TEXCOORD_" in pointer, (asset, form, pointer)


def test_gltfloader_puts_the_lightmap_on_uv1_of_every_baked_mesh(chromium, baked_assets, structured_asset):
    outputs = _outputs(baked_assets, structured_asset)
    loaded = view.check([path for _, _, path in outputs])
    assert len(loaded) == len(outputs)
    for (asset, form, _), result in zip(outputs, loaded):
        assert "error" not in result, (asset, form, result.get("error"))
        baked_count = asset.reports[form]["outputs"]["mesh_light"]["primitives_baked"]
        if form == "lightmap":
            baked = [mesh for mesh in result["meshes"] if mesh["lightmapped"]]
            assert len(baked) == baked_count > 0, (asset, len(baked), baked_count)
            for mesh in baked:
                assert mesh["lightMap"] is not None and mesh["lightMap"]["channel"] == 1, (asset, mesh)
                assert "uv1" in mesh["uvSets"] and mesh["lightMap"]["encoding"] == "RGBE8", (asset, mesh)
                assert mesh["lightMap"]["type"] == 1016  # THREE.HalfFloatType: decoded, filterable
        else:
            baked = [mesh for mesh in result["meshes"] if mesh["basecolor"]]
            assert len(baked) == baked_count > 0, (asset, len(baked), baked_count)
            for mesh in baked:
                assert mesh["materialType"] == "MeshBasicMaterial" and mesh["map"]["channel"] == 1, (asset, mesh)
                assert "uv1" in mesh["uvSets"] and mesh["lightMap"] is None, (asset, mesh)
        assert result["extras"]["form"] == form
    structured = [result for (asset, _, _), result in zip(outputs, loaded) if asset is structured_asset]
    assert [result["animations"] for result in structured] == [2, 2]


def test_the_viewers_decode_reproduces_the_exr(node, baked_assets, tmp_path):
    """The viewer's own code (lightmap.js, half floats included) against the EXR."""
    pairs = [(asset, tmp_path / f"{i}.f32") for i, asset in enumerate(baked_assets)]
    infos = _node_lines(node, "decode-lightmap.mjs",
                        *[x for asset, out in pairs for x in (asset.meshes["lightmap"], out)])
    for (asset, out), info in zip(pairs, infos):
        exr, _ = read_exr(asset.exr)
        assert (info["height"], info["width"]) == exr.shape[:2] and info["encoding"] == "RGBE8"
        decoded = np.fromfile(out, dtype=np.float32).reshape(exr.shape)
        error = relative_error(decoded, exr, asset.result.texels.covered)
        assert error["relative_rmse"] <= MAX_RELATIVE_RMSE and error["max_relative"] < MAX_RELATIVE, (asset, error)


def _rewritten(source, target, edit):
    """`source` written again to `target` after edit(doc, gltf, builder) changed it."""
    doc = read_gltf(source)
    gltf = copy.deepcopy(doc.gltf)
    builder = GlbBuilder(gltf)
    _copy_buffers(doc, gltf, builder)
    edit(doc, gltf, builder)
    builder.write(target)
    return target


def _flip_v(doc, gltf, builder):
    for mesh in gltf["meshes"]:
        for prim in mesh["primitives"]:
            uv = doc.accessor(prim["attributes"]["TEXCOORD_1"]).copy()
            uv[:, 1] = 1.0 - uv[:, 1]
            prim["attributes"]["TEXCOORD_1"] = builder.add_accessor(uv.astype(np.float32))


def _wrong_uv_set(doc, gltf, builder):
    """The lightmap read through TEXCOORD_0, made a planar projection unlike the lightmap's UVs."""
    for mesh in gltf["meshes"]:
        for prim in mesh["primitives"]:
            xy = doc.accessor(prim["attributes"]["POSITION"])[:, :2]
            uv = (xy - xy.min(0)) / max(float(np.ptp(xy)), 1e-9)
            prim["attributes"]["TEXCOORD_0"] = builder.add_accessor(uv.astype(np.float32))
    for material in gltf["materials"]:
        material["extensions"]["MOZ_lightmap"]["texCoord"] = 0


def _no_lightmap(doc, gltf, builder):
    for material in gltf["materials"]:
        material.pop("extensions")
    gltf.pop("extensionsUsed")


def _half_texel(doc, gltf, builder):
    link = doc.gltf["materials"][0]["extensions"]["MOZ_lightmap"]
    png = doc.image_bytes(doc.gltf["textures"][link["index"]]["source"])
    width = int.from_bytes(png[16:20], "big")  # the IHDR chunk's width
    for mesh in gltf["meshes"]:
        for prim in mesh["primitives"]:
            uv = doc.accessor(prim["attributes"]["TEXCOORD_1"]).copy()
            uv[:, 0] += 0.5 / width
            prim["attributes"]["TEXCOORD_1"] = builder.add_accessor(uv.astype(np.float32))


def _brighter(doc, gltf, builder):
    for material in gltf["materials"]:
        material["extensions"]["MOZ_lightmap"]["intensity"] = 1.05


PERTURBATIONS = {"flipped v": _flip_v, "wrong UV set": _wrong_uv_set, "no lightmap": _no_lightmap,
                 "half a texel off": _half_texel, "5% brighter": _brighter}


def test_screenshot_matches_render_view_and_a_broken_file_does_not(chromium, baked_assets, tmp_path):
    from PIL import Image

    cornell = next(asset for asset in baked_assets if asset.name == "assets/cornell_box.glb")
    glb = cornell.meshes["lightmap"]
    exposure = read_gltf(glb).gltf["extras"]["baker"]["exposure"]
    radiance, _ = render_view.render(glb, cornell.exr, EYE, TARGET, size=512, fov_degrees=60.0)
    reference = tone_map_srgb8(radiance, exposure).astype(np.float64)

    def difference(path):
        shot = view.screenshot(path, tmp_path / f"{path.stem}.png", EYE, TARGET, size=512, fov=60.0,
                               exposure=exposure)
        return float(np.abs(np.asarray(Image.open(shot).convert("RGB"), dtype=np.float64) - reference).mean())

    assert difference(glb) < SCREENSHOT_BOUND
    # The basecolor form, unlit, shows the same picture at the same exposure.
    assert difference(cornell.meshes["basecolor"]) < SCREENSHOT_BOUND
    for name, edit in PERTURBATIONS.items():
        broken = _rewritten(glb, tmp_path / f"{name.replace(' ', '_').replace('%', '')}.glb", edit)
        assert difference(broken) > SCREENSHOT_BOUND, name


def test_view_serves_the_viewer_and_prints_its_address(node, baked_assets):
    """`python tools/view.py baked.glb` prints a localhost address that serves the page and the asset."""
    import urllib.request

    glb = baked_assets[0].meshes["lightmap"]
    proc = subprocess.Popen([sys.executable, str(ROOT / "tools" / "view.py"), str(glb)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        address = proc.stdout.readline().strip()
        assert address.startswith("http://127.0.0.1:") and "model=" in address, address
        page = urllib.request.urlopen(address, timeout=10).read().decode()
        assert "main.js" in page and "importmap" in page
        model = address.split("model=")[1].split("&")[0]
        base = address.split("index.html")[0]
        served = urllib.request.urlopen(base + urllib.request.unquote(model), timeout=10).read()
        assert served == glb.read_bytes()
        assert urllib.request.urlopen(base + "node_modules/three/build/three.module.js", timeout=10).status == 200
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_baked_pages_and_per_mesh_lightmaps_pass_the_validator(node, tmp_path):
    from baker.cli import main
    from tools import make_assets

    glbs = []
    for build, flags in ((make_assets.per_mesh_uv, ["--resolution", "128"]),
                         (make_assets.level_pages, ["--texel-density", "16", "--max-resolution", "128"])):
        source = build(tmp_path / f"{build.__name__}.glb")
        for form in FORMS:
            glb = tmp_path / f"{build.__name__}.{form}.glb"
            assert main([str(source), "--out", str(tmp_path / f"{build.__name__}.{form}.exr"), "--out-mesh", str(glb),
                         "--light-resolution", "32", "--bake-into", form, "--quiet", *flags]) == 0
            glbs.append(glb)
    run = subprocess.run([node, str(VIEWER / "validate.mjs"), *map(str, glbs)], capture_output=True, text=True,
                         check=True)
    results = [json.loads(line) for line in run.stdout.strip().splitlines()]
    assert len(results) == 4 and all(r["errors"] == 0 and r["warnings"] == 0 for r in results), results
