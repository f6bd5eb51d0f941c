"""numpy form of ``ilv_engine.textures.images.lookup`` (tests only): Cycles' CPU image sampling
(``kernel/device/cpu/image.h``) written out per mode, an array of points at a time.

* the position along an axis is c * size (Closest) or c * size - 0.5 (Linear, Cubic), in float32
  as Cycles computes it; i = floor, t = the fraction;
* Closest reads pixel i; Linear pixels i, i + 1 with weights 1 - t, t; Cubic pixels i - 1 .. i + 2
  with the uniform cubic B-spline basis (1 - t)^3 / 6, (3t^3 - 6t^2 + 4) / 6,
  (-3t^3 + 3t^2 + 3t + 1) / 6, t^3 / 6;
* REPEAT: i mod size; EXTEND: clamped; MIRROR: reflected with period 2 size; CLIP: a pixel outside
  is (0, 0, 0, 0);
* 8-bit pixels are interpolated as code / 255 and then decoded: the sRGB EOTF formula for the RGB
  of an sRGB image, identity otherwise (Cycles' ``NODE_IMAGE_COMPRESS_AS_SRGB``);
* a non-finite coordinate gives (0, 0, 0, 0).
"""
from __future__ import annotations

import numpy as np


def srgb_eotf(c):
    """The sRGB electro-optical transfer function (IEC 61966-2-1), negative values to 0."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, np.maximum(c, 0.0) / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _wrap(i, size, extension):
    """(index, inside) per tap: the texel a tap reads, and whether it exists (CLIP)."""
    if extension == "REPEAT":
        return np.mod(i, size), np.ones(i.shape, bool)
    if extension == "EXTEND":
        return np.clip(i, 0, size - 1), np.ones(i.shape, bool)
    if extension == "MIRROR":
        m = np.mod(i, 2 * size)
        return np.where(m < size, m, 2 * size - 1 - m), np.ones(i.shape, bool)
    if extension == "CLIP":
        inside = (i >= 0) & (i < size)
        return np.where(inside, i, 0), inside
    raise ValueError(extension)


def _taps(c, size, interpolation):
    """(first tap index, weights (n, k)) along one axis."""
    c32 = np.asarray(c, np.float32)
    if interpolation == "Closest":
        x = c32 * np.float32(size)
        i = np.floor(x).astype(np.int64)
        return i, np.ones((len(c32), 1))
    x = c32 * np.float32(size) - np.float32(0.5)
    f = np.floor(x)
    i = f.astype(np.int64)
    t = (x - f).astype(np.float64)
    if interpolation == "Linear":
        return i, np.stack([1.0 - t, t], axis=1)
    if interpolation in ("Cubic", "Smart"):
        basis = [(1.0 - t) ** 3 / 6.0, (3 * t ** 3 - 6 * t ** 2 + 4) / 6.0, (-3 * t ** 3 + 3 * t ** 2 + 3 * t + 1) / 6.0,
                 t ** 3 / 6.0]
        return i - 1, np.stack(basis, axis=1)
    raise ValueError(interpolation)


def lookup(data, uv, interpolation="Linear", extension="REPEAT", srgb=False):
    """(n, 4) float64: image ``data`` ((H, W, 4), row 0 = bottom; uint8 codes or float linear
    values) at ``uv`` (n, 2), as the module docstring says."""
    data = np.asarray(data)
    h, w = data.shape[:2]
    values = data.astype(np.float64) / 255.0 if data.dtype == np.uint8 else data.astype(np.float64)
    uv = np.asarray(uv, np.float32)
    finite = np.isfinite(uv).all(axis=1)
    u = np.where(finite, uv[:, 0], 0.0)
    v = np.where(finite, uv[:, 1], 0.0)
    ix, wx = _taps(u, w, interpolation)
    iy, wy = _taps(v, h, interpolation)
    out = np.zeros((len(uv), 4))
    for qy in range(wy.shape[1]):
        y, in_y = _wrap(iy + qy, h, extension)
        for qx in range(wx.shape[1]):
            x, in_x = _wrap(ix + qx, w, extension)
            weight = wy[:, qy] * wx[:, qx] * (in_x & in_y)
            out += weight[:, None] * values[y, x]
    if data.dtype == np.uint8 and srgb:
        out[:, :3] = srgb_eotf(out[:, :3])
    out[~finite] = 0.0
    return out
