"""The batch step as an asset pipeline runs it: many assets into DIR/<stem>/, a content cache,
a run killed at any moment finishing later, one bad asset spoiling nothing."""

import json
import os
import pty
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import ASSETS, scaled_asset

from baker.atomic import remove_stale_temporaries
from baker.batch.cache import cache_record, input_files
from baker.batch.jobs import jobs_from_inputs
from baker.batch.local import WorkerDied, cores, run_in_workers
from baker.cli import main
from baker.export import read_exr
from baker.scene_builder import part, quad, write_scene

BAKE = [sys.executable, "-m", "baker"]  # this interpreter's baker, whatever `bake` is on PATH
SMALL = ["--resolution", "64", "--light-resolution", "64"]
BUNDLED = sorted(ASSETS.glob("*.glb"))
STEMS = sorted(p.stem for p in BUNDLED)


def run_bake(*args, **kwargs):
    return subprocess.run([*BAKE, *map(str, args)], capture_output=True, text=True, timeout=600, **kwargs)


def leftovers(folder: Path) -> list[Path]:
    """Temporary files of killed writes (baker/atomic.py names them .<name>.<random>.tmp<suffix>)."""
    return [p for p in folder.rglob(".*") if ".tmp" in p.name]


def summary_of(path: Path) -> dict:
    """{stem: summary entry} of a --summary file."""
    return {Path(entry["input"]).stem: entry for entry in json.loads(path.read_text())["assets"]}


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    """The bundled assets and one corrupt file in a folder, baked once with --jobs 2."""
    root = tmp_path_factory.mktemp("batch")
    inputs = root / "in"
    inputs.mkdir()
    for asset in BUNDLED:
        shutil.copy2(asset, inputs)
    (inputs / "corrupt.glb").write_bytes(BUNDLED[0].read_bytes()[:3000])
    proc = run_bake(inputs, "--out-dir", root / "out", "--summary", root / "summary.json", *SMALL, "--jobs", "2")
    return SimpleNamespace(root=root, inputs=inputs, out=root / "out", summary=root / "summary.json", proc=proc)


def test_a_folder_with_a_corrupt_file_bakes_every_good_asset_and_exits_1(baked):
    assert baked.proc.returncode == 1, baked.proc.stderr
    entries = summary_of(baked.summary)
    assert sorted(entries) == sorted(STEMS + ["corrupt"])
    corrupt = entries.pop("corrupt")
    assert corrupt["status"] == "failed" and "truncated GLB" in corrupt["error"] and corrupt["outputs"] == {}
    assert not (baked.out / "corrupt").exists()
    for stem, entry in entries.items():
        assert entry["status"] == "baked" and entry["error"] is None and entry["seconds"] > 0, entry
        assert entry["methods"]["second_bounce"] in ("tree", "exact") and entry["methods"]["uv_source"]
        certified = entry["second_bounce_error"]["certified"]
        assert 0 <= certified["mean_relative"] <= certified["max_relative"]
        folder = baked.out / stem
        assert sorted(p.name for p in folder.iterdir()) == sorted(["lightmap.exr", f"{stem}.glb", "report.json"])
        assert entry["outputs"]["lightmap"] == str(folder / "lightmap.exr")
        pixels, _ = read_exr(folder / "lightmap.exr")
        assert pixels.shape == (64, 64, 3) and np.all(np.isfinite(pixels)) and pixels.max() > 0
        report = json.loads((folder / "report.json").read_text())
        assert report["cache"]["outputs"]["lightmap.exr"] == (folder / "lightmap.exr").stat().st_size
        assert set(report["cache"]["inputs"]) == {f"{stem}.glb"}
    assert leftovers(baked.out) == []
    # Not a terminal: one line per finished asset, then the totals; stdout stays clean.
    lines = baked.proc.stderr.strip().splitlines()
    assert len(lines) == 7 and baked.proc.stdout == ""
    assert any(line.startswith("bake: [") and "corrupt.glb: failed: " in line for line in lines)
    assert lines[-1].startswith("bake: 5 baked, 0 cached, 1 failed in ")


def test_a_second_run_is_cached_and_a_changed_input_or_option_rebakes_only_that_asset(baked, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(baked.root, root)  # a checkout elsewhere: content, not paths, keys the cache
    (root / "in" / "corrupt.glb").unlink()
    before = {p: p.stat().st_mtime_ns for p in (root / "out").rglob("*") if p.is_file() and p.name != ".bake.lock"}
    os.utime(root / "in" / "doghouse.glb")  # touched, not changed
    proc = run_bake(root / "in", "--out-dir", root / "out", "--summary", root / "s.json", *SMALL)
    assert proc.returncode == 0, proc.stderr
    entries = summary_of(root / "s.json")
    assert {e["status"] for e in entries.values()} == {"cached"}
    assert all(e["seconds"] < 1.0 for e in entries.values())  # the issue's bound; it takes milliseconds
    assert entries["cornell_box"]["methods"] == summary_of(baked.summary)["cornell_box"]["methods"]
    assert {p: p.stat().st_mtime_ns for p in before} == before  # nothing was written again

    old, _ = read_exr(root / "out" / "cornell_box" / "lightmap.exr")
    scaled_asset(ASSETS / "cornell_box.glb", root / "in" / "cornell_box.glb", 1.0, 2.0)  # twice the light
    manifest = root / "bake.toml"
    manifest.write_text('out_dir = "out"\n[defaults]\nresolution = 64\nlight_resolution = 64\n'
                        '[[asset]]\ninput = "in"\n[[asset]]\ninput = "in/spot_room.glb"\nfloat = true\n'
                        '[[asset]]\ninput = "in/doghouse.glb"\ntolerance = 0.02\n')
    proc = run_bake("--manifest", manifest, "--summary", root / "s.json")
    assert proc.returncode == 0, proc.stderr
    entries = summary_of(root / "s.json")
    changed = {"cornell_box", "spot_room", "doghouse"}  # a new input; an output option; a bake option
    assert {stem for stem, e in entries.items() if e["status"] == "baked"} == changed
    assert {stem for stem, e in entries.items() if e["status"] == "cached"} == set(STEMS) - changed
    new, _ = read_exr(root / "out" / "cornell_box" / "lightmap.exr")
    np.testing.assert_allclose(new, 2 * old, rtol=2e-3, atol=1e-3 * old.max())
    assert entries["spot_room"]["methods"]["lightmap_format"] == "float"


def test_the_cache_key_follows_every_input_file_the_lights_and_every_option(tmp_path):
    """A .gltf's external buffer and images are keyed by content, as are the lights and options."""
    from baker.gltf_document import read_gltf

    doc = read_gltf(ASSETS / "cornell_box.glb")
    gltf = dict(doc.gltf, buffers=[{"uri": "cornell%20box.bin", "byteLength": len(doc.buffers[0])}],
                images=[{"uri": "tex/wood.png"}])
    (tmp_path / "cornell box.bin").write_bytes(doc.buffers[0])
    (tmp_path / "tex").mkdir()
    (tmp_path / "tex" / "wood.png").write_bytes(b"png")
    (tmp_path / "box.gltf").write_text(json.dumps(gltf))
    lights = tmp_path / "lights.json"
    lights.write_text('{"lights": [{"type": "point", "intensity": 1, "translation": [0, 1, 0]}]}')

    def key(**settings):
        (job,) = jobs_from_inputs([str(tmp_path / "box.gltf")], tmp_path / "out", settings)
        return cache_record(job)["key"]

    assert set(input_files(tmp_path / "box.gltf")) == {"box.gltf", "cornell box.bin", "tex/wood.png"}
    first = key()
    assert key() == first
    os.utime(tmp_path / "cornell box.bin", (1, 1))
    assert key() == first  # time stamps are not content
    keys = {first, key(lights=str(lights)), key(resolution=65), key(tolerance=0.02), key(mesh=False),
            key(preview=True), key(float=True)}
    assert len(keys) == 7
    (tmp_path / "tex" / "wood.png").write_bytes(b"png2")
    assert key() not in keys
    image_changed = key()
    (tmp_path / "cornell box.bin").write_bytes(doc.buffers[0][:-4] + b"\0\0\0\0")
    assert key() not in keys | {image_changed}
    lit = key(lights=str(lights))
    lights.write_text('{"lights": [{"type": "point", "intensity": 2, "translation": [0, 1, 0]}]}')
    assert key(lights=str(lights)) != lit


def test_a_batch_killed_midway_finishes_the_rest_and_leaves_no_partial_file(tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    for asset in BUNDLED:
        shutil.copy2(asset, inputs)
    out = tmp_path / "out"
    sizes = ["--resolution", "128", "--light-resolution", "128", "--jobs", "1"]
    batch = subprocess.Popen([*BAKE, str(inputs), "--out-dir", str(out), *sizes], stderr=subprocess.PIPE, text=True)
    first = batch.stderr.readline()  # the first asset is done
    workers = _children(batch.pid)
    batch.send_signal(signal.SIGKILL)
    batch.wait(timeout=60)
    batch.stderr.close()
    assert first.startswith("bake: [1/5]") and workers
    _wait_gone(workers)  # the workers die with the batch: nothing writes behind the next run's back
    done_before = {p.parent.name for p in out.glob("*/report.json")}
    assert 1 <= len(done_before) < len(BUNDLED)

    proc = run_bake(inputs, "--out-dir", out, *sizes, "--summary", tmp_path / "s.json")
    assert proc.returncode == 0, proc.stderr
    entries = summary_of(tmp_path / "s.json")
    assert {stem for stem, e in entries.items() if e["status"] == "cached"} == done_before
    assert {stem for stem, e in entries.items() if e["status"] == "baked"} == set(STEMS) - done_before
    assert leftovers(tmp_path) == []
    for stem in STEMS:
        assert sorted(p.name for p in (out / stem).iterdir()) == sorted(["lightmap.exr", f"{stem}.glb", "report.json"])


def test_what_a_kill_leaves_at_any_moment_is_never_taken_for_done(tmp_path):
    """The states a SIGKILL can leave (see baker/batch/task.py), made by hand: temporary files,
    an output replaced but no report yet, a report whose outputs are not the ones it wrote."""
    inputs = tmp_path / "in"
    inputs.mkdir()
    for name in ("cornell_box", "doghouse", "spot_room"):
        shutil.copy2(ASSETS / f"{name}.glb", inputs)
    out = tmp_path / "out"
    assert run_bake(inputs, "--out-dir", out, *SMALL).returncode == 0
    for name in (".lightmap.exr.k1ll3d00.tmp.exr", ".cornell_box.glb.abc.tmp.glb", ".report.json.x.tmp.json"):
        (out / "cornell_box" / name).write_bytes(b"half")
    (out / "cornell_box" / "lightmap.exr").write_bytes(b"half-written")  # not what report.json recorded
    (out / "spot_room" / "report.json").unlink()  # killed after the report was removed
    proc = run_bake(inputs, "--out-dir", out, *SMALL, "--summary", tmp_path / "s.json")
    assert proc.returncode == 0, proc.stderr
    status = {stem: e["status"] for stem, e in summary_of(tmp_path / "s.json").items()}
    assert status == {"cornell_box": "baked", "doghouse": "cached", "spot_room": "baked"}
    assert leftovers(out) == []
    read_exr(out / "cornell_box" / "lightmap.exr")
    assert run_bake(inputs, "--out-dir", out, *SMALL, "--summary", tmp_path / "s.json", "--force").returncode == 0
    assert {e["status"] for e in summary_of(tmp_path / "s.json").values()} == {"baked"}


def test_settings_come_from_the_manifest_the_command_line_and_each_asset(tmp_path):
    (tmp_path / "assets").mkdir()
    plane = write_scene(tmp_path / "assets" / "plane.glb", [part("ground", quad((-1, 0, 1), (2, 0, 0), (0, 0, -2)))])
    shutil.copy2(ASSETS / "cornell_box.glb", tmp_path / "assets")
    (tmp_path / "sun.json").write_text('{"lights": [{"type": "directional", "intensity": 2, '
                                       '"direction": [0, -1, 0]}]}')
    (tmp_path / "bake.toml").write_text("""
out_dir = "baked"
[defaults]
resolution = 32
light_resolution = 32
bounces = 1
lights = "sun.json"
[[asset]]
input = "assets/*.glb"
[[asset]]
input = "assets/plane.glb"
resolution = 48
bounces = 2
[[asset.lights]]
type = "point"
intensity = 4
translation = [0, 1, 0]
""")
    assert main(["--manifest", str(tmp_path / "bake.toml"), "--light-resolution", "64", "--preview", "--quiet"]) == 0
    box = json.loads((tmp_path / "baked" / "cornell_box" / "report.json").read_text())
    flat = json.loads((tmp_path / "baked" / "plane" / "report.json").read_text())
    # [defaults], then the command line over them, then the asset's own entry (which replaces them).
    settings = ("resolution", "light_resolution", "bounces")
    assert tuple(box["options"][k] for k in settings) == (32, 64, 1)
    assert tuple(flat["options"][k] for k in settings) == (48, 64, 2)
    assert [light["name"] for light in box["lights"]] == ["ceiling_lamp", "sun[0]"]
    assert len(flat["lights"]) == 1 and flat["lights"][0]["kind"] == "point"
    assert (tmp_path / "baked" / "plane" / "preview.png").is_file()
    pixels, _ = read_exr(tmp_path / "baked" / "plane" / "lightmap.exr")
    assert pixels.shape == (48, 48, 3) and pixels.max() > 0
    assert plane.is_file()


def _usage_cases(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    shutil.copy2(ASSETS / "cornell_box.glb", tmp_path / "a" / "crate.glb")
    shutil.copy2(ASSETS / "cornell_box.glb", tmp_path / "b" / "Crate.glb")
    good = str(tmp_path / "a")
    manifests = {
        "typo": '[defaults]\nresolutin = 64\n[[asset]]\ninput = "a"\n',
        "type": '[[asset]]\ninput = "a"\nresolution = "big"\n',
        "noinput": '[[asset]]\nresolution = 64\n',
        "toml": '[[asset]\ninput = "a"\n',
        "missing": '[[asset]]\ninput = "nowhere/*.glb"\n',
        "range": '[[asset]]\ninput = "a"\npadding = -1\n',
        "lights": '[[asset]]\ninput = "a"\nlights = [{type = "pont"}]\n',
    }
    for name, text in manifests.items():
        (tmp_path / f"{name}.toml").write_text(text)
    out = ["--out-dir", str(tmp_path / "out")]
    return [
        ([good, str(tmp_path / "b"), *out], "would all bake into"),
        ([str(tmp_path / "nothing*.glb"), *out], "matches no .glb or .gltf file"),
        ([str(tmp_path / "gone.glb"), *out], "no such file or folder"),
        ([str(tmp_path / "out"), *out], "no such file or folder"),
        ([good, *out, "--jobs", "0"], "--jobs must be at least 1"),
        ([good, *out, "--split-texels", "4"], "needs --scheduler"),
        ([good, *out, "--jobs", "2", "--scheduler", "tcp://127.0.0.1:1"], "--jobs is for local workers"),
        ([good, *out, "--resolution", "0"], "--resolution must be at least 1"),
        ([good, *out, "--bounces", "1", "--error-images"], "--error-images needs the second bounce"),
        ([good, *out, "--lights", str(tmp_path / "none.json")], "no such file"),
        ([good, "--manifest", str(tmp_path / "typo.toml")], "give the inputs on the command line or in --manifest"),
        (["--manifest", str(tmp_path / "typo.toml"), *out], "unknown setting 'resolutin' (did you mean resolution?)"),
        (["--manifest", str(tmp_path / "type.toml"), *out], "resolution must be an integer, got 'big'"),
        (["--manifest", str(tmp_path / "noinput.toml"), *out], "asset 1 has no input"),
        (["--manifest", str(tmp_path / "toml.toml"), *out], "not valid TOML"),
        (["--manifest", str(tmp_path / "missing.toml"), *out], "asset 1: nowhere/*.glb: matches no"),
        (["--manifest", str(tmp_path / "range.toml"), *out], "--padding must be 0 or more"),
        (["--manifest", str(tmp_path / "lights.toml"), *out], "light type 'pont'"),
        (["--manifest", str(tmp_path / "range.toml")], "no out_dir"),
    ]


def test_bad_usage_is_one_line_and_exit_2_before_anything_bakes(tmp_path, capsys):
    for argv, fragment in _usage_cases(tmp_path):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("bake: error: ") and fragment in err[0], (argv, err)
        assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir()), argv
    # The one-asset form points a folder at the batch form.
    assert main([str(tmp_path / "a"), "--out", str(tmp_path / "lm.exr")]) == 2
    assert "--out-dir" in capsys.readouterr().err


def test_the_cluster_backend_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if baker[cluster] were not installed
    shutil.copy2(ASSETS / "cornell_box.glb", tmp_path)
    assert main([str(tmp_path / "cornell_box.glb"), "--out-dir", str(tmp_path / "out"),
                 "--scheduler", "tcp://127.0.0.1:8786"]) == 2
    assert "pip install 'baker[cluster]'" in capsys.readouterr().err


def test_a_folder_another_batch_is_baking_is_refused(tmp_path, capsys):
    import fcntl

    shutil.copy2(ASSETS / "cornell_box.glb", tmp_path)
    (tmp_path / "out").mkdir()
    with open(tmp_path / "out" / ".bake.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        lock.write("4242")
        lock.flush()
        assert main([str(tmp_path / "cornell_box.glb"), "--out-dir", str(tmp_path / "out")]) == 2
    assert "is being baked by another batch (process 4242)" in capsys.readouterr().err
    assert not (tmp_path / "out" / "cornell_box").exists()


def test_progress_is_a_bar_on_a_terminal_and_nothing_with_quiet(baked):
    args = [*BAKE, str(baked.inputs), "--out-dir", str(baked.out), *SMALL]
    quiet = subprocess.run([*args, "--quiet"], capture_output=True, text=True, timeout=120)
    assert quiet.returncode == 1 and quiet.stdout == ""
    assert quiet.stderr.strip().splitlines() == [f"bake: error: {baked.inputs / 'corrupt.glb'}: "
                                                 f"{summary_of(baked.summary)['corrupt']['error']}"]
    leader, follower = pty.openpty()
    proc = subprocess.run(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=follower, timeout=120)
    os.close(follower)
    screen = _read_all(leader)
    assert proc.returncode == 1
    assert "\rbake: [" in screen and "6/6  0 baked 5 cached 1 failed" in screen and "corrupt.glb" in screen


def test_workers_share_the_cores_and_a_dying_worker_fails_only_its_call():
    results = {}
    calls = [(0, _numba_threads, ()), (1, os._exit, (3,)), (2, _numba_threads, ()), (3, _numba_threads, ())]
    run_in_workers(calls, 2, lambda key, result: results.__setitem__(key, result))
    assert isinstance(results[1], WorkerDied) and results[1].exitcode == 3 and "exit code 3" in str(results[1])
    threads = max(1, cores() // 2)
    assert results[0] == results[2] == results[3] == (threads, str(threads))


def test_stale_temporaries_are_found_by_their_target(tmp_path):
    target = tmp_path / "lightmap.exr"
    for name in (".lightmap.exr.a1b2.tmp.exr", ".lightmap.exr.zz.tmp.exr"):
        (tmp_path / name).write_bytes(b"")
    keep = [".lightmap.bound.exr.a1.tmp.exr", "lightmap.exr", ".lightmap.exr.a1.tmp.png"]
    for name in keep:
        (tmp_path / name).write_bytes(b"")
    assert sorted(p.name for p in remove_stale_temporaries(target)) == [".lightmap.exr.a1b2.tmp.exr",
                                                                        ".lightmap.exr.zz.tmp.exr"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(keep)


def _numba_threads():
    import numba

    return numba.get_num_threads(), os.environ.get("NUMBA_NUM_THREADS")


def _children(pid: int) -> list[int]:
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        if text:
            return [int(p) for p in text]
        time.sleep(0.05)
    return []


def _wait_gone(pids: list[int]) -> None:
    deadline = time.monotonic() + 10
    while any(Path(f"/proc/{p}").exists() and "Z" not in _state(p) for p in pids):
        assert time.monotonic() < deadline, "a worker outlived its batch"
        time.sleep(0.05)


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][:1]
    except (OSError, IndexError):
        return "Z"


def _read_all(fd: int) -> str:
    chunks = []
    while True:
        try:
            chunk = os.read(fd, 65536)
        except OSError:  # the terminal's other end is closed
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(fd)
    return b"".join(chunks).decode(errors="replace")
