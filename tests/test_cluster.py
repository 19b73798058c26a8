"""The batch on a Dask cluster (baker[cluster]): the summary, cache and exit codes of local
workers, and lightmaps equal to theirs bit for bit."""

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
SMALL = ["--resolution", "64", "--light-resolution", "64", "--float"]  # float: equal means equal, not rounded alike
STEMS = ("cornell_box", "cube_lights", "two_rooms")  # rays and a tree; 24 light views; two rooms behind a wall


def lightmaps(out: Path) -> dict:
    return {stem: read_exr(out / stem / "lightmap.exr")[0] for stem in STEMS}


def summary_of(path: Path) -> dict:
    return {Path(entry["input"]).stem: entry for entry in json.loads(path.read_text())["assets"]}


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    """The inputs, and their lightmaps baked by local worker processes."""
    root = tmp_path_factory.mktemp("cluster")
    (root / "in").mkdir()
    for stem in STEMS:
        shutil.copy2(ASSETS / f"{stem}.glb", root / "in")
    proc = subprocess.run([*BAKE, str(root / "in"), "--out-dir", str(root / "local"), *SMALL, "--quiet"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return root / "in", lightmaps(root / "local")


def test_a_local_cluster_bakes_the_lightmaps_local_workers_bake(assets, tmp_path):
    inputs, local = assets
    out, summary = tmp_path / "out", tmp_path / "s.json"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        args = [str(inputs), "--out-dir", str(out), *SMALL, "--scheduler", cluster.scheduler_address,
                "--summary", str(summary), "--quiet"]
        assert main(args) == 0
        baked = summary_of(summary)
        assert main(args) == 0  # the cache holds them: no task is sent
        cached = summary_of(summary)
    assert {e["status"] for e in baked.values()} == {"baked"} and {e["status"] for e in cached.values()} == {"cached"}
    for stem, pixels in lightmaps(out).items():
        assert np.array_equal(pixels, local[stem]), stem
    assert json.loads(summary.read_text())["backend"].startswith("dask tcp://127.0.0.1:")


def test_a_scheduler_and_two_worker_processes_bake_the_lightmaps_local_workers_bake(assets, tmp_path):
    inputs, local = assets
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
        proc = subprocess.run([*BAKE, str(inputs), "--out-dir", str(tmp_path / "out"), *SMALL, "--scheduler",
                               str(scheduler_file), "--summary", str(tmp_path / "s.json")],
                              capture_output=True, text=True, timeout=600)
    finally:
        for process in processes:
            process.terminate()
        for process in processes:
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
    assert proc.returncode == 0, proc.stderr
    entries = summary_of(tmp_path / "s.json")
    assert {e["status"] for e in entries.values()} == {"baked"}
    assert len({e["worker"] for e in entries.values()}) == 2  # both workers baked
    for stem, pixels in lightmaps(tmp_path / "out").items():
        assert np.array_equal(pixels, local[stem]), stem


def _wait_for(condition, seconds: float = 60) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, "the Dask process did not start"
        time.sleep(0.1)
