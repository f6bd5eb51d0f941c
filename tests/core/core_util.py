"""Small scene-building helpers shared by the core tests (plain numpy, no bpy)."""
from __future__ import annotations

import time

import numpy as np

from ilv_engine.integrator import RenderContext, surface_at


def quad(center, half_u, half_v):
    """Two triangles covering the parallelogram center +- half_u +- half_v; (2, 3, 3)."""
    c, u, v = (np.asarray(a, np.float64) for a in (center, half_u, half_v))
    p00, p10, p11, p01 = c - u - v, c + u - v, c + u + v, c - u + v
    return np.array([[p00, p10, p11], [p00, p11, p01]], np.float64)


def box(lo, hi):
    """The 12 triangles of an axis-aligned box's surface."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    c, h = (lo + hi) / 2, (hi - lo) / 2
    ex, ey, ez = np.diag(h)
    faces = [quad(c + ex, ey, ez), quad(c - ex, ez, ey), quad(c + ey, ez, ex),
             quad(c - ey, ex, ez), quad(c + ez, ex, ey), quad(c - ez, ey, ex)]
    return np.concatenate(faces)


def smooth_sphere(center, radius, rings=48, segments=96):
    """A UV sphere's triangles (outward) and its smooth corner normals (the sphere's own)."""
    th = np.linspace(0, np.pi, rings + 1)
    ph = np.linspace(0, 2 * np.pi, segments + 1)
    n = np.stack([np.sin(th)[:, None] * np.cos(ph)[None], np.sin(th)[:, None] * np.sin(ph)[None],
                  np.cos(th)[:, None] * np.ones_like(ph)[None]], axis=-1)
    tris, nrm = [], []
    for i in range(rings):
        for j in range(segments):
            a, b, c, d = (i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)
            faces = ([[a, b, d]] if i > 0 else []) + ([[b, c, d]] if i < rings - 1 else [])
            for f in faces:
                nrm.append([n[k] for k in f])
                tris.append([n[k] * radius + np.asarray(center) for k in f])
    return np.array(tris), np.array(nrm)


def surface_below(ctx, points, height=0.01):
    """Surface records at ``points`` of a horizontal surface, seen from just above (wo = +Z)."""
    p = np.asarray(points, np.float32).reshape(-1, 3)
    o = p + np.array([0, 0, height], np.float32)
    d = np.tile(np.array([0, 0, -1], np.float32), (len(p), 1))
    hits = ctx.tracer.intersect(o, d)
    assert hits.hit.all()
    s = surface_at(ctx, o, d, hits)
    np.testing.assert_allclose(s.p, p, atol=1e-5)
    return s


def build(scene):
    return RenderContext.build(scene)


def mc_close(values, expected, nsig=5.0, floor=1e-6):
    """Mean of iid per-point estimates ``values`` (n,) agrees with ``expected`` within nsig standard errors."""
    values = np.asarray(values, np.float64)
    mean = values.mean()
    se = values.std(ddof=1) / np.sqrt(len(values))
    tol = nsig * se + floor * abs(expected)
    assert abs(mean - expected) <= tol, f"mean {mean:.6g} vs expected {expected:.6g} (tol {tol:.3g}, se {se:.3g})"
    return mean, se


def wait(cond, timeout=60.0):
    """Poll ``cond()`` until it holds (True) or ``timeout`` seconds pass (False): a worker thread's state."""
    t0 = time.perf_counter()
    while not cond():
        if time.perf_counter() - t0 > timeout:
            return False
        time.sleep(0.01)
    return True


# A child process that runs the cheapest kernel to compile (the render cache's error diffusion) from
# the source tree argv[1] imported under the package name argv[2], and prints its result and how many
# of its machine-code entries came from numba's cache (tests of the kernel cache, core and faults).
KERNEL_RUN = r"""
import importlib, importlib.util, os, sys
import numpy as np
root, name = sys.argv[1], sys.argv[2]
if name == "ilv_engine":
    sys.path.insert(0, root)
else:  # the same files under another package name, as Blender (bl_ext.<repo>.ilv_preview) or a test loads them
    spec = importlib.util.spec_from_file_location(name, os.path.join(root, "__init__.py"),
                                                  submodule_search_locations=[root])
    sys.modules[name] = importlib.util.module_from_spec(spec)
dither = importlib.import_module(("" if name == "ilv_engine" else name + ".") + "ilv_engine.render_cache.dither")
out = dither.error_diffusion(np.random.default_rng(0).random((16, 20)))
hits = sum(dither._diffuse_kernel.dispatcher().stats.cache_hits.values())
print("RESULT", int(out.sum()), hits)
"""
