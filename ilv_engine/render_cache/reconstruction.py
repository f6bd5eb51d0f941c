"""The displayed image: the render cache's pixels filtered with the scene's pixel filter.

A render-cache pixel holds one point: one sample taken anywhere inside the pixel (a box
filter), or the average of the samples a still view gathered there. F12 and Cycles instead
weight their samples with the pixel filter (Blackman-Harris, 1.5 pixels, by default), which
spreads every sample over about three pixels. Without that the render cache's silhouettes
and shading edges are jagged where the reference's are soft, and after an orbit those
one-pixel-wide edges held most of the last frame's error (78 % in the top 1 % of pixels,
Cornell Box 1 at 256 x 256). The filter is applied to the image shown, never to the points.
"""
from __future__ import annotations

import numpy as np

from ..sampling import pixel_taps
from .reproject import separable_taps


def pixel_filter(image, filter_width=1.5, filter_type="BLACKMAN_HARRIS"):
    """``image`` (H, W, 3) filtered separably with the pixel filter's taps, renormalised at the border."""
    taps = pixel_taps(float(filter_width), str(filter_type))
    if len(taps) == 1:
        return image
    img = np.asarray(image, np.float32)
    H, W = img.shape[:2]
    out = separable_taps(separable_taps(img, taps, 0), taps, 1)
    ones = np.ones(max(H, W), np.float32)
    norm = np.outer(separable_taps(ones[:H], taps, 0), separable_taps(ones[:W], taps, 0))
    return out / norm[..., None]
