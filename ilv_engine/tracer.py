"""The accelerator: an Embree BVH (``embreex``) with batched, multi-threaded queries.

All queries take (n, 3) arrays. ``embreex`` releases the GIL inside ``run``, so a batch is
split into ``threads`` parts (``Tracer(threads=...)``: ``RenderSettings.threads``, Blender's
render threads setting, or the machine's cores) traced side by side, the first on the
calling thread. Callers that already trace from several threads (the F12 tiles, the
viewport's shading threads) build theirs with ``threads=1``.

Self-intersection: Embree 4 through embreex has no ``tnear``; callers offset
ray origins with :func:`offset_origin` (compiled kernels with :func:`offset_distance`), which
moves a point along the geometric normal by an amount scaled to the floating-point spacing of the
position (as in Wächter & Binder, Ray Tracing Gems ch. 6, in a simpler form): 16-32 float32 steps
of the coordinates *along the normal* (far from the origin a floor at z = 0 keeps a small offset
while its x is 1e6) plus a little of the largest coordinate (the error of the hit distance).

Surfaces are two-sided, as in Cycles: a hit reports the geometric normal
``Ng`` of the triangle as stored; shading code flips it to face the ray.
"""
from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from . import jit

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


# A ray leaving a surface starts this far off it, along the geometric normal (``offset_distance``):
OFFSET_ABSOLUTE = np.float32(1e-4)         # metres (the hit distance's error on scenes of a few metres)
OFFSET_ALONG_NORMAL = np.float32(2.0 ** -19)  # x sum |n_c p_c|: 16-32 float32 steps of the coordinates
                                              # across the surface (a step is 2^-24-2^-23 of the value);
                                              # 2^-21 let rays of a room at x = 1e6 hit their own walls
OFFSET_LARGEST = np.float32(2.0 ** -22)    # x max |p_c|: 2 steps of the largest coordinate (the hit
                                           # distance's error in scenes as large as their coordinates)


def offset_distances(points, normal):
    """(n,) float32: how far rays leaving ``points`` start off their surfaces of unit ``normal``
    (:func:`offset_distance` for arrays)."""
    p = np.asarray(points, np.float32)
    a = np.abs(p)
    # the largest coordinate, by columns (a reduction along the short axis is several times slower)
    big = np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])
    an = np.abs(np.asarray(normal, np.float32) * p)
    along = an[:, 0] + an[:, 1] + an[:, 2]
    return (OFFSET_ABSOLUTE + OFFSET_ALONG_NORMAL * along + OFFSET_LARGEST * big).astype(np.float32)


@jit.helper
def offset_distance(px, py, pz, nx, ny, nz):
    """How far a ray leaving point p of a surface of unit normal n starts off it (float32), in
    compiled kernels: ``OFFSET_ABSOLUTE`` + ``OFFSET_ALONG_NORMAL`` sum |n_c p_c| +
    ``OFFSET_LARGEST`` max |p_c| (:func:`offset_distances` is its array form)."""
    big = max(max(abs(px), abs(py)), abs(pz))
    along = abs(nx * px) + abs(ny * py) + abs(nz * pz)
    return OFFSET_ABSOLUTE + OFFSET_ALONG_NORMAL * along + OFFSET_LARGEST * big


def offset_origin(points, normal, toward):
    """Move ``points`` off their surface along ``normal`` to the side of ``toward``
    (by :func:`offset_distances`).

    ``toward`` are directions (n, 3); the sign of dot(normal, toward) picks the side.
    """
    side = np.where(np.einsum("ij,ij->i", normal, toward) < 0, np.float32(-1.0), np.float32(1.0))
    eps = offset_distances(points, normal)
    return (points + normal * (side * eps)[:, None]).astype(np.float32)


class Tracer:
    """Batched closest-hit and occlusion queries over a scene's triangles.

    **Alpha test** (``opacity``, optional): triangles flagged in ``cutout`` may be partly
    transparent (leaves, fences, decals). A ray meeting one with opacity a treats it as a hit
    with probability a (Cycles' stochastic transparency for shadow and camera rays alike) and
    otherwise continues past it. The decision is a hash of the ray's origin and direction bits
    and the triangle (:func:`_uniform_hash`), so a frame is reproducible and a ray re-meeting the
    same triangle gets the same answer. The cut-out triangles get a BVH of their own beside the
    opaque ones: a ray is traced once against the opaque BVH, then only the rays that met a rejected
    cut-out hit are re-traced in the cut-out BVH from just past it, up to the opaque hit, for at
    most :data:`MAX_ALPHA_LAYERS` layers (the last one is then kept as a hit). Without ``opacity``
    there is one BVH and no extra step.
    """

    def __init__(self, triangles, threads=None, opacity=None, cutout=None):
        """``threads``: how many threads trace a batch (the machine's cores by default).

        ``opacity(prim, bary, wo) -> (n,)`` float32 in [0, 1]: the opacity of triangles ``prim``
        at barycentric (u, v) ``bary`` (n, 2), seen from the unit directions ``wo`` (n, 3);
        ``cutout`` (T,) bool: the triangles it is asked about (all of them when None)."""
        tris = np.ascontiguousarray(triangles, dtype=np.float32).reshape(-1, 3, 3)
        self.triangle_count = len(tris)
        self.triangles = tris  # (T, 3, 3) float32 as traced (``flicker.first_hits`` reads the normals)
        self.threads = max(1, int(threads or os.cpu_count() or 1))
        self.rays_traced = 0
        self._count_lock = threading.Lock()
        self._opacity = opacity
        self._meshes = []  # the embreex meshes stay referenced while their scenes live
        if opacity is None or not self.triangle_count:
            self._opacity = None
            self._scene = self._bvh(tris)
            return
        cut = np.ones(len(tris), bool) if cutout is None else np.asarray(cutout, bool).reshape(len(tris))
        self._opaque_ids = np.nonzero(~cut)[0].astype(np.int32)
        self._cut_ids = np.nonzero(cut)[0].astype(np.int32)
        self._scene = self._bvh(tris[self._opaque_ids])       # the opaque triangles
        self._cut_scene = self._bvh(tris[self._cut_ids])      # the cut-outs
        if self._cut_scene is None:
            self._opacity = None
            self._scene = self._bvh(tris)

    def _bvh(self, tris):
        """An Embree scene of ``tris`` (None for none)."""
        if not len(tris):
            return None
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        scene = rtcore_scene.EmbreeScene()
        self._meshes.append(TriangleMesh(scene, np.ascontiguousarray(tris)))
        return scene

    # -- internals ---------------------------------------------------------
    def _run(self, origins, dirs, dists, query, scene=None):
        scene = self._scene if scene is None else scene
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
            return scene.run(o[a:b], d[a:b], query=query, **kw)

        parts = max(1, min(self.threads, n // _MIN_PART))
        if parts == 1:
            return [job(0, n)]
        cuts = [k * n // parts for k in range(parts + 1)]
        futures = [_pool().submit(job, a, b) for a, b in zip(cuts[1:-1], cuts[2:])]
        return [job(0, cuts[1])] + [f.result() for f in futures]

    def _closest(self, origins, dirs, tmax, scene, ids=None):
        """Closest hits in ``scene`` (global triangle ids through ``ids``) as a :class:`Hits`."""
        n = len(origins)
        if scene is None or n == 0:
            return Hits(np.full(n, np.inf, np.float32), np.full(n, -1, np.int32),
                        np.zeros(n, np.float32), np.zeros(n, np.float32))
        parts = self._run(origins, dirs, tmax, "INTERSECT", scene)
        prim = np.concatenate([p["primID"] for p in parts]).astype(np.int32)
        t = np.concatenate([p["tfar"] for p in parts]).astype(np.float32)
        u = np.concatenate([p["u"] for p in parts]).astype(np.float32)
        v = np.concatenate([p["v"] for p in parts]).astype(np.float32)
        miss = prim < 0
        t[miss] = np.inf
        if ids is not None:
            prim = np.where(miss, np.int32(-1), ids[np.maximum(prim, 0)]).astype(np.int32)
        return Hits(t, prim, u, v)

    def _cutout_hits(self, o, d, tmax):
        """The first accepted cut-out hit of each ray (o, d) before ``tmax`` (inf: none), as a :class:`Hits`."""
        o = np.ascontiguousarray(o, np.float32)
        d = np.ascontiguousarray(d, np.float32)
        n = len(o)
        out = Hits(np.full(n, np.inf, np.float32), np.full(n, -1, np.int32),
                   np.zeros(n, np.float32), np.zeros(n, np.float32))
        a = np.abs(o)
        # the step past a rejected hit, in units of |d|: offset_distance's scale for any plane
        # through the ray (sum |n_c p_c| <= max |p_c| sqrt(3))
        step = ((OFFSET_ABSOLUTE + (np.float32(np.sqrt(3.0)) * OFFSET_ALONG_NORMAL + OFFSET_LARGEST)
                 * np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2]))
                / np.maximum(np.linalg.norm(d, axis=1), 1e-30)).astype(np.float32)
        wo = -d / np.maximum(np.linalg.norm(d, axis=1), 1e-30)[:, None]
        start = np.zeros(n, np.float32)          # how far along each ray the current segment begins
        live = np.arange(n)
        for layer in range(MAX_ALPHA_LAYERS):
            seg = tmax[live] - start[live]
            h = self._closest(o[live] + d[live] * start[live, None], d[live],
                              np.where(np.isfinite(seg), np.maximum(seg, 0), np.float32(1e30)), self._cut_scene,
                              self._cut_ids)
            met = h.hit & (seg > 0)
            live, h_t, h_prim, h_u, h_v = live[met], h.t[met], h.prim[met], h.u[met], h.v[met]
            if not len(live):
                break
            a = np.clip(np.nan_to_num(self._opacity(h_prim, np.stack([h_u, h_v], axis=1), wo[live]), nan=1.0), 0, 1)
            keep = (_uniform_hash(o[live], d[live], h_prim) < a) | (layer == MAX_ALPHA_LAYERS - 1)
            k = live[keep]
            out.t[k], out.prim[k], out.u[k], out.v[k] = start[k] + h_t[keep], h_prim[keep], h_u[keep], h_v[keep]
            live = live[~keep]
            start[live] += h_t[~keep] + step[live]
        return out

    # -- queries -----------------------------------------------------------
    def intersect(self, origins, dirs, tmax=None) -> Hits:
        """Closest hit of each ray (``dirs`` need not be unit length; ``t`` is in units of |dir|)."""
        if self._opacity is None:
            return self._closest(origins, dirs, tmax, self._scene)
        hits = self._closest(origins, dirs, tmax, self._scene, self._opaque_ids)
        limit = hits.t if tmax is None else np.minimum(hits.t, np.asarray(tmax, np.float32))
        cut = self._cutout_hits(origins, dirs, limit)
        nearer = cut.t < hits.t
        for f in ("t", "prim", "u", "v"):
            getattr(hits, f)[nearer] = getattr(cut, f)[nearer]
        return hits

    def first_hits(self, origins, dirs):
        """(t, prim) of each ray's closest hit, as ``intersect`` gives them (prim -1: none; there t is
        whatever Embree left), without its copies: Embree's own arrays of one call on this thread
        (the G-buffer's primary rays, a band at a time, need no barycentrics). With cut-outs:
        ``intersect``'s."""
        if self._opacity is not None or self._scene is None:
            hits = self.intersect(origins, dirs)
            return hits.t, hits.prim
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(dirs, dtype=np.float32)
        with self._count_lock:
            self.rays_traced += len(o)
        out = self._scene.run(o, d, query="INTERSECT", output=1)
        return out["tfar"], out["primID"]

    def occluded(self, origins, dirs, tmax):
        """True where something lies on the segment origin + t*dir, 0 < t < tmax."""
        n = len(origins)
        if self._scene is None and self._opacity is None or n == 0:
            return np.zeros(n, bool)
        tmax = np.asarray(tmax, np.float32)
        finite = np.where(np.isfinite(tmax), tmax, np.float32(1e30))
        if self._opacity is None:
            return np.concatenate(self._run(origins, dirs, finite, "OCCLUDED")) >= 0
        blocked = (np.concatenate(self._run(origins, dirs, finite, "OCCLUDED")) >= 0 if self._scene is not None
                   else np.zeros(n, bool))
        rest = np.nonzero(~blocked)[0]
        if len(rest):
            o, d = np.asarray(origins, np.float32)[rest], np.asarray(dirs, np.float32)[rest]
            blocked[rest] = self._cutout_hits(o, d, np.broadcast_to(finite, (n,))[rest]).prim >= 0
        return blocked


MAX_ALPHA_LAYERS = 64  # cut-out layers a ray passes at most; the 64th is kept as a hit (Cycles' transparent bounces)


def _uniform_hash(o, d, prim):
    """(n,) float32 in [0, 1): a hash of the float bits of ray origins ``o``, directions ``d`` (n, 3) and
    triangles ``prim`` (splitmix64's finalizer, Steele et al. 2014, chained over the seven words)."""
    words = np.concatenate([np.ascontiguousarray(o, np.float32).view(np.uint32),
                            np.ascontiguousarray(d, np.float32).view(np.uint32),
                            np.asarray(prim, np.uint32)[:, None]], axis=1).astype(np.uint64)
    h = np.full(len(words), 0x9E3779B97F4A7C15, np.uint64)
    for j in range(words.shape[1]):
        h = h ^ words[:, j]
        h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        h = h ^ (h >> np.uint64(31))
    return ((h >> np.uint64(40)).astype(np.float32) * np.float32(1.0 / (1 << 24))).astype(np.float32)
