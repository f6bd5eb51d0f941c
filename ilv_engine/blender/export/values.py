"""Plain values from Blender data: finite floats, clamped ranges, RGB triples, unit vectors, 4x4 matrices.

Every export module reads user-set numbers through these helpers, so a NaN, an out-of-range value
or a short colour falls back the same way for materials, lights, the world and the camera.
"""
from __future__ import annotations

import math

import numpy as np

EMISSION_MAX = 1e6  # upper bound of any emission, light colour or power component


def finite(value, default):
    """``float(value)``, or ``default`` when it is not a finite number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return float(default)
    return v if math.isfinite(v) else float(default)


def clamped(value, default, lo, hi):
    """:func:`finite` clamped to ``[lo, hi]``."""
    return min(max(finite(value, default), lo), hi)


def rgb(value, default, lo=0.0, hi=1.0):
    """The first three components of a colour, each :func:`clamped`; ``default`` when fewer than three."""
    vals = list(value)[:3] if value is not None else []
    if len(vals) < 3:
        return tuple(float(d) for d in default)
    return tuple(clamped(v, d, lo, hi) for v, d in zip(vals, default))


def unit(v, fallback):
    """``v`` normalised (float64), or ``fallback`` when its length is zero or not finite."""
    v = np.asarray(v, np.float64)
    n = float(np.linalg.norm(v))
    if not math.isfinite(n) or n < 1e-12:
        return np.asarray(fallback, np.float64)
    return v / n


def mat4(m):
    """A 4x4 float64 array of a ``mathutils.Matrix`` or array; ValueError for any other shape."""
    a = np.array(m, dtype=np.float64)
    if a.shape != (4, 4):
        raise ValueError(f"expected a 4x4 matrix, got shape {a.shape}")
    return a
