"""The accelerator: an Embree BVH (``embreex``) with batched, multi-threaded queries.

All queries take (n, 3) arrays. ``embreex`` releases the GIL inside ``run``, so a batch is
split into ``threads`` parts (``Tracer(threads=...)``: ``RenderSettings.threads``, Blender's
render threads setting, or the machine's cores) traced side by side, the first on the
calling thread. Callers that already trace from several threads (the F12 tiles, the
viewport's shading threads) build theirs with ``threads=1``.

Self-intersection: Embree 4 through embreex has no ``tnear``; callers offset
ray origins with :func:`offset_origin`, which moves a point along the
geometric normal by an amount scaled to the coordinates' magnitude (the
floating-point spacing of the position, as in Wächter & Binder, Ray Tracing
Gems ch. 6, in a simpler form).

Surfaces are two-sided, as in Cycles: a hit reports the geometric normal
``Ng`` of the triangle as stored; shading code flips it to face the ray.
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

_MIN_PART = 2048  # rays a thread traces at least (a batch below 4096 is faster on one thread than on two)
_POOL_LOCK = threading.Lock()
_POOL = None


def _pool():
    """The helper threads every tracer shares (they start as work comes, at most the machine's cores)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1), thread_name_prefix="ilv-trace")
        return _POOL


def shutdown():
    """Stop the tracing threads (add-on unregister); a later query starts them again."""
    global _POOL
    with _POOL_LOCK:
        pool, _POOL = _POOL, None
    if pool is not None:
        pool.shutdown(wait=True)


@dataclass
class Hits:
    """Closest hits of a batch of rays; ``prim < 0`` marks a miss."""

    t: np.ndarray      # (n,) float32, inf for misses
    prim: np.ndarray   # (n,) int32 triangle index, -1 for misses
    u: np.ndarray      # (n,) barycentric of vertex 1
    v: np.ndarray      # (n,) barycentric of vertex 2

    @property
    def hit(self):
        return self.prim >= 0


def offset_origin(points, normal, toward):
    """Move ``points`` off their surface along ``normal`` to the side of ``toward``.

    ``toward`` are directions (n, 3); the sign of dot(normal, toward) picks the side.
    """
    side = np.where(np.einsum("ij,ij->i", normal, toward) < 0, np.float32(-1.0), np.float32(1.0))
    a = np.abs(points)
    # the largest coordinate, by columns (a reduction along the short axis is several times slower)
    big = np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])
    eps = (1e-4 + 1e-5 * big).astype(np.float32)
    return (points + normal * (side * eps)[:, None]).astype(np.float32)


class Tracer:
    """Batched closest-hit and occlusion queries over a scene's triangles."""

    def __init__(self, triangles, threads=None):
        """``threads``: how many threads trace a batch (the machine's cores by default)."""
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        tris = np.ascontiguousarray(triangles, dtype=np.float32).reshape(-1, 3, 3)
        self.triangle_count = len(tris)
        self.threads = max(1, int(threads or os.cpu_count() or 1))
        self._scene = None
        self.rays_traced = 0
        self._count_lock = threading.Lock()
        if self.triangle_count:
            self._scene = rtcore_scene.EmbreeScene()
            self._mesh = TriangleMesh(self._scene, tris)

    # -- internals ---------------------------------------------------------
    def _run(self, origins, dirs, dists, query):
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(dirs, dtype=np.float32)
        n = len(o)
        with self._count_lock:
            self.rays_traced += n
        kwargs = {}
        if dists is not None:
            kwargs["dists"] = np.ascontiguousarray(dists, dtype=np.float32)
        if query == "INTERSECT":
            kwargs["output"] = 1

        def job(a, b):
            kw = {k: v[a:b] for k, v in kwargs.items() if k == "dists"}
            if "output" in kwargs:
                kw["output"] = 1
            return self._scene.run(o[a:b], d[a:b], query=query, **kw)

        parts = max(1, min(self.threads, n // _MIN_PART))
        if parts == 1:
            return [job(0, n)]
        cuts = [k * n // parts for k in range(parts + 1)]
        futures = [_pool().submit(job, a, b) for a, b in zip(cuts[1:-1], cuts[2:])]
        return [job(0, cuts[1])] + [f.result() for f in futures]

    # -- queries -----------------------------------------------------------
    def intersect(self, origins, dirs, tmax=None) -> Hits:
        """Closest hit of each ray (``dirs`` need not be unit length; ``t`` is in units of |dir|)."""
        n = len(origins)
        if self._scene is None or n == 0:
            return Hits(np.full(n, np.inf, np.float32), np.full(n, -1, np.int32),
                        np.zeros(n, np.float32), np.zeros(n, np.float32))
        parts = self._run(origins, dirs, tmax, "INTERSECT")
        prim = np.concatenate([p["primID"] for p in parts]).astype(np.int32)
        t = np.concatenate([p["tfar"] for p in parts]).astype(np.float32)
        u = np.concatenate([p["u"] for p in parts]).astype(np.float32)
        v = np.concatenate([p["v"] for p in parts]).astype(np.float32)
        miss = prim < 0
        t[miss] = np.inf
        return Hits(t, prim, u, v)

    def occluded(self, origins, dirs, tmax):
        """True where something lies on the segment origin + t*dir, 0 < t < tmax."""
        n = len(origins)
        if self._scene is None or n == 0:
            return np.zeros(n, bool)
        tmax = np.asarray(tmax, np.float32)
        finite = np.where(np.isfinite(tmax), tmax, np.float32(1e30))
        parts = self._run(origins, dirs, finite, "OCCLUDED")
        return np.concatenate(parts) >= 0
