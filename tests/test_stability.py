"""Stiff and extreme cases (issue 6's stability suite, first cases): every bake stays finite,
non-negative and physical. Agreement with the Monte Carlo reference is not asserted yet: its
noise on these scenes is not yet low enough to make a tolerance mean something."""

import dataclasses

import numpy as np
import pytest

import baker
from baker.scene_builder import box, part, point_light, quad, write_scene

SMALL = baker.BakeOptions(resolution=64, light_resolution=64)


def _room(tmp_path, lights, name="room.glb", pieces=()):
    parts = [part("room", box((0, 0, 0), (2, 2, 2), inward=True)), *pieces]
    return write_scene(tmp_path / name, parts, lights)


def _physical(result):
    assert np.all(np.isfinite(result.lightmap)) and np.all(result.lightmap >= 0)
    assert np.all(np.isfinite(result.indirect)) and np.all(result.indirect >= 0)


def test_intensities_from_1e_minus_6_to_1e9_in_one_scene(tmp_path):
    # Two lights fifteen decades apart: the bright one's light is summed without swamping the
    # dim one's where only the dim one reaches (a wall between them).
    wall = part("wall", box((0.95, 0, 0), (1.05, 2, 2)))
    path = _room(tmp_path, [point_light((0.5, 1, 1), intensity=1e-6), point_light((1.5, 1, 1), intensity=1e9)],
                 pieces=[wall])
    # Ray-traced direct shadows: at 64² light images a 1e9 cd shadow map leaks at the wall's seams.
    result = baker.bake(path, dataclasses.replace(SMALL, indirect_visibility="embree", gather="tree",
                                                  direct_shadows="embree"))
    _physical(result)
    x = result.texels.position[:, 0]
    dim_side = (x < 0.9) & (result.direct.sum(1) > 0)
    assert dim_side.sum() > 100
    assert result.direct[dim_side].sum(1).max() < 1e-4  # 1e-6 cd at about a metre: no 1e9 leaking in
    assert result.direct[x > 1.1].sum(1).max() > 1e8


def test_a_light_a_hairs_breadth_from_a_wall(tmp_path):
    path = _room(tmp_path, [point_light((1, 1, 2 - 1e-7), intensity=1.0)])
    result = baker.bake(path, SMALL)
    _physical(result)
    assert result.lightmap.max() < np.inf and result.direct.max() > 1e6  # ~1/d² of the nearest texel


def test_a_light_inside_a_closed_box_lights_nothing_outside(tmp_path):
    closed = part("closed", box((0.8, 0.8, 0.8), (1.2, 1.2, 1.2), inward=True))
    outer = part("outer", box((0.7, 0.7, 0.7), (1.3, 1.3, 1.3)))
    path = _room(tmp_path, [point_light((1, 1, 1), intensity=5.0)], pieces=[closed, outer])
    result = baker.bake(path, dataclasses.replace(SMALL, indirect_visibility="embree", gather="tree"))
    _physical(result)
    inside = np.all(np.abs(result.texels.position - 1.0) <= 0.2 + 1e-6, axis=1)  # float32 corners
    assert result.direct[inside].sum(1).max() > 0
    assert result.direct[~inside].max() == 0 and result.indirect[~inside].max() <= 1e-9 * result.indirect.max()


def test_grazing_receivers_and_coincident_faces(tmp_path):
    # A floor lit at 89.9 degrees, and a second quad lying exactly on the floor.
    floor = part("floor", quad((-2, 0, 2), (4, 0, 0), (0, 0, -4)))
    twin = part("twin", quad((-1, 0, 1), (2, 0, 0), (0, 0, -2)))
    light = point_light((0, 4 * np.tan(np.radians(0.1)), -40), intensity=1e4)
    path = write_scene(tmp_path / "graze.glb", [floor, twin], [light])
    result = baker.bake(path, SMALL)
    _physical(result)


@pytest.mark.parametrize("exponent", [0.5, 2.0, 8.0])
def test_seed_mode_exponents(tmp_path, exponent):
    path = _room(tmp_path, [point_light((1, 1.5, 1), intensity=2.0)], pieces=[part("block", box((0.5, 0, 0.5), (1, 0.5, 1)))])
    result = baker.bake(path, dataclasses.replace(SMALL, falloff="seed", exp=exponent))
    _physical(result)
    assert result.indirect.max() > 0
