"""glTF node transforms: a node's `matrix` or its translation / rotation / scale."""

from __future__ import annotations

import math

import numpy as np

from .errors import SceneError


def quaternion_matrix(q) -> np.ndarray:
    """(3, 3) rotation of the unit quaternion q = (x, y, z, w), glTF's order."""
    x, y, z, w = (float(c) for c in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError("zero or non-finite quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def trs_matrix(translation=(0, 0, 0), rotation=(0, 0, 0, 1), scale=(1, 1, 1)) -> np.ndarray:
    """(4, 4) T * R * S, the order glTF composes a node's local transform in."""
    m = np.eye(4)
    m[:3, :3] = quaternion_matrix(rotation) * np.asarray(scale, dtype=np.float64)[None, :]
    m[:3, 3] = translation
    return m


def node_local_matrix(node: dict, where: str) -> np.ndarray:
    """(4, 4) float64 parent_from_node of a glTF node (column-major `matrix`, or TRS)."""
    try:
        if "matrix" in node:
            values = np.asarray(node["matrix"], dtype=np.float64)
            if values.shape != (16,):
                raise ValueError("matrix must have 16 numbers")
            m = values.reshape(4, 4).T  # glTF stores column-major
        else:
            m = trs_matrix(
                node.get("translation", (0, 0, 0)),
                node.get("rotation", (0, 0, 0, 1)),
                node.get("scale", (1, 1, 1)),
            )
    except (ValueError, TypeError) as exc:
        raise SceneError(f"{where}: bad transform ({exc})") from None
    if not np.all(np.isfinite(m)):
        raise SceneError(f"{where}: transform holds NaN or Inf")
    return m


def frame_around(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(up, right): two unit vectors orthonormal to the unit `axis` and to each other."""
    helper = np.array([0.0, 1.0, 0.0]) if abs(axis[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = np.cross(helper, axis)
    right /= np.linalg.norm(right)
    return np.cross(axis, right), right
