"""The batch on a Dask cluster (baker[cluster]): the summary, cache and exit codes of local
workers, and lightmaps equal to theirs bit for bit, baked one task per asset or with the
second bounce split into tasks over texel tiles."""

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import distributed
import numpy as np
import pytest
from conftest import ASSETS

from baker.cli import main
from baker.export import read_exr

BAKE = [sys.executable, "-m", "baker"]
# cornell_box: the tree with visibility rays, split in 3, and a third bounce (baked by the task that
# assembles the second), its second bounce in rounds of sparse receivers (at 256² with every
# texel beside its neighbours interpolated and its cut held to the second bounce's own light,
# the check of grid 2 fails: the round after it gathers
# every texel, and the rounds laid out after that carry its parts on); doghouse at 768², split in
# 2: every grid's interpolation passes its check, so the base, then a check and a grid's texels
# for grids 2 and 1, each round's tasks the split's; spot_room: the exact sum, split in 2;
# cube_lights (24 light views, the tree without rays) and two_rooms: one task each.
MANIFEST = """
[defaults]
resolution = 64
light_resolution = 64
float = true  # equal pixels then mean equal lightmaps, not lightmaps rounded to the same halves
[[asset]]
input = "in"
[[asset]]
input = "in/cornell_box.glb"
resolution = 256
split_texels = 3
bounces = 3
sparse_levels = 2
interpolation_threshold = 1.0
tolerance_of = "gather"  # the tree's cut as fine as the second bounce alone asks: the check then fails
[[asset]]
input = "in/doghouse.glb"
resolution = 768
light_resolution = 128
split_texels = 2
sparse_levels = 2
[[asset]]
input = "in/spot_room.glb"
gather = "exact"
split_texels = 2
"""
STEMS = ("cornell_box", "cube_lights", "doghouse", "spot_room", "two_rooms")
SPLIT = {"cornell_box": 3, "doghouse": 2, "spot_room": 2}


def lightmaps(out: Path) -> dict:
    return {stem: read_exr(out / stem / "lightmap.exr")[0] for stem in STEMS}


def summary_of(path: Path) -> dict:
    return {Path(entry["input"]).stem: entry for entry in json.loads(path.read_text())["assets"]}


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """The manifest, its inputs, and their lightmaps baked by local worker processes."""
    root = tmp_path_factory.mktemp("cluster")
    (root / "in").mkdir()
    for stem in STEMS:
        shutil.copy2(ASSETS / f"{stem}.glb", root / "in")
    (root / "bake.toml").write_text(MANIFEST)
    proc = subprocess.run([*BAKE, "--manifest", str(root / "bake.toml"), "--out-dir", str(root / "local")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "split_texels applies to cluster bakes (--scheduler): baking 3 asset(s) whole" in proc.stderr
    return root / "bake.toml", lightmaps(root / "local")


def check_cluster_bake(out: Path, summary: Path, local: dict) -> dict:
    entries = summary_of(summary)
    assert {e["status"] for e in entries.values()} == {"baked"}
    for stem, pixels in lightmaps(out).items():
        assert np.array_equal(pixels, local[stem]), stem
    for stem in STEMS:
        second_bounce = json.loads((out / stem / "report.json").read_text())["second_bounce"]
        assert second_bounce.get("evaluated_in_parts") == SPLIT.get(stem), stem
    receivers = json.loads((out / "cornell_box" / "report.json").read_text())["second_bounce"]["receivers"]
    assert [grid["step"] for grid in receivers["per_grid"]] == [4, 2] and "every texel gathered" in receivers["fallback"]
    receivers = json.loads((out / "doghouse" / "report.json").read_text())["second_bounce"]["receivers"]
    assert [grid["step"] for grid in receivers["per_grid"]] == [4, 2, 1] and receivers["interpolated"] > 0
    assert "stopped" not in receivers and "fallback" not in receivers
    assert entries["spot_room"]["methods"]["second_bounce"] == "exact"
    assert entries["cornell_box"]["methods"]["indirect_visibility"] == "embree"
    bounces = json.loads((out / "cornell_box" / "report.json").read_text())["bounces"]
    assert bounces["done"] == 3 and bounces["per_bounce"][-1]["visibility"] == "embree"
    return entries


def test_a_local_cluster_bakes_the_lightmaps_local_workers_bake(batch, tmp_path, capfd):
    manifest, local = batch
    out, summary = tmp_path / "out", tmp_path / "s.json"
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "corrupt.glb").write_bytes((ASSETS / "two_rooms.glb").read_bytes()[:2000])
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        args = ["--manifest", str(manifest), "--out-dir", str(out), "--scheduler", cluster.scheduler_address,
                "--summary", str(summary), "--quiet"]
        assert main(args) == 0
        check_cluster_bake(out, summary, local)
        assert main(args) == 0  # the cache holds them: no task is sent
        assert {e["status"] for e in summary_of(summary).values()} == {"cached"}
        assert json.loads(summary.read_text())["backend"].startswith("dask tcp://127.0.0.1:")
        capfd.readouterr()
        # A bad asset split into tasks fails in one line, in its summary entry and on stderr.
        assert main([str(tmp_path / "bad"), "--out-dir", str(tmp_path / "bad_out"), "--split-texels", "2",
                     "--scheduler", cluster.scheduler_address, "--summary", str(summary), "--quiet"]) == 1
        # read before the cluster closes: its workers' shutdown may log a closed stream's traceback
        err = capfd.readouterr().err
    assert "truncated GLB" in summary_of(summary)["corrupt"]["error"]
    assert "bake: error: " in err and "truncated GLB" in err and "Traceback" not in err


def test_a_scheduler_and_two_worker_processes_bake_the_lightmaps_local_workers_bake(batch, tmp_path):
    manifest, local = batch
    scheduler_file = tmp_path / "scheduler.json"
    common = ["--no-dashboard", "--scheduler-file", str(scheduler_file)]
    processes = [subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                                   *common], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        _wait_for(scheduler_file.is_file)
        processes += [subprocess.Popen([sys.executable, "-m", "dask", "worker", "--host", "127.0.0.1", "--nthreads",
                                        "1", "--no-nanny", "--name", f"worker{i}", *common],
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for i in range(2)]
        with distributed.Client(scheduler_file=str(scheduler_file), timeout=30) as client:
            client.wait_for_workers(2, timeout=120)
        proc = subprocess.run([*BAKE, "--manifest", str(manifest), "--out-dir", str(tmp_path / "out"),
                               "--scheduler", str(scheduler_file), "--summary", str(tmp_path / "s.json")],
                              capture_output=True, text=True, timeout=600)
    finally:
        for process in reversed(processes):  # the workers first: they say goodbye to the scheduler
            process.terminate()
        for process in reversed(processes):
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
    assert proc.returncode == 0, proc.stderr
    entries = check_cluster_bake(tmp_path / "out", tmp_path / "s.json", local)
    assert len({worker for e in entries.values() for worker in e["workers"]}) == 2  # both workers baked


def _wait_for(condition, seconds: float = 60) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, "the Dask process did not start"
        time.sleep(0.1)
