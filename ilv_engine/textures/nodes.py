"""The value nodes of a shader graph: each a batched function over the n shading points of an
:class:`~.graph.Evaluation`, with Cycles' SVM formulas (``intern/cycles/kernel/svm``: math_util.h,
color_util.h, mix.h, ramp.h, mapping_util.h, checker.h, fresnel.h, hsv.h, gamma.h, invert.h,
sepcomb_*.h) in float32 as Cycles computes them; the colour arithmetic they share (colour models,
sRGB, the Mix blend modes) is :mod:`.color`.

Every evaluator is ``f(ev, index, node) -> {output identifier: (kind, array)}`` (an array may be a
zero-argument callable, computed only when read). :data:`NODES` is the dispatch table
``graph.py`` uses. Unsupported modes give one message and Blender's nearest behaviour.
"""
from __future__ import annotations

import numpy as np

from .color import (F32, _f, associate_srgb_codes, blend, hsl_to_rgb, hsv_to_rgb, rgb_to_hsl, rgb_to_hsv, safe_divide,
                    saturate)
from .color import BLENDS  # noqa: F401  (the blend modes, read here by callers of the node table)

FLT_EPSILON = F32(np.finfo(np.float32).eps)
MISSING_RGBA = (1.0, 0.0, 1.0, 1.0)  # Cycles' colour of a missing image


def _mix(ev, i, node):
    """ShaderNodeMix: FLOAT / VECTOR (UNIFORM or NON_UNIFORM factor) / RGBA with every blend mode."""
    props = node.props
    clamp = bool(props.get("clamp_factor", True))
    data_type = props.get("data_type", "FLOAT")
    if data_type == "VECTOR" and props.get("factor_mode", "UNIFORM") == "NON_UNIFORM":
        t = ev.input(i, "Factor_Vector", "vector", (0.5, 0.5, 0.5))
        t = saturate(t) if clamp else t
        a, b = ev.input(i, "A_Vector", "vector", (0.0, 0.0, 0.0)), ev.input(i, "B_Vector", "vector", (0.0, 0.0, 0.0))
        return {"Result_Vector": ("vector", a * (1 - t) + b * t)}
    t = ev.input(i, "Factor_Float", "float", 0.5)
    t = saturate(t) if clamp else t
    if data_type == "VECTOR":
        a, b = ev.input(i, "A_Vector", "vector", (0.0, 0.0, 0.0)), ev.input(i, "B_Vector", "vector", (0.0, 0.0, 0.0))
        return {"Result_Vector": ("vector", a * (1 - t[:, None]) + b * t[:, None])}
    if data_type == "RGBA":
        a = ev.input(i, "A_Color", "color", (0.5, 0.5, 0.5, 1.0))
        b = ev.input(i, "B_Color", "color", (0.5, 0.5, 0.5, 1.0))
        out = blend(ev, i, props.get("blend_type", "MIX"), t, a, b)
        return {"Result_Color": ("color", saturate(out) if props.get("clamp_result", False) else out)}
    if data_type != "FLOAT":
        ev.note(i, f"data type {data_type!r} is not supported; using FLOAT")
    a, b = ev.input(i, "A_Float", "float", 0.0), ev.input(i, "B_Float", "float", 0.0)
    return {"Result_Float": ("float", a * (1 - t) + b * t)}


def _mix_rgb(ev, i, node):
    """The legacy MixRGB node: factor always clamped (svm_mix_clamped_factor), use_clamp on the result."""
    t = saturate(ev.input(i, "Fac", "float", 0.5))
    out = blend(ev, i, node.props.get("blend_type", "MIX"), t,
                ev.input(i, "Color1", "color", (0.5, 0.5, 0.5, 1.0)),
                ev.input(i, "Color2", "color", (0.5, 0.5, 0.5, 1.0)))
    return {"Color": ("color", saturate(out) if node.props.get("use_clamp", False) else out)}


# ---- Math (math_util.h svm_math, util/math_base.h safe_*) ------------------------------------------
def _smooth_min(a, b, k):
    h = np.maximum(k - np.abs(a - b), F32(0)) / np.where(k != 0, k, F32(1))
    return np.where(k != 0, np.fmin(a, b) - h * h * h * k * F32(1 / 6), np.fmin(a, b))


def _wrap(value, hi, lo):
    span = hi - lo
    return np.where(span != 0, value - span * np.floor((value - lo) / np.where(span != 0, span, F32(1))), lo)


def _pingpong(a, b):
    x = (a - b) / np.where(b != 0, b * 2, F32(1))
    return np.where(b != 0, np.abs((x - np.floor(x)) * b * 2 - b), F32(0))


MATH = {
    "ADD": lambda a, b, c: a + b,
    "SUBTRACT": lambda a, b, c: a - b,
    "MULTIPLY": lambda a, b, c: a * b,
    "DIVIDE": lambda a, b, c: safe_divide(a, b),
    "MULTIPLY_ADD": lambda a, b, c: a * b + c,
    "POWER": lambda a, b, c: np.where((a < 0) & (b != np.trunc(b)), F32(0), np.power(a, b)),
    "LOGARITHM": lambda a, b, c: np.where((a > 0) & (b > 0), safe_divide(np.log(a), np.log(b)), F32(0)),
    "SQRT": lambda a, b, c: np.sqrt(np.where(a > 0, a, F32(0))),
    "INVERSE_SQRT": lambda a, b, c: np.where(a > 0, 1 / np.sqrt(np.where(a > 0, a, F32(1))), F32(0)),
    "ABSOLUTE": lambda a, b, c: np.abs(a),
    "EXPONENT": lambda a, b, c: np.exp(a),
    "MINIMUM": lambda a, b, c: np.fmin(a, b),
    "MAXIMUM": lambda a, b, c: np.fmax(a, b),
    "LESS_THAN": lambda a, b, c: (a < b).astype(F32),
    "GREATER_THAN": lambda a, b, c: (a > b).astype(F32),
    "SIGN": lambda a, b, c: np.where(a == 0, F32(0), np.where(a < 0, F32(-1), F32(1))),
    "COMPARE": lambda a, b, c: ((a == b) | (np.abs(a - b) <= np.fmax(c, FLT_EPSILON))).astype(F32),
    "SMOOTH_MIN": _smooth_min,
    "SMOOTH_MAX": lambda a, b, c: -_smooth_min(-a, -b, c),
    "ROUND": lambda a, b, c: np.floor(a + F32(0.5)),
    "FLOOR": lambda a, b, c: np.floor(a),
    "CEIL": lambda a, b, c: np.ceil(a),
    "TRUNC": lambda a, b, c: np.where(a >= 0, np.floor(a), np.ceil(a)),
    "FRACT": lambda a, b, c: a - np.floor(a),
    "MODULO": lambda a, b, c: np.where(b != 0, np.fmod(a, np.where(b != 0, b, F32(1))), F32(0)),
    "FLOORED_MODULO": lambda a, b, c: np.where(b != 0, a - np.floor(safe_divide(a, b)) * b, F32(0)),
    "WRAP": _wrap,
    "SNAP": lambda a, b, c: np.floor(safe_divide(a, b)) * b,
    "PINGPONG": lambda a, b, c: _pingpong(a, b),
    "SINE": lambda a, b, c: np.sin(a),
    "COSINE": lambda a, b, c: np.cos(a),
    "TANGENT": lambda a, b, c: np.tan(a),
    "ARCSINE": lambda a, b, c: np.arcsin(np.clip(a, -1, 1)),
    "ARCCOSINE": lambda a, b, c: np.arccos(np.clip(a, -1, 1)),
    "ARCTANGENT": lambda a, b, c: np.arctan(a),
    "ARCTAN2": lambda a, b, c: np.where((a == 0) & (b == 0), F32(0), np.arctan2(a, b)),
    "SINH": lambda a, b, c: np.sinh(a),
    "COSH": lambda a, b, c: np.cosh(a),
    "TANH": lambda a, b, c: np.tanh(a),
    "RADIANS": lambda a, b, c: a * F32(np.float32(np.pi) / np.float32(180)),
    "DEGREES": lambda a, b, c: a * F32(np.float32(180) / np.float32(np.pi)),
}


def _math(ev, i, node):
    op = node.props.get("operation", "ADD")
    fn = MATH.get(op)
    if fn is None:
        ev.note(i, f"operation {op!r} is not supported; using ADD")
        fn = MATH["ADD"]
    a, b, c = (ev.input(i, k, "float", 0.5) for k in ("Value", "Value_001", "Value_002"))
    out = _f(fn(a, b, c))
    return {"Value": ("float", saturate(out) if node.props.get("use_clamp", False) else out)}


# ---- ColorRamp (BKE_colorband_evaluate baked into Cycles' 257-entry table, ramp.h lookup) -----------
RAMP_TABLE_SIZE = 256
_BSPLINE = lambda t: (-F32(1 / 6) * t**3 + F32(0.5) * t**2 - F32(0.5) * t + F32(1 / 6),  # noqa: E731
                      F32(0.5) * t**3 - t**2 + F32(2 / 3), -F32(0.5) * t**3 + F32(0.5) * t**2 + F32(0.5) * t + F32(1 / 6),
                      F32(1 / 6) * t**3)
_CARDINAL = lambda t, fc=F32(0.71): (-fc * t**3 + 2 * fc * t**2 - fc * t,  # noqa: E731
                                     (2 - fc) * t**3 + (fc - 3) * t**2 + 1,
                                     (fc - 2) * t**3 + (3 - 2 * fc) * t**2 + fc * t, fc * t**3 - fc * t**2)


def colorband(positions, colors, interpolation, x):
    """Blender's ``BKE_colorband_evaluate`` (RGB colour mode) at positions ``x``: (m, 4) rgba."""
    pos = _f(positions)
    order = np.argsort(pos, kind="stable")
    pos, col = pos[order], _f(colors).reshape(-1, 4)[order]
    x = _f(x)
    tot = len(pos)
    if tot == 1:
        return np.repeat(col[:1], len(x), axis=0)
    a = np.searchsorted(pos, x, side="right")          # the first stop with pos > x
    right = col[np.minimum(a, tot - 1)]
    left = col[np.maximum(a - 1, 0)]
    right_pos = np.where(a < tot, pos[np.minimum(a, tot - 1)], F32(1))
    left_pos = np.where(a > 0, pos[np.maximum(a - 1, 0)], F32(0))
    if interpolation == "CONSTANT":
        return _f(np.where((x <= pos[0])[:, None], col[:1], left))
    span = left_pos - right_pos
    fac = np.where(span != 0, (x - right_pos) / np.where(span != 0, span, F32(1)),
                   np.where(a != tot, F32(0), F32(1)))
    if interpolation in ("B_SPLINE", "CARDINAL"):
        after = col[np.where(a >= tot - 1, np.minimum(a, tot - 1), np.minimum(a + 1, tot - 1))]
        before = col[np.where(a < 2, np.maximum(a - 1, 0), a - 2)]
        w = (_BSPLINE if interpolation == "B_SPLINE" else _CARDINAL)(np.clip(fac, 0, 1)[:, None])
        return _f(np.clip(w[3] * before + w[2] * left + w[1] * right + w[0] * after, 0, 1))
    if interpolation == "EASE":
        fac = 3 * fac * fac - 2 * fac * fac * fac
    out = (1 - fac)[:, None] * right + fac[:, None] * left
    ends = (x <= pos[0])[:, None], (a == tot)[:, None]
    return _f(np.where(ends[0], col[:1], np.where(ends[1], col[-1:], out)))


def _ramp(ev, i, node):
    ramp = node.props.get("ramp") or {}
    positions, colors = list(ramp.get("positions", ())), list(ramp.get("colors", ()))
    mode = ramp.get("interpolation", "LINEAR")
    if mode not in ("LINEAR", "CONSTANT", "EASE", "CARDINAL", "B_SPLINE"):
        ev.note(i, f"interpolation {mode!r} is not supported; using LINEAR")
        mode = "LINEAR"
    if ramp.get("color_mode", "RGB") != "RGB":
        ev.note(i, f"colour mode {ramp.get('color_mode')!r} is not supported; blending in RGB")
        mode = "LINEAR"  # Blender blends HSV / HSL linearly whatever the interpolation
    if not positions or len(colors) != len(positions):
        ev.note(i, "has no colour stops; using black")
        positions, colors = [0.0], [[0.0, 0.0, 0.0, 1.0]]
    table = colorband(positions, colors, mode, np.arange(RAMP_TABLE_SIZE + 1, dtype=F32) / F32(RAMP_TABLE_SIZE))
    f = saturate(ev.input(i, "Fac", "float", 0.5)) * F32(RAMP_TABLE_SIZE)
    k = np.clip(f.astype(np.int64), 0, RAMP_TABLE_SIZE)
    t = (f - k)[:, None]
    rgba = table[k]
    if mode != "CONSTANT":
        rgba = np.where(t > 0, (1 - t) * rgba + t * table[np.minimum(k + 1, RAMP_TABLE_SIZE)], rgba)
    return {"Color": ("color", _f(rgba[:, :3])), "Alpha": ("float", _f(rgba[:, 3]))}


# ---- colour adjustments ---------------------------------------------------------------------------
def _invert(ev, i, node):
    fac = ev.input(i, "Fac", "float", 1.0)[:, None]
    color = ev.input(i, "Color", "color", (0.0, 0.0, 0.0, 1.0))
    return {"Color": ("color", fac * (1 - color) + (1 - fac) * color)}


def _gamma(ev, i, node):
    color = ev.input(i, "Color", "color", (1.0, 1.0, 1.0, 1.0))
    gamma = ev.input(i, "Gamma", "float", 1.0)[:, None]
    out = np.where(color > 0, np.power(np.where(color > 0, color, F32(1)), gamma), color)
    return {"Color": ("color", _f(np.where(gamma == 0, F32(1), out)))}


def _hue_sat(ev, i, node):
    color = ev.input(i, "Color", "color", (0.8, 0.8, 0.8, 1.0))
    fac = ev.input(i, "Fac", "float", 1.0)[:, None]
    hsv = rgb_to_hsv(color)
    h = hsv[:, 0] + ev.input(i, "Hue", "float", 0.5) + F32(0.5)
    hsv[:, 0] = h - np.floor(h)
    hsv[:, 1] = saturate(hsv[:, 1] * ev.input(i, "Saturation", "float", 1.0))
    hsv[:, 2] *= ev.input(i, "Value", "float", 1.0)
    out = fac * hsv_to_rgb(hsv) + (1 - fac) * color
    return {"Color": ("color", _f(np.maximum(out, F32(0))))}


_SEPARATE = {"RGB": lambda c: c, "HSV": rgb_to_hsv, "HSL": rgb_to_hsl}
_COMBINE = {"RGB": lambda c: c, "HSV": hsv_to_rgb, "HSL": hsl_to_rgb}


def _color_mode(ev, i, node, table):
    mode = node.props.get("mode", "RGB")
    if mode not in table:
        ev.note(i, f"mode {mode!r} is not supported; using RGB")
        mode = "RGB"
    return table[mode]


def _separate_color(ev, i, node):
    c = _color_mode(ev, i, node, _SEPARATE)(ev.input(i, "Color", "color", (0.8, 0.8, 0.8, 1.0)))
    return {"Red": ("float", c[:, 0]), "Green": ("float", c[:, 1]), "Blue": ("float", c[:, 2])}


def _combine_color(ev, i, node):
    c = np.stack([ev.input(i, k, "float", 0.0) for k in ("Red", "Green", "Blue")], axis=1)
    return {"Color": ("color", _f(_color_mode(ev, i, node, _COMBINE)(_f(c))))}


def _separate_xyz(ev, i, node):
    v = ev.input(i, "Vector", "vector", (0.0, 0.0, 0.0))
    return {"X": ("float", v[:, 0]), "Y": ("float", v[:, 1]), "Z": ("float", v[:, 2])}


def _combine_xyz(ev, i, node):
    return {"Vector": ("vector", _f(np.stack([ev.input(i, k, "float", 0.0) for k in "XYZ"], axis=1)))}


def _constant(prop, kind, default):
    def evaluate(ev, i, node):
        if prop not in node.props:
            ev.note(i, f"has no {prop!r} setting; using Blender's default")
        return {("Color" if kind == "color" else "Value"): (kind, ev.value(node.props.get(prop, default), kind))}
    return evaluate


# ---- vectors and coordinates ----------------------------------------------------------------------
def euler_to_matrix(euler):
    """(n, 3, 3) rotations of Cycles' ``euler_to_transform`` (Euler XYZ: Rz @ Ry @ Rx)."""
    cx, cy, cz = np.cos(euler).T
    sx, sy, sz = np.sin(euler).T
    rows = [[cy * cz, sy * sx * cz - cx * sz, sy * cx * cz + sx * sz],
            [cy * sz, sy * sx * sz + cx * cz, sy * cx * sz - sx * cz],
            [-sy, cy * sx, cy * cx]]
    return _f(np.stack([np.stack(r, axis=1) for r in rows], axis=1))


def _mapping(ev, i, node):
    v = ev.input(i, "Vector", "vector", (0.0, 0.0, 0.0))
    loc = ev.input(i, "Location", "vector", (0.0, 0.0, 0.0))
    scale = ev.input(i, "Scale", "vector", (1.0, 1.0, 1.0))
    if isinstance(node.inputs.get("Rotation"), (int, float, tuple, list, type(None))):  # one matrix
        euler = np.asarray(node.inputs.get("Rotation", (0.0, 0.0, 0.0)), np.float32).reshape(-1)
        r = euler_to_matrix(np.broadcast_to(euler, 3)[None] if euler.size == 1 else euler[None, :3])[0]
        turn, back = (lambda w: w @ r.T), (lambda w: w @ r)
    else:
        rot = euler_to_matrix(ev.input(i, "Rotation", "vector"))
        turn, back = (lambda w: np.einsum("nij,nj->ni", rot, w)), (lambda w: np.einsum("nji,nj->ni", rot, w))
    kind = node.props.get("vector_type", "POINT")
    if kind == "TEXTURE":
        out = safe_divide(back(v - loc), scale)
    elif kind == "VECTOR":
        out = turn(v * scale)
    elif kind == "NORMAL":
        out = turn(safe_divide(v, scale))
        length = np.sqrt((out * out).sum(axis=1, keepdims=True))
        out = np.where(length != 0, out / np.where(length != 0, length, F32(1)), out)
    else:
        if kind != "POINT":
            ev.note(i, f"vector type {kind!r} is not supported; using POINT")
        out = turn(v * scale) + loc
    return {"Vector": ("vector", _f(out))}


def _tex_coord(ev, i, node):
    outs = {"Generated": ("vector", lambda: ev.attribute(i, "generated", 3)),
            "Object": ("vector", lambda: ev.attribute(i, "object", 3)),
            "UV": ("vector", lambda: ev.attribute(i, node.props.get("uv"), 3))}

    def unsupported(name):
        def zeros():
            ev.note(i, f"output {name!r} is not supported; using zeros")
            return np.zeros((ev.n, 3), np.float32)
        return zeros
    for name in ("Normal", "Camera", "Window", "Reflection"):
        outs[name] = ("vector", unsupported(name))
    return outs


def _uv_map(ev, i, node):
    return {"UV": ("vector", ev.attribute(i, node.props.get("uv"), 3))}


# ---- textures -----------------------------------------------------------------------------------
def _checker(ev, i, node):
    p = ev.input(i, "Vector", "vector", None) * ev.input(i, "Scale", "float", 5.0)[:, None]
    p = (p + F32(0.000001)) * F32(0.999999)
    odd = np.abs(np.floor(p).astype(np.int64)) % 2
    fac = ((odd[:, 0] == odd[:, 1]).astype(np.int64) == odd[:, 2]).astype(F32)
    c1 = ev.input(i, "Color1", "color", (0.8, 0.8, 0.8, 1.0))
    c2 = ev.input(i, "Color2", "color", (0.2, 0.2, 0.2, 1.0))
    return {"Color": ("color", np.where((fac == 1)[:, None], c1, c2)), "Fac": ("float", fac)}


def _tex_image(ev, i, node):
    """Image Texture (FLAT projection) with Cycles' alpha handling: the Color output is associated
    (colour times alpha; for 8-bit sRGB images the codes are multiplied, as Cycles' loader does)
    unless the Alpha output is linked, then straight; CHANNEL_PACKED (and data) images keep their
    stored colour; alpha mode NONE ignores alpha."""
    props = node.props
    images = ev.inputs.images
    index = props.get("image")
    tex = images[index] if isinstance(index, int) and 0 <= index < len(images) else None
    if props.get("projection", "FLAT") != "FLAT":
        ev.note(i, f"projection {props.get('projection')!r} is not supported; using FLAT")
    if tex is None:
        ev.note(i, "has no image; using Cycles' pink")
        rgba = np.broadcast_to(_f(MISSING_RGBA), (ev.n, 4))
    elif ev.image_means:
        rgba = np.broadcast_to(_f(tex.mean), (ev.n, 4))
    else:
        from .images import lookup  # noqa: PLC0415 (images imports numba kernels: load on first use)
        interpolation, extension = props.get("interpolation", "Linear"), props.get("extension", "REPEAT")
        if interpolation not in ("Linear", "Closest", "Cubic", "Smart"):
            ev.note(i, f"interpolation {interpolation!r} is not supported; using Linear")
            interpolation = "Linear"
        if extension not in ("REPEAT", "EXTEND", "CLIP", "MIRROR"):
            ev.note(i, f"extension {extension!r} is not supported; using REPEAT")
            extension = "REPEAT"
        uv = np.ascontiguousarray(ev.input(i, "Vector", "vector", None)[:, :2])
        rgba = lookup(tex, uv, interpolation, extension)
    rgb, alpha = _f(rgba[:, :3]), _f(rgba[:, 3])
    mode = props.get("alpha_mode", "STRAIGHT")
    if mode == "NONE":
        return {"Color": ("color", rgb), "Alpha": ("float", np.ones(ev.n, np.float32))}
    if mode != "CHANNEL_PACKED":
        a = alpha[:, None]
        if getattr(tex, "premultiplied", False):
            associated = rgb
            partial = (a != 0) & (a != 1)
            straight = np.where(partial, rgb / np.where(partial, a, F32(1)), rgb)
        elif _srgb_bytes(tex):  # Cycles associates 8-bit sRGB codes before decoding them
            associated, straight = associate_srgb_codes(rgb, a), rgb
        else:
            associated, straight = rgb * a, rgb
        # the Color output is unassociated (color_unpremultiply) only when the Alpha output is used
        rgb = np.where(a == 0, associated, straight) if ev.is_linked(i, "Alpha") else associated
    return {"Color": ("color", _f(rgb)), "Alpha": ("float", alpha)}


def _srgb_bytes(tex):
    """Whether ``tex`` holds 8-bit codes decoded as sRGB (its colour table differs from alpha's)."""
    lut = getattr(tex, "lut", None)
    return lut is not None and lut[0, 128] != lut[3, 128]


# ---- view-dependent factors (fresnel.h; closure/bsdf_util.h fresnel_dielectric_cos) ------------------
def fresnel_dielectric_cos(cosi, eta):
    c = np.abs(cosi)
    g = eta * eta - 1 + c * c
    root = np.sqrt(np.where(g > 0, g, F32(1)))
    a = (root - c) / (root + c)
    b = (c * (root + c) - 1) / (c * (root - c) + 1)
    return _f(np.where(g > 0, F32(0.5) * a * a * (1 + b * b), F32(1)))


def _facing_cos(ev, i):
    normal = ev.input(i, "Normal", "vector", None)
    return _f((np.asarray(ev.inputs.wo, np.float32) * normal).sum(axis=1))


def _backfacing(ev):
    back = ev.inputs.backfacing
    return np.zeros(ev.n, bool) if back is None else np.asarray(back, bool)


def _fresnel(ev, i, node):
    eta = np.maximum(ev.input(i, "IOR", "float", 1.5), F32(1e-5))
    eta = np.where(_backfacing(ev), 1 / eta, eta)
    return {"Fac": ("float", fresnel_dielectric_cos(_facing_cos(ev, i), eta))}


def _layer_weight(ev, i, node):
    blend_in = ev.input(i, "Blend", "float", 0.5)
    cos = _facing_cos(ev, i)
    eta = np.maximum(1 - blend_in, F32(1e-5))
    eta = np.where(_backfacing(ev), eta, 1 / eta)
    b = np.clip(blend_in, 0, 1 - F32(1e-5))
    exponent = np.where(b < 0.5, 2 * b, F32(0.5) / (1 - b))
    f = np.abs(cos)
    facing = 1 - np.where(blend_in != 0.5, np.power(f, exponent), f)
    return {"Fresnel": ("float", fresnel_dielectric_cos(cos, eta)), "Facing": ("float", _f(facing))}


#: node type -> evaluator (graph.py's dispatch table of value nodes)
NODES = {
    "TEX_IMAGE": _tex_image, "TEX_COORD": _tex_coord, "UVMAP": _uv_map, "MAPPING": _mapping,
    "MIX": _mix, "MIX_RGB": _mix_rgb, "VALTORGB": _ramp, "MATH": _math, "INVERT": _invert,
    "GAMMA": _gamma, "HUE_SAT": _hue_sat, "SEPARATE_COLOR": _separate_color,
    "COMBINE_COLOR": _combine_color, "SEPXYZ": _separate_xyz, "COMBXYZ": _combine_xyz,
    "RGB": _constant("color", "color", (0.5, 0.5, 0.5, 1.0)), "VALUE": _constant("value", "float", 0.5),
    "TEX_CHECKER": _checker, "FRESNEL": _fresnel, "LAYER_WEIGHT": _layer_weight,
}
