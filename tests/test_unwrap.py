"""Unwrap and texel G-buffer: samples lie in their triangles, charts never share texels."""

import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ASSETS, real_asset

from baker.geometry import build_soup
from baker.gbuffer import build_texel_gbuffer
from baker.kernels.texel_raster import rasterize_texels
from baker.options import BakeOptions
from baker.scene import load_scene
from baker.unwrap import unwrap


def _layout(path, lights=None, **options):
    scene = load_scene(path, lights)
    atlas = unwrap(scene, BakeOptions(**options))
    soup = build_soup(scene, atlas)
    return scene, atlas, soup


@pytest.mark.parametrize("asset", ["cornell_box.glb", "doghouse.glb"])
def test_every_covered_texel_maps_back_inside_its_triangle(asset):
    scene, atlas, soup = _layout(ASSETS / asset, resolution=256)
    texels = build_texel_gbuffer(soup, atlas.width, atlas.height)
    rows, cols = texels.texel_index.T
    tri = texels.triangle[rows, cols]
    uv = soup.lightmap_uv[tri] * [atlas.width, atlas.height]  # (N, 3, 2) texel units
    # Barycentrics of the sample's world position, recovered independently in world space.
    p = soup.positions[tri]
    e1, e2, q = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], texels.position - p[:, 0]
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    q1, q2 = (q * e1).sum(1), (q * e2).sum(1)
    den = d11 * d22 - d12 * d12
    b1, b2 = (d22 * q1 - d12 * q2) / den, (d11 * q2 - d12 * q1) / den
    assert b1.min() >= -1e-9 and b2.min() >= -1e-9 and (b1 + b2).max() <= 1 + 1e-9
    # The sample's lightmap position is within half a texel diagonal of the texel centre:
    # it is the closest point of a triangle that overlaps the texel.
    sample_uv = uv[:, 0] + b1[:, None] * (uv[:, 1] - uv[:, 0]) + b2[:, None] * (uv[:, 2] - uv[:, 0])
    centre = np.stack([cols + 0.5, rows + 0.5], axis=1)
    assert np.linalg.norm(sample_uv - centre, axis=1).max() <= np.sqrt(0.5) + 1e-9
    # And the sample lies in the plane of its triangle in world space.
    normal = soup.geometric_normals[tri]
    assert np.abs((q * normal).sum(1)).max() <= 1e-9 * scene.extent


@pytest.mark.parametrize("asset, options", [
    ("cornell_box.glb", dict(resolution=256)),
    ("cube_lights.glb", dict(resolution=128, padding=1)),
    ("doghouse.glb", dict(texel_density=20.0)),
])
def test_charts_do_not_overlap(asset, options):
    scene, atlas, soup = _layout(ASSETS / asset, **options)
    # Conservative coverage of each instance on its own: no texel may belong to two instances.
    owner = np.full((atlas.height, atlas.width), -1)
    for index in range(len(scene.instances)):
        mine = np.ascontiguousarray(soup.lightmap_uv[soup.instance == index] * [atlas.width, atlas.height])
        covered = _coverage(mine, atlas)
        assert not np.any(covered & (owner >= 0)), f"instance {index} shares texels with another"
        owner[covered] = index
    # Within the atlas, no texel centre lies strictly inside two triangles.
    uv = soup.lightmap_uv * [atlas.width, atlas.height]
    count = np.zeros((atlas.height, atlas.width), dtype=int)
    for a, b, c in uv:
        lo, hi = np.floor(np.min([a, b, c], 0)).astype(int), np.ceil(np.max([a, b, c], 0)).astype(int)
        xs, ys = np.meshgrid(np.arange(lo[0], hi[0] + 1) + 0.5, np.arange(lo[1], hi[1] + 1) + 0.5)
        inside = _strictly_inside(xs, ys, a, b, c)
        ii, jj = ys[inside].astype(int), xs[inside].astype(int)
        ok = (ii < atlas.height) & (jj < atlas.width)
        count[ii[ok], jj[ok]] += 1
    assert count.max() <= 1


def _coverage(uv_px, atlas):
    triangle = np.full((atlas.height, atlas.width), -1, dtype=np.int32)
    rasterize_texels(uv_px, triangle, np.zeros((atlas.height, atlas.width, 2)), np.full(triangle.shape, np.inf))
    return triangle >= 0


def _strictly_inside(x, y, a, b, c, eps=1e-7):
    def edge(p, q):
        return (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0])
    e0, e1, e2 = edge(a, b), edge(b, c), edge(c, a)
    return ((e0 > eps) & (e1 > eps) & (e2 > eps)) | ((e0 < -eps) & (e1 < -eps) & (e2 < -eps))


def test_conservative_raster_fills_partly_covered_border_texels():
    # A triangle whose edge crosses texels without covering their centres.
    uv = np.array([[[0.3, 0.3], [3.7, 0.3], [0.3, 3.2]]])
    triangle = np.full((4, 4), -1, dtype=np.int32)
    bary = np.zeros((4, 4, 2))
    dist2 = np.full((4, 4), np.inf)
    rasterize_texels(uv, triangle, bary, dist2)
    # Texel (row 2, col 1) has its centre (1.5, 2.5) outside (x/3.4 + y/2.9 > 1 after shifting)
    # but the triangle overlaps it: it must get a clamped sample.
    assert triangle[2, 1] == 0 and dist2[2, 1] > 0
    assert triangle[3, 3] == -1  # this texel is not touched at all
    u, v = bary[2, 1]
    assert u >= 0 and v >= 0 and u + v <= 1 + 1e-12


def test_resolution_and_texel_density_set_the_atlas_size():
    _, atlas, _ = _layout(ASSETS / "cornell_box.glb", resolution=300)
    assert (atlas.width, atlas.height) == (300, 300)
    _, low, _ = _layout(ASSETS / "cornell_box.glb", texel_density=50.0)
    _, high, _ = _layout(ASSETS / "cornell_box.glb", texel_density=100.0)
    assert 1.7 < high.width / low.width < 2.3
    assert low.texels_per_unit == pytest.approx(50.0)


def test_own_texcoord1_is_kept_unless_unwrap_is_forced(tmp_path):
    import baker

    first = baker.bake(ASSETS / "cornell_box.glb", BakeOptions(resolution=64, light_resolution=64))
    baker.write_outputs(first, tmp_path / "lm.exr", out_mesh=tmp_path / "baked.glb",
                        output=baker.OutputOptions(keep_lights=True))  # lit again below
    _, kept, _ = _layout(tmp_path / "baked.glb", resolution=64)
    assert kept.source == "TEXCOORD_1"
    _, forced, _ = _layout(tmp_path / "baked.glb", resolution=64, unwrap=True)
    assert forced.source == "xatlas" and forced.reason == "--unwrap was given"


def test_own_texcoord1_that_overlaps_itself_is_replaced(sun_file):
    # MultiUVTest's TEXCOORD_1 lays a texture over every face: not a lightmap layout.
    _, atlas, _ = _layout(real_asset("khronos_MultiUVTest/MultiUVTest.gltf"), sun_file)
    assert atlas.source == "xatlas" and "overlaps itself" in atlas.reason


def test_instances_get_charts_of_their_own(sun_file):
    scene, atlas, soup = _layout(real_asset("khronos_SimpleInstancing/SimpleInstancing.gltf"), sun_file,
                                 resolution=512)
    centres = np.array([soup.lightmap_uv[soup.instance == i].reshape(-1, 2).mean(0)
                        for i in range(len(scene.instances))])
    # 125 instances of one mesh land in 125 different places of the atlas.
    assert len(np.unique(np.round(centres, 4), axis=0)) == 125


def test_no_texel_samples_a_room_corner_edge(tmp_path):
    # On the edge where two walls meet, each wall sees the other exactly edge-on (no light),
    # while a hair inside the face the other wall fills a quarter of the view: a sample on the
    # edge is not what the texel stands for. Chart borders put texel centres there; the
    # samples must move into their faces.
    from baker.scene_builder import box, part, point_light, write_scene

    path = write_scene(tmp_path / "room.glb", [part("room", box((0, 0, 0), (2, 2, 2), inward=True))],
                       [point_light((1, 1, 1))])
    _, atlas, soup = _layout(path, resolution=128)
    texels = build_texel_gbuffer(soup, atlas.width, atlas.height)
    on_planes = (np.abs(texels.position) < 1e-9) | (np.abs(texels.position - 2) < 1e-9)
    assert on_planes.sum(axis=1).min() == 1  # every sample on its own wall ...
    assert on_planes.sum(axis=1).max() == 1  # ... and none on two at once


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="thread states are read from /proc")
def test_an_atlas_is_destroyed_only_once_its_workers_sleep():
    # xatlas's scheduler loses the destructor's wake-up of a worker on its way back to sleep,
    # and the destructor then joins it forever (baker/xatlas_atlas.py). The atlas notes its
    # workers, and closing it waits until they sleep, then destroys it (they end).
    from baker import xatlas_atlas

    made = xatlas_atlas.XatlasAtlas()
    workers = set(made._workers)
    assert workers and xatlas_atlas.wait_until_asleep(workers, timeout=5.0)
    made.close()
    assert made.atlas is None and all(xatlas_atlas._state(tid) is None for tid in workers)

    # The wait itself: a thread that runs is waited for until it sleeps, or until the timeout.
    asleep, stop_running = threading.Event(), threading.Event()
    ids = []

    def busy_then_sleep():
        ids.append(threading.get_native_id())
        while not stop_running.is_set():
            pass
        asleep.wait()

    thread = threading.Thread(target=busy_then_sleep)
    thread.start()
    while not ids:
        time.sleep(0.001)
    assert not xatlas_atlas.wait_until_asleep(ids, timeout=0.05)
    threading.Timer(0.2, stop_running.set).start()
    started = time.monotonic()
    assert xatlas_atlas.wait_until_asleep(ids, timeout=5.0)
    assert time.monotonic() - started > 0.15 and xatlas_atlas._state(ids[0]) == "S"
    asleep.set()
    thread.join()
    assert xatlas_atlas.wait_until_asleep(ids, timeout=0.05)  # an ended thread counts as asleep


def test_stress_unwrap_tells_a_finished_process_from_a_hung_one(capsys):
    # tools/stress_unwrap.py is how a change to xatlas or to xatlas_atlas.py is judged: unwraps
    # that finish are reported finished (exit 0); one that outlasts --hung-after, hung (exit 1).
    sys.path.insert(0, str(ASSETS.parent / "tools"))
    from stress_unwrap import main

    assert main(["--processes", "1", "--unwraps", "20"]) == 0
    assert "| 0 | 20 | finished |" in capsys.readouterr().out
    assert main(["--processes", "1", "--unwraps", "20", "--hung-after", "0.0001"]) == 1
    assert "| hung |" in capsys.readouterr().out
