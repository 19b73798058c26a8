"""Rays through see-through surfaces (alpha-masked, blended or transmissive materials).

embreex exposes no intersection filter, so visibility.Occluder keeps these triangles out of its
occlusion scene, and a segment its opaque triangles leave clear is traced again here, against
the see-through triangles alone: each hit multiplies the light the segment carries by
1 - opacity at the hit point (kernels/opacity.py: 0 for a cut-out texel, 1 - alpha for a blended
one), and the ray goes on from just past it, until it reaches its end, is stopped (a texel of
opacity 1) or has crossed MAX_CROSSINGS surfaces.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .kernels.opacity import OpacityArrays, opacity_points_serial

MAX_CROSSINGS = 64  # a ray through more see-through surfaces than this is taken as stopped
_STEP = 1e-6  # past a hit, in the occluder's local frame (scene size 1): float32 resolves 6e-8 there
_BATCH_RAYS = 1 << 16


class SeeThrough:
    """The see-through triangles of a scene in an Embree scene of their own, and their opacity."""

    def __init__(self, local_triangles: np.ndarray, triangle: np.ndarray, opacity: OpacityArrays):
        """local_triangles (S, 3, 3) in the occluder's local frame; triangle (S,) their soup
        indices; opacity the soup's OpacityArrays."""
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self.triangle = np.asarray(triangle, dtype=np.int64)
        self.opacity = opacity
        self.scene = rtcore_scene.EmbreeScene()
        TriangleMesh(self.scene, np.ascontiguousarray(local_triangles, dtype=np.float32))
        self.rays = 0  # rays traced here, crossings included

    def transmittance(self, start: np.ndarray, unit: np.ndarray, length: np.ndarray) -> np.ndarray:
        """(n,) float32 share of the light each segment (start, unit direction (n, 3), length
        (n,), local frame, float32) carries past the see-through surfaces it crosses."""
        passed = np.ones(len(start), dtype=np.float32)

        def batch(a):
            b = min(a + _BATCH_RAYS, len(start))
            passed[a:b], rays = self._trace(start[a:b].astype(np.float64), np.asarray(unit[a:b], dtype=np.float64),
                                            length[a:b].astype(np.float64))
            return rays

        # embreex lets go of the GIL while it traces, and the opacity kernel runs on the caller's
        # thread: batches on threads use every core.
        starts = range(0, len(start), _BATCH_RAYS)
        if len(starts) > 1:
            with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
                self.rays += sum(pool.map(batch, starts))
        elif len(start):
            self.rays += batch(0)
        return passed

    def _trace(self, origin, unit, remaining) -> tuple[np.ndarray, int]:
        """(share passed (n,) float32, rays traced) of one batch of segments."""
        passed = np.ones(len(origin))
        rays = 0
        active = np.flatnonzero(remaining > 0)
        for _ in range(MAX_CROSSINGS):
            if not len(active):
                break
            hits = self.scene.run(np.ascontiguousarray(origin[active], dtype=np.float32),
                                  np.ascontiguousarray(unit[active], dtype=np.float32),
                                  dists=np.ascontiguousarray(remaining[active], dtype=np.float32), output=1)
            rays += len(active)
            prim = np.asarray(hits["primID"])
            hit = prim >= 0
            active, prim = active[hit], prim[hit]
            if not len(active):
                break
            bary = np.stack([np.asarray(hits["u"])[hit], np.asarray(hits["v"])[hit]], axis=1).astype(np.float64)
            opacity = np.empty(len(active))
            opacity_points_serial(self.triangle[prim], bary, self.opacity, opacity)
            passed[active] *= 1.0 - opacity
            step = np.asarray(hits["tfar"], dtype=np.float64)[hit] + _STEP
            origin[active] += unit[active] * step[:, None]
            remaining[active] -= step
            keep = (passed[active] > 0) & (remaining[active] > 0)
            active = active[keep]
        else:
            passed[active] = 0.0  # crossed more surfaces than MAX_CROSSINGS: stopped
        return passed.astype(np.float32), rays
