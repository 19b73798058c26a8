"""Loading: node transforms, instancing, primitive modes, lights and their units."""

import dataclasses
import json
import math

import numpy as np
import pytest
from conftest import real_asset

from baker.errors import SceneError
from baker.gltf_write import ELEMENT_ARRAY_BUFFER, GlbBuilder
from baker.lights import Light, load_lights_file
from baker.scene import load_scene

TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=np.float32)


def _write(tmp_path, nodes, scene_nodes, lights=None, mode=4, positions=TRIANGLE, indices=(0, 1, 2)):
    gltf = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": scene_nodes}], "nodes": nodes}
    builder = GlbBuilder(gltf)
    prim = {"attributes": {"POSITION": builder.add_accessor(positions, with_bounds=True)}, "mode": mode}
    if indices is not None:
        prim["indices"] = builder.add_accessor(np.asarray(indices, np.uint32), target=ELEMENT_ARRAY_BUFFER)
    gltf["meshes"] = [{"primitives": [prim]}]
    gltf["extensions"] = {"KHR_lights_punctual": {"lights": lights or [{"type": "point", "intensity": 1}]}}
    if not any("extensions" in n for n in nodes):
        nodes.append({"extensions": {"KHR_lights_punctual": {"light": 0}}})
        gltf["scenes"][0]["nodes"].append(len(nodes) - 1)
    path = tmp_path / "scene.glb"
    builder.write(path)
    return path


def _quat(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return [*(axis * math.sin(angle / 2)), math.cos(angle / 2)]


def test_nested_trs_and_instancing(tmp_path):
    # parent: translate (10, 0, 0), rotate 90° about z; child: scale 2, translate (0, 0, 5).
    # The mesh is placed twice: under the child, and directly with a column-major matrix.
    matrix = np.eye(4)
    matrix[:3, 3] = [0, -3, 0]
    nodes = [
        {"translation": [10, 0, 0], "rotation": _quat([0, 0, 1], math.pi / 2), "children": [1]},
        {"translation": [0, 0, 5], "scale": [2, 2, 2], "mesh": 0},
        {"matrix": matrix.T.reshape(-1).tolist(), "mesh": 0},
    ]
    scene = load_scene(_write(tmp_path, nodes, [0, 2]))
    assert len(scene.instances) == 2  # one mesh, two placements, two instances
    nested, direct = scene.instances
    # child local: p -> 2 p + (0, 0, 5); parent: rotate (x, y) -> (-y, x), then + (10, 0, 0)
    expected = np.array([[10, 0, 5], [10, 2, 5], [8, 0, 5]], dtype=float)
    np.testing.assert_allclose(nested.positions, expected, atol=1e-12)
    np.testing.assert_allclose(direct.positions, TRIANGLE + [0, -3, 0], atol=1e-12)


def test_mirrored_instance_keeps_its_front_face(tmp_path):
    nodes = [{"scale": [-1, 1, 1], "mesh": 0}]
    scene = load_scene(_write(tmp_path, nodes, [0]))
    inst = scene.instances[0]
    assert inst.mirrored
    p = inst.positions[inst.triangles[0]]
    normal = np.cross(p[1] - p[0], p[2] - p[0])
    assert normal[2] > 0  # the file's face looks along +z; mirroring x must not turn it


def test_strips_and_fans_unroll_to_the_specified_triangles(tmp_path):
    quad = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 0.5, 0]], dtype=np.float32)
    strip = load_scene(_write(tmp_path, [{"mesh": 0}], [0], mode=5, positions=quad[:4], indices=None))
    # glTF 2.0: strip triangle i is (v_i, v_{i+1+i%2}, v_{i+2-i%2}); fan i is (v_{i+1}, v_{i+2}, v_0)
    np.testing.assert_array_equal(strip.instances[0].triangles, [[0, 1, 2], [1, 3, 2]])
    fan = load_scene(_write(tmp_path, [{"mesh": 0}], [0], mode=6, positions=quad, indices=(0, 1, 4, 3, 2)))
    np.testing.assert_array_equal(fan.instances[0].triangles, [[1, 4, 0], [4, 3, 0], [3, 2, 0]])


def test_lights_units_directions_and_cone(tmp_path):
    lights = [
        {"type": "spot", "color": [1, 0.5, 0.25], "intensity": 8, "range": 12,
         "spot": {"innerConeAngle": 0.2, "outerConeAngle": 0.5}},
        {"type": "directional", "intensity": 3},
    ]
    down = _quat([1, 0, 0], -math.pi / 2)  # turns -z onto -y
    nodes = [
        {"mesh": 0},
        {"translation": [1, 4, 2], "rotation": down, "extensions": {"KHR_lights_punctual": {"light": 0}}},
        {"children": [3], "translation": [0, 100, 0]},
        {"rotation": down, "extensions": {"KHR_lights_punctual": {"light": 1}}},
    ]
    scene = load_scene(_write(tmp_path, nodes, [0, 1, 2], lights=lights))
    spot, sun = scene.lights
    assert spot.kind == "spot" and sun.kind == "directional"
    np.testing.assert_allclose(spot.position, [1, 4, 2])
    np.testing.assert_allclose(spot.direction, [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(spot.radiant, [8, 4, 2])  # candela used as W/sr, times colour
    assert spot.range == 12 and spot.inner_cone == 0.2 and spot.outer_cone == 0.5
    np.testing.assert_allclose(sun.direction, [0, -1, 0], atol=1e-12)
    assert math.isinf(sun.range)


def test_spot_cone_and_range_window_follow_the_extension():
    from baker.kernels.falloff import INVERSE_SQUARE, PER_STERADIAN, SEED

    inner, outer = 0.2, 0.5
    spot = Light("s", "spot", np.zeros(3), np.array([0.0, 0, -1]), np.ones(3), 1.0, 10.0, inner, outer)
    mid = math.cos(0.35)
    a = (mid - math.cos(outer)) / (math.cos(inner) - math.cos(outer))
    cone = spot.falloff(np.ones(4), np.array([1.0, math.cos(inner), math.cos(outer), mid]), PER_STERADIAN)
    window = (1 - 0.1**4) ** 2  # at d = 1 of a range of 10
    np.testing.assert_allclose(cone, np.array([1.0, 1.0, 0.0, a * a]) * window, atol=1e-12)
    np.testing.assert_allclose(spot.falloff([5.0, 10.0, 12.0], 1.0, PER_STERADIAN), [(1 - 0.5**4) ** 2, 0, 0])
    np.testing.assert_allclose(spot.falloff([2.0], mid, INVERSE_SQUARE), a * a * (1 - 0.2**4) ** 2 / 4)
    np.testing.assert_allclose(spot.falloff([2.0], mid, SEED, 3.0), a * a / (1 + 2.0**3))  # no window
    point = dataclasses.replace(spot, kind="point", range=math.inf)
    np.testing.assert_allclose(point.falloff([2.0, 1e5], -1.0, INVERSE_SQUARE), [0.25, 1e-10])  # no cone


def test_lights_file_places_lights_like_nodes(tmp_path):
    path = tmp_path / "lights.json"
    path.write_text(json.dumps({"lights": [
        {"type": "spot", "intensity": 2, "translation": [0, 3, 0], "direction": [0, -1, 0],
         "spot": {"outerConeAngle": 0.4}},
        {"type": "directional", "intensity": 1, "direction": [1, -1, 0]},
    ]}))
    spot, sun = load_lights_file(path)
    np.testing.assert_allclose(spot.position, [0, 3, 0])
    np.testing.assert_allclose(spot.direction, [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(sun.direction, np.array([1, -1, 0]) / math.sqrt(2), atol=1e-12)


@pytest.mark.parametrize("bad, message", [
    ({"lights": [{"type": "area"}]}, "is not one of"),
    ({"lights": [{"type": "point", "intensity": -1}]}, "must not be negative"),
    ({"lights": [{"type": "spot", "spot": {"innerConeAngle": 0.6, "outerConeAngle": 0.5}}]}, "spot cone"),
    ({"light": []}, '"lights" list'),
])
def test_bad_lights_file_names_the_problem(tmp_path, bad, message):
    path = tmp_path / "lights.json"
    path.write_text(json.dumps(bad))
    with pytest.raises(SceneError, match=message):
        load_lights_file(path)


def test_real_assets_that_break_naive_loaders(sun_file):
    instancing = load_scene(real_asset("khronos_SimpleInstancing/SimpleInstancing.gltf"), sun_file)
    assert len(instancing.instances) == 125 and instancing.triangle_count == 1500
    modes = load_scene(real_asset("khronos_MeshPrimitiveModes/MeshPrimitiveModes.gltf"), sun_file)
    assert modes.triangle_count == 16  # triangles, strip and fan unrolled; points and lines skipped
    assert sum(modes.stats["primitives_skipped"].values()) == 4
    truck = load_scene(real_asset("khronos_CesiumMilkTruck_Draco/CesiumMilkTruck.gltf"), sun_file)
    assert truck.triangle_count == 3624  # Draco decoded, wheels instanced twice
    spaces = load_scene(real_asset("khronos_BoxWithSpaces/Box With Spaces.gltf"), sun_file)
    assert spaces.triangle_count == 12  # percent-encoded external URIs
    lamp = load_scene(real_asset("LightsPunctualLamp/LightsPunctualLamp.gltf"))
    assert len(lamp.lights) == 5 and all(light.kind == "point" for light in lamp.lights)
    # Every vertex of this box has x = +-inf, so every triangle touches one: nothing finite is left.
    with pytest.raises(SceneError, match="every one of its 12 triangles touches a vertex .* NaN or infinite"):
        load_scene(real_asset("assimp_BadBoxes/BoxWithInfinites.glb"), sun_file)
    meshopt = load_scene(real_asset("meshopt_BoxMeshopt/BoxMeshopt.glb"), sun_file)  # + KHR_mesh_quantization
    assert meshopt.triangle_count == 12
    np.testing.assert_allclose(meshopt.bounds, [[-0.5] * 3, [0.5] * 3], atol=1e-6)
    normals = meshopt.instances[0].normals
    assert normals is not None and np.allclose(np.abs(normals).max(axis=1), 1.0, atol=1e-2)


def _meshopt_pair(tmp_path):
    """The same two quads written plainly and through EXT_meshopt_compression (positions
    quantized to uint16 under KHR_mesh_quantization, indices as a TRIANGLES stream)."""
    import meshopt

    positions = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]], np.float32)
    indices = np.array([0, 1, 2, 0, 2, 3, 1, 4, 5, 1, 5, 2], np.uint32)
    plain = _write(tmp_path, [{"mesh": 0}], [0], positions=positions, indices=indices)
    quantized = np.zeros((6, 4), np.uint16)
    quantized[:, :3] = positions * 1000  # KHR_mesh_quantization: integers, scaled back by the node
    gltf = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 1]}],
            "extensionsUsed": ["EXT_meshopt_compression", "KHR_mesh_quantization", "KHR_lights_punctual"],
            "extensionsRequired": ["EXT_meshopt_compression", "KHR_mesh_quantization"],
            "nodes": [{"mesh": 0, "scale": [1e-3] * 3},
                      {"translation": [1, 0.5, 1], "extensions": {"KHR_lights_punctual": {"light": 0}}}],
            "extensions": {"KHR_lights_punctual": {"lights": [{"type": "point", "intensity": 1}]}}}
    builder = GlbBuilder(gltf)
    fallback_views = []
    for blob, count, stride, mode, target in (
            (meshopt.encode_gltf_buffer(quantized, "ATTRIBUTES"), 6, 8, "ATTRIBUTES", 34962),
            (meshopt.encode_gltf_buffer(indices, "TRIANGLES"), 12, 4, "TRIANGLES", ELEMENT_ARRAY_BUFFER)):
        view = builder.gltf["bufferViews"][builder.add_view(blob)]
        compressed = dict(view, byteStride=stride, mode=mode, count=count)
        fallback_views.append({"buffer": 1, "byteOffset": sum(v["byteLength"] for v in fallback_views),
                               "byteLength": count * stride, "target": target,
                               "extensions": {"EXT_meshopt_compression": compressed}})
    fallback_views[0]["byteStride"] = 8
    gltf["bufferViews"] += fallback_views
    gltf["buffers"] = [{}, {"byteLength": 72, "extensions": {"EXT_meshopt_compression": {"fallback": True}}}]
    gltf["accessors"] = [{"bufferView": 2, "componentType": 5123, "count": 6, "type": "VEC3",
                          "min": [0, 0, 0], "max": [2000, 1000, 0]},
                         {"bufferView": 3, "componentType": 5125, "count": 12, "type": "SCALAR"}]
    gltf["meshes"] = [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}]
    compressed = tmp_path / "meshopt.glb"
    builder.write(compressed)
    return plain, compressed


def test_meshopt_compressed_and_quantized_meshes_load_as_their_plain_originals(tmp_path):
    plain, compressed = (load_scene(path) for path in _meshopt_pair(tmp_path))
    a, b = plain.instances[0], compressed.instances[0]

    def corners(inst):  # each triangle from its smallest index on (the codec may rotate triangles)
        t = inst.triangles
        t = np.array([np.roll(row, -int(np.argmin(row))) for row in t])
        return inst.positions[t[np.lexsort(t.T[::-1])]]

    np.testing.assert_allclose(corners(a), corners(b), atol=1e-12)


def test_meshopt_asset_bakes_and_its_baked_glb_is_plain(tmp_path):
    import baker

    _, compressed = _meshopt_pair(tmp_path)
    result = baker.bake(compressed, baker.BakeOptions(resolution=32, light_resolution=32))
    assert np.all(np.isfinite(result.lightmap)) and result.lightmap.max() > 0
    baker.write_outputs(result, tmp_path / "lm.exr", out_mesh=tmp_path / "lm.glb")
    from baker.gltf_document import read_gltf

    baked = read_gltf(tmp_path / "lm.glb").gltf
    assert "EXT_meshopt_compression" not in baked.get("extensionsUsed", []) + baked.get("extensionsRequired", [])
    lamp = [{"type": "point", "intensity": 1, "translation": [1, 0.5, 1]}]  # the baked GLB dropped its light
    assert load_scene(tmp_path / "lm.glb", extra_lights=lamp).triangle_count == 4


def test_triangles_touching_a_non_finite_vertex_are_dropped_and_counted(tmp_path):
    positions = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [np.inf, 0, 0]], np.float32)
    # Two triangles of a quad, and two that touch the infinite vertex 4.
    path = _write(tmp_path, [{"mesh": 0}], [0], positions=positions, indices=(0, 1, 2, 0, 2, 3, 1, 4, 2, 4, 0, 3))
    scene = load_scene(path)
    assert scene.triangle_count == 2 and scene.stats["non_finite_triangles_skipped"] == 2
    np.testing.assert_allclose(scene.bounds, [[0, 0, 0], [1, 1, 0]])
    nan = positions.copy()
    nan[:, 0] = np.nan
    with pytest.raises(SceneError, match="nothing finite is left"):
        load_scene(_write(tmp_path, [{"mesh": 0}], [0], positions=nan, indices=(0, 1, 2, 0, 2, 3)))
    # A finite vertex that a node's scale carries past float64's range is dropped too.
    far = _write(tmp_path, [{"mesh": 0, "scale": [1e300] * 3}], [0], positions=positions * 1e10,
                 indices=(0, 1, 2))
    with pytest.raises(SceneError, match="nothing finite is left"):
        load_scene(far)


def test_textured_albedo_is_decoded_from_srgb():
    from baker.geometry import sample_srgb_texture, srgb_to_linear

    image = np.full((2, 2, 3), 188, dtype=np.uint8)  # sRGB 188/255 is linear ~0.5
    value = sample_srgb_texture(image, np.array([[0.3, 0.7]]), (10497, 10497))
    np.testing.assert_allclose(value, srgb_to_linear(188 / 255), rtol=1e-12)
    assert 0.49 < float(srgb_to_linear(188 / 255)) < 0.51


REPEAT, CLAMP, MIRROR = 10497, 33071, 33648


def _distinct_texels(height=3, width=4):
    """An (H, W, 3) image whose every texel has its own value, and those values in linear."""
    from baker.geometry import srgb_to_linear

    codes = (np.arange(height * width).reshape(height, width) * 17 + 20).astype(np.uint8)
    image = np.stack([codes, 255 - codes, np.full_like(codes, 9)], axis=2)
    return image, srgb_to_linear(image / 255.0)


def test_texture_lookup_is_v_down_and_hits_each_texel_at_its_centre():
    from baker.geometry import sample_srgb_texture

    image, linear = _distinct_texels()
    h, w = image.shape[:2]
    rows, cols = np.mgrid[0:h, 0:w]
    uv = np.stack([(cols.ravel() + 0.5) / w, (rows.ravel() + 0.5) / h], axis=1)  # uv (0, 0): top left
    got = sample_srgb_texture(image, uv, (REPEAT, REPEAT))
    np.testing.assert_allclose(got, linear.reshape(-1, 3), rtol=1e-12)


def test_texture_lookup_weights_its_four_neighbours_bilinearly_in_linear():
    from baker.geometry import sample_srgb_texture

    image, linear = _distinct_texels()
    h, w = image.shape[:2]
    # A point 30% of the way from texel (row 1, col 1)'s centre to col 2's and 80% to row 2's.
    fx, fy = 0.3, 0.8
    uv = np.array([[(1.5 + fx) / w, (1.5 + fy) / h]])
    expected = ((1 - fx) * (1 - fy) * linear[1, 1] + fx * (1 - fy) * linear[1, 2]
                + (1 - fx) * fy * linear[2, 1] + fx * fy * linear[2, 2])
    np.testing.assert_allclose(sample_srgb_texture(image, uv, (REPEAT, REPEAT))[0], expected, rtol=1e-12)


@pytest.mark.parametrize("mode, beyond_left, beyond_right", [
    (REPEAT, 3, 0),  # a texel past the left edge is the last column, past the right the first
    (CLAMP, 0, 3),  # the edge texels stretch outward
    (MIRROR, 0, 3),  # the image reflected about its edges: the edge texels again
])
def test_texture_wrap_modes_past_each_edge(mode, beyond_left, beyond_right):
    from baker.geometry import sample_srgb_texture

    image, linear = _distinct_texels()
    h, w = image.shape[:2]
    v = 1.5 / h  # the centre of row 1
    uv = np.array([[-0.5 / w, v], [(w + 0.5) / w, v], [(w + 1.5) / w, v], [-1.5 / w, v]])
    got = sample_srgb_texture(image, uv, (mode, REPEAT))
    second_right = {REPEAT: 1, CLAMP: 3, MIRROR: 2}[mode]  # two texels past the right edge
    second_left = {REPEAT: 2, CLAMP: 0, MIRROR: 1}[mode]  # two past the left
    expected = linear[1, [beyond_left, beyond_right, second_right, second_left]]
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    # And along v: the row past the bottom edge.
    below = sample_srgb_texture(image, np.array([[1.5 / w, (h + 0.5) / h]]), (REPEAT, mode))
    np.testing.assert_allclose(below[0], linear[{REPEAT: 0, CLAMP: h - 1, MIRROR: h - 1}[mode], 1], rtol=1e-12)


def test_base_color_texture_reaches_the_texels(sun_file):
    import baker

    result = baker.bake(real_asset("khronos_BoxTextured_Embedded/BoxTextured.gltf"),
                        baker.BakeOptions(resolution=128, light_resolution=64), lights_file=sun_file)
    albedo = result.texels.albedo
    # The CesiumLogo texture has dark and light regions, sRGB-decoded into [0, 1].
    assert albedo.min() >= 0 and albedo.max() <= 1
    assert albedo.std(axis=0).max() > 0.05


def _png(color, size=4):
    from io import BytesIO

    from PIL import Image

    buffer = BytesIO()
    Image.fromarray(np.full((size, size, 3), color, dtype=np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


def _two_quads(tmp_path, materials, second_material=None, textures=(), images=(), name="quads.glb"):
    """Two unit quads side by side in one mesh, as two primitives with TEXCOORD_0 (and a sun):
    the first names material 0, the second `second_material` (or none)."""
    gltf = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 1]}],
            "nodes": [{"mesh": 0}, {"rotation": [-0.7071068, 0, 0, 0.7071068],
                                    "extensions": {"KHR_lights_punctual": {"light": 0}}}],
            "materials": materials, "textures": list(textures),
            "extensions": {"KHR_lights_punctual": {"lights": [{"type": "directional", "intensity": 1}]}}}
    builder = GlbBuilder(gltf)
    gltf["images"] = [{"bufferView": builder.add_view(blob), "mimeType": mime} for blob, mime in images]
    prims = []
    for i, material in enumerate([0, second_material]):
        positions = np.array([[i, 0, 0], [i + 1, 0, 0], [i + 1, 0, -1], [i, 0, -1]], np.float32)
        prim = {"attributes": {"POSITION": builder.add_accessor(positions, with_bounds=True),
                               "TEXCOORD_0": builder.add_accessor(np.array([[0, 1], [1, 1], [1, 0], [0, 0]],
                                                                           np.float32))},
                "indices": builder.add_accessor(np.array([0, 1, 2, 0, 2, 3], np.uint32), target=ELEMENT_ARRAY_BUFFER)}
        if material is not None:
            prim["material"] = material
        prims.append(prim)
    gltf["meshes"] = [{"primitives": prims}]
    path = tmp_path / name
    builder.write(path)
    return path


def _albedo_per_primitive(path):
    import baker

    result = baker.bake(path, baker.BakeOptions(resolution=32, light_resolution=32, bounces=1))
    first = result.texels.position[:, 0] < 0.95
    second = result.texels.position[:, 0] > 1.05
    return result.texels.albedo[first], result.texels.albedo[second]


def test_a_primitive_without_a_material_is_glTFs_white_default_not_material_0(tmp_path):
    red = [{"name": "red", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.1, 0.1, 1]}}]
    first, second = _albedo_per_primitive(_two_quads(tmp_path, red))
    np.testing.assert_allclose(first, [[0.8, 0.1, 0.1]] * len(first))
    np.testing.assert_allclose(second, 1.0)
    assert len(load_scene(_two_quads(tmp_path, red)).materials) == 2  # red, and the default


@pytest.mark.parametrize("index", [-1, 1, 7, 1.0, True])
def test_a_material_index_out_of_range_is_an_error(tmp_path, index):
    red = [{"pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.1, 0.1, 1]}}]
    with pytest.raises(SceneError, match="names missing material"):
        load_scene(_two_quads(tmp_path, red, second_material=index))


def test_a_texture_extension_baker_cannot_decode_falls_back_to_the_plain_source(tmp_path):
    from io import BytesIO

    from PIL import Image

    webp = BytesIO()
    Image.fromarray(np.full((4, 4, 3), 255, dtype=np.uint8)).save(webp, format="WEBP", lossless=True)
    images = [(_png((255, 0, 0)), "image/png"), (b"\xabKTX 20\xbb\r\n\x1a\n" + bytes(64), "image/ktx2"),
              (webp.getvalue(), "image/webp")]
    textures = [{"source": 0, "extensions": {"KHR_texture_basisu": {"source": 1}}},  # KTX2: the PNG
                {"source": 0, "extensions": {"EXT_texture_webp": {"source": 2}}}]  # WebP decodes: white
    materials = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}},
                 {"pbrMetallicRoughness": {"baseColorTexture": {"index": 1}}}]
    first, second = _albedo_per_primitive(_two_quads(tmp_path, materials, 1, textures, images))
    np.testing.assert_allclose(first, [[1.0, 0.0, 0.0]] * len(first))
    np.testing.assert_allclose(second, 1.0)
    only_basisu = [{"extensions": {"KHR_texture_basisu": {"source": 1}}}, textures[1]]
    with pytest.raises(SceneError, match="KHR_texture_basisu.*no plain source"):
        load_scene(_two_quads(tmp_path, materials, 1, only_basisu, images))
