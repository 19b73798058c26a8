"""The `bake` command as a user runs it: bad input ends in one line and exit 2, nothing written."""

import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import ASSETS, real_asset

from baker.cli import main
from baker.export import read_exr
from baker.gltf_write import ELEMENT_ARRAY_BUFFER, GlbBuilder
from baker.scene import load_scene
from baker.scene_builder import part, point_light, quad, scene_gltf, write_scene

BAKE = [shutil.which("bake")] if shutil.which("bake") else [sys.executable, "-m", "baker"]
SMALL = ["--resolution", "64", "--light-resolution", "64"]


def run_bake(*args, cwd=None):
    return subprocess.run([*BAKE, *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=600)


def _glb_with(tmp_path, name, positions, indices=(0, 1, 2), mode=4, lights=True):
    gltf = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}]}
    builder = GlbBuilder(gltf)
    prim = {"attributes": {"POSITION": builder.add_accessor(np.asarray(positions, np.float32))},
            "indices": builder.add_accessor(np.asarray(indices, np.uint32), target=ELEMENT_ARRAY_BUFFER),
            "mode": mode}
    gltf["meshes"] = [{"primitives": [prim]}]
    if lights:
        gltf["extensions"] = {"KHR_lights_punctual": {"lights": [{"type": "point", "intensity": 1}]}}
        gltf["nodes"].append({"translation": [0, 0, 1], "extensions": {"KHR_lights_punctual": {"light": 0}}})
        gltf["scenes"][0]["nodes"].append(1)
    path = tmp_path / name
    builder.write(path)
    return path


def _sun(tmp_path):
    path = tmp_path / "sun.json"
    path.write_text(json.dumps({"lights": [{"type": "directional", "direction": [0, -1, 0]}]}))
    return path


def _bad_inputs(tmp_path):
    """(name, asset path, extra args, expected fragment of the message)."""
    good = ASSETS / "cornell_box.glb"
    text = tmp_path / "notes.glb"
    text.write_text("these are not the triangles you are looking for")
    truncated = tmp_path / "truncated.glb"
    truncated.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    missing_buffer = tmp_path / "missing_buffer.gltf"
    missing_buffer.write_text(json.dumps({
        "asset": {"version": "2.0"}, "buffers": [{"uri": "gone.bin", "byteLength": 36}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}], "nodes": [{"mesh": 0}]}))
    nan = _glb_with(tmp_path, "nan.glb", [[0, 0, 0], [1, math.nan, 0], [0, 1, 0]])
    lines_only = _glb_with(tmp_path, "lines.glb", [[0, 0, 0], [1, 0, 0], [0, 1, 0]], indices=(0, 1, 1, 2), mode=1)
    no_light = _glb_with(tmp_path, "dark.glb", [[0, 0, 0], [1, 0, 0], [0, 1, 0]], lights=False)
    return [
        ("missing file", tmp_path / "nowhere.glb", [], "no such file"),
        ("not glTF", text, [], "not a glTF file"),
        ("truncated glb", truncated, [], "truncated"),
        ("missing buffer", missing_buffer, [], "gone.bin"),
        ("NaN positions", nan, [], "NaN or infinite: nothing finite is left"),
        ("no triangles", lines_only, [], "no triangles"),
        ("no light", no_light, ["--no-default-sky"], "no light"),
        ("missing sky image", good, ["--sky", tmp_path / "nowhere.hdr"], "no such file"),
        ("sky not an image", good, ["--sky", "cloudy"], "--sky must be uniform, gradient or an .hdr / .exr image"),
        ("odd sky views", good, ["--sky", "uniform", "--sky-views", "63"], "--sky-views must be an even integer"),
        ("negative sky", good, ["--sky", "uniform", "--sky-radiance", "1", "-1", "1"], "--sky-radiance must be three"),
        ("resolution 0", good, ["--resolution", "0"], "--resolution must be at least 1"),
        ("negative padding", good, ["--padding", "-1"], "--padding must be 0 or more"),
        ("bad number", good, ["--resolution", "many"], "invalid int value"),
        ("negative leaf", good, ["--leaf-pixels", "-2"], "--leaf-pixels must be an integer from 0"),
        ("huge tiles", good, ["--tile-texels", "100000"], "--tile-texels must be an integer from 0"),
        ("bad lights file", good, ["--lights", tmp_path / "nolights.json"], "no such file"),
        ("out not exr", good, ["--out-mesh", tmp_path / "x.obj"], "--out-mesh must name a .glb"),
    ]


def test_bad_inputs_end_in_one_line_and_exit_2(tmp_path):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    for name, asset, extra, fragment in _bad_inputs(tmp_path):
        proc = run_bake(asset, "--out", out_dir / "lightmap.exr", "--report", out_dir / "r.json", *SMALL, *extra)
        assert proc.returncode == 2, (name, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("bake: error:"), (name, proc.stderr)
        assert fragment in lines[0], (name, lines[0])
        assert "Traceback" not in proc.stderr and proc.stdout == ""
        assert list(out_dir.iterdir()) == [], (name, list(out_dir.iterdir()))


def test_missing_arguments_are_one_line_too(tmp_path):
    proc = run_bake(ASSETS / "cornell_box.glb")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "--out" in proc.stderr


def test_a_bake_writes_lightmap_mesh_and_report(tmp_path):
    proc = run_bake(ASSETS / "cornell_box.glb", "--out", tmp_path / "lm.exr", "--report", tmp_path / "r.json",
                    "--preview", tmp_path / "lm.png", *SMALL)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "" and proc.stdout == ""  # not a terminal: no progress
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lm.exr", "lm.glb", "lm.png", "r.json"]
    pixels, header = read_exr(tmp_path / "lm.exr")
    assert pixels.shape == (64, 64, 3) and header["format"] == "half"
    assert header["baker:quantity"] == "irradiance E" and "W/m^2" in header["baker:units"]
    assert np.all(np.isfinite(pixels)) and pixels.min() >= 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert set(report["timings_s"]) >= {"load", "unwrap", "texel_gbuffer", "light_gbuffers", "direct", "write"}
    assert report["scene"]["triangles"] == 34 and report["lightmap"]["texels_covered"] > 0
    assert report["lights"][0]["vpls"] > 0 and report["options"]["resolution"] == 64
    # The baked mesh carries the lightmap's TEXCOORD_1, names the lightmap and, its light
    # being in the lightmap, no longer the lamp.
    baked = load_scene(tmp_path / "lm.glb", lights_file=_sun(tmp_path))
    assert all(inst.uv1 is not None for inst in baked.instances)
    extras = baked.document.gltf["extras"]["baker"]
    assert extras["lightmap"] == "lm.exr" and extras["lights_dropped"] == ["ceiling_lamp"]
    assert baked.triangle_count == 34 and [light.name for light in baked.lights] == ["sun[0]"]


def test_exr_rows_are_the_texel_rows_of_the_gltf_uv_convention(tmp_path):
    """EXR pixel (row, col) holds the texel whose centre is uv ((col + .5) / W, (row + .5) / H)."""
    import baker

    path = write_scene(tmp_path / "plane.glb", [part("ground", quad((-4, 0, 4), (8, 0, 0), (0, 0, -8)))],
                       [point_light((1, 1, -1), intensity=2.0)])
    result = baker.bake(path, baker.BakeOptions(resolution=64, light_resolution=64))
    baker.write_outputs(result, tmp_path / "lm.exr", output=baker.OutputOptions(float=True))
    pixels, _ = read_exr(tmp_path / "lm.exr")
    rows, cols = result.texels.texel_index.T
    d = np.linalg.norm(result.texels.position - [1, 1, -1], axis=1)
    np.testing.assert_allclose(pixels[rows, cols, 0], 2.0 / d**3, rtol=1e-6)


def test_baked_mesh_reproduces_the_atlas(tmp_path):
    """Re-baking the baked GLB (which keeps its TEXCOORD_1, and here its light) gives the same lightmap."""
    assert main([str(ASSETS / "cornell_box.glb"), "--out", str(tmp_path / "a.exr"), *SMALL, "--float",
                 "--keep-lights"]) == 0
    assert main([str(tmp_path / "a.glb"), "--out", str(tmp_path / "b.exr"), "--no-mesh", *SMALL, "--float"]) == 0
    a, _ = read_exr(tmp_path / "a.exr")
    b, _ = read_exr(tmp_path / "b.exr")
    np.testing.assert_allclose(b, a, rtol=1e-5, atol=1e-6 * a.max())


def test_degenerate_triangles_are_skipped_and_counted(tmp_path):
    parts = [part("ground", quad((-1, 0, 1), (2, 0, 0), (0, 0, -2)))]
    builder = scene_gltf(parts, [point_light((0, 1, 0))])
    gltf = builder.gltf
    # Add a primitive of two zero-area triangles (a repeated vertex, and three collinear points).
    prim = {"attributes": {"POSITION": builder.add_accessor(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], np.float32))},
            "indices": builder.add_accessor(np.array([0, 0, 1, 0, 1, 2], np.uint32), target=ELEMENT_ARRAY_BUFFER)}
    gltf["meshes"][0]["primitives"].append(prim)
    builder.write(tmp_path / "degenerate.glb")
    assert main([str(tmp_path / "degenerate.glb"), "--out", str(tmp_path / "lm.exr"), "--report",
                 str(tmp_path / "r.json"), *SMALL]) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["scene"]["degenerate_triangles_skipped"] == 2
    assert any("degenerate" in s["what"] for s in report["skipped"])


def test_huge_values_switch_the_exr_to_float_rather_than_overflow(tmp_path):
    write_scene(tmp_path / "bright.glb", [part("ground", quad((-1, 0, 1), (2, 0, 0), (0, 0, -2)))],
                [point_light((0, 1, 0), intensity=1e9)])
    assert main([str(tmp_path / "bright.glb"), "--out", str(tmp_path / "lm.exr"), "--report",
                 str(tmp_path / "r.json"), *SMALL]) == 0
    pixels, header = read_exr(tmp_path / "lm.exr")
    assert header["format"] == "float" and np.all(np.isfinite(pixels)) and pixels.max() > 1e8
    report = json.loads((tmp_path / "r.json").read_text())
    assert "overflows half" in report["outputs"]["lightmap_format_reason"]


@pytest.mark.parametrize("argv", [["--help"]])
def test_help_lists_the_options_with_defaults(argv, capsys):
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "--light-resolution" in text and "default 512" in text and "exit codes" in text


def test_a_failing_output_leaves_no_other_output_behind(tmp_path, monkeypatch):
    import baker
    import baker.pipeline
    from baker.errors import ExportError

    result = baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(resolution=32, light_resolution=32))

    def broken_png(*args, **kwargs):
        raise ExportError("disk full")

    monkeypatch.setattr(baker.pipeline, "write_preview_png", broken_png)
    with pytest.raises(ExportError):
        baker.write_outputs(result, tmp_path / "lm.exr", out_mesh=tmp_path / "lm.glb",
                            preview=tmp_path / "lm.png", report=tmp_path / "r.json")
    assert list(tmp_path.iterdir()) == []


def test_dim_values_switch_the_exr_to_float_rather_than_lose_precision(tmp_path):
    write_scene(tmp_path / "dim.glb", [part("ground", quad((-1, 0, 1), (2, 0, 0), (0, 0, -2)))],
                [point_light((0, 1, 0), intensity=1e-6)])
    import baker

    result = baker.bake(tmp_path / "dim.glb", baker.BakeOptions(resolution=64, light_resolution=64))
    baker.write_outputs(result, tmp_path / "lm.exr")
    pixels, header = read_exr(tmp_path / "lm.exr")
    assert header["format"] == "float"
    np.testing.assert_allclose(pixels, result.lightmap, rtol=1e-6)  # float32 keeps 1e-6 W/m² exact


@pytest.mark.parametrize("flags", [["--falloff", "seed", "--exp", "3", "--nc", "5"], ["--gather", "naive"],
                                   ["--bounces", "1"]])
def test_bake_modes_run_from_the_command_line(tmp_path, flags):
    assert main([str(ASSETS / "cornell_box.glb"), "--out", str(tmp_path / "lm.exr"), "--report",
                 str(tmp_path / "r.json"), "--resolution", "32", "--light-resolution", "32", *flags]) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["options"]["bounces"] == (1 if "--bounces" in flags else 2)
    if "--gather" in flags:
        assert report["second_bounce"]["method"] == "naive"
    if "--falloff" in flags:
        assert report["options"]["nc"] == 5.0 and report["second_bounce"]["falloff"] == "seed"


def test_bad_mode_options_are_one_line_errors(tmp_path, capsys):
    for flags in (["--gather", "fast"], ["--bounces", "0"], ["--bounces", "101"], ["--bounces", "many"], ["--exp", "0"],
                  ["--nc", "-1"], ["--emissive", "maybe"], ["--bounces", "3", "--falloff", "seed"]):
        assert main([str(ASSETS / "cornell_box.glb"), "--out", str(tmp_path / "lm.exr"), *flags]) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bounces", [1, 2, 3])
def test_progress_reports_every_stage_in_order(bounces):
    import baker

    calls = []
    baker.bake(ASSETS / "cornell_box.glb", baker.BakeOptions(resolution=32, light_resolution=32, bounces=bounces),
               progress=lambda stage, fraction, message: calls.append((stage, fraction, message)))
    fractions = [fraction for _, fraction, _ in calls]
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(1.0)
    done = [stage for stage, _, message in calls if message.startswith("done")]
    expected = ["load", "unwrap", "texel_gbuffer", "light_gbuffers", "direct", "indirect", "bounces", "dilate"]
    assert done == [s for s in expected if (bounces >= 2 or s != "indirect") and (bounces >= 3 or s != "bounces")]


def test_without_embreex_auto_warns_and_bakes_and_an_explicit_embree_fails(tmp_path, monkeypatch, capsys):
    import baker.pipeline

    monkeypatch.setattr(baker.pipeline, "embree_missing", lambda: "embreex cannot be imported (test)")
    out = tmp_path / "lm.exr"
    report = tmp_path / "r.json"
    assert main([str(ASSETS / "two_rooms.glb"), "--out", str(out), "--report", str(report), *SMALL, "--no-mesh"]) == 0
    assert "bake: warning: embreex cannot be imported (test): baking with shadow maps and without indirect visibility" in capsys.readouterr().err
    visibility = json.loads(report.read_text())["second_bounce"]["visibility"]
    assert visibility["mode"] == "none" and "embreex cannot be imported" in visibility["why"]
    for flag in (["--indirect-visibility", "embree", "--gather", "tree"], ["--direct-shadows", "embree"]):
        target = tmp_path / "explicit.exr"
        assert main([str(ASSETS / "two_rooms.glb"), "--out", str(target), *SMALL, "--no-mesh", *flag]) == 2
        assert "embree was asked for but embreex cannot be imported" in capsys.readouterr().err
        assert not target.exists()


def test_compare_reference_puts_the_error_against_monte_carlo_in_the_report(tmp_path):
    pytest.importorskip("embreex")
    from baker.scene_builder import icosphere

    # The closed sphere: the bake and the reference both converge to (1 + albedo) I / R².
    path = write_scene(tmp_path / "sphere.glb", [part("sphere", icosphere(2.0, 4, inward=True), [0.5] * 3)],
                       [point_light((0, 0, 0), intensity=3.0)])
    report = tmp_path / "r.json"
    assert main([str(path), "--out", str(tmp_path / "lm.exr"), "--report", str(report), *SMALL, "--no-mesh",
                 "--compare-reference", "--reference-samples", "256", "--reference-texels", "500"]) == 0
    reference = json.loads(report.read_text())["reference"]
    assert reference["texels_compared"] == 500 and reference["texels_in_lightmap"] > 1000
    assert reference["samples_per_texel"] <= 256
    assert reference["relative_rmse_noise_removed"] < 0.01 and reference["relative_error_p95"] < 0.03
    assert reference["reference_noise_median"] < 0.01 and reference["bounces"] == 2
    # Three bounces: the reference follows the bake's count, E = (1 + rho + rho²) I / R² both.
    assert main([str(path), "--out", str(tmp_path / "lm3.exr"), "--report", str(report), *SMALL, "--no-mesh",
                 "--bounces", "3", "--compare-reference", "--reference-samples", "64", "--reference-texels",
                 "200"]) == 0
    reference = json.loads(report.read_text())["reference"]
    assert reference["bounces"] == 3 and reference["relative_rmse_noise_removed"] < 0.01
    assert main([str(path), "--out", str(tmp_path / "x.exr"), *SMALL, "--no-mesh", "--compare-reference",
                 "--falloff", "seed"]) == 2


def test_bench_variants_reads_a_variant_as_the_bake_reads_its_flags():
    # tools/bench_variants.py judges a default by baking variants given as the bake's own flags:
    # they must mean what they mean to `bake` (the defaults elsewhere), and bad ones are one line.
    sys.path.insert(0, str(ASSETS.parent / "tools"))
    from bench_variants import asset_path, options_of

    import baker
    from baker.errors import BakeError

    assert options_of("") == baker.BakeOptions().validated()
    variant = options_of("--texel-rays-share 0.003 --resolution 128 --indirect-visibility none")
    assert (variant.texel_rays_share, variant.resolution, variant.indirect_visibility) == (0.003, 128, "none")
    for bad in ("--texel-rays-share 7", "--no-such-flag 1"):
        with pytest.raises(BakeError):
            options_of(bad)
    assert asset_path("cornell_box.glb") == (ASSETS / "cornell_box.glb", False)
    assert asset_path(str(real_asset("kenney_city_builder/pavement.glb")))[1]  # lit by bench_real's rig
