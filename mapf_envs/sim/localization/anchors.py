"""Anchor layouts of the Loco Positioning System (positions in metres, world frame).

The paper's arena is a 2 x 2 x 2 m box with one anchor in each corner; Bitcraze recommends
such a box of 8 anchors (the tag positions best inside their convex hull). Any (K, 3) array
works; :func:`floor_anchors` is the degenerate layout of the error maps (all anchors in one
plane: the vertical position is poorly determined).
"""

from __future__ import annotations

import numpy as np


def corner_anchors(size=(2.0, 2.0, 2.0), origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(8, 3) m: the corners of the box ``origin + [0, size]``, ordered as anchor ids 0-7
    (floor 0-3 counter-clockwise from the origin, then the ceiling above them)."""
    sx, sy, sz = size
    ox, oy, oz = origin
    xy = [(0.0, 0.0), (sx, 0.0), (sx, sy), (0.0, sy)]
    pts = [(ox + x, oy + y, oz) for x, y in xy] + [(ox + x, oy + y, oz + sz) for x, y in xy]
    return np.array(pts, float)


def floor_anchors(size=(2.0, 2.0), origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(4, 3) m: only the four floor corners of the arena."""
    return corner_anchors((size[0], size[1], 0.0), origin)[:4]


def check_anchors(anchors) -> np.ndarray:
    """``anchors`` as a float (K, 3) array with K >= 2 and finite values, or ValueError."""
    a = np.asarray(anchors, float)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 2:
        raise ValueError(f"anchors must be a (K, 3) array with K >= 2, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("anchors must be finite")
    return a
