"""Feet and the support polygon of the G1: sole points, convex hulls, COM margins.

The sole points are the bottoms of the four foot spheres of
`robots.g1_dex3.model.COLLISION_PRIMITIVES` (heel and toe, inner and outer), so
the planner, the metrics and the simulator agree on where the feet touch.
"""

from __future__ import annotations

import functools

import numpy as np

from robots.g1_dex3.model import COLLISION_PRIMITIVES
from wbm.math import quat_to_matrix


@functools.lru_cache(maxsize=1)
def _sole_points_local() -> tuple:
    return tuple(
        (p.pos[0], p.pos[1], p.pos[2] - p.size[0])
        for p in COLLISION_PRIMITIVES
        if p.link == "ankle_roll_link" and p.shape == "sphere"
    )


def foot_sole_points_local() -> np.ndarray:
    """(4, 3) sole contact points of the left foot in `left_ankle_roll_link`
    (bottoms of the model's foot spheres); the right foot is the mirror in y."""
    pts = _sole_points_local()
    if len(pts) != 4:
        raise RuntimeError(f"expected 4 foot spheres in robots.g1_dex3.model.COLLISION_PRIMITIVES, found {len(pts)}")
    return np.array(pts, dtype=np.float64)


def foot_sole_points_w(foot_pos_w: np.ndarray, foot_quat_w: np.ndarray) -> np.ndarray:
    """Sole points `(..., 2, 4, 3)` in the world of feet at `foot_pos_w (..., 2, 3)`,
    `foot_quat_w (..., 2, 4)` (left, right `*_ankle_roll_link` frames)."""
    local = foot_sole_points_local()  # (4, 3)
    local = np.stack([local, local * np.array([1.0, -1.0, 1.0])])  # (2, 4, 3)
    rot = np.asarray(quat_to_matrix(np.asarray(foot_quat_w, dtype=np.float64)))  # (..., 2, 3, 3)
    return np.asarray(foot_pos_w)[..., None, :] + np.einsum("...ij,...pj->...pi", rot, local)


def convex_hull_clockwise(points_xy: np.ndarray) -> np.ndarray:
    """Convex hull `(H, 2)` of `points_xy (N, 2)` in **clockwise** order (placo
    rejects counter-clockwise polygons as infeasible)."""
    pts = sorted({(float(x), float(y)) for x, y in np.asarray(points_xy)})
    if len(pts) < 3:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:  # Andrew's monotone chain: counter-clockwise
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    ccw = lower[:-1] + upper[:-1]
    return np.array(ccw[::-1])


def signed_distance_to_polygon(point_xy: np.ndarray, polygon_cw: np.ndarray) -> np.ndarray:
    """Signed distance (m) of `point_xy (..., 2)` to a convex clockwise polygon
    `(H, 2)`: positive inside, negative outside (the largest edge violation)."""
    p = np.asarray(point_xy, dtype=np.float64)
    a = polygon_cw
    b = np.roll(polygon_cw, -1, axis=0)
    edge = b - a  # (H, 2)
    # For a clockwise polygon the interior lies to the right of each edge.
    normal_in = np.stack([edge[:, 1], -edge[:, 0]], axis=-1) / np.linalg.norm(edge, axis=-1, keepdims=True)
    d = np.einsum("...hk,hk->...h", p[..., None, :] - a, normal_in)
    return d.min(axis=-1)


def support_polygon_w(sole_points_w: np.ndarray, grounded: np.ndarray) -> np.ndarray | None:
    """Clockwise support polygon `(H, 2)` of the grounded sole points.

    sole_points_w (2, 4, 3) of one frame, grounded (2, 4) bool per point; None
    when fewer than three points touch (no area to balance on).
    """
    pts = np.asarray(sole_points_w)[np.asarray(grounded)]
    if len(pts) < 3:
        return None
    hull = convex_hull_clockwise(pts[:, :2])
    return hull if len(hull) >= 3 else None
