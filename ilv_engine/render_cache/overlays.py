"""Viewport overlays: the render cache's and the ILV cache's state as false-colour images.

* ``PRIORITY``: the priority image of the last frame (0 dark .. 1 bright; section 4.1);
* ``AGE``: the age of each pixel's point (0 just computed .. 255 evicted; empty pixels 255);
* ``WEIGHT``: the ILV weight W each point was shaded with (section 4.4; 0 dark .. 1 bright);
* ``RECORDS``: the positions of the ILV records, projected into the view, over the dimmed image.

Plain numpy (the viewport worker builds them; no matplotlib in Blender).
"""
from __future__ import annotations

import numpy as np

from ..camera import project

KINDS = ("NONE", "PRIORITY", "AGE", "WEIGHT", "RECORDS")

# a perceptually ordered ramp (close to matplotlib's viridis), linear radiance for the display shader
_RAMP = np.array([[0.267, 0.005, 0.329], [0.229, 0.322, 0.546], [0.128, 0.567, 0.551],
                  [0.369, 0.789, 0.383], [0.993, 0.906, 0.144]], np.float32)


def false_colour(values):
    """Values in [0, 1] (H, W) -> (H, W, 3) linear RGB along the ramp."""
    v = np.clip(np.nan_to_num(np.asarray(values, np.float32)), 0.0, 1.0) * (len(_RAMP) - 1)
    i = np.minimum(np.floor(v).astype(np.int64), len(_RAMP) - 2)
    t = (v - i)[..., None]
    srgb = _RAMP[i] * (1.0 - t) + _RAMP[i + 1] * t
    return (srgb ** 2.2).astype(np.float32)  # the display shader applies the view transform


def overlay_image(kind, image, frame=None, priority=None, record_positions=None, camera=None):
    """The overlay ``kind`` for the last frame; ``image`` itself for ``NONE`` (or missing data)."""
    if kind == "PRIORITY" and priority is not None:
        return false_colour(priority)
    if kind == "AGE" and frame is not None:
        return false_colour(frame.age.astype(np.float32) / 255.0)
    if kind == "WEIGHT" and frame is not None:
        return false_colour(frame.weight)
    if kind == "RECORDS" and camera is not None:
        out = 0.25 * np.asarray(image, np.float32)
        if record_positions is not None and len(record_positions):
            px, py, depth = project(camera, record_positions)
            ix, iy = np.floor(px).astype(np.int64), np.floor(py).astype(np.int64)
            H, W = out.shape[:2]
            ok = (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H) & (depth > 0)
            if frame is not None:  # only records on visible surfaces (not hidden behind others)
                z = frame.depth[np.clip(iy, 0, H - 1), np.clip(ix, 0, W - 1)]
                ok &= ~np.isfinite(z) | (depth <= z * 1.02)
            out[iy[ok], ix[ok]] = (1.0, 0.35, 0.0)
        return out
    return image
