"""Colour arithmetic of the value nodes, with Cycles' formulas in float32 (``intern/cycles/kernel/svm``
color_util.h, util/color.h, util/math_base.h): the clamps and safe division every node uses, the
colour models (HSV, HSL), the sRGB transfer functions, and the Mix blend modes (``svm_mix_*``).
"""
from __future__ import annotations

import numpy as np

F32 = np.float32


def _f(x):
    return np.asarray(x, np.float32)


def saturate(x):
    """Cycles' ``saturatef``: clamp to [0, 1] with its ternaries (NaN -> 0)."""
    x = np.where(x > 0, x, F32(0))
    return _f(np.where(x < 1, x, F32(1)))


def safe_divide(a, b):
    return _f(np.where(b != 0, a / np.where(b != 0, b, F32(1)), F32(0)))


def interp(a, b, t):
    return a + t * (b - a)


# ---- colour models (util/color.h) ----------------------------------------------------------------
def rgb_to_hsv(rgb):
    r, g, b = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    cmax = np.fmax(r, np.fmax(g, b))
    cmin = np.minimum(r, np.minimum(g, b))
    delta = cmax - cmin
    s = safe_divide(delta, cmax)
    c = (cmax[:, None] - rgb) / np.where(delta != 0, delta, F32(1))[:, None]
    h = np.where(r == cmax, c[:, 2] - c[:, 1],
                 np.where(g == cmax, 2 + c[:, 0] - c[:, 2], 4 + c[:, 1] - c[:, 0])) / F32(6)
    h = np.where(s != 0, np.where(h < 0, h + 1, h), F32(0))
    return _f(np.stack([h, s, cmax], axis=1))


def hsv_to_rgb(hsv):
    h, s, v = hsv[:, 0], hsv[:, 1], hsv[:, 2]
    h = np.where(h == 1, F32(0), h) * F32(6)
    i = np.floor(h)
    f = h - i
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    sector = [i == 0, i == 1, i == 2, i == 3, i == 4]
    rgb = np.stack([np.select(sector, [v, q, p, p, t], v), np.select(sector, [t, v, v, q, p], p),
                    np.select(sector, [p, p, t, v, v], q)], axis=1)
    return _f(np.where((s != 0)[:, None], rgb, v[:, None]))


def rgb_to_hsl(rgb):
    r, g, b = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    cmax = np.fmax(r, np.fmax(g, b))
    cmin = np.minimum(r, np.minimum(g, b))
    light = np.minimum(F32(1), (cmax + cmin) / 2)
    delta = cmax - cmin
    grey = cmax == cmin
    d = np.where(grey, F32(1), delta)
    s = d / np.where(grey, F32(1), np.where(light > 0.5, 2 - cmax - cmin, cmax + cmin))
    h = np.where(cmax == r, (g - b) / d + np.where(g < b, F32(6), F32(0)),
                 np.where(cmax == g, (b - r) / d + 2, (r - g) / d + 4))
    return _f(np.stack([np.where(grey, 0, h) / F32(6), np.where(grey, 0, s), light], axis=1))


def hsl_to_rgb(hsl):
    h, s, light = hsl[:, 0], hsl[:, 1], hsl[:, 2]
    n = np.stack([np.abs(h * 6 - 3) - 1, 2 - np.abs(h * 6 - 2), 2 - np.abs(h * 6 - 4)], axis=1)
    chroma = (1 - np.abs(2 * light - 1)) * s
    return _f((np.clip(n, 0, 1) - F32(0.5)) * chroma[:, None] + light[:, None])


# ---- sRGB (util/color.h) ----------------------------------------------------------------------------------
def srgb_to_linear(c):
    """Cycles' ``color_srgb_to_linear``."""
    c = _f(c)
    return _f(np.where(c < 0.04045, np.where(c < 0, F32(0), c * F32(1 / 12.92)),
                       np.power(np.maximum(c + F32(0.055), F32(0)) * F32(1 / 1.055), F32(2.4))))


def linear_to_srgb(c):
    """Cycles' ``color_linear_to_srgb``."""
    c = _f(c)
    return _f(np.where(c < 0.0031308, np.where(c < 0, F32(0), c * F32(12.92)),
                       F32(1.055) * np.power(np.maximum(c, F32(0)), F32(1 / 2.4)) - F32(0.055)))


def associate_srgb_codes(rgb, a):
    """Cycles' alpha association of an 8-bit sRGB image: its codes times alpha, decoded, i.e.
    ``srgb_to_linear(linear_to_srgb(rgb) * a)`` for the decoded colours ``rgb`` (n, 3) and alpha
    ``a`` (n, 1). Where a is 0 or 1 that is exactly 0 or ``rgb``; only the partly transparent
    rows go through the transfer functions."""
    out = _f(rgb * a)
    partial = np.flatnonzero((a[:, 0] > 0) & (a[:, 0] < 1))
    if len(partial):
        out[partial] = srgb_to_linear(linear_to_srgb(rgb[partial]) * a[partial])
    return out


# ---- Mix blend modes (color_util.h svm_mix_*), t (n, 1), colours (n, 3) --------------------------
def _hue(t, a, b, keep_saturation):
    hsv2 = rgb_to_hsv(b)
    hsv = rgb_to_hsv(a)
    hsv[:, 0] = hsv2[:, 0]
    if not keep_saturation:
        hsv[:, 1] = hsv2[:, 1]
    return np.where((hsv2[:, 1] != 0)[:, None], interp(a, hsv_to_rgb(hsv), t), a)


def _saturation(t, a, b):
    hsv = rgb_to_hsv(a)
    changed = hsv.copy()
    changed[:, 1] = (1 - t[:, 0]) * hsv[:, 1] + t[:, 0] * rgb_to_hsv(b)[:, 1]
    return np.where((hsv[:, 1] != 0)[:, None], hsv_to_rgb(changed), a)


def _value(t, a, b):
    hsv = rgb_to_hsv(a)
    hsv[:, 2] = (1 - t[:, 0]) * hsv[:, 2] + t[:, 0] * rgb_to_hsv(b)[:, 2]
    return hsv_to_rgb(hsv)


def _dodge(t, a, b):
    tmp = 1 - t * b
    q = a / np.where(tmp > 0, tmp, F32(1))
    return np.where(a != 0, np.where(tmp <= 0, F32(1), np.where(q > 1, F32(1), q)), a)


def _burn(t, a, b):
    tmp = (1 - t) + t * b
    q = 1 - (1 - a) / np.where(tmp > 0, tmp, F32(1))
    return np.where(tmp <= 0, F32(0), np.where(q < 0, F32(0), np.where(q > 1, F32(1), q)))


BLENDS = {
    "MIX": lambda t, a, b: interp(a, b, t),
    "ADD": lambda t, a, b: interp(a, a + b, t),
    "MULTIPLY": lambda t, a, b: interp(a, a * b, t),
    "SCREEN": lambda t, a, b: 1 - ((1 - t) + t * (1 - b)) * (1 - a),
    "OVERLAY": lambda t, a, b: np.where(a < 0.5, a * ((1 - t) + 2 * t * b),
                                        1 - ((1 - t) + 2 * t * (1 - b)) * (1 - a)),
    "SUBTRACT": lambda t, a, b: interp(a, a - b, t),
    "DIVIDE": lambda t, a, b: np.where(b != 0, (1 - t) * a + t * a / np.where(b != 0, b, F32(1)), a),
    "DIFFERENCE": lambda t, a, b: interp(a, np.abs(a - b), t),
    "EXCLUSION": lambda t, a, b: np.maximum(interp(a, a + b - 2 * a * b, t), F32(0)),
    "DARKEN": lambda t, a, b: interp(a, np.minimum(a, b), t),
    "LIGHTEN": lambda t, a, b: interp(a, np.maximum(a, b), t),
    "DODGE": _dodge,
    "BURN": _burn,
    "HUE": lambda t, a, b: _hue(t, a, b, True),
    "SATURATION": _saturation,
    "VALUE": _value,
    "COLOR": lambda t, a, b: _hue(t, a, b, False),
    "SOFT_LIGHT": lambda t, a, b: (1 - t) * a + t * ((1 - a) * b * a + a * (1 - (1 - b) * (1 - a))),
    "LINEAR_LIGHT": lambda t, a, b: a + t * (2 * b - 1),
}


def blend(ev, index, mode, t, a, b):
    """Cycles' ``svm_mix`` of colours a, b with factor t ((n,), not clamped here)."""
    fn = BLENDS.get(mode)
    if fn is None:
        ev.note(index, f"blend mode {mode!r} is not supported; using MIX")
        fn = BLENDS["MIX"]
    return _f(fn(t[:, None], a, b))
