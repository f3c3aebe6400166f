"""Plane geometry shared by features, metrics and drawing (numpy, float64)."""

from __future__ import annotations

import numpy as np


def wrap_angle(a):
    """Radians to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


#: m/s: an object slower than this keeps the heading it has now instead of its velocity's
MOVING_SPEED = 0.5


def heading_along(velocity: np.ndarray, still) -> np.ndarray:
    """(...) the heading of ``velocity`` (..., 2) where its speed exceeds MOVING_SPEED, else
    ``still`` (broadcast: the object's heading now)."""
    v = np.asarray(velocity, np.float64)
    return np.where(np.hypot(v[..., 0], v[..., 1]) > MOVING_SPEED, np.arctan2(v[..., 1], v[..., 0]), still)


def box_corners(xy, heading, length, width) -> np.ndarray:
    """(..., 4, 2) corners of oriented boxes centred at ``xy`` (..., 2), counter-clockwise
    from the front left: front left, rear left, rear right, front right."""
    heading = np.asarray(heading, np.float64)
    c, s = np.cos(heading), np.sin(heading)
    dx = np.stack([c, s], -1) * (np.asarray(length, np.float64) / 2)[..., None]
    dy = np.stack([-s, c], -1) * (np.asarray(width, np.float64) / 2)[..., None]
    xy = np.asarray(xy, np.float64)
    return np.stack([xy + dx + dy, xy - dx + dy, xy - dx - dy, xy + dx - dy], -2)


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating-axis test of convex quads a, b (..., 4, 2) -> (...,) bool."""
    def axes(p):
        e = np.roll(p, -1, axis=-2) - p
        return np.stack([-e[..., 1], e[..., 0]], -1)  # (..., 4, 2) edge normals

    ax = np.concatenate([axes(a), axes(b)], -2)  # (..., 8, 2)
    pa = np.einsum("...kd,...pd->...kp", ax, a)
    pb = np.einsum("...kd,...pd->...kp", ax, b)
    separated = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
    return ~separated.any(-1)
